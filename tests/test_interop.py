"""Points files in other tools' formats: DeepLabCut CSV / H5 and movement netCDF, `fishtrack convert`.

Round trips compare pixel coordinates to 1e-6 px with frame numbers and NaN kept; H5
tests need PyTables, movement tests xarray (and, for movement's own validator, movement).
"""
import importlib.util
import itertools
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fishtrack.app.cli import main
from fishtrack.app.convert import run_convert
from fishtrack.errors import OptionError
from fishtrack.io import dlc, formats
from fishtrack.io import movement as mv
from fishtrack.io.tables import read_points_csv, write_points_csv
from fishtrack.schema import POINT_COLUMNS, POINT_COORD_COLUMNS

TRUTH = Path(__file__).resolve().parents[1] / "sample_videos" / "straight.truth.csv"
HAVE_TABLES = importlib.util.find_spec("tables") is not None
HAVE_XARRAY = importlib.util.find_spec("xarray") is not None
HAVE_H5PY = importlib.util.find_spec("h5py") is not None
HAVE_SLEAP_IO = importlib.util.find_spec("sleap_io") is not None
HAVE_NWB = importlib.util.find_spec("pynwb") is not None and importlib.util.find_spec("ndx_pose") is not None
needs_nwb = pytest.mark.skipif(not HAVE_NWB, reason="needs pynwb and ndx-pose (fishtrack[nwb])")
needs_h5py = pytest.mark.skipif(not HAVE_H5PY, reason="needs h5py (fishtrack[sleap])")
needs_sleap_io = pytest.mark.skipif(not HAVE_SLEAP_IO, reason="needs sleap-io (fishtrack[sleap])")
needs_tables = pytest.mark.skipif(not HAVE_TABLES, reason="needs PyTables (fishtrack[dlc])")
needs_xarray = pytest.mark.skipif(not HAVE_XARRAY, reason="needs xarray and h5netcdf (fishtrack[movement])")
SUFFIX = {"points": ".csv", "dlc-csv": ".csv", "dlc-h5": ".h5", "movement-nc": ".nc", "slp": ".slp",
          "sleap-h5": ".analysis.h5", "nwb": ".nwb"}


def fmt_param(fmt):
    marks = {"dlc-h5": [needs_tables], "movement-nc": [needs_xarray], "slp": [needs_sleap_io],
             "sleap-h5": [needs_h5py], "nwb": [needs_nwb]}.get(fmt, [])
    return pytest.param(fmt, marks=marks, id=fmt)


def truth_points(step=1, n=90):
    """The straight sample's truth points, every `step`-th frame, with missing points and a missing frame."""
    pts = read_points_csv(TRUTH)[list(POINT_COLUMNS)].iloc[:n:step].reset_index(drop=True)
    pts.loc[2, ["head_x_px", "head_y_px"]] = np.nan
    pts.loc[4, ["tail_x_px", "tail_y_px"]] = np.nan
    pts.loc[5, list(POINT_COORD_COLUMNS)] = np.nan  # no fish in this frame: the row stays
    pts["quality"] = np.linspace(0.7, 1.0, len(pts))
    return pts


def assert_same_points(back, pts):
    assert list(back["frame"]) == list(pts["frame"])
    for c in POINT_COORD_COLUMNS:
        assert np.allclose(back[c], pts[c], atol=1e-6, equal_nan=True), c
        assert np.array_equal(np.isnan(back[c]), np.isnan(pts[c])), c


def write(pts, path, fmt, fps=None):
    return formats.write_points_file(pts, path, fmt, fps=fps)


