"""The fault-injection suite: bad footage, bad tables, bad settings, no permission, no room.

Every case must end in one clear line naming the file and the problem (exit code 1 or
2), or in a correct partial result with a warning; never a traceback, a hang or a
silently wrong number. Most cases run the real command line, in a subprocess
(``python -m fishtrack``) or, for the many small table cases, through `fishtrack.app.cli.main`
in this process (the same code path, minus the interpreter start-up).

Real mechanisms where they exist: files are really truncated and corrupted on disk and
decoded by FFmpeg; "no permission" runs the command as root *without* the capabilities
that let root ignore file modes (``setpriv --bounding-set=-dac_override,-dac_read_search``);
"no room" mounts a real 2 MiB tmpfs and fills it. Each of these skips when the machine refuses it.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from fishtrack.app import batch, pipeline
from fishtrack.app.cli import main as cli_main
from fishtrack.config import CalibrationConfig, SelectionConfig
from fishtrack.io.tables import read_json, read_points_csv, write_json
from fishtrack.video.reader import open_video

SMALL = ("width_px=64", "height_px=48", "n_frames=16")          # decode-level cases
TRACKABLE = ("width_px=160", "height_px=120", "n_frames=24")    # cases analysed end to end


# -- helpers ------------------------------------------------------------------------------------
def run_cli(*args, prefix=(), cwd=None, timeout=180):
    """Run ``python -m fishtrack ARGS`` (optionally under `prefix`, e.g. setpriv)."""
    return subprocess.run([*prefix, sys.executable, "-m", "fishtrack", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


def in_process_cli(argv):
    """`fishtrack.app.cli.main(argv)` with its stderr captured: (exit code, stderr lines)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            code = cli_main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code
    return code, [line for line in err.getvalue().splitlines() if line.strip()]


def assert_clean_stderr(lines):
    """Every stderr line is fishtrack's own one-liner: no traceback, no library chatter."""
    text = "\n".join(lines)
    assert "Traceback" not in text
    for line in lines:
        assert re.match(r"^fishtrack( [a-z-]+)?: (error|warning): \S", line), line


def one_error(lines, command):
    """The single error line of `command`, after checking stderr is clean."""
    assert_clean_stderr(lines)
    errors = [line for line in lines if line.startswith(f"fishtrack {command}: error: ")]
    assert len(errors) == 1, lines
    return errors[0]


def _frame_chunks(data: bytes):
    """(start, end) byte ranges of the video frame chunks of an AVI's 'movi' list."""
    movi = data.index(b"movi") + 4
    chunks, pos = [], movi
    while pos + 8 <= len(data):
        fourcc, size = data[pos:pos + 4], struct.unpack("<I", data[pos + 4:pos + 8])[0]
        if fourcc == b"idx1" or not fourcc[2:].isalpha():
            break
        if fourcc[2:] in (b"dc", b"db"):
            chunks.append((pos, pos + 8 + size))
        pos += 8 + size + (size & 1)
    return chunks


def _hashes(video):
    with open_video(video) as v:
        return [hashlib.md5(f.tobytes()).hexdigest() for _, f in v.iter_frames()]


def _libjpeg_hashes(video):
    """Each frame's chunk decoded by libjpeg (cv2.imdecode, as RGB): how a colour MJPG's frames
    read after a damaged one are decoded (the reader goes on by chunk there)."""
    data = Path(video).read_bytes()
    frames = [cv2.imdecode(np.frombuffer(data[a + 8:b], np.uint8), cv2.IMREAD_COLOR) for a, b in _frame_chunks(data)]
    return [hashlib.md5(np.ascontiguousarray(f[..., ::-1]).tobytes()).hexdigest() for f in frames]


# Module-level (the batch's pool workers import it by name): decode a video as `analyze`
# would, and record what came out.
def decode_only_analyze(video, *, out_dir, selection, calibration, bias, make_report, trial_name, progress):
    with open_video(video, fps=selection.fps) as v:
        info = v.info(exact=False)
        frames = [(int(i), hashlib.md5(f.tobytes()).hexdigest(), list(f.shape)) for i, f in v.iter_frames()]
        damaged = sorted(v.damaged_frames)
    write_json({"frames": frames, "fps": info.fps, "damaged": damaged}, Path(out_dir) / "decoded.json")


