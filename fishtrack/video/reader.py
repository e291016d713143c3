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

Grey footage
------------
``grey=True`` gives every frame as one ``(height, width)`` channel, for footage whose
content is grey (R = G = B up to compression noise), as most lab cameras record. An
MJPG video's frames are then decoded from each JPEG's luma alone (the demuxer's packets,
decoded by libjpeg without the chroma planes and the colour conversion: about 2.5x
faster than a colour decode, and a skipped frame costs no decode); a packet libjpeg
cannot parse ends the stream there, as a frame the decoder rejects does. Other sources
give the green channel of their colour decode. Frame indices are the same in both modes.

Coordinates: x to the right, y down, (0, 0) at the centre of the top-left pixel.

Interlaced video
----------------
``field='top'`` keeps rows 0, 2, 4, ... of every frame and ``field='bottom'`` rows 1, 3,
5, ...: one field per frame, half the height, the same frame rate and frame indices.
Field row ``j`` is frame row ``2*j`` (top) or ``2*j + 1`` (bottom), so a field pixel is
twice as tall as a frame pixel (multiply the source pixel aspect, width / height, by
1/2 when calibrating). Use it for interlaced DV, where the two fields of a frame were
exposed 1/(2 fps) apart and a moving fish is combed in the full frame.

Damaged input
-------------
Decoding stops at the first frame the decoder rejects or at the end of the data; a
file cut short (or damaged mid-stream) yields the frames before the damage, with a
warning naming the frame where decoding stopped and the count the container claimed.
A file with no decodable frame, an empty file, a non-video and a directory without
images are `VideoError` s with one-line messages.

