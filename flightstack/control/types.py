"""Typed values exchanged by the control stages: Setpoint (navigator -> controller) and ControllerOutput.

Frames and units (paper-spec section 1): world NWU (x north, y west, z up), body FLU, SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from flightstack.control.records import LIMITS, OUT, SETPOINT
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
    tip_target_a_m: contact tip target P in arm frame A (x_A down, y_A forward), m; yaw_acc_rad_s2: the yaw
    acceleration feed-forward (rad/s^2, about +z_W); contact_normal_w: unit outward normal of the contact plane
    (world NWU), the admittance pushes along its opposite; (0, 0, 0) pushes along x_A as the spec does.
    Non-finite values are not allowed (the scheduler rejects the whole setpoint).
    A value object: build a new one for every change. The scheduler snapshots it (to_vector) when it accepts
    it, so changing an accepted object in place has no effect on the laws. (Not frozen: a frozen dataclass
    costs about 5 us to build, a plain slotted one 0.6 us, and trajectories build one per 1 kHz tick.)"""

    pos_w_m: Vec3 = (0.0, 0.0, 0.0)
    vel_w_m_s: Vec3 = (0.0, 0.0, 0.0)
    acc_w_m_s2: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0
    force_target_n: float = 0.0
    arm_mode: ArmMode = ArmMode.HOLD
    q_target_rad: Vec2 = (0.0, 0.0)
    qd_target_rad_s: Vec2 = (0.0, 0.0)
    qdd_target_rad_s2: Vec2 = (0.0, 0.0)
    tip_target_a_m: Vec2 = (0.25, 0.0)
    contact_normal_w: Vec3 = (0.0, 0.0, 0.0)

    @staticmethod
    def from_vector(v: np.ndarray) -> Setpoint:
        """Inverse of to_vector (arm_mode becomes an ArmMode)."""
        t = v.tolist()
        kw = {f.name: t[o] if f.size == 1 else tuple(t[o : o + f.size])
              for f, o in zip(SETPOINT.fields, SETPOINT.at, strict=True)}  # fmt: skip
        kw["arm_mode"] = ArmMode(int(kw["arm_mode"]))
        return Setpoint(**kw)

    def to_vector(self) -> np.ndarray:
        """The record SETPOINT's vector of this setpoint."""
        vals: list[float] = []
        for name, size in _SP_FIELDS:
            v = getattr(self, name)
            if size == 1:
                vals.append(float(v))
            else:
                if len(v) != size:
                    raise ValueError(f"setpoint field {name}: {len(v)} values, expected {size}")
                vals.extend(v)
        return np.array(vals, dtype=np.float64)


_SP_FIELDS = tuple((f.name, f.size) for f in SETPOINT.fields)
S = SETPOINT.at
A = LIMITS.at
_NS = SETPOINT.size


# (first index, count, limit index or -1, field name) of each checked group of the setpoint vector
_GROUPS = (
    (S.pos_w_m, 3, A.pos_max_m, "pos_w_m"),
    (S.vel_w_m_s, 3, A.vel_max_m_s, "vel_w_m_s"),
    (S.acc_w_m_s2, 3, A.acc_max_m_s2, "acc_w_m_s2"),
    (S.yaw_rad, 1, -1, "yaw_rad"),
    (S.yaw_rate_rad_s, 1, A.yaw_rate_max_rad_s, "yaw_rate_rad_s"),
    (S.q_target_rad, 2, A.q_max_rad, "q_target_rad"),
    (S.qd_target_rad_s, 2, A.qd_max_rad_s, "qd_target_rad_s"),
    (S.qdd_target_rad_s2, 2, A.qdd_max_rad_s2, "qdd_target_rad_s2"),
    (S.tip_target_a_m, 2, A.tip_max_m, "tip_target_a_m"),
    (S.yaw_acc_rad_s2, 1, -1, "yaw_acc_rad_s2"),
    (S.contact_normal_w, 3, -1, "contact_normal_w"),
)
_N_ARM_MODES = len(ArmMode)


