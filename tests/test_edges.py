"""LoG edges against hand-derived cases and an independent slow reference.

The reference below is written from the rule in MATLAB's ``edge.m`` / ``fspecial.m``
(plain Python loops, replicate padding by clamping indices); it shares no code with
`fishtrack.legacy.edges`.
"""
import math

import numpy as np
import pytest

from fishtrack.errors import FishtrackError
from fishtrack.legacy.edges import (
    log_edges,
    log_kernel,
    log_kernel_size,
    log_response,
    log_threshold,
    log_zero_crossings,
    trajectory_map,
)


# -- independent slow reference ---------------------------------------------------------
def ref_kernel(sigma):
    n = 2 * math.ceil(3 * sigma) + 1
    half = (n - 1) // 2
    g = [[math.exp(-(x * x + y * y) / (2 * sigma * sigma)) for x in range(-half, half + 1)]
         for y in range(-half, half + 1)]
    gmax = max(max(row) for row in g)
    g = [[v if v >= 2.220446049250313e-16 * gmax else 0.0 for v in row] for row in g]
    s = sum(sum(row) for row in g)
    g = [[v / s for v in row] for row in g]
    h1 = [[g[i][j] * ((j - half) ** 2 + (i - half) ** 2 - 2 * sigma * sigma) / sigma ** 4
           for j in range(n)] for i in range(n)]
    m = sum(sum(row) for row in h1) / (n * n)
    h = [[v - m for v in row] for row in h1]
    m = sum(sum(row) for row in h) / (n * n)
    return [[v - m for v in row] for row in h]


def ref_filter(a, k, border="replicate"):
    rows, cols = len(a), len(a[0])
    n = len(k)
    half = n // 2
    b = [[0.0] * cols for _ in range(rows)]
    for r in range(rows):
        for c in range(cols):
            acc = 0.0
            for i in range(n):
                for j in range(n):
                    rr, cc = r + i - half, c + j - half
                    if border == "replicate":
                        rr = min(max(rr, 0), rows - 1)
                        cc = min(max(cc, 0), cols - 1)
                        acc += k[i][j] * a[rr][cc]
                    elif 0 <= rr < rows and 0 <= cc < cols:
                        acc += k[i][j] * a[rr][cc]
            b[r][c] = acc
    return b


def ref_rule(b, t):
    rows, cols = len(b), len(b[0])
    e = [[False] * cols for _ in range(rows)]
    for r in range(1, rows - 1):
        for c in range(1, cols - 1):
            p = b[r][c]
            if p < 0:
                for q in (b[r][c - 1], b[r][c + 1], b[r - 1][c], b[r + 1][c]):
                    if q > 0 and abs(p - q) > t:
                        e[r][c] = True
            elif p == 0:
                for lo, hi in ((b[r][c - 1], b[r][c + 1]), (b[r - 1][c], b[r + 1][c])):
                    if ((lo < 0 < hi) or (lo > 0 > hi)) and abs(lo - hi) > 2 * t:
                        e[r][c] = True
    return e


def ref_edges(gray_u8, sigma, threshold=None, border="replicate"):
    a = [[int(v) / 255.0 for v in row] for row in gray_u8.tolist()]
    k = ref_kernel(sigma)
    b = ref_filter(a, k, border)
    # |b| within rounding of zero is zero (exact arithmetic): 4 n^2 eps max|a| sum|k|
    floor = 4 * len(k) ** 2 * 2.220446049250313e-16 * max(max(row) for row in a) * sum(abs(v) for r in k for v in r)
    b = [[0.0 if abs(v) <= floor else v for v in row] for row in b]
    if threshold is None:
        if border == "replicate":
            vals = [abs(v) for row in b for v in row]
        else:
            vals = [abs(v) for row in b[1:-1] for v in row[1:-1]]
        threshold = 0.75 * sum(vals) / len(vals)
    return np.array(ref_rule(b, threshold)), threshold, np.array(b)


