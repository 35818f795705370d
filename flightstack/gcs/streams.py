"""Telemetry streams of the GCS link (design.md section 5), scheduled in simulated time, per link.

Each stream is a message id with an interval in microseconds of simulated time; MAV_CMD_SET_MESSAGE_INTERVAL
changes it per link (-1 off, 0 back to the default), MAV_CMD_REQUEST_MESSAGE sends one now. Builders read the
vehicle (`VehicleApp`) and return a pymavlink message (or None when there is nothing to say). A message
built in a tick is reused for every link that wants it in that tick.

Values come from the last sensor frame, which is already in MAVLink's frames (NED / FRD), so no conversion
is needed here except for the navigator's setpoint (NWU -> NED through protocol.frames).
"""

from __future__ import annotations

import math

from flightstack import commander as cmdr
from protocol import frames
from protocol.mav import dialect, standard_modes

M = dialect
MSG_ID_AVAILABLE_MODES = standard_modes.MAVLINK_MSG_ID_AVAILABLE_MODES  # 435 (development.xml)
MSG_ID_CURRENT_MODE = standard_modes.MAVLINK_MSG_ID_CURRENT_MODE  # 436

# default intervals (us of simulated time); PX4's "normal" profile where it has one
DEFAULT_INTERVAL_US: dict[int, int] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1_000_000,
    M.MAVLINK_MSG_ID_ATTITUDE: 100_000,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 100_000,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 100_000,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 100_000,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 1_000_000,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2_000_000,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 5_000_000,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 2_000_000,
    M.MAVLINK_MSG_ID_VFR_HUD: 250_000,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 200_000,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1_000_000,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1_000_000,
    M.MAVLINK_MSG_ID_CONTACT_STATUS: 100_000,
    M.MAVLINK_MSG_ID_CONTROLLER_STATUS: 100_000,
    MSG_ID_CURRENT_MODE: 2_000_000,  # the standard modes protocol's nominal 0.5 Hz (and on every change)
}

# messages that REQUEST_MESSAGE can produce besides the streams
ONE_SHOT_ONLY = (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)

SENSOR_BITS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)
CONTROL_BITS = (
    M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)

GEOFENCE_REASONS = {cmdr.FailsafeReason.GEOFENCE_HORIZONTAL, cmdr.FailsafeReason.GEOFENCE_VERTICAL}
BAT_CAPACITY_S = 1200.0  # simulated endurance at full drain, for BATTERY_STATUS only
BAT_FULL_V, BAT_EMPTY_V, BAT_CELLS = 4.2, 3.5, 4


def _i32(x: float) -> int:
    return int(max(-2147483648, min(2147483647, round(x))))


def _f(x: float) -> float:
    return x if math.isfinite(x) else 0.0


class StreamSet:
    """Per-link stream intervals and due times (simulated us)."""

    def __init__(self) -> None:
        self.interval_us: dict[int, int] = dict(DEFAULT_INTERVAL_US)
        self.next_us: dict[int, int] = {}
        self._next_any_us = 0  # nothing is due before this time

    def set_interval(self, msg_id: int, interval_us: float) -> None:
        if interval_us == 0:
            if msg_id in DEFAULT_INTERVAL_US:
                self.interval_us[msg_id] = DEFAULT_INTERVAL_US[msg_id]
            else:
                self.interval_us.pop(msg_id, None)
        elif interval_us < 0:
            self.interval_us[msg_id] = -1
        else:
            self.interval_us[msg_id] = max(1000, int(interval_us))
        self.next_us.pop(msg_id, None)
        self._next_any_us = 0

    def get_interval(self, msg_id: int) -> int:
        return self.interval_us.get(msg_id, -1 if msg_id in BUILDERS else 0)

    def due(self, now_us: int) -> list[int]:
        if now_us < self._next_any_us:
            return []
        out = []
        nxt = self.next_us
        first = now_us + 10_000_000
        for mid, iv in self.interval_us.items():
            if iv <= 0:
                continue
            t = nxt.get(mid)
            if t is None or now_us >= t:
                out.append(mid)
                # keep a fixed cadence; after a long gap, restart from now
                t = (t + iv) if (t is not None and now_us - t < iv) else now_us + iv
                nxt[mid] = t
            if t < first:
                first = t
        self._next_any_us = first
        return out


