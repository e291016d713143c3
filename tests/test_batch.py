"""`fishtrack batch`: manifests, planning, the local pool, resuming, isolation of faults.

The machinery tests (worker crash, deadlines) replace the analysis by small module-level
functions of this file (`run_trials(analyze=...)` is the public hook for that); the
end-to-end tests run the real `pipeline.run_analyze` through the CLI.
"""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fishtrack.app import batch, pipeline
from fishtrack.app.manifest import read_manifest
from fishtrack.config import CalibrationConfig, SelectionConfig
from fishtrack.errors import ConfigError, UsageError
from fishtrack.io.tables import read_json, write_json
from fishtrack.video.reader import open_video, write_video

TESTS_DIR = Path(__file__).resolve().parent


# -- helpers (module level: the pool's workers import them by name) ---------------------------
def frames_analyze(video, *, out_dir, selection, calibration, bias, make_report, trial_name, progress):
    """A stand-in analysis: records the frames it decoded and the options it got."""
    with open_video(video, fps=selection.fps) as v:
        frames = [int(i) for i, _ in v.iter_frames(start=selection.start, end=selection.end, step=selection.step)]
        fps = v.fps
    write_json({"frames": frames, "fps": fps, "bias": bias, "body_width_m": calibration.body_width_m,
                "trial_name": trial_name, "pid": os.getpid()}, Path(out_dir) / "summary.json")


def chatty_analyze(video, **kwargs):
    """Warns once per frame, each time differently (as a damaged file can)."""
    import warnings

    for i in range(50):
        warnings.warn(f"frame {i}: something odd")
    warnings.warn("frame 0: something odd")                         # a repeat
    frames_analyze(video, **kwargs)


def crashing_analyze(video, **kwargs):
    """Kills its own worker process for a video named crash*, like a segfaulting decoder."""
    if Path(video).name.startswith("crash"):
        os.kill(os.getpid(), signal.SIGKILL)
    frames_analyze(video, **kwargs)


def sleeping_analyze(video, **kwargs):
    """Never finishes on its own for a video named hang* (a Python-level hang)."""
    if Path(video).name.startswith("hang"):
        time.sleep(600)
    frames_analyze(video, **kwargs)


def hungry_analyze(video, **kwargs):
    """Asks for 3 GB for a video named hungry* (as a decoder would for absurd frame sizes)."""
    if Path(video).name.startswith("hungry"):
        np.empty(3 * 2**30, np.uint8)                                # address space only, never touched
    frames_analyze(video, **kwargs)


def stuck_in_stuck_only(video, **kwargs):
    """For a video named stuck*: blocks SIGALRM then sleeps, so only the hard (faulthandler)
    watchdog can end it, as for a decoder that never returns from C code."""
    if Path(video).name.startswith("stuck"):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
        time.sleep(600)
    frames_analyze(video, **kwargs)


def _make_video(path, n_frames=12, value=100, size=(64, 48)):
    width, height = size
    frames = []
    for i in range(n_frames):
        frame = np.full((height, width, 3), value, np.uint8)
        frame[10:20, 4 + 3 * i: 14 + 3 * i] = 20
        frames.append(frame)
    write_video(path, frames, fps=25.0, codec="mjpg")
    return Path(path)


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("batch_videos")
    return [_make_video(folder / f"trial{i}.avi", n_frames=10 + i, value=80 + 20 * i) for i in range(3)]


