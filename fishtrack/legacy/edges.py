"""Laplacian-of-Gaussian edges with the semantics of MATLAB's ``edge(I, 'log')``.

The 2007 script (thesis Appendix D) called ``BW1 = edge(J1, 'log')`` on every frame,
with its automatic threshold (the ``thresh = 0.05`` two lines above is never used), and
displayed ``imshow(~BW1)``: black edges on white. fishtrack reproduces the rule of the
2009+ Image Processing Toolbox ``edge.m`` pixel for pixel, and writes edges white on
black (``fishtrack edges``); invert the PNG to see what the script showed.

The rule (``variant='2009'``, the default)
-------------------------------------------
1. ``a`` = the image scaled to [0, 1]: ``uint8 / 255``, ``uint16 / 65535``; float input
   is used as is (MATLAB ``im2double``).
2. Kernel: ``n = 2*ceil(3*sigma) + 1`` (odd, > 6 sigma); on the grid
   ``x, y = -(n-1)/2 .. (n-1)/2`` (MATLAB ``fspecial('log', n, sigma)``)::

       g  = exp(-(x^2 + y^2) / (2 sigma^2));   g[g < eps*max(g)] = 0;   g = g / sum(g)
       h1 = g * (x^2 + y^2 - 2 sigma^2) / sigma^4
       h  = h1 - sum(h1) / n^2

   and ``edge.m`` subtracts the mean once more (``op = op - sum(op)/numel(op)``) so the
   kernel sums to zero.
3. ``b = imfilter(a, op, 'replicate')``: correlation (the kernel is symmetric, so also
   convolution), the image extended by repeating its border pixels.
   Values of ``b`` within floating-point rounding of zero (`rounding_floor`, about
   7e-14 for sigma 2 and a [0, 1] image) are set to exactly 0: that is what exact
   arithmetic gives on flat patches. Without it the sign of rounding noise decides edges
   beside every clean step (MATLAB's own output there depends on its rounding, in
   single precision); on camera frames, where ``|b|`` is about 1e-3, it changes nothing.
4. Threshold ``T = 0.75 * mean(|b|)`` over the whole image (``0.75*mean2(abs(b))``),
   unless the user gives ``T``.
5. Pixel ``p`` (not on the outer one-pixel border) is an edge when
   - ``b(p) < 0`` and one of its 4-neighbours ``q`` has ``b(q) > 0`` and
     ``|b(p) - b(q)| > T`` (the edge is put on the negative side of the crossing); or
   - ``b(p) == 0`` exactly, and its two neighbours on opposite sides along a row or a
     column have opposite signs (``b(l) < 0 < b(r)`` or ``b(l) > 0 > b(r)``, likewise
     up/down) with ``|b(l) - b(r)| > 2 T``.

   Neighbours may lie on the border; border pixels themselves are never marked.
   Inequalities are strict.

``variant='pre2009'`` is the older ``edge.m`` (the one MATLAB 7.x of 2007 may have
shipped): ``b = filter2(op, a)`` (zero padding outside the image) and ``T`` averaged over
the interior pixels only. Everything else is identical.

Precision: fishtrack filters in float64. MATLAB 2009+ converts integer images with
``im2single`` and filters in single precision; the two differ by rounding only, which
can flip a pixel only when ``|b(p) - b(q)|`` lies within about 1e-7 relative of ``T``.

References
----------
MATLAB Image Processing Toolbox ``edge.m`` (revision 5.26.4.8, 2009; the 'log' branch
and its zero-crossing search) and ``fspecial.m`` ('log'); D. Marr and E. Hildreth,
"Theory of edge detection", Proc. R. Soc. Lond. B 207 (1980) 187-217.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

import cv2
import numpy as np

from fishtrack.errors import UsageError, require_positive

VARIANTS = ("2009", "pre2009")


def _check_sigma(sigma) -> float:
    return require_positive(sigma, "sigma", expected="a positive number of pixels")


def log_kernel_size(sigma: float) -> int:
    """``2*ceil(3*sigma) + 1``: the side of ``edge.m``'s LoG kernel, px."""
    return 2 * math.ceil(3 * _check_sigma(sigma)) + 1


