"""Property-based tests (Hypothesis) of the points readers and the kinematics.

Readers: any valid points table survives a write / read round trip; rows in any order
read back sorted; any cell that is not a number, and any file of arbitrary bytes, ends
in a `PointsError` (never another exception); the same for the kinematics reader, and
kinematics tables survive the CSV files `analyze` writes.

Kinematics (pure functions, on closed-form swims): moving or turning the whole scene
changes no deflection, amplitude, frequency, speed, distance or radius, and turns the
heading by the same angle; mirroring it flips the signs of turn and deflection; short
NaN gaps are bridged to the gap-free answer, and any pattern of gaps ends in a result or
a `PointsError`.
"""
from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from fishtrack.errors import PointsError
from fishtrack.io.tables import read_points_csv, validate_points, write_points_csv
from fishtrack.schema import POINT_COLUMNS, POINT_COORD_COLUMNS

kinematics = pytest.importorskip("fishtrack.kinematics.analysis")

FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# == points readers =============================================================================
coord = st.one_of(st.floats(-1e4, 1e4, allow_nan=False), st.just(float("nan")))


@st.composite
def points_tables(draw, min_rows=1, max_rows=30):
    frames = draw(st.lists(st.integers(0, 10**6), min_size=min_rows, max_size=max_rows, unique=True))
    n = len(frames)
    data = {"frame": frames, "time_s": [f / 30.0 for f in frames]}
    for column in POINT_COORD_COLUMNS:
        data[column] = draw(st.lists(coord, min_size=n, max_size=n))
    data["width_px"] = draw(st.lists(st.one_of(st.floats(0, 500), st.just(float("nan"))), min_size=n, max_size=n))
    data["source"] = draw(st.lists(st.sampled_from(["auto", "manual"]), min_size=n, max_size=n))
    data["quality"] = draw(st.lists(st.floats(0, 1), min_size=n, max_size=n))
    return pd.DataFrame(data)


@FAST
@given(points_tables())
def test_points_round_trip_sorted(table):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "points.csv"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")                          # "not in order; sorted"
            write_points_csv(table, path)
            back = read_points_csv(path)
    expected = table.sort_values("frame").reset_index(drop=True)
    assert list(back.columns[:len(POINT_COLUMNS)]) == list(POINT_COLUMNS)
    assert list(back["frame"]) == list(expected["frame"])
    for column in (*POINT_COORD_COLUMNS, "width_px", "quality", "time_s"):
        np.testing.assert_allclose(back[column], expected[column], atol=1e-6, rtol=0, equal_nan=True)
    assert list(back["source"]) == list(expected["source"])


