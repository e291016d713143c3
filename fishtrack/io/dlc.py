"""DeepLabCut files (CSV and HDF5, single- and multi-animal), both ways.

DeepLabCut writes one row per frame under a three-row header::

    scorer,DLC_resnet50_fishJan1shuffle1_100000,DLC_resnet50_...,...
    bodyparts,snout,snout,snout,tailbase,tailbase,tailbase,...
    coords,x,y,likelihood,x,y,likelihood,...
    0,312.5,240.1,0.998,...

Multi-animal files have an ``individuals`` row between ``scorer`` and ``bodyparts``.
The first column is the frame index (or, for labelled data, ``CollectedData_*``, an image
path, possibly split over three columns, whose trailing number is taken as the frame).
The ``.h5`` files hold the same table (pandas, PyTables ``format="table"``, key
``df_with_missing``) with a column MultiIndex named ``scorer`` / [``individuals`` /]
``bodyparts`` / ``coords``; reading and writing them needs PyTables (``fishtrack[dlc]``).
Pixel coordinates use the same convention as fishtrack's (x right, y down, origin at the
centre of the top-left pixel), so no offset is applied. movement and sleap-io read this layout too;
SLEAP itself writes its own files (`fishtrack.io.sleap`).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import OptionError, PointsError
from fishtrack.io.tables import atomic_path, read_text_file, validate_points, write_text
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
#: The key DeepLabCut stores its table under in ``.h5`` files.
H5_KEY = "df_with_missing"
#: File name endings read as DeepLabCut HDF5.
H5_SUFFIXES = (".h5", ".hdf5")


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


def check_min_likelihood(value) -> float:
    """`value` as a likelihood cut-off in [0, 1] (None: the default 0.6), else an `OptionError`
    (field ``min_likelihood``)."""
    if value is None:
        return DEFAULT_MIN_LIKELIHOOD
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise OptionError(f"{{min_likelihood}} must be a number from 0 to 1, but got {value!r}",
                          "min_likelihood") from None
    if not 0.0 <= number <= 1.0:
        raise OptionError(f"{{min_likelihood}} must be a number from 0 to 1, but got {value}", "min_likelihood")
    return number


@dataclasses.dataclass
class _Table:
    """A DeepLabCut table as read: row labels, (individual, bodypart, coord) columns, cells."""

    labels: list  # row labels: frame numbers or image paths, as text
    columns: list  # (individual or '', bodypart, coord in lower case) per column
    cells: np.ndarray  # (rows, columns): text (CSV) or float (HDF5)
    first_line: int | None  # the CSV line of the first data row (1-based), None for HDF5


def _read_csv_rows(path: Path) -> list[list[str]]:
    """The file's CSV rows, with one-line errors for a missing, unreadable or binary file."""
    return list(csv.reader(io.StringIO(read_text_file(path, "CSV"))))


def _header_names(names: list[str], path) -> list[str]:
    """The level names, checked: scorer, [individuals,] bodyparts, coords."""
    names = [str(n).strip().lower() for n in names]
    if names not in (["scorer", "bodyparts", "coords"], ["scorer", "individuals", "bodyparts", "coords"]):
        raise PointsError(f"'{path}': expected DeepLabCut header rows 'scorer', 'bodyparts', 'coords' (or "
                          f"'scorer', 'individuals', 'bodyparts', 'coords'), but got {names}")
    return names


def _csv_table(path: Path) -> _Table:
    """The header and data rows of a DeepLabCut CSV."""
    rows = _read_csv_rows(path)
    if len(rows) < 3 or not rows[0] or rows[0][0].strip().lower() != "scorer":
        raise PointsError(f"'{path}' is not a DeepLabCut CSV: expected header rows 'scorer', 'bodyparts', "
                          f"'coords'")
    n_header = 4 if len(rows) > 1 and rows[1] and rows[1][0].strip().lower() == "individuals" else 3
    names = _header_names([r[0] if r else "" for r in rows[:n_header]], path)
    # labelled data written by newer DeepLabCut splits the image path over the first columns
    n_index = 1
    while n_index < len(rows[0]) and not rows[0][n_index].strip():
        n_index += 1
    width = len(rows[0])
    header = [r + [""] * (width - len(r)) for r in rows[:n_header]]
    columns = []
    for j in range(n_index, width):
        level = {name: header[i][j].strip() for i, name in enumerate(names)}
        columns.append((level.get("individuals", ""), level["bodyparts"], level["coords"].lower()))
    body = [(i + n_header + 1, r) for i, r in enumerate(rows[n_header:]) if r and any(c.strip() for c in r)]
    for line, r in body:
        if len(r) < width:
            raise PointsError(f"'{path}' row {line}: expected {width} fields, but got {len(r)}")
    labels = ["/".join(c.strip() for c in r[:n_index] if c.strip()) for _, r in body]
    cells = np.array([r[n_index:width] for _, r in body], dtype=object).reshape(len(body), width - n_index)
    first = body[0][0] if body else n_header + 1
    if body and any(line != first + k for k, (line, _) in enumerate(body)):
        first = None  # blank lines inside: rows are named by their place among the data rows
    return _Table(labels, columns, cells, first)


