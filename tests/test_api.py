"""The notebook API (fishtrack.track, .kinematics, .simulate, .compare, .write_report).

Checked against independent truth: the synthetic scenes' exact points
(`fishtrack.synth.scene.truth`) and the closed forms of their motion (tail beat at
``tail_beat_hz``; speed ``U tanh(t / ramp_s)``, so distance ``U ramp_s ln cosh(T / ramp_s)``),
and the swimmer model's symmetry (no bias: straight ahead). Also: nothing is written
unless a report is asked for, the kinematics subpackage still imports as before while
``fishtrack.kinematics(...)`` is callable, and bad input gives the library's one-line errors.
"""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from truth_checks import n_swaps

import fishtrack
import fishtrack.api
from fishtrack.errors import ModelError, PointsError, UsageError, VideoError
from fishtrack.schema import KINEMATICS_COLUMNS, POINT_COLUMNS, SIM_COLUMNS, SUMMARY_KEYS
from fishtrack.synth import scene as synth

API_NAMES = ("track", "kinematics", "simulate", "compare", "write_report")


def _scene(**changes):
    """A straight swim from rest, 5 s at 30 frames/s, tail beating at 2.5 Hz."""
    base = synth.get_preset("straight")
    return dataclasses.replace(base, **{"n_frames": 150, "tail_beat_hz": 2.5, "speed_m_per_s": 0.15,
                                        "ramp_s": 0.3, **changes})


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


# == track =====================================================================================
def test_track_finds_the_true_head_and_tail(straight_video):
    points = fishtrack.track(straight_video.path)
    assert list(points.columns) == list(POINT_COLUMNS)
    truth = straight_video.truth
    assert points["frame"].tolist() == truth["frame"].tolist()
    m = truth.merge(points, on="frame", suffixes=("_true", ""))
    inview = m["in_view_frac"].to_numpy() >= 0.999
    found = np.isfinite(m["head_x_px"].to_numpy())
    assert found[inview].all()
    for key in ("head", "tail"):
        err = np.hypot(m[f"{key}_x_px"] - m[f"{key}_x_px_true"], m[f"{key}_y_px"] - m[f"{key}_y_px_true"])
        err = err.to_numpy()[inview & found]
        assert np.median(err) <= 1.0, key
        assert np.max(err) <= 3.0, key
    assert n_swaps(points, truth) == 0
    np.testing.assert_allclose(points["time_s"], points["frame"] / straight_video.scene.fps)


def test_track_selection_and_diagnostics(straight_video):
    diagnostics: dict = {}
    points = fishtrack.track(straight_video.path, selection=fishtrack.api.SelectionConfig(start=10, end=40, step=3),
                             diagnostics=diagnostics)
    assert points["frame"].tolist() == list(range(10, 41, 3))
    assert diagnostics  # the tracker said what it did


def test_missing_video_is_a_one_line_video_error(tmp_path):
    missing = tmp_path / "no_such_trial.avi"
    with pytest.raises(VideoError) as info:
        fishtrack.track(missing)
    assert str(missing) in str(info.value)
    assert "\n" not in str(info.value)


# == kinematics ================================================================================
def test_kinematics_of_the_exact_points_give_the_scene_s_motion():
    scene = _scene()
    kin = fishtrack.kinematics(synth.truth(scene), fps=scene.fps)
    assert isinstance(kin, fishtrack.Kinematics)
    s = kin.summary
    assert list(s)[:len(SUMMARY_KEYS)] == list(SUMMARY_KEYS)
    assert list(kin.table.columns)[:len(KINEMATICS_COLUMNS)] == list(KINEMATICS_COLUMNS)
    assert len(kin.table) == scene.n_frames
    # the true widths are body_width_m * px_per_m exactly
    assert kin.calibration.method == "body-width"
    assert s["px_per_m"] == pytest.approx(synth.geometry(scene).px_per_m, rel=1e-9)
    assert s["tail_beat_hz"] == pytest.approx(scene.tail_beat_hz, rel=0.01)
    # speed U tanh(t / ramp): U once the ramp is over; distance U ramp ln cosh(T / ramp)
    U, ramp = scene.speed_m_per_s, scene.ramp_s
    duration = (scene.n_frames - 1) / scene.fps
    distance = U * ramp * math.log(math.cosh(duration / ramp))
    t = kin.table["time_s"].to_numpy()
    assert np.median(kin.table["speed_m_per_s"].to_numpy()[t > 5 * ramp]) == pytest.approx(U, rel=0.01)
    assert s["distance_m"] == pytest.approx(distance, rel=0.02)
    assert s["mean_speed_m_per_s"] == pytest.approx(distance / duration, rel=0.02)
    assert s["mean_speed_bl_per_s"] == pytest.approx(distance / duration / scene.body_length_m, rel=0.02)
    assert math.isinf(s["turn_radius_m"])  # a straight path
    np.testing.assert_allclose(kin.points["time_s"], kin.points["frame"] / scene.fps)
    assert kin.config["fps"] == scene.fps


