"""Analytic fish trajectories in pixels for the estimator tests.

Follow-the-leader swimming on a closed-form path (straight, circular arc, S-curve): every
body point travels along the same path; the tail sits ``bias + A sin(2 pi f t)`` across
the path (positive to the fish's left), the head ``head_amp sin(2 pi f t + phase)`` (the
tail lags by ``phase_deg``). The truth of every figure comes from the closed form, with
H1 / H2 measured on a densely sampled copy (1 kHz), never from the code under test.
"""
import math

import numpy as np
import pandas as pd

PX_PER_M = 446.0  # the synth scale
BL = 0.254
D_HEAD, D_TAIL = 0.1, 0.15  # head ahead of / tail behind the mid point along the path, m


def _path(kind, radius_bl, arc, s_wavelength=1.2):
    """Point, unit tangent of the path at arc length `arc` (m)."""
    if kind == "straight":
        return arc, 0 * arc, np.ones_like(arc), 0 * arc
    if kind == "arc":
        r = radius_bl * BL
        th = arc / r
        return r * np.sin(th), r * (1 - np.cos(th)), np.cos(th), np.sin(th)
    # S-curve: heading theta(s) = theta0 sin(2 pi s / lambda), integrated on a fine grid
    grid = np.linspace(-1.0, arc.max() + 1.0, 200001)
    th = 0.5 * np.sin(2 * math.pi * grid / s_wavelength)
    x = np.concatenate([[0], np.cumsum(np.cos(0.5 * (th[1:] + th[:-1])) * np.diff(grid))])
    y = np.concatenate([[0], np.cumsum(np.sin(0.5 * (th[1:] + th[:-1])) * np.diff(grid))])
    tha = np.interp(arc, grid, th)
    return np.interp(arc, grid, x), np.interp(arc, grid, y), np.cos(tha), np.sin(tha)


def fish(kind="straight", *, radius_bl=2.0, fs=7.5, duration_s=12.0, beat_hz=2.0, tail_amp=0.03, bias=0.005,
         head_amp=0.01, phase_deg=60.0, speed=0.127, dense=False):
    """Keypoints (m, x right y up) at `fs` Hz as arrays, and the time."""
    t = np.arange(0, duration_s, 1.0 / (1000.0 if dense else fs))
    w = 2 * math.pi * beat_hz
    arc = speed * t

    def at(offset, lateral):
        px, py, tx, ty = _path(kind, radius_bl, arc + offset)
        return px - lateral * ty, py + lateral * tx

    pts = {"head": at(D_HEAD, head_amp * np.sin(w * t + math.radians(phase_deg))),
           "mid": at(0.0, 0 * t),
           "tail": at(-D_TAIL, bias + tail_amp * np.sin(w * t))}
    return t, pts


def _noise_m(rng, noise_px, n, corr):
    """Gaussian noise (m) of `noise_px` px per coordinate; lag-1 correlated (stationary AR(1)) when `corr` > 0."""
    if not noise_px:
        return 0.0
    z = rng.normal(0, noise_px, n)
    for i in range(1, n):
        z[i] = corr * z[i - 1] + math.sqrt(1 - corr ** 2) * z[i]
    return z / PX_PER_M


def points_px(kind="straight", *, fps=30.0, step=4, noise_px=0.0, seed=0, rotate=0.0, noise_corr=0.0, **kw):
    """A points table in pixels (x right, y down), every `step`-th frame at `fps`, optional noise and rotation.

    The noise is white (click noise) or, with `noise_corr`, AR(1) with that lag-1 correlation (a tracker's).
    """
    t, pts = fish(kind, fs=fps / step, **kw)
    rng = np.random.default_rng(seed)
    c, s = math.cos(rotate), math.sin(rotate)
    data = {"frame": np.arange(len(t)) * step}
    for k, (x, y) in pts.items():  # the noise is drawn before the rotation: a rotated copy of the same image
        x = x + _noise_m(rng, noise_px, len(t), noise_corr)
        y = y + _noise_m(rng, noise_px, len(t), noise_corr)
        xr, yr = c * x - s * y, s * x + c * y
        data[f"{k}_x_px"] = 800 + xr * PX_PER_M
        data[f"{k}_y_px"] = 600 - yr * PX_PER_M
    return pd.DataFrame(data)


def to_world(df):
    """The pixel table in metres (x right, y up), as the calibration does at PX_PER_M."""
    out = {"frame": df["frame"]}
    for k in ("head", "mid", "tail"):
        out[f"{k}_x_m"] = df[f"{k}_x_px"] / PX_PER_M
        out[f"{k}_y_m"] = -df[f"{k}_y_px"] / PX_PER_M
    return pd.DataFrame(out)


def truth(kind="straight", *, sample_hz=None, **kw):
    """The figures of `fish` from its closed form: amplitudes, H1 / H2, phase.

    H1 / H2 are the tail's peak deflections about the neutral axis line (through the mid,
    towards the beat-free head), on a dense copy (1 kHz): the beat's own peaks (the offset
    less the beat-free offset, the closed form with ``tail_amp=0``, at the crests and
    troughs of ``sin(2 pi f t)``) about the beat-free offset's mean over the clip (its
    samples at `sample_hz`; default: the dense record). On a steady path that is each
    cycle's maximum / minimum. On the S-curve, where the offset drifts by more than the
    beat, a cycle's own extremes would add the drift within the cycle, and the mean offset
    depends on the clip's span: hence the samples' mean.
    """
    kw = {k: v for k, v in kw.items() if k not in ("fps", "step", "noise_px", "seed", "rotate", "noise_corr")}
    t, pts = fish(kind, dense=True, **kw)
    beat_hz = kw.get("beat_hz", 2.0)
    mx, my = pts["mid"]
    ux, uy = fish(kind, dense=True, **{**kw, "head_amp": 0.0})[1]["head"]
    ux, uy = ux - mx, uy - my

    def offset(tail):
        return (ux * (tail[1] - my) - uy * (tail[0] - mx)) / np.hypot(ux, uy)

    off = offset(pts["tail"])
    off_free = offset(fish(kind, dense=True, **{**kw, "tail_amp": 0.0})[1]["tail"])
    period = 1.0 / beat_hz
    crests = np.arange(0.25 * period, t[-1], period)
    troughs = crests[crests + 0.5 * period <= t[-1]] + 0.5 * period
    beat = off - off_free
    samples = t if sample_hz is None else np.arange(0, t[-1], 1.0 / sample_hz)
    mean_offset = float(np.interp(samples, t, off_free).mean())
    duration = kw.get("duration_s", 12.0)
    return {"tail_beat_hz": beat_hz, "tail_amplitude_m": kw.get("tail_amp", 0.03),
            "head_amplitude_m": kw.get("head_amp", 0.01), "head_tail_phase_deg": kw.get("phase_deg", 60.0),
            "tail_h1_m": float(-np.interp(troughs, t, beat).mean()) - mean_offset,
            "tail_h2_m": float(np.interp(crests, t, beat).mean()) + mean_offset,
            "mean_speed_m_per_s": kw.get("speed", 0.127) if duration else math.nan,
            "turn_radius_bl": kw.get("radius_bl", 2.0) if kind == "arc" else math.nan}
