"""The compiled kernels of `fishtrack.points._kernels` against closed-form cases.

Each kernel is checked on an image or outline whose answer is known exactly (linear
ramps, anti-aliased bands, ellipses, rectangles), or against NumPy's own reference
(quantiles), never against fishtrack itself.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fishtrack.points import _kernels as K
from fishtrack.video.reader import open_video, write_video


def _band(h, w, y_lo, y_hi, x_end=None):
    """Membership 1 between rows y_lo and y_hi (and x < x_end), anti-aliased: each pixel
    holds the fraction of its area [y - 0.5, y + 0.5] x [x - 0.5, x + 0.5] inside."""
    ys = np.arange(h)[:, None]
    xs = np.arange(w)[None, :]
    cov_y = np.clip(np.minimum(ys + 0.5, y_hi) - np.maximum(ys - 0.5, y_lo), 0, 1)
    cov_x = np.ones((1, w)) if x_end is None else np.clip(x_end - (xs - 0.5), 0, 1)
    return (cov_y * cov_x).astype(np.float32)


def test_bilinear_sample_is_exact_on_a_linear_ramp_and_zero_outside():
    ys, xs = np.mgrid[0:20, 0:30].astype(np.float32)
    img = 2 * xs + 3 * ys
    for x, y in [(3.25, 4.5), (10.9, 0.1), (28.99, 18.5)]:
        assert K.sample(img, x, y) == pytest.approx(2 * x + 3 * y, abs=1e-4)
    assert K.sample(img, -1.5, 3.0) == 0.0
    assert K.sample(img, 5.0, 21.0) == 0.0


def test_resample_spaces_points_evenly_along_an_l_shaped_polyline():
    poly = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 10.0]])  # length 40
    out = K.resample(poly, 9)  # every 5 px
    steps = np.hypot(*np.diff(out, axis=0).T)
    assert np.allclose(out[[0, -1]], poly[[0, -1]])
    assert np.allclose(out[6], [30.0, 0.0])
    assert np.allclose(steps[:6], 5.0) and np.allclose(steps[6:], 5.0)


@pytest.mark.parametrize("direction", [1, -1])
def test_turning_of_a_convex_outline_sums_to_one_full_turn_either_way_round(direction):
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)[::direction]
    circle = np.column_stack([50 + 20 * np.cos(t), 50 + 20 * np.sin(t)])
    turn = K.turning(circle, 1)
    assert turn.sum() == pytest.approx(2 * np.pi, rel=1e-9)
    assert (turn > 0).all()  # convex turns are positive, whichever the orientation


def test_find_ends_of_an_ellipse_are_its_major_axis_vertices():
    ang = np.radians(30.0)
    t = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    ex, ey = 40 * np.cos(t), 8 * np.sin(t)
    pts = np.column_stack([100 + ex * np.cos(ang) - ey * np.sin(ang), 80 + ex * np.sin(ang) + ey * np.cos(ang)])
    i, j = K.find_ends(pts)
    vertices = np.array([[100 + 40 * np.cos(ang), 80 + 40 * np.sin(ang)],
                         [100 - 40 * np.cos(ang), 80 - 40 * np.sin(ang)]])
    found = pts[[i, j]]
    d = np.hypot(*(found[:, None] - vertices[None]).transpose(2, 0, 1))
    assert d.min(axis=1).max() < 1.5  # both ends within 1.5 px of a vertex
    assert d.argmin(axis=1)[0] != d.argmin(axis=1)[1]  # one at each end


def test_chords_measure_an_antialiased_band_to_a_tenth_of_a_pixel_per_edge():
    memb = _band(40, 80, 10.3, 20.7)
    pts = np.column_stack([np.arange(10.0, 70.0, 5.0), np.full(12, 14.0)])
    normals = np.tile([0.0, 1.0], (len(pts), 1))
    centres, widths, ok = K.chords(memb, pts, normals, 12.0, 0.5)
    assert ok.all()
    # the half-level crossing of linearly interpolated pixel coverage lies within
    # 1.5 - u - 0.5 / u <= 0.086 px of the true edge (u: the edge's place in its pixel)
    assert np.allclose(widths, 10.4, atol=2 * 0.086)
    assert np.allclose(14.0 + centres, 15.5, atol=0.086)  # the band's middle


def test_chords_bridge_a_two_pixel_hole_but_not_a_wide_gap():
    memb = _band(40, 20, 5.0, 25.0)  # edges at 5.0 and 25.0
    memb[16:18] = 0.0  # a 2 px hole (a highlight on the body)
    pts, normal = np.array([[10.0, 12.0]]), np.array([[0.0, 1.0]])
    c, w, ok = K.chords(memb, pts, normal, 16.0, 0.5)
    assert ok[0] and w[0] == pytest.approx(20.0, abs=0.05)
    memb[16:24] = 0.0  # 8 px: two bodies; only the one under the station counts
    c, w, ok = K.chords(memb, pts, normal, 16.0, 0.5)
    assert ok[0] and w[0] == pytest.approx(10.5, abs=0.05)  # 5.0 to 15.5


def test_tip_finds_the_end_of_a_band_at_its_half_contrast():
    memb = _band(30, 80, 10.0, 20.0, x_end=52.25)
    x, y = K.tip(memb, 30.0, 15.0, 1.0, 0.0, 40.0, 0.25, 0.1)
    assert x == pytest.approx(52.25, abs=0.15) and y == pytest.approx(15.0)
    faint = 0.3 * memb  # a semi-transparent fin: its own half level, not the body's
    x, _ = K.tip(faint, 30.0, 15.0, 1.0, 0.0, 40.0, 0.25, 0.1)
    assert x == pytest.approx(52.25, abs=0.15)


@pytest.mark.parametrize("k", [5, 30, 31])
def test_order_statistic_matches_numpy_quantiles_and_mad(k):
    rng = np.random.default_rng(k)
    stack = rng.normal(100, 20, (k, 7, 9)).astype(np.float32)
    flat = stack.reshape(k, -1)
    none = np.zeros(1, np.float32)
    med = K.order_statistic(flat, 0.5 * (k - 1), none, False)
    assert np.allclose(med, np.median(stack, axis=0).ravel(), atol=1e-4)
    q75 = K.order_statistic(flat, 0.75 * (k - 1), none, False)
    assert np.allclose(q75, np.percentile(stack, 75, axis=0).ravel(), atol=1e-3)
    mad = K.order_statistic(flat, 0.5 * (k - 1), med, True)
    assert np.allclose(mad, np.median(np.abs(stack - med.reshape(7, 9)), axis=0).ravel(), atol=1e-3)


@pytest.mark.parametrize("k", [1, 2, 3, 16, 17, 30, 33])
def test_order_statistics_are_exactly_the_sorted_values_interpolated(k):
    """Several positions from one sorting network: exactly ``v[lo] + f (v[hi] - v[lo])``
    of each column sorted by NumPy (in float64, stored as float32), for sample counts
    around powers of 2 (the network pads with +inf); of ``|x - c|`` and of the one-sided
    deviation ``max((c - x) * polarity, 0)`` too, with ties (integer levels)."""
    rng = np.random.default_rng(k)
    flat = rng.integers(90, 110, (k, 700)).astype(np.float32)
    centre = rng.integers(95, 105, 700).astype(np.float32)
    positions = np.array([0.0, 0.5 * (k - 1), 0.75 * (k - 1), k - 1.0])
    values = {0: flat, 1: np.abs(flat - centre), 2: np.maximum((centre - flat) * np.float32(-1), np.float32(0))}
    for transform, v in values.items():
        got = K.order_statistics(flat, positions, centre, transform, -1.0)
        srt = np.sort(v, axis=0).astype(np.float64)
        for t, pos in enumerate(positions):
            lo = int(np.floor(pos))
            hi = min(lo + 1, k - 1)
            want = (srt[lo] + (pos - lo) * (srt[hi] - srt[lo])).astype(np.float32)
            np.testing.assert_array_equal(got[t], want)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.integers(1, 12), st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_masked_order_statistic_is_the_sorted_value_of_the_masked_pixels(h, w, seed, q):
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 20, (h, w)).astype(np.float32)  # ties included
    mask = (rng.random((h, w)) < 0.5).astype(np.uint8)
    got = K.masked_order_statistic(values, mask, q)
    picked = sorted(values[mask > 0].tolist())
    if not picked:
        assert np.isnan(got)
    else:
        assert got == picked[int(q * (len(picked) - 1))]


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 9), st.integers(0, 2**32 - 1))
def test_viterbi_two_state_finds_the_cheapest_of_all_state_sequences(m, seed):
    import itertools

    rng = np.random.default_rng(seed)
    cost0, cost1 = rng.exponential(1.0, m), rng.exponential(1.0, m)
    trans = rng.exponential(1.0, m)
    trans[rng.random(m) < 0.2] = np.inf  # some changes forbidden
    costs = np.stack([cost0, cost1])

    def total(seq):
        return sum(costs[q, k] for k, q in enumerate(seq)) + sum(
            trans[k] for k in range(1, m) if seq[k] != seq[k - 1])

    best = min(total(seq) for seq in itertools.product((0, 1), repeat=m))
    state = K.viterbi_two_state(cost0, cost1, trans)
    assert total(state) == pytest.approx(best, rel=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_nearest_arc_and_point_at_arc_against_a_densely_sampled_polyline(seed):
    rng = np.random.default_rng(seed)
    k, m = 3, 12
    x = np.cumsum(rng.uniform(0.5, 3.0, (k, m)), axis=1)  # increasing x: no self-approach
    y = np.cumsum(rng.normal(0, 1.0, (k, m)), axis=1)
    lines = np.ascontiguousarray(np.stack([x, y], -1))
    s = K.arc_lengths(lines)
    seg = np.hypot(np.diff(x, axis=1), np.diff(y, axis=1))
    np.testing.assert_allclose(s[:, -1], seg.sum(1))
    arc = rng.uniform(0, s[:, -1])
    on = K.point_at_arc(lines, s, arc)
    np.testing.assert_allclose(K.nearest_arc(lines, s, on), arc, atol=1e-9)
    # off the line: the arc of the nearest of 2,000 samples per segment
    pts = on + rng.normal(0, 2.0, (k, 2))
    got = K.nearest_arc(lines, s, pts)
    f = np.linspace(0, 1, 2001)
    for r in range(k):
        dense = lines[r, :-1, None, :] + f[None, :, None] * np.diff(lines[r], axis=0)[:, None, :]
        d = np.hypot(*(dense - pts[r]).transpose(2, 0, 1))
        j = np.unravel_index(np.argmin(d), d.shape)
        near = K.point_at_arc(lines[r:r + 1], s[r:r + 1], np.array([got[r]]))[0]
        # the point found is as near as the nearest sample, and no sample is nearer
        assert d[j] - 1e-3 <= np.hypot(*(near - pts[r])) <= d[j] + 1e-9


def test_label_components_of_rectangles_are_the_closed_form_moments():
    diff = np.zeros((30, 40), np.float32)
    diff[5:9, 10:30] = 2.0  # 4 rows x 20 columns
    diff[6, 12] = 50.0  # its seed
    diff[20:27, 2:5] = 2.0  # 7 x 3, no seed
    diff[0, 39] = 60.0  # a seeded speck, below the minimum area
    lab, stats, chosen = K.label_components(diff, 1.0, 10.0, 4.0)
    area, x0, y0, x1, y1, cx, cy, mass, seeded, ev_major, ev_minor = stats.T
    # raster order of the first pixel: the speck (row 0), the long rectangle, the short one
    assert len(area) == 4 and lab[0, 39] == 1 and lab[5, 10] == 2 and lab[20, 2] == 3
    assert area[2] == 80 and (x0[2], y0[2], x1[2], y1[2]) == (10, 5, 30, 9)
    assert (cx[2], cy[2]) == pytest.approx((19.5, 6.5))
    # unbiased variances of a 20 x 4 grid: along x, 4 copies of 0..19: (20^2 - 1) / 12
    # times 80 / 79; along y, 20 copies of 0..3: (4^2 - 1) / 12 times 80 / 79
    assert ev_major[2] == pytest.approx((20 ** 2 - 1) / 12 * 80 / 79)
    assert ev_minor[2] == pytest.approx((4 ** 2 - 1) / 12 * 80 / 79)
    assert mass[2] == pytest.approx(79 * 2.0 + 50.0)
    assert seeded[1] and seeded[2] and not seeded[3]
    assert chosen.tolist() == [2]  # the speck is too small, the short rectangle unseeded


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(1, 40), st.integers(1, 40), st.floats(0.2, 0.8))
def test_label_components_match_opencv_and_brute_force_statistics(seed, h, w, density):
    rng = np.random.default_rng(seed)
    diff = (rng.random((h, w)) < density) * rng.uniform(1.0, 20.0, (h, w))
    diff = cv2.GaussianBlur(diff.astype(np.float32), (3, 3), 0)  # larger, rounder parts
    low, high = 2.0, 12.0
    lab, stats, chosen = K.label_components(diff, low, high, 3.0)
    area, x0, y0, x1, y1, cx, cy, mass, seeded, ev_major, ev_minor = stats.T
    n, cv_lab = cv2.connectedComponents((diff > low).astype(np.uint8), connectivity=8)
    assert len(area) == n
    # the same parts as OpenCV's, numbered in the raster order of their first pixel
    # (OpenCV's block scan numbers them in another order)
    first = [np.flatnonzero(cv_lab.ravel() == i)[0] for i in range(1, n)]
    ref = np.zeros_like(cv_lab)
    for new, i in enumerate(np.argsort(first) + 1, start=1):
        ref[cv_lab == i] = new
    np.testing.assert_array_equal(lab, ref)
    for i in range(1, n):
        ys, xs = np.nonzero(ref == i)
        assert area[i] == len(xs)
        assert (x0[i], y0[i], x1[i], y1[i]) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert (cx[i], cy[i]) == pytest.approx((xs.mean(), ys.mean()))
        assert mass[i] == pytest.approx(float(diff[ys, xs].astype(float).sum()), rel=1e-9)
        assert seeded[i] == bool((diff[ys, xs] > high).any())
        if len(xs) >= 2:
            ev = np.linalg.eigvalsh(np.cov(np.vstack([xs, ys]).astype(float)))
            assert (ev_minor[i], ev_major[i]) == pytest.approx((ev[0], ev[1]), abs=1e-9)
    want = [i for i in range(1, n) if seeded[i] and area[i] >= 3]
    want.sort(key=lambda i: -area[i])  # stable: ties keep label order
    assert chosen.tolist() == want


def test_fill_outline_keeps_the_largest_part_fills_it_and_its_holes_but_not_a_rim_notch():
    yy, xx = np.mgrid[0:40, 0:40]
    disc = (yy - 20) ** 2 + (xx - 20) ** 2 <= 15 ** 2
    hole = (yy - 20) ** 2 + (xx - 17) ** 2 <= 3 ** 2
    notch = (abs(yy - 20) <= 1) & (xx >= 31) & disc  # a faint fin along the rim
    speck = (yy <= 1) & (xx <= 1)  # a smaller component
    body = ((disc & ~hole) | speck).astype(np.uint8)
    memb = disc.astype(np.float32)
    memb[hole] = 0.2
    memb[notch] = 0.2
    largest, solid, chord = K.fill_outline(body, memb, 0.5)
    assert not largest[speck].any() and largest[disc & ~hole].all()
    assert np.array_equal(solid.astype(bool), disc)  # the hole is inside the outline
    assert (chord[hole] == 1.0).all()
    assert np.allclose(chord[notch], 0.2)
    assert np.array_equal(chord[~hole], memb[~hole])


@pytest.mark.parametrize("seed", range(40))
def test_fill_outline_fills_as_opencv_fills_the_outer_contour(seed):
    """Against OpenCV's own tracing and filling of the largest part's outer contour, on
    random blotches: C shapes whose mouth is open, rings, parts touching the window's
    edge (the flood runs only in the part's box, which must not change the answer)."""
    rng = np.random.default_rng(seed)
    h, w = rng.integers(20, 60, 2)
    noise = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2.5)
    body = (noise > np.quantile(noise, rng.uniform(0.4, 0.8))).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(body, connectivity=8)
    want_largest = (lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    contours, _ = cv2.findContours(want_largest, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    want_solid = np.zeros_like(body)
    cv2.drawContours(want_solid, contours, -1, 1, cv2.FILLED)
    memb = np.ones((h, w), np.float32)
    largest, solid, chord = K.fill_outline(body, memb, 0.5)
    assert np.array_equal(largest, want_largest)
    assert np.array_equal(solid, want_solid)
    assert np.array_equal(chord, memb)


def test_two_sided_vertex_finds_the_apex_of_unequal_parabolas_and_flags_a_plateau():
    s = np.linspace(0.0, 1.0, 41)
    apex, w0 = 0.3125, 20.0  # between stations; head side 4x as curved as the tail side
    w = np.where(s < apex, w0 - 400.0 * (s - apex) ** 2, w0 - 100.0 * (s - apex) ** 2)
    top = np.flatnonzero(w >= 0.85 * w0)
    s0, rel_rms = K._two_sided_vertex(s, w, top[0], top[-1])
    assert s0 == pytest.approx(apex, abs=(s[top[-1]] - s[top[0]]) / 200)
    assert rel_rms < 1e-3  # the grid misses the apex by a fraction of a step
    # one symmetric parabola's vertex is the midpoint of the same top: 0.05 off
    assert abs(0.5 * (s[top[0]] + s[top[-1]]) - apex) > 0.04
    # a plateau with bumps (fins on a deep body) fits badly
    bumpy = np.where(np.abs(s - 0.5) < 0.25, w0 - 1.0 * (np.arange(41) % 3 == 0), 0.5 * w0)
    top = np.flatnonzero(bumpy >= 0.85 * w0)
    _, rel_rms = K._two_sided_vertex(s, bumpy, top[0], top[-1])
    assert rel_rms > 0.006


def _ridge_image(segments, shape=(40, 80), width=2):
    """Membership image of anti-aliased lines: (start, end, level) in pixel coordinates."""
    img = np.zeros(shape, np.float32)
    for (x0, y0), (x1, y1), level in segments:
        layer = np.zeros(shape, np.float32)
        cv2.line(layer, (int(x0 * 16), int(y0 * 16)), (int(x1 * 16), int(y1 * 16)), 1.0, width, cv2.LINE_AA,
                 shift=4)
        img = np.maximum(img, level * layer)
    return img


def test_follow_ridge_follows_a_thin_tail_outside_the_outline_across_a_gap_and_a_bend():
    """From a tip at x = 70 the tail runs left: faint (0.3), a 2 px gap, then dark (0.8,
    a tail blurred by a beat) bent 20 degrees, ending 30 px + 15 px beyond. Its end is
    found; the same dark stretch inside the fish's outline, or a broad blob, is not
    followed (lobes of a forked fin, the body, debris)."""
    bend = (48.0, 20.0)
    end = (bend[0] - 15.0 * np.cos(np.radians(20)), bend[1] + 15.0 * np.sin(np.radians(20)))
    memb = _ridge_image([((70.0, 20.0), (58.0, 20.0), 0.3), ((56.0, 20.0), bend, 0.8), (bend, end, 0.8)])
    outside = np.zeros(memb.shape, np.uint8)
    x, y = K.follow_ridge(memb, outside, 70.0, 20.0, -1.0, 0.0, 0.1, 60.0)
    assert np.hypot(x - end[0], y - end[1]) < 1.5
    inside = np.zeros(memb.shape, np.uint8)
    inside[15:26, 40:57] = 1  # the dark stretch is part of the fish's own outline
    assert K.follow_ridge(memb, inside, 70.0, 20.0, -1.0, 0.0, 0.1, 60.0) == (70.0, 20.0)
    blob = memb.copy()
    cv2.circle(blob, (52, 20), 5, 0.8, -1)  # debris where the dark stretch starts
    assert K.follow_ridge(blob, outside, 70.0, 20.0, -1.0, 0.0, 0.1, 60.0) == (70.0, 20.0)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=40), st.integers(0, 39), st.integers(1, 5))
