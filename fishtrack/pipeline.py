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
    """MATLAB ``edge(I, 'log')`` of one frame, or the 2007 trajectory map, as a PNG.

    One frame: edges white (255) on black (0). The 2007 script displayed
    ``imshow(~BW1)``, black on white; invert the PNG to compare.
    Trajectory map (``trajectory_map=True``): the per-pixel count of edge frames over
    the selection (the script's ``imlincomb`` sum), scaled so the largest count is 255.
    """
    import numpy as np

    from fishtrack import edges as edges_mod
    from fishtrack.errors import UsageError, VideoError
    from fishtrack.io.video import rgb_to_gray, write_image

    sigma = edges_mod._check_sigma(sigma)
    with open_video(video, fps=fps if selection is None or selection.fps is None else selection.fps) as v:
        if trajectory_map:
            sel = selection or SelectionConfig()
            maps = (edges_mod.log_edges(rgb_to_gray(frame), sigma=sigma, threshold=threshold)[0]
                    for _, frame in v.iter_frames(start=sel.start, end=sel.end, step=sel.step))
            counts = edges_mod.trajectory_map(maps)
            peak = counts.max()
            image = np.round(255.0 * counts / peak).astype(np.uint8) if peak > 0 else counts.astype(np.uint8)
        else:
            if frame_idx is None or int(frame_idx) != frame_idx or frame_idx < 0:
                raise UsageError(f"--frame must be a frame index >= 0, but got {frame_idx}")
            try:
                frame = v.read_frame(frame_idx)
            except VideoError:
                n = v.count_frames()
                if frame_idx >= n:
                    raise UsageError(f"--frame {frame_idx} is past the last frame of '{video}' "
                                     f"(it has {n} frames, 0 to {n - 1})") from None
                raise
            edge_map, _ = edges_mod.log_edges(rgb_to_gray(frame), sigma=sigma, threshold=threshold)
            image = edge_map.astype(np.uint8) * 255
    return write_image(out, image)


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
