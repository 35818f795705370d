"""Load for the GCS link: three ground stations at once plus a flood of valid MAVLink messages (default 20,000
per second) to the vehicle's GCS socket during a paper scenario in lockstep. Used by tests/robustness/test_load.py
(identity of the controller's outputs) and scripts/bench_load.py (real-time factor with and without the load).

The flood is benign on purpose (HEARTBEATs of a GCS, PARAM_REQUEST_READ, REQUEST_MESSAGE, TIMESYNC, commands
addressed to another system): the load must change nothing the controller computes, so any difference in
sim.tlog is a fault of the vehicle, not of the input.
"""

from __future__ import annotations

import contextlib
import pathlib
import re
import socket
import threading
import time

from protocol import ids
from protocol.mav import dialect
from tests.robustness.rig import Gcs, SitlRun
from tests.system.procs import Procs

M = dialect
FRAMES_PER_DATAGRAM = 10
HIL_ACTUATOR_CONTROLS = 93
ODOMETRY = 331


def flood_frames(sysid: int, n: int = 2000) -> list[bytes]:
    mav = M.MAVLink(None, 200, 190)
    out = []
    for k in range(n):
        kind = k % 5
        if kind == 0:
            m = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        elif kind == 1:
            m = M.MAVLink_param_request_read_message(sysid, 1, b"", k % 50)
        elif kind == 2:
            m = M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                                               0, 0, 0, 0, 0, 0)
        elif kind == 3:
            m = M.MAVLink_timesync_message(0, k)
        else:
            m = M.MAVLink_command_long_message((sysid + 50) % 250 + 1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        out.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


class Flood(threading.Thread):
    """`rate` messages per second to 127.0.0.1:port, FRAMES_PER_DATAGRAM per datagram, until stopped or
    `max_s` wall seconds have passed (bounded)."""

    def __init__(self, port: int, sysid: int, rate: float = 20_000.0, max_s: float = 120.0) -> None:
        super().__init__(daemon=True)
        self.port, self.rate, self.max_s = port, rate, max_s
        frames = flood_frames(sysid)
        k = FRAMES_PER_DATAGRAM
        self.datagrams = [b"".join(frames[i:i + k]) for i in range(0, len(frames), k)]
        self.sent_messages = 0
        self.stop_ev = threading.Event()
        self.elapsed_s = 0.0

    def run(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        j = 0
        try:
            while not self.stop_ev.is_set() and time.monotonic() - t0 < self.max_s:
                for _ in range(20):
                    with contextlib.suppress(OSError):
                        s.sendto(self.datagrams[j % len(self.datagrams)], ("127.0.0.1", self.port))
                        self.sent_messages += FRAMES_PER_DATAGRAM
                    j += 1
                ahead = t0 + self.sent_messages / self.rate - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
        finally:
            self.elapsed_s = time.monotonic() - t0
            s.close()


def sim_outputs(path: pathlib.Path) -> tuple[list[bytes], list[bytes]]:
    """Payloads of every HIL_ACTUATOR_CONTROLS and ODOMETRY record of a sim.tlog, in order."""
    data = path.read_bytes()
    act, odo = [], []
    i = 0
    while i + 8 + 10 <= len(data):
        j = i + 8
        ln = data[j + 1] + 12 + (13 if data[j + 2] & 1 else 0)
        if j + ln > len(data):
            break
        msgid = data[j + 7] | data[j + 8] << 8 | data[j + 9] << 16
        if msgid == HIL_ACTUATOR_CONTROLS:
            act.append(data[j + 10:j + ln - 2])
        elif msgid == ODOMETRY:
            odo.append(data[j + 10:j + ln - 2])
        i = j + ln
    return act, odo


def step_wall_s(text: str) -> float | None:
    """The simulator's lockstep wall time (its step profile), seconds."""
    m = re.search(r'step profile \{"steps": \d+, "wall_s": ([0-9.]+)', text)
    return float(m.group(1)) if m else None


def run_scenario(tmp: pathlib.Path, instance: int, scenario: str, duration_s: float, loaded: bool,
                 rate: float = 20_000.0, name: str = "run") -> dict:
    """One run at --speed 0; loaded: three ground stations (GCS port, API port, one talking first to the
    vehicle's GCS socket) and the flood to the vehicle's GCS socket from the first heartbeat to the end."""
    procs = Procs()
    flood = None
    stations: list[Gcs] = []
    try:
        run = SitlRun(procs, tmp, instance, speed=0.0, scenario=scenario, duration=duration_s, name=name)
        if loaded:
            stations = [run.gcs(heartbeat_hz=1.0), run.gcs(port=ids.api_port(instance), heartbeat_hz=1.0)]
            # the third station talks first: only once the vehicle's GCS socket exists (its first heartbeat
            # reached the first station), or its hello is lost and the short run may end before the next one
            stations[0].wait("HEARTBEAT", timeout_s=120)
            stations.append(run.gcs_to(ids.gcs_local_port(instance), heartbeat_hz=1.0))
            stations[2].send(lambda mav: mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            flood = Flood(ids.gcs_local_port(instance), run.sysid, rate)
            flood.start()
        rc = run.proc.wait(timeout=300)
        if flood is not None:
            flood.stop_ev.set()
            flood.join(timeout=5)
        text = run.text()
        heard = [len(g.since("HEARTBEAT")) for g in stations]
        run.close()
        act, odo = sim_outputs(run.log_dir / "sim.tlog")
        return {"rc": rc, "text": text, "act": act, "odo": odo, "wall_s": step_wall_s(text),
                "flood_messages": flood.sent_messages if flood else 0,
                "flood_rate": flood.sent_messages / flood.elapsed_s if flood and flood.elapsed_s else 0.0,
                "stations_heard": heard}
    finally:
        if flood is not None:
            flood.stop_ev.set()
        procs.stop_all()
