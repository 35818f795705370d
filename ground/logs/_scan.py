"""Compiled kernels of the .tlog reader: record scan with CRC check and resync, columns scattered from payloads.

A .tlog record is an 8-byte big-endian timestamp (Unix microseconds) followed by one raw MAVLink 1 (0xFE)
or MAVLink 2 (0xFD) packet. `scan_records` walks a byte buffer record by record; when a record does not
check out (bad magic, bad CRC) it slides forward one byte at a time until it finds the next plausible
record (8 bytes, a magic byte, a packet whose CRC checks out, or for an id we do not know a timestamp close
to the last good one followed by another magic byte), counting every byte it skipped.

The CRC is protocol.wirekernel's (`crc_frame`); the framing here is of .tlog records (a timestamp, then a
MAVLink 1 or 2 packet, with resync over garbage and unknown ids), which the sim link's and the GCS link's
parsers do not do. The kernels are compiled with numba (cache=True); with NUMBA_DISABLE_JIT=1 they run as plain Python
(slowly) and give the same results.
"""

from __future__ import annotations

import numpy as np

from protocol import framing
from protocol.framing import MAGIC_V1, MAGIC_V2, SIGNATURE_LEN
from protocol.jitcache import njit, refresh_stale_caches
from protocol.wirekernel import crc_frame

# the framing rule is protocol.framing's: its lengths and offsets, here from the record's first byte (the
# 8-byte time stamp comes before the magic byte)
_H2, _H1 = framing.V2_HEADER_LEN, framing.V1_HEADER_LEN
_LEN = 8 + framing.LEN
_INC = 8 + framing.V2_INCOMPAT
_SIGNED = framing.IFLAG_SIGNED
_MID2, _SYS2, _CMP2 = 8 + framing.V2_MSGID, 8 + framing.V2_SYSID, 8 + framing.V2_COMPID
_MID1, _SYS1, _CMP1 = 8 + framing.V1_MSGID, 8 + framing.V1_SYSID, 8 + framing.V1_COMPID
MAX_RECORD = 8 + framing.MAX_FRAME_LEN  # bytes of the longest possible record
MIN_RECORD = 8 + framing.V1_HEADER_LEN + framing.CRC_LEN  # MAVLink 1, empty payload
N_IDS = 1 << 16  # ids >= 65536 are counted as unknown without a table entry
PLAUSIBLE_DT_US = 3 * 24 * 3600 * 1_000_000  # pymavlink's tlog resync window: 3 days

# counters (indices into the int64 counter array)
C_KNOWN = 0  # records of a message id the dialect knows, CRC good
C_UNKNOWN = 1  # well-framed records of an id the dialect does not know (skipped)
C_BAD_CRC = 2  # records with a known id and a bad CRC (their bytes count as garbage)
C_GARBAGE = 3  # bytes skipped while resynchronising
C_RESYNC = 4  # times the scan lost sync
C_TRUNCATED = 5  # bytes of an incomplete last record (end of file)
C_V1 = 6  # MAVLink 1 packets among the known records
C_SIGNED = 7  # signed MAVLink 2 packets among the known records
C_UNKNOWN_HIGH = 8  # unknown records with an id >= 65536
N_COUNTERS = 9


@njit
def _ts(buf, p):
    t = np.uint64(0)
    for k in range(8):
        t = (t << np.uint64(8)) | np.uint64(buf[p + k])
    return t


@njit
def _close(a, b, window):
    if a >= b:
        return a - b <= window
    return b - a <= window


