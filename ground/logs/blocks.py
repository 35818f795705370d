"""Analysis of a long log in time blocks over its columnar cache: bounded memory, the same figures.

`analyze_store(store, cfg)` gives the `Analysis` that `ground.logs.analyze.analyze` gives on the whole log,
reading the cache (ground.logs.cache.Store) one block at a time: a block holds at most `block_rows` records
of the largest message type and every other type's records of the same tlog-time span. Memory is one block
plus what is kept across blocks (sums, extremes, change points, the decimated plot series), whatever the
log's length.

How each figure is merged across block boundaries:
- max |e|, RMS, mean, samples (window, steady state, whole log, per flight phase): sums of e, e^2 and counts,
  and the running max, per block; RMS = sqrt(sum e^2 / n). Exact up to the order of floating-point sums.
- medians of sample periods (contact, saturation, timing's step): exact, from a histogram of the periods
  (the clock is integer microseconds, so the periods take few distinct values).
- flight phases: each signal (arming, contact, height below the ground threshold) is kept as its change
  points; a block's phases use its own samples plus the last sample before it (a zero-order hold needs no
  more), so phases spanning block boundaries come out as on the whole log.
- events that span a boundary (a loss of contact, a saturation episode, a timing gap, a HIL_SENSOR step
  answered in the next block): the state at the end of each block is carried into the next.
- the reference held at the actual samples (`analyze._align`), the force target (held without age limit)
  and the observer's truth: the last sample before the block is carried in.
- the plot series: min/max envelopes (ground.logs.decimate) block by block, each block getting its share of
  MAX_SERIES_POINTS.
Low-rate messages (HEARTBEAT, STATUSTEXT, commands, FORCE_TARGET: at most SMALL_ROWS records) are read whole
for the summary. Times without an own clock (HEARTBEAT, STATUSTEXT) are placed by the same tlog -> own-time
map as on the whole log, sampled from the cache (up to ~2000 points per message type).

It needs the records in time order (the cache notes whether each message's tlog and own timestamps never
decrease, as the logger writes them); `BlocksUnsupportedError` is raised otherwise and the caller analyses the
log whole.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict

import numpy as np

from ground.logs import analyze as an
from ground.logs import phases as ph
from ground.logs import result
from ground.logs.decimate import envelope_indices
from ground.logs.reader import EPOCH_LIKE_S, SCHEMA_BY_NAME, MessageColumns, TlogData
from ground.logs.systems import select_vehicle
from protocol import ids
from protocol.frames import flip_vec3_array

SUMMARY_MESSAGES = ("HEARTBEAT", "STATUSTEXT", "COMMAND_LONG", "COMMAND_ACK")  # always read whole
BLOCK_ROWS = 200_000  # records of the largest message type per block
SMALL_ROWS = 200_000  # message types with at most this many records are read whole
_EPS = an._EPS


class BlocksUnsupportedError(Exception):
    """The log cannot be analysed block by block (records out of time order); analyse it whole."""


# ----------------------------------------------------------------------------------------------------
# accumulators


class _Stat:
    """max |v|, sum v, sum v^2 and count of the finite values seen."""

    __slots__ = ("n", "s", "ss", "mx")

    def __init__(self) -> None:
        self.n, self.s, self.ss, self.mx = 0, 0.0, 0.0, -math.inf

    def add(self, v: np.ndarray) -> None:
        v = v[np.isfinite(v)]
        if v.size:
            self.n += int(v.size)
            self.s += float(np.sum(v))
            self.ss += float(np.sum(v * v))
            self.mx = max(self.mx, float(np.max(np.abs(v))))

    def result(self, u: str) -> dict | None:
        if not self.n:
            return None
        return {f"max_abs_{u}": self.mx, f"rms_{u}": math.sqrt(self.ss / self.n), f"mean_{u}": self.s / self.n,
                "samples": self.n}  # fmt: skip


class _Hist:
    """Counts of distinct values (sample periods): an exact median over any number of blocks."""

    def __init__(self) -> None:
        self.c: dict = {}

    def add(self, d: np.ndarray) -> None:
        if d.size:
            v, k = np.unique(d, return_counts=True)
            for a, b in zip(v.tolist(), k.tolist(), strict=True):
                self.c[a] = self.c.get(a, 0) + b

    def size(self) -> int:
        return sum(self.c.values())

    def median(self) -> float:
        """np.median of all the values added (0.0 when none)."""
        n = self.size()
        if not n:
            return 0.0
        keys = sorted(self.c)
        cum = np.cumsum([self.c[k] for k in keys])

        def kth(i):
            return keys[int(np.searchsorted(cum, i, side="right"))]

        return float(kth(n // 2)) if n % 2 else (kth(n // 2 - 1) + kth(n // 2)) / 2.0

    def max(self):
        return max(self.c) if self.c else None


class _Period:
    """median_period of a series seen block by block: positive differences, across the boundaries too."""

    def __init__(self) -> None:
        self.h = _Hist()
        self.last = None

    def add(self, t: np.ndarray) -> None:
        if not t.size:
            return
        d = np.diff(t) if self.last is None else np.diff(np.concatenate([[self.last], t]))
        self.h.add(d[d > 0])
        self.last = float(t[-1])

    def value(self) -> float:
        return self.h.median()


class _AxisAcc:
    """analyze.axis_stats over blocks: window, steady state and whole log of one error component."""

    def __init__(self) -> None:
        self.w, self.ss, self.al = _Stat(), _Stat(), _Stat()

    def add(self, t, e, window, ss_from, keep=None) -> None:
        w = (t >= window[0] - _EPS) & (t <= window[1] + _EPS)
        ss = t >= ss_from - _EPS
        if keep is not None:
            w, ss = w & keep, ss & keep
            self.al.add(e[keep])
        else:
            self.al.add(e)
        self.w.add(e[w])
        self.ss.add(e[ss])

    def result(self, u: str) -> dict:
        return {"window": self.w.result(u), "steady_state": self.ss.result(u), "all": self.al.result(u)}


class _PhaseAcc:
    """analyze.phase_stats over blocks."""

    def __init__(self, names, which) -> None:
        self.names = names
        self.which = tuple(which)
        self.seen: set[int] = set()
        self.st = {c: [_Stat() for _ in names] for c in self.which}

    def add(self, e, codes) -> None:
        for c in self.which:
            m = codes == c
            if np.any(m):
                self.seen.add(c)
                for i in range(len(self.names)):
                    self.st[c][i].add(e[m, i])

    def result(self, u: str) -> dict:
        out = {}
        for c in self.which:
            if c in self.seen:
                out[ph.NAMES[c]] = {n: r for n, s in zip(self.names, self.st[c], strict=True)
                                    if (r := s.result(u)) is not None}  # fmt: skip
        return out


class _VectorAcc:
    """analyze._vector_section over blocks."""

    def __init__(self, names, unit) -> None:
        self.names, self.unit = names, unit
        self.axes = [_AxisAcc() for _ in names]
        self.phases = _PhaseAcc(names, range(4))
        self.samples = 0

    def add(self, t, e, window, ss_from, codes) -> None:
        self.samples += int(t.size)
        for i, a in enumerate(self.axes):
            a.add(t, e[:, i], window, ss_from)
        self.phases.add(e, codes)

    def result(self, t0, t_end, window, ss_from) -> dict:
        sec = {
            "window_s": [window[0] - t0, min(window[1], t_end) - t0],
            "steady_state_s": [ss_from - t0, t_end - t0],
            "samples": self.samples,
        }
        if t_end < window[1]:
            sec["note"] = f"log ends at {t_end - t0:.3f} s, before the end of the metrics window"
        sec["axes"] = {n: a.result(self.unit) for n, a in zip(self.names, self.axes, strict=True)}
        sec["phases"] = self.phases.result(self.unit)
        return sec


class _SignalAcc:
    """A phase signal seen block by block: its change points (for the timeline), the last sample before the
    current block (for the block's phases), and its sample period. `key` maps values to what the phases
    compare (the height: whether it is below the ground threshold)."""

    def __init__(self, source: str, key=None) -> None:
        self.source = source
        self.key = key
        self.t: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.last: tuple[float, object, object] | None = None  # (t, v, key(v))
        self.period = _Period()

    def block_signal(self, s: ph.Signal | None) -> ph.Signal | None:
        """The signal for one block's phases (the carried sample first), and note the block's samples."""
        if s is None or not s.t_s.size:
            if self.last is None:
                return None
            return ph.Signal(self.source, np.array([self.last[0]]), np.array([self.last[1]]))
        if self.last is not None and s.t_s[0] < self.last[0]:
            raise BlocksUnsupportedError(f"{self.source}: samples out of time order")
        self.period.add(s.t_s)
        k = s.v if self.key is None else self.key(s.v)
        chg = np.ones(k.size, dtype=bool)
        chg[1:] = k[1:] != k[:-1]
        if self.last is not None:
            chg[0] = k[0] != self.last[2]
        self.t.append(s.t_s[chg])
        self.v.append(s.v[chg])
        prev = self.last
        self.last = (float(s.t_s[-1]), s.v[-1], k[-1])
        if prev is None:
            return s
        return ph.Signal(self.source, np.concatenate([[prev[0]], s.t_s]), np.concatenate([[prev[1]], s.v]))

    def signal(self) -> ph.Signal | None:
        if not self.t:
            return None
        sig = _Compressed(self.source, np.concatenate(self.t), np.concatenate(self.v))
        sig.period = self.period.value()
        return sig


class _Compressed(ph.Signal):
    """A signal kept as its change points: the same values at any time; its period is the original's."""

    period: float = 0.0

    def period_s(self) -> float:
        return self.period


class _Series:
    """The plot series, decimated block by block (each block its share of MAX_SERIES_POINTS)."""

    def __init__(self, total_rows: int) -> None:
        self.total = max(total_rows, 1)
        self.parts: dict[str, list[dict]] = {}

    def put(self, key: str, rows_in_block: int, **arrays) -> None:
        cols = [v for name, v in arrays.items() if name != "t" and isinstance(v, np.ndarray)]
        budget = max(16, int(an.MAX_SERIES_POINTS * rows_in_block / self.total))
        idx = envelope_indices([c.astype(np.float64) if c.dtype == bool else c for c in cols], budget)
        self.parts.setdefault(key, []).append(
            {name: (v[idx] if isinstance(v, np.ndarray) else v) for name, v in arrays.items()}
        )

    def result(self) -> dict:
        out = {}
        for key, parts in self.parts.items():
            out[key] = {n: (np.concatenate([p[n] for p in parts]) if isinstance(parts[0][n], np.ndarray)
                            else parts[0][n]) for n in parts[0]}  # fmt: skip
        return out


# ----------------------------------------------------------------------------------------------------
# reading blocks


def _tail(store, name: str, col: str):
    n = store.n(name)
    return store.read(name, col, n - 1, n)[0] if n else None


def _own_us(store, name: str, i0: int, i1: int, step: int = 1) -> np.ndarray:
    tf = SCHEMA_BY_NAME[name].time_field
    raw = store.read(name, tf, i0, i1, step).astype(np.int64)
    return raw if tf == "time_usec" else raw * 1000


def _block_edges(store, names: list[str], block_rows: int) -> dict[str, np.ndarray]:
    """Row ranges of the blocks per message type: the blocks are cut at the own time of every block_rows-th
    record of the largest type, so that the records of one instant (a step's sensor frame, state, reference)
    are always in the same block."""
    big = max(names, key=store.n)
    n = store.n(big)
    cut_us = _own_us(store, big, 0, n, block_rows)[1:] if n > block_rows else np.zeros(0, dtype=np.int64)
    cut_us = np.unique(cut_us)
    out = {}
    for name in names:
        tf = SCHEMA_BY_NAME[name].time_field
        v = cut_us if tf == "time_usec" else np.ceil(cut_us / 1000.0).astype(np.int64)
        out[name] = np.concatenate([[0], store.search(name, tf, v), [store.n(name)]]).astype(np.int64)
    return out


def _vehicle_rows(m: MessageColumns, sysid: int | None) -> MessageColumns:
    if sysid is None or not len(m):
        return m
    keep = m.sysid == sysid
    return m if bool(np.all(keep)) else m.select(keep)


def _own_bounds_s(store, name: str, sysid: int | None) -> tuple[float, float] | None:
    m = store.meta["messages"].get(name)
    tf = SCHEMA_BY_NAME[name].time_field
    if not m or not m["n"] or tf is None or tf not in m["columns"]:
        return None
    b = m["own_time_bounds"]
    vals = [v for k, v in b.items() if sysid is None or int(k) == sysid]
    if not vals:
        return None
    scale = 1e-6 if tf == "time_usec" else 1e-3
    return min(v[0] for v in vals) * scale, max(v[1] for v in vals) * scale


def time_base(store, sysid: int | None = None):
    """(run start s, run end s, tlog span s, first tlog time µs, tlog -> own-time map) of the records of
    `sysid` (all when None): what TlogData.run_start, run_end, log_time_span_s and clock give, from the cache's
    per-message bounds and ~2000 sampled records per run-clock message type."""
    names = store.names()
    timed = {n: b for n in names if (b := _own_bounds_s(store, n, sysid)) is not None}
    boot = [n for n, b in timed.items() if b[1] < EPOCH_LIKE_S]
    run_clock = boot if boot else list(timed)
    if run_clock:
        t0, t_end = min(timed[n][0] for n in run_clock), max(timed[n][1] for n in run_clock)
    else:
        t0, t_end = 0.0, None
    t_logs = [(int(store.read(n, "__t_log_us", 0, 1)[0]), int(_tail(store, n, "__t_log_us"))) for n in names]
    first_log_us = min((a for a, _ in t_logs), default=0)
    span_s = (max(b for _, b in t_logs) - first_log_us) * 1e-6 if t_logs else 0.0
    if t_end is None:
        t_end = span_s
    clock = _clock(store, run_clock, sysid) if run_clock else None
    return t0, t_end, span_s, first_log_us, clock


def _clock(store, run_clock: list[str], sysid: int | None):
    """The tlog -> own-time map (TlogData.clock) from ~2000 records per run-clock message type."""
    msgs = {}
    for name in run_clock:
        n = store.n(name)
        step = max(1, n // 2000)
        tf = SCHEMA_BY_NAME[name].time_field
        cols = {tf: store.read(name, tf, 0, n, step)}
        m = MessageColumns(SCHEMA_BY_NAME[name], cols, store.read(name, "__t_log_us", 0, n, step),
                           store.read(name, "__sysid", 0, n, step), np.zeros(0, dtype=np.uint8))  # fmt: skip
        if sysid is not None:
            keep = m.sysid == sysid
            m = MessageColumns(m.schema, {tf: cols[tf][keep]}, m.t_log_us[keep], m.sysid[keep], m.sysid[keep])
        msgs[name] = m
    return TlogData(path=store.path, stats=store.stats, messages=msgs).clock()


# ----------------------------------------------------------------------------------------------------


def analyze_store(
    store,
    cfg: an.AnalysisConfig | None = None,
    keep_series: bool = True,
    ground_plane: tuple[float, str] | None = None,
    block_rows: int = BLOCK_ROWS,
    small_rows: int = SMALL_ROWS,
) -> an.Analysis:
    """analyze.analyze of the log in `store` (ground.logs.cache.Store), block by block (module docstring)."""
    cfg = cfg if cfg is not None else an.AnalysisConfig()
    stats = store.stats
    names = store.names()
    for name in names:
        m = store.meta["messages"][name]
        if not m.get("t_log_sorted", False) or (SCHEMA_BY_NAME[name].time_field in m["columns"]
                                                and not m.get("own_time_sorted", False)):  # fmt: skip
            raise BlocksUnsupportedError(f"{name}: records out of time order")
    small_names = [n for n in names if store.n(n) <= small_rows or n in SUMMARY_MESSAGES]
    big_names = [n for n in names if n not in small_names]
    small_all = store.tlog_data(small_names, mmap=False)
    small, vinfo = select_vehicle(small_all, cfg.sysid, cfg.compid)
    vehicle = an._vehicle_ids(vinfo)
    sysid = vehicle[0] if vehicle is not None else None

    t0, t_end, span_s, first_log_us, clock = time_base(store, sysid)
    small._clock = clock
    window, ss_from = an._windows(None, t0, t_end, cfg)

    def present(name, col=None):
        return store.n(name) > 0 and (col is None or store.has(name, col))

    gz, gfrom = (0.0, "default (z = 0)") if cfg.ground_z_m is None else (cfg.ground_z_m, "--ground-z")
    if cfg.ground_z_m is None and ground_plane is not None:
        gz, gfrom = ground_plane

    # which source each part reads (as the whole-log analysis chooses them)
    arm_src = "HIL_ACTUATOR_CONTROLS" if present("HIL_ACTUATOR_CONTROLS", "mode") else None
    arm_small = ph.arming_signal(small, vehicle) if arm_src is None else None
    contact_src = next((n for n in ("CONTACT_WRENCH", "CONTACT_STATUS") if present(n, "in_contact")), None)
    height_src = next((n for n in ("ODOMETRY", "LOCAL_POSITION_NED") if present(n, "z")), None)
    sig_arm = _SignalAcc(f"{arm_src}.mode") if arm_src else None
    sig_contact = _SignalAcc(f"{contact_src}.in_contact") if contact_src else None
    gh = cfg.ground_height_m
    sig_height = _SignalAcc(f"{height_src}.z", key=lambda h: (h - gz) < gh) if height_src else None

    act_pos = next((n for n in ("ODOMETRY", "LOCAL_POSITION_NED") if present(n)), None)
    ref_pos = (
        "CONTROLLER_STATUS"
        if present("CONTROLLER_STATUS")
        else ("POSITION_TARGET_LOCAL_NED" if present("POSITION_TARGET_LOCAL_NED") else None)
    )
    act_att = "ODOMETRY" if present("ODOMETRY") else ("ATTITUDE" if present("ATTITUDE") else None)
    ref_att = (
        "CONTROLLER_STATUS"
        if present("CONTROLLER_STATUS")
        else ("ATTITUDE_TARGET" if present("ATTITUDE_TARGET") else None)
    )
    meas_src = next(((n, k) for n, k in (("CONTACT_WRENCH", "normal_force"), ("CONTACT_STATUS", "force_measured"))
                     if present(n)), None)  # fmt: skip
    tgt_src = next(((n, k) for n, k in (("CONTACT_STATUS", "force_target"), ("FORCE_TARGET", "force"))
                    if present(n)), None)  # fmt: skip
    sat_src = (
        "CONTROLLER_STATUS"
        if present("CONTROLLER_STATUS")
        else ("HIL_ACTUATOR_CONTROLS" if present("HIL_ACTUATOR_CONTROLS") else None)
    )
    timing_src = next((n for n in ("HIL_SENSOR", "ODOMETRY") if present(n, "time_usec")), None)

    series = _Series(max((store.n(n) for n in big_names), default=1)) if keep_series else None
    tr = _Tracking("m", AXES_POS) if act_pos and ref_pos else None
    at = _Tracking("rad", an.ANGLES) if act_att and ref_att else None
    ob = _Observer() if present("CONTROLLER_STATUS") and present("DISTURBANCE_TRUTH") else None
    co = _Contact(cfg, t0, meas_src, tgt_src) if meas_src else None
    sa = _Saturation(sat_src) if sat_src else None
    ti = _Timing(timing_src, cfg) if timing_src else None
    extra = {"JOINT_STATE": None, "HIL_ACTUATOR_CONTROLS": None}

    for n in big_names:
        if not store.has(n, SCHEMA_BY_NAME[n].time_field or ""):
            raise BlocksUnsupportedError(f"{n}: a long stream without its own time")
    edges = _block_edges(store, big_names, block_rows) if big_names else {}
    for b in range(len(next(iter(edges.values()))) - 1 if edges else 1):
        msgs = {}
        for n in big_names:
            i0, i1 = int(edges[n][b]), int(edges[n][b + 1])
            msgs[n] = _vehicle_rows(store.message(n, i0, i1), sysid)
        for n in small_names:
            msgs[n] = small.messages[n]
        blk = TlogData(path=store.path, stats=stats, messages=msgs, _clock=clock)
        rows = max((int(edges[n][b + 1] - edges[n][b]) for n in big_names), default=series.total if series else 0)
        # phases of this block: its own samples and the last one before it
        armed = sig_arm.block_signal(ph.arming_signal(_only(blk, arm_src), vehicle)) if sig_arm else arm_small
        contact = sig_contact.block_signal(ph.contact_signal(_only(blk, contact_src))) if sig_contact else None
        height = sig_height.block_signal(ph.height_signal(_only(blk, height_src))) if sig_height else None
        phases = ph.Phases(armed, contact, height, gh, gz, gfrom)
        if tr is not None:
            tr.add(blk, an._pos_actual(_only(blk, act_pos)), _pos_ref(blk, ref_pos), t0, window, ss_from, phases,
                   series, rows)  # fmt: skip
        if at is not None:
            at.add(blk, an._att_actual(_only(blk, act_att)), _att_ref(blk, ref_att), t0, window, ss_from, phases,
                   series, rows)  # fmt: skip
        if ob is not None:
            ob.add(blk, t0, window, ss_from, phases, series, rows)
        if co is not None:
            co.add(blk, series, rows)
        if sa is not None:
            sa.add(blk, t0, series, rows)
        if ti is not None:
            ti.add(blk)
        js = an._series(blk, "JOINT_STATE") if "JOINT_STATE" in blk else None
        if js is not None:
            extra["JOINT_STATE"] = True
            if series is not None and js[0].size:
                series.put("joints", rows, t=js[0] - t0, q=blk["JOINT_STATE"]["position"][js[1]])
        hac = an._series(blk, "HIL_ACTUATOR_CONTROLS") if "HIL_ACTUATOR_CONTROLS" in blk else None
        if hac is not None:
            extra["HIL_ACTUATOR_CONTROLS"] = True
            if series is not None and hac[0].size:
                c = blk["HIL_ACTUATOR_CONTROLS"]["controls"][hac[1]]
                series.put("rotors", rows, t=hac[0] - t0, omega=c[:, :4] * ids.ROTOR_OMEGA_MAX_RAD_S)
        del blk, msgs

    phases = ph.Phases(sig_arm.signal() if sig_arm else arm_small, sig_contact.signal() if sig_contact else None,
                       sig_height.signal() if sig_height else None, gh, gz, gfrom)  # fmt: skip
    res = an.Analysis(
        path=store.path,
        config=an._jsonable(asdict(cfg)),
        summary=an.summarize(small, t0, vinfo, phases, bounds=(t0, t_end, span_s, first_log_us)),
    )
    res.reader = stats.to_dict()
    res.reader.pop("counts", None)
    an.put_phases(res, phases, t0, t_end)
    res.tracking, why = tr.result(t0, t_end, window, ss_from, "tracking") if tr else (None, _why_tracking(act_pos))
    if why:
        res.unavailable.append(why)
    res.attitude, why = at.result(t0, t_end, window, ss_from, "attitude") if at else (None, _why_att(act_att))
    if why:
        res.unavailable.append(why)
    if ob is not None:
        res.observer, why = ob.result(t0, t_end, window, ss_from)
    else:
        why = ("observer estimates: no CONTROLLER_STATUS (private dialect) in the log"
               if not present("CONTROLLER_STATUS") else
               "observer vs truth: no DISTURBANCE_TRUTH (simulator truth, sim.tlog only) in the log")  # fmt: skip
    if why:
        res.unavailable.append(why)
    if co is not None:
        res.contact, whys = co.result(t_end)
    else:
        whys = ["contact force: no CONTACT_WRENCH or CONTACT_STATUS in the log"]
    res.unavailable.extend(whys)
    if sa is not None:
        res.saturation = sa.result()
    else:
        res.unavailable.append("rotor saturation: no CONTROLLER_STATUS or HIL_ACTUATOR_CONTROLS in the log")
    if ti is not None:
        res.timing = ti.result()
    else:
        res.unavailable.append("loop timing: no HIL_SENSOR or ODOMETRY (sim link, every step) in the log")
    if extra["HIL_ACTUATOR_CONTROLS"] is None:
        res.unavailable.append("rotor speeds: no HIL_ACTUATOR_CONTROLS (sim link) in the log")
    if extra["JOINT_STATE"] is None:
        res.unavailable.append("joint angles: no JOINT_STATE (private dialect, sim link) in the log")
    if series is not None:
        res.series = series.result()
    res.warnings = an.reader_warnings(stats, vinfo)
    return res


AXES_POS = an.AXES


def _only(log: TlogData, name: str | None) -> TlogData:
    """The block restricted to one message type (so that a source chooser sees the one chosen globally)."""
    msgs = {name: log.messages[name]} if name and name in log.messages else {}
    return TlogData(path=log.path, stats=log.stats, messages=msgs, _clock=log._clock)


def _pos_ref(blk, name):
    return an._pos_reference(_only(blk, name)) if name else None


def _att_ref(blk, name):
    return an._att_reference(_only(blk, name)) if name else None


def _why_tracking(act):
    if act is None:
        return "tracking error: no ODOMETRY or LOCAL_POSITION_NED (actual position) in the log"
    return "tracking error: no CONTROLLER_STATUS.pos_ref or POSITION_TARGET_LOCAL_NED (reference)"


def _why_att(act):
    if act is None:
        return "attitude error: no ODOMETRY or ATTITUDE in the log"
    return "attitude error: no CONTROLLER_STATUS.att_ref or ATTITUDE_TARGET (reference)"


class _Carry:
    """The last sample of a reference stream, prepended to the next block's (for a hold across blocks)."""

    def __init__(self) -> None:
        self.t = None
        self.v = None

    def with_prev(self, t: np.ndarray, v: np.ndarray):
        full_t = t if self.t is None else np.concatenate([self.t, t])
        full_v = v if self.v is None else np.concatenate([self.v, v])
        if t.size:
            self.t, self.v = t[-1:].copy(), v[-1:].copy()
        return full_t, full_v


class _Tracking:
    """tracking_section / attitude_section over blocks."""

    def __init__(self, unit: str, names) -> None:
        self.unit = unit
        self.names = names
        self.acc = _VectorAcc(names, unit)
        self.carry = _Carry()
        self.src = None
        self.any_overlap = False

    def add(self, blk, act, ref, t0, window, ss_from, phases, series, rows) -> None:
        if act is None or ref is None:
            if ref is not None:
                self.carry.with_prev(ref[1], ref[2])
            return
        self.src = (ref[0], act[0])
        tr, vr = self.carry.with_prev(ref[1], ref[2])
        if not act[1].size or not tr.size:
            return
        t, r, a = an._align(tr, vr, act[1], act[2])
        if t.size == 0:
            return
        self.any_overlap = True
        if self.unit == "m":
            e = flip_vec3_array(r - a)
        else:
            e = flip_vec3_array(an.wrap_pi(r - a))
        self.acc.add(t, e, window, ss_from, phases.at(t))
        if series is not None:
            if self.unit == "m":
                series.put("tracking", rows, t=t - t0, ref_nwu=flip_vec3_array(r), act_nwu=flip_vec3_array(a), e_nwu=e)
                series.put("position", rows, t=act[1] - t0, act_nwu=flip_vec3_array(act[2]))
            else:
                series.put("attitude", rows, t=t - t0, ref=flip_vec3_array(r), act=flip_vec3_array(a), e=e)

    def result(self, t0, t_end, window, ss_from, what):
        if not self.any_overlap:
            if what == "tracking":
                return None, "tracking error: reference and actual position do not overlap in time"
            return None, "attitude error: reference and attitude do not overlap in time"
        sec = self.acc.result(t0, t_end, window, ss_from)
        frame = "world NWU (x north, y west, z up)" if what == "tracking" else "paper Euler (phi, theta, psi), body FLU"
        sec.update({"reference": self.src[0], "actual": self.src[1], "frame": frame})
        return sec, None


class _Observer:
    """observer_section over blocks."""

    def __init__(self) -> None:
        self.parts = {}
        for label, names in (("force", an.AXES), ("torque", an.ANGLES)):
            self.parts[label] = {
                "axes": [_AxisAcc() for _ in names],
                "phases": _PhaseAcc(names, ph.FLYING),
                "est_ss": [[0.0, 0] for _ in names],
                "tru_ss": [[0.0, 0] for _ in names],
                "final": None,
                "carry": _Carry(),
            }
        self.any = False

    def add(self, blk, t0, window, ss_from, phases, series, rows) -> None:
        cs = an._series(blk, "CONTROLLER_STATUS") if "CONTROLLER_STATUS" in blk else None
        dt = an._series(blk, "DISTURBANCE_TRUTH") if "DISTURBANCE_TRUTH" in blk else None
        for est_name, truth_name, label in (
            ("dob_force", "lumped_force", "force"),
            ("dob_torque", "lumped_torque", "torque"),
        ):
            p = self.parts[label]
            tru = (flip_vec3_array(blk["DISTURBANCE_TRUTH"][truth_name][dt[1]].astype(np.float64))
                   if dt is not None else None)  # fmt: skip
            if dt is not None:
                td, tru = p["carry"].with_prev(dt[0], tru)
            if cs is None or dt is None or not td.size or not cs[0].size:
                continue
            est = flip_vec3_array(blk["CONTROLLER_STATUS"][est_name][cs[1]].astype(np.float64))
            t, tr, es = an._align(td, tru, cs[0], est)
            if t.size == 0:
                continue
            self.any = True
            err = es - tr
            codes = phases.at(t)
            fly = np.isin(codes, ph.FLYING)
            ss = (t >= ss_from - _EPS) & fly
            for i, a in enumerate(p["axes"]):
                a.add(t, err[:, i], window, ss_from, fly)
                p["est_ss"][i][0] += float(np.sum(es[ss, i]))
                p["est_ss"][i][1] += int(np.count_nonzero(ss))
                p["tru_ss"][i][0] += float(np.sum(tr[ss, i]))
                p["tru_ss"][i][1] += int(np.count_nonzero(ss))
            p["final"] = es[-1].copy()
            p["phases"].add(err, codes)
            if series is not None:
                series.put("observer_" + label, rows, t=t - t0, est=es, truth=tr)

    def result(self, t0, t_end, window, ss_from):
        if not self.any:
            return None, "observer vs truth: CONTROLLER_STATUS and DISTURBANCE_TRUTH do not overlap in time"
        out: dict = {"frame": "world NWU force, body FLU torque (paper frames)"}
        for label, names, unit in (("force", an.AXES, "n"), ("torque", an.ANGLES, "nm")):
            p = self.parts[label]
            axes = {}
            for i, n in enumerate(names):
                st = p["axes"][i].result(unit)
                es, tr = p["est_ss"][i], p["tru_ss"][i]
                st["estimate_ss_mean_" + unit] = es[0] / es[1] if es[1] else None
                st["truth_ss_mean_" + unit] = tr[0] / tr[1] if tr[1] else None
                st["estimate_final_" + unit] = float(p["final"][i])
                axes[n] = st
            out[label] = {"error": "estimate - truth", "axes": axes, "phases": p["phases"].result(unit)}
        out["window_s"] = [window[0] - t0, min(window[1], t_end) - t0]
        out["steady_state_s"] = [ss_from - t0, t_end - t0]
        out["phases_counted"] = [ph.NAMES[c] for c in ph.FLYING]
        return out, None


class _Contact:
    """contact_section over blocks."""

    def __init__(self, cfg, t0, meas_src, tgt_src) -> None:
        self.cfg, self.t0 = cfg, t0
        self.meas, self.tgt = meas_src, tgt_src
        if self.tgt is None and cfg.force_target_n is not None:
            self.tgt_name = "--force-target"
        else:
            self.tgt_name = f"{tgt_src[0]}.{tgt_src[1]}" if tgt_src else None
        self.samples = 0
        self.period = _Period()
        self.n_contact = 0
        self.peak_w = None
        self.peak_all = None
        self.peak_inc = None
        self.t_c = None
        self.last_inc = None
        self.loss_from = None
        self.n_events = 0
        self.events = []
        self.t_last = None
        self.tcarry = _Carry()
        self.win = [_Stat(), 0.0, 0.0, 0]  # error stats, sum force, sum target, count
        self.win_all = _Stat()
        self.win_samples = 0

    @staticmethod
    def _max(a, b):
        return b if a is None else float(np.max([a, b]))

    def _event(self, t_s, dur, regained) -> None:
        if dur >= self.cfg.contact_loss_min_s:
            self.n_events += 1
            if len(self.events) < an.MAX_LIST:
                self.events.append({"t_s": t_s - self.t0, "duration_s": float(dur), "regained": regained})

    def add(self, blk, series, rows) -> None:
        cfg, t0 = self.cfg, self.t0
        name, fkey = self.meas
        s = an._series(blk, name) if name in blk else None
        tgt = None
        if self.tgt is not None:
            ts = an._series(blk, self.tgt[0]) if self.tgt[0] in blk else None
            if ts is not None:
                tt, tv = self.tcarry.with_prev(ts[0], blk[self.tgt[0]][self.tgt[1]][ts[1]].astype(np.float64))
            else:
                tt, tv = self.tcarry.with_prev(np.zeros(0), np.zeros(0))
        if s is None or not s[0].size:
            return
        t, idx = s
        m = blk[name]
        f = m[fkey][idx].astype(np.float64)
        inc = m["in_contact"][idx] != 0
        if self.tgt is not None:
            held, ok = an.hold(tt, tv, t, max_age_s=math.inf)
            tgt = np.where(ok, held, np.nan)
        elif cfg.force_target_n is not None:
            tgt = np.full(t.size, float(cfg.force_target_n))
        self.samples += int(t.size)
        self.period.add(t)
        self.n_contact += int(np.count_nonzero(inc))
        in_w = (t >= t0 + cfg.window_s[0] - _EPS) & (t <= t0 + cfg.window_s[1] + _EPS)
        if np.any(in_w):
            self.peak_w = self._max(self.peak_w, np.max(f[in_w]))
        self.peak_all = self._max(self.peak_all, np.max(f))
        if np.any(inc):
            self.peak_inc = self._max(self.peak_inc, np.max(f[inc]))
        if self.t_c is None and np.any(inc):
            first = int(np.argmax(inc))
            self.t_c = float(t[first])
            self.last_inc = True
            ti, ii = t[first:], inc[first:]
        elif self.t_c is not None:
            ti, ii = t, inc
        else:
            ti, ii = t[:0], inc[:0]
        if ti.size:  # losses of contact: runs of not-in-contact after the first contact
            prev = np.concatenate([[self.last_inc], ii[:-1]])
            for j in np.nonzero(prev != ii)[0].tolist():
                if not ii[j]:
                    self.loss_from = float(ti[j])
                else:
                    self._event(self.loss_from, float(ti[j]) - self.loss_from, True)
                    self.loss_from = None
            self.last_inc = bool(ii[-1])
        self.t_last = float(t[-1])
        if tgt is not None and self.t_c is not None:
            e = tgt - f
            a = self.t_c + cfg.force_settle_s
            b = t0 + cfg.window_s[1]
            w = (t >= a - _EPS) & (t <= b + _EPS) & np.isfinite(e)
            self.win_samples += int(np.count_nonzero(w))
            if np.any(w):
                self.win[0].add(e[w])
                self.win[1] += float(np.sum(f[w]))
                self.win[2] += float(np.sum(tgt[w]))
                self.win[3] += int(np.count_nonzero(w))
            w2 = (t >= a - _EPS) & np.isfinite(e)
            self.win_all.add(e[w2])
        if series is not None:
            series.put("contact", rows, t=t - t0, force=f, target=tgt, in_contact=inc)

    def result(self, t_end):
        cfg, t0 = self.cfg, self.t0
        period = self.period.value()
        out: dict = {"measured": f"{self.meas[0]}", "samples": self.samples, "sample_period_s": period}
        out["time_in_contact_s"] = float(self.n_contact * period)
        out["force_peak_n"] = self.peak_w
        out["force_peak_window_s"] = [cfg.window_s[0], min(t0 + cfg.window_s[1], t_end) - t0]
        out["force_peak_all_n"] = self.peak_all
        out["force_peak_in_contact_n"] = self.peak_inc
        unavailable = []
        if self.t_c is None:
            out["t_contact_s"] = None
            out["note"] = "no contact in the log"
            return out, unavailable
        out["t_contact_s"] = self.t_c - t0
        if self.loss_from is not None:
            self._event(self.loss_from, self.t_last - self.loss_from + period, False)
            self.loss_from = None
        out["loss_of_contact_events"] = self.n_events
        out["losses"] = self.events
        if self.tgt_name is None:
            unavailable.append(
                "contact force error: no force target in the log (CONTACT_STATUS, FORCE_TARGET); "
                "give one with --force-target N"
            )
            return out, unavailable
        out["target"] = self.tgt_name
        a = self.t_c + cfg.force_settle_s
        b = t0 + cfg.window_s[1]
        win = {"from_s": a - t0, "to_s": min(b, t_end) - t0, "samples": self.win_samples}
        st = self.win[0]
        if st.n:
            win.update({"rms_n": math.sqrt(st.ss / st.n), "max_abs_n": st.mx, "mean_force_n": self.win[1] / st.n,
                        "mean_target_n": self.win[2] / st.n})  # fmt: skip
        out["after_transient"] = win
        if self.win_all.n:
            out["after_transient_all"] = {"from_s": a - t0, "rms_n": math.sqrt(self.win_all.ss / self.win_all.n),
                                          "max_abs_n": self.win_all.mx}  # fmt: skip
        return out, unavailable


class _Saturation:
    """saturation_section over blocks."""

    def __init__(self, src: str) -> None:
        self.src = src
        self.period = _Period()
        self.rotor = np.zeros(4, dtype=np.int64)
        self.any = 0
        self.n = 0
        self.episodes = 0
        self.last = 0

    def add(self, blk, t0, series, rows) -> None:
        if self.src not in blk:
            return
        t, idx = an._series(blk, self.src)
        if not t.size:
            return
        if self.src == "CONTROLLER_STATUS":
            bits = blk["CONTROLLER_STATUS"]["saturated"][idx]
            sat = np.stack([(bits >> i) & 1 for i in range(4)], axis=1).astype(bool)
        else:
            c = blk["HIL_ACTUATOR_CONTROLS"]["controls"][idx][:, :4]
            lo = 100.0 / ids.ROTOR_OMEGA_MAX_RAD_S
            sat = (c >= 1.0) | ((c > 0) & (c <= lo))
        self.period.add(t)
        anyr = np.any(sat, axis=1)
        self.rotor += np.count_nonzero(sat, axis=0)
        self.any += int(np.count_nonzero(anyr))
        self.n += int(anyr.size)
        edges = np.diff(np.concatenate([[self.last], anyr.astype(np.int8)]))
        self.episodes += int(np.count_nonzero(edges == 1))
        self.last = int(anyr[-1])
        if series is not None:
            series.put("saturation", rows, t=t - t0, any=anyr)

    def result(self) -> dict:
        period = self.period.value()
        src = ("CONTROLLER_STATUS.saturated" if self.src == "CONTROLLER_STATUS"
               else "HIL_ACTUATOR_CONTROLS.controls[0:4] at 0..1 limits")  # fmt: skip
        return {
            "source": src,
            "sample_period_s": period,
            "rotor_s": {f"rotor{i + 1}": float(self.rotor[i] * period) for i in range(4)},
            "any_rotor_s": float(self.any * period),
            "fraction": float(self.any / max(self.n, 1)),
            "episodes": self.episodes,
        }


def _member(x: np.ndarray, sorted_y: np.ndarray) -> np.ndarray:
    """x in sorted_y, elementwise."""
    if not sorted_y.size:
        return np.zeros(x.shape, dtype=bool)
    pos = np.clip(np.searchsorted(sorted_y, x), 0, sorted_y.size - 1)
    return sorted_y[pos] == x


class _Timing:
    """timing_section over blocks: the step's histogram gives the median step, the gaps and their counts."""

    def __init__(self, name: str, cfg) -> None:
        self.name, self.cfg = name, cfg
        self.records = 0
        self.steps = 0
        self.repeated = 0
        self.backward = 0
        self.d = _Hist()
        self.first_at: dict[int, list[int]] = {}  # step difference -> the first MAX_LIST times it follows
        self.last_raw = None
        self.u_first = None
        self.u_last = None
        self.wall = [None, None]
        self.hac = False
        self.pending_u = np.zeros(0, dtype=np.int64)
        self.prev_th = np.zeros(0, dtype=np.int64)
        self.unanswered = 0

    def add(self, blk) -> None:
        m = blk.get(self.name)
        if m is None:
            return
        raw = np.asarray(m["time_usec"]).astype(np.int64)
        if not raw.size:
            return
        self.records += int(raw.size)
        d_raw = np.diff(raw) if self.last_raw is None else np.diff(np.concatenate([[self.last_raw], raw]))
        self.repeated += int(np.count_nonzero(d_raw == 0))
        self.backward += int(np.count_nonzero(d_raw < 0))
        if self.backward:
            raise BlocksUnsupportedError(f"{self.name}.time_usec runs backwards")
        u = raw if np.all(d_raw > 0) else np.unique(raw)
        if self.last_raw is not None and u.size and u[0] == self.last_raw:
            u = u[1:]
        if u.size:
            uu = u if self.u_last is None else np.concatenate([[self.u_last], u])
            d = np.diff(uu)
            self.d.add(d)
            for v in np.unique(d).tolist():
                lst = self.first_at.setdefault(v, [])
                if len(lst) < an.MAX_LIST:
                    at = np.nonzero(d == v)[0][: an.MAX_LIST - len(lst)]
                    lst.extend(uu[at].tolist())
            self.steps += int(u.size)
            if self.u_first is None:
                self.u_first = int(u[0])
            self.u_last = int(u[-1])
        self.last_raw = int(raw[-1])
        wall = m.t_log_us.astype(np.int64)
        self.wall[0] = int(wall.min()) if self.wall[0] is None else min(self.wall[0], int(wall.min()))
        self.wall[1] = int(wall.max()) if self.wall[1] is None else max(self.wall[1], int(wall.max()))
        hac = blk.get("HIL_ACTUATOR_CONTROLS")
        if self.name == "HIL_SENSOR" and hac is not None and "time_usec" in hac:
            self.hac = True
            th = np.asarray(hac["time_usec"]).astype(np.int64)
            if th.size > 1 and not bool(np.all(th[1:] >= th[:-1])):
                th = np.sort(th)
            cand_th = np.concatenate([self.prev_th, th])  # sorted: the own time never decreases
            old = _member(self.pending_u, cand_th)
            self.unanswered += int(np.count_nonzero(~old))
            new = np.ones(u.size, dtype=bool) if np.array_equal(u, th) else _member(u, cand_th)
            self.pending_u = u[~new]
            self.prev_th = th

    def result(self) -> dict:
        step = int(self.cfg.step_us) if self.cfg.step_us else (int(self.d.median()) if self.d.size() else 0)
        out: dict = {"clock": f"{self.name}.time_usec", "records": self.records, "steps": self.steps,
                     "step_us": step, "repeated_records": self.repeated, "backward_jumps": self.backward}  # fmt: skip
        if step > 0 and self.d.size():
            gaps = {v: k for v, k in self.d.c.items() if v > 1.5 * step}
            out["gaps"] = int(sum(gaps.values()))
            out["missing_steps"] = int(sum((np.round(v / step) - 1) * k for v, k in gaps.items())) if gaps else 0
            out["max_gap_us"] = int(self.d.max())
            lst = sorted((t, v) for v in gaps for t in self.first_at.get(v, []))[: an.MAX_LIST]
            out["gap_list"] = [{"t_s": float(t) * 1e-6, "gap_us": int(v)} for t, v in lst]
            out["irregular_steps"] = int(sum(k for v, k in self.d.c.items() if v != step and v <= 1.5 * step))
        if self.hac:
            out["unanswered_steps"] = self.unanswered + int(self.pending_u.size)
        span_sim = (self.u_last - self.u_first) * 1e-6 if self.steps > 1 else 0.0
        span_wall = (self.wall[1] - self.wall[0]) * 1e-6 if self.records > 1 else 0.0
        out["sim_s"] = span_sim
        out["wall_s"] = span_wall
        out["real_time_factor"] = span_sim / span_wall if span_wall > 0 else None
        return out


def analyze_path(path: str | os.PathLike, cfg: an.AnalysisConfig, keep_series: bool, cache_dir: str | None):
    """Open (or build) the cache of `path` with what analyze needs and analyse it block by block, or whole when
    the log is small or out of time order; the result is kept in the cache (`results/`, keyed by the
    configuration, whether series are kept, and the analysis code), so that the same analysis of an unchanged
    log is read back, not recomputed. Returns the Analysis with `.cache` set."""
    from ground.logs.cache import open_store  # noqa: PLC0415

    p = os.fspath(path)
    cols = {k: v for k, v in an.NEEDED_COLUMNS.items() if v}
    store, note = open_store(p, messages=list(an.NEEDED_COLUMNS), columns=cols, cache_dir=cache_dir)
    try:
        gp = ph.run_ground_plane(p)
        key = result.result_key(cfg, keep_series, gp)
        res = None if store.temporary else result.load_result(store.folder, key)
        if res is not None:
            res.cache = note + " (analysis kept from an earlier run)"
            return res
        try:
            if store.stats.decoded <= WHOLE_BELOW:
                raise BlocksUnsupportedError("small log")
            res = analyze_store(store, cfg, keep_series=keep_series, ground_plane=gp)
        except BlocksUnsupportedError:
            res = an.analyze(store.tlog_data(mmap=not store.temporary), cfg, keep_series=keep_series,
                             ground_plane=gp)  # fmt: skip
        if not store.temporary:
            result.save_result(store.folder, key, res)
    finally:
        store.close()
    res.cache = note
    return res


WHOLE_BELOW = 2_000_000  # records: a log with fewer is analysed whole (in memory, as fast)
