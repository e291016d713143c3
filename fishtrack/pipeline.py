"""The one orchestrator: wires the pure stages to files. The CLI and notebooks call it.

Data flow, one direction only::

    video -> frames -> (LoG edges, segmentation) -> points (auto | manual)
      -> calibration -> kinematics -> model simulation -> comparison -> report

Every ``run_*`` function here is what one CLI subcommand does.
"""
from __future__ import annotations

from pathlib import Path

from fishtrack.config import CalibrationConfig, SelectionConfig
from fishtrack.io.video import VideoInfo, open_video


# == info =============================================================================
def run_info(video, *, fps=None) -> VideoInfo:
    """`VideoInfo` of a video or image sequence, its frame count found by decoding."""
    with open_video(video, fps=fps) as v:
        return v.info(exact=True)


# == edges (LoG) ========================================================================
def run_edges(video, *, frame_idx: int, out, sigma: float = 2.0, threshold=None, fps=None,
              trajectory_map: bool = False, selection: SelectionConfig | None = None) -> Path:
    raise NotImplementedError("edges: not built yet")


# == synth ================================================================================
def run_synth(out, *, preset: str = "straight", seed: int = 0, options=(), bias=None) -> Path:
    raise NotImplementedError("synth: not built yet")


# == track (automatic points) ============================================================
def run_track(video, *, out_dir, selection: SelectionConfig = SelectionConfig(),
              calibration: CalibrationConfig = CalibrationConfig(), progress: bool = False):
    raise NotImplementedError("track: not built yet")


# == pick (manual points) ==================================================================
def run_pick(video, *, points_path, selection: SelectionConfig = SelectionConfig(), port: int = 0,
             open_browser: bool = True):
    raise NotImplementedError("pick: not built yet")


# == analyze ================================================================================
def run_analyze(video=None, *, out_dir, points_path=None, selection: SelectionConfig = SelectionConfig(),
                calibration: CalibrationConfig = CalibrationConfig(), bias=None, h1_m=None, h2_m=None,
                params_path=None, make_report: bool = True, self_contained: bool = False,
                smoothing: str = "auto", lateral_method: str = "path", bodypart_map=None,
                trial_name=None, progress: bool = False):
    raise NotImplementedError("analyze: not built yet")


# == simulate / fit-model =====================================================================
def run_simulate(*, out, bias=None, h1_m=None, h2_m=None, duration_s=None, closed_loop=False,
                 heading_ref_deg=None, heading0_deg=0.0, sample_hz=None, params_path=None,
                 output_hz=50.0) -> Path:
    raise NotImplementedError("simulate: not built yet")


def run_fit_model(trial_dirs, *, out, params_path=None) -> Path:
    raise NotImplementedError("fit-model: not built yet")


# == batch / report ===========================================================================
def run_batch(videos, *, out_dir, workers: int = 1, scheduler=None, manifest=None, force=False,
              selection: SelectionConfig = SelectionConfig(), calibration: CalibrationConfig = CalibrationConfig(),
              progress: bool = False) -> int:
    raise NotImplementedError("batch: not built yet")


def run_report(trial_dirs, *, out) -> Path:
    raise NotImplementedError("report: not built yet")
