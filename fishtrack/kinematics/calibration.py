"""Pixels to metres: the scale from the body width, the body length, a known scale or a
reference segment, with non-square pixels and single interlaced fields.

Units
-----
``px_per_m`` counts *pixel heights* per metre: image rows of the full frame. A pixel
``pixel_aspect`` (= pixel width / pixel height, 10/11 for NTSC DV) wide, so an image x
of ``x_px`` pixels spans ``x_px * pixel_aspect`` pixel heights. When one field of an
interlaced frame is analysed (``field='top'|'bottom'``), the points' y is in field rows,
each two frame rows high. World coordinates follow DESIGN.md: x right, y up::

    x_m = x_px * pixel_aspect / px_per_m
    y_m = -(y_px * row_scale + row_offset) / px_per_m

with ``row_scale`` = 2 for a field (else 1) and ``row_offset`` = 1 for the bottom field
(its row j is frame row 2j + 1; else 0), matching `fishtrack.video.reader`'s fields.

Departure from the 2007 script: the script took the scale from the width clicked on the
*first* frame only (``scaleFactor = F_width / F_width_known``); one bad click biases every
number of the trial. Here the width is the median over all good frames, and its spread
(relative inter-quartile range) is reported so that a bad calibration is visible.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from fishtrack.config import CalibrationConfig
from fishtrack.errors import OptionError, PointsError
from fishtrack.schema import KEYPOINTS, LOW_QUALITY

#: Calibration methods (``CalibrationConfig.method``).
METHODS = ("body-width", "body-length", "scale", "ref-segment")
#: Frames with ``quality`` below this do not count for the width / length median (the
#: picker's and the report's low-quality line); when no frame reaches it, all count.
MIN_QUALITY = LOW_QUALITY
logger = logging.getLogger(__name__)
FIELDS = (None, "top", "bottom")


@dataclass(frozen=True)
class Calibration:
    """The scale of one trial.

    Attributes
    ----------
    px_per_m : float
        Pixel heights (full-frame rows) per metre.
    method : {'body-width', 'body-length', 'scale', 'ref-segment'}
    px_per_m_spread : float
        Relative inter-quartile range ``(q75 - q25) / median`` of the per-frame scale
        estimates (0 for a given scale or a reference segment; NaN with one frame).
    n_frames_used : int
        Frames that contributed to the median (0 for 'scale' and 'ref-segment').
    pixel_aspect : float
        Pixel width / pixel height.
    field : {None, 'top', 'bottom'}
    row_scale : float
        Frame rows per points-row: 2 when one field is analysed, else 1.
    row_offset : float
        Frame row of points-row 0: 1 for the bottom field, else 0.
    reference_px : float
        The measured reference length in pixel heights (median width or length, or the
        reference segment); NaN for 'scale'.
    reference_m : float
        Its true length, m (NaN for 'scale').
    px_per_m_q25, px_per_m_q75 : float
        Quartiles of the per-frame estimates (NaN when not applicable).
    first_frame_px_per_m : float
        The 2007 script's scale: the first frame's width only (NaN when unavailable).
    """

    px_per_m: float
    method: str
    px_per_m_spread: float = 0.0
    n_frames_used: int = 0
    pixel_aspect: float = 1.0
    field: str | None = None
    row_scale: float = 1.0
    row_offset: float = 0.0
    reference_px: float = math.nan
    reference_m: float = math.nan
    px_per_m_q25: float = math.nan
    px_per_m_q75: float = math.nan
    first_frame_px_per_m: float = math.nan

    def to_dict(self) -> dict:
        """All fields as a plain dict (field name -> value)."""
        return dataclasses.asdict(self)


def _check_positive(value, field: str) -> float:
    """`value` as a finite float > 0, else an `OptionError` naming the `CalibrationConfig` field."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise OptionError(f"{{{field}}} must be a positive number, but got {value!r}", field) from None
    if not (math.isfinite(number) and number > 0):
        raise OptionError(f"{{{field}}} must be a positive number, but got {number}", field)
    return number


def _square_units(points: pd.DataFrame, pixel_aspect: float, row_scale: float):
    """Keypoint coordinates in pixel heights: dict keypoint -> (x, y) arrays."""
    return {k: (points[f"{k}_x_px"].to_numpy(float) * pixel_aspect,
                points[f"{k}_y_px"].to_numpy(float) * row_scale) for k in KEYPOINTS}


