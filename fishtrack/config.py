"""Frozen dataclasses for every tunable, and TOML load / save.

One dataclass per stage. Every report records the configuration it ran with
(`config_to_dict`). TOML files are read with the standard library (`tomllib`); unknown
keys and values of the wrong type are errors that name the file and the key.
"""
from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from fishtrack.errors import ConfigError
from fishtrack.schema import DEFAULT_BODY_LENGTH_M, DEFAULT_BODY_WIDTH_M


@dataclass(frozen=True)
class SelectionConfig:
    """Which frames: 0-based, ``end`` inclusive; ``step`` is the 2007 ``interval``."""

    start: int = 0
    end: int | None = None
    step: int = 1
    fps: float | None = None  # overrides the container's rate


@dataclass(frozen=True)
class CalibrationConfig:
    """How pixels become metres (see `fishtrack.kinematics.calibration`)."""

    body_width_m: float = DEFAULT_BODY_WIDTH_M
    body_length_m: float = DEFAULT_BODY_LENGTH_M
    scale_px_per_m: float | None = None
    ref_segment_px: tuple[float, float, float, float] | None = None
    ref_length_m: float | None = None
    method: str = "body-width"  # 'body-width' | 'body-length' | 'scale' | 'ref-segment'
    pixel_aspect: float = 1.0  # pixel width / pixel height (10/11 for NTSC DV)
    field: str | None = None  # None | 'top' | 'bottom': analyse one field of interlaced video


def config_to_dict(config) -> dict:
    """A dataclass (or nested dataclasses) as plain dicts, for reports and JSON."""
    if dataclasses.is_dataclass(config):
        return {f.name: config_to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, (list, tuple)):
        return [config_to_dict(v) for v in config]
    if isinstance(config, dict):
        return {k: config_to_dict(v) for k, v in config.items()}
    return config


def read_toml(path) -> dict:
    """Parse a TOML file, with one-line errors naming the file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"no such file: '{path}'") from None
    except PermissionError:
        raise ConfigError(f"cannot read '{path}': permission denied") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"'{path}' is not valid TOML: {exc}") from None


def dataclass_from_dict(cls, values: dict, *, source: str = "config", section: str | None = None):
    """Build dataclass `cls` from `values`; unknown keys and wrong types are one-line errors.

    Types are checked against the fields' annotations (``int``, ``float``, ``str``,
    ``bool``, ``tuple[float, ...]``, each optionally ``| None``); an int is accepted for
    a float. Errors name `source` and the key (``section.key`` when `section` is given).
    """
    names = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"{section}." if section else ""
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"'{source}': unknown key {prefix}{unknown[0]}; expected one of "
                          f"{', '.join(prefix + n for n in names)}")
    kwargs = {key: _typed(value, str(names[key].type), f"'{source}': {prefix}{key}")
              for key, value in values.items()}
    return cls(**kwargs)


_SCALAR_TYPES = {"int": int, "float": float, "str": str, "bool": bool}


def _typed(value, annotation: str, where: str):
    """`value` as the annotation's type (an int widened to float, a list to a tuple), else ConfigError."""
    kinds = [k.strip() for k in annotation.split("|")]
    for kind in kinds:
        if kind.startswith("tuple") and isinstance(value, (list, tuple)):
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                return tuple(float(v) for v in value)
        expected = _SCALAR_TYPES.get(kind)
        if expected is None or (isinstance(value, bool) and expected is not bool):
            continue
        if expected is float and isinstance(value, int):
            return float(value)
        if isinstance(value, expected):
            return value
    wanted = " or ".join(k for k in kinds if k != "None") + (" (or left out)" if "None" in kinds else "")
    raise ConfigError(f"{where} expected {wanted}, but got {value!r}")


def _has_defaults(cls) -> bool:
    return all(f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
               for f in dataclasses.fields(cls))


