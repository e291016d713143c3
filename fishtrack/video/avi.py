"""The video chunks of an AVI file, read from its RIFF structure (no decoding)."""
from __future__ import annotations

import array
import os

import numpy as np


def avi_frame_chunks(path) -> np.ndarray | None:
    """(offset, size) of the data of every non-empty video chunk of an AVI, in file order:
    an int64 array of shape (n_chunks, 2).

    These are the packets FFmpeg's demuxer hands the decoder (it skips empty chunks), so
    row k is the k-th decoded frame. Walks the ``movi`` lists of every RIFF segment
    (OpenDML ``AVIX`` included); None when `path` is not a RIFF AVI. A chunk cut through
    by the end of the file is left out. 16 bytes a frame (a list of tuples took 120: 120 MB
    for an hour at 300 fps).
    """
    chunks = array.array("q")  # offset, size, offset, size, ...
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
                return None
            stack = [(0, size)]
            while stack:
                pos, end = stack.pop()
                while pos + 8 <= end:
                    f.seek(pos)
                    head = f.read(12)
                    if len(head) < 8:
                        break
                    fourcc, length = head[:4], int.from_bytes(head[4:8], "little")
                    if fourcc in (b"LIST", b"RIFF") and len(head) == 12 \
                            and head[8:12] in (b"movi", b"rec ", b"AVI ", b"AVIX"):
                        stack.append((pos + 12, min(pos + 8 + length, size)))
                    elif fourcc[2:4] in (b"dc", b"db") and length > 0 and pos + 8 + length <= size:
                        chunks.extend((pos + 8, length))
                    pos += 8 + length + (length & 1)
    except (OSError, ValueError):
        return None
    rows = np.frombuffer(chunks, np.int64).reshape(-1, 2) if chunks else np.zeros((0, 2), np.int64)
    return rows[np.argsort(rows[:, 0], kind="stable")]
