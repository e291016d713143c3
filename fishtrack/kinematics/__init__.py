"""From points to kinematics: calibration (pixels to metres) and the analysis.

The stages are the submodules `fishtrack.kinematics.calibration` (the scale, pixels to
world metres) and `fishtrack.kinematics.analysis` (speed, heading, curvature, tail beat,
...). The package itself is also callable, as the notebook API's ``fishtrack.kinematics``::

    result = fishtrack.kinematics(points, fps=30.0)  # -> Kinematics
    result.table      # kinematics.csv columns, one row per frame
    result.summary    # summary.json's kinematics keys (px_per_m first)

Calling the package is `from_points` (documented in full, with examples, as
`fishtrack.api.kinematics`): ``time_s = frame / fps``, then
`calibration.compute_calibration`, `calibration.points_to_world` and
`analysis.compute_kinematics`, exactly as ``fishtrack analyze`` chains them. It returns a
`Kinematics` and writes no file.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import types
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from fishtrack.config import CalibrationConfig, KinematicsConfig, config_to_dict
from fishtrack.errors import PointsError, UsageError, require_positive
from fishtrack.schema import KINEMATICS_COLUMNS, POINT_COORD_COLUMNS, SUMMARY_KEYS

if TYPE_CHECKING:
    import pandas as pd

    from fishtrack.kinematics.calibration import Calibration

__all__ = ["Kinematics", "body_wave_summary", "from_points", "timed_points"]


@dataclasses.dataclass(frozen=True, eq=False)
class Kinematics:
    """The kinematics of one trial, as `from_points` (``fishtrack.kinematics(...)``) returns them.

    Attributes
    ----------
    table : DataFrame
        One row per frame of the regular frame grid: the columns of kinematics.csv
        (`fishtrack.schema.KINEMATICS_COLUMNS` first, then the fits, references,
        distances, ...); NaN outside the analysed stretch.
    summary : dict
        The kinematics keys of summary.json: `fishtrack.schema.SUMMARY_KEYS` first
        (``px_per_m``, ``fps``, ``tail_beat_hz``, ``mean_speed_m_per_s``, ...), then the rest
        of `fishtrack.kinematics.analysis.compute_kinematics`'s summary
        (``tail_beat_r2``, ``smoothing_used``, ...).
    calibration : Calibration
        The scale used (`fishtrack.kinematics.calibration.Calibration`).
    points : DataFrame
        The points analysed (pixels), with ``time_s = frame / fps``.
    config : dict
        The options it ran with: ``fps`` and the calibration and kinematics options (as
        plain dicts, `fishtrack.config.config_to_dict`).
    """

    table: pd.DataFrame
    summary: dict
    calibration: Calibration
    points: pd.DataFrame
    config: dict

    def __repr__(self) -> str:
        s = self.summary
        return (f"Kinematics({len(self.table)} frames at {s.get('fps', math.nan):g} frames/s, "
                f"tail_beat_hz={s.get('tail_beat_hz', math.nan):.4g}, "
                f"mean_speed_m_per_s={s.get('mean_speed_m_per_s', math.nan):.4g}, "
                f"px_per_m={self.calibration.px_per_m:.4g} by {self.calibration.method})")


def _points_fps(points: pd.DataFrame, fps: float | None, source: str) -> float:
    """`fps` as given (checked), else the points' own frame rate: the median ``frame / time_s``.

    For ``time_s`` computed as ``frame / fps`` (as the tracker writes it) the median of the
    quotient is `fps` to the last bit; a ratio of differences would not be.
    """
    if fps is not None:
        return require_positive(fps, "fps")
    frames = points["frame"].to_numpy(float)
    times = points["time_s"].to_numpy(float) if "time_s" in points else np.full(len(points), np.nan)
    ok = np.isfinite(frames) & np.isfinite(times) & (frames > 0) & (times > 0)
    rate = float(np.median(frames[ok] / times[ok])) if ok.any() else math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise UsageError(f"'{source}' has no time_s to find the frame rate from; give fps (frames/s)")
    return rate


def timed_points(points: pd.DataFrame, fps: float, source: str) -> pd.DataFrame:
    """A copy of `points` with ``time_s = frame / fps`` (warning when its own time_s disagrees)."""
    points = points.copy()
    time_from_frames = points["frame"].to_numpy(float) / fps
    if "time_s" in points:
        given = points["time_s"].to_numpy(float)
        both = np.isfinite(given)
        if both.any() and np.max(np.abs(given[both] - time_from_frames[both])) > 0.5 / fps:
            warnings.warn(f"'{source}': its time_s disagrees with frame / fps at {fps:g} frames/s; "
                          f"using frame / fps")
    points["time_s"] = time_from_frames
    return points


def body_wave_summary(midlines, cal: Calibration, *, fps: float, body_length_m: float, summary: dict) -> dict:
    """The body-wave keys (`fishtrack.kinematics.body_wave`) of tracked midlines in pixels.

    `midlines` is ``(frame, xy_px)``: frames (n,) and each frame's midline (n, S, 2),
    snout first (a `fishtrack.points.tracker.Midlines` or what
    `fishtrack.io.midlines.read_midlines_csv` returns), or None: the keys are then NaN,
    "not measured: no midlines". `summary` gives the tail beat and the swimming speed.
    """
    from fishtrack.kinematics import body_wave
    from fishtrack.kinematics.calibration import pixels_to_world

    if midlines is None:
        return body_wave.nan_summary("no midlines (points only)")
    frame, xy_px = (midlines.frame, midlines.xy_px) if hasattr(midlines, "xy_px") else midlines
    xy_px = np.asarray(xy_px, float)
    x_m, y_m = pixels_to_world(xy_px[..., 0], xy_px[..., 1], cal)
    return body_wave.body_wave(frame, np.stack([x_m, y_m], axis=-1), fps=fps,
                               beat_hz=float(summary.get("tail_beat_hz", math.nan)), body_length_m=body_length_m,
                               swimming_speed_m_per_s=float(summary.get("swimming_speed_m_per_s", math.nan)))


def from_points(points: pd.DataFrame, *, fps: float | None = None, calibration: CalibrationConfig | None = None,
                config: KinematicsConfig | None = None, source: str = "points", midlines=None) -> Kinematics:
    """Calibrate head / mid / tail points and compute their kinematics; writes nothing.

    What calling the package, ``fishtrack.kinematics(points, ...)``, runs; see
    `fishtrack.api.kinematics` for the parameters and examples.
    """
    # imported here, not at the top, so that ``import fishtrack.kinematics.calibration``
    # (the ``track`` command's) does not load the analysis and SciPy with it
    from fishtrack.kinematics import analysis
    from fishtrack.kinematics import calibration as calibrate

    calibration = calibration if calibration is not None else CalibrationConfig()
    config = config if config is not None else KinematicsConfig()
    columns = getattr(points, "columns", None)
    if columns is None:
        raise PointsError(f"'{source}': expected a DataFrame with the points.csv columns, "
                          f"but got {type(points).__name__}")
    missing = [c for c in ("frame", *POINT_COORD_COLUMNS) if c not in columns]
    if missing:
        raise PointsError(f"'{source}' lacks column(s) {missing}; expected the points.csv columns "
                          f"(frame, time_s, head/mid/tail x and y in px, width_px, ...)")
    fps = _points_fps(points, fps, source)
    points = timed_points(points, fps, source)
    cal = calibrate.compute_calibration(points, calibration, source=source)
    world = calibrate.points_to_world(points, cal)
    table, kin_summary = analysis.compute_kinematics(world, fps=fps, body_length_m=calibration.body_length_m,
                                                     config=config, source=source)
    summary: dict[str, Any] = {key: kin_summary.get(key, math.nan) for key in SUMMARY_KEYS}
    summary["px_per_m"] = cal.px_per_m
    summary.update({k: v for k, v in kin_summary.items() if k not in summary})
    summary.update(body_wave_summary(midlines, cal, fps=fps, body_length_m=calibration.body_length_m,
                                     summary=summary))
    ordered = list(KINEMATICS_COLUMNS) + [c for c in table.columns if c not in KINEMATICS_COLUMNS]
    options = {"fps": fps, "calibration": config_to_dict(calibration), "kinematics": config_to_dict(config)}
    return Kinematics(table=table[ordered], summary=summary, calibration=cal, points=points, config=options)


class _CallableModule(types.ModuleType):
    """This package's module type: ``fishtrack.kinematics(points, ...)`` is `from_points`.

    The notebook API names its kinematics function ``fishtrack.kinematics``, the name this
    subpackage already has (and that ``import fishtrack.kinematics.analysis`` binds on the
    ``fishtrack`` package). Rather than one name meaning two things, the package module
    itself is made callable: its submodules, ``from fishtrack.kinematics import
    calibration`` and attribute access such as ``fishtrack.kinematics.analysis`` are
    untouched, and calling it runs `from_points`, which lives here so that this stage
    imports nothing above it (the import-linter layers contract).
    """

    def __call__(self, points: pd.DataFrame, *, fps: float | None = None,
                 calibration: CalibrationConfig | None = None, config: KinematicsConfig | None = None,
                 source: str = "points", midlines=None) -> Kinematics:
        """``fishtrack.kinematics(points, ...)``: `from_points` (see `fishtrack.api.kinematics`)."""
        return from_points(points, fps=fps, calibration=calibration, config=config, source=source,
                           midlines=midlines)


sys.modules[__name__].__class__ = _CallableModule
