"""What each ground command does on the wire, and how it knows the vehicle has done it.

Every operation takes a `Context` (the connected `Vehicle`, the reply timeout, the completion timeout and a
progress sink) and returns a `Result`, or raises `CommandError`; both carry an `Outcome` that the CLI maps to
its exit code. No operation trusts an ACK alone: each one then watches the telemetry until the vehicle has
done what was asked (armed, at the altitude, at the position, in the mode, the force target adopted, the
contact task finished, the last mission item reached, the parameter read back) or has visibly failed.

Frames and units: positions are local NED metres, altitudes metres above home unless named AMSL, forces
newtons along the surface normal, durations seconds of the vehicle's (simulated) clock, timeouts
wall-clock seconds.
"""

from __future__ import annotations

import dataclasses
import enum
import fnmatch
import math
import re
import struct
import time
from collections.abc import Callable

from ground import status
from ground.link import CommandResult, Vehicle, command_name
from protocol import ids, missionfiles
from protocol.exitcodes import ExitCode, did_you_mean, nearest_names
from protocol.geodetic import LocalProjection
from protocol.mav import dialect
from protocol.paramfile import ParamFileError, parse_param_file  # noqa: F401 - the CLI's param load

FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight
CRASH_TILT_RAD = math.radians(75.0)  # an armed vehicle tilted beyond this is treated as crashed


class Outcome(enum.Enum):
    """Why a command ended; the value is the CLI's exit code (protocol.exitcodes, one scheme for every
    command)."""

    OK = ExitCode.OK.value
    FAILED = ExitCode.FAILED.value  # the vehicle accepted but did not do it (task failed, left the mode, ...)
    BAD_ARGS = ExitCode.BAD_ARGS.value  # argparse usage errors, unknown command, mode or parameter name
    NO_CONNECTION = ExitCode.NO_CONNECTION.value  # no heartbeat within --timeout, or the vehicle went silent
    DENIED = ExitCode.DENIED.value  # COMMAND_ACK / MISSION_ACK not accepted, parameter value refused
    TIMEOUT = ExitCode.TIMEOUT.value  # accepted, but not done within the time allowed, or no answer
    BAD_FILE = ExitCode.BAD_FILE.value  # mission, parameter, key or log file that cannot be read or parsed
    INTERRUPTED = ExitCode.INTERRUPTED.value  # Ctrl-C


@dataclasses.dataclass
class Result:
    outcome: Outcome
    message: str
    data: dict = dataclasses.field(default_factory=dict)


class CommandError(Exception):
    def __init__(self, outcome: Outcome, message: str, data: dict | None = None):
        super().__init__(message)
        self.outcome = outcome
        self.message = message
        self.data = data or {}


@dataclasses.dataclass
class Context:
    vehicle: Vehicle
    reply_timeout_s: float = 5.0  # each reply (ACK, mission handshake, parameter) and link silence
    wait_timeout_s: float | None = None  # completion of the whole action; None: the command's default
    progress: Callable[..., None] = lambda phase, **data: None
    no_wait: bool = False  # return right after the ACK

    def wait_budget(self, default_s: float) -> float:
        return self.wait_timeout_s if self.wait_timeout_s is not None else default_s


def ok(message: str, **data) -> Result:
    return Result(Outcome.OK, message, data)


# --- generic waiting ----------------------------------------------------------------------------------------
def wait_until(
    ctx: Context,
    check: Callable[[list], object],
    timeout_s: float,
    what: str,
    report: Callable[[], None] | None = None,
    report_every_s: float = 1.0,
):
    """Pump the link until check(new_msgs) returns something not None (returned), or fail.

    check may raise CommandError for a visible failure. TIMEOUT after timeout_s wall seconds; NO_CONNECTION
    when the vehicle sends nothing for reply_timeout_s.
    """
    v = ctx.vehicle
    t0 = time.monotonic()
    last_rx = t0
    next_report = t0 + report_every_s
    while True:
        msgs = v.pump(0.05)
        now = time.monotonic()
        if msgs:
            last_rx = now
        att = v.latest.get("ATTITUDE")
        if att is not None and v.armed and max(abs(att.roll), abs(att.pitch)) > CRASH_TILT_RAD:
            raise CommandError(Outcome.FAILED, f"the vehicle tilted to roll {math.degrees(att.roll):.0f} deg, "
                               f"pitch {math.degrees(att.pitch):.0f} deg while {what} (crashed?)")
        r = check(msgs)
        if r is not None:
            return r
        if now - last_rx > ctx.reply_timeout_s:
            raise CommandError(
                Outcome.NO_CONNECTION,
                f"lost the vehicle while {what}: nothing received for {ctx.reply_timeout_s:g} s",
            )
        if now - t0 > timeout_s:
            raise CommandError(Outcome.TIMEOUT, f"timed out after {timeout_s:g} s while {what}")
        if report is not None and now >= next_report:
            report()
            next_report = now + report_every_s


def _signed(msg) -> bool:
    """True if the message arrived with a MAVLink 2 signature (incompat flag bit 0), checked or not."""
    header = getattr(msg, "_header", None)
    return bool(getattr(msg, "_signed", False) or (header is not None and header.incompat_flags & 1))


def send_command(
    ctx: Context,
    command: int,
    params,
    *,
    use_int: bool = False,
    frame: int = dialect.MAV_FRAME_GLOBAL,
    what: str | None = None,
) -> CommandResult:
    """Send a command and require ACCEPTED; DENIED (with the vehicle's reason) or TIMEOUT otherwise."""
    name = what or command_name(command)
    res = ctx.vehicle.command(
        command,
        params,
        timeout_s=ctx.reply_timeout_s,
        use_int=use_int,
        frame=frame,
        on_progress=lambda pct: ctx.progress("in progress", percent=pct),
    )
    if res.ack is None:
        hint = ""
        hb = ctx.vehicle.heartbeat
        if hb is not None and _signed(hb) and ctx.vehicle.mav.signing.secret_key is None:
            hint = " (the vehicle signs its messages: it may reject unsigned commands; use --signing-key FILE)"
        raise CommandError(Outcome.TIMEOUT, f"{name}: no COMMAND_ACK within {ctx.reply_timeout_s:g} s{hint}",
                           {"command": command})
    if not res.accepted:
        raise CommandError(
            Outcome.DENIED,
            f"{name} denied by the vehicle: {res.reason()}",
            {"command": command, "result": res.result_name, "statustext": res.texts},
        )
    ctx.progress("accepted", command=name)
    return res


