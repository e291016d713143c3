"""Writing video through an ``ffmpeg`` process, so that encoding runs on a core of its own.

`write_video_ffmpeg` converts each RGB frame to YUV 4:2:0 here (OpenCV's
``COLOR_RGB2YUV_I420``: BT.601, limited range, labelled so in the file, so players do not
take HD frames for BT.709) and pipes it to ``ffmpeg``, which encodes while this process
decodes and draws the next frames. Converting here costs less than half of what
ffmpeg's own RGB conversion costs (measured at 640x480), and halves the bytes piped.

Chroma placement: OpenCV's conversion averages each 2x2 block, centred half a pixel
from where FFmpeg's decoders (OpenCV's reader among them) put a 4:2:0 chroma sample, so
decoded colours would sit ~0.5 px right of and below the luma, and a coloured disc's
centre 0.3-0.5 px off its point. A 2x2 filter (weights 9, 3, 3, 1 / 16) moves each
chroma sample there, as FFmpeg's own RGB conversion places it (measured on decoded
discs: bias under 0.15 px, against 0.3-0.5 px without it).

4:2:0 needs an even width and height: a frame of odd size gets its last column / row
repeated (pixel coordinates are unchanged; the file is one pixel wider / taller).

The ``ffmpeg`` used is ``$FISHTRACK_FFMPEG`` when set (a path or a name on PATH), else
``ffmpeg`` on PATH (`find_ffmpeg`).
"""
from __future__ import annotations

import functools
import os
import shutil
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from fishtrack.errors import UsageError, VideoError
from fishtrack.io.tables import atomic_path
from fishtrack.video.reader import prefetched

#: The environment variable naming the ffmpeg to run.
FFMPEG_ENV = "FISHTRACK_FFMPEG"
#: ffmpeg's encoder and output options for each encoder name: fast settings, as the
#: overlay is for looking at (x264's ultrafast preset, constant quality 23: no B-frames).
ENCODERS = {
    "h264": ("libx264", ["-preset", "ultrafast", "-crf", "23", "-threads", "1", "-pix_fmt", "yuv420p"]),
    "mpeg4": ("mpeg4", ["-q:v", "5", "-threads", "1", "-pix_fmt", "yuv420p"]),
}
_BT601 = ["-colorspace", "smpte170m", "-color_primaries", "smpte170m", "-color_trc", "smpte170m"]
_PIPE_BYTES = 1 << 20  # a frame per pipe write instead of 64 KiB pieces
_CHROMA_SHIFT = np.float32([[9, 3], [3, 1]]) / 16  # a quarter chroma pixel right and down (module docstring)


def find_ffmpeg() -> str | None:
    """The ffmpeg to run (module docstring): its path, or None when there is none."""
    return shutil.which(os.environ.get(FFMPEG_ENV) or "ffmpeg")


