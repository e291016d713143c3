"""The video chunks of an AVI file, read from its RIFF structure (no decoding).

Chunk tables are int64 arrays of shape (n_chunks, 2): (offset of the data, size) per row,
16 bytes a frame (a list of tuples took 120: 120 MB for an hour at 300 fps).
"""
from __future__ import annotations

import array
import os

import numpy as np


def _rows(flat: array.array) -> np.ndarray:
    # a view of the array's own buffer (it keeps `flat` alive): no second copy of the table
    return np.frombuffer(flat, np.int64).reshape(-1, 2) if flat else np.zeros((0, 2), np.int64)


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
    in_order, last = True, -1  # segments walked out of file order are sorted (no np.diff: 8 B a frame)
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
                        in_order, last = in_order and pos > last, pos
                    pos += 8 + length + (length & 1)
    except (OSError, ValueError):
        return None
    rows = _rows(chunks)
    if not in_order:
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
    return rows


def _top_level(f, size: int):
    """(movi tag position, idx1 data position and size) of an AVI's top-level chunks, read
    chunk header by chunk header (never the data); None for an OpenDML file (its idx1, if
    any, covers only the first RIFF segment) or a malformed top level."""
    movi = idx1 = None
    pos = 12
    while pos + 8 <= size:
        f.seek(pos)
        head = f.read(12)
        fourcc, length = head[:4], int.from_bytes(head[4:8], "little")
        if fourcc == b"RIFF":  # a second RIFF segment: OpenDML
            return None
        if fourcc == b"LIST" and head[8:12] == b"movi":
            movi = pos + 8
        elif fourcc == b"idx1":
            idx1 = (pos + 8, min(length, size - pos - 8))
        pos += 8 + length + (length & 1)
    return (movi, idx1) if movi is not None and idx1 is not None else None


def avi_index_chunks(path) -> np.ndarray | None:
    """(offset, size) of every video chunk's data from the AVI's ``idx1`` index, empty ones too.

    The index is written at the end, apart from the chunks, so a chunk whose own header is
    damaged (its tag or size) is still found where it is, and the frames after it keep
    their numbers; a walk of the ``movi`` list would lose its step there. The entries'
    offsets count from the ``movi`` tag (or, from some writers, from the file's start:
    whichever points at the first entries' own tags). None without a usable index (none at
    all, e.g. a file cut short; an OpenDML file; or one that disagrees with most of up to
    64 chunk headers spread over the file). Reads the index and those headers only.
    """
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            if f.read(12)[8:12] != b"AVI ":
                return None
            top = _top_level(f, size)
            if top is None:
                return None
            movi, (idx_pos, idx_size) = top
            rows, tag = _index_video_rows(f, idx_pos, idx_size)
            if tag is None:
                return None

            def header(at: int) -> tuple[bytes, int]:
                f.seek(at)
                h = f.read(8)
                return h[:4], int.from_bytes(h[4:8], "little")

            # where the offsets count from: the base that puts the first entries on their own tags
            base = max((movi, 0), key=lambda b: sum(header(b + off)[0] == tag for off in rows[:8, 0].tolist()))
            # an index that disagrees with most chunk headers is itself damaged (a damaged
            # chunk header disagrees with a sound index: that is what the index is for)
            probe = np.unique(np.linspace(0, len(rows) - 1, min(64, len(rows))).astype(int))
            agree = sum(header(base + int(rows[k, 0])) == (tag, int(rows[k, 1])) for k in probe)
            if agree <= len(probe) // 2:
                return None
    except (OSError, ValueError):
        return None
    rows[:, 0] += base + 8
    # checked a block at a time: no 8 B a frame of temporaries
    if any((rows[k:k + _BLOCK_ENTRIES].sum(axis=1) > size).any() for k in range(0, len(rows), _BLOCK_ENTRIES)):
        rows = rows[rows[:, 0] + rows[:, 1] <= size]
    return rows


_BLOCK_ENTRIES = 65536  # idx1 entries read at a time (1 MiB)


def _index_video_rows(f, idx_pos: int, idx_size: int) -> tuple[np.ndarray, bytes | None]:
    """(offset, size) rows of the first video stream's ``idx1`` entries, and that stream's
    tag (None: no video entry), read a block at a time: the whole index at once, with its
    tags and masks, took 45 B a frame on top of the 16 of the table."""
    n_entries = idx_size // 16
    rows = np.empty((n_entries, 2), np.int64)  # at most this; pages never written are never resident
    n_rows, tag, f_pos = 0, None, idx_pos
    for first in range(0, n_entries, _BLOCK_ENTRIES):
        count = min(_BLOCK_ENTRIES, n_entries - first)
        f.seek(f_pos)
        raw = f.read(count * 16)
        f_pos += count * 16
        entries = np.frombuffer(raw, np.uint8)[:len(raw) // 16 * 16].reshape(-1, 16)
        video = (entries[:, 2] == ord("d")) & ((entries[:, 3] == ord("c")) | (entries[:, 3] == ord("b")))
        if tag is None and video.any():
            tag = bytes(entries[np.argmax(video), :4])
        if tag is not None:
            video &= (entries[:, 0] == tag[0]) & (entries[:, 1] == tag[1])
            picked = entries[video, 8:16].copy().view("<u4")
            rows[n_rows:n_rows + len(picked)] = picked
            n_rows += len(picked)
    rows.resize((n_rows, 2), refcheck=False)  # in place: the unused rows are given back
    return rows, tag
