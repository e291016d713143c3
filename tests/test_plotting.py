"""Plot tests: the artists' data (lines, labels, titles), not pixels.

The input is a closed-form trial: a fish swimming counter-clockwise round a circle of
radius R at speed U, its tail, head and mid body deflected by sines at f Hz.
"""
import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from fishtrack.errors import PointsError
from fishtrack.report import plots as plotting
from fishtrack.schema import KINEMATICS_COLUMNS

FPS, R_M, U_M_PER_S, F_HZ, A_M, PPM, L_M = 30.0, 0.5, 0.1, 2.0, 0.02, 500.0, 0.254


def circle_trial(n=120, *, extra=True):
    """kinematics (contract columns, plus optional ones when `extra`) and points of the circle."""
    t = np.arange(n) / FPS
    theta = U_M_PER_S * t / R_M
    heading = theta + np.pi / 2
    mx, my = R_M * np.cos(theta), R_M * np.sin(theta)
    dx, dy = np.cos(heading), np.sin(heading)
    lat = {"head": 0.3 * A_M * np.sin(2 * np.pi * F_HZ * t + 2.0), "mid": 0.1 * A_M * np.sin(2 * np.pi * F_HZ * t),
           "tail": A_M * np.sin(2 * np.pi * F_HZ * t)}
    along = {"head": L_M / 2, "mid": 0.0, "tail": -L_M / 2}
    k = {"frame": np.arange(n), "time_s": t}
    for key in ("head", "mid", "tail"):
        k[f"{key}_x_m"] = mx + along[key] * dx - lat[key] * dy
        k[f"{key}_y_m"] = my + along[key] * dy + lat[key] * dx
    for key in ("head", "mid", "tail"):
        k[f"{key}_lateral_m"] = lat[key]
    k.update(heading_rad=heading, speed_m_per_s=np.full(n, U_M_PER_S), curvature_per_m=np.full(n, 1 / R_M))
    if extra:  # optional columns, named as fishtrack.kinematics.analysis names them (mid: no prefix)
        k["distance_m"] = U_M_PER_S * t
        k["accel_m_per_s2"] = np.zeros(n)
        for key in ("head", "tail"):
            k[f"{key}_distance_m"] = U_M_PER_S * t
            k[f"{key}_speed_m_per_s"] = np.full(n, U_M_PER_S)
        for key in ("head", "mid", "tail"):
            k[f"{key}_fit_x_m"] = mx + along[key] * dx
            k[f"{key}_fit_y_m"] = my + along[key] * dy
        k["heading_smooth_rad"] = heading
        k["turn_rate_rad_per_s"] = np.full(n, U_M_PER_S / R_M)
    kin = pd.DataFrame(k)
    pts = pd.DataFrame({"frame": kin["frame"], "time_s": t})
    for key in ("head", "mid", "tail"):
        pts[f"{key}_x_px"] = kin[f"{key}_x_m"] * PPM + 400.0
        pts[f"{key}_y_px"] = -kin[f"{key}_y_m"] * PPM + 300.0
    pts["width_px"], pts["source"], pts["quality"] = 0.0508 * PPM, "auto", 1.0
    return kin, pts


def _lines_by_label(ax):
    return {line.get_label(): line for line in ax.get_lines()}


def test_contract_columns_are_all_a_circle_trial_has():
    kin, _ = circle_trial(extra=False)
    assert list(kin.columns) == list(KINEMATICS_COLUMNS)


def test_lateral_lines_are_the_input_columns_with_script_title_and_units():
    kin, _ = circle_trial()
    fig = plotting.plot_lateral(kin, title="Clear Bass F 2.0 Hz")
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    lines = _lines_by_label(ax)
    assert set(lines) == {"Head", "Tail", "Mid body"}
    for label, key in (("Head", "head"), ("Tail", "tail"), ("Mid body", "mid")):
        np.testing.assert_array_equal(lines[label].get_xdata(), kin["time_s"].to_numpy())
        np.testing.assert_array_equal(lines[label].get_ydata(), kin[f"{key}_lateral_m"].to_numpy())
    assert ax.get_title() == "Clear Bass F 2.0 Hz"
    assert "[s]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()
    assert ax.get_legend() is not None


@pytest.mark.parametrize("func, columns, unit", [
    (plotting.plot_distance, {"Head": "head_distance_m", "Mid body": "distance_m", "Tail": "tail_distance_m"}, "[m]"),
    (plotting.plot_speed, {"Head": "head_speed_m_per_s", "Mid body": "speed_m_per_s", "Tail": "tail_speed_m_per_s"},
     "[m/s]"),
    (plotting.plot_acceleration, {"Mid body": "accel_m_per_s2"}, "[m/s²]"),
])
def test_per_keypoint_time_series(func, columns, unit):
    kin, _ = circle_trial()
    ax = func(kin).axes[0]
    lines = _lines_by_label(ax)
    assert set(lines) == set(columns)
    for label, column in columns.items():
        np.testing.assert_array_equal(lines[label].get_xdata(), kin["time_s"].to_numpy())
        np.testing.assert_array_equal(lines[label].get_ydata(), kin[column].to_numpy())
    assert unit in ax.get_ylabel() and "[s]" in ax.get_xlabel()


