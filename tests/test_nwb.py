"""NWB files (ndx-pose): the layout fishtrack writes, files other tools write, bad files.

Round trips and `convert` between every pair of formats are in test_interop.py (NWB is
one of `formats.FORMATS`); these tests need pynwb and ndx-pose (fishtrack[nwb]).
"""
import datetime
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from test_interop import TRUTH, assert_same_points, bad, cli, truth_points

from fishtrack.io import formats
from fishtrack.io import nwb as nwb_io
from fishtrack.io.tables import read_points_csv, write_points_csv
from fishtrack.schema import POINT_COLUMNS

pynwb = pytest.importorskip("pynwb")
ndx_pose = pytest.importorskip("ndx_pose")


def foreign_nwb(path, series: dict, *, module="behavior", pose_names=("PoseEstimation",), rate=None,
                with_module=True):
    """An NWB file as another tool writes it: {name: (data (n, 2), confidence (n,), timestamps (n,))}."""
    nwb = pynwb.NWBFile(session_description="s", identifier="id",
                        session_start_time=datetime.datetime(2024, 1, 1, tzinfo=datetime.UTC))
    if with_module:
        mod = nwb.create_processing_module(name=module, description="pose")
        skeletons = []
        for pose_name in pose_names:
            skeleton = ndx_pose.Skeleton(name=f"{pose_name}_skeleton", nodes=list(series),
                                         edges=np.array([[0, 1]], dtype=np.uint8))
            skeletons.append(skeleton)
            made = []
            for name, (data, confidence, times) in series.items():
                timing = {"rate": rate, "starting_time": 0.0} if rate else {"timestamps": times}
                made.append(ndx_pose.PoseEstimationSeries(name=name, data=data, confidence=confidence, unit="pixels",
                                                          reference_frame="top left", **timing))
            mod.add(ndx_pose.PoseEstimation(name=pose_name, pose_estimation_series=made, skeleton=skeleton,
                                            source_software="DeepLabCut"))
        mod.add(ndx_pose.Skeletons(skeletons=skeletons))
    with pynwb.NWBHDF5IO(str(path), "w") as io:
        io.write(nwb)
    return path


def series_of(pts, names=("snout", "body", "tailtip"), fps=30.0):
    out = {}
    for name, k in zip(names, ("head", "mid", "tail")):
        data = pts[[f"{k}_x_px", f"{k}_y_px"]].to_numpy(float)
        out[name] = (data, np.where(np.isfinite(data).all(axis=1), 0.9, np.nan), pts["frame"].to_numpy() / fps)
    return out


def test_layout_as_ndx_pose_recommends(tmp_path):
    pts = truth_points(step=4)  # frames 0, 4, 8, ...
    path = formats.write_points_file(pts, tmp_path / "p.nwb", "nwb", fps=30.0)
    frames = pts["frame"].to_numpy()
    with pynwb.NWBHDF5IO(str(path), "r") as io:
        nwb = io.read()
        module = nwb.processing["behavior"]
        pose = module["PoseEstimation"]
        assert isinstance(pose, ndx_pose.PoseEstimation)
        assert list(pose.pose_estimation_series) == ["head", "mid", "tail"]
        assert list(pose.skeleton.nodes[:]) == ["head", "mid", "tail"]
        assert "fish" in module["Skeletons"].skeletons
        tail = pose.pose_estimation_series["tail"]
        assert tail.unit == "pixels" and "top-left pixel" in tail.reference_frame
        np.testing.assert_array_equal(tail.timestamps[:], frames / 30.0)  # stepped selection: times kept
        assert np.allclose(tail.data[:, 0], pts["tail_x_px"], equal_nan=True)
        present = np.isfinite(pts[["tail_x_px", "tail_y_px"]]).all(axis=1).to_numpy()
        assert np.allclose(tail.confidence[:][present], pts["quality"][present])
        assert np.isnan(tail.confidence[:][~present]).all()
        assert list(module["PoseEstimation_frame"].data[:]) == list(frames)
    assert list(pynwb.validate(path=str(path))) == []  # NWB's own schema validator, with ndx-pose's cached spec
    back = nwb_io.read_nwb(path)
    assert_same_points(back, pts)
    assert np.allclose(back["time_s"], frames / 30.0, rtol=0, atol=1e-12)


