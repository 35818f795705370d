"""Small 3-vector helpers on float tuples for the compiled plant kernel (numba `njit`, cache on).

Tuples instead of numpy arrays: numba keeps them in registers (no allocation), and the same code runs as
plain Python under NUMBA_DISABLE_JIT=1. Frame-agnostic; the callers name the frames.
"""

from __future__ import annotations

import math

from protocol import frames
from protocol.jitcache import njit as jit
from protocol.jitcache import refresh_stale_caches

# The rotation of a unit quaternion, compiled from the one implementation in protocol/frames.py.
quat_to_rot = jit(frames.quat_to_rot)


@jit
def all_finite(x) -> bool:
    """Whether every element of the 1-D array x is finite (no NaN, no inf)."""
    for i in range(x.shape[0]):  # noqa: SIM110 - numba compiles this loop, not all() over a generator
        if not math.isfinite(x[i]):
            return False
    return True


@jit
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jit
def scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@jit
def axpy(s, a, b):
    """s * a + b."""
    return (s * a[0] + b[0], s * a[1] + b[1], s * a[2] + b[2])


@jit
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jit
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit
def matvec(m, v):
    """m v for a matrix given as a tuple of three row tuples."""
    return (dot(m[0], v), dot(m[1], v), dot(m[2], v))


@jit
def matTvec(m, v):
    """m^T v for a matrix given as a tuple of three row tuples."""
    return (
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    )


@jit
def solve_sym3(a00, a01, a02, a11, a12, a22, b):
    """Solve S x = b for a symmetric 3x3 S (upper triangle given) by cofactors."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    inv = 1.0 / det
    return (
        inv * (c00 * b[0] + c01 * b[1] + c02 * b[2]),
        inv * (c01 * b[0] + c11 * b[1] + c12 * b[2]),
        inv * (c02 * b[0] + c12 * b[1] + c22 * b[2]),
    )


refresh_stale_caches(globals(), "vec", extra=(quat_to_rot,))