def request_message(ctx: Context, msg_id: int, type_name: str, timeout_s: float | None = None):
    """MAV_CMD_REQUEST_MESSAGE, then the message itself (or what is already known); None if none arrives."""
    v = ctx.vehicle
    t = timeout_s if timeout_s is not None else ctx.reply_timeout_s
    v.send(
        v.mav.command_long_encode(
            v.target_sysid, v.target_compid, dialect.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0
        )
    )
    m = v.wait(type_name, t)
    return m if m is not None else v.latest.get(type_name)


# --- arming, takeoff, landing, moving -----------------------------------------------------------------------
def arm(ctx: Context) -> Result:
    v = ctx.vehicle
    if v.armed:
        return ok("already armed", armed=True)
    send_command(ctx, dialect.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0), what="arm")
    wait_until(
        ctx, lambda _m: True if v.armed else None, ctx.reply_timeout_s, "waiting for the armed heartbeat"
    )
    return ok("armed", armed=True)


def disarm(ctx: Context, force: bool = False) -> Result:
    v = ctx.vehicle
    if not v.armed:
        return ok("already disarmed", armed=False)
    send_command(
        ctx,
        dialect.MAV_CMD_COMPONENT_ARM_DISARM,
        (0, FORCE_DISARM_MAGIC if force else 0),
        what="force disarm" if force else "disarm",
    )
    wait_until(
        ctx,
        lambda _m: True if not v.armed else None,
        ctx.reply_timeout_s,
        "waiting for the disarmed heartbeat",
    )
    return ok("disarmed", armed=False)


@dataclasses.dataclass
class Home:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    local_ned_m: tuple[float, float, float]  # where home is in the local NED frame


def get_home(ctx: Context) -> Home:
    v = ctx.vehicle
    hp = v.latest.get("HOME_POSITION") or request_message(
        ctx, dialect.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION", min(ctx.reply_timeout_s, 2.0)
    )
    if hp is not None:
        return Home(hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3, (hp.x, hp.y, hp.z))
    gp = v.latest.get("GLOBAL_POSITION_INT") or v.wait("GLOBAL_POSITION_INT", ctx.reply_timeout_s)
    lp = v.latest.get("LOCAL_POSITION_NED")
    if gp is not None and lp is not None:
        # home is where relative_alt is zero; assume it is above the local origin (x, y of home unknown)
        return Home(
            gp.lat * 1e-7,
            gp.lon * 1e-7,
            (gp.alt - gp.relative_alt) * 1e-3,
            (0.0, 0.0, lp.z + gp.relative_alt * 1e-3),
        )
    raise CommandError(
        Outcome.FAILED, "the vehicle reports no home position (HOME_POSITION or GLOBAL_POSITION_INT)"
    )


def _need_local(ctx: Context):
    lp = ctx.vehicle.latest.get("LOCAL_POSITION_NED") or ctx.vehicle.wait(
        "LOCAL_POSITION_NED", ctx.reply_timeout_s
    )
    if lp is None:
        raise CommandError(Outcome.FAILED, "the vehicle sends no LOCAL_POSITION_NED")
    return lp


MIN_TAKEOFF_RE = re.compile(r"minimum takeoff altitude:?\s*([-+]?\d+(?:\.\d+)?)\s*m", re.IGNORECASE)


def takeoff(ctx: Context, alt_m: float, tol_m: float = 0.2) -> Result:
    """NAV_TAKEOFF to alt_m above home (param7 = home AMSL + alt_m, as PX4 reads it); wait to be there.

    PX4 raises a takeoff altitude below MIS_TAKEOFF_ALT to it and says so ("Using minimum takeoff altitude:
    X m"); the wait then follows the raised altitude, and the result says it was raised."""
    v = ctx.vehicle
    home = get_home(ctx)
    _need_local(ctx)
    target_amsl = home.alt_amsl_m + alt_m
    nan = math.nan
    t_send = time.monotonic()
    send_command(ctx, dialect.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, target_amsl), what="takeoff")
    if ctx.no_wait:
        return ok(f"takeoff to {alt_m:g} m accepted", target_alt_m=alt_m, target_amsl_m=target_amsl)

    def alt_now():
        lp = v.latest["LOCAL_POSITION_NED"]
        return -(lp.z - home.local_ned_m[2]), lp.vz

    seen_armed = v.armed
    goal = {"alt_m": alt_m, "raised": False}

    def check(_msgs):
        nonlocal seen_armed
        seen_armed = seen_armed or v.armed
        for text in v.statustexts_since(t_send):
            m = MIN_TAKEOFF_RE.search(text)
            if m and float(m.group(1)) > goal["alt_m"] and not goal["raised"]:
                goal.update(alt_m=float(m.group(1)), raised=True)
                ctx.progress("raised by the vehicle", alt_m=goal["alt_m"], reason=text)
        alt, vz = alt_now()
        if seen_armed and not v.armed:
            texts = [t for (_w, _s, t) in v.statustexts[-3:]]
            raise CommandError(Outcome.FAILED, f"disarmed during takeoff at {alt:.2f} m: " + "; ".join(texts))
        if abs(alt - goal["alt_m"]) <= tol_m and abs(vz) < 0.3:
            return alt
        return None

    alt = wait_until(
        ctx,
        check,
        ctx.wait_budget(60.0),
        f"climbing to {alt_m:g} m",
        report=lambda: ctx.progress("climbing", alt_m=round(alt_now()[0], 2), target_m=goal["alt_m"]),
    )
    note = f" (the vehicle raised {alt_m:g} m to its minimum takeoff altitude {goal['alt_m']:g} m)" \
        if goal["raised"] else ""
    return ok(f"at {alt:.2f} m above home{note}", alt_m=round(alt, 3), target_alt_m=alt_m,
              effective_alt_m=goal["alt_m"])