@pytest.fixture(scope="module")
def small_video(synth_video):
    return synth_video("straight", seed=1, options=SMALL).path


@pytest.fixture(scope="module")
def trackable(synth_video, tmp_path_factory):
    """A 160x120, 24-frame video, its analysis and its points.csv."""
    video = synth_video("straight", seed=2, options=TRACKABLE).path
    out = tmp_path_factory.mktemp("good") / "analysis"
    pipeline.run_analyze(video, out_dir=out, make_report=False)
    return video, out


# == videos ======================================================================================
@pytest.fixture(scope="module")
def bad_batch(trackable, tmp_path_factory):
    """One `fishtrack batch` (real analysis, 2 workers) over truncated (10/50/90 %), empty,
    text, 1-frame and odd-size-frame inputs, the intact video, and a copy of it whose
    options come from a manifest."""
    import cv2

    video, _ = trackable
    tmp = tmp_path_factory.mktemp("bad_batch")
    data = video.read_bytes()
    inputs = {}
    for pct in (10, 50, 90):
        inputs[f"trunc{pct}"] = tmp / f"trunc{pct}.avi"
        inputs[f"trunc{pct}"].write_bytes(data[: len(data) * pct // 100])
    inputs["zero"] = tmp / "zero.avi"
    inputs["zero"].write_bytes(b"")
    inputs["text"] = tmp / "text.avi"
    inputs["text"].write_text("notes from the tank, not a video\n")
    inputs["one"] = Path(pipeline.run_synth(tmp / "one.avi", preset="straight",
                                            options=["width_px=160", "height_px=120", "n_frames=1"]))
    seq = inputs["oddsize"] = tmp / "oddsize"
    seq.mkdir()
    with open_video(video) as v:
        for i, frame in v.iter_frames():
            if i == 12:
                frame = cv2.resize(frame, (150, 110))
            cv2.imwrite(str(seq / f"img{i:03d}.png"), frame[..., ::-1])
    for name in ("good", "picked"):
        inputs[name] = tmp / f"{name}.avi"
        inputs[name].write_bytes(data)
    manifest = tmp / "trials.csv"
    manifest.write_text(f"video,start,end,step,fps,body_width_m\n{inputs['picked']},2,20,2,25,0.04\n")
    out = tmp / "out"
    proc = run_cli("batch", *inputs.values(), "--out", out, "--workers", "2", "--no-report", "--fps", "30",
                   "--manifest", manifest)
    return out, inputs, proc


def test_bad_videos_fail_alone_with_one_line_each(bad_batch):
    out, inputs, proc = bad_batch
    lines = proc.stderr.splitlines()
    assert_clean_stderr(lines)
    assert proc.returncode == 1
    failures = {f["trial"]: f["error"] for f in read_json(out / "failures.json")}
    assert set(failures) == {"trunc10", "zero", "text", "one"}
    assert failures["zero"] == f"'{inputs['zero']}' is empty (0 bytes); expected a video file"
    assert failures["text"].startswith(f"'{inputs['text']}' is not a video that OpenCV/FFmpeg can decode")
    assert failures["trunc10"].startswith(f"'{inputs['trunc10']}' ")
    assert re.search(r"one.avi': only 1 consecutive usable frame\(s\) .*expected at least", failures["one"])
    for name, error in failures.items():                             # and on stderr, one line each
        assert f"fishtrack: warning: trial '{name}' failed: {error}" in lines
    assert lines[-1] == (f"fishtrack: warning: 4 of 9 trials failed; they are listed in '{out / 'failures.json'}' "
                         f"and '{out / 'summary.html'}'")
    summary_csv = pd.read_csv(out / "summary.csv")                 # the multi-trial summary lists the rest
    assert (out / "summary.html").exists() and len(summary_csv) == 5
    html = (out / "summary.html").read_text()
    assert all(name in html for name in failures)


def test_damaged_videos_give_the_frames_before_the_damage_with_a_warning(bad_batch, trackable, tmp_path):
    out, inputs, proc = bad_batch
    lines = proc.stderr.splitlines()
    statuses = {t["name"]: t for t in read_json(out / "batch.json")["trials"]}
    for name in ("trunc50", "trunc90"):
        trial = statuses[name]
        assert trial["status"] == "done"
        stopped = [w for w in trial["warnings"] if "decoding stopped at frame" in w]
        assert stopped and str(inputs[name]) in stopped[0]
        n_decoded = int(re.search(r"decoding stopped at frame (\d+)", stopped[0]).group(1))
        assert 0 < n_decoded < 24
        assert list(read_points_csv(out / name / "points.csv")["frame"]) == list(range(n_decoded))
        assert any(line.startswith(f"fishtrack: warning: trial '{name}': ") for line in lines)
    # The partial result is the right one: analysing the intact file's first frames gives the same files.
    n90 = len(read_points_csv(out / "trunc90" / "points.csv"))
    ref = tmp_path / "ref90"
    pipeline.run_analyze(trackable[0], out_dir=ref, make_report=False,
                         selection=SelectionConfig(end=n90 - 1, fps=30.0))
    for name in ("points.csv", "kinematics.csv"):
        assert (out / "trunc90" / name).read_bytes() == (ref / name).read_bytes()
    odd = statuses["oddsize"]
    assert odd["status"] == "done"
    assert any("frame 12 of" in w and "150x110, but frame 0 is 160x120" in w for w in odd["warnings"])
    assert list(read_points_csv(out / "oddsize" / "points.csv")["frame"]) == list(range(12))


def test_batch_trials_are_exactly_what_analyze_writes(bad_batch, trackable, tmp_path):
    out, inputs, _ = bad_batch
    video, good_dir = trackable
    picked = read_points_csv(out / "picked" / "points.csv")
    assert list(picked["frame"]) == list(range(2, 21, 2))            # the manifest's start/end/step
    summary = read_json(out / "picked" / "summary.json")
    assert summary["fps"] == 25.0 and summary["n_frames"] == 10
    assert np.allclose(picked["time_s"], picked["frame"] / 25.0)
    ref = tmp_path / "ref"
    pipeline.run_analyze(video, out_dir=ref, make_report=False,
                         selection=SelectionConfig(start=2, end=20, step=2, fps=25.0),
                         calibration=CalibrationConfig(body_width_m=0.04))
    for name in ("points.csv", "kinematics.csv", "legacy.json", "legacy_data.txt", "points_dlc.csv"):
        assert (out / "picked" / name).read_bytes() == (ref / name).read_bytes(), name
    assert read_json(out / "picked" / "summary.json")["px_per_m"] == read_json(ref / "summary.json")["px_per_m"]
    assert read_json(out / "good" / "summary.json")["px_per_m"] == read_json(good_dir / "summary.json")["px_per_m"]


@pytest.mark.parametrize("region", ["header", "frames"])
def test_random_byte_corruption_never_crashes_or_lies(small_video, tmp_path, region):
    """30 seeded corruptions of the header and 30 of the frame data (1-8 random bytes each),
    decoded in the batch's worker processes: each ends in a one-line VideoError naming the
    file, or in frames identical to the intact file's up to the first damaged frame, with
    a warning whenever frames are missing."""
    data = small_video.read_bytes()
    original = _hashes(small_video)
    by_chunk = _libjpeg_hashes(small_video)  # the same intact frames, as the reader decodes them by chunk
    chunks = _frame_chunks(data)
    assert len(chunks) == len(original) == 16
    header_end = data.index(b"JUNK") if b"JUNK" in data else chunks[0][0]
    lo, hi = (0, header_end) if region == "header" else (chunks[0][0], chunks[-1][1])
    variants = {}
    for seed in range(30):
        rng = np.random.default_rng(1000 * (region == "frames") + seed)
        damaged = bytearray(data)
        positions = rng.integers(lo, hi, size=int(rng.integers(1, 9)))
        for pos in positions:
            damaged[pos] = (damaged[pos] + int(rng.integers(1, 256))) % 256  # always a change
        path = tmp_path / f"{region}{seed:02d}.avi"
        path.write_bytes(bytes(damaged))
        # the first frame whose chunk ends after the first changed byte (a byte between two
        # chunks, in a chunk's header, hits the next frame)
        first_hit = next((k for k, (_, b) in enumerate(chunks) if positions.min() < b), None) \
            if region == "frames" else None
        variants[path.stem] = (path, first_hit)

    trials = batch.plan_trials([p for p, _ in variants.values()])
    results = batch.run_trials(trials, tmp_path / "out", workers=2, timeout_s=60, analyze=decode_only_analyze)
    outcomes = {"error": 0, "complete": 0, "partial": 0}
    silent = 0  # files with a frame decoded differently from the intact one and not flagged damaged
    for result in results:
        path, first_hit = variants[result.name]
        if result.status == "failed":
            outcomes["error"] += 1
            assert result.traceback is None, result.error          # a VideoError, not a library exception
            assert "worker process died" not in result.error
            assert f"'{path}'" in result.error and "\n" not in result.error
            continue
        record = read_json(Path(result.trial_dir) / "decoded.json")
        decoded = record["frames"]
        if record["fps"] != 30.0:                                    # a damaged rate is never silent
            assert any(f"'{path}'" in w and ("frames/s" in w or "frame rates" in w) for w in result.warnings), \
                (record["fps"], result.warnings)
        indices = [i for i, _, _ in decoded]
        assert indices == list(range(len(indices))) and 1 <= len(indices) <= 16
        # a frame is right when it is the intact frame, decoded by FFmpeg or (after a damaged
        # frame, where the reader goes on by chunk) by libjpeg
        right = [{original[i], by_chunk[i]} for i in indices]
        assert {tuple(shape) for _, _, shape in decoded} == {(48, 64, 3)}
        hashes = [h for _, h, _ in decoded]
        intact_until = len(indices) if first_hit is None else min(first_hit, len(indices))
        if region == "header" and len(indices) == 16:
            assert all(h in r for h, r in zip(hashes, right))       # frame data untouched: frames exact
        assert all(h in r for h, r in zip(hashes[:intact_until], right[:intact_until]))
        # a frame decoded differently from the intact file's is flagged damaged, never silent
        wrong = [i for i, h in enumerate(hashes) if h not in right[i]]
        silent += bool(set(wrong) - set(record["damaged"]))
        if len(indices) < 16:
            outcomes["partial"] += 1
            assert any(f"'{path}'" in w and "stopped" in w for w in result.warnings), result.warnings
        else:
            outcomes["complete"] += 1
    assert sum(outcomes.values()) == 30
    # Damage to a frame's JPEG is flagged when it breaks the marker structure or puts the
    # Huffman stream out of step (tests/test_damaged_frames.py), when the frame's
    # quantisation or Huffman tables alone differ from those the clip keeps and from its
    # neighbours', or when its DC coefficients are shifted from one block on against its
    # neighbours'. After a damaged frame the reader goes on by chunk, so no frame is
    # shifted and every file is read to its end (FFmpeg stopped at some, and in 3 files
    # every frame after a damaged one came one early). 5 of the 30 files still have an
    # unflagged frame that differs from the intact one (a ratchet: it may only shrink):
    # one 8x8 block's AC coefficient changed in step with the code stream, which decodes to
    # plausible pixels. 5 with opencv 5.1's encoder and decoder, 9 with 4.11's (the oldest
    # the suite runs on; one of them a whole frame's brightness shifted, which a DC check
    # cannot tell from flicker). Before 0.5.0: 9 / 12; before 0.4.0: 14-16.
    limit = 5 if int(cv2.__version__.split(".")[0]) >= 5 else 9
    assert region == "header" or silent <= limit, silent


def test_one_line_errors_for_unreadable_videos_on_the_command_line(tmp_path):
    (tmp_path / "zero.avi").write_bytes(b"")
    (tmp_path / "notes.avi").write_text("hello\n")
    proc = run_cli("info", tmp_path / "zero.avi")
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr == (f"fishtrack info: error: '{tmp_path / 'zero.avi'}' is empty (0 bytes); "
                           "expected a video file\n")
    proc = run_cli("info", tmp_path / "notes.avi")
    assert proc.returncode == 1
    assert proc.stderr.startswith(f"fishtrack info: error: '{tmp_path / 'notes.avi'}' is not a video")
    assert proc.stderr.count("\n") == 1


# == points tables =================================================================================
def _points_variants(good: pd.DataFrame) -> dict:
    text = good.to_csv(index=False)
    header = text.splitlines(True)[0]
    wrong = good.copy()
    wrong.loc[5, "head_x_px"] = "12,5px"
    dup = pd.concat([good.iloc[:6], good.iloc[5:]])
    return {
        "missing_column": (good.drop(columns=["tail_x_px"]).to_csv(index=False),
                           r"'{p}' lacks column\(s\) \['tail_x_px'\]; expected at least \['frame'"),
        "wrong_type": (wrong.to_csv(index=False),
                       r"'{p}' column 'head_x_px' row 7: expected a number, but got '12,5px'"),
        "duplicate_frame": (dup.to_csv(index=False), r"'{p}' has duplicate frame 5; expected one row per frame"),
        "extra_header": (header + text, r"'{p}' column 'frame' row 2: expected a number, but got 'frame'"),
        "empty": ("", r"'{p}' is empty; expected a CSV with a header row"),
        "header_only": (header, r"'{p}' has no rows; expected one row per frame"),
        "fractional_frame": (good.assign(frame=good["frame"].astype(float) + 0.5).to_csv(index=False),
                             r"'{p}' column 'frame' row 2: expected a non-negative whole frame index, but got '0.5'"),
        "all_nan_head": (good.assign(head_x_px="").to_csv(index=False),
                         r"'{p}': the head point is missing \(NaN\) in every one of the 24 frames"),
    }


@pytest.fixture(scope="module")
def good_points(trackable):
    _, out = trackable
    return pd.read_csv(out / "points.csv", dtype=str, keep_default_na=False)


@pytest.mark.parametrize("case", ["missing_column", "wrong_type", "duplicate_frame", "extra_header", "empty",
                                  "header_only", "fractional_frame", "all_nan_head"])
def test_bad_points_csv_is_one_line_naming_the_file(good_points, tmp_path, case):
    text, pattern = _points_variants(good_points)[case]
    path = tmp_path / f"{case}.csv"
    path.write_text(text)
    code, lines = in_process_cli(["analyze", "--points", path, "--fps", "30", "--out", tmp_path / "o", "--no-report"])
    assert code == 1
    assert re.search(pattern.format(p=re.escape(str(path))), one_error(lines, "analyze"))
    assert not (tmp_path / "o").exists()                            # nothing half-written


def test_points_with_gaps_inf_and_unsorted_rows_give_the_correct_result_with_warnings(good_points, trackable,
                                                                                      tmp_path):
    _, good_dir = trackable
    code, _ = in_process_cli(["analyze", "--points", good_dir / "points.csv", "--fps", "30", "--out",
                              tmp_path / "s", "--no-report"])
    assert code == 0
    ref = pd.read_csv(tmp_path / "s" / "kinematics.csv")

    unsorted = tmp_path / "unsorted.csv"
    good_points.iloc[::-1].to_csv(unsorted, index=False)
    code, lines = in_process_cli(["analyze", "--points", unsorted, "--fps", "30", "--out", tmp_path / "u",
                                  "--no-report"])
    assert code == 0 and any("frames were not in order; sorted by frame" in line for line in lines)
    assert_clean_stderr(lines)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "u" / "kinematics.csv"), ref)

    gaps = good_points.copy()
    gaps.loc[7:9, ["tail_x_px", "tail_y_px"]] = ""                 # three frames without a tail
    gaps.loc[15, "mid_y_px"] = "inf"                                # and one infinite value
    path = tmp_path / "gaps.csv"
    gaps.to_csv(path, index=False)
    code, lines = in_process_cli(["analyze", "--points", path, "--fps", "30", "--out", tmp_path / "g",
                                  "--no-report"])
    assert code == 0
    assert_clean_stderr(lines)
    assert any(f"'{path}' column 'mid_y_px': 1 infinite value(s) treated as missing (NaN)" in line for line in lines)
    summary = read_json(tmp_path / "g" / "summary.json")
    assert summary["n_frames"] == 24 and summary["n_frames_missing"] == 4
    points = read_points_csv(tmp_path / "g" / "points.csv")
    assert points.loc[7:9, "tail_x_px"].isna().all() and np.isnan(points.loc[15, "mid_y_px"])
    assert np.allclose(points.loc[:6, "tail_x_px"], good_points.loc[:6, "tail_x_px"].astype(float))


