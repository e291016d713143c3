"""`fishtrack analyze` from points files (fishtrack and DeepLabCut), end to end.

Truth comes from closed forms written here and from `fishtrack.synth.scene`'s exact
keypoints and `truth_summary` (no video needed: ``analyze --points`` works without one).
"""
import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from fishtrack.app import pipeline
from fishtrack.app.cli import main
from fishtrack.config import CalibrationConfig, SelectionConfig
from fishtrack.errors import PointsError, UsageError
from fishtrack.io.dlc import format_dlc_csv, read_dlc_csv
from fishtrack.io.tables import read_points_csv, write_points_csv
from fishtrack.schema import KINEMATICS_COLUMNS, LEGACY_KEYS, POINT_COLUMNS, SUMMARY_KEYS
from fishtrack.synth import scene as synth

PX_PER_M = 400.0


def arc_points(n=150, *, radius=0.5, speed=0.127, beat_hz=2.0, tail_amp=0.02, fps=30.0):
    """Pixel points of a fish on a CCW circle (follow-the-leader), 2-inch body width."""
    t = np.arange(n) / fps
    s = speed * t
    w = 2 * math.pi * beat_hz

    def at(offset, lateral):
        th = (s + offset) / radius
        x, y = radius * np.sin(th), radius * (1 - np.cos(th))
        tx, ty = np.cos(th), np.sin(th)
        return x - lateral * ty, y + lateral * tx

    data = {"frame": np.arange(n), "time_s": t}
    for k, (x, y) in {"head": at(0.1, 0.004 * np.cos(w * t)), "mid": at(0.0, 0 * t),
                      "tail": at(-0.15, tail_amp * np.cos(w * t - 1.0))}.items():
        data[f"{k}_x_px"] = 320 + x * PX_PER_M
        data[f"{k}_y_px"] = 400 - y * PX_PER_M  # world y up, image y down
    data["width_px"] = 0.0508 * PX_PER_M
    data["source"] = "auto"
    data["quality"] = 1.0
    return pd.DataFrame(data)


@pytest.fixture
def arc_csv(tmp_path):
    path = tmp_path / "arc_points.csv"
    arc_points().to_csv(path, index=False)
    return path


def cli(argv, capsys):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def test_analyze_points_without_video(arc_csv, tmp_path, capsys):
    out = tmp_path / "out"
    code, err = cli(["analyze", "--points", arc_csv, "--fps", 30, "--out", out, "--no-report"], capsys)
    assert code == 0, err
    for name in pipeline.ANALYZE_OUTPUTS:
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["px_per_m"] == pytest.approx(PX_PER_M)
    assert summary["tail_beat_hz"] == pytest.approx(2.0, rel=0.005)
    assert summary["turn_radius_m"] == pytest.approx(0.5, rel=0.01)
    assert summary["tail_amplitude_m"] == pytest.approx(0.02, rel=0.03)
    assert summary["head_tail_phase_deg"] == pytest.approx(math.degrees(1.0), abs=5)
    assert summary["calibration"]["method"] == "body-width"
    assert summary["config"]["kinematics"]["smoothing"] == "auto"
    assert "fishtrack_version" in summary
    kin = pd.read_csv(out / "kinematics.csv")
    assert list(kin.columns[:len(KINEMATICS_COLUMNS)]) == list(KINEMATICS_COLUMNS)
    assert len(kin) == 150
    pts = read_points_csv(out / "points.csv")
    assert list(pts.columns) == list(POINT_COLUMNS)
    legacy = json.loads((out / "legacy.json").read_text())
    assert set(LEGACY_KEYS) <= set(legacy)
    rows = (out / "legacy_data.txt").read_text().splitlines()
    assert len(rows) == 150 and all(len(r.split()) == 8 for r in rows)
    back = read_dlc_csv(out / "points_dlc.csv")
    assert np.allclose(back["tail_x_px"], pts["tail_x_px"], atol=1e-6)


