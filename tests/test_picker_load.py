"""The picker under load and misuse: a real server, raw HTTP from many threads, and a real
browser (headless Chromium) clicking fast, in two tabs, and from a foreign page.

Truth is what was sent or clicked: every record's exact pixel coordinates are known, so
the points file must hold exactly the last one of each frame.
"""
from __future__ import annotations

import concurrent.futures
import http.client
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from browsers import HAVE_BROWSER, SKIP_REASON, launched_chromium
from servers import picker_serving

from fishtrack.video.reader import write_video

needs_browser = pytest.mark.skipif(not HAVE_BROWSER, reason=SKIP_REASON)

W, H, N_FRAMES = 160, 120, 250


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    """250 plain frames (what they show does not matter here), lossless."""
    path = tmp_path_factory.mktemp("picker_load") / "plain.avi"
    frames = (np.full((H, W, 3), 120 + (k % 7) * 10, np.uint8) for k in range(N_FRAMES))
    write_video(path, frames, fps=25.0, codec="ffv1")
    return path


@pytest.fixture()
def server(video, tmp_path):
    with picker_serving(video, tmp_path / "points.csv") as srv:
        yield srv


def request(srv, method, path, body=None, *, headers=None):
    """(status, parsed JSON or text) of one request on its own connection.

    A body over the server's limit is announced (Content-Length) but not sent: the server
    answers from the headers and closes, so sending it would race that close."""
    conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=30)
    hdrs = {"X-Fishtrack-Token": srv.token, "Content-Type": "application/json", **(headers or {})}
    if body is not None and len(body) > 64 * 1024:
        conn.putrequest(method, path)
        for key, value in {**hdrs, "Content-Length": str(len(body))}.items():
            conn.putheader(key, value)
        conn.endheaders()
    else:
        conn.request(method, path, body=body, headers=hdrs)
    resp = conn.getresponse()
    text = resp.read()
    conn.close()
    try:
        return resp.status, json.loads(text)
    except json.JSONDecodeError:
        return resp.status, text.decode()


def record(k: int, n: int) -> dict:
    """The n-th record sent for frame k: exact quarter-pixel coordinates, distinct for every (k, n)."""
    x = 20 + (n % 80) + 0.25 * (k % 4)
    return {"width1": [x, 40.0], "width2": [x, 80.5], "head": [x + 30, 60.0], "tail": [x - 15, 60.75]}


def plain_points(path) -> pd.DataFrame:
    return pd.read_csv(path).set_index("frame")  # plain pandas, not fishtrack's reader


# -- raw HTTP -------------------------------------------------------------------------------------
def test_1000_posts_from_8_threads_are_all_saved(server):
    """8 clients, each owning 5 frames, send 125 records each as fast as the server answers."""
    frames_of = {c: list(range(c * 5, c * 5 + 5)) for c in range(8)}
    last = {}

    def client(c):
        answers = []
        for n in range(125):
            k = frames_of[c][n % 5]
            answers.append(request(server, "POST", "/api/record", json.dumps({"frame": k, "record": record(k, n)})))
            last[k] = record(k, n)
        return answers

    with concurrent.futures.ThreadPoolExecutor(8) as pool:
        answers = [a for part in pool.map(client, range(8)) for a in part]
    assert len(answers) == 1000
    assert all(code == 200 and body["ok"] for code, body in answers), {a[0] for a in answers}
    df = plain_points(server.session.points_path)
    assert len(df) == N_FRAMES
    for k, rec in last.items():
        row = df.loc[k]
        for slot in ("head", "tail"):
            assert (row[f"{slot}_x_px"], row[f"{slot}_y_px"]) == tuple(rec[slot]), (k, slot)
    assert df.loc[40:, "head_x_px"].isna().all()
    assert server.last_error is None