def _width_in_square_units(points: pd.DataFrame, pixel_aspect: float, row_scale: float) -> np.ndarray:
    """Body width in pixel heights, per frame (NaN where unknown).

    The width is measured across the body, perpendicular to the body axis (head - tail).
    With square pixels it needs no direction. Otherwise a width of ``w`` pixel heights
    along the unit direction ``p`` (perpendicular to the axis, in square units) spans
    ``w * hypot(p_x / pixel_aspect, p_y / row_scale)`` image pixels.
    """
    width = points["width_px"].to_numpy(float)
    if pixel_aspect == 1.0 and row_scale == 1.0:
        return width
    sq = _square_units(points, pixel_aspect, row_scale)
    ax = sq["head"][0] - sq["tail"][0]
    ay = sq["head"][1] - sq["tail"][1]
    norm = np.hypot(ax, ay)
    with np.errstate(invalid="ignore", divide="ignore"):
        px, py = -ay / norm, ax / norm
        stretch = np.hypot(px / pixel_aspect, py / row_scale)
        return width / stretch


def _good_frames(points: pd.DataFrame) -> np.ndarray:
    quality = points["quality"].to_numpy(float) if "quality" in points else np.full(len(points), np.nan)
    return ~(quality < MIN_QUALITY)  # NaN quality (manual points) counts as good


def _chosen_frames(usable, good, *, source, method, what) -> np.ndarray:
    """The usable frames of quality >= MIN_QUALITY; all usable ones when none reaches it
    (quality is calibrated: on hard footage every frame may be doubtful, and the median
    over all of them is still the best scale there is)."""
    chosen = usable & good
    if usable.any() and not chosen.any():
        logger.warning("'%s': no frame has quality >= %g; calibrating by %s from all %d frames with %s",
                       source, MIN_QUALITY, method, int(usable.sum()), what)
        chosen = usable
    return chosen


def _robust_scale(per_frame: np.ndarray, reference_m: float):
    values = per_frame / reference_m
    q25, median, q75 = np.percentile(values, [25, 50, 75])
    spread = (q75 - q25) / median if len(values) > 1 else math.nan
    return float(median), float(spread), float(q25), float(q75)


