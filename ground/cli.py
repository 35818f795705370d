"""`ground`: the ground-station command line (design.md section 6).

Each command connects, does one thing, waits until the vehicle has done it (or failed), prints one result and
exits with a code that says how it ended (see EXIT_CODES_HELP). Progress goes to stderr, the result to stdout;
with --json the result is one JSON object on stdout and progress lines are JSON objects on stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import sys
import textwrap
import time

from ground import commands, status
from ground.commands import CommandError, Context, Outcome, Result
from ground.link import DEFAULT_URL, LinkError, Vehicle, open_transport, shared_api_route
from protocol import missionfiles
from protocol.exitcodes import did_you_mean
from protocol.keyfile import load_signing_key

EXIT_CODES_HELP = """\
exit codes:
  0    the vehicle acknowledged the command AND did it (reached the altitude, position, mode, force, ...)
  1    failed: accepted, but the vehicle did not do it (task failed, disarmed, left the mission, ...)
  2    bad arguments (usage error, unknown command, mode, trajectory or parameter name: the nearest names are
       suggested), a connection string that is not one
  3    no connection: no heartbeat within --timeout, or the vehicle went silent
  4    denied: COMMAND_ACK / MISSION_ACK not accepted, or a parameter value refused (the vehicle's reason
       from its ACK and STATUSTEXT is printed)
  5    timed out: accepted, but not done within the time allowed (--wait-timeout), or a request unanswered
  6    bad file: a mission or parameter file that cannot be read or parsed (nothing is sent)
  130  interrupted (Ctrl-C)
