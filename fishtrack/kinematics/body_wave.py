"""The body wave: wave speed and wavelength from the tracked midline's phase along its length.

A swimming fish bends in a wave that runs from head to tail. At the tail-beat frequency f,
each place along the body moves from side to side with its own amplitude and phase; the
phase grows along the body at the wave number k (rad per metre), so the wavelength is
``2 pi / k`` and the wave runs backwards along the body at ``c = f * wavelength``
(Lighthill; the flume literature's "body wave speed"). Here:

1. Every station of the midline (midlines.csv, snout first) gets a beat-free reference:
   its own position averaged over one beat period (a running mean, symmetric, so the beat's
   phase passes through it unchanged): together they are the beat-free body, which lies
   along the path round a turn. The station's lateral deflection is its distance from its
   reference along the beat-free body's left normal there (positive to the fish's left),
   and its place along the body is the beat-free body's arc length from the snout to it
   (median over the frames: axial, so that the beat's bending does not shorten it).
2. A least-squares sinusoid at f fitted to each station's deflection gives its amplitude
   and phase.
3. The phases, unwrapped from the tail forwards, are fitted by a straight line in the
   axial place, weighted by amplitude squared (a station's phase is as uncertain as its
   amplitude is small), over the stations with at least a fifth of the largest amplitude:
   the slope is k.

Summary keys: ``body_wave_speed_m_per_s``, ``body_wave_speed_bl_per_s``,
``body_wavelength_m``, ``body_wavelength_bl``, ``body_wave_phase_r2`` (of the phase line),
``slip_ratio`` (swimming speed / wave speed), ``midline_length_bl`` (the tracked
midline's length in the given body lengths: far from 1, the body length given is not the
fish's), ``body_wave`` ("measured" or the reason it is NaN), and the per-station profile ``body_wave_station_bl``,
``body_wave_amplitude_bl``, ``body_wave_phase_deg``.
"""
from __future__ import annotations

import math

import numpy as np

#: stations below this fraction of the largest amplitude are left out of the phase line
MIN_AMPLITUDE_FRACTION = 0.2
#: fewest stations for a phase line
MIN_STATIONS = 4
#: fewest whole beats of midlines for the fit
MIN_BEATS = 1.5


def _regular(frames: np.ndarray, xy: np.ndarray):
    """(frames on their regular grid, xy there with NaN rows for frames without a midline)."""
    step = int(np.min(np.diff(frames))) if len(frames) > 1 else 1
    grid = np.arange(frames[0], frames[-1] + 1, step)
    out = np.full((len(grid),) + xy.shape[1:], np.nan)
    pos = (frames - frames[0]) // step
    on_grid = (frames - frames[0]) % step == 0
    out[pos[on_grid]] = xy[on_grid]
    return grid, out


def _running_mean(values: np.ndarray, window: int) -> np.ndarray:
    """NaN-aware centred running mean along axis 0 over `window` samples (NaN where fewer than half are valid)."""
    valid = np.isfinite(values)
    filled = np.where(valid, values, 0.0)
    kernel = np.ones(window)

    def smooth(a):
        return np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), 0, a)

    total, count = smooth(filled), smooth(valid.astype(float))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count >= 0.5 * window, total / count, np.nan)


def _sinusoid(t, y, omega):
    """(amplitude, phase) of the least-squares ``c + R cos(omega t - phase)`` to the finite samples."""
    ok = np.isfinite(y)
    if ok.sum() < 5:
        return math.nan, math.nan
    a = np.column_stack([np.cos(omega * t[ok]), np.sin(omega * t[ok]), np.ones(ok.sum())])
    (c, s, _), *_ = np.linalg.lstsq(a, y[ok], rcond=None)
    return float(np.hypot(c, s)), float(np.arctan2(s, c))


def nan_summary(reason: str) -> dict:
    """The summary keys, NaN, with the reason ("not measured: <reason>")."""
    return {"body_wave": f"not measured: {reason}", "body_wave_speed_m_per_s": math.nan,
            "body_wave_speed_bl_per_s": math.nan, "body_wavelength_m": math.nan, "body_wavelength_bl": math.nan,
            "body_wave_phase_r2": math.nan, "slip_ratio": math.nan, "midline_length_bl": math.nan,
            "body_wave_station_bl": [],
            "body_wave_amplitude_bl": [], "body_wave_phase_deg": []}


