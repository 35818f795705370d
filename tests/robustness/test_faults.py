"""Faults with a defined result and intact logs, against the real processes (start_sitl.sh, instances 60, 65-69).

- Offboard stream loss, then GCS link loss, in one flight at --speed 1 (a wall-clock setpoint stream needs
  simulated time to pass at wall rate): the offboard-loss failsafe holds with a STATUSTEXT, the GCS-loss
  failsafe (NAV_DLL_ACT=3) lands with a STATUSTEXT, the vehicle lands and disarms itself.
- A killed simulator in flight: the flight stack tells the ground station (STATUSTEXT, disarmed HEARTBEAT),
  exits non-zero; sim.tlog and gcs.tlog read to the end.
- A killed flight stack in flight: the simulator reports it and stops (as an ESC timeout would stop the
  rotors), exits non-zero; the logs read to the end.
  (Idle killed/stalled peers, a stalled flight stack and sim-link garbage: tests/system/test_sitl_lockstep.py
  and test_sitl_link_faults.py; they are not repeated here.)
- A log directory on a 1 MiB tmpfs that fills up mid-run: the control loop goes on to the end of the run in
  lockstep and the failure is reported; what was written reads back. A log directory that cannot be created:
  start_sitl.sh refuses at once naming it; the two processes started directly say so and fly without logs.
- The launcher itself SIGKILLed: the simulator and the flight stack must not run on as orphans.
- Delayed and reordered GCS traffic (a UDP relay between a pymavlink GCS and the vehicle, 50-400 ms random
  delay each way, so datagrams overtake each other): commands, parameters and a mission upload still work.
"""

from __future__ import annotations

import contextlib
import heapq
import os
import random
import re
import select
import signal
import socket
import subprocess
import threading
import time

import pytest

from protocol import ids
from protocol.mav import dialect
from tests.robustness.rig import NAN, Gcs, SitlRun, wait_for
from tests.robustness.test_logs_sigkill import read_all, scan_records
from tests.system.procs import Procs

M = dialect


@pytest.fixture
def procs():
    p = Procs()
    yield p
    p.stop_all()


def _pids(pattern: str) -> list[int]:
    r = subprocess.run(["pgrep", "-f", "--", pattern], capture_output=True, text=True)
    return [int(x) for x in r.stdout.split()]


def takeoff(g: Gcs, alt_m: float = 2.0) -> None:
    gp = g.wait("GLOBAL_POSITION_INT", timeout_s=30, since=0)
    assert gp is not None
    home_alt = (gp.alt - gp.relative_alt) * 1e-3
    ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (ack, g.texts())
    ack = g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home_alt + alt_m)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (ack, g.texts())
    assert g.wait("STATUSTEXT", lambda m: "Takeoff complete" in m.text, timeout_s=120, since=0), g.texts()


def mode(g: Gcs) -> tuple[int, int]:
    hb = g.wait("HEARTBEAT", timeout_s=10)
    assert hb is not None
    return ids.px4_mode_split(hb.custom_mode)


def armed(g: Gcs) -> bool:
    hb = g.wait("HEARTBEAT", timeout_s=10)
    return hb is not None and bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def logs_read_to_the_end(log_dir) -> None:
    for name in ("sim.tlog", "gcs.tlog"):
        path = log_dir / name
        n, partial = scan_records(path)
        good, bad, _ = read_all(path)
        assert n > 100 and good == n and bad <= (1 if partial else 0), (name, n, good, bad, partial)


