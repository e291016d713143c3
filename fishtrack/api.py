"""The notebook API: the pipeline's steps as functions on DataFrames and dataclasses.

In a notebook:

    import fishtrack

    points = fishtrack.track("trial.avi")                      # head / mid / tail points, px
    kin = fishtrack.kinematics(points)                         # calibrated kinematics
    sim = fishtrack.simulate(bias=1.0, duration_s=10.0)        # the swimmer model
    comparison = fishtrack.compare(kin, bias=1.0)              # measured versus model
    report = fishtrack.write_report("trial_out", kin, comparison=comparison)

Each function is a thin face on a stage function, the one the command line runs, so a
notebook gets the numbers ``fishtrack track`` / ``analyze`` / ``simulate`` write:

- ``track``: `fishtrack.points.clip.track_clip`;
- ``kinematics``: `fishtrack.kinematics.calibration.compute_calibration`,
  `fishtrack.kinematics.calibration.points_to_world` and
  `fishtrack.kinematics.analysis.compute_kinematics`;
- ``simulate``: `fishtrack.model.simulate`;
- ``compare``: `fishtrack.model.compare.compare_with_model`;
- ``write_report``: `fishtrack.report.html.write_trial_report`.

Nothing is written to disk except by `write_report` (the report is a file by
definition). Bad input raises the library's one-line errors (`fishtrack.errors`):
`fishtrack.errors.VideoError`, `fishtrack.errors.PointsError`,
`fishtrack.errors.UsageError`, `fishtrack.errors.ModelError`, ...

``fishtrack.kinematics`` is also the subpackage of the calibration and analysis stages;
the package module is callable (see `fishtrack.kinematics`), so both
``fishtrack.kinematics(points)`` and ``fishtrack.kinematics.analysis`` work. Here the
function is `kinematics`.
"""
from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from fishtrack.config import CalibrationConfig, KinematicsConfig, SelectionConfig, TrackConfig
from fishtrack.kinematics import Kinematics, from_points
from fishtrack.model import ModelParams
from fishtrack.model import simulate as _simulate
from fishtrack.model.compare import ComparisonResult, compare_with_model
from fishtrack.model.params_file import read_model_params
from fishtrack.model.simulate import DEFAULT_DURATION_S, DEFAULT_SAMPLE_HZ
from fishtrack.points.clip import track_clip
from fishtrack.schema import POINT_COLUMNS
from fishtrack.version import provenance
from fishtrack.video.reader import open_video

__all__ = ["track", "kinematics", "simulate", "compare", "write_report", "Kinematics", "ComparisonResult"]


def track(video: str | os.PathLike, *, selection: SelectionConfig | None = None, config: TrackConfig | None = None,
          field: str | None = None, workers: int = 1, progress: bool = False,
          diagnostics: dict | None = None, midlines: list | None = None) -> pd.DataFrame:
    """Track the head, mid-body and tail of the fish in every selected frame of a video.

    What ``fishtrack track`` runs (`fishtrack.points.clip.track_clip`), without writing
    points.csv or track.json.

    Parameters
    ----------
    video : str or path-like
        A video file, a folder of numbered images or a glob.
    selection : SelectionConfig, optional
        Which frames: ``start``, ``end`` (inclusive), ``step``, and ``fps`` to override
        the container's frame rate (default: every frame).
    config : TrackConfig, optional
        The tracker's options (default ``TrackConfig()``).
    field : {None, 'top', 'bottom'}
        Track one field of interlaced video (y in field rows).
    workers : int
        Processes; more than one splits long clips into chunks (see `track_clip`).
    progress : bool
        Show a progress bar on stderr.
    diagnostics : dict, optional
        Filled with what the tracker did (background method, polarity, frames missing, ...).
    midlines : list, optional
        Appended with the frames' `fishtrack.points.tracker.Midlines` (each frame's
        tracked midline, snout first), for the body wave: pass it on to `kinematics`.

    Returns
    -------
    DataFrame
        The points.csv columns (`fishtrack.schema.POINT_COLUMNS`): ``frame``, ``time_s``
        (frame / fps), ``{head,mid,tail}_{x,y}_px`` (x right, y down), ``width_px``,
        ``source`` ('auto') and ``quality`` (0 to 1), one row per selected frame. Frames
        without a fish have NaN points and quality 0.

    Raises
    ------
    VideoError
        The video is missing or cannot be decoded (the message names it).
    UsageError
        Bad options.

    See Also
    --------
    kinematics : the next step.

    Examples
    --------
    A synthetic clip with exact ground truth (`fishtrack.synth.scene`), written to a
    temporary folder; a real one is tracked the same way, e.g. the repository's
    ``sample_videos/straight.avi``.

    >>> import dataclasses, tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> import fishtrack
    >>> from fishtrack.synth import scene as synth
    >>> from fishtrack.video.reader import write_video
    >>> scene = dataclasses.replace(synth.get_preset("straight"), n_frames=30, width_px=160, height_px=120)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     video = write_video(Path(tmp) / "fish.avi", (f for _, f in synth.render(scene)), fps=scene.fps)
    ...     points = fishtrack.track(video)
    >>> len(points), list(points.columns[:4])
    (30, ['frame', 'time_s', 'head_x_px', 'head_y_px'])
    >>> true = synth.truth(scene)
    >>> head_error_px = np.hypot(points.head_x_px - true.head_x_px, points.head_y_px - true.head_y_px)
    >>> bool(head_error_px.median() < 1.5)
    True
    """
    return track_clip(video, selection=selection if selection is not None else SelectionConfig(), config=config,
                      field=field, diagnostics=diagnostics, workers=workers, progress=progress,
                      midlines=midlines)