# -- manifests ------------------------------------------------------------------------------
def test_csv_manifest_types_defaults_and_relative_paths(tmp_path):
    (tmp_path / "m.csv").write_text(
        "video,name,start,end,step,fps,bias,body_width_m\n"
        "a.avi,,2,8,3,30,0.25,0.05\n"
        "sub/b.avi,fast,,,,,,\n"
        "/abs/c.avi,,0,,2,,-0.5,\n"
    )
    entries = read_manifest(tmp_path / "m.csv")
    assert [e.video for e in entries] == [str(tmp_path / "a.avi"), str(tmp_path / "sub/b.avi"), "/abs/c.avi"]
    assert entries[0].options == {"start": 2, "end": 8, "step": 3, "fps": 30.0, "bias": 0.25, "body_width_m": 0.05}
    assert entries[1].options == {"name": "fast"}
    assert entries[2].options == {"start": 0, "step": 2, "bias": -0.5}
    assert isinstance(entries[0].options["start"], int) and isinstance(entries[0].options["fps"], float)


def test_toml_manifest_defaults_are_overridden_per_trial(tmp_path):
    (tmp_path / "m.toml").write_text(
        '[defaults]\nfps = 30\nstep = 2\n\n'
        '[[trial]]\nvideo = "a.avi"\nbias = 0.1\n\n'
        '[[trial]]\nvideo = "b.avi"\nstep = 4\nbody_width_m = 0.0254\n'
    )
    entries = read_manifest(tmp_path / "m.toml")
    assert entries[0].options == {"fps": 30.0, "step": 2, "bias": 0.1}
    assert entries[1].options == {"fps": 30.0, "step": 4, "body_width_m": 0.0254}


@pytest.mark.parametrize("text, match", [
    ("video,body_width\na.avi,0.05\n", r"unknown key 'body_width'; did you mean 'body_width_m'"),
    ("video,colour\na.avi,red\n", r"unknown key 'colour'; expected some of: video, name"),
    ("video,body_width_m\na.avi,50.8\n", r"line 2: 'body_width_m' expected metres .* got '50.8' \(is it in millim"),
    ("video,body_width_m\na.avi,5 cm\n", r"line 2: 'body_width_m' expected a number of metres, but got '5 cm'"),
    ("video,step\na.avi,0\n", r"line 2: 'step' expected a whole number >= 1, but got '0'"),
    ("video,start\na.avi,2.5\n", r"'start' expected a whole frame number, but got '2.5'"),
    ("video,fps\na.avi,-30\n", r"'fps' expected a positive frame rate, but got '-30'"),
    ("video,bias\na.avi,nan\n", r"'bias' expected a finite number, but got 'nan'"),
    ("video,start,end\na.avi,9,3\n", r"'end' 3 is before 'start' 9"),
    ("name,start\nx,1\n", r"has no 'video' column"),
    ("video,name\na.avi,../up\n", r"'name' '../up' is not a usable folder name"),
    ("video\n", r"lists no trials"),
    ("", r"is empty; expected a CSV manifest"),
])
def test_bad_csv_manifest_is_one_clear_error(tmp_path, text, match):
    path = tmp_path / "m.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        read_manifest(path)


@pytest.mark.parametrize("text, match", [
    ('[[trial]]\nvideo = "a.avi"\nbody_length = 0.25\n',
     r"trial 1: unknown key 'body_length'; did you mean 'body_length_m'"),
    ('[[trial]]\nvideo = "a.avi"\nbody_width_m = "2 in"\n',
     r"'body_width_m' expected a number of metres, but got '2 in'"),
    ('[[trial]]\nvideo = "a.avi"\nbody_length_m = 254\n', r"'body_length_m' expected metres between"),
    ('[[trial]]\nvideo = "a.avi"\nstart = true\n', r"'start' expected a number, but got True"),
    ('[[trial]]\nstart = 1\n', r"trial 1: no 'video'"),
    ('[defaults]\nfps = 30\n[[trials]]\nvideo = "a.avi"\n', r"unknown top-level key 'trials'"),
    ('[[trial]]\nvideo = "a.avi"\n[[trial\n', r"is not valid TOML"),
])
def test_bad_toml_manifest_is_one_clear_error(tmp_path, text, match):
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        read_manifest(path)


