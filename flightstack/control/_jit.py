"""The one numba entry point of the control laws.

`njit` compiles with `cache=True`; with NUMBA_DISABLE_JIT=1 every kernel runs as plain Python (same code).
Kernels are pure: float64 scalars and arrays in, tuples out or a caller-provided output array written.
"""

from __future__ import annotations

from numba import njit as _numba_njit


def njit(fn):
    return _numba_njit(cache=True, nogil=True, fastmath=False)(fn)
