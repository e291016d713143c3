"""Integrity of MJPG frames: is a frame's JPEG exactly what an encoder writes?

FFmpeg decodes a damaged JPEG without an error: it conceals what it cannot decode, and
OpenCV hands the frame on as if it were intact. fishtrack therefore checks each MJPG
frame's compressed bytes itself, read from the AVI (`fishtrack.video.avi.avi_frame_chunks`: the non-empty
``##dc``/``##db`` chunks of the ``movi`` lists, the packets FFmpeg decodes, in order):

- the marker structure: SOI first; every segment's length inside the data; DHT tables
  that are valid prefix codes; a DQT of 64 or 128-byte tables; SOF and SOS lengths that
  match their component counts, scan components that the frame declares, tables that
  were defined (a DHT-less AVI1 frame uses the standard tables of JPEG Annex K);
- every baseline scan, symbol by symbol (`fishtrack.video._jpeg_kernels.check_scan`):
  valid Huffman codes, no coefficient run past a block's end, value sizes and the DC
  predictor within 8-bit range, exactly the MCU count of the frame size, padding of
  1-bits, RSTn markers in sequence at every restart interval, and a marker (EOI, or
  the next scan's segments) right after the last MCU.

A flipped or zeroed byte in the entropy-coded data almost always desynchronises the
Huffman decoding, and that shows in one of these. A changed DC value bit that leaves the
code stream in step shifts every later block by one constant: the scan walk keeps each
block's DC coefficient (`jpeg_scan`), and `dc_step_problem` compares them with the
neighbouring frames' (the reader does; changed tables it compares too). Not checked:
progressive, arithmetic-coded and lossless JPEG (their structure only), AC coefficient
bits that leave the code stream in step (one block's texture; such damage decodes to
plausible pixels and no decoder can tell), and data after EOI (decoders ignore it).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from fishtrack.video._jpeg_kernels import PROBLEMS, check_scan

# JPEG Annex K.3: the tables an AVI1 (DHT-less) MJPG frame is decoded with
_STD_BITS = {
    (0, 0): [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
    (0, 1): [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0],
    (1, 0): [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7D],
    (1, 1): [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77],
}
_STD_VALS = {
    (0, 0): list(range(12)),
    (0, 1): list(range(12)),
    (1, 0): bytes.fromhex(
        "01020300041105122131410613516107227114328191a1082342b1c11552d1f02433627282090a161718191a25262728292a"
        "3435363738393a434445464748494a535455565758595a636465666768696a737475767778797a838485868788898a929394"
        "95969798999aa2a3a4a5a6a7a8a9aab2b3b4b5b6b7b8b9bac2c3c4c5c6c7c8c9cad2d3d4d5d6d7d8d9dae1e2e3e4e5e6e7e8"
        "e9eaf1f2f3f4f5f6f7f8f9fa"),
    (1, 1): bytes.fromhex(
        "00010203110405213106124151076171132232810814429182a1b1c109233352f0156272d10a162434e125f11718191a2627"
        "28292a35363738393a434445464748494a535455565758595a636465666768696a737475767778797a82838485868788898a"
        "92939495969798999aa2a3a4a5a6a7a8a9aab2b3b4b5b6b7b8b9bac2c3c4c5c6c7c8c9cad2d3d4d5d6d7d8d9dae2e3e4e5e6"
        "e7e8e9eaf2f3f4f5f6f7f8f9fa"),
}
_BASELINE_SOF = (0xC0, 0xC1)
_OTHER_SOF = (0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF)


@functools.lru_cache(maxsize=64)
def _table_rows(bits: bytes, values: bytes):
    """(lut, maxcode, mincode, valptr, huffval) rows of one Huffman table, or None when
    its code lengths do not make a prefix code (the all-ones code of each length is
    reserved, as libjpeg requires). Cached: an MJPG repeats its tables in every frame."""
    lut = np.zeros(512, np.int32)
    maxcode = np.full(17, -1, np.int32)
    mincode, valptr = np.zeros(17, np.int32), np.zeros(17, np.int32)
    huffval = np.zeros(256, np.int32)
    huffval[:len(values)] = list(values)
    code, k = 0, 0
    for length in range(1, 17):
        count = bits[length - 1]
        if length <= 9:
            for i in range(count):
                first = (code + i) << (9 - length)
                lut[first:first + (1 << (9 - length))] = length << 8 | values[k + i]
        valptr[length], mincode[length] = k, code
        code += count
        k += count
        if count:
            maxcode[length] = code - 1
        if code >= (1 << length):
            return None
        code <<= 1
    return lut, maxcode, mincode, valptr, huffval


class _Bad(Exception):
    """A JPEG that no correct encoder writes (the message says why)."""


class _Tables:
    """Huffman tables in the arrays `check_scan` reads: DC 0-3, AC 4-7."""

    def __init__(self):
        self.maxcode = np.full((8, 17), -1, np.int32)
        self.mincode = np.zeros((8, 17), np.int32)
        self.valptr = np.zeros((8, 17), np.int32)
        self.huffval = np.zeros((8, 256), np.int32)
        self.lut = np.zeros((8, 512), np.int32)  # the next 9 bits -> length << 8 | symbol
        self.defined = np.zeros(8, bool)

    def define(self, klass: int, ident: int, bits, values):
        """Add one table, refusing a code that is not a prefix code."""
        t = 4 * klass + ident
        rows = _table_rows(bytes(bits), bytes(values))
        if rows is None:
            raise _Bad("a Huffman table that is not a prefix code")
        self.lut[t], self.maxcode[t], self.mincode[t], self.valptr[t], self.huffval[t] = rows
        self.defined[t] = True

    def with_defaults(self):
        """The Annex K tables for the slots the frame left undefined (AVI1 MJPG)."""
        for (klass, ident), bits in _STD_BITS.items():
            t = 4 * klass + ident
            if not self.defined[t] and not self.defined[4 * klass:4 * klass + 4].any():
                self.define(klass, ident, bits, _STD_VALS[(klass, ident)])
        return self


def _dht(seg: bytes, tables: _Tables):
    q = 0
    while q < len(seg):
        if q + 17 > len(seg):
            raise _Bad("a DHT segment cut inside a table")
        klass, ident = seg[q] >> 4, seg[q] & 15
        bits = list(seg[q + 1:q + 17])
        total = sum(bits)
        if klass > 1 or ident > 3 or total > 256 or q + 17 + total > len(seg):
            raise _Bad("a DHT segment with a malformed table")
        tables.define(klass, ident, bits, seg[q + 17:q + 17 + total])
        q += 17 + total


def _dqt(seg: bytes):
    q = 0
    while q < len(seg):
        size = 129 if seg[q] >> 4 else 65
        if seg[q] >> 4 > 1 or seg[q] & 15 > 3 or q + size > len(seg):
            raise _Bad("a malformed DQT segment")
        q += size


def _sof(seg: bytes) -> dict:
    if len(seg) < 6 or len(seg) != 6 + 3 * seg[5] or seg[5] == 0:
        raise _Bad("a SOF segment whose length does not match its components")
    height, width = int.from_bytes(seg[1:3], "big"), int.from_bytes(seg[3:5], "big")
    comps = {}
    for i in range(seg[5]):
        ident, hv = seg[6 + 3 * i], seg[7 + 3 * i]
        if not (1 <= hv >> 4 <= 4 and 1 <= hv & 15 <= 4):
            raise _Bad("a SOF segment with invalid sampling factors")
        comps[ident] = (len(comps), hv >> 4, hv & 15)
    if width == 0:
        raise _Bad("a frame 0 pixels wide")
    return {"precision": seg[0], "height": height, "width": width, "comps": comps}


def _scan_plan(seg: bytes, frame: dict, tables: _Tables):
    """(mcu_comp, dc_tbl, ac_tbl, n_mcus) of a baseline scan from its SOS segment."""
    ns = seg[0] if seg else 0
    if not 1 <= ns <= 4 or len(seg) != 4 + 2 * ns:
        raise _Bad("a SOS segment whose length does not match its components")
    comps = frame["comps"]
    h_max = max(h for _, h, _ in comps.values())
    v_max = max(v for _, _, v in comps.values())
    n_comp = len(comps)
    dc_tbl, ac_tbl = np.zeros(n_comp, np.int64), np.zeros(n_comp, np.int64)
    mcu_comp, scan = [], []
    for i in range(ns):
        ident, td_ta = seg[1 + 2 * i], seg[2 + 2 * i]
        if ident not in comps:
            raise _Bad("a scan of a component the frame does not declare")
        c, h, v = comps[ident]
        dc, ac = td_ta >> 4, 4 + (td_ta & 15)
        if td_ta >> 4 > 3 or td_ta & 15 > 3 or not (tables.defined[dc] and tables.defined[ac]):
            raise _Bad("a scan that uses an undefined Huffman table")
        dc_tbl[c], ac_tbl[c] = dc, ac
        mcu_comp += [c] * (h * v)
        scan.append((h, v))
    if seg[1 + 2 * ns:] != bytes([0, 63, 0]):
        raise _Bad("a baseline scan with spectral selection or approximation")
    width, height = frame["width"], frame["height"]
    if ns == 1:  # non-interleaved: one block per MCU over the component's own size
        h, v = scan[0]
        blocks_x = math.ceil(math.ceil(width * h / h_max) / 8)
        blocks_y = math.ceil(math.ceil(height * v / v_max) / 8)
        return np.array(mcu_comp[:1] or [0], np.int64), dc_tbl, ac_tbl, blocks_x * blocks_y
    n_mcus = math.ceil(width / (8 * h_max)) * math.ceil(height / (8 * v_max))
    return np.array(mcu_comp, np.int64), dc_tbl, ac_tbl, n_mcus


def _next_segment(raw: bytes, p: int) -> tuple[int, bytes, int]:
    """(marker, segment payload, position after it) of the segment at `p` (EOI: no payload)."""
    while p < len(raw) and raw[p] == 0xFF and p + 1 < len(raw) and raw[p + 1] == 0xFF:
        p += 1  # fill bytes
    if p + 2 > len(raw):
        raise _Bad("no EOI marker at its end")
    if raw[p] != 0xFF:
        raise _Bad(f"no marker where a segment should start (byte {p})")
    marker = raw[p + 1]
    if marker == 0xD9:
        return marker, b"", p + 2
    if marker in (0x00, 0x01, *range(0xD0, 0xD8)):
        raise _Bad(f"a stray marker 0xFF{marker:02X} between segments")
    length = int.from_bytes(raw[p + 2:p + 4], "big") if p + 4 <= len(raw) else 0
    if length < 2 or p + 2 + length > len(raw):
        raise _Bad(f"a 0xFF{marker:02X} segment whose length runs past the data")
    return marker, raw[p + 4:p + 2 + length], p + 2 + length


def _end_of_image(raw: bytes, p: int) -> int:
    """The position after the first EOI from `p` on."""
    end = raw.find(b"\xff\xd9", p)
    if end < 0:
        raise _Bad("no EOI marker at its end")
    return end + 2


_NO_DC = np.zeros((0, 0), np.int32)


def _check_image(data: np.ndarray, raw: bytes, p: int, dc_sink: list | None = None) -> int:
    """Check the JPEG starting with SOI at `p`; return the position just after its EOI.

    With `dc_sink`, each baseline scan's (mcu_comp, DC coefficients) is appended to it."""
    if raw[p:p + 2] != b"\xff\xd8":
        raise _Bad("no SOI marker at its start")
    p += 2
    tables, frame, restart, deep = _Tables(), None, 0, True
    while True:
        marker, seg, p = _next_segment(raw, p)
        if marker == 0xD9:
            if frame is None:
                raise _Bad("an EOI before any image data")
            return p
        if marker == 0xC4:
            _dht(seg, tables)
        elif marker == 0xDB:
            _dqt(seg)
        elif marker == 0xDD:
            if len(seg) != 2:
                raise _Bad("a DRI segment of the wrong length")
            restart = int.from_bytes(seg, "big")
        elif marker in _BASELINE_SOF or marker in _OTHER_SOF:
            if frame is not None:
                raise _Bad("two SOF segments")
            frame = _sof(seg)
            deep = marker in _BASELINE_SOF and frame["precision"] == 8 and frame["height"] > 0
        elif marker == 0xDA:
            if frame is None:
                raise _Bad("a scan before the SOF segment")
            if not deep:  # not a baseline frame: its scans are not walked
                return _end_of_image(raw, p)
            p = _walk_scan(data, p, _scan_plan(seg, frame, tables.with_defaults()), tables, restart, dc_sink)


