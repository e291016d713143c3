"""Video files and numbered image sequences: the only module that opens media.

Frame accuracy
--------------
Frame ``k`` is always the ``k``-th decoded frame (0-based). Frames are decoded in order
from the start of the stream; nothing here ever seeks by timestamp or by the
container's frame property, which drift on variable-rate or badly indexed files (the
known failure of DLTdv and MATLAB's ``VideoReader``). The container's frame count is
only an estimate: the end of the stream is found by decoding.

Frames come out as ``uint8`` (or ``uint16`` for 16-bit image sequences) arrays of
shape ``(height, width, 3)`` in RGB order, or ``(height, width)`` for single-channel
image sequences.

Coordinates: x to the right, y down, (0, 0) at the centre of the top-left pixel.
"""
from __future__ import annotations

import glob
import os
import re
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from fishtrack.errors import UsageError, VideoError

IMAGE_EXTENSIONS = (".tif", ".tiff", ".png", ".jpg", ".jpeg", ".bmp")

# MATLAB rgb2gray: the luminance row of the inverse NTSC (YIQ) matrix, as rgb2gray.m
# computes it, so LoG edges match MATLAB's pixel for pixel.
RGB2GRAY_WEIGHTS = (0.298936021293775, 0.587043074451121, 0.114020904255103)


@dataclass(frozen=True)
class VideoInfo:
    """What a video or image sequence holds.

    Attributes
    ----------
    path : str
        The file, folder or glob that was opened.
    n_frames : int
        Number of frames: decoded (exact) when ``n_frames_exact``, else the container's
        estimate.
    fps : float
        Frame rate in frames per second: the ``fps`` override when given, else the
        container's rate (NaN for image sequences without ``fps``).
    width, height : int
        Frame size in pixels.
    codec : str
        FourCC of the video stream, or the image format (e.g. ``'png'``).
    duration_s : float
        ``n_frames / fps``.
    is_color : bool
        Whether the first frame has distinct colour channels.
    container_n_frames : int
        The frame count the container claims (-1 when it has none).
    container_fps : float
        The frame rate the container claims (NaN when it has none).
    n_frames_exact : bool
        Whether ``n_frames`` was established by decoding.
    kind : {'video', 'images'}
    """

    path: str
    n_frames: int
    fps: float
    width: int
    height: int
    codec: str
    duration_s: float
    is_color: bool
    container_n_frames: int
    container_fps: float
    n_frames_exact: bool
    kind: str

    def to_dict(self) -> dict:
        return asdict(self)


def rgb_to_gray(frame: np.ndarray) -> np.ndarray:
    """Grayscale with MATLAB ``rgb2gray`` weights, in the input's integer type.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) RGB, or (H, W) already gray

    Returns
    -------
    ndarray of shape (H, W), same dtype as `frame` (rounded, as MATLAB does for
    integer images); float input stays float.
    """
    if frame.ndim == 2:
        return frame
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise ValueError(f"Expected a frame of shape (H, W, 3), but got {frame.shape}")
    rgb = frame[..., :3].astype(np.float64)
    gray = rgb @ np.asarray(RGB2GRAY_WEIGHTS)
    if np.issubdtype(frame.dtype, np.integer):
        info = np.iinfo(frame.dtype)
        return np.clip(np.round(gray), info.min, info.max).astype(frame.dtype)
    return gray.astype(frame.dtype)


def select_frames(n_frames: int, *, start: int = 0, end: int | None = None, step: int = 1,
                  source: str = "video") -> range:
    """The 0-based frame indices of ``--start/--end/--step`` (end inclusive).

    ``--end`` past the last frame is clamped with a warning, as the 2007 script did;
    ``--start`` past the last frame and ``--step`` < 1 are errors.
    """
    if step is None:
        step = 1
    if int(step) != step or step < 1:
        raise UsageError(f"--step must be a whole number >= 1, but got {step}")
    if start is None:
        start = 0
    if int(start) != start or start < 0:
        raise UsageError(f"--start must be a frame index >= 0, but got {start}")
    if n_frames <= 0:
        raise VideoError(f"'{source}' contains no frames")
    if start > n_frames - 1:
        raise UsageError(
            f"--start {start} is past the last frame of '{source}' (it has {n_frames} frames, 0 to {n_frames - 1})"
        )
    last = n_frames - 1
    if end is None:
        end = last
    if int(end) != end:
        raise UsageError(f"--end must be a whole frame index, but got {end}")
    if end < start:
        raise UsageError(f"--end {end} is before --start {start}")
    if end > last:
        warnings.warn(
            f"--end {end} is past the last frame of '{source}' ({last}); using frames up to {last}"
        )
        end = last
    return range(int(start), int(end) + 1, int(step))