FFmpeg conceals damage inside a JPEG frame and decodes it without an error, so an MJPG
AVI's frames are checked as they are read: the frame's JPEG is taken from the file
(`fishtrack.video.jpeg_check`, chunk ``k`` of the ``movi`` list is decoded frame ``k``)
and its marker structure and Huffman code stream are walked. A damaged frame is still
yielded (frame indices never shift) and recorded in `Video.damaged_frames` (index ->
why); the tracker gives it NaN points. Other compressed codecs are checked through PyAV
(`fishtrack.video.av_check`, FFmpeg's own damage signals), when it is installed.
"""
from __future__ import annotations

import contextlib
import glob
import math
import os
import re
import sys
import warnings
from collections import Counter
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from fishtrack.errors import OptionError, OutputError, UsageError, VideoError
from fishtrack.video.avi import avi_frame_chunks, avi_index_chunks, avi_video_chunks
from fishtrack.video.sampling import spread_indices

# fishtrack reports decoding problems itself, one line each; OpenCV's own ERROR lines
# ("Could not find decoder ...") would break that on stderr.
try:
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
except AttributeError:  # pragma: no cover - older OpenCV builds
    pass

IMAGE_EXTENSIONS = (".tif", ".tiff", ".png", ".jpg", ".jpeg", ".bmp")

# MATLAB rgb2gray: the luminance row of the inverse NTSC (YIQ) matrix, as rgb2gray.m
# computes it, so LoG edges match MATLAB's pixel for pixel.
RGB2GRAY_WEIGHTS = (0.298936021293775, 0.587043074451121, 0.114020904255103)

FIELDS = ("top", "bottom")


class _EndOfStream(VideoError):
    """Decoding stopped before the requested frame (end of data or damage)."""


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
    field : {None, 'top', 'bottom'}
        The interlaced field read (``height`` is then the field's height).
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
    field: str | None = None

    def to_dict(self) -> dict:
        """All fields as a plain dict (field name -> value)."""
        return asdict(self)


def _to_rgb(frame: np.ndarray) -> np.ndarray:
    """A frame as OpenCV decodes it (BGR, or one channel) in RGB order."""
    return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB) if frame.ndim == 3 else frame


def rgb_to_gray(frame: np.ndarray) -> np.ndarray:
    """Grayscale with MATLAB ``rgb2gray`` weights, in the input's integer type.

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) RGB, or (H, W) already gray

    Returns
    -------
    ndarray of shape (H, W), same dtype as `frame` (rounded half away from zero, as
    MATLAB converts to integer types); float input stays float.
    """
    if frame.ndim == 2:
        return frame
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise ValueError(f"Expected a frame of shape (H, W, 3), but got {frame.shape}")
    # float64 weighted sum; no uint8 colour lies within 4.5e-6 of a .5 tie (checked on all
    # 2**24), so the rounding below is the exactly rounded value
    w_r, w_g, w_b = RGB2GRAY_WEIGHTS
    gray = frame[..., 0] * w_r
    gray += frame[..., 1] * w_g
    gray += frame[..., 2] * w_b
    if np.issubdtype(frame.dtype, np.integer):
        info = np.iinfo(frame.dtype)
        gray += 0.5
        np.floor(gray, out=gray)
        return np.clip(gray, info.min, info.max, out=gray).astype(frame.dtype)
    return gray.astype(frame.dtype)


def select_frames(n_frames: int, *, start: int = 0, end: int | None = None, step: int = 1,
                  source: str = "video") -> range:
    """The 0-based frame indices from `start` to `end` (inclusive) every `step` frames.

    An `end` past the last frame is clamped with a warning, as the 2007 script did; a
    `start` past the last frame and a `step` < 1 are errors (`OptionError`).
    """
    if step is None:
        step = 1
    if int(step) != step or step < 1:
        raise OptionError(f"{{step}} must be a whole number >= 1, but got {step}", "step")
    if start is None:
        start = 0
    if int(start) != start or start < 0:
        raise OptionError(f"{{start}} must be a frame index >= 0, but got {start}", "start")
    if n_frames <= 0:
        raise VideoError(f"'{source}' contains no frames")
    if start > n_frames - 1:
        raise OptionError(
            f"{{start}} {start} is past the last frame of '{source}' (it has {n_frames} frames, 0 to {n_frames - 1})",
            "start",
        )
    last = n_frames - 1
    if end is None:
        end = last
    if int(end) != end:
        raise OptionError(f"{{end}} must be a whole frame index, but got {end}", "end")
    if end < start:
        raise OptionError(f"{{end}} {end} is before {{start}} {start}", "end", "start")
    if end > last:
        warnings.warn(
            f"the end frame {end} is past the last frame of '{source}' ({last}); using frames up to {last}"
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
    if os.path.isfile(source):  # a file named 'run[1].avi' is a file, not a pattern
        return None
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
        raise OptionError(f"{{fps}} must be a positive number, but got {fps}", "fps")
    return fps


# FourCCs (as `Video` reports them) whose every frame decodes on its own: seeking to a
# frame costs one decode
_INTRA_ONLY_CODECS = frozenset({"MJPG", "RAW", "PNG", "MPNG", "FFV1", "HFYU", "FFVH", "Y800", "GREY", "DIB",
                                "RGBA", "I420", "YV12", "UYVY", "YUY2", "MJLS", "LJPG", "AVRP", "DVSD", "DV25"})


# codecs without entropy coding: nothing for a decoder to find damaged
_UNCOMPRESSED_CODECS = frozenset({"RAW", "DIB", "RGBA", "I420", "YV12", "UYVY", "YUY2", "Y800", "GREY"})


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
    field : {None, 'top', 'bottom'}, optional
        Read one field of interlaced video: rows 0, 2, 4, ... ('top') or 1, 3, 5, ...
        ('bottom'), half the height (module docstring).
    grey : bool
        Frames as one grey channel ``(H, W)`` (module docstring, "Grey footage"); for
        grey content only: a colour video's hue is lost.
    check_frames : bool
        Check each MJPG frame's compressed data (`fishtrack.video.jpeg_check`; default),
        and other compressed codecs' frames through PyAV (`fishtrack.video.av_check`).
        False: damaged frames decode as FFmpeg conceals them, unflagged (faster, for
        small frames whose check costs a fair part of tracking them).
    """

    def __init__(self, source, *, fps: float | None = None, field: str | None = None, grey: bool = False,
                 check_frames: bool = True):
        self.source = str(source)
        self.grey = bool(grey)
        self.check_frames = bool(check_frames)
        self._jpeg_luma = False  # grey MJPG: packets decoded by libjpeg, luma only (set once opened)
        self._fps_override = _check_fps(fps)
        if field is not None and field not in FIELDS:
            raise OptionError(f"Invalid {{field}} '{field}'. Must be one of: {', '.join(FIELDS)} (or none)", "field")
        self.field = field
        self._images = _list_images(self.source)
        self._cap = None
        self._pos = 0  # index of the next frame the capture will decode
        self._t0_ms = None  # timestamp of frame 0 (see _check_timestamp)
        self._timestamp_warned = False
        self._exact_n_frames: int | None = None
        self._cut_short = False  # an AVI shorter than its RIFF header says (see _avi_cut_short)
        #: frames whose compressed data is damaged (MJPG AVI), index -> why; see "Damaged input"
        self.damaged_frames: dict[int, str] = {}
        self._check_jpeg = False  # MJPG AVI: each decoded frame's JPEG is checked (_check_frame)
        self._chunks = None  # (offset, size) of each frame's JPEG in the file, read when first needed
        self._chunk_file = None
        # MJPG AVI: frame k is chunk k of the file, decoded by libjpeg (`_first_by_chunk`)
        self._by_chunk = False
        self._walked: np.ndarray | None = None  # the movi walk of `_first_by_chunk`, empty chunks too
        self._first_dropped: tuple[int, int] | None = None  # (frame, its chunk position) after a dropped one
        # MJPG read by chunk: a frame whose quantisation or Huffman tables alone changed
        self._tables = (_TableWatch("quantisation"), _TableWatch("Huffman"))
        self._tables_cache: dict[int, tuple[bytes, bytes]] = {}
        self._scan_cache: dict[int, tuple] = {}  # index -> jpeg_scan's (problem, DC map)
        self._av = None  # other compressed codecs: FFmpeg's damage signals through PyAV (`_av_damage`)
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
        self._cut_short = _avi_cut_short(path)
        # how many video frames lie wholly inside a cut-short AVI (None: unknown)
        chunks = avi_frame_chunks(path) if self._cut_short else None
        self._complete_frames = len(chunks) if chunks is not None else None
        cap = self._open_capture()
        claimed = float(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0.0)
        # FFmpeg returns 0 or garbage (even negative) when the container has no count
        self._container_n_frames = int(claimed) if np.isfinite(claimed) and 0 < claimed < 2**31 else -1
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self._container_fps = fps if fps > 0 and np.isfinite(fps) else float("nan")
        self._check_avi_header()
        if self._fps_override is None and np.isfinite(self._container_fps) and not 1 <= self._container_fps <= 1e4:
            warnings.warn(f"'{path}': its container reports {self._container_fps:g} frames/s, outside 1 to 10000; "
                          f"the header may be damaged; give the frame rate (fps)")
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC) or 0)
        # FourCC 0 is an uncompressed (BI_RGB) AVI
        self._codec = ("".join(chr((fourcc >> 8 * i) & 0xFF) for i in range(4)).strip("\x00 ")
                       if fourcc else "raw")
        self._check_jpeg = self.check_frames and self._codec.upper() == "MJPG"
        self._av = self._av_damage() if self.check_frames and not self._check_jpeg else None
        first = self._first_by_chunk() if self._check_jpeg else None
        if first is not None:  # read by chunk: nothing decoded ahead to keep
            self._first_shape = first.shape
            self._is_color = _is_color(first)
            self._pending = None
            self.kind = "video"
            return
        if self._cap is None:  # released while the chunk tables were read
            self._open_capture()
        if self.grey and self._codec.upper() == "MJPG":
            first = self._first_jpeg_luma(self._cap)
        else:
            first = self._decode_next()
        if first is None:
            self.close()
            claim = (f" (the container reports {self._container_n_frames} frames; the file may be truncated)"
                     if self._container_n_frames > 0 else "")
            raise VideoError(f"'{path}' contains no decodable frames{claim}; expected a video with at least one frame")
        self._first_shape = first.shape
        self._is_color = _is_color(first)
        self._pending = first  # keep the decoded first frame for the first read
        self.kind = "video"

    def _av_damage(self):
        """FFmpeg's damage signals through PyAV for a compressed codec other than MJPG
        (`fishtrack.video.av_check`); without PyAV, one warning that frames go unchecked."""
        if self._codec.upper() in _UNCOMPRESSED_CODECS:
            return None
        from fishtrack.video import av_check

        if av_check.have_pyav():
            return av_check.AvDamage(self.source)
        warnings.warn(f"'{self.source}': its {self._codec} frames are not checked for damage (only MJPG "
                      f"frames are, without PyAV); install fishtrack[av] to flag the frames FFmpeg finds damaged")
        return None

    def _first_by_chunk(self) -> np.ndarray | None:
        """Frame 0 of an MJPG AVI read by chunk: frame k is then always chunk k of the file.

        FFmpeg's decoder drops a packet it cannot decode and hands on the next one, so that
        every later frame would be its successor's picture under its own number, silently.
        Reading each frame's JPEG from the file's own chunk table (its ``idx1`` index,
        `avi_index_chunks`, else the ``movi`` list, `avi_video_chunks`) and
        decoding it with libjpeg keeps every frame at its place: one that does not decode is
        damaged (`damaged_frames`), the next is still the next. Only when libjpeg decodes
        frame 0 to the container's frame size (not an MJPG without Huffman tables, or with two
        fields in one packet: those go through FFmpeg's decoder); None otherwise. (The first
        of the first ten frames that libjpeg decodes sets the frame size.) The capture is
        released first: its demuxer's index (24 B a packet) and the chunk tables (16 B a
        frame each) are never held at once; a caller that needs it again opens it anew.
        """
        size = (int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)))
        self._release_capture()
        # the index first: a damaged chunk header does not shift the frames after it
        indexed, walked = avi_index_chunks(self.source), avi_video_chunks(self.source)
        self._walked = walked  # `_chunk_table` needs no second walk
        if not (self.grey or (indexed is not None and walked is not None and not np.array_equal(indexed, walked))):
            return None  # colour: FFmpeg decodes until a frame is damaged (`_switch_to_chunks`)
        all_chunks = indexed if indexed is not None else walked
        self._walked = indexed = walked = None  # read by chunk: `_read_by_chunk`'s table is the one kept
        if all_chunks is None or not (all_chunks[:, 1] > 0).any():
            return None
        chunks = _non_empty(all_chunks)
        self._chunks, self._chunk_file = chunks, open(self.source, "rb")
        # the frame size from the first frame libjpeg decodes (frame 0 itself may be damaged)
        first = next((f for f in (self._imdecode(self._chunk_bytes(k), quiet=True) for k in range(min(10, len(chunks))))
                      if f is not None), None)
        if first is None or first.shape[:2] != size:
            self._chunks = None
            self._chunk_file.close()
            self._chunk_file = None
            return None
        self._jpeg_luma = self.grey  # "grey, JPEG luma"
        self._read_by_chunk(all_chunks, chunks)
        return first

    def _read_by_chunk(self, all_chunks, chunks=None) -> None:
        """From now on, frame k is the k-th non-empty chunk of `all_chunks` (`chunks`, when
        already picked out), decoded by libjpeg."""
        self._chunks = chunks if chunks is not None else _non_empty(all_chunks)
        self._walked = None  # `_chunks` is the table from here on (16 B a frame held once)
        if self._chunk_file is None:
            self._chunk_file = open(self.source, "rb")
        self._by_chunk = True
        self._prime_table_watch()
        self._exact_n_frames = len(self._chunks)
        # an empty chunk is a frame the capture dropped: the frames after it are late
        # (1 B a frame of masks: positions of the non-empty chunks would take 8)
        dropped, self._first_dropped = all_chunks[:, 1] == 0, None
        if dropped.any():
            first = int(np.argmax(dropped))
            kept_after = ~dropped[first:]
            if kept_after.any():
                self._first_dropped = (first, first + int(np.argmax(kept_after)))
        self._release_capture()

    def _release_capture(self) -> None:
        """Close the FFmpeg capture (reading opens it again from frame 0 when needed)."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None
            self._pending = None

    def _chunk_table(self) -> np.ndarray:
        """The file's non-empty video chunks (the walk of `_check_frame`), read once; empty if none."""
        if self._chunks is None and self._check_jpeg:
            walked = self._walked if self._walked is not None else avi_video_chunks(self.source)
            chunks = None if walked is None else _non_empty(walked)  # avi_frame_chunks
            self._chunks = chunks if chunks is not None else np.zeros((0, 2), np.int64)
            self._walked = None
            if len(self._chunks):
                self._chunk_file = open(self.source, "rb")
                self._prime_table_watch()
        return self._chunks if self._chunks is not None else np.zeros((0, 2), np.int64)

    def _switch_to_chunks(self) -> bool:
        """A colour MJPG whose frame FFmpeg found damaged, or that FFmpeg stopped decoding:
        read by chunk from here on (FFmpeg would drop the frames it cannot decode, and every
        later frame would come one early). False when the file has no chunk table."""
        if not self._check_jpeg or self._by_chunk:
            return False
        all_chunks = avi_index_chunks(self.source)
        if all_chunks is None:
            all_chunks = avi_video_chunks(self.source)
        if all_chunks is None or not (all_chunks[:, 1] > 0).any():
            return False
        self._read_by_chunk(all_chunks)
        return True

    def _frame_problem(self, index: int, raw: bytes | None = None) -> str | None:
        """Why frame `index`'s JPEG is damaged (`raw`: its bytes, if already read), or None."""
        return self._scan(index, raw)[0] or self._tables_problem(index) or self._dc_problem(index)

    def _scan(self, index: int, raw: bytes | None = None) -> tuple:
        """`jpeg_scan` of frame `index`'s chunk, cached: each frame is walked once, though its
        neighbours' checks read it too."""
        cached = self._scan_cache.get(index)
        if cached is None:
            from fishtrack.video.jpeg_check import jpeg_scan  # numba: only when needed

            cached = jpeg_scan(raw if raw is not None else self._chunk_bytes(index))
            if len(self._scan_cache) > 8:  # reading in order needs the last few only
                self._scan_cache.pop(next(iter(self._scan_cache)))
            self._scan_cache[index] = cached
        return cached

    def _dc_problem(self, index: int) -> str | None:
        """Why frame `index`'s DC coefficients are shifted against its neighbours'
        (`jpeg_check.dc_step_problem`), or None; a damaged neighbour is passed over."""
        from fishtrack.video.jpeg_check import dc_step_problem

        dc_map = self._scan(index)[1]
        if dc_map is None:
            return None
        before, after = (self._intact_neighbours(index, step) for step in (-1, 1))
        # one on each side, or (at a clip's end, or beside damage) two on one side
        pair = (before[:1] + after[:1]) if before and after else (before or after)
        return dc_step_problem(pair[0], dc_map, pair[1]) if len(pair) == 2 else None

    def _intact_neighbours(self, index: int, step: int) -> list:
        """The DC maps of the two nearest frames within 4 `step`s of `index` that are intact
        and have the same quantisation tables (the DC maps' units), nearest first."""
        quantisation = self._header_tables(index)[0]
        maps = []
        for k in range(index + step, index + 5 * step, step):
            if 0 <= k < len(self._chunks) and len(maps) < 2:
                problem, dc_map = self._scan(k)
                if problem is None and dc_map is not None and self._header_tables(k)[0] == quantisation:
                    maps.append(dc_map)
        return maps

    def _tables_problem(self, index: int) -> str | None:
        """Why frame `index`'s tables alone are damaged (`_TableWatch`), or None."""
        # the first and last frames have one neighbour (and an encoder may give its first frame tables of its own)
        if not any(w.constant is not None for w in self._tables) or not 0 < index < len(self._chunks) - 1:
            return None
        before, tables, after = (self._header_tables(k) for k in (index - 1, index, index + 1))
        problems = [w.check(t, b, a) for w, t, b, a in zip(self._tables, tables, before, after)]
        return next((p for p in problems if p), None)

    def _prime_table_watch(self):
        """Whether the clip keeps its JPEG tables, from 50 frames spread over it."""
        sampled = [self._header_tables(k) for k in spread_indices(len(self._chunks), 50)]
        for kind, watch in enumerate(self._tables):
            watch.prime([t[kind] for t in sampled])

    def _header_tables(self, index: int) -> tuple[bytes, bytes]:
        """(quantisation, Huffman) table segments of frame `index`'s JPEG (its first 4 KB; empty out of range)."""
        from fishtrack.video.jpeg_check import jpeg_tables

        if not 0 <= index < len(self._chunks):
            return b"", b""
        cached = self._tables_cache.get(index)
        if cached is None:
            offset, size = (int(v) for v in self._chunks[index])
            self._chunk_file.seek(offset)
            cached = jpeg_tables(self._chunk_file.read(min(size, 4096)))
            if len(self._tables_cache) > 8:  # reading in order needs the last few only
                self._tables_cache.pop(next(iter(self._tables_cache)))
            self._tables_cache[index] = cached
        return cached

    def _chunk_bytes(self, index: int) -> bytes:
        offset, size = (int(v) for v in self._chunks[index])
        self._chunk_file.seek(offset)
        return self._chunk_file.read(size)

    def _imdecode(self, raw: bytes, quiet: bool = False) -> np.ndarray | None:
        """A JPEG decoded by libjpeg as this video's frames are (RGB, or grey luma); None if it
        does not decode. `quiet`: libjpeg's own complaints about corrupt data are kept off stderr."""
        flags = (cv2.IMREAD_GRAYSCALE if self.grey else cv2.IMREAD_COLOR) | cv2.IMREAD_IGNORE_ORIENTATION
        with _native_stderr_silenced() if quiet else contextlib.nullcontext():
            image = cv2.imdecode(np.frombuffer(raw, np.uint8), flags) if raw else None
        if image is None:
            return None
        return image if image.ndim == 2 else _to_rgb(image)

    def _read_chunk(self, index: int) -> np.ndarray:
        """Frame `index` of an MJPG AVI read by chunk (see `_first_by_chunk`)."""
        if index >= len(self._chunks):
            raise _EndOfStream(self._eof_message(index))
        raw = self._chunk_bytes(index)
        problem = self._frame_problem(index, raw)
        frame = self._imdecode(raw, quiet=problem is not None)
        self._warn_dropped(index)
        if frame is None or (problem and frame.shape != self._first_shape):
            problem = problem or "libjpeg cannot decode it"
            frame = np.zeros(self._first_shape, np.uint8)  # a placeholder; the frame is damaged
        if problem:
            self.damaged_frames[index] = problem
        return self._checked(frame, index)

    def _warn_dropped(self, index: int) -> None:
        """Warn once, from the first frame after a dropped (empty) chunk, that the frames come late."""
        if self._first_dropped is None or index < self._first_dropped[0] or self._timestamp_warned \
                or not math.isfinite(self._container_fps):
            return
        self._timestamp_warned = True
        k, position = self._first_dropped
        period_ms = 1000.0 / self._container_fps
        warnings.warn(
            f"'{self.source}': decoded frame {k} is stamped {position * period_ms:.1f} ms, but at "
            f"{self._container_fps:g} frames/s it should be {k * period_ms:.1f} ms; the file skips "
            f"(dropped) frames or has a variable rate, so time_s = frame / fps drifts from the "
            f"capture time from about frame {k} on"
        )

    def _first_jpeg_luma(self, cap):
        """Frame 0 of a grey MJPG from its JPEG's luma; if libjpeg cannot decode it to the
        container's frame size (Huffman tables left out, two fields in one packet, ...),
        the whole file is read through FFmpeg's decoder instead."""
        size = (int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)))
        self._jpeg_luma = bool(cap.set(cv2.CAP_PROP_FORMAT, -1))
        first = self._decode_next() if self._jpeg_luma else None
        if first is None or first.shape != size:
            self._jpeg_luma = False
            self._open_capture()
            first = self._decode_next()
        return first

    @property
    def jpeg_luma(self) -> bool:
        """Whether frames are decoded from the JPEG luma alone (grey MJPG; "Grey footage")."""
        return self._jpeg_luma

    def _check_avi_header(self):
        """Refuse an AVI whose RIFF header is damaged; warn when its two frame rates disagree.

        FFmpeg opens an AVI with a damaged RIFF signature as a bare stream, at a guessed
        25 frames/s and with no frame count: every time and speed would be silently wrong.
        """
        problem, rates = _avi_header_check(self.source)
        if problem:
            self.close()
            raise VideoError(problem)
        if rates and self._fps_override is None:
            stream_fps, main_fps = rates
            if abs(stream_fps - main_fps) > 0.01 * max(stream_fps, main_fps):
                warnings.warn(f"'{self.source}': its AVI header gives two frame rates, {stream_fps:g} (stream "
                              f"header) and {main_fps:g} (main header); the header may be damaged; using "
                              f"{self._container_fps:g}; give the frame rate (fps) if that is wrong")

    def _open_capture(self):
        cap = cv2.VideoCapture(self.source, cv2.CAP_FFMPEG)
        if not cap.isOpened():
            hint = ""
            if Path(self.source).suffix.lower() in (".mp4", ".mov", ".m4v"):
                hint = "; an MP4/MOV cut short loses the index written at its end and cannot be read"
            raise VideoError(
                f"'{self.source}' is not a video that OpenCV/FFmpeg can decode "
                f"(expected AVI, MP4, MOV, ... or a folder of numbered images){hint}"
            )
        # grey MJPG: the demuxer's packets, decoded here (luma only)
        if self._jpeg_luma:
            cap.set(cv2.CAP_PROP_FORMAT, -1)
        self._cap = cap
        self._pos = 0
        self._pending = None
        return cap

    def _decode_next(self) -> np.ndarray | None:
        ok, frame = self._cap.read()
        frame = self._converted(frame) if ok and frame is not None else None
        if frame is None:
            return None
        self._pos += 1
        self._check_timestamp()
        return frame

    def _converted(self, frame: np.ndarray) -> np.ndarray | None:
        """A decoded BGR frame (from the capture or an image file), or a JPEG packet when
        reading luma, as this video's frames are: RGB, or grey; None for a packet libjpeg
        rejects."""
        if self._jpeg_luma:
            return cv2.imdecode(frame, cv2.IMREAD_GRAYSCALE) if frame.size else None
        if self.grey and frame.ndim == 3:
            return np.ascontiguousarray(frame[..., 1])  # grey content: R = G = B
        return _to_rgb(frame)

    def _check_timestamp(self):
        """Warn once when the decoded frame's timestamp is not ``t0 + index / fps``.

        FFmpeg silently skips an AVI's zero-size chunks (frames the capture dropped), and
        a variable-rate file has irregular stamps; fishtrack still counts decoded frames,
        so from there on ``time_s = frame / fps`` is not the capture time.
        """
        # math.isfinite, not NumPy's: this runs once a frame
        if self._timestamp_warned or not math.isfinite(self._container_fps):
            return
        stamp_ms = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
        index = self._pos - 1
        if index == 0 or self._t0_ms is None:
            if index == 0:
                self._t0_ms = stamp_ms
            return
        period_ms = 1000.0 / self._container_fps
        expected_ms = self._t0_ms + index * period_ms
        if math.isfinite(stamp_ms) and abs(stamp_ms - expected_ms) > 0.5 * period_ms:
            self._timestamp_warned = True
            warnings.warn(
                f"'{self.source}': decoded frame {index} is stamped {stamp_ms:.1f} ms, but at "
                f"{self._container_fps:g} frames/s it should be {expected_ms:.1f} ms; the file skips "
                f"(dropped) frames or has a variable rate, so time_s = frame / fps drifts from the "
                f"capture time from about frame {index} on"
            )

    def _read_image(self, index: int) -> np.ndarray:
        path = self._images[index]
        frame = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if frame is None:
            raise VideoError(f"could not read frame {index} of '{self.source}': '{path}' is not a readable image")
        if frame.ndim == 3 and frame.shape[2] == 4:
            frame = frame[..., :3]
        frame = self._converted(frame)
        if frame.dtype not in (np.uint8, np.uint16):
            raise VideoError(f"frame {index} of '{self.source}' ('{path}') has pixel type {frame.dtype}; "
                             "expected 8 or 16 bit")
        return frame

    # -- information ---------------------------------------------------------------
    @property
    def fps(self) -> float:
        """Frame rate, frames/s: the `fps` given when opening, else the container's (NaN if neither)."""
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
            self._exact_n_frames = n - 1 if self._last_frame_torn(n) else n
        return self._exact_n_frames

    def info(self, *, exact: bool = True) -> VideoInfo:
        """Describe the source; with ``exact`` the frame count comes from decoding."""
        n = self.count_frames() if exact or self._exact_n_frames is not None else self._container_n_frames
        if exact and self.kind == "video" and self._container_n_frames > n:
            warnings.warn(f"'{self.source}': decoding stopped at frame {n}, but the container reports "
                          f"{self._container_n_frames} frames; the file may be truncated or damaged")
        height, width = self.frame_shape[:2]
        fps = self.fps
        return VideoInfo(
            path=self.source, n_frames=int(n), fps=float(fps), width=int(width), height=int(height),
            codec=self._codec, duration_s=float(n / fps) if fps and np.isfinite(fps) else float("nan"),
            is_color=bool(self._is_color), container_n_frames=int(self._container_n_frames),
            container_fps=float(self._container_fps), n_frames_exact=self._exact_n_frames is not None,
            kind=self.kind, field=self.field,
        )

    @property
    def n_frames(self) -> int:
        """Exact frame count (decodes the stream once, then cached)."""
        return self.count_frames()

    @property
    def frame_shape(self) -> tuple:
        """Shape of the frames read: ``(H, W, 3)`` or ``(H, W)``; H is the field's with `field`."""
        shape = tuple(self._first_shape)
        if self.field is None:
            return shape
        offset = FIELDS.index(self.field)
        return (len(range(offset, shape[0], 2)),) + shape[1:]

    def _apply_field(self, frame: np.ndarray) -> np.ndarray:
        if self.field is None:
            return frame
        return np.ascontiguousarray(frame[FIELDS.index(self.field)::2])

    # -- reading -------------------------------------------------------------------
    def read_frame(self, index: int) -> np.ndarray:
        """Frame `index` (0-based), decoded in order from the stream's start.

        Reading forwards continues the decoder; reading backwards re-opens the file and
        decodes from frame 0 again (never a seek), so random access is frame-exact but
        costs up to one pass over the stream.
        """
        return self._apply_field(self._read_full(index))

    def _read_full(self, index: int) -> np.ndarray:
        index = int(index)
        if index < 0:
            raise VideoError(f"frame index {index} out of range for '{self.source}'; expected >= 0")
        if self._images is not None:
            if index >= len(self._images):
                raise VideoError(
                    f"frame index {index} out of range for '{self.source}' (it has {len(self._images)} frames)"
                )
            return self._checked(self._read_image(index), index)
        if self._by_chunk:
            return self._read_chunk(index)
        if self._cap is None or index < self._pos - (1 if self._pending is not None else 0):
            self._open_capture()
        if self._pending is not None:
            if self._pos - 1 == index:
                frame, self._pending = self._pending, None
                return self._checked_decoded(frame, index)
            self._pending = None
        while self._pos < index:
            if not self._cap.grab():
                return self._decoding_stopped(index)
            self._pos += 1
        frame = self._decode_next()
        if frame is None:
            return self._decoding_stopped(index)
        return self._checked_decoded(frame, index)

    def _checked_decoded(self, frame: np.ndarray, index: int) -> np.ndarray:
        """FFmpeg's frame `index`, checked; a damaged one switches the reading to chunks."""
        self._check_not_torn(index)
        if self._av is not None:
            problem = self._av.reason(index, frame)
            if problem:
                self.damaged_frames[index] = problem
        if not self._check_frame(index) and not self._cut_short and self._switch_to_chunks():
            return self._read_chunk(index)
        return self._checked(frame, index)

    def _decoding_stopped(self, index: int) -> np.ndarray:
        """FFmpeg decodes no frame `index`: an MJPG AVI with more chunks goes on by chunk."""
        if not self._cut_short and index < len(self._chunk_table()) and self._switch_to_chunks():
            return self._read_chunk(index)
        self._end_of_stream()
        raise _EndOfStream(self._eof_message(index))

    def _check_frame(self, index: int) -> bool:
        """Whether frame `index`'s compressed data is intact; a damaged one is recorded
        in `damaged_frames` (MJPG AVI: `fishtrack.video.jpeg_check`; other sources are
        not checked and pass)."""
        if not self._check_jpeg:
            return True
        if not len(self._chunk_table()):
            self._check_jpeg = False
            return True
        if index >= len(self._chunks):
            return True
        problem = self._frame_problem(index)
        if problem:
            self.damaged_frames[index] = problem
        return problem is None

    def _last_frame_torn(self, n_decoded: int) -> bool:
        """Whether the last of `n_decoded` frames is cut through: a cut-short AVI that ended early.

        FFmpeg decodes the cut-through last frame of a truncated file without an error
        (its missing part concealed), so that frame would be silently wrong.
        """
        if self._complete_frames is not None:  # the chunk walk knows exactly
            return n_decoded > self._complete_frames
        return self._cut_short and n_decoded > 0 and (self._container_n_frames < 0
                                                       or n_decoded < self._container_n_frames)

    def _check_not_torn(self, index: int):
        """In a cut-short AVI, decode one frame ahead: frame `index` must not be the torn last one."""
        if not self._cut_short or self._pending is not None:
            return
        ahead = self._decode_next()
        if ahead is None and self._last_frame_torn(self._pos):
            self._end_of_stream()
            raise _EndOfStream(self._eof_message(index))
        self._pending = ahead

    def _end_of_stream(self):
        """The decoder stopped: the frames decoded so far are all there are."""
        if self._exact_n_frames is None:
            self._exact_n_frames = self._pos - 1 if self._last_frame_torn(self._pos) else self._pos

    def _eof_message(self, index: int) -> str:
        claimed = self._container_n_frames
        decoded = self._exact_n_frames if self._exact_n_frames is not None else self._pos
        if claimed > decoded:
            return (f"could not read frame {index} of '{self.source}': decoding stopped at frame {decoded} "
                    f"(frames 0 to {decoded - 1} decoded; the container reports {claimed}); "
                    f"the file may be truncated or damaged")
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
        (end inclusive; an end past the last frame is clamped with a warning, as the 2007
        script did; a start past the last frame is a `UsageError`). Videos are decoded
        in one pass, without counting their frames first. Decoding stops with a warning
        at the first undecodable frame (a truncated file yields the frames before the
        damage) or the first frame whose size differs from frame 0.
        """
        if frames is None and (self._images is not None or self._exact_n_frames is not None):
            n = len(self._images) if self._images is not None else self._exact_n_frames
            frames = select_frames(n, start=start, end=end, step=step, source=self.source)
            if self._images is None and self._container_n_frames > n:
                self._warn_short_stream(None)
        if frames is not None:
            if not isinstance(frames, range):  # a range stays one: a list costs 36 B a frame
                frames = list(frames)
            if (frames.step < 1 and len(frames) > 1) if isinstance(frames, range) else \
                    any(b <= a for a, b in zip(frames, frames[1:])):
                raise ValueError("frame indices must be strictly increasing")
            for index in frames:
                try:
                    frame = self.read_frame(index)
                except VideoError as exc:
                    warnings.warn(f"{exc}; stopped before frame {index}")
                    return
                yield index, frame
            return
        yield from self._stream(start, end, step)

    def sample_frames(self, indices) -> list[np.ndarray]:
        """Frames at about the given indices, for statistics that need no exact position
        (the background model), without decoding the whole clip.

        An intra-only video (MJPG, raw, PNG, FFV1, ...: every frame decodes on its own)
        is read with one seek per frame, from a capture of its own; any other video, a
        cut-short file, an image sequence and a grey MJPG (whose skipped packets are not
        decoded) are read in order (`iter_frames`, exact).
        Frames that do not decode, or whose size differs from frame 0, are left out; when
        seeking gives fewer than half the frames asked for, the in-order read decides.
        """
        indices = sorted({int(i) for i in indices})
        if self._by_chunk:  # exact random access, a decode per frame
            frames = [(k, self._read_chunk(k)) for k in indices if k < len(self._chunks)]
            return [self._apply_field(f) for k, f in frames if k not in self.damaged_frames]
        # grey MJPG reads its packets in order instead: skipping a packet costs no decode
        # there, and OpenCV's seek on packets lands on frame 2 when asked for frame 1
        seekable = (self._images is None and not self._cut_short and len(indices) > 1
                    and self._codec.upper() in _INTRA_ONLY_CODECS and not self._jpeg_luma)
        if seekable:
            # one capture at a time: each holds its demuxer's index, 24 B a packet (reading
            # on opens the stream's own capture again, from frame 0)
            self._release_capture()
            cap = cv2.VideoCapture(self.source, cv2.CAP_FFMPEG)
            out = []
            try:
                for index in indices:
                    if not cap.isOpened() or not cap.set(cv2.CAP_PROP_POS_FRAMES, index):
                        break
                    ok, frame = cap.read()
                    frame = self._converted(frame) if ok and frame is not None else None
                    if frame is None or not self._check_frame(index):
                        continue
                    if frame.shape == self._first_shape:
                        out.append(self._apply_field(frame))
            finally:
                cap.release()
            if len(out) >= max(1, len(indices) // 2):
                return out
        return [frame for _, frame in self.iter_frames(frames=indices)]

    def _stream(self, start, end, step):
        """start/end/step over a video whose length is not known yet: decode until it ends."""
        # the same checks as select_frames, before anything is decoded
        select_frames(max(int(start or 0), int(end) if end is not None else 0) + 1,
                      start=start, end=end, step=step, source=self.source)
        index, step = int(start or 0), int(step or 1)
        while end is None or index <= end:
            try:
                frame = self.read_frame(index)
            except _EndOfStream:
                n = self._exact_n_frames
                if n == 0:
                    raise VideoError(f"'{self.source}' contains no frames") from None
                if index == int(start or 0):
                    raise OptionError(f"{{start}} {index} is past the last frame of '{self.source}' "
                                      f"(it has {n} frames, 0 to {n - 1})", "start") from None
                self._warn_short_stream(end)
                return
            except VideoError as exc:
                warnings.warn(f"{exc}; stopped before frame {index}")
                return
            yield index, frame
            index += step

    def _warn_short_stream(self, end):
        n = self._exact_n_frames
        claimed = self._container_n_frames
        if claimed > n:
            warnings.warn(
                f"'{self.source}': decoding stopped at frame {n}, but the container reports {claimed} frames; "
                f"the file may be truncated or damaged (using frames 0 to {n - 1})"
            )
        if end is not None and end > n - 1:
            warnings.warn(f"the end frame {end} is past the last frame of '{self.source}' ({n - 1}); "
                          f"using frames up to {n - 1}")

    def close(self):
        """Release the decoder; closing twice is harmless."""
        if getattr(self, "_av", None) is not None:
            self._av.close()
        self._release_capture()
        if self._chunk_file is not None:
            self._chunk_file.close()
            self._chunk_file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


@contextlib.contextmanager
def _native_stderr_silenced():
    """File descriptor 2 sent to the null device for the duration: libjpeg writes its
    warnings about corrupt data ("Corrupt JPEG data: ...") straight there, past Python, and
    fishtrack names a damaged frame in its own one line instead."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to keep quiet
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