@njit
def scan_records(
    buf,
    n,
    final,
    crc_extra,
    state,
    counters,
    unknown_counts,
    out_poff,
    out_plen,
    out_msgid,
    out_ts,
    out_sys,
    out_comp,
):
    """Scan buf[0:n]. Emits one row per good record of a known id into the out_* arrays.

    state (uint64[3]): [in_sync (0/1), have_last_ts (0/1), last_ts]; updated in place.
    Returns (number of rows emitted, offset where the scan stopped). When `final` is false the scan stops
    at the first record that may continue past n (the caller carries the bytes from there to the next
    buffer); when it is true an incomplete record at the end counts as truncated (if in sync) or garbage.
    """
    window = np.uint64(PLAUSIBLE_DT_US)
    in_sync = state[0] != 0
    have_last = state[1] != 0
    last_ts = np.uint64(state[2])
    k = 0
    p = 0
    while True:
        if p + 9 > n:
            break
        magic = buf[p + 8]
        ok = False
        incomplete = False
        total = 0
        if magic == MAGIC_V2 or magic == MAGIC_V1:  # noqa: SIM109 (numba)
            if magic == MAGIC_V2:
                hdr = _H2
            else:
                hdr = _H1
            if p + 8 + hdr > n:
                incomplete = True
            else:
                plen = np.int64(buf[p + _LEN])
                if magic == MAGIC_V2:
                    inc = buf[p + _INC]
                    sig = SIGNATURE_LEN if (inc & _SIGNED) != 0 else 0
                    msgid = (np.int64(buf[p + _MID2]) | (np.int64(buf[p + _MID2 + 1]) << 8)
                             | (np.int64(buf[p + _MID2 + 2]) << 16))  # fmt: skip
                    sysid = buf[p + _SYS2]
                    compid = buf[p + _CMP2]
                else:
                    sig = 0
                    msgid = np.int64(buf[p + _MID1])
                    sysid = buf[p + _SYS1]
                    compid = buf[p + _CMP1]
                total = hdr + plen + framing.CRC_LEN + sig
                end = p + 8 + total
                if end > n:
                    incomplete = True
                else:
                    ts = _ts(buf, p)
                    extra = -1
                    if msgid < N_IDS:
                        extra = crc_extra[msgid]
                    if extra >= 0:
                        crc = crc_frame(buf, p + _LEN, p + 8 + hdr + plen, extra)
                        got = np.int64(buf[p + 8 + hdr + plen]) | (np.int64(buf[p + 8 + hdr + plen + 1]) << 8)
                        if crc == got:
                            ok = True
                            out_poff[k] = p + 8 + hdr
                            out_plen[k] = plen
                            out_msgid[k] = msgid
                            out_ts[k] = ts
                            out_sys[k] = sysid
                            out_comp[k] = compid
                            k += 1
                            counters[C_KNOWN] += 1
                            if magic == MAGIC_V1:
                                counters[C_V1] += 1
                            if sig != 0:
                                counters[C_SIGNED] += 1
                        elif in_sync:
                            counters[C_BAD_CRC] += 1
                    else:
                        plausible = (not have_last) or _close(ts, last_ts, window)
                        if plausible and not in_sync:
                            # resyncing onto an id we cannot CRC-check: also require a record after it
                            if end == n:
                                plausible = final
                                if not final:
                                    incomplete = True
                            elif end + 9 > n:
                                plausible = False
                                if not final:
                                    incomplete = True
                            else:
                                nm = buf[end + 8]
                                plausible = nm == MAGIC_V2 or nm == MAGIC_V1  # noqa: SIM109
                        if plausible and not incomplete:
                            ok = True
                            counters[C_UNKNOWN] += 1
                            if msgid < N_IDS:
                                unknown_counts[msgid] += 1
                            else:
                                counters[C_UNKNOWN_HIGH] += 1
                    if ok:
                        have_last = True
                        last_ts = ts
        if incomplete:
            if not final:
                break
            if in_sync:
                counters[C_TRUNCATED] += n - p
                p = n
                break
        if ok:
            in_sync = True
            p += 8 + total
        else:
            if in_sync:
                counters[C_RESYNC] += 1
            in_sync = False
            counters[C_GARBAGE] += 1
            p += 1
    if final and p < n:
        if in_sync:
            counters[C_TRUNCATED] += n - p
        else:
            counters[C_GARBAGE] += n - p
        p = n
    state[0] = 1 if in_sync else 0
    state[1] = 1 if have_last else 0
    state[2] = last_ts
    return k, p


@njit
def crc_rows(rows, start, stop, extra, out):
    """out[r] = MAVLink CRC of rows[r, start:stop] followed by the CRC extra byte (for writing packets in
    bulk: rows hold equal-length packets, start = 1 skips the magic byte)."""
    for r in range(rows.shape[0]):
        out[r] = crc_frame(rows[r], start, stop, extra)


