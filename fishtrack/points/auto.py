"""Automatic head / mid / tail points, head-tail identity and quality.

`detect_points` streams frames once: the first `TrackConfig.warmup_frames` are buffered
to build the background (`fishtrack.segment.estimate_background`), then every frame is
segmented inside a window around the predicted fish (the whole frame when the fish is
lost), its midline measured (`fishtrack.segment.measure_midline`), and a few numbers per
frame are kept. Memory is bounded by the warm-up buffer, whatever the clip's length.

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

import math
from collections import deque

import cv2
import numpy as np
import pandas as pd

from fishtrack import _kernels as K
from fishtrack.config import TrackConfig
from fishtrack.schema import POINT_COLUMNS
from fishtrack.segment import (Background, difference_image, estimate_background, find_blobs,
                               frame_shift, measure_midline)

__all__ = ["detect_points", "observe_frames", "points_from_observations", "resolve_head_tail", "TrackDiagnostics"]


class TrackDiagnostics(dict):
    """What the tracker did (background method, polarity, frames missing, ...)."""


def _blur(diff):
    return cv2.GaussianBlur(diff, (0, 0), 0.8)


def _median(values) -> float:
    """Median of a few numbers (``statistics.median``, without its overhead: it runs
    three times a frame)."""
    v = sorted(values)
    n = len(v)
    return float(v[n // 2]) if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2


class _Tracker:
    def __init__(self, background: Background, config: TrackConfig, frame_shape):
        self.bg = background
        self.cfg = config
        self.H, self.W = frame_shape[:2]
        self.areas = deque(maxlen=25)
        self.lengths = deque(maxlen=25)
        self.contrasts = deque(maxlen=25)
        self.last_centre = None
        self.last_bbox = None
        self.velocity = np.zeros(2)
        self.misses = 0
        self.bg_work = background.image.copy()
        self.n_since_update = 0

    # expected fish: running medians, refreshed when a detection is added
    area0 = length0 = contrast0 = None

    def _remember(self, area, length, contrast):
        self.areas.append(area)
        self.lengths.append(length)
        self.contrasts.append(contrast)
        self.area0 = _median(self.areas)
        self.length0 = _median(self.lengths)
        self.contrast0 = _median(self.contrasts)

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

    def _roi(self):
        if self.last_bbox is None or self.misses > 0 or self.length0 is None:
            return None
        x0, y0, x1, y1 = self.last_bbox
        cx, cy = float(self.velocity[0]), float(self.velocity[1])
        m = self.cfg.roi_margin_bl * self.length0 + 8 + 2.0 * math.hypot(cx, cy)
        return (max(0, math.floor(x0 - m + min(cx, 0))), max(0, math.floor(y0 - m + min(cy, 0))),
                min(self.W, math.ceil(x1 + m + max(cx, 0))), min(self.H, math.ceil(y1 + m + max(cy, 0))))

    def _choose(self, blobs):
        if not blobs:
            return None
        a0, l0 = self.area0, self.length0
        if a0 is None:
            # no history: the strongest elongated component
            def score(b):
                elongated = max(min(1.0, b.elongation / 2.0), 1e-12)  # math.log(0) would raise
                return math.log(b.mass + 1) + math.log(elongated) - (1.0 if b.touches_border else 0.0)
            best = max(blobs, key=score)
            if best.area < self.cfg.min_area_px:
                return None
            return best
        pred = None
        if self.last_centre is not None:
            pred = (float(self.last_centre[0] + self.velocity[0]), float(self.last_centre[1] + self.velocity[1]))
        best, best_s = None, -math.inf
        for b in blobs:
            ratio = b.area / a0
            if not (0.35 < ratio < 2.8):
                continue
            s = -2.0 * abs(math.log(ratio)) + 0.3 * math.log(b.mass + 1)
            if pred is not None and self.misses < 10:
                d = math.hypot(float(b.centroid[0]) - pred[0], float(b.centroid[1]) - pred[1]) / max(l0, 1.0)
                if d > 1.0 + 0.5 * self.misses:
                    continue
                s -= 3.0 * d * d
            if s > best_s:
                best, best_s = b, s
        return best

    def observe(self, frame):
        """Measure one frame: dict of numbers, or None when no plausible fish."""
        roi = self._roi()
        blob = None
        shift = None
        if self.bg.registration is not None:
            excl = None
            if self.last_bbox is not None and self.length0 is not None:
                m = 0.3 * self.length0 + 10
                x0, y0, x1, y1 = self.last_bbox
                excl = (x0 - m, y0 - m, x1 + m, y1 + m)
            shift = frame_shift(frame, self.bg, exclude=excl)
        for attempt in (roi, None):
            window = attempt if attempt is not None else (0, 0, self.W, self.H)
            diff = difference_image(frame, self.bg, window, shift=shift)
            diffb = _blur(diff)
            high, low = self.thresholds()
            blobs = find_blobs(diffb, high=high, low=low, min_area=self.cfg.min_area_px,
                               offset=window[:2], frame_shape=(self.H, self.W))
            blob = self._choose(blobs)
            if blob is not None or attempt is None:
                break
        if blob is None:
            self.misses += 1
            return None
        x0, y0 = window[0], window[1]
        bx0, by0 = blob.x0 - x0, blob.y0 - y0
        bh, bw = blob.mask.shape
        dh, dw = diff.shape
        # the fish's own box, 3 px round its mask: memb, body and solid are 0 outside it
        cx0, cy0 = max(0, bx0 - 3), max(0, by0 - 3)
        cx1, cy1 = min(dw, bx0 + bw + 3), min(dh, by0 + bh + 3)
        # and the room for a faint tail beyond the mask, where a ridge may be followed
        pad = int(max(8, 0.45 * max(bh, bw)))
        wx0, wy0 = max(0, bx0 - pad), max(0, by0 - pad)
        wx1, wy1 = min(dw, bx0 + bw + pad), min(dh, by0 + bh + pad)
        # one kernel for the fish's box (`fishtrack._kernels.fish_images`): its contrast
        # (60th percentile of the blurred difference: the body, not its darkest spots);
        # memb, the difference over it, 0 beyond 2 px of the blob (nearby objects would
        # bias the chords); the outline from a body-level threshold, not the low grow one
        # (caustics touching the fish must not become protrusions; faint fins stay in
        # memb for the tip rays), filled, its holes (highlights) raised for the chords.
        # A faint tail beyond the mask is followed in the unmasked difference.
        blob.contrast, memb, body, solid, chord_memb = K.fish_images(
            diff, diffb, blob.mask, bx0, by0, (cx0, cy0, cx1, cy1), 0.6, float(self.cfg.outline_fraction), 0.5)
        contrast = max(blob.contrast, 1e-6)
        # a tip ray has left the fish when the profile falls into the noise
        tip_floor = float(max(0.1, 2.0 * self.bg.noise / contrast))
        cs, _ = cv2.findContours(body, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not cs:
            self.misses += 1
            return None
        ml = measure_midline(solid, memb, offset=(x0 + cx0, y0 + cy0), n_points=self.cfg.n_midline_points,
                             outline=cs[0] if len(cs) == 1 else max(cs, key=cv2.contourArea),
                             chord_memb=chord_memb, tip_floor=tip_floor, ridge_memb=diff,
                             ridge_contrast=float(contrast), ridge_window=(wx0, wy0, wx1, wy1),
                             ridge_origin=(cx0, cy0),
                             ridge_floor=float(max(0.1, 1.6 * self.bg.noise / contrast)))
        if ml is None:
            self.misses += 1
            return None
        centre = blob.centroid
        # cut by the frame's border: the blob (grown down to the low threshold, so a
        # faint fin leaving first counts) has pixels on the frame's outermost rows or
        # columns. Within a pixel of them is not enough: a snout 2 px inside is whole
        touches = blob.x0 <= 0 or blob.y0 <= 0 or blob.x0 + bw >= self.W or blob.y0 + bh >= self.H
        # history
        plausible_first = self.area0 is None
        self._remember(blob.area, ml.length_px, blob.contrast)
        if self.last_centre is not None and self.misses == 0:
            self.velocity = 0.5 * self.velocity + 0.5 * (centre - self.last_centre)
        elif self.last_centre is None or self.misses > 0:
            self.velocity = np.zeros(2)
        self.last_centre = centre
        self.last_bbox = (blob.x0, blob.y0, blob.x0 + bw, blob.y0 + bh)
        self.misses = 0
        self._maybe_update_background(frame, blob)
        a0 = self.area0
        q_area = math.exp(-abs(math.log(blob.area / a0))) if a0 else 0.5
        q_contrast = float(min(1.0, blob.contrast / (10 * self.bg.noise)))
        quality = q_area * q_contrast * (0.7 if plausible_first else 1.0)
        return dict(end_a=ml.end_a, end_b=ml.end_b, axis_a=ml.axis_a, axis_b=ml.axis_b, mid=ml.mid,
                    width=ml.width_px, evidence=ml.shape_evidence, length=ml.length_px, centre=centre,
                    touches=touches, quality=quality, area=blob.area, midline=ml.points.astype(np.float32),
                    strict_a=ml.strict_a, strict_b=ml.strict_b)

    def _maybe_update_background(self, frame, blob):
        c = self.cfg
        if c.background_update_every <= 0 or self.bg.registration is not None:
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
            f = (frame[..., 1] if frame.ndim == 3 else frame).astype(np.float32)
            dst = img[..., 0] if img.ndim == 3 else img
        # do not learn where anything currently differs (the fish and a margin, other movers)
        diff = difference_image(frame, self.bg)
        learn = (diff <= self.thresholds()[1]).astype(np.uint8)
        bh, bw = blob.mask.shape
        grow = int(max(5, 0.3 * (self.length0 or 20)))
        learn[max(0, blob.y0 - grow):blob.y0 + bh + grow, max(0, blob.x0 - grow):blob.x0 + bw + grow] = 0
        if dst.base is not None and not dst.flags["C_CONTIGUOUS"]:
            return
        cv2.accumulateWeighted(f, dst, float(c.background_update_rate), mask=learn)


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
    swapped, trans = K.match_ends(A, B, ev, idx, float(L), float(flip_cost), float(hard_margin))
    # 2. per-frame log-odds that A is the head: shape, and motion (fish swim head-first)
    lo_shape = np.clip(ev / 0.15, -3.0, 3.0)
    lo_motion = K.motion_log_odds(np.ascontiguousarray(centre, dtype=float), A, B, idx, float(L))
    lo = lo_shape + motion_weight * lo_motion
    lo = lo[idx]
    # 3. Viterbi, states 0: A is head, 1: B is head
    cost0 = np.logaddexp(0, -lo)  # -log sigmoid(lo)
    cost1 = np.logaddexp(0, lo)
    a_head = K.viterbi_two_state(cost0, cost1, trans) == 0
    # back to the caller's A/B labels
    head_is_a[idx] = np.where(swapped[idx], ~a_head, a_head)
    return head_is_a


def _sample_indices(n, k):
    if n <= k:
        return list(range(n))
    return sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))


def _as_uint8(frames):
    """8-bit frames: 16-bit (or float) image sequences are scaled by one factor for the
    whole clip, set from the first frame's 99.9th percentile (12-bit data in 16-bit
    containers included). The thresholds are in 8-bit levels."""
    scale = None
    for idx, frame in frames:
        if frame.dtype != np.uint8:
            if scale is None:
                top = float(np.percentile(frame, 99.9))
                scale = 255.0 / top if top > 0 else 1.0
            frame = np.clip(frame.astype(np.float32) * scale, 0, 255).astype(np.uint8)
        yield idx, frame


def detect_points(frames, *, config: TrackConfig = TrackConfig(), fps: float = float("nan"),
                  diagnostics: dict | None = None, background_frames=None) -> pd.DataFrame:
    """Head, mid and tail points of one fish in every frame.

    Parameters
    ----------
    frames : iterable of (frame_idx, ndarray of shape (H, W, 3) or (H, W), uint8)
        Frames in increasing order (e.g. `fishtrack.io.video.Video.iter_frames`), read
        once.
    config : TrackConfig
    fps : float
        Frame rate, for ``time_s = frame / fps`` (NaN when unknown).
    background_frames : array_like of shape (K, H, W[, 3]), optional
        Frames sampled across the whole clip for the background (what
        `fishtrack.pipeline.track_points` passes). Without them the first
        ``config.warmup_frames`` frames are buffered and used.
    diagnostics : dict, optional
        Filled with what the tracker did: background method, polarity, noise,
        ``n_frames``, ``n_frames_missing``, ``n_frames_border`` (refused because the
        fish touched the border).

    Returns
    -------
    DataFrame with the points.csv columns (`fishtrack.schema.POINT_COLUMNS`), one row
    per frame; ``source`` = 'auto', NaN points and quality 0 where no fish was found.
    """
    it = _as_uint8(iter(frames))
    buffer = []
    buf_bytes = 0
    cap = max(1, int(config.warmup_frames)) if background_frames is None else 1
    for item in it:
        buffer.append(item)
        buf_bytes += item[1].nbytes
        if len(buffer) >= cap or buf_bytes > 300e6:
            break
    rows_frame, obs_list = [], []
    diag = diagnostics if diagnostics is not None else {}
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
        sample_idx = _sample_indices(len(buffer), max(1, int(config.background_samples)))
        samples = np.stack([buffer[i][1] for i in sample_idx])
    bg = estimate_background(samples, inpaint_static=config.inpaint_static, register=config.register)
    del samples

    def drain():
        while buffer:
            yield buffer.pop(0)
        yield from it

    rows_frame, obs_list, n_border = observe_frames(drain(), bg, config, shape)
    return points_from_observations(rows_frame, obs_list, background=bg, config=config, fps=fps,
                                    n_border=n_border, diagnostics=diag)


def observe_frames(frames, background, config: TrackConfig, frame_shape, *, keep_from=None):
    """Track frames in order and keep the per-frame measurements (no identity yet).

    The streaming half of `detect_points`, exposed so that chunks of a clip can be
    measured in separate processes (`fishtrack.pipeline.track_points` with ``workers``)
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

    Returns
    -------
    (frame indices, list of measurement dicts or None, number of kept frames refused
    because the fish touched the border)
    """
    tracker = _Tracker(background, config, frame_shape)
    rows_frame, obs_list, n_border = [], [], 0
    for idx, frame in frames:
        obs = tracker.observe(frame)
        border = False
        if obs is not None and config.refuse_at_border and obs["touches"]:
            # part of the fish may be outside the frame: refuse rather than guess
            border = True
            obs = None
        if keep_from is not None and idx < keep_from:
            continue
        n_border += int(border)
        rows_frame.append(idx)
        obs_list.append(obs)
    return rows_frame, obs_list, n_border


class _SnoutFirst:
    """The kept midlines of the frames `idx`, each ordered from the snout end, with their
    arc lengths, for measuring places along the body from the snout."""

    def __init__(self, obs_list, idx, head_is_a):
        lines = np.stack([obs_list[i]["midline"] for i in idx]).astype(float)  # (k, M, 2), end A first
        lines[~head_is_a[idx]] = lines[~head_is_a[idx], ::-1]
        self.lines = np.ascontiguousarray(lines)
        self.s = K.arc_lengths(self.lines)  # (k, M)

    def arc_position(self, points):
        """Arc length of the nearest point of each midline to `points` (k, 2)."""
        return K.nearest_arc(self.lines, self.s, np.ascontiguousarray(points, dtype=float))

    def point_at(self, arc):
        """The point at arc length `arc` (k,) of each midline."""
        return K.point_at_arc(self.lines, self.s, np.ascontiguousarray(arc, dtype=float))


def _blocks(obs_list, idx, head_is_a, size: int = 4096):
    """(positions in `idx`, `_SnoutFirst` of those frames), a few thousand frames at a
    time, so that the arrays of this step stay small however long the clip."""
    for start in range(0, len(idx), size):
        rows = np.arange(start, min(start + size, len(idx)))
        yield rows, _SnoutFirst(obs_list, idx[rows], head_is_a)


def _running_median(values, idx, n, window):
    series = np.full(n, np.nan)
    series[idx] = values
    return pd.Series(series).rolling(int(window), center=True, min_periods=1).median().to_numpy()[idx]


def _measured(obs_list, *arrays):
    """Indices of the frames with an observation and finite values in every array."""
    ok = np.array([o is not None for o in obs_list], bool)
    if not ok.size:
        return np.flatnonzero(ok)
    for a in arrays:
        ok &= np.isfinite(np.asarray(a, float).reshape(len(obs_list), -1)).all(axis=1)
    return np.flatnonzero(ok)


def _steady_mid(obs_list, mid, head, head_is_a, window: int) -> np.ndarray:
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
    the widest width, for the scale).
    """
    idx = _measured(obs_list, mid, head)
    if window <= 1 or not idx.size:
        return mid
    s_head, dist = np.empty(len(idx)), np.empty(len(idx))
    for rows, body in _blocks(obs_list, idx, head_is_a):
        s_head[rows] = body.arc_position(head[idx[rows]])
        dist[rows] = body.arc_position(mid[idx[rows]]) - s_head[rows]
    steady = _running_median(dist, idx, len(mid), window)
    out = mid.copy()
    for rows, body in _blocks(obs_list, idx, head_is_a):
        out[idx[rows]] = body.point_at(np.clip(s_head[rows] + steady[rows], 0.0, body.s[:, -1]))
    return out


