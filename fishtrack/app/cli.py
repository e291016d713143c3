"""The ``fishtrack`` command line: argparse subcommands, thin.

Each subcommand parses its options and calls the run function of its `fishtrack.app` module.
Errors print one line on stderr and exit 1 (bad data) or 2 (bad usage); a traceback
only with ``--debug``. Warnings print as one ``warning:`` line each.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import warnings
from pathlib import Path

from fishtrack import __version__
from fishtrack.config import (
    CalibrationConfig,
    KinematicsConfig,
    ModelConfig,
    PointsConfig,
    ReportConfig,
    SelectionConfig,
    read_run_tables,
    run_config_from_tables,
)
from fishtrack.errors import ConfigError, FishtrackError, OptionError, UsageError
from fishtrack.schema import DEFAULT_BODY_LENGTH_M, DEFAULT_BODY_WIDTH_M


class _Parser(argparse.ArgumentParser):
    """argparse that keeps its error to one line (exit 2)."""

    def error(self, message):
        self.exit(2, f"fishtrack {self.prog.split(' ', 1)[-1]}: error: {message}\n"
                     if " " in self.prog else f"fishtrack: error: {message}\n")


def _progress(args=None) -> bool:
    """Progress bars only on a terminal (they go to stderr), and not with ``--quiet``."""
    return sys.stderr.isatty() and not getattr(args, "quiet", False)


def _say(args, *lines: str) -> None:
    """What a command did, on stdout, terminal or not (scripts and batch logs read it); not with --quiet."""
    if getattr(args, "quiet", False):
        return
    for line in lines:
        print(line, flush=True)


def _figure(value, fmt: str, unit: str) -> str:
    """One headline figure: NaN / missing values as 'n/a', never as 'nan m'."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return "n/a"
    return f"{number:{fmt}} {unit}" if math.isfinite(number) else "n/a"


def _add_quiet(p):
    # SUPPRESS: the subcommand's flag must not reset a `fishtrack --quiet COMMAND` given before it
    p.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                   help="print nothing on success (errors and warnings still go to stderr)")


# -- shared option groups ---------------------------------------------------------
def _add_selection(p):
    g = p.add_argument_group("frame selection (0-based, --end inclusive)")
    g.add_argument("--start", type=int, default=0, help="first frame (default 0)")
    g.add_argument("--end", type=int, default=None, help="last frame, inclusive (default: the last)")
    g.add_argument("--step", type=int, default=1, help="use every STEP-th frame (the 2007 'interval'; default 1)")
    g.add_argument("--fps", type=float, default=None,
                   help="frame rate, overriding the container's (required for image sequences)")


def _given(args, dest: str) -> bool:
    """Whether option `dest` was typed on the command line (not a default)."""
    return dest in getattr(args, "given", ()) or (not hasattr(args, "given") and hasattr(args, dest))


def _file_options(args) -> dict:
    """``{section: options object}`` of ``--config FILE`` (read once), else {}."""
    if getattr(args, "config", None) is None:
        return {}
    if not hasattr(args, "file_options"):
        args.file_tables = read_run_tables(args.config)
        args.file_options = run_config_from_tables(args.file_tables, source=str(args.config))
    return args.file_options


def _overridden(args, base, flags: dict):
    """`base` with the fields whose flags were given set from them (``{field: dest}``)."""
    changes = {name: getattr(args, dest) for name, dest in flags.items() if _given(args, dest)}
    return dataclasses.replace(base, **changes) if changes else base


def _selection(args) -> SelectionConfig:
    base = _file_options(args).get("selection", SelectionConfig())
    return _overridden(args, base, {"start": "start", "end": "end", "step": "step", "fps": "fps"})


def _ref_segment(text):
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X1,Y1,X2,Y2 in pixels, but got {text!r}") from None
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected 4 numbers X1,Y1,X2,Y2, but got {len(values)}")
    return values


def _fraction(text):
    try:
        if "/" in text:
            num, den = text.split("/")
            return float(num) / float(den)
        return float(text)
    except (ValueError, ZeroDivisionError):
        raise argparse.ArgumentTypeError(f"expected a number or a ratio such as 10/11, but got {text!r}") from None


def _add_calibration(p):
    g = p.add_argument_group("calibration (pixels to metres)")
    g.add_argument("--body-width-m", type=float, default=None,
                   help=f"true body width at its widest, m (default {DEFAULT_BODY_WIDTH_M}, the 2-inch prototypes)")
    g.add_argument("--body-length-m", type=float, default=None,
                   help=f"true body length, m (default {DEFAULT_BODY_LENGTH_M}, the script's 10 inches); "
                        "with --calibrate body-length it also sets the scale")
    g.add_argument("--scale-px-per-m", type=float, default=None, help="a known scale, pixels per metre")
    g.add_argument("--ref-segment", type=_ref_segment, default=None, metavar="X1,Y1,X2,Y2",
                   help="two image points (px) a known distance apart (with --ref-length-m)")
    g.add_argument("--ref-length-m", type=float, default=None, help="true length of --ref-segment, m")
    g.add_argument("--calibrate", choices=("body-width", "body-length", "scale", "ref-segment"), default=None,
                   help="which calibration to use (default: the one implied by the options given, else body-width)")
    g.add_argument("--pixel-aspect", type=_fraction, default=1.0,
                   help="pixel width / height, e.g. 10/11 for NTSC DV (default 1)")
    g.add_argument("--field", choices=("top", "bottom"), default=None,
                   help="analyse one field of interlaced video: half-height frames at the same rate, "
                        "each row two lines tall")


