"""The swimmer model: parameters, thrust, bias and the physics checks of issue 5.

Expected values come from the thesis's tables (Appendix A, Table 5.1), from hand-derived
closed forms (quadratic-drag decay, thrust = drag) and from symmetries, never from
running the code.
"""
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishtrack.errors import ConfigError, ModelError
from fishtrack.model import (
    ModelParams,
    bias_to_moments,
    moments_to_bias,
    reynolds_number,
    simulate,
    tail_deflection_eq29,
    thrust_components,
)
from fishtrack.model.bias import bias_to_deflections, duties_to_bias
from fishtrack.model.dynamics import moment_arms
from fishtrack.model.params_file import read_model_params, write_model_params
from fishtrack.schema import SIM_COLUMNS

RHO = 1000.0
OMEGA = 2 * math.pi * 2.0  # 2 Hz tail beat (Appendix A)
L, A_ACT = 0.2667, 0.1486  # Appendix A
TAIL = L - A_ACT


# == parameters ==========================================================================
def test_defaults_are_appendix_a():
    p = ModelParams()
    assert (p.mass_kg, p.added_mass_kg, p.izz_kg_m2, p.added_izz_kg_m2) == (0.34, 1.7, 0.00075267, 0.00075267)
    assert (p.tail_beat_hz, p.cd_surge, p.cd_sway, p.max_moment_n_m) == (2.0, 6.6, 13.2, 1.41)
    assert (p.length_m, p.tail_char_length_m, p.actuator_from_head_m) == (0.2667, 0.1052, 0.1486)
    assert (p.tail_modulus_pa, p.tail_viscosity_pa_s) == (95650.0, 90.0)
    assert (p.area_surge_m2, p.area_sway_m2, p.area_nose_m2, p.area_tail_m2) == (0.0053, 0.0115, 0.0053, 0.0062)
    # Appendix A's values already carry the Ch. 5 corrections (seed notes)
    assert p.added_mass_kg == pytest.approx(5 * p.mass_kg)
    assert p.cd_surge == pytest.approx(0.3 * 4 * 5.5) and p.cd_sway == pytest.approx(1.1 * 4 * 3)


@pytest.mark.parametrize("name", ["mass_kg", "added_mass_kg", "area_tail_m2", "area_surge_m2", "fin_area_m2"])
def test_negative_mass_or_area_is_an_error_naming_it(name):
    with pytest.raises(ModelError, match=name):
        ModelParams(**{name: -0.01})


def test_actuator_beyond_the_tail_is_an_error():
    with pytest.raises(ModelError, match="actuator_from_head_m"):
        ModelParams(actuator_from_head_m=0.3)


def test_toml_round_trip_and_units(tmp_path):
    p = ModelParams(inertia_factor=1.25, coupling="rigid-body", tail_span_m=0.1)
    path = write_model_params(p, tmp_path / "m.toml", info={"fit": {"note": "x", "inertia_factor_std": 0.1}})
    assert read_model_params(path) == p
    (tmp_path / "u.toml").write_text('length_m = "0.2667 m"\nmass_kg = "0.5 kg"\n')
    q = read_model_params(tmp_path / "u.toml")
    assert (q.length_m, q.mass_kg) == (0.2667, 0.5)


@pytest.mark.parametrize("text, match", [
    ("mass_g = 340\n", r"unknown model parameter 'mass_g'.*mass_kg"),
    ("length_m = \"26.67 cm\"\n", r"'length_m' expected unit 'm', but got 'cm'"),
    ("mass_kg = \"heavy\"\n", r"'mass_kg' expected a number"),
    ("[dynamics]\nmass_kg = 1\n", r"unknown table \[dynamics\]"),
    ("mass_kg = [1, 2]\n", r"'mass_kg' expected a number"),
    ("mass_kg = 1 2\n", r"not valid TOML"),
])
def test_bad_parameter_files_are_config_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        read_model_params(path)
    assert "bad.toml" in str(info.value)


def test_negative_area_in_a_file_names_file_and_parameter(tmp_path):
    path = tmp_path / "neg.toml"
    path.write_text("area_nose_m2 = -0.005\n")
    with pytest.raises(ModelError, match=r"neg\.toml.*area_nose_m2.*-0\.005"):
        read_model_params(path)


