"""Every command's run function in one namespace, for notebooks and scripts.

Data flow, one direction only::

    video -> frames -> (LoG edges, segmentation) -> points (auto | manual)
      -> calibration -> kinematics -> model simulation -> comparison -> report

Each ``run_*`` function is what one CLI subcommand does; they live in one module per
command (`fishtrack.app.frames`, `.track`, `.analyze`, `.modelling`, `.synthetic`,
`.batch`), which the CLI imports one at a time so that a command loads only its own
stages. Importing this module loads them all.
"""
from __future__ import annotations

from fishtrack.app.analyze import ANALYZE_OUTPUTS, run_analyze
from fishtrack.app.batch import run_batch, run_report
from fishtrack.app.frames import run_edges, run_info
from fishtrack.app.modelling import run_fit_model, run_simulate
from fishtrack.app.synthetic import run_synth, synth_outputs, synth_scene
from fishtrack.app.track import run_pick, run_track, track_points

__all__ = ["ANALYZE_OUTPUTS", "run_analyze", "run_batch", "run_edges", "run_fit_model", "run_info", "run_pick",
           "run_report", "run_simulate", "run_synth", "run_track", "synth_outputs", "synth_scene", "track_points"]
