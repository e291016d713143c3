"""The one orchestrator: wires the pure stages to files. The CLI and notebooks call it.

Data flow, one direction only::

    video -> frames -> (LoG edges, segmentation) -> points (auto | manual)
      -> calibration -> kinematics -> model simulation -> comparison -> report

Every ``run_*`` function here is what one CLI subcommand does.
"""
from __future__ import annotations

from pathlib import Path

from fishtrack.config import CalibrationConfig, SelectionConfig
from fishtrack.version import provenance
from fishtrack.video.reader import VideoInfo, open_video


# == info =============================================================================
def run_info(video, *, fps=None, field=None) -> VideoInfo:
    """`VideoInfo` of a video or image sequence, its frame count found by decoding."""
    with open_video(video, fps=fps, field=field) as v:
        return v.info(exact=True)


# == edges (LoG) ========================================================================
def run_edges(video, *, frame_idx: int, out, sigma: float = 2.0, threshold=None, fps=None,
              trajectory_map: bool = False, selection: SelectionConfig | None = None,
              field: str | None = None) -> Path:
    """MATLAB ``edge(I, 'log')`` of one frame, or the 2007 trajectory map, as a PNG.

    One frame: edges white (255) on black (0). The 2007 script displayed
    ``imshow(~BW1)``, black on white; invert the PNG to compare.
    Trajectory map (``trajectory_map=True``): the per-pixel count of edge frames over
    the selection (the script's ``imlincomb`` sum), scaled so the largest count is 255.
    """
    import numpy as np

    from fishtrack.errors import UsageError, VideoError
    from fishtrack.legacy import edges as edges_mod
    from fishtrack.video.reader import rgb_to_gray, write_image

    sigma = edges_mod._check_sigma(sigma)
    with open_video(video, fps=fps if selection is None or selection.fps is None else selection.fps,
                    field=field) as v:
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
    """A SIM.csv-like trajectory (time_s, x_m, y_m, heading_rad[, bias]) as float arrays."""
    from fishtrack.errors import UsageError
    from fishtrack.io.tables import read_csv_file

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
    import dataclasses

    import numpy as np

    from fishtrack.synth import scene as synth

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
            from fishtrack.errors import UsageError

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
    from fishtrack import model
    from fishtrack.model.params_file import read_model_params
    from fishtrack.synth import scene as synth

    params = model.ModelParams() if scene.model_params is None else read_model_params(scene.model_params)
    duration_s = (scene.n_frames - 1) / scene.fps
    kwargs = dict(h1_m=scene.h1_m, h2_m=scene.h2_m) if scene.h1_m is not None else dict(bias=scene.bias)
    sim = model.simulate(params, duration_s=duration_s, heading0_deg=scene.heading0_deg,
                         output_hz=max(4 * scene.fps, 50.0), **kwargs)
    scene = synth.scene_from_trajectory(sim["time_s"], sim["x_m"], sim["y_m"], sim["heading_rad"], base=scene)
    return _model_tail(scene, params)


def _model_tail(scene, params=None):
    """The scene with the model's tail deflections for its bias and the model's beat rate."""
    import dataclasses

    from fishtrack import model
    from fishtrack.model.params_file import read_model_params
    from fishtrack.synth import scene as synth

    if params is None:
        params = model.ModelParams() if scene.model_params is None else read_model_params(scene.model_params)
    if scene.h1_m is None:
        h_low, h_high = model.bias_to_deflections(scene.bias, params)
        h1_m, h2_m = -h_low, h_high
    else:
        h1_m, h2_m = scene.h1_m, scene.h2_m
    return synth.validate_scene(dataclasses.replace(scene, h1_m=float(h1_m), h2_m=float(h2_m),
                                                    tail_beat_hz=float(params.tail_beat_hz)))