def test_manifest_of_unknown_type_or_missing(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown manifest type '.yaml'; expected .csv or .toml"):
        read_manifest(tmp_path / "m.yaml")
    with pytest.raises(ConfigError, match=r"no such file: '.*nope.csv'"):
        read_manifest(tmp_path / "nope.csv")


# -- planning -------------------------------------------------------------------------------
def test_plan_applies_manifest_rows_to_matching_videos_only(tmp_path):
    (tmp_path / "m.csv").write_text("video,step,bias,body_width_m\na.avi,4,0.2,0.03\n")
    entries = read_manifest(tmp_path / "m.csv")
    sel = SelectionConfig(start=1, step=2, fps=50.0)
    cal = CalibrationConfig(body_width_m=0.05)
    trials = batch.plan_trials([tmp_path / "a.avi", tmp_path / "b.avi"], manifest=entries, selection=sel,
                               calibration=cal)
    a, b = trials
    assert (a.name, a.selection, a.bias, a.calibration.body_width_m) == ("a", SelectionConfig(1, None, 4, 50.0),
                                                                           0.2, 0.03)
    assert (b.name, b.selection, b.bias, b.calibration.body_width_m) == ("b", sel, None, 0.05)
    # with no VIDEOs the manifest is the list of trials
    assert [t.name for t in batch.plan_trials([], manifest=entries)] == ["a"]


def test_plan_names_and_clashes(tmp_path):
    assert batch.trial_name_for("day1/run 3.avi") == "run_3"
    assert batch.trial_name_for("day1/run3/img_*.tif") == "run3"
    (tmp_path / "frames").mkdir()
    assert batch.trial_name_for(str(tmp_path / "frames")) == "frames"
    with pytest.raises(UsageError, match=r"2 videos would share the trial folder 't1' \('d1/t1.avi' and 'd2/t1.avi'\)"):
        batch.plan_trials(["d1/t1.avi", "d2/t1.avi"])
    with pytest.raises(UsageError, match=r"batch needs VIDEO files, or a --manifest"):
        batch.plan_trials([])
    with pytest.warns(UserWarning, match="is given twice"):
        assert len(batch.plan_trials(["x.avi", "./x.avi"])) == 1


# -- running --------------------------------------------------------------------------------
def test_batch_selects_each_trials_frames_and_isolates_a_bad_file(tmp_path, videos):
    bad = tmp_path / "broken.avi"
    bad.write_text("this is not a video\n")
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"video,start,end,step,bias\n{videos[0]},2,9,3,0.5\n{videos[2]},,,2,\n")
    out = tmp_path / "out"
    n_failed = pipeline.run_batch([*videos, bad], out_dir=out, workers=2, manifest=manifest,
                                  selection=SelectionConfig(fps=50.0), _analyze=frames_analyze)
    assert n_failed == 1
    s0, s1, s2 = (read_json(out / f"trial{i}" / "summary.json") for i in range(3))
    assert s0["frames"] == [2, 5, 8] and s0["bias"] == 0.5 and s0["fps"] == 50.0
    assert s1["frames"] == list(range(11)) and s1["bias"] is None   # 11 frames, command-line options
    assert s2["frames"] == list(range(0, 12, 2))
    failures = read_json(out / "failures.json")
    assert [f["trial"] for f in failures] == ["broken"]
    assert "broken.avi' is not a video" in failures[0]["error"] and "\n" not in failures[0]["error"]
    statuses = {t["name"]: t["status"] for t in read_json(out / "batch.json")["trials"]}
    assert statuses == {"trial0": "done", "trial1": "done", "trial2": "done", "broken": "failed"}
    assert not list(out.glob(".*partial*")) and not (out / "broken").exists()


