"""Every matplotlib figure of fishtrack (Agg backend): figures are returned, never shown.

Each ``plot_*`` function takes tables (points, kinematics, simulation) and returns a
`matplotlib.figure.Figure`. Nothing here computes physics: positions, distances,
speeds, accelerations, headings, turn rates, fits and the tail-beat frequency come from
`fishtrack.kinematics.analysis` (the columns of ``kinematics.csv`` and the keys of
``summary.json``). The only numbers made here are for display: degrees from radians,
body lengths from metres, and the amplitude spectrum of the tail deflection, whose peak
marker is nevertheless ``summary['tail_beat_hz']``.

Figures are built with `matplotlib.figure.Figure` directly (no pyplot state), so they
are safe to build in worker threads and are garbage-collected like any object.

Colours follow the 2007 script: head blue, mid body green, tail red.
A function whose columns are absent raises `PointsError` naming them; the report turns
that into a note in place of the figure.
"""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg", force=False)

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from fishtrack.errors import PointsError  # noqa: E402
from fishtrack.schema import KEYPOINTS  # noqa: E402

#: Line colours per keypoint (the 2007 script's 'b', 'g', 'r').
KEYPOINT_COLORS = {"head": "tab:blue", "mid": "tab:green", "tail": "tab:red"}
#: Legend labels per keypoint.
KEYPOINT_LABELS = {"head": "Head", "mid": "Mid body", "tail": "Tail"}
MODEL_COLOR = "tab:orange"
REFERENCE_COLOR = "tab:purple"

#: Figure size in inches (width, height): one column of a two-column paper at 2x.
FIGSIZE_IN = (6.4, 4.0)
FIGSIZE_SQUARE_IN = (6.4, 5.2)

# Optional kinematics columns, per keypoint ({k} is head / mid / tail), as
# `fishtrack.kinematics.analysis` writes them. The first name
# found is used; the report omits a figure (with a note) when none is present.
# The mid body's columns may also go without a prefix (``distance_m`` is the mid body's
# distance in `fishtrack.kinematics.analysis`): see `MID_FALLBACK`.
DISTANCE_COLUMNS = ("{k}_distance_m",)
SPEED_COLUMNS = ("{k}_speed_m_per_s",)
ACCEL_COLUMNS = ("{k}_accel_m_per_s2",)
MID_FALLBACK = {DISTANCE_COLUMNS: "distance_m", SPEED_COLUMNS: "speed_m_per_s",
                ACCEL_COLUMNS: "accel_m_per_s2"}
FIT_X_COLUMNS = ("{k}_fit_x_m",)
FIT_Y_COLUMNS = ("{k}_fit_y_m",)
HEADING_FIT_COLUMNS = ("heading_smooth_rad", "heading_fit_rad")
TURN_RATE_COLUMNS = ("turn_rate_rad_per_s",)
TURN_RADIUS_BL_COLUMNS = ("turn_radius_bl",)
TURN_RADIUS_M_COLUMNS = ("turn_radius_m",)


def _new_figure(figsize=FIGSIZE_IN) -> Figure:
    return Figure(figsize=figsize, layout="constrained")


def _legend_outside(ax, **kwargs):
    """Legend in a row below the axes, so it never hides data (constrained layout makes room)."""
    n = len(ax.get_legend_handles_labels()[0])
    return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=n if n <= 4 else 3,
                     frameon=False, **kwargs)


