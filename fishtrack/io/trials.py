"""Reading an analysed trial folder (the output of ``fishtrack analyze --out DIR``)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from fishtrack.errors import PointsError
from fishtrack.io.tables import read_csv_file, read_json

#: Files of a trial folder that a report links to, when present.
TRIAL_DATA_FILES = ("points.csv", "kinematics.csv", "summary.json", "legacy.json", "points_dlc.csv", "overlay.mp4",
                    "overlay.avi")


def read_kinematics_csv(path) -> pd.DataFrame:
    """Read a kinematics.csv; numeric columns as float, empty fields as NaN.

    Raises `PointsError` for a missing, empty or unreadable file, or one without the
    ``time_s`` column.
    """
    path = Path(path)
    df = read_csv_file(path, what="kinematics CSV")
    if "time_s" not in df.columns:
        raise PointsError(f"'{path}' lacks column 'time_s'; expected a kinematics CSV "
                          f"(columns frame,time_s,...), but got columns {list(df.columns)[:6]}")
    return df


def present_data_files(path) -> list[str]:
    """The names of `TRIAL_DATA_FILES` (plus the 2007 text data file) present in folder `path`."""
    path = Path(path)
    names = [f for f in TRIAL_DATA_FILES if (path / f).is_file()]
    names += sorted(p.name for p in path.glob("*.txt") if p.is_file() and p.name != "error.txt")
    return names


def read_trial_dir(path) -> dict:
    """What a trial folder holds.

    Returns
    -------
    dict with keys
        ``name`` (folder name), ``path`` (Path), ``summary`` (dict or None),
        ``kinematics`` (DataFrame or None), ``error`` (str or None: the folder's
        ``error.txt`` when a batch run failed, or why the folder could not be read) and
        ``files`` (the names in `TRIAL_DATA_FILES` that exist).

    Raises `PointsError` when `path` is not a folder.
    """
    path = Path(path)
    if not path.is_dir():
        raise PointsError(f"no such trial folder: '{path}' (expected the output folder of an analysis)")
    trial = {"name": path.resolve().name, "path": path, "summary": None, "kinematics": None, "error": None,
             "files": present_data_files(path)}
    error_file = path / "error.txt"
    if error_file.is_file():
        try:
            text = error_file.read_text(encoding="utf-8", errors="replace").strip()
        except OSError as exc:
            text = f"(error.txt unreadable: {exc.strerror or exc})"
        trial["error"] = " ".join(text.split()) or "failed (empty error.txt)"
        return trial  # a failure record wins over any stale outputs of an earlier run
    if not (path / "summary.json").is_file():
        if trial["error"] is None:
            trial["error"] = "no summary.json (the trial was not analysed, or its analysis failed)"
        return trial
    try:
        trial["summary"] = read_json(path / "summary.json")
        if not isinstance(trial["summary"], dict):
            raise PointsError(f"'{path / 'summary.json'}' holds a {type(trial['summary']).__name__}; "
                              "expected an object")
    except PointsError as exc:
        trial["summary"], trial["error"] = None, str(exc)
        return trial
    if (path / "kinematics.csv").is_file():
        try:
            trial["kinematics"] = read_kinematics_csv(path / "kinematics.csv")
        except PointsError as exc:
            trial["error"] = str(exc)
    return trial


def expand_trial_dirs(paths) -> list[Path]:
    """Trial folders from `paths`: a folder that is not itself a trial (no ``summary.json``
    or ``error.txt``) but holds trial folders (e.g. a batch's output folder) stands for
    them, in name order; hidden folders (``.name.partial``) are skipped."""
    out = []
    for path in map(Path, paths):
        is_trial = (path / "summary.json").is_file() or (path / "error.txt").is_file()
        children = []
        if path.is_dir() and not is_trial:
            children = sorted(c for c in path.iterdir() if c.is_dir() and not c.name.startswith(".")
                              and ((c / "summary.json").is_file() or (c / "error.txt").is_file()))
        out.extend(children or [path])
    return out


def read_batch_failures(path) -> list[tuple[str, str]]:
    """``(trial, error)`` pairs of a batch output folder's ``failures.json`` (none if absent).

    Raises `PointsError` when the file is not a JSON list of ``{"trial", "error"}`` objects.
    """
    path = Path(path) / "failures.json"
    if not path.is_file():
        return []
    records = read_json(path)
    if not isinstance(records, list) or not all(isinstance(r, dict) and "trial" in r for r in records):
        raise PointsError(f"'{path}' is not a batch failure list; expected [{{\"trial\": ..., \"error\": ...}}, ...]")
    return [(str(r["trial"]), " ".join(str(r.get("error") or "failed").split())) for r in records]