def _walk_scan(data: np.ndarray, p: int, plan: tuple, tb: _Tables, restart: int, dc_sink: list | None) -> int:
    """Walk the scan at `p` (`check_scan`); return the position of the marker after it."""
    dc = _NO_DC if dc_sink is None else np.zeros((plan[3], len(plan[0])), np.int32)
    code, mcu, p = check_scan(data, p, tb.lut, tb.maxcode, tb.valptr, tb.mincode, tb.huffval, *plan, restart, dc)
    if dc_sink is not None:
        dc_sink.append((plan[0], dc, restart))
    if code:
        raise _Bad(f"{PROBLEMS[int(code)]} (in MCU {int(mcu)} of {int(plan[3])})")
    return p


def jpeg_problem(raw: bytes) -> str | None:
    """Why the JPEG (or MJPG packet) `raw` is damaged, or None when it is well formed.

    A packet may hold two JPEGs (the two fields of interlaced MJPG); bytes after the last
    EOI are ignored when they are zeros (chunk padding) or not another SOI.
    """
    return jpeg_scan(raw)[0]


def jpeg_scan(raw: bytes) -> tuple[str | None, tuple | None]:
    """(`jpeg_problem`, DC map) of `raw`: the DC map is (mcu_comp, dc, restart) of its first
    baseline scan, ``dc[m, b]`` the quantised DC coefficient of block b of MCU m, whose
    component is ``mcu_comp[b]``, and the restart interval in MCUs (0: none). None when the
    JPEG is damaged or has no baseline scan."""
    data = np.frombuffer(raw, np.uint8)
    p, sink = 0, []
    try:
        while True:
            p = _check_image(data, raw, p, sink)
            if raw[p:p + 2] != b"\xff\xd8":
                return None, (sink[0] if sink else None)
    except _Bad as exc:
        return str(exc), None


