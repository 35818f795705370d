"""`ground view`: the same scene, live, from a running vehicle over the GCS link (any URL the ground CLI takes:
the API port udpin:127.0.0.1:14540+N, udpout:127.0.0.1:14580+N, the GCS port, or zenoh).

A reader thread pumps a `ground.link.Vehicle` (which sends the 1 Hz GCS heartbeat, as `ground watch` does) and
keeps the latest of LOCAL_POSITION_NED, ATTITUDE_QUATERNION, JOINT_STATE, CONTACT_WRENCH, CONTACT_STATUS,
FORCE_TARGET, CONTROLLER_STATUS, POSITION_TARGET_LOCAL_NED and HEARTBEAT; each new position appends a sample to
a bounded history (the trails and the plots). On connecting it asks, with MAV_CMD_SET_MESSAGE_INTERVAL, for
the pose, the arm and the contact at `rate_hz` on its link. The page is redrawn at FRAME_HZ from the latest
sample. The status line's `t` is the vehicle's clock (time_boot_ms of the last position, simulated seconds).
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import numpy as np

from ground.link import Vehicle, open_transport
from ground.logs.analyze import mode_name
from ground.view.geometry import Geometry
from ground.view.scene import Scene, make_server, stop_server
from ground.view.track import CONTACT_STATE_NAMES, Sample
from protocol import frames
from protocol.mav import dialect

M = dialect

log = logging.getLogger(__name__)

FRAME_HZ = 20.0
SLOW_HZ = 2.0  # trails and plots
HISTORY = 6000  # samples kept for the trails and plots
PLOT_WINDOW_S = 20.0
STREAMS = (
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    M.MAVLINK_MSG_ID_JOINT_STATE,
    M.MAVLINK_MSG_ID_CONTACT_WRENCH,
    M.MAVLINK_MSG_ID_CONTACT_STATUS,
    M.MAVLINK_MSG_ID_CONTROLLER_STATUS,
)


class LiveState:
    """The vehicle as last heard (pure bookkeeping: `on_message` in, `sample()` and `history()` out)."""

    def __init__(self, history: int = HISTORY) -> None:
        self.pos_w_m = np.zeros(3)
        self.quat_w_b = np.array([1.0, 0.0, 0.0, 0.0])
        self.q_rad = np.zeros(2)
        self.force_tip_w_n = np.zeros(3)
        self.normal_force_n = 0.0
        self.in_contact = False
        self.force_target_n = 0.0
        self.dob_force_w_n = np.zeros(3)
        self.pos_ref_w_m: np.ndarray | None = None
        self._ref_from_controller = False
        self.mode = "?"
        self.armed = False
        self.contact_state = "?"
        self.t_s = 0.0
        self.n_pose = 0
        self._lock = threading.Lock()
        self._hist: collections.deque = collections.deque(maxlen=history)

    def on_message(self, m) -> None:
        t = m.get_type()
        with self._lock:
            if t == "LOCAL_POSITION_NED":
                self.pos_w_m = np.array(frames.ned_to_nwu((m.x, m.y, m.z)))
                self.t_s = m.time_boot_ms * 1e-3
                self.n_pose += 1
                ref = self.pos_ref_w_m if self.pos_ref_w_m is not None else self.pos_w_m
                self._hist.append((self.t_s, *self.pos_w_m, *ref, self.normal_force_n, self.force_target_n))
            elif t == "ATTITUDE_QUATERNION":
                self.quat_w_b = np.array(frames.quat_ned_to_nwu((m.q1, m.q2, m.q3, m.q4)))
            elif t == "JOINT_STATE":
                self.q_rad = np.array(m.position[:2], dtype=np.float64)
            elif t == "CONTACT_WRENCH":
                self.force_tip_w_n = np.array(frames.ned_to_nwu(tuple(m.force_ned)))
                self.normal_force_n = float(m.normal_force)
                self.in_contact = bool(m.in_contact)
            elif t == "CONTACT_STATUS":
                self.force_target_n = float(m.force_target)
                self.contact_state = CONTACT_STATE_NAMES.get(int(m.state), str(m.state))
            elif t == "FORCE_TARGET":
                self.force_target_n = float(m.force)
            elif t == "CONTROLLER_STATUS":
                self.dob_force_w_n = np.array(frames.ned_to_nwu(tuple(m.dob_force)))
                self.pos_ref_w_m = np.array(frames.ned_to_nwu(tuple(m.pos_ref)))
                self._ref_from_controller = True
            elif t == "POSITION_TARGET_LOCAL_NED" and not self._ref_from_controller:
                if (m.type_mask & 0b111) == 0:  # a position setpoint: the reference without CONTROLLER_STATUS
                    self.pos_ref_w_m = np.array(frames.ned_to_nwu((m.x, m.y, m.z)))
            elif t == "HEARTBEAT" and m.type != M.MAV_TYPE_GCS:
                self.mode = mode_name(m.autopilot, m.type, m.base_mode, m.custom_mode)
                self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def sample(self) -> Sample:
        with self._lock:
            return Sample(
                t_s=self.t_s, pos_w_m=self.pos_w_m.copy(), quat_w_b=self.quat_w_b.copy(), q_rad=self.q_rad.copy(),
                force_tip_w_n=self.force_tip_w_n.copy(), normal_force_n=self.normal_force_n,
                in_contact=self.in_contact, force_target_n=self.force_target_n,
                dob_force_w_n=self.dob_force_w_n.copy(),
                pos_ref_w_m=(self.pos_ref_w_m if self.pos_ref_w_m is not None else self.pos_w_m).copy(),
                mode=self.mode, armed=self.armed, contact_state=self.contact_state,
            )

    def history(self) -> np.ndarray:
        """(n, 9): t_s, position (3), reference (3), normal force, force target."""
        with self._lock:
            return np.array(self._hist, dtype=np.float64).reshape(-1, 9)


class LiveView:
    """A viser server showing one vehicle live. `start()` connects and serves; `stop()` ends both."""

    def __init__(self, url: str, host: str = "127.0.0.1", port: int = 8080, sysid: int | None = None,
                 rate_hz: float = 25.0, timeout_s: float = 10.0, signing_key: bytes | None = None,
                 geom: Geometry | None = None) -> None:
        self.url_mav = url
        self.rate_hz = rate_hz
        self.timeout_s = timeout_s
        self.state = LiveState()
        self.vehicle = Vehicle(open_transport(url, timeout_s), target_sysid=sysid, signing_key=signing_key)
        self.server = make_server(host, port, "aerial manipulator live")
        self.scene = Scene(self.server, geom or Geometry(), f"live: {url}")
        self.scene.frame_camera(np.array([0.0, 0.0, 1.5]), 2.0)
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._read, name="live-read", daemon=True),
                         threading.Thread(target=self._draw, name="live-draw", daemon=True)]
        self._framed = False
        self._slow_at = 0.0

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}/"

    def connect(self) -> None:
        """Wait (timeout_s) for the vehicle's heartbeat, then ask for the view's streams (LinkError if silent)."""
        self.vehicle.connect(self.timeout_s, self.url_mav)
        iv = int(1e6 / self.rate_hz)
        for mid in STREAMS:
            self.vehicle.send(self.vehicle.mav.command_long_encode(
                self.vehicle.target_sysid, self.vehicle.target_compid, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                mid, iv, 0, 0, 0, 0, 0))

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                for m in self.vehicle.pump(0.05):
                    self.state.on_message(m)
            except Exception:  # noqa: BLE001 - a bad frame must not end the view
                log.exception("live view: reading failed")
                time.sleep(0.05)

    def _draw(self) -> None:
        period = 1.0 / FRAME_HZ
        seen = -1
        while not self._stop.is_set():
            t0 = time.monotonic()
            if self.state.n_pose != seen:
                seen = self.state.n_pose
                try:
                    self.render()
                except Exception:  # noqa: BLE001
                    log.exception("live view: drawing failed")
            time.sleep(max(0.0, period - (time.monotonic() - t0)))

    def render(self) -> None:
        """The vehicle every frame; the trails and plots (larger messages) at SLOW_HZ, so that a slow browser
        (software WebGL) does not fall behind the vehicle."""
        s = self.state.sample()
        if not self._framed and self.state.n_pose:
            self._framed = True
            self.scene.frame_camera(s.pos_w_m, 1.0)
            self.scene.place_plane(s.pos_w_m, 2.4)
        self.scene.show(s)
        now = time.monotonic()
        if now - self._slow_at < 1.0 / SLOW_HZ:
            return
        self._slow_at = now
        h = self.state.history()
        if len(h) >= 2:
            k = max(1, len(h) // 1000)
            self.scene.set_paths(h[::k, 1:4], h[::k, 4:7])
            w = h[h[:, 0] >= h[-1, 0] - PLOT_WINDOW_S]
            k = max(1, len(w) // 300)
            w = w[::k]
            self.scene.set_plots(w[:, 0], w[:, 7], w[:, 8], w[:, 4:7] - w[:, 1:4])

    def start(self) -> LiveView:
        self.connect()
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t.is_alive():
                t.join(timeout=5)
        stop_server(self.server)
        self.vehicle.close()
