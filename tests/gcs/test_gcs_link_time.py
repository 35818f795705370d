"""Link-loss timeouts and the speed factor (flightstack.px4_params.link_loss_scale): the GCS-heartbeat
timeout COM_DL_LOSS_T counts that many simulated seconds per second above real time, as in PX4's SITL, and
plain simulated seconds at real time. In-process vehicle with real UDP GCS sockets (tests/gcs/harness.py)."""

from __future__ import annotations

import pytest

from flightstack.commander import FailsafeReason
from flightstack.px4_params import link_loss_scale
from protocol.mav import dialect
from tests.gcs.harness import SimHarness, command

M = dialect


def test_scale_rule():
    assert link_loss_scale(1.0) == 1.0 and link_loss_scale(0.5) == 1.0 and link_loss_scale(0.0) == 1.0
    assert link_loss_scale(20.0) == 20.0 and link_loss_scale(50.0) == 50.0


@pytest.mark.parametrize("speed", [1.0, 20.0])
def test_gcs_link_loss_after_com_dl_loss_t_times_the_speed_factor(speed):
    params = {"NAV_DLL_ACT": 1, "COM_DL_LOSS_T": 1.0, "COM_DISARM_PRFLT": -1.0}
    with SimHarness(instance=33, params=params, link_speed=speed) as h:
        c = h.gcs_client()  # heartbeats at connection, then silence
        v = h.vehicle
        assert command(c, v.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # the failsafe is armed-only
        assert h.run_until(lambda: v.commander.last_gcs_heartbeat_us is not None, 10)
        assert h.run_until(lambda: FailsafeReason.GCS_LINK_LOST in v.commander.failsafes, 60)
        with h._lock:
            gap_s = (v.now_us - v.commander.last_gcs_heartbeat_us) * 1e-6
    # detected on a 20 ms check, read by this thread while the loop runs on as fast as it can: 0.5 s of slack
    assert 1.0 * speed <= gap_s <= 1.0 * speed + 0.5, gap_s
