"""Which object is the fish: chosen once over frames sampled across the whole clip.

The streaming tracker (`fishtrack.points.tracker`) learns the fish's expected size and
contrast from what it follows, and what it follows first was, before this step, the
most massive component of the first frame. A large region that differs from the
background in the first frames (glare along the tank's edge, a wall, a probe touching
the fish) then set the size prior, and the real fish, far smaller, was refused in every
later frame. `acquire_fish` decides before the stream starts, from the frames sampled
for the background (spread over the whole clip):

1. the candidates of every sample frame (`fishtrack.points.segment.find_blobs` on its
   difference from the background, at the noise-based thresholds of the tracker's first
   frame);
2. those that cannot be the fish are set aside: larger than a plausible fish for the
   frame (longer than `_MAX_LENGTH_FRAC` of the frame's larger side or more than
   `_MAX_AREA_FRAC` of its area), or lying along the frame's edge (touching it along
   more than half of their own long side: a fish cut by the edge touches it across its
   width only);
3. each remaining candidate is scored as the most fish-like *consistent* object:
   ``log(1 + support)`` plus the mean fish-likeness of its matches (weighted by how well
   they match), where support sums, over the other sample frames, how well that frame's
   best match resembles it in area and contrast (an object seen at the same size in many
   frames across the clip, not a transient), and a candidate's fish-likeness is
   ``log(min(1, elongation / 2, 10 / elongation)) + 0.5 log(contrast) + 0.25 log(area)``
   (a fish is elongated, but not a rod: fish bodies have a sigma ratio of 3-8, a thin
   probe 20; it stands out from the water more than a shadow, a probe or a caustic);
4. the winner's matches give the expected area, length and contrast (medians) and, in
   each sample frame where it was matched, where the fish was (an anchor).

The tracker starts from these priors and never lets a detection far from them define
them (`_Tracker`), and at each anchored frame it re-acquires the fish there when it was
following something else, so a wrong choice lasts at most until the next sample frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fishtrack.points.segment import Background, blob_contrast, difference_image, find_blobs

__all__ = ["Acquisition", "acquire_fish"]

_MAX_LENGTH_FRAC = 0.9  # longer than this fraction of the frame's larger side: not a fish
_MAX_AREA_FRAC = 0.2  # more than this fraction of the frame's area: not a fish (a trout close up: 0.08)
_EDGE_RUN_FRAC = 0.5  # touching the edge along more than this fraction of its long side: the edge's
_MAX_ELONGATION = 10.0  # more elongated (second moments' sigma ratio) than a fish body: a rod, a rim
_MATCH_MIN = 0.35  # a sample frame's best match resembles the winner at least this much: an anchor
_MAX_CANDIDATES = 8


@dataclass
class Acquisition:
    """The fish chosen over the clip's sample frames.

    ``area_px``, ``length_px``, ``contrast``: medians over the frames where it was
    matched (NaN when nothing was chosen); ``anchors``: frame index -> ((x, y) centre px
    of the match there, its resemblance to the chosen candidate in (0, 1]);
    ``report``: counts for track.json.
    """

    area_px: float = float("nan")
    length_px: float = float("nan")
    contrast: float = float("nan")
    anchors: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)

    @property
    def found(self) -> bool:
        """Whether a fish was chosen."""
        return bool(np.isfinite(self.area_px))


def _edge_run_px(blob, frame_h: int, frame_w: int) -> float:
    """Length (px) of the longest stretch of `blob` on one of the frame's outermost rows or columns."""
    m = blob.mask.astype(bool)
    h, w = m.shape
    runs = [0.0]
    if blob.x0 <= 0:
        runs.append(float(m[:, 0].sum()))
    if blob.y0 <= 0:
        runs.append(float(m[0, :].sum()))
    if blob.x0 + w >= frame_w:
        runs.append(float(m[:, -1].sum()))
    if blob.y0 + h >= frame_h:
        runs.append(float(m[-1, :].sum()))
    return max(runs)


def _frame_candidates(frame, background: Background, high: float, low: float, min_area: float):
    """(features (k, 7): area, length, elongation, contrast, x, y, plausible; number set aside)."""
    H, W = frame.shape[:2]
    diff = difference_image(frame, background)
    rows, n_aside = [], 0
    for b in find_blobs(diff, high=high, low=low, min_area=int(min_area), frame_shape=(H, W),
                        max_blobs=_MAX_CANDIDATES):
        long_side = max(b.mask.shape)
        huge = b.length_px > _MAX_LENGTH_FRAC * max(H, W) or b.area > _MAX_AREA_FRAC * H * W
        along_edge = b.touches_border and _edge_run_px(b, H, W) > _EDGE_RUN_FRAC * long_side
        plausible = not (huge or along_edge)
        n_aside += int(not plausible)
        rows.append((b.area, b.length_px, b.elongation, blob_contrast(b, diff, (0, 0)), b.centroid[0],
                     b.centroid[1], float(plausible)))
    return np.array(rows, float).reshape(-1, 7), n_aside


