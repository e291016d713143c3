"""Automatic head / mid / tail points, head-tail identity and quality.

`detect_points` streams frames once: the first `TrackConfig.warmup_frames` are buffered
to build the background (`fishtrack.points.segment.estimate_background`), then every frame is
segmented inside a window around the predicted fish (the whole frame when the fish is
lost), its midline measured (the compiled steps behind `fishtrack.points.segment.find_blobs` and
`fishtrack.points.segment.measure_midline`, called directly: `_Tracker.observe`), and a few
numbers and the midline per frame are kept (`Observations`). Memory is the warm-up
buffer and a few hundred bytes a frame.

Head-tail identity is decided once for the whole clip, not frame by frame:

1. the two ends of consecutive frames are matched by distance (a slow 180 degree turn
   is followed end by end);
2. each frame gives log-odds that end A is the head, from shape (the head end is
   blunter and wider, the widest section is in the front half) and from motion (fish
   swim head-first: the centre moves along tail -> head);
3. a two-state Viterbi pass over the clip, with a cost for changing identity between
   frames (`TrackConfig.flip_cost`, lowered only where the end matching itself is
   ambiguous, e.g. after a gap), chooses the consistent labelling. A single ambiguous
   frame cannot flip the rest of the clip.

Frames without a plausible fish (absent, lost, or touching the frame border so that one
end may be cut off) get NaN points and quality 0; the run goes on.

Departure from the 2007 script: the script had a person click head, tail and body width
in every frame (Appendix D); this replaces the clicks, with the same definitions.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np
import pandas as pd

from fishtrack.config import TrackConfig
from fishtrack.points import _kernels as K
from fishtrack.points.acquire import Acquisition, acquire_fish
from fishtrack.points.quality import EDGE_MAX_QUALITY, calibrated_blocks
from fishtrack.points.segment import Background, choose_background, difference_image, frame_background, frame_shift
from fishtrack.points.spill import SpilledMidlines, SpilledRows
from fishtrack.points.streaming import StreamingHeadTail, streaming_median
from fishtrack.schema import POINT_COLUMNS
from fishtrack.video.sampling import spread_indices

__all__ = ["detect_points", "observe_frames", "points_from_observations", "resolve_head_tail", "Observations",
           "TrackDiagnostics", "MISSING_REASONS", "Midlines", "N_MIDLINE_STATIONS"]

#: stations of the midlines handed out (`Midlines`): every 5 % of the tracked length
N_MIDLINE_STATIONS = 21

#: Why a frame has no point (the code kept per frame in `Observations.reasons`; 0: it has one).
MISSING_REASONS = ("found", "no candidate", "implausible", "no midline", "cut by the edge", "implausible length",
                   "damaged")
_NO_CANDIDATE, _IMPLAUSIBLE, _NO_MIDLINE, _EDGE, _BAD_LENGTH, _DAMAGED = range(1, 7)
_PRIOR_AREA_RANGE = (0.35, 2.8)  # a detection this far from the acquired area is not the fish


class TrackDiagnostics(dict):
    """What the tracker did (background method, polarity, frames missing, ...)."""


@dataclass(frozen=True)
class Midlines:
    """Each frame's tracked midline, snout first, for the body wave (midlines.csv).

    ``frame`` (n,) int64, the frames of points.csv; ``xy_px`` (n, S, 2) float32, the
    midline at S stations evenly spaced in arc length from the snout end (station 0) to
    the tail tip (station S - 1), pixels. NaN rows for frames without a fish and for a
    fish cut by the frame's edge (its visible part's stations would sit at other places
    along the body).
    """

    frame: np.ndarray
    xy_px: np.ndarray


_MAX_BLOBS = 8  # candidates considered a frame (`fishtrack.points.segment.find_blobs`' default)
_CONTRAST_QUANTILE = 0.6  # the fish's contrast: this quantile of its blurred difference
_FAINT_HOLE_LEVEL = 0.5  # membership under which a hole inside the outline is raised for the chords


def _blur(diff):
    return cv2.GaussianBlur(diff, (0, 0), 0.8)


class _RunningMedian:
    """Median of the last `size` values added, from a sorted copy kept by bisection (the
    tracker updates three of these every frame; sorting them anew cost 10 us)."""

    def __init__(self, size: int):
        self.recent = deque(maxlen=size)
        self.ordered = []

    def add(self, value: float) -> float:
        """Add `value` (dropping the oldest when full); the median of the values now held."""
        if len(self.recent) == self.recent.maxlen:
            del self.ordered[bisect.bisect_left(self.ordered, self.recent[0])]
        self.recent.append(value)
        bisect.insort(self.ordered, value)
        v, n = self.ordered, len(self.ordered)
        return float(v[n // 2]) if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2


class Observations:
    """The per-frame measurements of `observe_frames`, as columns.

    ``frames`` (n,) int64 frame indices; ``found`` (n,) bool, whether a fish was
    measured; ``values`` (n, len(FIELDS)) float64, NaN in rows without a fish;
    ``midlines`` (n, M, 2) float32, each frame's midline from end A to end B. A few
    hundred bytes a frame; ``reasons`` (n,) int8 why a frame has no fish
    (`MISSING_REASONS`). Per-frame dicts of small arrays had cost ten times that,
    most of the memory a long clip grew by. The first 18 fields are written by the
    midline kernel (`fishtrack.points._kernels.midline_into`), in its order. ``touches``
    is 1 when the fish's mask reaches the frame's edge; then ``cut_a``, ``cut_b`` and
    ``cut_mid`` are 1 for end A, end B and the widest section when they are not wholly
    in view (`_cut_by_edge`), else 0.
    """

    FIELDS = (("end_a", 2), ("end_b", 2), ("axis_a", 2), ("axis_b", 2), ("mid", 2), ("strict_a", 2),
              ("strict_b", 2), ("width", 1), ("s_mid", 1), ("length", 1), ("evidence", 1), ("centre", 2),
              ("touches", 1), ("quality", 1), ("area", 1), ("cut_a", 1), ("cut_b", 1), ("cut_mid", 1))
    COLUMNS = {}  # name -> column (a number) or columns (a slice, for x and y) of `values`
    N_VALUES = 0
    for _name, _width in FIELDS:
        COLUMNS[_name] = slice(N_VALUES, N_VALUES + _width) if _width > 1 else N_VALUES
        N_VALUES += _width
    del _name, _width
    ARRAYS = ("frames", "found", "values", "midlines", "reasons")

    def __init__(self, n_midline_points: int, capacity: int = 1024, *, spill: bool = False):
        self.n = 0
        # spill: every row waits on disk, a block at a time in memory (a long clip's memory)
        self.spilled = bool(spill)
        if spill:
            self.frames, self.found = SpilledRows((), np.int64), SpilledRows((), bool)
            self.values, self.reasons = SpilledRows((self.N_VALUES,)), SpilledRows((), np.int8)
            self.midlines = SpilledMidlines(n_midline_points)
            return
        self.frames = np.empty(capacity, np.int64)
        self.found = np.zeros(capacity, bool)
        self.values = np.empty((capacity, self.N_VALUES))
        self.midlines = np.empty((capacity, n_midline_points, 2), np.float32)
        self.reasons = np.zeros(capacity, np.int8)  # `MISSING_REASONS` code of each frame

    def __len__(self):
        return self.n

    def slot(self):
        """(values row, midline) of the next frame, to be written in place, then kept
        by `commit` (or overwritten by the next frame's)."""
        if self.spilled:
            return self.values.next_row(), self.midlines.next_row()
        if self.n == len(self.frames):
            grown = len(self.frames) * 2
            for name in self.ARRAYS:
                old = getattr(self, name)
                new = np.zeros((grown,) + old.shape[1:], old.dtype)
                new[:self.n] = old[:self.n]
                setattr(self, name, new)
        return self.values[self.n], self.midlines[self.n]

    def commit(self, frame_idx: int, found: bool, reason: int = 0):
        """Keep the slot's row as frame `frame_idx`'s (NaN values when not `found`, for
        the `MISSING_REASONS` code `reason`)."""
        if self.spilled:
            if not found:
                self.values.next_row()[:] = np.nan
            for name, value in (("frames", frame_idx), ("found", found), ("reasons", 0 if found else reason)):
                getattr(self, name).set_next(value)
            for name in self.ARRAYS:
                getattr(self, name).commit()
            self.n += 1
            return
        self.frames[self.n] = frame_idx
        self.found[self.n] = found
        self.reasons[self.n] = 0 if found else reason
        if not found:
            self.values[self.n] = np.nan
        self.n += 1

    def extend(self, arrays: dict) -> None:
        """Append rows given as arrays by name (`ARRAYS`; e.g. a checkpoint's part)."""
        k = len(arrays["frames"])
        if self.spilled:
            for name in self.ARRAYS:
                getattr(self, name).extend(arrays[name])
        else:
            for name in self.ARRAYS:
                old = getattr(self, name)
                new = np.zeros((self.n + k,) + old.shape[1:], old.dtype)
                new[:self.n], new[self.n:] = old[:self.n], arrays[name]
                setattr(self, name, new)
        self.n += k

    def rows(self, first: int, stop: int, names=ARRAYS) -> Observations:
        """Rows first..stop-1 as an Observations of their own, in memory (only the arrays
        `names`; the others None)."""
        out = Observations.__new__(Observations)
        out.n, out.spilled = max(0, stop - first), False
        for name in self.ARRAYS:
            setattr(out, name, np.asarray(getattr(self, name)[first:stop]).copy() if name in names else None)
        return out

    def trimmed(self) -> Observations:
        """The same rows in arrays of their own length (to send to another process)."""
        return self.rows(0, self.n)

    @classmethod
    def concatenate(cls, parts) -> Observations:
        """The rows of `parts`, in order (chunks of one clip)."""
        out = cls.__new__(cls)
        out.n, out.spilled = sum(p.n for p in parts), False
        for name in cls.ARRAYS:
            setattr(out, name, np.concatenate([getattr(p, name)[:p.n] for p in parts]))
        return out

    def get(self, name: str) -> np.ndarray:
        """A copy of one field over the kept rows: (n, 2) for points, (n,) for numbers."""
        return np.asarray(self.values[:self.n])[:, self.COLUMNS[name]].copy()


class _Tracker:
    def __init__(self, background: Background, config: TrackConfig, frame_shape, acquisition=None):
        self.bg = background
        self.cfg = config
        self.H, self.W = frame_shape[:2]
        self.areas, self.lengths, self.contrasts = _RunningMedian(25), _RunningMedian(25), _RunningMedian(25)
        self.whole_lengths = _RunningMedian(25)  # of the fish clear of the frame's edge
        self.whole_length0 = 0.0
        self.last_centre = None  # (x, y) px
        self.last_bbox = None
        self.velocity = (0.0, 0.0)  # px a frame
        self.misses = 0
        self.reach_bl = 1.0  # the motion prior's reach to this frame, body lengths (`set_gap`)
        self.steps_bl = _RunningMedian(9)  # the fish's recent moves between frames, body lengths
        self.step_bl0 = 0.0
        self._last_idx = None
        self.n_since_update = 0
        c = self.cfg
        self._outline_fraction = float(c.outline_fraction)
        self._n_points = int(c.n_midline_points)
        self._min_area = float(c.min_area_px)
        self.reason = 0  # why the last frame observed has no fish (`MISSING_REASONS`)
        self.last_contrast = float("nan")
        self.prior = acquisition if acquisition is not None and acquisition.found else None

    # expected fish: running medians, refreshed when a detection is added
    area0 = length0 = contrast0 = None

    def _remember(self, area, length, contrast):
        self.area0 = self.areas.add(area)
        self.length0 = self.lengths.add(length)
        self.contrast0 = self.contrasts.add(contrast)

    def thresholds(self, contrast=None):
        c = self.cfg
        noise = self.bg.noise
        contrast = contrast if contrast is not None else self.contrast0
        high = c.high_sigma * noise
        low = c.low_sigma * noise
        if contrast is not None:
            high = max(high, c.high_fraction * contrast)
            low = max(low, c.low_fraction * contrast)
        return high, min(low, high)

    def set_gap(self, frame_idx: int, fps: float) -> None:
        """The motion prior's reach to frame `frame_idx` (`reach_bl`): one body length, or
        as far as the fish can swim since the last frame at `TrackConfig.max_speed_bl_per_s`
        (frames of unknown rate, e.g. stills without ``fps``: up to a second apart), or
        twice its recent moves between frames; video at tens of frames a second keeps 1."""
        gap = 1 if self._last_idx is None else max(1, int(frame_idx) - self._last_idx)
        self._last_idx = int(frame_idx)
        gap_s = gap / fps if fps and math.isfinite(fps) and fps > 0 else 1.0
        by_time = float(self.cfg.max_speed_bl_per_s) * gap_s
        self.reach_bl = max(1.0, by_time, 2.0 * self.step_bl0)

    def _roi(self):
        if self.last_bbox is None or self.misses > 0 or self.length0 is None:
            return None
        x0, y0, x1, y1 = self.last_bbox
        cx, cy = self.velocity
        m = (self.cfg.roi_margin_bl + self.reach_bl - 1.0) * self.length0 + 8 + 2.0 * math.hypot(cx, cy)
        return (max(0, math.floor(x0 - m + min(cx, 0))), max(0, math.floor(y0 - m + min(cy, 0))),
                min(self.W, math.ceil(x1 + m + max(cx, 0))), min(self.H, math.ceil(y1 + m + max(cy, 0))))

    def observe(self, frame, values, line) -> bool:
        """Measure one frame into `values` and `line` (a slot of `Observations`): whether
        a plausible fish was found.

        The search window is the predicted fish's box grown by `roi_margin_bl` body
        lengths (the whole frame when the fish was lost). In it, one compiled call
        (`fishtrack.points._kernels.select_fish`) finds the components, chooses the fish by
        plausibility (size against the running median, distance from the predicted
        centre) and makes its images: its contrast (60th percentile of the blurred
        difference: the body, not its darkest spots); the membership, the difference
        over the contrast, 0 beyond 2 px of the blob (nearby objects would bias the
        chords); the outline from a body-level threshold, not the low grow one
        (caustics touching the fish must not become protrusions; faint fins stay in the
        membership for the tip rays), filled, its holes (highlights) raised for the
        chords. The midline kernel then follows a faint tail beyond the mask in the
        unmasked difference, over the box grown for it.
        """
        if self.bg.method == "per-frame":  # no background could be learned: the frame's own water
            self.bg = frame_background(frame, self.bg)
        _, low = self.thresholds()
        selected = self._select(frame)
        if selected is None:
            return self._miss(self.reason)
        window, diff, diffb, blob, boxes, memb, body, solid, chord_memb = selected
        bx0, by0, bw, bh, area, cx, cy, _, blob_contrast = blob.tolist()
        bx0, by0, bw, bh = int(bx0), int(by0), int(bw), int(bh)
        touches = bx0 <= 0 or by0 <= 0 or bx0 + bw >= self.W or by0 + bh >= self.H
        if not self._near_prior(area, touches):
            return self._miss(_IMPLAUSIBLE)
        cx0, cy0, _, _, wx0, wy0, wx1, wy1 = boxes.tolist()
        contrast = max(blob_contrast, 1e-6)
        cs, _ = cv2.findContours(body, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not cs:
            return self._miss(_NO_MIDLINE)
        # a tip ray has left the fish when the profile falls into the noise
        noise = self.bg.noise
        outline = cs[0] if len(cs) == 1 else max(cs, key=cv2.contourArea)
        ox, oy = float(window[0] + cx0), float(window[1] + cy0)
        images = (memb, chord_memb, diff, float(contrast), (wx0, wy0, wx1, wy1), (cx0, cy0), self._n_points, 2,
                  float(max(0.1, 2.0 * noise / contrast)), float(max(0.1, 1.6 * noise / contrast)), solid, ox, oy)
        ok = K.midline_into(values, line, outline, *images)
        if not ok:
            return self._miss(_NO_MIDLINE)
        # cut by the frame's border (`touches`): the blob (grown down to the low
        # threshold, so a faint fin leaving first counts) has pixels on the frame's
        # outermost rows or columns. Within a pixel of them is not enough: a snout 2 px
        # inside is whole
        length_seen = float(values[_LENGTH])
        if touches and not self.cfg.refuse_at_border:
            self._remeasure_cut(values, line, outline, images, ox, oy, length_seen)
        # history (the same as when the frame is refused at the border)
        plausible_first = self.area0 is None
        self._remember(area, length_seen, blob_contrast)
        if not touches:
            self.whole_length0 = self.whole_lengths.add(length_seen)
        if self.last_centre is not None and self.misses == 0 and self.length0:
            self.step_bl0 = self.steps_bl.add(math.hypot(cx - self.last_centre[0], cy - self.last_centre[1])
                                              / self.length0)
        if self.last_centre is not None and self.misses == 0:
            self.velocity = (0.5 * self.velocity[0] + 0.5 * (cx - self.last_centre[0]),
                             0.5 * self.velocity[1] + 0.5 * (cy - self.last_centre[1]))
        else:
            self.velocity = (0.0, 0.0)
        self.last_centre = (cx, cy)
        self.last_bbox = (bx0, by0, bx0 + bw, by0 + bh)
        self.last_contrast = blob_contrast
        self.misses = 0
        self.reason = 0
        self._maybe_update_background(frame, bx0, by0, bw, bh)
        q_area = math.exp(-abs(math.log(area / self.area0)))
        q_contrast = float(min(1.0, blob_contrast / (10 * noise)))
        values[_CENTRE_X], values[_CENTRE_Y] = cx, cy
        values[_TOUCHES] = 1.0 if touches else 0.0
        values[_CUT_A] = values[_CUT_B] = values[_CUT_MID] = 0.0
        if touches:
            contact = _edge_contact(diffb, float(low), window, (bx0, by0, bw, bh), self.H, self.W)
            values[_CUT_A], values[_CUT_B], values[_CUT_MID] = _cut_by_edge(values, contact)
        values[_QUALITY] = q_area * q_contrast * (0.7 if plausible_first else 1.0)
        values[_AREA] = area
        return True

    def _miss(self, reason: int) -> bool:
        self.misses += 1
        self.reason = reason
        return False

    def _near_prior(self, area: float, touches: bool) -> bool:
        """Whether a detection's area is within `_PRIOR_AREA_RANGE` of the fish acquired
        over the clip (always, without one): a region far larger (glare, a wall, a merge)
        or, clear of the edge, far smaller must not become the expected fish."""
        if self.prior is None:
            return True
        ratio = area / self.prior.area_px
        lo, hi = _PRIOR_AREA_RANGE
        return ratio < hi and (touches or ratio > lo)

    def resemblance(self) -> float:
        """How alike the last detection and the acquired fish are (area, contrast), in [0, 1]."""
        if self.prior is None or self.area0 is None or not np.isfinite(self.last_contrast):
            return 0.0
        return float(math.exp(-abs(math.log(self.areas.recent[-1] / self.prior.area_px)) / 0.3
                              - abs(math.log(max(self.last_contrast, 1e-6) / max(self.prior.contrast, 1e-6))) / 0.6))

    def expected_length(self) -> float:
        """The body length expected, px (the running median's, else the acquired fish's)."""
        return float(self.length0 if self.length0 is not None else self.prior.length_px)

    def reacquire_at(self, centre) -> None:
        """Forget the track followed: the next frame is searched around `centre` (x, y px)."""
        half = 0.5 * self.expected_length()
        self.last_centre = (float(centre[0]), float(centre[1]))
        self.last_bbox = (centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half)
        self.velocity = (0.0, 0.0)
        self.misses = 0

    def _select(self, frame):
        """The chosen fish's images in the search window, else in the whole frame; None if none.

        Returns ``(window, diff, diffb, blob, boxes, memb, body, solid, chord_memb)``, as
        `fishtrack.points._kernels.select_fish` gives them, with the window searched and
        the (blurred) difference image.
        """
        shift = None
        if self.bg.registration is not None:
            excl = None
            if self.last_bbox is not None and self.length0 is not None:
                m = 0.3 * self.length0 + 10
                x0, y0, x1, y1 = self.last_bbox
                excl = (x0 - m, y0 - m, x1 + m, y1 + m)
            shift = frame_shift(frame, self.bg, exclude=excl)
        if self.area0 is None and self.prior is not None:
            # the first expected size is the fish chosen over the whole clip's; the running
            # expectations start from the first detection, as without one
            area0, length0 = float(self.prior.area_px), float(self.prior.length_px)
        elif self.area0 is None:
            area0 = length0 = -1.0
        else:
            # distances from the prediction are judged in units of the reach
            area0, length0 = float(self.area0), float(self.length0) * self.reach_bl
        has_pred = self.last_centre is not None
        pred_x, pred_y = ((self.last_centre[0] + self.velocity[0], self.last_centre[1] + self.velocity[1])
                          if has_pred else (0.0, 0.0))
        high, low = self.thresholds()
        for attempt in (self._roi(), None):
            window = attempt if attempt is not None else (0, 0, self.W, self.H)
            diff = difference_image(frame, self.bg, window, shift=shift)
            diffb = _blur(diff)
            found, blob, boxes, memb, body, solid, chord_memb = K.select_fish(
                diff, diffb, float(low), float(high), self._min_area, window[0], window[1], self.H, self.W,
                area0, length0, float(pred_x), float(pred_y), has_pred, self.misses, _MAX_BLOBS,
                _CONTRAST_QUANTILE, self._outline_fraction, _FAINT_HOLE_LEVEL)
            if found:
                return window, diff, diffb, blob, boxes, memb, body, solid, chord_memb
        self.reason = _IMPLAUSIBLE if blob[0] > 0 else _NO_CANDIDATE
        return None

    def _remeasure_cut(self, values, line, outline, images, ox, oy, length_seen: float) -> None:
        """Measure a fish cut by the frame's edge again, its edge run replaced by a wedge.

        The outline's straight run along the edge belongs to one side or the other
        depending on where the end lands on it, and the sides, paired by arc length, then
        skew the midline (a fin lobe taken for the tail tip): measured again with that run
        replaced by a symmetric wedge beyond the edge, the tips' reach scaled by the whole
        fish's length. The first measurement stands when the second fails.
        """
        wedged = _wedge_cut(outline, ox, oy, self.H, self.W)
        if wedged is None:
            return
        kept, kept_line = values[:_KERNEL_VALUES].copy(), line.copy()
        if K.midline_into(values, line, wedged, *images, float(self.whole_length0)):
            values[_LENGTH] = length_seen  # the visible length, not the wedge's
        else:
            values[:_KERNEL_VALUES], line[:] = kept, kept_line

    def _maybe_update_background(self, frame, bx0, by0, bw, bh):
        c = self.cfg
        if c.background_update_every <= 0 or self.bg.registration is not None or self.bg.method == "per-frame":
            return
        self.n_since_update += 1
        if self.n_since_update < c.background_update_every:
            return
        self.n_since_update = 0
        img = self.bg.image
        if self.bg.is_color:
            f = frame.astype(np.float32) if frame.ndim == 3 else np.repeat(frame[..., None], 3, -1).astype(np.float32)
            dst = img
        else:
            # grey 8-bit as it is: accumulateWeighted converts one channel exactly (not three)
            f = np.ascontiguousarray(frame[..., 1]) if frame.ndim == 3 else frame
            dst = img[..., 0] if img.ndim == 3 else img
        # do not learn where anything currently differs (the fish and a margin, other movers)
        learn = cv2.compare(difference_image(frame, self.bg), float(self.thresholds()[1]), cv2.CMP_LE)
        grow = int(max(5, 0.3 * (self.length0 or 20)))
        learn[max(0, by0 - grow):by0 + bh + grow, max(0, bx0 - grow):bx0 + bw + grow] = 0
        if dst.base is not None and not dst.flags["C_CONTIGUOUS"]:
            return
        cv2.accumulateWeighted(f, dst, float(c.background_update_rate), mask=learn)


_LENGTH = Observations.COLUMNS["length"]
_KERNEL_VALUES = Observations.COLUMNS["evidence"] + 1  # the fields `K.midline_into` writes
_CENTRE_X, _CENTRE_Y = range(Observations.COLUMNS["centre"].start, Observations.COLUMNS["centre"].stop)
_TOUCHES, _QUALITY, _AREA = (Observations.COLUMNS[k] for k in ("touches", "quality", "area"))
_CUT_A, _CUT_B, _CUT_MID = (Observations.COLUMNS[k] for k in ("cut_a", "cut_b", "cut_mid"))
_EDGE_MIN_PX = 6.0  # an end or the widest section this close to the fish's pixels on the edge is cut
_EDGE_END_FRACTION = 0.5  # ...and an end within this fraction of the visible length of them
_EDGE_CUT_WIDTH = 0.9  # the widest section is cut when the fish is this wide (x width) at the edge


def _edge_contact(diffb, low, window, box, frame_h, frame_w) -> np.ndarray:
    """(k, 2) frame x, y of the fish's pixels on the frame's outermost rows and columns.

    The fish's blob is the hysteresis component of `diffb` (the window's blurred
    difference, at `window` in the frame) above `low`; its pixels on the edge lines are
    taken as those lines' pixels above `low` within the blob's box `box` (x0, y0, w, h in
    the frame). Another object in that box on the edge can only add points, which makes
    more of the fish count as cut, never less."""
    wx, wy = int(window[0]), int(window[1])
    bx0, by0, bw, bh = box
    x0, x1 = max(bx0, 0), min(bx0 + bw, frame_w)
    y0, y1 = max(by0, 0), min(by0 + bh, frame_h)
    pts = []
    for x_edge in {0, frame_w - 1}:
        if x0 <= x_edge < x1 and wx <= x_edge < wx + diffb.shape[1]:
            ys = np.flatnonzero(diffb[y0 - wy:y1 - wy, x_edge - wx] >= low) + y0
            pts.append(np.column_stack([np.full(len(ys), x_edge), ys]))
    for y_edge in {0, frame_h - 1}:
        if y0 <= y_edge < y1 and wy <= y_edge < wy + diffb.shape[0]:
            xs = np.flatnonzero(diffb[y_edge - wy, x0 - wx:x1 - wx] >= low) + x0
            pts.append(np.column_stack([xs, np.full(len(xs), y_edge)]))
    return np.concatenate(pts).astype(float) if pts else np.zeros((0, 2))


def _wedge_cut(outline, ox, oy, frame_h, frame_w):
    """`outline` (N, 1, 2) int32, at (ox, oy) in the frame, with each run of two or more
    points on the frame's outermost rows or columns replaced by a wedge beyond the edge:
    from the run's first point to an apex half the run's length out, perpendicular to
    the run, and back to its last point, at 1 px steps. Both sides of the body then gain
    the same length there. None when no point (or every point) is on the edge."""
    p = outline[:, 0, :].astype(float)
    fx, fy = p[:, 0] + ox, p[:, 1] + oy
    on = (fx <= 0) | (fy <= 0) | (fx >= frame_w - 1) | (fy >= frame_h - 1)
    if not on.any() or on.all():
        return None
    first = int(np.flatnonzero(~on)[0])
    p, on = np.roll(p, -first, axis=0), np.roll(on, -first)
    step = np.diff(np.concatenate([on, [False]]).astype(np.int8))
    starts, stops = np.flatnonzero(step == 1) + 1, np.flatnonzero(step == -1) + 1
    centre = p.mean(axis=0)
    parts, last = [], 0
    for a, b in zip(starts, stops):
        p0, p1 = p[a], p[b - 1]
        span = float(np.hypot(*(p1 - p0)))
        if b - a < 2 or span < 2:
            continue
        normal = np.array([-(p1 - p0)[1], (p1 - p0)[0]]) / span
        mid = 0.5 * (p0 + p1)
        if np.dot(normal, mid - centre) < 0:
            normal = -normal
        apex = mid + 0.5 * span * normal
        n_leg = max(2, int(math.ceil(0.75 * span)))
        leg = np.linspace(0.0, 1.0, n_leg, endpoint=False)[:, None]
        parts += [p[last:a], p0 + leg * (apex - p0), apex + leg * (p1 - apex)]
        last = b - 1
    if last == 0:
        return None
    parts.append(p[last:])
    return np.round(np.concatenate(parts)).astype(np.int32)[:, None, :]


def _cut_by_edge(values, contact) -> tuple[float, float, float]:
    """(end A cut, end B cut, widest section cut), each 1.0 or 0.0, for a fish whose
    mask reaches the frame's edge at the points `contact` (`_edge_contact`).

    An end is cut when its tip or its body-axis tip is within max(6 px, half the visible
    length) of a contact point: the cut end itself lies on the edge, and a faint caudal
    fin crossing the edge ahead of the body still puts the contact in the tail's half.
    The widest section is cut when `mid` is within max(6 px, the width there) of a
    contact point, or when the fish is at least 0.9 of that width wide at the edge (the
    body's widest part may then be out of view, and the widest chord measured in view is
    not it). Without contact points (none found above the threshold) all three are cut."""
    if not len(contact):
        return 1.0, 1.0, 1.0
    def dist(*cols):
        return min(float(np.min(np.hypot(contact[:, 0] - values[c.start], contact[:, 1] - values[c.start + 1])))
                   for c in cols)
    C = Observations.COLUMNS
    length, width = float(values[_LENGTH]), float(values[C["width"]])
    r_end = max(_EDGE_MIN_PX, _EDGE_END_FRACTION * length)
    cut_a = dist(C["end_a"], C["axis_a"]) < r_end
    cut_b = dist(C["end_b"], C["axis_b"]) < r_end
    extent = math.hypot(*(contact.max(axis=0) - contact.min(axis=0))) + 1.0
    cut_mid = (not width > 0) or dist(C["mid"]) < max(_EDGE_MIN_PX, width) or extent >= _EDGE_CUT_WIDTH * width
    return float(cut_a), float(cut_b), float(cut_mid)


def resolve_head_tail(end_a, end_b, centre, evidence, length, *, flip_cost=40.0, motion_weight=1.0,
                      hard_margin=0.5):
    """Consistent head-tail labelling for a whole clip.

    Parameters
    ----------
    end_a, end_b : ndarray of shape (N, 2)
        The two midline ends per frame (NaN rows for frames without a fish).
    centre : ndarray of shape (N, 2)
        The fish's centre per frame (for motion evidence).
    evidence : ndarray of shape (N,)
        Shape evidence that end A is the head (> 0) or end B (< 0).
    length : ndarray of shape (N,)
        Body length per frame, px.
    flip_cost : float
        Cost (nats) of changing identity between consecutive frames whose ends match
        only just (``margin`` up to `hard_margin`; scaled down with the margin).
    hard_margin : float
        Where the end matching between frames at most 3 apart is unambiguous (the
        crossed pairing is longer than the direct one by more than this many body
        lengths), identity cannot change at all: a swap between such frames is
        impossible, so only frames where the matching is ambiguous (C-starts, fast
        moves, gaps) can separate stretches with different labels.

    Returns
    -------
    head_is_a : ndarray of shape (N,), bool
        For each frame, whether end A (as given) is the head.
    """
    end_a = np.asarray(end_a, float)
    end_b = np.asarray(end_b, float)
    n = len(end_a)
    valid = np.isfinite(end_a).all(axis=1) & np.isfinite(end_b).all(axis=1)
    idx = np.flatnonzero(valid)
    head_is_a = np.ones(n, bool)
    if idx.size == 0:
        return head_is_a
    A = end_a.copy()
    B = end_b.copy()
    ev = np.asarray(evidence, float).copy()
    L = np.nanmedian(np.asarray(length, float)[idx])
    L = L if np.isfinite(L) and L > 0 else 1.0
    # 1. end matching between consecutive found frames (A and B swapped in place). Where
    # the crossed pairing is longer than the direct one by more than `hard_margin` body
    # lengths (about 2 when the fish barely moved, 0 when ambiguous) and the frames are
    # at most 3 apart, the flip cost is infinite: a swap there is physically impossible,
    # whatever the per-frame evidence says. A finite cost would let a stretch of
    # consistently misleading frames (per-frame evidence is strongly correlated in time,
    # not independent) buy a flip in the middle of the clip.
    centre = np.ascontiguousarray(centre, dtype=float)
    sparse = _sparse_moves(centre, idx, L)
    if sparse:
        # stills far apart (the fish moves about a body length or more between them): the
        # ends are matched on the body's orientation (its centre's move taken out), and
        # no match is certain (a fast turn between two stills can reverse it)
        A, B = A - centre, B - centre
        hard_margin = np.inf
    swapped, trans = K.match_ends(A, B, ev, idx, float(L), float(flip_cost), float(hard_margin))
    if sparse:
        A, B = A + centre, B + centre
    # 2. per-frame log-odds that A is the head: shape, and motion (fish swim head-first)
    lo_shape = np.clip(ev / 0.15, -3.0, 3.0)
    lo_motion = K.motion_log_odds(centre, A, B, idx, float(L))
    lo = lo_shape + motion_weight * lo_motion
    lo = lo[idx]
    # 3. Viterbi, states 0: A is head, 1: B is head
    cost0 = np.logaddexp(0, -lo)  # -log sigmoid(lo)
    cost1 = np.logaddexp(0, lo)
    a_head = K.viterbi_two_state(cost0, cost1, trans) == 0
    # back to the caller's A/B labels
    head_is_a[idx] = np.where(swapped[idx], ~a_head, a_head)
    return head_is_a


#: the median move between consecutive found frames, in body lengths, above which the
#: frames are stills far apart (video at tens of frames a second: a few hundredths)
_SPARSE_MOVE_BL = 0.25


def _sparse_moves(centre, idx, body_len: float) -> bool:
    """Whether the fish's centre moves more than `_SPARSE_MOVE_BL` body lengths between
    consecutive found frames `idx` (median over the clip)."""
    if idx.size < 2 or not np.isfinite(centre[idx]).all():
        return False
    moves = np.hypot(*np.diff(centre[idx], axis=0).T) / np.diff(idx)
    return bool(np.median(moves) > _SPARSE_MOVE_BL * body_len)


def eight_bit_scale(frame: np.ndarray) -> float:
    """The factor that takes a more-than-8-bit frame's 99.9th percentile to 255 (12-bit
    data in 16-bit containers included): one factor for the whole clip, set from its first
    selected frame. The thresholds are in 8-bit levels."""
    top = float(np.percentile(frame, 99.9))
    return 255.0 / top if top > 0 else 1.0


def to_uint8(image: np.ndarray, scale: float) -> np.ndarray:
    """`image` (a frame or a stack of them, more than 8 bits) times `scale`, in 8 bits."""
    return np.clip(np.asarray(image).astype(np.float32) * scale, 0, 255).astype(np.uint8)


def frames_as_uint8(frames, scale: float | None = None):
    """``(index, frame)`` in 8 bits: frames of more bits times `scale` (None: the first
    such frame's `eight_bit_scale`)."""
    for idx, frame in frames:
        if frame.dtype != np.uint8:
            if scale is None:
                scale = eight_bit_scale(frame)
            frame = to_uint8(frame, scale)
        yield idx, frame


def acquire(samples, background: Background, config: TrackConfig, indices=None) -> Acquisition | None:
    """The fish chosen over the background's samples (`fishtrack.points.acquire.acquire_fish`),
    at the thresholds of the tracker's first frame; None with ``config.acquire`` off."""
    if not config.acquire:
        return None
    noise = background.noise
    return acquire_fish(samples, background, high=config.high_sigma * noise, low=config.low_sigma * noise,
                        min_area=config.min_area_px, indices=indices)


def detect_points(frames, *, config: TrackConfig = TrackConfig(), fps: float = float("nan"),
                  diagnostics: dict | None = None, background_frames=None, damaged=None, resume=None,
                  on_checkpoint=None, midlines: list | None = None, background_indices=None,
                  sink=None) -> pd.DataFrame:
    """Head, mid and tail points of one fish in every frame.

    Parameters
    ----------
    frames : iterable of (frame_idx, ndarray of shape (H, W, 3) or (H, W), uint8)
        Frames in increasing order (e.g. `fishtrack.video.reader.Video.iter_frames`), read
        once.
    config : TrackConfig
    fps : float
        Frame rate, for ``time_s = frame / fps`` (NaN when unknown).
    background_frames : array_like of shape (K, H, W[, 3]), optional
        Frames sampled across the whole clip for the background (what
        `fishtrack.app.pipeline.track_points` passes). Without them the first
        ``config.warmup_frames`` frames are buffered and used.
    diagnostics : dict, optional
        Filled with what the tracker did: background method, polarity, noise,
        ``n_frames``, ``n_frames_missing``, ``n_frames_border`` (refused because the
        fish touched the border).
    damaged : container of int, optional
        Frame indices whose data is damaged (e.g. `fishtrack.video.reader.Video.damaged_frames`,
        filled as the frames are read): NaN points and quality 0, never tracked.
    midlines : list, optional
        Appended with the frames' `Midlines` (the tracked midline, snout first).
    resume : fishtrack.points.resume.ResumeState, optional
        Go on from a checkpoint: `frames` start at its ``next_frame``; the background and
        the tracker's state are the checkpoint's (`background_frames` is not used).
    on_checkpoint : callable, optional
        Called after every frame (`observe_frames`), e.g. a `fishtrack.points.resume.Checkpointer`.
    background_indices : sequence of int, optional
        The frame indices of `background_frames`: where the fish chosen over them
        (`acquire`) was is then checked against what the tracker follows.
    sink : callable, optional
        ``sink(points, midlines)`` for each block of frames done, in order
        (`points_from_observations`); the table returned is then empty.

    Returns
    -------
    DataFrame with the points.csv columns (`fishtrack.schema.POINT_COLUMNS`), one row
    per frame; ``source`` = 'auto', NaN points and quality 0 where no fish was found.
    """
    it = frames_as_uint8(iter(frames))
    diag = diagnostics if diagnostics is not None else {}
    if resume is not None:
        obs, n_border = observe_frames(it, None, config, None, damaged=damaged, resume=resume,
                                       on_checkpoint=on_checkpoint, fps=fps)
        return points_from_observations(obs, background=resume.tracker.bg, config=config, fps=fps,
                                        n_border=n_border, diagnostics=diag, midlines=midlines, sink=sink)
    buffer = []
    buf_bytes = 0
    cap = max(1, int(config.warmup_frames)) if background_frames is None else 1
    for item in it:
        buffer.append(item)
        buf_bytes += item[1].nbytes
        if len(buffer) >= cap or buf_bytes > 300e6:
            break
    if not buffer:
        diag.update(n_frames=0, n_frames_missing=0)
        return pd.DataFrame({c: pd.Series(dtype=float) for c in POINT_COLUMNS}).astype(
            {"frame": np.int64, "source": str})
    shape = buffer[0][1].shape
    if background_frames is not None and len(background_frames) > 0:
        samples = np.asarray(background_frames)
        if samples.shape[1:] != shape:
            raise ValueError(f"Expected background frames of shape {shape}, but got {samples.shape[1:]}")
    else:
        usable = [item for item in buffer if not (damaged and item[0] in damaged)] or buffer
        sample_idx = spread_indices(len(usable), config.background_samples)
        samples = np.stack([usable[i][1] for i in sample_idx])
        background_indices = [usable[i][0] for i in sample_idx]
    bg = choose_background(samples, inpaint_static=config.inpaint_static, register=config.register)
    acquisition = acquire(samples, bg, config, background_indices)
    del samples

    def drain():
        while buffer:
            yield buffer.pop(0)
        yield from it

    obs, n_border = observe_frames(drain(), bg, config, shape, damaged=damaged, on_checkpoint=on_checkpoint,
                                   fps=fps, acquisition=acquisition)
    if acquisition is not None:
        diag["acquisition"] = acquisition.report
    return points_from_observations(obs, background=bg, config=config, fps=fps, n_border=n_border,
                                    diagnostics=diag, midlines=midlines, sink=sink)


def observe_frames(frames, background, config: TrackConfig, frame_shape, *, keep_from=None, damaged=None,
                   resume=None, on_checkpoint=None, fps: float = float("nan"), acquisition: Acquisition | None = None):
    """Track frames in order and keep the per-frame measurements (no identity yet).

    The streaming half of `detect_points`, exposed so that chunks of a clip can be
    measured in separate processes (`fishtrack.app.pipeline.track_points` with ``workers``)
    and the clip-wide decisions (implausible lengths, head-tail identity) taken once
    over the joined chunks by `points_from_observations`.

    Parameters
    ----------
    frames : iterable of (frame_idx, uint8 frame)
    background : Background
        Updated in place when ``config.background_update_every`` > 0.
    config : TrackConfig
    frame_shape : tuple
    keep_from : int, optional
        Frames before this index are tracked (they warm the tracker's state up) but
        not returned.
    damaged : container of int, optional
        Frames not to track (damaged data): kept as rows without a fish.
    resume : fishtrack.points.resume.ResumeState, optional
        The tracker, observations and border count to go on from (`background` and
        `frame_shape` are then the checkpoint's).
    on_checkpoint : callable, optional
        ``on_checkpoint(frame_idx, tracker, observations, n_border)`` after every frame.
    fps : float
        Frame rate, for the motion prior's reach between frames (NaN: unknown).
    acquisition : Acquisition, optional
        The fish chosen over the whole clip (`acquire`): the tracker's first expected
        size and contrast, a bound on what may become them, and at its anchor frames a
        re-acquisition where the tracker follows something less like that fish.

    Returns
    -------
    (Observations of the kept frames, number of them refused because the fish touched
    the border: with ``config.refuse_at_border`` only; otherwise such frames are kept,
    with ``touches`` and the ``cut_*`` flags set)
    """
    if resume is not None:
        tracker, obs, n_border = resume.tracker, resume.observations, resume.n_border
    else:
        tracker = _Tracker(background, config, frame_shape, acquisition)
        # one process (no `keep_from`): the midlines wait on disk; a chunk's go back to the parent
        obs = Observations(int(config.n_midline_points), spill=keep_from is None)
        n_border = 0
    anchors = tracker.prior.anchors if tracker.prior is not None else {}
    refuse = bool(config.refuse_at_border)
    for idx, frame in frames:
        n_border += _observe_one(tracker, obs, idx, frame, refuse, keep_from, damaged, fps, anchors)
        if on_checkpoint is not None:
            on_checkpoint(idx, tracker, obs, n_border)
    return obs, n_border


def _observe_one(tracker, obs, idx, frame, refuse, keep_from, damaged, fps, anchors) -> int:
    """Track frame `idx` into `obs` (kept unless before `keep_from`): 1 if refused at the border."""
    values, line = obs.slot()
    if damaged and idx in damaged:  # a damaged frame neither counts nor moves the tracker's state
        if keep_from is None or idx >= keep_from:
            obs.commit(idx, False, _DAMAGED)
        return 0
    tracker.set_gap(idx, fps)
    found = tracker.observe(frame, values, line)
    if idx in anchors:
        found = _check_anchor(tracker, frame, values, line, anchors[idx], found)
    border = found and refuse and values[_TOUCHES] > 0
    if keep_from is not None and idx < keep_from:
        return 0
    # part of the fish may be outside the frame: refused (refuse_at_border), or kept
    # and decided point by point by `points_from_observations`
    obs.commit(idx, found and not border, _EDGE if border else tracker.reason)
    return int(border)


def _check_anchor(tracker: _Tracker, frame, values, line, anchor, found: bool) -> bool:
    """At a frame where the acquisition saw the fish at `anchor` ((x, y), resemblance):
    when the tracker lost it or follows something farther than half a body length away
    and less like the acquired fish, the frame is measured again around the anchor (a
    wrong early choice, or a distractor followed, lasts at most until such a frame)."""
    (ax, ay), anchor_resemblance = anchor
    if found:
        d = math.hypot(values[_CENTRE_X] - ax, values[_CENTRE_Y] - ay)
        if d <= 0.5 * tracker.expected_length() or tracker.resemblance() >= anchor_resemblance - 0.1:
            return found
    kept = (values.copy(), line.copy(), tracker.__dict__.copy())
    tracker.reacquire_at((ax, ay))
    if tracker.observe(frame, values, line) or not found:
        return tracker.reason == 0
    values[:], line[:] = kept[0], kept[1]
    tracker.__dict__.update(kept[2])
    return found


class _SnoutFirst:
    """The kept midlines of the frames `idx`, each ordered from the snout end, with their
    arc lengths, for measuring places along the body from the snout."""

    def __init__(self, obs, idx, head_is_a):
        lines = obs.midlines[idx].astype(float)  # (k, M, 2), end A first
        lines[~head_is_a[idx]] = lines[~head_is_a[idx], ::-1]
        self.lines = np.ascontiguousarray(lines)
        self.s = K.arc_lengths(self.lines)  # (k, M)

    def arc_position(self, points):
        """Arc length of the nearest point of each midline to `points` (k, 2)."""
        return K.nearest_arc(self.lines, self.s, np.ascontiguousarray(points, dtype=float))

    def point_at(self, arc):
        """The point at arc length `arc` (k,) of each midline."""
        return K.point_at_arc(self.lines, self.s, np.ascontiguousarray(arc, dtype=float))


def _blocks(obs, idx, head_is_a, size: int = 4096):
    """(positions in `idx`, `_SnoutFirst` of those frames), a few thousand frames at a
    time, so that the arrays of this step stay small however long the clip."""
    for start in range(0, len(idx), size):
        rows = np.arange(start, min(start + size, len(idx)))
        yield rows, _SnoutFirst(obs, idx[rows], head_is_a)


def _running_median(values, idx, n, window):
    series = np.full(n, np.nan)
    series[idx] = values
    return pd.Series(series).rolling(int(window), center=True, min_periods=1).median().to_numpy()[idx]


def _measured(obs, *arrays, rows=None):
    """Indices of the frames with an observation and finite values in every array
    (among `rows`, a boolean mask, when given)."""
    ok = obs.found[:len(obs)].copy()
    if rows is not None:
        ok &= rows
    for a in arrays:
        ok &= np.isfinite(np.asarray(a, float).reshape(len(obs), -1)).all(axis=1)
    return np.flatnonzero(ok)


def _steady_mid(obs, mid, head, head_is_a, window: int, rows=None) -> np.ndarray:
    """`mid` moved to the running median of its distance from the snout along the body.

    The widest cross-section is an anatomical place, a fixed distance behind the snout;
    frame by frame it is the maximum of a flat width profile, which jitters along the
    body by a pixel or two (colour robot: median 1.0-1.2 px along the body, 0.3 px across
    it). So the arc-length distance from the snout (`head`, projected onto the midline)
    to the frame's widest point is replaced by its running median over `window` frames
    (missing frames skipped), and `mid` is the midline point that far behind the snout.
    The distance is measured from the reported snout, not from the midline's own end,
    which moving light at the snout can stretch. Frames whose `mid` is NaN stay NaN. The
    width stays the one measured at the frame's own widest chord (the best estimate of
    the widest width, for the scale). With `rows` (a boolean mask), only those frames
    are measured and moved.
    """
    idx = _measured(obs, mid, head, rows=rows)
    if window <= 1 or not idx.size:
        return mid
    s_head, dist = np.empty(len(idx)), np.empty(len(idx))
    for rows, body in _blocks(obs, idx, head_is_a):
        s_head[rows] = body.arc_position(head[idx[rows]])
        dist[rows] = body.arc_position(mid[idx[rows]]) - s_head[rows]
    steady = _running_median(dist, idx, len(mid), window)
    out = mid.copy()
    for rows, body in _blocks(obs, idx, head_is_a):
        out[idx[rows]] = body.point_at(np.clip(s_head[rows] + steady[rows], 0.0, body.s[:, -1]))
    return out


def _steady_tail(obs, tail, strict_tail, head, head_is_a, window: int, rows=None) -> np.ndarray:
    """`tail` where the body is suddenly longer than in the frames around it: the tip
    found at the stricter floor (`strict_tail`, a fifth of the body's contrast).

    Moving light touching the caudal fin (caustics) carries the tail ray beyond the fin,
    along the body (colour robot: 5-12 px in 9 of 120 frames). The length from the snout
    to the tail tip along the midline hardly changes from frame to frame, so a frame
    whose length exceeds the running median over `window` frames by more than
    max(3 px, 4 %) takes the strict tip, when that brings the length closer to the
    median. A thin end whose faint fin fold is followed (a larva's) has no strict tip:
    its length changes because the fold is found in some frames and missed in others.
    With `rows` (a boolean mask), only those frames are measured and moved.
    """
    idx = _measured(obs, tail, strict_tail, head, rows=rows)
    if window <= 1 or not idx.size:
        return tail
    length = np.empty(len(idx))
    for rows, body in _blocks(obs, idx, head_is_a):
        length[rows] = body.s[:, -1] - body.arc_position(head[idx[rows]])  # the tail tip ends the midline
    typical = _running_median(length, idx, len(tail), window)
    shorter = length - np.hypot(*(tail[idx] - strict_tail[idx]).T)
    use = (length > typical + np.maximum(3.0, 0.04 * typical)) & (np.abs(shorter - typical) < length - typical)
    out = tail.copy()
    out[idx[use]] = strict_tail[idx[use]]
    return out


def _runs(frames) -> list:
    """Sorted frame indices as [first, last] runs of consecutive frames."""
    frames = np.asarray(frames, np.int64)
    if not frames.size:
        return []
    breaks = np.flatnonzero(np.diff(frames) != 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [frames.size - 1]])
    return [[int(frames[a]), int(frames[b])] for a, b in zip(starts, ends)]


def _judge_lengths(obs: Observations, cut, cut_mid, points, width, length, quality, reasons, lmed, wmed):
    """Frames of implausible length made missing (quality 0); in place.

    `lmed` is the clip's median length (of the whole fish, else of all), `wmed` its
    median width of the whole fish after this judgement (NaN: none); `_clip_medians`.

    An implausible length (a merged or broken mask) makes the frame missing; so does a
    fish cut by the edge with less than 0.6 of its length in view (its tips are measured
    on too short a body: a fin lobe taken for the tail tip); `reasons` says so. Returns the new quality and
    `cut_mid` grown by the cut frames whose widest chord is not the whole fish's width.
    """
    bad = np.isfinite(length) & ((length < 0.6 * lmed) | (length > 1.5 * lmed))
    reasons[bad] = np.where(cut[bad], _EDGE, _BAD_LENGTH)
    for arr in points:
        arr[bad] = np.nan
    width[bad] = np.nan
    quality[bad] = 0.0
    length[bad] = np.nan
    quality[cut] = np.minimum(quality, EDGE_MAX_QUALITY)[cut]  # (calibrated later: `calibrated_blocks`)
    # the widest chord of a cut fish that is not the whole fish's width is not its
    # widest section (a caudal fin wider than the peduncle cut in front of it)
    if np.isfinite(wmed):
        cut_mid = cut_mid | (cut & ~(np.abs(np.log(np.where(width > 0, width, np.nan) / wmed)) <= 0.15))
    return quality, cut_mid


def snout_first_midlines(obs: Observations, head_is_a, keep, n_stations: int = N_MIDLINE_STATIONS) -> Midlines:
    """The kept midlines resampled at `n_stations` stations evenly spaced in arc length,
    snout first; NaN outside `keep` (a boolean mask: frames with a whole fish)."""
    n = len(obs)
    out = np.full((n, n_stations, 2), np.nan, np.float32)
    idx = np.flatnonzero(keep[:n] & np.isfinite(obs.midlines[:n]).all(axis=(1, 2)))
    fractions = np.linspace(0.0, 1.0, n_stations)
    for rows, body in _blocks(obs, idx, head_is_a):
        for j, frac in enumerate(fractions):
            out[idx[rows], j] = body.point_at(frac * body.s[:, -1])
    return Midlines(frame=obs.frames[:n].copy(), xy_px=out)


def _missing_report(frames, reasons, no_point) -> dict:
    """track.json's account of the frames without a point: how many for each reason
    (`MISSING_REASONS`) and which, as [first, last] runs."""
    codes = np.where(no_point, np.maximum(reasons, 1), 0)
    present = [c for c in range(1, len(MISSING_REASONS)) if (codes == c).any()]
    return {"n_frames_missing_by_reason": {MISSING_REASONS[c]: int((codes == c).sum()) for c in present},
            "frames_missing_by_reason": {MISSING_REASONS[c]: _runs(frames[codes == c]) for c in present}}


#: frames of the clip a block of `points_from_observations` holds at once
BLOCK_FRAMES = 8192
_STAT_ARRAYS = ("frames", "found", "values", "reasons")  # what the clip-wide passes read (no midlines)


class _Block(dict):
    """The clip-wide step's arrays of one block of rows (attribute access)."""

    __getattr__ = dict.__getitem__
    __setattr__ = dict.__setitem__


def _raw_block(sub: Observations) -> _Block:
    """A block's arrays before any clip-wide decision."""
    n = len(sub)
    b = _Block(found=sub.found[:n], frames=sub.frames[:n].copy(), reasons=sub.reasons[:n].copy())
    for k in ("end_a", "end_b", "mid", "centre", "width", "length"):
        b[k] = sub.get(k)
    # the fish cut by the frame's edge (kept unless refuse_at_border): its shape says
    # nothing about which end is the head (a cut end is as blunt as a snout), and its
    # length is the visible part's, so neither enters the clip's typical length
    b.cut = b.found & (np.nan_to_num(sub.get("touches")) > 0)
    b.cut_a, b.cut_b, b.cut_mid = (b.cut & (np.nan_to_num(sub.get(k), nan=1.0) > 0)
                                   for k in ("cut_a", "cut_b", "cut_mid"))
    b.evidence = np.where(b.found & ~b.cut, sub.get("evidence"), 0.0)
    b.quality = np.where(b.found, sub.get("quality"), 0.0)
    b.whole = np.isfinite(b.length) & ~b.cut
    return b


def _judged_block(sub: Observations, medians: dict) -> _Block:
    """A block's arrays after the length judgement against the clip's `medians`."""
    b = _raw_block(sub)
    if medians["has_length"]:
        b.quality, b.cut_mid = _judge_lengths(sub, b.cut, b.cut_mid, (b.end_a, b.end_b, b.mid, b.centre), b.width,
                                              b.length, b.quality, b.reasons, medians["lmed"], medians["wmed"])
    b.valid = np.isfinite(b.end_a).all(axis=1) & np.isfinite(b.end_b).all(axis=1)
    return b


def _block_rows(obs: Observations, size: int, names=_STAT_ARRAYS):
    """(first row, Observations of rows first..first+size-1) over the clip, in order."""
    for first in range(0, max(len(obs), 1), size):
        yield first, obs.rows(first, min(first + size, len(obs)), names)


def _clip_medians(obs: Observations, size: int) -> dict:
    """The clip-wide figures the blocks are judged by, from streaming passes over the rows:
    ``lmed`` (length of the whole fish, else of all), ``wmed`` (width of the whole fish
    after the judgement), ``body_length_px`` (length after it), ``L`` (head-tail scale),
    ``sparse`` (stills far apart), ``has_length``."""
    def raw():
        return (_raw_block(sub) for _, sub in _block_rows(obs, size))
    n_whole = sum(int(b.whole.sum()) for b in raw())
    has_length = any(np.isfinite(b.length).any() for b in raw())
    lmed = streaming_median(lambda: (b.length[b.whole] if n_whole else b.length for b in raw()))
    medians = {"has_length": has_length, "lmed": lmed, "wmed": float("nan")}

    def judged():
        return (_judged_block(sub, medians) for _, sub in _block_rows(obs, size))
    wmed = streaming_median(lambda: (b.width[b.whole & np.isfinite(b.width)] for b in judged()))
    body_length = streaming_median(lambda: (b.length for b in judged()))
    uncut = any((np.isfinite(b.length) & ~b.cut).any() for b in judged())
    L = streaming_median(lambda: ((np.where(b.cut, np.nan, b.length) if uncut else b.length)[b.valid]
                                  for b in judged()))
    L = L if np.isfinite(L) and L > 0 else 1.0
    n_found = sum(int(b.valid.sum()) for b in judged())
    sparse = n_found >= 2 and streaming_median(lambda: _moves(judged())) > _SPARSE_MOVE_BL * L
    if n_found >= 2 and not all(np.isfinite(b.centre[b.valid]).all() for b in judged()):
        sparse = False
    medians.update(wmed=wmed, body_length_px=body_length, L=L, sparse=bool(sparse), n_found=n_found)
    return medians


def _moves(blocks):
    """`_sparse_moves`' moves between consecutive found frames, block by block."""
    last_pos, last_centre, first = None, None, 0
    for b in blocks:
        pos = first + np.flatnonzero(b.valid)
        centre = b.centre[b.valid]
        first += len(b.valid)
        if last_pos is not None:
            pos, centre = np.concatenate([[last_pos], pos]), np.vstack([last_centre[None], centre])
        if len(pos):
            last_pos, last_centre = pos[-1], centre[-1]
        if len(pos) >= 2:
            yield np.hypot(*np.diff(centre, axis=0).T) / np.diff(pos)


def _head_is_a(obs: Observations, medians: dict, config: TrackConfig, size: int) -> np.ndarray:
    """`resolve_head_tail` of the whole clip, from one streaming pass (`StreamingHeadTail`)."""
    decider = StreamingHeadTail(body_len=medians["L"], flip_cost=config.flip_cost,
                                motion_weight=config.motion_weight, hard_margin=0.5, sparse=medians["sparse"],
                                n_found=medians["n_found"])
    valid = np.zeros(len(obs), bool)
    queue = []  # compact rows (pos, A, B, centre, ev) not yet added
    for first, sub in _block_rows(obs, size):
        b = _judged_block(sub, medians)
        valid[first:first + len(sub)] = b.valid
        v = b.valid
        queue.append((first + np.flatnonzero(v), b.end_a[v], b.end_b[v], b.centre[v], b.evidence[v]))
        rows = [np.concatenate(c) for c in zip(*queue)]
        while len(rows[0]) >= size + 2:
            decider.add(*(r[:size] for r in rows), rows[0][size:size + 2], rows[3][size:size + 2])
            rows = [r[size:] for r in rows]
        queue = [tuple(rows)]
    rows = [np.concatenate(c) for c in zip(*queue)]
    decider.add(*rows, np.zeros(0, np.int64), np.zeros((0, 2)))
    head_is_a = np.ones(len(obs), bool)
    head_is_a[valid] = decider.decide()
    return head_is_a


def _finish_block(sub: Observations, b: _Block, head_is_a, config: TrackConfig):
    """Points (head, mid, tail, width, quality) of one block (with its margins), from its
    judged arrays and the clip's identity: (the arrays by name, the snout-first midlines)."""
    axis_a, axis_b = sub.get("axis_a"), sub.get("axis_b")
    axis_a[~np.isfinite(b.end_a).all(axis=1)] = np.nan
    axis_b[~np.isfinite(b.end_b).all(axis=1)] = np.nan
    cut, cut_mid, mid, width = b.cut, b.cut_mid, b.mid, b.width
    # the snout on the body axis, the tail tip following the fin
    head = np.where(head_is_a[:, None], axis_a, axis_b)
    tail = np.where(head_is_a[:, None], b.end_b, b.end_a)
    strict_a, strict_b = sub.get("strict_a"), sub.get("strict_b")
    strict_tail = np.where(head_is_a[:, None], strict_b, strict_a)
    # the cut points of a fish cut by the edge are NaN, never a guess
    head_cut = np.where(head_is_a, b.cut_a, b.cut_b) & np.isfinite(head).all(axis=1)
    tail_cut = np.where(head_is_a, b.cut_b, b.cut_a) & np.isfinite(tail).all(axis=1)
    mid_cut = cut_mid & np.isfinite(mid).all(axis=1)
    head[head_cut] = np.nan
    tail[tail_cut] = np.nan
    mid[mid_cut] = np.nan
    width[cut_mid] = np.nan
    # the running medians along the body: the whole fish's frames among themselves, as
    # without cut frames; then each cut frame among all (its neighbours' typical places)
    window = config.mid_window_frames
    steady_tail = _steady_tail(sub, tail, strict_tail, head, head_is_a, window, rows=~cut)
    steady_mid = _steady_mid(sub, mid, head, head_is_a, window, rows=~cut)
    if cut.any():
        steady_tail[cut] = _steady_tail(sub, tail, strict_tail, head, head_is_a, window)[cut]
        steady_mid[cut] = _steady_mid(sub, mid, head, head_is_a, window)[cut]
    tail, mid = steady_tail, steady_mid
    lines = snout_first_midlines(sub, head_is_a, b.found & ~cut)
    quality = b.quality
    quality[cut & ~np.isfinite(head).all(axis=1) & ~np.isfinite(mid).all(axis=1)
            & ~np.isfinite(tail).all(axis=1)] = 0.0
    return dict(head=head, mid=mid, tail=tail, width=width, quality=quality, head_cut=head_cut,
                tail_cut=tail_cut, mid_cut=mid_cut), lines


class _Runs:
    """[first, last] runs of consecutive frames, added block by block in order."""

    def __init__(self):
        self.runs = []

    def add(self, frames) -> None:
        for run in _runs(frames):
            if self.runs and run[0] == self.runs[-1][1] + 1:
                self.runs[-1][1] = run[1]
            else:
                self.runs.append(run)


class _Report:
    """track.json's counts and runs, added block by block (`_missing_report`, cut frames)."""

    def __init__(self):
        self.n_missing = self.n_cut = 0
        self.n_points_cut = {"head": 0, "mid": 0, "tail": 0}
        self.cut_runs = _Runs()
        self.by_reason = {}  # code -> [count, _Runs]

    def add(self, b: _Block, out: dict, no_point) -> None:
        self.n_missing += int(no_point.sum())
        self.n_cut += int(b.cut.sum())
        for k in self.n_points_cut:
            self.n_points_cut[k] += int(out[f"{k}_cut"].sum())
        self.cut_runs.add(b.frames[b.cut])
        codes = np.where(no_point, np.maximum(b.reasons, 1), 0)
        for c in range(1, len(MISSING_REASONS)):
            if (codes == c).any():
                entry = self.by_reason.setdefault(c, [0, _Runs()])
                entry[0] += int((codes == c).sum())
                entry[1].add(b.frames[codes == c])

    def to_dict(self) -> dict:
        present = sorted(self.by_reason)
        return {"n_frames_missing": self.n_missing,
                "n_points_cut_by_edge": dict(self.n_points_cut),
                "frames_cut_by_edge": self.cut_runs.runs,
                "n_frames_missing_by_reason": {MISSING_REASONS[c]: self.by_reason[c][0] for c in present},
                "frames_missing_by_reason": {MISSING_REASONS[c]: self.by_reason[c][1].runs for c in present}}


def _point_blocks(obs: Observations, medians: dict, head_is_a, config: TrackConfig, fps: float, size: int, report):
    """(points.csv rows, `Midlines`) of each block of `size` rows in order; each block is
    read with `mid_window_frames` rows either side, so that its running medians are the
    whole clip's. `report` (`_Report`) is added each block's counts."""
    margin = max(1, int(config.mid_window_frames)) + 1
    n = len(obs)
    for first in range(0, max(n, 1), size):
        stop = min(first + size, n)
        lo, hi = max(0, first - margin), min(n, stop + margin)
        sub = obs.rows(lo, hi)
        b = _judged_block(sub, medians)
        out, lines = _finish_block(sub, b, head_is_a[lo:hi], config)
        keep = slice(first - lo, stop - lo)
        b = _Block({k: v[keep] for k, v in b.items()})
        out = {k: v[keep] for k, v in out.items()}
        head, mid, tail = out["head"], out["mid"], out["tail"]
        frames_arr = b.frames
        df = pd.DataFrame({
            "frame": frames_arr,
            "time_s": frames_arr / float(fps) if fps and np.isfinite(fps) else np.full(len(frames_arr), np.nan),
            "head_x_px": head[:, 0], "head_y_px": head[:, 1],
            "mid_x_px": mid[:, 0], "mid_y_px": mid[:, 1],
            "tail_x_px": tail[:, 0], "tail_y_px": tail[:, 1],
            "width_px": out["width"],
            "source": "auto",
            "quality": np.clip(out["quality"], 0.0, 1.0),
        })
        # without any point (a fish cut by the edge may keep its tail with its head NaN)
        no_point = ~np.isfinite(np.hstack([head, mid, tail])).any(axis=1)
        # a fish cut by the edge with no point in view; any other measured frame left without one
        fill = no_point & (b.reasons == 0)
        b.reasons[fill] = np.where(b.cut, _EDGE, _NO_MIDLINE)[fill]
        report.add(b, out, no_point)
        # what the calibrated quality needs (`frame_quality`): the detection's own score where
        # the frame kept a fish, the judged length, the area, the cut
        detection = np.where(out["quality"] > 0, sub.get("quality")[keep], 0.0)
        yield (df[list(POINT_COLUMNS)], lines.xy_px[keep],
               (detection, b.length, sub.get("area")[keep], b.cut))


def iter_points(obs: Observations, *, background, config: TrackConfig = TrackConfig(), fps: float = float("nan"),
                n_border: int = 0, diagnostics: dict | None = None, block_frames: int | None = None):
    """`points_from_observations` block by block: yields (points.csv rows, `Midlines`) of
    `block_frames` frames at a time, in order; `diagnostics` is filled once the last
    block is out. Memory: a few blocks and 5 bytes a frame (the head-tail identity), however long the clip."""
    size = max(1, int(BLOCK_FRAMES if block_frames is None else block_frames))
    medians = _clip_medians(obs, size)
    head_is_a = _head_is_a(obs, medians, config, size)
    report = _Report()
    for df, xy_px in calibrated_blocks(_point_blocks(obs, medians, head_is_a, config, fps, size, report), size):
        yield df, Midlines(frame=df["frame"].to_numpy(np.int64), xy_px=xy_px)
    diag = diagnostics if diagnostics is not None else {}
    bg = background
    counts = report.to_dict()
    diag.update(bg.to_dict())
    diag.update(background_method=bg.method, polarity=bg.to_dict()["polarity"], n_frames=len(obs),
                n_frames_missing=counts["n_frames_missing"], n_frames_border=n_border,
                n_frames_cut_by_edge=n_border + report.n_cut,
                n_points_cut_by_edge=counts["n_points_cut_by_edge"], frames_cut_by_edge=counts["frames_cut_by_edge"],
                n_frames_missing_by_reason=counts["n_frames_missing_by_reason"],
                frames_missing_by_reason=counts["frames_missing_by_reason"],
                body_length_px=medians["body_length_px"])


def points_from_observations(obs: Observations, *, background, config: TrackConfig = TrackConfig(),
                             fps: float = float("nan"), n_border: int = 0,
                             diagnostics: dict | None = None, midlines: list | None = None,
                             block_frames: int | None = None, sink=None) -> pd.DataFrame:
    """The clip-wide half of `detect_points`: points.csv rows from `observe_frames` output.

    Implausible lengths are judged against the clip's median and head-tail identity is
    decided by one Viterbi pass over all frames (`resolve_head_tail`), so measurements
    joined from several chunks give the same decision as one pass. `midlines`, when
    given, is appended with the frames' `Midlines` (snout first, as the points decide).
    The clip is read `block_frames` rows at a time (`iter_points`; None: `BLOCK_FRAMES`):
    the points do not depend on it, bit for bit. With `sink`, each block's (points,
    `Midlines`) go to ``sink(points, midlines)`` as they are done and nothing per frame
    is kept: the table returned is empty (the points' columns), `midlines` not used.
    """
    blocks = iter_points(obs, background=background, config=config, fps=fps, n_border=n_border,
                         diagnostics=diagnostics, block_frames=block_frames)
    if sink is not None:
        empty = None
        for df, lines in blocks:
            sink(df, lines)
            empty = df.iloc[:0] if empty is None else empty
        return empty
    parts = list(blocks)
    if midlines is not None:
        midlines.append(Midlines(frame=np.concatenate([m.frame for _, m in parts]),
                                 xy_px=np.concatenate([m.xy_px for _, m in parts])))
    return pd.concat([df for df, _ in parts], ignore_index=True) if len(parts) > 1 else parts[0][0]
