"""Speed of `fishtrack overlay` against decoding alone, on a 640x480 MJPG AVI (or a clip given).

Times, in the same run, best of ``--repeat`` interleaved runs:

- ``decode``: ``Video.iter_frames()`` over the clip (the floor: fishtrack's frame-accurate read);
- ``decode+draw``: plus `fishtrack.report.overlay.draw_points` on every frame;
- ``overlay mp4v`` / ``overlay mjpg``: `fishtrack.app.overlay.run_overlay` end to end (decode,
  draw, encode, atomic rename) to .mp4 and .avi.

Points are a straight line of head / mid / tail on every frame. Run by hand (it is not a
test): ``nice python benchmarks/bench_overlay.py [--frames 600] [--video CLIP]``. Prints
frames per second and each time's ratio to decoding.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.bench_decode import synthetic_frames
from fishtrack.app.overlay import run_overlay
from fishtrack.io.tables import write_points_csv
from fishtrack.report.overlay import overlay_frames
from fishtrack.video.reader import open_video, write_video


def line_points(n_frames: int, width: int, height: int) -> pd.DataFrame:
    frames = np.arange(n_frames)
    x = (0.1 + 0.8 * frames / max(n_frames - 1, 1)) * width
    y = height / 2 + 0.2 * height * np.sin(frames / 15.0)
    return pd.DataFrame({"frame": frames, "time_s": np.nan, "head_x_px": x + 60, "head_y_px": y, "mid_x_px": x,
                         "mid_y_px": y, "tail_x_px": x - 60, "tail_y_px": y, "width_px": 30.0, "source": "auto",
                         "quality": 0.9})


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--video", default=None, help="a clip to use instead of the synthetic one")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = Path(args.video) if args.video else write_video(tmp / "clip.avi", synthetic_frames(args.frames, 640,
                                                                                                   480), fps=30.0)
        with open_video(video) as v:
            n = v.count_frames()
            height, width = v.frame_shape[:2]
        points = line_points(n, width, height)
        points_csv = write_points_csv(points, tmp / "points.csv")

        def decode():
            with open_video(video) as v:
                for _ in v.iter_frames():
                    pass

        def draw():
            with open_video(video) as v:
                for _ in overlay_frames(v.iter_frames(), points, fps=v.fps):
                    pass

        runs = {"decode": decode, "decode+draw": draw,
                "overlay mp4v": lambda: run_overlay(video, points_path=points_csv, out=tmp / "o.mp4"),
                "overlay mjpg": lambda: run_overlay(video, points_path=points_csv, out=tmp / "o.avi")}
        best = {name: min(timed(fn) for _ in range(args.repeat)) for name, fn in runs.items()}
    print(f"{video.name if args.video else 'synthetic'}: {n} frames of {width}x{height}")
    for name, seconds in best.items():
        print(f"  {name:>14}: {n / seconds:7.0f} frames/s  ({seconds / best['decode']:.2f} x decode)")


if __name__ == "__main__":
    main()
