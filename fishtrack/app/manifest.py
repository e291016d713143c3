"""Batch files: trial manifests (CSV or TOML), completion markers, trial folders.

A manifest lists trials and their per-trial options. Both forms hold the same keys
(`MANIFEST_KEYS`); an empty CSV cell, or a key left out, means "use the batch's
command-line value".

CSV, one row per trial::

    video,name,start,end,step,fps,bias,body_width_m
    trial1.avi,,119,414,4,30,0.2,0.0508
    trial2.avi,fast,,,,,-0.1,

TOML, an optional ``[defaults]`` table and one ``[[trial]]`` table per trial::

    [defaults]
    fps = 30.0
    step = 2

    [[trial]]
    video = "trial1.avi"
    bias = 0.2
    body_width_m = 0.0508

Relative ``video`` paths are taken relative to the manifest's folder. Unknown keys are
errors (with a hint when the key only lacks its unit, e.g. ``body_width`` ->
``body_width_m``), and so are values in the wrong unit (a body width of 50.8 "metres").

The completion marker ``done.json`` is the last file written into a trial's folder; it
records the input's size and modification time and the options the trial ran with, so
a rerun can tell a complete, up-to-date trial from one to redo.
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from fishtrack.config import read_toml
from fishtrack.errors import ConfigError, OutputError, PointsError
from fishtrack.io.tables import read_json, write_json

#: Keys a manifest may give per trial, with their types.
MANIFEST_KEYS = {
    "video": str,  # the video file, image folder or glob (required)
    "name": str,  # the trial's folder name (default: the video's file name without suffix)
    "start": int,  # first frame, 0-based
    "end": int,  # last frame, inclusive
    "step": int,  # the 2007 'interval'
    "fps": float,  # frames per second, overriding the container's
    "bias": float,  # the trial's tail bias B (runs the model comparison)
    "body_width_m": float,  # true body width, m (calibration)
    "body_length_m": float,  # true body length, m
}
#: Plausible ranges of the length keys, metres: outside them the value is in the wrong unit.
_LENGTH_RANGES_M = {"body_width_m": (1e-4, 2.0), "body_length_m": (1e-3, 10.0)}
#: Names people write without a unit, and what they mean.
_UNITLESS_HINTS = {"body_width": "body_width_m", "width": "body_width_m", "body_width_mm": "body_width_m",
                   "body_width_cm": "body_width_m", "body_width_in": "body_width_m",
                   "body_length": "body_length_m", "length": "body_length_m",
                   "body_length_mm": "body_length_m", "body_length_cm": "body_length_m",
                   "frame_rate": "fps", "interval": "step", "first": "start", "last": "end",
                   "path": "video", "file": "video", "trial": "name", "b": "bias"}

DONE_MARKER = "done.json"
BATCH_LOCK = ".fishtrack-batch.lock"


@dataclass(frozen=True)
class ManifestEntry:
    """One trial of a manifest.

    Attributes
    ----------
    video : str
        The video path, resolved against the manifest's folder.
    options : dict
        Only the keys the manifest gives for this trial (``name``, ``start``, ...), typed.
    line : str
        Where the trial is in the manifest (``'trials.csv' line 3``), for messages.
    """

    video: str
    options: dict = field(default_factory=dict)
    line: str = ""


def _unknown_key_message(source: str, key: str) -> str:
    hint = _UNITLESS_HINTS.get(key.lower())
    allowed = ", ".join(MANIFEST_KEYS)
    if hint:
        return (f"{source}: unknown key '{key}'; did you mean '{hint}'? "
                f"(lengths are in metres, with '_m' in the name); expected some of: {allowed}")
    return f"{source}: unknown key '{key}'; expected some of: {allowed}"


def _typed(source: str, key: str, value):
    """`value` as the type of manifest key `key`, with a one-line error naming `source`."""
    kind = MANIFEST_KEYS[key]
    if kind is str:
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(f"{source}: '{key}' expected a non-empty text, but got {value!r}")
        return value.strip()
    unit = " of metres" if key.endswith("_m") else ""
    if isinstance(value, bool):
        raise ConfigError(f"{source}: '{key}' expected a number{unit}, but got {value!r}")
    if isinstance(value, str):
        text = value.strip()
        try:
            number = float(text)
        except ValueError:
            raise ConfigError(f"{source}: '{key}' expected a number{unit}, but got {value!r}") from None
    elif isinstance(value, (int, float)):
        number = float(value)
    else:
        raise ConfigError(f"{source}: '{key}' expected a number{unit}, but got {value!r}")
    if not math.isfinite(number):
        raise ConfigError(f"{source}: '{key}' expected a finite number, but got {value!r}")
    if kind is int:
        if number != round(number):
            raise ConfigError(f"{source}: '{key}' expected a whole frame number, but got {value!r}")
        number = int(round(number))
        if key == "step" and number < 1:
            raise ConfigError(f"{source}: 'step' expected a whole number >= 1, but got {value!r}")
        if key in ("start", "end") and number < 0:
            raise ConfigError(f"{source}: '{key}' expected a frame index >= 0, but got {value!r}")
        return number
    if key == "fps" and not number > 0:
        raise ConfigError(f"{source}: 'fps' expected a positive frame rate, but got {value!r}")
    if key in _LENGTH_RANGES_M:
        low, high = _LENGTH_RANGES_M[key]
        if not low <= number <= high:
            guess = " (is it in millimetres or inches?)" if number > high else ""
            raise ConfigError(
                f"{source}: '{key}' expected metres between {low:g} and {high:g} "
                f"(e.g. 0.0508 for a 2-inch body), but got {value!r}{guess}"
            )
    return number


def _check_keys(source: str, values: dict):
    for key in values:
        if key not in MANIFEST_KEYS:
            raise ConfigError(_unknown_key_message(source, str(key)))


def _resolve_video(video: str, base: Path) -> str:
    path = Path(os.path.expanduser(video))
    return str(path if path.is_absolute() else base / path)


def _entry(source: str, values: dict, base: Path) -> ManifestEntry:
    _check_keys(source, values)
    if "video" not in values:
        raise ConfigError(f"{source}: no 'video'; expected the trial's video file")
    options = {key: _typed(source, key, value) for key, value in values.items()}
    if "start" in options and "end" in options and options["end"] < options["start"]:
        raise ConfigError(f"{source}: 'end' {options['end']} is before 'start' {options['start']}")
    if "name" in options:
        name = options["name"]
        if name in (".", "..") or "/" in name or "\\" in name or name.startswith("."):
            raise ConfigError(f"{source}: 'name' {name!r} is not a usable folder name; "
                              "expected letters, digits, - or _")
    video = _resolve_video(options.pop("video"), base)
    return ManifestEntry(video=video, options=options, line=source)


def _read_csv_manifest(path: Path) -> list[ManifestEntry]:
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True, comment="#")
    except FileNotFoundError:
        raise ConfigError(f"no such file: '{path}'") from None
    except PermissionError:
        raise ConfigError(f"cannot read '{path}': permission denied") from None
    except pd.errors.EmptyDataError:
        raise ConfigError(f"'{path}' is empty; expected a CSV manifest with a header row "
                          f"(video,start,end,step,fps,bias,body_width_m)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"'{path}' is not a readable CSV manifest: {msg}") from None
    columns = [str(c).strip() for c in df.columns]
    for column in columns:
        if column not in MANIFEST_KEYS:
            raise ConfigError(_unknown_key_message(f"'{path}' header", column))
    if "video" not in columns:
        raise ConfigError(f"'{path}' has no 'video' column; expected a header such as "
                          f"video,start,end,step,fps,bias,body_width_m")
    df.columns = columns
    entries = []
    for i, row in enumerate(df.itertuples(index=False)):
        values = {k: v for k, v in zip(columns, row) if isinstance(v, str) and v.strip() != ""}
        entries.append(_entry(f"'{path}' line {i + 2}", values, path.parent))
    return entries


def _read_toml_manifest(path: Path) -> list[ManifestEntry]:
    data = read_toml(path)
    for key in data:
        if key not in ("defaults", "trial"):
            raise ConfigError(f"'{path}': unknown top-level key '{key}'; expected an optional [defaults] table "
                              f"and [[trial]] tables")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ConfigError(f"'{path}': 'defaults' expected a table, but got {defaults!r}")
    _check_keys(f"'{path}' [defaults]", defaults)
    if "video" in defaults or "name" in defaults:
        raise ConfigError(f"'{path}' [defaults]: 'video' and 'name' belong in each [[trial]]")
    trials = data.get("trial", [])
    if not isinstance(trials, list) or not all(isinstance(t, dict) for t in trials):
        raise ConfigError(f"'{path}': 'trial' expected [[trial]] tables, but got {type(trials).__name__}")
    return [_entry(f"'{path}' trial {i + 1}", {**defaults, **trial}, path.parent)
            for i, trial in enumerate(trials)]


def read_manifest(path) -> list[ManifestEntry]:
    """Read a batch manifest, CSV (``.csv``) or TOML (``.toml``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of ManifestEntry, in the manifest's order.

    Raises
    ------
    ConfigError
        For a missing or unreadable file, unknown keys, values of the wrong type or
        unit, or a manifest listing no trials; the message names the file and line.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"'{path}' is a directory; expected a manifest file (.csv or .toml)")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        entries = _read_csv_manifest(path)
    elif suffix == ".toml":
        entries = _read_toml_manifest(path)
    else:
        raise ConfigError(f"'{path}': unknown manifest type '{suffix or '(none)'}'; expected .csv or .toml")
    if not entries:
        raise ConfigError(f"'{path}' lists no trials")
    return entries


