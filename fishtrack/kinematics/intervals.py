"""95 % intervals of the summary figures by a moving-block residual bootstrap of the points.

The points are split into a fit and residuals: with a tail beat, each coordinate's local
cubic + two-harmonic (amplitude-modulated) regression over the swimming reference's
window (`analysis._harmonic_trend` with the beat kept); without one, the trajectory fit.
The residuals (inflated by ``1 / sqrt(1 - h)``, ``h`` the fit's centre hat diagonal) are
resampled in moving blocks of one beat period (all six coordinates of a frame together,
so correlated tracker errors keep their correlation), added to the fit, and the stages of
`compute_kinematics` that the figures come from are run again on all resamples at once
(references, body axis, deflections, neutral axis, the fitted beat, the phase, the mid
path's length, the turning circle). The frequency and the circle are updated by one
Gauss-Newton step from the clip's estimate (the linearised estimator); the references
and the fitted beat use the clip's beat frequency. The interval is the 2.5-97.5 %
spread of the resamples about their median, placed about the clip's estimate.
"""
from __future__ import annotations

import math

import numpy as np

from fishtrack.kinematics import analysis as an
from fishtrack.kinematics import beatfit
from fishtrack.schema import CI95_KEYS, KEYPOINTS

MAX_BATCH_SAMPLES = 400_000  # resamples x samples per batch (memory)


def _residual_model(t, xy, fs, beat_hz, window_periods, fits):
    """Each coordinate's fit and its inflated residuals, arrays (6, N)."""
    rows = [c for k in KEYPOINTS for c in xy[k]]
    data = np.vstack(rows)
    if np.isfinite(beat_hz):
        fit, _ = an._harmonic_trend(data, fs, beat_hz, window_periods, full=True)
        n = data.shape[-1]
        probe = np.zeros(n)
        probe[n // 2] = 1.0
        h = float(an._harmonic_trend(probe, fs, beat_hz, window_periods, full=True)[0][n // 2])
    else:
        fit = np.vstack([f(t) for k in KEYPOINTS for f in (fits[k][0].f0, fits[k][1].f0)])
        h = 0.0
    return fit, (data - fit) / math.sqrt(max(1.0 - h, 1e-3))


def _block_indices(rng, n, block, n_resamples):
    """Moving-block bootstrap indices, shape (n_resamples, n)."""
    block = int(min(max(block, 1), n))
    n_blocks = -(-n // block)
    starts = rng.integers(0, n - block + 1, size=(n_resamples, n_blocks))
    return (starts[:, :, None] + np.arange(block)[None, None, :]).reshape(n_resamples, -1)[:, :n]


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
            from scipy.interpolate import CubicSpline
            sx = CubicSpline(t, an._butter_smooth(x, fs, cutoff_hz), axis=-1).derivative(1)
            sy = CubicSpline(t, an._butter_smooth(y, fs, cutoff_hz), axis=-1).derivative(1)

            def speed(nodes):
                return np.hypot(sx(nodes), sy(nodes))
    a, b = t[:-1], t[1:]
    half = (b - a) / 2
    nodes = (a + b)[:, None] / 2 + half[:, None] * an._GAUSS_X[None, :]
    return ((speed(nodes) * an._GAUSS_W).sum(-1) * half).sum(-1)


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
    length = _path_length(t, *refs["mid"], st["method"], st["cutoff_hz"], fs)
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


def summary_intervals(st: dict, summary: dict, *, n_resamples: int, seed: int) -> dict:
    """``{key_ci95: [low, high]}`` for the keys of `CI95_KEYS` (NaN where there is no figure or no interval)."""
    t, fs = st["t"], st["fs"]
    n = len(t)
    fit, resid = _residual_model(t, st["xy"], fs, st["prov_beat_hz"], st["window_periods"], st["fits"])
    period = fs / st["beat_hz"] if np.isfinite(st["beat_hz"]) else 1.0
    idx = _block_indices(np.random.default_rng(seed), n, int(round(period)), n_resamples)
    batch = max(1, MAX_BATCH_SAMPLES // n)
    draws = {}
    for lo in range(0, n_resamples, batch):
        rs = resid[:, idx[lo:lo + batch]]  # (6, B, N)
        xs = {k: (fit[2 * i][None, :] + rs[2 * i], fit[2 * i + 1][None, :] + rs[2 * i + 1])
              for i, k in enumerate(KEYPOINTS)}
        for key, values in _replicate(st, xs).items():
            draws.setdefault(key, []).append(np.asarray(values, float))
    out = {}
    for key in CI95_KEYS:
        est = summary.get(key, math.nan)
        values = np.concatenate(draws[key]) if key in draws else np.array([])
        if not (isinstance(est, float) and math.isfinite(est)) or not np.isfinite(values).all() or not len(values):
            out[f"{key}_ci95"] = [math.nan, math.nan]
            continue
        centre = np.median(values)
        if key == "head_tail_phase_deg":  # angles: about the median, wrapped
            values = (values - centre + 180.0) % 360.0 - 180.0 + centre
        lo_q, hi_q = np.percentile(values, [2.5, 97.5])
        out[f"{key}_ci95"] = [float(est + lo_q - centre), float(est + hi_q - centre)]
    return out
