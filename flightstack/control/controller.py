"""One control tick in the order of paper-spec section 10, composed from the individual laws.

    measurement -> observer estimates (section 7) -> position NTSM (6) -> Eq.14 + tilt limit (8)
    -> command filter (8) -> attitude NTSM (6) -> allocator with clipping (3) -> observer updates with the
    applied wrench -> admittance (9) -> IK (9) -> joint PID (9)

`control_tick` is the compiled composition: it calls the same kernels the per-law classes wrap (ntsm_law,
dob_*, thrust_attitude, command_filter_step, attitude_torques, allocate, admittance_step, ik_solve,
joint_pid_step), on flat float64 vectors laid out in flightstack.control.layout, so that a tick is one
call from Python. `Controller` is its typed wrapper: Setpoint + Measurement -> ControllerOutput.
The controller trusts its setpoint; validation is the caller's (flightstack.scheduler).
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.control import layout as L  # noqa: N812
from flightstack.control.admittance import admittance_step
from flightstack.control.allocator import allocate
from flightstack.control.attitude import attitude_torques, wrap_angle
from flightstack.control.dob import dob_estimate, dob_init, dob_step, known_terms
from flightstack.control.gains import ControllerGains
from flightstack.control.ik import fk, ik_solve
from flightstack.control.joint_pid import joint_pid_step
from flightstack.control.ntsm import ntsm_law
from flightstack.control.position import command_filter_step, thrust_attitude, translational_force
from flightstack.control.types import ArmMode, ControllerOutput, Setpoint
from flightstack.params import ParamStore
from protocol.jitcache import njit, refresh_stale_caches

_CONTACT = int(ArmMode.CONTACT)
_STOW = int(ArmMode.STOW)
_HOLD = int(ArmMode.HOLD)


@njit
def _axis_law(g: np.ndarray, axis: int, e: float, e_dot: float) -> tuple[float, float]:
    b = L.G_NTSM + L.NTSM_STRIDE * axis
    return ntsm_law(e, e_dot, g[b], g[b + 1], g[b + 2], g[b + 3], g[b + 4], g[b + 5])


@njit
def control_tick(g: np.ndarray, x: np.ndarray, m: np.ndarray, sp: np.ndarray, out: np.ndarray) -> None:
    """One tick. g: gains (G_*), x: controller state (X_*, updated in place), m: measurement (M_*),
    sp: setpoint (S_*), out: output (O_*, written)."""
    Ts = g[L.G_TS]
    mass = g[L.G_MASS]
    Ix = g[L.G_INER]
    Iy = g[L.G_INER + 1]
    Iz = g[L.G_INER + 2]
    grav = g[L.G_G]
    vx = m[L.M_VEL]
    vy = m[L.M_VEL + 1]
    vz = m[L.M_VEL + 2]
    phi = m[L.M_EUL]
    th = m[L.M_EUL + 1]
    psi = m[L.M_EUL + 2]
    phid = m[L.M_EULD]
    thd = m[L.M_EULD + 1]
    psid = m[L.M_EULD + 2]

    # --- observer estimates used this tick: d_hat_k = L_k + K M y_dot_k (section 7) -------------------
    dctl = np.empty(6)
    for i in range(6):
        yd = m[L.M_VEL + i] if i < 3 else m[L.M_EULD + i - 3]
        Mi = mass if i < 3 else g[L.G_INER + i - 3]
        K = g[L.G_DOB_K + i]
        if x[L.X_INIT] == 0.0:
            x[L.X_L + i] = dob_init(K, Mi, yd)
        dh = dob_estimate(x[L.X_L + i], K, Mi, yd)
        out[L.O_DHAT + i] = dh
        dctl[i] = dh * g[L.G_DOB_EN + i]
    x[L.X_INIT] = 1.0

    # --- position NTSM -> U (section 6) -------------------------------------------------------------
    U = np.empty(3)
    for i in range(3):
        e = sp[L.S_POS + i] - m[L.M_POS + i]
        ed = sp[L.S_VEL + i] - m[L.M_VEL + i]
        s, nu = _axis_law(g, i, e, ed)
        out[L.O_S + i] = s
        out[L.O_E + i] = e
        U[i] = translational_force(
            mass, sp[L.S_ACC + i], nu, g[L.G_DRAG + i], m[L.M_VEL + i], dctl[i], grav if i == 2 else 0.0
        )

    # --- Eq.14 with floor and tilt limit, command filter (section 8) ----------------------------------
    u1x, u1y, u1z, u1, phi_d, th_d, pflags = thrust_attitude(
        U[0], U[1], U[2], psi, g[L.G_UZ_MIN] * mass * grav, g[L.G_TAN_TILT]
    )
    out[L.O_U] = u1x
    out[L.O_U + 1] = u1y
    out[L.O_U + 2] = u1z
    out[L.O_ATTRAW] = phi_d
    out[L.O_ATTRAW + 1] = th_d
    wf = g[L.G_WF]
    zeta = g[L.G_ZETA]
    famax = g[L.G_FILT_AMAX]
    frmax = g[L.G_FILT_RMAX]
    phc, phcd, phcdd = command_filter_step(x[L.X_FPHI], x[L.X_FPHI + 1], phi_d, wf, zeta, Ts, famax, frmax)
    x[L.X_FPHI] = phc
    x[L.X_FPHI + 1] = phcd
    thc, thcd, thcdd = command_filter_step(x[L.X_FTH], x[L.X_FTH + 1], th_d, wf, zeta, Ts, famax, frmax)
    x[L.X_FTH] = thc
    x[L.X_FTH + 1] = thcd
    psi_r = sp[L.S_YAW]
    psi_rd = sp[L.S_YAWR]

    # --- attitude NTSM (section 6) --------------------------------------------------------------------
    e3 = phc - phi
    s3, nu3 = _axis_law(g, 3, e3, phcd - phid)
    e4 = thc - th
    s4, nu4 = _axis_law(g, 4, e4, thcd - thd)
    e5 = wrap_angle(psi_r - psi)
    s5, nu5 = _axis_law(g, 5, e5, psi_rd - psid)
    out[L.O_S + 3] = s3
    out[L.O_S + 4] = s4
    out[L.O_S + 5] = s5
    out[L.O_E + 3] = e3
    out[L.O_E + 4] = e4
    out[L.O_E + 5] = e5
    kphi = g[L.G_DRAG + 3]
    kth = g[L.G_DRAG + 4]
    kpsi = g[L.G_DRAG + 5]
    u2, u3, u4 = attitude_torques(
        Ix,
        Iy,
        Iz,
        kphi,
        kth,
        kpsi,
        phid,
        thd,
        psid,
        phcdd + nu3,
        thcdd + nu4,
        0.0 + nu5,
        dctl[3],
        dctl[4],
        dctl[5],
    )
    out[L.O_ATT] = phc
    out[L.O_ATT + 1] = thc
    out[L.O_ATT + 2] = psi_r
    out[L.O_ATTD] = phcd
    out[L.O_ATTD + 1] = thcd
    out[L.O_ATTD + 2] = psi_rd
    out[L.O_WRENCH_CMD] = u1
    out[L.O_WRENCH_CMD + 1] = u2
    out[L.O_WRENCH_CMD + 2] = u3
    out[L.O_WRENCH_CMD + 3] = u4

    # --- allocator with clipping (section 3) ------------------------------------------------------------
    a1, a2, a3, a4, rbits = allocate(
        u1,
        u2,
        u3,
        u4,
        g[L.G_CF],
        g[L.G_CM],
        g[L.G_D],
        g[L.G_WMIN],
        g[L.G_WMAX],
        out[L.O_W : L.O_W + 4],
        int(g[L.G_MIXMODE]),
    )
    out[L.O_WRENCH] = a1
    out[L.O_WRENCH + 1] = a2
    out[L.O_WRENCH + 2] = a3
    out[L.O_WRENCH + 3] = a4
    bits = rbits | ((pflags & 1) << L.SAT_TILT) | (((pflags >> 1) & 1) << L.SAT_UZ_FLOOR)

    # --- observer updates with the applied inputs, F = u1 R(Phi_measured) e3 (section 7) ---------------
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(th)
    sth = math.sin(th)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    uin = np.empty(6)
    uin[0] = a1 * (cpsi * sth * cphi + spsi * sphi)
    uin[1] = a1 * (spsi * sth * cphi - cpsi * sphi)
    uin[2] = a1 * cth * cphi
    uin[3] = a2
    uin[4] = a3
    uin[5] = a4
    gn = known_terms(
        mass,
        Ix,
        Iy,
        Iz,
        g[L.G_DRAG],
        g[L.G_DRAG + 1],
        g[L.G_DRAG + 2],
        kphi,
        kth,
        kpsi,
        grav,
        vx,
        vy,
        vz,
        phid,
        thd,
        psid,
    )
    for i in range(6):
        x[L.X_L + i] = dob_step(x[L.X_L + i], g[L.G_DOB_K + i], out[L.O_DHAT + i], uin[i], gn[i], Ts)

    # --- arm: admittance, IK, joint PID (section 9) -----------------------------------------------------
    mode = int(sp[L.S_ARM])
    L1 = g[L.G_L1]
    L2 = g[L.G_L2]
    qdd_t1 = 0.0
    qdd_t2 = 0.0
    if mode == _CONTACT:
        dx, dxd, hit = admittance_step(
            x[L.X_ADM],
            x[L.X_ADM + 1],
            sp[L.S_FD],
            m[L.M_FN],
            g[L.G_MD],
            g[L.G_DD],
            g[L.G_KD],
            g[L.G_DXMAX],
            Ts,
        )
        x[L.X_ADM] = dx
        x[L.X_ADM + 1] = dxd
        q1t, q2t, qd1t, qd2t, nxc, nyc, clamped = ik_solve(
            sp[L.S_TIP] + dx, sp[L.S_TIP + 1], dxd, 0.0, L1, L2, g[L.G_REACH], g[L.G_ELBOW]
        )
        bits |= (clamped << L.SAT_REACH) | (hit << L.SAT_ADM)
        out[L.O_TIP] = nxc
        out[L.O_TIP + 1] = nyc
    else:
        x[L.X_ADM] = 0.0
        x[L.X_ADM + 1] = 0.0
        if mode == _STOW:
            q1t = g[L.G_STOW]
            q2t = g[L.G_STOW + 1]
            qd1t = 0.0
            qd2t = 0.0
        elif mode == _HOLD:
            q1t = sp[L.S_QT]
            q2t = sp[L.S_QT + 1]
            qd1t = 0.0
            qd2t = 0.0
        else:
            q1t = sp[L.S_QT]
            q2t = sp[L.S_QT + 1]
            qd1t = sp[L.S_QDT]
            qd2t = sp[L.S_QDT + 1]
            qdd_t1 = sp[L.S_QDDT]
            qdd_t2 = sp[L.S_QDDT + 1]
        tip_x, tip_y = fk(q1t, q2t, L1, L2)
        out[L.O_TIP] = tip_x
        out[L.O_TIP + 1] = tip_y
    out[L.O_ADM] = x[L.X_ADM]
    out[L.O_ADM + 1] = x[L.X_ADM + 1]
    out[L.O_QREF] = q1t
    out[L.O_QREF + 1] = q2t
    out[L.O_QDREF] = qd1t
    out[L.O_QDREF + 1] = qd2t
    kp = g[L.G_KP]
    ki = g[L.G_KI]
    kd = g[L.G_KDJ]
    qmax = g[L.G_QDDMAX]
    ff = g[L.G_FF]
    c1u, i1, cl1 = joint_pid_step(x[L.X_PIDI], q1t, qd1t, qdd_t1, m[L.M_Q], m[L.M_QD], kp, ki, kd, qmax, ff, Ts)
    c2u, i2, cl2 = joint_pid_step(
        x[L.X_PIDI + 1], q2t, qd2t, qdd_t2, m[L.M_Q + 1], m[L.M_QD + 1], kp, ki, kd, qmax, ff, Ts
    )
    x[L.X_PIDI] = i1
    x[L.X_PIDI + 1] = i2
    out[L.O_QDD] = c1u
    out[L.O_QDD + 1] = c2u
    bits |= (cl1 << L.SAT_JOINT0) | (cl2 << (L.SAT_JOINT0 + 1))
    # a non-finite state would stay so forever (filters, observers, integrals): start them afresh instead
    for i in range(L.NX):
        if not math.isfinite(x[i]):
            for j in range(L.NX):
                x[j] = 0.0
            bits |= 1 << L.SAT_STATE_RESET
            break
    out[L.O_SAT] = float(bits)

    # --- the sim link's normalised controls (design.md section 1 channel map) ----------------------------
    ws = g[L.G_WSCALE]
    qs = g[L.G_QSCALE]
    for i in range(4):
        c = out[L.O_W + i] * ws
        out[L.O_CTRL + i] = 0.0 if not c > 0.0 else (1.0 if c > 1.0 else c)
    for j in range(2):
        c = out[L.O_QDD + j] * qs
        out[L.O_CTRL + 4 + j] = 0.0 if c != c else (1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
    for i in range(6, 16):
        out[L.O_CTRL + i] = 0.0


class Controller:
    """The whole control law of one vehicle. No I/O; gains rebuilt at the next tick after a parameter
    change. `update(setpoint, measurement)` runs one 1 kHz tick and returns a ControllerOutput."""

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self._stale = True
        self.gains: ControllerGains = ControllerGains.from_params(params)
        self._g = self.gains.to_vector()
        self._dob_mask = self.gains.dob.enable_mask
        self._x = np.zeros(L.NX)
        self._sp_obj: Setpoint | None = None
        self._sp_vec = np.zeros(L.NS)
        self._unsub = params.subscribe(self._on_param)  # (the store validates sets from its metadata)
        self._stale = False

    def _on_param(self, name: str, value: float) -> None:
        self._stale = True

    def _rebuild(self) -> None:
        self.gains = ControllerGains.from_params(self.params)
        self._g = self.gains.to_vector()
        self._dob_mask = self.gains.dob.enable_mask
        self._stale = False

    def reset(self) -> None:
        """Zero every state: observers (re-initialised from the next measurement), filters, admittance,
        PID integrals."""
        self._x[:] = 0.0

    def close(self) -> None:
        self._unsub()

    def update(self, setpoint: Setpoint, meas) -> ControllerOutput:
        """One tick. `meas` is a flightstack.estimator.Measurement (its `vec`, layout M_*)."""
        if setpoint is not self._sp_obj:
            self._sp_vec = setpoint.to_vector()
            self._sp_obj = setpoint
        return self.update_vector(self._sp_vec, meas)

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, int]:
        """(gains vector, state vector, DOB enable mask) for a caller that runs control_tick inside a larger
        compiled step (the scheduler); gains rebuilt first if a parameter changed. The state is updated in
        place by that call."""
        if self._stale:
            self._rebuild()
        return self._g, self._x, self._dob_mask

    def update_vector(self, sp_vec: np.ndarray, meas) -> ControllerOutput:
        """One tick with the setpoint already flattened (Setpoint.to_vector(), layout S_*)."""
        if self._stale:
            self._rebuild()
        out = np.empty(L.NO)
        control_tick(self._g, self._x, meas.vec, sp_vec, out)
        return ControllerOutput(meas.t_us, out, self._dob_mask)

    @property
    def state_vector(self) -> np.ndarray:
        """Copy of the internal state (layout X_*), for logs and tests."""
        return self._x.copy()


refresh_stale_caches(globals(), "controller")
