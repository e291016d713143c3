"""Points digitized by hand in DLTdv and in Tracker (Open Source Physics): read only.

**DLTdv** (Hedrick 2008, https://biomech.web.unc.edu/dltdv/) saves ``<prefix>xypts.csv``:
one header row, then one row per video frame (the first row is the video's first
frame), ``NaN`` where a point was not digitized. Its columns are, for each point and
then each camera, ``pt1_cam1_X, pt1_cam1_Y, pt1_cam2_X, ...`` (DLTdv5 to DLTdv8 8.3)
or ``<name>_cam1_U, <name>_cam1_V, ...`` (DLTdv8 8.4, with named points). Coordinates
are MATLAB image coordinates: DLTdv8 draws the frame with ``image()`` in axes with
``YDir = 'reverse'``, so (1, 1) is the centre of the top-left pixel and y points down:
fishtrack px = DLTdv8 - 1. DLTdv5 to 7 flipped the frame (``flipud``) and drew it
with ``axis xy``, so (1, 1) is the centre of the *bottom*-left pixel and y points up:
x px = X - 1, y px = height - Y (``origin="bottom-left"``, needs the image height).
Both read from DLTdv's own source (github.com/tlhedrick/dltdv: ``DLTdv8a.mlapp``'s
``redlakeplot`` and its xypts export, ``DLTdv7.m``'s ``mediaRead`` and ``redlakeplot``).

**Tracker** (https://physlets.org/tracker/) exports a data table (File > Export >
Data) as delimited text (tab by default, or comma / semicolon): a row of track
names (empty first cell, each name over its first column), a row of column names whose
first is the time ``t`` (s), then one row per frame, empty cells where a track has no
step. Tracker's *image* positions are pixels from the top-left *corner* of the image,
y down (Tracker's help, "Coordinate System"), and the exported x, y are *world*
coordinates: ``x = (x_image - x_origin) / scale``, ``y = (y_origin - y_image) / scale``
(``ImageCoordSystem`` in OSP's media framework). fishtrack reads exports made in
Tracker's default coordinate system, the one a video opens with: scale 1 (image pixel
per world unit, i.e. not calibrated), the origin at the image centre (``width / 2``,
``height / 2`` in whole pixels, ``TrackerIO``), axes not rotated. Then fishtrack px =
``x + width // 2 - 0.5`` and ``height // 2 - y - 0.5`` (needs the image size); a point
outside the image is taken as a calibrated or moved-origin export and refused. The
frame numbers are the ``frame`` column when the export has one, else ``t`` x fps.
"""
from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import OptionError, PointsError
from fishtrack.io.dlc import DEFAULT_NAMES, parse_bodypart_map
from fishtrack.io.tables import read_text_file, validate_points
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS

#: DLTdv's xypts column names: point, camera, axis (X/Y, or U/V from DLTdv8 8.4).
DLTDV_COLUMN = re.compile(r"^(?P<point>.+)_cam(?P<camera>\d+)_(?P<axis>[XYUV])$", re.IGNORECASE)
DLTDV_ORIGINS = ("top-left", "bottom-left")


def parse_image_size(value) -> tuple[int, int] | None:
    """``'640x480'`` (or a (width, height) pair) -> (640, 480); None stays None. Field ``image_size_px``."""
    if value is None:
        return None
    if isinstance(value, (tuple, list)) and len(value) == 2:
        parts = list(value)
    else:
        parts = re.split(r"\s*[x,]\s*", str(value).strip().lower())
    try:
        width, height = (int(p) for p in parts)
    except (TypeError, ValueError):
        raise OptionError(f"{{image_size_px}} expected WIDTHxHEIGHT in pixels such as 640x480, but got {value!r}",
                          "image_size_px") from None
    if width < 1 or height < 1:
        raise OptionError(f"{{image_size_px}} expected a positive width and height, but got {value!r}",
                          "image_size_px")
    return width, height


def is_dltdv_csv(path) -> bool:
    """Whether `path` is named ``*xypts.csv`` or its first row is DLTdv's ``<point>_cam<N>_X`` columns."""
    path = Path(path)
    if path.name.lower().endswith("xypts.csv"):
        return True
    first = _first_line(path)
    cells = [c.strip().strip('"') for c in first.split(",")] if first else []
    return bool(cells) and len(cells) % 2 == 0 and all(DLTDV_COLUMN.match(c) for c in cells)


