"""Clip-wide figures of a clip read block by block, equal to the whole-clip ones bit for bit.

`streaming_median` is the exact median (``np.nanmedian``) of values that come in blocks,
read as many times as needed and never all held: the k-th smallest value is found by
narrowing a histogram over passes until few enough candidates are left to sort.
`StreamingHeadTail` is `fishtrack.points.tracker.resolve_head_tail` over found frames that
come in blocks (compact rows: clip position, both ends, centre, shape evidence): the same
kernels' steps in the same order, the end matching carried from the last row of the
previous block, the Viterbi's forward costs carried and its back pointers and end swaps
kept on disk (`fishtrack.points.spill.SpilledRows`, 3 bytes a found frame) for the
backward pass at the end, block by block from the last.
"""
from __future__ import annotations

import numpy as np

from fishtrack.points import _kernels as K
from fishtrack.points.spill import SpilledRows

__all__ = ["streaming_median", "StreamingHeadTail"]

_N_BINS = 4096
_SORT_AT_MOST = 65536  # candidates sorted at once
_BACK_ROWS = 65536  # back pointers read back at once


def _finite(blocks):
    for block in blocks():
        block = np.asarray(block, float).ravel()
        yield block[np.isfinite(block)]


def _bins(values, lo: float, hi: float) -> np.ndarray:
    if not hi > lo:
        return np.zeros(len(values), np.int64)
    return np.clip(((values - lo) * (_N_BINS / (hi - lo))).astype(np.int64), 0, _N_BINS - 1)


def _candidates(blocks, levels):
    """The values of `blocks` in the chosen bin of every level (lo, hi, bin) so far."""
    for values in _finite(blocks):
        for lo, hi, b in levels:
            values = values[_bins(values, lo, hi) == b]
        yield values


def _kth(blocks, k: int, lo: float, hi: float, n: int) -> float:
    """The `k`-th smallest (from 0) of the `n` finite values of `blocks`, all in [lo, hi]."""
    levels = []
    while n > _SORT_AT_MOST and hi > lo:
        counts = np.zeros(_N_BINS, np.int64)
        for values in _candidates(blocks, levels):
            counts += np.bincount(_bins(values, lo, hi), minlength=_N_BINS)
        cum = np.cumsum(counts)
        b = int(np.searchsorted(cum, k, side="right"))
        k -= int(cum[b - 1]) if b else 0
        n = int(counts[b])
        levels.append((lo, hi, b))
        width = (hi - lo) / _N_BINS
        lo, hi = lo + b * width, lo + (b + 1) * width
    if not hi > lo:
        return float(lo)
    values = np.concatenate(list(_candidates(blocks, levels)))
    return float(np.partition(values, k)[k])