# -- inputs, completion markers, trial folders ----------------------------------------------
def input_fingerprint(video) -> dict:
    """Size and modification time of a video file, or of an image folder / glob's files.

    Returns
    -------
    dict with ``path``, ``size_bytes``, ``mtime_ns`` (the newest file's) and ``n_files``;
    ``size_bytes`` is None when the input does not exist.
    """
    from fishtrack.video.reader import IMAGE_EXTENSIONS

    video = str(video)
    if os.path.isdir(video):
        files = [os.path.join(video, f) for f in os.listdir(video) if f.lower().endswith(IMAGE_EXTENSIONS)]
    elif any(ch in video for ch in "*?["):
        import glob

        files = [f for f in glob.glob(video) if f.lower().endswith(IMAGE_EXTENSIONS)]
    else:
        files = [video]
    size, mtime = 0, 0
    try:
        for f in files:
            st = os.stat(f)
            size += st.st_size
            mtime = max(mtime, st.st_mtime_ns)
    except OSError:
        return {"path": video, "size_bytes": None, "mtime_ns": None, "n_files": len(files)}
    return {"path": video, "size_bytes": size, "mtime_ns": mtime, "n_files": len(files)}


def read_done_marker(trial_dir) -> dict | None:
    """The completion marker of a trial folder, or None when there is none (or it is unreadable)."""
    path = Path(trial_dir) / DONE_MARKER
    if not path.is_file():
        return None
    try:
        marker = read_json(path)
    except PointsError:
        return None
    return marker if isinstance(marker, dict) else None


