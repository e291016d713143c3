"""Does `quality` mean what it says? Reliability of points.csv's per-frame quality.

Run by hand: ``nice python benchmarks/quality_reliability.py [--work DIR] [--suites NAME ...]
[--dump ROWS.csv]``.

Renders the synthetic suites below once (with `fishtrack.app.pipeline.run_synth`, into
``--work``, reused by later runs), tracks each clip as ``fishtrack track`` does
(`fishtrack.app.pipeline.track_points`, default options) and compares head, mid and tail with
the exact truth. A point is *good* when it is within 3 px of the truth; *bad* when it is
farther, or missing where the truth is in view (at least 3 px inside the frame). A missing
point whose truth is out of view is right and is left out.

Printed per keypoint: the reliability curve (for quality bins 0-0.1 ... 0.9-1, the points
in the bin and the fraction of them within 3 px) and the two headline figures of issue 17:

- of the points with quality >= 0.8, the fraction within 3 px (target >= 95 %);
- of the points with quality < 0.5 (missing ones included), the fraction bad (target > 50 %).

``--fit ROWS.csv`` fits `fishtrack.points.quality.QUALITY_COEFFICIENTS` on a dump (see
`fit_coefficients`) and prints them, tracking nothing.

``--dump`` writes every judged row (clip, frame, keypoint, quality, error, good) and, when
the tracker records them (`fishtrack.points.quality.QUALITY_FEATURES`), the frame's quality
features: the rows `fishtrack.points.quality`'s constants were fitted on.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig, TrackConfig

GOOD_PX = 3.0  # a point within this of the truth is good
EDGE_PX = 3.0  # a truth point at least this far inside the frame is in view
KEYS = ("head", "mid", "tail")
BINS = np.round(np.arange(0.0, 1.01, 0.1), 1)

_ACCURACY = ["straight", "arc", "s-curve", "colour-robot", "light-on-dark", "nuisance", "still", "shift", "trout",
             "leaving"]
#: suite -> [(preset, seed, options)]
SUITES = {
    "accuracy": [(p, s, ()) for p in _ACCURACY for s in range(4)],  # the 40 clips of docs/accuracy.md
    "glare-band": [("glare-band", s, ()) for s in range(4)],
    "probe": [("probe", s, ()) for s in range(4)],
    "edge": [("leaving", s, ("start_x_px=30", "n_frames=80", "ramp_s=0.0")) for s in range(2)]
            + [("leaving", s, ("start_x_px=160", "start_y_px=20", "heading0_deg=-80", "n_frames=80"))
               for s in range(2)],
    "sparse-stills": [("sparse-stills", s, ()) for s in range(2)] + [("short-clip", s, ()) for s in range(2)],
    "noisy": [("s-curve", s, ("noise_std=8", "blur_sigma_px=1.0")) for s in range(2)]
             + [("nuisance", s, ("noise_std=14",)) for s in range(2)]
             + [("colour-robot", s, ("caustics=0.6", "noise_std=6")) for s in range(2)],
    "shadow": [("shadow", s, ()) for s in range(4)],
    # short clips from rest: the background learnt from 40-45 frames holds the still fish
    "short": [("colour-robot", s, ("n_frames=45",)) for s in (0, 2, 3)]
             + [("nuisance", s, ("n_frames=45",)) for s in (0, 3)]
             + [("straight", s, ("n_frames=40", "noise_std=3", "fish_rgb=150,150,150")) for s in (0, 1)],
}


def _clip(work: Path, preset: str, seed: int, options) -> Path:
    tag = "_".join([preset, str(seed)] + [o.replace("=", "-") for o in options])
    path = work / f"{tag}.avi"
    if not path.exists():
        pipeline.run_synth(path, preset=preset, seed=seed, options=list(options))
    return path


def judge(points: pd.DataFrame, truth: pd.DataFrame, width_px: int, height_px: int) -> pd.DataFrame:
    """One row per frame and keypoint: quality, error (px, NaN when missing), in view, good, judged."""
    m = truth.merge(points, on="frame", suffixes=("_t", ""))
    rows = []
    for key in KEYS:
        xt, yt = m[f"{key}_x_px_t"].to_numpy(), m[f"{key}_y_px_t"].to_numpy()
        visible = ((xt >= EDGE_PX - 0.5) & (xt <= width_px - 0.5 - EDGE_PX)
                   & (yt >= EDGE_PX - 0.5) & (yt <= height_px - 0.5 - EDGE_PX))
        err = np.hypot(m[f"{key}_x_px"].to_numpy() - xt, m[f"{key}_y_px"].to_numpy() - yt)
        present = np.isfinite(m[f"{key}_x_px"].to_numpy())
        rows.append(pd.DataFrame({"frame": m.frame, "keypoint": key, "quality": m.quality.to_numpy(),
                                  "error_px": np.where(present, err, np.nan), "present": present,
                                  "visible": visible, "good": present & (err <= GOOD_PX),
                                  "judged": present | visible}))
    return pd.concat(rows, ignore_index=True)


def _frame_reliability(rows: pd.DataFrame) -> dict:
    """Frames: of those with quality >= 0.8, the fraction with every point within 3 px; of
    those < 0.5, the fraction with a bad point (judged keypoints only)."""
    r = rows[rows.judged]
    frames = r.groupby(["clip", "frame"]).agg(quality=("quality", "first"), good=("good", "all"))
    high, low = frames[frames.quality >= 0.8], frames[frames.quality < 0.5]
    return dict(n_high=len(high), high_good=float(high.good.mean()) if len(high) else np.nan,
                n_low=len(low), low_bad=float((~low.good).mean()) if len(low) else np.nan)


def reliability(rows: pd.DataFrame) -> dict:
    """Per keypoint: the curve [(bin low, n present, fraction within 3 px)], and the headlines."""
    out = {"frame": _frame_reliability(rows)}
    for key in KEYS:
        r = rows[(rows.keypoint == key) & rows.judged]
        pres = r[r.present]
        b = np.clip(np.floor(pres.quality.to_numpy() * 10), 0, 9).astype(int)
        curve = [(BINS[i], int((b == i).sum()), float(pres.good[b == i].mean()) if (b == i).any() else np.nan)
                 for i in range(10)]
        high = pres[pres.quality >= 0.8]
        low = r[r.quality < 0.5]
        out[key] = dict(curve=curve, n_high=len(high), high_good=float(high.good.mean()) if len(high) else np.nan,
                        n_low=len(low), low_bad=float((~low.good).mean()) if len(low) else np.nan,
                        n=len(r), n_bad=int((~r.good).sum()))
    return out


def _print(name: str, rel: dict) -> None:
    print(f"\n== {name}")
    print("quality bin | " + " | ".join(f"{k}: n, within 3 px" for k in KEYS))
    for i in range(10):
        cells = []
        for k in KEYS:
            lo, n, frac = rel[k]["curve"][i]
            cells.append(f"{n:5d}, {frac * 100:5.1f} %" if n else f"{n:5d},    -   ")
        print(f"{lo:.1f}-{lo + 0.1:.1f}     | " + " | ".join(cells))
    for k in KEYS:
        r = rel[k]
        print(f"{k:4s}: quality >= 0.8: {r['high_good'] * 100:5.1f} % within 3 px (n {r['n_high']}); "
              f"quality < 0.5: {r['low_bad'] * 100:5.1f} % bad (n {r['n_low']}); bad overall {r['n_bad']} of {r['n']}")
    f = rel["frame"]
    print(f"frames: quality >= 0.8: {f['high_good'] * 100:5.1f} % with every point within 3 px (n {f['n_high']}); "
          f"quality < 0.5: {f['low_bad'] * 100:5.1f} % with a bad point (n {f['n_low']})")


def _features_recorder():
    """A list filled with each tracked clip's quality features, when the tracker exposes them."""
    try:
        from fishtrack.points import quality as Q
    except ImportError:
        return None
    recorded = []
    original = Q.calibrated_quality

    def recording(features):
        recorded.append(features.copy())
        return original(features)

    Q.calibrated_quality = recording  # the tracker looks it up on the module at every call
    return recorded


