"""Coverage of the 95 % intervals (``<key>_ci95``) by Monte Carlo.

Run by hand: ``nice python benchmarks/coverage_intervals.py [N]`` (about 40 CPU minutes at N = 200).

Analytic fish trajectories (`tests/fishpaths.py`: follow-the-leader swimming on a straight
path, circular arcs and an S-curve, with closed-form truth) sampled at the thesis's 7.5 Hz
(every 4th frame at 30 fps) and at 30 Hz, with 1 px of Gaussian noise on every click
(white) or AR(1) noise (lag-1 correlation 0.6, a tracker's drifting error), over N seeds
(default 200; half as many at 30 Hz). For each case and key: the share of seeds whose interval holds the truth.
The model's RMS error is compared with its value on the noise-free points (bias 1.0,
Appendix A parameters) on two cases and 60 seeds. Prints a Markdown table (docs/accuracy.md
carries one).
"""
import math
import sys
import warnings
from multiprocessing import Pool
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fishpaths import BL, points_px, to_world, truth  # noqa: E402

from fishtrack.config import KinematicsConfig  # noqa: E402
from fishtrack.kinematics.analysis import compute_kinematics  # noqa: E402
from fishtrack.model.compare import compare_with_model  # noqa: E402
from fishtrack.model.error_interval import rms_error_interval  # noqa: E402
from fishtrack.schema import CI95_KEYS  # noqa: E402

CASES = {  # name: (path, step, noise correlation, keyword arguments of fishpaths.fish)
    "straight, 7.5 Hz": ("straight", 4, 0.0, {}),
    "straight, 30 Hz": ("straight", 1, 0.0, {}),
    "arc R = 1 BL, 7.5 Hz": ("arc", 4, 0.0, {"radius_bl": 1.0}),
    "arc R = 2 BL, 7.5 Hz": ("arc", 4, 0.0, {"radius_bl": 2.0}),
    "arc R = 4 BL, 30 Hz": ("arc", 1, 0.0, {"radius_bl": 4.0}),
    "arc R = 2 BL, 30 Hz": ("arc", 1, 0.0, {"radius_bl": 2.0}),
    "S-curve, 7.5 Hz": ("scurve", 4, 0.0, {}),
    "biased beat (offset 0.6 A), arc R = 2 BL, 7.5 Hz": ("arc", 4, 0.0, {"radius_bl": 2.0, "bias": 0.018}),
    "arc R = 2 BL, 7.5 Hz, AR(1) noise 0.6": ("arc", 4, 0.6, {"radius_bl": 2.0}),
    "arc R = 2 BL, 30 Hz, AR(1) noise 0.6": ("arc", 1, 0.6, {"radius_bl": 2.0}),
}
MODEL = {"bias": 1.0}
#: the cases whose model error is checked too (each resample is a simulation), on the first N_MODEL_SEEDS seeds
MODEL_CASES = ("arc R = 2 BL, 7.5 Hz", "arc R = 2 BL, 30 Hz")
N_MODEL_SEEDS = 60


def analyse(kind, step, seed, noise_px, corr, kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pts = to_world(points_px(kind, step=step, noise_px=noise_px, seed=seed, noise_corr=corr, **kw))
        return compute_kinematics(pts, fps=30.0, body_length_m=BL, config=KinematicsConfig())


def model_truth(kind, step, kw):
    kin, _ = analyse(kind, step, 0, 0.0, 0.0, kw)
    return compare_with_model(kin, **MODEL).summary["model_rms_error_pct"]


def one_seed(args):
    name, seed, tr = args
    kind, step, corr, kw = CASES[name]
    kin, s = analyse(kind, step, seed, 1.0, corr, kw)
    if "model_rms_error_pct" in tr and seed < N_MODEL_SEEDS:
        est = compare_with_model(kin, **MODEL).summary["model_rms_error_pct"]
        s.update(rms_error_interval(kin, s, est, seed=0, **MODEL), model_rms_error_pct=est)
    return {k: bool(s[f"{k}_ci95"][0] <= tr[k] <= s[f"{k}_ci95"][1]) for k in tr if math.isfinite(tr[k])
            and f"{k}_ci95" in s}


def main(n_seeds=200):
    rows = {}
    with Pool(2) as pool:
        for name, (kind, step, _, kw) in CASES.items():
            tr = {k: v for k, v in truth(kind, sample_hz=30.0 / step, **kw).items() if k in CI95_KEYS}
            if name in MODEL_CASES:
                tr["model_rms_error_pct"] = model_truth(kind, step, kw)
            seeds = range(n_seeds if step > 1 else n_seeds // 2)  # 30 Hz costs 4x: half the seeds
            hits = pool.map(one_seed, [(name, seed, tr) for seed in seeds])
            rows[name] = {k: float(np.mean([h[k] for h in hits if k in h])) for k in hits[0]}
            print(name, rows[name], file=sys.stderr, flush=True)
    keys = [k for k in CI95_KEYS if any(k in r for r in rows.values())]
    print(f"| case ({n_seeds} seeds, {n_seeds // 2} at 30 Hz) | " + " | ".join(f"`{k}`" for k in keys) + " |")
    print("|---|" + "---|" * len(keys))
    for name, r in rows.items():
        print(f"| {name} | " + " | ".join(f"{100 * r[k]:.0f}" if k in r else "-" for k in keys) + " |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
