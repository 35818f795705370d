"""Non-singular terminal sliding mode (paper-spec section 6), one axis.

For e = r - y, e_dot = r_dot - y_dot:
    s  = e + beta sig(e_dot)^alpha                              (sig(a)^p = |a|^p sign(a))
    nu = (sig(e_dot)^(2 - alpha) + lambda s + eta sig_Phi(s)^gamma) / (alpha beta)
    sig_Phi(s)^gamma = |s|^gamma sign(s) for |s| > Phi, Phi^(gamma - 1) s inside the boundary layer.
The plant acceleration to produce is y_dd = r_dd + nu. 2 - alpha > 0, so nu is finite and continuous at
e_dot = 0 (the non-singular property); with the boundary layer it is also Lipschitz in s at s = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.jitcache import njit, refresh_stale_caches


@njit
def sig_pow(a: float, p: float) -> float:
    """|a|^p sign(a) (0 at a = 0)."""
    if a > 0.0:
        return a**p
    if a < 0.0:
        return -((-a) ** p)
    return 0.0


@njit
def ntsm_law(
    e: float, e_dot: float, alpha: float, beta: float, gamma: float, lam: float, eta: float, phi_bl: float
) -> tuple[float, float]:
    """Sliding surface s and the acceleration term nu of one axis."""
    s = e + beta * sig_pow(e_dot, alpha)
    if abs(s) > phi_bl:
        sg = sig_pow(s, gamma)
    else:
        sg = phi_bl ** (gamma - 1.0) * s
    nu = (sig_pow(e_dot, 2.0 - alpha) + lam * s + eta * sg) / (alpha * beta)
    return s, nu


@dataclass(frozen=True, slots=True)
class NtsmGains:
    """Gains of one axis: 1 < alpha < 2, beta > 0, 0 < gamma < 1, lambda, eta >= 0, boundary layer Phi > 0
    (m or rad, as the axis)."""

    alpha: float
    beta: float
    gamma: float
    lam: float
    eta: float
    phi_bl: float

    def __post_init__(self) -> None:
        if not (1.0 < self.alpha < 2.0 and self.beta > 0.0 and 0.0 < self.gamma < 1.0):
            raise ValueError(f"NTSM gains outside 1<alpha<2, beta>0, 0<gamma<1: {self}")
        if not (self.lam >= 0.0 and self.eta >= 0.0 and self.phi_bl > 0.0):
            raise ValueError(f"NTSM gains need lambda, eta >= 0 and Phi > 0: {self}")
        for v in (self.alpha, self.beta, self.gamma, self.lam, self.eta, self.phi_bl):
            if not math.isfinite(v):
                raise ValueError(f"NTSM gains not finite: {self}")


class NtsmAxis:
    """Stateless NTSM law of one axis (the class exists for a uniform control-law interface)."""

    def __init__(self, gains: NtsmGains) -> None:
        self.gains = gains

    def reset(self) -> None:
        pass

    def update(self, e: float, e_dot: float) -> tuple[float, float]:
        """(s, nu) for error e and error rate e_dot (units of the axis)."""
        g = self.gains
        return ntsm_law(e, e_dot, g.alpha, g.beta, g.gamma, g.lam, g.eta, g.phi_bl)


refresh_stale_caches(globals(), "ntsm")