def test_rerun_skips_complete_trials_and_redoes_changed_ones(tmp_path, videos):
    out = tmp_path / "out"
    src = tmp_path / "v.avi"
    src.write_bytes(videos[0].read_bytes())
    args = dict(out_dir=out, _analyze=frames_analyze)
    assert pipeline.run_batch([src, videos[1]], **args) == 0
    marker = out / "v" / "done.json"
    first_ns = marker.stat().st_mtime_ns
    pid_1 = read_json(out / "trial1" / "summary.json")["pid"]

    assert pipeline.run_batch([src, videos[1]], **args) == 0       # nothing to do
    assert marker.stat().st_mtime_ns == first_ns
    assert {t["status"] for t in read_json(out / "batch.json")["trials"]} == {"skipped"}

    os.utime(src, ns=(time.time_ns() + 5 * 10**9,) * 2)            # the input is now newer
    assert pipeline.run_batch([src, videos[1]], **args) == 0
    statuses = {t["name"]: t["status"] for t in read_json(out / "batch.json")["trials"]}
    assert statuses == {"v": "done", "trial1": "skipped"}
    assert read_json(out / "trial1" / "summary.json")["pid"] == pid_1

    assert pipeline.run_batch([videos[1]], selection=SelectionConfig(step=5), **args) == 0  # options changed
    assert read_json(out / "trial1" / "summary.json")["frames"] == [0, 5, 10]
    assert pipeline.run_batch([videos[1]], selection=SelectionConfig(step=5), force=True, **args) == 0
    assert read_json(out / "batch.json")["trials"][0]["status"] == "done"

    # analysed without its report: not up to date for a batch that makes reports, fine for one that does not
    trial1 = batch.plan_trials([videos[1]], selection=SelectionConfig(step=5))[0]
    assert pipeline.run_batch([videos[1]], selection=SelectionConfig(step=5), make_report=False, force=True,
                              **args) == 0
    assert batch.check_up_to_date(trial1, out, make_report=False) == (True, "complete")
    assert batch.check_up_to_date(trial1, out, make_report=True) == (False, "report missing")

    (out / "trial1" / "summary.json").write_text("{}")            # damaged by hand: redone
    assert batch.check_up_to_date(batch.plan_trials([videos[1]], selection=SelectionConfig(step=5))[0],
                                  out) == (False, "outputs incomplete")


def test_a_worker_that_dies_fails_only_its_own_trial(tmp_path, videos):
    crash = tmp_path / "crash.avi"
    crash.write_bytes(videos[0].read_bytes())
    out = tmp_path / "out"
    trials = batch.plan_trials([videos[0], crash, videos[1], videos[2]])
    results = batch.run_trials(trials, out, workers=2, analyze=crashing_analyze)
    status = {r.name: (r.status, r.error) for r in results}
    assert status["crash"][0] == "failed" and "worker process died" in status["crash"][1]
    assert {status[n][0] for n in ("trial0", "trial1", "trial2")} == {"done"}
    assert read_json(out / "trial2" / "summary.json")["frames"] == list(range(12))
    assert not (out / "crash").exists() and not list(out.glob(".*partial*"))


def test_a_hanging_trial_hits_its_deadline_and_the_rest_finish(tmp_path, videos):
    hang = tmp_path / "hang.avi"
    hang.write_bytes(videos[0].read_bytes())
    results = batch.run_trials(batch.plan_trials([hang, videos[1]]), tmp_path / "out", workers=2,
                               timeout_s=1.0, analyze=sleeping_analyze)
    assert results[0].status == "failed"
    assert results[0].error == (f"'{hang}': gave up after 1 s (the per-trial timeout, --timeout-s); "
                                "the file may be damaged, or longer than expected")
    assert results[1].status == "done"