# == thrust (Eqs. 2.9-2.16) ===============================================================
def test_eq29_reduces_to_static_beam_without_mass_and_damping():
    p = ModelParams(tail_viscosity_pa_s=0.0, tail_density_kg_m3=0.0, tail_second_moment_m4=2e-7)
    h, phase = tail_deflection_eq29(0.01, p)
    assert h == pytest.approx(0.01 * TAIL ** 2 / (95650.0 * 2e-7), rel=1e-12)
    assert phase == 0.0


def test_eq29_default_is_five_times_table_51():
    # Ch. 5 / Fig. 5.4: Eq. 2.9 over-predicts ~5x; x 0.2 (Ch. 6) gives the B = 0 mean deflection
    h, _ = tail_deflection_eq29(1.41, ModelParams())
    table_mean = (0.01026 + 0.0130) / 2
    assert 0.2 * h == pytest.approx(table_mean, rel=0.01)


def test_thrust_of_table_51_b0_deflections_is_about_006_n():
    p = ModelParams()
    h1, h2 = 0.01026, 0.0130
    t_i, t_j = thrust_components(-h1, h2, 0.0, p)
    # hand: m(L) = pi rho s^2 / 4 with s = L - a; half of m omega^2 h^2 / 4 per half-stroke, along the tail
    m_l = math.pi * RHO * TAIL ** 2 / 4
    hand = sum(0.5 * m_l / 4 * OMEGA ** 2 * h * h * math.cos(math.atan(h / TAIL)) for h in (h1, h2))
    assert t_i == pytest.approx(hand, rel=1e-12)
    assert 0.055 < t_i < 0.065  # "thrust estimates of 0.06 N" (Sec. 5.5.1)
    # H2 > H1: the tail favours the left, its thrust points right (negative j)
    assert t_j < 0


def test_thrust_falls_with_speed_as_eq211():
    p = ModelParams()
    h = 0.0116
    t0, _ = thrust_components(-h, h, 0.0, p)
    t1, _ = thrust_components(-h, h, 0.1, p)
    k = 2 * math.pi / L
    ratio = (OMEGA ** 2 * h * h * (1 - 0.01 * k * k / OMEGA ** 2) - 0.01 * (h / TAIL) ** 2) / (OMEGA ** 2 * h * h)
    assert t1 / t0 == pytest.approx(ratio, rel=1e-12)


def test_reynolds_number_from_the_thesis_inputs_is_32000_not_3600():
    re = reynolds_number(0.127, 0.254)
    assert re == pytest.approx(1000 * 0.127 * 0.254 / 1e-3)
    assert 31000 < re < 33000 and abs(re - 3600) > 20000


# == bias (Eq. 2.17, Fig. 2.5) ============================================================
@pytest.mark.parametrize("bias, moments", [
    (0.0, (-1.0, 1.0)), (1.0, (0.0, 1.0)), (1.4, (0.4, 1.0)), (2.5, (0.4, 1.0)),
    (-1.0, (-1.0, 0.0)), (-1.4, (-1.0, -0.4)), (0.5, (-0.5, 1.0)),
])
def test_bias_to_moments(bias, moments):
    assert bias_to_moments(bias, 1.0) == pytest.approx(moments)


@pytest.mark.parametrize("bias", np.linspace(-1.4, 1.4, 15))
def test_eq217_holds_up_to_saturation(bias):
    assert moments_to_bias(*bias_to_moments(bias, 1.41), 1.41) == pytest.approx(bias)


def test_duty_clamps_saturate_at_14():
    # Appendix C: duties 0..1000, neutral 500; low duty <= 700, high duty >= 300
    assert duties_to_bias(0, 1000) == 0.0
    assert duties_to_bias(700, 1000) == pytest.approx(1.4)
    assert duties_to_bias(0, 300) == pytest.approx(-1.4)
    assert duties_to_bias(500, 500) == 0.0


def test_bias_deflections_are_proportional_to_moments():
    p = ModelParams()
    h_full = p.deflection_factor * tail_deflection_eq29(p.max_moment_n_m, p)[0]
    assert bias_to_deflections(1.0, p) == pytest.approx((0.0, h_full))
    assert bias_to_deflections(-1.4, p) == pytest.approx((-h_full, -0.4 * h_full))


