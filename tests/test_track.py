"""Automatic head / mid / tail tracking against synthetic truth (fishtrack.points.tracker).

Truth comes from `fishtrack.synth.scene` (exact, analytic geometry rendered anti-aliased and
encoded as real MJPG), never from the tracker itself. Tolerances are the figures the
README states, with a margin for these short, small clips.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig, TrackConfig
from fishtrack.io.tables import read_json, read_points_csv
from fishtrack.points.tracker import detect_points, resolve_head_tail
from fishtrack.schema import POINT_COLUMNS
from fishtrack.video.reader import write_video


def _errors(points: pd.DataFrame, truth: pd.DataFrame):
    m = truth.merge(points, on="frame", suffixes=("_t", ""))
    inview = m["in_view_frac"].to_numpy() >= 0.999 if "in_view_frac" in m else np.ones(len(m), bool)
    err = {k: np.hypot(m[f"{k}_x_px"] - m[f"{k}_x_px_t"], m[f"{k}_y_px"] - m[f"{k}_y_px_t"]).to_numpy()
           for k in ("head", "mid", "tail")}
    swap = (np.hypot(m.head_x_px - m.tail_x_px_t, m.head_y_px - m.tail_y_px_t)
            < np.hypot(m.head_x_px - m.head_x_px_t, m.head_y_px - m.head_y_px_t)).to_numpy()
    return m, inview, err, swap


def _track(sv, **kw):
    return pipeline.track_points(sv.path, selection=SelectionConfig(), **kw)


@pytest.mark.parametrize("fixture", ["straight_video", "light_on_dark_video", "still_video"])
def test_accuracy_and_no_swaps(fixture, request):
    sv = request.getfixturevalue(fixture)
    pts = _track(sv)
    assert list(pts.columns) == list(POINT_COLUMNS)
    m, inview, err, swap = _errors(pts, sv.truth)
    found = np.isfinite(m.head_x_px.to_numpy())
    assert found[inview].mean() >= 0.99
    ok = inview & found
    assert np.median(err["head"][ok]) <= 0.8
    assert np.median(err["mid"][ok]) <= 1.0
    assert np.median(err["tail"][ok]) <= 0.8
    assert np.percentile(err["head"][ok], 95) <= 1.5
    assert np.percentile(err["mid"][ok], 95) <= 2.0
    assert np.percentile(err["tail"][ok], 95) <= 1.5
    assert not swap[found].any()
    # width perpendicular to the midline at the widest section
    rel = (m.width_px - m.width_px_t) / m.width_px_t
    assert abs(np.nanmedian(rel[ok])) <= 0.03
    assert (pts.source == "auto").all()
    assert pts.quality.between(0, 1).all()


def test_trout_blunt_head_mid_at_the_true_widest_point(synth_video):
    """The trout preset: a blunt head widest at 0.2 body lengths and a long, gently
    tapering body, so the top of the width profile (>= 95 % of the maximum) spans 0.18
    body lengths, far steeper on the head side. The widest point is its vertex, not the
    middle of that stretch (7.7 px behind, on this 265 px fish)."""
    sv = synth_video("trout")
    pts = _track(sv)
    m, inview, err, swap = _errors(pts, sv.truth)
    found = np.isfinite(m.head_x_px.to_numpy())
    ok = inview & found
    assert found[inview].mean() >= 0.99
    assert np.median(err["mid"][ok]) <= 1.0
    assert np.percentile(err["mid"][ok], 95) <= 3.0
    assert not swap[found].any()


def test_arc_bent_body(arc_video):
    pts = _track(arc_video)
    m, inview, err, swap = _errors(pts, arc_video.truth)
    ok = inview & np.isfinite(m.head_x_px.to_numpy())
    assert ok.mean() >= 0.99
    assert np.median(err["mid"][ok]) <= 1.0
    assert np.median(err["tail"][ok]) <= 0.8
    assert np.median(err["head"][ok]) <= 1.0
    assert np.percentile(err["tail"][ok], 95) <= 1.5
    assert not swap[ok].any()


def test_colour_robot_on_rippling_blue_tank(colour_video):
    """Red robot, blue water, moving caustics: found, no swaps, the issue's mid targets."""
    pts = _track(colour_video)
    m, inview, err, swap = _errors(pts, colour_video.truth)
    found = np.isfinite(m.head_x_px.to_numpy())
    ok = inview & found
    assert found[inview].mean() >= 0.99
    assert not swap[found].any()
    assert np.median(err["head"][ok]) <= 1.0
    assert np.median(err["mid"][ok]) <= 1.0
    assert np.percentile(err["mid"][ok], 95) <= 3.0
    assert np.median(err["tail"][ok]) <= 1.0
    assert np.percentile(err["tail"][ok], 95) <= 4.0


