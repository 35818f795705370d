"""Typed values exchanged by the control stages: Setpoint (navigator -> controller) and ControllerOutput.

Frames and units (paper-spec section 1): world NWU (x north, y west, z up), body FLU, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from flightstack.control import layout as L  # noqa: N812
from protocol.jitcache import njit, refresh_stale_caches

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class ArmMode(IntEnum):
    """What the arm does this tick."""

    STOW = 0  # joints to the stow pose (ARM_STOW_Q1/Q2)
    HOLD = 1  # joints to q_target_rad, zero target rates
    JOINT_TRAJ = 2  # joints track q_target_rad, qd_target_rad_s (and qdd_target_rad_s2 if ARM_FF_EN)
    CONTACT = 3  # admittance on force_target_n + IK of tip_target_a_m (frame A) + joint PID


@dataclass(slots=True)
class Setpoint:
    """Reference of one tick. pos/vel/acc: world NWU (m, m/s, m/s^2); yaw about +z_W (rad, rad/s);
    force_target_n: normal force to press on the surface (N, >= 0); joint targets in rad, rad/s, rad/s^2;
    tip_target_a_m: contact tip target P in arm frame A (x_A down, y_A forward), m.
    Non-finite values are not allowed (the scheduler rejects the whole setpoint).
    A value object: build a new one for every change. The scheduler snapshots it (to_vector) when it accepts
    it, so changing an accepted object in place has no effect on the laws. (Not frozen: a frozen dataclass
    costs about 5 us to build, a plain slotted one 0.6 us, and trajectories build one per 1 kHz tick.)"""

    pos_w_m: Vec3 = (0.0, 0.0, 0.0)
    vel_w_m_s: Vec3 = (0.0, 0.0, 0.0)
    acc_w_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    force_target_n: float = 0.0
    arm_mode: ArmMode = ArmMode.HOLD
    q_target_rad: Vec2 = (0.0, 0.0)
    qd_target_rad_s: Vec2 = (0.0, 0.0)
    qdd_target_rad_s2: Vec2 = (0.0, 0.0)
    tip_target_a_m: Vec2 = (0.25, 0.0)

    @staticmethod
    def from_vector(v: np.ndarray) -> Setpoint:
        """Inverse of to_vector (arm_mode becomes an ArmMode)."""
        t = v.tolist()
        return Setpoint(
            (t[0], t[1], t[2]), (t[3], t[4], t[5]), (t[6], t[7], t[8]), t[9], t[10], t[11], ArmMode(int(t[12])),
            (t[13], t[14]), (t[15], t[16]), (t[17], t[18]), (t[19], t[20]),
        )  # fmt: skip

    def to_vector(self) -> np.ndarray:
        """The flat float64 vector of flightstack.control.layout (S_*)."""
        p, v, a = self.pos_w_m, self.vel_w_m_s, self.acc_w_m_s2
        qt, qdt, qddt, tip = (
            self.q_target_rad,
            self.qd_target_rad_s,
            self.qdd_target_rad_s2,
            self.tip_target_a_m,
        )
        return np.array(
            (
                p[0],
                p[1],
                p[2],
                v[0],
                v[1],
                v[2],
                a[0],
                a[1],
                a[2],
                self.yaw_rad,
                self.yaw_rate_rad_s,
                self.force_target_n,
                float(self.arm_mode),
                qt[0],
                qt[1],
                qdt[0],
                qdt[1],
                qddt[0],
                qddt[1],
                tip[0],
                tip[1],
            ),
            dtype=np.float64,
        )


@dataclass(frozen=True, slots=True)
class SetpointLimits:
    """What the controller's callers accept (parameters POS_SP_*, ATT_YR_MAX, ADM_F_MAX, ARM_Q*_MAX)."""

    pos_max_m: float = 1e4
    vel_max_m_s: float = 20.0
    acc_max_m_s2: float = 20.0
    yaw_rate_max_rad_s: float = 3.5
    force_max_n: float = 20.0
    q_max_rad: tuple[float, float] = (1.9, 2.7)  # per joint
    qd_max_rad_s: float = 10.0
    qdd_max_rad_s2: float = 300.0
    tip_max_m: float = 1.0

    def to_vector(self) -> np.ndarray:
        v = np.empty(L.NLIM)
        v[L.LIM_POS] = self.pos_max_m
        v[L.LIM_VEL] = self.vel_max_m_s
        v[L.LIM_ACC] = self.acc_max_m_s2
        v[L.LIM_YAWR] = self.yaw_rate_max_rad_s
        v[L.LIM_F] = self.force_max_n
        v[L.LIM_Q] = self.q_max_rad[0]
        v[L.LIM_Q + 1] = self.q_max_rad[1]
        v[L.LIM_QD] = self.qd_max_rad_s
        v[L.LIM_QDD] = self.qdd_max_rad_s2
        v[L.LIM_TIP] = self.tip_max_m
        return v


