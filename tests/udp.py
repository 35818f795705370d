"""UDP helpers for the test clients (loopback only).

A pymavlink client in a test reads in Python, often while the vehicle runs faster than real time in the same
process (tests/gcs/harness.py at speed 0) or beside a fuzzer: with the kernel's default receive buffer (about
200 KB, i.e. a few hundred datagrams of the vehicle's per-tick batches) the client's socket overflows and the
kernel drops datagrams, a COMMAND_ACK or a HEARTBEAT among them. That is the client's loss, not the vehicle's:
`big_receive_buffer` gives the client a 4 MB buffer (net.core.rmem_max here), and `udp_drops` reads what the
kernel dropped on a port anyway, so a test can tell the two apart.
"""

from __future__ import annotations

import contextlib
import pathlib
import socket

RCVBUF_BYTES = 4 * 1024 * 1024


def big_receive_buffer(conn) -> int:
    """Enlarge the receive buffer of a pymavlink UDP connection (its `port` socket); returns the size the kernel
    granted (0 when the connection has no socket)."""
    sock = getattr(conn, "port", None)
    if not isinstance(sock, socket.socket):
        return 0
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def udp_drops(port: int) -> int | None:
    """Datagrams the kernel dropped on the UDP socket(s) bound to 127.0.0.1:port or 0.0.0.0:port (receive
    buffer full), from /proc/net/udp; None where that file cannot be read or no such socket exists."""
    try:
        lines = pathlib.Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    total = None
    for ln in lines:
        f = ln.split()
        if len(f) > 12 and f[1].upper() in (f"0100007F:{port:04X}", f"00000000:{port:04X}"):
            total = (total or 0) + int(f[-1])
    return total


def local_port(conn) -> int | None:
    """The local port of a pymavlink UDP connection's socket."""
    sock = getattr(conn, "port", None)
    if not isinstance(sock, socket.socket):
        return None
    return sock.getsockname()[1]
