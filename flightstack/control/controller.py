"""One control step in the order of paper-spec section 10, composed from the laws, over named records.

    measurement -> observer estimates (section 7) -> position NTSM (6) -> Eq.14 + tilt limit (8)
    -> command filter (8) -> attitude NTSM (6; psi_dd_d = the setpoint's yaw acceleration) -> allocator with
    clipping (3) -> observer updates with the
    applied wrench -> admittance (9) -> IK (9) -> joint PID (9)

`control_step` is that composition, compiled: the one production path of every tick (the scheduler, the
sim link's compiled tick and loop, the in-process closed loop all call it). Its vectors are the records of
flightstack.control.records: gains GAINS (each law gets its own part), state STATE (updated in place),
measurement MEAS, setpoint SETPOINT, output OUT (written). The controller trusts its setpoint; validation is
the caller's (flightstack.scheduler). The scaling of the commands to the sim link's normalised controls is
the link's (flightstack.status.actuator_controls), not the law's.

`Controller` holds the gain and state vectors of one vehicle and keeps the gains in step with the parameter
store: a parameter set rewrites only the gain elements it feeds (flightstack.control.gains).
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.control.admittance import admittance_step, push_direction_a
from flightstack.control.allocator import allocate
from flightstack.control.attitude import attitude_torques
from flightstack.control.dob import dob_estimate, dob_init, dob_step, known_terms
from flightstack.control.gains import GAIN_SOURCES, dob_mask, gains_vector
from flightstack.control.ik import fk, ik_solve
from flightstack.control.joint_pid import joint_pid_step
from flightstack.control.ntsm import ntsm_law
from flightstack.control.position import command_filter_step, thrust_attitude, translational_force
from flightstack.control.records import (
    ADMITTANCE_GAINS,
    DOB_GAINS,
    GAINS,
    IK_GAINS,
    MEAS,
    MODEL_GAINS,
    NTSM_GAINS,
    OUT,
    POSITION_GAINS,
    SAT_ADM,
    SAT_JOINT0,
    SAT_REACH,
    SAT_STATE_RESET,
    SAT_TILT,
    SAT_UZ_FLOOR,
    SETPOINT,
    STATE,
)
from flightstack.control.types import ArmMode, ControllerOutput, Setpoint
from flightstack.params import ParamStore
from protocol.frames import wrap_pi as _wrap_pi
from protocol.jitcache import njit, refresh_stale_caches

G, GE = GAINS.at, GAINS.end
M, S, X, O, OE = MEAS.at, SETPOINT.at, STATE.at, OUT.at, OUT.end
MG, PG, DG, IG, AG = MODEL_GAINS.at, POSITION_GAINS.at, DOB_GAINS.at, IK_GAINS.at, ADMITTANCE_GAINS.at
_NTSM_N = NTSM_GAINS.size
_NX = STATE.size
_CONTACT = int(ArmMode.CONTACT)
_STOW = int(ArmMode.STOW)
_HOLD = int(ArmMode.HOLD)
wrap_pi = njit(_wrap_pi)  # the one wrap_pi (protocol.frames), compiled


@njit
def _ntsm(g: np.ndarray, axis: int, e: float, e_dot: float) -> tuple[float, float]:
    b = G.ntsm + _NTSM_N * axis
    return ntsm_law(e, e_dot, g[b : b + _NTSM_N])


@njit
def control_step(g: np.ndarray, x: np.ndarray, m: np.ndarray, sp: np.ndarray, out: np.ndarray) -> None:
    """One tick: g gains (GAINS), x controller state (STATE, updated in place), m measurement (MEAS),
    sp setpoint (SETPOINT), out output (OUT, written)."""
    model = g[G.model : GE.model]
    Ts = g[G.Ts]
    mass = model[MG.mass_kg]
    grav = model[MG.g_m_s2]
    phi = m[M.euler_rad]
    th = m[M.euler_rad + 1]
    psi = m[M.euler_rad + 2]
    phid = m[M.euler_rate_rad_s]
    thd = m[M.euler_rate_rad_s + 1]
    psid = m[M.euler_rate_rad_s + 2]

    # --- observer estimates used this tick: d_hat_k = L_k + K M y_dot_k (section 7) -------------------
    dctl = np.empty(6)
    for i in range(6):
        yd = m[M.vel_w_m_s + i] if i < 3 else m[M.euler_rate_rad_s + i - 3]
        Mi = mass if i < 3 else model[MG.inertia_kg_m2 + i - 3]
        K = g[G.dob + DG.K + i]
        if x[X.dob_init] == 0.0:
            x[X.dob_l + i] = dob_init(K, Mi, yd)
        dh = dob_estimate(x[X.dob_l + i], K, Mi, yd)
        out[O.dob_hat + i] = dh
        dctl[i] = dh * g[G.dob + DG.enabled + i]
    x[X.dob_init] = 1.0

    # --- the measured contact force on a plane (not in the spec): F_n n_W, fed forward and known to the
    # observers (ADM_F_FF), so that they estimate only the rest; none without a contact normal ---------------
    mode = int(sp[S.arm_mode])
    f_known = np.zeros(3)
    if mode == _CONTACT and g[G.admittance + AG.f_ff] != 0.0:
        for i in range(3):
            f_known[i] = m[M.force_n] * sp[S.contact_normal_w + i]

    # --- position NTSM -> U (section 6) -------------------------------------------------------------
    U = np.empty(3)
    for i in range(3):
        e = sp[S.pos_w_m + i] - m[M.pos_w_m + i]
        s, nu = _ntsm(g, i, e, sp[S.vel_w_m_s + i] - m[M.vel_w_m_s + i])
        out[O.sliding_surfaces + i] = s
        out[O.errors + i] = e
        U[i] = translational_force(mass, sp[S.acc_w_m_s2 + i], nu, model[MG.drag_lin_n_s_m + i], m[M.vel_w_m_s + i],
                                   dctl[i] + f_known[i], grav if i == 2 else 0.0)  # fmt: skip

    # --- Eq.14 with floor and tilt limit, command filter (section 8) ----------------------------------
    u1x, u1y, u1z, u1, phi_d, th_d, pflags = thrust_attitude(
        U[0], U[1], U[2], psi, g[G.position + PG.uz_min_frac] * mass * grav, g[G.position + PG.tan_tilt]
    )
    out[O.thrust_vector_w_n] = u1x
    out[O.thrust_vector_w_n + 1] = u1y
    out[O.thrust_vector_w_n + 2] = u1z
    out[O.attitude_raw_rad] = phi_d
    out[O.attitude_raw_rad + 1] = th_d
    kf = g[G.cmd_filter : GE.cmd_filter]
    phc, phcd, phcdd = command_filter_step(x[X.filt_phi], x[X.filt_phi + 1], phi_d, kf, Ts)
    x[X.filt_phi] = phc
    x[X.filt_phi + 1] = phcd
    thc, thcd, thcdd = command_filter_step(x[X.filt_theta], x[X.filt_theta + 1], th_d, kf, Ts)
    x[X.filt_theta] = thc
    x[X.filt_theta + 1] = thcd
    psi_r = sp[S.yaw_rad]
    psi_rd = sp[S.yaw_rate_rad_s]

    # --- attitude NTSM (section 6) --------------------------------------------------------------------
    e3 = phc - phi
    s3, nu3 = _ntsm(g, 3, e3, phcd - phid)
    e4 = thc - th
    s4, nu4 = _ntsm(g, 4, e4, thcd - thd)
    e5 = wrap_pi(psi_r - psi)
    s5, nu5 = _ntsm(g, 5, e5, psi_rd - psid)
    out[O.sliding_surfaces + 3] = s3
    out[O.sliding_surfaces + 4] = s4
    out[O.sliding_surfaces + 5] = s5
    out[O.errors + 3] = e3
    out[O.errors + 4] = e4
    out[O.errors + 5] = e5
    u2, u3, u4 = attitude_torques(
        model, phid, thd, psid, phcdd + nu3, thcdd + nu4, sp[S.yaw_acc_rad_s2] + nu5, dctl[3], dctl[4], dctl[5]
    )
    out[O.attitude_ref_rad] = phc
    out[O.attitude_ref_rad + 1] = thc
    out[O.attitude_ref_rad + 2] = psi_r
    out[O.attitude_ref_rate_rad_s] = phcd
    out[O.attitude_ref_rate_rad_s + 1] = thcd
    out[O.attitude_ref_rate_rad_s + 2] = psi_rd
    out[O.wrench_cmd] = u1
    out[O.wrench_cmd + 1] = u2
    out[O.wrench_cmd + 2] = u3
    out[O.wrench_cmd + 3] = u4

    # --- allocator with clipping (section 3) ------------------------------------------------------------
    a1, a2, a3, a4, rbits = allocate(u1, u2, u3, u4, g[G.rotors : GE.rotors],
                                     out[O.rotor_omega_cmd_rad_s : OE.rotor_omega_cmd_rad_s])  # fmt: skip
    out[O.wrench_applied] = a1
    out[O.wrench_applied + 1] = a2
    out[O.wrench_applied + 2] = a3
    out[O.wrench_applied + 3] = a4
    bits = rbits | ((pflags & 1) << SAT_TILT) | (((pflags >> 1) & 1) << SAT_UZ_FLOOR)

    # --- observer updates with the applied inputs, F = u1 R(Phi_measured) e3 (section 7) ---------------
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(th)
    sth = math.sin(th)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    uin = np.empty(6)
    uin[0] = a1 * (cpsi * sth * cphi + spsi * sphi) + f_known[0]
    uin[1] = a1 * (spsi * sth * cphi - cpsi * sphi) + f_known[1]
    uin[2] = a1 * cth * cphi + f_known[2]
    uin[3] = a2
    uin[4] = a3
    uin[5] = a4
    gn = known_terms(model, m[M.vel_w_m_s], m[M.vel_w_m_s + 1], m[M.vel_w_m_s + 2], phid, thd, psid)
    for i in range(6):
        x[X.dob_l + i] = dob_step(x[X.dob_l + i], g[G.dob + DG.K + i], out[O.dob_hat + i], uin[i], gn[i], Ts)
    for i in range(3):  # reported: the whole external force the law cancels (observed + known), as without it
        out[O.dob_hat + i] += f_known[i]

    # --- arm: admittance, IK, joint PID (section 9) -----------------------------------------------------
    kik = g[G.ik : GE.ik]
    qdd_t1 = 0.0
    qdd_t2 = 0.0
    if mode == _CONTACT:
        dx, dxd, hit = admittance_step(x[X.adm], x[X.adm + 1], sp[S.force_target_n], m[M.force_n],
                                       g[G.admittance : GE.admittance], Ts)  # fmt: skip
        x[X.adm] = dx
        x[X.adm + 1] = dxd
        da_x, da_y = push_direction_a(sp[S.contact_normal_w], sp[S.contact_normal_w + 1],
                                      sp[S.contact_normal_w + 2], phi, th, psi)  # fmt: skip
        q1t, q2t, qd1t, qd2t, nxc, nyc, clamped = ik_solve(
            sp[S.tip_target_a_m] + dx * da_x, sp[S.tip_target_a_m + 1] + dx * da_y, dxd * da_x, dxd * da_y, kik
        )
        bits |= (clamped << SAT_REACH) | (hit << SAT_ADM)
        out[O.tip_target_a_m] = nxc
        out[O.tip_target_a_m + 1] = nyc
    else:
        x[X.adm] = 0.0
        x[X.adm + 1] = 0.0
        if mode == _STOW:
            q1t = g[G.stow_rad]
            q2t = g[G.stow_rad + 1]
            qd1t = 0.0
            qd2t = 0.0
        elif mode == _HOLD:
            q1t = sp[S.q_target_rad]
            q2t = sp[S.q_target_rad + 1]
            qd1t = 0.0
            qd2t = 0.0
        else:
            q1t = sp[S.q_target_rad]
            q2t = sp[S.q_target_rad + 1]
            qd1t = sp[S.qd_target_rad_s]
            qd2t = sp[S.qd_target_rad_s + 1]
            qdd_t1 = sp[S.qdd_target_rad_s2]
            qdd_t2 = sp[S.qdd_target_rad_s2 + 1]
        tip_x, tip_y = fk(q1t, q2t, kik[IG.L1], kik[IG.L2])
        out[O.tip_target_a_m] = tip_x
        out[O.tip_target_a_m + 1] = tip_y
    out[O.admittance_offset_m] = x[X.adm]
    out[O.admittance_rate_m_s] = x[X.adm + 1]
    out[O.joint_target_rad] = q1t
    out[O.joint_target_rad + 1] = q2t
    out[O.joint_target_rate_rad_s] = qd1t
    out[O.joint_target_rate_rad_s + 1] = qd2t
    kpid = g[G.pid : GE.pid]
    c1u, i1, cl1 = joint_pid_step(x[X.pid_int], q1t, qd1t, qdd_t1, m[M.q_rad], m[M.qd_rad_s], kpid, Ts)
    c2u, i2, cl2 = joint_pid_step(x[X.pid_int + 1], q2t, qd2t, qdd_t2, m[M.q_rad + 1], m[M.qd_rad_s + 1], kpid, Ts)
    x[X.pid_int] = i1
    x[X.pid_int + 1] = i2
    out[O.joint_qdd_cmd_rad_s2] = c1u
    out[O.joint_qdd_cmd_rad_s2 + 1] = c2u
    bits |= (cl1 << SAT_JOINT0) | (cl2 << (SAT_JOINT0 + 1))
    # a non-finite state would stay so forever (filters, observers, integrals): start them afresh instead
    for i in range(_NX):
        if not math.isfinite(x[i]):
            for j in range(_NX):
                x[j] = 0.0
            bits |= 1 << SAT_STATE_RESET
            break
    out[O.saturation_bits] = float(bits)


class Controller:
    """The control law of one vehicle: its gain vector (kept in step with the store, one parameter at a
    time) and its state. No I/O. `update(setpoint, measurement)` runs one tick and returns a ControllerOutput."""

    def __init__(self, params: ParamStore) -> None:
        self.params = params
        self.gains = gains_vector(params)
        self.dob_mask = dob_mask(self.gains)
        self._x = STATE.zeros()
        self._sp_obj: Setpoint | None = None
        self._sp_vec = SETPOINT.zeros()
        self._unsub = params.subscribe(self._on_param)  # (the store validates sets from its metadata)

    def _on_param(self, name: str, value: float) -> None:
        if GAIN_SOURCES.apply(self.gains, self.params, name) and name == "DOB_EN":
            self.dob_mask = dob_mask(self.gains)

    def gain_of(self, param: str) -> float:
        """The value in the gain record of the element that `param` feeds (the law sees this)."""
        return float(self.gains[GAIN_SOURCES.offset_of(param)])

    def reset(self) -> None:
        """Zero every state: observers (re-initialised from the next measurement), filters, admittance,
        PID integrals."""
        self._x[:] = 0.0

    def close(self) -> None:
        self._unsub()

    def update(self, setpoint: Setpoint, meas) -> ControllerOutput:
        """One tick. `meas` is a flightstack.estimator.Measurement (its `vec`, record MEAS)."""
        if setpoint is not self._sp_obj:
            self._sp_vec = setpoint.to_vector()
            self._sp_obj = setpoint
        return self.update_vector(self._sp_vec, meas)

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, int]:
        """(gain vector, state vector, DOB enable mask) for a caller that runs control_step inside a larger
        compiled step (the scheduler); the state is updated in place by that call."""
        return self.gains, self._x, self.dob_mask

    def update_vector(self, sp_vec: np.ndarray, meas) -> ControllerOutput:
        """One tick with the setpoint already flattened (Setpoint.to_vector(), record SETPOINT)."""
        out = OUT.zeros()
        control_step(self.gains, self._x, meas.vec, sp_vec, out)
        return ControllerOutput(meas.t_us, out, self.dob_mask)

    @property
    def state_vector(self) -> np.ndarray:
        """Copy of the internal state (record STATE), for logs and tests."""
        return self._x.copy()


refresh_stale_caches(globals(), "controller", extra=(wrap_pi,))