def dc_step_problem(before, this, after) -> str | None:
    """Why a frame's DC map (`jpeg_scan`) shows a changed DC difference, or None.

    JPEG codes each block's DC coefficient as the difference from the previous block of
    its component, so a changed value bit that leaves the code stream in step shifts the
    brightness (or a colour) of every later block up to the next restart marker, by the
    same amount. Against the mean of its neighbours, such a frame is zero, then a constant
    from one block to an interval's end, then zero again, while the neighbours agree with
    each other there. A moving fish, changing light or caustics make no such box (flicker
    shifts the whole frame: no part is left at zero). Frames whose maps differ in layout
    are not compared.
    """
    comp, x, restart = this
    if any(m[1].shape != x.shape or not np.array_equal(m[0], comp) for m in (before, after)):
        return None
    for c in np.unique(comp):
        cols = comp == c
        a, v, z = (m[1][:, cols].ravel().astype(np.float64) for m in (before, this, after))
        box = _dc_box(v - (a + z) / 2, z - a, int(restart) * int(cols.sum()))
        if box:
            k, r, delta = box
            return (f"the DC coefficients of component {int(c)} are shifted by {delta:+g} from block {k} to "
                    f"{r - 1} of {len(v)}, against both neighbours (a changed DC difference that decodes in step)")
    return None


