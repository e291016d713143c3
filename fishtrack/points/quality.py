"""Per-frame ``quality`` of automatic points: the chance that the frame's points are right.

``quality`` in points.csv is a calibrated probability: of the frames given quality q, about
a fraction q have every reported point within 3 px of the truth (measured on synthetic
clips with exact truth, `benchmarks/quality_reliability.py`). It is a logistic map of a few
numbers the tracker already has for each frame (`quality_features`), each of which can only
lower it as the frame looks less like the clip's fish:

``detection``
    the tracker's own per-frame score: the detection's area against the running median
    area, times its contrast against the noise (1 at ten times the noise), times 0.7 for
    the first detection (no expectation yet);
``length_dev``, ``width_dev``, ``area_dev``
    how far the frame's body length, width and area are from the clip's medians (absolute
    log ratios; a merged shadow or distractor makes the body wider or larger, a broken mask
    shorter);
``jump``
    how far the frame's points jump off the line of their neighbours' (the largest, over
    head, mid and tail, of the distance of the point from the mean of the frames before and
    after), in units of the clip's median of that distance plus 1 % of the body length: 1 is
    an ordinary frame, more a point that moved unlike its neighbours;
``spread_pct``, ``clip_spread_pct``
    how far the frame's head-mid and mid-tail distances are from the clip's medians (the
    sum, in percent of the body length), and the clip's median of that: the points'
    scatter along the body, whatever the fish's motion (stills far apart included); a clip
    tracked through heavy noise or caustics scatters more, all its frames are less sure.
    (A fish that bends much, a larva's C-bend, scatters too.)

A fish cut by the frame's edge gets at most `EDGE_MAX_QUALITY` (its length and shape cannot
be judged against the whole fish), and its visible length counts only when too long.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from fishtrack.points.spill import SpilledRows
from fishtrack.points.streaming import streaming_median
from fishtrack.schema import LOW_QUALITY

#: points.csv's coordinate columns, head to tail
POINT_COORDS = ("head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px")

__all__ = ["QUALITY_FEATURES", "QUALITY_COEFFICIENTS", "EDGE_MAX_QUALITY", "quality_features", "calibrated_quality",
           "frame_quality", "ClipStats", "clip_stats", "calibrated_blocks"]

#: the features `quality_features` gives, in the order of `QUALITY_COEFFICIENTS`' terms
QUALITY_FEATURES = ("detection", "length_dev", "width_dev", "area_dev", "jump", "spread_pct", "clip_spread_pct", "cut")

#: The logistic map: quality = 1 / (1 + exp(-z)), z = c0 + c1 log(detection) - c2 length_dev
#: - c3 width_dev - c4 area_dev - c5 log(jump) - c6 log(1 + spread_pct) - c7 log(1 + clip_spread_pct).
#: Fitted by `benchmarks/quality_reliability.py --fit` (maximum likelihood, every coefficient
#: but c0 kept >= 0 so that quality is monotone in each feature) on the frames of its
#: synthetic suites, target: every point of the frame reported within 3 px of the truth.
#: The fit gave length_dev and area_dev weight 0 (frames of implausible length are already
#: missing); they stay, for a refit on other suites.
QUALITY_COEFFICIENTS = (8.19, 3.21, 0.0, 4.3, 0.0, 2.56, 2.29, 1.88)

#: The quality of a frame with the fish cut by the frame's edge is at most this: the
#: picker's and the report's low-quality line (`fishtrack.schema.LOW_QUALITY`), so such a
#: frame is not marked for a person unless it also looks wrong.
EDGE_MAX_QUALITY = LOW_QUALITY

_JUMP_FLOOR_BL = 0.01  # the jump's unit: the clip's median jump plus this many body lengths


@dataclass(frozen=True)
class ClipStats:
    """The clip-wide medians `quality_features` compares each frame with."""

    length_px: float  # body length, width and area of the whole fish (not cut by the edge)
    width_px: float
    area_px: float
    jump_px: tuple  # per keypoint: distance from the mean of its two neighbours' places
    reach_px: tuple  # head-mid and mid-tail distances
    spread_pct: float  # the frames' scatter along the body (`spread_pct`), over measured whole frames


def _median(values) -> float:
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if len(values) else float("nan")


def _neighbour_distance(p) -> np.ndarray:
    """(n,) distance of each point from the mean of the frames before and after (NaN at the ends)."""
    r = np.full(len(p), np.nan)
    if len(p) >= 3:
        r[1:-1] = np.hypot(*(p[1:-1] - 0.5 * (p[:-2] + p[2:])).T)
    return r


def _reaches(points) -> list:
    head, mid, tail = points
    return [np.hypot(*(a - b).T) for a, b in ((head, mid), (mid, tail))]


def _spread_pct(points, stats_length: float, reach_px) -> np.ndarray:
    """(n,) |head-mid distance - its clip median| + |mid-tail distance - its median|, in
    percent of the body length (0 where a point is missing)."""
    total = np.zeros(len(points[0]))
    for d, med in zip(_reaches(points), reach_px):
        ok = np.isfinite(d)
        if np.isfinite(med):
            total += np.where(ok, np.abs(d - med), 0.0)
    return 100.0 * total / (stats_length if np.isfinite(stats_length) and stats_length > 0 else 100.0)


def _jump_ratio(points, stats: ClipStats) -> np.ndarray:
    """(n,) the largest distance of a keypoint from the mean of its neighbours' (frames
    i - 1 and i + 1, both with it), in units of the clip's median of that distance plus
    1 % of the body length; 1 where a neighbour is missing. `points` may carry one frame
    more at either end (the neighbours); the ratio is of every row."""
    n = len(points[0])
    worst = np.full(n, np.nan)
    unit_px = _JUMP_FLOOR_BL * stats.length_px if np.isfinite(stats.length_px) else 0.5
    for p, med in zip(points, stats.jump_px):
        if np.isfinite(med):
            worst = np.fmax(worst, _neighbour_distance(p) / (med + unit_px))
    return np.where(np.isfinite(worst), np.maximum(worst, 1e-3), 1.0)


def _abs_log_ratio(values, reference: float) -> np.ndarray:
    ok = np.isfinite(values) & (values > 0)
    if not (np.isfinite(reference) and reference > 0):
        return np.zeros(len(values))
    return np.where(ok, np.abs(np.log(np.where(ok, values, 1.0) / reference)), 0.0)


def clip_stats(length_px, width_px, area_px, points, cut) -> ClipStats:
    """The `ClipStats` of a whole clip's arrays (as `quality_features` takes them)."""
    whole = ~np.asarray(cut, bool)
    points = [np.asarray(p, float) for p in points]
    length, width, area = (_median(np.asarray(a, float)[whole]) for a in (length_px, width_px, area_px))
    reach = tuple(_median(d) for d in _reaches(points))
    spread = _spread_pct(points, length, reach)
    measured = whole & np.isfinite(np.hstack(points)).all(axis=1)
    return ClipStats(length, width, area, tuple(_median(_neighbour_distance(p)) for p in points), reach,
                     _median(spread[measured]) if measured.any() else 0.0)


