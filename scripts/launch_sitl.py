#!/usr/bin/env python3
"""Start the simulator (`sitl`) and the flight stack (`flightstack`) as two processes and supervise them.

Called by scripts/start_sitl.sh (which first creates or reuses the virtual environment). It prints the
connection strings, writes the run folder (sim.tlog by the simulator, gcs.tlog by the flight stack,
run.json here), and stops both processes on Ctrl-C, on SIGTERM, or as soon as one of them exits, printing
why. Exit status (protocol/exitcodes.py, the scheme of every command): 0 when the run completed (its
--duration or scenario ended), 1 when a process failed, 2 on bad arguments (unknown option, parameter name or
simulator key, with a "did you mean"; an instance whose ports are in use), 130 on Ctrl-C, 143 on SIGTERM.
Arguments, parameters and the simulator configuration are checked before anything starts: on a bad one no
banner is printed, no log folder made, no process started.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import platform
import signal
import socket
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocol import ids  # noqa: E402
from protocol.exitcodes import ExitCode  # noqa: E402

# The contact scenarios of issue 22: a mission (ground/missions/) flown from time 0 with its world (the contact
# plane of the simulator, --sim-set) and parameters; options given after them (--sim-set, --param, --duration)
# override them. (mission, sim-sets, params, duration s)
MISSION_SCENARIOS = {
    # a vertical wall 1 m north of home (outward normal -x, south): approach, hold 5 N 10 s, slide 1 m east, retract;
    # a smooth wall (mu 0.1): at the spec's 0.3 the slide's friction asks more yaw torque than the rotors have
    # (0.375 N m, refused before the approach: README, contact on any plane)
    "wall-push": ("ground/missions/wall_push.plan",
                  ["contact.plane_point_w_m=[1.0, 0.0, 0.0]", "contact.plane_normal_w=[-1.0, 0.0, 0.0]",
                   "contact.friction_coeff=0.1"],
                  ["AM_ENGAGE_T=10", "AM_ENGAGE_TOUT=30", "AM_FRICTION=0.1"], 50.0),
    # a plane inclined 30 deg, rising toward the north through (1.5, 0, 0.3) m NWU (0.57 m below home): the same task
    "incline-push": ("ground/missions/incline_push.plan",
                     ["contact.plane_point_w_m=[1.5, 0.0, 0.3]", "contact.plane_normal_w=[-0.5, 0.0, 0.8660254]"],
                     ["AM_ENGAGE_T=10", "AM_ENGAGE_TOUT=30"], 60.0),
    # issue 22's aggressive flight: a figure-eight of half width 2 m at MPC_ACC_HOR (3 m/s^2) peak for 60 s, 2 m up
    "figure-eight": ("ground/missions/figure_eight.plan", [], [], 80.0),
}  # fmt: skip
SCENARIOS = ("hover", "paper-sim1", "paper-sim2", "paper-sim3", *MISSION_SCENARIOS)


def apply_mission_scenario(args: argparse.Namespace) -> None:
    """A contact scenario (MISSION_SCENARIOS) becomes its mission, simulator sets, parameters and duration;
    `args.scenario` is then None for the processes and `args.scenario_name` keeps the name for run.json."""
    args.scenario_name = args.scenario
    if args.scenario not in MISSION_SCENARIOS:
        return
    mission, sim_sets, params, duration = MISSION_SCENARIOS[args.scenario]
    args.mission = str(ROOT / mission)
    args.sim_set = [*sim_sets, *(args.sim_set or [])]
    args.param = [*params, *(args.param or [])]
    if args.duration is None:
        args.duration = duration
    args.scenario = None


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="start_sitl.sh",
        description="Run the aerial-manipulator SITL: the simulator and the flight stack in lockstep at 1 kHz.",
        epilog="Ground stations: QGroundControl / MAVProxy listen on UDP 14550 (every instance), MAVSDK and the "
        "ground CLI on the API port 14540+N (N < 10, as PX4), 14800+N (N >= 10, clear of 14550). "
        "Exit status: 0 completed, 1 a process failed, 2 bad arguments (nothing started), 130 interrupted, "
        "143 terminated.",
    )
    ap.add_argument("--instance", type=int, default=0,
                    help=f"instance N in 0..{ids.MAX_INSTANCE}: sim port 4560+N, API port 14540+N (N >= 10: "
                         "14800+N), the GCS port stays 14550; system id N+1 (default 0)")
    ap.add_argument("--speed", type=float, default=1.0,
                    help="simulated seconds per wall second; 0 = as fast as possible (default 1)")
    ap.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    grp = ap.add_mutually_exclusive_group()
    grp.add_argument("--scenario", choices=SCENARIOS, help="a scenario armed and started at simulated time 0")
    grp.add_argument("--mission", metavar="FILE", help="a mission (.plan or QGC WPL 110) flown from time 0")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="end the run after S simulated seconds (default: the scenario's, else run until stopped)")
    ap.add_argument("--log-dir", metavar="DIR", default=None,
                    help="folder of this run's logs (default logs/<date>-<time>-i<N>)")
    ap.add_argument("--sim-link", metavar="URL", default=None,
                    help="sim link: tcp (default, port 4560+N) or zenoh:<key prefix>[?connect=...&listen=...]")
    ap.add_argument("--gcs-url", metavar="URL", action="append", default=None,
                    help="where the vehicle sends its GCS link instead of udpout:127.0.0.1:14550, e.g. "
                         "udpout:192.168.1.20:14550 for a ground station on another host or in a container "
                         "(sent from port 18570+N; udpin:0.0.0.0:PORT to wait for ground stations instead); "
                         "repeatable; the API port link stays")
    ap.add_argument("--signing-key", metavar="FILE", default=None,
                    help="MAVLink 2 signing key for the GCS link: 32 raw bytes or 64 hex characters")
    ap.add_argument("--headless", action="store_true",
                    help="no visualisation (the SITL has none yet; accepted for compatibility)")
    ap.add_argument("--sim-config", metavar="FILE", default=None, help="TOML file of simulator values")
    ap.add_argument("--sim-set", metavar="KEY=VALUE", action="append", default=[],
                    help="one simulator value, e.g. body.mass_kg=2.1 (repeatable)")
    ap.add_argument("--sensors", metavar="NAME", default="ideal",
                    help="sensor profile of sitl/config/sensors/: ideal (default: exact values every step, no "
                         "delay), lab (motion capture, IMU, encoders, tip F/T) or outdoor (GPS, baro, mag, IMU), or "
                         "a .toml file; --sim-set sensors.SECTION.KEY=VALUE changes one of its values, e.g. "
                         "sensors.mocap.latency_s=0.01")
    ap.add_argument("--params", metavar="FILE", default=None, help="flight-stack parameter file (NAME VALUE)")
    ap.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                    help="one flight-stack parameter, e.g. DOB_EN=0 (repeatable)")
    ap.add_argument("--sim-log-rate", type=float, default=1000.0, metavar="HZ",
                    help="steps per simulated second kept in sim.tlog: 1000 (default, every step: about 2.7 GB "
                         "per simulated hour) or a rate whose period is whole ms, e.g. 100 (one step in 10)")
    ap.add_argument("--sim-log-max-mb", type=float, default=None, metavar="MB",
                    help="stop writing sim.tlog (the run goes on) at MB megabytes (default: no limit; a "
                         "warning at every GiB)")
    ap.add_argument("--cpu", default="auto", metavar="auto|none|K",
                    help="run both processes on one CPU: K, or auto (CPU number instance mod the CPUs this "
                         "process may use; nothing on a single-CPU machine), or none (let the kernel place "
                         "them). Lockstep alternates strictly, so one core loses no parallelism and hands "
                         "over in a few us instead of a cross-core wake-up of tens of us (default auto)")
    args = ap.parse_args(argv)
    apply_mission_scenario(args)
    try:
        args.cpu = pick_cpu(args.cpu, args.instance)
    except ValueError as exc:
        ap.error(str(exc))
    if not 0 <= args.instance <= ids.MAX_INSTANCE:
        ap.error(f"--instance must be in 0..{ids.MAX_INSTANCE} (beyond it the ports of instances would collide)")
    if not (args.speed >= 0.0) or args.speed == float("inf"):
        ap.error("--speed must be a finite number >= 0")
    if args.duration is not None and not (0.0 < args.duration < 1e7):
        ap.error("--duration must be a positive number of seconds")
    for f in (args.sim_config, args.params, args.mission, args.signing_key):
        if f is not None and not os.path.isfile(f):
            ap.error(f"no such file: {f}")
    try:
        args.fs_gcs_urls = flightstack_gcs_urls(args.gcs_url, args.instance)
    except ValueError as exc:
        ap.error(str(exc))
    from sitl.__main__ import sim_log_every_us  # noqa: PLC0415

    try:
        sim_log_every_us(args.sim_log_rate)
    except ValueError as exc:
        ap.error(str(exc))
    if args.sim_log_max_mb is not None and not args.sim_log_max_mb > 0:
        ap.error("--sim-log-max-mb must be > 0")
    for problem in (check_config(args), ports_in_use(args.instance, args.sim_link)):
        if problem:
            ap.error(problem)
    return args


LOOPBACK = ("127.0.0.1", "localhost", "::1")


def flightstack_gcs_urls(user_urls: list[str] | None, n: int) -> list[str] | None:
    """The flight stack's --gcs-url list for start_sitl.sh's --gcs-url values (None: its defaults). Each user
    URL replaces the GCS link (to 14550); the API link to 14540+N stays. udpout is sent from 18570+N (bound to
    0.0.0.0 toward another host, so that the reply path works). ValueError naming a URL that is malformed or
    would take a port of this SITL's own scheme."""
    if not user_urls:
        return None
    from flightstack.gcs.endpoint import default_gcs_urls  # noqa: PLC0415
    from protocol.links import LinkError, canonical_url  # noqa: PLC0415

    out = []
    for k, raw in enumerate(user_urls):
        try:
            url = canonical_url(raw)
        except LinkError as exc:
            raise ValueError(f"--gcs-url: {exc}") from None
        scheme, _, rest = url.partition(":")
        if scheme not in ("udpout", "udpin") and scheme != "zenoh":
            raise ValueError(f"--gcs-url {raw!r}: the GCS link is udpout:HOST:PORT, udpin:HOST:PORT or zenoh:PREFIX")
        if scheme != "zenoh":
            host, _, port_s = rest.partition("?")[0].rpartition(":")
            port = int(port_s)
            owner = ids.port_owner(port)
            own = scheme == "udpin" or host in LOOPBACK
            if own and owner is not None and not (scheme == "udpout" and port == ids.GCS_PORT):
                raise ValueError(f"--gcs-url {raw!r}: port {port} is {owner}; choose a port outside the SITL's "
                                 f"scheme (see --instance)")
            if scheme == "udpout" and "bind=" not in url:
                bind = "127.0.0.1" if host in LOOPBACK else "0.0.0.0"
                # several GCS URLs: the first from 18570+N, the others from ephemeral ports
                bind_port = ids.gcs_local_port(n) if k == 0 else 0
                url += ("&" if "?" in url else "?") + f"bind={bind}:{bind_port}"
        out.append(url)
    return out + default_gcs_urls(n)[1:]