def land(ctx: Context) -> Result:
    v = ctx.vehicle
    nan = math.nan
    send_command(ctx, dialect.MAV_CMD_NAV_LAND, (0, 0, 0, nan, nan, nan, nan), what="land")
    if ctx.no_wait:
        return ok("land accepted")

    def landed():
        ess = v.latest.get("EXTENDED_SYS_STATE")
        if ess is not None:
            return ess.landed_state == dialect.MAV_LANDED_STATE_ON_GROUND
        return not v.armed

    def report():
        lp = v.latest.get("LOCAL_POSITION_NED")
        ctx.progress("descending", down_m=None if lp is None else round(lp.z, 2))

    wait_until(ctx, lambda _m: True if landed() else None, ctx.wait_budget(90.0), "landing", report=report)
    return ok("landed", landed_state="ON_GROUND", armed=v.armed)


def local_to_global(home: Home, origin: tuple[float, float, float] | None, n: float, e: float, d: float):
    """Local NED metres -> (lat deg, lon deg, alt m AMSL), by the system's projection (protocol.geodetic).

    origin: GPS_GLOBAL_ORIGIN (lat, lon, alt AMSL) = local (0, 0, 0); without it, home and its local position.
    """
    if origin is not None:
        return LocalProjection(*origin).to_global((n, e, d))
    h = home.local_ned_m
    return LocalProjection(home.lat_deg, home.lon_deg, home.alt_amsl_m).to_global((n - h[0], e - h[1], d - h[2]))


def goto(
    ctx: Context,
    n: float,
    e: float,
    d: float,
    tol_m: float = 0.1,
    yaw_deg: float | None = None,
    speed_m_s: float | None = None,
) -> Result:
    """DO_REPOSITION (COMMAND_INT, MAV_FRAME_GLOBAL) to local NED (n, e, d); the vehicle holds it there."""
    v = ctx.vehicle
    home = get_home(ctx)
    og = v.latest.get("GPS_GLOBAL_ORIGIN") or request_message(
        ctx, dialect.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, "GPS_GLOBAL_ORIGIN", min(ctx.reply_timeout_s, 1.5)
    )
    origin = None if og is None else (og.latitude * 1e-7, og.longitude * 1e-7, og.altitude * 1e-3)
    lat, lon, alt = local_to_global(home, origin, n, e, d)
    yaw = math.nan if yaw_deg is None else math.radians(yaw_deg)
    speed = -1.0 if speed_m_s is None else speed_m_s
    send_command(
        ctx,
        dialect.MAV_CMD_DO_REPOSITION,
        (speed, dialect.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw, round(lat * 1e7), round(lon * 1e7), alt),
        use_int=True,
        frame=dialect.MAV_FRAME_GLOBAL,
        what="goto (DO_REPOSITION)",
    )
    if ctx.no_wait:
        return ok("goto accepted", target_ned_m=[n, e, d])
    _need_local(ctx)

    def err():
        lp = v.latest["LOCAL_POSITION_NED"]
        return math.dist((lp.x, lp.y, lp.z), (n, e, d)), math.hypot(lp.vx, lp.vy, lp.vz), lp

    def check(_m):
        dist, spd, _ = err()
        if seen_armed[0] and not v.armed:
            raise CommandError(Outcome.FAILED, f"disarmed {dist:.2f} m from the target")
        return dist if dist <= tol_m and spd < 0.2 else None

    seen_armed = [v.armed]
    dist = wait_until(
        ctx,
        check,
        ctx.wait_budget(90.0),
        f"flying to N {n:g} E {e:g} D {d:g}",
        report=lambda: ctx.progress("flying", distance_m=round(err()[0], 3)),
    )
    lp = err()[2]
    return ok(
        f"at N {lp.x:.3f} E {lp.y:.3f} D {lp.z:.3f} ({dist:.3f} m from the target)",
        pos_ned_m=[round(lp.x, 4), round(lp.y, 4), round(lp.z, 4)],
        target_ned_m=[n, e, d],
        error_m=round(dist, 4),
    )


def set_mode(ctx: Context, name: str) -> Result:
    found = status.mode_lookup(name)
    if found is None:
        raise CommandError(
            Outcome.BAD_ARGS,
            f"unknown mode {name!r}; known: {', '.join(status.MODES)} "
            f"(aliases: {', '.join(sorted(a.lower() for a in status.ALIASES))})",
        )
    canon, main, sub = found
    v = ctx.vehicle
    send_command(
        ctx,
        dialect.MAV_CMD_DO_SET_MODE,
        (dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub),
        what=f"mode {canon}",
    )

    def in_mode(_m):
        hb = v.heartbeat
        if hb is None:
            return None
        m, s = ids.px4_mode_split(hb.custom_mode)
        return True if m == main and (main != ids.PX4_MAIN_AUTO or s == sub) else None

    wait_until(ctx, in_mode, max(ctx.reply_timeout_s, 3.0), f"waiting for mode {canon}")
    return ok(f"mode {canon}", mode=canon)


# --- private commands: trajectories, force target, contact task ---------------------------------------------
TRAJECTORY_TYPES = {
    "spiral": dialect.AM_TRAJECTORY_SPIRAL,
    "circle": dialect.AM_TRAJECTORY_CIRCLE,
    "line": dialect.AM_TRAJECTORY_LINE,
    "figure8": dialect.AM_TRAJECTORY_FIGURE_EIGHT,
}


def track(ctx: Context, kind: str, size_m: float, rate: float, third: float, duration_s: float) -> Result:
    """MAV_CMD_AM_TRAJECTORY; waits duration_s on the vehicle's clock, failing if it disarms.

    spiral: size_m radius, rate rad/s, third = climb m/s; circle: radius, rate rad/s; line: size_m length,
    rate = speed m/s, third = heading rad (NED yaw); figure8: size_m half width, rate rad/s, third = peak
    acceleration m/s^2 (0: from the rate).
    """
    v = ctx.vehicle
    if kind not in TRAJECTORY_TYPES:
        raise CommandError(
            Outcome.BAD_ARGS, f"unknown trajectory {kind!r}; known: {', '.join(TRAJECTORY_TYPES)}"
        )
    v.wait(lambda m: hasattr(m, "time_boot_ms") and m.get_type() != "HEARTBEAT", ctx.reply_timeout_s)
    send_command(
        ctx,
        dialect.MAV_CMD_AM_TRAJECTORY,
        (TRAJECTORY_TYPES[kind], size_m, rate, third, duration_s),
        what=f"track {kind}",
    )
    t_start = v.sim_time_s
    if ctx.no_wait or t_start is None:
        return ok(f"track {kind} accepted", duration_s=duration_s)
    max_err = [0.0]

    def check(_m):
        ctl = v.latest.get("CONTROLLER_STATUS")
        lp = v.latest.get("LOCAL_POSITION_NED")
        if ctl is not None and lp is not None:
            max_err[0] = max(max_err[0], math.dist((lp.x, lp.y, lp.z), tuple(ctl.pos_ref)))
        if not v.armed:
            raise CommandError(Outcome.FAILED, f"disarmed {v.sim_time_s - t_start:.1f} s into the trajectory")
        return True if v.sim_time_s - t_start >= duration_s else None

    wall = ctx.wait_budget(10.0 * duration_s + 30.0)
    wait_until(
        ctx,
        check,
        wall,
        f"flying the {kind}",
        report=lambda: ctx.progress(
            "tracking",
            elapsed_s=round(v.sim_time_s - t_start, 1),
            duration_s=duration_s,
            max_tracking_error_m=round(max_err[0], 3),
        ),
    )
    lp = v.latest.get("LOCAL_POSITION_NED")
    return ok(
        f"track {kind} done after {duration_s:g} s",
        duration_s=duration_s,
        max_tracking_error_m=round(max_err[0], 4),
        pos_ned_m=None if lp is None else [round(lp.x, 3), round(lp.y, 3), round(lp.z, 3)],
    )


