"""DLTdv xypts.csv and Tracker data exports: files built here in each tool's documented layout.

The pixel conventions are derived by hand (fishtrack: x right, y down, (0, 0) the centre
of the top-left pixel):

* DLTdv8: (1, 1) is the centre of the top-left pixel, y down -> px = value - 1;
* DLTdv5-7: (1, 1) is the centre of the bottom-left pixel, y up -> x px = X - 1,
  y px = height - Y;
* Tracker (default coordinate system): image position = pixels from the top-left
  corner, world = (x_image - width // 2, height // 2 - y_image) -> px = (x + width // 2
  - 0.5, height // 2 - y - 0.5).
"""
import numpy as np
import pandas as pd
import pytest
from test_interop import TRUTH, assert_same_points, bad, cli, truth_points

from fishtrack.io import digitizers, formats
from fishtrack.io.tables import read_points_csv, write_points_csv
from fishtrack.schema import POINT_COLUMNS, POINT_COORD_COLUMNS

WIDTH, HEIGHT = 640, 480


def fmt(value):
    return "NaN" if not np.isfinite(value) else f"{value:.12f}"  # DLTdv writes %.6f; more keeps ill-posed radii equal


def dltdv_csv(path, pts, *, names=("pt1", "pt2", "pt3"), n_cameras=1, axes=("X", "Y"), bottom_left=False,
              n_frames=None):
    """A DLTdv xypts.csv of `pts` (camera 1; camera c > 1 is shifted by 50 px * (c - 1)), one row per frame."""
    n_frames = n_frames or int(pts["frame"].max()) + 1
    header = [f"{p}_cam{c}_{a}" for p in names for c in range(1, n_cameras + 1) for a in axes]
    by_frame = pts.set_index("frame")
    lines = [",".join(header)]
    for f in range(n_frames):
        row = []
        for k in ("head", "mid", "tail"):
            for c in range(1, n_cameras + 1):
                x = by_frame.at[f, f"{k}_x_px"] if f in by_frame.index else np.nan
                y = by_frame.at[f, f"{k}_y_px"] if f in by_frame.index else np.nan
                x, y = x + 50 * (c - 1), y + 50 * (c - 1)
                row += [fmt(x + 1), fmt(HEIGHT - y if bottom_left else y + 1)]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")
    return path


