"""`fishtrack batch --workers N` hands spare processes to long trials (chunked tracking).

The rule (`batch.plan_trial_workers`) is checked on its own; the real analysis runs in a
real pool on synthetic videos and is checked against the one-worker run, against
``fishtrack analyze --workers 2`` and against the synthetic truth. The fault tests use
stand-in analyses that fork their chunk processes exactly as `fishtrack.points.parallel.track_chunked`
does (a fork-context `ProcessPoolExecutor` inside the trial's pool worker) and check that
no chunk process outlives its trial.
"""
from __future__ import annotations

import os
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from truth_checks import n_swaps

from fishtrack.app import batch, pipeline
from fishtrack.io.tables import read_json, read_points_csv, write_json
from fishtrack.video.reader import write_video

XY = ["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px"]
#: The documented seam tolerance of chunked tracking (README, tracking: <= 0.6 px).
SEAM_TOLERANCE_PX = 0.6


# -- stand-in analyses (module level: the pool's workers import them by name) --------------------
def _chunk_sleeps(pid_dir):
    """A chunk that never finishes: records its pid, then sleeps."""
    Path(pid_dir, str(os.getpid())).touch()
    time.sleep(600)


def _chunk_limits(_):
    """A chunk that reports its address-space limit and whether 3 GB can be reserved."""
    import resource

    try:
        np.empty(3 * 2**30, np.uint8)  # address space only, never touched
        granted = True
    except MemoryError:
        granted = False
    return resource.getrlimit(resource.RLIMIT_AS)[0], granted


def chunked_analyze(video, *, out_dir, selection, calibration, bias, make_report, trial_name, progress,
                    workers=1):
    """Forks `workers` chunk processes as `fishtrack.points.parallel.track_chunked` does; by the video's name:
    hang* chunks never finish (the deadline), stuck* also blocks SIGALRM (only the hard
    watchdog can end it), crash* kills its own worker once its chunks run, limit* records
    the chunks' address-space limits."""
    import concurrent.futures
    import multiprocessing

    name = Path(video).name
    pid_dir = Path(video).with_suffix(".pids")
    pid_dir.mkdir(exist_ok=True)
    if name.startswith("stuck"):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
    ctx = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        if name.startswith("limit"):
            limits = list(pool.map(_chunk_limits, range(workers)))
            write_json({"workers": workers, "chunks": limits}, Path(out_dir) / "summary.json")
            return
        futures = [pool.submit(_chunk_sleeps, str(pid_dir)) for _ in range(workers)]
        if name.startswith("crash"):
            while len(list(pid_dir.iterdir())) < workers:
                time.sleep(0.01)
            os.kill(os.getpid(), signal.SIGKILL)
        for future in futures:
            future.result()


def named_analyze(video, *, out_dir, selection, calibration, bias, make_report, trial_name, progress):
    """A stand-in without a ``workers`` parameter: the batch must never pass it one."""
    write_json({"trial_name": trial_name}, Path(out_dir) / "summary.json")


def _alive(pid: int) -> bool:
    """Whether `pid` is a live process (a zombie waiting to be reaped is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _wait_until_dead(pids, limit_s=20.0) -> list:
    """The pids still alive after up to `limit_s` seconds of polling."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


# -- fixtures -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_long(tmp_path_factory):
    """420 frames of 48x32: long enough by its frame count for 2 chunks, trivial to decode."""
    path = tmp_path_factory.mktemp("tiny") / "tiny.avi"
    frames = [np.full((32, 48, 3), 90 + (i % 7), np.uint8) for i in range(420)]
    return write_video(path, frames, fps=25.0, codec="mjpg")


@pytest.fixture(scope="module")
def long_swim(synth_video):
    """A 500-frame straight swim, 320x240, noisy (so the background refresh differs a little after the seam)."""
    return synth_video("straight", seed=21, options=("n_frames=500", "noise_std=2"))


# -- the rule -----------------------------------------------------------------------------------
def test_plan_gives_spare_processes_to_long_trials_only():
    plan = batch.plan_trial_workers
    assert plan(3000, free=2, waiting=[], workers=2) == 2               # alone: both processes
    assert plan(3000, free=4, waiting=[], workers=4) == 4
    assert plan(1000, free=8, waiting=[], workers=8) == 5               # at most one chunk per 200 frames
    assert plan(399, free=2, waiting=[], workers=2) == 1                # too short for two chunks
    assert plan(None, free=2, waiting=[], workers=2) == 1               # frame count unknown
    assert plan(3000, free=1, waiting=[], workers=2) == 1               # never more than are free
    assert plan(3000, free=2, waiting=[3000], workers=2) == 1           # an equal trial waits: one each
    assert plan(3000, free=2, waiting=[100] * 15, workers=2) == 1       # plenty of short work to share
    assert plan(3000, free=2, waiting=[120, 120, 90, 90], workers=2) == 1  # the benchmark's mixed batch
    assert plan(10000, free=2, waiting=[100], workers=2) == 2           # it alone would finish last
    assert plan(3000, free=3, waiting=[100, 100], workers=3) == 2       # spare processes beyond the waiting
    for free in range(1, 5):
        for waiting in ([], [50], [500] * 3, [5000]):
            k = plan(2500, free=free, waiting=waiting, workers=4)
            assert 1 <= k <= free


def test_accepts_workers():
    assert batch.accepts_workers(None) and batch.accepts_workers(chunked_analyze)
    assert not batch.accepts_workers(named_analyze)


