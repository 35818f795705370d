"""pymavlink as the reference decoder: read a .tlog with `mavutil.mavlink_connection(file)` and compare every
field of every message with what `read_tlog` decoded (used by the tests and scripts/bench_log.py)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ground.logs.reader import SCHEMA_BY_NAME, TlogData
from protocol.mav import mavutil


@dataclass
class PymavlinkRead:
    messages: dict[str, list] = field(default_factory=dict)  # name -> decoded message objects, in order
    n: int = 0  # good messages returned
    bad: int = 0  # BAD_DATA / UNKNOWN_* returned


def read_with_pymavlink(path: str | os.PathLike, limit: int | None = None) -> PymavlinkRead:
    """Decode a .tlog with pymavlink's recv_match loop (at most `limit` good messages)."""
    out = PymavlinkRead()
    mlog = mavutil.mavlink_connection(os.fspath(path))
    try:
        while limit is None or out.n < limit:
            m = mlog.recv_match()
            if m is None:
                break
            t = m.get_type()
            if t == "BAD_DATA" or t.startswith("UNKNOWN"):
                out.bad += 1
                continue
            out.messages.setdefault(t, []).append(m)
            out.n += 1
    finally:
        mlog.close()
    return out


def _ref_column(msgs: list, name: str, ftype: str, alen: int):
    vals = [getattr(m, name) for m in msgs]
    if ftype == "char":
        return vals
    if ftype in ("float", "double"):
        return np.array(vals, dtype=np.float32 if ftype == "float" else np.float64)
    return np.array(vals, dtype=np.int64 if ftype != "uint64_t" else np.uint64)


def compare(ours: TlogData, ref: PymavlinkRead, prefix: bool = False) -> list[str]:
    """Mismatches between our columns and pymavlink's messages (empty list: identical). With `prefix`, our
    columns are cut to the number of messages pymavlink decoded of each type (pymavlink read a prefix)."""
    problems: list[str] = []
    names = set(ref.messages)
    if not prefix:
        names |= {k for k, v in ours.messages.items() if len(v)}
    for name in sorted(names):
        msgs = ref.messages.get(name, [])
        cols = ours.messages.get(name)
        n_ours = len(cols) if cols is not None else 0
        n = len(msgs)
        if (n_ours < n) if prefix else (n_ours != n):
            problems.append(f"{name}: {n_ours} records decoded, pymavlink {n}")
            continue
        if n == 0:
            continue
        schema = SCHEMA_BY_NAME[name]
        cls = type(msgs[0])
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        alens = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        t_ref = np.array([round(m._timestamp * 1e6) for m in msgs], dtype=np.int64)
        if np.any(np.abs(t_ref - cols.t_log_us[:n]) > 1):
            problems.append(f"{name}: tlog timestamps differ")
        if not np.array_equal(np.array([m.get_srcSystem() for m in msgs]), cols.sysid[:n]) or not np.array_equal(
            np.array([m.get_srcComponent() for m in msgs]), cols.compid[:n]
        ):
            problems.append(f"{name}: source system/component differ")
        for fname in schema.fieldnames:
            if fname not in cols.fields:
                problems.append(f"{name}.{fname}: not decoded")
                continue
            ftype, alen = types[fname], alens[fname]
            expect = _ref_column(msgs, fname, ftype, alen)
            if ftype == "char":
                got = cols.text(fname)[:n] if alen else [b.decode("latin-1") for b in cols[fname][:n].tolist()]
                if ftype == "char" and not alen:
                    expect = [v.decode("latin-1") if isinstance(v, bytes) else v for v in expect]
                same = got == expect
            else:
                got = cols[fname][:n]
                same = got.shape == expect.shape and np.array_equal(got, expect, equal_nan=ftype in ("float", "double"))
            if not same:
                problems.append(f"{name}.{fname}: values differ")
    return problems