def check_config(args: argparse.Namespace) -> str | None:
    """The flight-stack parameters (--params, --param) and the simulator configuration (--sim-config,
    --sim-set) resolved as the two processes will resolve them; the first problem (naming the parameter or
    key, with the nearest known names), or None."""
    from flightstack.__main__ import load_params  # noqa: PLC0415
    from sitl.params import ConfigError, load_sim_config  # noqa: PLC0415

    try:
        load_params(argparse.Namespace(scenario=args.scenario, params=args.params, param=args.param))
    except (OSError, ValueError, KeyError) as exc:
        return f"flight-stack parameters: {exc}"
    from sitl.sensor_models import ProfileError  # noqa: PLC0415
    from sitl.sensor_step import SensorProfile, split_sim_set  # noqa: PLC0415

    sim_set, profile_set = split_sim_set(args.sim_set)
    try:
        load_sim_config(args.sim_config, sim_set)
    except ConfigError as exc:
        return f"simulator configuration: {exc}"
    try:
        SensorProfile(args.sensors, profile_set)
    except ProfileError as exc:
        return f"sensor profile: {exc}"
    return None


def ports_in_use(n: int, sim_link: str | None) -> str | None:
    """A message when a port instance n needs is taken (another run of the same instance, most often), else
    None: the sim link's TCP port (unless the sim link is given) and the flight stack's two UDP local ports."""
    need = [] if sim_link else [("sim link", socket.SOCK_STREAM, ids.sim_port(n))]
    need += [("GCS link", socket.SOCK_DGRAM, ids.gcs_local_port(n)), ("API link", socket.SOCK_DGRAM,
                                                                        ids.api_local_port(n))]
    for what, kind, port in need:
        s = socket.socket(socket.AF_INET, kind)
        try:
            if kind == socket.SOCK_STREAM:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            return (f"instance {n}: the {what} port {port} is in use ({exc.strerror}); is instance {n} already "
                    f"running? Choose another --instance")
        finally:
            s.close()
    return None


