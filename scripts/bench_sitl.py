#!/usr/bin/env python3
"""Real-time factor of the SITL through its two processes, against the in-process closed loop.

Runs a paper scenario through `sitl` and `flightstack` at --speed 0 over TCP, with a pymavlink ground
station connected to the API port and streaming telemetry, and the same scenario in one process
(scripts/closed_loop.py), in the same run. Prints the real-time factors (simulated s per wall s), their
ratio, and where a lockstep step's wall time goes, from both processes' own profiles:

    physics     plant step (RK4)                 sitl
    sense       sensor sampling and frame build  sitl
    log         writing sim.tlog                 sitl
    control     the flight stack's tick          flightstack (NTSM+DOB, commander, GCS streams)
    loop        both loops' code outside the timed parts (Python bookkeeping, compiled calls' arguments)
    encode      MAVLink packing, both sides
    decode      MAVLink parsing, both sides
    transport   the step less both processes' own time (their time outside the sim link's socket calls):
                the socket calls and the hand-over from one process to the other (split_step)
(The compiled lockstep loops, sitl.lockstep_kernel and flightstack.fast_loop, time the same parts with
the monotonic clock and report them in the same profiles. The flight stack's one step,
flightstack.step.flight_step, encodes its answer inside its compiled call, in the loop and outside it:
counted as control.)

The processes are placed as scripts/start_sitl.sh places them (`--cpu auto`: both on one CPU, where they
hand over in a few us instead of waking each other across cores in tens of us), and, for comparison in
the same run, unpinned (`--cpu none`). `--repeat N` runs N times and prints medians.

It also times each process alone, against a stand-in for the other that replays the other's side of the
first run's sim.tlog (scripts/recorded_peers.py) and costs a few us per step: the `sitl` against recorded
answers (it flies the recorded flight), the `flightstack` (with the ground station) against recorded
sensor frames. Each figure is a ceiling for the pair, whatever the other process and the transport cost.

And the floor of the wire's share: a bare round trip of a step's bytes (between Python processes, and
moved as the compiled loops move them: scripts/bench_handover.py), the CRCs of a step's frames alone, and
the share the wire would have with encoding and decoding free, or reduced to those CRCs, and the
hand-over a bare compiled round trip (the rest of the step as measured).

    python scripts/bench_sitl.py [--scenario paper-sim1] [--duration 10] [--repeat 3] [--cpu auto|none|K]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import pathlib
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]

from protocol import codec, fastcodec, ids  # noqa: E402
from protocol import wirekernel as wk  # noqa: E402
from protocol.wirekernel import njit  # noqa: E402


def _gcs_client(instance: int, stop: threading.Event, counts: dict) -> None:
    """A ground station on the API port: heartbeats at 1 Hz, asks for ATTITUDE and LOCAL_POSITION_NED at
    50 Hz, counts what it receives."""
    from protocol.mav import mavutil

    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ids.api_port(instance)}", source_system=255)
    asked = False
    last_hb = 0.0
    while not stop.is_set():
        now = time.monotonic()
        if now - last_hb > 1.0 and m.target_system:
            m.mav.heartbeat_send(6, 8, 0, 0, 0)
            last_hb = now
        msg = m.recv_msg()
        if msg is None:
            time.sleep(0.002)
            continue
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
        if not asked and msg.get_type() == "HEARTBEAT":
            for mid in (30, 32):  # ATTITUDE, LOCAL_POSITION_NED
                m.mav.command_long_send(msg.get_srcSystem(), 1, 511, 0, mid, 20000, 0, 0, 0, 0, 0)
            asked = True
    m.close()


def _profile(text: str, tag: str) -> dict:
    m = re.findall(tag + r" profile (\{.*\})", text)
    return json.loads(m[-1]) if m else {}


def run_processes(scenario: str, duration: float, instance: int, cpu: int | None,
                  keep_tlog: str | None = None) -> dict:
    """One run through both processes; `keep_tlog`: copy its sim.tlog there (for the recorded peers)."""
    with tempfile.TemporaryDirectory() as tmp:
        common = ["--instance", str(instance), "--scenario", scenario, "--duration", str(duration)]
        sitl = _popen("sitl", [*common, "--speed", "0", "--log-dir", tmp], cpu)
        fs = _popen("flightstack", [*common, "--log-dir", tmp], cpu)
        stop = threading.Event()
        counts: dict = {}
        gcs = threading.Thread(target=_gcs_client, args=(instance, stop, counts), daemon=True)
        gcs.start()
        try:
            _, sitl_err = sitl.communicate(timeout=600)
            _, fs_err = fs.communicate(timeout=60)
        finally:
            stop.set()
            for p in (sitl, fs):
                if p.poll() is None:
                    p.kill()
                    p.wait()
        gcs.join(timeout=5)
        if keep_tlog is not None and sitl.returncode == 0:
            shutil.copyfile(os.path.join(tmp, "sim.tlog"), keep_tlog)
    if sitl.returncode != 0 or fs.returncode != 0:
        raise SystemExit(f"run failed: sitl {sitl.returncode}, flightstack {fs.returncode}\n{sitl_err[-2000:]}"
                         f"\n{fs_err[-2000:]}")
    sp, fp = _profile(sitl_err, "step"), _profile(fs_err, "tick")
    return split_step(sp, fp, duration) | {"gcs_messages": sum(counts.values())}


def split_step(sp: dict, fp: dict, duration: float) -> dict:
    """Where a lockstep step's wall time goes, from the two processes' profiles (sitl's step profile from
    its first answer on, the flight stack's tick profile over its ticks after the first: the start-up is
    in neither).

    Each process's own time per step is its wall time outside the sim link's send / recv / poll calls
    (`io_us`: the link calls themselves, and in them the waiting for the peer); on one CPU the other process
    runs only while this one is inside those calls. `transport` is the step less both processes' own time:
    the socket calls' kernel work and the hand-over between the two processes (and whatever else the CPU
    ran meanwhile). `loop` is each process's own time that no timer holds (the loops' Python bookkeeping,
    the compiled calls' argument passing). Unpinned, the two may run at once, and `transport` is then less
    than the time they did not run."""
    step_us = 1e6 * sp["wall_s"] / sp["steps"]
    own_sitl = step_us - sp["io_us"]
    own_fs = fp["wall_us"] - fp["io_us"]
    timed = (sp["physics_us"] + sp["sense_us"] + sp["encode_us"] + sp["decode_us"] + sp["tlog_us"]
             + fp["decode_us"] + fp["tick_us"] + fp["encode_us"])  # fmt: skip
    return {
        "rtf": duration / sp["wall_s"],
        "step_us": step_us,
        "physics_us": sp["physics_us"],
        "sense_us": sp["sense_us"],
        "log_us": sp["tlog_us"],
        "control_us": fp["tick_us"],
        "encode_us": sp["encode_us"] + fp["encode_us"],
        "decode_us": sp["decode_us"] + fp["decode_us"],
        "loop_us": own_sitl + own_fs - timed,
        "transport_us": step_us - own_sitl - own_fs,
        "untimed_us": step_us - timed,  # loop + transport: what the bench called transport before
    }


RUN_ROOT = ROOT  # the tree whose `sitl` and `flightstack` run (--root)
SENSORS: str | None = None  # --sensors for the simulator (None: its default)


def _popen(module: str, args: list[str], cpu: int | None) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(RUN_ROOT))
    pre = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
    if module == "sitl" and SENSORS is not None:
        args = [*args, "--sensors", SENSORS]
    # cwd: `python -m` puts the working directory first on sys.path, ahead of PYTHONPATH
    return subprocess.Popen([sys.executable, "-m", module, *args], env=env, cwd=RUN_ROOT, stderr=subprocess.PIPE,
                            text=True, preexec_fn=pre)  # fmt: skip


def _finish(p: subprocess.Popen, what: str, timeout_s: float = 120.0) -> str:
    try:
        _, err = p.communicate(timeout=timeout_s)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    if p.returncode != 0:
        raise SystemExit(f"{what} alone failed ({p.returncode}):\n{err[-2000:]}")
    return err


def run_sitl_alone(scenario: str, duration: float, instance: int, cpu: int | None, answers: dict) -> dict:
    """`sitl` against a stand-in flight stack that replays a recorded run's answers (scripts/recorded_peers):
    the simulator's own cost per step, plus a near-free peer and the hand-over."""
    import recorded_peers

    log_dir = tempfile.mkdtemp()
    try:
        sitl = _popen("sitl", ["--instance", str(instance), "--scenario", scenario, "--duration", str(duration),
                               "--speed", "0", "--log-dir", log_dir], cpu)  # fmt: skip
        old = os.sched_getaffinity(0)
        try:
            if cpu is not None:
                os.sched_setaffinity(0, {cpu})
            recorded_peers.play_flightstack(ids.sim_port(instance), answers)
        finally:
            os.sched_setaffinity(0, old)
        sp = _profile(_finish(sitl, "sitl"), "step")
    finally:
        shutil.rmtree(log_dir, ignore_errors=True)
    return {"rtf": duration / sp["wall_s"], "step_us": 1e6 * sp["wall_s"] / sp["steps"]}


