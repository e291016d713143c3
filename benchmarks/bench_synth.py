"""Rendering speed of `fishtrack.synth.scene` (CPU time of one process), and the image-vs-truth
geometry on noise-free frames. Run by hand: ``nice python benchmarks/bench_synth.py``.

Figures go into the README's synth section; nothing here is asserted.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from scipy import ndimage

from fishtrack.synth import scene as synth


def render_rate(scene, n=60):
    synth.geometry(scene)  # cached set-up, not per frame
    t0 = time.process_time()
    for _ in synth.render(scene, rng=np.random.default_rng(0), frames=range(n)):
        pass
    return n / (time.process_time() - t0)


def darkness(frame, scene):
    bg, fish, _ = synth.colours(scene)
    d = fish - bg
    return (frame.astype(float) - bg) @ d / (d @ d)


def geometry_errors(presets=("straight", "arc", "s-curve", "light-on-dark"), every=9):
    width, centre, snout = [], [], []
    for name in presets:
        scene = synth.PRESETS[name]
        truth = synth.truth(scene)
        for k, frame in synth.render(scene, frames=range(0, scene.n_frames, every)):
            r = truth.iloc[k]
            d = darkness(frame, scene)
            nx, ny = math.sin(r.heading_rad), math.cos(r.heading_rad)
            lam = np.arange(-2 * r.width_px, 2 * r.width_px, 0.01)
            prof = ndimage.map_coordinates(d, [r.mid_y_px + lam * ny, r.mid_x_px + lam * nx], order=1)
            width.append(prof.sum() * 0.01 - r.width_px)
            centre.append((prof * lam).sum() / prof.sum())
            ux, uy = r.head_x_px - r.mid_x_px, r.head_y_px - r.mid_y_px
            n = math.hypot(ux, uy)
            l2 = np.arange(-6, 6, 0.005)
            p2 = ndimage.map_coordinates(d, [r.head_y_px + l2 * uy / n, r.head_x_px + l2 * ux / n], order=1)
            snout.append(l2[np.argmax(p2 < 0.5)])
    return {k: np.array(v) for k, v in (("width", width), ("centre", centre), ("snout", snout))}


def main():
    for name, kw in (("straight", {}), ("straight", dict(width_px=640, height_px=480)), ("nuisance", {}),
                     ("colour-robot", {}), ("straight", dict(motion_blur_samples=4))):
        scene = dataclasses.replace(synth.PRESETS[name], **kw)
        print(f"{name:14s} {scene.width_px}x{scene.height_px} {kw or ''}: {render_rate(scene):6.1f} frames/s")
    errs = geometry_errors()
    for k, v in errs.items():
        print(f"{k:7s} error px: median {np.median(v):+.3f}, max |.| {np.abs(v).max():.3f} (n={v.size})")


if __name__ == "__main__":
    main()
