"""A 95 % interval of the model's RMS error (``model_rms_error_pct_ci95``) by a parametric bootstrap.

The comparison (`fishtrack.model.compare.compare_with_model`) is run again on copies of the
trial whose head and mid points are their swimming references (the tail beat and the
point noise removed) plus fresh point noise of the model the kinematics estimated
(``{head,mid}_noise_m``, ``noise_lag1_corr``; `fishtrack.kinematics.intervals`). The noise
moves the measured start (pose and velocity, so the whole simulated run) and the
measured positions the error is taken against. The resamples' deviations from the run on
the noise-free references stand for the clip's deviation from the truth (a basic
bootstrap, so the error's upward bias from the noise is taken out too); with few
resamples, the interval is the normal one, the mean deviation +- 1.96 of their spread.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from fishtrack.kinematics.intervals import draw_point_noise
from fishtrack.model.compare import compare_with_model
from fishtrack.schema import KEYPOINTS

N_RESAMPLES = 40  # each resample is one simulation: about 15 ms for a 12 s trial


def _noise_free(kin: pd.DataFrame) -> pd.DataFrame | None:
    """`kin` with the head and mid on their swimming references and the raw heading theirs (None without them)."""
    cols = [f"{k}_ref_{a}_m" for k in ("head", "mid") for a in ("x", "y")]
    if any(c not in kin.columns for c in cols):
        return None
    out = kin.copy()
    for k in ("head", "mid"):
        for a in ("x", "y"):
            out[f"{k}_{a}_m"] = kin[f"{k}_ref_{a}_m"].to_numpy(float)
    heading = np.arctan2(out["head_y_m"] - out["mid_y_m"], out["head_x_m"] - out["mid_x_m"]).to_numpy(float, copy=True)
    ok = np.isfinite(heading)
    heading[ok] = np.unwrap(heading[ok])
    out["heading_rad"] = heading
    return out


def _missing(reason: str) -> dict:
    return {"model_rms_error_pct_ci95": [math.nan, math.nan], "ci95_missing": {"model_rms_error_pct": reason}}


def rms_error_interval(kin: pd.DataFrame, kin_summary: dict, est_pct: float, *, seed: int = 0,
                       n_resamples: int = N_RESAMPLES, **compare_kwargs) -> dict:
    """``{'model_rms_error_pct_ci95': [low, high]}`` (NaN, and ``ci95_missing = {key: reason}``, without one).

    `compare_kwargs` are those of the clip's `compare_with_model` run (bias or h1_m / h2_m,
    params, flow_velocity_m_per_s); `est_pct` its ``model_rms_error_pct``.
    """
    sigma = [kin_summary.get(f"{k}_noise_m", math.nan) for k in KEYPOINTS]
    base = _noise_free(kin)
    if base is None or not all(math.isfinite(s) for s in sigma) or not math.isfinite(est_pct):
        return _missing("no point-noise model (intervals off) or no error figure")
    at_fit = compare_with_model(base, **compare_kwargs).summary["model_rms_error_pct"]
    rows = base.index[base[["head_x_m", "mid_x_m"]].notna().all(axis=1)]
    xy = {k: (base.loc[rows, f"{k}_x_m"].to_numpy(float), base.loc[rows, f"{k}_y_m"].to_numpy(float))
          for k in ("head", "mid")}
    angle = math.atan2(float(np.mean(xy["head"][1] - xy["mid"][1])), float(np.mean(xy["head"][0] - xy["mid"][0])))
    noise = draw_point_noise(np.random.default_rng(seed), np.diag(np.square(sigma)),
                             float(kin_summary.get("noise_lag1_corr", 0.0)), n_resamples, len(rows), angle)
    devs = []
    for b in range(n_resamples):
        copy = base.copy()
        for i, k in enumerate(("head", "mid")):
            copy.loc[rows, f"{k}_x_m"] = xy[k][0] + noise[2 * i, b]
            copy.loc[rows, f"{k}_y_m"] = xy[k][1] + noise[2 * i + 1, b]
        heading = np.arctan2(copy.loc[rows, "head_y_m"] - copy.loc[rows, "mid_y_m"],
                             copy.loc[rows, "head_x_m"] - copy.loc[rows, "mid_x_m"]).to_numpy(float)
        copy.loc[rows, "heading_rad"] = np.unwrap(heading)
        devs.append(compare_with_model(copy, **compare_kwargs).summary["model_rms_error_pct"] - at_fit)
    devs = np.asarray(devs, float)
    if not (math.isfinite(at_fit) and np.isfinite(devs).all()):
        return _missing("the comparison fails on some resampled trials")
    centre, half = est_pct - float(np.mean(devs)), 1.96 * float(np.std(devs, ddof=1))
    return {"model_rms_error_pct_ci95": [centre - half, centre + half]}