The same scheme as start_sitl.sh and `ground log` (protocol/exitcodes.py). After 130 or 5, when the vehicle
goes on by itself (flying to a target, sliding, a mission), the reason says so and how to stop it.
A one-line reason goes to stderr on every non-zero exit; --json prints a result object on stdout
({"ok", "outcome", "exit_code", "command", "message", ...}).
"""

FRAMES_HELP = """\
frames and units: positions are local NED in metres (x north, y east, z down, origin at the vehicle's local
origin); altitudes are metres above home unless named AMSL; forces are newtons along the surface normal
(positive pressing); angles are degrees unless named rad; durations are seconds of the vehicle's clock
(simulated time); --timeout and --wait-timeout are wall-clock seconds.
"""

log = logging.getLogger("ground")


# --- parser -------------------------------------------------------------------------------------------------
def _common_options(p: argparse.ArgumentParser, suppress: bool) -> None:
    d = (lambda v: argparse.SUPPRESS) if suppress else (lambda v: v)
    p.add_argument(
        "--connect",
        metavar="URL",
        default=d(DEFAULT_URL),
        help="MAVLink link to the vehicle: udpin:HOST:PORT (listen; also udp:, udp://, udpin://, HOST:PORT), "
        "udpout:HOST:PORT (also udpout://), tcp:HOST:PORT (also tcp://, tcpout:), tcpin:HOST:PORT or "
        "zenoh:PREFIX (default %(default)s, the API port of instance 0; instance N: 14540+N, from N = 10 "
        "14800+N; the GCS port is 14550 for every instance). When an instance's API port is held by another "
        "ground command (e.g. `ground watch`), the CLI talks to the vehicle's own API-side port "
        "udpout:127.0.0.1:14580+N instead, which any number of clients share"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "--sysid",
        type=int,
        metavar="N",
        default=d(None),
        help="system id of the vehicle (default: the first autopilot heard; instance N has sysid N+1)"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "--timeout",
        type=_positive,
        metavar="S",
        default=d(5.0),
        help="wall seconds to wait for the vehicle's heartbeat and for each reply (default 5)"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "--wait-timeout",
        type=_positive,
        metavar="S",
        default=d(None),
        help="wall seconds allowed for the whole action to complete (default per command: "
        "takeoff 60, goto 90, land 90, contact 120, mission run 600, track 10x duration + 30)"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "--no-wait",
        action="store_true",
        default=d(False),
        help="return after the vehicle's ACK instead of waiting for completion"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "--json",
        action="store_true",
        default=d(False),
        help="machine-readable output: one JSON result object on stdout, JSON progress on stderr"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        default=d(None),
        help="MAVLink 2 signing key: 32 raw bytes or 64 hex characters (same file as start_sitl.sh)"
        if not suppress
        else argparse.SUPPRESS,
    )
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=d(False),
        help="debug logging on stderr" if not suppress else argparse.SUPPRESS,
    )


def _positive(s: str) -> float:
    v = _finite(s)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{s!r} must be > 0")
    return v


def _nonneg(s: str) -> float:
    v = _finite(s)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{s!r} must be >= 0")
    return v


def _finite(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{s!r} is not a finite number")
    return v


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Wraps plain paragraphs of descriptions to the terminal; keeps indented blocks (exit codes) as written."""

    def _fill_text(self, text, width, indent):
        out = []
        for para in text.split("\n\n"):
            if any(ln.startswith(" ") for ln in para.splitlines()[1:]) or para.startswith("exit codes"):
                out.append(para)
            else:
                out.append(textwrap.fill(" ".join(para.split()), width, initial_indent=indent,
                                         subsequent_indent=indent))
        return "\n\n".join(out)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ground",
        description="Ground station for the aerial-manipulator SITL: fly the vehicle over MAVLink from the "
        "terminal or from scripts. Each command waits until the vehicle has done it or failed.",
        epilog=FRAMES_HELP + "\n" + EXIT_CODES_HELP,
        formatter_class=_Formatter,
    )
    _common_options(parser, suppress=False)
    common = argparse.ArgumentParser(add_help=False)
    _common_options(common, suppress=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name, help_, desc=None, **kw):
        return sub.add_parser(
            name,
            help=help_,
            description=desc or help_,
            parents=[common],
            formatter_class=_Formatter,
            epilog=EXIT_CODES_HELP,
            **kw,
        )

    add(
        "status",
        "one snapshot: mode, armed, landed state, position (local NED m), attitude (deg), battery, "
        "contact force and target (N), observer estimates, active failsafes",
    )
    p = add("watch", "live status, refreshing in place on a terminal (one JSON line per update with --json)")
    p.add_argument("--rate", type=_positive, default=2.0, metavar="HZ", help="updates per second (default 2)")
    p.add_argument("--count", type=int, metavar="N", help="stop after N updates")
    p.add_argument("--duration", type=_positive, metavar="S", help="stop after S wall seconds")

    add("arm", "arm the vehicle (pre-arm check failures are printed with the vehicle's reason)")
    p = add("disarm", "disarm the vehicle")
    p.add_argument("--force", action="store_true", help="force disarm even in flight (param2 = 21196)")
    p = add(
        "takeoff",
        "take off to ALT_M metres above home and wait until there",
        "Take off to ALT_M metres above home (MAV_CMD_NAV_TAKEOFF; param7 is sent as home AMSL + ALT_M, "
        "as PX4 reads it) and wait until the vehicle holds that altitude.",
    )
    p.add_argument("alt_m", type=_positive, metavar="ALT_M", help="altitude above home, metres")
    p.add_argument(
        "--tolerance", type=_positive, default=0.2, metavar="M", help="altitude tolerance (default 0.2 m)"
    )
    add("land", "land here and wait until the vehicle reports ON_GROUND (EXTENDED_SYS_STATE)")
    p = add(
        "goto",
        "fly to local NED position N E D (metres) and hold it there",
        "Fly to the local NED position (N, E, D) in metres and hold there (MAV_CMD_DO_REPOSITION with the "
        "position converted to latitude/longitude/AMSL from the vehicle's origin; the vehicle holds the "
        "target itself in AUTO.LOITER). Waits until within --tolerance and slower than 0.2 m/s. Note: D is "
        "down, so 2 m above the origin is D = -2.",
    )
    p.add_argument("n", type=_finite, metavar="N", help="north, metres (local NED)")
    p.add_argument("e", type=_finite, metavar="E", help="east, metres (local NED)")
    p.add_argument("d", type=_finite, metavar="D", help="down, metres (local NED; negative is up)")
    p.add_argument(
        "--tolerance", type=_positive, default=0.1, metavar="M", help="position tolerance (default 0.1 m)"
    )
    p.add_argument(
        "--yaw", type=_finite, metavar="DEG", help="heading, degrees from north, clockwise (default: keep)"
    )
    p.add_argument("--speed", type=_positive, metavar="M/S", help="ground speed (default: the vehicle's)")
    p = add(
        "mode",
        "switch flight mode (PX4 names, case-insensitive)",
        "Switch flight mode (MAV_CMD_DO_SET_MODE with PX4 custom modes) and wait for the heartbeat to show "
        "it. Names: "
        + ", ".join(status.MODES)
        + "; aliases: "
        + ", ".join(f"{a.lower()}={c}" for a, c in sorted(status.ALIASES.items()))
        + ".",
    )
    p.add_argument("name", metavar="NAME", help="mode name, e.g. POSCTL, AUTO.LOITER (hold), CONTACT")

    p = add(
        "track",
        "fly an on-board trajectory (spiral, circle, line, figure-eight) for a duration",
        "Fly a trajectory generated on board at 1 kHz (MAV_CMD_AM_TRAJECTORY), starting at the current "
        "position, and wait for its duration on the vehicle's clock.",
    )
    tsub = p.add_subparsers(dest="shape", metavar="SHAPE", required=True)

    def tadd(name, help_):
        return tsub.add_parser(
            name, help=help_, description=help_, parents=[common], formatter_class=_Formatter
        )

    t = tadd("spiral", "the paper's spiral: x = r sin(w t), y = r cos(w t), climbing at a rate")
    t.add_argument("--radius", type=_positive, default=1.0, metavar="M", help="radius, metres (default 1)")
    t.add_argument(
        "--rate", type=_finite, default=0.5, metavar="RAD/S", help="angular rate, rad/s (default 0.5)"
    )
    t.add_argument(
        "--climb",
        type=_finite,
        default=0.1,
        metavar="M/S",
        help="vertical rate, m/s, positive up (default 0.1)",
    )
    t.add_argument("--duration", type=_positive, default=20.0, metavar="S", help="duration, s (default 20)")
    t = tadd("circle", "horizontal circle at the current altitude")
    t.add_argument("--radius", type=_positive, default=1.0, metavar="M", help="radius, metres (default 1)")
    t.add_argument(
        "--rate", type=_finite, default=0.5, metavar="RAD/S", help="angular rate, rad/s (default 0.5)"
    )
    t.add_argument("--duration", type=_positive, default=20.0, metavar="S", help="duration, s (default 20)")
    t = tadd("line", "straight line at constant speed and altitude")
    t.add_argument("--length", type=_positive, default=2.0, metavar="M", help="length, metres (default 2)")
    t.add_argument("--speed", type=_positive, default=0.5, metavar="M/S", help="speed, m/s (default 0.5)")
    t.add_argument(
        "--heading",
        type=_finite,
        default=0.0,
        metavar="DEG",
        help="direction, degrees from north clockwise (NED yaw; default 0 = north)",
    )
    t.add_argument("--duration", type=_positive, metavar="S", help="duration, s (default length / speed)")
    t = tadd("figure8", "horizontal figure-eight centred here: x = a sin(w t), y = (a/2) sin(2 w t)")
    t.add_argument("--half-width", type=_positive, default=2.0, metavar="M", help="half width a, m (default 2)")
    t.add_argument("--rate", type=_finite, default=0.0, metavar="RAD/S", help="angular rate w, rad/s")
    t.add_argument("--peak-acc", type=_nonneg, default=0.0, metavar="M/S2",
                   help="peak acceleration, m/s^2 (instead of --rate: the vehicle picks w; at most MPC_ACC_HOR)")
    t.add_argument("--duration", type=_positive, default=60.0, metavar="S", help="duration, s (default 60)")

    p = add(
        "force",
        "set the contact-force target (N); in contact, wait until the force settles",
        "Set the end-effector contact-force target (MAV_CMD_AM_SET_FORCE_TARGET), normal force in newtons, "
        "and wait until CONTACT_STATUS shows it; while in contact, also until the measured force stays "
        "within --settle-tolerance for 0.5 s.",
    )
    p.add_argument("force_n", type=_nonneg, metavar="N", help="normal force target, newtons (>= 0)")
    p.add_argument(
        "--settle-tolerance",
        type=_positive,
        default=0.2,
        metavar="N",
        help="settled when |measured - target| <= this, newtons (default 0.2)",
    )

    p = add(
        "contact",
        "contact task: approach the surface, engage at a force, slide, retract",
        "The contact task (MAV_CMD_AM_CONTACT_TASK): the vehicle approaches the surface below (or the plane "
        "set by `contact plane` or --normal/--point: a wall, a ceiling, an incline), engages at the force "
        "target, slides along a direction for a distance holding the force, and retracts.",
    )
    csub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    c = csub.add_parser(
        "task",
        help="approach, engage, slide, retract (waits for state DONE)",
        description="Approach, engage at --force, slide by (--north, --east) metres or "
        "--distance along --direction, then retract (unless --stay). Waits until the "
        "vehicle's contact state is DONE (with --stay: the slide covered).",
        parents=[common],
        formatter_class=_Formatter,
    )
    c.add_argument(
        "--force",
        type=_nonneg,
        metavar="N",
        help="force target while engaged, newtons (default: the vehicle's current target)",
    )
    c.add_argument("--north", type=_finite, default=0.0, metavar="M", help="slide, north component, metres")
    c.add_argument("--east", type=_finite, default=0.0, metavar="M", help="slide, east component, metres")
    c.add_argument(
        "--direction",
        type=_finite,
        metavar="DEG",
        help="slide direction, degrees from north clockwise (with --distance, instead of --north/--east)",
    )
    c.add_argument("--distance", type=_nonneg, metavar="M", help="slide distance, metres (with --direction)")
    c.add_argument(
        "--speed",
        type=_nonneg,
        default=0.0,
        metavar="M/S",
        help="slide speed, m/s (default 0: the vehicle's AM_SLIDE_SPEED)",
    )
    c.add_argument("--stay", action="store_true", help="stay in contact after the slide (no retract)")
    _plane_args(c, "the plane of this task (sent first, MAV_CMD_AM_SET_CONTACT_PLANE; default: the plane in "
                   "force, else the surface below)")  # fmt: skip
    c = csub.add_parser(
        "plane",
        help="set (or --clear) the contact plane of the next tasks: a wall, a ceiling, an incline",
        description="Set the plane of the next contact tasks (MAV_CMD_AM_SET_CONTACT_PLANE): its outward "
        "normal (towards the vehicle) and a point on it where the tip is to touch, local NED. A task then "
        "approaches along the normal, turns so that the arm's plane contains it, pushes into the plane and "
        "slides along it. The vehicle refuses a plane the arm cannot push into (joint limits, reach, the "
        "ground) and a task whose force it cannot hold (tilt, rotor thrust), with the reason. --clear: "
        "tasks approach the surface below again.",
        parents=[common],
        formatter_class=_Formatter,
    )
    _plane_args(c, "the plane")
    c.add_argument("--clear", action="store_true", help="clear the plane (tasks approach the surface below)")
    c = csub.add_parser(
        "engage",
        help="approach and engage at a force, stay in contact",
        description="Approach the surface below and engage at --force newtons; waits until the "
        "measured force is within 0.2 N of the target for 0.5 s.",
        parents=[common],
        formatter_class=_Formatter,
    )
    c.add_argument(
        "--force", type=_nonneg, metavar="N", help="force target, newtons (default: current target)"
    )
    _plane_args(c, "the plane of this task (sent first)")
    csub.add_parser(
        "retract",
        help="leave contact now and climb to the approach height",
        description="Leave contact now (MAV_CMD_AM_CONTACT_RETRACT); waits until out of contact.",
        parents=[common],
        formatter_class=_Formatter,
    )

    p = add(
        "mission",
        "mission files (QGC .plan JSON or QGC WPL 110) to and from the vehicle",
        "Mission protocol (MISSION_ITEM_INT, retries, timeouts). Files: QGroundControl .plan JSON or "
        "'QGC WPL 110' text (its seq 0 line is the home position and is not uploaded); private items "
        "(39100 force target, 39101 contact task, 39102 trajectory) included. Local-frame items "
        "(MAV_FRAME_LOCAL_NED = 1) are NED metres.",
    )
    msub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    m = msub.add_parser("upload", help="upload FILE", parents=[common], formatter_class=_Formatter)
    m.add_argument("file", metavar="FILE", help=".plan or .waypoints file")
    m = msub.add_parser(
        "download",
        help="download the vehicle's mission into FILE (.plan by name, else WPL)",
        parents=[common],
        formatter_class=_Formatter,
    )
    m.add_argument("file", metavar="FILE", help="output file; .plan writes JSON, anything else QGC WPL 110")
    m = msub.add_parser(
        "start",
        help="start the uploaded mission (waits for AUTO.MISSION)",
        parents=[common],
        formatter_class=_Formatter,
    )
    m.add_argument("--arm", action="store_true", help="arm first if disarmed")
    m.add_argument("--from", dest="first", type=int, default=0, metavar="SEQ", help="first item (default 0)")
    msub.add_parser("clear", help="clear the vehicle's mission", parents=[common], formatter_class=_Formatter)
    m = msub.add_parser(
        "run",
        help="upload FILE, start it and wait for the last MISSION_ITEM_REACHED",
        parents=[common],
        formatter_class=_Formatter,
    )
    m.add_argument("file", metavar="FILE", help=".plan or .waypoints file")
    m.add_argument("--arm", action="store_true", help="arm first if disarmed")

    p = add("param", "flight-stack parameters (list, get, set, load, save; NAME VALUE files)")
    psub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    q = psub.add_parser(
        "list", help="all parameters as NAME VALUE lines", parents=[common], formatter_class=_Formatter
    )
    q.add_argument("pattern", nargs="?", metavar="PATTERN", help="only names matching (substring or glob)")
    q = psub.add_parser("get", help="read one parameter", parents=[common], formatter_class=_Formatter)
    q.add_argument("name", metavar="NAME")
    q = psub.add_parser(
        "set", help="set one parameter and read it back", parents=[common], formatter_class=_Formatter
    )
    q.add_argument("name", metavar="NAME")
    q.add_argument("value", type=_finite, metavar="VALUE", help="in the parameter's unit (see param list)")
    q = psub.add_parser(
        "load",
        help="set every parameter of a NAME VALUE file (unknown names: nothing is set)",
        parents=[common],
        formatter_class=_Formatter,
    )
    q.add_argument(
        "file", metavar="FILE", help="MAVProxy NAME VALUE or QGC sysid compid NAME VALUE type lines"
    )
    q = psub.add_parser(
        "save",
        help="write every parameter to a NAME VALUE file",
        parents=[common],
        formatter_class=_Formatter,
    )
    q.add_argument("file", metavar="FILE")

    _add_log_parser(sub)
    from ground.campaign.cli import add_campaign_parser  # noqa: PLC0415 - campaigns (ground/campaign/)

    add_campaign_parser(sub)
    from ground.view.cli import add_view_parser  # noqa: PLC0415 - the 3-D view (issue 20)

    add_view_parser(sub, parents=[common])
    return parser