def test_kinematics_finds_the_frame_rate_from_time_s():
    scene = _scene(fps=25.0, n_frames=100)
    kin = fishtrack.kinematics(synth.truth(scene))
    assert kin.summary["fps"] == pytest.approx(25.0, rel=1e-9)
    assert kin.summary["tail_beat_hz"] == pytest.approx(scene.tail_beat_hz, rel=0.01)


def test_kinematics_options_are_passed_on():
    scene = _scene()
    truth = synth.truth(scene)
    by_length = fishtrack.kinematics(truth, fps=scene.fps,
                                     calibration=fishtrack.api.CalibrationConfig(method="scale",
                                                                                 scale_px_per_m=1000.0),
                                     config=fishtrack.api.KinematicsConfig(smoothing="butter"))
    assert by_length.calibration.method == "scale"
    assert by_length.summary["px_per_m"] == 1000.0
    assert by_length.summary["smoothing_used"] == "butter"
    assert by_length.config["calibration"]["scale_px_per_m"] == 1000.0


def test_kinematics_is_frozen_and_has_a_short_repr():
    scene = _scene(n_frames=60)
    kin = fishtrack.kinematics(synth.truth(scene), fps=scene.fps)
    with pytest.raises(dataclasses.FrozenInstanceError):
        kin.summary = {}  # type: ignore[misc]
    assert repr(kin).startswith("Kinematics(60 frames at 30 frames/s, tail_beat_hz=2.5")
    assert "\n" not in repr(kin)


def test_kinematics_bad_input_gives_one_line_errors():
    scene = _scene(n_frames=60)
    truth = synth.truth(scene)
    errors = [
        (PointsError, lambda: fishtrack.kinematics(truth.drop(columns=["tail_x_px"]), fps=30.0), "tail_x_px"),
        (PointsError, lambda: fishtrack.kinematics([1, 2, 3], fps=30.0), "DataFrame"),
        (UsageError, lambda: fishtrack.kinematics(truth.drop(columns=["time_s"])), "fps"),
        (UsageError, lambda: fishtrack.kinematics(truth, fps=-1.0), "fps"),
        (UsageError, lambda: fishtrack.kinematics(
            truth, fps=30.0, calibration=fishtrack.api.CalibrationConfig(method="guess")), "guess"),
    ]
    for kind, call, named in errors:
        with pytest.raises(kind) as info:
            call()
        assert named in str(info.value)
        assert "\n" not in str(info.value)


def test_kinematics_warns_when_the_given_fps_contradicts_time_s():
    scene = _scene(n_frames=60)
    with pytest.warns(UserWarning, match="time_s disagrees"):
        kin = fishtrack.kinematics(synth.truth(scene), fps=60.0)
    np.testing.assert_allclose(kin.table["time_s"], kin.table["frame"] / 60.0)


# == the callable kinematics subpackage ========================================================
def test_the_kinematics_subpackage_still_imports_and_is_callable():
    import fishtrack.kinematics.analysis
    from fishtrack.kinematics import analysis, calibration
    from fishtrack.kinematics.calibration import compute_calibration

    assert fishtrack.kinematics.analysis is analysis
    assert fishtrack.kinematics.analysis.compute_kinematics is analysis.compute_kinematics
    assert fishtrack.kinematics.calibration.compute_calibration is compute_calibration is \
        calibration.compute_calibration
    assert sys.modules["fishtrack.kinematics"] is fishtrack.kinematics
    assert callable(fishtrack.kinematics)
    assert "fishtrack.kinematics(points" in fishtrack.kinematics.__doc__
    scene = _scene(n_frames=60)
    truth = synth.truth(scene)
    called = fishtrack.kinematics(truth, fps=scene.fps)
    via_api = fishtrack.api.kinematics(truth, fps=scene.fps)
    pd.testing.assert_frame_equal(called.table, via_api.table)
    assert called.calibration == via_api.calibration


