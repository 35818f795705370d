"""Metrics of a flight log: pure functions from decoded columns (`TlogData`) to an `Analysis`.

Conventions (paper-spec sections 10-11):
- e = reference - actual. Position, attitude, observer and force errors are reported in the paper's
  frames (world NWU: x north, y west, z up; body FLU), flipped from the wire's NED / FRD by
  D = diag(1, -1, -1) (Euler angles as (phi, -theta, -psi)), so that signed values (the z steady-state
  error, the observer's f_z) compare with the paper's directly.
- Metrics window: [t0 + window_s[0], t0 + window_s[1]] with t0 the start of the run (the earliest own time
  of the log: simulated t = 0 in our logs); default 0-20 s as in the paper. e_max = max |e|,
  RMS = sqrt(mean e^2) over the window. Steady state: the last `steady_state_s` seconds of the run
  (mean and RMS). Force metrics on [t_contact + force_settle_s, window end].
- SI units everywhere (m, rad, N, N m, s); keys carry the unit.

What a log cannot give (another autopilot's log without our private messages) goes into
`Analysis.unavailable` as "what: reason".
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import re
from dataclasses import asdict

import numpy as np

from ground.logs import phases as ph
from ground.logs.decimate import envelope_indices
from ground.logs.reader import TlogData, read_tlog
from ground.logs.systems import enum_name as _enum_name
from ground.logs.systems import select_vehicle
from protocol import frames, ids
from protocol.frames import flip_vec3_array
from protocol.mav import dialect, mavutil

AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")
_EPS = 1e-9  # s: window edges are inclusive (as in scripts/paper_metrics.py)
MAX_LIST = 200  # cap on listed events (STATUSTEXT, gaps, contact losses) in the result

from ground.logs.result import NEEDED_COLUMNS, Analysis, AnalysisConfig, _jsonable  # noqa: E402, F401 - the one home

# ----------------------------------------------------------------------------------------------------
# small pure helpers


def dedup_times(t: np.ndarray, allow_slice: bool = False):
    """Indices that sort `t` and keep the last record of each repeated time (the simulator re-sends the
    t = 0 frames until the flight stack answers). With allow_slice, slice(None) when `t` is already
    strictly increasing (no copy)."""
    if t.size == 0:
        return np.zeros(0, dtype=np.int64)
    d = np.diff(t)
    if allow_slice and np.all(d > 0):
        return slice(None)
    if np.all(d >= 0):
        order = np.arange(t.size)
        ts = t
    else:
        order = np.argsort(t, kind="stable")
        ts = t[order]
    keep = np.ones(ts.size, dtype=bool)
    keep[:-1] = ts[1:] != ts[:-1]
    return order[keep]


def hold(t_src: np.ndarray, v_src: np.ndarray, t_at: np.ndarray, max_age_s: float):
    """Zero-order hold of (t_src, v_src) (sorted, unique times) at t_at: (values, valid mask). A sample
    older than max_age_s does not count."""
    o = ph.same_times_at(t_src, t_at) if max_age_s >= 0 else -1
    if o >= 0:  # every t_at is a sample time: held at age 0
        return v_src[o : o + t_at.size].copy(), np.ones(t_at.size, dtype=bool)
    idx = np.searchsorted(t_src, t_at, side="right") - 1
    valid = idx >= 0
    idx_c = np.clip(idx, 0, max(t_src.size - 1, 0))
    if t_src.size:
        valid &= (t_at - t_src[idx_c]) <= max_age_s
    else:
        valid[:] = False
    return v_src[idx_c], valid


def median_period(t: np.ndarray) -> float:
    if t.size < 2:
        return 0.0
    d = np.diff(t)
    d = d[d > 0]
    return float(np.median(d)) if d.size else 0.0


wrap_pi = frames.wrap_pi_array  # the one wrap_pi (protocol.frames), on arrays


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (w, x, y, z) to (n, 3) ZYX Euler angles (roll, pitch, yaw), rad."""
    q = q.astype(np.float64)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def axis_stats(t: np.ndarray, e: np.ndarray, window: tuple[float, float], ss_from: float, unit: str, keep=None) -> dict:
    """Metrics of a 1-D error signal: max |e| and RMS over the window, mean and RMS over the steady state
    [ss_from, end], max and RMS over the whole log; only the samples where `keep` (a mask) is true."""
    u = unit
    out: dict = {}
    w = (t >= window[0] - _EPS) & (t <= window[1] + _EPS)
    ss = t >= ss_from - _EPS
    al = np.ones(t.shape, dtype=bool)
    if keep is not None:
        w, ss, al = w & keep, ss & keep, keep
    for key, mask in (("window", w), ("steady_state", ss), ("all", al)):
        v = e[mask]
        v = v[np.isfinite(v)]
        if v.size == 0:
            out[key] = None
            continue
        d = {f"max_abs_{u}": float(np.max(np.abs(v))), f"rms_{u}": float(np.sqrt(np.mean(v * v)))}
        d[f"mean_{u}"] = float(np.mean(v))
        d["samples"] = int(v.size)
        out[key] = d
    return out


