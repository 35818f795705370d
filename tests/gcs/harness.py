"""In-process SITL for GCS tests: the sitl Plant and a VehicleApp in lockstep in a background thread,
no sim sockets; the vehicle's GCS links are real UDP sockets on 127.0.0.1 (ports of `instance`).

    with SimHarness(instance=11) as h:        # starts the loop thread
        gcs = h.gcs_client()                  # pymavlink client talking to the vehicle's GCS-side port
        ...
        h.run_until(lambda: h.vehicle.commander.armed, timeout_s=5)

`speed`: simulated seconds per wall second (0 = as fast as possible). Offboard tests use 1.0, since a client
that streams at a wall-clock rate needs simulated time to pass at that rate.
"""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np

from flightstack.params import ParamStore
from flightstack.vehicle import VehicleApp
from protocol import ids
from protocol.mav import dialect, mavutil
from sitl import scenarios as sitl_scenarios
from sitl import wire
from sitl.params import load_sim_config
from sitl.plant import Plant
from tests.udp import big_receive_buffer, local_port, udp_drops

M = dialect


class SimHarness:
    def __init__(
        self,
        instance: int = 10,
        speed: float = 0.0,
        plant_scenario: str = "default",
        sim_overrides: tuple[str, ...] = (),
        params: dict | None = None,
        signing_key: bytes | None = None,
        log_dir: str | None = None,
        scenario: str | None = None,
        gcs_urls=None,
        mission_file: str | None = None,
        link_speed: float = 1.0,
    ) -> None:
        self.instance = instance
        self.speed = speed
        cfg = load_sim_config(None, list(sim_overrides))
        cfg2, state = sitl_scenarios.setup(plant_scenario, cfg)
        self.plant = Plant(cfg2, np.random.default_rng(1))
        self.plant.reset(state)
        store = ParamStore()
        if params:
            r = store.set_many(params)
            assert r is None, r
        # another run of this suite may hold the instance's ports: try instance + 100 k (bounded)
        for k in range(6):
            try:
                inst = instance + 100 * k
                self.vehicle = VehicleApp(
                    store,
                    gcs_urls=gcs_urls,
                    instance=inst,
                    scenario=scenario,
                    log_dir=log_dir,
                    signing_key=signing_key,
                    mission_file=mission_file,
                    speed=link_speed,  # the speed factor the link-loss timeouts scale by (a run's --speed)
                )
                self.instance = inst
                break
            except OSError:
                if k == 5 or gcs_urls is not None:
                    raise
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.max_tick_wall_s = 0.0
        self._clients: list = []

    # --- loop -----------------------------------------------------------------------------------------
    def step(self) -> None:
        p = self.plant
        frame = wire.sample_to_frame(p.sample(), p.truth())
        t0 = time.perf_counter()
        act = self.vehicle.on_sensor_frame(frame)
        dt = time.perf_counter() - t0
        if dt > self.max_tick_wall_s:
            self.max_tick_wall_s = dt
        inputs, _bad = wire.actuators_to_inputs(wire.round_actuator_frame(act))
        p.step(inputs)

    def _run(self) -> None:
        try:
            t_wall0 = time.monotonic()
            t_sim0 = self.plant.t_us
            speed = self.speed
            while not self._stop.is_set():
                with self._lock:
                    for _ in range(20):
                        self.step()
                if self.speed != speed:  # re-anchor the pacing when a test changes the speed
                    speed = self.speed
                    t_wall0, t_sim0 = time.monotonic(), self.plant.t_us
                if self.speed > 0:
                    ahead = (self.plant.t_us - t_sim0) * 1e-6 / self.speed - (time.monotonic() - t_wall0)
                    if ahead > 0:
                        time.sleep(ahead)
                else:
                    time.sleep(0)  # let the test thread run
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            self.error = exc

    def start(self) -> SimHarness:
        self.step()  # the first step compiles the numba kernels (may take long): no client timeout runs yet
        self._thread = threading.Thread(target=self._run, name="sim-harness", daemon=True)
        self._thread.start()
        return self

    def check(self) -> None:
        """Raise if the loop thread died or the vehicle logged a fault outside its control path."""
        if self.error is not None:
            raise RuntimeError("sim harness loop failed") from self.error
        assert not self.vehicle.faults, f"vehicle faults: {self.vehicle.faults}"

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=60)
        for c in self._clients:
            with contextlib.suppress(Exception):
                c.close()
        self.vehicle.close()

    def __enter__(self) -> SimHarness:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if exc[0] is None:
            self.check()

    # --- helpers -------------------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.plant.t_us * 1e-6

    def run_until(self, cond, timeout_s: float = 10.0, sim_timeout_s: float | None = None) -> bool:
        """Wait (wall-bounded) until cond() holds; checks the loop thread is healthy."""
        t_end = time.monotonic() + timeout_s
        sim_end = None if sim_timeout_s is None else self.t_s + sim_timeout_s
        while time.monotonic() < t_end:
            if self.error is not None:
                raise RuntimeError("sim harness loop failed") from self.error
            with self._lock:
                ok = cond()
            if ok:
                return True
            if sim_end is not None and self.t_s > sim_end:
                return False
            time.sleep(0.005)
        return False

    def gcs_client(self, port: int | None = None, source_system: int = 255, heartbeat: bool = True):
        """A pymavlink client. Default: it talks first, from an ephemeral port, to the vehicle's GCS-side local
        port (the vehicle answers whoever talks to it; no fixed port to collide with a parallel run). With
        `port`: it listens there (udpin) for what the vehicle sends to its default remote (PX4's GCS/API ports).
        """
        if port is None:
            url = f"udpout:127.0.0.1:{ids.gcs_local_port(self.instance)}"
        else:
            url = f"udpin:127.0.0.1:{port}"
        c = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=190, dialect="aerial_manipulator"
        )
        self._clients.append(c)
        big_receive_buffer(c)  # the loop outruns a Python reader at speed 0: no kernel drops (tests/udp.py)
        c.only_sysid = self.vehicle.sysid
        if port is None or heartbeat:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert c.wait_heartbeat(timeout=30) is not None, "no HEARTBEAT from the vehicle"
        if heartbeat:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return c