def run_synth(out, *, preset: str = "straight", seed: int = 0, options=(), bias=None,
              progress: bool = False) -> Path:
    """Render a synthetic video and its exact truth: OUT, OUT.truth.csv, OUT.truth.json.

    Parameters
    ----------
    out : str or Path
        The video, ``.avi`` (codec from the scene, MJPG by default) or ``.mp4`` (mp4v).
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
    import numpy as np

    from fishtrack.errors import UsageError
    from fishtrack.io.tables import write_csv, write_json
    from fishtrack.synth import scene as synth
    from fishtrack.video.reader import write_video

    video_path, truth_csv, truth_json = synth_outputs(out)
    if video_path.is_dir():
        raise UsageError(f"synth output '{video_path}' is a directory; expected a video file name (OUT.avi)")
    suffix = video_path.suffix.lower()
    if suffix not in (".avi", ".mp4", ".mkv", ".mov"):
        raise UsageError(f"synth output '{video_path}': expected a .avi, .mp4, .mkv or .mov file name, "
                         f"but got '{suffix}'")
    scene = synth_scene(preset, options=options, bias=bias)
    try:  # before rendering, so a bad folder fails fast
        video_path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from fishtrack.errors import OutputError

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
        from tqdm import tqdm

        frames = tqdm(frames, desc="synth", unit="frame", total=scene.n_frames, leave=False)
    write_video(video_path, frames, fps=scene.fps, codec=codec)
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


# == track (automatic points) ============================================================
def track_points(video_path, *, selection: SelectionConfig = SelectionConfig(), progress: bool = False,
                 config=None, field: str | None = None, diagnostics: dict | None = None, workers: int = 1):
    """Automatic head / mid / tail points of the selected frames of a video.

    Streams the video once (`fishtrack.points.tracker.detect_points`); memory does not grow
    with the clip's length.

    Parameters
    ----------
    video_path : str or Path
        Video file, folder of numbered images or glob.
    selection : SelectionConfig
        ``start/end/step`` (end inclusive) and ``fps`` (overrides the container's rate).
    progress : bool
        Show a tqdm bar (the CLI sets it on a terminal).
    config : TrackConfig, optional
    field : {None, 'top', 'bottom'}
        Track one field of interlaced video (y in field rows).
    diagnostics : dict, optional
        Filled with what the tracker did (background method, polarity, frames missing),
        and ``decoded``: 'grey, JPEG luma' or 'grey' when grey footage stored as RGB was
        decoded to one channel (`fishtrack.video.reader.Video` with ``grey``), else 'as stored'.
    workers : int
        Processes. With more than one (and a selection of at least
        ``workers * _MIN_CHUNK_FRAMES`` frames, background mode 'clip', 8-bit video),
        the selected frames are split into `workers` contiguous chunks, each tracked in
        its own process from its own start frame (frame-exact decoding, never a seek),
        with the one background model of the clip; see `_track_chunked`. 1 (default)
        is the single-process path.

    Returns
    -------
    DataFrame with the points.csv columns, one row per selected frame.
    """
    import warnings

    import numpy as np

    from fishtrack.config import TrackConfig
    from fishtrack.errors import UsageError, VideoError
    from fishtrack.points.segment import looks_colour
    from fishtrack.points.tracker import detect_points

    config = config if config is not None else TrackConfig()
    workers = 1 if workers is None else int(workers)
    if workers < 1:
        raise UsageError(f"Invalid --workers {workers}. Must be >= 1")
    if config.background not in ("clip", "warmup"):
        raise UsageError(f"Invalid background mode '{config.background}'. Must be one of: clip, warmup")
    kwargs = {"field": field} if field is not None else {}
    background_frames = None
    grid = ()
    pick = []
    with open_video(video_path, fps=selection.fps, **kwargs) as v:
        if config.background == "clip":
            # frames sampled across the selection (positions need not be exact: the
            # container's count is enough; a short stream just gives fewer samples)
            n_est = v.info(exact=False).n_frames
            start = int(selection.start or 0)
            end = n_est - 1 if selection.end is None else min(int(selection.end), n_est - 1)
            step = int(selection.step or 1)
            if n_est > 0 and end >= start:
                grid = np.arange(start, end + 1, step)
                k = max(1, int(config.background_samples))
                pick = np.unique(grid[np.linspace(0, len(grid) - 1, min(k, len(grid))).round().astype(int)])
                pick = pick.tolist()
        # grey footage stored as RGB is decoded grey, as the background model would judge
        # it (`looks_colour`): an MJPG from its JPEG luma alone, 2.5x faster, judged on 5
        # colour samples (a seek through the colour decoder costs several decodes; the grey
        # samples are then read in order, the skipped packets undecoded); any other video on
        # all its samples
        jpeg = v.kind == "video" and v.info(exact=False).codec.upper() == "MJPG"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                probe = (v.sample_frames(pick[::max(1, len(pick) // 5)] if jpeg else pick) if pick
                         else [v.read_frame(int(selection.start or 0))])
            except VideoError:  # a start past the end: reading the frames says so
                probe = []
        grey = (bool(probe) and probe[0].ndim == 3 and probe[0].dtype == np.uint8
                and not looks_colour(np.stack(probe)))
        if pick and not jpeg and probe:
            background_frames = np.stack([np.ascontiguousarray(f[..., 1]) for f in probe] if grey else probe)
    if grey:
        kwargs["grey"] = True
    with open_video(video_path, fps=selection.fps, **kwargs) as v:
        if diagnostics is not None:
            diagnostics["decoded"] = "grey, JPEG luma" if v.jpeg_luma else "grey" if grey else "as stored"
        if pick and jpeg:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                background_frames = v.sample_frames(pick)
            background_frames = np.stack(background_frames) if background_frames else None
        if (workers > 1 and background_frames is not None and background_frames.dtype == np.uint8
                and len(grid) >= workers * _MIN_CHUNK_FRAMES):
            points = _track_chunked(video_path, grid=grid, selection=selection, config=config, kwargs=kwargs,
                                    background_frames=background_frames, workers=workers, diagnostics=diagnostics)
            if points is not None:
                return points
        frames = v.iter_frames(start=selection.start, end=selection.end, step=selection.step)
        if progress:
            from tqdm import tqdm

            frames = tqdm(frames, desc="track", unit="frame", leave=False)
        return detect_points(frames, config=config, fps=v.fps, diagnostics=diagnostics,
                             background_frames=background_frames)


_MIN_CHUNK_FRAMES = 200  # shorter chunks do not pay for the extra processes and warm-up
_CHUNK_WARMUP_FRAMES = 50  # frames tracked before a chunk's first frame and dropped


def _track_chunk(video_path, kwargs, fps, warm_start, first, end, step, background, config, frame_shape):
    """One chunk in a worker process: per-frame measurements of frames ``first..end``.

    Decoding starts at `warm_start` (frame-exact: `Video.iter_frames` decodes in order
    from the stream's start, never seeking by timestamp); the frames before `first` only
    warm the tracker's running state (expected size, search window, velocity) up.
    """
    import warnings

    from fishtrack.points.tracker import _as_uint8, observe_frames

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with open_video(video_path, fps=fps, **kwargs) as v:
            frames = _as_uint8(v.iter_frames(start=warm_start, end=end, step=step))
            obs, n_border = observe_frames(frames, background, config, frame_shape, keep_from=first)
    return obs.trimmed(), n_border, [str(w.message) for w in caught]


def _track_chunked(video_path, *, grid, selection, config, kwargs, background_frames, workers, diagnostics):
    """`track_points` over `workers` contiguous chunks in parallel processes.

    The background is estimated once, here, from the clip-wide samples and sent to every
    chunk. Each chunk returns its per-frame measurements (midline ends, shape evidence,
    lengths...), and the clip-wide decisions -- implausible lengths against the clip's
    median, and head-tail identity by one Viterbi pass (`resolve_head_tail`) -- are
    taken once over the joined chunks, exactly as in one process: no seam can flip the
    identity. A chunk's first frames differ from the one-process run only through the
    tracker's running state, which is warmed up over the `_CHUNK_WARMUP_FRAMES` frames
    before the seam, and through the slow selective background update
    (``TrackConfig.background_update_every``), which each chunk restarts from the clip's
    background (with updates off, or under camera-shift registration, chunks give the
    one-process result exactly).

    Returns None (the caller then runs one process) when the chunks do not join up into
    the expected frames, e.g. a truncated file whose container claims more frames.
    """
    import concurrent.futures
    import multiprocessing
    import warnings

    import numpy as np

    from fishtrack.points.segment import estimate_background
    from fishtrack.points.tracker import Observations, points_from_observations

    bg = estimate_background(np.asarray(background_frames), inpaint_static=config.inpaint_static,
                             register=config.register)
    frame_shape = background_frames.shape[1:]
    step = int(selection.step or 1)
    chunks = [c for c in np.array_split(np.asarray(grid), workers) if len(c)]
    jobs = []
    for k, c in enumerate(chunks):
        first = int(c[0])
        warm_start = max(int(grid[0]), first - _CHUNK_WARMUP_FRAMES * step)
        end = int(c[-1]) if k < len(chunks) - 1 else selection.end
        jobs.append((video_path, kwargs, selection.fps, warm_start, first, end, step, bg, config, frame_shape))
    try:
        ctx = multiprocessing.get_context("fork")
        with concurrent.futures.ProcessPoolExecutor(max_workers=len(jobs), mp_context=ctx) as pool:
            results = list(pool.map(_track_chunk, *zip(*jobs)))
    except Exception:  # noqa: BLE001 - any failure of the parallel path: the one-process path decides
        return None
    parts, n_border, messages = [], 0, []
    for k, (o, nb, msg) in enumerate(results):
        if k < len(chunks) - 1 and not np.array_equal(o.frames, chunks[k]):
            return None
        parts.append(o)
        n_border += nb
        messages += msg
    obs = Observations.concatenate(parts)
    if not len(obs) or not np.array_equal(obs.frames, int(grid[0]) + step * np.arange(len(obs))):
        return None
    for m in dict.fromkeys(messages):
        warnings.warn(m)
    with open_video(video_path, fps=selection.fps, **kwargs) as v:
        fps = v.fps
    diag = diagnostics if diagnostics is not None else {}
    diag["workers"] = len(jobs)
    return points_from_observations(obs, background=bg, config=config, fps=fps, n_border=n_border,
                                    diagnostics=diag)


def run_track(video, *, out_dir, selection: SelectionConfig = SelectionConfig(),
              calibration: CalibrationConfig = CalibrationConfig(), progress: bool = False, config=None,
              workers: int = 1):
    """`fishtrack track`: write OUT/points.csv (and OUT/track.json with diagnostics).

    Returns the path of points.csv. Frames without a fish are rows of NaN points with
    quality 0; their count is in track.json (``n_frames_missing``).
    """
    import dataclasses
    import warnings

    from fishtrack.config import TrackConfig, config_to_dict
    from fishtrack.io.tables import write_json, write_points_csv

    out_dir = Path(out_dir)
    config = config if config is not None else TrackConfig()
    diagnostics: dict = {}
    points = track_points(video, selection=selection, progress=progress, config=config,
                          field=calibration.field, diagnostics=diagnostics, workers=workers)
    info = {"video": str(video), "tracker": diagnostics, "track_config": config_to_dict(config),
            "selection": config_to_dict(selection), **provenance()}
    try:
        from fishtrack.kinematics.calibration import compute_calibration

        cal = compute_calibration(points, calibration, source=str(video))
        info["calibration"] = cal.to_dict() if hasattr(cal, "to_dict") else (
            dataclasses.asdict(cal) if dataclasses.is_dataclass(cal) else dict(cal))
    except ImportError:
        pass
    except Exception as exc:  # calibration is a summary here; the points stand on their own
        warnings.warn(f"'{video}': calibration could not be computed from the tracked points: {exc}")
    path = write_points_csv(points, out_dir / "points.csv")
    write_json(info, out_dir / "track.json")
    if diagnostics.get("n_frames_missing"):
        warnings.warn(f"'{video}': no fish found in {diagnostics['n_frames_missing']} of "
                      f"{diagnostics['n_frames']} frames (NaN points, quality 0)")
    return path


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
#: Files `run_analyze` writes into its output folder (besides the report).
ANALYZE_OUTPUTS = ("points.csv", "kinematics.csv", "summary.json", "legacy.json", "legacy_data.txt",
                   "points_dlc.csv")


def _analyze_read_points(points_path, bodypart_map):
    """A points file: fishtrack points.csv or a single-animal DeepLabCut CSV."""
    import warnings

    from fishtrack.io import dlc
    from fishtrack.io.tables import read_points_csv

    if dlc.is_dlc_csv(points_path):
        return dlc.read_dlc_csv(points_path, bodypart_map=bodypart_map), "deeplabcut"
    if bodypart_map:
        warnings.warn(f"--map applies to DeepLabCut files only; '{points_path}' is a fishtrack points CSV, "
                      f"so --map is ignored")
    return read_points_csv(points_path), "fishtrack"


def _analyze_select(points, selection: SelectionConfig, source):
    """Apply --start/--end/--step to the rows of a points file (0-based, end inclusive)."""
    from fishtrack.errors import PointsError, UsageError

    if selection.step is not None and selection.step < 1:
        raise UsageError(f"--step must be at least 1, but got {selection.step}")
    if selection.start is not None and selection.start < 0:
        raise UsageError(f"--start must be >= 0, but got {selection.start}")
    frames = points["frame"].to_numpy()
    start = selection.start or 0
    keep = frames >= start
    if selection.end is not None:
        keep &= frames <= selection.end
    if (selection.step or 1) > 1:
        keep &= (frames - start) % selection.step == 0
    if not keep.any():
        raise PointsError(f"'{source}': no frame in the selection --start {start} --end {selection.end} "
                          f"--step {selection.step} (the file has frames {int(frames.min())} to {int(frames.max())})")
    return points.loc[keep].reset_index(drop=True)


def _analyze_model_params(params_path):
    """Model parameters from a TOML file (MODEL's reader), or None for Appendix A's."""
    if params_path is None:
        return None
    from fishtrack.model.params_file import read_model_params

    return read_model_params(params_path)


def _heading_error_summary(kinematics, heading_ref_deg: float) -> dict:
    """Wrapped heading error against a reference (Eq. 3.1, the short way round), in degrees."""
    import numpy as np

    heading = kinematics["heading_rad"].to_numpy(float)
    error_rad = np.angle(np.exp(1j * (heading - np.radians(heading_ref_deg))))
    error_rad = error_rad[np.isfinite(error_rad)]
    if error_rad.size == 0:
        return {"heading_ref_deg": heading_ref_deg, "heading_error_rms_deg": float("nan"),
                "heading_error_final_deg": float("nan")}
    last_quarter = error_rad[-max(1, error_rad.size // 4):]
    return {"heading_ref_deg": heading_ref_deg,
            "heading_error_rms_deg": float(np.degrees(np.sqrt(np.mean(error_rad ** 2)))),
            "heading_error_final_deg": float(np.degrees(np.mean(last_quarter)))}


def run_analyze(video=None, *, out_dir, points_path=None, selection: SelectionConfig = SelectionConfig(),  # noqa: C901
                calibration: CalibrationConfig = CalibrationConfig(), bias=None, h1_m=None, h2_m=None,
                params_path=None, make_report: bool = True, self_contained: bool = False,
                smoothing: str = "auto", lateral_method: str = "path", bodypart_map=None,
                trial_name=None, progress: bool = False, kinematics_config=None,
                heading_ref_deg=None, workers: int = 1) -> Path:
    """Points -> calibration -> kinematics (+ legacy numbers, model comparison) -> files + report.

    Points come from `points_path` (fishtrack points.csv or a single-animal DeepLabCut
    CSV, bodyparts by name or `bodypart_map`) or, without it, from tracking `video`
    (`track_points`). Without a video, ``selection.fps`` is required. Everything is
    computed and checked before the first file is written, and every file is written
    atomically, so a bad input leaves `out_dir` as it was.

    Writes into `out_dir`: ``points.csv``, ``kinematics.csv``, ``summary.json``,
    ``legacy.json``, ``legacy_data.txt`` (the 2007 script's data file, 8 columns),
    ``points_dlc.csv`` (DeepLabCut layout) and, unless ``make_report=False``,
    ``report.html`` with ``figures/``. Returns `out_dir`.

    ``heading_ref_deg`` (a closed-loop trial's reference heading, world degrees CCW from
    +x) adds ``heading_ref_deg``, ``heading_error_rms_deg`` and
    ``heading_error_final_deg`` (the wrapped error, Eq. 3.1, RMS over the trial and mean
    over its last quarter; heading minus reference, + = left of it) to the summary, and
    the heading-vs-reference figure.
    """
    import math
    import warnings

    import numpy as np

    from fishtrack.config import KinematicsConfig, config_to_dict
    from fishtrack.errors import FishtrackError, PointsError, UsageError
    from fishtrack.io import dlc
    from fishtrack.io.tables import write_csv, write_json, write_text
    from fishtrack.kinematics import analysis as kin_mod
    from fishtrack.kinematics import calibration as calibrate
    from fishtrack.legacy import script as legacy_mod
    from fishtrack.schema import KINEMATICS_COLUMNS, POINT_COLUMNS, SUMMARY_KEYS

    out_dir = Path(out_dir)
    if video is None and points_path is None:
        raise UsageError("analyze needs a VIDEO, or --points FILE (with --fps and a calibration)")
    if smoothing not in kin_mod.SMOOTHING_METHODS:
        raise UsageError(f"invalid --smoothing {smoothing!r}; must be one of {list(kin_mod.SMOOTHING_METHODS)}")
    if lateral_method not in kin_mod.LATERAL_METHODS:
        raise UsageError(f"invalid --lateral {lateral_method!r}; must be one of {list(kin_mod.LATERAL_METHODS)}")
    if (h1_m is None) != (h2_m is None):
        raise UsageError("--h1 and --h2 go together; give both")
    if bias is not None and h1_m is not None:
        raise UsageError("give either --bias or --h1/--h2, not both")
    if selection.fps is not None and not (math.isfinite(selection.fps) and selection.fps > 0):
        raise UsageError(f"--fps must be a positive number, but got {selection.fps}")
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out '{out_dir}' is a file; expected a folder")
    kin_config = kinematics_config or KinematicsConfig(smoothing=smoothing, lateral_method=lateral_method)
    params = _analyze_model_params(params_path) if (bias is not None or h1_m is not None) else None

    # -- inputs ---------------------------------------------------------------------------
    video_info = None
    track_diagnostics: dict = {}
    fps = selection.fps
    if video is not None:
        field_kw = {"field": calibration.field} if calibration.field else {}
        with open_video(video, fps=selection.fps, **field_kw) as v:
            video_info = v.info(exact=False)
        if fps is None:
            fps = video_info.fps
    if fps is None or not (math.isfinite(fps) and fps > 0):
        if video is None:
            raise UsageError(f"analyze --points '{points_path}' without a VIDEO needs --fps (the frame rate "
                             f"of the points' frames)")
        raise UsageError(f"'{video}' has no frame rate; give --fps")
    if points_path is not None:
        points, points_format = _analyze_read_points(points_path, bodypart_map)
        source = str(points_path)
        points = _analyze_select(points, selection, source)
    else:
        if "track_points" not in globals():
            raise FishtrackError("automatic tracking is not available in this version; give --points FILE")
        field_kw = {"field": calibration.field} if calibration.field else {}
        points = track_points(video, selection=selection, progress=progress, workers=workers,  # noqa: F821
                              diagnostics=track_diagnostics, **field_kw)
        points_format = "tracked"
        source = str(video)
    points = points.copy()
    time_from_frames = points["frame"].to_numpy(float) / fps
    given = points["time_s"].to_numpy(float)
    both = np.isfinite(given)
    if both.any() and np.max(np.abs(given[both] - time_from_frames[both])) > 0.5 / fps:
        warnings.warn(f"'{source}': its time_s disagrees with frame / fps at {fps:g} frames/s; "
                      f"using frame / fps")
    points["time_s"] = time_from_frames

    # -- analysis (nothing is written until all of it has worked) -----------------------------------
    cal = calibrate.compute_calibration(points, calibration, source=source)
    world = calibrate.points_to_world(points, cal)
    kin_df, kin_summary = kin_mod.compute_kinematics(world, fps=fps, body_length_m=calibration.body_length_m,
                                                     config=kin_config, source=source)
    step = int(kin_summary.get("frame_step", selection.step or 1))
    legacy_scale = None if calibration.method == "body-width" else cal.px_per_m
    try:
        legacy = legacy_mod.compute_legacy(points, fps=fps, step=step, body_width_m=calibration.body_width_m,
                                           scale_px_per_m=legacy_scale, source=source)
    except PointsError as exc:
        if legacy_scale is None and "scaleFactor" in str(exc):
            legacy = legacy_mod.compute_legacy(points, fps=fps, step=step, body_width_m=calibration.body_width_m,
                                               scale_px_per_m=cal.px_per_m, source=source)
            legacy["scaleFactor_source"] = "fishtrack calibration (no width in the first frame)"
        else:
            warnings.warn(f"legacy (2007 script) numbers not computed: {exc}")
            legacy = {"error": str(exc)}
    legacy_text = legacy_mod.format_legacy_data(legacy) if "dataM" in legacy else ""

    comparison = None
    model_summary = {}
    if bias is not None or h1_m is not None:
        try:
            from fishtrack.model import compare as compare_mod
        except ImportError:
            warnings.warn("the model comparison is not available in this version; skipped --bias / --h1 --h2")
        else:
            comparison = compare_mod.compare_with_model(kin_df, bias=bias, h1_m=h1_m, h2_m=h2_m, params=params)
            model_summary = dict(getattr(comparison, "summary", {}) or {})

    name = trial_name or Path(video if video is not None else points_path).stem
    config = {
        "selection": config_to_dict(selection),
        "calibration": config_to_dict(calibration),
        "kinematics": config_to_dict(kin_config),
        "model": {"bias": bias, "h1_m": h1_m, "h2_m": h2_m,
                  "params_path": str(params_path) if params_path is not None else None},
        "make_report": make_report,
        "heading_ref_deg": heading_ref_deg,
    }
    summary = {key: kin_summary.get(key, math.nan) for key in SUMMARY_KEYS}
    if heading_ref_deg is not None:
        summary.update(_heading_error_summary(kin_df, float(heading_ref_deg)))
    summary["px_per_m"] = cal.px_per_m
    summary.update({k: v for k, v in kin_summary.items() if k not in summary})
    summary.update(model_summary)
    if points_format == "tracked":  # processes that tracked the points (chunks of --workers)
        summary["track_workers"] = int(track_diagnostics.get("workers", 1))
    summary.update({
        "trial_name": name,
        "calibration": cal.to_dict(),
        "px_per_m_spread": cal.px_per_m_spread,
        "legacy_turnRad": legacy.get("turnRad", math.nan),
        "legacy_totalDist_m": legacy.get("totalDist", math.nan),
        "inputs": {"video": str(video) if video is not None else None,
                   "points": str(points_path) if points_path is not None else None,
                   "points_format": points_format},
        "video_info": video_info.to_dict() if video_info is not None else None,
        "config": config,
        **provenance(),
        "outputs": list(ANALYZE_OUTPUTS),
    })
    if comparison is not None:
        summary["model"] = model_summary
    points_out = points[list(POINT_COLUMNS)]
    dlc_text = dlc.format_dlc_csv(points_out)
    legacy_json = dict(legacy)
    legacy_json["notes"] = legacy_mod.__doc__.split("\n\n")[0].replace("\n", " ")

    # -- outputs ---------------------------------------------------------------------------------------
    write_csv(points_out, out_dir / "points.csv")
    ordered = list(KINEMATICS_COLUMNS) + [c for c in kin_df.columns if c not in KINEMATICS_COLUMNS]
    write_csv(kin_df[ordered], out_dir / "kinematics.csv", float_format="%.9g")
    write_json(legacy_json, out_dir / "legacy.json")
    write_text(legacy_text, out_dir / "legacy_data.txt")
    write_text(dlc_text, out_dir / "points_dlc.csv")
    write_json(summary, out_dir / "summary.json")
    if make_report:
        try:
            from fishtrack.report import html as report
        except ImportError:
            warnings.warn("the report is not available in this version; skipped report.html")
        else:
            report.write_trial_report(out_dir, points=points_out, kinematics=kin_df[ordered], summary=summary,
                                      config=config, video_info=video_info, video_path=video,
                                      comparison=comparison, legacy=legacy, self_contained=self_contained)
    return out_dir


# == simulate / fit-model =====================================================================
def run_simulate(*, out, bias=None, h1_m=None, h2_m=None, duration_s=None, closed_loop=False,
                 heading_ref_deg=None, heading0_deg=0.0, sample_hz=None, params_path=None,
                 output_hz=50.0) -> Path:
    """Simulate the swimmer model and write SIM.csv (`schema.SIM_COLUMNS`).

    Defaults: 30 s, bias 0, compass at 0.25 Hz (the prototype's), Appendix A parameters
    (or `params_path`, a TOML file as written by ``fit-model``).
    """
    from fishtrack.io.tables import write_csv
    from fishtrack.model import ModelParams, simulate
    from fishtrack.model.params_file import read_model_params
    from fishtrack.model.simulate import DEFAULT_DURATION_S, DEFAULT_SAMPLE_HZ

    params = read_model_params(params_path) if params_path is not None else ModelParams()
    sim = simulate(params, duration_s=DEFAULT_DURATION_S if duration_s is None else duration_s,
                   bias=bias, h1_m=h1_m, h2_m=h2_m, closed_loop=closed_loop, heading_ref_deg=heading_ref_deg,
                   heading0_deg=heading0_deg, sample_hz=DEFAULT_SAMPLE_HZ if sample_hz is None else sample_hz,
                   output_hz=output_hz)
    return write_csv(sim, out, float_format="%.9g")


def _trial_model_inputs(summary: dict, name: str):
    """``(bias, h1_m, h2_m)`` of an analysed trial, from its summary.json (or its config)."""
    import math

    from fishtrack.errors import ModelError

    def num(v):
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None

    def find(keys, dicts):
        for d in dicts:
            for k in keys:
                v = num(d.get(k))
                if v is not None:
                    return v
        return None

    config = summary.get("config") if isinstance(summary.get("config"), dict) else {}
    nested = [config] + [v for v in config.values() if isinstance(v, dict)]
    if summary.get("model_input") == "h1h2":
        h1, h2 = num(summary.get("model_h1_m")), num(summary.get("model_h2_m"))
    else:
        h1, h2 = find(("h1_m", "h1"), nested), find(("h2_m", "h2"), nested)
    bias = find(("model_bias", "bias"), [summary] + nested)
    if h1 is not None and h2 is not None:
        return bias, h1, h2
    if bias is None:
        raise ModelError(f"trial '{name}': summary.json records no bias nor h1/h2; analyze it with --bias B "
                         f"(or --h1 M --h2 M) before fit-model")
    return bias, None, None


def run_fit_model(trial_dirs, *, out, params_path=None, factors=None, holdout=None):
    """Fit the model's correction factors to analysed trials; write MODEL.toml atomically.

    Each trial folder (from ``analyze --bias B`` or ``--h1/--h2``) gives its kinematics.csv
    and, from summary.json, its bias or deflections. `holdout` (folders) are judged
    only; without it every trial is judged by leave-one-out cross-validation.

    Returns
    -------
    compare.FitResult
        The fit (its factors, uncertainties and held-out errors); the file is at `out`.
    """
    from fishtrack.errors import ModelError
    from fishtrack.io.trials import read_trial_dir
    from fishtrack.model import ModelParams
    from fishtrack.model.compare import DEFAULT_FIT, Trial, fit_corrections
    from fishtrack.model.params_file import read_model_params, write_model_params

    params = read_model_params(params_path) if params_path is not None else ModelParams()
    dirs = list(trial_dirs) + [d for d in (holdout or []) if d not in list(trial_dirs)]
    trials, names = [], []
    for d in dirs:
        info = read_trial_dir(d)
        if info["error"] is not None or info["summary"] is None or info["kinematics"] is None:
            raise ModelError(f"trial '{d}': {info['error'] or 'no kinematics.csv'}; expected a folder written "
                             f"by 'fishtrack analyze'")
        name = str(d)
        bias, h1, h2 = _trial_model_inputs(info["summary"], name)
        trials.append(Trial(kinematics=info["kinematics"], bias=bias, h1_m=h1, h2_m=h2, name=name))
        names.append(name)
    hold = set(str(d) for d in (holdout or []))
    fit_on = [n for n in names if n not in hold] if hold else None
    result = fit_corrections(trials, params=params, factors=tuple(factors or DEFAULT_FIT), fit_on=fit_on)
    fit_info = {f"{k}": v for k, v in result.factors.items()}
    fit_info.update({f"{k}_std": v for k, v in result.std.items()})
    fit_info["fit_trials"] = list(result.fit_trials)
    fit_info["rms_residual_m"] = result.cost
    for n, v in result.train.items():
        fit_info[f"train_rms_error_pct {n}"] = v
    for n, v in result.heldout.items():
        fit_info[f"heldout_rms_error_pct {n}"] = v
    write_model_params(result.params, out, info={"fit": _toml_safe_keys(fit_info)},
                       header="fitted by 'fishtrack fit-model'; [fit] records the fit and is not read back")
    return result


def _toml_safe_keys(d: dict) -> dict:
    import re

    return {re.sub(r"[^A-Za-z0-9_-]", "_", k): v for k, v in d.items()}


# == batch / report ===========================================================================
def run_batch(videos, *, out_dir, workers: int = 1, scheduler=None, manifest=None, force=False,
              selection: SelectionConfig = SelectionConfig(), calibration: CalibrationConfig = CalibrationConfig(),
              progress: bool = False, timeout_s: float | None = None, memory_limit_mb: float | None = None,
              make_report: bool = True, _analyze=None) -> int:
    """Analyse every trial into ``out_dir/<trial>/`` as `run_analyze` does; return the number that failed.

    Trials come from `videos` and / or the `manifest` (CSV or TOML, see
    `fishtrack.app.manifest`), which sets per-trial start, end, step, fps, bias and body
    width over `selection` / `calibration`. Trials run in `workers` local processes, or
    on the Dask cluster at `scheduler`; complete, up-to-date trials are skipped unless
    `force`. Writes ``out_dir/batch.json`` (every trial's status, time and warnings),
    ``out_dir/failures.json`` (failed trials with their one-line errors) and the
    multi-trial ``out_dir/summary.html`` (+ ``summary.csv``). Each trial's warnings are
    re-issued as ``"trial 'NAME': ..."``, each failure (without `progress`, whose status
    lines show it) as ``"trial 'NAME' failed: ..."``, then one count of the failures.
    `_analyze` replaces `run_analyze` (tests).
    """
    import warnings

    from fishtrack.app import batch
    from fishtrack.app.manifest import read_manifest
    from fishtrack.errors import FishtrackError
    from fishtrack.io.tables import write_json

    entries = read_manifest(manifest) if manifest else []
    trials = batch.plan_trials(videos, manifest=entries, selection=selection, calibration=calibration)
    results = batch.run_trials(
        trials, out_dir, workers=workers, scheduler=scheduler, force=force,
        timeout_s=batch.DEFAULT_TIMEOUT_S if timeout_s is None else timeout_s,
        memory_limit_mb=memory_limit_mb, progress=progress, analyze=_analyze, make_report=make_report,
    )
    out_dir = Path(out_dir)
    for result in results:
        for message in result.warnings:
            warnings.warn(f"trial '{result.name}': {message}")
    failed = [r for r in results if r.status == "failed"]
    if not progress:  # (on a terminal the status lines said it already)
        for result in failed:
            warnings.warn(f"trial '{result.name}' failed: {result.error}")
    write_json({"fishtrack_batch": 1, "trials": [r.to_dict() for r in results]}, out_dir / "batch.json")
    write_json([{"trial": r.name, "video": r.video, "error": r.error} for r in failed], out_dir / "failures.json")
    ok_dirs = [r.trial_dir for r in results if r.status != "failed"]
    try:
        from fishtrack.report.html import write_summary_report
    except ImportError:
        warnings.warn("the multi-trial summary report is not available in this install; skipped summary.html")
    else:
        try:
            write_summary_report(ok_dirs, out_dir / "summary.html",
                                 failures=[(r.name, r.error) for r in failed])
        except FishtrackError as exc:
            warnings.warn(f"could not write the summary report '{out_dir / 'summary.html'}': {exc}")
            return len(failed) + 1
    if failed:
        warnings.warn(f"{len(failed)} of {len(results)} trials failed; they are listed in "
                      f"'{out_dir / 'failures.json'}' and '{out_dir / 'summary.html'}'")
    return len(failed)


def run_report(trial_dirs, *, out, failures=None) -> Path:
    """Multi-trial summary: ``out`` (HTML), its table as CSV beside it, the trajectories figure.

    Trial folders with an ``error.txt`` (or no ``summary.json``) are listed as failed;
    `failures` adds ``(name, message)`` pairs (e.g. from a batch run).
    """
    from fishtrack.report.html import write_summary_report

    return write_summary_report(trial_dirs, out, failures=failures)
