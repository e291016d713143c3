"""The 2007 script's numbers, computed exactly as its Appendix D listing does.

Legacy mode exists so that a lab can check the numbers it published with the 2007
MATLAB script against the new tool: every quantity below keeps the script's name, its
units and its quirks. Each quirk carries a one-line comment ``# quirk: ...; corrected:``
saying what `fishtrack.kinematics.analysis` does instead. Line numbers (L1445, ...) are those of
the OCR'd thesis text; "seed note N" refers to the list of the script's errors in the
README ("Departures from the 2007 script").

Where the listing is silent or lost to OCR, these resolutions are used:

- ``calcDist`` (not in the listing): the polyline length of the mid points.
- ``calcDeriv`` (not in the listing): a forward difference of a 2xK ``[values; times]``
  array, stamped at the left time (K -> K-1).
- The redefinitions of ``F`` for the head and the tail (L1620, L1650) survive only as
  continuation lines; they are restored (a MATLAB anonymous function freezes its
  coefficients, so without them head and tail would reuse the mid fit).
- L1667 defines ``y_dot`` a second time where ``y_ddot`` is meant (OCR); ``y_ddot`` is
  restored, and ``curvature`` keeps the printed (wrong) numerator
  ``x_dot.*y_dot - y_dot.*x_ddot``.
- ``quadl`` (adaptive Lobatto, tolerance 1e-6) is replaced by 10-point Gauss-Legendre
  quadrature on each sampling interval, which agrees far inside quadl's tolerance for
  these smooth integrands.
- Points are in MATLAB's image coordinates (the centre of the top-left pixel is (1, 1)),
  i.e. fishtrack's pixel coordinates + 1, so the data file matches old files. Rows with
  a missing keypoint are dropped (the script had a click in every frame). The script
  assumed square pixels; legacy mode ignores ``pixel_aspect`` and ``field``.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd

from fishtrack.errors import PointsError
from fishtrack.schema import DEFAULT_BODY_WIDTH_M, POINT_COORD_COLUMNS

#: The script's hard-coded body length, 10 inches (L1685, L1786).
SCRIPT_BODY_LENGTH_M = 10 * 2.54 / 100
_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)

#: Units of the legacy.json values (the script's own: pixels unless divided by scaleFactor).
LEGACY_UNITS = {
    "timeArray": "s",
    "scaleFactor": "px/m",
    "F_width": "px",
    "totalDist": "m",
    "headDist": "m", "tailDist": "m", "medDist": "m",
    "lengthValsM": "[px; s]", "lengthValsH": "[px; s]", "lengthValsT": "[px; s]",
    "velValsM": "[px/s; s]", "velValsH": "[px/s; s]", "velValsT": "[px/s; s]",
    "accelValsM": "[px/s^2; s]", "accelValsH": "[px/s^2; s]", "accelValsT": "[px/s^2; s]",
    "curvature": "1/px", "turnRadArray": "px", "curvature_2": "1/px", "turnRadArray_2": "px",
    "turnRad": "body lengths of 10 inches",
    "phi_vals": "[rad; s]", "phi_vals2": "[rad; s]", "omega_vals": "[rad/s; s]", "omega_vals2": "[rad/s; s]",
    "x_predict_2": "px", "y_predict_2": "px",
    "positionsM": "px (MATLAB image coordinates)", "positionsH": "px (MATLAB image coordinates)",
    "positionsT": "px (MATLAB image coordinates)",
}

#: Columns of the script's text data file (L1818-1830), all eight really written.
DATA_FILE_COLUMNS = ("timeArray_s", "mid_x_px", "mid_y_px", "head_x_px", "head_y_px", "tail_x_px", "tail_y_px",
                     "scaleFactor_px_per_m")


def calc_dist(x, y) -> float:
    """``calcDist``: polyline length of the points (resolution: not in the listing)."""
    # quirk: raw-click polyline grows with click noise (+6 % at 1 px); corrected: arc length of the fit.
    return float(np.sum(np.hypot(np.diff(x), np.diff(y))))


def calc_deriv(vals: np.ndarray) -> np.ndarray:
    """``calcDeriv``: forward difference of ``[values; times]``, stamped at the left time."""
    v, t = vals[0], vals[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.diff(v) / np.diff(t)
    return np.vstack([d, t[:-1]])


def _line_distances(pos: np.ndarray, p: np.ndarray, *, sticky: bool) -> np.ndarray:
    """Signed distances from the x(y) line ``p`` (L1470-1560), the script's way."""
    a_fit, b_fit = p
    dist = np.zeros(pos.shape[1])
    mul_neg = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        for i in range(pos.shape[1]):
            x_t, y_t = pos[0, i], pos[1, i]
            m = 1 / a_fit
            m_p = -1 / m
            a = 1 / a_fit
            b = -b_fit / a_fit
            c1, c2 = a - m_p, b - y_t + m_p * x_t
            x_c = -c2 / c1  # roots([c1, c2])
            if sticky:
                # quirk: no `else` (L1521): -1 for good after x_c > x_t; corrected: the fish's left, per frame.
                if x_c > x_t:
                    mul_neg = 1.0
                    mul_neg = -1.0  # noqa: F841 - the listing's two statements
            else:
                mul_neg = 1.0 if x_c > x_t else -1.0
            y_c = y_t + m_p * x_c - m_p * x_t
            dist[i] = mul_neg * math.sqrt((x_c - x_t) ** 2 + (y_c - y_t) ** 2)
    return dist


