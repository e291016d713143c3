"""The video chunks of an AVI file, read from its RIFF structure (no decoding).

Chunk tables are int64 arrays of shape (n_chunks, 2): (offset of the data, size) per row,
16 bytes a frame (a list of tuples took 120: 120 MB for an hour at 300 fps).
"""
from __future__ import annotations

import array
import os

import numpy as np


def _rows(flat: array.array) -> np.ndarray:
    return np.frombuffer(flat, np.int64).reshape(-1, 2).copy() if flat else np.zeros((0, 2), np.int64)


def avi_frame_chunks(path) -> np.ndarray | None:
    """(offset, size) of the data of every non-empty video chunk of an AVI, in file order.

    These are the packets FFmpeg's demuxer hands the decoder (it skips empty chunks), so
    row k is the k-th decoded frame. Walks the ``movi`` lists of every RIFF segment
    (OpenDML ``AVIX`` included); None when `path` is not a RIFF AVI. A chunk cut through
    by the end of the file is left out.
    """
    chunks = avi_video_chunks(path)
    return None if chunks is None else chunks[chunks[:, 1] > 0]


def avi_video_chunks(path) -> np.ndarray | None:
    """`avi_frame_chunks` with the empty chunks too (size 0: frames the capture dropped)."""
    chunks = array.array("q")  # offset, size, offset, size, ...
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"AVI ":
                return None
            stack, stream = [(0, size)], None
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
                    elif fourcc[2:4] in (b"dc", b"db") and pos + 8 + length <= size \
                            and fourcc[:2] == (stream := stream or fourcc[:2]):  # the first video stream's
                        chunks.extend((pos + 8, length))
                    pos += 8 + length + (length & 1)
    except (OSError, ValueError):
        return None
    rows = _rows(chunks)
    return rows[np.argsort(rows[:, 0], kind="stable")]


def avi_index_chunks(path) -> np.ndarray | None:
    """(offset, size) of every video chunk's data from the AVI's ``idx1`` index, empty ones too.

    The index is written at the end, apart from the chunks, so a chunk whose own header is
    damaged (its tag or size) is still found where it is, and the frames after it keep
    their numbers; a walk of the ``movi`` list would lose its step there. The entries'
    offsets count from the ``movi`` tag (or, from some writers, from the file's start:
    whichever points at the first entries' own tags). None without a usable index (none at
    all, e.g. a file cut short or an OpenDML file; or one that disagrees with most chunk
    headers).
    """
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return None
    movi = data.find(b"LIST", 12)
    while movi >= 0 and data[movi + 8:movi + 12] != b"movi":
        movi = data.find(b"LIST", movi + 4)
    idx = data.rfind(b"idx1")
    if movi < 0 or idx < 0 or idx + 8 > size:
        return None
    n = min(int.from_bytes(data[idx + 4:idx + 8], "little"), size - idx - 8) // 16
    entries = np.frombuffer(data, np.uint8, count=16 * n, offset=idx + 8).reshape(n, 16)
    tags = entries[:, :4].tobytes()
    video = [i for i in range(n) if tags[4 * i + 2:4 * i + 4] in (b"dc", b"db")]
    if not video:
        return None
    tag = tags[4 * video[0]:4 * video[0] + 4]
    video = [i for i in video if tags[4 * i:4 * i + 2] == tag[:2]]
    rows = entries[video, 8:16].copy().view("<u4").astype(np.int64)  # (offset, size)
    # where the offsets count from: the base that puts the first entries on their own tags
    base = max((movi + 8, 0), key=lambda b: sum(data[b + off:b + off + 4] == tag for off, _ in rows[:8].tolist()))
    # an index that disagrees with most chunk headers is itself damaged (a damaged chunk
    # header disagrees with a sound index: that is what the index is for)
    agree = sum(data[base + off:base + off + 4] == tag
                and int.from_bytes(data[base + off + 4:base + off + 8], "little") == length
                for off, length in rows.tolist())
    if agree <= len(rows) // 2:
        return None
    rows[:, 0] += base + 8
    return rows[rows[:, 0] + rows[:, 1] <= size]
