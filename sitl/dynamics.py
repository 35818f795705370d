"""The truth plant as one pure function on flat vectors: `derivatives(t_s, x, u, p) -> x_dot` (spec 2-5).

- x: state vector, layout of `sitl.state` (W = NWU, B = FLU, quaternion w, x, y, z).
- u: input vector, layout `U_*` below (`PlantInputs.to_vector()`): rotor speed commands (rad/s, spec 3 order),
  joint acceleration commands (rad/s^2, servo mode), joint torque commands (N m, free mode only).
- p: float64 parameter vector packed from a `SimConfig` by `pack_params` (the only place that packs).

The compiled kernel `_eval` also fills an auxiliary vector (`A_*` layout): body accelerations, joint
torques, contact and ground forces, the arm wrench, ... from which the sensors and the truth are made.
Everything is deterministic and allocation-free apart from the rare torque-driven joint solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.arm import composite_solve, kinematics, mixed_solve, newton_euler
from sitl.contact import plane_contact
from sitl.disturbances import wind_w_m_s
from sitl.params import SimConfig
from sitl.rotors import clip_speed, rotor_wrench
from sitl.state import I_OMEGA, I_POS, I_Q, I_QD, I_QUAT, I_ROTOR, I_VEL, N_STATE
from sitl.vec import add, cross, jit, matTvec, matvec, quat_to_rot, refresh_stale_caches


def _layout(fields: tuple[tuple[str, int], ...]) -> tuple[dict[str, int], int]:
    out, i = {}, 0
    for name, n in fields:
        out[name] = i
        i += n
    return out, i


# ---- inputs ------------------------------------------------------------------------------------------------
U_ROTOR = 0  # 4 rotor speed commands, rad/s
U_QDD = 4  # 2 joint acceleration commands, rad/s^2 (servo mode)
U_TAU = 6  # 2 joint torque commands, N m (free mode)
N_INPUT = 8
assert (U_ROTOR, U_QDD, U_TAU, N_INPUT) == (0, 4, 6, 8)  # Plant.set_inputs concatenates in this order


@dataclass(frozen=True)
class PlantInputs:
    """Actuator commands held over one step. Rotor order 1 rear-left CW, 2 rear-right CCW, 3 front-right CW,
    4 front-left CCW. A rotor command <= 0 stops the rotor; positive ones clip to [omega_min, omega_max]."""

    rotor_omega_cmd_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    joint_qdd_cmd_rad_s2: tuple[float, float] = (0.0, 0.0)  # servo mode, clipped to +-qdd_max
    joint_torque_cmd_nm: tuple[float, float] = (0.0, 0.0)  # free mode only, clipped to +-torque_max

    def to_vector(self) -> np.ndarray:
        u = np.empty(N_INPUT)
        u[U_ROTOR : U_ROTOR + 4] = self.rotor_omega_cmd_rad_s
        u[U_QDD : U_QDD + 2] = self.joint_qdd_cmd_rad_s2
        u[U_TAU : U_TAU + 2] = self.joint_torque_cmd_nm
        return u


# ---- parameters --------------------------------------------------------------------------------------------
_P_FIELDS = (
    ("m_b", 1), ("inertia_b", 3), ("drag_t", 3), ("drag_r", 3),
    ("c_f", 1), ("c_m", 1), ("rotor_d", 1), ("w_min", 1), ("w_max", 1), ("lag_tau", 1),
    ("arm", 7),  # L1, L2, m1, m2, r0 (3)
    ("q_min", 2), ("q_max", 2), ("tau_max", 2), ("qdd_max", 1), ("joint_free", 1),
    ("lim_k", 1), ("lim_b", 1), ("lim_kt", 1), ("lim_bt", 1),
    ("c_en", 1), ("c_point", 3), ("c_normal", 3), ("c_k", 1), ("c_b", 1), ("c_mu", 1), ("c_vs", 1),
    ("g_en", 1), ("g_z", 1), ("gear_h", 1), ("gear_s", 1), ("g_k", 1), ("g_b", 1), ("g_mu", 1), ("g_vs", 1),
    ("f_ext", 3), ("tau_ext", 3), ("wind", 3), ("gust_peak", 3), ("gust_t0", 1), ("gust_T", 1),
    ("sine_amp", 3), ("sine_f", 1),
    ("grav", 1),
)  # fmt: skip
P_INDEX, N_PARAM = _layout(_P_FIELDS)
P_M_B = P_INDEX["m_b"]
P_INERTIA = P_INDEX["inertia_b"]
P_DRAG_T = P_INDEX["drag_t"]
P_DRAG_R = P_INDEX["drag_r"]
P_CF = P_INDEX["c_f"]
P_CM = P_INDEX["c_m"]
P_ROTOR_D = P_INDEX["rotor_d"]
P_WMIN = P_INDEX["w_min"]
P_WMAX = P_INDEX["w_max"]
P_LAG = P_INDEX["lag_tau"]
P_ARM = P_INDEX["arm"]
P_QMIN = P_INDEX["q_min"]
P_QMAX = P_INDEX["q_max"]
P_TAUMAX = P_INDEX["tau_max"]
P_QDDMAX = P_INDEX["qdd_max"]
P_FREE = P_INDEX["joint_free"]
P_LIM_K = P_INDEX["lim_k"]
P_LIM_B = P_INDEX["lim_b"]
P_LIM_KT = P_INDEX["lim_kt"]
P_LIM_BT = P_INDEX["lim_bt"]
P_C_EN = P_INDEX["c_en"]
P_C_POINT = P_INDEX["c_point"]
P_C_N = P_INDEX["c_normal"]
P_C_K = P_INDEX["c_k"]
P_C_B = P_INDEX["c_b"]
P_C_MU = P_INDEX["c_mu"]
P_C_VS = P_INDEX["c_vs"]
P_G_EN = P_INDEX["g_en"]
P_G_Z = P_INDEX["g_z"]
P_GEAR_H = P_INDEX["gear_h"]
P_GEAR_S = P_INDEX["gear_s"]
P_G_K = P_INDEX["g_k"]
P_G_B = P_INDEX["g_b"]
P_G_MU = P_INDEX["g_mu"]
P_G_VS = P_INDEX["g_vs"]
P_F_EXT = P_INDEX["f_ext"]
P_TAU_EXT = P_INDEX["tau_ext"]
P_WIND = P_INDEX["wind"]
P_GUST = P_INDEX["gust_peak"]
P_GUST_T0 = P_INDEX["gust_t0"]
P_GUST_T = P_INDEX["gust_T"]
P_SINE_A = P_INDEX["sine_amp"]
P_SINE_F = P_INDEX["sine_f"]
P_GRAV = P_INDEX["grav"]


def pack_params(cfg: SimConfig) -> np.ndarray:
    """The one place that turns a SimConfig into the kernel's float64 parameter vector."""
    b, r, a, c, g, d = cfg.body, cfg.rotors, cfg.arm, cfg.contact, cfg.ground, cfg.disturbance
    n = c.plane_normal_w
    n_norm = math.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    vals = {
        "m_b": [b.mass_kg], "inertia_b": b.inertia_diag_kg_m2, "drag_t": b.drag_trans_n_s_m,
        "drag_r": b.drag_rot_nm_s_rad,
        "c_f": [r.thrust_coeff_n_s2], "c_m": [r.drag_torque_coeff_nm_s2], "rotor_d": [r.arm_length_m],
        "w_min": [r.omega_min_rad_s], "w_max": [r.omega_max_rad_s], "lag_tau": [r.lag_time_constant_s],
        "arm": [*a.link_length_m, *a.link_mass_kg, *a.mount_b_m],
        "q_min": a.q_min_rad, "q_max": a.q_max_rad, "tau_max": a.torque_max_nm, "qdd_max": [a.qdd_max_rad_s2],
        "joint_free": [1.0 if a.joint_mode == "free" else 0.0],
        "lim_k": [a.limit_stiffness_s2], "lim_b": [a.limit_damping_s],
        "lim_kt": [a.limit_torque_stiffness_nm_rad], "lim_bt": [a.limit_torque_damping_nm_s_rad],
        "c_en": [1.0 if c.enabled else 0.0], "c_point": c.plane_point_w_m,
        "c_normal": [e / n_norm for e in n], "c_k": [c.stiffness_n_m], "c_b": [c.damping_n_s_m],
        "c_mu": [c.friction_coeff], "c_vs": [c.stick_speed_m_s],
        "g_en": [1.0 if g.enabled else 0.0], "g_z": [g.height_w_m], "gear_h": [g.gear_height_m],
        "gear_s": [g.gear_half_span_m], "g_k": [g.stiffness_n_m], "g_b": [g.damping_n_s_m],
        "g_mu": [g.friction_coeff], "g_vs": [g.stick_speed_m_s],
        "f_ext": d.force_w_n, "tau_ext": d.torque_b_nm, "wind": d.wind_w_m_s, "gust_peak": d.gust_peak_w_m_s,
        "gust_t0": [d.gust_start_s], "gust_T": [d.gust_duration_s], "sine_amp": d.gust_sine_amp_w_m_s,
        "sine_f": [d.gust_sine_freq_hz],
        "grav": [cfg.world.gravity_m_s2],
    }  # fmt: skip
    p = np.empty(N_PARAM)
    for name, length in _P_FIELDS:
        v = vals[name]
        if len(v) != length:
            raise AssertionError(f"parameter block {name} has {len(v)} values, layout says {length}")
        p[P_INDEX[name] : P_INDEX[name] + length] = v
    return p


