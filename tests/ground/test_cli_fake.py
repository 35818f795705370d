"""The ground CLI against a scripted fake vehicle over real UDP loopback (no SITL needed).

`FakeVehicle` is a small pymavlink peer in a thread: it heartbeats as a PX4 quadrotor, streams the telemetry the
CLI reads, ACKs or denies commands (with STATUSTEXT reasons, as PX4 does), runs a toy contact-task state machine
and answers the mission and parameter protocols. Its clock (time_boot_ms) runs `speed` times wall time so that
durations on the vehicle's clock pass quickly. The tests call `ground.cli.main()` in-process (fast) and a few run
the real console entry point as a subprocess.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import struct
import subprocess
import threading
import time

import pytest

from ground import cli
from protocol import ids, missionfiles
from protocol.mav import dialect
from tests.ground.cli_env import ENV, PY, ROOT

HOME = (47.397742, 8.545594, 488.0)  # lat deg, lon deg, alt m AMSL
SYSID = 21  # as instance 20
R_EARTH = 6378137.0  # WGS-84, as protocol.geodetic


def local_from_global(lat: float, lon: float) -> tuple[float, float]:
    la0 = math.radians(HOME[0])
    return (math.radians(lat - HOME[0]) * R_EARTH, math.radians(lon - HOME[1]) * R_EARTH * math.cos(la0))


class FakeVehicle:
    def __init__(self, speed: float = 10.0, signing_key: bytes | None = None, zenoh_url: str | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.peers: set = set()
        self.zlink = None
        if zenoh_url is not None:  # the vehicle's side of a zenoh GCS link (role=sim) instead of UDP
            from protocol.links import open_link

            self.zlink = open_link(zenoh_url)
        self.lock = threading.Lock()
        self.mav = dialect.MAVLink(self, srcSystem=SYSID, srcComponent=1)
        self.mav.robust_parsing = True
        self.signing_key = signing_key
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.allow_unsigned_callback = lambda _m, msgid: msgid == 0  # heartbeats only
        self.speed = speed
        self.t0 = time.monotonic()
        self.armed = False
        self.custom_mode = ids.px4_custom_mode(ids.PX4_MAIN_POSCTL)
        self.pos = [0.0, 0.0, 0.0]
        self.target = [0.0, 0.0, 0.0]
        self.landed = True
        self.force_target = 0.0  # the active (CONTACT_STATUS) target: 0 out of contact, like the real vehicle
        self.stored_force = 0.0
        self.force = 0.0
        self.in_contact = False
        self.contact_state = dialect.AM_CONTACT_STATE_IDLE
        self.contact_plan: list = []  # (state, sim duration s)
        self.contact_t = 0.0
        self.slide = (0.0, 0.0)
        self.slide_origin = (0.0, 0.0)
        self.retract = True
        self.fail_contact = False
        self.deny: dict[int, str] = {}  # command -> STATUSTEXT reason (ACK DENIED)
        self.ignore: set[int] = set()  # commands never answered
        self.received: list = []  # commands received (msg)
        self.mission: list = []
        self.upload: list | None = None
        self.upload_count = 0
        self.reject_command = 9999  # mission items with this command are rejected
        self.mission_seq = None
        self.mission_t = 0.0
        self.params = {
            "NTSM_K1": [1.5, dialect.MAV_PARAM_TYPE_REAL32, 0.0, 10.0],
            "MIS_TAKEOFF_ALT": [2.5, dialect.MAV_PARAM_TYPE_REAL32, 0.5, 100.0],
            "AM_SLIDE_SPEED": [0.2, dialect.MAV_PARAM_TYPE_REAL32, 0.01, 1.0],
            "COM_RC_IN_MODE": [4, dialect.MAV_PARAM_TYPE_INT32, 0, 4],
        }
        self.param_sets: list = []
        self.silent = False
        self.drop: dict[str, int] = {}  # packets to lose: name -> how many times
        self.flipped = False
        self.stop_evt = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    # pymavlink file-like
    def write(self, data: bytes) -> None:
        if self.zlink is not None:
            self.zlink.send(bytes(data))
            return
        for p in list(self.peers):
            with contextlib.suppress(OSError):
                self.sock.sendto(bytes(data), p)

    def start(self) -> FakeVehicle:
        self.thread.start()
        return self

    def stop(self) -> None:
        self.stop_evt.set()
        self.thread.join(2.0)
        self.sock.close()
        if self.zlink is not None:
            self.zlink.close()

    @property
    def sim_s(self) -> float:
        return (time.monotonic() - self.t0) * self.speed

    def text(self, sev: int, s: str) -> None:
        if len(s) < 50:
            self.mav.statustext_send(sev, s.encode())
            return
        self.text_id = getattr(self, "text_id", 0) + 1  # MAVLink 2 chunks: 50 characters each, same id
        chunks = [s[i:i + 50] for i in range(0, len(s), 50)]
        if len(chunks[-1]) == 50:
            chunks.append("")
        for k, c in enumerate(chunks):
            self.mav.statustext_send(sev, c.encode(), self.text_id, k)

    # --- loop ---
    def _run(self) -> None:
        last_tel = 0.0
        last_hb = 0.0
        last_t = self.sim_s
        while not self.stop_evt.is_set():
            try:
                if self.zlink is not None:
                    data = self.zlink.recv(0.01)
                    if data:
                        self.peers.add("zenoh")
                else:
                    data, addr = self.sock.recvfrom(65536)
                    self.peers.add(addr)
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() != "BAD_DATA":
                        self._handle(m)
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                break
            t = self.sim_s
            self._step(t - last_t)
            last_t = t
            now = time.monotonic()
            if self.silent or not self.peers:
                continue
            if now - last_hb > 0.1:
                last_hb = now
                self._heartbeat()
            if now - last_tel > 0.05:
                last_tel = now
                self._telemetry()

    def _heartbeat(self) -> None:
        base = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (dialect.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.mav.heartbeat_send(dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4, base, self.custom_mode,
                                dialect.MAV_STATE_ACTIVE if self.armed else dialect.MAV_STATE_STANDBY)

    def _telemetry(self) -> None:
        tb = int(self.sim_s * 1000)
        p = self.pos
        self.mav.local_position_ned_send(tb, p[0], p[1], p[2], 0.0, 0.0, 0.0)
        self.mav.attitude_send(tb, 3.0 if self.flipped else 0.01, -0.02, 0.5, 0, 0, 0)
        self.mav.extended_sys_state_send(0, dialect.MAV_LANDED_STATE_ON_GROUND if self.landed
                                         else dialect.MAV_LANDED_STATE_IN_AIR)
        self.mav.sys_status_send(1, 1, 1, 500, 16200, -1, 90, 0, 0, 0, 0, 0, 0)
        self.mav.global_position_int_send(tb, int(HOME[0] * 1e7), int(HOME[1] * 1e7),
                                          int((HOME[2] - p[2]) * 1000), int(-p[2] * 1000), 0, 0, 0, 0)
        self.mav.contact_status_send(tb * 1000, self.force_target, self.force, 0.0, [0.1, 0.2],
                                     self.contact_state, int(self.in_contact))
        self.mav.controller_status_send(tb * 1000, p, [0, 0, 0], [0, 0, 0], [0] * 6, [0.1, -0.2, 0.3],
                                        [0, 0, 0], [10, 0, 0, 0], 0, 0x3F)
        if self.mission_seq is not None:
            self.mav.mission_current_send(self.mission_seq)

    def _step(self, dt: float) -> None:
        if self.armed:
            for i in range(3):
                e = self.target[i] - self.pos[i]
                self.pos[i] += max(-2.0 * dt, min(2.0 * dt, e))
            self.landed = self.pos[2] > -0.02 and self.target[2] >= 0.0
        if self.custom_mode == ids.px4_custom_mode(ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LAND) and self.landed \
                and self.armed:
            self.armed = False
            self.text(dialect.MAV_SEVERITY_INFO, "Landing detected")
        self._contact_step(dt)
        self._mission_step()

    def _contact_step(self, dt: float) -> None:
        if not self.contact_plan:
            return
        self.contact_t += dt
        state, dur = self.contact_plan[0]
        self.contact_state = state
        if state == dialect.AM_CONTACT_STATE_ENGAGE:
            self.in_contact = True
            self.force = self.force_target * min(1.0, self.contact_t / dur)
        elif state == dialect.AM_CONTACT_STATE_SLIDE:
            f = min(1.0, self.contact_t / dur)
            self.target[0] = self.slide_origin[0] + f * self.slide[0]
            self.target[1] = self.slide_origin[1] + f * self.slide[1]
            self.force = self.force_target + 0.05 * math.sin(self.contact_t * 20)
        elif state == dialect.AM_CONTACT_STATE_RETRACT:
            self.in_contact = False
            self.force = self.force_target = 0.0
        elif state == dialect.AM_CONTACT_STATE_FAILED:
            self.text(dialect.MAV_SEVERITY_CRITICAL, "Contact task failed: force limit exceeded")
            self.in_contact, self.force, self.contact_plan = False, 0.0, []
            return
        if self.contact_t >= dur:
            self.contact_t = 0.0
            self.contact_plan.pop(0)
            if self.contact_plan and self.contact_plan[0][0] == dialect.AM_CONTACT_STATE_SLIDE:
                self.slide_origin = (self.pos[0], self.pos[1])
            if not self.contact_plan:
                self.contact_state = dialect.AM_CONTACT_STATE_DONE if self.retract \
                    else dialect.AM_CONTACT_STATE_SLIDE

    def _mission_step(self) -> None:
        if self.mission_seq is None:
            return
        if self.sim_s - self.mission_t >= 1.0:
            self.mav.mission_item_reached_send(self.mission_seq)
            self.mission_t = self.sim_s
            if self.mission_seq + 1 < len(self.mission):
                self.mission_seq += 1
            else:
                self.mission_seq = None

    # --- protocols ---
    def _ack(self, cmd: int, result: int) -> None:
        self.mav.command_ack_send(cmd, result, 0, 0, 255, 190)

    def _handle(self, m) -> None:
        t = m.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(m)
        elif t == "MISSION_COUNT":
            if self.drop.get("MISSION_COUNT", 0) > 0:  # a lost packet: the ground station must resend
                self.drop["MISSION_COUNT"] -= 1
                return
            self.upload = [None] * m.count
            self.upload_count = m.count
            if m.count == 0:
                self.mission = []
                self.mav.mission_ack_send(255, 190, dialect.MAV_MISSION_ACCEPTED, 0)
                return
            self.mav.mission_request_int_send(255, 190, 0, 0)
        elif t == "MISSION_ITEM_INT" and self.upload is not None:
            if m.command == self.reject_command:
                self.text(dialect.MAV_SEVERITY_WARNING, f"Mission item {m.seq}: unsupported command {m.command}")
                self.mav.mission_ack_send(255, 190, dialect.MAV_MISSION_UNSUPPORTED, 0)
                self.upload = None
                return
            self.upload[m.seq] = m
            if m.seq + 1 < self.upload_count:
                self.mav.mission_request_int_send(255, 190, m.seq + 1, 0)
            else:
                self.mission = self.upload
                self.upload = None
                self.mav.mission_ack_send(255, 190, dialect.MAV_MISSION_ACCEPTED, 0)
        elif t == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(255, 190, len(self.mission), 0)
        elif t == "MISSION_REQUEST_INT":
            if self.drop.get(f"MISSION_ITEM_{m.seq}", 0) > 0:
                self.drop[f"MISSION_ITEM_{m.seq}"] -= 1
                return
            it = self.mission[m.seq]
            self.mav.mission_item_int_send(255, 190, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1,
                                           it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)
        elif t == "MISSION_CLEAR_ALL":
            self.mission = []
            self.mav.mission_ack_send(255, 190, dialect.MAV_MISSION_ACCEPTED, 0)
        elif t == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                if self.drop.get(f"PARAM_{i}", 0) > 0:
                    self.drop[f"PARAM_{i}"] -= 1
                    continue
                self._param_value(name, i)
        elif t == "PARAM_REQUEST_READ":
            pid = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else m.param_id
            names = list(self.params)
            if m.param_index >= 0 and m.param_index < len(names):
                self._param_value(names[m.param_index], m.param_index)
            elif pid in self.params:
                self._param_value(pid, names.index(pid))
        elif t == "PARAM_SET":
            pid = m.param_id.rstrip("\x00")
            if pid not in self.params:
                self.text(dialect.MAV_SEVERITY_WARNING, f"unknown parameter {pid}")
                return
            p = self.params[pid]
            val = m.param_value
            if p[1] == dialect.MAV_PARAM_TYPE_INT32:
                val = struct.unpack("<i", struct.pack("<f", val))[0]
            if p[2] <= val <= p[3]:
                p[0] = val
                self.param_sets.append((pid, val))
            else:
                self.text(dialect.MAV_SEVERITY_WARNING, f"{pid}: {val:g} out of range [{p[2]:g}, {p[3]:g}]")
            self._param_value(pid, list(self.params).index(pid))

    def _param_value(self, name: str, index: int) -> None:
        v, ptype = self.params[name][:2]
        wire = struct.unpack("<f", struct.pack("<i", int(v)))[0] if ptype == dialect.MAV_PARAM_TYPE_INT32 else v
        self.mav.param_value_send(name.encode(), wire, ptype, len(self.params), index)

    def _command(self, m) -> None:
        c = m.command
        self.received.append(m)
        if c in self.ignore:
            return
        if c in self.deny:
            self.text(dialect.MAV_SEVERITY_CRITICAL, self.deny[c])
            self._ack(c, dialect.MAV_RESULT_DENIED)
            return
        auto = lambda sub: ids.px4_custom_mode(ids.PX4_MAIN_AUTO, sub)  # noqa: E731
        if c == dialect.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 0 and not self.landed and m.param2 != 21196:
                self.text(dialect.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
            self.armed = m.param1 == 1
        elif c == dialect.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                self.text(dialect.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
            alt = m.param7 - HOME[2]
            if alt < self.params["MIS_TAKEOFF_ALT"][0]:  # PX4 raises it to MIS_TAKEOFF_ALT
                alt = self.params["MIS_TAKEOFF_ALT"][0]
                self.text(dialect.MAV_SEVERITY_WARNING, f"Using minimum takeoff altitude: {alt:.2f} m")
            self.target[2] = -alt
            self.custom_mode = auto(ids.PX4_AUTO_TAKEOFF)
        elif c == dialect.MAV_CMD_NAV_LAND:
            self.target[2] = 0.0
            self.custom_mode = auto(ids.PX4_AUTO_LAND)
        elif c == dialect.MAV_CMD_DO_REPOSITION:
            if m.get_type() != "COMMAND_INT":
                self._ack(c, dialect.MAV_RESULT_UNSUPPORTED)
                return
            n, e = local_from_global(m.x * 1e-7, m.y * 1e-7)
            self.target = [n, e, -(m.z - HOME[2])]
            self.custom_mode = auto(ids.PX4_AUTO_LOITER)
        elif c == dialect.MAV_CMD_DO_SET_MODE:
            main, sub = int(m.param2), int(m.param3)
            if main not in (1, 2, 3, 4, 5, 6, 7):
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
            self.custom_mode = ids.px4_custom_mode(main, sub if main == ids.PX4_MAIN_AUTO else 0)
        elif c == dialect.MAV_CMD_AM_SET_FORCE_TARGET:
            if not m.param1 >= 0:
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
            self.stored_force = m.param1
            if self.contact_plan:
                self.force_target = m.param1
        elif c == dialect.MAV_CMD_AM_CONTACT_TASK:
            if m.param1 == 0 and self.stored_force <= 0:  # 0: the stored target, as the real vehicle reads it
                self.text(dialect.MAV_SEVERITY_WARNING, "Contact denied: no force target set")
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
            self.force_target = m.param1 or self.stored_force
            self.slide = (m.param2, m.param3)
            self.retract = m.param5 >= 0.5
            self.contact_t = 0.0
            if self.fail_contact:
                self.contact_plan = [(dialect.AM_CONTACT_STATE_APPROACH, 0.5), (dialect.AM_CONTACT_STATE_FAILED, 0.1)]
            else:
                self.contact_plan = [(dialect.AM_CONTACT_STATE_APPROACH, 0.5), (dialect.AM_CONTACT_STATE_ENGAGE, 1.0),
                                     (dialect.AM_CONTACT_STATE_SLIDE, 3.0)]
                if self.retract:
                    self.contact_plan.append((dialect.AM_CONTACT_STATE_RETRACT, 0.5))
            self.custom_mode = auto(ids.PX4_AUTO_CONTACT)
        elif c == dialect.MAV_CMD_AM_SET_CONTACT_PLANE:
            if m.param3 > 0.5:  # a ceiling: its outward normal points down (NED +D)
                self.text(dialect.MAV_SEVERITY_WARNING, "Contact plane denied: the arm cannot push along the "
                          "plane's normal: joint 1 would need 2.42 rad, beyond ARM_Q1_MAX 1.90 rad")  # fmt: skip
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
        elif c == dialect.MAV_CMD_AM_CONTACT_RETRACT:
            self.contact_plan = [(dialect.AM_CONTACT_STATE_RETRACT, 0.5)]
            self.retract = True
        elif c == dialect.MAV_CMD_AM_TRAJECTORY:
            self.custom_mode = auto(getattr(ids, "PX4_AUTO_TRAJECTORY", 21))
        elif c == dialect.MAV_CMD_MISSION_START:
            if not self.mission:
                self.text(dialect.MAV_SEVERITY_CRITICAL, "Mission start denied: no mission")
                self._ack(c, dialect.MAV_RESULT_DENIED)
                return
            self.custom_mode = auto(ids.PX4_AUTO_MISSION)
            self.mission_seq = int(m.param1)
            self.mission_t = self.sim_s
        elif c == dialect.MAV_CMD_REQUEST_MESSAGE:
            mid = int(m.param1)
            if mid == dialect.MAVLINK_MSG_ID_HOME_POSITION:
                self.mav.home_position_send(int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1000), 0, 0, 0,
                                            [1, 0, 0, 0], 0, 0, 0)
            elif mid == dialect.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
                self.mav.gps_global_origin_send(int(HOME[0] * 1e7), int(HOME[1] * 1e7), int(HOME[2] * 1000))
            elif mid == dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                caps = (dialect.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                        | dialect.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
                self.mav.autopilot_version_send(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)
            else:
                self._ack(c, dialect.MAV_RESULT_UNSUPPORTED)
                return
        else:
            self._ack(c, dialect.MAV_RESULT_UNSUPPORTED)
            return
        self._ack(c, dialect.MAV_RESULT_ACCEPTED)


@pytest.fixture
def fake():
    fv = FakeVehicle().start()
    yield fv
    fv.stop()


def run(fake: FakeVehicle, *args: str, capsys=None, timeout: float = 3.0):
    """ground.cli.main in-process against the fake (udpout to its port); (exit code, stdout, stderr)."""
    argv = ["--connect", f"udpout:127.0.0.1:{fake.port}", "--timeout", str(timeout), *args]
    rc = cli.main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def run_json(fake, *args, capsys, timeout: float = 3.0):
    rc, out, err = run(fake, "--json", *args, capsys=capsys, timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    return rc, json.loads(lines[-1]), err


# --- connection, status ---------------------------------------------------------------------------------------
def test_status_snapshot_json(fake, capsys):
    rc, obj, _ = run_json(fake, "status", capsys=capsys)
    assert rc == 0 and obj["ok"] and obj["outcome"] == "ok"
    assert obj["sysid"] == SYSID and obj["mode"] == "POSCTL" and obj["armed"] is False
    assert obj["landed_state"] == "ON_GROUND"
    assert obj["pos_ned_m"] == [0.0, 0.0, 0.0]
    assert obj["attitude_deg"]["pitch"] == pytest.approx(math.degrees(-0.02), abs=0.01)
    assert obj["battery"]["remaining_pct"] == 90
    assert obj["contact"]["state"] == "IDLE" and obj["contact"]["force_target_n"] == 0.0
    assert obj["observer"]["dob_force_ned_n"] == pytest.approx([0.1, -0.2, 0.3])
    assert obj["failsafes"] == []


def test_status_text_and_options_after_the_command(fake, capsys):
    rc, out, _ = run(fake, "status", "--sysid", str(SYSID), capsys=capsys)
    assert rc == 0
    assert "mode POSCTL" in out and "position NED" in out and "contact" in out and "failsafes      none" in out


def test_wrong_sysid_is_no_connection(fake, capsys):
    t0 = time.monotonic()
    rc, out, err = run(fake, "--sysid", "99", "status", capsys=capsys, timeout=1.0)
    assert rc == 3 and "no heartbeat from system 99" in err
    assert time.monotonic() - t0 < 3.0


def test_udpin_default_style(capsys):
    """The CLI listens (udpin, like on the API port) and the vehicle sends to it."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    fv = FakeVehicle()
    fv.peers.add(("127.0.0.1", port))
    fv.start()
    try:
        rc = cli.main(["--connect", f"udpin:127.0.0.1:{port}", "--timeout", "3", "arm"])
        out, err = capsys.readouterr()
        assert rc == 0, err
        assert fv.armed
    finally:
        fv.stop()


