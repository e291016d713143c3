"""HTML + PNG reports: one per trial (``DIR/report.html``) and one across trials.

The per-trial report has a header (video, calibration, points, version, the full
configuration), a results table with every key of ``summary.json`` and its unit, the
figures of `fishtrack.report.plots` (PNG at 300 dpi under ``DIR/figures/``, with a caption
each) and links to the trial's data files. ``self_contained=True`` inlines the figures
as base64 ``data:`` URIs so the one HTML file can be mailed.

The multi-trial summary has one row per trial with the quantities of the thesis's
Tables 5.1 and 5.2 (bias, H1, H2, RMS error in metres and percent) plus tail-beat
frequency, speed and turning radius, the trials' trajectories overlaid on one figure,
a CSV of the table beside the HTML, and the list of trials that failed.

Nothing here computes physics; every number shown comes from ``summary.json``,
``kinematics.csv`` or the model comparison.
"""
from __future__ import annotations

import base64
import dataclasses
import datetime as _dt
import html
import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import fishtrack
from fishtrack.errors import FishtrackError, OptionError, PointsError, UsageError
from fishtrack.io.figures import save_figure
from fishtrack.io.tables import write_csv, write_text
from fishtrack.io.trials import expand_trial_dirs, present_data_files, read_batch_failures, read_trial_dir
from fishtrack.report import overlay as overlay_mod
from fishtrack.report import plots as plotting
from fishtrack.schema import CI95_KEYS, KEYPOINTS, LOW_QUALITY, MODEL_SUMMARY_KEYS, POINT_COORD_COLUMNS, SUMMARY_KEYS
from fishtrack.video.sampling import spread_items

# == units and descriptions of summary keys ==============================================
#: Units by key suffix, longest first (see the conventions in the README).
_UNIT_SUFFIXES = (
    ("_deg_per_s", "deg/s"), ("_rad_per_s", "rad/s"), ("_bl_per_s", "BL/s"), ("_m_per_s2", "m/s²"),
    ("_m_per_s", "m/s"), ("_per_m", "1/m"), ("_hz", "Hz"), ("_deg", "deg"), ("_rad", "rad"),
    ("_pct", "%"), ("_bl", "BL"), ("_px", "px"), ("_m", "m"), ("_s", "s"), ("_n", "N"),
    ("_kg", "kg"), ("_r2", "(0 to 1)"),
)
_UNITS_EXACT = {
    "px_per_m": "px/m", "fps": "frames/s", "n_frames": "frames", "n_frames_missing": "frames",
    "bias": "(dimensionless, -1.4 to 1.4)", "model_bias": "(dimensionless)", "pixel_aspect": "(width/height)",
    "px_per_m_spread": "(relative)", "version": "", "method": "",
}
DESCRIPTIONS = {
    "px_per_m": "Calibration: pixels per metre",
    "fps": "Frame rate",
    "n_frames": "Frames analysed",
    "n_frames_missing": "Frames without points",
    "body_length_m": "Body length used for BL units",
    "tail_beat_hz": "Tail-beat frequency",
    "tail_amplitude_m": "Tail lateral amplitude",
    "tail_h1_m": "Tail deflection H1 (Table 5.1)",
    "tail_h2_m": "Tail deflection H2 (Table 5.1)",
    "head_amplitude_m": "Head lateral amplitude",
    "head_tail_phase_deg": "Phase of the tail relative to the head",
    "distance_m": "Distance along the trajectory",
    "mean_speed_m_per_s": "Mean speed",
    "mean_speed_bl_per_s": "Mean speed in body lengths",
    "turn_radius_m": "Turning radius",
    "turn_radius_bl": "Turning radius in body lengths",
    "mean_turn_rate_deg_per_s": "Mean turn rate (+ = left)",
    "model_rms_error_m": "Model RMS position error (Table 5.2)",
    "model_rms_error_pct": "Model RMS error / distance (Table 5.2)",
    "model_heading_rms_deg": "Model RMS heading error",
    "thrust_n": "Model thrust",
    "model_thrust_n": "Model mean forward thrust",
    "model_bias": "Swimming bias B given to the model",
    "model_h1_m": "H1 given to the model",
    "model_h2_m": "H2 given to the model",
    "tail_beat_r2": "R² of the sinusoid fit at the tail-beat frequency",
    "frame_step": "Frame step between analysed frames",
    "n_frames_bridged": "Missing frames filled by interpolation",
    "n_frames_analysed": "Frames in the analysed stretch",
    "first_frame_analysed": "First frame of the analysed stretch",
    "last_frame_analysed": "Last frame of the analysed stretch",
    "duration_s": "Duration of the analysed stretch",
    "smoothing_used": "Trajectory smoothing used",
    "butter_cutoff_hz": "Butterworth filter cut-off",
    "lateral_method": "Reference of the lateral deflection",
    "n_tail_peaks": "Tail-beat peaks found",
    "mid_amplitude_m": "Mid-body lateral amplitude",
    "tail_amplitude_bl": "Tail lateral amplitude in body lengths",
    "turn_radius_curvature_m": "Turning radius from the mean curvature",
    "turn_radius_curvature_bl": "Turning radius from the mean curvature, in BL",
    "mean_curvature_per_m": "Mean path curvature (+ = left)",
    "path_turn_deg": "Turn of the path direction",
    "heading_change_deg": "Heading change over the trial",
    "turn_centre_x_m": "Centre of the fitted turning circle, x",
    "turn_centre_y_m": "Centre of the fitted turning circle, y",
    "max_speed_m_per_s": "Maximum speed",
    "path_figures": "Whether the path's turning figures mean anything",
    "flow_speed_m_per_s": "Speed of the water (flow tank; 0: still water)",
    "flow_direction_deg": "Where the water goes (CCW from +x)",
    "swimming_speed_m_per_s": "Mean speed through the water",
    "swimming_speed_bl_per_s": "Mean speed through the water in body lengths",
    "strouhal_number": "Strouhal number f A / U (A peak to peak)",
    "body_wave": "Whether the body wave was measured (from the tracked midline), or why not",
    "body_wave_speed_m_per_s": "Speed of the body wave, backwards along the body",
    "body_wave_speed_bl_per_s": "Speed of the body wave in body lengths",
    "body_wavelength_m": "Wavelength of the body wave",
    "body_wavelength_bl": "Wavelength of the body wave in body lengths",
    "body_wave_phase_r2": "R² of the straight line through the phases along the body",
    "slip_ratio": "Slip ratio: swimming speed / body-wave speed",
    "midline_length_bl": "Tracked midline's length (far from 1: the body length given is not the fish's)",
    "body_wave_station_bl": "Midline stations: arc length behind the snout",
    "body_wave_amplitude_bl": "Lateral amplitude at each station (envelope)",
    "body_wave_phase_deg": "Phase of the beat at each station",
    "model_frame": "Frame of the model comparison (water: in a flow)",
    "model_final_error_m": "Model position error at the last frame",
    "model_distance_m": "Distance the RMS percentage refers to",
    "model_input": "Model input: bias or H1/H2",
    "model_thrust_at_rest_n": "Model thrust at rest",
    "model_n_samples": "Samples compared with the model",
    "model_initial_velocity": "Model initial velocity",
    "trial_name": "Trial name",
    "px_per_m_spread": "Relative spread of the per-frame calibration",
    "legacy_turnRad": "The 2007 script's turnRad (body lengths)",
    "legacy_totalDist_m": "The 2007 script's totalDist",
    "fishtrack_version": "fishtrack version",
    "n_frames_used": "Frames the calibration used",
}