def test_import_fishtrack_stays_light_and_the_api_is_documented():
    code = ("import sys, fishtrack\n"
            "heavy = [m for m in ('numpy', 'pandas', 'cv2', 'scipy', 'matplotlib', 'fishtrack.api', "
            "'fishtrack.kinematics') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "names = set(dir(fishtrack))\n"
            f"assert names >= set({API_NAMES!r}), names\n"
            "print(fishtrack.track.__doc__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert "Track the head, mid-body and tail" in out.stdout
    assert "Examples" in out.stdout
    for name in API_NAMES:
        assert name in fishtrack.__all__
        assert getattr(fishtrack, name).__doc__
    with pytest.raises(AttributeError, match="no attribute 'trak'"):
        fishtrack.trak  # noqa: B018


# == simulate and compare ======================================================================
def test_simulate_returns_sim_columns_at_the_asked_spacing():
    sim = fishtrack.simulate(duration_s=3.0, output_hz=20.0, heading0_deg=90.0)
    assert list(sim.columns) == list(SIM_COLUMNS)
    assert len(sim) == 61
    np.testing.assert_allclose(np.diff(sim["time_s"]), 1 / 20.0, atol=1e-12)
    assert sim["time_s"].iloc[0] == 0.0 and sim["time_s"].iloc[-1] == pytest.approx(3.0)
    # no bias: the symmetric tail drives the swimmer straight along its initial heading (+y)
    assert np.abs(sim["x_m"]).max() < 1e-9
    assert sim["y_m"].iloc[-1] > 0
    np.testing.assert_allclose(sim["heading_rad"], math.pi / 2, atol=1e-9)


def test_simulate_bias_turns_and_params_file(tmp_path):
    from fishtrack.model import ModelParams
    from fishtrack.model.params_file import write_model_params

    left = fishtrack.simulate(duration_s=4.0, bias=1.0)
    right = fishtrack.simulate(duration_s=4.0, bias=-1.0)
    assert left["heading_rad"].iloc[-1] > 0 > right["heading_rad"].iloc[-1]
    np.testing.assert_allclose(left["heading_rad"], -right["heading_rad"], atol=1e-9)
    path = write_model_params(ModelParams(), tmp_path / "MODEL.toml")
    pd.testing.assert_frame_equal(fishtrack.simulate(duration_s=4.0, bias=1.0, params=path), left)
    with pytest.raises(ModelError, match="h1_m and h2_m go together"):
        fishtrack.simulate(h1_m=0.02)


def test_compare_measured_against_the_model():
    scene = _scene(n_frames=90)
    kin = fishtrack.kinematics(synth.truth(scene), fps=scene.fps)
    comparison = fishtrack.compare(kin, bias=0.0)
    assert comparison.summary["model_input"] == "bias"
    assert len(comparison.simulated) == len(kin.table)
    assert math.isfinite(comparison.summary["model_rms_error_m"])
    # the DataFrame works as well as the Kinematics
    again = fishtrack.compare(kin.table, bias=0.0)
    assert again.summary["model_rms_error_m"] == comparison.summary["model_rms_error_m"]
    with pytest.raises(ModelError) as info:
        fishtrack.compare(kin)
    assert "\n" not in str(info.value)


# == files =====================================================================================
def test_nothing_is_written_unless_a_report_is_asked_for(straight_video, tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    video_dir = straight_video.path.parent
    before = _tree(video_dir)
    points = fishtrack.track(straight_video.path)
    kin = fishtrack.kinematics(points)
    fishtrack.compare(kin, bias=0.0)
    fishtrack.simulate(duration_s=1.0)
    assert _tree(cwd) == []
    assert _tree(video_dir) == before


def test_write_report_writes_report_html(straight_video, tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    kin = fishtrack.kinematics(fishtrack.track(straight_video.path))
    comparison = fishtrack.compare(kin, bias=0.0)
    out = tmp_path / "trial"
    path = fishtrack.write_report(out, kin, comparison=comparison, video=straight_video.path,
                                  trial_name="api trial")
    assert path == out / "report.html"
    html = path.read_text()
    assert "<h1>api trial</h1>" in html
    files = _tree(out)
    assert {p.split("/")[0] for p in files} == {"report.html", "figures"}
    figures = [p for p in files if p.startswith("figures/")]
    assert any("tracks" in p for p in figures) and any("model" in p for p in figures)
    assert all(Path(out, p).stat().st_size > 0 for p in files if p.endswith(".png"))
    assert _tree(cwd) == []
    with pytest.raises(VideoError, match="no_such.avi"):
        fishtrack.write_report(tmp_path / "other", kin, video=tmp_path / "no_such.avi")


def test_the_api_gives_the_numbers_analyze_writes(straight_video, tmp_path):
    """The same chain as ``fishtrack analyze``: its points.csv, kinematics.csv and summary.json."""
    from fishtrack.app.analyze import run_analyze
    from fishtrack.io.tables import read_json, read_points_csv

    out = run_analyze(straight_video.path, out_dir=tmp_path / "analyze", make_report=False)
    points = fishtrack.track(straight_video.path)
    pd.testing.assert_frame_equal(points, read_points_csv(out / "points.csv"), check_dtype=False)
    kin = fishtrack.kinematics(points)
    written = pd.read_csv(out / "kinematics.csv")
    assert list(written.columns) == list(kin.table.columns)
    numeric = [c for c in written.columns if pd.api.types.is_numeric_dtype(written[c])]
    np.testing.assert_allclose(kin.table[numeric].to_numpy(float), written[numeric].to_numpy(float),
                               rtol=1e-8, atol=1e-12)
    summary = read_json(out / "summary.json")

    def same(ours, theirs) -> bool:  # summary.json writes NaN and inf as null
        if theirs is None:
            return not math.isfinite(ours)
        return ours == theirs or ours == pytest.approx(theirs, rel=1e-12)

    for key in SUMMARY_KEYS:
        assert same(kin.summary[key], summary[key]), key
    for key, value in kin.calibration.to_dict().items():
        theirs = summary["calibration"][key]
        if isinstance(value, str) or value is None:
            assert value == theirs, key
        else:
            assert same(value, theirs), key
