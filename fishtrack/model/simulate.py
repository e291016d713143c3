"""Open- and closed-loop simulation of the swimmer model with `scipy.integrate.solve_ivp`.

Integration: explicit Runge-Kutta 8(5,3) (``DOP853``), ``rtol = 1e-8``, ``atol = 1e-10``
by default (the state is metres, radians and m/s of order 0.01-1, so ``atol`` is far
below any measurable quantity). The tail inputs are piecewise constant (one beat-average
thrust per segment: the model averages over the 0.5 s tail beat as Eq. 2.11 does), and
every switch -- a compass reading, the start and end of a neutral hold -- is a terminal
`solve_ivp` event (``t - t_switch``): the solver locates it, stops there and restarts
with the new input, so no step straddles a discontinuity.

Closed loop (Ch. 3, 4.7.2, Appendix C): every ``1 / sample_hz`` seconds the tail is
held at neutral (no thrust) for ``neutral_hold_s``, the compass is read at the end of the
hold (Eq. 4.1 through the CMPS03 pulse), `FirmwareController` computes the new duties,
and swimming resumes with their bias. The first reading is at t = 0 without a hold.
Default hold: ``min(0.5 s, period / 8)`` -- the prototype's 0.5 s at 0.25 Hz, shrinking
to nothing as the rate grows so that a high rate approximates continuous sensing. The
firmware's real cycle is 4 s of swimming *plus* the hold (~4.5 s); here the period
includes the hold so that ``sample_hz`` is the true rate.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

from fishtrack.errors import ModelError
from fishtrack.model.bias import bias_to_deflections, measured_to_deflections, saturate_bias
from fishtrack.model.controller import (
    FirmwareController,
    compass_angle_from_pulse,
    compass_pulse_from_angle,
    compass_to_world_deg,
    world_to_compass_deg,
)
from fishtrack.model.dynamics import Dynamics
from fishtrack.model.params import ModelParams
from fishtrack.schema import SIM_COLUMNS

DEFAULT_DURATION_S = 30.0
DEFAULT_SAMPLE_HZ = 0.25
RTOL = 1e-8
ATOL = 1e-10


def default_neutral_hold_s(sample_hz: float) -> float:
    """``min(0.5, period / 8)`` s: 0.5 s at the prototype's 0.25 Hz."""
    return min(0.5, 1.0 / sample_hz / 8.0)


def _check_number(name, value, *, positive=False, allow_none=False):
    if value is None and allow_none:
        return
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value):
        raise ModelError(f"simulate: {name} must be a finite number, but got {value!r}")
    if positive and not value > 0:
        raise ModelError(f"simulate: {name} must be positive, but got {value!r}")


def _check_simulate_inputs(*, h1_m, h2_m, bias, closed_loop, heading_ref_deg, sample_hz, initial: dict):
    """Reject inconsistent tail inputs and non-finite (or non-positive) numbers, as `simulate` documents."""
    if (h1_m is None) != (h2_m is None):
        raise ModelError("simulate: h1_m and h2_m go together; give both")
    if closed_loop and h1_m is not None:
        raise ModelError("simulate: closed loop sets the bias itself; do not give h1_m/h2_m")
    if closed_loop and heading_ref_deg is None:
        raise ModelError("simulate: closed loop needs heading_ref_deg")
    for name, value in initial.items():
        _check_number(name, value)
    _check_number("bias", bias, allow_none=True)
    _check_number("h1_m", h1_m, allow_none=True)
    _check_number("h2_m", h2_m, allow_none=True)
    _check_number("heading_ref_deg", heading_ref_deg, allow_none=True)
    _check_number("sample_hz", sample_hz, positive=True)


def _output_times_s(time_s, duration_s, output_hz, t0_s) -> np.ndarray:
    """The output times, s: `time_s` checked, else every ``1 / output_hz`` from `t0_s` for `duration_s`."""
    if time_s is None:
        _check_number("duration_s", duration_s, positive=True)
        _check_number("output_hz", output_hz, positive=True)
        n = int(math.floor(duration_s * output_hz + 1e-9)) + 1
        return t0_s + np.arange(n) / output_hz
    times = np.asarray(time_s, dtype=float)
    if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
        raise ModelError("simulate: time_s must be a non-empty 1-D array of finite times")
    if np.any(np.diff(times) <= 0):
        raise ModelError("simulate: time_s must be strictly increasing")
    if times[0] < t0_s - 1e-12:
        raise ModelError(f"simulate: time_s starts at {times[0]} s, before t0_s = {t0_s} s")
    return times


def _open_loop_input(p: ModelParams, bias, h1_m, h2_m):
    """The constant open-loop input ``(h_low_m, h_high_m, bias)``: measured H1 / H2, else the saturated bias."""
    if h1_m is not None:
        h_low, h_high = measured_to_deflections(h1_m, h2_m)
        return h_low, h_high, float("nan") if bias is None else float(bias)
    b_cmd = 0.0 if bias is None else float(bias)
    h_low, h_high = bias_to_deflections(b_cmd, p)
    return h_low, h_high, saturate_bias(b_cmd, p.max_bias)


