"""Damaged frames of H.264 and MPEG-4 videos: FFmpeg's own error signals, through PyAV
(`fishtrack.video.av_check`, the ``[av]`` extra), flag them; without PyAV one warning says
such frames are unchecked.

Real files: an MPEG-4 part 2 AVI from OpenCV's writer and an H.264 MP4 from libx264
(through PyAV), really corrupted on disk and decoded by OpenCV's FFmpeg; the truth is the
intact file's decode, frame by frame."""
from __future__ import annotations

import sys
import warnings

import cv2
import numpy as np
import pytest

from fishtrack.app.track import run_track
from fishtrack.errors import VideoError
from fishtrack.io.tables import read_json, read_points_csv
from fishtrack.video.reader import open_video

TRACKABLE = ("width_px=160", "height_px=120", "n_frames=24")


def _scene(n_frames=40, width=160, height=120):
    """RGB frames: a dark disc crossing a noisy light tank (noise: every frame codes differently)."""
    rng = np.random.default_rng(0)
    for t in range(n_frames):
        img = np.full((height, width, 3), 200, np.uint8)
        cv2.circle(img, (20 + 3 * t, height // 2), 10, (30, 30, 30), -1)
        yield cv2.add(img, rng.integers(0, 20, img.shape, dtype=np.uint8))


def _encode(path, codec, frames, fps=30):
    """Write `frames` as MPEG-4 part 2 (OpenCV, AVI) or H.264 (libx264 through PyAV, key frame every 15)."""
    frames = list(frames)
    if codec == "mpeg4":
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, frames[0].shape[1::-1])
        for frame in frames:
            writer.write(np.ascontiguousarray(frame[..., ::-1]))
        writer.release()
        return path
    av = pytest.importorskip("av")
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        stream.options = {"g": "15", "threads": "1"}  # one thread: the same bytes every run
        for frame in frames:
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
        container.mux(stream.encode())
    return path


def _read(path):
    """(frames, damaged_frames, warnings) of `path` as the reader gives them."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_video(path) as v:
            indexed = list(v.iter_frames())
            damaged = dict(v.damaged_frames)
    assert [i for i, _ in indexed] == list(range(len(indexed)))  # frame k = the k-th decoded frame
    return [f for _, f in indexed], damaged, [str(w.message) for w in caught]


def _corrupt(data: bytes, seed: int) -> bytes:
    """1-8 random bytes changed, between 10 % and 90 % of the file (the frame data, not the header or index)."""
    rng = np.random.default_rng(seed)
    damaged = bytearray(data)
    for pos in rng.integers(len(data) // 10, len(data) * 9 // 10, size=int(rng.integers(1, 9))):
        damaged[pos] = (damaged[pos] + int(rng.integers(1, 256))) % 256
    return bytes(damaged)


# (codec, suffix, files of 20 with a frame decoded differently from the intact one and not flagged)
# Measured with PyAV 18.1 (FFmpeg 8.1) beside opencv 5.1 (and 4.11): MPEG-4 12 every run;
# H.264 13-18 over 10 runs, because OpenCV's FFmpeg decodes with several threads and
# conceals a damaged H.264 stream differently from run to run. H.264 and MPEG-4 carry no checksums: a changed
# byte that leaves the bit stream valid decodes in step to other pixels, and FFmpeg neither
# flags nor conceals anything there (a ratchet: it may only shrink).
CODECS = [("mpeg4", ".avi", 12), ("h264", ".mp4", 19)]  # H.264: the largest seen, 18, plus one for the scatter


@pytest.mark.parametrize(("codec", "suffix", "limit"), CODECS)
def test_ffmpeg_flags_damaged_h264_and_mpeg4_frames(tmp_path, codec, suffix, limit):
    pytest.importorskip("av")
    intact = _encode(tmp_path / f"intact{suffix}", codec, _scene())
    truth, damaged, caught = _read(intact)
    assert len(truth) == 40 and damaged == {} and caught == []   # no false alarm on the intact file
    silent = flagged_files = wrong_files = refused = 0
    for seed in range(20):
        path = tmp_path / f"c{seed:02d}{suffix}"
        path.write_bytes(_corrupt(intact.read_bytes(), seed))
        try:
            frames, damaged, _ = _read(path)
        except VideoError as exc:  # refused (e.g. an MP4 index damaged): one line naming the file
            assert f"'{path}'" in str(exc) and "\n" not in str(exc)
            refused += 1
            continue
        wrong = {i for i, f in enumerate(frames) if i >= len(truth) or not np.array_equal(f, truth[i])}
        silent += bool(wrong - set(damaged))
        wrong_files += bool(wrong)
        flagged_files += bool(damaged)
        assert all(isinstance(why, str) and why for why in damaged.values())
    # nearly every corruption changes a frame, and FFmpeg flags a frame in nearly every file
    # (measured over 16 runs: 17-20 files each, held to 15 for the scatter; H.264's varying with OpenCV's threaded
    # concealment); but not every changed frame
    assert wrong_files + refused >= 15 and flagged_files + refused >= 15, (wrong_files, flagged_files, refused)
    assert silent <= limit, silent


def test_damaged_mpeg4_frames_get_nan_points_and_a_track_json_entry(synth_video, tmp_path):
    pytest.importorskip("av")
    with open_video(synth_video("straight", seed=2, options=TRACKABLE).path) as v:
        frames = [f for _, f in v.iter_frames()]
    intact = _encode(tmp_path / "intact.avi", "mpeg4", frames)
    data = bytearray(intact.read_bytes())
    damaged_path = tmp_path / "damaged.avi"
    for seed in range(100):  # the first corruption FFmpeg flags in a frame after the first
        damaged_path.write_bytes(_corrupt(bytes(data), seed))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. a lost packet's timestamp gap
            with open_video(damaged_path) as v:
                n_frames = len(list(v.iter_frames()))
                flagged = sorted(v.damaged_frames)
        if flagged and flagged[0] > 0 and len(flagged) < n_frames:
            break
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_track(damaged_path, out_dir=tmp_path / "out")
    messages = [str(w.message) for w in caught]
    assert sum("damaged frame" in m and f"'{damaged_path}'" in m for m in messages) == 1, messages
    assert read_json(tmp_path / "out" / "track.json")["tracker"]["damaged_frames"] == flagged
    points = read_points_csv(tmp_path / "out" / "points.csv")
    assert list(points["frame"]) == list(range(n_frames))  # 24, or 23 where both decoders lost a packet
    bad = points["frame"].isin(flagged)
    assert points.loc[bad, ["head_x_px", "mid_x_px", "tail_x_px"]].isna().all().all()
    assert (points.loc[bad, "quality"] == 0).all()


def test_without_pyav_one_warning_says_the_frames_are_unchecked(tmp_path, monkeypatch):
    video = _encode(tmp_path / "m.avi", "mpeg4", _scene(n_frames=8))
    monkeypatch.setitem(sys.modules, "av", None)  # PyAV not installed: `import av` raises ImportError
    frames, damaged, caught = _read(video)
    assert len(frames) == 8 and damaged == {}
    assert len(caught) == 1 and caught[0].startswith(f"'{video}': its ")
    assert "frames are not checked for damage" in caught[0]
    assert "fishtrack[av]" in caught[0]