def log_kernel(sigma: float = 2.0, size: int | None = None) -> np.ndarray:
    """The zero-sum LoG kernel ``edge(I, 'log')`` filters with.

    MATLAB ``fspecial('log', size, sigma)`` followed by ``edge.m``'s own zero-sum step
    (see the module docstring for the formula).

    Parameters
    ----------
    sigma : float
        Standard deviation of the Gaussian, px (> 0).
    size : int, optional
        Kernel side, px (odd); default ``2*ceil(3*sigma) + 1``.

    Returns
    -------
    ndarray of shape (size, size), float64
        Negative at the centre, summing to zero (to rounding).
    """
    sigma = _check_sigma(sigma)
    if size is None:
        size = log_kernel_size(sigma)
    size = int(size)
    if size < 1 or size % 2 == 0:
        raise UsageError(f"LoG kernel size must be a positive odd number, but got {size}")
    half = (size - 1) / 2
    coords = np.arange(-half, half + 1)
    x, y = np.meshgrid(coords, coords)
    r2 = x * x + y * y
    var = sigma * sigma
    g = np.exp(-r2 / (2 * var))
    g[g < np.finfo(float).eps * g.max()] = 0
    g = g / g.sum()
    h1 = g * (r2 - 2 * var) / (var * var)
    h = h1 - h1.sum() / h1.size  # fspecial: make the filter sum to zero
    return h - h.sum() / h.size  # edge.m does it once more


def _to_unit(gray: np.ndarray) -> np.ndarray:
    """MATLAB ``im2double``: integer images to [0, 1], float kept."""
    gray = np.asarray(gray)
    if gray.ndim != 2:
        raise ValueError(f"Expected a grayscale image of shape (H, W), but got shape {gray.shape}")
    if gray.dtype == np.bool_:
        return gray.astype(np.float64)
    if gray.dtype in (np.uint8, np.uint16):
        a = gray.astype(np.float64)
        a /= 255.0 if gray.dtype == np.uint8 else 65535.0
        return a
    if np.issubdtype(gray.dtype, np.floating):
        return gray.astype(np.float64)
    raise ValueError(f"Expected a uint8, uint16 or float image, but got dtype {gray.dtype}")


def log_response(gray: np.ndarray, *, sigma: float = 2.0, variant: str = "2009") -> np.ndarray:
    """``b``: the image filtered with the LoG kernel, as ``edge(I, 'log')`` computes it.

    Parameters
    ----------
    gray : ndarray of shape (H, W), uint8, uint16 or float
        Integer images are scaled to [0, 1] first (``im2double``).
    sigma : float
        Gaussian standard deviation, px.
    variant : {'2009', 'pre2009'}
        Border handling: replicate (2009+ ``imfilter(..., 'replicate')``) or zeros
        (older ``filter2``).

    Returns
    -------
    ndarray of shape (H, W), float64
        Negative on the bright side of an edge, positive on the dark side; exactly 0
        where ``|b|`` is within floating-point rounding of zero (`rounding_floor`).

    Notes
    -----
    The kernel is applied in separable form, which is the same sum in exact
    arithmetic: with ``e(x) = exp(-x^2 / (2 sigma^2))``, ``g = e / sum(e)`` and
    ``d(x) = g(x) (x^2 - sigma^2) / sigma^4``, the Gaussian is ``g(y) g(x)`` and
    ``h1(y, x) = g(y) d(x) + d(y) g(x)``; the zero-sum steps subtract a constant ``c``,
    i.e. ``c`` times an n x n box sum. (``fspecial``'s ``g < eps*max(g)`` cut never
    fires for a ``2*ceil(3*sigma) + 1`` kernel: its smallest value is ``exp(-9)``.)
    Borders are extended the same way for the 1-D passes as for the 2-D filter.
    """
    if variant not in VARIANTS:
        raise UsageError(f"Invalid edge variant '{variant}'. Must be one of: {', '.join(VARIANTS)}")
    sigma = _check_sigma(sigma)
    a = _to_unit(gray)
    g, d, c = _separable_log(sigma)
    n = g.size
    border = cv2.BORDER_REPLICATE if variant == "2009" else cv2.BORDER_CONSTANT
    b = cv2.sepFilter2D(a, cv2.CV_64F, d, g, borderType=border)  # kernelX = d, kernelY = g
    b += cv2.sepFilter2D(a, cv2.CV_64F, g, d, borderType=border)
    b += c * cv2.boxFilter(a, cv2.CV_64F, (n, n), normalize=False, borderType=border)
    a_max = float(np.abs(a).max()) if a.size else 0.0
    floor = 4.0 * n * n * np.finfo(np.float64).eps * a_max * (
        2.0 * float(np.abs(g).sum() * np.abs(d).sum()) + n * n * abs(c))
    tiny = b <= floor
    tiny &= b >= -floor
    b[tiny] = 0.0
    return b


