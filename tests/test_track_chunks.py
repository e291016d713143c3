"""`track_points(..., workers=N)`: the clip split into chunks tracked in parallel
processes gives the one-process result: the same frames, the same points, the same
head-tail identity across the seams (checked against the synthetic truth), also when a
seam falls where the fish is missing.

The chunk threshold (`fishtrack.points.parallel.MIN_CHUNK_FRAMES`, 200 frames a chunk) is lowered for
these ~240-frame clips so that two chunks of 120 frames are used.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from truth_checks import n_swaps

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.errors import UsageError
from fishtrack.io.tables import read_points_csv
from fishtrack.points import parallel
from fishtrack.synth import scene as synth
from fishtrack.video.reader import write_video

XY = ["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px", "width_px"]


@pytest.fixture(autouse=True)
def _small_chunks(monkeypatch):
    monkeypatch.setattr(parallel, "MIN_CHUNK_FRAMES", 100)


@pytest.fixture(scope="module")
def long_straight(synth_video):
    return synth_video("straight", seed=11, options=("n_frames=240", "noise_std=2"))




def _assert_same(p1: pd.DataFrame, p2: pd.DataFrame, atol_px: float = 1e-6, atol_quality: float = 1e-9):
    assert p2.frame.tolist() == p1.frame.tolist()
    a, b = p1[XY].to_numpy(float), p2[XY].to_numpy(float)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(b, a, rtol=0, atol=atol_px, equal_nan=True)
    np.testing.assert_allclose(p2.quality.to_numpy(), p1.quality.to_numpy(), rtol=0, atol=atol_quality)
    np.testing.assert_allclose(p2.time_s.to_numpy(), p1.time_s.to_numpy(), rtol=0, atol=1e-12)


def test_two_workers_equal_one_worker_without_background_updates(long_straight):
    cfg = TrackConfig(background_update_every=0)
    d1, d2 = {}, {}
    p1 = pipeline.track_points(long_straight.path, config=cfg, diagnostics=d1)
    p2 = pipeline.track_points(long_straight.path, config=cfg, workers=2, diagnostics=d2)
    assert d2.get("workers") == 2 and "workers" not in d1  # the chunked path really ran
    assert p2.frame.tolist() == list(range(240))  # exact frames, none lost or doubled at the seam
    _assert_same(p1, p2)
    assert n_swaps(p2, long_straight.truth) == 0


def test_two_workers_with_background_updates_and_truth(long_straight):
    """Default config: the selective background refresh restarts from the clip's
    background in the second chunk, so after the seam the points may differ from one
    process by a fraction of a pixel (noise blended into the background differs); the
    first chunk's points are the same computation as one process and must be identical
    (its quality uses the clip's median length, which the second chunk moves a little) up
    to half the mid's running-median window before the seam."""
    d1, d2 = {}, {}
    p1 = pipeline.track_points(long_straight.path, diagnostics=d1)
    p2 = pipeline.track_points(long_straight.path, workers=2, diagnostics=d2)
    assert d2.get("workers") == 2
    assert p2.frame.tolist() == list(range(240))
    before = 120 - TrackConfig().mid_window_frames // 2
    _assert_same(p1[p1.frame < before], p2[p2.frame < before], atol_quality=1e-3)
    _assert_same(p1, p2, atol_px=0.5, atol_quality=0.05)
    assert d2["n_frames"] == d1["n_frames"] == 240
    assert d2["n_frames_missing"] == d1["n_frames_missing"]
    truth = long_straight.truth
    assert n_swaps(p2, truth) == 0
    # the frames each side of the seam (120) are where the truth says
    seam = p2.set_index("frame").loc[115:125]
    t = truth.set_index("frame").loc[115:125]
    err = np.hypot(seam.head_x_px - t.head_x_px, seam.head_y_px - t.head_y_px)
    assert float(err.max()) < 3.0


def test_selection_with_step_chunks_on_the_grid(long_straight, monkeypatch):
    monkeypatch.setattr(parallel, "MIN_CHUNK_FRAMES", 50)
    sel = SelectionConfig(start=7, end=231, step=2)
    cfg = TrackConfig(background_update_every=0)
    p1 = pipeline.track_points(long_straight.path, selection=sel, config=cfg)
    d2 = {}
    p2 = pipeline.track_points(long_straight.path, selection=sel, config=cfg, workers=2, diagnostics=d2)
    assert d2.get("workers") == 2
    assert p2.frame.tolist() == list(range(7, 232, 2))
    _assert_same(p1, p2)


def test_short_selection_stays_in_one_process(long_straight, monkeypatch):
    monkeypatch.setattr(parallel, "MIN_CHUNK_FRAMES", 200)
    d = {}
    p = pipeline.track_points(long_straight.path, workers=2, diagnostics=d)
    assert "workers" not in d and len(p) == 240


@pytest.fixture(scope="module")
def gap_video(tmp_path_factory):
    """A 240-frame straight swim with the fish absent in frames 112..127 (the seam of
    two chunks is frame 120): those frames are replaced by the empty tank. Noise-free,
    so the background refresh changes nothing and chunks must equal one process."""
    scene = pipeline.synth_scene("straight", options=["n_frames=240", "noise_std=0"])
    frames = [f for _, f in synth.render(scene, rng=np.random.default_rng(4))]
    empty = np.median(np.stack(frames[::8]), axis=0).astype(np.uint8)  # the fish moves: the median is the tank
    gap = range(112, 128)
    out = tmp_path_factory.mktemp("gap") / "gap.avi"
    write_video(out, [empty.copy() if i in gap else f for i, f in enumerate(frames)], fps=scene.fps, codec="ffv1")
    return out, synth.truth(scene), gap


def test_seam_where_the_fish_is_missing(gap_video):
    path, truth, gap = gap_video
    p1 = pipeline.track_points(path)
    d2 = {}
    p2 = pipeline.track_points(path, workers=2, diagnostics=d2)
    assert d2.get("workers") == 2
    _assert_same(p1, p2)
    missing = p2.set_index("frame").loc[list(gap)]
    assert missing.head_x_px.isna().all() and (missing.quality == 0).all()
    found = p2[~p2.frame.isin(list(gap))]
    assert found.head_x_px.notna().mean() > 0.95
    assert n_swaps(p2, truth) == 0  # identity right on both sides of the gap at the seam


def test_colour_video_chunks_match_truth(synth_video):
    """Colour video with background updates: each chunk restarts the slow selective
    background refresh from the clip's background, so points may differ slightly from one
    process after the seam; they must stay as accurate and identity-consistent. With the
    updates off the chunks give the one-process result exactly."""
    v = synth_video("colour-robot", seed=12, options=("n_frames=240",))
    p2 = pipeline.track_points(v.path, workers=2)
    assert p2.frame.tolist() == list(range(240))
    assert n_swaps(p2, v.truth) == 0
    t = v.truth.set_index("frame").loc[p2.frame]
    err = np.hypot(p2.head_x_px.values - t.head_x_px.values, p2.head_y_px.values - t.head_y_px.values)
    assert np.nanmedian(err) <= 1.0 and np.isfinite(err).mean() > 0.95
    cfg = TrackConfig(background_update_every=0)
    _assert_same(pipeline.track_points(v.path, config=cfg), pipeline.track_points(v.path, config=cfg, workers=2))


def test_invalid_workers_is_a_usage_error(long_straight):
    with pytest.raises(UsageError, match="workers must be >= 1, but got 0"):
        pipeline.track_points(long_straight.path, workers=0)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fishtrack", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_cli_track_workers(long_straight, tmp_path):
    bad = _cli("track", long_straight.path, "--out", tmp_path / "bad", "--workers", "0")
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].endswith("--workers must be >= 1, but got 0")
    assert "Traceback" not in bad.stderr
    ok = _cli("track", long_straight.path, "--out", tmp_path / "w2", "--workers", "2")
    assert ok.returncode == 0, ok.stderr
    pts = read_points_csv(tmp_path / "w2" / "points.csv")
    assert pts.frame.tolist() == list(range(240))  # 2 x 120 frames < 2 x 200: one process, same file
    assert n_swaps(pts, long_straight.truth) == 0


def test_cli_analyze_rejects_zero_workers(long_straight, tmp_path):
    bad = _cli("analyze", long_straight.path, "--out", tmp_path / "a", "--workers", "0", "--no-report")
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].endswith("--workers must be >= 1, but got 0")
    assert "Traceback" not in bad.stderr and not (tmp_path / "a").exists()
