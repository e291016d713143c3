"""Background model, fish mask and midline: the pure image half of automatic tracking.

Arrays in, arrays out; nothing here opens files, prints or draws.

Coordinates: x to the right, y down, (0, 0) at the centre of the top-left pixel; all
points are ``(x, y)`` in pixels of the full frame.

Method
------
*Background.* The per-pixel median of frames sampled across the clip, with the
per-pixel temporal spread (MAD) so that moving light (ripples, caustics) counts less.
When the fish rests or swims in place (a flume), the median contains the fish; this is
detected (a large, elongated static object in the median that the moving foreground
does not explain) and that region is filled in from its surroundings (`cv2.inpaint`),
a background that needs no motion. Where no background can be learned (fewer than 3
samples, or a fish covering the same place in half of a few), each frame is compared
with its own water estimate instead (`choose_background`, `frame_background`).

*Camera shift.* Phase correlation of gradient images (the moving fish masked out)
aligns the samples before the median and registers every frame to the background.

*Foreground.* The distance of each pixel from the background: signed along the
detected polarity for grey video (dark-on-light or light-on-dark), the colour distance
(all three channels, so a red robot on blue water of equal luminance still stands out)
for colour video; divided by the local temporal spread where that exceeds the camera
noise. A hysteresis threshold keeps faint, semi-transparent fins connected to the body.

*Midline.* From the outline: the two ends are the strongest convex-curvature peaks
about half a perimeter apart; the two sides between them, resampled by arc length,
give a first midline, which is then refined with chords perpendicular to it, each
centred on the half-contrast crossings of the grey-level profile (sub-pixel). The tips
are the half-plateau crossings of the profile along the midline's end directions, so a
semi-transparent caudal fin is kept. ``mid`` is the midline point of the widest chord.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from fishtrack.points import _kernels as K

__all__ = [
    "Background", "estimate_background", "difference_image", "Blob", "find_blobs", "blob_contrast",
    "Midline", "measure_midline", "choose_background", "per_frame_background", "frame_background",
    "water_estimate",
]


# == background ===========================================================================
@dataclass(frozen=True)
class Background:
    """A background model.

    Attributes
    ----------
    image : ndarray of shape (H, W, C), float32
        Background intensity, C = 3 for colour video, 1 for grey.
    spread : ndarray of shape (H, W), float32
        Temporal spread of the background (robust sigma, intensity levels), floored at
        the camera noise.
    noise : float
        Typical camera noise (intensity levels): the median of `spread`.
    polarity : int
        -1 for a fish darker than the background, +1 for brighter (grey differencing is
        signed along it); 0 when differencing in colour (unsigned distance).
    method : str
        'median' or 'median+inpaint' (the fish stayed in place; its region filled in).
    is_color : bool
    """

    image: np.ndarray
    spread: np.ndarray
    noise: float
    polarity: int
    method: str
    is_color: bool
    weight: np.ndarray | None = None  # noise / max(spread, noise): 1 on a still background
    luma_weight: float = 1.0  # colour video: weight of brightness vs chromatic difference
    registration: dict | None = None  # camera-shift registration state (None: camera still)
    water_window_px: float = 0.0  # method 'per-frame': the window of each frame's water estimate
    reason: str = ""  # why this model was chosen (`choose_background`)

    def to_dict(self) -> dict:
        """The model's scalar description (method, polarity, noise, registration), for diagnostics."""
        return {"method": self.method, "polarity": {-1: "dark-on-light", 1: "light-on-dark", 0: "colour"}[self.polarity]
                if self.polarity in (-1, 0, 1) else str(self.polarity),
                "noise_levels": float(self.noise), "is_color": bool(self.is_color),
                "luma_weight": float(self.luma_weight),
                "registered": self.registration is not None,
                "max_camera_shift_px": float(self.registration["max_shift_px"]) if self.registration else 0.0,
                "background_reason": self.reason}


def looks_colour(frames) -> bool:
    """Whether RGB frames of shape (K, H, W, 3) show colour: their channels differ
    systematically, not just where noise or JPEG chroma artefacts make single pixels
    differ. Grey video stored as RGB is tracked on one channel."""
    sub = np.asarray(frames)[:, ::4, ::4].astype(np.int16)
    chroma = 0.5 * (np.abs(sub[..., 0] - sub[..., 1]) + np.abs(sub[..., 1] - sub[..., 2]))
    return bool(chroma.mean() > 3.0 or np.percentile(chroma, 95) > 12.0)


def _as_float_stack(samples) -> tuple[np.ndarray, bool]:
    """(K, H, W, C) float32 and whether the video is in colour."""
    arr = np.asarray(samples)
    if arr.ndim == 3:
        arr = arr[..., None]
    if arr.ndim != 4:
        raise ValueError(f"Expected samples of shape (K, H, W[, C]), but got {arr.shape}")
    is_color = arr.shape[-1] == 3 and looks_colour(arr)
    if arr.shape[-1] == 3 and not is_color:
        arr = arr[..., 1:2]  # grey stored as RGB: one channel is enough
    return arr.astype(np.float32), is_color


def _quantile0(stack: np.ndarray, q: float | None = None, *, position: float | None = None,
               centre: np.ndarray | None = None) -> np.ndarray:
    """``np.quantile(stack, q, axis=0)`` (or the value at sorted `position`; of
    ``|stack - centre|`` when `centre` is given), float32, per pixel of a frame stack."""
    pos = float(q) * (stack.shape[0] - 1) if position is None else float(position)
    return _order_stats(stack, [pos], centre=centre)[0]


def _order_stats(stack: np.ndarray, positions, *, centre: np.ndarray | None = None,
                 against: int = 0) -> list[np.ndarray]:
    """The values at sorted `positions` (0..K-1, fractional: interpolated) per pixel of
    a frame stack, from one sort; of ``|stack - centre|`` when `centre` is given, or with
    ``against`` = +-1 of the deviations from `centre` against that sign,
    ``max((centre - stack) * against, 0)``."""
    k = stack.shape[0]
    flat = np.ascontiguousarray(stack, np.float32).reshape(k, -1)
    c = (np.ascontiguousarray(centre, np.float32).reshape(-1) if centre is not None
         else np.zeros(1, np.float32))
    transform = 0 if centre is None else 2 if against else 1
    out = K.order_statistics(flat, np.asarray(positions, np.float64), c, transform, float(against or 1))
    return [o.reshape(stack.shape[1:]) for o in out]


