"""`fishtrack track` checkpoints: killed (SIGKILL) and started again, it gives the points of an
uninterrupted run, byte for byte; a checkpoint of another video or other options is refused.

Real subprocesses on a real MJPG AVI from `fishtrack.synth`; a run is killed once its
checkpoint (polled on disk) has passed a given share of the frames.
"""
from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.io.checkpoint import Checkpoint

N_FRAMES = 2000
EVERY = 50  # frames between checkpoints in these runs
# a fish circling in a small frame, in view throughout, on a noisy background
SCENE = [f"n_frames={N_FRAMES}", "width_px=160", "height_px=120", "px_per_m=200", "path=arc",
         "turn_radius_m=0.12", "speed_m_per_s=0.05", "noise_std=2", "start_x_px=80", "start_y_px=90",
         "heading0_deg=0"]
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}


@pytest.fixture(scope="module")
def long_clip(synth_video):
    return synth_video("straight", options=SCENE).path


def _track_cmd(video, out, *extra):
    return [sys.executable, "-m", "fishtrack", "track", str(video), "--out", str(out), "-q", *extra]


def _done_frames(out: Path) -> int:
    """Frames the checkpoint on disk counts as done (0: none yet)."""
    try:
        with open(out / "track.checkpoint" / "state.pkl", "rb") as f:
            return pickle.load(f)["n_parts"] * EVERY
    except (FileNotFoundError, EOFError):
        return 0


def _kill_when_done(cmd, out: Path, n_done: int, limit_s: float = 120.0) -> None:
    """Run `cmd`; SIGKILL it as soon as its checkpoint counts `n_done` frames."""
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    try:
        while _done_frames(out) < n_done:
            assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read()!r}"
            assert time.monotonic() - t0 < limit_s, "no checkpoint came"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "points.csv").exists()


def _config_file(tmp_path, background: str) -> list[str]:
    path = tmp_path / f"{background}.toml"
    path.write_text(f'[track]\nbackground = "{background}"\n')
    return ["--config", str(path)]


@pytest.mark.slow
@pytest.mark.parametrize("background", ["clip", "warmup"])
def test_a_run_killed_at_30_and_70_percent_resumes_to_the_uninterrupted_points(long_clip, tmp_path, background):
    options = _config_file(tmp_path, background)
    whole = tmp_path / "whole"
    subprocess.run(_track_cmd(long_clip, whole, "--checkpoint-every", "0", *options), env=ENV, check=True)
    out = tmp_path / "killed"
    cmd = _track_cmd(long_clip, out, "--checkpoint-every", str(EVERY), *options)
    _kill_when_done(cmd, out, int(0.3 * N_FRAMES))
    _kill_when_done(cmd, out, int(0.7 * N_FRAMES))
    # the parts on disk join up: every frame once, in order, from the first
    parts, _ = Checkpoint(out / "track.checkpoint", {}).load()
    frames = np.concatenate([p["frames"] for p in parts])
    assert np.array_equal(frames, np.arange(len(frames))) and len(frames) >= 0.7 * N_FRAMES
    subprocess.run(cmd, env=ENV, check=True)
    assert (out / "points.csv").read_bytes() == (whole / "points.csv").read_bytes()
    tracker = json.loads((out / "track.json").read_text())["tracker"]
    assert tracker["resumed_from_frame"] >= 0.7 * N_FRAMES
    assert tracker["n_frames"] == N_FRAMES and tracker["n_frames_missing"] < 0.05 * N_FRAMES
    assert not (out / "track.checkpoint").exists()


def _foreign_checkpoint(video, out, *, selection=SelectionConfig(), config=TrackConfig()) -> bytes:
    """A checkpoint in `out` saved by a run with these options; its state file's bytes."""
    from fishtrack.app.track import track_checkpoint

    checkpoint = track_checkpoint(video, out, selection=selection, config=config, field=None)
    checkpoint.save({"frames": np.arange(3)}, {"next_frame": 3})
    return (out / "track.checkpoint" / "state.pkl").read_bytes()