def quality_features(detection, length_px, width_px, area_px, points, cut, stats: ClipStats | None = None,
                     neighbours: tuple = (0, 0)) -> pd.DataFrame:
    """The per-frame numbers `calibrated_quality` maps (see the module's docstring).

    Parameters
    ----------
    detection : ndarray of shape (n,)
        The tracker's per-frame score in [0, 1] (NaN or 0 without a fish).
    length_px, width_px, area_px : ndarray of shape (n,)
        Body length, width and area per frame (NaN where unknown).
    points : sequence of ndarray of shape (n, 2)
        The frame's reported head, mid and tail (NaN where not reported).
    cut : ndarray of shape (n,), bool
        Frames with the fish cut by the frame's edge.
    stats : ClipStats, optional
        The clip's medians (default: `clip_stats` of these arrays, a whole clip).
    neighbours : (int, int)
        Rows before and after the frames wanted that are there as the first and last
        rows' neighbours only (a block of a longer clip); no features are given for them.
    """
    cut = np.asarray(cut, bool)
    points = [np.asarray(p, float) for p in points]
    stats = clip_stats(length_px, width_px, area_px, points, cut) if stats is None else stats
    jump = _jump_ratio(points, stats)
    keep = slice(neighbours[0], len(cut) - neighbours[1])
    cut, points, jump = cut[keep], [p[keep] for p in points], jump[keep]
    detection, length_px, width_px, area_px = (np.asarray(a, float)[keep]
                                               for a in (detection, length_px, width_px, area_px))
    length_dev = _abs_log_ratio(length_px, stats.length_px)
    # a cut fish is shorter and smaller than the whole one: only too long (or large) counts
    length_dev[cut & np.isfinite(length_px) & (length_px < stats.length_px)] = 0.0
    area_dev = _abs_log_ratio(area_px, stats.area_px)
    area_dev[cut & np.isfinite(area_px) & (area_px < stats.area_px)] = 0.0
    return pd.DataFrame({
        "detection": np.clip(np.nan_to_num(detection), 0.0, 1.0),
        "length_dev": length_dev, "width_dev": _abs_log_ratio(width_px, stats.width_px), "area_dev": area_dev,
        "jump": jump,
        "spread_pct": np.where(cut, 0.0, _spread_pct(points, stats.length_px, stats.reach_px)),
        "clip_spread_pct": np.full(len(cut), stats.spread_pct),
        "cut": cut.astype(float),
    })


