"""Frozen dataclasses for every tunable, and TOML load / save.

One dataclass per stage. Every report records the configuration it ran with
(`config_to_dict`). TOML files are read with the standard library (`tomllib`); unknown
keys and values of the wrong type are errors that name the file and the key.
"""
from __future__ import annotations

import dataclasses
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


def dataclass_from_dict(cls, values: dict, *, source: str = "config"):
    """Build dataclass `cls` from `values`; unknown keys and wrong types are errors."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(
            f"'{source}': unknown key(s) {unknown} for {cls.__name__}; expected some of {sorted(names)}"
        )
    kwargs = {}
    for key, value in values.items():
        default = getattr(cls(), key) if _has_defaults(cls) else None
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if default is not None and not isinstance(value, type(default)):
            raise ConfigError(
                f"'{source}': key '{key}' expected {type(default).__name__}, but got {value!r}"
            )
        kwargs[key] = value
    return cls(**kwargs)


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
    refuse_at_border: bool = True  # a mask touching the frame border gives NaN points
    flip_cost: float = 40.0  # Viterbi cost of changing head-tail identity between frames
    motion_weight: float = 1.0  # weight of head-first motion evidence vs shape evidence
    n_midline_points: int = 41
    mid_window_frames: int = 15  # running median of mid's place along the body (1: per frame)


@dataclass(frozen=True)
class KinematicsConfig:
    """How points become kinematics (see `fishtrack.kinematics.analysis`)."""

    smoothing: str = "auto"  # 'auto' | 'poly4' | 'butter' | 'spline'
    lateral_method: str = "path"  # 'path' | 'line'
    max_gap_frames: int = 10  # interior NaN runs up to this many samples are bridged
    min_frames: int = 8  # fewer usable samples than this is an error
    auto_poly4_max_frames: int = 300  # 'auto' uses poly4 up to this many samples...
    auto_poly4_max_turn_deg: float = 60.0  # ...and this much change of the path's direction
    butter_cutoff_hz: float | None = None  # None: chosen by the residual-autocorrelation rule
    path_window_periods: float = 2.5  # window of the swimming reference, in tail-beat periods
    min_beat_r2: float = 0.2  # a sinusoid must explain this share of the tail signal
    min_beat_cycles: float = 1.5  # fewer tail-beat cycles in the clip: no frequency
    min_speed_bl_per_s: float = 0.02  # slower than this: curvature is NaN
