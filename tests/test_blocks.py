"""The clip-wide step read block by block (`points_from_observations` with `block_frames`)
gives the points of one pass over the whole clip, bit for bit, and its streaming parts
equal their whole-array counterparts: the exact median against ``np.nanmedian``, the
streamed head-tail identity against `resolve_head_tail` over the whole clip's arrays."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from fishtrack.config import TrackConfig
from fishtrack.points import streaming
from fishtrack.points import tracker as T
from fishtrack.points.segment import estimate_background
from fishtrack.synth import scene as synth


def _observed(preset: str, n_frames: int, **options):
    scene = dataclasses.replace(synth.PRESETS[preset], n_frames=n_frames, **options)
    frames = [(i, np.ascontiguousarray(f[..., 1])) for i, f in synth.render(scene, rng=np.random.default_rng(1))]
    bg = estimate_background(np.stack([f for _, f in frames[::8]]))
    config = TrackConfig()
    obs, n_border = T.observe_frames(frames, bg, config, frames[0][1].shape)  # spilled: one process
    return obs, bg, config, n_border


@pytest.fixture(scope="module")
def leaving():
    """A fish swimming out of the frame: whole, cut by the edge, then gone."""
    return _observed("leaving", 110)


@pytest.fixture(scope="module")
def arc():
    return _observed("arc", 300, width_px=200, height_px=150)


@pytest.mark.parametrize("clip", ["leaving", "arc"])
def test_points_in_small_blocks_are_the_whole_clips(clip, request):
    obs, bg, config, n_border = request.getfixturevalue(clip)
    assert obs.spilled and len(obs) > 100
    runs = {}
    for size in (len(obs), 7, 33):  # one block, then many (blocks shorter than the running medians' window)
        diag, lines = {}, []
        pts = T.points_from_observations(obs, background=bg, config=config, fps=30.0, n_border=n_border,
                                         diagnostics=diag, midlines=lines, block_frames=size)
        runs[size] = pts, diag, lines[0]
    whole, whole_diag, whole_lines = runs[len(obs)]
    assert whole["head_x_px"].notna().sum() > 40
    for size in (7, 33):
        pts, diag, lines = runs[size]
        assert pts.equals(whole), size
        assert diag == whole_diag, size
        np.testing.assert_array_equal(lines.xy_px, whole_lines.xy_px)
        np.testing.assert_array_equal(lines.frame, whole_lines.frame)


def test_leaving_clip_has_what_the_blocks_must_carry(leaving):
    """The check above means something: cut frames and frames without a fish, in runs
    that cross the blocks' seams."""
    obs, bg, config, n_border = leaving
    diag: dict = {}
    T.points_from_observations(obs, background=bg, config=config, fps=30.0, diagnostics=diag, block_frames=7)
    assert diag["n_frames_cut_by_edge"] > 7 and diag["n_frames_missing"] > 7
    assert any(b - a >= 7 for a, b in diag["frames_cut_by_edge"])


@pytest.mark.parametrize("clip", ["leaving", "arc"])
def test_the_streamed_identity_is_resolve_head_tail_over_the_whole_clip(clip, request):
    obs, bg, config, _ = request.getfixturevalue(clip)
    medians = T._clip_medians(obs, 11)
    b = T._judged_block(obs.rows(0, len(obs)), medians)
    uncut = (np.isfinite(b.length) & ~b.cut).any()
    whole = T.resolve_head_tail(b.end_a, b.end_b, b.centre, b.evidence,
                                np.where(b.cut, np.nan, b.length) if uncut else b.length,
                                flip_cost=config.flip_cost, motion_weight=config.motion_weight)
    for size in (5, 11, 64):
        np.testing.assert_array_equal(T._head_is_a(obs, medians, config, size), whole)


