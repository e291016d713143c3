"""Legacy mode against values derived by hand from the Appendix D listing.

The five-frame example (MATLAB image coordinates = fishtrack pixels + 1, fps 10):

- mid ``(5k + 3, 10k)``: on the line x = 0.5 y + 3, 0.1 s apart, so sqrt(5^2 + 10^2) =
  sqrt(125) px per frame;
- head ``(5k + 3 + e_k, 10k + 20)``, tail ``(5k + 3 + e_k, 10k - 30)`` with
  e = (+1, -1, 0, -1, +1), orthogonal to 1 and to y, so their x(y) fits are the lines
  x = 0.5 y - 7 and x = 0.5 y + 18 exactly, and the signed distance from the line is
  ``(a y + b - x) / sqrt(1 + a^2) = -e / sqrt(1.25)`` for head and mid;
- first-frame width 25.4 px, F_width_known 0.0508 m: scaleFactor = 500 px/m.
"""
import math

import numpy as np
import pandas as pd
import pytest

from fishtrack.errors import PointsError
from fishtrack.legacy.script import DATA_FILE_COLUMNS, calc_deriv, calc_dist, compute_legacy, format_legacy_data
from fishtrack.schema import LEGACY_KEYS

E = np.array([1.0, -1.0, 0.0, -1.0, 1.0])
K = np.arange(5)
SQRT125 = math.sqrt(125.0)


def example(width=25.4):
    mx, my = 5 * K + 3, 10 * K
    return pd.DataFrame({
        "frame": K, "time_s": K / 10,
        "head_x_px": mx + E - 1, "head_y_px": my + 20 - 1,
        "mid_x_px": mx - 1.0, "mid_y_px": my - 1.0,
        "tail_x_px": mx + E - 1, "tail_y_px": my - 30 - 1,
        "width_px": width, "source": "manual", "quality": np.nan,
    })


@pytest.fixture(scope="module")
def legacy():
    return compute_legacy(example(), fps=10.0)


def test_all_script_names_present(legacy):
    assert set(LEGACY_KEYS) <= set(legacy)


def test_scale_and_time(legacy):
    assert legacy["scaleFactor"] == pytest.approx(500.0)
    assert legacy["F_width"] == pytest.approx(25.4)
    assert np.allclose(legacy["timeArray"], [0, 0.1, 0.2, 0.3, 0.4])
    assert legacy["frameInitial"] == 1 and legacy["frameFinal"] == 5  # MATLAB's 1-based frames


def test_total_distance(legacy):
    assert legacy["totalDist"] == pytest.approx(4 * SQRT125 / 500)


def test_line_fits_and_distances(legacy):
    assert legacy["p_M"] == pytest.approx([0.5, 3.0])
    assert legacy["p_H"] == pytest.approx([0.5, -7.0])
    assert legacy["p_T"] == pytest.approx([0.5, 18.0])
    d = 1 / math.sqrt(1.25) / 500
    assert np.allclose(legacy["medDist"], 0, atol=1e-12)
    assert np.allclose(legacy["headDist"], -E * d, atol=1e-12)
    # the tail's sticky sign: +1 until the first sample with x_c > x_t (sample 1), then -1
    # for good, so sample 4 (e = +1, same side as sample 0) reads -d, not +d
    assert np.allclose(legacy["tailDist"], [d, -d, 0, -d, -d], atol=1e-12)


def test_length_velocity_acceleration_one_sample_early(legacy):
    v = 10 * SQRT125  # px/s along the straight mid path
    length = np.asarray(legacy["lengthValsM"])
    assert length.shape == (2, 4)
    assert np.allclose(length[0], v * np.array([0.1, 0.2, 0.3, 0.4]), rtol=1e-9)
    assert np.allclose(length[1], [0.0, 0.1, 0.2, 0.3])  # distance to t(i+1) stamped t(i)
    vel = np.asarray(legacy["velValsM"])
    assert vel.shape == (2, 3)
    assert np.allclose(vel[0], v, rtol=1e-9) and np.allclose(vel[1], [0.0, 0.1, 0.2])
    acc = np.asarray(legacy["accelValsM"])
    assert acc.shape == (2, 2) and np.allclose(acc[0], 0, atol=1e-6)
    assert legacy["velValsM_m_per_s"] == pytest.approx([v / 500] * 3)


def test_wrong_curvature_of_a_straight_line(legacy):
    # x' = 50, y' = 100 px/s, x'' = y'' = 0: the printed numerator x'y' - y'x'' is 5000, so
    # the script reports a curvature for a straight line (the corrected one is 0)
    expected = 50 * 100 / (50 ** 2 + 100 ** 2) ** 1.5
    assert np.allclose(legacy["curvature"], expected, rtol=1e-6)
    # y(x) parabola through collinear points: a_turn = 0, turnRad infinite
    assert abs(legacy["p_turn"][0]) < 1e-12


def test_phi_is_atan2_dx_dy(legacy):
    phi = np.asarray(legacy["phi_vals"])
    assert np.allclose(phi[0], np.arctan2(E, 20.0))
    omega = np.asarray(legacy["omega_vals"])
    assert np.allclose(omega[0], np.diff(np.arctan2(E, 20.0)) / 0.1)
    assert np.allclose(omega[1], [0, 0.1, 0.2, 0.3])


def test_turn_rad_vertex_of_parabola():
    # mid on y = 0.01 x^2 (MATLAB coordinates): a_turn = 0.01, so
    # turnRad = 1 / (2 a_turn) / scaleFactor / 0.254 = 50 / 500 / 0.254 body lengths
    df = example()
    x = 10.0 * K
    df["mid_x_px"] = x - 1
    df["mid_y_px"] = 0.01 * x ** 2 - 1
    legacy = compute_legacy(df, fps=10.0)
    assert legacy["p_turn"][0] == pytest.approx(0.01)
    assert legacy["turnRad"] == pytest.approx(50 / 500 / 0.254)


def test_data_file_has_eight_columns(legacy):
    text = format_legacy_data(legacy)
    rows = [line.split() for line in text.splitlines()]
    assert len(rows) == 5 and all(len(r) == 8 == len(DATA_FILE_COLUMNS) for r in rows)
    first = [float(v) for v in rows[0]]
    assert first == pytest.approx([0.0, 3.0, 0.0, 4.0, 20.0, 4.0, -30.0, 500.0])
    assert all(float(r[7]) == 500.0 for r in rows)  # the 2007 file shifted this into the next row


def test_helpers():
    assert calc_dist([0, 3, 3], [0, 4, 10]) == pytest.approx(11.0)
    d = calc_deriv(np.array([[0.0, 2.0, 6.0], [1.0, 1.5, 2.5]]))
    assert np.allclose(d, [[4.0, 4.0], [1.0, 1.5]])


def test_given_scale_and_missing_rows():
    df = example(width=np.nan)
    with pytest.raises(PointsError, match="legacy scaleFactor needs width_px in the first frame"):
        compute_legacy(df, fps=10.0)
    legacy = compute_legacy(df, fps=10.0, scale_px_per_m=250.0)
    assert legacy["scaleFactor"] == 250.0 and legacy["totalDist"] == pytest.approx(4 * SQRT125 / 250)
    df = pd.concat([example(), example().assign(frame=K + 5, head_x_px=np.nan)], ignore_index=True)
    assert len(compute_legacy(df, fps=10.0)["timeArray"]) == 5  # rows with a missing point dropped


def test_too_few_rows():
    with pytest.raises(PointsError, match="needs at least 5 frames with head, mid and tail.*but got 4"):
        compute_legacy(example().iloc[:4], fps=10.0)