def _length_vals(time_array, p_x, p_y):
    """``lengthVals``: quadl of the fitted speed from t(1) to t(i+1), stamped t(i)."""
    dx, dy = np.polyder(p_x), np.polyder(p_y)

    def speed(t):  # the anonymous function F (L1597, restored for head and tail)
        return np.sqrt(np.polyval(dx, t) ** 2 + np.polyval(dy, t) ** 2)

    a, b = time_array[:-1], time_array[1:]
    half = (b - a) / 2
    nodes = (a + b)[:, None] / 2 + half[:, None] * _GL_X[None, :]
    pieces = (speed(nodes) * _GL_W[None, :]).sum(axis=1) * half
    # quirk: distance to t(i+1) stamped t(i), a sample early (L1600); corrected: stamped when reached.
    return np.vstack([np.cumsum(pieces), time_array[:-1]])


# numpy 2 has RankWarning in numpy.exceptions only; 1.26 (the oldest supported) at the top
_RANK_WARNING = getattr(np.exceptions, "RankWarning", None) or np.RankWarning


def _polyfit(x, y, deg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", _RANK_WARNING)
        return np.polyfit(x, y, deg)


def _complete_rows(points_df: pd.DataFrame, fps, source):
    """The rows with head, mid and tail (checked: columns, frame rate, at least 5 rows) and their frames."""
    missing = [c for c in ("frame", *POINT_COORD_COLUMNS) if c not in points_df.columns]
    if missing:
        raise PointsError(f"'{source}' lacks column(s) {missing}; expected points.csv columns")
    if not (fps and math.isfinite(float(fps)) and fps > 0):
        raise PointsError(f"legacy analysis needs a positive frame rate, but got {fps!r}")
    coords = points_df[list(POINT_COORD_COLUMNS)].to_numpy(float)
    keep = np.all(np.isfinite(coords), axis=1)
    pts = points_df.loc[keep].reset_index(drop=True)
    n = len(pts)
    if n < 5:
        raise PointsError(f"'{source}': legacy analysis needs at least 5 frames with head, mid and tail "
                          f"(the script's 4th-order polyfit), but got {n}")
    return pts, pts["frame"].to_numpy(np.int64)


def _matlab_positions(pts: pd.DataFrame, keypoint: str) -> np.ndarray:
    """A keypoint's 2xN ``[x; y]`` in MATLAB image coordinates (px): fishtrack pixel + 1."""
    return np.vstack([pts[f"{keypoint}_x_px"].to_numpy(float) + 1, pts[f"{keypoint}_y_px"].to_numpy(float) + 1])


def _scale_factor(pts: pd.DataFrame, frames, body_width_m, scale_px_per_m, source):
    """``F_width`` (px), ``scaleFactor`` (px/m) and where the scale came from."""
    f_width = float(pts["width_px"].iloc[0]) if "width_px" in pts else math.nan
    if scale_px_per_m is not None:
        return f_width, float(scale_px_per_m), "given"
    if not (math.isfinite(f_width) and f_width > 0):
        raise PointsError(f"'{source}': legacy scaleFactor needs width_px in the first frame "
                          f"(frame {frames[0]}), but got {f_width}; give a scale instead")
    # quirk: scale from the first frame's width only; corrected: median width over good frames.
    return f_width, f_width / body_width_m, "first-frame width"


def _line_distances_m(positions: dict, scale_px_per_m: float) -> dict:
    """``p_M/H/T`` (the x(y) lines) and ``headDist``, ``tailDist``, ``medDist`` (m) from them."""
    # quirk: lines fitted as x(y) (L1445); corrected: total-least-squares line or the own smoothed path.
    p = {name: _polyfit(pos[1], pos[0], 1) for name, pos in positions.items()}
    # quirk: the distances' sign follows image x; corrected: lateral deflection + to the fish's left.
    head_dist = _line_distances(positions["H"], p["H"], sticky=False)
    tail_dist = _line_distances(positions["T"], p["T"], sticky=True)
    med_dist = _line_distances(positions["M"], p["M"], sticky=False)
    return {"p_M": p["M"], "p_H": p["H"], "p_T": p["T"], "headDist": head_dist / scale_px_per_m,
            "tailDist": tail_dist / scale_px_per_m, "medDist": med_dist / scale_px_per_m}


def _time_fits(time_array, positions: dict) -> dict:
    """4th-order x(t), y(t) fits per keypoint: coefficients, ``lengthVals``, ``velVals``, ``accelVals``, predictions."""
    # quirk: 4th-order fits in absolute time (ill-conditioned); corrected: centred, scaled time.
    fits = {}
    out = {}
    for name, pos in positions.items():
        p_x = _polyfit(time_array, pos[0], 4)
        p_y = _polyfit(time_array, pos[1], 4)
        fits[f"p_{name}_x"], fits[f"p_{name}_y"] = p_x, p_y
        length_vals = _length_vals(time_array, p_x, p_y)
        # quirk: calcDeriv stamps at the left time (half a sample early); corrected: fit derivatives.
        vel_vals = calc_deriv(length_vals)
        accel_vals = calc_deriv(vel_vals)
        out[f"lengthVals{name}"] = length_vals
        out[f"velVals{name}"] = vel_vals
        out[f"accelVals{name}"] = accel_vals
        suffix = "" if name == "M" else name
        out[f"x_predict_2{suffix}"] = np.polyval(p_x, time_array)
        out[f"y_predict_2{suffix}"] = np.polyval(p_y, time_array)
    return {**fits, **out}


def _fit_curvature(p_x, p_y, t) -> dict:
    """``curvature`` (1/px) and ``turnRadArray`` (px) of the mid's x(t), y(t) fit, with the printed numerator."""
    x_dot = np.polyval(np.polyder(p_x), t)
    y_dot = np.polyval(np.polyder(p_y), t)
    x_ddot = np.polyval(np.polyder(p_x, 2), t)
    with np.errstate(invalid="ignore", divide="ignore"):
        # quirk: numerator x'y' - y'x'' (L1668); corrected: (x'y'' - y'x'') / (x'^2 + y'^2)^1.5, y up.
        curvature = (x_dot * y_dot - y_dot * x_ddot) / ((x_dot ** 2 + y_dot ** 2) ** 1.5)
        turn_rad_array = 1.0 / curvature
    return {"curvature": curvature, "turnRadArray": turn_rad_array}


def _turn_parabola(positions_m, scale_px_per_m: float) -> dict:
    """The y(x) parabola of the mid: ``p_turn``, ``curvature_2`` (1/px), ``turnRadArray_2`` (px), ``turnRad`` (BL)."""
    p_turn = _polyfit(positions_m[0], positions_m[1], 2)
    a_turn, b_turn, c_turn = p_turn
    x_predict_t = positions_m[0]
    y_predict_t = a_turn * x_predict_t ** 2 + b_turn * x_predict_t + c_turn
    y_t_dot = 2 * a_turn * x_predict_t + b_turn
    with np.errstate(invalid="ignore", divide="ignore"):
        # quirk: y' where y'' belongs (L1682); corrected: signed curvature of the fitted path.
        curvature_2 = y_t_dot / ((1 + y_t_dot ** 2) ** 1.5)
        turn_rad_array_2 = 1.0 / curvature_2
        # quirk: y(x) parabola vertex radius in 10-inch BL (L1685); corrected: circle fit, 1/mean curvature.
        turn_rad = 1 / (2 * a_turn) * 1 / scale_px_per_m / SCRIPT_BODY_LENGTH_M
    return {"p_turn": p_turn, "y_predict_t": y_predict_t, "curvature_2": curvature_2,
            "turnRadArray_2": turn_rad_array_2, "turnRad": float(turn_rad)}


def _heading_vals(positions_h, positions_m, time_array) -> dict:
    """``phi_vals`` (rad) mid -> head, its quadratic ``phi_vals2`` and their rates ``omega_vals``, ``omega_vals2``."""
    del_x = positions_h[0] - positions_m[0]
    del_y = positions_h[1] - positions_m[1]
    # quirk: atan2(dX, dY) from image +y, never unwrapped (L1689); corrected: atan2(dy, dx), unwrapped.
    phi_vals = np.vstack([np.arctan2(del_x, del_y), time_array])
    p_phi = _polyfit(time_array, phi_vals[0], 2)
    phi_vals2 = np.vstack([np.polyval(p_phi, time_array), time_array])
    return {"phi_vals": phi_vals, "p_phi": p_phi, "phi_vals2": phi_vals2, "omega_vals": calc_deriv(phi_vals),
            "omega_vals2": calc_deriv(phi_vals2)}


def compute_legacy(points_df: pd.DataFrame, *, fps: float, step: int | None = None,
                   body_width_m: float = DEFAULT_BODY_WIDTH_M, scale_px_per_m: float | None = None,
                   source: str = "points table") -> dict:
    """The 2007 script's quantities (Appendix D), with the script's names and units.

    Parameters
    ----------
    points_df : DataFrame
        points.csv columns (pixels, fishtrack convention). Rows with a missing keypoint
        are dropped.
    fps : float
        The video's frame rate (``frameRate``).
    step : int, optional
        The script's ``interval``, recorded only (the times come from the frames).
    body_width_m : float
        ``F_width_known`` (default 2 inches).
    scale_px_per_m : float, optional
        Use this ``scaleFactor`` instead of the first frame's width (the script had no
        such option; for points without widths).
    source : str
        Name of the points for messages.

    Returns
    -------
    dict
        The script's variables: ``timeArray``, ``scaleFactor``, ``totalDist``,
        ``headDist``, ``tailDist``, ``medDist``, ``lengthValsM/H/T``, ``velValsM/H/T``,
        ``accelValsM/H/T`` (2xK lists ``[values; times]``), ``curvature``,
        ``turnRadArray``, ``curvature_2``, ``turnRadArray_2``, ``turnRad``, ``phi_vals``,
        ``phi_vals2``, ``omega_vals``, ``omega_vals2``, fitted positions, fit
        coefficients, ``dataM`` (the data file's rows), ``units`` and a few values
        converted to metres (``*_m``, ``turnRadArray_bl``).

    Raises
    ------
    PointsError
        Fewer than 5 complete rows (a 4th-order fit needs 5), or no width in the first
        frame and no `scale_px_per_m`.
    """
    pts, frames = _complete_rows(points_df, fps, source)
    n = len(pts)
    # timeArray = [(frameInitial - 1):interval:(frameFinal - 1)] / frameRate: 0-based frame / fps
    time_array = frames / float(fps)
    positions = {"M": _matlab_positions(pts, "mid"), "H": _matlab_positions(pts, "head"),
                 "T": _matlab_positions(pts, "tail")}
    positions_m = positions["M"]
    f_width, sf, scale_source = _scale_factor(pts, frames, body_width_m, scale_px_per_m, source)
    result = {
        "frameInitial": int(frames[0]) + 1,  # MATLAB's 1-based frame numbers
        "frameFinal": int(frames[-1]) + 1,
        "interval": int(step) if step is not None else int(np.gcd.reduce(np.diff(frames))) if n > 1 else 1,
        "frameRate": float(fps),
        "F_width": f_width,
        "F_width_known": float(body_width_m),
        "scaleFactor": sf,
        "scaleFactor_source": scale_source,
        "timeArray": time_array,
        "positionsM": positions_m, "positionsH": positions["H"], "positionsT": positions["T"],
        "totalDist": calc_dist(positions_m[0], positions_m[1]) / sf,
        **_line_distances_m(positions, sf),
        **_time_fits(time_array, positions),
    }
    result.update(_fit_curvature(result["p_M_x"], result["p_M_y"], time_array))
    result.update(_turn_parabola(positions_m, sf))
    result.update(_heading_vals(positions["H"], positions_m, time_array))
    # quirk: the format string had 7 fields for 8 values (L1826); corrected: all 8 written.
    result["dataM"] = np.column_stack([time_array, positions_m[0], positions_m[1], positions["H"][0],
                                       positions["H"][1], positions["T"][0], positions["T"][1], np.full(n, sf)])
    result.update({
        # as plotted in the script's figures 6-8 and 11 (divided by scaleFactor)
        "lengthValsM_m": result["lengthValsM"][0] / sf,
        "velValsM_m_per_s": result["velValsM"][0] / sf,
        "accelValsM_m_per_s2": result["accelValsM"][0] / sf,
        "turnRadArray_bl": result["turnRadArray"] / sf / SCRIPT_BODY_LENGTH_M,
        "turnRadArray_2_bl": np.abs(result["turnRadArray_2"]) / sf / SCRIPT_BODY_LENGTH_M,
        "units": LEGACY_UNITS,
    })
    return result


def format_legacy_data(legacy: dict) -> str:
    """The script's text data file (L1818-1830): 8 columns ``%12.6f`` per row.

    Columns: time (s), mid x, mid y, head x, head y, tail x, tail y (px, MATLAB image
    coordinates), scaleFactor (px/m). The script's format string had 7 fields for 8
    values, so from row 2 on each line started with the previous row's scaleFactor
    (seed note 15); all eight are written here.
    """
    rows = np.asarray(legacy["dataM"], float)
    return "".join(" ".join(f"{v:12.6f}" for v in row) + "\n" for row in rows)
