"""Errors a user can act on.

Every message is one line that names the file, frame or option, the value that came in
and what was expected. The CLI prints ``str(error)`` and exits with ``exit_code``.
"""


class FishtrackError(Exception):
    """Base class: bad data (exit code 1)."""

    exit_code = 1


class UsageError(FishtrackError):
    """A bad option value or combination (exit code 2)."""

    exit_code = 2


class VideoError(FishtrackError):
    """A video or image sequence that cannot be opened or decoded."""


class PointsError(FishtrackError):
    """A points / kinematics table that is missing columns, malformed or unusable."""


class ConfigError(FishtrackError):
    """A TOML configuration or parameter file with unknown keys or bad values."""


class ModelError(FishtrackError):
    """A model parameter or simulation request that makes no physical sense."""


class OutputError(FishtrackError):
    """An output that cannot be written (permissions, disk full)."""
