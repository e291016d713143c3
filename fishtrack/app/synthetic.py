"""``fishtrack synth``: a synthetic video of a scene and its exact truth.

The 'from-model' preset joins two stages, which is why it lives here: the swimmer
model's trajectory and tail deflections (`fishtrack.model`) drive the renderer
(`fishtrack.synth.scene`).
"""
from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fishtrack import model
from fishtrack.errors import OutputError, UsageError
from fishtrack.io.tables import read_csv_file, write_csv, write_json
from fishtrack.model.params_file import read_model_params
from fishtrack.synth import scene as synth
from fishtrack.video.reader import write_image, write_video


def synth_outputs(out) -> tuple[Path, Path, Path]:
    """(video, truth CSV, truth JSON) paths: ``c.avi`` -> ``c.truth.csv``, ``c.truth.json``."""
    out = Path(out)
    return out, out.with_name(out.stem + ".truth.csv"), out.with_name(out.stem + ".truth.json")


def _read_trajectory_csv(path):
    """A SIM.csv-like trajectory (time_s, x_m, y_m, heading_rad[, bias]) as float arrays."""
    df = read_csv_file(path, what="trajectory CSV (from `fishtrack simulate`)")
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
    """The `SynthScene` for a preset, ``--set KEY=VALUE`` options and ``--bias``.

    Preset 'from-model' takes its trajectory from ``--set trajectory=SIM.csv`` or, without
    one, from `fishtrack.model.simulate`; either way the tail's deflections (H1, H2) and
    beat frequency are the model's for the bias, unless ``h1_m``/``h2_m`` are set.
    """
    scene = synth.parse_options(options, synth.get_preset(preset))
    if bias is not None:
        scene = dataclasses.replace(scene, bias=float(bias))
    if scene.trajectory is not None:
        t, x, y, h, sim_bias = _read_trajectory_csv(scene.trajectory)
        scene = synth.scene_from_trajectory(t, x, y, h, base=scene)
        if preset == "from-model" and scene.h1_m is None:
            # the tail beats as the model's would at the trajectory's bias (its `bias`
            # column, unless --bias is given)
            if bias is None and sim_bias is not None and np.isfinite(sim_bias).any():
                scene = dataclasses.replace(scene, bias=float(sim_bias[np.isfinite(sim_bias)][0]))
            scene = _model_tail(scene)
    if scene.path == "arrays" and scene.path_time_s is None:
        if preset != "from-model":
            raise UsageError(f"synth preset '{preset}' with path=arrays needs a trajectory: give "
                             "--set trajectory=SIM.csv (from `fishtrack simulate`)")
        scene = _synth_from_model(scene)
    return synth.validate_scene(scene)


def _synth_from_model(scene):
    """'from-model': the model's trajectory and its tail deflections (Eq. 2.9 / Table 5.1).

    The model's (x, y) is put on the scene's reference point, the ``mid`` keypoint, which
    is what the comparison measures; the tail's peak excursions are the model's
    ``bias_to_deflections`` (or the scene's ``h1_m``/``h2_m``) and the beat frequency the
    model's ``tail_beat_hz``.
    """
    params = model.ModelParams() if scene.model_params is None else read_model_params(scene.model_params)
    duration_s = (scene.n_frames - 1) / scene.fps
    kwargs = dict(h1_m=scene.h1_m, h2_m=scene.h2_m) if scene.h1_m is not None else dict(bias=scene.bias)
    sim = model.simulate(params, duration_s=duration_s, heading0_deg=scene.heading0_deg,
                         output_hz=max(4 * scene.fps, 50.0), **kwargs)
    scene = synth.scene_from_trajectory(sim["time_s"], sim["x_m"], sim["y_m"], sim["heading_rad"], base=scene)
    return _model_tail(scene, params)


def _model_tail(scene, params=None):
    """The scene with the model's tail deflections for its bias and the model's beat rate."""
    if params is None:
        params = model.ModelParams() if scene.model_params is None else read_model_params(scene.model_params)
    if scene.h1_m is None:
        h_low, h_high = model.bias_to_deflections(scene.bias, params)
        h1_m, h2_m = -h_low, h_high
    else:
        h1_m, h2_m = scene.h1_m, scene.h2_m
    return synth.validate_scene(dataclasses.replace(scene, h1_m=float(h1_m), h2_m=float(h2_m),
                                                    tail_beat_hz=float(params.tail_beat_hz)))


