"""The compiled loops' wait for a lockstep peer (protocol.syscalls.recv_or_poll), over a real socket pair."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from protocol import syscalls as sc

LONG_S = 10.0  # a spin longer than any wait here


@pytest.fixture
def pair():
    a, b = socket.socketpair()
    a.setblocking(False)
    yield a, b
    a.close()
    b.close()


def _wait_for_later(pair, ws, data: bytes, delay_s: float, poll_ms: int) -> int:
    """recv_or_poll on one end of the pair while a thread sends `data` from the other after delay_s;
    returns its count (and checks the bytes)."""
    a, b = pair
    buf = np.zeros(64, np.uint8)
    th = threading.Thread(target=lambda: (time.sleep(delay_s), b.sendall(data)), daemon=True)
    th.start()
    n = sc.recv_or_poll(a.fileno(), buf, poll_ms, ws)
    th.join()
    assert n <= 0 or bytes(buf[:n]) == data
    return n


def test_bytes_already_there_come_at_once_and_leave_the_spin_as_it_was(pair):
    a, b = pair
    buf = np.zeros(64, np.uint8)
    for spinning in (0, 1):
        ws = sc.wait_state()
        ws[sc.W_SPIN] = spinning
        b.sendall(b"abc")
        assert sc.recv_or_poll(a.fileno(), buf, 1000, ws) == 3
        assert bytes(buf[:3]) == b"abc"
        assert ws[sc.W_SPIN] == spinning


def test_a_spinning_wait_gets_the_bytes_that_come_within_the_spin(pair):
    ws = sc.wait_state(LONG_S)
    assert _wait_for_later(pair, ws, b"xyz", 0.02, 0) == 3  # poll_ms 0: only the spin can have waited
    assert ws[sc.W_SPIN] == 1


def test_a_wait_longer_than_the_spin_turns_spinning_off_and_a_short_one_back_on(pair):
    ws = sc.wait_state(0.001)
    assert _wait_for_later(pair, ws, b"late", 0.05, 5000) == 4  # spun 1 ms, then slept in poll until it came
    assert ws[sc.W_SPIN] == 0
    ws[sc.W_SPIN_NS] = int(LONG_S * 1e9)
    assert _wait_for_later(pair, ws, b"soon", 0.02, 5000) == 4  # not spinning: poll, but the wait was short
    assert ws[sc.W_SPIN] == 1


def test_nothing_within_the_poll_is_a_negative_count_and_a_closed_peer_zero(pair):
    a, b = pair
    buf = np.zeros(64, np.uint8)
    ws = sc.wait_state(0.001)
    t0 = time.monotonic()
    assert sc.recv_or_poll(a.fileno(), buf, 30, ws) < 0
    assert time.monotonic() - t0 >= 0.025
    assert ws[sc.W_SPIN] == 0
    b.close()
    for spinning in (0, 1):
        ws[sc.W_SPIN] = spinning
        assert sc.recv_or_poll(a.fileno(), buf, 1000, ws) == 0
