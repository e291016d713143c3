"""Cramer-Rao bound of the tail amplitude, H1 and H2 under white click noise (run by hand:
``python benchmarks/amplitude_bound.py``; a second).

The trajectories of ``tests/fishpaths.py`` (follow-the-leader swimming on a straight path
or a circle of R = 2 body lengths; tail ``offset + A sin(w t)`` across the path, head
``h sin(w t + phase)``; A = 0.03 m, offset 0.005 m, 12 s, 446 px/m) as a fully parametric
model: the path (position, direction, speed, curvature), the head's and tail's distances
along it, both beats' cosine / sine coefficients, the tail's offset and the beat frequency.
With Gaussian noise of ``sigma`` px on every coordinate of every point, the Fisher
information is ``J'J / sigma^2`` (``J`` the model's Jacobian); its inverse bounds the
variance of any unbiased estimator. H1 = A - offset, H2 = A + offset. This is the lowest
spread any estimator can reach on these clips: one that lets the neutral axis or the beat
drift (as `fishtrack.kinematics` does) can only do worse. docs/accuracy.md quotes it.
"""
from __future__ import annotations

import math

import numpy as np

PX_PER_M = 446.0
BL = 0.254
PARAMS = ("x0", "y0", "rotation", "speed", "curvature", "head_ahead", "tail_behind", "head_cos", "head_sin",
          "tail_offset", "tail_cos", "tail_sin", "omega")


def _path(p, arc):
    """Point and unit tangent (x, y, tx, ty) of the path at arc length `arc`."""
    x0, y0, rot, _, kappa = p[:5]
    if abs(kappa) < 1e-12:
        px, py, tx, ty = arc, 0 * arc, np.ones_like(arc), 0 * arc
    else:
        th = arc * kappa
        px, py, tx, ty = np.sin(th) / kappa, (1 - np.cos(th)) / kappa, np.cos(th), np.sin(th)
    c, s = math.cos(rot), math.sin(rot)
    return x0 + c * px - s * py, y0 + s * px + c * py, c * tx - s * ty, s * tx + c * ty


def model(p, t):
    """All coordinates (head x, y, mid x, y, tail x, y; m) at times `t` for parameters `p` (PARAMS)."""
    v, (dh, dt, hc, hs, to, tc, ts, w) = p[3], p[5:]
    out = []
    for ahead, lateral in ((dh, hc * np.cos(w * t) + hs * np.sin(w * t)), (0.0, 0 * t),
                           (-dt, to + tc * np.cos(w * t) + ts * np.sin(w * t))):
        px, py, tx, ty = _path(p, v * t + ahead)
        out += [px - lateral * ty, py + lateral * tx]
    return np.concatenate(out)


def bound(*, fs: float, straight: bool, duration_s: float = 12.0, sigma_px: float = 1.0) -> dict:
    """Cramer-Rao standard deviations of A, the offset, H1 and H2, as fractions of A."""
    t = np.arange(0, duration_s, 1 / fs)
    phase = math.radians(60.0)
    p = np.array([0, 0, 0, 0.127, 0.0 if straight else 1 / (2 * BL), 0.1, 0.15, 0.01 * math.sin(phase),
                  0.01 * math.cos(phase), 0.005, 0.0, 0.03, 2 * math.pi * 2.0])
    free = [i for i in range(len(p)) if not (straight and PARAMS[i] == "curvature")]
    jac = np.empty((6 * len(t), len(free)))
    for j, i in enumerate(free):
        h = 1e-7 * max(1.0, abs(p[i]))
        hi, lo = p.copy(), p.copy()
        hi[i] += h
        lo[i] -= h
        jac[:, j] = (model(hi, t) - model(lo, t)) / (2 * h)
    cov = np.linalg.inv(jac.T @ jac) * (sigma_px / PX_PER_M) ** 2
    col = {PARAMS[i]: j for j, i in enumerate(free)}
    amp = math.hypot(p[10], p[11])
    g_amp = np.zeros(len(free))
    g_amp[col["tail_cos"]], g_amp[col["tail_sin"]] = p[10] / amp, p[11] / amp
    g_off = np.zeros(len(free))
    g_off[col["tail_offset"]] = 1.0

    def sd(g):
        return math.sqrt(g @ cov @ g) / amp
    return {"samples": len(t), "A": sd(g_amp), "offset": sd(g_off), "H1": sd(g_amp - g_off), "H2": sd(g_amp + g_off)}


def main() -> None:
    print("| path | sampling | samples (beats) | A | offset | H1 | H2 | P(a run's H beyond 3 % of A) "
          "| P(16 runs all within 3 %) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for straight in (True, False):
        for fs in (7.5, 30.0):
            b = bound(fs=fs, straight=straight)
            sd = max(b["H1"], b["H2"])
            p_out = math.erfc(0.03 / sd / math.sqrt(2))
            print(f"| {'straight' if straight else 'arc R = 2 BL'} | {fs:g} Hz | {b['samples']} (24) | "
                  + " | ".join(f"{100 * b[k]:.2f} %" for k in ("A", "offset", "H1", "H2"))
                  + f" | {100 * p_out:.1f} % | {100 * (1 - p_out) ** 16:.0f} % |")


if __name__ == "__main__":
    main()
