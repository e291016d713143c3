"""``fishtrack analyze``: points -> calibration -> kinematics -> legacy numbers, model -> files, report."""
from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np

from fishtrack.app.overlay import overlay_codec, run_overlay
from fishtrack.app.track import checkpoint_for, track_points
from fishtrack.config import (
    CalibrationConfig,
    KinematicsConfig,
    ModelConfig,
    PointsConfig,
    ReportConfig,
    SelectionConfig,
    TrackConfig,
    run_config_to_dict,
)
from fishtrack.errors import PointsError, UsageError
from fishtrack.io import dlc, formats
from fishtrack.io.digitizers import parse_image_size
from fishtrack.io.midlines import MIDLINES_FILE, read_midlines_csv, write_midlines_csv
from fishtrack.io.tables import write_csv, write_json, write_text
from fishtrack.kinematics import analysis as kin_mod
from fishtrack.kinematics import body_wave_summary, flume, timed_points
from fishtrack.kinematics import calibration as calibrate
from fishtrack.legacy import script as legacy_mod
from fishtrack.model import compare as compare_mod
from fishtrack.model import error_interval
from fishtrack.model.params_file import read_model_params
from fishtrack.report import html as report
from fishtrack.schema import KINEMATICS_COLUMNS, POINT_COLUMNS, POINT_COORD_COLUMNS, SUMMARY_KEYS
from fishtrack.version import provenance
from fishtrack.video.reader import open_video

#: Files `run_analyze` writes into its output folder (besides the report).
ANALYZE_OUTPUTS = ("points.csv", "kinematics.csv", "summary.json", "legacy.json", "legacy_data.txt",
                   "points_dlc.csv")


def _analyze_read_points(points_path, bodypart_map=None, min_likelihood=None, individual=None, **more):
    """A points file in any readable format (points.csv, DeepLabCut CSV / H5, SLEAP, movement netCDF, NWB,
    DLTdv, Tracker); `more`: `formats.read_points_file`'s camera, dltdv_origin, image_size_px and fps."""
    fmt = formats.read_format(points_path)
    if fmt == "points":
        if bodypart_map:
            warnings.warn(f"--bodyparts applies to other tools' files only (DeepLabCut, SLEAP, movement, NWB, DLTdv, "
                          f"Tracker); '{points_path}' is a fishtrack points CSV, so --bodyparts is ignored")
        if individual is not None:
            warnings.warn(f"'{points_path}' is a fishtrack points CSV (one fish); --individual is ignored")
    points, fmt = formats.read_points_file(points_path, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                                           individual=individual, **more)
    return points, formats.SUMMARY_NAMES[fmt]


def _analyze_select(points, selection: SelectionConfig, source):
    """Apply --start/--end/--step to the rows of a points file (0-based, end inclusive)."""
    if selection.step is not None and selection.step < 1:
        raise UsageError(f"--step must be at least 1, but got {selection.step}")
    if selection.start is not None and selection.start < 0:
        raise UsageError(f"--start must be >= 0, but got {selection.start}")
    frames = points["frame"].to_numpy()
    start = selection.start or 0
    keep = frames >= start
    if selection.end is not None:
        keep &= frames <= selection.end
    if (selection.step or 1) > 1:
        keep &= (frames - start) % selection.step == 0
    if not keep.any():
        raise PointsError(f"'{source}': no frame in the selection --start {start} --end {selection.end} "
                          f"--step {selection.step} (the file has frames {int(frames.min())} to {int(frames.max())})")
    return points.loc[keep].reset_index(drop=True)


def _analyze_model_params(params_path):
    """Model parameters from a TOML file (MODEL's reader), or None for Appendix A's."""
    if params_path is None:
        return None
    return read_model_params(params_path)