def _numeric_key(path: str):
    """Sort 'img2.png' before 'img10.png': by the last run of digits in the name."""
    name = os.path.basename(path)
    digits = re.findall(r"\d+", name)
    return (int(digits[-1]) if digits else -1, name)


def _list_images(source: str) -> list[str] | None:
    """The numbered frames of a folder or glob, or None when `source` is not one."""
    if os.path.isdir(source):
        files = [os.path.join(source, f) for f in os.listdir(source)
                 if f.lower().endswith(IMAGE_EXTENSIONS)]
        if not files:
            raise VideoError(
                f"'{source}' is a directory with no image frames; expected numbered "
                f"{'/'.join(e.lstrip('.') for e in IMAGE_EXTENSIONS)} files"
            )
        return sorted(files, key=_numeric_key)
    if any(ch in source for ch in "*?["):
        files = [f for f in glob.glob(source) if f.lower().endswith(IMAGE_EXTENSIONS)]
        if not files:
            raise VideoError(f"the pattern '{source}' matches no image frames")
        return sorted(files, key=_numeric_key)
    return None


def _check_fps(fps) -> float | None:
    if fps is None:
        return None
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"--fps must be a positive number, but got {fps}")
    return fps


class Video:
    """A video file or image sequence, read frame-accurately by 0-based index.

    Use as a context manager, or call `close`. Decoding streams: memory holds one frame
    (plus OpenCV's decoder state), whatever the clip's length.

    Parameters
    ----------
    source : str or Path
        A video file (anything OpenCV/FFmpeg decodes; AVI first of all), a folder of
        numbered images, or a glob such as ``'run1/img_*.tif'``.
    fps : float, optional
        Overrides the container's frame rate (required to get times from an image
        sequence).
    """

    def __init__(self, source, *, fps: float | None = None):
        self.source = str(source)
        self._fps_override = _check_fps(fps)
        self._images = _list_images(self.source)
        self._cap = None
        self._pos = 0  # index of the next frame the capture will decode
        self._exact_n_frames: int | None = None
        if self._images is not None:
            self._init_images()
        else:
            self._init_video()

    # -- opening -----------------------------------------------------------------
    def _init_images(self):
        first = self._read_image(0)
        self._first_shape = first.shape
        self._exact_n_frames = len(self._images)
        self._container_n_frames = len(self._images)
        self._container_fps = float("nan")
        self._codec = Path(self._images[0]).suffix.lstrip(".").lower()
        self._is_color = _is_color(first)
        self.kind = "images"

    def _init_video(self):
        path = self.source
        if not os.path.exists(path):
            raise VideoError(f"no such file: '{path}'")
        if not os.access(path, os.R_OK):
            raise VideoError(f"cannot read '{path}': permission denied")
        if os.path.getsize(path) == 0:
            raise VideoError(f"'{path}' is empty (0 bytes); expected a video file")
        cap = self._open_capture()
        self._container_n_frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or -1)
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self._container_fps = fps if fps > 0 and np.isfinite(fps) else float("nan")
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC) or 0)
        self._codec = "".join(chr((fourcc >> 8 * i) & 0xFF) for i in range(4)).strip("\x00 ") or "unknown"
        first = self._decode_next()
        if first is None:
            self.close()
            raise VideoError(f"'{path}' contains no decodable frames; expected a video with at least one frame")
        self._first_shape = first.shape
        self._is_color = _is_color(first)
        self._pending = first  # keep the decoded first frame for the first read
        self.kind = "video"

    def _open_capture(self):
        cap = cv2.VideoCapture(self.source, cv2.CAP_FFMPEG)
        if not cap.isOpened():
            raise VideoError(
                f"'{self.source}' is not a video that OpenCV/FFmpeg can decode "
                f"(expected AVI, MP4, MOV, ... or a folder of numbered images)"
            )
        # Decode every frame in order; ask the backend not to convert colour spaces on
        # its own beyond BGR.
        self._cap = cap
        self._pos = 0
        self._pending = None
        return cap

    def _decode_next(self) -> np.ndarray | None:
        ok, frame = self._cap.read()
        if not ok or frame is None:
            return None
        self._pos += 1
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB) if frame.ndim == 3 else frame

    def _read_image(self, index: int) -> np.ndarray:
        path = self._images[index]
        frame = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if frame is None:
            raise VideoError(f"could not read frame {index} of '{self.source}': '{path}' is not a readable image")
        if frame.ndim == 3 and frame.shape[2] == 4:
            frame = frame[..., :3]
        if frame.ndim == 3:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
        if frame.dtype not in (np.uint8, np.uint16):
            raise VideoError(f"frame {index} of '{self.source}' ('{path}') has pixel type {frame.dtype}; expected 8 or 16 bit")
        return frame

    # -- information ---------------------------------------------------------------
    @property
    def fps(self) -> float:
        return self._fps_override if self._fps_override is not None else self._container_fps

    def count_frames(self) -> int:
        """The exact number of frames, found by decoding the whole stream once."""
        if self._exact_n_frames is None:
            cap = cv2.VideoCapture(self.source, cv2.CAP_FFMPEG)
            n = 0
            try:
                while cap.grab():
                    n += 1
            finally:
                cap.release()
            self._exact_n_frames = n
        return self._exact_n_frames

    def info(self, *, exact: bool = True) -> VideoInfo:
        """Describe the source; with ``exact`` the frame count comes from decoding."""
        n = self.count_frames() if exact or self._exact_n_frames is not None else self._container_n_frames
        height, width = self._first_shape[:2]
        fps = self.fps
        return VideoInfo(
            path=self.source, n_frames=int(n), fps=float(fps), width=int(width), height=int(height),
            codec=self._codec, duration_s=float(n / fps) if fps and np.isfinite(fps) else float("nan"),
            is_color=bool(self._is_color), container_n_frames=int(self._container_n_frames),
            container_fps=float(self._container_fps), n_frames_exact=self._exact_n_frames is not None,
            kind=self.kind,
        )

    @property
    def n_frames(self) -> int:
        """Exact frame count (decodes the stream once, then cached)."""
        return self.count_frames()

    @property
    def frame_shape(self) -> tuple:
        return tuple(self._first_shape)

    # -- reading -------------------------------------------------------------------
    def read_frame(self, index: int) -> np.ndarray:
        """Frame `index` (0-based), decoded in order from the stream's start."""
        index = int(index)
        if index < 0:
            raise VideoError(f"frame index {index} out of range for '{self.source}'; expected >= 0")
        if self._images is not None:
            if index >= len(self._images):
                raise VideoError(
                    f"frame index {index} out of range for '{self.source}' (it has {len(self._images)} frames)"
                )
            return self._checked(self._read_image(index), index)
        if self._cap is None or index < self._pos - (1 if self._pending is not None else 0):
            self._open_capture()
        if self._pending is not None:
            if self._pos - 1 == index:
                frame, self._pending = self._pending, None
                return frame
            self._pending = None
        while self._pos < index:
            if not self._cap.grab():
                raise VideoError(self._eof_message(index))
            self._pos += 1
        frame = self._decode_next()
        if frame is None:
            raise VideoError(self._eof_message(index))
        return self._checked(frame, index)

    def _eof_message(self, index: int) -> str:
        claimed = self._container_n_frames
        decoded = self._pos
        if claimed > decoded:
            return (f"could not read frame {index} of '{self.source}': decoding stopped after {decoded} frames "
                    f"(the container reports {claimed}); the file may be truncated")
        return f"frame index {index} out of range for '{self.source}' (it has {decoded} frames)"

    def _checked(self, frame: np.ndarray, index: int) -> np.ndarray:
        if frame.shape != self._first_shape:
            raise VideoError(
                f"frame {index} of '{self.source}' is {frame.shape[1]}x{frame.shape[0]}, but frame 0 is "
                f"{self._first_shape[1]}x{self._first_shape[0]}; expected a constant frame size"
            )
        return frame

    def iter_frames(self, frames=None, *, start: int = 0, end: int | None = None,
                    step: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(frame_idx, frame)`` for the selected frames, in order.

        Give either an increasing sequence of indices `frames`, or ``start/end/step``
        (end inclusive, clamped with a warning past the last frame). Decoding stops with
        a warning at the first undecodable frame (a truncated file yields the frames
        before the damage) or the first frame whose size differs from frame 0.
        """
        if frames is None:
            if self._images is not None:
                frames = select_frames(len(self._images), start=start, end=end, step=step, source=self.source)
            else:
                frames = self._stream_selection(start, end, step)
        frames = list(frames)
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise ValueError("frame indices must be strictly increasing")
        for index in frames:
            try:
                frame = self.read_frame(index)
            except VideoError as exc:
                warnings.warn(f"{exc}; stopped at frame {index}")
                return
            yield index, frame

    def _stream_selection(self, start, end, step) -> range:
        """Resolve start/end/step against the decoded length, clamping as the 2007 script."""
        n = self.count_frames()
        claimed = self._container_n_frames
        if claimed > n:
            warnings.warn(
                f"'{self.source}': decoding stopped after {n} frames, but the container reports {claimed}; "
                f"the file may be truncated (using frames 0 to {n - 1})"
            )
        return select_frames(n, start=start, end=end, step=step, source=self.source)

    def close(self):
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


def _is_color(frame: np.ndarray) -> bool:
    if frame.ndim == 2:
        return False
    sample = frame[::4, ::4].astype(np.int16)
    return bool(np.abs(sample[..., 0] - sample[..., 1]).max() > 2 or np.abs(sample[..., 1] - sample[..., 2]).max() > 2)


def open_video(source, *, fps: float | None = None) -> Video:
    """Open a video file, a folder of numbered images or a glob (see `Video`)."""
    return Video(source, fps=fps)


def read_video_info(source, *, fps: float | None = None, exact: bool = True) -> VideoInfo:
    """`VideoInfo` of a source; ``exact`` counts the frames by decoding."""
    with open_video(source, fps=fps) as video:
        return video.info(exact=exact)


#: FourCCs `write_video` knows, by name.
CODECS = {
    "mjpg": "MJPG",  # Motion JPEG: the common lab AVI
    "ffv1": "FFV1",  # lossless
    "png": "png ",  # lossless, PNG per frame
    "raw": "RGBA",  # uncompressed 8-bit RGBA
    "mp4v": "mp4v",  # MPEG-4 part 2 (for .mp4)
    "xvid": "XVID",
}


def write_image(path, image: np.ndarray) -> Path:
    """Write one image (PNG, TIFF, JPEG by the suffix) atomically.

    Parameters
    ----------
    path : str or Path
    image : ndarray of shape (H, W) gray, or (H, W, 3) RGB; uint8 or uint16 (PNG, TIFF)
    """
    from fishtrack.io.tables import write_bytes

    path = Path(path)
    image = np.asarray(image)
    if image.dtype == np.bool_:
        image = image.astype(np.uint8) * 255
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
    suffix = path.suffix.lower() or ".png"
    try:
        ok, buf = cv2.imencode(suffix, np.ascontiguousarray(image))
    except cv2.error:
        ok = False
    if not ok:
        raise UsageError(f"cannot encode an image as '{path}': expected a .png, .tif or .jpg name")
    return write_bytes(buf.tobytes(), path)


def write_video(path, frames, *, fps: float, codec: str = "mjpg", is_color: bool = True) -> Path:
    """Write frames (RGB uint8, or gray when ``is_color=False``) to a video file.

    The file is written beside the target under a temporary name and renamed when
    complete, so an interrupted write never leaves a partial video.

    Parameters
    ----------
    path : str or Path
    frames : iterable of ndarray of shape (H, W, 3) or (H, W)
    fps : float
    codec : {'mjpg', 'ffv1', 'png', 'raw', 'mp4v', 'xvid'}
    """
    path = Path(path)
    key = codec.lower()
    if key not in CODECS:
        raise UsageError(f"Invalid codec '{codec}'. Must be one of: {', '.join(CODECS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = None
    n = 0
    try:
        for frame in frames:
            if writer is None:
                height, width = frame.shape[:2]
                writer = cv2.VideoWriter(str(tmp), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*CODECS[key]),
                                         float(fps), (int(width), int(height)), bool(is_color))
                if not writer.isOpened():
                    raise VideoError(f"cannot write '{path}' with codec '{codec}': OpenCV/FFmpeg refused it")
            if is_color:
                frame = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR)
            writer.write(np.ascontiguousarray(frame))
            n += 1
        if writer is None:
            raise VideoError(f"no frames to write to '{path}'")
        writer.release()
        writer = None
        os.replace(tmp, path)
    finally:
        if writer is not None:
            writer.release()
        if tmp.exists():
            tmp.unlink()
    return path