@pytest.mark.parametrize("back_rows", [1, 2, 7, 1000])
def test_the_backward_pass_in_blocks_is_the_whole_arrays(monkeypatch, back_rows):
    """`StreamingHeadTail.decide` reads its back pointers from disk `_BACK_ROWS` rows at a
    time, from the last block: the states of one backward pass over all of them."""
    from fishtrack.points import _kernels as K

    rng = np.random.default_rng(3)
    n = 500
    back = rng.integers(0, 2, (n, 2)).astype(np.int8)  # random pointers: the path switches often
    swaps = rng.random(n) < 0.3
    acc = (2.5, 1.5)
    want_state = K.viterbi_backward(back, *acc)
    assert 0 < want_state.sum() < n - 1 and (np.diff(want_state) != 0).sum() > 50
    want = np.where(swaps, want_state != 0, want_state == 0)
    monkeypatch.setattr(streaming, "_BACK_ROWS", back_rows)
    decider = streaming.StreamingHeadTail(body_len=10, flip_cost=1, motion_weight=1, hard_margin=0.5, sparse=False,
                                          n_found=n)
    for a in range(0, n, 64):  # as `add` keeps them, block by block
        decider.backs.extend(back[a:a + 64])
        decider.swaps.extend(swaps[a:a + 64])
    decider.done, decider.acc = n, acc
    np.testing.assert_array_equal(decider.decide(), want)


def test_the_streamed_identity_of_stills_far_apart_is_the_whole_clips():
    """Sparse stills: the ends matched on the body's orientation (`_sparse_moves`)."""
    obs, bg, config, _ = _observed("sparse-stills", 30)
    medians = T._clip_medians(obs, 4)
    assert medians["sparse"]
    b = T._judged_block(obs.rows(0, len(obs)), medians)
    whole = T.resolve_head_tail(b.end_a, b.end_b, b.centre, b.evidence, np.where(b.cut, np.nan, b.length),
                                flip_cost=config.flip_cost, motion_weight=config.motion_weight)
    np.testing.assert_array_equal(T._head_is_a(obs, medians, config, 4), whole)


@pytest.mark.parametrize("n", [0, 1, 2, 7, 1000, 1001])
def test_the_streaming_median_is_nanmedian_exactly(monkeypatch, n):
    monkeypatch.setattr(streaming, "_SORT_AT_MOST", 16)  # narrow the histogram over several passes
    rng = np.random.default_rng(n)
    values = np.round(rng.normal(100.0, 15.0, n), 1)  # ties
    values[rng.random(n) < 0.1] = np.nan
    blocks = [values[i:i + 97] for i in range(0, n, 97)]
    got = streaming.streaming_median(lambda: iter(blocks))
    expected = np.nanmedian(values) if np.isfinite(values).any() else np.nan
    assert (np.isnan(got) and np.isnan(expected)) or got == expected
    same = np.full(50, 3.25)
    assert streaming.streaming_median(lambda: iter([same[:20], same[20:]])) == 3.25


def test_the_streamed_quality_is_the_whole_clips():
    """`calibrated_blocks` (the clip spilled, its medians found over passes) gives the
    quality `frame_quality` gives the whole clip's arrays, for any block size."""
    from fishtrack.points.quality import calibrated_blocks, frame_quality

    rng = np.random.default_rng(5)
    n = 250
    t = np.arange(n)
    head = np.column_stack([100 + 2 * t, 50 + 5 * np.sin(t / 5)]) + rng.normal(0, 0.5, (n, 2))
    mid, tail = head - [20, 0] + rng.normal(0, 0.5, (n, 2)), head - [45, 0] + rng.normal(0, 1.0, (n, 2))
    for p, frac in ((head, 0.05), (mid, 0.02), (tail, 0.08)):
        p[rng.random(n) < frac] = np.nan
    cut = rng.random(n) < 0.1
    detection = np.where(rng.random(n) < 0.05, 0.0, rng.uniform(0.2, 1.0, n))
    length, area = rng.normal(45, 3, n), rng.normal(400, 30, n)
    width = rng.normal(9, 0.5, n)
    length[rng.random(n) < 0.05] = np.nan
    df = pd.DataFrame({"frame": t, "time_s": t / 30.0, "head_x_px": head[:, 0], "head_y_px": head[:, 1],
                       "mid_x_px": mid[:, 0], "mid_y_px": mid[:, 1], "tail_x_px": tail[:, 0],
                       "tail_y_px": tail[:, 1], "width_px": width, "source": "auto", "quality": 0.0})
    lines = rng.normal(0, 1, (n, 21, 2)).astype(np.float32)
    expected = np.clip(frame_quality(detection, length, width, area, (head, mid, tail), cut), 0, 1)
    assert 0.05 < np.mean(expected > 0.5) < 0.95  # the case has good and bad frames
    for size in (n, 37, 1):
        blocks = ((df.iloc[a:a + size], lines[a:a + size],
                   (detection[a:a + size], length[a:a + size], area[a:a + size], cut[a:a + size]))
                  for a in range(0, n, size))
        out = list(calibrated_blocks(blocks, size))
        got = pd.concat([d for d, _ in out], ignore_index=True)
        np.testing.assert_allclose(got["quality"], expected, rtol=0, atol=1e-12)
        assert got.drop(columns="quality").equals(df.drop(columns="quality"))
        np.testing.assert_array_equal(np.concatenate([x for _, x in out]), lines)


