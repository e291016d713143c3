"""Which object is the fish, chosen over the whole clip (`fishtrack.points.acquire`).

The 'probe' preset reproduces larva_touch_probe.mov's: a faint thin rod, more massive
than the fish (longer, fainter), sweeping beside it; fishtrack 0.2 chose the rod in the
first frame and followed it (its points 130 px from the fish, median).

The 'glare-band' preset reproduces the held-out robot footage's first failure class: a
red robot beside a bright glare band along the tank's top edge, which lasts the clip's
first 1.2 s and then fades. The tracker that took the first frame's most massive
component followed the band, learnt its size, and then refused the fish in every frame
(fishtrack 0.2: 0 of 60 frames found, ``body_length_px`` 376 for a 61 px fish); each test
here fails on it. Truth is the synth truth CSV.
"""
from __future__ import annotations

import numpy as np
import pytest
from truth_checks import n_swaps

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.points.segment import estimate_background


def _err(m, key):
    return np.hypot(m[f"{key}_x_px"] - m[f"{key}_x_px_t"], m[f"{key}_y_px"] - m[f"{key}_y_px_t"]).to_numpy()


@pytest.fixture(scope="module")
def glare(synth_video):
    sv = synth_video(preset="glare-band", seed=3)
    diag: dict = {}
    pts = pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig(), diagnostics=diag)
    return sv, pts, diag, sv.truth.merge(pts, on="frame", suffixes=("_t", ""))


def test_glare_band_does_not_lock_the_fish_out(glare):
    sv, pts, diag, m = glare
    head = _err(m, "head")
    found = np.isfinite(head)
    assert found.mean() >= 0.95, f"fish found in {found.sum()} of {len(m)} frames"
    assert np.median(head[found]) < 2.0 and np.percentile(head[found], 95) < 4.0
    assert n_swaps(pts, sv.truth) == 0
    true_length = np.median(np.hypot(sv.truth.head_x_px - sv.truth.tail_x_px, sv.truth.head_y_px - sv.truth.tail_y_px))
    assert abs(diag["body_length_px"] / true_length - 1) < 0.15


def test_a_probe_is_not_taken_for_the_fish(synth_video):
    sv = synth_video(preset="probe", seed=2)
    pts = pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig())
    m = sv.truth.merge(pts, on="frame", suffixes=("_t", ""))
    head, found = _err(m, "head"), np.isfinite(m.head_x_px.to_numpy())
    assert found.mean() >= 0.8  # the fish touches the probe in the last frames: missing, not the probe
    assert np.percentile(head[found], 95) < 2.0
    assert n_swaps(pts, sv.truth) == 0


def test_the_glare_band_is_set_aside(glare):
    _, _, diag, _ = glare
    acq = diag["acquisition"]
    assert acq["n_set_aside_large_or_along_edge"] > 0  # the band is there, in the first samples
    assert acq["chosen"]["n_sample_frames_matched"] >= 0.8 * acq["n_sample_frames"]


def test_missing_frames_say_why(synth_video):
    """The fish leaving through the edge, refused at the border: every missing frame has
    a reason, the counts add up, and the listed frames are those with NaN points."""
    sv = synth_video(preset="leaving", seed=1)
    diag: dict = {}
    pts = pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig(refuse_at_border=True),
                                diagnostics=diag)
    missing = set(pts.frame[pts[["head_x_px", "mid_x_px", "tail_x_px"]].isna().all(axis=1)])
    counts, runs = diag["n_frames_missing_by_reason"], diag["frames_missing_by_reason"]
    assert sum(counts.values()) == diag["n_frames_missing"] == len(missing) > 0
    listed = {f for rs in runs.values() for a, b in rs for f in range(a, b + 1)}
    assert listed == missing
    # the frames where the truth's fish is partly out of view (from 40 % in view; less
    # is also too small a fish) are missing for that reason, those without it for none
    def frames_of(reason):
        return {f for a, b in runs.get(reason, []) for f in range(a, b + 1)}

    in_view = sv.truth.set_index("frame").in_view_frac
    cut = set(in_view.index[(in_view >= 0.4) & (in_view < 0.97)]) & missing
    assert cut and cut <= frames_of("cut by the edge")
    gone = set(in_view.index[in_view <= 0.0])
    assert gone and gone <= frames_of("no candidate")


def test_acquire_prefers_the_consistent_fish_to_an_edge_region():
    """Hand-drawn frames: a bright bar along the top edge in every sample, larger and
    stronger than the fish, and one small elongated fish moving across; the fish is chosen,
    with its own area, and anchored where it is in each frame."""
    import cv2

    from fishtrack.points.acquire import acquire_fish

    rng = np.random.default_rng(0)
    n, h, w = 12, 120, 200
    frames = np.full((n, h, w), 200, np.uint8)
    centres = []
    for k in range(n):
        f = frames[k]
        f[:] = np.clip(200 + rng.normal(0, 2, (h, w)), 0, 255).astype(np.uint8)
        if k < 5:  # the bar: in the first frames only, so the background does not have it
            f[:18, :] = 20
        c = (30 + 12 * k, 70)
        cv2.ellipse(f, c, (14, 4), 10, 0, 360, 60, -1)
        centres.append(c)
    bg = estimate_background(frames, inpaint_static=False, register=False)
    acq = acquire_fish(frames, bg, high=6 * bg.noise, low=3 * bg.noise, min_area=12, indices=range(100, 100 + n))
    assert acq.found
    assert 0.7 < acq.area_px / (np.pi * 14 * 4) < 1.4
    assert acq.report["n_set_aside_large_or_along_edge"] >= 5
    for k, c in enumerate(centres):
        (x, y), _ = acq.anchors[100 + k]
        assert np.hypot(x - c[0], y - c[1]) < 2.0
