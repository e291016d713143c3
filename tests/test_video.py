"""Video input: frame accuracy on real encoded files, image sequences, bad input.

Every test video carries its own ground truth: frame k shows the 16-bit binary code of
k as big black / white blocks, which survives JPEG, MPEG-4 and H.264 compression, so
"is this frame k?" is answered by the pixels, not by the code under test.
"""
import os
import shutil
import struct
import subprocess
import warnings

import cv2
import numpy as np
import pytest

from fishtrack.errors import FishtrackError, UsageError, VideoError
from fishtrack.video.reader import (
    RGB2GRAY_WEIGHTS,
    open_video,
    read_video_info,
    rgb_to_gray,
    select_frames,
    write_image,
    write_video,
)

N_FRAMES = 40
H, W = 64, 128
LOW, HIGH = 30, 220
HAS_FFMPEG = shutil.which("ffmpeg") is not None


def barcode(k, h=H, w=W, low=LOW, high=HIGH, dtype=np.uint8):
    """Frame k: bit b of k is block (b // 8, b % 8) of a 2 x 8 grid, high when set."""
    f = np.full((h, w, 3), low, dtype)
    for bit in range(16):
        if (k >> bit) & 1:
            r, c = divmod(bit, 8)
            f[r * h // 2:(r + 1) * h // 2, c * w // 8:(c + 1) * w // 8] = high
    return f


def read_code(frame, low=LOW, high=HIGH):
    g = frame.astype(float) if frame.ndim == 2 else frame.astype(float).mean(axis=2)
    h, w = g.shape
    k = 0
    for bit in range(16):
        r, c = divmod(bit, 8)
        block = g[r * h // 2 + h // 8:(r + 1) * h // 2 - h // 8, c * w // 8 + w // 32:(c + 1) * w // 8 - w // 32]
        if block.mean() > (low + high) / 2:
            k |= 1 << bit
    return k


def _ffmpeg_encode(frames, path, args, size, rate="25"):
    subprocess.run(["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                    "-s", f"{size[1]}x{size[0]}", "-r", rate, "-i", "-", *args, str(path)],
                   input=np.stack(frames).tobytes(), check=True)
    return path


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("videos")
    out = {}
    for codec, ext in [("mjpg", "avi"), ("ffv1", "avi"), ("raw", "avi"), ("mp4v", "mp4")]:
        out[codec] = write_video(d / f"code_{codec}.{ext}", (barcode(k) for k in range(N_FRAMES)),
                                 fps=25, codec=codec)
    if HAS_FFMPEG:  # H.264 with B-frames: decode order differs from display order
        out["h264"] = _ffmpeg_encode([barcode(k) for k in range(N_FRAMES)], d / "code_h264.mp4",
                                     ["-c:v", "libx264", "-bf", "3", "-g", "10", "-pix_fmt", "yuv420p"], (H, W))
    return out


CODECS = ["mjpg", "ffv1", "raw", "mp4v",
          pytest.param("h264", marks=pytest.mark.skipif(not HAS_FFMPEG, reason="needs the ffmpeg program"))]


# -- frame accuracy ------------------------------------------------------------------------
GREY = pytest.mark.parametrize("grey", [False, True], ids=["rgb", "grey"])


@GREY
@pytest.mark.parametrize("codec", CODECS)
def test_every_frame_is_the_kth_decoded_frame(videos, codec, grey):
    with open_video(videos[codec], grey=grey) as v:
        seen = [(idx, read_code(frame)) for idx, frame in v.iter_frames()]
        info = v.info()
    assert seen == [(k, k) for k in range(N_FRAMES)]
    assert (info.n_frames, info.width, info.height, info.fps) == (N_FRAMES, W, H, 25.0)
    assert info.n_frames_exact and info.kind == "video"


@GREY
@pytest.mark.parametrize("codec", CODECS)
def test_start_end_step_selection(videos, codec, grey):
    with open_video(videos[codec], grey=grey) as v:
        seen = [(idx, read_code(frame)) for idx, frame in v.iter_frames(start=3, end=30, step=4)]
    assert seen == [(k, k) for k in range(3, 31, 4)]


@GREY
@pytest.mark.parametrize("codec", CODECS)
def test_random_and_backward_access(videos, codec, grey):
    order = np.random.default_rng(5).permutation(N_FRAMES)[:12].tolist() + [39, 20, 19, 0, 0, 1]
    with open_video(videos[codec], grey=grey) as v:
        assert [read_code(v.read_frame(k)) for k in order] == order
        assert [read_code(v.read_frame(k)) for k in range(N_FRAMES - 1, -1, -7)] == list(range(N_FRAMES - 1, -1, -7))


@pytest.mark.skipif(not HAS_FFMPEG, reason="needs the ffmpeg program")
def test_variable_rate_mp4_is_still_frame_exact(tmp_path):
    # frames 10.. are stamped 3 periods late (a pause in a variable-rate capture); the
    # container's average rate is then 23.26 fps, and a seek by frame number (OpenCV 5's
    # CAP_PROP_POS_FRAMES) lands on frame 28 for 30 and 37 for 39; decoding in order does not
    path = _ffmpeg_encode([barcode(k) for k in range(N_FRAMES)], tmp_path / "vfr.mp4",
                          ["-vf", "setpts=N/25/TB+gte(N\\,10)*3/25/TB", "-fps_mode", "vfr", "-c:v", "libx264",
                           "-bf", "2", "-g", "12", "-pix_fmt", "yuv420p"], (H, W))
    with open_video(path) as v:
        with pytest.warns(UserWarning, match="is stamped .* ms, but at .* frames/s it should be .* variable rate"):
            assert [read_code(f) for _, f in v.iter_frames()] == list(range(N_FRAMES))
        order = [30, 5, 17, 39, 0, 11, 23]
        assert [read_code(v.read_frame(k)) for k in order] == order


def test_explicit_frame_list(videos):
    with open_video(videos["mjpg"]) as v:
        assert [(i, read_code(f)) for i, f in v.iter_frames([2, 3, 17, 38])] == [(2, 2), (3, 3), (17, 17), (38, 38)]
        with pytest.raises(ValueError, match="strictly increasing"):
            list(v.iter_frames([5, 3]))


def test_fps_override(videos):
    with open_video(videos["mjpg"], fps=100) as v:
        info = v.info()
    assert v.fps == 100 and info.fps == 100 and info.container_fps == 25
    assert info.duration_s == pytest.approx(N_FRAMES / 100)
    for bad in (0, -5, float("nan")):
        with pytest.raises(UsageError, match="^fps must be a positive number"):
            open_video(videos["mjpg"], fps=bad)


def test_read_past_the_end_names_the_frame(videos):
    with open_video(videos["ffv1"]) as v:
        with pytest.raises(VideoError, match=rf"frame index 45 out of range .* \(it has {N_FRAMES} frames\)"):
            v.read_frame(45)
        with pytest.raises(VideoError, match="frame index -1 out of range"):
            v.read_frame(-1)
        assert read_code(v.read_frame(7)) == 7  # still usable


def test_streaming_memory_stays_bounded(tmp_path):
    # 150 frames of 240x320 RGB (230 kB each, 35 MB in all): the reader must hold O(1) frames
    import tracemalloc

    path = write_video(tmp_path / "long.avi", (np.full((240, 320, 3), k % 256, np.uint8) for k in range(150)),
                       fps=30, codec="mjpg")
    frame_bytes = 240 * 320 * 3
    with open_video(path) as v:
        tracemalloc.start()
        try:
            n = sum(1 for _ in v.iter_frames())
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
    assert n == 150
    assert peak < 8 * frame_bytes, f"peak {peak / 1e6:.1f} MB while streaming"


# -- container frame counts that lie ------------------------------------------------------------
def _patch_avi_frame_count(data: bytes, n: int) -> bytes:
    """Overwrite the AVI's frame counts: avih.dwTotalFrames, strh.dwLength, dmlh."""
    d = bytearray(data)
    i = d.find(b"avih")
    d[i + 24:i + 28] = struct.pack("<I", n)
    i = d.find(b"strh")
    d[i + 40:i + 44] = struct.pack("<I", n)
    i = d.find(b"dmlh")
    if i >= 0:
        d[i + 8:i + 12] = struct.pack("<I", n)
    return bytes(d)


@pytest.mark.parametrize("claimed", [7, 500, 0])
def test_wrong_container_frame_count_is_resolved_by_decoding(videos, tmp_path, claimed):
    path = tmp_path / f"claims{claimed}.avi"
    path.write_bytes(_patch_avi_frame_count(videos["mjpg"].read_bytes(), claimed))
    with open_video(path) as v:
        assert v.info(exact=False).container_n_frames == (claimed if claimed else -1)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            seen = [read_code(f) for _, f in v.iter_frames()]
        assert v.n_frames == N_FRAMES
    assert seen == list(range(N_FRAMES))
    # a container claiming more frames than it holds says so; otherwise no warning
    messages = [str(w.message) for w in caught]
    if claimed > N_FRAMES:
        assert any(f"decoding stopped at frame {N_FRAMES}, but the container reports {claimed}" in m
                   for m in messages)
    else:
        assert messages == []


@GREY
def test_raw_mjpeg_stream_without_any_frame_count(tmp_path, grey):
    path = tmp_path / "stream.mjpeg"
    with open(path, "wb") as f:
        for k in range(25):
            ok, buf = cv2.imencode(".jpg", barcode(k))
            f.write(buf.tobytes())
    with open_video(path, fps=50, grey=grey) as v:
        assert v.info(exact=False).container_n_frames == -1
        assert [read_code(fr) for _, fr in v.iter_frames(step=2)] == list(range(0, 25, 2))
        assert v.info().n_frames == 25 and v.fps == 50


# -- damaged files --------------------------------------------------------------------------------
@GREY
def test_truncated_avi_yields_frames_before_the_cut_with_a_warning(videos, tmp_path, grey):
    data = videos["mjpg"].read_bytes()
    path = tmp_path / "cut.avi"
    path.write_bytes(data[: len(data) // 2])
    with open_video(path, grey=grey) as v:
        with pytest.warns(UserWarning, match=r"decoding stopped at frame (\d+), but the container reports 40"):
            seen = [(i, read_code(f)) for i, f in v.iter_frames()]
    m = len(seen)
    assert 0 < m < N_FRAMES
    assert seen == [(k, k) for k in range(m)]
    with open_video(path, grey=grey) as v:
        with pytest.raises(VideoError, match=rf"could not read frame 39 .* stopped at frame {m} .* truncated"):
            v.read_frame(39)


def _video_chunks(data):
    chunks, i = [], data.find(b"movi")
    while (i := data.find(b"00dc", i + 1)) >= 0 and len(chunks) < N_FRAMES:
        chunks.append((i, struct.unpack("<I", data[i + 4:i + 8])[0]))
    return chunks


@GREY
@pytest.mark.parametrize("where", ["header", "early", "middle", "near_end", "all_but_2"])
def test_cut_through_a_frame_gives_exactly_the_whole_frames_before_it(videos, tmp_path, where, grey):
    # FFmpeg drops a frame cut early but decodes one cut near its end with the rest
    # concealed; either way the result must be frames 0..19, each exactly itself
    data = videos["mjpg"].read_bytes()
    start, size = _video_chunks(data)[20]
    cut = {"header": 4, "early": 8 + 10, "middle": 8 + size // 2, "near_end": 8 + size - 10,
           "all_but_2": 8 + size - 2}[where]
    path = tmp_path / "torn.avi"
    path.write_bytes(data[: start + cut])
    with open_video(path, grey=grey) as v:
        with pytest.warns(UserWarning, match="decoding stopped at frame 20, but the container reports 40"):
            frames = list(v.iter_frames())
        assert v.n_frames == 20
    assert [(i, read_code(f)) for i, f in frames] == [(k, k) for k in range(20)]
    intact = open_video(videos["mjpg"], grey=grey)
    np.testing.assert_array_equal(frames[19][1], intact.read_frame(19))


@GREY
@pytest.mark.filterwarnings("ignore:.*decoding stopped at frame 39")
def test_dropped_frame_in_avi_is_named_in_a_warning(videos, tmp_path, grey):
    # a capture that dropped frame 10 writes a zero-size chunk there, and says so in its
    # index (here: size 0 plus a JUNK chunk over the old data, offsets unchanged); it is
    # skipped, so decoded frame 10 shows the code 11 and is stamped 440 ms, not 400 ms
    d = bytearray(videos["mjpg"].read_bytes())
    start, size = _video_chunks(bytes(d))[10]
    d[start + 4:start + 8] = struct.pack("<I", 0)
    d[start + 8:start + 16] = b"JUNK" + struct.pack("<I", size - 8)
    idx1 = d.rfind(b"idx1")
    video_entries = [p for p in range(idx1 + 8, len(d) - 15, 16) if d[p + 2:p + 4] == b"dc"]
    d[video_entries[10] + 12:video_entries[10] + 16] = struct.pack("<I", 0)
    path = tmp_path / "dropped.avi"
    path.write_bytes(bytes(d))
    with open_video(path, grey=grey) as v:
        with pytest.warns(UserWarning, match=r"decoded frame 10 is stamped 440.0 ms, but at 25 frames/s it "
                                             r"should be 400.0 ms; the file skips \(dropped\) frames"):
            codes = [read_code(f) for _, f in v.iter_frames()]
    assert codes == list(range(10)) + list(range(11, N_FRAMES))


@GREY
def test_damaged_frame_mid_file_is_flagged_and_the_frames_after_it_keep_their_numbers(videos, tmp_path, grey):
    d = bytearray(videos["mjpg"].read_bytes())
    chunks, i = [], d.find(b"movi")
    while (i := d.find(b"00dc", i + 1)) >= 0 and len(chunks) < N_FRAMES:
        chunks.append(i)
    j = chunks[20]
    size = struct.unpack("<I", d[j + 4:j + 8])[0]
    d[j + 8 + 20:j + 8 + size - 2] = b"\x55" * (size - 22)  # keep the JPEG's start marker, trash the rest
    path = tmp_path / "damaged.avi"
    path.write_bytes(bytes(d))
    # FFmpeg's decoder stops at such a frame (or drops it and hands on the next, shifting
    # every later frame by one); read by chunk, frame 20 is damaged and 21.. are themselves
    with open_video(path, grey=grey) as v:
        seen = {k: read_code(f) for k, f in v.iter_frames()}
        assert list(v.damaged_frames) == [20]
    assert len(seen) == N_FRAMES
    assert all(seen[k] == k for k in range(N_FRAMES) if k != 20)


@GREY
@pytest.mark.parametrize("field", ["tag", "size"])
def test_a_damaged_chunk_header_shifts_no_frame(videos, tmp_path, field, grey):
    # FFmpeg's demuxer loses its step at a damaged chunk header and its decoder drops what
    # it cannot decode, so every later frame came one early under its own number; the
    # AVI's index still says where each frame is
    d = bytearray(videos["mjpg"].read_bytes())
    start, size = _video_chunks(bytes(d))[10]
    if field == "tag":
        d[start:start + 4] = b"x1dc"
    else:
        d[start + 4:start + 8] = struct.pack("<I", size + 999)
    path = tmp_path / f"header_{field}.avi"
    path.write_bytes(bytes(d))
    with open_video(path, grey=grey) as v:
        seen = [(k, read_code(f)) for k, f in v.iter_frames()]
        assert not v.damaged_frames  # the frame's own data is intact
    assert seen == [(k, k) for k in range(N_FRAMES)]


def _dqt_offset(jpeg: bytes) -> int:
    """Position of the first quantisation value of a JPEG's first DQT segment."""
    return jpeg.index(b"\xff\xdb") + 5


@GREY
def test_a_frame_whose_quantisation_table_alone_changed_is_flagged(videos, tmp_path, grey):
    # a changed quantisation value decodes in step, to other pixels; the clip keeps its
    # tables, so the one frame that does not is damaged
    d = bytearray(videos["mjpg"].read_bytes())
    start, _ = _video_chunks(bytes(d))[10]
    data = start + 8
    pos = data + _dqt_offset(bytes(d[data:data + 600]))
    d[pos] = (d[pos] + 40) % 256
    path = tmp_path / "dqt.avi"
    path.write_bytes(bytes(d))
    with open_video(path, grey=grey) as v:
        codes = {k: read_code(f) for k, f in v.iter_frames()}
        assert list(v.damaged_frames) == [10] and "quantisation tables" in v.damaged_frames[10]
    assert all(codes[k] == k for k in codes if k != 10)
    with open_video(videos["mjpg"], grey=grey) as v:  # the intact clip: nothing flagged
        list(v.iter_frames())
        assert not v.damaged_frames


@pytest.mark.skipif(not HAS_FFMPEG, reason="needs the ffmpeg program")
def test_an_encoder_that_changes_its_tables_raises_no_false_alarm(tmp_path):
    # FFmpeg's MJPEG encoder under a bit-rate target changes its quantisation frame by frame
    rng = np.random.default_rng(3)
    frames = [np.clip(barcode(k).astype(int) + rng.normal(0, 20 * (k % 3), (H, W, 3)), 0, 255).astype(np.uint8)
              for k in range(N_FRAMES)]
    path = _ffmpeg_encode(frames, tmp_path / "ratecontrol.avi", ["-c:v", "mjpeg", "-b:v", "300k"], (H, W))
    with open_video(path) as v:
        assert [(k, read_code(f)) for k, f in v.iter_frames()] == [(k, k) for k in range(N_FRAMES)]
        assert not v.damaged_frames


def test_truncated_mp4_is_a_clear_error(videos, tmp_path):
    data = videos["mp4v"].read_bytes()
    path = tmp_path / "cut.mp4"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(VideoError, match="cut.mp4' is not a video .* cut short loses the index"):
        open_video(path)


def test_zero_frame_avi(videos, tmp_path):
    data = videos["ffv1"].read_bytes()
    path = tmp_path / "empty.avi"
    path.write_bytes(data[: data.find(b"movi") + 4])  # headers only
    with pytest.raises(VideoError, match="empty.avi' contains no decodable frames"):
        open_video(path)


def test_file_name_with_glob_characters_is_a_file(videos, tmp_path):
    path = tmp_path / "run[1].avi"
    shutil.copy(videos["ffv1"], path)
    with open_video(path) as v:
        assert v.kind == "video" and read_code(v.read_frame(3)) == 3


def test_bad_paths(tmp_path):
    with pytest.raises(VideoError, match="no such file: '.*nothere.avi'"):
        open_video(tmp_path / "nothere.avi")
    (tmp_path / "emptydir").mkdir()
    (tmp_path / "emptydir" / "notes.txt").write_text("x")
    with pytest.raises(VideoError, match="emptydir' is a directory with no image frames"):
        open_video(tmp_path / "emptydir")
    with pytest.raises(VideoError, match="matches no image frames"):
        open_video(str(tmp_path / "emptydir" / "*.png"))
    text = tmp_path / "notes.avi"
    text.write_text("this is not a video\n" * 50)
    with pytest.raises(VideoError, match="notes.avi' is not a video that OpenCV/FFmpeg can decode"):
        open_video(text)
    zero = tmp_path / "zero.avi"
    zero.write_bytes(b"")
    with pytest.raises(VideoError, match=r"zero.avi' is empty \(0 bytes\)"):
        open_video(zero)


# -- image sequences -----------------------------------------------------------------------------
def test_png_folder_numeric_order_and_fps(tmp_path):
    folder = tmp_path / "pngs"
    folder.mkdir()
    for k in range(12):  # unpadded names: lexical order would put img10 before img2
        cv2.imwrite(str(folder / f"img{k}.png"), barcode(k))
    with pytest.raises(UsageError, match="^fps must be a positive"):
        open_video(folder, fps=-1)
    with open_video(folder) as v:
        info = v.info()
        assert info.kind == "images" and info.n_frames == 12 and np.isnan(info.fps)
    with open_video(folder, fps=500) as v:
        assert [(i, read_code(f)) for i, f in v.iter_frames(start=1, step=3)] == [(k, k) for k in (1, 4, 7, 10)]
        assert read_code(v.read_frame(10)) == 10 and read_code(v.read_frame(2)) == 2
        assert v.info().duration_s == pytest.approx(12 / 500)
        with pytest.raises(VideoError, match="frame index 12 out of range"):
            v.read_frame(12)


def test_16bit_tiff_glob_is_exact(tmp_path):
    for k in range(6):
        frame = barcode(k, low=1000, high=60000, dtype=np.uint16)[..., 0]
        cv2.imwrite(str(tmp_path / f"cam_{k:04d}.tif"), frame)
    (tmp_path / "cam_notes.txt").write_text("ignored")
    with open_video(str(tmp_path / "cam_*.tif"), fps=1000) as v:
        frames = list(v.iter_frames())
        assert v.info().codec == "tif"
    assert [i for i, _ in frames] == list(range(6))
    for k, f in frames:
        assert f.dtype == np.uint16 and f.shape == (H, W)
        np.testing.assert_array_equal(f, barcode(k, low=1000, high=60000, dtype=np.uint16)[..., 0])


def test_jpeg_sequence_and_image_size_change(tmp_path):
    for k in range(4):
        cv2.imwrite(str(tmp_path / f"f{k}.jpg"), barcode(k))
    cv2.imwrite(str(tmp_path / "f4.jpg"), barcode(4, h=32))
    with open_video(tmp_path, fps=10) as v:
        with pytest.warns(UserWarning, match="frame 4 of .* is 128x32, but frame 0 is 128x64"):
            assert [read_code(f) for _, f in v.iter_frames()] == [0, 1, 2, 3]


# -- interlaced fields ---------------------------------------------------------------------------
def _interlaced(k, h=H, w=W):
    f = np.empty((h, w, 3), np.uint8)
    f[0::2] = barcode(k, h // 2, w)  # top field codes k
    f[1::2] = barcode(k + 500, h // 2, w)  # bottom field codes k + 500
    return f


def test_field_rows_are_exact_on_lossless_video(tmp_path):
    path = write_video(tmp_path / "inter.avi", (_interlaced(k) for k in range(5)), fps=30, codec="ffv1")
    with open_video(path, field="top") as v:
        assert v.frame_shape == (H // 2, W, 3) and v.info().height == H // 2 and v.info().field == "top"
        for k, f in v.iter_frames():
            np.testing.assert_array_equal(f, _interlaced(k)[0::2])
    with open_video(path, field="bottom") as v:
        assert [read_code(v.read_frame(k)) for k in (4, 1)] == [504, 501]
    with pytest.raises(UsageError, match="Invalid field 'middle'"):
        open_video(path, field="middle")


@pytest.mark.skipif(not HAS_FFMPEG, reason="needs the ffmpeg program")
def test_fields_of_interlaced_ntsc_dv(tmp_path):
    frames = [_interlaced(k, 480, 720) for k in range(3)]
    path = _ffmpeg_encode(frames, tmp_path / "dv.avi", ["-c:v", "dvvideo", "-pix_fmt", "yuv411p",
                                                        "-flags", "+ilme+ildct", "-top", "0"],
                          (480, 720), rate="30000/1001")
    with open_video(path, field="top") as v:
        assert v.info().codec == "dvsd" and v.info().height == 240
        assert [read_code(f) for _, f in v.iter_frames()] == [0, 1, 2]
    with open_video(path, field="bottom") as v:
        assert [read_code(f) for _, f in v.iter_frames()] == [500, 501, 502]


# -- grey footage --------------------------------------------------------------------------------
def _grey_scene(k, h=96, w=160):
    """Smooth grey content (a dark disc moving over a shaded background) with the
    frame's code in the top rows."""
    yy, xx = np.mgrid[0:h, 0:w]
    g = 120 + 60 * xx / w + 20 * np.sin(yy / 9.0)
    g[(xx - 30 - 4 * k) ** 2 + (yy - 60) ** 2 < 15 ** 2] = 40
    f = np.repeat(np.clip(g, 0, 255).astype(np.uint8)[..., None], 3, -1)
    f[:32] = barcode(k, 32, w)
    return f


def test_grey_mjpg_is_decoded_from_the_jpeg_luma_with_the_same_pixels(tmp_path):
    path = write_video(tmp_path / "grey.avi", (_grey_scene(k) for k in range(20)), fps=25, codec="mjpg")
    with open_video(path) as colour, open_video(path, grey=True) as grey:
        assert grey.jpeg_luma and not colour.jpeg_luma  # the fast path, not FFmpeg's colour decode
        assert grey.frame_shape == (96, 160) and not grey.info().is_color
        for (i, c), (j, g) in zip(colour.iter_frames(), grey.iter_frames()):
            assert i == j and g.shape == (96, 160) and g.dtype == np.uint8 and read_code(g[:32]) == i
            # on grey content the JPEG's luma is the decoded green channel, up to the
            # two decoders' rounding
            assert np.abs(g.astype(int) - c[..., 1]).max() <= 2
        samples = grey.sample_frames(range(20))  # every index: a seek on packets once landed on 2 for 1
    assert [read_code(f[:32]) for f in samples] == list(range(20)) and all(f.shape == (96, 160) for f in samples)


def test_grey_mode_of_a_colour_codec_or_image_sequence_is_its_green_channel(videos, tmp_path):
    for k in range(3):
        write_image(tmp_path / f"img_{k:03d}.png", _grey_scene(k) * np.uint8(1) + np.uint8([0, 0, 9]))
    with open_video(tmp_path, fps=10) as colour, open_video(tmp_path, fps=10, grey=True) as grey:
        np.testing.assert_array_equal(grey.read_frame(2), colour.read_frame(2)[..., 1])
    with open_video(videos["ffv1"], grey=True) as v:
        assert not v.jpeg_luma
        np.testing.assert_array_equal(v.read_frame(5), barcode(5)[..., 1])


# -- grayscale and selection ---------------------------------------------------------------------
def test_rgb_to_gray_uses_matlab_weights():
    # MATLAB rgb2gray: the first row of inv(YIQ->RGB) = inv([1 .956 .621; 1 -.272 -.647; 1 -1.106 1.703])
    t = np.linalg.inv(np.array([[1.0, 0.956, 0.621], [1.0, -0.272, -0.647], [1.0, -1.106, 1.703]]))
    np.testing.assert_allclose(RGB2GRAY_WEIGHTS, t[0], rtol=0, atol=1e-12)
    # by hand: 0.298936*200 + 0.587043*100 + 0.114021*50 = 59.787 + 58.704 + 5.701 = 124.193 -> 124
    #          0.298936*10  + 0.587043*250 + 0.114021*3  =  2.989 + 146.761 + 0.342 = 150.092 -> 150
    #          0.298936*255 + 0.587043*255 + 0.114021*255 = 255.000 -> 255
    pix = np.array([[[200, 100, 50], [10, 250, 3], [255, 255, 255], [0, 0, 1]]], np.uint8)
    np.testing.assert_array_equal(rgb_to_gray(pix), [[124, 150, 255, 0]])
    assert rgb_to_gray(pix).dtype == np.uint8
    g = rgb_to_gray(pix.astype(np.float64) / 255)
    assert g[0, 0] == pytest.approx(124.19256 / 255, abs=1e-6)
    with pytest.raises(ValueError, match=r"Expected a frame of shape \(H, W, 3\)"):
        rgb_to_gray(np.zeros((4, 4, 2), np.uint8))


def test_rgb_to_gray_is_exactly_rounded():
    # exact rational arithmetic on the float weights: round half away from zero (MATLAB);
    # the first colours are the 8-bit ones closest to a .5 tie (4.6e-6 away)
    from fractions import Fraction
    rng = np.random.default_rng(11)
    colours = [(252, 203, 114), (232, 183, 94), (246, 197, 108), (0, 0, 0), (255, 255, 255)]
    colours += [tuple(int(v) for v in c) for c in rng.integers(0, 256, (400, 3))]
    w = [Fraction(x) for x in RGB2GRAY_WEIGHTS]
    expected = [int(sum(wi * ci for wi, ci in zip(w, c)) + Fraction(1, 2)) for c in colours]
    got = rgb_to_gray(np.array([colours], np.uint8))[0]
    assert got.tolist() == expected


def test_select_frames_rules():
    assert list(select_frames(100, start=119 - 100, end=50, step=4)) == list(range(19, 51, 4))
    with pytest.warns(UserWarning,
                      match="the end frame 150 is past the last frame of 'clip' \\(99\\); using frames up to 99"):
        assert select_frames(100, start=90, end=150, step=5, source="clip") == range(90, 100, 5)
    with pytest.raises(UsageError, match="^start 100 is past the last frame of 'clip' \\(it has 100 frames"):
        select_frames(100, start=100, source="clip")
    with pytest.raises(UsageError, match="^step must be a whole number >= 1, but got 0"):
        select_frames(100, step=0)
    with pytest.raises(UsageError, match="^step must be a whole number >= 1, but got -2"):
        select_frames(100, step=-2)
    with pytest.raises(UsageError, match="^start must be a frame index >= 0, but got -1"):
        select_frames(100, start=-1)
    with pytest.raises(UsageError, match="^end 3 is before start 5"):
        select_frames(100, start=5, end=3)


def test_stream_selection_errors_and_clamp(videos):
    with open_video(videos["mjpg"]) as v:
        with pytest.raises(UsageError, match=rf"^start 40 is past the last frame of .*it has {N_FRAMES} frames"):
            list(v.iter_frames(start=40))
        with pytest.raises(UsageError, match="^step must be a whole number >= 1, but got 0"):
            list(v.iter_frames(step=0))
    with open_video(videos["mjpg"]) as v:  # fresh: length not known yet, found by decoding
        with pytest.warns(UserWarning, match="the end frame 99 is past the last frame of .* \\(39\\)"):
            assert [i for i, _ in v.iter_frames(start=30, end=99, step=3)] == [30, 33, 36, 39]


def test_info_helper_and_writers(videos, tmp_path):
    info = read_video_info(videos["raw"])
    assert info.codec == "raw" and info.n_frames == N_FRAMES
    assert isinstance(info.to_dict()["n_frames"], int)
    with pytest.raises(UsageError, match="Invalid codec 'h265'. Must be one of"):
        write_video(tmp_path / "x.avi", [barcode(0)], fps=10, codec="h265")
    with pytest.raises(FishtrackError, match="no frames to write"):
        write_video(tmp_path / "x.avi", [], fps=10)
    assert not os.path.exists(tmp_path / "x.avi")
    out = write_image(tmp_path / "e.png", np.eye(5, dtype=bool))
    back = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(back, np.eye(5, dtype=np.uint8) * 255)
