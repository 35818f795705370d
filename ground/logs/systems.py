"""Which system of a log is analysed, and what else the log holds.

A gcs.tlog holds the vehicle's own frames (sent), the ground stations' (received), and whatever other
systems were heard on the shared GCS port; a sim.tlog holds the flight stack's frames (compid 1) and the
simulator's (the same system id, compid 51). Analysis takes one vehicle:

- by default the system id of the vehicle HEARTBEAT (a type other than GCS, an autopilot other than
  INVALID) whose system has the most records in the log: the vehicle that wrote the log, or whose log it is;
  `sysid` (and `compid`) choose another;
- its records are those with its system id (all components: the autopilot and, in sim.tlog, the simulator),
  plus COMMAND_LONG addressed to it (target_system = its id or 0: broadcast);
- modes and arming from its HEARTBEATs of its component.

Everything else is listed per system and component (`other_systems`: records, and the HEARTBEAT type and
autopilot when it sent one), never mixed into the metrics.
"""

from __future__ import annotations

import numpy as np

from ground.logs.reader import TlogData
from protocol.mav import dialect

__all__ = ["select_vehicle", "enum_name"]


def enum_name(enum: str, value: int) -> str:
    e = dialect.enums.get(enum, {})
    entry = e.get(int(value))
    return entry.name if entry is not None else str(int(value))


def _heartbeat_systems(log: TlogData) -> dict[tuple[int, int], tuple[int, int]]:
    """(sysid, compid) -> (type, autopilot) of the last HEARTBEAT of each source."""
    hb = log.get("HEARTBEAT")
    if hb is None:
        return {}
    out: dict[tuple[int, int], tuple[int, int]] = {}
    for sy, co, ty, ap in zip(hb.sysid.tolist(), hb.compid.tolist(), hb["type"].tolist(), hb["autopilot"].tolist(),
                              strict=True):
        out[(sy, co)] = (ty, ap)
    return out


def _is_vehicle(ty: int, ap: int) -> bool:
    return ty != dialect.MAV_TYPE_GCS and ap != dialect.MAV_AUTOPILOT_INVALID


def select_vehicle(log: TlogData, sysid: int | None = None, compid: int | None = None) -> tuple[TlogData, dict]:
    """(the log restricted to the vehicle's records, what was chosen and what else the log holds).

    Without a vehicle HEARTBEAT and without `sysid` the log is taken whole (another tool's log, a
    synthetic one): info["vehicle"] is None then."""
    hbs = _heartbeat_systems(log)
    per_source = log.stats.systems  # (sysid, compid) -> records, every good record of the file
    per_sys: dict[int, int] = {}
    for (sy, _co), n in per_source.items():
        per_sys[sy] = per_sys.get(sy, 0) + n
    vehicles = [k for k, (ty, ap) in hbs.items() if _is_vehicle(ty, ap)]
    how = "option"
    if sysid is None:
        if not vehicles:
            return log, {"vehicle": None, "selected_by": "no vehicle HEARTBEAT: the whole log", "other_systems": {}}
        sysid, compid = max(vehicles, key=lambda k: (per_sys.get(k[0], 0), -k[1]))
        how = "default: the vehicle HEARTBEAT whose system has the most records"
    elif compid is None:
        mine = sorted(k for k in vehicles if k[0] == sysid) or sorted(k for k in hbs if k[0] == sysid)
        compid = mine[0][1] if mine else 1
    messages = {}
    for name, m in log.messages.items():
        if not len(m):
            messages[name] = m
            continue
        if name == "COMMAND_LONG" and "target_system" in m:
            keep = (m["target_system"] == sysid) | (m["target_system"] == 0)
        else:
            keep = m.sysid == sysid
        messages[name] = m if bool(np.all(keep)) else m.select(keep)
    others = {}
    for (sy, co), n in sorted(per_source.items()):
        if sy == sysid:
            continue
        e: dict = {"records": int(n)}
        if (sy, co) in hbs:
            ty, ap = hbs[(sy, co)]
            e["type"] = enum_name("MAV_TYPE", ty)
            e["autopilot"] = enum_name("MAV_AUTOPILOT", ap)
        others[f"{sy}/{co}"] = e
    info = {
        "vehicle": f"{sysid}/{compid}",
        "selected_by": how,
        "records": int(per_sys.get(sysid, 0)),
        "other_systems": others,
        "other_records": int(sum(e["records"] for e in others.values())),
    }
    out = TlogData(path=log.path, stats=log.stats, messages=messages)
    return out, info
