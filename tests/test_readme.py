"""The README's Python example runs as written, from the project's root, and gives the
sample video's true figures (its truth file)."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_python_example_runs_and_gives_the_true_figures():
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert len(blocks) == 1
    truth = json.loads((ROOT / "sample_videos" / "straight.truth.json").read_text())["truth"]
    check = ("\nassert len(points) == 300, len(points)\n"
             "print(result.summary['tail_beat_hz'], result.summary['distance_m'])\n")
    proc = subprocess.run([sys.executable, "-c", blocks[0] + check], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    tail_beat_hz, distance_m = map(float, proc.stdout.split()[-2:])
    assert abs(tail_beat_hz - truth["tail_beat_hz"]) < 0.05
    assert abs(distance_m - truth["distance_m"]) < 0.05 * truth["distance_m"]