@pytest.mark.parametrize("made_with, differs", [
    ({"selection": SelectionConfig(step=2)}, "selection.step"),
    ({"config": TrackConfig(flip_cost=20.0)}, "track.flip_cost"),
])
def test_a_checkpoint_of_other_options_is_refused_and_kept(straight_video, tmp_path, made_with, differs):
    out = tmp_path / "out"
    saved = _foreign_checkpoint(straight_video.path, out, **made_with)
    run = subprocess.run(_track_cmd(straight_video.path, out), env=ENV, capture_output=True, text=True)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and differs in lines[0] and "--no-resume" in lines[0], run.stderr
    assert (out / "track.checkpoint" / "state.pkl").read_bytes() == saved
    assert not (out / "points.csv").exists()


def test_a_checkpoint_of_another_video_is_refused(straight_video, arc_video, tmp_path):
    out = tmp_path / "out"
    _foreign_checkpoint(arc_video.path, out)
    run = subprocess.run(_track_cmd(straight_video.path, out), env=ENV, capture_output=True, text=True)
    assert run.returncode == 2 and "video." in run.stderr and len(run.stderr.strip().splitlines()) == 1


def test_no_resume_deletes_the_checkpoint_and_starts_again(straight_video, tmp_path):
    out = tmp_path / "out"
    _foreign_checkpoint(straight_video.path, out, selection=SelectionConfig(step=2))
    subprocess.run(_track_cmd(straight_video.path, out, "--no-resume"), env=ENV, check=True)
    points = __import__("pandas").read_csv(out / "points.csv")
    assert points["frame"].tolist() == list(range(straight_video.scene.n_frames))
    assert not (out / "track.checkpoint").exists()


def test_a_negative_checkpoint_interval_is_a_usage_error(straight_video, tmp_path):
    run = subprocess.run(_track_cmd(straight_video.path, tmp_path / "out", "--checkpoint-every", "-5"),
                         env=ENV, capture_output=True, text=True)
    assert run.returncode == 2 and "--checkpoint-every" in run.stderr and "-5" in run.stderr


class _CrashAfter(Checkpoint):
    """A checkpoint store whose run dies (KeyboardInterrupt) right after its `n`-th save."""

    def __init__(self, directory, key, n):
        super().__init__(directory, key)
        self.crash_after = n

    def save(self, part, state):
        super().save(part, state)
        if self.n_parts == self.crash_after:
            raise KeyboardInterrupt


@pytest.fixture(scope="module")
def straight_16_bit(straight_video, tmp_path_factory) -> Path:
    """The straight clip as a folder of 16-bit grey PNGs holding 12-bit data (8-bit levels
    x 12 + 300: the first frame's 99.9th percentile sets a scale that no power of two undoes)."""
    import cv2

    from fishtrack.video.reader import open_video

    folder = tmp_path_factory.mktemp("straight_16_bit")
    with open_video(straight_video.path) as v:
        for k, frame in v.iter_frames():
            grey = cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY) if frame.ndim == 3 else frame
            cv2.imwrite(str(folder / f"frame_{k:04d}.png"), grey.astype(np.uint16) * 12 + 300)
    return folder


@pytest.mark.parametrize("selection, every, crash_after, bits", [
    (SelectionConfig(), 30, 2, 8),  # 90 frames: dies after frame 59, goes on from 60
    (SelectionConfig(), 30, 3, 8),  # dies after the last frame's checkpoint: nothing left to track
    (SelectionConfig(start=3, end=80, step=2), 13, 3, 8),  # on the selection's grid; 3 saves reach its end
    (SelectionConfig(fps=30), 30, 2, 16),  # 16-bit images: the resumed run scales them as the first did
    (SelectionConfig(start=3, end=80, step=2, fps=30), 13, 2, 16),
])
def test_track_clip_goes_on_from_a_checkpoint_exactly(straight_video, straight_16_bit, tmp_path, selection, every,
                                                       crash_after, bits):
    from fishtrack.points.clip import track_clip

    source = straight_video.path if bits == 8 else straight_16_bit
    whole = track_clip(source, selection=selection)
    with pytest.raises(KeyboardInterrupt):
        track_clip(source, selection=selection, checkpoint_every=every,
                   checkpoint=_CrashAfter(tmp_path / "cp", {}, crash_after))
    diag: dict = {}
    resumed = track_clip(source, selection=selection, checkpoint=Checkpoint(tmp_path / "cp", {}),
                         checkpoint_every=every, diagnostics=diag)
    grid = list(range(int(selection.start or 0), int(selection.end or 89) + 1, int(selection.step or 1)))
    assert diag["resumed_from_frame"] == grid[every * crash_after - 1] + int(selection.step or 1)
    assert resumed.equals(whole) and resumed["frame"].tolist() == grid


