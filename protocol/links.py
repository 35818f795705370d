"""Byte links opened from pymavlink-style URL strings (design.md section 1).

    tcpin:HOST:PORT       TCP server: listens, serves one peer at a time (TCP_NODELAY); sitl's sim link
    tcp:HOST:PORT         TCP client (TCP_NODELAY); `connect_timeout_s` retries until the server is up
    udpin:HOST:PORT       UDP bound to HOST:PORT; remembers the peers that sent to it (the 16 most recent),
                          send() goes to all of them
    udpout:HOST:PORT      UDP toward HOST:PORT, from an optional fixed local port
                          (`source_port=` argument or `?source_port=N`; e.g. the GCS link from 18570+instance)
    zenoh:PREFIX[?connect=EP[,EP]&listen=EP[,EP]&role=sim|fs]
                          zenoh pub/sub of raw MAVLink bytes: the `sim` (server, the default) side publishes
                          on PREFIX/out and subscribes to PREFIX/in, the `fs` (client) side the other way round
                          (on the GCS link the vehicle is the server). Sessions always run with multicast
                          scouting off. Without named endpoints they use only loopback: the first session on
                          the machine listens on tcp/127.0.0.1:7447 (`zenoh_port=`), later ones listen on an
                          ephemeral loopback port and connect to it (gossip then links them all). Links of one
                          process with the same endpoints share one session.

Every link has the same small interface (`Link`):
    send(data: bytes) -> None         raw MAVLink bytes (one or several frames)
    recv(timeout_s: float | None) -> bytes
                                       what arrived (may hold several frames or part of one); b"" on
                                       timeout; raises LinkClosed when the peer of a stream link closed it
    fileno() -> int | None             a descriptor that becomes readable when recv() can make progress
    close() -> None
    peer_connected: bool               a peer to talk to is known (TCP connected, UDP peer seen/target set,
                                       zenoh subscriber matched)
    url: str, stats() -> dict

Errors: LinkError (bad URL, port in use, cannot connect); LinkClosed(LinkError) (peer closed a stream, or
the link was closed here).
Nothing here busy-waits: waits are poll() on the socket or a condition variable, and every buffer is bounded.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import json
import logging
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable
from urllib.parse import parse_qs

from protocol import ids

log = logging.getLogger(__name__)

__all__ = [
    "Link",
    "LinkError",
    "LinkClosed",
    "open_link",
    "parse_url",
    "canonical_url",
    "TcpServerLink",
    "TcpClientLink",
    "UdpInLink",
    "UdpOutLink",
    "ZenohLink",
    "zenoh_config",
    "ZENOH_DEFAULT_PORT",
]

RECV_CHUNK = 65536  # bytes read per recv() call at most
ZENOH_DEFAULT_PORT = ids.ZENOH_PORT
ZENOH_QUEUE_SAMPLES = 4096  # samples held at most before the oldest are dropped (counted)
MAX_UDP_PEERS = 16

PeerCallback = Callable[[str, object], None]  # (event "connected" | "disconnected", peer address)


class LinkError(Exception):
    """A link cannot be opened or used: bad URL, port in use, cannot connect, send failed."""


class LinkClosed(LinkError):  # noqa: N818 - the name of the contract
    """The peer closed a stream link (TCP)."""


@runtime_checkable
class Link(Protocol):
    url: str

    @property
    def peer_connected(self) -> bool: ...

    def send(self, data: bytes) -> None: ...

    def recv(self, timeout_s: float | None) -> bytes: ...

    def fileno(self) -> int | None: ...

    def close(self) -> None: ...

    def stats(self) -> dict: ...


# --- URL parsing -----------------------------------------------------------------------------------------

SCHEMES = ("tcpin", "tcp", "udpin", "udpout", "zenoh")


# Spellings other tools use, and what they mean here (pymavlink/MAVProxy: `udp:` listens, `tcp:` connects;
# MAVSDK: `udp://` listens, `udpin://`, `udpout://`, `tcp://` and `tcpout://` connect, `tcpin://` serves).
SCHEME_ALIASES = {"udp": "udpin", "tcpout": "tcp"}
_LISTENING = ("udpin", "tcpin")


def canonical_url(url: str) -> str:
    """The canonical spelling (scheme:HOST:PORT[?opts]) of a link URL as pymavlink, MAVProxy or MAVSDK users
    write it: `udp:H:P` and `udp://H:P` (listen) -> `udpin:H:P`; `udpin://H:P`, `udpout://H:P`, `tcp://H:P`,
    `tcpout:H:P`, `tcpin://H:P` -> the same without `//`; a listening URL without a host (`udp://:14540`,
    `udpin::14540`) listens on 0.0.0.0; a bare `HOST:PORT` or `:PORT` listens (pymavlink's default).
    LinkError (saying what is accepted) for anything else: serial ports, `udpbcast:`, a missing port."""
    u = url.strip()
    head, sep, query = u.partition("?")
    scheme, has_colon, rest = head.partition(":")
    if not has_colon:
        raise LinkError(f"bad link URL {url!r}: {_ACCEPTED}")
    if scheme.isdigit() or scheme == "" or "." in scheme or scheme == "localhost":  # HOST:PORT, :PORT
        scheme, rest = "udpin", head
    scheme = scheme.lower()
    if scheme in ("serial", "udpbcast", "mcast") or scheme.startswith("/dev") or head.startswith("/dev"):
        raise LinkError(f"bad link URL {url!r}: {scheme or 'serial'} links are not supported here; {_ACCEPTED}")
    scheme = SCHEME_ALIASES.get(scheme, scheme)
    if scheme not in SCHEMES:
        raise LinkError(f"bad link URL {url!r}: unknown scheme {scheme + ':'!r}; {_ACCEPTED}")
    if scheme == "zenoh":
        return url.strip()
    if rest.startswith("//"):
        rest = rest[2:]
    rest = rest.rstrip("/")
    host, hsep, port = rest.rpartition(":")
    if not hsep or not port:
        raise LinkError(f"bad link URL {url!r}: expected {scheme}:HOST:PORT; {_ACCEPTED}")
    if not host:
        if scheme not in _LISTENING:
            raise LinkError(f"bad link URL {url!r}: {scheme} needs the host to reach, e.g. {scheme}:127.0.0.1:{port}")
        host = "0.0.0.0"
    return f"{scheme}:{host}:{port}" + (sep + query if sep else "")


_ACCEPTED = (
    "accepted: udpin:HOST:PORT (listen; also udp:, udp://, udpin://, HOST:PORT), udpout:HOST:PORT (also "
    "udpout://), tcp:HOST:PORT (connect; also tcp://, tcpout:), tcpin:HOST:PORT (serve), zenoh:PREFIX"
)


def parse_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split 'scheme:rest?k=v&k2=v2' into (scheme, rest, options), after canonical_url. LinkError on an
    unknown scheme or spelling."""
    url = canonical_url(url)
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in SCHEMES:
        raise LinkError(f"bad link URL {url!r}: expected one of {', '.join(s + ':' for s in SCHEMES)}")
    rest, _, query = rest.partition("?")
    opts = {k: ",".join(v) for k, v in parse_qs(query, keep_blank_values=True).items()}
    return scheme, rest, opts


def _host_port(url: str, rest: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"bad link URL {url!r}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise LinkError(f"bad link URL {url!r}: port {port!r} is not a number") from None
    if not 0 <= p <= 65535:
        raise LinkError(f"bad link URL {url!r}: port {p} out of range")
    return host.strip("[]"), p


def _bind_error(exc: OSError, what: str, host: str, port: int) -> LinkError:
    if exc.errno == errno.EADDRINUSE:
        return LinkError(f"{what}: port {port} on {host} is already in use (another instance running?)")
    if exc.errno == errno.EADDRNOTAVAIL:
        return LinkError(f"{what}: address {host} is not available on this machine")
    return LinkError(f"{what}: cannot bind {host}:{port}: {exc}")


def _timeout_ms(timeout_s: float | None) -> int | None:
    if timeout_s is None:
        return None
    return max(0, int(timeout_s * 1000.0 + 0.999))


# --- TCP -------------------------------------------------------------------------------------------------


class _StreamMixin:
    """Send/recv on a connected non-blocking TCP socket."""

    url: str
    send_timeout_s: float
    bytes_in: int
    bytes_out: int

    def _sock_recv(self, sock: socket.socket, poller: select.poll, timeout_s: float | None) -> bytes:
        try:
            data = sock.recv(RECV_CHUNK)
        except BlockingIOError:
            if not poller.poll(_timeout_ms(timeout_s)):
                return b""
            try:
                data = sock.recv(RECV_CHUNK)
            except BlockingIOError:
                return b""
            except OSError as exc:
                self._lost(f"receive failed: {exc}")
        except OSError as exc:
            self._lost(f"receive failed: {exc}")
        if not data:
            self._lost("peer closed the connection")
        self.bytes_in += len(data)
        return data

    def _sock_send(self, sock: socket.socket, data: bytes) -> None:
        view = memoryview(data)
        deadline = None
        while view:
            try:
                n = sock.send(view)
            except BlockingIOError:
                now = time.monotonic()
                if deadline is None:
                    deadline = now + self.send_timeout_s
                if now >= deadline:
                    raise LinkError(
                        f"{self.url}: send stalled for {self.send_timeout_s} s (peer not reading)"
                    ) from None
                p = select.poll()
                p.register(sock, select.POLLOUT)
                p.poll(_timeout_ms(deadline - now))
                continue
            except OSError as exc:  # EPIPE, ECONNRESET
                self._lost(f"send failed: {exc}")
            self.bytes_out += n
            view = view[n:]

    def count_io(self, bytes_in: int, bytes_out: int) -> None:
        """Bytes a compiled caller moved on the link's `peer_fd()` itself (protocol.syscalls)."""
        self.bytes_in += bytes_in
        self.bytes_out += bytes_out

    def _lost(self, why: str):  # pragma: no cover - overridden
        raise LinkClosed(f"{self.url}: {why}")


def _tune(sock: socket.socket) -> None:
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.setblocking(False)


class TcpServerLink(_StreamMixin):
    """`tcpin:HOST:PORT`: listens and serves one peer at a time; later connection attempts while a peer is
    connected are accepted and closed at once (logged). recv() accepts a waiting peer when there is none."""

    def __init__(
        self,
        url: str,
        host: str,
        port: int,
        *,
        on_peer: PeerCallback | None = None,
        send_timeout_s: float = 2.0,
    ) -> None:
        self.url = url
        self.send_timeout_s = send_timeout_s
        self.on_peer = on_peer
        self.bytes_in = self.bytes_out = 0
        self.peers_accepted = 0
        self.peers_refused = 0
        self._peer: socket.socket | None = None
        self._peer_addr = None
        self._peer_poll: select.poll | None = None
        self._closed = False
        ls = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
        try:
            # SO_REUSEADDR lets a restart bind while old connections sit in TIME_WAIT; on Linux it does not
            # let two listeners share a port, so a running instance still gives EADDRINUSE.
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((host, port))
            ls.listen(4)
        except OSError as exc:
            ls.close()
            raise _bind_error(exc, url, host, port) from None
        ls.setblocking(False)
        self._listener = ls
        self.address = ls.getsockname()[:2]
        self._listen_poll = select.poll()
        self._listen_poll.register(ls, select.POLLIN)
        log.info("%s: listening on %s:%d", url, *self.address)

    @property
    def port(self) -> int:
        return self.address[1]

    @property
    def peer_connected(self) -> bool:
        return self._peer is not None

    @property
    def peer_address(self):
        return self._peer_addr

    def _accept(self) -> bool:
        try:
            sock, addr = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return False
        except OSError as exc:
            log.warning("%s: accept failed: %s", self.url, exc)
            return False
        if self._peer is not None:
            self.peers_refused += 1
            log.warning("%s: refused %s: already serving %s", self.url, addr, self._peer_addr)
            sock.close()
            return False
        _tune(sock)
        self._peer, self._peer_addr = sock, addr
        self._peer_poll = select.poll()  # the peer's data, or another peer knocking (to be refused)
        self._peer_poll.register(sock, select.POLLIN)
        self._peer_poll.register(self._listener, select.POLLIN)
        self.peers_accepted += 1
        log.info("%s: peer %s:%d connected", self.url, addr[0], addr[1])
        if self.on_peer is not None:
            self.on_peer("connected", addr)
        return True

    def wait_for_peer(self, timeout_s: float | None) -> bool:
        """Block until a peer is connected (True) or the timeout passes (False)."""
        if self._peer is not None:
            return True
        if self._closed:
            raise LinkClosed(f"{self.url}: link closed")
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            if self._listen_poll.poll(_timeout_ms(remaining)) and self._accept():
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return False

    def _drop_peer(self) -> None:
        if self._peer is not None:
            addr = self._peer_addr
            with contextlib.suppress(OSError):
                self._peer.close()
            self._peer = self._peer_poll = None
            log.info("%s: peer %s disconnected", self.url, addr)
            if self.on_peer is not None:
                self.on_peer("disconnected", addr)

    def _lost(self, why: str):
        addr = self._peer_addr
        self._drop_peer()
        raise LinkClosed(f"{self.url}: peer {addr}: {why}")

    def recv(self, timeout_s: float | None) -> bytes:
        if self._peer is None:
            t0 = time.monotonic()
            if not self.wait_for_peer(timeout_s):
                return b""
            if timeout_s is not None:
                timeout_s = max(0.0, timeout_s - (time.monotonic() - t0))
        sock = self._peer
        try:
            data = sock.recv(RECV_CHUNK)  # the hot path: data already there, one system call
        except BlockingIOError:
            data = self._wait_readable(sock, timeout_s)
            if data is None:
                return b""
        except OSError as exc:
            self._lost(f"receive failed: {exc}")
        if not data:
            self._lost("peer closed the connection")
        self.bytes_in += len(data)
        return data

    def _wait_readable(self, sock: socket.socket, timeout_s: float | None) -> bytes | None:
        """Wait for the peer's data, refusing other peers that knock meanwhile; None on timeout."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        listener_fd = self._listener.fileno()
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            events = self._peer_poll.poll(_timeout_ms(remaining))
            if not events:
                return None
            peer_ready = False
            for fd, _ev in events:
                if fd == listener_fd:
                    self._accept()  # refuses: a peer is connected
                else:
                    peer_ready = True
            if peer_ready:
                try:
                    return sock.recv(RECV_CHUNK)
                except BlockingIOError:
                    return None
                except OSError as exc:
                    self._lost(f"receive failed: {exc}")
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def send(self, data: bytes) -> None:
        """Send to the connected peer; without a peer the data is dropped (nobody to tell)."""
        if self._peer is None:
            if self._closed:
                raise LinkClosed(f"{self.url}: link closed")
            return
        self._sock_send(self._peer, data)

    def fileno(self) -> int | None:
        """The peer's socket while connected, else the listening socket (readable: a peer is waiting)."""
        return (self._peer or self._listener).fileno()

    def peer_fd(self) -> int | None:
        """The connected peer's socket (non-blocking), for a compiled caller that does its own `send` and
        `recv` on it and reports the bytes with `count_io`; None without a peer."""
        return None if self._peer is None else self._peer.fileno()

    def disconnect_peer(self) -> None:
        """Close the current peer's connection (the listener stays open)."""
        self._drop_peer()

    def close(self) -> None:
        self._closed = True
        self._drop_peer()
        with contextlib.suppress(OSError):
            self._listener.close()

    def stats(self) -> dict:
        return {
            "bytes_in": self.bytes_in,
            "bytes_out": self.bytes_out,
            "peers_accepted": self.peers_accepted,
            "peers_refused": self.peers_refused,
        }


class TcpClientLink(_StreamMixin):
    """`tcp:HOST:PORT`: a TCP client; connects at construction, retrying for connect_timeout_s."""

    def __init__(
        self,
        url: str,
        host: str,
        port: int,
        *,
        connect_timeout_s: float = 0.0,
        retry_interval_s: float = 0.05,
        send_timeout_s: float = 2.0,
        on_peer: PeerCallback | None = None,
        cancel: threading.Event | None = None,
    ) -> None:
        self.url = url
        self.send_timeout_s = send_timeout_s
        self.on_peer = on_peer
        self.bytes_in = self.bytes_out = 0
        self.address = (host, port)
        self._sock = connect_with_retry(
            host, port, timeout_s=connect_timeout_s, retry_interval_s=retry_interval_s, cancel=cancel,
            what=url,
        )  # fmt: skip
        _tune(self._sock)
        self._poll = select.poll()
        self._poll.register(self._sock, select.POLLIN)
        self._connected = True
        log.info("%s: connected to %s:%d", url, host, port)
        if on_peer is not None:
            on_peer("connected", self.address)

    @property
    def peer_connected(self) -> bool:
        return self._connected

    def _lost(self, why: str):
        if self._connected:
            self._connected = False
            log.info("%s: %s", self.url, why)
            if self.on_peer is not None:
                self.on_peer("disconnected", self.address)
        raise LinkClosed(f"{self.url}: {why}")

    def recv(self, timeout_s: float | None) -> bytes:
        if not self._connected:
            raise LinkClosed(f"{self.url}: not connected")
        return self._sock_recv(self._sock, self._poll, timeout_s)

    def send(self, data: bytes) -> None:
        if not self._connected:
            raise LinkClosed(f"{self.url}: not connected")
        self._sock_send(self._sock, data)

    def fileno(self) -> int | None:
        return self._sock.fileno()

    def peer_fd(self) -> int | None:
        """The connected socket (non-blocking), for a compiled caller that does its own `send` and `recv`
        on it and reports the bytes with `count_io`; None when not connected."""
        return self._sock.fileno() if self._connected else None

    def close(self) -> None:
        self._connected = False
        with contextlib.suppress(OSError):
            self._sock.close()

    def stats(self) -> dict:
        return {"bytes_in": self.bytes_in, "bytes_out": self.bytes_out}


def connect_with_retry(
    host: str,
    port: int,
    *,
    timeout_s: float = 0.0,
    retry_interval_s: float = 0.05,
    max_interval_s: float = 0.5,
    cancel: threading.Event | None = None,
    what: str = "",
) -> socket.socket:
    """A connected (blocking) TCP socket to host:port. Retries refused/unreachable connects, with a
    growing pause, until timeout_s has passed (0: one attempt) or `cancel` is set; then LinkError."""
    deadline = time.monotonic() + timeout_s
    interval = retry_interval_s
    attempts = 0
    while True:
        attempts += 1
        try:
            remaining = max(0.1, deadline - time.monotonic())
            sock = socket.create_connection((host, port), timeout=min(remaining, 5.0))
            sock.settimeout(None)
            return sock
        except OSError as exc:
            last = exc
        now = time.monotonic()
        if now >= deadline or (cancel is not None and cancel.is_set()):
            raise LinkError(
                f"{what or 'tcp'}: cannot connect to {host}:{port} after {attempts} attempt(s): {last}"
            ) from None
        pause = min(interval, deadline - now)
        if cancel is not None:
            cancel.wait(pause)
        else:
            time.sleep(pause)
        interval = min(interval * 2.0, max_interval_s)


# --- UDP -------------------------------------------------------------------------------------------------


class _UdpBase:
    url: str

    def _init_udp(self, family: int) -> None:
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._poll = select.poll()
        self._poll.register(self._sock, select.POLLIN)
        self.bytes_in = self.bytes_out = 0
        self.send_errors = 0
        self._closed = False

    def _recvfrom(self, timeout_s: float | None):
        if self._closed:
            raise LinkClosed(f"{self.url}: link closed")
        try:
            return self._sock.recvfrom(RECV_CHUNK)
        except BlockingIOError:
            pass
        except OSError as exc:  # e.g. ECONNREFUSED reported by an ICMP error
            log.debug("%s: recv: %s", self.url, exc)
            return None
        if not self._poll.poll(_timeout_ms(timeout_s)):
            return None
        try:
            return self._sock.recvfrom(RECV_CHUNK)
        except OSError as exc:
            log.debug("%s: recv: %s", self.url, exc)
            return None

    def _sendto(self, data: bytes, addr) -> None:
        if self._closed:
            raise LinkClosed(f"{self.url}: link closed")
        try:
            self._sock.sendto(data, addr)
            self.bytes_out += len(data)
        except BlockingIOError:
            self.send_errors += 1  # socket buffer full: a datagram link may drop
        except OSError as exc:
            self.send_errors += 1
            log.debug("%s: send to %s: %s", self.url, addr, exc)

    def fileno(self) -> int | None:
        return self._sock.fileno()

    def close(self) -> None:
        self._closed = True
        with contextlib.suppress(OSError):
            self._sock.close()


class UdpInLink(_UdpBase):
    """`udpin:HOST:PORT`: bound; remembers the peers that sent to it (the MAX_UDP_PEERS most recent);
    send() goes to every known peer. recv() returns one datagram."""

    def __init__(self, url: str, host: str, port: int, *, on_peer: PeerCallback | None = None) -> None:
        self.url = url
        self.on_peer = on_peer
        self._init_udp(socket.AF_INET6 if ":" in host else socket.AF_INET)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise _bind_error(exc, url, host, port) from None
        self._sock.setblocking(False)
        self.address = self._sock.getsockname()[:2]
        self.peers: collections.OrderedDict = collections.OrderedDict()

    @property
    def peer_connected(self) -> bool:
        return bool(self.peers)

    def recv(self, timeout_s: float | None) -> bytes:
        got = self._recvfrom(timeout_s)
        if got is None:
            return b""
        data, addr = got
        self.bytes_in += len(data)
        if addr in self.peers:
            self.peers.move_to_end(addr)
        else:
            self.peers[addr] = True
            log.info("%s: new peer %s:%d", self.url, addr[0], addr[1])
            if len(self.peers) > MAX_UDP_PEERS:
                old, _ = self.peers.popitem(last=False)
                log.info("%s: forgetting peer %s", self.url, old)
            if self.on_peer is not None:
                self.on_peer("connected", addr)
        return data

    def send(self, data: bytes) -> None:
        if self._closed:
            raise LinkClosed(f"{self.url}: link closed")
        for addr in self.peers:
            self._sendto(data, addr)

    def stats(self) -> dict:
        return {
            "bytes_in": self.bytes_in,
            "bytes_out": self.bytes_out,
            "send_errors": self.send_errors,
            "peers": len(self.peers),
        }


class UdpOutLink(_UdpBase):
    """`udpout:HOST:PORT`: sends to HOST:PORT, from local port `source_port` when given (0/None: any);
    recv() returns one datagram from anyone (the ground station answers from its port)."""

    def __init__(
        self, url: str, host: str, port: int, *, source_port: int | None = None, source_host: str = ""
    ) -> None:
        self.url = url
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._init_udp(family)
        self.target = (host, port)
        if source_port:
            bind_host = source_host or ("127.0.0.1" if host.startswith("127.") else "")
            try:
                self._sock.bind((bind_host, source_port))
            except OSError as exc:
                self._sock.close()
                raise _bind_error(exc, url, bind_host or "0.0.0.0", source_port) from None
        self._sock.setblocking(False)
        self.last_sender = None

    @property
    def local_address(self):
        return self._sock.getsockname()[:2]

    @property
    def peer_connected(self) -> bool:
        return True

    def recv(self, timeout_s: float | None) -> bytes:
        got = self._recvfrom(timeout_s)
        if got is None:
            return b""
        data, self.last_sender = got
        self.bytes_in += len(data)
        return data

    def send(self, data: bytes) -> None:
        self._sendto(data, self.target)

    def stats(self) -> dict:
        return {"bytes_in": self.bytes_in, "bytes_out": self.bytes_out, "send_errors": self.send_errors}


# --- zenoh -----------------------------------------------------------------------------------------------

_SERVER_ROLES = ("sim", "server", "vehicle", "out")
_CLIENT_ROLES = ("fs", "client", "gcs", "in")


def zenoh_config(listen: list[str] | None = None, connect: list[str] | None = None, mode: str = "peer"):
    """A zenoh.Config with multicast scouting OFF and exactly the given endpoints (none: no listener).

    Only endpoints the caller names are used; the defaults of open_link are on 127.0.0.1."""
    import zenoh

    conf = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": list(listen or [])},
        "connect": {"endpoints": list(connect or [])},
    }
    return zenoh.Config.from_json5(json.dumps(conf))


class _ZenohSessions:
    """One zenoh session per endpoint configuration and process, shared by the links that ask for it
    (reference counted), so that e.g. a sim link and a GCS link of one process do not compete for a port.

    `listen=None, connect=None` is the loopback rendezvous: the first session on the machine listens on
    tcp/127.0.0.1:PORT; when that port is taken, the session listens on an ephemeral loopback port and
    connects to PORT instead, and zenoh's gossip (over those connections, never multicast) lets all
    sessions reach each other directly."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._sessions: dict[str, list] = {}  # key -> [session, refcount, listen, connect]

    def acquire(self, url: str, listen: list[str] | None, connect: list[str] | None, port: int):
        import zenoh

        key = json.dumps([listen, connect, port if listen is None and connect is None else None])
        with self._lock:
            entry = self._sessions.get(key)
            if entry is not None:
                entry[1] += 1
                return key, entry[0], entry[2], entry[3]
            if listen is None and connect is None:
                attempts = [
                    ([f"tcp/127.0.0.1:{port}"], []),
                    (["tcp/127.0.0.1:0"], [f"tcp/127.0.0.1:{port}"]),
                ]
            else:
                attempts = [(list(listen or []), list(connect or []))]
            for k, (lst, con) in enumerate(attempts):
                try:
                    session = zenoh.open(zenoh_config(lst, con))
                    break
                except Exception as exc:  # zenoh.ZError
                    msg = str(exc)
                    in_use = "Address already in use" in msg
                    if in_use and k + 1 < len(attempts):
                        log.info("%s: %s in use, joining the session listening there", url, lst[0])
                        continue
                    if in_use:
                        eps = ", ".join(lst)
                        raise LinkError(f"{url}: zenoh listen endpoint already in use ({eps}): {msg}") from None
                    raise LinkError(f"{url}: cannot open zenoh session: {msg}") from None
            self._sessions[key] = [session, 1, lst, con]
            return key, session, lst, con

    def release(self, key: str) -> None:
        with self._lock:
            entry = self._sessions.get(key)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] > 0:
                return
            del self._sessions[key]
        try:
            entry[0].close()
        except Exception as exc:  # pragma: no cover
            log.debug("zenoh session close: %s", exc)


_ZENOH_SESSIONS = _ZenohSessions()


class ZenohLink:
    """`zenoh:PREFIX`: raw MAVLink bytes as zenoh payloads on PREFIX/out (server -> client) and PREFIX/in
    (client -> server). The subscriber callback (a zenoh thread) queues payloads (bounded: the oldest are
    dropped and counted) and signals a pipe, so fileno() works with select/poll like a socket's."""

    def __init__(
        self,
        url: str,
        prefix: str,
        *,
        role: str,
        listen: list[str] | None,
        connect: list[str] | None,
        zenoh_port: int = ZENOH_DEFAULT_PORT,
        queue_samples: int = ZENOH_QUEUE_SAMPLES,
    ) -> None:
        if role in _SERVER_ROLES:
            pub_key, sub_key = f"{prefix}/out", f"{prefix}/in"
        elif role in _CLIENT_ROLES:
            pub_key, sub_key = f"{prefix}/in", f"{prefix}/out"
        else:
            raise LinkError(f"{url}: zenoh role must be one of sim|fs (or server|client), got {role!r}")
        self.url = url
        self.role = role
        self.pub_key, self.sub_key = pub_key, sub_key
        self.bytes_in = self.bytes_out = 0
        self.dropped = 0
        self._queue: collections.deque[bytes] = collections.deque()
        self._queue_max = queue_samples
        self._cond = threading.Condition()
        self._closed = False
        self._session_key = None
        self._pub = self._sub = self._matching = None
        self._rfd, self._wfd = os.pipe()
        os.set_blocking(self._rfd, False)
        os.set_blocking(self._wfd, False)
        self._signalled = False
        try:
            self._session_key, self._session, self.listen, self.connect = _ZENOH_SESSIONS.acquire(
                url, listen, connect, zenoh_port
            )
        except LinkError:
            self._close_pipe()
            raise
        try:
            self._pub = self._session.declare_publisher(pub_key, express=True)
            self._matching = self._pub.declare_matching_listener(self._on_matching)
            self._sub = self._session.declare_subscriber(sub_key, self._on_sample)
        except Exception as exc:
            self.close()
            raise LinkError(f"{url}: cannot declare publisher/subscriber: {exc}") from None
        log.info(
            "%s: zenoh %s, pub %s, sub %s, listen %s, connect %s",
            url, role, pub_key, sub_key, self.listen, self.connect,
        )  # fmt: skip

    def _on_sample(self, sample) -> None:  # zenoh thread
        data = sample.payload.to_bytes()
        with self._cond:
            if self._closed:
                return
            q = self._queue
            if len(q) >= self._queue_max:
                q.popleft()
                self.dropped += 1
            q.append(data)
            if not self._signalled:
                self._signalled = True
                with contextlib.suppress(OSError):
                    os.write(self._wfd, b"\0")
            self._cond.notify()

    @property
    def peer_connected(self) -> bool:
        """A subscriber somewhere matches what this side publishes."""
        try:
            return bool(self._pub.matching_status.matching)
        except Exception:  # closed session
            return False

    def wait_for_peer(self, timeout_s: float | None) -> bool:
        """Wait until a subscriber matches what this side publishes (woken by zenoh's matching listener)."""
        with self._cond:
            return self._cond.wait_for(lambda: self.peer_connected or self._closed, timeout_s) and not self._closed

    def _on_matching(self, status) -> None:  # zenoh thread
        with self._cond:
            self._cond.notify_all()

    def recv(self, timeout_s: float | None) -> bytes:
        with self._cond:
            if not self._queue:
                if self._closed:
                    raise LinkClosed(f"{self.url}: closed")
                if timeout_s is None:
                    while not self._queue and not self._closed:
                        self._cond.wait()
                elif timeout_s > 0:
                    self._cond.wait_for(lambda: self._queue or self._closed, timeout_s)
                if not self._queue:
                    return b""
            q = self._queue
            data = q.popleft() if len(q) == 1 else b"".join(q)
            q.clear()
            if self._signalled:
                self._signalled = False
                with contextlib.suppress(OSError):
                    os.read(self._rfd, 64)
        self.bytes_in += len(data)
        return data

    def send(self, data: bytes) -> None:
        if self._closed:
            raise LinkClosed(f"{self.url}: closed")
        try:
            self._pub.put(data)
        except Exception as exc:
            raise LinkError(f"{self.url}: publish failed: {exc}") from None
        self.bytes_out += len(data)

    def fileno(self) -> int | None:
        return self._rfd

    def _close_pipe(self) -> None:
        for fd in (self._rfd, self._wfd):
            with contextlib.suppress(OSError):
                os.close(fd)

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        for entity in (self._matching, self._sub, self._pub):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception as exc:  # pragma: no cover - session already closed
                    log.debug("%s: zenoh undeclare: %s", self.url, exc)
        if self._session_key is not None:
            _ZENOH_SESSIONS.release(self._session_key)
        self._close_pipe()

    def stats(self) -> dict:
        return {"bytes_in": self.bytes_in, "bytes_out": self.bytes_out, "dropped": self.dropped}


def _endpoints(value: str | None) -> list[str] | None:
    if value is None:
        return None
    return [e.strip() for e in value.split(",") if e.strip()]


# --- entry point -----------------------------------------------------------------------------------------


def open_link(
    url: str,
    *,
    role: str | None = None,
    source_port: int | None = None,
    connect_timeout_s: float = 0.0,
    retry_interval_s: float = 0.05,
    send_timeout_s: float = 2.0,
    on_peer: PeerCallback | None = None,
    zenoh_port: int = ZENOH_DEFAULT_PORT,
    cancel: threading.Event | None = None,
) -> Link:
    """Open a link from its URL (see the module docstring). Raises LinkError with the reason.

    role               zenoh side: "sim" (server, the default: publishes PREFIX/out) or "fs" (client:
                       publishes PREFIX/in); the URL's `role=` wins; ignored by the other schemes
    source_port        udpout's local port (the URL's `source_port=` wins)
    connect_timeout_s  tcp: retry connecting for this long (0: one attempt); `cancel` (an Event) aborts
    send_timeout_s     tcp: a send that cannot progress for this long raises LinkError
    on_peer            on_peer(event, address), event "connected"/"disconnected": TCP peers, new UDP peers
    zenoh_port         the loopback rendezvous port when a zenoh URL names no endpoints
    """
    url = canonical_url(url)
    scheme, rest, opts = parse_url(url)
    if scheme == "tcpin":
        host, port = _host_port(url, rest)
        return TcpServerLink(url, host, port, on_peer=on_peer, send_timeout_s=send_timeout_s)
    if scheme == "tcp":
        host, port = _host_port(url, rest)
        return TcpClientLink(
            url,
            host,
            port,
            connect_timeout_s=connect_timeout_s,
            retry_interval_s=retry_interval_s,
            send_timeout_s=send_timeout_s,
            on_peer=on_peer,
            cancel=cancel,
        )
    if scheme == "udpin":
        host, port = _host_port(url, rest)
        return UdpInLink(url, host, port, on_peer=on_peer)
    if scheme == "udpout":
        host, port = _host_port(url, rest)
        if "source_port" in opts:
            try:
                source_port = int(opts["source_port"])
            except ValueError:
                raise LinkError(f"bad link URL {url!r}: source_port must be a number") from None
        return UdpOutLink(url, host, port, source_port=source_port)
    # zenoh
    prefix = rest.strip("/")
    if not prefix:
        raise LinkError(f"bad link URL {url!r}: zenoh needs a key prefix, e.g. zenoh:am/1/sim")
    role = opts.get("role", role) or "server"
    listen = _endpoints(opts.get("listen"))
    connect = _endpoints(opts.get("connect"))
    return ZenohLink(url, prefix, role=role, listen=listen, connect=connect, zenoh_port=zenoh_port)
