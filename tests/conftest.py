"""Shared, session-scoped fixtures: small synthetic videos with exact ground truth.

Owned by SYNTH. Every video is rendered once per test session into a temporary folder
by `fishtrack.app.pipeline.run_synth` (the same code path as ``fishtrack synth``), so the
files are real MJPG (or lossless) AVIs decoded by OpenCV/FFmpeg.

Use ``synth_video`` for a custom scene::

    def test_x(synth_video):
        sv = synth_video("arc", seed=3, options=["noise_std=4"], bias=1.0)
        sv.path, sv.truth, sv.summary, sv.scene

or one of the named fixtures (``straight_video``, ``arc_video``, ``s_curve_video``,
``colour_video``, ``light_on_dark_video``, ``nuisance_video``, ``leaving_video``,
``still_video``, ``lossless_video``, ``from_model_video``). ``truth`` is the points.csv-layout DataFrame
(`fishtrack.synth.scene.truth`), ``summary`` the true kinematics
(`fishtrack.synth.scene.truth_summary`). Do not modify the files; copy them first.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest


def pytest_sessionstart(session):
    """Compile (or load from the cache) the tracker's numba kernels once, before any
    test's timeout runs: the first compilation after installing takes about half a
    minute, which a test running fishtrack in a subprocess with a short timeout would
    otherwise pay. Tracking two tiny clips (grey and colour) in memory compiles every
    kernel with the argument types the tracker uses."""
    import dataclasses

    import numpy as np

    from fishtrack.config import TrackConfig
    from fishtrack.points.tracker import detect_points
    from fishtrack.synth import scene as synth

    for name, grey in (("straight", True), ("colour-robot", False)):
        scene = dataclasses.replace(synth.PRESETS[name], n_frames=12)
        frames = list(synth.render(scene, rng=np.random.default_rng(0)))
        if grey:  # as `fishtrack.video.reader.Video` decodes grey footage: one channel
            frames = [(i, np.ascontiguousarray(f[..., 1])) for i, f in frames]
        detect_points(frames, config=TrackConfig(warmup_frames=12, background_samples=12))


@dataclass(frozen=True)
class SynthVideo:
    path: Path  # the video file
    truth_csv: Path  # <stem>.truth.csv beside it
    truth_json: Path  # <stem>.truth.json beside it
    truth: pd.DataFrame  # points.csv columns (+ heading_rad, head/tail_lateral_m, in_view_frac)
    summary: dict  # true kinematics (tail_beat_hz, tail_h1_m, px_per_m, ...)
    scene: object  # the fishtrack.synth.scene.SynthScene rendered


@pytest.fixture(scope="session")
def synth_video(tmp_path_factory):
    """Factory ``synth_video(preset='straight', seed=0, options=(), bias=None, suffix='.avi')``.

    Renders once per distinct argument set per session and returns a `SynthVideo`.
    """
    from fishtrack.app import pipeline
    from fishtrack.synth import scene as synth

    cache: dict = {}
    root = tmp_path_factory.mktemp("synth")

    def make(preset: str = "straight", seed: int = 0, options=(), bias=None, suffix: str = ".avi") -> SynthVideo:
        key = (preset, seed, tuple(options), bias, suffix)
        if key not in cache:
            out = root / f"v{len(cache):03d}_{preset}{suffix}"
            pipeline.run_synth(out, preset=preset, seed=seed, options=list(options), bias=bias)
            _, truth_csv, truth_json = pipeline.synth_outputs(out)
            scene = pipeline.synth_scene(preset, options=list(options), bias=bias)
            cache[key] = SynthVideo(path=out, truth_csv=truth_csv, truth_json=truth_json,
                                    truth=synth.truth(scene), summary=synth.truth_summary(scene), scene=scene)
        return cache[key]

    return make


@pytest.fixture(scope="session")
def straight_video(synth_video):
    """320x240, 90 frames at 30 fps, straight path from rest, dark fish on light."""
    return synth_video("straight")


@pytest.fixture(scope="session")
def arc_video(synth_video):
    """320x240, 120 frames, counter-clockwise arc of radius 0.35 m, truncated fin."""
    return synth_video("arc", seed=1)


@pytest.fixture(scope="session")
def s_curve_video(synth_video):
    """320x240, 120 frames, S-shaped path."""
    return synth_video("s-curve", seed=2)


@pytest.fixture(scope="session")
def colour_video(synth_video):
    """Red robot on a blue tank with caustics and a little noise (clockwise arc)."""
    return synth_video("colour-robot", seed=3)


@pytest.fixture(scope="session")
def light_on_dark_video(synth_video):
    """Light fish on a dark background, semi-transparent fin."""
    return synth_video("light-on-dark", seed=4)


@pytest.fixture(scope="session")
def nuisance_video(synth_video):
    """Noise, illumination gradient, static reflections, flicker, blur and a timestamp."""
    return synth_video("nuisance", seed=5)


@pytest.fixture(scope="session")
def leaving_video(synth_video):
    """The fish swims out through the right edge (truth keeps the true coordinates)."""
    return synth_video("leaving", seed=6)


@pytest.fixture(scope="session")
def still_video(synth_video):
    """The fish rests motionless for the first second, then swims off."""
    return synth_video("still", seed=7)


@pytest.fixture(scope="session")
def lossless_video(synth_video):
    """The 'straight' scene, 160x120, 60 frames, FFV1 (lossless): pixels exactly as rendered."""
    return synth_video("straight", seed=8, options=("width_px=160", "height_px=120", "n_frames=60", "codec=ffv1"))


@pytest.fixture(scope="session")
def from_model_video(synth_video):
    """The swimmer model at B = 1 (fishtrack.model.simulate, Appendix A): 320x240, 150 frames
    at 30 fps; the truth's mid follows the model's (x, y), the tail's H1/H2 are the model's."""
    return synth_video("from-model", seed=10, bias=1.0, options=("width_px=320", "height_px=240", "n_frames=150"))
