"""A fish holding station in a flow tank: path figures that mean nothing, speed through the water.

Truth from `fishtrack.synth.scene`'s 'flume' preset (a fish beating its tail in place
against 0.25 m/s of water, drifting forward at 2 mm/s): its exact keypoints are analysed
with ``analyze --points`` (no video needed).
"""
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fishtrack.app.cli import main
from fishtrack.config import CalibrationConfig, KinematicsConfig, read_run_config
from fishtrack.errors import OptionError
from fishtrack.kinematics import flume
from fishtrack.kinematics.analysis import compute_kinematics
from fishtrack.kinematics.calibration import compute_calibration, points_to_world
from fishtrack.model.compare import in_water_frame
from fishtrack.synth import scene as synth

SAMPLES = Path(__file__).resolve().parents[1] / "sample_videos"
PATH_KEYS = ("turn_radius_m", "turn_radius_bl", "turn_radius_curvature_m", "mean_curvature_per_m",
             "heading_change_deg", "mean_turn_rate_deg_per_s", "path_turn_deg")
U = 0.25


def rel(a, b):
    return abs(a - b) / abs(b)


def nan(value):
    return value is None or (isinstance(value, float) and math.isnan(value))


@pytest.fixture(scope="module")
def flume_truth(tmp_path_factory):
    scene = synth.PRESETS["flume"]
    path = tmp_path_factory.mktemp("flume") / "flume.truth.csv"
    synth.truth(scene).to_csv(path, index=False)
    return path, synth.truth_summary(scene), scene


def analyze(points, out, *extra, capsys=None):
    code = main(["analyze", "--points", str(points), "--fps", "30", "--out", str(out), "-q", *map(str, extra)])
    err = capsys.readouterr().err.strip().splitlines() if capsys is not None else []
    summary = json.loads((Path(out) / "summary.json").read_text()) if code == 0 else None
    return code, summary, err


@pytest.fixture(scope="module")
def still_water(flume_truth, tmp_path_factory):
    """The flume trial analysed without a flow speed (and with its report)."""
    out = tmp_path_factory.mktemp("still")
    code, summary, _ = analyze(flume_truth[0], out)
    assert code == 0
    return out, summary


@pytest.fixture(scope="module")
def in_flow(flume_truth, tmp_path_factory):
    """The flume trial with --flow-speed-m-per-s 0.25 and the model (bias 0)."""
    out = tmp_path_factory.mktemp("flow")
    code, summary, _ = analyze(flume_truth[0], out, "--flow-speed-m-per-s", U, "--bias", 0, "--no-report")
    assert code == 0
    return out, summary


def test_preset_truth_gives_the_beat_and_the_flow(flume_truth):
    _, truth, scene = flume_truth
    assert truth["tail_beat_hz"] == 2.0 and truth["flow_speed_m_per_s"] == U
    assert truth["steady_speed_m_per_s"] == pytest.approx(0.002)
    assert truth["swimming_speed_m_per_s"] == pytest.approx(U + 0.002)
    assert truth["distance_m"] / scene.body_length_m < 0.1  # it holds station
    assert 0.02 < truth["tail_amplitude_m"] < 0.03


def test_path_figures_are_nan_with_the_reason(still_water):
    _, s = still_water
    assert s["path_figures"] == "not meaningful: travelled 0.06 body lengths"
    for key in PATH_KEYS:
        assert nan(s[key]), key
    assert s["mean_speed_m_per_s"] == pytest.approx(0.002, rel=0.01)  # the drift, measured
    assert s["lateral_method"] == "line" and s["config"]["kinematics"]["lateral_method"] == "auto"


def test_beat_figures_within_one_percent(still_water, in_flow, flume_truth):
    truth = flume_truth[1]
    for _, s in (still_water, in_flow):
        assert rel(s["tail_beat_hz"], truth["tail_beat_hz"]) < 0.01
        assert rel(s["tail_amplitude_m"], truth["tail_amplitude_m"]) < 0.01
        assert rel(s["head_amplitude_m"], truth["head_amplitude_m"]) < 0.01


def test_without_a_flow_the_water_is_still(still_water):
    _, s = still_water
    assert s["flow_speed_m_per_s"] == 0.0 and nan(s["flow_direction_deg"])
    assert s["swimming_speed_m_per_s"] == pytest.approx(s["mean_speed_m_per_s"], rel=1e-9)
    assert nan(s["strouhal_number"])  # no speed known: the fish does not travel


def test_swimming_speed_equals_the_flow(in_flow, flume_truth):
    _, s = in_flow
    truth = flume_truth[1]
    assert s["mean_speed_m_per_s"] < 0.01  # over the ground: near 0
    assert rel(s["swimming_speed_m_per_s"], U) < 0.01
    assert rel(s["swimming_speed_m_per_s"], truth["swimming_speed_m_per_s"]) < 0.001
    assert s["swimming_speed_bl_per_s"] == pytest.approx(s["swimming_speed_m_per_s"] / s["body_length_m"])
    # default direction: against the fish's heading (-20 deg), so the water goes towards 160 deg
    assert s["flow_direction_deg"] == pytest.approx(160.0, abs=1.0)
    st = 2.0 * 2 * truth["tail_amplitude_m"] / truth["swimming_speed_m_per_s"]
    assert rel(s["strouhal_number"], st) < 0.02
    assert s["path_figures"].startswith("not meaningful")
    assert s["model_frame"] == "water" and math.isfinite(s["model_rms_error_m"])


