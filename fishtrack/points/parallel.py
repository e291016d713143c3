"""A clip tracked in contiguous chunks, one process each, decided as one clip.

The background is estimated once from the clip-wide samples and sent to every chunk.
Each chunk returns its per-frame measurements (midline ends, shape evidence, lengths...),
and the clip-wide decisions -- implausible lengths against the clip's median, and
head-tail identity by one Viterbi pass (`fishtrack.points.tracker.resolve_head_tail`) --
are taken once over the joined chunks, exactly as in one process: no seam can flip the
identity. A chunk's first frames differ from the one-process run only through the
tracker's running state, which is warmed up over the `CHUNK_WARMUP_FRAMES` frames before
the seam, and through the slow selective background update
(``TrackConfig.background_update_every``), which each chunk restarts from the clip's
background (with updates off, or under camera-shift registration, chunks give the
one-process result exactly).

With a checkpoint (`fishtrack.io.checkpoint.Checkpoint`), each chunk saves its own
progress in a folder of its own inside it (``chunk-KK``), as a one-process run does
(`fishtrack.points.resume.Checkpointer`), and the checkpoint's state records the chunk
layout. A run killed at any point (SIGKILL included: the chunk processes die with their
parent) and started again with the same options goes on from each chunk's last
checkpoint, bit for bit, and gives the points of an uninterrupted run.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import multiprocessing
import signal
import warnings

import numpy as np

from fishtrack.config import TrackConfig
from fishtrack.errors import UsageError
from fishtrack.io.checkpoint import Checkpoint
from fishtrack.points.resume import Checkpointer, frames_after
from fishtrack.points.segment import choose_background
from fishtrack.points.tracker import Observations, acquire, frames_as_uint8, observe_frames, points_from_observations
from fishtrack.video.reader import open_video

MIN_CHUNK_FRAMES = 200  # shorter chunks do not pay for the extra processes and warm-up
CHUNK_WARMUP_FRAMES = 50  # frames tracked before a chunk's first frame and dropped


def _die_with_parent() -> None:
    """In a chunk process: SIGKILL it when the parent dies (``prctl(PR_SET_PDEATHSIG)``,
    Linux), so that a killed run leaves no chunk writing its checkpoint."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG


def _chunk_frames(v, warm_start, end, step, resume):
    """The chunk's frames, from its checkpoint's next frame when resuming (none when the
    chunk was done: the last chunk's end is the stream's, None)."""
    if resume is None:
        return v.iter_frames(start=warm_start, end=end, step=step)
    return frames_after(v, resume.next_frame, end=end, step=step)