def _add_log_parser(sub) -> None:
    try:
        from ground.logs.cli import add_log_parser  # noqa: PLC0415 - owned by the log-analysis work
    except ImportError:
        p = sub.add_parser("log", help="log analysis (analyze, plot, report): not available in this checkout")
        p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(func=None)
        return
    add_log_parser(sub)


# --- output -------------------------------------------------------------------------------------------------
class Reporter:
    """Progress on stderr (text or JSON lines), rate-limited per phase; STATUSTEXT from the vehicle too."""

    SEVERITIES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")

    def __init__(self, command: str, as_json: bool):
        self.command = command
        self.json = as_json
        self._last: tuple[str, float] = ("", 0.0)

    def progress(self, phase: str, **data) -> None:
        now = time.monotonic()
        if phase == self._last[0] and now - self._last[1] < 0.9 and phase not in ("item", "reached"):
            return
        self._last = (phase, now)
        if self.json:
            print(
                json.dumps({"event": "progress", "command": self.command, "phase": phase, **data}),
                file=sys.stderr,
                flush=True,
            )
        else:
            extra = " ".join(f"{k}={v}" for k, v in data.items())
            print(
                f"ground {self.command}: {phase}" + (f" {extra}" if extra else ""),
                file=sys.stderr,
                flush=True,
            )

    def statustext(self, severity: int, text: str) -> None:
        sev = self.SEVERITIES[severity] if 0 <= severity < len(self.SEVERITIES) else str(severity)
        if self.json:
            print(
                json.dumps({"event": "statustext", "severity": sev, "text": text}),
                file=sys.stderr,
                flush=True,
            )
        else:
            print(f"vehicle [{sev}] {text}", file=sys.stderr, flush=True)


