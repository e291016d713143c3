"""Damaged JPEG frames of an MJPG AVI are found, not concealed: FFmpeg decodes a frame whose
entropy-coded data is corrupt without any error (its damage concealed), so the reader
checks each frame's JPEG itself (`fishtrack.video.jpeg_check`) and the tracker gives a
damaged frame NaN points, names it in one warning and lists it in track.json."""
from __future__ import annotations

import hashlib
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from fishtrack.app.track import run_track
from fishtrack.errors import VideoError
from fishtrack.io.tables import read_json, read_points_csv
from fishtrack.video.avi import avi_frame_chunks
from fishtrack.video.jpeg_check import jpeg_problem
from fishtrack.video.reader import open_video

TRACKABLE = ("width_px=160", "height_px=120", "n_frames=24")
SAMPLES = sorted((Path(__file__).resolve().parents[1] / "sample_videos").glob("*.avi"))


def _entropy_range(data: bytes, offset: int, size: int) -> tuple[int, int]:
    """File positions of the entropy-coded data of the JPEG at `offset`: after SOS, before EOI."""
    jpeg = data[offset:offset + size]
    sos = jpeg.index(b"\xff\xda")
    start = sos + 2 + int.from_bytes(jpeg[sos + 2:sos + 4], "big")
    return offset + start, offset + jpeg.rindex(b"\xff\xd9")