def tracker_export(path, pts, *, names=("mass A", "mass B", "mass C"), delimiter="\t", with_frame=False,
                   shift=(0.0, 0.0)):
    """A Tracker File > Export > Data text file of three point masses, default coordinate system, full precision."""
    cols = ["x", "y", "frame"] if with_frame else ["x", "y"]
    lines = ["#multi:", delimiter + "".join(n + delimiter * len(cols) for n in names),
             "t" + delimiter + "".join(c + delimiter for _ in names for c in cols)]
    for _, r in pts.iterrows():
        cells = [f"{r['frame'] / 30.0:.6E}"]
        for k in ("head", "mid", "tail"):
            wx = r[f"{k}_x_px"] + 0.5 - WIDTH // 2 + shift[0]
            wy = HEIGHT // 2 - (r[f"{k}_y_px"] + 0.5) + shift[1]
            cells += ["" if not np.isfinite(wx) else f"{wx:.15E}", "" if not np.isfinite(wy) else f"{wy:.15E}"]
            if with_frame:
                cells.append(str(int(r["frame"])) if np.isfinite(wx) else "")
        lines.append(delimiter.join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def digitized(pts):
    """What a digitizer file holds of `pts`: frames with at least one point; no width, no quality."""
    keep = pts[list(POINT_COORD_COLUMNS)].notna().any(axis=1)
    return pts[keep].reset_index(drop=True)


# == DLTdv =========================================================================================
def test_dltdv8_hand_derived_point(tmp_path):
    path = tmp_path / "trial_xypts.csv"
    path.write_text("pt1_cam1_X,pt1_cam1_Y,pt2_cam1_X,pt2_cam1_Y,pt3_cam1_X,pt3_cam1_Y\n"
                    "NaN,NaN,NaN,NaN,NaN,NaN\n"
                    "10.000000,5.000000,1.000000,1.000000,NaN,NaN\n")
    assert formats.read_format(path) == "dltdv-csv"
    back, fmt_read = formats.read_points_file(path)
    assert fmt_read == "dltdv-csv"
    assert list(back["frame"]) == [1]  # the second row is frame 1; the first had no point
    assert (back["head_x_px"][0], back["head_y_px"][0]) == (9.0, 4.0)
    assert (back["mid_x_px"][0], back["mid_y_px"][0]) == (0.0, 0.0)  # (1, 1): the top-left pixel's centre
    assert np.isnan(back["tail_x_px"][0]) and back["source"][0] == "manual"
    old = formats.read_points_file(path, dltdv_origin="bottom-left", image_size_px=(200, 100))[0]
    assert (old["head_x_px"][0], old["head_y_px"][0]) == (9.0, 95.0)  # DLTdv5-7: y from the bottom
    assert (old["mid_x_px"][0], old["mid_y_px"][0]) == (0.0, 99.0)  # (1, 1): the bottom-left pixel's centre


@pytest.mark.parametrize("bottom_left", [False, True])
def test_dltdv_round_trip_from_truth(tmp_path, bottom_left):
    pts = truth_points(step=3)
    path = dltdv_csv(tmp_path / "fishxypts.csv", pts, bottom_left=bottom_left)
    size = (WIDTH, HEIGHT) if bottom_left else None
    back = digitizers.read_dltdv_csv(path, origin="bottom-left" if bottom_left else "top-left", image_size_px=size)
    assert_same_points(back, digitized(pts))
    assert back["quality"].isna().all()


def test_dltdv_named_points_cameras_and_bodyparts(tmp_path, capsys):
    pts = truth_points()
    path = dltdv_csv(tmp_path / "named.csv", pts, names=("snout", "fin", "mid"), n_cameras=2, axes=("U", "V"))
    assert formats.read_format(path) == "dltdv-csv"  # by its header (DLTdv8 8.4's named points)
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"], code=2)
    assert str(path) in err and "has 2 cameras [1, 2]; pick one with --camera N" in err
    err = bad(tmp_path, capsys, ["convert", path, "--camera", 3, "--out", tmp_path / "o.csv"], code=2)
    assert "--camera 3 is not in the file; it has the cameras [1, 2]" in err
    code, _, err = cli(["convert", path, "--camera", 2, "--bodyparts", "head=snout,mid=fin,tail=mid",
                        "--out", tmp_path / "o.csv", "-q"], capsys)
    assert code == 0, err
    back = read_points_csv(tmp_path / "o.csv")
    shifted = digitized(pts).assign(**{c: digitized(pts)[c] + 50 for c in POINT_COORD_COLUMNS})
    assert_same_points(back, shifted)
    # without a map: 'snout' is a head by name, 'mid' the mid, and the point left over the tail
    auto = digitizers.read_dltdv_csv(path, camera=1)
    assert np.allclose(auto["tail_x_px"], digitized(pts)["mid_x_px"], equal_nan=True)
    err = bad(tmp_path, capsys, ["convert", path, "--camera", 1, "--bodyparts", "tail=caudal",
                                 "--out", tmp_path / "o2.csv"])
    assert "the bodypart map's tail=caudal names no DLTdv point; the file has ['snout', 'fin', 'mid']" in err


def test_dltdv_bottom_left_needs_the_image_size(tmp_path, capsys):
    path = dltdv_csv(tmp_path / "old_xypts.csv", truth_points(), bottom_left=True)
    err = bad(tmp_path, capsys, ["convert", path, "--dltdv-origin", "bottom-left", "--out", tmp_path / "o.csv"],
              code=2)
    assert err == (f"fishtrack convert: error: '{path}': DLTdv5-7 points (origin bottom-left) are flipped with the "
                   f"image height; give --image-size WIDTHxHEIGHT or the video")
    err = bad(tmp_path, capsys, ["convert", path, "--dltdv-origin", "bottom-left", "--image-size", "640by480",
                                 "--out", tmp_path / "o.csv"], code=2)
    assert err == ("fishtrack convert: error: --image-size expected WIDTHxHEIGHT in pixels such as 640x480, but got "
                   "'640by480'")
    code, _, err = cli(["convert", path, "--dltdv-origin", "bottom-left", "--image-size", "640x480",
                        "--out", tmp_path / "o.csv", "-q"], capsys)
    assert code == 0, err
    assert_same_points(read_points_csv(tmp_path / "o.csv"), digitized(truth_points()))


def test_dltdv_malformed(tmp_path, capsys):
    path = tmp_path / "bad_xypts.csv"
    path.write_text("pt1_cam1_X,pt1_cam1_Y,frame\n1,2,3\n")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}': column 3 is 'frame'; expected DLTdv xypts columns such as "
                   f"pt1_cam1_X, pt1_cam1_Y")
    path.write_text("pt1_cam1_X,pt1_cam1_Y,pt2_cam1_X,pt2_cam1_Y,pt3_cam1_X,pt3_cam1_Y\n1,2,3,4,5,6\n1,2,3\n")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert err == f"fishtrack convert: error: '{path}' line 3: expected 6 fields, but got 3"
    path.write_text("pt1_cam1_X,pt1_cam1_Y,pt2_cam1_X,pt2_cam1_Y,pt3_cam1_X,pt3_cam1_Y\n1,2,3,4,5,six\n")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}' line 2 column 'pt3_cam1_Y': expected a number, but got "
                   f"'six'")
    path.write_text("pt1_cam1_X,pt1_cam1_Y,pt2_cam1_X,pt2_cam1_Y\n1,2,3,4\n")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "no DLTdv point left for tail (the file has ['pt1', 'pt2']); expected at least 3" in err
    path.write_text("pt1_cam1_X,pt1_cam1_Y,pt2_cam1_X,pt2_cam1_Y,pt3_cam1_X,pt3_cam1_Y\nNaN,NaN,NaN,NaN,NaN,NaN\n")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}' has no digitized points; expected at least one frame with a "
                   f"point")
    assert not (tmp_path / "o.csv").exists()


