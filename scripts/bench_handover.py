#!/usr/bin/env python3
"""How two Python processes in lockstep best hand over on this machine: blocking or busy-polling, one CPU or two.

Each round trip: process A sends a 475-byte frame over TCP on 127.0.0.1, B receives it, does `--work`
iterations of a Python loop, answers 190 bytes; A receives and does the same work. That is the shape of a
SITL step (simulator work, flight-stack work, two hand-overs). Placements:

    one CPU, blocking       both processes pinned to the same CPU, blocking recv (start_sitl.sh's placement)
    two CPUs, blocking      one process per CPU, blocking recv (the peer sleeps and must be woken)
    two CPUs, busy-polling  one process per CPU, non-blocking recv in a loop (the peer never sleeps)

Prints the median round trip (us) without work and with work, and the work's own time in one process.
Needs two CPUs for the two-CPU rows. Then the round trip without work as the compiled lockstep loops
(sitl.lockstep_kernel, flightstack.fast_loop) move a step's bytes, one CPU and two: one non-blocking send,
and protocol.syscalls.recv_or_poll's wait, which spins with sched_yield before it sleeps in poll.

    python scripts/bench_handover.py [--work 1000] [--trips 5000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from protocol import syscalls as sc  # noqa: E402
from protocol.wirekernel import njit  # noqa: E402

FRAME_BYTES, ANSWER_BYTES = 475, 190


def _work(n: int) -> int:
    s = 0
    for i in range(n):
        s += i
    return s


def _recv(sock: socket.socket, spin: bool, deadline: float) -> bytes:
    if not spin:
        return sock.recv(4096)
    while True:
        try:
            return sock.recv(4096)
        except BlockingIOError:
            if time.monotonic() > deadline:
                raise TimeoutError("peer silent") from None


def _pair(cpu_a: int | None, cpu_b: int | None, answer, ask) -> float:
    """A loopback TCP connection between this process (A, on cpu_a) and a forked one (B, on cpu_b; None:
    not pinned), TCP_NODELAY on both ends: B runs answer(socket), A returns ask(socket)."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    pid = os.fork()
    if pid == 0:  # B
        try:
            if cpu_b is not None:
                os.sched_setaffinity(0, {cpu_b})
            listener.settimeout(10.0)
            c, _ = listener.accept()
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            answer(c)
        finally:
            os._exit(0)
    listener.close()
    old = os.sched_getaffinity(0)
    try:
        if cpu_a is not None:
            os.sched_setaffinity(0, {cpu_a})
        with socket.create_connection(("127.0.0.1", port), timeout=10.0) as c:
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return ask(c)
    finally:
        os.sched_setaffinity(0, old)
        os.waitpid(pid, 0)


def round_trip_us(cpu_a: int | None, cpu_b: int | None, spin: bool, work: int, trips: int) -> float:
    """Mean wall time of one round trip (us), both sides doing `work` per trip; a CPU of None: not pinned."""
    deadline = time.monotonic() + 60.0

    def answer(c: socket.socket) -> None:
        if spin:
            c.setblocking(False)
        else:
            c.settimeout(10.0)
        data = b"a" * ANSWER_BYTES
        for _ in range(trips):
            if not _recv(c, spin, deadline):
                break
            _work(work)
            c.send(data)

    def ask(c: socket.socket) -> float:
        if spin:
            c.setblocking(False)
        frame = b"s" * FRAME_BYTES
        t0 = time.perf_counter()
        for _ in range(trips):
            c.send(frame)
            _recv(c, spin, deadline)
            _work(work)
        return time.perf_counter() - t0

    return 1e6 * _pair(cpu_a, cpu_b, answer, ask) / trips


@njit
def _trips(fd, n, out_n, first, ws):
    """n round trips on the non-blocking socket fd, as the compiled loops do them; `first`: this side
    sends first. Returns the trips whose receive got nothing (the peer gone or silent for 1 s)."""
    buf = np.zeros(4096, np.uint8)
    out = np.ones(out_n, np.uint8)
    for i in range(n):
        if first:
            sc.send_all_or_some(fd, out, out_n)
        if sc.recv_or_poll(fd, buf, 1000, ws) <= 0:
            return n - i
        if not first:
            sc.send_all_or_some(fd, out, out_n)
    return 0


def compiled_round_trip_us(cpu_a: int | None, cpu_b: int | None, trips: int) -> float:
    """Mean wall time (us) of one round trip (FRAME_BYTES one way, ANSWER_BYTES back, no work) the way the
    compiled lockstep loops move a step's bytes; a CPU of None: not pinned."""
    a, b = socket.socketpair()  # (only to compile the kernel before the fork, so both sides have it)
    a.setblocking(False)
    b.sendall(b"x")
    _trips(a.fileno(), 1, 1, False, sc.wait_state())
    a.close()
    b.close()

    def answer(c: socket.socket) -> None:
        c.setblocking(False)
        _trips(c.fileno(), trips, ANSWER_BYTES, False, sc.wait_state())

    def ask(c: socket.socket) -> float:
        c.setblocking(False)
        t0 = time.perf_counter()
        missed = _trips(c.fileno(), trips, FRAME_BYTES, True, sc.wait_state())
        if missed:
            raise RuntimeError(f"compiled round trips: the peer missed {missed} of {trips}")
        return time.perf_counter() - t0

    return 1e6 * _pair(cpu_a, cpu_b, answer, ask) / trips


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=int, default=1000, help="loop iterations of work per side per trip")
    ap.add_argument("--trips", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    rows = [("one CPU, blocking", cpus[0], cpus[0], False)]
    if len(cpus) > 1:
        rows += [("two CPUs, blocking", cpus[0], cpus[1], False), ("two CPUs, busy-polling", cpus[0], cpus[1], True)]
    else:
        print("one CPU available: the two-CPU rows are skipped", file=sys.stderr)
    res: dict[str, dict[int, list[float]]] = {r[0]: {0: [], args.work: []} for r in rows}
    compiled: dict[str, list[float]] = {r[0]: [] for r in rows if not r[3]}
    work_us = []
    for _ in range(args.repeat):  # interleaved, so that every row sees the same machine load
        for _ in range(200):  # warm up
            _work(args.work)
        t0 = time.perf_counter()
        for _ in range(args.trips):
            _work(args.work)
        work_us.append(1e6 * (time.perf_counter() - t0) / args.trips)
        for name, a, b, spin in rows:
            for w in (0, args.work):
                res[name][w].append(round_trip_us(a, b, spin, w, args.trips))
            if name in compiled:
                compiled[name].append(compiled_round_trip_us(a, b, args.trips))
    w_us = statistics.median(work_us)
    print(f"work: {args.work} loop iterations = {w_us:.1f} us in one process; median of {args.repeat}")
    print(f"  {'placement':26s} {'round trip, no work':>20s} {'with work on both sides':>24s} {'minus 2 x work':>15s}")
    for name, by_work in res.items():
        rt0, rtw = statistics.median(by_work[0]), statistics.median(by_work[args.work])
        print(f"  {name:26s} {rt0:17.1f} us {rtw:21.1f} us {rtw - 2 * w_us:12.1f} us")
    print(
        "  as the compiled lockstep loops move a step's bytes (send; spin with sched_yield up to "
        f"{1e6 * sc.SPIN_S:.0f} us, then poll):"
    )
    for name, rts in compiled.items():
        print(f"    {name.split(',')[0]:24s} {statistics.median(rts):17.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