def streaming_median(blocks) -> float:
    """``np.nanmedian`` of the values of ``blocks()`` (a callable returning an iterable of
    arrays, called once a pass), exactly; NaN when there is none. Infinite values are left out."""
    n, lo, hi = 0, np.inf, -np.inf
    for values in _finite(blocks):
        if len(values):
            n, lo, hi = n + len(values), min(lo, float(values.min())), max(hi, float(values.max()))
    if not n:
        return float("nan")
    if n % 2:
        return _kth(blocks, (n - 1) // 2, lo, hi, n)
    pair = np.array([_kth(blocks, n // 2 - 1, lo, hi, n), _kth(blocks, n // 2, lo, hi, n)])
    return float(np.median(pair))


class StreamingHeadTail:
    """Head-tail identity of found frames given block by block (`add`), decided at the end (`decide`).

    `body_len`, `flip_cost`, `motion_weight`, `hard_margin` and `sparse` as
    `fishtrack.points.tracker.resolve_head_tail` decides them for the whole clip;
    `n_found` the clip's number of found frames. Each block's rows come with the two rows
    after it (`lookahead`: their positions and centres, for the motion evidence).
    """

    def __init__(self, *, body_len: float, flip_cost: float, motion_weight: float, hard_margin: float,
                 sparse: bool, n_found: int):
        self.body_len, self.flip_cost, self.motion_weight = float(body_len), float(flip_cost), float(motion_weight)
        self.hard_margin = np.inf if sparse else float(hard_margin)
        self.sparse = bool(sparse)
        self.n_found = int(n_found)
        self.done = 0  # found frames added
        self.last = None  # the last row added: (pos, A, B, centre, ev) after matching (A, B as matched)
        self.history = None  # the two rows before the block: (pos, centre)
        self.acc = (0.0, 0.0)
        self.backs, self.swaps = SpilledRows((2,), np.int8), SpilledRows((), bool)

    def add(self, pos, end_a, end_b, centre, evidence, lookahead_pos, lookahead_centre) -> None:
        """One block of found frames, in order (arrays of m rows), and the (up to) two found
        frames after it."""
        m = len(pos)
        if not m:
            return
        A, B = end_a.astype(float), end_b.astype(float)
        ev = np.asarray(evidence, float).copy()
        centre = np.ascontiguousarray(centre, dtype=float)
        if self.sparse:
            A, B = A - centre, B - centre
        ctx = self.last is not None
        if ctx:
            pA, pB, pev, ppos = self.last
            A, B = np.vstack([pA[None], A]), np.vstack([pB[None], B])
            ev, mpos = np.concatenate([[pev], ev]), np.concatenate([[ppos], pos])
        else:
            mpos = np.asarray(pos, np.int64)
        swapped, trans = K.match_ends_compact(A, B, ev, np.ascontiguousarray(mpos, np.int64), self.body_len,
                                              self.flip_cost, self.hard_margin)
        self.last = (A[-1].copy(), B[-1].copy(), ev[-1], int(mpos[-1]))
        if ctx:
            A, B, ev, swapped, trans = A[1:], B[1:], ev[1:], swapped[1:], trans[1:]
        if self.sparse:
            A, B = A + centre, B + centre
        lo_shape = np.clip(ev / 0.15, -3.0, 3.0)
        lo_motion = self._motion(pos, centre, A, B, lookahead_pos, lookahead_centre)
        lo = lo_shape + self.motion_weight * lo_motion
        cost0, cost1 = np.logaddexp(0, -lo), np.logaddexp(0, lo)
        back, acc0, acc1 = K.viterbi_forward(cost0, cost1, np.ascontiguousarray(trans), self.acc[0], self.acc[1],
                                             self.done == 0)
        self.acc = (acc0, acc1)
        self.backs.extend(back)
        self.swaps.extend(swapped)
        self.done += m

    def _motion(self, pos, centre, A, B, lookahead_pos, lookahead_centre):
        """Motion log-odds of the block's rows, with two found frames of context either side."""
        before_pos, before_centre = self.history if self.history is not None else (np.zeros(0, np.int64),
                                                                                    np.zeros((0, 2)))
        all_pos = np.concatenate([before_pos, pos, lookahead_pos]).astype(np.int64)
        all_centre = np.ascontiguousarray(np.vstack([before_centre, centre, lookahead_centre]), dtype=float)
        nb = len(before_pos)
        pad = np.zeros((nb, 2))
        ends_a = np.ascontiguousarray(np.vstack([pad, A, np.zeros((len(lookahead_pos), 2))]))
        ends_b = np.ascontiguousarray(np.vstack([pad, B, np.zeros((len(lookahead_pos), 2))]))
        out = K.motion_log_odds_compact(all_centre, ends_a, ends_b, all_pos, self.body_len, nb, nb + len(pos),
                                        self.n_found, self.done - nb)
        keep = max(0, len(all_pos) - len(lookahead_pos) - 2)
        self.history = (all_pos[keep:len(all_pos) - len(lookahead_pos)],
                        all_centre[keep:len(all_pos) - len(lookahead_pos)])
        return out

    def decide(self) -> np.ndarray:
        """Whether end A (as given) is the head, for every found frame added, in order."""
        if not self.done:
            return np.ones(0, bool)
        a_head = np.empty(self.done, bool)
        acc0, acc1 = self.acc
        for lo in range((self.done - 1) // _BACK_ROWS * _BACK_ROWS, -1, -_BACK_ROWS):
            hi = min(lo + _BACK_ROWS, self.done)
            # the same backward steps block by block: a later block's first state fixes
            # this block's last (costs (0, 1) or (1, 0) start the kernel on that state)
            state = K.viterbi_backward(self.backs[lo:hi], acc0, acc1)
            if lo:
                before = int(self.backs[lo][state[0]])
                acc0, acc1 = (0.0, 1.0) if before == 0 else (1.0, 0.0)
            a_head[lo:hi] = np.where(self.swaps[lo:hi], state != 0, state == 0)
        return a_head