def _windows(t: np.ndarray, t0: float, t_end: float, cfg: AnalysisConfig) -> tuple[tuple[float, float], float]:
    """Metrics window and steady-state start (never before the run start)."""
    return (t0 + cfg.window_s[0], t0 + cfg.window_s[1]), max(t0, t_end - cfg.steady_state_s)


MAX_SERIES_POINTS = 400_000  # per series kept for plots (every k-th sample beyond that)


def _put(series: dict | None, key: str, **arrays) -> None:
    """Keep a time series for the plots (nothing when series is None), at most MAX_SERIES_POINTS samples:
    the min/max envelope of every column (ground.logs.decimate), so that spikes survive."""
    if series is None:
        return
    cols = [v for name, v in arrays.items() if name != "t" and isinstance(v, np.ndarray)]
    idx = envelope_indices([c.astype(np.float64) if c.dtype == bool else c for c in cols], MAX_SERIES_POINTS)
    series[key] = {name: (v[idx] if isinstance(v, np.ndarray) else v) for name, v in arrays.items()}


def phase_stats(e: np.ndarray, codes: np.ndarray, names, unit: str, which=(0, 1, 2, 3)) -> dict:
    """Per flight phase (ground.logs.phases) and axis: max |e|, RMS, mean and samples over the whole log."""
    out: dict = {}
    for c in which:
        m = codes == c
        if not np.any(m):
            continue
        per = {}
        for i, n in enumerate(names):
            v = e[m, i]
            v = v[np.isfinite(v)]
            if v.size:
                per[n] = {
                    f"max_abs_{unit}": float(np.max(np.abs(v))),
                    f"rms_{unit}": float(np.sqrt(np.mean(v * v))),
                    f"mean_{unit}": float(np.mean(v)),
                    "samples": int(v.size),
                }
        out[ph.NAMES[c]] = per
    return out


def _vector_section(t, e, names, t0, t_end, cfg, unit, phases: ph.Phases | None = None, keep_phases=None) -> dict:
    """Window, steady-state and whole-log metrics per axis, and per flight phase. keep_phases: the phase
    codes counted in the window/steady-state/whole-log metrics (default all)."""
    window, ss_from = _windows(t, t0, t_end, cfg)
    sec = {
        "window_s": [window[0] - t0, min(window[1], t_end) - t0],
        "steady_state_s": [ss_from - t0, t_end - t0],
        "samples": int(t.size),
    }
    if t_end < window[1]:
        sec["note"] = f"log ends at {t_end - t0:.3f} s, before the end of the metrics window"
    codes = phases.at(t) if phases is not None else None
    keep = None
    if codes is not None and keep_phases is not None:
        keep = np.isin(codes, keep_phases)
        sec["phases_counted"] = [ph.NAMES[c] for c in keep_phases]
    sec["axes"] = {n: axis_stats(t, e[:, i], window, ss_from, unit, keep) for i, n in enumerate(names)}
    if codes is not None:
        sec["phases"] = phase_stats(e, codes, names, unit, keep_phases if keep_phases is not None else range(4))
    return sec


# ----------------------------------------------------------------------------------------------------
# summary


px4_mode_name = ids.px4_mode_name  # the one PX4 mode decoder (protocol.ids)


def mode_name(autopilot: int, mav_type: int, base_mode: int, custom_mode: int) -> str:
    if not base_mode & dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and custom_mode == 0:
        return f"base_mode 0x{base_mode:02x}"
    if autopilot == dialect.MAV_AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if autopilot == dialect.MAV_AUTOPILOT_ARDUPILOTMEGA:
        mapping = mavutil.mode_mapping_bynumber(mav_type) or {}
        return mapping.get(int(custom_mode), f"custom_mode {custom_mode}")
    return f"custom_mode {custom_mode}"


def _vehicle_heartbeats(log: TlogData, vehicle: tuple[int, int] | None):
    """The vehicle's HEARTBEATs that report a mode (base_mode or custom_mode set: the flight stack's one
    sim-link heartbeat reports none), and their times; None without any."""
    hb = log.get("HEARTBEAT")
    if hb is None:
        return None
    mask = (hb["type"] != dialect.MAV_TYPE_GCS) & (hb["autopilot"] != dialect.MAV_AUTOPILOT_INVALID)
    if vehicle is not None:
        mask &= (hb.sysid == vehicle[0]) & (hb.compid == vehicle[1])
    mask &= (hb["base_mode"] != 0) | (hb["custom_mode"] != 0)
    if not np.any(mask):
        return None
    return hb.select(mask), log.time_s("HEARTBEAT")[mask]


def _changes(t: np.ndarray, values: list) -> list[tuple[float, object]]:
    out = []
    last = object()
    for ti, v in zip(t.tolist(), values, strict=True):
        if v != last:
            out.append((ti, v))
            last = v
    return out


def _vehicle_ids(vinfo: dict) -> tuple[int, int] | None:
    v = vinfo.get("vehicle")
    if not v:
        return None
    a, b = v.split("/")
    return int(a), int(b)


