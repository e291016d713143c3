"""Compiled inner loops of automatic tracking (`fishtrack.points.segment`,
`fishtrack.points.tracker`), with numba.

Most functions here run once per frame on small arrays: the fish's window (a few
hundred pixels a side), a few dozen midline stations, a few hundred outline points,
rays of a few hundred samples. Written as NumPy calls they cost more in interpreter
overhead than in arithmetic -- a few milliseconds per frame, several times the decoding
of the frame itself. Compiled, they take microseconds. The tracker makes two calls per
frame (`select_fish`, `midline_into`) besides the difference; `order_statistics` runs
once per clip, over the background samples. Compilation happens on first use and is
cached on disk (in `fishtrack.compiled.kernel_cache_dir`, outside the installed package), so only the first run
after installing pays it.

Windows of a larger image are read through contiguous row views of the whole array
(``img[y0 + y, x0:x1]``), not as a 2-D view of the window or with offset indices: numba
compiles those to strided or bounds-wrapping loops several times slower.

Points are ``(x, y)`` pixels of the image they are sampled from; images are arrays
indexed ``[y, x]``. Bilinear sampling treats pixels outside the image as 0, as
``cv2.remap`` with ``BORDER_CONSTANT`` does (without its 1/32-pixel quantisation).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from fishtrack.compiled import cached_njit

# Kernels called from Python are cached on disk (`cached_njit`). The ones called only
# from other kernels are not: they are compiled into their callers' cached code anyway,
# and numba's cache mishandles a function loaded both ways (a direct call after its
# caller was loaded from the cache fails with "NRT_adapt_ndarray_to_python: descr is NULL").
_INNER = dict(cache=False, nogil=True)

MIN_OUTLINE_POINTS = 12  # fewer outline points than this are too small a fish to measure


@njit(**_INNER)
def sample(img, x, y):
    """Bilinear value of `img` at (x, y); 0 outside."""
    h, w = img.shape
    if not (x > -1.0 and x < w and y > -1.0 and y < h):
        return 0.0
    fx0 = np.floor(x)
    fy0 = np.floor(y)
    ix, iy = int(fx0), int(fy0)
    fx, fy = x - fx0, y - fy0
    v = 0.0
    if iy >= 0:
        if ix >= 0:
            v += (1.0 - fx) * (1.0 - fy) * img[iy, ix]
        if ix + 1 < w:
            v += fx * (1.0 - fy) * img[iy, ix + 1]
    if iy + 1 < h:
        if ix >= 0:
            v += (1.0 - fx) * fy * img[iy + 1, ix]
        if ix + 1 < w:
            v += fx * fy * img[iy + 1, ix + 1]
    return v


# == polylines =============================================================================
@njit(**_INNER)
def resample(poly, n):
    """`n` points evenly spaced by arc length along the polyline `poly` (M, 2)."""
    s = arc_length(poly)
    out = np.empty((n, 2))
    if s[-1] <= 0:
        for i in range(n):
            out[i, 0], out[i, 1] = poly[0, 0], poly[0, 1]
        return out
    t = np.linspace(0.0, s[-1], n)
    out[:, 0] = np.interp(t, s, poly[:, 0])
    out[:, 1] = np.interp(t, s, poly[:, 1])
    return out


@njit(**_INNER)
def _gauss_kernel(sigma):
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return k / k.sum(), r


@njit(**_INNER)
def smooth_closed(pts, sigma):
    """Gaussian smoothing of a closed outline (sigma in points)."""
    if sigma <= 0.3:
        return pts.copy()
    k, r = _gauss_kernel(sigma)
    n = pts.shape[0]
    if n <= 2 * r + 1:
        return pts.copy()
    out = np.zeros((n, 2))
    for i in range(n):
        for q in range(-r, r + 1):
            j = i + q  # (i + q) % n, without a division: |q| < n
            j = j - n if j >= n else (j + n if j < 0 else j)
            out[i, 0] += k[q + r] * pts[j, 0]
            out[i, 1] += k[q + r] * pts[j, 1]
    return out


@njit(**_INNER)
def smooth_open(pts, sigma):
    """Gaussian smoothing of an open polyline (sigma in stations), reflected about its
    end points so that the ends stay put."""
    k, r = _gauss_kernel(sigma)
    n = pts.shape[0]
    if n <= 2 * r + 2:
        return pts.copy()
    ext = np.empty((n + 2 * r, 2))
    for q in range(r):
        ext[q] = 2 * pts[0] - pts[r - q]
        ext[n + r + q] = 2 * pts[n - 1] - pts[n - 2 - q]
    ext[r:n + r] = pts
    out = np.zeros((n, 2))
    for i in range(n):
        for q in range(2 * r + 1):
            out[i, 0] += k[q] * ext[i + q, 0]
            out[i, 1] += k[q] * ext[i + q, 1]
    return out


@njit(**_INNER)
def tangents(pts):
    """Unit tangents of a polyline (central differences, one-sided at the ends)."""
    n = pts.shape[0]
    t = np.empty((n, 2))
    for i in range(n):
        if n == 1:
            t[i, 0], t[i, 1] = 0.0, 0.0
            continue
        a = max(i - 1, 0)
        b = min(i + 1, n - 1)
        dx = (pts[b, 0] - pts[a, 0]) / (b - a)
        dy = (pts[b, 1] - pts[a, 1]) / (b - a)
        nrm = max(np.hypot(dx, dy), 1e-9)
        t[i, 0], t[i, 1] = dx / nrm, dy / nrm
    return t


@njit(**_INNER)
def arc_length(pts):
    """Cumulative arc length at each point, from 0."""
    s = np.zeros(pts.shape[0])
    for i in range(1, pts.shape[0]):
        s[i] = s[i - 1] + np.hypot(pts[i, 0] - pts[i - 1, 0], pts[i, 1] - pts[i - 1, 1])
    return s


# == outline ends ==========================================================================
@njit(**_INNER)
def turning(contour, k):
    """Turning angle (rad) of a closed outline over +-k points; convex turns positive."""
    n = contour.shape[0]
    turn = np.empty(n)
    area2 = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        area2 += contour[i, 0] * contour[j, 1] - contour[j, 0] * contour[i, 1]
    for i in range(n):
        f, b = i + k, i - k  # (i +- k) % n, without a division: k < n
        f = f - n if f >= n else f
        b = b + n if b < 0 else b
        bx, by = contour[i, 0] - contour[b, 0], contour[i, 1] - contour[b, 1]
        fx, fy = contour[f, 0] - contour[i, 0], contour[f, 1] - contour[i, 1]
        # the angle from the backward to the forward chord, in [-pi, pi]
        d = np.arctan2(bx * fy - by * fx, bx * fx + by * fy)
        turn[i] = -d if area2 < 0 else d
    return turn


@njit(**_INNER)
def notch(e, turn, n):
    """Move an end found on one lobe of a forked fin to the notch between the lobes.

    A second peak of the outline's turning within an eighth of the outline, at least
    0.6 times as sharp, with a dip between them below half the lower peak, makes the end
    the bottom of that dip (the middle of the trailing edge).
    """
    w = max(3, n // 8)
    guard = max(2, n // 60)
    # the lobe the end sits on: climb to the local maximum of turning
    while turn[(e + 1) % n] > turn[e]:
        e = (e + 1) % n
    while turn[(e - 1) % n] > turn[e]:
        e = (e - 1) % n
    best, best_val = -1, np.inf
    vals = np.empty(w)
    cand = np.empty(w, np.int64)
    for sign in (-1, 1):
        for q in range(w):
            cand[q] = (e + (q + 1) * sign) % n
            vals[q] = turn[cand[q]]
        # every other peak in reach (noise makes small bumps; the lobe is the one with
        # a real dip before it)
        for q in range(max(1, guard), w - 1):
            if vals[q] >= vals[q - 1] and vals[q] > vals[q + 1] and vals[q] >= 0.6 * turn[e]:
                dip_q = 0
                for u in range(1, q):
                    if vals[u] < vals[dip_q]:
                        dip_q = u
                dip_val = vals[dip_q]
                if dip_val < 0.5 * min(turn[e], vals[q]) and dip_val < best_val:
                    best, best_val = cand[dip_q], dip_val
    return e if best < 0 else best


@njit(**_INNER)
def find_ends(contour):
    """Indices of the two ends on a closed outline: convex curvature peaks ~half a
    perimeter apart, scored by turning plus reach along the outline's major axis (the
    ends stick out along the body; fins sticking out sideways, such as pectorals, do
    not)."""
    n = contour.shape[0]
    turn = turning(contour, max(2, n // 16))
    cx, cy = contour[:, 0].mean(), contour[:, 1].mean()
    sxx = syy = sxy = 0.0
    for i in range(n):
        dx, dy = contour[i, 0] - cx, contour[i, 1] - cy
        sxx += dx * dx
        syy += dy * dy
        sxy += dx * dy
    # major axis of the 2x2 covariance
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    ux, uy = np.cos(ang), np.sin(ang)
    reach = np.empty(n)
    for i in range(n):
        reach[i] = abs((contour[i, 0] - cx) * ux + (contour[i, 1] - cy) * uy)
    reach /= max(reach.max(), 1e-9)
    score = turn + 1.5 * reach
    sm = np.empty(n)
    for i in range(n):
        acc = 0.0
        for q in range(-2, 3):
            j = i + q  # (i + q) % n, without a division
            acc += score[j - n if j >= n else (j + n if j < 0 else j)]
        sm[i] = acc / 5.0
    i0 = int(np.argmax(sm))
    j0, best = -1, -np.inf
    for q in range(int(0.3 * n), int(0.7 * n) + 1):
        c = (i0 + q) % n
        if sm[c] > best:
            j0, best = c, sm[c]
    fine = turning(contour, max(2, n // 40))
    return notch(i0, fine, n), notch(j0, fine, n)


# == chords and tips =======================================================================
@njit(**_INNER)
def _ray(img, x, y, dx, dy, r, out, h, w):
    """``out[j]`` = bilinear `img` at ``(x, y) + r[j] (dx, dy)``; without bounds checks
    for the samples whose four neighbours lie inside the image, 0 for those with none
    (rays often leave a fish's small window), `sample` for the few in between. Written
    out here, not as a call per sample: that call made rays twice as slow."""
    for j in range(r.shape[0]):
        px, py = x + dx * r[j], y + dy * r[j]
        if px >= 0.0 and py >= 0.0 and px < w - 1 and py < h - 1:
            ix, iy = int(px), int(py)
            fx, fy = px - ix, py - iy
            out[j] = ((1.0 - fy) * ((1.0 - fx) * img[iy, ix] + fx * img[iy, ix + 1])
                      + fy * ((1.0 - fx) * img[iy + 1, ix] + fx * img[iy + 1, ix + 1]))
        elif px <= -1.0 or py <= -1.0 or px >= w or py >= h:
            out[j] = 0.0  # no neighbour inside (what `sample` gives there)
        else:
            out[j] = sample(img, px, py)


@njit(**_INNER)
def _closed_run(above, p, k):
    """The run holding sample `p` of `above` after a 1-D closing with 2 k + 1 samples
    (outside the array ignored), as (p is in a run, first, last index). The closing
    keeps every True and fills a gap of False between two Trues of at most 2 k
    samples, and one at either end of the array of at most k."""
    n = above.shape[0]
    if not above[p]:
        l_ = p - 1
        while l_ >= 0 and not above[l_]:
            l_ -= 1
        r_ = p + 1
        while r_ < n and not above[r_]:
            r_ += 1
        if l_ >= 0 and r_ < n:
            filled = r_ - l_ - 1 <= 2 * k
        elif r_ < n:
            filled = r_ <= k
        elif l_ >= 0:
            filled = n - 1 - l_ <= k
        else:
            filled = False
        if not filled:
            return False, p, p
        a = l_ if l_ >= 0 else 0
        b = r_ if r_ < n else n - 1
    else:
        a = b = p
    while a > 0:
        while a > 0 and above[a - 1]:
            a -= 1
        if a == 0:
            break
        l_ = a - 1
        while l_ >= 0 and not above[l_]:
            l_ -= 1
        if l_ < 0:
            if a <= k:
                a = 0
            break
        if a - l_ - 1 > 2 * k:
            break
        a = l_
    while b < n - 1:
        while b < n - 1 and above[b + 1]:
            b += 1
        if b == n - 1:
            break
        r_ = b + 1
        while r_ < n and not above[r_]:
            r_ += 1
        if r_ >= n:
            if n - 1 - b <= k:
                b = n - 1
            break
        if r_ - b - 1 > 2 * k:
            break
        b = r_
    return True, a, b


@njit(**_INNER)
def chords(memb, pts, normals, half_len, step):
    """Centre and width of the body along normals, at the half-plateau crossings.

    For each station the membership is sampled along its normal; the run of samples
    above half the local peak that contains the peak nearest the station (holes up to
    ~2 px bridged, a morphological closing) gives the two edges, located to a fraction
    of a sample by linear interpolation. Returns (centre offsets along the normals,
    widths, valid flags).
    """
    r = np.arange(-half_len, half_len + step / 2, step)
    nr = r.shape[0]
    m = pts.shape[0]
    centres = np.zeros(m)
    widths = np.zeros(m)
    ok = np.zeros(m, np.bool_)
    prof = np.empty(nr)
    above = np.empty(nr, np.bool_)
    k_ = max(1, int(round(2.0 / step)))
    c0 = nr // 2
    lo_i, hi_i = max(0, c0 - 3), min(nr, c0 + 4)
    w0, w1 = max(0, c0 - 9), min(nr, c0 + 10)
    hgt, wid = memb.shape
    for i in range(m):
        _ray(memb, pts[i, 0], pts[i, 1], normals[i, 0], normals[i, 1], r, prof, hgt, wid)
        peak_idx = lo_i
        for j in range(lo_i, hi_i):
            if prof[j] > prof[peak_idx]:
                peak_idx = j
        peak = prof[peak_idx]
        for j in range(w0, w1):
            peak = max(peak, prof[j])
        if not peak > 0.05:
            continue
        level = 0.5 * peak
        for j in range(nr):
            above[j] = prof[j] >= level
        # the run around the peak after a closing (dilation then erosion, 2 k_ + 1
        # samples, outside the array ignored), walked instead of computed: the closing
        # fills inner gaps of up to 2 k_ samples and gaps of up to k_ at the array's ends
        ok_run, a, b = _closed_run(above, peak_idx, k_)
        if not (ok_run and a > 0 and b < nr - 1):
            continue
        pa, pa1 = prof[a], prof[a - 1]
        pb, pb1 = prof[b], prof[b + 1]
        fa = min(max((level - pa1) / max(pa - pa1, 1e-9), 0.0), 1.0)
        fb = min(max((pb - level) / max(pb - pb1, 1e-9), 0.0), 1.0)
        ra = r[a - 1] + fa * step
        rb = r[b] + fb * step
        centres[i] = 0.5 * (ra + rb)
        widths[i] = rb - ra
        ok[i] = True
    return centres, widths, ok


@njit(**_INNER)
def tip(memb, sx, sy, dx, dy, max_len, step, floor):
    """Sub-pixel tip: the half-plateau crossing along a ray leaving the body.

    The profile (smoothed over 5 samples) is followed while it stays above `floor`
    (gaps up to 2 px bridged, for speckled fins); the tip is where it falls to half the
    level it had in the last 3 px, so a semi-transparent fin's edge is found at its own
    half contrast rather than cut off. Returns (x, y).
    """
    r, p = _tip_profile(memb, sx, sy, dx, dy, max_len, step)
    return _tip_on(r, p, sx, sy, dx, dy, step, floor)


@njit(**_INNER)
def _tip_profile(memb, sx, sy, dx, dy, max_len, step):
    """The distances along a tip ray and its profile smoothed over 5 samples (`tip`),
    to find the tip at more than one floor without sampling the ray again."""
    r = np.arange(0.0, max_len, step)
    n = r.shape[0]
    raw = np.empty(n)
    _ray(memb, sx, sy, dx, dy, r, raw, memb.shape[0], memb.shape[1])
    p = np.empty(n)
    for j in range(n):
        acc = 0.0
        for q in range(max(0, j - 2), min(n, j + 3)):
            acc += raw[q]
        p[j] = acc / 5.0
    return r, p


@njit(**_INNER)
def _tip_on(r, p, sx, sy, dx, dy, step, floor):
    """`tip` on a ray's profile from `_tip_profile`."""
    n = r.shape[0]
    if n == 0:
        return sx, sy
    first = -1
    for j in range(n):
        if p[j] > floor:
            first = j
            break
    if first < 0 or first > int(2.0 / step):
        return sx, sy
    gap = int(round(2.0 / step))
    last = first
    for j in range(first + 1, n):
        if p[j] > floor:
            if j - last > gap:
                break
            last = j
    back = max(0, last - int(round(3.0 / step)))
    plateau = p[back]
    for j in range(back, last + 1):
        plateau = max(plateau, p[j])
    level = 0.5 * plateau
    j = last
    while j > 0 and p[j] < level:
        j -= 1
    if j >= n - 1:
        return sx + dx * r[n - 1], sy + dy * r[n - 1]
    f = (p[j] - level) / max(p[j] - p[j + 1], 1e-9)
    dist = r[j] + min(max(f, 0.0), 1.0) * step
    return sx + dx * dist, sy + dy * dist


@njit(**_INNER)
def follow_ridge(memb, solid, tx, ty, dx, dy, floor, max_len):
    """Extend a tip along a faint, thin tail (a larva's fin fold) that the mask missed.

    Steps 1 px at a time along the tail, re-centring on the brightest of nine lateral
    samples (+-2 px, each averaged over 1 px along the tail); stops when even that falls
    below `floor` for more than 2 px. The tip then is the half-plateau crossing on the
    last stretch. Returns the tip unchanged when there is no faint tail beyond it, or when the ridge
    runs into solid fish: the fish's own outline region `solid` (the lobes of a forked
    fin, the body in a C-bend) or anything broad (+-3 px either side still above half
    the ridge: debris, another animal). A solid but thin ridge outside the outline is
    followed: a larva's tail blurred by a fast beat, cut from the outline at a faint
    neck.
    """
    nd = max(np.hypot(dx, dy), 1e-9)
    dx, dy = dx / nd, dy / nd
    px, py = tx, ty
    gx, gy = tx, ty  # the last step on the ridge
    moved = 0.0
    misses = 0
    for _ in range(int(max_len)):
        qx, qy = px + dx, py + dy
        nx, ny = -dy, dx
        best_i, best_v = 0, -np.inf
        for i in range(9):
            off = -2.0 + 0.5 * i
            acc = 0.0
            for a in (-0.5, 0.0, 0.5):
                acc += sample(memb, qx + off * nx + a * dx, qy + off * ny + a * dy)
            v = acc / 3.0
            if v > best_v:
                best_i, best_v = i, v
        if best_v < floor:
            # a gap of up to 2 px (a speckled fold, a fainter stretch) is crossed straight
            misses += 1
            if misses > 2:
                break
            px, py = qx, qy
            continue
        misses = 0
        off = -2.0 + 0.5 * best_i
        if best_v > 0.5:
            cx_, cy_ = qx + off * nx, qy + off * ny
            iy, ix = int(round(cy_)), int(round(cx_))
            if 0 <= iy < solid.shape[0] and 0 <= ix < solid.shape[1] and solid[iy, ix] and moved >= 1:
                return tx, ty
            lo = sample(memb, cx_ - 3.0 * nx, cy_ - 3.0 * ny)
            hi = sample(memb, cx_ + 3.0 * nx, cy_ + 3.0 * ny)
            if lo > 0.5 * best_v and hi > 0.5 * best_v:
                return tx, ty
        newx, newy = qx + 0.5 * off * nx, qy + 0.5 * off * ny
        sx_, sy_ = newx - px, newy - py
        ns = max(np.hypot(sx_, sy_), 1e-9)
        dx, dy = 0.7 * dx + 0.3 * sx_ / ns, 0.7 * dy + 0.3 * sy_ / ns
        nd = max(np.hypot(dx, dy), 1e-9)
        dx, dy = dx / nd, dy / nd
        px, py = newx, newy
        gx, gy = px, py
        moved += 1.0
    if moved < 2:
        return tx, ty
    return tip(memb, gx - 2.0 * dx, gy - 2.0 * dy, dx, dy, 6.0, 0.25, floor)


@njit(**_INNER)
def _quadratic_axis(s, pts, q0, q1):
    """Least-squares quadratic x(s), y(s) through ``pts[q0:q1+1]``: its point at
    ``s[q0]`` and the unit direction from there to its value at s = 0."""
    s0 = s[q0]
    m = q1 - q0 + 1
    # centred arc length keeps the normal equations well conditioned
    sc = 0.0
    for i in range(q0, q1 + 1):
        sc += s[i]
    sc /= m
    a = np.zeros((3, 3))
    bx = np.zeros(3)
    by = np.zeros(3)
    v = np.empty(3)
    for i in range(q0, q1 + 1):
        u = s[i] - sc
        v[0], v[1], v[2] = 1.0, u, u * u
        for p in range(3):
            bx[p] += v[p] * pts[i, 0]
            by[p] += v[p] * pts[i, 1]
            for q in range(3):
                a[p, q] += v[p] * v[q]
    cx = np.linalg.solve(a, bx)
    cy = np.linalg.solve(a, by)
    u0, ue = s0 - sc, -sc
    p0x = cx[0] + cx[1] * u0 + cx[2] * u0 * u0
    p0y = cy[0] + cy[1] * u0 + cy[2] * u0 * u0
    ex = cx[0] + cx[1] * ue + cx[2] * ue * ue - p0x
    ey = cy[0] + cy[1] * ue + cy[2] * ue * ue - p0y
    ne = max(np.hypot(ex, ey), 1e-9)
    return p0x, p0y, ex / ne, ey / ne


@njit(**_INNER)
def end_tips(memb, pts, reach, contour, length, floor, ridge_memb, use_ridge, ridge_floor, solid, rox, roy):
    """(trailing-edge tip, axis tip, strict trailing-edge tip) of the end at ``pts[0]``
    (pts ordered from that end), as three (x, y) pairs.

    The trailing-edge tip follows the last few percent of the midline (a bent caudal fin)
    and lands on the middle of the fin's trailing edge: the outline points ahead of the
    station at 5 % of the length and within 8 % of the length of the farthest one give
    the edge's lateral extent, and the ray runs through its middle (the notch of a forked
    fin, the centre of a truncate one, the point of a pointed one). With `use_ridge`, a
    faint thin tail beyond that tip is followed in `ridge_memb` (with `solid` in its
    window, whose origin is at (-rox, -roy) in this end's coordinates).

    The axis tip extends the body axis near this end -- a quadratic in arc length
    through the stations at 4-25 %, extrapolated -- to where the membership falls below
    a fifth of the body's (the snout is body, not a faint fin). Over 10-40 % the body
    already bends with the wave and pulled the tip toward the body's mean axis
    (straight.avi: a 0.4 px lateral error at the tail-beat frequency); a straight line
    over the front misses a body bent along an arc. When the 4-25 % and 10-40 % axes
    differ by more than 20 degrees, the front stations are not a rigid head (a larva's
    eyes can curl the first stations back on themselves) and the longer fit is used.
    Moving light touching the snout (caustics) extended it up to 14 px onto the water
    with a tenth as the floor; a larva's faint snout ahead of the eyes is still kept.
    """
    m = pts.shape[0] - 1
    i1 = max(1, int(round(0.05 * m)))
    i2 = i1 + max(1, int(round(0.06 * m)))
    j1 = max(1, int(round(0.12 * m)))
    j2 = max(j1 + 1, int(round(0.30 * m)))
    dx, dy = pts[i1, 0] - pts[i2, 0], pts[i1, 1] - pts[i2, 1]
    nd = max(np.hypot(dx, dy), 1e-9)
    dx, dy = dx / nd, dy / nd
    nx, ny = -dy, dx
    n_ahead = 0
    pmax = -np.inf
    nc = contour.shape[0]
    proj = np.empty(nc)
    lat = np.empty(nc)
    ahead = np.zeros(nc, np.bool_)
    for i in range(nc):
        rx, ry = contour[i, 0] - pts[i1, 0], contour[i, 1] - pts[i1, 1]
        proj[i] = rx * dx + ry * dy
        lat[i] = rx * nx + ry * ny
        near = np.hypot(contour[i, 0] - pts[0, 0], contour[i, 1] - pts[0, 1]) < 0.12 * length + 3
        if proj[i] > 0 and near:
            ahead[i] = True
            n_ahead += 1
            pmax = max(pmax, proj[i])
    sx, sy = pts[i1, 0], pts[i1, 1]
    if n_ahead >= 3:
        cut = pmax - max(0.08 * length, 1.5)
        lo, hi = np.inf, -np.inf
        for i in range(nc):
            if ahead[i] and proj[i] >= cut:
                lo = min(lo, lat[i])
                hi = max(hi, lat[i])
        c = 0.5 * (lo + hi)
        sx, sy = sx + c * nx, sy + c * ny
    back = np.hypot(pts[i1, 0] - pts[0, 0], pts[i1, 1] - pts[0, 1])
    r_tip, p_tip = _tip_profile(memb, sx, sy, dx, dy, reach + back, 0.25)
    tx, ty = _tip_on(r_tip, p_tip, sx, sy, dx, dy, 0.25, floor)
    # the same ray stopped at a fifth of the body's contrast, as the snout's is: used where
    # the tip above makes the body suddenly longer (moving light touching the fin). Not
    # for a thin end whose faint fin fold is followed: there a longer body is the fold,
    # found in some frames and missed in others (larva), not light
    if use_ridge:
        tx, ty = follow_ridge(ridge_memb, solid, tx + rox, ty + roy, dx, dy, ridge_floor, 0.5 * length)
        tx, ty = tx - rox, ty - roy
        kx, ky = tx, ty
    else:
        kx, ky = _tip_on(r_tip, p_tip, sx, sy, dx, dy, 0.25, max(floor, 0.2))
    s = arc_length(pts)
    have_front = have_body = False
    fx = fy = fex = fey = 0.0
    bex = bey = bx_ = by_ = 0.0
    q0, q1 = max(1, int(round(0.04 * m))), max(3, int(round(0.25 * m)))
    if q1 - q0 >= 3:
        fx, fy, fex, fey = _quadratic_axis(s, pts, q0, q1)
        have_front = True
    q0, q1 = max(1, int(round(0.10 * m))), max(3, int(round(0.40 * m)))
    if q1 - q0 >= 3:
        bx_, by_, bex, bey = _quadratic_axis(s, pts, q0, q1)
        have_body = True
    if have_front and have_body and fex * bex + fey * bey < np.cos(np.radians(20.0)):
        fx, fy, fex, fey = bx_, by_, bex, bey
    if have_front:
        hx, hy, ex, ey = fx, fy, fex, fey
    else:
        hx, hy = pts[j1, 0], pts[j1, 1]
        ex, ey = pts[j1, 0] - pts[j2, 0], pts[j1, 1] - pts[j2, 1]
    ne = max(np.hypot(ex, ey), 1e-9)
    ex, ey = ex / ne, ey / ne
    back_h = np.hypot(hx - pts[0, 0], hy - pts[0, 1])
    ax, ay = tip(memb, hx, hy, ex, ey, reach + back_h, 0.25, max(floor, 0.2))
    return tx, ty, ax, ay, kx, ky


@njit(**_INNER)
def _polyfit_vertex(ss, ws, a_, b_, deg):
    """Arc-length fraction of the maximum of a least-squares polynomial of degree 2 or 3
    through ``(ss, ws)[a_:b_+1]``: the vertex for degree 2 (NaN when not a maximum), the
    best of 64 points across the range for degree 3."""
    m = b_ - a_ + 1
    sc = 0.0
    for i in range(a_, b_ + 1):
        sc += ss[i]
    sc /= m
    nb = deg + 1
    a = np.zeros((nb, nb))
    bv = np.zeros(nb)
    for i in range(a_, b_ + 1):
        u = ss[i] - sc
        for p in range(nb):
            bv[p] += u ** p * ws[i]
            for q in range(nb):
                a[p, q] += u ** (p + q)
    c = np.linalg.solve(a, bv)
    if deg == 2:
        if c[2] >= 0:
            return np.nan
        return min(max(-c[1] / (2 * c[2]) + sc, ss[a_]), ss[b_])
    best_s, best_v = ss[a_], -np.inf
    for i in range(64):
        s_ = ss[a_] + (ss[b_] - ss[a_]) * i / 63.0
        u = s_ - sc
        v = c[0] + c[1] * u + c[2] * u * u + c[3] * u * u * u
        if v > best_v:
            best_s, best_v = s_, v
    return best_s


@njit(**_INNER)
def _top_range(ws, im, frac):
    """First and last index of the contiguous run of `ws` at or above `frac` of its
    value at `im`, around `im`."""
    a_, b_ = im, im
    while a_ > 0 and ws[a_ - 1] >= frac * ws[im]:
        a_ -= 1
    while b_ < ws.shape[0] - 1 and ws[b_ + 1] >= frac * ws[im]:
        b_ += 1
    return a_, b_


@njit(**_INNER)
def _two_sided_vertex(ss, ws, a_, b_):
    """Vertex of two parabolas, one each side, sharing their apex, least squares
    through ``(ss, ws)[a_:b_+1]`` (``w = w0 - k1 d^2`` before the apex, ``w0 - k2 d^2``
    after it, ``d = s - s0``, k1, k2 >= 0), s0 searched on a 1/200 grid of the range.
    Returns (s0, rms residual / max of ws); (NaN, inf) when no apex fits.

    `ss` increasing. The sums of each side's normal equations are expanded in powers of
    s0 over prefix sums of s^k and s^k w, and the residual is taken from the normal
    equations (sum w^2 - beta . X'w), so each grid point costs the same whatever the
    number of stations.
    """
    best_s, best_r = np.nan, np.inf
    if b_ - a_ < 3:
        return best_s, best_r
    m = b_ - a_ + 1
    # prefix sums P[k][i] = sum over the first i stations of s^k (k = 0..4), Q[k] of s^k w
    P = np.zeros((5, m + 1))
    Q = np.zeros((3, m + 1))
    wmax = 0.0
    yy = 0.0
    sc = 0.5 * (ss[a_] + ss[b_])  # powers of s about the range's middle: no cancellation
    for i in range(m):
        sv, y = ss[a_ + i] - sc, ws[a_ + i]
        wmax = max(wmax, y)
        yy += y * y
        pw = 1.0
        for k in range(5):
            P[k, i + 1] = P[k, i] + pw
            if k < 3:
                Q[k, i + 1] = Q[k, i] + pw * y
            pw *= sv
    split = 0  # stations [0, split) lie before s0
    for g in range(1, 200):
        s0 = ss[a_] + (ss[b_] - ss[a_]) * g / 200.0
        while split < m and ss[a_ + split] < s0:
            split += 1
        if split == 0 or split == m:
            continue
        # left (before s0) and right sums of d^2, d^4, d^2 w with d = s - s0
        s1 = s0 - sc
        s2, s3 = s1 * s1, s1 * s1 * s1
        s4 = s2 * s2
        l0, l1, l2, l3, l4 = P[0, split], P[1, split], P[2, split], P[3, split], P[4, split]
        r0, r1, r2 = P[0, m] - l0, P[1, m] - l1, P[2, m] - l2
        r3, r4 = P[3, m] - l3, P[4, m] - l4
        u0, u1, u2 = Q[0, split], Q[1, split], Q[2, split]
        v0, v1, v2 = Q[0, m] - u0, Q[1, m] - u1, Q[2, m] - u2
        sq = l2 - 2 * s1 * l1 + s2 * l0
        sqq = l4 - 4 * s1 * l3 + 6 * s2 * l2 - 4 * s3 * l1 + s4 * l0
        sqy = u2 - 2 * s1 * u1 + s2 * u0
        sr = r2 - 2 * s1 * r1 + s2 * r0
        srr = r4 - 4 * s1 * r3 + 6 * s2 * r2 - 4 * s3 * r1 + s4 * r0
        sry = v2 - 2 * s1 * v1 + s2 * v0
        sy = u0 + v0
        if sqq <= 0 or srr <= 0:
            continue
        # normal equations of (w0, k1, k2), with k1 and k2 eliminated
        den = m - sq * sq / sqq - sr * sr / srr
        if den <= 1e-12:
            continue
        w0 = (sy - sq * sqy / sqq - sr * sry / srr) / den
        k1 = (w0 * sq - sqy) / sqq
        k2 = (w0 * sr - sry) / srr
        if k1 < 0 or k2 < 0:
            continue
        res = max(yy - (w0 * sy - k1 * sqy - k2 * sry), 0.0)
        if res < best_r:
            best_s, best_r = s0, res
    if best_r == np.inf:
        return best_s, best_r
    return best_s, np.sqrt(best_r / m) / max(wmax, 1e-9)


@cached_njit
def midline(cnt, memb, cm, rdiff, r_contrast, r_window, r_origin, use_ridge_memb, n_points, n_iter, tip_floor,
            ridge_floor, solid, ox, oy):
    """`_midline` (see there), callable from Python."""
    return _midline(cnt, memb, cm, rdiff, r_contrast, r_window, r_origin, use_ridge_memb, n_points, n_iter,
                    tip_floor, ridge_floor, solid, ox, oy, 0.0)


@njit(**_INNER)
def _midline(cnt, memb, cm, rdiff, r_contrast, r_window, r_origin, use_ridge_memb, n_points, n_iter, tip_floor,
             ridge_floor, solid, ox, oy, length_hint):
    """The whole midline measurement of `fishtrack.points.segment.measure_midline` on a raw
    outline `cnt` (N, 2); see there. Returns (ok, points, widths, end_a, end_b, axis_a,
    axis_b, mid, width_px, s_mid, length_px, shape_evidence, strict_ends), the last the
    (2, 2) trailing-edge tips of A and B at the stricter floor. Returned points are
    offset by (ox, oy): the window's position in the frame.

    The ridge membership, ``rdiff / r_contrast`` clipped to [0, 1.5] over `r_window`
    (x0, y0, x1, y1) of `rdiff`, where `memb`'s window has its origin at `r_origin`
    (x, y), is built only when an end is thin enough to follow a faint tail from: a
    fish's is not, and that window is several times the fish's own.

    The tips' reach along the outline scales with the body length: the measured one, or
    `length_hint` when longer (the whole fish's, for a fish cut by the frame's edge,
    whose visible part would otherwise shrink the trailing edge searched for to one fin
    lobe); 0 for none."""
    cnt = smooth_closed(cnt, max(1.0, cnt.shape[0] / 150.0))
    i, j = find_ends(cnt)
    n = cnt.shape[0]
    n1 = (j - i) % n + 1
    n2 = (i - j) % n + 1
    side1 = np.empty((n1, 2))
    side2 = np.empty((n2, 2))
    for q in range(n1):
        side1[q] = cnt[(i + q) % n]
    for q in range(n2):
        side2[q] = cnt[(i - q) % n]
    s1 = resample(side1, n_points)
    s2 = resample(side2, n_points)
    pts = 0.5 * (s1 + s2)
    widths = np.empty(n_points)
    for q in range(n_points):
        widths[q] = np.hypot(s1[q, 0] - s2[q, 0], s1[q, 1] - s2[q, 1])
    max_half = max(0.5 * widths.max(), 2.0)
    # a fin on one side lengthens that side: arc-length pairing then zigzags. Smooth
    # the first midline strongly (ends fixed); the chords re-centre it afterwards.
    pts = smooth_open(pts, 2.0)
    m_in = n_points - 2
    for _ in range(n_iter):
        tang = tangents(resample(pts, n_points))
        inner = pts[1:-1].copy()
        normals = np.empty((m_in, 2))
        for q in range(m_in):
            normals[q, 0], normals[q, 1] = -tang[q + 1, 1], tang[q + 1, 0]
        centres, w, valid = chords(cm, inner, normals, 1.6 * max_half + 3, 0.5)
        n_valid = valid.sum()
        if n_valid < max(3, n_points // 4):
            break
        if n_valid < m_in:
            xv = np.flatnonzero(valid).astype(np.float64)
            wv = w[valid]
            for q in range(m_in):
                if not valid[q]:
                    w[q] = np.interp(float(q), xv, wv)
        for q in range(m_in):
            if valid[q]:
                pts[q + 1, 0] = inner[q, 0] + normals[q, 0] * centres[q]
                pts[q + 1, 1] = inner[q, 1] + normals[q, 1] * centres[q]
        # light smoothing of the midline along its length
        sm = pts.copy()
        for q in range(1, n_points - 1):
            sm[q] = 0.25 * pts[q - 1] + 0.5 * pts[q] + 0.25 * pts[q + 1]
        pts = resample(sm, n_points)
        widths[0] = widths[-1] = 0.0
        widths[1:-1] = w
        max_half = max(0.5 * w.max(), 2.0)
    # tips: the local (fin) tip and the body-axis (snout) tip of each end
    reach = 4.0 * max_half + 10.0
    approx_len = max(arc_length(pts)[-1], length_hint)
    # a faint tail is followed only where the body ends thin (a larva's fin fold), never
    # from a broad caudal fin, whose lobes would lead the ridge astray
    thin = max(4.0, 0.3 * widths[1:-1].max())
    ridge_a = use_ridge_memb and widths[1:5].min() > 0 and widths[1:5].max() <= thin
    ridge_b = use_ridge_memb and widths[-5:-1].min() > 0 and widths[-5:-1].max() <= thin
    rwx0, rwy0, rwx1, rwy1 = r_window
    rx, ry = r_origin[0] - rwx0, r_origin[1] - rwy0
    if ridge_a or ridge_b:
        rh, rw = rwy1 - rwy0, rwx1 - rwx0
        rm = np.empty((rh, rw), np.float32)
        for y in range(rh):
            for x in range(rw):
                rm[y, x] = min(max(rdiff[y + rwy0, x + rwx0] / r_contrast, 0.0), 1.5)
        r_solid = np.zeros((rh, rw), np.uint8)
        for y in range(solid.shape[0]):
            for x in range(solid.shape[1]):
                if 0 <= y + ry < rh and 0 <= x + rx < rw:
                    r_solid[y + ry, x + rx] = solid[y, x]
    else:
        rm = memb
        r_solid = solid
    ea_x, ea_y, aa_x, aa_y, ka_x, ka_y = end_tips(memb, pts, reach, cnt, approx_len, tip_floor, rm, ridge_a,
                                                  ridge_floor, r_solid, float(rx), float(ry))
    eb_x, eb_y, ab_x, ab_y, kb_x, kb_y = end_tips(memb, pts[::-1].copy(), reach, cnt, approx_len, tip_floor, rm,
                                                  ridge_b, ridge_floor, r_solid, float(rx), float(ry))
    strict = np.array([[ka_x, ka_y], [kb_x, kb_y]])
    k = max(1, int(round(0.04 * (n_points - 1))))
    nk = n_points - 2 * k
    joined = np.empty((nk + 2, 2))
    joined[0, 0], joined[0, 1] = ea_x, ea_y
    joined[1:nk + 1] = pts[k:n_points - k]
    joined[nk + 1, 0], joined[nk + 1, 1] = eb_x, eb_y
    pts = resample(joined, n_points)
    # widths at the new stations
    tang = tangents(pts)
    normals = np.empty((n_points, 2))
    for q in range(n_points):
        normals[q, 0], normals[q, 1] = -tang[q, 1], tang[q, 0]
    centres, w, valid = chords(cm, pts[1:-1].copy(), normals[1:-1].copy(), 1.6 * max_half + 3, 0.5)
    widths = np.zeros(n_points)
    for q in range(m_in):
        if valid[q]:
            widths[q + 1] = w[q]
    s_st = arc_length(pts)
    length = s_st[-1]
    res_nan = np.full(2, np.nan)
    if length < 3:
        return (False, pts, widths, res_nan, res_nan, res_nan, res_nan, res_nan, np.nan, np.nan, length, 0.0,
                strict)
    s_st = s_st / length
    # widest cross-section (interior only)
    lo, hi = max(1, n_points // 12), n_points - max(1, n_points // 12)
    ws = widths[lo:hi]
    ss = s_st[lo:hi]
    im = int(np.argmax(ws))
    s_mid = ss[im]
    # the contiguous top (>= 90 % of the maximum) around the maximum
    a_, b_ = _top_range(ws, im, 0.9)
    fa, fb = -1, -1
    for q in range(ws.shape[0]):
        if ws[q] >= 0.95 * ws[im]:
            if fa < 0:
                fa = q
            fb = q
    if ss[fb] - ss[fa] > 0.15:
        # a long top: a smooth peak steeper on one side (a trout's blunt head) is found
        # by a parabola on each side meeting at the vertex; a bumpy plateau (a deep
        # sunfish body, its fins) is fitted badly, and there the widest point is
        # ill-defined along it: the middle of the flat stretch, as a person would take
        ta, tb = _top_range(ws, im, 0.85)
        s_v, rel_rms = _two_sided_vertex(ss, ws, ta, tb)
        if rel_rms < 0.006:
            # the vertex itself from the top 93 %: less of the flanks' misfit
            ta, tb = _top_range(ws, im, 0.93)
            s_top, _ = _two_sided_vertex(ss, ws, ta, tb)
            s_mid = s_top if s_top == s_top else s_v
        else:
            s_mid = 0.5 * (ss[fa] + ss[fb])
    elif b_ - a_ >= 3:
        # a cubic: the profile is steeper on the head side than on the tail side, and a
        # parabola's vertex would slide toward the flatter side
        s_mid = _polyfit_vertex(ss, ws, a_, b_, 3)
    elif b_ - a_ == 2:
        v = _polyfit_vertex(ss, ws, a_, b_, 2)
        if v == v:
            s_mid = v
    mid = np.array([np.interp(s_mid, s_st, pts[:, 0]), np.interp(s_mid, s_st, pts[:, 1])])
    # width exactly at mid, from a chord there
    tx, ty = np.interp(s_mid, s_st, tang[:, 0]), np.interp(s_mid, s_st, tang[:, 1])
    nt = max(np.hypot(tx, ty), 1e-9)
    n_mid = np.array([[-ty / nt, tx / nt]])
    c_mid, w_mid, v_mid = chords(cm, mid.reshape(1, 2).copy(), n_mid, 1.6 * max_half + 3, 0.25)
    if v_mid[0]:
        width_px = w_mid[0]
        mid = mid + n_mid[0] * c_mid[0]
    else:
        width_px = np.interp(s_mid, s_st, widths)
    # head evidence: the head end is blunt and wide within the first fifth
    wmax = max(widths.max(), 1e-6)
    q5 = n_points // 5
    front = widths[1:q5 + 1].mean()
    back = widths[n_points - q5 - 1:n_points - 1].mean()
    evidence = (front - back) / wmax + 0.5 * (0.5 - s_mid)
    for q in range(n_points):
        pts[q, 0] += ox
        pts[q, 1] += oy
    for q in range(2):
        strict[q, 0] += ox
        strict[q, 1] += oy
    return (True, pts, widths, np.array([ea_x + ox, ea_y + oy]), np.array([eb_x + ox, eb_y + oy]),
            np.array([aa_x + ox, aa_y + oy]), np.array([ab_x + ox, ab_y + oy]), np.array([mid[0] + ox, mid[1] + oy]),
            width_px, s_mid, length, evidence, strict)


# == foreground ============================================================================
@cached_njit
def difference_grey(frame, fx, fy, bg, bx, by, weight, h, w, polarity):
    """Foreground strength of an `h` x `w` window of a grey frame (see
    `fishtrack.points.segment.difference_image`): the signed difference along the fish's
    polarity, clipped at 0, times the weight.

    The window of `frame` (H, W) uint8 and of `weight` (H, W) float32 at (fx, fy),
    against the window of `bg` (Hb, Wb) float32 at (bx, by). Whole arrays and offsets,
    read a row at a time through contiguous row views: views of the windows compile to
    strided loops, and offset indices to checked ones, each several times slower.
    """
    out = np.empty((h, w), np.float32)
    pol = np.float32(polarity if polarity != 0 else -1.0)
    zero = np.float32(0.0)
    for y in range(h):
        f_row, b_row = frame[fy + y, fx:fx + w], bg[by + y, bx:bx + w]
        w_row, o_row = weight[fy + y, fx:fx + w], out[y]
        for x in range(w):
            d = (np.float32(f_row[x]) - b_row[x]) * pol
            o_row[x] = (d if d > 0 else zero) * w_row[x]
    return out


@cached_njit
def difference_colour(frame, fx, fy, bg, bx, by, weight, h, w, luma_weight):
    """Foreground strength of an `h` x `w` window of a colour frame (see
    `fishtrack.points.segment.difference_image`): the brightness-discounted colour distance,
    times the weight. `frame` (H, W, 3) uint8, `bg` (Hb, Wb, 3) float32, `weight` (H,
    W) float32, as `difference_grey`."""
    out = np.empty((h, w), np.float32)
    lw2 = luma_weight * luma_weight
    for y in range(h):
        f_row, b_row = frame[fy + y, fx:fx + w], bg[by + y, bx:bx + w]
        w_row, o_row = weight[fy + y, fx:fx + w], out[y]
        for x in range(w):
            f0, f1, f2 = float(f_row[x, 0]), float(f_row[x, 1]), float(f_row[x, 2])
            b0, b1, b2 = float(b_row[x, 0]), float(b_row[x, 1]), float(b_row[x, 2])
            bb = b0 * b0 + b1 * b1 + b2 * b2 + 1.0
            alpha = (f0 * b0 + f1 * b1 + f2 * b2) / bb
            c0, c1, c2 = f0 - alpha * b0, f1 - alpha * b1, f2 - alpha * b2
            d = np.sqrt((c0 * c0 + c1 * c1 + c2 * c2 + lw2 * (alpha - 1.0) ** 2 * bb) / 3.0)
            o_row[x] = d * w_row[x]
    return out


@cached_njit
def label_components(diff, low, high, min_area):
    """`_label_components` (see there), callable from Python."""
    return _label_components(diff, low, high, min_area)


@njit(**_INNER)
def _label_components(diff, low, high, min_area):
    """Hysteresis components of a window: the 8-connected components of ``diff > low``
    numbered 1, 2, ... in the raster order of their first pixel, with their
    statistics, in one pass (``cv2.connectedComponents``, then a pass per statistic).

    Returns (lab, stats, chosen): `lab` the (h, w) int32 label image (0 below `low`);
    `stats` (n + 1, 11) float64, a row per label (label 0, the background, included):
    area, x0, y0, x1, y1 (exclusive), centroid x, centroid y, mass = sum of `diff`,
    seeded = any pixel above `high` (1 or 0), variance along the major axis, along the
    minor axis (unbiased, as ``np.cov``'s); `chosen` the seeded labels of at least
    `min_area` pixels, largest first (ties in label order). One array of statistics, not
    eleven: returning each array to Python costs about a microsecond.

    The flood runs on a flat copy padded by 1 px of zeros: no step leaves the array
    (see `_fill_box`); after the first pass over the window only the pixels above
    `low` are visited.
    """
    h, w = diff.shape
    W = w + 2
    N = (h + 2) * W
    unlabelled = np.int32(-2)
    state = np.zeros(N, np.int32)  # -2 above `low` and not labelled yet, 0 below, else the label
    above = np.empty(h * w, np.int32)  # the pixels above `low`, in raster order
    n_above = 0
    for y in range(h):
        row = (y + 1) * W + 1
        for x in range(w):
            if diff[y, x] > low:
                state[row + x] = unlabelled
                above[n_above] = row + x
                n_above += 1
    stats = np.zeros((n_above + 1, 11))
    queue = np.empty(max(n_above, 1), np.int32)
    off8 = np.array([-W - 1, -W, -W + 1, -1, 1, W - 1, W, W + 1], np.int32)
    inv_w = 1.0 / W
    n = 0
    for u0 in range(n_above):
        p0 = above[u0]
        if state[p0] != unlabelled:
            continue
        n += 1
        size = _flood_flat(state, off8, queue, p0, unlabelled, np.int32(n))
        bx0, by0, bx1, by1 = w, h, 0, 0
        sx = sy = sxx = syy = sxy = m = 0.0
        seed = False
        for u in range(size):
            q = queue[u]
            # row and column without an integer division: (q + 1/2) / W is at least
            # 1 / (2 W) from an integer, far beyond the rounding of a double
            qr = int((q + 0.5) * inv_w)
            qy, qx = qr - 1, q - qr * W - 1
            bx0, bx1 = min(bx0, qx), max(bx1, qx + 1)
            by0, by1 = min(by0, qy), max(by1, qy + 1)
            sx += qx
            sy += qy
            sxx += qx * qx
            syy += qy * qy
            sxy += qx * qy
            v = diff[qy, qx]
            m += v
            if v > high:
                seed = True
        a = float(size)
        cx, cy = sx / a, sy / a
        st = stats[n]
        st[0], st[1], st[2], st[3], st[4], st[5], st[6] = a, bx0, by0, bx1, by1, cx, cy
        st[7], st[8] = m, 1.0 if seed else 0.0
        if size >= 2:
            vxx = (sxx - a * cx * cx) / (a - 1)
            vyy = (syy - a * cy * cy) / (a - 1)
            vxy = (sxy - a * cx * cy) / (a - 1)
            tr, det = vxx + vyy, vxx * vyy - vxy * vxy
            disc = np.sqrt(max(0.25 * tr * tr - det, 0.0))
            st[9] = 0.5 * tr + disc
            st[10] = 0.5 * tr - disc
    lab = state.reshape(h + 2, W)[1:h + 1, 1:w + 1]  # a view: no copy
    n_chosen = 0
    for i in range(1, n + 1):
        if stats[i, 8] > 0 and stats[i, 0] >= min_area:
            n_chosen += 1
    chosen = np.empty(n_chosen, np.int64)
    keys = np.empty(n_chosen)
    c = 0
    for i in range(1, n + 1):
        if stats[i, 8] > 0 and stats[i, 0] >= min_area:
            chosen[c] = i
            keys[c] = -stats[i, 0]
            c += 1
    chosen = chosen[np.argsort(keys, kind="mergesort")]
    return lab, stats[:n + 1], chosen


@cached_njit
def masked_order_statistic(values, mask, q):
    """The value at sorted position ``int(q * (n - 1))`` of the n `values` where `mask`
    > 0 (``np.partition`` of ``values[mask > 0]``); NaN when the mask is empty."""
    return _masked_order_statistic(values, 0, 0, mask, q)


@njit(**_INNER)
def _masked_order_statistic(values, x0, y0, mask, q):
    """`masked_order_statistic` of the window of `values` at (x0, y0) of the mask's size,
    callable from other kernels (rows read through contiguous row views)."""
    h, w = mask.shape
    buf = np.empty(h * w, values.dtype)
    n = 0
    for y in range(h):
        v_row, m_row = values[y0 + y, x0:x0 + w], mask[y]
        for x in range(w):
            if m_row[x] > 0:
                buf[n] = v_row[x]
                n += 1
    if n == 0:
        return np.nan
    return float(_select(buf, n, int(q * (n - 1))))


@njit(**_INNER)
def _select(a, n, k):
    """The k-th smallest of ``a[:n]`` (0-based), reordering `a` in place: Hoare's
    quickselect with a median-of-three pivot (numba's ``np.partition`` sorts more than
    it needs to and is several times slower here)."""
    lo, hi = 0, n - 1
    while hi > lo:
        mid = (lo + hi) // 2
        # median of three to a[mid], then it is the pivot
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        pivot = a[mid]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        # now a[lo..j] <= pivot <= a[i..hi], and a[j+1..i-1] == pivot
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return a[k]
    return a[k]


@njit(**_INNER)
def _membership(diff, diffb, x0, y0, blob_mask, near, contrast, outline_level):
    """Membership images of one fish from the window at (x0, y0) of the difference image
    of the size of `blob_mask` (read a row at a time through contiguous row views).

    Returns (memb, body): ``memb`` = ``diff / contrast`` clipped to [0, 1.5] (about 1
    on the body, 0 on the background) where `near` is set (the mask dilated by 2 px)
    and 0 elsewhere, so other objects nearby do not bias the chords; ``body`` (uint8)
    the blob's pixels whose blurred difference `diffb` is at least `outline_level`.
    """
    h, w = blob_mask.shape
    memb = np.zeros((h, w), np.float32)
    body = np.zeros((h, w), np.uint8)
    for y in range(h):
        d_row, b_row = diff[y0 + y, x0:x0 + w], diffb[y0 + y, x0:x0 + w]
        m_row, n_row, memb_row, body_row = blob_mask[y], near[y], memb[y], body[y]
        for x in range(w):
            if n_row[x]:
                memb_row[x] = min(max(d_row[x] / contrast, 0.0), 1.5)
            if m_row[x] and b_row[x] >= outline_level:
                body_row[x] = 1
    return memb, body


@cached_njit
def order_statistic(flat, position, centre, use_centre):
    """Per column of `flat` (K, N): the value at fractional `position` (0..K-1) of the
    sorted column, interpolated linearly between neighbours (``np.quantile``'s default
    'linear' method at ``q = position / (K - 1)``; the median is position (K - 1) / 2).
    With `use_centre`, of ``|flat - centre|`` instead (a median absolute deviation).
    `order_statistics` at one position."""
    return _order_statistics(flat, np.array([position], np.float64), centre, 1 if use_centre else 0, 1.0)[0]


@cached_njit
def order_statistics(flat, positions, centre, transform, polarity):
    """`order_statistic` at several `positions` from one sort: (len(positions), N), of
    the values (`transform` 0), of ``|flat - centre|`` (1), or of the deviations from
    `centre` against the sign of `polarity`, ``max((centre - flat) * polarity, 0)``
    (2; float32 arithmetic throughout, as NumPy's on float32 arrays)."""
    return _order_statistics(flat, positions, centre, transform, polarity)


@njit(**_INNER)
def _sorting_network(n):
    """The comparators (i, j), i < j, of Batcher's odd-even merge sort of `n` values (a
    power of 2), in the order to apply them: 191 for 32 values."""
    pairs = []
    p = 1
    while p < n:
        k = p
        while k >= 1:
            for j in range(k % p, n - k, 2 * k):
                for i in range(min(k, n - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    out = np.empty((len(pairs), 2), np.int64)
    for q in range(len(pairs)):
        out[q, 0], out[q, 1] = pairs[q]
    return out


@njit(**_INNER)
def _order_statistics(flat, positions, centre, transform, polarity):
    """`order_statistics`: every column sorted by a fixed sorting network, applied to a
    block of columns at a time, each comparator a min and a max along the block's
    contiguous rows (vectorised; a per-column insertion sort, branching on every value,
    took four times as long over a frame). The K values are padded to a power of 2
    with +inf, which sorts last. Exactly the sorted values, so exactly the order
    statistics."""
    k, n = flat.shape
    m = 1
    while m < k:
        m *= 2
    net = _sorting_network(m)
    n_pos = positions.shape[0]
    out = np.empty((n_pos, n), np.float32)
    lo = np.empty(n_pos, np.int64)
    hi = np.empty(n_pos, np.int64)
    frac = np.empty(n_pos)
    for t in range(n_pos):
        lo[t] = int(np.floor(positions[t]))
        hi[t] = min(lo[t] + 1, k - 1)
        frac[t] = positions[t] - lo[t]
    block = 256
    buf = np.empty((m, block), np.float32)
    inf = np.float32(np.inf)
    pol, zero = np.float32(polarity), np.float32(0.0)
    for j0 in range(0, n, block):
        nb = min(block, n - j0)
        c_row = centre[j0:j0 + nb] if transform != 0 else centre[:0]
        for i in range(k):
            row, f_row = buf[i], flat[i, j0:j0 + nb]  # contiguous row views: vectorised loops
            if transform == 1:
                for b in range(nb):
                    row[b] = abs(f_row[b] - c_row[b])
            elif transform == 2:
                for b in range(nb):
                    row[b] = max((c_row[b] - f_row[b]) * pol, zero)
            else:
                for b in range(nb):
                    row[b] = f_row[b]
        for i in range(k, m):
            buf[i, :] = inf
        for c in range(net.shape[0]):
            r0, r1 = buf[net[c, 0]], buf[net[c, 1]]
            for b in range(block):
                a, z = r0[b], r1[b]
                r0[b] = min(a, z)
                r1[b] = max(a, z)
        for t in range(n_pos):
            r_lo, r_hi, f = buf[lo[t]], buf[hi[t]], frac[t]
            for b in range(nb):
                v0 = float(r_lo[b])
                out[t, j0 + b] = v0 + f * (float(r_hi[b]) - v0)
    return out


@njit(**_INNER)
def _flood_flat(state, offsets, queue, seed, match, value):
    """Breadth-first flood on a flat padded image: from `seed`, every pixel reached
    through `offsets` whose `state` is `match` gets `value` (the seed too). Returns the
    count; the pixels are ``queue[:count]``. The caller's padding keeps every step on
    the array."""
    state[seed] = value
    queue[0] = seed
    head, tail = 0, 1
    while head < tail:
        p = queue[head]
        head += 1
        for k in range(offsets.shape[0]):
            q = p + offsets[k]
            if state[q] == match:
                state[q] = value
                queue[tail] = q
                tail += 1
    return tail


@njit(**_INNER)
def _fill_box(body, memb, faint_level):
    """`fill_outline` on the box of the body's pixels grown by 1 px (the outside flood
    seeded from its rim is the flood from the window's border there); returns
    (largest, solid, chord, number of pixels raised), all of the box's size (chord only
    when a pixel was raised: 0 x 0 otherwise).

    The floods run on flat copies padded by 2 px, the outer ring marked as a wall: no
    pixel ever steps off the array, so neighbours are index offsets without bounds
    checks (3-4x faster than 2-D indexing with checks).
    """
    h, w = body.shape
    W = w + 4
    N = (h + 4) * W
    # labels: -1 the wall (the padding's outer ring), -2 a body pixel not labelled yet,
    # 0 background, then each 8-connected part's number
    wall, unlabelled = np.int32(-1), np.int32(-2)
    labels = np.zeros(N, np.int32)
    pixels = np.empty(h * w, np.int32)  # the body's, in raster order
    n_px = 0
    for y in range(h):
        for x in range(w):
            if body[y, x]:
                labels[(y + 2) * W + x + 2] = unlabelled
                pixels[n_px] = (y + 2) * W + x + 2
                n_px += 1
    for x in range(W):
        labels[x] = wall
        labels[N - W + x] = wall
    for y in range(h + 4):
        labels[y * W] = wall
        labels[y * W + W - 1] = wall
    queue = np.empty(N, np.int32)
    off8 = np.array([-W - 1, -W, -W + 1, -1, 1, W - 1, W, W + 1], np.int32)
    off4 = np.array([-W, -1, 1, W], np.int32)
    best, best_n, n_lab = 0, 0, 0
    for u in range(n_px):
        p0 = pixels[u]
        if labels[p0] == unlabelled:
            n_lab += 1
            size = _flood_flat(labels, off8, queue, p0, unlabelled, np.int32(n_lab))
            if size > best_n:
                best, best_n = n_lab, size
    largest = np.zeros((h, w), np.uint8)
    solid = np.zeros((h, w), np.uint8)
    # the chord membership is made only when a hole is raised (rare), not copied from
    # `memb` (a strided view) every time
    chord = np.empty((0, 0), np.float32)
    n_raised = 0
    if best == 0:
        return largest, solid, chord, n_raised
    # outside: the free pixels (not the largest part) 4-connected to the border, flooded
    # from the padding's inner ring
    state = np.zeros(N, np.uint8)  # 1 largest part, 2 outside, 3 wall
    for p in range(N):
        if labels[p] == best:
            state[p] = 1
        elif labels[p] == wall:
            state[p] = 3
    _flood_flat(state, off4, queue, W + 1, 0, 2)
    for y in range(h):
        for x in range(w):
            p = (y + 2) * W + x + 2
            if state[p] == 1:
                largest[y, x] = 1
            if state[p] != 2:
                solid[y, x] = 1
    # faint regions inside (4-connected), each raised unless it opens onto the rim (a
    # pixel with an 8-neighbour outside)
    faint = np.zeros(N, np.uint8)  # 1 faint and unvisited, 2 visited
    for y in range(h):
        for x in range(w):
            if solid[y, x] and memb[y, x] < faint_level:
                faint[(y + 2) * W + x + 2] = 1
    for p0 in range(N):
        if faint[p0] != 1:
            continue
        tail = _flood_flat(faint, off4, queue, p0, 1, 2)
        open_rim = False
        for u in range(tail):
            p = queue[u]
            for k in range(8):
                if state[p + off8[k]] >= 2:
                    open_rim = True
                    break
            if open_rim:
                break
        if not open_rim:
            if chord.shape[0] == 0:
                chord = np.empty((h, w), np.float32)
                for y in range(h):
                    for x in range(w):
                        chord[y, x] = memb[y, x]
            for u in range(tail):
                p = queue[u]
                y, x = p // W - 2, p % W - 2
                if chord[y, x] < 1.0:
                    chord[y, x] = 1.0
                    n_raised += 1
    return largest, solid, chord, n_raised


@njit(**_INNER)
def _fill_outline(body, memb, faint_level):
    """`fill_outline`, callable from other kernels."""
    h, w = body.shape
    largest = np.zeros((h, w), np.uint8)
    solid = np.zeros((h, w), np.uint8)
    # all the work inside the box of the body's pixels grown by 1 px: temporaries of
    # the window's size were most of the cost (memory traffic, not arithmetic)
    by0, by1, bx0, bx1 = h, 0, w, 0
    for y in range(h):
        for x in range(w):
            if body[y, x]:
                by0, by1 = min(by0, y), max(by1, y + 1)
                bx0, bx1 = min(bx0, x), max(bx1, x + 1)
    if by1 == 0:
        return largest, solid, memb
    y0, y1, x0, x1 = max(0, by0 - 1), min(h, by1 + 1), max(0, bx0 - 1), min(w, bx1 + 1)
    lg, sd, ch, n_raised = _fill_box(body[y0:y1, x0:x1], memb[y0:y1, x0:x1], faint_level)
    largest[y0:y1, x0:x1] = lg
    solid[y0:y1, x0:x1] = sd
    if n_raised == 0:
        return largest, solid, memb
    chord = memb.copy()
    chord[y0:y1, x0:x1] = ch
    return largest, solid, chord


@cached_njit
def fill_outline(body, memb, faint_level):
    """The fish's outline region and the membership for its chords, in one pass.

    Returns (body, solid, chord_memb): `body` reduced to its largest 8-connected
    component; `solid` that component with everything inside its outer outline filled
    (the background pixels not 4-connected to the window's border, as
    ``cv2.drawContours`` of the external contour fills them); `chord_memb` = `memb` with
    the holes raised to at least 1: 4-connected faint regions (membership below
    `faint_level`) inside `solid` that do not open onto its rim (no pixel with an
    8-neighbour outside `solid`) -- specular highlights, caustics on the body, whereas a
    pectoral fin lying on the rim keeps its grey levels.
    """
    return _fill_outline(body, memb, faint_level)


@njit(**_INNER)
def _dilate5_x(img):
    """1 where any of the 5 pixels img[y, x - 2 .. x + 2] (those inside) is set, else 0:
    a running count along each row."""
    h, w = img.shape
    out = np.zeros((h, w), np.uint8)
    for y in range(h):
        run = 0
        for x in range(min(2, w)):
            run += img[y, x]
        for x in range(w):
            if x + 2 < w:
                run += img[y, x + 2]
            if x >= 3:
                run -= img[y, x - 3]
            out[y, x] = 1 if run > 0 else 0
    return out


@njit(**_INNER)
def _dilate5(img):
    """The 5 x 5 square dilation of a 0/1 image (as ``cv2.dilate``, pixels outside
    ignored): `_dilate5_x` along the rows, then a running count down the columns of
    that, a row at a time (no transposed copies)."""
    h, w = img.shape
    rows = _dilate5_x(img)
    out = np.zeros((h, w), np.uint8)
    count = np.zeros(w, np.int32)
    for y in range(min(2, h)):
        for x in range(w):
            count[x] += rows[y, x]
    for y in range(h):
        if y + 2 < h:
            for x in range(w):
                count[x] += rows[y + 2, x]
        if y >= 3:
            for x in range(w):
                count[x] -= rows[y - 3, x]
        for x in range(w):
            out[y, x] = 1 if count[x] > 0 else 0
    return out


@cached_njit
def fish_images(diff, diffb, blob_mask, bx0, by0, box, q, outline_fraction, faint_level):
    """`_fish_images` (see there), callable from Python."""
    return _fish_images(diff, diffb, blob_mask, bx0, by0, box, q, outline_fraction, faint_level)


@njit(**_INNER)
def _fish_images(diff, diffb, blob_mask, bx0, by0, box, q, outline_fraction, faint_level):
    """Everything of one fish that the midline needs, from its blob, in one call.

    `blob_mask` (uint8) is the blob's pixels in its bounding box, whose corner is at
    (bx0, by0) in the window of `diff` and `diffb`; `box` = (x0, y0, x1, y1) the fish's
    own box in that window, the mask's box grown by 3 px. Returns (contrast, memb, body,
    solid, chord_memb): the blob's contrast, the value at sorted position
    ``int(q * (n - 1))`` of `diffb` over its n pixels (`masked_order_statistic`), and, in
    the box, the membership images of `_membership` (the mask dilated by 2 px, the
    outline level ``outline_fraction`` times the contrast) and the outline of
    `fill_outline`. One call instead of four round trips through Python and OpenCV.
    """
    mh, mw = blob_mask.shape
    contrast = _masked_order_statistic(diffb, bx0, by0, blob_mask, q)
    x0, y0, x1, y1 = box
    h, w = y1 - y0, x1 - x0
    mask = np.zeros((h, w), np.uint8)
    for y in range(mh):
        for x in range(mw):
            mask[by0 - y0 + y, bx0 - x0 + x] = blob_mask[y, x]
    # within 2 px of the mask (a 5 x 5 dilation, as cv2.dilate): along x, then along y
    near = _dilate5(mask)
    c = max(contrast, 1e-6) if contrast == contrast else 1e-6
    memb, body = _membership(diff, diffb, x0, y0, mask, near, c, outline_fraction * c)
    body, solid, chord = _fill_outline(body, memb, faint_level)
    return contrast, memb, body, solid, chord


# == blobs ===================================================================================
@njit(**_INNER)
def _candidates(stats, chosen, max_blobs, ox, oy, frame_h, frame_w):
    """The blobs worth considering among `_label_components`' `chosen` labels: of the
    2 * `max_blobs` largest, the `max_blobs` of most mass, in that order (a stable sort:
    equal masses stay largest first). Returns (labels, elongation, touches_border): the
    elongation sqrt(major / max(minor, 0.25)) of the second moments (1 under 3 px);
    touching when the blob comes within 1 px of the border of the `frame_h` x `frame_w`
    frame, the window being at (ox, oy) in it."""
    n = min(chosen.shape[0], 2 * max_blobs)
    keys = np.empty(n)
    for c in range(n):
        keys[c] = -stats[chosen[c], 7]
    labels = chosen[:n][np.argsort(keys, kind="mergesort")][:max_blobs]
    elong = np.ones(labels.shape[0])
    touches = np.zeros(labels.shape[0], np.bool_)
    for r in range(labels.shape[0]):
        st = stats[labels[r]]
        x, y = int(st[1]), int(st[2])
        bw, bh = int(st[3]) - x, int(st[4]) - y
        if st[0] >= 3:
            elong[r] = np.sqrt(st[9] / max(st[10], 0.25))
        touches[r] = ox + x <= 1 or oy + y <= 1 or ox + x + bw >= frame_w - 1 or oy + y + bh >= frame_h - 1
    return labels, elong, touches


@cached_njit
def blob_candidates(diff, low, high, min_area, ox, oy, frame_h, frame_w, max_blobs):
    """`_label_components` of the window, then its `_candidates`: (lab, stats, labels,
    elongation, touches_border) for `fishtrack.points.segment.find_blobs`."""
    lab, stats, chosen = _label_components(diff, low, high, min_area)
    labels, elong, touches = _candidates(stats, chosen, max_blobs, ox, oy, frame_h, frame_w)
    return lab, stats, labels, elong, touches


# == one frame of the tracker ================================================================
@cached_njit
def select_fish(diff, diffb, low, high, min_area, ox, oy, frame_h, frame_w, area0, length0, pred_x, pred_y,
                has_pred, misses, max_blobs, q, outline_fraction, faint_level):
    """The fish in one window of the tracker, and its images for the midline, in one call.

    `diff` and `diffb` (its blur) are the window at (ox, oy) of a frame of `frame_h` x
    `frame_w` px. The hysteresis components (`_label_components`: seeds above `high`,
    grown above `low`, at least `min_area` px) and their `_candidates`, as
    `fishtrack.points.segment.find_blobs` has them. Without a history (``area0 <= 0``) the one of most
    ``log(mass + 1) + log(min(1, elongation / 2))``, less 1 when it comes within 1 px of
    the frame's border. With one: the candidates from 0.35 to 2.8 times the expected
    area `area0`, scored ``-2 |log(area / area0)| + 0.3 log(mass + 1)``, less
    ``3 d^2`` for the distance d from the predicted centre (`pred_x`, `pred_y`) in
    body lengths `length0`, and refused beyond ``1 + 0.5 misses`` (with a prediction
    and fewer than 10 misses in a row); the first of the highest score wins.

    Returns (found, blob, boxes, memb, body, solid, chord_memb): `blob` = (x0, y0 in the
    frame, width, height, area, centroid x, y in the frame, mass, contrast) of the
    chosen component (when none is chosen, ``blob[0]`` is the number of candidates
    refused); `boxes` = its own box in the window, the mask's grown by 3 px
    (x0, y0, x1, y1), then the room for a faint tail beyond it, grown by
    ``max(8, 0.45 * max(width, height))``; the images are `_fish_images` over the
    fish's own box.
    """
    lab, stats, chosen = _label_components(diffb, low, high, min_area)
    labels, elong, touches = _candidates(stats, chosen, max_blobs, ox, oy, frame_h, frame_w)
    best, best_s = -1, -np.inf
    for r in range(labels.shape[0]):
        i = labels[r]
        st = stats[i]
        area, mass = st[0], st[7]
        if area0 <= 0:
            s = np.log(mass + 1) + np.log(max(min(1.0, elong[r] / 2.0), 1e-12)) - (1.0 if touches[r] else 0.0)
        else:
            ratio = area / area0
            if not (0.35 < ratio < 2.8):
                continue
            s = -2.0 * abs(np.log(ratio)) + 0.3 * np.log(mass + 1)
            if has_pred and misses < 10:
                d = np.hypot(ox + st[5] - pred_x, oy + st[6] - pred_y) / max(length0, 1.0)
                if d > 1.0 + 0.5 * misses:
                    continue
                s -= 3.0 * d * d
        if s > best_s:
            best, best_s = i, s
    blob = np.zeros(9)
    boxes = np.zeros(8, np.int64)
    if best < 0 or (area0 <= 0 and stats[best, 0] < min_area):
        blob[0] = labels.shape[0]  # the candidates refused (0: none at all)
        empty = np.zeros((0, 0), np.float32)
        return False, blob, boxes, empty, np.zeros((0, 0), np.uint8), np.zeros((0, 0), np.uint8), empty
    st = stats[best]
    x, y = int(st[1]), int(st[2])
    bw, bh = int(st[3]) - x, int(st[4]) - y
    mask = np.empty((bh, bw), np.uint8)
    for yy in range(bh):
        for xx in range(bw):
            mask[yy, xx] = 1 if lab[y + yy, x + xx] == best else 0
    dh, dw = diff.shape
    boxes[0], boxes[1] = max(0, x - 3), max(0, y - 3)
    boxes[2], boxes[3] = min(dw, x + bw + 3), min(dh, y + bh + 3)
    pad = int(max(8.0, 0.45 * max(bh, bw)))
    boxes[4], boxes[5] = max(0, x - pad), max(0, y - pad)
    boxes[6], boxes[7] = min(dw, x + bw + pad), min(dh, y + bh + pad)
    contrast, memb, body, solid, chord = _fish_images(diff, diffb, mask, x, y,
                                                      (boxes[0], boxes[1], boxes[2], boxes[3]), q,
                                                      outline_fraction, faint_level)
    blob[0], blob[1], blob[2], blob[3] = ox + x, oy + y, bw, bh
    blob[4], blob[5], blob[6], blob[7], blob[8] = st[0], ox + st[5], oy + st[6], st[7], contrast
    return True, blob, boxes, memb, body, solid, chord


@cached_njit
def midline_into(values, line, outline, memb, cm, rdiff, r_contrast, r_window, r_origin, n_points, n_iter,
                 tip_floor, ridge_floor, solid, ox, oy, length_hint=0.0):
    """`_midline` of an OpenCV outline (N, 1, 2) int32, with a ridge image, written into
    the tracker's per-frame store instead of returned (a dozen results boxed for Python
    cost more than they are worth, once a frame): ``values[:18]`` = end A, end B, A and
    B on the body axis, mid, the strict tips of A and B (x, y each), then width_px,
    s_mid, length_px, shape_evidence; `line` (n_points, 2) float32 the midline from A to
    B. Returns whether the midline was measured (False for an outline of fewer than
    `MIN_OUTLINE_POINTS` points, as `fishtrack.points.segment.measure_midline`, or a body under
    3 px long). `length_hint`: see `_midline`."""
    n = outline.shape[0]
    if n < MIN_OUTLINE_POINTS:
        return False
    cnt = np.empty((n, 2))
    for k in range(n):
        cnt[k, 0], cnt[k, 1] = outline[k, 0, 0], outline[k, 0, 1]
    (ok, pts, widths, end_a, end_b, axis_a, axis_b, mid, width_px, s_mid, length,
     evidence, strict) = _midline(cnt, memb, cm, rdiff, r_contrast, r_window, r_origin, True, n_points, n_iter,
                                  tip_floor, ridge_floor, solid, ox, oy, length_hint)
    if not ok:
        return False
    for k, p in enumerate((end_a, end_b, axis_a, axis_b, mid, strict[0], strict[1])):
        values[2 * k], values[2 * k + 1] = p[0], p[1]
    values[14], values[15], values[16], values[17] = width_px, s_mid, length, evidence
    for k in range(n_points):
        line[k, 0], line[k, 1] = pts[k, 0], pts[k, 1]
    return True


# == clip-wide identity and places along the body ==========================================
@cached_njit
def match_ends(end_a, end_b, evidence, idx, body_len, flip_cost, hard_margin):
    """Step 1 of `fishtrack.points.tracker.resolve_head_tail`: pair the ends of consecutive
    found frames `idx` by distance, swapping A and B (and the sign of `evidence`) in
    place where the crossed pairing is shorter. Returns (swapped, flip cost into each
    frame of `idx`)."""
    n, m = end_a.shape[0], idx.shape[0]
    swapped = np.zeros(n, np.bool_)
    trans = np.zeros(m)
    for k in range(1, m):
        t, p = idx[k], idx[k - 1]
        trans[k] = _pair_ends(end_a, end_b, evidence, swapped, t, p, t - p, body_len, flip_cost, hard_margin)
    return swapped, trans


@njit(**_INNER)
def _pair_ends(end_a, end_b, evidence, swapped, t, p, gap, body_len, flip_cost, hard_margin):
    """Row `t` against row `p`, `gap` frames before it: swap t's ends (and the sign of its
    evidence) where the crossed pairing is shorter; return the cost of a flip into t."""
    same = (np.hypot(end_a[t, 0] - end_a[p, 0], end_a[t, 1] - end_a[p, 1])
            + np.hypot(end_b[t, 0] - end_b[p, 0], end_b[t, 1] - end_b[p, 1]))
    cross = (np.hypot(end_a[t, 0] - end_b[p, 0], end_a[t, 1] - end_b[p, 1])
             + np.hypot(end_b[t, 0] - end_a[p, 0], end_b[t, 1] - end_a[p, 1]))
    if cross < same:
        for c in range(2):
            end_a[t, c], end_b[t, c] = end_b[t, c], end_a[t, c]
        evidence[t] = -evidence[t]
        swapped[t] = True
        same, cross = cross, same
    margin = (cross - same) / body_len
    if margin > hard_margin and gap <= 3:
        return np.inf
    return flip_cost * min(max(margin / 1.0, 0.02), 1.0) / (1.0 + 0.2 * (gap - 1))


@cached_njit
def motion_log_odds(centre, end_a, end_b, idx, body_len):
    """Step 2 of `resolve_head_tail`, from motion: the centre's velocity over two found
    frames either side, along A - B, in 1 % of a body length per frame, clipped to
    +-2 (0 where undefined)."""
    n, m = end_a.shape[0], idx.shape[0]
    out = np.zeros(n)
    for k in range(m):
        t = idx[k]
        lo_k, hi_k = max(0, k - 2), min(m - 1, k + 2)
        if hi_k == lo_k:
            continue
        t0, t1 = idx[lo_k], idx[hi_k]
        vx = (centre[t1, 0] - centre[t0, 0]) / (t1 - t0)
        vy = (centre[t1, 1] - centre[t0, 1]) / (t1 - t0)
        ux, uy = end_a[t, 0] - end_b[t, 0], end_a[t, 1] - end_b[t, 1]
        un = np.hypot(ux, uy)
        if un <= 0:
            continue
        along = vx * (ux / un) + vy * (uy / un)
        out[t] = min(max(along / (0.01 * body_len), -2.0), 2.0)
    return out


@cached_njit
def viterbi_two_state(cost0, cost1, trans):
    """Step 3 of `resolve_head_tail`: the cheapest state sequence (0: A is the head,
    1: B is) for per-frame costs `cost0`, `cost1` and a cost `trans[k]` of changing
    state into frame k; ties keep the state."""
    m = cost0.shape[0]
    back = np.zeros((m, 2), np.int8)
    acc0, acc1 = cost0[0], cost1[0]
    for k in range(1, m):
        stay0, flip0 = acc0, acc1 + trans[k]
        stay1, flip1 = acc1, acc0 + trans[k]
        back[k, 0] = 0 if stay0 <= flip0 else 1
        back[k, 1] = 1 if stay1 <= flip1 else 0
        acc0, acc1 = min(stay0, flip0) + cost0[k], min(stay1, flip1) + cost1[k]
    state = np.zeros(m, np.int8)
    state[m - 1] = 0 if acc0 <= acc1 else 1
    for k in range(m - 1, 0, -1):
        state[k - 1] = back[k, state[k]]
    return state


@cached_njit
def arc_lengths(lines):
    """Cumulative arc length (k, M) along each of k polylines (k, M, 2), 0 at the first point."""
    s = np.zeros((lines.shape[0], lines.shape[1]))
    for r in range(lines.shape[0]):
        s[r] = arc_length(lines[r])
    return s


@cached_njit
def nearest_arc(lines, s, points):
    """Arc length along each polyline (k, M, 2), with cumulative lengths `s` (k, M), of
    its point nearest to ``points[r]`` (the first segment's on a tie)."""
    k, m = lines.shape[0], lines.shape[1]
    out = np.empty(k)
    for r in range(k):
        best, best_arc = np.inf, 0.0
        for j in range(m - 1):
            sx, sy = lines[r, j + 1, 0] - lines[r, j, 0], lines[r, j + 1, 1] - lines[r, j, 1]
            seg_len = np.hypot(sx, sy)
            rx, ry = points[r, 0] - lines[r, j, 0], points[r, 1] - lines[r, j, 1]
            t = min(max((rx * sx + ry * sy) / max(seg_len ** 2, 1e-12), 0.0), 1.0)
            d = np.hypot(points[r, 0] - (lines[r, j, 0] + t * sx), points[r, 1] - (lines[r, j, 1] + t * sy))
            if d < best:
                best, best_arc = d, s[r, j] + t * seg_len
        out[r] = best_arc
    return out


@cached_njit
def point_at_arc(lines, s, arc):
    """The point at arc length ``arc[r]`` along each polyline (k, M, 2) (``np.interp`` of
    its x and y over `s`, clamped at the ends)."""
    k = lines.shape[0]
    out = np.empty((k, 2))
    for r in range(k):
        out[r, 0] = np.interp(arc[r], s[r], lines[r, :, 0])
        out[r, 1] = np.interp(arc[r], s[r], lines[r, :, 1])
    return out



# == the same identity steps over a clip read block by block ===============================
@cached_njit
def match_ends_compact(end_a, end_b, evidence, pos, body_len, flip_cost, hard_margin):
    """`match_ends` over compact rows (the found frames only, at clip positions `pos`):
    row 0 is the first found frame, or the last one of the previous block (already
    matched, its cost ignored). The same steps, in the same order. Returns (swapped,
    flip cost into each row)."""
    m = end_a.shape[0]
    swapped = np.zeros(m, np.bool_)
    trans = np.zeros(m)
    for k in range(1, m):
        trans[k] = _pair_ends(end_a, end_b, evidence, swapped, k, k - 1, pos[k] - pos[k - 1], body_len, flip_cost,
                              hard_margin)
    return swapped, trans


@cached_njit
def motion_log_odds_compact(centre, end_a, end_b, pos, body_len, first, stop, n_total, offset):
    """`motion_log_odds` of compact rows ``first..stop-1`` (the found frames at clip
    positions `pos`), whose neighbours two rows either side are in the arrays; row r is
    found frame ``offset + r`` of the clip's `n_total`. The same steps, in the same order."""
    out = np.zeros(stop - first)
    for r in range(first, stop):
        k = offset + r
        lo_k, hi_k = max(0, k - 2), min(n_total - 1, k + 2)
        if hi_k == lo_k:
            continue
        r0, r1 = lo_k - offset, hi_k - offset
        t0, t1 = pos[r0], pos[r1]
        vx = (centre[r1, 0] - centre[r0, 0]) / (t1 - t0)
        vy = (centre[r1, 1] - centre[r0, 1]) / (t1 - t0)
        ux, uy = end_a[r, 0] - end_b[r, 0], end_a[r, 1] - end_b[r, 1]
        un = np.hypot(ux, uy)
        if un <= 0:
            continue
        along = vx * (ux / un) + vy * (uy / un)
        out[r - first] = min(max(along / (0.01 * body_len), -2.0), 2.0)
    return out


@cached_njit
def viterbi_forward(cost0, cost1, trans, acc0, acc1, first_block):
    """The forward half of `viterbi_two_state` over one block of rows, carrying the two
    accumulated costs from the previous block (`first_block`: none, they start at row 0's
    costs). Returns (back pointers (m, 2), acc0, acc1)."""
    m = cost0.shape[0]
    back = np.zeros((m, 2), np.int8)
    start = 0
    if first_block:
        acc0, acc1 = cost0[0], cost1[0]
        start = 1
    for k in range(start, m):
        stay0, flip0 = acc0, acc1 + trans[k]
        stay1, flip1 = acc1, acc0 + trans[k]
        back[k, 0] = 0 if stay0 <= flip0 else 1
        back[k, 1] = 1 if stay1 <= flip1 else 0
        acc0, acc1 = min(stay0, flip0) + cost0[k], min(stay1, flip1) + cost1[k]
    return back, acc0, acc1


@cached_njit
def viterbi_backward(back, acc0, acc1):
    """The backward half of `viterbi_two_state`: the states from all rows' back pointers."""
    m = back.shape[0]
    state = np.zeros(m, np.int8)
    if m == 0:
        return state
    state[m - 1] = 0 if acc0 <= acc1 else 1
    for k in range(m - 1, 0, -1):
        state[k - 1] = back[k, state[k]]
    return state
