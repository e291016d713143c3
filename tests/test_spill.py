"""`fishtrack.points.spill.SpilledMidlines` reads back exactly the rows written, from its
file and its in-memory block alike, as an in-memory array would."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from fishtrack.points.spill import SpilledMidlines


@pytest.fixture
def rows_and_store():
    rows = np.random.default_rng(3).normal(size=(23, 5, 2)).astype(np.float32)
    store = SpilledMidlines(5, block_rows=4)  # 5 blocks on disk, 3 rows in memory
    for k, row in enumerate(rows):
        store.next_row()[:] = row
        if k == 7:  # a slot written but not kept is overwritten by the next frame
            store.commit()
            store.next_row()[:] = -99.0
            continue
        store.commit()
    return rows, store


def test_rows_read_back_by_slices_and_indices(rows_and_store):
    rows, store = rows_and_store
    assert len(store) == len(rows) and store.n_on_disk == 20 and store.n_buffered == 3
    assert np.array_equal(store[:], rows)
    assert np.array_equal(store[5:21:3], rows[5:21:3])
    idx = np.array([0, 3, 4, 9, 19, 20, 22])  # across blocks, disk and memory
    assert np.array_equal(store[idx], rows[idx])
    assert np.array_equal(store[np.array([21])], rows[[21]]) and store[np.array([], int)].shape == (0, 5, 2)


def test_extend_and_pickle_keep_the_rows(rows_and_store):
    rows, store = rows_and_store
    store.extend(rows[:10])
    both = np.concatenate([rows, rows[:10]])
    assert np.array_equal(store[:], both)
    again = pickle.loads(pickle.dumps(store))
    assert np.array_equal(again[:], both) and len(again) == len(both)


def test_points_from_spilled_midlines_are_those_from_memory():
    """The clip-wide step reads the midlines back in blocks: the same points, bit for bit."""
    import dataclasses

    from fishtrack.config import TrackConfig
    from fishtrack.points.segment import estimate_background
    from fishtrack.points.tracker import Observations, observe_frames, points_from_observations
    from fishtrack.synth import scene as synth

    scene = dataclasses.replace(synth.PRESETS["arc"], n_frames=60)
    frames = [(i, np.ascontiguousarray(f[..., 1])) for i, f in synth.render(scene, rng=np.random.default_rng(0))]
    config = TrackConfig()
    bg = estimate_background(np.stack([f for _, f in frames[::4]]))
    in_memory, n_border = observe_frames(frames, bg, config, frames[0][1].shape, keep_from=0)
    assert isinstance(in_memory.midlines, np.ndarray) and in_memory.found.sum() > 50
    spilled = in_memory.trimmed()
    spilled.midlines = SpilledMidlines(config.n_midline_points, block_rows=7)
    spilled.midlines.extend(in_memory.midlines[:len(in_memory)])
    assert spilled.midlines.n_on_disk == 56
    a = points_from_observations(in_memory, background=bg, config=config, fps=30.0, n_border=n_border)
    b = points_from_observations(spilled, background=bg, config=config, fps=30.0, n_border=n_border)
    assert a.equals(b) and a["mid_x_px"].notna().sum() > 50
    assert isinstance(Observations(41, spill=True).midlines, SpilledMidlines)