_CALIBRATION_FLAGS = {"body_width_m": "body_width_m", "body_length_m": "body_length_m",
                      "scale_px_per_m": "scale_px_per_m", "ref_segment_px": "ref_segment",
                      "ref_length_m": "ref_length_m", "method": "calibrate", "pixel_aspect": "pixel_aspect",
                      "field": "field"}


def _calibration(args) -> CalibrationConfig:
    """The calibration: --config's [calibration], then the flags given; the method implied if not named."""
    from_file = _file_options(args).get("calibration")
    cal = _overridden(args, from_file or CalibrationConfig(), _CALIBRATION_FLAGS)

    def spell(field):  # as the user gave it: the flag, or the run file's key
        dest = _CALIBRATION_FLAGS[field]
        if _given(args, dest) or from_file is None:
            return f"--{dest.replace('_', '-')}"
        return f"'{args.config}': calibration.{field}"

    for name in ("body_width_m", "body_length_m", "scale_px_per_m", "ref_length_m", "pixel_aspect"):
        value = getattr(cal, name)
        if value is not None and not value > 0:
            error = UsageError if spell(name).startswith("--") else ConfigError  # a flag, or the file's data
            raise error(f"{spell(name)} must be positive, but got {value}")
    method_named = _given(args, "calibrate") or "method" in getattr(args, "file_tables", {}).get("calibration", {})
    method = cal.method
    if not method_named:
        if cal.scale_px_per_m is not None:
            method = "scale"
        elif cal.ref_segment_px is not None or cal.ref_length_m is not None:
            method = "ref-segment"
    if method == "ref-segment" and (cal.ref_segment_px is None or cal.ref_length_m is None):
        raise UsageError(f"{spell('ref_segment_px')} and {spell('ref_length_m')} go together; give both")
    if method == "scale" and cal.scale_px_per_m is None:
        raise UsageError(f"calibration method 'scale' needs {spell('scale_px_per_m')}")
    return dataclasses.replace(cal, method=method)


def _kinematics(args) -> KinematicsConfig:
    base = _file_options(args).get("kinematics", KinematicsConfig())
    return _overridden(args, base, {"smoothing": "smoothing", "lateral_method": "lateral",
                                    "flow_speed_m_per_s": "flow_speed_m_per_s",
                                    "flow_direction_deg": "flow_direction_deg"})


def _model(args) -> ModelConfig:
    """The model comparison: --config's [model], then the flags given (--bias replaces a file's h1/h2)."""
    base = _file_options(args).get("model", ModelConfig())
    if _given(args, "bias"):
        base = dataclasses.replace(base, h1_m=None, h2_m=None)
    if _given(args, "h1") or _given(args, "h2"):
        base = dataclasses.replace(base, bias=None)
    return _overridden(args, base, {"bias": "bias", "h1_m": "h1", "h2_m": "h2", "params_path": "params",
                                    "heading_ref_deg": "heading_ref"})


def _report(args) -> ReportConfig:
    base = _file_options(args).get("report", ReportConfig())
    if _given(args, "no_report"):
        base = dataclasses.replace(base, make_report=not args.no_report)
    return _overridden(args, base, {"self_contained": "self_contained", "overlay": "overlay"})


def _points_reading(args) -> PointsConfig:
    """How points files of other tools are read: --config's [points], then the flags given."""
    base = _file_options(args).get("points", PointsConfig())
    return _overridden(args, base, {"bodyparts": "bodyparts", "min_likelihood": "min_likelihood",
                                    "individual": "individual", "camera": "camera", "dltdv_origin": "dltdv_origin",
                                    "image_size_px": "image_size"})


def _points_reading_kwargs(reading: PointsConfig) -> dict:
    """`reading` as the keyword arguments of `run_overlay` and `run_export_training`."""
    return {"bodypart_map": reading.bodyparts, "min_likelihood": reading.min_likelihood,
            "individual": reading.individual, "camera": reading.camera, "dltdv_origin": reading.dltdv_origin,
            "image_size_px": reading.image_size_px}


def _add_config(p, sections: str):
    p.add_argument("--config", default=None, metavar="RUN.toml",
                   help=f"options from a run file (sections {sections}), or an earlier run's summary.json / "
                        "track.json to repeat it; flags given override it")


def _threshold(text):
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or a number, but got {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a threshold >= 0, but got {value}")
    return value


# -- subcommands ---------------------------------------------------------------------
def _cmd_info(args):
    from fishtrack.app import frames  # this command's stages only (start-up time)

    info = frames.run_info(args.video, fps=args.fps, field=args.field)
    if args.json:
        # NaN (no frame rate for an image sequence without --fps) as JSON null
        values = {k: None if isinstance(v, float) and v != v else v for k, v in info.to_dict().items()}
        print(json.dumps(values, indent=2))
    else:
        for key, value in info.to_dict().items():
            print(f"{key:>18}: {value}")


def _add_info(sub):
    p = sub.add_parser("info", help="describe a video or image sequence")
    p.add_argument("video")
    p.add_argument("--fps", type=float, default=None, help="frame rate, overriding the container's")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--field", choices=("top", "bottom"), default=None,
                   help="describe one field of interlaced video (rows 0,2,4,... or 1,3,5,...: half the height)")
    p.set_defaults(func=_cmd_info)


