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
a background that needs no motion.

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

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "Background", "estimate_background", "difference_image", "Blob", "find_blobs", "blob_contrast",
    "Midline", "measure_midline",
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

    def to_dict(self) -> dict:
        return {"method": self.method, "polarity": {-1: "dark-on-light", 1: "light-on-dark", 0: "colour"}[self.polarity]
                if self.polarity in (-1, 0, 1) else str(self.polarity),
                "noise_levels": float(self.noise), "is_color": bool(self.is_color),
                "luma_weight": float(self.luma_weight),
                "registered": self.registration is not None,
                "max_camera_shift_px": float(self.registration["max_shift_px"]) if self.registration else 0.0}


def _as_float_stack(samples) -> tuple[np.ndarray, bool]:
    """(K, H, W, C) float32 and whether the video is in colour."""
    arr = np.asarray(samples)
    if arr.ndim == 3:
        arr = arr[..., None]
    if arr.ndim != 4:
        raise ValueError(f"Expected samples of shape (K, H, W[, C]), but got {arr.shape}")
    if arr.shape[-1] == 3:
        # colour when the channels differ systematically, not where noise or JPEG chroma
        # artefacts make single pixels differ
        sub = arr[:, ::4, ::4].astype(np.int16)
        chroma = 0.5 * (np.abs(sub[..., 0] - sub[..., 1]) + np.abs(sub[..., 1] - sub[..., 2]))
        is_color = bool(chroma.mean() > 3.0 or np.percentile(chroma, 95) > 12.0)
        if not is_color:
            arr = arr[..., 1:2]  # grey stored as RGB: one channel is enough
    else:
        is_color = False
    return arr.astype(np.float32), is_color