def test_full_swing_at_14_as_the_prototype():
    p = ModelParams(full_swing_bias=1.4)
    h_full = p.deflection_factor * tail_deflection_eq29(p.max_moment_n_m, p)[0]
    assert bias_to_deflections(1.4, p) == pytest.approx((0.0, h_full))  # neutral -> full (Ch. 6)
    assert bias_to_deflections(0.7, p) == pytest.approx((-0.5 * h_full, h_full))
    assert bias_to_deflections(3.0, p) == pytest.approx((0.0, h_full))  # saturated at 1.4
    with pytest.raises(ModelError, match="full_swing_bias"):
        ModelParams(full_swing_bias=0.0)


def test_moment_arms_follow_eq28_for_uniform_segments():
    arms = moment_arms(ModelParams())
    half = L / 2
    # rotational load ~ u^2: centroid int u^3 / int u^2 = 3/4; uniform load: 1/2
    assert (arms.r1, arms.r2) == pytest.approx((0.75 * half, 0.75 * half))
    assert (arms.r_t1, arms.r_t2, arms.r_tail) == pytest.approx((0.5 * half, 0.5 * half, half))


# == physics checks =========================================================================
def test_output_columns_and_grid():
    sim = simulate(duration_s=2.0, output_hz=10.0)
    assert tuple(sim.columns) == SIM_COLUMNS
    assert np.allclose(sim["time_s"], np.arange(21) / 10.0)


@pytest.mark.parametrize("kwargs", [{"bias": 0.0}, {"h1_m": 0.012, "h2_m": 0.012}])
def test_symmetric_beats_swim_straight(kwargs):
    sim = simulate(duration_s=30.0, heading0_deg=37.0, **kwargs)
    drift_deg = np.degrees(np.abs(sim["heading_rad"] - math.radians(37.0))).max()
    assert drift_deg < 0.1
    assert sim["x_m"].iloc[-1] > 0.5 * math.cos(math.radians(37.0))  # it does swim


def test_positive_bias_turns_ccw_negative_cw_mirror_images():
    left = simulate(bias=1.0, duration_s=10.0)
    right = simulate(bias=-1.0, duration_s=10.0)
    assert left["heading_rad"].iloc[-1] > 0.2 and left["y_m"].iloc[-1] > 0
    assert right["heading_rad"].iloc[-1] < -0.2 and right["y_m"].iloc[-1] < 0
    assert np.allclose(left["y_m"], -right["y_m"], atol=1e-9)
    assert np.allclose(left["x_m"], right["x_m"], atol=1e-9)


def test_turn_rate_grows_with_abs_bias():
    rates = []
    for b in (0.25, 0.5, 1.0, 1.2, 1.4):
        sim = simulate(bias=b, duration_s=20.0)
        rates.append(sim["r_rad_per_s"].iloc[-200:].mean())
    assert all(np.diff(rates) > 0), rates
    neg = simulate(bias=-1.4, duration_s=20.0)["r_rad_per_s"].iloc[-200:].mean()
    assert neg == pytest.approx(-rates[-1], rel=1e-9)


def test_zero_thrust_decays_to_rest_as_quadratic_drag():
    u0 = 0.2
    sim = simulate(h1_m=0.0, h2_m=0.0, u0_m_per_s=u0, duration_s=30.0)
    k = 0.5 * RHO * 6.6 * 0.0053 / (0.34 + 1.7)  # du/dt = -k u^2 (Eq. 2.1, no thrust)
    t = sim["time_s"].to_numpy()
    assert np.allclose(sim["u_m_per_s"], u0 / (1 + k * u0 * t), rtol=1e-6, atol=1e-9)
    assert np.allclose(sim["x_m"], np.log1p(k * u0 * t) / k, rtol=1e-6, atol=1e-9)
    assert sim["u_m_per_s"].iloc[-1] < 0.02 * u0


def test_steady_surge_speed_is_thrust_equals_drag():
    h1, h2 = 0.01026, 0.0130
    sim = simulate(ModelParams(), h1_m=h1, h2_m=h2, duration_s=40.0)
    # hand closed form: sum_k cos(psi_k) m/8 (w^2 h^2 - U^2 (k^2 h^2 + (h/(L-a))^2)) = 1/2 rho Cd A U^2
    m_l = math.pi * RHO * TAIL ** 2 / 4
    kw = 2 * math.pi / L
    a = sum(math.cos(math.atan(h / TAIL)) * m_l / 8 * OMEGA ** 2 * h * h for h in (h1, h2))
    b = sum(math.cos(math.atan(h / TAIL)) * m_l / 8 * (kw * kw * h * h + (h / TAIL) ** 2) for h in (h1, h2))
    u_ss = math.sqrt(a / (b + 0.5 * RHO * 6.6 * 0.0053))
    assert sim["u_m_per_s"].iloc[-1] == pytest.approx(u_ss, rel=1e-4)


