"""``fishtrack convert``: a points file from one format to another (points.csv, DeepLabCut, movement, SLEAP,
NWB; DLTdv and Tracker files as inputs only)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fishtrack.errors import OptionError, UsageError
from fishtrack.io import dlc, nwb, sleap
from fishtrack.io.digitizers import parse_image_size
from fishtrack.io.formats import read_format, read_points_file, write_format, write_points_file


def frame_rate(points, fps=None):
    """`fps` if given, else the file's (a movement file's ``fps``), else one that fits every
    finite ``time_s`` as frame / fps (to 10 microseconds), else None."""
    if fps is not None:
        return float(fps)
    if points.attrs.get("fps"):
        return float(points.attrs["fps"])
    times = points["time_s"].to_numpy(float)
    frames = points["frame"].to_numpy(float)
    ok = np.isfinite(times)
    if ok.sum() < 2 or times[ok][-1] <= times[ok][0]:
        return None
    rate = round(float((frames[ok][-1] - frames[ok][0]) / (times[ok][-1] - times[ok][0])), 4)
    if rate > 0 and np.allclose(frames[ok] / rate, times[ok], rtol=0, atol=1e-5):
        return rate
    return None


def _video_size(video) -> tuple[int, int]:
    from fishtrack.video.reader import open_video  # only when a digitizer file needs the frame size

    with open_video(video) as v:
        info = v.info(exact=False)
    return int(info.width), int(info.height)


def video_points(points_path, video, *, bodypart_map=None, min_likelihood=None, individual=None, camera=None,
                 dltdv_origin=None, image_size_px=None):
    """The points of `points_path` (any readable format) measured on the open `video` (a `Video`).

    A Tracker export and a bottom-left DLTdv file are read with the video's frame size
    (unless `image_size_px` is given), a Tracker export without a frame column with the
    video's frame rate.
    """
    size = parse_image_size(image_size_px)
    if size is None and read_format(points_path) in ("tracker-csv", "dltdv-csv"):
        height, width = video.frame_shape[:2]
        size = (int(width), int(height))
    fps = video.fps if math.isfinite(video.fps) and video.fps > 0 else None
    points, _ = read_points_file(points_path, bodypart_map=bodypart_map,
                                 min_likelihood=dlc.check_min_likelihood(min_likelihood), individual=individual,
                                 fps=fps, camera=camera, dltdv_origin=dltdv_origin, image_size_px=size)
    return points


def run_convert(in_path, *, out, to=None, fps=None, bodypart_map=None, min_likelihood=None,
                individual=None, video=None, camera=None, dltdv_origin=None, image_size_px=None) -> tuple[Path, int]:
    """Read `in_path` (any readable format) and write it to `out` in format `to` (or by its name).

    ``time_s`` (and a movement file's ``time``) is frame / fps, with `fps` given, else the
    input's own rate when it has one (a movement file's ``fps``, or a points.csv's
    ``time_s``); without either, movement files count time in frames and points.csv has
    no times. The output format is checked before the input is read, and the output is
    written atomically. SLEAP outputs refer to `video` (their frames' video). DLTdv and
    Tracker inputs take `camera`, `dltdv_origin` and `image_size_px` (default: `video`'s
    frame size, when a Tracker or DLTdv5-7 file needs it). Returns (the output path, the
    number of frames written).
    """
    out = Path(out)
    fmt = write_format(out, to)
    if fmt == "slp":
        sleap.sleap_io_module(out)  # the extra is there, before the input is read
    if fmt == "nwb":
        nwb.nwb_modules(out, "writing")
    size = parse_image_size(image_size_px)
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise OptionError(f"{{fps}} must be a positive number, but got {fps}", "fps")
    min_likelihood = dlc.check_min_likelihood(min_likelihood)
    if out.exists() and Path(in_path).exists() and out.resolve() == Path(in_path).resolve():
        raise UsageError(f"--out '{out}' is the input file; write the conversion to another file")
    in_fmt = read_format(in_path)
    if size is None and video is not None and in_fmt in ("tracker-csv", "dltdv-csv"):
        size = _video_size(video)
    points, _ = read_points_file(in_path, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                                 individual=individual, fps=fps, camera=camera, dltdv_origin=dltdv_origin,
                                 image_size_px=size)
    rate = frame_rate(points, fps)
    if rate is not None:
        points = points.copy()
        points["time_s"] = points["frame"].to_numpy(float) / rate
    write_points_file(points, out, fmt, fps=rate, video_path=video)
    return out, len(points)
