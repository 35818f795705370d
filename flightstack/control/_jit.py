"""The one numba entry point of the control laws.

`njit` compiles with `cache=True`; with NUMBA_DISABLE_JIT=1 every kernel runs as plain Python (same code).
Kernels are pure: float64 scalars and arrays in, tuples out or a caller-provided output array written.

numba invalidates a cached function only when its *own* file changes, not when a kernel it calls in another
file (or a constant of flightstack.control.layout) does. The compiled tick spans several files, so every
kernel module calls `refresh_stale_caches(globals(), tag)` at the end of its import: a hash of all
KERNEL_SOURCES is kept next to numba's cache, and when it differs the module's cache indexes are emptied
(numba recompiles once and caches again). Same scheme as sitl/vec.py.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pathlib

from numba import njit as _numba_njit

log = logging.getLogger(__name__)

_ROOT = pathlib.Path(__file__).resolve().parent.parent.parent
KERNEL_SOURCES = tuple(
    sorted((_ROOT / "flightstack" / "control").glob("*.py"))
    + [
        _ROOT / "flightstack" / "estimator.py",
        _ROOT / "flightstack" / "scheduler.py",
        _ROOT / "flightstack" / "scenarios.py",
        _ROOT / "protocol" / "frames.py",
        _ROOT / "flightstack" / "status.py",
        _ROOT / "flightstack" / "fast_tick.py",
        _ROOT / "flightstack" / "fast_loop.py",
        _ROOT / "protocol" / "syscalls.py",
        # the sensor and answer vector layouts (scheduler._vector_tick, fast_tick.answer_tick) and the framing
        _ROOT / "protocol" / "simlink.py",
        _ROOT / "protocol" / "fastcodec.py",
        _ROOT / "protocol" / "codec.py",
        _ROOT / "protocol" / "wirekernel.py",
        _ROOT / "protocol" / "dialect" / "aerial_manipulator.xml",
    ]
)


def njit(fn):
    return _numba_njit(cache=True, nogil=True)(fn)


def _digest() -> str:
    h = hashlib.sha256()
    for f in KERNEL_SOURCES:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def refresh_stale_caches(namespace: dict, tag: str, extra: tuple = ()) -> None:
    """Empty numba's on-disk cache of the jitted functions of a module when any kernel source changed."""
    mod = namespace["__name__"]
    disps = [
        v
        for v in namespace.values()
        if hasattr(v, "_cache") and getattr(v, "py_func", None) is not None and v.py_func.__module__ == mod
    ]
    disps += [v for v in extra if hasattr(v, "_cache")]
    if not disps:
        return  # NUMBA_DISABLE_JIT=1: plain functions, nothing cached
    try:
        digest = _digest()
        for cache_dir in {pathlib.Path(d._cache.cache_path) for d in disps}:
            stamp = cache_dir / f"fs-{tag}.kernel-sources.sha256"
            if stamp.exists() and stamp.read_text().strip() == digest:
                continue
            for d in disps:
                if pathlib.Path(d._cache.cache_path) == cache_dir:
                    d._cache.flush()
            cache_dir.mkdir(parents=True, exist_ok=True)
            tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(digest)
            os.replace(tmp, stamp)
    except (OSError, AttributeError) as exc:  # read-only tree or another numba layout: just recompile
        log.debug("numba cache check for %s skipped: %s", tag, exc)
