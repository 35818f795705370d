"""The simulator process: `am-sitl` or `python -m sitl`.

Serves the PX4 Simulator MAVLink API on TCP 4560+instance (or a zenoh key prefix), integrates the plant in
lockstep with the flight stack at 1 kHz, and writes sim.tlog (every sim-link message, both directions)
and sim_config.json (the resolved configuration) into --log-dir.

Exit status: 0 when the run completed, 1 when the flight stack was lost, stalled or never answered or the
plant diverged, 2 on bad arguments or configuration (the message names the key), 3 when the sim-link port
cannot be opened (e.g. already in use), 130/143 on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import logging
import os
import signal
import sys

from protocol import ids

log = logging.getLogger("sitl")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="am-sitl", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--instance", type=int, default=0, help="instance N: port 4560+N, system id N+1")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated s per wall s; 0 = as fast as possible")
    ap.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    ap.add_argument("--scenario", default=None, help="hover, paper-sim1, paper-sim2, paper-sim3")
    ap.add_argument("--duration", type=float, default=None, help="end after this many simulated seconds")
    ap.add_argument(
        "--sim-link",
        default=None,
        help="tcpin:HOST:PORT (default tcpin:127.0.0.1:4560+N) or zenoh:<key prefix>[?connect=..&listen=..]",
    )
    ap.add_argument("--sim-config", default=None, help="TOML file of simulator values over the defaults")
    ap.add_argument(
        "--sim-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="one simulator value (section.key=value), repeatable",
    )
    ap.add_argument(
        "--sensors",
        default="ideal",
        metavar="NAME",
        help="sensor profile: ideal (default: exact values every step), lab, outdoor (sitl/config/sensors/"
        "NAME.toml) or a .toml path; --sim-set sensors.SECTION.KEY=VALUE overrides one of its values",
    )
    ap.add_argument("--log-dir", default=None, help="folder for sim.tlog and sim_config.json")
    ap.add_argument(
        "--stall-timeout",
        type=float,
        default=2.0,
        help="wall seconds without an answer before the flight stack counts as stalled",
    )
    ap.add_argument(
        "--start-timeout", type=float, default=120.0, help="wall seconds to wait for the flight stack's first answer"
    )
    ap.add_argument(
        "--sim-log-rate",
        type=float,
        default=1000.0,
        metavar="HZ",
        help="steps per simulated second whose sim-link messages go into sim.tlog: 1000 (default) "
        "keeps every step; lower rates keep each 1000/HZ-th step (HZ must divide 1000)",
    )
    ap.add_argument(
        "--sim-log-max-mb",
        type=float,
        default=None,
        metavar="MB",
        help="stop writing sim.tlog (not the run) when it reaches MB megabytes (default: no limit; "
        "a warning every GiB)",
    )
    ap.add_argument("--log-level", default="INFO")
    return ap.parse_args(argv)


def sim_log_every_us(rate_hz: float) -> int:
    """The sim.tlog decimation period for --sim-log-rate HZ: 0 (every step) at 1000 Hz, else 1e6 / HZ us, which
    must be a whole number of 1 ms steps. ValueError otherwise."""
    if not (0.0 < rate_hz <= 1e6 / ids.SIM_STEP_US):
        raise ValueError(f"--sim-log-rate must be in (0, {1e6 / ids.SIM_STEP_US:g}] Hz, not {rate_hz:g}")
    period_us = 1e6 / rate_hz
    steps = round(period_us / ids.SIM_STEP_US)
    if abs(steps * ids.SIM_STEP_US - period_us) > 1e-6 * period_us:
        raise ValueError(
            f"--sim-log-rate {rate_hz:g} Hz: the period must be a whole number of "
            f"{ids.SIM_STEP_US} us steps (e.g. 1000, 500, 250, 200, 100, 50, 10, 1 Hz)"
        )
    return 0 if steps == 1 else steps * ids.SIM_STEP_US


def _jsonable(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float) and obj != obj:
        return None
    return obj


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.INFO),
        format="[sitl] %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if not (args.speed >= 0.0) or args.speed == float("inf"):
        log.error("--speed must be a finite number >= 0")
        return 2
    if args.scenario is not None and args.scenario not in ids.SCENARIO_DURATION_S:
        log.error("unknown scenario %r (known: %s)", args.scenario, ", ".join(ids.SCENARIO_DURATION_S))
        return 2
    try:
        log_every_us = sim_log_every_us(args.sim_log_rate)
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    if args.sim_log_max_mb is not None and not args.sim_log_max_mb > 0:
        log.error("--sim-log-max-mb must be > 0")
        return 2

    # Heavy imports after argument checks so that --help and bad arguments answer at once.
    import numpy as np

    from protocol import fastcodec
    from protocol.links import LinkError, open_link
    from protocol.simlink import SimActuatorFrame
    from protocol.tlog import TlogWriter
    from sitl import scenarios, wire
    from sitl.bridge import SimBridge
    from sitl.params import ConfigError, load_sim_config
    from sitl.plant import Plant
    from sitl.runner import EndReason, LockstepRunner, RunnerConfig
    from sitl.sensor_step import SensorProfile, split_sim_set

    try:
        sim_set, profile_set = split_sim_set(args.sim_set)
        cfg = load_sim_config(args.sim_config, sim_set)
        cfg, state0 = scenarios.setup(args.scenario or "default", cfg)
        profile = SensorProfile(args.sensors, profile_set)
    except (ConfigError, OSError, ValueError) as exc:
        log.error("configuration: %s", exc)
        return 2

    duration_s = args.duration
    if duration_s is None and args.scenario is not None:
        duration_s = ids.SCENARIO_DURATION_S[args.scenario]
    duration_us = None if duration_s is None else int(round(duration_s * 1e6))

    # Compile (or load from numba's cache) every kernel before the link opens, so that no step of the run
    # waits on the compiler: a first-time compile can take longer than the peer's stall timeout.
    from protocol.compile_progress import CompileProgress  # noqa: PLC0415

    with CompileProgress("sitl"):  # progress lines on stderr while a first start compiles
        warm = Plant(cfg, np.random.default_rng(0))
        warm.reset(state0)
        wire.sensor_frame(warm)
        fastcodec.warm_up()
        warm.step(wire.actuators_to_inputs(SimActuatorFrame(0))[0])
        SimBridge(None, None, sysid=ids.vehicle_sysid(args.instance)).warm_up_compiled(warm)

    rngs = np.random.SeedSequence(args.seed).spawn(1)
    plant = Plant(cfg, np.random.default_rng(rngs[0]))
    plant.reset(state0)

    tlog = None
    if args.log_dir:
        try:
            os.makedirs(args.log_dir, exist_ok=True)
            tlog = TlogWriter(
                os.path.join(args.log_dir, "sim.tlog"),
                every_us=log_every_us,
                max_bytes=None if args.sim_log_max_mb is None else int(args.sim_log_max_mb * 1e6),
            )
            with open(os.path.join(args.log_dir, "sim_config.json"), "w") as f:
                json.dump(
                    {
                        "scenario": args.scenario,
                        "seed": args.seed,
                        "config": _jsonable(cfg),
                        "sensors": profile.as_dict(),
                    },
                    f,
                    indent=1,
                )
        except OSError as exc:
            log.error("cannot write logs in %s: %s (running without sim.tlog)", args.log_dir, exc)

    url = args.sim_link or f"tcpin:127.0.0.1:{ids.sim_port(args.instance)}"
    try:
        if url.startswith("zenoh:"):
            link = open_link(url, role="sim", zenoh_port=ids.zenoh_sim_port(args.instance))
        else:
            link = open_link(url)
    except LinkError as exc:
        log.error("sim link %s: %s", url, exc)
        return 3
    log.info(
        "sim link %s open; waiting for the flight stack (scenario %s, seed %d, speed %g)",
        url,
        args.scenario or "-",
        args.seed,
        args.speed,
    )

    bridge = SimBridge(link, tlog, sysid=ids.vehicle_sysid(args.instance))
    bridge.use_profile(profile, plant)
    log.info("sensor profile %s: %s", profile.name, profile.description)
    runner = LockstepRunner(
        plant,
        bridge,
        RunnerConfig(
            speed=args.speed,
            duration_us=duration_us,
            stall_timeout_s=args.stall_timeout,
            start_timeout_s=args.start_timeout,
        ),
    )

    got_signal = {"n": None}

    def on_signal(signum, _frame):
        got_signal["n"] = signum
        runner.stop_requested = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    # everything built so far lives until exit: keep it out of the garbage collector's scans, whose full
    # pass over the start-up heap (the MAVLink dialect, numba, ~130k objects) takes ~70 ms, a visible stall
    # of the 1 kHz lockstep
    gc.collect()
    gc.freeze()
    try:
        reason = runner.run()
    finally:
        bridge.flush_tlog()
        link.close()
        if tlog is not None:
            tlog.close()
    counters = bridge.counters()
    runner.profile_bridge_times()
    runner.profile.extra["fast_chunks"] = bridge.fast_chunks
    runner.profile.extra["compiled_steps"] = bridge.compiled_steps
    log.info(
        "run ended at t = %.3f s after %d steps: %s; link counters %s",
        plant.t_us * 1e-6,
        runner.steps,
        reason.value,
        counters,
    )
    log.info("step profile %s", json.dumps(runner.profile.as_dict()))
    if reason is EndReason.COMPLETED:
        return 0
    if reason is EndReason.INTERRUPTED:
        return 130 if got_signal["n"] == signal.SIGINT else 143
    return 1


if __name__ == "__main__":
    sys.exit(main())