@functools.lru_cache(maxsize=8)
def ffmpeg_encoders(ffmpeg: str) -> frozenset[str]:
    """The names of the video encoders `ffmpeg` has (``ffmpeg -encoders``); empty when it does not run."""
    try:
        listing = subprocess.run([ffmpeg, "-hide_banner", "-encoders"], capture_output=True, text=True,
                                 timeout=30, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        return frozenset()
    rows = (line.split() for line in listing.splitlines())
    return frozenset(row[1] for row in rows if len(row) > 1 and row[0].startswith("V"))


def ffmpeg_command(ffmpeg: str, out: Path, *, width: int, height: int, fps: float, encoder: str) -> list[str]:
    """The command that encodes raw ``yuv420p`` frames of ``width x height`` from stdin into `out`."""
    if encoder not in ENCODERS:
        raise UsageError(f"Invalid encoder '{encoder}'. Must be one of: {', '.join(ENCODERS)}")
    rate = Fraction(float(fps)).limit_denominator(100_000)
    codec, options = ENCODERS[encoder]
    return [ffmpeg, "-hide_banner", "-nostdin", "-loglevel", "error", "-y",
            "-f", "rawvideo", "-pix_fmt", "yuv420p", "-s", f"{width}x{height}",
            "-r", f"{rate.numerator}/{rate.denominator}", "-i", "pipe:0",
            "-an", "-c:v", codec, *options, *_BT601, str(out)]


def _even(frame: np.ndarray) -> np.ndarray:
    height, width = frame.shape[:2]
    if height % 2 or width % 2:
        frame = cv2.copyMakeBorder(frame, 0, height % 2, 0, width % 2, cv2.BORDER_REPLICATE)
    return frame


def yuv420_frame(frame: np.ndarray) -> np.ndarray:
    """An even-sized RGB ``uint8`` frame as planar YUV 4:2:0 (``yuv420p``) bytes, chroma placed as FFmpeg does."""
    height, width = frame.shape[:2]
    yuv = cv2.cvtColor(frame, cv2.COLOR_RGB2YUV_I420)
    for plane in yuv[height:].reshape(2, height // 2, width // 2):
        cv2.filter2D(plane, -1, _CHROMA_SHIFT, dst=plane, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
    return yuv


def _enlarge_pipe(pipe) -> None:
    try:
        import fcntl

        fcntl.fcntl(pipe.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), _PIPE_BYTES)
    except (ImportError, OSError):
        pass  # not Linux, or a lower limit: ffmpeg reads in smaller pieces


def _failure(path: Path, stderr, returncode) -> VideoError:
    stderr.seek(0)
    lines = [line.strip() for line in stderr.read().decode(errors="replace").splitlines() if line.strip()]
    said = lines[-1] if lines else f"it exited with status {returncode}"
    return VideoError(f"ffmpeg could not write '{path}': {said}")


def _start(ffmpeg: str, tmp: Path, frame_size, fps: float, encoder: str, stderr) -> subprocess.Popen:
    width, height = (int(n) + int(n) % 2 for n in frame_size)
    proc = subprocess.Popen(ffmpeg_command(ffmpeg, tmp, width=width, height=height, fps=fps, encoder=encoder),
                            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=stderr)
    _enlarge_pipe(proc.stdin)
    return proc


def write_video_ffmpeg(path, frames, *, fps: float, encoder: str = "h264", ffmpeg: str | None = None,
                       prefetch: int = 0, frame_size: tuple[int, int] | None = None) -> Path:
    """Write RGB ``uint8`` frames to `path` with an ``ffmpeg`` process (module docstring).

    Written atomically (`fishtrack.io.tables.atomic_path`): under a temporary name
    beside `path`, renamed when ffmpeg has finished; on an error or an interrupt, ffmpeg
    is stopped and nothing is left at `path`.

    Parameters
    ----------
    path : str or Path
        Its ending chooses the container (.mp4, .avi, ...).
    frames : iterable of ndarray of shape (H, W, 3), uint8
    fps : float
    encoder : {'h264', 'mpeg4'}
    ffmpeg : str, optional
        The ffmpeg to run (default `find_ffmpeg`).
    prefetch : int
        With ``prefetch > 0``, `frames` is run in a thread of its own, up to `prefetch`
        frames ahead (as in `write_video`).
    frame_size : (width, height), optional
        The frames' size, when known before the first frame: ffmpeg then starts (loading
        its libraries: 0.1-0.3 s) while the first frames are decoded.
    """
    path = Path(path)
    ffmpeg = ffmpeg or find_ffmpeg()
    if ffmpeg is None:
        raise VideoError(f"cannot write '{path}': ffmpeg was not found (install it, or set {FFMPEG_ENV})")
    source = prefetched(frames, prefetch) if prefetch > 0 else iter(frames)
    start = functools.partial(_start, ffmpeg, fps=fps, encoder=encoder)
    try:
        with tempfile.TemporaryFile() as stderr, atomic_path(path, suffix=f".partial{path.suffix}") as tmp:
            _encode(path, tmp, source, start, stderr, frame_size)
    finally:
        if hasattr(source, "close"):
            source.close()  # stops a prefetching thread
    return path


def _encode(path: Path, tmp: Path, source, start, stderr, frame_size) -> None:
    """Pipe the frames of `source` to an ffmpeg writing `tmp`; return when it has written it."""
    proc, n_written = None, 0
    try:
        if frame_size is not None:
            proc = start(tmp, frame_size, stderr=stderr)
        for frame in source:
            if proc is None:
                proc = start(tmp, frame.shape[1::-1], stderr=stderr)
            elif n_written == 0 and frame_size is not None and tuple(frame_size) != frame.shape[1::-1]:
                raise VideoError(f"cannot write '{path}': its frames are {frame.shape[1]}x{frame.shape[0]}, "
                                 f"but {frame_size[0]}x{frame_size[1]} was given")
            frame = _even(np.ascontiguousarray(frame, dtype=np.uint8))
            n_written += 1
            try:
                proc.stdin.write(yuv420_frame(frame).data)
            except (BrokenPipeError, ValueError):  # ffmpeg stopped reading
                raise _failure(path, stderr, proc.wait()) from None
        if n_written == 0:
            raise VideoError(f"no frames to write to '{path}'")
        try:
            proc.stdin.close()
        except BrokenPipeError:
            pass
        if proc.wait() != 0 or tmp.stat().st_size == 0:  # (the temporary file exists from the start)
            raise _failure(path, stderr, proc.returncode)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
