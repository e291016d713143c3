"""Points / kinematics tables and JSON: reading with schema checks, atomic writing.

Every write goes to a temporary file beside the target, is flushed to disk, then renamed
over the target, so a crash or a full disk never leaves a half-written file behind and
never destroys the previous version.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import OutputError, PointsError
from fishtrack.schema import POINT_COLUMNS, POINT_COORD_COLUMNS, POINT_SOURCES


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Read once at import: os.umask is process-wide, so reading it later could race with
# file creation in other threads (the picker's server is threaded).
_UMASK = _read_umask()


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".tmp"):
    """A temporary path beside `path` for a library that writes files by name (PyTables,
    netCDF, an ffmpeg process); on success it is renamed over `path`, on any error removed,
    `path` left as it was. The temporary name ends in `suffix` (for a writer that picks
    the format by the name's ending); it exists, empty, when handed over.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
        os.close(fd)
        os.chmod(tmp, 0o666 & ~_UMASK)
    except OSError as exc:
        raise OutputError(f"cannot write '{path}': {exc.strerror or exc}") from exc
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OutputError(f"cannot write '{path}': {exc.strerror or exc}") from exc
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path, mode="w", **open_kwargs):
    """Open a temporary file beside `path`; on success rename it over `path`.

    On any error the temporary file is removed and `path` is left as it was.
    """
    with atomic_path(path) as tmp, open(tmp, mode, **open_kwargs) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


def write_text(text: str, path) -> Path:
    """Write `text` to `path` atomically as UTF-8, newlines untranslated; return the path."""
    with atomic_write(path, "w", encoding="utf-8", newline="") as f:
        f.write(text)
    return Path(path)


def write_bytes(data: bytes, path) -> Path:
    """Write `data` to `path` atomically; return the path."""
    with atomic_write(path, "wb") as f:
        f.write(data)
    return Path(path)