def unit_of(key: str) -> str:
    """The unit of a summary key, from fishtrack's naming convention ('' if none)."""
    leaf = key.rsplit(".", 1)[-1]
    if leaf in _UNITS_EXACT:
        return _UNITS_EXACT[leaf]
    if leaf.startswith("n_"):
        return "frames" if "frames" in leaf else "count"
    if leaf.startswith(("first_frame", "last_frame")):
        return "frame index"
    if leaf.endswith("_frame") or leaf.startswith("frame_") or "_frame_" in leaf:
        return "frames"
    for suffix, unit in _UNIT_SUFFIXES:
        if leaf.endswith(suffix):
            return unit
    return ""


def format_value(value) -> str:
    """A summary value as shown in the tables: floats to 6 significant digits."""
    if value is None:
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return f"{value:.6g}" if math.isfinite(value) else "n/a"
    if isinstance(value, (list, tuple, dict)):
        text = json.dumps(value, default=str)
        return text if len(text) <= 160 else text[:157] + "..."
    return str(value)


def flatten_summary(summary: dict, *, skip=("config",)) -> list[tuple[str, object]]:
    """``(dotted_key, value)`` for every key of `summary`; nested dicts are flattened."""
    rows = []

    def walk(prefix, obj):
        for key, value in obj.items():
            name = f"{prefix}{key}"
            if isinstance(value, dict) and value:
                walk(name + ".", value)
            else:
                rows.append((name, value))

    for key, value in summary.items():
        if key in skip:
            continue
        if isinstance(value, dict) and value:
            walk(f"{key}.", value)
        else:
            rows.append((key, value))
    return rows


# == helpers ============================================================================
def _esc(text) -> str:
    return html.escape(str(text), quote=True)


def _num(value) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _lookup(mapping: dict | None, names, *, nested=("model", "comparison", "calibration", "config")):
    """First of `names` found in `mapping` or one of its `nested` dicts."""
    if not mapping:
        return None
    for name in names:
        if name in mapping and not isinstance(mapping[name], dict):
            return mapping[name]
    for sub in nested:
        inner = mapping.get(sub)
        if isinstance(inner, dict):
            found = _lookup(inner, names, nested=())
            if found is not None:
                return found
    return None


def _as_dict(obj) -> dict:
    if obj is None:
        return {}
    if isinstance(obj, dict):
        return dict(obj)
    if dataclasses.is_dataclass(obj):
        return dataclasses.asdict(obj)
    if hasattr(obj, "to_dict"):
        return dict(obj.to_dict())
    return {k: getattr(obj, k) for k in dir(obj) if not k.startswith("_") and not callable(getattr(obj, k))}


def trial_name(*, config: dict | None = None, summary: dict | None = None, video_path=None, out_dir=None) -> str:
    """The trial's name: ``trial_name`` from the config or summary, else the video's stem, else the folder."""
    name = _lookup(config, ["trial_name", "trial"]) or _lookup(summary, ["trial_name", "trial"])
    if name:
        return str(name)
    if video_path:
        return Path(str(video_path)).stem
    if out_dir is not None:
        return Path(out_dir).resolve().name
    return "trial"


def trial_title(name: str, tail_beat_hz) -> str:
    """The lateral-deflection figure's title, as the script's 'Clear Bass F 5.0 Hz'."""
    f = _num(tail_beat_hz)
    return f"{name} {f:.1f} Hz" if f is not None else name


@dataclass
class FigureEntry:
    """One figure of a report: the figure (or why it is absent) and its caption."""

    number: int
    slug: str
    title: str
    caption: str
    figure: object | None = None
    note: str | None = None
    src: str | None = None
    width_px: int = 0
    height_px: int = 0
    sub: str = ""  # 'a', 'b', ... for the parts of figure 11

    @property
    def label(self) -> str:
        return f"{self.number}{self.sub}"

    @property
    def png_name(self) -> str:
        """The figure's file name, e.g. ``fig11a_model_trajectory.png``."""
        return f"fig{self.number:02d}{self.sub}_{self.slug}.png"


def _try(entry: FigureEntry, build) -> FigureEntry:
    try:
        entry.figure = build()
    except PointsError as exc:
        entry.note = f"Not drawn: {exc}."
    return entry


# == background image of figure 1 =========================================================
def _read_frames(video_path, picks, consume):
    """``(consume(the images of frames `picks`, in order), None)``, or ``(None, why not)``
    when there are no frames or the video cannot be read (warnings silenced: the report
    draws what it can)."""
    from fishtrack.video.reader import open_video

    if not picks:
        return None, "no frames"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with open_video(video_path) as video:
                return consume(frame for _, frame in video.iter_frames(picks)), None
    except (FishtrackError, OSError, ValueError, TypeError) as exc:
        return None, f"the video could not be read ({exc})"


def _composite_background(video_path, frames, *, n_frames: int = 6):
    """Up to `n_frames` frames spread over `frames`, composited into one image.

    Each pixel comes from the frame where it differs most from the per-pixel median, so
    the fish shows at each sampled position (as the thesis's Figure 5.2, right), drawn
    halfway to the background so the tracks over it stay visible. Returns
    ``(image, label)`` or ``(None, reason)``.
    """
    picks = spread_items((int(f) for f in frames), n_frames)
    images, failure = _read_frames(video_path, picks, list)
    if failure:
        return None, failure
    if not images:
        return None, "the video could not be read"
    stack = np.stack(images).astype(np.int16)
    if len(images) >= 3:
        median = np.median(stack, axis=0)
        deviation = np.abs(stack - median).sum(axis=-1) if stack.ndim == 4 else np.abs(stack - median)
        choice = np.argmax(deviation, axis=0)
        image = np.take_along_axis(stack, choice[None, ..., None] if stack.ndim == 4 else choice[None], axis=0)[0]
        # fish as ghosts (halfway to the background), so the tracks drawn over them stand out
        image = median + 0.55 * (image - median)
    else:
        image = stack[0]
    label = (f"frame {picks[0]}" if len(picks) == 1 else
             f"frames {', '.join(str(p) for p in picks)} composited")
    return np.clip(np.round(image), 0, 255).astype(np.uint8), label


def _trajectory_map_background(video_path, frames, *, max_frames: int = 60, sigma: float = 2.0):
    """The 2007 script's LoG trajectory map (`fishtrack.legacy.edges.trajectory_map`) over up to
    `max_frames` frames spread over `frames`, saturated at 1 as MATLAB's ``imshow(K)``
    shows it. Returns ``(image, label)`` or ``(None, reason)``."""
    from fishtrack.legacy import edges
    from fishtrack.video.reader import rgb_to_gray

    picks = spread_items((int(f) for f in frames), max_frames)
    total, failure = _read_frames(video_path, picks, lambda images: edges.trajectory_map(
        edges.log_edges(rgb_to_gray(image), sigma=sigma)[0] for image in images))
    if failure:
        return None, failure
    if total is None:
        return None, "the video could not be read"
    return np.minimum(total, 1.0), f"the LoG trajectory map of {len(picks)} frames ({picks[0]} to {picks[-1]})"


