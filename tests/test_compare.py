"""Model-vs-experiment comparison (Table 5.2 errors) and the fitted corrections."""
import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from fishtrack.errors import ModelError, PointsError
from fishtrack.io.tables import write_csv, write_json
from fishtrack.model import ModelParams, simulate
from fishtrack.model.compare import Trial, compare_with_model, fit_corrections
from fishtrack.model.params_file import read_model_params

TABLE_51 = {0.0: (0.01026, 0.0130), 1.0: (0.00380, 0.0143), 1.2: (0.00338, 0.0188), 1.4: (0.00100, 0.0188)}


def _kinematics(sim: pd.DataFrame, *, noise_m=0.0, noise_rad=0.0, rng=None) -> pd.DataFrame:
    """A kinematics table whose mid point and heading follow a simulated trajectory."""
    n = len(sim)
    rng = rng or np.random.default_rng(0)
    return pd.DataFrame({
        "frame": np.arange(n), "time_s": sim["time_s"].to_numpy(),
        "mid_x_m": sim["x_m"].to_numpy() + rng.normal(0, noise_m, n) if noise_m else sim["x_m"].to_numpy(),
        "mid_y_m": sim["y_m"].to_numpy() + rng.normal(0, noise_m, n) if noise_m else sim["y_m"].to_numpy(),
        "heading_rad": sim["heading_rad"].to_numpy() + (rng.normal(0, noise_rad, n) if noise_rad else 0.0),
        "speed_m_per_s": np.hypot(sim["u_m_per_s"], sim["v_m_per_s"]).to_numpy(),
        "turn_rate_rad_per_s": sim["r_rad_per_s"].to_numpy(),
        "mid_vx_m_per_s": (sim["u_m_per_s"] * np.cos(sim["heading_rad"])
                           - sim["v_m_per_s"] * np.sin(sim["heading_rad"])).to_numpy(),
        "mid_vy_m_per_s": (sim["u_m_per_s"] * np.sin(sim["heading_rad"])
                           + sim["v_m_per_s"] * np.cos(sim["heading_rad"])).to_numpy(),
    })


def _trial_sim(params, bias, *, duration_s=8.0, fps=15.0, heading0_deg=90.0):
    h1, h2 = TABLE_51[bias]
    t = np.arange(int(duration_s * fps)) / fps
    return simulate(params, time_s=t, h1_m=h1, h2_m=h2, heading0_deg=heading0_deg, x0_m=0.3, y0_m=-0.2)


def test_identical_trajectory_matches_up_to_the_start_estimate():
    # the start pose and velocities are estimated from the first two beats, not read off the truth
    sim = _trial_sim(ModelParams(), 1.2)
    res = compare_with_model(_kinematics(sim), h1_m=0.00338, h2_m=0.0188)
    assert res.summary["model_rms_error_pct"] < 0.5
    assert res.summary["model_heading_rms_deg"] < 0.5
    assert np.allclose(res.simulated["time_s"], sim["time_s"])  # on the measured times
    assert res.summary["model_input"] == "h1h2" and res.summary["model_h2_m"] == 0.0188


def test_straight_start_from_rest_is_exact():
    sim = simulate(time_s=np.arange(150) / 15.0, h1_m=0.0116, h2_m=0.0116, heading0_deg=30.0, x0_m=0.3)
    res = compare_with_model(_kinematics(sim), h1_m=0.0116, h2_m=0.0116, initial_velocity="rest")
    assert res.summary["model_rms_error_m"] < 1e-4