def write_done_marker(trial_dir, marker: dict) -> Path:
    """Write ``done.json`` (atomically), listing every file of the folder with its size."""
    trial_dir = Path(trial_dir)
    files = {}
    for f in sorted(trial_dir.rglob("*")):
        if f.is_file() and f.name != DONE_MARKER:
            files[f.relative_to(trial_dir).as_posix()] = f.stat().st_size
    return write_json({**marker, "files": files}, trial_dir / DONE_MARKER)


def marker_files_intact(trial_dir, marker: dict) -> bool:
    """Whether every file ``done.json`` lists is still there with its recorded size."""
    trial_dir = Path(trial_dir)
    files = marker.get("files")
    if not isinstance(files, dict):
        return False
    for name, size in files.items():
        try:
            if (trial_dir / name).stat().st_size != size:
                return False
        except OSError:
            return False
    return True


def remove_tree(path) -> None:
    """Remove a folder and everything in it, if it exists."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        with contextlib.suppress(OSError):
            path.unlink()


def fresh_dir(path) -> Path:
    """An empty folder at `path` (whatever was there is removed)."""
    path = Path(path)
    remove_tree(path)
    try:
        path.mkdir(parents=True)
    except OSError as exc:
        raise OutputError(f"cannot create '{path}': {exc.strerror or exc}") from exc
    return path


def publish_dir(partial, final) -> Path:
    """Move a finished folder `partial` to `final`, replacing an older `final`.

    Each step is one ``rename``: the old folder is first moved aside, then the new one
    into place, so a crash at any point leaves either the old complete folder, the new
    complete one, or none (never a mix); a rerun redoes a trial with no folder.
    """
    partial, final = Path(partial), Path(final)
    old = final.with_name(f".{final.name}.old")
    try:
        remove_tree(old)
        if final.exists():
            os.replace(final, old)
        os.replace(partial, final)
    except OSError as exc:
        raise OutputError(f"cannot move '{partial}' to '{final}': {exc.strerror or exc}") from exc
    remove_tree(old)
    return final


@contextlib.contextmanager
def batch_lock(out_dir):
    """Hold ``out_dir/.fishtrack-batch.lock`` (an exclusive `fcntl.flock`) while a batch runs.

    A second batch writing into the same folder would remove the first one's
    ``.partial`` trial folders under it; it is refused instead. On a file system without
    ``flock`` (or on Windows) the batch runs unlocked.

    Raises
    ------
    OutputError
        When another batch holds the lock (the message gives its process id).
    """
    path = Path(out_dir) / BATCH_LOCK
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    try:
        handle = open(path, "a+b", buffering=0)  # noqa: SIM115 - held for the whole batch; unbuffered
    except OSError as exc:
        raise OutputError(f"cannot write '{path}': {exc.strerror or exc}") from exc
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().decode(errors="replace").strip() or "another process"
            raise OutputError(f"another fishtrack batch ({holder}) is writing into '{out_dir}'; "
                              f"wait for it to finish, or give another --out") from None
        except OSError:
            pass  # no flock on this file system: run unlocked
        with contextlib.suppress(OSError):  # only a note for the message above (the disk may be full)
            handle.seek(0)
            handle.truncate()
            handle.write(f"pid {os.getpid()}\n".encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            handle.close()