def test_report_says_so_in_one_line(still_water):
    out, _ = still_water
    html = (out / "report.html").read_text()
    line = [x for x in html.splitlines() if 'id="path-figures"' in x]
    assert len(line) == 1 and "travelled 0.06 body lengths" in line[0]
    for key in PATH_KEYS:
        assert f'data-key="{key}"' not in html, key
    assert 'id="fig-turn_radius"' not in html


def test_flags_via_config_file(flume_truth, in_flow, tmp_path):
    run = tmp_path / "run.toml"
    run.write_text(f"[kinematics]\nflow_speed_m_per_s = {U}\nflow_direction_deg = 160\n")
    assert read_run_config(run)["kinematics"].flow_speed_m_per_s == U
    code, s, _ = analyze(flume_truth[0], tmp_path / "o", "--config", run, "--no-report")
    assert code == 0
    assert s["config"]["kinematics"]["flow_speed_m_per_s"] == U
    assert s["config"]["kinematics"]["flow_direction_deg"] == 160.0
    assert s["flow_direction_deg"] == 160.0
    assert s["swimming_speed_m_per_s"] == pytest.approx(in_flow[1]["swimming_speed_m_per_s"], rel=1e-3)
    # the flag given overrides the file
    code, s2, _ = analyze(flume_truth[0], tmp_path / "o2", "--config", run, "--flow-speed-m-per-s", 0.5,
                          "--no-report")
    assert code == 0 and s2["flow_speed_m_per_s"] == 0.5
    assert rel(s2["swimming_speed_m_per_s"], 0.502) < 0.01


@pytest.mark.parametrize("extra, flag", [
    (("--flow-speed-m-per-s", -0.1), "--flow-speed-m-per-s"),
    (("--flow-speed-m-per-s", "nan"), "--flow-speed-m-per-s"),
    (("--flow-speed-m-per-s", "inf"), "--flow-speed-m-per-s"),
    (("--flow-speed-m-per-s", 0.2, "--flow-direction-deg", "nan"), "--flow-direction-deg"),
    (("--flow-direction-deg", 30), "--flow-direction-deg needs --flow-speed-m-per-s"),
])
def test_bad_flow_values_are_refused_in_one_line(flume_truth, tmp_path, capsys, extra, flag):
    out = tmp_path / "o"
    code, _, err = analyze(flume_truth[0], out, *extra, capsys=capsys)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("fishtrack analyze: error: ") and flag in err[0]
    assert not out.exists()  # refused before anything is written


def test_bad_flow_in_a_run_file_is_refused(flume_truth, tmp_path, capsys):
    run = tmp_path / "run.toml"
    run.write_text("[kinematics]\nflow_speed_m_per_s = -1\n")
    code, _, err = analyze(flume_truth[0], tmp_path / "o", "--config", run, capsys=capsys)
    assert code == 2 and len(err) == 1 and "flow-speed-m-per-s must be a finite speed >= 0" in err[0]


def test_the_stage_names_the_field():
    with pytest.raises(OptionError, match=r"^flow_speed_m_per_s must be a finite speed >= 0 \(m/s\), but got -1"):
        flume.check_flow(KinematicsConfig(flow_speed_m_per_s=-1.0))
    flume.check_flow(KinematicsConfig(flow_speed_m_per_s=0.0, flow_direction_deg=-400.0))


def test_a_travelling_trial_keeps_its_path_figures(tmp_path):
    code, s, _ = analyze(SAMPLES / "straight.truth.csv", tmp_path / "o", "--no-report")
    assert code == 0
    assert s["path_figures"] == "meaningful" and s["lateral_method"] == "path"
    assert s["distance_m"] / s["body_length_m"] > 1
    for key in ("mean_curvature_per_m", "heading_change_deg", "mean_turn_rate_deg_per_s", "path_turn_deg"):
        assert not nan(s[key]), key  # (a straight path's turn radius is infinite: null in JSON)
    assert s["swimming_speed_m_per_s"] == pytest.approx(s["mean_speed_m_per_s"], rel=1e-9)
    assert s["strouhal_number"] > 0  # still water, a travelling fish: St from its own speed
    assert s["flow_speed_m_per_s"] == 0.0


def test_a_travelling_trial_in_a_flow(tmp_path):
    # a flow from behind at the ground speed's direction: the speed through the water drops by U
    points = pd.read_csv(SAMPLES / "straight.truth.csv")
    cal = compute_calibration(points, CalibrationConfig())
    world = points_to_world(points, cal)
    kin, still = compute_kinematics(world, fps=30.0, body_length_m=0.254)
    heading = math.degrees(flume.mean_heading_rad(kin["heading_fit_rad"]))
    _, moving = compute_kinematics(world, fps=30.0, body_length_m=0.254,
                                   config=KinematicsConfig(flow_speed_m_per_s=0.02, flow_direction_deg=heading))
    assert moving["path_figures"] == "meaningful"
    assert moving["swimming_speed_m_per_s"] < still["swimming_speed_m_per_s"] - 0.015
    assert moving["turn_radius_m"] == still["turn_radius_m"]  # the path figures stay over the ground


def test_in_water_frame_takes_off_the_flow():
    t = np.arange(0, 2, 0.1)
    track = pd.DataFrame({"time_s": t + 5, "x_m": 0.01 * np.ones_like(t), "y_m": np.zeros_like(t),
                          "heading_rad": np.zeros_like(t)})
    water = in_water_frame(track, (-0.3, 0.0))  # water goes to -x, the fish faces +x and stays
    assert np.allclose(np.gradient(water["x_m"], t), 0.3) and np.allclose(water["y_m"], 0.0)
    assert water["x_m"].iloc[0] == 0.01