@njit
def frame_records(
    buf,
    n,
    final,
    crc_extra,
    state,
    counters,
    unknown_counts,
    out_poff,
    out_plen,
    out_msgid,
    out_ts,
    out_sys,
    out_comp,
):
    """Fast path of `scan_records` for a buffer that is in sync: framing and CRC (protocol.wirekernel's) in
    one pass, no resync. Returns (rows, stop offset, clean, unknown records); clean is False as soon as a
    record does not frame or check out (bad magic, bad CRC, implausible unknown record, an incomplete last
    record), and the caller then falls back to `scan_records` for the whole buffer. `state`, `counters` and
    `unknown_counts` are scratch copies that the caller keeps only if the buffer is clean."""
    window = np.uint64(PLAUSIBLE_DT_US)
    have_last = state[1] != 0
    last_ts = np.uint64(state[2])
    k = 0
    p = 0
    n_unknown = 0
    while p + 9 <= n:
        magic = buf[p + 8]
        if magic == MAGIC_V2:
            hdr = _H2
        elif magic == MAGIC_V1:
            hdr = _H1
        else:
            return k, p, False, n_unknown
        if p + 8 + hdr > n:
            break
        plen = np.int64(buf[p + _LEN])
        if magic == MAGIC_V2:
            sig = SIGNATURE_LEN if (buf[p + _INC] & _SIGNED) != 0 else 0
            msgid = (np.int64(buf[p + _MID2]) | (np.int64(buf[p + _MID2 + 1]) << 8)
                     | (np.int64(buf[p + _MID2 + 2]) << 16))  # fmt: skip
            sysid = buf[p + _SYS2]
            compid = buf[p + _CMP2]
        else:
            sig = 0
            msgid = np.int64(buf[p + _MID1])
            sysid = buf[p + _SYS1]
            compid = buf[p + _CMP1]
        end = p + 8 + hdr + plen + framing.CRC_LEN + sig
        if end > n:
            break
        ts = _ts(buf, p)
        extra = -1
        if msgid < N_IDS:
            extra = crc_extra[msgid]
        if extra >= 0:
            e = p + 8 + hdr + plen
            if crc_frame(buf, p + _LEN, e, extra) != (np.int64(buf[e]) | (np.int64(buf[e + 1]) << 8)):
                return k, p, False, n_unknown
            out_poff[k] = p + 8 + hdr
            out_plen[k] = plen
            out_msgid[k] = msgid
            out_ts[k] = ts
            out_sys[k] = sysid
            out_comp[k] = compid
            k += 1
            counters[C_KNOWN] += 1
            if magic == MAGIC_V1:
                counters[C_V1] += 1
            if sig != 0:
                counters[C_SIGNED] += 1
        else:
            if have_last and not _close(ts, last_ts, window):
                return k, p, False, n_unknown
            n_unknown += 1
            counters[C_UNKNOWN] += 1
            if msgid < N_IDS:
                unknown_counts[msgid] += 1
            else:
                counters[C_UNKNOWN_HIGH] += 1
        have_last = True
        last_ts = ts
        p = end
    if final and p < n:
        return k, p, False, n_unknown  # an incomplete last record: let the exact scan count it
    state[0] = 1
    state[1] = 1 if have_last else 0
    state[2] = last_ts
    return k, p, True, n_unknown


@njit
def count_ids(msgid, sysid, compid, k, id_counts, sys_counts):
    """id_counts[msgid[i]] += 1 and sys_counts[sysid[i] << 8 | compid[i]] += 1 for the first k rows."""
    for i in range(k):
        id_counts[msgid[i]] += 1
        sys_counts[(np.int64(sysid[i]) << 8) | np.int64(compid[i])] += 1


SRC_T_LOG = -1  # scatter_columns' col_src codes of the record's own columns: tlog timestamp (int64 LE, 8 bytes)
SRC_SYSID = -2  # the packet's system id (1 byte)
SRC_COMPID = -3  # the packet's component id (1 byte)


@njit
def scatter_columns(buf, poff, plen, msgid, ts, sysid, compid, k, plan_of_id, col_start, col_src, col_len, col_base,
                    rows, arena):  # fmt: skip
    """Decode the first k scanned records straight into columns: record i of a message id with a plan
    (j = plan_of_id[id] >= 0) is row r = rows[j] (then rows[j] += 1) of each of its columns c in
    col_start[j]:col_start[j + 1], whose bytes go to arena[col_base[c] + r * col_len[c]:][:col_len[c]]:
    payload bytes col_src[c]... (zero past the payload's length: MAVLink 2 cuts trailing zeros), or, for
    col_src SRC_*, the record's timestamp, system or component id. No per-record Python, no intermediate
    copy of the payloads."""
    # unsigned offsets: numba then skips the negative-index wrap-around of every byte access (about twice
    # as fast); every operand of the offset arithmetic is uint64 (uint64 with int64 would be float64)
    one = np.uint64(1)
    for i in range(k):
        j = plan_of_id[msgid[i]]
        if j < 0:
            continue
        r = np.uint64(rows[j])
        rows[j] += 1
        o = np.uint64(poff[i])
        m = np.uint64(plen[i])
        for c in range(col_start[j], col_start[j + 1]):
            n = np.uint64(col_len[c])
            d = np.uint64(col_base[c]) + r * n
            s = col_src[c]
            if s >= 0:
                su = np.uint64(s)
                b = np.uint64(0)
                if su + n <= m:
                    while b < n:
                        arena[d + b] = buf[o + su + b]
                        b += one
                else:
                    while b < n:
                        arena[d + b] = buf[o + su + b] if su + b < m else 0
                        b += one
            elif s == SRC_T_LOG:
                t = ts[i]
                for q in range(8):
                    arena[d + np.uint64(q)] = (t >> np.uint64(8 * q)) & np.uint64(0xFF)
            elif s == SRC_SYSID:
                arena[d] = sysid[i]
            else:
                arena[d] = compid[i]


refresh_stale_caches(globals(), "scan")  # its cache follows protocol.wirekernel's CRC