def calibrated_quality(features: pd.DataFrame) -> np.ndarray:
    """(n,) quality in [0, 1] from `quality_features` (`QUALITY_COEFFICIENTS`); 0 where
    ``detection`` is 0 (no fish), at most `EDGE_MAX_QUALITY` for a cut fish."""
    c0, c1, c2, c3, c4, c5, c6, c7 = QUALITY_COEFFICIENTS
    det = features["detection"].to_numpy(float)
    z = (c0 + c1 * np.log(np.maximum(det, 1e-6)) - c2 * features["length_dev"].to_numpy(float)
         - c3 * features["width_dev"].to_numpy(float) - c4 * features["area_dev"].to_numpy(float)
         - c5 * np.log(np.maximum(features["jump"].to_numpy(float), 1.0))
         - c6 * np.log1p(features["spread_pct"].to_numpy(float))
         - c7 * np.log1p(features["clip_spread_pct"].to_numpy(float)))
    q = 1.0 / (1.0 + np.exp(-z))
    q = np.where(features["cut"].to_numpy(float) > 0, np.minimum(q, EDGE_MAX_QUALITY), q)
    return np.where(det > 0, q, 0.0)


def frame_quality(detection, length_px, width_px, area_px, points, cut) -> np.ndarray:
    """(n,) the calibrated quality of each frame: `calibrated_quality` of `quality_features`."""
    return calibrated_quality(quality_features(detection, length_px, width_px, area_px, points, cut))


# -- a clip given block by block ---------------------------------------------------------------
# a block's row as spilled: frame, time_s, head/mid/tail x y, width, detection, length, area, cut
_POINTS, _WIDTH, _DETECTION, _LENGTH, _AREA, _CUT = slice(2, 8), 8, 9, 10, 11, 12


def _spilled_stats(rows, chunks) -> ClipStats:
    """`clip_stats` of the spilled rows, read chunk by chunk (exact medians, `streaming_median`)."""
    def blocks(values):
        return lambda: (values(rows[max(0, a - 1):min(len(rows), b + 1)], a - max(0, a - 1), b - a)
                        for a, b in chunks)

    def own(fn):  # the chunk's own rows of `fn` of its rows and their neighbours
        return lambda block, first, n: fn(block)[first:first + n]

    def points(block):
        return [block[:, _POINTS][:, 2 * k:2 * k + 2] for k in range(3)]

    def whole(column):
        return own(lambda block: np.where(block[:, _CUT] > 0, np.nan, block[:, column]))

    length, width, area = (streaming_median(blocks(whole(c))) for c in (_LENGTH, _WIDTH, _AREA))
    jump = tuple(streaming_median(blocks(own(lambda block, k=k: _neighbour_distance(points(block)[k]))))
                 for k in range(3))
    reach = tuple(streaming_median(blocks(own(lambda block, k=k: _reaches(points(block))[k]))) for k in range(2))

    def measured_spread(block):
        pts = points(block)
        measured = (block[:, _CUT] == 0) & np.isfinite(block[:, _POINTS]).all(axis=1)
        return np.where(measured, _spread_pct(pts, length, reach), np.nan)

    spread = streaming_median(blocks(own(measured_spread)))
    return ClipStats(length, width, area, jump, reach, spread if np.isfinite(spread) else 0.0)


def calibrated_blocks(blocks, size: int):
    """Points blocks with their calibrated ``quality``: `frame_quality` of the whole clip,
    though the clip comes block by block and is never held.

    `blocks` yields (points.csv rows, midlines array (n, M, 2), the rows' (detection,
    length_px, area_px, cut) arrays); the blocks are spilled to temporary files, the clip's
    medians found from them (`ClipStats`), and (rows, midlines) yielded again `size` rows
    at a time with ``quality`` set. Each block is read with one frame either side, the
    neighbours its first and last frames' ``jump`` needs.
    """
    rows = lines = template = None
    for df, mids, (detection, length, area, cut) in blocks:
        if rows is None:
            template = df.iloc[:0]
            rows = SpilledRows((13,), np.float64)
            lines = SpilledRows(mids.shape[1:], mids.dtype)
        rows.extend(np.column_stack([df["frame"].to_numpy(float), df["time_s"].to_numpy(float),
                                     df[list(POINT_COORDS)].to_numpy(float), df["width_px"].to_numpy(float),
                                     detection, length, area, np.asarray(cut, float)]))
        lines.extend(mids)
    if rows is None or not len(rows):
        if template is not None:
            yield template, np.zeros((0, *lines.row_shape), lines.dtype)
        return
    n = len(rows)
    chunks = [(a, min(a + size, n)) for a in range(0, n, size)]
    stats = _spilled_stats(rows, chunks)
    for a, b in chunks:
        lo, hi = max(0, a - 1), min(n, b + 1)
        block = rows[lo:hi]
        features = quality_features(block[:, _DETECTION], block[:, _LENGTH], block[:, _WIDTH], block[:, _AREA],
                                    [block[:, _POINTS][:, 2 * k:2 * k + 2] for k in range(3)], block[:, _CUT] > 0,
                                    stats, neighbours=(a - lo, hi - b))
        own = block[a - lo:a - lo + (b - a)]
        df = pd.DataFrame({"frame": own[:, 0].astype(template["frame"].dtype), "time_s": own[:, 1],
                           **{c: own[:, 2 + i] for i, c in enumerate(POINT_COORDS)},
                           "width_px": own[:, _WIDTH], "source": "auto",
                           "quality": np.clip(calibrated_quality(features), 0.0, 1.0)})
        yield df[list(template.columns)], lines[a:b]
