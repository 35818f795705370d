"""Command protocol: COMMAND_LONG and COMMAND_INT with COMMAND_ACK (https://mavlink.io/en/services/command.html).

Parameters follow PX4's reading (design.md section 5): NAV_TAKEOFF param7 is the altitude AMSL (NaN:
MIS_TAKEOFF_ALT above home); DO_REPOSITION and DO_SET_HOME take latitude / longitude in degrees
(COMMAND_LONG) or degE7 (COMMAND_INT x, y) and an altitude that is AMSL or relative to home as the frame says
(COMMAND_LONG: AMSL). NaN means "unchanged / current" where PX4 allows it.

Answers: unknown command -> UNSUPPORTED; malformed parameters (NaN where not allowed, inf, out of range) ->
DENIED; wrong state -> DENIED or TEMPORARILY_REJECTED; a STATUSTEXT says why whenever a command is refused.
Commands for another system or component get no answer (they are not ours).
"""

from __future__ import annotations

import logging
import math

from flightstack import navigator as navmod
from flightstack.commander import ACCEPTED, DENIED, TEMP_REJECTED, UNSUPPORTED, FlightMode
from protocol import frames
from protocol.mav import dialect

from . import streams

log = logging.getLogger(__name__)
M = dialect
FORCE_MAGIC = 21196
SEV_WARNING = 4


class BadParamError(Exception):
    pass


