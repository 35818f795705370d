"""Admittance filter (paper-spec section 9, Eq.18): M_d dx_dd + D_d dx_dot + K_d dx = F_d - F_n.

dx is the offset of the tip target along x_A (down, toward the plane; positive presses harder).
Semi-implicit Euler at T_s:
    dx_dd_k = (F_d - F_n,k - D_d dx_dot_(k-1) - K_d dx_(k-1)) / M_d
    dx_dot_k = dx_dot_(k-1) + T_s dx_dd_k;   dx_k = dx_(k-1) + T_s dx_dot_k.
|dx| is limited to dx_max (not in the spec: an anti-windup bound that never binds in its scenarios).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.jitcache import njit, refresh_stale_caches


@njit
def admittance_step(
    dx: float,
    dx_dot: float,
    f_d: float,
    f_n: float,
    Md: float,
    Dd: float,
    Kd: float,
    dx_max: float,
    Ts: float,
) -> tuple[float, float, int]:
    """New (dx, dx_dot) and 1 if the dx limit was hit."""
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


@dataclass(frozen=True, slots=True)
class AdmittanceGains:
    Md: float = 1.0  # kg
    Dd: float = 50.0  # N s/m
    Kd: float = 0.0  # N/m
    dx_max: float = 0.2  # m
    Ts: float = 0.001  # s

    def __post_init__(self) -> None:
        if not (self.Md > 0 and self.Dd >= 0 and self.Kd >= 0 and self.dx_max >= 0 and self.Ts > 0):
            raise ValueError(f"bad admittance gains {self}")


class Admittance:
    def __init__(self, gains: AdmittanceGains) -> None:
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        self.dx = 0.0
        self.dx_dot = 0.0

    def update(self, f_d: float, f_n: float) -> tuple[float, float]:
        """(dx m, dx_dot m/s) after one step with force target f_d and measured normal force f_n (N)."""
        g = self.gains
        self.dx, self.dx_dot, _ = admittance_step(self.dx, self.dx_dot, f_d, f_n, g.Md, g.Dd, g.Kd, g.dx_max, g.Ts)
        return self.dx, self.dx_dot


refresh_stale_caches(globals(), "admittance")
