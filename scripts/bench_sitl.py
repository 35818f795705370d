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
    encode      MAVLink packing, both sides
    decode      MAVLink parsing, both sides
    transport   the rest of the round trip (socket calls, scheduling, the other process waking up)

`--cpu K` pins both processes to CPU K (a shared core hands over in a few us; two cores wake each other
in tens of us). `--repeat N` runs N times and prints medians.

    python scripts/bench_sitl.py [--scenario paper-sim1] [--duration 10] [--repeat 3] [--cpu 0]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]

from protocol import ids  # noqa: E402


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


def run_processes(scenario: str, duration: float, instance: int, cpu: int | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    pre = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
    with tempfile.TemporaryDirectory() as tmp:
        common = ["--instance", str(instance), "--scenario", scenario, "--duration", str(duration)]
        sitl = subprocess.Popen([sys.executable, "-m", "sitl", *common, "--speed", "0", "--log-dir", tmp],
                                env=env, stderr=subprocess.PIPE, text=True, preexec_fn=pre)
        fs = subprocess.Popen([sys.executable, "-m", "flightstack", *common, "--log-dir", tmp],
                              env=env, stderr=subprocess.PIPE, text=True, preexec_fn=pre)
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
    if sitl.returncode != 0 or fs.returncode != 0:
        raise SystemExit(f"run failed: sitl {sitl.returncode}, flightstack {fs.returncode}\n{sitl_err[-2000:]}"
                         f"\n{fs_err[-2000:]}")
    sp, fp = _profile(sitl_err, "step"), _profile(fs_err, "tick")
    wall = sp["wall_s"]
    step_us = 1e6 * wall / sp["steps"]
    fs_total = fp["decode_us"] + fp["tick_us"] + fp["encode_us"] + fp["send_us"]
    transport = sp["wait_us"] - sp["decode_us"] - fs_total + fp["send_us"]
    return {
        "rtf": duration / wall,
        "step_us": step_us,
        "physics_us": sp["physics_us"],
        "sense_us": sp["sense_us"],
        "log_us": sp["tlog_us"],
        "control_us": fp["tick_us"],
        "encode_us": sp["encode_us"] + fp["encode_us"],
        "decode_us": sp["decode_us"] + fp["decode_us"],
        "transport_us": transport,
        "gcs_messages": sum(counts.values()),
    }


def run_in_process(scenario: str, duration: float) -> float:
    import closed_loop

    loop = closed_loop.build(scenario)
    t0 = time.perf_counter()
    loop.run(duration, record=False)
    return duration / (time.perf_counter() - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-sim1", choices=sorted(ids.SCENARIO_DURATION_S))
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--instance", type=int, default=90)
    ap.add_argument("--cpu", type=int, default=None, help="pin both processes to this CPU")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    run_in_process(args.scenario, 0.2)  # compile / load the kernels
    procs, inproc = [], []
    for _ in range(args.repeat):
        procs.append(run_processes(args.scenario, args.duration, args.instance, args.cpu))
        inproc.append(run_in_process(args.scenario, args.duration))
    med = {k: statistics.median(r[k] for r in procs) for k in procs[0]}
    rtf_in = statistics.median(inproc)
    wire = med["encode_us"] + med["decode_us"] + med["transport_us"]
    result = {"scenario": args.scenario, "duration_s": args.duration, "repeat": args.repeat, "cpu": args.cpu,
              "processes": med, "in_process_rtf": rtf_in, "ratio_in_process_over_processes": rtf_in / med["rtf"],
              "wire_share": wire / med["step_us"]}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"scenario {args.scenario}, {args.duration:g} s simulated, median of {args.repeat}"
          f"{'' if args.cpu is None else f', both processes on CPU {args.cpu}'}")
    print(f"  through the processes (TCP, GCS streaming): {med['rtf']:6.1f} x real time "
          f"({med['step_us']:.0f} us per step, {med['gcs_messages']:.0f} GCS messages received)")
    print(f"  in one process (closed loop)              : {rtf_in:6.1f} x real time")
    print(f"  ratio in-process / processes              : {rtf_in / med['rtf']:6.2f}")
    print("  per step (us):")
    for k in ("physics", "sense", "control", "log", "encode", "decode", "transport"):
        print(f"    {k:10s} {med[k + '_us']:8.1f}   {100 * med[k + '_us'] / med['step_us']:5.1f} %")
    print(f"  on the wire (encode + decode + transport): {100 * wire / med['step_us']:.1f} % of a step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
