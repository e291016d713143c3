"""`fishtrack export-training`: DeepLabCut labelled data (read back by fishtrack's own DLC reader,
images compared with the decoded video frames) and SLEAP .slp (read back by sleap-io when installed)."""
import importlib.util

import cv2
import numpy as np
import pytest
from clirun import cli

from fishtrack.io import dlc
from fishtrack.io.tables import write_points_csv
from fishtrack.schema import POINT_COLUMNS, POINT_COORD_COLUMNS
from fishtrack.video.reader import open_video

HAVE_SLEAP_IO = importlib.util.find_spec("sleap_io") is not None
needs_tables = pytest.mark.skipif(importlib.util.find_spec("tables") is None, reason="needs PyTables")


@pytest.fixture(scope="module")
def truth_points(straight_video):
    pts = straight_video.truth[list(POINT_COLUMNS)].copy()
    pts["source"] = "auto"
    pts["quality"] = 0.95
    return pts


def export(video, points, tmp_path, capsys, *extra, out_name="project"):
    points_csv = write_points_csv(points, tmp_path / "points.csv")
    out = tmp_path / out_name
    code, stdout, err = cli(["export-training", video, "--points", points_csv, "--out", out, *extra], capsys)
    return code, out, stdout, err


def test_dlc_labels_read_back_and_images_are_the_frames(straight_video, truth_points, tmp_path, capsys):
    code, out, stdout, _ = export(straight_video.path, truth_points, tmp_path, capsys, "--format", "dlc", "--n", "12")
    assert code == 0 and str(out) in stdout
    folder = out / "labeled-data" / straight_video.path.stem
    n_frames = straight_video.scene.n_frames
    expected = sorted(set(np.round(np.linspace(0, n_frames - 1, 12)).astype(int)))  # evenly spread
    back = dlc.read_dlc(folder / "CollectedData_fishtrack.csv")
    assert list(back["frame"]) == expected
    truth = truth_points.set_index("frame").loc[expected]
    for c in POINT_COORD_COLUMNS:
        assert np.allclose(back[c].to_numpy(), truth[c].to_numpy(), atol=1e-6), c
    images = sorted(folder.glob("img*.png"))
    assert [int(p.stem[3:]) for p in images] == expected
    with open_video(straight_video.path) as v:
        for png in images:
            decoded = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
            assert np.array_equal(decoded, v.read_frame(int(png.stem[3:]))), png.name


@needs_tables
def test_dlc_h5_matches_the_csv(straight_video, truth_points, tmp_path, capsys):
    code, out, _, _ = export(straight_video.path, truth_points, tmp_path, capsys, "--format", "dlc", "--n", "5")
    folder = out / "labeled-data" / straight_video.path.stem
    a = dlc.read_dlc(folder / "CollectedData_fishtrack.csv")
    b = dlc.read_dlc(folder / "CollectedData_fishtrack.h5")
    assert list(a["frame"]) == list(b["frame"])
    for c in POINT_COORD_COLUMNS:
        assert np.allclose(a[c], b[c], atol=1e-9)


def test_dlc_config_yaml(straight_video, truth_points, tmp_path, capsys):
    yaml = pytest.importorskip("yaml")
    code, out, _, _ = export(straight_video.path, truth_points, tmp_path, capsys, "--format", "dlc", "--n", "7",
                             "--scorer", "lab")
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["bodyparts"] == ["head", "mid", "tail"] and config["scorer"] == "lab"
    assert config["numframes2pick"] == 7 and config["multianimalproject"] is False
    assert config["skeleton"] == [["head", "mid"], ["mid", "tail"]]
    assert list(config["video_sets"]) == [str(straight_video.path.resolve())]
    assert config["video_sets"][str(straight_video.path.resolve())]["crop"] == "0, 320, 0, 240"
    assert (out / "labeled-data" / straight_video.path.stem / "CollectedData_lab.csv").is_file()


def test_only_confirmed_points_are_labels(straight_video, truth_points, tmp_path, capsys):
    pts = truth_points.copy()
    pts["quality"] = np.where(pts["frame"] % 2 == 0, 0.5, 0.95)  # even frames: not sure enough
    pts.loc[pts["frame"] == 10, "source"] = "manual"  # picked by hand: always a label
    pts.loc[pts["frame"] == 11, ["tail_x_px", "tail_y_px"]] = np.nan  # incomplete: never
    code, out, _, _ = export(straight_video.path, pts, tmp_path, capsys, "--format", "dlc", "--n", "200")
    assert code == 0
    frames = list(dlc.read_dlc(out / "labeled-data" / straight_video.path.stem / "CollectedData_fishtrack.csv")
                  ["frame"])
    assert frames == sorted([10] + [f for f in range(1, straight_video.scene.n_frames, 2) if f != 11])


