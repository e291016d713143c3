"""``fishtrack export-training``: a labelled training set for DeepLabCut or SLEAP from fishtrack's points.

Only confirmed points go in: frames picked by hand (``source`` manual) and frames
tracked automatically with ``quality`` at least `min_quality`, each with head, mid and
tail all present. Of those, `n` frames are chosen (`choose_frames`):

* ``uniform``: spread evenly over the confirmed frames (`fishtrack.video.sampling.spread_items`);
* ``quality``: the confirmed frames of lowest quality (the hard frames the tracker still
  got, the ones a learned tracker gains most from), ties to the earlier frame;
* ``kmeans``: varied appearance, as DeepLabCut's ``extract_frames(algo='kmeans')``:
  frames downsampled to 30 px wide grey images, clustered into `n` groups (k-means),
  the frame nearest each group's centre.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from pathlib import Path

import cv2
import numpy as np
from scipy.cluster.vq import kmeans2

from fishtrack.app.convert import video_points
from fishtrack.config import SelectionConfig
from fishtrack.errors import OutputError, PointsError, UsageError
from fishtrack.io import dlc, sleap, training
from fishtrack.io.tables import write_text
from fishtrack.schema import POINT_COORD_COLUMNS
from fishtrack.video.reader import open_video, rgb_to_gray, write_image
from fishtrack.video.sampling import spread_items

FORMATS = ("dlc", "sleap")
SELECT_METHODS = ("uniform", "quality", "kmeans")
#: The default quality an automatic point needs to be taken as a label.
DEFAULT_MIN_QUALITY = 0.8
_KMEANS_WIDTH_PX = 30  # DeepLabCut's resizewidth for k-means frame extraction
_KMEANS_POOL = 1000  # frames decoded for clustering at most (spread over the confirmed ones)


def confirmed_points(points, *, min_quality: float, source):
    """The rows of `points` that may be labels: manual, or auto with quality >= `min_quality`; all 3 points present."""
    complete = np.isfinite(points[list(POINT_COORD_COLUMNS)].to_numpy(float)).all(axis=1)
    manual = points["source"].astype(str).to_numpy() == "manual"
    quality = points["quality"].to_numpy(float)
    keep = complete & (manual | (np.nan_to_num(quality, nan=-1.0) >= min_quality))
    if not keep.any():
        raise PointsError(f"'{source}': no frame has confirmed points (manual, or auto with quality >= "
                          f"{min_quality} and head, mid and tail all present); lower --min-quality or pick "
                          f"frames by hand")
    return points.loc[keep].reset_index(drop=True)


def _kmeans_choice(video, frames: list[int], n: int, seed: int) -> list[int]:
    """`n` of `frames` with varied appearance (module docstring); the rest filled evenly."""
    pool = spread_items(frames, _KMEANS_POOL)
    small = []
    kept = []
    for frame_idx, frame in video.iter_frames(frames=pool):
        grey = rgb_to_gray(frame) if frame.ndim == 3 else frame.astype(float)
        height = max(1, round(grey.shape[0] * _KMEANS_WIDTH_PX / grey.shape[1]))
        small.append(cv2.resize(np.asarray(grey, np.float32), (_KMEANS_WIDTH_PX, height),
                                interpolation=cv2.INTER_AREA).ravel())
        kept.append(frame_idx)
    data = np.array(small, float)
    data -= data.mean(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns about clusters left empty
        centres, label = kmeans2(data, n, minit="++", seed=np.random.default_rng(seed))
    chosen = set()
    for c in np.unique(label):
        members = np.flatnonzero(label == c)
        nearest = members[np.argmin(((data[members] - centres[c]) ** 2).sum(axis=1))]
        chosen.add(kept[int(nearest)])
    rest = [f for f in kept if f not in chosen]
    chosen.update(spread_items(rest, n - len(chosen)) if len(chosen) < n and rest else [])
    return sorted(chosen)[:n] if len(chosen) > n else sorted(chosen)


def choose_frames(points, n: int, method: str, *, video=None, seed: int = 0) -> list[int]:
    """Up to `n` frames of the confirmed `points` by `method` (module docstring), in frame order."""
    frames = points["frame"].astype(int).tolist()
    if n >= len(frames):
        return sorted(frames)
    if method == "uniform":
        return spread_items(frames, n)
    if method == "quality":
        quality = np.where(points["source"].astype(str) == "manual", 1.0, points["quality"].to_numpy(float))
        order = np.lexsort((points["frame"].to_numpy(), quality))
        return sorted(int(points["frame"].iloc[i]) for i in order[:n])
    return _kmeans_choice(video, frames, n, seed)


def _check_export_options(out: Path, fmt: str, n: int, select: str, min_quality: float) -> None:
    if fmt not in FORMATS:
        raise UsageError(f"Invalid --format {fmt!r}. Must be one of: {', '.join(FORMATS)}")
    if select not in SELECT_METHODS:
        raise UsageError(f"Invalid --select {select!r}. Must be one of: {', '.join(SELECT_METHODS)}")
    if n < 1:
        raise UsageError(f"--n must be at least 1, but got {n}")
    if not 0.0 <= min_quality <= 1.0:
        raise UsageError(f"--min-quality must be from 0 to 1, but got {min_quality}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UsageError(f"--out '{out}' exists and is not an empty folder; expected a new folder for the "
                         f"training set")
    if fmt == "sleap":
        sleap.sleap_io_module(out / "labels.slp")  # the extra is there, before any work


def _dlc_project(tmp: Path, out: Path, video_path: Path, video, points, frames: list[int], scorer: str) -> None:
    """The DeepLabCut project in `tmp` (renamed to `out` afterwards): images, CollectedData, config.yaml."""
    stem = video_path.stem
    folder = tmp / "labeled-data" / stem
    n_video = video.info(exact=False).n_frames
    names = {}
    for frame_idx, frame in video.iter_frames(frames=frames):
        names[frame_idx] = training.dlc_image_name(frame_idx, n_video)
        write_image(folder / names[frame_idx], frame)
    missing = [f for f in frames if f not in names]
    if missing:
        raise PointsError(f"the points have frame {missing[0]}, but '{video_path}' could not be read that far "
                          f"({len(names)} of {len(frames)} frames read); expected the points of this video")
    rows = points.set_index("frame").loc[list(names)].reset_index()
    table = training.collected_data(rows, [names[f] for f in names], video_stem=stem, scorer=scorer)
    training.write_collected_data(table, folder, scorer=scorer)
    height, width = video.frame_shape[:2]
    (tmp / "videos").mkdir()
    write_text(training.dlc_config_yaml(project_path=out.resolve(), video_path=video_path.resolve(),
                                                 video_stem=stem, frame_size=(width, height), n_frames=len(names),
                                                 scorer=scorer), tmp / "config.yaml")


def _move_into_place(tmp: Path, out: Path) -> None:
    try:
        if out.is_dir():
            out.rmdir()  # empty (checked before)
        os.replace(tmp, out)
    except OSError as exc:
        raise OutputError(f"cannot write '{out}': {exc.strerror or exc}") from exc


def run_export_training(video, *, points_path, out, fmt: str = "dlc", n: int = 200, select: str = "uniform",
                        min_quality: float = DEFAULT_MIN_QUALITY, scorer: str = "fishtrack",
                        selection: SelectionConfig = SelectionConfig(), bodypart_map=None, min_likelihood=None,
                        individual=None, seed: int = 0, camera=None, dltdv_origin=None,
                        image_size_px=None) -> tuple[Path, int]:
    """Write a training set for `fmt` into the new folder `out` (module docstring); return (`out`, frames).

    The folder is built beside `out` under a temporary name and renamed when complete,
    so a failure leaves nothing behind. ``dlc``: a DeepLabCut project (`fishtrack.io.training`);
    ``sleap``: ``out/labels.slp`` referring to `video`. The points are read as
    `fishtrack.app.convert.video_points` reads them (a Tracker or DLTdv5-7 file with the
    video's frame size).
    """
    out = Path(out)
    _check_export_options(out, fmt, n, select, min_quality)
    dlc.check_min_likelihood(min_likelihood)
    video_path = Path(video)
    with open_video(video, fps=selection.fps) as v:
        points = video_points(points_path, v, bodypart_map=bodypart_map, min_likelihood=min_likelihood,
                              individual=individual, camera=camera, dltdv_origin=dltdv_origin,
                              image_size_px=image_size_px)
        points = confirmed_points(points, min_quality=min_quality, source=points_path)
        frames = choose_frames(points, n, select, video=v, seed=seed)
        if len(frames) < n:
            warnings.warn(f"'{points_path}' has {len(frames)} frames with confirmed points, fewer than --n {n}; "
                          f"exporting all {len(frames)}")
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        except OSError as exc:
            raise OutputError(f"cannot write '{out}': {exc.strerror or exc}") from exc
        try:
            if fmt == "dlc":
                _dlc_project(tmp, out, video_path, v, points, frames, scorer)
            else:
                rows = points.set_index("frame").loc[frames].reset_index()
                training.write_sleap_training(rows, tmp / "labels.slp", video_path=video_path)
            _move_into_place(tmp, out)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return out, len(frames)
