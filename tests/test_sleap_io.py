"""SLEAP files: analysis HDF5 (h5py, no sleap-io needed) and .slp (sleap-io, optional).

The analysis layout is checked against SLEAP's documented axis order (tracks
(n_tracks, 2, n_nodes, n_frames), track_occupancy (n_frames, n_tracks)); a file written
by hand in that layout (multi-track, no ``dims`` attribute, as SLEAP itself writes) is
read; with sleap-io installed, sleap-io reads fishtrack's files and fishtrack reads sleap-io's.
"""
import importlib.util

import numpy as np
import pytest

from fishtrack.app.cli import main
from fishtrack.errors import OptionError, PointsError
from fishtrack.io import formats
from fishtrack.io import sleap as sl
from fishtrack.io.tables import write_points_csv

h5py = pytest.importorskip("h5py")
HAVE_SLEAP_IO = importlib.util.find_spec("sleap_io") is not None
needs_sleap_io = pytest.mark.skipif(not HAVE_SLEAP_IO, reason="needs sleap-io (fishtrack[sleap])")


def some_points(n=12, step=2):
    import pandas as pd

    frames = np.arange(0, n * step, step)
    rng = np.random.default_rng(3)
    xy = rng.uniform(10, 300, size=(len(frames), 6))
    df = pd.DataFrame(xy, columns=["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px"])
    df.insert(0, "frame", frames)
    df.insert(1, "time_s", frames / 30.0)
    df["width_px"] = np.nan
    df["source"] = "auto"
    df["quality"] = np.linspace(0.7, 1.0, len(frames))
    df.loc[3, ["mid_x_px", "mid_y_px"]] = np.nan
    return df


def sleap_style_file(path, *, tracks_fnxt, node_names, track_names, scores_fnt=None):
    """An analysis file as SLEAP writes it: arrays given as (frame, node, xy, track), stored transposed, no dims."""
    with h5py.File(path, "w") as f:
        f["tracks"] = np.transpose(tracks_fnxt)  # -> (track, xy, node, frame)
        occupancy = np.isfinite(tracks_fnxt).any(axis=(1, 2)).astype(np.uint8)  # (frame, track)
        f["track_occupancy"] = occupancy
        if scores_fnt is not None:
            f["point_scores"] = np.transpose(scores_fnt)  # -> (track, node, frame)
        f["node_names"] = np.array([n.encode() for n in node_names])
        f["track_names"] = np.array([n.encode() for n in track_names])
    return path


def test_written_layout_is_sleaps(tmp_path):
    pts = some_points()
    path = sl.write_sleap_analysis_h5(pts, tmp_path / "p.analysis.h5")
    n_frames = int(pts["frame"].max()) + 1
    with h5py.File(path, "r") as f:
        assert f["tracks"].shape == (1, 2, 3, n_frames)
        assert f["track_occupancy"].shape == (n_frames, 1)
        assert f["point_scores"].shape == (1, 3, n_frames)
        assert [n.decode() for n in f["node_names"][()]] == ["head", "mid", "tail"]
        row = pts.iloc[5]
        assert f["tracks"][0, 0, 2, int(row["frame"])] == pytest.approx(row["tail_x_px"])
        assert f["tracks"][0, 1, 0, int(row["frame"])] == pytest.approx(row["head_y_px"])
        assert list(np.flatnonzero(f["track_occupancy"][:, 0])) == list(pts["frame"])
        assert np.isnan(f["tracks"][0, 0, 0, 1])  # frame 1 not in the points


def test_reads_a_sleap_written_multi_track_file(tmp_path):
    n_frames = 8
    tracks = np.full((n_frames, 4, 2, 2), np.nan)  # frame, node, xy, track
    tracks[:, 0, :, 1] = np.c_[np.arange(n_frames) + 100.0, np.full(n_frames, 50.0)]  # snout of track 'b'
    tracks[:, 2, :, 1] = np.c_[np.arange(n_frames) + 10.0, np.full(n_frames, 55.0)]  # tailtip
    tracks[:, 3, :, 1] = np.c_[np.arange(n_frames) + 60.0, np.full(n_frames, 52.0)]  # body
    tracks[2:5, :, :, 0] = 1.0  # track 'a', a few frames
    scores = np.where(np.isfinite(tracks[:, :, 0, :]), 0.9, np.nan)
    scores[4, 0, 1] = 0.2  # a snout below the 0.6 cut-off
    path = sleap_style_file(tmp_path / "s.h5", tracks_fnxt=tracks, node_names=["snout", "fin", "tailtip", "body"],
                            track_names=["a", "b"], scores_fnt=scores)
    assert formats.read_format(path) == "sleap-h5"
    with pytest.raises(OptionError, match=r"has 2 individuals \['a', 'b'\]; pick one"):
        formats.read_points_file(path)
    with pytest.warns(UserWarning, match="1 point.s. with a score below 0.6"):
        back, _ = formats.read_points_file(path, individual="b")
    assert list(back["frame"]) == list(range(n_frames))
    assert np.allclose(back["head_x_px"].drop(4), (np.arange(n_frames) + 100.0)[np.arange(n_frames) != 4])
    assert np.isnan(back.loc[4, "head_x_px"])
    assert np.allclose(back["mid_x_px"], np.arange(n_frames) + 60.0)
    assert np.allclose(back["tail_y_px"], 55.0)
    assert back.loc[0, "quality"] == pytest.approx(0.9)
    a, _ = formats.read_points_file(path, individual="a", bodypart_map="mid=body")
    assert list(a["frame"]) == [2, 3, 4]


