"""`overlay` and `export-training` read a Tracker export and a DLTdv5-7 (bottom-left) xypts.csv
with the frame size (and rate) of the video they are given.

The files are written here from the synthetic scene's exact points, each in its tool's
convention, derived by hand for this test (fishtrack: x right, y down, (0, 0) the
centre of the top-left pixel, so a pixel centre (x, y) is (x + 0.5, y + 0.5) from the
image's top-left corner):

* Tracker, default coordinate system: origin at the image centre in whole pixels
  (width // 2, height // 2 from the corner), 1 unit a pixel, y up:
  X = x + 0.5 - width // 2, Y = height // 2 - (y + 0.5); time t = frame / fps, no frame column;
* DLTdv5-7: (1, 1) is the centre of the bottom-left pixel, y up: X = x + 1, Y = height - y.

The overlay's discs are found again by colour in the decoded video; the training set's
labels are read back with fishtrack's DeepLabCut reader.
"""
import numpy as np
import pytest
from clirun import cli
from test_overlay import decode_all, disc_errors_px

from fishtrack.io import dlc
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS, POINT_COORD_COLUMNS

FPS = 30.0  # the synthetic clip's frame rate


@pytest.fixture(scope="module")
def truth(straight_video):
    pts = straight_video.truth[list(POINT_COLUMNS)]
    assert (straight_video.scene.width_px, straight_video.scene.height_px, straight_video.scene.fps) == (320, 240, FPS)
    return pts


def tracker_export(path, pts, width, height):
    """Tracker's File > Export > Data (tab-delimited, three point masses, no frame column)."""
    lines = ["#multi:", "\thead\t\tmid\t\ttail\t\t", "t\tx\ty\tx\ty\tx\ty\t"]
    for _, r in pts.iterrows():
        cells = [f"{r['frame'] / FPS:.9E}"]
        for k in KEYPOINTS:
            cells += [f"{r[f'{k}_x_px'] + 0.5 - width // 2:.15E}", f"{height // 2 - (r[f'{k}_y_px'] + 0.5):.15E}"]
        lines.append("\t".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def dltdv57_csv(path, pts, height):
    """A DLTdv5-7 xypts.csv: one row per frame from 0, (1, 1) the bottom-left pixel's centre."""
    by_frame = pts.set_index("frame")
    lines = ["pt1_cam1_X,pt1_cam1_Y,pt2_cam1_X,pt2_cam1_Y,pt3_cam1_X,pt3_cam1_Y"]
    for f in range(int(pts["frame"].max()) + 1):
        row = by_frame.loc[f]
        lines.append(",".join(f"{v:.12f}" for k in KEYPOINTS
                              for v in (row[f"{k}_x_px"] + 1, height - row[f"{k}_y_px"])))
    path.write_text("\n".join(lines) + "\n")
    return path


def digitizer_file(kind, tmp_path, pts, video):
    width, height = video.scene.width_px, video.scene.height_px
    if kind == "tracker":
        return tracker_export(tmp_path / "export.txt", pts, width, height), []
    return dltdv57_csv(tmp_path / "fish_xypts.csv", pts, height), ["--dltdv-origin", "bottom-left"]


@pytest.mark.parametrize("kind", ["tracker", "dltdv-bottom-left"])
def test_overlay_draws_digitized_points_where_they_are(straight_video, truth, tmp_path, capsys, kind):
    path, extra = digitizer_file(kind, tmp_path, truth, straight_video)
    out = tmp_path / "o.avi"
    code, _, err = cli(["overlay", straight_video.path, "--points", path, "--out", out, *extra], capsys)
    assert code == 0, err
    frames = decode_all(out)
    assert len(frames) == straight_video.scene.n_frames
    errors = disc_errors_px(frames, truth.iloc[::9])
    assert max(errors) < 0.6, max(errors)


@pytest.mark.parametrize("kind", ["tracker", "dltdv-bottom-left"])
def test_training_labels_are_the_digitized_points(straight_video, truth, tmp_path, capsys, kind):
    path, extra = digitizer_file(kind, tmp_path, truth, straight_video)
    out = tmp_path / "project"
    code, _, err = cli(["export-training", straight_video.path, "--points", path, "--out", out, "--format", "dlc",
                        "--n", "10", *extra], capsys)
    assert code == 0, err
    back = dlc.read_dlc(out / "labeled-data" / straight_video.path.stem / "CollectedData_fishtrack.csv")
    assert len(back) == 10
    expected = truth.set_index("frame").loc[back["frame"]]
    for c in POINT_COORD_COLUMNS:
        assert np.allclose(back[c].to_numpy(), expected[c].to_numpy(), atol=1e-6), c


def test_an_image_size_given_wins_over_the_video(straight_video, truth, tmp_path, capsys):
    """--image-size 330x250 on a file made for 320x240: Tracker's centre origin moves by (5, 5) px."""
    path = tracker_export(tmp_path / "export.txt", truth, 320, 240)
    out = tmp_path / "project"
    code, _, err = cli(["export-training", straight_video.path, "--points", path, "--out", out, "--format", "dlc",
                        "--n", "5", "--image-size", "330x250"], capsys)
    assert code == 0, err
    back = dlc.read_dlc(out / "labeled-data" / straight_video.path.stem / "CollectedData_fishtrack.csv")
    expected = truth.set_index("frame").loc[back["frame"]]
    assert np.allclose(back["head_x_px"].to_numpy(), expected["head_x_px"].to_numpy() + 5, atol=1e-6)
    assert np.allclose(back["tail_y_px"].to_numpy(), expected["tail_y_px"].to_numpy() + 5, atol=1e-6)
