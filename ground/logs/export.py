"""`ground log export FILE --format mcap|csv`: a .tlog as MCAP (Foxglove, PlotJuggler) or CSV.

MCAP (JSON message encoding, JSON Schema schemas):
- `/mavlink/<NAME>`: every record of every message type, every field (arrays as lists, char arrays as text),
  plus `t_s` (the run's clock, s from its start), `sysid`, `compid`; schema `mavlink.<NAME>` generated from the
  dialect (field types, units in each field's description).
- `/vehicle/pose` (foxglove.PoseInFrame, frame `world`) and `/tf` (foxglove.FrameTransform world -> base_link):
  the pose measurement (ODOMETRY, else LOCAL_POSITION_NED + ATTITUDE_QUATERNION) in the spec's frames, world
  NWU (z up, as Foxglove's 3-D panel) and body FLU, converted by protocol.frames.
- `/derived/<series>`: the analysis' time series (tracking error, attitude error, observer estimate and truth,
  contact force and target, ...; `ground.logs.analyze`, names carry frame and unit), and `/derived/metrics`:
  one message with all metrics (`ground log analyze --json`).
Log times: the run's simulated clock, anchored at the first record's Unix time (so a run at --speed 0 plays
at its simulated rate).

CSV (a folder): `<NAME>.csv` per message type, `derived_<series>.csv`, and `metrics.csv` (key, value); every
column is named with its unit, e.g. `t_s [s]`, `force_ned[2] [N]`.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
from typing import TYPE_CHECKING

import numpy as np

from protocol import frames
from protocol.exitcodes import ExitCode

if TYPE_CHECKING:  # the reader (numba, the dialect) loads when a command runs, not with the parser
    from ground.logs.reader import MessageColumns, TlogData

log = logging.getLogger(__name__)

TIME = {"title": "time", "type": "object", "properties": {
    "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
VECTOR3 = {"title": "foxglove.Vector3", "type": "object",
           "properties": {k: {"type": "number"} for k in ("x", "y", "z")}}
QUATERNION = {"title": "foxglove.Quaternion", "type": "object",
              "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")}}
POSE_IN_FRAME = {
    "title": "foxglove.PoseInFrame", "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": TIME, "frame_id": {"type": "string"},
        "pose": {"title": "foxglove.Pose", "type": "object",
                 "properties": {"position": VECTOR3, "orientation": QUATERNION}},
    },
}
FRAME_TRANSFORM = {
    "title": "foxglove.FrameTransform", "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": VECTOR3, "rotation": QUATERNION,
    },
}
WORLD, BODY = "world", "base_link"

_JSON_TYPES = {"f": "number", "i": "integer", "u": "integer", "S": "string"}


def _unit_label(unit: str) -> str:
    return f" [{unit}]" if unit else ""


def message_schema(m: MessageColumns) -> dict:
    """JSON Schema of the records of one message type (as `_rows` writes them)."""
    props: dict = {"t_s": {"type": "number", "description": "s, the run's clock from its start"},
                   "sysid": {"type": "integer"}, "compid": {"type": "integer"}}
    for name, col in m.fields.items():
        kind = _JSON_TYPES[col.dtype.kind]
        unit = m.schema.units.get(name, "")
        if col.ndim == 2 and kind != "string":
            props[name] = {"type": "array", "items": {"type": kind}, "minItems": col.shape[1],
                           "maxItems": col.shape[1], "description": unit}
        else:
            props[name] = {"type": kind, "description": unit}
    return {"title": f"mavlink.{m.name}", "type": "object", "properties": props,
            "required": sorted(props), "additionalProperties": False}


def _finite(x):
    """JSON has no NaN/inf: they become null (the schema allows it through `_nullable`)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def _nullable(schema: dict) -> dict:
    for p in schema["properties"].values():
        if p.get("type") == "number":
            p["type"] = ["number", "null"]
        elif p.get("type") == "array" and p["items"]["type"] == "number":
            p["items"]["type"] = ["number", "null"]
    return schema


def _columns_as_lists(m: MessageColumns) -> dict[str, list]:
    out = {}
    for name, col in m.fields.items():
        out[name] = m.text(name) if col.dtype.kind == "S" else col.tolist()
    return out


