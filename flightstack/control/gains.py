"""Typed gain objects of the whole controller, built from the parameter store (never read by the laws).

`ControllerGains.from_params(store)` reads every control parameter once; `to_vector()` flattens it for the
compiled tick (layout G_*). A parameter change makes the controller rebuild both at its next tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.control import layout as L  # noqa: N812
from flightstack.control.admittance import AdmittanceGains
from flightstack.control.allocator import RotorGeometry
from flightstack.control.ik import IkGains
from flightstack.control.joint_pid import JointPidGains
from flightstack.control.ntsm import NtsmGains
from flightstack.control.position import CommandFilterGains
from flightstack.control.types import SetpointLimits
from flightstack.params import AXES, ParamStore
from protocol.ids import JOINT_QDD_MAX_RAD_S2, ROTOR_OMEGA_MAX_RAD_S, SIM_STEP_US

TS_S = SIM_STEP_US / 1e6  # control period: the sim link's lockstep step (protocol.ids.SIM_STEP_US), s


@dataclass(frozen=True, slots=True)
class ModelGains:
    """Nominal design model (spec section 2): m = estimated body + links, I_hat of the body, drag."""

    mass_kg: float = 2.4
    inertia_kg_m2: tuple[float, float, float] = (0.13, 0.13, 0.24)
    drag_lin_n_s_m: tuple[float, float, float] = (0.25, 0.25, 0.25)
    drag_rot_n_m_s: tuple[float, float, float] = (0.02, 0.02, 0.02)
    g_m_s2: float = 9.81


@dataclass(frozen=True, slots=True)
class PositionGains:
    tilt_max_deg: float = 35.0
    uz_min_frac: float = 0.1  # of m g


@dataclass(frozen=True, slots=True)
class DobSetGains:
    enable_mask: int = 63  # bit i: axis i (x, y, z, roll, pitch, yaw)
    K: tuple[float, ...] = (10.0,) * 6  # 1/s

    def enabled(self, axis: int) -> bool:
        return bool(self.enable_mask >> axis & 1)


@dataclass(frozen=True, slots=True)
class ControllerGains:
    ntsm: tuple[NtsmGains, ...]
    dob: DobSetGains
    model: ModelGains
    position: PositionGains
    cmd_filter: CommandFilterGains
    rotors: RotorGeometry
    admittance: AdmittanceGains
    ik: IkGains
    pid: JointPidGains
    stow_rad: tuple[float, float]
    limits: SetpointLimits
    Ts: float = TS_S

    @staticmethod
    def from_params(p: ParamStore) -> ControllerGains:
        g = p.get
        ntsm = tuple(
            NtsmGains(
                g(f"NTSM_{a}_ALPHA"),
                g(f"NTSM_{a}_BETA"),
                g(f"NTSM_{a}_GAMMA"),
                g(f"NTSM_{a}_LAM"),
                g(f"NTSM_{a}_ETA"),
                g(f"NTSM_{a}_BL"),
            )
            for a in AXES
        )
        dob = DobSetGains(p.get_int("DOB_EN"), tuple(g(f"DOB_{a}_K") for a in AXES))
        model = ModelGains(
            g("MDL_MASS"),
            (g("MDL_IXX"), g("MDL_IYY"), g("MDL_IZZ")),
            (g("MDL_KX"), g("MDL_KY"), g("MDL_KZ")),
            (g("MDL_KRL"), g("MDL_KPT"), g("MDL_KYW")),
            g("MDL_G"),
        )
        rotors = RotorGeometry(
            g("MIX_CF"), g("MIX_CM"), g("MIX_D"), g("MIX_W_MIN"), g("MIX_W_MAX"), p.get_int("MIX_MODE")
        )
        ik = IkGains(g("IK_L1"), g("IK_L2"), g("IK_REACH"), p.get_int("IK_ELBOW"))
        limits = limits_from_params(p)
        return ControllerGains(
            ntsm=ntsm,
            dob=dob,
            model=model,
            position=PositionGains(g("POS_TILT_MAX"), g("POS_UZ_MIN")),
            cmd_filter=CommandFilterGains(
                g("POS_FILT_WF"), g("POS_FILT_ZETA"), TS_S, g("POS_FILT_AMAX"), g("POS_FILT_RMAX")
            ),
            rotors=rotors,
            admittance=AdmittanceGains(g("ADM_MD"), g("ADM_DD"), g("ADM_KD"), g("ADM_DX_MAX"), TS_S),
            ik=ik,
            pid=JointPidGains(
                g("ARM_KP"), g("ARM_KI"), g("ARM_KD"), g("ARM_QDD_MAX"), bool(p.get_int("ARM_FF_EN")), TS_S
            ),
            stow_rad=(g("ARM_STOW_Q1"), g("ARM_STOW_Q2")),
            limits=limits,
            Ts=TS_S,
        )

    def axis_mass(self, axis: int) -> float:
        """M of the observer axis: m for x, y, z; I_x, I_y, I_z for roll, pitch, yaw."""
        return self.model.mass_kg if axis < 3 else self.model.inertia_kg_m2[axis - 3]

    def to_vector(self) -> np.ndarray:
        v = np.zeros(L.NG)
        for i, n in enumerate(self.ntsm):
            b = L.G_NTSM + L.NTSM_STRIDE * i
            v[b : b + 6] = (n.alpha, n.beta, n.gamma, n.lam, n.eta, n.phi_bl)
        for i in range(6):
            v[L.G_DOB_EN + i] = 1.0 if self.dob.enabled(i) else 0.0
            v[L.G_DOB_K + i] = self.dob.K[i]
        m = self.model
        v[L.G_MASS] = m.mass_kg
        v[L.G_INER : L.G_INER + 3] = m.inertia_kg_m2
        v[L.G_DRAG : L.G_DRAG + 3] = m.drag_lin_n_s_m
        v[L.G_DRAG + 3 : L.G_DRAG + 6] = m.drag_rot_n_m_s
        v[L.G_G] = m.g_m_s2
        v[L.G_TAN_TILT] = math.tan(math.radians(self.position.tilt_max_deg))
        v[L.G_UZ_MIN] = self.position.uz_min_frac
        v[L.G_WF] = self.cmd_filter.wf
        v[L.G_ZETA] = self.cmd_filter.zeta
        v[L.G_FILT_AMAX] = self.cmd_filter.acc_max
        v[L.G_FILT_RMAX] = self.cmd_filter.rate_max
        r = self.rotors
        v[L.G_CF], v[L.G_CM], v[L.G_D], v[L.G_WMIN], v[L.G_WMAX] = r.cf, r.cm, r.d, r.w_min, r.w_max
        a = self.admittance
        v[L.G_MD], v[L.G_DD], v[L.G_KD], v[L.G_DXMAX] = a.Md, a.Dd, a.Kd, a.dx_max
        v[L.G_L1], v[L.G_L2], v[L.G_REACH], v[L.G_ELBOW] = (
            self.ik.L1,
            self.ik.L2,
            self.ik.reach,
            self.ik.elbow,
        )
        pid = self.pid
        v[L.G_KP], v[L.G_KI], v[L.G_KDJ], v[L.G_QDDMAX] = pid.kp, pid.ki, pid.kd, pid.qdd_max
        v[L.G_FF] = 1.0 if pid.feed_forward else 0.0
        v[L.G_STOW : L.G_STOW + 2] = self.stow_rad
        v[L.G_TS] = self.Ts
        v[L.G_MIXMODE] = float(r.mode)
        v[L.G_WSCALE] = 1.0 / ROTOR_OMEGA_MAX_RAD_S
        v[L.G_QSCALE] = 1.0 / JOINT_QDD_MAX_RAD_S2
        return v


def limits_from_params(p: ParamStore) -> SetpointLimits:
    """The setpoint limits (what the scheduler accepts) from the store, alone: the scheduler rebuilds only
    these when a parameter changes."""
    g = p.get
    return SetpointLimits(
        pos_max_m=g("POS_SP_MAX"),
        vel_max_m_s=g("POS_SP_VMAX"),
        acc_max_m_s2=g("POS_SP_AMAX"),
        yaw_rate_max_rad_s=g("ATT_YR_MAX"),
        force_max_n=g("ADM_F_MAX"),
        q_max_rad=(g("ARM_Q1_MAX"), g("ARM_Q2_MAX")),
        qd_max_rad_s=g("ARM_QD_MAX"),
        qdd_max_rad_s2=g("ARM_QDD_MAX"),
        tip_max_m=g("IK_L1") + g("IK_L2") + 0.5,
    )