def fit_coefficients(rows: pd.DataFrame) -> np.ndarray:
    """`QUALITY_COEFFICIENTS` by maximum likelihood on the dumped rows: one sample per
    frame with a fish clear of the edge (the cut ones are capped, not fitted), target
    "every point reported is within 3 px"; each suite weighs the same in total, every
    coefficient but the intercept is kept >= 0 (quality monotone in each feature)."""
    from scipy.optimize import minimize

    from fishtrack.points.quality import QUALITY_FEATURES

    r = rows[rows.present]
    frames = r.groupby(["clip", "frame"]).agg(good=("good", "all"), suite=("suite", "first"),
                                              **{f: (f, "first") for f in QUALITY_FEATURES})
    frames = frames[(frames.detection > 0) & (frames.cut == 0)]
    x = np.column_stack([np.ones(len(frames)), np.log(np.maximum(frames.detection, 1e-6)), -frames.length_dev,
                         -frames.width_dev, -frames.area_dev, -np.log(np.maximum(frames.jump, 1.0)),
                         -np.log1p(frames.spread_pct), -np.log1p(frames.clip_spread_pct)])
    y = frames.good.to_numpy(float)
    w = 1.0 / frames.groupby("suite").good.transform("size").to_numpy(float)

    def loss(c):
        z = x @ c
        return float(np.sum(w * (np.logaddexp(0, z) - y * z))) + 1e-4 * float(c @ c)

    bounds = [(None, None)] + [(0.0, None)] * (x.shape[1] - 1)
    return minimize(loss, np.array([3.0] + [1.0] * (x.shape[1] - 1)), bounds=bounds, method="L-BFGS-B").x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", type=Path, default=None, help="folder for the rendered clips (kept, reused)")
    ap.add_argument("--suites", nargs="+", default=list(SUITES), choices=list(SUITES))
    ap.add_argument("--dump", type=Path, default=None, help="write every judged row (and features) to this CSV")
    ap.add_argument("--fit", type=Path, default=None, help="fit the quality coefficients on a --dump CSV")
    args = ap.parse_args(argv)
    if args.fit:
        print("QUALITY_COEFFICIENTS =", tuple(round(float(c), 2) for c in fit_coefficients(pd.read_csv(args.fit))))
        return 0
    work = args.work or Path(tempfile.mkdtemp(prefix="quality_"))
    work.mkdir(parents=True, exist_ok=True)
    recorded = _features_recorder() if args.dump else None
    everything = []
    for suite in args.suites:
        parts = []
        for preset, seed, options in SUITES[suite]:
            path = _clip(work, preset, seed, options)
            scene = pipeline.synth_scene(preset, options=list(options))
            truth = pd.read_csv(pipeline.synth_outputs(path)[1])
            n_before = len(recorded) if recorded is not None else 0
            pts = pipeline.track_points(path, selection=SelectionConfig(), config=TrackConfig())
            rows = judge(pts, truth, scene.width_px, scene.height_px).assign(suite=suite, clip=path.stem)
            if recorded is not None and len(recorded) > n_before:
                feats = recorded[-1].assign(frame=pts.frame.to_numpy())
                rows = rows.merge(feats, on="frame", how="left")
            parts.append(rows)
        suite_rows = pd.concat(parts, ignore_index=True)
        everything.append(suite_rows)
        _print(suite, reliability(suite_rows))
    allrows = pd.concat(everything, ignore_index=True)
    _print("all suites", reliability(allrows))
    if args.dump:
        allrows.to_csv(args.dump, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