def test_the_hard_watchdog_kills_a_worker_stuck_past_its_deadline(tmp_path, videos, monkeypatch):
    # SIGALRM is blocked, as in a C call that never returns to Python: only faulthandler's
    # watchdog thread can end it. The grace is shortened through the worker's arguments.
    stuck = tmp_path / "stuck.avi"
    stuck.write_bytes(videos[0].read_bytes())
    results = batch.run_trials(batch.plan_trials([stuck, videos[1]]), tmp_path / "out", workers=1, timeout_s=0.5,
                               analyze=stuck_in_stuck_only, hard_grace_s=0.5)
    assert results[0].status == "failed"
    assert results[0].error == (f"'{stuck}': gave up after 0.5 s (the per-trial timeout, --timeout-s); it was "
                                "stuck inside the decoder, so its worker process was stopped; the file may be damaged")
    assert results[1].status == "done"                               # the trial queued behind it is unharmed
    assert not list((tmp_path / "out").glob(".*partial"))


def test_the_memory_limit_fails_only_the_trial_that_exceeds_it(tmp_path, videos):
    hungry = tmp_path / "hungry.avi"
    hungry.write_bytes(videos[0].read_bytes())
    trials = batch.plan_trials([hungry, videos[1]])
    results = batch.run_trials(trials, tmp_path / "out", workers=2, memory_limit_mb=1500, analyze=hungry_analyze)
    assert results[0].status == "failed"
    assert results[0].error == (f"'{hungry}': out of memory (the worker's limit is --max-memory-mb); "
                                "the file may be damaged, or its frames very large")
    assert results[1].status == "done"
    # without the limit the same request is granted (it is address space, never touched)
    unlimited = batch.run_trials(trials[:1], tmp_path / "out2", memory_limit_mb=0, analyze=hungry_analyze)
    assert unlimited[0].status == "done"


_INTERRUPT_DRIVER = """
import sys
sys.path.insert(0, {tests!r})
import test_batch
from fishtrack.app import pipeline
if __name__ == "__main__":
    try:
        pipeline.run_batch(sys.argv[2:], out_dir=sys.argv[1], workers=2, _analyze=test_batch.sleeping_analyze)
    except KeyboardInterrupt:
        sys.exit(130)
"""


def test_ctrl_c_stops_the_batch_at_once_and_leaves_no_visible_partial_trial(tmp_path, videos):
    sources = []
    for i in range(4):
        path = tmp_path / f"hang{i}.avi"                             # each would sleep for 600 s
        path.write_bytes(videos[0].read_bytes())
        sources.append(str(path))
    out = tmp_path / "out"
    driver = tmp_path / "driver.py"
    driver.write_text(_INTERRUPT_DRIVER.format(tests=str(TESTS_DIR)))
    proc = subprocess.Popen([sys.executable, str(driver), str(out), *sources], stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(out.glob(".hang*.partial"))) < 2:
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)                               # Ctrl-C reaches the batch
        assert proc.wait(timeout=30) == 130                           # not after 600 s, nor 4 x 600 s
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)                       # whatever is left of it
    assert not [p for p in out.iterdir() if not p.name.startswith(".")]


def test_a_trials_warnings_are_kept_once_each_and_capped(tmp_path, videos):
    result = batch.run_trials(batch.plan_trials(videos[:1]), tmp_path / "out", analyze=chatty_analyze)[0]
    assert result.status == "done"
    assert result.warnings == [f"frame {i}: something odd" for i in range(batch.MAX_WARNINGS_PER_TRIAL)] + \
        [f"... and {50 - batch.MAX_WARNINGS_PER_TRIAL} more warning(s)"]


def test_a_second_batch_into_the_same_folder_is_refused(tmp_path, videos):
    from fishtrack.app.manifest import batch_lock
    from fishtrack.errors import OutputError

    out = tmp_path / "out"
    out.mkdir()
    with batch_lock(out):                                             # a batch is running there
        with pytest.raises(OutputError, match=rf"another fishtrack batch \(pid {os.getpid()}\) is writing into "
                                              rf"'{re.escape(str(out))}'; wait for it to finish"):
            batch.run_trials(batch.plan_trials(videos[:1]), out, analyze=frames_analyze)
    assert batch.run_trials(batch.plan_trials(videos[:1]), out, analyze=frames_analyze)[0].status == "done"