def _contact(ctx: Context):
    return ctx.vehicle.latest.get("CONTACT_STATUS")


def set_force(ctx: Context, force_n: float, settle_tol_n: float = 0.2, settle_s: float = 0.5) -> Result:
    """MAV_CMD_AM_SET_FORCE_TARGET. Out of contact the vehicle stores it for the next contact task (the ACK is
    the confirmation: CONTACT_STATUS.force_target shows the active, ramped setpoint, 0 out of contact); during a
    contact task, wait until CONTACT_STATUS shows the target and the measured force has settled on it."""
    v = ctx.vehicle
    send_command(ctx, dialect.MAV_CMD_AM_SET_FORCE_TARGET, (force_n,), what=f"force {force_n:g} N")
    cs = _contact(ctx) or v.wait("CONTACT_STATUS", min(ctx.reply_timeout_s, 1.5))
    engaged = cs is not None and cs.state in (dialect.AM_CONTACT_STATE_ENGAGE, dialect.AM_CONTACT_STATE_SLIDE)
    if not engaged or ctx.no_wait:
        return ok(f"force target {force_n:g} N stored (not in contact: applies at the next contact)",
                  force_target_n=force_n, in_contact=bool(cs is not None and cs.in_contact))

    def adopted(_m):
        c = _contact(ctx)
        return c if abs(c.force_target - force_n) < 1e-3 else None

    wait_until(ctx, adopted, ctx.wait_budget(30.0), "waiting for CONTACT_STATUS to show the target")
    since = [None]

    def settled(_m):
        c = _contact(ctx)
        t = v.sim_time_s or 0.0
        if abs(c.force_measured - force_n) <= settle_tol_n:
            since[0] = t if since[0] is None else since[0]
            return c if t - since[0] >= settle_s else None
        since[0] = None
        return None

    c = wait_until(
        ctx,
        settled,
        ctx.wait_budget(30.0),
        f"settling at {force_n:g} N",
        report=lambda: ctx.progress(
            "settling", force_n=round(_contact(ctx).force_measured, 3), target_n=force_n
        ),
    )
    return ok(
        f"force {c.force_measured:.3f} N at target {force_n:g} N",
        force_target_n=force_n,
        force_measured_n=round(c.force_measured, 4),
        in_contact=True,
    )


ACTIVE = {
    dialect.AM_CONTACT_STATE_APPROACH,
    dialect.AM_CONTACT_STATE_ENGAGE,
    dialect.AM_CONTACT_STATE_SLIDE,
    dialect.AM_CONTACT_STATE_RETRACT,
}