#: Backgrounds of figure 1.
BACKGROUNDS = ("frames", "trajectory-map", "none")


def _fits_in_pixels(points: pd.DataFrame, kinematics: pd.DataFrame) -> dict:
    """Fitted world positions mapped to pixels by the affine map that takes the measured
    world positions to the measured pixel positions (a display transform, fitted per axis
    by least squares, so it holds whatever origin or pixel aspect the calibration used)."""
    if "frame" not in points.columns or "frame" not in kinematics.columns:
        return {}
    merged = pd.merge(points, kinematics, on="frame", how="inner", suffixes=("", "_kin"))
    fits = {}
    for key in KEYPOINTS:
        fx = plotting._find_column(kinematics, plotting.FIT_X_COLUMNS, key)
        fy = plotting._find_column(kinematics, plotting.FIT_Y_COLUMNS, key)
        if not fx or not fy or f"{key}_x_m" not in merged.columns:
            continue
        mapped = []
        for axis, fit_col in (("x", fx), ("y", fy)):
            world = pd.to_numeric(merged[f"{key}_{axis}_m"], errors="coerce").to_numpy(float)
            pixel = pd.to_numeric(merged[f"{key}_{axis}_px"], errors="coerce").to_numpy(float)
            ok = np.isfinite(world) & np.isfinite(pixel)
            if ok.sum() < 2 or np.ptp(world[ok]) == 0:
                break
            slope, intercept = np.polyfit(world[ok], pixel[ok], 1)
            mapped.append(slope * pd.to_numeric(kinematics[fit_col], errors="coerce").to_numpy(float) + intercept)
        if len(mapped) == 2:
            fits[key] = (mapped[0], mapped[1])
    return fits


# == per-trial figures ======================================================================
def _plot_tracks(points, **kwargs):
    if points is None:
        raise PointsError("there is no points table")
    return plotting.plot_tracks_px(points, **kwargs)


def _tracks_figure(points, kinematics, *, video_info, video_path, background: str) -> FigureEntry:
    """Figure 1: the tracked points (and their fitted curves) over the video or blank axes."""
    background_image, bg_label = (None, "no video")
    if video_path is not None and points is not None and "frame" in points.columns and background != "none":
        make = _composite_background if background == "frames" else _trajectory_map_background
        background_image, bg_label = make(video_path, points["frame"].to_numpy())
    size = None
    vi = _as_dict(video_info)
    if vi.get("width") and vi.get("height"):
        size = (int(vi["width"]), int(vi["height"]))
    fits_px = _fits_in_pixels(points, kinematics) if points is not None else {}
    if background == "none" and video_path is not None:
        bg_label = "background not requested"
    over = bg_label if background_image is not None else f"blank axes ({bg_label})"
    return _try(FigureEntry(
        1, "tracks", "Tracks in the image",
        f"Head (blue), mid-body (green) and tail (red) points of every analysed frame over {over}, "
        f"in pixels (y down){', with their fitted curves' if fits_px else ''}."),
        lambda: _plot_tracks(points, background=background_image,
                             background_label=bg_label if background_image is not None else None,
                             fits_px=fits_px, image_size_px=size))


#: Summary keys of the path's turning, left out of the report when ``path_figures`` is not "meaningful".
PATH_FIGURE_KEYS = ("turn_radius_m", "turn_radius_bl", "mean_turn_rate_deg_per_s", "turn_radius_curvature_m",
                    "turn_radius_curvature_bl", "mean_curvature_per_m", "path_turn_deg", "heading_change_deg",
                    "turn_centre_x_m", "turn_centre_y_m")


def path_figures_meaningful(summary: dict) -> bool:
    """Whether the trial's path figures mean anything (an older summary without the key: yes)."""
    verdict = summary.get("path_figures", "meaningful")
    return not isinstance(verdict, str) or verdict == "meaningful"


def _path_figures_note(summary: dict) -> str:
    """One line saying that the path figures are left out, and why; '' when they are shown."""
    if path_figures_meaningful(summary):
        return ""
    why = str(summary["path_figures"]).removeprefix("not meaningful").lstrip(": ")
    return (f"<p class=\"meta\" id=\"path-figures\">Path figures not meaningful ({_esc(why)}): turning radius, "
            "curvature, heading change and turn rate are left out.</p>\n")


def _kinematics_figures(kinematics, summary: dict, *, name, body_length_m: float) -> list[FigureEntry]:
    """Figures 2-10: lateral deflection, distance, speed, acceleration, heading, turn rate,
    turning radius, fit versus measurement and the tail-deflection spectrum."""
    title = trial_title(name, summary.get("tail_beat_hz"))
    entries = [_try(FigureEntry(
        2, "lateral", "Lateral deflection",
        "Lateral deflection of head, tail and mid body from the swimming path versus time "
        "(positive to the fish's left; the 2007 script's figure 5)."),
        lambda: plotting.plot_lateral(kinematics, title=title))]
    entries.append(_try(FigureEntry(
        3, "distance", "Distance", "Distance travelled along the trajectory by head, mid body and tail"
        + (f"; the trial's distance is {format_value(summary.get('distance_m'))} m."
           if _num(summary.get("distance_m")) is not None else ".")),
        lambda: plotting.plot_distance(kinematics)))
    entries.append(_try(FigureEntry(
        4, "speed", "Speed", "Speed along the trajectory versus time"
        + (f"; mean {format_value(summary.get('mean_speed_m_per_s'))} m/s "
           f"({format_value(summary.get('mean_speed_bl_per_s'))} BL/s)."
           if _num(summary.get("mean_speed_m_per_s")) is not None else ".")),
        lambda: plotting.plot_speed(kinematics)))
    entries.append(_try(FigureEntry(
        5, "acceleration", "Acceleration", "Acceleration along the trajectory versus time."),
        lambda: plotting.plot_acceleration(kinematics)))
    entries.append(_try(FigureEntry(
        6, "heading", "Heading", "Heading (counter-clockwise from +x) versus time, measured and fitted."),
        lambda: plotting.plot_heading(kinematics)))
    entries.append(_try(FigureEntry(
        7, "turn_rate", "Turn rate", "Turn rate versus time (positive = left turn); dashed: the trial's mean."),
        lambda: plotting.plot_turn_rate(kinematics,
                                        mean_turn_rate_deg_per_s=summary.get("mean_turn_rate_deg_per_s"))))
    if path_figures_meaningful(summary):  # else its curvature is all NaN
        entries.append(_try(FigureEntry(
            8, "turn_radius", "Turning radius",
            f"Turning radius in body lengths (1 BL = {body_length_m:g} m) versus time, log scale; "
            "dashed: the trial's turning radius."),
            lambda: plotting.plot_turn_radius(kinematics, body_length_m=body_length_m,
                                              turn_radius_bl=summary.get("turn_radius_bl"))))
    entries.append(_try(FigureEntry(
        9, "fit", "Fitted versus measured positions",
        "Measured positions (circles) and fitted positions (lines) of head, mid body and tail, in metres "
        "(the 2007 script's figure 12)."),
        lambda: plotting.plot_fit_vs_measured(kinematics)))
    f0 = _num(summary.get("tail_beat_hz"))
    entries.append(_try(FigureEntry(
        10, "spectrum", "Tail-deflection spectrum",
        "Amplitude spectrum of the tail's lateral deflection (Hann window, gaps interpolated); "
        + (f"the marker is the trial's tail-beat frequency, {f0:.3g} Hz." if f0 is not None
           else "the tail-beat frequency could not be determined.")),
        lambda: plotting.plot_tail_spectrum(kinematics, tail_beat_hz=summary.get("tail_beat_hz"))))
    if summary.get("body_wave") == "measured":
        entries.append(_try(FigureEntry(
            10, "body_wave", "Body wave",
            "Lateral amplitude (top) and phase of the beat (bottom) at each station of the tracked midline; "
            f"the wave runs backwards at {format_value(summary.get('body_wave_speed_m_per_s'))} m/s with a "
            f"wavelength of {format_value(summary.get('body_wavelength_bl'))} BL.", sub="b"),
            lambda: plotting.plot_body_wave(summary["body_wave_station_bl"], summary["body_wave_amplitude_bl"],
                                            summary["body_wave_phase_deg"],
                                            wavelength_bl=summary.get("body_wavelength_bl"))))
    return entries


