"""`fishtrack overlay`: the points drawn on the video, checked by decoding the written file with OpenCV.

Truth is the synthetic scene's exact points; the drawn discs are found again by their
colour in the decoded overlay, and each frame's picture is matched against the source
video's frames, so a frame drawn on the wrong picture shows.
"""
import importlib.util
import shutil

import cv2
import numpy as np
import pytest
from clirun import cli

from fishtrack.io import formats
from fishtrack.io.tables import write_points_csv
from fishtrack.report.overlay import KEYPOINT_COLOURS, marker_radius_px
from fishtrack.schema import KEYPOINTS, POINT_COLUMNS
from fishtrack.video.ffmpeg_writer import FFMPEG_ENV, write_video_ffmpeg
from fishtrack.video.reader import open_video

needs_tables = pytest.mark.skipif(importlib.util.find_spec("tables") is None, reason="needs PyTables")
needs_ffmpeg = pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="needs ffmpeg on PATH")


def fourcc(path) -> str:
    cap = cv2.VideoCapture(str(path))
    code = int(cap.get(cv2.CAP_PROP_FOURCC))
    cap.release()
    return "".join(chr((code >> 8 * i) & 0xFF) for i in range(4)).lower()


def decode_all(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    cap.release()
    return frames


def disc_centroid(image, x, y, colour, half=9):
    """Centroid of the pixels near `colour` in a window around (x, y); None if there are none."""
    x0, y0 = int(round(x)) - half, int(round(y)) - half
    window = image[max(0, y0):y0 + 2 * half + 1, max(0, x0):x0 + 2 * half + 1].astype(int)
    hot = np.array(colour) > 128
    # how much each pixel is the disc's colour: its weakest channel's agreement, 0 below half-way
    closeness = np.where(hot, window, 255 - window).min(axis=2)
    weight = np.clip(closeness - 128, 0, None).astype(float)
    if (weight > 64).sum() < 5:
        return None
    ys, xs = np.mgrid[:weight.shape[0], :weight.shape[1]]
    return (xs * weight).sum() / weight.sum() + max(0, x0), (ys * weight).sum() / weight.sum() + max(0, y0)


def disc_errors_px(frames, points):
    """Distance (px) from each point of `points` to the centroid of its keypoint's disc,
    found by colour in ``frames[frame]`` (a disc that is not there fails the test)."""
    errors = []
    for row in points.itertuples():
        for k in KEYPOINTS:
            x, y = getattr(row, f"{k}_x_px"), getattr(row, f"{k}_y_px")
            found = disc_centroid(frames[row.frame], x, y, KEYPOINT_COLOURS[k])
            assert found is not None, (row.frame, k)
            errors.append(np.hypot(found[0] - x, found[1] - y))
    return errors


@pytest.fixture(scope="module")
def truth_points(straight_video):
    pts = straight_video.truth[list(POINT_COLUMNS)].copy()
    pts["quality"] = np.linspace(0.0, 1.0, len(pts))
    return pts


@pytest.mark.parametrize("suffix, writer, codec", [
    pytest.param(".mp4", "ffmpeg", ("h264", "avc1"), marks=needs_ffmpeg),  # H.264 from an ffmpeg process
    (".mp4", "opencv", ("fmp4", "mp4v")),  # no ffmpeg: OpenCV's MPEG-4 part 2 writer, with a warning
    (".avi", "opencv", ("mjpg",)),
])
def test_discs_sit_on_the_true_points(straight_video, truth_points, tmp_path, capsys, monkeypatch, suffix, writer,
                                      codec):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    out = tmp_path / f"overlay{suffix}"
    if writer == "opencv":
        monkeypatch.setenv(FFMPEG_ENV, str(tmp_path / "no-such-ffmpeg"))
    code, stdout, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", out], capsys)
    assert code == 0 and str(out) in stdout
    assert fourcc(out) in codec
    # the fallback says why and how to get the fast path; the .avi never needs ffmpeg
    assert ("no-such-ffmpeg" in err and "not found" in err) == (suffix == ".mp4" and writer == "opencv"), err
    frames = decode_all(out)
    assert len(frames) == straight_video.scene.n_frames
    errors = disc_errors_px(frames, truth_points.iloc[::7])
    assert max(errors) < 0.6, max(errors)


def test_drawing_is_centred_on_the_pixel_convention():
    """Without a codec, each disc's centroid is its point to 0.15 px, at sub-pixel offsets
    ((0, 0) is the centre of the top-left pixel: a half-pixel slip would show)."""
    from fishtrack.report.overlay import draw_points

    background = np.full((240, 320, 3), 128, np.uint8)
    rng = np.random.default_rng(1)
    for _ in range(20):
        xy = np.array([[100.0, 120.0], [160.0, 130.0], [220.0, 110.0]]) + rng.uniform(-1, 1, size=(3, 2))
        row = {f"{k}_{a}_px": xy[j, i] for j, k in enumerate(KEYPOINTS) for i, a in enumerate("xy")}
        row["quality"] = rng.uniform()
        image = draw_points(background, row, frame_idx=0)
        for j, k in enumerate(KEYPOINTS):
            found = disc_centroid(image, *xy[j], KEYPOINT_COLOURS[k])
            assert np.hypot(found[0] - xy[j, 0], found[1] - xy[j, 1]) < 0.15, (k, xy[j], found)


def drawn_mask(shape, row, radius):
    """Pixels the overlay may have changed: the discs, the axis and the label (with a margin)."""
    mask = np.zeros(shape[:2], np.uint8)
    pts = [(getattr(row, f"{k}_x_px"), getattr(row, f"{k}_y_px")) for k in KEYPOINTS]
    for x, y in pts:
        cv2.circle(mask, (int(round(x)), int(round(y))), radius + 4, 1, -1)
    cv2.polylines(mask, [np.array(pts, np.int32)], False, 1, radius + 4)
    mask[:30] = 1
    return mask.astype(bool)


@pytest.mark.parametrize("suffix", [pytest.param(".mp4", marks=needs_ffmpeg), ".avi"])
def test_each_frame_is_its_own_picture_with_a_step(straight_video, truth_points, tmp_path, capsys, suffix):
    """--start 5 --step 3: output frame i is source frame 5 + 3 i (its undrawn pixels match it best)."""
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    out = tmp_path / f"o{suffix}"
    code, _, _ = cli(["overlay", straight_video.path, "--points", points_csv, "--out", out, "--start", "5",
                      "--step", "3", "--end", "60"], capsys)
    assert code == 0
    frames = decode_all(out)
    assert len(frames) == len(range(5, 61, 3))
    assert cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FPS) == pytest.approx(straight_video.scene.fps / 3)
    with open_video(straight_video.path) as v:
        source = {i: f.astype(int) for i, f in v.iter_frames(start=0, end=70)}
    rows = truth_points.set_index("frame")
    radius = marker_radius_px(frames[0].shape)
    for i in (2, 9, 15):
        k = 5 + 3 * i
        keep = ~drawn_mask(frames[i].shape, next(rows.loc[[k]].reset_index().itertuples()), radius)
        diff = {j: np.abs(frames[i].astype(int) - source[j])[keep].mean() for j in (k - 3, k, k + 3)}
        assert min(diff, key=diff.get) == k, diff


