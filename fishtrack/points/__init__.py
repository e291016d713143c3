"""Head / mid / tail points: automatic (`fishtrack.points.tracker`)."""
from fishtrack.points.tracker import detect_points, resolve_head_tail

__all__ = ["detect_points", "resolve_head_tail"]
