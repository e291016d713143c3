"""Per-frame rows (midlines, measurements) kept on disk while a long clip is tracked, read back by rows.

Each frame's midline is ``n_midline_points`` x 2 float32 (328 bytes at the default 41
points): of the few hundred bytes `fishtrack.points.tracker.Observations` keeps a frame,
the largest part, and needed only at the end, a few thousand frames at a time (the steady
mid and tail along the body). `SpilledMidlines` holds one block of rows in memory and
appends each full block to an unlinked temporary file (the operating system's temporary
folder; it disappears with the process, killed or not), so memory does not grow with
the clip's length. `SpilledRows` is the same for rows of any shape and type (the
other columns of `fishtrack.points.tracker.Observations` in a one-process run).
"""
from __future__ import annotations

import tempfile

import numpy as np

from fishtrack.errors import OutputError

__all__ = ["SpilledMidlines", "SpilledRows"]


class SpilledRows:
    """An append-only (n, *row_shape) array of `dtype` whose full blocks live in a temporary file.

    ``next_row()`` is the row the next frame writes in place (``set_next`` for rows of
    one number); ``commit()`` keeps it (or the next ``next_row()`` overwrites it).
    Indexing with a slice or an increasing array of row indices reads the rows back as
    an ndarray.
    """

    def __init__(self, row_shape=(), dtype=np.float64, block_rows: int = 4096):
        self.row_shape = tuple(int(k) for k in row_shape)
        self.dtype = np.dtype(dtype)
        self.buffer = np.zeros((int(block_rows), *self.row_shape), self.dtype)
        self.n_buffered = 0
        self.n_on_disk = 0
        self._file = None
        self._row_bytes = self.buffer[0].nbytes

    def __len__(self) -> int:
        return self.n_on_disk + self.n_buffered

    @property
    def shape(self) -> tuple:
        """(rows, M, 2), as an array's."""
        return (len(self), *self.row_shape)

    def next_row(self) -> np.ndarray:
        """The row the next frame's values are written into (a view, for rows of more than one number)."""
        return self.buffer[self.n_buffered]

    def set_next(self, value) -> None:
        """Write the next row (of one number)."""
        self.buffer[self.n_buffered] = value

    def commit(self) -> None:
        """Keep the row last given by `next_row` (a full block goes to the file)."""
        self.n_buffered += 1
        if self.n_buffered == len(self.buffer):
            self._flush()

    def extend(self, rows: np.ndarray) -> None:
        """Append rows (k, *row_shape) at once (e.g. from a checkpoint)."""
        rows = np.asarray(rows, self.dtype)
        while len(rows):
            k = min(len(rows), len(self.buffer) - self.n_buffered)
            self.buffer[self.n_buffered:self.n_buffered + k] = rows[:k]
            self.n_buffered += k
            rows = rows[k:]
            if self.n_buffered == len(self.buffer):
                self._flush()

    def _flush(self) -> None:
        try:
            if self._file is None:
                self._file = tempfile.TemporaryFile(prefix="fishtrack-midlines-")
            self._file.seek(self.n_on_disk * self._row_bytes)
            self._file.write(self.buffer[:self.n_buffered].tobytes())
        except OSError as exc:
            raise OutputError(f"cannot write the tracker's temporary file in '{tempfile.gettempdir()}': "
                              f"{exc.strerror or exc} (set TMPDIR to a folder with room: "
                              f"{self._row_bytes} bytes a frame)") from exc
        self.n_on_disk += self.n_buffered
        self.n_buffered = 0

    def _read(self, first: int, stop: int) -> np.ndarray:
        """Rows first..stop-1 from the file and the buffer."""
        out = np.empty((stop - first, *self.row_shape), self.dtype)
        disk_stop = min(stop, self.n_on_disk)
        if first < disk_stop:
            self._file.seek(first * self._row_bytes)
            self._file.readinto(memoryview(out[:disk_stop - first]).cast("B"))
        if stop > self.n_on_disk:
            lo = max(first, self.n_on_disk)
            out[lo - first:] = self.buffer[lo - self.n_on_disk:stop - self.n_on_disk]
        return out

    def __getitem__(self, key) -> np.ndarray:
        if isinstance(key, slice):
            first, stop, step = key.indices(len(self))
            return self._read(first, max(first, stop))[::step]
        idx = np.asarray(key, np.int64)
        if idx.ndim == 0:
            return self._read(int(idx), int(idx) + 1)[0]
        if not idx.size:
            return np.empty((0, *self.row_shape), self.dtype)
        idx = np.where(idx < 0, idx + len(self), idx)
        first = int(idx.min())
        return self._read(first, int(idx.max()) + 1)[idx - first]

    def __getstate__(self):  # sent to another process or pickled: the rows themselves
        return {"row_shape": self.row_shape, "dtype": self.dtype.str, "rows": self[:]}

    def __setstate__(self, state):
        SpilledRows.__init__(self, state["row_shape"], state.get("dtype", "<f4"))
        self.extend(state["rows"])


class SpilledMidlines(SpilledRows):
    """An append-only (n, M, 2) float32 array of midlines whose full blocks live in a temporary file."""

    def __init__(self, n_points: int, block_rows: int = 4096):
        super().__init__((int(n_points), 2), np.float32, block_rows)
