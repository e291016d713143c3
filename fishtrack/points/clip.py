"""Tracking a whole clip: background samples across it, grey decoding, one process or chunks.

`track_clip` is what ``fishtrack track`` and `fishtrack.track` run: it samples frames
across the selection for the background model, decides whether colour footage is really
grey (and then decodes one channel, from the JPEG luma alone for MJPG), and streams the
selected frames once through `fishtrack.points.tracker.detect_points`, or through
`fishtrack.points.parallel.track_chunked` with more than one worker.
"""
from __future__ import annotations

import warnings

import numpy as np
from tqdm import tqdm

from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.errors import OptionError, UsageError, VideoError
from fishtrack.points import parallel
from fishtrack.points.resume import Checkpointer, frames_after
from fishtrack.points.segment import looks_colour
from fishtrack.points.tracker import detect_points, eight_bit_scale, frames_as_uint8, to_uint8
from fishtrack.video.reader import open_video
from fishtrack.video.sampling import spread_indices

#: Background modes of `TrackConfig.background`.
BACKGROUND_MODES = ("clip", "warmup")
#: Colour samples judged when MJPG footage may be grey (a colour seek costs several decodes).
_GREY_PROBE_SAMPLES = 5


def _background_sample_frames(video, selection: SelectionConfig, n_samples: int):
    """(the selection's frame grid, up to `n_samples` frame indices spread evenly over it).

    Positions need not be exact: the container's count is enough, and a short stream
    just gives fewer samples.
    """
    n_est = video.info(exact=False).n_frames
    start = int(selection.start or 0)
    end = n_est - 1 if selection.end is None else min(int(selection.end), n_est - 1)
    step = int(selection.step or 1)
    if n_est <= 0 or end < start:
        return np.arange(0), []
    grid = np.arange(start, end + 1, step)
    return grid, [int(grid[i]) for i in spread_indices(len(grid), n_samples)]