def _decode(path):
    """(md5 of each decoded frame, damaged_frames, warnings) or a VideoError's message."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with open_video(path) as v:
                hashes = [hashlib.md5(f.tobytes()).hexdigest() for _, f in v.iter_frames()]
                damaged = dict(v.damaged_frames)
        except VideoError as exc:
            return str(exc)
    return hashes, damaged, [str(w.message) for w in caught]


def _libjpeg_hashes(path):
    """md5 of each frame's chunk decoded by libjpeg (cv2.imdecode, as RGB): how a colour MJPG's
    frames after a damaged one are read (the reader goes on by chunk there)."""
    data = Path(path).read_bytes()
    frames = [cv2.imdecode(np.frombuffer(data[o:o + n], np.uint8), cv2.IMREAD_COLOR) for o, n in avi_frame_chunks(path)]
    return [hashlib.md5(np.ascontiguousarray(f[..., ::-1]).tobytes()).hexdigest() for f in frames]


@pytest.fixture(scope="module")
def seeded(synth_video, tmp_path_factory):
    """The intact video and 30 copies, each with one frame's entropy-coded data damaged:
    1-8 bytes changed (seeds 0-14) or a run of 4-32 bytes zeroed (seeds 15-29)."""
    video = synth_video("straight", seed=4, options=TRACKABLE).path
    data = video.read_bytes()
    chunks = avi_frame_chunks(video)
    assert len(chunks) == 24
    tmp = tmp_path_factory.mktemp("damaged")
    variants = []
    for seed in range(30):
        rng = np.random.default_rng(7000 + seed)
        frame = int(rng.integers(0, 24))
        lo, hi = _entropy_range(data, *chunks[frame])
        damaged = bytearray(data)
        if seed < 15:
            for pos in rng.integers(lo, hi, size=int(rng.integers(1, 9))):
                damaged[pos] = (damaged[pos] + int(rng.integers(1, 256))) % 256  # always a change
        else:
            while damaged == data:  # a run that was zeros already is no corruption
                length = int(rng.integers(4, 33))
                start = int(rng.integers(lo, hi - length))
                damaged[start:start + length] = bytes(length)
        path = tmp / f"seed{seed:02d}.avi"
        path.write_bytes(bytes(damaged))
        variants.append((path, frame))
    return video, variants


def test_intact_frames_pass_the_check(seeded):
    video, _ = seeded
    hashes, damaged, caught = _decode(video)
    assert len(hashes) == 24 and damaged == {} and caught == []


@pytest.mark.parametrize("sample", SAMPLES, ids=lambda p: p.name)
def test_no_false_alarms_on_the_sample_videos(sample):
    with open_video(sample) as v:
        n = sum(1 for _ in v.iter_frames())
        assert n > 0 and v.damaged_frames == {}


def _changed_blocks(a: np.ndarray, b: np.ndarray) -> int:
    """How many 16x16 blocks (the MCUs of 4:2:0 MJPG) of two frames differ."""
    d = np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 0
    h, w = d.shape
    return int(d[:h - h % 16, :w - w % 16].reshape(h // 16, 16, w // 16, 16).any(axis=(1, 3)).sum())


def test_every_seeded_corruption_is_flagged_or_stays_in_one_block(seeded):
    """30 seeded corruptions: each damaged copy is refused with one line, or the damaged
    frame is flagged, or -- the one case no check of the code stream can see -- the
    change left the Huffman stream in step and altered one block's coefficients (seed 7
    here: one 8x8 block, up to 24 grey levels). No other frame ever differs."""
    video, variants = seeded
    original, _, _ = _decode(video)
    by_chunk = _libjpeg_hashes(video)  # the intact frames as read after a damaged one
    outcomes = {"refused": 0, "flagged": 0, "stopped": 0, "in step": 0}
    for path, frame in variants:
        result = _decode(path)
        if isinstance(result, str):
            outcomes["refused"] += 1
            assert f"'{path}'" in result and "\n" not in result
            continue
        hashes, damaged, caught = result
        differs = {i for i, h in enumerate(hashes) if h not in (original[i], by_chunk[i])}
        assert differs <= {frame} and set(damaged) <= {frame}, (path.name, differs, damaged)
        if len(hashes) < 24:
            assert any("stopped" in w for w in caught), caught
        if damaged:
            outcomes["flagged"] += 1
            assert all(reason and "\n" not in reason for reason in damaged.values())
        elif differs:
            with open_video(video) as a, open_video(path) as b:
                assert _changed_blocks(a.read_frame(frame), b.read_frame(frame)) == 1, path.name
            outcomes["in step"] += 1
        else:
            assert len(hashes) <= frame, (path.name, "damage neither flagged nor stopped at")
            outcomes["stopped"] += 1
    # (which seeds land "in step" depends on the encoder's bytes: one with opencv 5.1, none with 4.11)
    assert outcomes["refused"] + outcomes["flagged"] + outcomes["in step"] == 30, outcomes
    assert outcomes["in step"] <= 1 and outcomes["stopped"] == 0, outcomes


def test_damaged_frames_get_nan_points_one_warning_and_a_track_json_entry(seeded, tmp_path):
    video, variants = seeded
    reference = tmp_path / "intact"
    run_track(video, out_dir=reference)
    intact = read_points_csv(reference / "points.csv")
    assert read_json(reference / "track.json")["tracker"]["damaged_frames"] == []
    # two damaged frames in one file: the bytes of both seeded copies
    (path_a, frame_a), (path_b, frame_b) = next(
        (a, b) for a in variants for b in variants if a[1] < b[1] and _decode(a[0])[1] and _decode(b[0])[1])
    data = bytearray(video.read_bytes())
    chunks = avi_frame_chunks(video)
    for path, frame in ((path_a, frame_a), (path_b, frame_b)):
        offset, size = chunks[frame]
        data[offset:offset + size] = path.read_bytes()[offset:offset + size]
    both = tmp_path / "both.avi"
    both.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_track(both, out_dir=tmp_path / "out")
    messages = [str(w.message) for w in caught]
    named = [m for m in messages if "damaged frame" in m]
    assert named == [f"'{both}': 2 damaged frames ({frame_a}, {frame_b}) got NaN points (their compressed "
                     f"data is corrupt; the decoder would have concealed it)"], messages
    assert not any("no fish found" in m for m in messages), messages
    points = read_points_csv(tmp_path / "out" / "points.csv")
    assert read_json(tmp_path / "out" / "track.json")["tracker"]["damaged_frames"] == [frame_a, frame_b]
    assert list(points["frame"]) == list(range(24))
    bad = points["frame"].isin([frame_a, frame_b])
    assert points.loc[bad, ["head_x_px", "mid_x_px", "tail_x_px"]].isna().all().all()
    assert (points.loc[bad, "quality"] == 0).all()
    assert points.loc[~bad, "head_x_px"].notna().all() and intact["head_x_px"].notna().all()


def test_jpeg_structure_checks():
    import cv2

    ok, buf = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (40, 56, 3), np.uint8))
    raw = buf.tobytes()
    assert jpeg_problem(raw) is None
    assert jpeg_problem(raw + b"\0\0\0") is None                      # chunk padding after EOI
    assert jpeg_problem(raw[:-2]) is not None                         # no EOI
    assert jpeg_problem(raw[:len(raw) // 2]) is not None              # cut inside the scan
    assert jpeg_problem(b"\xff\xd9" + raw[2:]) == "no SOI marker at its start"
    assert jpeg_problem(raw[:-2] + b"\x12\x34\xff\xd9") is not None   # bytes left before EOI
    ok, rst = cv2.imencode(".jpg", np.zeros((64, 64, 3), np.uint8), [cv2.IMWRITE_JPEG_RST_INTERVAL, 1])
    rst = bytearray(rst.tobytes())
    assert jpeg_problem(bytes(rst)) is None
    i = rst.index(b"\xff\xd1")
    rst[i + 1] = 0xD3                                                 # RST1 -> RST3: out of sequence
    assert "restart markers out of sequence" in jpeg_problem(bytes(rst))


def _in_step_dc_change(jpeg: bytes) -> bytes | None:
    """A copy of `jpeg` with one bit of its entropy-coded data flipped such that its code
    stream stays well formed (`jpeg_problem`) and libjpeg decodes it to the same luma up
    to some MCU and to luma shifted by one constant from there to the end (a DC
    difference changed in step): found by trying every bit, the shift judged on the
    decoded pixels alone. None if no bit does that."""
    sos = jpeg.index(b"\xff\xda")
    start, end = sos + 2 + int.from_bytes(jpeg[sos + 2:sos + 4], "big"), jpeg.rindex(b"\xff\xd9")
    intact = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE).astype(int)
    h, w = intact.shape
    for pos in range(start, end):
        if jpeg[pos] == 0xFF or jpeg[pos - 1] == 0xFF:  # markers and stuffed bytes stay
            continue
        for bit in range(8):
            changed = bytearray(jpeg)
            changed[pos] ^= 1 << bit
            if changed[pos] == 0xFF:
                continue
            # in step: the code stream's structure still checks (else that check flags it)
            if jpeg_problem(bytes(changed)) is not None:
                continue
            decoded = cv2.imdecode(np.frombuffer(bytes(changed), np.uint8), cv2.IMREAD_GRAYSCALE)
            if decoded is None:
                continue
            diff = decoded.astype(int) - intact
            mcus = [diff[y:y + 16, x:x + 16] for y in range(0, h, 16) for x in range(0, w, 16)]
            first = next((m for m, d in enumerate(mcus) if d.any()), None)
            if first is None or not 1 <= first < len(mcus) - 6 or any(d.any() for d in mcus[:first]):
                continue
            tail = mcus[first + 1:]
            shift = np.median(tail[-1])
            uniform = [abs(np.median(d) - shift) <= 1 and np.abs(d - shift).mean() <= 1 for d in tail]
            if abs(shift) >= 3 and np.mean(uniform) >= 0.9:
                return bytes(changed)
    return None


def test_a_dc_difference_changed_in_step_is_flagged(synth_video, tmp_path):
    """A bit flipped in a DC difference's value bits keeps the Huffman stream in step, and
    libjpeg and FFmpeg decode the frame without a word: every later block is brighter or
    darker by one constant. The frame is flagged, and no other."""
    video = synth_video("straight", seed=4, options=TRACKABLE).path
    data = bytearray(video.read_bytes())
    offset, size = (int(v) for v in avi_frame_chunks(video)[12])
    changed = _in_step_dc_change(bytes(data[offset:offset + size]))
    assert changed is not None, "no in-step DC change found to test with"
    data[offset:offset + size] = changed
    path = tmp_path / "dc.avi"
    path.write_bytes(bytes(data))
    with open_video(path) as v:
        assert sum(1 for _ in v.iter_frames()) == 24
        assert list(v.damaged_frames) == [12]
        assert "DC coefficients" in v.damaged_frames[12]


def test_no_false_alarm_for_flicker_new_light_or_a_sudden_object(tmp_path):
    """Real changes between frames are not damage: a frame 15 % brighter all over, light
    that brightens the lower half from one frame on, and a dark disc in one frame only."""
    rng = np.random.default_rng(3)
    texture = cv2.GaussianBlur(rng.uniform(60, 200, (120, 160)), (0, 0), 6)
    texture = (texture - texture.mean()) * 3 + 140
    path = tmp_path / "changes.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for k in range(20):
        frame = texture.copy()
        cv2.circle(frame, (30 + 4 * k, 60), 9, 30, -1)  # a fish-like dark disc swimming right
        if k == 8:
            frame *= 1.15
        if k >= 14:
            frame[64:] += 12
        if k == 11:
            cv2.circle(frame, (120, 30), 12, 20, -1)
        writer.write(cv2.cvtColor(np.clip(frame, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR))
    writer.release()
    with open_video(path) as v:
        assert sum(1 for _ in v.iter_frames()) == 20
        assert v.damaged_frames == {}


def test_track_on_the_command_line_says_only_its_own_lines_about_damage(seeded, tmp_path):
    """libjpeg complains about corrupt data on the process's stderr ("Corrupt JPEG data:
    ..."), past Python: the damaged frames are named in fishtrack's one warning line only."""
    _, variants = seeded
    flagged = [path for path, _ in variants if not isinstance(r := _decode(path), str) and r[1]]
    assert len(flagged) >= 3
    for path in flagged[:3]:
        run = subprocess.run([sys.executable, "-m", "fishtrack", "track", path, "--out", tmp_path / path.stem],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        lines = [line for line in run.stderr.splitlines() if line.strip()]
        assert all(line.startswith("fishtrack") for line in lines), (path.name, lines)
        assert sum("damaged frame" in line for line in lines) == 1, lines
