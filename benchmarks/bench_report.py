"""Benchmark: report generation for a 300-frame trial, on one core.

Makes a 300-frame synthetic video (`fishtrack synth`), analyses it from its truth points
without a report (`run_analyze(make_report=False)`), then times
`report.write_trial_report` from the trial folder's files, with the variants below, each
the best of `--repeat` runs. Ratios are to the default (300 dpi PNG, video background,
no SVG) measured in the same run. Target: the default under 10 s.

    nice python benchmarks/bench_report.py [--repeat 2] [--work /tmp/bench_report]
"""
import argparse
import os
import tempfile
import time
from pathlib import Path


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--work", default=None, help="scratch folder (default: a temporary one)")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    import warnings

    from fishtrack.app import pipeline
    from fishtrack.io.tables import read_json, read_points_csv
    from fishtrack.io.trials import read_kinematics_csv
    from fishtrack.report import html as report
    from fishtrack.video.reader import open_video

    work = Path(args.work or tempfile.mkdtemp(prefix="bench_report_"))
    video = work / "arc300.avi"
    if not video.exists():
        pipeline.run_synth(video, preset="arc", seed=3, options=("n_frames=300",))
    trial = work / "trial"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipeline.run_analyze(video, out_dir=trial, points_path=video.with_name("arc300.truth.csv"), bias=1.0,
                             make_report=False)
    points = read_points_csv(trial / "points.csv")
    kinematics = read_kinematics_csv(trial / "kinematics.csv")
    summary = read_json(trial / "summary.json")
    with open_video(video) as v:
        info = v.info(exact=False)
    from fishtrack.model.compare import compare_with_model

    comparison = compare_with_model(kinematics, bias=1.0)  # not timed: the report's model figures need it
    assert len(kinematics) == 300, len(kinematics)

    variants = {
        "default (300 dpi, video background)": dict(video_path=video),
        "no video background": dict(video_path=None),
        "150 dpi": dict(video_path=video, dpi=150),
        "300 dpi + SVG": dict(video_path=video, svg=True),
        "self-contained": dict(video_path=video, self_contained=True),
    }
    times = {}
    for name, kwargs in variants.items():
        best, best_cpu = float("inf"), float("inf")
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            report.write_trial_report(work / "out", points=points, kinematics=kinematics, summary=summary,
                                      config=summary.get("config", {}), video_info=info, comparison=comparison,
                                      **kwargs)
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        times[name] = best, best_cpu
    base, base_cpu = times["default (300 dpi, video background)"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"report for a {len(kinematics)}-frame trial, one core, best of {args.repeat} (load average {load:.1f}):")
    print(f"  {'variant':38s} {'wall':>8s} {'CPU':>8s}   CPU ratio")
    for name, (t, c) in times.items():
        print(f"  {name:38s} {t:6.2f} s {c:6.2f} s   x{c / base_cpu:.2f}")
    pngs = list((work / "out" / "figures").glob("*.png"))
    print(f"  {len(pngs)} PNG figures: {sum(p.stat().st_size for p in pngs) / 1e6:.1f} MB in total")


if __name__ == "__main__":
    main()
