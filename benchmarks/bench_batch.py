"""Batch throughput, long-trial memory and speed, and a projection to a 1,000-trial archive.

Run by hand (CPU-heavy; on a shared machine use ``nice``)::

    nice python benchmarks/bench_batch.py                 # everything (about 10 minutes)
    nice python benchmarks/bench_batch.py --skip-long     # only the 8-trial batch
    nice python benchmarks/bench_batch.py --long-frames 2000

1. ``batch`` over 8 synthetic trials (320x240, 90-120 frames, straight / arc / s-curve
   presets, full analysis with report) with 1 worker, then with 2 workers, measured in
   the same run: wall time and speed-up.
2. One long trial, 20,000 frames of 320x240 MJPG (a fish beating its tail in place, as
   in a flume; a rendered 2-beat loop repeated): decode-only versus the full analysis
   (``analyze --no-report``) on the same file, each in its own child process: frames per
   second and peak resident memory (``ru_maxrss`` of that child), plus the same analysis
   on the first tenth of the file to show memory does not grow with length.
3. The projection, on paper, of hours for 1,000 trials on a 16-core machine and on a
   10-node Dask cluster from the measured per-frame and per-trial costs.
4. Spare processes for long trials: one long trial alone (``--chunk-frames``, 3000, and a
   short one of 600 frames) through ``batch --workers 1`` and ``--workers 2`` (the rule
   gives it both processes: chunked tracking), and the mixed case, that long trial with
   4 short ones, at 1 worker, at 2 workers by the rule, and at 2 workers with one
   process per trial (an analysis without a ``workers`` parameter, which the batch never
   chunks). From the same runs: the per-frame cost, the per-trial and the chunking
   overheads in frames (the constants of `fishtrack.app.batch.trial_time_frames`).
   ``--only-chunk`` runs this part alone.

Prints one JSON object; the README's batch section quotes it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _render_trials(folder: Path, n: int) -> list[Path]:
    from fishtrack.app import pipeline

    presets = ["straight", "arc", "s-curve"]
    paths = []
    for i in range(n):
        path = folder / f"trial{i}.avi"
        pipeline.run_synth(path, preset=presets[i % 3], seed=i, options=["width_px=320", "height_px=240"])
        paths.append(path)
    return paths


def one_process_analyze(video, *, out_dir, selection, calibration, bias, make_report, trial_name, progress):
    """The default analysis without a ``workers`` parameter: the batch runs it in one process."""
    from fishtrack.app import pipeline

    pipeline.run_analyze(video, out_dir=out_dir, selection=selection, calibration=calibration, bias=bias,
                         make_report=make_report, trial_name=trial_name, progress=progress)


def _batch(videos, out: Path, workers: int, analyze=None) -> float:
    from fishtrack.app import pipeline

    started = time.perf_counter()
    n_failed = pipeline.run_batch(videos, out_dir=out, workers=workers, force=True, _analyze=analyze)
    elapsed = time.perf_counter() - started
    if n_failed:
        raise SystemExit(f"{n_failed} trial(s) failed: see {out / 'failures.json'}")
    return elapsed


def _render_long(path: Path, n_frames: int):
    import numpy as np

    from fishtrack.synth import scene as synth
    from fishtrack.video.reader import write_video

    scene = synth.parse_options(["speed_m_per_s=0", "ramp_s=0", "n_frames=30", "width_px=320", "height_px=240",
                                 "noise_std=2"], synth.get_preset("straight"))
    loop = [frame for _, frame in synth.render(scene, rng=np.random.default_rng(0))]  # 2 beats at 2 Hz, 30 fps
    write_video(path, (loop[i % len(loop)] for i in range(n_frames)), fps=30.0, codec="mjpg")


_CHILD = """
import json, sys, time, warnings
warnings.simplefilter("ignore")
mode, video, out, end = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
started = time.perf_counter()
if mode == "decode":
    from fishtrack.video.reader import open_video
    with open_video(video) as v:
        n = sum(1 for _ in v.iter_frames(end=end))
else:
    from fishtrack.app import pipeline
    from fishtrack.config import SelectionConfig
    from fishtrack.io.tables import read_json
    pipeline.run_analyze(video, out_dir=out, make_report=False, selection=SelectionConfig(end=end))
    n = read_json(out + "/summary.json")["n_frames"]
