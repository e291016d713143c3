"""The picker in a real browser: Playwright driving Debian's Chromium against the real server.

The video is lossless and drawn here: each frame carries four single pure-colour pixels at
known integer positions (the truth), one per click of the 2007 order. The tests find those
pixels on a screenshot of the page (whatever zoom and pan the page shows), click them,
and assert that the points file holds the known pixel coordinates.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from browsers import HAVE_BROWSER, SKIP_REASON, launched_chromium
from servers import picker_serving

from fishtrack.config import SelectionConfig
from fishtrack.video.reader import write_video

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not HAVE_BROWSER, reason=SKIP_REASON),
]

W, H, N_FRAMES = 160, 120, 6
SLOTS = ("width1", "width2", "head", "tail")
MARK_RGB = {"width1": (255, 0, 0), "width2": (0, 255, 0), "head": (0, 0, 255), "tail": (255, 0, 255)}
VIEWPORT = {"width": 960, "height": 720}


def targets(k: int) -> dict:
    """The true pixel of each click in frame k (x right, y down, pixel centres)."""
    cx = 40 + 6 * k
    return {"width1": (cx, 54), "width2": (cx + 1, 66), "head": (cx + 22, 60), "tail": (cx - 22, 61)}


def frame_image(k: int) -> np.ndarray:
    img = np.full((H, W, 3), 150, np.uint8)
    cx = 40 + 6 * k
    cv2.ellipse(img, (cx, 60), (22, 6), 0, 0, 360, (60, 70, 80), -1)
    for slot, (x, y) in targets(k).items():
        img[y, x] = MARK_RGB[slot]
    return img


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("picker_browser") / "marks.avi"
    write_video(path, [frame_image(k) for k in range(N_FRAMES)], fps=10.0, codec="ffv1")
    return path


@pytest.fixture(scope="module")
def browser():
    yield from launched_chromium()


@pytest.fixture()
def page(browser):
    context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    pg = context.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("dialog", lambda d: d.accept())
    yield pg
    context.close()
    assert not errors, errors


@pytest.fixture()
def thread_server(video, tmp_path):
    with picker_serving(video, tmp_path / "points.csv") as srv:
        yield srv


# -- helpers --------------------------------------------------------------------------------------
def open_page(page, url):
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=15000)
    page.wait_for_function("() => document.querySelector('#canvas') && !window.fishtrackPicker.S.sending")


def canvas_box(page):
    return page.locator("#canvas").bounding_box()


def find_marks(page) -> tuple[dict, float]:
    """Screen position (canvas px) of each pure-colour pixel, and the drawn pixel size.

    Takes a screenshot with the overlays hidden (H) and the mouse away from the canvas
    (no magnifier), so only the frame's own pixels are seen.
    """
    page.mouse.move(5, 5)  # over the header: the magnifier hides
    page.keyboard.press("h")
    page.wait_for_timeout(50)
    png = page.locator("#canvas").screenshot()
    page.keyboard.press("h")
    shot = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)
    found, sizes = {}, []
    for slot, rgb in MARK_RGB.items():
        mask = (np.abs(shot - np.array(rgb)).max(axis=2) <= 6)
        ys, xs = np.nonzero(mask)
        assert len(xs), f"{slot} mark not visible"
        # screenshot pixel (x, y) covers [x, x + 1): its centre is x + 0.5
        found[slot] = (xs.mean() + 0.5, ys.mean() + 0.5)
        sizes.append(np.sqrt(len(xs)))
    return found, float(np.mean(sizes))


def click_canvas(page, xy):
    box = canvas_box(page)
    page.mouse.click(box["x"] + xy[0], box["y"] + xy[1])
    page.wait_for_timeout(30)


def wait_saved(page):
    page.wait_for_function("() => document.getElementById('save-status').textContent === 'saved'", timeout=15000)


def label(page, element_id):
    return page.locator(f"#{element_id}").inner_text()


def read_points(path) -> pd.DataFrame:
    return pd.read_csv(path).set_index("frame")  # plain pandas, not fishtrack's reader


def assert_clicks(row, k, tol, *, offset=None):
    offset = offset or {}
    for slot, (x, y) in targets(k).items():
        dx, dy = offset.get(slot, (0.0, 0.0))
        got = (row[f"{slot}_x_px"], row[f"{slot}_y_px"])
        assert abs(got[0] - (x + dx)) <= tol and abs(got[1] - (y + dy)) <= tol, (k, slot, got, (x + dx, y + dy))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- tests ------------------------------------------------------------------------------------------
def test_three_frames_with_zoom_pan_undo_nudge_then_reload_resumes(page, thread_server):
    points = thread_server.session.points_path
    open_page(page, thread_server.url)
    assert label(page, "frame-label") == "frame 0 (1 of 6)"
    assert "WIDTH POINT 1" in label(page, "prompt")  # the next expected click is shown

    # zoom in with the wheel about the fish, then pan by dragging empty background
    box = canvas_box(page)
    marks, _ = find_marks(page)
    page.mouse.move(box["x"] + marks["width1"][0], box["y"] + marks["width1"][1])
    for _ in range(2):
        page.mouse.wheel(0, -200)
        page.wait_for_timeout(30)
    page.mouse.move(box["x"] + 40, box["y"] + 40)
    page.mouse.down()
    page.mouse.move(box["x"] + 10, box["y"] + 60, steps=5)
    page.mouse.up()
    assert "WIDTH POINT 1" in label(page, "prompt")  # the pan placed no point

    marks, pixel_size = find_marks(page)
    assert pixel_size > 8  # zoomed in: one image pixel is many screen pixels
    # the mouse lands on whole screen pixels and zoomed pixels are 8 or 9 screen pixels wide:
    # one screen pixel of slack (the exact case is the next test)
    tol = 1.0 / pixel_size
    for slot in SLOTS:
        click_canvas(page, marks[slot])
    assert label(page, "frame-label") == "frame 1 (2 of 6)"  # auto-advance after the tail

    marks, _ = find_marks(page)
    click_canvas(page, marks["width1"])
    click_canvas(page, marks["width2"])
    assert "HEAD" in label(page, "prompt")
    click_canvas(page, (marks["head"][0] - 60, marks["head"][1] + 45))  # a slip...
    assert "TAIL" in label(page, "prompt")
    page.keyboard.press("z")  # ...undone
    assert "HEAD" in label(page, "prompt")
    click_canvas(page, marks["head"])
    click_canvas(page, marks["tail"])
    assert label(page, "frame-label") == "frame 2 (3 of 6)"

    marks, _ = find_marks(page)
    for slot in SLOTS:
        click_canvas(page, marks[slot])
    assert label(page, "frame-label") == "frame 3 (4 of 6)"
    page.keyboard.press("b")
    assert label(page, "frame-label") == "frame 2 (3 of 6)"
    page.mouse.click(canvas_box(page)["x"] + marks["head"][0], canvas_box(page)["y"] + marks["head"][1])  # select
    for key in ("ArrowRight", "ArrowRight", "ArrowUp"):
        page.keyboard.press(key)
    wait_saved(page)
    assert label(page, "progress") == "3 / 6 frames done"

    df = read_points(points)
    assert df.index.tolist() == list(range(N_FRAMES))
    assert_clicks(df.loc[0], 0, tol)
    assert_clicks(df.loc[1], 1, tol)  # the slipped head click is gone
    assert_clicks(df.loc[2], 2, tol, offset={"head": (1.0, -0.5)})  # nudged 2 x 0.5 right, 1 x 0.5 up
    for k in (0, 1):
        t = targets(k)
        row = df.loc[k]
        assert abs(row.mid_x_px - (t["width1"][0] + t["width2"][0]) / 2) <= tol
        assert abs(row.mid_y_px - 60.0) <= tol
        assert abs(row.width_px - np.hypot(1, 12)) <= 2 * tol
    assert (df.loc[0:2, "source"] == "manual").all()
    assert df.loc[3:, ["head_x_px", "mid_x_px", "tail_x_px"]].isna().all().all()

    # reload: the page comes back on the same frame with the same points and undo history
    page.reload()
    page.wait_for_selector("body[data-ready='1']", timeout=15000)
    assert label(page, "frame-label") == "frame 2 (3 of 6)"
    assert label(page, "progress") == "3 / 6 frames done"
    page.keyboard.press("z")  # undoes the last nudge (ArrowUp), made before the reload
    wait_saved(page)
    row = read_points(points).loc[2]
    assert abs(row.head_x_px - (targets(2)["head"][0] + 1.0)) <= tol
    assert abs(row.head_y_px - targets(2)["head"][1]) <= tol


def test_click_at_a_pixel_centre_gives_exactly_that_pixel_at_any_zoom_and_pan(page, thread_server):
    points = thread_server.session.points_path
    open_page(page, thread_server.url)
    s, ox, oy = 10, 3, -193  # screen px per image px, and where the image's outer corner is
    page.evaluate("() => { const P = window.fishtrackPicker; "
                  f"P.S.view = {{s: {s}, ox: {ox}, oy: {oy}}}; P.render(); }}")
    marks, size = find_marks(page)
    x, y = targets(0)["width1"]
    # the drawn pixel (x, y) covers screen [ox + s x, ox + s (x + 1)): its centre is ox + s (x + 0.5)
    assert size == pytest.approx(s, abs=0.01)
    assert marks["width1"] == pytest.approx((ox + s * (x + 0.5), oy + s * (y + 0.5)), abs=0.01)
    click_canvas(page, (ox + s * (x + 0.5), oy + s * (y + 0.5)))
    click_canvas(page, (ox + s * 60 + 2, oy + s * 70 + 8))  # inside pixel (60, 70), off its centre
    wait_saved(page)
    row = read_points(points).loc[0]
    assert (row.width1_x_px, row.width1_y_px) == (x, y)
    assert (row.width2_x_px, row.width2_y_px) == pytest.approx((60 - 0.5 + 0.2, 70 - 0.5 + 0.8), abs=1e-9)


def test_requests_without_the_token_get_403_in_the_browser(page, thread_server):
    base = f"http://127.0.0.1:{thread_server.port}"
    assert page.goto(base + "/").status == 403
    assert page.goto(base + "/?token=not-the-token").status == 403
    assert page.goto(base + "/api/frame/0.png").status == 403
    assert page.goto(thread_server.url).status == 200


def _start_cli_server(video, points, port):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "fishtrack", "pick", str(video), "--points", str(points),
                             "--end", "3", "--no-browser", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines = [proc.stdout.readline() for _ in range(2)]
    if "open " not in lines[1]:
        proc.kill()
        raise AssertionError(f"server did not start: {lines} {proc.stderr.read()}")
    return proc, lines[1].split("open ", 1)[1].strip()


def test_killed_server_loses_nothing_and_a_restart_resumes(page, video, tmp_path):
    points = tmp_path / "points.csv"
    port = free_port()
    proc, url = _start_cli_server(video, points, port)
    try:
        open_page(page, url)
        marks, size = find_marks(page)
        tol = 1.0 / size
        for slot in SLOTS:
            click_canvas(page, marks[slot])
        wait_saved(page)
        assert label(page, "frame-label") == "frame 1 (2 of 4)"

        proc.kill()  # SIGKILL: no chance to clean up
        proc.wait(10)
        marks, _ = find_marks(page)
        click_canvas(page, marks["width1"])  # made while the server is dead
        page.wait_for_function("() => document.getElementById('save-status').textContent.includes('unsaved')",
                               timeout=15000)
        assert np.isnan(read_points(points).loc[1, "width1_x_px"])  # not on disk yet
        assert_clicks(read_points(points).loc[0], 0, tol)  # everything before the kill is

        proc, url2 = _start_cli_server(video, points, port)
        assert url2 != url  # a new token
        open_page(page, url2)  # the new URL, as the server prints it
        wait_saved(page)
        df = read_points(points)
        assert_clicks(df.loc[0], 0, tol)
        got = (df.loc[1, "width1_x_px"], df.loc[1, "width1_y_px"])
        assert np.allclose(got, targets(1)["width1"], atol=tol), got
        assert label(page, "frame-label") == "frame 1 (2 of 4)"
        assert label(page, "progress") == "1 / 4 frames done"
        assert "WIDTH POINT 2" in label(page, "prompt")  # resumes with the next expected click

        proc.send_signal(signal.SIGINT)  # Ctrl-C stops it cleanly
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0 and "stopped; 1 of 4 frames done" in out, (out, err)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def test_accept_drag_copy_delete_and_next_unlabelled_on_a_tracked_fish(page, lossless_video, tmp_path):
    """Space accepts the tracker's proposal, dragging a proposal corrects it, C copies the
    previous frame, Delete clears a point, N jumps to the next frame without all points."""
    with picker_serving(lossless_video.path, tmp_path / "p.csv", SelectionConfig(step=6)) as srv:
        open_page(page, srv.url)
        page.wait_for_function("() => window.fishtrackPicker.S.autoStatus === 'done'", timeout=60000)
        auto = page.evaluate("() => Object.fromEntries([...window.fishtrackPicker.S.auto])")
        assert "0" in auto and "6" in auto
        page.keyboard.press("Space")  # frame 0: accept as proposed
        assert label(page, "frame-label") == "frame 6 (2 of 10)"

        # frame 6: drag the proposed head 30 screen px right and 20 down
        s = page.evaluate("() => window.fishtrackPicker.S.view.s")
        hx, hy = page.evaluate(f"() => window.fishtrackPicker.toScr({auto['6']['head'][0]}, {auto['6']['head'][1]})")
        box = canvas_box(page)
        page.mouse.move(box["x"] + hx, box["y"] + hy)
        page.mouse.down()
        page.mouse.move(box["x"] + hx + 30, box["y"] + hy + 20, steps=6)
        page.mouse.up()
        page.keyboard.press("Space")  # the dragged frame is complete: Space goes on
        assert label(page, "frame-label") == "frame 12 (3 of 10)"
        page.keyboard.press("c")  # frame 12 <- frame 6's points
        page.keyboard.press("Delete")  # clears the last point (tail)
        assert "TAIL" in label(page, "prompt")
        page.keyboard.press("f")
        page.keyboard.press("f")
        page.keyboard.press("n")  # from frame 24: the next frame without all points is 30
        assert label(page, "frame-label") == "frame 30 (6 of 10)"
        page.keyboard.press("b")
        page.keyboard.press("b")
        page.keyboard.press("b")
        page.keyboard.press("n")  # from frame 12: frame 12 itself is unfinished, the next is 18
        assert label(page, "frame-label") == "frame 18 (4 of 10)"
        wait_saved(page)
        df = read_points(tmp_path / "p.csv")
        for slot in SLOTS:
            for axis, i in (("x", 0), ("y", 1)):
                assert df.loc[0, f"{slot}_{axis}_px"] == pytest.approx(auto["0"][slot][i], abs=1e-5)
        # the drag moved the head by the screen offset over the zoom, the rest stayed as proposed
        assert df.loc[6, "head_x_px"] == pytest.approx(auto["6"]["head"][0] + 30 / s, abs=1.0 / s)
        assert df.loc[6, "head_y_px"] == pytest.approx(auto["6"]["head"][1] + 20 / s, abs=1.0 / s)
        assert df.loc[6, "tail_x_px"] == pytest.approx(auto["6"]["tail"][0], abs=1e-5)
        for column in ("width1_x_px", "width1_y_px", "width2_x_px", "width2_y_px", "head_x_px", "head_y_px"):
            assert df.loc[12, column] == df.loc[6, column]  # copied
        assert np.isnan(df.loc[12, "tail_x_px"])  # deleted
        assert (df.loc[[0, 6, 12], "source"] == "manual").all()
        assert label(page, "progress") == "2 / 10 frames done"


def test_rows_of_an_automatic_file_show_low_quality_marks_and_q_goes_there(page, video, tmp_path):
    """A `track`-style points file (no sidecar, the same frames): low-quality rows are ringed
    in the frame strip, Q jumps to them, Space accepts a row as manual."""
    points = tmp_path / "track.csv"
    rows = []
    for k in range(N_FRAMES):
        t = targets(k)
        rows.append({"frame": k, "time_s": k / 10, "head_x_px": t["head"][0], "head_y_px": t["head"][1],
                     "mid_x_px": t["width1"][0], "mid_y_px": 60.0, "tail_x_px": t["tail"][0],
                     "tail_y_px": t["tail"][1], "width_px": 12.0, "source": "auto",
                     "quality": 0.2 if k in (2, 4) else 0.9})
    pd.DataFrame(rows).to_csv(points, index=False)
    with picker_serving(video, points) as srv:
        open_page(page, srv.url)
        classes = [page.locator(f"#strip > div:nth-child({i + 1})").get_attribute("class") for i in range(N_FRAMES)]
        assert ["low" in c for c in classes] == [False, False, True, False, True, False]
        assert all("auto" in c for c in classes)
        assert label(page, "progress") == "0 / 6 frames done"  # proposals are not done frames
        page.keyboard.press("q")
        assert label(page, "frame-label") == "frame 2 (3 of 6)"
        assert "low auto quality (0.20)" in label(page, "prompt")
        page.keyboard.press("Space")  # accepted as is: now manual, and on to frame 3
        assert label(page, "frame-label") == "frame 3 (4 of 6)"
        page.keyboard.press("q")
        assert label(page, "frame-label") == "frame 4 (5 of 6)"
        wait_saved(page)
        df = read_points(points)
        assert df.loc[2, "source"] == "manual" and df.loc[2, "quality"] == 1.0
        assert df.loc[2, "mid_x_px"] == pytest.approx(targets(2)["width1"][0]) and df.loc[2, "width_px"] == 12.0
        assert (df.drop(index=2)["source"] == "auto").all()  # untouched rows keep their source and quality
        assert df.loc[4, "quality"] == 0.2
        assert label(page, "progress") == "1 / 6 frames done"