# --- builders -------------------------------------------------------------------------------------------
def heartbeat(v):
    """HEARTBEAT with the MAV_TYPE parameter's vehicle type (2, quadrotor, by default), PX4's autopilot id and
    custom-mode encoding."""
    c = v.commander
    return M.MAVLink_heartbeat_message(
        int(v.params.get("MAV_TYPE")), M.MAV_AUTOPILOT_PX4, c.base_mode(), c.mode.custom_mode, c.system_status, 3
    )


# The modes of the standard modes protocol, in AVAILABLE_MODES order (mode_index = position + 1): the flight
# mode, its MAV_STANDARD_MODE (0: none, then the name tells it), its name (sent for non-standard modes only, as
# the protocol asks) and whether a user may select it (the scenarios' Trajectory is entered by command only).
MODE_TABLE = (
    (cmdr.FlightMode.POSCTL, M.MAV_STANDARD_MODE_POSITION_HOLD, "Position", True),
    (cmdr.FlightMode.HOLD, M.MAV_STANDARD_MODE_NON_STANDARD, "Hold", True),
    (cmdr.FlightMode.TAKEOFF, M.MAV_STANDARD_MODE_TAKEOFF, "Takeoff", True),
    (cmdr.FlightMode.LAND, M.MAV_STANDARD_MODE_LAND, "Land", True),
    (cmdr.FlightMode.MISSION, M.MAV_STANDARD_MODE_MISSION, "Mission", True),
    (cmdr.FlightMode.RTL, M.MAV_STANDARD_MODE_SAFE_RECOVERY, "Return", True),
    (cmdr.FlightMode.OFFBOARD, M.MAV_STANDARD_MODE_NON_STANDARD, "Offboard", True),
    (cmdr.FlightMode.CONTACT, M.MAV_STANDARD_MODE_NON_STANDARD, "Contact", False),
    (cmdr.FlightMode.TRAJECTORY, M.MAV_STANDARD_MODE_NON_STANDARD, "Trajectory", False),
)
_NOT_USER_SELECTABLE = standard_modes.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE


def available_modes(v, index: int = 0) -> list:
    """AVAILABLE_MODES for mode `index` (1-based), or for every mode when index is 0 (MAV_CMD_REQUEST_MESSAGE
    param2); [] for an index out of range. Contact and Trajectory start by their commands (with their
    parameters), so they are listed as not user-selectable."""
    n = len(MODE_TABLE)
    picks = range(1, n + 1) if index == 0 else ([index] if 1 <= index <= n else [])
    out = []
    for k in picks:
        mode, std, name, selectable = MODE_TABLE[k - 1]
        out.append(standard_modes.MAVLink_available_modes_message(
            n, k, std, mode.custom_mode, 0 if selectable else _NOT_USER_SELECTABLE,
            b"" if std != M.MAV_STANDARD_MODE_NON_STANDARD else name.encode("ascii"),
        ))
    return out


def current_mode(v):
    mode = v.commander.mode
    std = next((s for m, s, _n, _u in MODE_TABLE if m is mode), 0)
    return standard_modes.MAVLink_current_mode_message(std, mode.custom_mode, mode.custom_mode)


def sys_status(v):
    c = v.commander
    present = SENSOR_BITS
    enabled = SENSOR_BITS if c.armed else SENSOR_BITS & ~CONTROL_BITS
    health = SENSOR_BITS
    if v.frame is None:
        health &= ~(
            M.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_AHRS
            | M.MAV_SYS_STATUS_SENSOR_GPS
        )
    if c.prearm_failures():
        health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
    # geofence: present; enabled when a limit is set; healthy unless violated (MAVProxy's fence module reads it)
    gf = M.MAV_SYS_STATUS_GEOFENCE
    present |= gf
    if v.params.get("GF_MAX_HOR_DIST") > 0 or v.params.get("GF_MAX_VER_DIST") > 0:
        enabled |= gf
    if not (c.failsafes & GEOFENCE_REASONS):
        health |= gf
    volt, pct = v.battery()
    return M.MAVLink_sys_status_message(
        present & 0xFFFFFFFF,
        enabled & 0xFFFFFFFF,
        health & 0xFFFFFFFF,
        int(min(1000, v.load_permille())),
        int(volt * 1000),
        -1,
        int(pct),
        0,
        v.endpoint_drop_count(),
        0,
        0,
        0,
        0,
    )


def extended_sys_state(v):
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, int(v.commander.landed))