def _closed_loop(dyn, p: ModelParams, y0, times, *, t0_s, t_end, sample_hz, neutral_hold_s, heading_ref_deg,
                 rtol, atol):
    """Compass control: a reading every ``1 / sample_hz`` s, each after a neutral hold; ``(states, rows)``."""
    period = 1.0 / sample_hz
    hold_s = default_neutral_hold_s(sample_hz) if neutral_hold_s is None else float(neutral_hold_s)
    if not 0 <= hold_s < period:
        raise ModelError(f"simulate: neutral_hold_s must be in [0, {period:g}) s for sample_hz = {sample_hz:g}, "
                         f"but got {hold_s:g}")
    controller = FirmwareController(heading_ref_deg=float(heading_ref_deg))
    state = y0
    t = t0_s
    all_states, all_rows = [], []
    k = 0
    while True:
        # compass reading at t (end of a hold): Eq. 4.1 round trip through the pulse
        compass = world_to_compass_deg(math.degrees(state[2]), p.compass_north_deg)
        measured = compass_to_world_deg(compass_angle_from_pulse(compass_pulse_from_angle(compass)),
                                        p.compass_north_deg)
        b = controller.step(measured)
        h_low, h_high = bias_to_deflections(b, p)
        k += 1
        t_next = t0_s + k * period
        swim_end = min(t_next - hold_s, t_end)
        segments = [(t, swim_end, h_low, h_high, b)]
        if swim_end < t_end and hold_s > 0:
            segments.append((swim_end, min(t_next, t_end), 0.0, 0.0, 0.0))
        mask = (times >= t - 1e-12) & ((times < t_next - 1e-12) | (t_next >= t_end))
        state, (seg_times, seg_states, seg_rows) = _integrate_chain(dyn, state, segments, times[mask],
                                                                      rtol, atol, t_stop=t_end)
        all_states.append(seg_states)
        all_rows.extend(seg_rows)
        if t_next >= t_end - 1e-12:
            break
        t = t_next
    states = np.concatenate(all_states, axis=0) if all_states else np.empty((0, 6))
    return states, all_rows


def simulate(params: ModelParams | None = None, *, duration_s: float = DEFAULT_DURATION_S,
             bias: float | None = None, h1_m: float | None = None, h2_m: float | None = None,
             closed_loop: bool = False, heading_ref_deg: float | None = None,
             heading0_deg: float = 0.0, x0_m: float = 0.0, y0_m: float = 0.0,
             u0_m_per_s: float = 0.0, v0_m_per_s: float = 0.0, r0_rad_per_s: float = 0.0,
             t0_s: float = 0.0, sample_hz: float = DEFAULT_SAMPLE_HZ, neutral_hold_s: float | None = None,
             output_hz: float = 50.0, time_s=None, rtol: float = RTOL, atol: float = ATOL) -> pd.DataFrame:
    """Simulate the swimmer; one row per output time in `schema.SIM_COLUMNS`.

    Parameters
    ----------
    params : ModelParams, optional
        Default: Appendix A.
    duration_s : float
        Length of the run, s (ignored when `time_s` is given).
    bias : float, optional
        Open-loop tail bias B (Eq. 2.17; saturated at ``params.max_bias``). Default 0.
    h1_m, h2_m : float, optional
        Measured tail deflections (Table 5.1: H1 to the right, H2 to the left), m, instead
        of the bias model. Give both.
    closed_loop : bool
        Compass heading control towards `heading_ref_deg` (world degrees, CCW from +x).
    heading0_deg : float
        Initial heading, world degrees.
    x0_m, y0_m, u0_m_per_s, v0_m_per_s, r0_rad_per_s, t0_s : float
        Initial pose, body-frame velocities and start time (default: at rest at the origin).
    sample_hz : float
        Compass rate in closed loop (default 0.25 Hz, the prototype's).
    neutral_hold_s : float, optional
        Tail-neutral time before each reading (default `default_neutral_hold_s`).
    output_hz : float
        Output rows per second (ignored when `time_s` is given).
    time_s : array_like of shape (n,), optional
        Explicit increasing output times, s, starting at or after `t0_s`.
    rtol, atol : float
        `solve_ivp` tolerances.

    Returns
    -------
    pandas.DataFrame
        ``time_s, x_m, y_m, heading_rad, u_m_per_s, v_m_per_s, r_rad_per_s, thrust_n,
        bias``. ``heading_rad`` is continuous (not wrapped); ``thrust_n`` is the forward
        thrust T_i; ``bias`` is the bias after saturation at ``params.max_bias`` (the
        duties' Eq. 2.17 bias in closed loop; 0 while the tail is held at neutral, NaN in
        open loop driven by measured H1/H2 without a bias).
    """
    p = ModelParams() if params is None else params
    _check_simulate_inputs(h1_m=h1_m, h2_m=h2_m, bias=bias, closed_loop=closed_loop, heading_ref_deg=heading_ref_deg,
                           sample_hz=sample_hz,
                           initial={"heading0_deg": heading0_deg, "x0_m": x0_m, "y0_m": y0_m,
                                    "u0_m_per_s": u0_m_per_s, "v0_m_per_s": v0_m_per_s,
                                    "r0_rad_per_s": r0_rad_per_s, "t0_s": t0_s})
    times = _output_times_s(time_s, duration_s, output_hz, t0_s)
    t_end = float(times[-1])

    dyn = Dynamics(p)
    y0 = np.array([x0_m, y0_m, math.radians(heading0_deg), u0_m_per_s, v0_m_per_s, r0_rad_per_s])

    # piecewise-constant inputs: list of (t_start, t_stop, h_low, h_high, bias_value)
    if not closed_loop:
        segments = [(t0_s, t_end, *_open_loop_input(p, bias, h1_m, h2_m))]
        states, rows = _integrate_segments(dyn, y0, segments, times, rtol, atol)
        return _frame(times, states, rows, dyn)

    states, rows = _closed_loop(dyn, p, y0, times, t0_s=t0_s, t_end=t_end, sample_hz=sample_hz,
                                neutral_hold_s=neutral_hold_s, heading_ref_deg=heading_ref_deg, rtol=rtol, atol=atol)
    return _frame(times, states, rows, dyn)


