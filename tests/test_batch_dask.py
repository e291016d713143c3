"""`fishtrack batch --scheduler`: the same trial tasks on a real Dask cluster.

The test starts a `distributed.LocalCluster` with two worker processes on 127.0.0.1 and
hands its address to the batch, as a user would hand the address of the department's
scheduler.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fishtrack.app import batch, pipeline
from fishtrack.config import SelectionConfig
from fishtrack.errors import UsageError
from fishtrack.io.tables import read_json, read_points_csv, write_json
from fishtrack.video.reader import open_video, write_video

# fishtrack imports Dask only when a batch is given --scheduler, so the imports above work
# without it; the whole module is skipped when it is missing.
distributed = pytest.importorskip("distributed")


def dask_frames_analyze(video, *, out_dir, selection, calibration, bias, make_report, trial_name, progress):
    """A stand-in analysis recording the frames decoded and which worker process did it."""
    import os

    with open_video(video, fps=selection.fps) as v:
        frames = [int(i) for i, _ in v.iter_frames(start=selection.start, end=selection.end, step=selection.step)]
    write_json({"frames": frames, "bias": bias, "pid": os.getpid()}, Path(out_dir) / "summary.json")


def dask_sleeping_analyze(video, **kwargs):
    """Never finishes for a video named hang*: a loop of short C calls, like decoding frame after frame."""
    if Path(video).name.startswith("hang"):
        started = time.monotonic()
        while time.monotonic() - started < 120:
            time.sleep(0.02)
    dask_frames_analyze(video, **kwargs)


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as local_cluster:
        yield local_cluster


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dask_videos")
    paths = []
    for k in range(4):
        frames = [np.full((48, 64, 3), 60 + 30 * k, np.uint8) for _ in range(8 + k)]
        paths.append(write_video(folder / f"d{k}.avi", frames, fps=20.0, codec="mjpg"))
    return paths


def test_batch_on_a_dask_cluster_runs_the_real_analysis_and_lists_the_failure(cluster, synth_video, tmp_path):
    video = synth_video("straight", seed=5, options=("width_px=160", "height_px=120", "n_frames=16")).path
    good = tmp_path / "good.avi"
    good.write_bytes(Path(video).read_bytes())
    bad = tmp_path / "empty.avi"
    bad.write_bytes(b"")
    manifest = tmp_path / "m.toml"
    manifest.write_text(f'[[trial]]\nvideo = "{good}"\nstart = 1\nstep = 2\nfps = 25.0\n')
    out = tmp_path / "out"
    n_failed = pipeline.run_batch([good, bad], out_dir=out, scheduler=cluster.scheduler_address,
                                  manifest=manifest, make_report=False)
    assert n_failed == 1
    points = read_points_csv(out / "good" / "points.csv")
    assert list(points["frame"]) == list(range(1, 16, 2))
    assert read_json(out / "good" / "summary.json")["fps"] == 25.0
    # exactly what analyze writes on this machine
    ref = tmp_path / "ref"
    pipeline.run_analyze(good, out_dir=ref, make_report=False, selection=SelectionConfig(start=1, step=2, fps=25.0))
    for name in ("points.csv", "kinematics.csv"):
        assert (out / "good" / name).read_bytes() == (ref / name).read_bytes()
    failures = read_json(out / "failures.json")
    assert failures == [{"trial": "empty", "video": str(bad),
                         "error": f"'{bad}' is empty (0 bytes); expected a video file"}]
    assert (out / "summary.html").exists()
    # a rerun from the command line, on the same cluster, skips what is complete
    proc = subprocess.run([sys.executable, "-m", "fishtrack", "batch", str(good), "--out", str(out), "--manifest",
                           str(manifest), "--no-report", "--scheduler", cluster.scheduler_address],
                          capture_output=True, text=True, timeout=120)
    # no progress bar off a terminal; stdout says where the batch's record is
    assert (proc.returncode, proc.stderr) == (0, "")
    assert str(out / "batch.json") in proc.stdout
    assert [t["status"] for t in read_json(out / "batch.json")["trials"]] == ["skipped"]


def test_trials_run_in_the_clusters_worker_processes(cluster, videos, tmp_path):
    with distributed.Client(cluster.scheduler_address) as client:
        worker_pids = set(client.run(lambda: __import__("os").getpid()).values())
    out = tmp_path / "out"
    trials = batch.plan_trials(videos)
    results = batch.run_trials(trials, out, scheduler=cluster.scheduler_address, analyze=dask_frames_analyze)
    assert [r.status for r in results] == ["done"] * 4
    pids = {read_json(out / t.name / "summary.json")["pid"] for t in trials}
    assert pids <= worker_pids and len(worker_pids) == 2


def test_a_hanging_trial_on_dask_hits_its_deadline(cluster, videos, tmp_path):
    hang = tmp_path / "hang.avi"
    hang.write_bytes(Path(videos[0]).read_bytes())
    results = batch.run_trials(batch.plan_trials([hang, videos[2]]), tmp_path / "out",
                               scheduler=cluster.scheduler_address, timeout_s=1.0, analyze=dask_sleeping_analyze)
    assert results[0].status == "failed" and "gave up after 1 s" in results[0].error
    assert results[1].status == "done"


def test_bad_scheduler_address_is_a_usage_error(videos, tmp_path):
    with pytest.raises(UsageError,
                       match=r"--scheduler expected an address such as tcp://HOST:8786, but got 'localhost'"):
        batch.run_trials(batch.plan_trials(videos[:1]), tmp_path, scheduler="localhost")


def test_missing_dask_names_the_pip_install(videos, tmp_path):
    code = ("import sys; sys.modules['distributed'] = None\n"
            "from fishtrack.app.cli import main\n"
            f"sys.exit(main(['batch', {str(videos[0])!r}, '--out', {str(tmp_path / 'o')!r}, "
            "'--scheduler', 'tcp://127.0.0.1:8786']))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ('fishtrack batch: error: --scheduler needs Dask distributed, which is not '
                                   'installed; run: pip install "fishtrack[dask]"')