def contact_task(
    ctx: Context,
    force_n: float | None,
    north_m: float,
    east_m: float,
    speed_m_s: float = 0.0,
    retract: bool = True,
    engage_only: bool = False,
    tol_m: float = 0.05,
) -> Result:
    """MAV_CMD_AM_CONTACT_TASK: approach, engage at force_n, slide (north_m, east_m), retract unless told not.

    Done: state DONE (retract), or, staying in contact, the slide covered (within tol_m) or ENGAGE with the
    force settled (engage_only). FAILED state: Outcome.FAILED with the vehicle's STATUSTEXT.
    """
    v = ctx.vehicle
    t_send = time.monotonic()
    send_command(
        ctx,
        dialect.MAV_CMD_AM_CONTACT_TASK,
        (0.0 if force_n is None else force_n, north_m, east_m, speed_m_s, 1 if retract else 0),
        what="contact task",
    )
    if ctx.no_wait:
        return ok("contact task accepted", force_target_n=force_n)
    dist = math.hypot(north_m, east_m)
    st = {
        "started": False,
        "state": None,
        "slide_start": None,
        "slide_err_max": 0.0,
        "slide_err_sq": 0.0,
        "slide_n": 0,
        "settle_since": None,
        "slid_m": 0.0,
    }

    def check(msgs):
        for m in msgs:
            if m.get_type() != "CONTACT_STATUS":
                continue
            if m.state != st["state"]:
                st["state"] = m.state
                ctx.progress(
                    status.CONTACT_STATES.get(m.state, str(m.state)).lower(),
                    force_n=round(m.force_measured, 3),
                    target_n=round(m.force_target, 3),
                )
            if m.state in ACTIVE:
                st["started"] = True
            lp = v.latest.get("LOCAL_POSITION_NED")
            if m.state in (dialect.AM_CONTACT_STATE_ENGAGE, dialect.AM_CONTACT_STATE_SLIDE):
                st["target"] = m.force_target
            if m.state == dialect.AM_CONTACT_STATE_ENGAGE and lp is not None:
                st["engage_pos"] = (lp.x, lp.y)
            if m.state == dialect.AM_CONTACT_STATE_SLIDE and lp is not None:
                if st["slide_start"] is None:
                    st["slide_start"] = st.get("engage_pos") or (lp.x, lp.y)
                err = m.force_measured - m.force_target
                st["slide_err_max"] = max(st["slide_err_max"], abs(err))
                st["slide_err_sq"] += err * err
                st["slide_n"] += 1
            if st["slide_start"] is not None and lp is not None:
                st["slid_m"] = math.hypot(lp.x - st["slide_start"][0], lp.y - st["slide_start"][1])
        cs = _contact(ctx)
        if cs is None or not st["started"]:
            return None
        if cs.state == dialect.AM_CONTACT_STATE_FAILED:
            texts = v.statustexts_since(t_send)
            raise CommandError(
                Outcome.FAILED,
                "contact task failed" + (": " + "; ".join(texts) if texts else ""),
                {"state": "FAILED"},
            )
        if engage_only:
            if (
                cs.state in (dialect.AM_CONTACT_STATE_ENGAGE, dialect.AM_CONTACT_STATE_SLIDE)
                and cs.in_contact
            ):
                t = v.sim_time_s or 0.0
                if cs.state == dialect.AM_CONTACT_STATE_SLIDE:
                    return True  # the vehicle itself counts the force as engaged
                if abs(cs.force_measured - cs.force_target) <= 0.2 and cs.force_target > 0:
                    st["settle_since"] = t if st["settle_since"] is None else st["settle_since"]
                    return True if t - st["settle_since"] >= 0.5 else None
                st["settle_since"] = None
            return True if cs.state == dialect.AM_CONTACT_STATE_DONE and cs.in_contact else None
        if cs.state == dialect.AM_CONTACT_STATE_DONE:
            return True
        if not retract and st["slide_start"] is not None:
            lp = v.latest.get("LOCAL_POSITION_NED")
            if cs.state != dialect.AM_CONTACT_STATE_SLIDE:
                return True  # left SLIDE without failing: the slide is over
            if st["slid_m"] >= dist - tol_m and lp is not None and math.hypot(lp.vx, lp.vy) < 0.05:
                return True
        return None

    def report():
        cs = _contact(ctx)
        if cs is not None:
            ctx.progress(
                status.CONTACT_STATES.get(cs.state, str(cs.state)).lower(),
                force_n=round(cs.force_measured, 3),
                target_n=round(cs.force_target, 3),
                slid_m=round(st["slid_m"], 3),
            )

    wait_until(ctx, check, ctx.wait_budget(120.0), "running the contact task", report=report)
    cs = _contact(ctx)
    data = {
        "force_target_n": force_n if force_n is not None else st.get("target"),
        "state": status.CONTACT_STATES.get(cs.state),
        "slid_m": round(st["slid_m"], 4),
        "in_contact": bool(cs.in_contact),
    }
    if st["slide_n"]:
        data["slide_force_error_max_n"] = round(st["slide_err_max"], 4)
        data["slide_force_error_rms_n"] = round(math.sqrt(st["slide_err_sq"] / st["slide_n"]), 4)
    what = "engaged" if engage_only else ("contact task done" if retract else "slide done, still in contact")
    return ok(f"{what}: slid {st['slid_m']:.3f} m at {data['force_target_n'] or 0:g} N", **data)


def set_contact_plane(
    ctx: Context, normal_ned: tuple[float, float, float] | None, point_ned_m: tuple[float, float, float] | None
) -> Result:
    """MAV_CMD_AM_SET_CONTACT_PLANE: the plane of the next contact tasks, its outward normal (towards the
    vehicle) and a point on it in local NED (m); both None clear it (tasks approach the surface below). The
    vehicle refuses a plane the arm cannot push into, with the reason (DENIED)."""
    if normal_ned is None:
        send_command(ctx, dialect.MAV_CMD_AM_SET_CONTACT_PLANE, (0, 0, 0, 1, 0, 0, 0), what="contact plane clear")
        return ok("contact plane cleared (contact tasks approach the surface below)")
    if point_ned_m is None:
        raise CommandError(Outcome.BAD_ARGS, "a contact plane needs --point with --normal")
    if math.hypot(*normal_ned) < 1e-6:
        raise CommandError(Outcome.BAD_ARGS, "the plane's normal must not be zero")
    send_command(ctx, dialect.MAV_CMD_AM_SET_CONTACT_PLANE, (*normal_ned, 0, *point_ned_m), what="contact plane")
    return ok("contact plane set", normal_ned=list(normal_ned), point_ned_m=list(point_ned_m))


def contact_retract(ctx: Context) -> Result:
    v = ctx.vehicle
    send_command(ctx, dialect.MAV_CMD_AM_CONTACT_RETRACT, (), what="contact retract")
    if ctx.no_wait:
        return ok("retract accepted")
    t_send = time.monotonic()

    def check(_m):
        cs = _contact(ctx)
        if cs is None:
            return None
        if cs.state == dialect.AM_CONTACT_STATE_FAILED:
            raise CommandError(Outcome.FAILED, "retract failed: " + "; ".join(v.statustexts_since(t_send)))
        if cs.state in (dialect.AM_CONTACT_STATE_DONE, dialect.AM_CONTACT_STATE_IDLE) and not cs.in_contact:
            return True
        return None

    wait_until(
        ctx,
        check,
        ctx.wait_budget(60.0),
        "retracting",
        report=lambda: ctx.progress("retracting", in_contact=bool(_contact(ctx).in_contact)),
    )
    return ok("retracted", in_contact=False)


# --- missions -----------------------------------------------------------------------------------------------
MISSION_RESULTS = {e: entry.name for e, entry in dialect.enums["MAV_MISSION_RESULT"].items()}


def _mission_ack_name(t: int) -> str:
    return MISSION_RESULTS.get(t, str(t)).removeprefix("MAV_MISSION_")


def _item_int(v: Vehicle, seq: int, it: missionfiles.MissionItem):
    x, y = missionfiles.to_wire_xy(it.frame, it.x, it.y)
    return v.mav.mission_item_int_encode(
        v.target_sysid,
        v.target_compid,
        seq,
        it.frame,
        it.command,
        1 if seq == 0 else 0,
        int(it.autocontinue),
        it.param1,
        it.param2,
        it.param3,
        it.param4,
        x,
        y,
        it.z,
        dialect.MAV_MISSION_TYPE_MISSION,
    )


def _item_float(v: Vehicle, seq: int, it: missionfiles.MissionItem):
    return v.mav.mission_item_encode(
        v.target_sysid,
        v.target_compid,
        seq,
        it.frame,
        it.command,
        1 if seq == 0 else 0,
        int(it.autocontinue),
        it.param1,
        it.param2,
        it.param3,
        it.param4,
        it.x,
        it.y,
        it.z,
        dialect.MAV_MISSION_TYPE_MISSION,
    )


