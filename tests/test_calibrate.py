"""Calibration: scale from body width / length / a given scale / a reference segment,
non-square pixels and single fields, against geometry written down in the test."""
import math

import numpy as np
import pandas as pd
import pytest

from fishtrack.config import CalibrationConfig
from fishtrack.errors import PointsError, UsageError
from fishtrack.kinematics.calibration import compute_calibration, points_to_world


def points(n=20, *, width_px=25.4, head=(100.0, 50.0), mid=(70.0, 50.0), tail=(0.0, 50.0), quality=1.0):
    return pd.DataFrame({
        "frame": np.arange(n), "time_s": np.arange(n) / 30.0,
        "head_x_px": head[0], "head_y_px": head[1], "mid_x_px": mid[0], "mid_y_px": mid[1],
        "tail_x_px": tail[0], "tail_y_px": tail[1],
        "width_px": width_px, "source": "auto", "quality": quality,
    })


def test_body_width_is_the_median_not_the_first_frame():
    df = points(21)
    df["width_px"] = 25.4 + 0.1 * np.sin(np.arange(21))
    df.loc[0, "width_px"] = 60.0  # a bad first click: the 2007 script would take this
    cal = compute_calibration(df, CalibrationConfig(body_width_m=0.0508))
    assert cal.method == "body-width"
    assert cal.px_per_m == pytest.approx(np.median(df["width_px"]) / 0.0508)
    assert cal.first_frame_px_per_m == pytest.approx(60.0 / 0.0508)
    assert cal.n_frames_used == 21
    q25, q75 = np.percentile(df["width_px"] / 0.0508, [25, 75])
    assert cal.px_per_m_spread == pytest.approx((q75 - q25) / cal.px_per_m)


def test_low_quality_and_missing_widths_are_ignored():
    df = points(10)
    df.loc[:3, "width_px"] = 100.0
    df.loc[:3, "quality"] = 0.2
    df.loc[4, "width_px"] = np.nan
    df.loc[5, "width_px"] = 0.0
    cal = compute_calibration(df)
    assert cal.n_frames_used == 4
    assert cal.px_per_m == pytest.approx(25.4 / 0.0508)


def test_all_frames_count_when_none_reaches_the_quality_line(caplog):
    """Hard footage may have every frame doubtful (quality is calibrated): the width
    median is then taken over all frames, with a warning, not refused."""
    df = points(6, quality=0.2)
    df.loc[5, "width_px"] = 100.0
    with caplog.at_level("WARNING"):
        cal = compute_calibration(df)
    assert cal.n_frames_used == 6
    assert cal.px_per_m == pytest.approx(25.4 / 0.0508)
    assert "no frame has quality >= 0.5" in caplog.text


def test_body_length_from_head_mid_tail_polyline():
    # bent body: head-mid 30 px, mid-tail 50 px (a 3-4-5 triangle), so 80 px long
    df = points(5, head=(100, 50), mid=(70, 50), tail=(30, 80))
    cal = compute_calibration(df, CalibrationConfig(method="body-length", body_length_m=0.2))
    assert cal.px_per_m == pytest.approx(80 / 0.2)
    assert cal.reference_px == pytest.approx(80)


def test_given_scale_and_reference_segment():
    cal = compute_calibration(points(3), CalibrationConfig(method="scale", scale_px_per_m=812.5))
    assert cal.px_per_m == 812.5 and cal.px_per_m_spread == 0
    cal = compute_calibration(points(3), CalibrationConfig(method="ref-segment", ref_segment_px=(10, 10, 40, 50),
                                                           ref_length_m=0.1))
    assert cal.px_per_m == pytest.approx(50 / 0.1)


def test_world_coordinates_y_up():
    df = points(2, head=(100, 50), mid=(70, 50), tail=(0, 150))
    w = points_to_world(df, compute_calibration(df, CalibrationConfig(method="scale", scale_px_per_m=100)))
    assert w["head_x_m"].iloc[0] == pytest.approx(1.0)
    assert w["head_y_m"].iloc[0] == pytest.approx(-0.5)
    assert w["tail_y_m"].iloc[0] == pytest.approx(-1.5)  # lower in the image is lower in the world
    assert w["width_m"].iloc[0] == pytest.approx(0.254)


