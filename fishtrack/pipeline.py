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
                if frame_idx >= n and v.info(exact=False).container_n_frames <= n:
                    raise UsageError(f"--frame {frame_idx} is past the last frame of '{video}' "
                                     f"(it has {n} frames, 0 to {n - 1})") from None
                raise  # truncated or damaged: the decoder's message says where it stopped
            edge_map, _ = edges_mod.log_edges(rgb_to_gray(frame), sigma=sigma, threshold=threshold)
            image = edge_map.astype(np.uint8) * 255
    return write_image(out, image)


# == synth ================================================================================
def synth_outputs(out) -> tuple[Path, Path, Path]:
    """(video, truth CSV, truth JSON) paths: ``c.avi`` -> ``c.truth.csv``, ``c.truth.json``."""
    out = Path(out)
    return out, out.with_name(out.stem + ".truth.csv"), out.with_name(out.stem + ".truth.json")


def _read_trajectory_csv(path):
    """A SIM.csv-like trajectory (time_s, x_m, y_m, heading_rad) as float arrays."""
    import numpy as np
    import pandas as pd

    from fishtrack.errors import UsageError

    path = Path(path)
    try:
        df = pd.read_csv(path)
    except FileNotFoundError:
        raise UsageError(f"synth option 'trajectory': no such file: '{path}'") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, IsADirectoryError) as exc:
        raise UsageError(f"synth option 'trajectory': '{path}' is not a readable CSV ({type(exc).__name__})") from None
    need = ["time_s", "x_m", "y_m", "heading_rad"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise UsageError(f"synth option 'trajectory': '{path}' lacks column(s) {missing}; expected {need}")
    try:
        return [df[c].to_numpy(dtype=float) for c in need] + [
            df[c].to_numpy(dtype=float) if c in df.columns else None for c in ("bias",)]
    except ValueError:
        raise UsageError(f"synth option 'trajectory': '{path}' has non-numeric values in {need}") from None


def synth_scene(preset: str = "straight", *, options=(), bias=None):
    """The `SynthScene` for a preset, ``--set KEY=VALUE`` options and ``--bias``."""
    import dataclasses

    from fishtrack import synth

    scene = synth.parse_options(options, synth.get_preset(preset))
    if bias is not None:
        scene = dataclasses.replace(scene, bias=float(bias))
    if scene.trajectory is not None:
        t, x, y, h, _ = _read_trajectory_csv(scene.trajectory)
        scene = synth.scene_from_trajectory(t, x, y, h, base=scene)
    if scene.path == "arrays" and scene.path_time_s is None:
        from fishtrack.errors import UsageError

        raise UsageError(f"synth preset '{preset}' needs a trajectory: give --set trajectory=SIM.csv "
                         "(from `fishtrack simulate`)")
    return synth.validate_scene(scene)


def run_synth(out, *, preset: str = "straight", seed: int = 0, options=(), bias=None) -> Path:
    """Render a synthetic video and its exact truth: OUT, OUT.truth.csv, OUT.truth.json.

    Parameters
    ----------
    out : str or Path
        The video, ``.avi`` (codec from the scene, MJPG by default) or ``.mp4`` (mp4v).
    preset : str
        A key of `fishtrack.synth.PRESETS`.
    seed : int
        Seed of the `numpy.random.Generator` behind every random nuisance.
    options : list of str
        ``KEY=VALUE`` overrides of `fishtrack.synth.SynthScene` fields.
    bias : float, optional
        Tail bias B (overrides the scene's).
    """
    import numpy as np

    from fishtrack import synth
    from fishtrack.errors import UsageError
    from fishtrack.io.tables import write_csv, write_json
    from fishtrack.io.video import write_video

    video_path, truth_csv, truth_json = synth_outputs(out)
    suffix = video_path.suffix.lower()
    if suffix not in (".avi", ".mp4", ".mkv", ".mov"):
        raise UsageError(f"synth output '{video_path}': expected a .avi or .mp4 file name, but got '{suffix}'")
    scene = synth_scene(preset, options=options, bias=bias)
    codec = scene.codec.lower()
    if suffix == ".mp4" and codec == "mjpg":
        codec = "mp4v"
    truth_df = synth.truth(scene)
    summary = synth.truth_summary(scene)
    rng = np.random.default_rng(seed)
    write_video(video_path, (frame for _, frame in synth.render(scene, rng=rng)), fps=scene.fps, codec=codec)
    write_csv(truth_df, truth_csv)
    write_json({"preset": preset, "seed": seed, "video": video_path.name, "codec": codec,
                "truth": summary, "scene": synth.scene_to_dict(scene)}, truth_json)
    return video_path


# == track (automatic points) ============================================================
def run_track(video, *, out_dir, selection: SelectionConfig = SelectionConfig(),
              calibration: CalibrationConfig = CalibrationConfig(), progress: bool = False):
    raise NotImplementedError("track: not built yet")


# == pick (manual points) ==================================================================
def run_pick(video, *, points_path, selection: SelectionConfig = SelectionConfig(), port: int = 0,
             open_browser: bool = True):
    """Open a picking session and bind its local server (127.0.0.1), not serving yet.

    Returns a `fishtrack.picker.server.PickerServer`: ``.url`` (with the session token),
    ``.serve()`` blocks until Ctrl-C (opening the browser first when `open_browser`),
    ``.close()``. Raises `PointsError` for a points file of another video or selection
    (refused, never merged), `OutputError` when the points file cannot be written.
    """
    from fishtrack.picker.server import start_picker

    if port and not 0 < int(port) < 65536:
        from fishtrack.errors import UsageError

        raise UsageError(f"--port must be between 1 and 65535, but got {port}")
    server = start_picker(video, points_path, selection=selection, port=port)
    server.open_browser = bool(open_browser)
    return server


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


def run_report(trial_dirs, *, out, failures=None) -> Path:
    """Multi-trial summary: ``out`` (HTML), its table as CSV beside it, the trajectories figure.

    Trial folders with an ``error.txt`` (or no ``summary.json``) are listed as failed;
    `failures` adds ``(name, message)`` pairs (e.g. from a batch run).
    """
    from fishtrack.report import write_summary_report

    return write_summary_report(trial_dirs, out, failures=failures)
