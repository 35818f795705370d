"""Shared helpers of the sitl tests: bare configurations, energy / momentum of body + arm, and a scripted flight
stack's view of the sim link."""

from __future__ import annotations

import math
import socket

import numpy as np

from protocol import codec, frames
from sitl.arm import kinematics
from sitl.params import SimConfig, load_sim_config
from sitl.state import SL_OMEGA, SL_POS, SL_Q, SL_QD, SL_QUAT, SL_VEL

E_B = np.array([0.0, -1.0, 0.0])  # joint axes in B


def bare_config(*extra: str, gravity: float | None = None, drag: bool = True) -> SimConfig:
    """Defaults with ground and contact off (free flight), optionally no gravity / no drag."""
    ov = ["ground.enabled=false", "contact.enabled=false", *extra]
    if gravity is not None:
        ov.append(f"world.gravity_m_s2={gravity}")
    if not drag:
        ov += ["body.drag_trans_n_s_m=[0.0, 0.0, 0.0]", "body.drag_rot_nm_s_rad=[0.0, 0.0, 0.0]"]
    return load_sim_config(None, ov)


def arm_tuple(cfg: SimConfig) -> tuple[float, ...]:
    a = cfg.arm
    return (*a.link_length_m, *a.link_mass_kg, *a.mount_b_m)


def _rod_inertia_b(m: float, L: float, u: np.ndarray) -> np.ndarray:
    return m * L * L / 12.0 * (np.eye(3) - np.outer(u, u))


def bodies(cfg: SimConfig, x: np.ndarray):
    """Per rigid body (body, link 1, link 2): mass, CoM position W, CoM velocity W, angular velocity W,
    inertia about CoM in W axes."""
    R = np.array(frames.quat_to_rot(tuple(x[SL_QUAT])))
    p, v, om = x[SL_POS], x[SL_VEL], x[SL_OMEGA]
    q, qd = x[SL_Q], x[SL_QD]
    kin = kinematics(q[0], q[1], qd[0], qd[1], 0.0, 0.0, arm_tuple(cfg))
    r_c = [np.array(kin[0]), np.array(kin[1])]
    rd_c = [np.array(kin[3]), np.array(kin[4])]
    u = [np.array(kin[8]), np.array(kin[9])]
    sd = [qd[0], qd[0] + qd[1]]
    Ib = np.diag(cfg.body.inertia_diag_kg_m2)
    out = [(cfg.body.mass_kg, p.copy(), v.copy(), R @ om, R @ Ib @ R.T)]
    for i in range(2):
        m, L = cfg.arm.link_mass_kg[i], cfg.arm.link_length_m[i]
        pc = p + R @ r_c[i]
        vc = v + R @ (np.cross(om, r_c[i]) + rd_c[i])
        wi = R @ (om + sd[i] * E_B)
        out.append((m, pc, vc, wi, R @ _rod_inertia_b(m, L, u[i]) @ R.T))
    return out


def energy_j(cfg: SimConfig, x: np.ndarray) -> float:
    """Kinetic + potential energy of body + arm, J."""
    g = cfg.world.gravity_m_s2
    e = 0.0
    for m, pc, vc, w, I in bodies(cfg, x):
        e += 0.5 * m * vc @ vc + 0.5 * w @ I @ w + m * g * pc[2]
    return float(e)


def momentum(cfg: SimConfig, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear momentum (kg m/s) and angular momentum about the W origin (kg m^2/s), W axes."""
    P = np.zeros(3)
    L = np.zeros(3)
    for m, pc, vc, w, I in bodies(cfg, x):
        P += m * vc
        L += m * np.cross(pc, vc) + I @ w
    return P, L


def hover_omega(cfg: SimConfig) -> float:
    return math.sqrt(
        (cfg.body.mass_kg + sum(cfg.arm.link_mass_kg)) * cfg.world.gravity_m_s2 / (4.0 * cfg.rotors.thrust_coeff_n_s2)
    )


def new_sensor_times(port: int, stop):
    """A scripted flight stack on the simulator's sim link at 127.0.0.1:port: yields (socket, time_usec) once
    for each new HIL_SENSOR time (a start-up re-send of a time already seen is skipped), until `stop` (a
    threading.Event) is set or the simulator closes the link; the socket is closed at the end."""
    s = socket.create_connection(("127.0.0.1", port))
    s.settimeout(0.2)
    parser = codec.FrameParser()
    seen: set = set()
    try:
        while not stop.is_set():
            try:
                data = s.recv(65536)
            except TimeoutError:
                continue
            if not data:
                return
            for fr in parser.feed(data):
                if fr[0] != codec.MSG_HIL_SENSOR:
                    continue
                t = codec.decode(fr[0], fr[4])[0]
                if t in seen:
                    continue
                seen.add(t)
                yield s, t
    finally:
        s.close()