def _model_figures(kinematics, summary: dict, comp_summary: dict, simulated, measured, *,
                   reference_deg: float | None) -> list[FigureEntry]:
    """Figure 11 a-d: the model's trajectory, heading, position and position error against
    the measurement, or a note that no comparison ran."""
    if simulated is None:
        return [FigureEntry(11, "model", "Model", "", note="No model comparison ran for this trial "
                            "(it needs the tail bias B, or the tail's peak deflections h1 and h2).")]
    rms_m = comp_summary.get("model_rms_error_m", summary.get("model_rms_error_m"))
    rms_pct = comp_summary.get("model_rms_error_pct", summary.get("model_rms_error_pct"))
    bias = _lookup(comp_summary, ["model_bias", "bias"])
    bias_text = f" (bias B = {format_value(bias)})" if bias is not None else ""
    entries = [_try(FigureEntry(
        11, "model_trajectory", "Model: trajectory", sub="a", caption=
        f"Measured mid-body trajectory and the model's prediction{bias_text} (as the thesis's Figures "
        "5.7-5.10 and 6.6); the RMS position error is on the figure."),
        lambda: plotting.plot_model_trajectory(kinematics, simulated, rms_error_m=rms_m, rms_error_pct=rms_pct,
                                               measured=measured))]
    entries.append(_try(FigureEntry(
        11, "model_heading", "Model: orientation", sub="b", caption=
        f"Measured heading and the model's prediction{bias_text} versus time (as the thesis's Figures 5.6 and "
        "6.7)."),
        lambda: plotting.plot_model_heading(kinematics, simulated,
                                            heading_rms_deg=comp_summary.get("model_heading_rms_deg"),
                                            reference_deg=reference_deg)))
    entries.append(_try(FigureEntry(
        11, "model_position", "Model: position versus time", sub="c", caption=
        f"Measured and predicted x and y of the centre of mass (mid body) versus time{bias_text} (as the "
        "thesis's Figure 5.5)."),
        lambda: plotting.plot_model_position(kinematics, simulated, measured=measured)))
    if measured is not None and "error_m" in getattr(measured, "columns", ()):
        entries.append(_try(FigureEntry(
            11, "model_error", "Model: position error", sub="d", caption=
            "Distance between the measured and the predicted mid-body position versus time; dashed: its RMS "
            "(the thesis's Table 5.2)."),
            lambda: plotting.plot_model_error(measured, rms_error_m=rms_m, rms_error_pct=rms_pct)))
    return entries


def _closed_loop_figures(kinematics, *, reference_deg: float | None, simulated) -> list[FigureEntry]:
    """Figure 12 (when there is a reference heading): the heading against the closed loop's reference."""
    ref_rad = None
    if "heading_ref_rad" in kinematics.columns:
        ref_rad = pd.to_numeric(kinematics["heading_ref_rad"], errors="coerce").to_numpy(float)
    elif reference_deg is not None:
        ref_rad = math.radians(reference_deg)
    if ref_rad is None or "heading_rad" not in kinematics.columns:
        return []
    return [_try(FigureEntry(
        12, "closed_loop", "Closed-loop heading",
        "Measured heading versus time against the reference heading of the closed-loop controller "
        "(as the thesis's Figures 6.2 and 6.4)."),
        lambda: plotting.plot_heading_reference(kinematics["time_s"].to_numpy(float),
                                                kinematics["heading_rad"].to_numpy(float),
                                                reference_rad=ref_rad, simulated=simulated))]


def build_trial_figures(*, points, kinematics, summary, video_info=None, video_path=None, comparison=None,
                        name="trial", config=None, background: str = "frames") -> list[FigureEntry]:
    """Every figure of the per-trial report (or a note why it is absent). No file output.

    `background` is what figure 1 draws under the tracks when `video_path` is given:
    ``'frames'`` (six frames composited), ``'trajectory-map'`` (the 2007 script's LoG
    trajectory map) or ``'none'``.
    """
    if background not in BACKGROUNDS:
        raise UsageError(f"Invalid background '{background}'. Must be one of: {', '.join(BACKGROUNDS)}")
    summary = summary or {}
    config = config or {}
    body_length_m = _num(summary.get("body_length_m")) or _num(_lookup(config, ["body_length_m"])) or 0.254
    entries = [_tracks_figure(points, kinematics, video_info=video_info, video_path=video_path,
                              background=background)]
    entries += _kinematics_figures(kinematics, summary, name=name, body_length_m=body_length_m)
    # 11. model versus measurement
    comp_summary = dict(getattr(comparison, "summary", None) or {}) if comparison is not None else {}
    simulated = getattr(comparison, "simulated", None) if comparison is not None else None
    measured = getattr(comparison, "measured", None) if comparison is not None else None
    reference_deg = (_num(_lookup(comp_summary, ["heading_ref_deg"])) if comp_summary else None)
    if reference_deg is None:
        reference_deg = _num(_lookup(config, ["heading_ref_deg"]))
    entries += _model_figures(kinematics, summary, comp_summary, simulated, measured, reference_deg=reference_deg)
    # 12. closed-loop heading against its reference
    entries += _closed_loop_figures(kinematics, reference_deg=reference_deg, simulated=simulated)
    return entries


# == HTML ====================================================================================
_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', Roboto, sans-serif; margin: 0 auto; max-width: 1400px;
       padding: 1rem 2rem 3rem; color: #1b1b1b; line-height: 1.4; }