# (first index, count, limit index or -1, field name) of each checked group of the setpoint vector
_GROUPS = (
    (L.S_POS, 3, L.LIM_POS, "pos_w_m"),
    (L.S_VEL, 3, L.LIM_VEL, "vel_w_m_s"),
    (L.S_ACC, 3, L.LIM_ACC, "acc_w_m_s2"),
    (L.S_YAW, 1, -1, "yaw_rad"),
    (L.S_YAWR, 1, L.LIM_YAWR, "yaw_rate_rad_s"),
    (L.S_QT, 2, L.LIM_Q, "q_target_rad"),
    (L.S_QDT, 2, L.LIM_QD, "qd_target_rad_s"),
    (L.S_QDDT, 2, L.LIM_QDD, "qdd_target_rad_s2"),
    (L.S_TIP, 2, L.LIM_TIP, "tip_target_a_m"),
)
_N_ARM_MODES = len(ArmMode)


@njit
def check_setpoint_vector(sp: np.ndarray, lim: np.ndarray) -> int:
    """0 if the setpoint vector (layout S_*) may reach the control laws, else 1 + the index of the first
    offending element. Rules: every value finite; |component| <= its limit; 0 <= force <= limit;
    arm mode an integer ArmMode value."""
    for i in range(L.NS):
        if not math.isfinite(sp[i]):
            return 1 + i
    for i in range(3):
        if abs(sp[L.S_POS + i]) > lim[L.LIM_POS]:
            return 1 + L.S_POS + i
        if abs(sp[L.S_VEL + i]) > lim[L.LIM_VEL]:
            return 1 + L.S_VEL + i
        if abs(sp[L.S_ACC + i]) > lim[L.LIM_ACC]:
            return 1 + L.S_ACC + i
    if abs(sp[L.S_YAWR]) > lim[L.LIM_YAWR]:
        return 1 + L.S_YAWR
    if not (0.0 <= sp[L.S_FD] <= lim[L.LIM_F]):
        return 1 + L.S_FD
    a = sp[L.S_ARM]
    if a != math.floor(a) or a < 0.0 or a > _N_ARM_MODES - 1:
        return 1 + L.S_ARM
    for j in range(2):
        if abs(sp[L.S_QT + j]) > lim[L.LIM_Q + j]:
            return 1 + L.S_QT + j
        if abs(sp[L.S_QDT + j]) > lim[L.LIM_QD]:
            return 1 + L.S_QDT + j
        if abs(sp[L.S_QDDT + j]) > lim[L.LIM_QDD]:
            return 1 + L.S_QDDT + j
        if abs(sp[L.S_TIP + j]) > lim[L.LIM_TIP]:
            return 1 + L.S_TIP + j
    return 0


def _reason(code: int, sp: np.ndarray, lim: np.ndarray) -> str:
    i = code - 1
    v = float(sp[i])
    if i == L.S_FD:
        name, bound = "force_target_n", f"[0, {lim[L.LIM_F]:g}] N"
    elif i == L.S_ARM:
        name, bound = "arm_mode", f"one of {[m.value for m in ArmMode]}"
    else:
        name, bound = "?", ""
        for first, n, li, fname in _GROUPS:
            if first <= i < first + n:
                name = fname if n == 1 else f"{fname}[{i - first}]"
                lj = li + (i - first if li == L.LIM_Q else 0)
                bound = f"|x| <= {lim[lj]:g}" if li >= 0 else "finite"
    if not math.isfinite(v):
        return f"non-finite setpoint field {name} = {v}"
    return f"setpoint field {name} = {v:g} outside {bound}"


def validate_setpoint_vector(sp_vec: np.ndarray, lim_vec: np.ndarray) -> str | None:
    """None if the flattened setpoint is acceptable, else the reason."""
    code = check_setpoint_vector(sp_vec, lim_vec)
    return None if code == 0 else _reason(code, sp_vec, lim_vec)


