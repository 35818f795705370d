"""libc's system calls for compiled loops (numba), declared as external functions by name.

numba links an external function by its symbol when the compiled (or cached) code loads, so the kernels
that call these can be cached, unlike ctypes function pointers, whose addresses are baked in. The loops
that use them (sitl.lockstep_kernel, flightstack.fast_loop) move a lockstep step's bytes themselves, on
the non-blocking socket that a protocol.links link owns (its `peer_fd()`), and report the bytes moved back
to it (`count_io`).
"""

from __future__ import annotations

import select
import socket
import time

import numpy as np
from numba import types

from protocol.wirekernel import njit

send = types.ExternalFunction("send", types.intp(types.int32, types.voidptr, types.uintp, types.int32))
recv = types.ExternalFunction("recv", types.intp(types.int32, types.voidptr, types.uintp, types.int32))
poll = types.ExternalFunction("poll", types.int32(types.voidptr, types.uint64, types.int32))
write = types.ExternalFunction("write", types.intp(types.int32, types.voidptr, types.uintp))
clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.voidptr))

# the platform's values, from the modules that know them (Python ignores SIGPIPE anyway where there is no
# MSG_NOSIGNAL: a send to a peer that has gone fails with EPIPE)
CLOCK_REALTIME = time.CLOCK_REALTIME
CLOCK_MONOTONIC = time.CLOCK_MONOTONIC
POLLIN = select.POLLIN
MSG_DONTWAIT = socket.MSG_DONTWAIT
MSG_NOSIGNAL = getattr(socket, "MSG_NOSIGNAL", 0)


@njit
def now_s(ts, clock):
    """The clock's time (s); ts: 2 int64 of scratch (struct timespec)."""
    clock_gettime(clock, ts.ctypes.data)
    return ts[0] + 1e-9 * ts[1]


@njit
def recv_or_poll(fd, buf, poll_ms, pfd):
    """recv into buf (non-blocking); when nothing is there, poll up to poll_ms and try once more. Returns
    the byte count, 0 when the peer closed, < 0 when nothing came (or an error: the caller's Python path
    then finds out which). pfd: one int64 of scratch (struct pollfd)."""
    got = recv(fd, buf.ctypes.data, buf.shape[0], MSG_DONTWAIT)
    if got < 0:
        p32 = pfd.view(np.int32)
        p16 = pfd.view(np.int16)
        p32[0] = fd
        p16[2] = POLLIN
        p16[3] = 0
        if poll(pfd.ctypes.data, 1, poll_ms) > 0:
            got = recv(fd, buf.ctypes.data, buf.shape[0], MSG_DONTWAIT)
    return got


@njit
def send_all_or_some(fd, buf, n):
    """One non-blocking send of buf[:n]; returns the bytes sent (0 on EAGAIN or an error)."""
    sent = send(fd, buf.ctypes.data, n, MSG_DONTWAIT | MSG_NOSIGNAL)
    return sent if sent > 0 else 0