def test_known_perturbation_gives_its_rms_and_percentage():
    sim = simulate(time_s=np.arange(150) / 15.0, h1_m=0.0116, h2_m=0.0116, heading0_deg=30.0, x0_m=0.3)
    kin = _kinematics(sim)
    t = kin["time_s"].to_numpy()
    bump = 0.02 * np.sin(math.pi * t / t[-1]) ** 2  # zero at the start, so the start pose is unchanged
    kin["mid_x_m"] += bump
    kin["distance_m"] = np.linspace(0.0, 0.5, len(kin))  # the kinematics' own arc length: 0.5 m
    res = compare_with_model(kin, h1_m=0.0116, h2_m=0.0116, initial_velocity="rest")
    rms = math.sqrt(np.mean(bump ** 2))
    assert res.summary["model_rms_error_m"] == pytest.approx(rms, rel=0.01)
    assert res.summary["model_rms_error_pct"] == pytest.approx(100 * rms / 0.5, rel=0.01)
    assert res.summary["model_distance_m"] == pytest.approx(0.5)
    # Eq. 2.16 with the trial's own mean speed and L = 0.2667 m (the swim is straight)
    speed = math.hypot(sim["x_m"].iloc[-1] - 0.3, sim["y_m"].iloc[-1]) / sim["time_s"].iloc[-1]
    assert res.summary["model_reynolds_number"] == pytest.approx(1000 * speed * 0.2667 / 1e-3, rel=0.05)


def test_comparison_is_invariant_to_moving_and_rotating_the_trial():
    sim = _trial_sim(ModelParams(), 1.0, duration_s=10.0)
    kin = _kinematics(sim)
    kin["mid_x_m"] += 0.01 * np.sin(2 * math.pi * kin["time_s"] / 3.0)  # some model error
    base = compare_with_model(kin, h1_m=0.0038, h2_m=0.0143)
    c, s = math.cos(1.1), math.sin(1.1)
    moved = kin.copy()
    moved["mid_x_m"] = c * kin["mid_x_m"] - s * kin["mid_y_m"] + 2.0
    moved["mid_y_m"] = s * kin["mid_x_m"] + c * kin["mid_y_m"] - 1.0
    moved["heading_rad"] = kin["heading_rad"] + 1.1
    res = compare_with_model(moved, h1_m=0.0038, h2_m=0.0143)
    for key in ("model_rms_error_m", "model_rms_error_pct", "model_heading_rms_deg"):
        assert res.summary[key] == pytest.approx(base.summary[key], rel=1e-6, abs=1e-5)


def test_missing_and_unanalysed_frames_are_skipped():
    sim = _trial_sim(ModelParams(), 1.4)
    kin = _kinematics(sim)
    kin.loc[10:20, ["mid_x_m", "mid_y_m"]] = np.nan
    kin["analysed"] = True
    kin.loc[:4, "analysed"] = False  # the simulation starts at the first analysed frame
    res = compare_with_model(kin, h1_m=0.001, h2_m=0.0188)
    assert res.summary["model_n_samples"] == len(kin) - 5 - 11
    assert np.isnan(res.simulated["x_m"].iloc[:5]).all()
    # starting at frame 5 (mid-turn) from the estimated pose, the model retraces the rest
    assert res.summary["model_rms_error_pct"] < 1.0


def test_analysed_column_read_back_as_text():
    sim = _trial_sim(ModelParams(), 1.0)
    kin = _kinematics(sim)
    kin["analysed"] = ["False"] * 5 + ["True"] * (len(kin) - 5)  # as a CSV with gaps would give it
    res = compare_with_model(kin, h1_m=0.0038, h2_m=0.0143)
    assert res.summary["model_n_samples"] == len(kin) - 5


def test_bias_drives_the_model_when_no_deflections():
    sim = simulate(bias=1.0, time_s=np.arange(120) / 15.0)
    res = compare_with_model(_kinematics(sim), bias=1.0)
    assert res.summary["model_rms_error_pct"] < 0.5 and res.summary["model_input"] == "bias"
    assert res.summary["model_bias"] == 1.0 and 0 < res.summary["model_thrust_n"] < 0.1