def to_toml(values: dict) -> str:
    """Write a flat or one-level-nested dict as TOML (the subset fishtrack needs)."""
    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(float(v)) if isinstance(v, float) else str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} to TOML")

    lines, tables = [], []
    for key, value in values.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif value is not None:
            lines.append(f"{key} = {fmt(value)}")
    for name, table in tables:
        lines.append(f"\n[{name}]")
        lines.extend(f"{k} = {fmt(v)}" for k, v in table.items() if v is not None and not isinstance(v, dict))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class TrackConfig:
    """Automatic head / mid / tail detection (see `fishtrack.points.tracker`).

    Thresholds are in multiples of the camera noise (``*_sigma``) or fractions of the
    fish's own contrast against the background (``*_fraction``); the larger applies.
    """

    # 'clip': frames sampled across the selection (seeked in intra-only video); 'warmup': one pass
    background: str = "clip"
    warmup_frames: int = 150  # frames buffered to build the background in 'warmup' mode
    background_samples: int = 30  # frames of the warm-up used for the median
    background_update_every: int = 25  # frames between selective background updates (0: never)
    background_update_rate: float = 0.05  # blend weight of one update, outside the fish
    inpaint_static: bool = True  # fill in a fish that stays in place (flume, resting)
    register: bool = True  # detect and follow a slight camera shift (phase correlation)
    high_sigma: float = 6.0  # seed threshold, x noise
    high_fraction: float = 0.35  # seed threshold, x fish contrast
    low_sigma: float = 3.0  # grow threshold, x noise (keeps faint fins)
    low_fraction: float = 0.1  # grow threshold, x fish contrast
    outline_fraction: float = 0.25  # outline level, x fish contrast (fainter fins are found by the tip rays)
    min_area_px: int = 12  # smallest component considered
    roi_margin_bl: float = 0.3  # search window around the predicted fish, body lengths
    # the motion prior's reach: a fish up to max(1, this x the time since the last frame) body
    # lengths from where it was predicted (stills seconds apart move a body length or more)
    max_speed_bl_per_s: float = 4.0
    # a fish cut by the frame's edge (its mask on the outermost rows or columns). False
    # (default): the points in view are kept -- the head (tail) when neither its tips nor
    # the body within half the visible length of them reach the edge, mid when the widest
    # section is clear of the edge and the body is narrower at the cut -- and the cut ones
    # are NaN; such frames' quality is scaled by the visible fraction of the body length
    # and at most 0.5, their shape gives no head-tail evidence (motion and continuity do).
    # True: every point of such a frame is NaN (fishtrack 0.2 and earlier, whose recorded
    # track.json / summary.json say so and therefore repeat the old points)
    refuse_at_border: bool = False
    # choose the fish once over the background's samples, spread across the clip (the most
    # fish-like object of constant size and contrast, never a region along the frame's edge
    # or larger than a fish could be), and start the tracker from it
    # (`fishtrack.points.acquire`). False: the first frame's most massive component
    # (fishtrack 0.2 and earlier)
    acquire: bool = True
    flip_cost: float = 40.0  # Viterbi cost of changing head-tail identity between frames
    motion_weight: float = 1.0  # weight of head-first motion evidence vs shape evidence
    n_midline_points: int = 41
    mid_window_frames: int = 15  # running median of mid's place along the body (1: per frame)


@dataclass(frozen=True)
class KinematicsConfig:
    """How points become kinematics (see `fishtrack.kinematics.analysis`)."""

    smoothing: str = "auto"  # 'auto' | 'poly4' | 'butter' | 'spline'
    lateral_method: str = "auto"  # 'auto' (path, or line for a fish that does not travel) | 'path' | 'line'
    max_gap_frames: int = 10  # interior NaN runs up to this many samples are bridged
    min_frames: int = 8  # fewer usable samples than this is an error
    auto_poly4_max_frames: int = 300  # 'auto' uses poly4 up to this many samples...
    auto_poly4_max_turn_deg: float = 60.0  # ...and this much change of the path's direction
    butter_cutoff_hz: float | None = None  # None: chosen by the residual-autocorrelation rule
    path_window_periods: float = 2.5  # window of the swimming reference, in tail-beat periods
    amplitude_window_periods: float = 2.5  # window of the fitted beat (amplitudes, H1 / H2), in periods
    intervals: bool = True  # 95 % intervals (<key>_ci95) of the summary figures, by a bootstrap
    ci_resamples: int = 200  # bootstrap resamples of the intervals
    ci_seed: int = 0  # seed of the bootstrap (fixed: the same points give the same intervals)
    min_beat_r2: float = 0.2  # a sinusoid must explain this share of the tail signal
    min_beat_cycles: float = 1.5  # fewer tail-beat cycles in the clip: no frequency
    min_speed_bl_per_s: float = 0.02  # slower than this: curvature is NaN
    # a fish holding station in a flow tank (see fishtrack.kinematics.flume)
    flow_speed_m_per_s: float | None = None  # speed of the water, m/s (None: still water)
    flow_direction_deg: float | None = None  # where the water goes, world deg CCW from +x (None: against the fish)
    path_min_distance_bl: float = 1.0  # the mid travels less (body lengths): no path figures


