"""SLEAP files, both ways: analysis HDF5 (``.h5``, plain h5py) and labels (``.slp``, through sleap-io).

Analysis HDF5 (SLEAP's "Export Analysis HDF5", sleap-io's ``save_analysis_h5``) holds
dense arrays. In SLEAP's own ("matlab") axis order, as h5py reads them::

    tracks           (n_tracks, 2, n_nodes, n_frames)   x, y in pixels, NaN where missing
    track_occupancy  (n_frames, n_tracks)               1 where the track has an instance
    point_scores     (n_tracks, n_nodes, n_frames)      the network's confidence per point
    node_names, track_names                             UTF-8 byte strings

sleap-io also writes a ``dims`` attribute on each array naming its axes (e.g.
``["track", "xy", "node", "frame"]``); when present it decides the order. Row ``k``
along ``frame`` is video frame ``k`` (SLEAP's export and sleap-io count from frame 0).
A file is taken as SLEAP's, not DeepLabCut's, when it has a ``track_occupancy`` dataset.

Labels (``.slp``) are read and written with sleap-io (``pip install 'fishtrack[sleap]'``):
user-labelled instances become ``manual`` points (quality 1), predicted ones ``auto``
points with the lowest point score as quality; written files refer to their video.

Tracks are SLEAP's individuals (`individual` picks one); nodes are bodyparts, mapped to
head / mid / tail by name or `bodypart_map`, as for DeepLabCut (`fishtrack.io.dlc`).
Pixel coordinates are fishtrack's: SLEAP's (0, 0) is the centre of the top-left pixel
too, y down, so no offset is applied.
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.errors import PointsError
from fishtrack.io.dlc import DEFAULT_MIN_LIKELIHOOD, check_min_likelihood, choose_bodyparts, choose_individual
from fishtrack.io.tables import atomic_path, validate_points
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS

#: SLEAP's axis order of the analysis arrays (its "matlab" preset), used when a file names none.
MATLAB_DIMS = {"tracks": ("track", "xy", "node", "frame"), "track_occupancy": ("frame", "track"),
               "point_scores": ("track", "node", "frame")}
_CANONICAL = {"tracks": ("frame", "track", "node", "xy"), "track_occupancy": ("frame", "track"),
              "point_scores": ("frame", "track", "node")}
#: The track name fishtrack writes (one animal).
TRACK_NAME = "fish"


def _h5py(path):
    try:
        import h5py
    except ImportError:
        raise PointsError(f"'{path}': SLEAP analysis HDF5 files need h5py: pip install 'fishtrack[sleap]'") \
            from None
    return h5py


def is_sleap_analysis_h5(path) -> bool:
    """Whether `path` is an HDF5 file with SLEAP's ``track_occupancy`` dataset (False without h5py)."""
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return "track_occupancy" in f and "tracks" in f
    except (ImportError, OSError):
        return False


def _canonical(f, name: str, path) -> np.ndarray:
    """Dataset `name` in the order ``_CANONICAL[name]`` (its ``dims`` attribute, else SLEAP's own order)."""
    data = np.asarray(f[name][()])
    dims = f[name].attrs.get("dims")
    dims = tuple(json.loads(dims)) if dims is not None else MATLAB_DIMS[name]
    if sorted(dims) != sorted(_CANONICAL[name]) or data.ndim != len(dims):
        raise PointsError(f"'{path}': expected the SLEAP dataset '{name}' with axes {list(MATLAB_DIMS[name])}, "
                          f"but got shape {list(data.shape)} and axes {list(dims)}")
    return np.transpose(data, [dims.index(d) for d in _CANONICAL[name]])


def _names(f, name: str) -> list[str]:
    if name not in f:
        return []
    return [n.decode("utf-8") if isinstance(n, bytes) else str(n) for n in np.asarray(f[name][()]).ravel()]