def _play_simulator(port: int, chunks: list, cpu: int | None, conn) -> None:
    import recorded_peers

    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        conn.send(recorded_peers.play_simulator(port, chunks))
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        conn.send({"error": repr(exc)})
    finally:
        conn.close()


def run_flightstack_alone(scenario: str, duration: float, instance: int, cpu: int | None, chunks: list) -> dict:
    """`flightstack`, with a ground station streaming as in run_processes, against a stand-in simulator that
    replays a recorded run's sensor frames (scripts/recorded_peers), in a process of its own."""
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    player = ctx.Process(target=_play_simulator, args=(ids.sim_port(instance), chunks, cpu, child), daemon=True)
    player.start()
    child.close()
    log_dir = tempfile.mkdtemp()
    stop = threading.Event()
    gcs = threading.Thread(target=_gcs_client, args=(instance, stop, {}), daemon=True)
    try:
        fs = _popen("flightstack", ["--instance", str(instance), "--scenario", scenario, "--duration",
                                    str(duration), "--log-dir", log_dir], cpu)  # fmt: skip
        gcs.start()
        _finish(fs, "flightstack")
        r = parent.recv() if parent.poll(30) else {"error": "no result from the stand-in simulator"}
    finally:
        stop.set()
        player.join(timeout=5)
        if player.is_alive():
            player.kill()
        if gcs.is_alive():
            gcs.join(timeout=5)
        shutil.rmtree(log_dir, ignore_errors=True)
    if "error" in r:
        raise SystemExit(f"stand-in simulator failed: {r['error']}")
    return {"rtf": 1e-3 * r["steps"] / r["wall_s"], "step_us": 1e6 * r["wall_s"] / r["steps"]}