def is_tracker_export(path) -> bool:
    """Whether the file starts like a Tracker data export (``#multi:`` or a names row, then ``t`` columns)."""
    lines = _head_lines(Path(path), 3)
    if lines and lines[0].strip().lower().startswith("#multi"):
        lines = lines[1:]
    return len(lines) >= 2 and _delimiter(lines[1]) is not None


def _first_line(path: Path) -> str:
    lines = _head_lines(path, 1)
    return lines[0] if lines else ""


def _head_lines(path: Path, n: int) -> list[str]:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return [f.readline().rstrip("\r\n") for _ in range(n)]
    except OSError:
        return []


def _delimiter(column_row: str):
    """The delimiter of Tracker's column-name row (it starts with the time ``t``), else None."""
    for delimiter in ("\t", ",", ";"):
        cells = column_row.split(delimiter)
        if len(cells) >= 3 and cells[0].strip() == "t" and "x" in [c.strip() for c in cells]:
            return delimiter
    return None


def map_names(names: list[str], bodypart_map, path: Path, what: str) -> dict:
    """{keypoint: name}: from `bodypart_map`, else a name of `DEFAULT_NAMES`, else the file's next unused name."""
    mapping = parse_bodypart_map(bodypart_map)
    for k, name in mapping.items():
        if name not in names:
            raise PointsError(f"'{path}': the bodypart map's {k}={name} names no {what}; the file has {names}")
    chosen = dict(mapping)
    lower = {n.lower(): n for n in names}
    for k in KEYPOINTS:
        if k not in chosen:
            match = next((lower[c] for c in DEFAULT_NAMES[k] if c in lower and lower[c] not in chosen.values()), None)
            if match is not None:
                chosen[k] = match
    unused = [n for n in names if n not in chosen.values()]
    for k in KEYPOINTS:
        if k not in chosen:
            if not unused:
                raise PointsError(f"'{path}': no {what} left for {k} (the file has {names}); expected at least 3, "
                                  f"or a bodypart map head=NAME,mid=NAME,tail=NAME (bodypart_map)")
            chosen[k] = unused.pop(0)
    return {k: chosen[k] for k in KEYPOINTS}


def _numbers(cells: list[list[str]], path: Path, first_line: int, names: list[str], decimal_comma=False):
    """The cells as floats (empty, 'NaN': NaN), naming the first that is not a number."""
    values = np.full((len(cells), len(names)), np.nan)
    for i, row in enumerate(cells):
        for j, text in enumerate(row[:len(names)]):
            text = text.strip()
            if text == "" or text.lower() == "nan":
                continue
            try:
                values[i, j] = float(text.replace(",", ".") if decimal_comma else text)
            except ValueError:
                raise PointsError(f"'{path}' line {first_line + i} column {names[j]!r}: expected a number, but got "
                                  f"{text!r}") from None
    return values


def _points_table(frames, xy: np.ndarray, path: Path, times=None) -> pd.DataFrame:
    """A points table of digitized points (source 'manual', no quality); rows with no point left out."""
    keep = np.isfinite(xy).any(axis=(1, 2))
    if not keep.any():
        raise PointsError(f"'{path}' has no digitized points; expected at least one frame with a point")
    xy = xy[keep]
    data = {f"{k}_{a}_px": xy[:, j, i] for j, k in enumerate(KEYPOINTS) for i, a in enumerate(("x", "y"))}
    time_s = np.asarray(times, dtype=float)[keep] if times is not None else np.nan
    df = pd.DataFrame({"frame": np.asarray(frames)[keep], "time_s": time_s, **data, "width_px": np.nan,
                       "source": "manual", "quality": np.nan})
    return validate_points(df[list(POINT_COLUMNS)], path)


# == DLTdv ========================================================================================
def _dltdv_columns(header: list[str], path: Path) -> dict:
    """{(point, camera): {'x': column, 'y': column}} of a DLTdv header, in the file's point order."""
    columns: dict = {}
    for j, name in enumerate(header):
        match = DLTDV_COLUMN.match(name.strip().strip('"'))
        if match is None:
            raise PointsError(f"'{path}': column {j + 1} is {name!r}; expected DLTdv xypts columns such as "
                              f"pt1_cam1_X, pt1_cam1_Y")
        axis = "x" if match["axis"].upper() in "XU" else "y"
        columns.setdefault((match["point"], int(match["camera"])), {})[axis] = j
    for (point, camera), axes in columns.items():
        if set(axes) != {"x", "y"}:
            raise PointsError(f"'{path}': point {point!r} camera {camera} has only {sorted(axes)}; expected X and Y "
                              f"columns")
    return columns


