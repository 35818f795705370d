"""Compiled MAVLink 2 framing for the sim link's hot messages: pack, frame, check and unpack in one call.

The 1 kHz sim link exchanges seven to nine messages a step. Packed and parsed one by one in Python (struct,
header, CRC, truncation: protocol.codec) they cost 2-4 us each, several times that once the caches are cold
between two processes; here a whole step's messages are one compiled call. protocol.codec builds the
layout tables from the generated dialect module and uses these kernels on its fast path; every byte they
write is what protocol.codec and pymavlink write (tests/protocol/test_wirekernel.py).

Layout tables (built by protocol.codec, passed in as arrays, nothing hard-coded here):
    types[v]      the wire type of flat value v (T_* below) of a message's payload, in wire order
    nvals[m]      how many flat values message m has; msgids[m], crc_extra[m]
Values travel as float64: every integer field of these messages fits in 53 bits (time_usec is us).

Pure functions of numpy arrays and integers; with NUMBA_DISABLE_JIT=1 they run as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from protocol import framing
from protocol.jitcache import njit, refresh_stale_caches

T_U8, T_I8, T_U16, T_I16, T_U32, T_I32, T_U64, T_I64, T_F32, T_F64 = range(10)
STRUCT_TYPE = {
    "B": T_U8,
    "b": T_I8,
    "H": T_U16,
    "h": T_I16,
    "I": T_U32,
    "i": T_I32,
    "Q": T_U64,
    "q": T_I64,
    "f": T_F32,
    "d": T_F64,
}
_F32_MAX = 3.4028234663852886e38
_EXACT_INT_MAX = 9007199254740992.0  # 2**53: integers below are exact in float64

# the framing rule (protocol.framing), frozen into the kernels as constants
_MAGIC_V2, _V2_HEADER_LEN, _CRC_LEN = framing.MAGIC_V2, framing.V2_HEADER_LEN, framing.CRC_LEN
_V2_MIN = _V2_HEADER_LEN + _CRC_LEN
_LEN, _INCOMPAT, _COMPAT, _SEQ = framing.LEN, framing.V2_INCOMPAT, framing.V2_COMPAT, framing.V2_SEQ
_SYSID, _COMPID, _MSGID = framing.V2_SYSID, framing.V2_COMPID, framing.V2_MSGID

# parse() results other than a frame count
NOT_SIMPLE = -1  # something the fast path does not handle (MAVLink 1, signed, partial, unknown id, bad CRC)


_U8 = np.uint32(0xFF)
_U16 = np.uint32(0xFFFF)


def _crc_tables() -> np.ndarray:
    """Slicing-by-4 tables of the reflected CRC-16 with polynomial 0x8408 (MCRF4XX): row 0 is the byte-wise
    table, row k the effect of a byte followed by k zero bytes."""
    t = np.zeros((4, 256), np.uint32)
    for i in range(256):
        tmp = (i ^ (i << 4)) & 0xFF
        t[0, i] = ((tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    for k in range(1, 4):
        for i in range(256):
            prev = int(t[k - 1, i])
            t[k, i] = (prev >> 8) ^ int(t[0, prev & 0xFF])
    return t


_CRC_T = _crc_tables()


@njit
def crc_accumulate(buf, start, end, crc):
    """CRC-16/MCRF4XX (MAVLink's x25) of buf[start:end], continuing from crc: four bytes a step through the
    slicing-by-4 tables, the rest byte-wise (uint32 arithmetic)."""
    t = _CRC_T
    c = np.uint32(crc)
    i = start
    while i + 4 <= end:
        c ^= np.uint32(buf[i]) | (np.uint32(buf[i + 1]) << np.uint32(8))
        c = t[3, c & _U8] ^ t[2, c >> np.uint32(8)] ^ t[1, buf[i + 2]] ^ t[0, buf[i + 3]]
        i += 4
    while i < end:
        c = (c >> np.uint32(8)) ^ t[0, (c ^ np.uint32(buf[i])) & _U8]
        i += 1
    return int(c)


@njit
def _crc_byte(crc, b):
    c = np.uint32(crc)
    tmp = (np.uint32(b) ^ c) & _U8
    tmp = (tmp ^ (tmp << np.uint32(4))) & _U8
    return int(((c >> np.uint32(8)) ^ (tmp << np.uint32(8)) ^ (tmp << np.uint32(3)) ^ (tmp >> np.uint32(4))) & _U16)


@njit
def _size(t):
    """Bytes of wire type t."""
    if t <= T_I8:
        return 1
    if t <= T_I16:
        return 2
    if t <= T_I32 or t == T_F32:
        return 4
    return 8


@njit
def _put_int(buf, o, x, size):
    for k in range(size):
        buf[o + k] = x & 0xFF
        x >>= 8
    return o + size


@njit
def encode(src, gather, consts, types, nvals, msgids, crc_extra, seq, sysid, compid, buf):
    """Pack and frame len(msgids) messages into buf (uint8, large enough) as unsigned MAVLink 2 frames.

    Flat value v (over all messages, wire order) is src[gather[v]] when gather[v] >= 0, else consts[v].
    Trailing zero payload bytes are cut (at least one byte stays), as pymavlink does. Returns (bytes
    written, next sequence number), or (-1 - v, seq) when value v cannot be carried (a finite float beyond
    float32, an integer out of its range, NaN for an integer): the caller then reports it."""
    u4 = np.empty(1, np.uint32)
    f4 = u4.view(np.float32)
    f8 = np.empty(1, np.float64)
    b8 = f8.view(np.uint8)
    off = 0
    v = 0
    for m in range(msgids.shape[0]):
        p0 = off + 10
        o = p0
        for _ in range(nvals[m]):
            g = gather[v]
            x = src[g] if g >= 0 else consts[v]
            t = types[v]
            if t == T_F32:
                if math.isfinite(x) and abs(x) > _F32_MAX:
                    return -1 - v, seq
                f4[0] = x
                bits = u4[0]
                buf[o] = bits & _U8
                buf[o + 1] = (bits >> np.uint32(8)) & _U8
                buf[o + 2] = (bits >> np.uint32(16)) & _U8
                buf[o + 3] = bits >> np.uint32(24)
                o += 4
            elif t == T_F64:
                f8[0] = x
                for k in range(8):
                    buf[o + k] = b8[k]
                o += 8
            else:
                if not math.isfinite(x) or x != math.floor(x):
                    return -1 - v, seq
                size = _size(t)
                signed = t < T_F32 and t % 2 == 1  # T_I8, T_I16, T_I32, T_I64
                lim = 2.0 ** (8 * size - 1) if signed else 2.0 ** (8 * size)
                if (signed and (x < -lim or x >= lim)) or (not signed and (x < 0.0 or x >= lim)):
                    return -1 - v, seq
                xi = np.int64(x) if x < 9.2e18 else np.int64(np.uint64(x))
                o = _put_int(buf, o, xi, size)
            v += 1
        end = o
        while end > p0 + 1 and buf[end - 1] == 0:
            end -= 1
        mid = msgids[m]
        buf[off] = _MAGIC_V2
        buf[off + _LEN] = end - p0
        buf[off + _INCOMPAT] = 0
        buf[off + _COMPAT] = 0
        buf[off + _SEQ] = seq
        buf[off + _SYSID] = sysid
        buf[off + _COMPID] = compid
        buf[off + _MSGID] = mid & 0xFF
        buf[off + _MSGID + 1] = (mid >> 8) & 0xFF
        buf[off + _MSGID + 2] = (mid >> 16) & 0xFF
        crc = _crc_byte(crc_accumulate(buf, off + 1, end, 0xFFFF), crc_extra[m])
        buf[end] = crc & 0xFF
        buf[end + 1] = crc >> 8
        off = end + 2
        seq = (seq + 1) & 0xFF
    return off, seq


@njit
def _get_int(buf, base, o, t, plen):
    """Integer of wire type t at payload offset o (payload buf[base:base + plen]; bytes past plen, cut as
    trailing zeros, read as 0), as a float."""
    size = _size(t)
    x = np.uint64(0)
    for k in range(size - 1, -1, -1):
        b = buf[base + o + k] if o + k < plen else np.uint8(0)
        x = (x << np.uint64(8)) | np.uint64(b)
    signed = t < T_F32 and t % 2 == 1  # T_I8, T_I16, T_I32, T_I64
    if signed and (x >> np.uint64(8 * size - 1)) & np.uint64(1):
        return float(np.int64(x) - (np.int64(1) << np.int64(8 * size))) if size < 8 else float(np.int64(x))
    return float(x)


@njit
def parse(buf, n, known_ids, known_ce, unpack_ids, types, nvals, start, hdr, vals):
    """Check and unpack buf[:n] when it is a run of complete, unsigned MAVLink 2 frames of known ids
    (known_ids / known_ce) with good CRCs and nothing else; else NOT_SIMPLE (the caller's general parser
    then handles it, counting what is wrong).

    Frame i: hdr[i] = (msgid, sysid, compid, seq, start, length) (hdr has room for hdr.shape[0] frames,
    more is NOT_SIMPLE). A frame whose id is unpack_ids[j] is unpacked (truncated payloads zero-padded) into
    vals[start[j]:], its types from types[start[j]:] (nvals[j] values). Returns the frame count."""
    u4 = np.empty(1, np.uint32)
    f4 = u4.view(np.float32)
    f8 = np.empty(1, np.float64)
    b8 = f8.view(np.uint8)
    i = 0
    k = 0
    while i < n:
        if n - i < _V2_MIN or buf[i] != _MAGIC_V2 or buf[i + _INCOMPAT] != 0 or k >= hdr.shape[0]:
            return NOT_SIMPLE
        plen = buf[i + _LEN]
        end = i + _V2_HEADER_LEN + plen
        if end + _CRC_LEN > n:
            return NOT_SIMPLE
        mid = buf[i + _MSGID] | (buf[i + _MSGID + 1] << 8) | (buf[i + _MSGID + 2] << 16)
        ce = -1
        for j in range(known_ids.shape[0]):
            if known_ids[j] == mid:
                ce = known_ce[j]
                break
        if ce < 0:
            return NOT_SIMPLE
        crc = _crc_byte(crc_accumulate(buf, i + 1, end, 0xFFFF), ce)
        if crc != (buf[end] | (buf[end + 1] << 8)):
            return NOT_SIMPLE
        hdr[k, 0] = mid
        hdr[k, 1] = buf[i + _SYSID]
        hdr[k, 2] = buf[i + _COMPID]
        hdr[k, 3] = buf[i + _SEQ]
        hdr[k, 4] = i
        hdr[k, 5] = end + _CRC_LEN - i
        base = i + _V2_HEADER_LEN  # the payload, read in place: a field (partly) past plen was cut as zeros
        for j in range(unpack_ids.shape[0]):
            if unpack_ids[j] == mid:
                o = 0
                s0 = start[j]
                for q in range(nvals[j]):
                    t = types[s0 + q]
                    if t == T_F32:
                        if o + 4 <= plen:
                            u4[0] = (
                                np.uint32(buf[base + o])
                                | (np.uint32(buf[base + o + 1]) << np.uint32(8))
                                | (np.uint32(buf[base + o + 2]) << np.uint32(16))
                                | (np.uint32(buf[base + o + 3]) << np.uint32(24))
                            )
                        else:
                            u4[0] = np.uint32(0)
                            for b in range(4):
                                if o + b < plen:
                                    u4[0] |= np.uint32(buf[base + o + b]) << np.uint32(8 * b)
                        vals[s0 + q] = float(f4[0])
                        o += 4
                    elif t == T_F64:
                        for b in range(8):
                            b8[b] = buf[base + o + b] if o + b < plen else 0
                        vals[s0 + q] = f8[0]
                        o += 8
                    elif t == T_U8:
                        vals[s0 + q] = float(buf[base + o]) if o < plen else 0.0
                        o += 1
                    else:
                        vals[s0 + q] = _get_int(buf, base, o, t, plen)
                        o += _size(t)
                break
        k += 1
        i = end + 2
    return k


# --- entry points with packed tables ------------------------------------------------------------------------
# A numba call costs about 0.1 us per array argument to unbox; the callers' int tables therefore travel as
# one int64 array: tab[0..k] are the offsets of k sections, section i = tab[tab[i]:tab[i + 1]].


def pack_tables(*sections) -> np.ndarray:
    """One int64 array holding the sections (sequences of ints) behind a header of k + 1 offsets."""
    k = len(sections)
    offsets = [k + 1]
    for s in sections:
        offsets.append(offsets[-1] + len(s))
    return np.array(offsets + [int(x) for s in sections for x in s], np.int64)


@njit
def _sec(tab, i):
    return tab[tab[i] : tab[i + 1]]


@njit
def encode_packed(src, tab, consts, seq, sysid, compid, buf):
    """`encode` with tab = pack_tables(gather, types, nvals, msgids, crc_extra)."""
    return encode(src, _sec(tab, 0), consts, _sec(tab, 1), _sec(tab, 2), _sec(tab, 3), _sec(tab, 4), seq, sysid,
                  compid, buf)  # fmt: skip


@njit
def parse_packed(buf, n, tab, hdr, vals):
    """`parse` with tab = pack_tables(known_ids, known_ce, unpack_ids, types, nvals, start)."""
    return parse(buf, n, _sec(tab, 0), _sec(tab, 1), _sec(tab, 2), _sec(tab, 3), _sec(tab, 4), _sec(tab, 5), hdr,
                 vals)  # fmt: skip


@njit
def parse_sensor_packed(buf, n, tab, hdr, vals, fvec):
    """`parse_packed` (sections 0-5 of tab), then the check that the chunk is exactly one sensor frame:
    the ids of section 6 once each and in that order, any others from section 7 only, the value slots of
    section 8 (the parts' time_usec) all equal and below 2**53; then fvec[i] = vals[section 9[i]].
    Returns the frame count, or NOT_SIMPLE (fvec then unspecified)."""
    k = parse_packed(buf, n, tab, hdr, vals)
    if k < 0:
        return NOT_SIMPLE
    want, extra, times, index = _sec(tab, 6), _sec(tab, 7), _sec(tab, 8), _sec(tab, 9)
    j = 0
    for i in range(k):
        mid = hdr[i, 0]
        if j < want.shape[0] and mid == want[j]:
            j += 1
            continue
        ok = False
        for e in range(extra.shape[0]):
            if mid == extra[e]:
                ok = True
        if not ok:
            return NOT_SIMPLE
    if j != want.shape[0]:
        return NOT_SIMPLE
    t = vals[times[0]]
    if t >= _EXACT_INT_MAX:  # maybe not exact (2**53 + 1 reads as 2**53): the general parser decides
        return NOT_SIMPLE
    for i in range(1, times.shape[0]):
        if vals[times[i]] != t:
            return NOT_SIMPLE
    for i in range(index.shape[0]):
        fvec[i] = vals[index[i]]
    return k


frame_length = njit(framing.frame_length)  # the one framing rule (protocol.framing), compiled


@njit
def crc_frame(buf, start, end, extra):
    """The MAVLink CRC of a frame: buf[start:end] (from the length byte to the payload's end) then the
    message's CRC extra byte."""
    return _crc_byte(crc_accumulate(buf, start, end, 0xFFFF), extra)


refresh_stale_caches(globals(), "wirekernel", extra=(frame_length,))
