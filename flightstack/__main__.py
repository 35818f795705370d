"""The flight-stack process: `am-flightstack` or `python -m flightstack`.

Connects to the simulator's sim link (TCP 4560+instance, retrying, or zenoh), runs one control tick per
sensor frame in lockstep, and serves ground stations on the GCS link (UDP: to 14550 from 18570+N, or where
--gcs-url says, and to the API port 14540+N (N >= 10: 14800+N, protocol.ids.api_port) from 14580+N; answers
whoever talks to it). Writes gcs.tlog and params.json into --log-dir.

Exit status: 0 when the run completed (--duration or the scenario's end), 1 when the simulator was lost,
stalled or never seen, 2 on bad arguments, parameter files or names (the message names them), 130/143 on
SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import signal
import sys
import threading
import time

from protocol import ids
from protocol.keyfile import load_signing_key

log = logging.getLogger("flightstack")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="am-flightstack", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--instance", type=int, default=0, help="instance N: ports +N, system id N+1")
    ap.add_argument("--seed", type=int, default=0, help="seed (the flight stack draws no random numbers)")
    ap.add_argument("--scenario", default=None, help="hover, paper-sim1, paper-sim2, paper-sim3")
    ap.add_argument("--mission", default=None, help="mission file (.plan or QGC WPL 110) flown from t = 0")
    ap.add_argument("--duration", type=float, default=None, help="end after this many simulated seconds")
    ap.add_argument(
        "--sim-link", default=None, help="tcp:HOST:PORT (default tcp:127.0.0.1:4560+N) or zenoh:<key prefix>[?...]"
    )
    ap.add_argument(
        "--gcs-url",
        action="append",
        default=None,
        metavar="URL",
        help="GCS link URLs (default udpout to 127.0.0.1:14550 from 18570+N and to 14540+N "
        "from 14580+N); repeatable, zenoh:<prefix> allowed",
    )
    ap.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="the run's speed factor (simulated s per wall s; 0 as fast as possible): above 1 the link-loss "
        "timeouts COM_DL_LOSS_T and COM_OF_LOSS_T count that many simulated seconds per second, as in PX4's SITL",
    )
    ap.add_argument("--params", default=None, help="parameter file, NAME VALUE per line (MAVProxy/QGC)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="one parameter, repeatable")
    ap.add_argument("--signing-key", default=None, help="MAVLink 2 signing key: 32 raw bytes or 64 hex chars")
    ap.add_argument("--log-dir", default=None, help="folder for gcs.tlog and params.json")
    ap.add_argument(
        "--stall-timeout",
        type=float,
        default=2.0,
        help="wall seconds without a sensor frame before the simulator counts as stalled",
    )
    ap.add_argument(
        "--connect-timeout", type=float, default=120.0, help="wall seconds to keep trying to reach the simulator"
    )
    ap.add_argument("--log-level", default="INFO")
    return ap.parse_args(argv)


def _warm_up() -> None:
    """Compile (or load from numba's cache) the control kernels before the sim link opens, on a throwaway
    scheduler, so that no tick of the run waits on the compiler."""
    import types

    from flightstack.params import ParamStore
    from flightstack.scheduler import Scheduler
    from flightstack.sim_link import SimLinkLoop
    from protocol import fastcodec
    from protocol.codec import SeqState
    from protocol.simlink import SimSensorFrame

    s = Scheduler(ParamStore())
    s.arm()
    s.on_sensor_frame(SimSensorFrame(0))
    s.encode_answers(SeqState(1, 1))
    s.on_sensor_vector(fastcodec.sensor_vector(SimSensorFrame(1000)))
    fastcodec.warm_up()
    SimLinkLoop(None, types.SimpleNamespace(scheduler=s), 1, 1).warm_up_loop()


def load_params(args: argparse.Namespace):
    """The parameter store of a run: defaults, then the scenario's overrides (e.g. the paper scenarios' spec
    mixer), then --params FILE and --param NAME=VALUE, so that the user's values win. ValueError or OSError
    (naming the file, line and parameter) on a bad file, name or value."""
    import flightstack.px4_params  # noqa: F401, PLC0415 - registers the PX4 parameter names
    from flightstack.params import ParamStore  # noqa: PLC0415
    from flightstack.scenarios import get_scenario  # noqa: PLC0415
    from protocol.paramfile import parse_param_file  # noqa: PLC0415

    params = ParamStore()
    if args.scenario is not None:
        get_scenario(args.scenario).apply_params(params)
    sets: list[tuple[str, str, float]] = []  # (where, name, value)
    if args.params:
        with open(args.params) as f:
            text = f.read()
        sets = [(f"{args.params}: line {n}: ", name, v) for n, name, v in parse_param_file(text, args.params)]
    for kv in args.param:
        if "=" not in kv:
            raise ValueError(f"--param {kv!r}: expected NAME=VALUE")
        name, value = kv.split("=", 1)
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"--param: {name.strip()}: value {value.strip()!r} is not a number") from None
        sets.append(("--param: ", name.strip(), v))
    for where, name, v in sets:
        reason = params.set(name, v)
        if reason:
            raise ValueError(f"{where}{reason}")
    return params


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.INFO),
        format="[flightstack] %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if args.scenario is not None and args.scenario not in ids.SCENARIO_DURATION_S:
        log.error("unknown scenario %r (known: %s)", args.scenario, ", ".join(ids.SCENARIO_DURATION_S))
        return 2
    if args.scenario and args.mission:
        log.error("--scenario and --mission exclude each other")
        return 2

    import flightstack.px4_params  # noqa: F401 - registers the PX4 parameter names
    from flightstack.sim_link import SimEndReason, SimLinkLoop
    from flightstack.vehicle import VehicleApp
    from protocol.links import LinkError, open_link

    try:
        params = load_params(args)
        key = load_signing_key(args.signing_key) if args.signing_key else None
    except (OSError, ValueError, KeyError) as exc:
        log.error("%s", exc)
        return 2

    duration_s = args.duration
    if duration_s is None and args.scenario is not None:
        duration_s = ids.SCENARIO_DURATION_S[args.scenario]
    duration_us = None if duration_s is None else int(round(duration_s * 1e6))

    n = args.instance
    gcs_urls = args.gcs_url  # None: PX4's two UDP links of the instance (design.md section 1)
    if args.log_dir:
        try:
            os.makedirs(args.log_dir, exist_ok=True)
            with open(os.path.join(args.log_dir, "params.json"), "w") as f:
                json.dump(params.as_dict(), f, indent=1)
        except OSError as exc:
            log.error("cannot write %s: %s (continuing)", args.log_dir, exc)

    try:
        app = VehicleApp(
            params,
            gcs_urls,
            instance=n,
            scenario=args.scenario,
            mission_file=args.mission,
            log_dir=args.log_dir,
            signing_key=key,
            apply_scenario_params=False,  # load_params set them, under the user's values
            speed=args.speed,
        )
    except (LinkError, OSError, ValueError) as exc:
        log.error("cannot start the vehicle: %s", exc)
        return 2 if isinstance(exc, ValueError) else 3

    from protocol.compile_progress import CompileProgress  # noqa: PLC0415

    with CompileProgress("flightstack"):  # progress lines on stderr while a first start compiles
        _warm_up()
    url = args.sim_link or f"tcp:127.0.0.1:{ids.sim_port(n)}"
    stop = {"sig": None}
    loop_ref: dict = {}

    cancel = threading.Event()

    def on_signal(signum, _frame):
        stop["sig"] = signum
        cancel.set()
        if "loop" in loop_ref:
            loop_ref["loop"].stop_requested = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        if url.startswith("zenoh:"):
            link = open_link(url, role="fs", zenoh_port=ids.zenoh_sim_port(n))
        else:
            link = open_link(url, connect_timeout_s=args.connect_timeout, cancel=cancel)
    except LinkError as exc:
        app.close()
        if stop["sig"] is not None:
            return 130 if stop["sig"] == signal.SIGINT else 143
        log.error("sim link %s: %s", url, exc)
        return 1
    log.info("sim link %s connected (system id %d)", url, ids.vehicle_sysid(n))
    loop = SimLinkLoop(
        link,
        app,
        sysid=ids.vehicle_sysid(n),
        compid=ids.VEHICLE_COMPID,
        duration_us=duration_us,
        stall_timeout_s=args.stall_timeout,
        connect_timeout_s=args.connect_timeout,
    )
    loop_ref["loop"] = loop
    # everything built so far lives until exit: keep it out of the garbage collector's scans, whose full
    # pass over the start-up heap (the MAVLink dialect, numba, ~130k objects) takes ~70 ms, a visible stall
    # of the 1 kHz lockstep
    gc.collect()
    gc.freeze()
    t0 = time.monotonic()
    try:
        reason = loop.run()
    finally:
        link.close()
        app.close()
    wall = time.monotonic() - t0
    log.info(
        "run ended after %d ticks (%.1f s wall): %s; sim-link counters %s",
        loop.ticks,
        wall,
        reason.value,
        loop.counters(),
    )
    log.info("tick profile %s", json.dumps(loop.profile()))
    if reason is SimEndReason.COMPLETED:
        return 0
    if reason is SimEndReason.INTERRUPTED:
        return 130 if stop["sig"] == signal.SIGINT else 143
    return 1


if __name__ == "__main__":
    sys.exit(main())