@dataclass(frozen=True)
class ModelConfig:
    """The model comparison of a trial (see `fishtrack.model.compare`); all None: no model."""

    bias: float | None = None  # the tail bias B of the trial (Eq. 2.9)
    h1_m: float | None = None  # or the tail's two peak deflections, m (with h2_m)
    h2_m: float | None = None
    params_path: str | None = None  # model parameters (TOML from fit-model); None: Appendix A
    heading_ref_deg: float | None = None  # a closed-loop trial's reference heading, world degrees


@dataclass(frozen=True)
class ReportConfig:
    """The trial report (see `fishtrack.report.html`)."""

    make_report: bool = True  # write report.html and its figures
    self_contained: bool = False  # figures inlined in report.html (one file to send)
    overlay: bool = False  # write overlay.mp4 (the points drawn on the video) and its preview in the report


@dataclass(frozen=True)
class PointsConfig:
    """How a points file from another tool is read (DeepLabCut, SLEAP, movement, NWB, DLTdv, Tracker:
    `fishtrack.io.formats`)."""

    bodyparts: str | None = None  # 'head=NAME,mid=NAME,tail=NAME' (default: found by name)
    min_likelihood: float | None = None  # points below it are missing (default 0.6, DeepLabCut's p-cutoff)
    individual: str | None = None  # the animal (SLEAP: track; NWB: PoseEstimation) of a multi-animal file
    camera: int | None = None  # the camera of a multi-camera DLTdv file (1, 2, ...)
    dltdv_origin: str | None = None  # DLTdv's (1, 1): 'top-left' (DLTdv8, default) or 'bottom-left' (DLTdv5-7)
    image_size_px: str | None = None  # 'WIDTHxHEIGHT' of the video, for Tracker and bottom-left DLTdv files


#: The sections of a run file (``--config RUN.toml``) and the options object each holds;
#: summary.json and track.json record their options in this layout.
RUN_SECTIONS = {"selection": SelectionConfig, "calibration": CalibrationConfig, "points": PointsConfig,
                "track": TrackConfig, "kinematics": KinematicsConfig, "model": ModelConfig, "report": ReportConfig}


def read_run_tables(path) -> dict:
    """The tables of a run file as written, ``{section: {key: value}}`` (JSON nulls dropped).

    `path` is a TOML file with the `RUN_SECTIONS` tables, or the ``summary.json`` /
    ``track.json`` of an earlier run (its ``config``), so that a run can be repeated
    from its own output. Unknown sections are one-line errors naming the file.
    """
    path = Path(path)
    values = _read_json_config(path) if path.suffix.lower() == ".json" else read_toml(path)
    unknown = [k for k in values if k not in RUN_SECTIONS]
    if unknown:
        raise ConfigError(f"'{path}': unknown section [{unknown[0]}]; expected some of "
                          f"{', '.join(f'[{k}]' for k in RUN_SECTIONS)}")
    tables = {}
    for name, table in values.items():
        if not isinstance(table, dict):
            raise ConfigError(f"'{path}': {name} must be a table ([{name}]), but got {table!r}")
        tables[name] = {k: v for k, v in table.items() if v is not None}  # JSON null: the default
    return tables


def read_run_config(path) -> dict:
    """The options of a run file (see `read_run_tables`), ``{section: options object}``.

    Unknown keys and values of the wrong type are one-line errors naming the file and
    the key (``calibration.body_width_m``).
    """
    return run_config_from_tables(read_run_tables(path), source=str(path))


def run_config_from_tables(tables: dict, *, source: str) -> dict:
    """``{section: options object}`` from a run file's tables (`read_run_tables`), checked."""
    return {name: dataclass_from_dict(RUN_SECTIONS[name], table, source=source, section=name)
            for name, table in tables.items()}


def _read_json_config(path: Path) -> dict:
    """The ``config`` recorded in a summary.json or track.json, in the run-file layout."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"no such file: '{path}'") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"'{path}' is not a readable JSON file: {exc}") from None
    config = data.get("config") if isinstance(data, dict) else None
    if not isinstance(config, dict):
        raise ConfigError(f"'{path}' records no options ('config'); expected the summary.json or track.json "
                          f"of a fishtrack run, or a TOML run file")
    return config


def run_config_to_dict(sections: dict) -> dict:
    """``{section: options object}`` as plain dicts, in the run-file layout."""
    return {name: config_to_dict(sections[name]) for name in RUN_SECTIONS if name in sections}
