#!/usr/bin/env python3
"""Benchmark the .tlog reader against pymavlink, and `log analyze` on a one-hour 1 kHz sim.tlog.

Writes (or reuses, cached in /tmp) a sim.tlog-like file of DURATION simulated seconds at 1 kHz with the
sim link's mix as a real sim.tlog holds it: every step HIL_SENSOR, ODOMETRY, JOINT_STATE, CONTACT_WRENCH,
DISTURBANCE_TRUTH (simulator) and HIL_ACTUATOR_CONTROLS, CONTROLLER_STATUS (flight stack); HIL_STATE_QUATERNION
at 50 Hz, HIL_GPS at 10 Hz, FORCE_TARGET at 1 Hz, and the flight stack's one HEARTBEAT at the start.
The file is generated in bulk: per message type a numpy structured array of
payloads, header bytes, and CRCs computed by a compiled kernel (full-length MAVLink 2 packets).

Then prints:
- decode throughput (messages/s) of ground.logs.reader (whole file, every field of every message; median
  of --repeat runs) and of pymavlink's `mavutil.mavlink_connection(file)` + recv_match loop on a file of
  the first --pymavlink-messages messages (median of --repeat runs, rate extrapolated; the whole file is
  out of reach: pymavlink's mmap log reader indexes the file when it opens it, ~50 us per message
  here), and their ratio;
- that both decoded the same values on that prefix file (every field of every message);
- wall time, CPU and peak RSS (os.wait4 of each child) of `log analyze`, `log plot` and `log report` (and
  `log export --format mcap` with --commands) on the file, each cold (its columnar cache removed first) and warm
  (the cache the cold run built, and the analysis kept in it).

Targets: ratio >= 20; one-hour file: analyze cold <= 10 s, warm <= 2 s, peak RSS <= 500 MB for every
command (issue 23); run with --duration 14400 for the four-hour file (peak RSS within 10 % of one hour's).

    python scripts/bench_log.py [--duration 3600] [--file FILE] [--repeat 3] [--pymavlink-messages 50000]
                                [--commands-only] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ground.logs import _scan, crosscheck, reader  # noqa: E402
from ground.logs.reader import SCHEMA_BY_NAME, read_tlog  # noqa: E402

T0_UNIX_US = 1_760_000_000_000_000
BLOCK_STEPS = 20_000  # steps generated at once (divisible by the 20, 100 and 1000 step periods)

PER_STEP = [  # (message, sysid, compid) in the order of one lockstep exchange
    ("HIL_SENSOR", 1, 51),
    ("ODOMETRY", 1, 51),
    ("JOINT_STATE", 1, 51),
    ("CONTACT_WRENCH", 1, 51),
    ("DISTURBANCE_TRUTH", 1, 51),
    ("HIL_ACTUATOR_CONTROLS", 1, 1),
    ("CONTROLLER_STATUS", 1, 1),
]


def _packets(name: str, sysid: int, compid: int, payload: np.ndarray, t_log_us: np.ndarray, seq0: int) -> np.ndarray:
    """(n, 8 + 10 + L + 2) uint8: tlog timestamp + MAVLink 2 packet for each payload row."""
    schema = SCHEMA_BY_NAME[name]
    n = payload.shape[0]
    L = schema.width
    raw = payload.view(np.uint8).reshape(n, L)
    rec = np.empty((n, 8 + 10 + L + 2), dtype=np.uint8)
    rec[:, :8] = t_log_us.astype(">u8").view(np.uint8).reshape(n, 8)
    rec[:, 8] = 0xFD
    rec[:, 9] = L
    rec[:, 10] = 0
    rec[:, 11] = 0
    rec[:, 12] = (seq0 + np.arange(n)) & 0xFF
    rec[:, 13] = sysid
    rec[:, 14] = compid
    rec[:, 15] = schema.msgid & 0xFF
    rec[:, 16] = (schema.msgid >> 8) & 0xFF
    rec[:, 17] = schema.msgid >> 16
    rec[:, 18 : 18 + L] = raw
    crc = np.empty(n, dtype=np.int64)
    _scan.crc_rows(rec, 9, 18 + L, schema.crc_extra, crc)
    rec[:, 18 + L] = crc & 0xFF
    rec[:, 19 + L] = crc >> 8
    return rec


def _payloads(step0: int, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Field values of n steps from step0: a Sim 1 spiral with small errors, contact after 2 s."""
    k = step0 + np.arange(n)
    t_us = k * 1000
    t = t_us * 1e-6
    out = {}
    z = lambda name: np.zeros(n, dtype=SCHEMA_BY_NAME[name].dtype)  # noqa: E731
    ref = np.stack([np.sin(0.5 * t), -np.cos(0.5 * t), -2.0 - 0.01 * t], axis=1)  # NED: 2 m up, climbing
    err = np.stack([0.01 * np.sin(2 * np.pi * t), 0.005 * np.cos(2 * np.pi * t), 0.002 + 0 * t], axis=1)
    hs = z("HIL_SENSOR")
    hs["time_usec"] = t_us
    hs["xacc"], hs["yacc"], hs["zacc"] = rng.normal(0, 0.05, (3, n))
    hs["zacc"] -= 9.81
    hs["xgyro"], hs["ygyro"], hs["zgyro"] = rng.normal(0, 0.01, (3, n))
    hs["abs_pressure"] = 1013.0
    hs["temperature"] = 20.0
    hs["fields_updated"] = 0x1FFF
    out["HIL_SENSOR"] = hs
    od = z("ODOMETRY")
    od["time_usec"] = t_us
    od["x"], od["y"], od["z"] = (ref - err).T
    yaw = 0.1 + 0.01 * np.sin(t)
    od["q"] = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)
    od["vx"], od["vy"] = 0.5 * np.cos(0.5 * t), 0.5 * np.sin(0.5 * t)
    od["pose_covariance"] = np.nan
    od["velocity_covariance"] = np.nan
    od["frame_id"] = od["child_frame_id"] = 1
    od["estimator_type"] = 6
    od["quality"] = 100
    out["ODOMETRY"] = od
    js = z("JOINT_STATE")
    js["time_usec"] = t_us
    js["position"] = np.stack([0.3 * np.sin(t), 0.2 * np.sin(t)], axis=1)
    js["velocity"] = np.stack([0.3 * np.cos(t), 0.2 * np.cos(t)], axis=1)
    js["torque"] = 0.1
    out["JOINT_STATE"] = js
    inc = t >= 2.0
    fn = np.where(inc, 4.0 - 0.1 * np.sin(2 * np.pi * t), 0.0)
    cw = z("CONTACT_WRENCH")
    cw["time_usec"] = t_us
    cw["force_ned"] = np.stack([0 * t, 0.3 * fn, -fn], axis=1)
    cw["normal_force"] = fn
    cw["in_contact"] = inc
    out["CONTACT_WRENCH"] = cw
    dt = z("DISTURBANCE_TRUTH")
    dt["time_usec"] = t_us
    dt["lumped_force"] = np.stack([0.1 * np.sin(t), 0.3 * fn, 0.4905 + 0 * t], axis=1)
    dt["lumped_torque"] = np.stack([0.01 + 0 * t, -0.02 * np.cos(t), 0 * t], axis=1)
    dt["arm_force"] = np.stack([0 * t, 0.3 * fn, 0 * t], axis=1)
    out["DISTURBANCE_TRUTH"] = dt
    hac = z("HIL_ACTUATOR_CONTROLS")
    hac["time_usec"] = t_us
    c = np.zeros((n, 16))
    c[:, :4] = 0.573 + 0.001 * rng.normal(0, 1, (n, 4))
    c[:, 4] = 0.001 * np.sin(t)
    hac["controls"] = c
    hac["mode"] = 128
    hac["flags"] = 1
    out["HIL_ACTUATOR_CONTROLS"] = hac
    cs = z("CONTROLLER_STATUS")
    cs["time_usec"] = t_us
    cs["pos_ref"] = ref
    cs["vel_ref"] = np.stack([0.5 * np.cos(0.5 * t), 0.5 * np.sin(0.5 * t), -0.01 + 0 * t], axis=1)
    cs["att_ref"] = np.stack([0 * t, 0 * t, yaw + 0.001], axis=1)
    cs["sliding"][:, :3] = err * 0.1
    cs["dob_force"] = dt["lumped_force"] + 0.01
    cs["dob_torque"] = dt["lumped_torque"]
    cs["wrench"][:, 0] = 24.0
    cs["saturated"] = (np.sin(0.01 * t) > 0.999).astype(np.uint8)
    cs["dob_enabled"] = 0x3F
    out["CONTROLLER_STATUS"] = cs
    return out