def mission_upload(ctx: Context, items: list[missionfiles.MissionItem], retries: int = 5) -> Result:
    """Mission upload: MISSION_COUNT, then MISSION_ITEM_INT for each request, until MISSION_ACK."""
    v = ctx.vehicle
    n = len(items)
    step_s = min(ctx.reply_timeout_s, 1.5)
    t0 = time.monotonic()
    v.send(v.mav.mission_count_encode(v.target_sysid, v.target_compid, n, dialect.MAV_MISSION_TYPE_MISSION))
    requested: set[int] = set()
    misses = 0
    last_sent = None
    while True:
        m = v.wait(
            lambda m: (
                m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                and getattr(m, "mission_type", 0) == dialect.MAV_MISSION_TYPE_MISSION
            ),
            step_s,
        )
        if m is None:
            misses += 1
            if misses > retries:
                raise CommandError(
                    Outcome.TIMEOUT,
                    f"mission upload: the vehicle stopped answering after {len(requested)} of {n} items",
                )
            if not requested:
                ctx.progress("resending MISSION_COUNT", count=n)
                v.send(
                    v.mav.mission_count_encode(
                        v.target_sysid, v.target_compid, n, dialect.MAV_MISSION_TYPE_MISSION
                    )
                )
            elif last_sent is not None:
                v.send(last_sent)
            continue
        misses = 0
        if m.get_type() == "MISSION_ACK":
            if m.type == dialect.MAV_MISSION_ACCEPTED and (len(requested) == n or n == 0):
                return ok(f"uploaded {n} items", count=n)
            if m.type == dialect.MAV_MISSION_ACCEPTED:
                continue  # a stale ack from an earlier transaction
            v.run_for(0.2)
            texts = v.statustexts_since(t0)
            raise CommandError(
                Outcome.DENIED,
                f"mission upload rejected: {_mission_ack_name(m.type)}"
                + (f": {'; '.join(texts)}" if texts else ""),
                {"result": _mission_ack_name(m.type), "statustext": texts},
            )
        seq = m.seq
        if not 0 <= seq < n:
            continue
        if seq not in requested:
            ctx.progress("item", seq=seq, count=n)
        requested.add(seq)
        last_sent = (_item_int if m.get_type() == "MISSION_REQUEST_INT" else _item_float)(v, seq, items[seq])
        v.send(last_sent)


def mission_download(ctx: Context, retries: int = 5) -> list[missionfiles.MissionItem]:
    v = ctx.vehicle
    step_s = min(ctx.reply_timeout_s, 1.5)
    cnt = None
    for _ in range(retries):
        v.send(
            v.mav.mission_request_list_encode(
                v.target_sysid, v.target_compid, dialect.MAV_MISSION_TYPE_MISSION
            )
        )
        cnt = v.wait(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == 0, step_s)
        if cnt is not None:
            break
    if cnt is None:
        raise CommandError(Outcome.TIMEOUT, "mission download: no MISSION_COUNT from the vehicle")
    items: list[missionfiles.MissionItem] = []
    for seq in range(cnt.count):
        got = None
        for _ in range(retries):
            v.send(
                v.mav.mission_request_int_encode(
                    v.target_sysid, v.target_compid, seq, dialect.MAV_MISSION_TYPE_MISSION
                )
            )
            got = v.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, step_s)
            if got is not None:
                break
        if got is None:
            raise CommandError(Outcome.TIMEOUT, f"mission download: no item {seq} of {cnt.count}")
        x, y = missionfiles.from_wire_xy(got.frame, got.x, got.y)
        items.append(
            missionfiles.MissionItem(
                got.command,
                got.frame,
                got.param1,
                got.param2,
                got.param3,
                got.param4,
                x,
                y,
                got.z,
                autocontinue=bool(got.autocontinue),
            )
        )
        ctx.progress("item", seq=seq, count=cnt.count)
    v.send(
        v.mav.mission_ack_encode(
            v.target_sysid, v.target_compid, dialect.MAV_MISSION_ACCEPTED, dialect.MAV_MISSION_TYPE_MISSION
        )
    )
    return items


def mission_clear(ctx: Context, retries: int = 3) -> Result:
    v = ctx.vehicle
    t0 = time.monotonic()
    for _ in range(retries):
        v.send(
            v.mav.mission_clear_all_encode(v.target_sysid, v.target_compid, dialect.MAV_MISSION_TYPE_MISSION)
        )
        ack = v.wait(
            lambda m: m.get_type() == "MISSION_ACK" and m.mission_type == 0, min(ctx.reply_timeout_s, 1.5)
        )
        if ack is None:
            continue
        if ack.type == dialect.MAV_MISSION_ACCEPTED:
            return ok("mission cleared")
        raise CommandError(
            Outcome.DENIED,
            f"mission clear rejected: {_mission_ack_name(ack.type)}: " + "; ".join(v.statustexts_since(t0)),
        )
    raise CommandError(Outcome.TIMEOUT, "mission clear: no MISSION_ACK from the vehicle")


MISSION_MODES = ("AUTO.MISSION", "CONTACT", "AUTO.TRAJECTORY")  # private items may run in their own sub-modes


def mission_start(ctx: Context, first: int = 0, do_arm: bool = False) -> Result:
    """MAV_CMD_MISSION_START (mode AUTO.MISSION if the vehicle does not support it); wait for mission mode."""
    v = ctx.vehicle
    if do_arm and not v.armed:
        arm(ctx)
    res = v.command(dialect.MAV_CMD_MISSION_START, (first, 0), timeout_s=ctx.reply_timeout_s)
    if res.ack is not None and res.ack.result == dialect.MAV_RESULT_UNSUPPORTED:
        ctx.progress("MISSION_START unsupported, switching to AUTO.MISSION")
        return set_mode(ctx, "AUTO.MISSION")
    if res.ack is None:
        raise CommandError(Outcome.TIMEOUT, f"mission start: no COMMAND_ACK within {ctx.reply_timeout_s:g} s")
    if not res.accepted:
        raise CommandError(
            Outcome.DENIED,
            f"mission start denied by the vehicle: {res.reason()}",
            {"result": res.result_name, "statustext": res.texts},
        )

    def in_mission(_m):
        hb = v.heartbeat
        return True if hb is not None and status.heartbeat_mode(hb) in MISSION_MODES else None

    wait_until(ctx, in_mission, max(ctx.reply_timeout_s, 3.0), "waiting for mode AUTO.MISSION")
    return ok("mission started", mode="AUTO.MISSION")


