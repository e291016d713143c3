"""Decode-only vs decode+tracking speed on one 640x480 MJPG file, and peak RSS.

Run by hand: ``nice python benchmarks/bench_track.py [--frames 1000]``. Prints fps of
decoding alone and of decoding plus `detect_points`, measured in the same run, their
ratio, and the peak resident memory of the tracking run (a child process per size).
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _make(path: Path, n_frames: int):
    from fishtrack import pipeline

    pipeline.run_synth(path, preset="straight", seed=0,
                       options=[f"n_frames={n_frames}", "width_px=640", "height_px=480", "noise_std=2",
                                "speed_m_per_s=0.05"])


def _child(path: str):
    from fishtrack.io.video import open_video
    from fishtrack.points.auto import detect_points

    t0 = time.perf_counter()
    with open_video(path) as v:
        n = sum(1 for _ in v.iter_frames())
    t_dec = time.perf_counter() - t0
    t0 = time.perf_counter()
    with open_video(path) as v:
        pts = detect_points(v.iter_frames(), fps=v.fps)
    t_trk = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"n_frames": n, "decode_fps": n / t_dec, "track_fps": len(pts) / t_trk,
                      "ratio": (len(pts) / t_trk) / (n / t_dec), "peak_rss_mb": rss_mb,
                      "found": float(pts.head_x_px.notna().mean())}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, nargs="+", default=[1000])
    ap.add_argument("--child")
    a = ap.parse_args()
    if a.child:
        return _child(a.child)
    with tempfile.TemporaryDirectory() as tmp:
        for n in a.frames:
            path = Path(tmp) / f"bench_{n}.avi"
            _make(path, n)
            out = subprocess.run([sys.executable, __file__, "--child", str(path)], capture_output=True, text=True,
                                 check=True)
            print(out.stdout.strip())


if __name__ == "__main__":
    main()