@pytest.mark.parametrize("axis_deg", [0.0, 90.0, 30.0])
def test_non_square_pixels(axis_deg):
    # world geometry: a fish 0.25 m long, 0.05 m wide, axis at axis_deg; camera 1000 pixel
    # heights per metre with pixels 10/11 as wide as high (NTSC DV)
    aspect, ppm, width_m = 10 / 11, 1000.0, 0.05
    a = math.radians(axis_deg)
    ux, uy = math.cos(a), math.sin(a)
    world = {"head": (0.3 + 0.125 * ux, 0.2 + 0.125 * uy), "mid": (0.3, 0.2),
             "tail": (0.3 - 0.125 * ux, 0.2 - 0.125 * uy)}
    px = {k: (x * ppm / aspect, -y * ppm) for k, (x, y) in world.items()}
    # the width segment (perpendicular to the axis in the world) as the image shows it
    wx, wy = -uy * width_m * ppm / aspect, ux * width_m * ppm
    df = points(3, head=px["head"], mid=px["mid"], tail=px["tail"], width_px=math.hypot(wx, wy))
    cal = compute_calibration(df, CalibrationConfig(body_width_m=width_m, pixel_aspect=aspect))
    assert cal.px_per_m == pytest.approx(ppm, rel=1e-9)
    w = points_to_world(df, cal)
    for k, (x, y) in world.items():
        assert (w[f"{k}_x_m"].iloc[0], w[f"{k}_y_m"].iloc[0]) == pytest.approx((x, y), rel=1e-9)


def test_single_field_doubles_rows():
    # a field holds every other row: y in field rows is half the frame's
    df = points(3, head=(100, 25), mid=(70, 25), tail=(0, 25), width_px=20)  # axis along x: width is vertical
    cal = compute_calibration(df, CalibrationConfig(body_width_m=0.04, field="top"))
    assert cal.row_scale == 2.0
    assert cal.px_per_m == pytest.approx(40 / 0.04)
    w = points_to_world(df, cal)
    assert w["mid_y_m"].iloc[0] == pytest.approx(-50 / cal.px_per_m)  # field row 25 = frame row 50
    bottom = compute_calibration(df, CalibrationConfig(body_width_m=0.04, field="bottom"))
    assert points_to_world(df, bottom)["mid_y_m"].iloc[0] == pytest.approx(-51 / bottom.px_per_m)  # row 51


def test_no_width_says_what_to_do():
    df = points(5)
    df["width_px"] = np.nan
    with pytest.raises(PointsError, match=r"cannot calibrate by body-width from 'trial.csv'.*"
                                          r"give a known scale \(scale_px_per_m\)"):
        compute_calibration(df, source="trial.csv")


@pytest.mark.parametrize("config,match", [
    (CalibrationConfig(method="magic"), "invalid calibration method 'magic'"),
    (CalibrationConfig(method="scale"), "needs scale_px_per_m$"),
    (CalibrationConfig(method="scale", scale_px_per_m=-3.0), "^scale_px_per_m must be a positive number"),
    (CalibrationConfig(method="ref-segment", ref_segment_px=(1, 1, 1, 1), ref_length_m=0.1), "zero length"),
    (CalibrationConfig(method="ref-segment", ref_length_m=0.1), "needs ref_segment_px"),
    (CalibrationConfig(body_width_m=0.0), "^body_width_m must be a positive number, but got 0.0"),
    (CalibrationConfig(pixel_aspect=0.0), "^pixel_aspect must be a positive number"),
    (CalibrationConfig(field="left"), "invalid field 'left'"),
])
def test_bad_options(config, match):
    with pytest.raises(UsageError, match=match):
        compute_calibration(points(3), config)