def _cmd_edges(args):
    from fishtrack.app import frames  # this command's stages only (start-up time)

    if args.sigma <= 0:
        raise UsageError(f"--sigma must be positive, but got {args.sigma}")
    image_path = frames.run_edges(args.video, frame_idx=args.frame, out=args.out, sigma=args.sigma,
                       threshold=args.threshold, fps=args.fps, trajectory_map=args.trajectory_map,
                       selection=_selection(args) if args.trajectory_map else None, field=args.field)
    _say(args, f"fishtrack edges: wrote {image_path}")


def _add_edges(sub):
    p = sub.add_parser("edges", help="MATLAB edge(I,'log') of one frame, or the trajectory map of many")
    p.add_argument("video")
    p.add_argument("--frame", type=int, default=0, help="0-based frame index (default 0)")
    p.add_argument("--out", required=True, help="output PNG (edges white on black)")
    p.add_argument("--sigma", type=float, default=2.0, help="LoG sigma, px (default 2)")
    p.add_argument("--threshold", type=_threshold, default=None, help="'auto' (default) or a value")
    p.add_argument("--trajectory-map", action="store_true",
                   help="sum the edge maps of the selected frames (the 2007 imlincomb map) instead of one frame")
    p.add_argument("--field", choices=("top", "bottom"), default=None,
                   help="use one field of interlaced video (rows 0,2,4,... or 1,3,5,...: half the height)")
    _add_selection(p)
    _add_quiet(p)
    p.set_defaults(func=_cmd_edges)


def _add_resume(p):
    p.add_argument("--checkpoint-every", type=int, default=1000, metavar="N",
                   help="save the tracking's progress in OUT/track.checkpoint every N frames (default 1000; "
                        "0: never); the same command run again goes on from it")
    p.add_argument("--no-resume", dest="resume", action="store_false",
                   help="track from the first frame, deleting a checkpoint left in OUT")


def _cmd_track(args):
    from fishtrack.app import track as track_app  # this command's stages only (start-up time)

    points_path = track_app.run_track(args.video, out_dir=args.out, selection=_selection(args),
                                     calibration=_calibration(args), progress=_progress(args), workers=args.workers,
                                     config=_file_options(args).get("track"), resume=args.resume,
                                     checkpoint_every=args.checkpoint_every, check_frames=args.check_frames)
    tracker = json.loads((Path(args.out) / "track.json").read_text()).get("tracker", {})
    _say(args, f"fishtrack track: wrote {points_path} ({tracker.get('n_frames', '?')} frames, "
               f"{tracker.get('n_frames_missing', 0)} without a fish) and {Path(args.out) / 'track.json'}")


def _add_track(sub):
    p = sub.add_parser("track", help="find head, mid and tail automatically -> OUT/points.csv")
    p.add_argument("video")
    p.add_argument("--out", required=True, help="output folder")
    _add_selection(p)
    _add_calibration(p)
    p.add_argument("--workers", type=int, default=1,
                   help="processes: long selections are split into this many chunks (default 1)")
    _add_resume(p)
    p.add_argument("--no-frame-check", dest="check_frames", action="store_false",
                   help="do not check frames for damaged data (MJPG; other codecs with PyAV) (faster; a damaged "
                        "frame then gets points from FFmpeg's concealed picture)")
    _add_config(p, "[selection], [calibration], [track]")
    _add_quiet(p)
    p.set_defaults(func=_cmd_track)


def _cmd_pick(args):
    from fishtrack.app import track as track_app  # this command's stages only (start-up time)

    server = track_app.run_pick(args.video, points_path=args.points, selection=_selection(args), port=args.port,
                               open_browser=not args.no_browser)
    done, total = server.session.state.progress()
    print(f"fishtrack pick: {done} of {total} frames done in '{args.points}'", flush=True)
    print(f"fishtrack pick: open {server.url}", flush=True)
    print("fishtrack pick: every click is saved at once; press Ctrl-C to stop", flush=True)

    def _stop(signum, frame):  # `kill PID` stops as cleanly as Ctrl-C
        raise KeyboardInterrupt

    import signal

    signal.signal(signal.SIGTERM, _stop)
    try:
        server.serve()
    except KeyboardInterrupt:
        done, total = server.session.state.progress()
        print(f"fishtrack pick: stopped; {done} of {total} frames done, saved in '{args.points}'", flush=True)


def _add_pick(sub):
    p = sub.add_parser("pick", help="digitize head / mid / tail by hand in a local web page")
    p.add_argument("video")
    p.add_argument("--points", required=True, help="points CSV to write (resumed when it exists)")
    _add_selection(p)
    p.add_argument("--port", type=int, default=0,
                   help="port on 127.0.0.1 (default: one derived from the points file, so a restart keeps the "
                        "browser's unsent clicks; a free one when that is taken)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser; just print the URL")
    p.set_defaults(func=_cmd_pick)