def summarize(
    log: TlogData,
    t0: float,
    vinfo: dict | None = None,
    phases: ph.Phases | None = None,
    bounds: tuple[float, float, float, int] | None = None,
) -> dict:
    """Run summary. vinfo: ground.logs.systems.select_vehicle's info (which vehicle, what else the log holds);
    phases: the arming signal (sim.tlog: every step) for the arming timeline. bounds: (run start s, run end s,
    tlog span s, first tlog time µs) when `log` holds only part of the log's messages (ground.logs.blocks)."""
    s = log.stats
    vinfo = vinfo or {}
    vehicle = _vehicle_ids(vinfo)
    if bounds is None:
        t_lo, t_hi = run_start(log), run_end(log)
        first_log_us = min((int(m.t_log_us.min()) for m in log.messages.values() if len(m)), default=0)
        wall_span_s = log.log_time_span_s()
    else:
        t_lo, t_hi, wall_span_s, first_log_us = bounds
    out: dict = {
        "file": os.path.basename(log.path),
        "file_bytes": s.file_bytes,
        "messages": s.records,
        "duration_s": t_hi - t_lo,
        "start_s": t_lo,
        "wall_duration_s": wall_span_s,
        "wall_start_utc": _dt.datetime.fromtimestamp(first_log_us * 1e-6, tz=_dt.UTC).isoformat()
        if first_log_us
        else None,
        "message_counts": dict(sorted(s.counts.items())),
    }
    systems = {}
    hb = log.get("HEARTBEAT")
    if hb is not None:
        for sy, co, ty, ap in {
            (int(a), int(b), int(c), int(d))
            for a, b, c, d in zip(hb.sysid, hb.compid, hb["type"], hb["autopilot"], strict=True)
        }:
            systems[f"{sy}/{co}"] = {
                "type": _enum_name("MAV_TYPE", ty),
                "autopilot": _enum_name("MAV_AUTOPILOT", ap),
            }
    out["systems"] = systems
    if vinfo.get("vehicle"):
        out["vehicle"] = vinfo["vehicle"]
    out["vehicle_selected_by"] = vinfo.get("selected_by")
    out["other_systems"] = vinfo.get("other_systems", {})
    out["other_records"] = vinfo.get("other_records", 0)
    vh = _vehicle_heartbeats(log, vehicle)
    modes, arming, states = [], [], []
    failsafes: list[dict] = []
    out["modes_source"] = None
    if vh is not None:
        hbv, t = vh
        names = [
            mode_name(ap, ty, bm, cm)
            for ap, ty, bm, cm in zip(
                hbv["autopilot"].tolist(),
                hbv["type"].tolist(),
                hbv["base_mode"].tolist(),
                hbv["custom_mode"].tolist(),
                strict=True,
            )
        ]
        modes = [{"t_s": a - t0, "mode": b} for a, b in _changes(t, names)]
        out["modes_source"] = "HEARTBEAT.custom_mode"
        st = [_enum_name("MAV_STATE", v) for v in hbv["system_status"].tolist()]
        states = [{"t_s": a - t0, "state": b} for a, b in _changes(t, st)]
        for e in states:
            if e["state"] in ("MAV_STATE_CRITICAL", "MAV_STATE_EMERGENCY", "MAV_STATE_FLIGHT_TERMINATION"):
                failsafes.append({"t_s": e["t_s"], "source": "HEARTBEAT", "text": e["state"]})
    arm = phases.armed if phases is not None else ph.arming_signal(log, vehicle)
    out["arming_source"] = arm.source if arm is not None else None
    if arm is not None:
        at = np.concatenate([[0], np.nonzero(arm.v[1:] != arm.v[:-1])[0] + 1]) if arm.v.size else []
        arming = [{"t_s": float(arm.t_s[i]) - t0, "armed": bool(arm.v[i])} for i in at[:MAX_LIST]]
    out["modes"] = modes[:MAX_LIST]
    out["arming"] = arming
    out["system_status"] = states[:MAX_LIST]
    texts = statustexts(log, t0)
    for e in texts:
        if re.search(r"fail[- ]?safe", e["text"], re.IGNORECASE):
            failsafes.append({"t_s": e["t_s"], "source": "STATUSTEXT", "text": e["text"]})
    failsafes.sort(key=lambda e: e["t_s"])
    out["failsafes"] = failsafes[:MAX_LIST]
    out["statustext"] = texts[:MAX_LIST]
    if len(texts) > MAX_LIST:
        out["statustext_total"] = len(texts)
    out["commands"] = commands(log, t0)
    return out


STATUSTEXT_CHUNK = 50  # characters of STATUSTEXT.text; a shorter chunk ends its message


