"""In-process SITL for GCS tests: the sitl Plant and a VehicleApp in lockstep in a background thread,
no sim sockets; the vehicle's GCS links are real UDP sockets on 127.0.0.1 (ports of `instance`).

    with SimHarness(instance=11) as h:        # starts the loop thread
        gcs = h.gcs_client()                  # pymavlink client listening on the GCS port of the instance
        ...
        h.run_until(lambda: h.vehicle.commander.armed, timeout_s=5)

`speed`: simulated seconds per wall second (0 = as fast as possible). Offboard tests use 1.0, since a client
that streams at a wall-clock rate needs simulated time to pass at that rate.
"""

from __future__ import annotations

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

M = dialect


class SimHarness:
    def __init__(self, instance: int = 10, speed: float = 0.0, plant_scenario: str = "default",
                 sim_overrides: tuple[str, ...] = (), params: dict | None = None, signing_key: bytes | None = None,
                 log_dir: str | None = None, scenario: str | None = None, gcs_urls=None) -> None:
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
        self.vehicle = VehicleApp(store, gcs_urls=gcs_urls, instance=instance, scenario=scenario,
                                  log_dir=log_dir, signing_key=signing_key)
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
            while not self._stop.is_set():
                with self._lock:
                    for _ in range(20):
                        self.step()
                if self.speed > 0:
                    ahead = (self.plant.t_us - t_sim0) * 1e-6 / self.speed - (time.monotonic() - t_wall0)
                    if ahead > 0:
                        time.sleep(ahead)
                else:
                    time.sleep(0)  # let the test thread run
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            self.error = exc

    def start(self) -> SimHarness:
        self._thread = threading.Thread(target=self._run, name="sim-harness", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        for c in self._clients:
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass
        self.vehicle.close()

    def __enter__(self) -> SimHarness:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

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
        """A pymavlink client listening where the vehicle sends (GCS port of the instance by default)."""
        port = ids.gcs_port(self.instance) if port is None else port
        c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=source_system,
                                       source_component=190, dialect="aerial_manipulator")
        self._clients.append(c)
        c.wait_heartbeat(timeout=10)
        if heartbeat:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return c
