"""The body wave: wave speed and wavelength from the midline's phase along the body.

Truth is the synthetic fish's own travelling wave, ``h = A(s) sin(k s - 2 pi f t)`` with
``k = 2 pi / (wavelength_bl L)`` (`fishtrack.synth.scene`): the wave runs backwards at
``f * wavelength``. The exact midlines of the renderer test the estimator alone; clips
rendered, tracked and analysed through the CLI test the whole path (within 2 %).
"""
import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from fishtrack.app.cli import main
from fishtrack.io.midlines import read_midlines_csv
from fishtrack.kinematics.body_wave import body_wave
from fishtrack.synth import scene as synth


def exact_midlines(scene, n_stations=21, frames=None):
    """The renderer's own midline at evenly spaced arc lengths, snout first, world metres."""
    geo = synth.geometry(scene)
    frames = np.arange(scene.n_frames) if frames is None else np.asarray(frames)
    s_m = np.linspace(0.0, scene.body_length_m, n_stations)
    lines = [np.stack(synth._midline_world(scene, geo, f / scene.fps, s_m=s_m)[:2], axis=1) for f in frames]
    return frames, np.array(lines)


def wave_of(scene, frames, xy):
    return body_wave(frames, xy, fps=scene.fps, beat_hz=scene.tail_beat_hz, body_length_m=scene.body_length_m)


def rel(a, b):
    return abs(a - b) / abs(b)


@pytest.mark.parametrize("preset, changes", [
    ("flume", {}),
    ("straight", {"wavelength_bl": 1.0}),
    ("arc", {}),  # the body follows a curved path
    ("trout", {}),
])
def test_exact_midlines_give_the_wave(preset, changes):
    scene = dataclasses.replace(synth.get_preset(preset), **changes)
    truth = synth.truth_summary(scene)
    wave = wave_of(scene, *exact_midlines(scene))
    assert wave["body_wave"] == "measured"
    assert rel(wave["body_wavelength_bl"], scene.wavelength_bl) < 0.005
    assert rel(wave["body_wave_speed_m_per_s"], truth["body_wave_speed_m_per_s"]) < 0.005
    assert rel(wave["body_wave_speed_m_per_s"], scene.tail_beat_hz * scene.wavelength_bl * scene.body_length_m) < 0.005
    # the envelope: the tail beats widest, the amplitude there is the scene's A(L)
    amplitude = np.array(wave["body_wave_amplitude_bl"])
    assert amplitude.argmax() == len(amplitude) - 1
    assert rel(amplitude[-1], truth["tail_amplitude_m"] / scene.body_length_m) < 0.03


def test_wave_is_unchanged_by_moving_turning_and_thinning():
    """A rigid motion of the whole image, or every other frame only, does not change the wave."""
    scene = synth.get_preset("flume")
    frames, xy = exact_midlines(scene)
    base = wave_of(scene, frames, xy)["body_wavelength_bl"]
    angle = math.radians(70.0)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    moved = xy @ rot.T + np.array([3.0, -1.5])
    assert rel(wave_of(scene, frames, moved)["body_wavelength_bl"], base) < 1e-6
    assert rel(wave_of(scene, frames[::2], xy[::2])["body_wavelength_bl"], base) < 0.01
    # missing frames (NaN rows) are gaps, not zeros
    holes = xy.copy()
    holes[10:14] = np.nan
    assert rel(wave_of(scene, frames, holes)["body_wavelength_bl"], base) < 0.01


def test_a_wave_running_forwards_is_not_a_swimming_wave():
    """The same fish filmed backwards in time: its wave runs from tail to head."""
    scene = synth.get_preset("flume")
    frames, xy = exact_midlines(scene)
    wave = wave_of(scene, frames, xy[::-1])
    assert wave["body_wave"].startswith("not measured: no wave running from head to tail")
    assert math.isnan(wave["body_wave_speed_m_per_s"])


def test_no_beat_or_too_short_gives_nan_with_the_reason():
    scene = synth.get_preset("flume")
    frames, xy = exact_midlines(scene, frames=range(0, 10))
    assert wave_of(scene, frames, xy)["body_wave"].startswith("not measured: midlines in fewer than")
    wave = body_wave(frames, xy, fps=scene.fps, beat_hz=math.nan, body_length_m=scene.body_length_m)
    assert wave["body_wave"] == "not measured: no tail beat"


# -- the whole path: render, track (midlines.csv), analyze ---------------------------------------------
def synth_clip(tmp_path, preset, *options):
    video = tmp_path / f"{preset}.avi"
    assert main(["synth", str(video), "--preset", preset, "-q", *options]) == 0
    return video