def _station_profile(grid, xy, fps, beat_hz):
    """Per station: (axial place behind the snout m, amplitude m, phase rad)."""
    t = grid / fps
    step = int(grid[1] - grid[0]) if len(grid) > 1 else 1
    period = fps / (beat_hz * step)  # samples per beat
    window = max(3, int(round(period)) | 1)  # odd: centred, so the beat's phase passes unchanged
    ref = _running_mean(xy, window)  # (n, S, 2), the beat-free body
    # the beat-free body's own tangent at each station (it follows a curved path round a
    # turn) and its arc length from the snout
    forward = -np.gradient(ref, axis=1)
    forward /= np.linalg.norm(forward, axis=2, keepdims=True)
    normal = np.stack([-forward[..., 1], forward[..., 0]], axis=2)  # left of the body
    edge = window // 2
    inner = slice(edge, len(grid) - edge)
    lateral = np.einsum("nsk,nsk->ns", xy - ref, normal)[inner]
    arc = np.concatenate([np.zeros((len(grid), 1)),
                          np.cumsum(np.linalg.norm(np.diff(ref, axis=1), axis=2), axis=1)], axis=1)[inner]
    omega = 2 * math.pi * beat_hz
    places = np.nanmedian(arc, axis=0)
    fits = np.array([_sinusoid(t[inner], lateral[:, j], omega) for j in range(xy.shape[1])])
    # the running mean keeps a little of the beat when the window is not exactly a period
    # (it is an odd number of samples): the deflection is the beat times (1 - the mean's gain)
    lags_s = (np.arange(window) - window // 2) * step / fps
    gain = float(np.mean(np.cos(omega * lags_s)))
    return places, fits[:, 0] / (1.0 - gain), fits[:, 1]


def _phase_line(places, amplitude, phase):
    """(slope rad/m, r2) of the amplitude-weighted line through the phases unwrapped from the tail."""
    use = np.isfinite(amplitude) & np.isfinite(places) & (amplitude >= MIN_AMPLITUDE_FRACTION
                                                          * np.nanmax(amplitude))
    if use.sum() < MIN_STATIONS:
        return math.nan, math.nan
    idx = np.flatnonzero(use)
    unwrapped = np.unwrap(phase[idx][::-1])[::-1]  # from the tail (largest amplitude) forwards
    w = amplitude[idx] ** 2
    x = places[idx]
    slope, intercept = np.polyfit(x, unwrapped, 1, w=np.sqrt(w))
    resid = unwrapped - (slope * x + intercept)
    mean = np.average(unwrapped, weights=w)
    total = np.sum(w * (unwrapped - mean) ** 2)
    return float(slope), float(1 - np.sum(w * resid ** 2) / total) if total > 0 else math.nan


def body_wave(frames, xy_m, *, fps: float, beat_hz: float, body_length_m: float,
              swimming_speed_m_per_s: float = math.nan) -> dict:
    """The body wave of one trial (summary keys; see the module's docstring).

    Parameters
    ----------
    frames : array_like of int, shape (n,)
        Frame indices, increasing.
    xy_m : array_like, shape (n, S, 2)
        Each frame's midline at S stations, snout first, world metres (x right, y up);
        NaN rows for frames without one.
    fps, beat_hz, body_length_m : float
        Frame rate, tail-beat frequency (Hz) and body length (m).
    swimming_speed_m_per_s : float
        Speed through the water, for the slip ratio.
    """
    frames = np.asarray(frames, np.int64)
    xy_m = np.asarray(xy_m, float)
    if not (math.isfinite(beat_hz) and beat_hz > 0):
        return nan_summary("no tail beat")
    whole = np.isfinite(xy_m).all(axis=(1, 2))
    if whole.sum() < 5 or (frames[whole][-1] - frames[whole][0]) / fps * beat_hz < MIN_BEATS:
        return nan_summary(f"midlines in fewer than {MIN_BEATS:g} beats")
    grid, xy = _regular(frames[whole], xy_m[whole])
    places, amplitude, phase = _station_profile(grid, xy, fps, beat_hz)
    k, r2 = _phase_line(places, amplitude, phase)
    if not (math.isfinite(k) and k > 0):
        return nan_summary("no wave running from head to tail along the midline" if math.isfinite(k)
                           else "too few stations that beat")
    wavelength_m = 2 * math.pi / k
    speed = beat_hz * wavelength_m
    return {"body_wave": "measured", "body_wave_speed_m_per_s": speed,
            "body_wave_speed_bl_per_s": speed / body_length_m, "body_wavelength_m": wavelength_m,
            "body_wavelength_bl": wavelength_m / body_length_m, "body_wave_phase_r2": r2,
            "slip_ratio": swimming_speed_m_per_s / speed if math.isfinite(swimming_speed_m_per_s) else math.nan,
            "midline_length_bl": float(places[-1] / body_length_m),
            "body_wave_station_bl": [round(float(p / body_length_m), 4) for p in places],
            "body_wave_amplitude_bl": [round(float(a / body_length_m), 5) for a in amplitude],
            "body_wave_phase_deg": [round(math.degrees(p), 2) for p in phase]}