def _low_rate(step0: int, n_steps: int, period: int, name: str) -> np.ndarray:
    k = step0 + np.arange(0, n_steps, period)
    m = np.zeros(k.size, dtype=SCHEMA_BY_NAME[name].dtype)
    t_us = k * 1000
    if name == "HIL_STATE_QUATERNION":
        m["time_usec"] = t_us
        m["attitude_quaternion"] = [1, 0, 0, 0]
        m["lat"], m["lon"], m["alt"] = 473977420, 85455940, 488000
    elif name == "HIL_GPS":
        m["time_usec"] = t_us
        m["fix_type"] = 3
        m["lat"], m["lon"], m["alt"] = 473977420, 85455940, 488000
        m["eph"] = m["epv"] = 100
        m["satellites_visible"] = 10
    elif name == "HEARTBEAT":  # the flight stack's one sim-link heartbeat: no mode (flightstack/sim_link.py)
        m["type"], m["autopilot"], m["base_mode"] = 2, 12, 0
        m["system_status"], m["mavlink_version"] = 4, 3
    elif name == "FORCE_TARGET":  # the flight stack's force target, once a second (flightstack/sim_link.py)
        m["time_usec"] = t_us
        m["force"] = np.where(t_us >= 1_000_000, 4.0, 0.0)
    return m


