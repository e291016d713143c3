"""Kinematics of a swimming fish from head / mid / tail points in world units.

The corrected, orientation-independent version of the 2007 script's analysis (thesis
Appendix D, Sec. 5.3), plus the swimming metrics the thesis needs (tail-beat frequency,
the tail deflections H1 / H2 of Table 5.1, the head-tail phase).

Conventions (DESIGN.md): world x right, y up, metres, seconds; angles counter-clockwise
from +x; a left (counter-clockwise) turn has positive curvature, turn rate and turning
radius; lateral deflection is positive to the fish's left.

Pipeline of `compute_kinematics`
--------------------------------
1. The rows are put on a regular grid of frames (missing frames become NaN rows).
   Interior NaN gaps of at most ``max_gap_frames`` samples are bridged by a cubic spline
   through the keypoint's valid samples (counted in the summary); longer gaps are never
   filled: the analysis then runs on the longest stretch without one, with a warning.
2. Each keypoint's x(t), y(t) is smoothed (``smoothing``): the script's 4th-order
   polynomial in centred and scaled time (``poly4``), a zero-phase Butterworth filter
   whose cut-off is chosen by the residual-autocorrelation rule (``butter``), or a
   cubic smoothing spline with the same frequency response at that cut-off
   (``spline``). When the clip has a tail beat, the fits are of the swimming references
   (step 4), so the fitted path is the swimming path, not the beat's wiggle.
   ``auto`` (the default) uses ``poly4`` when it fits the path as well as the filter
   does (at most ``auto_poly4_max_frames`` samples, a path turning by at most
   ``auto_poly4_max_turn_deg``, a residual within 1.5 times the filter's plus 1e-4 of
   the path's extent): what the 2007 script did for its 4-14 s clips; else ``butter``
   (long clips, sharp turns, starts from rest).
3. Speed, acceleration, curvature and arc length of the mid point come from that fit.
4. The tail-beat frequency comes from the tail's lateral position in the body frame; a
   *swimming reference* per keypoint (its trajectory with the tail beat removed) is a
   local cubic + two-harmonic (amplitude-modulated) regression over
   ``path_window_periods`` beat periods, exact for a steady periodic beat on a smoothly
   curving path. (Steps 2-3 use these references; the frequency is refined on the final
   tail deflection.)
5. Lateral deflection (``lateral_method``):

   - ``auto`` (default): ``path`` when the path figures are meaningful (step 6), else
     ``line`` (a fish that does not travel: from the body's mean axis).
   - ``path``: the keypoint's signed distance from its own swimming reference,
     across the reference's direction of travel (across the body axis where the
     reference is too slow to have one). A turning fish does not read as deflection
     (it works for a fish swimming in place too, across its local body axis).
   - ``line``: the signed distance from a straight line fitted to the keypoint's points
     by total least squares, oriented by the body axis (orientation-free; the body axis
     itself when the points spread across the body). Right only for a straight swim,
     and for a fish that stays in place.
6. Path figures (turn radius, curvature, path turn, heading change, turn rate) are NaN
   when the mid travels less than ``path_min_distance_bl`` body lengths or less than ten
   times its scatter (a fish holding station in a flume); ``path_figures`` in the summary
   says so. With ``flow_speed_m_per_s``, the speed through the water is the ground
   velocity less the flow's (`fishtrack.kinematics.flume`).

The 2007 script's own numbers are in `fishtrack.legacy.script`.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.polynomial import Polynomial
from scipy import interpolate, optimize, signal

from fishtrack.config import KinematicsConfig
from fishtrack.errors import PointsError, UsageError, require_positive
from fishtrack.kinematics import beatfit, flume
from fishtrack.schema import KEYPOINTS

SMOOTHING_METHODS = ("auto", "poly4", "butter", "spline")
LATERAL_METHODS = ("auto", "path", "line")
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
PEAK_EDGE_PERIODS = 0.5
SAMPLED_KEYS = ("tail_amplitude_sampled_m", "tail_h1_sampled_m", "tail_h2_sampled_m", "head_amplitude_sampled_m",
                "mid_amplitude_sampled_m")  # the means of the sampled peaks (diagnostics)
MIN_CI_RESAMPLES = 40  # fewer resamples cannot place a 2.5 % point
MODULATED = True  # beat terms times tau in the swimming reference (see _harmonic_trend)
# ... and times tau^2 at a few samples per beat: on a turn the beat's direction turns with the
# path within the window (by up to +-0.5 rad over the 7.5 Hz window on an arc of 1 BL), which a
# linear drift leaves partly in the trend: the lateral deflections came out 0.8 % large there
MODULATION_ORDER = 2


# == input checks, grid and gaps ========================================================
def _world_columns():
    return [f"{k}_{a}_m" for k in KEYPOINTS for a in ("x", "y")]


def _check_inputs(world_df, fps, body_length_m, smoothing, lateral_method, source):
    fps = require_positive(fps, "--fps")
    if not (body_length_m is not None and math.isfinite(float(body_length_m)) and body_length_m > 0):
        raise UsageError(f"--body-length-m must be a positive number, but got {body_length_m}")
    if smoothing not in SMOOTHING_METHODS:
        raise UsageError(f"invalid --smoothing {smoothing!r}; must be one of {list(SMOOTHING_METHODS)}")
    if lateral_method not in LATERAL_METHODS:
        raise UsageError(f"invalid --lateral {lateral_method!r}; must be one of {list(LATERAL_METHODS)}")
    required = ["frame", *_world_columns()]
    missing = [c for c in required if c not in world_df.columns]
    if missing:
        raise PointsError(f"'{source}' lacks column(s) {missing}; expected at least {required}")
    if len(world_df) == 0:
        raise PointsError(f"'{source}' has no rows; expected one row per frame")
    frames = pd.to_numeric(world_df["frame"], errors="coerce").to_numpy(float)
    if not np.all(np.isfinite(frames)) or np.any(frames != np.round(frames)):
        row = int(np.flatnonzero(~np.isfinite(frames) | (frames != np.round(frames)))[0])
        raise PointsError(f"'{source}' column 'frame' row {row + 2}: expected a whole frame index, "
                          f"but got {world_df['frame'].iloc[row]!r}")
    d = np.diff(frames)
    if np.any(d <= 0):
        row = int(np.flatnonzero(d <= 0)[0]) + 1
        raise PointsError(f"'{source}' frames are not strictly increasing: frame {int(frames[row])} "
                          f"follows frame {int(frames[row - 1])}; expected sorted, unique frames")
    coords = {}
    for c in _world_columns():
        column = world_df[c]
        if not pd.api.types.is_numeric_dtype(column):
            numeric = pd.to_numeric(column, errors="coerce")
            bad = numeric.isna() & column.notna() & (column.astype(str).str.strip() != "")
            if bad.any():
                row = int(np.flatnonzero(bad.to_numpy())[0])
                raise PointsError(f"'{source}' column '{c}' row {row + 2}: expected a number, "
                                  f"but got {column.iloc[row]!r}")
            column = numeric
        values = column.to_numpy(float)
        coords[c] = np.where(np.isfinite(values), values, np.nan)
    return fps, float(body_length_m), frames.astype(np.int64), coords


def _regular_grid(frames: np.ndarray):
    """A regular frame grid covering `frames` (step = gcd of the differences)."""
    if len(frames) == 1:
        return frames.copy(), 1
    step = int(np.gcd.reduce(np.diff(frames)))
    grid = np.arange(frames[0], frames[-1] + 1, step, dtype=np.int64)
    return grid, step


def _runs(mask: np.ndarray):
    """(start, stop) of the runs of True in a boolean array."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[::2], edges[1::2]))


def _bridge(values: np.ndarray, t: np.ndarray, max_gap: int):
    """Fill interior NaN runs of at most `max_gap` samples by a cubic spline.

    Returns the filled array and a boolean mask of the filled samples. Leading and
    trailing NaN and longer gaps stay NaN.
    """
    out = values.copy()
    filled = np.zeros(len(values), bool)
    valid = np.isfinite(values)
    if valid.sum() < 2:
        return out, filled
    gaps = [(a, b) for a, b in _runs(~valid) if a > 0 and b < len(values) and b - a <= max_gap]
    if not gaps:
        return out, filled
    kind = interpolate.CubicSpline(t[valid], values[valid]) if valid.sum() >= 4 else None
    for a, b in gaps:
        if kind is None:
            out[a:b] = np.interp(t[a:b], t[valid], values[valid])
        else:
            out[a:b] = kind(t[a:b])
        filled[a:b] = True
    return out, filled


# == smoothing fits ======================================================================
class _Fit:
    """A smoothed 1-D signal v(t) with its first two derivatives, callable on any t."""

    def __init__(self, f0, f1, f2, method, cutoff_hz=math.nan):
        self.f0, self.f1, self.f2 = f0, f1, f2
        self.method = method
        self.cutoff_hz = cutoff_hz


def _fit_poly4(t, v):
    # numpy.polynomial maps t onto [-1, 1] (centred, scaled): well conditioned for long
    # clips, unlike the script's polyfit in absolute time (seed note 14).
    p = Polynomial.fit(t, v, 4)
    d1 = p.deriv(1)
    d2 = p.deriv(2)
    return _Fit(p, d1, d2, "poly4")


