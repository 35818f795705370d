"""Logs survive SIGKILL: both processes are killed mid-flight with SIGKILL; every complete
record of sim.tlog and gcs.tlog written before the kill is readable by pymavlink, to the end of the file, and
at most a partial last record is lost.

The flight: start_sitl.sh --scenario paper-sim1 (instance 64) at --speed 0 with a ground station connected
and requesting the parameter list, so that gcs.tlog carries traffic in both directions.
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import time

import pytest

from protocol.mav import mavutil
from tests.robustness.rig import SitlRun, wait_for
from tests.system.procs import Procs

INST = 64


def child_pids(instance: int) -> list[int]:
    """Pids of the simulator and the flight stack of one instance (exactly one each)."""
    out = []
    for mod in ("sitl", "flightstack"):
        r = subprocess.run(["pgrep", "-f", "--", f"-m {mod} --instance {instance} "], capture_output=True, text=True)
        pids = [int(x) for x in r.stdout.split()]
        assert len(pids) == 1, (mod, pids)
        out += pids
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def scan_records(path: pathlib.Path) -> tuple[int, int]:
    """(complete records, bytes of a partial last record) of a tlog: 8-byte timestamp + one MAVLink frame."""
    data = path.read_bytes()
    i = n = 0
    while i < len(data):
        if i + 8 + 3 > len(data):
            return n, len(data) - i
        j = i + 8
        magic = data[j]
        assert magic in (0xFD, 0xFE), f"{path.name}: no frame start at byte {j} (record {n})"
        ln = data[j + 1] + (12 if magic == 0xFD else 8)
        if magic == 0xFD and data[j + 2] & 1:
            ln += 13
        if j + ln > len(data):
            return n, len(data) - i
        i = j + ln
        n += 1
    return n, 0


def read_all(path: pathlib.Path) -> tuple[int, int, int]:
    """(messages, BAD_DATA, last timestamp) as pymavlink reads the tlog to its end."""
    m = mavutil.mavlink_connection(str(path), dialect="aerial_manipulator")
    good = bad = 0
    last_ts = 0
    try:
        while True:
            msg = m.recv_msg()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                bad += 1
                continue
            good += 1
            ts = getattr(msg, "_timestamp", 0)
            assert ts >= last_ts - 1.0, f"{path.name}: timestamps go back at message {good}"
            last_ts = ts
    finally:
        m.close()
    return good, bad, last_ts


@pytest.mark.slow
def test_sigkill_mid_flight_keeps_every_complete_record(tmp_path):
    procs = Procs()
    try:
        run = SitlRun(procs, tmp_path, INST, speed=0.0, scenario="paper-sim1", duration=25.0, name="kill")
        g = run.gcs(heartbeat_hz=2.0)
        assert g.wait("HEARTBEAT", timeout_s=90) is not None, run.text()[-3000:]
        g.send(lambda mav: mav.param_request_list_send(run.sysid, 1))
        sim = run.log_dir / "sim.tlog"
        gcs = run.log_dir / "gcs.tlog"
        assert wait_for(lambda: sim.exists() and sim.stat().st_size > 3_000_000 and gcs.exists()
                        and gcs.stat().st_size > 30_000, 120), run.text()[-3000:]
        assert run.proc.poll() is None, "the run ended before the kill"
        pids = child_pids(INST)
        for pid in pids:  # simulator and flight stack, as close together as two system calls go
            os.kill(pid, signal.SIGKILL)
        t_kill = time.time()
        assert wait_for(lambda: not any(alive(p) for p in pids), 10)
        run.proc.wait(timeout=15)  # the launcher notices and exits
        run.close()
        for path in (sim, gcs):
            n, partial = scan_records(path)
            good, bad, last_ts = read_all(path)
            assert n > 300, (path.name, n)
            assert good == n, f"{path.name}: pymavlink read {good} of {n} complete records ({bad} BAD_DATA)"
            assert bad <= (1 if partial else 0), (path.name, bad, partial)
            assert last_ts <= t_kill + 1.0
    finally:
        procs.stop_all()
