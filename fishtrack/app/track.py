"""``fishtrack track`` and ``fishtrack pick``: points of a video, found or clicked."""
from __future__ import annotations

import warnings
from pathlib import Path

from fishtrack.config import CalibrationConfig, SelectionConfig, TrackConfig, config_to_dict, run_config_to_dict
from fishtrack.errors import FishtrackError, UsageError
from fishtrack.io.midlines import MIDLINES_FILE, write_midlines_csv
from fishtrack.io.tables import write_json, write_points_csv
from fishtrack.kinematics.calibration import compute_calibration
from fishtrack.picker.server import start_picker
from fishtrack.points.clip import track_clip
from fishtrack.version import provenance

track_points = track_clip  # the app's name for it since 0.1.0


def run_track(video, *, out_dir, selection: SelectionConfig = SelectionConfig(),
              calibration: CalibrationConfig = CalibrationConfig(), progress: bool = False, config=None,
              workers: int = 1):
    """`fishtrack track`: write OUT/points.csv, OUT/midlines.csv and OUT/track.json (diagnostics).

    Returns the path of points.csv. Frames without a fish are rows of NaN points with
    quality 0; their count is in track.json (``n_frames_missing``). Frames whose compressed
    data is damaged (MJPG AVI) get NaN points too, are listed in ``damaged_frames`` and
    named in one warning.
    """
    out_dir = Path(out_dir)
    config = config if config is not None else TrackConfig()
    diagnostics: dict = {}
    midlines: list = []
    points = track_points(video, selection=selection, progress=progress, config=config,
                          field=calibration.field, diagnostics=diagnostics, workers=workers, midlines=midlines)
    info = {"video": str(video), "tracker": diagnostics, "track_config": config_to_dict(config),
            "selection": config_to_dict(selection),
            # the options in the run-file layout: `--config track.json` repeats the run
            "config": run_config_to_dict({"selection": selection, "calibration": calibration, "track": config}),
            **provenance()}
    try:
        info["calibration"] = compute_calibration(points, calibration, source=str(video)).to_dict()
    except FishtrackError as exc:  # calibration is a summary here; the points stand on their own
        warnings.warn(f"'{video}': calibration could not be computed from the tracked points: {exc}")
    path = write_points_csv(points, out_dir / "points.csv")
    if midlines:
        write_midlines_csv(midlines[0].frame, midlines[0].xy_px, out_dir / MIDLINES_FILE,
                           time_s=points["time_s"].to_numpy(float))
    write_json(info, out_dir / "track.json")
    # damaged frames have NaN points too, but were named in a warning of their own
    n_no_fish = diagnostics.get("n_frames_missing", 0) - len(diagnostics.get("damaged_frames", ()))
    if n_no_fish > 0:
        warnings.warn(f"'{video}': no fish found in {n_no_fish} of "
                      f"{diagnostics['n_frames']} frames (NaN points, quality 0)")
    return path


def run_pick(video, *, points_path, selection: SelectionConfig = SelectionConfig(), port: int = 0,
             open_browser: bool = True):
    """Open a picking session and bind its local server (127.0.0.1), not serving yet.

    Returns a `fishtrack.picker.server.PickerServer`: ``.url`` (with the session token),
    ``.serve()`` blocks until Ctrl-C (opening the browser first when `open_browser`),
    ``.close()``. Raises `PointsError` for a points file of another video or selection
    (refused, never merged), `OutputError` when the points file cannot be written.
    """
    if port and not 0 < int(port) < 65536:
        raise UsageError(f"--port must be between 1 and 65535, but got {port}")
    server = start_picker(video, points_path, selection=selection, port=port)
    server.open_browser = bool(open_browser)
    return server
