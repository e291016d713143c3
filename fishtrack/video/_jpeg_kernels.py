"""The compiled inner loop of the JPEG integrity check (`fishtrack.video.jpeg_check`), with numba.

`check_scan` walks one baseline Huffman scan symbol by symbol, as a decoder does, but
computes no pixels: no dequantisation, no IDCT, no colour conversion. It follows the
bit stream (byte stuffing, restart markers) and stops at the first thing a correct
encoder never writes. Compiled and cached on disk like the tracker's kernels
(`fishtrack.compiled.kernel_cache_dir`: ``$NUMBA_CACHE_DIR`` or
``$XDG_CACHE_HOME/fishtrack``).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from fishtrack.compiled import cached_njit

#: Result codes of `check_scan` (0: the scan is well formed).
PROBLEMS = {
    1: "an invalid Huffman code",
    2: "the data ends inside the scan",
    3: "a marker inside the entropy-coded data",
    4: "a run of coefficients past the end of a block",
    5: "a DC coefficient out of range",
    6: "bytes left over before a marker (padding not all ones)",
    7: "restart markers out of sequence",
    8: "a coefficient too large for 8-bit samples",
    9: "a zero run ended by an end of block (an encoder writes the end of block alone)",
}


@njit(cache=False, nogil=True)
def _fill(data, pos, buf, nbits):
    """Append whole bytes of entropy-coded data to the bit buffer (up to 56 bits), undoing
    byte stuffing; stop at a marker. Returns (pos, buf, nbits, at_marker)."""
    n = data.shape[0]
    while nbits <= 48 and pos < n:
        byte = data[pos]
        if byte == 0xFF:
            if pos + 1 < n and data[pos + 1] != 0:
                return pos, buf, nbits, True
            pos += 2
        else:
            pos += 1
        buf = (buf << 8) | byte
        nbits += 8
    return pos, buf, nbits, False


@cached_njit
def check_scan(data, pos, lut, maxcode, valptr, mincode, huffval, mcu_comp, dc_tbl, ac_tbl, n_mcus, restart, dc_out):
    """Walk one baseline scan of `data` from byte `pos` (just after the SOS segment).

    Parameters
    ----------
    data : uint8 array (the whole JPEG)
    lut : int32 array (8, 512): per table (DC 0-3, AC 4-7), for the next 9 bits,
        ``length << 8 | symbol`` of a code of up to 9 bits (0: a longer code)
    maxcode, mincode : int32 arrays (8, 17): per table and code length, the largest and
        smallest code (maxcode -1: no code of that length)
    valptr : int32 array (8, 17), huffval : int32 array (8, 256): the symbols
    mcu_comp : int64 array: the component of each block of an MCU
    dc_tbl, ac_tbl : int64 arrays: each component's DC table (0-3) and AC table (4-7)
    n_mcus : int, restart : int (the restart interval in MCUs, 0 for none)
    dc_out : int32 array (n_mcus, len(mcu_comp)), filled with each block's DC coefficient
        (quantised, after the prediction), or of size 0 for none

    Returns
    -------
    (code, mcu, end): code 0 when the scan is well formed (else a key of `PROBLEMS`),
    the MCU where it stopped, and the position of the marker after the scan.
    """
    n = data.shape[0]
    pred = np.zeros(dc_tbl.shape[0], np.int64)
    buf = 0
    nbits = 0
    at_marker = False
    next_rst = 0
    for mcu in range(n_mcus):
        if restart > 0 and mcu > 0 and mcu % restart == 0:
            # the interval ends: fewer than 8 padding ones, then RSTn in sequence
            if not at_marker:
                pos, buf, nbits, at_marker = _fill(data, pos, buf, nbits)
            if nbits >= 8 or not at_marker or (buf & ((1 << nbits) - 1)) != (1 << nbits) - 1:
                return 6, mcu, pos
            while pos + 2 < n and data[pos + 1] == 0xFF:
                pos += 1  # fill bytes
            if data[pos + 1] != 0xD0 + next_rst:
                return 7, mcu, pos
            pos += 2
            buf = 0
            nbits = 0
            at_marker = False
            next_rst = (next_rst + 1) & 7
            for c in range(pred.shape[0]):
                pred[c] = 0
        for b in range(mcu_comp.shape[0]):
            c = mcu_comp[b]
            k = 0
            zrl = False
            while k < 64:
                t = dc_tbl[c] if k == 0 else ac_tbl[c]
                if nbits < 25 and not at_marker:
                    pos, buf, nbits, at_marker = _fill(data, pos, buf, nbits)
                    buf &= (1 << nbits) - 1
                # one Huffman symbol: 9 bits looked up, longer codes bit by bit
                peek = (buf >> (nbits - 9)) & 511 if nbits >= 9 else (buf << (9 - nbits)) & 511
                entry = lut[t, peek]
                sym = -1
                short = False
                if entry:
                    length = entry >> 8
                    if length <= nbits:
                        nbits -= length
                        sym = entry & 255
                    else:
                        short = True
                else:
                    code = 0
                    for length in range(1, 17):
                        if length > nbits:
                            short = True
                            break
                        code = (code << 1) | ((buf >> (nbits - length)) & 1)
                        if code <= maxcode[t, length]:
                            sym = huffval[t, valptr[t, length] + code - mincode[t, length]]
                            nbits -= length
                            break
                if sym < 0:
                    if short:
                        return (3 if at_marker and pos < n else 2), mcu, pos
                    return 1, mcu, pos
                if k == 0:
                    size = sym
                    if size > 11:
                        return 8, mcu, pos
                    k = 1
                else:
                    run = sym >> 4
                    size = sym & 15
                    if size == 0:
                        if run == 15:
                            if k + 16 > 64:
                                return 4, mcu, pos
                            k += 16
                            zrl = True
                            continue
                        if zrl:
                            return 9, mcu, pos
                        break  # end of block
                    if size > 10:
                        return 8, mcu, pos
                    zrl = False
                    k += run
                    if k > 63:
                        return 4, mcu, pos
                    k += 1
                # the value's extra bits
                if size > nbits:
                    return (3 if at_marker and pos < n else 2), mcu, pos
                nbits -= size
                if t < 4:  # DC: the predictor stays in the 8-bit range
                    value = (buf >> nbits) & ((1 << size) - 1)
                    if size > 0 and value < (1 << (size - 1)):
                        value -= (1 << size) - 1
                    pred[c] += value
                    if pred[c] > 2047 or pred[c] < -2048:
                        return 5, mcu, pos
                    if dc_out.size:
                        dc_out[mcu, b] = pred[c]
    # after the last MCU: fewer than 8 padding ones, then a marker other than RSTn
    if not at_marker:
        pos, buf, nbits, at_marker = _fill(data, pos, buf, nbits)
    if nbits >= 8 or (buf & ((1 << nbits) - 1)) != (1 << nbits) - 1:
        return 6, n_mcus, pos
    if not at_marker:
        return 2, n_mcus, pos
    if 0xD0 <= data[pos + 1] <= 0xD7:
        return 6, n_mcus, pos
    return 0, n_mcus, pos