def emit(args, command: str, result: Result, text: str | None = None) -> int:
    code = result.outcome.value
    if result.data.pop("_silent", False) and code == 0:
        return code
    if getattr(args, "json", False):
        obj = {
            "ok": code == 0,
            "outcome": result.outcome.name.lower(),
            "exit_code": code,
            "command": command,
            "message": result.message,
        }
        obj.update(result.data)
        print(json.dumps(obj), flush=True)
    elif code == 0:
        print(text if text is not None else result.message, flush=True)
    if code != 0:
        print(
            f"ground {command}: {result.outcome.name.lower().replace('_', ' ')}: {result.message}",
            file=sys.stderr,
            flush=True,
        )
    return code


# --- what the vehicle is still doing -------------------------------------------------------------------------
# Modes in which the vehicle goes on acting by itself after the command that started it returned.
_ACTING = {
    "AUTO.TAKEOFF": "climbing to the takeoff altitude",
    "AUTO.MISSION": "flying the mission",
    "AUTO.RTL": "returning home",
    "AUTO.LAND": "landing",
    "CONTACT": "running the contact task",
    "AUTO.TRAJECTORY": "flying the trajectory",
    "OFFBOARD": "following offboard setpoints (it holds when they stop)",
}
_CONTACT_DOING = {"APPROACH": "approaching the surface", "ENGAGE": "pressing on the surface",
                  "SLIDE": "sliding along the surface", "RETRACT": "retracting from the surface"}