def _cmd_analyze(args):
    from fishtrack.app import analyze as analyze_app  # this command's stages only (start-up time)

    model, report, reading = _model(args), _report(args), _points_reading(args)
    out_dir = analyze_app.run_analyze(
        args.video, out_dir=args.out, points_path=args.points, selection=_selection(args),
        calibration=_calibration(args), bias=model.bias, h1_m=model.h1_m, h2_m=model.h2_m,
        params_path=model.params_path, make_report=report.make_report, self_contained=report.self_contained,
        kinematics_config=_kinematics(args), track_config=_file_options(args).get("track"),
        bodypart_map=reading.bodyparts, min_likelihood=reading.min_likelihood, individual=reading.individual,
        camera=reading.camera, dltdv_origin=reading.dltdv_origin, image_size_px=reading.image_size_px,
        trial_name=args.trial_name, progress=_progress(args),
        heading_ref_deg=model.heading_ref_deg, workers=args.workers, overlay=report.overlay, resume=args.resume,
        checkpoint_every=args.checkpoint_every,
    )
    summary = json.loads((out_dir / "summary.json").read_text())
    main_output = out_dir / "report.html" if report.make_report else out_dir / "summary.json"
    headline = [
        f"distance {_figure(summary.get('distance_m'), '.3f', 'm')}",
        f"mean speed {_figure(summary.get('mean_speed_m_per_s'), '.3f', 'm/s')} "
        f"({_figure(summary.get('mean_speed_bl_per_s'), '.2f', 'body lengths/s')})",
        f"tail beat {_figure(summary.get('tail_beat_hz'), '.2f', 'Hz')}",
        f"tail amplitude {_figure(summary.get('tail_amplitude_m'), '.4f', 'm')}",
    ]
    if summary.get("flow_speed_m_per_s"):
        headline.append(f"speed through the water {_figure(summary.get('swimming_speed_m_per_s'), '.3f', 'm/s')}")
    if summary.get("body_wave") == "measured":
        headline.append(f"body wave {_figure(summary.get('body_wave_speed_m_per_s'), '.3f', 'm/s')}, "
                        f"wavelength {_figure(summary.get('body_wavelength_bl'), '.2f', 'body lengths')}")
    if "model_rms_error_pct" in summary:
        headline.append(f"model rms error {_figure(summary['model_rms_error_pct'], '.1f', '% of distance')}")
    overlay_files = [f for f in summary.get("outputs", []) if f.startswith("overlay.")]
    _say(args, f"fishtrack analyze: wrote {main_output} (points, kinematics and summary beside it in {out_dir}"
               + (f"; the overlay video {out_dir / overlay_files[0]}" if overlay_files else "") + ")",
         "  " + "; ".join(headline))


def _add_analyze(sub):
    p = sub.add_parser("analyze", help="points -> kinematics, model comparison and report")
    p.add_argument("video", nargs="?", default=None)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--points", default=None,
                   help="points file: points.csv, DeepLabCut .csv / .h5, movement .nc, SLEAP .slp / .h5, NWB "
                        ".nwb, DLTdv xypts.csv or a Tracker export; default: track the video")
    _add_points_reading(p, digitizers=True)
    _add_selection(p)
    _add_calibration(p)
    g = p.add_argument_group("model comparison")
    g.add_argument("--bias", type=float, default=None, help="the trial's tail bias B (runs the model)")
    g.add_argument("--h1", type=float, default=None, help="tail deflection H1, m (instead of --bias)")
    g.add_argument("--h2", type=float, default=None, help="tail deflection H2, m (instead of --bias)")
    g.add_argument("--params", default=None, help="model parameters TOML (default: the thesis's Appendix A)")
    g.add_argument("--heading-ref", type=float, default=None, metavar="DEG",
                   help="reference heading of a closed-loop trial, deg (world, CCW from +x): "
                        "adds the heading error to summary.json and the heading-vs-reference figure")
    g = p.add_argument_group("analysis")
    g.add_argument("--smoothing", default="auto", choices=("auto", "poly4", "butter", "spline"),
                   help="trajectory smoothing (default auto: poly4 for short clips, butter for long)")
    g.add_argument("--lateral", default="auto", choices=("auto", "path", "line"),
                   help="lateral deflection reference (default auto: path, or line from the body's mean axis "
                        "for a fish that does not travel)")
    g.add_argument("--flow-speed-m-per-s", type=float, default=None, metavar="U",
                   help="speed of the water in a flow tank, m/s: adds the speed through the water "
                        "(swimming_speed_m_per_s) and the Strouhal number; the model compares in the water's frame")
    g.add_argument("--flow-direction-deg", type=float, default=None, metavar="D",
                   help="where the water goes, world deg CCW from +x (default: against the fish's mean heading, "
                        "i.e. the water comes from ahead of the fish)")
    g.add_argument("--trial-name", default=None, help="title for figures (default: the video's name)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and figures")
    p.add_argument("--self-contained", action="store_true", help="inline the figures into report.html")
    p.add_argument("--overlay", action="store_true",
                   help="also write OUT/overlay.mp4, the points drawn on the video (needs VIDEO), with a preview "
                        "in the report")
    p.add_argument("--workers", type=int, default=1,
                   help="tracking processes: a long selection is split into this many chunks (default 1)")
    _add_resume(p)
    _add_config(p, "[selection], [calibration], [points], [track], [kinematics], [model], [report]")
    _add_quiet(p)
    p.set_defaults(func=_cmd_analyze)


