"""Several vehicles side by side: instances 0, 1 and 2 (the real default ports: UDP API 14540-14542, all on the
GCS port 14550 as PX4's instances are, system ids 1-3), each with its sim link over zenoh on its own key
(`zenoh:am/<sysid>/sim`), each flown by its own ground CLI to its own altitude. One ground station on 14550
hears all three. None sees the others' commands: every vehicle's gcs.tlog holds commands addressed to it only
and no frame of another vehicle, and each flies its own altitude (`ground status`).
"""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import pytest

from protocol import ids
from protocol.mav import mavutil
from tests.robustness.rig import SitlRun, wait_for
from tests.system.procs import PY, ROOT, Procs, env

INSTANCES = (0, 1, 2)
ALT = {0: 3.0, 1: 4.0, 2: 5.0}  # above MIS_TAKEOFF_ALT (2.5 m), which PX4 would raise a lower one to


def ground(instance: int, *args: str, timeout: float = 150.0) -> subprocess.CompletedProcess:
    url = f"udpin:127.0.0.1:{ids.api_port(instance)}"
    return subprocess.run([PY, "-m", "ground", "--connect", url, "--timeout", "10", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, env=env())


def status(instance: int) -> dict | None:
    p = ground(instance, "--json", "status", timeout=60)
    if p.returncode != 0:
        return None
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return None


def tlog_messages(path):
    m = mavutil.mavlink_connection(str(path), dialect="aerial_manipulator")
    out = []
    while (msg := m.recv_msg()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    m.close()
    return out


@pytest.mark.slow
def test_three_vehicles_each_flown_by_its_own_ground_cli(tmp_path):
    procs = Procs()
    runs = {}
    try:
        for n in INSTANCES:
            sysid = ids.vehicle_sysid(n)
            runs[n] = SitlRun(procs, tmp_path, n, "--sim-link", f"zenoh:am/{sysid}/sim", "--param",
                              "COM_DISARM_PRFLT=-1", speed=0.0, name=f"v{n}")
        for n, r in runs.items():
            assert wait_for(lambda n=n: (s := status(n)) is not None and s.get("pos_ned_m") is not None, 120), \
                r.text()[-3000:]
        # a ground station on the GCS port (QGroundControl's default) hears every vehicle's heartbeat
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ids.GCS_PORT}", dialect="aerial_manipulator")
        try:
            heard: set[int] = set()
            want = {ids.vehicle_sysid(n) for n in INSTANCES}
            deadline = time.monotonic() + 30
            while not want <= heard and time.monotonic() < deadline:
                m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if m is not None:
                    heard.add(m.get_srcSystem())
            assert want <= heard, f"heard on {ids.GCS_PORT}: {heard}, want {want}"
        finally:
            gcs.close()
        results: dict[int, list] = {}

        def fly(n: int) -> None:
            out = []
            for args in (("arm",), ("takeoff", str(ALT[n]))):
                p = ground(n, *args)
                out.append((args, p.returncode, p.stderr[-500:]))
                if p.returncode != 0:
                    break
            results[n] = out

        threads = [threading.Thread(target=fly, args=(n,)) for n in INSTANCES]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=200)
        for n in INSTANCES:
            assert all(rc == 0 for _, rc, _ in results.get(n, [(None, 1, "no result")])), (n, results.get(n))
        for n in INSTANCES:
            s = status(n)
            assert s is not None, n
            assert s.get("armed") is True, (n, s)
            z = s["pos_ned_m"][2]
            assert abs(-z - ALT[n]) < 0.4, f"vehicle {n} at {-z:.2f} m, expected {ALT[n]} m"
    finally:
        for r in runs.values():
            r.close()
        procs.stop_all()
    for n, r in runs.items():
        sysid = ids.vehicle_sysid(n)
        msgs = tlog_messages(r.log_dir / "gcs.tlog")
        assert msgs, n
        others = {m.get_srcSystem() for m in msgs} & {ids.vehicle_sysid(k) for k in INSTANCES if k != n}
        assert not others, f"vehicle {n}'s GCS link carried frames of vehicles {others}"
        cmds = [m for m in msgs if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and m.get_srcSystem() != sysid]
        assert cmds, f"vehicle {n} got no command"
        assert {m.target_system for m in cmds} <= {0, sysid}, (n, {m.target_system for m in cmds})
        takeoffs = [m for m in cmds if m.command == 22]
        assert takeoffs and all(math.isclose(m.param7 - takeoffs[0].param7, 0.0) for m in takeoffs)
        assert (r.log_dir / "sim.tlog").stat().st_size > 1_000_000, n  # its own lockstep ran over zenoh
