"""Heading control: Eq. 3.1, the bias law in both frames, Eq. 4.1, Appendix C, closed loop."""
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishtrack.errors import ModelError
from fishtrack.model import simulate
from fishtrack.model.controller import (
    KC_PER_RAD,
    FirmwareController,
    bias_from_error_compass,
    bias_from_error_world,
    compass_angle_from_pulse,
    compass_pulse_from_angle,
    compass_to_world_deg,
    world_to_compass_deg,
    wrap_error_deg,
)


# == Eq. 4.1 ================================================================================
@pytest.mark.parametrize("high_time_s, deg", [(1e-3, 0.0), (18.5e-3, 175.0), (37e-3, 360.0), (10e-3, 90.0)])
def test_eq41(high_time_s, deg):
    assert compass_angle_from_pulse(high_time_s) == pytest.approx(deg, abs=1e-9)
    assert compass_pulse_from_angle(deg) == pytest.approx(high_time_s, abs=1e-15)


@pytest.mark.parametrize("high_time_s", [0.5e-3, 0.0, 40e-3, -1e-3, float("nan")])
def test_out_of_range_pulses_are_rejected(high_time_s):
    with pytest.raises(ModelError, match=r"compass pulse high time .* out of range: expected 1 to 37 ms"):
        compass_angle_from_pulse(high_time_s)


# == Eq. 3.1 =================================================================================
@pytest.mark.parametrize("ref, meas, e", [
    (10, 350, 20), (350, 10, -20), (170, -170, -20), (-170, 170, 20), (0, 270, 90), (0, 90, -90),
    (90, 0, 90), (0, 180, -180), (720 + 5, -5, 10), (0, 0, 0),
])
def test_wrap_takes_the_short_way(ref, meas, e):
    assert wrap_error_deg(ref, meas) == pytest.approx(e)


@given(st.floats(-1000, 1000), st.floats(-1000, 1000))
def test_wrap_is_the_shortest_rotation(ref, meas):
    e = wrap_error_deg(ref, meas)
    assert -180 <= e <= 180
    assert math.isclose(math.cos(math.radians(meas + e)), math.cos(math.radians(ref)), abs_tol=1e-9)
    assert math.isclose(math.sin(math.radians(meas + e)), math.sin(math.radians(ref)), abs_tol=1e-9)


# == the bias law: compass frame (CW) vs world frame (CCW) ======================================
def test_gain_is_eq61():
    assert KC_PER_RAD == pytest.approx(5.729, abs=1e-3)  # 1 / 10 degrees (Eq. 6.1; the thesis truncates)


@settings(max_examples=60)
@given(st.floats(-180, 180), st.floats(-180, 180), st.floats(0, 360))
def test_compass_law_equals_world_law(ref_world, meas_world, north):
    ref_c = world_to_compass_deg(ref_world, north)
    meas_c = world_to_compass_deg(meas_world, north)
    e_compass = math.radians(wrap_error_deg(ref_c, meas_c))
    e_world = math.radians(wrap_error_deg(ref_world, meas_world))
    if abs(abs(math.degrees(e_world)) - 180) < 1e-6:
        return  # half a turn either way: both directions are right
    assert bias_from_error_compass(e_compass) == pytest.approx(bias_from_error_world(e_world), abs=1e-9)


def test_compass_frame_round_trip_and_direction():
    # north along +y: world 90 deg is compass 0, world 0 (east) is compass 90 (clockwise)
    assert world_to_compass_deg(90.0) == 0.0 and world_to_compass_deg(0.0) == 90.0
    assert world_to_compass_deg(180.0) == 270.0
    assert compass_to_world_deg(world_to_compass_deg(123.4, 17.0), 17.0) == pytest.approx(123.4)
    # the fish is at world 0 and wants world +10 (a left, CCW turn): the compass error is negative,
    # and B = -Kc e (compass) is positive, i.e. CCW (Sec. 3.2.2)
    e_c = wrap_error_deg(world_to_compass_deg(10.0), world_to_compass_deg(0.0))
    assert e_c == pytest.approx(-10.0) and bias_from_error_compass(math.radians(e_c)) == pytest.approx(1.0)


# == Appendix C firmware ====================================================================
@pytest.mark.parametrize("ref, meas, duties, bias", [
    (0.0, 0.0, (0, 1000), 0.0),  # symmetric
    (10.0, 0.0, (500, 1000), 1.0),  # 10 deg -> B = 1: low duty at neutral
    (0.0, -14.0, (700, 1000), 1.4),
    (0.0, -40.0, (700, 1000), 1.4),  # clamp 700
    (0.0, 10.0, (0, 500), -1.0),
    (0.0, 40.0, (0, 300), -1.4),  # clamp 300
    (5.0, 0.0, (250, 1000), 0.5),
    (170.0, -170.0, (0, 300), -1.4),  # short way: -20 deg
])
def test_firmware_setactuator_setvals(ref, meas, duties, bias):
    c = FirmwareController(heading_ref_deg=ref)
    c.set_actuator(meas)
    assert c.set_vals() == duties
    assert c.step(meas) == pytest.approx(bias)