def statustexts(log: TlogData, t0: float) -> list[dict]:
    """STATUSTEXT messages, chunks reassembled (MAVLink: a message longer than 50 characters is sent as chunks
    with the same non-zero `id` and `chunk_seq` 0, 1, ...; the last chunk is shorter than 50 characters).
    Chunks are joined per source (sysid, compid) and id, in chunk_seq order; a repeated chunk is dropped; a
    chunk_seq 0 of an id still open starts a new message (the old one is kept, marked incomplete), as does a
    message still open at the end of the log. Each message is stamped with its first chunk's time."""
    st = log.get("STATUSTEXT")
    if st is None:
        return []
    t = log.time_s("STATUSTEXT")
    order = np.argsort(t, kind="stable")
    texts = st.text("text")
    out: list[dict] = []
    open_msgs: dict[tuple[int, int, int], dict] = {}

    def close(key):
        e = open_msgs.pop(key)
        chunks = e.pop("_chunks")
        seqs = sorted(chunks)
        e["text"] = "".join(chunks[k] for k in seqs)
        ended = e.pop("_ended")
        if seqs != list(range(len(seqs))) or not ended:
            e["incomplete"] = True
        else:
            e.pop("incomplete", None)

    sev_a, id_a, seq_a = st["severity"].tolist(), st["id"].tolist(), st["chunk_seq"].tolist()
    sy_a, co_a, tl = st.sysid.tolist(), st.compid.tolist(), t.tolist()
    for i in order.tolist():
        txt, tid, seq, sy, co = texts[i], id_a[i], seq_a[i], sy_a[i], co_a[i]
        e = {"t_s": tl[i] - t0, "severity": _enum_name("MAV_SEVERITY", sev_a[i]), "text": txt, "sysid": sy}
        if not tid:
            out.append(e)
            continue
        key = (sy, co, tid)
        cur = open_msgs.get(key)
        if cur is not None and (seq in cur["_chunks"] and cur["_chunks"][seq] == txt):
            continue  # the same chunk again
        if cur is not None and (seq == 0 or seq in cur["_chunks"]):
            close(key)
            cur = None
        if cur is None:
            e["_chunks"], e["_ended"] = {}, False
            open_msgs[key] = cur = e
            out.append(e)
        cur["_chunks"][seq] = txt
        if len(txt) < STATUSTEXT_CHUNK:
            cur["_ended"] = True
            if sorted(cur["_chunks"]) == list(range(len(cur["_chunks"]))):
                close(key)
    for key in list(open_msgs):
        close(key)
    return out


def commands(log: TlogData, t0: float) -> dict:
    out: dict = {}
    cl = log.get("COMMAND_LONG")
    if cl is not None:
        out["command_long"] = len(cl)
    ack = log.get("COMMAND_ACK")
    if ack is not None:
        t = log.time_s("COMMAND_ACK")
        out["acks"] = [
            {"t_s": ti - t0, "command": _enum_name("MAV_CMD", c), "result": _enum_name("MAV_RESULT", r)}
            for ti, c, r in zip(t.tolist(), ack["command"].tolist(), ack["result"].tolist(), strict=True)
        ][:MAX_LIST]
    return out


# ----------------------------------------------------------------------------------------------------
# sections


def _series(log: TlogData, name: str):
    """(times sorted and unique, selection indices) of a message, or None."""
    m = log.get(name)
    if m is None:
        return None
    t = log.time_s(name)
    idx = dedup_times(t, allow_slice=True)
    return (t if isinstance(idx, slice) else t[idx]), idx


def _pos_actual(log: TlogData):
    for name in ("ODOMETRY", "LOCAL_POSITION_NED"):
        s = _series(log, name)
        if s is not None:
            t, idx = s
            m = log[name]
            p = np.stack([m["x"][idx], m["y"][idx], m["z"][idx]], axis=1).astype(np.float64)
            return name, t, p
    return None


def _pos_reference(log: TlogData):
    s = _series(log, "CONTROLLER_STATUS")
    if s is not None:
        t, idx = s
        return "CONTROLLER_STATUS.pos_ref", t, log["CONTROLLER_STATUS"]["pos_ref"][idx].astype(np.float64)
    s = _series(log, "POSITION_TARGET_LOCAL_NED")
    if s is not None:
        t, idx = s
        m = log["POSITION_TARGET_LOCAL_NED"]
        ok = (m["type_mask"][idx] & 0b111) == 0
        if np.any(ok):
            p = np.stack([m["x"][idx], m["y"][idx], m["z"][idx]], axis=1).astype(np.float64)
            return "POSITION_TARGET_LOCAL_NED", t[ok], p[ok]
    return None


def _align(t_ref, v_ref, t_act, v_act):
    """Reference held at the actual samples' times: (t, ref, act)."""
    if t_ref.size == t_act.size and np.array_equal(t_ref, t_act):
        return t_act, v_ref, v_act
    o = ph.same_times_at(t_ref, t_act)
    if o >= 0:  # what hold gives then, without the search and the copies
        return t_act, v_ref[o : o + t_act.size], v_act
    max_age = 3.0 * max(median_period(t_ref), 1e-6) + 1e-6
    r, ok = hold(t_ref, v_ref, t_act, max_age)
    return t_act[ok], r[ok], v_act[ok]