def _h5_table(path: Path) -> _Table:
    """The table of a DeepLabCut ``.h5`` file (key ``df_with_missing``, or the file's only key)."""
    try:
        import tables  # noqa: F401  (pandas' HDF5 backend)
    except ImportError:
        raise PointsError(f"reading '{path}' (DeepLabCut HDF5) needs PyTables: pip install 'fishtrack[dlc]'") \
            from None
    if not path.is_file():
        raise PointsError(f"no such file: '{path}'")
    try:
        with pd.HDFStore(path, mode="r") as store:
            keys = [k.strip("/") for k in store.keys()]
            if H5_KEY not in keys and len(keys) != 1:
                raise PointsError(f"'{path}': expected a DeepLabCut table under the key '{H5_KEY}', but the "
                                  f"file has the keys {keys}")
            df = store.get(H5_KEY if H5_KEY in keys else keys[0])
    except PointsError:
        raise
    except Exception as exc:  # PyTables raises many kinds for a file that is not HDF5
        raise PointsError(f"'{path}' is not a readable DeepLabCut HDF5 file: {type(exc).__name__}") from None
    if not isinstance(df, pd.DataFrame) or not isinstance(df.columns, pd.MultiIndex):
        raise PointsError(f"'{path}': expected a DeepLabCut table with a column MultiIndex scorer / bodyparts / "
                          f"coords")
    names = _header_names(list(df.columns.names), path)
    columns = []
    for col in df.columns:
        level = dict(zip(names, (str(c).strip() for c in col)))
        columns.append((level.get("individuals", ""), level["bodyparts"], level["coords"].lower()))
    labels = ["/".join(str(p) for p in label) if isinstance(label, tuple) else str(label) for label in df.index]
    try:
        cells = df.to_numpy(dtype=float)
    except (TypeError, ValueError):
        raise PointsError(f"'{path}': expected numbers in every column of the DeepLabCut table") from None
    return _Table(labels, columns, cells, None)


def choose_individual(individuals: list[str], individual, path, what: str = "individuals") -> str:
    """The individual to read: `individual`, or the file's only one (``''`` in a single-animal
    file). `what` names the file's individuals in messages (e.g. PoseEstimation objects)."""
    if individuals == [""]:
        if individual is not None:
            warnings.warn(f"'{path}' is a single-animal file; the individual {individual!r} is ignored")
        return ""
    if individual is None:
        if len(individuals) > 1:
            raise OptionError(f"'{path}' has {len(individuals)} {what} {individuals}; pick one with "
                              f"{{individual}} NAME", "individual")
        return individuals[0]
    if individual not in individuals:
        raise OptionError(f"'{path}': {{individual}} {individual!r} is not in the file; it has the {what} "
                          f"{individuals}", "individual")
    return individual


def _individual_columns(table: _Table, individual, path) -> dict:
    """{bodypart: {coord: column}} of one individual (`individual`, or the file's only one)."""
    chosen = choose_individual(list(dict.fromkeys(c[0] for c in table.columns)), individual, path)
    columns: dict = {}
    for j, (ind, bp, co) in enumerate(table.columns):
        if ind == chosen:
            columns.setdefault(bp, {})[co] = j
    return columns


def choose_bodyparts(columns: dict, names: list[str], bodypart_map, path: Path) -> dict:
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


def _row_name(table: _Table, i: int) -> str:
    return f"row {table.first_line + i}" if table.first_line is not None else f"data row {i + 1}"


