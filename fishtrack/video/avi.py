"""The video chunks of an AVI file, read from its RIFF structure (no decoding)."""
from __future__ import annotations

import os


def avi_frame_chunks(path) -> list[tuple[int, int]] | None:
    """(offset, size) of the data of every non-empty video chunk of an AVI, in file order.

    These are the packets FFmpeg's demuxer hands the decoder (it skips empty chunks), so
    entry k is the k-th decoded frame. Walks the ``movi`` lists of every RIFF segment
    (OpenDML ``AVIX`` included); None when `path` is not a RIFF AVI. A chunk cut through
    by the end of the file is left out.
    """
    chunks: list[tuple[int, int]] = []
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
                        chunks.append((pos + 8, length))
                    pos += 8 + length + (length & 1)
    except (OSError, ValueError):
        return None
    return sorted(chunks)