def _track_chunk(video_path, open_kwargs, fps, warm_start, first, end, step, background, config, frame_shape,
                 acquisition=None, checkpoint=None, checkpoint_every=1000):
    """One chunk in a worker process: per-frame measurements of frames ``first..end``.

    Decoding starts at `warm_start` (frame-exact: `Video.iter_frames` decodes in order
    from the stream's start, never seeking by timestamp); the frames before `first` only
    warm the tracker's running state (expected size, search window, velocity) up. With
    `checkpoint` (the chunk's own), progress is saved every `checkpoint_every` frames and
    a saved one is gone on from.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_video(video_path, fps=fps, **open_kwargs) as v:
            checkpointer = (Checkpointer(checkpoint, every_frames=checkpoint_every, step=step,
                                         damaged=v.damaged_frames) if checkpoint is not None else None)
            resume = checkpointer.resume() if checkpointer is not None else None
            if resume is not None:
                v.damaged_frames.update(resume.damaged)
            frames = frames_as_uint8(_chunk_frames(v, warm_start, end, step, resume))
            obs, n_border = observe_frames(frames, background, config, frame_shape, keep_from=first,
                                           damaged=v.damaged_frames, fps=v.fps, acquisition=acquisition,
                                           resume=resume, on_checkpoint=checkpointer)
            damaged = sorted(k for k in v.damaged_frames if k >= first)
    resumed_from = None if resume is None else resume.next_frame
    return obs.trimmed(), n_border, [str(w.message) for w in caught], damaged, resumed_from


def _chunk_checkpoints(checkpoint, jobs) -> list:
    """Each chunk's checkpoint inside `checkpoint` (None: none), after checking that the
    checkpoint on disk, if any, has this chunk layout (`UsageError` otherwise); the
    layout is recorded when there is none."""
    if checkpoint is None:
        return [None] * len(jobs)
    layout = {"chunks": [list(job[3:6]) for job in jobs]}  # (warm_start, first, end) of each
    saved = checkpoint.saved_layout()
    if saved is None:
        checkpoint.save_layout(layout)
    elif saved != layout:
        raise UsageError(f"'{checkpoint.directory}' holds the checkpoint of a track in {len(saved['chunks'])} "
                         f"chunks, but this run has {len(jobs)} (--workers differs); give the same --workers "
                         f"to go on from it, or --no-resume to start again (deleting it)")
    return [Checkpoint(checkpoint.directory / f"chunk-{k:02d}", {**checkpoint.key, "chunk": layout["chunks"][k]})
            for k in range(len(jobs))]


def track_chunked(video_path, *, frames_grid, end, fps, config: TrackConfig, open_kwargs: dict,
                  background_frames: np.ndarray, workers: int, diagnostics: dict | None = None,
                  midlines: list | None = None, background_indices=None, checkpoint=None,
                  checkpoint_every: int = 1000, sink=None):
    """Points of the frames `frames_grid` (evenly stepped), tracked in `workers` processes.

    `end` is the selection's last frame (None: to the end of the stream), `fps` the
    frame-rate override, `open_kwargs` what `open_video` needs to decode as the caller
    does (field, grey); `midlines` as `fishtrack.points.tracker.detect_points`'. Returns
    None (the caller then runs one process) when the chunks do not join up into the
    expected frames, e.g. a truncated file whose container claims more frames, or when the
    process pool fails (with a warning naming the failure). `checkpoint`: where the chunks
    save their progress every `checkpoint_every` frames and go on from it (the module's
    docstring); a checkpoint of another chunk layout is refused (`UsageError`). `sink`: as
    `fishtrack.points.tracker.points_from_observations`'.
    """
    frames_grid = np.asarray(frames_grid)
    bg = choose_background(np.asarray(background_frames), inpaint_static=config.inpaint_static,
                           register=config.register)
    frame_shape = background_frames.shape[1:]
    acquisition = acquire(np.asarray(background_frames), bg, config, background_indices)
    step = int(frames_grid[1] - frames_grid[0]) if len(frames_grid) > 1 else 1
    chunks = [c for c in np.array_split(frames_grid, workers) if len(c)]
    jobs = []
    for k, chunk in enumerate(chunks):
        first = int(chunk[0])
        warm_start = max(int(frames_grid[0]), first - CHUNK_WARMUP_FRAMES * step)
        chunk_end = int(chunk[-1]) if k < len(chunks) - 1 else end
        jobs.append((video_path, open_kwargs, fps, warm_start, first, chunk_end, step, bg, config, frame_shape,
                     acquisition))
    chunk_checkpoints = _chunk_checkpoints(checkpoint, jobs)
    jobs = [(*job, cp, int(checkpoint_every)) for job, cp in zip(jobs, chunk_checkpoints)]
    try:
        ctx = multiprocessing.get_context("fork")
        with concurrent.futures.ProcessPoolExecutor(max_workers=len(jobs), mp_context=ctx,
                                                    initializer=_die_with_parent) as pool:
            results = list(pool.map(_track_chunk, *zip(*jobs)))
    except Exception as exc:  # noqa: BLE001 - any failure of the parallel path: the one-process path decides
        # said, not silent: the one-process run differs slightly (the chunks' running state)
        warnings.warn(f"'{video_path}': tracking in {len(jobs)} processes failed ({type(exc).__name__}: {exc}); "
                      f"tracking in one process" + (", from the first frame" if checkpoint is not None else ""))
        return None
    parts, n_border, messages, damaged = [], 0, [], set()
    diag = diagnostics if diagnostics is not None else {}
    if checkpoint is not None and any(r[4] is not None for r in results):
        diag["resumed_chunks_from_frames"] = [r[4] for r in results]
    for k, (obs, chunk_border, chunk_messages, chunk_damaged, _) in enumerate(results):
        if k < len(chunks) - 1 and not np.array_equal(obs.frames, chunks[k]):
            return None
        parts.append(obs)
        n_border += chunk_border
        messages += chunk_messages
        damaged.update(chunk_damaged)
    obs = Observations.concatenate(parts)
    if not len(obs) or not np.array_equal(obs.frames, int(frames_grid[0]) + step * np.arange(len(obs))):
        return None
    for message in dict.fromkeys(messages):
        warnings.warn(message)
    with open_video(video_path, fps=fps, **open_kwargs) as v:
        video_fps = v.fps
    diag["workers"] = len(jobs)
    if acquisition is not None:
        diag["acquisition"] = acquisition.report
    diag["damaged_frames"] = sorted(set(obs.frames[:len(obs)].tolist()) & damaged)
    return points_from_observations(obs, background=bg, config=config, fps=video_fps, n_border=n_border,
                                    diagnostics=diag, midlines=midlines, sink=sink)