def test_bad_inputs():
    sim = _trial_sim(ModelParams(), 0.0)
    kin = _kinematics(sim)
    with pytest.raises(ModelError, match="give the trial's bias"):
        compare_with_model(kin)
    with pytest.raises(ModelError, match="go together"):
        compare_with_model(kin, h1_m=0.01)
    with pytest.raises(PointsError, match="'mid_x_m'"):
        compare_with_model(kin.drop(columns="mid_x_m"), bias=0.0)
    kin.loc[:, "mid_x_m"] = np.nan
    with pytest.raises(PointsError, match="at least 2 frames"):
        compare_with_model(kin, bias=0.0)


# == fitting ======================================================================================
TRUE = {"inertia_factor": 1.5, "surge_drag_factor": 0.7, "sway_drag_factor": 1.4, "rot_drag_factor": 1.4}


@pytest.fixture(scope="module")
def noisy_trials():
    """The four Table 5.1 trials simulated with known factors, 1 mm / 1 deg measurement noise."""
    truth = ModelParams(**TRUE)
    rng = np.random.default_rng(7)
    return [Trial(_kinematics(_trial_sim(truth, b, duration_s=8.0, fps=15.0), noise_m=0.001,
                              noise_rad=math.radians(1.0), rng=rng),
                  h1_m=TABLE_51[b][0], h2_m=TABLE_51[b][1], bias=b, name=f"B={b}") for b in TABLE_51]


def test_fit_recovers_factors_set_on_purpose_thesis_split(noisy_trials):
    fit = fit_corrections(noisy_trials, fit_on=["B=0.0", "B=1.4"])  # the thesis's procedure
    for name, value in TRUE.items():
        assert fit.factors[name] == pytest.approx(value, rel=0.05), (name, fit.factors)
        assert 0 < fit.std[name] < 0.2 * value
    assert set(fit.heldout) == {"B=1.0", "B=1.2"}
    assert all(pct < 2.0 for pct in fit.heldout.values()), fit.heldout
    # the uncorrected (Appendix A) model is much worse on the held-out trials
    for name in fit.heldout:
        t = noisy_trials[[tr.name for tr in noisy_trials].index(name)]
        plain = compare_with_model(t.kinematics, h1_m=t.h1_m, h2_m=t.h2_m).summary["model_rms_error_pct"]
        assert plain > 2 * fit.heldout[name]


def test_fit_rejects_unknown_factor_and_empty(noisy_trials):
    with pytest.raises(ModelError, match="unknown factor 'mass'"):
        fit_corrections(noisy_trials, factors=("mass",))
    with pytest.raises(ModelError, match="at least one trial"):
        fit_corrections([])
    with pytest.raises(ModelError, match="unknown trial 'B=9'"):
        fit_corrections(noisy_trials, fit_on=["B=9"])
    with pytest.raises(ModelError, match="overlap"):
        fit_corrections(noisy_trials, factors=("lateral_drag", "rot_drag"))
    with pytest.raises(ModelError, match="deflection factor only acts through the bias model"):
        fit_corrections(noisy_trials, factors=("deflection",))


def test_fit_recovers_the_deflection_factor_from_bias_trials():
    truth = ModelParams(deflection_factor=0.25, rot_drag_factor=1.2)
    t = np.arange(70) / 7.0
    trials = [Trial(_kinematics(simulate(truth, bias=b, time_s=t, heading0_deg=30.0)), bias=b, name=f"b{b}")
              for b in (0.0, 1.4)]
    fit = fit_corrections(trials, factors=("deflection", "rot_drag"), cross_validate=False)
    assert fit.factors["deflection_factor"] == pytest.approx(0.25, rel=0.01)
    assert fit.factors["rot_drag_factor"] == pytest.approx(1.2, rel=0.01)