# --- client helpers -------------------------------------------------------------------------------------------
NAN = float("nan")


def command(
    c,
    sysid: int,
    cmd: int,
    *params: float,
    timeout_s: float = 15.0,
    compid: int = 1,
    use_int: bool = False,
    frame: int = 0,
    x: int = 0,
    y: int = 0,
    z: float = 0.0,
):
    """Send COMMAND_LONG (or COMMAND_INT) and return its COMMAND_ACK; AssertionError on timeout, saying how
    many datagrams the client's kernel dropped (a lost ACK there is the client's loss, tests/udp.py)."""
    p = list(params) + [0.0] * (7 - len(params))
    port = local_port(c)
    drops0 = udp_drops(port) if port else None
    if use_int:
        c.mav.command_int_send(sysid, compid, frame, cmd, 0, 0, p[0], p[1], p[2], p[3], x, y, z)
    else:
        c.mav.command_long_send(sysid, compid, cmd, 0, *p)
    ack = wait_msg(c, "COMMAND_ACK", lambda m: m.command == cmd, timeout_s)
    if ack is None:
        drops1 = udp_drops(port) if port else None
        lost = None if drops0 is None or drops1 is None else drops1 - drops0
        raise AssertionError(f"no COMMAND_ACK for command {cmd} within {timeout_s} s; the client's kernel dropped "
                             f"{lost} datagrams meanwhile")
    return ack


def _ours(c, m) -> bool:
    """Messages from the vehicle under test only: every instance sends to the GCS port 14550 (and it is
    instance 10's API port), so another run may send to the same port."""
    only = getattr(c, "only_sysid", None)
    return only is None or m.get_srcSystem() == only