@pytest.mark.parametrize("body, headers, status, message", [
    (b"x" * (1 << 20), {}, 413, "expected at most"),  # 1 MB announced
    (b'{"frame": 3, "record": {"head": [1, 2]', {}, 400, "not valid JSON"),
    (b"\xff\xfe\x00garbage", {}, 400, "not valid JSON"),
    (b"[1, 2, 3]", {}, 400, 'expected {"frame": F, "record": {...}}'),
    (json.dumps({"frame": 3, "record": {"head": [1e308 * 10, 2]}}).encode(), {}, 400, "frame 3"),
])
def test_oversized_or_malformed_bodies_are_4xx_and_the_file_is_untouched(server, body, headers, status, message):
    path = server.session.points_path
    assert request(server, "POST", "/api/record", json.dumps({"frame": 3, "record": record(3, 0)}))[0] == 200
    before = path.read_bytes()
    code, answer = request(server, "POST", "/api/record", body, headers=headers)
    assert code == status and message in answer["error"], (code, answer)
    assert path.read_bytes() == before
    assert request(server, "GET", "/api/state")[0] == 200  # and it keeps serving
    assert server.last_error is None


def test_a_second_tab_is_refused_until_the_first_falls_silent(server):
    """Pages name themselves (X-Fishtrack-Client); the first keeps the session while it is open."""
    server.session.tab.timeout_s = 1.0
    path = server.session.points_path
    tab_a, tab_b = {"X-Fishtrack-Client": "tab-a"}, {"X-Fishtrack-Client": "tab-b"}
    assert request(server, "GET", "/api/session", headers=tab_a)[0] == 200
    before = path.read_bytes()
    code, answer = request(server, "POST", "/api/record", json.dumps({"frame": 1, "record": record(1, 0)}),
                           headers=tab_b)
    assert code == 409 and "open in another picker tab" in answer["error"]
    assert request(server, "GET", "/api/ping", headers=tab_b)[0] == 409
    assert path.read_bytes() == before
    assert request(server, "GET", "/api/ping", headers=tab_a)[0] == 200  # A's heartbeat keeps it
    time.sleep(1.2)  # A is closed: silent for longer than the timeout
    assert request(server, "POST", "/api/record", json.dumps({"frame": 1, "record": record(1, 0)}),
                   headers=tab_b)[0] == 200
    assert request(server, "GET", "/api/ping", headers=tab_a)[0] == 409  # B has it now
    # scripts (no client header) are not tabs, and are not refused
    assert request(server, "POST", "/api/record", json.dumps({"frame": 2, "record": record(2, 0)}))[0] == 200
    assert plain_points(path).loc[1, "head_x_px"] == record(1, 0)["head"][0]


# -- a real browser --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    if not HAVE_BROWSER:
        pytest.skip(SKIP_REASON)
    yield from launched_chromium()


@pytest.fixture()
def context(browser):
    ctx = browser.new_context(viewport={"width": 960, "height": 720}, device_scale_factor=1)
    errors = []
    ctx.on("page", lambda pg: pg.on("pageerror", lambda e: errors.append(str(e))))
    yield ctx
    ctx.close()
    assert not errors, errors


def open_page(page, url):
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=15000)


def wait_saved(page, timeout=60000):
    page.wait_for_function("() => document.getElementById('save-status').textContent === 'saved'", timeout=timeout)


def click_pixel(page, x, y):
    """A click at the centre of image pixel (x, y), through the page's own image-to-screen map."""
    sx, sy = page.evaluate(f"() => window.fishtrackPicker.toScr({x}, {y})")
    box = page.locator("#canvas").bounding_box()
    page.mouse.click(box["x"] + sx, box["y"] + sy)


def targets(k: int) -> dict:
    """Whole-pixel clicks of frame k, far enough apart on screen that none picks up another."""
    x = 40 + k % 50
    return {"width1": (x, 20), "width2": (x, 100), "head": (x + 60, 60), "tail": (x - 30, 60)}


