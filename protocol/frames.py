"""Frame conversions between the spec's frames and MAVLink's. The only module that converts.

Inside physics and control (paper-spec section 1):
    world W = NWU (x north, y west, z up), body B = FLU (x forward, y left, z up).
On the wire (MAVLink):
    local NED (x north, y east, z down), body FRD (x forward, y right, z down).

Both pairs differ by the same flip D = diag(1, -1, -1) (a rotation by pi about x), so
    vectors (positions, velocities, accelerations, rates, forces, torques): v_ned = D v_nwu, v_frd = D v_flu;
    rotations: R_ned_frd = D R_nwu_flu D;
    Euler ZYX angles: (phi, theta, psi)_ned = (phi, -theta, -psi);
    unit quaternions (w, x, y, z): q_ned_frd = (w, x, -y, -z).
D is its own inverse, so every function here is an involution and serves both directions.
All functions take and return plain tuples of floats (no numpy), for speed on the 1 kHz path.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def flip_vec3(v: Vec3 | list[float]) -> Vec3:
    """Map a vector between NWU and NED (or FLU and FRD): (x, y, z) -> (x, -y, -z). Units unchanged."""
    return (v[0], -v[1], -v[2])


nwu_to_ned = flip_vec3
ned_to_nwu = flip_vec3
flu_to_frd = flip_vec3
frd_to_flu = flip_vec3


def flip_vec3_partial(v) -> list:
    """flip_vec3 of a vector whose components may be unset (None, kept as None): an offboard setpoint's."""
    return [None if x is None else (x if k == 0 else -x) for k, x in enumerate(v)]


def flip_euler(e: Vec3 | list[float]) -> Vec3:
    """Map ZYX Euler angles (roll, pitch, yaw) in rad between the NWU/FLU and NED/FRD conventions."""
    return (e[0], -e[1], wrap_pi(-e[2]))


euler_nwu_to_ned = flip_euler
euler_ned_to_nwu = flip_euler


def flip_quat(q: Quat | list[float]) -> Quat:
    """Map a unit quaternion (w, x, y, z) of R_nwu_flu to R_ned_frd, or back."""
    return (q[0], q[1], -q[2], -q[3])


quat_nwu_to_ned = flip_quat
quat_ned_to_nwu = flip_quat


def wrap_pi(a_rad: float) -> float:
    """Wrap an angle in rad to (-pi, pi]; an angle already there is returned unchanged (to the bit)."""
    if -math.pi < a_rad <= math.pi:
        return a_rad
    w = math.fmod(a_rad + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def quat_to_euler(q: Quat | list[float]) -> Vec3:
    """ZYX Euler angles (roll, pitch, yaw) in rad of the rotation R = Rz(psi) Ry(theta) Rx(phi) given by q.

    Frame-agnostic: a quaternion of R_nwu_flu gives NWU angles, one of R_ned_frd gives NED angles.
    """
    w, x, y, z = q[0], q[1], q[2], q[3]
    sin_theta = 2.0 * (w * y - z * x)
    sin_theta = 1.0 if sin_theta > 1.0 else (-1.0 if sin_theta < -1.0 else sin_theta)
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(sin_theta)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (phi, theta, psi)


def euler_to_quat(e: Vec3 | list[float]) -> Quat:
    """Unit quaternion (w, x, y, z) of R = Rz(psi) Ry(theta) Rx(phi) for ZYX Euler angles in rad."""
    cr, sr = math.cos(0.5 * e[0]), math.sin(0.5 * e[0])
    cp, sp = math.cos(0.5 * e[1]), math.sin(0.5 * e[1])
    cy, sy = math.cos(0.5 * e[2]), math.sin(0.5 * e[2])
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_rot(q: Quat | list[float]) -> tuple[Vec3, Vec3, Vec3]:
    """Rotation matrix (rows) of a unit quaternion (w, x, y, z); maps body vectors into the world."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


# --- arrays (log analysis, views, exports): the same flip D on (n, 3) vectors and (n, 4) quaternions ---------
_D_VEC3 = (1.0, -1.0, -1.0)
_D_QUAT = (1.0, 1.0, -1.0, -1.0)


def flip_vec3_array(v):
    """`flip_vec3` on an (n, 3) numpy array (NED <-> NWU, FRD <-> FLU); returns a new float64 array."""
    import numpy as np  # noqa: PLC0415 - the 1 kHz tuple path above stays free of numpy

    return np.asarray(v, dtype=np.float64) * np.asarray(_D_VEC3)


def flip_quat_array(q):
    """`flip_quat` on an (n, 4) numpy array of (w, x, y, z) quaternions (R_ned_frd <-> R_nwu_flu)."""
    import numpy as np  # noqa: PLC0415

    return np.asarray(q, dtype=np.float64) * np.asarray(_D_QUAT)


def wrap_pi_array(a_rad):
    """`wrap_pi` element by element on a numpy array of angles in rad: each to (-pi, pi], an angle already
    there unchanged (to the bit); returns a new float64 array."""
    import numpy as np  # noqa: PLC0415

    a = np.asarray(a_rad, dtype=np.float64)
    w = np.fmod(a + np.pi, 2.0 * np.pi)
    w = np.where(w <= 0.0, w + 2.0 * np.pi, w) - np.pi
    return np.where((a > -np.pi) & (a <= np.pi), a, w)