def _gray(img: np.ndarray) -> np.ndarray:
    if img.shape[-1] == 1:
        return img[..., 0]
    return img @ np.asarray([0.298936, 0.587043, 0.114021], np.float32)


def _grays(stack: np.ndarray) -> np.ndarray:
    """(K, H, W) grey levels of a (K, H, W, C) stack: a view of a grey one (a copy of
    30 frames costs tens of ms, most of it in fresh memory's page faults)."""
    return stack[..., 0] if stack.shape[-1] == 1 else np.stack([_gray(s_) for s_ in stack])


def _static_object(median_gray: np.ndarray, polarity_hint: int | None, min_elong: float = 1.8):
    """The largest elongated object of the median image that does not touch the border.

    Returns (mask uint8 or None, polarity). Used to find a fish that stayed in place.
    """
    g = cv2.GaussianBlur(median_gray, (0, 0), 1.0)
    g8 = np.clip(g, 0, 255).astype(np.uint8)
    thr, _ = cv2.threshold(g8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    dark = (g8 < thr).astype(np.uint8)
    best = (None, 0, 0.0)
    h, w = dark.shape
    for pol, m in ((-1, dark), (1, 1 - dark)):
        if polarity_hint is not None and polarity_hint != pol:
            continue
        if m.mean() > 0.5:  # the object is the minority class
            continue
        n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        for i in range(1, n):
            x, y, bw, bh, area = stats[i]
            if area < 50 or x <= 0 or y <= 0 or x + bw >= w or y + bh >= h:
                continue
            ys, xs = np.nonzero(lab[y:y + bh, x:x + bw] == i)
            cov = np.cov(np.vstack([xs, ys]).astype(float))
            ev = np.linalg.eigvalsh(cov)
            elong = np.sqrt(ev[1] / max(ev[0], 1e-6))
            if elong < min_elong:
                continue
            if area > best[2]:
                best = ((lab == i).astype(np.uint8), pol, float(area))
    return best[0], best[1]


def _median_of_free(stack: np.ndarray, free: np.ndarray, med: np.ndarray, noise: float) -> tuple[np.ndarray, bool]:
    """`med` (H, W, C) with the per-pixel median of the samples marked `free` (K, H, W:
    those showing the background) wherever some, not all, samples show the fish and the
    two medians differ by more than 3x the noise; and whether any pixel changed.

    Where a fish covered a pixel in about half the samples, the median is a blend of fish
    and background; along the thin curve where that happens the ghost masks are opened
    away. A robot circling over the same water left such curves along its path: the
    blend streaked the spread there and down-weighted the fish itself (colour_robot.avi:
    its snout 12 px off).
    """
    k = stack.shape[0]
    cnt = free.sum(axis=0)
    ys, xs = np.nonzero((cnt < k) & (cnt > 0))
    if not ys.size:
        return med, False
    vals = np.where(free[:, ys, xs, None], stack[:, ys, xs], np.inf)  # (K, n, C), the fish's last
    vals.sort(axis=0)
    c = cnt[ys, xs][None, :, None]
    lower = np.take_along_axis(vals, (c - 1) // 2, axis=0)[0]
    upper = np.take_along_axis(vals, c // 2, axis=0)[0]
    free_med = (0.5 * (lower + upper)).astype(np.float32)  # np.median's, per channel
    off = np.sqrt(((free_med - med[ys, xs]) ** 2).sum(axis=-1) / med.shape[-1]) > 3.0 * noise
    if not off.any():
        return med, False
    med = med.copy()
    med[ys[off], xs[off]] = free_med[off]
    return med, True


def _colour_ghost_removal(stack: np.ndarray, med: np.ndarray, noise: float):
    """Remove a fish that the per-pixel median of colour samples contains.

    A fish that rests, or starts from rest, covers the same pixels in most samples, so
    the median there is the fish. The grey-video rule (take the second brightest sample
    for a dark fish) generalises to colour along the fish's own colour direction: the
    fish colour is learned from the sample pixels that differ strongly from the median
    and lie farther from the typical background colour than the median does; each
    pixel's "fishness" is the projection of its colour on (fish - background colour);
    where the median is much fishier than the second least fishy sample, that sample is
    the background.

    Parameters
    ----------
    stack : ndarray of shape (K, H, W, 3), float32
    med : ndarray of shape (H, W, 3), float32
        Per-pixel median of `stack`.
    noise : float
        Camera noise, levels.

    Returns
    -------
    (background (H, W, 3) float32, fish_free (K, H, W) bool or None, ghost_found bool)
        `fish_free` marks the samples that show the background (not the fish) at each
        pixel; None when no fish colour could be learned.
    """
    w_col = np.median(med.reshape(-1, 3), axis=0)
    dev = np.sqrt(((stack - med[None]) ** 2).sum(axis=-1) / 3.0)
    strong = dev > max(8.0 * noise, 15.0)
    if strong.sum() < 50:
        return med, None, False
    d_s = np.sqrt(((stack - w_col) ** 2).sum(axis=-1))
    d_m = np.sqrt(((med - w_col) ** 2).sum(axis=-1))
    fishy = strong & (d_s > d_m[None])
    if fishy.sum() < 50:
        return med, None, False
    c_fish = np.median(stack[fishy], axis=0)
    f_vec = c_fish - w_col
    f_norm = float(np.hypot.reduce(f_vec))
    if f_norm < max(8.0 * noise, 15.0):
        return med, None, False
    f_dir = (f_vec / f_norm).astype(np.float32)
    fish_s = stack @ f_dir  # (K, H, W)
    order = np.argpartition(fish_s, 1, axis=0)[1]  # the second least fishy sample
    q = np.take_along_axis(stack, order[None, ..., None], axis=0)[0]
    thr = max(0.3 * f_norm, 6.0 * noise)
    gap = (med - q) @ f_dir
    ghost = (gap > thr).astype(np.uint8)
    found = False
    if ghost.any():
        ghost = cv2.morphologyEx(ghost, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        ghost = cv2.dilate(ghost, np.ones((5, 5), np.uint8))
        if ghost.any():
            found = True
            med = np.where(ghost[..., None] > 0, q, med).astype(np.float32)
    fish_free = (fish_s - (med @ f_dir)[None]) < thr
    med, blended = _median_of_free(stack, fish_free, med, noise)
    return med, fish_free, found or blended


def _appearance_polarity(grays: np.ndarray, noise: float) -> tuple[int, float]:
    """-1 when compact objects darker than their surroundings dominate, +1 when brighter.

    Each sample is compared with a heavily smoothed copy of itself; the strongly deviating
    pixels of either sign are summed. Returns (polarity, strength in [0, 1]).
    """
    neg = pos = 0.0
    for g in grays[:: max(1, len(grays) // 8)]:
        small = cv2.resize(g, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA) if min(g.shape) >= 64 else g
        sigma = max(2.0, min(small.shape) / 12.0)
        dev = small - cv2.GaussianBlur(small, (0, 0), sigma)
        thr = max(6.0 * noise, 10.0)
        neg += float(-dev[dev < -thr].sum())
        pos += float(dev[dev > thr].sum())
    total = neg + pos
    if total <= 0:
        return -1, 0.0
    return (-1 if neg >= pos else 1), abs(neg - pos) / total


def _reg_image(gray: np.ndarray, scale: float) -> np.ndarray:
    """Gradient magnitude of a downsampled grey frame: what phase correlation aligns.

    Gradients keep the static texture (debris, tank edges, vignetting contour) and
    ignore smooth illumination; the moving fish is a small part of the frame.
    """
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale != 1 else gray
    small = cv2.GaussianBlur(small.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3)
    return cv2.magnitude(gx, gy)


def estimate_shift(reference: np.ndarray, image: np.ndarray, window: np.ndarray, scale: float):
    """Translation (dx, dy) in full-frame px of `image` relative to `reference`, and the
    phase-correlation peak strength (0-1)."""
    (dx, dy), response = cv2.phaseCorrelate(reference, image, window)
    return np.array([dx, dy]) / scale, float(response)


def shift_image(img: np.ndarray, shift) -> np.ndarray:
    """`img` translated by `shift` (dx, dy) px, bilinear, edges replicated."""
    m = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
    h, w = img.shape[:2]
    out = cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(img.shape)


def _register_to_first_sample(stack: np.ndarray, is_color: bool, positions):
    """(aligned stack, order statistics at `positions` or None, registration state or None).

    Camera shift: align every sample to the first by phase correlation of gradient
    images; only when the shifts are real (consistent, strong peaks). The moving fish is
    masked out (it would otherwise be what gets aligned): compact regions that differ
    strongly from the unaligned median; thin misalignment edges are removed from that
    mask by an opening. For grey video the order statistics of the unaligned stack are
    returned (the median among them); None when the samples were aligned (recompute).
    """
    sorted_at = None
    g_all = _grays(stack)
    if is_color:
        g_med = _quantile0(g_all, 0.5)
    else:  # grey: the median of the stack itself, taken with the other order statistics
        sorted_at = dict(zip(positions, _order_stats(stack, positions)))
        g_med = sorted_at[positions[0]][..., 0]
    g0 = g_all[0]
    scale = min(1.0, 320.0 / max(g0.shape))
    n0 = float(max(1.4826 * np.median(np.abs(g0 - cv2.GaussianBlur(g0, (0, 0), 1.5))), 1.0))

    def masked_reg(g):
        big = (np.abs(g - g_med) > max(8.0 * n0, 12.0)).astype(np.uint8)
        big = cv2.morphologyEx(big, cv2.MORPH_OPEN, np.ones((7, 7), np.uint8))
        big = cv2.dilate(big, np.ones((9, 9), np.uint8))
        r = _reg_image(g, scale)
        small = cv2.resize(big, (r.shape[1], r.shape[0]), interpolation=cv2.INTER_NEAREST)
        r[small > 0] = 0.0
        return r

    ref = masked_reg(g0)
    # a floor without texture cannot be registered: then the shifts are not estimated
    texture = float(np.mean(ref > 4.0 * n0))
    shifts, resp = [], []
    if texture > 0.02:
        win = cv2.createHanningWindow(ref.shape[::-1], cv2.CV_32F)
        for g in g_all:
            sh, r = estimate_shift(ref, masked_reg(g), win, scale)
            shifts.append(sh)
            resp.append(r)
    shifts = np.array(shifts).reshape(-1, 2)
    strong = np.array(resp) > 0.3
    if (texture > 0.02 and strong.mean() > 0.8 and np.abs(shifts[strong]).max() > 0.5
            and np.abs(shifts).max() < 0.05 * max(g0.shape)):
        stack = np.stack([shift_image(smp, -sh) for smp, sh in zip(stack, shifts)])
        reg = {"reference": ref, "window": win, "scale": scale, "max_shift_px": float(np.abs(shifts).max())}
        return stack, None, reg
    return stack, sorted_at, None


def _camera_noise_levels(gray: np.ndarray) -> float:
    """Camera noise (intensity levels): the robust sigma of the high-pass of one grey frame."""
    resid = gray - cv2.GaussianBlur(gray, (0, 0), 1.5)
    return float(max(1.4826 * np.median(np.abs(resid - np.median(resid))), 0.75))


def _uncovered_sample_fill(med: np.ndarray, sorted_at: dict, k: int, polarity: int, noise: float):
    """(median, whether changed): where the fish covers a pixel in some samples, the
    background from the samples where it is uncovered.

    The fish only ever darkens a dark-on-light scene: the second brightest (dark fish) /
    second darkest (bright fish) sample is robust to one noisy sample, and clean wherever
    the fish uncovered the pixel at least twice.
    """
    kth = k - 2 if polarity < 0 else 1
    q = sorted_at[float(kth)]
    gap = (_gray(q) - _gray(med)) * (-polarity)
    ghost = (gap > max(6.0 * noise, 8.0)).astype(np.uint8)
    if ghost.any():
        ghost = cv2.morphologyEx(ghost, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        ghost = cv2.dilate(ghost, np.ones((5, 5), np.uint8))
        if ghost.any():
            return np.where(ghost[..., None] > 0, q, med).astype(np.float32), True
    return med, False


def _moving_fish_contact(obj: np.ndarray, grays: np.ndarray, med_gray: np.ndarray, polarity: int,
                         noise: float):
    """(strong, touching): the sample pixels far from the background along the polarity,
    and the fraction of the ring around the static object `obj` that they ever cover."""
    strong = ((grays - med_gray[None]) * float(polarity)) > max(6.0 * noise, 10.0)
    ring = cv2.dilate(obj, np.ones((7, 7), np.uint8)) - obj
    touching = float((ring.astype(bool) & strong.any(axis=0)).sum()) / max(float(ring.sum()), 1.0)
    return strong, touching


def _fainter_than_fish(obj: np.ndarray, grays: np.ndarray, med_gray: np.ndarray, polarity: int,
                       noise: float) -> bool:
    """Whether the static object `obj` is less than half as contrasted against its
    surroundings as the moving fish is against the background (so it is no fish)."""
    # a fish in the background looks like the fish: as dark (bright) against its
    # surroundings as the moving parts are against the background; texture does not
    ring_px = (cv2.dilate(obj, np.ones((9, 9), np.uint8)) - obj).astype(bool)
    obj_contrast = (abs(float(np.median(med_gray[obj > 0])) - float(np.median(med_gray[ring_px])))
                    if ring_px.any() else 0.0)
    dev = (grays - med_gray[None]) * float(polarity)
    strong_dev = dev[dev > max(6.0 * noise, 10.0)]
    fish_contrast = float(np.percentile(strong_dev, 90)) if strong_dev.size > 20 else 0.0
    return fish_contrast > 0 and obj_contrast < 0.5 * fish_contrast


def _resting_fish_mask(med: np.ndarray, grays: np.ndarray, polarity: int, noise: float) -> np.ndarray | None:
    """The mask (uint8) of a fish that stayed in place and so is part of the median, or None."""
    med_gray = _gray(med)
    obj, _ = _static_object(med_gray, polarity)
    if obj is not None:
        strong, touching = _moving_fish_contact(obj, grays, med_gray, polarity, noise)
        moving_area = float(np.median(strong.sum(axis=(1, 2))))
    else:
        # a compact static object that the moving fish keeps touching: the part of
        # a fish turning in place that it never uncovers
        obj, _ = _static_object(med_gray, polarity, min_elong=1.0)
        if obj is None:
            return None
        _, touching = _moving_fish_contact(obj, grays, med_gray, polarity, noise)
        moving_area = np.inf if touching <= 0.5 else 0.0
    if _fainter_than_fish(obj, grays, med_gray, polarity, noise):
        return None
    if moving_area < 0.5 * float(obj.sum()) or touching > 0.25:
        return obj
    return None


def _inpaint_resting_fish(med: np.ndarray, obj: np.ndarray):
    """(median, region): the resting fish's region, grown, filled in from around it (`cv2.inpaint`)."""
    dist = cv2.distanceTransform(obj, cv2.DIST_L2, 3)
    half_width = float(dist.max())
    grow = int(round(3 + 0.6 * half_width))
    region = cv2.dilate(obj, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
    med8 = np.clip(np.round(med), 0, 255).astype(np.uint8)
    filled = cv2.inpaint(med8 if med8.shape[-1] == 3 else med8[..., 0], region, 5, cv2.INPAINT_TELEA)
    filled = filled.astype(np.float32).reshape(med.shape)
    return np.where(region[..., None] > 0, filled, med), region


def _grey_spread_levels(grays: np.ndarray, med: np.ndarray, polarity: int) -> np.ndarray:
    """Per-pixel spread (robust sigma, levels) of a grey background, from the deviations
    away from the fish's polarity only.

    So the fish passing by does not count as a fluctuating background (ripples and
    flicker deviate both ways); of ``-min((grays - med) * polarity, 0)``, in one pass over
    the samples.
    """
    k = grays.shape[0]
    (dev_q75,) = _order_stats(grays, [0.75 * (k - 1)], centre=_gray(med), against=int(polarity))
    return (dev_q75 / 0.674).astype(np.float32)


def _colour_spread_levels(stack: np.ndarray, med: np.ndarray, fish_free: np.ndarray | None, noise: float):
    """(spread (levels), noise (levels), luma_weight) of a colour background: how much of
    its own fluctuation is brightness (moving light) sets the weight of brightness."""
    bb = (med * med).sum(axis=-1) + 1.0
    alpha = (stack * med[None]).sum(axis=-1) / bb[None]
    chroma = stack - alpha[..., None] * med[None]
    c_dev = np.sqrt((chroma * chroma).sum(axis=-1))
    l_dev = np.abs(alpha - 1.0) * np.sqrt(bb)[None]
    if fish_free is not None:
        # the fish passing over a pixel is not a fluctuation of the background
        sc = float(np.median(c_dev[fish_free])) + 0.5
        sl = float(np.median(l_dev[fish_free])) + 0.5
    else:
        sc = float(np.median(c_dev)) + 0.5
        sl = float(np.median(l_dev)) + 0.5
    luma_weight = float(np.clip(sc / sl, 0.2, 1.0))
    d_all = np.sqrt((c_dev ** 2 + luma_weight ** 2 * l_dev ** 2) / 3.0)
    if fish_free is not None:
        # per-pixel (lower) median over the fish-free samples only: fish samples are
        # sorted to the end as +inf (np.nanmedian is ~10x slower)
        d_sorted = np.sort(np.where(fish_free, d_all, np.inf), axis=0)
        cnt = fish_free.sum(axis=0)
        mad_c = np.take_along_axis(d_sorted, np.maximum(cnt - 1, 0)[None] // 2, axis=0)[0]
        mad = (np.where(cnt > 0, mad_c, 0.0) * 1.4826 / 1.18).astype(np.float32)
    else:
        mad = (_quantile0(d_all, 0.5) * 1.4826 / 1.18).astype(np.float32)
    noise = float(max(noise * min(1.0, luma_weight * 1.5), np.median(mad), 0.75))
    return mad, noise, luma_weight


def estimate_background(samples, *, inpaint_static=True, register=True) -> Background:
    """Background model from frames sampled across a clip.

    Parameters
    ----------
    samples : array_like of shape (K, H, W, 3) or (K, H, W), uint8
        Frames sampled across the clip (K >= 1; 15-50 is plenty).
    inpaint_static : bool
        Detect a fish that stays in place (it is then part of the median) and fill its
        region in from the surroundings.
    register : bool
        Detect a camera shift between the samples (phase correlation of gradient
        images, fish masked out); when found, align the samples and keep what
        `frame_shift` needs to register every frame.

    Returns
    -------
    Background
    """
    stack, is_color = _as_float_stack(samples)
    k = stack.shape[0]
    reg = None
    # the order statistics of the samples wanted below, from one sort: the median, and the
    # second brightest and second darkest for the ghost step (`sorted_at`, recomputed
    # if the samples are aligned to a camera shift)
    positions = [0.5 * (k - 1), float(max(k - 2, 0)), float(min(1, k - 1))]
    sorted_at = None
    if register and k >= 3:
        stack, sorted_at, reg = _register_to_first_sample(stack, is_color, positions)
    if sorted_at is None:
        sorted_at = dict(zip(positions, _order_stats(stack, positions)))
    med = sorted_at[positions[0]] if k > 1 else stack[0].copy()
    if k >= 3:
        mad = _quantile0(stack, 0.5, centre=med).max(axis=-1) * 1.4826
    else:
        mad = np.zeros(med.shape[:2], np.float32)
    grays = _grays(stack)
    noise = _camera_noise_levels(grays[0])
    if k >= 3:
        noise = float(max(noise, np.median(mad)))
    polarity, pol_strength = _appearance_polarity(grays, noise)
    method = "median"
    if k >= 5 and (not is_color or pol_strength > 0.5):
        med, ghosted = _uncovered_sample_fill(med, sorted_at, k, polarity, noise)
        if ghosted:
            method = "median+percentile"
    fish_free = None  # colour: which samples show the background at each pixel
    if k >= 5 and is_color:
        med, fish_free, ghosted = _colour_ghost_removal(stack, med, noise)
        if ghosted:
            method = "median+percentile"
    region = None  # where a resting fish was filled in
    if inpaint_static:
        obj = _resting_fish_mask(med, grays, polarity, noise)
        if obj is not None:
            # the fish stayed put: it is in the background. Fill its region from around it.
            med, region = _inpaint_resting_fish(med, obj)
            mad = np.where(region > 0, 0.0, mad).astype(np.float32)
            method = method + "+inpaint"
    if k >= 5 and not is_color:
        mad = _grey_spread_levels(grays, med, polarity)
        if region is not None:
            mad = np.where(region > 0, 0.0, mad).astype(np.float32)
    luma_weight = 1.0
    if is_color and k >= 5:
        mad, noise, luma_weight = _colour_spread_levels(stack, med, fish_free, noise)
    # smooth the spread map (30 samples give a noisy per-pixel estimate) and only
    # down-weight clearly fluctuating background (ripples, caustics, flicker)
    mad = cv2.GaussianBlur(cv2.medianBlur(np.ascontiguousarray(mad, np.float32), 5), (0, 0), 2.0)
    spread = np.maximum(mad, noise).astype(np.float32)
    weight = np.minimum(1.0, 2.5 * noise / spread).astype(np.float32)
    return Background(image=med.astype(np.float32), spread=spread, noise=noise,
                      polarity=0 if is_color else polarity, method=method, is_color=is_color,
                      weight=weight, luma_weight=luma_weight, registration=reg)


# == a background per frame (no background can be learned from the samples) ================
#: fewer samples than this are judged for whether they can give a background at all
#: (more: the median, with a resting fish filled in, as ever)
FEW_SAMPLES = 20
#: the window of the per-frame water estimate: this many fish widths (a median: the fish
#: a minority of every window; a grey closing or opening: wider than the fish), within
#: these fractions of the frame's smaller side
_WATER_WINDOW_WIDTHS = {"median": 5.0, "morphological": 2.5}
_WATER_WINDOW_FRACTIONS = (0.06, 1.0)
_WATER_SMALL_KERNEL = 15  # px of the median at the reduced resolution


def water_estimate(frame: np.ndarray, window_px: float, polarity: int = 0) -> np.ndarray:
    """The water under and around the fish in one frame, without any other frame.

    Grey footage of known `polarity` (-1: a fish darker than the water, +1 brighter): a
    morphological closing (opening) with a disc of `window_px`, wider than the fish, which
    removes it whatever part of the window it fills and keeps the water's larger
    structure. Otherwise (colour, or no polarity): the per-pixel median over a
    `window_px` square (more than twice the fish's width, so the fish is the minority
    of every window), in colour where the frame is colour. Computed at a resolution
    where the window is `_WATER_SMALL_KERNEL` px, smoothed there, and brought back up
    bilinearly. Returns (H, W, C) float32.
    """
    h, w = frame.shape[:2]
    f8 = np.ascontiguousarray(frame if frame.dtype == np.uint8 else np.clip(frame, 0, 255).astype(np.uint8))
    scale = min(1.0, _WATER_SMALL_KERNEL / max(float(window_px), 1.0))
    small = cv2.resize(f8, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    kernel = max(3, min(_WATER_SMALL_KERNEL, (min(small.shape[:2]) // 2) * 2 - 1))
    if polarity and (small.ndim == 2 or small.shape[-1] == 1):
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel, kernel))
        op = cv2.MORPH_CLOSE if polarity < 0 else cv2.MORPH_OPEN
        water = cv2.GaussianBlur(cv2.morphologyEx(small, op, disc, borderType=cv2.BORDER_REPLICATE)
                                 .astype(np.float32), (0, 0), 1.0)
    elif min(small.shape[:2]) > kernel:
        water = cv2.medianBlur(small, kernel).astype(np.float32)
    else:
        water = small.astype(np.float32)
    water = _refine_water(small.astype(np.float32).reshape(water.shape), water, kernel)
    up = cv2.resize(water, (w, h), interpolation=cv2.INTER_LINEAR)
    return up.reshape(h, w, -1)


def _refine_water(small: np.ndarray, coarse: np.ndarray, kernel: int) -> np.ndarray:
    """The water where it is in view, smoothly filled in where it is not: the frame's own
    (reduced) pixels, less those far from the coarse estimate (the fish), averaged with a
    Gaussian of a quarter of the window (normalized convolution). Follows what the
    coarse estimate cannot: the water darkening towards an edge, a band narrower than
    the window."""
    resid = np.abs(small - coarse)
    resid = resid.max(axis=-1) if resid.ndim == 3 else resid
    strong = max(8.0, 0.3 * float(np.percentile(resid, 99.9)))
    keep = cv2.erode((resid <= strong).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(np.float32)
    sigma = max(1.0, kernel / 4.0)
    weight = cv2.GaussianBlur(keep, (0, 0), sigma)
    wk = keep[..., None] if small.ndim == 3 else keep
    num = cv2.GaussianBlur(small * wk, (0, 0), sigma).reshape(small.shape)
    wb = weight[..., None] if small.ndim == 3 else weight
    return np.where(wb > 0.05, num / np.maximum(wb, 1e-6), coarse).astype(np.float32)


def _spatial_spread(resid: np.ndarray, window_px: float) -> np.ndarray:
    """Robust sigma (levels) of the residual `resid` (H, W) >= 0 around each pixel: the
    median over a `window_px` square (the fish is the minority there), x 1.4826."""
    h, w = resid.shape
    scale = min(1.0, _WATER_SMALL_KERNEL / max(float(window_px), 1.0))
    small = cv2.resize(np.clip(resid, 0, 255).astype(np.uint8), (max(1, round(w * scale)), max(1, round(h * scale))),
                       interpolation=cv2.INTER_AREA)
    kernel = max(3, min(_WATER_SMALL_KERNEL, (min(small.shape[:2]) // 2) * 2 - 1))
    med = cv2.medianBlur(small, kernel) if min(small.shape[:2]) > kernel else small
    return cv2.resize(med, (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32) * 1.4826


def frame_background(frame: np.ndarray, template: Background) -> Background:
    """`template` (a per-frame background, `per_frame_background`) with its image and
    spread those of `frame`'s own water (`water_estimate`)."""
    window = float(template.water_window_px)
    f = frame[..., None] if frame.ndim == 2 else frame
    if not template.is_color and f.shape[-1] == 3:
        f = f[..., 1:2]
    water = water_estimate(f, window, template.polarity)
    if template.is_color:
        resid = np.sqrt(((f.astype(np.float32) - water) ** 2).sum(axis=-1) / 3.0)
    else:
        resid = np.abs(f[..., 0].astype(np.float32) - water[..., 0])
    # the fish (and anything as strong) is no fluctuation of the water: left out, or a
    # fish filling much of the windows around it would lower its own weight
    strong = max(6.0 * template.noise, 0.25 * float(np.percentile(resid, 99.9)))
    spread = np.maximum(_spatial_spread(np.where(resid > strong, 0.0, resid), window), template.noise)
    weight = np.minimum(1.0, 2.5 * template.noise / spread).astype(np.float32)
    return dataclasses.replace(template, image=water, spread=spread, weight=weight)


def _largest_object(frame: np.ndarray, is_color: bool, window_px: float):
    """(mask (H, W) uint8 of the most massive compact object against `frame`'s own
    water, or None; its widest width estimate px)."""
    f = frame[..., None] if frame.ndim == 2 else frame
    f = f if is_color or f.shape[-1] == 1 else f[..., 1:2]
    water = water_estimate(f, window_px)
    d = np.sqrt(((f.astype(np.float32) - water) ** 2).sum(axis=-1) / f.shape[-1])
    noise = _camera_noise_levels(_gray(f.astype(np.float32)))
    high = max(6.0 * noise, 0.4 * float(np.percentile(d, 99.9)))
    blobs = find_blobs(cv2.GaussianBlur(d, (0, 0), 0.8), high=high, low=0.5 * high, frame_shape=d.shape, max_blobs=4)
    if not blobs:
        return None, 0.0
    b = max(blobs, key=lambda bl: bl.mass)
    mask = np.zeros(d.shape, np.uint8)
    mask[b.y0:b.y0 + b.mask.shape[0], b.x0:b.x0 + b.mask.shape[1]] = b.mask
    return mask, 1.3 * b.area / max(b.length_px, 1.0)  # an ellipse's: 4 / pi x area / length


def _water_window(frames, is_color: bool, how: str = "median") -> float:
    """The per-frame water window, px: `_WATER_WINDOW_WIDTHS` [`how`] fish widths (the
    widest of the most massive object in a few samples against a coarse water estimate),
    within `_WATER_WINDOW_FRACTIONS` of the frame's smaller side."""
    side = float(min(frames[0].shape[:2]))
    lo, hi = (f * side for f in _WATER_WINDOW_FRACTIONS)
    widths = [_largest_object(f, is_color, hi)[1] for f in frames[:: max(1, len(frames) // 3)]]
    widths = [w for w in widths if w > 0]
    return float(np.clip(_WATER_WINDOW_WIDTHS[how] * max(widths), lo, hi)) if widths else hi


def per_frame_background(samples, *, reason: str) -> Background:
    """A background that each frame estimates from itself (`frame_background`): for
    frames from which no background can be learned (a single still, a few frames, a
    fish that overlaps itself in most samples). Its polarity, camera noise and colour
    weighting come from the samples; `reason` is recorded."""
    samples = np.asarray(samples)  # (K, H, W[, C])
    floats, is_color = _as_float_stack(samples)
    grays = _grays(floats)
    noise = _camera_noise_levels(grays[0])
    polarity, _ = _appearance_polarity(grays, noise)
    window = _water_window(list(samples), is_color, "median" if is_color else "morphological")
    template = Background(image=floats[0], spread=np.full(floats.shape[1:3], noise, np.float32), noise=noise,
                          polarity=0 if is_color else polarity, method="per-frame", is_color=is_color,
                          weight=None, luma_weight=0.3 if is_color else 1.0, registration=None,
                          water_window_px=window, reason=reason)
    # the noise: at least the water's typical departure from its estimate (texture and
    # light finer than the window), so that only what fluctuates more is down-weighted
    first = frame_background(samples[0], template)
    return frame_background(samples[0], dataclasses.replace(template, noise=float(np.median(first.spread))))


def _self_overlap(samples, is_color: bool, window_px: float) -> float:
    """The area where the fish covers a pixel in at least half the samples (so their
    median holds it), as a fraction of its typical area; 0 without a fish."""
    masks, areas = [], []
    for f in samples:
        m, _ = _largest_object(f, is_color, window_px)
        if m is not None:
            masks.append(m)
            areas.append(float(m.sum()))
    if not masks:
        return 0.0
    count = np.sum(masks, axis=0)
    return float((2 * count >= len(samples)).sum()) / max(float(np.median(areas)), 1.0)


def choose_background(samples, *, inpaint_static=True, register=True) -> Background:
    """The background model for a clip's samples, decided automatically.

    With `FEW_SAMPLES` or more, `estimate_background` (the median; a fish resting in it
    filled in). With fewer: a per-frame water estimate (`per_frame_background`) when
    there are fewer than 3, or when the fish covers the same place in at least half of
    them (it never moved far enough, and their median would hold it); else the median.
    ``Background.reason`` says why.
    """
    samples = np.asarray(samples)
    k = len(samples)
    if k < 3:
        return per_frame_background(samples, reason=f"{k} frame{'s' if k != 1 else ''}: too few for a background")
    if k < FEW_SAMPLES:
        is_color = samples.ndim == 4 and samples.shape[-1] == 3 and looks_colour(samples)
        side = float(min(samples.shape[1:3]))
        overlap = _self_overlap(samples, is_color, _WATER_WINDOW_FRACTIONS[1] * side)
        if overlap > 0.25:
            return per_frame_background(samples, reason=f"the fish covers the same place in half of the {k} samples "
                                                        f"({overlap:.0%} of its area): it did not move off it")
    bg = estimate_background(samples, inpaint_static=inpaint_static, register=register)
    return dataclasses.replace(bg, reason=f"{k} samples")


def frame_shift(frame: np.ndarray, background: Background, exclude=None) -> np.ndarray | None:
    """The camera's shift (dx, dy) px of `frame` against the background, when registering.

    `exclude` = (x0, y0, x1, y1): where the fish probably is (masked out).
    """
    reg = background.registration
    if reg is None:
        return None
    g = (frame[..., 1] if frame.ndim == 3 else frame).astype(np.float32)
    r = _reg_image(g, reg["scale"])
    if exclude is not None:
        sc = reg["scale"]
        x0, y0, x1, y1 = (int(round(v * sc)) for v in exclude)
        r[max(0, y0):max(0, y1), max(0, x0):max(0, x1)] = 0.0
    sh, resp = estimate_shift(reg["reference"], r, reg["window"], reg["scale"])
    return sh if resp > 0.1 else None


def difference_image(frame: np.ndarray, background: Background, roi=None, shift=None) -> np.ndarray:
    """Foreground strength of each pixel, in intensity levels (>= 0).

    Parameters
    ----------
    frame : ndarray of shape (H, W, 3) or (H, W), uint8
    background : Background
    roi : (x0, y0, x1, y1), optional
        Compute only inside this window (exclusive upper bounds).
    shift : (dx, dy), optional
        Camera shift of this frame against the background (`frame_shift`), px.

    Returns
    -------
    ndarray of shape (y1 - y0, x1 - x0), float32
        Grey video: the signed difference along the fish's polarity (opposite-polarity
        changes such as reflections give 0). Colour: the Euclidean RGB distance / sqrt(3).
        Both scaled down where the background itself fluctuates (ripples, caustics).
    """
    h, w = background.image.shape[:2]
    x0, y0, x1, y1 = roi if roi is not None else (0, 0, w, h)
    # the kernel indexes unchecked
    if frame.shape[:2] != (h, w):
        raise ValueError(f"Expected a frame of {w} x {h} px like the background, but got "
                         f"{frame.shape[1]} x {frame.shape[0]}")
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"Expected a roi (x0, y0, x1, y1) inside the {w} x {h} frame, but got {roi}")
    # the kernels take whole arrays and the window's offsets (views would be strided)
    bg, bx, by = background.image, x0, y0
    if shift is not None and np.abs(shift).max() > 0.05:
        # the background moved with the camera: cut it from where this window came from
        m = np.float32([[1, 0, -x0 + shift[0]], [0, 1, -y0 + shift[1]]])
        bg = cv2.warpAffine(background.image, m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE).reshape((y1 - y0, x1 - x0, -1))
        bx = by = 0
    weight = background.weight if background.weight is not None else np.ones((h, w), np.float32)
    f, fx, fy = frame, x0, y0
    if f.ndim == 3 and f.shape[-1] == 1:
        f = f[..., 0]  # one channel: a grey frame
    if f.dtype != np.uint8 or (f.ndim == 3 and not background.is_color):
        # a window of its own: 8-bit, and for grey differencing its green channel alone
        f = f[y0:y1, x0:x1] if f.dtype == np.uint8 else np.clip(f[y0:y1, x0:x1], 0, 255).astype(np.uint8)
        f = f[..., 1] if f.ndim == 3 and not background.is_color else f
        f, fx, fy, weight = np.ascontiguousarray(f), 0, 0, np.ascontiguousarray(weight[y0:y1, x0:x1])
    if background.is_color:
        # the frame written as alpha * bg + chroma; moving light (caustics, flicker)
        # mostly changes alpha, a differently coloured animal changes chroma. The distance
        # is sqrt(|chroma|^2 + (luma_weight * |alpha - 1| * |bg|)^2) / sqrt(3).
        f = np.ascontiguousarray(np.repeat(f[..., None], 3, -1) if f.ndim == 2 else f)
        return K.difference_colour(f, fx, fy, bg, bx, by, weight, y1 - y0, x1 - x0,
                                   float(background.luma_weight))
    return K.difference_grey(np.ascontiguousarray(f), fx, fy, bg[..., 0], bx, by, weight, y1 - y0, x1 - x0,
                             int(background.polarity or -1))


# == blobs ===============================================================================
@dataclass
class Blob:
    """One connected foreground component (full-frame pixel coordinates)."""

    mask: np.ndarray  # uint8 (h, w) of the bounding box
    x0: int
    y0: int
    area: float
    centroid: np.ndarray  # (2,) x, y
    elongation: float  # sqrt of the ratio of the principal second moments
    length_px: float  # ~ 4 sigma along the major axis
    mass: float  # sum of the difference over the component
    touches_border: bool
    contrast: float  # 60th percentile of the difference inside (the body, not its darkest spots)


def find_blobs(diff: np.ndarray, *, high: float, low: float, min_area: int = 12, offset=(0, 0),
               frame_shape=None, max_blobs: int = 8) -> list[Blob]:
    """Connected components by hysteresis: seeds above `high`, grown above `low`.

    Parameters
    ----------
    diff : ndarray of shape (h, w), float32
        `difference_image` of a frame or a window of it.
    high, low : float
        Thresholds in intensity levels (`low` <= `high`).
    offset : (x0, y0)
        Position of `diff` in the full frame.
    frame_shape : (H, W), optional
        Full frame size, to flag components touching its border.

    Returns
    -------
    list of Blob, largest mass first (at most `max_blobs`)
    """
    # components above `low` (8-connected) with their area, box, centroid, mass, whether
    # they hold a seed above `high` and their principal second moments; of the seeded
    # ones large enough, the candidates by size and mass (the tracker's own ranking,
    # `fishtrack.points._kernels._candidates`): one compiled pass over the window
    H, W = frame_shape if frame_shape is not None else diff.shape
    ox, oy = offset
    lab, stats, labels, elong, touches = K.blob_candidates(
        np.ascontiguousarray(diff, np.float32), float(low), float(high), float(min_area), int(ox), int(oy),
        int(H), int(W), int(max_blobs))
    blobs = []
    for i, e, t in zip(labels.tolist(), elong.tolist(), touches.tolist()):
        area, bx0, by0, bx1, by1, cx, cy, mass, _, ev_major, _ = stats[i].tolist()
        x, y, bw, bh = int(bx0), int(by0), int(bx1 - bx0), int(by1 - by0)
        length = 4.0 * math.sqrt(max(ev_major, 0.0)) if area >= 3 else 1.0
        blobs.append(Blob(mask=(lab[y:y + bh, x:x + bw] == i).astype(np.uint8), x0=ox + x, y0=oy + y,
                          area=area, centroid=np.array([ox + cx, oy + cy]), elongation=e, length_px=length,
                          mass=mass, touches_border=t, contrast=float("nan")))
    return blobs


def blob_contrast(blob: Blob, diff: np.ndarray, offset=(0, 0)) -> float:
    """60th percentile of `diff` over a blob's pixels: the body's level, not its darkest spots."""
    ox, oy = offset
    h, w = blob.mask.shape
    return K.masked_order_statistic(np.asarray(diff, np.float32)[blob.y0 - oy:blob.y0 - oy + h,
                                                                  blob.x0 - ox:blob.x0 - ox + w], blob.mask, 0.6)


# == midline =============================================================================
@dataclass
class Midline:
    """An ordered midline from end A to end B (which end is the head is decided later).

    Attributes
    ----------
    points : ndarray of shape (M, 2)
        Midline points from end A to end B, px (end points included).
    widths : ndarray of shape (M,)
        Chord width at each point (perpendicular to the midline), px; 0 at the ends.
    end_a, end_b : ndarray of shape (2,)
    mid : ndarray of shape (2,)
        Midline point at the widest chord.
    width_px : float
    s_mid : float
        Arc-length fraction (0 at A, 1 at B) of `mid`.
    length_px : float
        Midline arc length.
    shape_evidence : float
        > 0 when A looks like the head (blunter, wider front), < 0 when B does; about
        in [-1, 1].
    """

    points: np.ndarray
    widths: np.ndarray
    end_a: np.ndarray
    end_b: np.ndarray
    mid: np.ndarray
    width_px: float
    s_mid: float
    length_px: float
    shape_evidence: float
    axis_a: np.ndarray | None = None  # end A's tip on the body axis (used when A is the head)
    axis_b: np.ndarray | None = None
    strict_a: np.ndarray | None = None  # end A's tip where the profile falls below 0.2 (not 0.1)
    strict_b: np.ndarray | None = None


def measure_midline(blob_mask: np.ndarray, memb: np.ndarray, *, offset=(0, 0), n_points: int = 41,
                    n_iter: int = 2, chord_memb: np.ndarray | None = None, tip_floor: float = 0.1,
                    ridge_memb: np.ndarray | None = None, ridge_floor: float = 0.1, ridge_contrast: float = 1.0,
                    ridge_window=None, ridge_origin=(0, 0), outline: np.ndarray | None = None) -> Midline | None:
    """Ordered midline, tips, widest point and width of one fish.

    Parameters
    ----------
    blob_mask : ndarray of shape (h, w), uint8
        The fish's pixels, in the same window as `memb`.
    memb : ndarray of shape (h, w), float32
        Foreground membership: the difference divided by the body's contrast (about 1 on
        the body, 0 on the background, in between on semi-transparent fins and at edges).
        Used for the tips.
    chord_memb : ndarray of shape (h, w), float32, optional
        Membership for the cross-body chords (e.g. with holes inside the outline filled);
        default `memb`.
    tip_floor : float
        Membership below which a tip ray has left the fish (raise it above the noise).
    ridge_memb : ndarray, float32, optional
        Unmasked membership in which a faint thin tail beyond the mask is followed
        (`fishtrack.points._kernels.follow_ridge`), with `ridge_floor` as its stopping level:
        ``ridge_memb / ridge_contrast`` clipped to [0, 1.5] (so the difference image
        itself can be given, with the body's contrast), over ``ridge_window`` (x0, y0,
        x1, y1; default all of it), with `memb`'s window at ``ridge_origin`` (x, y) in
        it: a tail can reach beyond the small window of the body.
    offset : (x0, y0)
        Position of the window in the frame; returned points are in frame pixels.
    n_points : int
        Number of midline stations.
    outline : ndarray of shape (N, 1, 2) or (N, 2), optional
        The mask's outer contour (``cv2.findContours``, ``CHAIN_APPROX_NONE``), when the
        caller has it already.

    Returns
    -------
    Midline or None when the outline is too small to measure.
    """
    if outline is None:
        contours, _ = cv2.findContours(blob_mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        outline = max(contours, key=cv2.contourArea)
    cnt = np.asarray(outline, np.float64).reshape(-1, 2)
    if len(cnt) < K.MIN_OUTLINE_POINTS:
        return None
    memb = np.ascontiguousarray(memb, dtype=np.float32)
    cm = memb if chord_memb is None else np.ascontiguousarray(chord_memb, dtype=np.float32)
    rm = memb if ridge_memb is None else np.ascontiguousarray(ridge_memb, dtype=np.float32)
    rwin = (0, 0, rm.shape[1], rm.shape[0]) if ridge_window is None else tuple(int(v) for v in ridge_window)
    if not (len(rwin) == 4 and 0 <= rwin[0] < rwin[2] <= rm.shape[1] and 0 <= rwin[1] < rwin[3] <= rm.shape[0]):
        raise ValueError(f"ridge_window {ridge_window} is not a non-empty (x0, y0, x1, y1) inside ridge_memb of "
                         f"shape {rm.shape}")
    (ok, pts, widths, end_a, end_b, axis_a, axis_b, mid, width_px, s_mid, length,
     evidence, strict) = K.midline(cnt, memb, cm, rm, float(ridge_contrast), rwin,
                                   (int(ridge_origin[0]), int(ridge_origin[1])), ridge_memb is not None,
                                   int(n_points), int(n_iter), float(tip_floor), float(ridge_floor),
                                   np.ascontiguousarray(blob_mask, dtype=np.uint8), float(offset[0]), float(offset[1]))
    if not ok:
        return None
    return Midline(points=pts, widths=widths, end_a=end_a, end_b=end_b, mid=mid,
                   width_px=float(width_px), s_mid=float(s_mid), length_px=float(length),
                   shape_evidence=float(evidence), axis_a=axis_a, axis_b=axis_b,
                   strict_a=strict[0], strict_b=strict[1])
