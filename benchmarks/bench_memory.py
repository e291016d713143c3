"""Peak memory and throughput of ``fishtrack track`` against the clip's length.

Run by hand: ``python benchmarks/bench_memory.py [--frames 20000 200000 1000000]
[--checkpoint-every 1000] [--no-frame-check] [--keep DIR]``.

Each length is a 160x120 MJPG AVI made here: one lap of a fish circling the frame, rendered
by `fishtrack.synth` (1,000 frames, exact truth not needed), written again and again by
OpenCV's MJPG encoder. Each is tracked by `fishtrack.app.track.run_track` (what ``fishtrack
track`` runs, checkpoints included) in a child process of its own, which reports its peak
resident memory (``ru_maxrss``), its resident memory at the first and the last checkpoint
(the streaming part of the run: the per-frame measurements kept until the end), and the
frames per second over the first and the last 10 % of the frames (timed at the checkpoints).
The figures, one JSON line per length, then the growth per frame between the first and the
last length (of the peak, and of the peak less the resident memory after a 200-frame run in
the same process: imports, compiled kernels and OpenCV's buffers, which are the same at any
length). ``--no-frame-check`` tracks without the MJPG damaged-frame check, for its cost.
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

LAP_FRAMES = 1000


def _make(path: Path, n_frames: int) -> None:
    """A `n_frames` 160x120 MJPG: one rendered lap of a circling fish, repeated."""
    import cv2
    import numpy as np

    from fishtrack.app.synthetic import synth_scene
    from fishtrack.synth import scene as synth

    radius_m, fps = 0.12, 30.0
    speed = 2 * np.pi * radius_m / (LAP_FRAMES / fps)  # one lap in LAP_FRAMES frames
    scene = synth_scene("straight", options=[
        f"n_frames={LAP_FRAMES}", "width_px=160", "height_px=120", "px_per_m=200", "path=arc",
        f"turn_radius_m={radius_m}", f"speed_m_per_s={speed}", "ramp_s=0", "noise_std=2", "start_x_px=80",
        "start_y_px=96", "heading0_deg=0", "tail_beat_hz=2.1", "supersample=2"])
    lap = [cv2.cvtColor(frame, cv2.COLOR_RGB2BGR) for _, frame in synth.render(scene, rng=np.random.default_rng(0))]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (160, 120))
    for k in range(n_frames):
        writer.write(lap[k % LAP_FRAMES])
    writer.release()


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _child(path: str, out: str, every: int, n_frames: int, check_frames: bool) -> None:
    from fishtrack.app.track import run_track
    from fishtrack.config import SelectionConfig
    from fishtrack.io import checkpoint

    marks = []  # (frames done, time, RSS MB) at each checkpoint
    save = checkpoint.Checkpoint.save

    def timed_save(self, part, state):
        save(self, part, state)
        marks.append((int(state["next_frame"]), time.perf_counter(), _rss_mb()))

    checkpoint.Checkpoint.save = timed_save
    run_track(path, out_dir=out, selection=SelectionConfig(end=min(200, n_frames) - 1), checkpoint_every=0)
    rss_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # imports and kernels loaded
    t0 = time.perf_counter()
    run_track(path, out_dir=out, checkpoint_every=every, check_frames=check_frames)
    total_s = time.perf_counter() - t0

    def fps_between(lo, hi):
        inside = [m for m in marks if lo <= m[0] <= hi]
        return (inside[-1][0] - inside[0][0]) / (inside[-1][1] - inside[0][1]) if len(inside) > 1 else float("nan")

    print(json.dumps({"n_frames": n_frames, "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                                                                 / 1024, 1),
                      "rss_after_warmup_run_mb": round(rss_start, 1),
                      "rss_first_checkpoint_mb": round(marks[0][2], 1) if marks else None,
                      "rss_last_checkpoint_mb": round(marks[-1][2], 1) if marks else None,
                      "fps_first_10pct": round(fps_between(0, 0.1 * n_frames), 1),
                      "fps_last_10pct": round(fps_between(0.9 * n_frames, n_frames), 1),
                      "fps_whole_run": round(n_frames / total_s, 1), "total_s": round(total_s, 1),
                      "frame_check": check_frames}), flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[20000, 200000])
    parser.add_argument("--checkpoint-every", type=int, default=1000)
    parser.add_argument("--no-frame-check", dest="check_frames", action="store_false")
    parser.add_argument("--keep", help="folder for the videos (default: a temporary one)")
    parser.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(args.child[0], args.child[1], int(args.child[2]), int(args.child[3]), args.child[4] == "1")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        rows = []
        for n in args.frames:
            video = folder / f"circling_{n}.avi"
            if not video.exists():
                t0 = time.perf_counter()
                _make(video, n)
                print(f"# made {video.name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
            run = subprocess.run([sys.executable, __file__, "--child", str(video), str(folder / f"out_{n}"),
                                  str(args.checkpoint_every), str(n), str(int(args.check_frames))],
                                 capture_output=True, text=True, check=True)
            rows.append(json.loads(run.stdout.strip().splitlines()[-1]))
            print(json.dumps(rows[-1]), flush=True)
        if len(rows) > 1:
            first, last = rows[0], rows[-1]
            extra = last["n_frames"] - first["n_frames"]
            run_mb = [row["peak_rss_mb"] - row["rss_after_warmup_run_mb"] for row in (first, last)]
            print(json.dumps({"peak_rss_growth_mb": round(last["peak_rss_mb"] - first["peak_rss_mb"], 1),
                              "peak_rss_bytes_per_frame": round((last["peak_rss_mb"] - first["peak_rss_mb"])
                                                                * 2**20 / extra, 1),
                              "run_rss_growth_mb": round(run_mb[1] - run_mb[0], 1),
                              "run_rss_bytes_per_frame": round((run_mb[1] - run_mb[0]) * 2**20 / extra, 1)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