def attitude(v):
    f = v.frame
    if f is None:
        return None
    r, p, y = frames.quat_to_euler(f.quat_ned_frd)
    w = f.omega_frd_rad_s
    return M.MAVLink_attitude_message(v.time_boot_ms(), r, p, y, w[0], w[1], w[2])


def attitude_quaternion(v):
    f = v.frame
    if f is None:
        return None
    q, w = f.quat_ned_frd, f.omega_frd_rad_s
    return M.MAVLink_attitude_quaternion_message(
        v.time_boot_ms(), q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0]
    )


def local_position_ned(v):
    f = v.frame
    if f is None:
        return None
    p, u = f.pos_ned_m, f.vel_ned_m_s
    return M.MAVLink_local_position_ned_message(v.time_boot_ms(), p[0], p[1], p[2], u[0], u[1], u[2])


def global_position_int(v):
    f = v.frame
    if f is None:
        return None
    lat, lon, alt = v.navigator.projection.to_global(f.pos_ned_m)
    home_alt = v.navigator.home_global()[2]
    u = f.vel_ned_m_s
    _, _, yaw = frames.quat_to_euler(f.quat_ned_frd)
    hdg = int(math.degrees(yaw) % 360.0 * 100) % 36000
    return M.MAVLink_global_position_int_message(
        v.time_boot_ms(),
        _i32(lat * 1e7),
        _i32(lon * 1e7),
        _i32(alt * 1000),
        _i32((alt - home_alt) * 1000),
        int(max(-32768, min(32767, u[0] * 100))),
        int(max(-32768, min(32767, u[1] * 100))),
        int(max(-32768, min(32767, u[2] * 100))),
        hdg,
    )


def gps_raw_int(v):
    f = v.frame
    if f is None:
        return None
    lat, lon, alt = v.navigator.projection.to_global(f.pos_ned_m)
    u = f.vel_ned_m_s
    gs = math.hypot(u[0], u[1])
    cog = int(math.degrees(math.atan2(u[1], u[0])) % 360.0 * 100) % 36000 if gs > 0.1 else 65535
    return M.MAVLink_gps_raw_int_message(
        v.now_us,
        M.GPS_FIX_TYPE_3D_FIX,
        _i32(lat * 1e7),
        _i32(lon * 1e7),
        _i32(alt * 1000),
        80,
        120,
        int(min(65534, gs * 100)),
        cog,
        12,
    )


def home_position(v):
    nav = v.navigator
    lat, lon, alt = nav.home_global()
    h = nav.home_ned
    return M.MAVLink_home_position_message(
        _i32(lat * 1e7),
        _i32(lon * 1e7),
        _i32(alt * 1000),
        h[0],
        h[1],
        h[2],
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        v.now_us,
    )


def gps_global_origin(v):
    pr = v.navigator.projection
    return M.MAVLink_gps_global_origin_message(
        _i32(pr.lat0_deg * 1e7), _i32(pr.lon0_deg * 1e7), _i32(pr.alt0_m * 1000), v.now_us
    )


def battery_status(v):
    volt, pct = v.battery()
    cells = [int(volt / BAT_CELLS * 1000)] * BAT_CELLS + [65535] * (10 - BAT_CELLS)
    return M.MAVLink_battery_status_message(
        0,
        M.MAV_BATTERY_FUNCTION_ALL,
        M.MAV_BATTERY_TYPE_LIPO,
        2500,
        cells,
        -1,
        -1,
        -1,
        int(pct),
    )


def vfr_hud(v):
    f = v.frame
    if f is None:
        return None
    u = f.vel_ned_m_s
    gs = math.hypot(u[0], u[1])
    _, _, yaw = frames.quat_to_euler(f.quat_ned_frd)
    alt = v.navigator.projection.to_global(f.pos_ned_m)[2]
    return M.MAVLink_vfr_hud_message(gs, gs, int(math.degrees(yaw) % 360), int(v.throttle_pct()), alt, -u[2])


def position_target_local_ned(v):
    sp = v.navigator.last_setpoint
    if sp is None:
        return None
    p = frames.nwu_to_ned(sp.pos_w_m)
    u = frames.nwu_to_ned(sp.vel_w_m_s)
    a = frames.nwu_to_ned(sp.acc_w_m_s2)
    return M.MAVLink_position_target_local_ned_message(
        v.time_boot_ms(),
        M.MAV_FRAME_LOCAL_NED,
        0,
        p[0],
        p[1],
        p[2],
        u[0],
        u[1],
        u[2],
        a[0],
        a[1],
        a[2],
        frames.wrap_pi(-sp.yaw_rad),
        -sp.yaw_rate_rad_s,
    )


