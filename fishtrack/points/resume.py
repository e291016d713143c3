"""Checkpoints of a one-process track, and going on from one.

`Checkpointer` is the callback `fishtrack.points.tracker.observe_frames` calls after every
frame: every `every_frames` frames it hands the checkpoint store
(`fishtrack.io.checkpoint.Checkpoint`) the rows of `Observations` done since its last save
and the tracker's whole running state (expected size, search window, velocity, running
medians, and the background with its selective updates), pickled. `Checkpointer.resume`
gives that state back (`ResumeState`), and tracking goes on from the next frame of the
selection exactly as if it had never stopped: the per-frame measurements of a resumed run
are those of an uninterrupted one, bit for bit, and the clip-wide decisions (lengths,
head-tail identity) are taken over all of them at the end as always.
"""
from __future__ import annotations

from dataclasses import dataclass

from fishtrack.errors import OptionError
from fishtrack.points.tracker import Observations

__all__ = ["Checkpointer", "ResumeState", "frames_after"]


@dataclass
class ResumeState:
    """Where a checkpointed track goes on from.

    ``tracker`` the tracker's running state (with its background); ``observations`` the
    per-frame measurements of the frames done; ``n_border`` frames refused at the border
    so far; ``next_frame`` the first frame still to track; ``damaged`` the damaged frames
    found so far (index -> problem).
    """

    tracker: object
    observations: Observations
    n_border: int
    next_frame: int
    damaged: dict


def frames_after(video, next_frame: int, *, end=None, step: int = 1):
    """``(index, frame)`` of a selection (`end` inclusive, None: to the stream's end; `step`)
    from a checkpoint's `next_frame` on; none when the checkpoint was taken after the
    selection's or the video's last frame (a run, or a chunk, killed after its last save)."""
    if end is not None and int(next_frame) > int(end):
        return
    try:
        yield from video.iter_frames(start=int(next_frame), end=end, step=step)
    except OptionError as exc:
        if "start" not in exc.options:  # only "the start is past the last frame" means done
            raise


def _observations(parts) -> Observations:
    """The rows of the checkpoint's parts, on disk as in the run that saved them."""
    obs = Observations(parts[0]["midlines"].shape[1], spill=True)
    for part in parts:
        obs.extend(part)
    return obs


class Checkpointer:
    """Saves the tracker's progress to `store` every `every_frames` frames.

    `step` is the selection's step (the next frame after frame ``i`` is ``i + step``),
    `damaged` the video's damaged-frame record (`fishtrack.video.reader.Video.damaged_frames`),
    saved with each checkpoint.
    """

    def __init__(self, store, *, every_frames: int, step: int, damaged: dict):
        self.store = store
        self.every_frames = max(1, int(every_frames))
        self.step = int(step)
        self.damaged = damaged
        self.saved_rows = 0  # rows of the observations already in the store
        self._since_save = 0
        self.n_saves = 0

    def resume(self) -> ResumeState | None:
        """The state of the store's last checkpoint (None: there is none)."""
        loaded = self.store.load()
        if loaded is None:
            return None
        parts, state = loaded
        obs = _observations(parts)
        self.saved_rows = len(obs)
        return ResumeState(tracker=state["tracker"], observations=obs, n_border=int(state["n_border"]),
                           next_frame=int(state["next_frame"]), damaged=dict(state["damaged"]))

    def __call__(self, frame_idx: int, tracker, obs: Observations, n_border: int) -> None:
        """After frame `frame_idx`: save a checkpoint if `every_frames` frames went by."""
        self._since_save += 1
        if self._since_save < self.every_frames:
            return
        self._since_save = 0
        part = {name: getattr(obs, name)[self.saved_rows:len(obs)] for name in Observations.ARRAYS}
        self.store.save(part, {"tracker": tracker, "n_border": int(n_border), "next_frame": int(frame_idx) + self.step,
                               "damaged": dict(self.damaged)})
        self.saved_rows = len(obs)
        self.n_saves += 1