def _read_analysis_arrays(path: Path):
    """(tracks (frames, tracks, nodes, 2), occupancy (frames, tracks), scores (frames, tracks, nodes), track
    names, node names) of an analysis file, checked."""
    h5py = _h5py(path)
    if not path.is_file():
        raise PointsError(f"no such file: '{path}'")
    try:
        with h5py.File(path, "r") as f:
            if "tracks" not in f or "track_occupancy" not in f or "node_names" not in f:
                raise PointsError(f"'{path}' is not a SLEAP analysis file: expected the datasets 'tracks', "
                                  f"'track_occupancy' and 'node_names', but got {sorted(f.keys())}")
            tracks = _canonical(f, "tracks", path).astype(float)
            occupancy = _canonical(f, "track_occupancy", path)
            scores = _canonical(f, "point_scores", path).astype(float) if "point_scores" in f else None
            track_names, node_names = _names(f, "track_names"), _names(f, "node_names")
    except OSError as exc:
        raise PointsError(f"'{path}' is not a readable HDF5 file: {exc}") from None
    n_frames, n_tracks, n_nodes, _ = tracks.shape
    if len(node_names) != n_nodes or occupancy.shape != (n_frames, n_tracks):
        raise PointsError(f"'{path}': 'tracks' has {n_nodes} nodes and {n_tracks} tracks over {n_frames} frames, "
                          f"but 'node_names' has {len(node_names)} and 'track_occupancy' the shape "
                          f"{list(occupancy.shape)}; expected them to agree")
    if scores is None:
        scores = np.full(tracks.shape[:3], np.nan)
    return tracks, occupancy, scores, track_names or [f"track_{i}" for i in range(n_tracks)], node_names


def _points_table(frames, xy, scores, sources, min_likelihood: float, path) -> pd.DataFrame:
    """points.csv columns from per-frame (frames, 3 keypoints, 2) coordinates and (frames, 3) scores."""
    low = np.isfinite(scores) & (scores < min_likelihood)
    n_low = int((low & np.isfinite(xy).all(axis=2)).sum())
    xy = xy.copy()
    xy[low] = np.nan
    if n_low:
        warnings.warn(f"'{path}': {n_low} point(s) with a score below {min_likelihood} treated as missing")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        quality = np.clip(np.nanmin(scores, axis=1), 0.0, 1.0)
    data = {f"{k}_{a}_px": xy[:, j, i] for j, k in enumerate(KEYPOINTS) for i, a in enumerate(("x", "y"))}
    df = pd.DataFrame({"frame": np.asarray(frames, np.int64), "time_s": np.nan, **data, "width_px": np.nan,
                       "source": sources, "quality": quality})
    return validate_points(df[list(POINT_COLUMNS)], path)


def read_sleap_analysis_h5(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD,
                           individual: str | None = None) -> pd.DataFrame:
    """Read one track of a SLEAP analysis ``.h5`` as a points table (module docstring).

    Frames where the track has no instance (``track_occupancy`` 0 and no point) are left
    out; points scored below `min_likelihood` are missing; ``quality`` is the lowest
    point score of the row (clipped to [0, 1]; NaN without scores), ``source`` auto.
    """
    path = Path(path)
    min_likelihood = check_min_likelihood(min_likelihood)
    tracks, occupancy, scores, track_names, node_names = _read_analysis_arrays(path)
    track = track_names.index(choose_individual(track_names, individual, path))
    columns = {name: {"x": 0, "y": 1} for name in node_names}
    chosen = choose_bodyparts(columns, node_names, bodypart_map, path)
    nodes = [node_names.index(chosen[k]) for k in KEYPOINTS]
    xy, score = tracks[:, track, nodes, :], scores[:, track, nodes]
    present = (occupancy[:, track] > 0) | np.isfinite(xy).any(axis=(1, 2))
    if not present.any():
        raise PointsError(f"'{path}': track {track_names[track]!r} has no instance in any frame")
    frames = np.flatnonzero(present)
    return _points_table(frames, xy[frames], score[frames], "auto", min_likelihood, path)


