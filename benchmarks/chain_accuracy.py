"""The tracker-to-kinematics chain against exact truth (run by hand: ``nice python benchmarks/chain_accuracy.py``).

Each scene is a `fishtrack.synth.scene` clip: rendered, written as MJPG, tracked by
`fishtrack.track`, and analysed by `fishtrack.kinematics`. Its summary figures are
compared with the scene's true kinematics (`fishtrack.synth.scene.truth_summary`), from
the exact points (the kinematics alone) and from the tracked points (the whole chain).

Where the chain misses a target, the columns after the error say which stage costs it:
the analysis of the exact points with one keypoint replaced by the tracked one (head,
mid, tail) or the head by the tracker's snout model applied to the exact midline
(`axis_model_head`), of the tracked points with the true scale (``scale_px_per_m``) instead
of the one the tracked body width gives, and of the tracked points with the tracked
head's measured offset from the true snout removed (its mean in the body frame; and also
its beat-locked part across the body). Below each table: each tracked keypoint's error
in the body frame (px).

About 2 minutes (three 120-frame clips). docs/accuracy.md carries the tables.
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np

import fishtrack
from fishtrack.config import CalibrationConfig
from fishtrack.schema import POINT_COLUMNS
from fishtrack.synth import scene as synth
from fishtrack.video.reader import write_video

#: (summary key, truth key, target, kind): 'rel' targets are relative, 'deg' absolute degrees
FIGURES = (
    ("tail_beat_hz", "tail_beat_hz", 0.005, "rel"),
    ("tail_amplitude_m", "tail_amplitude_m", 0.01, "rel"),
    ("tail_h1_m", "tail_h1_m", 0.01, "amp"),  # of the tail amplitude, as docs/accuracy.md quotes H1 / H2
    ("tail_h2_m", "tail_h2_m", 0.01, "amp"),
    ("head_amplitude_m", "head_amplitude_m", 0.01, "rel"),
    ("head_tail_phase_deg", "head_tail_phase_deg", 2.0, "deg"),
    ("mean_speed_m_per_s", "mean_speed_m_per_s", 0.01, "rel"),
    ("turn_radius_m", "turn_radius_m", 0.01, "rel"),
    ("px_per_m", "px_per_m", 0.01, "rel"),
)

#: Scenes of the chain: the presets with exact truth at 120 frames (4 s, 8 beats, at the
#: presets' own scale, 380-430 px/m); 'biased' is the arc with bias 1 (H2 > H1). (The
#: s-curve is left out: its truth's H1 / H2, `synth.scene.axis_deflections`, average the
#: drifting offset over a shorter span than the analysis, see docs/kinematics.md.)
SCENES = {
    "straight": dataclasses.replace(synth.get_preset("straight"), n_frames=120),
    "arc": dataclasses.replace(synth.get_preset("arc"), n_frames=120),
    "biased (arc, B = 1)": dataclasses.replace(synth.get_preset("arc"), n_frames=120, bias=1.0),
}


def true_figures(scene) -> dict:
    """The truth in summary keys (mean speed = distance over duration, as the summary's)."""
    t = synth.truth_summary(scene)
    radius = t["turn_radius_m"]
    if scene.path == "arc":
        radius = math.copysign(radius, scene.turn_radius_m)
    return {**t, "mean_speed_m_per_s": t["distance_m"] / t["duration_s"], "turn_radius_m": radius}


def track_scene(scene, folder: Path, seed: int = 0):
    """(tracked points, exact points) of the scene rendered and written as MJPG."""
    rng = np.random.default_rng(seed)
    video = write_video(folder / "clip.avi", (f for _, f in synth.render(scene, rng=rng)), fps=scene.fps)
    return fishtrack.track(video), synth.truth(scene)[list(POINT_COLUMNS)]


def analyse(points, scene, *, scale_px_per_m=None) -> dict:
    """The summary of `points` (intervals off: only the figures are compared)."""
    cal = CalibrationConfig(body_width_m=scene.body_width_m, body_length_m=scene.body_length_m)
    if scale_px_per_m is not None:
        cal = dataclasses.replace(cal, scale_px_per_m=scale_px_per_m, method="scale")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        kin = fishtrack.kinematics(points, fps=scene.fps, calibration=cal,
                                   config=fishtrack.config.KinematicsConfig(intervals=False))
    return kin.summary


def hybrid(exact, tracked, keypoint: str):
    """The exact points with one keypoint's coordinates taken from the tracked points."""
    out = exact.copy()
    for axis in ("x", "y"):
        out[f"{keypoint}_{axis}_px"] = tracked[f"{keypoint}_{axis}_px"].to_numpy()
    return out


def body_frame(truth):
    """Unit vectors (image px) forward along the body and to the fish's left, per frame (y down)."""
    heading = truth["heading_rad"].to_numpy()
    forward = np.column_stack([np.cos(heading), -np.sin(heading)])
    left = np.column_stack([-np.sin(heading), -np.cos(heading)])
    return forward, left


def axis_model_head(scene, exact, lo: float = 0.04, hi: float = 0.25):
    """The exact points with the head replaced by the tracker's snout model applied to the
    exact midline: a quadratic in arc length through the midline over `lo`-`hi` of the
    body length, extrapolated to the snout (`fishtrack.points._kernels.end_tips`' axis
    tip, whose ray crosses the snout there). What the tracker's head would be with perfect
    midline stations: the part of the head's error its model costs."""
    geo = synth.geometry(scene)
    s_m = np.linspace(0.0, scene.body_length_m, 401)
    sel = (s_m >= lo * scene.body_length_m) & (s_m <= hi * scene.body_length_m)
    out = exact.copy()
    for k in range(len(out)):
        t = float(out["time_s"].iloc[k])
        x, y, _ = synth._midline_world(scene, geo, t, s_m=s_m)
        px, py = synth._to_px(scene, geo, x, y, t)
        centre = s_m[sel].mean()
        for axis, v in (("x", px), ("y", py)):
            coef = np.polyfit(s_m[sel] - centre, v[sel], 2)
            out.loc[out.index[k], f"head_{axis}_px"] = np.polyval(coef, -centre)
    return out


def keypoint_offsets(tracked, truth, keypoint: str, beat_hz: float) -> dict:
    """The tracked keypoint's error in the body frame (px): mean along and across the body,
    and the part of the across error locked to the beat (a sinusoid at the beat frequency).

    Returns the means, the beat-locked amplitude and its in-phase / quadrature parts
    relative to the keypoint's true lateral swing (positive quadrature: the tracked point
    leads), and the per-frame fitted error (px, image x / y) for `offset_removed`.
    """
    forward, left = body_frame(truth)
    err = np.column_stack([tracked[f"{keypoint}_{a}_px"].to_numpy() - truth[f"{keypoint}_{a}_px"].to_numpy()
                           for a in ("x", "y")])
    along, across = np.sum(err * forward, axis=1), np.sum(err * left, axis=1)
    phase = 2 * np.pi * beat_hz * truth["time_s"].to_numpy()
    design = np.column_stack([np.ones_like(phase), np.cos(phase), np.sin(phase)])
    ok = np.isfinite(across)
    coef = np.linalg.lstsq(design[ok], across[ok], rcond=None)[0]
    swing = truth.get(f"{keypoint}_lateral_m")
    out = {"along_px": float(np.nanmean(along)), "across_px": float(coef[0]),
           "locked_px": float(np.hypot(coef[1], coef[2])), "in_phase_px": math.nan, "quadrature_px": math.nan}
    if swing is not None:
        s = np.linalg.lstsq(design, swing.to_numpy(), rcond=None)[0][1:]
        unit = s / np.hypot(*s)  # direction of the true swing in the (cos, sin) plane
        out["in_phase_px"] = float(coef[1:] @ unit)
        out["quadrature_px"] = float(unit[0] * coef[2] - unit[1] * coef[1])
    locked = design[:, 1:] @ coef[1:]
    out["fit_px"] = (np.nanmean(along)[None, None] * forward + coef[0] * left, locked[:, None] * left)
    return out


def offset_removed(tracked, offsets: dict, keypoint: str, *, locked: bool):
    """The tracked points with the keypoint's mean body-frame offset (and with `locked`
    its beat-locked across error) taken out: what the chain would give with that known
    offset of the tracker's point corrected."""
    mean_px, locked_px = offsets["fit_px"]
    shift = mean_px + (locked_px if locked else 0.0)
    out = tracked.copy()
    out[f"{keypoint}_x_px"] = tracked[f"{keypoint}_x_px"].to_numpy() - shift[:, 0]
    out[f"{keypoint}_y_px"] = tracked[f"{keypoint}_y_px"].to_numpy() - shift[:, 1]
    return out


def error(value, truth_value, kind, amplitude):
    """Signed error: relative (rel), of the tail amplitude (amp) or degrees (deg)."""
    if value is None or truth_value is None or not np.isfinite(truth_value):
        return math.nan
    if kind == "deg":
        return value - truth_value
    return (value - truth_value) / (amplitude if kind == "amp" else abs(truth_value))


def chain_row_figures(scene, folder: Path) -> dict:
    """Every variant's summary for one scene: exact, tracked, hybrids, tracked at true scale."""
    tracked, exact = track_scene(scene, folder)
    return variant_figures(scene, tracked, exact)


def variant_figures(scene, tracked, exact) -> dict:
    """The summaries of the exact, tracked and partly corrected points (see the module's doc)."""
    truth = true_figures(scene)
    truth_points = synth.truth(scene)
    offsets = {k: keypoint_offsets(tracked, truth_points, k, scene.tail_beat_hz) for k in ("head", "mid", "tail")}
    return {
        "offsets": offsets,
        "truth": truth,
        "exact": analyse(exact, scene),
        "tracked": analyse(tracked, scene),
        **{f"{k} tracked": analyse(hybrid(exact, tracked, k), scene) for k in ("head", "mid", "tail")},
        "head: the tracker's snout model on the exact midline": analyse(axis_model_head(scene, exact), scene),
        "tracked, true scale": analyse(tracked, scene, scale_px_per_m=truth["px_per_m"]),
        "head's mean offset removed": analyse(offset_removed(tracked, offsets["head"], "head", locked=False), scene),
        "head's mean and beat-locked offset removed": analyse(
            offset_removed(tracked, offsets["head"], "head", locked=True), scene),
    }


def _fmt(value, kind):
    if value is None or not np.isfinite(value):
        return "-"
    return f"{value:.4g}" if kind != "deg" else f"{value:.2f}"


def _fmt_err(err, kind, target):
    if not np.isfinite(err):
        return "-"
    text = f"{err:+.2f}" if kind == "deg" else f"{err * 100:+.2f} %"
    return text if abs(err) <= target else f"**{text}**"


VARIANTS = ("head tracked", "head: the tracker's snout model on the exact midline", "mid tracked",
            "tail tracked", "tracked, true scale", "head's mean offset removed",
            "head's mean and beat-locked offset removed")


def print_offsets(offsets) -> None:
    print("\n| keypoint | mean along body px | mean across px | beat-locked across px | in phase px "
          "| quadrature px |")
    print("|---|---|---|---|---|---|")
    for k, o in offsets.items():
        cells = [f"{o[c]:+.3f}" if np.isfinite(o[c]) else "-"
                 for c in ("along_px", "across_px", "locked_px", "in_phase_px", "quadrature_px")]
        print(f"| {k} | " + " | ".join(cells) + " |")


def print_table(name, figs) -> None:
    truth = figs["truth"]
    amp = truth["tail_amplitude_m"]
    variants = VARIANTS
    print(f"\n**{name}** ({int(truth['n_frames'])} frames at {truth['fps']:g} fps, "
          f"{truth['px_per_m']:.0f} px/m; errors in bold miss the target)\n")
    print("| figure | truth | from exact points | from tracked points | error (exact) | error (tracked) | "
          + " | ".join(f"error ({v})" for v in variants) + " |")
    print("|---" * (6 + len(variants)) + "|")
    for key, tkey, target, kind in FIGURES:
        t = truth[tkey]
        if not (t is not None and np.isfinite(t)):
            continue
        errs = [error(figs[v].get(key), t, kind, amp) for v in ["exact", "tracked", *variants]]
        cells = [key, _fmt(t, kind), _fmt(figs["exact"].get(key), kind), _fmt(figs["tracked"].get(key), kind)]
        cells += [_fmt_err(e, kind, target) for e in errs]
        print("| " + " | ".join(cells) + " |")
    print_offsets(figs["offsets"])


def main() -> None:
    scenes = SCENES
    with tempfile.TemporaryDirectory() as tmp:
        for name, scene in scenes.items():
            folder = Path(tmp) / name.split()[0]
            folder.mkdir()
            print_table(name, chain_row_figures(scene, folder))


if __name__ == "__main__":
    main()