def test_fish_leaving_frame_is_nan_or_correct(leaving_video):
    pts = _track(leaving_video)
    m, inview, err, swap = _errors(pts, leaving_video.truth)
    found = np.isfinite(m.head_x_px.to_numpy())
    worst = np.fmax.reduce([err[k] for k in err])  # NaN where no point is reported
    # a frame with the fish partly out of view: each point NaN (cut by the edge, see
    # test_edge_cut.py), or right to within 3 px
    partly = ~inview
    assert not (worst[partly] > 3.0).any()
    assert (~inview).sum() > 0 and (~found).sum() > 0  # it did leave, and its head was cut
    none = pts[["head_x_px", "mid_x_px", "tail_x_px"]].isna().all(axis=1)
    assert none.any() and (pts.quality[none] == 0).all()
    # whole until the snout is 2.6 px from the edge (frame 48): still found
    assert found[inview].mean() >= 0.99


def test_fish_entering_tail_first_with_a_faint_fin_is_nan_or_correct(synth_video):
    """Swimming in from the right edge, tail first, the caudal fin at 15 % opacity: while
    the fin is cut by the edge the body is whole and well inside, so only the faint fin's
    pixels on the edge column tell that the tail tip is not in view."""
    sv = synth_video("leaving", options=("start_x_px=300", "heading0_deg=180", "fin_alpha=0.15",
                                         "n_frames=40", "ramp_s=0.0"))
    pts = _track(sv)
    m, inview, err, swap = _errors(pts, sv.truth)
    found = np.isfinite(m.head_x_px.to_numpy())
    worst = np.fmax.reduce([err[k] for k in err])  # each point NaN (cut) or right
    partly = ~inview & found
    assert (~inview).sum() >= 10
    assert not (worst[partly] > 3.0).any()
    assert found[inview].mean() >= 0.99


def test_no_fish_gives_nan_rows_and_goes_on(tmp_path):
    rng = np.random.default_rng(0)
    frames = [np.clip(180 + rng.normal(0, 2, (60, 80, 3)), 0, 255).astype(np.uint8) for _ in range(12)]
    path = write_video(tmp_path / "empty.avi", frames, fps=25.0, codec="ffv1")
    out = pipeline.run_track(path, out_dir=tmp_path / "out", selection=SelectionConfig())
    pts = read_points_csv(out)
    assert len(pts) == 12
    assert pts[["head_x_px", "mid_x_px", "tail_x_px"]].isna().all().all()
    assert (pts.quality == 0).all()
    info = read_json(tmp_path / "out" / "track.json")
    assert info["tracker"]["n_frames_missing"] == 12