@pytest.mark.slow
def test_offboard_loss_then_gcs_loss_hold_then_land(procs, tmp_path):
    run = SitlRun(procs, tmp_path, 65, "--param", "NAV_DLL_ACT=3", "--param", "COM_DL_LOSS_T=3", speed=1.0,
                  name="fs")
    g = run.gcs(heartbeat_hz=5.0)
    try:
        assert g.wait("HEARTBEAT", timeout_s=90) is not None, run.text()[-3000:]
        takeoff(g, 2.0)
        lp = g.wait("LOCAL_POSITION_NED", timeout_s=10)
        target = (lp.x, lp.y, lp.z)
        stop = threading.Event()

        def stream():
            while not stop.wait(0.05):  # 20 Hz, PX4 wants > 2 Hz
                g.send(lambda mav: mav.set_position_target_local_ned_send(
                    0, run.sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, *target, 0, 0, 0, 0, 0, 0, 0,
                    0))

        t = threading.Thread(target=stream, daemon=True)
        t.start()
        time.sleep(2.5)
        ack = g.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ids.PX4_MAIN_OFFBOARD, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (ack, g.texts())
        assert wait_for(lambda: mode(g)[0] == ids.PX4_MAIN_OFFBOARD, 10)
        i = g.mark()
        stop.set()
        t.join()
        m = g.wait("STATUSTEXT", lambda m: "Failsafe" in m.text and "ffboard" in m.text, timeout_s=20, since=i)
        assert m is not None, g.texts(i)
        assert "hold" in m.text.lower(), m.text
        assert wait_for(lambda: mode(g) == (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LOITER), 10), mode(g)
        assert armed(g)
        # GCS link loss: the ground station stops its heartbeat, keeps listening
        i = g.mark()
        g.heartbeat_hz = 0.0
        m = g.wait("STATUSTEXT", lambda m: "Failsafe" in m.text and "GCS" in m.text, timeout_s=30, since=i)
        assert m is not None, g.texts(i)
        assert "land" in m.text.lower(), m.text
        assert wait_for(lambda: mode(g) == (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LAND), 10), mode(g)
        assert wait_for(lambda: not armed(g), 90), g.texts(i)  # landed and disarmed itself
        assert run.proc.poll() is None
    finally:
        run.close()
        procs.stop_all()
    logs_read_to_the_end(run.log_dir)


def _start_flying(procs, tmp_path, inst: int, name: str):
    run = SitlRun(procs, tmp_path, inst, speed=0.0, name=name)
    g = run.gcs(heartbeat_hz=2.0)
    assert g.wait("HEARTBEAT", timeout_s=90) is not None, run.text()[-3000:]
    takeoff(g, 2.0)
    sitl = _pids(f"-m sitl --instance {inst} ")
    fs = _pids(f"-m flightstack --instance {inst} ")
    assert len(sitl) == 1 and len(fs) == 1, (sitl, fs)
    return run, g, sitl[0], fs[0]


@pytest.mark.slow
def test_killed_simulator_in_flight_is_reported_to_the_ground_station(procs, tmp_path):
    run, g, sitl_pid, fs_pid = _start_flying(procs, tmp_path, 66, "ks")
    i = g.mark()
    os.kill(sitl_pid, signal.SIGKILL)
    m, j = g.wait("STATUSTEXT", lambda m: "sim link lost" in m.text, timeout_s=10, since=i, with_index=True)
    assert m is not None, g.texts(i)
    # the heartbeat sent with the news (it can reach the ground station's reader just after the text)
    hb = g.wait("HEARTBEAT", timeout_s=5, since=j)
    assert hb is not None and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "heartbeat still armed"
    rc = run.proc.wait(timeout=20)
    assert not any(h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for _, h in g.since("HEARTBEAT", j))
    run.close()
    assert rc not in (0, None)
    text = run.text()
    assert "simulator" in text and "Traceback" not in text, text[-3000:]
    logs_read_to_the_end(run.log_dir)


@pytest.mark.slow
def test_killed_flight_stack_in_flight_stops_the_simulator(procs, tmp_path):
    run, g, sitl_pid, fs_pid = _start_flying(procs, tmp_path, 67, "kf")
    os.kill(fs_pid, signal.SIGKILL)
    rc = run.proc.wait(timeout=20)
    run.close()
    assert rc not in (0, None)
    text = run.text()
    sitl_lines = "\n".join(x for x in text.splitlines() if x.startswith("[sitl]"))
    assert re.search(r"flight stack.*(closed|lost|stalled)|(closed|lost).*flight stack", sitl_lines), sitl_lines[-2000:]
    assert "Traceback" not in text
    logs_read_to_the_end(run.log_dir)