def test_prefixed_mid_column_wins_over_the_fallback():
    kin, _ = circle_trial()
    kin["mid_distance_m"] = 2 * kin["distance_m"]
    line = _lines_by_label(plotting.plot_distance(kin).axes[0])["Mid body"]
    np.testing.assert_array_equal(line.get_ydata(), kin["mid_distance_m"].to_numpy())


def test_distance_is_straight_line_u_t_on_the_circle():
    kin, _ = circle_trial()
    line = _lines_by_label(plotting.plot_distance(kin).axes[0])["Mid body"]
    np.testing.assert_allclose(line.get_ydata(), U_M_PER_S * line.get_xdata(), atol=1e-12)


def test_speed_falls_back_to_contract_column():
    kin, _ = circle_trial(extra=False)
    ax = plotting.plot_speed(kin).axes[0]
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), np.full(len(kin), U_M_PER_S))


def test_missing_optional_columns_raise_points_error_naming_them():
    kin, _ = circle_trial(extra=False)
    with pytest.raises(PointsError, match="distance figure needs one of the columns .*head_distance_m"):
        plotting.plot_distance(kin)
    with pytest.raises(PointsError, match="turn-rate figure needs one of the columns .*turn_rate_rad_per_s"):
        plotting.plot_turn_rate(kin)
    with pytest.raises(PointsError, match="fit figure needs fitted positions"):
        plotting.plot_fit_vs_measured(kin)
    with pytest.raises(PointsError, match=r"lateral-deflection figure needs column\(s\) \['time_s'\]"):
        plotting.plot_lateral(kin.drop(columns="time_s"), title="x")


def test_heading_in_degrees_with_fit():
    kin, _ = circle_trial()
    ax = plotting.plot_heading(kin).axes[0]
    lines = _lines_by_label(ax)
    # CCW circle starting at (R, 0): heading = 90 deg + U t / R in degrees
    expected = 90.0 + np.degrees(U_M_PER_S * kin["time_s"].to_numpy() / R_M)
    np.testing.assert_allclose(lines["Measured"].get_ydata(), expected, atol=1e-9)
    np.testing.assert_allclose(lines["Smoothed (fit)"].get_ydata(), expected, atol=1e-9)
    assert "[deg]" in ax.get_ylabel()


def test_turn_rate_in_deg_per_s_and_mean_line():
    kin, _ = circle_trial()
    mean = math.degrees(U_M_PER_S / R_M)
    ax = plotting.plot_turn_rate(kin, mean_turn_rate_deg_per_s=mean).axes[0]
    lines = ax.get_lines()
    np.testing.assert_allclose(lines[0].get_ydata(), 11.459155902616464, rtol=1e-12)  # 0.2 rad/s in deg/s
    assert any(np.allclose(line.get_ydata(), mean) and line.get_linestyle() == "--" for line in lines[1:])
    assert "[deg/s]" in ax.get_ylabel()


def test_turn_radius_from_curvature_in_body_lengths():
    kin, _ = circle_trial(extra=False)
    ax = plotting.plot_turn_radius(kin, body_length_m=L_M, turn_radius_bl=R_M / L_M).axes[0]
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), R_M / L_M, rtol=1e-12)
    assert ax.get_yscale() == "log"
    assert "body lengths" in ax.get_ylabel()


def test_turn_radius_straight_path_is_nan_not_zero():
    kin, _ = circle_trial(extra=False)
    kin["curvature_per_m"] = 0.0
    y = plotting.plot_turn_radius(kin, body_length_m=L_M).axes[0].get_lines()[0].get_ydata()
    assert np.all(np.isnan(y))


def test_fit_vs_measured_draws_markers_and_lines_in_metres():
    kin, _ = circle_trial()
    ax = plotting.plot_fit_vs_measured(kin).axes[0]
    lines = _lines_by_label(ax)
    np.testing.assert_array_equal(lines["Actual data mid body"].get_xdata(), kin["mid_x_m"].to_numpy())
    np.testing.assert_array_equal(lines["Fitted data tail"].get_ydata(), kin["tail_fit_y_m"].to_numpy())
    assert ax.get_title() == "Compare fit" and "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()


def test_tail_spectrum_of_a_sine_peaks_at_its_frequency_and_amplitude():
    t = np.arange(300) / FPS
    freq, amp = plotting.tail_spectrum(t, A_M * np.sin(2 * np.pi * F_HZ * t))
    peak = int(np.argmax(amp))
    assert abs(freq[peak] - F_HZ) < 0.5 / (t[-1] - t[0])
    assert amp[peak] == pytest.approx(A_M, rel=0.02)


def test_tail_spectrum_bridges_missing_samples():
    t = np.arange(300) / FPS
    y = A_M * np.sin(2 * np.pi * F_HZ * t)
    y[100:110] = np.nan
    freq, amp = plotting.tail_spectrum(t, y)
    assert abs(freq[np.argmax(amp)] - F_HZ) < 0.1


