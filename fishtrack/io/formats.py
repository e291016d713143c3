"""Points files in every format fishtrack reads and writes: detection and dispatch.

* ``points``: fishtrack's ``points.csv`` (`fishtrack.io.tables`, the contract's columns);
* ``dlc-csv``: DeepLabCut ``.csv`` (`fishtrack.io.dlc`);
* ``dlc-h5``: DeepLabCut ``.h5`` / ``.hdf5`` (`fishtrack.io.dlc`, needs PyTables);
* ``movement-nc``: movement's poses dataset as ``.nc`` (`fishtrack.io.movement`, needs xarray);
* ``slp``: SLEAP labels ``.slp`` (`fishtrack.io.sleap`, needs sleap-io);
* ``sleap-h5``: SLEAP analysis HDF5 ``.h5`` (`fishtrack.io.sleap`, needs h5py);
* ``nwb``: NWB with ndx-pose's PoseEstimation ``.nwb`` (`fishtrack.io.nwb`, needs pynwb and ndx-pose);
* ``dltdv-csv`` (read only): DLTdv's ``*xypts.csv`` (`fishtrack.io.digitizers`);
* ``tracker-csv`` (read only): a Tracker (Open Source Physics) data export (`fishtrack.io.digitizers`).

A ``.csv`` is DeepLabCut's when its first field is ``scorer``, DLTdv's when its name ends
in ``xypts.csv`` or its header is DLTdv's ``pt1_cam1_X, ...``, Tracker's when its second row
is Tracker's column names (``t``, ``x``, ``y``; also for ``.txt`` / ``.tsv``), else a points.csv; when
writing, ``.csv`` means points.csv unless the format is given. An ``.h5`` is SLEAP's when
it has a ``track_occupancy`` dataset, else DeepLabCut's; when writing, ``.h5`` means
DeepLabCut unless the name ends in ``.analysis.h5`` (SLEAP's naming) or the format is given.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from fishtrack.errors import OptionError
from fishtrack.io import digitizers, dlc, movement, nwb, sleap
from fishtrack.io.tables import read_points_csv, write_points_csv

#: The formats read and written, by name.
FORMATS = ("points", "dlc-csv", "dlc-h5", "movement-nc", "slp", "sleap-h5", "nwb")
#: Formats read but never written, with why.
READ_ONLY = {
    "dltdv-csv": "DLTdv xypts.csv files are read only (fishtrack imports them)",
    "tracker-csv": "Tracker data export files are read only (fishtrack imports them)",
}
#: The format of each file name ending (``.csv`` is decided by the file's content or the format given).
SUFFIX_FORMATS = {".h5": "dlc-h5", ".hdf5": "dlc-h5", ".nc": "movement-nc", ".slp": "slp", ".nwb": "nwb"}
#: What each format is called in summary.json's ``inputs.points_format``.
SUMMARY_NAMES = {"points": "fishtrack", "dlc-csv": "deeplabcut", "dlc-h5": "deeplabcut", "movement-nc": "movement",
                 "slp": "sleap", "sleap-h5": "sleap", "nwb": "nwb", "dltdv-csv": "dltdv",
                 "tracker-csv": "tracker"}


def check_format(name) -> str:
    """`name` if it is a known format, else a one-line `OptionError` (field ``to``)."""
    if name in READ_ONLY:
        raise OptionError(f"{{to}} {name}: {READ_ONLY[name]}; write one of {list(FORMATS)}", "to")
    if name not in FORMATS:
        raise OptionError(f"{{to}}: unknown format {name!r}; expected one of {list(FORMATS)}", "to")
    return name


def read_format(path) -> str:
    """The format of an existing file: by its name ending, and for a CSV by its first field."""
    path = Path(path)
    fmt = SUFFIX_FORMATS.get(path.suffix.lower())
    if fmt == "dlc-h5" and sleap.is_sleap_analysis_h5(path):
        return "sleap-h5"
    if fmt is not None:
        return fmt
    if dlc.is_dlc_csv(path):
        return "dlc-csv"
    if digitizers.is_dltdv_csv(path):
        return "dltdv-csv"
    if digitizers.is_tracker_export(path):
        return "tracker-csv"
    return "points"


def write_format(path, to=None) -> str:
    """The format to write `path` in: `to` if given, else by its name ending (``.csv``: points)."""
    path = Path(path)
    if to is not None:
        return check_format(to)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "points"
    if path.name.lower().endswith(".analysis.h5"):
        return "sleap-h5"
    fmt = SUFFIX_FORMATS.get(suffix)
    if fmt is None:
        raise OptionError(f"'{path}': cannot tell the format from the name ending {suffix or '(none)'!r}; "
                          f"expected .csv, .h5, .hdf5, .nc, .slp or .nwb, or give {{to}} with one of "
                          f"{list(FORMATS)}", "to")
    return check_format(fmt)


def read_points_file(path, *, bodypart_map=None, min_likelihood: float = dlc.DEFAULT_MIN_LIKELIHOOD,
                     individual: str | None = None, fps: float | None = None, camera: int | None = None,
                     dltdv_origin: str | None = None, image_size_px=None) -> tuple[pd.DataFrame, str]:
    """(points table, format) of a file in any readable format (see `read_format`).

    `bodypart_map` applies to every format but points.csv; `min_likelihood` and
    `individual` to DeepLabCut, SLEAP, movement and NWB files; `fps` to a movement or
    NWB file whose times are in seconds without frame numbers or a rate, and to a
    Tracker export without a frame column; `camera` and `dltdv_origin` to DLTdv files;
    `image_size_px` (width, height) to Tracker exports and bottom-left DLTdv files.
    """
    fmt = read_format(path)
    if fmt == "points":
        return read_points_csv(path), fmt
    if fmt == "nwb":
        return nwb.read_nwb(path, bodypart_map=bodypart_map, min_likelihood=min_likelihood, individual=individual,
                            fps=fps), fmt
    if fmt == "dltdv-csv":
        return digitizers.read_dltdv_csv(path, bodypart_map=bodypart_map, camera=camera,
                                         origin=dltdv_origin or "top-left", image_size_px=image_size_px), fmt
    if fmt == "tracker-csv":
        return digitizers.read_tracker_export(path, bodypart_map=bodypart_map, image_size_px=image_size_px,
                                              fps=fps), fmt
    if fmt == "movement-nc":
        return movement.read_movement_nc(path, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                                         individual=individual, fps=fps), fmt
    if fmt in ("slp", "sleap-h5"):
        read = sleap.read_slp if fmt == "slp" else sleap.read_sleap_analysis_h5
        return read(path, bodypart_map=bodypart_map, min_likelihood=min_likelihood, individual=individual), fmt
    return dlc.read_dlc(path, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                        individual=individual), fmt


def write_points_file(points: pd.DataFrame, path, fmt: str, *, fps: float | None = None, video_path=None) -> Path:
    """Write `points` to `path` in format `fmt` (``time`` of movement files from `fps` when given,
    NWB timestamps from `fps`, needed; SLEAP files refer to `video_path`)."""
    fmt = check_format(fmt)
    if fmt == "slp":
        return sleap.write_slp(points, path, video_path=video_path)
    if fmt == "sleap-h5":
        return sleap.write_sleap_analysis_h5(points, path, video_path=video_path)
    if fmt == "points":
        return write_points_csv(points, path)
    if fmt == "dlc-csv":
        return dlc.write_dlc_csv(points, path)
    if fmt == "dlc-h5":
        return dlc.write_dlc_h5(points, path)
    if fmt == "nwb":
        return nwb.write_nwb(points, path, fps=fps)
    return movement.write_movement_nc(points, path, fps=fps)