# ---- auxiliary outputs -------------------------------------------------------------------------------------
_A_FIELDS = (
    ("acc_b", 3),  # inertial acceleration of the body origin, B, m/s^2
    ("omegad_b", 3),  # body angular acceleration, B, rad/s^2
    ("qdd", 2),  # joint accelerations, rad/s^2
    ("tau_j", 2),  # joint torques (motor on outer link), N m
    ("f_env_w", 3),  # environment force on the tip, W, N
    ("f_n", 1),  # normal contact force, N
    ("in_contact", 1),  # 1 if F_n > 0
    ("f_arm_b", 3),  # force of the arm on the body, B, N
    ("tau_arm_b", 3),  # torque of the arm on the body about its CoM, B, N m
    ("f_ground_w", 3),  # total landing-gear force, W, N
    ("gear_contacts", 1),  # number of gear points touching
    ("u_applied", 4),  # applied (u1 N, u2, u3, u4 N m) from the actual rotor speeds
    ("wind_w", 3),  # wind velocity, W, m/s
    ("tip_pos_w", 3),  # tip position, W, m
    ("tip_vel_w", 3),  # tip velocity, W, m/s
    ("saturated", 2),  # 1 if the joint is at its torque limit (torque-driven)
    ("rotor_omega", 4),  # rotor speeds acting, rad/s
)
A_INDEX, N_AUX = _layout(_A_FIELDS)
A_ACC = A_INDEX["acc_b"]
A_OMEGAD = A_INDEX["omegad_b"]
A_QDD = A_INDEX["qdd"]
A_TAU_J = A_INDEX["tau_j"]
A_F_ENV = A_INDEX["f_env_w"]
A_F_N = A_INDEX["f_n"]
A_IN_CONTACT = A_INDEX["in_contact"]
A_F_ARM = A_INDEX["f_arm_b"]
A_TAU_ARM = A_INDEX["tau_arm_b"]
A_F_GROUND = A_INDEX["f_ground_w"]
A_GEAR = A_INDEX["gear_contacts"]
A_U = A_INDEX["u_applied"]
A_WIND = A_INDEX["wind_w"]
A_TIP_POS = A_INDEX["tip_pos_w"]
A_TIP_VEL = A_INDEX["tip_vel_w"]
A_SAT = A_INDEX["saturated"]
A_ROTOR = A_INDEX["rotor_omega"]


