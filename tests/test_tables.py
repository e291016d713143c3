"""Atomic writes and the points reader's schema checks (fishtrack.io.tables)."""
import os
import stat

import numpy as np
import pandas as pd
import pytest

from fishtrack.errors import OutputError, PointsError
from fishtrack.io import tables
from fishtrack.schema import POINT_COLUMNS


def _points(n=4):
    frame = np.arange(n) * 4
    return pd.DataFrame({
        "frame": frame, "time_s": frame / 30.0,
        "head_x_px": 10.0 + frame, "head_y_px": 5.0, "mid_x_px": 0.0 + frame, "mid_y_px": 5.0,
        "tail_x_px": -10.0 + frame, "tail_y_px": 5.0, "width_px": 8.0, "source": "manual", "quality": 1.0,
    })


def test_atomic_write_gives_the_mode_a_plain_open_would(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic = tables.write_text("x", tmp_path / "atomic.txt")
    assert stat.S_IMODE(os.stat(atomic).st_mode) == stat.S_IMODE(os.stat(plain).st_mode)


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "summary.json"
    tables.write_json({"a": 1}, target)

    class Boom(Exception):
        pass

    with pytest.raises(Boom):
        with tables.atomic_write(target) as f:
            f.write('{"a": 2, "half')
            raise Boom
    assert tables.read_json(target) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_write_json_turns_nan_and_inf_into_null(tmp_path):
    path = tables.write_json({"x": float("nan"), "y": np.float64(np.inf), "z": np.int64(3)}, tmp_path / "a.json")
    assert tables.read_json(path) == {"x": None, "y": None, "z": 3}


def test_unwritable_target_names_the_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="cannot write .*file.*points.csv"):
        tables.write_text("x", blocker / "points.csv")


def test_points_round_trip_keeps_values_and_column_order(tmp_path):
    points = _points()
    path = tables.write_points_csv(points, tmp_path / "points.csv")
    back = tables.read_points_csv(path)
    assert list(back.columns) == list(POINT_COLUMNS)
    np.testing.assert_allclose(back["head_x_px"], points["head_x_px"])
    assert back["frame"].tolist() == [0, 4, 8, 12]


def test_missing_column_is_named(tmp_path):
    path = tmp_path / "p.csv"
    _points().drop(columns=["tail_y_px"]).to_csv(path, index=False)
    with pytest.raises(PointsError, match=r"p.csv' lacks column\(s\) \['tail_y_px'\]"):
        tables.read_points_csv(path)


def test_non_numeric_value_names_column_and_row(tmp_path):
    path = tmp_path / "p.csv"
    df = _points().astype({"mid_x_px": object})
    df.loc[2, "mid_x_px"] = "abc"
    df.to_csv(path, index=False)
    with pytest.raises(PointsError, match=r"column 'mid_x_px' row 4: expected a number, but got 'abc'"):
        tables.read_points_csv(path)


def test_duplicate_frames_are_refused(tmp_path):
    path = tmp_path / "p.csv"
    df = _points()
    df.loc[3, "frame"] = 8
    df.to_csv(path, index=False)
    with pytest.raises(PointsError, match="duplicate frame 8"):
        tables.read_points_csv(path)


def test_unsorted_frames_are_sorted_with_a_warning(tmp_path):
    path = tmp_path / "p.csv"
    _points().iloc[::-1].to_csv(path, index=False)
    with pytest.warns(UserWarning, match="not in order"):
        back = tables.read_points_csv(path)
    assert back["frame"].tolist() == [0, 4, 8, 12]


def test_inf_becomes_nan_with_a_warning(tmp_path):
    path = tmp_path / "p.csv"
    df = _points()
    df.loc[1, "head_x_px"] = np.inf
    df.to_csv(path, index=False)
    with pytest.warns(UserWarning, match="head_x_px.*1 infinite"):
        back = tables.read_points_csv(path)
    assert np.isnan(back.loc[1, "head_x_px"]) and back.loc[0, "head_x_px"] == 10.0


def test_empty_file_and_directory_are_clear_errors(tmp_path):
    empty = tmp_path / "e.csv"
    empty.write_text("")
    with pytest.raises(PointsError, match="is empty"):
        tables.read_points_csv(empty)
    with pytest.raises(PointsError, match="is a directory"):
        tables.read_points_csv(tmp_path)


def test_synth_trajectory_file_errors_name_the_file(tmp_path):
    import subprocess
    import sys

    missing = tmp_path / "nope.csv"
    r = subprocess.run([sys.executable, "-m", "fishtrack", "synth", str(tmp_path / "v.avi"), "--preset", "from-model",
                        "--set", f"trajectory={missing}"], capture_output=True, text=True)
    assert r.returncode == 1
    assert r.stderr.strip() == f"fishtrack synth: error: no such file: '{missing}'"
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,x_m\n0,0\n")
    r = subprocess.run([sys.executable, "-m", "fishtrack", "synth", str(tmp_path / "v.avi"), "--preset", "from-model",
                        "--set", f"trajectory={bad}"], capture_output=True, text=True)
    assert r.returncode == 2 and "lacks column(s) ['y_m', 'heading_rad']" in r.stderr
    assert not (tmp_path / "v.avi").exists()