def test_rotating_the_start_rotates_the_path():
    a = simulate(bias=0.8, duration_s=8.0)
    b = simulate(bias=0.8, duration_s=8.0, heading0_deg=60.0, x0_m=1.0, y0_m=-2.0)
    c, s = math.cos(math.radians(60)), math.sin(math.radians(60))
    assert np.allclose(b["x_m"] - 1.0, c * a["x_m"] - s * a["y_m"], atol=1e-8)
    assert np.allclose(b["y_m"] + 2.0, s * a["x_m"] + c * a["y_m"], atol=1e-8)
    assert np.allclose(b["heading_rad"] - math.radians(60), a["heading_rad"], atol=1e-9)


def test_rigid_body_coupling_option():
    thesis = simulate(bias=0.0, h1_m=0.012, h2_m=0.012, duration_s=5.0)
    coupled = simulate(ModelParams(coupling="rigid-body"), h1_m=0.012, h2_m=0.012, duration_s=5.0)
    assert np.allclose(thesis[["x_m", "u_m_per_s"]], coupled[["x_m", "u_m_per_s"]], atol=1e-10)  # no turn
    t1 = simulate(bias=1.4, duration_s=10.0)
    t2 = simulate(ModelParams(coupling="rigid-body"), bias=1.4, duration_s=10.0)
    # in a CCW turn the centripetal term -u r pushes the sway outwards (to the right)
    assert (t2["v_m_per_s"].iloc[-1] - t1["v_m_per_s"].iloc[-1]) < -1e-4
    with pytest.raises(ModelError, match="coupling"):
        ModelParams(coupling="full")


@pytest.mark.parametrize("kwargs, match", [
    ({"h1_m": 0.01}, "h1_m and h2_m go together"),
    ({"duration_s": -1.0}, "duration_s must be positive"),
    ({"bias": float("nan")}, "bias must be a finite number"),
    ({"closed_loop": True}, "closed loop needs heading_ref_deg"),
    ({"time_s": [0.0, 0.2, 0.1]}, "strictly increasing"),
])
def test_bad_simulation_requests(kwargs, match):
    with pytest.raises(ModelError, match=match):
        simulate(**kwargs)


# == CLI ======================================================================================
def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fishtrack", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_simulate_writes_sim_csv(tmp_path):
    res = _cli("simulate", "--out", "sim.csv", "--bias", "1", "--duration", "4", "--output-hz", "5", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    sim = pd.read_csv(tmp_path / "sim.csv")
    assert tuple(sim.columns) == SIM_COLUMNS and len(sim) == 21
    assert sim["heading_rad"].iloc[-1] > 0 and (sim["bias"] == 1.0).all()


def test_cli_simulate_bad_params_file_one_line(tmp_path):
    (tmp_path / "p.toml").write_text("mass_kg = -0.34\n")
    res = _cli("simulate", "--out", "sim.csv", "--params", "p.toml", cwd=tmp_path)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "mass_kg" in lines[0] and "p.toml" in lines[0]
    assert not (tmp_path / "sim.csv").exists()


@settings(max_examples=12, deadline=None)
@given(st.floats(0.0, 0.02), st.floats(0.0, 0.02), st.sampled_from(["thesis", "rigid-body"]))
def test_swapping_h1_h2_mirrors_the_path(h1, h2, coupling):
    p = ModelParams(coupling=coupling)
    a = simulate(p, h1_m=h1, h2_m=h2, duration_s=3.0, output_hz=10.0)
    b = simulate(p, h1_m=h2, h2_m=h1, duration_s=3.0, output_hz=10.0)
    assert np.allclose(a["x_m"], b["x_m"], atol=1e-9) and np.allclose(a["y_m"], -b["y_m"], atol=1e-9)
    assert np.allclose(a["heading_rad"], -b["heading_rad"], atol=1e-9)
    # the tail favouring the left (H2 > H1) turns counter-clockwise
    if h2 > h1 + 1e-4:
        assert a["heading_rad"].iloc[-1] > 0
