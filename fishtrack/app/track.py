"""``fishtrack track`` and ``fishtrack pick``: points of a video, found or clicked."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.config import CalibrationConfig, SelectionConfig, TrackConfig, config_to_dict, run_config_to_dict
from fishtrack.errors import FishtrackError, UsageError
from fishtrack.io.checkpoint import Checkpoint, file_fingerprint, key_differences
from fishtrack.io.midlines import MIDLINES_FILE, midlines_table
from fishtrack.io.tables import CsvStream, validate_points, write_json
from fishtrack.kinematics.calibration import MIN_QUALITY, compute_calibration
from fishtrack.picker.server import start_picker
from fishtrack.points.clip import track_clip
from fishtrack.schema import POINT_COLUMNS
from fishtrack.version import __version__, git_commit, provenance

track_points = track_clip  # the app's name for it since 0.1.0


#: The checkpoint folder of `run_track`, inside its output folder.
CHECKPOINT_DIR = "track.checkpoint"


def track_checkpoint(video, out_dir, *, selection: SelectionConfig, config: TrackConfig, field,
                     resume: bool = True, check_frames: bool = True) -> Checkpoint:
    """The checkpoint of ``track VIDEO --out OUT_DIR`` with these options.

    Its key is what the points depend on: the video's content (`file_fingerprint`), the
    selection, the tracker's options, the field, the frame check, and fishtrack's version and commit. A
    checkpoint on disk with another key is refused (`UsageError`, naming what differs);
    with `resume` False any checkpoint there is deleted first.
    """
    key = {"video": file_fingerprint(video), "selection": config_to_dict(selection),
           "track": config_to_dict(config), "field": field, "check_frames": bool(check_frames),
           "fishtrack_version": __version__,
           "git_commit": git_commit()}
    checkpoint = Checkpoint(Path(out_dir) / CHECKPOINT_DIR, key)
    if not resume:
        checkpoint.remove()
        return checkpoint
    saved = checkpoint.saved_key()
    if saved is not None and saved != checkpoint.key:
        differ = ", ".join(key_differences(saved, checkpoint.key)[:4])
        raise UsageError(f"'{checkpoint.directory}' holds the checkpoint of a track of another video or with "
                         f"other options ({differ} differ); give the same video and options to go on from it, "
                         f"or --no-resume to start again (deleting it)")
    return checkpoint


def checkpoint_for(video, out_dir, *, selection: SelectionConfig, config: TrackConfig, field, resume: bool,
                   checkpoint_every: int, workers: int, check_frames: bool = True):
    """(the run's `Checkpoint`, or None with `checkpoint_every` 0; the workers to track with:
    1 when a checkpoint that a one-process run saved is there to go on from; a run in
    chunks goes on from its own with the same `workers`)."""
    if int(checkpoint_every) < 0:
        raise UsageError(f"--checkpoint-every must be a number of frames >= 0 (0: no checkpoints), "
                         f"but got {checkpoint_every}")
    if not checkpoint_every:
        return None, workers
    checkpoint = track_checkpoint(video, out_dir, selection=selection, config=config, field=field,
                                  resume=resume, check_frames=check_frames)
    one_process = checkpoint.saved_key() is not None and checkpoint.saved_layout() is None
    return checkpoint, 1 if one_process else workers


def run_track(video, *, out_dir, selection: SelectionConfig = SelectionConfig(),
              calibration: CalibrationConfig = CalibrationConfig(), progress: bool = False, config=None,
              workers: int = 1, resume: bool = True, checkpoint_every: int = 1000, check_frames: bool = True):
    """`fishtrack track`: write OUT/points.csv, OUT/midlines.csv and OUT/track.json (diagnostics).

    Returns the path of points.csv. Frames without a fish are rows of NaN points with
    quality 0; their count is in track.json (``n_frames_missing``). Frames whose compressed
    data is damaged (MJPG AVI) get NaN points too, are listed in ``damaged_frames`` and
    named in one warning.

    Progress is saved every `checkpoint_every` frames (0: never) in OUT/track.checkpoint
    (`track_checkpoint`; with several workers, each chunk's own); a run killed at any
    point and started again with the same video and options goes on from the last
    checkpoint (a one-process run's in one process, whatever `workers`) and writes the
    points an uninterrupted run would have. The folder
    is deleted once points.csv and track.json are written.

    `check_frames` False skips the damaged-frame check of MJPG frames (track.json's
    ``tracker.frame_check`` says so): faster on small frames, but a damaged frame then
    enters the points as FFmpeg concealed it.
    """
    out_dir = Path(out_dir)
    config = config if config is not None else TrackConfig()
    checkpoint, workers = checkpoint_for(video, out_dir, selection=selection, config=config, field=calibration.field,
                                         resume=resume, checkpoint_every=checkpoint_every, workers=workers,
                                         check_frames=check_frames)
    diagnostics: dict = {}
    kept = _CalibrationColumns(calibration)
    points_path = out_dir / "points.csv"
    # points.csv and midlines.csv are written block by block as the frames are done (each
    # appears whole, or not at all, at the end): memory does not grow with the clip
    with CsvStream(points_path, validate=validate_points) as points_out, \
            CsvStream(out_dir / MIDLINES_FILE, float_format="%.7g") as lines_out:
        def sink(points, lines):
            points_out.write(points)
            lines_out.write(midlines_table(lines.frame, lines.xy_px, time_s=points["time_s"].to_numpy(float)))
            kept.add(points)

        track_points(video, selection=selection, progress=progress, config=config, field=calibration.field,
                     diagnostics=diagnostics, workers=workers, checkpoint=checkpoint,
                     checkpoint_every=int(checkpoint_every) or 1, check_frames=check_frames, sink=sink)
        if not points_out.n_rows:
            validate_points(pd.DataFrame(columns=list(POINT_COLUMNS)), points_path)  # the one-line error
    diagnostics["frame_check"] = bool(check_frames)
    info = {"video": str(video), "tracker": diagnostics, "track_config": config_to_dict(config),
            "selection": config_to_dict(selection),
            # the options in the run-file layout: `--config track.json` repeats the run
            "config": run_config_to_dict({"selection": selection, "calibration": calibration, "track": config}),
            **provenance()}
    try:
        info["calibration"] = compute_calibration(kept.table(), calibration, source=str(video)).to_dict()
    except FishtrackError as exc:  # calibration is a summary here; the points stand on their own
        warnings.warn(f"'{video}': calibration could not be computed from the tracked points: {exc}")
    write_json(info, out_dir / "track.json")
    if checkpoint is not None:
        checkpoint.remove()
    path = points_path
    # damaged frames have NaN points too, but were named in a warning of their own
    n_no_fish = diagnostics.get("n_frames_missing", 0) - len(diagnostics.get("damaged_frames", ()))
    if n_no_fish > 0:
        warnings.warn(f"'{video}': no fish found in {n_no_fish} of "
                      f"{diagnostics['n_frames']} frames (NaN points, quality 0)")
    return path


class _CalibrationColumns:
    """The points' columns `compute_calibration` reads for `calibration`, kept block by block.

    With square pixels, no field and the body width as the scale (the default), only the
    widths the calibration can choose are kept, 8 bytes each: those of quality >= its
    `MIN_QUALITY` (or NaN), and those of lower quality only while no such frame was seen
    (its fallback), with the first row (its first-frame scale). Their median and
    quartiles are those of all the rows. Otherwise the width, quality and points of
    every row (16 to 64 bytes a frame).
    """

    def __init__(self, calibration: CalibrationConfig):
        square = float(calibration.pixel_aspect) == 1.0 and not calibration.field
        self.widths_only = square and calibration.method == "body-width"
        self.names = ["width_px", "quality"]
        if calibration.method == "body-length" or not square:
            self.names += [c for c in POINT_COLUMNS if c.endswith("_px") and c != "width_px"]
        self.parts, self.low_parts = [], []  # widths_only: widths of good / of low-quality frames
        self.first, self.n_rows = None, 0

    def add(self, points: pd.DataFrame) -> None:
        if not self.widths_only:
            self.parts.append(points[self.names].to_numpy(float))
            return
        width, quality = points["width_px"].to_numpy(float), points["quality"].to_numpy(float)
        if self.first is None and len(points):
            self.first = (width[0], quality[0])
            width, quality = width[1:], quality[1:]
        self.n_rows += len(points)
        usable = np.isfinite(width) & (width > 0)
        good = ~(quality < MIN_QUALITY)
        if (usable & good).any():
            self.parts.append(width[usable & good])
            self.low_parts = []  # the fallback is never taken now
        elif not self.parts:
            self.low_parts.append(width[usable])

    def table(self) -> pd.DataFrame:
        if not self.widths_only:
            rows = np.concatenate(self.parts) if self.parts else np.zeros((0, len(self.names)))
            return pd.DataFrame(rows, columns=self.names)
        if self.first is None:
            return pd.DataFrame({"width_px": np.zeros(0), "quality": np.zeros(0)})
        good = bool(self.parts)
        width = np.concatenate([[self.first[0]], *(self.parts if good else self.low_parts)])
        if len(width) == 1 and not (np.isfinite(width[0]) and width[0] > 0):
            width = np.full(self.n_rows, np.nan)  # none usable: the error names every row
        quality = np.full(len(width), 1.0 if good else 0.0)
        quality[0] = self.first[1]
        return pd.DataFrame({"width_px": width, "quality": quality})


def run_pick(video, *, points_path, selection: SelectionConfig = SelectionConfig(), port: int = 0,
             open_browser: bool = True):
    """Open a picking session and bind its local server (127.0.0.1), not serving yet.

    Returns a `fishtrack.picker.server.PickerServer`: ``.url`` (with the session token),
    ``.serve()`` blocks until Ctrl-C (opening the browser first when `open_browser`),
    ``.close()``. Raises `PointsError` for a points file of another video or selection
    (refused, never merged), `OutputError` when the points file cannot be written.
    """
    if port and not 0 < int(port) < 65536:
        raise UsageError(f"--port must be between 1 and 65535, but got {port}")
    server = start_picker(video, points_path, selection=selection, port=port)
    server.open_browser = bool(open_browser)
    return server