# == settings files ==================================================================================
@pytest.mark.parametrize("text, pattern", [
    ("mass = 0.34\n", r"unknown model parameter 'mass'; did you mean 'mass_kg'"),
    ('mass_kg = "340 g"\n', r"key 'mass_kg' expected unit 'kg', but got 'g'"),
    ('length_m = "10 in"\n', r"key 'length_m' expected unit 'm', but got 'in'"),
    ("mass_kg = -1.0\n", r"mass_kg"),
    ("mass_kg = 0.34\n[extras]\nx = 1\n", r"unknown table \[extras\]"),
    ("mass_kg = \n", r"is not valid TOML"),
])
def test_bad_model_params_toml_is_one_line_naming_file_and_key(tmp_path, text, pattern):
    path = tmp_path / "model.toml"
    path.write_text(text)
    code, lines = in_process_cli(["simulate", "--out", tmp_path / "sim.csv", "--params", path, "--duration", "1"])
    assert code == 1
    line = one_error(lines, "simulate")
    assert f"'{path}'" in line and re.search(pattern, line), line
    assert not (tmp_path / "sim.csv").exists()


def test_bad_manifest_on_the_command_line(trackable, tmp_path):
    video, _ = trackable
    manifest = tmp_path / "trials.toml"
    manifest.write_text(f'[[trial]]\nvideo = "{video}"\nbody_width = 2\n')
    proc = run_cli("batch", "--manifest", manifest, "--out", tmp_path / "out")
    assert proc.returncode == 1
    assert proc.stderr == (f"fishtrack batch: error: '{manifest}' trial 1: unknown key 'body_width'; did you mean "
                           f"'body_width_m'? (lengths are in metres, with '_m' in the name); expected some of: "
                           f"video, name, start, end, step, fps, bias, body_width_m, body_length_m\n")
    assert not (tmp_path / "out").exists()