def tracking_section(log: TlogData, t0: float, t_end: float, cfg: AnalysisConfig, series: dict, phases=None):
    act = _pos_actual(log)
    ref = _pos_reference(log)
    if act is None:
        return None, "tracking error: no ODOMETRY or LOCAL_POSITION_NED (actual position) in the log"
    if ref is None:
        return None, "tracking error: no CONTROLLER_STATUS.pos_ref or POSITION_TARGET_LOCAL_NED (reference)"
    t, r, a = _align(ref[1], ref[2], act[1], act[2])
    if t.size == 0:
        return None, "tracking error: reference and actual position do not overlap in time"
    e = flip_vec3_array(r - a)
    sec = _vector_section(t, e, AXES, t0, t_end, cfg, "m", phases)
    sec.update({"reference": ref[0], "actual": act[0], "frame": "world NWU (x north, y west, z up)"})
    if series is not None:
        _put(series, "tracking", t=t - t0, ref_nwu=flip_vec3_array(r), act_nwu=flip_vec3_array(a), e_nwu=e)
    if series is not None:
        _put(series, "position", t=act[1] - t0, act_nwu=flip_vec3_array(act[2]))
    return sec, None


def _att_actual(log: TlogData):
    s = _series(log, "ODOMETRY")
    if s is not None:
        t, idx = s
        return "ODOMETRY.q", t, quat_to_euler(log["ODOMETRY"]["q"][idx])
    s = _series(log, "ATTITUDE")
    if s is not None:
        t, idx = s
        m = log["ATTITUDE"]
        return "ATTITUDE", t, np.stack([m["roll"][idx], m["pitch"][idx], m["yaw"][idx]], axis=1).astype(float)
    return None


def _att_reference(log: TlogData):
    s = _series(log, "CONTROLLER_STATUS")
    if s is not None:
        t, idx = s
        return "CONTROLLER_STATUS.att_ref", t, log["CONTROLLER_STATUS"]["att_ref"][idx].astype(np.float64)
    s = _series(log, "ATTITUDE_TARGET")
    if s is not None:
        t, idx = s
        m = log["ATTITUDE_TARGET"]
        ok = (m["type_mask"][idx] & 0x80) == 0
        if np.any(ok):
            return "ATTITUDE_TARGET.q", t[ok], quat_to_euler(m["q"][idx][ok])
    return None


def attitude_section(log: TlogData, t0: float, t_end: float, cfg: AnalysisConfig, series: dict, phases=None):
    act = _att_actual(log)
    ref = _att_reference(log)
    if act is None:
        return None, "attitude error: no ODOMETRY or ATTITUDE in the log"
    if ref is None:
        return None, "attitude error: no CONTROLLER_STATUS.att_ref or ATTITUDE_TARGET (reference)"
    t, r, a = _align(ref[1], ref[2], act[1], act[2])
    if t.size == 0:
        return None, "attitude error: reference and attitude do not overlap in time"
    e = flip_vec3_array(wrap_pi(r - a))
    sec = _vector_section(t, e, ANGLES, t0, t_end, cfg, "rad", phases)
    sec.update({"reference": ref[0], "actual": act[0], "frame": "paper Euler (phi, theta, psi), body FLU"})
    if series is not None:
        _put(series, "attitude", t=t - t0, ref=flip_vec3_array(r), act=flip_vec3_array(a), e=e)
    return sec, None


def observer_section(log: TlogData, t0: float, t_end: float, cfg: AnalysisConfig, series: dict, phases=None):
    """DOB estimate - truth, counted only in the air and in contact (on the ground the ground reaction and
    with the vehicle disarmed the idle controller make the lumped 'disturbance' no observer's business)."""
    cs = _series(log, "CONTROLLER_STATUS")
    dt = _series(log, "DISTURBANCE_TRUTH")
    if cs is None:
        return None, "observer estimates: no CONTROLLER_STATUS (private dialect) in the log"
    if dt is None:
        return None, "observer vs truth: no DISTURBANCE_TRUTH (simulator truth, sim.tlog only) in the log"
    out: dict = {"frame": "world NWU force, body FLU torque (paper frames)"}
    window, ss_from = _windows(cs[0], t0, t_end, cfg)
    for est_name, truth_name, label, unit in (
        ("dob_force", "lumped_force", "force", "n"),
        ("dob_torque", "lumped_torque", "torque", "nm"),
    ):
        est = flip_vec3_array(log["CONTROLLER_STATUS"][est_name][cs[1]].astype(np.float64))
        tru = flip_vec3_array(log["DISTURBANCE_TRUTH"][truth_name][dt[1]].astype(np.float64))
        t, tr, es = _align(dt[0], tru, cs[0], est)
        if t.size == 0:
            return None, "observer vs truth: CONTROLLER_STATUS and DISTURBANCE_TRUTH do not overlap in time"
        err = es - tr
        axes = {}
        names = AXES if label == "force" else ANGLES
        codes = phases.at(t) if phases is not None else None
        fly = np.isin(codes, ph.FLYING) if codes is not None else np.ones(t.shape, dtype=bool)
        ss = (t >= ss_from - _EPS) & fly
        for i, n in enumerate(names):
            st = axis_stats(t, err[:, i], window, ss_from, unit, fly)
            st["estimate_ss_mean_" + unit] = float(np.mean(es[ss, i])) if np.any(ss) else None
            st["truth_ss_mean_" + unit] = float(np.mean(tr[ss, i])) if np.any(ss) else None
            st["estimate_final_" + unit] = float(es[-1, i])
            axes[n] = st
        out[label] = {"error": "estimate - truth", "axes": axes}
        if codes is not None:
            out[label]["phases"] = phase_stats(err, codes, names, unit, ph.FLYING)
        _put(series, "observer_" + label, t=t - t0, est=es, truth=tr)
    out["window_s"] = [window[0] - t0, min(window[1], t_end) - t0]
    out["steady_state_s"] = [ss_from - t0, t_end - t0]
    out["phases_counted"] = [ph.NAMES[c] for c in ph.FLYING]
    return out, None


