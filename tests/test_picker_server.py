"""The picker's HTTP server without a browser: a real server on 127.0.0.1, real requests
(urllib / http.client), a real lossless video whose pixels we drew ourselves."""
from __future__ import annotations

import http.client
import json
import os
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from servers import picker_serving

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig
from fishtrack.errors import OutputError, PointsError
from fishtrack.picker.server import PickSession, sidecar_path, start_picker
from fishtrack.video.reader import write_video

W, H, N_FRAMES = 160, 120, 8


def fish_frame(k: int) -> np.ndarray:
    """A dark elliptical fish on gray, moving 6 px per frame to the right."""
    img = np.full((H, W, 3), 170, np.uint8)
    cx = 40 + 6 * k
    cv2.ellipse(img, (cx, 60), (22, 6), 0, 0, 360, (40, 60, 90), -1)
    return img


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("picker_video") / "fish.avi"
    write_video(path, [fish_frame(k) for k in range(N_FRAMES)], fps=10.0, codec="ffv1")
    return path


@pytest.fixture()
def server(video, tmp_path):
    with picker_serving(video, tmp_path / "points.csv", SelectionConfig(step=2)) as srv:
        yield srv


def get(srv, path, *, token=True, headers=None):
    sep = "&" if "?" in path else "?"
    url = f"http://127.0.0.1:{srv.port}{path}" + (f"{sep}token={srv.token}" if token else "")
    req = urllib.request.Request(url, headers=headers or {})
    with urllib.request.urlopen(req, timeout=10) as resp:
        return resp.status, resp.headers, resp.read()


def post(srv, obj, *, token=True, raw=None, headers=None):
    body = raw if raw is not None else json.dumps(obj).encode()
    hdrs = {"Content-Type": "application/json", **({"X-Fishtrack-Token": srv.token} if token else {}),
            **(headers or {})}
    req = urllib.request.Request(f"http://127.0.0.1:{srv.port}/api/record", data=body, headers=hdrs)
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as exc:
        text = exc.read()
        try:
            return exc.code, json.loads(text)
        except json.JSONDecodeError:
            return exc.code, text.decode()


def status_of(srv, path, **kw):
    try:
        return get(srv, path, **kw)[0]
    except urllib.error.HTTPError as exc:
        return exc.code


# -- the guards ----------------------------------------------------------------------------
def test_listens_on_loopback_only_and_the_url_carries_the_token(server):
    assert server.server_address[0] == "127.0.0.1"
    assert server.url == f"http://127.0.0.1:{server.port}/?token={server.token}"
    assert len(server.token) >= 32


@pytest.mark.parametrize("path", ["/", "/api/session", "/api/state", "/api/frame/0.png", "/static/picker.js",
                                  "/api/assist/0", "/nonexistent"])
def test_every_request_without_the_token_gets_403(server, path):
    assert status_of(server, path, token=False) == 403
    assert status_of(server, path + "?token=wrong", token=False) == 403


def test_post_without_token_gets_403_and_writes_nothing(server):
    before = server.session.points_path.read_bytes()
    code, _ = post(server, {"frame": 0, "record": {"head": [1, 2]}}, token=False)
    assert code == 403
    assert server.session.points_path.read_bytes() == before


def test_foreign_host_header_is_refused_against_dns_rebinding(server):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.request("GET", f"/api/session?token={server.token}", headers={"Host": f"evil.example:{server.port}"})
    assert conn.getresponse().status == 403
    conn.close()
    assert status_of(server, "/api/session", headers={"Host": f"localhost:{server.port}"}) == 200


def test_cross_origin_post_is_refused_even_with_the_token(server):
    code, _ = post(server, {"frame": 0, "record": {"head": [1, 2]}}, headers={"Origin": "http://evil.example"})
    assert code == 403


# -- pages, frames, views ----------------------------------------------------------------------
def test_page_and_static_files(server):
    code, headers, body = get(server, "/")
    assert code == 200 and headers["Content-Type"].startswith("text/html")
    assert f"/static/picker.js?token={server.token}" in body.decode()
    assert headers["Referrer-Policy"] == "no-referrer"  # the token never leaks in a Referer
    code, headers, body = get(server, "/static/picker.js")
    assert code == 200 and b"toImg" in body


def test_session_describes_the_video_and_the_selection(server):
    info = json.loads(get(server, "/api/session")[2])
    assert (info["width"], info["height"], info["n_frames"]) == (W, H, N_FRAMES)
    assert info["frames"] == [0, 2, 4, 6]  # --step 2
    assert info["slots"] == ["width1", "width2", "head", "tail"]
    assert info["video_name"] == "fish.avi" and info["fps"] == 10.0


