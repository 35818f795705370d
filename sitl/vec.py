"""Small 3-vector helpers on float tuples for the compiled plant kernel (numba `njit`, cache on).

Tuples instead of numpy arrays: numba keeps them in registers (no allocation), and the same code runs as
plain Python under NUMBA_DISABLE_JIT=1. Frame-agnostic; the callers name the frames.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import pathlib

from numba import njit

from protocol import frames

log = logging.getLogger(__name__)

jit = njit(cache=True)

# Every source file whose code ends up inside the compiled plant kernel.
_ROOT = pathlib.Path(__file__).resolve().parent.parent
KERNEL_SOURCES = tuple(
    _ROOT / f
    for f in (
        "protocol/frames.py", "sitl/vec.py", "sitl/state.py", "sitl/rotors.py", "sitl/contact.py",
        "sitl/disturbances.py", "sitl/arm.py", "sitl/dynamics.py", "sitl/integrator.py",
    )
)  # fmt: skip


def refresh_stale_caches(namespace: dict, tag: str, extra: tuple = (), sources: tuple[str, ...] = ()) -> None:
    """Drop numba's on-disk cache of the jitted functions in `namespace` when any kernel source changed.

    numba invalidates a cached function only when its *own* file changes, not when a function it calls
    (in another file) or a constant it imports does. The kernel spans several files, so each kernel module
    calls this at the end of its import: a hash of all KERNEL_SOURCES is kept next to the cache; when it
    differs, every cache index of the module is emptied (numba then recompiles once and re-caches).
    `sources`: more files (relative to the repository) whose code the module's kernels also take in.
    """
    mod = namespace["__name__"]
    disps = [
        v
        for v in namespace.values()
        if hasattr(v, "_cache") and (getattr(v, "py_func", None) is not None and v.py_func.__module__ == mod)
    ]
    disps += [v for v in extra if hasattr(v, "_cache")]
    if not disps:
        return  # NUMBA_DISABLE_JIT=1: plain functions, nothing cached
    h = hashlib.sha256()
    for f in (*KERNEL_SOURCES, *(_ROOT / s for s in sources)):
        h.update(f.read_bytes())
    digest = h.hexdigest()
    try:
        cache_dir = pathlib.Path(disps[0]._cache.cache_path)
        stamp = cache_dir / f"{tag}.kernel-sources.sha256"
        if stamp.exists() and stamp.read_text().strip() == digest:
            return
        for d in disps:
            d._cache.flush()
        cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, stamp)
    except (OSError, AttributeError) as exc:  # read-only tree or another numba layout: just recompile
        log.debug("numba cache check for %s skipped: %s", tag, exc)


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