def _switch_event(t_switch: float):
    """A terminal `solve_ivp` event at the time ``t_switch`` (crossing upwards)."""
    def event(t, _y):
        return t - t_switch

    event.terminal = True
    event.direction = 1.0
    return event


def _segment_rhs(dyn, h_low, h_high):
    """The ODE right-hand side ``f(t, y)`` for one segment's constant tail deflections (m)."""
    def rhs(_t, y):
        return dyn.rhs(y, h_low, h_high)

    return rhs


def _integrate_chain(dyn, state, segments, out_times, rtol, atol, t_stop=None):
    """Integrate consecutive segments from `state`; states at `out_times` (inside them).

    Each segment owns the output times in ``[t_a, t_b)``; the last one also owns ``t_b``.
    A segment ending before `t_stop` (the end of the run) ends on a terminal event.
    """
    eps = 1e-12
    t_stop = segments[-1][1] if t_stop is None else t_stop
    out_states = np.full((out_times.size, 6), np.nan)
    rows = [None] * out_times.size
    assigned = np.zeros(out_times.size, dtype=bool)
    for j, (t_a, t_b, h_low, h_high, b) in enumerate(segments):
        upper = (out_times <= t_b + eps) if j == len(segments) - 1 else (out_times < t_b - eps)
        sel = (out_times >= t_a - eps) & upper & ~assigned
        seg_t = out_times[sel]
        if t_b > t_a:
            # the switch at t_b (a reading, a hold) is a terminal event: the solver locates it and
            # stops there, so no step straddles the change of input
            switch = _switch_event(t_b) if t_b < t_stop - eps else None
            sol = solve_ivp(_segment_rhs(dyn, h_low, h_high), (t_a, t_stop if switch else t_b), state,
                            method="DOP853", rtol=rtol, atol=atol, dense_output=seg_t.size > 0,
                            events=switch)
            if not sol.success or (switch is not None and sol.status != 1):
                raise ModelError(f"simulate: integration failed at t = {sol.t[-1]:.3f} s: {sol.message}")
            if seg_t.size:
                out_states[sel] = sol.sol(np.clip(seg_t, t_a, t_b)).T
            state = sol.y[:, -1]
        elif seg_t.size:
            out_states[sel] = state
        assigned |= sel
        for idx in np.flatnonzero(sel):
            rows[idx] = (h_low, h_high, b)
    return state, (out_times, out_states, rows)


def _integrate_segments(dyn, y0, segments, times, rtol, atol):
    _, (_, states, rows) = _integrate_chain(dyn, y0, segments, times, rtol, atol)
    return states, rows


def _frame(times, states, rows, dyn) -> pd.DataFrame:
    thrust = np.array([dyn.thrust(h_lo, h_hi, s[3])[0] for (h_lo, h_hi, _), s in zip(rows, states)])
    bias = np.array([b for (_, _, b) in rows], dtype=float)
    data = {"time_s": times, "x_m": states[:, 0], "y_m": states[:, 1], "heading_rad": states[:, 2],
            "u_m_per_s": states[:, 3], "v_m_per_s": states[:, 4], "r_rad_per_s": states[:, 5],
            "thrust_n": thrust, "bias": bias}
    return pd.DataFrame(data, columns=list(SIM_COLUMNS))