def _heading_error_summary(kinematics, heading_ref_deg: float) -> dict:
    """Wrapped heading error against a reference (Eq. 3.1, the short way round), in degrees."""
    heading = kinematics["heading_rad"].to_numpy(float)
    error_rad = np.angle(np.exp(1j * (heading - np.radians(heading_ref_deg))))
    error_rad = error_rad[np.isfinite(error_rad)]
    if error_rad.size == 0:
        return {"heading_ref_deg": heading_ref_deg, "heading_error_rms_deg": float("nan"),
                "heading_error_final_deg": float("nan")}
    last_quarter = error_rad[-max(1, error_rad.size // 4):]
    return {"heading_ref_deg": heading_ref_deg,
            "heading_error_rms_deg": float(np.degrees(np.sqrt(np.mean(error_rad ** 2)))),
            "heading_error_final_deg": float(np.degrees(np.mean(last_quarter)))}


def _flow_vector(kin_summary: dict):
    """The water's velocity ``(ux, uy)``, m/s, from the kinematics summary; None in still water."""
    speed = kin_summary.get("flow_speed_m_per_s") or 0.0
    direction = kin_summary.get("flow_direction_deg", math.nan)
    if not speed > 0 or not math.isfinite(direction):
        return None
    return speed * math.cos(math.radians(direction)), speed * math.sin(math.radians(direction))


@dataclasses.dataclass(frozen=True)
class _AnalyzeInput:
    """The points to analyse and where they came from."""

    points: object  # DataFrame with the points.csv columns, time_s from frame / fps
    points_format: str  # 'fishtrack', 'deeplabcut' or 'tracked'
    source: str  # the file named in messages
    fps: float  # frames/s
    video_info: object  # VideoInfo, or None without a video
    track_diagnostics: dict
    midlines: tuple | None = None  # (frame (n,), xy_px (n, S, 2)) of the analysed frames, snout first
    midlines_source: str | None = None  # the midlines.csv read, 'tracked', or None


def _check_analyze_options(video, points_path, out_dir: Path, selection: SelectionConfig,
                           kin_config: KinematicsConfig, bias, h1_m, h2_m, workers: int) -> None:
    """Refuse contradictory or invalid options before anything is read."""
    if video is None and points_path is None:
        raise UsageError("analyze needs a VIDEO, or --points FILE (with --fps and a calibration)")
    smoothing, lateral_method = kin_config.smoothing, kin_config.lateral_method
    if smoothing not in kin_mod.SMOOTHING_METHODS:
        raise UsageError(f"invalid --smoothing {smoothing!r}; must be one of {list(kin_mod.SMOOTHING_METHODS)}")
    if lateral_method not in kin_mod.LATERAL_METHODS:
        raise UsageError(f"invalid --lateral {lateral_method!r}; must be one of {list(kin_mod.LATERAL_METHODS)}")
    flume.check_flow(kin_config)
    if (h1_m is None) != (h2_m is None):
        raise UsageError("--h1 and --h2 go together; give both")
    if bias is not None and h1_m is not None:
        raise UsageError("give either --bias or --h1/--h2, not both")
    if selection.fps is not None and not (math.isfinite(selection.fps) and selection.fps > 0):
        raise UsageError(f"--fps must be a positive number, but got {selection.fps}")
    if workers is None or workers < 1:
        raise UsageError(f"--workers must be >= 1, but got {workers}")
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out '{out_dir}' is a file; expected a folder")


def _analyze_input(video, points_path, selection: SelectionConfig, calibration: CalibrationConfig,
                   track_config: TrackConfig, read_options: dict, progress: bool, workers: int,
                   checkpoint=None, checkpoint_every: int = 1000) -> _AnalyzeInput:
    """Read (or track) the points, find the frame rate, and set time_s = frame / fps."""
    video_info = None
    track_diagnostics: dict = {}
    fps = selection.fps
    field_kw = {"field": calibration.field} if calibration.field else {}
    if video is not None:
        with open_video(video, fps=selection.fps, **field_kw) as v:
            video_info = v.info(exact=False)
        if fps is None:
            fps = video_info.fps
    if fps is None or not (math.isfinite(fps) and fps > 0):
        if video is None:
            raise UsageError(f"analyze --points '{points_path}' without a VIDEO needs --fps (the frame rate "
                             f"of the points' frames)")
        raise UsageError(f"'{video}' has no frame rate; give --fps")
    midlines, midlines_source = None, None
    if points_path is not None:
        size = read_options.get("image_size_px")
        if size is None and video_info is not None:  # Tracker and DLTdv5-7 files need the frame size
            size = (video_info.width, video_info.height)
        points, points_format = _analyze_read_points(points_path, **{**read_options, "image_size_px": size},
                                                     fps=fps)
        source = str(points_path)
        points = _analyze_select(points, selection, source)
        midlines, midlines_source = _midlines_beside(points_path, points)
    else:
        tracked: list = []
        points = track_points(video, selection=selection, config=track_config, progress=progress,
                              workers=workers, diagnostics=track_diagnostics, midlines=tracked,
                              checkpoint=checkpoint, checkpoint_every=checkpoint_every, **field_kw)
        points_format = "tracked"
        source = str(video)
        if tracked:
            midlines, midlines_source = (tracked[0].frame, tracked[0].xy_px), "tracked"
    points = timed_points(points, fps, source)
    return _AnalyzeInput(points, points_format, source, float(fps), video_info, track_diagnostics, midlines,
                         midlines_source)


def _midlines_beside(points_path, points):
    """The midlines.csv in the points file's folder (``fishtrack track``'s), on the points' frames, or (None, None)."""
    path = Path(points_path).parent / MIDLINES_FILE
    if not path.is_file():
        return None, None
    frame, xy_px = read_midlines_csv(path)
    keep = np.isin(frame, points["frame"].to_numpy())
    return (frame[keep], xy_px[keep]), str(path)


def _first_frame_width_known(points) -> bool:
    """Whether the first frame with head, mid and tail has a width: the 2007 script's scale."""
    if "width_px" not in points or any(c not in points for c in POINT_COORD_COLUMNS):
        return "width_px" in points  # compute_legacy names the missing columns
    complete = np.all(np.isfinite(points[list(POINT_COORD_COLUMNS)].to_numpy(float)), axis=1)
    widths = points["width_px"].to_numpy(float)[complete]
    return bool(widths.size) and math.isfinite(widths[0]) and widths[0] > 0


def _analyze_legacy(points, *, fps: float, step: int, calibration: CalibrationConfig, cal, source: str) -> dict:
    """The 2007 script's own numbers; ``{"error": ...}`` (and a warning) when they cannot be had.

    The script scales by the first frame's width; with a calibration other than the
    body width, the legacy numbers use fishtrack's scale instead, and so do they when
    the first frame has no width.
    """
    legacy_scale = None if calibration.method == "body-width" else cal.px_per_m
    if legacy_scale is None and not _first_frame_width_known(points):
        legacy_scale = cal.px_per_m
        scale_source = "fishtrack calibration (no width in the first frame)"
    else:
        scale_source = None
    try:
        legacy = legacy_mod.compute_legacy(points, fps=fps, step=step, body_width_m=calibration.body_width_m,
                                           scale_px_per_m=legacy_scale, source=source)
    except PointsError as exc:
        warnings.warn(f"legacy (2007 script) numbers not computed: {exc}")
        return {"error": str(exc)}
    if scale_source is not None:
        legacy["scaleFactor_source"] = scale_source
    return legacy


def _image_size_text(image_size_px) -> str | None:
    """`image_size_px` as run-file text ``WIDTHxHEIGHT``, None when not given."""
    size = parse_image_size(image_size_px)
    return None if size is None else f"{size[0]}x{size[1]}"


def _bodyparts_text(bodypart_map) -> str | None:
    """`bodypart_map` (text or dict) as run-file text ``head=NAME,...``, None when not given."""
    if not bodypart_map:
        return None
    if isinstance(bodypart_map, dict):
        return ",".join(f"{k}={v}" for k, v in bodypart_map.items())
    return str(bodypart_map)


def _overlay_path(out_dir: Path, overlay: bool, video, calibration: CalibrationConfig) -> Path | None:
    """Where ``--overlay`` writes (``overlay.mp4``, or ``overlay.avi`` without mp4v), None without it."""
    if not overlay:
        return None
    if video is None:
        raise UsageError("--overlay draws the points on the video; give the VIDEO")
    if calibration.field:
        raise UsageError("--overlay cannot draw one field's points on the full frames; drop --overlay or --field")
    return overlay_codec(out_dir / "overlay.mp4")[0]


def _analyze_config(selection, calibration, track_config, kin_config, *, bias, h1_m, h2_m, params_path,
                    make_report, self_contained, heading_ref_deg, overlay: bool = False,
                    reading: PointsConfig = PointsConfig()) -> dict:
    """The options of the run, in the run-file layout (``--config summary.json`` repeats the run)."""
    model = ModelConfig(bias=bias, h1_m=h1_m, h2_m=h2_m, heading_ref_deg=heading_ref_deg,
                        params_path=str(params_path) if params_path is not None else None)
    return run_config_to_dict({"selection": selection, "calibration": calibration, "points": reading,
                               "track": track_config,
                               "kinematics": kin_config, "model": model,
                               "report": ReportConfig(make_report=make_report, self_contained=self_contained,
                                                         overlay=overlay)})


def _analyze_summary(inp: _AnalyzeInput, *, cal, kin_df, kin_summary: dict, legacy: dict, model_summary: dict,
                     comparison, config: dict, name: str, video, points_path, heading_ref_deg,
                     overlay_name: str | None = None) -> dict:
    """summary.json: the contract's keys first, then the rest of the kinematics, model, inputs and provenance."""
    summary = {key: kin_summary.get(key, math.nan) for key in SUMMARY_KEYS}
    if heading_ref_deg is not None:
        summary.update(_heading_error_summary(kin_df, float(heading_ref_deg)))
    summary["px_per_m"] = cal.px_per_m
    summary.update({k: v for k, v in kin_summary.items() if k not in summary})
    summary.update(model_summary)
    if inp.points_format == "tracked":  # processes that tracked the points (chunks of --workers)
        summary["track_workers"] = int(inp.track_diagnostics.get("workers", 1))
    summary.update({
        "trial_name": name,
        "calibration": cal.to_dict(),
        "px_per_m_spread": cal.px_per_m_spread,
        "legacy_turnRad": legacy.get("turnRad", math.nan),
        "legacy_totalDist_m": legacy.get("totalDist", math.nan),
        "inputs": {"video": str(video) if video is not None else None,
                   "points": str(points_path) if points_path is not None else None,
                   "points_format": inp.points_format, "midlines": inp.midlines_source},
        "video_info": inp.video_info.to_dict() if inp.video_info is not None else None,
        "config": config,
        **provenance(),
        "outputs": list(ANALYZE_OUTPUTS) + ([MIDLINES_FILE] if inp.midlines is not None else [])
                   + ([overlay_name] if overlay_name else []),
    })
    if comparison is not None:
        summary["model"] = model_summary
    return summary


#: memory `run_analyze` needs: a fixed part and a part per frame (kinematics, model,
#: intervals: all in memory), from its peak RSS at 20,000 and 100,000 frames
#: (484 and 1,306 MB, docs/reliability.md)
ANALYZE_BASE_BYTES = 279_000_000
ANALYZE_BYTES_PER_FRAME = 10_300
#: frames above which `run_analyze` says what it will need
ANALYZE_WARN_FRAMES = 500_000


def _available_bytes() -> float | None:
    """The memory the system can still give (``MemAvailable``, Linux), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _warn_memory(inp, available=None) -> None:
    """One warning line when the analysis of this many frames needs gigabytes of memory:
    how much, and whether the system has it (`available` bytes; default `_available_bytes`)."""
    n = len(inp.points)
    if n <= ANALYZE_WARN_FRAMES:
        return
    need = ANALYZE_BASE_BYTES + n * ANALYZE_BYTES_PER_FRAME
    available = _available_bytes() if available is None else available
    fits = ("" if available is None else f", more than the {available / 1e9:.1f} GB available: analyse it in parts "
            f"(--start/--end)" if need > available else f" of the {available / 1e9:.1f} GB available")
    warnings.warn(f"'{inp.source}': analysing {n} frames needs about {need / 1e9:.1f} GB of memory "
                  f"({ANALYZE_BASE_BYTES / 1e6:.0f} MB and {ANALYZE_BYTES_PER_FRAME / 1000:.1f} KB a frame: the "
                  f"kinematics, model and intervals are held whole){fits}; `fishtrack track` alone runs in "
                  f"bounded memory")


def run_analyze(video=None, *, out_dir, points_path=None, selection: SelectionConfig = SelectionConfig(),
                calibration: CalibrationConfig = CalibrationConfig(), bias=None, h1_m=None, h2_m=None,
                params_path=None, make_report: bool = True, self_contained: bool = False,
                smoothing: str = "auto", lateral_method: str = "auto", bodypart_map=None, min_likelihood=None,
                individual=None, camera=None, dltdv_origin=None, image_size_px=None, trial_name=None,
                progress: bool = False, kinematics_config=None,
                heading_ref_deg=None, workers: int = 1, track_config: TrackConfig | None = None,
                overlay: bool = False, resume: bool = True, checkpoint_every: int = 1000) -> Path:
    """Points -> calibration -> kinematics (+ legacy numbers, model comparison) -> files + report.

    Points come from `points_path` (fishtrack points.csv, a DeepLabCut CSV or ``.h5``
    or a movement ``.nc``: see `fishtrack.io.formats`; bodyparts by name or
    `bodypart_map`, points below `min_likelihood` (default 0.6) missing, `individual`
    picks the animal of a multi-animal file; `camera`, `dltdv_origin` and `image_size_px`
    (default: the video's) for DLTdv and Tracker files) or, without it, from tracking `video`
    (`track_points`). Without a video, ``selection.fps`` is required. Everything is
    computed and checked before the first file is written, and every file is written
    atomically, so a bad input leaves `out_dir` as it was.

    Writes into `out_dir`: ``points.csv``, ``kinematics.csv``, ``summary.json``,
    ``legacy.json``, ``legacy_data.txt`` (the 2007 script's data file, 8 columns),
    ``points_dlc.csv`` (DeepLabCut layout: a row for every frame from 0 to the last
    analysed, empty where not analysed) and, unless ``make_report=False``,
    ``report.html`` with ``figures/``. Returns `out_dir`.

    ``heading_ref_deg`` (a closed-loop trial's reference heading, world degrees CCW from
    +x) adds ``heading_ref_deg``, ``heading_error_rms_deg`` and
    ``heading_error_final_deg`` (the wrapped error, Eq. 3.1, RMS over the trial and mean
    over its last quarter; heading minus reference, + = left of it) to the summary, and
    the heading-vs-reference figure.

    ``overlay=True`` (needs `video`) also writes ``overlay.mp4`` (`fishtrack.app.overlay`:
    the analysed frames with their points drawn; ``overlay.avi``, MJPG, when OpenCV
    cannot write mp4v) and shows a few of its frames in the report.

    Tracking a video (in one process or in chunks) saves checkpoints in ``out_dir/track.checkpoint``
    every `checkpoint_every` frames (0: never) and goes on from them when run again, as
    `fishtrack.app.track.run_track` does (`resume` False: start again); the folder is
    deleted once every output is written.
    """
    out_dir = Path(out_dir)
    kin_config = kinematics_config or KinematicsConfig(smoothing=smoothing, lateral_method=lateral_method)
    _check_analyze_options(video, points_path, out_dir, selection, kin_config, bias, h1_m, h2_m, workers)
    overlay_path = _overlay_path(out_dir, overlay, video, calibration)
    track_config = track_config or TrackConfig()
    with_model = bias is not None or h1_m is not None
    params = _analyze_model_params(params_path) if with_model else None
    read_options = {"bodypart_map": bodypart_map, "min_likelihood": dlc.check_min_likelihood(min_likelihood),
                    "individual": individual, "camera": camera, "dltdv_origin": dltdv_origin,
                    "image_size_px": parse_image_size(image_size_px)}
    checkpoint = None
    if video is not None and points_path is None:
        checkpoint, workers = checkpoint_for(video, out_dir, selection=selection, config=track_config,
                                             field=calibration.field, resume=resume,
                                             checkpoint_every=checkpoint_every, workers=workers)
    inp = _analyze_input(video, points_path, selection, calibration, track_config, read_options, progress, workers,
                         checkpoint=checkpoint, checkpoint_every=int(checkpoint_every) or 1)

    _warn_memory(inp)
    # -- analysis (nothing is written until all of it has worked) ---------------------------
    cal = calibrate.compute_calibration(inp.points, calibration, source=inp.source)
    world = calibrate.points_to_world(inp.points, cal)
    kin_df, kin_summary = kin_mod.compute_kinematics(world, fps=inp.fps, body_length_m=calibration.body_length_m,
                                                     config=kin_config, source=inp.source)
    kin_summary.update(body_wave_summary(inp.midlines, cal, fps=inp.fps, body_length_m=calibration.body_length_m,
                                         summary=kin_summary))
    step = int(kin_summary.get("frame_step", selection.step or 1))
    legacy = _analyze_legacy(inp.points, fps=inp.fps, step=step, calibration=calibration, cal=cal,
                             source=inp.source)
    comparison, model_summary = None, {}
    if with_model:
        model_inputs = dict(bias=bias, h1_m=h1_m, h2_m=h2_m, params=params,
                            flow_velocity_m_per_s=_flow_vector(kin_summary))
        comparison = compare_mod.compare_with_model(kin_df, **model_inputs)
        model_summary = dict(comparison.summary)
        if kin_config.intervals:
            interval = error_interval.rms_error_interval(kin_df, kin_summary, model_summary["model_rms_error_pct"],
                                                         seed=kin_config.ci_seed, **model_inputs)
            kin_summary.setdefault("ci95_missing", {}).update(interval.pop("ci95_missing", {}))
            model_summary.update(interval)
    config = _analyze_config(selection, calibration, track_config, kin_config, bias=bias, h1_m=h1_m, h2_m=h2_m,
                             params_path=params_path, make_report=make_report, self_contained=self_contained,
                             overlay=overlay, heading_ref_deg=heading_ref_deg,
                             reading=PointsConfig(bodyparts=_bodyparts_text(bodypart_map),
                                                  min_likelihood=read_options["min_likelihood"],
                                                  individual=individual, camera=camera, dltdv_origin=dltdv_origin,
                                                  image_size_px=_image_size_text(image_size_px)))
    name = trial_name or Path(video if video is not None else points_path).stem
    summary = _analyze_summary(inp, cal=cal, kin_df=kin_df, kin_summary=kin_summary, legacy=legacy,
                               model_summary=model_summary, comparison=comparison, config=config, name=name,
                               video=video, points_path=points_path, heading_ref_deg=heading_ref_deg,
                               overlay_name=overlay_path.name if overlay_path else None)
    points_out = inp.points[list(POINT_COLUMNS)]
    ordered = list(KINEMATICS_COLUMNS) + [c for c in kin_df.columns if c not in KINEMATICS_COLUMNS]
    legacy_json = dict(legacy)
    legacy_json["notes"] = legacy_mod.__doc__.split("\n\n")[0].replace("\n", " ")

    # -- outputs ----------------------------------------------------------------------------
    write_csv(points_out, out_dir / "points.csv")
    write_csv(kin_df[ordered], out_dir / "kinematics.csv", float_format="%.9g")
    write_json(legacy_json, out_dir / "legacy.json")
    write_text(legacy_mod.format_legacy_data(legacy) if "dataM" in legacy else "", out_dir / "legacy_data.txt")
    write_text(dlc.format_dlc_csv(points_out), out_dir / "points_dlc.csv")
    if inp.midlines is not None:
        times = dict(zip(points_out["frame"].to_numpy(), points_out["time_s"].to_numpy(float)))
        write_midlines_csv(*inp.midlines, out_dir / MIDLINES_FILE,
                           time_s=[times.get(f, math.nan) for f in inp.midlines[0]])
    write_json(summary, out_dir / "summary.json")
    if overlay_path is not None:
        run_overlay(video, points=points_out, points_path=inp.source, out=overlay_path,
                    selection=dataclasses.replace(selection, fps=inp.fps), progress=progress)
    if make_report:
        report.write_trial_report(out_dir, points=points_out, kinematics=kin_df[ordered], summary=summary,
                                  config=config, video_info=inp.video_info, video_path=video,
                                  comparison=comparison, legacy=legacy, self_contained=self_contained,
                                  overlay_name=overlay_path.name if overlay_path else None)
    if checkpoint is not None:
        checkpoint.remove()
    return out_dir
