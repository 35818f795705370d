"""Fixed-step integrators of the plant: classic RK4 and semi-implicit (symplectic) Euler.

Inputs are held constant over the step (zero-order hold, spec 10). After each step the quaternion is
renormalised and, without a motor lag, the rotor speeds are set to the clipped command (so the state
shows the speeds that acted). Both work in place on preallocated arrays; the plant calls them once a step.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.dynamics import N_AUX, P_LAG, P_WMAX, P_WMIN, U_ROTOR, _eval
from sitl.rotors import clip_speed
from sitl.state import I_OMEGA, I_POS, I_Q, I_QD, I_QUAT, I_ROTOR, I_VEL, N_STATE
from sitl.vec import jit, refresh_stale_caches

METHOD_RK4 = 0
METHOD_EULER = 1


@jit
def _finish(x, u, p):
    n = math.sqrt(x[I_QUAT] ** 2 + x[I_QUAT + 1] ** 2 + x[I_QUAT + 2] ** 2 + x[I_QUAT + 3] ** 2)
    for i in range(4):
        x[I_QUAT + i] /= n
    if not p[P_LAG] > 0.0:
        for i in range(4):
            x[I_ROTOR + i] = clip_speed(u[U_ROTOR + i], p[P_WMIN], p[P_WMAX])


@jit
def rk4_step(t_s, dt_s, x, u, p, x_out, aux):
    """One classic RK4 step of length dt_s from (t_s, x) into x_out; aux gets the outputs at the start."""
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    scratch = np.empty(aux.shape[0])
    _eval(t_s, x, u, p, k1, aux)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * dt_s * k1[i]
    _eval(t_s + 0.5 * dt_s, tmp, u, p, k2, scratch)
    for i in range(n):
        tmp[i] = x[i] + 0.5 * dt_s * k2[i]
    _eval(t_s + 0.5 * dt_s, tmp, u, p, k3, scratch)
    for i in range(n):
        tmp[i] = x[i] + dt_s * k3[i]
    _eval(t_s + dt_s, tmp, u, p, k4, scratch)
    for i in range(n):
        x_out[i] = x[i] + dt_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    _finish(x_out, u, p)


@jit
def euler_step(t_s, dt_s, x, u, p, x_out, aux):
    """One semi-implicit Euler step: rates (v, omega, q_dot, rotor speeds) first, then the positions
    (p, quaternion, q) with the new rates. aux gets the outputs at the start of the step."""
    n = x.shape[0]
    k = np.empty(n)
    _eval(t_s, x, u, p, k, aux)
    for i in range(n):
        x_out[i] = x[i]
    for i in range(3):
        x_out[I_VEL + i] = x[I_VEL + i] + dt_s * k[I_VEL + i]
        x_out[I_OMEGA + i] = x[I_OMEGA + i] + dt_s * k[I_OMEGA + i]
    for i in range(2):
        x_out[I_QD + i] = x[I_QD + i] + dt_s * k[I_QD + i]
    for i in range(4):
        x_out[I_ROTOR + i] = x[I_ROTOR + i] + dt_s * k[I_ROTOR + i]
    for i in range(3):
        x_out[I_POS + i] = x[I_POS + i] + dt_s * x_out[I_VEL + i]
    for i in range(2):
        x_out[I_Q + i] = x[I_Q + i] + dt_s * x_out[I_QD + i]
    qw, qx, qy, qz = x[I_QUAT], x[I_QUAT + 1], x[I_QUAT + 2], x[I_QUAT + 3]
    wx, wy, wz = x_out[I_OMEGA], x_out[I_OMEGA + 1], x_out[I_OMEGA + 2]
    x_out[I_QUAT] = qw - 0.5 * dt_s * (qx * wx + qy * wy + qz * wz)
    x_out[I_QUAT + 1] = qx + 0.5 * dt_s * (qw * wx + qy * wz - qz * wy)
    x_out[I_QUAT + 2] = qy + 0.5 * dt_s * (qw * wy + qz * wx - qx * wz)
    x_out[I_QUAT + 3] = qz + 0.5 * dt_s * (qw * wz + qx * wy - qy * wx)
    _finish(x_out, u, p)


@jit
def integrate(t0_s, dt_s, n_steps, method, x, u, p):
    """n_steps fixed steps from (t0_s, x) with inputs u held; returns the final state (for tests, benches)."""
    a = x.copy()
    b = np.empty(N_STATE)
    aux = np.empty(N_AUX)
    for k in range(n_steps):
        t = t0_s + k * dt_s
        if method == METHOD_RK4:
            rk4_step(t, dt_s, a, u, p, b, aux)
        else:
            euler_step(t, dt_s, a, u, p, b, aux)
        a, b = b, a
    return a


refresh_stale_caches(globals(), "integrator")
