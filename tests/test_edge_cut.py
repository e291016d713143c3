"""A fish cut by the frame's edge: the points in view are reported, the cut ones are NaN.

Against synthetic truth (`fishtrack.synth.scene`): the 'leaving' scene started with the
fish half out of the left edge, swimming in head first (its tail cut by the edge for the
first 22 frames, its snout leaving the right edge in the last two), and the 'leaving'
preset itself (the fish swims out of the right edge head first, so the tail is the end
left in view). Every test here fails on the tracker that refused such frames whole
(``TrackConfig(refuse_at_border=True)``, the default before), except where it says it
checks that option.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fishtrack.app import pipeline
from fishtrack.config import CalibrationConfig, SelectionConfig, TrackConfig
from fishtrack.io.tables import read_json
from fishtrack.kinematics.calibration import compute_calibration
from fishtrack.schema import POINT_COLUMNS

#: The fish enters from the left edge, tail cut, and swims across the frame.
ENTERING = dict(preset="leaving", seed=7, options=("start_x_px=30", "n_frames=80", "ramp_s=0.0"))
EDGE_PX = 3.0  # a truth point this close to the border (or outside) counts as cut


def _inside(truth: pd.DataFrame, key: str, scene, margin: float = EDGE_PX) -> np.ndarray:
    x, y = truth[f"{key}_x_px"].to_numpy(), truth[f"{key}_y_px"].to_numpy()
    return ((x >= margin - 0.5) & (x <= scene.width_px - 0.5 - margin)
            & (y >= margin - 0.5) & (y <= scene.height_px - 0.5 - margin))


def _err(m: pd.DataFrame, key: str) -> np.ndarray:
    return np.hypot(m[f"{key}_x_px"] - m[f"{key}_x_px_t"], m[f"{key}_y_px"] - m[f"{key}_y_px_t"]).to_numpy()


_CACHE: dict = {}


def _tracked(sv, **config):
    key = (str(sv.path), tuple(sorted(config.items())))
    if key not in _CACHE:
        diag: dict = {}
        pts = pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig(**config),
                                    diagnostics=diag)
        _CACHE[key] = (pts, diag)
    pts, diag = _CACHE[key]
    m = sv.truth.merge(pts, on="frame", suffixes=("_t", ""))
    return pts, diag, m


@pytest.fixture(scope="module")
def entering(synth_video):
    return synth_video(**ENTERING)


def _found(m, key):
    return np.isfinite(m[f"{key}_x_px"].to_numpy())


def test_head_reported_while_the_tail_is_cut(entering):
    """Frames with the true snout inside and the true tail tip out of view (or within
    3 px of the border): the head is reported, within 2 px of the truth, whenever at
    least three quarters of the outline is in view."""
    _, _, m = _tracked(entering)
    sc = entering.scene
    tail_cut = _inside(m, "head", sc) & ~_inside(m, "tail", sc)
    assert tail_cut.sum() >= 15  # the scene does cut the tail
    mostly = tail_cut & (m.in_view_frac.to_numpy() >= 0.75)
    head = _found(m, "head")
    assert head[mostly].mean() >= 0.9
    assert np.all(_err(m, "head")[tail_cut & head] <= 2.0)
    # mid (the widest section is in view in all these frames): reported and right
    assert _found(m, "mid")[mostly].mean() >= 0.9
    assert np.all(_err(m, "mid")[tail_cut & _found(m, "mid")] <= 3.5)


def test_a_cut_tail_is_nan_never_a_wrong_point(entering):
    """Where the true tail tip is out of view or within 3 px of the border, the tracked
    tail is NaN or within 3 px of the truth -- in frames where the fish is reported."""
    _, _, m = _tracked(entering)
    sc = entering.scene
    tail_out = ~_inside(m, "tail", sc)
    reported = tail_out & _found(m, "head")
    assert reported.sum() >= 10  # the frames are reported (the head), not refused whole
    tail_err = _err(m, "tail")
    assert np.all(~_found(m, "tail")[tail_out] | (tail_err[tail_out] <= 3.0))
    # and the same for the snout leaving the right edge at the end of the clip
    head_out = ~_inside(m, "head", sc)
    assert np.all(~_found(m, "head")[head_out] | (_err(m, "head")[head_out] <= 3.0))


def test_cut_frames_have_lower_quality_and_no_swaps(entering):
    _, _, m = _tracked(entering)
    sc = entering.scene
    whole = m.in_view_frac.to_numpy() >= 0.999
    head = _found(m, "head")
    cut_reported = ~whole & (head | _found(m, "tail"))
    assert cut_reported.sum() >= 10
    q = m.quality.to_numpy()
    assert q[cut_reported].max() <= 0.5
    assert q[cut_reported].max() < q[whole & head].min()
    # no head-tail swap: the reported head is never nearer the true tail (the identity
    # of a cut frame comes from the clip-wide pass, not from which end is visible)
    d_head = np.hypot(m.head_x_px - m.head_x_px_t, m.head_y_px - m.head_y_px_t).to_numpy()
    d_tail = np.hypot(m.head_x_px - m.tail_x_px_t, m.head_y_px - m.tail_y_px_t).to_numpy()
    assert not (d_tail[head] < d_head[head]).any()
    # frames with nothing reported have quality 0, as before
    none = ~head & ~_found(m, "mid") & ~_found(m, "tail")
    assert (q[none] == 0).all()
    assert _inside(m, "head", sc)[cut_reported & head].all()


def test_fish_leaving_head_first_keeps_the_tail_not_a_false_head(leaving_video):
    """The 'leaving' preset: the snout leaves the right edge first. While it is cut the
    visible end is the tail, reported as the tail (within 3 px) and never as the head:
    the cut end gives no shape evidence, so a blunt cut is not taken for a snout."""
    _, _, m = _tracked(leaving_video)
    sc = leaving_video.scene
    head_out = ~_inside(m, "head", sc) & _inside(m, "tail", sc)
    head, tail = _found(m, "head"), _found(m, "tail")
    tail_only = head_out & tail
    assert tail_only.sum() >= 10
    assert np.all(_err(m, "tail")[tail_only] <= 3.0)
    assert np.all(~head[head_out] | (_err(m, "head")[head_out] <= 3.0))
    # the reported tail is never nearer the true head
    d_tail = np.hypot(m.tail_x_px - m.tail_x_px_t, m.tail_y_px - m.tail_y_px_t).to_numpy()
    d_head = np.hypot(m.tail_x_px - m.head_x_px_t, m.tail_y_px - m.head_y_px_t).to_numpy()
    assert not (d_head[tail] < d_tail[tail]).any()


def test_width_only_where_the_widest_section_is_in_view(leaving_video, entering):
    """width_px is NaN wherever mid is (the widest section cut), so the body-width
    calibration, a median over frames, leaves those frames out; from the cut frames
    alone it still gives the true scale."""
    for sv in (leaving_video, entering):
        _, _, m = _tracked(sv)
        mid, width = _found(m, "mid"), np.isfinite(m.width_px.to_numpy())
        assert np.array_equal(mid, width)
        whole = m.in_view_frac.to_numpy() >= 0.999
        # the true widest section within its half width (+3 px) of the border: NaN
        half = 0.5 * m.width_px_t.to_numpy()
        near = ~_inside(m, "mid", sv.scene, margin=half + EDGE_PX)
        assert not width[near].any()
        cut = ~whole & width
        assert cut.sum() >= (5 if sv is entering else 1)  # the leaving fish's head goes first
        rel = np.abs(m.width_px.to_numpy()[cut] / m.width_px_t.to_numpy()[cut] - 1)
        assert rel.max() <= 0.05
        cal = compute_calibration(m.loc[cut, list(POINT_COLUMNS)].reset_index(drop=True),
                                  CalibrationConfig(body_width_m=sv.scene.body_width_m))
        assert cal.px_per_m == pytest.approx(sv.summary["px_per_m"], rel=0.03)
    # the leaving fish's widest section does leave the view
    _, _, m = _tracked(leaving_video)
    assert (~_found(m, "mid") & _found(m, "tail")).sum() >= 5


def test_refuse_at_border_gives_the_old_all_nan_frames(entering):
    """`refuse_at_border=True`: every frame with the fish touching the edge is NaN with
    quality 0 (the old behaviour), and the frames clear of the edge are the same to
    0 px as with the default; the default reports points in the refused frames."""
    old, old_diag, m_old = _tracked(entering, refuse_at_border=True)
    new, new_diag, m_new = _tracked(entering)
    cut = np.zeros(len(old), bool)
    for first, last in new_diag["frames_cut_by_edge"]:
        cut |= old.frame.between(first, last).to_numpy()
    assert old_diag["n_frames_border"] == cut.sum() >= 20
    cols = ["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px", "width_px"]
    assert old.loc[cut, cols].isna().all().all()
    assert (old.quality[cut] == 0).all()
    # the same points; quality is judged against the clip (its medians, the neighbouring
    # frames: `fishtrack.points.quality`), which the refused frames change a little
    pd.testing.assert_frame_equal(old.loc[~cut].reset_index(drop=True), new.loc[~cut].reset_index(drop=True),
                                  check_exact=False, atol=0.01, rtol=0.0)
    assert old.loc[~cut, cols].equals(new.loc[~cut, cols])
    assert np.isfinite(new.loc[cut, "head_x_px"]).sum() >= 10
    # the frames truly partly out of view are exactly the refused ones (the fish touches)
    assert not cut[(m_old.in_view_frac.to_numpy() >= 0.999) & _inside(m_old, "tail", entering.scene, 6)
                   & _inside(m_old, "head", entering.scene, 6)].any()


def test_track_json_records_the_cut_frames_and_points(entering, tmp_path):
    pipeline.run_track(entering.path, out_dir=tmp_path / "out", selection=SelectionConfig())
    info = read_json(tmp_path / "out" / "track.json")["tracker"]
    _, diag, m = _tracked(entering)
    assert info["n_frames_cut_by_edge"] == diag["n_frames_cut_by_edge"] >= 20
    assert info["n_frames_border"] == 0
    counts = info["n_points_cut_by_edge"]
    assert counts["tail"] >= 15 and counts["head"] >= 1
    assert counts["tail"] <= int((~np.isfinite(m.tail_x_px.to_numpy())).sum())
    runs = info["frames_cut_by_edge"]
    assert runs[0][0] == 0 and all(a <= b for a, b in runs)
    assert sum(b - a + 1 for a, b in runs) == info["n_frames_cut_by_edge"]


class _Background:
    method = "clip"

    def to_dict(self):
        return {"polarity": "dark-on-light"}


def test_a_cut_end_gives_no_shape_evidence():
    """Ten frames of a fish swimming in (+x) from the left edge, snout first: end A is
    the snout, end B lies on the edge. The cut makes B look blunter than A (shape
    evidence for B being the head, strong), but a cut end gives no shape evidence:
    motion decides, and A is the head -- reported, while the cut B is NaN."""
    from fishtrack.points.tracker import Observations, points_from_observations

    obs = Observations(n_midline_points=9)
    C = Observations.COLUMNS
    for k in range(10):
        values, line = obs.slot()
        values[:] = np.nan
        a, b = np.array([100.0 + 3 * k, 50.0]), np.array([0.0, 50.0])
        for name, p in (("end_a", a), ("axis_a", a), ("strict_a", a), ("end_b", b), ("axis_b", b),
                        ("strict_b", b), ("mid", a + [-25.0, 0.0]), ("centre", 0.5 * (a + b))):
            values[C[name]] = p
        values[C["width"]], values[C["length"]], values[C["evidence"]] = 20.0, a[0] - b[0], -0.5
        values[C["s_mid"]], values[C["quality"]], values[C["area"]] = 0.25, 0.9, 1500.0
        values[C["touches"]], values[C["cut_a"]], values[C["cut_b"]], values[C["cut_mid"]] = 1.0, 0.0, 1.0, 0.0
        line[:] = np.linspace(a, b, 9)
        obs.commit(k, True)
    diag: dict = {}
    pts = points_from_observations(obs, background=_Background(), diagnostics=diag)
    assert np.allclose(pts.head_x_px, 100.0 + 3 * np.arange(10))
    assert pts.tail_x_px.isna().all()
    assert (pts.quality <= 0.5).all() and (pts.quality > 0).all()
    assert diag["n_frames_cut_by_edge"] == 10 and diag["n_points_cut_by_edge"]["tail"] == 10
    assert diag["n_frames_missing"] == 0