def _plain_log_ticks(axis):
    """Label a log axis with plain numbers (0.5, 1, 2, 5, 10) instead of powers of ten."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _find_column(df: pd.DataFrame, templates, key: str | None = None) -> str | None:
    """First column of `templates` (formatted with keypoint `key`) present in `df`."""
    for template in templates:
        name = template.format(k=key) if key is not None else template
        if name in df.columns:
            return name
    return None


def _require(df: pd.DataFrame, columns, what: str) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise PointsError(f"{what} needs column(s) {missing} in the kinematics table, but they are absent")


def _values(df: pd.DataFrame, column: str) -> np.ndarray:
    return pd.to_numeric(df[column], errors="coerce").to_numpy(dtype=float)


def _finite_or_none(value) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _per_keypoint_plot(kinematics, templates, *, ylabel, title, what, scale=1.0,
                       order=("head", "mid", "tail"), mid_under: bool = True) -> Figure:
    """One line per keypoint of the first column of `templates` found for it."""
    _require(kinematics, ["time_s"], what)
    columns = {k: _find_column(kinematics, templates, k) for k in order}
    fallback = MID_FALLBACK.get(tuple(templates))
    if columns.get("mid") is None and fallback in kinematics.columns:
        columns["mid"] = fallback
    present = {k: c for k, c in columns.items() if c is not None}
    if not present:
        names = [t.format(k=k) for t in templates for k in order] + ([fallback] if fallback else [])
        raise PointsError(f"{what} needs one of the columns {names} in the kinematics table, but none is present")
    fig = _new_figure()
    ax = fig.add_subplot()
    t = _values(kinematics, "time_s")
    for key, column in present.items():
        # the mid body wide and underneath, so head or tail lines on top of it stay visible
        wide = mid_under and key == "mid" and len(present) > 1
        dashed = mid_under and key == "tail"  # head and tail may coincide too: both stay visible
        ax.plot(t, _values(kinematics, column) * scale, color=KEYPOINT_COLORS[key], label=KEYPOINT_LABELS[key],
                linewidth=3.5 if wide else 1.4, zorder=1.9 if wide else 2.1, alpha=0.45 if wide else 1.0,
                linestyle="--" if dashed else "-")
    ax.set_xlabel("Time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


# == figure 1: tracks over a frame ========================================================
def plot_tracks_px(points: pd.DataFrame, *, background=None, background_label: str | None = None,
                   fits_px: dict | None = None, image_size_px=None, title: str | None = None) -> Figure:
    """Head, mid and tail tracks (and their fits) in pixel coordinates over an image.

    Parameters
    ----------
    points : DataFrame
        points.csv columns ``{head,mid,tail}_{x,y}_px``.
    background : ndarray of shape (H, W) or (H, W, 3), optional
        A video frame (RGB uint8) or the LoG trajectory map (float), drawn under the
        tracks with pixel (0, 0) at the top left. A 2-D float image is shown on [0, 1]
        (saturating above, as MATLAB's ``imshow``), a 2-D integer image on [0, 255].
    background_label : str, optional
        What the background is (e.g. 'frame 120'), for the title.
    fits_px : dict, optional
        ``{keypoint: (x_px, y_px)}`` fitted curves, drawn as lines.
    image_size_px : (width, height), optional
        Axis limits when there is no background.
    title : str, optional
    """
    _require(points, [f"{k}_{a}_px" for k in KEYPOINTS for a in ("x", "y")], "the track figure")
    fig = _new_figure(FIGSIZE_SQUARE_IN)
    ax = fig.add_subplot()
    if background is not None:
        image = np.asarray(background)
        cmap = "gray" if image.ndim == 2 else None
        ax.imshow(image, cmap=cmap, origin="upper", interpolation="nearest", vmin=0 if image.ndim == 2 else None,
                  vmax=(1 if image.dtype.kind == "f" else 255) if image.ndim == 2 else None,
                  extent=(-0.5, image.shape[1] - 0.5, image.shape[0] - 0.5, -0.5))
    for key in KEYPOINTS:
        ax.plot(_values(points, f"{key}_x_px"), _values(points, f"{key}_y_px"), linestyle="none",
                marker="o", markersize=3, markerfacecolor="none", color=KEYPOINT_COLORS[key],
                label=f"{KEYPOINT_LABELS[key]} (measured)")
    for key, (x_px, y_px) in (fits_px or {}).items():
        ax.plot(np.asarray(x_px, float), np.asarray(y_px, float), color=KEYPOINT_COLORS[key], linewidth=1.5,
                label=f"{KEYPOINT_LABELS[key]} (fit)")
    if background is not None:
        h, w = np.asarray(background).shape[:2]
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
    elif image_size_px is not None:
        w, h = image_size_px
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
    else:
        ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_xlabel("x [px] (right)")
    ax.set_ylabel("y [px] (down)")
    ax.set_title(title or ("Tracks" + (f" over {background_label}" if background_label else "")))
    ax.legend(loc="best", fontsize="small", ncols=2, framealpha=0.85)
    return fig


# == figure 2: lateral deflection (script figure 5) ============================================
def plot_lateral(kinematics: pd.DataFrame, *, title: str) -> Figure:
    """Lateral deflection of head, tail and mid body versus time (the script's figure 5).

    Positive deflection is to the fish's left. `title` names the trial, as the script's
    ``title('Clear Bass F 5.0 Hz')``.
    """
    return _per_keypoint_plot(kinematics, ("{k}_lateral_m",), ylabel="Lateral deflection [m] (+ = left)",
                              title=title, what="the lateral-deflection figure",
                              order=("head", "tail", "mid"), mid_under=False)


# == figures 3-5: distance, speed, acceleration (script figures 6-8) ==========================
def plot_distance(kinematics: pd.DataFrame) -> Figure:
    """Distance travelled along the trajectory versus time (the script's figure 6)."""
    return _per_keypoint_plot(kinematics, DISTANCE_COLUMNS, ylabel="Distance along trajectory [m]",
                              title="Distance travelled", what="the distance figure")


def plot_speed(kinematics: pd.DataFrame) -> Figure:
    """Speed along the trajectory versus time (the script's figure 7).

    Uses ``{head,tail}_speed_m_per_s`` when present and the mid body's
    ``mid_speed_m_per_s`` or the contract's ``speed_m_per_s``.
    """
    return _per_keypoint_plot(kinematics, SPEED_COLUMNS, ylabel="Speed [m/s]", title="Speed",
                              what="the speed figure")


def plot_acceleration(kinematics: pd.DataFrame) -> Figure:
    """Acceleration along the trajectory versus time (the script's figure 8)."""
    return _per_keypoint_plot(kinematics, ACCEL_COLUMNS, ylabel="Acceleration [m/s²]",
                              title="Acceleration along the trajectory", what="the acceleration figure")


# == figure 6: heading (script figure 9) ====================================================
def plot_heading(kinematics: pd.DataFrame) -> Figure:
    """Heading (degrees, counter-clockwise from +x) with its fit, versus time."""
    _require(kinematics, ["time_s", "heading_rad"], "the heading figure")
    fig = _new_figure()
    ax = fig.add_subplot()
    t = _values(kinematics, "time_s")
    ax.plot(t, np.degrees(_values(kinematics, "heading_rad")), color="tab:blue", linestyle="none", marker=".",
            markersize=4, label="Measured")
    fit = _find_column(kinematics, HEADING_FIT_COLUMNS)
    if fit:
        ax.plot(t, np.degrees(_values(kinematics, fit)), color="tab:red", linewidth=1.5, label="Smoothed (fit)")
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Heading [deg] (CCW from +x)")
    ax.set_title("Heading")
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


# == figure 7: turn rate (script figure 10) =================================================
def plot_turn_rate(kinematics: pd.DataFrame, *, mean_turn_rate_deg_per_s=None) -> Figure:
    """Turn rate (deg/s, positive = left turn) versus time, with its mean when given."""
    column = _find_column(kinematics, TURN_RATE_COLUMNS)
    if column is None:
        raise PointsError(f"the turn-rate figure needs one of the columns {list(TURN_RATE_COLUMNS)} in the "
                          "kinematics table, but none is present")
    _require(kinematics, ["time_s"], "the turn-rate figure")
    fig = _new_figure()
    ax = fig.add_subplot()
    t = _values(kinematics, "time_s")
    ax.plot(t, np.degrees(_values(kinematics, column)), color="tab:blue", linewidth=1.2, label="Measured")
    mean = _finite_or_none(mean_turn_rate_deg_per_s)
    if mean is not None:
        ax.axhline(mean, color="0.3", linestyle="--", linewidth=1.0, label=f"Mean {mean:.3g} deg/s")
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Turn rate [deg/s] (+ = left)")
    ax.set_title("Turn rate")
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


# == figure 8: turning radius (script figure 11) ============================================
def plot_turn_radius(kinematics: pd.DataFrame, *, body_length_m: float, turn_radius_bl=None) -> Figure:
    """Turning radius in body lengths versus time, on a log axis.

    Uses the ``turn_radius_bl`` column when present, else ``|1 / curvature_per_m|``
    divided by the body length (a unit conversion of the kinematics' curvature). A
    straight stretch has an infinite radius: it leaves the top of the plot.
    """
    _require(kinematics, ["time_s"], "the turning-radius figure")
    column = _find_column(kinematics, TURN_RADIUS_BL_COLUMNS)
    if column is not None:
        radius_bl = np.abs(_values(kinematics, column))
        source = column
    else:
        column_m = _find_column(kinematics, TURN_RADIUS_M_COLUMNS)
        if column_m is not None:
            radius_bl = np.abs(_values(kinematics, column_m)) / body_length_m
            source = column_m
        else:
            _require(kinematics, ["curvature_per_m"], "the turning-radius figure")
            with np.errstate(divide="ignore", invalid="ignore"):
                radius_bl = 1.0 / np.abs(_values(kinematics, "curvature_per_m")) / body_length_m
            source = "1/|curvature|"
    radius_bl = np.where(np.isfinite(radius_bl) & (radius_bl > 0), radius_bl, np.nan)
    fig = _new_figure()
    ax = fig.add_subplot()
    t = _values(kinematics, "time_s")
    ax.plot(t, radius_bl, color="tab:blue", linewidth=1.2, label=f"Per frame ({source})")
    summary_value = _finite_or_none(turn_radius_bl)
    if summary_value is not None and summary_value != 0:
        ax.axhline(abs(summary_value), color="tab:red", linestyle="--", linewidth=1.2,
                   label=f"Trial: {summary_value:.3g} BL")
    else:
        ax.plot([], [], color="tab:red", linestyle="--", linewidth=1.2, label="Trial: n/a")
    if np.any(np.isfinite(radius_bl)) or summary_value:
        ax.set_yscale("log")
        _plain_log_ticks(ax.yaxis)
        finite = radius_bl[np.isfinite(radius_bl)]
        if finite.size:
            lo = max(np.nanpercentile(finite, 1) / 2, 1e-3)
            hi = min(np.nanpercentile(finite, 99) * 2, 1e4)
            if summary_value:
                lo, hi = min(lo, abs(summary_value) / 2), max(hi, abs(summary_value) * 2)
            if hi > lo:
                ax.set_ylim(lo, hi)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Turning radius [body lengths]")
    ax.set_title("Turning radius")
    ax.grid(True, which="both", alpha=0.3)
    _legend_outside(ax)
    return fig


# == figure 9: fitted versus measured positions (script figure 12) ============================
def plot_fit_vs_measured(kinematics: pd.DataFrame) -> Figure:
    """Measured positions (markers) and fitted positions (lines) in metres, equal axes."""
    keys = [k for k in KEYPOINTS if _find_column(kinematics, FIT_X_COLUMNS, k)
            and _find_column(kinematics, FIT_Y_COLUMNS, k)]
    if not keys:
        raise PointsError(f"the fit figure needs fitted positions {[t.format(k='mid') for t in FIT_X_COLUMNS]} "
                          "in the kinematics table, but none is present")
    _require(kinematics, [f"{k}_{a}_m" for k in keys for a in ("x", "y")], "the fit figure")
    fig = _new_figure(FIGSIZE_SQUARE_IN)
    ax = fig.add_subplot()
    for key in ("mid", "head", "tail"):
        if key not in keys:
            continue
        ax.plot(_values(kinematics, f"{key}_x_m"), _values(kinematics, f"{key}_y_m"), linestyle="none", marker="o",
                markersize=3, markerfacecolor="none", color=KEYPOINT_COLORS[key],
                label=f"Actual data {KEYPOINT_LABELS[key].lower()}")
        ax.plot(_values(kinematics, _find_column(kinematics, FIT_X_COLUMNS, key)),
                _values(kinematics, _find_column(kinematics, FIT_Y_COLUMNS, key)), color=KEYPOINT_COLORS[key],
                linewidth=1.5, label=f"Fitted data {KEYPOINT_LABELS[key].lower()}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (up)")
    ax.set_title("Compare fit")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best", fontsize="small", ncols=1, framealpha=0.85)
    return fig


# == figure 10: tail spectrum =================================================================
def tail_spectrum(time_s, lateral_m, *, oversample: int = 8):
    """Single-sided amplitude spectrum of a deflection signal, for display.

    Missing samples (NaN) are filled by linear interpolation, the mean is removed, a Hann
    window is applied and the amplitude is corrected by the window's coherent gain, so a
    sine of amplitude A at a frequency on the grid shows a peak of height A. The signal
    is zero-padded `oversample` times for a smooth curve.

    Parameters
    ----------
    time_s, lateral_m : array of shape (N,)
        Sample times [s] (uniform apart from missing samples) and deflection [m].

    Returns
    -------
    freq_hz, amplitude_m : ndarray of shape (M,)
    """
    t = np.asarray(time_s, float)
    y = np.asarray(lateral_m, float)
    ok = np.isfinite(t) & np.isfinite(y)
    if ok.sum() < 4:
        raise PointsError(f"the tail spectrum needs at least 4 finite deflection samples, but got {int(ok.sum())}")
    t_ok, y_ok = t[ok], y[ok]
    dt = float(np.median(np.diff(t_ok)))
    if not dt > 0:
        raise PointsError(f"the tail spectrum needs increasing times, but the median time step is {dt} s")
    n = int(round((t_ok[-1] - t_ok[0]) / dt)) + 1
    grid = t_ok[0] + dt * np.arange(n)
    y_grid = np.interp(grid, t_ok, y_ok)
    y_grid = y_grid - y_grid.mean()
    window = np.hanning(n) if n > 8 else np.ones(n)
    n_fft = int(2 ** math.ceil(math.log2(n * oversample)))
    spectrum = np.fft.rfft(y_grid * window, n=n_fft)
    amplitude = 2.0 * np.abs(spectrum) / window.sum()
    freq = np.fft.rfftfreq(n_fft, d=dt)
    return freq, amplitude


def plot_tail_spectrum(kinematics: pd.DataFrame, *, tail_beat_hz=None) -> Figure:
    """Amplitude spectrum of the tail's lateral deflection, the tail-beat peak marked.

    The marker is the trial's ``tail_beat_hz`` (from `fishtrack.kinematics.analysis`), not a
    maximum searched here.
    """
    _require(kinematics, ["time_s", "tail_lateral_m"], "the tail-spectrum figure")
    freq, amplitude = tail_spectrum(_values(kinematics, "time_s"), _values(kinematics, "tail_lateral_m"))
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(freq, amplitude, color=KEYPOINT_COLORS["tail"], linewidth=1.2, label="Tail deflection spectrum")
    f0 = _finite_or_none(tail_beat_hz)
    if f0 is not None:
        ax.axvline(f0, color="0.2", linestyle="--", linewidth=1.0)
        ax.plot([f0], [float(np.interp(f0, freq, amplitude))], marker="v", markersize=9, color="0.2",
                linestyle="none", label=f"Tail beat {f0:.3g} Hz")
        ax.set_xlim(0, min(freq[-1], max(4 * f0, 5.0)))
    else:
        ax.set_xlim(0, freq[-1])
        ax.plot([], [], linestyle="none", label="Tail-beat frequency not determined")
    ax.set_xlabel("Frequency [Hz]")
    ax.set_ylabel("Amplitude [m]")
    ax.set_title("Tail-deflection spectrum")
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


def plot_body_wave(station_bl, amplitude_bl, phase_deg, *, wavelength_bl=None) -> Figure:
    """The body wave along the body: amplitude envelope and the phase of the beat per station.

    The phases are unwrapped from the tail forwards (as `fishtrack.kinematics.body_wave`
    fits them); the dashed line has the slope of the measured wavelength,
    360 degrees per wavelength, through the phases' weighted mean.
    """
    station_bl = np.asarray(station_bl, float)
    amplitude_bl = np.asarray(amplitude_bl, float)
    phase = np.degrees(np.unwrap(np.radians(np.asarray(phase_deg, float))[::-1]))[::-1]
    fig = _new_figure()
    ax_amp = fig.add_subplot(2, 1, 1)
    ax_amp.plot(station_bl, amplitude_bl, marker="o", markersize=3, color=KEYPOINT_COLORS["tail"])
    ax_amp.set_ylabel("Amplitude [BL]")
    ax_amp.set_title("Body wave along the body")
    ax_amp.grid(True, alpha=0.4)
    ax_phase = fig.add_subplot(2, 1, 2, sharex=ax_amp)
    ax_phase.plot(station_bl, phase, marker="o", markersize=3, color="0.2", linestyle="none",
                  label="Phase of the beat")
    wl = _finite_or_none(wavelength_bl)
    if wl is not None:
        weights = amplitude_bl ** 2
        x0 = float(np.average(station_bl, weights=weights))
        y0 = float(np.average(phase, weights=weights))
        ax_phase.plot(station_bl, y0 + (station_bl - x0) * 360.0 / wl, linestyle="--", color="0.5",
                      label=f"Wavelength {wl:.3g} BL")
    ax_phase.set_xlabel("Place along the body, behind the snout [BL]")
    ax_phase.set_ylabel("Phase [deg]")
    ax_phase.grid(True, alpha=0.4)
    ax_phase.legend(loc="upper left", fontsize="small")
    return fig


# == figure 11: model versus measurement ========================================================
def _rms_text(rms_error_m, rms_error_pct) -> str | None:
    rms_m, rms_pct = _finite_or_none(rms_error_m), _finite_or_none(rms_error_pct)
    if rms_m is None:
        return None
    text = f"RMS position error {rms_m:.4g} m"
    if rms_pct is not None:
        text += f" ({rms_pct:.3g} % of distance)"
    return text


def plot_model_trajectory(kinematics: pd.DataFrame, simulated: pd.DataFrame, *, rms_error_m=None,
                          rms_error_pct=None, measured: pd.DataFrame | None = None,
                          title: str = "Predicted and measured trajectory") -> Figure:
    """Measured mid-body path against the model's (Figures 5.7-5.10, 6.6), RMS error on it.

    `measured` (columns ``x_m, y_m``), when given, is the track the comparison used
    (`ComparisonResult.measured`); otherwise the kinematics' ``mid_x_m, mid_y_m``.
    """
    if measured is not None and {"x_m", "y_m"} <= set(measured.columns):
        mx, my = _values(measured, "x_m"), _values(measured, "y_m")
    else:
        _require(kinematics, ["mid_x_m", "mid_y_m"], "the model-trajectory figure")
        mx, my = _values(kinematics, "mid_x_m"), _values(kinematics, "mid_y_m")
    for c in ("x_m", "y_m"):
        if c not in simulated.columns:
            raise PointsError(f"the model-trajectory figure needs column '{c}' in the simulation, but it is absent")
    fig = _new_figure(FIGSIZE_SQUARE_IN)
    ax = fig.add_subplot()
    ax.plot(mx, my, linestyle="none", marker="o",
            markersize=3, markerfacecolor="none", color=KEYPOINT_COLORS["mid"], label="Measured (mid body)")
    ax.plot(_values(simulated, "x_m"), _values(simulated, "y_m"), color=MODEL_COLOR, linewidth=2.0,
            label="Model")
    ax.plot(mx[np.isfinite(mx)][:1], my[np.isfinite(mx)][:1], marker="s", color="k", linestyle="none",
            label="Start")
    text = _rms_text(rms_error_m, rms_error_pct)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m] (up)")
    ax.set_title(f"{title}\n{text}" if text else title)
    ax.grid(True, alpha=0.4)
    ax.legend(loc="best")
    return fig


def plot_model_heading(kinematics: pd.DataFrame, simulated: pd.DataFrame, *, heading_rms_deg=None,
                       reference_deg=None, title: str = "Predicted and measured orientation") -> Figure:
    """Measured heading against the model's versus time (Figures 5.6, 6.7)."""
    _require(kinematics, ["time_s", "heading_rad"], "the model-orientation figure")
    for c in ("time_s", "heading_rad"):
        if c not in simulated.columns:
            raise PointsError(f"the model-orientation figure needs column '{c}' in the simulation, but it is absent")
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(_values(kinematics, "time_s"), np.degrees(_values(kinematics, "heading_rad")), linestyle="none",
            marker=".", markersize=4, color="tab:blue", label="Measured")
    ax.plot(_values(simulated, "time_s"), np.degrees(_values(simulated, "heading_rad")), color=MODEL_COLOR,
            linewidth=2.0, label="Model")
    ref = _finite_or_none(reference_deg)
    if ref is not None:
        ax.axhline(ref, color=REFERENCE_COLOR, linestyle="--", linewidth=1.2, label=f"Reference {ref:.3g} deg")
    rms = _finite_or_none(heading_rms_deg)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Heading [deg] (CCW from +x)")
    ax.set_title(f"{title}\nRMS heading error {rms:.3g} deg" if rms is not None else title)
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


def plot_model_position(kinematics: pd.DataFrame, simulated: pd.DataFrame, *,
                        measured: pd.DataFrame | None = None) -> Figure:
    """Measured and predicted x and y of the centre of mass versus time (Figure 5.5).

    Two stacked axes, x on top, y below. `measured` (``time_s, x_m, y_m``) as in
    `plot_model_trajectory`.
    """
    if measured is not None and {"time_s", "x_m", "y_m"} <= set(measured.columns):
        t, mx, my = _values(measured, "time_s"), _values(measured, "x_m"), _values(measured, "y_m")
    else:
        _require(kinematics, ["time_s", "mid_x_m", "mid_y_m"], "the model-position figure")
        t, mx, my = (_values(kinematics, c) for c in ("time_s", "mid_x_m", "mid_y_m"))
    for c in ("time_s", "x_m", "y_m"):
        if c not in simulated.columns:
            raise PointsError(f"the model-position figure needs column '{c}' in the simulation, but it is absent")
    fig = _new_figure((6.4, 5.2))
    ax_x, ax_y = fig.subplots(2, 1, sharex=True)
    for ax, measured_values, column, label in ((ax_x, mx, "x_m", "x [m]"), (ax_y, my, "y_m", "y [m] (up)")):
        ax.plot(t, measured_values, linestyle="none", marker=".", markersize=4, color=KEYPOINT_COLORS["mid"],
                label="Measured (mid body)", zorder=3)
        ax.plot(_values(simulated, "time_s"), _values(simulated, column), color=MODEL_COLOR, linewidth=2.0,
                label="Model")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.4)
    ax_y.set_xlabel("Time [s]")
    ax_x.set_title("Predicted and measured position")
    _legend_outside(ax_y)
    return fig


def plot_model_error(measured: pd.DataFrame, *, rms_error_m=None, rms_error_pct=None) -> Figure:
    """Position error of the model versus time (``measured.error_m`` of the comparison)."""
    for c in ("time_s", "error_m"):
        if c not in measured.columns:
            raise PointsError(f"the model-error figure needs column '{c}' in the comparison's measured table, "
                              "but it is absent")
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(_values(measured, "time_s"), _values(measured, "error_m"), color=MODEL_COLOR, linewidth=1.5,
            label="|measured - model|")
    rms = _finite_or_none(rms_error_m)
    if rms is not None:
        ax.axhline(rms, color="0.3", linestyle="--", linewidth=1.0, label=f"RMS {rms:.4g} m")
    text = _rms_text(rms_error_m, rms_error_pct)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Position error [m]")
    ax.set_title(f"Model position error\n{text}" if text else "Model position error")
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


# == figure 12: closed-loop heading ===============================================================
def plot_heading_reference(time_s, heading_rad, *, reference_rad, simulated: pd.DataFrame | None = None) -> Figure:
    """Closed-loop heading versus time against the reference heading (Figures 6.2, 6.4).

    Parameters
    ----------
    time_s, heading_rad : array of shape (N,)
        Measured heading [rad].
    reference_rad : float or array of shape (N,)
        The reference (desired) heading [rad].
    simulated : DataFrame, optional
        A closed-loop simulation (SIM columns) to draw as well.
    """
    t = np.asarray(time_s, float)
    ref = np.broadcast_to(np.asarray(reference_rad, float), t.shape)
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.plot(t, np.degrees(np.asarray(heading_rad, float)), color="tab:green", linewidth=1.5, label="Measured")
    if simulated is not None and {"time_s", "heading_rad"} <= set(simulated.columns):
        ax.plot(_values(simulated, "time_s"), np.degrees(_values(simulated, "heading_rad")), color=MODEL_COLOR,
                linewidth=1.5, label="Model (closed loop)")
    ax.plot(t, np.degrees(ref), color="tab:red", linestyle="--", linewidth=1.5, label="Reference")
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Heading [deg] (CCW from +x)")
    ax.set_title("Closed-loop heading")
    ax.grid(True, alpha=0.4)
    _legend_outside(ax)
    return fig


# == multi-trial summary ============================================================================
def _trial_linestyle(index: int) -> str:
    """Line styles cycle with the colours, so trials that follow the same path stay distinguishable."""
    return ("-", "--", "-.", ":")[index % 4]


def _trial_columns(trials, *columns):
    """(name, the `columns`' values, the first row where all are finite) of each trial that
    has the columns and such a row."""
    for name, kinematics in trials:
        if kinematics is None or not set(columns) <= set(kinematics.columns):
            continue
        values = [_values(kinematics, column) for column in columns]
        ok = np.logical_and.reduce([np.isfinite(v) for v in values])
        if ok.any():
            yield name, values, int(np.flatnonzero(ok)[0])


def plot_trial_trajectories(trials, *, from_origin: bool = True) -> Figure:
    """Mid-body trajectories of several trials on one figure.

    Parameters
    ----------
    trials : sequence of (name, DataFrame)
        Each table has ``mid_x_m`` and ``mid_y_m``.
    from_origin : bool
        Shift each path so that its first finite point is at (0, 0), so paths from
        different parts of the tank can be compared.
    """
    fig = _new_figure(FIGSIZE_SQUARE_IN)
    ax = fig.add_subplot()
    n_drawn = 0
    for name, (x, y), first in _trial_columns(trials, "mid_x_m", "mid_y_m"):
        if from_origin:
            x, y = x - x[first], y - y[first]
        line, = ax.plot(x, y, linewidth=1.8, label=str(name), linestyle=_trial_linestyle(n_drawn))
        ax.plot([x[first]], [y[first]], marker="o", color=line.get_color(), linestyle="none")
        n_drawn += 1
    if n_drawn == 0:
        ax.text(0.5, 0.5, "no trajectories", transform=ax.transAxes, ha="center", va="center")
    ax.set_aspect("equal", adjustable="datalim")
    suffix = " (from start)" if from_origin else ""
    ax.set_xlabel(f"x [m]{suffix}")
    ax.set_ylabel(f"y [m] (up){suffix}")
    ax.set_title("Mid-body trajectories")
    ax.grid(True, alpha=0.4)
    if n_drawn:
        ax.legend(loc="best", fontsize="small")
    return fig


def plot_trial_headings(trials, *, from_start: bool = True) -> Figure:
    """Headings of several trials versus time on one figure (as the thesis's Figure 6.5).

    Parameters
    ----------
    trials : sequence of (name, DataFrame)
        Each table has ``time_s`` and ``heading_rad``.
    from_start : bool
        Subtract each trial's first finite heading, so turns of different trials compare.
    """
    fig = _new_figure()
    ax = fig.add_subplot()
    n_drawn = 0
    for name, (t, heading), first in _trial_columns(trials, "time_s", "heading_rad"):
        heading = np.degrees(heading)
        if from_start:
            heading = heading - heading[first]
        ax.plot(t, heading, linewidth=1.5, label=str(name), linestyle=_trial_linestyle(n_drawn))
        n_drawn += 1
    if n_drawn == 0:
        ax.text(0.5, 0.5, "no headings", transform=ax.transAxes, ha="center", va="center")
    ax.set_xlabel("Time [s]")
    ax.set_ylabel("Heading change [deg] (+ = left)" if from_start else "Heading [deg] (CCW from +x)")
    ax.set_title("Headings")
    ax.grid(True, alpha=0.4)
    if n_drawn:
        _legend_outside(ax)
    return fig
