"""Training sets for learned trackers: DeepLabCut's labelled-data layout, and SLEAP's ``.slp``.

DeepLabCut (a project folder ``DIR``, as ``deeplabcut.create_new_project`` and
``extract_frames`` / ``label_frames`` leave it)::

    DIR/config.yaml                                    the project config (bodyparts head, mid, tail)
    DIR/labeled-data/<video stem>/img<frame>.png       the frames, lossless
    DIR/labeled-data/<video stem>/CollectedData_<scorer>.csv and .h5

``CollectedData`` has one row per image, indexed by ``labeled-data / <stem> / <image>``
(three index columns in the CSV, a row MultiIndex in the ``.h5``, key
``df_with_missing``), and the columns scorer / bodyparts / coords with ``x`` and ``y``
for each bodypart (no likelihood: these are labels). Pixel coordinates are fishtrack's
(x right, y down, (0, 0) at the centre of the top-left pixel), which are DeepLabCut's.

SLEAP: one ``.slp`` file (sleap-io's ``save_slp``) with a skeleton head -> mid -> tail,
the video it refers to, and one user-labelled instance per chosen frame. Needs the
optional ``sleap-io`` package (``pip install 'fishtrack[sleap]'``).
"""
from __future__ import annotations

import datetime as _dt
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.io.sleap import sleap_io_module
from fishtrack.io.tables import atomic_path, write_text
from fishtrack.schema import KEYPOINTS

#: The skeleton's edges (DeepLabCut's ``skeleton``, SLEAP's edges).
SKELETON = (("head", "mid"), ("mid", "tail"))


def dlc_image_name(frame_idx: int, n_frames: int) -> str:
    """DeepLabCut's name for an extracted frame: ``img`` + the index, zero-padded to ceil(log10(n_frames)) digits."""
    digits = max(1, int(math.ceil(math.log10(max(2, n_frames)))))
    return f"img{int(frame_idx):0{digits}d}.png"


def collected_data(points: pd.DataFrame, image_names: list[str], *, video_stem: str,
                   scorer: str = "fishtrack") -> pd.DataFrame:
    """DeepLabCut's ``CollectedData`` table: one row per image, x and y of head, mid and tail."""
    index = pd.MultiIndex.from_tuples([("labeled-data", video_stem, name) for name in image_names])
    columns = pd.MultiIndex.from_product([[scorer], list(KEYPOINTS), ["x", "y"]],
                                         names=["scorer", "bodyparts", "coords"])
    values = np.column_stack([points[f"{k}_{a}_px"].to_numpy(float) for k in KEYPOINTS for a in ("x", "y")])
    return pd.DataFrame(values, index=index, columns=columns)


def dlc_config_yaml(*, project_path: Path, video_path: Path, video_stem: str, frame_size: tuple[int, int],
                    n_frames: int, scorer: str = "fishtrack") -> str:
    """A DeepLabCut project ``config.yaml`` for the labelled data (DeepLabCut 2.x keys and defaults)."""
    width, height = frame_size
    return "\n".join([
        "# Project definitions (do not edit)",
        f"Task: {video_stem}",
        f"scorer: {scorer}",
        f"date: {_dt.date.today().strftime('%b%d')}",
        "multianimalproject: false",
        "identity:",
        "",
        "# Project path (change when moving around)",
        f"project_path: {project_path}",
        "",
        "# Annotation data set configuration (and individual video cropping parameters)",
        "video_sets:",
        f"  {video_path}:",
        f"    crop: 0, {width}, 0, {height}",
        "bodyparts:",
        *(f"- {k}" for k in KEYPOINTS),
        "",
        "# Fraction of video to start/stop when extracting frames for labeling/refinement",
        "start: 0",
        "stop: 1",
        f"numframes2pick: {n_frames}",
        "",
        "# Plotting configuration",
        "skeleton:",
        *(line for a, b in SKELETON for line in (f"- - {a}", f"  - {b}")),
        "skeleton_color: black",
        "pcutoff: 0.6",
        "dotsize: 6",
        "alphavalue: 0.7",
        "colormap: rainbow",
        "",
        "# Training, evaluation and analysis configuration",
        "TrainingFraction:",
        "- 0.95",
        "iteration: 0",
        "default_net_type: resnet_50",
        "default_augmenter: default",
        "snapshotindex: -1",
        "batch_size: 8",
        "",
        "# Cropping parameters (for analysis and outlier frame detection)",
        "cropping: false",
        "x1: 0",
        f"x2: {width}",
        "y1: 0",
        f"y2: {height}",
        "",
        "# Refinement configuration",
        "corner2move2:",
        "- 50",
        "- 50",
        "move2corner: true",
        "",
    ])


def write_collected_data(table: pd.DataFrame, folder, *, scorer: str = "fishtrack") -> tuple[Path, Path | None]:
    """Write ``CollectedData_<scorer>.csv`` and, with PyTables, ``.h5`` into `folder`, atomically.

    Returns (the CSV, the ``.h5`` or None when PyTables is not installed; a warning says so).
    """
    folder = Path(folder)
    csv_path = write_text(table.to_csv(float_format="%.6f", na_rep="NaN", lineterminator="\n"),
                          folder / f"CollectedData_{scorer}.csv")
    try:
        import tables  # noqa: F401  (pandas' HDF5 backend)
    except ImportError:
        warnings.warn(f"PyTables is not installed, so '{folder}' has CollectedData_{scorer}.csv but no .h5; "
                      f"DeepLabCut makes the .h5 from the CSV (deeplabcut.convertcsv2h5), or pip install "
                      f"'fishtrack[dlc]'")
        return csv_path, None
    h5_path = folder / f"CollectedData_{scorer}.h5"
    with atomic_path(h5_path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PyTables' NaturalNameWarning and the like
        table.to_hdf(tmp, key="df_with_missing", mode="w")
    return csv_path, h5_path


def write_sleap_training(points: pd.DataFrame, path, *, video_path) -> Path:
    """Write a SLEAP ``.slp`` with one user instance (head, mid, tail) per row of `points`.

    The labels refer to `video_path` by its absolute path, frame indices as fishtrack's
    (0-based decoded frames), so SLEAP opens them on the video. Written atomically;
    needs sleap-io.
    """
    sio = sleap_io_module(path)
    path = Path(path)
    skeleton = sio.Skeleton(nodes=list(KEYPOINTS), edges=[list(e) for e in SKELETON], name="fishtrack")
    video = sio.Video(filename=str(Path(video_path).resolve()), open_backend=False)
    labelled = []
    for row in points.to_dict("records"):
        xy = np.array([[row[f"{k}_x_px"], row[f"{k}_y_px"]] for k in KEYPOINTS], float)
        instance = sio.Instance.from_numpy(xy, skeleton=skeleton)
        labelled.append(sio.LabeledFrame(video=video, frame_idx=int(row["frame"]), instances=[instance]))
    labels = sio.Labels(labeled_frames=labelled, videos=[video], skeletons=[skeleton])
    with atomic_path(path) as tmp:
        sio.save_slp(labels, str(tmp), embed=False)
    return path
