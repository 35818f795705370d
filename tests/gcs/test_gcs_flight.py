"""Flights through the GCS link (in-process plant + vehicle in lockstep, pymavlink clients over UDP):
the issue's sequence, bad input during a hover, missions, offboard and failsafes."""

from __future__ import annotations

import math
import time

from protocol import ids

from .harness import NAN, M, SimHarness, command, drain, fly_issue_sequence, takeoff_to, wait_msg

LAT0, LON0 = 47.397742, 8.545594


def _ll(n_m: float, e_m: float) -> tuple[int, int]:
    lat = LAT0 + math.degrees(n_m / 6_378_137.0)
    lon = LON0 + math.degrees(e_m / (6_378_137.0 * math.cos(math.radians(LAT0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def _upload(c, sysid: int, items: list[tuple], expect=M.MAV_MISSION_ACCEPTED):
    """items: (frame, command, p1, p2, p3, p4, x, y, z). Returns the MISSION_ACK."""
    c.mav.mission_count_send(sysid, 1, len(items), 0)
    while True:
        r = wait_msg(c, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        assert r is not None, "no answer to the upload"
        if r.get_type() == "MISSION_ACK":
            assert r.type == expect, r
            return r
        fr, cmd, p1, p2, p3, p4, x, y, z = items[r.seq]
        c.mav.mission_item_int_send(sysid, 1, r.seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z, 0)


def _download(c, sysid: int) -> list:
    c.mav.mission_request_list_send(sysid, 1, 0)
    cnt = wait_msg(c, "MISSION_COUNT")
    out = []
    for k in range(cnt.count):
        if k % 2:
            c.mav.mission_request_send(sysid, 1, k, 0)  # the non-INT request, answered with ITEM_INT as PX4
        else:
            c.mav.mission_request_int_send(sysid, 1, k, 0)
        out.append(wait_msg(c, "MISSION_ITEM_INT", lambda m, k=k: m.seq == k))
    c.mav.mission_ack_send(sysid, 1, 0, 0)
    return out


def _landed(c, v) -> int:
    return wait_msg(c, "EXTENDED_SYS_STATE").landed_state


def test_arm_takeoff_mission_contact_land_disarm():
    """The issue's sequence in one process (the same MAVLink-only script as the real-process test)."""
    with SimHarness(instance=16) as h:
        c = h.gcs_client()
        out = fly_issue_sequence(c, h.vehicle.sysid)
        assert out["reached"] == [0, 1, 2, 3]
        assert not h.vehicle.commander.armed


def test_bad_input_gets_its_answer_and_leaves_the_hover_alone():
    with SimHarness(instance=17) as h:
        c = h.gcs_client()
        v = h.vehicle
        sysid = v.sysid
        # takeoff while disarmed
        ack = command(c, sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
        assert ack.result == M.MAV_RESULT_DENIED
        assert wait_msg(c, "STATUSTEXT", lambda m: "disarmed" in m.text) is not None
        takeoff_to(h, c, 3.0)
        hold = v.navigator.last_setpoint.pos_w_m
        drain(c)
        # a command for another system: no answer at all, no effect
        c.mav.command_long_send(sysid + 5, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        c.mav.command_long_send(sysid, 77, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        assert wait_msg(c, "COMMAND_ACK", timeout_s=1.0) is None
        # unknown commands
        for unknown in (31999, M.MAV_CMD_DO_FLIGHTTERMINATION, M.MAV_CMD_PREFLIGHT_CALIBRATION):
            assert command(c, sysid, unknown, 1).result == M.MAV_RESULT_UNSUPPORTED, unknown
        # arm while armed: accepted (PX4), nothing changes
        assert command(c, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        # disarm in flight without the force code: denied
        assert command(c, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_DENIED
        # NaN / inf / out-of-range parameters
        bad = [
            (M.MAV_CMD_COMPONENT_ARM_DISARM, (NAN,)),
            (M.MAV_CMD_COMPONENT_ARM_DISARM, (2.0,)),
            (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN, NAN, NAN, math.inf)),
            (M.MAV_CMD_DO_SET_MODE, (NAN, 4, 3)),
            (M.MAV_CMD_DO_SET_MODE, (1, 99, 0)),
            (M.MAV_CMD_DO_SET_MODE, (0, 4, 3)),
            (M.MAV_CMD_DO_REPOSITION, (-1, 0, 0, math.inf, NAN, NAN, NAN)),
            (M.MAV_CMD_DO_REPOSITION, (-1, 0, 0, NAN, 95.0, 8.5, 500.0)),
            (M.MAV_CMD_DO_REPOSITION, (-1, 0, 0, NAN, LAT0 + 1.0, LON0, 500.0)),  # 111 km: geofence
            (M.MAV_CMD_AM_SET_FORCE_TARGET, (NAN,)),
            (M.MAV_CMD_AM_SET_FORCE_TARGET, (math.inf,)),
            (M.MAV_CMD_AM_SET_FORCE_TARGET, (-1.0,)),
            (M.MAV_CMD_AM_SET_FORCE_TARGET, (500.0,)),
            (M.MAV_CMD_AM_CONTACT_TASK, (4.0, math.inf, 0, 0, 1)),
            (M.MAV_CMD_AM_CONTACT_TASK, (4.0, 0, 0, -1, 1)),
            (M.MAV_CMD_AM_CONTACT_TASK, (4.0, 0, 0, 0, 3)),
            (M.MAV_CMD_AM_TRAJECTORY, (7, 1, 0.5, 0, 10)),
            (M.MAV_CMD_AM_TRAJECTORY, (1, NAN, 0.5, 0, 10)),
            (M.MAV_CMD_AM_TRAJECTORY, (1, 1, 50.0, 0, 10)),
            (M.MAV_CMD_AM_TRAJECTORY, (0, 1, 0.5, 1.0, 1000)),  # climbs out of the geofence
            (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, math.inf)),
            (M.MAV_CMD_AM_CONTACT_RETRACT, ()),  # no contact task: wrong state
        ]
        for cmd, params in bad:
            ack = command(c, sysid, cmd, *params)
            assert ack is not None and ack.result == M.MAV_RESULT_DENIED, (cmd, params, ack)
        assert wait_msg(c, "STATUSTEXT", lambda m: "denied" in m.text.lower()) is not None
        # COMMAND_INT with an unsupported frame
        ack = command(
            c,
            sysid,
            M.MAV_CMD_DO_REPOSITION,
            -1,
            0,
            0,
            NAN,
            use_int=True,
            frame=M.MAV_FRAME_BODY_FRD,
            x=473977420,
            y=85455940,
            z=500.0,
        )
        assert ack.result == M.MAV_RESULT_DENIED
        # offboard setpoints with unsupported type masks / frames: ignored + STATUSTEXT (once per cause)
        drain(c)
        c.mav.set_position_target_local_ned_send(
            0, sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_0010_0000_0000, 5, 5, -5, 0, 0, 0, 1, 1, 1, 0, 0
        )  # FORCE bit
        assert wait_msg(c, "STATUSTEXT", lambda m: "force" in m.text.lower()) is not None
        c.mav.set_position_target_local_ned_send(
            0, sysid, 1, M.MAV_FRAME_GLOBAL_INT, 0b0000_1111_1111_1000, 5, 5, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )
        assert wait_msg(c, "STATUSTEXT", lambda m: "frame" in m.text.lower()) is not None
        c.mav.set_position_target_local_ned_send(
            0, sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1101_1111_1111, 5, 5, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )  # nothing set on any axis
        assert wait_msg(c, "STATUSTEXT", lambda m: "type_mask" in m.text) is not None
        c.mav.set_position_target_local_ned_send(
            0, sysid, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, math.inf, 5, -5, 0, 0, 0, 0, 0, 0, 0, 0
        )
        assert wait_msg(c, "STATUSTEXT", lambda m: "inf" in m.text) is not None
        # OFFBOARD without a setpoint stream: denied
        ack = command(c, sysid, M.MAV_CMD_DO_SET_MODE, 1, ids.PX4_MAIN_OFFBOARD, 0)
        assert ack.result == M.MAV_RESULT_DENIED
        # garbage bytes and a truncated frame on the port
        import socket

        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for junk in (b"\x00" * 10, b"\xfd\x09\x00", b"\xfd" + bytes(range(40)), bytes(300)):
                s.sendto(junk, ("127.0.0.1", ids.gcs_local_port(h.instance)))
        finally:
            s.close()
        h.run_until(lambda: False, 1.0)
        # the flight did not change: still holding where it was
        assert v.commander.armed and v.commander.mode.name == "HOLD" and v.commander.landed.name == "IN_AIR"
        p = v.commander.s.pos_w_m
        assert math.dist(p, hold) < 0.05, (p, hold)
        assert v.navigator.last_setpoint.pos_w_m == hold
        assert v.endpoint.links[0].stats.rx_bad_bytes > 0

        # and the good versions fly: on-board trajectories (circle, then a line east), RTL-free reposition, home
        # phase = rate (T - 1 s of ramps): T = 2 pi + 1 s closes the circle
        drain(c)  # the telemetry of the unread second above (at speed 0: tens of simulated seconds)
        ack = command(c, sysid, M.MAV_CMD_AM_TRAJECTORY, M.AM_TRAJECTORY_CIRCLE, 0.5, 1.0, 0, 2 * math.pi + 1.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        hb = wait_msg(c, "HEARTBEAT", lambda m: ids.px4_mode_split(m.custom_mode)[1] == ids.PX4_AUTO_TRAJECTORY)
        assert hb is not None
        assert h.run_until(lambda: v.commander.mode.name == "HOLD", 60)
        p = v.commander.s.pos_w_m
        assert math.dist(p, hold) < 0.1, (p, hold)  # a full circle ends where it started
        ack = command(c, sysid, M.MAV_CMD_AM_TRAJECTORY, M.AM_TRAJECTORY_LINE, 1.0, 0.5, math.pi / 2, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert h.run_until(lambda: v.commander.mode.name == "TRAJECTORY", 10)
        assert h.run_until(lambda: v.commander.mode.name == "HOLD", 60)
        p = v.commander.s.pos_w_m
        assert abs(p[1] - (hold[1] - 1.0)) < 0.1, p  # 1 m east = -1 m in NWU y
        lat, lon, alt = v.projection.to_global((0.0, 0.0, -(hold[2] + 0.5)))
        ack = command(
            c,
            sysid,
            M.MAV_CMD_DO_REPOSITION,
            -1,
            0,
            0,
            NAN,
            use_int=True,
            frame=M.MAV_FRAME_GLOBAL_INT,
            x=int(round(lat * 1e7)),
            y=int(round(lon * 1e7)),
            z=alt,
        )
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert h.run_until(lambda: math.dist(v.commander.s.pos_w_m, (0.0, 0.0, hold[2] + 0.5)) < 0.1, 60)
        ack = command(c, sysid, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, 500.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        home = wait_msg(c, "HOME_POSITION", lambda m: m.altitude == 500_000)
        assert home is not None and abs(home.latitude - lat * 1e7) < 40  # COMMAND_LONG: float32 degrees


def test_bad_mission_item_is_rejected_and_the_old_mission_kept():
    with SimHarness(instance=18) as h:
        c = h.gcs_client()
        v = h.vehicle
        sysid = v.sysid
        good = [
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 3.0),
            (M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 10000, 20000, -3.0),
            (M.MAV_FRAME_MISSION, M.MAV_CMD_AM_CONTACT_TASK, 4.0, 0.2, 0.0, 0.05, 1, 0, 0.0),
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, 0, 0, 0.0),
        ]
        _upload(c, sysid, good)
        assert len(v.navigator.mission) == 4
        ll = _ll(1, 1)
        cases = [
            ((M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 31000, 0, 0, 0, 0, *ll, 3.0), M.MAV_MISSION_UNSUPPORTED),
            ((M.MAV_FRAME_BODY_FRD, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *ll, 3.0), M.MAV_MISSION_UNSUPPORTED_FRAME),
            (
                (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *ll, NAN),
                M.MAV_MISSION_INVALID_PARAM7,
            ),
            (
                (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, math.inf, 0, 0, 0, *ll, 3.0),
                M.MAV_MISSION_INVALID_PARAM1,
            ),
            (
                (M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 950_000_000, ll[1], 500.0),
                M.MAV_MISSION_INVALID_PARAM5_X,
            ),
            (
                (M.MAV_FRAME_MISSION, M.MAV_CMD_AM_SET_FORCE_TARGET, NAN, 0, 0, 0, 0, 0, 0.0),
                M.MAV_MISSION_INVALID_PARAM1,
            ),
            ((M.MAV_FRAME_MISSION, M.MAV_CMD_AM_TRAJECTORY, 9, 1, 0.5, 0, 10, 0, 0.0), M.MAV_MISSION_INVALID_PARAM1),
        ]
        for bad_item, result in cases:
            items = [good[0], bad_item, good[3]]
            _upload(c, sysid, items, expect=result)
            assert [it.command for it in v.navigator.mission] == [g[1] for g in good], bad_item
        assert wait_msg(c, "STATUSTEXT", lambda m: "kept the old mission" in m.text) is not None
        # out-of-sequence item
        c.mav.mission_count_send(sysid, 1, 2, 0)
        assert wait_msg(c, "MISSION_REQUEST_INT").seq == 0
        g = good[0]
        c.mav.mission_item_int_send(sysid, 1, 1, g[0], g[1], 0, 1, *g[2:6], g[6], g[7], g[8], 0)
        assert wait_msg(c, "MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
        assert len(v.navigator.mission) == 4
        # fence/rally missions are not supported; clear all works
        c.mav.mission_count_send(sysid, 1, 1, M.MAV_MISSION_TYPE_FENCE)
        assert wait_msg(c, "MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
        # set current
        c.mav.mission_set_current_send(sysid, 1, 2)
        assert wait_msg(c, "MISSION_CURRENT", lambda m: m.seq == 2) is not None
        c.mav.mission_clear_all_send(sysid, 1, 0)
        assert wait_msg(c, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        assert v.navigator.mission == []
        # mission start with no mission: denied
        assert command(c, sysid, M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_DENIED


def test_mission_from_the_ground_takeoff_waypoint_land():
    """A mission started on the ground: its takeoff item lifts the vehicle (landed state TAKEOFF, IN_AIR, no
    pre-flight auto-disarm), its land item lands it, and the vehicle disarms itself."""
    with SimHarness(instance=21, params={"COM_DISARM_PRFLT": 3.0}) as h:
        c = h.gcs_client()
        v = h.vehicle
        sysid = v.sysid
        items = [
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 2.5),
            (M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 15000, 0, -2.6),  # 1.5 m north
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, 0, 0, 0.0),
        ]
        _upload(c, sysid, items)
        assert command(c, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert command(c, sysid, M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
        seen = []
        reached = []
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            m = wait_msg(c, ["EXTENDED_SYS_STATE", "MISSION_ITEM_REACHED", "HEARTBEAT"], timeout_s=2)
            if m is None:
                continue
            if m.get_type() == "EXTENDED_SYS_STATE" and (not seen or seen[-1] != m.landed_state):
                seen.append(m.landed_state)
            elif m.get_type() == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif m.get_type() == "HEARTBEAT" and reached == [0, 1, 2] and not m.base_mode & 128:
                break
        assert reached == [0, 1, 2]
        L = M
        for st in (L.MAV_LANDED_STATE_IN_AIR, L.MAV_LANDED_STATE_LANDING, L.MAV_LANDED_STATE_ON_GROUND):
            assert st in seen, seen
        assert seen[-1] == L.MAV_LANDED_STATE_ON_GROUND
        assert not v.commander.armed and v.commander.last_disarm_reason.name == "AUTO_LANDED"
        p = v.commander.s.pos_w_m
        assert abs(p[0] - 1.5) < 0.3, p


def test_mission_file_is_armed_and_flown_from_t0():
    """--mission FILE: the ground CLI's contact-task .plan, started at simulated time 0 from the ground."""
    from tests.conftest import ROOT

    plan = str(ROOT / "ground" / "missions" / "contact_task.plan")
    with SimHarness(instance=24, mission_file=plan) as h:
        v = h.vehicle
        assert v.commander.armed and v.commander.mode.name == "MISSION"
        c = h.gcs_client()
        reached = []
        t_end = time.monotonic() + 150
        while time.monotonic() < t_end and not (reached and reached[-1] == 4 and not v.commander.armed):
            m = wait_msg(c, "MISSION_ITEM_REACHED", timeout_s=1)
            if m is not None:
                reached.append(m.seq)
        assert reached == [0, 1, 2, 3, 4], reached
        assert h.run_until(lambda: not v.commander.armed, 30)
        assert v.navigator.contact_state() == M.AM_CONTACT_STATE_DONE


def test_mission_upload_retries_then_cancels_and_keeps_the_old_mission():
    with SimHarness(instance=28) as h:
        c = h.gcs_client()
        v = h.vehicle
        sysid = v.sysid
        good = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 3.0)]
        _upload(c, sysid, good)
        drain(c)
        c.mav.mission_count_send(sysid, 1, 2, 0)
        first = wait_msg(c, "MISSION_REQUEST_INT")
        assert first is not None and first.seq == 0
        t0 = time.monotonic()
        again = wait_msg(c, "MISSION_REQUEST_INT", lambda m: m.seq == 0, 5)  # lost: asked again
        assert again is not None and time.monotonic() - t0 > 0.3
        g = good[0]
        c.mav.mission_item_int_send(sysid, 1, 0, g[0], g[1], 0, 1, *g[2:6], g[6], g[7], g[8], 0)
        assert wait_msg(c, "MISSION_REQUEST_INT", lambda m: m.seq == 1) is not None
        ack = wait_msg(c, "MISSION_ACK", timeout_s=15)  # item 1 never comes: retries, then cancelled
        assert ack is not None and ack.type == M.MAV_MISSION_OPERATION_CANCELLED
        assert [it.command for it in v.navigator.mission] == [M.MAV_CMD_NAV_TAKEOFF]
