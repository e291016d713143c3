"""fishtrack: kinematics of swimming fish and fish-like robots from top-view video.

The pipeline runs one way::

    video -> frames -> (LoG edges, segmentation) -> points -> calibration
          -> kinematics -> model simulation -> comparison -> report

Each stage is a module with pure functions; ``fishtrack.app.pipeline`` wires them together
and ``fishtrack.app.cli`` is the command line.
"""
import os as _os

# OpenCV and its FFmpeg backend print decoder chatter on stderr; fishtrack reports
# problems itself, one line each.
_os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
_os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

from fishtrack.errors import FishtrackError  # noqa: E402
from fishtrack.version import __version__  # noqa: E402

__all__ = ["__version__", "FishtrackError"]
