"""DeepLabCut CSV files (single animal), both ways.

DeepLabCut writes one row per frame under a three-row header::

    scorer,DLC_resnet50_fishJan1shuffle1_100000,DLC_resnet50_...,...
    bodyparts,snout,snout,snout,tailbase,tailbase,tailbase,...
    coords,x,y,likelihood,x,y,likelihood,...
    0,312.5,240.1,0.998,...

The first column is the frame index (or, for labelled data, an image path whose
trailing number is taken as the frame). Pixel coordinates use the same convention as
fishtrack's (x right, y down, origin at the centre of the top-left pixel), so no offset
is applied. SLEAP and movement export and import this layout too.
"""
from __future__ import annotations

import csv
import io
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import OptionError, PointsError
from fishtrack.io.tables import validate_points, write_text
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS

#: Bodypart names recognised without a `bodypart_map` (lower case, in order of preference).
DEFAULT_NAMES = {
    "head": ("head", "snout", "nose", "head_tip", "headtip", "rostrum", "mouth"),
    "mid": ("mid", "midbody", "mid_body", "body", "center", "centre", "centroid", "middle", "spine", "spine2",
            "trunk"),
    "tail": ("tail", "tailtip", "tail_tip", "tailend", "tail_end", "caudal", "caudal_fin", "fin_tip",
             "tail_fin", "tailfin"),
}
#: DeepLabCut's default p-cutoff: points below this likelihood are treated as missing.
DEFAULT_MIN_LIKELIHOOD = 0.6


def is_dlc_csv(path) -> bool:
    """Whether the file starts with DeepLabCut's ``scorer`` header row."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            first = f.readline()
    except OSError:
        return False
    return first.split(",", 1)[0].strip().strip('"').lower() == "scorer"


def parse_bodypart_map(text) -> dict:
    """``'head=snout,mid=body,tail=tailtip'`` (or a dict) -> {'head': 'snout', ...}."""
    if text is None:
        return {}
    if isinstance(text, dict):
        items = list(text.items())
    else:
        items = []
        for part in str(text).split(","):
            if not part.strip():
                continue
            if "=" not in part:
                raise OptionError(f"{{bodypart_map}} expected KEYPOINT=BODYPART pairs such as head=snout, "
                                  f"but got {part.strip()!r}", "bodypart_map")
            key, value = part.split("=", 1)
            items.append((key, value))
    mapping = {}
    for key, value in items:
        key, value = str(key).strip().lower(), str(value).strip()
        if key not in KEYPOINTS:
            raise OptionError(f"{{bodypart_map}}: invalid keypoint {key!r}; must be one of {list(KEYPOINTS)}",
                              "bodypart_map")
        if not value:
            raise OptionError(f"{{bodypart_map}}: empty bodypart name for {key!r}", "bodypart_map")
        mapping[key] = value
    return mapping


def _frame_index(label: str, row: int, path) -> int:
    label = label.strip()
    try:
        value = float(label)
        if value == int(value) and value >= 0:
            return int(value)
    except ValueError:
        pass
    digits = re.findall(r"(\d+)", Path(label).stem) if label else []
    if digits:
        return int(digits[-1])
    raise PointsError(f"'{path}' row {row}: expected a frame index or an image name with a frame number, "
                      f"but got {label!r}")


def _read_csv_rows(path: Path) -> list[list[str]]:
    """The file's CSV rows, with one-line errors for a missing, unreadable or binary file."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PointsError(f"no such file: '{path}'") from None
    except (PermissionError, IsADirectoryError):
        raise PointsError(f"cannot read '{path}': not a readable file") from None
    except UnicodeDecodeError:
        raise PointsError(f"'{path}' is not a text CSV file") from None
    return list(csv.reader(io.StringIO(text)))


def _check_header(rows: list[list[str]], path: Path) -> None:
    """Raise unless the rows start with a single-animal 'scorer', 'bodyparts', 'coords' header."""
    if len(rows) < 3 or not rows[0] or rows[0][0].strip().lower() != "scorer":
        raise PointsError(f"'{path}' is not a DeepLabCut CSV: expected header rows 'scorer', 'bodyparts', "
                          f"'coords'")
    header_names = [r[0].strip().lower() if r else "" for r in rows[:4]]
    if "individuals" in header_names:
        raise PointsError(f"'{path}' is a multi-animal DeepLabCut file (it has an 'individuals' row); "
                          f"expected a single-animal file")
    if header_names[1] != "bodyparts" or header_names[2] != "coords":
        raise PointsError(f"'{path}': expected DeepLabCut header rows 'scorer', 'bodyparts', 'coords', "
                          f"but got {[r[0] if r else '' for r in rows[:3]]}")


def _choose_bodyparts(columns: dict, names: list[str], bodypart_map, path: Path) -> dict:
    """{keypoint: bodypart}: from `bodypart_map`, else the first of `DEFAULT_NAMES` in the file."""
    mapping = parse_bodypart_map(bodypart_map)
    lower = {n.lower(): n for n in names}
    chosen = {}
    for k in KEYPOINTS:
        if k in mapping:
            if mapping[k] not in columns:
                raise PointsError(f"'{path}': the bodypart map's {k}={mapping[k]} names no bodypart; "
                                  f"the file has {names}")
            chosen[k] = mapping[k]
            continue
        for candidate in DEFAULT_NAMES[k]:
            if candidate in lower:
                chosen[k] = lower[candidate]
                break
        else:
            raise PointsError(f"'{path}': no bodypart for {k} (the file has {names}); "
                              f"give a bodypart map head=NAME,mid=NAME,tail=NAME (bodypart_map)")
    for bp in chosen.values():
        if "x" not in columns[bp] or "y" not in columns[bp]:
            raise PointsError(f"'{path}': bodypart {bp!r} lacks x or y coords; expected x, y, likelihood")
    return chosen


