"""X-quad rotors (spec 3): speed limits, optional first-order lag, and omega^2 -> thrust and torques.

Rotor order and spin directions (stated once, here; seen from above, body FLU):
    1 rear-left  CW   at (-d/sqrt2, +d/sqrt2, 0)
    2 rear-right CCW  at (-d/sqrt2, -d/sqrt2, 0)
    3 front-right CW  at (+d/sqrt2, -d/sqrt2, 0)
    4 front-left  CCW at (+d/sqrt2, +d/sqrt2, 0)
Thrust T_i = c_f w_i^2 along +z_B; a CW rotor's drag torque pushes the body CCW (+z_B), magnitude c_M w_i^2.
(u1, u2, u3, u4) = M (w1^2, ..., w4^2) with a = (sqrt2/2) d c_f:
    M = [[c_f, c_f, c_f, c_f], [a, -a, -a, a], [a, a, -a, -a], [c_M, -c_M, c_M, -c_M]].
"""

from __future__ import annotations

from sitl.vec import jit, refresh_stale_caches

SPIN_DIRECTIONS = ("CW", "CCW", "CW", "CCW")  # rotors 1..4
S2 = (1.0, -1.0, -1.0, 1.0)  # roll row signs of M
S3 = (1.0, 1.0, -1.0, -1.0)  # pitch row signs of M
S4 = (1.0, -1.0, 1.0, -1.0)  # yaw row signs of M


@jit
def clip_speed(cmd_rad_s, omega_min_rad_s, omega_max_rad_s):
    """Commanded speed -> achievable speed, rad/s: a command <= 0 stops the rotor, else clip to [min, max]."""
    if not cmd_rad_s > 0.0:  # also catches NaN
        return 0.0
    if cmd_rad_s < omega_min_rad_s:
        return omega_min_rad_s
    if cmd_rad_s > omega_max_rad_s:
        return omega_max_rad_s
    return cmd_rad_s


@jit
def rotor_wrench(w1, w2, w3, w4, c_f, c_m, arm_length_m):
    """Rotor speeds (rad/s) -> (u1 total thrust N along +z_B, u2, u3, u4 torques about x_B, y_B, z_B, N m)."""
    s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    a = 0.7071067811865476 * arm_length_m * c_f
    u1 = c_f * (s1 + s2 + s3 + s4)
    u2 = a * (s1 - s2 - s3 + s4)
    u3 = a * (s1 + s2 - s3 - s4)
    u4 = c_m * (s1 - s2 + s3 - s4)
    return u1, u2, u3, u4


refresh_stale_caches(globals(), "rotors")