# -- the real analysis -------------------------------------------------------------------------


def test_one_long_trial_with_two_workers_is_chunked_like_analyze(long_swim, tmp_path):
    video = tmp_path / "long.avi"
    shutil.copy(long_swim.path, video)
    assert pipeline.run_batch([video], out_dir=tmp_path / "w1", workers=1, make_report=False) == 0
    assert pipeline.run_batch([video], out_dir=tmp_path / "w2", workers=2, make_report=False) == 0
    s1, s2 = (read_json(tmp_path / w / "long" / "summary.json") for w in ("w1", "w2"))
    assert s1["track_workers"] == 1 and s2["track_workers"] == 2          # really chunked in the batch
    assert read_json(tmp_path / "w2" / "batch.json")["trials"][0]["workers"] == 2

    p1, p2 = (read_points_csv(tmp_path / w / "long" / "points.csv") for w in ("w1", "w2"))
    assert p2.frame.tolist() == p1.frame.tolist() == list(range(500))
    a, b = p1[XY].to_numpy(float), p2[XY].to_numpy(float)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))              # the same missing frames
    np.testing.assert_allclose(b, a, rtol=0, atol=SEAM_TOLERANCE_PX, equal_nan=True)
    assert s2["n_frames_missing"] == s1["n_frames_missing"]

    truth = pd.read_csv(long_swim.truth_csv)                             # the truth the synth wrote
    assert n_swaps(p1, truth) == n_swaps(p2, truth) == 0               # the same head / tail identity
    t = truth.set_index("frame").loc[p2.frame]
    err = np.hypot(p2.mid_x_px.values - t.mid_x_px.values, p2.mid_y_px.values - t.mid_y_px.values)
    assert np.nanmedian(err) < 1.5

    # exactly what `fishtrack analyze --workers 2` writes for the trial
    pipeline.run_analyze(video, out_dir=tmp_path / "a2", workers=2, make_report=False, trial_name="long")
    for name in ("points.csv", "kinematics.csv", "legacy_data.txt"):
        assert (tmp_path / "a2" / name).read_bytes() == (tmp_path / "w2" / "long" / name).read_bytes(), name
    assert read_json(tmp_path / "a2" / "summary.json") == s2


def test_a_long_trial_beside_a_short_one_takes_the_spare_process(long_swim, synth_video, tmp_path):
    """3 workers, 1 long + 1 short trial: the long one gets 2 chunks, the short one the third."""
    short = synth_video("straight", seed=22, options=("n_frames=40", "width_px=160", "height_px=120"))
    videos = [tmp_path / "short.avi", tmp_path / "long.avi"]
    shutil.copy(short.path, videos[0])
    shutil.copy(long_swim.path, videos[1])
    assert pipeline.run_batch(videos, out_dir=tmp_path / "out", workers=3, make_report=False) == 0
    given = {t["name"]: t["workers"] for t in read_json(tmp_path / "out" / "batch.json")["trials"]}
    assert given == {"short": 1, "long": 2}
    assert read_json(tmp_path / "out" / "long" / "summary.json")["track_workers"] == 2
    assert read_json(tmp_path / "out" / "short" / "summary.json")["track_workers"] == 1
    p = read_points_csv(tmp_path / "out" / "long" / "points.csv")
    assert p.frame.tolist() == list(range(500)) and n_swaps(p, pd.read_csv(long_swim.truth_csv)) == 0


def test_a_custom_analysis_gets_workers_only_when_it_takes_them(tiny_long, tmp_path):
    video = tmp_path / "limit.avi"
    shutil.copy(tiny_long, video)
    results = batch.run_trials(batch.plan_trials([video]), tmp_path / "a", workers=2, analyze=named_analyze)
    assert results[0].status == "done" and results[0].workers == 1


# -- chunk processes never outlive their trial, and keep the worker's memory limit -------------
def test_chunk_processes_keep_the_workers_memory_limit(tiny_long, tmp_path):
    video = tmp_path / "limit.avi"
    shutil.copy(tiny_long, video)
    results = batch.run_trials(batch.plan_trials([video]), tmp_path / "out", workers=2, memory_limit_mb=1500,
                               analyze=chunked_analyze)
    assert results[0].status == "done", results[0].error
    recorded = read_json(tmp_path / "out" / "limit" / "summary.json")
    assert recorded["workers"] == 2
    assert recorded["chunks"] == [[1500 * 2**20, False]] * 2            # limited, and the 3 GB refused


@pytest.mark.parametrize("name, timeout_s, message", [
    ("hang", 1.0, "gave up after 1 s (the per-trial timeout, --timeout-s)"),
    ("stuck", 0.5, "it was stuck inside the decoder, so its worker process was stopped"),
    ("crash", 60.0, "the worker process died while analysing it"),
])
def test_no_chunk_process_outlives_its_trial(tiny_long, tmp_path, name, timeout_s, message):
    video = tmp_path / f"{name}.avi"
    shutil.copy(tiny_long, video)
    results = batch.run_trials(batch.plan_trials([video]), tmp_path / "out", workers=2, timeout_s=timeout_s,
                               analyze=chunked_analyze, hard_grace_s=0.5)
    assert results[0].status == "failed" and message in results[0].error
    pids = [int(p.name) for p in video.with_suffix(".pids").iterdir()]
    assert len(pids) >= 2                                                # the chunks did run
    assert _wait_until_dead(pids) == []
    assert not list((tmp_path / "out").glob(".*partial"))
