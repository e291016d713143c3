"""A shadow that follows the fish (issue 17, the held-out robot footage's third failure class).

The 'shadow' preset: a red robot in a blue tank under caustics, its own shadow on the tank
floor half a body width beside it (the silhouette offset by 6 px, blurred, taking 60 % of
the floor's light), joined to it in every frame; the robot turns, so the shadow reaches out
beyond the tail, the side and the snout in turn. Truth is the synth truth (the fish's, not
the shadow's).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from truth_checks import n_swaps

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.synth import scene as synth


def _err(m, key):
    return np.hypot(m[f"{key}_x_px"] - m[f"{key}_x_px_t"], m[f"{key}_y_px"] - m[f"{key}_y_px_t"]).to_numpy()


def test_the_shadow_darkens_the_floor_beside_the_fish_on_its_side_only():
    """The rendered shadow: beside the fish in the direction of its offset the floor is
    darker than the same scene without a shadow, on the opposite side it is not, and the
    fish itself keeps its colour."""
    scene = synth.PRESETS["shadow"]
    plain = dataclasses.replace(scene, shadow_strength=0.0)
    frame_idx = 30
    (_, shaded), = synth.render(scene, rng=np.random.default_rng(0), frames=[frame_idx])
    (_, bare), = synth.render(plain, rng=np.random.default_rng(0), frames=[frame_idx])
    body, _ = synth.fish_coverage(scene, time_s=frame_idx / scene.fps)
    a = math.radians(scene.shadow_angle_deg)
    shift = (round(scene.shadow_px * math.sin(a)), round(scene.shadow_px * math.cos(a)))  # (rows, cols)
    beyond = np.roll(body > 0.99, shift, axis=(0, 1)) & (body == 0)  # where only the shadow falls
    opposite = np.roll(body > 0.99, (-shift[0], -shift[1]), axis=(0, 1)) & (body == 0)
    darker = bare.astype(float).sum(axis=2) - shaded.astype(float).sum(axis=2)
    assert beyond.sum() > 20 and np.median(darker[beyond]) > 0.3 * bare[beyond].astype(float).sum(axis=1).mean()
    assert abs(np.median(darker[opposite])) < 10
    inside = body > 0.99
    assert np.abs(darker[inside]).max() <= 3  # the fish is drawn over its shadow (rounding and noise aside)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_shadow_joined_to_the_fish_does_not_move_its_points(synth_video, seed):
    sv = synth_video(preset="shadow", seed=seed)
    pts = pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig())
    m = sv.truth.merge(pts, on="frame", suffixes=("_t", ""))
    head, tail = _err(m, "head"), _err(m, "tail")
    assert np.isfinite(head).mean() >= 0.95
    assert np.nanmedian(head) <= 2.0
    assert n_swaps(pts, sv.truth) == 0
    # the tail point never lands beyond the body, on the shadow
    assert (tail <= 3.0).mean() >= 0.95, f"tail within 3 px in {(tail <= 3.0).mean():.1%} of frames"
    assert abs(np.nanmedian(pts.width_px) / np.median(sv.truth.width_px) - 1) < 0.1  # the shadow is not body


#: the same scene in grey: a dark fish on a light floor, its shadow at about half its contrast
GREY = ("background_rgb=200,200,200", "fish_rgb=60,60,60", "shadow_strength=0.35")


@pytest.mark.xfail(strict=True, reason="known limit (docs/tracking.md): in grey video a shadow at half the fish's "
                                       "contrast joined to the snout carries the head onto it")
def test_a_grey_shadow_at_half_the_contrast_does_not_move_the_head(synth_video):
    """In grey there is no colour to tell the shadow from the fish: fishtrack 0.4 puts the
    head on the shadow where it reaches beyond the snout (head within 3 px in 76 % of the
    frames, 95th percentile 7.3 px, on seed 0)."""
    sv = synth_video(preset="shadow", seed=0, options=GREY)
    pts = pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig())
    head = _err(sv.truth.merge(pts, on="frame", suffixes=("_t", "")), "head")
    assert np.nanpercentile(head, 95) <= 3.0