def _dc_box(excess: np.ndarray, drift: np.ndarray, interval: int):
    """(first, end, shift) of a box of constant `excess` ending at a restart boundary, or None."""
    n = len(excess)
    if n < 8:
        return None
    ends = np.append(np.arange(interval, n, interval), n) if interval else np.array([n])
    ends = ends[ends >= 4]
    # a box fills the last blocks before its end: most frames end every interval near zero
    last = np.median(excess[ends[:, None] - np.arange(1, 5)], axis=1)
    for end in ends[np.abs(last) >= 4 / 3].tolist():
        first = end - interval if interval and end % interval == 0 else (n // interval * interval if interval else 0)
        jumps = np.abs(np.diff(excess[first:end]))
        starts = {first} | set((np.argsort(jumps)[-4:] + first + 1).tolist())
        box = next((b for b in map(lambda k: _box_from(excess, drift, k, end), sorted(starts)) if b), None)
        if box:
            return box
    return None


def _box_from(excess: np.ndarray, drift: np.ndarray, k: int, end: int):
    """(k, end, shift) if `excess` is one constant of at least 2 on [k, end) and zero elsewhere."""
    inside, outside = excess[k:end], np.concatenate([excess[:k], excess[end:]])
    if len(inside) < 4 or not len(outside):
        return None
    shift = float(np.median(inside))
    tol = abs(shift) / 3
    if abs(shift) < 2 or abs(np.median(drift[k:end])) > tol:
        return None
    if np.mean(np.abs(inside - shift) < tol) >= 0.8 and np.mean(np.abs(outside) < tol) >= 0.8:
        return k, end, shift
    return None


def jpeg_tables(raw: bytes) -> tuple[bytes, bytes]:
    """The quantisation and the Huffman table segments of a JPEG's header (DQT, DHT), as they stand.

    An encoder writes the same quantisation tables into every frame of a clip (or changes
    them now and then, e.g. with its quality; FFmpeg's encoder optimises its Huffman tables
    for each frame); a frame whose tables alone differ from its neighbours' has had a byte
    changed there, which decodes in step to other pixels and which no marker or
    code-stream check sees (`fishtrack.video.reader.Video` compares them). Empty for data
    that is not a JPEG header.
    """
    tables: dict[int, list[bytes]] = {0xDB: [], 0xC4: []}
    p = 2
    while p + 4 <= len(raw) and raw[p] == 0xFF:
        marker, length = raw[p + 1], int.from_bytes(raw[p + 2:p + 4], "big")
        if marker == 0xDA or length < 2:  # the scan: the header ends here
            break
        if marker in tables:
            tables[marker].append(raw[p:p + 2 + length])
        p += 2 + length
    return b"".join(tables[0xDB]), b"".join(tables[0xC4])


def warm_up():
    """Load the compiled scan walker now (about 0.5 s from numba's disk cache, more when it
    compiles), e.g. when a batch worker starts, rather than inside the first frame's read."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.zeros((16, 16, 3), np.uint8))
    if ok:
        jpeg_problem(buf.tobytes())