def write_bench_log(path: str, duration_s: float, seed: int = 0) -> int:
    """Write the benchmark sim.tlog; returns the number of messages."""
    rng = np.random.default_rng(seed)
    n_total = int(round(duration_s * 1000))
    seq = {}
    count = 0
    tmp = path + ".part"
    with open(tmp, "wb") as f:
        f.write(_packets("HEARTBEAT", 1, 1, _low_rate(0, 1, 1, "HEARTBEAT"), np.array([T0_UNIX_US]), 0).tobytes())
        count += 1
        for step0 in range(0, n_total, BLOCK_STEPS):
            n = min(BLOCK_STEPS, n_total - step0)
            t_log = T0_UNIX_US + (step0 + np.arange(n)) * 1000
            pay = _payloads(step0, n, rng)
            rows = []
            for name, sy, co in PER_STEP:
                rows.append(_packets(name, sy, co, pay[name], t_log + 20 * len(rows), seq.get((sy, co), 0)))
                seq[(sy, co)] = seq.get((sy, co), 0) + n
            block = np.concatenate(rows, axis=1)  # (n, bytes of one step)
            # lower-rate messages lead their group of steps: 50 Hz, then 10 Hz, then 1 Hz
            for name, period, sy, co in (
                ("HIL_STATE_QUATERNION", 20, 1, 51),
                ("HIL_GPS", 100, 1, 51),
                ("FORCE_TARGET", 1000, 1, 1),
            ):
                if n % period:
                    break
                g = n // period
                pk = _packets(name, sy, co, _low_rate(step0, n, period, name), t_log[::period], 0)
                block = np.concatenate([pk, block.reshape(g, -1)], axis=1)
            f.write(block.tobytes())
            count += n * len(PER_STEP) + n // 20 + n // 100 + n // 1000
    os.replace(tmp, path)
    return count


def _time_reader(path: str, repeat: int) -> tuple[list[float], int]:
    times = []
    n = 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        d = read_tlog(path)
        times.append(time.perf_counter() - t0)
        print(f"reader run: {times[-1]:.1f} s, load {os.getloadavg()[0]:.1f}", file=sys.stderr)
        n = d.stats.records
        del d
    return times, n


def write_prefix(path: str, n_msgs: int, out: str) -> int:
    """Copy the first n_msgs records of a clean .tlog to `out` (cut at a record boundary); returns the count."""
    with open(path, "rb") as f:
        data = np.frombuffer(f.read(n_msgs * _scan.MAX_RECORD), dtype=np.uint8)
    rows = data.size // _scan.MIN_RECORD + 1
    arrs = [np.empty(rows, dtype=t) for t in (np.int64, np.int32, np.int32, np.uint64, np.uint8, np.uint8)]
    state = np.array([1, 0, 0], dtype=np.uint64)
    k, stop, _, n_unknown = _scan.frame_records(
        data,
        data.size,
        False,
        reader._CRC_EXTRA,
        state,
        np.zeros(_scan.N_COUNTERS, dtype=np.int64),
        np.zeros(_scan.N_IDS, dtype=np.int64),
        *arrs,
    )
    k = min(k, n_msgs)
    end = int(arrs[0][k - 1] + arrs[1][k - 1] + 2)  # payload offset + length + CRC (unsigned packets)
    with open(out, "wb") as f:
        f.write(data[:end].tobytes())
    return k