def kinematics(points: pd.DataFrame, *, fps: float | None = None, calibration: CalibrationConfig | None = None,
               config: KinematicsConfig | None = None, source: str = "points", midlines=None) -> Kinematics:
    """Calibrate head / mid / tail points to metres and compute the trial's kinematics.

    The analysis of ``fishtrack analyze``: ``time_s = frame / fps``, the scale
    (`fishtrack.kinematics.calibration.compute_calibration`, by default from the median
    body width), world coordinates (`fishtrack.kinematics.calibration.points_to_world`:
    x right, y up, metres) and `fishtrack.kinematics.analysis.compute_kinematics`.
    ``fishtrack.kinematics(points, ...)`` is the same call.

    Parameters
    ----------
    points : DataFrame
        The points.csv columns, in pixels (from `track`, `fishtrack.io.tables.read_points_csv`
        or the point picker): at least ``frame`` and ``{head,mid,tail}_{x,y}_px``, and
        ``width_px`` for the default body-width calibration.
    fps : float, optional
        Frame rate of ``frame``, frames/s. Default: the points' own, from their
        ``time_s`` (as `track` writes it). When given, ``time_s`` is recomputed as
        ``frame / fps`` (with a warning if the points' own disagrees).
    calibration : CalibrationConfig, optional
        How pixels become metres and the fish's size (default ``CalibrationConfig()``:
        the body width, 2 in, and length, 10 in, of the 2007 prototypes).
    config : KinematicsConfig, optional
        Smoothing, lateral-deflection reference and thresholds (default ``KinematicsConfig()``).
    source : str
        The name used for the points in messages.
    midlines : optional
        The tracked midlines (what `track` appends to its ``midlines`` list, or
        ``fishtrack.io.midlines.read_midlines_csv(path)``), for the body wave: wave speed
        and wavelength (``body_wave_*`` keys of the summary; NaN without them).

    Returns
    -------
    Kinematics
        A frozen dataclass: ``table`` (kinematics.csv columns, one row per frame),
        ``summary`` (summary.json's kinematics keys: ``px_per_m``, ``tail_beat_hz``,
        ``mean_speed_m_per_s``, ``turn_radius_m``, ``tail_h1_m``, ...), ``calibration``
        (`fishtrack.kinematics.calibration.Calibration`), ``points`` (the points
        analysed) and ``config`` (the options used).

    Raises
    ------
    PointsError
        Missing columns, unsorted frames, too few usable frames, no usable width.
    UsageError
        Bad fps, sizes or method names; no fps and no ``time_s`` to find it from.

    See Also
    --------
    compare : the trial against the swimmer model.
    write_report : the trial's HTML report.

    Examples
    --------
    The exact points of a synthetic fish beating its tail at 2 Hz while it swims
    straight at 0.12 m/s (after a start from rest):

    >>> import dataclasses
    >>> import fishtrack
    >>> from fishtrack.synth import scene as synth
    >>> scene = dataclasses.replace(synth.get_preset("straight"), tail_beat_hz=2.0, speed_m_per_s=0.12)
    >>> kin = fishtrack.kinematics(synth.truth(scene), fps=scene.fps)
    >>> round(float(kin.summary["tail_beat_hz"]), 2)
    2.0
    >>> round(float(kin.table["speed_m_per_s"].iloc[-30:].median()), 3)
    0.12
    >>> kin.calibration.method
    'body-width'
    """
    return from_points(points, fps=fps, calibration=calibration, config=config, source=source, midlines=midlines)


