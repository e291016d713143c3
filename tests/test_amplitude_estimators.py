"""The fitted-beat amplitude estimators and the 95 % intervals against closed-form truth.

Trajectories from `fishpaths` (follow-the-leader swimming in pixels on a straight path,
circular arcs of 1-4 body lengths and an S-curve), sampled at the thesis's 7.5 Hz (every
4th frame at 30 fps, 3.75 samples per beat) and at 30 Hz. H1 / H2 errors are relative to
the tail amplitude (H1 is near 0 on a tight turn, where a relative error means nothing).
"""
import math
import warnings

import numpy as np
import pytest
from fishpaths import BL, PX_PER_M, points_px, to_world, truth

from fishtrack.config import KinematicsConfig
from fishtrack.errors import UsageError
from fishtrack.kinematics.analysis import compute_kinematics
from fishtrack.kinematics.intervals import _basic_interval
from fishtrack.model.compare import compare_with_model
from fishtrack.model.error_interval import rms_error_interval
from fishtrack.schema import CI95_KEYS

KIN_CI95_KEYS = tuple(k for k in CI95_KEYS if not k.startswith("model_"))

NO_CI = KinematicsConfig(intervals=False)
CASES = [("straight", {}), ("arc", {"radius_bl": 1.0}), ("arc", {"radius_bl": 2.0}), ("arc", {"radius_bl": 4.0})]