def test_selection_applies_to_points_file(arc_csv, tmp_path):
    out = tmp_path / "sel"
    pipeline.run_analyze(out_dir=out, points_path=arc_csv, make_report=False,
                         selection=SelectionConfig(start=10, end=129, step=2, fps=30.0))
    kin = pd.read_csv(out / "kinematics.csv")
    assert kin["frame"].iloc[0] == 10 and kin["frame"].iloc[-1] == 128 and len(kin) == 60
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frame_step"] == 2 and summary["tail_beat_hz"] == pytest.approx(2.0, rel=0.005)


@pytest.mark.parametrize("preset,options", [
    ("straight", {}),
    ("arc", {}),
    ("arc", {"bias": 1.0}),
])
def test_synth_truth_end_to_end(preset, options, tmp_path):
    scene = dataclasses.replace(synth.get_preset(preset), n_frames=120, **options)
    truth = synth.truth(scene)
    expected = synth.truth_summary(scene)
    path = tmp_path / "truth.csv"
    write_points_csv(truth[list(POINT_COLUMNS)], path)
    out = tmp_path / "out"
    pipeline.run_analyze(out_dir=out, points_path=path, make_report=False, selection=SelectionConfig(fps=scene.fps),
                         calibration=CalibrationConfig(body_width_m=scene.body_width_m,
                                                       body_length_m=scene.body_length_m))
    got = json.loads((out / "summary.json").read_text())
    assert got["px_per_m"] == pytest.approx(expected["px_per_m"], rel=0.01)
    assert got["tail_beat_hz"] == pytest.approx(expected["tail_beat_hz"], rel=0.005)
    for key in ("tail_amplitude_m", "tail_h1_m", "tail_h2_m", "head_amplitude_m"):
        assert got[key] == pytest.approx(expected[key], rel=0.03), key
    assert got["head_tail_phase_deg"] == pytest.approx(expected["head_tail_phase_deg"], abs=5)
    if preset == "arc":
        assert got["turn_radius_m"] == pytest.approx(math.copysign(expected["turn_radius_m"], scene.turn_radius_m),
                                                     rel=0.01)
    else:
        assert got["turn_radius_m"] is None  # infinite: JSON null
    kin = pd.read_csv(out / "kinematics.csv")
    steady = kin["time_s"] > 6 * scene.ramp_s  # after the start-up transient
    assert np.allclose(kin["speed_m_per_s"][steady], expected["steady_speed_m_per_s"], rtol=0.02)


# == bad input: one line, exit code, nothing written ===========================================
def test_points_without_fps_is_a_usage_error(arc_csv, tmp_path, capsys):
    out = tmp_path / "o"
    code, err = cli(["analyze", "--points", arc_csv, "--out", out], capsys)
    assert code == 2
    assert len(err) == 1 and "needs --fps" in err[0] and str(arc_csv) in err[0]
    assert not out.exists()


def _bad_files(tmp_path):
    good = arc_points(40)
    cases = {}
    p = tmp_path / "missing.csv"
    good.drop(columns=["tail_y_px"]).to_csv(p, index=False)
    cases["missing"] = (p, r"lacks column\(s\) \['tail_y_px'\]")
    p = tmp_path / "text.csv"
    bad = good.astype({"mid_x_px": object})
    bad.loc[5, "mid_x_px"] = "x12"
    bad.to_csv(p, index=False)
    cases["text"] = (p, r"column 'mid_x_px' row 7: expected a number, but got 'x12'")
    p = tmp_path / "frames.csv"
    bad = good.astype({"frame": object})
    bad.loc[3, "frame"] = "three"
    bad.to_csv(p, index=False)
    cases["frames"] = (p, r"column 'frame' row 5")
    p = tmp_path / "nan.csv"
    good.assign(head_x_px=np.nan, head_y_px=np.nan).to_csv(p, index=False)
    cases["all_nan"] = (p, r"head point is missing \(NaN\) in every one of the 40 frames")
    p = tmp_path / "short.csv"
    good.iloc[:5].to_csv(p, index=False)
    cases["short"] = (p, r"only 5 consecutive usable frame\(s\)")
    p = tmp_path / "dup.csv"
    pd.concat([good, good.iloc[[3]]]).to_csv(p, index=False)
    cases["duplicate"] = (p, r"duplicate frame 3")
    return cases