def _steady_tail(obs_list, tail, strict_tail, head, head_is_a, window: int) -> np.ndarray:
    """`tail` where the body is suddenly longer than in the frames around it: the tip
    found at the stricter floor (`strict_tail`, a fifth of the body's contrast).

    Moving light touching the caudal fin (caustics) carries the tail ray beyond the fin,
    along the body (colour robot: 5-12 px in 9 of 120 frames). The length from the snout
    to the tail tip along the midline hardly changes from frame to frame, so a frame
    whose length exceeds the running median over `window` frames by more than
    max(3 px, 4 %) takes the strict tip, when that brings the length closer to the
    median. A thin end whose faint fin fold is followed (a larva's) has no strict tip:
    its length changes because the fold is found in some frames and missed in others.
    """
    idx = _measured(obs_list, tail, strict_tail, head)
    if window <= 1 or not idx.size:
        return tail
    length = np.empty(len(idx))
    for rows, body in _blocks(obs_list, idx, head_is_a):
        length[rows] = body.s[:, -1] - body.arc_position(head[idx[rows]])  # the tail tip ends the midline
    typical = _running_median(length, idx, len(tail), window)
    shorter = length - np.hypot(*(tail[idx] - strict_tail[idx]).T)
    use = (length > typical + np.maximum(3.0, 0.04 * typical)) & (np.abs(shorter - typical) < length - typical)
    out = tail.copy()
    out[idx[use]] = strict_tail[idx[use]]
    return out