def _model_params(params: ModelParams | str | os.PathLike | None) -> ModelParams | None:
    """`params` as given, or read from a TOML file (as ``fit-model`` writes them)."""
    if params is None or isinstance(params, ModelParams):
        return params
    return read_model_params(params)


def simulate(*, duration_s: float = DEFAULT_DURATION_S, bias: float | None = None, h1_m: float | None = None,
             h2_m: float | None = None, closed_loop: bool = False, heading_ref_deg: float | None = None,
             heading0_deg: float = 0.0, sample_hz: float = DEFAULT_SAMPLE_HZ, output_hz: float = 50.0,
             params: ModelParams | str | os.PathLike | None = None) -> pd.DataFrame:
    """Simulate the swimmer model (Mazumdar 2007), open or closed loop.

    What ``fishtrack simulate`` runs (`fishtrack.model.simulate`), without writing
    SIM.csv. For an initial pose or velocity, or explicit output times, call
    `fishtrack.model.simulate` itself.

    Parameters
    ----------
    duration_s : float
        Length of the run, s (default 30).
    bias : float, optional
        Open-loop tail bias B (Eq. 2.17; saturated at ``params.max_bias``). Default 0.
    h1_m, h2_m : float, optional
        Measured tail deflections (Table 5.1: H1 to the right, H2 to the left), m,
        instead of the bias. Give both.
    closed_loop : bool
        Compass heading control towards `heading_ref_deg`.
    heading_ref_deg : float, optional
        The closed loop's reference heading, world degrees counter-clockwise from +x.
    heading0_deg : float
        Initial heading, world degrees. The swimmer starts at rest at the origin.
    sample_hz : float
        Compass rate in closed loop (default 0.25 Hz, the prototype's).
    output_hz : float
        Output rows per second.
    params : ModelParams or str or path-like, optional
        Model parameters, or a TOML file of them (as ``fishtrack fit-model`` writes).
        Default: Appendix A.

    Returns
    -------
    DataFrame
        The SIM.csv columns (`fishtrack.schema.SIM_COLUMNS`): ``time_s, x_m, y_m,
        heading_rad, u_m_per_s, v_m_per_s, r_rad_per_s, thrust_n, bias``, one row every
        ``1 / output_hz`` s from 0 to `duration_s`.

    Raises
    ------
    ModelError
        Contradictory or non-physical inputs (h1_m without h2_m, closed loop without a
        reference, ...).
    ConfigError
        A parameter file that cannot be read.

    Examples
    --------
    >>> import fishtrack
    >>> sim = fishtrack.simulate(bias=1.0, duration_s=2.0, output_hz=10.0)
    >>> list(sim.columns)
    ['time_s', 'x_m', 'y_m', 'heading_rad', 'u_m_per_s', 'v_m_per_s', 'r_rad_per_s', 'thrust_n', 'bias']
    >>> len(sim), float(sim.time_s.iloc[1])
    (21, 0.1)
    >>> bool(sim.heading_rad.iloc[-1] > 0)  # a positive bias turns counter-clockwise
    True
    """
    return _simulate(_model_params(params), duration_s=duration_s, bias=bias, h1_m=h1_m, h2_m=h2_m,
                     closed_loop=closed_loop, heading_ref_deg=heading_ref_deg, heading0_deg=heading0_deg,
                     sample_hz=sample_hz, output_hz=output_hz)


def _kinematics_table(kinematics: Kinematics | pd.DataFrame) -> pd.DataFrame:
    return kinematics.table if isinstance(kinematics, Kinematics) else kinematics