@pytest.mark.parametrize("argv, message", [
    ([], "batch needs VIDEO files, or a --manifest listing them"),
    (["x.avi", "--workers", "0"], "--workers must be a whole number >= 1, but got 0"),
    (["x.avi", "--timeout-s", "-5"], "--timeout-s must be >= 0 seconds (0: none), but got -5.0"),
    (["x.avi", "--scheduler", "head-node:8786"],
     "--scheduler expected an address such as tcp://HOST:8786, but got 'head-node:8786'"),
])
def test_bad_batch_usage_is_one_line_exit_2(tmp_path, capsys, argv, message):
    from fishtrack.app.cli import main

    assert main(["batch", *argv, "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == f"fishtrack batch: error: {message}\n"
    assert not (tmp_path / "out").exists()


def test_bad_workers_and_timeout_options():
    with pytest.raises(UsageError, match=r"--workers must be a whole number >= 1, but got 0"):
        batch.run_trials([], "unused", workers=0)
    with pytest.raises(UsageError, match=r"--timeout-s must be >= 0 seconds"):
        batch.run_trials([], "unused", timeout_s=-1)


# -- killed half-way, then rerun (the real analysis, through the command line) -----------------
def _run_on_a_terminal(cmd, timeout=240):
    """Run `cmd` with its stdout and stderr on a pseudo-terminal; (exit code, what it printed)."""
    import fcntl
    import pty
    import select
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a 100-column terminal
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave)
    os.close(slave)
    chunks, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.5)
        if ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the terminal's other side closed
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    os.close(master)
    return proc.wait(timeout=30), b"".join(chunks).decode(errors="replace")


def test_killed_batch_leaves_no_partial_trial_and_a_rerun_finishes_it(synth_video, tmp_path):
    video = synth_video("straight", seed=4, options=("width_px=160", "height_px=120", "n_frames=12")).path
    sources = []
    for i in range(4):
        path = tmp_path / f"k{i}.avi"
        shutil.copy(video, path)
        sources.append(str(path))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "fishtrack", "batch", *sources, "--out", str(out), "--no-report"]
    proc = subprocess.Popen([*cmd, "--workers", "1"], start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("k*/done.json")) and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)                             # the batch and its workers, mid-way
    _, stderr = proc.communicate()
    assert stderr == b""                                             # no terminal: no progress bar
    done_before = {p.parent.name: p.stat().st_mtime_ns for p in out.glob("k*/done.json")}
    assert 1 <= len(done_before) < 4
    for trial_dir in out.glob("k*"):                                 # a visible trial folder is complete
        marker = read_json(trial_dir / "done.json")
        assert set(marker["files"]) == {"points.csv", "kinematics.csv", "summary.json", "legacy.json",
                                        "legacy_data.txt", "points_dlc.csv", "midlines.csv"}

    code, printed = _run_on_a_terminal([*cmd, "--workers", "2"])    # rerun, on a terminal
    assert code == 0, printed
    assert "trials:" in printed and "4/4" in printed                 # the tqdm bar
    for name in done_before:
        assert f"{name}: skipped (complete and up to date" in printed
    for name in {f"k{i}" for i in range(4)} - set(done_before):
        assert re.search(rf"{name}: done in \d+\.\d s", printed)
    statuses = {t["name"]: t["status"] for t in read_json(out / "batch.json")["trials"]}
    assert {n for n, s in statuses.items() if s == "skipped"} == set(done_before)
    for i in range(4):
        summary = read_json(out / f"k{i}" / "summary.json")
        assert summary["n_frames"] == 12 and summary["fps"] == 30.0
    assert {p.parent.name: p.stat().st_mtime_ns for p in out.glob("k*/done.json")
            if p.parent.name in done_before} == done_before
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".fishtrack-batch.lock"]
