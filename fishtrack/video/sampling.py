"""Frames spread evenly over a selection: the one rule behind every background and preview.

The tracker's background samples (`fishtrack.points.clip`, `fishtrack.points.tracker`),
the picker's background view and the report's figure-1 backdrop all take their frames
with `spread_indices`, so each shows the frames the tracker used.
"""
from __future__ import annotations

import numpy as np


def spread_indices(n: int, k: int) -> list[int]:
    """Up to `k` distinct indices of ``0 .. n-1``, spread evenly from the first to the last.

    Positions ``linspace(0, n - 1, k)`` rounded to the nearest index (ties to even); all
    `n` indices when ``k >= n``; none when ``n <= 0``.

    >>> spread_indices(10, 4)
    [0, 3, 6, 9]
    >>> spread_indices(3, 5)
    [0, 1, 2]
    """
    n, k = int(n), max(1, int(k))
    if n <= 0:
        return []
    if n <= k:
        return list(range(n))
    return sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))


def spread_items(items, k: int) -> list:
    """Up to `k` of the distinct sorted `items` (frame numbers), spread as `spread_indices` spreads."""
    items = sorted(set(items))
    return [items[i] for i in spread_indices(len(items), k)]
