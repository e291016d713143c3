"""analyze --heading-ref: the heading error of a closed-loop trial against its reference."""
import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest


def _straight_points(path, heading_deg, n=120, fps=30.0):
    """A fish gliding straight at a fixed world heading (y up), drawn in pixels (y down)."""
    frame = np.arange(n)
    ux, uy_px = math.cos(math.radians(heading_deg)), -math.sin(math.radians(heading_deg))
    s_px = 2.0 * frame  # 60 px/s
    mid_x, mid_y = 100 + s_px * ux, 300 + s_px * uy_px
    wiggle = 6.0 * np.sin(2 * np.pi * 2.0 * frame / fps)  # tail beat across the body
    pd.DataFrame({
        "frame": frame, "time_s": frame / fps,
        "head_x_px": mid_x + 60 * ux, "head_y_px": mid_y + 60 * uy_px,
        "mid_x_px": mid_x, "mid_y_px": mid_y,
        "tail_x_px": mid_x - 140 * ux - wiggle * uy_px, "tail_y_px": mid_y - 140 * uy_px + wiggle * ux,
        "width_px": 40.0, "source": "manual", "quality": 1.0,
    }).to_csv(path, index=False)


@pytest.mark.parametrize("reference_deg, expected_error_deg", [(30.0, 0.0), (20.0, 10.0), (-170.0, -160.0)])
def test_heading_error_against_the_reference(tmp_path, reference_deg, expected_error_deg):
    points = tmp_path / "p.csv"
    _straight_points(points, heading_deg=30.0)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "fishtrack", "analyze", "--points", str(points), "--fps", "30",
                        "--scale-px-per-m", "800", "--out", str(out), "--heading-ref", str(reference_deg)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    # 30 - (-170) = 200 deg, which is -160 deg the short way round (Eq. 3.1)
    assert summary["heading_ref_deg"] == reference_deg
    assert summary["heading_error_final_deg"] == pytest.approx(expected_error_deg, abs=0.05)
    assert summary["heading_error_rms_deg"] == pytest.approx(abs(expected_error_deg), abs=0.05)
    assert any("closed_loop" in p.name for p in (out / "figures").iterdir())
