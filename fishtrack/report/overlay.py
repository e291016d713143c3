"""Points drawn on video frames: the overlay video and the report's preview stills.

Each frame with points gets the body axis (head -> mid -> tail, the midline fishtrack
tracks) as a line coloured by the frame's ``quality`` (`quality_colour`), then a filled
disc on each point: head red, mid green, tail blue (`KEYPOINT_COLOURS`), and a label
with the frame number, time and quality in the top-left corner. A point that is NaN
is not drawn; a frame without points gets only its label. Discs are drawn at sub-pixel
precision (OpenCV's ``shift``: 1/16 px), centred on the point in fishtrack's pixel
convention (x right, y down, (0, 0) at the centre of the top-left pixel), which is
OpenCV's too, so a disc's centroid is the point.

Everything here is pure: frames (RGB ``uint8`` arrays) and a points table in, frames
out; `fishtrack.app.overlay` reads the video and writes the file.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Iterator

import cv2
import numpy as np
import pandas as pd

from fishtrack.schema import KEYPOINTS

#: RGB colour of each keypoint's disc.
KEYPOINT_COLOURS = {"head": (255, 0, 0), "mid": (0, 255, 0), "tail": (0, 0, 255)}
#: The body axis's colour at quality 0 and at quality 1 (linear in between): magenta to yellow.
QUALITY_COLOURS = ((255, 0, 255), (255, 255, 0))
_SHIFT = 4  # sub-pixel bits of OpenCV's drawing functions
_SCALE = 1 << _SHIFT


def marker_radius_px(frame_shape) -> int:
    """The discs' radius for a frame of this ``(height, width[, 3])``: 1/60 of the short side, at least 3 px."""
    return max(3, int(min(frame_shape[:2]) // 60))


def quality_colour(quality) -> tuple[int, int, int]:
    """The body axis's RGB colour for `quality` in [0, 1] (NaN: white)."""
    if quality is None or not math.isfinite(float(quality)):
        return (255, 255, 255)
    q = min(1.0, max(0.0, float(quality)))
    low, high = QUALITY_COLOURS
    return tuple(int(round(a + (b - a) * q)) for a, b in zip(low, high))


def _fixed(x: float, y: float) -> tuple[int, int]:
    return int(round(x * _SCALE)), int(round(y * _SCALE))


def _label(frame_idx: int, row: dict | None, fps: float | None) -> str:
    text = f"frame {frame_idx}"
    if fps:
        text += f"  {frame_idx / fps:.3f} s"
    if row is None:
        return text + "  no points"
    quality = row.get("quality", math.nan)
    if quality is not None and math.isfinite(float(quality)):
        text += f"  q {float(quality):.2f}"
    source = row.get("source")
    return text + (f"  {source}" if isinstance(source, str) and source else "")


def _canvas(frame: np.ndarray, in_place: bool) -> np.ndarray:
    if in_place and frame.ndim == 3 and frame.dtype == np.uint8 and frame.flags.c_contiguous and frame.flags.writeable:
        return frame
    return np.ascontiguousarray(frame if frame.ndim == 3 else np.repeat(frame[..., None], 3, axis=2),
                                dtype=np.uint8).copy()


def draw_points(frame: np.ndarray, row: dict | None, *, frame_idx: int, fps: float | None = None,
                in_place: bool = False) -> np.ndarray:
    """`frame` (RGB or grey) as an RGB copy with `row`'s points drawn (module docstring).

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) or (H, W), uint8
    row : dict or None
        One points.csv row (``head_x_px`` ... ``tail_y_px``, ``quality``, ``source``);
        None for a frame without points.
    frame_idx : int
        Shown in the label.
    fps : float, optional
        With it, the label shows the time ``frame_idx / fps``.
    in_place : bool
        Draw on `frame` itself when it is an RGB ``uint8`` array that can be (no copy:
        for frames nothing else holds, as a decode loop's), and return it.
    """
    image = _canvas(frame, in_place)
    radius = marker_radius_px(image.shape)
    if row is not None:
        xy = {k: (float(row.get(f"{k}_x_px", math.nan)), float(row.get(f"{k}_y_px", math.nan))) for k in KEYPOINTS}
        present = [k for k in KEYPOINTS if all(math.isfinite(v) for v in xy[k])]
        axis = [_fixed(*xy[k]) for k in present]
        if len(axis) >= 2:
            cv2.polylines(image, [np.array(axis, np.int32)], False, quality_colour(row.get("quality")),
                          max(1, radius // 2), cv2.LINE_AA, _SHIFT)
        for k in present:
            cv2.circle(image, _fixed(*xy[k]), radius * _SCALE, KEYPOINT_COLOURS[k], -1, cv2.LINE_AA, _SHIFT)
    scale = max(0.35, image.shape[0] / 600)
    origin = (4, 4 + int(round(22 * scale)))
    text = _label(frame_idx, row, fps)
    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def points_by_frame(points: pd.DataFrame) -> dict[int, dict]:
    """``{frame: row as a dict}`` of a points table (the last row wins for a repeated frame)."""
    records = points.to_dict("records")
    return {int(r["frame"]): r for r in records}


def overlay_frames(frames: Iterable[tuple[int, np.ndarray]], points: pd.DataFrame, *,
                   fps: float | None = None, in_place: bool = False) -> Iterator[np.ndarray]:
    """Each ``(frame_idx, frame)`` of `frames` with its points drawn (`draw_points`), in order."""
    rows = points_by_frame(points)
    for frame_idx, frame in frames:
        yield draw_points(frame, rows.get(int(frame_idx)), frame_idx=int(frame_idx), fps=fps, in_place=in_place)


def preview_frames(video_path, points: pd.DataFrame, *, n_frames: int = 4) -> list[tuple[int, np.ndarray]]:
    """Up to `n_frames` ``(frame_idx, image)`` stills with their points drawn, spread over the points' frames.

    For the report's overlay preview; frames that cannot be read are left out.
    """
    from fishtrack.video.reader import open_video
    from fishtrack.video.sampling import spread_items

    with_points = points.loc[np.isfinite(points[[f"{k}_x_px" for k in KEYPOINTS]].to_numpy(float)).any(axis=1)]
    picks = spread_items(with_points["frame"].astype(int), n_frames)
    if not picks:
        return []
    with open_video(video_path) as video:
        fps = video.fps if math.isfinite(video.fps) else None
        return list(zip(picks, overlay_frames(video.iter_frames(frames=picks), points, fps=fps)))
