"""The issue's end-to-end test against the real processes (scripts/start_sitl.sh: sitl + flightstack in
lockstep over TCP), with a pymavlink client on the GCS port."""

from __future__ import annotations

import time

import pytest

from protocol import ids
from protocol.mav import mavutil
from tests.system.procs import Procs

from .harness import M, fly_issue_sequence, wait_msg

INSTANCE = 61  # not 51 / 71: instance i's GCS port is instance i+10's API port


@pytest.fixture
def procs():
    p = Procs()
    try:
        yield p
    finally:
        p.stop_all()


def test_real_processes_issue_sequence(procs, tmp_path):
    log = tmp_path / "start_sitl.out"
    p = procs.start_sitl_sh(
        "--instance", str(INSTANCE), "--speed", "0", "--log-dir", str(tmp_path / "logs"), "--headless", log_path=log
    )
    # the client talks first to the vehicle's GCS-side port and is answered there (PX4's rule): a listener on
    # the GCS port 14550 would also hear every other vehicle of a parallel run
    c = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{ids.gcs_local_port(INSTANCE)}",
        source_system=255,
        source_component=190,
        dialect="aerial_manipulator",
    )
    c.only_sysid = ids.vehicle_sysid(INSTANCE)
    try:
        hb = None
        t_end = time.monotonic() + 120
        while hb is None and time.monotonic() < t_end and p.poll() is None:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = c.wait_heartbeat(timeout=1)
        assert hb is not None, log.read_text()[-3000:]
        out = fly_issue_sequence(c, ids.vehicle_sysid(INSTANCE), timeout_scale=2.0)
        assert out["param_count"] > 100
        assert p.poll() is None, "the SITL must still run"
        assert wait_msg(c, "HEARTBEAT", timeout_s=10) is not None
    finally:
        c.close()
    procs.stop_all()
    tlog = tmp_path / "logs" / "gcs.tlog"
    if not tlog.exists():  # start_sitl.sh may put the run in a sub-folder
        found = list((tmp_path / "logs").rglob("gcs.tlog"))
        assert found, "no gcs.tlog"
        tlog = found[0]
    rd = mavutil.mavlink_connection(str(tlog), dialect="aerial_manipulator")
    kinds = set()
    while (m := rd.recv_match()) is not None:
        kinds.add((m.get_type(), m.get_srcSystem() == ids.vehicle_sysid(INSTANCE)))
    assert ("MISSION_ITEM_INT", False) in kinds and ("MISSION_ITEM_REACHED", True) in kinds