def test_nwb_needs_the_frame_rate(tmp_path, capsys):
    src = write_points_csv(truth_points().assign(time_s=np.nan), tmp_path / "p.csv")
    err = bad(tmp_path, capsys, ["convert", src, "--out", tmp_path / "o.nwb"], code=2)
    assert err == (f"fishtrack convert: error: '{tmp_path / 'o.nwb'}': NWB timestamps are in seconds, so writing it "
                   f"needs the frame rate (--fps), but got None")
    assert not (tmp_path / "o.nwb").exists()
    code, _, err = cli(["convert", src, "--fps", 25, "--out", tmp_path / "o.nwb", "-q"], capsys)
    assert code == 0, err
    back = nwb_io.read_nwb(tmp_path / "o.nwb")
    assert np.allclose(back["time_s"], back["frame"] / 25.0)


def test_analyze_nwb_gives_the_same_summary_as_points_csv(tmp_path, capsys):
    pts = read_points_csv(TRUTH)[list(POINT_COLUMNS)].iloc[::2].reset_index(drop=True)  # a stepped selection
    pts["width_px"] = np.nan
    base = write_points_csv(pts, tmp_path / "points.csv")
    other = formats.write_points_file(pts, tmp_path / "points.nwb", "nwb", fps=30.0)
    common = ["--fps", 30, "--scale-px-per-m", 500, "--no-report", "-q"]
    assert cli(["analyze", "--points", base, "--out", tmp_path / "a", *common], capsys)[0] == 0
    code, _, err = cli(["analyze", "--points", other, "--out", tmp_path / "b", *common], capsys)
    assert code == 0, err
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert b["inputs"]["points_format"] == "nwb"
    for key in ("n_frames", "distance_m", "mean_speed_m_per_s", "tail_beat_hz", "tail_amplitude_m", "tail_h1_m",
                "tail_h2_m", "head_amplitude_m", "turn_radius_m", "mean_turn_rate_deg_per_s"):
        assert (b[key] is None) if a[key] is None else b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-12), key
    assert a["distance_m"] > 0.1 and a["tail_beat_hz"] > 0  # figures, not nulls, are compared
    ka = pd.read_csv(tmp_path / "a" / "kinematics.csv")
    kb = pd.read_csv(tmp_path / "b" / "kinematics.csv")
    assert list(kb["frame"]) == list(pts["frame"]) and np.allclose(kb["time_s"], pts["frame"] / 30.0)
    pd.testing.assert_frame_equal(ka, kb, check_exact=False, atol=1e-9, rtol=1e-9)


