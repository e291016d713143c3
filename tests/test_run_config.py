"""``--config RUN.toml``: every option of every stage from a file, validated, and recorded
in the same layout so that a run repeats from its own summary.json / track.json."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishtrack.config import (
    RUN_SECTIONS,
    CalibrationConfig,
    SelectionConfig,
    TrackConfig,
    read_run_config,
    run_config_to_dict,
    to_toml,
)
from fishtrack.errors import ConfigError

SAMPLES = Path(__file__).resolve().parents[1] / "sample_videos"
TRUTH_POINTS = SAMPLES / "straight.truth.csv"  # points.csv columns, 30 frames/s


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fishtrack", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def _analyze_points(out, *extra):
    return _cli("analyze", "--points", TRUTH_POINTS, "--fps", 30, "--no-report", "--out", out, "-q", *extra)


def test_a_run_repeats_from_its_own_summary(tmp_path):
    first = _analyze_points(tmp_path / "a", "--smoothing", "butter", "--step", 2, "--body-width-m", 0.06,
                            "--bias", 0.2)
    assert first.returncode == 0, first.stderr
    again = _cli("analyze", "--points", TRUTH_POINTS, "--out", tmp_path / "b", "-q",
                 "--config", tmp_path / "a" / "summary.json")
    assert again.returncode == 0, again.stderr
    for name in ("points.csv", "kinematics.csv", "legacy.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    config_a = json.loads((tmp_path / "a" / "summary.json").read_text())["config"]
    config_b = json.loads((tmp_path / "b" / "summary.json").read_text())["config"]
    assert config_a == config_b
    assert set(config_a) == set(RUN_SECTIONS)
    assert config_a["selection"]["step"] == 2 and config_a["kinematics"]["smoothing"] == "butter"
    assert config_a["calibration"]["body_width_m"] == 0.06 and config_a["model"]["bias"] == 0.2


def test_file_values_apply_and_flags_given_override_them(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text("[selection]\nstep = 2\nfps = 30\n[kinematics]\nsmoothing = 'spline'\n"
                   "[calibration]\nbody_width_m = 0.07\n[report]\nmake_report = false\n")
    proc = _cli("analyze", "--points", TRUTH_POINTS, "--out", tmp_path / "o", "-q", "--config", run, "--step", 3)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["config"]["selection"]["step"] == 3  # the flag
    assert summary["config"]["kinematics"]["smoothing"] == "spline"  # the file
    assert summary["config"]["calibration"]["body_width_m"] == 0.07
    assert not (tmp_path / "o" / "report.html").exists()
    frames = [int(line.split(",")[0]) for line in (tmp_path / "o" / "points.csv").read_text().splitlines()[1:]]
    assert frames[:3] == [0, 3, 6]


def test_track_reads_the_track_section_and_records_it(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text("[selection]\nend = 9\n[track]\nflip_cost = 12.5\nmid_window_frames = 5\n")
    proc = _cli("track", SAMPLES / "straight.avi", "--out", tmp_path / "t", "-q", "--config", run)
    assert proc.returncode == 0, proc.stderr
    info = json.loads((tmp_path / "t" / "track.json").read_text())
    assert info["config"]["track"]["flip_cost"] == 12.5 and info["config"]["track"]["mid_window_frames"] == 5
    assert info["config"]["selection"]["end"] == 9
    assert len((tmp_path / "t" / "points.csv").read_text().splitlines()) == 1 + 10
    # and track.json repeats the run
    again = _cli("track", SAMPLES / "straight.avi", "--out", tmp_path / "u", "-q", "--config",
                 tmp_path / "t" / "track.json")
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "t" / "points.csv").read_bytes() == (tmp_path / "u" / "points.csv").read_bytes()


@pytest.mark.parametrize("text, message", [
    ("[track]\nflip_costt = 3\n", "unknown key track.flip_costt; expected one of track.background,"),
    ("[trak]\nflip_cost = 3\n", "unknown section [trak]; expected some of [selection],"),
    ("[selection]\nstep = 'two'\n", "selection.step expected int, but got 'two'"),
    ("[selection]\nend = 2.5\n", "selection.end expected int (or left out), but got 2.5"),
    ("[kinematics]\nsmoothing = 3\n", "kinematics.smoothing expected str, but got 3"),
    ("[calibration]\nbody_width_m = -0.05\n", "calibration.body_width_m must be positive, but got -0.05"),
    ("selection = 3\n", "selection must be a table ([selection]), but got 3"),
    ("[selection\n", "is not valid TOML"),
])
def test_a_bad_run_file_is_one_line_naming_the_key_and_nothing_is_written(tmp_path, text, message):
    run = tmp_path / "run.toml"
    run.write_text(text)
    proc = _analyze_points(tmp_path / "o", "--config", run)
    assert proc.returncode == 1, proc.stderr  # the file's data (ConfigError); a bad flag is 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and str(run) in lines[0], proc.stderr
    assert not (tmp_path / "o").exists()


def test_a_flag_is_named_as_a_flag_and_a_missing_run_file_as_the_file(tmp_path):
    proc = _analyze_points(tmp_path / "o", "--body-width-m", -1)
    assert proc.returncode == 2 and proc.stderr.strip().endswith("--body-width-m must be positive, but got -1.0")
    proc = _analyze_points(tmp_path / "o", "--config", tmp_path / "nope.toml")
    assert proc.returncode == 1 and f"no such file: '{tmp_path / 'nope.toml'}'" in proc.stderr
    summary_without_config = tmp_path / "s.json"
    summary_without_config.write_text('{"fps": 30}')
    proc = _analyze_points(tmp_path / "o", "--config", summary_without_config)
    assert proc.returncode == 1 and "records no options ('config')" in proc.stderr
    assert not (tmp_path / "o").exists()


finite = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(start=st.integers(0, 10**6), length=st.one_of(st.none(), st.integers(0, 10**6)),
       step=st.integers(1, 100), fps=st.one_of(st.none(), finite), width=finite, flip=finite,
       register=st.booleans(), method=st.sampled_from(["body-width", "body-length", "scale"]))
def test_options_written_as_toml_read_back_the_same(tmp_path_factory, start, length, step, fps, width, flip,
                                                     register, method):
    sections = {"selection": SelectionConfig(start=start, end=None if length is None else start + length,
                                             step=step, fps=fps),
                "calibration": CalibrationConfig(body_width_m=width, method=method, ref_segment_px=(1, 2, 3.5, 4)),
                "track": TrackConfig(flip_cost=flip, register=register)}
    path = tmp_path_factory.mktemp("toml") / "run.toml"
    path.write_text(to_toml(run_config_to_dict(sections)))
    assert read_run_config(path) == {**sections, "calibration": CalibrationConfig(
        body_width_m=width, method=method, ref_segment_px=(1.0, 2.0, 3.5, 4.0))}


def test_read_run_config_names_the_file(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text("[track]\nregister = 1\n")
    with pytest.raises(ConfigError, match=r"^'.*r\.toml': track\.register expected bool, but got 1$"):
        read_run_config(path)


def test_batch_takes_selection_and_calibration_from_the_file_and_refuses_the_rest(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text("[selection]\nstep = 3\nend = 60\n[calibration]\nbody_width_m = 0.05\n")
    proc = _cli("batch", SAMPLES / "straight.avi", "--out", tmp_path / "b", "--no-report", "-q", "--config", run)
    assert proc.returncode == 0, proc.stderr
    config = json.loads((tmp_path / "b" / "straight" / "summary.json").read_text())["config"]
    assert config["selection"]["step"] == 3 and config["selection"]["end"] == 60
    assert config["calibration"]["body_width_m"] == 0.05
    other = tmp_path / "other.toml"
    other.write_text("[track]\nflip_cost = 3.0\n")
    proc = _cli("batch", SAMPLES / "straight.avi", "--out", tmp_path / "c", "--config", other)
    assert proc.returncode == 2 and "not [track]" in proc.stderr and not (tmp_path / "c").exists()