def test_closed_run_walk_is_the_run_of_the_explicit_closing(bits, p, k):
    """The chord's run, walked from the peak, against a closing computed outright:
    dilation then erosion by 2 k + 1 samples, outside the array ignored."""
    above = np.array(bits, np.bool_)
    p = p % above.size
    n = above.size
    dil = np.array([above[max(0, j - k):j + k + 1].any() for j in range(n)])
    closed = np.array([dil[max(0, j - k):j + k + 1].all() for j in range(n)])
    in_run, a, b = K._closed_run(above, p, k)
    assert in_run == closed[p]
    if in_run:
        lo = p
        while lo > 0 and closed[lo - 1]:
            lo -= 1
        hi = p
        while hi < above.size - 1 and closed[hi + 1]:
            hi += 1
        assert (a, b) == (lo, hi)


def test_difference_is_the_signed_grey_difference_times_the_weight():
    frame = np.zeros((4, 5), np.uint8)
    frame[1:3, 1:4] = [[10, 200, 90], [100, 100, 0]]  # the window at (1, 1)
    bg = np.full((2, 3), 100.0, np.float32)  # the background's own window
    weight = np.ones((4, 5), np.float32)
    weight[1, 3] = 0.5
    dark = K.difference_grey(frame, 1, 1, bg, 0, 0, weight, 2, 3, -1)  # dark-on-light: bg - frame
    assert np.allclose(dark, [[90, 0, 5], [0, 0, 100]])
    light = K.difference_grey(frame, 1, 1, bg, 0, 0, weight, 2, 3, 1)
    assert np.allclose(light, [[0, 100, 0], [0, 0, 0]])


