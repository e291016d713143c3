"""Interactive point picker: a local web app for manual and assisted digitizing.

`state` holds the pick logic (pure), `server` the token-guarded local HTTP server that
serves frames and saves every change at once, ``static/`` the page (plain HTML/JS).
"""
from fishtrack.picker.state import SLOTS, FrameRecord, PickState

__all__ = ["SLOTS", "FrameRecord", "PickState"]