def still_doing(vehicle: Vehicle) -> str | None:
    """After an interrupted or timed-out command: what the armed vehicle keeps doing by itself and how to stop
    it, from its newest telemetry (heard for up to 0.3 s more); None when it is disarmed or merely holding."""
    if vehicle is None or vehicle.heartbeat is None:
        return None
    with contextlib.suppress(Exception):  # a dead link: say what the last telemetry said
        vehicle.run_for(0.3)
    if not vehicle.armed:
        return None
    mode = status.heartbeat_mode(vehicle.heartbeat)
    doing = _ACTING.get(mode or "")
    cs = vehicle.latest.get("CONTACT_STATUS")
    if cs is not None:
        state = status.CONTACT_STATES.get(cs.state, "")
        doing = _CONTACT_DOING.get(state, doing)
    lp = vehicle.latest.get("LOCAL_POSITION_NED")
    pt = vehicle.latest.get("POSITION_TARGET_LOCAL_NED")
    if doing is None and lp is not None and pt is not None:
        away = math.dist((lp.x, lp.y, lp.z), (pt.x, pt.y, pt.z))
        if math.isfinite(away) and away > 0.3:
            doing = f"flying to its target, {away:.1f} m away"
    if doing is None and lp is not None and math.hypot(lp.vx, lp.vy, lp.vz) > 0.2:
        toward = " to its target" if mode in ("AUTO.LOITER", "POSCTL") else ""
        doing = f"flying{toward} at {math.hypot(lp.vx, lp.vy, lp.vz):.1f} m/s"
    if doing is None:
        return None
    stop = "`ground contact retract` (or `ground mode hold`)" if mode == "CONTACT" else "`ground mode hold`"
    return f"the vehicle is still {doing} in {mode}; stop it with {stop}, or `ground land`"