def _json_clean(obj):
    """NaN / inf become null (JSON has no NaN); numpy scalars and arrays become Python."""
    if isinstance(obj, dict):
        return {str(k): _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_clean(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(obj, path) -> Path:
    """Write `obj` as indented JSON; NaN and inf are written as null."""
    return write_text(json.dumps(_json_clean(obj), indent=2, allow_nan=False) + "\n", path)


def read_text_file(path, what: str) -> str:
    """A UTF-8 text file's text, with one-line PointsErrors for a missing, unreadable or
    binary file (`what` names the kind of file expected)."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PointsError(f"no such file: '{path}'") from None
    except (PermissionError, IsADirectoryError):
        raise PointsError(f"cannot read '{path}': not a readable file") from None
    except UnicodeDecodeError:
        raise PointsError(f"'{path}' is not a text {what} file") from None


def read_json(path) -> dict:
    """Read a JSON file, with one-line PointsErrors for a missing, unreadable or invalid file."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise PointsError(f"no such file: '{path}'") from None
    except PermissionError:
        raise PointsError(f"cannot read '{path}': permission denied") from None
    except json.JSONDecodeError as exc:
        raise PointsError(f"'{path}' is not valid JSON: {exc.msg} at line {exc.lineno}") from None


def write_csv(df: pd.DataFrame, path, *, float_format: str = "%.6f") -> Path:
    """Write a DataFrame as CSV (no index), NaN as an empty field."""
    return write_text(df.to_csv(index=False, float_format=float_format, na_rep=""), path)


class CsvStream:
    """A CSV written block by block, atomically: ``with CsvStream(path) as out: out.write(df)``
    for each block in order (the header once); the file appears at `path` only when the
    ``with`` block ends without an error. The bytes are those of `write_csv` of the
    blocks joined."""

    def __init__(self, path, *, float_format: str = "%.6f", validate=None):
        self.path, self.float_format, self.validate = Path(path), float_format, validate
        self._atomic = self._file = None
        self._written = False
        self.n_rows = 0

    def __enter__(self):
        self._atomic = atomic_write(self.path, "w", encoding="utf-8", newline="")
        self._file = self._atomic.__enter__()
        return self

    def write(self, df: pd.DataFrame) -> None:
        """Append one block's rows."""
        if self.validate is not None:
            df = self.validate(df, self.path)
        try:
            self._file.write(df.to_csv(index=False, header=not self._written, float_format=self.float_format,
                                       na_rep=""))
        except OSError as exc:
            raise OutputError(f"cannot write '{self.path}': {exc.strerror or exc}") from exc
        self._written = True
        self.n_rows += len(df)

    def __exit__(self, *exc_info):
        return self._atomic.__exit__(*exc_info)


def read_csv_file(path, *, what: str = "CSV", **read_kwargs) -> pd.DataFrame:
    """`pandas.read_csv` with one-line errors naming the file (`what` names the kind)."""
    path = Path(path)
    if path.is_dir():
        raise PointsError(f"'{path}' is a directory; expected a {what} file")
    try:
        return pd.read_csv(path, **read_kwargs)
    except FileNotFoundError:
        raise PointsError(f"no such file: '{path}'") from None
    except PermissionError:
        raise PointsError(f"cannot read '{path}': permission denied") from None
    except pd.errors.EmptyDataError:
        raise PointsError(f"'{path}' is empty; expected a {what} with a header row") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise PointsError(f"'{path}' is not a readable CSV: {msg}") from None


def _read_csv_raw(path) -> pd.DataFrame:
    if Path(path).is_dir():
        raise PointsError(f"'{path}' is a directory; expected a points CSV file")
    return read_csv_file(path, dtype=str, keep_default_na=False, skipinitialspace=True)


def _to_numeric(df: pd.DataFrame, column: str, path) -> np.ndarray:
    """Parse a string column as float; empty and 'nan' are NaN; anything else is an error."""
    raw = df[column].astype(str).str.strip()
    # pandas 3 keeps None / NaN cells missing through astype(str): those are NaN too
    missing = raw.isna() | raw.str.lower().isin(["", "nan", "na", "null", "none"])
    values = pd.to_numeric(raw.where(~missing, "nan"), errors="coerce")
    bad = values.isna() & ~missing
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        hint = " (a repeated header row?)" if raw.iloc[row] == column else ""
        raise PointsError(
            f"'{path}' column '{column}' row {row + 2}: expected a number, but got {raw.iloc[row]!r}{hint}"
        )
    return values.to_numpy(dtype=float)


def validate_points(df: pd.DataFrame, path="points table") -> pd.DataFrame:
    """Check and normalise a points table (columns of `POINT_COLUMNS`).

    Returns a new DataFrame with numeric columns as float, ``frame`` as int, sorted by
    frame. Raises `PointsError` for missing columns, non-numeric values, non-integer or
    duplicate frames. inf becomes NaN with a warning; unsorted frames are sorted with a
    warning.
    """
    required = ["frame", *POINT_COORD_COLUMNS]
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise PointsError(
            f"'{path}' lacks column(s) {missing}; expected at least {required}"
        )
    df = df.copy()
    if len(df) == 0:
        raise PointsError(f"'{path}' has no rows; expected one row per frame")
    if pd.api.types.is_numeric_dtype(df["frame"]):
        frames = df["frame"].to_numpy(dtype=float)
    else:
        frames = _to_numeric(df, "frame", path)
    if not np.all(np.isfinite(frames)) or np.any(frames != np.round(frames)) or np.any(frames < 0):
        row = int(np.flatnonzero(~np.isfinite(frames) | (frames != np.round(frames)) | (frames < 0))[0])
        raise PointsError(
            f"'{path}' column 'frame' row {row + 2}: expected a non-negative whole frame index, "
            f"but got {df['frame'].iloc[row]!r}"
        )
    df["frame"] = frames.astype(np.int64)
    duplicated = df["frame"].duplicated()
    if duplicated.any():
        raise PointsError(
            f"'{path}' has duplicate frame {int(df['frame'][duplicated].iloc[0])}; expected one row per frame"
        )
    numeric = [c for c in ("time_s", *POINT_COORD_COLUMNS, "width_px", "quality") if c in df.columns]
    for column in numeric:
        if pd.api.types.is_numeric_dtype(df[column]):
            values = df[column].to_numpy(dtype=float)
        else:
            values = _to_numeric(df, column, path)
        n_inf = int(np.isinf(values).sum())
        if n_inf:
            warnings.warn(f"'{path}' column '{column}': {n_inf} infinite value(s) treated as missing (NaN)")
            values = np.where(np.isinf(values), np.nan, values)
        df[column] = values
    for column in ("width_px", "quality"):
        if column not in df.columns:
            df[column] = np.nan
    if "source" not in df.columns:
        df["source"] = "manual"
    df["source"] = df["source"].astype(str).str.strip().replace({"": "manual", "nan": "manual"})
    bad_source = ~df["source"].isin(POINT_SOURCES)
    if bad_source.any():
        raise PointsError(
            f"'{path}' column 'source': invalid value {df['source'][bad_source].iloc[0]!r}; "
            f"must be one of {list(POINT_SOURCES)}"
        )
    if not df["frame"].is_monotonic_increasing:
        warnings.warn(f"'{path}': frames were not in order; sorted by frame")
        df = df.sort_values("frame", kind="stable")
    df = df.reset_index(drop=True)
    extra = [c for c in df.columns if c not in POINT_COLUMNS]
    if "time_s" not in df.columns:
        df["time_s"] = np.nan
    return df[list(POINT_COLUMNS) + extra]


def read_points_csv(path) -> pd.DataFrame:
    """Read a points.csv (see `fishtrack.schema.POINT_COLUMNS`) with schema checks."""
    return validate_points(_read_csv_raw(path), path)


def write_points_csv(points: pd.DataFrame, path) -> Path:
    """Write points in the contract's column order, atomically."""
    points = validate_points(points, path)
    return write_csv(points, path)
