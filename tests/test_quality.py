"""`quality` means something (issue 17 part 4): a calibrated chance that the frame's points are right.

Against synthetic truth (`fishtrack.synth.scene`): confident points are within 3 px of the
truth, doubtful ones are mostly wrong, quality falls as the fish gets harder to see, and
the picker and the report draw the low-quality line at the same place. The suite-wide
figures are `benchmarks/quality_reliability.py`'s (docs/tracking.md, "What quality means").
"""
from __future__ import annotations

import json
import shutil
import urllib.request
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest
from servers import picker_serving

from fishtrack.app import pipeline
from fishtrack.config import SelectionConfig, TrackConfig

KEYS = ("head", "mid", "tail")
#: short clips of several presets (45 frames each), the fish in view throughout
CLEAR = [("colour-robot", 1, ("n_frames=45",)), ("nuisance", 2, ("n_frames=45",)), ("glare-band", 0, ()),
         ("s-curve", 3, ("n_frames=45", "noise_std=8", "blur_sigma_px=1.0"))]
#: a red robot under strong caustics and noise: many points off by more than 3 px
HARD = ("colour-robot", 1, ("n_frames=60", "caustics=0.6", "noise_std=6"))
#: the fish enters from the left edge, tail cut (`tests/test_edge_cut.py`), shortened
ENTERING = ("leaving", 7, ("start_x_px=30", "n_frames=40", "ramp_s=0.0"))


def _judged(sv, pts):
    """(quality per frame (n,), error px per keypoint (n, 3) NaN where missing, truth in view (n, 3))."""
    m = sv.truth.merge(pts, on="frame", suffixes=("_t", ""))
    err, inview = [], []
    for k in KEYS:
        xt, yt = m[f"{k}_x_px_t"].to_numpy(), m[f"{k}_y_px_t"].to_numpy()
        err.append(np.hypot(m[f"{k}_x_px"].to_numpy() - xt, m[f"{k}_y_px"].to_numpy() - yt))
        inview.append((xt >= 2.5) & (xt <= sv.scene.width_px - 3.5) & (yt >= 2.5) & (yt <= sv.scene.height_px - 3.5))
    return m.quality.to_numpy(), np.column_stack(err), np.column_stack(inview)


def _track(sv):
    return pipeline.track_points(sv.path, selection=SelectionConfig(), config=TrackConfig())


def test_confident_points_are_within_3_px(synth_video):
    """Over short clips of four presets (red robot under caustics, nuisances, the glare
    band, a noisy blurred s-curve), >= 95 % of the points given quality >= 0.8 are within
    3 px of the truth, for each keypoint; and clear footage is mostly confident."""
    errors, confident = [], []
    for preset, seed, options in CLEAR:
        sv = synth_video(preset=preset, seed=seed, options=options)
        q, err, _ = _judged(sv, _track(sv))
        assert (q >= 0.8).mean() >= 0.5, f"{preset}: {(q >= 0.8).mean():.0%} of the frames confident"
        errors.append(err)
        confident.append(q >= 0.8)
    err, confident = np.concatenate(errors), np.concatenate(confident)
    for j, key in enumerate(KEYS):
        reported = confident & np.isfinite(err[:, j])
        assert (err[reported, j] <= 3.0).mean() >= 0.95, f"{key}: {(err[reported, j] <= 3.0).mean():.1%}"


def test_doubtful_points_are_mostly_the_wrong_ones(synth_video):
    """Under strong caustics and noise many points are off: of the points given quality
    below the low-quality line (0.5), most are more than 3 px off (or missing where the
    fish is in view)."""
    sv = synth_video(preset=HARD[0], seed=HARD[1], options=HARD[2])
    q, err, inview = _judged(sv, _track(sv))
    bad = ~(err <= 3.0) & (np.isfinite(err) | inview)
    assert bad.any(axis=1).mean() > 0.15  # the clip does have many wrong frames
    low = q < 0.5
    assert low.sum() >= 5
    assert bad[low].any(axis=1).mean() > 0.5


@pytest.mark.parametrize("change", [("noise_std", (1.0, 6.0, 14.0)), ("fish_rgb", ("60,60,60", "150,150,150",
                                                                                 "185,185,185"))])
def test_quality_falls_as_the_fish_gets_harder_to_see(synth_video, change):
    """The same scene (grey fish on a light floor) with more noise, or a fainter fish: the
    median quality does not rise, and is lower at the hardest than at the easiest."""
    key, values = change
    medians = []
    for v in values:
        base = () if key == "noise_std" else ("noise_std=3",)
        sv = synth_video(preset="straight", seed=4, options=("n_frames=40", *base, f"{key}={v}"))
        q = _track(sv).quality.to_numpy()
        medians.append(float(np.median(q)))
    assert all(b <= a + 1e-9 for a, b in zip(medians, medians[1:])), medians
    assert medians[-1] < medians[0] - 0.02, medians


class _LowQualitySpan(HTMLParser):
    def __init__(self):
        super().__init__()
        self.attrs = None

    def handle_starttag(self, tag, attrs):
        if dict(attrs).get("id") == "low-quality":
            self.attrs = dict(attrs)


def _get_json(srv, path):
    url = f"http://127.0.0.1:{srv.port}{path}?token={srv.token}"
    with urllib.request.urlopen(url, timeout=10) as resp:
        return json.loads(resp.read())


def test_the_picker_and_the_report_mark_the_same_frames(synth_video, tmp_path):
    """`analyze` on a fish entering from the edge (cut frames, a few missing): the report's
    count of frames below the low-quality line, and the line itself, are those of the picker
    opened on the same points (its session JSON's ``low_quality``, its records' quality)."""
    sv = synth_video(preset=ENTERING[0], seed=ENTERING[1], options=ENTERING[2])
    trial = tmp_path / "trial"
    pipeline.run_analyze(sv.path, out_dir=trial)
    span = _LowQualitySpan()
    span.feed((trial / "report.html").read_text(encoding="utf-8"))
    assert span.attrs is not None, "the report has no low-quality count"
    points = tmp_path / "picked.csv"
    shutil.copy(trial / "points.csv", points)
    with picker_serving(sv.path, points) as srv:
        session, state = _get_json(srv, "/api/session"), _get_json(srv, "/api/state")
    line = session["low_quality"]
    marked = [r for r in state["records"].values() if r["source"] == "auto" and r["quality"] < line]
    assert float(span.attrs["data-threshold"]) == line
    assert int(span.attrs["data-n-low"]) == len(marked)
    assert int(span.attrs["data-n"]) == sum(r["source"] == "auto" for r in state["records"].values())
    # the line and the count are the points file's own
    pts = pd.read_csv(trial / "points.csv")
    with_point = pts[[f"{k}_x_px" for k in KEYS]].notna().any(axis=1)
    assert len(marked) == int((with_point & (pts.quality < line)).sum())