def test_watch_json_lines(fake, capsys):
    rc, out, err = run(fake, "--json", "watch", "--count", "3", "--rate", "10", capsys=capsys)
    assert rc == 0, err
    lines = [json.loads(ln) for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 3 and all(ln["event"] == "status" and ln["mode"] == "POSCTL" for ln in lines)


# --- commands -------------------------------------------------------------------------------------------------
def test_flight_sequence(fake, capsys):
    assert run(fake, "arm", capsys=capsys)[0] == 0 and fake.armed
    rc, obj, err = run_json(fake, "takeoff", "2.5", capsys=capsys)
    assert rc == 0, err
    tko = [m for m in fake.received if m.command == dialect.MAV_CMD_NAV_TAKEOFF][-1]
    assert tko.param7 == pytest.approx(HOME[2] + 2.5, abs=1e-3)  # AMSL, as PX4 reads it
    assert math.isnan(tko.param5) and math.isnan(tko.param6)
    assert obj["alt_m"] == pytest.approx(2.5, abs=0.2)

    rc, obj, err = run_json(fake, "goto", "1.5", "-2", "-3", capsys=capsys)
    assert rc == 0, err
    rep = [m for m in fake.received if m.command == dialect.MAV_CMD_DO_REPOSITION][-1]
    assert rep.get_type() == "COMMAND_INT" and rep.frame == dialect.MAV_FRAME_GLOBAL
    n, e = local_from_global(rep.x * 1e-7, rep.y * 1e-7)
    assert (n, e, rep.z) == pytest.approx((1.5, -2.0, HOME[2] + 3.0), abs=0.02)
    assert obj["error_m"] <= 0.1

    rc, obj, _ = run_json(fake, "mode", "hold", capsys=capsys)
    assert rc == 0 and obj["mode"] == "AUTO.LOITER"
    assert fake.custom_mode == ids.px4_custom_mode(ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LOITER)

    rc, obj, err = run_json(fake, "track", "spiral", "--radius", "1", "--rate", "0.5", "--climb", "0.1",
                            "--duration", "3", capsys=capsys)
    assert rc == 0, err
    tr = [m for m in fake.received if m.command == dialect.MAV_CMD_AM_TRAJECTORY][-1]
    assert (tr.param1, tr.param2, tr.param3, tr.param4, tr.param5) == pytest.approx((0, 1, 0.5, 0.1, 3))

    rc, _, _ = run(fake, "track", "line", "--length", "2", "--speed", "1", "--heading", "90", capsys=capsys)
    tr = [m for m in fake.received if m.command == dialect.MAV_CMD_AM_TRAJECTORY][-1]
    assert rc == 0 and tr.param1 == 2 and tr.param4 == pytest.approx(math.pi / 2) and tr.param5 == 2

    rc, obj, _ = run_json(fake, "force", "4", capsys=capsys)
    assert rc == 0 and obj["force_target_n"] == 4 and obj["in_contact"] is False

    rc, obj, err = run_json(fake, "contact", "task", "--north", "1", capsys=capsys, timeout=3)
    assert rc == 0, err
    ct = [m for m in fake.received if m.command == dialect.MAV_CMD_AM_CONTACT_TASK][-1]
    assert (ct.param1, ct.param2, ct.param3, ct.param5) == (0, 1, 0, 1)  # 0: the stored target (force 4)
    assert obj["state"] == "DONE" and obj["slide_force_error_max_n"] <= 0.2 and obj["force_target_n"] == 4
    assert obj["slid_m"] == pytest.approx(1.0, abs=0.1)
    assert '"phase": "slide"' in err  # progress as JSON lines on stderr

    rc, obj, err = run_json(fake, "contact", "task", "--force", "3", "--direction", "90", "--distance", "0.5",
                            "--stay", capsys=capsys)
    assert rc == 0, err
    ct = [m for m in fake.received if m.command == dialect.MAV_CMD_AM_CONTACT_TASK][-1]
    assert ct.param2 == pytest.approx(0, abs=1e-6) and ct.param3 == pytest.approx(0.5) and ct.param5 == 0
    assert ct.param1 == 3
    assert obj["in_contact"] is True
    rc, _, err = run(fake, "contact", "retract", capsys=capsys)
    assert rc == 0, err

    rc, _, err = run(fake, "land", capsys=capsys)
    assert rc == 0, err
    assert fake.landed and not fake.armed  # the fake disarms on landing, like PX4
    rc, out, _ = run(fake, "disarm", capsys=capsys)
    assert rc == 0 and "already disarmed" in out


def test_denied_command_prints_the_vehicles_reason(fake, capsys):
    fake.deny[dialect.MAV_CMD_COMPONENT_ARM_DISARM] = "Arming denied: battery low"
    rc, out, err = run(fake, "arm", capsys=capsys)
    assert rc == 4
    assert "denied" in err and "Arming denied: battery low" in err
    assert len(err.strip().splitlines()[-1]) > 0 and not fake.armed
    rc, obj, err = run_json(fake, "arm", capsys=capsys)
    assert rc == 4 and obj["outcome"] == "denied" and obj["result"] == "DENIED"
    assert "Arming denied: battery low" in obj["statustext"]


def test_long_reason_in_chunks_is_joined(fake, capsys):
    reason = "Mode change denied: no RC; manual, altitude, acro and stabilized need a stick input (PX4 rule)"
    fake.deny[dialect.MAV_CMD_DO_SET_MODE] = reason
    rc, _, err = run(fake, "mode", "posctl", capsys=capsys)
    assert rc == 4 and reason in err.splitlines()[-1]


def test_takeoff_below_the_minimum_follows_the_vehicle(fake, capsys):
    run(fake, "arm", capsys=capsys)
    rc, obj, err = run_json(fake, "takeoff", "1", capsys=capsys)
    assert rc == 0, err
    assert obj["target_alt_m"] == 1 and obj["effective_alt_m"] == 2.5
    assert obj["alt_m"] == pytest.approx(2.5, abs=0.2) and "raised" in obj["message"]


def test_takeoff_while_disarmed_is_denied(fake, capsys):
    rc, _, err = run(fake, "takeoff", "2", capsys=capsys)
    assert rc == 4 and "Takeoff denied: disarmed" in err


def test_unanswered_command_times_out(fake, capsys):
    fake.ignore.add(dialect.MAV_CMD_COMPONENT_ARM_DISARM)
    t0 = time.monotonic()
    rc, _, err = run(fake, "arm", capsys=capsys, timeout=1.5)
    assert rc == 5 and "no COMMAND_ACK" in err
    assert time.monotonic() - t0 < 5
    assert len([m for m in fake.received if m.command == dialect.MAV_CMD_COMPONENT_ARM_DISARM]) >= 2  # retried


def test_completion_timeout(fake, capsys):
    run(fake, "arm", capsys=capsys)
    rc, _, err = run(fake, "--wait-timeout", "0.3", "takeoff", "50", capsys=capsys)
    assert rc == 5 and "timed out" in err


def test_contact_task_failure(fake, capsys):
    fake.fail_contact = True
    rc, _, err = run(fake, "contact", "task", "--force", "4", "--north", "1", capsys=capsys)
    assert rc == 1 and "force limit exceeded" in err


def test_contact_without_force_target_is_denied(fake, capsys):
    rc, _, err = run(fake, "contact", "task", "--north", "1", capsys=capsys)
    assert rc == 4 and "no force target set" in err


def test_contact_plane_refused_with_the_vehicles_reason(fake, capsys):
    rc, _, err = run(fake, "contact", "plane", "--normal", "0", "0", "1", "--point", "0", "0", "-3", capsys=capsys)
    assert rc == 4 and "joint 1 would need 2.42 rad" in err, err


def test_contact_plane_arguments_checked_before_sending(fake, capsys):
    for args in (("--normal", "0", "0", "0", "--point", "1", "0", "-1"), ("--normal", "-1", "0", "0"), ()):
        rc, _, err = run(fake, "contact", "plane", *args, capsys=capsys)
        assert rc == 2, (args, err)
    assert not [m for m in fake.received if m.command == dialect.MAV_CMD_AM_SET_CONTACT_PLANE]


def test_contact_task_on_a_wall_sends_the_plane_first(fake, capsys):
    run(fake, "arm", capsys=capsys)
    rc, _, err = run(fake, "contact", "task", "--force", "5", "--east", "1", "--normal", "-1", "0", "0",
                     "--point", "1", "0", "-1.5", capsys=capsys)  # fmt: skip
    assert rc == 0, err
    cmds = [m for m in fake.received if m.command in (dialect.MAV_CMD_AM_SET_CONTACT_PLANE,
                                                       dialect.MAV_CMD_AM_CONTACT_TASK)]  # fmt: skip
    assert [m.command for m in cmds] == [dialect.MAV_CMD_AM_SET_CONTACT_PLANE, dialect.MAV_CMD_AM_CONTACT_TASK]
    pl = cmds[0]
    assert (pl.param1, pl.param2, pl.param3, pl.param4, pl.param5, pl.param6, pl.param7) == (-1, 0, 0, 0, 1, 0, -1.5)


def test_crash_is_a_failure_not_a_timeout(fake, capsys):
    run(fake, "arm", capsys=capsys)
    threading.Timer(0.5, lambda: setattr(fake, "flipped", True)).start()
    rc, _, err = run(fake, "takeoff", "50", capsys=capsys)
    assert rc == 1 and "crashed" in err and "roll 172 deg" in err


def test_vehicle_goes_silent(fake, capsys):
    run(fake, "arm", capsys=capsys)

    def mute():
        time.sleep(0.8)
        fake.silent = True

    threading.Thread(target=mute, daemon=True).start()
    rc, _, err = run(fake, "takeoff", "50", capsys=capsys, timeout=1.0)
    assert rc == 3 and "lost the vehicle" in err


# --- missions -------------------------------------------------------------------------------------------------
CONTACT_PLAN = ROOT / "ground" / "missions" / "contact_task.plan"


def _items(fake):
    return [(m.command, m.frame, m.param1, m.param2, m.x, m.y, m.z) for m in fake.mission]


def test_mission_upload_download_roundtrip(fake, capsys, tmp_path):
    m = missionfiles.load(CONTACT_PLAN)
    rc, obj, err = run_json(fake, "mission", "upload", str(CONTACT_PLAN), capsys=capsys)
    assert rc == 0, err
    assert obj["count"] == len(m.items) == len(fake.mission)
    assert [it.command for it in fake.mission] == [it.command for it in m.items]
    assert dialect.MAV_CMD_AM_CONTACT_TASK in [it.command for it in fake.mission]
    for w, it in zip(fake.mission, m.items, strict=True):
        assert (w.param1, w.param2) == pytest.approx((it.param1, it.param2), nan_ok=True)
        assert (w.x, w.y) == missionfiles.to_wire_xy(it.frame, it.x, it.y)
    for name in ("down.plan", "down.waypoints"):
        out = tmp_path / name
        rc, _, err = run(fake, "mission", "download", str(out), capsys=capsys)
        assert rc == 0, err
        back = missionfiles.load(out)
        assert [(i.command, i.frame) for i in back.items] == [(i.command, i.frame) for i in m.items]
        for a, b in zip(back.items, m.items, strict=True):
            assert a.params == pytest.approx(b.params, abs=1e-4, nan_ok=True)
    rc, _, _ = run(fake, "mission", "clear", capsys=capsys)
    assert rc == 0 and fake.mission == []


def test_mission_and_params_survive_lost_packets(fake, capsys, tmp_path):
    fake.drop.update({"MISSION_COUNT": 2, "MISSION_ITEM_2": 1, "PARAM_1": 1, "PARAM_3": 1})
    rc, _, err = run(fake, "mission", "upload", str(CONTACT_PLAN), capsys=capsys)
    assert rc == 0, err
    assert "resending MISSION_COUNT" in err and len(fake.mission) == 5
    rc, _, err = run(fake, "mission", "download", str(tmp_path / "m.plan"), capsys=capsys)
    assert rc == 0, err
    assert len(missionfiles.load(tmp_path / "m.plan").items) == 5
    rc, obj, err = run_json(fake, "param", "list", capsys=capsys)
    assert rc == 0 and obj["count"] == 4, err
    assert "re-requesting" in err


def test_mission_rejected_item(fake, capsys, tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.39\t8.54\t488\t1\n"
                   "1\t0\t1\t22\t0\t0\t0\tnan\t0\t0\t-2\t1\n2\t0\t2\t9999\t0\t0\t0\t0\t0\t0\t0\t1\n")
    fake.mission = ["old"]
    rc, obj, err = run_json(fake, "mission", "upload", str(bad), capsys=capsys)
    assert rc == 4 and obj["result"] == "UNSUPPORTED"
    assert "unsupported command 9999" in err
    assert fake.mission == ["old"]  # the fake keeps its old mission, like the real vehicle must


def test_malformed_plan_uploads_nothing(fake, capsys, tmp_path):
    bad = tmp_path / "bad.plan"
    doc = json.loads(CONTACT_PLAN.read_text())
    doc["mission"]["items"][2]["params"][1] = "four"
    bad.write_text(json.dumps(doc))
    rc, _, err = run(fake, "mission", "upload", str(bad), capsys=capsys)
    assert rc == 6 and "mission.items[2].params[1]" in err and "nothing uploaded" in err
    assert not [m for m in fake.received] and fake.upload_count == 0


def test_mission_run(fake, capsys):
    rc, obj, err = run_json(fake, "mission", "run", "--arm", str(CONTACT_PLAN), capsys=capsys)
    assert rc == 0, err
    n = len(missionfiles.load(CONTACT_PLAN).items)
    assert obj["reached"][-1] == n - 1 and obj["count"] == n
    assert fake.armed


def test_mission_start_denied(fake, capsys):
    rc, _, err = run(fake, "mission", "start", capsys=capsys)
    assert rc == 4 and "no mission" in err


# --- parameters -----------------------------------------------------------------------------------------------
def test_params(fake, capsys, tmp_path):
    rc, obj, _ = run_json(fake, "param", "list", capsys=capsys)
    assert rc == 0 and obj["count"] == 4 and obj["params"]["COM_RC_IN_MODE"] == 4
    rc, out, _ = run(fake, "param", "list", "ntsm", capsys=capsys)
    assert rc == 0 and out.split() == ["NTSM_K1", "1.5"]
    rc, out, _ = run(fake, "param", "get", "MIS_TAKEOFF_ALT", capsys=capsys)
    assert rc == 0 and out.strip() == "MIS_TAKEOFF_ALT 2.5"
    rc, _, _ = run(fake, "param", "set", "NTSM_K1", "2.25", capsys=capsys)
    assert rc == 0 and fake.params["NTSM_K1"][0] == 2.25
    rc, _, _ = run(fake, "param", "set", "COM_RC_IN_MODE", "1", capsys=capsys)
    assert rc == 0 and fake.params["COM_RC_IN_MODE"][0] == 1  # INT32, bytewise as PX4
    rc, _, err = run(fake, "param", "set", "NTSM_K1", "99", capsys=capsys)
    assert rc == 4 and "out of range" in err and fake.params["NTSM_K1"][0] == 2.25
    rc, _, err = run(fake, "param", "get", "NOPE", capsys=capsys, timeout=1)
    assert rc == 2 and "no parameter NOPE" in err  # a bad argument (protocol/exitcodes.py), found from the list
    rc, _, err = run(fake, "param", "set", "NTSM_K", "1", capsys=capsys, timeout=1)
    assert rc == 2 and "did you mean NTSM_K1?" in err

    saved = tmp_path / "p.params"
    rc, _, _ = run(fake, "param", "save", str(saved), capsys=capsys)
    assert rc == 0
    lines = [ln.split() for ln in saved.read_text().splitlines() if not ln.startswith("#")]
    assert ["NTSM_K1", "2.25"] in lines and ["COM_RC_IN_MODE", "1"] in lines
    load = tmp_path / "l.params"
    load.write_text("# comment\nNTSM_K1 3.5\nAM_SLIDE_SPEED,0.3\n1\t1\tCOM_RC_IN_MODE\t2\t6\n")
    rc, obj, err = run_json(fake, "param", "load", str(load), capsys=capsys)
    assert rc == 0, err
    assert fake.params["NTSM_K1"][0] == 3.5 and fake.params["COM_RC_IN_MODE"][0] == 2
    assert fake.params["AM_SLIDE_SPEED"][0] == pytest.approx(0.3)
    before = len(fake.param_sets)
    load.write_text("NTSM_K1 1.0\nBOGUS_NAME 2\n")
    rc, _, err = run(fake, "param", "load", str(load), capsys=capsys)
    assert rc == 6 and "line 2" in err and "BOGUS_NAME" in err and "nothing set" in err
    assert len(fake.param_sets) == before
    load.write_text("NTSM_K1 one\n")
    rc, _, err = run(fake, "param", "load", str(load), capsys=capsys)
    assert rc == 6 and "line 1" in err


# --- signing --------------------------------------------------------------------------------------------------
def test_signing(capsys, tmp_path):
    key = bytes(range(32))
    keyfile = tmp_path / "key"
    keyfile.write_text(key.hex())
    fv = FakeVehicle(signing_key=key).start()
    try:
        rc = cli.main(["--connect", f"udpout:127.0.0.1:{fv.port}", "--timeout", "1.5", "arm"])
        _, err = capsys.readouterr()
        assert rc == 5 and not fv.armed  # unsigned command ignored by a vehicle that requires signing
        assert "--signing-key" in err
        rc = cli.main(["--connect", f"udpout:127.0.0.1:{fv.port}", "--signing-key", str(keyfile), "arm"])
        _, err = capsys.readouterr()
        assert rc == 0 and fv.armed, err
    finally:
        fv.stop()


# --- zenoh ------------------------------------------------------------------------------------------------------
def test_zenoh_link(capsys):
    pytest.importorskip("zenoh")
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    prefix = f"gtest/{port}/mavlink"
    fv = FakeVehicle(zenoh_url=f"zenoh:{prefix}?role=sim&listen=tcp/127.0.0.1:{port}").start()
    fv.peers.add("zenoh")
    try:
        rc = cli.main(["--connect", f"zenoh:{prefix}?connect=tcp/127.0.0.1:{port}", "--timeout", "5", "--json", "arm"])
        out, err = capsys.readouterr()
        assert rc == 0, err
        assert fv.armed and json.loads(out)["armed"] is True
    finally:
        fv.stop()


# --- the real entry point as a subprocess ---------------------------------------------------------------------
def test_subprocess_denied_and_ok(fake):
    fake.deny[dialect.MAV_CMD_DO_SET_MODE] = "Mode change denied: no position estimate"
    base = [PY, "-m", "ground", "--connect", f"udpout:127.0.0.1:{fake.port}", "--timeout", "3"]
    p = subprocess.run([*base, "mode", "posctl"], capture_output=True, text=True, timeout=30, cwd=ROOT, env=ENV)
    assert p.returncode == 4 and "no position estimate" in p.stderr
    assert len(p.stderr.strip().splitlines()) <= 3
    del fake.deny[dialect.MAV_CMD_DO_SET_MODE]
    p = subprocess.run([*base, "--json", "mode", "AUTO.loiter"], capture_output=True, text=True, timeout=30,
                       cwd=ROOT, env=ENV)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["mode"] == "AUTO.LOITER"
