"""The reader's memory-saving paths read the same frames: the AVI index read a block at a
time, and the one-capture-at-a-time seeks of `sample_frames`.

Frame identity is checked by the pixels (`test_video.barcode`: frame k shows the binary
code of k), and the chunk tables against the JPEG markers in the file itself.
"""
import cv2
import numpy as np
import pytest
from test_video import barcode, read_code

from fishtrack.video import avi
from fishtrack.video.reader import open_video

N_FRAMES = 30


@pytest.fixture(scope="module")
def mjpg(tmp_path_factory):
    path = tmp_path_factory.mktemp("memory") / "code.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (128, 64))
    for k in range(N_FRAMES):
        writer.write(np.ascontiguousarray(barcode(k)[..., ::-1]))
    writer.release()
    return path


@pytest.mark.parametrize("block_entries", [1, 7, 65536])
def test_index_read_in_blocks_finds_every_frame_jpeg(mjpg, monkeypatch, block_entries):
    # 7 entries a block: the blocks end inside the index, and the last is a short one
    monkeypatch.setattr(avi, "_BLOCK_ENTRIES", block_entries)
    rows = avi.avi_index_chunks(mjpg)
    assert rows is not None and rows.shape == (N_FRAMES, 2)
    data = mjpg.read_bytes()
    for k, (offset, size) in enumerate(rows.tolist()):
        jpeg = data[offset:offset + size]
        assert jpeg[:2] == b"\xff\xd8" and jpeg.rstrip(b"\x00")[-2:] == b"\xff\xd9", k
        frame = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert read_code(frame) == k
    np.testing.assert_array_equal(rows, avi.avi_video_chunks(mjpg))  # the movi walk finds the same chunks


@pytest.mark.parametrize("grey", [False, True])
def test_frames_read_after_sample_frames_are_in_place(mjpg, grey):
    # colour: sample_frames closes the stream's capture to seek with its own; reading
    # on opens it again from frame 0
    with open_video(mjpg, grey=grey) as v:
        assert read_code(v.read_frame(0)) == 0
        samples = v.sample_frames([3, 11, 20, 27])
        assert [read_code(f) for f in samples] == [3, 11, 20, 27]
        assert [read_code(v.read_frame(k)) for k in range(N_FRAMES)] == list(range(N_FRAMES))
        assert v.damaged_frames == {}
    with open_video(mjpg, grey=grey) as fresh:  # the same pixels as a reader that never sampled
        with open_video(mjpg, grey=grey) as v:
            v.sample_frames([5, 25])
            for k in (0, 1, 17, N_FRAMES - 1):
                np.testing.assert_array_equal(v.read_frame(k), fresh.read_frame(k))