def _draw_fish(img, head, tail, width, value):
    """A tapered dark fish: wide head end, pointed tail (polygon, exact vertices)."""
    import cv2

    head, tail = np.asarray(head, float), np.asarray(tail, float)
    d = (tail - head) / np.linalg.norm(tail - head)
    n = np.array([-d[1], d[0]])
    s = np.linspace(0, 1, 40)
    half = 0.5 * width * np.where(s < 0.25, np.sqrt(np.clip(s / 0.25, 0, 1)), (1 - s) / 0.75 * 0.9 + 0.1)
    half[0] = 0
    axis = head[None] + np.linalg.norm(tail - head) * s[:, None] * d[None]
    poly = np.vstack([axis + half[:, None] * n, (axis - half[:, None] * n)[::-1]])
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], value, lineType=cv2.LINE_AA, shift=4)


def test_two_blobs_keeps_the_fish_not_the_decoy():
    """A fish plus a moving round decoy (a reflection-like bright-dark spot) of similar area."""
    import cv2

    frames, truth = [], []
    for t in range(40):
        img = np.full((120, 200, 3), 200, np.uint8)
        hx = 40 + 2.0 * t
        head, tail = (hx + 50, 60.0), (hx, 60.0)
        _draw_fish(img, head, tail, 14, (60, 60, 60))
        cv2.circle(img, (int(170 - t), 20 + t // 4), 8, (60, 60, 60), -1, cv2.LINE_AA)
        frames.append((t, img))
        truth.append((head, tail))
    pts = detect_points(frames, fps=25.0)
    h = pts[["head_x_px", "head_y_px"]].to_numpy()
    true_h = np.array([tr[0] for tr in truth])
    true_t = np.array([tr[1] for tr in truth])
    found = np.isfinite(h).all(axis=1)
    assert found.mean() >= 0.95
    assert np.all(np.hypot(*(h[found] - true_h[found]).T) < 3.0)
    tl = pts[["tail_x_px", "tail_y_px"]].to_numpy()
    assert np.all(np.hypot(*(tl[found] - true_t[found]).T) < 3.0)


def test_slow_u_turn_identity_follows():
    """The fish turns 180 degrees slowly in place: the head stays the head throughout."""
    frames, true_heads = [], []
    c = np.array([100.0, 80.0])
    for t in range(60):
        ang = np.pi * t / 59
        d = np.array([np.cos(ang), np.sin(ang)])
        head, tail = c + 28 * d, c - 28 * d
        img = np.full((160, 200, 3), 210, np.uint8)
        _draw_fish(img, head, tail, 14, (50, 50, 50))
        frames.append((t, img))
        true_heads.append(head)
    pts = detect_points(frames, fps=25.0)
    h = pts[["head_x_px", "head_y_px"]].to_numpy()
    err = np.hypot(*(h - np.array(true_heads)).T)
    assert np.isfinite(err).all()
    assert np.all(err < 3.0)


def test_resolve_head_tail_single_ambiguous_frame_cannot_flip_the_rest():
    n = 50
    t = np.arange(n)
    a = np.column_stack([10.0 + t, np.full(n, 50.0)])  # A leads: moving +x, A ahead
    b = a - [40.0, 0.0]
    centre = 0.5 * (a + b)
    evidence = np.full(n, 0.3)
    evidence[25] = -5.0  # one frame whose shape says the opposite, strongly
    head_is_a = resolve_head_tail(a, b, centre, evidence, np.full(n, 40.0))
    assert head_is_a.all()
    # labels given swapped in some frames (as the outline ends come out): still consistent
    sw = (t % 7) == 3
    a2, b2 = np.where(sw[:, None], b, a), np.where(sw[:, None], a, b)
    ev2 = np.where(sw, -evidence, evidence)
    res = resolve_head_tail(a2, b2, centre, ev2, np.full(n, 40.0))
    head = np.where(res[:, None], a2, b2)
    assert np.allclose(head, a)


def test_resolve_head_tail_gaps_and_all_missing():
    nan = np.full((5, 2), np.nan)
    assert resolve_head_tail(nan, nan, nan, np.zeros(5), np.full(5, np.nan)).shape == (5,)


def test_detect_points_empty_iterable():
    pts = detect_points([], fps=30.0)
    assert list(pts.columns) == list(POINT_COLUMNS) and len(pts) == 0


def test_grey_footage_is_tracked_from_the_jpeg_luma_with_the_same_points(straight_video, colour_video):
    """Grey MJPG is decoded from the JPEG luma alone; the points must not depend on it
    (the colour decode's green channel and the luma differ by rounding only)."""
    from fishtrack.video.reader import open_video

    diag: dict = {}
    pts = _track(straight_video, diagnostics=diag, config=TrackConfig(background="warmup"))
    assert diag["decoded"] == "grey, JPEG luma"
    with open_video(straight_video.path) as v:  # RGB frames, as stored
        rgb = detect_points(v.iter_frames(), config=TrackConfig(background="warmup"))
    cols = ["head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px"]
    a, b = pts[cols].to_numpy(), rgb[cols].to_numpy()
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.nanmedian(np.abs(a - b)) < 0.01 and np.nanmax(np.abs(a - b)) < 0.5
    diag = {}
    pipeline.track_points(colour_video.path, selection=SelectionConfig(end=10), diagnostics=diag)
    assert diag["decoded"] == "as stored"


def test_track_config_is_recorded(tmp_path, lossless_video):
    out = pipeline.run_track(lossless_video.path, out_dir=tmp_path / "t", selection=SelectionConfig(end=20),
                             config=TrackConfig(flip_cost=10.0))
    info = read_json(tmp_path / "t" / "track.json")
    assert info["track_config"]["flip_cost"] == 10.0
    assert info["tracker"]["n_frames"] == 21
    assert len(read_points_csv(out)) == 21


def test_camera_shift_on_a_textured_tank_is_registered():
    """The whole view jitters by up to 3 px over a textured floor: registration keeps the points."""
    import cv2

    rng = np.random.default_rng(3)
    h, w = 140, 220
    tex = cv2.GaussianBlur(rng.normal(0, 1, (h + 40, w + 40)).astype(np.float32), (0, 0), 3)
    tex = np.clip(170 + 40 * tex / tex.std(), 0, 255)
    frames, heads, tails = [], [], []
    shift = np.zeros(2)
    for t in range(60):
        shift = np.clip(shift + rng.normal(0, 0.6, 2), -3, 3)
        m = np.float32([[1, 0, -20 + shift[0]], [0, 1, -20 + shift[1]]])
        img = np.repeat(cv2.warpAffine(tex, m, (w, h), flags=cv2.INTER_LINEAR)[..., None], 3, -1).astype(np.uint8)
        head, tail = np.array([110 + 1.5 * t, 70.0]) + shift, np.array([60 + 1.5 * t, 70.0]) + shift
        _draw_fish(img, head, tail, 14, (40, 40, 40))
        frames.append((t, img))
        heads.append(head)
        tails.append(tail)
    diag = {}
    pts = detect_points(frames, fps=25.0, diagnostics=diag)
    assert diag["registered"] and diag["max_camera_shift_px"] > 1.0
    eh = np.hypot(*(pts[["head_x_px", "head_y_px"]].to_numpy() - np.array(heads)).T)
    et = np.hypot(*(pts[["tail_x_px", "tail_y_px"]].to_numpy() - np.array(tails)).T)
    assert np.isfinite(eh).mean() >= 0.95
    assert np.nanmedian(eh) <= 1.5 and np.nanmedian(et) <= 1.5
    assert np.nanpercentile(et, 95) <= 3.0


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "fishtrack", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_cli_track_writes_points_and_report(tmp_path, lossless_video):
    out = tmp_path / "trial"
    r = _cli("track", lossless_video.path, "--out", out, "--end", 15, "--fps", 30)
    assert r.returncode == 0, r.stderr
    pts = read_points_csv(out / "points.csv")
    assert len(pts) == 16 and np.isfinite(pts.head_x_px).mean() >= 0.9
    info = read_json(out / "track.json")
    assert info["tracker"]["n_frames"] == 16 and "calibration" in info


def test_cli_track_bad_inputs_one_line_errors(tmp_path):
    r = _cli("track", tmp_path / "missing.avi", "--out", tmp_path / "o")
    assert r.returncode == 1
    assert "missing.avi" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    (tmp_path / "junk.avi").write_bytes(b"not a video at all" * 10)
    r = _cli("track", tmp_path / "junk.avi", "--out", tmp_path / "o")
    assert r.returncode == 1 and "junk.avi" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "points.csv").exists()


def test_track_config_bad_background_mode(lossless_video):
    from fishtrack.errors import UsageError

    with pytest.raises(UsageError, match="background must be one of clip, warmup, but got 'median'"):
        pipeline.track_points(lossless_video.path, selection=SelectionConfig(),
                              config=TrackConfig(background="median"))


@pytest.mark.parametrize("kind", ["gray2d", "uint16-12bit"])
def test_single_channel_and_16_bit_frames(kind):
    """Image sequences may be (H, W) or 16-bit (here 12-bit data in uint16)."""
    frames, heads, tails = [], [], []
    for t in range(30):
        img = np.full((100, 160, 3), 200, np.uint8)
        head, tail = (70 + 1.5 * t, 50.0), (30 + 1.5 * t, 50.0)
        _draw_fish(img, head, tail, 12, (50, 50, 50))
        f = img[..., 0].copy() if kind == "gray2d" else img[..., 0].astype(np.uint16) * 16
        frames.append((t, f))
        heads.append(head)
        tails.append(tail)
    pts = detect_points(frames, fps=25.0)
    eh = np.hypot(*(pts[["head_x_px", "head_y_px"]].to_numpy() - np.array(heads)).T)
    et = np.hypot(*(pts[["tail_x_px", "tail_y_px"]].to_numpy() - np.array(tails)).T)
    assert np.isfinite(eh).all()
    assert np.median(eh) < 1.5 and np.median(et) < 1.5


def _moving_fish_frames(n, draw_extra, size=(120, 220), bg=205, fish=(45, 45, 45), noise=0.0, seed=0, speed=1.5):
    rng = np.random.default_rng(seed)
    frames, truth = [], []
    for t in range(n):
        img = np.full(size + (3,), bg, np.uint8)
        head, tail = np.array([120 + speed * t, 60.0]), np.array([70 + speed * t, 60.0])
        _draw_fish(img, head, tail, 14, fish)
        tip = draw_extra(img, head, tail)
        if noise:
            img = np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8)
        frames.append((t, img))
        truth.append((head, tip if tip is not None else tail))
    return frames, np.array([h for h, _ in truth]), np.array([tl for _, tl in truth])