def pick_cpu(spec: str, instance: int) -> int | None:
    """The CPU both processes of an instance run on (None: not pinned) for a --cpu value (see --help)."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # no affinity API (not Linux): nothing to pin
        allowed = []
    if spec == "none":
        return None
    if spec == "auto":
        return allowed[instance % len(allowed)] if len(allowed) > 1 else None
    try:
        k = int(spec)
    except ValueError:
        raise ValueError(f"--cpu must be auto, none or a CPU number, not {spec!r}") from None
    if k not in allowed:
        raise ValueError(f"--cpu {k}: this process may run on CPUs {allowed} only")
    return k


def versions() -> dict:
    out = {"python": platform.python_version()}
    try:
        out["git"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                                    text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        out["git"] = None
    for mod in ("numpy", "pymavlink", "zenoh", "numba"):
        try:
            from importlib.metadata import version

            out[mod] = version({"zenoh": "eclipse-zenoh"}.get(mod, mod))
        except Exception:  # noqa: BLE001 - a missing package is just not listed
            out[mod] = None
    return out


def _child_setup(cpu: int | None):
    """preexec_fn of both children: pinned to `cpu` (when not None) and killed with the launcher."""

    def setup() -> None:
        if cpu is not None:
            with contextlib.suppress(OSError):  # the CPU went offline: run unpinned
                os.sched_setaffinity(0, {cpu})
        _die_with_parent()

    return setup


def _die_with_parent() -> None:
    """In the child before exec: ask Linux to send SIGTERM when the launcher dies, even by SIGKILL, so that
    no simulator or flight stack is left running as an orphan (prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the normal shutdown paths still apply
        pass


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    n = args.instance
    if args.log_dir is None:
        log_dir = ROOT / "logs" / time.strftime(f"%Y%m%d-%H%M%S-i{n}")
    else:
        log_dir = pathlib.Path(args.log_dir)
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"start_sitl: cannot create log folder {log_dir}: {exc}", file=sys.stderr)
        return ExitCode.BAD_ARGS
    sim_link = args.sim_link or f"tcp:127.0.0.1:{ids.sim_port(n)}"
    if sim_link.startswith("tcp:"):
        sim_server = "tcpin:" + sim_link[4:]
    elif sim_link.startswith("zenoh:"):
        sim_server = sim_link
    else:
        print(f"start_sitl: --sim-link must be tcp:HOST:PORT or zenoh:PREFIX, not {sim_link!r}", file=sys.stderr)
        return ExitCode.BAD_ARGS

    common = ["--instance", str(n), "--seed", str(args.seed), "--log-dir", str(log_dir)]
    if args.scenario:
        common += ["--scenario", args.scenario]
    if args.duration is not None:
        common += ["--duration", repr(args.duration)]
    sitl_cmd = [sys.executable, "-m", "sitl", *common, "--speed", repr(args.speed), "--sim-link", sim_server]
    if args.sim_config:
        sitl_cmd += ["--sim-config", args.sim_config]
    for kv in args.sim_set:
        sitl_cmd += ["--sim-set", kv]
    sitl_cmd += ["--sensors", args.sensors]
    sitl_cmd += ["--sim-log-rate", repr(args.sim_log_rate)]
    if args.sim_log_max_mb is not None:
        sitl_cmd += ["--sim-log-max-mb", repr(args.sim_log_max_mb)]
    fs_cmd = [sys.executable, "-m", "flightstack", *common, "--sim-link", sim_link]
    if args.mission:
        fs_cmd += ["--mission", args.mission]
    if args.params:
        fs_cmd += ["--params", args.params]
    for kv in args.param:
        fs_cmd += ["--param", kv]
    if args.signing_key:
        fs_cmd += ["--signing-key", args.signing_key]
    for url in args.fs_gcs_urls or []:
        fs_cmd += ["--gcs-url", url]
    fs_cmd += ["--speed", repr(args.speed)]

    run = {
        "seed": args.seed,
        "scenario": args.scenario_name,
        "mission": args.mission,
        "instance": n,
        "speed": args.speed,
        "duration_s": args.duration,
        "sim_link": sim_link,
        "sim_config_file": args.sim_config,
        "sim_set": args.sim_set,
        "sensors": args.sensors,
        "params_file": args.params,
        "param_set": args.param,
        "signing": bool(args.signing_key),
        "gcs_urls": args.fs_gcs_urls,
        "sim_log_rate_hz": args.sim_log_rate,
        "sim_log_max_mb": args.sim_log_max_mb,
        "cpu": args.cpu,
        "versions": versions(),
        "started_unix_s": time.time(),
    }
    (log_dir / "run.json").write_text(json.dumps(run, indent=2))

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    procs: dict[str, subprocess.Popen] = {}
    stop_reason = {"signal": None}

    def on_signal(signum, _frame):
        stop_reason["signal"] = signum

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # Each child in its own process group, so that a Ctrl-C on the terminal reaches only us and we stop
    # them in order; start_new_session also keeps them from being orphaned silently.
    setup = _child_setup(args.cpu)
    procs["sitl"] = subprocess.Popen(sitl_cmd, env=env, start_new_session=True, preexec_fn=setup)
    procs["flightstack"] = subprocess.Popen(fs_cmd, env=env, start_new_session=True, preexec_fn=setup)
    sysid = ids.vehicle_sysid(n)
    print(f"[start_sitl] instance {n}, system id {sysid}, speed {args.speed:g}, seed {args.seed}, "
          f"scenario {args.scenario_name or '-'}, {f'CPU {args.cpu}' if args.cpu is not None else 'not pinned'}",
          flush=True)
    print(f"[start_sitl] sim link      : {sim_link}", flush=True)
    if args.fs_gcs_urls:
        print(f"[start_sitl] GCS link      : {', '.join(args.fs_gcs_urls[:-1])}", flush=True)
    else:
        print(f"[start_sitl] GCS (QGC, MAVProxy): udpin:0.0.0.0:{ids.GCS_PORT}   "
              f"e.g. mavproxy.py --master=udpin:127.0.0.1:{ids.GCS_PORT}", flush=True)
    print(f"[start_sitl] API (MAVSDK, ground CLI): udpin://0.0.0.0:{ids.api_port(n)}   "
          f"e.g. ground --connect udpin:127.0.0.1:{ids.api_port(n)} status; a second client beside it: "
          f"udpout:127.0.0.1:{ids.api_local_port(n)}", flush=True)
    print(f"[start_sitl] logs          : {log_dir}", flush=True)

    rc = 0
    reason = ""
    try:
        while True:
            if stop_reason["signal"] is not None:
                reason = f"stopped by signal {signal.Signals(stop_reason['signal']).name}"
                rc = ExitCode.INTERRUPTED if stop_reason["signal"] == signal.SIGINT else ExitCode.TERMINATED
                break
            done = {name: p.poll() for name, p in procs.items()}
            exited = {k: v for k, v in done.items() if v is not None}
            if exited:
                if all(v == 0 for v in exited.values()):
                    # A normal end: give the other one a moment to finish its own end of the run.
                    deadline = time.monotonic() + 5.0
                    while time.monotonic() < deadline and any(p.poll() is None for p in procs.values()):
                        time.sleep(0.05)
                    codes = {name: p.poll() for name, p in procs.items()}
                    if all(c == 0 for c in codes.values()):
                        reason = "run completed"
                        rc = ExitCode.OK
                    else:
                        bad = [f"{k} exited with {c}" for k, c in codes.items() if c not in (0, None)]
                        still = [k for k, c in codes.items() if c is None]
                        reason = "; ".join(bad + [f"{k} did not stop" for k in still])
                        rc = ExitCode.FAILED
                else:
                    reason = "; ".join(f"{k} exited with status {v}" for k, v in exited.items())
                    rc = ExitCode.FAILED
                break
            time.sleep(0.05)
    finally:
        for p in procs.values():
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for p in procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        run["ended_unix_s"] = time.time()
        run["exit"] = {"status": int(rc), "reason": reason,
                       **{name: p.returncode for name, p in procs.items()}}
        for part, fname in (("sim_config", "sim_config.json"), ("flight_params", "params.json")):
            f = log_dir / fname
            if f.is_file():
                try:
                    run[part] = json.loads(f.read_text())
                except (OSError, ValueError):
                    run[part] = None
        try:
            (log_dir / "run.json").write_text(json.dumps(run, indent=2))
        except OSError as exc:
            print(f"[start_sitl] could not write run.json: {exc}", file=sys.stderr)
    print(f"[start_sitl] {reason} (exit {int(rc)})", file=sys.stderr if rc else sys.stdout, flush=True)
    return int(rc)


if __name__ == "__main__":
    sys.exit(main())
