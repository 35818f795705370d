"""Issue 22 over real UDP (in-process plant + vehicle, tests/gcs/harness.py): a contact task on a wall 1 m
ahead, and the refusals before the approach with their reasons. About 25 s of simulated flight (take off to
1.5 m, refusals, approach 0.3 m at 0.1 m/s, engage at 5 N, slide 0.2 m east, back off).

The world: the simulator's contact plane is a vertical wall at x = 1 m (outward normal -x_W), friction 0.1
(the scenario `wall-push`'s smooth wall); AM_FRICTION 0.1 to match."""

from __future__ import annotations

import math

from .harness import M, SimHarness, command, takeoff_to, wait_msg

WALL = ("contact.plane_point_w_m=[1.0, 0.0, 0.0]", "contact.plane_normal_w=[-1.0, 0.0, 0.0]",
        "contact.friction_coeff=0.1")  # fmt: skip


def _denied_with(c, sysid, cmd, params, words: str) -> None:
    """COMMAND_ACK DENIED, and the reason in the STATUSTEXT that follows (PX4's chunks of 50 characters joined:
    the last is shorter)."""
    ack = command(c, sysid, cmd, *params)
    assert ack.result == M.MAV_RESULT_DENIED, ack
    text = ""
    while True:
        first = not text
        m = wait_msg(c, "STATUSTEXT", lambda m, first=first: "denied" in m.text or not first, timeout_s=5)
        assert m is not None, (words, text)
        text += m.text
        if len(m.text) < 50:
            break
    assert words in text, text


def test_wall_contact_and_refusals_before_the_approach():
    with SimHarness(instance=19, sim_overrides=WALL, params={"AM_ENGAGE_T": 1.0, "AM_FRICTION": 0.1}) as h:
        c = h.gcs_client()
        v = h.vehicle
        takeoff_to(h, c, 1.5)
        # a ceiling: the arm cannot point up
        _denied_with(c, v.sysid, M.MAV_CMD_AM_SET_CONTACT_PLANE, (0, 0, 1, 0, 0, 0, -2.5), "joint 1 would need")
        # a zero normal is a bad parameter
        _denied_with(c, v.sysid, M.MAV_CMD_AM_SET_CONTACT_PLANE, (0, 0, 0, 0, 1, 0, -1.5), "must not be zero")
        # the wall 1 m north, touched at 1.5 m
        ack = command(c, v.sysid, M.MAV_CMD_AM_SET_CONTACT_PLANE, -1, 0, 0, 0, 1.0, 0.0, -1.5)
        assert ack.result == M.MAV_RESULT_ACCEPTED, ack
        # 14 N sliding along it: the friction's yaw torque and the pitch torque are more than the rotors have
        _denied_with(c, v.sysid, M.MAV_CMD_AM_CONTACT_TASK, (14.0, 0, 0.2, 0.1, 1), "14 N cannot be held")
        assert v.navigator.contact_task() is None
        ack = command(c, v.sysid, M.MAV_CMD_AM_CONTACT_TASK, 5.0, 0, 0.2, 0.1, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED, ack
        touched = wait_msg(c, "STATUSTEXT", lambda m: "touched" in m.text, timeout_s=60)
        assert touched is not None and "(0.75, " in touched.text, touched  # the CoM 0.25 m off the wall
        assert h.run_until(lambda: v.navigator.contact_state() == M.AM_CONTACT_STATE_SLIDE, 60)
        f = v.frame
        assert abs(f.normal_force_n - 5.0) < 0.5, f.normal_force_n  # engaged: within AM_ENGAGE_TOL
        assert abs(v.navigator.last_setpoint.yaw_rad) < 1e-9  # facing the wall (north)
        done = (M.AM_CONTACT_STATE_DONE, M.AM_CONTACT_STATE_FAILED)
        assert h.run_until(lambda: v.navigator.contact_state() in done, 60)
        ct = v.navigator.contact_task() or v.navigator._last_contact
        assert v.navigator.contact_state() == M.AM_CONTACT_STATE_DONE, ct and ct.failed_reason
        p = v.frame.pos_ned_m  # backed off along the normal, 0.2 m east of where it touched
        assert p[0] < 0.75 - 0.25 and abs(p[1] - 0.2) < 0.02, p
        assert math.isclose(v.frame.normal_force_n, 0.0)
        h.check()