def _separable_log(sigma: float) -> tuple[np.ndarray, np.ndarray, float]:
    """``g``, ``d`` and ``c`` with ``log_kernel(sigma) == outer(g, d) + outer(d, g) + c``."""
    half = (log_kernel_size(sigma) - 1) // 2
    x = np.arange(-half, half + 1, dtype=np.float64)
    var = sigma * sigma
    e = np.exp(-x * x / (2 * var))
    g = e / e.sum()
    d = g * (x * x - var) / (var * var)
    h1 = np.outer(g, d) + np.outer(d, g)
    h = h1 - h1.sum() / h1.size
    h = h - h.sum() / h.size
    return g, d, float(h[0, 0] - h1[0, 0])


def rounding_floor(sigma: float = 2.0) -> float:
    """The ``|b|`` below which `log_response` sets ``b`` to 0, for a [0, 1] image.

    A bound on what floating-point rounding alone can produce (``4 n^2 eps`` times the
    sum of the absolute kernel terms). In exact arithmetic a flat patch gives
    ``b = 0`` (the kernel sums to zero); in floating point it gives ``+-1e-17``-sized
    noise whose sign would decide edges (``b(p) = -1e-18`` beside a real
    ``b(q) > T`` is a crossing). Zeroing it gives the exact-arithmetic answer.
    """
    g, d, c = _separable_log(_check_sigma(sigma))
    n = g.size
    return 4.0 * n * n * np.finfo(np.float64).eps * (2.0 * float(np.abs(g).sum() * np.abs(d).sum()) + n * n * abs(c))


def log_threshold(b: np.ndarray, *, variant: str = "2009") -> float:
    """The automatic threshold ``T = 0.75 * mean(|b|)`` (interior only for 'pre2009')."""
    b = np.asarray(b, dtype=np.float64)
    if variant == "pre2009":
        b = b[1:-1, 1:-1]
    if b.size == 0:
        return 0.0
    return float(0.75 * np.abs(b).sum() / b.size)


