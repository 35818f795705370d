"""Vehicle status: PX4 mode names, and one snapshot of the telemetry as a dict and as text.

The snapshot's keys name frame and unit (design.md section 3): `pos_ned_m` is local NED in metres,
`attitude_deg` is roll, pitch, yaw of body FRD in the NED frame, `dob_force_ned_n` the disturbance observer's
force estimate in local NED, and so on. Values the vehicle has not sent are None.
"""

from __future__ import annotations

import math

from protocol import ids
from protocol.mav import dialect

MODES = ids.PX4_MODES  # PX4 mode names -> (main mode, sub mode), protocol.ids
ALIASES = {
    "POSITION": "POSCTL",
    "POS": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "ALT": "ALTCTL",
    "STAB": "STABILIZED",
    "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER",
    "MISSION": "AUTO.MISSION",
    "RTL": "AUTO.RTL",
    "RETURN": "AUTO.RTL",
    "LAND": "AUTO.LAND",
    "TAKEOFF": "AUTO.TAKEOFF",
    "AUTO.CONTACT": "CONTACT",
    "READY": "AUTO.READY", "TRAJECTORY": "AUTO.TRAJECTORY",
}

LANDED_STATES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
CONTACT_STATES = {0: "IDLE", 1: "APPROACH", 2: "ENGAGE", 3: "SLIDE", 4: "RETRACT", 5: "DONE", 6: "FAILED"}
SYSTEM_STATES = {
    0: "UNINIT",
    1: "BOOT",
    2: "CALIBRATING",
    3: "STANDBY",
    4: "ACTIVE",
    5: "CRITICAL",
    6: "EMERGENCY",
    7: "POWEROFF",
    8: "FLIGHT_TERMINATION",
}

# the messages a full snapshot wants; status waits for these (or its time budget) before printing
SNAPSHOT_MESSAGES = (
    "HEARTBEAT",
    "EXTENDED_SYS_STATE",
    "LOCAL_POSITION_NED",
    "ATTITUDE",
    "SYS_STATUS",
    "CONTACT_STATUS",
    "CONTROLLER_STATUS",
)


def mode_lookup(name: str) -> tuple[str, int, int] | None:
    """(canonical name, main, sub) for a PX4 mode name or alias, case-insensitive; None if unknown."""
    key = name.strip().upper()
    key = ALIASES.get(key, key)
    if key in MODES:
        main, sub = MODES[key]
        return key, main, sub
    return None


mode_name = ids.px4_mode_name  # the one PX4 mode decoder (protocol.ids)


def heartbeat_mode(hb) -> str | None:
    if hb is None:
        return None
    if not hb.base_mode & dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"base_mode={hb.base_mode}"
    return mode_name(hb.custom_mode)


def _f(v, nd: int = 3):
    if v is None:
        return None
    v = float(v)
    return round(v, nd) if math.isfinite(v) else None


def snapshot(latest: dict, sysid: int | None, statustexts: list[str] | None = None) -> dict:
    """One status snapshot from the latest message of each type (a dict of name -> pymavlink message)."""
    hb = latest.get("HEARTBEAT")
    ess = latest.get("EXTENDED_SYS_STATE")
    lp = latest.get("LOCAL_POSITION_NED")
    att = latest.get("ATTITUDE")
    ss = latest.get("SYS_STATUS")
    bat = latest.get("BATTERY_STATUS")
    cs = latest.get("CONTACT_STATUS")
    ctl = latest.get("CONTROLLER_STATUS")
    gp = latest.get("GLOBAL_POSITION_INT")
    out: dict = {"sysid": sysid}
    out["mode"] = heartbeat_mode(hb)
    out["armed"] = None if hb is None else bool(hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED)
    out["system_status"] = None if hb is None else SYSTEM_STATES.get(hb.system_status, str(hb.system_status))
    out["landed_state"] = None if ess is None else LANDED_STATES.get(ess.landed_state, str(ess.landed_state))
    out["time_boot_s"] = None
    for m in (lp, att):
        if m is not None:
            out["time_boot_s"] = _f(m.time_boot_ms / 1000.0)
            break
    out["pos_ned_m"] = None if lp is None else [_f(lp.x), _f(lp.y), _f(lp.z)]
    out["vel_ned_m_s"] = None if lp is None else [_f(lp.vx), _f(lp.vy), _f(lp.vz)]
    out["alt_rel_home_m"] = None if gp is None else _f(gp.relative_alt / 1000.0)
    out["attitude_deg"] = (
        None
        if att is None
        else {
            "roll": _f(math.degrees(att.roll), 2),
            "pitch": _f(math.degrees(att.pitch), 2),
            "yaw": _f(math.degrees(att.yaw), 2),
        }
    )
    battery: dict | None = None
    if bat is not None:
        cells = [v for v in bat.voltages if v != 65535]
        battery = {
            "voltage_v": _f(sum(cells) / 1000.0) if cells else None,
            "remaining_pct": None if bat.battery_remaining < 0 else bat.battery_remaining,
        }
    elif ss is not None:
        battery = {
            "voltage_v": None if ss.voltage_battery == 65535 else _f(ss.voltage_battery / 1000.0),
            "remaining_pct": None if ss.battery_remaining < 0 else ss.battery_remaining,
        }
    out["battery"] = battery
    out["contact"] = (
        None
        if cs is None
        else {
            "state": CONTACT_STATES.get(cs.state, str(cs.state)),
            "in_contact": bool(cs.in_contact),
            "force_target_n": _f(cs.force_target),
            "force_measured_n": _f(cs.force_measured),
            "force_error_n": _f(cs.force_measured - cs.force_target),
            "admittance_offset_m": _f(cs.admittance_offset, 4),
            "joint_target_rad": [_f(v, 4) for v in cs.joint_target],
        }
    )
    out["observer"] = (
        None
        if ctl is None
        else {
            "dob_force_ned_n": [_f(v) for v in ctl.dob_force],
            "dob_torque_frd_nm": [_f(v, 4) for v in ctl.dob_torque],
            "dob_enabled_bits": ctl.dob_enabled,
            "rotor_saturated_bits": ctl.saturated,
        }
    )
    out["failsafes"] = failsafes(hb, ss, statustexts or [])
    return out