# -- the kernel --------------------------------------------------------------------------
def test_kernel_size_is_2_ceil_3sigma_plus_1():
    assert log_kernel_size(2.0) == 13
    assert log_kernel_size(0.5) == 5
    assert log_kernel_size(1.01) == 2 * 4 + 1
    assert log_kernel(2.0).shape == (13, 13)


def test_kernel_closed_form_at_hand_picked_points():
    sigma = 2.0
    k = log_kernel(sigma)
    # By hand: g(x, y) = exp(-(x^2+y^2)/8) / S, S = (sum_{i=-6..6} exp(-i^2/8))^2
    s1 = sum(math.exp(-i * i / 8) for i in range(-6, 7))
    S = s1 * s1
    # mean of h1 = sum_{x,y} g (x^2+y^2-8)/16 / 169; sum g r^2 = 2 * s1 * sum i^2 e(i) / S
    m2 = sum(i * i * math.exp(-i * i / 8) for i in range(-6, 7))
    mean_h1 = (2 * s1 * m2 / S - 8) / 16 / 169

    def expected(x, y):
        return math.exp(-(x * x + y * y) / 8) / S * (x * x + y * y - 8) / 16 - mean_h1

    for (x, y) in [(0, 0), (1, 0), (2, 2), (3, -1), (6, 6), (-6, 0)]:
        assert k[6 + y, 6 + x] == pytest.approx(expected(x, y), rel=1e-12, abs=1e-15)
    assert k[6, 6] < 0  # negative centre: the Laplacian (not its negative)
    assert k[0, 0] > 0


def test_kernel_is_zero_sum_and_symmetric():
    for sigma in (0.7, 2.0, 3.3):
        k = log_kernel(sigma)
        assert abs(k.sum()) < 1e-15
        np.testing.assert_array_equal(k, k.T)
        np.testing.assert_array_equal(k, k[::-1, :])
        np.testing.assert_array_equal(k, k[:, ::-1])


def test_kernel_matches_reference_loops():
    np.testing.assert_allclose(log_kernel(1.5), np.array(ref_kernel(1.5)), rtol=0, atol=1e-16)


# -- a step edge, derived by hand --------------------------------------------------------
def test_step_edge_is_marked_on_first_bright_column_only():
    # dark (0) columns 0..19, bright (255) columns 20..: by the kernel's mirror symmetry
    # b(19 - j) = -b(20 + j); b(20) = (centre column sum of the kernel) / 2 < 0, so the
    # [+ -] crossing puts the edge on column 20 (the negative side), on interior rows.
    img = np.zeros((30, 40), np.uint8)
    img[:, 20:] = 255
    edges, t = log_edges(img)
    k = np.array(ref_kernel(2.0))
    colsum = k.sum(axis=0)
    b = log_response(img)
    assert b[15, 20] == pytest.approx(colsum[6] / 2, rel=1e-12)
    assert b[15, 19] == pytest.approx(-colsum[6] / 2, rel=1e-12)
    # b depends on the column only; on the bright side b(20+j) = -sum(colsum[:6-j])
    for j in range(1, 6):
        assert b[15, 20 + j] == pytest.approx(-colsum[: 6 - j].sum(), rel=1e-9)
    # threshold by hand: 0.75 * mean|b| with 2 * sum_j |b(20+j)| per row
    per_row = 2 * sum(abs(-colsum[: 6 - j].sum()) for j in range(0, 6))
    assert t == pytest.approx(0.75 * per_row / 40, rel=1e-9)
    expected = np.zeros_like(edges)
    expected[1:-1, 20] = True
    np.testing.assert_array_equal(edges, expected)