# --- main ---------------------------------------------------------------------------------------------------
def _command_label(args) -> str:
    parts = [args.command]
    for attr in ("shape", "action"):
        if getattr(args, attr, None):
            parts.append(getattr(args, attr))
    return " ".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(name)s: %(message)s",
        stream=sys.stderr,
    )
    if args.command == "campaign":
        return int(args.campaign_func(args))
    label = _command_label(args)
    if args.command == "view":  # the live 3-D view: its own link and server (ground/view/cli.py)
        return int(args.func(args) or 0)
    if args.command == "log":
        func = getattr(args, "func", None)
        if func is None:
            return emit(
                args, label, Result(Outcome.FAILED, "log analysis (ground/logs/cli.py) is not available")
            )
        rc = func(args)
        return int(rc or 0)
    try:
        prepared = _prepare(args)
    except CommandError as e:
        return emit(args, label, Result(e.outcome, e.message, e.data))
    rep = Reporter(label, args.json)
    vehicle = None
    try:
        key = None
        if args.signing_key:
            try:
                key = load_signing_key(args.signing_key)
            except (OSError, ValueError) as e:
                return emit(args, label, Result(Outcome.BAD_FILE, f"signing key: {e}"))
        try:
            transport = open_transport(args.connect, args.timeout)
        except LinkError as e:
            transport, err = None, e
            shared = shared_api_route(args.connect) if "in use" in str(e) else None
            if shared is not None:
                # another ground command holds the API port: talk to the vehicle's API-side port instead
                # (udpout to 14580+N; the vehicle answers every client that talks to it there)
                rep.progress("connect", note=f"{args.connect} is in use by another client; using {shared}")
                with contextlib.suppress(LinkError):
                    transport = open_transport(shared, args.timeout)
                    args.connect = shared
        if transport is None:
            return emit(
                args,
                label,
                Result(Outcome.NO_CONNECTION if err.kind == "no_connection" else Outcome.BAD_ARGS, str(err)),
            )
        vehicle = Vehicle(transport, target_sysid=args.sysid, signing_key=key, on_statustext=rep.statustext)
        try:
            vehicle.connect(args.timeout, args.connect)
        except LinkError as e:
            return emit(args, label, Result(Outcome.NO_CONNECTION, str(e)))
        ctx = Context(
            vehicle,
            reply_timeout_s=args.timeout,
            wait_timeout_s=args.wait_timeout,
            progress=rep.progress,
            no_wait=args.no_wait,
        )
        try:
            result, text = _run(args, ctx, prepared, rep)
        except CommandError as e:
            result, text = Result(e.outcome, e.message, e.data), None
        if result.outcome in (Outcome.TIMEOUT, Outcome.FAILED) and args.command not in ("param", "watch", "status"):
            _note_still_doing(args, result, vehicle)
        return emit(args, label, result, text)
    except KeyboardInterrupt:
        if args.command == "watch":
            return 0
        result = Result(Outcome.INTERRUPTED, "Ctrl-C")
        if args.command not in ("param", "status"):
            _note_still_doing(args, result, vehicle)
        return emit(args, label, result)
    finally:
        if vehicle is not None:
            vehicle.close()


def _note_still_doing(args, result: Result, vehicle) -> None:
    try:
        note = still_doing(vehicle)
    except KeyboardInterrupt:  # a second Ctrl-C: leave now
        note = None
    if note:
        result.message = f"{result.message}; {note}"
        result.data["still_doing"] = note


