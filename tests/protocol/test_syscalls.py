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


def _send_later(sock: socket.socket, data: bytes, delay_s: float) -> threading.Thread:
    th = threading.Thread(target=lambda: (time.sleep(delay_s), sock.sendall(data)), daemon=True)
    th.start()
    return th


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
    a, b = pair
    buf = np.zeros(64, np.uint8)
    ws = sc.wait_state(LONG_S)
    th = _send_later(b, b"xyz", 0.02)
    assert sc.recv_or_poll(a.fileno(), buf, 0, ws) == 3  # poll_ms 0: only the spin can have waited
    th.join()
    assert bytes(buf[:3]) == b"xyz"
    assert ws[sc.W_SPIN] == 1


def test_a_wait_longer_than_the_spin_turns_spinning_off_and_a_short_one_back_on(pair):
    a, b = pair
    buf = np.zeros(64, np.uint8)
    ws = sc.wait_state(0.001)
    th = _send_later(b, b"late", 0.05)
    assert sc.recv_or_poll(a.fileno(), buf, 5000, ws) == 4  # spun 1 ms, then slept in poll until it came
    th.join()
    assert ws[sc.W_SPIN] == 0
    ws[sc.W_SPIN_NS] = int(LONG_S * 1e9)
    th = _send_later(b, b"soon", 0.02)
    assert sc.recv_or_poll(a.fileno(), buf, 5000, ws) == 4  # not spinning: poll, but the wait was short
    th.join()
    assert bytes(buf[:4]) == b"soon"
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