def test_colour_difference_ignores_brightness_changes_when_luma_weight_is_zero():
    bg = np.full((1, 2, 3), [40.0, 80.0, 160.0], np.float32)
    frame = np.array([[[20, 40, 80], [160, 80, 40]]], np.uint8)  # half as bright; another colour
    d = K.difference_colour(frame, 0, 0, bg, 0, 0, np.ones((1, 2), np.float32), 1, 2, 0.0)
    assert d[0, 0] == pytest.approx(0.0, abs=0.01)
    assert d[0, 1] > 30


def test_sample_frames_by_seeking_gives_the_exact_frames_of_an_mjpg(tmp_path):
    rng = np.random.default_rng(1)
    frames = [np.full((24, 32, 3), 8 * i, np.uint8) + rng.integers(0, 3, (24, 32, 3), dtype=np.uint8)
              for i in range(30)]
    path = write_video(tmp_path / "ramp.avi", frames, fps=30.0)
    pick = [0, 7, 13, 29]
    with open_video(path) as v:
        sampled = v.sample_frames(pick)
        in_order = [f for _, f in v.iter_frames(frames=pick)]
    assert len(sampled) == 4
    for a, b in zip(sampled, in_order):
        assert np.array_equal(a, b)



@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(4, 30), st.integers(4, 30), st.integers(0, 6), st.integers(0, 6))
def test_fish_images_contrast_and_membership_against_brute_force(seed, mh, mw, bx0, by0):
    """The blob's contrast is its 60th-percentile value; memb is the clipped difference
    within 2 px (a 5 x 5 square) of the mask and 0 beyond; body the mask's pixels above
    the outline level; solid and chord_memb those of `fill_outline` on that body."""
    rng = np.random.default_rng(seed)
    h, w = by0 + mh + 5, bx0 + mw + 5  # the window: the mask box and a margin
    diff = rng.uniform(-20.0, 80.0, (h, w)).astype(np.float32)
    diffb = rng.uniform(0.0, 60.0, (h, w)).astype(np.float32)
    blob = (rng.random((mh, mw)) < 0.4).astype(np.uint8)
    blob[0, 0] = 1  # at least one pixel
    box = (max(0, bx0 - 3), max(0, by0 - 3), min(w, bx0 + mw + 3), min(h, by0 + mh + 3))
    contrast, memb, body, solid, chord = K.fish_images(diff, diffb, blob, bx0, by0, box, 0.6, 0.5, 0.5)
    vals = np.sort(diffb[by0:by0 + mh, bx0:bx0 + mw][blob > 0])
    assert contrast == vals[int(0.6 * (len(vals) - 1))]
    x0, y0, x1, y1 = box
    my, mx = np.nonzero(blob)
    my, mx = my + by0 - y0, mx + bx0 - x0  # in the box
    body_want = np.zeros((y1 - y0, x1 - x0), bool)
    for y in range(y1 - y0):
        for x in range(x1 - x0):
            close = bool(np.any((np.abs(my - y) <= 2) & (np.abs(mx - x) <= 2)))
            want = min(max(float(diff[y0 + y, x0 + x]) / contrast, 0.0), 1.5) if close else 0.0
            assert memb[y, x] == np.float32(want)
            body_want[y, x] = bool(np.any((my == y) & (mx == x))) and diffb[y0 + y, x0 + x] >= 0.5 * contrast
    ref_body, ref_solid, ref_chord = K.fill_outline(body_want.astype(np.uint8), memb, 0.5)
    np.testing.assert_array_equal(body, ref_body)
    np.testing.assert_array_equal(solid, ref_solid)
    np.testing.assert_array_equal(chord, ref_chord)