def _prepare(args):
    """Everything checkable before connecting: files parse, names are known. CommandError otherwise."""
    if args.command == "mode" and status.mode_lookup(args.name) is None:
        near = did_you_mean(args.name, [*status.MODES, *status.ALIASES])
        raise CommandError(Outcome.BAD_ARGS, f"unknown mode {args.name!r}{near}; known: {', '.join(status.MODES)}")
    if args.command == "mission" and args.action in ("upload", "run"):
        try:
            mission = missionfiles.load(args.file)
        except missionfiles.MissionFileError as e:
            raise CommandError(Outcome.BAD_FILE, f"{e} (nothing uploaded)") from None
        if args.action == "run" and not mission.items:
            raise CommandError(Outcome.BAD_FILE, f"{args.file}: the mission has no items (nothing uploaded)")
        return mission
    if args.command == "param" and args.action == "load":
        try:
            with open(args.file, encoding="utf-8") as f:
                text = f.read()
            return commands.parse_param_file(text, args.file)
        except (OSError, UnicodeDecodeError) as e:
            raise CommandError(Outcome.BAD_FILE, f"{args.file}: cannot read: {e}") from None
        except commands.ParamFileError as e:
            raise CommandError(Outcome.BAD_FILE, f"{e} (nothing set)") from None
    if args.command == "contact" and args.action in ("task", "engage", "plane"):
        if getattr(args, "clear", False) and args.normal is not None:
            raise CommandError(Outcome.BAD_ARGS, "give either --clear or --normal/--point")
        if (args.normal is None) != (args.point is None) or (args.action == "plane" and args.normal is None
                                                             and not args.clear):  # fmt: skip
            raise CommandError(Outcome.BAD_ARGS, "--normal and --point go together")
        if args.normal is not None and math.hypot(*args.normal) < 1e-6:
            raise CommandError(Outcome.BAD_ARGS, "--normal must not be (0, 0, 0)")
    if args.command == "contact" and args.action == "task":
        if (args.direction is None) != (args.distance is None):
            raise CommandError(Outcome.BAD_ARGS, "--direction and --distance go together")
        if args.direction is not None and (args.north or args.east):
            raise CommandError(Outcome.BAD_ARGS, "give either --north/--east or --direction/--distance")
    return None


def _plane_args(c, what: str) -> None:
    c.add_argument("--normal", type=_finite, nargs=3, metavar=("N", "E", "D"),
                   help=f"{what}: outward normal (towards the vehicle), local NED, unit-less (normalised on "
                        "board); e.g. -1 0 0 for a wall to the north, 0 0 -1 for a floor")  # fmt: skip
    c.add_argument("--point", type=_finite, nargs=3, metavar=("N", "E", "D"),
                   help=f"{what}: the point of the plane the tip touches, local NED, metres")  # fmt: skip


def _run(args, ctx: Context, prepared, rep: Reporter) -> tuple[Result, str | None]:
    cmd = args.command
    if cmd == "status":
        snap = commands.collect_status(ctx)
        return commands.ok("status", **snap), status.format_text(snap)
    if cmd == "watch":
        return _watch(args, ctx), None
    if cmd == "arm":
        return commands.arm(ctx), None
    if cmd == "disarm":
        return commands.disarm(ctx, force=args.force), None
    if cmd == "takeoff":
        return commands.takeoff(ctx, args.alt_m, args.tolerance), None
    if cmd == "land":
        return commands.land(ctx), None
    if cmd == "goto":
        return commands.goto(ctx, args.n, args.e, args.d, args.tolerance, args.yaw, args.speed), None
    if cmd == "mode":
        return commands.set_mode(ctx, args.name), None
    if cmd == "track":
        if args.shape == "spiral":
            r = commands.track(ctx, "spiral", args.radius, args.rate, args.climb, args.duration)
        elif args.shape == "circle":
            r = commands.track(ctx, "circle", args.radius, args.rate, 0.0, args.duration)
        elif args.shape == "figure8":
            if (args.rate == 0.0) == (args.peak_acc == 0.0):
                raise CommandError(Outcome.BAD_ARGS, "give one of --rate and --peak-acc")
            r = commands.track(ctx, "figure8", args.half_width, args.rate, args.peak_acc, args.duration)
        else:
            duration = args.duration if args.duration is not None else args.length / args.speed
            r = commands.track(ctx, "line", args.length, args.speed, math.radians(args.heading), duration)
        return r, None
    if cmd == "force":
        return commands.set_force(ctx, args.force_n, args.settle_tolerance), None
    if cmd == "contact":
        if args.action == "retract":
            return commands.contact_retract(ctx), None
        if args.action == "plane":
            return commands.set_contact_plane(ctx, None if args.clear else args.normal, args.point), None
        if args.normal is not None:
            commands.set_contact_plane(ctx, args.normal, args.point)
        if args.action == "engage":
            return commands.contact_task(
                ctx, args.force, 0.0, 0.0, 0.0, retract=False, engage_only=True
            ), None
        north, east = args.north, args.east
        if args.direction is not None:
            north = args.distance * math.cos(math.radians(args.direction))
            east = args.distance * math.sin(math.radians(args.direction))
        return commands.contact_task(ctx, args.force, north, east, args.speed, retract=not args.stay), None
    if cmd == "mission":
        return _mission(args, ctx, prepared), None
    if cmd == "param":
        return _param(args, ctx, prepared)
    raise CommandError(Outcome.BAD_ARGS, f"unknown command {cmd!r}")


