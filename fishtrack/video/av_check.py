"""FFmpeg's own damage signals for videos that are not MJPG, through PyAV (the ``[av]`` extra).

OpenCV decodes a damaged H.264 or MPEG-4 frame with its errors concealed and says nothing.
FFmpeg knows: it marks a frame it concealed errors in as corrupt, and it raises when it
cannot decode a packet at all. `AvDamage` decodes the same file a second time through
PyAV, in step with OpenCV's frames (frame k = the k-th decoded frame of both), and gives
each frame's damage, or None:

- the frame is flagged corrupt by FFmpeg (errors concealed in it);
- a packet before it could not be decoded: from there on the two decoders may number
  the frames differently, so every later frame is flagged (flag rather than guess);
- it is predicted (a P or B frame) from a damaged frame: damage spreads to every frame
  up to the next intact key frame, which refreshes the whole picture;
- OpenCV's decode of it differs from FFmpeg's (different concealment, or the two have
  numbered the frames differently): intact frames decode alike (`DISAGREE_LEVELS`);
- FFmpeg has no frame there (the two disagree on the count).

Limits, measured in ``tests/test_faults.py``: H.264 and MPEG-4 part 2 carry no checksums,
so a changed byte that leaves the bit stream valid decodes in step to other pixels and
FFmpeg cannot see it; those frames pass (docs: "Reliability").
"""
from __future__ import annotations

import numpy as np

#: OpenCV's and FFmpeg-through-PyAV's decodes of one frame are not the same picture when,
#: on a 1-in-4 grid, more than DISAGREE_FRACTION of the pixels differ by more than
#: DISAGREE_LEVELS grey levels, or the mean difference exceeds DISAGREE_MEAN_LEVELS.
#: Intact frames may differ by their RGB conversion only; measured: bit-identical on two
#: real H.264 clips, a real FFV1 clip and synthetic H.264 / MPEG-4, with opencv 5.1 and 4.11
#: beside PyAV 18.1.
DISAGREE_LEVELS = 8
DISAGREE_FRACTION = 0.001
DISAGREE_MEAN_LEVELS = 3.0


def have_pyav() -> bool:
    """Whether PyAV (``pip install fishtrack[av]``) can be imported."""
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


class AvDamage:
    """Per-frame damage of `path`'s first video stream as FFmpeg (PyAV) reports it; see the module docstring."""

    def __init__(self, path: str):
        self.path = str(path)
        self._frames = None  # generator of (reason or None, PyAV frame)
        self._pos = 0  # index of the next frame it gives

    def _open(self):
        self._frames = _damage_stream(self.path)
        self._pos = 0

    def reason(self, index: int, frame: np.ndarray | None = None) -> str | None:
        """Why frame `index` is damaged, or None; `frame` is OpenCV's decode (RGB or grey), compared with FFmpeg's.

        Indices must increase between calls; a smaller one starts FFmpeg's decode again."""
        if self._frames is None or index < self._pos:
            self._open()
        item = None
        while self._pos <= index:
            item = next(self._frames, None)
            self._pos += 1
            if item is None:
                self._frames = iter(())  # the stream ended: every later index has no frame
        if item is None:
            return "FFmpeg (PyAV) decodes no frame here: the two decoders disagree on the frame count"
        why, av_frame = item
        if why is None and frame is not None and _disagree(frame, av_frame):
            why = "OpenCV's and FFmpeg's (PyAV's) decodes of it differ (concealed damage, or frames numbered apart)"
        return why

    def close(self):
        """Stop FFmpeg's decode (closing twice is harmless)."""
        if self._frames is not None and hasattr(self._frames, "close"):
            self._frames.close()
        self._frames = None


def _damage_stream(path: str):
    """Yield (reason or None, frame) for each frame FFmpeg decodes from `path`, in output order."""
    import av

    tainted = None  # why the frames predicted from here on are damaged
    unaligned = None  # set after a packet that did not decode: numbering may differ from here on
    with av.open(path) as container:
        stream = container.streams.video[0]
        stream.thread_type = "NONE"  # frames come out in step with their packets
        for packet in _packets(container, stream):
            try:
                decoded = packet.decode()
            except av.error.FFmpegError as exc:
                why = getattr(exc, "strerror", None) or exc
                unaligned = unaligned or f"FFmpeg could not decode a packet before it ({why})"
                continue
            for av_frame in decoded:
                why, tainted = _frame_reason(av_frame, tainted)
                yield (unaligned or why), av_frame
    return


def _packets(container, stream):
    """The stream's packets; a demuxing error ends them (the frames so far stand)."""
    import av

    try:
        yield from container.demux(stream)
    except av.error.FFmpegError:
        return


def _frame_reason(av_frame, tainted):
    """(reason or None, new taint) for one decoded frame."""
    if av_frame.is_corrupt:
        return "FFmpeg flags it corrupt (decoding errors concealed in it)", "it is predicted from a damaged frame"
    if av_frame.key_frame:
        return None, None  # an intact key frame refreshes the picture
    return tainted, tainted


def _disagree(frame: np.ndarray, av_frame) -> bool:
    """Whether OpenCV's `frame` and PyAV's `av_frame` are different pictures."""
    fmt = "gray" if frame.ndim == 2 else "rgb24"
    try:
        # swscale in this thread: its thread pool (FFmpeg 7+) hangs in a process forked after
        # the pool started, as the --workers chunks are
        theirs = av_frame.to_ndarray(format=fmt, threads=1)
    except TypeError:  # PyAV before `threads` (its FFmpeg's swscale has no threads)
        theirs = av_frame.to_ndarray(format=fmt)
    if theirs.shape != frame.shape:
        return True
    diff = np.abs(frame[::4, ::4].astype(np.int16) - theirs[::4, ::4].astype(np.int16))
    return float(diff.mean()) > DISAGREE_MEAN_LEVELS or float((diff > DISAGREE_LEVELS).mean()) > DISAGREE_FRACTION
