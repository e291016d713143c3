"""Accuracy and speed of `fishtrack.kinematics.analysis` (run by hand: ``nice python benchmarks/bench_kinematics.py``).

Accuracy: relative errors against the exact truth of `fishtrack.synth.scene` scenes (their
keypoints, no video: this isolates the kinematics from the tracker), for each
smoothing. Speed: seconds per clip of 1,000 and 20,000 frames, and frames per second.
Intervals: on one core, the analysis with and without its 95 % intervals at 1,000 to
20,000 frames, against tracking a 640x480 clip of as many frames, in the same run (the
clip loops a rendered synthetic scene; tracking it is timed whole, background included).
``--intervals`` runs only that.
"""
import dataclasses
import sys
import time
import warnings

import numpy as np

from fishtrack.config import CalibrationConfig
from fishtrack.kinematics.analysis import compute_kinematics
from fishtrack.kinematics.calibration import compute_calibration, points_to_world
from fishtrack.synth import scene as synth

KEYS = ("tail_beat_hz", "tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m")


def world_of(scene):
    truth = synth.truth(scene)
    cal = compute_calibration(truth, CalibrationConfig(body_width_m=scene.body_width_m,
                                                       body_length_m=scene.body_length_m))
    return truth, cal, points_to_world(truth, cal)


def accuracy():
    scenes = {
        "straight": synth.get_preset("straight"),
        "arc R=0.35": synth.get_preset("arc"),
        "arc, bias 1": dataclasses.replace(synth.get_preset("arc"), bias=1.0),
        "s-curve": synth.get_preset("s-curve"),
        "arc, 600 frames": dataclasses.replace(synth.get_preset("arc"), n_frames=600, turn_radius_m=0.5),
    }
    print("| scene | smoothing | f | A tail | H1 | H2 | A head | phase (deg) | R circle | R 1/mean k | speed |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, scene in scenes.items():
        truth = synth.truth_summary(scene)
        _, cal, world = world_of(scene)
        for smoothing in ("auto", "poly4", "butter", "spline"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                kin, s = compute_kinematics(world, fps=scene.fps, body_length_m=scene.body_length_m,
                                            smoothing=smoothing)
            # H1 / H2 in % of the tail amplitude (H1 is near 0 on a tight turn), the rest relative
            amp = truth["tail_amplitude_m"]
            cells = [f"{(s[k] - truth[k]) / amp * 100:+.2f} % of A" if k in ("tail_h1_m", "tail_h2_m")
                     else f"{(s[k] / truth[k] - 1) * 100:+.2f} %" for k in KEYS]
            cells.append(f"{s['head_tail_phase_deg'] - truth['head_tail_phase_deg']:+.2f}")
            if scene.path == "arc":
                r = abs(truth["turn_radius_m"])
                cells.append(f"{(abs(s['turn_radius_m']) / r - 1) * 100:+.2f} %")
                cells.append(f"{(abs(s['turn_radius_curvature_m']) / r - 1) * 100:+.2f} %")
            else:
                cells += ["-", "-"]
            steady = kin["time_s"].to_numpy() > 6 * scene.ramp_s
            err = np.nanmax(np.abs(kin["speed_m_per_s"].to_numpy()[steady] / truth["steady_speed_m_per_s"] - 1))
            cells.append(f"{err * 100:.2f} % max")
            used = s["smoothing_used"] if smoothing == "auto" else smoothing
            print(f"| {name} | {smoothing}{' -> ' + used if smoothing == 'auto' else ''} | " + " | ".join(cells) + " |")


def speed():
    print("\n| frames | smoothing | seconds | frames/s |")
    print("|---|---|---|---|")
    sys.path.insert(0, "tests")
    from test_kinematics import swim  # closed-form points, cheap to make at any length

    for n in (1000, 20000):
        df = swim(n=n, radius=2.0)
        for smoothing in ("auto", "butter", "spline"):
            t0 = time.perf_counter()
            compute_kinematics(df, fps=30.0, body_length_m=0.254, smoothing=smoothing)
            dt = time.perf_counter() - t0
            print(f"| {n} | {smoothing} | {dt:.2f} | {n / dt:,.0f} |")


def _looped_clip(path, n_frames, loop_frames=300):
    """A 640x480 MJPG clip of `n_frames`: a rendered 'straight' scene's first `loop_frames`
    frames over and over (the tracker's per-frame work is that of a real clip; rendering
    20,000 frames would take minutes)."""
    import itertools

    from fishtrack.video.reader import write_video

    scene = dataclasses.replace(synth.get_preset("straight"), n_frames=loop_frames, width_px=640, height_px=480,
                                noise_std=2.0)
    frames = [f for _, f in synth.render(scene, rng=np.random.default_rng(0))]
    return write_video(path, itertools.islice(itertools.cycle(frames), n_frames), fps=scene.fps)


def _tracking_s(path):
    """Seconds of `track_points` on the whole clip at `path` (one core: the caller pins it)."""
    from fishtrack.app import pipeline
    from fishtrack.config import SelectionConfig

    t0 = time.perf_counter()
    pipeline.track_points(path, selection=SelectionConfig())
    return time.perf_counter() - t0


def interval_cost(lengths=(1000, 5000, 20000)):
    """The analysis with its intervals against tracking a clip of the same length, one core, ratios in one run."""
    import os
    import tempfile
    from pathlib import Path

    from fishtrack.app import pipeline
    from fishtrack.config import KinematicsConfig, SelectionConfig

    os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[:1]))
    sys.path.insert(0, "tests")
    from test_kinematics import swim

    print("\n| frames | analysis s | with intervals s | intervals' share | tracking s (a clip of as many frames) "
          "| analysis with intervals / tracking |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        warm = _looped_clip(Path(tmp) / "warm.avi", 30)
        pipeline.track_points(warm, selection=SelectionConfig())  # one-off costs (kernels) first
        for n in lengths:
            clip = _looped_clip(Path(tmp) / f"clip{n}.avi", n)
            track_s = _tracking_s(clip)
            clip.unlink()
            df = swim(n=n, radius=2.0)
            times = []
            for on in (False, True):
                t0 = time.perf_counter()
                compute_kinematics(df, fps=30.0, body_length_m=0.254, config=KinematicsConfig(intervals=on))
                times.append(time.perf_counter() - t0)
            print(f"| {n} | {times[0]:.2f} | {times[1]:.2f} | {1 - times[0] / times[1]:.0%} | {track_s:.1f} | "
                  f"{times[1] / track_s:.2f} |", flush=True)


if __name__ == "__main__":
    if "--intervals" not in sys.argv:
        accuracy()
        speed()
    interval_cost()
