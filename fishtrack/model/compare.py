"""Measured versus simulated trajectories: alignment, errors, and fitted corrections.

`compare_with_model` runs the swimmer model (`fishtrack.model.simulate`) from a trial's
measured initial pose, on the measured times, and reports the errors of Table 5.2:
the RMS of the position error in metres, and as a percentage of the distance travelled
along the measured trajectory. `fit_corrections` fits the model's correction factors
(translational inertia, surge / sway drag, rotational drag, optionally the deflection
factor) to a set of trials by least squares, with uncertainties and the error on trials
left out of the fit.

Conventions: the measured centre of mass is the ``mid`` point (the thesis's Sec. 5.3);
positions in metres, world frame (x right, y up); headings counter-clockwise.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import optimize

from fishtrack.errors import ModelError, PointsError
from fishtrack.model.bias import bias_to_deflections, measured_to_deflections
from fishtrack.model.params import ModelParams
from fishtrack.model.simulate import simulate
from fishtrack.model.thrust import reynolds_number, thrust_components

#: Correction factors `fit_corrections` can fit (fields of `ModelParams`).
FIT_FACTORS = {"inertia": ("inertia_factor",), "surge_drag": ("surge_drag_factor",),
               "lateral_drag": ("sway_drag_factor", "rot_drag_factor"),
               "sway_drag": ("sway_drag_factor",), "rot_drag": ("rot_drag_factor",),
               "rot_inertia": ("rot_inertia_factor",), "deflection": ("deflection_factor",)}
#: The thesis's three hand-tuned corrections: translational inertia, C_Di, and C_Dj (which
#: scales both the sway drag of Eqs. 2.2, 2.6-2.7 and the rotational drag of Eqs. 2.4-2.5).
DEFAULT_FIT = ("inertia", "surge_drag", "lateral_drag")


@dataclass(frozen=True)
class ComparisonResult:
    """One trial against the model.

    Attributes
    ----------
    summary : dict
        ``model_rms_error_m``, ``model_rms_error_pct`` (Table 5.2), ``model_heading_rms_deg``,
        ``model_final_error_m``, ``model_distance_m`` (the distance the percentage uses),
        ``model_bias``, ``model_h1_m``, ``model_h2_m``, ``model_input`` ('bias' | 'h1h2'),
        ``model_thrust_n`` (mean forward thrust of the run), ``model_n_samples``,
        ``model_reynolds_number`` (Eq. 2.16 from the trial's mean speed and L).
    simulated : DataFrame
        `schema.SIM_COLUMNS` on the measured times (plus ``frame``).
    measured : DataFrame
        ``time_s, x_m, y_m, heading_rad`` used for the comparison (NaN where missing),
        plus ``error_m`` (position error per sample).
    params : ModelParams
    """

    summary: dict
    simulated: pd.DataFrame
    measured: pd.DataFrame
    params: ModelParams


def _column(df, names, source):
    for n in names:
        if n in df.columns:
            return pd.to_numeric(df[n], errors="coerce").to_numpy(float)
    raise PointsError(f"'{source}': expected a column {' or '.join(repr(n) for n in names)}, "
                      f"but the kinematics table has {list(df.columns)[:12]}")


def _analysed_mask(df: pd.DataFrame):
    """The ``analysed`` column as booleans (it may come back from a CSV as text), or None."""
    if "analysed" not in df.columns:
        return None
    col = df["analysed"]
    if pd.api.types.is_bool_dtype(col):
        return col.to_numpy(bool)
    if pd.api.types.is_numeric_dtype(col):
        return np.nan_to_num(col.to_numpy(float), nan=0.0) != 0
    return col.astype(str).str.strip().str.lower().isin(("true", "1", "1.0", "yes")).to_numpy()


def measured_track(kinematics_df: pd.DataFrame, *, source: str = "kinematics") -> pd.DataFrame:
    """The measured trajectory the model is compared with.

    Position: ``mid_x_m, mid_y_m`` (the mid body stands for the centre of mass, Sec. 5.3).
    Heading: ``heading_fit_rad`` (or ``heading_smooth_rad``) when present, i.e. with the
    tail beat's head yaw removed, else ``heading_rad``.
    Rows outside the analysed stretch (``analysed`` False) become NaN.
    """
    t = _column(kinematics_df, ["time_s"], source)
    x = _column(kinematics_df, ["mid_x_m"], source)
    y = _column(kinematics_df, ["mid_y_m"], source)
    h = _column(kinematics_df, ["heading_fit_rad", "heading_smooth_rad", "heading_rad"], source)
    analysed = _analysed_mask(kinematics_df)
    if analysed is not None:
        x, y, h = (np.where(analysed, a, np.nan) for a in (x, y, h))
    out = pd.DataFrame({"time_s": t, "x_m": x, "y_m": y, "heading_rad": h})
    if "frame" in kinematics_df.columns:
        out.insert(0, "frame", kinematics_df["frame"].to_numpy())
    return out


def in_water_frame(track: pd.DataFrame, flow_velocity_m_per_s) -> pd.DataFrame:
    """`track` as seen from the water moving at ``(ux, uy)`` m/s: each position less the flow's drift since the start.

    The swimmer model knows no current: in a flow tank the fish swims through water that
    carries it back, so the model is compared with the path through the water, ``p(t) -
    u_flow (t - t0)`` (t0 the first time), whose velocity is the swimming velocity.
    """
    ux, uy = (float(v) for v in flow_velocity_m_per_s)
    t = track["time_s"].to_numpy(float)
    elapsed = t - t[np.isfinite(t)][0] if np.isfinite(t).any() else t
    out = track.copy()
    out["x_m"] = track["x_m"].to_numpy(float) - ux * elapsed
    out["y_m"] = track["y_m"].to_numpy(float) - uy * elapsed
    return out


def _start_fit(t, v):
    """Value and slope at ``t = 0`` of a robust quadratic (linear below 5 samples) through (t, v)."""
    deg = 2 if t.size >= 5 else 1
    coef = np.polyfit(t, v, deg)
    for _ in range(2):  # reject gross outliers (a mis-tracked frame) and refit
        res = v - np.polyval(coef, t)
        mad = 1.4826 * float(np.median(np.abs(res - np.median(res))))
        keep = np.abs(res) <= max(4 * mad, 1e-4)  # floor: 0.1 mm / 0.006 deg is never an outlier
        if keep.all() or keep.sum() < deg + 2:
            break
        t, v = t[keep], v[keep]
        coef = np.polyfit(t, v, deg)
    return float(np.polyval(coef, 0.0)), float(np.polyval(np.polyder(coef), 0.0))


def _initial_state(kin: pd.DataFrame, track: pd.DataFrame, initial_velocity: str, source: str,
                   beat_hz: float = 2.0):
    """Start time index, pose and body-frame velocities ``(u, v, r)`` for the simulation.

    The pose and velocities at the first usable frame come from a robust quadratic fit
    over the first two tail beats (three when two hold fewer than 15
    samples) of the raw mid point and the raw mid-to-head heading:
    that averages out the beat's wobble and click noise, is unbiased for a fish
    accelerating from rest, and avoids the end effects of a whole-trial smoothing fit.
    The sway speed starts at 0 (see below); the surge speed is the fitted velocity along
    the heading.
    """
    if initial_velocity not in ("measured", "rest"):
        raise ModelError(f"initial_velocity: expected 'measured' or 'rest', but got {initial_velocity!r}")
    raw_heading = _column(kin, ["heading_rad"], source) if "heading_rad" in kin.columns \
        else track["heading_rad"].to_numpy(float)
    analysed = _analysed_mask(kin)
    if analysed is not None:
        raw_heading = np.where(analysed, raw_heading, np.nan)
    t_all = track["time_s"].to_numpy(float)
    x_all, y_all = track["x_m"].to_numpy(float), track["y_m"].to_numpy(float)
    ok = np.isfinite(x_all) & np.isfinite(y_all) & np.isfinite(raw_heading) & np.isfinite(t_all)
    if ok.sum() < 2:
        raise PointsError(f"'{source}': expected at least 2 frames with a position and heading to compare "
                          f"with the model, but got {int(ok.sum())}")
    i0 = int(np.flatnonzero(ok)[0])
    t0 = t_all[i0]
    # whole beats (>= 2) so the wobble averages out, and >= 15 samples so the slope at the
    # window's end is not noise; at most 3 beats, beyond which a start from rest is no
    # longer quadratic
    dt = float(np.median(np.diff(t_all[ok]))) if ok.sum() > 1 else 1.0
    n_beats = min(max(2, math.ceil(15 * dt * beat_hz - 1e-9)), 3)
    win = ok & (t_all <= t0 + n_beats / beat_hz + 1e-9)
    if win.sum() < 2:
        win = ok & (np.cumsum(ok) <= 2)
    t = t_all[win] - t0
    x0, vx = _start_fit(t, x_all[win])
    y0, vy = _start_fit(t, y_all[win])
    heading0, r0 = _start_fit(t, np.unwrap(raw_heading[win]))
    if initial_velocity == "rest":
        return i0, x0, y0, heading0, (0.0, 0.0, 0.0)
    # surge = the velocity along the heading; the sway is taken as 0: the mid point carries the
    # beat's wobble, and an error in a small sway decays only slowly under quadratic drag
    return i0, x0, y0, heading0, (vx * math.cos(heading0) + vy * math.sin(heading0), 0.0, r0)


def distance_travelled_m(track: pd.DataFrame, *, kinematics_df: pd.DataFrame | None = None,
                         beat_hz: float = 2.0) -> float:
    """Distance along the measured trajectory, m (the denominator of Table 5.2's percentage).

    The kinematics' own arc length (``distance_m`` column, of the smoothed mid path) when
    present; otherwise the polyline through the mid points taken once per tail beat, so
    that the beat's side-to-side wobble and click noise do not inflate it.
    """
    if kinematics_df is not None and "distance_m" in kinematics_df.columns:
        d = pd.to_numeric(kinematics_df["distance_m"], errors="coerce").to_numpy(float)
        d = d[np.isfinite(d)]
        if d.size >= 2:
            return float(d[-1] - d[0])
    ok = np.isfinite(track["x_m"]).to_numpy() & np.isfinite(track["y_m"]).to_numpy()
    t = track["time_s"].to_numpy()[ok]
    x, y = track["x_m"].to_numpy()[ok], track["y_m"].to_numpy()[ok]
    if t.size < 2:
        return math.nan
    grid = np.arange(t[0], t[-1], 1.0 / beat_hz)
    grid = np.append(grid, t[-1])
    xs, ys = np.interp(grid, t, x), np.interp(grid, t, y)
    return float(np.sum(np.hypot(np.diff(xs), np.diff(ys))))


def _mean_speed(track: pd.DataFrame) -> float:
    """Mean speed over the measured track, m/s (distance once per beat / duration)."""
    ok = np.isfinite(track["x_m"]).to_numpy() & np.isfinite(track["y_m"]).to_numpy()
    t = track["time_s"].to_numpy()[ok]
    if t.size < 2 or t[-1] <= t[0]:
        return math.nan
    return distance_travelled_m(track) / float(t[-1] - t[0])


def compare_with_model(kinematics_df: pd.DataFrame, *, bias: float | None = None, h1_m: float | None = None,
                       h2_m: float | None = None, params: ModelParams | None = None,
                       initial_velocity: str = "measured", distance_m: float | None = None,
                       source: str = "kinematics", rtol: float = 1e-8, atol: float = 1e-10,
                       flow_velocity_m_per_s=None) -> ComparisonResult:
    """Simulate a trial's inputs from its measured initial pose and compare.

    Parameters
    ----------
    kinematics_df : DataFrame
        From `fishtrack.kinematics.analysis.compute_kinematics` (needs ``time_s, mid_x_m, mid_y_m``
        and ``heading_rad``; uses ``heading_fit_rad`` and ``analysed`` when present).
    bias : float, optional
        The trial's tail bias B (drives the model through Eqs. 2.9, 2.17).
    h1_m, h2_m : float, optional
        Measured tail deflections (Table 5.1: H1 right, H2 left), m; used instead of the
        bias model when given (the thesis's Ch. 5 comparison does this).
    params : ModelParams, optional
        Default Appendix A.
    initial_velocity : {'measured', 'rest'}
        Start with the measured surge speed and turn rate (default; from a robust
        quadratic fit over the first two tail beats, like the starting pose; sway 0), or
        at rest (the thesis's trials start at rest, so both agree for them).
    distance_m : float, optional
        Distance travelled for the percentage; default `distance_travelled_m`.
    flow_velocity_m_per_s : (float, float), optional
        The water's velocity in a flow tank, m/s (world x, y). The comparison is then
        made in the water's frame (`in_water_frame`): the measured initial velocity is
        the swimming velocity, and the distance of the percentage and the Reynolds number
        are those through the water (the beat-sampled polyline of the water-frame path).

    Returns
    -------
    ComparisonResult

    Notes
    -----
    ``model_rms_error_m = sqrt(mean(|p_meas - p_sim|^2))`` over the samples with a
    measured position, and ``model_rms_error_pct = 100 x rms / distance`` (Table 5.2).
    ``model_heading_rms_deg`` is the RMS of the wrapped heading difference.
    """
    if bias is None and h1_m is None and h2_m is None:
        raise ModelError("compare_with_model: give the trial's bias, or its measured h1_m and h2_m")
    if (h1_m is None) != (h2_m is None):
        raise ModelError("compare_with_model: h1_m and h2_m go together; give both")
    p = ModelParams() if params is None else params
    track = measured_track(kinematics_df, source=source)
    if flow_velocity_m_per_s is not None:  # through the water; the ground distance no longer applies
        track = in_water_frame(track, flow_velocity_m_per_s)
    i0, x0, y0, heading0, vel0 = _initial_state(kinematics_df, track, initial_velocity, source, p.tail_beat_hz)
    times = track["time_s"].to_numpy(float)[i0:]
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise PointsError(f"'{source}': expected finite, strictly increasing time_s")
    use_h = h1_m is not None
    sim = simulate(p, time_s=times, t0_s=float(times[0]), bias=bias, h1_m=h1_m, h2_m=h2_m,
                   heading0_deg=math.degrees(heading0), x0_m=x0, y0_m=y0, u0_m_per_s=vel0[0], v0_m_per_s=vel0[1],
                   r0_rad_per_s=vel0[2], rtol=rtol, atol=atol)
    # pad the rows before the start (not simulated) with NaN so both tables align
    n_pad = i0
    if n_pad:
        pad = pd.DataFrame({c: np.full(n_pad, np.nan) for c in sim.columns})
        pad["time_s"] = track["time_s"].to_numpy(float)[:i0]
        sim = pd.concat([pad, sim], ignore_index=True)
    if "frame" in track.columns:
        sim.insert(0, "frame", track["frame"].to_numpy())
    dx = track["x_m"].to_numpy() - sim["x_m"].to_numpy()
    dy = track["y_m"].to_numpy() - sim["y_m"].to_numpy()
    err = np.hypot(dx, dy)
    ok = np.isfinite(err)
    rms = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else math.nan
    dh = track["heading_rad"].to_numpy() - sim["heading_rad"].to_numpy()
    dh = (dh + math.pi) % (2 * math.pi) - math.pi
    okh = np.isfinite(dh)
    heading_rms = float(np.degrees(np.sqrt(np.mean(dh[okh] ** 2)))) if okh.any() else math.nan
    dist = distance_travelled_m(track, kinematics_df=kinematics_df if flow_velocity_m_per_s is None else None,
                                beat_hz=p.tail_beat_hz) if distance_m is None else float(distance_m)
    pct = 100.0 * rms / dist if dist and math.isfinite(dist) and dist > 0 else math.nan
    if use_h:
        h_low, h_high = measured_to_deflections(h1_m, h2_m)
    else:
        h_low, h_high = bias_to_deflections(bias, p)
    measured = track.copy()
    measured["error_m"] = err
    summary = {
        "model_rms_error_m": rms,
        "model_rms_error_pct": pct,
        "model_heading_rms_deg": heading_rms,
        "model_final_error_m": float(err[ok][-1]) if ok.any() else math.nan,
        "model_distance_m": dist,
        "model_bias": math.nan if bias is None else float(bias),
        "model_h1_m": -h_low,
        "model_h2_m": h_high,
        "model_input": "h1h2" if use_h else "bias",
        "model_thrust_n": float(np.nanmean(sim["thrust_n"].to_numpy(float))),
        "model_thrust_at_rest_n": thrust_components(h_low, h_high, 0.0, p)[0],
        "model_n_samples": int(ok.sum()),
        # Eq. 2.16 from the trial's own mean speed and the model's length (not the thesis's 3600)
        "model_reynolds_number": reynolds_number(_mean_speed(track), p.length_m, density_kg_m3=p.water_density_kg_m3,
                                                 viscosity_pa_s=p.water_viscosity_pa_s) if dist == dist else math.nan,
        "model_initial_velocity": initial_velocity,
        "model_frame": "ground" if flow_velocity_m_per_s is None else "water",
    }
    return ComparisonResult(summary=summary, simulated=sim, measured=measured, params=p)


# == fitting ====================================================================================
@dataclass(frozen=True)
class Trial:
    """One trial for `fit_corrections`: its kinematics and its tail input."""

    kinematics: pd.DataFrame
    bias: float | None = None
    h1_m: float | None = None
    h2_m: float | None = None
    name: str = ""


@dataclass(frozen=True)
class FitResult:
    """Fitted correction factors.

    Attributes
    ----------
    factors : dict
        ``{param field: fitted value}`` (e.g. ``inertia_factor``), relative to the
        starting parameters' values times the starting factor.
    std : dict
        One-sigma uncertainty of each factor (least-squares covariance, inflated for the
        autocorrelation of the residuals; see `fit_corrections`).
    params : ModelParams
        The starting parameters with the fitted factors.
    fit_trials : list of str
    train : dict
        ``{trial name: model_rms_error_pct}`` on the trials fitted.
    heldout : dict
        ``{trial name: model_rms_error_pct}`` on each trial left out (cross-validation).
    cv_factors : dict
        ``{left-out trial: factors of that fit}`` (leave-one-out only).
    cost : float
        Final RMS position residual over all fitted samples, m.
    """

    factors: dict
    std: dict
    params: ModelParams
    fit_trials: list
    train: dict
    heldout: dict
    cv_factors: dict = field(default_factory=dict)
    cost: float = math.nan
    n_samples: int = 0
    n_effective: float = math.nan

    def to_dict(self) -> dict:
        """The fit as plain dicts and lists (factors, uncertainties, errors; no parameters object)."""
        return {"factors": dict(self.factors), "std": dict(self.std), "fit_trials": list(self.fit_trials),
                "train_rms_error_pct": dict(self.train), "heldout_rms_error_pct": dict(self.heldout),
                "cv_factors": {k: dict(v) for k, v in self.cv_factors.items()},
                "rms_residual_m": self.cost, "n_samples": self.n_samples, "n_effective": self.n_effective}


def _trial_name(trial: Trial, i: int) -> str:
    return trial.name or f"trial{i}"


def _check_trials(trials):
    out = []
    for i, t in enumerate(trials):
        if not isinstance(t, Trial):
            raise ModelError(f"fit_corrections: trial {i}: expected a compare.Trial, but got {type(t).__name__}")
        if t.bias is None and t.h1_m is None:
            raise ModelError(f"fit_corrections: trial '{_trial_name(t, i)}' has neither a bias nor h1_m/h2_m")
        out.append(t)
    if not out:
        raise ModelError("fit_corrections: expected at least one trial, but got none")
    return out


def _trial_residuals(params: ModelParams, trial, prep, pose, rtol):
    times, x, y, ok, (x0, y0, h0, vel0) = prep
    dx, dy, dh, du, dv = pose
    try:
        sim = simulate(params, time_s=times, t0_s=float(times[0]), bias=trial.bias if trial.h1_m is None else None,
                       h1_m=trial.h1_m, h2_m=trial.h2_m, heading0_deg=math.degrees(h0 + dh), x0_m=x0 + dx,
                       y0_m=y0 + dy, u0_m_per_s=vel0[0] + du, v0_m_per_s=vel0[1] + dv, r0_rad_per_s=vel0[2],
                       rtol=rtol,
                       atol=rtol * 1e-2)
        rx = sim["x_m"].to_numpy() - x
        ry = sim["y_m"].to_numpy() - y
    except ModelError:
        rx = ry = np.full(times.size, 1.0)
    return np.concatenate([rx[ok], ry[ok]])


def _prepare(trial: Trial, i: int, initial_velocity: str, beat_hz: float):
    name = _trial_name(trial, i)
    track = measured_track(trial.kinematics, source=name)
    i0, x0, y0, h0, vel0 = _initial_state(trial.kinematics, track, initial_velocity, name, beat_hz)
    times = track["time_s"].to_numpy(float)[i0:]
    x = track["x_m"].to_numpy(float)[i0:]
    y = track["y_m"].to_numpy(float)[i0:]
    ok = np.isfinite(x) & np.isfinite(y)
    return times, x, y, ok, (x0, y0, h0, vel0)


def _n_effective(residuals_per_trial) -> float:
    """Effective number of independent residuals: ``n (1 - rho) / (1 + rho)`` per series."""
    n_eff = 0.0
    for r in residuals_per_trial:
        if r.size < 3:
            n_eff += r.size
            continue
        r0 = r - r.mean()
        denom = float(np.dot(r0, r0))
        rho = float(np.dot(r0[:-1], r0[1:]) / denom) if denom > 0 else 0.0
        rho = min(max(rho, 0.0), 0.999)
        n_eff += r.size * (1 - rho) / (1 + rho)
    return n_eff


_N_POSE = 5  # per-trial start offsets: x, y, heading, surge and sway speed


def _fit_once(trials, prepared, base: ModelParams, names, rtol, fit_pose):
    """Least squares in (log factors, per-trial initial-pose offsets)."""
    groups = [FIT_FACTORS[n] for n in names]  # each fitted multiplier scales one or more fields
    fields_ = [f for g in groups for f in g]
    n_f, n_t = len(groups), len(trials)
    n_pose = _N_POSE * n_t if fit_pose else 0
    sizes = [2 * int(p[3].sum()) for p in prepared]
    pose_scale = np.array([0.01, 0.01, 0.05, 0.01, 0.01])  # m, m, rad, m/s, m/s: typical start errors

    def make(v):
        return dataclasses.replace(base, **{f: float(getattr(base, f) * math.exp(x))
                                            for g, x in zip(groups, v[:n_f]) for f in g})

    def pose(v, k):
        return v[n_f + _N_POSE * k:n_f + _N_POSE * (k + 1)] * pose_scale if fit_pose else (0.0,) * _N_POSE

    def fun(v):
        params = make(v)
        return np.concatenate([_trial_residuals(params, t, p, pose(v, k), rtol)
                               for k, (t, p) in enumerate(zip(trials, prepared))])

    sparsity = None
    if fit_pose:
        sparsity = np.zeros((sum(sizes), n_f + n_pose), dtype=int)
        row = 0
        for k, m in enumerate(sizes):
            sparsity[row:row + m, :n_f] = 1
            sparsity[row:row + m, n_f + _N_POSE * k:n_f + _N_POSE * (k + 1)] = 1
            row += m
    lo = np.concatenate([np.full(n_f, -4.0), np.full(n_pose, -np.inf)])
    hi = np.concatenate([np.full(n_f, 4.0), np.full(n_pose, np.inf)])
    sol = optimize.least_squares(fun, np.zeros(n_f + n_pose), method="trf", bounds=(lo, hi),
                                 jac_sparsity=sparsity, diff_step=1e-4, xtol=1e-6, ftol=1e-8, gtol=1e-8)
    return sol, make, fields_, groups


def _check_factor_names(names):
    """Reject names not in `FIT_FACTORS` and factors that share a parameter field."""
    for n in names:
        if n not in FIT_FACTORS:
            raise ModelError(f"fit_corrections: unknown factor {n!r}; expected some of {list(FIT_FACTORS)}")
    all_fields = [f for n in names for f in FIT_FACTORS[n]]
    if len(set(all_fields)) != len(all_fields):
        raise ModelError(f"fit_corrections: factors {names} overlap ('lateral_drag' is sway_drag and rot_drag "
                         f"together); give each field once")


def _fit_indices(fit_on, trial_names) -> list:
    """Indices of the trials to fit: all without `fit_on`, else those it gives by index or name."""
    if fit_on is None:
        return list(range(len(trial_names)))
    fit_idx = []
    for key in fit_on:
        if isinstance(key, str):
            if key not in trial_names:
                raise ModelError(f"fit_corrections: fit_on names unknown trial {key!r}; "
                                 f"expected one of {trial_names}")
            fit_idx.append(trial_names.index(key))
        else:
            fit_idx.append(int(key))
    return fit_idx


def _factor_std(sol, fit_prep, fitted: ModelParams, groups):
    """One-sigma uncertainty of each fitted field, inflated by ``n / n_eff``; and ``n_eff``."""
    r = sol.fun
    # per-series residuals for the autocorrelation inflation
    series, k = [], 0
    for p_ in fit_prep:
        m = int(p_[3].sum())
        series.extend([r[k:k + m], r[k + m:k + 2 * m]])
        k += 2 * m
    n_eff = _n_effective(series)
    jac = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    dof = max(r.size - jac.shape[1], 1)
    s2 = float(np.dot(r, r)) / dof
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2 * max(r.size / max(n_eff, 1.0), 1.0)
        std_log = np.sqrt(np.clip(np.diag(cov)[:len(groups)], 0, None))
    except np.linalg.LinAlgError:
        std_log = np.full(len(groups), np.inf)
    return {f: float(getattr(fitted, f) * s) for g, s in zip(groups, std_log) for f in g}, n_eff


def _rms_error_pct(trial: Trial, name: str, params: ModelParams, initial_velocity: str, rtol: float) -> float:
    """`compare_with_model`'s ``model_rms_error_pct`` of one trial under `params`."""
    return compare_with_model(trial.kinematics, bias=trial.bias, h1_m=trial.h1_m, h2_m=trial.h2_m, params=params,
                              initial_velocity=initial_velocity, source=name, rtol=rtol,
                              atol=rtol * 1e-2).summary["model_rms_error_pct"]


def _leave_one_out(trials, prepared, trial_names, base: ModelParams, names, fields_, *, rtol, fit_initial_pose,
                   initial_velocity):
    """Cross-validation: each trial's error (%) on a fit to the others, and that fit's factors."""
    heldout, cv_factors = {}, {}
    for i in range(len(trials)):
        others = [j for j in range(len(trials)) if j != i]
        sol_i, make_i, _, _ = _fit_once([trials[j] for j in others], [prepared[j] for j in others], base,
                                        names, rtol, fit_initial_pose)
        p_i = make_i(sol_i.x)
        cv_factors[trial_names[i]] = {f: float(getattr(p_i, f)) for f in fields_}
        heldout[trial_names[i]] = _rms_error_pct(trials[i], trial_names[i], p_i, initial_velocity, rtol)
    return heldout, cv_factors


def fit_corrections(trials, *, params: ModelParams | None = None, factors=DEFAULT_FIT, fit_on=None,
                    cross_validate: bool = True, initial_velocity: str = "measured",
                    fit_initial_pose: bool = True, rtol: float = 1e-6) -> FitResult:
    """Fit the model's correction factors to trials by least squares on the positions.

    Parameters
    ----------
    trials : sequence of Trial
    params : ModelParams, optional
        Starting parameters (default Appendix A); the fitted factors multiply its values
        (a fitted ``inertia_factor`` of 1.1 means 10 % more translational inertia).
    factors : sequence of str
        Names from `FIT_FACTORS`: 'inertia', 'surge_drag', 'lateral_drag' (sway and
        rotational drag by one multiplier, the thesis's C_Dj), 'sway_drag', 'rot_drag',
        'rot_inertia', 'deflection' (the last only matters for trials given by bias).
        Default ('inertia', 'surge_drag', 'lateral_drag'): the three the thesis tuned.
    fit_on : sequence of int or str, optional
        Trials (indices or names) to fit; the rest are held out and only judged -- the
        thesis's procedure is to fit B = 0 and 1.4 and judge B = 1 and 1.2. Default: fit
        all, and (``cross_validate``) judge each trial on a fit to the others.
    cross_validate : bool
        Leave-one-out cross-validation when `fit_on` is None (needs >= 2 trials).
    fit_initial_pose : bool
        Also fit each trial's starting position, heading, surge and sway speed (5
        nuisance offsets per trial, default True): an error of a few millimetres, degrees
        or mm/s
        in the estimated start otherwise biases the factors, since the inertia shows only
        in the first second's few millimetres of motion.

    Returns
    -------
    FitResult

    Notes
    -----
    Residuals are the x and y position differences, m, on every measured sample, starting
    each trial from its measured initial pose (as `compare_with_model`). The factors are
    fitted in log space (they stay positive). Their covariance is ``s^2 (J^T J)^-1`` with
    ``s^2`` the residual variance; because consecutive residuals of a trajectory are
    strongly correlated, it is inflated by ``n / n_eff`` (lag-1 autocorrelation), which
    keeps the uncertainties honest rather than absurdly small.
    """
    trials = _check_trials(trials)
    base = ModelParams() if params is None else params
    names = list(factors)
    _check_factor_names(names)
    trial_names = [_trial_name(t, i) for i, t in enumerate(trials)]
    fit_idx = _fit_indices(fit_on, trial_names)
    if not fit_idx:
        raise ModelError("fit_corrections: no trial to fit")
    if "deflection" in names and all(trials[i].h1_m is not None for i in fit_idx):
        raise ModelError("fit_corrections: the deflection factor only acts through the bias model, but every "
                         "fitted trial is given by measured h1/h2; fit it on trials given by their bias")
    prepared = [_prepare(t, i, initial_velocity, base.tail_beat_hz) for i, t in enumerate(trials)]
    fit_trials = [trials[i] for i in fit_idx]
    fit_prep = [prepared[i] for i in fit_idx]
    n_samples = int(sum(2 * p[3].sum() for p in fit_prep))
    if n_samples <= len(names):
        raise ModelError(f"fit_corrections: {n_samples} residuals cannot fix {len(names)} factors")

    sol, make, fields_, groups = _fit_once(fit_trials, fit_prep, base, names, rtol, fit_initial_pose)
    fitted = make(sol.x)
    r = sol.fun
    std_out, n_eff = _factor_std(sol, fit_prep, fitted, groups)
    factors_out = {f: float(getattr(fitted, f)) for f in fields_}

    train = {trial_names[i]: _rms_error_pct(trials[i], trial_names[i], fitted, initial_velocity, rtol)
             for i in fit_idx}
    heldout, cv_factors = {}, {}
    if fit_on is not None:
        heldout = {trial_names[i]: _rms_error_pct(trials[i], trial_names[i], fitted, initial_velocity, rtol)
                   for i in range(len(trials)) if i not in fit_idx}
    elif cross_validate and len(trials) >= 2:
        heldout, cv_factors = _leave_one_out(trials, prepared, trial_names, base, names, fields_, rtol=rtol,
                                             fit_initial_pose=fit_initial_pose, initial_velocity=initial_velocity)
    return FitResult(factors=factors_out, std=std_out, params=fitted, fit_trials=[trial_names[i] for i in fit_idx],
                     train=train, heldout=heldout, cv_factors=cv_factors,
                     cost=float(np.sqrt(np.mean(r ** 2))), n_samples=int(r.size), n_effective=float(n_eff))