def _mission(args, ctx: Context, mission: missionfiles.Mission | None) -> Result:
    a = args.action
    if a == "upload":
        return commands.mission_upload(ctx, mission.items)
    if a == "run":
        return commands.mission_run(ctx, mission.items, do_arm=args.arm)
    if a == "clear":
        return commands.mission_clear(ctx)
    if a == "start":
        return commands.mission_start(ctx, args.first, do_arm=args.arm)
    items = commands.mission_download(ctx)
    home = None
    hp = ctx.vehicle.latest.get("HOME_POSITION") or commands.request_message(
        ctx, commands.dialect.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION", 1.0
    )
    if hp is not None:
        home = (hp.latitude * 1e-7, hp.longitude * 1e-7, hp.altitude * 1e-3)
    try:
        missionfiles.save(missionfiles.Mission(items, home), args.file)
    except OSError as e:
        raise CommandError(Outcome.BAD_FILE, f"{args.file}: cannot write: {e}") from None
    return commands.ok(
        f"downloaded {len(items)} items into {args.file}",
        count=len(items),
        items=[it.to_json() for it in items],
    )


def _param(args, ctx: Context, prepared) -> tuple[Result, str | None]:
    a = args.action
    codec = commands.param_codec(ctx)
    if a == "get":
        p = commands.param_get(ctx, args.name, codec)
        return commands.ok(
            f"{p.name} {commands.fmt_value(p.value, p.ptype)}", name=p.name, value=p.value
        ), f"{p.name} {commands.fmt_value(p.value, p.ptype)}"
    if a == "set":
        p = commands.param_set(ctx, args.name, args.value, codec)
        return commands.ok(
            f"{p.name} {commands.fmt_value(p.value, p.ptype)}", name=p.name, value=p.value
        ), None
    params = commands.param_fetch_all(ctx, codec)
    if a == "list":
        sel = commands.param_filter(params, args.pattern)
        text = "\n".join(f"{p.name:<16} {commands.fmt_value(p.value, p.ptype)}" for p in sel.values())
        return commands.ok(
            f"{len(sel)} parameters", count=len(sel), params={k: p.value for k, p in sel.items()}
        ), text
    if a == "save":
        try:
            with open(args.file, "w", encoding="utf-8") as f:
                f.write(commands.format_param_file(params))
        except OSError as e:
            raise CommandError(Outcome.BAD_FILE, f"{args.file}: cannot write: {e}") from None
        return commands.ok(f"saved {len(params)} parameters to {args.file}", count=len(params)), None
    # load: every name must exist before anything is set
    unknown = [(ln, n) for ln, n, _v in prepared if n not in params]
    if unknown:
        ln, n = unknown[0]
        raise CommandError(
            Outcome.BAD_FILE,
            f"{args.file}: line {ln}: the vehicle has no parameter {n}{did_you_mean(n, params)} "
            f"({len(unknown)} unknown; nothing set)",
            {"unknown": [n for _l, n in unknown]},
        )
    changed, failed = [], []
    for _ln, name, value in prepared:
        cur = params[name]
        if commands._same(cur.value, value, cur.ptype):
            continue
        try:
            commands.param_set(ctx, name, value, codec, current=cur)
            changed.append(name)
        except CommandError as e:
            failed.append({"name": name, "reason": e.message})
            ctx.progress("refused", name=name, reason=e.message)
    if failed:
        raise CommandError(
            Outcome.DENIED,
            f"{len(failed)} of {len(prepared)} parameters refused: {failed[0]['reason']}",
            {"changed": changed, "failed": failed},
        )
    return commands.ok(f"loaded {len(prepared)} parameters ({len(changed)} changed)", changed=changed), None


def _watch(args, ctx: Context) -> Result:
    v = ctx.vehicle
    tty = sys.stdout.isatty() and not args.json
    period = 1.0 / args.rate
    t0 = time.monotonic()
    n = 0
    last_rx = t0
    next_t = t0
    while True:
        now = time.monotonic()
        if args.duration is not None and now - t0 >= args.duration:
            break
        if args.count is not None and n >= args.count:
            break
        if v.pump(0.05):
            last_rx = time.monotonic()
        elif time.monotonic() - last_rx > ctx.reply_timeout_s:
            raise CommandError(
                Outcome.NO_CONNECTION,
                f"lost the vehicle: nothing received for {ctx.reply_timeout_s:g} s",
                {"updates": n},
            )
        if time.monotonic() < next_t:
            continue
        next_t += period
        snap = status.snapshot(v.latest, v.target_sysid, v.statustexts_since(time.monotonic() - 10.0))
        n += 1
        if args.json:
            print(json.dumps({"event": "status", **snap}), flush=True)
        elif tty:
            sys.stdout.write("\x1b[H\x1b[2J" + status.format_text(snap) + "\n")
            sys.stdout.flush()
        else:
            print(status.format_text(snap) + "\n", flush=True)
    res = commands.ok(f"{n} updates", updates=n)
    if args.json:  # the status lines already went to stdout; the summary goes to stderr
        print(json.dumps({"event": "done", "updates": n}), file=sys.stderr, flush=True)
    return Result(Outcome.OK, res.message, {"_silent": True})


if __name__ == "__main__":
    sys.exit(main())