def _padded(feats):
    """The sample frames' candidates in one (F, _MAX_CANDIDATES, 7) array, NaN where a frame has fewer."""
    pad = np.full((len(feats), _MAX_CANDIDATES, 7), np.nan)
    for j, f in enumerate(feats):
        pad[j, :len(f)] = f[:_MAX_CANDIDATES]
    return pad


def _resemblance(cands, pad) -> np.ndarray:
    """(P, F, K) how alike each candidate of `cands` (P, 7) and each plausible one of `pad`
    are, in (0, 1] (0 for the implausible and empty slots): by area and contrast."""
    with np.errstate(invalid="ignore", divide="ignore"):
        d_area = np.abs(np.log(pad[None, :, :, 0] / cands[:, None, None, 0]))
        d_contrast = np.abs(np.log(np.maximum(pad[None, :, :, 3], 1e-6) / np.maximum(cands[:, None, None, 3], 1e-6)))
        r = np.exp(-d_area / 0.3 - d_contrast / 0.6)
    return np.where(pad[None, :, :, 6] > 0, np.nan_to_num(r), 0.0)


def _fish_likeness(c) -> float:
    """A candidate's shape, contrast and size score (see the module's docstring)."""
    elongation = c[2]
    shape = math.log(min(1.0, elongation / 2.0, _MAX_ELONGATION / elongation))
    return shape + 0.5 * math.log(max(c[3], 1e-6)) + 0.25 * math.log(c[0])


def _scores(cands, frame_of, pad, likeness):
    """(score (P,), best match row (P, F), its resemblance (P, F)) of the candidates `cands`
    (P, 7), of the sample frames `frame_of` (P,): ``log(1 + support)`` (the best matches'
    resemblance summed over the other frames) plus the mean fish-likeness of the matches
    of at least `_MATCH_MIN`, weighted by their resemblance (the object's likeness, not
    one frame's: a single merge with a distractor is not scored on its own shape)."""
    r = _resemblance(cands, pad)
    best_k = np.argmax(r, axis=2)
    best_r = np.take_along_axis(r, best_k[..., None], axis=2)[..., 0]
    support = best_r.sum(axis=1) - best_r[np.arange(len(cands)), frame_of]
    weights = np.where(best_r >= _MATCH_MIN, best_r, 0.0)
    values = likeness[np.arange(pad.shape[0])[None, :], best_k]
    with np.errstate(invalid="ignore"):
        mean_likeness = np.where(weights.sum(axis=1) > 0, (np.nan_to_num(values) * weights).sum(axis=1)
                                 / np.maximum(weights.sum(axis=1), 1e-12), -np.inf)
    return np.log1p(support) + mean_likeness, best_k, best_r


def acquire_fish(samples, background: Background, *, high: float, low: float, min_area: float,
                 indices=None) -> Acquisition:
    """The most fish-like consistent object over `samples` (see the module's docstring).

    Parameters
    ----------
    samples : array_like of shape (K, H, W[, 3]), uint8
        Frames spread over the clip (the background's samples).
    background : Background
    high, low : float
        Hysteresis thresholds (levels) of the candidates.
    min_area : float
        Smallest candidate, px.
    indices : sequence of int, optional
        The samples' frame indices (for the anchors); without them, no anchors.

    Returns
    -------
    Acquisition (``found`` False when no sample frame holds a plausible candidate)
    """
    feats, n_aside = [], 0
    for frame in samples:
        f, aside = _frame_candidates(frame, background, high, low, min_area)
        feats.append(f)
        n_aside += aside
    report = {"n_sample_frames": len(feats), "n_candidates": int(sum(len(f) for f in feats)),
              "n_set_aside_large_or_along_edge": int(n_aside)}
    pad = _padded(feats)
    plausible = pad[:, :, 6] > 0
    if not plausible.any():
        return Acquisition(report=dict(report, chosen=None))
    likeness = np.full(plausible.shape, np.nan)
    for j, k in zip(*np.nonzero(np.isfinite(pad[:, :, 0]))):
        likeness[j, k] = _fish_likeness(pad[j, k])
    frame_of, slot = np.nonzero(plausible)
    score, best_k, best_r = _scores(pad[frame_of, slot], frame_of, pad, likeness)
    winner = int(np.argmax(score))
    rows = [(j, int(best_k[winner, j]), float(best_r[winner, j])) for j in range(len(feats))
            if best_r[winner, j] >= _MATCH_MIN]
    matched = np.array([pad[j, k] for j, k, _ in rows])
    anchors = {}
    if indices is not None:
        anchors = {int(indices[j]): ((float(pad[j, k, 4]), float(pad[j, k, 5])), r) for j, k, r in rows}
    area, length, contrast = (float(np.median(matched[:, c])) for c in (0, 1, 3))
    report["chosen"] = {"area_px": round(area, 1), "length_px": round(length, 1), "contrast": round(contrast, 2),
                        "n_sample_frames_matched": len(rows)}
    return Acquisition(area_px=area, length_px=length, contrast=contrast, anchors=anchors, report=report)
