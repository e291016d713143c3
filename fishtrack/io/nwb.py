"""NWB files with ndx-pose pose estimates (``.nwb``), both ways.

ndx-pose (https://github.com/rly/ndx-pose) keeps pose estimates in an NWB file's
processing module ``behavior`` (the place its README recommends):

* a ``PoseEstimation`` (one camera view, one animal) holding a ``PoseEstimationSeries``
  per keypoint: ``data`` (n, 2) x and y, ``confidence`` (n,) from 0 to 1, ``timestamps``
  (n,) in seconds, ``unit`` and ``reference_frame`` saying what (0, 0) is;
* a ``Skeletons`` container with the ``Skeleton`` (nodes and edges) the estimate links to.

fishtrack writes one ``PoseEstimation`` named ``PoseEstimation`` with the series
``head``, ``mid``, ``tail`` (the skeleton ``fish``: head-mid, mid-tail), confidence =
the row's ``quality`` for the points present (NaN for points missing), timestamps =
frame / fps exactly, and beside it a ``TimeSeries`` ``PoseEstimation_frame`` (unit
``frames``, the same timestamps) with the frame numbers, so that they come back exactly
whatever a reader does with times. Reading takes the frames from that series, else from
the timestamps times the frame rate (the linked source video's ``rate``, or `fps`).
Pixel coordinates are fishtrack's own (x right, y down, (0, 0) the centre of the
top-left pixel), as the ``reference_frame`` text says. Needs pynwb and ndx-pose:
``pip install 'fishtrack[nwb]'``; they are imported only when an NWB file is read or written.
"""
from __future__ import annotations

import datetime
import uuid
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import OptionError, PointsError
from fishtrack.io.dlc import (
    DEFAULT_MIN_LIKELIHOOD,
    check_likelihoods,
    check_min_likelihood,
    choose_bodyparts,
    choose_individual,
)
from fishtrack.io.tables import atomic_path, validate_points
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS

#: The processing module ndx-pose's README recommends for pose data.
MODULE = "behavior"
#: The PoseEstimation fishtrack writes (ndx-pose's default name), and its frame-number series.
POSE_NAME = "PoseEstimation"
FRAME_SUFFIX = "_frame"
SKELETON_NAME = "fish"
REFERENCE_FRAME = ("(0, 0) is the centre of the top-left pixel of the video frame; x to the right, y down, "
                   "in pixels")