def _select(diff, *, area0=-1.0, length0=-1.0, pred=None, misses=0, ox=0, oy=0, frame=(200, 300)):
    """`K.select_fish` on a window whose blur is the window itself (thresholds 10 / 50)."""
    has_pred = pred is not None
    px, py = pred if has_pred else (0.0, 0.0)
    return K.select_fish(diff, diff, 10.0, 50.0, 4.0, ox, oy, frame[0], frame[1], float(area0), float(length0),
                         float(px), float(py), has_pred, misses, 8, 0.6, 0.25, 0.5)


def _square_and_bar():
    """A compact bright square (10 x 10 at 100: mass 10,000) and a long fainter bar
    (40 x 6 at 60: mass 14,400, centred at (79.5, 62.5)) in a 100 x 120 window."""
    diff = np.zeros((100, 120), np.float32)
    diff[20:30, 20:30] = 100.0
    diff[60:66, 60:100] = 60.0
    return diff


def test_select_fish_without_history_takes_the_elongated_component():
    """No history: log(mass + 1) + log(min(1, elongation / 2)) picks the bar (elongation
    sqrt(((40^2 - 1) / 12) / ((6^2 - 1) / 12)) = 6.8, so no penalty) over the square
    (elongation 1: log 0.5 off), even when the square is made heavier; its box, area,
    centroid and mass are the bar's, in frame pixels (window at 7, 5)."""
    diff = _square_and_bar()
    diff[20:30, 20:30] = 200.0  # mass 20,000 > 14,400, but log(20001) + log(0.5) < log(14401)
    found, blob, boxes, memb, body, solid, chord = _select(diff, ox=7, oy=5)
    assert found
    assert blob[:8].tolist() == [67.0, 65.0, 40.0, 6.0, 240.0, 86.5, 67.5, 14400.0]
    assert blob[8] == 60.0  # the contrast: every pixel is 60
    # its own box, 3 px round it, and the room for a faint tail, max(8, 0.45 * 40) = 18 px round it
    assert boxes.tolist() == [57, 57, 103, 69, 42, 42, 118, 84]
    assert body.shape == (12, 46) and body.sum() == 240 and solid.sum() == 240