def compute_calibration(points_df: pd.DataFrame, config: CalibrationConfig = CalibrationConfig(),
                        *, source: str = "points table") -> Calibration:
    """Find the scale of a trial.

    Parameters
    ----------
    points_df : DataFrame
        points.csv columns (`fishtrack.schema.POINT_COLUMNS`), pixel coordinates.
    config : CalibrationConfig
        ``method`` chooses the source of the scale:

        - ``'body-width'`` (default): ``px_per_m = median(width_px) / body_width_m`` over
          the frames with a finite positive width and ``quality >= 0.5`` (or no quality).
        - ``'body-length'``: the median head-mid-tail polyline length over the same
          frames / ``body_length_m``. The polyline through the widest point follows the
          bent body better than the head-tail chord (still a slight underestimate when
          the tail bends strongly).
        - ``'scale'``: ``scale_px_per_m`` as given.
        - ``'ref-segment'``: the length of ``ref_segment_px = (x1, y1, x2, y2)`` /
          ``ref_length_m``.
    source : str
        Name of the points (file name) for error messages.

    Returns
    -------
    Calibration

    Raises
    ------
    OptionError
        (a `UsageError`, naming the `CalibrationConfig` field) Unknown method,
        non-positive sizes, missing reference segment.
    PointsError
        No frame with a usable width (or length) for the body methods.
    """
    method = config.method
    if method not in METHODS:
        raise OptionError(f"invalid calibration method {method!r} ({{method}}); must be one of {list(METHODS)}",
                          "method")
    pixel_aspect = _check_positive(config.pixel_aspect, "pixel_aspect")
    if config.field not in FIELDS:
        raise OptionError(f"invalid {{field}} {config.field!r}; must be one of ['top', 'bottom'] or none", "field")
    row_scale = 2.0 if config.field else 1.0
    common = dict(pixel_aspect=pixel_aspect, field=config.field, row_scale=row_scale,
                  row_offset=1.0 if config.field == "bottom" else 0.0)
    first = math.nan
    if "width_px" in points_df and len(points_df) and config.body_width_m and config.body_width_m > 0:
        w0 = _width_in_square_units(points_df.iloc[:1], pixel_aspect, row_scale)[0]
        if np.isfinite(w0) and w0 > 0:
            first = float(w0 / config.body_width_m)
    common["first_frame_px_per_m"] = first

    if method == "scale":
        if config.scale_px_per_m is None:
            raise OptionError("calibration method 'scale' needs {scale_px_per_m}", "scale_px_per_m")
        scale = _check_positive(config.scale_px_per_m, "scale_px_per_m")
        return Calibration(px_per_m=scale, method=method, px_per_m_spread=0.0, **common)

    if method == "ref-segment":
        if config.ref_segment_px is None or config.ref_length_m is None:
            raise OptionError("calibration method 'ref-segment' needs {ref_segment_px} (X1,Y1,X2,Y2) and "
                              "{ref_length_m}", "ref_segment_px", "ref_length_m")
        length_m = _check_positive(config.ref_length_m, "ref_length_m")
        try:
            x1, y1, x2, y2 = (float(v) for v in config.ref_segment_px)
        except (TypeError, ValueError):
            raise OptionError("{ref_segment_px} expected 4 numbers X1,Y1,X2,Y2, "
                              f"but got {config.ref_segment_px!r}", "ref_segment_px") from None
        if not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
            raise OptionError(f"{{ref_segment_px}} expected finite numbers, but got {config.ref_segment_px!r}",
                              "ref_segment_px")
        length_px = math.hypot((x2 - x1) * pixel_aspect, (y2 - y1) * row_scale)
        if not length_px > 0:
            raise OptionError(f"{{ref_segment_px}} has zero length: {config.ref_segment_px!r}; "
                              "expected two distinct points", "ref_segment_px")
        return Calibration(px_per_m=length_px / length_m, method=method, px_per_m_spread=0.0,
                           reference_px=length_px, reference_m=length_m, **common)

    good = _good_frames(points_df)
    if method == "body-width":
        reference_m = _check_positive(config.body_width_m, "body_width_m")
        if "width_px" not in points_df:
            per_frame = np.full(len(points_df), np.nan)
        else:
            per_frame = _width_in_square_units(points_df, pixel_aspect, row_scale)
        what = "width_px"
    else:
        reference_m = _check_positive(config.body_length_m, "body_length_m")
        sq = _square_units(points_df, pixel_aspect, row_scale)
        per_frame = (np.hypot(sq["head"][0] - sq["mid"][0], sq["head"][1] - sq["mid"][1])
                     + np.hypot(sq["mid"][0] - sq["tail"][0], sq["mid"][1] - sq["tail"][1]))
        what = "head, mid and tail points"
    usable = np.isfinite(per_frame) & (per_frame > 0)
    chosen = _chosen_frames(usable, good, source=source, method=method, what=what)
    if not chosen.any():
        # a PointsError (the data's fault) is not re-spelled by the CLI: name the options plainly
        hint = ("give a known scale (scale_px_per_m), a reference segment (ref_segment_px with ref_length_m), "
                "or calibrate by body-length" if method == "body-width"
                else "give a known scale (scale_px_per_m) or a reference segment (ref_segment_px with ref_length_m)")
        extra = " with quality >= 0.5" if usable.any() else ""
        raise PointsError(
            f"cannot calibrate by {method} from '{source}': expected at least one frame with usable "
            f"{what}{extra}, but got none of {len(points_df)}; {hint}"
        )
    median_px = float(np.median(per_frame[chosen]))
    scale, spread, q25, q75 = _robust_scale(per_frame[chosen], reference_m)
    return Calibration(px_per_m=scale, method=method, px_per_m_spread=spread, n_frames_used=int(chosen.sum()),
                       reference_px=median_px, reference_m=reference_m, px_per_m_q25=q25, px_per_m_q75=q75,
                       **common)


def pixels_to_world(x_px, y_px, calibration: Calibration):
    """World metres ``(x_m, y_m)`` (x right, y up) of pixel coordinates (x right, y down)."""
    scale = float(calibration.px_per_m)
    x_m = np.asarray(x_px, float) * calibration.pixel_aspect / scale
    y_m = -(np.asarray(y_px, float) * calibration.row_scale + calibration.row_offset) / scale
    return x_m, y_m


def points_to_world(points_df: pd.DataFrame, calibration: Calibration) -> pd.DataFrame:
    """Add world coordinates ``{head,mid,tail}_{x,y}_m`` (x right, y up) to a points table.

    Parameters
    ----------
    points_df : DataFrame
        points.csv columns, pixels (x right, y down).
    calibration : Calibration

    Returns
    -------
    DataFrame
        A copy of `points_df` with six more columns, in metres, plus ``width_m``.
        ``x_m = x_px * pixel_aspect / px_per_m``,
        ``y_m = -(y_px * row_scale + row_offset) / px_per_m``.
    """
    out = points_df.copy()
    scale = float(calibration.px_per_m)
    for k in KEYPOINTS:
        out[f"{k}_x_m"], out[f"{k}_y_m"] = pixels_to_world(out[f"{k}_x_px"], out[f"{k}_y_px"], calibration)
    if "width_px" in out:
        out["width_m"] = _width_in_square_units(points_df, calibration.pixel_aspect, calibration.row_scale) / scale
    return out
