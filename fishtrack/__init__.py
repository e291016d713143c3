"""fishtrack: kinematics of swimming fish and fish-like robots from top-view video.

The pipeline runs one way::

    video -> frames -> (LoG edges, segmentation) -> points -> calibration
          -> kinematics -> model simulation -> comparison -> report

Each stage is a module with pure functions; ``fishtrack.app.pipeline`` wires them together
and ``fishtrack.app.cli`` is the command line.

For notebooks and scripts, the package's own functions are the pipeline's steps
(`fishtrack.api`): they return DataFrames and dataclasses and write no file, except
`write_report`::

    import fishtrack

    points = fishtrack.track("trial.avi")               # points.csv columns
    kin = fishtrack.kinematics(points)                  # fishtrack.kinematics.Kinematics
    sim = fishtrack.simulate(bias=1.0, duration_s=10)   # SIM.csv columns
    comparison = fishtrack.compare(kin, bias=1.0)       # fishtrack.model.compare.ComparisonResult
    fishtrack.write_report("trial_out", kin, comparison=comparison)  # -> trial_out/report.html
"""
import importlib as _importlib
import os as _os

# OpenCV and its FFmpeg backend print decoder chatter on stderr; fishtrack reports
# problems itself, one line each.
_os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
_os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

from fishtrack.errors import FishtrackError  # noqa: E402
from fishtrack.version import __version__  # noqa: E402

#: The notebook API: name -> the module that defines it (`fishtrack.kinematics` is the
#: callable kinematics subpackage itself, see its ``_CallableModule``).
_API = {"track": "fishtrack.api", "kinematics": "fishtrack.kinematics", "simulate": "fishtrack.api",
        "compare": "fishtrack.api", "write_report": "fishtrack.api", "Kinematics": "fishtrack.kinematics"}

__all__ = ["__version__", "FishtrackError", *_API]


def __getattr__(name: str):
    """Load the API on first use (PEP 562).

    This is for start-up time: ``import fishtrack`` (which ``fishtrack --version`` and
    every command run) stays light; NumPy, pandas, OpenCV, SciPy and Matplotlib load only
    when ``fishtrack.track`` and the rest are first used.
    """
    if name not in _API:
        raise AttributeError(f"module 'fishtrack' has no attribute {name!r}")
    module = _importlib.import_module(_API[name])
    value = module if name == "kinematics" else getattr(module, name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    """The module's names and the lazily loaded API's, for ``dir()`` and tab completion."""
    return sorted(set(globals()) | set(__all__))