# == Tracker =======================================================================================
def test_tracker_hand_derived_point(tmp_path):
    path = tmp_path / "export.txt"
    path.write_text("#multi:\n\thead\t\tmid\t\ttail\t\t\n"
                    "t\tx\ty\tx\ty\tx\ty\t\n"
                    "0.000000E0\t0.0\t0.0\t10.0\t5.0\t-320.0\t240.0\n")
    assert formats.read_format(path) == "tracker-csv"
    back = formats.read_points_file(path, image_size_px=(WIDTH, HEIGHT), fps=30.0)[0]
    assert (back["head_x_px"][0], back["head_y_px"][0]) == (319.5, 239.5)  # the origin: the image centre
    assert (back["mid_x_px"][0], back["mid_y_px"][0]) == (329.5, 234.5)  # y up: +5 is 5 px above the centre
    assert (back["tail_x_px"][0], back["tail_y_px"][0]) == (-0.5, -0.5)  # the image's top-left corner
    odd = formats.read_points_file(path, image_size_px=(641, 481), fps=30.0)[0]
    assert (odd["head_x_px"][0], odd["head_y_px"][0]) == (319.5, 239.5)  # Tracker's origin: width / 2 in int


@pytest.mark.parametrize(("delimiter", "with_frame"), [("\t", False), (",", True), (";", False)])
def test_tracker_round_trip_from_truth(tmp_path, capsys, delimiter, with_frame):
    pts = truth_points(step=2)
    path = tracker_export(tmp_path / "fish.csv", pts, delimiter=delimiter, with_frame=with_frame)
    assert formats.read_format(path) == "tracker-csv"
    argv = ["convert", path, "--image-size", f"{WIDTH}x{HEIGHT}", "--out", tmp_path / "o.csv", "-q"]
    code, _, err = cli(argv + ([] if with_frame else ["--fps", 30]), capsys)
    assert code == 0, err
    back = read_points_csv(tmp_path / "o.csv")
    assert_same_points(back, digitized(pts))
    assert np.allclose(back["time_s"], back["frame"] / 30.0, atol=1e-6)


def test_tracker_named_tracks_and_video_size(tmp_path, capsys):
    pts = truth_points()
    path = tracker_export(tmp_path / "named.txt", pts, names=("tailtip", "nose", "body"))
    cv2 = pytest.importorskip("cv2")
    video = tmp_path / "blank.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (WIDTH, HEIGHT))
    for _ in range(3):
        writer.write(np.zeros((HEIGHT, WIDTH, 3), np.uint8))
    writer.release()
    # the columns hold head, mid, tail in that order, but the names say tailtip, nose, body
    code, _, err = cli(["convert", path, "--video", video, "--fps", 30, "--out", tmp_path / "o.csv", "-q"], capsys)
    assert code == 0, err
    back = read_points_csv(tmp_path / "o.csv")
    assert np.allclose(back["tail_x_px"], digitized(pts)["head_x_px"], equal_nan=True)
    assert np.allclose(back["head_x_px"], digitized(pts)["mid_x_px"], equal_nan=True)
    code, _, err = cli(["convert", path, "--video", video, "--fps", 30, "--bodyparts",
                        "head=tailtip,mid=nose,tail=body", "--out", tmp_path / "m.csv", "-q"], capsys)
    assert code == 0, err
    assert_same_points(read_points_csv(tmp_path / "m.csv"), digitized(pts))