def validate_setpoint(sp: Setpoint, lim: SetpointLimits) -> str | None:
    """None if the setpoint may reach the control laws, else the reason it may not."""
    try:
        vec = sp.to_vector()
    except (TypeError, ValueError, IndexError) as exc:
        return f"malformed setpoint: {exc}"
    return validate_setpoint_vector(vec, lim.to_vector())


def _t(v: np.ndarray, i: int, n: int) -> tuple[float, ...]:
    return tuple(v[i : i + n].tolist())


class ControllerOutput:
    """Result of one tick. Commands: rotor_omega_cmd_rad_s (4, rotor order of the spec, section 3) and
    joint_qdd_cmd_rad_s2 (2). Status (CONTROLLER_STATUS / CONTACT_STATUS): sliding surfaces, errors,
    observer estimates (world NWU force, N; roll/pitch/yaw torque, N m), applied and commanded wrench
    (u1 N; u2..u4 N m FLU), thrust vector U (N, NWU), attitude reference and rate (rad, rad/s), saturation
    bits (layout.SAT_*), admittance offset (m along x_A) and rate, joint targets and the IK tip target.

    Backed by one float64 vector (layout O_*) so that a tick allocates one array; fields are read-only
    views computed on access."""

    __slots__ = ("t_us", "vec", "dob_enabled_mask", "setpoint_rejected")

    def __init__(self, t_us: int, vec: np.ndarray, dob_enabled_mask: int = 0, setpoint_rejected: bool = False):
        self.t_us = t_us
        self.vec = vec
        self.dob_enabled_mask = dob_enabled_mask
        self.setpoint_rejected = setpoint_rejected

    @property
    def rotor_omega_cmd_rad_s(self) -> tuple[float, float, float, float]:
        return _t(self.vec, L.O_W, 4)  # type: ignore[return-value]

    @property
    def joint_qdd_cmd_rad_s2(self) -> Vec2:
        return _t(self.vec, L.O_QDD, 2)  # type: ignore[return-value]

    @property
    def sliding_surfaces(self) -> tuple[float, ...]:
        return _t(self.vec, L.O_S, 6)

    @property
    def errors(self) -> tuple[float, ...]:
        return _t(self.vec, L.O_E, 6)

    @property
    def dob_force_w_n(self) -> Vec3:
        return _t(self.vec, L.O_DHAT, 3)  # type: ignore[return-value]

    @property
    def dob_torque_b_nm(self) -> Vec3:
        return _t(self.vec, L.O_DHAT + 3, 3)  # type: ignore[return-value]

    @property
    def wrench_applied(self) -> tuple[float, float, float, float]:
        return _t(self.vec, L.O_WRENCH, 4)  # type: ignore[return-value]

    @property
    def wrench_cmd(self) -> tuple[float, float, float, float]:
        return _t(self.vec, L.O_WRENCH_CMD, 4)  # type: ignore[return-value]

    @property
    def thrust_vector_w_n(self) -> Vec3:
        return _t(self.vec, L.O_U, 3)  # type: ignore[return-value]

    @property
    def attitude_ref_rad(self) -> Vec3:
        return _t(self.vec, L.O_ATT, 3)  # type: ignore[return-value]

    @property
    def attitude_ref_rate_rad_s(self) -> Vec3:
        return _t(self.vec, L.O_ATTD, 3)  # type: ignore[return-value]

    @property
    def saturation_bits(self) -> int:
        return int(self.vec[L.O_SAT])

    @property
    def rotor_saturation_bits(self) -> int:
        """Bit i set while rotor i+1 is clipped (CONTROLLER_STATUS.saturated)."""
        return int(self.vec[L.O_SAT]) & 0xF

    @property
    def admittance_offset_m(self) -> float:
        return float(self.vec[L.O_ADM])

    @property
    def admittance_rate_m_s(self) -> float:
        return float(self.vec[L.O_ADM + 1])

    @property
    def joint_target_rad(self) -> Vec2:
        return _t(self.vec, L.O_QREF, 2)  # type: ignore[return-value]

    @property
    def joint_target_rate_rad_s(self) -> Vec2:
        return _t(self.vec, L.O_QDREF, 2)  # type: ignore[return-value]

    @property
    def tip_target_a_m(self) -> Vec2:
        return _t(self.vec, L.O_TIP, 2)  # type: ignore[return-value]

    def __repr__(self) -> str:
        return (
            f"ControllerOutput(t_us={self.t_us}, rotors={self.rotor_omega_cmd_rad_s}, "
            f"joints={self.joint_qdd_cmd_rad_s2}, sat=0x{self.saturation_bits:x})"
        )


refresh_stale_caches(globals(), "types")
