"""Speed of `fishtrack overlay` against decoding alone, on synthetic MJPG AVIs (or clips given).

Times, in the same run, best of ``--repeat`` rounds, each round running every case once
in turn (so a burst of load on the shared machine hits all cases alike), after a warm-up
(one decode, and the ``ffmpeg -encoders`` query a process makes once):

- ``decode``: ``Video.iter_frames()`` over the clip (fishtrack's frame-accurate read, with
  its damaged-frame check, as ``track`` reads: the reference);
- ``decode, no check``: the same without the check (``check_frames=False``), as the
  overlay reads (the floor);
- ``decode+draw``: the floor plus `fishtrack.report.overlay.draw_points` on every frame;
- ``overlay .mp4``: `fishtrack.app.overlay.run_overlay` end to end (decode, draw, encode,
  atomic rename), with ffmpeg (H.264, encoded in ffmpeg's process);
- ``opencv .mp4``: the same without ffmpeg (``FISHTRACK_FFMPEG`` naming no program):
  OpenCV's mp4v writer, the fallback;
- ``overlay .avi``: to MJPG, OpenCV's writer.

Each time comes with its CPU time (all threads, and ffmpeg's, also shown alone): wall
time over decoding's is the figure that counts, CPU time shows what it would be on a
busy machine (where no second core is free, the overlay cannot beat its own decoding
plus encoding). The load average is printed before and after each clip's rounds.

Points are a straight line of head / mid / tail on every frame. Run by hand (it is not a
test): ``nice python benchmarks/bench_overlay.py [--sizes 160x120,640x480] [--frames 600]
[--video CLIP ...]``. Prints frames per second and each time's ratio to decoding.
"""
from __future__ import annotations

import argparse
import functools
import os
import resource
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.bench_decode import synthetic_frames
from fishtrack.app.overlay import run_overlay
from fishtrack.io.tables import write_points_csv
from fishtrack.report.overlay import overlay_frames
from fishtrack.video.ffmpeg_writer import FFMPEG_ENV, ffmpeg_encoders, find_ffmpeg
from fishtrack.video.reader import open_video, write_video


def line_points(n_frames: int, width: int, height: int) -> pd.DataFrame:
    frames = np.arange(n_frames)
    x = (0.1 + 0.8 * frames / max(n_frames - 1, 1)) * width
    y = height / 2 + 0.2 * height * np.sin(frames / 15.0)
    return pd.DataFrame({"frame": frames, "time_s": np.nan, "head_x_px": x + 60, "head_y_px": y, "mid_x_px": x,
                         "mid_y_px": y, "tail_x_px": x - 60, "tail_y_px": y, "width_px": 30.0, "source": "auto",
                         "quality": 0.9})


def cpu_s() -> tuple[float, float]:
    """CPU seconds of this process (all threads) and of its finished children (ffmpeg)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time(), children.ru_utime + children.ru_stime


def timed(fn) -> tuple[float, float, float]:
    """(wall seconds, CPU seconds, of which ffmpeg's) of ``fn()``."""
    t0, (own0, child0) = time.perf_counter(), cpu_s()
    fn()
    own, child = cpu_s()
    return time.perf_counter() - t0, own - own0 + child - child0, child - child0


def without_ffmpeg(fn):
    def run():
        os.environ[FFMPEG_ENV] = "/nonexistent/ffmpeg"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fn()
        finally:
            del os.environ[FFMPEG_ENV]
    return run


def bench_clip(video: Path, tmp: Path, repeat: int, name: str) -> None:
    with open_video(video) as v:
        n = v.count_frames()
        height, width = v.frame_shape[:2]
    points = line_points(n, width, height)
    points_csv = write_points_csv(points, tmp / "points.csv")

    def decode(check_frames=True):
        with open_video(video, check_frames=check_frames) as v:
            for _ in v.iter_frames():
                pass

    def draw():
        with open_video(video, check_frames=False) as v:
            for _ in overlay_frames(v.iter_frames(), points, fps=v.fps, in_place=True):
                pass

    def overlay(suffix):
        return lambda: run_overlay(video, points_path=points_csv, out=tmp / f"o{suffix}")

    runs = {"decode": decode, "decode, no check": functools.partial(decode, False), "decode+draw": draw,
            "overlay .mp4": overlay(".mp4"), "opencv .mp4": without_ffmpeg(overlay(".mp4")),
            "overlay .avi": overlay(".avi")}
    times = {case: [] for case in runs}
    decode()  # warm: the frame check's compiled kernels load on first use
    if find_ffmpeg():
        ffmpeg_encoders(find_ffmpeg())  # warm: asked once a process (`overlay_codec`)
    load_before = os.getloadavg()[0]
    for _ in range(repeat):
        for case, fn in runs.items():
            times[case].append(timed(fn))
    best = {case: min(t) for case, t in times.items()}  # the fastest round by wall time
    print(f"{name}: {n} frames of {width}x{height}; load average {load_before:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after, on {os.cpu_count()} cores")
    wall0, cpu0, _ = best["decode"]
    for case, (wall, cpu, child) in best.items():
        print(f"  {case:>14}: {n / wall:7.0f} frames/s  wall {wall / wall0:.2f} x decode, CPU {cpu / cpu0:.2f} x "
              f"decode's ({1e3 * cpu / n:.2f} ms a frame" + (f", ffmpeg {1e3 * child / n:.2f})" if child else ")"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--sizes", default="160x120,640x480", help="synthetic clips' WIDTHxHEIGHT, comma-separated")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--video", nargs="*", default=[], help="clips to use instead of the synthetic ones")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        clips = [(Path(v), Path(v).name) for v in args.video]
        if not clips:
            for size in args.sizes.split(","):
                width, height = (int(s) for s in size.split("x"))
                path = write_video(tmp / f"clip_{size}.avi", synthetic_frames(args.frames, width, height), fps=30.0)
                clips.append((path, f"synthetic {size}"))
        for video, name in clips:
            bench_clip(video, tmp, args.repeat, name)


if __name__ == "__main__":
    main()