def _choose_camera(cameras: list[int], camera, path: Path) -> int:
    if camera is None:
        if len(cameras) > 1:
            raise OptionError(f"'{path}' has {len(cameras)} cameras {cameras}; pick one with {{camera}} N", "camera")
        return cameras[0]
    if int(camera) not in cameras:
        raise OptionError(f"'{path}': {{camera}} {camera} is not in the file; it has the cameras {cameras}",
                          "camera")
    return int(camera)


def read_dltdv_csv(path, *, bodypart_map=None, camera: int | None = None, origin: str = "top-left",
                   image_size_px=None) -> pd.DataFrame:
    """Read a DLTdv ``xypts.csv`` as a fishtrack points table (see the module's docstring).

    `bodypart_map` names DLTdv's points for head, mid and tail (default: points named
    so, else the file's first three points, pt1, pt2, pt3); `camera` picks the camera
    of a multi-camera file; `origin` is ``"top-left"`` (DLTdv8) or ``"bottom-left"``
    (DLTdv5 to 7, needs `image_size_px` = (width, height)). Row *i* is frame *i - 1*
    (from 0); rows with no point are left out. ``source`` is 'manual', ``quality`` NaN.
    """
    path = Path(path)
    if origin not in DLTDV_ORIGINS:
        raise OptionError(f"{{dltdv_origin}}: invalid origin {origin!r}; must be one of {list(DLTDV_ORIGINS)}",
                          "dltdv_origin")
    height = None
    if origin == "bottom-left":
        if image_size_px is None:
            raise OptionError(f"'{path}': DLTdv5-7 points (origin bottom-left) are flipped with the image height; "
                              f"give {{image_size_px}} WIDTHxHEIGHT or the video", "image_size_px")
        height = float(parse_image_size(image_size_px)[1])
    rows = list(csv.reader(io.StringIO(read_text_file(path, "DLTdv CSV"))))
    if not rows or not rows[0]:
        raise PointsError(f"'{path}' is empty; expected a DLTdv xypts header row pt1_cam1_X, pt1_cam1_Y, ...")
    columns = _dltdv_columns(rows[0], path)
    chosen_camera = _choose_camera(sorted({c for _, c in columns}), camera, path)
    points = [p for p, c in columns if c == chosen_camera]
    chosen = map_names(points, bodypart_map, path, "DLTdv point")
    body = rows[1:]
    for i, row in enumerate(body):
        if row and len(row) != len(rows[0]):
            raise PointsError(f"'{path}' line {i + 2}: expected {len(rows[0])} fields, but got {len(row)}")
    body = [r if r else [""] * len(rows[0]) for r in body]
    values = _numbers(body, path, 2, [c.strip() for c in rows[0]])
    xy = np.full((len(body), len(KEYPOINTS), 2), np.nan)
    for j, k in enumerate(KEYPOINTS):
        axes = columns[(chosen[k], chosen_camera)]
        xy[:, j, 0] = values[:, axes["x"]] - 1.0
        xy[:, j, 1] = height - values[:, axes["y"]] if height is not None else values[:, axes["y"]] - 1.0
    return _points_table(np.arange(len(body)), xy, path)


# == Tracker ======================================================================================
def _tracker_rows(path: Path):
    """(names row, column-name row, data rows, first data line, delimiter) of a Tracker export."""
    lines = read_text_file(path, "Tracker export").splitlines()
    start = 1 if lines and lines[0].strip().lower().startswith("#multi") else 0
    delimiter = _delimiter(lines[start + 1]) if len(lines) > start + 1 else None
    if delimiter is None:
        raise PointsError(f"'{path}' is not a Tracker data export: expected a row of track names, then a row of "
                          f"column names starting with t (time) and holding x and y")
    names_row, column_row = (list(csv.reader([lines[i]], delimiter=delimiter))[0] for i in (start, start + 1))
    data = [list(csv.reader([line], delimiter=delimiter))[0] for line in lines[start + 2:] if line.strip()]
    return names_row, column_row, data, start + 3, delimiter