def test_raw_frame_png_is_exactly_the_decoded_frame(server):
    code, headers, body = get(server, "/api/frame/4.png?view=raw")
    assert code == 200 and headers["Content-Type"] == "image/png"
    bgr = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(bgr[..., ::-1], fish_frame(4))  # lossless video, PNG


def test_edge_view_outlines_the_fish_in_black_on_white(server):
    body = get(server, "/api/frame/2.png?view=edges")[2]
    img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert set(np.unique(img)) <= {0, 255}
    cx = 40 + 6 * 2
    assert (img[50:58, cx - 3:cx + 4] == 0).any()  # the upper flank (y = 54) is an edge
    assert (img[0:30, :] == 255).all() and (img[:, 0:10] == 255).all()  # flat background: no edges
    assert (img[59:62, cx - 5:cx + 6] == 255).all()  # the fish's flat inside: no edges


def test_background_view_shows_the_fish_bright_on_black(server):
    body = get(server, "/api/frame/0.png?view=background")[2]
    img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_GRAYSCALE)
    # the median of frames 0, 2, 4, 6 is the empty tank except where the fish always is
    assert img[60, 22] > 200  # the tail end of the fish in frame 0: nowhere in later frames
    assert img[10, 10] == 0 and img[110, 150] == 0


def test_bad_frame_and_view_requests_are_400_with_a_message(server):
    for path, message in [("/api/frame/3.png", "frame 3 is not in the selection"),
                          ("/api/frame/2.png?view=xray", "Invalid view 'xray'. Must be one of: raw, edges, background"),
                          ("/api/frame/abc.png", "expected a frame index")]:
        with pytest.raises(urllib.error.HTTPError) as info:
            get(server, path)
        assert info.value.code == 400
        assert message in json.loads(info.value.read())["error"]


# -- saving ------------------------------------------------------------------------------------
def read_csv_plain(path) -> pd.DataFrame:
    return pd.read_csv(path)  # plain pandas, not fishtrack's reader


def test_each_post_is_in_the_points_file_before_the_answer(server):
    path = server.session.points_path
    record = {"width1": [30.5, 54.25], "width2": [31.5, 66.25], "head": [62, 60], "tail": [18, 60.5]}
    code, body = post(server, {"frame": 2, "record": record})
    assert code == 200 and body["done"] == 1 and body["total"] == 4
    df = read_csv_plain(path).set_index("frame")
    assert df.index.tolist() == [0, 2, 4, 6]
    row = df.loc[2]
    assert (row.mid_x_px, row.mid_y_px) == (31.0, 60.25)
    assert row.width_px == pytest.approx(np.hypot(1.0, 12.0))
    assert (row.head_x_px, row.head_y_px, row.tail_x_px, row.tail_y_px) == (62, 60, 18, 60.5)
    assert (row.source, row.quality, row.time_s) == ("manual", 1.0, 0.2)
    assert df.loc[[0, 4, 6], "head_x_px"].isna().all()
    assert not list(path.parent.glob(".points.csv.*.tmp"))  # no temporary files left behind
    ident = json.loads(sidecar_path(path).read_text())["identity"]
    assert ident["video_name"] == "fish.avi" and ident["n_frames"] == N_FRAMES and ident["step"] == 2


def test_bad_posts_are_refused_and_change_nothing(server):
    path = server.session.points_path
    before = path.read_bytes()
    cases = [
        ({"frame": 3, "record": {"head": [1, 1]}}, 400, "frame 3 is not in the selection"),
        ({"frame": 0, "record": {"head": [500, 1]}}, 400, "off the image"),
        ({"frame": 0, "record": {"head": ["a", 1]}}, 400, "expected [x, y] in pixels"),
        ({"frame": "0", "record": {}}, 400, "expected a whole frame index"),
        ({"record": {}}, 400, 'expected {"frame": F, "record": {...}}'),
    ]
    for obj, code, message in cases:
        got, body = post(server, obj)
        assert got == code and message in body["error"]
    got, body = post(server, None, raw=b"{not json")
    assert got == 400 and "not valid JSON" in body["error"]
    got, body = post(server, None, raw=b"x" * 70_000)
    assert got == 413
    assert path.read_bytes() == before