@pytest.mark.parametrize("low,high,col", [(40, 210, 30), (1, 254, 17), (100, 101, 25)])
def test_step_between_grey_levels_marks_one_column(low, high, col):
    # by hand as above, scaled by (high - low) / 255: b(col - 1 - j) = -b(col + j), nonzero
    # only for j < 6; beyond, flat patches give b = 0 in exact arithmetic, hence one column
    img = np.full((24, 60), low, np.uint8)
    img[:, col:] = high
    edges, _ = log_edges(img)
    expected = np.zeros_like(edges)
    expected[1:-1, col] = True
    np.testing.assert_array_equal(edges, expected)
    b = log_response(img)
    assert (b[5, :col - 6] == 0).all() and (b[5, col + 6:] == 0).all()


def test_dark_on_bright_step_moves_edge_to_the_bright_side():
    img = np.full((20, 30), 255, np.uint8)
    img[:, 15:] = 0
    edges, _ = log_edges(img)
    assert set(np.nonzero(edges)[1]) == {14}


def test_border_is_never_marked():
    # bright column 0 only: the negative (edge) pixel would be column 0, on the border
    img = np.zeros((12, 16), np.uint8)
    img[:, 0] = 255
    b = log_response(img)
    assert b[5, 0] < 0 < b[5, 1]
    edges, _ = log_edges(img)
    assert not edges[:, 0].any()
    # and a horizontal step: rows 0 and H-1 never marked, even though each column crosses
    img = np.zeros((16, 12), np.uint8)
    img[8:, :] = 255
    edges, _ = log_edges(img)
    assert edges[8, 1:-1].all() and not edges[8, 0] and not edges[8, -1]
    assert not edges[0].any() and not edges[-1].any()


def test_replicate_border_flat_image_has_no_edges():
    # replicate padding keeps a constant image constant: b is the same everywhere
    edges, t = log_edges(np.full((10, 10), 77, np.uint8))
    assert not edges.any()


# -- the zero-crossing rule on hand-made responses -----------------------------------
def test_rule_negative_pixel_with_positive_neighbour_over_threshold():
    b = np.zeros((5, 5))
    b[2, 2], b[2, 3] = -1.0, 2.0  # |diff| = 3
    assert log_zero_crossings(b, 2.9)[2, 2]
    assert not log_zero_crossings(b, 3.0)[2, 2]  # strict >
    assert log_zero_crossings(b, 2.9).sum() == 1  # the positive side is never marked


def test_rule_zero_pixel_between_opposite_signs_needs_2T():
    b = np.zeros((5, 5))
    b[2, 1], b[2, 2], b[2, 3] = -1.0, 0.0, 1.0  # |jump| = 2 across the zero
    assert log_zero_crossings(b, 0.99)[2, 2]
    assert not log_zero_crossings(b, 1.0)[2, 2]  # 2T = 2 is not > 2
    b = b.T.copy()  # the same, vertically, and [+ 0 -] order
    b = b[::-1].copy()
    assert log_zero_crossings(b, 0.99)[2, 2]
    # same sign on both sides: no edge
    b = np.zeros((5, 5))
    b[2, 1], b[2, 3] = 1.0, 1.0
    assert not log_zero_crossings(b, 0.0).any()
    # opposite signs but at right angles (left and up): not the rule
    b = np.zeros((5, 5))
    b[2, 1], b[1, 2] = -1.0, 1.0
    assert not log_zero_crossings(b, 0.0)[2, 2]


def test_rule_on_integer_responses_matches_reference_on_every_pixel():
    # small integers: many exact zeros and exact ties |diff| == T
    rng = np.random.default_rng(7)
    for _ in range(20):
        b = rng.integers(-2, 3, size=(9, 11)).astype(float)
        t = float(rng.integers(0, 4))
        np.testing.assert_array_equal(log_zero_crossings(b, t), np.array(ref_rule(b.tolist(), t)))