def _tracker_tracks(names_row: list[str], column_row: list[str], path: Path) -> dict:
    """{track name: {column name: column}}: each track's columns run from its name to the next name."""
    column_row = [c.strip() for c in column_row]
    while column_row and column_row[-1] == "":
        column_row.pop()  # Tracker ends the row with a delimiter
    starts = [(j, n.strip()) for j, n in enumerate(names_row) if j > 0 and n.strip()]
    if not starts:
        raise PointsError(f"'{path}': expected the track names (point masses) in the row above the column names, "
                          f"but it is empty")
    tracks = {}
    for i, (j, name) in enumerate(starts):
        end = starts[i + 1][0] if i + 1 < len(starts) else len(column_row)
        cols = {column_row[c]: c for c in range(j, min(end, len(column_row)))}
        if "x" not in cols or "y" not in cols:
            raise PointsError(f"'{path}': track {name!r} has the columns {list(cols)}; expected x and y (export "
                              f"the point masses' positions)")
        tracks[name] = cols
    return tracks


def _tracker_frames(values, tracks: dict, chosen: dict, fps, path: Path) -> np.ndarray:
    """Frame numbers: a ``frame`` column of the chosen tracks, else t x fps."""
    for k in KEYPOINTS:
        if "frame" in tracks[chosen[k]]:
            frames = values[:, tracks[chosen[k]]["frame"]]
            other = [values[:, tracks[chosen[m]]["frame"]] for m in KEYPOINTS if "frame" in tracks[chosen[m]]]
            return np.nanmax(np.column_stack(other), axis=1) if len(other) > 1 else frames
    if fps is None:
        raise OptionError(f"'{path}' has no frame column, so its frames are t x fps; give the frame rate "
                          f"({{fps}})", "fps")
    return np.round(values[:, 0] * float(fps))


def read_tracker_export(path, *, bodypart_map=None, image_size_px=None, fps: float | None = None) -> pd.DataFrame:
    """Read a Tracker data export (point masses, default coordinate system) as a points table.

    `bodypart_map` names the point masses for head, mid and tail (default: tracks named
    so, else the first three); `image_size_px` = (width, height) of the video is needed
    to move the origin from the image centre; `fps` turns ``t`` into frames when the
    export has no ``frame`` column. ``source`` is 'manual', ``quality`` NaN.
    """
    path = Path(path)
    names_row, column_row, data, first_line, delimiter = _tracker_rows(path)
    tracks = _tracker_tracks(names_row, column_row, path)
    chosen = map_names(list(tracks), bodypart_map, path, "Tracker track")
    if image_size_px is None:
        raise OptionError(f"'{path}': Tracker's x, y are measured from the image centre, so reading them needs the "
                          f"image size; give {{image_size_px}} WIDTHxHEIGHT or the video", "image_size_px")
    width, height = parse_image_size(image_size_px)
    header = [c.strip() or f"column {j + 1}" for j, c in enumerate(column_row)]
    values = _numbers([r + [""] * (len(header) - len(r)) for r in data], path, first_line, header,
                      decimal_comma=delimiter != ",")
    xy = np.full((len(data), len(KEYPOINTS), 2), np.nan)
    for j, k in enumerate(KEYPOINTS):
        cols = tracks[chosen[k]]
        xy[:, j, 0] = values[:, cols["x"]] + width // 2 - 0.5
        xy[:, j, 1] = height // 2 - values[:, cols["y"]] - 0.5
    _check_inside(xy, width, height, path, first_line)
    frames = _tracker_frames(values, tracks, chosen, fps, path)
    return _points_table(frames, xy, path, times=values[:, 0])


def _check_inside(xy: np.ndarray, width: int, height: int, path: Path, first_line: int) -> None:
    outside = (xy[..., 0] < -0.5) | (xy[..., 0] > width - 0.5) | (xy[..., 1] < -0.5) | (xy[..., 1] > height - 0.5)
    if outside.any():
        i, j = (int(v[0]) for v in np.nonzero(outside))
        raise PointsError(f"'{path}' line {first_line + i}: the {KEYPOINTS[j]} point falls outside the {width}x"
                          f"{height} image; expected an export in Tracker's default coordinate system (scale 1 "
                          f"pixel per unit, origin at the image centre, axes not rotated)")