def _add_points_reading(p, digitizers: bool = False):
    """The options for reading other tools' points files (`digitizers`: also DLTdv's and Tracker's)."""
    g = p.add_argument_group("DeepLabCut, SLEAP, movement, NWB, DLTdv and Tracker files" if digitizers
                             else "DeepLabCut, SLEAP, movement and NWB files")
    g.add_argument("--bodyparts", "--map", dest="bodyparts", default=None, metavar="head=NAME,mid=NAME,tail=NAME",
                   help="bodypart (keypoint) names for head, mid and tail (default: found by name)")
    g.add_argument("--min-likelihood", type=float, default=None, metavar="P",
                   help="points with a lower likelihood are missing, 0..1 (default 0.6, DeepLabCut's p-cutoff)")
    g.add_argument("--individual", default=None, metavar="NAME",
                   help="the animal (SLEAP: track; NWB: PoseEstimation) of a multi-animal file (needed when it "
                        "has more than one)")
    if not digitizers:
        return
    g.add_argument("--camera", type=int, default=None, metavar="N",
                   help="the camera of a multi-camera DLTdv xypts.csv (1, 2, ...)")
    g.add_argument("--dltdv-origin", default=None, choices=("top-left", "bottom-left"),
                   help="where a DLTdv file's (1, 1) is: top-left (DLTdv8, default) or bottom-left (DLTdv5-7)")
    g.add_argument("--image-size", default=None, metavar="WIDTHxHEIGHT",
                   help="the video's frame size in px, for Tracker exports and bottom-left DLTdv files (default: "
                        "the video's)")


def _cmd_convert(args):
    from fishtrack.app import convert as convert_app  # this command's stages only (start-up time)

    reading = _points_reading(args)
    out, n_frames = convert_app.run_convert(args.input, out=args.out, to=args.to, fps=args.fps,
                                            bodypart_map=reading.bodyparts, min_likelihood=reading.min_likelihood,
                                            individual=reading.individual, video=args.video, camera=reading.camera,
                                            dltdv_origin=reading.dltdv_origin, image_size_px=reading.image_size_px)
    _say(args, f"fishtrack convert: wrote {out} ({n_frames} frames)")


def _add_convert(sub):
    p = sub.add_parser("convert", help="convert points files: points.csv, DeepLabCut .csv / .h5, movement .nc, "
                                       "SLEAP .slp / .h5, NWB .nwb; DLTdv and Tracker files in")
    p.add_argument("input", metavar="IN", help="points.csv, DeepLabCut .csv / .h5, movement .nc, SLEAP .slp / "
                                               "analysis .h5, NWB .nwb, DLTdv xypts.csv, Tracker export")
    p.add_argument("--out", required=True, help="output file (.csv: points.csv, .h5: DeepLabCut, .analysis.h5: "
                                                "SLEAP analysis, .slp: SLEAP labels, .nc: movement, .nwb: NWB)")
    p.add_argument("--to", default=None, metavar="FORMAT",
                   help="output format: points, dlc-csv, dlc-h5, movement-nc, slp, sleap-h5 or nwb (default: from "
                        "the --out name)")
    p.add_argument("--video", default=None, help="the video of the points, referred to by SLEAP outputs (and whose "
                                                 "frame size Tracker and DLTdv5-7 inputs need)")
    p.add_argument("--fps", type=float, default=None,
                   help="frame rate, for times (time_s, movement's time, NWB timestamps) when the input has none")
    _add_points_reading(p, digitizers=True)
    _add_quiet(p)
    p.set_defaults(func=_cmd_convert)


def _cmd_overlay(args):
    from fishtrack.app import overlay as overlay_app  # this command's stages only (start-up time)

    reading = _points_reading(args)
    path, n_frames = overlay_app.run_overlay(args.video, points_path=args.points, out=args.out,
                                             selection=_selection(args), progress=_progress(args),
                                             **_points_reading_kwargs(reading))
    _say(args, f"fishtrack overlay: wrote {path} ({n_frames} frames)")


def _add_overlay(sub):
    p = sub.add_parser("overlay", help="the video with head, mid, tail and the body axis drawn -> OVERLAY.mp4")
    p.add_argument("video")
    p.add_argument("--points", required=True,
                   help="points file: points.csv, DeepLabCut .csv / .h5, movement .nc, SLEAP .slp / analysis .h5, "
                        "NWB .nwb, DLTdv xypts.csv or a Tracker export")
    p.add_argument("--out", required=True,
                   help="output video: .mp4 (MPEG-4; MJPG .avi instead when OpenCV lacks it) or .avi (MJPG)")
    _add_points_reading(p, digitizers=True)
    _add_selection(p)
    _add_quiet(p)
    p.set_defaults(func=_cmd_overlay)