ABORT_MODES = {"AUTO.RTL", "MANUAL", "ALTCTL", "POSCTL", "STABILIZED", "ACRO", "OFFBOARD"}


def mission_run(ctx: Context, items: list[missionfiles.MissionItem], do_arm: bool = False) -> Result:
    """Upload, start, and wait for MISSION_ITEM_REACHED of the last item."""
    v = ctx.vehicle
    if not items:
        raise CommandError(Outcome.BAD_FILE, "the mission has no items")
    mission_upload(ctx, items)
    ctx.progress("uploaded", count=len(items))
    reached: list[int] = []
    current = [None]
    last = len(items) - 1

    def check(msgs):
        for m in msgs:
            t = m.get_type()
            if t == "MISSION_ITEM_REACHED" and m.seq not in reached:
                reached.append(m.seq)
                ctx.progress(
                    "reached",
                    seq=m.seq,
                    item=command_name(items[m.seq].command) if 0 <= m.seq < len(items) else None,
                )
            elif t == "MISSION_CURRENT" and m.seq != current[0]:
                current[0] = m.seq
                ctx.progress("current", seq=m.seq, count=len(items))
        if last in reached:
            return True
        mode = status.heartbeat_mode(v.heartbeat)
        if mode in ABORT_MODES:
            raise CommandError(
                Outcome.FAILED,
                f"mission aborted: the vehicle switched to {mode} at item "
                f"{current[0]}: " + "; ".join(v.statustexts_since(t_start)),
                {"reached": reached},
            )
        if started_armed[0] and not v.armed and (current[0] or 0) < last:
            raise CommandError(
                Outcome.FAILED, f"disarmed at item {current[0]} before the end", {"reached": reached}
            )
        return None

    t_start = time.monotonic()
    mission_start(ctx, 0, do_arm=do_arm)
    started_armed = [v.armed]
    wait_until(ctx, check, ctx.wait_budget(600.0), "running the mission")
    return ok(f"mission done: reached item {last} of {len(items)}", reached=reached, count=len(items))


# --- parameters ---------------------------------------------------------------------------------------------
INT_TYPES = {
    dialect.MAV_PARAM_TYPE_UINT8: "<B",
    dialect.MAV_PARAM_TYPE_INT8: "<b",
    dialect.MAV_PARAM_TYPE_UINT16: "<H",
    dialect.MAV_PARAM_TYPE_INT16: "<h",
    dialect.MAV_PARAM_TYPE_UINT32: "<I",
    dialect.MAV_PARAM_TYPE_INT32: "<i",
}


@dataclasses.dataclass
class ParamCodec:
    """How the vehicle packs integer parameters into PARAM_VALUE's float: PX4 bytewise or C cast."""

    bytewise: bool = True

    def decode(self, value: float, ptype: int) -> float | int:
        fmt = INT_TYPES.get(ptype)
        if fmt is None:
            return float(value)
        if not self.bytewise:
            return int(value)
        raw = struct.pack("<f", value)
        return struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0]

    def encode(self, value: float | int, ptype: int) -> float:
        fmt = INT_TYPES.get(ptype)
        if fmt is None:
            return float(value)
        if not self.bytewise:
            return float(int(value))
        raw = struct.pack(fmt, int(value)).ljust(4, b"\x00")
        return struct.unpack("<f", raw)[0]


def param_codec(ctx: Context) -> ParamCodec:
    v = ctx.vehicle
    av = v.latest.get("AUTOPILOT_VERSION") or request_message(
        ctx, dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION", min(ctx.reply_timeout_s, 1.0)
    )
    if av is not None:
        if av.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST:
            return ParamCodec(bytewise=False)
        if av.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE:
            return ParamCodec(bytewise=True)
    hb = v.heartbeat
    return ParamCodec(bytewise=hb is None or hb.autopilot != dialect.MAV_AUTOPILOT_ARDUPILOTMEGA)


def _pid(m) -> str:
    s = m.param_id
    if isinstance(s, bytes):
        s = s.decode("ascii", "replace")
    return s.rstrip("\x00")


@dataclasses.dataclass
class Param:
    name: str
    value: float | int
    ptype: int
    index: int


def param_fetch_all(ctx: Context, codec: ParamCodec | None = None, rounds: int = 6) -> dict[str, Param]:
    """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for what is missing; all parameters by name."""
    v = ctx.vehicle
    codec = codec or param_codec(ctx)
    by_index: dict[int, Param] = {}
    count = [None]

    def take(m):
        if m.get_type() != "PARAM_VALUE":
            return
        count[0] = m.param_count
        if 0 <= m.param_index < m.param_count:
            by_index[m.param_index] = Param(
                _pid(m), codec.decode(m.param_value, m.param_type), m.param_type, m.param_index
            )

    v.send(v.mav.param_request_list_encode(v.target_sysid, v.target_compid))
    quiet_s = 0.5
    last_new = time.monotonic()
    deadline = time.monotonic() + ctx.wait_budget(60.0)
    done_rounds = 0
    while time.monotonic() < deadline:
        before = len(by_index)
        for m in v.pump(0.05):
            take(m)
        if len(by_index) != before:
            last_new = time.monotonic()
            if len(by_index) % 50 == 0:
                ctx.progress("parameters", received=len(by_index), count=count[0])
        if count[0] is not None and len(by_index) >= count[0]:
            break
        if time.monotonic() - last_new > quiet_s:
            done_rounds += 1
            if done_rounds > rounds:
                break
            if count[0] is None:
                v.send(v.mav.param_request_list_encode(v.target_sysid, v.target_compid))
            else:
                missing = [i for i in range(count[0]) if i not in by_index]
                ctx.progress("re-requesting", missing=len(missing))
                for i in missing[:50]:
                    v.send(v.mav.param_request_read_encode(v.target_sysid, v.target_compid, b"", i))
            last_new = time.monotonic()
    if count[0] is None:
        raise CommandError(Outcome.TIMEOUT, "parameter list: no PARAM_VALUE from the vehicle")
    if len(by_index) < count[0]:
        raise CommandError(Outcome.TIMEOUT, f"parameter list: got {len(by_index)} of {count[0]} parameters")
    return {p.name: p for p in sorted(by_index.values(), key=lambda p: p.index)}