@jit
def _clip(v, lo, hi):
    """Clip v to [lo, hi]; a NaN command becomes 0 (and +-inf the bound) so that it cannot enter the state."""
    if math.isnan(v):
        return 0.0
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@jit
def _limit_push(q, qd, q_min, q_max, k, b):
    """One-sided spring-damper that only pushes a joint back inside [q_min, q_max] (0 inside)."""
    if q > q_max:
        f = -k * (q - q_max) - b * qd
        return f if f < 0.0 else 0.0
    if q < q_min:
        f = -k * (q - q_min) - b * qd
        return f if f > 0.0 else 0.0
    return 0.0


@jit
def _eval(t_s, x, u, p, xdot, aux):
    """Kernel: fill xdot (N_STATE) and aux (N_AUX) for state x, inputs u, parameters p at time t_s (s)."""
    pos = (x[I_POS], x[I_POS + 1], x[I_POS + 2])
    vel = (x[I_VEL], x[I_VEL + 1], x[I_VEL + 2])
    qw, qx, qy, qz = x[I_QUAT], x[I_QUAT + 1], x[I_QUAT + 2], x[I_QUAT + 3]
    om = (x[I_OMEGA], x[I_OMEGA + 1], x[I_OMEGA + 2])
    q1, q2 = x[I_Q], x[I_Q + 1]
    qd1, qd2 = x[I_QD], x[I_QD + 1]
    inv_n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    R = quat_to_rot((qw * inv_n, qx * inv_n, qy * inv_n, qz * inv_n))

    # rotors (spec 3)
    lag = p[P_LAG]
    w_min, w_max = p[P_WMIN], p[P_WMAX]
    w = np.empty(4)
    for i in range(4):
        wc = clip_speed(u[U_ROTOR + i], w_min, w_max)
        if lag > 0.0:
            w[i] = x[I_ROTOR + i]
            xdot[I_ROTOR + i] = (wc - w[i]) / lag
        else:
            w[i] = wc
            xdot[I_ROTOR + i] = 0.0
    u1, u2, u3, u4 = rotor_wrench(w[0], w[1], w[2], w[3], p[P_CF], p[P_CM], p[P_ROTOR_D])

    # disturbances and drag (W)
    wind = wind_w_m_s(
        t_s,
        (p[P_WIND], p[P_WIND + 1], p[P_WIND + 2]),
        (p[P_GUST], p[P_GUST + 1], p[P_GUST + 2]),
        p[P_GUST_T0],
        p[P_GUST_T],
        (p[P_SINE_A], p[P_SINE_A + 1], p[P_SINE_A + 2]),
        p[P_SINE_F],
    )
    f_w = (
        -p[P_DRAG_T] * (vel[0] - wind[0]) + p[P_F_EXT],
        -p[P_DRAG_T + 1] * (vel[1] - wind[1]) + p[P_F_EXT + 1],
        -p[P_DRAG_T + 2] * (vel[2] - wind[2]) + p[P_F_EXT + 2],
    )
    tau_b = (
        u2 - p[P_DRAG_R] * om[0] + p[P_TAU_EXT],
        u3 - p[P_DRAG_R + 1] * om[1] + p[P_TAU_EXT + 1],
        u4 - p[P_DRAG_R + 2] * om[2] + p[P_TAU_EXT + 2],
    )

    # arm geometry and tip contact (spec 5)
    arm = (p[P_ARM], p[P_ARM + 1], p[P_ARM + 2], p[P_ARM + 3], p[P_ARM + 4], p[P_ARM + 5], p[P_ARM + 6])
    kin = kinematics(q1, q2, qd1, qd2, 0.0, 0.0, arm)
    r_tip, rd_tip = kin[2], kin[5]
    tip_pos = add(pos, matvec(R, r_tip))
    tip_vel = add(vel, matvec(R, add(cross(om, r_tip), rd_tip)))
    f_env_w = (0.0, 0.0, 0.0)
    f_n = 0.0
    in_contact = False
    if p[P_C_EN] > 0.5:
        f_env_w, f_n, in_contact = plane_contact(
            tip_pos,
            tip_vel,
            (p[P_C_POINT], p[P_C_POINT + 1], p[P_C_POINT + 2]),
            (p[P_C_N], p[P_C_N + 1], p[P_C_N + 2]),
            p[P_C_K],
            p[P_C_B],
            p[P_C_MU],
            p[P_C_VS],
        )
    f_env_b = matTvec(R, f_env_w)

    # landing gear on the ground plane
    f_gnd_w = (0.0, 0.0, 0.0)
    tau_gnd_b = (0.0, 0.0, 0.0)
    n_gear = 0
    if p[P_G_EN] > 0.5:
        s, hgt = p[P_GEAR_S], p[P_GEAR_H]
        gpoint = (0.0, 0.0, p[P_G_Z])
        up = (0.0, 0.0, 1.0)
        for k in range(4):
            gx = s if (k == 0 or k == 3) else -s
            gy = s if (k == 0 or k == 1) else -s
            rk = (gx, gy, -hgt)
            pk = add(pos, matvec(R, rk))
            vk = add(vel, matvec(R, cross(om, rk)))
            fk, fnk, ck = plane_contact(pk, vk, gpoint, up, p[P_G_K], p[P_G_B], p[P_G_MU], p[P_G_VS])
            if ck:
                n_gear += 1
                f_gnd_w = add(f_gnd_w, fk)
                tau_gnd_b = add(tau_gnd_b, cross(rk, matTvec(R, fk)))

    # everything on the rotorcraft body except gravity and the arm, B axes
    f_ext_b = add((0.0, 0.0, u1), matTvec(R, add(f_w, f_gnd_w)))
    tau_ext_b = add(tau_b, tau_gnd_b)
    grav = p[P_GRAV]
    g_b = (-grav * R[2][0], -grav * R[2][1], -grav * R[2][2])
    m_b = p[P_M_B]
    inertia = (p[P_INERTIA], p[P_INERTIA + 1], p[P_INERTIA + 2])

    # joints and the exact body-arm coupling (spec 4)
    sat1 = False
    sat2 = False
    tmax1, tmax2 = p[P_TAUMAX], p[P_TAUMAX + 1]
    lkt, lbt = p[P_LIM_KT], p[P_LIM_BT]
    if p[P_FREE] > 0.5:
        ta1 = _clip(u[U_TAU], -tmax1, tmax1) + _limit_push(q1, qd1, p[P_QMIN], p[P_QMAX], lkt, lbt)
        ta2 = _clip(u[U_TAU + 1], -tmax2, tmax2) + _limit_push(q2, qd2, p[P_QMIN + 1], p[P_QMAX + 1], lkt, lbt)
        acc_b, omd, qdd1, qdd2 = mixed_solve(
            m_b, inertia, f_ext_b, tau_ext_b, om, g_b, q1, q2, qd1, qd2, f_env_b, arm, True, True, ta1, ta2
        )
        f_arm, tau_arm, t1, t2 = newton_euler(om, omd, acc_b, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm)
    else:
        qmax = p[P_QDDMAX]
        lk, lb = p[P_LIM_K], p[P_LIM_B]
        qdd1 = _clip(u[U_QDD], -qmax, qmax) + _limit_push(q1, qd1, p[P_QMIN], p[P_QMAX], lk, lb)
        qdd2 = _clip(u[U_QDD + 1], -qmax, qmax) + _limit_push(q2, qd2, p[P_QMIN + 1], p[P_QMAX + 1], lk, lb)
        acc_b, omd = composite_solve(
            m_b, inertia, f_ext_b, tau_ext_b, om, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm
        )
        f_arm, tau_arm, t1, t2 = newton_euler(om, omd, acc_b, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm)
        # a servo that would need more than its torque limit saturates and becomes torque-driven
        for _ in range(2):
            new1 = (not sat1) and abs(t1) > tmax1
            new2 = (not sat2) and abs(t2) > tmax2
            if not (new1 or new2):
                break
            sat1 = sat1 or new1
            sat2 = sat2 or new2
            v1 = qdd1
            v2 = qdd2
            if sat1:
                v1 = _clip(t1, -tmax1, tmax1) + _limit_push(q1, qd1, p[P_QMIN], p[P_QMAX], lkt, lbt)
            if sat2:
                v2 = _clip(t2, -tmax2, tmax2) + _limit_push(q2, qd2, p[P_QMIN + 1], p[P_QMAX + 1], lkt, lbt)
            acc_b, omd, qdd1, qdd2 = mixed_solve(
                m_b, inertia, f_ext_b, tau_ext_b, om, g_b, q1, q2, qd1, qd2, f_env_b, arm, sat1, sat2, v1, v2
            )
            f_arm, tau_arm, t1, t2 = newton_euler(om, omd, acc_b, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm)

    # state derivative
    acc_w = matvec(R, acc_b)
    for i in range(3):
        xdot[I_POS + i] = vel[i]
        xdot[I_VEL + i] = acc_w[i]
        xdot[I_OMEGA + i] = omd[i]
    xdot[I_QUAT] = -0.5 * (qx * om[0] + qy * om[1] + qz * om[2])
    xdot[I_QUAT + 1] = 0.5 * (qw * om[0] + qy * om[2] - qz * om[1])
    xdot[I_QUAT + 2] = 0.5 * (qw * om[1] + qz * om[0] - qx * om[2])
    xdot[I_QUAT + 3] = 0.5 * (qw * om[2] + qx * om[1] - qy * om[0])
    xdot[I_Q] = qd1
    xdot[I_Q + 1] = qd2
    xdot[I_QD] = qdd1
    xdot[I_QD + 1] = qdd2

    # auxiliary outputs
    for i in range(3):
        aux[A_ACC + i] = acc_b[i]
        aux[A_OMEGAD + i] = omd[i]
        aux[A_F_ENV + i] = f_env_w[i]
        aux[A_F_ARM + i] = f_arm[i]
        aux[A_TAU_ARM + i] = tau_arm[i]
        aux[A_F_GROUND + i] = f_gnd_w[i]
        aux[A_WIND + i] = wind[i]
        aux[A_TIP_POS + i] = tip_pos[i]
        aux[A_TIP_VEL + i] = tip_vel[i]
    aux[A_QDD] = qdd1
    aux[A_QDD + 1] = qdd2
    aux[A_TAU_J] = t1
    aux[A_TAU_J + 1] = t2
    aux[A_F_N] = f_n
    aux[A_IN_CONTACT] = 1.0 if in_contact else 0.0
    aux[A_GEAR] = n_gear
    aux[A_U] = u1
    aux[A_U + 1] = u2
    aux[A_U + 2] = u3
    aux[A_U + 3] = u4
    aux[A_SAT] = 1.0 if sat1 else 0.0
    aux[A_SAT + 1] = 1.0 if sat2 else 0.0
    for i in range(4):
        aux[A_ROTOR + i] = w[i]


def derivatives(t_s: float, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """State derivative x_dot of the truth plant (spec 2-5) at time t_s (s); pure, allocates its result."""
    xdot = np.empty(N_STATE)
    aux = np.empty(N_AUX)
    _eval(float(t_s), np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64), p, xdot, aux)
    return xdot


def evaluate(t_s: float, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x_dot, aux): the state derivative and the auxiliary outputs (layout `A_INDEX`) at (t_s, x, u)."""
    xdot = np.empty(N_STATE)
    aux = np.empty(N_AUX)
    _eval(float(t_s), np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64), p, xdot, aux)
    return xdot, aux


refresh_stale_caches(globals(), "dynamics")