def _time_pymavlink(path: str, repeat: int) -> tuple[list[float], crosscheck.PymavlinkRead]:
    """pymavlink's whole loop on `path`: mavlink_connection(file) (for a .tlog it builds an index over the
    file when it opens) and recv_match until the end."""
    times = []
    ref = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        ref = crosscheck.read_with_pymavlink(path)
        times.append(time.perf_counter() - t0)
    return times, ref


def _time_command(args: list[str]) -> dict:
    """Wall time, CPU and peak RSS of one `python -m ground.logs ...` child (os.wait4: this child's own
    rusage), its exit code and the load average at the end."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "ground.logs", *args], cwd=str(ROOT), env=env, stdout=out,
                             stderr=err)  # fmt: skip
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        stderr = err.read().decode(errors="replace")
    return {
        "wall_s": wall,
        "cpu_s": ru.ru_utime + ru.ru_stime,
        "peak_rss_mb": ru.ru_maxrss / 1024.0,
        "exit": p.returncode,
        "load_avg_1min": os.getloadavg()[0],
        "stderr": stderr.strip()[-300:],
    }


def time_log_commands(path: str, commands=("analyze", "plot", "report")) -> dict:
    """Each log command on `path`, cold (its columnar cache removed first) and warm (the cache the cold run
    built), in child processes; the cache folder is removed at the end."""
    from ground.logs import cache  # noqa: PLC0415

    out: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench_log_out") as d:
        for cmd in commands:
            if cmd == "analyze":
                args = [cmd, path, "--json"]
            elif cmd == "export":
                args = [cmd, path, "--format", "mcap", "--out", os.path.join(d, "export.mcap")]
            else:
                args = [cmd, path, "--out", os.path.join(d, cmd)]
            for kind in ("cold", "warm"):
                if kind == "cold":
                    cache.clear(path)
                r = _time_command(args)
                out[f"{cmd}_{kind}"] = r
                print(f"{cmd} {kind}: {r['wall_s']:.1f} s, peak RSS {r['peak_rss_mb']:.0f} MB, exit {r['exit']}",
                      file=sys.stderr)  # fmt: skip
    cache.clear(path)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--file", help="benchmark this .tlog instead of the generated one")
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated seconds to generate (default 3600)")
    ap.add_argument("--cache", default="/tmp/am_bench_sim_{d}s.tlog", help="where the generated file is cached")
    ap.add_argument("--repeat", type=int, default=3, help="runs per measurement; medians are reported")
    ap.add_argument(
        "--pymavlink-messages",
        type=int,
        default=100_000,
        help="messages pymavlink decodes per run (a prefix of the file; its rate is extrapolated)",
    )
    ap.add_argument("--no-analyze", action="store_true", help="skip timing the log commands")
    ap.add_argument("--commands-only", action="store_true", help="time only the log commands (not the reader)")
    ap.add_argument("--commands", default="analyze,plot,report",
                    help="the log commands to time (default analyze,plot,report; export too)")  # fmt: skip
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)

    res: dict = {}
    if args.file:
        path = args.file
    else:
        path = args.cache.format(d=int(args.duration))
        if not os.path.exists(path):
            t0 = time.perf_counter()
            n = write_bench_log(path, args.duration)
            res["generate_s"] = time.perf_counter() - t0
            print(
                f"wrote {path}: {n} messages, {os.path.getsize(path) / 1e9:.2f} GB in {res['generate_s']:.1f} s",
                file=sys.stderr,
            )
    res["file"] = path
    res["file_gb"] = os.path.getsize(path) / 1e9

    # the log commands first, each in a child process whose peak RSS is its own
    if not args.no_analyze:
        res["commands"] = time_log_commands(path, tuple(c for c in args.commands.split(",") if c))
    if args.commands_only:
        return _report_commands(res, args.json)

    prefix = path + f".prefix{args.pymavlink_messages}.tlog"
    n_prefix = write_prefix(path, args.pymavlink_messages, prefix)
    read_tlog(prefix)  # warm-up: load the compiled kernels from numba's cache before timing
    times, n_ours = _time_reader(path, args.repeat)
    res["reader_s"] = statistics.median(times)
    res["reader_runs_s"] = times
    res["messages"] = n_ours
    res["reader_msgs_per_s"] = n_ours / res["reader_s"]

    ptimes, ref = _time_pymavlink(prefix, args.repeat)
    res["pymavlink_file"] = prefix
    res["pymavlink_messages"] = ref.n
    res["pymavlink_s"] = statistics.median(ptimes)
    res["pymavlink_msgs_per_s"] = ref.n / res["pymavlink_s"]
    res["ratio"] = res["reader_msgs_per_s"] / res["pymavlink_msgs_per_s"]
    res["pymavlink_full_file_estimate_s"] = n_ours / res["pymavlink_msgs_per_s"]

    # identical values: our reader and pymavlink on the same prefix file, every field of every message
    ours = read_tlog(prefix)
    problems = crosscheck.compare(ours, ref)
    if ours.stats.records != n_prefix:
        problems.append(f"prefix: {ours.stats.records} records, expected {n_prefix}")
    res["identical_on_prefix"] = not problems
    res["mismatches"] = problems[:20]
    del ours
    os.remove(prefix)
    res["bench_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    ok = res["ratio"] >= 20 and res["identical_on_prefix"]
    if "commands" in res:
        ok = ok and _command_targets(res)
    res["targets_met"] = ok
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"file: {path} ({res['file_gb']:.2f} GB, {n_ours} messages)")
        print(
            f"ground.logs.reader: {res['reader_msgs_per_s'] / 1e6:.2f} M msg/s "
            f"(median of {len(times)}: {res['reader_s']:.2f} s for the whole file)"
        )
        print(
            f"pymavlink mavlink_connection + recv_match: {res['pymavlink_msgs_per_s'] / 1e3:.1f} k msg/s "
            f"(median of {len(ptimes)} runs on a file of the first {ref.n} messages; pymavlink indexes a .tlog "
            f"when it opens it; the whole file would take ~{res['pymavlink_full_file_estimate_s']:.0f} s)"
        )
        print(f"ratio: {res['ratio']:.0f}x (target >= 20x)")
        print(
            f"decoded values identical on the prefix: {res['identical_on_prefix']}"
            + ("" if not problems else f" ({problems[:3]})")
        )
        if "commands" in res:
            _print_commands(res)
        print("targets met" if ok else "TARGETS NOT MET")
    return 0 if ok else 1


TARGET_COLD_S, TARGET_WARM_S, TARGET_RSS_MB = 10.0, 2.0, 500.0  # issue 23, for the one-hour file


def _command_targets(res: dict) -> bool:
    """Targets of issue 23 (one-hour file): analyze cold <= 10 s, warm <= 2 s; every command <= 500 MB."""
    c = res["commands"]
    ok = all(r["exit"] == 0 and r["peak_rss_mb"] <= TARGET_RSS_MB for r in c.values())
    if "analyze_cold" in c:
        ok = ok and c["analyze_cold"]["wall_s"] <= TARGET_COLD_S and c["analyze_warm"]["wall_s"] <= TARGET_WARM_S
    return ok


def _print_commands(res: dict) -> None:
    print(f"log commands on {res['file']} ({res['file_gb']:.2f} GB; this machine's {os.cpu_count()} cores shared "
          f"with other sessions):")  # fmt: skip
    for k, r in res["commands"].items():
        print(f"  {k:<14} {r['wall_s']:7.1f} s wall {r['cpu_s']:7.1f} s CPU  peak RSS {r['peak_rss_mb']:6.0f} MB  "
              f"exit {r['exit']}  load {r['load_avg_1min']:.1f}")  # fmt: skip
    print(f"  targets (one-hour file): analyze cold <= {TARGET_COLD_S:.0f} s, warm <= {TARGET_WARM_S:.0f} s, "
          f"peak RSS <= {TARGET_RSS_MB:.0f} MB for every command")  # fmt: skip


def _report_commands(res: dict, as_json: bool) -> int:
    ok = _command_targets(res) if "commands" in res else True
    res["targets_met"] = ok
    if as_json:
        print(json.dumps(res, indent=2))
    else:
        if "commands" in res:
            _print_commands(res)
        print("targets met" if ok else "TARGETS NOT MET")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
