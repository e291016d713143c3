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

import numpy as np
import pandas as pd

from fishtrack.schema import LOW_QUALITY

__all__ = ["QUALITY_FEATURES", "QUALITY_COEFFICIENTS", "EDGE_MAX_QUALITY", "quality_features", "calibrated_quality",
           "frame_quality"]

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


def _jump_ratio(points, length_px: float) -> np.ndarray:
    """(n,) the largest distance of a keypoint from the mean of its neighbours' (frames
    i - 1 and i + 1, both with it), in units of the clip's median of that distance plus
    1 % of the body length; 1 where a neighbour is missing."""
    n = len(points[0])
    worst = np.full(n, np.nan)
    unit_px = _JUMP_FLOOR_BL * length_px if np.isfinite(length_px) else 0.5
    for p in points:
        r = np.full(n, np.nan)
        if n >= 3:
            r[1:-1] = np.hypot(*(p[1:-1] - 0.5 * (p[:-2] + p[2:])).T)
        ok = np.isfinite(r)
        if ok.any():
            r = r / (np.median(r[ok]) + unit_px)
            worst = np.fmax(worst, r)
    return np.where(np.isfinite(worst), np.maximum(worst, 1e-3), 1.0)


def _abs_log_ratio(values, reference: float) -> np.ndarray:
    ok = np.isfinite(values) & (values > 0)
    if not (np.isfinite(reference) and reference > 0):
        return np.zeros(len(values))
    return np.where(ok, np.abs(np.log(np.where(ok, values, 1.0) / reference)), 0.0)


def _spread_px(points) -> np.ndarray:
    """(n,) |head-mid distance - its clip median| + |mid-tail distance - its median|, px
    (0 where a point is missing)."""
    head, mid, tail = points
    total = np.zeros(len(head))
    for a, b in ((head, mid), (mid, tail)):
        d = np.hypot(*(a - b).T)
        ok = np.isfinite(d)
        if ok.any():
            total += np.where(ok, np.abs(d - np.median(d[ok])), 0.0)
    return total


def quality_features(detection, length_px, width_px, area_px, points, cut) -> pd.DataFrame:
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
    """
    cut = np.asarray(cut, bool)
    whole = ~cut
    medians = [np.nanmedian(a[whole]) if np.isfinite(a[whole]).any() else np.nan
               for a in (length_px, width_px, area_px)]
    length_dev = _abs_log_ratio(length_px, medians[0])
    # a cut fish is shorter and smaller than the whole one: only too long (or large) counts
    short = cut & np.isfinite(length_px) & (length_px < medians[0])
    length_dev[short] = 0.0
    area_dev = _abs_log_ratio(area_px, medians[2])
    area_dev[cut & np.isfinite(area_px) & (area_px < medians[2])] = 0.0
    points = [np.asarray(p, float) for p in points]
    spread = 100.0 * _spread_px(points) / (medians[0] if np.isfinite(medians[0]) and medians[0] > 0 else 100.0)
    measured = whole & np.isfinite(np.hstack(points)).all(axis=1)
    clip_spread = float(np.median(spread[measured])) if measured.any() else 0.0
    return pd.DataFrame({
        "detection": np.clip(np.nan_to_num(np.asarray(detection, float)), 0.0, 1.0),
        "length_dev": length_dev, "width_dev": _abs_log_ratio(width_px, medians[1]), "area_dev": area_dev,
        "jump": _jump_ratio(points, medians[0]),
        "spread_pct": np.where(cut, 0.0, spread), "clip_spread_pct": np.full(len(cut), clip_spread),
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