@pytest.fixture
def small_fs(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip()}); the injected-error path is "
                    "covered by the unwritable-directory case")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_log_filesystem_mid_run_the_loop_goes_on(procs, tmp_path, small_fs):
    log_dir = small_fs / "run"
    out = tmp_path / "full.out"
    p = procs.start_sitl_sh("--instance", "68", "--speed", "0", "--scenario", "paper-sim1", "--duration", "6",
                            "--log-dir", str(log_dir), "--headless", log_path=out)
    rc = p.wait(timeout=180)
    text = out.read_text(errors="replace")
    assert "run ended at t = 6.000 s after 6000 steps: completed" in text, text[-3000:]  # lockstep to the end
    assert re.search(r"write failed.*No space left", text), text[-3000:]  # reported
    assert "Traceback" not in text, text[-3000:]
    assert rc == 0, f"exit {rc}: {text[-2000:]}"
    n, partial = scan_records(log_dir / "sim.tlog")
    good, bad, _ = read_all(log_dir / "sim.tlog")
    assert n > 1000 and good == n and bad <= (1 if partial else 0), (n, good, bad, partial)


def _blocked_dir(tmp_path) -> str:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    return str(blocker / "logs")


def test_log_directory_that_cannot_be_created_is_refused_by_the_launcher(procs, tmp_path):
    """start_sitl.sh refuses at once with a message naming the folder: a defined, clean exit."""
    bad = _blocked_dir(tmp_path)
    out = tmp_path / "nodir.out"
    p = procs.start_sitl_sh("--instance", "69", "--speed", "0", "--scenario", "paper-sim1", "--duration", "1",
                            "--log-dir", bad, "--headless", log_path=out)
    rc = p.wait(timeout=60)
    text = out.read_text(errors="replace")
    assert rc != 0 and bad in text and "Traceback" not in text, (rc, text[-2000:])


def test_log_directory_that_cannot_be_created_the_processes_fly_without_logs(procs, tmp_path):
    """The two processes started directly with an impossible --log-dir: each says so and the run completes in
    lockstep without logs (the simulator: "running without sim.tlog"; the flight stack: "(continuing)")."""
    bad = _blocked_dir(tmp_path)
    s_out, f_out = tmp_path / "s.out", tmp_path / "f.out"
    s = procs.sitl("--instance", "69", "--speed", "0", "--scenario", "paper-sim1", "--duration", "1",
                   "--log-dir", bad, "--start-timeout", "60", log_path=s_out)
    f = procs.flightstack("--instance", "69", "--scenario", "paper-sim1", "--duration", "1", "--log-dir", bad,
                          log_path=f_out)
    rc_f = f.wait(timeout=120)
    ft = f_out.read_text(errors="replace")
    assert rc_f == 0, f"flight stack exit {rc_f}: {ft[-1500:]}"
    assert s.wait(timeout=30) == 0, s_out.read_text()[-2000:]
    st = s_out.read_text(errors="replace")
    assert "run ended at t = 1.000 s after 1000 steps: completed" in st, st[-2000:]
    assert "cannot write" in st and "Traceback" not in st, st[-2000:]
    assert "cannot" in ft and "Traceback" not in ft, ft[-2000:]


# --- delayed and reordered GCS traffic --------------------------------------------------------------------
class Relay(threading.Thread):
    """UDP relay: vehicle <-> relay <-> client, each datagram delayed by a random 50-400 ms (so later datagrams
    overtake earlier ones). Binds the GCS port of the instance (where the vehicle sends); the client listens on
    `client_port`; the client's answers come back to the relay's second socket and go to the vehicle's port."""

    def __init__(self, instance: int, client_port: int, seed: int = 7) -> None:
        super().__init__(daemon=True)
        self.v_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.v_sock.bind(("127.0.0.1", ids.GCS_PORT))
        self.c_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.c_sock.bind(("127.0.0.1", 0))
        self.vehicle = ("127.0.0.1", ids.gcs_local_port(instance))
        self.client = ("127.0.0.1", client_port)
        self.rng = random.Random(seed)
        self.heap: list = []
        self.n = 0
        self.reordered = 0
        self._last_release = {0: 0.0, 1: 0.0}
        self.stop_ev = threading.Event()

    def run(self) -> None:
        deadline = time.monotonic() + 300  # bounded
        while not self.stop_ev.is_set() and time.monotonic() < deadline:
            now = time.monotonic()
            while self.heap and self.heap[0][0] <= now:
                _, _, sock, data, addr = heapq.heappop(self.heap)
                with contextlib.suppress(OSError):
                    sock.sendto(data, addr)
            wait = 0.005 if not self.heap else max(0.0, min(0.005, self.heap[0][0] - now))
            r, _, _ = select.select([self.v_sock, self.c_sock], [], [], wait)
            for s in r:
                data, _ = s.recvfrom(65535)
                d = 0 if s is self.v_sock else 1
                release = time.monotonic() + self.rng.uniform(0.05, 0.4)
                if release < self._last_release[d]:
                    self.reordered += 1
                self._last_release[d] = max(self._last_release[d], release)
                out_sock, addr = (self.c_sock, self.client) if d == 0 else (self.v_sock, self.vehicle)
                self.n += 1
                heapq.heappush(self.heap, (release, self.n, out_sock, data, addr))

    def close(self) -> None:
        self.stop_ev.set()
        self.join(timeout=5)
        self.v_sock.close()
        self.c_sock.close()


