"""Disturbance observers (paper-spec section 7), one per axis.

Design-model axis M y_dd = u + g_n + d (M mass or inertia, u input, g_n known terms, d lumped disturbance):
    d_hat = L + K M y_dot,    L_dot = -K (u + g_n) - K d_hat    =>  d_hat_dot = K (d - d_hat).
Discretised at T_s: d_hat_k = L_k + K M y_dot_k is used at step k, then
    L_(k+1) = L_k + T_s (-K (u_k + g_n,k) - K d_hat_k);   L_0 = -K M y_dot_0 (so d_hat_0 = 0).
u must be the input actually applied (after the mixer's clipping); for x, y, z it is the applied thrust
along the measured attitude, F = u1 R(Phi_measured) e3, never the commanded (u1x, u1y, u1z).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.jitcache import njit, refresh_stale_caches


@njit
def dob_init(K: float, M: float, y_dot: float) -> float:
    """L_0 such that d_hat_0 = 0."""
    return -K * M * y_dot


@njit
def dob_estimate(L: float, K: float, M: float, y_dot: float) -> float:
    """d_hat_k = L_k + K M y_dot_k."""
    return L + K * M * y_dot


@njit
def dob_step(L: float, K: float, d_hat: float, u: float, g_n: float, Ts: float) -> float:
    """L_(k+1) from L_k, the estimate used at step k and the applied input and known terms of step k."""
    return L + Ts * (-K * (u + g_n) - K * d_hat)


@njit
def known_terms(
    m: float,
    Ix: float,
    Iy: float,
    Iz: float,
    kx: float,
    ky: float,
    kz: float,
    kphi: float,
    kth: float,
    kpsi: float,
    g: float,
    vx: float,
    vy: float,
    vz: float,
    phid: float,
    thd: float,
    psid: float,
) -> tuple[float, float, float, float, float, float]:
    """g_n of the six design-model axes (x, y, z in N; roll, pitch, yaw in N m)."""
    return (
        -kx * vx,
        -ky * vy,
        -kz * vz - m * g,
        thd * psid * (Iy - Iz) - kphi * phid,
        phid * psid * (Iz - Ix) - kth * thd,
        phid * thd * (Ix - Iy) - kpsi * psid,
    )


@dataclass(frozen=True, slots=True)
class DobGains:
    K: float  # 1/s
    M: float  # kg or kg m^2 of the axis
    Ts: float = 0.001  # s

    def __post_init__(self) -> None:
        if not (self.K >= 0.0 and self.M > 0.0 and self.Ts > 0.0 and self.K * self.Ts < 1.0):
            raise ValueError(f"observer gains need K >= 0, M > 0, K Ts < 1: {self}")


class DisturbanceObserver:
    """One axis. `update(y_dot)` gives the estimate to use this step; `feed(u, g_n)` then advances L with
    the applied input of the same step (the controller calls both, in that order, every tick)."""

    def __init__(self, gains: DobGains) -> None:
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        self.L = 0.0
        self.d_hat = 0.0
        self._init = False

    def update(self, y_dot: float) -> float:
        g = self.gains
        if not self._init:
            self.L = dob_init(g.K, g.M, y_dot)
            self._init = True
        self.d_hat = dob_estimate(self.L, g.K, g.M, y_dot)
        return self.d_hat

    def feed(self, u: float, g_n: float) -> None:
        g = self.gains
        self.L = dob_step(self.L, g.K, self.d_hat, u, g_n, g.Ts)


refresh_stale_caches(globals(), "dob")
