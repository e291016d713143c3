"""Decode-only vs decode+tracking speed on one 640x480 MJPG file, and peak RSS.

Run by hand: ``python benchmarks/bench_track.py [--frames 1000 20000] [--cores 1 2]
[--repeats 3] [--video FILE]``.
For each background mode ('clip': frames sampled across the clip, by seeking; 'warmup':
the first frames) and each core count (the child process pinned to that many cores;
OpenCV's own threads use a second one), prints
fps of decoding alone and of `pipeline.track_points` (decoding included), measured in
the same child process, their whole-run ratio, the steady per-frame ratio (without the
run's fixed costs: loading the compiled kernels, building the background) and that
process's peak resident memory. The process's one-off costs (imports, loading the
compiled kernels) are paid before timing and reported as ``process_one_off_s``; each
child times `--repeats` rounds of decode and tracking back to back and reports the
median ratio with its range. Decoding alone is `Video.iter_frames` as any reader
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
    from fishtrack.app import pipeline

    pipeline.run_synth(path, preset="straight", seed=0,
                       options=[f"n_frames={n_frames}", "width_px=640", "height_px=480", "noise_std=2",
                                "speed_m_per_s=0.05", "path=arc", "turn_radius_m=0.4", "px_per_m=353",
                                "start_x_px=320", "start_y_px=380", "heading0_deg=0"])


def _child(path: str, mode: str, cores: int, repeats: int):
    """Decode-only, then decode + tracking, on `cores` CPU cores of this process.

    The process's one-off costs (importing pandas and numba's registries, loading the
    compiled kernels: about a second, once per process however long the clip) are paid
    before timing, by tracking the first 20 frames, and reported apart. Each of
    `repeats` rounds then times the RGB decode, the grey decode and the tracking of the
    whole clip back to back (the tracking's own fixed costs, building the background,
    included); the median ratio is reported with the spread over the rounds, since this
    machine's speed drifts by tens of percent within minutes. Besides, the steady
    per-frame ratio: tracking the first fifth of the frames and then all of them, the
    difference of the two times over the difference of the frame counts is the cost of
    one more frame.
    """
    import os
    import statistics

    from fishtrack.app import pipeline
    from fishtrack.config import SelectionConfig, TrackConfig
    from fishtrack.video.reader import open_video

    if cores:
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[:cores]))
    config = TrackConfig(background=mode)
    t0 = time.perf_counter()
    pipeline.track_points(path, selection=SelectionConfig(end=19), config=config)
    one_off_s = time.perf_counter() - t0

    def decode_s(grey):
        t0 = time.perf_counter()
        with open_video(path, grey=grey) as v:
            n = sum(1 for _ in v.iter_frames())
        return n, time.perf_counter() - t0

    rounds = []
    for _ in range(repeats):
        n, t_dec = decode_s(False)
        n_grey, t_dec_grey = decode_s(True)
        t0 = time.perf_counter()
        pts = pipeline.track_points(path, selection=SelectionConfig(), config=config)
        t_trk = time.perf_counter() - t0
        rounds.append({"decode_fps": n / t_dec, "decode_grey_fps": n_grey / t_dec_grey,
                       "track_fps": len(pts) / t_trk, "t_dec": t_dec})
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    n_part = n // 5
    t0 = time.perf_counter()
    pipeline.track_points(path, selection=SelectionConfig(end=n_part - 1), config=config)
    t_part = time.perf_counter() - t0
    t0 = time.perf_counter()
    pipeline.track_points(path, selection=SelectionConfig(), config=config)
    t_all = time.perf_counter() - t0
    per_frame_s = (t_all - t_part) / (n - n_part)
    ratios = [r["track_fps"] / r["decode_fps"] for r in rounds]
    ratios_grey = [r["track_fps"] / r["decode_grey_fps"] for r in rounds]
    med = statistics.median
    print(json.dumps({"mode": mode, "cores": len(os.sched_getaffinity(0)), "n_frames": n, "rounds": repeats,
                      "decode_fps": round(med(r["decode_fps"] for r in rounds), 1),
                      "track_fps": round(med(r["track_fps"] for r in rounds), 1),
                      "ratio": round(med(ratios), 3), "ratio_min": round(min(ratios), 3),
                      "ratio_max": round(max(ratios), 3),
                      "decode_grey_fps": round(med(r["decode_grey_fps"] for r in rounds), 1),
                      "ratio_vs_grey_decode": round(med(ratios_grey), 3),
                      "steady_track_ms_per_frame": round(1e3 * per_frame_s, 3),
                      "steady_decode_ms_per_frame": round(1e3 * med(r["t_dec"] for r in rounds) / n, 3),
                      "steady_ratio": round(med(r["t_dec"] for r in rounds) / n / per_frame_s, 3),
                      "fixed_s": round(t_all - n * per_frame_s, 2), "process_one_off_s": round(one_off_s, 2),
                      "peak_rss_mb": round(rss_mb, 1), "found": float(pts.head_x_px.notna().mean())}))


def _child_workers(path: str, workers: list[int]):
    """`track_points` on the same file with each worker count, in one process: fps and
    the speed-up over the first count, and the largest point difference from it."""
    import numpy as np

    from fishtrack.app import pipeline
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
    ap.add_argument("--repeats", type=int, default=3, help="timed rounds per child (median reported)")
    ap.add_argument("--video", type=Path,
                    help="benchmark this file instead of generating one per --frames (e.g. your own footage)")
    ap.add_argument("--child")
    ap.add_argument("--mode", default="clip")
    ap.add_argument("--child-workers", action="store_true")
    a = ap.parse_args()
    if a.child:
        if a.child_workers:
            return _child_workers(a.child, a.workers)
        return _child(a.child, a.mode, a.cores[0], a.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        for n in ([None] if a.video else a.frames):
            if a.video:
                if not a.video.is_file():
                    ap.error(f"--video {a.video}: no such file")
                path = a.video
            else:
                path = Path(tmp) / f"bench_{n}.avi"
                _make(path, n)
            for mode in a.modes:
                for cores in a.cores:
                    out = subprocess.run([sys.executable, __file__, "--child", str(path), "--mode", mode,
                                          "--cores", str(cores), "--repeats", str(a.repeats)],
                                         capture_output=True, text=True, check=True)
                    print(out.stdout.strip(), flush=True)
            if a.workers:
                out = subprocess.run([sys.executable, __file__, "--child", str(path), "--child-workers",
                                      "--workers", *map(str, a.workers)], capture_output=True, text=True, check=True)
                print(out.stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
