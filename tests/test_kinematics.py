"""Kinematics against closed-form truth: arcs, straight lines, sinusoidal tail beats.

Point sets are written from closed forms here (follow-the-leader swimming: every body
point travels along the same path, the tail's lateral excursion is a known sinusoid
plus a known offset), so every expected number below is computed from the formula,
never from the code under test.
"""
import math
import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishtrack.config import KinematicsConfig
from fishtrack.errors import PointsError, UsageError
from fishtrack.kinematics.analysis import compute_kinematics, estimate_frequency, fit_circle
from fishtrack.schema import KINEMATICS_COLUMNS, SUMMARY_KEYS

BL = 0.254


def swim(*, radius=0.5, speed=0.127, beat_hz=2.0, tail_amp=0.02, head_amp=0.004, phase_deg=60.0, bias=0.0,
         fps=30.0, n=300, rotate=0.0, shift=(1.0, -2.0), mirror=False, ramp_s=None, d_head=0.1, d_tail=0.15):
    """World points (x right, y up, m) of a fish swimming on a circle (radius > 0: CCW) or a
    straight line (radius = inf), head and tail oscillating across the path."""
    t = np.arange(n) / fps
    s = speed * t if ramp_s is None else speed * ramp_s * np.log(np.cosh(t / ramp_s))
    w = 2 * math.pi * beat_hz

    def path(arc):
        if math.isinf(radius):
            return arc, 0 * arc, np.ones_like(arc), 0 * arc
        th = arc / radius
        return radius * np.sin(th), radius * (1 - np.cos(th)), np.cos(th), np.sin(th)

    def at(offset, lateral):
        px, py, tx, ty = path(s + offset)
        return px - lateral * ty, py + lateral * tx

    pts = {
        "head": at(d_head, head_amp * np.cos(w * t)),
        "mid": at(0.0, 0 * t),
        "tail": at(-d_tail, tail_amp * np.cos(w * t - math.radians(phase_deg)) + bias),
    }
    c, sn = math.cos(rotate), math.sin(rotate)
    data = {"frame": np.arange(n)}
    for k, (x, y) in pts.items():
        if mirror:
            y = -y
        data[f"{k}_x_m"] = c * x - sn * y + shift[0]
        data[f"{k}_y_m"] = sn * x + c * y + shift[1]
    return pd.DataFrame(data)