def test_faint_thin_tail_beyond_the_mask_is_followed():
    """A larva-like fin fold: a 2 px wide, faint (contrast 25 of 160) extension of the tail."""
    import cv2

    def fold(img, head, tail):
        end = tail - np.array([30.0, 0.0])
        cv2.line(img, (int(tail[0] * 16), int(tail[1] * 16)), (int(end[0] * 16), int(end[1] * 16)),
                 (180, 180, 180), 2, cv2.LINE_AA, shift=4)
        return end

    # fast enough to uncover its own length within the clip (the background needs that)
    frames, heads, tips = _moving_fish_frames(40, fold, size=(120, 320), noise=2.0, speed=4.0)
    pts = detect_points(frames, fps=25.0)
    et = np.hypot(*(pts[["tail_x_px", "tail_y_px"]].to_numpy() - tips).T)
    eh = np.hypot(*(pts[["head_x_px", "head_y_px"]].to_numpy() - heads).T)
    assert np.isfinite(et).all()
    assert np.median(et) < 2.5  # the outline stops at the body (the fold is below its level)
    assert np.median(eh) < 1.0


def test_pectoral_fin_is_not_taken_for_an_end():
    """A semi-transparent fin (a third of the body's contrast, a fifth of its length) sticking
    out sideways from the front half, as a sunfish's pectoral."""
    import cv2

    def pectoral(img, head, tail):
        base = head + 0.3 * (tail - head)
        poly = np.array([base + [-3, 5], base + [3, 5], base + [-5, 16]]) * 16
        overlay = img.copy()
        cv2.fillPoly(overlay, [poly.astype(np.int32)], (155, 155, 155), lineType=cv2.LINE_AA, shift=4)
        img[:] = overlay
        return None

    frames, heads, tails = _moving_fish_frames(40, pectoral)
    pts = detect_points(frames, fps=25.0)
    eh = np.hypot(*(pts[["head_x_px", "head_y_px"]].to_numpy() - heads).T)
    et = np.hypot(*(pts[["tail_x_px", "tail_y_px"]].to_numpy() - tails).T)
    assert np.isfinite(eh).all()
    assert np.max(eh) < 3.0 and np.max(et) < 3.0


