"""Head / mid / tail points: automatic (`fishtrack.points.auto`)."""
from fishtrack.points.auto import detect_points, resolve_head_tail

__all__ = ["detect_points", "resolve_head_tail"]
