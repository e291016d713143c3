"""Amplitude and offset of a tail beat by sliding local harmonic regression.

The amplitude of a beat sampled a few times per cycle is not the mean of its sampled
peaks: at 4 samples per beat a sample seldom falls on a crest, and the mean of sampled
peaks is low by several per cent. Here the beat is fitted instead, window by window, at
the beat frequency ``f`` (from `estimate_frequency`): in every window of ``m`` samples
(about `window_periods` periods, at least the parameters + 4), centred at sample ``i``,

    s(i + tau) = c0 + c1 u + c2 u^2 + (a + a' u) cos(w tau) + (b + b' u) sin(w tau)
                 [+ a2 cos(2 w tau) + b2 sin(2 w tau)],      u = tau / half-window

by least squares (the ``u`` terms let the amplitude and phase drift within the window;
the second harmonic, fitted only when it lies below 0.45 of the sampling rate, keeps a
non-sinusoidal beat out of the fundamental). The window slides one sample at a time;
on uniform samples each coefficient is a fixed linear filter of the signal. The beat's
amplitude is then the root mean square over windows of the fundamental's amplitude
``hypot(a, b)`` at the window centres, less the share white noise of the points adds:
``E[a^2 + b^2] = A^2 + sigma^2 (C_aa + C_bb)``, ``C = (X'X)^-1``, with ``sigma^2`` from
the residuals of the fit at the window centres (divided by ``1 - h``, ``h`` the hat
matrix's centre diagonal). The offset is the mean of ``c0`` over windows.

Every function takes signals of shape ``(..., N)`` (time last), so the bootstrap of
`fishtrack.kinematics.intervals` runs them on many resamples at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEGREE = 2  # the trend within a window: quadratic


@dataclass(frozen=True)
class BeatWindow:
    """The fixed linear filters of the sliding fit (rows of the pseudo-inverse) and their noise constants."""

    m: int  # samples per window (odd)
    a: np.ndarray  # filter giving the fundamental's cosine coefficient at the window centre
    b: np.ndarray  # ... its sine coefficient
    c: np.ndarray  # ... the offset (c0)
    fit: np.ndarray  # ... the fitted value at the centre
    noise_ab: float  # C_aa + C_bb
    hat_centre: float  # the hat matrix's centre diagonal


def beat_window(n: int, fs: float, f_hz: float, window_periods: float) -> BeatWindow | None:
    """The sliding fit's filters for `n` samples at `fs` Hz and a beat at `f_hz` (None: too few samples)."""
    if not (np.isfinite(f_hz) and f_hz > 0):
        return None
    w = 2 * math.pi * f_hz / fs
    n_harm = 2 if 2 * f_hz < 0.45 * fs else 1
    n_params = DEGREE + 1 + 4 + 2 * (n_harm - 1)
    m = max(int(round(window_periods * fs / f_hz)), n_params + 4)
    m += 1 - m % 2
    if m > n:
        m = n - 1 + n % 2
        if m < n_params + 3:
            return None
    half = m // 2
    tau = np.arange(-half, half + 1, dtype=float)
    u = tau / max(half, 1)
    c1, s1 = np.cos(w * tau), np.sin(w * tau)
    cols = [u ** p for p in range(DEGREE + 1)] + [c1, s1, u * c1, u * s1]
    if n_harm == 2:
        cols += [np.cos(2 * w * tau), np.sin(2 * w * tau)]
    design = np.column_stack(cols)
    pinv = np.linalg.pinv(design)
    cov = pinv @ pinv.T  # (X'X)^-1
    ia = DEGREE + 1
    fit = design[half] @ pinv
    return BeatWindow(m, pinv[ia], pinv[ia + 1], pinv[0], fit, float(cov[ia, ia] + cov[ia + 1, ia + 1]),
                      float(fit[half]))


def _windows(s, m):
    return np.lib.stride_tricks.sliding_window_view(np.asarray(s, float), m, axis=-1)


def noise_variance(s, win: BeatWindow):
    """White-noise variance of `s` (shape (..., N)) from the residuals of the fit at the window centres."""
    views = _windows(s, win.m)
    centre = views[..., win.m // 2]
    resid = centre - views @ win.fit
    return np.mean(resid ** 2, axis=-1) / max(1.0 - win.hat_centre, 1e-9)


def beat_amplitude(s, win: BeatWindow, *, debias: bool = True):
    """The beat's amplitude (root mean square over windows of the fundamental's, noise removed) and offset.

    Returns ``(amplitude, offset, centre_offsets)``: arrays of shape ``s.shape[:-1]`` and the
    per-window offsets ``c0`` (shape (..., N - m + 1), window centres ``m // 2`` on).
    """
    views = _windows(s, win.m)
    a, b, c = views @ win.a, views @ win.b, views @ win.c
    power = np.mean(a ** 2 + b ** 2, axis=-1)
    if debias:
        power = power - noise_variance(s, win) * win.noise_ab
    return np.sqrt(np.maximum(power, 0.0)), np.mean(c, axis=-1), c


def beat_h1_h2(offset_beat, ref_offset, win: BeatWindow):
    """(H1, H2, amplitude) of the tail's offset from the neutral axis.

    `offset_beat` is the offset less its beat-free part `ref_offset`; the fitted beat at
    each window centre swings ``A`` to either side of its local offset
    ``c0 + ref_offset``, so H2 (left) = A + mean offset and H1 (right) = A - mean offset.
    The mean offset is the beat-free offset's mean over the *whole* record (`ref_offset`
    is fitted to the ends) plus the windows' mean residual offset ``c0``: on a winding
    path the offset drifts by more than the beat, and its mean over the windows' centres
    alone (half a window short of each end) would be that of a shorter clip.
    """
    amp, _, c = beat_amplitude(offset_beat, win)
    mean_offset = np.mean(c, axis=-1) + np.mean(np.asarray(ref_offset, float), axis=-1)
    return amp - mean_offset, amp + mean_offset, amp