PARAM_NAME_RE = re.compile(r"^[A-Za-z0-9_]{1,16}$")  # MAVLink's param_id: at most 16 characters


def param_get(ctx: Context, name: str, codec: ParamCodec | None = None, retries: int = 3) -> Param:
    """PARAM_REQUEST_READ by name. A vehicle answers nothing for a name it does not have (PX4 and ArduPilot
    alike), so when the first request goes unanswered for FIRST_READ_S the whole list is fetched: a name not
    in it is a BAD_ARGS CommandError naming the nearest names, a name in it is read from the list."""
    v = ctx.vehicle
    if not PARAM_NAME_RE.match(name):
        raise CommandError(
            Outcome.BAD_ARGS, f"{name!r} is not a parameter name (letters, digits, _; at most 16)", {"name": name}
        )
    codec = codec or param_codec(ctx)
    first_s = min(ctx.reply_timeout_s, FIRST_READ_S)
    for k in range(retries):
        v.send(v.mav.param_request_read_encode(v.target_sysid, v.target_compid, name.encode("ascii"), -1))
        m = v.wait(lambda m: m.get_type() == "PARAM_VALUE" and _pid(m) == name,
                   first_s if k == 0 else min(ctx.reply_timeout_s, 1.5))
        if m is not None:
            return Param(name, codec.decode(m.param_value, m.param_type), m.param_type, m.param_index)
        if k == 0:
            params = param_fetch_all(ctx, codec)
            if name in params:
                return params[name]
            raise CommandError(
                Outcome.BAD_ARGS,
                f"the vehicle has no parameter {name}{did_you_mean(name, params)} "
                f"(`ground param list` lists its {len(params)})",
                {"name": name, "suggestions": nearest_names(name, params)},
            )
    raise CommandError(Outcome.TIMEOUT, f"param get {name}: no PARAM_VALUE after {retries} requests", {"name": name})


FIRST_READ_S = 0.5  # wall seconds the first read by name may take before the list is fetched to check the name


def _same(a: float | int, b: float | int, ptype: int) -> bool:
    if ptype in INT_TYPES:
        return int(a) == int(b)
    return struct.pack("<f", float(a)) == struct.pack("<f", float(b))


def param_set(
    ctx: Context,
    name: str,
    value: float,
    codec: ParamCodec | None = None,
    current: Param | None = None,
    retries: int = 3,
) -> Param:
    """PARAM_SET with the parameter's own type; the PARAM_VALUE that comes back must carry the new value."""
    v = ctx.vehicle
    codec = codec or param_codec(ctx)
    cur = current or param_get(ctx, name, codec)
    if cur.ptype in INT_TYPES:
        if not float(value).is_integer():
            raise CommandError(
                Outcome.BAD_ARGS, f"{name} is an integer parameter, {value!r} is not an integer"
            )
        value = int(value)
    elif not math.isfinite(float(value)):
        raise CommandError(Outcome.BAD_ARGS, f"{name}: {value!r} is not a finite number")
    t0 = time.monotonic()
    for _ in range(retries):
        v.send(
            v.mav.param_set_encode(
                v.target_sysid,
                v.target_compid,
                name.encode("ascii"),
                codec.encode(value, cur.ptype),
                cur.ptype,
            )
        )
        m = v.wait(lambda m: m.get_type() == "PARAM_VALUE" and _pid(m) == name, min(ctx.reply_timeout_s, 1.5))
        if m is None:
            continue
        got = codec.decode(m.param_value, m.param_type)
        if _same(got, value, cur.ptype):
            return Param(name, got, m.param_type, m.param_index)
        v.run_for(0.2)
        texts = v.statustexts_since(t0)
        raise CommandError(
            Outcome.DENIED,
            f"the vehicle kept {name} = {fmt_value(got, m.param_type)} "
            f"(asked {value})" + (f": {'; '.join(texts)}" if texts else ""),
            {"name": name, "value": got, "asked": value, "statustext": texts},
        )
    raise CommandError(Outcome.TIMEOUT, f"param set {name}: no PARAM_VALUE after {retries} attempts")


def fmt_value(v: float | int, ptype: int = dialect.MAV_PARAM_TYPE_REAL32) -> str:
    """Shortest text that reads back as the same float32 (or the integer)."""
    if ptype in INT_TYPES or isinstance(v, int):
        return str(int(v))
    f32 = struct.unpack("<f", struct.pack("<f", float(v)))[0]
    for digits in range(6, 10):
        s = f"{f32:.{digits}g}"
        if struct.pack("<f", float(s)) == struct.pack("<f", f32):
            return s
    return repr(f32)


def format_param_file(params: dict[str, Param]) -> str:
    lines = ["# parameters saved by ground (MAVProxy/QGC NAME VALUE format)"]
    for p in params.values():
        lines.append(f"{p.name:<16} {fmt_value(p.value, p.ptype)}")
    return "\n".join(lines) + "\n"


def param_filter(params: dict[str, Param], pattern: str | None) -> dict[str, Param]:
    if not pattern:
        return params
    pat = pattern.upper()
    if not any(c in pat for c in "*?["):
        pat = f"*{pat}*"
    return {k: p for k, p in params.items() if fnmatch.fnmatchcase(k.upper(), pat)}


# --- status -------------------------------------------------------------------------------------------------
def collect_status(ctx: Context, budget_s: float = 2.5) -> dict:
    """Listen until every snapshot message has arrived (or budget_s); one status snapshot."""
    v = ctx.vehicle
    t0 = time.monotonic()
    want = set(status.SNAPSHOT_MESSAGES)
    for mid in (dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, dialect.MAVLINK_MSG_ID_SYS_STATUS):
        v.request(mid)  # 1 Hz streams: ask instead of waiting up to a second for them
    deadline = t0 + min(budget_s, ctx.reply_timeout_s)
    while time.monotonic() < deadline and not want <= set(v.latest):
        v.pump(0.05)
    if "BATTERY_STATUS" not in v.latest:
        v.run_for(0.05)
    return status.snapshot(v.latest, v.target_sysid, v.statustexts_since(t0 - 60))
