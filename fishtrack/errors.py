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


class OptionError(UsageError):
    """A bad option value, naming the option by its field in the stage's options object.

    Stage code knows no command line: it writes ``{field}`` in the message for each
    option it names, e.g. ``OptionError("{step} must be a whole number >= 1, but got 0",
    "step")``. ``str()`` spells the field as is; the app layer re-spells it as the user
    did (``--step`` on the command line, ``selection.step`` in a TOML file) with `render`.
    """

    def __init__(self, template: str, *options: str):
        self.template = template
        self.options = options
        super().__init__(self.render(lambda field: field))

    def render(self, spell) -> str:
        """The message with each named option spelled by ``spell(field) -> str``."""
        text = self.template
        for field in self.options:
            text = text.replace("{" + field + "}", spell(field))
        return text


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


def require_positive(value, name: str, *, expected: str = "a positive number") -> float:
    """`value` as a finite float > 0, else a `UsageError` naming `name` and the value."""
    import math

    try:
        number = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be {expected}, but got {value!r}") from None
    if not (math.isfinite(number) and number > 0):
        raise UsageError(f"{name} must be {expected}, but got {number}")
    return number