def _cmd_export_training(args):
    from fishtrack.app import training  # this command's stages only (start-up time)

    out, n_frames = training.run_export_training(
        args.video, points_path=args.points, out=args.out, fmt=args.format, n=args.n, select=args.select,
        min_quality=args.min_quality, scorer=args.scorer, selection=_selection(args), seed=args.seed,
        **_points_reading_kwargs(_points_reading(args)))
    what = "DeepLabCut project (config.yaml, labeled-data/)" if args.format == "dlc" else "SLEAP labels.slp"
    _say(args, f"fishtrack export-training: wrote {out} ({what}, {n_frames} labelled frames)")


def _add_export_training(sub):
    from fishtrack.app.training import DEFAULT_MIN_QUALITY

    p = sub.add_parser("export-training", help="a labelled training set for DeepLabCut or SLEAP from the points")
    p.add_argument("video")
    p.add_argument("--points", required=True,
                   help="points file: points.csv, DeepLabCut .csv / .h5, movement .nc, SLEAP .slp / analysis .h5, "
                        "NWB .nwb, DLTdv xypts.csv or a Tracker export")
    p.add_argument("--out", required=True, help="a new (or empty) folder for the training set")
    p.add_argument("--format", required=True, choices=("dlc", "sleap"),
                   help="dlc: a DeepLabCut project with labeled-data; sleap: labels.slp (needs fishtrack[sleap])")
    p.add_argument("--n", type=int, default=200, help="frames to label (default 200)")
    p.add_argument("--select", choices=("uniform", "quality", "kmeans"), default="uniform",
                   help="how frames are chosen: spread evenly (default), lowest quality first, or varied "
                        "appearance by k-means (as DeepLabCut's extract_frames)")
    p.add_argument("--min-quality", type=float, default=DEFAULT_MIN_QUALITY,
                   help=f"automatic points need at least this quality to be labels, 0..1 (default "
                        f"{DEFAULT_MIN_QUALITY}); hand-picked points always count")
    p.add_argument("--scorer", default="fishtrack", help="DeepLabCut scorer name (default fishtrack)")
    p.add_argument("--seed", type=int, default=0, help="seed of the k-means selection (default 0)")
    _add_points_reading(p, digitizers=True)
    _add_selection(p)
    _add_quiet(p)
    p.set_defaults(func=_cmd_export_training)


def _cmd_simulate(args):
    from fishtrack.app import modelling  # this command's stages only (start-up time)

    if (args.h1 is None) != (args.h2 is None):
        raise UsageError("--h1 and --h2 go together; give both")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be positive, but got {args.duration}")
    if args.sample_hz is not None and not args.sample_hz > 0:
        raise UsageError(f"--sample-hz must be positive, but got {args.sample_hz}")
    if args.closed_loop and args.heading_ref is None:
        raise UsageError("--closed-loop needs --heading-ref DEG")
    if args.closed_loop and (args.bias is not None or args.h1 is not None):
        raise UsageError("--closed-loop sets the bias itself; drop --bias / --h1 --h2")
    if args.bias is not None and args.h1 is not None:
        raise UsageError("give either --bias or --h1/--h2, not both")
    if args.heading_ref is not None and not args.closed_loop:
        raise UsageError("--heading-ref needs --closed-loop")
    if not args.output_hz > 0:
        raise UsageError(f"--output-hz must be positive, but got {args.output_hz}")
    sim_path = modelling.run_simulate(
        out=args.out, bias=args.bias, h1_m=args.h1, h2_m=args.h2, duration_s=args.duration,
        closed_loop=args.closed_loop, heading_ref_deg=args.heading_ref, heading0_deg=args.heading0_deg,
        sample_hz=args.sample_hz, params_path=args.params, output_hz=args.output_hz,
    )
    import pandas as pd  # (only here: the other commands need not load it for their start-up)

    last = pd.read_csv(sim_path).iloc[-1]
    _say(args, f"fishtrack simulate: wrote {sim_path} ({_figure(last['time_s'], '.1f', 's')}; ends at "
               f"x {_figure(last['x_m'], '.3f', 'm')}, y {_figure(last['y_m'], '.3f', 'm')}, heading "
               f"{_figure(math.degrees(last['heading_rad']), '.1f', 'deg')})")


def _add_simulate(sub):
    p = sub.add_parser("simulate", help="simulate the swimmer model (open or closed loop) -> SIM.csv")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--bias", type=float, default=None, help="tail bias B (default 0)")
    p.add_argument("--h1", type=float, default=None, help="tail deflection H1, m")
    p.add_argument("--h2", type=float, default=None, help="tail deflection H2, m")
    p.add_argument("--duration", type=float, default=None, help="seconds (default 30)")
    p.add_argument("--closed-loop", action="store_true", help="compass heading control (Ch. 3)")
    p.add_argument("--heading-ref", type=float, default=None, help="reference heading, deg (world, CCW from +x)")
    p.add_argument("--heading0-deg", type=float, default=0.0, help="initial heading, deg (default 0)")
    p.add_argument("--sample-hz", type=float, default=None, help="compass rate, Hz (default 0.25, the prototype's)")
    p.add_argument("--output-hz", type=float, default=50.0, help="rows per second in SIM.csv (default 50)")
    p.add_argument("--params", default=None, help="model parameters TOML")
    _add_quiet(p)
    p.set_defaults(func=_cmd_simulate)