def test_quality_selection_takes_the_hardest_confirmed_frames(straight_video, truth_points, tmp_path, capsys):
    pts = truth_points.copy()
    pts["quality"] = 0.99
    hard = [7, 30, 64]
    pts.loc[pts["frame"].isin(hard), "quality"] = [0.85, 0.81, 0.9]
    code, out, _, _ = export(straight_video.path, pts, tmp_path, capsys, "--format", "dlc", "--n", "3",
                             "--select", "quality")
    frames = list(dlc.read_dlc(out / "labeled-data" / straight_video.path.stem / "CollectedData_fishtrack.csv")
                  ["frame"])
    assert frames == hard


def test_kmeans_selection_covers_different_scenes(synth_video, tmp_path, capsys):
    """The fish rests for the first second of 'still' (30 of its 120 frames alike), then swims: k-means
    picks one of the resting frames, where spreading 12 evenly takes three (0, 11, 22)."""
    sv = synth_video("still", seed=7)
    pts = sv.truth[list(POINT_COLUMNS)].copy()
    pts["quality"] = 1.0
    code, out, _, _ = export(sv.path, pts, tmp_path, capsys, "--format", "dlc", "--n", "12", "--select", "kmeans")
    assert code == 0
    frames = list(dlc.read_dlc(out / "labeled-data" / sv.path.stem / "CollectedData_fishtrack.csv")["frame"])
    assert len(frames) == len(set(frames)) == 12
    resting = int(round(sv.scene.fps * sv.scene.still_s))
    assert sum(f < resting for f in frames) == 1


def test_out_must_be_new_or_empty(straight_video, truth_points, tmp_path, capsys):
    (tmp_path / "project").mkdir()
    (tmp_path / "project" / "keep.txt").write_text("mine")
    code, out, _, err = export(straight_video.path, truth_points, tmp_path, capsys, "--format", "dlc")
    assert code == 2 and "not an empty folder" in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_no_confirmed_frames(straight_video, truth_points, tmp_path, capsys):
    pts = truth_points.copy()
    pts["quality"] = 0.3
    code, out, _, err = export(straight_video.path, pts, tmp_path, capsys, "--format", "dlc")
    assert code == 1 and "no frame has confirmed points" in err and "--min-quality" in err
    assert not out.exists()


def test_points_past_the_video_leave_nothing(straight_video, truth_points, tmp_path, capsys):
    pts = truth_points.copy()
    pts["frame"] = pts["frame"] + 80  # 90-frame clip
    code, out, _, err = export(straight_video.path, pts, tmp_path, capsys, "--format", "dlc", "--n", "10")
    assert code == 1 and "could not be read that far" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["points.csv"]


@pytest.mark.skipif(HAVE_SLEAP_IO, reason="sleap-io is installed")
def test_sleap_without_sleap_io_names_the_extra(straight_video, truth_points, tmp_path, capsys):
    code, out, _, err = export(straight_video.path, truth_points, tmp_path, capsys, "--format", "sleap")
    assert code == 1 and "fishtrack[sleap]" in err and "sleap-io" in err
    assert not out.exists()


@pytest.mark.skipif(not HAVE_SLEAP_IO, reason="needs sleap-io (fishtrack[sleap])")
def test_sleap_labels_read_back_with_sleap_io(straight_video, truth_points, tmp_path, capsys):
    import sleap_io

    code, out, _, _ = export(straight_video.path, truth_points, tmp_path, capsys, "--format", "sleap", "--n", "6")
    assert code == 0
    labels = sleap_io.load_slp(str(out / "labels.slp"))
    assert [n.name for n in labels.skeletons[0].nodes] == ["head", "mid", "tail"]
    assert labels.videos[0].filename == str(straight_video.path.resolve())
    expected = sorted(set(np.round(np.linspace(0, straight_video.scene.n_frames - 1, 6)).astype(int)))
    assert [lf.frame_idx for lf in labels.labeled_frames] == expected
    truth = truth_points.set_index("frame")
    for lf in labels.labeled_frames:
        xy = lf.instances[0].numpy()
        for j, k in enumerate(("head", "mid", "tail")):
            assert np.allclose(xy[j], truth.loc[lf.frame_idx, [f"{k}_x_px", f"{k}_y_px"]].to_numpy(float),
                               atol=1e-4)