@needs_tables
def test_a_deeplabcut_file_draws_the_same_video(straight_video, truth_points, tmp_path, capsys):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    h5 = formats.write_points_file(truth_points, tmp_path / "points.h5", "dlc-h5")
    for src, name in ((points_csv, "a.avi"), (h5, "b.avi")):
        assert cli(["overlay", straight_video.path, "--points", src, "--out", tmp_path / name,
                    "--min-likelihood", "0"], capsys)[0] == 0
    a, b = decode_all(tmp_path / "a.avi"), decode_all(tmp_path / "b.avi")
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def test_missing_points_are_not_drawn(straight_video, truth_points, tmp_path, capsys):
    pts = truth_points.copy()
    pts.loc[pts["frame"] == 40, ["head_x_px", "head_y_px"]] = np.nan
    points_csv = write_points_csv(pts, tmp_path / "points.csv")
    assert cli(["overlay", straight_video.path, "--points", points_csv, "--out", tmp_path / "o.avi"], capsys)[0] == 0
    frame = decode_all(tmp_path / "o.avi")[40]
    row = truth_points.set_index("frame").loc[40]
    assert disc_centroid(frame, row["head_x_px"], row["head_y_px"], KEYPOINT_COLOURS["head"]) is None
    assert disc_centroid(frame, row["tail_x_px"], row["tail_y_px"], KEYPOINT_COLOURS["tail"]) is not None


