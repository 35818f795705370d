"""Offboard (PX4's entry rule, setpoint kinds, loss failsafe) and the failsafes: contact-force limit,
geofence, GCS link loss. In-process plant + vehicle, pymavlink clients over UDP."""

from __future__ import annotations

import time

from protocol import ids

from .harness import M, SimHarness, command, drain, takeoff_to, wait_msg

POS_ONLY = 0b0000_1101_1111_1000  # x, y, z (+ yaw) used; velocity, acceleration, yaw rate ignored
VEL_ONLY = 0b0000_1101_1100_0111


def _stream(c, sysid, mask, xyz, vxyz, duration_s, rate_hz=20.0, frame=M.MAV_FRAME_LOCAL_NED):
    t_end = time.monotonic() + duration_s
    while time.monotonic() < t_end:
        c.mav.set_position_target_local_ned_send(0, sysid, 1, frame, mask, *xyz, *vxyz, 0, 0, 0, 0.0, 0.0)
        time.sleep(1.0 / rate_hz)


def _set_param(c, sysid, name: str, value: float, int_type: bool = False):
    import struct

    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if int_type else float(value)
    c.mav.param_set_send(sysid, 1, name.encode(), wire, M.MAV_PARAM_TYPE_INT32 if int_type else M.MAV_PARAM_TYPE_REAL32)
    assert wait_msg(c, "PARAM_VALUE", lambda m: m.param_id == name) is not None


def test_offboard_entry_rule_setpoints_and_loss_failsafe():
    with SimHarness(instance=19) as h:
        c = h.gcs_client()
        v = h.vehicle
        sysid = v.sysid
        takeoff_to(h, c, 3.0)
        h.speed = 1.0  # the client streams in wall time: let simulated time follow it
        z = v.navigator.last_setpoint.pos_w_m[2]
        ack = command(c, sysid, M.MAV_CMD_DO_SET_MODE, 1, ids.PX4_MAIN_OFFBOARD, 0)
        assert ack.result == M.MAV_RESULT_DENIED  # no stream yet
        _stream(c, sysid, POS_ONLY, (1.0, 0.5, -z), (0, 0, 0), 1.3)
        c.mav.set_position_target_local_ned_send(
            0, sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY, 1.0, 0.5, -z, 0, 0, 0, 0, 0, 0, 0, 0
        )
        ack = command(c, sysid, M.MAV_CMD_DO_SET_MODE, 1, ids.PX4_MAIN_OFFBOARD, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        hb = wait_msg(c, "HEARTBEAT", lambda m: ids.px4_mode_split(m.custom_mode)[0] == ids.PX4_MAIN_OFFBOARD)
        assert hb is not None
        _stream(c, sysid, POS_ONLY, (1.0, 0.5, -z), (0, 0, 0), 3.0)
        p = v.commander.s.pos_w_m
        assert abs(p[0] - 1.0) < 0.15 and abs(p[1] + 0.5) < 0.15, p  # NED east 0.5 = NWU y -0.5
        # velocity-only setpoints move the vehicle north
        x0 = v.commander.s.pos_w_m[0]
        _stream(c, sysid, VEL_ONLY, (0, 0, 0), (0.5, 0.0, 0.0), 1.5)
        assert v.commander.s.pos_w_m[0] - x0 > 0.3
        # attitude targets: honest STATUSTEXT, position held
        drain(c)
        c.mav.set_attitude_target_send(0, sysid, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
        assert wait_msg(c, "STATUSTEXT", lambda m: "attitude" in m.text) is not None
        # stream stops: offboard-loss failsafe after COM_OF_LOSS_T of simulated time -> Hold
        drain(c)
        txt = wait_msg(c, "STATUSTEXT", lambda m: "offboard" in m.text.lower() and "Failsafe" in m.text, 10)
        assert txt is not None
        assert h.run_until(lambda: v.commander.mode.name == "HOLD", 5)
        assert v.commander.landed.name == "IN_AIR"
        # return to launch: climb to RTL_RETURN_ALT above home, fly home, land, disarm
        h.speed = 0.0
        ack = command(c, sysid, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert h.run_until(lambda: v.commander.landed.name == "LANDING", 120)
        assert h.run_until(lambda: not v.commander.armed, 120)
        p = v.commander.s.pos_w_m
        hw = v.navigator.home_w()
        assert abs(p[0] - hw[0]) < 0.2 and abs(p[1] - hw[1]) < 0.2, (p, hw)


def test_force_limit_geofence_and_gcs_link_loss():
    with SimHarness(instance=20, params={"AM_DLL_LAND_T": 3.0}) as h:
        c = h.gcs_client()
        v = h.vehicle
        sysid = v.sysid
        takeoff_to(h, c, 3.0)
        # contact-force limit: lower the limit under the force target while pressing
        ack = command(c, sysid, M.MAV_CMD_AM_CONTACT_TASK, 4.0, 0.3, 0.0, 0.02, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert h.run_until(lambda: v.navigator.contact_state() == M.AM_CONTACT_STATE_SLIDE, 120)
        drain(c)
        _set_param(c, sysid, "AM_FORCE_LIMIT", 2.0)
        assert wait_msg(c, "STATUSTEXT", lambda m: "force limit" in m.text) is not None
        assert wait_msg(c, "CONTACT_STATUS", lambda m: m.state == M.AM_CONTACT_STATE_FAILED, 60) is not None
        assert h.run_until(lambda: v.commander.mode.name == "HOLD", 5)
        _set_param(c, sysid, "AM_FORCE_LIMIT", 15.0)
        z_retracted = v.commander.s.pos_w_m[2]
        assert z_retracted > 2.5, z_retracted
        # geofence: the height limit drops below the vehicle -> GF_ACTION (Hold)
        drain(c)
        _set_param(c, sysid, "GF_MAX_VER_DIST", 2.0)
        assert wait_msg(c, "STATUSTEXT", lambda m: "geofence" in m.text) is not None
        assert v.commander.mode.name == "HOLD"
        ack = command(c, sysid, M.MAV_CMD_AM_TRAJECTORY, 1, 1.0, 0.5, 0, 5)
        assert ack.result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_TEMPORARILY_REJECTED)  # fence / failsafe
        _set_param(c, sysid, "GF_MAX_VER_DIST", 100.0)
        assert wait_msg(c, "STATUSTEXT", lambda m: "cleared" in m.text) is not None
        # GCS link loss (enabled here; PX4's default is off): Hold, then Land after AM_DLL_LAND_T
        c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        _set_param(c, sysid, "COM_DL_LOSS_T", 2.0)
        _set_param(c, sysid, "NAV_DLL_ACT", 1, int_type=True)
        drain(c)
        assert wait_msg(c, "STATUSTEXT", lambda m: "GCS link lost" in m.text, 30) is not None
        assert v.commander.mode.name == "HOLD"
        assert wait_msg(c, "STATUSTEXT", lambda m: "still lost" in m.text, 30) is not None
        assert h.run_until(lambda: v.commander.mode.name == "LAND", 5)
        c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert wait_msg(c, "STATUSTEXT", lambda m: "regained" in m.text) is not None
        assert h.run_until(lambda: not v.commander.armed, 60), "landed and disarmed"