@pytest.fixture(scope="module")
def flume_tracked(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flume-wave")
    video = synth_clip(tmp, "flume")
    track_dir = tmp / "track"
    assert main(["track", str(video), "--out", str(track_dir), "-q"]) == 0
    return video, track_dir


def test_track_writes_snout_first_midlines(flume_tracked):
    video, track_dir = flume_tracked
    frame, xy = read_midlines_csv(track_dir / "midlines.csv")
    points = pd.read_csv(track_dir / "points.csv")
    assert np.array_equal(frame, points["frame"].to_numpy())
    assert xy.shape[1:] == (21, 2)
    # station 0 at the tracked snout, the last station at the tail tip
    ok = np.isfinite(xy).all(axis=(1, 2))
    assert ok.mean() > 0.95
    head = points[["head_x_px", "head_y_px"]].to_numpy()[ok]
    tail = points[["tail_x_px", "tail_y_px"]].to_numpy()[ok]
    assert np.median(np.hypot(*(xy[ok, 0] - head).T)) < 2.0
    assert np.median(np.hypot(*(xy[ok, -1] - tail).T)) < 2.0


def test_flume_trial_wave_within_2_percent(flume_tracked, tmp_path):
    scene = synth.get_preset("flume")
    truth = synth.truth_summary(scene)
    _, track_dir = flume_tracked
    out = tmp_path / "analysis"
    assert main(["analyze", "--points", str(track_dir / "points.csv"), "--fps", str(scene.fps), "--out", str(out),
                 "--body-length-m", str(scene.body_length_m), "--body-width-m", str(scene.body_width_m),
                 "--flow-speed-m-per-s", str(scene.flow_speed_m_per_s), "--no-report", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["midlines"] == str(track_dir / "midlines.csv")
    assert summary["body_wave"] == "measured"
    assert rel(summary["body_wavelength_bl"], truth["body_wavelength_bl"]) < 0.02
    assert rel(summary["body_wave_speed_m_per_s"], truth["body_wave_speed_m_per_s"]) < 0.02
    assert rel(summary["body_wave_speed_bl_per_s"], truth["body_wave_speed_bl_per_s"]) < 0.02
    # slip ratio: speed through the water over the wave's speed
    assert rel(summary["slip_ratio"], truth["swimming_speed_m_per_s"] / truth["body_wave_speed_m_per_s"]) < 0.03
    assert (out / "midlines.csv").is_file()


def test_short_wave_from_a_video_within_2_percent(tmp_path):
    """``analyze VIDEO``: tracked midlines, a wave of one body length (two waves on the body would alias less)."""
    video = synth_clip(tmp_path, "straight", "--set", "wavelength_bl=1.0", "--set", "n_frames=150")
    scene = dataclasses.replace(synth.get_preset("straight"), wavelength_bl=1.0, n_frames=150)
    truth = synth.truth_summary(scene)
    out = tmp_path / "analysis"
    assert main(["analyze", str(video), "--out", str(out), "--body-length-m", str(scene.body_length_m),
                 "--body-width-m", str(scene.body_width_m), "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["midlines"] == "tracked"
    assert rel(summary["body_wavelength_bl"], 1.0) < 0.02
    assert rel(summary["body_wave_speed_m_per_s"], truth["body_wave_speed_m_per_s"]) < 0.02
    assert abs(summary["midline_length_bl"] - 1.0) < 0.05  # the body length given is the fish's
    # the report draws the profile along the body
    assert (out / "figures" / "fig10b_body_wave.png").is_file()
    assert "figures/fig10b_body_wave.png" in (out / "report.html").read_text()


def test_points_without_midlines_say_so(tmp_path):
    scene = synth.get_preset("flume")
    points = tmp_path / "truth.csv"
    synth.truth(scene).to_csv(points, index=False)
    out = tmp_path / "analysis"
    assert main(["analyze", "--points", str(points), "--fps", "30", "--out", str(out), "--no-report", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["body_wave"] == "not measured: no midlines (points only)"
    assert summary["body_wave_speed_m_per_s"] is None or math.isnan(summary["body_wave_speed_m_per_s"])
    assert not (out / "midlines.csv").exists()


@pytest.mark.parametrize("damage, expected", [
    (lambda df: df.drop(columns="x_px"), "lacks column(s) ['x_px']"),
    (lambda df: df.assign(y_px=df["y_px"].astype(object).where(df.index != 7, "oops")), "non-numeric value 'oops'"),
    (lambda df: df.drop(index=5), "stations 0..S-1"),
    (lambda df: pd.concat([df.iloc[21:42], df.iloc[:21], df.iloc[42:]]), "frames must increase"),
])
def test_bad_midlines_file_is_one_line_and_writes_nothing(flume_tracked, tmp_path, capsys, damage, expected):
    _, track_dir = flume_tracked
    bad_dir = tmp_path / "bad"
    bad_dir.mkdir()
    (bad_dir / "points.csv").write_text((track_dir / "points.csv").read_text())
    damage(pd.read_csv(track_dir / "midlines.csv")).to_csv(bad_dir / "midlines.csv", index=False)
    out = tmp_path / "analysis"
    capsys.readouterr()
    code = main(["analyze", "--points", str(bad_dir / "points.csv"), "--fps", "30", "--out", str(out), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and str(bad_dir / "midlines.csv") in err[0] and expected in err[0]
    assert not out.exists()