def _fit_spline(t, v, lam=None):
    """Cubic smoothing spline (penalty `lam`; None: generalised cross-validation, slow).

    Its natural end conditions (zero second derivative) would straighten a curving path
    at both ends, so the record is first extended by a quadratic fitted to each end
    (as for the Butterworth filter) and the spline is used on the record only.
    """
    n = len(t)
    dt = float(np.median(np.diff(t)))
    pad = int(min(max(n // 8, 5), 30))
    fit_n = int(min(n, max(pad, 5)))
    idx = np.arange(fit_n, dtype=float)
    head = np.polynomial.Polynomial.fit(idx, v[:fit_n], min(2, fit_n - 1))
    tail = np.polynomial.Polynomial.fit(idx, v[n - fit_n:], min(2, fit_n - 1))
    t_ext = np.concatenate([t[0] + dt * np.arange(-pad, 0), t, t[-1] + dt * np.arange(1, pad + 1)])
    v_ext = np.concatenate([head(np.arange(-pad, 0, dtype=float)), v,
                            tail(np.arange(fit_n, fit_n + pad, dtype=float))])
    spline = interpolate.make_smoothing_spline(t_ext, v_ext, lam=lam)
    return _Fit(spline, spline.derivative(1), spline.derivative(2), "spline")


def _butter_smooth(v, fs, cutoff_hz, order=2):
    """Zero-phase Butterworth low-pass (order 2, run forward and back).

    The record is extended at both ends by a quadratic fitted to its first / last
    stretch (about one cut-off period), so that a curving path is not bent at its ends
    as the usual odd reflection does.
    """
    v = np.asarray(v, float)
    n = v.shape[-1]
    sos = signal.butter(order, cutoff_hz, btype="low", fs=fs, output="sos")
    pad = int(min(max(3 * fs / cutoff_hz, 9), 4 * n))
    fit_n = int(min(n, max(fs / cutoff_hz, 5)))
    deg = min(2, fit_n - 1)
    idx = np.arange(fit_n, dtype=float)
    flat = v.reshape(-1, n)
    # least squares by one pseudo-inverse for all rows (polyfit's solver is slow on many rows)
    fit_rows = np.linalg.pinv(np.polynomial.polynomial.polyvander(idx, deg))
    head = fit_rows @ flat[:, :fit_n].T
    tail = fit_rows @ flat[:, n - fit_n:].T
    before = np.polynomial.polynomial.polyval(np.arange(-pad, 0, dtype=float), head)
    after = np.polynomial.polynomial.polyval(np.arange(fit_n, fit_n + pad, dtype=float), tail)
    extended = np.concatenate([before, flat, after], axis=-1)
    out = signal.sosfiltfilt(sos, extended, padtype=None, axis=-1)[:, pad:pad + n]
    return out.reshape(v.shape)


def _residual_autocorrelation_cutoff(signals, fs, f_max=None):
    """Butterworth cut-off whose residuals look most like white noise.

    The residual-autocorrelation rule (Challis 1999) that Kinovea uses: for each
    candidate cut-off, filter, take the residuals ``raw - filtered``, and score them by
    the sum of their squared autocorrelation coefficients over the first lags; the
    cut-off with the lowest score leaves residuals that are closest to white noise.
    The score is summed over all `signals` (x and y of the mid point). Candidates run
    from half a cycle per record to ``min(f_max, 0.45 fs)``.
    """
    signals = np.asarray(signals, float)
    n = signals.shape[-1]
    duration = (n - 1) / fs
    f_lo = max(0.5 / duration, 0.01 * fs)
    f_hi = 0.45 * fs if f_max is None else min(0.45 * fs, f_max)
    if not f_hi > f_lo:
        return f_hi
    n_lags = max(1, min(10, n // 4))
    best, best_score = f_hi, math.inf
    for fc in np.geomspace(f_lo, f_hi, 24):
        r = signals - _butter_smooth(signals, fs, fc)
        r = r - r.mean(axis=-1, keepdims=True)
        denom = np.einsum("ij,ij->i", r, r)
        ok = denom > 1e-30
        if not ok.any():
            continue
        r = r[ok]
        acf = np.stack([np.einsum("ij,ij->i", r[:, :-k], r[:, k:]) for k in range(1, n_lags + 1)], axis=1)
        score = float(np.sum((acf / denom[ok][:, None]) ** 2))
        if score < best_score:
            best, best_score = fc, score
    return float(best)


def _fit_butter(t, v, fs, cutoff_hz):
    smoothed = _butter_smooth(v, fs, cutoff_hz)
    spline = interpolate.CubicSpline(t, smoothed)
    return _Fit(spline, spline.derivative(1), spline.derivative(2), "butter", cutoff_hz)


def _path_turn_deg(fit_x, fit_y, t):
    """Total change of direction of a fitted path, degrees."""
    dx, dy = fit_x.f1(t), fit_y.f1(t)
    angle = np.unwrap(np.arctan2(dy, dx))
    return float(np.degrees(np.ptp(angle)))


def _fit_keypoints(t, xy, fs, smoothing, config, beat_hz=math.nan):
    """Smooth every keypoint's x(t), y(t). Returns (fits dict, method used, cutoff).

    With a tail beat at `beat_hz`, the signals are normally the swimming references (beat
    already removed); the Butterworth cut-off is still capped at half the beat frequency,
    so that the fitted path is never the beat's wiggle (which would inflate the speed).
    """
    method = smoothing
    if method == "auto":
        # the script's polynomial when it fits the path as well as the filter does (short,
        # gently curving clips without a start from rest), else the Butterworth filter
        method = "butter"
        if len(t) <= config.auto_poly4_max_frames:
            mx, my = xy["mid"]
            fx, fy = _fit_poly4(t, mx), _fit_poly4(t, my)
            if _path_turn_deg(fx, fy, t) <= config.auto_poly4_max_turn_deg:
                cutoff = config.butter_cutoff_hz or _residual_autocorrelation_cutoff(
                    [mx, my], fs, 0.5 * beat_hz if np.isfinite(beat_hz) else None)
                smooth = _butter_smooth(np.vstack([mx, my]), fs, cutoff)
                rms_poly = math.sqrt(np.mean((mx - fx.f0(t)) ** 2 + (my - fy.f0(t)) ** 2))
                rms_butter = math.sqrt(np.mean((mx - smooth[0]) ** 2 + (my - smooth[1]) ** 2))
                scale = float(np.hypot(np.ptp(mx), np.ptp(my)))
                if rms_poly <= 1.5 * rms_butter + 1e-4 * scale:
                    method = "poly4"
    fits = {}
    cutoffs = []
    auto_cutoff = None
    for k in KEYPOINTS:
        x, y = xy[k]
        if method == "poly4":
            fits[k] = (_fit_poly4(t, x), _fit_poly4(t, y))
        else:
            cutoff = config.butter_cutoff_hz
            if cutoff is None:
                if auto_cutoff is None:  # one cut-off, from the mid point, for all keypoints
                    auto_cutoff = _residual_autocorrelation_cutoff(
                        [xy["mid"][0], xy["mid"][1]], fs, 0.5 * beat_hz if np.isfinite(beat_hz) else None)
                cutoff = auto_cutoff
            elif not 0 < cutoff < fs / 2:
                raise UsageError(f"butter_cutoff_hz must lie in (0, {fs / 2:g}) Hz (half the frame rate), "
                                 f"but got {cutoff}")
            cutoffs.append(cutoff)
            if method == "spline":
                # the cubic smoothing spline's response 1 / (1 + lam dt (2 pi f)^4) equals the
                # squared response of the forward-backward Butterworth at the same cut-off
                lam = 1.0 / ((1.0 / fs) * (2 * math.pi * cutoff) ** 4)
                fits[k] = (_fit_spline(t, x, lam), _fit_spline(t, y, lam))
            else:
                fits[k] = (_fit_butter(t, x, fs, cutoff), _fit_butter(t, y, fs, cutoff))
    mid_cutoff = cutoffs[1] if cutoffs else math.nan
    return fits, method, mid_cutoff


def _arc_length(fit_x, fit_y, t):
    """Cumulative arc length at each t (from t[0]), by 5-point Gauss-Legendre per interval."""
    a, b = t[:-1], t[1:]
    half = (b - a) / 2
    nodes = (a + b)[:, None] / 2 + half[:, None] * _GAUSS_X[None, :]
    speed = np.hypot(fit_x.f1(nodes), fit_y.f1(nodes))
    pieces = (speed * _GAUSS_W[None, :]).sum(axis=1) * half
    return np.concatenate([[0.0], np.cumsum(pieces)])


# == tail beat: frequency, sinusoid fits, peaks ===========================================
def _sinusoid_fit(t, s, f_hz):
    """Least-squares ``cubic(t) + a cos(wt) + b sin(wt)``: (amplitude, phase_rad, r2).

    ``r2`` is the share of the variance left after the cubic trend that the sinusoid
    explains; the cubic absorbs slow drifts (an s-shaped path).
    The phase ``theta`` is that of ``A cos(w t - theta)``: a later peak has a larger theta.
    """
    span = float(t[-1] - t[0]) or 1.0
    tc = (t - t.mean()) / span
    w = 2 * math.pi * f_hz
    trend_cols = [np.ones_like(tc), tc, tc ** 2, tc ** 3]
    design = np.column_stack(trend_cols + [np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(design, s, rcond=None)
    trend_only, *_ = np.linalg.lstsq(design[:, :4], s, rcond=None)
    detrended = s - design[:, :4] @ trend_only
    resid = s - design @ coef
    denom = float(np.dot(detrended, detrended))
    r2 = 1.0 - float(np.dot(resid, resid)) / denom if denom > 0 else 0.0
    return float(math.hypot(coef[4], coef[5])), float(math.atan2(coef[5], coef[4])), r2


def estimate_frequency(t, s, *, min_cycles: float = 1.5, min_r2: float = 0.2):
    """Dominant frequency of an oscillating signal, to a small fraction of an FFT bin.

    A Hann-windowed, 8x zero-padded FFT of the signal less a cubic trend, weighted by
    frequency (the derivative's spectrum, so that slow drifts do not win), finds the
    peak; the frequency is then refined by maximising the share of variance explained by
    a least-squares sinusoid (with a cubic trend), which is unbiased for a sinusoid even
    over few cycles.

    Parameters
    ----------
    t : ndarray of shape (N,)
        Uniformly spaced times, s.
    s : ndarray of shape (N,) or (M, N)
        The signal (finite); M rows (e.g. x and y of a vector) share one frequency, their
        spectra add (rotation invariant for the two components of a vector).
    min_cycles : float
        Fewer cycles than this in the record: NaN.
    min_r2 : float
        The sinusoid must explain at least this share of the detrended variance.

    Returns
    -------
    f_hz : float
        NaN when the signal does not oscillate clearly.
    r2 : float
        Share of variance the sinusoid explains.
    """
    n = len(t)
    if n < 6:
        return math.nan, 0.0
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    duration = n * dt
    s = np.atleast_2d(np.asarray(s, float))
    tc = (t - t.mean()) / (float(t[-1] - t[0]) or 1.0)
    cubic = np.polynomial.polynomial.polyfit(tc, s.T, 3)
    detr = s - np.polynomial.polynomial.polyval(tc, cubic)
    scale = float(np.max(np.abs(s - np.mean(s, axis=1, keepdims=True)))) if n else 0.0
    if not np.std(detr) > 1e-9 * max(scale, 1e-300) or not np.std(detr) > 0:
        return math.nan, 0.0
    nfft = int(2 ** math.ceil(math.log2(8 * n)))
    freqs = np.fft.rfftfreq(nfft, dt)
    # weighted by frequency (as the spectrum of the derivative) so that slow drifts left
    # over by the cubic do not win over the beat; rows (x and y of a vector) add their power
    power = (np.abs(np.fft.rfft(detr * np.hanning(n), nfft, axis=-1)) ** 2).sum(axis=0)
    spectrum = np.sqrt(power) * freqs
    allowed = (freqs >= min_cycles / duration * 0.8) & (freqs < fs / 2)
    if not allowed.any():
        return math.nan, 0.0
    i = int(np.flatnonzero(allowed)[np.argmax(spectrum[allowed])])
    f0 = float(freqs[i])
    df = fs / nfft

    # share of variance (after a cubic trend) a sinusoid at f explains, for many f at once
    tq = (t - t.mean()) / (float(t[-1] - t[0]) or 1.0)
    q, _ = np.linalg.qr(np.column_stack([np.ones_like(tq), tq, tq ** 2, tq ** 3]))
    resid = s - (s @ q) @ q.T  # rows less their cubic trend
    ss = np.einsum("ij,ij->i", resid, resid)

    def r2_of(freqs):
        freqs = np.atleast_1d(np.asarray(freqs, float))
        arg = 2 * math.pi * np.outer(t, freqs)
        c, sn = np.cos(arg), np.sin(arg)
        c -= q @ (q.T @ c)
        sn -= q @ (q.T @ sn)
        cc, ss_, cs = (c * c).sum(0), (sn * sn).sum(0), (c * sn).sum(0)
        det = cc * ss_ - cs ** 2
        out = np.zeros(len(freqs))
        for row, total in zip(resid, ss):
            if total <= 0:
                continue
            a, b = row @ c, row @ sn
            with np.errstate(invalid="ignore", divide="ignore"):
                explained = (ss_ * a ** 2 - 2 * cs * a * b + cc * b ** 2) / det
            out += np.nan_to_num(explained / total)
        return out / len(resid)

    def cost(f):
        return -float(r2_of(f)[0])

    # the windowed, detrended spectrum's peak can sit a bin off on short records: search
    # the least-squares fit over +-1 Fourier bin (1 / duration) first, then refine
    bin_hz = 1.0 / duration
    grid = np.linspace(max(f0 - bin_hz, df * 0.5), min(f0 + bin_hz, fs / 2), 33)
    best = float(grid[int(np.argmax(r2_of(grid)))])
    step_hz = float(grid[1] - grid[0])
    lo, hi = max(best - step_hz, df * 0.5), min(best + step_hz, fs / 2)
    result = optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                                      options={"xatol": 1e-7 * f0})
    f_hz = float(result.x)
    r2 = -float(result.fun)
    if f_hz * duration < min_cycles or r2 < min_r2:
        return math.nan, r2
    return f_hz, r2


def _peaks(s, period_samples, edge_periods=PEAK_EDGE_PERIODS, *, detect=None):
    """Maxima and minima of an oscillating signal, one per beat cycle, robust to noise.

    Candidate peaks are found on a copy low-passed at 2.5 beat frequencies. Each peak's
    value is then that of a least-squares fit of ``c0 + c1 tau + sum_k a_k cos(k w tau) +
    b_k sin(k w tau)`` (k = 1, 2 below 0.45 fs) to the one beat period of raw samples
    around it, maximised (minimised) within a quarter period: noise of the points then
    averages out instead of inflating the extremes, and the cycle-to-cycle variation of a
    real beat is kept. With fewer than 8 samples per period, a 3-point parabola through
    the raw samples is used instead. Peaks closer than `edge_periods` periods to either
    end are left out when the record holds at least three more periods (the swimming
    reference is fitted one sided there). `detect` (same length), if given, is the signal
    the candidates are found on instead (e.g. `s` with a slow swing removed, which would
    otherwise swamp the prominence test); the values still come from `s`.
    """
    s = np.asarray(s, float)
    d = s if detect is None else np.asarray(detect, float)
    n = len(s)
    distance = max(1, int(0.6 * period_samples))
    edge = int(round(edge_periods * period_samples))
    if n < 2 * edge + 3 * period_samples:
        edge = 0
    beat_per_sample = 1.0 / period_samples  # cycles per sample
    if period_samples >= 8 and n >= 12:
        sm = _butter_smooth(d, 1.0, min(2.5 * beat_per_sample, 0.45))
    else:
        sm = d
    p2p = float(np.percentile(sm, 95) - np.percentile(sm, 5))
    prominence = 0.2 * p2p if p2p > 0 else None
    maxima, _ = signal.find_peaks(sm, distance=distance, prominence=prominence)
    minima, _ = signal.find_peaks(-sm, distance=distance, prominence=prominence)
    maxima = maxima[(maxima >= edge) & (maxima < n - edge)]
    minima = minima[(minima >= edge) & (minima < n - edge)]
    if period_samples < 8:
        def value(i, sign):
            if not 0 < i < n - 1:
                return math.nan
            a, b, c = s[i - 1], s[i], s[i + 1]
            denom = a - 2 * b + c
            return b - (a - c) ** 2 / (8 * denom) if denom != 0 else b
    else:
        w = 2 * math.pi * beat_per_sample
        half = int(round(period_samples / 2))
        n_harm = max(1, min(2, int(0.45 * period_samples)))
        fine = np.linspace(-period_samples / 4, period_samples / 4, 41)

        def design(tau):
            cols = [np.ones_like(tau), tau / half]
            for k in range(1, n_harm + 1):
                cols += [np.cos(k * w * tau), np.sin(k * w * tau)]
            return np.column_stack(cols)

        def value(i, sign):
            lo, hi = i - half, i + half + 1
            if lo < 0 or hi > n:
                return math.nan
            tau = np.arange(lo, hi, dtype=float) - i
            coef, *_ = np.linalg.lstsq(design(tau), s[lo:hi], rcond=None)
            curve = design(fine) @ coef
            return float(curve.max() if sign > 0 else curve.min())

    highs = np.array([value(i, 1) for i in maxima])
    lows = np.array([value(i, -1) for i in minima])
    return highs[np.isfinite(highs)], lows[np.isfinite(lows)]


# == swimming reference (tail beat removed) ==================================================
def _harmonic_trend(s, fs, f_hz, window_periods, *, degree=3, n_harmonics=2, modulated=MODULATED, full=False):
    """Trend of `s` (and its slope) with a periodic beat at `f_hz` removed.

    At each sample, fit ``poly(tau) + sum_k (a_k + c_k tau + e_k tau^2) cos(k w tau) + (b_k
    + d_k tau + g_k tau^2) sin(k w tau)`` by least squares over a window of `window_periods`
    periods (tau = time from that sample; the ``tau`` and ``tau^2`` terms, with `modulated`,
    absorb a beat whose amplitude or direction drifts within the window, as on a turn,
    where the beat's direction turns with the path); the trend is the
    polynomial's value, the slope its derivative at tau = 0. Harmonics above 0.45 fs are
    dropped (they would alias onto the trend). On uniform
    samples the interior estimate is a fixed linear filter; near the ends the window stops
    at the record's edge and is fitted one sided. `s` may hold many signals, shape
    (..., N); with `full`, ``trend`` is the whole fit (beat included) at tau = 0.

    Returns
    -------
    trend, slope : ndarray of shape (N,)
    """
    n = np.shape(s)[-1]
    w = 2 * math.pi * f_hz / fs  # rad per sample
    # harmonics above 0.45 of the sampling rate alias onto the trend: leave them out
    n_harmonics = max(1, min(n_harmonics, int(0.45 * fs / f_hz)))
    m = int(round(window_periods * fs / f_hz))
    # the beat's drift to second order only at a few samples per beat (one harmonic): at 30 Hz
    # it doubled the amplitudes' spread under point noise, for a bias of at most 0.4 %
    order = (MODULATION_ORDER if n_harmonics == 1 else 1) if modulated else 0
    n_params = degree + 1 + 2 * n_harmonics * (1 + order)
    m = max(m, n_params + 4)
    if m % 2 == 0:
        m += 1
    m = min(m, n if n % 2 else n - 1) if m > n else m
    half = m // 2

    def design(tau):
        cols = [tau ** p for p in range(degree + 1)]
        scale = max(float(np.max(np.abs(tau))), 1.0)
        for k in range(1, n_harmonics + 1):
            c, s_ = np.cos(k * w * tau), np.sin(k * w * tau)
            cols += [c, s_]
            for p in range(1, order + 1):  # a beat whose amplitude or direction drifts within the window
                cols += [(tau / scale) ** p * c, (tau / scale) ** p * s_]
        return np.column_stack(cols)

    s = np.asarray(s, float)
    rows = (0, 1)
    at0 = design(np.zeros(1))[0]  # the fit's value at tau = 0: the trend's and the beat's terms
    trend = np.empty(s.shape)
    slope = np.empty(s.shape)
    if m >= n:  # short record: one window, every sample its own centre
        idx = np.arange(n, dtype=float)
        for i in range(n):
            pinv = np.linalg.pinv(design(idx - i))
            first = at0 @ pinv if full else pinv[rows[0]]
            trend[..., i] = s @ first
            slope[..., i] = s @ pinv[rows[1]] * fs
        return trend, slope
    tau = np.arange(-half, half + 1, dtype=float)
    pinv = np.linalg.pinv(design(tau))
    first = at0 @ pinv if full else pinv[0]
    # the first two rows of the pseudo-inverse as a fixed FIR filter (windows x rows)
    views = np.lib.stride_tricks.sliding_window_view(s, m, axis=-1)
    trend[..., half:n - half] = views @ first
    slope[..., half:n - half] = views @ pinv[1] * fs
    base = np.arange(m, dtype=float)
    for i in list(range(half)) + list(range(n - half, n)):
        start = 0 if i < half else n - m
        p = np.linalg.pinv(design(base - (i - start)))
        seg = s[..., start:start + m]
        trend[..., i] = seg @ (at0 @ p if full else p[0])
        slope[..., i] = seg @ p[1] * fs
    return trend, slope


def _tls_line(x, y):
    """Centroid and unit direction of the total-least-squares line, and its singular values."""
    c = np.array([x.mean(), y.mean()])
    pts = np.column_stack([x, y]) - c
    _, sv, vt = np.linalg.svd(pts, full_matrices=False)
    return c, vt[0], sv


def _unit(vx, vy):
    norm = np.hypot(vx, vy)
    with np.errstate(invalid="ignore", divide="ignore"):
        return vx / norm, vy / norm


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


# == circle fit ================================================================================
def fit_circle(x, y):
    """Geometric least-squares circle through points: (xc, yc, radius), radius inf if straight.

    Starts from the algebraic (Kasa) fit and minimises the orthogonal distances.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    xm, ym = x.mean(), y.mean()
    u, v = x - xm, y - ym
    extent = float(np.hypot(np.ptp(u), np.ptp(v)))
    if not extent > 0:
        return math.nan, math.nan, math.nan
    us, vs = u / extent, v / extent
    sv = np.linalg.svd(np.column_stack([us, vs]), compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:  # collinear
        return math.inf, math.inf, math.inf
    design = np.column_stack([us, vs, np.ones_like(us)])
    rhs = -(us ** 2 + vs ** 2)
    coef, *_ = np.linalg.lstsq(design, rhs, rcond=None)
    d_, e_, f_ = coef
    xc0, yc0 = -d_ / 2, -e_ / 2
    r0_sq = xc0 ** 2 + yc0 ** 2 - f_
    # a radius of more than 1000 path extents turns by less than 0.06 degrees: straight
    if not (np.isfinite(r0_sq) and r0_sq > 0) or math.sqrt(r0_sq) > 1e3:
        return math.inf, math.inf, math.inf

    def residuals(p):
        return np.hypot(us - p[0], vs - p[1]) - p[2]

    res = optimize.least_squares(residuals, [xc0, yc0, math.sqrt(r0_sq)], method="lm")
    xc, yc, r = res.x
    if not np.isfinite(r) or abs(r) > 1e3:
        return math.inf, math.inf, math.inf
    return float(xc * extent + xm), float(yc * extent + ym), float(abs(r) * extent)


def _axis_offset(tail, tail_ref, mid_ref, bx, by):
    """Signed distance (m, positive left) of the tail from the body's neutral axis line.

    The neutral axis at each sample is the straight line through the mid's swimming
    reference (tail beat removed) along the beat-free body axis ``(bx, by)`` (unit
    vector, mid reference -> head reference): the front body's axis, from which the
    thesis measures the tail deflection H and the tail angle ``tan psi = H / (L - a)``
    (Eq. 2.9, 2.15); the bias (Eq. 2.17) shifts the tail's mean off it. Both are short,
    local and smoothed over several beats, so sub-pixel point noise barely moves them
    (the 2007 script had no such quantity; a path-projection estimate was unstable).

    Returns
    -------
    offset : ndarray of shape (N,)
        The tail point's distance from the axis line (H1 / H2 are its mean peaks).
    ref_offset : ndarray of shape (N,)
        The tail's *reference*'s distance from the line (the slow part of `offset`).
    mean_offset : float
        Its median over samples.
    """
    offset = _cross(bx, by, tail[0] - mid_ref[0], tail[1] - mid_ref[1])
    ref_offset = _cross(bx, by, tail_ref[0] - mid_ref[0], tail_ref[1] - mid_ref[1])
    return offset, ref_offset, float(np.nanmedian(ref_offset))


# == stages of compute_kinematics ================================================================
@dataclass(frozen=True)
class _Grid:
    """The points on the regular frame grid: world coordinates (m) per column, short gaps bridged."""

    frames: np.ndarray
    step: int
    time_s: np.ndarray
    values: dict
    missing: np.ndarray  # a keypoint missing in the input
    bridged: np.ndarray  # a coordinate filled by `_bridge`


def _gridded_points(frames, coords, fps, config, source) -> _Grid:
    """Put the checked points on a regular frame grid (missing frames NaN) and bridge short gaps."""
    grid_len = 1 if len(frames) == 1 else (frames[-1] - frames[0]) // int(np.gcd.reduce(np.diff(frames))) + 1
    if grid_len > 10 * len(frames) + 100_000:
        raise PointsError(f"'{source}': {len(frames)} frames spread over frames {frames[0]} to {frames[-1]} "
                          f"({grid_len} at a step of {int(np.gcd.reduce(np.diff(frames)))}); expected frames at "
                          f"a regular step, with gaps")
    grid, step = _regular_grid(frames)
    n_grid = len(grid)
    pos = np.searchsorted(grid, frames)
    time_s = grid / fps
    values = {}
    for c, v in coords.items():
        full = np.full(n_grid, np.nan)
        full[pos] = v
        values[c] = full

    present = {k: np.isfinite(values[f"{k}_x_m"]) & np.isfinite(values[f"{k}_y_m"]) for k in KEYPOINTS}
    for k in KEYPOINTS:
        if not present[k].any():
            raise PointsError(f"'{source}': the {k} point is missing (NaN) in every one of the {len(frames)} "
                              f"frames; expected at least {config.min_frames} frames with a {k} point")
    missing_any = ~np.logical_and.reduce([present[k] for k in KEYPOINTS])

    # bridge short gaps (never zero-fill)
    bridged_any = np.zeros(n_grid, bool)
    for k in KEYPOINTS:
        ok = present[k]
        for a in ("x", "y"):
            c = f"{k}_{a}_m"
            v = np.where(ok, values[c], np.nan)
            values[c], filled = _bridge(v, time_s, config.max_gap_frames)
            bridged_any |= filled
    return _Grid(grid, step, time_s, values, missing_any, bridged_any)


def _analysis_window(g: _Grid, config, source) -> slice:
    """The longest run of grid samples with all three keypoints (warns when gaps leave others out)."""
    complete = np.logical_and.reduce([np.isfinite(g.values[c]) for c in _world_columns()])
    runs = _runs(complete)
    if not runs:
        raise PointsError(f"'{source}': no frame has all of head, mid and tail; expected at least "
                          f"{config.min_frames} frames with all three points")
    a0, b0 = max(runs, key=lambda r: r[1] - r[0])
    n_used = b0 - a0
    if n_used < config.min_frames:
        raise PointsError(
            f"'{source}': only {n_used} consecutive usable frame(s) (frames {g.frames[a0]}-{g.frames[b0 - 1]}); "
            f"expected at least {config.min_frames} for the trajectory fits"
        )
    if len(runs) > 1:
        left_out = int(complete.sum()) - n_used
        warnings.warn(f"'{source}': gaps longer than {config.max_gap_frames} frames split the clip; "
                      f"analysing frames {g.frames[a0]}-{g.frames[b0 - 1]} and leaving {left_out} other usable "
                      f"frame(s) out")
    return slice(a0, b0)


def _provisional_beat_hz(t, xy, fs, config) -> float:
    """Provisional tail-beat frequency (Hz, NaN without a beat) from the tail across the head-mid axis."""
    hx, hy = xy["head"]
    mx, my = xy["mid"]
    tx, ty = xy["tail"]
    ux, uy = _unit(hx - mx, hy - my)
    # the tail across the head-mid axis (orientation-free); the short head-mid axis
    # multiplies its points' noise by the tail's lever arm, so the same with the axis
    # smoothed too (cut-off fs / 12), and the clearer of the two
    body_signal = _cross(ux, uy, tx - mx, ty - my)
    f_prov, r2_prov = estimate_frequency(t, body_signal, min_cycles=config.min_beat_cycles,
                                         min_r2=config.min_beat_r2)
    if len(t) >= 12:
        sm = _butter_smooth(np.vstack([np.nan_to_num(ux), np.nan_to_num(uy)]), fs, fs / 12)
        sux, suy = _unit(sm[0], sm[1])
        f_s, r2_s = estimate_frequency(t, _cross(sux, suy, tx - mx, ty - my), min_cycles=config.min_beat_cycles,
                                       min_r2=config.min_beat_r2)
        if np.isfinite(f_s) and (not np.isfinite(f_prov) or r2_s > r2_prov):
            f_prov, r2_prov = f_s, r2_s
    return f_prov


def _swimming_references(xy, fs, beat_hz, window_periods):
    """Each keypoint's trajectory (m) and velocity (m/s) with the tail beat removed; empty without a beat."""
    refs, ref_vel = {}, {}
    if np.isfinite(beat_hz):
        for k in KEYPOINTS:
            rx, rvx = _harmonic_trend(xy[k][0], fs, beat_hz, window_periods)
            ry, rvy = _harmonic_trend(xy[k][1], fs, beat_hz, window_periods)
            refs[k], ref_vel[k] = (rx, ry), (rvx, rvy)
    return refs, ref_vel


def _references_from_fits(fits, t):
    """Swimming references (m) and their velocities (m/s) from the trajectory fits (no tail beat)."""
    refs, ref_vel = {}, {}
    for k in KEYPOINTS:
        kx, ky = fits[k]
        refs[k], ref_vel[k] = (kx.f0(t), ky.f0(t)), (kx.f1(t), ky.f1(t))
    return refs, ref_vel


@dataclass(frozen=True)
class _Motion:
    """A keypoint's fitted velocity, acceleration, speed, tangential acceleration and arc length."""

    vx_m_per_s: np.ndarray
    vy_m_per_s: np.ndarray
    ax_m_per_s2: np.ndarray
    ay_m_per_s2: np.ndarray
    speed_m_per_s: np.ndarray
    accel_m_per_s2: np.ndarray
    distance_m: np.ndarray


def _motion(fit_xy, t) -> _Motion:
    """Derivatives, speed, tangential acceleration and cumulative arc length of a fitted path."""
    kx, ky = fit_xy
    vx, vy, ax, ay = kx.f1(t), ky.f1(t), kx.f2(t), ky.f2(t)
    speed = np.hypot(vx, vy)
    with np.errstate(invalid="ignore", divide="ignore"):
        accel_t = (vx * ax + vy * ay) / speed
    return _Motion(vx, vy, ax, ay, speed, accel_t, _arc_length(kx, ky, t))


def _curvature_per_m(m: _Motion, min_speed_m_per_s: float):
    """Signed curvature ``(x'y'' - y'x'') / speed^3`` of a fitted path, NaN where it is slower than the minimum."""
    with np.errstate(invalid="ignore", divide="ignore"):
        curvature = (m.vx_m_per_s * m.ay_m_per_s2 - m.vy_m_per_s * m.ax_m_per_s2) / m.speed_m_per_s ** 3
    return np.where(m.speed_m_per_s >= min_speed_m_per_s, curvature, np.nan)


def _smoothed_heading(t, heading_raw_rad, fs, beat_hz, method_used, cutoff_hz, window_periods):
    """Beat-free heading (rad) and turn rate (rad/s): the swimming reference's, else the trajectory smoothing's."""
    if np.isfinite(beat_hz):
        return _harmonic_trend(heading_raw_rad, fs, beat_hz, window_periods)
    h_fit = {"poly4": _fit_poly4, "spline": _fit_spline}.get(method_used)
    if h_fit is None:
        h_fit_obj = _fit_butter(t, heading_raw_rad, fs, cutoff_hz if np.isfinite(cutoff_hz) else fs / 4)
    else:
        h_fit_obj = h_fit(t, heading_raw_rad)
    return h_fit_obj.f0(t), h_fit_obj.f1(t)


@dataclass(frozen=True)
class _BodyAxis:
    """The beat-free body axis (unit vector mid reference -> head reference) and whether the fish follows its path."""

    bx: np.ndarray
    by: np.ndarray
    swims_along_path: bool
    median_speed_m_per_s: float

    def left_normal(self, ref_vel_k):
        """Left normal of a keypoint's swimming direction, given its reference velocity (m/s)."""
        # the reference path's tangent, turned to agree with the body axis, when the fish swims
        # along its path; else, and wherever the path is slower than a quarter of its median
        # speed (a start from rest), the body axis
        bx, by = self.bx, self.by
        if not self.swims_along_path:
            return -by, bx
        rvx, rvy = ref_vel_k
        sx, sy = _unit(rvx, rvy)
        flip = np.where(sx * bx + sy * by < 0, -1.0, 1.0)
        moving = np.hypot(rvx, rvy) >= 0.25 * self.median_speed_m_per_s
        dx = np.where(moving, sx * flip, bx)
        dy = np.where(moving, sy * flip, by)
        return -dy, dx


def _body_axis(refs, mid_ref_vel, beat_hz, body_length_m) -> _BodyAxis:
    """The mean body axis (head reference - mid reference) and the test whether the fish swims along its path."""
    bx, by = _unit(refs["head"][0] - refs["mid"][0], refs["head"][1] - refs["mid"][1])
    # Does the fish swim along its path? Only then is the path's direction the fish's
    # (it follows its path round a turn); a fish holding station in a flume, or drifting,
    # has a path whose direction means nothing, and the body axis is used. The test is
    # relative (distance per beat, angle to the body axis), so it does not depend on the
    # time scale: at least 0.1 body length per beat (or 0.05 BL/s without a beat) and
    # the path within 30 degrees of the body axis, as medians over the clip.
    mvx, mvy = mid_ref_vel
    mid_speed = np.hypot(mvx, mvy)
    med_speed = float(np.nanmedian(mid_speed))
    per = med_speed / beat_hz if np.isfinite(beat_hz) else med_speed / 0.5  # BL per beat, or per 2 s
    with np.errstate(invalid="ignore", divide="ignore"):
        cos_axis = (mvx * bx + mvy * by) / mid_speed
    along = float(np.nanmedian(cos_axis)) >= math.cos(math.radians(30)) if np.isfinite(cos_axis).any() else False
    swims_along_path = per >= 0.1 * body_length_m and along
    return _BodyAxis(bx, by, swims_along_path, med_speed)


def _path_deflection_m(xy_k, ref_k, normal):
    """A keypoint's signed distance (m, positive left) from its swimming reference along `normal`."""
    nx, ny = normal
    return (xy_k[0] - ref_k[0]) * nx + (xy_k[1] - ref_k[1]) * ny


def _line_deflection_m(xy_k, mean_axis):
    """A keypoint's signed distance (m, positive left) from its total-least-squares line, oriented by the body."""
    c, d, sv = _tls_line(*xy_k)
    if float(np.dot(d, mean_axis)) < 0:
        d = -d
    # not line-like, or not along the body (a fish swimming in place spreads its tail
    # points across the body): the mean body axis instead
    if not (sv[0] > 2 * sv[1]) or float(np.dot(d, mean_axis)) < math.cos(math.radians(45)):
        d = mean_axis
    return _cross(d[0], d[1], xy_k[0] - c[0], xy_k[1] - c[1])


def _lateral_deflections_m(xy, refs, ref_vel, axis: _BodyAxis, lateral_method):
    """Every keypoint's lateral deflection (m, positive left) by `lateral_method` ('path' or 'line')."""
    if lateral_method == "path":
        return {k: _path_deflection_m(xy[k], refs[k], axis.left_normal(ref_vel[k])) for k in KEYPOINTS}
    mean_axis = np.array([np.nanmean(axis.bx), np.nanmean(axis.by)])
    mean_axis /= np.linalg.norm(mean_axis)
    return {k: _line_deflection_m(xy[k], mean_axis) for k in KEYPOINTS}


def _neutral_axis_direction(axis: _BodyAxis, beat_hz, fs, n_samples):
    """Unit direction of the neutral axis line for H1 / H2: the body axis, smoothed to a fifth of the beat rate."""
    # the tail's lever arm (3x the mid-head distance) would multiply the axis's noise; a turn is slower
    if np.isfinite(beat_hz) and n_samples >= 12:
        axis_angle = _butter_smooth(np.unwrap(np.arctan2(axis.by, axis.bx)), fs, min(0.2 * beat_hz, 0.45 * fs / 2))
        return np.cos(axis_angle), np.sin(axis_angle)
    return axis.bx, axis.by


@dataclass(frozen=True)
class _Beat:
    """Tail-beat frequency and fit, tail deflections, amplitudes and the head-tail phase (NaN without a beat).

    The amplitudes and H1 / H2 are those of the fitted beat (`fishtrack.kinematics.beatfit`);
    the ``*_sampled_m`` ones, the means of the sampled peaks, are kept as diagnostics.
    """

    hz: float
    r2: float
    h1_m: float = math.nan
    h2_m: float = math.nan
    tail_amplitude_m: float = math.nan
    head_amplitude_m: float = math.nan
    mid_amplitude_m: float = math.nan
    head_tail_phase_deg: float = math.nan
    n_peaks: int = 0
    sampled: dict = dataclasses.field(default_factory=dict)


def _tail_beat_hz(t, tail_lateral_m, prov_beat_hz, config):
    """Tail-beat frequency (Hz) and r2, refined on the tail's lateral deflection (the provisional one if unclear)."""
    f_tb, r2 = (math.nan, 0.0)
    if np.isfinite(prov_beat_hz):
        f_tb, r2 = estimate_frequency(t, tail_lateral_m, min_cycles=config.min_beat_cycles,
                                      min_r2=config.min_beat_r2)
        if not np.isfinite(f_tb):
            f_tb, r2 = prov_beat_hz, _sinusoid_fit(t, tail_lateral_m, prov_beat_hz)[2]
    return f_tb, r2


def _half_peak_to_peak_m(s, period_samples):
    """Half the mean peak-to-peak excursion of an oscillating signal (NaN without both kinds of peak)."""
    maxima, minima = _peaks(s, period_samples)
    return (float(np.mean(maxima)) - float(np.mean(minima))) / 2 if len(maxima) and len(minima) else math.nan


def _head_tail_phase_deg(t, head_lateral_m, tail_lateral_m, beat_hz):
    """Phase of the tail's sinusoid behind the head's at the beat frequency, degrees in (-180, 180]."""
    _, th_head, _ = _sinusoid_fit(t, head_lateral_m, beat_hz)
    _, th_tail, _ = _sinusoid_fit(t, tail_lateral_m, beat_hz)
    phase = math.degrees(th_tail - th_head)
    phase = (phase + 180.0) % 360.0 - 180.0
    if phase == -180.0:
        phase = 180.0
    return phase


def _beat_metrics(t, fs, prov_beat_hz, lateral_m, tail_beat_m, tail_offset_m, tail_ref_offset_m,
                  config, source) -> _Beat:
    """Tail-beat frequency, H1 / H2 (mean peaks of the tail offset), amplitudes and phase."""
    f_tb, r2 = _tail_beat_hz(t, lateral_m["tail"], prov_beat_hz, config)
    if not np.isfinite(f_tb):
        warnings.warn(f"'{source}': no clear tail beat (fewer than {config.min_beat_cycles} cycles, or the "
                      f"tail does not oscillate); tail-beat frequency, amplitudes and phase are NaN")
        return _Beat(f_tb, r2)
    period = fs / f_tb
    # peaks found on the beat alone (a body bending along a winding path swings the
    # offset slowly by more than the beat), valued on the offset itself: the diagnostics
    maxima, minima = _peaks(tail_offset_m, period, detect=tail_offset_m - tail_ref_offset_m)
    sampled = {
        "tail_amplitude_sampled_m": _half_peak_to_peak_m(tail_beat_m, period),
        "tail_h1_sampled_m": float(-np.mean(minima)) if len(minima) else math.nan,
        "tail_h2_sampled_m": float(np.mean(maxima)) if len(maxima) else math.nan,
        "head_amplitude_sampled_m": _half_peak_to_peak_m(lateral_m["head"], period),
        "mid_amplitude_sampled_m": _half_peak_to_peak_m(lateral_m["mid"], period),
    }
    fitted = _fitted_beat(fs, f_tb, lateral_m, tail_beat_m, tail_offset_m, tail_ref_offset_m,
                          config.amplitude_window_periods)
    # the fitted beat's; the sampled peaks' only on a record too short for one window
    pick = {k: fitted[k] if np.isfinite(fitted[k]) else sampled[_sampled_key(k)] for k in fitted}
    return _Beat(
        hz=f_tb, r2=r2,
        h1_m=pick["tail_h1_m"], h2_m=pick["tail_h2_m"],
        tail_amplitude_m=pick["tail_amplitude_m"], head_amplitude_m=pick["head_amplitude_m"],
        mid_amplitude_m=pick["mid_amplitude_m"],
        head_tail_phase_deg=_head_tail_phase_deg(t, lateral_m["head"], lateral_m["tail"], f_tb),
        n_peaks=int(len(maxima) + len(minima)), sampled=sampled,
    )


def _sampled_key(key: str) -> str:
    """The summary key of a beat figure's sampled-peak diagnostic: tail_h1_m -> tail_h1_sampled_m."""
    return key[:-2] + "_sampled_m"


def _fitted_beat(fs, beat_hz, lateral_m, tail_beat_m, tail_offset_m, tail_ref_offset_m, window_periods) -> dict:
    """Amplitudes and H1 / H2 of the beat fitted by sliding harmonic regression (NaN on too short a record)."""
    keys = ("tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m", "mid_amplitude_m")
    win = beatfit.beat_window(len(tail_beat_m), fs, beat_hz, window_periods)
    if win is None:
        return dict.fromkeys(keys, math.nan)
    h1, h2, _ = beatfit.beat_h1_h2(tail_offset_m - tail_ref_offset_m, tail_ref_offset_m, win)
    return {"tail_amplitude_m": float(beatfit.beat_amplitude(tail_beat_m, win)[0]),
            "tail_h1_m": float(h1), "tail_h2_m": float(h2),
            "head_amplitude_m": float(beatfit.beat_amplitude(lateral_m["head"], win)[0]),
            "mid_amplitude_m": float(beatfit.beat_amplitude(lateral_m["mid"], win)[0])}


def _mean_curvature_per_m(curvature_per_m, speed_m_per_s, beat_hz, fs, window_periods):
    """Arc-length weighted mean curvature (total turning / distance) away from a start from rest and the ends."""
    # over the samples faster than a quarter of the median speed and away from the ends: the
    # start from rest, where the fitted path's direction is ill-defined, does not count
    ok_curv = np.isfinite(curvature_per_m) & (speed_m_per_s >= 0.25 * np.median(speed_m_per_s))
    if np.isfinite(beat_hz):  # nor the one-sided ends of the swimming reference, when there is enough
        n = len(speed_m_per_s)
        edge = int(round(0.5 * window_periods * fs / beat_hz))
        if n > 4 * edge:
            ok_curv[:edge] = ok_curv[n - edge:] = False
    return float(np.sum(curvature_per_m[ok_curv] * speed_m_per_s[ok_curv]) / np.sum(speed_m_per_s[ok_curv])) \
        if ok_curv.any() and np.sum(speed_m_per_s[ok_curv]) > 0 else math.nan


@dataclass(frozen=True)
class _Turning:
    """How the mid path turns: fitted circle, path turn, mean curvature and heading change."""

    turn_centre_x_m: float
    turn_centre_y_m: float
    turn_radius_m: float  # signed, + for a left turn
    path_turn_deg: float
    mean_curvature_per_m: float
    turn_radius_curvature_m: float
    heading_change_rad: float
    mean_turn_rate_deg_per_s: float


def _turning(t, mid_ref, mid_fit, mid: _Motion, curvature_per_m, heading_smooth_rad, beat_hz, fs,
             window_periods, duration_s) -> _Turning:
    """Circle fit of the mid reference (signed by the side of the turn), mean curvature and heading change."""
    fx, fy = mid_fit
    xc, yc, radius = fit_circle(mid_ref[0], mid_ref[1])
    turn_deg = _path_turn_deg(fx, fy, t)
    if np.isfinite(radius):
        side = np.nanmean(_cross(mid.vx_m_per_s, mid.vy_m_per_s, xc - fx.f0(t), yc - fy.f0(t)))
        radius = math.copysign(radius, side) if side != 0 else radius
    mean_curv = _mean_curvature_per_m(curvature_per_m, mid.speed_m_per_s, beat_hz, fs, window_periods)
    # 1/mean curvature; a path that turns by less than a microradian in all is straight
    straight = not np.isfinite(mean_curv) or abs(mean_curv) * float(mid.distance_m[-1]) < 1e-6
    radius_curv = math.inf if straight else 1.0 / mean_curv
    heading_change = float(heading_smooth_rad[-1] - heading_smooth_rad[0])
    mean_turn_rate_deg = math.degrees(heading_change / duration_s) if duration_s > 0 else math.nan
    return _Turning(xc, yc, radius, turn_deg, mean_curv, radius_curv, heading_change, mean_turn_rate_deg)


def _without_path_figures(turning: _Turning) -> _Turning:
    """`turning` with every figure of the path's turning NaN (a path too short to turn)."""
    nan = math.nan
    return _Turning(nan, nan, nan, nan, nan, nan, nan, nan)


def _lateral_method_used(lateral_method: str, verdict: str) -> str:
    """'auto' resolved: 'path' for a fish that travels, 'line' (the body's mean axis) for one that does not."""
    if lateral_method != "auto":
        return lateral_method
    return "path" if verdict == "meaningful" else "line"


def _flume_keys(config, *, verdict, mid_fit, t, heading_smooth_rad, body_length_m, beat: _Beat) -> dict:
    """Path verdict, flow and speed through the water, Strouhal number (see `fishtrack.kinematics.flume`)."""
    fx, fy = mid_fit
    flow = flume.flow_velocity(config, heading_smooth_rad)
    swimming = flume.swimming_speed_m_per_s(lambda nodes: (fx.f1(nodes), fy.f1(nodes)), t, flow[0], flow[1])
    return flume.flume_summary(config, verdict=verdict, swimming_speed=swimming, body_length_m=body_length_m,
                               flow=flow, beat_hz=beat.hz, tail_amplitude_m=beat.tail_amplitude_m)


def _kinematics_table(g: _Grid, win: slice, t, body_length_m, *, lateral_m, heading_raw_rad, heading_smooth_rad,
                      turn_rate_rad_per_s, curvature_per_m, tail_offset_m, motion, fits, refs) -> pd.DataFrame:
    """The per-frame table on the whole grid (NaN outside the analysed window `win`)."""
    n_grid = len(g.frames)

    def full(win_values):
        out = np.full(n_grid, np.nan)
        out[win] = win_values
        return out

    mid = motion["mid"]
    kin = {"frame": g.frames, "time_s": g.time_s}
    for c in _world_columns():
        kin[c] = g.values[c]
    for k in KEYPOINTS:
        kin[f"{k}_lateral_m"] = full(lateral_m[k])
    kin["heading_rad"] = full(heading_raw_rad)
    kin["speed_m_per_s"] = full(mid.speed_m_per_s)
    kin["curvature_per_m"] = full(curvature_per_m)
    kin["tail_offset_m"] = full(tail_offset_m)
    kin["heading_fit_rad"] = full(heading_smooth_rad)
    kin["heading_smooth_rad"] = kin["heading_fit_rad"]  # the name fishtrack.model.compare looks for
    kin["turn_rate_rad_per_s"] = full(turn_rate_rad_per_s)
    kin["turn_rate_deg_per_s"] = full(np.degrees(turn_rate_rad_per_s))
    kin["distance_m"] = full(mid.distance_m)
    kin["speed_bl_per_s"] = full(mid.speed_m_per_s / body_length_m)
    kin["accel_m_per_s2"] = full(mid.accel_m_per_s2)
    with np.errstate(invalid="ignore", divide="ignore"):
        kin["turn_radius_m"] = full(1.0 / curvature_per_m)
        kin["turn_radius_bl"] = full(1.0 / curvature_per_m / body_length_m)
    kin["mid_vx_m_per_s"] = full(mid.vx_m_per_s)
    kin["mid_vy_m_per_s"] = full(mid.vy_m_per_s)
    kin["mid_ax_m_per_s2"] = full(mid.ax_m_per_s2)
    kin["mid_ay_m_per_s2"] = full(mid.ay_m_per_s2)
    for k in KEYPOINTS:
        kin[f"{k}_distance_m"] = full(motion[k].distance_m)
        kin[f"{k}_speed_m_per_s"] = full(motion[k].speed_m_per_s)
        kin[f"{k}_accel_m_per_s2"] = full(motion[k].accel_m_per_s2)
    for k in KEYPOINTS:
        kx, ky = fits[k]
        kin[f"{k}_fit_x_m"] = full(kx.f0(t))
        kin[f"{k}_fit_y_m"] = full(ky.f0(t))
        kin[f"{k}_ref_x_m"] = full(refs[k][0])
        kin[f"{k}_ref_y_m"] = full(refs[k][1])
    kin["missing"] = g.missing
    kin["bridged"] = g.bridged
    analysed = np.zeros(n_grid, bool)
    analysed[win] = True
    kin["analysed"] = analysed
    return pd.DataFrame(kin)


def _kinematics_summary(g: _Grid, win: slice, *, fps, body_length_m, duration_s, mid: _Motion, beat: _Beat,
                        turning: _Turning, method_used, cutoff_hz, lateral_method, tail_mean_offset_m,
                        swims_along_path) -> dict:
    """The trial's summary dict, keys in the order of summary.json."""
    distance_m = mid.distance_m[-1]
    return {
        "fps": fps,
        "n_frames": int(len(g.frames)),
        "n_frames_missing": int(g.missing.sum()),
        "body_length_m": body_length_m,
        "tail_beat_hz": beat.hz,
        "tail_amplitude_m": beat.tail_amplitude_m,
        "tail_h1_m": beat.h1_m,
        "tail_h2_m": beat.h2_m,
        "head_amplitude_m": beat.head_amplitude_m,
        "head_tail_phase_deg": beat.head_tail_phase_deg,
        "distance_m": float(distance_m),
        "mean_speed_m_per_s": float(distance_m / duration_s) if duration_s > 0 else math.nan,
        "mean_speed_bl_per_s": float(distance_m / duration_s / body_length_m) if duration_s > 0 else math.nan,
        "turn_radius_m": turning.turn_radius_m,
        "turn_radius_bl": turning.turn_radius_m / body_length_m,
        "mean_turn_rate_deg_per_s": turning.mean_turn_rate_deg_per_s,
        # more
        "frame_step": int(g.step),
        "n_frames_bridged": int(g.bridged[g.missing].sum()),
        "n_frames_analysed": int(win.stop - win.start),
        "first_frame_analysed": int(g.frames[win.start]),
        "last_frame_analysed": int(g.frames[win.stop - 1]),
        "duration_s": duration_s,
        "smoothing_used": method_used,
        "butter_cutoff_hz": cutoff_hz,
        "lateral_method": lateral_method,
        "tail_beat_r2": beat.r2,
        "n_tail_peaks": beat.n_peaks,
        "mid_amplitude_m": beat.mid_amplitude_m,
        "tail_mean_offset_m": tail_mean_offset_m,
        "swims_along_path": bool(swims_along_path),
        "tail_amplitude_bl": beat.tail_amplitude_m / body_length_m,
        "turn_radius_curvature_m": turning.turn_radius_curvature_m,
        "turn_radius_curvature_bl": turning.turn_radius_curvature_m / body_length_m,
        "mean_curvature_per_m": turning.mean_curvature_per_m,
        "path_turn_deg": turning.path_turn_deg,
        "heading_change_deg": math.degrees(turning.heading_change_rad),
        "turn_centre_x_m": turning.turn_centre_x_m,
        "turn_centre_y_m": turning.turn_centre_y_m,
        "max_speed_m_per_s": float(np.max(mid.speed_m_per_s)),
        **{k: beat.sampled.get(k, math.nan) for k in SAMPLED_KEYS},
    }


# == the analysis =============================================================================
def compute_kinematics(world_df: pd.DataFrame, *, fps: float, body_length_m: float,
                       smoothing: str | None = None, lateral_method: str | None = None,
                       config: KinematicsConfig | None = None, source: str = "points table"):
    """Kinematics of one trial from world-unit points.

    Parameters
    ----------
    world_df : DataFrame
        One row per frame with ``frame`` and ``{head,mid,tail}_{x,y}_m`` (x right, y up,
        metres), e.g. from `fishtrack.kinematics.calibration.points_to_world`. Other columns are ignored.
        Frames must be strictly increasing; missing frames and NaN points are gaps.
    fps : float
        Frame rate of ``frame``, Hz. ``time_s = frame / fps``.
    body_length_m : float
        For the ``_bl`` quantities.
    smoothing : {'auto', 'poly4', 'butter', 'spline'}, optional
        Trajectory smoothing (default: ``config.smoothing``, 'auto').
    lateral_method : {'auto', 'path', 'line'}, optional
        Reference of the lateral deflection (default: ``config.lateral_method``, 'auto':
        'path', or 'line' for a fish that does not travel; the summary's
        ``lateral_method`` is the one used).
    config : KinematicsConfig, optional
    source : str
        Name of the input for messages.

    Returns
    -------
    kinematics : DataFrame
        One row per frame of the regular frame grid; the columns of
        `fishtrack.schema.KINEMATICS_COLUMNS` and more (see the README, "Output files").
        Rows outside the analysed stretch have NaN kinematics.
    summary : dict
        The kinematics keys of `fishtrack.schema.SUMMARY_KEYS` (all but ``px_per_m``) and
        more: ``tail_beat_r2``, ``turn_radius_curvature_m``, ``smoothing_used``, ...

    Raises
    ------
    PointsError
        Missing columns, unsorted frames, a keypoint missing in every frame, or fewer
        usable frames than ``config.min_frames``.
    UsageError
        Bad fps, body length or method names.

    Notes
    -----
    Curvature of the mid path ``k = (x'y'' - y'x'') / (x'^2 + y'^2)^1.5`` (the script's
    numerator ``x'y' - y'x''`` is wrong, seed note 9). Distance, speed and acceleration are
    stamped at the sample they belong to (the script stamps them one sample early, seed
    note 6). Heading is ``atan2(dy, dx)`` from mid to head, unwrapped (the script's
    ``atan2(dX, dY)`` in image axes is measured from image +y and never unwrapped, seed
    note 12).

    The tail deflections H1 and H2 (Table 5.1) are the mean peak excursions to the right
    (H1) and to the left (H2) of the tail's *offset* (column ``tail_offset_m``): its signed
    distance from the body's neutral axis line, the line through the mid's swimming
    reference along the beat-free heading mid -> head (the front body's axis, from which
    Eq. 2.9 / 2.15 measure the tail's deflection and angle). Unlike the lateral
    deflection, this keeps the mean offset of an asymmetric (biased) beat, which is what
    the model's H1 / H2 describe (Sec. 2.3, Eq. 2.17), and, for a fish whose body bends
    along a curved path, that bend too (``tail_mean_offset_m``, the median offset of the
    tail's reference). `fishtrack.synth.scene.truth_summary` uses the same definition.
    ``tail_amplitude_m`` is half the mean peak-to-peak excursion across the tail's own
    swimming path (``(H1 + H2) / 2`` only when the tail's path is parallel to the front
    body's axis; on a tightly bent body the axis-line distance is foreshortened);
    ``head_amplitude_m`` likewise from the head's lateral deflection. Peaks within half a
    beat period of either end are left out (the references are one sided there).

    The head-tail phase is the phase difference of least-squares sinusoids at the
    tail-beat frequency fitted to the head's and the tail's lateral deflections, in
    degrees of a cycle, wrapped to (-180, 180], positive when the tail lags.
    """
    config = config or KinematicsConfig()
    flume.check_flow(config)
    smoothing = smoothing or config.smoothing
    lateral_method = lateral_method or config.lateral_method
    fps, body_length_m, frames, coords = _check_inputs(world_df, fps, body_length_m, smoothing,
                                                        lateral_method, source)
    g = _gridded_points(frames, coords, fps, config, source)
    win = _analysis_window(g, config, source)
    t = g.time_s[win]
    fs = fps / g.step
    duration_s = float(t[-1] - t[0])
    xy = {k: (g.values[f"{k}_x_m"][win], g.values[f"{k}_y_m"][win]) for k in KEYPOINTS}
    (hx, hy), (mx, my) = xy["head"], xy["mid"]
    heading_raw_rad = np.unwrap(np.arctan2(hy - my, hx - mx))

    # provisional tail beat; swimming references (beat removed); trajectory fits (of the references
    # when there is a beat) and their derivatives
    prov_beat_hz = _provisional_beat_hz(t, xy, fs, config)
    refs, ref_vel = _swimming_references(xy, fs, prov_beat_hz, config.path_window_periods)
    fits, method_used, cutoff_hz = _fit_keypoints(t, refs if refs else xy, fs, smoothing, config,
                                                  beat_hz=prov_beat_hz)
    motion = {k: _motion(fits[k], t) for k in KEYPOINTS}
    curvature_per_m = _curvature_per_m(motion["mid"], config.min_speed_bl_per_s * body_length_m)
    heading_smooth_rad, turn_rate_rad_per_s = _smoothed_heading(t, heading_raw_rad, fs, prov_beat_hz, method_used,
                                                                cutoff_hz, config.path_window_periods)
    if not refs:  # no tail beat: the fits are the references
        refs, ref_vel = _references_from_fits(fits, t)
    # does the mid travel far enough for path figures (and the path method of 'auto')?
    verdict = flume.path_verdict(float(motion["mid"].distance_m[-1]), body_length_m,
                                 flume.mid_scatter_m(xy["mid"], refs["mid"]), config.path_min_distance_bl)
    lateral_method = _lateral_method_used(lateral_method, verdict)

    # lateral deflections, the tail's offset from the neutral axis (H1 / H2, see _axis_offset),
    # and the beat's own amplitude across the tail's swimming path (as the path method)
    axis = _body_axis(refs, ref_vel["mid"], prov_beat_hz, body_length_m)
    lateral_m = _lateral_deflections_m(xy, refs, ref_vel, axis, lateral_method)
    ax_x, ax_y = _neutral_axis_direction(axis, prov_beat_hz, fs, len(t))
    tail_offset_m, tail_ref_offset_m, tail_mean_offset_m = _axis_offset(xy["tail"], refs["tail"], refs["mid"],
                                                                         ax_x, ax_y)
    tail_beat_m = lateral_m["tail"] if lateral_method == "path" \
        else _path_deflection_m(xy["tail"], refs["tail"], axis.left_normal(ref_vel["tail"]))
    beat = _beat_metrics(t, fs, prov_beat_hz, lateral_m, tail_beat_m, tail_offset_m, tail_ref_offset_m,
                         config, source)
    turning = _turning(t, refs["mid"], fits["mid"], motion["mid"], curvature_per_m, heading_smooth_rad,
                       prov_beat_hz, fs, config.path_window_periods, duration_s)
    if verdict != "meaningful":  # the path's turning is noise's
        turning, curvature_per_m = _without_path_figures(turning), np.full_like(curvature_per_m, np.nan)

    kinematics = _kinematics_table(g, win, t, body_length_m, lateral_m=lateral_m, heading_raw_rad=heading_raw_rad,
                                   heading_smooth_rad=heading_smooth_rad, turn_rate_rad_per_s=turn_rate_rad_per_s,
                                   curvature_per_m=curvature_per_m, tail_offset_m=tail_offset_m, motion=motion,
                                   fits=fits, refs=refs)
    summary = _kinematics_summary(g, win, fps=fps, body_length_m=body_length_m, duration_s=duration_s,
                                  mid=motion["mid"], beat=beat, turning=turning, method_used=method_used,
                                  cutoff_hz=cutoff_hz, lateral_method=lateral_method,
                                  tail_mean_offset_m=tail_mean_offset_m, swims_along_path=axis.swims_along_path)
    summary.update(_flume_keys(config, verdict=verdict, mid_fit=fits["mid"], t=t, heading_smooth_rad=heading_smooth_rad,
                               body_length_m=body_length_m, beat=beat))
    if config.intervals:
        summary.update(_intervals(t, fs, xy, fits, prov_beat_hz, beat, turning, axis, method_used, cutoff_hz,
                                  duration_s, body_length_m, lateral_method, config, summary))
    return kinematics, summary


def _intervals(t, fs, xy, fits, prov_beat_hz, beat: _Beat, turning: _Turning, axis: _BodyAxis, method_used,
               cutoff_hz, duration_s, body_length_m, lateral_method, config, summary) -> dict:
    """The ``<key>_ci95`` intervals of `fishtrack.kinematics.intervals` (a bootstrap of the points)."""
    from fishtrack.kinematics.intervals import summary_intervals  # it runs this module's stages again

    if not (isinstance(config.ci_resamples, int) and config.ci_resamples >= MIN_CI_RESAMPLES):
        raise UsageError(f"[kinematics] ci_resamples must be a whole number of at least {MIN_CI_RESAMPLES} "
                         f"(the 2.5 and 97.5 % points of the resamples), but got {config.ci_resamples!r}")
    state = dict(t=t, fs=fs, xy=xy, fits=fits, prov_beat_hz=prov_beat_hz, beat_hz=beat.hz,
                 window_periods=config.path_window_periods, amplitude_window_periods=config.amplitude_window_periods,
                 method=method_used, cutoff_hz=cutoff_hz, cutoff_fixed=config.butter_cutoff_hz is not None,
                 duration_s=duration_s, body_length_m=body_length_m,
                 radius_m=turning.turn_radius_m, axis=axis, lateral_method=lateral_method,
                 circle=(turning.turn_centre_x_m, turning.turn_centre_y_m, abs(turning.turn_radius_m)))
    return summary_intervals(state, summary, n_resamples=config.ci_resamples, seed=config.ci_seed)
