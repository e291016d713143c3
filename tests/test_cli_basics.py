"""`fishtrack info` and `fishtrack edges` as a user runs them: real processes, real files.

Exit codes: 0 ok, 1 bad data, 2 bad usage; errors are one stderr line without a
traceback unless ``--debug``.
"""
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from fishtrack.video.reader import write_video

H, W = 48, 80


def run(*args):
    return subprocess.run([sys.executable, "-m", "fishtrack", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def step_frame(col):
    """Dark (40) left of column `col`, bright (210) from it on: the LoG edge is column `col`."""
    f = np.full((H, W, 3), 40, np.uint8)
    f[:, col:] = 210
    return f


STEP_COLUMNS = [20, 25, 30, 35, 40]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    good = write_video(d / "steps.avi", (step_frame(c) for c in STEP_COLUMNS), fps=20, codec="ffv1")
    mjpg = write_video(d / "long.avi", (step_frame(10 + k % 50) for k in range(60)), fps=10, codec="mjpg")
    data = mjpg.read_bytes()
    (d / "cut.avi").write_bytes(data[: len(data) // 2])
    (d / "headers_only.avi").write_bytes(data[: data.find(b"movi") + 4])
    (d / "text.avi").write_text("not a video\n" * 40)
    (d / "zero.avi").write_bytes(b"")
    (d / "nodir").mkdir()
    return {"good": good, "mjpg": mjpg, "cut": d / "cut.avi", "headers": d / "headers_only.avi",
            "text": d / "text.avi", "zero": d / "zero.avi", "nodir": d / "nodir", "missing": d / "missing.avi",
            "dir": d}


def assert_one_line_error(proc, code, *fragments):
    assert proc.returncode == code, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error:" in ln]
    assert len(errors) == 1, proc.stderr
    assert all(ln.startswith("fishtrack") for ln in lines), proc.stderr
    assert "Traceback" not in proc.stderr
    for fragment in fragments:
        assert fragment in errors[0], errors[0]


# -- info ------------------------------------------------------------------------------------
def test_info_json(files):
    proc = run("info", files["good"], "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert (info["n_frames"], info["width"], info["height"], info["fps"]) == (5, W, H, 20.0)
    assert info["codec"].lower() == "ffv1" and info["kind"] == "video"
    assert info["duration_s"] == pytest.approx(0.25)


def test_info_fps_override_and_image_folder(files, tmp_path):
    folder = tmp_path / "NaN_run"  # 'NaN' in a path must survive the JSON output
    folder.mkdir()
    for k in range(3):
        cv2.imwrite(str(folder / f"im{k}.png"), step_frame(20))
    info = json.loads(run("info", folder, "--json").stdout)
    assert info["kind"] == "images" and info["n_frames"] == 3 and info["fps"] is None
    assert info["path"] == str(folder) and info["duration_s"] is None
    info = json.loads(run("info", folder, "--json", "--fps", "250").stdout)
    assert info["fps"] == 250 and info["duration_s"] == pytest.approx(3 / 250)
    proc = run("info", files["good"])
    assert proc.returncode == 0 and "n_frames: 5" in proc.stdout


def test_info_truncated_warns_and_counts_decoded_frames(files):
    proc = run("info", files["cut"], "--json")
    assert proc.returncode == 0, proc.stderr
    n = json.loads(proc.stdout)["n_frames"]
    assert 0 < n < 60
    assert f"fishtrack: warning: '{files['cut']}': decoding stopped at frame {n}, but the container reports 60" \
        in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("key,fragments", [
    ("missing", ["no such file", "missing.avi"]),
    ("nodir", ["is a directory with no image frames"]),
    ("text", ["text.avi' is not a video"]),
    ("zero", ["zero.avi' is empty (0 bytes)"]),
    ("headers", ["headers_only.avi' contains no decodable frames"]),
])
def test_info_bad_input_one_line_exit_1(files, key, fragments):
    assert_one_line_error(run("info", files[key]), 1, "fishtrack info: error:", *fragments)


def test_debug_shows_traceback(files):
    proc = run("--debug", "info", files["missing"])
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "VideoError" in proc.stderr


# -- edges ------------------------------------------------------------------------------------
def test_edges_png_marks_the_step_column(files, tmp_path):
    out = tmp_path / "e.png"
    proc = run("edges", files["good"], "--frame", 2, "--out", out)
    assert proc.returncode == 0, proc.stderr
    png = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    expected = np.zeros((H, W), np.uint8)
    expected[1:-1, STEP_COLUMNS[2]] = 255  # the first bright column; border rows never marked
    np.testing.assert_array_equal(png, expected)


def test_edges_threshold_above_the_jump_gives_no_edges(files, tmp_path):
    out = tmp_path / "none.png"
    proc = run("edges", files["good"], "--frame", 0, "--out", out, "--threshold", "10", "--sigma", "1.5")
    assert proc.returncode == 0, proc.stderr
    assert not cv2.imread(str(out), cv2.IMREAD_UNCHANGED).any()  # b is within [-1, 1] * sum|kernel| < 10


def test_edges_trajectory_map(files, tmp_path):
    out = tmp_path / "map.png"
    proc = run("edges", files["good"], "--trajectory-map", "--out", out, "--start", 1, "--step", 2)
    assert proc.returncode == 0, proc.stderr
    png = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    expected = np.zeros((H, W), np.uint8)
    for c in STEP_COLUMNS[1::2]:  # frames 1 and 3
        expected[1:-1, c] = 255
    np.testing.assert_array_equal(png, expected)


def test_field_option_halves_the_height(files, tmp_path):
    # a step whose column differs between the two fields: top rows at 20, bottom rows at 50
    frame = np.full((H, W, 3), 40, np.uint8)
    frame[0::2, 20:] = 210
    frame[1::2, 50:] = 210
    video = write_video(tmp_path / "inter.avi", [frame] * 3, fps=30, codec="ffv1")
    info = json.loads(run("info", video, "--json", "--field", "bottom").stdout)
    assert info["height"] == H // 2 and info["field"] == "bottom"
    for field, col in (("top", 20), ("bottom", 50)):
        out = tmp_path / f"{field}.png"
        proc = run("edges", video, "--frame", 1, "--field", field, "--out", out)
        assert proc.returncode == 0, proc.stderr
        png = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
        expected = np.zeros((H // 2, W), np.uint8)
        expected[1:-1, col] = 255
        np.testing.assert_array_equal(png, expected)


def test_edges_end_clamp_warns(files, tmp_path):
    proc = run("edges", files["good"], "--trajectory-map", "--out", tmp_path / "m.png", "--end", 99)
    assert proc.returncode == 0, proc.stderr
    assert "fishtrack: warning: the end frame 99 is past the last frame" in proc.stderr


@pytest.mark.parametrize("args,code,fragments", [
    (["--frame", 0, "--sigma", "-1"], 2, ["--sigma must be positive, but got -1.0"]),
    (["--frame", 0, "--sigma", "0"], 2, ["--sigma must be positive"]),
    (["--frame", 9], 2, ["--frame 9 is past the last frame", "it has 5 frames"]),
    (["--trajectory-map", "--start", 7], 2, ["--start 7 is past the last frame", "it has 5 frames"]),
    (["--trajectory-map", "--step", 0], 2, ["--step must be a whole number >= 1, but got 0"]),
    (["--threshold", "-3"], 2, ["--threshold"]),
])
def test_edges_bad_options(files, tmp_path, args, code, fragments):
    out = tmp_path / "bad.png"
    assert_one_line_error(run("edges", files["good"], "--out", out, *args), code, *fragments)
    assert not out.exists()


@pytest.mark.parametrize("key,fragments", [  # the other bad files take the same path (see info)
    ("missing", ["no such file"]),
    ("headers", ["contains no decodable frames"]),
])
def test_edges_bad_input_one_line_exit_1(files, tmp_path, key, fragments):
    out = tmp_path / "bad.png"
    assert_one_line_error(run("edges", files[key], "--out", out), 1, "fishtrack edges: error:", *fragments)
    assert not out.exists()


def test_edges_on_truncated_file(files, tmp_path):
    # a frame before the cut works; one after it names where decoding stopped
    ok = run("edges", files["cut"], "--frame", 1, "--out", tmp_path / "ok.png")
    assert ok.returncode == 0, ok.stderr
    proc = run("edges", files["cut"], "--frame", 55, "--out", tmp_path / "late.png")
    assert_one_line_error(proc, 1, "could not read frame 55", "decoding stopped at frame", "truncated")
    assert not (tmp_path / "late.png").exists()
    tm = run("edges", files["cut"], "--trajectory-map", "--out", tmp_path / "tm.png")
    assert tm.returncode == 0 and "decoding stopped at frame" in tm.stderr
