"""Fast .tlog reader: per-message column arrays (numpy) for analysis.

A .tlog is, for each message, an 8-byte big-endian Unix-microsecond timestamp followed by the raw MAVLink
packet, as pymavlink and MAVProxy write it. `read_tlog` reads the file in chunks, scans the records with a
compiled kernel (CRC check, resync after garbage, truncated last record, unknown ids: all counted in
`ReadStats`) and decodes the good records of each chunk straight into columns with a second one
(`_scan.scatter_columns`: the bytes of each field asked for, at its offset in the wire layout built from
pymavlink's generated class metadata: wire order, types, array lengths, CRC extra), so any message of the
dialect (common.xml and ours) is decoded, not a hand-written list, and nothing is done per record in Python.

pymavlink stays the reference: tests/ground/test_logs_reader.py checks that both agree on every field of
every message.

Times: `TlogData.time_s(name)` is the message's own clock where it has one (`time_usec` in µs or
`time_boot_ms` in ms: simulated time in our logs), else the record's tlog timestamp mapped onto that clock
by interpolation between records that carry both, else seconds since the first record.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ground.logs import _scan
from ground.logs.errors import TlogError, check_path
from protocol.mav import dialect

log = logging.getLogger(__name__)

__all__ = ["TlogError", "TlogData", "MessageColumns", "ReadStats", "read_tlog", "SCHEMAS", "SCHEMA_BY_NAME"]

DEFAULT_CHUNK_BYTES = 16 << 20
EPOCH_LIKE_S = 1e8  # an own time beyond this (3 years) is Unix time, not simulated or boot time

_NP_TYPES = {
    "float": "<f4",
    "double": "<f8",
    "char": "S",
    "int8_t": "i1",
    "uint8_t": "u1",
    "uint8_t_mavlink_version": "u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
}


@dataclass(frozen=True)
class MessageSchema:
    """Wire layout of one message type, from pymavlink's generated class."""

    name: str
    msgid: int
    crc_extra: int
    dtype: np.dtype  # packed little-endian structured dtype over the full (untruncated) payload
    fieldnames: tuple[str, ...]  # XML order (pymavlink's attribute order)
    units: Mapping[str, str]

    @property
    def width(self) -> int:
        return self.dtype.itemsize

    @property
    def time_field(self) -> str | None:
        for f in ("time_usec", "time_boot_ms"):
            if f in self.fieldnames:
                return f
        return None


def _schema_of(cls) -> MessageSchema:
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    fields = []
    for name, alen in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        t = _NP_TYPES[types[name]]
        if t == "S":
            fields.append((name, f"S{max(alen, 1)}"))
        elif alen:
            fields.append((name, t, (alen,)))
        else:
            fields.append((name, t))
    dt = np.dtype(fields)
    if dt.itemsize != cls.unpacker.size:
        raise AssertionError(f"{cls.msgname}: dtype size {dt.itemsize} != pymavlink {cls.unpacker.size}")
    return MessageSchema(
        name=cls.msgname,
        msgid=cls.id,
        crc_extra=cls.crc_extra,
        dtype=dt,
        fieldnames=tuple(cls.fieldnames),
        units=dict(cls.fieldunits_by_name),
    )


SCHEMAS: dict[int, MessageSchema] = {mid: _schema_of(cls) for mid, cls in dialect.mavlink_map.items()}
SCHEMA_BY_NAME: dict[str, MessageSchema] = {s.name: s for s in SCHEMAS.values()}

_CRC_EXTRA = np.full(_scan.N_IDS, -1, dtype=np.int16)
for _mid, _s in SCHEMAS.items():
    if _mid < _scan.N_IDS:
        _CRC_EXTRA[_mid] = _s.crc_extra