def test_resolve_head_tail_misleading_stretch_cannot_buy_a_flip_mid_clip():
    """A fish starting from rest whose shape evidence is wrong for 100 frames, right for
    the last 60: the ends always match unambiguously, so the labelling is one and the
    same for the whole clip (which way is the evidence's business), never a flip."""
    n = 160
    t = np.arange(n)
    a = np.column_stack([100.0 + 0.02 * t, np.full(n, 50.0)])  # nearly at rest
    b = a - [40.0, 0.0]
    evidence = np.where(t < 100, -0.5, 0.5)
    head_is_a = resolve_head_tail(a, b, 0.5 * (a + b), evidence, np.full(n, 40.0))
    assert head_is_a.all() or (~head_is_a).all()


SAMPLES = Path(__file__).parent.parent / "sample_videos"


@pytest.mark.parametrize("name, mid_bound_px", [("colour_robot", 1.0), ("straight", 0.5), ("arc", 0.5)])
def test_committed_sample_videos(name, mid_bound_px):
    """The committed samples against their synth truth. colour_robot.avi: a red robot
    starting from rest on a rippling blue tank, circling over the same water (the fish is
    in the per-pixel median of the background samples, or half in it; caustics)."""
    truth = pd.read_csv(SAMPLES / f"{name}.truth.csv")
    pts = pipeline.track_points(SAMPLES / f"{name}.avi", selection=SelectionConfig())
    m, inview, err, swap = _errors(pts, truth)
    found = np.isfinite(m.head_x_px.to_numpy())
    ok = inview & found
    assert found[inview].mean() >= 0.99
    assert not swap[found].any()
    assert np.median(err["head"][ok]) <= 1.0
    assert np.median(err["mid"][ok]) <= mid_bound_px
    assert np.median(err["tail"][ok]) <= 1.0
    # the 95th-percentile targets (colour_robot's head was 5.2 px while its
    # background held a red-blue blend along the robot's path)
    assert np.percentile(err["head"][ok], 95) <= 3.0
    assert np.percentile(err["mid"][ok], 95) <= 3.0
    assert np.percentile(err["tail"][ok], 95) <= 4.0
    rel = np.nanmedian(m.width_px[ok]) / np.nanmedian(m.width_px_t[ok]) - 1.0
    assert abs(rel) <= 0.02


