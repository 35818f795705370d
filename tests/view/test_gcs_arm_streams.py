"""The arm and contact on the GCS link, through the real processes (scripts/start_sitl.sh): JOINT_STATE,
CONTACT_WRENCH, FORCE_TARGET and CONTACT_STATUS stream at 25 Hz of simulated time by default, and
MAV_CMD_SET_MESSAGE_INTERVAL changes their rate per link. pymavlink is the client."""

from __future__ import annotations

import time

from protocol import ids
from protocol.mav import dialect, mavutil
from tests.system.procs import Procs

INSTANCE = 61
M = dialect
STREAMS = ("JOINT_STATE", "CONTACT_WRENCH", "FORCE_TARGET", "CONTACT_STATUS")


def _collect(c, names, wall_s: float) -> dict[str, list]:
    out: dict[str, list] = {n: [] for n in names}
    t_end = time.monotonic() + wall_s
    while time.monotonic() < t_end:
        m = c.recv_match(type=list(names), blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == ids.vehicle_sysid(INSTANCE):
            out[m.get_type()].append(m)
    return out


def _period_ms(msgs) -> float:
    t = [m.time_usec for m in msgs]
    return (t[-1] - t[0]) / 1000.0 / (len(t) - 1)


def test_arm_and_contact_stream_at_their_default_rate_and_follow_set_message_interval(tmp_path):
    procs = Procs()
    try:
        procs.start_sitl_sh(
            "--instance", str(INSTANCE), "--speed", "1", "--scenario", "paper-sim3", "--duration", "60",
            "--log-dir", str(tmp_path / "run"), "--headless", log_path=tmp_path / "run.out",
        )
        c = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{ids.api_local_port(INSTANCE)}", source_system=255, source_component=190,
            dialect="aerial_manipulator",
        )
        procs.on_stop.append(c.close)
        deadline = time.monotonic() + 90
        hb = None
        while hb is None and time.monotonic() < deadline:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = c.wait_heartbeat(timeout=1)
        assert hb is not None, (tmp_path / "run.out").read_text()
        got = _collect(c, STREAMS, 3.0)
        for n in STREAMS:
            assert len(got[n]) >= 10, (n, len(got[n]))
            assert abs(_period_ms(got[n]) - 40.0) < 4.0, (n, _period_ms(got[n]))
        js = got["JOINT_STATE"][-1]
        assert len(js.position) == 2 and all(abs(q) < 3.2 for q in js.position)
        # paper-sim3 presses on the surface: the target is the scenario's, the wrench is the tip sensor's
        assert got["FORCE_TARGET"][-1].force > 0.0
        assert got["CONTACT_WRENCH"][-1].normal_force >= 0.0

        # 50 Hz for JOINT_STATE on this link, off for CONTACT_WRENCH, then the default back
        sysid = ids.vehicle_sysid(INSTANCE)
        for mid, iv in ((M.MAVLINK_MSG_ID_JOINT_STATE, 20_000), (M.MAVLINK_MSG_ID_CONTACT_WRENCH, -1)):
            c.mav.command_long_send(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, iv, 0, 0, 0, 0, 0)
            ack = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        time.sleep(0.3)
        got = _collect(c, ("JOINT_STATE", "CONTACT_WRENCH"), 2.0)
        assert abs(_period_ms(got["JOINT_STATE"]) - 20.0) < 2.0, _period_ms(got["JOINT_STATE"])
        assert got["CONTACT_WRENCH"] == []
        c.mav.command_long_send(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_CONTACT_WRENCH, 0,
                                0, 0, 0, 0, 0)
        got = _collect(c, ("CONTACT_WRENCH",), 2.0)
        assert len(got["CONTACT_WRENCH"]) >= 10 and abs(_period_ms(got["CONTACT_WRENCH"]) - 40.0) < 4.0
    finally:
        procs.stop_all()