def failsafes(hb, ss, statustexts: list[str]) -> list[str]:
    """Active failsafes as the vehicle reports them: system state, unhealthy sensors, failsafe texts."""
    active: list[str] = []
    if hb is not None and hb.system_status in (
        dialect.MAV_STATE_CRITICAL,
        dialect.MAV_STATE_EMERGENCY,
        dialect.MAV_STATE_FLIGHT_TERMINATION,
    ):
        active.append(f"system {SYSTEM_STATES.get(hb.system_status)}")
    if ss is not None:
        bad = ss.onboard_control_sensors_enabled & ~ss.onboard_control_sensors_health
        bad &= ss.onboard_control_sensors_present
        for bit, entry in dialect.enums["MAV_SYS_STATUS_SENSOR"].items():
            if bit and bit & bad and bit & (bit - 1) == 0:
                active.append("unhealthy " + entry.name.removeprefix("MAV_SYS_STATUS_"))
    for t in statustexts:
        if "failsafe" in t.lower() and t not in active:
            active.append(t)
    return active


def format_text(s: dict) -> str:
    """A human-readable multi-line rendering of a snapshot."""

    def vec(v, unit=""):
        return (
            "-" if v is None else "(" + ", ".join("-" if x is None else f"{x:+.3f}" for x in v) + f"){unit}"
        )

    lines = [
        f"vehicle {s.get('sysid')}  mode {s.get('mode')}  {'ARMED' if s.get('armed') else 'disarmed'}  "
        f"landed {s.get('landed_state')}  state {s.get('system_status')}  t {s.get('time_boot_s')} s",
        f"position NED   {vec(s.get('pos_ned_m'), ' m')}   velocity {vec(s.get('vel_ned_m_s'), ' m/s')}",
    ]
    a = s.get("attitude_deg")
    lines.append(
        "attitude       "
        + ("-" if a is None else f"roll {a['roll']:+.2f}  pitch {a['pitch']:+.2f}  yaw {a['yaw']:+.2f} deg")
    )
    b = s.get("battery")
    lines.append("battery        " + ("-" if b is None else f"{b['voltage_v']} V  {b['remaining_pct']} %"))
    c = s.get("contact")
    if c is None:
        lines.append("contact        -")
    else:
        lines.append(
            f"contact        {c['state']}  {'IN CONTACT' if c['in_contact'] else 'free'}  "
            f"force {c['force_measured_n']:.3f} N  target {c['force_target_n']:.3f} N  "
            f"error {c['force_error_n']:+.3f} N"
        )
    o = s.get("observer")
    lines.append(
        "observer (DOB) "
        + (
            "-"
            if o is None
            else f"force NED {vec(o['dob_force_ned_n'], ' N')}  "
            f"torque FRD {vec(o['dob_torque_frd_nm'], ' Nm')}"
        )
    )
    fs = s.get("failsafes") or []
    lines.append("failsafes      " + (", ".join(fs) if fs else "none"))
    return "\n".join(lines)
