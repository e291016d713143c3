"""``fishtrack overlay``: a video with the points drawn on every frame (`fishtrack.report.overlay`).

The frames are the video's own, decoded in order (frame ``k`` is the ``k``-th decoded
frame, as everywhere in fishtrack), so each point sits on the frame it was measured in.
They are drawn as decoded, without the reader's damaged-frame check
(`fishtrack.video.reader.Video` ``check_frames``): the check speaks at tracking time
(the frames in ``track.json`` ``damaged_frames`` have no points to draw), and here it
would cost half of the decoding at 640x480 MJPG, and a second decode of other codecs.
"""
from __future__ import annotations

import functools
import itertools
import math
import os
import warnings
from pathlib import Path

from tqdm import tqdm

from fishtrack.app.convert import video_points
from fishtrack.config import SelectionConfig
from fishtrack.errors import OutputError, PointsError, UsageError
from fishtrack.io import dlc
from fishtrack.report.overlay import overlay_frames
from fishtrack.video.ffmpeg_writer import ENCODERS, FFMPEG_ENV, ffmpeg_encoders, find_ffmpeg, write_video_ffmpeg
from fishtrack.video.reader import can_write_video, open_video, prefetched, write_video

#: The codec OpenCV's writer uses for each output name ending (without ffmpeg).
OVERLAY_CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "mjpg"}
#: The ffmpeg encoders tried for each output name ending, best first. An .avi stays with
#: OpenCV's MJPG writer: ffmpeg's MJPG encoder is the same code, and costs a range conversion more.
FFMPEG_ENCODERS = {".mp4": ("h264", "mpeg4"), ".m4v": ("h264", "mpeg4"), ".mov": ("h264", "mpeg4")}
#: Decoded frames handed from the decoding thread at a time: one queue hand-over (two lock
#: round trips, the GIL taken by both threads) per batch instead of per frame.
HANDOVER_FRAMES = 8


def overlay_codec(out: Path) -> tuple[Path, str, str | None]:
    """(path, codec, ffmpeg) to write `out` with.

    .mp4 / .m4v / .mov with an ffmpeg (`find_ffmpeg`): H.264 (or MPEG-4 part 2 when
    that ffmpeg lacks libx264), encoded by ffmpeg beside the decoding
    (`write_video_ffmpeg`). Without one, a warning, and OpenCV's mp4v writer; when this
    OpenCV cannot write mp4v either, the video goes to ``out`` with the ending .avi in
    MJPG instead, with a warning. .avi: OpenCV's MJPG writer (ffmpeg is None).
    """
    suffix = out.suffix.lower()
    if suffix not in OVERLAY_CODECS:
        raise UsageError(f"--out '{out}': expected a video name ending in {', '.join(OVERLAY_CODECS)}, "
                         f"but got {suffix or '(none)'!r}")
    codec = OVERLAY_CODECS[suffix]
    if suffix not in FFMPEG_ENCODERS:
        return out, codec, None
    ffmpeg = find_ffmpeg()
    if ffmpeg is not None:
        have = ffmpeg_encoders(ffmpeg)
        for encoder in FFMPEG_ENCODERS[suffix]:
            if ENCODERS[encoder][0] in have:
                return out, encoder, ffmpeg
    named = os.environ.get(FFMPEG_ENV)
    where = f"{FFMPEG_ENV}={named!r}" if named else "ffmpeg on PATH"
    why = "not found" if ffmpeg is None else f"has no {' or '.join(FFMPEG_ENCODERS[suffix])} encoder"
    warnings.warn(f"{where}: {why}; writing '{out}' as MPEG-4 part 2 ({codec}, which browsers do not play) with "
                  f"OpenCV's writer instead of H.264 (install ffmpeg, or set {FFMPEG_ENV} to one)")
    if codec == "mp4v" and not can_write_video("mp4v", suffix):
        fallback = out.with_suffix(".avi")
        warnings.warn(f"this OpenCV cannot write MPEG-4 (mp4v) video; writing '{fallback}' (MJPG AVI) "
                      f"instead of '{out}'")
        return fallback, "mjpg", None
    return out, codec, None