@pytest.mark.parametrize("case", ["missing", "text", "frames", "all_nan", "short", "duplicate"])
def test_bad_points_leave_outputs_untouched(case, tmp_path, capsys):
    path, pattern = _bad_files(tmp_path)[case]
    out = tmp_path / "trial"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}\n')
    code, err = cli(["analyze", "--points", path, "--fps", 30, "--out", out, "--no-report"], capsys)
    assert code == 1
    assert len(err) == 1 and err[0].startswith("fishtrack analyze: error: ")
    import re
    assert re.search(pattern, err[0]), err[0]
    assert str(path) in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert (out / "summary.json").read_text() == '{"old": true}\n'


def test_unsorted_frames_are_sorted_with_a_warning(tmp_path, capsys):
    path = tmp_path / "unsorted.csv"
    arc_points(60).iloc[::-1].to_csv(path, index=False)
    code, err = cli(["analyze", "--points", path, "--fps", 30, "--out", tmp_path / "u", "--no-report"], capsys)
    assert code == 0
    assert any("not in order; sorted by frame" in line for line in err)


def test_no_width_needs_another_calibration(tmp_path, capsys):
    path = tmp_path / "nowidth.csv"
    arc_points(60).assign(width_px=np.nan).to_csv(path, index=False)
    code, err = cli(["analyze", "--points", path, "--fps", 30, "--out", tmp_path / "o"], capsys)
    assert code == 1 and "give a known scale (scale_px_per_m)" in err[0]
    code, err = cli(["analyze", "--points", path, "--fps", 30, "--out", tmp_path / "o2", "--scale-px-per-m", 400,
                     "--no-report"], capsys)
    assert code == 0, err
    legacy = json.loads((tmp_path / "o2" / "legacy.json").read_text())
    assert legacy["scaleFactor"] == pytest.approx(400.0)


def test_bad_options_exit_2(arc_csv, tmp_path, capsys):
    code, err = cli(["analyze", "--points", arc_csv, "--fps", 30, "--out", tmp_path / "o", "--h1", "0.01"], capsys)
    assert code == 2 and "--h1 and --h2 go together" in err[-1]
    with pytest.raises(SystemExit) as exc:
        main(["analyze", "--points", str(arc_csv), "--fps", "30", "--out", str(tmp_path / "o"), "--smoothing", "cubic"])
    assert exc.value.code == 2 and "invalid choice: 'cubic'" in capsys.readouterr().err
    with pytest.raises(UsageError, match="invalid --lateral 'chord'"):
        pipeline.run_analyze(out_dir=tmp_path / "o", points_path=arc_csv, lateral_method="chord",
                             selection=SelectionConfig(fps=30.0))
    assert not (tmp_path / "o").exists()


# == DeepLabCut ==================================================================================
def dlc_text(points, names=("snout", "body", "tailtip"), scorer="DLC_resnet50_fishJan1shuffle1_1000"):
    text = format_dlc_csv(points, scorer=scorer)
    lines = text.splitlines()
    lines[1] = ",".join(["bodyparts"] + [n for n in names for _ in range(3)])
    return "\n".join(lines) + "\n"