def contact_section(log: TlogData, t0: float, t_end: float, cfg: AnalysisConfig, series: dict, phases=None):
    meas = None
    for name, fkey in (("CONTACT_WRENCH", "normal_force"), ("CONTACT_STATUS", "force_measured")):
        s = _series(log, name)
        if s is not None:
            t, idx = s
            m = log[name]
            meas = (name, t, m[fkey][idx].astype(np.float64), m["in_contact"][idx] != 0)
            break
    if meas is None:
        return None, ["contact force: no CONTACT_WRENCH or CONTACT_STATUS in the log"]
    src, t, f, inc = meas
    unavailable = []
    target = None
    for name, key in (("CONTACT_STATUS", "force_target"), ("FORCE_TARGET", "force")):
        s = _series(log, name)
        if s is not None:
            tt, idx = s
            v = log[name][key][idx].astype(np.float64)
            held, ok = hold(tt, v, t, max_age_s=math.inf)
            target = (f"{name}.{key}", np.where(ok, held, np.nan))
            break
    if target is None and cfg.force_target_n is not None:
        target = ("--force-target", np.full(t.size, float(cfg.force_target_n)))
    period = median_period(t)
    out: dict = {"measured": f"{src}", "samples": int(t.size), "sample_period_s": period}
    out["time_in_contact_s"] = float(np.count_nonzero(inc) * period)
    in_w = (t >= t0 + cfg.window_s[0] - _EPS) & (t <= t0 + cfg.window_s[1] + _EPS)
    out["force_peak_n"] = float(np.max(f[in_w])) if np.any(in_w) else None  # in the metrics window
    out["force_peak_window_s"] = [cfg.window_s[0], min(t0 + cfg.window_s[1], t_end) - t0]
    out["force_peak_all_n"] = float(np.max(f)) if f.size else None  # whole log
    out["force_peak_in_contact_n"] = float(np.max(f[inc])) if np.any(inc) else None  # whole log, in contact
    if not np.any(inc):
        out["t_contact_s"] = None
        out["note"] = "no contact in the log"
        return out, unavailable
    first = int(np.argmax(inc))
    t_c = float(t[first])
    out["t_contact_s"] = t_c - t0
    # losses of contact: runs of not-in-contact after the first contact
    after = inc[first:]
    edges = np.diff(after.astype(np.int8))
    starts = np.nonzero(edges == -1)[0] + 1 + first
    ends = np.nonzero(edges == 1)[0] + 1 + first
    events = []
    for s_i in starts.tolist():
        e_candidates = ends[ends > s_i]
        e_i = int(e_candidates[0]) if e_candidates.size else None
        dur = (t[e_i] - t[s_i]) if e_i is not None else (t[-1] - t[s_i] + period)
        if dur >= cfg.contact_loss_min_s:
            events.append({"t_s": float(t[s_i]) - t0, "duration_s": float(dur), "regained": e_i is not None})
    out["loss_of_contact_events"] = len(events)
    out["losses"] = events[:MAX_LIST]
    if target is None:
        unavailable.append(
            "contact force error: no force target in the log (CONTACT_STATUS, FORCE_TARGET); "
            "give one with --force-target N"
        )
        _put(series, "contact", t=t - t0, force=f, target=None, in_contact=inc)
        return out, unavailable
    tgt_src, tgt = target
    out["target"] = tgt_src
    e = tgt - f
    a = t_c + cfg.force_settle_s
    b = t0 + cfg.window_s[1]
    w = (t >= a - _EPS) & (t <= b + _EPS) & np.isfinite(e)
    win = {"from_s": a - t0, "to_s": min(b, t_end) - t0, "samples": int(np.count_nonzero(w))}
    if np.any(w):
        ew = e[w]
        win.update(
            {
                "rms_n": float(np.sqrt(np.mean(ew * ew))),
                "max_abs_n": float(np.max(np.abs(ew))),
                "mean_force_n": float(np.mean(f[w])),
                "mean_target_n": float(np.mean(tgt[w])),
            }
        )
    out["after_transient"] = win
    w2 = (t >= a - _EPS) & np.isfinite(e)
    if np.any(w2):
        ew = e[w2]
        out["after_transient_all"] = {
            "from_s": a - t0,
            "rms_n": float(np.sqrt(np.mean(ew * ew))),
            "max_abs_n": float(np.max(np.abs(ew))),
        }
    _put(series, "contact", t=t - t0, force=f, target=tgt, in_contact=inc)
    return out, unavailable