def _bodypart_values(row: list[str], coord_columns: dict, bodypart: str, line: int, path: Path) -> dict:
    """{'x': px, 'y': px, 'likelihood': p} of one bodypart in one data row (NaN where empty)."""
    vals = {}
    for co in ("x", "y", "likelihood"):
        if co not in coord_columns:
            continue
        cell = row[coord_columns[co]].strip()
        if cell.lower() in ("", "nan", "na"):
            vals[co] = math.nan
            continue
        try:
            vals[co] = float(cell)
        except ValueError:
            raise PointsError(f"'{path}' row {line} bodypart {bodypart!r} {co}: expected a number, "
                              f"but got {cell!r}") from None
    return vals


def _parse_data_rows(body: list[list[str]], n_cols: int, columns: dict, chosen: dict, min_likelihood: float,
                     path: Path):
    """(frames, {points.csv *_px column: values}, likelihood (N, 3), n_low) of the data rows;
    points below `min_likelihood` are NaN, `n_low` counts those that had coordinates."""
    frames = np.empty(len(body), np.int64)
    data = {c: np.full(len(body), np.nan) for c in POINT_COLUMNS if c.endswith("_px")}
    likelihood = np.full((len(body), 3), np.nan)
    n_low = 0
    for i, r in enumerate(body):
        line = i + 4
        if len(r) < n_cols:
            raise PointsError(f"'{path}' row {line}: expected {n_cols} fields, but got {len(r)}")
        frames[i] = _frame_index(r[0], line, path)
        for j, k in enumerate(KEYPOINTS):
            vals = _bodypart_values(r, columns[chosen[k]], chosen[k], line, path)
            like = vals.get("likelihood", math.nan)
            likelihood[i, j] = like
            if like < min_likelihood:
                if np.isfinite(vals["x"]):
                    n_low += 1
                vals["x"] = vals["y"] = math.nan
            data[f"{k}_x_px"][i] = vals["x"]
            data[f"{k}_y_px"][i] = vals["y"]
    return frames, data, likelihood, n_low


def read_dlc_csv(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD) -> pd.DataFrame:
    """Read a single-animal DeepLabCut CSV as a fishtrack points table.

    Parameters
    ----------
    path : path-like
    bodypart_map : dict or str, optional
        Which bodypart is head, mid and tail, e.g. ``'head=snout,mid=body,tail=tailtip'``.
        Keypoints not mapped are looked up among `DEFAULT_NAMES`.
    min_likelihood : float
        Points with a lower likelihood become NaN (DeepLabCut's p-cutoff, default 0.6).

    Returns
    -------
    DataFrame
        points.csv columns; ``time_s`` and ``width_px`` are NaN, ``source`` is 'auto' and
        ``quality`` the lowest likelihood of the three points.

    Raises
    ------
    PointsError
        Not a DeepLabCut header, multi-animal files, unknown bodyparts, bad numbers.
    """
    path = Path(path)
    rows = _read_csv_rows(path)
    _check_header(rows, path)
    bodyparts = [b.strip() for b in rows[1][1:]]
    coords = [c.strip().lower() for c in rows[2][1:]]
    columns = {}
    for j, (bp, co) in enumerate(zip(bodyparts, coords)):
        columns.setdefault(bp, {})[co] = j + 1
    chosen = _choose_bodyparts(columns, list(dict.fromkeys(bodyparts)), bodypart_map, path)
    body = [r for r in rows[3:] if r and any(cell.strip() for cell in r)]
    if not body:
        raise PointsError(f"'{path}' has no data rows; expected one row per frame")
    frames, data, likelihood, n_low = _parse_data_rows(body, len(rows[1]), columns, chosen, min_likelihood, path)
    if n_low:
        warnings.warn(f"'{path}': {n_low} point(s) with likelihood below {min_likelihood} treated as missing")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        quality = np.nanmin(likelihood, axis=1)
    df = pd.DataFrame({"frame": frames, "time_s": np.nan, **data, "width_px": np.nan, "source": "auto",
                       "quality": quality})
    return validate_points(df[list(POINT_COLUMNS)], path)


def format_dlc_csv(points: pd.DataFrame, *, scorer: str = "fishtrack") -> str:
    """A points table in DeepLabCut's single-animal CSV layout (bodyparts head, mid, tail).

    ``likelihood`` is the row's ``quality`` (1 where it is missing but the point is
    present); missing points are empty fields.
    """
    points = validate_points(points)
    lines = [
        ",".join(["scorer"] + [scorer] * 9),
        ",".join(["bodyparts"] + [k for k in KEYPOINTS for _ in range(3)]),
        ",".join(["coords"] + ["x", "y", "likelihood"] * 3),
    ]
    quality = points["quality"].to_numpy(float)

    def fmt(v):
        return f"{v:.6f}" if np.isfinite(v) else ""

    for i, frame in enumerate(points["frame"].to_numpy(np.int64)):
        cells = [str(int(frame))]
        for k in KEYPOINTS:
            x = float(points[f"{k}_x_px"].iloc[i])
            y = float(points[f"{k}_y_px"].iloc[i])
            present = np.isfinite(x) and np.isfinite(y)
            like = (quality[i] if np.isfinite(quality[i]) else 1.0) if present else math.nan
            cells += [fmt(x), fmt(y), fmt(like)]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write_dlc_csv(points: pd.DataFrame, path, *, scorer: str = "fishtrack") -> Path:
    """Write `points` as a DeepLabCut CSV, atomically (see `format_dlc_csv`)."""
    return write_text(format_dlc_csv(points, scorer=scorer), path)