def test_dlc_round_trip(tmp_path):
    pts = arc_points(30)
    pts.loc[4, ["tail_x_px", "tail_y_px"]] = np.nan
    pts["quality"] = np.linspace(0.7, 1.0, 30)
    path = tmp_path / "p.csv"
    path.write_text(format_dlc_csv(pts))
    lines = path.read_text().splitlines()
    assert lines[0].startswith("scorer,fishtrack") and lines[1].startswith("bodyparts,head,head,head,mid")
    assert lines[2] == "coords,x,y,likelihood,x,y,likelihood,x,y,likelihood"
    back = read_dlc_csv(path)
    for c in ("head_x_px", "mid_y_px", "tail_x_px"):
        assert np.allclose(back[c], pts[c], atol=1e-6, equal_nan=True)
    assert np.allclose(back["quality"], pts["quality"], atol=1e-6)
    # the way DeepLabCut and movement read their CSVs: a 3-row column MultiIndex
    dlc = pd.read_csv(path, header=[0, 1, 2], index_col=0)
    assert dlc.columns.names == ["scorer", "bodyparts", "coords"]
    assert np.allclose(dlc[("fishtrack", "tail", "x")], pts["tail_x_px"], atol=1e-6, equal_nan=True)
    assert np.allclose(dlc[("fishtrack", "head", "likelihood")], pts["quality"], atol=1e-6)
    assert list(dlc.index) == list(range(30))