def test_a_file_written_by_another_tool(tmp_path, capsys):
    """No frame series: frames are the timestamps x fps; bodyparts by name or --bodyparts; confidence cut."""
    pts = truth_points(step=3)
    path = foreign_nwb(tmp_path / "dlc.nwb", series_of(pts, names=("snout", "spine", "fin")))
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "no bodypart for tail (the file has ['snout', 'spine', 'fin'])" in err
    err = bad(tmp_path, capsys, ["convert", path, "--bodyparts", "tail=caudal", "--out", tmp_path / "o.csv"])
    assert "the bodypart map's tail=caudal names no bodypart; the file has ['snout', 'spine', 'fin']" in err
    err = bad(tmp_path, capsys, ["convert", path, "--bodyparts", "tail=fin", "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}': 'PoseEstimation' has times in seconds but no frame numbers "
                   f"or source video rate; give the frame rate (fps)")
    code, _, err = cli(["convert", path, "--bodyparts", "tail=fin", "--fps", 30, "--out", tmp_path / "o.csv", "-q"],
                       capsys)
    assert code == 0, err
    back = read_points_csv(tmp_path / "o.csv")
    assert_same_points(back, pts)
    assert np.allclose(back["quality"][np.isfinite(back["mid_x_px"])], 0.9)
    with pytest.warns(UserWarning, match="confidence below 0.95 treated as missing"):
        cut = nwb_io.read_nwb(path, bodypart_map="tail=fin", fps=30.0, min_likelihood=0.95)
    assert cut[["head_x_px", "mid_x_px", "tail_x_px"]].isna().all().all()


def test_rate_timed_series(tmp_path):
    pts = truth_points()  # frames 0..89, every frame
    path = foreign_nwb(tmp_path / "r.nwb", series_of(pts, names=("head", "mid", "tail")), rate=30.0)
    assert_same_points(nwb_io.read_nwb(path, fps=30.0), pts)


def test_several_pose_estimations_need_individual(tmp_path, capsys):
    pts = truth_points()
    path = foreign_nwb(tmp_path / "two.nwb", series_of(pts, names=("head", "mid", "tail")),
                       pose_names=("fish1", "fish2"))
    err = bad(tmp_path, capsys, ["convert", path, "--fps", 30, "--out", tmp_path / "o.csv"], code=2)
    assert str(path) in err and "has 2 PoseEstimation objects ['fish1', 'fish2']; pick one with --individual" in err
    err = bad(tmp_path, capsys, ["convert", path, "--fps", 30, "--individual", "fish9", "--out", tmp_path / "o.csv"],
              code=2)
    assert "--individual 'fish9' is not in the file; it has the PoseEstimation objects ['fish1', 'fish2']" in err
    code, _, err = cli(["convert", path, "--fps", 30, "--individual", "fish2", "--out", tmp_path / "o.csv", "-q"],
                       capsys)
    assert code == 0, err
    assert_same_points(read_points_csv(tmp_path / "o.csv"), pts)


def test_not_an_nwb_file(tmp_path, capsys):
    text = tmp_path / "text.nwb"
    text.write_text("hello")
    err = bad(tmp_path, capsys, ["convert", text, "--out", tmp_path / "o.csv"])
    assert err.startswith(f"fishtrack convert: error: '{text}' is not a readable NWB file: ")
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "plain.nwb", "w") as f:
        f["x"] = [1, 2, 3]
    err = bad(tmp_path, capsys, ["analyze", "--points", tmp_path / "plain.nwb", "--fps", 30, "--out", tmp_path / "a"])
    assert f"'{tmp_path / 'plain.nwb'}' is not a readable NWB file: " in err
    assert not (tmp_path / "a").exists()


def test_no_pose_module(tmp_path, capsys):
    path = foreign_nwb(tmp_path / "empty.nwb", {}, with_module=False)
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}': expected an ndx-pose PoseEstimation in the processing module "
                   f"'behavior', but the file has none (processing modules: [])")


def test_mismatched_lengths(tmp_path, capsys):
    pts = truth_points()
    series = series_of(pts, names=("head", "mid", "tail"))
    data, confidence, times = series["tail"]
    series["tail"] = (data[:-5], confidence[:-5], times[:-5])
    path = foreign_nwb(tmp_path / "short.nwb", series)
    err = bad(tmp_path, capsys, ["convert", path, "--fps", 30, "--out", tmp_path / "o.csv"])
    assert err == (f"fishtrack convert: error: '{path}': PoseEstimationSeries 'tail' has 85 samples at other times "
                   f"than 'head' (90 samples); expected the same timestamps in every series")
    series = series_of(pts, names=("head", "mid", "tail"))
    data, confidence, times = series["mid"]
    series["mid"] = (data, confidence[:-1], times)
    path = foreign_nwb(tmp_path / "conf.nwb", series)
    err = bad(tmp_path, capsys, ["convert", path, "--fps", 30, "--out", tmp_path / "o.csv"])
    assert err.endswith(f"'{path}': PoseEstimationSeries 'mid' has 89 confidences for 90 samples; expected one per "
                        f"sample")
    assert not (tmp_path / "o.csv").exists()


def test_pynwb_is_imported_only_for_nwb_files():
    code = ("import sys; import fishtrack.io.formats, fishtrack.app.convert, fishtrack.app.analyze; "
            "print('pynwb' in sys.modules, 'ndx_pose' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]