def test_a_malformed_content_length_is_400_and_the_server_keeps_serving(server):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.putrequest("POST", "/api/record", skip_host=True)
    conn.putheader("Host", f"127.0.0.1:{server.port}")
    conn.putheader("X-Fishtrack-Token", server.token)
    conn.putheader("Content-Length", "lots")
    conn.endheaders()
    resp = conn.getresponse()
    assert resp.status == 400 and "bad Content-Length 'lots'" in json.loads(resp.read())["error"]
    conn.close()
    assert status_of(server, "/api/state") == 200
    assert server.last_error is None


def test_assist_predicts_linearly_from_earlier_frames(server):
    post(server, {"frame": 0, "record": {"head": [60, 60]}})
    post(server, {"frame": 2, "record": {"head": [72, 61]}})
    data = json.loads(get(server, "/api/assist/6")[2])
    assert data["predicted"]["head"] == [96.0, 63.0]  # 72 + (6 - 2) / (2 - 0) * 12
    assert data["predicted"]["width1"] is None


def test_auto_proposals_come_from_the_tracker_and_mark_low_quality(lossless_video, tmp_path):
    """On a synthetic fish with exact truth: proposals near the true points, qualities in [0, 1]."""
    import time

    with picker_serving(lossless_video.path, tmp_path / "p.csv", SelectionConfig(step=6)) as srv:
        get(srv, "/api/session")  # starts the proposals
        deadline = time.monotonic() + 60
        while json.loads(get(srv, "/api/state")[2])["auto_status"] == "running" and time.monotonic() < deadline:
            time.sleep(0.2)
        state = json.loads(get(srv, "/api/state")[2])
        assert state["auto_status"] == "done"
        truth = lossless_video.truth.set_index("frame")
        assert set(state["auto"]) and set(map(int, state["auto"])) <= set(range(0, 60, 6))
        errors = []
        for f, rec in state["auto"].items():
            t = truth.loc[int(f)]
            if rec["head"] is not None:
                errors.append(np.hypot(rec["head"][0] - t.head_x_px, rec["head"][1] - t.head_y_px))
            mid = ((rec["width1"][0] + rec["width2"][0]) / 2, (rec["width1"][1] + rec["width2"][1]) / 2)
            body_px = np.hypot(t.head_x_px - t.tail_x_px, t.head_y_px - t.tail_y_px)
            # the proposal is on this fish (where along the body its widest point lies is the tracker's business)
            assert np.hypot(mid[0] - t.mid_x_px, mid[1] - t.mid_y_px) < 0.25 * body_px
        assert errors and np.median(errors) < 3.0
        assert all(0.0 <= q <= 1.0 for q in state["auto_quality"].values())
        assist = json.loads(get(srv, "/api/assist/6")[2])
        assert assist["auto"] == state["auto"]["6"]
        assert state["done"] == 0  # proposals are not points until a person accepts them


