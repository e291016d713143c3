"""Background model, foreground and midline (fishtrack.points.segment) on drawn shapes with known answers."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from fishtrack.points.segment import blob_contrast, difference_image, estimate_background, find_blobs, measure_midline


def _ellipse_frame(shape, centre, axes, angle_deg, bg, fg):
    img = np.empty(shape + (3,), np.uint8)
    img[:] = bg
    cv2.ellipse(img, (int(centre[0] * 16), int(centre[1] * 16)), (int(axes[0] * 16), int(axes[1] * 16)),
                angle_deg, 0, 360, fg, -1, cv2.LINE_AA, shift=4)
    return img


def _moving_samples(n=20, bg=(200, 200, 200), fg=(50, 50, 50), shape=(90, 160)):
    return np.stack([_ellipse_frame(shape, (20 + 6 * k, 45), (14, 5), 0, bg, fg) for k in range(n)])


def test_median_background_of_a_moving_fish_is_clean():
    samples = _moving_samples()
    bg = estimate_background(samples)
    assert bg.polarity == -1 and not bg.is_color
    # the background everywhere equals the empty tank to within a level
    assert np.abs(bg.image[..., 0] - 200).max() <= 1.0


@pytest.mark.parametrize("bg_level, fg_level, polarity", [(200, 50, -1), (40, 210, 1)])
def test_polarity_is_detected(bg_level, fg_level, polarity):
    samples = _moving_samples(bg=(bg_level,) * 3, fg=(fg_level,) * 3)
    bg = estimate_background(samples)
    assert bg.polarity == polarity
    d = difference_image(samples[3], bg)
    # the fish stands out by its full contrast; the empty tank by nothing
    assert d[45, 38] == pytest.approx(abs(bg_level - fg_level), abs=2)
    assert d[10, 10] == pytest.approx(0, abs=1)


def test_fish_that_never_moves_is_removed_from_the_background():
    """A flume: the fish holds station in every sample; only its tail flicks."""
    frames = []
    for k in range(20):
        img = _ellipse_frame((100, 180), (80, 50), (40, 9), 0, (210, 210, 210), (40, 40, 40))
        tail_y = 50 + (6 if k % 2 else -6)
        cv2.line(img, (118, 50), (140, tail_y), (40, 40, 40), 3, cv2.LINE_AA)
        frames.append(img)
    bg = estimate_background(np.stack(frames))
    assert bg.method.endswith("inpaint")
    # the body's region now holds the tank's level, so the resting fish is foreground
    assert abs(bg.image[50, 80, 0] - 210) < 10
    d = difference_image(frames[0], bg)
    assert d[50, 80] > 120


def test_colour_robot_on_blue_water_of_equal_luminance():
    """Red on blue with about the same grey level: found in colour, invisible in grey."""
    red, blue = (200, 40, 40), (40, 95, 190)
    gray = lambda c: 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]  # noqa: E731
    assert abs(gray(red) - gray(blue)) < 10
    samples = _moving_samples(bg=blue, fg=red)
    bg = estimate_background(samples)
    assert bg.is_color
    d = difference_image(samples[3], bg)
    assert d[45, 38] > 60
    assert d[10, 10] < 3


def test_colour_background_where_the_fish_lay_in_half_the_samples_is_the_water():
    """A red robot on blue water lies along a thin band (2 px, too thin for the ghost
    mask's opening) in exactly half of 30 samples, and swims elsewhere in the others.
    The per-pixel median there is a blend of red and blue; the background must be the
    water (the median of the samples showing it), and the band must not be down-weighted
    as a fluctuating background (which would dim the fish itself there)."""
    water, red = np.array([40, 80, 170], np.float32), np.array([205, 45, 40], np.float32)
    rng = np.random.default_rng(0)
    frames = []
    for k in range(30):
        img = np.broadcast_to(water, (60, 100, 3)).copy()
        x = 5 + 3 * k  # a robot swimming by, so that its colour is learned
        img[8:18, x:x + 14] = red
        if k < 15:
            img[40:42, 10:90] = red  # lying edge-on along the band
        frames.append(np.clip(img + rng.normal(0, 1.5, img.shape), 0, 255).astype(np.uint8))
    bg = estimate_background(np.stack(frames))
    assert bg.is_color
    band = bg.image[40:42, 12:88].reshape(-1, 3)
    assert np.abs(band - water).max() < 4.0
    assert bg.weight[40:42, 12:88].min() > 0.9


def test_brightness_flicker_is_down_weighted_in_colour():
    red, blue = (200, 40, 40), (40, 95, 190)
    rng = np.random.default_rng(1)
    samples = _moving_samples(bg=blue, fg=red).astype(np.float32)
    samples *= rng.uniform(0.85, 1.15, (len(samples), 1, 1, 1))  # whole-frame flicker
    samples = np.clip(samples, 0, 255).astype(np.uint8)
    bg = estimate_background(samples)
    assert bg.luma_weight < 1.0
    frame = np.clip(samples[5].astype(np.float32) * 1.15, 0, 255).astype(np.uint8)
    d = difference_image(frame, bg)
    fish = d[45, 50]
    water = np.percentile(d[5:20, :], 95)
    assert fish > 5 * water


@pytest.mark.parametrize("colour", [False, True])
def test_a_window_of_the_difference_is_the_same_window_of_the_whole_frame_difference(colour):
    """Invariance: the difference over a roi equals the full-frame difference cut to it,
    for grey (a 2-D frame, as the luma decoder gives) and colour frames, windows at the
    corners included; a camera shift of 0 changes nothing."""
    samples = (_moving_samples(bg=(40, 95, 190), fg=(200, 40, 40)) if colour else _moving_samples())
    bg = estimate_background(samples if colour else samples[..., 1])
    frame = samples[3] if colour else np.ascontiguousarray(samples[3][..., 1])
    whole = difference_image(frame, bg)
    h, w = whole.shape
    for x0, y0, x1, y1 in [(0, 0, w, h), (0, 0, 17, 9), (w - 23, h - 11, w, h), (30, 35, 61, 58)]:
        part = difference_image(frame, bg, (x0, y0, x1, y1))
        assert part.shape == (y1 - y0, x1 - x0)
        assert np.array_equal(part, whole[y0:y1, x0:x1])
        assert np.array_equal(difference_image(frame, bg, (x0, y0, x1, y1), shift=(0.0, 0.0)), part)


def test_difference_of_a_frame_in_any_layout_is_that_of_its_grey_or_colour_content():
    """A grey frame as (H, W), (H, W, 1) or R = G = B (H, W, 3), 8-bit or float, gives the
    same difference against a grey background; a grey frame against a colour background
    is differenced as R = G = B."""
    samples = _moving_samples()
    bg = estimate_background(samples[..., 1])
    grey = np.ascontiguousarray(samples[3][..., 1])
    want = difference_image(grey, bg, (10, 20, 70, 60))
    for frame in (grey[..., None], samples[3], grey.astype(np.float32)):
        np.testing.assert_array_equal(difference_image(frame, bg, (10, 20, 70, 60)), want)
    colour = estimate_background(_moving_samples(bg=(40, 95, 190), fg=(200, 40, 40)))
    flat = np.full(samples.shape[1:3], 120, np.uint8)
    np.testing.assert_array_equal(difference_image(flat[..., None], colour),
                                  difference_image(np.repeat(flat[..., None], 3, -1), colour))


def test_difference_refuses_a_frame_of_another_size_and_a_roi_outside_it():
    samples = _moving_samples()
    bg = estimate_background(samples)
    h, w = samples.shape[1:3]
    with pytest.raises(ValueError, match=f"frame of {w} x {h} px like the background, but got {w - 1} x {h}"):
        difference_image(samples[3][:, :-1], bg)
    for roi in [(0, 0, w + 1, 10), (-1, 0, 10, 10), (5, 5, 5, 10)]:
        with pytest.raises(ValueError, match=r"roi \(x0, y0, x1, y1\) inside the"):
            difference_image(samples[3], bg, roi)


def test_find_blobs_hysteresis_keeps_faint_fin_and_rejects_noise():
    diff = np.zeros((60, 100), np.float32)
    diff[25:35, 20:60] = 100.0  # body
    diff[28:32, 60:75] = 20.0  # faint fin attached to it
    diff[5:8, 85:88] = 20.0  # faint speck alone
    blobs = find_blobs(diff, high=50.0, low=10.0, min_area=4, frame_shape=(60, 100))
    assert len(blobs) == 1
    b = blobs[0]
    assert b.area == 10 * 40 + 4 * 15
    assert b.x0 == 20 and b.mask.shape == (10, 55)
    assert not b.touches_border
    assert blob_contrast(b, diff) == 100.0
    assert b.elongation > 3


def test_find_blobs_flags_the_border():
    diff = np.zeros((40, 40), np.float32)
    diff[10:20, 0:15] = 80.0
    (b,) = find_blobs(diff, high=50.0, low=10.0, frame_shape=(40, 40))
    assert b.touches_border


def _membership_ellipse(shape, centre, a, b, angle_deg):
    """Anti-aliased filled ellipse as membership in [0, 1] (16x supersampled)."""
    s = 16
    big = np.zeros((shape[0] * s, shape[1] * s), np.uint8)
    cv2.ellipse(big, (int((centre[0] + 0.5) * s), int((centre[1] + 0.5) * s)), (int(a * s), int(b * s)),
                angle_deg, 0, 360, 255, -1)
    return cv2.resize(big, (shape[1], shape[0]), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


@pytest.mark.parametrize("angle", [0.0, 30.0, 115.0])
def test_midline_of_an_ellipse_tips_centre_and_width(angle):
    a, b, c = 30.0, 6.0, (50.0, 40.0)
    memb = _membership_ellipse((80, 100), c, a, b, angle)
    mask = (memb >= 0.5).astype(np.uint8)
    ml = measure_midline(mask, memb)
    assert ml is not None
    t = np.deg2rad(angle)
    tips = [np.array(c) + a * np.array([np.cos(t), np.sin(t)]), np.array(c) - a * np.array([np.cos(t), np.sin(t)])]
    got = sorted([ml.end_a, ml.end_b], key=lambda p: np.hypot(*(p - tips[0])))
    assert np.hypot(*(got[0] - tips[0])) < 0.6
    assert np.hypot(*(got[1] - tips[1])) < 0.6
    # widest section of an ellipse: its centre, width 2b, perpendicular to the axis
    assert np.hypot(*(ml.mid - c)) < 1.0
    assert ml.width_px == pytest.approx(2 * b, abs=0.35)
    assert ml.length_px == pytest.approx(2 * a, abs=1.5)


def test_midline_follows_a_strong_bend():
    """A C-shaped fish (half annulus): the midline is the centre arc, ends at the tips."""
    h, w = 120, 140
    s = 8
    big = np.zeros((h * s, w * s), np.uint8)
    cx, cy, r, half = 70.0, 40.0, 40.0, 5.0
    cv2.ellipse(big, (int((cx + 0.5) * s), int((cy + 0.5) * s)), (int((r + half) * s),) * 2, 0, 0, 180, 255, -1)
    cv2.ellipse(big, (int((cx + 0.5) * s), int((cy + 0.5) * s)), (int((r - half) * s),) * 2, 0, 0, 180, 0, -1)
    memb = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    mask = (memb >= 0.5).astype(np.uint8)
    ml = measure_midline(mask, memb)
    radius = np.hypot(ml.points[:, 0] - cx, ml.points[:, 1] - cy)
    inner = radius[3:-3]
    assert np.all(np.abs(inner - r) < 1.0)
    assert ml.length_px == pytest.approx(np.pi * r, rel=0.05)
    ends = sorted([ml.end_a, ml.end_b], key=lambda p: p[0])
    assert abs(ends[0][1] - cy) < 2.5 and abs(ends[1][1] - cy) < 2.5
    assert ends[0][0] == pytest.approx(cx - r, abs=2.0) and ends[1][0] == pytest.approx(cx + r, abs=2.0)


def _larva(h=80, w=160, s=8):
    """A body (ellipse) ending in a thin stalk (3 px wide) to x = 95.125 (pixel centres),
    and beyond it a faint fin fold (membership 0.35, 2 px wide) to x = 125.125: the
    body's membership and the membership with the fold. 8x supersampled."""
    big = np.zeros((h * s, w * s), np.float32)
    S = lambda v: int((v + 0.5) * s)  # noqa: E731
    cv2.ellipse(big, (S(45), S(40)), (20 * s, 7 * s), 0, 0, 360, 1.0, -1)
    cv2.rectangle(big, (S(60), S(40) - int(1.5 * s)), (S(95), S(40) + int(1.5 * s)), 1.0, -1)
    body = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    fold = np.zeros_like(big)
    cv2.rectangle(fold, (S(95), S(40) - s), (S(125), S(40) + s), 0.35, -1)
    return body, np.maximum(body, cv2.resize(fold, (w, h), interpolation=cv2.INTER_AREA))


def test_midline_follows_a_faint_fold_beyond_a_thin_end_in_a_ridge_window_of_any_size():
    body, ridge = _larva()
    mask = (body >= 0.5).astype(np.uint8)
    memb = np.where(cv2.dilate(mask, np.ones((5, 5), np.uint8)) > 0, body, 0).astype(np.float32)
    alone = measure_midline(mask, memb)
    whole = measure_midline(mask, memb, ridge_memb=ridge)
    tail = lambda ml: max([ml.end_a, ml.end_b], key=lambda p: p[0])  # noqa: E731
    assert tail(alone)[0] == pytest.approx(95.125, abs=0.3)  # the stalk's end: the mask's
    assert tail(whole)[0] == pytest.approx(125.125, abs=0.3) and abs(tail(whole)[1] - 40) < 0.3
    # the body in its own small window, the fold in the whole image (scaled, part of it)
    ys, xs = np.nonzero(mask)
    x0, y0, x1, y1 = xs.min() - 3, ys.min() - 3, xs.max() + 4, ys.max() + 4
    small = dict(offset=(x0, y0), ridge_origin=(x0, y0))
    for extra in ({"ridge_memb": ridge}, {"ridge_memb": 4 * ridge, "ridge_contrast": 4.0,
                                          "ridge_window": (10, 5, 150, 75)}):
        cut = measure_midline(np.ascontiguousarray(mask[y0:y1, x0:x1]), np.ascontiguousarray(memb[y0:y1, x0:x1]),
                              **small, **extra)
        for a, b in ((cut.end_a, whole.end_a), (cut.end_b, whole.end_b), (cut.mid, whole.mid)):
            np.testing.assert_allclose(a, b, atol=1e-6)


def test_a_ridge_window_outside_the_ridge_image_is_refused():
    body, ridge = _larva()
    mask = (body >= 0.5).astype(np.uint8)
    with pytest.raises(ValueError,
                       match=r"ridge_window \(0, 0, 200, 80\) is not .* inside ridge_memb of shape \(80, 160\)"):
        measure_midline(mask, body, ridge_memb=ridge, ridge_window=(0, 0, 200, 80))


def test_shape_evidence_points_at_the_wide_end():
    """A teardrop: blunt wide end at +x, thin end at -x."""
    h, w, s = 60, 120, 8
    big = np.zeros((h * s, w * s), np.uint8)
    xs = np.linspace(0, 1, 200)
    half = 10 * np.sqrt(np.clip(1 - xs, 0, 1)) * np.clip(xs * 4, 0, 1) ** 0.5
    top = np.column_stack([100 - 80 * xs, 30 - half])
    bot = np.column_stack([100 - 80 * xs, 30 + half])[::-1]
    poly = np.vstack([top, bot])
    cv2.fillPoly(big, [np.round((poly + 0.5) * s).astype(np.int32)], 255)
    memb = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    ml = measure_midline((memb >= 0.5).astype(np.uint8), memb)
    wide_end = ml.end_a if ml.shape_evidence > 0 else ml.end_b
    assert wide_end[0] > 90


def test_too_small_outline_returns_none():
    memb = np.zeros((10, 10), np.float32)
    memb[4:6, 4:6] = 1
    assert measure_midline((memb > 0).astype(np.uint8), memb) is None