h1 { margin-bottom: 0.2rem; } h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2rem; margin-top: 2rem; }
.meta { color: #555; margin-top: 0; }
table { border-collapse: collapse; margin: 0.5rem 0; font-size: 0.9rem; }
th, td { border: 1px solid #d0d0d0; padding: 0.25rem 0.6rem; text-align: left; vertical-align: top; }
th { background: #f0f3f6; }
td.value { font-family: ui-monospace, 'DejaVu Sans Mono', monospace; }
td.num { text-align: right; white-space: nowrap; }
td.text { max-width: 22rem; overflow-wrap: anywhere; }
.cols2 { display: grid; grid-template-columns: repeat(auto-fit, minmax(560px, 1fr)); gap: 0 1.5rem; \
align-items: start; }
.top { display: grid; grid-template-columns: minmax(380px, 5fr) minmax(560px, 7fr); gap: 0 2rem; align-items: start; }
@media (max-width: 1000px) { .top { grid-template-columns: 1fr; } }
table.results { width: 100%; }
table.header th { width: 9rem; }
.figures { display: grid; grid-template-columns: repeat(auto-fill, minmax(520px, 1fr)); gap: 1.2rem; }
figure { margin: 0; border: 1px solid #e2e2e2; border-radius: 6px; padding: 0.6rem; background: #fff; }
figure img { width: 100%; height: auto; display: block; }
figcaption { font-size: 0.9rem; color: #333; margin-top: 0.4rem; }
.note { color: #8a5300; background: #fff7e6; border: 1px solid #f0d9a8; border-radius: 6px; padding: 0.5rem; }
pre { background: #f6f8fa; padding: 0.8rem; overflow-x: auto; font-size: 0.85rem; border-radius: 6px; }
.failed td { color: #a00; }
"""


def _page(title: str, body: str) -> str:
    return (f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{_esc(title)}</title>\n<link rel=\"icon\" href=\"data:,\">\n<style>{_CSS}</style>\n</head>\n"
            f"<body>\n{body}\n</body>\n</html>\n")


def _header_rows(rows) -> str:
    return "<table class=\"header\">\n" + "\n".join(
        f"<tr><th>{_esc(k)}</th><td>{v}</td></tr>" for k, v in rows) + "\n</table>"


#: Results shown first: the contract's keys, then the model comparison's main ones.
MAIN_RESULT_KEYS = (*SUMMARY_KEYS, *MODEL_SUMMARY_KEYS, "model_heading_rms_deg", "model_bias", "model_h1_m",
                    "model_h2_m", "model_thrust_n")


def format_interval(interval, reason: str = "") -> str:
    """A ``<key>_ci95`` pair as shown beside its value ('' for none; 'n/a' with the reason when NaN)."""
    if not isinstance(interval, (list, tuple)) or len(interval) != 2:
        return ""
    lo, hi = (_num(v) for v in interval)
    if lo is None or hi is None:
        return f"n/a ({reason})" if reason else "n/a"
    return f"{lo:.6g} to {hi:.6g}"


def _result_row(key: str, value, interval: str = "") -> str:
    unit = unit_of(key)
    desc = DESCRIPTIONS.get(key, DESCRIPTIONS.get(key.rsplit(".", 1)[-1], ""))
    numeric = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    kind = "num" if numeric or value is None else "text"
    return (f"<tr data-key=\"{_esc(key)}\"><td><code>{_esc(key)}</code></td>"
            f"<td class=\"value {kind}\">{_esc(format_value(value))}</td>"
            f"<td class=\"ci95 num\">{_esc(interval)}</td><td>{_esc(unit)}</td>"
            f"<td>{_esc(desc)}</td></tr>")


def _table(rows, table_id=None) -> str:
    ident = f" id=\"{table_id}\"" if table_id else ""
    return (f"<table class=\"results\"{ident}>\n<thead><tr><th>Key</th><th>Value</th><th>95 % interval</th>"
            "<th>Unit</th><th>Meaning</th></tr></thead>\n<tbody>\n" + "\n".join(rows) + "\n</tbody>\n</table>")


def _interval_of(summary: dict, key: str) -> str:
    reasons = summary.get("ci95_missing") if isinstance(summary.get("ci95_missing"), dict) else {}
    return format_interval(summary.get(f"{key}_ci95"), reasons.get(key, ""))


def _results_tables(summary: dict) -> tuple[str, str]:
    """(main results table, further results) with every key of `summary` and its unit.

    A trial whose path figures mean nothing (``path_figures``) gets one line saying so
    above the main table, and its `PATH_FIGURE_KEYS` are left out.

    ``config`` and a ``model`` dict that repeats the ``model_*`` keys get one row
    pointing to where their contents are shown.
    """
    note = _path_figures_note(summary)  # and the path figures left out
    if note:
        summary = {k: v for k, v in summary.items() if k not in PATH_FIGURE_KEYS}
    main = [_result_row(k, summary[k], _interval_of(summary, k)) for k in MAIN_RESULT_KEYS if k in summary]
    model = summary.get("model")
    # the intervals are shown beside their values
    skip = {"config", "ci95_missing", *MAIN_RESULT_KEYS, *(k for k in summary if k.endswith("_ci95"))}
    pointers = []
    if isinstance(model, dict) and all(summary.get(k) == v or (_num(v) is None and _num(summary.get(k)) is None)
                                       for k, v in model.items()):
        skip.add("model")
        pointers.append("<tr data-key=\"model\"><td><code>model</code></td><td class=\"value text\">"
                        "the model_* keys</td><td></td><td>The model comparison (same values)</td></tr>")
    if "config" in summary:
        pointers.append("<tr data-key=\"config\"><td><code>config</code></td><td class=\"value text\">"
                        "<a href=\"#configuration\">see Configuration</a></td><td></td>"
                        "<td>Configuration of the run</td></tr>")
    rest = [_result_row(k, v, _interval_of(summary, k)) for k, v in flatten_summary(summary, skip=tuple(skip))] \
        + pointers
    half = (len(rest) + 1) // 2
    more = "<div class=\"cols2\">" + _table(rest[:half], "more-results") + (
        _table(rest[half:], "more-results-2") if rest[half:] else "") + "</div>"
    return note + _table(main, "results"), (more if rest else "")


#: 2007 script variables and the fishtrack summary key that measures the same thing.
LEGACY_COUNTERPARTS = {"scaleFactor": "px_per_m", "frameRate": "fps", "totalDist": "distance_m",
                       "turnRad": "turn_radius_bl"}


def _legacy_table(legacy: dict | None, summary: dict) -> str:
    """The 2007 script's scalar numbers (``legacy.json``) beside fishtrack's, for audit."""
    if not isinstance(legacy, dict):
        return ""
    units = legacy.get("units") if isinstance(legacy.get("units"), dict) else {}
    rows = []
    for key, value in legacy.items():
        if isinstance(value, (list, tuple, dict)) or key in ("notes", "units"):
            continue
        ours = LEGACY_COUNTERPARTS.get(key)
        ours_text = (f"<code>{_esc(ours)}</code> = {_esc(format_value(summary.get(ours)))} {_esc(unit_of(ours))}"
                     if ours else "")
        kind = "num" if isinstance(value, (int, float)) and not isinstance(value, bool) else "text"
        rows.append(f"<tr data-legacy=\"{_esc(key)}\"><td><code>{_esc(key)}</code></td>"
                    f"<td class=\"value {kind}\">{_esc(format_value(value))}</td><td>{_esc(units.get(key, ''))}</td>"
                    f"<td>{ours_text}</td></tr>")
    if not rows:
        return ""
    return ("<h2 id=\"legacy\">The 2007 script's numbers</h2>\n<p class=\"meta\">Computed as the thesis's "
            "Appendix D listing does, quirks included (see <code>legacy.json</code> and the README's departures); "
            "beside them, fishtrack's corrected value of the same quantity.</p>\n"
            "<table class=\"legacy\"><thead><tr><th>2007 variable</th><th>Value</th><th>Unit</th>"
            "<th>fishtrack</th></tr></thead>\n<tbody>\n" + "\n".join(rows) + "\n</tbody></table>")


def _figure_html(entry: FigureEntry) -> str:
    label = f"Figure {entry.label}" + (f" ({entry.title})" if entry.title else "")
    if entry.note:
        return (f"<figure id=\"fig-{_esc(entry.slug)}\" class=\"missing\"><div class=\"note\"><b>{_esc(label)}.</b> "
                f"{_esc(entry.note)}</div></figure>")
    return (f"<figure id=\"fig-{_esc(entry.slug)}\"><img src=\"{entry.src}\" alt=\"{_esc(label)}\" "
            f"width=\"{entry.width_px}\" height=\"{entry.height_px}\">"
            f"<figcaption><b>{_esc(label)}.</b> {_esc(entry.caption)}</figcaption></figure>")


def _quality_text(points) -> str:
    """The header's account of the automatic points' quality: how many frames with points
    are below `fishtrack.schema.LOW_QUALITY` (those the picker marks, its Q key; frames
    without points are the missing ones), and how many fall in each tenth of the range;
    "n/a" without automatic points."""
    if points is None or "quality" not in points.columns:
        return "n/a"
    auto = points["source"].astype(str) == "auto" if "source" in points.columns else np.ones(len(points), bool)
    coords = [c for c in POINT_COORD_COLUMNS if c in points.columns]
    with_point = points[coords].apply(pd.to_numeric, errors="coerce").notna().any(axis=1)  # else: missing
    q = pd.to_numeric(points["quality"][auto & with_point], errors="coerce").to_numpy(float)
    q = q[np.isfinite(q)]
    if not q.size:
        return "n/a"
    n_low = int((q < LOW_QUALITY).sum())
    counts = np.bincount(np.clip((q * 10).astype(int), 0, 9), minlength=10)
    bins = ", ".join(f"{i / 10:.1f}-{(i + 1) / 10:.1f}: {int(c)}" for i, c in enumerate(counts))
    return (f"<span id=\"low-quality\" data-threshold=\"{LOW_QUALITY}\" data-n-low=\"{n_low}\" "
            f"data-n=\"{q.size}\">{n_low} of {q.size} automatic frames with points ({100 * n_low / q.size:.1f} %) "
            f"below {LOW_QUALITY:g}, the picker's low-quality mark (Q)</span><br><span class=\"meta\" "
            f"id=\"quality-histogram\">frames by quality: {_esc(bins)}</span>")


def _source_text(points) -> str:
    if points is None or "source" not in points.columns:
        return "n/a"
    counts = points["source"].astype(str).value_counts()
    return ", ".join(f"{name}: {int(n)} frames" for name, n in counts.items()) or "n/a"


_SELF_CONTAINED_NOTE = ("<p class=\"meta\">This page is self-contained (figures inlined); the data links work "
                        "next to the trial folder.</p>\n")


def _overlay_preview(out_dir: Path, overlay_name: str, video_path, points, *, self_contained: bool) -> str:
    """The report's overlay section: a few stills with their points (PNG in figures/) and a link to the video."""
    from fishtrack.video.reader import write_image

    if not overlay_name or video_path is None or points is None:
        return ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            stills = overlay_mod.preview_frames(video_path, points)
    except (FishtrackError, OSError) as exc:
        stills, note = [], f" (no preview: the video could not be read: {exc})"
    else:
        note = ""
    images = []
    for frame_idx, image in stills:
        png = write_image(out_dir / "figures" / f"overlay_frame_{frame_idx:06d}.png", image)
        src = ("data:image/png;base64," + base64.b64encode(png.read_bytes()).decode("ascii") if self_contained
               else _esc(f"figures/{png.name}"))
        images.append(f"<figure><img src=\"{src}\" alt=\"frame {frame_idx} with its points\" "
                      f"width=\"{image.shape[1]}\" height=\"{image.shape[0]}\" style=\"max-width:100%;height:auto\">"
                      f"<figcaption>Frame {frame_idx}</figcaption></figure>")
    return (f"<h2 id=\"overlay\">Overlay</h2>\n<p class=\"meta\">The points drawn on the video (head red, mid green, "
            f"tail blue; the body axis from magenta at quality 0 to yellow at quality 1): "
            f"<a href=\"{_esc(overlay_name)}\">{_esc(overlay_name)}</a>{_esc(note)}.</p>\n"
            f"<div class=\"figures\">{''.join(images)}</div>\n")


def write_trial_report(out_dir, *, points, kinematics, summary, config: dict, video_info=None, video_path=None,
                       comparison=None, legacy=None, self_contained: bool = False, svg: bool = False,
                       dpi: int = 300, background: str = "frames", overlay_name: str | None = None) -> Path:
    """Write ``out_dir/report.html`` and its figures under ``out_dir/figures/``.

    Parameters
    ----------
    out_dir : str or Path
        The trial folder (the output folder of an analysis); the data files already in it are linked.
    points : DataFrame
        points.csv columns (pixels); used for figure 1 and the points' source.
    kinematics : DataFrame
        kinematics.csv columns (see `fishtrack.schema.KINEMATICS_COLUMNS`); optional
        columns (distance, acceleration, turn rate, fits) add figures when present.
    summary : dict
        The contents of ``summary.json``: every key is shown with its unit.
    config : dict
        The configuration the trial ran with, shown in full.
    video_info : VideoInfo or dict, optional
    video_path : str or Path, optional
        When given, figure 1 draws frames of the video under the tracks.
    comparison : ComparisonResult, optional
        ``.summary`` (dict) and ``.simulated`` (SIM columns on the measured times) of
        `fishtrack.model.compare.compare_with_model`; adds the model figures.
    legacy : dict, optional
        The 2007 script's numbers (``legacy.json``): its scalars are tabled beside
        fishtrack's value of the same quantity.
    self_contained : bool
        Inline the figures as base64 so that ``report.html`` stands alone.
    svg : bool
        Also write each figure as SVG.
    dpi : int
        PNG resolution.
    background : {'frames', 'trajectory-map', 'none'}
        What figure 1 draws under the tracks (see `build_trial_figures`).
    overlay_name : str, optional
        The overlay video in `out_dir` (``overlay.mp4``): the report links it and shows a
        few frames of `video_path` with `points` drawn as it draws them.

    Returns
    -------
    Path of ``report.html``.
    """
    out_dir = Path(out_dir)
    summary = dict(summary or {})
    config = dict(config or {})
    if kinematics is None:
        raise PointsError(f"cannot write a report in '{out_dir}' without a kinematics table")
    if "time_s" not in kinematics.columns:
        raise PointsError(f"cannot write a report in '{out_dir}': the kinematics table lacks column 'time_s' "
                          f"(expected the columns of kinematics.csv, but got {list(kinematics.columns)[:6]})")
    name = trial_name(config=config, summary=summary, video_path=video_path, out_dir=out_dir)
    entries = build_trial_figures(points=points, kinematics=kinematics, summary=summary, video_info=video_info,
                                  video_path=video_path, comparison=comparison, name=name, config=config,
                                  background=background)
    figures_dir = out_dir / "figures"
    for entry in entries:
        if entry.figure is None:
            continue
        saved = save_figure(entry.figure, figures_dir / entry.png_name, svg=svg, dpi=dpi)
        entry.width_px, entry.height_px = saved.width_px, saved.height_px
        if self_contained:
            entry.src = "data:image/png;base64," + base64.b64encode(saved.png_bytes).decode("ascii")
        else:
            entry.src = _esc(f"figures/{saved.png.name}")
        entry.figure = None  # let matplotlib free it

    vi = _as_dict(video_info)
    calibration = summary.get("calibration") if isinstance(summary.get("calibration"), dict) else {}
    px_per_m = _num(summary.get("px_per_m")) or _num(calibration.get("px_per_m"))
    method = calibration.get("method") or _lookup(config, ["method"])
    spread = calibration.get("px_per_m_spread", summary.get("px_per_m_spread"))
    n_frames = summary.get("n_frames", len(kinematics))
    frames_text = f"{format_value(n_frames)} analysed"
    if "frame" in kinematics.columns and len(kinematics):
        frames_text += f" (frames {int(kinematics['frame'].min())} to {int(kinematics['frame'].max())}"
        selection = config.get("selection") if isinstance(config.get("selection"), dict) else {}
        if selection.get("step"):
            frames_text += f", step {selection['step']}"
        frames_text += ")"
    video_text = "none (analysed from a points file)"
    if video_path is not None or vi:
        video_text = _esc(Path(str(video_path or vi.get("path", ""))).name)
        if vi:
            video_text += (f" &mdash; {vi.get('width', '?')}&times;{vi.get('height', '?')} px, "
                           f"{format_value(vi.get('fps'))} frames/s, {format_value(vi.get('n_frames'))} frames"
                           f"{', codec ' + _esc(vi['codec']) if vi.get('codec') else ''}")
    calib_text = (f"{format_value(px_per_m)} px/m" if px_per_m else "n/a")
    if method:
        calib_text += f", method: {_esc(method)}"
    if spread is not None:
        calib_text += f", spread: {_esc(format_value(spread))}"
    header = _header_rows([
        ("Video", video_text),
        ("Frames used", _esc(frames_text)),
        ("Frame rate", _esc(f"{format_value(summary.get('fps', vi.get('fps')))} frames/s")),
        ("Calibration", calib_text),
        ("Points source", _esc(_source_text(points))), ("Point quality", _quality_text(points)),
        ("Missing frames", _esc(format_value(summary.get("n_frames_missing"))
                                + (f" ({format_value(summary['n_frames_bridged'])} bridged by interpolation)"
                                   if summary.get("n_frames_bridged") else ""))),
        ("Model comparison", "yes" if comparison is not None else "no"),
        ("fishtrack version", _esc(fishtrack.__version__ + (f" (commit {summary['fishtrack_commit'][:12]})"
                                                           if summary.get("fishtrack_commit") else ""))),
        ("Generated", _esc(_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"))),
    ])
    files = present_data_files(out_dir)
    links = "".join(f"<li><a href=\"{_esc(f)}\">{_esc(f)}</a></li>" for f in files) or "<li>none found</li>"
    figures_html = "\n".join(_figure_html(e) for e in entries)
    main_table, more_tables = _results_tables(summary)
    self_note = _SELF_CONTAINED_NOTE if self_contained else ""
    body = (
        f"<h1>{_esc(name)}</h1>\n<p class=\"meta\">fishtrack trial report</p>\n"
        f"<div class=\"top\">\n<section>\n<h2>Trial</h2>\n{header}\n"
        f"<h2 id=\"data\">Data</h2>\n<ul class=\"data\">{links}</ul>\n{self_note}</section>\n"
        f"<section>\n<h2 id=\"results-heading\">Results</h2>\n{main_table}\n</section>\n</div>\n"
        f"<h2>Figures</h2>\n<div class=\"figures\">\n{figures_html}\n</div>\n"
        + _overlay_preview(out_dir, overlay_name, video_path, points, self_contained=self_contained)
        + (f"<h2 id=\"more\">All other results (summary.json)</h2>\n{more_tables}\n" if more_tables else "")
        + _legacy_table(legacy, summary)
        + f"<h2 id=\"configuration\">Configuration</h2>\n<pre>{_esc(json.dumps(config, indent=2, default=str))}</pre>\n"
    )
    return write_text(_page(f"{name}: fishtrack report", body), out_dir / "report.html")


# == multi-trial summary ===========================================================================
#: Columns of the multi-trial table: (CSV column, header, where to find it in summary.json).
SUMMARY_TABLE_COLUMNS = (
    ("bias", "Bias B", ("bias", "model_bias")),
    ("tail_h1_m", "H1 [m]", ("tail_h1_m",)),
    ("tail_h2_m", "H2 [m]", ("tail_h2_m",)),
    ("model_rms_error_m", "RMS error [m]", ("model_rms_error_m",)),
    ("model_rms_error_pct", "RMS error [%]", ("model_rms_error_pct",)),
    ("tail_beat_hz", "Tail beat [Hz]", ("tail_beat_hz",)),
    ("mean_speed_m_per_s", "Speed [m/s]", ("mean_speed_m_per_s",)),
    ("mean_speed_bl_per_s", "Speed [BL/s]", ("mean_speed_bl_per_s",)),
    ("turn_radius_m", "Turn radius [m]", ("turn_radius_m",)),
    ("turn_radius_bl", "Turn radius [BL]", ("turn_radius_bl",)),
    ("distance_m", "Distance [m]", ("distance_m",)),
    ("n_frames", "Frames", ("n_frames",)),
)


#: The columns of the multi-trial table that have a 95 % interval (``<key>_ci95`` in summary.json).
SUMMARY_INTERVAL_COLUMNS = tuple(c for c, _, _ in SUMMARY_TABLE_COLUMNS if c in CI95_KEYS)


def _interval_bounds(summary: dict, key: str) -> tuple[float, float]:
    """The (low, high) of `key`'s ``_ci95`` in a trial's summary (NaN, NaN when absent or not numbers)."""
    interval = summary.get(f"{key}_ci95")
    if not isinstance(interval, (list, tuple)) or len(interval) != 2:
        return np.nan, np.nan
    lo, hi = (_num(v) for v in interval)
    return (np.nan, np.nan) if lo is None or hi is None else (lo, hi)


def summary_table(trials) -> pd.DataFrame:
    """One row per analysed trial: the columns of `SUMMARY_TABLE_COLUMNS` (NaN when absent),
    and for those with an interval (`SUMMARY_INTERVAL_COLUMNS`) ``<column>_ci95_low`` and
    ``<column>_ci95_high`` (the trial's ``<key>_ci95``; NaN for an older summary without one)."""
    rows = []
    for trial in trials:
        row = {"trial": trial["name"]}
        for column, _, names in SUMMARY_TABLE_COLUMNS:
            value = _num(_lookup(trial["summary"], names))
            row[column] = np.nan if value is None else value
            if column in SUMMARY_INTERVAL_COLUMNS:
                row[f"{column}_ci95_low"], row[f"{column}_ci95_high"] = _interval_bounds(trial["summary"], column)
        rows.append(row)
    columns = [c for col, _, _ in SUMMARY_TABLE_COLUMNS
               for c in (col, *((f"{col}_ci95_low", f"{col}_ci95_high") if col in SUMMARY_INTERVAL_COLUMNS else ()))]
    return pd.DataFrame(rows, columns=["trial", *columns])


def _summary_cells(row) -> str:
    """A trial's cells: each value, and beside those with an interval the interval ('n/a' without one)."""
    cells = []
    for c, _, _ in SUMMARY_TABLE_COLUMNS:
        cells.append(f"<td class=\"value\" data-col=\"{c}\">{_esc(format_value(row[c]))}</td>")
        if c in SUMMARY_INTERVAL_COLUMNS:
            text = format_interval([row[f"{c}_ci95_low"], row[f"{c}_ci95_high"]])
            cells.append(f"<td class=\"ci95 num\" data-col=\"{c}_ci95\">{_esc(text)}</td>")
    return "".join(cells)


def _summary_header() -> str:
    return "".join(f"<th>{_esc(h)}</th>" + ("<th>95 % interval</th>" if c in SUMMARY_INTERVAL_COLUMNS else "")
                   for c, h, _ in SUMMARY_TABLE_COLUMNS)


def write_summary_report(trial_dirs, out, *, failures=None, dpi: int = 300) -> Path:
    """Write the multi-trial summary `out` (HTML), a CSV of its table beside it and the
    overlaid trajectories under ``<stem>_figures/``.

    Parameters
    ----------
    trial_dirs : sequence of str or Path
        Trial folders written by ``fishtrack analyze`` (or ``batch``). A folder with an
        ``error.txt`` (a failed batch trial) or without ``summary.json`` is listed as
        failed. A folder holding trial folders (a batch's output folder) stands for them,
        and the failed trials of its ``failures.json`` are listed.
    out : str or Path
        The HTML file, e.g. ``SUMMARY.html``; the CSV is ``SUMMARY.csv``.
    failures : sequence of (name, message), optional
        Further failed trials (e.g. from a batch run) to list.

    Returns
    -------
    Path of the HTML file.
    """
    out = Path(out)
    trial_dirs = list(trial_dirs)
    if not trial_dirs and not failures:
        raise UsageError("report: expected at least one trial folder, but got none")
    if out.suffix.lower() not in (".html", ".htm"):
        raise OptionError(f"{{out}}: expected an .html file, but got '{out}'", "out")
    trials = [read_trial_dir(d) for d in expand_trial_dirs(trial_dirs)]
    ok = [t for t in trials if t["error"] is None and t["summary"] is not None]
    failed = [(t["name"], t["error"]) for t in trials if t not in ok]
    failed += [(str(n), " ".join(str(m).split())) for n, m in (failures or [])]
    for d in trial_dirs:  # a batch folder's failure record
        failed += read_batch_failures(d)
    seen = set()
    failed = [f for f in failed if not (f[0] in seen or seen.add(f[0]))]

    table = summary_table(ok)
    csv_path = write_csv(table, out.with_suffix(".csv"), float_format="%.6g")
    figure_html = "<p class=\"note\">No analysed trial has a kinematics table to draw.</p>"
    with_kin = [(t["name"], t["kinematics"]) for t in ok if t["kinematics"] is not None]
    if with_kin:
        parts = []
        for slug, title, caption, build in (
                ("trajectories", "Trajectories", "Mid-body paths of all trials, each shifted to start at (0, 0) "
                 "(dot); y up.", plotting.plot_trial_trajectories),
                ("headings", "Headings", "Heading change since the first frame versus time, per trial "
                 "(positive = left turn).", plotting.plot_trial_headings)):
            saved = save_figure(build(with_kin), out.parent / f"{out.stem}_figures" / f"{slug}.png", dpi=dpi)
            src = os.path.relpath(saved.png, out.parent).replace(os.sep, "/")
            parts.append(f"<figure id=\"fig-{slug}\"><img src=\"{_esc(src)}\" alt=\"{title}\" "
                         f"width=\"{saved.width_px}\" height=\"{saved.height_px}\">"
                         f"<figcaption><b>{title}.</b> {caption}</figcaption></figure>")
        figure_html = "<div class=\"figures\">" + "".join(parts) + "</div>"

    head = _summary_header()
    body_rows = []
    for trial, (_, row) in zip(ok, table.iterrows()):
        report = trial["path"] / "report.html"
        name = _esc(trial["name"])
        if report.is_file():
            name = f"<a href=\"{_esc(os.path.relpath(report, out.parent).replace(os.sep, '/'))}\">{name}</a>"
        cells = _summary_cells(row)
        body_rows.append(f"<tr data-trial=\"{_esc(trial['name'])}\"><td>{name}</td>{cells}</tr>")
    table_html = (f"<table class=\"results\" id=\"trials\"><thead><tr><th>Trial</th>{head}</tr></thead>\n<tbody>\n"
                  + "\n".join(body_rows) + "\n</tbody></table>")
    failed_html = ""
    if failed:
        failed_html = ("<h2 id=\"failed\">Failed trials</h2>\n<table class=\"failed\"><thead><tr><th>Trial</th>"
                       "<th>Error</th></tr></thead><tbody>"
                       + "".join(f"<tr><td>{_esc(n)}</td><td>{_esc(m)}</td></tr>" for n, m in failed)
                       + "</tbody></table>")
    csv_rel = os.path.relpath(csv_path, out.parent).replace(os.sep, "/")
    body = (
        f"<h1>fishtrack summary: {len(ok)} trial{'s' if len(ok) != 1 else ''}"
        f"{f', {len(failed)} failed' if failed else ''}</h1>\n"
        f"<p class=\"meta\">fishtrack {_esc(fishtrack.__version__)}, generated "
        f"{_esc(_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC'))}. Bias, H1 and H2 as the "
        "thesis's Table 5.1; RMS error as its Table 5.2 (n/a: no model comparison ran). 95 % interval: "
        "the trial's <code>&lt;key&gt;_ci95</code> (n/a: none, e.g. a straight path's radius).</p>\n"
        f"<h2>Trials</h2>\n{table_html}\n<p><a href=\"{_esc(csv_rel)}\">{_esc(csv_path.name)}</a> (this table as CSV)"
        f"</p>\n{failed_html}\n<h2>Trajectories and headings</h2>\n{figure_html}\n"
    )
    return write_text(_page("fishtrack summary", body), out)


__all__ = ["write_trial_report", "write_summary_report", "build_trial_figures", "summary_table", "unit_of",
           "format_value", "flatten_summary", "trial_name", "trial_title"]