def test_leave_one_out_cross_validation():
    truth = ModelParams(surge_drag_factor=1.3)
    t = np.arange(120) / 15.0
    trials = [Trial(_kinematics(simulate(truth, bias=b, time_s=t)), bias=b, name=f"b{b}") for b in (0.0, 0.7, 1.4)]
    fit = fit_corrections(trials, factors=("surge_drag",))
    assert set(fit.heldout) == set(fit.cv_factors) == {"b0.0", "b0.7", "b1.4"}
    for name, factors in fit.cv_factors.items():  # each fit without one trial still finds 1.3
        assert factors["surge_drag_factor"] == pytest.approx(1.3, rel=0.01)
        assert fit.heldout[name] < 1.0


def _write_trial(folder, sim, bias, h1=None, h2=None):
    folder.mkdir()
    write_csv(_kinematics(sim), folder / "kinematics.csv", float_format="%.9g")
    summary = {"fps": 10.0, "config": {"bias": bias}}
    if h1 is not None:
        summary.update({"model_input": "h1h2", "model_h1_m": h1, "model_h2_m": h2, "model_bias": bias})
    write_json(summary, folder / "summary.json")


def test_cli_fit_model_writes_model_toml(tmp_path):
    truth = ModelParams(inertia_factor=1.2, surge_drag_factor=1.1, sway_drag_factor=0.9, rot_drag_factor=0.9)
    t = np.arange(80) / 10.0
    _write_trial(tmp_path / "b0", simulate(truth, bias=0.0, time_s=t), 0.0)
    _write_trial(tmp_path / "b14", simulate(truth, bias=1.4, time_s=t), 1.4)
    _write_trial(tmp_path / "b1", simulate(truth, h1_m=0.0038, h2_m=0.0143, time_s=t), 1.0, 0.0038, 0.0143)
    res = subprocess.run([sys.executable, "-m", "fishtrack", "fit-model", "b0", "b14", "--holdout", "b1",
                          "--out", "MODEL.toml"], capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "inertia_factor" in res.stdout and "held out: b1" in res.stdout
    fitted = read_model_params(tmp_path / "MODEL.toml")
    assert fitted.inertia_factor == pytest.approx(1.2, rel=0.02)
    assert fitted.surge_drag_factor == pytest.approx(1.1, rel=0.02)
    assert fitted.rot_drag_factor == pytest.approx(0.9, rel=0.02)
    assert fitted.sway_drag_factor == fitted.rot_drag_factor  # one C_Dj multiplier, as the thesis


def test_cli_fit_model_trial_without_bias_one_line_error(tmp_path):
    folder = tmp_path / "nob"
    folder.mkdir()
    write_csv(_kinematics(_trial_sim(ModelParams(), 0.0)), folder / "kinematics.csv")
    (folder / "summary.json").write_text(json.dumps({"fps": 15.0}))
    res = subprocess.run([sys.executable, "-m", "fishtrack", "fit-model", "nob", "--out", "M.toml"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "nob" in lines[0] and "--bias" in lines[0]
    assert not (tmp_path / "M.toml").exists()


def test_cli_fit_model_missing_trial_folder(tmp_path):
    res = subprocess.run([sys.executable, "-m", "fishtrack", "fit-model", "nowhere", "--out", "M.toml"],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "nowhere" in lines[0] and "Traceback" not in res.stderr


# == closing the loop: a video rendered from the model, tracked, compared ===================
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:.*no clear tail beat")  # 5 frames per beat: the positions suffice
def test_tracking_a_from_model_video_closes_the_loop(synth_video, tmp_path):
    from fishtrack.app import pipeline
    from fishtrack.io.tables import read_json

    video = synth_video("from-model", options=("n_frames=100", "fps=10", "width_px=320", "height_px=240"),
                        bias=1.2)
    out = tmp_path / "trial"
    pipeline.run_analyze(video.path, out_dir=out, bias=1.2, make_report=False)
    summary = read_json(out / "summary.json")
    assert summary["model_input"] == "bias" and summary["model_bias"] == 1.2
    assert summary["distance_m"] > 0.2  # it swam 10 s worth of model trajectory
    assert summary["model_rms_error_pct"] < 2.0, summary["model_rms_error_pct"]
