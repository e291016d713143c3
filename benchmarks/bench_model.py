"""The model end to end: Table 5.2 / Figs. 5.7-5.10 on tracked synthetic trials, the fit, timings.

Run by hand (a few minutes): ``nice python benchmarks/bench_model.py [--out /tmp/bench_model]
[--docs docs/model]``.

The thesis's videos are not available, so the "experiments" are synthetic videos whose
true motion comes from the model with the thesis's hand-tuned parameters (Appendix A)
and the tail deflections of Table 5.1 (B = 0, 1, 1.2, 1.4; 12 s at 30 fps). Each is
tracked and analysed by fishtrack (``analyze --h1 --h2``). Then, as in Ch. 5:

1. the *uncorrected* Chapter 2 model (m_add = m, C_Di = 0.3 x 4, C_Dj = 1.1 x 4) is
   compared with each trial;
2. its correction factors are fitted on B = 0 and B = 1.4 (``fit-model --holdout``) and
   judged on B = 1 and 1.2;
3. the fitted factors are compared with the thesis's hand-tuned ones (x3 translational
   inertia = m_add x5, C_Di x5.5, C_Dj x3).

It prints the tables for the README and, with ``--docs``, writes the figures: a 2 x 2
mosaic in the shape of Figs. 5.7-5.10 and the closed-loop heading of Fig. 6.4.
Timings (simulated seconds per wall second) are measured in the same run.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

TABLE_51 = {0.0: (0.01026, 0.0130), 1.0: (0.00380, 0.0143), 1.2: (0.00338, 0.0188), 1.4: (0.00100, 0.0188)}


def _timings():
    from fishtrack.model import simulate

    out = {}
    for label, kwargs in (("open loop, B = 1", dict(bias=1.0)),
                          ("closed loop, 0.25 Hz", dict(closed_loop=True, heading_ref_deg=0.0, heading0_deg=17.0)),
                          ("closed loop, 10 Hz", dict(closed_loop=True, heading_ref_deg=0.0, heading0_deg=17.0,
                                                      sample_hz=10.0))):
        t0 = time.perf_counter()
        simulate(duration_s=30.0, **kwargs)
        out[label] = 30.0 / (time.perf_counter() - t0)
    return out


def _closed_loop_figures():
    from fishtrack.model import simulate
    from fishtrack.model.controller import wrap_error_deg

    figures = {}
    for hz in (0.25, 10.0):
        sim = simulate(closed_loop=True, heading_ref_deg=0.0, heading0_deg=17.0, sample_hz=hz, duration_s=30.0,
                       output_hz=10.0)
        e = np.array([wrap_error_deg(0.0, math.degrees(h)) for h in sim["heading_rad"]])
        t = sim["time_s"].to_numpy()
        first5 = t[np.flatnonzero(np.abs(e) <= 5.0)[0]] if (np.abs(e) <= 5.0).any() else math.nan
        figures[hz] = {"sim": sim, "t_within_5deg_s": first5, "max_abs_after_10s_deg": float(np.abs(e[t >= 10]).max()),
                       "error_at": {s: float(e[np.argmin(abs(t - s))]) for s in (4, 8, 12, 20, 30)}}
    return figures


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/bench_model")
    ap.add_argument("--docs", default=None, help="write the README figures into this folder")
    ap.add_argument("--seconds", type=float, default=12.0)
    args = ap.parse_args(argv)

    from fishtrack.app import pipeline
    from fishtrack.io.trials import read_kinematics_csv
    from fishtrack.model import CHAPTER2_PARAMS, THESIS_HAND_TUNED, ModelParams
    from fishtrack.model.compare import compare_with_model
    from fishtrack.model.params_file import read_model_params, write_model_params

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fps = 30.0
    n_frames = int(args.seconds * fps)
    trials = {}
    t0 = time.perf_counter()
    for b, (h1, h2) in TABLE_51.items():
        video = out / f"b{b:g}.avi"
        pipeline.run_synth(video, preset="from-model", seed=int(10 * b),
                           options=[f"h1_m={h1}", f"h2_m={h2}", f"n_frames={n_frames}", f"fps={fps}",
                                    "heading0_deg=90", "width_px=480", "height_px=360", "noise_std=3"])
        trial_dir = out / f"trial_b{b:g}"
        pipeline.run_analyze(video, out_dir=trial_dir, h1_m=h1, h2_m=h2, make_report=False)
        trials[b] = trial_dir
    t_trials = time.perf_counter() - t0

    ch2_path = write_model_params(CHAPTER2_PARAMS, out / "chapter2.toml")
    t0 = time.perf_counter()
    fit = pipeline.run_fit_model([trials[0.0], trials[1.4]], holdout=[trials[1.0], trials[1.2]],
                                 out=out / "MODEL.toml", params_path=ch2_path)  # the thesis's 3 factors
    t_fit = time.perf_counter() - t0
    fitted = read_model_params(out / "MODEL.toml")
    fit4 = pipeline.run_fit_model([trials[0.0], trials[1.4]], holdout=[trials[1.0], trials[1.2]],
                                  out=out / "MODEL4.toml", params_path=ch2_path,
                                  factors=["inertia", "surge_drag", "sway_drag", "rot_drag"])
    fit3r = pipeline.run_fit_model([trials[0.0], trials[1.4]], holdout=[trials[1.0], trials[1.2]],
                                   out=out / "MODEL3r.toml", params_path=ch2_path,
                                   factors=["inertia", "surge_drag", "rot_drag"])

    print(f"\n{len(trials)} trials rendered + tracked + analysed in {t_trials:.0f} s; "
          f"3-factor fit in {t_fit:.1f} s\n")
    print("| factor (x Chapter 2 value) | thesis, hand-tuned | fitted: inertia, C_Di, C_Dj | "
          "fitted: sway and rotation apart | fitted: C_Dj only in rotation |")
    print("|---|---|---|---|---|")
    labels = {"inertia_factor": "translational inertia m + m_add", "surge_drag_factor": "surge drag C_Di",
              "sway_drag_factor": "sway drag C_Dj (Eqs. 2.2, 2.6, 2.7)",
              "rot_drag_factor": "rotational drag C_Dj (Eqs. 2.4, 2.5)"}

    def cell(f, k):
        return f"{f.factors[k]:.3f} +/- {f.std[k]:.3f}" if k in f.factors else "1 (not fitted)"

    for k, label in labels.items():
        print(f"| {label} | {THESIS_HAND_TUNED[k]:.2f} | {cell(fit, k)} | {cell(fit4, k)} | {cell(fit3r, k)} |")
    print("| held-out B = 1, 1.2: RMS % of distance | | " + " | ".join(
        ", ".join(f"{v:.2f}" for v in f.heldout.values()) for f in (fit, fit4, fit3r)) + " |")

    print("\n| bias | distance (m) | Ch. 2 model RMS (m, %) | Appendix A RMS (m, %) | fitted RMS (m, %) "
          "| thesis Table 5.2 (m, %) |")
    print("|---|---|---|---|---|---|")
    thesis = {0.0: (0.0240, 3.56), 1.0: (0.0634, 8.14), 1.2: (0.0418, 7.83), 1.4: (0.0887, 9.12)}
    results = {}
    for b, trial_dir in trials.items():
        kin = read_kinematics_csv(trial_dir / "kinematics.csv")
        h1, h2 = TABLE_51[b]
        row = []
        for params in (CHAPTER2_PARAMS, ModelParams(), fitted):
            r = compare_with_model(kin, h1_m=h1, h2_m=h2, params=params)
            row.append(r)
        results[b] = (kin, row[2])
        fmt = " | ".join(f"{r.summary['model_rms_error_m']:.4f}, {r.summary['model_rms_error_pct']:.2f}" for r in row)
        held = "" if b in (0.0, 1.4) else " (held out)"
        print(f"| {b:g}{held} | {row[0].summary['model_distance_m']:.3f} | {fmt} | {thesis[b][0]}, {thesis[b][1]} |")

    cl = _closed_loop_figures()
    print("\nclosed loop from a 17 deg error (ref 0):")
    for hz, d in cl.items():
        print(f"  {hz:g} Hz: first within 5 deg at {d['t_within_5deg_s']:.1f} s; max |e| after 10 s "
              f"{d['max_abs_after_10s_deg']:.2f} deg; e(t) = " +
              ", ".join(f"{s} s: {v:.1f}" for s, v in d["error_at"].items()))
    print("\nspeed (simulated s per wall s, same run):")
    for k, v in _timings().items():
        print(f"  {k}: {v:.0f}x real time")

    if args.docs:
        import cv2

        from fishtrack.io.figures import render_figure
        from fishtrack.io.tables import write_bytes
        from fishtrack.report import plots as plotting

        docs = Path(args.docs)
        tiles = []
        for b, (kin, r) in results.items():
            held = "held out" if b in (1.0, 1.2) else "fitted"
            fig = plotting.plot_model_trajectory(kin, r.simulated, rms_error_m=r.summary["model_rms_error_m"],
                                                 rms_error_pct=r.summary["model_rms_error_pct"], measured=r.measured,
                                                 title=f"B = {b:g} ({held}): tracked vs fitted model")
            png = render_figure(fig, dpi=80)
            tiles.append(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR))
        h = min(t.shape[0] for t in tiles)
        w = min(t.shape[1] for t in tiles)
        tiles = [t[:h, :w] for t in tiles]
        mosaic = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
        ok, buf = cv2.imencode(".png", mosaic, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        write_bytes(buf.tobytes(), docs / "model_trajectories_fig5_7-5_10.png")
        sim = cl[0.25]["sim"]
        fig = plotting.plot_heading_reference(sim["time_s"], sim["heading_rad"], reference_rad=0.0,
                                              simulated=cl[10.0]["sim"])
        ax = fig.axes[0]
        ax.lines[0].set_label("Model, compass at 0.25 Hz + 0.5 s neutral holds (prototype)")
        ax.lines[1].set_label("Model, compass at 10 Hz (~continuous)")
        ax.set_title("Closed loop from a 17 deg heading error (shape of Fig. 6.4)")
        ax.legend(loc="upper right", fontsize="small")
        write_bytes(render_figure(fig, dpi=80), docs / "model_closed_loop_fig6_4.png")
        print(f"\nfigures in {docs}")


if __name__ == "__main__":
    main()