def test_observations_keep_committed_rows_only_and_join_in_order():
    """A slot not committed (a warm-up frame of a chunk) is overwritten by the next
    frame's; a frame without a fish reads NaN whatever was written into its slot; chunks
    joined give the rows of one pass, in order; the store grows past its capacity."""
    from fishtrack.points.tracker import Observations

    def run(frames):
        obs = Observations(41, capacity=2)
        for i in frames:
            values, line = obs.slot()
            values[:] = i
            line[:] = -i
            if i == 3:
                continue  # tracked, not kept
            obs.commit(i, found=i != 5)
        return obs

    whole = run(range(10))
    assert whole.frames.tolist()[:len(whole)] == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    assert whole.found[:len(whole)].tolist() == [True] * 4 + [False] + [True] * 4
    length = whole.get("length")
    assert np.isnan(length[4]) and length[3] == 4.0 and length[-1] == 9.0
    assert whole.get("mid").shape == (9, 2)
    joined = Observations.concatenate([run(range(0, 6)).trimmed(), run(range(6, 10)).trimmed()])
    assert len(joined) == len(whole)
    for name in ("frames", "found", "values", "midlines"):
        np.testing.assert_array_equal(getattr(joined, name), getattr(whole, name)[:len(whole)])


def _observations(lines):
    """Tracker observations holding these midlines, end A first (None: no fish)."""
    from fishtrack.points.tracker import Observations

    obs = Observations(41, capacity=4)  # small: the store must grow on the way
    for i, line in enumerate(lines):
        _, slot_line = obs.slot()
        if line is not None:
            slot_line[:] = line
        obs.commit(i, line is not None)
    return obs