def analyse(kind, step, *, config=NO_CI, table=False, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        kin, summary = compute_kinematics(to_world(points_px(kind, step=step, **kw)), fps=30.0, body_length_m=BL,
                                          config=config)
    return (kin, summary) if table else summary


def errors(s, tr):
    a = tr["tail_amplitude_m"]
    return {"tail_amplitude_m": s["tail_amplitude_m"] / a - 1,
            "head_amplitude_m": s["head_amplitude_m"] / tr["head_amplitude_m"] - 1,
            "tail_h1_m": (s["tail_h1_m"] - tr["tail_h1_m"]) / a,
            "tail_h2_m": (s["tail_h2_m"] - tr["tail_h2_m"]) / a,
            "tail_beat_hz": s["tail_beat_hz"] / tr["tail_beat_hz"] - 1,
            "head_tail_phase_deg": s["head_tail_phase_deg"] - tr["head_tail_phase_deg"]}


@pytest.mark.parametrize("step", [4, 1])
@pytest.mark.parametrize("kind,kw", CASES)
def test_exact_points_within_one_percent(kind, kw, step):
    e = errors(analyse(kind, step, **kw), truth(kind, sample_hz=30.0 / step, **kw))
    for key in ("tail_amplitude_m", "head_amplitude_m", "tail_h1_m", "tail_h2_m"):
        assert abs(e[key]) < 0.01, (key, e[key])
    assert abs(e["tail_beat_hz"]) < 0.005
    assert abs(e["head_tail_phase_deg"]) < 2


@pytest.mark.parametrize("step", [4, 1])
def test_s_curve_within_one_percent(step):
    # H1 / H2 too: the offset's drift along the winding path (several amplitudes) is
    # averaged over the whole clip, in the estimator as in the truth
    e = errors(analyse("scurve", step), truth("scurve", sample_hz=30.0 / step))
    for key in ("tail_amplitude_m", "head_amplitude_m", "tail_h1_m", "tail_h2_m"):
        assert abs(e[key]) < 0.01, (key, e[key])
    assert abs(e["tail_beat_hz"]) < 0.005 and abs(e["head_tail_phase_deg"]) < 2


def test_sampled_peaks_are_kept_as_diagnostics_and_are_biased_at_7_5_hz():
    s = analyse("straight", 4)
    assert s["tail_amplitude_sampled_m"] < 0.97 * 0.03  # the old estimator: several per cent low
    assert abs(s["tail_amplitude_m"] / 0.03 - 1) < 1e-3


@pytest.mark.xfail(reason="at the information limit at 7.5 Hz: the Cramer-Rao bound of H1 / H2 with 1 px white "
                          "noise over these 90 samples is 1.49 % of A (benchmarks/amplitude_bound.py), so even an "
                          "efficient estimator puts all 16 runs within 3 % only 49 % of the time; this one's "
                          "spread is 2.8-3.0 % of A (straight) and 2.2-2.4 % (R = 2 BL arc), its mean within "
                          "0.5 % of A. At 30 Hz: bound 0.74 %, spread 1.4-1.6 % (docs/accuracy.md)", strict=False)
@pytest.mark.parametrize("step", [4, 1])
@pytest.mark.parametrize("kind,kw", [CASES[0], CASES[2]])
def test_one_pixel_noise_within_three_percent(kind, kw, step):
    # 1 px Gaussian noise on every point, 8 seeds: each run within 3 %, the mean within 1 %
    tr = truth(kind, sample_hz=30.0 / step, **kw)
    runs = [errors(analyse(kind, step, noise_px=1.0, seed=seed, **kw), tr) for seed in range(8)]
    for key in ("tail_amplitude_m", "tail_h1_m", "tail_h2_m"):
        values = np.array([r[key] for r in runs])
        assert np.all(np.abs(values) < 0.03), (key, values)
        assert abs(values.mean()) < 0.01, (key, values.mean())
    head = np.array([r["head_amplitude_m"] for r in runs])
    assert abs(head.mean()) < 0.02, head  # 4.5 px of amplitude: see the report for the spread
    assert all(abs(r["tail_beat_hz"]) < 0.005 for r in runs)
    assert all(abs(r["head_tail_phase_deg"]) < 5 for r in runs)


@pytest.mark.parametrize("kind,kw", [CASES[0], CASES[2], ("scurve", {})])
def test_rotation_of_the_image_changes_nothing(kind, kw):
    base = analyse(kind, 4, noise_px=1.0, seed=3, config=KinematicsConfig(), **kw)
    rotated = analyse(kind, 4, noise_px=1.0, seed=3, rotate=1.1, config=KinematicsConfig(), **kw)
    # the turning radius only to 1e-6: the circle fit's iterations stop at their own tolerance
    for key in (*KIN_CI95_KEYS, "tail_amplitude_sampled_m", "tail_noise_m", "noise_lag1_corr"):
        tol = 1e-6 if key == "turn_radius_bl" else 1e-9
        if key == "turn_radius_bl" and not abs(base[key]) < 100:
            continue  # a nearly straight path: its circle fit is ill-conditioned (1e-4 under rotation)
        if math.isfinite(base[key]):
            assert rotated[key] == pytest.approx(base[key], rel=tol, abs=1e-9), key
        if key in KIN_CI95_KEYS and math.isfinite(base[f"{key}_ci95"][0]):
            assert rotated[f"{key}_ci95"] == pytest.approx(base[f"{key}_ci95"], rel=tol, abs=1e-9), key


def test_intervals_are_deterministic_and_bracket_the_estimate():
    a = analyse("arc", 4, noise_px=1.0, seed=1, config=KinematicsConfig(), radius_bl=2.0)
    b = analyse("arc", 4, noise_px=1.0, seed=1, config=KinematicsConfig(), radius_bl=2.0)
    for key in KIN_CI95_KEYS:
        lo, hi = a[f"{key}_ci95"]
        assert a[f"{key}_ci95"] == b[f"{key}_ci95"]
        assert lo < a[key] < hi, key


def test_straight_path_radius_has_no_interval():
    s = analyse("straight", 4, config=KinematicsConfig())
    assert math.isinf(s["turn_radius_bl"]) and all(math.isnan(v) for v in s["turn_radius_bl_ci95"])


def test_straight_path_radius_reason():
    s = analyse("straight", 4, config=KinematicsConfig())
    assert s["ci95_missing"] == {"turn_radius_bl": "a straight path (infinite radius)"}


@pytest.mark.parametrize("corr", [0.0, 0.6])
def test_noise_model_recovers_the_click_noise(corr):
    # 1 px per coordinate (white, or AR(1) as a tracker's drifting error), 4 seeds pooled
    runs = [analyse("arc", 1, noise_px=1.0, noise_corr=corr, seed=seed, config=KinematicsConfig(), radius_bl=2.0)
            for seed in range(4)]
    for k in ("head", "mid", "tail"):
        sigma_px = np.mean([r[f"{k}_noise_m"] for r in runs]) * PX_PER_M
        assert sigma_px == pytest.approx(1.0, rel=0.12), k
    assert np.mean([r["noise_lag1_corr"] for r in runs]) == pytest.approx(corr, abs=0.1)


def _coverage(seeds, kind, step, **kw):
    """Share of seeds whose interval holds the truth, and the mean half-width over 1.96 x the estimates' spread."""
    tr = truth(kind, sample_hz=30.0 / step, **kw)
    keys = [k for k in KIN_CI95_KEYS if math.isfinite(tr[k])]
    runs = [analyse(kind, step, noise_px=1.0, seed=seed, config=KinematicsConfig(), **kw) for seed in seeds]
    cover = {k: float(np.mean([r[f"{k}_ci95"][0] <= tr[k] <= r[f"{k}_ci95"][1] for r in runs])) for k in keys}
    width = {k: float(np.mean([np.diff(r[f"{k}_ci95"])[0] / 2 for r in runs]) / (1.96 * np.std([r[k] for r in runs])))
             for k in keys}
    return cover, width


@pytest.mark.parametrize("kind,step,kw", [("arc", 4, {"radius_bl": 2.0}), ("arc", 1, {"radius_bl": 2.0})])
def test_interval_coverage_quick(kind, step, kw):
    # 30 seeds: a 95 % interval holds the truth in 27-30 of them; 24 or fewer has a 0.2 %
    # chance. The widths must match the estimates' own spread (neither too narrow nor wide).
    cover, width = _coverage(range(30), kind, step, **kw)
    assert all(c >= 0.8 for c in cover.values()), cover
    assert all(0.7 <= w <= 1.45 for w in width.values()), width


def test_model_error_interval_covers_the_noise_free_error():
    # the truth: the model's RMS error against the noise-free trajectory (the same comparison)
    kin0, _ = analyse("arc", 4, table=True, radius_bl=2.0)
    truth_pct = compare_with_model(kin0, bias=1.0).summary["model_rms_error_pct"]
    hits = []
    for seed in range(16):
        kin, s = analyse("arc", 4, table=True, noise_px=1.0, seed=seed, config=KinematicsConfig(), radius_bl=2.0)
        est = compare_with_model(kin, bias=1.0).summary["model_rms_error_pct"]
        lo, hi = rms_error_interval(kin, s, est, bias=1.0)["model_rms_error_pct_ci95"]
        assert lo < est < hi
        hits.append(lo <= truth_pct <= hi)
    assert np.mean(hits) >= 0.75, hits


def test_model_error_interval_needs_the_noise_model():
    kin, s = analyse("arc", 4, table=True, radius_bl=2.0)  # intervals off: no noise model
    out = rms_error_interval(kin, s, 30.0, bias=1.0)
    assert all(math.isnan(v) for v in out["model_rms_error_pct_ci95"])
    assert "noise model" in out["ci95_missing"]["model_rms_error_pct"]


@pytest.mark.slow
@pytest.mark.parametrize("kind,step,kw", [("arc", 4, {"radius_bl": 2.0}), ("straight", 1, {}),
                                         ("arc", 4, {"radius_bl": 2.0, "noise_corr": 0.6})])
def test_interval_coverage_200_seeds(kind, step, kw):
    # the AR(1) case (lag-1 correlation 0.6, a tracker's drifting error): the turn's radius
    # held the truth in 89.5 % of seeds while the intervals took the clip's noise model as
    # known; with its uncertainty carried (`intervals.noise_models`), 94.5 %
    cover, _ = _coverage(range(200), kind, step, **kw)
    # the tail amplitude at 3.75 samples per beat (white noise) held the truth in 178 of 200
    # seeds while the interval's ends were numpy's default percentiles of the 200 resamples
    # (pulled inwards: 94.0 % for exactly normal resamples); these seeds' estimates also
    # happen to spread 5 % more than the estimator's do (docs/accuracy.md)
    assert all(0.90 <= c <= 0.98 for c in cover.values()), cover


@pytest.mark.parametrize("bad", [0, 10, 39, 2.5])
def test_too_few_resamples_is_a_usage_error(bad):
    with pytest.raises(UsageError, match=r"ci_resamples must be a whole number of at least 40.*but got"):
        analyse("straight", 4, config=KinematicsConfig(ci_resamples=bad))



@pytest.mark.parametrize("normal", [True, False])
def test_interval_ends_hold_95_percent_of_normal_resamples(normal):
    # 200 resamples from N(0, 1) about a noise-free figure of 0, the estimate a fresh N(0, 1)
    # draw (the truth 0): a true 95 % interval holds 0 in 95 % of 20,000 trials (s.e.
    # 0.15 %). numpy's default percentiles of 200 resamples hold it in 94.0 % of these
    rng = np.random.default_rng(7)
    held = [lo <= 0.0 <= hi for lo, hi in (_basic_interval(float(rng.standard_normal()), rng.standard_normal(200), 0.0,
                                                           normal=normal) for _ in range(20_000))]
    assert 0.945 <= np.mean(held) <= 0.956, np.mean(held)