def _cmd_synth(args):
    from fishtrack.app import synthetic  # this command's stages only (start-up time)

    if args.list:
        import dataclasses

        from fishtrack.synth import scene as synth

        default = synth.SynthScene()
        print("presets (differences from the defaults):")
        for name, scene in synth.PRESETS.items():
            diff = {f.name: getattr(scene, f.name) for f in dataclasses.fields(scene)
                    if getattr(scene, f.name) != getattr(default, f.name)}
            print(f"  {name}: " + (", ".join(f"{k}={v}" for k, v in diff.items()) or "(defaults)"))
        print("options (--set KEY=VALUE) and defaults:")
        for f in dataclasses.fields(default):
            print(f"  {f.name}={getattr(default, f.name)}")
        return
    if args.out is None:
        raise UsageError("synth: expected an output video path (OUT.avi), or --list")
    video_path = synthetic.run_synth(args.out, preset=args.preset, seed=args.seed, options=args.set or [],
                                    bias=args.bias, progress=_progress(args))
    _, truth_csv, truth_json = synthetic.synth_outputs(video_path)
    _say(args, f"fishtrack synth: wrote {video_path}, with its ground truth in {truth_csv} and {truth_json}")


def _add_synth(sub):
    p = sub.add_parser("synth", help="render a synthetic swimming-fish video with exact ground truth")
    p.add_argument("out", nargs="?", default=None,
                   help="output video (.avi or .mp4), or a new folder (no suffix) of numbered stills; writes "
                        "OUT.truth.csv and OUT.truth.json beside it")
    p.add_argument("--list", action="store_true", help="list the presets and every scene option, then exit")
    p.add_argument("--preset", default="straight", help="scene preset (see `fishtrack synth --list`)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bias", type=float, default=None, help="tail bias B")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override one scene option, e.g. --set noise_std=4 (repeatable)")
    _add_quiet(p)
    p.set_defaults(func=_cmd_synth)


def _cmd_fit_model(args):
    from fishtrack.app import modelling  # this command's stages only (start-up time)

    factors = None
    if args.factors:
        factors = [f.strip() for f in args.factors.split(",") if f.strip()]
    result = modelling.run_fit_model(args.trials, out=args.out, params_path=args.params, factors=factors,
                                    holdout=args.holdout)
    lines = [f"fishtrack fit-model: wrote {args.out} (fitted on {len(result.fit_trials)} trial(s); "
             f"rms position residual {result.cost:.4f} m)"]
    lines += [f"  {name:>20} = {value:.4g} +/- {result.std[name]:.2g}" for name, value in result.factors.items()]
    lines += [f"  {label:>9}: {name}: rms error {pct:.2f} % of distance"
              for label, errors in (("fit", result.train), ("held out", result.heldout))
              for name, pct in errors.items()]
    _say(args, *lines)


def _add_fit_model(sub):
    p = sub.add_parser("fit-model", help="fit the model's correction factors to analysed trials")
    p.add_argument("trials", nargs="+", metavar="TRIAL_DIR", help="folders written by `analyze` with --bias")
    p.add_argument("--out", required=True, help="output MODEL.toml")
    p.add_argument("--params", default=None, help="starting parameters TOML")
    p.add_argument("--factors", default=None, metavar="NAME,...",
                   help="factors to fit: inertia, surge_drag, lateral_drag (= sway_drag and rot_drag together, "
                        "the thesis's C_Dj), sway_drag, rot_drag, rot_inertia, deflection "
                        "(default inertia,surge_drag,lateral_drag)")
    p.add_argument("--holdout", action="append", default=None, metavar="TRIAL_DIR",
                   help="a trial to judge but not fit (repeatable; default: leave-one-out cross-validation)")
    _add_quiet(p)
    p.set_defaults(func=_cmd_fit_model)


def _cmd_batch(args):
    from fishtrack.app import batch as batch_app  # this command's stages only (start-up time)

    unused = sorted(set(_file_options(args)) - {"selection", "calibration"})
    if unused:  # per-trial options come from the manifest; these sections would be ignored
        raise UsageError(f"batch reads [selection] and [calibration] from --config '{args.config}', "
                         f"not [{unused[0]}]; run analyze for each trial to use it")
    n_failed = batch_app.run_batch(args.videos, out_dir=args.out, workers=args.workers,
                                  scheduler=args.scheduler, manifest=args.manifest, force=args.force,
                                  selection=_selection(args), calibration=_calibration(args),
                                  progress=_progress(args), timeout_s=args.timeout_s,
                                  memory_limit_mb=args.max_memory_mb, make_report=not args.no_report)
    out_dir = Path(args.out)
    statuses = [t.get("status") for t in json.loads((out_dir / "batch.json").read_text())["trials"]]
    counts = ", ".join(f"{statuses.count(s)} {s}" for s in dict.fromkeys(statuses)) or "no trials"
    _say(args, f"fishtrack batch: {len(statuses)} trial(s) in {out_dir}: {counts}",
         f"  summary {out_dir / 'summary.html'}; status of each trial {out_dir / 'batch.json'}"
         + (f"; failures {out_dir / 'failures.json'}" if n_failed else ""))
    if n_failed:
        raise SystemExit(1)


