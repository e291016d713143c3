"""Decode-only vs decode+tracking speed on one 640x480 MJPG file, and peak RSS.

Run by hand: ``python benchmarks/bench_track.py [--frames 1000 20000] [--cores 1 2]``.
For each background mode ('clip': frames sampled across the clip, by seeking; 'warmup':
the first frames) and each core count (the child process pinned to that many cores;
OpenCV's own threads use a second one), prints
fps of decoding alone and of `pipeline.track_points` (decoding included), measured in
the same child process, their whole-run ratio, the steady per-frame ratio (without the
run's fixed costs: loading the compiled kernels, building the background) and that
process's peak resident memory. Decoding alone is `Video.iter_frames` as any reader
gets the frames (RGB); the tracker decodes grey footage grey (an MJPG's JPEG luma), so
the grey decode's fps and the ratio against it are given too. Then `track_points` with ``--workers`` counts (default 1
and 2) on the same file, in one child process: frames per second, speed-up over the
first count, and how far the points are from the first count's (the chunks restart the
selective background refresh at a seam).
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
    """A fish of 88 px (18 px wide) circling the middle of a 640x480 frame, 1,500 frames a
    lap, so that every length has the same fish in view throughout (a straight path
    scaled to fit 20,000 frames gave a 5 px fish)."""
    from fishtrack import pipeline

    pipeline.run_synth(path, preset="straight", seed=0,
                       options=[f"n_frames={n_frames}", "width_px=640", "height_px=480", "noise_std=2",
                                "speed_m_per_s=0.05", "path=arc", "turn_radius_m=0.4", "px_per_m=353",
                                "start_x_px=320", "start_y_px=380", "heading0_deg=0"])


def _child(path: str, mode: str, cores: int):
    """Decode-only, then decode + tracking, on `cores` CPU cores of this process.

    Besides the whole-run ratio (which includes the fixed costs of a run: loading the
    compiled kernels, building the background), the steady per-frame ratio: tracking
    the first fifth of the frames and then all of them, the difference of the two
    times over the difference of the frame counts is the cost of one more frame.
    """
    import os

    from fishtrack import pipeline
    from fishtrack.config import SelectionConfig, TrackConfig
    from fishtrack.io.video import open_video

    if cores:
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[:cores]))
    t0 = time.perf_counter()
    with open_video(path) as v:
        n = sum(1 for _ in v.iter_frames())
    t_dec = time.perf_counter() - t0
    t0 = time.perf_counter()
    with open_video(path, grey=True) as v:
        n_grey = sum(1 for _ in v.iter_frames())
    t_dec_grey = time.perf_counter() - t0
    config = TrackConfig(background=mode)
    t0 = time.perf_counter()
    pts = pipeline.track_points(path, selection=SelectionConfig(), config=config)
    t_trk = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    n_part = n // 5
    t0 = time.perf_counter()
    pipeline.track_points(path, selection=SelectionConfig(end=n_part - 1), config=config)
    t_part = time.perf_counter() - t0
    t0 = time.perf_counter()
    pipeline.track_points(path, selection=SelectionConfig(), config=config)
    t_all = time.perf_counter() - t0
    per_frame_s = (t_all - t_part) / (n - n_part)
    print(json.dumps({"mode": mode, "cores": len(os.sched_getaffinity(0)), "n_frames": n,
                      "decode_fps": round(n / t_dec, 1), "track_fps": round(len(pts) / t_trk, 1),
                      "ratio": round((len(pts) / t_trk) / (n / t_dec), 3),
                      "decode_grey_fps": round(n_grey / t_dec_grey, 1),
                      "ratio_vs_grey_decode": round((len(pts) / t_trk) / (n_grey / t_dec_grey), 3),
                      "steady_track_ms_per_frame": round(1e3 * per_frame_s, 3),
                      "steady_decode_ms_per_frame": round(1e3 * t_dec / n, 3),
                      "steady_ratio": round((t_dec / n) / per_frame_s, 3),
                      "fixed_s": round(t_all - n * per_frame_s, 2),
                      "peak_rss_mb": round(rss_mb, 1), "found": float(pts.head_x_px.notna().mean())}))


def _child_workers(path: str, workers: list[int]):
    """`track_points` on the same file with each worker count, in one process: fps and
    the speed-up over the first count, and the largest point difference from it."""
    import numpy as np

    from fishtrack import pipeline
    from fishtrack.config import SelectionConfig

    # the process's one-off costs (imports, loading the compiled kernels) before timing,
    # or the first count would carry them alone
    pipeline.track_points(path, selection=SelectionConfig(end=20))
    base = None
    for w in workers:
        t0 = time.perf_counter()
        diag: dict = {}
        pts = pipeline.track_points(path, selection=SelectionConfig(), workers=w, diagnostics=diag)
        t = time.perf_counter() - t0
        xy = pts[["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px"]].to_numpy(float)
        if base is None:
            base = (t, xy)
        same_nan = bool(np.array_equal(np.isnan(xy), np.isnan(base[1])))
        diff = np.abs(xy - base[1])
        print(json.dumps({"workers": w, "chunks": diag.get("workers", 1), "n_frames": len(pts),
                          "track_fps": round(len(pts) / t, 1), "speedup": round(base[0] / t, 2),
                          "same_missing_frames": same_nan,
                          "max_diff_px": float(np.nanmax(diff)) if np.isfinite(diff).any() else 0.0,
                          "median_diff_px": float(np.nanmedian(diff)) if np.isfinite(diff).any() else 0.0}),
              flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, nargs="+", default=[1000])
    ap.add_argument("--modes", nargs="+", default=["clip", "warmup"])
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2],
                    help="worker counts compared on the same file ('clip' mode); empty to skip")
    ap.add_argument("--cores", type=int, nargs="+", default=[1, 2],
                    help="CPU cores each decode-vs-track child may use (0: all)")
    ap.add_argument("--child")
    ap.add_argument("--mode", default="clip")
    ap.add_argument("--child-workers", action="store_true")
    a = ap.parse_args()
    if a.child:
        if a.child_workers:
            return _child_workers(a.child, a.workers)
        return _child(a.child, a.mode, a.cores[0])
    with tempfile.TemporaryDirectory() as tmp:
        for n in a.frames:
            path = Path(tmp) / f"bench_{n}.avi"
            _make(path, n)
            for mode in a.modes:
                for cores in a.cores:
                    out = subprocess.run([sys.executable, __file__, "--child", str(path), "--mode", mode,
                                          "--cores", str(cores)], capture_output=True, text=True, check=True)
                    print(out.stdout.strip(), flush=True)
            if a.workers:
                out = subprocess.run([sys.executable, __file__, "--child", str(path), "--child-workers",
                                      "--workers", *map(str, a.workers)], capture_output=True, text=True, check=True)
                print(out.stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