def test_mid_is_held_at_its_running_median_distance_behind_the_snout():
    """Per-frame widest points jittering +-2 px along a straight body, head first or
    reversed, give mid exactly at the median distance (12 px) behind the moving snout."""
    from fishtrack.points.tracker import _steady_mid

    n, d = 30, 12.0
    jitter = np.array([2.0, -2.0, 0.0] * 10)
    head = np.column_stack([100.0 + 3.0 * np.arange(n), np.full(n, 50.0)])  # swims along +x
    head_is_a = np.arange(n) % 4 < 2
    lines, mid = [], np.full((n, 2), np.nan)
    for i in range(n):
        line = head[i] - np.outer(np.linspace(0.0, 60.0, 41), [1.0, 0.0])  # snout to tail
        if i == 7:
            lines.append(None)  # no fish
            continue
        lines.append(line if head_is_a[i] else line[::-1])
        mid[i] = head[i] - [d + jitter[i], 0.0]
    mid[9] = np.nan  # a refused frame
    obs = _observations(lines)
    out = _steady_mid(obs, mid, head, head_is_a, 15)
    good = np.isfinite(mid).all(axis=1)
    assert np.allclose(out[good, 0], head[good, 0] - d, atol=1e-4)
    assert np.allclose(out[good, 1], 50.0)
    assert np.isnan(out[[7, 9]]).all()
    assert np.array_equal(_steady_mid(obs, mid, head, head_is_a, 1), mid, equal_nan=True)


def test_a_suddenly_longer_body_takes_the_strict_tail_tip():
    """A body 60 px long whose tail ray overshoots to 70 px in one frame (light on the fin)
    takes the strict tip there; a 2 px longer frame and an overshoot without a strict
    alternative (a followed fin fold) keep their tips."""
    from fishtrack.points.tracker import _steady_tail

    n = 20
    head = np.column_stack([200.0 + 2.0 * np.arange(n), np.full(n, 80.0)])
    reach = np.full(n, 60.0)
    reach[5], reach[9], reach[12] = 70.0, 62.0, 72.0
    strict_reach = np.full(n, 60.0)
    strict_reach[9], strict_reach[12] = 61.0, 72.0
    head_is_a = np.arange(n) % 3 != 0
    lines = []
    for i in range(n):
        line = head[i] - np.outer(np.linspace(0.0, reach[i], 41), [1.0, 0.0])
        lines.append(line if head_is_a[i] else line[::-1])
    obs = _observations(lines)
    tail = head - np.column_stack([reach, np.zeros(n)])
    strict = head - np.column_stack([strict_reach, np.zeros(n)])
    out = _steady_tail(obs, tail, strict, head, head_is_a, 15)
    assert np.allclose(out[5], strict[5])
    changed = np.flatnonzero(np.abs(out - tail).max(axis=1) > 1e-9)
    assert changed.tolist() == [5]