def _gray(img: np.ndarray) -> np.ndarray:
    if img.shape[-1] == 1:
        return img[..., 0]
    return img @ np.asarray([0.298936, 0.587043, 0.114021], np.float32)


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
    k = stack.shape[0]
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
    del k
    return med, fish_free, found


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
    if register and k >= 3:
        # camera shift: align every sample to the first by phase correlation of
        # gradient images; only when the shifts are real (consistent, strong peaks)
        # The moving fish is masked out (it would otherwise be what gets aligned):
        # compact regions that differ strongly from the unaligned median; thin
        # misalignment edges are removed from that mask by an opening.
        g_all = np.stack([_gray(smp) for smp in stack])
        g_med = np.median(g_all, axis=0)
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
        win = cv2.createHanningWindow(ref.shape[::-1], cv2.CV_32F)
        shifts, resp = [], []
        for g in g_all:
            sh, r = estimate_shift(ref, masked_reg(g), win, scale)
            shifts.append(sh)
            resp.append(r)
        shifts = np.array(shifts)
        strong = np.array(resp) > 0.3
        texture = float(np.mean(ref > 4.0 * n0))
        if (texture > 0.02 and strong.mean() > 0.8 and np.abs(shifts[strong]).max() > 0.5
                and np.abs(shifts).max() < 0.05 * max(g0.shape)):
            stack = np.stack([shift_image(smp, -sh) for smp, sh in zip(stack, shifts)])
            reg = {"reference": ref, "window": win, "scale": scale,
                   "max_shift_px": float(np.abs(shifts).max())}
    med = np.median(stack, axis=0) if k > 1 else stack[0].copy()
    if k >= 3:
        mad = np.median(np.abs(stack - med[None]), axis=0).max(axis=-1) * 1.4826
    else:
        mad = np.zeros(med.shape[:2], np.float32)
    grays = np.stack([_gray(s_) for s_ in stack])
    # camera noise: robust sigma of the high-pass of one frame
    resid = grays[0] - cv2.GaussianBlur(grays[0], (0, 0), 1.5)
    noise = float(max(1.4826 * np.median(np.abs(resid - np.median(resid))), 0.75))
    if k >= 3:
        noise = float(max(noise, np.median(mad)))
    polarity, pol_strength = _appearance_polarity(grays, noise)
    method = "median"
    if k >= 5 and (not is_color or pol_strength > 0.5):
        # a pixel the fish covers in some samples: take the background from the samples
        # where it is uncovered (the fish only ever darkens a dark-on-light scene).
        # second brightest (dark fish) / second darkest (bright fish) sample: robust to
        # one noisy sample, clean wherever the fish uncovered the pixel at least twice
        kth = k - 2 if polarity < 0 else 1
        q = np.partition(stack, kth, axis=0)[kth]
        gap = (_gray(q) - _gray(med)) * (-polarity)
        ghost = (gap > max(6.0 * noise, 8.0)).astype(np.uint8)
        if ghost.any():
            ghost = cv2.morphologyEx(ghost, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            ghost = cv2.dilate(ghost, np.ones((5, 5), np.uint8))
            if ghost.any():
                med = np.where(ghost[..., None] > 0, q, med).astype(np.float32)
                method = "median+percentile"
    fish_free = None  # colour: which samples show the background at each pixel
    if k >= 5 and is_color:
        med, fish_free, ghosted = _colour_ghost_removal(stack, med, noise)
        if ghosted:
            method = "median+percentile"
    if inpaint_static:
        obj, obj_pol = _static_object(_gray(med), polarity)
        if obj is not None:
            sign = float(polarity)
            strong = ((grays - _gray(med)[None]) * sign) > max(6.0 * noise, 10.0)
            moving_area = float(np.median(strong.sum(axis=(1, 2))))
            ring = cv2.dilate(obj, np.ones((7, 7), np.uint8)) - obj
            touching = float((ring.astype(bool) & strong.any(axis=0)).sum()) / max(float(ring.sum()), 1.0)
        if obj is None:
            # a compact static object that the moving fish keeps touching: the part of
            # a fish turning in place that it never uncovers
            obj, obj_pol = _static_object(_gray(med), polarity, min_elong=1.0)
            if obj is not None:
                sign = float(polarity)
                strong = ((grays - _gray(med)[None]) * sign) > max(6.0 * noise, 10.0)
                ring = cv2.dilate(obj, np.ones((7, 7), np.uint8)) - obj
                touching = float((ring.astype(bool) & strong.any(axis=0)).sum()) / max(float(ring.sum()), 1.0)
                moving_area = np.inf if touching <= 0.5 else 0.0
        if obj is not None:
            # a fish in the background looks like the fish: as dark (bright) against its
            # surroundings as the moving parts are against the background; texture does not
            gm = _gray(med)
            ring_px = (cv2.dilate(obj, np.ones((9, 9), np.uint8)) - obj).astype(bool)
            obj_contrast = abs(float(np.median(gm[obj > 0])) - float(np.median(gm[ring_px]))) if ring_px.any() else 0.0
            dev = (grays - gm[None]) * float(polarity)
            strong_dev = dev[dev > max(6.0 * noise, 10.0)]
            fish_contrast = float(np.percentile(strong_dev, 90)) if strong_dev.size > 20 else 0.0
            if fish_contrast > 0 and obj_contrast < 0.5 * fish_contrast:
                obj = None
        if obj is not None and (moving_area < 0.5 * float(obj.sum()) or touching > 0.25):
            # the fish stayed put: it is in the background. Fill its region from around it.
            dist = cv2.distanceTransform(obj, cv2.DIST_L2, 3)
            half_width = float(dist.max())
            grow = int(round(3 + 0.6 * half_width))
            region = cv2.dilate(obj, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
            med8 = np.clip(np.round(med), 0, 255).astype(np.uint8)
            filled = cv2.inpaint(med8 if med8.shape[-1] == 3 else med8[..., 0], region, 5, cv2.INPAINT_TELEA)
            filled = filled.astype(np.float32).reshape(med.shape)
            med = np.where(region[..., None] > 0, filled, med)
            mad = np.where(region > 0, 0.0, mad).astype(np.float32)
            method = method + "+inpaint"
    if k >= 5 and not is_color:
        # spread of the background itself: from the deviations away from the fish's
        # polarity only, so the fish passing by does not count as a fluctuating
        # background (ripples and flicker deviate both ways)
        dev = np.minimum((grays - _gray(med)[None]) * float(polarity), 0.0)
        mad = (np.percentile(-dev, 75, axis=0) / 0.674).astype(np.float32)
        if method.endswith("inpaint"):
            mad = np.where(region > 0, 0.0, mad).astype(np.float32)
    luma_weight = 1.0
    if is_color and k >= 5:
        # how much of the background's own fluctuation is brightness (moving light)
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
            mad = (np.median(d_all, axis=0) * 1.4826 / 1.18).astype(np.float32)
        noise = float(max(noise * min(1.0, luma_weight * 1.5), np.median(mad), 0.75))
    # smooth the spread map (30 samples give a noisy per-pixel estimate) and only
    # down-weight clearly fluctuating background (ripples, caustics, flicker)
    mad = cv2.GaussianBlur(cv2.medianBlur(np.ascontiguousarray(mad, np.float32), 5), (0, 0), 2.0)
    spread = np.maximum(mad, noise).astype(np.float32)
    weight = np.minimum(1.0, 2.5 * noise / spread).astype(np.float32)
    return Background(image=med.astype(np.float32), spread=spread, noise=noise,
                      polarity=0 if is_color else polarity, method=method, is_color=is_color,
                      weight=weight, luma_weight=luma_weight, registration=reg)


def _colour_distance(f: np.ndarray, bg: np.ndarray, luma_weight: float) -> np.ndarray:
    """Colour difference split into a chromatic and a brightness part, (..., 3) -> (...).

    The frame colour is written as ``alpha * bg + chroma``: moving light (caustics,
    flicker) mostly changes ``alpha``; a differently coloured animal changes ``chroma``.
    Returns ``sqrt(|chroma|^2 + (luma_weight * |alpha - 1| * |bg|)^2) / sqrt(3)``.
    """
    bb = (bg * bg).sum(axis=-1) + 1.0
    alpha = (f * bg).sum(axis=-1) / bb
    chroma = f - alpha[..., None] * bg
    c2 = (chroma * chroma).sum(axis=-1)
    l2 = (alpha - 1.0) ** 2 * bb
    return np.sqrt((c2 + (luma_weight * luma_weight) * l2) / 3.0)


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
    if shift is not None and np.abs(shift).max() > 0.05:
        # the background moved with the camera: cut it from where this window came from
        m = np.float32([[1, 0, -x0 + shift[0]], [0, 1, -y0 + shift[1]]])
        bg = cv2.warpAffine(background.image, m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_REPLICATE).reshape((y1 - y0, x1 - x0, -1))
    else:
        bg = background.image[y0:y1, x0:x1]
    f = frame[y0:y1, x0:x1]
    if f.ndim == 2:
        f = f[..., None]
    if background.is_color:
        diff = _colour_distance(f.astype(np.float32), bg, background.luma_weight).astype(np.float32)
    else:
        g = f[..., 1].astype(np.float32) if f.shape[-1] == 3 else f[..., 0].astype(np.float32)
        diff = (g - bg[..., 0]) * float(background.polarity or -1)
        np.maximum(diff, 0.0, out=diff)
    if background.weight is not None:
        diff *= background.weight[y0:y1, x0:x1]
    return diff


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
    lowm = (diff > low).astype(np.uint8)
    if not lowm.any():
        return []
    n, lab, stats, cents = cv2.connectedComponentsWithStats(lowm, connectivity=8)
    if n <= 1:
        return []
    # which low components contain a seed above `high`
    seeded = np.zeros(n, bool)
    seeded[np.unique(lab[diff > high])] = True
    seeded[0] = False
    idx = [i for i in range(1, n) if seeded[i] and stats[i, cv2.CC_STAT_AREA] >= min_area]
    idx.sort(key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    H, W = frame_shape if frame_shape is not None else diff.shape
    ox, oy = offset
    blobs = []
    for i in idx[: max_blobs * 2]:
        x, y, bw, bh, area = (int(v) for v in stats[i])
        sub = lab[y:y + bh, x:x + bw] == i
        dsub = diff[y:y + bh, x:x + bw]
        vals = dsub[sub]
        ys, xs = np.nonzero(sub)
        wts = vals.astype(np.float64)
        mass = float(wts.sum())
        if xs.size >= 3:
            cov = np.cov(np.vstack([xs, ys]).astype(float))
            ev = np.linalg.eigvalsh(cov)
            elong = float(np.sqrt(ev[1] / max(ev[0], 0.25)))
            length = float(4.0 * np.sqrt(max(ev[1], 0.0)))
        else:
            elong, length = 1.0, 1.0
        touches = (ox + x <= 1) or (oy + y <= 1) or (ox + x + bw >= W - 1) or (oy + y + bh >= H - 1)
        blobs.append(Blob(mask=sub.astype(np.uint8), x0=ox + x, y0=oy + y, area=float(area),
                          centroid=np.array([ox + cents[i][0], oy + cents[i][1]]), elongation=elong,
                          length_px=length, mass=mass, touches_border=bool(touches),
                          contrast=float("nan")))
    blobs.sort(key=lambda b: -b.mass)
    blobs = blobs[:max_blobs]
    return blobs


def blob_contrast(blob: Blob, diff: np.ndarray, offset=(0, 0)) -> float:
    """60th percentile of `diff` over a blob's pixels: the body's level, not its darkest spots."""
    ox, oy = offset
    h, w = blob.mask.shape
    vals = diff[blob.y0 - oy:blob.y0 - oy + h, blob.x0 - ox:blob.x0 - ox + w][blob.mask > 0]
    if vals.size == 0:
        return float("nan")
    k = int(0.6 * (vals.size - 1))
    return float(np.partition(vals, k)[k])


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


def _smooth_closed(pts: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0.3:
        return pts
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    n = len(pts)
    if n <= 2 * r + 1:
        return pts
    ext = np.concatenate([pts[-r:], pts, pts[:r]])
    return np.column_stack([np.convolve(ext[:, 0], k, "valid"), np.convolve(ext[:, 1], k, "valid")])


def _smooth_open(pts: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of an open polyline (in stations), end points kept."""
    r = int(np.ceil(3 * sigma))
    if len(pts) <= 2 * r + 2:
        return pts
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    # reflect about the end points so the ends stay put
    head = 2 * pts[0] - pts[r:0:-1]
    tail = 2 * pts[-1] - pts[-2:-r - 2:-1]
    ext = np.vstack([head, pts, tail])
    out = np.column_stack([np.convolve(ext[:, 0], k, "valid"), np.convolve(ext[:, 1], k, "valid")])
    return out


def _resample(poly: np.ndarray, n: int) -> np.ndarray:
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(poly[:1], n, axis=0)
    t = np.linspace(0, s[-1], n)
    return np.column_stack([np.interp(t, s, poly[:, 0]), np.interp(t, s, poly[:, 1])])


def _find_ends(contour: np.ndarray) -> tuple[int, int]:
    """Indices of the two ends on a closed outline: convex curvature peaks ~half a perimeter apart."""
    n = len(contour)
    turn = _turning(contour, max(2, n // 16))
    # pointedness: turning plus reach along the outline's major axis (the ends stick out
    # along the body; fins sticking out sideways, such as pectorals, do not)
    c = contour.mean(axis=0)
    rel = contour - c
    ev, evec = np.linalg.eigh(np.cov(rel.T))
    reach = np.abs(rel @ evec[:, 1])
    reach = reach / max(reach.max(), 1e-9)
    score = turn + 1.5 * reach
    sm = np.convolve(np.concatenate([score[-2:], score, score[:2]]), np.ones(5) / 5, "valid")
    i = int(np.argmax(sm))
    idx = (i + np.arange(int(0.3 * n), int(0.7 * n) + 1)) % n
    j = int(idx[np.argmax(sm[idx])])
    fine = _turning(contour, max(2, n // 40))
    return _notch(i, sm, fine, n), _notch(j, sm, fine, n)


def _turning(contour: np.ndarray, k: int) -> np.ndarray:
    """Turning angle (rad) of a closed outline over +-k points; convex turns positive."""
    fwd = np.roll(contour, -k, axis=0) - contour
    bwd = contour - np.roll(contour, k, axis=0)
    a1 = np.arctan2(bwd[:, 1], bwd[:, 0])
    a2 = np.arctan2(fwd[:, 1], fwd[:, 0])
    turn = np.angle(np.exp(1j * (a2 - a1)))
    area2 = np.sum(contour[:, 0] * np.roll(contour[:, 1], -1) - np.roll(contour[:, 0], -1) * contour[:, 1])
    return -turn if area2 < 0 else turn


def _notch(e: int, sm: np.ndarray, turn: np.ndarray, n: int) -> int:
    """Move an end found on one lobe of a forked fin to the notch between the lobes.

    A second peak of the outline's turning within an eighth of the outline, at least
    0.6 times as sharp, with a dip between them below 0.75 times the lower peak, makes
    the end the bottom of that dip (the middle of the trailing edge).
    """
    w = max(3, n // 8)
    guard = max(2, n // 60)
    # the lobe the end sits on: climb to the local maximum of turning
    while turn[(e + 1) % n] > turn[e]:
        e = (e + 1) % n
    while turn[(e - 1) % n] > turn[e]:
        e = (e - 1) % n
    best, best_val = None, np.inf
    for sign in (-1, 1):
        offs = np.arange(1, w + 1) * sign
        cand = (e + offs) % n
        vals = turn[cand]
        # every other peak in reach (noise makes small bumps; the lobe is the one with
        # a real dip before it)
        for q in range(max(1, guard), len(cand) - 1):
            if vals[q] >= vals[q - 1] and vals[q] > vals[q + 1] and vals[q] >= 0.6 * turn[e]:
                dip_q = int(np.argmin(vals[:q]))
                dip_val = float(vals[dip_q])
                if dip_val < 0.5 * min(turn[e], vals[q]) and dip_val < best_val:
                    best, best_val = int(cand[dip_q]), dip_val
    return e if best is None else best


def _sample(img: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Bilinear samples of `img` at (xs, ys) (same shape), 0 outside."""
    return cv2.remap(img, xs.astype(np.float32), ys.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def _tangents(pts: np.ndarray) -> np.ndarray:
    t = np.gradient(pts, axis=0)
    norm = np.hypot(t[:, 0], t[:, 1])[:, None]
    return t / np.maximum(norm, 1e-9)


def _chords(memb: np.ndarray, pts: np.ndarray, normals: np.ndarray, half_len: float, step: float = 0.5):
    """Centre and width of the body along normals, at the half-plateau crossings.

    For each station the membership is sampled along its normal; the run of samples
    above half the local peak that contains the peak nearest the station (holes up to
    ~2 px bridged) gives the two edges, located to a fraction of a sample by linear
    interpolation. Returns (centre offsets along the normals, widths, valid flags).
    """
    r = np.arange(-half_len, half_len + step / 2, step)
    xs = pts[:, 0:1] + normals[:, 0:1] * r[None]
    ys = pts[:, 1:2] + normals[:, 1:2] * r[None]
    prof = _sample(memb, xs, ys)  # (M, R)
    m, nr = prof.shape
    c0 = nr // 2
    rows = np.arange(m)
    lo_i, hi_i = max(0, c0 - 3), min(nr, c0 + 4)
    peak_idx = lo_i + np.argmax(prof[:, lo_i:hi_i], axis=1)
    w0, w1 = max(0, c0 - 9), min(nr, c0 + 10)
    peak = np.maximum(prof[rows, peak_idx], prof[:, w0:w1].max(axis=1))
    level = 0.5 * peak
    above = (prof >= level[:, None]).astype(np.uint8)
    k_ = max(1, int(round(2.0 / step)))
    above = cv2.morphologyEx(above, cv2.MORPH_CLOSE, np.ones((1, 2 * k_ + 1), np.uint8)).astype(bool)
    # the closing may not reach the array ends; keep the original there
    idx = np.arange(nr)[None]
    left_false = np.where(~above, idx, -1)
    left_false = np.maximum.accumulate(left_false, axis=1)
    right_false = np.where(~above, idx, nr)
    right_false = np.minimum.accumulate(right_false[:, ::-1], axis=1)[:, ::-1]
    a = left_false[rows, peak_idx] + 1
    b = right_false[rows, peak_idx] - 1
    ok = (peak > 0.05) & above[rows, peak_idx] & (a > 0) & (b < nr - 1)
    a_c = np.clip(a, 1, nr - 1)
    b_c = np.clip(b, 0, nr - 2)
    pa, pa1 = prof[rows, a_c], prof[rows, a_c - 1]
    pb, pb1 = prof[rows, b_c], prof[rows, b_c + 1]
    fa = np.clip((level - pa1) / np.maximum(pa - pa1, 1e-9), 0.0, 1.0)
    fb = np.clip((pb - level) / np.maximum(pb - pb1, 1e-9), 0.0, 1.0)
    ra = r[a_c - 1] + fa * step
    rb = r[b_c] + fb * step
    centres = np.where(ok, 0.5 * (ra + rb), 0.0)
    widths = np.where(ok, rb - ra, 0.0)
    return centres, widths, ok


def _tip(memb: np.ndarray, start: np.ndarray, direction: np.ndarray, max_len: float, step: float = 0.25,
         floor: float = 0.1):
    """Sub-pixel tip: the half-plateau crossing along a ray leaving the body.

    The profile is followed while it stays above a tenth of the body contrast (gaps up
    to 2 px bridged, for speckled fins); the tip is where it falls to half the level it
    had in the last 3 px, so a semi-transparent fin's edge is found at its own half
    contrast rather than cut off.
    """
    r = np.arange(0.0, max_len, step)
    xs = (start[0] + direction[0] * r)[None]
    ys = (start[1] + direction[1] * r)[None]
    p = _sample(memb, xs, ys)[0].astype(np.float64)
    p = np.convolve(p, np.ones(5) / 5.0, "same")
    inside = np.flatnonzero(p > floor)
    if inside.size == 0 or inside[0] > int(2.0 / step):
        return start.copy()
    gap = int(round(2.0 / step))
    breaks = np.flatnonzero(np.diff(inside) > gap)
    last = int(inside[breaks[0]] if breaks.size else inside[-1])
    back = max(0, last - int(round(3.0 / step)))
    plateau = float(np.max(p[back:last + 1]))
    level = 0.5 * plateau
    j = last
    while j > 0 and p[j] < level:
        j -= 1
    if j >= len(p) - 1:
        return start + direction * r[-1]
    f = (p[j] - level) / max(p[j] - p[j + 1], 1e-9)
    dist = r[j] + float(np.clip(f, 0, 1)) * step
    return start + direction * dist


def _follow_ridge(memb: np.ndarray, tip: np.ndarray, d: np.ndarray, floor: float, max_len: float) -> np.ndarray:
    """Extend a tip along a faint, thin tail (a larva's fin fold) that the mask missed.

    Steps 1 px at a time along the tail, re-centring on the brightest of nine lateral
    samples (+-2 px, each averaged over 1 px along the tail); stops when even that falls
    below `floor`. The tip then is the half-plateau crossing on the last stretch. Returns
    `tip` unchanged when there is no faint tail beyond it.
    """
    d = d / max(np.hypot(*d), 1e-9)
    offs = np.arange(-2.0, 2.01, 0.5)
    along = np.array([-0.5, 0.0, 0.5])
    p = np.asarray(tip, float).copy()
    moved = 0.0
    for _ in range(int(max_len)):
        q = p + d
        n = np.array([-d[1], d[0]])
        xs = q[0] + offs[:, None] * n[0] + along[None] * d[0]
        ys = q[1] + offs[:, None] * n[1] + along[None] * d[1]
        vals = _sample(memb, xs, ys).mean(axis=1)
        i = int(np.argmax(vals))
        if vals[i] < floor:
            break
        if vals[i] > 0.5:
            # solid fish (the lobes of a forked fin, the body), not a faint tail
            return np.asarray(tip, float)
        new = q + 0.5 * offs[i] * n
        step = new - p
        d = 0.7 * d + 0.3 * step / max(np.hypot(*step), 1e-9)
        d = d / max(np.hypot(*d), 1e-9)
        p = new
        moved += 1.0
    if moved < 2:
        return np.asarray(tip, float)
    return _tip(memb, p - 2.0 * d, d, 6.0, floor=floor)


def _end_tips(memb, pts, reach, contour, length, floor=0.1, ridge_memb=None, ridge_floor=0.1):
    """(trailing-edge tip, axis tip) of the end at ``pts[0]`` (pts ordered from that end).

    The trailing-edge tip follows the last few percent of the midline (a bent caudal fin)
    and lands on the middle of the fin's trailing edge: the outline points ahead of the
    station at 5 % of the length and within 5 % of the length of the farthest one give
    the edge's lateral extent, and the ray runs through its middle (the notch of a forked
    fin, the centre of a truncate one, the point of a pointed one). The axis tip extends
    the body axis from 4-25 % of the length (a blunt snout, whose outline end is
    ill-defined).
    """
    m = len(pts) - 1
    i1 = max(1, int(round(0.05 * m)))
    i2 = i1 + max(1, int(round(0.06 * m)))
    j1 = max(1, int(round(0.12 * m)))
    j2 = max(j1 + 1, int(round(0.30 * m)))
    d = pts[i1] - pts[i2]
    d = d / max(np.hypot(*d), 1e-9)
    n = np.array([-d[1], d[0]])
    rel = contour - pts[i1]
    proj = rel @ d
    lat = rel @ n
    near_end = np.hypot(*(contour - pts[0]).T) < 0.12 * length + 3
    ahead = (proj > 0) & near_end
    start = pts[i1]
    if ahead.sum() >= 3:
        pmax = float(proj[ahead].max())
        edge = ahead & (proj >= pmax - max(0.08 * length, 1.5))
        c = 0.5 * (float(lat[edge].min()) + float(lat[edge].max()))
        start = pts[i1] + c * n
    tip = _tip(memb, start, d, reach + float(np.hypot(*(pts[i1] - pts[0]))), floor=floor)
    if ridge_memb is not None:
        tip = _follow_ridge(ridge_memb, tip, d, ridge_floor, 0.5 * length)
    # body axis near this end: a quadratic in arc length through the stations at
    # 4-25 %, extrapolated to the end (follows a bent body; ignores the end stations,
    # which lean toward wherever the outline's own end happened to be)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s_ = np.concatenate([[0.0], np.cumsum(seg)])
    # Stations at 4-25 %: over 10-40 % the body already bends with the wave, and the
    # fitted axis pulled the tip toward the body's mean axis (straight.avi: a 0.4 px
    # lateral error at the tail-beat frequency, head amplitude -6 %, head-tail phase
    # -11 degrees); a straight line over the front instead misses a body bent along an
    # arc. The stations there are chord centres, accurate to the end of the head.
    def axis_fit(f0, f1):
        q0, q1 = max(1, int(round(f0 * m))), max(3, int(round(f1 * m)))
        if q1 - q0 < 3:
            return None
        coef = np.polyfit(s_[q0:q1 + 1], pts[q0:q1 + 1], 2)  # (3, 2): x and y at once
        p_start = coef[0] * s_[q0] ** 2 + coef[1] * s_[q0] + coef[2]
        e_ = coef[2] - p_start
        return p_start, e_ / max(np.hypot(*e_), 1e-9)

    front, body = axis_fit(0.04, 0.25), axis_fit(0.10, 0.40)
    if front is not None and body is not None and float(front[1] @ body[1]) < np.cos(np.radians(20.0)):
        # the front stations are not a rigid head (a larva's eyes can curl the
        # midline's first stations back on themselves): the longer fit
        front = body
    if front is not None:
        start_h, e = front
    else:
        e = pts[j1] - pts[j2]
        start_h = pts[j1]
    e = e / max(np.hypot(*e), 1e-9)
    # the snout is body, not a faint fin: its ray stops where the membership falls below
    # a fifth of the body's, not a tenth. Moving light touching the snout (caustics on
    # colour_robot seeds 2-3) extended it up to 14 px onto the water; a larva's faint
    # snout ahead of the eyes is still kept (0.3 cut it, 0.25 moved it up to 5.7 px)
    axis = _tip(memb, start_h, e, reach + float(np.hypot(*(start_h - pts[0]))), floor=max(floor, 0.2))
    return tip, axis


def measure_midline(blob_mask: np.ndarray, memb: np.ndarray, *, offset=(0, 0), n_points: int = 41,
                    n_iter: int = 2, chord_memb: np.ndarray | None = None, tip_floor: float = 0.1,
                    ridge_memb: np.ndarray | None = None, ridge_floor: float = 0.1) -> Midline | None:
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
    ridge_memb : ndarray of shape (h, w), float32, optional
        Unmasked membership in which a faint thin tail beyond the mask is followed
        (`_follow_ridge`), with `ridge_floor` as its stopping level.
    offset : (x0, y0)
        Position of the window in the frame; returned points are in frame pixels.
    n_points : int
        Number of midline stations.

    Returns
    -------
    Midline or None when the outline is too small to measure.
    """
    mask = blob_mask.astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    cnt = max(contours, key=cv2.contourArea)[:, 0, :].astype(np.float64)
    if len(cnt) < 12:
        return None
    cnt = _smooth_closed(cnt, max(1.0, len(cnt) / 150.0))
    i, j = _find_ends(cnt)
    n = len(cnt)
    side1 = cnt[np.arange(i, i + ((j - i) % n) + 1) % n]
    side2 = cnt[np.arange(i, i - ((i - j) % n) - 1, -1) % n]
    s1 = _resample(side1, n_points)
    s2 = _resample(side2, n_points)
    pts = 0.5 * (s1 + s2)
    half = 0.5 * np.hypot(*(s1 - s2).T)
    # a fin on one side lengthens that side: arc-length pairing then zigzags. Smooth
    # the first midline strongly (ends fixed); the chords re-centre it afterwards.
    pts = _smooth_open(pts, 2.0)
    max_half = float(max(half.max(), 2.0))
    widths = 2 * half
    memb = np.ascontiguousarray(memb, dtype=np.float32)
    cm = memb if chord_memb is None else np.ascontiguousarray(chord_memb, dtype=np.float32)
    for _ in range(n_iter):
        inner = pts[1:-1]
        tang = _tangents(_resample(pts, n_points))[1:-1]
        normals = np.column_stack([-tang[:, 1], tang[:, 0]])
        centres, w, valid = _chords(cm, inner, normals, half_len=1.6 * max_half + 3)
        if valid.sum() < max(3, n_points // 4):
            break
        new_inner = inner + normals * centres[:, None]
        new_inner[~valid] = inner[~valid]
        if (~valid).any():
            w = w.copy()
            w[~valid] = np.interp(np.flatnonzero(~valid), np.flatnonzero(valid), w[valid])
        pts = np.vstack([pts[:1], new_inner, pts[-1:]])
        # light smoothing of the midline along its length
        sm = pts.copy()
        sm[1:-1] = 0.25 * pts[:-2] + 0.5 * pts[1:-1] + 0.25 * pts[2:]
        pts = _resample(sm, n_points)
        widths = np.concatenate([[0.0], w, [0.0]])
        max_half = float(max(0.5 * w.max(), 2.0))
    # tips: the local (fin) tip and the body-axis (snout) tip of each end
    reach = 4.0 * max_half + 10.0
    approx_len = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    rm = None if ridge_memb is None else np.ascontiguousarray(ridge_memb, dtype=np.float32)
    # a faint tail is followed only where the body ends thin (a larva's fin fold), never
    # from a broad caudal fin, whose lobes would lead the ridge astray
    w_all = widths[1:-1] if len(widths) > 2 else widths
    thin = max(4.0, 0.3 * float(w_all.max()) if w_all.size else 4.0)
    rm_a = rm if rm is not None and 0 < float(np.min(widths[1:5])) and float(np.max(widths[1:5])) <= thin else None
    rm_b = rm if rm is not None and 0 < float(np.min(widths[-5:-1])) and float(np.max(widths[-5:-1])) <= thin else None
    end_a, axis_a = _end_tips(memb, pts, reach, cnt, approx_len, tip_floor, rm_a, ridge_floor)
    end_b, axis_b = _end_tips(memb, pts[::-1], reach, cnt, approx_len, tip_floor, rm_b, ridge_floor)
    k = max(1, int(round(0.04 * (n_points - 1))))
    pts = np.vstack([end_a, pts[k:-k], end_b])
    pts = _resample(pts, n_points)
    # widths at the new stations
    tang = _tangents(pts)
    normals = np.column_stack([-tang[:, 1], tang[:, 0]])
    centres, w, valid = _chords(cm, pts[1:-1], normals[1:-1], half_len=1.6 * max_half + 3)
    widths = np.concatenate([[0.0], np.where(valid, w, 0.0), [0.0]])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    length = float(seg.sum())
    if length < 3:
        return None
    # widest cross-section (interior only): the vertex of a parabola fitted to the top
    # of the width profile (the profile is flat there; a 3-point peak would jitter)
    s_stations = np.concatenate([[0.0], np.cumsum(seg)]) / length
    lo, hi = max(1, n_points // 12), n_points - max(1, n_points // 12)
    ws = widths[lo:hi]
    ss = s_stations[lo:hi]
    im = int(np.argmax(ws))
    s_mid = float(ss[im])
    top = ws >= 0.9 * ws[im]
    # the contiguous top around the maximum
    a_, b_ = im, im
    while a_ > 0 and top[a_ - 1]:
        a_ -= 1
    while b_ < len(ws) - 1 and top[b_ + 1]:
        b_ += 1
    flat = np.flatnonzero(ws >= 0.95 * ws[im])
    fa, fb = int(flat[0]), int(flat[-1])
    if ss[fb] - ss[fa] > 0.15:
        # a deep body with a long flat top (a sunfish): the widest point is ill-defined
        # along it; take the middle of the flat stretch, as a person would
        s_mid = float(0.5 * (ss[fa] + ss[fb]))
    elif b_ - a_ >= 3:
        # a cubic: the profile is steeper on the head side than on the tail side, and a
        # parabola's vertex would slide toward the flatter side
        coef = np.polyfit(ss[a_:b_ + 1], ws[a_:b_ + 1], 3)
        fine = np.linspace(ss[a_], ss[b_], 64)
        s_mid = float(fine[int(np.argmax(np.polyval(coef, fine)))])
    elif b_ - a_ == 2:
        coef = np.polyfit(ss[a_:b_ + 1], ws[a_:b_ + 1], 2)
        if coef[0] < 0:
            s_mid = float(np.clip(-coef[1] / (2 * coef[0]), ss[a_], ss[b_]))
    mid = np.array([np.interp(s_mid, s_stations, pts[:, 0]), np.interp(s_mid, s_stations, pts[:, 1])])
    # width exactly at mid, from a chord there
    t_mid = np.array([np.interp(s_mid, s_stations, tang[:, 0]), np.interp(s_mid, s_stations, tang[:, 1])])
    t_mid /= max(np.hypot(*t_mid), 1e-9)
    n_mid = np.array([[-t_mid[1], t_mid[0]]])
    c_mid, w_mid, v_mid = _chords(cm, mid[None], n_mid, half_len=1.6 * max_half + 3, step=0.25)
    width_px = float(w_mid[0]) if v_mid[0] else float(np.interp(s_mid, s_stations, widths))
    if v_mid[0]:
        mid = mid + n_mid[0] * c_mid[0]
    # head evidence: the head end is blunt and wide within the first fifth
    wmax = max(float(widths.max()), 1e-6)
    q = n_points // 5
    front = float(np.mean(widths[1:q + 1]))
    back = float(np.mean(widths[-q - 1:-1]))
    evidence = (front - back) / wmax + 0.5 * (0.5 - s_mid)
    off = np.asarray(offset, float)
    return Midline(points=pts + off, widths=widths, end_a=end_a + off, end_b=end_b + off, mid=mid + off,
                   width_px=width_px, s_mid=s_mid, length_px=length, shape_evidence=float(evidence),
                   axis_a=axis_a + off, axis_b=axis_b + off)
