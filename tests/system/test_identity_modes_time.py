"""Through the real processes (start_sitl.sh, instance 46): the heartbeat reports the MAV_TYPE parameter; the
standard modes protocol (AVAILABLE_MODES, CURRENT_MODE, from development.xml) names every mode, Contact and
Trajectory on PX4's external sub-modes EXTERNAL1/EXTERNAL2; and at --speed 20 a script that streams offboard
setpoints at 20 Hz of wall time keeps OFFBOARD with no failsafe, because the link-loss timeouts scale with the
speed factor as in PX4's SITL (flightstack.px4_params.link_loss_scale)."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import development as dev

from protocol import ids
from tests.system.procs import Procs

pytestmark = pytest.mark.slow

N = 46
SPEED = 20.0
LOSS_T_S = 0.5  # COM_OF_LOSS_T: 10 simulated s at --speed 20


class Client:
    """A plain UDP socket on the API port with pymavlink's development dialect (common + standard modes)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.02)
        self.peer = None
        self.mav = dev.MAVLink(self, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.msgs: list = []

    def write(self, data: bytes) -> None:  # pymavlink's file-like sink
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def pump(self, seconds: float) -> list:
        end = time.monotonic() + seconds
        new = []
        while time.monotonic() < end:
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA" and m.get_srcSystem() == ids.vehicle_sysid(N):
                    new.append(m)
        self.msgs += new
        return new

    def wait(self, pred, timeout_s: float):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for m in self.pump(0.05):
                if pred(m):
                    return m
        return None


def test_identity_modes_and_offboard_at_speed_20(tmp_path):
    p = Procs()
    c = None
    try:
        p.start_sitl_sh("--instance", str(N), "--speed", str(SPEED), "--duration", "3000",
                        "--param", "MAV_TYPE=13", "--param", "COM_DISARM_PRFLT=-1",
                        "--param", f"COM_OF_LOSS_T={LOSS_T_S}",
                        "--log-dir", str(tmp_path / "run"), log_path=tmp_path / "out.txt")
        c = Client(ids.api_port(N))
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT", 90.0)
        assert hb is not None, (tmp_path / "out.txt").read_text()[-3000:]
        assert hb.type == 13 and hb.autopilot == dev.MAV_AUTOPILOT_PX4  # MAV_TYPE=13: hexarotor

        sysid = ids.vehicle_sysid(N)
        c.mav.command_long_send(sysid, 1, dev.MAV_CMD_REQUEST_MESSAGE, 0, 435, 0, 0, 0, 0, 0, 0)
        c.pump(1.0)
        modes = {m.mode_index: m for m in c.msgs if m.get_type() == "AVAILABLE_MODES"}
        assert modes and len(modes) == next(iter(modes.values())).number_modes
        by_name = {m.mode_name: m for m in modes.values() if m.mode_name}
        main_sub = {k: ids.px4_mode_split(m.custom_mode) for k, m in by_name.items()}
        assert main_sub["Contact"] == (ids.PX4_MAIN_AUTO, 11) and main_sub["Trajectory"] == (ids.PX4_MAIN_AUTO, 12)
        assert by_name["Contact"].properties & dev.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
        std = {m.standard_mode for m in modes.values()}
        assert {dev.MAV_STANDARD_MODE_POSITION_HOLD, dev.MAV_STANDARD_MODE_MISSION, dev.MAV_STANDARD_MODE_LAND} <= std

        # a 20 Hz wall-clock offboard script, with 1 Hz heartbeats, as MAVSDK's offboard examples run
        def stream(seconds: float) -> None:
            end = time.monotonic() + seconds
            next_hb = 0.0
            while time.monotonic() < end:
                if time.monotonic() >= next_hb:
                    c.mav.heartbeat_send(dev.MAV_TYPE_GCS, dev.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                    next_hb = time.monotonic() + 1.0
                c.mav.set_position_target_local_ned_send(0, sysid, 1, dev.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
                                                         0.0, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0, 0)
                c.pump(0.05)

        stream(2.0)
        c.mav.command_long_send(sysid, 1, dev.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        offboard = ids.px4_custom_mode(ids.PX4_MAIN_OFFBOARD)
        # PX4's entry rule (setpoints above 2 Hz for 1 s) counts 20 simulated s at --speed 20: retry the switch
        # each wall second until the stream has lasted that long, however fast this machine runs it
        acks = []
        for _ in range(15):
            n0 = len(c.msgs)
            c.mav.command_long_send(sysid, 1, dev.MAV_CMD_DO_SET_MODE, 0, dev.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    ids.PX4_MAIN_OFFBOARD, 0, 0, 0, 0, 0)
            stream(1.0)
            acks = [m for m in c.msgs[n0:] if m.get_type() == "COMMAND_ACK" and m.command == dev.MAV_CMD_DO_SET_MODE]
            if acks and acks[-1].result == dev.MAV_RESULT_ACCEPTED:
                break
        texts = [m.text for m in c.msgs if m.get_type() == "STATUSTEXT"]
        assert acks and acks[-1].result == dev.MAV_RESULT_ACCEPTED, texts
        t_wall0 = time.monotonic()
        t_sim0 = max(m.time_boot_ms for m in c.msgs if m.get_type() == "ATTITUDE")
        n1 = len(c.msgs)
        stream(3.0)
        later = c.msgs[n1:]
        sim_s = (max(m.time_boot_ms for m in later if m.get_type() == "ATTITUDE") - t_sim0) / 1000.0
        print(f"achieved speed {sim_s / (time.monotonic() - t_wall0):.1f}x over {sim_s:.1f} simulated s "
              f"(target {SPEED:g}x; a machine shared with other sessions)")
        texts = [m.text for m in later if m.get_type() == "STATUSTEXT"]
        assert not [t for t in texts if "ailsafe" in t or "lost" in t], texts
        hbs = [m for m in later if m.get_type() == "HEARTBEAT"]
        assert hbs and all(m.custom_mode == offboard for m in hbs), {m.custom_mode for m in hbs}
        cur = [m for m in later if m.get_type() == "CURRENT_MODE"]
        assert cur and all(m.custom_mode == offboard for m in cur)

        # the stream stops (heartbeats go on): the offboard-loss failsafe comes COM_OF_LOSS_T x 20 simulated
        # seconds later, measured on the vehicle's clock, so the check holds at whatever speed this machine runs
        n2 = len(c.msgs)
        fs = None
        end = time.monotonic() + 60.0
        while fs is None and time.monotonic() < end:
            c.mav.heartbeat_send(dev.MAV_TYPE_GCS, dev.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            fs = next((k for k, m in enumerate(c.msgs[n2:], n2) if m.get_type() == "STATUSTEXT"
                       and "ffboard" in m.text and "ailsafe" in m.text), None)
            c.pump(1.0)
        assert fs is not None, [m.text for m in c.msgs[n2:] if m.get_type() == "STATUSTEXT"]
        att = [(k, m.time_boot_ms) for k, m in enumerate(c.msgs) if m.get_type() == "ATTITUDE"]
        t_stop_ms = next(t for k, t in att if k >= n2)  # at or after the last setpoint reached the vehicle
        t_fs_ms = max(t for k, t in att if k < fs)  # at or before the failsafe
        gap_s = (t_fs_ms - t_stop_ms) / 1000.0
        assert gap_s >= 0.9 * LOSS_T_S * SPEED, f"failsafe after {gap_s:.1f} simulated s"
        assert gap_s <= LOSS_T_S * SPEED + 3.0, f"failsafe after {gap_s:.1f} simulated s"
    finally:
        if c is not None:
            c.sock.close()
        p.stop_all()
