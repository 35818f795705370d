"""The planar 2R arm (spec 4): kinematics, Newton-Euler reaction wrench, and its exact coupling to the body.

Frames: B = body FLU (origin at the body CoM); A = arm base at r_0 with x_A = -z_B, y_A = x_B, z_A = -y_B;
link frames by Craig's modified DH (0R1 = Rot_z(q1), 1R2 = Rot_z(q2), 1P2 = (L1, 0, 0)). q = (0, 0) hangs
straight down; q1 > 0 swings the arm forward. In B the direction of link i is u_i = (sin s_i, 0, -cos s_i)
with s_1 = q1, s_2 = q1 + q2, and both joint axes are e = z_A = (0, -1, 0).

Arm constants are passed as the tuple `arm = (L1_m, L2_m, m1_kg, m2_kg, r0x_m, r0y_m, r0z_m)`.
Accelerations: `a_b` is the inertial acceleration of the body origin expressed in B (m/s^2), `omegad_b`
the body angular acceleration (rad/s^2), `g_b` = R^T (0, 0, -g) gravity in B.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.vec import add, axpy, cross, dot, jit, refresh_stale_caches, scale, solve_sym3, sub

E_AXIS_B = (0.0, -1.0, 0.0)  # joint axes z_A in B


@jit
def kinematics(q1, q2, qd1, qd2, qdd1, qdd2, arm):
    """Link CoM and tip positions in B and their body-relative velocities and accelerations.

    Returns (r_c1, r_c2, r_tip, rd_c1, rd_c2, rd_tip, rdd_c1, rdd_c2, u1, u2), 3-tuples in B (m, m/s, m/s^2);
    u1, u2 are the unit link directions.
    """
    L1, L2 = arm[0], arm[1]
    r0 = (arm[4], arm[5], arm[6])
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    w1, w2 = qd1, qd1 + qd2
    a1, a2 = qdd1, qdd1 + qdd2
    u1 = (s1, 0.0, -c1)
    u2 = (s12, 0.0, -c12)
    p1 = (c1, 0.0, s1)  # d u1 / d s1
    p2 = (c12, 0.0, s12)
    j2 = axpy(L1, u1, r0)
    r_c1 = axpy(0.5 * L1, u1, r0)
    r_c2 = axpy(0.5 * L2, u2, j2)
    r_tip = axpy(L2, u2, j2)
    rd_j2 = scale(L1 * w1, p1)
    rd_c1 = scale(0.5 * L1 * w1, p1)
    rd_c2 = axpy(0.5 * L2 * w2, p2, rd_j2)
    rd_tip = axpy(L2 * w2, p2, rd_j2)
    rdd_j2 = add(scale(L1 * a1, p1), scale(-L1 * w1 * w1, u1))
    rdd_c1 = add(scale(0.5 * L1 * a1, p1), scale(-0.5 * L1 * w1 * w1, u1))
    rdd_c2 = add(rdd_j2, add(scale(0.5 * L2 * a2, p2), scale(-0.5 * L2 * w2 * w2, u2)))
    return r_c1, r_c2, r_tip, rd_c1, rd_c2, rd_tip, rdd_c1, rdd_c2, u1, u2


@jit
def rod_inertia_apply(m_kg, L_m, u, w):
    """I_c w for a thin uniform rod along unit u: I_c = (m L^2 / 12) (I - u u^T). Any axes, kg m^2 rad/s."""
    k = m_kg * L_m * L_m / 12.0
    uw = dot(u, w)
    return (k * (w[0] - u[0] * uw), k * (w[1] - u[1] * uw), k * (w[2] - u[2] * uw))


# ----------------------------------------------------------------------------------------------------------
# Newton-Euler (spec 4), in link frames exactly as the spec writes it.


@jit
def _rotz_t(c, s, v):
    """Rot_z(q)^T v."""
    return (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])


@jit
def _rotz(c, s, v):
    """Rot_z(q) v."""
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


@jit
def _b_from_a(v):
    """BR0 v: vector in A -> B (BR0 = [[0,1,0],[0,0,-1],[-1,0,0]])."""
    return (v[1], -v[2], -v[0])


@jit
def _a_from_b(v):
    """BR0^T v: vector in B -> A."""
    return (-v[2], v[0], -v[1])


@jit
def _rod_inertia_link(m_kg, L_m, w):
    """I_c w in link frame: I_c = diag(0, m L^2/12, m L^2/12)."""
    k = m_kg * L_m * L_m / 12.0
    return (0.0, k * w[1], k * w[2])


@jit
def newton_euler(omega_b, omegad_b, a_b, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm):
    """Arm reaction on the body and the joint torques by the recursive Newton-Euler algorithm (spec 4).

    Inputs: body rate / angular acceleration / origin acceleration and gravity in B, joint angles, rates and
    accelerations, the environment force on the tip `f_env_b` (B, N).
    Returns (F_arm_b N, tau_arm_b N m about the body CoM, tau_j1 N m, tau_j2 N m): the wrench the arm exerts
    on the body, and the torque each joint motor applies to its outer link.
    """
    L1, L2, m1, m2 = arm[0], arm[1], arm[2], arm[3]
    r0 = (arm[4], arm[5], arm[6])
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    Z = (0.0, 0.0, 1.0)
    # base (frame 0 = A)
    w0 = _a_from_b(omega_b)
    wd0 = _a_from_b(omegad_b)
    acc0_b = add(add(a_b, cross(omegad_b, r0)), sub(cross(omega_b, cross(omega_b, r0)), g_b))
    vd0 = _a_from_b(acc0_b)
    # link 1 (P = 0P1 = 0)
    rw0 = _rotz_t(c1, s1, w0)
    w1 = (rw0[0], rw0[1], rw0[2] + qd1)
    rwd0 = _rotz_t(c1, s1, wd0)
    t = cross(rw0, scale(qd1, Z))
    wd1 = (rwd0[0] + t[0], rwd0[1] + t[1], rwd0[2] + t[2] + qdd1)
    vd1 = _rotz_t(c1, s1, vd0)
    pc1 = (0.5 * L1, 0.0, 0.0)
    vdc1 = add(add(cross(wd1, pc1), cross(w1, cross(w1, pc1))), vd1)
    F1 = scale(m1, vdc1)
    N1 = add(_rod_inertia_link(m1, L1, wd1), cross(w1, _rod_inertia_link(m1, L1, w1)))
    # link 2 (P = 1P2 = (L1, 0, 0))
    P12 = (L1, 0.0, 0.0)
    rw1 = _rotz_t(c2, s2, w1)
    w2 = (rw1[0], rw1[1], rw1[2] + qd2)
    rwd1 = _rotz_t(c2, s2, wd1)
    t = cross(rw1, scale(qd2, Z))
    wd2 = (rwd1[0] + t[0], rwd1[1] + t[1], rwd1[2] + t[2] + qdd2)
    vd2 = _rotz_t(c2, s2, add(add(cross(wd1, P12), cross(w1, cross(w1, P12))), vd1))
    pc2 = (0.5 * L2, 0.0, 0.0)
    vdc2 = add(add(cross(wd2, pc2), cross(w2, cross(w2, pc2))), vd2)
    F2 = scale(m2, vdc2)
    N2 = add(_rod_inertia_link(m2, L2, wd2), cross(w2, _rod_inertia_link(m2, L2, w2)))
    # tip boundary: f3 = -(2R_W F_env) = force the tip exerts on the environment, in frame 2; n3 = 0
    fe_a = _a_from_b(f_env_b)
    fe_1 = _rotz_t(c1, s1, fe_a)
    fe_2 = _rotz_t(c2, s2, fe_1)
    f3 = scale(-1.0, fe_2)
    P23 = (L2, 0.0, 0.0)
    # inward
    f2 = add(f3, F2)
    n2 = add(add(N2, cross(pc2, F2)), cross(P23, f3))
    Rf2 = _rotz(c2, s2, f2)
    f1 = add(Rf2, F1)
    n1 = add(add(add(N1, _rotz(c2, s2, n2)), cross(pc1, F1)), cross(P12, Rf2))
    # wrench on the body (B axes, about the body CoM)
    f1_b = _b_from_a(_rotz(c1, s1, f1))
    n1_b = _b_from_a(_rotz(c1, s1, n1))
    F_arm = scale(-1.0, f1_b)
    tau_arm = add(scale(-1.0, n1_b), cross(r0, F_arm))
    return F_arm, tau_arm, n1[2], n2[2]


# ----------------------------------------------------------------------------------------------------------
# Exact coupling with prescribed joint accelerations: the spec's composite solve.


@jit
def _s_entry(i, j, diag_b, k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M):
    """Entry (i, j) of S = J_c + [h]x^2 / M (inertia of body + arm about the system CoM, B axes)."""
    d = 1.0 if i == j else 0.0
    v = diag_b * d
    v += k1 * (d - u1[i] * u1[j]) + k2 * (d - u2[i] * u2[j])
    v += m1 * (rr1 * d - r_c1[i] * r_c1[j]) + m2 * (rr2 * d - r_c2[i] * r_c2[j])
    v += h[i] * h[j] / M - hh * d
    return v


@jit
def composite_solve(m_b, inertia_b, f_ext_b, tau_ext_b, omega_b, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm):
    """Body accelerations (a_b, omegad_b) of body + arm for prescribed q_dd, solved exactly (spec 4).

    f_ext_b: every force on the rotorcraft body except gravity and the arm (thrust, drag, ground,
    external), B, N.
    tau_ext_b: every torque on the body about its CoM except the arm and omega x I omega, B, N m.
    inertia_b: diagonal (I_xx, I_yy, I_zz) of the body, kg m^2.
    Solves [[M I3, -[h]x], [[h]x, J_c]] (a_b, omegad_b) = (F_rest, tau_rest) by eliminating a_b:
    (J_c + [h]x^2 / M) omegad = tau_rest - h x F_rest / M (the inertia about the system CoM, SPD).
    """
    L1, L2, m1, m2 = arm[0], arm[1], arm[2], arm[3]
    r_c1, r_c2, r_tip, rd_c1, rd_c2, rd_tip, rdd_c1, rdd_c2, u1, u2 = kinematics(q1, q2, qd1, qd2, qdd1, qdd2, arm)
    M = m_b + m1 + m2
    e = E_AXIS_B
    # b_i = omega x (omega x r_ci) + 2 omega x rd_ci + rdd_ci
    b1 = add(add(cross(omega_b, cross(omega_b, r_c1)), scale(2.0, cross(omega_b, rd_c1))), rdd_c1)
    b2 = add(add(cross(omega_b, cross(omega_b, r_c2)), scale(2.0, cross(omega_b, rd_c2))), rdd_c2)
    F_rest = add(add(f_ext_b, f_env_b), sub(scale(M, g_b), add(scale(m1, b1), scale(m2, b2))))
    # link angular velocities and the inertial part of their angular accelerations
    sd1, sd2 = qd1, qd1 + qd2
    sdd1, sdd2 = qdd1, qdd1 + qdd2
    W1 = axpy(sd1, e, omega_b)
    W2 = axpy(sd2, e, omega_b)
    a1 = axpy(sdd1, e, cross(omega_b, scale(sd1, e)))
    a2 = axpy(sdd2, e, cross(omega_b, scale(sd2, e)))
    Ib_w = (inertia_b[0] * omega_b[0], inertia_b[1] * omega_b[1], inertia_b[2] * omega_b[2])
    tau_rest = sub(add(tau_ext_b, cross(r_tip, f_env_b)), cross(omega_b, Ib_w))
    tau_rest = sub(tau_rest, cross(r_c1, scale(m1, sub(b1, g_b))))
    tau_rest = sub(tau_rest, cross(r_c2, scale(m2, sub(b2, g_b))))
    tau_rest = sub(tau_rest, add(rod_inertia_apply(m1, L1, u1, a1), cross(W1, rod_inertia_apply(m1, L1, u1, W1))))
    tau_rest = sub(tau_rest, add(rod_inertia_apply(m2, L2, u2, a2), cross(W2, rod_inertia_apply(m2, L2, u2, W2))))
    # J_c = I_b + sum (I_ci + m_i ((r.r) I - r r^T)); S = J_c - ((h.h) I - h h^T) / M
    k1 = m1 * L1 * L1 / 12.0
    k2 = m2 * L2 * L2 / 12.0
    h = add(scale(m1, r_c1), scale(m2, r_c2))
    rr1, rr2, hh = dot(r_c1, r_c1), dot(r_c2, r_c2), dot(h, h) / M

    s00 = _s_entry(0, 0, inertia_b[0], k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M)
    s01 = _s_entry(0, 1, 0.0, k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M)
    s02 = _s_entry(0, 2, 0.0, k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M)
    s11 = _s_entry(1, 1, inertia_b[1], k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M)
    s12 = _s_entry(1, 2, 0.0, k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M)
    s22 = _s_entry(2, 2, inertia_b[2], k1, u1, k2, u2, m1, rr1, r_c1, m2, rr2, r_c2, hh, h, M)
    rhs = sub(tau_rest, scale(1.0 / M, cross(h, F_rest)))
    omegad = solve_sym3(s00, s01, s02, s11, s12, s22, rhs)
    a_b = scale(1.0 / M, add(F_rest, cross(h, omegad)))
    return a_b, omegad


# ----------------------------------------------------------------------------------------------------------
# General solve: some joints torque-driven (free mode, or a servo saturated at its torque limit).


@jit
def residual(
    a_b,
    omegad_b,
    qdd1,
    qdd2,
    m_b,
    inertia_b,
    f_ext_b,
    tau_ext_b,
    omega_b,
    g_b,
    q1,
    q2,
    qd1,
    qd2,
    f_env_b,
    arm,
):
    """Equation residuals of body + arm for trial accelerations (8 floats).

    Rows 0-2: m_b a_b - f_ext_b - m_b g_b - F_arm (N); rows 3-5: I_b omegad + omega x I_b omega - tau_ext_b
    - tau_arm (N m); rows 6-7: the joint torques the trial motion needs (N m). Affine in the accelerations.
    """
    F_arm, tau_arm, t1, t2 = newton_euler(omega_b, omegad_b, a_b, g_b, q1, q2, qd1, qd2, qdd1, qdd2, f_env_b, arm)
    Ib_w = (inertia_b[0] * omega_b[0], inertia_b[1] * omega_b[1], inertia_b[2] * omega_b[2])
    rF = sub(sub(scale(m_b, sub(a_b, g_b)), f_ext_b), F_arm)
    Ib_wd = (inertia_b[0] * omegad_b[0], inertia_b[1] * omegad_b[1], inertia_b[2] * omegad_b[2])
    rT = sub(sub(add(Ib_wd, cross(omega_b, Ib_w)), tau_ext_b), tau_arm)
    return (rF[0], rF[1], rF[2], rT[0], rT[1], rT[2], t1, t2)


@jit
def _res_into(out, acc, m_b, inertia_b, f_ext_b, tau_ext_b, omega_b, g_b, q1, q2, qd1, qd2, f_env_b, arm):
    r = residual(
        (acc[0], acc[1], acc[2]),
        (acc[3], acc[4], acc[5]),
        acc[6],
        acc[7],
        m_b,
        inertia_b,
        f_ext_b,
        tau_ext_b,
        omega_b,
        g_b,
        q1,
        q2,
        qd1,
        qd2,
        f_env_b,
        arm,
    )
    for i in range(8):
        out[i] = r[i]


@jit
def mixed_solve(
    m_b,
    inertia_b,
    f_ext_b,
    tau_ext_b,
    omega_b,
    g_b,
    q1,
    q2,
    qd1,
    qd2,
    f_env_b,
    arm,
    free1,
    free2,
    qdd1_or_tau1,
    qdd2_or_tau2,
):
    """Body and joint accelerations when joint i is torque-driven (free_i true: value = applied torque, N m)
    or acceleration-driven (value = q_dd, rad/s^2). Exact: the equations are affine in the accelerations,
    so the matrix is assembled column by column from `residual` and solved with partial pivoting.
    Returns (a_b, omegad_b, qdd1, qdd2).
    """
    base = np.zeros(8)
    tgt = np.zeros(8)
    if free1:
        tgt[6] = qdd1_or_tau1
    else:
        base[6] = qdd1_or_tau1
    if free2:
        tgt[7] = qdd2_or_tau2
    else:
        base[7] = qdd2_or_tau2
    idx = np.empty(8, dtype=np.int64)
    n = 0
    for i in range(6):
        idx[n] = i
        n += 1
    if free1:
        idx[n] = 6
        n += 1
    if free2:
        idx[n] = 7
        n += 1
    r0 = np.empty(8)
    _res_into(r0, base, m_b, inertia_b, f_ext_b, tau_ext_b, omega_b, g_b, q1, q2, qd1, qd2, f_env_b, arm)
    A = np.empty((n, n + 1))
    col = np.empty(8)
    trial = base.copy()
    for j in range(n):
        trial[idx[j]] += 1.0
        _res_into(col, trial, m_b, inertia_b, f_ext_b, tau_ext_b, omega_b, g_b, q1, q2, qd1, qd2, f_env_b, arm)
        trial[idx[j]] = base[idx[j]]
        for i in range(n):
            A[i, j] = col[idx[i]] - r0[idx[i]]
    for i in range(n):
        A[i, n] = tgt[idx[i]] - r0[idx[i]]
    # Gaussian elimination with partial pivoting on the augmented matrix
    for k in range(n):
        piv = k
        best = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > best:
                best = abs(A[i, k])
                piv = i
        if piv != k:
            for j in range(k, n + 1):
                tmp = A[k, j]
                A[k, j] = A[piv, j]
                A[piv, j] = tmp
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k, n + 1):
                A[i, j] -= f * A[k, j]
    sol = np.empty(n)
    for k in range(n - 1, -1, -1):
        s = A[k, n]
        for j in range(k + 1, n):
            s -= A[k, j] * sol[j]
        sol[k] = s / A[k, k]
    acc = base.copy()
    for j in range(n):
        acc[idx[j]] += sol[j]
    return (acc[0], acc[1], acc[2]), (acc[3], acc[4], acc[5]), acc[6], acc[7]


refresh_stale_caches(globals(), "arm")