def points_from_observations(rows_frame, obs_list, *, background, config: TrackConfig = TrackConfig(),
                             fps: float = float("nan"), n_border: int = 0,
                             diagnostics: dict | None = None) -> pd.DataFrame:
    """The clip-wide half of `detect_points`: points.csv rows from `observe_frames` output.

    Implausible lengths are judged against the clip's median and head-tail identity is
    decided by one Viterbi pass over all frames (`resolve_head_tail`), so measurements
    joined from several chunks give the same decision as one pass.
    """
    diag = diagnostics if diagnostics is not None else {}
    bg = background
    n = len(rows_frame)
    nanp = np.full(2, np.nan)
    end_a = np.array([o["end_a"] if o else nanp for o in obs_list])
    end_b = np.array([o["end_b"] if o else nanp for o in obs_list])
    mid = np.array([o["mid"] if o else nanp for o in obs_list])
    centre = np.array([o["centre"] if o else nanp for o in obs_list])
    width = np.array([o["width"] if o else np.nan for o in obs_list])
    evidence = np.array([o["evidence"] if o else 0.0 for o in obs_list])
    length = np.array([o["length"] if o else np.nan for o in obs_list])
    quality = np.array([o["quality"] if o else 0.0 for o in obs_list])
    # implausible length (a merged or broken mask) -> missing
    if np.isfinite(length).any():
        lmed = np.nanmedian(length)
        bad = np.isfinite(length) & ((length < 0.6 * lmed) | (length > 1.5 * lmed))
        for arr in (end_a, end_b, mid, centre):
            arr[bad] = np.nan
        width[bad] = np.nan
        quality[bad] = 0.0
        length[bad] = np.nan
        quality = quality * np.where(np.isfinite(length), np.exp(-np.abs(np.log(np.where(
            np.isfinite(length), length, lmed) / lmed)) * 2), 0.0)
    head_is_a = resolve_head_tail(end_a, end_b, centre, evidence, length, flip_cost=config.flip_cost,
                                  motion_weight=config.motion_weight)
    axis_a = np.array([o["axis_a"] if o else nanp for o in obs_list])
    axis_b = np.array([o["axis_b"] if o else nanp for o in obs_list])
    axis_a[~np.isfinite(end_a).all(axis=1)] = np.nan
    axis_b[~np.isfinite(end_b).all(axis=1)] = np.nan
    # the snout on the body axis, the tail tip following the fin
    head = np.where(head_is_a[:, None], axis_a, axis_b)
    tail = np.where(head_is_a[:, None], end_b, end_a)
    strict_a = np.array([o["strict_a"] if o else nanp for o in obs_list])
    strict_b = np.array([o["strict_b"] if o else nanp for o in obs_list])
    tail = _steady_tail(obs_list, tail, np.where(head_is_a[:, None], strict_b, strict_a), head, head_is_a,
                        config.mid_window_frames)
    mid = _steady_mid(obs_list, mid, head, head_is_a, config.mid_window_frames)
    frames_arr = np.asarray(rows_frame, np.int64)
    df = pd.DataFrame({
        "frame": frames_arr,
        "time_s": frames_arr / float(fps) if fps and np.isfinite(fps) else np.full(n, np.nan),
        "head_x_px": head[:, 0], "head_y_px": head[:, 1],
        "mid_x_px": mid[:, 0], "mid_y_px": mid[:, 1],
        "tail_x_px": tail[:, 0], "tail_y_px": tail[:, 1],
        "width_px": width,
        "source": "auto",
        "quality": np.clip(quality, 0.0, 1.0),
    })
    n_missing = int((~np.isfinite(head).all(axis=1)).sum())
    diag.update(bg.to_dict())
    diag.update(background_method=bg.method, polarity=bg.to_dict()["polarity"], n_frames=n,
                n_frames_missing=n_missing, n_frames_border=n_border,
                body_length_px=float(np.nanmedian(length)) if np.isfinite(length).any() else float("nan"))
    return df[list(POINT_COLUMNS)]