def write_sleap_analysis_h5(points: pd.DataFrame, path, *, video_path: str | None = None) -> Path:
    """Write `points` as a SLEAP analysis ``.h5`` (one track, nodes head / mid / tail), atomically.

    A row for every frame from 0 to the last (NaN and occupancy 0 where `points` has no
    row), as SLEAP's export has; ``point_scores`` are the row's quality (1 where missing).
    """
    h5py = _h5py(path)
    points = validate_points(points)
    frames = points["frame"].to_numpy(np.int64)
    n = int(frames.max()) + 1
    tracks = np.full((n, 1, 3, 2), np.nan)
    for j, k in enumerate(KEYPOINTS):
        tracks[frames, 0, j, 0] = points[f"{k}_x_px"].to_numpy(float)
        tracks[frames, 0, j, 1] = points[f"{k}_y_px"].to_numpy(float)
    occupancy = np.zeros((n, 1), np.uint8)
    occupancy[frames, 0] = 1
    quality = np.nan_to_num(points["quality"].to_numpy(float), nan=1.0)
    scores = np.full((n, 1, 3), np.nan)
    scores[frames, 0, :] = quality[:, None]
    instance_scores = np.full((n, 1), np.nan)
    instance_scores[frames, 0] = quality
    arrays = {"tracks": tracks, "track_occupancy": occupancy, "point_scores": scores,
              "instance_scores": instance_scores, "tracking_scores": np.where(np.isfinite(instance_scores), 0.0,
                                                                               np.nan)}
    dims = {**MATLAB_DIMS, "instance_scores": ("track", "frame"), "tracking_scores": ("track", "frame")}
    canonical = {**_CANONICAL, "instance_scores": ("frame", "track"), "tracking_scores": ("frame", "track")}
    path = Path(path)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        for name, data in arrays.items():
            ds = f.create_dataset(name, data=np.transpose(data, [canonical[name].index(d) for d in dims[name]]),
                                  compression="gzip")
            ds.attrs["dims"] = json.dumps(list(dims[name]))
        f.create_dataset("track_names", data=np.array([TRACK_NAME.encode()]))
        f.create_dataset("node_names", data=np.array([k.encode() for k in KEYPOINTS]))
        f.create_dataset("edge_names", data=np.array([(b"head", b"mid"), (b"mid", b"tail")]))
        f.create_dataset("edge_inds", data=np.array([[0, 1], [1, 2]]))
        f.create_dataset("video_path", data=str(video_path or ""))
        f.create_dataset("video_ind", data=0)
        f.create_dataset("labels_path", data="")
        f.create_dataset("provenance", data=json.dumps({"software": "fishtrack"}))
        f.attrs["preset"] = "matlab"
        f.attrs["format"] = "analysis"
    return path


def sleap_io_module(path):
    """The sleap-io module, or a `PointsError` for `path` naming the extra that installs it."""
    try:
        import sleap_io
    except ImportError:
        raise PointsError(f"'{path}': SLEAP .slp files need the sleap-io package: pip install 'fishtrack[sleap]'") \
            from None
    return sleap_io


def _slp_instance(sio, instances, tracked: bool, track_name):
    """The instance of one labelled frame: the chosen track's, else the user's, else the best predicted."""
    if tracked:
        return next((i for i in instances if i.track is not None and i.track.name == track_name), None)
    if not instances:
        return None
    user = [i for i in instances if not isinstance(i, sio.PredictedInstance)]
    if user:
        return user[0]
    return max(instances, key=lambda i: float(i.score))


