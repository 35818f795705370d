"""Helpers of the robustness suites: the real SITL (start_sitl.sh), a listening ground station that records
everything with wall-clock stamps, and small MAVLink frame builders for hostile input.

    procs = Procs()
    run = SitlRun(procs, tmp_path, instance=60, speed=1, scenario="hover", duration=12)
    gcs = run.gcs()                                 # pymavlink udpin on the GCS port, reader thread
    gcs.wait("HEARTBEAT", timeout_s=60)
    ack = gcs.command(M.MAV_CMD_NAV_LAND)           # COMMAND_ACK or None
    ...
    procs.stop_all()

Everything is loopback only; every wait is bounded in wall time.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import socket
import threading
import time

from protocol import ids
from protocol.mav import dialect, mavutil
from tests.system.procs import Procs, read_log
from tests.udp import big_receive_buffer

M = dialect
NAN = float("nan")
HOVER_TARGET_NED = (0.0, 0.0, -2.0)  # flightstack/scenarios.py: climb to 2 m over 5 s, then hold
HOVER_SETTLED_MS = 7000  # simulated time after which the hover scenario holds its target
MAX_KEPT = 400_000  # messages a Gcs keeps by default (the oldest quarter goes when it has more)


class Tracker:
    """Online figures of one vehicle's stream, updated by the reader thread as messages arrive: HEARTBEAT
    count and longest gaps (wall, and simulated by the latest time_boot_ms), hover error after `after_ms`."""

    def __init__(self, after_ms: int = HOVER_SETTLED_MS, target=HOVER_TARGET_NED) -> None:
        self.after_ms, self.target = after_ms, target
        self.heartbeats = 0
        self.gap_wall_s = self.gap_sim_s = 0.0
        self.err_m = 0.0
        self.positions = 0
        self.sim_ms: int | None = None
        self._last_wall: float | None = None
        self._last_sim: int | None = None

    def add(self, t: float, m) -> None:
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None:
            self.sim_ms = tb
        typ = m.get_type()
        if typ == "HEARTBEAT":
            self.heartbeats += 1
            if self._last_wall is not None:
                self.gap_wall_s = max(self.gap_wall_s, t - self._last_wall)
            if self._last_sim is not None and self.sim_ms is not None:
                self.gap_sim_s = max(self.gap_sim_s, (self.sim_ms - self._last_sim) * 1e-3)
            self._last_wall, self._last_sim = t, self.sim_ms
        elif typ == "LOCAL_POSITION_NED" and m.time_boot_ms >= self.after_ms:
            self.err_m = max(self.err_m, math.dist((m.x, m.y, m.z), self.target))
            self.positions += 1


class Gcs:
    """A pymavlink ground station: `udpin` on a port where the vehicle sends (default: the GCS port of the
    instance), or `udpout` toward one of the vehicle's own ports. A reader thread stores every message with
    its wall time; `wait` scans them from a cursor."""

    def __init__(self, url: str, sysid: int, source_system: int = 255, source_component: int = 190,
                 heartbeat_hz: float = 0.0) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                               dialect="aerial_manipulator")
        self.max_kept = MAX_KEPT  # messages kept for `wait`/`since`; the oldest quarter goes when full
        self.rcvbuf_bytes = big_receive_buffer(self.conn)  # a reader in Python beside floods: see tests/udp.py
        self.sysid = sysid
        self.udpin = url.startswith("udpin")
        self.mav = self.conn.mav
        self.msgs: list[tuple[float, object]] = []
        self.base = 0  # absolute index of msgs[0] (the oldest are dropped past MAX_KEPT)
        self.tracker: Tracker | None = None  # online figures, for runs longer than the kept messages
        self.cv = threading.Condition()
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self.heartbeat_hz = heartbeat_hz
        self.bad = 0
        self._t = threading.Thread(target=self._read, name=f"gcs-{url}", daemon=True)
        self._t.start()
        self._hb = threading.Thread(target=self._beat, name="gcs-hb", daemon=True)
        self._hb.start()

    # --- threads ----------------------------------------------------------------------------------------
    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.2)
            except Exception:  # noqa: BLE001 - a closed socket at shutdown, or a parse error
                if self._stop.is_set():
                    return
                self.bad += 1
                continue
            if m is None:
                continue
            if m.get_type() == "BAD_DATA":
                self.bad += 1
                continue
            now = time.monotonic()
            if self.tracker is not None and m.get_srcSystem() == self.sysid:
                self.tracker.add(now, m)
            with self.cv:
                self.msgs.append((now, m))
                if len(self.msgs) > self.max_kept:
                    drop = self.max_kept // 4
                    del self.msgs[:drop]
                    self.base += drop
                self.cv.notify_all()

    def _beat(self) -> None:
        while not self._stop.wait(0.05):
            hz = self.heartbeat_hz
            if hz > 0 and self.conn_ready():
                self.send(lambda mav: mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                self._stop.wait(1.0 / hz)

    def conn_ready(self) -> bool:
        """udpin connections can send only once the vehicle has been heard."""
        c = self.conn
        return not self.udpin or bool(getattr(c, "clients", None)) or getattr(c, "last_address", None) is not None

    def send(self, fn) -> None:
        with self._send_lock:
            fn(self.mav)

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=2)
        self._hb.join(timeout=2)
        with contextlib.suppress(Exception):
            self.conn.close()

    # --- queries ---------------------------------------------------------------------------------------
    def mark(self) -> int:
        with self.cv:
            return self.base + len(self.msgs)

    def wait(self, types, cond=None, timeout_s: float = 15.0, since: int | None = None, with_index: bool = False):
        """First message of `types` (str or list) from index `since` (default: from now) with cond(m);
        with_index: (message, index after it) so that a caller can go on scanning from there."""
        if isinstance(types, str):
            types = (types,)
        i = self.mark() if since is None else since
        deadline = time.monotonic() + timeout_s
        with self.cv:
            while True:
                i = max(i, self.base)
                while i < self.base + len(self.msgs):
                    m = self.msgs[i - self.base][1]
                    i += 1
                    if m.get_type() in types and m.get_srcSystem() == self.sysid and (cond is None or cond(m)):
                        return (m, i) if with_index else m
                left = deadline - time.monotonic()
                if left <= 0:
                    return (None, i) if with_index else None
                self.cv.wait(min(left, 0.2))

    def since(self, types, start: int = 0) -> list[tuple[float, object]]:
        if isinstance(types, str):
            types = (types,)
        with self.cv:
            return [(t, m) for t, m in self.msgs[max(0, start - self.base):]
                    if m.get_type() in types and m.get_srcSystem() == self.sysid]

    def texts(self, start: int = 0) -> list[str]:
        return [m.text for _, m in self.since("STATUSTEXT", start)]

    def command(self, cmd: int, *params: float, timeout_s: float = 10.0, target: int | None = None,
                compid: int = 1, use_int: bool = False, frame: int = 0, x: int = 0, y: int = 0,
                z: float = 0.0):
        """COMMAND_LONG (or COMMAND_INT) and its COMMAND_ACK (None on timeout)."""
        p = [*params] + [0.0] * (7 - len(params))
        ts = self.sysid if target is None else target
        i = self.mark()
        if use_int:
            self.send(lambda mav: mav.command_int_send(ts, compid, frame, cmd, 0, 0, *p[:4], x, y, z))
        else:
            self.send(lambda mav: mav.command_long_send(ts, compid, cmd, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout_s, since=i)

    def param_set(self, name: str, value: float, ptype: int = M.MAV_PARAM_TYPE_REAL32, timeout_s: float = 10.0):
        i = self.mark()
        self.send(lambda mav: mav.param_set_send(self.sysid, 1, name.encode(), value, ptype))
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s, since=i)

    def param_get(self, name: str, timeout_s: float = 10.0):
        i = self.mark()
        self.send(lambda mav: mav.param_request_read_send(self.sysid, 1, name.encode(), -1))
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s, since=i)


def hover_error_m(gcs: Gcs, start: int = 0, after_ms: int = HOVER_SETTLED_MS,
                  target=HOVER_TARGET_NED) -> tuple[float, int]:
    """(max |pos - target| over LOCAL_POSITION_NED with time_boot_ms >= after_ms, number of samples)."""
    err, n = 0.0, 0
    for _, m in gcs.since("LOCAL_POSITION_NED", start):
        if m.time_boot_ms >= after_ms:
            err = max(err, math.dist((m.x, m.y, m.z), target))
            n += 1
    return err, n


def heartbeat_gaps(gcs: Gcs, start: int = 0) -> tuple[float, float]:
    """(longest wall gap between HEARTBEATs, longest simulated gap by the time_boot_ms of the latest
    timestamped stream message seen before each heartbeat), seconds."""
    wall, sim = 0.0, 0.0
    last_wall = last_sim = None
    cur_ms = None
    with gcs.cv:
        msgs = list(gcs.msgs[max(0, start - gcs.base):])
    for t, m in msgs:
        if m.get_srcSystem() != gcs.sysid:
            continue
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None:
            cur_ms = tb
        if m.get_type() == "HEARTBEAT":
            if last_wall is not None:
                wall = max(wall, t - last_wall)
            if last_sim is not None and cur_ms is not None:
                sim = max(sim, (cur_ms - last_sim) * 1e-3)
            last_wall, last_sim = t, cur_ms
    return wall, sim


class SitlRun:
    """scripts/start_sitl.sh of one instance in a test; its processes end with `procs.stop_all()`."""

    def __init__(self, procs: Procs, tmp_path: pathlib.Path, instance: int, *args: str, speed: float = 0.0,
                 scenario: str | None = None, duration: float | None = None, name: str = "run") -> None:
        self.instance = instance
        self.sysid = ids.vehicle_sysid(instance)
        self.log_dir = tmp_path / name
        self.out = tmp_path / f"{name}.out"
        a = ["--instance", str(instance), "--speed", str(speed), "--log-dir", str(self.log_dir), "--headless"]
        if scenario:
            a += ["--scenario", scenario]
        if duration is not None:
            a += ["--duration", str(duration)]
        self.proc = procs.start_sitl_sh(*a, *args, log_path=self.out)
        self._gcs: list[Gcs] = []
        procs.on_stop.append(self.close)  # its ground stations' sockets, even when the test fails

    def gcs(self, port: int | None = None, heartbeat_hz: float = 0.0, source_system: int = 255) -> Gcs:
        """A ground station listening on the GCS port of the instance (or `port`)."""
        port = ids.GCS_PORT if port is None else port
        g = Gcs(f"udpin:127.0.0.1:{port}", self.sysid, source_system=source_system, heartbeat_hz=heartbeat_hz)
        self._gcs.append(g)
        return g

    def gcs_to(self, vehicle_port: int, heartbeat_hz: float = 0.0, source_system: int = 254) -> Gcs:
        """A ground station that talks first, to one of the vehicle's own ports (18570+N or 14580+N)."""
        g = Gcs(f"udpout:127.0.0.1:{vehicle_port}", self.sysid, source_system=source_system,
                heartbeat_hz=heartbeat_hz)
        self._gcs.append(g)
        return g

    def text(self) -> str:
        return read_log(self.out)

    def close(self) -> None:
        for g in self._gcs:
            g.close()


def wait_for(cond, timeout_s: float, step_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())


def udp_sender() -> socket.socket:
    return socket.socket(socket.AF_INET, socket.SOCK_DGRAM)


def raw_v2(msgid: int, payload: bytes, sysid: int = 255, compid: int = 190, seq: int = 0,
           crc_extra: int | None = None, incompat: int = 0, length: int | None = None) -> bytes:
    """A MAVLink 2 frame with any id and payload; the CRC uses the id's CRC_EXTRA (or `crc_extra`)."""
    import struct

    from protocol import codec

    ln = len(payload) if length is None else length
    hdr = struct.pack("<BBBBBBBHB", 0xFD, ln & 0xFF, incompat, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF,
                      msgid >> 16)
    extra = crc_extra if crc_extra is not None else codec.CRC_EXTRA.get(msgid, 0)
    crc = codec.x25crc(bytes((extra,)), codec.x25crc(payload, codec.x25crc(hdr[1:])))
    return hdr + payload + struct.pack("<H", crc)