def run_in_process(scenario: str, duration: float) -> float:
    import closed_loop

    loop = closed_loop.build(scenario)
    t0 = time.perf_counter()
    loop.run(duration, record=False)
    return duration / (time.perf_counter() - t0)


class _NoSocketLink:
    """The sim link without sockets or a second process, for `run_without_sockets`: what the simulator sends
    goes straight to the flight stack's loop, which ticks (its fast path and `_tick`, as its run() does) and
    whose answer is what the simulator's next receive returns."""

    def __init__(self) -> None:
        self.fs_loop = None
        self._to_fs = b""
        self._to_sim = b""

    def send(self, data: bytes) -> None:  # the simulator's side
        self._to_fs = data

    def recv(self, timeout_s: float) -> bytes:
        data, self._to_fs = self._to_fs, b""
        if data:
            loop = self.fs_loop
            frame = loop._fast.sensor_frame(data)
            if frame is None:
                raise RuntimeError("the flight stack's fast path refused a sensor frame")
            loop.parser.frames += loop._fast.frames
            loop._tick(frame)
        out, self._to_sim = self._to_sim, b""
        return out

    def close(self) -> None:
        pass


class _FlightStackSide:
    def __init__(self, link: _NoSocketLink) -> None:
        self._link = link

    def send(self, data: bytes) -> None:
        self._link._to_sim += data