@FAST
@given(points_tables(min_rows=2), st.randoms(use_true_random=False))
def test_rows_in_any_order_read_back_sorted_with_a_warning(table, rnd):
    order = list(range(len(table)))
    rnd.shuffle(order)
    shuffled = table.iloc[order].reset_index(drop=True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = validate_points(shuffled, "t.csv")
    reference = validate_points(table.sort_values("frame"), "t.csv")
    pd.testing.assert_frame_equal(out, reference)
    unsorted = any(b < a for a, b in zip(shuffled["frame"], shuffled["frame"][1:]))
    assert unsorted == any("not in order" in str(w.message) for w in caught)


not_a_number = st.text(min_size=1, max_size=12).filter(
    lambda s: s.strip().lower() not in ("", "nan", "na", "null", "none") and not _is_number(s))


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


@FAST
@given(points_tables(min_rows=1, max_rows=8), st.sampled_from(POINT_COORD_COLUMNS), st.data())
def test_any_non_number_cell_is_a_points_error_naming_column_and_line(table, column, data):
    text = data.draw(not_a_number)
    raw = table.astype(str)
    row = data.draw(st.integers(0, len(raw) - 1))
    raw.loc[row, column] = text
    with pytest.raises(PointsError, match=rf"'t.csv' column '{column}' row {row + 2}: expected a number, but got "):
        validate_points(raw, "t.csv")


def _read_bytes(blob: bytes, name: str, reader):
    """`reader` on a file holding `blob`: the table, or None after checking that the
    error was a one-line `PointsError` naming the file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(blob)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return reader(path)
        except PointsError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
            return None


@FAST
@given(st.binary(max_size=400))
def test_arbitrary_bytes_are_a_points_error_or_a_valid_table(blob):
    table = _read_bytes(blob, "junk.csv", read_points_csv)
    if table is not None:
        assert table["frame"].is_monotonic_increasing and not table["frame"].duplicated().any()


# == kinematics on closed-form swims ================================================================
BODY_M = 0.254
FPS = 30.0


def swim(n_frames=90, *, speed=0.15, beat_hz=2.0, tail_amp_m=0.03, curvature_per_m=0.0):
    """A fish on a straight or circular path (heading 0 at the start) with a travelling tail beat.

    Returns a world DataFrame: frame, {head,mid,tail}_{x,y}_m. The mid point rides the path;
    head and tail sit on the body axis, the tail displaced sideways by
    ``tail_amp_m * sin(2 pi f t)``, the head by a tenth of it, a quarter cycle behind.
    """
    t = np.arange(n_frames) / FPS
    s = speed * t
    if curvature_per_m:
        r = 1 / curvature_per_m
        heading = s * curvature_per_m
        mx, my = r * np.sin(heading), r * (1 - np.cos(heading))
    else:
        heading = np.zeros_like(t)
        mx, my = s, np.zeros_like(t)
    ax, ay = np.cos(heading), np.sin(heading)      # body axis
    nx, ny = -ay, ax                               # to the fish's left
    lat_tail = tail_amp_m * np.sin(2 * np.pi * beat_hz * t)
    lat_head = 0.1 * tail_amp_m * np.sin(2 * np.pi * beat_hz * t - np.pi / 2)
    return pd.DataFrame({
        "frame": np.arange(n_frames),
        "head_x_m": mx + 0.25 * BODY_M * ax + lat_head * nx, "head_y_m": my + 0.25 * BODY_M * ay + lat_head * ny,
        "mid_x_m": mx, "mid_y_m": my,
        "tail_x_m": mx - 0.6 * BODY_M * ax + lat_tail * nx, "tail_y_m": my - 0.6 * BODY_M * ay + lat_tail * ny,
    })


def moved(world, angle_rad, dx_m, dy_m, mirror=False):
    out = world.copy()
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    for k in ("head", "mid", "tail"):
        x, y = world[f"{k}_x_m"].to_numpy(), world[f"{k}_y_m"].to_numpy()
        if mirror:
            y = -y
        out[f"{k}_x_m"] = c * x - s * y + dx_m
        out[f"{k}_y_m"] = s * x + c * y + dy_m
    return out


def analyse(world, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return kinematics.compute_kinematics(world, fps=FPS, body_length_m=BODY_M, **kwargs)


INVARIANT_KEYS = ("tail_beat_hz", "tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m",
                  "head_tail_phase_deg", "distance_m", "mean_speed_m_per_s", "turn_radius_m",
                  "mean_turn_rate_deg_per_s")
PER_FRAME = ("head_lateral_m", "mid_lateral_m", "tail_lateral_m", "speed_m_per_s", "curvature_per_m")

swims = st.fixed_dictionaries({
    "speed": st.floats(0.08, 0.3), "beat_hz": st.floats(1.5, 3.0), "tail_amp_m": st.floats(0.01, 0.04),
    "curvature_per_m": st.one_of(st.just(0.0), st.floats(0.5, 2.0)),
})


def _close(a, b, scale):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    np.testing.assert_allclose(a[ok], b[ok], rtol=1e-5, atol=1e-7 * scale)


@SLOW
@given(swims, st.floats(-math.pi, math.pi), st.floats(-5, 5), st.floats(-5, 5))
@example({"speed": 0.08, "beat_hz": 2.0, "tail_amp_m": 0.03, "curvature_per_m": 1.0}, 0.5, 1.0, -1.0)
def test_moving_and_turning_the_scene_changes_nothing_but_the_heading(params, angle, dx, dy):
    world = swim(**params)
    kin, summary = analyse(world)
    kin2, summary2 = analyse(moved(world, angle, dx, dy))
    assert summary2["smoothing_used"] == summary["smoothing_used"]
    for key in INVARIANT_KEYS:
        _close(summary2[key], summary[key], 1.0)
    for column in PER_FRAME:
        _close(kin2[column], kin[column], 1.0)
    turn = np.angle(np.exp(1j * (kin2["heading_rad"] - kin["heading_rad"] - angle)))
    np.testing.assert_allclose(turn[np.isfinite(turn)], 0, atol=1e-6)
    # and the truth of the swim is found: its beat frequency and direction of turning
    assert summary["tail_beat_hz"] == pytest.approx(params["beat_hz"], rel=0.03)
    travelled_bl = params["speed"] * (len(world) - 1) / FPS / BODY_M
    assume(abs(travelled_bl - 1.0) > 0.02)       # not on the threshold itself
    if travelled_bl < 1.0:      # path figures need a body length of travel: NaN, with the reason
        assert np.isnan(summary["mean_turn_rate_deg_per_s"])
        assert "travelled" in summary["ci95_missing"]["turn_radius_bl"]
    elif params["curvature_per_m"]:
        assert summary["mean_turn_rate_deg_per_s"] > 0


@SLOW
@given(swims)
def test_a_mirrored_scene_turns_and_deflects_the_other_way(params):
    world = swim(**params)
    kin, summary = analyse(world)
    kin_m, summary_m = analyse(moved(world, 0.0, 0.0, 0.0, mirror=True))
    for key in ("tail_beat_hz", "tail_amplitude_m", "distance_m", "mean_speed_m_per_s", "head_amplitude_m"):
        _close(summary_m[key], summary[key], 1.0)
    _close(summary_m["mean_turn_rate_deg_per_s"], -summary["mean_turn_rate_deg_per_s"], 1.0)
    _close(summary_m["tail_h1_m"], summary["tail_h2_m"], 1.0)                # right and left swap
    for column in ("head_lateral_m", "tail_lateral_m", "curvature_per_m"):
        _close(kin_m[column], -kin[column], 1.0)


@SLOW
@given(swims, st.lists(st.tuples(st.integers(5, 80), st.integers(1, 3)), min_size=1, max_size=3))
def test_short_nan_gaps_are_bridged_to_nearly_the_gap_free_answer(params, gaps):
    world = swim(**params)
    holed = world.copy()
    hidden = set()
    for start, length in gaps:
        rows = list(range(start, min(start + length, len(world) - 2)))
        keypoint = ("head", "mid", "tail")[start % 3]
        holed.loc[rows, [f"{keypoint}_x_m", f"{keypoint}_y_m"]] = np.nan
        hidden.update(rows)
    assume(hidden)
    kin, summary = analyse(world)
    kin_h, summary_h = analyse(holed)
    assert summary_h["n_frames"] == summary["n_frames"] and summary_h["n_frames_bridged"] >= 1
    assert summary_h["tail_beat_hz"] == pytest.approx(summary["tail_beat_hz"], rel=0.02)
    assert summary_h["distance_m"] == pytest.approx(summary["distance_m"], rel=0.02)
    assert summary_h["tail_amplitude_m"] == pytest.approx(summary["tail_amplitude_m"], rel=0.1)


@SLOW
@given(st.lists(st.booleans(), min_size=40, max_size=40), st.sampled_from(["head", "mid", "tail"]))
def test_any_gap_pattern_ends_in_a_result_or_a_points_error(missing, keypoint):
    world = swim(n_frames=40)
    holed = world.copy()
    rows = [i for i, m in enumerate(missing) if m]
    holed.loc[rows, [f"{keypoint}_x_m", f"{keypoint}_y_m"]] = np.nan
    try:
        kin, summary = analyse(holed)
    except PointsError as exc:
        assert "\n" not in str(exc)
        return
    assert len(kin) == 40 and list(kin["frame"]) == list(range(40))
    assert summary["n_frames"] == 40
    assert np.isfinite(summary["distance_m"]) and summary["distance_m"] >= 0


# == the kinematics reader ===========================================================================
@FAST
@given(st.binary(max_size=400))
def test_arbitrary_bytes_as_kinematics_are_a_points_error_or_a_table(blob):
    from fishtrack.io.trials import read_kinematics_csv

    table = _read_bytes(blob, "kinematics.csv", read_kinematics_csv)
    if table is not None:
        assert "time_s" in table.columns


@SLOW
@given(swims)
def test_kinematics_round_trip_through_the_csv_files_analyze_writes(params):
    from fishtrack.io.tables import write_csv
    from fishtrack.io.trials import read_kinematics_csv

    kin, _ = analyse(swim(**params))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "kinematics.csv"
        write_csv(kin, path, float_format="%.9g")                   # as run_analyze writes it
        back = read_kinematics_csv(path)
    assert list(back.columns) == list(kin.columns)
    for column in kin.columns:
        if pd.api.types.is_numeric_dtype(kin[column]) and not pd.api.types.is_bool_dtype(kin[column]):
            np.testing.assert_allclose(back[column].astype(float), kin[column].astype(float), rtol=1e-8,
                                       atol=1e-12, equal_nan=True)