def test_a_16_bit_image_sequence_is_tracked_on_its_truth(straight_video, straight_16_bit):
    """The background samples are scaled to 8 bits as the frames are (they were not: the
    fish was found in none of the frames)."""
    from fishtrack.points.clip import track_clip

    pts = track_clip(straight_16_bit, selection=SelectionConfig(fps=30)).set_index("frame")
    truth = straight_video.truth.set_index("frame").loc[pts.index]
    for key in ("head", "tail"):
        err_px = np.hypot(pts[f"{key}_x_px"] - truth[f"{key}_x_px"], pts[f"{key}_y_px"] - truth[f"{key}_y_px"])
        assert err_px.notna().all() and err_px.median() < 1.0, (key, err_px.describe())


@pytest.mark.slow
def test_analyze_killed_half_way_resumes_to_the_uninterrupted_outputs(long_clip, tmp_path):
    def analyze(out, *extra):
        return [sys.executable, "-m", "fishtrack", "analyze", str(long_clip), "--out", str(out), "--no-report",
                "-q", *extra]

    subprocess.run(analyze(tmp_path / "whole", "--checkpoint-every", "0"), env=ENV, check=True)
    out = tmp_path / "killed"
    _kill_when_done(analyze(out, "--checkpoint-every", str(EVERY)), out, N_FRAMES // 2)
    subprocess.run(analyze(out, "--checkpoint-every", str(EVERY)), env=ENV, check=True)
    for name in ("points.csv", "kinematics.csv"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
    assert not (out / "track.checkpoint").exists()


def test_a_checkpoint_with_a_part_missing_is_a_one_line_error(straight_video, tmp_path):
    out = tmp_path / "out"
    from fishtrack.app.track import track_checkpoint

    checkpoint = track_checkpoint(straight_video.path, out, selection=SelectionConfig(), config=TrackConfig(),
                                  field=None)
    checkpoint.save({"frames": np.arange(3)}, {"next_frame": 3})
    (out / "track.checkpoint" / "part-00000.npz").unlink()
    run = subprocess.run(_track_cmd(straight_video.path, out), env=ENV, capture_output=True, text=True)
    assert run.returncode == 1 and "part-00000.npz" in run.stderr and "--no-resume" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr


def _chunk_state(out: Path, chunk: int) -> dict:
    """The checkpoint record of chunk `chunk` of a run in chunks ({}: none yet)."""
    try:
        with open(out / "track.checkpoint" / f"chunk-{chunk:02d}" / "state.pkl", "rb") as f:
            return pickle.load(f)
    except (FileNotFoundError, EOFError):
        return {}


def _chunk_saves(out: Path, chunk: int) -> int:
    """Checkpoints the chunk `chunk` of a run in chunks has saved (0: none yet)."""
    return _chunk_state(out, chunk).get("n_parts", 0)


def _last_chunk_done(out: Path) -> bool:
    """Whether the second (last) chunk's checkpoint holds all its frames, to the clip's end."""
    record = _chunk_state(out, 1)
    return bool(record.get("n_parts")) and pickle.loads(record["state"])["next_frame"] >= N_FRAMES


def _kill_group_when(cmd, out: Path, ready, limit_s: float = 180.0) -> bool:
    """Run `cmd` in a session of its own; SIGKILL it (and its chunk processes) as soon as
    ``ready()`` holds. False when the run ended first (then it completed)."""
    proc = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    t0 = time.monotonic()
    try:
        while not ready():
            if proc.poll() is not None:
                assert proc.returncode == 0, proc.stderr.read()
                return False
            assert time.monotonic() - t0 < limit_s, "no checkpoint came"
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "points.csv").exists()
    return True


def _saved_both(out: Path, n_saves: int):
    return lambda: min(_chunk_saves(out, 0), _chunk_saves(out, 1)) >= n_saves


@pytest.mark.slow
def test_a_run_in_two_chunks_killed_three_times_resumes_to_the_uninterrupted_points(long_clip, tmp_path):
    workers = ["--workers", "2"]
    whole = tmp_path / "whole"
    subprocess.run(_track_cmd(long_clip, whole, "--checkpoint-every", "0", *workers), env=ENV, check=True)
    assert json.loads((whole / "track.json").read_text())["tracker"]["workers"] == 2
    out = tmp_path / "killed"
    cmd = _track_cmd(long_clip, out, "--checkpoint-every", str(EVERY), *workers)
    per_chunk = N_FRAMES // 2 // EVERY
    assert _kill_group_when(cmd, out, _saved_both(out, int(0.3 * per_chunk)))
    assert _kill_group_when(cmd, out, _saved_both(out, int(0.7 * per_chunk)))
    # the layout is the run's: one process (or other workers) cannot go on from it
    other = subprocess.run(_track_cmd(long_clip, out, "--checkpoint-every", str(EVERY)), env=ENV,
                           capture_output=True, text=True)
    assert other.returncode == 2 and "--workers 2" in other.stderr and len(other.stderr.strip().splitlines()) == 1
    # killed once more after the last chunk's last save (before the first chunk or the
    # parent is done): that chunk goes on from past the clip's last frame, i.e. nothing left
    # (it had been an error, and the run fell back to one process, from the first frame)
    killed_after_the_last_chunk = _kill_group_when(cmd, out, lambda: _last_chunk_done(out))
    final = subprocess.run(cmd, env=ENV, capture_output=True, text=True) if killed_after_the_last_chunk else None
    assert final is None or (final.returncode == 0 and "processes failed" not in final.stderr), final.stderr
    tracker = json.loads((out / "track.json").read_text())["tracker"]
    assert tracker["workers"] == 2 and tracker["n_frames"] == N_FRAMES
    # the points exactly; the calibrated quality to 1e-5 (docs/reliability.md)
    got, want = (pd.read_csv(d / "points.csv", keep_default_na=True) for d in (out, whole))
    pd.testing.assert_frame_equal(got.drop(columns="quality"), want.drop(columns="quality"), check_exact=True)
    np.testing.assert_allclose(got["quality"], want["quality"], rtol=0, atol=1e-5)
    # each chunk went on from well past its first frame (its own 70 % checkpoint), the
    # last one from past the clip's end
    resumed = tracker["resumed_chunks_from_frames"]
    assert resumed[0] >= 0.6 * N_FRAMES // 2
    assert resumed[1] >= N_FRAMES // 2 + 0.6 * N_FRAMES // 2
    assert resumed[1] == N_FRAMES or not killed_after_the_last_chunk
    assert not (out / "track.checkpoint").exists()


def test_a_chunk_done_before_the_kill_has_no_frames_left(long_clip):
    """The last chunk's end is the stream's (None): its checkpoint past the last frame
    leaves nothing to decode; a checkpoint short of it goes on at its next frame."""
    from fishtrack.points.resume import frames_after
    from fishtrack.video.reader import open_video

    with open_video(long_clip) as v:
        assert list(frames_after(v, N_FRAMES, end=None)) == []
        assert list(frames_after(v, 11, end=10)) == []
        assert [k for k, _ in frames_after(v, N_FRAMES - 3, end=None)] == [N_FRAMES - 3, N_FRAMES - 2, N_FRAMES - 1]
        assert [k for k, _ in frames_after(v, 4, end=9, step=2)] == [4, 6, 8]
