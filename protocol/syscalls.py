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

from protocol.jitcache import njit, refresh_stale_caches

send = types.ExternalFunction("send", types.intp(types.int32, types.voidptr, types.uintp, types.int32))
recv = types.ExternalFunction("recv", types.intp(types.int32, types.voidptr, types.uintp, types.int32))
poll = types.ExternalFunction("poll", types.int32(types.voidptr, types.uint64, types.int32))
write = types.ExternalFunction("write", types.intp(types.int32, types.voidptr, types.uintp))
sched_yield = types.ExternalFunction("sched_yield", types.int32())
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


# How long a wait spins (recv, yielding the CPU between tries) before it sleeps in poll (s). A lockstep
# peer answers within a step's work, tens of microseconds. Waking from poll costs more than that when the
# peer runs on another CPU (an idle CPU's wake-up), and a little more than a yield when both share one.
SPIN_S = 200e-6
W_SPIN, W_SPIN_NS = 1, 4  # wait-state slots: 1 while spinning pays; the spin's length (ns)


def wait_state(spin_s: float = SPIN_S) -> np.ndarray:
    """The state of recv_or_poll's waits on one link, kept by the link's loop from one compiled call to the
    next: [0] a struct pollfd (scratch), [W_SPIN] 1 while the waits are short enough to spin, [2:4] a
    struct timespec (scratch), [W_SPIN_NS] how long a wait spins (spin_s, in ns)."""
    w = np.zeros(5, np.int64)
    w[W_SPIN] = 1
    w[W_SPIN_NS] = round(spin_s * 1e9)
    return w


@njit
def recv_or_poll(fd, buf, poll_ms, ws):
    """recv into buf (non-blocking); when nothing is there, wait for it up to poll_ms and try once more.
    Returns the byte count, 0 when the peer closed, < 0 when nothing came (or an error: the caller's Python
    path then finds out which). ws: the loop's wait_state().

    The wait spins first, for the wait state's spin length, with a sched_yield between tries so that a
    peer on the same CPU runs; then it sleeps in poll. It spins only while waits are short: one that
    outlasts the spin turns spinning off until a wait ends within that length again, so that a peer gone
    quiet costs one spin, not one per wait. A loop whose peer paces its steps (a frame a millisecond, but
    now and then a few at once) sets the spin's length to 0 (flightstack.sim_link.SPIN_MIN_RATE)."""
    got = recv(fd, buf.ctypes.data, buf.shape[0], MSG_DONTWAIT)
    if got >= 0:
        return got
    ts = ws[2:4]
    spin_s = 1e-9 * ws[W_SPIN_NS]
    t0 = now_s(ts, CLOCK_MONOTONIC)
    if ws[W_SPIN]:
        while True:
            sched_yield()
            got = recv(fd, buf.ctypes.data, buf.shape[0], MSG_DONTWAIT)
            if got >= 0:
                return got
            if now_s(ts, CLOCK_MONOTONIC) - t0 > spin_s:
                break
        ws[W_SPIN] = 0
    p32 = ws[0:1].view(np.int32)
    p16 = ws[0:1].view(np.int16)
    p32[0] = fd
    p16[2] = POLLIN
    p16[3] = 0
    if poll(ws.ctypes.data, 1, poll_ms) > 0:
        got = recv(fd, buf.ctypes.data, buf.shape[0], MSG_DONTWAIT)
        if got >= 0 and now_s(ts, CLOCK_MONOTONIC) - t0 <= spin_s:
            ws[W_SPIN] = 1
    return got


@njit
def send_all_or_some(fd, buf, n):
    """One non-blocking send of buf[:n]; returns the bytes sent (0 on EAGAIN or an error)."""
    sent = send(fd, buf.ctypes.data, n, MSG_DONTWAIT | MSG_NOSIGNAL)
    return sent if sent > 0 else 0


refresh_stale_caches(globals(), "syscalls")