def test_select_fish_with_history_weighs_size_and_the_predicted_place():
    """With an expected area and a prediction: the component of the expected size near
    the prediction wins; one beyond a body length from it is refused (none found), until
    misses widen the allowance by half a body length each; a component of the wrong size
    (ratio outside 0.35-2.8) is never taken."""
    diff = _square_and_bar()
    found, blob, *_ = _select(diff, area0=100, length0=12, pred=(25.0, 25.0))
    assert found and blob[4] == 100.0  # the square, at the prediction
    found, blob, *_ = _select(diff, area0=240, length0=40, pred=(80.0, 60.0))
    assert found and blob[4] == 240.0  # the bar
    # the square expected, predicted 15 px off its centre (24.5, 24.5): 1.25 lengths of 12
    found, *_ = _select(diff, area0=100, length0=12, pred=(39.5, 24.5))
    assert not found
    found, blob, *_ = _select(diff, area0=100, length0=12, pred=(39.5, 24.5), misses=1)
    assert found and blob[4] == 100.0
    # nothing of about 30 px: the square is 3.3 times that, the bar 8
    found, *_ = _select(diff, area0=30, length0=12, pred=(25.0, 25.0))
    assert not found


def test_select_fish_images_are_those_of_fish_images_on_the_chosen_mask():
    """The images come from `fish_images` (tested against brute force) on the chosen
    component's mask, over its own box."""
    rng = np.random.default_rng(3)
    diff = _square_and_bar() + rng.uniform(0.0, 8.0, (100, 120)).astype(np.float32)
    found, blob, boxes, memb, body, solid, chord = _select(diff)
    x0, y0 = int(blob[0]), int(blob[1])
    mask = np.zeros((int(blob[3]), int(blob[2])), np.uint8)
    mask[:] = diff[y0:y0 + mask.shape[0], x0:x0 + mask.shape[1]] > 10.0
    want = K.fish_images(diff, diff, mask, x0, y0, tuple(int(v) for v in boxes[:4]), 0.6, 0.25, 0.5)
    assert blob[8] == want[0]
    for got, ref in zip((memb, body, solid, chord), want[1:]):
        np.testing.assert_array_equal(got, ref)