@njit
def check_setpoint_vector(sp: np.ndarray, lim: np.ndarray) -> int:
    """0 if the setpoint vector (record SETPOINT) may reach the control laws, else 1 + the index of the first
    offending element. Rules: every value finite; |component| <= its limit; 0 <= force <= limit;
    arm mode an integer ArmMode value; the contact normal (0, 0, 0) or of unit length within 1e-3."""
    for i in range(_NS):
        if not math.isfinite(sp[i]):
            return 1 + i
    for i in range(3):
        if abs(sp[S.pos_w_m + i]) > lim[A.pos_max_m]:
            return 1 + S.pos_w_m + i
        if abs(sp[S.vel_w_m_s + i]) > lim[A.vel_max_m_s]:
            return 1 + S.vel_w_m_s + i
        if abs(sp[S.acc_w_m_s2 + i]) > lim[A.acc_max_m_s2]:
            return 1 + S.acc_w_m_s2 + i
    if abs(sp[S.yaw_rate_rad_s]) > lim[A.yaw_rate_max_rad_s]:
        return 1 + S.yaw_rate_rad_s
    if not (0.0 <= sp[S.force_target_n] <= lim[A.force_max_n]):
        return 1 + S.force_target_n
    a = sp[S.arm_mode]
    if a != math.floor(a) or a < 0.0 or a > _N_ARM_MODES - 1:
        return 1 + S.arm_mode
    for j in range(2):
        if abs(sp[S.q_target_rad + j]) > lim[A.q_max_rad + j]:
            return 1 + S.q_target_rad + j
        if abs(sp[S.qd_target_rad_s + j]) > lim[A.qd_max_rad_s]:
            return 1 + S.qd_target_rad_s + j
        if abs(sp[S.qdd_target_rad_s2 + j]) > lim[A.qdd_max_rad_s2]:
            return 1 + S.qdd_target_rad_s2 + j
        if abs(sp[S.tip_target_a_m + j]) > lim[A.tip_max_m]:
            return 1 + S.tip_target_a_m + j
    n2 = 0.0
    for j in range(3):
        n2 += sp[S.contact_normal_w + j] * sp[S.contact_normal_w + j]
    if n2 != 0.0 and abs(n2 - 1.0) > 2e-3:
        return 1 + S.contact_normal_w
    return 0


def _reason(code: int, sp: np.ndarray, lim: np.ndarray) -> str:
    i = code - 1
    v = float(sp[i])
    if i == S.force_target_n:
        name, bound = "force_target_n", f"[0, {lim[A.force_max_n]:g}] N"
    elif i == S.arm_mode:
        name, bound = "arm_mode", f"one of {[m.value for m in ArmMode]}"
    elif i == S.contact_normal_w and math.isfinite(v):
        n = [float(x) for x in sp[S.contact_normal_w : S.contact_normal_w + 3]]
        return f"setpoint field contact_normal_w = {n} is neither (0, 0, 0) nor a unit vector"
    else:
        name, bound = "?", ""
        for first, n, li, fname in _GROUPS:
            if first <= i < first + n:
                name = fname if n == 1 else f"{fname}[{i - first}]"
                lj = li + (i - first if li == A.q_max_rad else 0)
                bound = f"|x| <= {lim[lj]:g}" if li >= 0 else "finite"
    if not math.isfinite(v):
        return f"non-finite setpoint field {name} = {v}"
    return f"setpoint field {name} = {v:g} outside {bound}"


def validate_setpoint_vector(sp_vec: np.ndarray, lim_vec: np.ndarray) -> str | None:
    """None if the flattened setpoint is acceptable, else the reason."""
    code = check_setpoint_vector(sp_vec, lim_vec)
    return None if code == 0 else _reason(code, sp_vec, lim_vec)


class ControllerOutput:
    """Result of one tick: the record OUT's vector (see flightstack.control.records for each field's unit and
    frame) with the tick's time. Each field of OUT reads as an attribute (vectors as tuples, scalars as
    floats, saturation_bits as an int); dob_force_w_n / dob_torque_b_nm are the two halves of dob_hat and
    rotor_saturation_bits the rotor bits of saturation_bits (CONTROLLER_STATUS.saturated)."""

    __slots__ = ("t_us", "vec", "dob_enabled_mask", "setpoint_rejected")

    def __init__(self, t_us: int, vec: np.ndarray, dob_enabled_mask: int = 0, setpoint_rejected: bool = False):
        self.t_us = t_us
        self.vec = vec
        self.dob_enabled_mask = dob_enabled_mask
        self.setpoint_rejected = setpoint_rejected

    @property
    def saturation_bits(self) -> int:
        return int(self.vec[OUT.at.saturation_bits])

    @property
    def rotor_saturation_bits(self) -> int:
        """Bit i set while rotor i+1 is clipped (CONTROLLER_STATUS.saturated)."""
        return self.saturation_bits & 0xF

    @property
    def dob_force_w_n(self) -> Vec3:
        return tuple(self.vec[OUT.at.dob_hat : OUT.at.dob_hat + 3].tolist())  # type: ignore[return-value]

    @property
    def dob_torque_b_nm(self) -> Vec3:
        return tuple(self.vec[OUT.at.dob_hat + 3 : OUT.end.dob_hat].tolist())  # type: ignore[return-value]

    def __repr__(self) -> str:
        return (
            f"ControllerOutput(t_us={self.t_us}, rotors={self.rotor_omega_cmd_rad_s}, "
            f"joints={self.joint_qdd_cmd_rad_s2}, sat=0x{self.saturation_bits:x})"
        )


def _field_property(name: str, sl: slice, size: int) -> property:
    if size == 1:
        return property(lambda self: float(self.vec[sl.start]), doc=f"OUT.{name}")
    return property(lambda self: tuple(self.vec[sl].tolist()), doc=f"OUT.{name}")


for _f in OUT.fields:
    if not hasattr(ControllerOutput, _f.name):
        setattr(ControllerOutput, _f.name, _field_property(_f.name, OUT.slices[_f.name], _f.size))


refresh_stale_caches(globals(), "types")