def nwb_modules(path, doing: str):
    """(pynwb, ndx_pose), or a one-line error naming the extra that provides them."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # namespace-version chatter on import
            import ndx_pose
            import pynwb
    except ImportError:
        raise PointsError(f"{doing} '{path}' (NWB) needs pynwb and ndx-pose: pip install 'fishtrack[nwb]'") \
            from None
    return pynwb, ndx_pose


def _series_arrays(points: pd.DataFrame):
    """{keypoint: (data (n, 2), confidence (n,))} of a validated points table."""
    quality = points["quality"].to_numpy(float)
    arrays = {}
    for k in KEYPOINTS:
        xy = points[[f"{k}_x_px", f"{k}_y_px"]].to_numpy(float)
        present = np.isfinite(xy).all(axis=1)
        xy[~present] = np.nan
        arrays[k] = (xy, np.where(present, quality, np.nan))
    return arrays


def nwb_file(points: pd.DataFrame, *, fps: float, source_software: str = "fishtrack", path="an NWB file"):
    """A points table as an in-memory ``pynwb.NWBFile`` (see the module's docstring)."""
    pynwb, ndx_pose = nwb_modules(path, "writing")
    points = validate_points(points)
    frames = points["frame"].to_numpy(np.int64)
    timestamps = frames / float(fps)
    nwb = pynwb.NWBFile(session_description="head, mid and tail points of a swimming fish (fishtrack)",
                        identifier=str(uuid.uuid4()),
                        session_start_time=datetime.datetime(1970, 1, 1, tzinfo=datetime.UTC))
    skeleton = ndx_pose.Skeleton(name=SKELETON_NAME, nodes=list(KEYPOINTS),
                                 edges=np.array([[0, 1], [1, 2]], dtype=np.uint8))
    series = []
    for k, (data, confidence) in _series_arrays(points).items():
        series.append(ndx_pose.PoseEstimationSeries(
            name=k, description=f"the fish's {k}", data=data, unit="pixels", reference_frame=REFERENCE_FRAME,
            timestamps=timestamps if not series else series[0], confidence=confidence,
            confidence_definition="fishtrack's quality of the frame's points, 0 to 1"))
    from fishtrack.version import __version__

    pose = ndx_pose.PoseEstimation(name=POSE_NAME, pose_estimation_series=series, skeleton=skeleton,
                                   description="head, mid and tail of one fish from one top-view camera",
                                   source_software=source_software, source_software_version=__version__,
                                   scorer=source_software)
    module = nwb.create_processing_module(name=MODULE, description="pose estimates of the fish")
    module.add(ndx_pose.Skeletons(skeletons=[skeleton]))
    module.add(pose)
    module.add(pynwb.TimeSeries(name=POSE_NAME + FRAME_SUFFIX, data=frames, unit="frames", timestamps=series[0],
                                description=f"the video frame number (from 0) of each sample of {POSE_NAME}"))
    return nwb


def write_nwb(points: pd.DataFrame, path, *, fps: float | None = None, source_software: str = "fishtrack") -> Path:
    """Write `points` as an NWB file with ndx-pose's PoseEstimation, atomically.

    NWB times are seconds, so the frame rate `fps` is needed (timestamps = frame / fps).
    """
    path = Path(path)
    if fps is None or not np.isfinite(fps) or fps <= 0:
        raise OptionError(f"'{path}': NWB timestamps are in seconds, so writing it needs the frame rate "
                          f"({{fps}}), but got {fps}", "fps")
    nwb = nwb_file(points, fps=float(fps), source_software=source_software, path=path)
    pynwb, _ = nwb_modules(path, "writing")
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*does not end in '.nwb'")  # the temporary name; renamed after
        with pynwb.NWBHDF5IO(str(tmp), "w") as io:
            io.write(nwb)
    return path


def _poses(nwb, ndx_pose, path: Path) -> dict:
    """{name: PoseEstimation} in the file: those in ``behavior``, else in any processing module."""
    found = {}
    for module_name in [MODULE] + [m for m in nwb.processing if m != MODULE]:
        if module_name not in nwb.processing:
            continue
        for name, obj in nwb.processing[module_name].data_interfaces.items():
            if isinstance(obj, ndx_pose.PoseEstimation):
                found.setdefault(name, (module_name, obj))
        if found:
            return found
    raise PointsError(f"'{path}': expected an ndx-pose PoseEstimation in the processing module '{MODULE}', but "
                      f"the file has none (processing modules: {sorted(nwb.processing)})")


def _series_names(pose) -> list[str]:
    """The series' names, in the skeleton's node order when it names the same (the file keeps them sorted)."""
    names = [str(n) for n in pose.pose_estimation_series]
    skeleton = getattr(pose, "skeleton", None)
    nodes = [str(n) for n in skeleton.nodes[:]] if skeleton is not None else []
    return nodes if sorted(nodes) == sorted(names) else names


def _series_times(series) -> np.ndarray:
    if series.timestamps is not None:
        return np.asarray(series.timestamps[:], dtype=float)
    n = series.data.shape[0]
    return float(series.starting_time or 0.0) + np.arange(n) / float(series.rate)


def _frames(module, name: str, pose, times: np.ndarray, fps, path: Path) -> np.ndarray:
    """Frame numbers: fishtrack's ``<name>_frame`` series, else times x the source video's rate (or `fps`)."""
    frame_series = module.data_interfaces.get(name + FRAME_SUFFIX)
    if frame_series is not None:
        frames = np.asarray(frame_series.data[:], dtype=float)
        if len(frames) != len(times):
            raise PointsError(f"'{path}': the series '{name + FRAME_SUFFIX}' has {len(frames)} frame numbers, but "
                              f"'{name}' has {len(times)} samples; expected one per sample")
        return frames
    video = getattr(pose, "source_video", None)
    rate = getattr(video, "rate", None) if video is not None else None
    rate = rate or fps
    if rate is None:
        raise PointsError(f"'{path}': '{name}' has times in seconds but no frame numbers or source video rate; "
                          f"give the frame rate (fps)")
    return np.round(times * float(rate))


def _read_series(pose, chosen: dict, path: Path):
    """(times, xy (n, 3, 2), confidence (n, 3)) of the chosen series, checked for equal lengths."""
    times, xy, confidence = None, [], []
    for k in KEYPOINTS:
        series = pose.pose_estimation_series[chosen[k]]
        data = np.asarray(series.data[:], dtype=float)
        t = _series_times(series)
        if data.ndim != 2 or data.shape[1] < 2 or len(data) != len(t):
            raise PointsError(f"'{path}': PoseEstimationSeries '{chosen[k]}' has data of shape {data.shape} and "
                              f"{len(t)} timestamps; expected (n, 2) data with n timestamps")
        if times is None:
            times = t
        elif len(t) != len(times) or not np.allclose(t, times, rtol=0, atol=1e-9):
            raise PointsError(f"'{path}': PoseEstimationSeries '{chosen[k]}' has {len(t)} samples at other times "
                              f"than '{chosen[KEYPOINTS[0]]}' ({len(times)} samples); expected the same "
                              f"timestamps in every series")
        conf = series.confidence
        confidence.append(np.asarray(conf[:], dtype=float) if conf is not None else np.full(len(t), np.nan))
        if len(confidence[-1]) != len(t):
            raise PointsError(f"'{path}': PoseEstimationSeries '{chosen[k]}' has {len(confidence[-1])} "
                              f"confidences for {len(t)} samples; expected one per sample")
        xy.append(data[:, :2])
    return times, np.stack(xy, axis=1), np.stack(confidence, axis=1)


def _open(path: Path, pynwb):
    if not path.is_file():
        raise PointsError(f"no such file: '{path}'")
    try:
        io = pynwb.NWBHDF5IO(str(path), "r")
        return io, io.read()
    except Exception as exc:  # h5py / hdmf raise many kinds for a file that is not NWB
        raise PointsError(f"'{path}' is not a readable NWB file: {type(exc).__name__}") from None


def read_nwb(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD,
             individual: str | None = None, fps: float | None = None) -> pd.DataFrame:
    """Read an NWB file's ndx-pose PoseEstimation as a fishtrack points table.

    The PoseEstimation is the file's only one, or the one named `individual`; its series
    are chosen like DeepLabCut bodyparts (by name or `bodypart_map`). Points whose
    confidence is below `min_likelihood` become NaN; ``quality`` is the lowest
    confidence of the three, ``time_s`` the timestamps.
    """
    path = Path(path)
    min_likelihood = check_min_likelihood(min_likelihood)
    pynwb, ndx_pose = nwb_modules(path, "reading")
    io, nwb = _open(path, pynwb)
    with io:
        poses = _poses(nwb, ndx_pose, path)
        name = choose_individual(sorted(poses), individual, path, "PoseEstimation objects")
        module_name, pose = poses[name]
        names = _series_names(pose)
        chosen = choose_bodyparts({n: {"x": 0, "y": 1} for n in names}, names, bodypart_map, path)
        times, xy, confidence = _read_series(pose, chosen, path)
        frames = _frames(nwb.processing[module_name], name, pose, times, fps, path)
    return _points(frames, times, xy, confidence, [chosen[k] for k in KEYPOINTS], min_likelihood, path)


def _points(frames, times, xy, confidence, names, min_likelihood: float, path: Path) -> pd.DataFrame:
    check_likelihoods(confidence, names, lambda i: f"sample {i}", path, "confidence")
    low = confidence < min_likelihood
    n_low = int((low & np.isfinite(xy).all(axis=2)).sum())
    xy[low] = np.nan
    if n_low:
        warnings.warn(f"'{path}': {n_low} point(s) with confidence below {min_likelihood} treated as missing")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        quality = np.nanmin(confidence, axis=1)
    data = {f"{k}_{a}_px": xy[:, j, i] for j, k in enumerate(KEYPOINTS) for i, a in enumerate(("x", "y"))}
    df = pd.DataFrame({"frame": frames, "time_s": times, **data, "width_px": np.nan, "source": "auto",
                       "quality": quality})
    return validate_points(df[list(POINT_COLUMNS)], path)