def _write_image_folder(folder: Path, frames, ext: str) -> None:
    """Frames as ``frame_00000.jpg`` ... in `folder`, written in a hidden folder beside it
    and renamed when complete (an interrupted run leaves no half-written folder)."""
    tmp = folder.with_name(f".{folder.name}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        for k, frame in enumerate(frames):
            write_image(tmp / f"frame_{k:05d}{ext}", frame)
        if folder.exists():
            folder.rmdir()  # empty (checked)
        os.replace(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_synth(out, *, preset: str = "straight", seed: int = 0, options=(), bias=None,
              progress: bool = False) -> Path:
    """Render a synthetic video and its exact truth: OUT, OUT.truth.csv, OUT.truth.json.

    Parameters
    ----------
    out : str or Path
        The video, ``.avi`` (codec from the scene, MJPG by default) or ``.mp4`` (mp4v);
        or a name without a suffix: a new folder of numbered stills (``frame_00000.jpg``,
        ...; JPEG for the MJPG codec, else PNG), for preset 'sparse-stills' and the like
        (track them with ``--fps`` the scene's rate).
    preset : str
        A key of `fishtrack.synth.scene.PRESETS`.
    seed : int
        Seed of the `numpy.random.Generator` behind every random nuisance.
    options : list of str
        ``KEY=VALUE`` overrides of `fishtrack.synth.scene.SynthScene` fields.
    bias : float, optional
        Tail bias B (overrides the scene's).
    progress : bool
        Show a tqdm bar (the CLI sets it on a terminal).
    """
    video_path, truth_csv, truth_json = synth_outputs(out)
    suffix = video_path.suffix.lower()
    if video_path.is_dir() and (suffix or any(video_path.iterdir())):
        raise UsageError(f"synth output '{video_path}' is a directory; expected a video file name (OUT.avi), "
                         f"or a new (or empty) folder for numbered stills")
    if not suffix and video_path.exists() and not video_path.is_dir():
        raise UsageError(f"synth output '{video_path}' exists and is a file; expected a video file name (OUT.avi), "
                         f"or a new folder for numbered stills")
    if suffix not in (".avi", ".mp4", ".mkv", ".mov", ""):
        raise UsageError(f"synth output '{video_path}': expected a .avi, .mp4, .mkv or .mov file name, but got "
                         f"'{suffix}' (or a name without a suffix: a new folder of numbered stills)")
    scene = synth_scene(preset, options=options, bias=bias)
    try:  # before rendering, so a bad folder fails fast
        video_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder '{video_path.parent}': "
                          f"{exc.strerror or type(exc).__name__}") from None
    codec = scene.codec.lower()
    if suffix == ".mp4" and codec == "mjpg":
        codec = "mp4v"
    truth_df = synth.truth(scene)
    summary = synth.truth_summary(scene)
    rng = np.random.default_rng(seed)
    frames = (frame for _, frame in synth.render(scene, rng=rng))
    if progress:
        frames = tqdm(frames, desc="synth", unit="frame", total=scene.n_frames, leave=False)
    if suffix:
        write_video(video_path, frames, fps=scene.fps, codec=codec)
    else:
        codec = "jpeg" if codec == "mjpg" else "png"
        _write_image_folder(video_path, frames, ".jpg" if codec == "jpeg" else ".png")
    write_csv(truth_df, truth_csv)
    extra = {}
    if scene.interlace != "none":
        # per-field truth, for `--field top|bottom` analysis of interlaced video
        for field in ("top", "bottom"):
            path = truth_csv.with_name(f"{video_path.stem}.truth_{field}.csv")
            write_csv(synth.truth(scene, field=field), path)
            extra[f"truth_{field}_csv"] = path.name
    write_json({"preset": preset, "seed": seed, "video": video_path.name, "codec": codec, **extra,
                "truth": summary, "scene": synth.scene_to_dict(scene)}, truth_json)
    return video_path