def _column_values(table: _Table, j: int, bodypart: str, coord: str, path) -> np.ndarray:
    """Column `j` as floats (empty, 'nan' and 'na' are NaN), naming the first cell that is not a number."""
    column = table.cells[:, j]
    if column.dtype != object:
        return column.astype(float)
    text = pd.Series(column, dtype=str).str.strip()
    missing = text.str.lower().isin(["", "nan", "na"])
    values = pd.to_numeric(text.where(~missing, "nan"), errors="coerce").to_numpy(float)
    bad = np.isnan(values) & ~missing.to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise PointsError(f"'{path}' {_row_name(table, i)} bodypart {bodypart!r} {coord}: expected a number, "
                          f"but got {text.iloc[i]!r}")
    return values


def _frame_index(label: str, row: str, path) -> int:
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
    raise PointsError(f"'{path}' {row}: expected a frame index or an image name with a frame number, "
                      f"but got {label!r}")


def check_likelihoods(likelihood: np.ndarray, names: list[str], row_name, path, what: str = "likelihood") -> None:
    """Raise a `PointsError` naming the first likelihood (rows x `names`) outside [0, 1]."""
    bad = np.isfinite(likelihood) & ((likelihood < 0) | (likelihood > 1))
    if bad.any():
        i, j = (int(v[0]) for v in np.nonzero(bad))
        raise PointsError(f"'{path}' {row_name(i)} bodypart {names[j]!r}: expected a {what} from 0 to 1, "
                          f"but got {likelihood[i, j]:g}")


def _points_from_table(table: _Table, path: Path, *, bodypart_map, min_likelihood: float, individual):
    """The points table of one individual; frames not analysed (every value empty) are left out."""
    columns = _individual_columns(table, individual, path)
    chosen = choose_bodyparts(columns, list(columns), bodypart_map, path)
    n = len(table.labels)
    xy = np.full((n, 3, 2), np.nan)
    likelihood = np.full((n, 3), np.nan)
    for j, k in enumerate(KEYPOINTS):
        coords = columns[chosen[k]]
        for a, co in enumerate(("x", "y")):
            xy[:, j, a] = _column_values(table, coords[co], chosen[k], co, path)
        if "likelihood" in coords:
            likelihood[:, j] = _column_values(table, coords["likelihood"], chosen[k], "likelihood", path)
    check_likelihoods(likelihood, [chosen[k] for k in KEYPOINTS], lambda i: _row_name(table, i), path)
    analysed = np.isfinite(xy).any(axis=(1, 2)) | np.isfinite(likelihood).any(axis=1)
    if not analysed.any():
        raise PointsError(f"'{path}' has no data rows; expected one row per frame")
    low = likelihood < min_likelihood
    n_low = int((low & np.isfinite(xy).all(axis=2)).sum())
    xy[low] = np.nan
    if n_low:
        warnings.warn(f"'{path}': {n_low} point(s) with likelihood below {min_likelihood} treated as missing")
    rows = np.flatnonzero(analysed)
    frames = np.array([_frame_index(table.labels[i], _row_name(table, i), path) for i in rows], np.int64)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        quality = np.nanmin(likelihood[rows], axis=1)
    data = {f"{k}_{a}_px": xy[rows, j, i] for j, k in enumerate(KEYPOINTS) for i, a in enumerate(("x", "y"))}
    df = pd.DataFrame({"frame": frames, "time_s": np.nan, **data, "width_px": np.nan, "source": "auto",
                       "quality": quality})
    return validate_points(df[list(POINT_COLUMNS)], path)


def is_dlc_h5(path) -> bool:
    """Whether `path` is named like a DeepLabCut HDF5 file (``.h5`` / ``.hdf5``)."""
    return Path(path).suffix.lower() in H5_SUFFIXES