def log_zero_crossings(b: np.ndarray, threshold: float) -> np.ndarray:
    """``edge.m``'s zero-crossing rule on a filtered image ``b`` (module docstring, 5).

    Parameters
    ----------
    b : ndarray of shape (H, W), float
    threshold : float
        ``T``, in the units of ``b``.

    Returns
    -------
    ndarray of shape (H, W), bool
        True at edge pixels; the outer one-pixel border is always False.
    """
    b = np.asarray(b, dtype=np.float64)
    if b.ndim != 2:
        raise ValueError(f"Expected b of shape (H, W), but got shape {b.shape}")
    t = float(threshold)
    e = np.zeros(b.shape, dtype=bool)
    if b.shape[0] < 3 or b.shape[1] < 3:
        return e
    neg, pos = b < 0, b > 0
    # each horizontal / vertical pair with opposite strict signs and a jump > T marks its
    # negative pixel; pairs reaching into the border still count for the interior pixel
    # (cv2.absdiff: the same float64 |x - y| as numpy, several times faster here)
    big = cv2.absdiff(b[:, :-1], b[:, 1:]) > t
    e[:, :-1] |= neg[:, :-1] & pos[:, 1:] & big
    e[:, 1:] |= pos[:, :-1] & neg[:, 1:] & big
    big = cv2.absdiff(b[:-1], b[1:]) > t
    e[:-1] |= neg[:-1] & pos[1:] & big
    e[1:] |= pos[:-1] & neg[1:] & big
    # exact zeros between opposite signs (rare: evaluated only where b == 0)
    zero = b[1:-1, 1:-1] == 0
    rows, cols = np.nonzero(zero) if zero.any() else (np.empty(0, int), np.empty(0, int))
    if rows.size:
        rows, cols = rows + 1, cols + 1
        for (r0, c0), (r1, c1) in (((0, -1), (0, 1)), ((-1, 0), (1, 0))):
            lo, hi = b[rows + r0, cols + c0], b[rows + r1, cols + c1]
            hit = (((lo < 0) & (hi > 0)) | ((lo > 0) & (hi < 0))) & (np.abs(lo - hi) > 2 * t)
            e[rows[hit], cols[hit]] = True
    e[0, :] = e[-1, :] = False
    e[:, 0] = e[:, -1] = False
    return e


def log_edges(gray: np.ndarray, *, sigma: float = 2.0, threshold: float | None = None,
              variant: str = "2009") -> tuple[np.ndarray, float]:
    """MATLAB ``[BW, T] = edge(I, 'log', threshold, sigma)``.

    Parameters
    ----------
    gray : ndarray of shape (H, W), uint8, uint16 or float
        One grayscale frame (use `fishtrack.video.reader.rgb_to_gray` for RGB, as the
        2007 script's ``rgb2gray``).
    sigma : float
        Gaussian standard deviation, px (default 2, MATLAB's).
    threshold : float, optional
        ``T`` in units of the [0, 1]-scaled LoG response; default automatic,
        ``0.75 * mean(|b|)``.
    variant : {'2009', 'pre2009'}
        Which ``edge.m`` to follow (module docstring).

    Returns
    -------
    edges : ndarray of shape (H, W), bool
    threshold_used : float
    """
    sigma = _check_sigma(sigma)
    b = log_response(gray, sigma=sigma, variant=variant)
    if threshold is None:
        t = log_threshold(b, variant=variant)
    else:
        t = float(threshold)
        if not (math.isfinite(t) and t >= 0):
            raise UsageError(f"threshold must be a number >= 0 (or automatic), but got {threshold}")
    return log_zero_crossings(b, t), t


def trajectory_map(edge_maps: Iterable[np.ndarray]) -> np.ndarray:
    """The 2007 script's composite map: the sum of the edge maps of all frames.

    The script accumulates ``K = imlincomb(1, double(BW1), 1, double(imPre))`` frame by
    frame and shows ``imshow(K)`` (which saturates every pixel with K >= 1 to white).

    Parameters
    ----------
    edge_maps : iterable of ndarray of shape (H, W), bool or float
        Consumed one at a time (memory holds one map plus the sum).

    Returns
    -------
    ndarray of shape (H, W), float64
        How many frames marked each pixel as an edge.
    """
    total = None
    for k, edges in enumerate(edge_maps):
        edges = np.asarray(edges)
        if total is None:
            total = np.zeros(edges.shape, dtype=np.float64)
        elif edges.shape != total.shape:
            raise ValueError(
                f"Expected every edge map to have shape {total.shape}, but map {k} has shape {edges.shape}"
            )
        total += edges
    if total is None:
        raise ValueError("Expected at least one edge map, but got none")
    return total
