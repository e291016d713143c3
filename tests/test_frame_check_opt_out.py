"""``fishtrack track --no-frame-check``: MJPG frames are not checked, so a damaged frame is
tracked from FFmpeg's concealed picture instead of being flagged (track.json says which)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.video.avi import avi_frame_chunks
from fishtrack.video.jpeg_check import jpeg_problem

ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
DAMAGED_FRAME = 40


def _damaged_copy(video: Path, out: Path) -> Path:
    """`video` with 8 bytes of frame DAMAGED_FRAME's entropy-coded data replaced, near its
    end (the bottom rows of the picture, well below the fish): the first seeded random
    bytes that the frame check flags (some damage decodes as a valid stream)."""
    data = bytearray(video.read_bytes())
    offset, size = (int(v) for v in avi_frame_chunks(video)[DAMAGED_FRAME])
    jpeg = bytes(data[offset:offset + size])
    sos = jpeg.index(b"\xff\xda")
    scan_start = sos + 2 + int.from_bytes(jpeg[sos + 2:sos + 4], "big")
    at = scan_start + int(0.97 * (jpeg.rindex(b"\xff\xd9") - scan_start))
    for seed in range(50):
        damaged = bytearray(jpeg)
        damaged[at:at + 8] = np.random.default_rng(seed).integers(0, 255, 8, dtype=np.uint8).tobytes()
        if jpeg_problem(bytes(damaged)):
            break
    data[offset:offset + size] = damaged
    out.write_bytes(bytes(data))
    return out


def _track(video, out, *flags):
    run = subprocess.run([sys.executable, "-m", "fishtrack", "track", str(video), "--out", str(out), "-q", *flags],
                         env=ENV, capture_output=True, text=True, check=True)
    return pd.read_csv(out / "points.csv"), json.loads((out / "track.json").read_text())["tracker"], run.stderr


def test_no_frame_check_tracks_a_damaged_frame_unflagged(straight_video, tmp_path):
    video = _damaged_copy(straight_video.path, tmp_path / "damaged.avi")
    checked, checked_diag, checked_err = _track(video, tmp_path / "checked")
    assert checked_diag["damaged_frames"] == [DAMAGED_FRAME] and checked_diag["frame_check"] is True
    assert np.isnan(checked.loc[DAMAGED_FRAME, "head_x_px"]) and "damaged frame" in checked_err
    unchecked, unchecked_diag, unchecked_err = _track(video, tmp_path / "unchecked", "--no-frame-check")
    assert unchecked_diag["frame_check"] is False and not unchecked_diag.get("damaged_frames")
    assert np.isfinite(unchecked.loc[DAMAGED_FRAME, "head_x_px"]) and "damaged frame" not in unchecked_err