def prefetch_depth(frame_bytes: int) -> int:
    """How many decoded frames may wait to be drawn and encoded: 64 MiB of them, 8 to 1024.

    Enough for decoding to run on while ffmpeg starts (0.1-0.3 s), at small frame sizes
    too, where that is hundreds of frames.
    """
    return int(min(1024, max(8, (64 << 20) // max(1, frame_bytes))))


def batched(items, size: int):
    """The items in lists of `size` (the last one shorter)."""
    batch = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def check_writable(out: Path) -> None:
    """A one-line error before any decoding when `out` cannot be written."""
    if out.is_dir():
        raise UsageError(f"--out '{out}' is a folder; expected a video file name such as overlay.mp4")
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write '{out}': the folder '{parent}' is not writable")


def selected_points(points, selection: SelectionConfig, source):
    """The rows of `points` on the frames of `selection` (start, end inclusive, step)."""
    start, step = selection.start or 0, selection.step or 1
    if step < 1:
        raise UsageError(f"--step must be at least 1, but got {step}")
    if start < 0:
        raise UsageError(f"--start must be >= 0, but got {start}")
    frames = points["frame"].to_numpy()
    keep = (frames >= start) & ((frames - start) % step == 0)
    if selection.end is not None:
        keep &= frames <= selection.end
    if not keep.any():
        raise PointsError(f"'{source}': no frame in the selection --start {start} --end {selection.end} "
                          f"--step {step} (the file has frames {int(frames.min())} to {int(frames.max())})")
    return points.loc[keep].reset_index(drop=True)


def _drawn(decoded, load_points, *, fps, points_source, video_source):
    """The ``(frame_idx, frame)`` of `decoded` as frames with their points drawn, in place.

    The first frame is asked for before the points are read (`load_points`), so the
    decoding (a thread) and ffmpeg (already started) run while they are; after the last
    frame, an error if the points go past the video's last decoded frame.
    """
    try:
        first = next(decoded, None)
    except Exception:
        load_points()  # an error in the points (none in the selection, ...) is the one to name
        raise
    points = load_points()
    last_decoded = -1

    def frames():
        nonlocal last_decoded
        for frame_idx, frame in itertools.chain([first] if first is not None else [], decoded):
            last_decoded = frame_idx
            yield frame_idx, frame

    yield from overlay_frames(frames(), points, fps=fps, in_place=True)
    last_points_frame = int(points["frame"].max())
    if last_points_frame > last_decoded:
        raise PointsError(f"'{points_source}' has points on frame {last_points_frame}, but the selection of "
                          f"'{video_source}' ends at frame {last_decoded}; expected the points of this video")


def run_overlay(video, *, points_path, out, selection: SelectionConfig = SelectionConfig(), bodypart_map=None,
                min_likelihood=None, individual=None, points=None, progress: bool = False, camera=None,
                dltdv_origin=None, image_size_px=None) -> tuple[Path, int]:
    """Write `out`: the selected frames of `video` with the points of `points_path` drawn.

    Points may be any readable points file (`fishtrack.io.formats`; see `video_points`
    for `camera`, `dltdv_origin`, `image_size_px`), or a points table given as `points`
    (then `points_path` only names it in messages). The video has the source's frame
    rate divided by ``selection.step``, so it plays in real time. It is written
    atomically (nothing at `out` until the last frame is in). Returns (the path
    written, which ends in .avi when mp4v could not be written: see `overlay_codec`;
    the number of frames).
    """
    out = Path(out)
    check_writable(out)
    dlc.check_min_likelihood(min_likelihood)
    step = selection.step or 1
    path, codec, ffmpeg = overlay_codec(out)
    with open_video(video, fps=selection.fps, check_frames=False) as v:
        fps = v.fps
        if not (math.isfinite(fps) and fps > 0):
            raise UsageError(f"'{video}' has no frame rate; give --fps")

        def load_points():
            table = points if points is not None else video_points(
                points_path, v, bodypart_map=bodypart_map, min_likelihood=min_likelihood, individual=individual,
                camera=camera, dltdv_origin=dltdv_origin, image_size_px=image_size_px)
            return selected_points(table, selection, points_path)

        frames = v.iter_frames(start=selection.start or 0, end=selection.end, step=step)
        if progress:
            end = v.info(exact=False).n_frames - 1 if selection.end is None else selection.end
            frames = tqdm(frames, desc="overlay", unit="frame", leave=False,
                          total=max(0, (end - (selection.start or 0)) // step + 1))
        n_written = 0

        def counted(images):
            nonlocal n_written
            for image in images:
                n_written += 1
                yield image

        height, width = v.frame_shape[:2]
        draw = functools.partial(_drawn, load_points=load_points, fps=fps, points_source=points_path,
                                 video_source=video)
        if ffmpeg is not None:
            # decoding in a thread, drawing here, encoding in ffmpeg's process: three workers
            decoded = prefetched(batched(frames, HANDOVER_FRAMES),
                                 max(1, prefetch_depth(width * height * 3) // HANDOVER_FRAMES))
            try:
                write_video_ffmpeg(path, counted(draw(itertools.chain.from_iterable(decoded))), fps=fps / step,
                                   encoder=codec, ffmpeg=ffmpeg, frame_size=(width, height))
            finally:
                decoded.close()  # stops the decoding thread before the video closes
        else:
            write_video(path, counted(draw(iter(frames))), fps=fps / step, codec=codec, prefetch=8)
    return path, n_written