@pytest.mark.slow
def test_delayed_and_reordered_gcs_traffic(procs, tmp_path):
    inst = 60
    # at real-time speed: the relay's delays are wall time, and so must be the vehicle's timers (at --speed 0
    # the preflight auto-disarm's 10 s of simulated time can pass while the takeoff command is in the relay)
    run = SitlRun(procs, tmp_path, inst, speed=1.0, name="relay")
    client_port = 24000 + inst
    relay = Relay(inst, client_port)
    relay.start()
    g = Gcs(f"udpin:127.0.0.1:{client_port}", run.sysid, heartbeat_hz=2.0)
    try:
        assert g.wait("HEARTBEAT", timeout_s=90) is not None, run.text()[-3000:]
        # commands (COMMAND_ACK arrives late, possibly after later telemetry)
        ack = g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        # parameters: a set and read back
        pv = g.param_set("MPC_XY_CRUISE", 1.5)
        assert pv is not None and abs(pv.param_value - 1.5) < 1e-6
        # a mission upload through the delaying link: the vehicle's MISSION_REQUEST_INT retries and our answers
        # arrive out of order; it must end with a MISSION_ACK (accepted, or a clean error) and a consistent mission
        items = [(M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 10000 * k, 0, -3.0) for k in range(4)]
        i = g.mark()
        g.send(lambda mav: mav.mission_count_send(run.sysid, 1, len(items), 0))
        result = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            r, i = g.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout_s=10, since=i,
                          with_index=True)
            if r is None:
                break
            if r.get_type() == "MISSION_ACK":
                result = r.type
                break
            fr, c, p1, p2, p3, p4, x, y, z = items[r.seq]
            g.send(lambda mav, r=r, fr=fr, c=c, p=(p1, p2, p3, p4), x=x, y=y, z=z:
                   mav.mission_item_int_send(run.sysid, 1, r.seq, fr, c, 0, 1, *p, x, y, z, 0))
        assert result is not None, "the upload neither completed nor failed"
        assert result in (M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_INVALID_SEQUENCE, M.MAV_MISSION_OPERATION_CANCELLED,
                          M.MAV_MISSION_ERROR), result
        # arm and take off through the relay
        takeoff(g, 2.0)
        assert relay.reordered > 0, "the relay reordered nothing"
        assert run.proc.poll() is None
    finally:
        g.close()
        relay.close()
        run.close()
        procs.stop_all()
    assert "Traceback" not in run.text()


def test_sigkill_of_the_launcher_leaves_no_orphans(procs, tmp_path):
    """start_sitl.sh's launcher killed with SIGKILL (it cannot forward anything): the simulator and the flight
    stack must not run on as orphans; the flight stack's sim link or a parent-death signal should end them
    within a few seconds."""
    inst = 75
    run = SitlRun(procs, tmp_path, inst, speed=1.0, name="orphan")
    g = run.gcs()
    try:
        assert g.wait("HEARTBEAT", timeout_s=90) is not None, run.text()[-3000:]
        children = _pids(f"-m sitl --instance {inst} ") + _pids(f"-m flightstack --instance {inst} ")
        assert len(children) == 2, children
        os.kill(run.proc.pid, signal.SIGKILL)
        run.proc.wait(timeout=10)

        def gone() -> bool:
            return not (_pids(f"-m sitl --instance {inst} ") or _pids(f"-m flightstack --instance {inst} "))

        ok = wait_for(gone, 10)
    finally:
        run.close()
        for pid in _pids(f"-m sitl --instance {inst} ") + _pids(f"-m flightstack --instance {inst} "):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)  # our own orphans, by pid
    assert ok, "the simulator and the flight stack still run 10 s after their launcher was SIGKILLed"