def test_tail_spectrum_needs_samples():
    with pytest.raises(PointsError, match="at least 4 finite deflection samples, but got 2"):
        plotting.tail_spectrum([0, 1, 2, 3], [0.0, np.nan, 1.0, np.nan])


def test_spectrum_marker_is_the_summary_frequency_not_a_search():
    kin, _ = circle_trial(300)
    ax = plotting.plot_tail_spectrum(kin, tail_beat_hz=2.5).axes[0]  # deliberately off-peak
    marker = _lines_by_label(ax)["Tail beat 2.5 Hz"]
    np.testing.assert_array_equal(marker.get_xdata(), [2.5])
    assert "[Hz]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()
    verticals = [line for line in ax.get_lines() if list(line.get_xdata()) == [2.5, 2.5]]
    assert verticals


def test_spectrum_without_frequency_says_so():
    kin, _ = circle_trial(300)
    ax = plotting.plot_tail_spectrum(kin, tail_beat_hz=None).axes[0]
    assert "Tail-beat frequency not determined" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_tracks_in_pixels_over_background_with_fits():
    kin, pts = circle_trial()
    background = np.zeros((600, 800, 3), np.uint8)
    fits = {"mid": (np.array([1.0, 2.0]), np.array([3.0, 4.0]))}
    ax = plotting.plot_tracks_px(pts, background=background, background_label="frame 0", fits_px=fits).axes[0]
    lines = _lines_by_label(ax)
    np.testing.assert_array_equal(lines["Tail (measured)"].get_xdata(), pts["tail_x_px"].to_numpy())
    np.testing.assert_array_equal(lines["Tail (measured)"].get_ydata(), pts["tail_y_px"].to_numpy())
    np.testing.assert_array_equal(lines["Mid body (fit)"].get_ydata(), [3.0, 4.0])
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # image y points down
    assert len(ax.get_images()) == 1
    assert "[px]" in ax.get_xlabel() and "frame 0" in ax.get_title()


def test_model_trajectory_shows_rms_error_text():
    kin, _ = circle_trial()
    sim = pd.DataFrame({"time_s": kin["time_s"], "x_m": kin["mid_x_m"] + 0.01, "y_m": kin["mid_y_m"],
                        "heading_rad": kin["heading_rad"]})
    ax = plotting.plot_model_trajectory(kin, sim, rms_error_m=0.024, rms_error_pct=3.5).axes[0]
    lines = _lines_by_label(ax)
    np.testing.assert_array_equal(lines["Model"].get_xdata(), sim["x_m"].to_numpy())
    np.testing.assert_array_equal(lines["Measured (mid body)"].get_ydata(), kin["mid_y_m"].to_numpy())
    title = ax.get_title()
    assert "RMS position error 0.024 m" in title and "3.5 %" in title


def test_model_heading_in_degrees():
    kin, _ = circle_trial()
    sim = pd.DataFrame({"time_s": kin["time_s"], "x_m": kin["mid_x_m"], "y_m": kin["mid_y_m"],
                        "heading_rad": np.zeros(len(kin))})
    ax = plotting.plot_model_heading(kin, sim, heading_rms_deg=4.2).axes[0]
    np.testing.assert_array_equal(_lines_by_label(ax)["Model"].get_ydata(), np.zeros(len(kin)))
    assert "RMS heading error 4.2 deg" in ax.get_title()


def test_closed_loop_heading_against_reference():
    t = np.linspace(0, 10, 50)
    ax = plotting.plot_heading_reference(t, np.full(50, np.pi / 4), reference_rad=np.pi / 2).axes[0]
    lines = _lines_by_label(ax)
    np.testing.assert_allclose(lines["Reference"].get_ydata(), 90.0)
    np.testing.assert_allclose(lines["Measured"].get_ydata(), 45.0)


def test_trial_trajectories_start_at_origin():
    kin, _ = circle_trial()
    other = kin.assign(mid_x_m=kin["mid_x_m"] + 5.0)
    ax = plotting.plot_trial_trajectories([("a", kin), ("b", other), ("no kinematics", None)]).axes[0]
    lines = _lines_by_label(ax)
    assert {"a", "b"} <= set(lines) and "no kinematics" not in lines
    np.testing.assert_allclose(lines["a"].get_xdata(), kin["mid_x_m"] - R_M, atol=1e-12)
    np.testing.assert_allclose(lines["b"].get_xdata(), lines["a"].get_xdata(), atol=1e-12)


def test_trial_headings_from_start_in_degrees():
    kin, _ = circle_trial()
    ax = plotting.plot_trial_headings([("a", kin), ("none", None)]).axes[0]
    lines = _lines_by_label(ax)
    assert set(lines) == {"a"}
    np.testing.assert_allclose(lines["a"].get_ydata(), np.degrees(U_M_PER_S / R_M * kin["time_s"]), atol=1e-9)
    assert "[deg]" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
