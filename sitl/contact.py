"""Point-on-plane contact (spec 5): unilateral spring-damper normal force, Coulomb friction with a stick ramp.

Used for the arm tip on the configured contact plane and for each landing-gear point on the ground.
For a plane through `point` with unit outward normal n (all in W):
    delta = n . (point - p),  delta_dot = -n . v
    F_n = max(0, k delta + b delta_dot) if delta > 0 else 0
    v_t = v - (n . v) n,  F_t = -mu F_n v_t / max(|v_t|, v_s)
    F = F_n n + F_t   (force of the environment on the point, W, N)
With n = +z_W this is exactly the spec: delta = z_p - z_tip, friction in x_W, y_W.
"""

from __future__ import annotations

import math

from sitl.vec import jit, refresh_stale_caches


@jit
def plane_contact(p_w_m, v_w_m_s, point_w_m, n_w, k_n_m, b_n_s_m, mu, v_stick_m_s):
    """Force of the plane on a point at p with velocity v (W). Returns (F_w_n 3-tuple, F_n N, in_contact)."""
    delta = n_w[0] * (point_w_m[0] - p_w_m[0]) + n_w[1] * (point_w_m[1] - p_w_m[1]) + n_w[2] * (point_w_m[2] - p_w_m[2])
    if not delta > 0.0:
        return (0.0, 0.0, 0.0), 0.0, False
    vn = n_w[0] * v_w_m_s[0] + n_w[1] * v_w_m_s[1] + n_w[2] * v_w_m_s[2]
    fn = k_n_m * delta - b_n_s_m * vn
    if fn < 0.0:
        fn = 0.0
    vtx = v_w_m_s[0] - vn * n_w[0]
    vty = v_w_m_s[1] - vn * n_w[1]
    vtz = v_w_m_s[2] - vn * n_w[2]
    vt = math.sqrt(vtx * vtx + vty * vty + vtz * vtz)
    c = mu * fn / (vt if vt > v_stick_m_s else v_stick_m_s)
    return (fn * n_w[0] - c * vtx, fn * n_w[1] - c * vty, fn * n_w[2] - c * vtz), fn, fn > 0.0


refresh_stale_caches(globals(), "contact")