def run(df, **kw):
    kw.setdefault("fps", 30.0)
    kw.setdefault("body_length_m", BL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # clean input must not warn
        return compute_kinematics(df, **kw)


def rel(a, b):
    return abs(a - b) / abs(b)


def axis_truth(*, radius, tail_amp, bias, d_head=0.1, d_tail=0.15):
    """(H1, H2) of `swim` from its closed form: the tail's extreme signed distances from
    the body's neutral axis line (through the mid, along mid -> beat-free head).

    In the mid's frame (mid at 0, path tangent along x), the follow-the-leader point at
    arc length sigma with lateral l is ``(R sin q - l sin q, R (1 - cos q) + l cos q)``,
    ``q = sigma / R``; the head's beat averages to 0, so the axis runs to P(d_head, 0),
    and the tail's distance from it is linear in its lateral l = bias + A cos(...).
    """
    if math.isinf(radius):
        return tail_amp - bias, tail_amp + bias

    def point(sigma, lateral):
        q = sigma / radius
        return (radius * math.sin(q) - lateral * math.sin(q), radius * (1 - math.cos(q)) + lateral * math.cos(q))

    hx, hy = point(d_head, 0.0)
    ux, uy = hx / math.hypot(hx, hy), hy / math.hypot(hx, hy)

    def dist(lateral):
        px, py = point(-d_tail, lateral)
        return ux * py - uy * px

    return -dist(bias - tail_amp), dist(bias + tail_amp)


def rigid_turn(*, radius=0.6, slip_deg=8.0, tail_amp=0.012, bias=0.004, head_amp=0.002, beat_hz=2.0,
               speed=0.12, fps=30.0, n=300, d_head=0.064, d_tail=0.19):
    """A robot-like fish (rigid front, straight body axis) whose mid runs on a circle with
    the body turned `slip_deg` off the path (it does not follow its path, as the
    'from-model' synth scene): the tail sits `bias` off the axis, so H1 = A - bias and
    H2 = A + bias exactly."""
    t = np.arange(n) / fps
    th = speed * t / radius
    mx, my = radius * np.sin(th), radius * (1 - np.cos(th))
    h = th + math.radians(slip_deg)
    ux, uy = np.cos(h), np.sin(h)
    w = 2 * math.pi * beat_hz
    lh = head_amp * np.cos(w * t)
    lt = bias + tail_amp * np.cos(w * t - 2.5)
    return pd.DataFrame({"frame": np.arange(n),
                         "head_x_m": mx + d_head * ux - lh * uy, "head_y_m": my + d_head * uy + lh * ux,
                         "mid_x_m": mx, "mid_y_m": my,
                         "tail_x_m": mx - d_tail * ux - lt * uy, "tail_y_m": my - d_tail * uy + lt * ux})


# == turning and curvature ================================================================
@pytest.mark.parametrize("smoothing", ["auto", "poly4", "butter", "spline"])
def test_steady_arc_radius_within_one_percent(smoothing):
    R = 0.5
    kin, s = run(swim(radius=R, n=150), smoothing=smoothing)  # 72 degrees of arc
    assert rel(s["turn_radius_m"], R) < 0.01
    assert rel(s["turn_radius_bl"], R / BL) < 0.01
    assert rel(s["turn_radius_curvature_m"], R) < 0.01
    inner = kin["curvature_per_m"].to_numpy()[30:-30]
    assert np.allclose(inner, 1 / R, rtol=0.01)
    # left (CCW) turn: positive curvature and turn rate; turn rate = U / R
    assert rel(s["mean_turn_rate_deg_per_s"], math.degrees(0.127 / R)) < 0.01


def test_long_arc_auto_smoothing():
    # 290 degrees of arc: too much for one polynomial, 'auto' switches to the Butterworth fit
    kin, s = run(swim(radius=0.5, n=600))
    assert s["smoothing_used"] == "butter"
    assert rel(s["turn_radius_m"], 0.5) < 0.01 and rel(s["turn_radius_curvature_m"], 0.5) < 0.01
    assert np.allclose(kin["curvature_per_m"].to_numpy()[30:-30], 2.0, rtol=0.01)
    assert np.allclose(kin["speed_m_per_s"].to_numpy()[30:-30], 0.127, rtol=0.01)


def test_clockwise_turn_is_negative():
    _, s = run(swim(radius=0.4, mirror=True, n=200))
    assert s["turn_radius_m"] < 0 and s["mean_turn_rate_deg_per_s"] < 0
    assert rel(-s["turn_radius_m"], 0.4) < 0.01


@pytest.mark.parametrize("smoothing", ["poly4", "butter", "spline"])
def test_straight_path_has_zero_curvature(smoothing):
    kin, s = run(swim(radius=math.inf, rotate=0.7, n=200), smoothing=smoothing)
    curv = kin["curvature_per_m"].to_numpy()
    assert np.all(np.abs(curv[np.isfinite(curv)]) < 1e-6)
    assert math.isinf(s["turn_radius_m"])
    assert abs(s["mean_turn_rate_deg_per_s"]) < 1e-3


def test_circle_fit_exact_and_straight():
    th = np.linspace(0.3, 1.4, 50)
    xc, yc, r = fit_circle(2 + 0.7 * np.cos(th), -1 + 0.7 * np.sin(th))
    assert (xc, yc, r) == pytest.approx((2, -1, 0.7), abs=1e-9)
    assert math.isinf(fit_circle(np.arange(10.0), 2 * np.arange(10.0))[2])


def test_heading_unwrapped_through_180_degrees():
    # a full circle and more: the heading passes +-180 degrees twice and must keep growing
    R, U = 0.3, 0.2
    n = int(1.3 * 2 * math.pi * R / U * 30)
    kin, s = run(swim(radius=R, speed=U, n=n))
    heading = kin["heading_rad"].to_numpy()
    assert np.all(np.diff(heading) > 0)
    assert heading[-1] - heading[0] > 2 * math.pi
    rate = kin["turn_rate_rad_per_s"].to_numpy()[30:-30]
    assert np.allclose(rate, U / R, rtol=0.01)
    assert rel(s["mean_turn_rate_deg_per_s"], math.degrees(U / R)) < 0.01


# == speed, distance, time stamps ===========================================================
def test_speed_within_two_percent_after_startup():
    # from rest: speed = U tanh(t / ramp), distance = U ramp log cosh(t / ramp)
    U, ramp, fps = 0.127, 0.5, 30.0
    kin, s = run(swim(radius=0.6, speed=U, ramp_s=ramp, fps=fps, n=300), fps=fps)
    t = kin["time_s"].to_numpy()
    true_speed = U * np.tanh(t / ramp)
    after = t > 4 * ramp
    assert np.all(np.abs(kin["speed_m_per_s"].to_numpy()[after] / true_speed[after] - 1) < 0.02)
    true_dist = U * ramp * np.log(np.cosh(t / ramp))
    assert rel(s["distance_m"], true_dist[-1]) < 0.01


def test_distance_and_speed_are_stamped_at_their_own_sample():
    # uniform straight motion: distance(t_i) = U t_i exactly (the script stamps it at t_(i-1))
    U = 0.15
    with pytest.warns(UserWarning, match="no clear tail beat"):
        kin, _ = compute_kinematics(swim(radius=math.inf, speed=U, tail_amp=0.0, head_amp=0.0, n=60), fps=30.0,
                                    body_length_m=BL, smoothing="poly4")
    t = kin["time_s"].to_numpy()
    assert np.allclose(kin["distance_m"], U * t, atol=1e-9)
    assert np.allclose(kin["speed_m_per_s"], U, atol=1e-9)
    assert np.allclose(kin["accel_m_per_s2"], 0, atol=1e-9)


# == tail beat ===============================================================================
@pytest.mark.parametrize("beat_hz,n", [(2.0, 300), (1.83, 160), (3.37, 123)])
def test_tail_beat_frequency_within_half_percent(beat_hz, n):
    _, s = run(swim(beat_hz=beat_hz, n=n))
    assert rel(s["tail_beat_hz"], beat_hz) < 0.005


@pytest.mark.parametrize("fs,n,f", [(30.0, 123, 2.37), (10.0, 57, 0.383), (10.0, 40, 0.61)])
def test_frequency_precise_to_a_fraction_of_a_bin(fs, n, f):
    # FFT bin = fs / n (0.24, 0.18, 0.25 Hz); the last two are 2.2 and 2.4 cycles only
    t = np.arange(n) / fs
    f_est, r2 = estimate_frequency(t, 0.01 * np.sin(2 * math.pi * f * t + 0.4) + 0.3 * t - 0.2 * t ** 2)
    assert abs(f_est - f) < 0.01 * fs / n
    assert r2 > 0.999


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_noisy_points(seed):
    # 1 mm of noise on every coordinate (0.4 px at 400 px/m, a twentieth of the tail's
    # amplitude): the peak values come from per-cycle fits, so noise does not inflate them
    rng = np.random.default_rng(seed)
    df = swim(beat_hz=2.2, n=300, bias=0.005, radius=0.6)
    for c in df.columns[1:]:
        df[c] = df[c] + rng.normal(0, 0.001, len(df))
    _, s = run(df)
    assert rel(s["tail_beat_hz"], 2.2) < 0.005
    assert rel(s["tail_amplitude_m"], 0.02) < 0.03
    h1, h2 = axis_truth(radius=0.6, tail_amp=0.02, bias=0.005)
    assert abs(s["tail_h1_m"] - h1) < 0.03 * 0.02 and abs(s["tail_h2_m"] - h2) < 0.03 * 0.02
    assert abs(s["head_tail_phase_deg"] - 60) < 5
    assert rel(s["turn_radius_m"], 0.6) < 0.01


@pytest.mark.parametrize("seed", [0, 2])
def test_beat_found_when_the_head_mid_axis_is_noisy(seed):
    # the synth fish's proportions: head 0.064 m ahead of mid, tail 0.19 m behind, 4 s on
    # a 0.35 m arc, 0.5 px of noise at 446 px/m; the short head-mid axis turns the noise
    # into 3x as much across it at the tail
    rng = np.random.default_rng(seed)
    df = swim(n=120, d_head=0.064, d_tail=0.19, tail_amp=0.025, head_amp=0.005, radius=0.35, speed=0.12,
              phase_deg=143)
    for c in df.columns[1:]:
        df[c] = df[c] + rng.normal(0, 0.0011, len(df))
    _, s = run(df)
    assert rel(s["tail_beat_hz"], 2.0) < 0.005
    assert rel(s["tail_amplitude_m"], 0.025) < 0.03
    assert abs(s["head_tail_phase_deg"] - 143) < 5


@pytest.mark.parametrize("radius", [math.inf, 0.5])
def test_amplitudes_and_h1_h2_within_three_percent(radius):
    A, offset = 0.02, 0.006  # straight: the tail beats 2.6 cm to the left and 1.4 cm to the right
    _, s = run(swim(radius=radius, tail_amp=A, bias=offset, head_amp=0.005, n=300))
    h1, h2 = axis_truth(radius=radius, tail_amp=A, bias=offset)
    if radius == 0.5:  # the body bent along the turn puts the tail further left of the front axis
        assert h1 < -0.01 and h2 > 0.05
    assert abs(s["tail_h1_m"] - h1) < 0.03 * A  # right
    assert abs(s["tail_h2_m"] - h2) < 0.03 * A  # left
    assert rel(s["tail_amplitude_m"], A) < 0.03
    assert rel(s["head_amplitude_m"], 0.005) < 0.03
    # the tail's mean offset from the axis: the midpoint of its extremes (linear in l)
    assert abs(s["tail_mean_offset_m"] - (h2 - h1) / 2) < 0.03 * A


@pytest.mark.parametrize("slip_deg", [0.0, 8.0, -12.0])
def test_h1_h2_of_a_rigid_body_turning_off_its_path(slip_deg):
    # the body axis is not the path: offset from a keypoint's path would be wrong here
    A, bias = 0.012, 0.004
    _, s = run(rigid_turn(slip_deg=slip_deg, tail_amp=A, bias=bias))
    assert abs(s["tail_h1_m"] - (A - bias)) < 0.03 * A
    assert abs(s["tail_h2_m"] - (A + bias)) < 0.03 * A
    assert abs(s["tail_mean_offset_m"] - bias) < 0.03 * A


@pytest.mark.parametrize("radius", [math.inf, 0.6])
@pytest.mark.parametrize("seed", [11, 12])
def test_h1_h2_robust_to_subpixel_noise(radius, seed):
    # 0.3 px of noise at 446 px/m (the synth scale) on every coordinate, synth proportions:
    # H1 / H2 stay within 3 % of the amplitude of the closed form (a path-projection
    # estimate of the offset used to jump by several amplitudes here)
    A, bias = 0.0116, 0.0058
    df = swim(radius=radius, tail_amp=A, bias=bias, head_amp=0.002, d_head=0.064, d_tail=0.19, speed=0.12,
              phase_deg=143, n=300)
    rng = np.random.default_rng(seed)
    for c in df.columns[1:]:
        df[c] = df[c] + rng.normal(0, 0.3 / 446, len(df))
    _, s = run(df)
    h1, h2 = axis_truth(radius=radius, tail_amp=A, bias=bias, d_head=0.064, d_tail=0.19)
    assert abs(s["tail_h1_m"] - h1) < 0.03 * A
    assert abs(s["tail_h2_m"] - h2) < 0.03 * A


@pytest.mark.parametrize("phase_deg", [30.0, 143.0, -50.0, 179.0])
def test_head_tail_phase_within_five_degrees(phase_deg):
    _, s = run(swim(phase_deg=phase_deg, radius=0.6, n=240))
    diff = (s["head_tail_phase_deg"] - phase_deg + 180) % 360 - 180
    assert abs(diff) < 5


def test_lateral_positive_to_the_left():
    # straight swim along +x: left is +y; the tail's lateral deflection is its y
    kin, _ = run(swim(radius=math.inf, shift=(0, 0), n=200))
    t = kin["time_s"].to_numpy()
    truth = 0.02 * np.cos(2 * math.pi * 2.0 * t - math.radians(60))
    inner = slice(20, -20)
    assert np.allclose(kin["tail_lateral_m"].to_numpy()[inner], truth[inner], atol=4e-4)


def test_line_method_is_orientation_free():
    # swimming along image x, where the 2007 x(y) fit breaks down
    for rotate in (0.0, math.pi / 2, 2.0):
        kin, s = run(swim(radius=math.inf, rotate=rotate, n=200), lateral_method="line")
        t = kin["time_s"].to_numpy()
        truth = 0.02 * np.cos(2 * math.pi * 2.0 * t - math.radians(60))
        assert np.allclose(kin["tail_lateral_m"], truth - truth.mean(), atol=2e-4)
        assert rel(s["tail_beat_hz"], 2.0) < 0.005


def test_path_method_ignores_turning():
    # on an arc the line method reads the turn as deflection; the path method does not
    kin_path, s_path = run(swim(radius=0.3, n=300))
    kin_line, _ = run(swim(radius=0.3, n=300), lateral_method="line")
    assert rel(s_path["tail_amplitude_m"], 0.02) < 0.03
    assert np.nanmax(np.abs(kin_line["mid_lateral_m"])) > 0.05  # the turn, read as deflection
    assert np.nanmax(np.abs(kin_path["mid_lateral_m"])) < 1e-3


@pytest.mark.parametrize("lateral_method", ["path", "line"])
def test_fish_swimming_in_place(lateral_method):
    # a flume: the body stays put and only beats; the path has no direction, the body axis does
    kin, s = run(swim(speed=0.0, radius=math.inf, rotate=1.1, n=200), lateral_method=lateral_method)
    assert rel(s["tail_beat_hz"], 2.0) < 0.005
    assert rel(s["tail_amplitude_m"], 0.02) < 0.03
    assert abs(s["head_tail_phase_deg"] - 60.0) < 5
    assert s["mean_speed_m_per_s"] < 1e-9 and kin["curvature_per_m"].isna().all()


@settings(max_examples=8, deadline=None)
@given(angle=st.floats(-math.pi, math.pi), dx=st.floats(-5, 5), dy=st.floats(-5, 5))
def test_rigid_motion_changes_nothing(angle, dx, dy):
    base_kin, base = run(swim(radius=0.5, n=150, shift=(0, 0)))
    kin, moved = run(swim(radius=0.5, n=150, rotate=angle, shift=(dx, dy)))
    for key in ("tail_beat_hz", "tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m",
                "head_tail_phase_deg", "turn_radius_m", "distance_m", "mean_turn_rate_deg_per_s"):
        assert moved[key] == pytest.approx(base[key], rel=1e-6, abs=1e-9), key
    for col in ("head_lateral_m", "mid_lateral_m", "tail_lateral_m", "curvature_per_m", "speed_m_per_s"):
        assert np.allclose(kin[col], base_kin[col], atol=1e-8), col


@pytest.mark.parametrize("speed", [0.127, 0.004, 0.0])  # swimming, drifting in a flume, in place
def test_time_scale_changes_only_rates(speed):
    # the same points at 10x the frame rate: frequency and speeds x10, every length and
    # angle unchanged (the trackter trout's container says 10 fps, the camera ran at 100)
    df = swim(radius=0.5, speed=speed, n=200)
    _, slow = run(df, fps=30.0)
    _, fast = run(df, fps=300.0)
    assert fast["tail_beat_hz"] == pytest.approx(10 * slow["tail_beat_hz"], rel=1e-6)
    for key in ("tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m", "head_tail_phase_deg",
                "distance_m"):
        assert fast[key] == pytest.approx(slow[key], rel=1e-6, abs=1e-12), key
    assert fast["mean_speed_m_per_s"] == pytest.approx(10 * slow["mean_speed_m_per_s"], rel=1e-6, abs=1e-12)
    assert fast["swims_along_path"] == slow["swims_along_path"] == (speed > 0.01)


def test_mirror_flips_signs():
    _, s = run(swim(radius=0.5, n=200, bias=0.004))
    kin_m, m = run(swim(radius=0.5, n=200, bias=0.004, mirror=True))
    assert m["turn_radius_m"] == pytest.approx(-s["turn_radius_m"], rel=1e-6)
    # a mirrored fish beats to the other side: H1 and H2 swap
    assert m["tail_h1_m"] == pytest.approx(s["tail_h2_m"], rel=1e-3)
    assert m["tail_h2_m"] == pytest.approx(s["tail_h1_m"], rel=1e-3)


# == table and summary =========================================================================
def test_contract_columns_and_summary_keys():
    kin, s = run(swim(n=120))
    assert list(kin.columns[:len(KINEMATICS_COLUMNS)]) == list(KINEMATICS_COLUMNS)
    assert set(SUMMARY_KEYS) - {"px_per_m"} <= set(s)
    assert s["n_frames"] == 120 and s["n_frames_missing"] == 0


def test_frames_with_step_and_missing_rows():
    df = swim(n=200, fps=30.0)
    df = df.iloc[::2].reset_index(drop=True)  # every 2nd frame: step 2 at 30 fps = 15 Hz
    df = df.drop(index=[40, 41]).reset_index(drop=True)  # two rows missing altogether
    kin, s = compute_kinematics(df, fps=30.0, body_length_m=BL)
    assert s["frame_step"] == 2
    assert s["n_frames"] == 100 and s["n_frames_missing"] == 2 and s["n_frames_bridged"] == 2
    assert np.allclose(kin["time_s"], kin["frame"] / 30.0)
    assert rel(s["tail_beat_hz"], 2.0) < 0.005


# == gaps ==========================================================================================
def test_short_gaps_bridged_never_zero_filled():
    df = swim(n=200)
    full_kin, full = run(df)
    gappy = df.copy()
    gappy.loc[50:54, ["tail_x_m", "tail_y_m"]] = np.nan
    gappy.loc[120, ["head_x_m", "head_y_m", "mid_x_m", "mid_y_m"]] = np.nan
    kin, s = compute_kinematics(gappy, fps=30.0, body_length_m=BL)
    assert s["n_frames_missing"] == 6 and s["n_frames_bridged"] == 6
    bridged = kin["bridged"].to_numpy()
    assert bridged[50:55].all() and bridged[120] and bridged.sum() == 6
    # bridged by interpolation: close to the true points, nowhere near zero
    assert np.allclose(kin["tail_x_m"][50:55], df["tail_x_m"][50:55], atol=2e-3)
    assert np.all(np.abs(kin["tail_x_m"][50:55]) > 0.5)
    assert rel(s["tail_beat_hz"], full["tail_beat_hz"]) < 0.005


def test_long_gap_is_reported_and_not_filled():
    df = swim(n=300)
    df.loc[100:139, ["tail_x_m", "tail_y_m"]] = np.nan  # 40 frames > max_gap_frames
    with pytest.warns(UserWarning, match="gaps longer than 10 frames"):
        kin, s = compute_kinematics(df, fps=30.0, body_length_m=BL)
    assert s["first_frame_analysed"] == 140 and s["last_frame_analysed"] == 299
    assert kin["tail_x_m"][100:140].isna().all()
    assert kin["speed_m_per_s"][:140].isna().all()
    assert not kin["analysed"][:140].any() and kin["analysed"][140:].all()


def test_max_gap_is_configurable():
    df = swim(n=200)
    df.loc[80:91, ["tail_x_m", "tail_y_m"]] = np.nan  # 12 frames
    _, s = compute_kinematics(df, fps=30.0, body_length_m=BL, config=KinematicsConfig(max_gap_frames=15))
    assert s["n_frames_bridged"] == 12 and s["n_frames_analysed"] == 200


# == bad input =======================================================================================
def test_missing_columns():
    with pytest.raises(PointsError, match=r"lacks column\(s\) \['tail_y_m'\]"):
        compute_kinematics(swim(n=50).drop(columns="tail_y_m"), fps=30, body_length_m=BL)


def test_all_nan_keypoints():
    df = swim(n=50)
    df.loc[:, "tail_x_m"] = np.nan
    with pytest.raises(PointsError, match="tail point is missing .NaN. in every one of the 50 frames"):
        compute_kinematics(df, fps=30, body_length_m=BL)


def test_too_few_frames():
    with pytest.raises(PointsError, match=r"only 5 consecutive usable frame\(s\).*expected at least 8"):
        compute_kinematics(swim(n=5), fps=30, body_length_m=BL)


def test_unsorted_and_duplicate_frames():
    df = swim(n=50)
    df.loc[10, "frame"] = 3  # frames 0..9, 3, 11, ...
    with pytest.raises(PointsError, match="not strictly increasing: frame 3 follows frame 9"):
        compute_kinematics(df, fps=30, body_length_m=BL)


def test_frames_too_sparse_for_a_regular_grid():
    df = swim(n=20)
    df.loc[19, "frame"] = 10 ** 9  # a typo in the last frame number
    with pytest.raises(PointsError,
                       match=r"20 frames spread over frames 0 to 1000000000 \(1000000001 at a step of 1\)"):
        compute_kinematics(df, fps=30, body_length_m=BL)


def test_non_numeric_values():
    df = swim(n=50).astype({"mid_x_m": object})
    df.loc[7, "mid_x_m"] = "abc"
    with pytest.raises(PointsError, match=r"column 'mid_x_m' row 9: expected a number, but got 'abc'"):
        compute_kinematics(df, fps=30, body_length_m=BL)


@pytest.mark.parametrize("kwargs,match", [
    (dict(fps=0), "--fps must be a positive number, but got 0"),
    (dict(fps=float("nan")), "--fps must be a positive number"),
    (dict(body_length_m=-1), "--body-length-m must be a positive number"),
    (dict(smoothing="cubic"), "invalid --smoothing 'cubic'; must be one of"),
    (dict(lateral_method="chord"), "invalid --lateral 'chord'"),
])
def test_bad_options(kwargs, match):
    args = dict(fps=30.0, body_length_m=BL)
    args.update(kwargs)
    with pytest.raises(UsageError, match=match):
        compute_kinematics(swim(n=50), **args)


def test_no_tail_beat_gives_nan_with_warning():
    df = swim(radius=0.5, tail_amp=0.0, head_amp=0.0, n=120)
    with pytest.warns(UserWarning, match="no clear tail beat"):
        kin, s = compute_kinematics(df, fps=30, body_length_m=BL)
    assert math.isnan(s["tail_beat_hz"]) and math.isnan(s["tail_h1_m"])
    assert rel(s["turn_radius_m"], 0.5) < 0.01  # the rest still works
