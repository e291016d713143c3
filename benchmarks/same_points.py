"""Do two checkouts track the same points? The check behind every "same points (0 px)" claim.

Run by hand: ``python benchmarks/same_points.py --ref /path/to/other/checkout
[--presets straight arc ...] [--seeds 0 1 2 3] [--real DIR] [--real-end 300]``.

Renders each synthetic preset at each seed once (with this checkout's `fishtrack synth`),
then runs ``fishtrack track`` on every clip with this checkout and with `--ref`, each in a
subprocess with its own ``PYTHONPATH``, and compares the two ``points.csv``: byte-identical,
or the largest difference of any point coordinate in px and the frames whose NaN pattern
differs. Real clips (every video in ``--real``, e.g. a folder of footage) are tracked up
to frame ``--real-end``. Exits 1 when any clip differs.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parents[1]
PRESETS = ["straight", "arc", "s-curve", "colour-robot", "light-on-dark", "nuisance", "still", "shift", "trout",
           "leaving"]
COORDS = [f"{k}_{a}_px" for k in ("head", "mid", "tail") for a in ("x", "y")] + ["width_px", "quality"]


def _fishtrack(checkout: Path, *args) -> None:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    # run from the checkout: `python -m` puts the working folder first on sys.path, ahead
    # of PYTHONPATH, so run from another checkout both runs would be that one's
    proc = subprocess.run([sys.executable, "-m", "fishtrack", *map(str, args)], env=env, cwd=str(checkout),
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{checkout}: fishtrack {' '.join(map(str, args))} failed: {proc.stderr.strip()}")


def _compare(a: Path, b: Path) -> str:
    if a.read_bytes() == b.read_bytes():
        return "identical"
    pa, pb = pd.read_csv(a), pd.read_csv(b)
    if len(pa) != len(pb):
        return f"DIFFERENT: {len(pa)} vs {len(pb)} rows"
    va, vb = pa[COORDS].to_numpy(float), pb[COORDS].to_numpy(float)
    nan_rows = int((np.isnan(va) != np.isnan(vb)).any(axis=1).sum())
    both = np.isfinite(va) & np.isfinite(vb)
    worst = float(np.max(np.abs(va - vb)[both])) if both.any() else 0.0
    return f"DIFFERENT: max {worst:.4g} px, {nan_rows} frames with other NaN points"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", type=Path, required=True, help="the other checkout (its top folder)")
    ap.add_argument("--presets", nargs="+", default=PRESETS)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--real", type=Path, default=None, help="a folder of real clips to track as well")
    ap.add_argument("--real-end", type=int, default=300)
    args = ap.parse_args(argv)
    args.ref = args.ref.resolve()  # the runs work in their checkouts' folders
    args.real = args.real.resolve() if args.real else None
    work = Path(tempfile.mkdtemp(prefix="same_points_"))
    jobs = []
    for preset in args.presets:
        for seed in args.seeds:
            clip = work / f"{preset}_{seed}.avi"
            _fishtrack(HERE, "synth", clip, "--preset", preset, "--seed", seed)
            jobs.append((clip.name, clip, ()))
    for clip in sorted(args.real.iterdir()) if args.real else []:
        if clip.suffix.lower() in (".avi", ".mov", ".mp4"):
            jobs.append((clip.name, clip, ("--end", args.real_end)))
    n_different = 0
    for name, clip, extra in jobs:
        outs = []
        for tag, checkout in (("new", HERE), ("ref", args.ref)):
            out = work / tag / name
            _fishtrack(checkout, "track", clip, "--out", out, *extra)
            outs.append(out / "points.csv")
        verdict = _compare(*outs)
        n_different += verdict != "identical"
        print(f"{name:28s} {verdict}", flush=True)
    print(f"{len(jobs) - n_different} of {len(jobs)} clips identical")
    return 1 if n_different else 0


if __name__ == "__main__":
    sys.exit(main())