def cli(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out.strip().splitlines(), captured.err.strip().splitlines()


# == round trips ==================================================================================
@pytest.mark.parametrize("fmt", [fmt_param(f) for f in formats.FORMATS])
@pytest.mark.parametrize("step", [1, 3])
def test_write_read_round_trip(tmp_path, fmt, step):
    pts = truth_points(step)
    path = write(pts, tmp_path / f"p{SUFFIX[fmt]}", fmt, fps=30.0)
    back, got = formats.read_points_file(path)
    assert got == fmt
    assert_same_points(back, pts)
    present = np.isfinite(pts[list(POINT_COORD_COLUMNS)]).all(axis=1)
    assert np.allclose(back["quality"][present], pts["quality"][present], atol=1e-6)


@pytest.mark.parametrize(("fmt_in", "fmt_out"),
                         [(fmt_param(a).values[0], fmt_param(b).values[0]) for a, b in
                          itertools.product(formats.FORMATS, repeat=2)])
def test_convert_every_pair(tmp_path, fmt_in, fmt_out):
    if "dlc-h5" in (fmt_in, fmt_out) and not HAVE_TABLES:
        pytest.skip("needs PyTables")
    if "movement-nc" in (fmt_in, fmt_out) and not HAVE_XARRAY:
        pytest.skip("needs xarray")
    if "slp" in (fmt_in, fmt_out) and not HAVE_SLEAP_IO:
        pytest.skip("needs sleap-io")
    if "sleap-h5" in (fmt_in, fmt_out) and not HAVE_H5PY:
        pytest.skip("needs h5py")
    if "nwb" in (fmt_in, fmt_out) and not HAVE_NWB:
        pytest.skip("needs pynwb and ndx-pose")
    pts = truth_points(step=3)
    src = write(pts, tmp_path / f"in{SUFFIX[fmt_in]}", fmt_in, fps=30.0)
    out, n = run_convert(src, out=tmp_path / f"out{SUFFIX[fmt_out]}", to=fmt_out, fps=30.0)
    assert n == len(pts)
    back, got = formats.read_points_file(out)
    assert got == fmt_out
    assert_same_points(back, pts)


def test_stepped_selection_keeps_frame_numbers_in_every_format(tmp_path):
    pts = truth_points(step=4)  # frames 0, 4, 8, ...
    frames = pts["frame"].to_numpy()
    text = dlc.format_dlc_csv(pts)
    table = pd.read_csv(pd.io.common.StringIO(text), header=[0, 1, 2], index_col=0)
    assert list(table.index) == list(range(frames[-1] + 1))  # a row for every frame, as DeepLabCut's
    not_analysed = np.setdiff1d(table.index, frames)
    assert table.loc[not_analysed].isna().all().all()
    assert table.loc[frames, ("fishtrack", "mid", "x")].notna().sum() == len(frames) - 1
    out = run_convert(write(pts, tmp_path / "p.csv", "points"), out=tmp_path / "o.csv", fps=30.0)[0]
    assert np.allclose(read_points_csv(out)["time_s"], frames / 30.0, atol=1e-6)
    if HAVE_TABLES:
        h5 = pd.read_hdf(write(pts, tmp_path / "p.h5", "dlc-h5"), key="df_with_missing")
        assert list(h5.index) == list(range(frames[-1] + 1))
        assert list(dlc.read_dlc(tmp_path / "p.h5")["frame"]) == list(frames)
    if HAVE_XARRAY:
        import xarray as xr

        with xr.open_dataset(write(pts, tmp_path / "p.nc", "movement-nc", fps=30.0)) as ds:
            assert np.allclose(ds["time"].values, frames / 30.0)
            assert ds.attrs["time_unit"] == "seconds" and ds.attrs["fps"] == 30.0
            assert list(ds["frame"].values) == list(frames)
        with xr.open_dataset(write(pts, tmp_path / "f.nc", "movement-nc")) as ds:
            assert ds.attrs["time_unit"] == "frames" and list(ds["time"].values) == list(frames)


@needs_xarray
def test_movement_layout(tmp_path):
    import xarray as xr

    pts = truth_points()
    with xr.open_dataset(write(pts, tmp_path / "p.nc", "movement-nc", fps=30.0)) as ds:
        assert ds["position"].dims == ("time", "space", "keypoints", "individuals")
        assert ds["confidence"].dims == ("time", "keypoints", "individuals")
        assert list(ds["space"].values) == ["x", "y"] and list(ds["keypoints"].values) == ["head", "mid", "tail"]
        assert list(ds["individuals"].values) == ["fish"]
        assert ds.attrs["ds_type"] == "poses" and ds.attrs["source_software"] == "fishtrack"
        assert np.allclose(ds["position"].sel(space="x", keypoints="tail", individuals="fish"), pts["tail_x_px"],
                           equal_nan=True)
        assert np.allclose(ds["width_px"].sel(individuals="fish"), pts["width_px"])
    assert np.allclose(mv.read_movement_nc(tmp_path / "p.nc")["width_px"], pts["width_px"])


@needs_xarray
def test_movement_itself_accepts_the_file(tmp_path):
    pytest.importorskip("movement")
    import xarray as xr
    from movement.validators.datasets import ValidPosesInputs

    with xr.open_dataset(write(truth_points(), tmp_path / "p.nc", "movement-nc", fps=30.0)) as ds:
        ValidPosesInputs.validate(ds)


@needs_tables
def test_movement_reads_the_dlc_h5(tmp_path):
    pytest.importorskip("movement")
    from movement.io import load_poses

    pts = truth_points(step=3)
    ds = load_poses.from_dlc_file(write(pts, tmp_path / "p.h5", "dlc-h5"), fps=30.0)
    assert ds.sizes["time"] == pts["frame"].iloc[-1] + 1
    assert np.allclose(ds["position"].sel(space="x", keypoints="mid").values[pts["frame"], 0], pts["mid_x_px"],
                       equal_nan=True)


# == analyze reads them directly =================================================================
@pytest.mark.parametrize("fmt", [fmt_param(f) for f in ("dlc-csv", "dlc-h5", "movement-nc", "slp", "sleap-h5",
                                                         "nwb")])
def test_analyze_reads_other_formats_like_points_csv(tmp_path, capsys, fmt):
    pts = read_points_csv(TRUTH)[list(POINT_COLUMNS)]
    pts["width_px"] = np.nan  # DeepLabCut files have none: calibrate by a known scale
    base = write_points_csv(pts, tmp_path / "points.csv")
    other = write(pts, tmp_path / f"points{SUFFIX[fmt]}", fmt, fps=30.0)
    common = ["--fps", 30, "--scale-px-per-m", 500, "--no-report", "-q"]
    assert cli(["analyze", "--points", base, "--out", tmp_path / "a", *common], capsys)[0] == 0
    code, out, err = cli(["analyze", "--points", other, "--out", tmp_path / "b", *common], capsys)
    assert code == 0, err
    assert out == []
    a = pd.read_csv(tmp_path / "a" / "kinematics.csv")
    b = pd.read_csv(tmp_path / "b" / "kinematics.csv")
    pd.testing.assert_frame_equal(a, b, check_exact=False, atol=1e-9, rtol=1e-9)


def test_analyze_points_dlc_csv_has_every_frame(tmp_path):
    from fishtrack.app import pipeline
    from fishtrack.config import SelectionConfig

    pipeline.run_analyze(out_dir=tmp_path / "o", points_path=TRUTH, make_report=False,
                         selection=SelectionConfig(start=6, end=60, step=3, fps=30.0))
    table = pd.read_csv(tmp_path / "o" / "points_dlc.csv", header=[0, 1, 2], index_col=0)
    assert list(table.index) == list(range(61))
    assert table.iloc[:6].isna().all().all() and table.loc[[7, 8]].isna().all().all()
    assert list(dlc.read_dlc(tmp_path / "o" / "points_dlc.csv")["frame"]) == list(range(6, 61, 3))


# == multi-animal and labelled data ===============================================================
def multi_animal(pts, individuals=("fish1", "fish2")):
    """A multi-animal DeepLabCut table: each individual is `pts` shifted by 100 px * its place."""
    parts = []
    for i, name in enumerate(individuals):
        single = dlc.dlc_dataframe(pts.assign(**{c: pts[c] + 100 * i for c in POINT_COORD_COLUMNS}), scorer="DLC")
        single.columns = pd.MultiIndex.from_tuples([(s, name, b, c) for s, b, c in single.columns],
                                                   names=["scorer", "individuals", "bodyparts", "coords"])
        parts.append(single)
    return pd.concat(parts, axis=1)


@pytest.mark.parametrize("suffix", [".csv", pytest.param(".h5", marks=needs_tables)])
def test_multi_animal_individual(tmp_path, capsys, suffix):
    pts = truth_points()
    path = tmp_path / f"ma{suffix}"
    table = multi_animal(pts)
    if suffix == ".csv":
        table.to_csv(path, float_format="%.6f")
    else:
        table.to_hdf(path, key="df_with_missing", format="table")
    assert_same_points(dlc.read_dlc(path, individual="fish1"), pts)
    second = dlc.read_dlc(path, individual="fish2")
    assert np.allclose(second["head_x_px"], pts["head_x_px"] + 100, equal_nan=True)
    with pytest.raises(OptionError) as exc:
        dlc.read_dlc(path)
    assert str(path) in str(exc.value) and "['fish1', 'fish2']" in str(exc.value)
    code, _, err = cli(["convert", path, "--out", tmp_path / "o.csv"], capsys)
    assert code == 2 and len(err) == 1
    assert str(path) in err[0] and "2 individuals ['fish1', 'fish2']; pick one with --individual NAME" in err[0]
    code, out, err = cli(["convert", path, "--individual", "fish2", "--out", tmp_path / "o.csv"], capsys)
    assert code == 0, err
    assert out == [f"fishtrack convert: wrote {tmp_path / 'o.csv'} ({len(pts)} frames)"]
    assert_same_points(read_points_csv(tmp_path / "o.csv"), second)


def test_multi_animal_with_one_individual_needs_no_choice(tmp_path):
    path = tmp_path / "one.csv"
    multi_animal(truth_points(), individuals=("solo",)).to_csv(path, float_format="%.6f")
    assert_same_points(dlc.read_dlc(path), truth_points())


def labelled(pts, bodyparts=("snout", "body", "tailtip")):
    """DeepLabCut's CollectedData table: image-path index, x and y only."""
    cols = pd.MultiIndex.from_product([["labeller"], list(bodyparts), ["x", "y"]],
                                      names=["scorer", "bodyparts", "coords"])
    values = np.column_stack([pts[f"{k}_{a}_px"] for k in ("head", "mid", "tail") for a in ("x", "y")])
    index = pd.MultiIndex.from_tuples([("labeled-data", "trial1", f"img{f:05d}.png") for f in pts["frame"]])
    return pd.DataFrame(values, index=index, columns=cols)


@pytest.mark.parametrize("suffix", [".csv", pytest.param(".h5", marks=needs_tables)])
def test_labelled_data(tmp_path, suffix):
    pts = truth_points(step=5)
    path = tmp_path / f"CollectedData_labeller{suffix}"
    table = labelled(pts)
    if suffix == ".csv":
        table.to_csv(path)  # the image path over three columns, as DeepLabCut 2.2+ writes it
    else:  # DeepLabCut saves labelled data in pandas' default ("fixed") HDF5 format
        table.to_hdf(path, key="df_with_missing")
    back = dlc.read_dlc(path)
    # the frame with no fish has no labels: an unlabelled image, left out
    keep = pts[list(POINT_COORD_COLUMNS)].notna().any(axis=1)
    assert_same_points(back, pts[keep].reset_index(drop=True))
    assert back["quality"].isna().all()


def test_labelled_data_single_index_column(tmp_path):
    pts = truth_points(step=5)
    table = labelled(pts)
    table.index = ["/".join(i) for i in table.index]  # older DeepLabCut: one column 'labeled-data/...'
    path = tmp_path / "CollectedData_old.csv"
    table.to_csv(path)
    assert list(dlc.read_dlc(path)["frame"]) == [f for f in pts["frame"] if f != pts["frame"][5]]


# == bad files and options: one line, naming the file and what was expected =======================
def bad(tmp_path, capsys, argv, code=1):
    got, _, err = cli(argv, capsys)
    assert got == code and len(err) == 1, err
    return err[0]


def test_wrong_header(tmp_path, capsys):
    path = tmp_path / "w.csv"
    path.write_text("scorer,s,s,s\nparts,head,head,head\ncoords,x,y,likelihood\n0,1,2,1\n")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "expected DeepLabCut header rows 'scorer', 'bodyparts', 'coords'" in err


@needs_tables
def test_wrong_h5(tmp_path, capsys):
    path = tmp_path / "w.h5"
    pd.DataFrame({"a": [1.0]}).to_hdf(path, key="df_with_missing", format="table")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "expected a DeepLabCut table with a column MultiIndex" in err
    path = tmp_path / "not.h5"
    path.write_text("hello")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "is not a readable DeepLabCut HDF5 file" in err


def test_missing_bodypart(tmp_path, capsys):
    path = tmp_path / "m.csv"
    path.write_text(dlc.format_dlc_csv(truth_points()).replace("tail", "fin"))
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "no bodypart for tail (the file has ['head', 'mid', 'fin'])" in err
    err = bad(tmp_path, capsys, ["convert", path, "--bodyparts", "tail=caudal", "--out", tmp_path / "o.csv"])
    assert "the bodypart map's tail=caudal names no bodypart; the file has ['head', 'mid', 'fin']" in err
    code, _, err = cli(["convert", path, "--bodyparts", "tail=fin", "--out", tmp_path / "o.csv", "-q"], capsys)
    assert code == 0, err
    code, _, err = cli(["convert", path, "--map", "tail=fin", "--out", tmp_path / "o2.csv", "-q"], capsys)
    assert code == 0, err  # --map: the old name of --bodyparts


def test_individual_not_found(tmp_path, capsys):
    path = tmp_path / "ma.csv"
    multi_animal(truth_points()).to_csv(path, float_format="%.6f")
    err = bad(tmp_path, capsys, ["convert", path, "--individual", "fish9", "--out", tmp_path / "o.csv"], code=2)
    assert str(path) in err and "--individual 'fish9' is not in the file; it has the individuals" in err


def test_likelihood_out_of_range_in_the_file(tmp_path, capsys):
    pts = truth_points()
    pts.loc[3, "quality"] = 1.5
    path = tmp_path / "l.csv"
    path.write_text(dlc.format_dlc_csv(pts))
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "row 7 bodypart 'head': expected a likelihood from 0 to 1, but got 1.5" in err


@needs_xarray
def test_confidence_out_of_range_in_a_movement_file(tmp_path, capsys):
    pts = truth_points()
    pts.loc[3, "quality"] = -0.5
    path = write(pts, tmp_path / "l.nc", "movement-nc")
    err = bad(tmp_path, capsys, ["convert", path, "--out", tmp_path / "o.csv"])
    assert str(path) in err and "expected a confidence from 0 to 1, but got -0.5" in err


def test_min_likelihood_option(tmp_path, capsys):
    pts = truth_points()
    path = tmp_path / "p.csv"
    path.write_text(dlc.format_dlc_csv(pts))
    for value in ("1.5", "-0.1"):
        err = bad(tmp_path, capsys, ["analyze", "--points", path, "--fps", 30, "--min-likelihood", value,
                                     "--out", tmp_path / "o"], code=2)
        assert err == f"fishtrack analyze: error: --min-likelihood must be a number from 0 to 1, but got {value}"
    assert not (tmp_path / "o").exists()
    with pytest.warns(UserWarning, match="point.s. with likelihood below 0.9 treated as missing"):
        back = dlc.read_dlc(path, min_likelihood=0.9)
    assert back["mid_x_px"].notna().sum() < pts["mid_x_px"].notna().sum()
    assert_same_points(dlc.read_dlc(path, min_likelihood=0), pts)


def test_unknown_format(tmp_path, capsys):
    src = write_points_csv(truth_points(), tmp_path / "p.csv")
    err = bad(tmp_path, capsys, ["convert", src, "--out", tmp_path / "o.json"], code=2)
    assert "'" + str(tmp_path / "o.json") + "': cannot tell the format from the name ending '.json'" in err
    assert "give --to with one of ['points', 'dlc-csv', 'dlc-h5', 'movement-nc', 'slp', 'sleap-h5', 'nwb']" in err
    err = bad(tmp_path, capsys, ["convert", src, "--to", "xlsx", "--out", tmp_path / "o.x"], code=2)
    assert ("--to: unknown format 'xlsx'; expected one of ['points', 'dlc-csv', 'dlc-h5', 'movement-nc', 'slp', "
            "'sleap-h5', 'nwb']") in err
    for read_only in ("dltdv-csv", "tracker-csv"):
        err = bad(tmp_path, capsys, ["convert", src, "--to", read_only, "--out", tmp_path / "o.csv"], code=2)
        assert err.startswith(f"fishtrack convert: error: --to {read_only}: ")
        assert "files are read only (fishtrack imports them); write one of [" in err
    assert not (tmp_path / "o.json").exists() and not (tmp_path / "o").exists()


def test_convert_to_dlc_csv_and_fps(tmp_path, capsys):
    pts = truth_points(step=2).assign(time_s=np.nan)
    src = write_points_csv(pts, tmp_path / "p.csv")
    code, out, err = cli(["convert", src, "--to", "dlc-csv", "--out", tmp_path / "d.csv"], capsys)
    assert code == 0 and out == [f"fishtrack convert: wrote {tmp_path / 'd.csv'} ({len(pts)} frames)"]
    assert formats.read_format(tmp_path / "d.csv") == "dlc-csv"
    code, _, err = cli(["convert", tmp_path / "d.csv", "--fps", 25, "--out", tmp_path / "back.csv"], capsys)
    assert code == 0, err
    back = read_points_csv(tmp_path / "back.csv")
    assert_same_points(back, pts)
    assert np.allclose(back["time_s"], back["frame"] / 25.0)
    err = bad(tmp_path, capsys, ["convert", src, "--fps", 0, "--out", tmp_path / "z.csv"], code=2)
    assert err == "fishtrack convert: error: --fps must be a positive number, but got 0.0"
    err = bad(tmp_path, capsys, ["convert", src, "--out", src], code=2)
    assert "is the input file" in err


def test_points_section_of_a_run_file(tmp_path, capsys):
    """[points] bodyparts / min_likelihood / individual in a run file act as the flags do, and are recorded."""
    import json

    pts = truth_points()
    lines = dlc.format_dlc_csv(pts).split("\n")
    names = {"head": "a", "mid": "b", "tail": "c"}
    lines[1] = ",".join(names.get(cell, cell) for cell in lines[1].split(","))  # the bodyparts row
    text = "\n".join(lines)
    src = tmp_path / "odd.csv"
    src.write_text(text)
    common = ["analyze", "--points", src, "--fps", 30, "--scale-px-per-m", 500, "--no-report", "-q"]
    err = bad(tmp_path, capsys, [*common, "--out", tmp_path / "x"])
    assert "no bodypart for head" in err
    run = tmp_path / "run.toml"
    run.write_text('[points]\nbodyparts = "head=a,mid=b,tail=c"\nmin_likelihood = 0.0\n')
    code, _, err = cli([*common, "--out", tmp_path / "a", "--config", run], capsys)
    assert code == 0, err
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["config"]["points"] == {"bodyparts": "head=a,mid=b,tail=c", "min_likelihood": 0.0,
                                           "individual": None, "camera": None, "dltdv_origin": None,
                                           "image_size_px": None}
    back = read_points_csv(tmp_path / "a" / "points.csv")
    assert_same_points(back, pts)  # min_likelihood 0: every point kept
    code, _, err = cli([*common, "--out", tmp_path / "b", "--config", tmp_path / "a" / "summary.json",
                        "--min-likelihood", "0.9"], capsys)  # the flag overrides the file
    assert code == 0, err
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["config"]["points"]["min_likelihood"] == 0.9
    run.write_text('[points]\nmin_likelihood = "high"\n')
    err = bad(tmp_path, capsys, [*common, "--out", tmp_path / "c", "--config", run], code=1)
    assert "points.min_likelihood expected float" in err and "'high'" in err
