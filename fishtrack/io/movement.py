"""movement's poses dataset as a netCDF file (``.nc``), both ways.

movement (https://movement.neuroinformatics.dev) keeps pose tracks in an xarray
Dataset, saved with ``ds.to_netcdf`` and opened with ``xarray.open_dataset``:

* ``position``: dims ``("time", "space", "keypoints", "individuals")``, pixels;
* ``confidence``: dims ``("time", "keypoints", "individuals")``;
* coordinates ``time`` (seconds when the frame rate is known, else frame numbers),
  ``space`` (``x``, ``y``), ``keypoints`` and ``individuals`` (names);
* attributes ``ds_type = "poses"``, ``source_software``, ``time_unit`` (``"seconds"`` or
  ``"frames"``) and ``fps`` (with seconds).

fishtrack writes one individual (``fish``) with keypoints ``head``, ``mid``, ``tail``,
``confidence`` = the row's ``quality`` for the points present (NaN for points missing),
and two extras movement ignores: a ``frame`` coordinate along ``time`` (the frame
numbers, exact whatever the time unit) and, when any width is known, a ``width_px``
variable (``time``, ``individuals``). Needs xarray and a netCDF backend (h5netcdf,
netCDF4 or SciPy's netCDF3): ``pip install 'fishtrack[movement]'``.
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import PointsError
from fishtrack.io.dlc import (
    DEFAULT_MIN_LIKELIHOOD,
    check_likelihoods,
    check_min_likelihood,
    choose_bodyparts,
    choose_individual,
)
from fishtrack.io.tables import atomic_path, validate_points
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS

#: movement's dimension order of ``position`` (``confidence`` drops ``space``).
POSITION_DIMS = ("time", "space", "keypoints", "individuals")
CONFIDENCE_DIMS = ("time", "keypoints", "individuals")
#: The individual fishtrack writes.
INDIVIDUAL = "fish"


def _xarray(path, doing: str):
    try:
        import xarray
    except ImportError:
        raise PointsError(f"{doing} '{path}' (movement netCDF) needs xarray and a netCDF backend: "
                          f"pip install 'fishtrack[movement]'") from None
    return xarray


def poses_dataset(points: pd.DataFrame, *, fps: float | None = None, source_software: str = "fishtrack"):
    """A points table as movement's poses Dataset (one individual, keypoints head, mid, tail).

    With `fps`, ``time`` is in seconds (frame / fps); without it, in frames.
    """
    xr = _xarray("a poses dataset", "making")
    points = validate_points(points)
    frames = points["frame"].to_numpy(np.int64)
    n = len(frames)
    position = np.full((n, 2, len(KEYPOINTS), 1), np.nan)
    confidence = np.full((n, len(KEYPOINTS), 1), np.nan)
    quality = points["quality"].to_numpy(float)
    for j, k in enumerate(KEYPOINTS):
        x = points[f"{k}_x_px"].to_numpy(float)
        y = points[f"{k}_y_px"].to_numpy(float)
        present = np.isfinite(x) & np.isfinite(y)
        position[:, 0, j, 0] = np.where(present, x, np.nan)
        position[:, 1, j, 0] = np.where(present, y, np.nan)
        confidence[:, j, 0] = np.where(present, quality, np.nan)
    attrs = {"source_software": source_software, "ds_type": "poses"}
    if fps is not None:
        time = frames / float(fps)
        attrs.update(time_unit="seconds", fps=float(fps))
    else:
        time = frames
        attrs["time_unit"] = "frames"
    data_vars = {"position": (POSITION_DIMS, position), "confidence": (CONFIDENCE_DIMS, confidence)}
    width = points["width_px"].to_numpy(float)
    if np.isfinite(width).any():
        data_vars["width_px"] = (("time", "individuals"), width[:, None])
    coords = {"time": time, "space": ["x", "y"], "keypoints": list(KEYPOINTS), "individuals": [INDIVIDUAL],
              "frame": ("time", frames)}
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def write_movement_nc(points: pd.DataFrame, path, *, fps: float | None = None,
                      source_software: str = "fishtrack") -> Path:
    """Write `points` as a movement poses netCDF file, atomically (see `poses_dataset`)."""
    path = Path(path)
    ds = poses_dataset(points, fps=fps, source_software=source_software)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp)
    return path


def _open(path: Path):
    xr = _xarray(path, "reading")
    if not path.is_file():
        raise PointsError(f"no such file: '{path}'")
    try:
        with xr.open_dataset(path) as ds:
            return ds.load()
    except Exception as exc:  # the backends raise many kinds for a file that is not netCDF
        raise PointsError(f"'{path}' is not a readable netCDF file: {type(exc).__name__}") from None


def _check_layout(ds, path: Path) -> None:
    """Raise unless `ds` is a movement poses dataset with x and y."""
    if ds.attrs.get("ds_type", "poses") != "poses":
        raise PointsError(f"'{path}': expected a movement poses dataset (ds_type 'poses'), but got ds_type "
                          f"{ds.attrs.get('ds_type')!r}")
    missing = [v for v in ("position",) if v not in ds.data_vars]
    if missing or tuple(ds["position"].dims) != POSITION_DIMS:
        got = tuple(ds["position"].dims) if not missing else "no 'position' variable"
        raise PointsError(f"'{path}': expected movement's 'position' variable with dims {POSITION_DIMS}, "
                          f"but got {got}")
    space = [str(s) for s in ds["space"].values]
    if space[:2] != ["x", "y"]:
        raise PointsError(f"'{path}': expected the space coordinates x, y, but got {space}")


def _frames(ds, path: Path, fps) -> np.ndarray:
    """Frame numbers: the ``frame`` coordinate, else ``time`` (frames, or seconds * fps)."""
    if "frame" in ds.coords:
        return np.asarray(ds["frame"].values, dtype=float)
    time = np.asarray(ds["time"].values, dtype=float)
    if ds.attrs.get("time_unit", "frames") == "frames":
        return time
    fps = ds.attrs.get("fps", fps)
    if fps is None or not (math.isfinite(float(fps)) and float(fps) > 0):
        raise PointsError(f"'{path}': time is in seconds but the file has no fps attribute; give the frame rate "
                          f"(fps)")
    return np.round(time * float(fps))


def read_movement_nc(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD,
                     individual: str | None = None, fps: float | None = None) -> pd.DataFrame:
    """Read a movement poses netCDF file as a fishtrack points table.

    Keypoints are chosen like DeepLabCut bodyparts (by name or `bodypart_map`), the
    individual like a multi-animal file's; points whose confidence is below
    `min_likelihood` become NaN. Frames come from the ``frame`` coordinate, else from
    ``time`` (frames, or seconds times the file's ``fps`` attribute, or `fps`). The
    file's frame rate, when it has one, is in ``DataFrame.attrs["fps"]``.
    """
    path = Path(path)
    min_likelihood = check_min_likelihood(min_likelihood)
    ds = _open(path)
    _check_layout(ds, path)
    chosen_individual = choose_individual([str(i) for i in ds["individuals"].values], individual, path)
    ds = ds.sel(individuals=chosen_individual)
    names = [str(k) for k in ds["keypoints"].values]
    chosen = choose_bodyparts({n: {"x": 0, "y": 1} for n in names}, names, bodypart_map, path)
    n = ds.sizes["time"]
    data = {}
    likelihood = np.full((n, len(KEYPOINTS)), np.nan)
    n_low = 0
    for j, k in enumerate(KEYPOINTS):
        xy = np.asarray(ds["position"].sel(keypoints=chosen[k]).transpose("time", "space").values, dtype=float)
        if "confidence" in ds.data_vars:
            likelihood[:, j] = np.asarray(ds["confidence"].sel(keypoints=chosen[k]).values, dtype=float)
        low = likelihood[:, j] < min_likelihood
        n_low += int((low & np.isfinite(xy[:, :2]).all(axis=1)).sum())
        data[f"{k}_x_px"] = np.where(low, np.nan, xy[:, 0])
        data[f"{k}_y_px"] = np.where(low, np.nan, xy[:, 1])
    check_likelihoods(likelihood, [chosen[k] for k in KEYPOINTS], lambda i: f"time index {i}", path,
                      "confidence")
    if n_low:
        warnings.warn(f"'{path}': {n_low} point(s) with confidence below {min_likelihood} treated as missing")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        quality = np.nanmin(likelihood, axis=1)
    width = np.asarray(ds["width_px"].values, dtype=float) if "width_px" in ds.data_vars else np.nan
    file_fps = ds.attrs.get("fps")
    time = np.asarray(ds["time"].values, dtype=float) if ds.attrs.get("time_unit") == "seconds" else np.nan
    df = pd.DataFrame({"frame": _frames(ds, path, fps), "time_s": time, **data, "width_px": width,
                       "source": "auto", "quality": quality})
    points = validate_points(df[list(POINT_COLUMNS)], path)
    if file_fps is not None:
        points.attrs["fps"] = float(file_fps)
    return points
