"""What long runs need from sim.tlog, through the real processes: `--sim-log-rate HZ` keeps the sim-link
messages of every (1000/HZ)-th step only (both in the compiled loop of --speed 0 and in the Python steps of a
paced run), `--sim-log-max-mb` stops the log (never the run) at its size, and the default stays the full 1 kHz
log. pymavlink reads every file."""

from __future__ import annotations

import collections
import json

import pytest

from protocol.mav import mavutil
from tests.system.procs import Procs, read_log, wait_exit

pytestmark = pytest.mark.slow


def run(tmp_path, name: str, *args: str) -> tuple[int | None, str]:
    p = Procs()
    try:
        proc = p.start_sitl_sh("--instance", "48", "--log-dir", str(tmp_path / name), *args,
                               log_path=tmp_path / f"{name}.txt")
        rc = wait_exit(proc, 240)
    finally:
        p.stop_all()
    return rc, read_log(tmp_path / f"{name}.txt")


def sensor_times(path) -> tuple[list[int], collections.Counter]:
    m = mavutil.mavlink_connection(str(path), dialect="aerial_manipulator")
    times, kinds = [], collections.Counter()
    while (msg := m.recv_match()) is not None:
        kinds[msg.get_type()] += 1
        if msg.get_type() == "HIL_SENSOR":
            times.append(msg.time_usec)
    m.close()
    return times, kinds


@pytest.mark.parametrize("speed", ["0", "4"])
def test_decimated_sim_log(tmp_path, speed):
    rc, out = run(tmp_path, "dec", "--speed", speed, "--duration", "2", "--sim-log-rate", "100")
    assert rc == 0, out[-3000:]
    times, kinds = sensor_times(tmp_path / "dec" / "sim.tlog")
    assert all(t % 10_000 == 0 for t in times), sorted({t % 10_000 for t in times})[:5]
    assert len(set(times)) == len(times) and 195 <= len(times) <= 201, len(times)
    assert kinds["HIL_ACTUATOR_CONTROLS"] == len(times)  # each kept step with both of its directions
    run_json = json.loads((tmp_path / "dec" / "run.json").read_text())
    assert run_json["sim_log_rate_hz"] == 100.0


def test_full_log_by_default_and_size_limit(tmp_path):
    rc, out = run(tmp_path, "full", "--speed", "0", "--duration", "1")
    assert rc == 0, out[-3000:]
    times, _ = sensor_times(tmp_path / "full" / "sim.tlog")
    assert times == list(range(0, 1_000_000, 1000))
    full_bytes = (tmp_path / "full" / "sim.tlog").stat().st_size

    rc, out = run(tmp_path, "cap", "--speed", "0", "--duration", "3", "--sim-log-max-mb", "0.3")
    assert rc == 0, out[-3000:]  # the run completes; only the log stopped
    size = (tmp_path / "cap" / "sim.tlog").stat().st_size
    assert 300_000 <= size <= 300_000 + full_bytes // 4, (size, full_bytes)  # at most one compiled call more
    assert "reached its size limit of 0.3 MB: logging stopped, the run goes on" in out
    times, _ = sensor_times(tmp_path / "cap" / "sim.tlog")  # what was written reads cleanly
    assert times and times == sorted(times) and times[-1] < 3_000_000