def test_dlc_bodyparts_by_name_and_map(tmp_path, capsys):
    pts = arc_points(90)
    path = tmp_path / "dlc.csv"
    path.write_text(dlc_text(pts))
    out = tmp_path / "o"
    code, err = cli(["analyze", "--points", path, "--fps", 30, "--scale-px-per-m", PX_PER_M, "--out", out,
                     "--no-report"], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["points_format"] == "deeplabcut"
    assert summary["turn_radius_m"] == pytest.approx(0.5, rel=0.01)
    path2 = tmp_path / "dlc2.csv"
    path2.write_text(dlc_text(pts, names=("nose_tip", "spine_3", "fin_end")))
    code, err = cli(["analyze", "--points", path2, "--fps", 30, "--scale-px-per-m", PX_PER_M, "--out", out], capsys)
    assert code == 1 and "no bodypart for head" in err[0] and "bodypart map" in err[0]
    code, err = cli(["analyze", "--points", path2, "--fps", 30, "--scale-px-per-m", PX_PER_M, "--out", out,
                     "--map", "head=nose_tip,mid=spine_3,tail=fin_end", "--no-report"], capsys)
    assert code == 0, err


def test_dlc_low_likelihood_is_missing(tmp_path):
    pts = arc_points(20)
    pts["quality"] = 0.99
    pts.loc[[3, 4], "quality"] = 0.1
    path = tmp_path / "p.csv"
    path.write_text(format_dlc_csv(pts))
    with pytest.warns(UserWarning, match="6 point.s. with likelihood below 0.6 treated as missing"):
        back = read_dlc_csv(path)
    assert back.loc[[3, 4], "head_x_px"].isna().all() and back["head_x_px"].notna().sum() == 18


def test_dlc_errors(tmp_path):
    path = tmp_path / "multi.csv"
    path.write_text("scorer,s,s,s\nindividuals,a,a,a\nbodyparts,head,head,head\ncoords,x,y,likelihood\n0,1,2,1\n")
    # multi-animal files are read (tests/test_interop.py); this one lacks bodyparts
    with pytest.raises(PointsError, match=r"no bodypart for mid \(the file has \['head'\]\)"):
        read_dlc_csv(path)
    path = tmp_path / "bad.csv"
    path.write_text(dlc_text(arc_points(5)).replace("\n2,", "\n2,abc", 1))
    with pytest.raises(PointsError, match=r"row 6 bodypart 'snout' x: expected a number, but got 'abc"):
        read_dlc_csv(path)
    with pytest.raises(UsageError, match="^bodypart_map: invalid keypoint 'fin'"):
        read_dlc_csv(path, bodypart_map="fin=tailtip")
    with pytest.raises(UsageError, match="^bodypart_map expected KEYPOINT=BODYPART pairs"):
        read_dlc_csv(path, bodypart_map="snout")


# == model comparison and report (when those stages are installed) ===============================
def test_bias_runs_the_model_comparison(arc_csv, tmp_path):
    pytest.importorskip("fishtrack.model.compare")
    out = tmp_path / "m"
    pipeline.run_analyze(out_dir=out, points_path=arc_csv, bias=0.0, make_report=False,
                         selection=SelectionConfig(fps=30.0))
    summary = json.loads((out / "summary.json").read_text())
    assert {"model_rms_error_m", "model_rms_error_pct"} <= set(summary)
    assert summary["config"]["model"]["bias"] == 0.0


def test_report_is_written(arc_csv, tmp_path):
    pytest.importorskip("fishtrack.report.html")
    out = tmp_path / "r"
    pipeline.run_analyze(out_dir=out, points_path=arc_csv, selection=SelectionConfig(fps=30.0))
    assert (out / "report.html").is_file()


def test_bad_params_file_fails_before_writing(arc_csv, tmp_path, capsys):
    pytest.importorskip("fishtrack.model.compare")
    params = tmp_path / "model.toml"
    params.write_text("this is = = not toml\n")
    out = tmp_path / "o"
    code, err = cli(["analyze", "--points", arc_csv, "--fps", 30, "--out", out, "--bias", 0, "--params", params],
                    capsys)
    assert code == 1 and len(err) == 1 and str(params) in err[0]
    assert not out.exists()


def test_out_is_a_file(arc_csv, tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("x")
    code, err = cli(["analyze", "--points", arc_csv, "--fps", 30, "--out", target], capsys)
    assert code == 2 and "is a file; expected a folder" in err[0]
    assert target.read_text() == "x"


def test_legacy_scale_falls_back_when_the_first_frame_has_no_width(tmp_path):
    pts = arc_points(60)
    pts.loc[0, "width_px"] = np.nan
    path = tmp_path / "p.csv"
    pts.to_csv(path, index=False)
    out = tmp_path / "o"
    pipeline.run_analyze(out_dir=out, points_path=path, make_report=False, selection=SelectionConfig(fps=30.0))
    legacy = json.loads((out / "legacy.json").read_text())
    assert legacy["scaleFactor"] == pytest.approx(PX_PER_M)
    assert "no width in the first frame" in legacy["scaleFactor_source"]


def test_dlc_labelled_data_image_names_give_frames(tmp_path):
    text = dlc_text(arc_points(6))
    lines = text.splitlines()
    lines[3:] = [f"labeled-data/trial/img{int(line.split(',')[0]) * 4:04d}.png," + line.split(",", 1)[1]
                 for line in lines[3:]]
    path = tmp_path / "labels.csv"
    path.write_text("\n".join(lines) + "\n")
    assert list(read_dlc_csv(path)["frame"]) == [0, 4, 8, 12, 16, 20]


def test_calibrate_by_body_length_from_the_command_line(arc_csv, tmp_path, capsys):
    # the analytic fish: head 0.1 m ahead of mid, tail 0.15 m behind, along the arc
    out = tmp_path / "bl"
    code, err = cli(["analyze", "--points", arc_csv, "--fps", 30, "--out", out, "--calibrate", "body-length",
                     "--body-length-m", 0.25, "--no-report"], capsys)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["calibration"]["method"] == "body-length"
    # the head-mid and mid-tail chords of the 0.5 m arc, 2 R sin(s / 2R), are 0.29 % shorter
    # than the 0.25 m of arc (the tail's sideways beat lengthens them a little again)
    chords = 2 * 0.5 * (math.sin(0.1 / 1.0) + math.sin(0.15 / 1.0)) / 0.25
    assert chords == pytest.approx(0.9971, abs=1e-4)
    assert summary["px_per_m"] == pytest.approx(PX_PER_M * chords, rel=1.5e-3)
