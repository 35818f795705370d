"""State estimate of the controller: the sim link's full-state odometry converted to the spec's frames.

The simulator sends exact state (ODOMETRY, JOINT_STATE, CONTACT_WRENCH) in NED / FRD; this module maps it
to world NWU / body FLU through protocol.frames (the only converter) and adds what the laws need:
ZYX Euler angles and the Euler rates Phi_dot = W(phi, theta) omega_B (paper-spec section 1).
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.control import layout as L  # noqa: N812
from protocol import frames
from protocol.jitcache import njit, refresh_stale_caches
from protocol.simlink import SimSensorFrame

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


def euler_rates(euler_rad: Vec3, omega_b_rad_s: Vec3) -> Vec3:
    """W(phi, theta) omega_B: body rates (FLU) to ZYX Euler-angle rates (rad/s)."""
    return _euler_rates(euler_rad[0], euler_rad[1], omega_b_rad_s[0], omega_b_rad_s[1], omega_b_rad_s[2])


class Measurement:
    """What the control laws see at one tick, world NWU / body FLU, SI units.

    Fields: t_us (sensor time), pos_w_m, vel_w_m_s, euler_rad (phi, theta, psi), euler_rate_rad_s (W omega),
    omega_b_rad_s, q_rad, qd_rad_s, force_n (measured normal contact force, N).
    `vec` holds the same numbers as one float64 vector (layout M_*) for the compiled tick.
    """

    __slots__ = ("t_us", "vec", "finite")

    def __init__(self, t_us: int, vec: np.ndarray, finite: bool | None = None) -> None:
        self.t_us = t_us
        self.vec = vec
        self.finite = bool(np.all(np.isfinite(vec))) if finite is None else finite

    @staticmethod
    def from_fields(
        t_us: int,
        pos_w_m: Vec3,
        vel_w_m_s: Vec3,
        euler_rad: Vec3,
        omega_b_rad_s: Vec3,
        q_rad: Vec2 = (0.0, 0.0),
        qd_rad_s: Vec2 = (0.0, 0.0),
        force_n: float = 0.0,
    ) -> Measurement:
        eul_d = euler_rates(euler_rad, omega_b_rad_s)
        vec = np.array(
            (*pos_w_m, *vel_w_m_s, *euler_rad, *eul_d, *omega_b_rad_s, *q_rad, *qd_rad_s, force_n),
            dtype=np.float64,
        )
        return Measurement(t_us, vec)

    def _t(self, i: int, n: int) -> tuple[float, ...]:
        return tuple(self.vec[i : i + n].tolist())

    @property
    def pos_w_m(self) -> Vec3:
        return self._t(L.M_POS, 3)  # type: ignore[return-value]

    @property
    def vel_w_m_s(self) -> Vec3:
        return self._t(L.M_VEL, 3)  # type: ignore[return-value]

    @property
    def euler_rad(self) -> Vec3:
        return self._t(L.M_EUL, 3)  # type: ignore[return-value]

    @property
    def euler_rate_rad_s(self) -> Vec3:
        return self._t(L.M_EULD, 3)  # type: ignore[return-value]

    @property
    def omega_b_rad_s(self) -> Vec3:
        return self._t(L.M_OMG, 3)  # type: ignore[return-value]

    @property
    def q_rad(self) -> Vec2:
        return self._t(L.M_Q, 2)  # type: ignore[return-value]

    @property
    def qd_rad_s(self) -> Vec2:
        return self._t(L.M_QD, 2)  # type: ignore[return-value]

    @property
    def force_n(self) -> float:
        return float(self.vec[L.M_FN])

    def is_finite(self) -> bool:
        return self.finite


# protocol.frames' own functions, compiled (the same code; the conversion stays in one module)
_flip_vec3 = njit(frames.flip_vec3)
_flip_quat = njit(frames.flip_quat)
_quat_to_euler = njit(frames.quat_to_euler)


@njit
def _euler_rates(phi: float, th: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    sp = math.sin(phi)
    cp = math.cos(phi)
    cth = math.cos(th)
    tth = math.sin(th) / cth
    return p + sp * tth * q + cp * tth * r, cp * q - sp * r, (sp * q + cp * r) / cth


@njit
def measure_kernel(pos_ned, quat_ned_frd, vel_ned, omega_frd, q, qd, fn: float) -> tuple[np.ndarray, bool]:
    """Measurement vector (layout M_*) from the wire-frame odometry, joint state and normal force, and
    whether every value is finite."""
    v = np.empty(L.NM)
    pos = _flip_vec3(pos_ned)
    vel = _flip_vec3(vel_ned)
    om = _flip_vec3(omega_frd)
    eul = _quat_to_euler(_flip_quat(quat_ned_frd))
    eud = _euler_rates(eul[0], eul[1], om[0], om[1], om[2])
    for i in range(3):
        v[L.M_POS + i] = pos[i]
        v[L.M_VEL + i] = vel[i]
        v[L.M_EUL + i] = eul[i]
        v[L.M_EULD + i] = eud[i]
        v[L.M_OMG + i] = om[i]
    for j in range(2):
        v[L.M_Q + j] = q[j]
        v[L.M_QD + j] = qd[j]
    v[L.M_FN] = fn
    ok = True
    for i in range(L.NM):
        if not math.isfinite(v[i]):
            ok = False
    return v, ok


def measurement_from_frame(frame: SimSensorFrame) -> Measurement:
    """Measurement from one sim-link sensor frame (odometry, joint state, contact wrench).

    A malformed frame (wrong lengths or types) gives an all-NaN measurement, which the scheduler refuses."""
    f = frame
    try:
        vec, ok = measure_kernel(
            f.pos_ned_m, f.quat_ned_frd, f.vel_ned_m_s, f.omega_frd_rad_s, f.q_rad, f.qd_rad_s, float(f.normal_force_n)
        )
    except Exception:  # noqa: BLE001
        vec, ok = np.full(L.NM, np.nan), False
    return Measurement(f.time_usec, vec, ok)


refresh_stale_caches(globals(), "estimator", extra=(_flip_vec3, _flip_quat, _quat_to_euler))