@dataclass
class ReadStats:
    """What the reader saw and what it skipped."""

    file_bytes: int = 0
    records: int = 0  # good records of known ids (decoded or not selected)
    decoded: int = 0  # records decoded into columns (selected message types)
    unknown_records: int = 0  # well-framed records of ids the dialect does not know
    unknown_ids: dict[int, int] = field(default_factory=dict)  # id -> count (ids < 65536)
    bad_crc: int = 0  # records of known ids whose CRC did not match
    garbage_bytes: int = 0  # bytes skipped while resynchronising (including bad-CRC records)
    resyncs: int = 0  # times the scan lost sync and searched for the next record
    truncated_bytes: int = 0  # bytes of an incomplete last record
    mavlink1: int = 0
    signed: int = 0
    counts: dict[str, int] = field(default_factory=dict)  # message name -> good records
    systems: dict[tuple[int, int], int] = field(default_factory=dict)  # (sysid, compid) -> good records

    @property
    def truncated(self) -> bool:
        return self.truncated_bytes > 0

    @property
    def clean(self) -> bool:
        return not (self.unknown_records or self.bad_crc or self.garbage_bytes or self.truncated_bytes)

    def to_dict(self) -> dict:
        return {
            "file_bytes": self.file_bytes,
            "records": self.records,
            "decoded": self.decoded,
            "unknown_records": self.unknown_records,
            "unknown_ids": {str(k): v for k, v in sorted(self.unknown_ids.items())},
            "bad_crc": self.bad_crc,
            "garbage_bytes": self.garbage_bytes,
            "resyncs": self.resyncs,
            "truncated_bytes": self.truncated_bytes,
            "mavlink1": self.mavlink1,
            "signed": self.signed,
            "counts": dict(sorted(self.counts.items())),
            "systems": {f"{a}/{b}": n for (a, b), n in sorted(self.systems.items())},
        }


@dataclass
class MessageColumns:
    """All decoded records of one message type, as columns.

    `fields[name]` is a 1-D array (scalars) or 2-D (n, len) for fixed-length arrays; char arrays are numpy
    bytes ('S<len>'; use `text()` for pymavlink's str). `t_log_us` is the tlog timestamp of each record
    (Unix µs), `sysid`/`compid` the packet's source.
    """

    schema: MessageSchema
    fields: dict[str, np.ndarray]
    t_log_us: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray

    @property
    def name(self) -> str:
        return self.schema.name

    def __len__(self) -> int:
        return int(self.t_log_us.size)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.fields[key]

    def __contains__(self, key: str) -> bool:
        return key in self.fields

    @property
    def has_own_time(self) -> bool:
        tf = self.schema.time_field
        return tf is not None and tf in self.fields

    def own_time_bounds_s(self) -> tuple[float, float] | None:
        """(first, last) of the message's own clock in seconds, without building the time array."""
        if not self.has_own_time or not len(self):
            return None
        tf = self.schema.time_field
        scale = 1e-6 if tf == "time_usec" else 1e-3
        v = self.fields[tf]
        return float(v.min()) * scale, float(v.max()) * scale

    def own_time_s(self) -> np.ndarray | None:
        """The message's own clock in seconds (time_usec or time_boot_ms), or None."""
        tf = self.schema.time_field
        if tf is None or tf not in self.fields:
            return None
        scale = 1e-6 if tf == "time_usec" else 1e-3
        return self.fields[tf].astype(np.float64) * scale

    def text(self, key: str) -> list[str]:
        """A char-array field decoded as pymavlink does (up to the first NUL, ASCII, errors replaced)."""
        return [b.split(b"\x00", 1)[0].decode("ascii", errors="replace") for b in self.fields[key].tolist()]

    def select(self, mask: np.ndarray) -> MessageColumns:
        return MessageColumns(
            self.schema,
            {k: v[mask] for k, v in self.fields.items()},
            self.t_log_us[mask],
            self.sysid[mask],
            self.compid[mask],
        )