def track_clip(video_path, *, selection: SelectionConfig = SelectionConfig(), config: TrackConfig | None = None,
               field: str | None = None, diagnostics: dict | None = None, workers: int = 1,
               progress: bool = False, midlines: list | None = None, checkpoint=None, checkpoint_every: int = 1000,
               check_frames: bool = True, sink=None):
    """Automatic head / mid / tail points of the selected frames of a video.

    Streams the video once (`fishtrack.points.tracker.detect_points`); memory does not grow
    with the clip's length.

    Parameters
    ----------
    video_path : str or Path
        Video file, folder of numbered images or glob.
    selection : SelectionConfig
        ``start/end/step`` (end inclusive) and ``fps`` (overrides the container's rate).
    config : TrackConfig, optional
        The tracker's options (defaults: ``TrackConfig()``).
    field : {None, 'top', 'bottom'}
        Track one field of interlaced video (y in field rows).
    diagnostics : dict, optional
        Filled with what the tracker did (background method, polarity, frames missing,
        ``damaged_frames``: the frames whose compressed data is damaged, NaN points),
        and ``decoded``: 'grey, JPEG luma' or 'grey' when grey footage stored as RGB was
        decoded to one channel (`fishtrack.video.reader.Video` with ``grey``), else 'as stored'.
    workers : int
        Processes. With more than one (and a selection of at least
        ``workers * parallel.MIN_CHUNK_FRAMES`` frames, background mode 'clip', 8-bit
        frames), the selected frames are split into `workers` contiguous chunks, each
        tracked in its own process from its own start frame (frame-exact decoding, never
        a seek), with the one background model of the clip
        (`fishtrack.points.parallel.track_chunked`). 1 (default) is one process.
    progress : bool
        Show a tqdm bar on stderr.
    midlines : list, optional
        Appended with the frames' `fishtrack.points.tracker.Midlines`: the tracked
        midline, snout first, at `fishtrack.points.tracker.N_MIDLINE_STATIONS` stations
        (for the body wave; ``fishtrack track`` writes them to midlines.csv).
    checkpoint : fishtrack.io.checkpoint.Checkpoint, optional
        Where the one-process run saves its progress every `checkpoint_every` frames
        and, when it holds a checkpoint, goes on from it (`fishtrack.points.resume`): the
        points are those of an uninterrupted run, exactly. The caller checks that the
        checkpoint is this run's (``Checkpoint.saved_key``). With ``workers`` > 1, each
        chunk saves and goes on from its own (`fishtrack.points.parallel`); a checkpoint
        of a run in chunks is refused by a run in one process (`UsageError`).
    checkpoint_every : int
        Frames between checkpoints.
    check_frames : bool
        Check each MJPG frame's compressed data (default); False: damaged frames are not
        flagged (`fishtrack.video.reader.Video` ``check_frames``).
    sink : callable, optional
        ``sink(points, midlines)`` for each block of frames done, in order: nothing per
        frame stays in memory, and the table returned is empty
        (`fishtrack.points.tracker.points_from_observations`).

    Returns
    -------
    DataFrame with the points.csv columns, one row per selected frame.
    """
    config = config if config is not None else TrackConfig()
    workers = 1 if workers is None else int(workers)
    if workers < 1:
        raise OptionError(f"{{workers}} must be >= 1, but got {workers}", "workers")
    if config.background not in BACKGROUND_MODES:
        raise OptionError(f"{{background}} must be one of {', '.join(BACKGROUND_MODES)}, "
                          f"but got '{config.background}'", "background")
    open_kwargs = {"field": field} if field is not None else {}
    if not check_frames:
        open_kwargs["check_frames"] = False
    background_frames = background_indices = None
    grid, pick = np.arange(0), []
    with open_video(video_path, fps=selection.fps, **open_kwargs) as v:
        if config.background == "clip":
            grid, pick = _background_sample_frames(v, selection, config.background_samples)
        # grey footage stored as RGB is decoded grey, as the background model would judge
        # it (`looks_colour`): an MJPG from its JPEG luma alone, 2.5x faster, judged on 5
        # colour samples (a seek through the colour decoder costs several decodes; the grey
        # samples are then read in order, the skipped packets undecoded); any other video on
        # all its samples
        jpeg = v.kind == "video" and v.info(exact=False).codec.upper() == "MJPG"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                probe = (v.sample_frames(pick[::max(1, len(pick) // _GREY_PROBE_SAMPLES)] if jpeg else pick)
                         if pick else [v.read_frame(int(selection.start or 0))])
            except VideoError:  # a start past the end: reading the frames says so
                probe = []
        grey = (bool(probe) and probe[0].ndim == 3 and probe[0].dtype == np.uint8
                and not looks_colour(np.stack(probe)))
        if pick and not jpeg and probe:
            background_frames = np.stack([np.ascontiguousarray(f[..., 1]) for f in probe] if grey else probe)
            background_indices = list(pick)
    # the first reader's chunk table (16 bytes a frame) goes before the second reads its own
    del v
    if grey:
        open_kwargs["grey"] = True
    diag = diagnostics if diagnostics is not None else {}
    with open_video(video_path, fps=selection.fps, **open_kwargs) as v:
        if diagnostics is not None:
            diagnostics["decoded"] = "grey, JPEG luma" if v.jpeg_luma else "grey" if grey else "as stored"
        if pick and jpeg:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                samples = v.sample_frames(pick)
            # a damaged frame (concealed garbage) must not enter the background model
            kept = [(k, f) for k, f in zip(pick, samples) if k not in v.damaged_frames] or list(zip(pick, samples))
            background_frames = np.stack([f for _, f in kept]) if kept else None
            background_indices = [k for k, _ in kept]
        scale, background_frames = _in_eight_bits(v, selection, probe, background_frames)
        if (workers > 1 and background_frames is not None and scale is None
                and len(grid) >= workers * parallel.MIN_CHUNK_FRAMES):
            points = parallel.track_chunked(video_path, frames_grid=grid, end=selection.end, fps=selection.fps,
                                            config=config, open_kwargs=open_kwargs,
                                            background_frames=background_frames, workers=workers,
                                            diagnostics=diag, midlines=midlines, background_indices=background_indices,
                                            checkpoint=checkpoint, checkpoint_every=checkpoint_every, sink=sink)
            if points is not None:
                return _report_damaged(points, video_path, diag)
            if checkpoint is not None:  # the chunks failed: one process, from the first frame
                checkpoint.remove()
        _refuse_chunk_checkpoint(checkpoint)
        checkpointer = (Checkpointer(checkpoint, every_frames=checkpoint_every, step=int(selection.step or 1),
                                     damaged=v.damaged_frames) if checkpoint is not None else None)
        resume = checkpointer.resume() if checkpointer is not None else None
        if resume is not None:
            v.damaged_frames.update(resume.damaged)
            diag["resumed_from_frame"] = resume.next_frame
        frames = (v.iter_frames(start=selection.start, end=selection.end, step=selection.step) if resume is None
                  else frames_after(v, resume.next_frame, end=selection.end, step=selection.step))
        frames = tqdm(frames_as_uint8(frames, scale), desc="track", unit="frame", leave=False, disable=not progress)
        points = detect_points(frames, config=config, fps=v.fps, diagnostics=diag,
                               background_frames=background_frames, damaged=v.damaged_frames, resume=resume,
                               on_checkpoint=checkpointer, midlines=midlines,
                               background_indices=background_indices, sink=sink)
        diag["damaged_frames"] = _damaged_kept(points, v.damaged_frames, diag, sink)
        return _report_damaged(points, video_path, diag)


def _in_eight_bits(v, selection: SelectionConfig, probe: list, background_frames):
    """(the clip's 8-bit scale, None for 8-bit frames; the background samples in 8 bits).

    Frames of more than 8 bits (image sequences) get one factor for the whole clip, from
    its first selected frame (`fishtrack.points.tracker.eight_bit_scale`): the background
    samples and every frame alike, and a resumed run the same one.
    """
    if not probe or probe[0].dtype == np.uint8:
        return None, background_frames
    scale = eight_bit_scale(v.read_frame(int(selection.start or 0)))
    return scale, (to_uint8(background_frames, scale) if background_frames is not None else None)


def _damaged_kept(points, damaged, diag: dict, sink) -> list:
    """The damaged frames among the points' (with a `sink`, the points went there: those
    the tracker recorded as damaged, every damaged frame it was given)."""
    if sink is None:
        kept = set(points["frame"].tolist())
        return sorted(k for k in damaged if k in kept)
    runs = diag.get("frames_missing_by_reason", {}).get("damaged", [])
    return [k for first, last in runs for k in range(first, last + 1)]


def _refuse_chunk_checkpoint(checkpoint) -> None:
    """`UsageError` when `checkpoint` holds a run in chunks (`--workers` > 1), which one
    process cannot go on from."""
    layout = checkpoint.saved_layout() if checkpoint is not None else None
    if layout is not None:
        n = len(layout["chunks"])
        raise UsageError(f"'{checkpoint.directory}' holds the checkpoint of a track in {n} chunks (--workers {n}); "
                         f"give --workers {n} to go on from it, or --no-resume to start again (deleting it)")


def _report_damaged(points, video_path, diagnostics: dict | None):
    """Warn once, naming the frames whose data was damaged (they have NaN points)."""
    damaged = (diagnostics or {}).get("damaged_frames") or []
    if damaged:
        shown = ", ".join(map(str, damaged[:20])) + (", ..." if len(damaged) > 20 else "")
        warnings.warn(f"'{video_path}': {len(damaged)} damaged frame{'s' if len(damaged) != 1 else ''} "
                      f"({shown}) got NaN points (their compressed data is corrupt; the decoder would have "
                      f"concealed it)")
    return points