def saturation_section(log: TlogData, t0: float, series: dict):
    s = _series(log, "CONTROLLER_STATUS")
    if s is not None:
        t, idx = s
        bits = log["CONTROLLER_STATUS"]["saturated"][idx]
        sat = np.stack([(bits >> i) & 1 for i in range(4)], axis=1).astype(bool)
        src = "CONTROLLER_STATUS.saturated"
    else:
        s = _series(log, "HIL_ACTUATOR_CONTROLS")
        if s is None:
            return None, "rotor saturation: no CONTROLLER_STATUS or HIL_ACTUATOR_CONTROLS in the log"
        t, idx = s
        c = log["HIL_ACTUATOR_CONTROLS"]["controls"][idx][:, :4]
        lo = 100.0 / ids.ROTOR_OMEGA_MAX_RAD_S
        sat = (c >= 1.0) | ((c > 0) & (c <= lo))
        src = "HIL_ACTUATOR_CONTROLS.controls[0:4] at 0..1 limits"
    period = median_period(t)
    anyr = np.any(sat, axis=1)
    edges = np.diff(np.concatenate([[0], anyr.astype(np.int8)]))
    out = {
        "source": src,
        "sample_period_s": period,
        "rotor_s": {f"rotor{i + 1}": float(np.count_nonzero(sat[:, i]) * period) for i in range(4)},
        "any_rotor_s": float(np.count_nonzero(anyr) * period),
        "fraction": float(np.count_nonzero(anyr) / max(anyr.size, 1)),
        "episodes": int(np.count_nonzero(edges == 1)),
    }
    _put(series, "saturation", t=t - t0, any=anyr)
    return out, None


def timing_section(log: TlogData, cfg: AnalysisConfig):
    for name in ("HIL_SENSOR", "ODOMETRY"):  # sim-link messages, one per physics step
        m = log.get(name)
        if m is not None and "time_usec" in m:
            break
    else:
        return None, "loop timing: no HIL_SENSOR or ODOMETRY (sim link, every step) in the log"
    raw = m["time_usec"].astype(np.int64)
    d_raw = np.diff(raw)
    u = raw if np.all(d_raw > 0) else np.unique(raw)
    d = d_raw if u is raw else np.diff(u)
    step = int(cfg.step_us) if cfg.step_us else (int(np.median(d)) if d.size else 0)
    out: dict = {
        "clock": f"{name}.time_usec",
        "records": int(raw.size),
        "steps": int(u.size),
        "step_us": step,
    }
    out["repeated_records"] = int(np.count_nonzero(d_raw == 0))
    out["backward_jumps"] = int(np.count_nonzero(d_raw < 0))
    if step > 0 and d.size:
        gap_mask = d > 1.5 * step
        gi = np.nonzero(gap_mask)[0]
        out["gaps"] = int(gi.size)
        out["missing_steps"] = int(np.sum(np.round(d[gi] / step) - 1)) if gi.size else 0
        out["max_gap_us"] = int(d.max())
        out["gap_list"] = [{"t_s": float(u[i]) * 1e-6, "gap_us": int(d[i])} for i in gi[:MAX_LIST].tolist()]
        out["irregular_steps"] = int(np.count_nonzero((d != step) & ~gap_mask))
    hac = log.get("HIL_ACTUATOR_CONTROLS")
    if hac is not None and name == "HIL_SENSOR":
        th = hac["time_usec"].astype(np.int64)
        if th.size == u.size and np.array_equal(th, u):
            answered = np.ones(u.size, dtype=bool)
        else:
            th = np.sort(th)
            pos = np.clip(np.searchsorted(th, u), 0, max(th.size - 1, 0))
            answered = th[pos] == u if th.size else np.zeros(u.size, dtype=bool)
        out["unanswered_steps"] = int(np.count_nonzero(~answered))
    # wall clock: how fast the run went, and the jitter of the logged step
    wall = m.t_log_us.astype(np.int64)
    span_sim = (u[-1] - u[0]) * 1e-6 if u.size > 1 else 0.0
    span_wall = (wall.max() - wall.min()) * 1e-6 if wall.size > 1 else 0.0
    out["sim_s"] = span_sim
    out["wall_s"] = span_wall
    out["real_time_factor"] = span_sim / span_wall if span_wall > 0 else None
    return out, None


# ----------------------------------------------------------------------------------------------------


def _own_bounds(log: TlogData) -> list[tuple[float, float]]:
    return [log.messages[n].own_time_bounds_s() for n in log.run_clock_messages()]


def run_start(log: TlogData) -> float:
    b = _own_bounds(log)
    return min(x[0] for x in b) if b else 0.0


def run_end(log: TlogData) -> float:
    b = _own_bounds(log)
    return max(x[1] for x in b) if b else log.log_time_span_s()


def put_phases(res: Analysis, phases: ph.Phases, t0: float, t_end: float) -> None:
    """The result's phase timeline (s from t0 to t_end, log time), and a note for each of arming and flight
    modes that the log cannot tell (whole-log and block-wise analysis alike)."""
    res.phases = ph.timeline(phases, t0, t_end, MAX_LIST)
    if phases.armed is None:
        res.unavailable.append(
            "arming: no HIL_ACTUATOR_CONTROLS.mode or vehicle HEARTBEAT with a mode; "
            "phases count the whole log as armed"
        )
    if res.summary["modes_source"] is None:
        res.unavailable.append(
            "flight modes: no vehicle HEARTBEAT reporting a mode in the log "
            "(sim.tlog holds only the flight stack's start-up heartbeat)"
        )