def test_analyze_uses_the_picked_points(lossless_video, tmp_path):
    """Clicks posted as the page posts them (the true points of a synthetic fish) feed `analyze`."""
    from fishtrack.picker.state import width_points_from

    points = tmp_path / "picked.csv"
    with picker_serving(lossless_video.path, points, SelectionConfig(step=2)) as srv:
        truth = lossless_video.truth.set_index("frame")
        for f in srv.session.state.frames:
            t = truth.loc[f]
            head, tail = (t.head_x_px, t.head_y_px), (t.tail_x_px, t.tail_y_px)
            w1, w2 = width_points_from((t.mid_x_px, t.mid_y_px), t.width_px, head, tail)
            code, _ = post(srv, {"frame": f, "record": {"width1": list(w1), "width2": list(w2),
                                                         "head": list(head), "tail": list(tail)}})
            assert code == 200
    pipeline.run_analyze(lossless_video.path, out_dir=tmp_path / "out", points_path=points,
                         selection=SelectionConfig(step=2), make_report=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["n_frames"] == 30 and summary["n_frames_missing"] == 0
    assert summary["px_per_m"] == pytest.approx(lossless_video.summary["px_per_m"], rel=0.02)
    assert summary["tail_beat_hz"] == pytest.approx(lossless_video.summary["tail_beat_hz"], rel=0.1)


# -- resume and refusal ------------------------------------------------------------------------
def test_reopening_resumes_the_saved_points(video, tmp_path):
    points = tmp_path / "p.csv"
    s = PickSession(video, points, selection=SelectionConfig(step=2))
    s.set_record(4, {"width1": [50, 54], "width2": [50, 66], "head": [72, 60], "tail": [28, 60]})
    s.set_record(6, {"width1": [56.5, 54]})
    s.close()
    t = PickSession(video, points, selection=SelectionConfig(step=2))
    assert t.state.record(4).mid == (50.0, 60.0) and t.state.record(4).width_px == 12.0
    assert t.state.record(6).width1 == (56.5, 54.0) and t.state.record(6).next_slot == "width2"
    assert t.state.progress() == (1, 4)
    t.close()


def test_a_points_file_of_another_selection_is_refused_and_left_untouched(video, tmp_path):
    points = tmp_path / "p.csv"
    s = PickSession(video, points, selection=SelectionConfig(step=2))
    s.set_record(2, {"head": [10, 10]})
    s.close()
    before = points.read_bytes(), sidecar_path(points).read_bytes()
    with pytest.raises(PointsError, match=r"p.csv' was picked on frames 0 to 6 step 2 \(4 frames\), but this "
                                          r"session selects frames 0 to 7 step 1 \(8 frames\); refusing to merge"):
        PickSession(video, points, selection=SelectionConfig(step=1))
    assert (points.read_bytes(), sidecar_path(points).read_bytes()) == before


def test_a_points_file_of_another_video_is_refused(video, tmp_path):
    other = tmp_path / "other.avi"
    write_video(other, [fish_frame(k) for k in range(5)], fps=10.0, codec="ffv1")
    points = tmp_path / "p.csv"
    PickSession(video, points, selection=SelectionConfig(end=4)).close()
    with pytest.raises(PointsError, match=r"was picked on 'fish.avi' \(8 frames, 160x120\), but this video is "
                                          r"'other.avi' \(5 frames"):
        PickSession(other, points, selection=SelectionConfig(end=4))


def test_a_points_file_without_sidecar_is_checked_by_its_frames(video, tmp_path):
    points = tmp_path / "track.csv"
    pd.DataFrame({"frame": [0, 1, 2], "head_x_px": [1.0] * 3, "head_y_px": [1.0] * 3, "mid_x_px": [5.0] * 3,
                  "mid_y_px": [5.0] * 3, "tail_x_px": [9.0] * 3, "tail_y_px": [9.0] * 3, "width_px": [2.0] * 3,
                  "source": ["auto"] * 3, "quality": [0.4] * 3}).to_csv(points, index=False)
    with pytest.raises(PointsError, match=r"holds frames 0 to 2 step 1 \(3\), but this session selects frames "
                                          r"0 to 6 step 2 \(4\)"):
        PickSession(video, points, selection=SelectionConfig(step=2))
    s = PickSession(video, points, selection=SelectionConfig(end=2))  # the same frames: loaded, kept as auto
    assert s.state.record(1).source == "auto" and s.state.record(1).mid == (5.0, 5.0)
    s.close()
    assert pd.read_csv(points)["source"].tolist() == ["auto"] * 3


def test_an_unwritable_points_file_fails_at_start_not_at_the_first_click(video, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="cannot write"):
        PickSession(video, blocker / "points.csv")


def test_a_failed_save_is_503_keeps_the_file_and_memory_in_step_and_a_retry_saves(server):
    path = server.session.points_path
    before = path.read_bytes()
    path.unlink()
    path.mkdir()  # the rename onto it fails, as on a full or vanished disk
    record = {"frame": 4, "record": {"head": [70.5, 60.25]}}
    code, body = post(server, record)
    assert code == 503 and "cannot write" in body["error"]
    assert server.session.state.record(4).is_empty  # not kept in memory either
    path.rmdir()
    code, body = post(server, record)  # the page retries the same change
    assert code == 200 and body["changed"]
    row = read_csv_plain(path).set_index("frame").loc[4]
    assert (row.head_x_px, row.head_y_px) == (70.5, 60.25)
    assert before  # the first file existed before the failure


@pytest.mark.parametrize("content, message", [
    (b"frame,head_x_px\n0,1\n", "lacks column"),
    (b"\x00\x01garbage", "lacks column|not a readable CSV"),
    (b"", "is empty"),
])
def test_an_unreadable_points_file_is_refused_and_left_as_it_was(video, tmp_path, content, message):
    points = tmp_path / "p.csv"
    points.write_bytes(content)
    with pytest.raises(PointsError, match=message):
        PickSession(video, points)
    assert points.read_bytes() == content
    assert not sidecar_path(points).exists()


def test_one_session_per_points_file_and_a_dead_owner_s_lock_is_taken_over(video, tmp_path):
    from fishtrack.picker.server import lock_path

    points = tmp_path / "p.csv"
    first = PickSession(video, points)
    assert lock_path(points).exists()
    with pytest.raises(PointsError, match=f"is open in another fishtrack pick \\(pid {os.getpid()} on"):
        PickSession(video, points)
    first.set_record(0, {"head": [5, 5]})  # the refusal did not disturb the first session
    first.close()
    assert not lock_path(points).exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    import socket

    lock_path(points).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    again = PickSession(video, points)  # the killed server's lock is stale
    assert again.state.record(0).head == (5.0, 5.0)
    again.close()


def test_a_16_bit_image_sequence_is_shown_stretched_and_times_need_fps(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(3):
        img = np.full((40, 50), 30000, np.uint16)
        img[15:25, 10 + 5 * k:25 + 5 * k] = 8000  # a dark fish, 16-bit levels
        cv2.imwrite(str(folder / f"img{k:03d}.tif"), img)
    with pytest.warns(UserWarning, match="has no frame rate; time_s will be empty"):
        s = PickSession(folder, tmp_path / "p.csv")
    img = cv2.imdecode(np.frombuffer(s.frame_png(1, "raw"), np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint8 and img[20, 20] == 0 and img[5, 5] == 255  # full contrast
    s.set_record(1, {"head": [3, 4]})
    s.close()
    assert pd.read_csv(tmp_path / "p.csv")["time_s"].isna().all()
    s = PickSession(folder, tmp_path / "p.csv", selection=SelectionConfig(fps=50.0))
    s.save()
    s.close()
    assert pd.read_csv(tmp_path / "p.csv")["time_s"].tolist() == [0.0, 0.02, 0.04]


def test_a_broken_sidecar_is_refused(video, tmp_path):
    points = tmp_path / "p.csv"
    PickSession(video, points).close()
    sidecar_path(points).write_text("{not json")
    with pytest.raises(PointsError, match="p.pick.json' is not valid JSON"):
        PickSession(video, points)


def test_a_points_directory_is_refused(video, tmp_path):
    (tmp_path / "p.csv").mkdir()
    with pytest.raises(PointsError, match="is a directory; expected a points CSV file"):
        PickSession(video, tmp_path / "p.csv")


def test_a_port_in_use_is_a_one_line_error(video, tmp_path):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(OutputError, match=f"cannot listen on 127.0.0.1:{port}"):
            start_picker(video, tmp_path / "p.csv", port=port)


@pytest.mark.parametrize("args, code, message", [
    (["missing.avi", "--points", "p.csv"], 1, "no such file: 'missing.avi'"),
    (["{video}", "--points", "p.csv", "--start", "99"], 2, "--start 99 is past the last frame"),
])
def test_cli_bad_input_is_one_line(video, tmp_path, args, code, message):
    args = [a.replace("{video}", str(video)) for a in args]
    proc = subprocess.run([sys.executable, "-m", "fishtrack", "pick", *args, "--no-browser"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == code, proc.stderr
    assert proc.stderr.count("\n") == 1 and message in proc.stderr
    assert not (tmp_path / "p.csv").exists()


def test_run_pick_rejects_a_bad_port(video, tmp_path):
    from fishtrack.errors import UsageError

    with pytest.raises(UsageError, match="--port must be between 1 and 65535, but got 70000"):
        pipeline.run_pick(video, points_path=tmp_path / "p.csv", port=70000, open_browser=False)


# -- the command line ---------------------------------------------------------------------------
def test_cli_prints_the_url_serves_and_stops_cleanly_on_sigterm(video, tmp_path):
    # Ctrl-C (SIGINT) is the browser test's way to stop it
    stop = signal.SIGTERM
    points = tmp_path / "p.csv"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "fishtrack", "pick", str(video), "--points", str(points),
                             "--step", "2", "--no-browser"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        lines = [proc.stdout.readline() for _ in range(2)]
        url = lines[1].split("open ", 1)[1].strip()
        assert url.startswith("http://127.0.0.1:") and "token=" in url
        with urllib.request.urlopen(url.replace("/?", "/api/session?"), timeout=10) as resp:
            assert json.loads(resp.read())["frames"] == [0, 2, 4, 6]
        proc.send_signal(stop)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "stopped; 0 of 4 frames done" in out
    assert "Traceback" not in err


def test_cli_refusal_is_one_line_and_exit_1(video, tmp_path):
    points = tmp_path / "p.csv"
    PickSession(video, points, selection=SelectionConfig(step=2)).close()
    proc = subprocess.run([sys.executable, "-m", "fishtrack", "pick", str(video), "--points", str(points),
                           "--no-browser"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("fishtrack pick: error: ")
    assert "refusing to merge" in proc.stderr