def run_without_sockets(scenario: str, duration: float, instance: int) -> dict:
    """The same run with the processes' own code (LockstepRunner, SimBridge and sim.tlog; SimLinkLoop's
    tick, VehicleApp with its GCS links and a streaming ground station, gcs.tlog) in one process, the sim
    link replaced by a hand-over in memory: every step through the Python paths (the compiled lockstep
    loops, sitl.lockstep_kernel and flightstack.fast_loop, move the bytes on their sockets themselves)."""
    from flightstack.params import ParamStore
    from flightstack.sim_link import SimLinkLoop
    from flightstack.vehicle import VehicleApp
    from protocol import fastcodec
    from protocol.tlog import TlogWriter
    from sitl import scenarios
    from sitl.bridge import SimBridge
    from sitl.params import load_sim_config
    from sitl.plant import Plant
    from sitl.runner import EndReason, LockstepRunner, RunnerConfig

    fastcodec.warm_up()
    cfg, state = scenarios.setup(scenario, load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(np.random.SeedSequence(0).spawn(1)[0]))
    plant.reset(state)
    SimBridge(None, None, sysid=ids.vehicle_sysid(instance)).warm_up_compiled(plant)  # (as sitl's main does)
    with tempfile.TemporaryDirectory() as tmp:
        link = _NoSocketLink()
        app = VehicleApp(ParamStore(), instance=instance, scenario=scenario, log_dir=tmp)
        link.fs_loop = SimLinkLoop(_FlightStackSide(link), app, ids.vehicle_sysid(instance), ids.VEHICLE_COMPID,
                                   duration_us=int(duration * 1e6))  # fmt: skip
        tlog = TlogWriter(os.path.join(tmp, "sim.tlog"))
        bridge = SimBridge(link, tlog, sysid=ids.vehicle_sysid(instance))
        runner = LockstepRunner(plant, bridge, RunnerConfig(speed=0.0, duration_us=int(duration * 1e6)))
        # the ground station in a process of its own (a thread here would take the GIL from the loop)
        ctx = multiprocessing.get_context("fork")
        stop = ctx.Event()
        gcs = ctx.Process(target=_gcs_client, args=(instance, stop, {}), daemon=True)
        gcs.start()
        try:
            reason = runner.run()
        finally:
            stop.set()
            gcs.join(timeout=5)
            if gcs.is_alive():
                gcs.kill()
            tlog.close()
            app.close()
    if reason is not EndReason.COMPLETED:
        raise SystemExit(f"run without sockets ended: {reason.value}")
    wall = runner.profile.wall
    return {"rtf": duration / wall, "step_us": 1e6 * wall / runner.profile.steps}


def tcp_round_trip_us(cpu: int | None, n: int = 20000) -> float:
    """Mean wall time (us) of one lockstep-sized TCP round trip (475 bytes one way, 190 back)
    between two Python processes on `cpu` (None: unpinned): the floor of `transport`."""
    import bench_handover

    return bench_handover.round_trip_us(cpu, cpu, spin=False, work=0, trips=n)


def compiled_round_trip_us(cpu: int | None, n: int = 20000) -> float:
    """Mean wall time (us) of the same round trip moved as the compiled lockstep loops move a step's bytes
    (scripts/bench_handover.py), on `cpu` (None: unpinned): what `transport` costs at the least."""
    import bench_handover

    return bench_handover.compiled_round_trip_us(cpu, cpu, n)


@njit
def _crc_loop(buf, lens, n):
    c = 0
    for _ in range(n):
        for k in range(lens.shape[0]):
            c ^= wk.crc_accumulate(buf, 1, 1 + lens[k], 0xFFFF)
    return c


def crc_us_per_step(n: int = 100_000) -> float:
    """Wall time (us) of the CRCs of one lockstep step, in a compiled loop: every frame of the sensor frame
    and of the answer at its full length, twice (its sender computes the CRC, its receiver checks it)."""
    msgs = fastcodec.SENSOR_ENCODER.messages + fastcodec.ANSWER_ENCODER.messages
    lens = np.array([9 + codec.codec_for(m).size for m in msgs for _ in range(2)], np.int64)  # header + payload
    buf = np.random.default_rng(0).integers(0, 256, int(lens.max()) + 1).astype(np.uint8)
    _crc_loop(buf, lens, 10)
    t0 = time.perf_counter()
    _crc_loop(buf, lens, n)
    return 1e6 * (time.perf_counter() - t0) / n


