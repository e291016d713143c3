"""Comparisons of tracked points with synthetic truth, shared by the test modules."""
from __future__ import annotations

import numpy as np
import pandas as pd


def n_swaps(points: pd.DataFrame, truth: pd.DataFrame) -> int:
    """Frames whose detected head is nearer the true tail than the true head."""
    t = truth.set_index("frame").loc[points.frame]
    d_head = np.hypot(points.head_x_px.values - t.head_x_px.values, points.head_y_px.values - t.head_y_px.values)
    d_tail = np.hypot(points.head_x_px.values - t.tail_x_px.values, points.head_y_px.values - t.tail_y_px.values)
    ok = np.isfinite(d_head)
    return int((d_tail[ok] < d_head[ok]).sum())
