"""Joint PID (paper-spec section 9, Eq.21), one joint:
    alpha_d = k_p (q_d - q) + k_i int (q_d - q) dt + k_d (q_d_dot - q_dot)   [+ q_dd_d if feed-forward on]
clipped to +-qdd_max. Anti-windup by conditional integration: the integral does not grow while the
output is clipped and the error pushes further into the clip.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.jitcache import njit, refresh_stale_caches


@njit
def joint_pid_step(
    integ: float,
    q_d: float,
    qd_d: float,
    qdd_d: float,
    q: float,
    qd: float,
    kp: float,
    ki: float,
    kd: float,
    qdd_max: float,
    ff: float,
    Ts: float,
) -> tuple[float, float, int]:
    """(joint acceleration command rad/s^2, new integral rad s, 1 if clipped)."""
    e = q_d - q
    base = kp * e + kd * (qd_d - qd) + ff * qdd_d
    i_new = integ + Ts * e
    u = base + ki * i_new
    if (u > qdd_max and e > 0.0) or (u < -qdd_max and e < 0.0):
        i_new = integ
        u = base + ki * i_new
    clipped = 0
    if u > qdd_max:
        u = qdd_max
        clipped = 1
    elif u < -qdd_max:
        u = -qdd_max
        clipped = 1
    elif u != u:  # NaN
        u = 0.0
        clipped = 1
    return u, i_new, clipped


@dataclass(frozen=True, slots=True)
class JointPidGains:
    kp: float = 1200.0  # 1/s^2
    ki: float = 8000.0  # 1/s^3
    kd: float = 60.0  # 1/s
    qdd_max: float = 300.0  # rad/s^2
    feed_forward: bool = False
    Ts: float = 0.001  # s

    def __post_init__(self) -> None:
        if not (self.kp >= 0 and self.ki >= 0 and self.kd >= 0 and self.qdd_max > 0 and self.Ts > 0):
            raise ValueError(f"bad joint PID gains {self}")


class JointPid:
    def __init__(self, gains: JointPidGains) -> None:
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        self.integ = 0.0

    def update(self, q_d: float, qd_d: float, q: float, qd: float, qdd_d: float = 0.0) -> float:
        g = self.gains
        u, self.integ, _ = joint_pid_step(
            self.integ,
            q_d,
            qd_d,
            qdd_d,
            q,
            qd,
            g.kp,
            g.ki,
            g.kd,
            g.qdd_max,
            1.0 if g.feed_forward else 0.0,
            g.Ts,
        )
        return u


refresh_stale_caches(globals(), "joint_pid")