def test_tracker_malformed(tmp_path, capsys):
    pts = truth_points()
    path = tracker_export(tmp_path / "t.txt", pts)
    err = bad(tmp_path, capsys, ["convert", path, "--fps", 30, "--out", tmp_path / "o.csv"], code=2)
    assert err == (f"fishtrack convert: error: '{path}': Tracker's x, y are measured from the image centre, so "
                   f"reading them needs the image size; give --image-size WIDTHxHEIGHT or the video")
    err = bad(tmp_path, capsys, ["convert", path, "--image-size", "640x480", "--out", tmp_path / "o.csv"], code=2)
    assert err == (f"fishtrack convert: error: '{path}' has no frame column, so its frames are t x fps; give the "
                   f"frame rate (--fps)")
    calibrated = tracker_export(tmp_path / "cal.txt", pts, shift=(1000.0, 0.0))
    err = bad(tmp_path, capsys, ["convert", calibrated, "--image-size", "640x480", "--fps", 30,
                                 "--out", tmp_path / "o.csv"])
    assert err.startswith(f"fishtrack convert: error: '{calibrated}' line 4: the head point falls outside the "
                          f"640x480 image; expected an export in Tracker's default coordinate system")
    path.write_text("#multi:\n\tA\t\tB\t\tC\t\n"
                    "t\tx\tvx\tx\ty\tx\ty\t\n0\t1\t2\t3\t4\t5\t6\n")
    err = bad(tmp_path, capsys, ["convert", path, "--image-size", "640x480", "--fps", 30, "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}': track 'A' has the columns ['x', 'vx']; expected x and y "
                   f"(export the point masses' positions)")
    path.write_text("\tA\t\tB\t\tC\t\nt\tx\ty\tx\ty\tx\ty\t\n0\t1\t2\t3\t4\t5\tsix\n")
    err = bad(tmp_path, capsys, ["convert", path, "--image-size", "640x480", "--fps", 30, "--out", tmp_path / "o.csv"])
    assert err == f"fishtrack convert: error: '{path}' line 3 column 'y': expected a number, but got 'six'"
    assert not (tmp_path / "o.csv").exists()


def test_analyze_reads_dltdv_and_tracker_like_points_csv(tmp_path, capsys):
    arc = TRUTH.with_name("arc.truth.csv")  # a turning path: its radii are well posed
    pts = read_points_csv(arc)[list(POINT_COLUMNS)].assign(width_px=np.nan, source="manual", quality=np.nan)
    base = write_points_csv(pts, tmp_path / "points.csv")
    pts = read_points_csv(base)  # as analyze reads it (points.csv keeps 6 decimals)
    dlt = dltdv_csv(tmp_path / "t_xypts.csv", pts)
    trk = tracker_export(tmp_path / "t.txt", pts, names=("head", "mid", "tail"))
    common = ["--fps", 30, "--scale-px-per-m", 500, "--no-report", "-q"]
    assert cli(["analyze", "--points", base, "--out", tmp_path / "a", *common], capsys)[0] == 0
    for name, path, extra in (("d", dlt, []), ("t", trk, ["--image-size", "640x480"])):
        code, _, err = cli(["analyze", "--points", path, "--out", tmp_path / name, *common, *extra], capsys)
        assert code == 0, err
        a = pd.read_csv(tmp_path / "a" / "kinematics.csv")
        b = pd.read_csv(tmp_path / name / "kinematics.csv")
        pd.testing.assert_frame_equal(a, b, check_exact=False, atol=1e-9, rtol=1e-9)


def test_image_size_from_the_video_or_the_run_file(tmp_path, capsys):
    """analyze VIDEO --points EXPORT takes the frame size from the video; a run file's [points] gives it too."""
    import json

    arc = TRUTH.with_name("arc.truth.csv")
    pts = read_points_csv(write_points_csv(read_points_csv(arc)[list(POINT_COLUMNS)], tmp_path / "points.csv"))
    trk = tracker_export(tmp_path / "arc.txt", pts, names=("head", "mid", "tail"), with_frame=True)
    common = ["--scale-px-per-m", 500, "--no-report", "-q"]
    code, _, err = cli(["analyze", arc.with_name("arc.avi"), "--points", trk, "--out", tmp_path / "v", *common],
                       capsys)
    assert code == 0, err
    assert_same_points(read_points_csv(tmp_path / "v" / "points.csv"), pts)
    run = tmp_path / "run.toml"
    run.write_text('[points]\nimage_size_px = "640x480"\n')
    code, _, err = cli(["analyze", "--points", trk, "--fps", 30, "--config", run, "--out", tmp_path / "r", *common],
                       capsys)
    assert code == 0, err
    assert_same_points(read_points_csv(tmp_path / "r" / "points.csv"), pts)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["config"]["points"]["image_size_px"] == "640x480"
    assert summary["inputs"]["points_format"] == "tracker"