def system_time(v):
    return M.MAVLink_system_time_message(v.unix_time_us(), v.time_boot_ms())


def mission_current(v):
    return v.missions.mission_current_msg()


def contact_status(v):
    out = v.scheduler.last_output
    sp = v.navigator.last_setpoint
    f = v.frame
    fm = float(f.normal_force_n) if f is not None else 0.0
    return M.MAVLink_contact_status_message(
        v.now_us,
        _f(sp.force_target_n if sp is not None else 0.0),
        _f(fm),
        _f(out.admittance_offset_m) if out is not None else 0.0,
        [_f(x) for x in out.joint_target_rad] if out is not None else [0.0, 0.0],
        int(v.navigator.contact_state()),
        1 if (f is not None and (f.in_contact or fm > 0.0)) else 0,
    )


def controller_status(v):
    return M.MAVLink_controller_status_message(*v.controller_status_fields())


def autopilot_version(v):
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    )
    # not MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET: SET_ATTITUDE_TARGET keeps the offboard signal alive but
    # maps to a position hold (the NTSM cascade takes no attitude reference); not FTP, fence, rally, terrain.
    flight_sw = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reported as PX4 v1.15.0 (release), as SITL does
    return M.MAVLink_autopilot_version_message(
        caps,
        flight_sw,
        0,
        0,
        0,
        [0] * 8,
        [0] * 8,
        [0] * 8,
        0x26AC,
        0x0010,
        v.sysid * 1000 + 1,
        [0] * 18,
    )


BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    M.MAVLINK_MSG_ID_CONTACT_STATUS: contact_status,
    M.MAVLINK_MSG_ID_CONTROLLER_STATUS: controller_status,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    MSG_ID_CURRENT_MODE: current_mode,
}
# messages that REQUEST_MESSAGE produces several of, from its param2: builder(vehicle, param2) -> [messages]
MULTI_BUILDERS = {MSG_ID_AVAILABLE_MODES: available_modes}


# --- the arm and contact for ground stations (issue 20) ----------------------------------------------------
# JOINT_STATE (encoders), CONTACT_WRENCH (tip force/torque sensor), FORCE_TARGET and CONTACT_STATUS at 25 Hz of
# simulated time by default (the services run at 100 Hz, so intervals are multiples of 10 ms); a ground station
# changes them per link with MAV_CMD_SET_MESSAGE_INTERVAL like any other stream.
ARM_CONTACT_INTERVAL_US = 40_000


def joint_state(v):
    f = v.frame
    if f is None:
        return None
    return M.MAVLink_joint_state_message(
        v.now_us, [_f(x) for x in f.q_rad], [_f(x) for x in f.qd_rad_s], [_f(x) for x in f.joint_torque_nm]
    )


def contact_wrench(v):
    f = v.frame
    if f is None:
        return None
    return M.MAVLink_contact_wrench_message(
        v.now_us, [_f(x) for x in f.force_ee_ned_n], _f(float(f.normal_force_n)), int(bool(f.in_contact))
    )


def force_target(v):
    sp = v.navigator.last_setpoint
    # broadcast (target 0/0): the vehicle reports the target it flies to, it does not command anyone
    return M.MAVLink_force_target_message(v.now_us, 0, 0, _f(sp.force_target_n if sp is not None else 0.0))


DEFAULT_INTERVAL_US.update(
    {
        M.MAVLINK_MSG_ID_JOINT_STATE: ARM_CONTACT_INTERVAL_US,
        M.MAVLINK_MSG_ID_CONTACT_WRENCH: ARM_CONTACT_INTERVAL_US,
        M.MAVLINK_MSG_ID_FORCE_TARGET: ARM_CONTACT_INTERVAL_US,
        M.MAVLINK_MSG_ID_CONTACT_STATUS: ARM_CONTACT_INTERVAL_US,
    }
)
BUILDERS.update(
    {
        M.MAVLINK_MSG_ID_JOINT_STATE: joint_state,
        M.MAVLINK_MSG_ID_CONTACT_WRENCH: contact_wrench,
        M.MAVLINK_MSG_ID_FORCE_TARGET: force_target,
    }
)
