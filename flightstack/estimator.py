"""State estimate of the controller: the sim link's full-state odometry converted to the spec's frames.

The simulator sends exact state (ODOMETRY, JOINT_STATE, CONTACT_WRENCH) in NED / FRD; this module maps it
to world NWU / body FLU through protocol.frames (the only converter) and adds what the laws need:
ZYX Euler angles and the Euler rates Phi_dot = W(phi, theta) omega_B (paper-spec section 1).
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.control.records import MEAS
from protocol import fastcodec, frames
from protocol.jitcache import njit, refresh_stale_caches
from protocol.simlink import SENSOR_FRAME, SimSensorFrame

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


def euler_rates(euler_rad: Vec3, omega_b_rad_s: Vec3) -> Vec3:
    """W(phi, theta) omega_B: body rates (FLU) to ZYX Euler-angle rates (rad/s)."""
    return _euler_rates(euler_rad[0], euler_rad[1], omega_b_rad_s[0], omega_b_rad_s[1], omega_b_rad_s[2])


class Measurement:
    """What the control laws see at one tick, world NWU / body FLU, SI units.

    Fields: t_us (sensor time), pos_w_m, vel_w_m_s, euler_rad (phi, theta, psi), euler_rate_rad_s (W omega),
    omega_b_rad_s, q_rad, qd_rad_s, force_n (measured normal contact force, N).
    `vec` holds the same numbers as one float64 vector (record MEAS) for the compiled tick.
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
        vec = MEAS.pack(pos_w_m=pos_w_m, vel_w_m_s=vel_w_m_s, euler_rad=euler_rad, omega_b_rad_s=omega_b_rad_s,
                        euler_rate_rad_s=euler_rates(euler_rad, omega_b_rad_s), q_rad=q_rad, qd_rad_s=qd_rad_s,
                        force_n=force_n)  # fmt: skip
        return Measurement(t_us, vec)

    def is_finite(self) -> bool:
        return self.finite


def _field_property(name: str, sl: slice, size: int) -> property:
    if size == 1:
        return property(lambda self: float(self.vec[sl.start]), doc=f"MEAS.{name}")
    return property(lambda self: tuple(self.vec[sl].tolist()), doc=f"MEAS.{name}")


for _f in MEAS.fields:  # each field of the record reads as an attribute (vectors as tuples)
    setattr(Measurement, _f.name, _field_property(_f.name, MEAS.slices[_f.name], _f.size))

M = MEAS.at
F, FE = SENSOR_FRAME.at, SENSOR_FRAME.end
_NM = MEAS.size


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
    """Measurement vector (record MEAS) from the wire-frame odometry, joint state and normal force, and
    whether every value is finite."""
    v = np.empty(_NM)
    pos = _flip_vec3(pos_ned)
    vel = _flip_vec3(vel_ned)
    om = _flip_vec3(omega_frd)
    eul = _quat_to_euler(_flip_quat(quat_ned_frd))
    eud = _euler_rates(eul[0], eul[1], om[0], om[1], om[2])
    for i in range(3):
        v[M.pos_w_m + i] = pos[i]
        v[M.vel_w_m_s + i] = vel[i]
        v[M.euler_rad + i] = eul[i]
        v[M.euler_rate_rad_s + i] = eud[i]
        v[M.omega_b_rad_s + i] = om[i]
    for j in range(2):
        v[M.q_rad + j] = q[j]
        v[M.qd_rad_s + j] = qd[j]
    v[M.force_n] = fn
    ok = True
    for i in range(_NM):
        if not math.isfinite(v[i]):
            ok = False
    return v, ok


@njit
def measure(fvec) -> tuple[np.ndarray, bool]:
    """The step's measurement (record MEAS) from a sensor vector (record protocol.simlink.SENSOR_FRAME, wire
    frames), and whether every value is finite: the one function the flight step (flightstack.step) takes
    its measurement from. Today the simulator's full-state odometry converted; a state estimator fed by
    the sensors replaces this body."""
    return measure_kernel(
        fvec[F.pos_ned_m : FE.pos_ned_m], fvec[F.quat_ned_frd : FE.quat_ned_frd], fvec[F.vel_ned_m_s : FE.vel_ned_m_s],
        fvec[F.omega_frd_rad_s : FE.omega_frd_rad_s], fvec[F.q_rad : FE.q_rad], fvec[F.qd_rad_s : FE.qd_rad_s],
        fvec[F.normal_force_n],
    )  # fmt: skip


def measurement_from_frame(frame: SimSensorFrame) -> Measurement:
    """Measurement from one sim-link sensor frame (odometry, joint state, contact wrench).

    A malformed frame (wrong lengths or types: fastcodec.MALFORMED_FRAME) gives an all-NaN measurement,
    which the scheduler refuses."""
    try:
        vec, ok = measure(fastcodec.sensor_vector(frame))
    except fastcodec.MALFORMED_FRAME:
        vec, ok = np.full(MEAS.size, np.nan), False
    return Measurement(frame.time_usec, vec, ok)


refresh_stale_caches(globals(), "estimator", extra=(_flip_vec3, _flip_quat, _quat_to_euler))