def processes_only(args, cpu: int | None) -> int:
    """--processes-only: each (tree, sensor profile) through the processes, interleaved, --repeat times."""
    global RUN_ROOT, SENSORS
    roots = [pathlib.Path(r).resolve() for r in (args.root or [str(ROOT)])]
    sensors = [s for item in (args.sensors or [None]) for s in ([None] if item is None else item.split(","))]
    # a tree whose simulator has no --sensors runs its default only
    knows = {r: "--sensors" in (r / "sitl" / "__main__.py").read_text() for r in roots}
    variants = list(dict.fromkeys((r, s if knows[r] else None) for r in roots for s in sensors))
    runs: dict = {v: [] for v in variants}
    for _ in range(args.repeat):
        for v in variants:
            RUN_ROOT, SENSORS = v
            runs[v].append(run_processes(args.scenario, args.duration, args.instance, cpu))
    out = []
    for (root, sens), rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        keys = ("rtf", "step_us", "sense_us", "encode_us", "decode_us", "control_us")
        out.append({"root": str(root), "sensors": sens or "default", "rtf_runs": [r["rtf"] for r in rs]}
                   | {k: med[k] for k in keys})
    if args.json:
        print(json.dumps({"scenario": args.scenario, "duration_s": args.duration, "repeat": args.repeat,
                          "cpu": cpu, "variants": out}, indent=1))  # fmt: skip
        return 0
    print(f"scenario {args.scenario}, {args.duration:g} s simulated, through the processes (cpu {cpu}), "
          f"median of {args.repeat} interleaved runs:")
    base = out[0]["rtf"]
    for o in out:
        runs_txt = ", ".join(f"{x:.1f}" for x in o["rtf_runs"])
        print(f"  {o['root']} --sensors {o['sensors']}: {o['rtf']:6.1f} x real time ({o['step_us']:.1f} us per step; "
              f"sense {o['sense_us']:.1f}, encode {o['encode_us']:.1f}, decode {o['decode_us']:.1f}, control "
              f"{o['control_us']:.1f} us) runs [{runs_txt}]; / first {o['rtf'] / base:.3f}")
    return 0


