"""Synthetic videos: the rendered image agrees with the truth, the truth with the set motion.

Truth is checked against things derived independently of the renderer's geometry code:
hand-computed pixel coverages, the image itself (edge crossings, widths, centroids),
closed-form path geometry (circle radius, straight line), and the set frequency.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage, optimize

from fishtrack.errors import UsageError
from fishtrack.io.tables import read_points_csv
from fishtrack.synth import scene as synth
from fishtrack.video.reader import open_video

FAST = dict(width_px=240, height_px=180, n_frames=40)


def frames_of(scene, seed=0, frames=None):
    return dict(synth.render(scene, rng=np.random.default_rng(seed), frames=frames))


def darkness(frame, scene):
    """Fish coverage estimated from the image alone: (I - bg) projected on (fish - bg)."""
    bg, fish, _ = synth.colours(scene)
    diff = fish - bg
    return (frame.astype(float) - bg) @ diff / (diff @ diff)


def sample(img, x, y):
    """Bilinear samples of img at pixel coordinates (x right, y down, centre convention)."""
    return ndimage.map_coordinates(img, [np.atleast_1d(y), np.atleast_1d(x)], order=1, mode="nearest")


# == rasteriser =============================================================================
def test_polygon_coverage_hand_values():
    # rectangle x in [0.25, 2.75], y in [0, 1]; pixel j spans [j - 0.5, j + 0.5]
    rect = np.array([[0.25, 0.0], [2.75, 0.0], [2.75, 1.0], [0.25, 1.0]])
    cov = synth.polygon_coverage(rect, x0=0, y0=0, width=4, height=3, supersample=8)
    expected = np.array([
        [0.25 * 0.5, 0.5, 0.5, 0.25 * 0.5],
        [0.25 * 0.5, 0.5, 0.5, 0.25 * 0.5],
        [0.0, 0.0, 0.0, 0.0],
    ])
    np.testing.assert_allclose(cov, expected, atol=1e-12)
    assert cov.sum() == pytest.approx(2.5)  # the area


def test_polygon_coverage_window_offset_and_disk_centroid():
    rng = np.random.default_rng(0)
    for _ in range(5):
        cx, cy, r = rng.uniform(20, 30), rng.uniform(20, 30), rng.uniform(3, 8)
        th = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
        poly = np.c_[cx + r * np.cos(th), cy + r * np.sin(th)]
        cov = synth.polygon_coverage(poly, x0=10, y0=12, width=30, height=30, supersample=16)
        yy, xx = np.mgrid[12:42, 10:40]
        assert cov.sum() == pytest.approx(np.pi * r * r, rel=2e-3)
        # no half-pixel bias: the coverage centroid is the disk centre
        assert (cov * xx).sum() / cov.sum() == pytest.approx(cx, abs=0.01)
        assert (cov * yy).sum() / cov.sum() == pytest.approx(cy, abs=0.01)


# == the image agrees with the truth ===========================================================
@pytest.mark.parametrize("preset", ["straight", "arc", "s-curve"])
def test_width_measured_in_the_image_matches_width_px(preset):
    scene = dataclasses.replace(synth.PRESETS[preset], **FAST)
    truth = synth.truth(scene)
    frames = frames_of(scene, frames=range(0, 40, 7))
    for k, frame in frames.items():
        row = truth.iloc[k]
        d = darkness(frame, scene)
        h = row.heading_rad
        nx, ny = math.sin(h), math.cos(h)  # image normal of the body axis (y down)
        lam = np.arange(-2 * row.width_px, 2 * row.width_px, 0.02)
        prof = sample(d, row.mid_x_px + lam * nx, row.mid_y_px + lam * ny)
        width = prof.sum() * 0.02
        assert width == pytest.approx(row.width_px, abs=0.5), (preset, k)
        # and the mid point is the centre of that cross-section
        centre = (prof * lam).sum() / prof.sum()
        assert abs(centre) < 0.3, (preset, k)


def test_snout_is_the_front_edge_of_the_mask():
    scene = dataclasses.replace(synth.PRESETS["straight"], **FAST)
    truth = synth.truth(scene)
    for k, frame in frames_of(scene, frames=[0, 13, 26, 39]).items():
        row = truth.iloc[k]
        d = darkness(frame, scene)
        ux, uy = row.head_x_px - row.mid_x_px, row.head_y_px - row.mid_y_px
        n = math.hypot(ux, uy)
        ux, uy = ux / n, uy / n
        lam = np.arange(-6, 6, 0.01)
        prof = sample(d, row.head_x_px + lam * ux, row.head_y_px + lam * uy)
        edge = lam[np.argmax(prof < 0.5)]  # first point going forward that is mostly background
        assert abs(edge) < 0.35, k
        assert prof[lam < -3].min() > 0.9 and prof[lam > 3].max() < 0.1


def test_truncated_tail_tip_is_on_the_trailing_edge():
    scene = dataclasses.replace(synth.PRESETS["arc"], **FAST)
    assert scene.fin == "truncated"
    truth = synth.truth(scene)
    for k, frame in frames_of(scene, frames=[0, 10, 20, 30]).items():
        row = truth.iloc[k]
        c = sample(darkness(frame, scene), row.tail_x_px, row.tail_y_px)[0]
        assert 0.3 < c < 0.7, (k, c)  # a point on a straight edge is half covered


def test_mask_centroid_lies_on_the_body_between_head_and_tail():
    scene = dataclasses.replace(synth.PRESETS["straight"], **FAST)
    truth = synth.truth(scene)
    frame = frames_of(scene, frames=[20])[20]
    d = darkness(frame, scene)
    yy, xx = np.mgrid[: d.shape[0], : d.shape[1]]
    m = np.clip(d, 0, 1)
    cx, cy = (m * xx).sum() / m.sum(), (m * yy).sum() / m.sum()
    row = truth.iloc[20]
    # the area is concentrated forward (widest at 0.25 L): centroid between head and tail,
    # in the front half, close to the head-tail line
    hx, hy, tx, ty = row.head_x_px, row.head_y_px, row.tail_x_px, row.tail_y_px
    s = ((cx - tx) * (hx - tx) + (cy - ty) * (hy - ty)) / ((hx - tx) ** 2 + (hy - ty) ** 2)
    assert 0.5 < s < 0.8
    off = abs((cx - tx) * (hy - ty) - (cy - ty) * (hx - tx)) / math.hypot(hx - tx, hy - ty)
    assert off < 3.0
    # area of the mask ~ the area of a fish of this length and width (between a diamond
    # and a rectangle)
    L, W = scene.body_length_m * synth.geometry(scene).px_per_m, row.width_px
    assert 0.5 * L * W < m.sum() < 0.8 * L * W


def test_body_length_and_width_are_coherent_with_calibration():
    scene = synth.PRESETS["straight"]
    truth = synth.truth(scene)
    s = synth.truth_summary(scene)
    # width-based calibration, the tool's default, recovers px_per_m exactly
    assert np.median(truth.width_px) / 0.0508 == pytest.approx(s["px_per_m"], rel=1e-12)
    # snout-to-tail distance is the body length (minus a little for the bend)
    dist = np.hypot(truth.head_x_px - truth.tail_x_px, truth.head_y_px - truth.tail_y_px) / s["px_per_m"]
    assert np.all(dist <= 0.254 * (1 + 1e-6)) and np.all(dist > 0.254 * 0.98)


# == the truth agrees with the set motion ======================================================
def test_tail_beat_frequency_and_amplitudes_from_truth():
    f_set = 1.7
    scene = dataclasses.replace(synth.PRESETS["straight"], tail_beat_hz=f_set, fps=120.0, n_frames=480,
                                bias=1.0, ramp_s=0.0)
    tr = synth.truth(scene)
    s = synth.truth_summary(scene)
    ppm = s["px_per_m"]
    h = math.radians(scene.heading0_deg)
    # world coordinates, and the lateral (left-positive) offset from the mid's mean line
    xm, ym = tr.mid_x_px / ppm, -tr.mid_y_px / ppm
    xt, yt = tr.tail_x_px / ppm, -tr.tail_y_px / ppm
    nx, ny = -math.sin(h), math.cos(h)
    # the path (the neutral axis of a straight swimmer) runs through the reference point
    # (mid); the bias bends only the body behind the mid (rigid front), so the mid's mean
    # lateral position is on it
    base = np.mean(xm * nx + ym * ny)
    lat = (xt * nx + yt * ny) - base
    t = tr.time_s.to_numpy()

    def model(t, f, a, b, c, a2, b2):  # the bent inextensible midline adds a small 2nd harmonic
        w = 2 * np.pi * f * t
        return a * np.sin(w) + b * np.cos(w) + c + a2 * np.sin(2 * w) + b2 * np.cos(2 * w)

    (f, a, b, c, _, _), _ = optimize.curve_fit(model, t, lat, p0=[1.6, 0.02, 0.0, 0.0, 0.0, 0.0])
    assert f == pytest.approx(f_set, rel=1e-4)
    amp = math.hypot(a, b)
    assert amp == pytest.approx(s["tail_amplitude_m"], rel=0.01)
    assert amp == pytest.approx(0.1 * 0.254, rel=0.02)  # A(L) = (0.02 - 0.08 + 0.16) L
    # bias 1 bends the tail to the left: H2 (left) > H1 (right), by 2 * 0.64 A
    assert lat.max() == pytest.approx(s["tail_h2_m"], rel=0.01)
    assert -lat.min() == pytest.approx(s["tail_h1_m"], rel=0.01)
    assert s["tail_h2_m"] - s["tail_h1_m"] == pytest.approx(2 * 0.64 * 0.1 * 0.254, rel=0.02)


def test_head_tail_phase_lag_from_truth():
    scene = dataclasses.replace(synth.PRESETS["straight"], fps=200.0, n_frames=400, ramp_s=0.0)
    tr = synth.truth(scene)
    t = tr.time_s.to_numpy()
    w = 2 * np.pi * scene.tail_beat_hz
    basis = np.c_[np.sin(w * t), np.cos(w * t), np.ones_like(t)]
    ph = {}
    for key in ("head", "tail"):
        a, b, _ = np.linalg.lstsq(basis, tr[f"{key}_lateral_m"].to_numpy(), rcond=None)[0]
        ph[key] = math.atan2(b, a)  # a sin + b cos = R sin(wt + phase)
    lag = math.degrees(ph["head"] - ph["tail"]) % 360
    assert lag == pytest.approx(synth.truth_summary(scene)["head_tail_phase_deg"] % 360, abs=0.2)
    assert lag == pytest.approx(360 / scene.wavelength_bl, abs=3.0)  # k L, less the bend's shortening


def _circle_fit(x, y):
    """Geometric least-squares circle (centre, radius)."""
    def res(p):
        return np.hypot(x - p[0], y - p[1]) - p[2]
    A = np.c_[x, y, np.ones_like(x)]
    a, b, c = np.linalg.lstsq(A, x ** 2 + y ** 2, rcond=None)[0]
    p0 = [a / 2, b / 2, math.sqrt(c + a * a / 4 + b * b / 4)]
    return optimize.least_squares(res, p0).x


def test_arc_radius_and_speed_from_truth():
    scene = synth.PRESETS["arc"]
    # without the wave every keypoint of a body that follows the path lies on the circle
    rigid = dataclasses.replace(scene, amp_c0=0.0, amp_c1=0.0, amp_c2=0.0)
    tr0 = synth.truth(rigid)
    ppm0 = synth.geometry(rigid).px_per_m
    for key in ("head", "mid", "tail"):
        *_, r = _circle_fit(tr0[f"{key}_x_px"].to_numpy() / ppm0, -tr0[f"{key}_y_px"].to_numpy() / ppm0)
        assert r == pytest.approx(scene.turn_radius_m, rel=1e-4), key
    tr = synth.truth(scene)
    s = synth.truth_summary(scene)
    ppm = s["px_per_m"]
    x, y = tr.mid_x_px.to_numpy() / ppm, -tr.mid_y_px.to_numpy() / ppm
    *_, r = _circle_fit(x, y)  # with the wave: the mid's wiggle is only A(0.25 L)
    assert r == pytest.approx(scene.turn_radius_m, rel=0.01)
    assert s["turn_radius_m"] == scene.turn_radius_m
    # counter-clockwise: heading increases
    heading = np.unwrap(tr.heading_rad.to_numpy())
    cycle = int(scene.fps / scene.tail_beat_hz)
    assert np.all(heading[cycle:] - heading[:-cycle] > 0)
    # steady speed after the tanh ramp: mean over whole beat cycles of the late part
    k0 = int(3 * scene.ramp_s * scene.fps)
    n = int(scene.fps / scene.tail_beat_hz) * ((len(tr) - 1 - k0) // int(scene.fps / scene.tail_beat_hz))
    seg = np.hypot(np.diff(x[k0:k0 + n + 1]), np.diff(y[k0:k0 + n + 1])).sum()
    chord_speed = seg / (n / scene.fps)
    assert chord_speed == pytest.approx(s["steady_speed_m_per_s"], rel=0.02)


def test_straight_path_has_no_turn_and_rest_start():
    scene = synth.PRESETS["straight"]
    tr = synth.truth(scene)
    # the local midline direction at mid only yaws with the wave (A k = 0.025 rad), no trend
    assert np.ptp(tr.heading_rad) < 0.06
    half = len(tr) // 2
    assert abs(tr.heading_rad[:half].mean() - tr.heading_rad[half:].mean()) < 0.01
    ppm = synth.geometry(scene).px_per_m
    x, y = tr.mid_x_px / ppm, -tr.mid_y_px / ppm
    cycle = int(scene.fps / scene.tail_beat_hz)
    first = math.hypot(x[cycle] - x[0], y[cycle] - y[0])
    last = math.hypot(x.iloc[-1] - x.iloc[-1 - cycle], y.iloc[-1] - y.iloc[-1 - cycle])
    # from rest: speed U tanh(t / 0.4 s), so the first 0.5 s cover U 0.4 ln cosh(1.25)
    assert first == pytest.approx(scene.speed_m_per_s * 0.4 * math.log(math.cosh(0.5 / 0.4)), rel=0.03)
    assert first < 0.6 * last
    assert last / (cycle / scene.fps) == pytest.approx(scene.speed_m_per_s, rel=0.02)


# == determinism, options ====================================================================
def test_same_seed_same_frames_different_seed_different_noise():
    scene = dataclasses.replace(synth.PRESETS["nuisance"], **FAST)
    a = frames_of(scene, seed=1, frames=[5])[5]
    b = frames_of(scene, seed=1, frames=[5])[5]
    c = frames_of(scene, seed=2, frames=[5])[5]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # a frame is the same whether rendered alone or in sequence
    seq = frames_of(scene, seed=1, frames=range(6))
    assert np.array_equal(seq[5], a)


def test_polarity_inverts():
    dark = dataclasses.replace(synth.PRESETS["straight"], **FAST)
    light = dataclasses.replace(dark, polarity="light-on-dark")
    row = synth.truth(dark).iloc[10]
    x, y = int(round(row.mid_x_px)), int(round(row.mid_y_px))
    fd, fl = frames_of(dark, frames=[10])[10], frames_of(light, frames=[10])[10]
    assert fd[y, x].mean() < fd[2, 2].mean() - 80
    assert fl[y, x].mean() > fl[2, 2].mean() + 80


def test_colour_robot_is_red_on_blue():
    scene = dataclasses.replace(synth.PRESETS["colour-robot"], **FAST)
    row = synth.truth(scene).iloc[5]
    f = frames_of(scene, frames=[5])[5].astype(int)
    x, y = int(round(row.mid_x_px)), int(round(row.mid_y_px))
    r, g, b = f[y, x]
    assert r > b + 80 and r > g + 80
    corner = f[:20, :20].reshape(-1, 3).mean(axis=0)
    assert corner[2] > corner[0] + 60


def test_each_nuisance_changes_what_it_should():
    base = dataclasses.replace(synth.PRESETS["straight"], **FAST)
    plain = frames_of(base, frames=[3, 4])
    bg = plain[3][:, :, 0].astype(float)
    corner = np.s_[:30, :30]

    def one(**kw):
        return frames_of(dataclasses.replace(base, **kw), frames=[3, 4])

    assert np.std(one(noise_std=8.0)[3][corner]) == pytest.approx(8.0, rel=0.15)
    assert np.std(bg[corner]) == 0
    g = one(gradient=0.4, gradient_angle_deg=0.0)[3][:, :, 0].astype(float)
    assert g[:, -5:].mean() > g[:, :5].mean() + 40
    refl = one(n_reflections=3, reflection_strength=50.0)[3]
    assert refl.max() > bg.max() + 30
    fl = one(flicker=0.1)
    assert abs(fl[3][corner].mean() - fl[4][corner].mean()) > 0.5
    assert plain[3][corner].mean() == plain[4][corner].mean()
    blur = one(blur_sigma_px=2.0)[3][:, :, 0].astype(float)
    assert np.abs(np.diff(blur, axis=1)).max() < 0.7 * np.abs(np.diff(bg, axis=1)).max()
    caus = one(caustics=0.3)
    assert np.std(caus[3][corner]) > 3 and not np.array_equal(caus[3][corner], caus[4][corner])
    txt = one(text=True)[3]
    assert np.any(txt[-20:, :80] != plain[3][-20:, :80])
    # motion blur: the tail (fastest part) smears; the sum of the fish's darkness is kept
    mb = one(motion_blur_samples=8, exposure_frac=1.0)[3]
    d0, d1 = darkness(plain[3], base), darkness(mb, base)
    assert d1.sum() == pytest.approx(d0.sum(), rel=0.01)
    assert ((d1 > 0.05) & (d1 < 0.95)).sum() > 1.2 * ((d0 > 0.05) & (d0 < 0.95)).sum()
    fin = one(fin_alpha=0.4)[3]
    assert not np.array_equal(fin, plain[3])


def test_debris_walls_and_camera_shift():
    base = dataclasses.replace(synth.PRESETS["straight"], **FAST)
    plain = frames_of(base, frames=[0])[0]
    deb = frames_of(dataclasses.replace(base, n_debris=5, debris_radius_px=3.0), frames=[0])[0]
    d = darkness(deb, base) - darkness(plain, base)
    assert ndimage.label(d > 0.5)[1] >= 3  # separate dark specks (some may overlap)
    wall = frames_of(dataclasses.replace(base, wall_px=6.0), frames=[0])[0]
    dw = darkness(wall, base) - darkness(plain, base)
    assert dw[:, :6].min() > 0.95 and dw[-6:, :].min() > 0.95 and np.abs(dw[:-8, 8:]).max() < 0.02
    # camera shift: the whole view moves by 3 px at the chosen time, and so does the truth
    shifted = dataclasses.replace(base, camera_shift_px=3.0, camera_shift_angle_deg=0.0, camera_shift_at_s=0.5,
                                  wall_px=6.0)
    t0, t1 = synth.truth(dataclasses.replace(shifted, camera_shift_px=0.0)), synth.truth(shifted)
    k = int(0.5 * base.fps)
    np.testing.assert_allclose(t1.head_x_px[k:] - t0.head_x_px[k:], 3.0, atol=1e-9)
    np.testing.assert_allclose(t1.head_x_px[:k], t0.head_x_px[:k], atol=1e-12)
    f = frames_of(shifted, frames=[k - 1, k])
    dk = darkness(f[k], base)
    # the wall (x in [-0.5, 5.5]) moved right by 3 px: column 6 turned dark, 9 did not
    assert darkness(f[k - 1], base)[:-8, 6].max() < 0.02 and dk[:-8, 6].min() > 0.95 and dk[:-8, 9].max() < 0.02
    m = np.clip(dk, 0, 1)
    m[:, :12] = 0
    m[-12:, :] = 0
    yy, xx = np.mgrid[: m.shape[0], : m.shape[1]]
    assert (m * xx).sum() / m.sum() == pytest.approx(
        np.average([t1.head_x_px[k], t1.mid_x_px[k], t1.tail_x_px[k]], weights=[1, 3, 1]), abs=8)


def test_pixel_aspect_stretches_x_only():
    base = dataclasses.replace(synth.PRESETS["straight"], **FAST, px_per_m=300.0, start_x_px=100.0,
                               start_y_px=90.0)
    ntsc = dataclasses.replace(base, pixel_aspect=10 / 11, start_x_px=110.0)
    a, b = synth.truth(base), synth.truth(ntsc)
    # same world motion: x in pixels is 11/10 as large (pixels narrower), y unchanged
    np.testing.assert_allclose((b.head_x_px - b.mid_x_px), (a.head_x_px - a.mid_x_px) * 11 / 10, rtol=1e-9)
    np.testing.assert_allclose(b.head_y_px - b.mid_y_px, a.head_y_px - a.mid_y_px, rtol=1e-9)
    # width_px is the cross-section's length in image pixels: 2 in of body at heading h
    # spans hypot(sin h / a, cos h) times as many pixels as pixel heights (calibrate's rule)
    h = b.heading_rad.to_numpy()
    np.testing.assert_allclose(b.width_px / np.hypot(np.sin(h) / (10 / 11), np.cos(h)), 0.0508 * 300.0, rtol=1e-12)
    assert np.all(b.width_px > a.width_px) and np.all(b.width_px < a.width_px * 1.1)
    fa, fb = frames_of(base, frames=[0])[0], frames_of(ntsc, frames=[0])[0]
    da, db = darkness(fa, base), darkness(fb, ntsc)
    # the mask's x-extent grows by 11/10, its y-extent stays
    ext = lambda d, ax: (np.clip(d, 0, 1).sum(axis=ax) > 0.5).sum()  # noqa: E731
    assert ext(db, 0) == pytest.approx(ext(da, 0) * 1.1, abs=2)
    assert ext(db, 1) == pytest.approx(ext(da, 1), abs=1)


def test_fish_leaving_the_frame():
    scene = synth.PRESETS["leaving"]
    tr = synth.truth(scene)
    assert tr.head_x_px.iloc[-1] > scene.width_px  # true coordinate, outside the frame
    assert tr.in_view_frac.iloc[0] == 1.0 and tr.in_view_frac.iloc[-1] < 1.0
    assert np.all(np.diff(tr.in_view_frac.to_numpy()) <= 1e-12)  # once leaving, never back
    k = int(np.argmin(np.abs(tr.in_view_frac.to_numpy() - 0.5)))  # half out of view
    d = darkness(frames_of(scene, frames=[k])[k], scene)
    cols = np.flatnonzero(d.max(axis=0) > 0.5)
    # the visible part of the fish is cut by the right edge
    assert cols.size and cols.max() == scene.width_px - 1
    assert cols.min() > tr.tail_x_px.iloc[k] - 8  # (the fork's lobes reach behind the tip)
    gone = int(np.flatnonzero(tr.in_view_frac.to_numpy() == 0)[0])
    d = darkness(frames_of(scene, frames=[gone])[gone], scene)
    assert d.max() < 0.02  # no fish left in the frame
    s = synth.truth_summary(scene)
    assert s["n_frames_partly_in_view"] > 0


def test_still_fish_does_not_move_then_swims():
    scene = dataclasses.replace(synth.PRESETS["still"], n_frames=60)
    tr = synth.truth(scene)
    k_still = int(scene.still_s * scene.fps)
    cols = ["head_x_px", "head_y_px", "tail_x_px", "tail_y_px"]
    assert np.ptp(tr[cols].iloc[:k_still].to_numpy(), axis=0).max() == 0
    assert np.ptp(tr[cols].iloc[k_still:].to_numpy(), axis=0).max() > 5


def test_scene_from_trajectory_follows_it():
    t = np.linspace(0, 4, 81)
    x = 0.05 * t
    y = 0.02 * t ** 1.5
    h = np.arctan2(np.gradient(y, t), np.gradient(x, t))
    scene = synth.scene_from_trajectory(t, x, y, h, n_frames=60, fps=15.0, px_per_m=400.0)
    tr = synth.truth(scene)
    geo = synth.geometry(scene)
    # mid = reference point + its small lateral wiggle A(0.25 L)
    xm = tr.mid_x_px / 400.0 - geo.offset_m[0]
    ym = -tr.mid_y_px / 400.0 - geo.offset_m[1]
    xe, ye = np.interp(tr.time_s, t, x), np.interp(tr.time_s, t, y)
    wiggle = 0.01 * 0.254
    assert np.max(np.hypot(xm - xe, ym - ye)) <= wiggle * 1.05
    assert np.hypot(xm - xe, ym - ye).max() > 0.5 * wiggle


# == CLI, files, bad options ==================================================================
def test_run_synth_writes_video_and_truth(straight_video):
    sv = straight_video
    assert sv.path.exists() and sv.truth_csv.name == sv.path.stem + ".truth.csv"
    pts = read_points_csv(sv.truth_csv)
    assert len(pts) == sv.scene.n_frames and set(pts.source) == {"auto"}
    np.testing.assert_allclose(pts.head_x_px, sv.truth.head_x_px, atol=1e-5)
    with open_video(sv.path) as v:
        info = v.info(exact=True)
    assert (info.n_frames, info.width, info.height) == (sv.scene.n_frames, sv.scene.width_px, sv.scene.height_px)
    meta = json.loads(sv.truth_json.read_text())
    assert meta["truth"]["tail_beat_hz"] == sv.scene.tail_beat_hz and meta["scene"]["path"] == "straight"


def test_lossless_video_decodes_to_the_rendered_frames(lossless_video):
    sv = lossless_video
    expected = frames_of(sv.scene, seed=8, frames=[0, 30, 59])
    with open_video(sv.path) as v:
        for k in (0, 30, 59):
            assert np.array_equal(v.read_frame(k), expected[k])


@pytest.mark.parametrize("options, match", [
    (["nope=1"], "unknown synth option 'nope'; valid keys: width_px"),
    (["fps=abc"], "synth option 'fps': expected a number, but got 'abc'"),
    (["fps=-5"], "synth option 'fps': expected a positive number, but got -5"),
    (["n_frames=2.5"], "synth option 'n_frames': expected an integer"),
    (["fin=round"], "Invalid synth fin 'round'. Must be one of: forked, truncated, none"),
    (["polarity=up"], "Invalid synth polarity 'up'"),
    (["codec=h265"], "Invalid codec 'h265'"),
    (["fish_rgb=1,2"], "synth option 'fish_rgb': expected 3 comma-separated numbers"),
    (["fish_rgb=1,2,300"], "synth option 'fish_rgb': expected three values in \\[0, 255\\]"),
    (["h1_m=0.01"], "'h1_m' and 'h2_m': expected both or neither"),
    (["path=arc", "turn_radius_m=0"], "'turn_radius_m': expected a radius"),
    (["width_px=8"], "expected at least 16x16"),
    (["text=maybe"], "synth option 'text': expected true or false"),
    (["fps"], "^options expects KEY=VALUE, but got 'fps'"),
    (["bias=nan"], "synth option 'bias': expected a finite number, but got nan"),
    (["heading0_deg=inf"], "synth option 'heading0_deg': expected a finite number"),
    (["interlace=odd"], "Invalid synth interlace 'odd'. Must be one of: none, top-first, bottom-first"),
    (["taper_power=0"], "synth option 'taper_power': expected a number in \\[0.25, 8\\]"),
    (["path=s-curve", "s_wavelength_m=0"], "synth option 's_wavelength_m': expected a positive number"),
])
def test_bad_options_are_clear_errors(options, match):
    with pytest.raises(UsageError, match=match):
        synth.parse_options(options)


def test_options_are_converted_to_field_types():
    s = synth.parse_options(["fps=25", "n_frames=10", "text=yes", "fish_rgb=10, 20 ,30", "px_per_m=none",
                             "tail_amplitude_m=0.03", "path=arc"])
    assert s.fps == 25.0 and isinstance(s.fps, float) and s.n_frames == 10 and s.text is True
    assert s.fish_rgb == (10, 20, 30) and s.px_per_m is None and s.path == "arc"
    assert synth.truth_summary(s)["tail_amplitude_m"] == pytest.approx(0.03, rel=1e-3)


def test_h1_h2_override_sets_the_deflections():
    s = synth.parse_options(["h1_m=0.0038", "h2_m=0.0143"])  # Table 5.1, B = 1
    summ = synth.truth_summary(s)
    assert summ["tail_h1_m"] == pytest.approx(0.0038, rel=1e-3)
    assert summ["tail_h2_m"] == pytest.approx(0.0143, rel=1e-3)


def test_arrays_path_without_trajectory_is_a_usage_error(tmp_path):
    from fishtrack.app import pipeline

    with pytest.raises(UsageError, match="needs a trajectory: give --set trajectory=SIM.csv"):
        pipeline.run_synth(tmp_path / "m.avi", preset="straight", options=["path=arrays"])
    assert not (tmp_path / "m.avi").exists()


def test_from_model_preset_follows_the_model(tmp_path):
    from fishtrack import model
    from fishtrack.app import pipeline

    opts = ["n_frames=40", "width_px=200", "height_px=150", "fps=20"]
    scene = pipeline.synth_scene("from-model", options=opts, bias=1.2)
    params = model.ModelParams()
    sim = model.simulate(params, bias=1.2, duration_s=39 / 20, output_hz=20)
    tr = synth.truth(scene)
    geo = synth.geometry(scene)
    xm = tr.mid_x_px / geo.px_per_m - geo.offset_m[0]
    ym = -tr.mid_y_px / geo.px_per_m - geo.offset_m[1]
    err = np.hypot(xm - np.interp(tr.time_s, sim.time_s, sim.x_m), ym - np.interp(tr.time_s, sim.time_s, sim.y_m))
    assert err.max() < 1.1 * 0.01 * 0.254 + 1e-4  # only the mid's own small wiggle
    h_low, h_high = model.bias_to_deflections(1.2, params)
    summ = synth.truth_summary(scene)
    assert summ["tail_h1_m"] == pytest.approx(-h_low, abs=2e-5)
    assert summ["tail_h2_m"] == pytest.approx(h_high, rel=1e-3)
    assert summ["tail_beat_hz"] == params.tail_beat_hz


def test_trajectory_csv_is_rendered(tmp_path):
    from fishtrack.app import pipeline

    t = np.linspace(0, 2, 41)
    csv = tmp_path / "sim.csv"
    csv.write_text("time_s,x_m,y_m,heading_rad\n" + "".join(f"{a},{0.1 * a},0,0\n" for a in t))
    out = pipeline.run_synth(tmp_path / "m.avi", preset="from-model",
                             options=[f"trajectory={csv}", "n_frames=30", "width_px=200", "height_px=120"])
    tr = read_points_csv(tmp_path / "m.truth.csv")
    assert len(tr) == 30 and out.exists()
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,x_m\n0,1\n")
    with pytest.raises(UsageError, match=r"lacks column\(s\) \['y_m', 'heading_rad'\]"):
        pipeline.run_synth(tmp_path / "n.avi", preset="from-model", options=[f"trajectory={bad}"])


def test_cli_bad_option_exit_2_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "fishtrack", "synth", str(tmp_path / "x.avi"), "--set", "foo=1"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown synth option 'foo'" in lines[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "x.avi").exists()
    with pytest.raises(UsageError, match="Invalid synth preset 'zz'. Must be one of: straight"):
        synth.get_preset("zz")


def test_cli_bias_and_mp4(tmp_path):
    r = subprocess.run([sys.executable, "-m", "fishtrack", "synth", str(tmp_path / "b.mp4"), "--bias", "1.2",
                        "--seed", "3", "--set", "n_frames=12", "--set", "width_px=160", "--set", "height_px=120"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "b.truth.json").read_text())
    assert meta["scene"]["bias"] == 1.2 and meta["truth"]["tail_h2_m"] > meta["truth"]["tail_h1_m"]
    with open_video(tmp_path / "b.mp4") as v:
        assert v.info(exact=True).n_frames == 12


def test_cli_list_shows_presets_and_options():
    r = subprocess.run([sys.executable, "-m", "fishtrack", "synth", "--list"], capture_output=True, text=True)
    assert r.returncode == 0
    for name in synth.PRESETS:
        assert f"  {name}:" in r.stdout
    assert "  noise_std=0.0" in r.stdout and "  codec=mjpg" in r.stdout


@pytest.mark.parametrize("preset", sorted(set(synth.PRESETS) - {"from-model"}))
def test_every_preset_renders_a_frame_with_its_fish(preset):
    scene = synth.PRESETS[preset]
    tr = synth.truth(scene)
    k = int(np.argmax(tr.in_view_frac.to_numpy() >= 1.0))  # first frame fully in view
    frame = frames_of(scene, frames=[k])[k]
    assert frame.shape == (scene.height_px, scene.width_px, 3) and frame.dtype == np.uint8
    d = darkness(frame, scene)
    x, y = int(round(tr.mid_x_px[k])), int(round(tr.mid_y_px[k]))
    assert d[y, x] > 0.6  # the fish is where the truth says


def test_interlaced_fields_match_their_truth(synth_video):
    # fast fish: 0.5 m/s is ~7 px between the two fields of a frame
    sv = synth_video("straight", seed=9, options=("interlace=bottom-first", "codec=ffv1", "speed_m_per_s=0.5",
                                                  "ramp_s=0", "n_frames=12", "heading0_deg=0", "px_per_m=400",
                                                  "start_x_px=80", "start_y_px=120"))
    meta = json.loads(sv.truth_json.read_text())
    assert meta["truth_top_csv"] == sv.path.stem + ".truth_top.csv"
    for field, other in (("top", "bottom"), ("bottom", "top")):
        tr = read_points_csv(sv.truth_csv.with_name(meta[f"truth_{field}_csv"]))
        wrong = synth.truth(sv.scene, field=other)
        assert np.allclose(tr.time_s, np.arange(12) / sv.scene.fps)
        with open_video(sv.path, field=field) as v:
            for k in (3, 8):
                d = darkness(v.read_frame(k), sv.scene)
                assert d.shape == (120, 320)
                for pts, ok in ((tr, True), (wrong, False)):
                    r = pts.iloc[k]
                    ahead = sample(d, r.head_x_px + 1.5, r.head_y_px)[0]
                    behind = sample(d, r.head_x_px - 1.5, r.head_y_px)[0]
                    assert (ahead < 0.2 and behind > 0.8) == ok, (field, k, ok)
        # field pixels are twice as tall: the width across a horizontal fish halves
        h = tr.heading_rad.astype(float)
        assert np.allclose(tr.width_px, 0.0508 * 400 * np.hypot(np.sin(h), np.cos(h) / 2), atol=1e-5)
    with pytest.raises(UsageError, match="Invalid field 'left'"):
        synth.truth(sv.scene, field="left")


def test_from_model_fixture(from_model_video):
    sv = from_model_video
    with open_video(sv.path) as v:
        assert v.info(exact=True).n_frames == 150
    assert sv.summary["tail_h2_m"] > sv.summary["tail_h1_m"] >= -1e-9  # B = 1: neutral to full left
    assert sv.truth.heading_rad.iloc[-1] > sv.truth.heading_rad.iloc[0]  # positive bias turns CCW


def test_mid_is_at_the_widest_cross_section_of_the_image():
    # a large, unbent fish (no wave): measure the width across the body at offsets along
    # the axis and fit a parabola around the maximum
    scene = dataclasses.replace(synth.PRESETS["straight"], width_px=320, height_px=160, n_frames=1,
                                amp_c0=0.0, amp_c1=0.0, amp_c2=0.0, px_per_m=1000.0, start_x_px=120.0,
                                start_y_px=80.0, heading0_deg=0.0)
    row = synth.truth(scene).iloc[0]
    d = darkness(frames_of(scene, frames=[0])[0], scene)
    offsets = np.arange(-30.0, 30.5, 1.0)  # px along the axis (+ towards the head)
    lam = np.arange(-40, 40, 0.02)
    widths = np.array([sample(d, np.full_like(lam, row.mid_x_px + a), row.mid_y_px + lam).sum() * 0.02
                       for a in offsets])
    c2, c1, _ = np.polyfit(offsets, widths, 2)
    assert c2 < 0
    assert -c1 / (2 * c2) == pytest.approx(0.0, abs=2.0)  # the widest place is at mid
    assert widths.max() == pytest.approx(row.width_px, abs=0.05)
    assert row.width_px == pytest.approx(50.8)


def test_2d_coverage_is_exact_for_horizontal_and_vertical_edges():
    # rectangle x in [2.3, 7.6], y in [1.2, 4.9], hand values per pixel
    rect = np.array([[2.3, 1.2], [7.6, 1.2], [7.6, 4.9], [2.3, 4.9]])
    cov = synth.polygon_coverage_2d(rect, x0=0, y0=0, width=10, height=7, supersample=4)
    fx = np.clip(np.minimum(np.arange(10) + 0.5, 7.6) - np.maximum(np.arange(10) - 0.5, 2.3), 0, 1)
    fy = np.clip(np.minimum(np.arange(7) + 0.5, 4.9) - np.maximum(np.arange(7) - 0.5, 1.2), 0, 1)
    err = np.abs(cov - np.outer(fy, fx))
    near_corner = np.zeros_like(err, bool)
    for i in (1, 5):  # the corner pixels and their 8 neighbours
        for j in (2, 8):
            near_corner[i - 1:i + 2, j - 1:j + 2] = True
    assert err[~near_corner].max() < 1e-9  # edges: exact
    assert err.max() < 0.03  # corners: within 3 % of a pixel


@settings(max_examples=40, deadline=None)
@given(st.floats(10, 22), st.floats(10, 22), st.integers(3, 8), st.data())
def test_coverage_sums_to_the_polygon_area(cx, cy, n, data):
    # a star-shaped (hence simple), not needle-thin polygon around (cx, cy)
    jitter = data.draw(st.lists(st.floats(-0.3, 0.3), min_size=n, max_size=n))
    radii = data.draw(st.lists(st.floats(2.0, 9.0), min_size=n, max_size=n))
    angles = 2 * np.pi * (np.arange(n) + np.array(jitter)) / n
    poly = np.c_[cx + np.array(radii) * np.cos(angles), cy + np.array(radii) * np.sin(angles)]
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))  # shoelace
    perimeter = np.hypot(*np.diff(np.vstack([poly, poly[:1]]), axis=0).T).sum()
    # sampling errors live at shallow edges (rows only: up to 1/16 px per px of edge) and
    # at sharp corners (the blend)
    for fn, tol in ((synth.polygon_coverage, perimeter / 16), (synth.polygon_coverage_2d, 0.01 * perimeter)):
        cov = fn(poly, x0=0, y0=0, width=32, height=32, supersample=8)
        assert cov.min() >= 0 and cov.max() <= 1
        assert cov.sum() == pytest.approx(area, abs=0.04 * n + tol), fn.__name__


SAMPLES = Path(__file__).resolve().parent.parent / "sample_videos"


@pytest.mark.parametrize("name", ["straight", "arc", "colour_robot"])
def test_committed_samples_match_the_renderer(name):
    """Golden files: the committed truth is what the current code computes from the
    committed scene parameters (so samples and code cannot drift apart silently)."""
    meta = json.loads((SAMPLES / f"{name}.truth.json").read_text())
    fields = {f.name: f for f in dataclasses.fields(synth.SynthScene)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["scene"].items() if k in fields}
    scene = synth.SynthScene(**kwargs)
    expected = read_points_csv(SAMPLES / f"{name}.truth.csv")
    got = synth.truth(scene)
    for col in ("head_x_px", "head_y_px", "mid_x_px", "mid_y_px", "tail_x_px", "tail_y_px", "width_px"):
        np.testing.assert_allclose(got[col], expected[col], atol=2e-6, err_msg=col)
    with open_video(SAMPLES / f"{name}.avi") as v:
        info = v.info(exact=False)
    assert (info.width, info.height) == (scene.width_px, scene.height_px)
    assert (SAMPLES / f"{name}.avi").stat().st_size < 5e6


def test_from_model_trajectory_csv_takes_the_tail_from_its_bias(tmp_path):
    from fishtrack import model
    from fishtrack.app import pipeline
    from fishtrack.io.tables import write_csv

    sim = model.simulate(bias=1.4, duration_s=2.0, output_hz=30)
    write_csv(sim, tmp_path / "sim.csv")
    scene = pipeline.synth_scene("from-model", options=[f"trajectory={tmp_path / 'sim.csv'}", "n_frames=20"])
    h_low, h_high = model.bias_to_deflections(1.4, model.ModelParams())
    s = synth.truth_summary(scene)
    assert scene.bias == 1.4
    assert s["tail_h1_m"] == pytest.approx(-h_low, rel=1e-3) and s["tail_h2_m"] == pytest.approx(h_high, rel=1e-3)
    # --bias wins over the file's column
    scene0 = pipeline.synth_scene("from-model", options=[f"trajectory={tmp_path / 'sim.csv'}", "n_frames=20"], bias=0)
    assert synth.truth_summary(scene0)["tail_h1_m"] == pytest.approx(synth.truth_summary(scene0)["tail_h2_m"])


def test_unwritable_output_is_one_line_error(tmp_path):
    from fishtrack.app import pipeline
    from fishtrack.errors import OutputError

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="cannot create the output folder"):
        pipeline.run_synth(blocker / "sub" / "x.avi", options=["n_frames=2"])
    with pytest.raises(UsageError, match="is a directory; expected a video file name"):
        pipeline.run_synth(tmp_path, options=["n_frames=2"])
    with pytest.raises(UsageError, match="expected a .avi, .mp4, .mkv or .mov file name, but got '.txt'"):
        pipeline.run_synth(tmp_path / "x.txt")


def test_h1_h2_are_measured_from_the_front_body_axis_on_an_arc():
    # follow-the-leader on a 0.35 m arc: the body's bend along the path puts the tail well
    # to the left of the line mid -> snout. Closed form (small beat, straight-line wave
    # ignored): in the mid's frame the axis point at arc length sigma is
    # (R sin q, R (1 - cos q)), q = sigma / R; snout 0.25 L ahead, tail 0.75 L behind
    scene = synth.get_preset("arc")
    s = synth.truth_summary(scene)
    R, L = scene.turn_radius_m, scene.body_length_m
    hx, hy = R * math.sin(0.25 * L / R), R * (1 - math.cos(0.25 * L / R))
    q = -0.75 * L / R
    tx, ty = R * math.sin(q), R * (1 - math.cos(q))
    expected = (hx * ty - hy * tx) / math.hypot(hx, hy)
    # to a tenth of the amplitude: the bent, inextensible midline reaches a little less far
    assert s["tail_mean_offset_m"] == pytest.approx(expected, abs=0.1 * s["tail_amplitude_m"])
    assert s["tail_mean_offset_m"] > 2 * s["tail_amplitude_m"]
    assert s["tail_h1_m"] < 0 < s["tail_h2_m"]
    assert s["tail_h2_m"] - s["tail_mean_offset_m"] == pytest.approx(s["tail_mean_offset_m"] + s["tail_h1_m"],
                                                                    rel=0.1)
    # straight swim with a bias: the mean offset from the axis is the bias offset itself
    st = synth.truth_summary(dataclasses.replace(synth.get_preset("straight"), h1_m=0.004, h2_m=0.016))
    assert (st["tail_h1_m"], st["tail_h2_m"]) == pytest.approx((0.004, 0.016), rel=1e-3)