# == permissions and disk space ==========================================================================
_NO_DAC = ("setpriv", "--inh-caps=-all", "--bounding-set=-dac_override,-dac_read_search")


@pytest.fixture(scope="module")
def no_dac_prefix(tmp_path_factory):
    """A command prefix under which file modes bind even for root, or skip."""
    if shutil.which("setpriv") is None:
        pytest.skip("setpriv (util-linux) is not installed")
    probe = tmp_path_factory.mktemp("probe") / "locked"
    probe.write_text("x")
    probe.chmod(0)
    denied = subprocess.run([*_NO_DAC, "cat", str(probe)], capture_output=True)
    if denied.returncode == 0 or b"Permission denied" not in denied.stderr:
        pytest.skip("cannot drop the capabilities that bypass file modes here")
    return _NO_DAC


_DRIVER = """
import sys
from fishtrack.app.cli import main
for argv in {cases!r}:
    code = main(argv)
    print("EXIT", code, file=sys.stderr, flush=True)
"""


def _run_cases(cases, prefix):
    """Run several CLI invocations in one interpreter (under `prefix`): [(exit code, stderr lines)]."""
    code = _DRIVER.format(cases=[[str(a) for a in argv] for argv in cases])
    proc = subprocess.run([*prefix, sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    results, lines = [], []
    for line in proc.stderr.splitlines():
        if line.startswith("EXIT "):
            results.append((int(line.split()[1]), lines))
            lines = []
        else:
            lines.append(line)
    return results


def test_no_permission_to_read_or_write(no_dac_prefix, trackable, tmp_path):
    video, good_dir = trackable
    locked_video = tmp_path / "locked.avi"
    shutil.copy(video, locked_video)
    locked_video.chmod(0)
    locked_points = tmp_path / "locked.csv"
    shutil.copy(good_dir / "points.csv", locked_points)
    locked_points.chmod(0)
    locked_manifest = tmp_path / "locked.toml"
    locked_manifest.write_text(f'[[trial]]\nvideo = "{video}"\n')
    locked_manifest.chmod(0)
    readonly = tmp_path / "readonly"
    readonly.mkdir()
    readonly.chmod(0o555)
    (info, points, manifest, output) = _run_cases([
        ["info", locked_video],
        ["analyze", "--points", locked_points, "--fps", "30", "--out", tmp_path / "o", "--no-report"],
        ["batch", "--manifest", locked_manifest, "--out", tmp_path / "b"],
        ["analyze", "--points", good_dir / "points.csv", "--fps", "30", "--out", readonly / "o", "--no-report"],
    ], no_dac_prefix)
    assert info == (1, [f"fishtrack info: error: cannot read '{locked_video}': permission denied"])
    assert points == (1, [f"fishtrack analyze: error: cannot read '{locked_points}': permission denied"])
    assert manifest == (1, [f"fishtrack batch: error: cannot read '{locked_manifest}': permission denied"])
    assert output[0] == 1
    line = one_error(output[1], "analyze")
    assert f"'{readonly / 'o'}" in line and "Permission denied" in line
    assert list(readonly.iterdir()) == [] and not (tmp_path / "o").exists() and not (tmp_path / "b").exists()


@pytest.fixture
def tiny_disk(tmp_path):
    """A real 2 MiB tmpfs, or skip when mounting is not allowed."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _fill(mnt: Path, leave_bytes: int):
    free = shutil.disk_usage(mnt).free
    with open(mnt / "filler.bin", "wb") as f:
        f.write(b"\0" * max(0, free - leave_bytes))


def _files(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def test_no_room_to_write_keeps_the_previous_results(trackable, bad_batch, tiny_disk):
    video, good_dir = trackable
    # analyze: each output file is the old one or the new one, never a torn one, and no temp file stays
    out = tiny_disk / "analysis"
    shutil.copytree(good_dir, out)
    before = _files(out)
    _fill(tiny_disk, 1024)
    code, lines = in_process_cli(["analyze", "--points", good_dir / "points.csv", "--fps", "25", "--out", out,
                                  "--no-report"])
    assert code == 1
    line = one_error(lines, "analyze")
    assert re.search(rf"cannot write '{re.escape(str(out))}/\S+': No space left on device", line), line
    after = _files(out)
    assert set(after) == set(before) and not list(out.glob(".*.tmp"))
    for name, content in after.items():                              # old or new: both complete
        if content != before[name] and name == "points.csv":
            assert len(read_points_csv(out / name)) == 24
    (tiny_disk / "filler.bin").unlink()
    shutil.rmtree(out)

    # batch: a complete trial redone with --force on a full disk fails alone; the previous folder stays
    batch_out, inputs, _ = bad_batch
    out = tiny_disk / "batch"
    shutil.copytree(batch_out / "good", out / "good")
    before = _files(out / "good")
    _fill(tiny_disk, 1024)
    code, lines = in_process_cli(["batch", inputs["good"], "--out", out, "--no-report", "--force", "--fps", "30"])
    assert code == 1
    assert_clean_stderr(lines)
    assert any("No space left on device" in line for line in lines), lines
    assert _files(out / "good") == before
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".fishtrack-batch.lock"]


# == the same table and settings faults, in a real separate process ========================================
_MODEL_TOML_CASES = ["mass = 0.34\n", 'mass_kg = "340 g"\n', "mass_kg = -1.0\n", "mass_kg = \n"]


def test_bad_tables_and_settings_in_a_real_process(good_points, tmp_path):
    """Every bad points CSV and model TOML above, run by one ``python`` process through the
    CLI's `main` (real stderr, real exit codes): exit 1 and one error line naming the file."""
    cases, files = [], []
    for name, (text, _pattern) in _points_variants(good_points).items():
        path = tmp_path / f"{name}.csv"
        path.write_text(text)
        files.append(path)
        cases.append(["analyze", "--points", path, "--fps", "30", "--out", tmp_path / f"o_{name}", "--no-report"])
    for i, text in enumerate(_MODEL_TOML_CASES):
        path = tmp_path / f"model{i}.toml"
        path.write_text(text)
        files.append(path)
        cases.append(["simulate", "--out", tmp_path / f"sim{i}.csv", "--params", path, "--duration", "1"])
    results = _run_cases(cases, prefix=())
    assert len(results) == len(cases)
    for (code, lines), argv, path in zip(results, cases, files):
        assert code == 1, (argv, lines)
        assert f"'{path}'" in one_error(lines, argv[0])
    assert not list(tmp_path.glob("o_*")) and not list(tmp_path.glob("sim*.csv"))