class _TableWatch:
    """Flags a frame whose JPEG tables of one kind differ from those the clip keeps.

    Only for a clip that keeps them (`constant`: the tables of at least 3/4 of 50 frames
    spread over it, every other table among them seen once: the usual case for a camera's
    MJPG. An encoder that changes its quantisation with its rate control comes back to
    earlier tables, and FFmpeg's optimised Huffman tables differ frame by frame: such clips
    keep none.) A frame is flagged when its tables differ from the clip's and from both its
    neighbours': tables of one frame alone changed are changed bytes, which decode in step
    to other pixels; an encoder that switches tables keeps the new ones for the next frame.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self.constant: bytes | None = None

    def prime(self, sampled_tables: list[bytes]) -> None:
        if len(sampled_tables) >= 5:
            counts = Counter(sampled_tables)
            (common, n_common), *others = counts.most_common()
            # damaged frames may be among the samples: each of their tables is a one-off
            if 4 * n_common >= 3 * len(sampled_tables) and all(n == 1 for _, n in others):
                self.constant = common

    def check(self, tables: bytes, before: bytes | None, after: bytes | None) -> str | None:
        if self.constant is None or tables == self.constant or tables in (before, after):
            return None
        return (f"its {self.kind} tables differ from those the clip keeps and from its neighbours' "
                f"(changed bytes that decode to other pixels)")


def _avi_header_check(path) -> tuple[str | None, tuple[float, float] | None]:
    """(problem, (stream_fps, main_fps)) of an AVI file (None, None for other files).

    `problem` is a one-line message when the RIFF/AVI signature is damaged; the rates
    are the stream header's ``dwRate / dwScale`` and the main header's
    ``1e6 / dwMicroSecPerFrame`` (None when the header cannot be parsed).
    """
    import struct

    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return None, None
    # 'RIFF' + size + 'AVI ': a signature with a few bytes changed is a damaged AVI (another
    # container merely named .avi shares none of them and is left to FFmpeg)
    matches = sum(x == y for x, y in zip(head[:4] + head[8:12], b"RIFFAVI "))
    if 5 <= matches < 8:
        return (f"'{path}' has a damaged AVI header (it begins {head[:12]!r}; expected b'RIFF', a size and "
                f"b'AVI '); FFmpeg could only guess its frame rate and length"), None
    if matches < 8:
        return None, None
    try:
        if head[24:28] != b"avih":
            return None, None
        us_per_frame = struct.unpack("<I", head[32:36])[0]
        i = head.index(b"strh")
        scale, rate = struct.unpack("<II", head[i + 28:i + 36])
    except (ValueError, struct.error):
        return None, None
    if not (us_per_frame and scale and rate):
        return None, None
    return None, (rate / scale, 1e6 / us_per_frame)


def _avi_cut_short(path) -> bool:
    """Whether `path` is an AVI shorter than its RIFF header says (a truncated copy)."""
    try:
        with open(path, "rb") as f:
            head = f.read(12)
        size = os.path.getsize(path)
    except OSError:
        return False
    return (len(head) == 12 and head[:4] == b"RIFF" and head[8:12] == b"AVI "
            and int.from_bytes(head[4:8], "little") + 8 > size)


def _non_empty(chunks: np.ndarray) -> np.ndarray:
    """The rows of a chunk table with data: the table itself when none is empty (no copy)."""
    has_data = chunks[:, 1] > 0
    return chunks if has_data.all() else chunks[has_data]


def _is_color(frame: np.ndarray) -> bool:
    if frame.ndim == 2:
        return False
    sample = frame[::4, ::4].astype(np.int16)
    return bool(np.abs(sample[..., 0] - sample[..., 1]).max() > 2 or np.abs(sample[..., 1] - sample[..., 2]).max() > 2)


def open_video(source, *, fps: float | None = None, field: str | None = None, grey: bool = False,
               check_frames: bool = True) -> Video:
    """Open a video file, a folder of numbered images or a glob (see `Video`)."""
    return Video(source, fps=fps, field=field, grey=grey, check_frames=check_frames)


def read_video_info(source, *, fps: float | None = None, exact: bool = True,
                    field: str | None = None) -> VideoInfo:
    """`VideoInfo` of a source; ``exact`` counts the frames by decoding."""
    with open_video(source, fps=fps, field=field) as video:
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


def write_video(path, frames, *, fps: float, codec: str = "mjpg", is_color: bool = True,
                prefetch: int = 0) -> Path:
    """Write frames (RGB uint8, or gray when ``is_color=False``) to a video file.

    The file is written beside the target under a temporary name and renamed when
    complete, so an interrupted write never leaves a partial video.

    Parameters
    ----------
    path : str or Path
    frames : iterable of ndarray of shape (H, W, 3) or (H, W)
    fps : float
    codec : {'mjpg', 'ffv1', 'png', 'raw', 'mp4v', 'xvid'}
    prefetch : int
        With ``prefetch > 0``, `frames` is run in a thread of its own, up to `prefetch`
        frames ahead of the encoder (OpenCV releases the GIL while decoding and encoding,
        so a decode-draw-encode chain runs on two cores); an error in either is raised here.
    """
    path = Path(path)
    key = codec.lower()
    if key not in CODECS:
        raise UsageError(f"Invalid codec '{codec}'. Must be one of: {', '.join(CODECS)}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write '{path}': {exc.strerror or exc}") from exc
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = None
    n = 0
    source = prefetched(frames, prefetch) if prefetch > 0 else iter(frames)
    try:
        for frame in source:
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
        if hasattr(source, "close"):
            source.close()  # stops a prefetching thread
        if writer is not None:
            writer.release()
        if tmp.exists():
            tmp.unlink()
    return path


def prefetched(frames, depth: int):
    """The items of `frames`, produced by a thread of their own up to `depth` ahead; its error re-raised here."""
    import queue
    import threading

    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                items.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce():
        try:
            for item in frames:
                if not put((None, item)):
                    return
            put((None, done))
        except BaseException as exc:  # handed to the consumer, raised there
            put((exc, None))

    thread = threading.Thread(target=produce, name="fishtrack-frames", daemon=True)
    thread.start()
    try:
        while True:
            error, item = items.get()
            if error is not None:
                raise error
            if item is done:
                return
            yield item
    finally:
        stop.set()
        thread.join()


def can_write_video(codec: str, suffix: str) -> bool:
    """Whether this OpenCV build writes `codec` (a `CODECS` name) into a file named ``*suffix``.

    Tried on a tiny file in the temporary folder (OpenCV's FFmpeg may lack an encoder,
    e.g. mp4v in some builds); the file is removed.
    """
    import tempfile

    fd, probe = tempfile.mkstemp(prefix=".fishtrack-probe.", suffix=suffix)
    os.close(fd)
    try:
        writer = cv2.VideoWriter(probe, cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*CODECS[codec.lower()]), 25.0,
                                 (16, 16), True)
        ok = writer.isOpened()
        if ok:
            writer.write(np.zeros((16, 16, 3), np.uint8))
        writer.release()
        return bool(ok)
    except cv2.error:
        return False
    finally:
        os.unlink(probe)