def compare(kinematics: Kinematics | pd.DataFrame, *, bias: float | None = None, h1_m: float | None = None,
            h2_m: float | None = None, params: ModelParams | str | os.PathLike | None = None,
            initial_velocity: str = "measured", source: str = "kinematics") -> ComparisonResult:
    """Run the swimmer model from a trial's measured start and compare the trajectories.

    What ``fishtrack analyze --bias`` (or ``--h1 --h2``) runs
    (`fishtrack.model.compare.compare_with_model`): the model is simulated from the
    trial's initial pose on its measured times, and the errors of Table 5.2 are computed.

    Parameters
    ----------
    kinematics : Kinematics or DataFrame
        From `kinematics`, or a kinematics.csv table (needs ``time_s``, ``mid_x_m``,
        ``mid_y_m`` and ``heading_rad``).
    bias : float, optional
        The trial's tail bias B.
    h1_m, h2_m : float, optional
        The trial's measured tail deflections (Table 5.1), m, instead of the bias.
    params : ModelParams or str or path-like, optional
        Model parameters or a TOML file of them (default: Appendix A).
    initial_velocity : {'measured', 'rest'}
        Start with the measured surge speed and turn rate, or at rest.
    source : str
        The name used for the trial in messages.

    Returns
    -------
    ComparisonResult
        ``summary`` (``model_rms_error_m``, ``model_rms_error_pct``,
        ``model_heading_rms_deg``, ...), ``simulated`` (SIM columns on the measured
        times), ``measured`` (with ``error_m`` per sample) and ``params``.

    Raises
    ------
    ModelError
        Neither a bias nor H1 and H2.
    PointsError
        A table without the columns or times the comparison needs.

    Examples
    --------
    A synthetic straight swim against the model at bias 0 (straight ahead):

    >>> import fishtrack
    >>> from fishtrack.synth import scene as synth
    >>> scene = synth.get_preset("straight")
    >>> kin = fishtrack.kinematics(synth.truth(scene), fps=scene.fps)
    >>> comparison = fishtrack.compare(kin, bias=0.0)
    >>> comparison.summary["model_input"], len(comparison.simulated) == len(kin.table)
    ('bias', True)
    >>> bool(comparison.summary["model_rms_error_m"] >= 0)
    True
    """
    return compare_with_model(_kinematics_table(kinematics), bias=bias, h1_m=h1_m, h2_m=h2_m,
                              params=_model_params(params), initial_velocity=initial_velocity, source=source)


def _report_summary(kinematics: Kinematics, comparison: ComparisonResult | None, trial_name: str | None) -> dict:
    """The report's summary: the kinematics', the calibration, the model's, the trial and provenance."""
    summary = dict(kinematics.summary)
    summary["calibration"] = kinematics.calibration.to_dict()
    summary["px_per_m_spread"] = kinematics.calibration.px_per_m_spread
    if comparison is not None:
        summary.update(comparison.summary)
        summary["model"] = dict(comparison.summary)
    if trial_name is not None:
        summary["trial_name"] = trial_name
    summary.update(provenance())
    return summary


def write_report(out_dir: str | os.PathLike, kinematics: Kinematics, *, comparison: ComparisonResult | None = None,
                 video: str | os.PathLike | None = None, trial_name: str | None = None,
                 self_contained: bool = False) -> Path:
    """Write a trial's HTML report, ``out_dir/report.html``, with its figures in ``out_dir/figures/``.

    The report ``fishtrack analyze`` writes (`fishtrack.report.html.write_trial_report`):
    the trial's figures (tracks, lateral deflection, speed, heading, turning, tail-beat
    spectrum, and the model's when `comparison` is given), its results with their units
    and its configuration. Only the report is written: no points.csv, kinematics.csv or
    summary.json (its data list says so).

    Parameters
    ----------
    out_dir : str or path-like
        Folder of the report (created if missing; an existing report is replaced).
    kinematics : Kinematics
        From `kinematics`.
    comparison : ComparisonResult, optional
        From `compare`; adds the model figures and errors.
    video : str or path-like, optional
        The trial's video: figure 1 then draws its frames under the tracks.
    trial_name : str, optional
        The report's title (default: the video's name, else the folder's).
    self_contained : bool
        Inline the figures so that report.html stands alone.

    Returns
    -------
    Path
        ``out_dir/report.html``.

    Raises
    ------
    VideoError
        `video` cannot be opened.
    OutputError
        The folder cannot be written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import fishtrack
    >>> from fishtrack.synth import scene as synth
    >>> scene = synth.get_preset("straight")
    >>> kin = fishtrack.kinematics(synth.truth(scene), fps=scene.fps)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     report = fishtrack.write_report(Path(tmp) / "trial", kin, trial_name="synthetic straight")
    ...     print(report.name, "<h1>synthetic straight</h1>" in report.read_text())
    report.html True
    """
    # imported here: Matplotlib loads only when a report is written
    from fishtrack.report.html import write_trial_report

    video_info = None
    if video is not None:
        with open_video(video, fps=kinematics.config.get("fps"), field=kinematics.calibration.field) as v:
            video_info = v.info(exact=False)
    points = kinematics.points[[c for c in POINT_COLUMNS if c in kinematics.points.columns]]
    return write_trial_report(out_dir, points=points, kinematics=kinematics.table,
                              summary=_report_summary(kinematics, comparison, trial_name),
                              config=dict(kinematics.config), video_info=video_info, video_path=video,
                              comparison=comparison, self_contained=self_contained)