def test_malformed_analysis_files(tmp_path, capsys):
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as f:
        f["track_occupancy"] = np.zeros((3, 1), np.uint8)
        f["tracks"] = np.zeros((1, 2, 3, 3))
    with pytest.raises(PointsError, match="expected the datasets 'tracks', 'track_occupancy' and 'node_names'"):
        sl.read_sleap_analysis_h5(path)
    with h5py.File(path, "a") as f:
        f["node_names"] = np.array([b"head", b"mid"])
    with pytest.raises(PointsError, match="'tracks' has 3 nodes .* 'node_names' has 2"):
        sl.read_sleap_analysis_h5(path)
    tracks = np.zeros((3, 3, 2, 1))
    path2 = sleap_style_file(tmp_path / "n.h5", tracks_fnxt=tracks, node_names=["a", "b", "c"], track_names=[])
    code = main(["analyze", "--points", str(path2), "--fps", "30", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "no bodypart for head" in err[0] and str(path2) in err[0]
    assert not (tmp_path / "o").exists()


def test_convert_to_analysis_h5_and_back(tmp_path, capsys):
    pts = some_points()
    src = write_points_csv(pts, tmp_path / "p.csv")
    assert main(["convert", str(src), "--out", str(tmp_path / "o.analysis.h5"), "--fps", "30"]) == 0
    assert formats.read_format(tmp_path / "o.analysis.h5") == "sleap-h5"
    assert main(["convert", str(tmp_path / "o.analysis.h5"), "--out", str(tmp_path / "back.csv"), "--fps", "30"]) == 0
    back, _ = formats.read_points_file(tmp_path / "back.csv")
    assert list(back["frame"]) == list(pts["frame"])
    assert np.allclose(back["time_s"], pts["frame"] / 30.0)


@pytest.mark.skipif(HAVE_SLEAP_IO, reason="sleap-io is installed")
def test_slp_without_sleap_io_names_the_extra(tmp_path, capsys):
    src = write_points_csv(some_points(), tmp_path / "p.csv")
    code = main(["convert", str(src), "--out", str(tmp_path / "o.slp")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "pip install 'fishtrack[sleap]'" in err[0]
    assert not (tmp_path / "o.slp").exists()


@needs_sleap_io
def test_sleap_io_reads_our_files(tmp_path):
    import sleap_io as sio

    pts = some_points()
    for path in (sl.write_slp(pts, tmp_path / "p.slp", video_path=tmp_path / "clip.avi"),
                 sl.write_sleap_analysis_h5(pts, tmp_path / "p.analysis.h5")):
        labels = sio.load_file(str(path)) if path.suffix == ".slp" else sio.load_analysis_h5(str(path))
        assert [n.name for n in labels.skeletons[0].nodes] == ["head", "mid", "tail"]
        frames = {lf.frame_idx: lf.instances[0].numpy() for lf in labels.labeled_frames}
        assert sorted(frames) == list(pts["frame"])
        for row in pts.itertuples():
            assert np.allclose(frames[row.frame][2], [row.tail_x_px, row.tail_y_px])
    assert sio.load_slp(str(tmp_path / "p.slp"), open_videos=False).videos[0].filename == str(tmp_path / "clip.avi")


@needs_sleap_io
def test_we_read_sleap_ios_files(tmp_path):
    import sleap_io as sio

    skeleton = sio.Skeleton(nodes=["nose", "spine", "tail_tip"])
    video = sio.Video(filename="clip.avi", open_backend=False)
    frames = [sio.LabeledFrame(video=video, frame_idx=f, instances=[sio.Instance.from_numpy(
        np.array([[f + 1.0, 2.0], [f + 3.0, 4.0], [f + 5.0, 6.0]]), skeleton=skeleton)]) for f in (3, 7, 9)]
    labels = sio.Labels(labeled_frames=frames, videos=[video], skeletons=[skeleton])
    sio.save_slp(labels, str(tmp_path / "u.slp"))
    back, fmt = formats.read_points_file(tmp_path / "u.slp", bodypart_map="head=nose,mid=spine,tail=tail_tip")
    assert fmt == "slp" and list(back["frame"]) == [3, 7, 9]
    assert list(back["source"]) == ["manual"] * 3
    assert np.allclose(back["tail_x_px"], [8.0, 12.0, 14.0])
    sio.save_analysis_h5(labels, str(tmp_path / "u.analysis.h5"))
    back_h5, fmt = formats.read_points_file(tmp_path / "u.analysis.h5",
                                            bodypart_map="head=nose,mid=spine,tail=tail_tip")
    assert fmt == "sleap-h5" and list(back_h5["frame"]) == [3, 7, 9]
    assert np.allclose(back_h5["head_x_px"], [4.0, 8.0, 10.0])