def test_missing_video_is_one_line_error(truth_points, tmp_path, capsys):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    code, _, err = cli(["overlay", tmp_path / "nope.avi", "--points", points_csv, "--out", tmp_path / "o.mp4"],
                       capsys)
    assert code == 1 and "no such file" in err and "nope.avi" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.mp4").exists()


def test_points_past_the_video_leave_the_old_file(straight_video, truth_points, tmp_path, capsys):
    pts = truth_points.copy()
    pts["frame"] = pts["frame"] + 50  # 90-frame clip, points up to frame 139
    points_csv = write_points_csv(pts, tmp_path / "points.csv")
    out = tmp_path / "o.avi"
    out.write_bytes(b"old")
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", out], capsys)
    assert code == 1
    assert "frame 139" in err and "ends at frame 89" in err
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.avi", "points.csv"]


def test_no_points_in_the_selection(straight_video, truth_points, tmp_path, capsys):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", tmp_path / "o.avi",
                        "--start", "200"], capsys)
    assert code == 1 and "no frame in the selection" in err and "--start 200" in err


def test_unwritable_out(straight_video, truth_points, tmp_path, capsys):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    (tmp_path / "a_file").write_text("x")
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv,
                        "--out", tmp_path / "a_file" / "o.mp4"], capsys)
    assert code == 1 and "cannot write" in err and "not writable" in err
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", tmp_path], capsys)
    assert code == 2 and "is a folder" in err
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", tmp_path / "o.png"],
                       capsys)
    assert code == 2 and "'.png'" in err and ".mp4" in err


def test_analyze_overlay_writes_the_video_and_a_preview(straight_video, truth_points, tmp_path, capsys):
    import json

    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    out = tmp_path / "trial"
    code, stdout, _ = cli(["analyze", straight_video.path, "--points", points_csv, "--out", out, "--overlay",
                           "--step", "2"], capsys)
    assert code == 0 and str(out / "overlay.mp4") in stdout
    assert len(decode_all(out / "overlay.mp4")) == len(range(0, straight_video.scene.n_frames, 2))
    summary = json.loads((out / "summary.json").read_text())
    assert "overlay.mp4" in summary["outputs"] and summary["config"]["report"]["overlay"] is True
    html = (out / "report.html").read_text()
    assert 'href="overlay.mp4"' in html
    stills = sorted((out / "figures").glob("overlay_frame_*.png"))
    assert len(stills) == 4
    rows = truth_points.set_index("frame")
    for png in stills:
        frame_idx = int(png.stem.rsplit("_", 1)[1])
        assert frame_idx % 2 == 0 and f"figures/{png.name}" in html
        image = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)
        for k in KEYPOINTS:
            x, y = rows.loc[frame_idx, f"{k}_x_px"], rows.loc[frame_idx, f"{k}_y_px"]
            found = disc_centroid(image, x, y, KEYPOINT_COLOURS[k])
            assert np.hypot(found[0] - x, found[1] - y) < 0.2, (png.name, k)


def test_analyze_overlay_needs_the_video(truth_points, tmp_path, capsys):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    code, _, err = cli(["analyze", "--points", points_csv, "--fps", "30", "--out", tmp_path / "t", "--overlay"],
                       capsys)
    assert code == 2 and "--overlay" in err and "VIDEO" in err
    assert not (tmp_path / "t").exists()


def fake_ffmpeg(tmp_path, body: str):
    """An executable named as ffmpeg that lists the real ffmpeg's encoders, then runs `body` (sh)."""
    script = tmp_path / "bad-ffmpeg"
    script.write_text(f'#!/bin/sh\ncase "$*" in *-encoders*) exec {shutil.which("ffmpeg")} "$@";; esac\n{body}\n')
    script.chmod(0o755)
    return script