print(json.dumps({"n_frames": n, "seconds": time.perf_counter() - started}))
"""


def _child(mode: str, video: Path, out: Path, end: int) -> dict:
    """Run one measurement in a fresh process; its own peak RSS from wait4."""
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, mode, str(video), str(out), str(end)],
                            stdout=subprocess.PIPE, text=True)
    stdout = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{mode} child failed ({proc.returncode})")
    result = json.loads(stdout)
    result["fps"] = result["n_frames"] / result["seconds"]
    result["peak_rss_mb"] = usage.ru_maxrss / 1024
    return result


def _chunking(tmp: Path, short_videos, long_frames: int, repeats: int) -> dict:
    """Part 4: long trials through the batch at 1 and 2 workers, alone and with short ones.

    After a warm-up batch (the fork server's start and imports), each configuration runs
    `repeats` times, interleaved, and its fastest time counts (the machine is shared).
    """
    from fishtrack.io.tables import read_json

    _batch(short_videos[:1], tmp / "warm_up", workers=2)
    runs = {}  # name -> (videos, workers, analyze)
    for key, n in {"short_long": 600, "long": long_frames}.items():
        video = tmp / f"{key}.avi"
        _render_long(video, n)
        runs[f"{key}_w1"] = ([video], 1, None)
        runs[f"{key}_w2"] = ([video], 2, None)
    mixed = [tmp / "long.avi", *short_videos]
    runs.update({"mixed_w1": (mixed, 1, None), "mixed_w2": (mixed, 2, None),
                 "mixed_w2_one_process_per_trial": (mixed, 2, one_process_analyze)})
    times = {name: [] for name in runs}
    for _ in range(repeats):
        for name, (v, w, a) in runs.items():
            times[name].append(_batch(v, tmp / name, workers=w, analyze=a))
    best = {name: min(t) for name, t in times.items()}
    report = {"repeats": repeats, "fastest_s": best}
    for key, n in {"short_long": 600, "long": long_frames}.items():
        report[key] = {"frames": n, "speed_up": best[f"{key}_w1"] / best[f"{key}_w2"],
                       "track_workers_at_2": read_json(tmp / f"{key}_w2" / key / "summary.json")["track_workers"]}
    report["mixed"] = {
        "short_frames": [read_json(tmp / "mixed_w1" / v.stem / "summary.json")["n_frames"] for v in short_videos],
        "speed_up_rule": best["mixed_w1"] / best["mixed_w2"],
        "speed_up_one_process_per_trial": best["mixed_w1"] / best["mixed_w2_one_process_per_trial"],
        "workers_given": {t["name"]: t["workers"] for t in read_json(tmp / "mixed_w2" / "batch.json")["trials"]},
    }
    # the constants of the rule (`fishtrack.app.batch.trial_time_frames`), in frames of one-process tracking
    per_frame_s = (best["long_w1"] - best["short_long_w1"]) / (long_frames - 600)
    overhead_frames = best["long_w1"] / per_frame_s - long_frames
    report["rule_constants"] = {
        "per_frame_s": per_frame_s, "trial_overhead_frames": overhead_frames,
        "chunk_overhead_frames": best["long_w2"] / per_frame_s - overhead_frames - long_frames / 2,
    }
    return report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--long-frames", type=int, default=20000)
    parser.add_argument("--skip-long", action="store_true")
    parser.add_argument("--chunk-frames", type=int, default=3000, help="the long trial of part 4")
    parser.add_argument("--only-chunk", action="store_true", help="only part 4")
    parser.add_argument("--repeats", type=int, default=2, help="runs of each part-4 configuration (fastest counts)")
    parser.add_argument("--archive-trials", type=int, default=1000)
    parser.add_argument("--archive-frames", type=int, default=300,
                        help="frames per archive trial (10 s at 30 fps; the 2007 clips were 4-14 s)")
    args = parser.parse_args()

    report = {"cpu_count": os.cpu_count(), "load_avg_start": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        tmp = Path(tmp)
        videos = _render_trials(tmp, args.trials)
        if args.only_chunk:
            report["chunking"] = _chunking(tmp, videos[:4], args.chunk_frames, args.repeats)
            report["load_avg_end"] = os.getloadavg()
            print(json.dumps(report, indent=2))
            return
        t1 = _batch(videos, tmp / "out1", workers=1)
        t2 = _batch(videos, tmp / "out2", workers=2)
        from fishtrack.io.tables import read_json

        n_frames = sum(read_json(tmp / "out1" / v.stem / "summary.json")["n_frames"] for v in videos)
        report["batch"] = {"trials": args.trials, "frames_per_trial": n_frames / args.trials, "size": "320x240",
                           "workers_1_s": t1, "workers_2_s": t2, "speed_up": t1 / t2,
                           "per_trial_s_1_worker": t1 / args.trials}
        if not args.skip_long:
            long_video = tmp / "long.avi"
            _render_long(long_video, args.long_frames)
            n = args.long_frames
            report["long"] = {
                "frames": n, "file_mb": long_video.stat().st_size / 2**20,
                "decode": _child("decode", long_video, tmp / "d", n - 1),
                "analyze": _child("analyze", long_video, tmp / "a", n - 1),
                "analyze_tenth": _child("analyze", long_video, tmp / "a10", n // 10 - 1),
            }
            long = report["long"]
            long["analyze_vs_decode_time"] = long["analyze"]["seconds"] / long["decode"]["seconds"]
        report["chunking"] = _chunking(tmp, videos[:4], args.chunk_frames, args.repeats)
    report["load_avg_end"] = os.getloadavg()

    # -- projection: per-frame cost from the long trial (one core), per-trial overhead
    #    (start-up, calibration, fits, report) from the batch at 1 worker.
    if "long" in report:
        per_frame_s = report["long"]["analyze"]["seconds"] / report["long"]["frames"]
    else:
        per_frame_s = report["batch"]["per_trial_s_1_worker"] / report["batch"]["frames_per_trial"] / 2  # rough
    per_trial_overhead_s = max(0.0, report["batch"]["per_trial_s_1_worker"]
                               - report["batch"]["frames_per_trial"] * per_frame_s)
    efficiency = min(1.0, report["batch"]["speed_up"] / 2)
    trial_s = args.archive_frames * per_frame_s + per_trial_overhead_s
    core_hours = args.archive_trials * trial_s / 3600
    report["projection"] = {  # ideal scaling, and scaling at the efficiency measured in step 1
        "archive_trials": args.archive_trials, "frames_per_trial": args.archive_frames,
        "per_frame_s": per_frame_s, "per_trial_overhead_s": per_trial_overhead_s,
        "parallel_efficiency_assumed": efficiency, "core_hours": core_hours,
        "hours_16_core_machine_ideal": core_hours / 16,
        "hours_16_core_machine": core_hours / (16 * efficiency),
        "hours_10_node_dask_16_cores_each_ideal": core_hours / 160,
        "hours_10_node_dask_16_cores_each": core_hours / (160 * efficiency),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