def test_midline_into_writes_the_midline_of_measure_midline():
    """The row the tracker keeps holds what `measure_midline` returns for the same fish."""
    from fishtrack.points.segment import measure_midline

    memb = np.zeros((40, 90), np.float32)
    cv2.ellipse(memb, (45, 20), (35, 8), 10, 0, 360, 1.0, -1)
    mask = (memb > 0.5).astype(np.uint8)
    ml = measure_midline(mask, memb, offset=(100, 50), ridge_memb=memb)
    (outline,), _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    values, line = np.full(18, np.nan), np.zeros((41, 2), np.float32)
    assert K.midline_into(values, line, outline, memb, memb, memb, 1.0, (0, 0, 90, 40), (0, 0), 41, 2, 0.1, 0.1,
                          mask, 100.0, 50.0)
    want = np.concatenate([ml.end_a, ml.end_b, ml.axis_a, ml.axis_b, ml.mid, ml.strict_a, ml.strict_b,
                           [ml.width_px, ml.s_mid, ml.length_px, ml.shape_evidence]])
    np.testing.assert_array_equal(values, want)
    np.testing.assert_array_equal(line, ml.points.astype(np.float32))
    # too small an outline to measure
    assert not K.midline_into(values, line, outline[:11], memb, memb, memb, 1.0, (0, 0, 90, 40), (0, 0), 41, 2,
                              0.1, 0.1, mask, 100.0, 50.0)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(3, 40), st.integers(3, 40), st.floats(0.3, 0.8))
def test_fill_outline_matches_scipy_components_and_hole_filling(seed, h, w, density):
    """The largest 8-connected part and its outline filled (the background not
    4-connected to the border, as scipy's binary_fill_holes takes it), on random shapes
    full of concavities, holes and other parts."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    body = (rng.random((h, w)) < density).astype(np.uint8)
    memb = rng.uniform(0.0, 1.2, (h, w)).astype(np.float32)
    largest, solid, _ = K.fill_outline(body, memb, 0.5)
    lab, n = ndimage.label(body, structure=np.ones((3, 3)))
    if n == 0:
        assert not largest.any() and not solid.any()
        return
    sizes = ndimage.sum(body, lab, index=range(1, n + 1))
    first = 1 + int(np.argmax(sizes))  # the first of the largest, in raster order
    np.testing.assert_array_equal(largest, lab == first)
    np.testing.assert_array_equal(solid, ndimage.binary_fill_holes(lab == first))