def test_analyze_says_what_a_long_clip_needs(monkeypatch):
    import types
    import warnings

    from fishtrack.app import analyze

    monkeypatch.setattr(analyze, "ANALYZE_WARN_FRAMES", 1000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        analyze._warn_memory(types.SimpleNamespace(points=range(1000), source="short.csv"))
        analyze._warn_memory(types.SimpleNamespace(points=range(400_000), source="long.csv"), available=2e9)
        analyze._warn_memory(types.SimpleNamespace(points=range(400_000), source="long.csv"), available=64e9)
    assert len(caught) == 2
    short, ample = (str(w.message) for w in caught)
    # 279 MB + 400,000 x 10.3 KB = 4.40 GB
    assert "'long.csv'" in short and "400000 frames" in short and "4.4 GB" in short and "\n" not in short
    assert "more than the 2.0 GB available" in short and "--start/--end" in short
    assert "of the 64.0 GB available" in ample and "--start" not in ample


def _points_table(rng, n, quality_hi=1.0, width_nan=0.1):
    width = rng.normal(12.0, 1.5, n)
    width[rng.random(n) < width_nan] = np.nan
    width[rng.random(n) < 0.05] = 0.0  # not usable either
    quality = rng.uniform(0.0, quality_hi, n)
    quality[rng.random(n) < 0.05] = np.nan  # counts as good
    table = pd.DataFrame({c: rng.normal(50, 5, n) for c in ("head_x_px", "head_y_px", "mid_x_px", "mid_y_px",
                                                             "tail_x_px", "tail_y_px")})
    return table.assign(width_px=width, quality=quality)


@pytest.mark.parametrize("case", ["mixed", "first-unusable", "none-good", "good-late", "none-usable"])
def test_the_widths_track_keeps_calibrate_as_the_whole_table(case):
    """`run_track` keeps only the widths the body-width calibration can choose: the
    calibration (scale, spread, quartiles, frames used, first-frame scale) or its error is
    the whole table's."""
    from fishtrack.app.track import _CalibrationColumns
    from fishtrack.config import CalibrationConfig
    from fishtrack.errors import PointsError
    from fishtrack.kinematics.calibration import compute_calibration

    rng = np.random.default_rng(len(case))
    table = _points_table(rng, 300, quality_hi=0.45 if case == "none-good" else 1.0)
    if case == "none-good":
        table["quality"] = table["quality"].fillna(0.2)  # the fallback: every usable width
    if case == "first-unusable":
        table.loc[0, "width_px"] = np.nan
    if case == "good-late":  # low quality, then good frames from the middle of a block on
        table["quality"] = np.where(np.arange(300) < 150, 0.2, 0.9)
    if case == "none-usable":
        table["width_px"] = np.nan
    kept = _CalibrationColumns(CalibrationConfig())
    assert kept.widths_only
    for a in range(0, 300, 64):
        kept.add(table.iloc[a:a + 64])
    assert len(kept.table()) < 300 or case == "none-usable"

    def calibration(points):
        try:
            return compute_calibration(points, CalibrationConfig(), source="p.csv").to_dict()
        except PointsError as exc:
            return str(exc)
    want = calibration(table)
    assert isinstance(want, str) == (case == "none-usable")
    assert calibration(kept.table()) == want