def analyze(
    log: TlogData,
    cfg: AnalysisConfig | None = None,
    keep_series: bool = True,
    ground_plane: tuple[float, str] | None = None,
) -> Analysis:
    """All metrics of a decoded log. ground_plane: (height, source) of the run's ground plane when known
    (ground.logs.phases.run_ground_plane); cfg.ground_z_m overrides it. keep_series: keep the time series the
    plots need (`Analysis.series`,
    at most MAX_SERIES_POINTS samples each); off for metrics only (less memory on long logs)."""
    cfg = cfg if cfg is not None else AnalysisConfig()
    stats = log.stats
    log, vinfo = select_vehicle(log, cfg.sysid, cfg.compid)
    t0 = run_start(log)
    t_end = run_end(log)
    gz, gfrom = (0.0, "default (z = 0)") if cfg.ground_z_m is None else (cfg.ground_z_m, "--ground-z")
    if cfg.ground_z_m is None and ground_plane is not None:
        gz, gfrom = ground_plane
    phases = ph.phases_of(log, _vehicle_ids(vinfo), cfg.ground_height_m, gz, gfrom)
    series: dict | None = {} if keep_series else None
    res = Analysis(
        path=log.path,
        config=_jsonable(asdict(cfg)),
        summary=summarize(log, t0, vinfo, phases),
        series=series if series is not None else {},
    )
    res.reader = stats.to_dict()
    res.reader.pop("counts", None)
    put_phases(res, phases, t0, t_end)
    for name, fn in (
        ("tracking", tracking_section),
        ("attitude", attitude_section),
        ("observer", observer_section),
    ):
        sec, why = fn(log, t0, t_end, cfg, series, phases)
        setattr(res, name, sec)
        if why:
            res.unavailable.append(why)
    sec, why = contact_section(log, t0, t_end, cfg, series, phases)
    res.contact = sec
    res.unavailable.extend(why)
    res.saturation, why = saturation_section(log, t0, series)
    if why:
        res.unavailable.append(why)
    res.timing, why = timing_section(log, cfg)
    if why:
        res.unavailable.append(why)
    js = _series(log, "JOINT_STATE")
    if js is not None and series is not None:
        _put(series, "joints", t=js[0] - t0, q=log["JOINT_STATE"]["position"][js[1]])
    hac = _series(log, "HIL_ACTUATOR_CONTROLS")
    if hac is not None:
        c = log["HIL_ACTUATOR_CONTROLS"]["controls"][hac[1]]
        if series is not None:
            _put(series, "rotors", t=hac[0] - t0, omega=c[:, :4] * ids.ROTOR_OMEGA_MAX_RAD_S)
    else:
        res.unavailable.append("rotor speeds: no HIL_ACTUATOR_CONTROLS (sim link) in the log")
    if js is None:
        res.unavailable.append("joint angles: no JOINT_STATE (private dialect, sim link) in the log")
    res.warnings = reader_warnings(stats, vinfo)
    return res


def reader_warnings(st, vinfo: dict) -> list[str]:
    """What the reader skipped and the systems left out, as warnings."""
    out = []
    if vinfo.get("other_records"):
        out.append(
            f"{vinfo['other_records']} records of other systems not analysed: "
            + ", ".join(f"{k} ({v['records']})" for k, v in vinfo["other_systems"].items())
        )
    if st.truncated_bytes:
        out.append(f"last record truncated: {st.truncated_bytes} bytes ignored")
    if st.garbage_bytes or st.bad_crc:
        out.append(
            f"{st.garbage_bytes} bytes of garbage skipped ({st.bad_crc} records with a bad CRC, {st.resyncs} resyncs)"
        )
    if st.unknown_records:
        out.append(
            f"{st.unknown_records} records of unknown message ids skipped: "
            + ", ".join(f"{k}x{v}" for k, v in sorted(st.unknown_ids.items()))
        )
    return out


def analyze_file(
    path: str | os.PathLike,
    cfg: AnalysisConfig | None = None,
    keep_series: bool = True,
    cache_dir: str | None = None,
    use_cache: bool = True,
) -> Analysis:
    """Read only what the analysis needs from a .tlog and analyse it: through the columnar cache
    (ground.logs.cache), block by block for a long log (ground.logs.blocks: bounded memory), unless use_cache
    is False (then the log is decoded into memory and analysed whole). `Analysis.cache` says what the cache
    did."""
    cfg = cfg if cfg is not None else AnalysisConfig()
    if use_cache:
        from ground.logs.blocks import analyze_path  # noqa: PLC0415 - blocks imports this module

        return analyze_path(path, cfg, keep_series, cache_dir)
    log = read_tlog(os.fspath(path), messages=list(NEEDED_COLUMNS),
                    columns={k: v for k, v in NEEDED_COLUMNS.items() if v})  # fmt: skip
    return analyze(log, cfg, keep_series=keep_series, ground_plane=ph.run_ground_plane(os.fspath(path)))