@needs_browser
@pytest.mark.browser
def test_1000_rapid_clicks_in_the_browser_lose_none(context, server):
    """250 frames x 4 clicks, no wait between them (the page moves on after each tail)."""
    page = context.new_page()
    open_page(page, server.url)
    for k in range(N_FRAMES):
        page.wait_for_function(f"() => window.fishtrackPicker.frame() === {k}", timeout=10000)
        for slot in ("width1", "width2", "head", "tail"):
            click_pixel(page, *targets(k)[slot])
    wait_saved(page)
    df = plain_points(server.session.points_path)
    assert len(df) == N_FRAMES and (df["source"] == "manual").all()
    # each click within its own pixel (the targets of neighbouring frames are a pixel apart,
    # so a click saved to the wrong frame or lost would show); sub-pixel exactness is
    # test_picker_browser's
    for k in range(N_FRAMES):
        t = targets(k)
        row = df.loc[k]
        for slot in ("head", "tail"):
            got = np.array([row[f"{slot}_x_px"], row[f"{slot}_y_px"]])
            assert np.abs(got - t[slot]).max() < 0.5, (k, slot, got)
        assert abs(row.mid_x_px - t["width1"][0]) < 0.5 and abs(row.mid_y_px - 60.0) < 0.5, k
    assert server.last_error is None


@needs_browser
@pytest.mark.browser
def test_a_second_tab_is_read_only_and_takes_over_when_the_first_closes(context, server):
    server.session.tab.timeout_s = 4.0  # above the page's 3 s heartbeat
    first = context.new_page()
    open_page(first, server.url)
    click_pixel(first, *targets(0)["width1"])
    wait_saved(first)
    second = context.new_page()
    second.goto(server.url)
    second.wait_for_selector("body[data-readonly='1']", timeout=10000)
    assert "open in another picker tab" in second.locator("#banner").inner_text()
    first.wait_for_timeout(5000)  # the first tab's heartbeat keeps the session
    assert second.evaluate("() => document.body.dataset.ready") is None
    before = server.session.points_path.read_bytes()
    first.close()
    second.wait_for_selector("body[data-ready='1']", timeout=15000)  # took over
    assert server.session.points_path.read_bytes() == before
    width1 = second.evaluate("() => window.fishtrackPicker.getRec(0).width1")  # the first tab's click
    assert np.abs(np.array(width1) - targets(0)["width1"]).max() < 0.5
    click_pixel(second, *targets(0)["width2"])
    wait_saved(second)
    row = plain_points(server.session.points_path).loc[0]
    assert abs(row.mid_x_px - targets(0)["width1"][0]) < 0.5 and abs(row.mid_y_px - 60.0) < 0.5


class _ForeignPage(BaseHTTPRequestHandler):
    """Another site the user has open: its page posts a form at the picker, token and all."""

    target = ""

    def do_GET(self):
        body = (f"<form id=f method=POST enctype=text/plain action='{self.target}'>"
                "<input name='{\"frame\": 0, \"record\": {\"head\": [5, 5]}, \"x\": \"' value='\"}'></form>"
                "<script>document.getElementById('f').submit()</script>").encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


@needs_browser
@pytest.mark.browser
def test_a_cross_origin_form_post_from_a_real_page_is_refused(context, server):
    path = server.session.points_path
    before = path.read_bytes()
    _ForeignPage.target = f"http://127.0.0.1:{server.port}/api/record?token={server.token}"
    foreign = ThreadingHTTPServer(("127.0.0.1", 0), _ForeignPage)
    threading.Thread(target=foreign.serve_forever, daemon=True).start()
    try:
        page = context.new_page()
        with page.expect_response(lambda r: "/api/record" in r.url, timeout=15000) as answer:
            page.goto(f"http://localhost:{foreign.server_address[1]}/")
        assert answer.value.status == 403
    finally:
        foreign.shutdown()
    assert path.read_bytes() == before