def wait_msg(c, types, cond=None, timeout_s: float = 15.0):
    """First message of `types` (str or list) satisfying cond, within a wall timeout; None otherwise."""
    t_end = time.monotonic() + timeout_s
    while True:
        left = t_end - time.monotonic()
        if left <= 0:
            return None
        m = c.recv_match(type=types, blocking=True, timeout=min(left, 0.5))
        if m is not None and _ours(c, m) and (cond is None or cond(m)):
            return m


def collect(c, types, duration_s: float) -> list:
    """Every message of `types` received during duration_s of wall time."""
    out = []
    t_end = time.monotonic() + duration_s
    while time.monotonic() < t_end:
        m = c.recv_match(type=types, blocking=True, timeout=max(0.01, min(0.2, t_end - time.monotonic())))
        if m is not None and _ours(c, m):
            out.append(m)
    return out


def drain(c) -> None:
    while c.recv_match(blocking=False) is not None:
        pass


def texts_until(c, predicate, timeout_s: float = 5.0):
    """Wait for a STATUSTEXT whose text satisfies predicate; returns the text or None."""
    m = wait_msg(c, "STATUSTEXT", lambda m: predicate(m.text), timeout_s)
    return None if m is None else m.text


def takeoff_to(h, c, alt_m: float = 3.0) -> None:
    """Arm and take off to alt_m above home; waits until the vehicle holds there."""
    v = h.vehicle
    ack = command(c, v.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, ack
    home_alt = v.navigator.home_global()[2]
    ack = command(c, v.sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home_alt + alt_m)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, ack
    assert h.run_until(lambda: v.commander.mode.name == "HOLD" and v.commander.landed.name == "IN_AIR", 30)


# --- the issue's sequence, over MAVLink only (used in process and against the real processes) -------------
def _ll_of(home_lat_e7: int, home_lon_e7: int, n_m: float, e_m: float) -> tuple[int, int]:
    import math

    lat0 = home_lat_e7 * 1e-7
    lat = lat0 + math.degrees(n_m / 6_378_137.0)
    lon = home_lon_e7 * 1e-7 + math.degrees(e_m / (6_378_137.0 * math.cos(math.radians(lat0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def landed_state(c) -> int:
    return wait_msg(c, "EXTENDED_SYS_STATE").landed_state


def fly_issue_sequence(c, sysid: int, timeout_scale: float = 1.0) -> dict:
    """HEARTBEAT as PX4 quadrotor, full parameter download, set + read back a gain, arm, takeoff to 3 m,
    a 4-item mission with MISSION_ITEM_REACHED for each, a contact task at 4 N, land, disarm; the landed
    state at each stage. Asserts as it goes; returns what it saw."""
    import math

    ts = timeout_scale
    out: dict = {}
    hb = wait_msg(c, "HEARTBEAT", lambda m: m.get_srcSystem() == sysid, 30 * ts)
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert landed_state(c) == M.MAV_LANDED_STATE_ON_GROUND
    # the whole parameter list
    drain(c)
    c.mav.param_request_list_send(sysid, 1)
    got: dict = {}
    count = None
    t_end = time.monotonic() + 60 * ts
    while time.monotonic() < t_end and (count is None or len(got) < count):
        m = wait_msg(c, "PARAM_VALUE", timeout_s=5 * ts)
        if m is None:
            break
        count = m.param_count
        got[m.param_index] = m.param_id
    assert count is not None and len(got) == count, (len(got), count)
    out["param_count"] = count
    c.mav.param_set_send(sysid, 1, b"NTSM_Z_ETA", 5.5, M.MAV_PARAM_TYPE_REAL32)
    assert wait_msg(c, "PARAM_VALUE", lambda m: m.param_id == "NTSM_Z_ETA" and m.param_value == 5.5) is not None
    c.mav.param_request_read_send(sysid, 1, b"NTSM_Z_ETA", -1)
    assert wait_msg(c, "PARAM_VALUE", lambda m: m.param_id == "NTSM_Z_ETA").param_value == 5.5
    # arm, take off to 3 m above home
    assert command(c, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    command(c, sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    home = wait_msg(c, "HOME_POSITION")
    ack = command(c, sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home.altitude * 1e-3 + 3.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    states = []
    t_end = time.monotonic() + 60 * ts
    while time.monotonic() < t_end:
        m = wait_msg(c, ["EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT"], timeout_s=2)
        if m is None:
            continue
        if m.get_type() == "EXTENDED_SYS_STATE":
            if not states or states[-1] != m.landed_state:
                states.append(m.landed_state)
        elif abs(m.relative_alt - 3000) < 50 and abs(m.vz) < 10:
            break
    assert M.MAV_LANDED_STATE_IN_AIR in states, states
    out["takeoff_states"] = states
    assert landed_state(c) == M.MAV_LANDED_STATE_IN_AIR
    # a 4-item mission (relative-altitude global frame), flown with MISSION_ITEM_REACHED each
    pts = [(2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]
    c.mav.mission_count_send(sysid, 1, len(pts), 0)
    while True:
        r = wait_msg(c, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        assert r is not None
        if r.get_type() == "MISSION_ACK":
            assert r.type == M.MAV_MISSION_ACCEPTED, r
            break
        x, y = _ll_of(home.latitude, home.longitude, *pts[r.seq])
        cmd = M.MAV_CMD_NAV_LOITER_TIME if r.seq == 2 else M.MAV_CMD_NAV_WAYPOINT
        c.mav.mission_item_int_send(
            sysid,
            1,
            r.seq,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            cmd,
            0,
            1,
            1.0 if r.seq == 2 else 0.0,
            0,
            0,
            NAN,
            x,
            y,
            3.0,
            0,
        )
    ack = command(c, sysid, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    reached = []
    t_end = time.monotonic() + 120 * ts
    while len(reached) < 4 and time.monotonic() < t_end:
        m = wait_msg(c, "MISSION_ITEM_REACHED", timeout_s=2)
        if m is not None:
            reached.append(m.seq)
    assert reached == [0, 1, 2, 3], reached
    out["reached"] = reached
    assert landed_state(c) == M.MAV_LANDED_STATE_IN_AIR
    # contact task at 4 N: approach, engage, slide 0.2 m north, retract
    ack = command(c, sysid, M.MAV_CMD_AM_CONTACT_TASK, 4.0, 0.2, 0.0, 0.05, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    cstates, forces = [], []
    t_end = time.monotonic() + 180 * ts
    while time.monotonic() < t_end:
        m = wait_msg(c, "CONTACT_STATUS", timeout_s=2)
        if m is None:
            continue
        if not cstates or cstates[-1] != m.state:
            cstates.append(m.state)
        if m.state == M.AM_CONTACT_STATE_SLIDE:
            forces.append(m.force_measured)
        if m.state in (M.AM_CONTACT_STATE_DONE, M.AM_CONTACT_STATE_FAILED):
            break
    assert [s for s in cstates if s != M.AM_CONTACT_STATE_IDLE] == [1, 2, 3, 4, 5], cstates
    assert forces and abs(sum(forces) / len(forces) - 4.0) < 0.5, forces
    out["slide_force_mean_n"] = sum(forces) / len(forces)
    assert landed_state(c) == M.MAV_LANDED_STATE_IN_AIR
    # land, touch down, disarm by itself
    assert command(c, sysid, M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    assert wait_msg(c, "EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_LANDING) is not None
    assert (
        wait_msg(c, "EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND, 90 * ts) is not None
    )
    hb = wait_msg(c, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 30 * ts)
    assert hb is not None, "no auto-disarm after landing"
    gp = wait_msg(c, "GLOBAL_POSITION_INT")
    assert abs(gp.relative_alt) < 100 and math.isfinite(gp.lat)
    return out
