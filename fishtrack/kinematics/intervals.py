"""95 % intervals of the summary figures by a parametric bootstrap of the points.

The points are split into a fit and residuals: with a tail beat, each coordinate's local
cubic + harmonic (amplitude-modulated) regression over the swimming reference's window
(`analysis._harmonic_trend` with the beat kept); without one, the trajectory fit. The
fit is a linear filter, so the residuals are a filtered copy of the point noise, and
`noise_model` reads the noise off them through that filter: AR(1) Gaussian noise,
isotropic, correlated across keypoints at equal times; `noise_models` spreads that model
over the resamples as its estimate is spread. (Resampling the residuals
themselves under-covers: the fit absorbs the noise near the beat frequency and the
trend, the part that moves the figures most.) Fresh noise of that model, drawn in the
frame of the mean body axis (so a rotated image gives the same intervals), is added to
the fit, and the stages of `compute_kinematics` that the figures come from run again
on all resamples at once (references, body axis, deflections, neutral axis, the fitted
beat, the phase, the mid path's length at each resample's own automatic cut-off, the
turning circle). The frequency and the circle are updated by one Gauss-Newton step from
the clip's estimate; the references and the fitted beat use the clip's beat frequency.
The interval is the basic bootstrap's: the clip's estimate less the deviations of the
resamples from the noise-free fit's figure (less their mean, +- 1.96 of their standard
deviation; the turn radius, whose resamples skew, less their 97.5 / 2.5 % points), so
that the estimator's bias under noise is taken out as well.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal
from scipy.interpolate import CubicSpline

from fishtrack.kinematics import analysis as an
from fishtrack.kinematics import beatfit
from fishtrack.schema import CI95_KEYS, KEYPOINTS

# longer records keep the clip's cut-off in every resample: the rule costs 24 filterings of
# each, and over many beats its choice varies less
AUTO_CUTOFF_MAX_SAMPLES = 2500
MAX_BATCH_SAMPLES = 400_000  # resamples x samples per batch (memory)


RHO_GRID = np.linspace(0.0, 0.9, 91)  # lag-1 correlations of the point noise tried (tracker errors drift)
# The interval's ends from the resamples' mean and spread (normal form) rather than their
# 2.5 / 97.5 % points: at B = 200 the percentiles' ends scatter 6.6 % of the half-width from
# clip to clip (the spread's, 5.0 %), and numpy's default ones sit inwards (they hold 94.1 %
# for normal resamples; this form 94.7-94.8 %). The figures' resamples are near-symmetric (mean
# skewness within +-0.15 on the test trajectories); a radius, 1 / curvature, is not on a
# gentle turn, and keeps the percentiles.
SKEWED_KEYS = ("turn_radius_bl",)
N_NOISE_MODELS = 20  # re-estimates of the noise model whose spread the resamples carry (`noise_models`)


def _residual_model(t, xy, fs, beat_hz, window_periods, fits, method, cutoff_hz):
    """Each coordinate's fit (6, N), and the fit's response to a unit impulse at the record's centre (N,)."""
    data = np.vstack([c for k in KEYPOINTS for c in xy[k]])
    n = data.shape[-1]
    probe = np.zeros(n)
    probe[n // 2] = 1.0
    if np.isfinite(beat_hz):
        fit, _ = an._harmonic_trend(data, fs, beat_hz, window_periods, full=True)
        return fit, an._harmonic_trend(probe, fs, beat_hz, window_periods, full=True)[0]
    fit = np.vstack([f(t) for k in KEYPOINTS for f in (fits[k][0].f0, fits[k][1].f0)])
    if method == "poly4":
        column = an._fit_poly4(t, probe).f0(t)
    elif method == "spline":
        column = an._fit_spline(t, probe, 1.0 / ((1.0 / fs) * (2 * math.pi * cutoff_hz) ** 4)).f0(t)
    else:
        column = an._butter_smooth(probe, fs, cutoff_hz)
    return fit, column


def _residual_acf(column):
    """Autocorrelation (lags 0, 1, ...) of the residual filter ``delta - column``, and its half-length."""
    h = -np.asarray(column, float)
    h[len(h) // 2] += 1.0
    support = np.flatnonzero(np.abs(h) > 1e-12 * np.max(np.abs(h)))
    h = h[support[0]:support[-1] + 1]
    return np.correlate(h, h, mode="full")[len(h) - 1:], len(h) // 2


def _residual_lag_covariance(acf, rho, k):
    """E[r_i r_(i+k)] of the residuals of AR(1) noise (unit variance, lag-1 correlation `rho`, array)."""
    lags = np.arange(-(len(acf) - 1), len(acf))
    weights = acf[np.abs(lags)]
    return (weights[None, :] * rho[:, None] ** np.abs(k + lags)[None, :]).sum(axis=1)


def noise_model(data, fit, column):
    """The point noise: covariance (3, 3) across keypoints, m^2 per coordinate, and its lag-1 correlation.

    The residuals ``r = (I - L) e`` of a linear fit ``L`` are a filtered copy of the noise
    ``e``: their variance and lag-1 covariance are ``sum_ab h_a h_b gamma(k + a - b)``
    (``h`` the residual filter, ``gamma`` the noise's autocovariance). For AR(1) noise,
    ``gamma(k) = sigma^2 rho^|k|``; the ``rho`` whose ratio of the two matches the residuals'
    is taken, and ``sigma^2`` from their variance. x and y are pooled (isotropic noise, so
    the model does not depend on the image's orientation); edges (one-sided fits) are left out.
    """
    acf, half = _residual_acf(column)
    resid = (data - fit).reshape(len(KEYPOINTS), 2, -1)
    n = resid.shape[-1]
    inner = slice(half, n - half) if n > 2 * half + 3 else slice(0, n)
    r = resid[..., inner]
    lag0 = np.einsum("kan,lan->kl", r, r) / (2 * r.shape[-1])
    lag1 = float(np.sum(r[..., 1:] * r[..., :-1]) / np.sum(r * r)) if np.sum(r * r) > 0 else 0.0
    ratio = _residual_lag_covariance(acf, RHO_GRID, 1) / _residual_lag_covariance(acf, RHO_GRID, 0)
    rho = float(RHO_GRID[np.argmin(np.abs(ratio - lag1))])
    return lag0 / float(_residual_lag_covariance(acf, np.array([rho]), 0)[0]), rho


def draw_point_noise(rng, cov, rho, n_resamples, n, axis_angle):
    """AR(1) Gaussian point noise, (6, B, N): drawn across and along the mean body axis, then turned into x, y."""
    z = rng.standard_normal((2, len(KEYPOINTS), n_resamples, n))
    if rho > 0:  # stationary AR(1): e_0 = z_0, e_i = rho e_(i-1) + sqrt(1 - rho^2) z_i
        z = signal.lfilter([math.sqrt(1 - rho ** 2)], [1.0, -rho], z, axis=-1,
                           zi=z[..., :1] * (1 - math.sqrt(1 - rho ** 2)))[0]
    w, v = np.linalg.eigh(cov)
    root = v * np.sqrt(np.maximum(w, 0.0))  # root @ root.T == cov (positive semi-definite)
    e = np.einsum("kl,albn->akbn", root, z)
    c, s = math.cos(axis_angle), math.sin(axis_angle)
    x, y = c * e[0] - s * e[1], s * e[0] + c * e[1]
    return np.stack([x, y], axis=1).reshape(2 * len(KEYPOINTS), n_resamples, n)


def _frequency_step(t, s, f_hz):
    """One Gauss-Newton step of the least-squares sinusoid's frequency (cubic trend) on rows of `s`."""
    span = float(t[-1] - t[0]) or 1.0
    tc = (t - t.mean()) / span
    w = 2 * math.pi * f_hz
    cw, sw = np.cos(w * t), np.sin(w * t)
    design = np.column_stack([np.ones_like(tc), tc, tc ** 2, tc ** 3, cw, sw])
    coef = np.linalg.lstsq(design, s.T, rcond=None)[0]  # (6, B)
    a, b = coef[4].mean(), coef[5].mean()  # the linearisation point: the resamples' mean beat
    # d/df of a cos(wt) + b sin(wt); its part along cos and sin (t's mean) is absorbed by them
    deriv = 2 * math.pi * (t - t.mean()) * (-a * sw + b * cw)
    return f_hz + np.linalg.pinv(np.column_stack([design, deriv]))[-1] @ s.T


def _phase_deg(t, head, tail, f_hz):
    """`analysis._head_tail_phase_deg` on rows of `head` and `tail`."""
    span = float(t[-1] - t[0]) or 1.0
    tc = (t - t.mean()) / span
    w = 2 * math.pi * f_hz
    pinv = np.linalg.pinv(np.column_stack([np.ones_like(tc), tc, tc ** 2, tc ** 3, np.cos(w * t), np.sin(w * t)]))
    th_h = np.arctan2(head @ pinv[5], head @ pinv[4])
    th_t = np.arctan2(tail @ pinv[5], tail @ pinv[4])
    return (np.degrees(th_t - th_h) + 180.0) % 360.0 - 180.0


def _path_length(t, x, y, method, cutoff_hz, fs):
    """Arc length of the mid path as `analysis._fit_keypoints` fits it, rows of `x`, `y`."""
    if method == "poly4":
        mid, half_span = 0.5 * (t[0] + t[-1]), 0.5 * (t[-1] - t[0]) or 1.0
        cx = np.polynomial.polynomial.polyfit((t - mid) / half_span, x.T, 4)
        cy = np.polynomial.polynomial.polyfit((t - mid) / half_span, y.T, 4)
        dx = np.polynomial.polynomial.polyder(cx) / half_span
        dy = np.polynomial.polynomial.polyder(cy) / half_span

        def speed(nodes):
            u = (nodes - mid) / half_span
            return np.hypot(np.polynomial.polynomial.polyval(u, dx), np.polynomial.polynomial.polyval(u, dy))
    else:
        if method == "spline":
            lam = 1.0 / ((1.0 / fs) * (2 * math.pi * cutoff_hz) ** 4)
            fx = [an._fit_spline(t, row, lam).f1 for row in x]
            fy = [an._fit_spline(t, row, lam).f1 for row in y]

            def speed(nodes):
                return np.hypot(np.stack([f(nodes) for f in fx]), np.stack([f(nodes) for f in fy]))
        else:
            sx = CubicSpline(t, an._butter_smooth(x, fs, cutoff_hz), axis=-1).derivative(1)
            sy = CubicSpline(t, an._butter_smooth(y, fs, cutoff_hz), axis=-1).derivative(1)

            def speed(nodes):
                return np.hypot(sx(nodes), sy(nodes))
    a, b = t[:-1], t[1:]
    half = (b - a) / 2
    nodes = (a + b)[:, None] / 2 + half[:, None] * an._GAUSS_X[None, :]
    return ((speed(nodes) * an._GAUSS_W).sum(-1) * half).sum(-1)


def _auto_cutoffs(x, y, fs, f_max):
    """`analysis._residual_autocorrelation_cutoff` of each row's mid path (rows of `x`, `y`): one cut-off per row."""
    signals = np.stack([x, y], axis=1)  # (B, 2, N)
    n = signals.shape[-1]
    f_lo = max(0.5 / ((n - 1) / fs), 0.01 * fs)
    f_hi = 0.45 * fs if f_max is None else min(0.45 * fs, f_max)
    if not f_hi > f_lo:
        return np.full(len(x), f_hi)
    n_lags = max(1, min(10, n // 4))
    candidates = np.geomspace(f_lo, f_hi, 24)
    scores = np.empty((len(candidates), len(x)))
    for j, fc in enumerate(candidates):
        r = signals - an._butter_smooth(signals, fs, fc)
        r = r - r.mean(axis=-1, keepdims=True)
        denom = np.einsum("...n,...n->...", r, r)
        acf = np.stack([np.einsum("...n,...n->...", r[..., :-k], r[..., k:]) for k in range(1, n_lags + 1)], -1)
        with np.errstate(invalid="ignore", divide="ignore"):
            terms = np.where((denom > 1e-30)[..., None], (acf / denom[..., None]) ** 2, 0.0)
        scores[j] = terms.sum(axis=(-1, -2))
    return candidates[np.argmin(scores, axis=0)]  # the first of equal scores, as the rule's strict '<'


def _mid_path_length(st, x, y):
    """The mid path's length for rows of `x`, `y`, each with its own automatic cut-off when the clip's was automatic."""
    t, fs, method = st["t"], st["fs"], st["method"]
    if method not in ("butter", "spline") or st["cutoff_fixed"] or len(t) > AUTO_CUTOFF_MAX_SAMPLES:
        return _path_length(t, x, y, method, st["cutoff_hz"], fs)
    prov = st["prov_beat_hz"]
    # the rule scores x and y apart: scored along and across the mean body axis, so that a
    # rotated image gives the same cut-offs
    c, s = math.cos(_mean_axis_angle(st["xy"])), math.sin(_mean_axis_angle(st["xy"]))
    cutoffs = _auto_cutoffs(c * x + s * y, c * y - s * x, fs, 0.5 * prov if np.isfinite(prov) else None)
    length = np.empty(len(x))
    for fc in np.unique(cutoffs):
        rows = cutoffs == fc
        length[rows] = _path_length(t, x[rows], y[rows], method, fc, fs)
    return length


def _radius_step(x, y, circle):
    """One Gauss-Newton step of the geometric circle fit from (xc, yc, r): the radii of rows of `x`, `y`."""
    xc, yc, r = circle
    dx, dy = x - xc, y - yc
    d = np.hypot(dx, dy)
    mx, my = dx.mean(axis=0), dy.mean(axis=0)
    md = np.hypot(mx, my)
    jac = np.column_stack([-mx / md, -my / md, -np.ones_like(md)])
    return r - (d - r) @ np.linalg.pinv(jac)[2]


def _replicate(st, xs):
    """The figures of `CI95_KEYS` for a batch of resampled points `xs` {keypoint: (x, y)}, each (B, N)."""
    t, fs, hz = st["t"], st["fs"], st["beat_hz"]
    out = {}
    if np.isfinite(st["prov_beat_hz"]):
        refs, ref_vel = {}, {}
        for k in KEYPOINTS:
            rx, rvx = an._harmonic_trend(xs[k][0], fs, st["prov_beat_hz"], st["window_periods"])
            ry, rvy = an._harmonic_trend(xs[k][1], fs, st["prov_beat_hz"], st["window_periods"])
            refs[k], ref_vel[k] = (rx, ry), (rvx, rvy)
    else:
        refs = {k: xs[k] for k in KEYPOINTS}
    length = _mid_path_length(st, *refs["mid"])
    out["mean_speed_m_per_s"] = length / st["duration_s"]
    if np.isfinite(st["radius_m"]):
        out["turn_radius_bl"] = math.copysign(1.0, st["radius_m"]) * np.abs(
            _radius_step(refs["mid"][0], refs["mid"][1], st["circle"])) / st["body_length_m"]
    if not np.isfinite(hz):
        return out
    axis0 = st["axis"]
    bx, by = an._unit(refs["head"][0] - refs["mid"][0], refs["head"][1] - refs["mid"][1])
    axis = an._BodyAxis(bx, by, axis0.swims_along_path, axis0.median_speed_m_per_s)
    if st["lateral_method"] == "path":
        lateral = an._lateral_deflections_m(xs, refs, ref_vel, axis, "path")
    else:
        rows = [an._lateral_deflections_m({k: (xs[k][0][i], xs[k][1][i]) for k in KEYPOINTS},
                                          None, None, an._BodyAxis(bx[i], by[i], axis0.swims_along_path,
                                                                   axis0.median_speed_m_per_s), "line")
                for i in range(len(bx))]
        lateral = {k: np.stack([r[k] for r in rows]) for k in KEYPOINTS}
    ax_x, ax_y = an._neutral_axis_direction(axis, st["prov_beat_hz"], fs, len(t))
    offset = an._cross(ax_x, ax_y, xs["tail"][0] - refs["mid"][0], xs["tail"][1] - refs["mid"][1])
    ref_offset = an._cross(ax_x, ax_y, refs["tail"][0] - refs["mid"][0], refs["tail"][1] - refs["mid"][1])
    tail_beat = lateral["tail"] if st["lateral_method"] == "path" \
        else an._path_deflection_m(xs["tail"], refs["tail"], axis.left_normal(ref_vel["tail"]))
    out["tail_beat_hz"] = _frequency_step(t, lateral["tail"], hz)
    out["head_tail_phase_deg"] = _phase_deg(t, lateral["head"], lateral["tail"], hz)
    win = beatfit.beat_window(len(t), fs, hz, st["amplitude_window_periods"])
    if win is not None:
        out["tail_h1_m"], out["tail_h2_m"], _ = beatfit.beat_h1_h2(offset - ref_offset, ref_offset, win)
        out["tail_amplitude_m"] = beatfit.beat_amplitude(tail_beat, win)[0]
        out["head_amplitude_m"] = beatfit.beat_amplitude(lateral["head"], win)[0]
    return out


def _mean_axis_angle(xy):
    """Direction of the mean mid -> head vector (rad): the frame the noise is drawn in."""
    return math.atan2(float(np.nanmean(xy["head"][1] - xy["mid"][1])), float(np.nanmean(xy["head"][0] - xy["mid"][0])))


def noise_models(st, fit, column, cov, rho, rng):
    """Noise models for the resamples, [(cov, rho), ...]: the clip's, reflected about its
    re-estimates on `N_NOISE_MODELS` noisy copies of the fit (``theta - (theta_b - mean theta_b)``).

    The clip's model is itself an estimate: over 90 samples an AR(1) noise's lag-1
    correlation comes out within +-0.12 (s.d.) of the truth, and the spread of a turn's
    radius grows steeply with that correlation. Drawing each resample's noise from a model
    spread as the estimate is spread carries that uncertainty into the intervals. Without
    a tail beat (a trajectory fit that is not one linear filter over the resamples) the
    clip's model alone is used.
    """
    if not np.isfinite(st["prov_beat_hz"]):
        return [(cov, rho)]
    n = fit.shape[-1]
    copies = fit[:, None, :] + draw_point_noise(rng, cov, rho, N_NOISE_MODELS, n, _mean_axis_angle(st["xy"]))
    refit, _ = an._harmonic_trend(copies, st["fs"], st["prov_beat_hz"], st["window_periods"], full=True)
    # about the re-estimates' own mean: the copies' residuals also hold the fit's filtered
    # noise, so only their spread is used
    est = [noise_model(copies[:, b], refit[:, b], column) for b in range(N_NOISE_MODELS)]
    scales = np.array([max(float(np.trace(c)), 1e-300) for c, _ in est])
    rhos = np.array([r for _, r in est])
    return [(cov * float(scales.mean() / sc), float(np.clip(rho - (r - rhos.mean()), 0.0, RHO_GRID[-1])))
            for sc, r in zip(scales, rhos)]


def _draws(st, fit, models, *, n_resamples, seed):
    """The figures of `_replicate` on `n_resamples` noisy copies of `fit` ({key: (B,)}) and on `fit` itself,
    the noise of resample ``i`` drawn from ``models[i % len(models)]``."""
    n = fit.shape[-1]
    rng = np.random.default_rng(seed)
    angle = _mean_axis_angle(st["xy"])
    batch = max(1, MAX_BATCH_SAMPLES // n)
    draws = {}
    for lo in range(0, n_resamples, batch):
        rows = np.arange(lo, min(lo + batch, n_resamples)) % len(models)
        noise = np.concatenate([draw_point_noise(rng, *models[k], int(np.sum(rows == k)), n, angle)
                                for k in range(len(models)) if np.any(rows == k)], axis=1)
        for key, values in _replicate(st, _as_points(fit[:, None, :] + noise)).items():
            draws.setdefault(key, []).append(np.asarray(values, float))
    noise_free = _replicate(st, _as_points(fit[:, None, :]))
    at_fit = {k: float(np.asarray(v, float).reshape(-1)[0]) for k, v in noise_free.items()}
    return {k: np.concatenate(v) for k, v in draws.items()}, at_fit


def _as_points(rows):
    """{keypoint: (x, y)} from rows (6, B, N) in the order of KEYPOINTS."""
    return {k: (rows[2 * i], rows[2 * i + 1]) for i, k in enumerate(KEYPOINTS)}


def _basic_interval(est, values, at_fit, *, angle=False, normal=True):
    """The basic bootstrap interval: the estimate less the deviations of the resamples from the fit's.

    The resamples stand to the fit (their noise-free truth) as the clip's estimate stands to
    the unknown truth, so their deviations carry the estimator's bias as well as its spread.
    With `normal`, the estimate less their mean, +- 1.96 of their standard deviation;
    otherwise less their 97.5 / 2.5 % points, the (B + 1) p-th of B ordered (Davison &
    Hinkley 1997, eq. 5.8), whose expected level is p.
    """
    dev = values - at_fit
    if angle:
        dev = (dev + 180.0) % 360.0 - 180.0
    if normal:
        centre, half = est - float(np.mean(dev)), 1.96 * float(np.std(dev, ddof=1))
        return [centre - half, centre + half]
    lo_q, hi_q = np.percentile(dev, [2.5, 97.5], method="weibull")
    return [float(est - hi_q), float(est - lo_q)]


def summary_intervals(st: dict, summary: dict, *, n_resamples: int, seed: int) -> dict:
    """``{key_ci95: [low, high]}`` for the keys of `CI95_KEYS` (NaN where there is no figure or no interval).

    Also the point-noise model the intervals assumed: ``{head,mid,tail}_noise_m`` (the
    standard deviation per coordinate) and ``noise_lag1_corr``, and ``ci95_missing``,
    ``{key: reason}`` for each key without an interval.
    """
    data = np.vstack([c for k in KEYPOINTS for c in st["xy"][k]])
    fit, column = _residual_model(st["t"], st["xy"], st["fs"], st["prov_beat_hz"], st["window_periods"], st["fits"],
                                  st["method"], st["cutoff_hz"])
    cov, rho = noise_model(data, fit, column)
    models = noise_models(st, fit, column, cov, rho, np.random.default_rng([seed, 1]))
    draws, at_fit = _draws(st, fit, models, n_resamples=n_resamples, seed=seed)
    out, missing = {}, {}
    for key in CI95_KEYS:
        if key == "model_rms_error_pct":
            continue  # the model comparison's (fishtrack.model.compare.rms_error_interval)
        est = summary.get(key, math.nan)
        values = draws.get(key, np.array([]))
        reason = _no_interval_reason(key, est, values, at_fit.get(key, math.nan), summary)
        if reason:
            out[f"{key}_ci95"], missing[key] = [math.nan, math.nan], reason
            continue
        out[f"{key}_ci95"] = _basic_interval(est, values, at_fit[key], angle=key == "head_tail_phase_deg",
                                             normal=key not in SKEWED_KEYS)
    out.update({f"{k}_noise_m": float(math.sqrt(max(cov[i, i], 0.0))) for i, k in enumerate(KEYPOINTS)})
    out["noise_lag1_corr"] = rho
    out["ci95_missing"] = missing
    return out


def _no_interval_reason(key, est, values, at_fit, summary):
    """Why `key` gets no interval ('' when it does)."""
    if not (isinstance(est, float) and math.isfinite(est)):
        if key == "turn_radius_bl" and summary.get("path_figures", "meaningful") != "meaningful":
            return f"no path figures ({summary.get('path_figures')})"
        if key == "turn_radius_bl" and isinstance(est, float) and math.isinf(est):
            return "a straight path (infinite radius)"
        return "the figure is not defined for this clip"
    if not len(values) or not math.isfinite(at_fit):
        return "the figure is not defined for the fitted trajectory"
    if not np.isfinite(values).all():
        return "the figure is undefined for some resampled trajectories (too close to its limit)"
    return ""