# -- whole pipeline vs reference on noisy frames --------------------------------------------
def _noisy_frame(rng, shape, kind):
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    if kind == "fish":
        img = 200 - 150 * (((xx - w / 2) / (w / 3)) ** 2 + ((yy - h / 2) / (h / 6)) ** 2 < 1)
        img = img + rng.normal(0, 6, shape)
    elif kind == "gradient":
        img = 40 + 3 * xx + rng.normal(0, 10, shape)
    elif kind == "black":  # exact zeros: b is exactly 0 far from the blob
        img = np.zeros(shape)
        img[h // 3: h // 2, w // 3: w // 2] = 180 + rng.normal(0, 20, (h // 2 - h // 3, w // 2 - w // 3))
    else:
        img = rng.uniform(0, 255, shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("kind,sigma", [("fish", 2.0), ("gradient", 1.0), ("black", 1.5),
                                        ("uniform", 2.0), ("fish", 0.8)])
def test_edges_match_reference_on_every_pixel(kind, sigma):
    rng = np.random.default_rng(hash(kind) % 1000)
    img = _noisy_frame(rng, (22, 30), kind)
    expected, t_ref, b_ref = ref_edges(img, sigma)
    edges, t = log_edges(img, sigma=sigma)
    np.testing.assert_allclose(log_response(img, sigma=sigma), b_ref, rtol=0, atol=1e-13)
    assert t == pytest.approx(t_ref, rel=1e-12)
    assert 0 < edges.sum() < edges.size  # a meaningful comparison
    np.testing.assert_array_equal(edges, expected)


def test_user_threshold_and_pre2009_variant_match_reference():
    rng = np.random.default_rng(3)
    img = _noisy_frame(rng, (20, 24), "fish")
    expected, _, _ = ref_edges(img, 2.0, threshold=0.01)
    edges, t = log_edges(img, threshold=0.01)
    assert t == 0.01
    np.testing.assert_array_equal(edges, expected)
    expected, t_ref, _ = ref_edges(img, 2.0, border="zero")
    edges, t = log_edges(img, variant="pre2009")
    assert t == pytest.approx(t_ref, rel=1e-12)
    np.testing.assert_array_equal(edges, expected)


def test_threshold_is_three_quarters_of_mean_abs_response():
    b = np.array([[1.0, -2.0], [3.0, -6.0]])
    assert log_threshold(b) == pytest.approx(0.75 * 12 / 4)


def test_input_scaling_uint16_and_float_equal_uint8():
    rng = np.random.default_rng(1)
    img8 = _noisy_frame(rng, (20, 20), "fish")
    e8, t8 = log_edges(img8)
    e16, t16 = log_edges(img8.astype(np.uint16) * 257)  # 255 -> 65535: same [0, 1] image
    ef, tf = log_edges(img8 / 255.0)
    np.testing.assert_array_equal(e8, e16)
    np.testing.assert_array_equal(e8, ef)
    assert t8 == pytest.approx(t16, rel=1e-12) and t8 == pytest.approx(tf, rel=1e-12)


@pytest.mark.parametrize("sigma", [0, -1.0, float("nan"), "two"])
def test_bad_sigma_is_a_clear_error(sigma):
    with pytest.raises(FishtrackError, match="sigma must be a positive number"):
        log_edges(np.zeros((5, 5), np.uint8), sigma=sigma)


def test_bad_threshold_and_shape():
    with pytest.raises(FishtrackError, match="threshold must be a number >= 0"):
        log_edges(np.zeros((5, 5), np.uint8), threshold=-1)
    with pytest.raises(ValueError, match=r"Expected a grayscale image of shape \(H, W\)"):
        log_edges(np.zeros((5, 5, 3), np.uint8))


# -- trajectory map ----------------------------------------------------------------------------
def test_trajectory_map_counts_edge_frames():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    a[1, 1] = True
    b[1, 1] = b[2, 2] = True
    total = trajectory_map(iter([a, b, b]))
    assert total[1, 1] == 3 and total[2, 2] == 2 and total.sum() == 5
    assert total.dtype == np.float64
    with pytest.raises(ValueError, match="Expected at least one edge map"):
        trajectory_map([])
    with pytest.raises(ValueError, match="map 1 has shape"):
        trajectory_map([a, np.zeros((3, 3))])