def _add_batch(sub):
    p = sub.add_parser("batch", help="analyze many trials (local processes or a Dask cluster)")
    p.add_argument("videos", nargs="*", metavar="VIDEO")
    p.add_argument("--out", required=True, help="output folder: one sub-folder per trial + summary")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--manifest", default=None, help="CSV or TOML of per-trial options")
    p.add_argument("--force", action="store_true", help="redo trials whose outputs are complete")
    p.add_argument("--timeout-s", type=float, default=None,
                   help="give up on a trial after this many seconds (default 3600; 0: never)")
    p.add_argument("--max-memory-mb", type=float, default=None,
                   help="address-space limit of each local worker, MB (default: 80%% of RAM / workers; 0: none)")
    p.add_argument("--no-report", action="store_true", help="skip each trial's report.html (the summary is kept)")
    _add_selection(p)
    _add_calibration(p)
    _add_config(p, "[selection], [calibration]: the defaults under the manifest's per-trial values")
    _add_quiet(p)
    p.set_defaults(func=_cmd_batch)


def _cmd_report(args):
    from fishtrack.app import batch as batch_app  # this command's stages only (start-up time)

    html_path = Path(batch_app.run_report(args.trials, out=args.out))
    _say(args, f"fishtrack report: wrote {html_path} ({len(args.trials)} trial folder(s); "
               f"table {html_path.with_suffix('.csv')})")


def _add_report(sub):
    p = sub.add_parser("report", help="multi-trial summary of analysed trial folders")
    p.add_argument("trials", nargs="+", metavar="DIR")
    p.add_argument("--out", required=True, help="output SUMMARY.html")
    _add_quiet(p)
    p.set_defaults(func=_cmd_report)


def build_parser() -> argparse.ArgumentParser:
    """The ``fishtrack`` parser with every subcommand (each sets ``func``, the function that runs it)."""
    parser = _Parser(prog="fishtrack",
                     description="Kinematics of swimming fish and fish-like robots from top-view video.",
                     epilog="Run `fishtrack COMMAND --help` for the options of one command.")
    parser.add_argument("--version", action="version", version=f"fishtrack {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing on success (same as COMMAND --quiet)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for add in (_add_info, _add_edges, _add_track, _add_pick, _add_analyze, _add_convert, _add_overlay,
                _add_export_training, _add_simulate,
                _add_synth, _add_fit_model, _add_batch, _add_report):
        add(sub)
    return parser


def _given_dests(argv) -> set[str]:
    """The options typed in `argv`: parsed again with every default suppressed, only they remain."""
    parser = build_parser()
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for p in [parser, *(c for a in subparsers for c in a.choices.values())]:
        p._defaults.clear()
        for action in p._actions:
            if action.dest != "command":
                action.default = argparse.SUPPRESS
    return set(vars(parser.parse_args(argv))) - {"command"}


def _one_line(message) -> str:
    return " ".join(str(message).split())


#: The command-line flag of each options-object field (or stage-function parameter) that
#: stage code may name in an `OptionError` (fields without a flag are shown by name):
#: SelectionConfig, CalibrationConfig, KinematicsConfig's flow, the points readers'
#: `bodypart_map`, `min_likelihood`, `individual`, `camera`, `dltdv_origin` and
#: `image_size_px`, the format (`to`) of
#: `fishtrack.io.formats`, synth's
#: `parse_options(options)` and SynthScene's `trajectory` (given as ``--set``), and the
#: summary report's `out`.
OPTION_FLAGS = {"workers": "--workers", "start": "--start", "end": "--end", "step": "--step", "fps": "--fps",
                "field": "--field", "scale_px_per_m": "--scale-px-per-m", "ref_segment_px": "--ref-segment",
                "ref_length_m": "--ref-length-m", "method": "--calibrate", "body_width_m": "--body-width-m",
                "body_length_m": "--body-length-m", "pixel_aspect": "--pixel-aspect", "bodypart_map": "--bodyparts",
                "options": "--set", "trajectory": "--set trajectory", "out": "--out",
                "min_likelihood": "--min-likelihood", "individual": "--individual", "to": "--to",
                "camera": "--camera", "dltdv_origin": "--dltdv-origin", "image_size_px": "--image-size",
                "flow_speed_m_per_s": "--flow-speed-m-per-s", "flow_direction_deg": "--flow-direction-deg"}


def main(argv=None) -> int:
    """Run ``fishtrack ARGV``; return the exit status (0, 1 bad data, 2 bad usage, 130 interrupted)."""
    parser = build_parser()
    # --debug may come anywhere on the line
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    if debug:
        argv.remove("--debug")
    args = parser.parse_args(argv)
    args.given = _given_dests(argv)
    if args.command is None:
        parser.print_help()
        return 2
    logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING,
                        format="%(levelname)s: %(name)s: %(message)s")

    def show_warning(message, category, filename, lineno, file=None, line=None):
        print(f"fishtrack: warning: {_one_line(message)}", file=sys.stderr)

    warnings.showwarning = show_warning
    try:
        args.func(args)
    except FishtrackError as exc:
        if debug:
            raise
        # stage code names options by their field; the user typed flags
        message = exc.render(lambda field: OPTION_FLAGS.get(field, field)) if isinstance(exc, OptionError) else exc
        print(f"fishtrack {args.command}: error: {_one_line(message)}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"fishtrack {args.command}: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        if debug:
            raise
        print(f"fishtrack {args.command}: error: out of memory", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
