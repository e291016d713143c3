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
    srv.shutdown()
    thread.join(5)


if __name__ == "__main__":
    main(*sys.argv[1:])
