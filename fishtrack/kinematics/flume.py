"""A fish holding station in a flow tank: when path figures mean nothing, and speed through the water.

A fish that swims against the current of a flume (a flow tank) stays in place: its mid
point travels a few millimetres, and what `fishtrack.kinematics.analysis` makes of that
path (a turning radius of a few centimetres, a heading change, a turn rate) is the
tracking noise's. Three things here:

- `path_verdict`: the path figures are *meaningful* only when the mid travels at least
  ``path_min_distance_bl`` body lengths over the trial (default 1) and at least ten times
  the scatter of its points about their swimming reference (beat wobble and point noise),
  the scale below which the path's direction, and so its turning, cannot be told from
  noise. Otherwise turn radius, curvature, path turn, heading change and turn rate are
  NaN, and the verdict says why (``"not meaningful: travelled 0.05 body lengths"``).
- `flow_velocity`: the water's velocity from ``flow_speed_m_per_s`` and
  ``flow_direction_deg`` (where the water goes, world degrees counter-clockwise from +x;
  default: against the fish's mean heading, i.e. the water comes from ahead of the fish
  and goes towards its tail).
- `swimming_speed_m_per_s`: the speed through the water, the arc length of the fitted
  mid path in the water's frame (ground velocity minus flow velocity) over the duration.
  Without a flow speed the water is taken as still and it equals the ground speed
  (``mean_speed_m_per_s``).

The Strouhal number ``St = f A / U`` uses the tail-beat frequency f, the tail's
peak-to-peak excursion A (twice ``tail_amplitude_m``) and the swimming speed U; it is
NaN when U is not known: no flow speed given and a path that means nothing.
"""
from __future__ import annotations

import math

import numpy as np

from fishtrack.errors import OptionError

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
#: the path must be at least this many times the scatter of the mid about its reference
PATH_NOISE_FACTOR = 10.0


def check_flow(config) -> None:
    """Refuse a negative or non-finite flow speed, a non-finite direction, a bad minimum distance."""
    speed, direction = config.flow_speed_m_per_s, config.flow_direction_deg
    if speed is not None and not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed >= 0):
        raise OptionError(f"{{flow_speed_m_per_s}} must be a finite speed >= 0 (m/s), but got {speed!r}",
                          "flow_speed_m_per_s")
    if direction is not None and not (isinstance(direction, (int, float)) and math.isfinite(direction)):
        raise OptionError(f"{{flow_direction_deg}} must be a finite angle (degrees), but got {direction!r}",
                          "flow_direction_deg")
    if direction is not None and speed is None:
        raise OptionError("{flow_direction_deg} needs {flow_speed_m_per_s}", "flow_direction_deg",
                          "flow_speed_m_per_s")
    least = config.path_min_distance_bl
    if not (isinstance(least, (int, float)) and math.isfinite(least) and least >= 0):
        raise OptionError(f"{{path_min_distance_bl}} must be a number >= 0 (body lengths), but got {least!r}",
                          "path_min_distance_bl")


def path_verdict(distance_m: float, body_length_m: float, mid_scatter_m: float, min_distance_bl: float) -> str:
    """``"meaningful"``, or ``"not meaningful: <why>"`` when the mid's path is too short for path figures."""
    travelled_bl = distance_m / body_length_m
    if not math.isfinite(travelled_bl) or travelled_bl < min_distance_bl:
        return f"not meaningful: travelled {travelled_bl:.2f} body lengths"
    if math.isfinite(mid_scatter_m) and distance_m < PATH_NOISE_FACTOR * mid_scatter_m:
        return (f"not meaningful: travelled {distance_m * 1000:.1f} mm, less than {PATH_NOISE_FACTOR:g} times "
                f"the mid point's scatter about its path ({mid_scatter_m * 1000:.1f} mm)")
    return "meaningful"


def mid_scatter_m(mid_xy, mid_ref) -> float:
    """RMS distance (m) of the mid points from their swimming reference (beat wobble and point noise)."""
    d = np.hypot(np.asarray(mid_xy[0]) - mid_ref[0], np.asarray(mid_xy[1]) - mid_ref[1])
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d ** 2))) if d.size else math.nan


def mean_heading_rad(heading_rad) -> float:
    """Circular mean of a heading series, rad (NaN when it has no finite value)."""
    h = np.asarray(heading_rad, float)
    h = h[np.isfinite(h)]
    return float(np.angle(np.mean(np.exp(1j * h)))) if h.size else math.nan


def flow_velocity(config, heading_rad):
    """``(ux, uy, direction_deg)`` of the water, m/s; ``(0, 0, NaN)`` without a flow speed (still water).

    The direction is where the water goes; by default against the fish's mean heading
    (`heading_rad`), i.e. the water comes from ahead of the fish.
    """
    speed = config.flow_speed_m_per_s
    if speed is None:
        return 0.0, 0.0, math.nan
    if config.flow_direction_deg is not None:
        direction = float(config.flow_direction_deg)
    else:
        direction = math.degrees(mean_heading_rad(heading_rad)) + 180.0
    direction = (direction + 180.0) % 360.0 - 180.0
    rad = math.radians(direction)
    return speed * math.cos(rad), speed * math.sin(rad), direction


def swimming_speed_m_per_s(mid_velocity, t, ux: float, uy: float) -> float:
    """Mean speed through the water, m/s: the water-frame arc length of the mid's fitted path / duration.

    `mid_velocity(t) -> (vx, vy)` is the fitted mid path's ground velocity (m/s) at any t;
    the water-frame velocity is that minus the flow's ``(ux, uy)``. 5-point Gauss-Legendre
    per sample interval, as the ground arc length (so without a flow it equals the mean
    ground speed).
    """
    t = np.asarray(t, float)
    duration = float(t[-1] - t[0]) if t.size > 1 else 0.0
    if not duration > 0:
        return math.nan
    a, b = t[:-1], t[1:]
    half = (b - a) / 2
    nodes = (a + b)[:, None] / 2 + half[:, None] * _GAUSS_X[None, :]
    vx, vy = mid_velocity(nodes)
    speed = np.hypot(vx - ux, vy - uy)
    return float(((speed * _GAUSS_W[None, :]).sum(axis=1) * half).sum() / duration)


def strouhal_number(beat_hz: float, tail_amplitude_m: float, speed_m_per_s: float) -> float:
    """``f A / U`` with A the tail's peak-to-peak excursion (2 x its amplitude); NaN without a speed."""
    if not (math.isfinite(speed_m_per_s) and speed_m_per_s > 0):
        return math.nan
    return float(beat_hz * 2.0 * tail_amplitude_m / speed_m_per_s)


def flume_summary(config, *, verdict: str, swimming_speed: float, body_length_m: float, flow, beat_hz: float,
                  tail_amplitude_m: float) -> dict:
    """The summary keys of this module, in the order of summary.json."""
    ux, uy, direction = flow
    known = config.flow_speed_m_per_s is not None or verdict == "meaningful"
    return {
        "path_figures": verdict,
        "flow_speed_m_per_s": float(config.flow_speed_m_per_s or 0.0),
        "flow_direction_deg": direction,
        "swimming_speed_m_per_s": swimming_speed,
        "swimming_speed_bl_per_s": swimming_speed / body_length_m,
        "strouhal_number": strouhal_number(beat_hz, tail_amplitude_m, swimming_speed) if known else math.nan,
    }
