"""Picker latency, by hand: ``nice python benchmarks/bench_picker.py [VIDEO]``.

Serves VIDEO (default ``sample_videos/straight.avi``) on 50 selected frames and times,
over real HTTP on 127.0.0.1: a frame PNG in each view (first request = decode + encode,
then from the cache), a saved click (POST -> atomic rewrite of the points file + fsync),
and the auto proposals for the whole selection (background thread). Prints medians.
"""
from __future__ import annotations

import json
import statistics
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

from fishtrack.config import SelectionConfig
from fishtrack.picker.server import start_picker


def main(video="sample_videos/straight.avi"):
    tmp = Path(tempfile.mkdtemp(prefix="bench-picker-"))
    srv = start_picker(video, tmp / "points.csv", selection=SelectionConfig(step=1, end=49), port=0)
    thread = threading.Thread(target=srv.serve, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{srv.port}"

    def get(path):
        t = time.perf_counter()
        with urllib.request.urlopen(f"{base}{path}{'&' if '?' in path else '?'}token={srv.token}") as r:
            r.read()
        return time.perf_counter() - t

    def post(frame, rec):
        body = json.dumps({"frame": frame, "record": rec}).encode()
        req = urllib.request.Request(f"{base}/api/record", data=body,
                                     headers={"X-Fishtrack-Token": srv.token, "Content-Type": "application/json"})
        t = time.perf_counter()
        with urllib.request.urlopen(req) as r:
            r.read()
        return time.perf_counter() - t

    frames = srv.session.state.frames
    t0 = time.perf_counter()
    srv.session.start_auto()
    for view in ("raw", "edges", "background"):
        first = [get(f"/api/frame/{f}.png?view={view}") for f in frames[:20]]
        cached = [get(f"/api/frame/{f}.png?view={view}") for f in frames[:20]]
        print(f"{view:>10}: first {statistics.median(first) * 1e3:6.1f} ms (max {max(first) * 1e3:6.1f}), "
              f"cached {statistics.median(cached) * 1e3:5.1f} ms")
    saves = [post(f, {"width1": [100, 100], "width2": [100, 120], "head": [150, 110], "tail": [50, 110]})
             for f in frames]
    print(f"      save: {statistics.median(saves) * 1e3:6.1f} ms per click (max {max(saves) * 1e3:.1f})")
    while srv.session.auto_status == "running":
        time.sleep(0.1)
    print(f"      auto: {srv.session.auto_status} for {len(frames)} frames in {time.perf_counter() - t0:.1f} s "
          f"(background thread, started with the session)")
    browser_session(srv, video)
    srv.shutdown()
    thread.join(5)


def browser_session(srv, video):
    """A robot digitizes 50 frames in Chromium, clicking the synthetic truth: tool overhead per frame."""
    import os
    import shutil

    import pandas as pd
    from playwright.sync_api import sync_playwright

    from fishtrack.picker.state import width_points_from

    truth_csv = Path(video).with_name(Path(video).stem + ".truth.csv")
    if not truth_csv.exists():
        print("   browser: no truth file beside the video; skipped")
        return
    truth = pd.read_csv(truth_csv).set_index("frame")
    srv.session.state.records.clear()
    chromium = os.environ.get("FISHTRACK_CHROMIUM") or shutil.which("chromium")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1000, "height": 700})
        page.goto(srv.url)
        page.wait_for_selector("body[data-ready='1']")
        box = page.locator("#canvas").bounding_box()
        frames = srv.session.state.frames
        t0 = time.perf_counter()
        for f in frames:
            page.wait_for_function("() => window.fishtrackPicker.imageLoaded()")
            t = truth.loc[f]
            head, tail = (t.head_x_px, t.head_y_px), (t.tail_x_px, t.tail_y_px)
            w1, w2 = width_points_from((t.mid_x_px, t.mid_y_px), t.width_px, head, tail)
            for xy in (w1, w2, head, tail):
                sx, sy = page.evaluate(f"window.fishtrackPicker.toScr({xy[0]}, {xy[1]})")
                page.mouse.click(box["x"] + sx, box["y"] + sy)
        page.wait_for_function("() => document.getElementById('save-status').textContent === 'saved'")
        elapsed = time.perf_counter() - t0
        browser.close()
    done, total = srv.session.state.progress()
    print(f"   browser: {done}/{total} frames digitized by a robot in {elapsed:.1f} s "
          f"({elapsed / total * 1e3:.0f} ms per frame of tool time: 4 clicks, save, next frame shown)")


if __name__ == "__main__":
    main(*sys.argv[1:])
