"""Admittance filter (paper-spec section 9, Eq.18): M_d dx_dd + D_d dx_dot + K_d dx = F_d - F_n.

dx is the offset of the tip target along x_A (down, toward the plane; positive presses harder).
Semi-implicit Euler at T_s:
    dx_dd_k = (F_d - F_n,k - D_d dx_dot_(k-1) - K_d dx_(k-1)) / M_d
    dx_dot_k = dx_dot_(k-1) + T_s dx_dd_k;   dx_k = dx_(k-1) + T_s dx_dot_k.
|dx| is limited to dx_max (not in the spec: an anti-windup bound that never binds in its scenarios).

A plane of any pose (design.md 3; not in the spec, whose plane is the floor): the offset goes along the unit
direction d_A in the arm's plane, (x_A down, y_A forward), into the surface: `push_direction_a`
gives it from the plane's outward normal n_W and the measured attitude, d_B = R^T (-n_W) with the spec's
R = Rz(psi) Ry(theta) Rx(phi) (section 1), d_A = (-d_B,z, d_B,x) normalised (the arm cannot push along y_B:
that component is dropped). The tip target is then P + dx d_A, its rate dx_dot d_A. n_W = (0, 0, 0) gives
d_A = (1, 0): the spec's offset along x_A, whatever the attitude.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.control.records import ADMITTANCE_GAINS
from protocol.jitcache import njit, refresh_stale_caches

AG = ADMITTANCE_GAINS.at


@njit
def admittance_step(
    dx: float,
    dx_dot: float,
    f_d: float,
    f_n: float,
    k: np.ndarray,
    Ts: float,
) -> tuple[float, float, int]:
    """New (dx m, dx_dot m/s) and 1 if the dx limit was hit, for force target f_d and measured normal force
    f_n (N); k: the gains (records.ADMITTANCE_GAINS), Ts: the step (s)."""
    Md = k[AG.Md]
    Dd = k[AG.Dd]
    Kd = k[AG.Kd]
    dx_max = k[AG.dx_max]
    dx_dd = (f_d - f_n - Dd * dx_dot - Kd * dx) / Md
    dx_dot = dx_dot + Ts * dx_dd
    dx = dx + Ts * dx_dot
    hit = 0
    if dx > dx_max:
        dx = dx_max
        dx_dot = min(dx_dot, 0.0)
        hit = 1
    elif dx < -dx_max:
        dx = -dx_max
        dx_dot = max(dx_dot, 0.0)
        hit = 1
    return dx, dx_dot, hit


@njit
def push_direction_a(n_x: float, n_y: float, n_z: float, phi: float, th: float, psi: float) -> tuple[float, float]:
    """Unit direction (x_A down, y_A forward) in arm frame A into a plane of outward unit normal n (world NWU)
    for the body attitude (phi, theta, psi) (rad, ZYX). (1, 0) for n = 0 (the spec's x_A), and where the
    normal lies along y_B (less than 1e-6 of it in the arm's plane: the arm cannot push there)."""
    if n_x == 0.0 and n_y == 0.0 and n_z == 0.0:
        return 1.0, 0.0
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(th)
    sth = math.sin(th)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    dx = -n_x
    dy = -n_y
    dz = -n_z
    db_x = cpsi * cth * dx + spsi * cth * dy - sth * dz
    db_z = (cpsi * sth * cphi + spsi * sphi) * dx + (spsi * sth * cphi - cpsi * sphi) * dy + cth * cphi * dz
    a_x = -db_z
    a_y = db_x
    r = math.sqrt(a_x * a_x + a_y * a_y)
    if r < 1e-6:
        return 1.0, 0.0
    return a_x / r, a_y / r


refresh_stale_caches(globals(), "admittance")