@dataclass
class TlogData:
    path: str
    stats: ReadStats
    messages: dict[str, MessageColumns]
    _clock: tuple[np.ndarray, np.ndarray] | None = None

    def __contains__(self, name: str) -> bool:
        return name in self.messages and len(self.messages[name]) > 0

    def __getitem__(self, name: str) -> MessageColumns:
        return self.messages[name]

    def get(self, name: str) -> MessageColumns | None:
        m = self.messages.get(name)
        return m if m is not None and len(m) else None

    def clock(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(tlog µs, own-clock s) pairs from records that carry an own time, sorted by tlog time; used to
        place messages without their own time on the same clock."""
        if self._clock is None:
            t_log, t_own = [], []
            keep = set(self.run_clock_messages())
            for m in self.messages.values():
                if m.name not in keep:
                    continue
                # sample at most ~2000 points per type: enough for a piecewise-linear map
                step = max(1, len(m) // 2000)
                tf = m.schema.time_field
                scale = 1e-6 if tf == "time_usec" else 1e-3
                t_log.append(m.t_log_us[::step].astype(np.float64))
                t_own.append(m.fields[tf][::step].astype(np.float64) * scale)
            if not t_log:
                return None
            tl = np.concatenate(t_log)
            to = np.concatenate(t_own)
            order = np.argsort(tl, kind="stable")
            tl, to = tl[order], to[order]
            # our own clock never runs backwards: a running max removes boot-time resets of other streams
            to = np.maximum.accumulate(to)
            self._clock = (tl, to)
        return self._clock

    def run_clock_messages(self) -> list[str]:
        """Messages whose own time is the run's clock (simulated or boot time). A time_usec that holds Unix
        time (allowed by some common messages, e.g. GPS_RAW_INT) is left out while boot-time clocks exist."""
        timed = {n: m.own_time_bounds_s() for n, m in self.messages.items() if m.has_own_time and len(m)}
        boot = [n for n, b in timed.items() if b[1] < EPOCH_LIKE_S]
        return boot if boot else list(timed)

    def time_s(self, name: str) -> np.ndarray:
        """Analysis time of each record of `name` in seconds (see the module docstring)."""
        m = self.messages[name]
        own = m.own_time_s()
        if own is not None:
            return own
        c = self.clock()
        if c is not None:
            return np.interp(m.t_log_us.astype(np.float64), c[0], c[1])
        t0 = min(int(x.t_log_us[0]) for x in self.messages.values() if len(x))
        return (m.t_log_us.astype(np.float64) - t0) * 1e-6

    def log_time_span_s(self) -> float:
        lo = [int(m.t_log_us.min()) for m in self.messages.values() if len(m)]
        hi = [int(m.t_log_us.max()) for m in self.messages.values() if len(m)]
        return (max(hi) - min(lo)) * 1e-6 if lo else 0.0


_COL_RE = re.compile(r"^(\w+)(?:\[(\d*):(\d*)\])?$")


def _parse_columns(schema: MessageSchema, wanted: Sequence[str] | None) -> list[tuple[str, slice | None]]:
    names = schema.dtype.names or ()
    if wanted is None:
        return [(n, None) for n in names]
    out: list[tuple[str, slice | None]] = []
    tf = schema.time_field
    if tf and tf not in [w.split("[")[0] for w in wanted]:
        out.append((tf, None))
    for w in wanted:
        m = _COL_RE.match(w)
        if not m or m.group(1) not in names:
            raise KeyError(f"{schema.name} has no field {w!r}")
        sl = None
        if m.group(2) is not None or m.group(3) is not None:
            a = int(m.group(2)) if m.group(2) else None
            b = int(m.group(3)) if m.group(3) else None
            sl = slice(a, b)
        out.append((m.group(1), sl))
    return out


def read_tlog(
    path: str | os.PathLike,
    messages: Iterable[str] | None = None,
    columns: Mapping[str, Sequence[str]] | None = None,
    chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    require_records: bool = True,
    writer=None,
    on_chunk=None,
) -> TlogData:
    """Read a .tlog into per-message columns.

    messages: names of the message types to decode (default: all types present); other good records are
        only counted. columns: per message name, the fields to keep (default all), where an array field may
        be cut as "controls[0:6]"; the message's time field is always kept.
    writer: `writer(schema, estimated_rows)` -> an object with `append(arrays)` (the columns of one chunk of
        records, arrays keyed by field and "__t_log_us", "__sysid", "__compid": contiguous views into a buffer
        that the next chunk reuses, so a writer copies what it keeps) and `finish()`; when given,
        the decoded columns go to it chunk by chunk (ground.logs.cache writes them to disk: bounded memory)
        and the returned TlogData holds what each finish() returned (None: no columns kept in memory).
    on_chunk: called with no argument after each chunk's records went to the writers.
    Raises TlogError for a missing file, a directory, an empty file, or (require_records) a file with no
    valid MAVLink record.
    """
    p = check_path(path)
    size = os.path.getsize(p)
    stats = ReadStats(file_bytes=size)
    want_ids: set[int] | None = None
    if messages is not None:
        want_ids = set()
        for name in messages:
            if name not in SCHEMA_BY_NAME:
                raise KeyError(f"unknown message {name!r}")
            want_ids.add(SCHEMA_BY_NAME[name].msgid)
    columns = dict(columns or {})

    counters = np.zeros(_scan.N_COUNTERS, dtype=np.int64)
    unknown_counts = np.zeros(_scan.N_IDS, dtype=np.int64)
    state = np.array([1, 0, 0], dtype=np.uint64)
    max_rows = (chunk_bytes + _scan.MAX_RECORD) // _scan.MIN_RECORD + 1
    scratch = (np.zeros(_scan.N_IDS, dtype=np.int64), np.zeros(_scan.N_COUNTERS, dtype=np.int64))
    make = writer if writer is not None else (lambda _schema, est: _Growing(est))
    progress = [0, size]  # bytes read so far, file size: to size the column buffers
    dec = _Decoder(want_ids, columns, make, progress)

    # Two buffers, each with its scan's rows: while the records of one chunk are decoded and written (this
    # thread), the next chunk is read and scanned (framing and CRC, the larger half of the work) in a
    # worker thread: the compiled kernels and the file reads release the GIL. The bytes carried over from a
    # chunk (an incomplete record, at most MAX_RECORD + 8 bytes) go to the front of the next buffer.
    slots = [_Slot(chunk_bytes, max_rows), _Slot(chunk_bytes, max_rows)]

    def fill(slot: _Slot, prev: _Slot | None, prev_stop: int, prev_n: int, done: int):
        n_carry = prev_n - prev_stop if prev is not None else 0
        if n_carry:
            slot.space[:n_carry] = prev.space[prev_stop:prev_n]
        got = f.readinto(memoryview(slot.space)[n_carry : n_carry + chunk_bytes])
        done += got
        final = done >= size or got < chunk_bytes
        n = n_carry + got
        k, stop = _scan_chunk(slot.space[:n], n, final, state, counters, unknown_counts, scratch, *slot.rows)
        return n, k, stop, final, done

    pool = None
    try:
        with open(p, "rb") as f:
            cur = slots[0]
            n, k, stop, final, done = fill(cur, None, 0, 0, 0)
            while True:
                nxt = None
                if not final:
                    if pool is None:
                        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tlog-scan")
                    other = slots[1] if cur is slots[0] else slots[0]
                    nxt = pool.submit(fill, other, cur, stop, n, done)
                progress[0] = done
                try:
                    if k:
                        dec.chunk(cur.space[:n], k, *cur.rows)
                    if on_chunk is not None:
                        on_chunk()
                except BaseException:
                    if nxt is not None:
                        nxt.cancel()
                        with contextlib.suppress(BaseException):
                            nxt.result()
                    raise
                if nxt is None:
                    break
                n, k, stop, final, done = nxt.result()
                cur = other
    finally:
        if pool is not None:
            pool.shutdown(wait=True)

    stats.records = int(counters[_scan.C_KNOWN])
    stats.unknown_records = int(counters[_scan.C_UNKNOWN])
    stats.bad_crc = int(counters[_scan.C_BAD_CRC])
    stats.garbage_bytes = int(counters[_scan.C_GARBAGE])
    stats.resyncs = int(counters[_scan.C_RESYNC])
    stats.truncated_bytes = int(counters[_scan.C_TRUNCATED])
    stats.mavlink1 = int(counters[_scan.C_V1])
    stats.signed = int(counters[_scan.C_SIGNED])
    nz = np.nonzero(unknown_counts)[0]
    stats.unknown_ids = {int(i): int(unknown_counts[i]) for i in nz}
    if counters[_scan.C_UNKNOWN_HIGH]:
        stats.unknown_ids[-1] = int(counters[_scan.C_UNKNOWN_HIGH])
    total_counts, sys_counts, parts = dec.total_counts, dec.sys_counts, dec.parts
    stats.counts = {SCHEMAS[mid].name: c for mid, c in total_counts.items()}
    stats.systems = {(int(i) >> 8, int(i) & 0xFF): int(sys_counts[i]) for i in np.nonzero(sys_counts)[0]}

    out: dict[str, MessageColumns] = {}
    for mid in list(parts):
        schema = SCHEMAS[mid]
        merged = parts.pop(mid).finish()
        stats.decoded += int(total_counts.get(mid, 0))
        if merged is None:  # the writer kept the columns (on disk)
            continue
        t_log = merged.pop("__t_log_us")
        sy = merged.pop("__sysid")
        co = merged.pop("__compid")
        out[schema.name] = MessageColumns(schema, merged, t_log, sy, co)
    if require_records and stats.records == 0 and stats.unknown_records == 0:
        raise TlogError(f"{p}: not a MAVLink .tlog (no valid record in {size} bytes)")
    return TlogData(path=p, stats=stats, messages=out)


def _scan_chunk(buf, n, final, state, counters, unknown_counts, scratch, poff, plen, msgid, ts, sysid, compid):
    """Scan one buffer: the fast path (framing and CRC, no resync) while the log is clean, the exact
    record-by-record scan (resync, bad CRCs, truncation) otherwise. Both give the same rows and counts."""
    if state[0] == 1:
        unk, cnt = scratch
        st = state.copy()
        cnt[:] = 0
        k, stop, clean, n_unknown = _scan.frame_records(
            buf, n, final, _CRC_EXTRA, st, cnt, unk, poff, plen, msgid, ts, sysid, compid
        )
        if clean:
            state[:] = st
            counters += cnt
            if n_unknown:
                unknown_counts += unk
                unk[:] = 0
            return k, stop
        if n_unknown:
            unk[:] = 0
    return _scan.scan_records(
        buf, n, final, _CRC_EXTRA, state, counters, unknown_counts, poff, plen, msgid, ts, sysid, compid
    )


class _Slot:
    """A read buffer and the rows its scan gives (payload offset, length, id, tlog time, system, component)."""

    def __init__(self, chunk_bytes: int, max_rows: int):
        self.space = np.empty(chunk_bytes + 2 * _scan.MAX_RECORD + 16, dtype=np.uint8)
        self.rows = tuple(np.empty(max_rows, dtype=t) for t in (np.int64, np.int32, np.int32, np.uint64, np.uint8,
                                                                 np.uint8))  # fmt: skip


class _Plan:
    """How to decode one message type: its columns (those asked for, then the record's timestamp, system and
    component id), each as the payload bytes it takes (`src`, `nbytes`: scatter_columns' tables), its
    dtype and the shape of one row."""

    def __init__(self, schema: MessageSchema, columns: list[tuple[str, slice | None]]):
        self.schema = schema
        self.cols: list[tuple[str, np.dtype, tuple[int, ...], int, int]] = []  # name, dtype, row shape, src, nbytes
        for name, sl in columns:
            ft, off = schema.dtype.fields[name][:2]
            base, shape = ft.base, ft.shape
            if sl is not None:
                if not shape:
                    raise KeyError(f"{schema.name}.{name} is not an array: no [a:b]")
                a, b, _ = sl.indices(shape[0])
                b = max(a, b)
                off += a * base.itemsize
                shape = (b - a,)
            nbytes = base.itemsize * int(np.prod(shape, dtype=np.int64))
            self.cols.append((name, base, tuple(shape), off, nbytes))
        self.cols += [("__t_log_us", np.dtype("<i8"), (), _scan.SRC_T_LOG, 8),
                      ("__sysid", np.dtype("u1"), (), _scan.SRC_SYSID, 1),
                      ("__compid", np.dtype("u1"), (), _scan.SRC_COMPID, 1)]  # fmt: skip


class _Growing:
    """Column buffers of one message type, sized from the first chunk's share of the file (so that a
    uniform log is decoded straight into arrays of the right size) and grown by 1.5x when needed. Few
    large arrays instead of many chunk-sized pieces: the memory is returned to the system when freed."""

    def __init__(self, estimate: int):
        self.cap = max(16, estimate)
        self.n = 0
        self.cols: dict[str, np.ndarray] = {}

    def append(self, arrays: dict[str, np.ndarray]) -> None:
        c = len(next(iter(arrays.values())))
        if self.n + c > self.cap:
            self.cap = max(self.n + c, int(self.cap * 1.5))
            for k, v in self.cols.items():
                grown = np.empty((self.cap, *v.shape[1:]), dtype=v.dtype)
                grown[: self.n] = v[: self.n]
                self.cols[k] = grown
        for k, v in arrays.items():
            dst = self.cols.get(k)
            if dst is None:
                dst = self.cols[k] = np.empty((self.cap, *v.shape[1:]), dtype=v.dtype)
            dst[self.n : self.n + c] = v
        self.n += c

    def finish(self) -> dict[str, np.ndarray]:
        out = {}
        for k in list(self.cols):
            v = self.cols.pop(k)
            # trim: a copy only when much capacity is unused
            out[k] = v[: self.n].copy() if self.n < 0.9 * self.cap else v[: self.n]
            del v
        return out


class _Decoder:
    """The decoding tables of the message types met so far (one _Plan each, numbered in order of first
    appearance) and the chunk's column arena, reused from chunk to chunk: `chunk` decodes one scanned
    buffer with two compiled passes (count_ids, scatter_columns) and hands each type's columns (views into
    the arena, valid until the next chunk) to its destination."""

    def __init__(self, want_ids, columns, make, progress):
        self.want_ids, self.columns, self.make, self.progress = want_ids, columns, make, progress
        self.plan_of_id = np.full(_scan.N_IDS, -1, dtype=np.int32)
        self.plans: list[_Plan] = []
        self.ids: list[int] = []
        self.dests: list = []
        self.parts: dict[int, object] = {}  # msgid -> destination (read_tlog's `parts`)
        self.total_counts: dict[int, int] = {}
        self.id_counts = np.zeros(_scan.N_IDS, dtype=np.int64)
        self.sys_counts = np.zeros(1 << 16, dtype=np.int64)  # records per (sysid << 8 | compid)
        self._tables()
        self.arena = np.empty(0, dtype=np.uint8)

    def _tables(self) -> None:
        cols = [c for p in self.plans for c in p.cols]
        self.col_start = np.cumsum([0] + [len(p.cols) for p in self.plans]).astype(np.int64)
        self.col_plan = np.repeat(np.arange(len(self.plans), dtype=np.int64), [len(p.cols) for p in self.plans])
        self.col_src = np.array([c[3] for c in cols], dtype=np.int64)
        self.col_len = np.array([c[4] for c in cols], dtype=np.int64)

    def chunk(self, buf, k, poff, plen, msgid, ts, sysid, compid) -> None:
        ic = self.id_counts
        ic[:] = 0
        _scan.count_ids(msgid, sysid, compid, k, ic, self.sys_counts)
        uniq = np.nonzero(ic)[0].tolist()
        new = False
        for mid in uniq:
            c = int(ic[mid])
            self.total_counts[mid] = self.total_counts.get(mid, 0) + c
            if self.plan_of_id[mid] >= 0 or (self.want_ids is not None and mid not in self.want_ids):
                continue
            schema = SCHEMAS[mid]
            plan = _Plan(schema, _parse_columns(schema, self.columns.get(schema.name)))
            done, size = self.progress
            self.plan_of_id[mid] = len(self.plans)
            self.plans.append(plan)
            self.ids.append(mid)
            dest = self.make(schema, int(c * size / max(done, 1) * 1.02) + 16)
            self.dests.append(dest)
            self.parts[mid] = dest
            new = True
        if new:
            self._tables()
        if not self.plans:
            return
        n_rows = ic[np.asarray(self.ids, dtype=np.int64)]
        sizes = n_rows[self.col_plan] * self.col_len
        ends = np.cumsum((sizes + 7) & ~7)  # each column 8-byte aligned in the arena
        base = ends - ((sizes + 7) & ~7)
        total = int(ends[-1]) if ends.size else 0
        if total > self.arena.size:
            self.arena = np.empty(max(total, int(self.arena.size * 1.25)), dtype=np.uint8)
        rows = np.zeros(len(self.plans), dtype=np.int64)
        _scan.scatter_columns(buf, poff, plen, msgid, ts, sysid, compid, k, self.plan_of_id, self.col_start,
                              self.col_src, self.col_len, base, rows, self.arena)  # fmt: skip
        arena = self.arena
        for j, plan in enumerate(self.plans):
            n = int(n_rows[j])
            if not n:
                continue
            arrays = {}
            for c, (name, dt, shape, _src, nbytes) in enumerate(plan.cols, start=int(self.col_start[j])):
                b = int(base[c])
                arrays[name] = arena[b : b + n * nbytes].view(dt).reshape((n, *shape))
            self.dests[j].append(arrays)
