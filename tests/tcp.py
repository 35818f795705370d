"""TCP helpers for the tests of the compiled lockstep loops (loopback and socket pairs only)."""

from __future__ import annotations

import socket


class PairLink:
    """One end of a socket pair as a sim link: `peer_fd` / `count_io` for a compiled loop (protocol.syscalls),
    `send` for the Python side, and a `recv` that finds nothing."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        sock.setblocking(False)
        self.bytes_in = self.bytes_out = 0

    def peer_fd(self) -> int:
        return self.sock.fileno()

    def count_io(self, bytes_in: int, bytes_out: int) -> None:
        self.bytes_in += bytes_in
        self.bytes_out += bytes_out

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def recv(self, timeout_s: float) -> bytes:
        return b""


def assert_port_free(port: int) -> None:
    """Bind the loopback port once (a test that closed every listener leaves it free)."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))
    s.close()
