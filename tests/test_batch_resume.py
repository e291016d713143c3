"""`fishtrack batch` killed mid-way through a trial goes on from that trial's tracking
checkpoint, to the outputs of an uninterrupted batch; a checkpoint of other options in a
trial's partial folder is thrown away, never mixed in.

Real subprocesses (SIGKILL of the batch and its workers) on a real MJPG AVI from `fishtrack.synth`.
"""
from __future__ import annotations

import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fishtrack.app import batch
from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.io.tables import read_json

N_FRAMES = 2000  # two of batch's checkpoints (every 1,000 frames, analyze's default)
SCENE = [f"n_frames={N_FRAMES}", "width_px=160", "height_px=120", "px_per_m=200", "path=arc",
         "turn_radius_m=0.12", "speed_m_per_s=0.05", "noise_std=2", "start_x_px=80", "start_y_px=90",
         "heading0_deg=0"]
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}


def _batch_cmd(video, out):
    return [sys.executable, "-m", "fishtrack", "batch", str(video), "--out", str(out), "--no-report",
            "--workers", "1"]


def _saved_parts(state: Path) -> int:
    try:
        with open(state, "rb") as f:
            return pickle.load(f)["n_parts"]
    except (FileNotFoundError, EOFError):
        return 0


@pytest.mark.slow
def test_a_batch_killed_mid_trial_goes_on_from_the_trials_checkpoint(synth_video, tmp_path):
    video = tmp_path / "long.avi"
    shutil.copy(synth_video("straight", options=SCENE).path, video)
    whole = tmp_path / "whole"
    subprocess.run(_batch_cmd(video, whole), env=ENV, check=True, capture_output=True)
    out = tmp_path / "out"
    state = out / ".long.partial" / "track.checkpoint" / "state.pkl"
    proc = subprocess.Popen(_batch_cmd(video, out), env=ENV, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while _saved_parts(state) < 1:
            assert proc.poll() is None and time.monotonic() - t0 < 300, "no checkpoint came"
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the batch and its workers, half-way through the trial
        proc.wait()
    assert not (out / "long").exists() and _saved_parts(state) == 1
    subprocess.run(_batch_cmd(video, out), env=ENV, check=True, capture_output=True)
    trial = read_json(out / "batch.json")["trials"][0]
    assert trial["status"] == "done" and trial["resumed"] is True
    for name in ("points.csv", "kinematics.csv", "midlines.csv"):
        assert (out / "long" / name).read_bytes() == (whole / "long" / name).read_bytes(), name
    assert not (out / "long" / "track.checkpoint").exists() and not (out / ".long.partial").exists()
    assert read_json(whole / "batch.json")["trials"][0]["resumed"] is False


def test_a_checkpoint_of_other_options_in_a_partial_folder_is_thrown_away(straight_video, tmp_path):
    from fishtrack.app.track import track_checkpoint

    out = tmp_path / "out"
    partial = out / f".{Path(straight_video.path).stem}.partial"
    other = track_checkpoint(straight_video.path, partial, selection=SelectionConfig(), config=TrackConfig(),
                             field=None)
    other.key["track"]["flip_cost"] = 1.0  # saved by a run with another tracker option
    other.save({"frames": np.arange(3)}, {"next_frame": 3})
    (partial / "stale.txt").write_text("from the killed run")
    trials = batch.plan_trials([str(straight_video.path)])
    result = batch.run_trials(trials, out, make_report=False)[0]
    assert result.status == "done" and result.resumed is False
    assert read_json(out / trials[0].name / "summary.json")["n_frames"] == straight_video.scene.n_frames
    assert not (out / trials[0].name / "stale.txt").exists()


def test_a_matching_checkpoint_is_kept_and_the_rest_of_the_partial_folder_emptied(straight_video, tmp_path):
    from fishtrack.app.track import CHECKPOINT_DIR, track_checkpoint

    trial = batch.plan_trials([str(straight_video.path)])[0]
    partial = tmp_path / f".{trial.name}.partial"
    checkpoint = track_checkpoint(trial.video, partial, selection=trial.selection, config=TrackConfig(),
                                  field=None)
    checkpoint.save({"frames": np.arange(3)}, {"next_frame": 3})
    (partial / "points.csv").write_text("half")
    assert batch._resumable_dir(partial, trial, 1, default=True) == (True, 1)
    assert sorted(p.name for p in partial.iterdir()) == [CHECKPOINT_DIR]
    # a custom analysis knows nothing of checkpoints: its folder starts empty
    assert batch._resumable_dir(partial, trial, 1, default=False) == (False, 1)
    assert not list(partial.iterdir())
