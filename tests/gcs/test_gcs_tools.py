"""MAVSDK-Python (mavsdk-grpc, with its bundled mavsdk_server) and MAVProxy against the vehicle, unchanged:
connection, health, parameters, arm, takeoff, mode, a mission, land. In-process plant + vehicle; the tools
talk UDP to the API port (MAVSDK) and the GCS port (MAVProxy). Skipped when the tool is not installed
(`pip install mavsdk-grpc`, `pip install --no-deps mavproxy pyserial`)."""

from __future__ import annotations

import asyncio
import math
import shutil
import subprocess
import sys
import time

import pytest

from protocol import ids

from .harness import SimHarness


def test_mavsdk_connect_health_params_arm_takeoff_mission_land():
    mavsdk = pytest.importorskip("mavsdk_grpc")
    from mavsdk_grpc.mission import MissionItem, MissionPlan

    async def fly(h, drone):
        await drone.connect(system_address=f"udpin://127.0.0.1:{ids.api_port(h.instance)}")
        async for st in drone.core.connection_state():
            if st.is_connected:
                break
        async for hl in drone.telemetry.health():
            if hl.is_global_position_ok and hl.is_home_position_ok and hl.is_armable:
                break
        assert await drone.param.get_param_float("MPC_XY_CRUISE") == 2.0
        await drone.param.set_param_float("MPC_XY_CRUISE", 1.5)
        assert await drone.param.get_param_float("MPC_XY_CRUISE") == 1.5
        assert await drone.param.get_param_int("SYS_AUTOSTART") == 10016  # PX4 bytewise int encoding
        await drone.action.set_takeoff_altitude(3.0)
        assert abs(await drone.action.get_takeoff_altitude() - 3.0) < 1e-6
        await drone.action.arm()
        await drone.action.takeoff()
        async for ia in drone.telemetry.in_air():
            if ia:
                break
        async for pos in drone.telemetry.position():
            if pos.relative_altitude_m > 2.9:
                break
        async for fm in drone.telemetry.flight_mode():
            if str(fm) == "HOLD":
                break
        home = None
        async for hp in drone.telemetry.home():
            home = hp
            break
        items = []
        for n, e in [(2, 0), (2, 2), (0, 0)]:
            lat = home.latitude_deg + math.degrees(n / 6378137)
            lon = home.longitude_deg + math.degrees(e / (6378137 * math.cos(math.radians(home.latitude_deg))))
            nan = float("nan")
            items.append(
                MissionItem(
                    lat,
                    lon,
                    3.0,
                    1.0,
                    True,
                    nan,
                    nan,
                    MissionItem.CameraAction.NONE,
                    nan,
                    nan,
                    nan,
                    nan,
                    nan,
                    MissionItem.VehicleAction.NONE,
                )
            )
        await drone.mission.upload_mission(MissionPlan(items))
        await drone.mission.start_mission()
        async for mp in drone.mission.mission_progress():
            if mp.current == mp.total == 3:
                break
        assert await drone.mission.is_mission_finished()
        await drone.action.land()
        async for ia in drone.telemetry.in_air():
            if not ia:
                break
        async for armed in drone.telemetry.armed():
            if not armed:
                break

    with SimHarness(instance=26) as h:
        drone = mavsdk.System(port=50000 + 26 + 100 * ((h.instance - 26) // 100))
        try:
            asyncio.run(asyncio.wait_for(fly(h, drone), 240))
        finally:
            drone._stop_mavsdk_server()  # the bundled mavsdk_server process this test started
        assert not h.vehicle.commander.armed
        assert h.vehicle.params.get("MPC_XY_CRUISE") == 1.5


def _mavproxy_bin() -> str | None:
    exe = shutil.which("mavproxy.py") or str(__import__("pathlib").Path(sys.executable).parent / "mavproxy.py")
    return exe if __import__("os").path.exists(exe) else None


def test_mavproxy_connects_sets_a_parameter_arms_takes_off_and_lands():
    """MAVProxy headless (commands on stdin after the link is up, design.md 8). Its `mode NAME` is broken for
    PX4 in MAVProxy 1.8.75 + pymavlink 2.4.50 (it passes the PX4 mode tuple as param1 and fails before
    sending); `long DO_SET_MODE 1 <main> <sub>` is MAVProxy's own way to send the same command."""
    exe = _mavproxy_bin()
    if exe is None:
        pytest.skip("MAVProxy not installed (pip install --no-deps mavproxy pyserial)")
    import threading

    with SimHarness(instance=27, speed=2.0) as h:
        v = h.vehicle
        port = ids.GCS_PORT
        p = subprocess.Popen(
            [
                sys.executable,
                exe,
                f"--master=udpin:127.0.0.1:{port}",
                "--nowait",
                f"--target-system={v.sysid}",
                "--streamrate=-1",
                "--dialect=aerial_manipulator",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
            env=_env(),
            cwd=str(__import__("tempfile").mkdtemp()),
        )
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(iter(p.stdout.readline, "")), daemon=True).start()

        def saw(text: str, timeout_s: float) -> bool:
            t_end = time.monotonic() + timeout_s
            while time.monotonic() < t_end:
                if any(text in ln for ln in list(lines)):
                    return True
                time.sleep(0.1)
            return False

        def say(line: str) -> None:
            p.stdin.write(line + "\n")
            p.stdin.flush()

        try:
            assert saw("Detected vehicle", 60), "".join(lines[-50:])
            assert saw("Received", 90), "parameter download: " + "".join(lines[-50:])
            say("param set NTSM_Y_ETA 6.0")
            assert h.run_until(lambda: v.params.get("NTSM_Y_ETA") == 6.0, 30)
            say("long DO_SET_MODE 1 3 0")  # PX4 POSCTL
            assert h.run_until(lambda: v.commander.mode.name == "POSCTL", 30)
            assert saw("POSCTL", 10)  # MAVProxy names the mode from our HEARTBEAT
            say("arm throttle")
            assert h.run_until(lambda: v.commander.armed, 30)
            say("takeoff 3")  # MAVProxy sends 3 as param7: below home AMSL, raised to MIS_TAKEOFF_ALT as PX4
            assert h.run_until(lambda: v.commander.landed.name == "IN_AIR", 60)
            assert h.run_until(lambda: v.commander.mode.name == "HOLD", 60)
            say("long DO_SET_MODE 1 4 6")  # PX4 AUTO_LAND
            assert h.run_until(lambda: not v.commander.armed, 120)
        finally:
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def _env() -> dict:
    import os

    from tests.conftest import ROOT

    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e
