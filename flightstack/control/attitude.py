"""Attitude NTSM torques (paper-spec section 6), nominal inertia I_hat and drag:

    u2 = I_x (phi_dd_c + nu_phi) + k_phi phi_dot - theta_dot psi_dot (I_y - I_z) - tau_hat_phi
    u3 = I_y (theta_dd_c + nu_theta) + k_theta theta_dot - phi_dot psi_dot (I_z - I_x) - tau_hat_theta
    u4 = I_z (psi_dd_d + nu_psi) + k_psi psi_dot - phi_dot theta_dot (I_x - I_y) - tau_hat_psi
The rates are the Euler rates W omega; e_psi is wrapped to (-pi, pi] by the caller (wrap_angle).
"""

from __future__ import annotations

import math

from protocol.jitcache import njit, refresh_stale_caches


@njit
def wrap_angle(a: float) -> float:
    """Wrap to (-pi, pi]."""
    w = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))  # in [-pi, pi)
    if w <= -math.pi:
        w = math.pi
    return w


@njit
def attitude_torques(
    Ix: float,
    Iy: float,
    Iz: float,
    kphi: float,
    kth: float,
    kpsi: float,
    phid: float,
    thd: float,
    psid: float,
    acc_phi: float,
    acc_th: float,
    acc_psi: float,
    tau_phi: float,
    tau_th: float,
    tau_psi: float,
) -> tuple[float, float, float]:
    """(u2, u3, u4) for the wanted Euler accelerations acc_* = reference_dd + nu and the estimates tau_*."""
    u2 = Ix * acc_phi + kphi * phid - thd * psid * (Iy - Iz) - tau_phi
    u3 = Iy * acc_th + kth * thd - phid * psid * (Iz - Ix) - tau_th
    u4 = Iz * acc_psi + kpsi * psid - phid * thd * (Ix - Iy) - tau_psi
    return u2, u3, u4


refresh_stale_caches(globals(), "attitude")
