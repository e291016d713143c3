"""Decode-only speed of fishtrack's video input on a 640x480 MJPG AVI.

The baseline the tracking benchmark is measured against. Writes a synthetic clip into a
temporary folder, then times, in the same run:

- ``cv2``: a bare ``cv2.VideoCapture.read()`` loop (BGR frames, no checks);
- ``iter_frames``: ``fishtrack.video.reader.Video.iter_frames()`` (RGB, frame-accurate,
  size-checked), the path every fishtrack stage reads through;
- ``iter_frames+gray``: the same plus ``rgb_to_gray`` (what edges / tracking need);
- ``edges``: plus ``log_edges`` on every frame (MATLAB ``edge(I, 'log')``, sigma 2).

Run by hand (it is not a test): ``nice python benchmarks/bench_decode.py [--frames 600]``.
Reports frames per second and the ratio to the bare OpenCV loop; best of ``--repeat``
interleaved runs.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from fishtrack.legacy.edges import log_edges
from fishtrack.video.reader import open_video, rgb_to_gray, write_video


def synthetic_frames(n_frames: int, width: int, height: int, seed: int = 0):
    """A dark ellipse crossing a textured, noisy background (compresses like lab video)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    background = (150 + 30 * np.sin(xx / 37.0) * np.cos(yy / 23.0)).astype(np.float32)
    for k in range(n_frames):
        cx = (0.1 + 0.8 * k / max(n_frames - 1, 1)) * width
        cy = height / 2 + 0.2 * height * np.sin(k / 15.0)
        body = ((xx - cx) / 60.0) ** 2 + ((yy - cy) / 15.0) ** 2 < 1
        gray = np.where(body, 50.0, background) + rng.normal(0, 4, (height, width))
        gray = np.clip(gray, 0, 255).astype(np.uint8)
        yield np.repeat(gray[..., None], 3, axis=2)


def time_cv2(path: Path) -> tuple[int, float]:
    t0 = time.perf_counter()
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    n = 0
    while True:
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    return n, time.perf_counter() - t0


def time_fishtrack(path: Path, work=None) -> tuple[int, float]:
    t0 = time.perf_counter()
    n = 0
    with open_video(path) as video:
        for _, frame in video.iter_frames():
            if work is not None:
                work(frame)
            n += 1
    return n, time.perf_counter() - t0


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--edge-frames", type=int, default=100, help="frames for the (slower) edges timing")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="fishtrack-bench-") as tmp:
        path = Path(tmp) / "bench.avi"
        t0 = time.perf_counter()
        write_video(path, synthetic_frames(args.frames, args.width, args.height), fps=30, codec="mjpg")
        size_mb = path.stat().st_size / 1e6
        print(f"wrote {args.frames} frames {args.width}x{args.height} MJPG ({size_mb:.1f} MB) "
              f"in {time.perf_counter() - t0:.1f} s")

        readers = {"cv2": lambda: time_cv2(path),
                   "iter_frames": lambda: time_fishtrack(path),
                   "iter_frames+gray": lambda: time_fishtrack(path, rgb_to_gray)}
        best = {name: float("inf") for name in readers}
        for _ in range(args.repeat):  # interleaved, so a load spike hits every reader alike
            for name, fn in readers.items():
                n, dt = fn()
                assert n == args.frames, f"{name} decoded {n} of {args.frames} frames"
                best[name] = min(best[name], dt)
        rows = {name: args.frames / dt for name, dt in best.items()}

        edge_path = Path(tmp) / "bench_edges.avi"
        write_video(edge_path, synthetic_frames(args.edge_frames, args.width, args.height), fps=30, codec="mjpg")
        n, dt = time_fishtrack(edge_path, lambda f: log_edges(rgb_to_gray(f)))
        rows["edges (sigma 2)"] = n / dt

    base = rows["cv2"]
    print(f"{'reader':>18}  {'frames/s':>9}  {'vs cv2':>7}")
    for name, fps in rows.items():
        print(f"{name:>18}  {fps:9.1f}  {fps / base:7.2f}")


if __name__ == "__main__":
    main()