def test_firmware_truncates_like_f_to_d():
    c = FirmwareController(heading_ref_deg=0.0)
    c.set_actuator(-0.0999)  # BIAS 0.00999 -> ACTSIGNAL 4.995 -> DUTYL 4
    assert c.set_vals() == (4, 1000)


# == closed loop =============================================================================
def _error_deg(sim, ref_deg):
    return np.array([wrap_error_deg(ref_deg, math.degrees(h)) for h in sim["heading_rad"]])


def test_closed_loop_10hz_settles_within_5deg_in_10s():
    sim = simulate(closed_loop=True, heading_ref_deg=0.0, heading0_deg=17.0, sample_hz=10.0, duration_s=30.0,
                   output_hz=10.0)
    e = _error_deg(sim, 0.0)
    t = sim["time_s"].to_numpy()
    assert abs(e[0]) == pytest.approx(17.0)
    assert np.abs(e[t >= 10.0]).max() < 5.0
    assert np.abs(e).max() <= 17.0 + 1e-9  # corrects towards the reference from the start


def test_closed_loop_025hz_shrinks_and_never_diverges():
    sim = simulate(closed_loop=True, heading_ref_deg=0.0, heading0_deg=17.0, sample_hz=0.25, duration_s=60.0,
                   output_hz=10.0)
    e = _error_deg(sim, 0.0)
    t = sim["time_s"].to_numpy()
    assert np.abs(e).max() <= 17.0 + 1e-9
    assert abs(e[np.argmin(abs(t - 4.0))]) < 17.0 / 2  # first reading period halves the error (Fig. 6.4)
    late = [np.abs(e[(t >= a) & (t < a + 20)]).max() for a in (10.0, 30.0)]
    assert late[0] < 12.0 and late[1] < 12.0 and late[1] <= late[0] + 0.5  # bounded, not growing


def test_closed_loop_holds_the_tail_neutral_before_each_reading():
    sim = simulate(closed_loop=True, heading_ref_deg=0.0, heading0_deg=17.0, sample_hz=0.25, duration_s=9.0,
                   output_hz=20.0)
    t = sim["time_s"].to_numpy()
    hold = ((t >= 3.5) & (t < 4.0)) | ((t >= 7.5) & (t < 8.0))
    assert (sim["thrust_n"][hold] == 0).all() and (sim["bias"][hold] == 0).all()
    assert (sim["thrust_n"][~hold] > 0).all()
    assert sim["bias"].iloc[0] == pytest.approx(-1.4)  # error -17 deg -> B = -1.7, saturated, turn CW


def test_closed_loop_turns_the_short_way_across_180():
    sim = simulate(closed_loop=True, heading_ref_deg=170.0, heading0_deg=-170.0, sample_hz=10.0, duration_s=20.0)
    h = np.degrees(sim["heading_rad"].to_numpy())  # continuous
    assert h.max() <= -170.0 + 1e-9  # clockwise only
    assert h[-1] == pytest.approx(-190.0, abs=2.0)  # 170 deg = -190 deg, 20 deg away


def test_closed_loop_rejects_bad_hold():
    with pytest.raises(ModelError, match="neutral_hold_s must be in"):
        simulate(closed_loop=True, heading_ref_deg=0.0, sample_hz=1.0, neutral_hold_s=2.0)


def test_cli_closed_loop(tmp_path):
    res = subprocess.run([sys.executable, "-m", "fishtrack", "simulate", "--out", "cl.csv", "--closed-loop",
                          "--heading-ref", "0", "--heading0-deg", "17", "--sample-hz", "10", "--duration", "12",
                          "--output-hz", "5"], capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    import pandas as pd

    sim = pd.read_csv(tmp_path / "cl.csv")
    assert abs(math.degrees(sim["heading_rad"].iloc[-1])) < 5.0 and sim["bias"].iloc[0] == pytest.approx(-1.4)


@pytest.mark.parametrize("args, match", [
    (["--closed-loop"], "--closed-loop needs --heading-ref"),
    (["--closed-loop", "--heading-ref", "0", "--bias", "1"], "sets the bias itself"),
    (["--bias", "1", "--h1", "0.01", "--h2", "0.01"], "either --bias or --h1/--h2"),
    (["--heading-ref", "10"], "--heading-ref needs --closed-loop"),
    (["--sample-hz", "0", "--closed-loop", "--heading-ref", "0"], "--sample-hz must be positive"),
])
def test_cli_simulate_usage_errors(tmp_path, args, match):
    res = subprocess.run([sys.executable, "-m", "fishtrack", "simulate", "--out", "x.csv", *args],
                         capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0]
    assert not (tmp_path / "x.csv").exists()