def read_dlc(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD,
             individual: str | None = None) -> pd.DataFrame:
    """Read a DeepLabCut CSV or ``.h5`` (analysis output or labelled data) as a fishtrack points table.

    Parameters
    ----------
    path : path-like
        ``.h5`` / ``.hdf5`` are read as HDF5 (needs PyTables), anything else as CSV.
    bodypart_map : dict or str, optional
        Which bodypart is head, mid and tail, e.g. ``'head=snout,mid=body,tail=tailtip'``.
        Keypoints not mapped are looked up among `DEFAULT_NAMES`.
    min_likelihood : float
        Points with a lower likelihood become NaN (DeepLabCut's p-cutoff, default 0.6).
    individual : str, optional
        The animal of a multi-animal file; needed when the file has more than one.

    Returns
    -------
    DataFrame
        points.csv columns, one row per analysed frame (rows with every value empty, the
        frames DeepLabCut did not analyse, are left out); ``time_s`` and ``width_px`` are
        NaN, ``source`` is 'auto' and ``quality`` the lowest likelihood of the three points.

    Raises
    ------
    PointsError
        Not a DeepLabCut header, unknown bodyparts, bad numbers.
    OptionError
        A bad `min_likelihood`; several individuals and none chosen, or one not in the file.
    """
    path = Path(path)
    min_likelihood = check_min_likelihood(min_likelihood)
    table = _h5_table(path) if is_dlc_h5(path) else _csv_table(path)
    return _points_from_table(table, path, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                              individual=individual)


def read_dlc_csv(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD,
                 individual: str | None = None) -> pd.DataFrame:
    """Read a DeepLabCut CSV as a fishtrack points table (see `read_dlc`)."""
    path = Path(path)
    min_likelihood = check_min_likelihood(min_likelihood)
    return _points_from_table(_csv_table(path), path, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                              individual=individual)


def dlc_dataframe(points: pd.DataFrame, *, scorer: str = "fishtrack") -> pd.DataFrame:
    """A points table as DeepLabCut's single-animal pandas table (bodyparts head, mid, tail).

    One row for every frame from 0 to the last in `points` (DeepLabCut's analysis files
    have one per frame of the video); frames not in `points` are NaN throughout.
    ``likelihood`` is the row's ``quality`` for each of its points (missing points have
    empty x and y); where ``quality`` is missing it is 1 for a point present and 0 for a
    point missing, so a frame in `points` always has a likelihood and reads back.
    """
    points = validate_points(points)
    frames = points["frame"].to_numpy(np.int64)
    n = int(frames.max()) + 1
    columns = pd.MultiIndex.from_product([[scorer], list(KEYPOINTS), ["x", "y", "likelihood"]],
                                         names=["scorer", "bodyparts", "coords"])
    values = np.full((n, len(columns)), np.nan)
    quality = points["quality"].to_numpy(float)
    for j, k in enumerate(KEYPOINTS):
        x = points[f"{k}_x_px"].to_numpy(float)
        y = points[f"{k}_y_px"].to_numpy(float)
        present = np.isfinite(x) & np.isfinite(y)
        values[frames, 3 * j] = np.where(present, x, np.nan)
        values[frames, 3 * j + 1] = np.where(present, y, np.nan)
        values[frames, 3 * j + 2] = np.where(np.isfinite(quality), quality, np.where(present, 1.0, 0.0))
    return pd.DataFrame(values, index=pd.RangeIndex(n), columns=columns)


def format_dlc_csv(points: pd.DataFrame, *, scorer: str = "fishtrack") -> str:
    """A points table in DeepLabCut's single-animal CSV layout (see `dlc_dataframe`).

    Missing values are written ``NaN``, not as empty fields: pandas (so DeepLabCut and
    movement) would read a first data row of empty fields as the index's name.
    """
    return dlc_dataframe(points, scorer=scorer).to_csv(float_format="%.6f", na_rep="NaN", lineterminator="\n")


def write_dlc_csv(points: pd.DataFrame, path, *, scorer: str = "fishtrack") -> Path:
    """Write `points` as a DeepLabCut CSV, atomically (see `dlc_dataframe`)."""
    return write_text(format_dlc_csv(points, scorer=scorer), path)


def write_dlc_h5(points: pd.DataFrame, path, *, scorer: str = "fishtrack") -> Path:
    """Write `points` as a DeepLabCut ``.h5`` (key ``df_with_missing``, ``format="table"``), atomically."""
    path = Path(path)
    try:
        import tables  # noqa: F401  (pandas' HDF5 backend)
    except ImportError:
        raise PointsError(f"writing '{path}' (DeepLabCut HDF5) needs PyTables: pip install 'fishtrack[dlc]'") \
            from None
    df = dlc_dataframe(points, scorer=scorer)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PyTables' NaturalNameWarning and the like
        df.to_hdf(tmp, key=H5_KEY, format="table", mode="w")
    return path
