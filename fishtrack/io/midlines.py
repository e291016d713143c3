"""midlines.csv: each frame's tracked midline, snout first, one row per frame and station.

    frame,time_s,station,x_px,y_px

``station`` 0 is the snout end of the tracked midline, ``n_stations - 1`` its tail tip;
the stations are evenly spaced in arc length along the frame's midline. Rows of a frame
without a whole fish in view have empty x / y. Written by ``fishtrack track`` and
``fishtrack analyze`` beside points.csv, read back by ``analyze --points`` (from the
points file's folder) for the body wave (`fishtrack.kinematics.body_wave`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import PointsError
from fishtrack.io.tables import read_csv_file, write_csv

MIDLINE_COLUMNS = ("frame", "time_s", "station", "x_px", "y_px")
MIDLINES_FILE = "midlines.csv"


def midlines_table(frame, xy_px, time_s=None) -> pd.DataFrame:
    """The long table of midlines ``xy_px`` (n, S, 2) of frames `frame` (n,) at times `time_s` (n,)."""
    frame = np.asarray(frame, np.int64)
    xy_px = np.asarray(xy_px, float)
    n, n_stations = xy_px.shape[:2]
    time_s = np.full(n, np.nan) if time_s is None else np.asarray(time_s, float)
    return pd.DataFrame({"frame": np.repeat(frame, n_stations), "time_s": np.repeat(time_s, n_stations),
                         "station": np.tile(np.arange(n_stations), n),
                         "x_px": xy_px[..., 0].ravel(), "y_px": xy_px[..., 1].ravel()})


def write_midlines_csv(frame, xy_px, path, *, time_s=None) -> Path:
    """Write midlines.csv atomically (see the module's docstring for the layout)."""
    return write_csv(midlines_table(frame, xy_px, time_s), path, float_format="%.7g")


def read_midlines_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """``(frame (n,), xy_px (n, S, 2))`` from a midlines.csv, frames increasing.

    Raises PointsError naming the file for missing columns, non-numeric values, a frame
    without every station 0..S-1 exactly once, or unsorted frames.
    """
    path = Path(path)
    df = read_csv_file(path, what="midlines CSV")
    missing = [c for c in ("frame", "station", "x_px", "y_px") if c not in df.columns]
    if missing:
        raise PointsError(f"'{path}' lacks column(s) {missing}; expected {', '.join(MIDLINE_COLUMNS)}")
    for column in ("frame", "station", "x_px", "y_px"):
        if not pd.api.types.is_numeric_dtype(df[column]):
            bad = df[column][pd.to_numeric(df[column], errors="coerce").isna() & df[column].notna()]
            raise PointsError(f"'{path}': column {column} has a non-numeric value {bad.iloc[0]!r} "
                              f"(row {int(bad.index[0]) + 2}); expected numbers")
    if df[["frame", "station"]].isna().any().any():
        row = int(df.index[df[["frame", "station"]].isna().any(axis=1)][0]) + 2
        raise PointsError(f"'{path}': row {row} has no frame or station; expected both")
    frames, stations = df["frame"].to_numpy(np.int64), df["station"].to_numpy(np.int64)
    n_stations = int(stations.max()) + 1 if len(stations) else 0
    if n_stations < 3 or len(df) % n_stations or not np.array_equal(
            stations, np.tile(np.arange(n_stations), len(df) // n_stations)):
        raise PointsError(f"'{path}': expected stations 0..S-1 (S >= 3) in order for every frame, "
                          f"but the rows do not form such blocks")
    per_frame = frames.reshape(-1, n_stations)
    if (per_frame != per_frame[:, :1]).any():
        raise PointsError(f"'{path}': a frame's stations are split over different frame numbers; "
                          f"expected each frame's S rows together")
    frame = per_frame[:, 0]
    if np.any(np.diff(frame) <= 0):
        k = int(np.flatnonzero(np.diff(frame) <= 0)[0])
        raise PointsError(f"'{path}': frames must increase, but frame {frame[k + 1]} follows {frame[k]}")
    xy = df[["x_px", "y_px"]].to_numpy(float).reshape(len(frame), n_stations, 2)
    return frame, xy
