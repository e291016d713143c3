"""Sparse stills, short clips and single images (#17 part 3), against the synthetic truth.

The presets 'sparse-stills', 'short-clip' and 'single-still' are a red robot (~60 px)
in a blue 752 x 480 tank with strong moving caustics, written as folders of numbered
JPEG stills (`fishtrack synth OUT` without a suffix) and tracked as image folders.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from truth_checks import n_swaps

from fishtrack.app.synthetic import run_synth
from fishtrack.config import SelectionConfig
from fishtrack.errors import UsageError
from fishtrack.points.clip import track_clip
from fishtrack.points.segment import choose_background
from fishtrack.synth import scene as synth


def _head_errors(points, truth):
    t = truth.set_index("frame").loc[points.frame]
    return np.hypot(points.head_x_px.to_numpy() - t.head_x_px.to_numpy(),
                    points.head_y_px.to_numpy() - t.head_y_px.to_numpy())


def _track(sv, fps, diagnostics=None):
    return track_clip(sv.path, selection=SelectionConfig(fps=fps), diagnostics=diagnostics)


def test_every_kth_keeps_the_same_instants():
    base = synth.PRESETS["colour-robot"]
    sparse = synth.every_kth(base, 7)
    assert sparse.fps == pytest.approx(base.fps / 7) and sparse.n_frames == len(range(0, base.n_frames, 7))
    full, kept = synth.truth(base), synth.truth(sparse)
    cols = ["head_x_px", "head_y_px", "tail_x_px", "tail_y_px"]
    assert np.allclose(kept[cols].to_numpy(), full.iloc[::7][cols].to_numpy(), atol=1e-9)
    with pytest.raises(UsageError, match="k must be >= 1"):
        synth.every_kth(base, 0)


@pytest.mark.parametrize("give_fps", [True, False])
def test_stills_two_body_lengths_apart_are_all_found_without_swaps(synth_video, give_fps):
    # every 50th frame of the 30 frames/s tank: 15 stills 1.67 s apart, the robot moving
    # about two body lengths between them (a one-body-length motion prior refused them)
    sv = synth_video("sparse-stills", options=("fps=0.6", "n_frames=15"), suffix="")
    assert len(list(sv.path.glob("frame_*.jpg"))) == 15
    points = _track(sv, 0.6 if give_fps else None)
    err = _head_errors(points, sv.truth)
    found = np.isfinite(err)
    assert found.mean() >= 0.95, f"found {found.mean():.0%}"
    assert n_swaps(points, sv.truth) == 0
    assert np.median(err[found]) < 1.5 and np.max(err[found]) < 6.0


def test_sparse_stills_preset_is_tracked(synth_video):
    sv = synth_video("sparse-stills", suffix="")
    diag = {}
    points = _track(sv, sv.scene.fps, diag)
    err = _head_errors(points, sv.truth)
    assert np.isfinite(err).all() and n_swaps(points, sv.truth) == 0
    assert np.median(err) < 1.5 and np.percentile(err, 95) < 4.0
    # the robot moved off every place: its stills give a background
    assert diag["background_method"].startswith("median")


def test_ten_frame_clip_uses_each_frames_water_and_keeps_identity(synth_video):
    # 10 frames at 30 frames/s: the robot moves a quarter of its length, so it covers
    # the same place in all of them and their median holds it
    sv = synth_video("short-clip", suffix="")
    diag = {}
    points = _track(sv, sv.scene.fps, diag)
    err = _head_errors(points, sv.truth)
    assert np.isfinite(err).all()
    assert n_swaps(points, sv.truth) == 0
    assert np.median(err) < 1.5
    assert diag["background_method"] == "per-frame" and "same place" in diag["background_reason"]


def test_single_still_gives_points(synth_video, tmp_path):
    sv = synth_video("single-still", suffix="")
    out = tmp_path / "one"
    r = subprocess.run([sys.executable, "-m", "fishtrack", "track", str(sv.path), "--out", str(out), "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    points = pd.read_csv(out / "points.csv")
    t = sv.truth.iloc[0]
    p = points.iloc[0]
    assert np.hypot(p.head_x_px - t.head_x_px, p.head_y_px - t.head_y_px) < 2.0
    assert np.hypot(p.tail_x_px - t.tail_x_px, p.tail_y_px - t.tail_y_px) < 4.0
    tracker = json.loads((out / "track.json").read_text())["tracker"]
    assert tracker["background_method"] == "per-frame"
    assert "1 frame" in tracker["background_reason"]


def test_grey_single_frame_gives_points(synth_video):
    sv = synth_video("straight", options=("n_frames=1", "px_per_m=500"), suffix="")
    points = _track(sv, None)
    assert _head_errors(points, sv.truth)[0] < 1.5 and n_swaps(points, sv.truth) == 0


def test_background_choice_from_few_samples():
    # three stills of a fish far apart give a median background; three of a fish that
    # stayed put do not
    scene = synth.PRESETS["sparse-stills"]
    apart = np.stack([f for _, f in synth.render(scene, frames=[0, 5, 10])])
    bg = choose_background(apart)
    assert bg.method.startswith("median") and bg.reason == "3 samples"
    still = np.stack([f for _, f in synth.render(synth.PRESETS["short-clip"], frames=[0, 1, 2])])
    bg = choose_background(still)
    assert bg.method == "per-frame" and bg.water_window_px > 0


def test_synth_image_folder_refuses_a_folder_in_use(tmp_path):
    used = tmp_path / "used"
    used.mkdir()
    (used / "keep.txt").write_text("x")
    r = subprocess.run([sys.executable, "-m", "fishtrack", "synth", str(used), "--preset", "single-still"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "is a directory" in r.stderr and (used / "keep.txt").read_text() == "x"
    assert not (tmp_path / "used.truth.csv").exists()
    (tmp_path / "plain").write_text("y")
    with pytest.raises(UsageError, match="exists and is a file"):
        run_synth(tmp_path / "plain", preset="single-still")
    assert (tmp_path / "plain").read_text() == "y"