def _rows(logd: TlogData, m: MessageColumns, t0: float):
    """(t_s, dict) per record, in record order."""
    t = (logd.time_s(m.name) - t0).tolist()
    cols = _columns_as_lists(m)
    names = list(cols)
    sy, co = m.sysid.tolist(), m.compid.tolist()
    for i in range(len(m)):
        row = {"t_s": t[i], "sysid": sy[i], "compid": co[i]}
        for n in names:
            row[n] = _finite(cols[n][i])
        yield t[i], row


def _stamp(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def pose_series(logd: TlogData):
    """(t (n,), pos_w_m (n, 3) NWU, quat_w_b (n, 4) wxyz NWU->FLU, source) of the pose measurement, or None."""
    if "ODOMETRY" in logd:
        m = logd["ODOMETRY"]
        p = np.stack([m["x"], m["y"], m["z"]], axis=1)
        return logd.time_s("ODOMETRY"), frames.flip_vec3_array(p), frames.flip_quat_array(m["q"]), "ODOMETRY"
    if "LOCAL_POSITION_NED" in logd:
        m = logd["LOCAL_POSITION_NED"]
        t = logd.time_s("LOCAL_POSITION_NED")
        p = frames.flip_vec3_array(np.stack([m["x"], m["y"], m["z"]], axis=1))
        q = np.tile([1.0, 0.0, 0.0, 0.0], (len(m), 1))
        if "ATTITUDE_QUATERNION" in logd:
            a = logd["ATTITUDE_QUATERNION"]
            ta = logd.time_s("ATTITUDE_QUATERNION")
            k = np.clip(np.searchsorted(ta, t, side="right") - 1, 0, len(a) - 1)
            q = frames.flip_quat_array(np.stack([a["q1"], a["q2"], a["q3"], a["q4"]], axis=1)[k])
        return t, p, q, "LOCAL_POSITION_NED"
    return None


def _derived(res) -> dict[str, dict[str, np.ndarray]]:
    """The analysis' series as flat named columns (vectors split per axis, names with frame and unit)."""
    units = {"tracking": "m", "position": "m", "attitude": "rad", "observer_force": "N", "observer_torque": "Nm",
             "contact": "N", "joints": "rad", "rotors": "rad/s", "saturation": ""}
    out = {}
    for key, s in res.series.items():
        if "t" not in s:
            continue
        cols: dict[str, np.ndarray] = {"t_s": np.asarray(s["t"], dtype=np.float64)}
        u = units.get(key, "")
        for name, v in s.items():
            if name == "t" or v is None or not isinstance(v, np.ndarray):
                continue
            if v.ndim == 2:
                axes = ("x", "y", "z") if v.shape[1] == 3 else [str(i) for i in range(v.shape[1])]
                for i, a in enumerate(axes):
                    cols[f"{name}_{a}_{u}" if u else f"{name}_{a}"] = v[:, i].astype(np.float64)
            else:
                cols[f"{name}_{u}" if u and v.dtype.kind == "f" else name] = v
        out[key] = cols
    return out


def _analysis_and_clock(path: str):
    """The log's analysis (through the cache, block by block: ground.logs.blocks) and its time base: (analysis,
    run start s, tlog -> own-time map or None, first tlog time µs)."""
    from ground.logs import blocks, cache  # noqa: PLC0415
    from ground.logs.analyze import NEEDED_COLUMNS, analyze_file  # noqa: PLC0415

    res = analyze_file(path)
    store, _ = cache.open_store(path, list(NEEDED_COLUMNS), {k: v for k, v in NEEDED_COLUMNS.items() if v})
    try:
        t0, _t_end, _span, first_us, clock = blocks.time_base(store)
    finally:
        store.close()
    return res, t0, clock, first_us


def _chunk_times(m: MessageColumns, t0: float, clock, first_us: int) -> np.ndarray:
    """TlogData.time_s of one chunk of records, minus the run start (s)."""
    own = m.own_time_s()
    if own is not None:
        return own - t0
    if clock is not None:
        return np.interp(m.t_log_us.astype(np.float64), clock[0], clock[1]) - t0
    return (m.t_log_us.astype(np.float64) - first_us) * 1e-6 - t0


_NONFINITE = re.compile(r"-?Infinity|NaN")


def _json_column(col: np.ndarray) -> list[str]:
    """Each value of a column as JSON text (NaN and inf as null), encoded in bulk."""
    nonfinite = col.dtype.kind == "f" and not bool(np.isfinite(col).all())
    if col.ndim == 1:
        txt = json.dumps(col.tolist())
        if nonfinite:
            txt = _NONFINITE.sub("null", txt)
        return txt[1:-1].split(", ") if col.size else []
    if not col.size:
        return []
    if col.shape[1] == 0:
        return ["[]"] * col.shape[0]
    txt = json.dumps(col.tolist())
    if nonfinite:
        txt = _NONFINITE.sub("null", txt)
    return ["[" + r + "]" for r in txt[2:-2].split("], [")]


def json_rows(m: MessageColumns, t_s: np.ndarray) -> list[str]:
    """The records of `m` as JSON objects (t_s, sysid, compid, every field; arrays as lists, char arrays as
    text), as `json.dumps` of each record would give them, built a column at a time."""
    keys = ["t_s", "sysid", "compid", *m.fields]
    cols = [_json_column(np.asarray(t_s, dtype=np.float64)), _json_column(m.sysid), _json_column(m.compid)]
    for name, col in m.fields.items():
        cols.append([json.dumps(x) for x in m.text(name)] if col.dtype.kind == "S" else _json_column(col))
    template = "{" + ", ".join(f"{json.dumps(k)}: %s" for k in keys) + "}"
    return [template % r for r in zip(*cols, strict=True)]


CHUNK_BYTES = 4 << 20  # of the log per pass of the writers: the rows of one chunk are what the export holds


class _McapSink:
    """read_tlog's writer for the export: each chunk's records become MCAP messages (the pose too), written in
    time order a buffer at a time; nothing of the log is kept beyond the buffer."""

    MAX_HELD = 300_000  # rows (~100 MB of JSON)

    def __init__(self, w, t0: float, clock, first_us: int, pose_src: str | None):
        self.w, self.t0, self.clock, self.first_us = w, t0, clock, first_us
        self.base_ns = first_us * 1000
        self.pose_src = pose_src
        self.channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.buf: list[tuple[np.ndarray, np.ndarray, list[str]]] = []  # (t_ns, channel, JSON rows) per batch
        self.n_buf = 0
        self.chunk_max: dict[str, int] = {}  # per topic, the latest time of the current chunk (ns)
        self.later: list = []  # [topic, schema, t_ns, encode(i0, i1) -> rows, next row]: merged in time order
        self.att: tuple[np.ndarray, np.ndarray] | None = None  # ATTITUDE_QUATERNION (t, q) for the LPN pose

    def ns(self, t_s: np.ndarray) -> np.ndarray:
        return self.base_ns + np.maximum(0, np.round(np.asarray(t_s) * 1e9)).astype(np.int64)

    def channel(self, topic: str, schema: dict) -> int:
        ch = self.channels.get(topic)
        if ch is None:
            sid = self.w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            ch = self.channels[topic] = self.w.register_channel(topic, "json", sid)
        return ch

    def add(self, topic: str, schema: dict, t_ns: np.ndarray, rows: list[str]) -> None:
        ch = self.channel(topic, schema)
        self._hold(t_ns, ch, rows)
        self.counts[topic] = self.counts.get(topic, 0) + len(rows)
        if len(t_ns):
            self.chunk_max[topic] = max(self.chunk_max.get(topic, 0), int(t_ns.max()))

    def _hold(self, t_ns: np.ndarray, ch: int, rows: list[str]) -> None:
        if rows:
            self.buf.append((np.asarray(t_ns, dtype=np.int64), np.full(len(rows), ch, dtype=np.uint16), rows))
            self.n_buf += len(rows)

    def add_later(self, topic: str, schema: dict, t_ns: np.ndarray, encode) -> None:
        """Rows known before the pass (the derived series), encoded and merged in when their time comes."""
        order = np.argsort(t_ns, kind="stable")
        self.later.append([topic, schema, t_ns[order], lambda i0, i1: encode(order[i0:i1]), 0])
        self.counts.setdefault(topic, 0)

    def end_chunk(self) -> None:
        """After each chunk of the log: write, in time order, what no later record can precede (up to the
        earliest of the latest times of the types in this chunk); keep the rest."""
        if self.chunk_max:
            # a stream far behind the others (another clock) must not hold everything back: past MAX_HELD rows
            # the buffer is written as it is
            self.flush(min(self.chunk_max.values()) if self.n_buf < self.MAX_HELD else None)
            self.chunk_max.clear()

    def flush(self, upto_ns: int | None = None) -> None:
        for e in self.later:
            topic, schema, t_ns, encode, i0 = e
            i1 = t_ns.size if upto_ns is None else int(np.searchsorted(t_ns, upto_ns, side="right"))
            if i1 > i0:
                ch = self.channel(topic, schema)
                rows = encode(i0, i1)
                self._hold(t_ns[i0:i1], ch, rows)
                self.counts[topic] += len(rows)
                e[4] = i1
        if not self.buf:
            return
        t = np.concatenate([b[0] for b in self.buf])
        ch = np.concatenate([b[1] for b in self.buf])
        rows = [r for b in self.buf for r in b[2]]
        order = np.argsort(t, kind="stable")  # time order; within one time, the order the records came in
        ts = t[order]
        n = ts.size if upto_ns is None else int(np.searchsorted(ts, upto_ns, side="right"))
        if n:
            out = order[:n]
            self.w.add_messages(ch[out], ts[:n].astype(np.uint64), [rows[i].encode() for i in out.tolist()])
        rest = order[n:]
        self.buf = [(t[rest], ch[rest], [rows[i] for i in rest.tolist()])] if rest.size else []
        self.n_buf = int(rest.size)

    def writer(self, schema, _estimate):
        return _McapType(self, schema)

    def pose(self, m: MessageColumns, t: np.ndarray) -> None:
        if m.name == "ATTITUDE_QUATERNION":
            q = np.stack([m["q1"], m["q2"], m["q3"], m["q4"]], axis=1)
            self.att = (t, q) if self.att is None else (np.concatenate([self.att[0][-1:], t]),
                                                        np.concatenate([self.att[1][-1:], q]))  # fmt: skip
            return
        if m.name != self.pose_src:
            return
        p = frames.flip_vec3_array(np.stack([m["x"], m["y"], m["z"]], axis=1))
        if m.name == "ODOMETRY":
            q = frames.flip_quat_array(m["q"])
        elif self.att is not None:
            k = np.clip(np.searchsorted(self.att[0], t, side="right") - 1, 0, self.att[0].size - 1)
            q = frames.flip_quat_array(self.att[1][k])
        else:
            q = np.tile([1.0, 0.0, 0.0, 0.0], (len(m), 1))
        tn = self.ns(t)
        stamps = [json.dumps(_stamp(x)) for x in tn.tolist()]
        pos = [f'{{"x": {a}, "y": {b}, "z": {c}}}' for a, b, c in p.tolist()]
        rot = [f'{{"x": {b}, "y": {c}, "z": {d}, "w": {a}}}' for a, b, c, d in q.tolist()]
        w = json.dumps(WORLD)
        self.add("/vehicle/pose", POSE_IN_FRAME, tn, [
            f'{{"timestamp": {s}, "frame_id": {w}, "pose": {{"position": {a}, "orientation": {b}}}}}'
            for s, a, b in zip(stamps, pos, rot, strict=True)])  # fmt: skip
        self.add("/tf", FRAME_TRANSFORM, tn, [
            f'{{"timestamp": {s}, "parent_frame_id": {w}, "child_frame_id": {json.dumps(BODY)}, '
            f'"translation": {a}, "rotation": {b}}}' for s, a, b in zip(stamps, pos, rot, strict=True)])  # fmt: skip


def _row_encoder(cols: dict[str, np.ndarray]):
    """encode(indices) -> the JSON rows of those samples of a derived series (NaN and inf as null), a column at
    a time."""
    template = "{" + ", ".join(f"{json.dumps(c)}: %s" for c in cols) + "}"

    def encode(idx: np.ndarray) -> list[str]:
        parts = [_json_column(np.asarray(v)[idx]) for v in cols.values()]
        return [template % r for r in zip(*parts, strict=True)]

    return encode


class _McapType:
    """The export's writer of one message type (see _McapSink)."""

    def __init__(self, sink: _McapSink, schema):
        self.sink, self.schema = sink, schema

    def append(self, arrays: dict) -> None:
        from ground.logs.reader import MessageColumns  # noqa: PLC0415

        fields = {k: v for k, v in arrays.items() if not k.startswith("__")}
        m = MessageColumns(self.schema, fields, arrays["__t_log_us"], arrays["__sysid"], arrays["__compid"])
        t = _chunk_times(m, self.sink.t0, self.sink.clock, self.sink.first_us)
        self.sink.add(f"/mavlink/{m.name}", _nullable(message_schema(m)), self.sink.ns(t), json_rows(m, t))
        self.sink.pose(m, t)

    def finish(self):
        return None


def export_mcap(path: str | os.PathLike, out_path: str | os.PathLike) -> dict:
    """Write the MCAP file in one streaming pass over the log (bounded memory); returns counts per topic.
    TlogError for a bad .tlog."""
    from ground.logs.mcap_bulk import BulkWriter  # noqa: PLC0415
    from ground.logs.reader import read_tlog  # noqa: PLC0415

    path = os.fspath(path)
    res, t0, clock, first_us = _analysis_and_clock(path)
    counts_all = res.summary["message_counts"]
    pose_src = next((n for n in ("ODOMETRY", "LOCAL_POSITION_NED") if counts_all.get(n)), None)
    tmp = f"{out_path}.part"
    with open(tmp, "wb") as f:
        w = BulkWriter(f, library="aerial-manipulator ground log export")
        sink = _McapSink(w, t0, clock, first_us, pose_src)
        derived = _derived(res)
        metrics = res.to_dict()
        metrics.pop("series", None)
        res.series = {}  # the derived columns are copies: the analysis' own series are not kept twice
        for key, cols in derived.items():
            schema = {"title": f"am.derived.{key}", "type": "object", "additionalProperties": False,
                      "required": sorted(cols),
                      "properties": {c: {"type": ["number", "null"] if v.dtype.kind == "f" else
                                         ("boolean" if v.dtype.kind == "b" else "integer")} for c, v in cols.items()}}
            sink.add_later(f"/derived/{key}", schema, sink.ns(cols["t_s"]), _row_encoder(cols))
        text = json.dumps(metrics, allow_nan=False)
        sink.add_later("/derived/metrics", {"title": "am.derived.metrics", "type": "object"}, sink.ns(np.zeros(1)),
                       lambda idx: [text] * len(idx))  # fmt: skip
        read_tlog(path, writer=sink.writer, on_chunk=sink.end_chunk, chunk_bytes=CHUNK_BYTES)
        sink.flush()
        if pose_src:
            log.info("poses from %s", pose_src)
        w.finish()
    os.replace(tmp, out_path)
    return sink.counts


def csv_header(m: MessageColumns) -> list[tuple[str, str, int | None]]:
    """(column name with unit, field, array index) per CSV column of a message type."""
    cols: list[tuple[str, str, int | None]] = [("t_s [s]", "t_s", None), ("sysid", "sysid", None),
                                                ("compid", "compid", None)]
    for name, col in m.fields.items():
        unit = _unit_label(m.schema.units.get(name, ""))
        if col.ndim == 2 and col.dtype.kind != "S":
            cols += [(f"{name}[{i}]{unit}", name, i) for i in range(col.shape[1])]
        else:
            cols.append((f"{name}{unit}", name, None))
    return cols


class _CsvSink:
    """read_tlog's writer for the CSV export: each chunk's records are appended to its message type's file."""

    def __init__(self, out_dir: str, t0: float, clock, first_us: int):
        self.out_dir, self.t0, self.clock, self.first_us = out_dir, t0, clock, first_us
        self.files: dict[str, str] = {}

    def writer(self, schema, _estimate):
        return _CsvType(self, schema)


class _CsvType:
    def __init__(self, sink: _CsvSink, schema):
        self.sink, self.schema = sink, schema
        self.f = None
        self.wr = None
        self.header = None

    def append(self, arrays: dict) -> None:
        from ground.logs.reader import MessageColumns  # noqa: PLC0415

        fields = {k: v for k, v in arrays.items() if not k.startswith("__")}
        m = MessageColumns(self.schema, fields, arrays["__t_log_us"], arrays["__sysid"], arrays["__compid"])
        if self.f is None:
            fn = os.path.join(self.sink.out_dir, f"{m.name}.csv")
            self.f = open(fn, "w", newline="")  # noqa: SIM115 - closed by finish()
            self.wr = csv.writer(self.f)
            self.header = csv_header(m)
            self.wr.writerow([h[0] for h in self.header])
            self.sink.files[m.name] = fn
        t = _chunk_times(m, self.sink.t0, self.sink.clock, self.sink.first_us)
        data = {"t_s": t.tolist(), "sysid": m.sysid.tolist(), "compid": m.compid.tolist()}
        data.update(_columns_as_lists(m))
        cols = []
        for _, fld, idx in self.header:
            v = data[fld]
            cols.append(v if idx is None else [r[idx] for r in v])
        self.wr.writerows(zip(*cols, strict=True))

    def finish(self):
        if self.f is not None:
            self.f.close()
        return None


def export_csv(path: str | os.PathLike, out_dir: str | os.PathLike) -> list[str]:
    """Write the CSV folder in one streaming pass over the log (bounded memory); returns the files written.
    TlogError for a bad .tlog."""
    from ground.logs.reader import read_tlog  # noqa: PLC0415

    path = os.fspath(path)
    res, t0, clock, first_us = _analysis_and_clock(path)
    os.makedirs(out_dir, exist_ok=True)
    sink = _CsvSink(os.fspath(out_dir), t0, clock, first_us)
    read_tlog(path, writer=sink.writer, chunk_bytes=CHUNK_BYTES)
    files = [sink.files[n] for n in sorted(sink.files)]
    unit_of = {"_m": "m", "_rad": "rad", "_N": "N", "_Nm": "N m", "_rad/s": "rad/s", "t_s": "s"}
    for key, cols in _derived(res).items():
        fn = os.path.join(out_dir, f"derived_{key}.csv")
        names = list(cols)
        heads = []
        for c in names:
            u = next((v for k, v in unit_of.items() if c.endswith(k)), "")
            heads.append(f"{c}{_unit_label(u)}")
        with open(fn, "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(heads)
            wr.writerows(zip(*(cols[c].tolist() for c in names), strict=True))
        files.append(fn)
    fn = os.path.join(out_dir, "metrics.csv")
    metrics = res.to_dict()
    metrics.pop("series", None)
    with open(fn, "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["metric (unit in the key)", "value"])
        for k, v in _flatten(metrics):
            wr.writerow([k, v])
    files.append(fn)
    return files


def _flatten(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(d, list) and d and isinstance(d[0], dict | list):
        for i, v in enumerate(d):
            yield from _flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, json.dumps(d) if isinstance(d, list) else d


# --- command line -------------------------------------------------------------------------------------------
def cmd_export(args) -> int:
    """Exit codes: 0 written, 1 bad input or unwritable output, 3 truncated log (written anyway)."""
    import sys  # noqa: PLC0415

    from ground.logs.errors import TlogError, check_path  # noqa: PLC0415

    stem = os.path.splitext(os.path.abspath(args.file))[0]
    try:
        check_path(args.file)
        if args.format == "mcap":
            out = args.out or f"{stem}.mcap"
            if os.path.isdir(out):
                raise TlogError(f"{out}: is a directory (--out names the .mcap file)")
            counts = export_mcap(args.file, out)
            print(f"{out}: {sum(counts.values())} messages on {len(counts)} topics")
        else:
            out = args.out or f"{stem}_csv"
            if os.path.exists(out) and not os.path.isdir(out):
                raise TlogError(f"{out}: exists and is not a directory (--out names the CSV folder)")
            files = export_csv(args.file, out)
            print(f"{out}: {len(files)} CSV files")
    except (TlogError, OSError, ValueError) as e:
        print(f"ground log export: error: {e}", file=sys.stderr)
        return ExitCode.BAD_FILE
    return 0


def add_export_parser(sub):
    p = sub.add_parser(
        "export",
        help="export a log as MCAP (Foxglove, PlotJuggler) or CSV, with the derived metrics",
        description="Every message of FILE and the analysis' series and metrics as MCAP (JSON messages with JSON "
        "Schema; poses as foxglove.PoseInFrame and foxglove.FrameTransform in world NWU / body FLU) or as "
        "a folder of CSV files whose columns name their units.",
    )
    p.add_argument("file", metavar="FILE", help="a .tlog file")
    p.add_argument("--format", choices=("mcap", "csv"), required=True, help="output format")
    p.add_argument("--out", default=None, metavar="PATH",
                   help="output .mcap file or CSV folder (default: beside FILE, FILE's name with .mcap or _csv)")
    p.set_defaults(func=cmd_export)
    return p