@needs_ffmpeg
@pytest.mark.parametrize("body", [
    'echo "Unknown encoder: simulated failure" >&2; exit 1',  # fails before reading a frame
    'head -c 100000 >/dev/null; echo "Conversion failed: simulated" >&2; exit 1',  # dies mid-stream
    "cat >/dev/null; exit 0",  # reads everything, writes nothing
])
def test_failing_ffmpeg_is_one_line_error_and_keeps_the_old_file(straight_video, truth_points, tmp_path, capsys,
                                                                 monkeypatch, body):
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    monkeypatch.setenv(FFMPEG_ENV, str(fake_ffmpeg(tmp_path, body)))
    out = tmp_path / "o.mp4"
    out.write_bytes(b"old")
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", out], capsys)
    assert code == 1 and "ffmpeg could not write" in err and str(out) in err
    assert len(err.strip().splitlines()) == 1, err
    if "simulated" in body:
        assert "simulated" in err
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad-ffmpeg", "o.mp4", "points.csv"]


def disc_frames(n_frames, width, height, centre):
    """Grey frames with a red disc of radius 6 at `centre` (x, y) on frame k + (k, 0)."""
    for k in range(n_frames):
        frame = np.full((height, width, 3), 120, np.uint8)
        cv2.circle(frame, (int((centre[0] + k) * 16), int(centre[1] * 16)), 6 * 16, (255, 0, 0), -1, cv2.LINE_AA, 4)
        yield frame


@needs_ffmpeg
def test_ffmpeg_writer_keeps_odd_sizes_and_positions(tmp_path):
    """161x121 frames: written 162x122 (last column / row repeated), each disc where it was drawn, every frame."""
    out = write_video_ffmpeg(tmp_path / "odd.mp4", disc_frames(12, 161, 121, (60.3, 50.6)), fps=25.0)
    frames = decode_all(out)
    assert len(frames) == 12 and frames[0].shape == (122, 162, 3)
    assert cv2.VideoCapture(str(out)).get(cv2.CAP_PROP_FPS) == pytest.approx(25.0)
    for k, frame in enumerate(frames):
        found = disc_centroid(frame, 60.3 + k, 50.6, (255, 0, 0))
        assert np.hypot(found[0] - 60.3 - k, found[1] - 50.6) < 0.3, (k, found)


@needs_ffmpeg
def test_interrupted_ffmpeg_write_leaves_nothing(tmp_path):
    """Ctrl-C while frames come in: the interrupt goes through, ffmpeg is stopped, no file, no partial file."""
    def interrupted():
        yield from disc_frames(5, 64, 48, (20, 20))
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_video_ffmpeg(tmp_path / "o.mp4", interrupted(), fps=25.0, frame_size=(64, 48))
    assert list(tmp_path.iterdir()) == []


@needs_ffmpeg
def test_ffmpeg_writer_refuses_a_wrong_frame_size(tmp_path):
    with pytest.raises(Exception, match="are 64x48, but 80x60 was given"):
        write_video_ffmpeg(tmp_path / "o.mp4", disc_frames(2, 64, 48, (20, 20)), fps=25.0, frame_size=(80, 60))
    assert list(tmp_path.iterdir()) == []


@needs_ffmpeg
def test_an_ffmpeg_without_libx264_writes_mpeg4(straight_video, truth_points, tmp_path, capsys, monkeypatch):
    """An ffmpeg listing no libx264 (a real ffmpeg behind a script that hides it): MPEG-4 part 2, same frames."""
    script = tmp_path / "ffmpeg-no-x264"
    script.write_text(f'#!/bin/sh\ncase "$*" in *-encoders*) {shutil.which("ffmpeg")} "$@" | grep -v libx264; '
                      f'exit 0;; esac\nexec {shutil.which("ffmpeg")} "$@"\n')
    script.chmod(0o755)
    monkeypatch.setenv(FFMPEG_ENV, str(script))
    points_csv = write_points_csv(truth_points, tmp_path / "points.csv")
    out = tmp_path / "o.mp4"
    code, _, err = cli(["overlay", straight_video.path, "--points", points_csv, "--out", out], capsys)
    assert code == 0 and "warning" not in err and fourcc(out) in ("fmp4", "mp4v")
    frames = decode_all(out)
    assert len(frames) == straight_video.scene.n_frames
    row = truth_points.set_index("frame").loc[45]
    found = disc_centroid(frames[45], row["head_x_px"], row["head_y_px"], KEYPOINT_COLOURS["head"])
    assert np.hypot(found[0] - row["head_x_px"], found[1] - row["head_y_px"]) < 0.6