def _finite(x: float, what: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if not math.isfinite(x):
        raise BadParamError(f"{what} is not finite")
    if x < lo or x > hi:
        raise BadParamError(f"{what} {x:g} outside [{lo:g}, {hi:g}]")
    return x


def _nan_or_finite(x: float, what: str) -> float:
    if math.isnan(x):
        return x
    if math.isinf(x):
        raise BadParamError(f"{what} is infinite")
    return x


class Cmd:
    """One command, COMMAND_LONG or COMMAND_INT, with params as floats and the position decoded."""

    def __init__(self, msg) -> None:
        self.msg = msg
        self.command = msg.command
        self.is_int = msg.get_type() == "COMMAND_INT"
        self.p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if self.is_int:
            self.frame = msg.frame
            self.x, self.y, self.z = msg.x, msg.y, msg.z
            self.p += [float(msg.x), float(msg.y), msg.z]
        else:
            self.frame = M.MAV_FRAME_GLOBAL
            self.p += [msg.param5, msg.param6, msg.param7]

    def latlon_deg(self) -> tuple[float, float]:
        """Latitude, longitude in degrees; NaN when not given (COMMAND_INT: INT32_MAX or 0,0 = not given)."""
        if self.is_int:
            if self.x == 0x7FFFFFFF or self.y == 0x7FFFFFFF or (self.x == 0 and self.y == 0):
                return math.nan, math.nan
            return self.x * 1e-7, self.y * 1e-7
        lat, lon = self.p[4], self.p[5]
        if math.isinf(lat) or math.isinf(lon):
            raise BadParamError("latitude/longitude infinite")
        if math.isnan(lat) or math.isnan(lon) or (lat == 0 and lon == 0):
            return math.nan, math.nan
        return lat, lon


class CommandService:
    def __init__(self, vehicle) -> None:
        self.v = vehicle
        self.table = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.rtl,
            M.MAV_CMD_NAV_LOITER_UNLIM: self.loiter,
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_DO_SET_HOME: self.set_home,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self.mission_set_current,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_capabilities,
            M.MAV_CMD_GET_HOME_POSITION: self.get_home,
            M.MAV_CMD_AM_SET_FORCE_TARGET: self.force_target,
            M.MAV_CMD_AM_CONTACT_TASK: self.contact_task,
            M.MAV_CMD_AM_TRAJECTORY: self.trajectory,
            M.MAV_CMD_AM_CONTACT_RETRACT: self.contact_retract,
            M.MAV_CMD_AM_SET_CONTACT_PLANE: self.contact_plane,
        }
        self.counts = {"accepted": 0, "refused": 0, "unsupported": 0}
        self._after_ack: list = []

    def handle(self, msg, link) -> None:
        handler = self.table.get(msg.command)
        self._after_ack = []
        if handler is None:
            result, reason = UNSUPPORTED, None
            self.counts["unsupported"] += 1
        else:
            try:
                result, reason = handler(Cmd(msg), link)
            except BadParamError as exc:
                result, reason = DENIED, f"Command {msg.command} denied: {exc}"
        if result == ACCEPTED:
            self.counts["accepted"] += 1
        elif result != UNSUPPORTED:
            self.counts["refused"] += 1
        ack = M.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self.v.send(ack, link)
        if reason:
            self.v.text(SEV_WARNING if result != ACCEPTED else 6, reason)
        for fn in self._after_ack:
            fn()
        self._after_ack = []

    # --- arming and modes ------------------------------------------------------------------------------
    def arm_disarm(self, c: Cmd, link):
        p1 = c.p[0]
        force = c.p[1] == FORCE_MAGIC
        if p1 == 1.0:
            return self.v.commander.request_arm(force)
        if p1 == 0.0:
            return self.v.commander.request_disarm(force)
        raise BadParamError(f"param1 must be 0 or 1, got {p1}")

    def takeoff(self, c: Cmd, link):
        alt = _nan_or_finite(c.p[6], "altitude")
        _nan_or_finite(c.p[3], "yaw")
        if c.is_int and c.frame in navmod.RELATIVE_FRAMES and not math.isnan(alt):
            alt = self.v.navigator.home_global()[2] + alt
        return self.v.commander.request_takeoff(alt)

    def land(self, c: Cmd, link):
        return self.v.commander.set_mode(FlightMode.LAND)

    def rtl(self, c: Cmd, link):
        return self.v.commander.set_mode(FlightMode.RTL)

    def loiter(self, c: Cmd, link):
        return self.v.commander.set_mode(FlightMode.HOLD)

    def set_mode(self, c: Cmd, link):
        base = _finite(c.p[0], "base mode", 0, 255)
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise BadParamError("only custom (PX4) modes are supported: set MAV_MODE_FLAG_CUSTOM_MODE_ENABLED")
        main = int(_finite(c.p[1], "custom main mode", 0, 255))
        sub = int(_finite(c.p[2], "custom sub mode", 0, 255)) if not math.isnan(c.p[2]) else 0
        mode = FlightMode.from_px4(main, sub)
        if mode is None:
            return DENIED, f"Mode {main}/{sub} not available (no RC: manual, altitude, acro, stabilized)"
        return self.v.commander.set_mode(mode)

    # --- positions -------------------------------------------------------------------------------------------
    def _alt_amsl(self, c: Cmd, alt: float) -> float:
        if math.isnan(alt):
            return alt
        if c.frame in navmod.RELATIVE_FRAMES:
            return self.v.navigator.home_global()[2] + alt
        if c.frame in navmod.GLOBAL_FRAMES:
            return alt
        raise BadParamError(f"frame {c.frame} not supported (global AMSL or relative altitude frames)")

    def reposition(self, c: Cmd, link):
        v = self.v
        s = v.commander.s
        if s is None:
            return TEMP_REJECTED, "Reposition rejected: no sensor data yet"
        speed = c.p[0]
        if math.isinf(speed):
            raise BadParamError("ground speed infinite")
        yaw_deg = _nan_or_finite(c.p[3], "yaw")
        lat, lon = c.latlon_deg()
        alt = self._alt_amsl(c, _nan_or_finite(c.p[6], "altitude"))
        if not math.isnan(lat) and not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise BadParamError("latitude/longitude out of range")
        cur_ned = frames.nwu_to_ned(s.pos_w_m)
        n, e = cur_ned[0], cur_ned[1]
        if not math.isnan(lat):
            n, e, _ = v.projection.to_ned(lat, lon, 0.0)
        d = cur_ned[2] if math.isnan(alt) else v.projection.alt0_m - alt
        goal_w = frames.ned_to_nwu((n, e, d))
        h = v.navigator.home_w()
        hor, ver = v.params.get("GF_MAX_HOR_DIST"), v.params.get("GF_MAX_VER_DIST")
        if (hor > 0 and math.hypot(goal_w[0] - h[0], goal_w[1] - h[1]) > hor) or (ver > 0 and goal_w[2] - h[2] > ver):
            return DENIED, "Reposition denied: target outside the geofence"
        if goal_w[2] < h[2] + 0.2 and v.commander.in_air():
            return DENIED, "Reposition denied: target below home altitude"
        if speed > 0:
            v.navigator.cruise_speed = min(speed, v.params.get("MPC_XY_VEL_MAX"))
        yaw_w = None if math.isnan(yaw_deg) else frames.wrap_pi(-math.radians(yaw_deg))
        return v.commander.request_reposition(goal_w, yaw_w)

    def set_home(self, c: Cmd, link):
        v = self.v
        s = v.commander.s
        if c.p[0] == 1.0:
            if s is None:
                return TEMP_REJECTED, "Set home rejected: no position yet"
            v.navigator.home_ned = frames.nwu_to_ned(s.pos_w_m)
        else:
            lat, lon = c.latlon_deg()
            if math.isnan(lat):
                raise BadParamError("latitude/longitude missing")
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise BadParamError("latitude/longitude out of range")
            alt = _finite(c.p[6], "altitude", -1000, 10000)
            if c.is_int and c.frame in navmod.RELATIVE_FRAMES:
                alt = v.navigator.home_global()[2] + alt
            ned = v.projection.to_ned(lat, lon, alt)
            if math.hypot(ned[0], ned[1]) > 10_000:
                return DENIED, "Set home denied: more than 10 km from the origin"
            v.navigator.home_ned = ned
        v.navigator.home_set = True
        self._after_ack.append(lambda: v.send_now(M.MAVLINK_MSG_ID_HOME_POSITION))
        return ACCEPTED, None

    def change_speed(self, c: Cmd, link):
        sp = _finite(c.p[1], "speed", -1, 100)
        if sp > 0:
            self.v.navigator.cruise_speed = min(sp, self.v.params.get("MPC_XY_VEL_MAX"))
        return ACCEPTED, None

    # --- missions -------------------------------------------------------------------------------------------
    def mission_start(self, c: Cmd, link):
        first = c.p[0]
        nav = self.v.navigator
        if not nav.mission:
            return DENIED, "Mission start denied: no mission"
        if math.isfinite(first) and first > 0:
            if int(first) >= len(nav.mission):
                raise BadParamError("first item beyond the mission")
            nav.mission_current = int(first)
        elif nav.mission_current >= len(nav.mission):
            nav.mission_current = 0
        if not self.v.commander.armed:
            return DENIED, "Mission start denied: disarmed"
        return self.v.commander.set_mode(FlightMode.MISSION)

    def mission_set_current(self, c: Cmd, link):
        seq = _finite(c.p[0], "sequence", 0, 65535)
        return self.v.missions.set_current(int(seq))

    # --- messages -------------------------------------------------------------------------------------------
    def set_message_interval(self, c: Cmd, link):
        mid = int(_finite(c.p[0], "message id", 0, 16_777_215))
        iv = _finite(c.p[1], "interval", -1, 100_000_000)
        if mid not in streams.BUILDERS or mid in streams.ONE_SHOT_ONLY:
            return DENIED, f"Message interval denied: message {mid} is not streamed"
        self.v.streams[id(link)].set_interval(mid, iv)
        return ACCEPTED, None

    def get_message_interval(self, c: Cmd, link):
        mid = int(_finite(c.p[0], "message id", 0, 16_777_215))
        iv = self.v.streams[id(link)].get_interval(mid)
        self._after_ack.append(lambda: self.v.send(M.MAVLink_message_interval_message(mid, iv), link))
        return ACCEPTED, None

    def request_message(self, c: Cmd, link):
        mid = int(_finite(c.p[0], "message id", 0, 16_777_215))
        if mid == M.MAVLINK_MSG_ID_PARAM_VALUE:
            return DENIED, "Use PARAM_REQUEST_READ for parameters"
        if mid in streams.MULTI_BUILDERS:
            index = int(_finite(c.p[1], "index", 0, 255))
            self._after_ack.append(lambda: self.v.send_now(mid, link, param2=index))
            return ACCEPTED, None
        if mid not in streams.BUILDERS:
            return UNSUPPORTED, None
        self._after_ack.append(lambda: self.v.send_now(mid, link))
        return ACCEPTED, None

    def request_capabilities(self, c: Cmd, link):
        self._after_ack.append(lambda: self.v.send_now(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, link))
        return ACCEPTED, None

    def get_home(self, c: Cmd, link):
        self._after_ack.append(lambda: self.v.send_now(M.MAVLINK_MSG_ID_HOME_POSITION, link))
        return ACCEPTED, None

    # --- private commands --------------------------------------------------------------------------------
    def force_target(self, c: Cmd, link):
        v = self.v
        f = _finite(c.p[0], "force", 0.0, min(v.params.get("ADM_F_MAX"), v.params.get("AM_FORCE_LIMIT")))
        v.navigator.force_target_n = f
        ct = v.navigator.contact_task()
        if ct is not None:
            ct.force_n = f
        return ACCEPTED, None

    def contact_task(self, c: Cmd, link):
        v = self.v
        p = c.p
        fmax = min(v.params.get("ADM_F_MAX"), v.params.get("AM_FORCE_LIMIT"))
        f = _finite(p[0], "force", 0.0, fmax)
        if f == 0.0:
            f = v.navigator.force_target_n
            if f <= 0.0:
                raise BadParamError("force 0 and no force target set")
        sn = _finite(0.0 if math.isnan(p[1]) else p[1], "slide north", -100, 100)
        se = _finite(0.0 if math.isnan(p[2]) else p[2], "slide east", -100, 100)
        speed = _finite(0.0 if math.isnan(p[3]) else p[3], "speed", 0.0, 2.0)
        retract = 1.0 if math.isnan(p[4]) else _finite(p[4], "retract", 0, 1)
        if retract not in (0.0, 1.0):
            raise BadParamError("retract must be 0 or 1")
        if v.navigator.contact_task() is not None and v.navigator.contact_state() not in (
            M.AM_CONTACT_STATE_DONE,
            M.AM_CONTACT_STATE_FAILED,
        ):
            return TEMP_REJECTED, "Contact task rejected: a contact task is running"
        s = v.commander.s
        if s is not None and v.navigator.contact_plane is not None and v.commander.armed:
            plan = navmod.plan_contact(v.navigator.contact_plane, v.navigator.yaw_target(s), f, (sn, -se, 0.0),
                                       v.params, v.navigator.home_w()[2])  # fmt: skip
            if isinstance(plan, str):  # refused before the approach, with the reason
                return DENIED, f"Contact task denied: {plan}"
        v.navigator.force_target_n = f

        def factory(nav, s):
            task = nav.make_contact_task(s, f, (sn, -se), speed, bool(retract))
            if isinstance(task, str):  # (checked above; the vehicle moved in between) hold instead
                nav.outbox.text(navmod.SEV_WARNING, f"Contact task refused: {task}")
                return navmod.Hold(s.pos_w_m, nav.yaw_target(s))
            return task

        return v.commander.start_behaviour(FlightMode.CONTACT, factory, "Contact task")

    def contact_plane(self, c: Cmd, link):
        """MAV_CMD_AM_SET_CONTACT_PLANE: the plane of the next contact tasks (normal and point, local NED),
        or param4 = 1 to clear it. Refused if the arm cannot push along the normal (at the force target)."""
        v = self.v
        p = c.p
        clear = _finite(0.0 if math.isnan(p[3]) else p[3], "clear", 0, 1)
        if clear not in (0.0, 1.0):
            raise BadParamError("clear must be 0 or 1")
        if clear == 1.0:
            v.navigator.contact_plane = None
            return ACCEPTED, None
        if v.navigator.contact_task() is not None and v.navigator.contact_state() not in (
            M.AM_CONTACT_STATE_DONE,
            M.AM_CONTACT_STATE_FAILED,
        ):
            return TEMP_REJECTED, "Contact plane rejected: a contact task is running"
        try:
            plane = navmod.ContactPlane.from_ned((p[0], p[1], p[2]), (p[4], p[5], p[6]))
        except ValueError as exc:
            raise BadParamError(str(exc)) from None
        s = v.commander.s
        yaw = v.navigator.yaw_target(s) if s is not None else 0.0
        plan = navmod.plan_contact(plane, yaw, v.navigator.force_target_n, (0.0, 0.0, 0.0), v.params,
                                   v.navigator.home_w()[2])  # fmt: skip
        if isinstance(plan, str):
            return DENIED, f"Contact plane denied: {plan}"
        v.navigator.contact_plane = plane
        return ACCEPTED, None

    def trajectory(self, c: Cmd, link):
        v = self.v
        p = c.p
        kind = _finite(p[0], "type", 0, 3)
        if kind != int(kind):
            raise BadParamError("type must be 0 (spiral), 1 (circle), 2 (line) or 3 (figure-eight)")
        kind = int(kind)
        size = _finite(p[1], "radius/length", 0.0, 500.0)
        rate = _finite(p[2], "rate", -10.0, 10.0)
        p4 = _finite(0.0 if math.isnan(p[3]) else p[3], "climb/heading", -10.0, 10.0)
        dur = _finite(0.0 if math.isnan(p[4]) else p[4], "duration", 0.0, 3600.0)
        if kind in (M.AM_TRAJECTORY_SPIRAL, M.AM_TRAJECTORY_CIRCLE):
            if size <= 0 or dur <= 0:
                raise BadParamError("spiral/circle need radius > 0 and duration > 0")
            if abs(size * rate) > v.params.get("MPC_XY_VEL_MAX"):
                raise BadParamError(f"speed {abs(size * rate):.1f} m/s above MPC_XY_VEL_MAX")
            if kind == M.AM_TRAJECTORY_SPIRAL and abs(p4) > v.params.get("MPC_Z_V_AUTO_UP"):
                raise BadParamError("climb rate above MPC_Z_V_AUTO_UP")
        elif kind == M.AM_TRAJECTORY_FIGURE_EIGHT:
            if size <= 0 or dur <= 0:
                raise BadParamError("figure-eight needs a half width > 0 and a duration > 0")
            if p4 < 0 or p4 > v.params.get("MPC_ACC_HOR"):
                raise BadParamError(f"figure-eight peak acceleration {p4:g} outside [0, MPC_ACC_HOR]")
            if p4 == 0.0 and rate == 0.0:
                raise BadParamError("figure-eight needs a rate or a peak acceleration")
            f8 = (
                navmod.tj.FigureEight((0.0, 0.0, 0.0), size, rate, dur)
                if p4 == 0.0
                else navmod.tj.FigureEight.for_peak_acc((0.0, 0.0, 0.0), size, p4, dur)
            )
            w = abs(f8.rate_rad_s)
            if size * w * math.sqrt(2.0) > v.params.get("MPC_XY_VEL_MAX"):  # peak speed a w sqrt(2) (at the centre)
                raise BadParamError(f"figure-eight speed {size * w * math.sqrt(2.0):.1f} m/s above MPC_XY_VEL_MAX")
            if 2.2 * size * w * w > 1.05 * v.params.get("MPC_ACC_HOR") and p4 == 0.0:
                raise BadParamError(f"figure-eight acceleration {2.2 * size * w * w:.1f} m/s^2 above MPC_ACC_HOR")
        else:
            if rate <= 0 or rate > v.params.get("MPC_XY_VEL_MAX"):
                raise BadParamError("line speed must be in (0, MPC_XY_VEL_MAX]")
            if size <= 0 and dur <= 0:
                raise BadParamError("line needs a length or a duration")
        s = v.commander.s
        if s is not None:
            traj = v.navigator.make_trajectory(s, kind, size, rate, p4, dur)
            end = traj.sample(1e9)[0]
            h = v.navigator.home_w()
            ver, hor = v.params.get("GF_MAX_VER_DIST"), v.params.get("GF_MAX_HOR_DIST")
            if (ver > 0 and end[2] - h[2] > ver) or (hor > 0 and math.hypot(end[0] - h[0], end[1] - h[1]) > hor):
                return DENIED, "Trajectory denied: it leaves the geofence"
            if end[2] < h[2] + 0.3:
                return DENIED, "Trajectory denied: it goes below home altitude"

        def factory(nav, s):
            t = nav.make_trajectory(s, kind, size, rate, p4, dur)
            return navmod.Move(t, s.t_us, nav.yaw_target(s), navmod.NavEvent.TRAJECTORY_DONE)

        return v.commander.start_behaviour(FlightMode.TRAJECTORY, factory, "Trajectory")

    def contact_retract(self, c: Cmd, link):
        return self.v.commander.request_retract()