def read_slp(path, *, bodypart_map=None, min_likelihood: float = DEFAULT_MIN_LIKELIHOOD,
             individual: str | None = None) -> pd.DataFrame:
    """Read one animal of a SLEAP ``.slp`` (its first video) as a points table (needs sleap-io).

    With tracks, `individual` names the track (needed when there are several); without,
    each frame's user-labelled instance is taken, else its highest-scoring prediction.
    User instances are ``manual`` with quality 1; predictions ``auto`` with the lowest
    point score as quality, points scored below `min_likelihood` missing.
    """
    sio = sleap_io_module(path)
    path = Path(path)
    min_likelihood = check_min_likelihood(min_likelihood)
    if not path.is_file():
        raise PointsError(f"no such file: '{path}'")
    try:
        labels = sio.load_slp(str(path), open_videos=False)
    except Exception as exc:  # sleap-io raises many kinds for a file that is not SLEAP's
        raise PointsError(f"'{path}' is not a readable SLEAP .slp file: {type(exc).__name__}: {exc}") from None
    if not labels.skeletons or not labels.labeled_frames:
        raise PointsError(f"'{path}' has no labelled frames; expected SLEAP labels or predictions")
    node_names = [n.name for n in labels.skeletons[0].nodes]
    chosen = choose_bodyparts({n: {"x": 0, "y": 1} for n in node_names}, node_names, bodypart_map, path)
    nodes = [node_names.index(chosen[k]) for k in KEYPOINTS]
    track_names = [t.name for t in labels.tracks]
    track_name = choose_individual(track_names, individual, path) if track_names else None
    video = labels.videos[0] if labels.videos else None
    rows = {}
    for lf in sorted(labels.labeled_frames, key=lambda lf: lf.frame_idx):
        if video is not None and lf.video is not video:
            continue
        inst = _slp_instance(sio, lf.instances, bool(track_names), track_name)
        if inst is None:
            continue
        predicted = isinstance(inst, sio.PredictedInstance)
        values = inst.numpy(scores=True) if predicted else np.column_stack([inst.numpy(), np.ones(len(node_names))])
        rows[int(lf.frame_idx)] = (values[nodes], "auto" if predicted else "manual")
    if not rows:
        raise PointsError(f"'{path}': no instance of track {track_name!r} in any frame")
    frames = sorted(rows)
    values = np.array([rows[f][0] for f in frames], float)
    return _points_table(frames, values[:, :, :2], values[:, :, 2], [rows[f][1] for f in frames],
                         min_likelihood, path)


def write_slp(points: pd.DataFrame, path, *, video_path=None) -> Path:
    """Write `points` as a SLEAP ``.slp`` (skeleton head -> mid -> tail, one track), atomically (needs sleap-io).

    Manual rows become user instances, automatic rows predictions scored by their quality.
    The labels refer to `video_path` (absolute), so SLEAP opens them on the video; without
    it the video is left for SLEAP to ask for.
    """
    sio = sleap_io_module(path)
    points = validate_points(points)
    path = Path(path)
    skeleton = sio.Skeleton(nodes=list(KEYPOINTS), edges=[["head", "mid"], ["mid", "tail"]], name="fishtrack")
    track = sio.Track(name=TRACK_NAME)
    video = sio.Video(filename=str(Path(video_path).resolve()) if video_path else "video.avi", open_backend=False)
    frames = []
    for row in points.to_dict("records"):
        xy = np.array([[row[f"{k}_x_px"], row[f"{k}_y_px"]] for k in KEYPOINTS], float)
        if row["source"] == "manual":
            inst = sio.Instance.from_numpy(xy, skeleton=skeleton, track=track)
        else:
            q = float(row["quality"]) if np.isfinite(row["quality"]) else 1.0
            inst = sio.PredictedInstance.from_numpy(xy, skeleton=skeleton, point_scores=np.full(3, q), score=q,
                                                    track=track)
        frames.append(sio.LabeledFrame(video=video, frame_idx=int(row["frame"]), instances=[inst]))
    labels = sio.Labels(labeled_frames=frames, videos=[video], skeletons=[skeleton], tracks=[track])
    with atomic_path(path) as tmp:
        sio.save_slp(labels, str(tmp), embed=False, verbose=False)
    return path
