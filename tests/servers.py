"""A picker server served from a thread of the test process (the browser and raw-HTTP tests)."""
from __future__ import annotations

import contextlib
import threading

from fishtrack.config import SelectionConfig
from fishtrack.picker.server import start_picker


@contextlib.contextmanager
def picker_serving(video, points_csv, selection: SelectionConfig = SelectionConfig()):
    """A picker of `video` saving to `points_csv`, on a free port, served until the block ends."""
    srv = start_picker(video, points_csv, selection=selection, port=0)
    thread = threading.Thread(target=srv.serve, daemon=True)
    thread.start()
    try:
        yield srv
    finally:
        srv.shutdown()
        thread.join(5)