def main() -> int:
    import launch_sitl

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-sim1", choices=sorted(ids.SCENARIO_DURATION_S))
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--instance", type=int, default=90)
    ap.add_argument("--cpu", default="auto", metavar="auto|none|K",
                    help="placement of the two processes, as start_sitl.sh --cpu (default auto, its default)")
    ap.add_argument("--no-compare", action="store_true",
                    help="do not also run them unpinned (--cpu none) for comparison")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sensors", action="append", default=None, metavar="NAME",
                    help="the simulator's sensor profile (sitl --sensors); repeatable or comma-separated: with "
                         "--processes-only each profile is run, interleaved, in the same sitting")
    ap.add_argument("--root", action="append", default=None, metavar="DIR",
                    help="run the processes of this source tree (default this one); repeatable: with "
                         "--processes-only each tree is run, interleaved (an older tree: no --sensors unless given)")
    ap.add_argument("--processes-only", action="store_true",
                    help="only the runs through the processes (start_sitl placement), for each --root and "
                         "--sensors, interleaved --repeat times: medians of the real-time factor and the step")
    args = ap.parse_args()
    cpu = launch_sitl.pick_cpu(args.cpu, args.instance)
    if args.processes_only:
        return processes_only(args, cpu)
    placements = {"start_sitl default" if args.cpu == "auto" else f"--cpu {args.cpu}": cpu}
    if cpu is not None and not args.no_compare:
        placements["not pinned (--cpu none)"] = None
    run_in_process(args.scenario, 0.2)  # compile / load the kernels
    procs: dict[str, list] = {k: [] for k in placements}
    inproc, nosock, rtt = [], [], {k: [] for k in placements}
    crtt: dict[str, list] = {k: [] for k in placements}
    crc_us = []
    alone: dict[str, list] = {"sitl": [], "flightstack": []}
    with tempfile.TemporaryDirectory() as keep:
        recorded = os.path.join(keep, "sim.tlog")
        for k in range(args.repeat):  # interleaved, so that every variant sees the same machine load
            for name, c in placements.items():
                keep_tlog = recorded if k == 0 and c == cpu else None
                procs[name].append(run_processes(args.scenario, args.duration, args.instance, c, keep_tlog))
                rtt[name].append(tcp_round_trip_us(c))
                crtt[name].append(compiled_round_trip_us(c))
            crc_us.append(crc_us_per_step())
            if k == 0:
                import recorded_peers

                chunks, answers = recorded_peers.read_steps(recorded)
            alone["sitl"].append(run_sitl_alone(args.scenario, args.duration, args.instance, cpu, answers))
            alone["flightstack"].append(run_flightstack_alone(args.scenario, args.duration, args.instance, cpu,
                                                              chunks))  # fmt: skip
            inproc.append(run_in_process(args.scenario, args.duration))
            nosock.append(run_without_sockets(args.scenario, args.duration, args.instance))
    rtf_in = statistics.median(inproc)
    ns = {k: statistics.median(r[k] for r in nosock) for k in nosock[0]}
    solo = {who: {k: statistics.median(r[k] for r in runs) for k in runs[0]} for who, runs in alone.items()}
    results = {}
    crc = statistics.median(crc_us)
    for name, runs in procs.items():
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        wire = med["encode_us"] + med["decode_us"] + med["transport_us"]
        wire_untimed = med["encode_us"] + med["decode_us"] + med["untimed_us"]
        results[name] = {"cpu": placements[name], "processes": med,
                         "ratio_in_process_over_processes": rtf_in / med["rtf"], "wire_share": wire / med["step_us"],
                         "wire_share_untimed": wire_untimed / med["step_us"],
                         "tcp_round_trip_us": statistics.median(rtt[name]),
                         "compiled_round_trip_us": statistics.median(crtt[name])}
        # the wire's share if encoding and decoding cost nothing and the hand-over only a bare round trip
        # (the rest of the step as measured): the least this transport allows at this step's own work
        rt, rest = results[name]["compiled_round_trip_us"], med["step_us"] - wire
        results[name]["wire_share_floor"] = rt / (rt + rest)
        # and with only the CRCs that MAVLink 2 requires left of encoding and decoding
        results[name]["crc_us"] = crc
        results[name]["wire_share_floor_crc"] = (rt + crc) / (rt + crc + rest)
    if args.json:
        print(json.dumps({"scenario": args.scenario, "duration_s": args.duration, "repeat": args.repeat,
                          "in_process_rtf": rtf_in, "without_sockets": ns, "placements": results,
                          "alone_against_recorded_peer": solo}, indent=1))
        return 0
    print(f"scenario {args.scenario}, {args.duration:g} s simulated, median of {args.repeat}")
    print(f"  in one process (closed loop): {rtf_in:6.1f} x real time")
    print(f"  the processes' Python step paths in one process, no sockets (runner, bridge, sim.tlog, vehicle "
          f"tick, GCS, gcs.tlog; the compiled loops need their sockets): {ns['rtf']:6.1f} x real time "
          f"({ns['step_us']:.0f} us per step)")
    for name, r in results.items():
        med = r["processes"]
        where = "not pinned" if r["cpu"] is None else f"both on CPU {r['cpu']}"
        print(f"  through the processes, {name} ({where}; TCP, GCS streaming):")
        print(f"    {med['rtf']:6.1f} x real time ({med['step_us']:.0f} us per step, "
              f"{med['gcs_messages']:.0f} GCS messages received); in-process / processes "
              f"{r['ratio_in_process_over_processes']:.2f}")
        print("    per step (us):")
        for k in ("physics", "sense", "control", "log", "loop", "encode", "decode", "transport"):
            print(f"      {k:10s} {med[k + '_us']:8.1f}   {100 * med[k + '_us'] / med['step_us']:5.1f} %")
        print(f"    on the wire (encode + decode + transport): {100 * r['wire_share']:.1f} % of a step "
              f"(counting the untimed loop code as transport too: {100 * r['wire_share_untimed']:.1f} %)")
        print(f"    a bare TCP round trip between two Python processes placed so: {r['tcp_round_trip_us']:.1f} us "
              f"({100 * r['tcp_round_trip_us'] / med['step_us']:.0f} % of this step); "
              f"moved as the compiled loops move them: {r['compiled_round_trip_us']:.1f} us")
        print(f"    with encoding and decoding free and the hand-over a bare compiled round trip, the wire would "
              f"still be {100 * r['wire_share_floor']:.1f} % of a step (the rest of the step as measured); with "
              f"only the frames' CRCs left of them ({r['crc_us']:.2f} us a step: every frame's CRC computed by "
              f"its sender and checked by its receiver), {100 * r['wire_share_floor_crc']:.1f} %")
    where = "not pinned" if cpu is None else f"both on CPU {cpu}"
    print(f"  each process alone, against a stand-in that replays the other's side of a recorded run "
          f"(scripts/recorded_peers.py; {where}):")
    print(f"    sitl alone:                          {solo['sitl']['rtf']:6.1f} x real time "
          f"({solo['sitl']['step_us']:.0f} us per step)")
    print(f"    flightstack alone (GCS streaming):   {solo['flightstack']['rtf']:6.1f} x real time "
          f"({solo['flightstack']['step_us']:.0f} us per step)")
    print("    (each is a ceiling for the pair: with the other process costing nothing, lockstep cannot be faster)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
