"""The GCS link of the flight stack: UDP sockets toward ground stations and APIs (design.md section 1).

PX4's conventions: the vehicle sends to `127.0.0.1:14550` (GCS, the same for every instance) from local port
`18570+i` and to `127.0.0.1:14540+i` (API; from i = 10 `14800+i`, protocol.ids.api_port) from `14580+i`, and
answers whoever talks to it. Every address
that sends a valid MAVLink frame becomes a peer of that link (at most MAX_PEERS, least recently heard dropped
first), so several ground stations can share one port. Broadcast messages (no target_system, or 0: telemetry,
STATUSTEXT, PARAM_VALUE) go to the link's default remote and to all its peers; a message addressed to a system
(COMMAND_ACK, the mission protocol, PING) goes only to the peers that system was heard from, as MAVLink's
routing rules ask, so one station's replies do not flood the others (nor a fuzzer's replies a ground
station); when that system was never heard on the link, it goes to all, as before.

Each link has its own pymavlink encoder (its own sequence numbers, as PX4 keeps them per link) and its own
signing link id. Frames produced during one tick are packed into as few datagrams as fit in MTU_BYTES (PX4
does the same; pymavlink, MAVProxy, MAVSDK and QGroundControl parse several frames per datagram).

Work per poll (one per service tick, 100 Hz) is bounded: at most MAX_DATAGRAMS_PER_POLL datagrams per link
and MAX_FRAMES_PER_DATAGRAM frames per datagram are read, so a flood cannot stall the 1 kHz loop; the rest
waits in the kernel buffer (which drops the excess itself).

URL forms (`gcs_urls`):
- `udpout:HOST:PORT?bind=LHOST:LPORT`  send to HOST:PORT from LHOST:LPORT (default bind 127.0.0.1:0),
  answer peers;
- `udpin:HOST:PORT`                    listen on HOST:PORT, answer peers only;
- anything else (e.g. `zenoh:...`)     opened with `protocol.links.open_link(url)`, a message-based link.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import select
import socket
import time
from collections import OrderedDict
from dataclasses import dataclass

from protocol import codec, ids
from protocol.mav import dialect
from protocol.tlog import TlogWriter

from .signing import Signer

log = logging.getLogger(__name__)

MAX_PEERS = 8
MAX_DATAGRAMS_PER_POLL = 32
MAX_FRAMES_PER_DATAGRAM = 16
MTU_BYTES = 1200
UDP_RECV_BYTES = 65535


def default_gcs_urls(instance: int) -> list[str]:
    """The two PX4-style links of an instance: the GCS port (14550, shared by every instance: a ground station
    tells the vehicles apart by system id) and the instance's API port."""
    return [
        f"udpout:127.0.0.1:{ids.GCS_PORT}?bind=127.0.0.1:{ids.gcs_local_port(instance)}",
        f"udpout:127.0.0.1:{ids.api_port(instance)}?bind=127.0.0.1:{ids.api_local_port(instance)}",
    ]


def split_frames(data: bytes, limit: int = MAX_FRAMES_PER_DATAGRAM) -> tuple[list[bytes], int]:
    """Cut a datagram into candidate MAVLink frames (v1 or v2) by their length fields.

    Returns (frames, bad_bytes): bytes that start no frame, or a truncated frame, count as bad. CRCs are
    checked later by the decoder."""
    frames: list[bytes] = []
    bad = 0
    i = 0
    n = len(data)
    while i < n and len(frames) < limit:
        b = data[i]
        if b == 0xFD:
            if i + 3 > n:
                bad += n - i
                break
            total = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        elif b == 0xFE:
            if i + 2 > n:
                bad += n - i
                break
            total = 8 + data[i + 1]
        else:
            bad += 1
            i += 1
            continue
        if i + total > n:
            bad += n - i
            break
        frames.append(data[i : i + total])
        i += total
    return frames, bad


@dataclass
class LinkStats:
    rx_datagrams: int = 0
    rx_frames: int = 0
    rx_bad_bytes: int = 0
    rx_bad_frames: int = 0  # CRC, unknown id, undecodable
    rx_rejected_signing: int = 0
    rx_for_other_system: int = 0
    tx_frames: int = 0
    tx_datagrams: int = 0
    tx_errors: int = 0
    rx_errors: int = 0


class _UdpTransport:
    """A non-blocking UDP socket with a default remote (or none)."""

    def __init__(self, bind: tuple[str, int], remote: tuple[str, int] | None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 0)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"GCS link: cannot bind UDP {bind[0]}:{bind[1]}: {exc.strerror}") from exc
        self.sock.setblocking(False)
        self.remote = remote

    def recv(self) -> tuple[bytes, tuple[str, int]] | None:
        try:
            return self.sock.recvfrom(UDP_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:  # ECONNREFUSED from an ICMP error and the like: nothing to read now
            if exc.errno in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                return None
            raise

    def sendto(self, data: bytes, addr) -> bool:
        try:
            self.sock.sendto(data, addr)
            return True
        except OSError:
            return False

    def close(self) -> None:
        self.sock.close()


class _MessageTransport:
    """A link from protocol.links.open_link (e.g. zenoh): send(bytes), recv(timeout_s) -> bytes."""

    def __init__(self, url: str) -> None:
        from protocol import links  # noqa: PLC0415 - optional transport, imported only when named

        self.link = links.open_link(url)
        self.remote = None

    def recv(self):
        data = self.link.recv(0.0)
        if not data:
            return None
        return data, None

    def sendto(self, data: bytes, addr) -> bool:
        try:
            self.link.send(data)
            return True
        except Exception:  # noqa: BLE001 - a transport error must not reach the control loop
            return False

    def close(self) -> None:
        self.link.close()


def _parse_hostport(s: str, what: str) -> tuple[str, int]:
    host, _, port = s.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"GCS link URL: bad {what} {s!r}") from None
    if not host or not 0 <= p <= 65535:
        raise ValueError(f"GCS link URL: bad {what} {s!r}")
    return host, p


class GcsLink:
    """One GCS link: a transport, its encoder, its peers and its counters."""

    def __init__(self, url: str, index: int, sysid: int, compid: int, signer: Signer | None) -> None:
        self.url = url
        self.index = index
        self.stats = LinkStats()
        self.peers: OrderedDict[object, float] = OrderedDict()
        self.peer_sysids: dict[object, set[int]] = {}  # peer address -> source system ids heard from it
        scheme, _, rest = url.partition(":")
        if scheme == "udpout":
            target, _, query = rest.partition("?")
            bind = ("127.0.0.1", 0)
            for kv in filter(None, query.split("&")):
                k, _, v = kv.partition("=")
                if k == "bind":
                    bind = _parse_hostport(v, "bind address")
                else:
                    raise ValueError(f"GCS link URL {url!r}: unknown option {k!r}")
            self.transport = _UdpTransport(bind, _parse_hostport(target, "address"))
        elif scheme == "udpin":
            self.transport = _UdpTransport(_parse_hostport(rest, "address"), None)
        else:
            self.transport = _MessageTransport(url)
        self.encoder = dialect.MAVLink(None, sysid, compid)
        self._ss = codec.SeqState(sysid, compid)  # for codec.packer_for (its seq is the encoder's)
        self.decoder = dialect.MAVLink(None)
        self.decoder.robust_parsing = True
        if signer is not None:
            self.encoder.signing.link_id = index
            signer.setup_encoder(self.encoder)
            self.encoder.signing.link_id = index
        self._tx: list[bytes] = []
        self._tx_target: list[int] = []  # target_system of each queued frame (0: broadcast)
        self._tx_len = 0
        self.fd = self.transport.sock.fileno() if isinstance(self.transport, _UdpTransport) else None

    # --- receive -------------------------------------------------------------------------------------
    def _note_peer(self, addr, sysid: int) -> None:
        if addr is None:
            return
        if addr in self.peers:
            self.peers.move_to_end(addr)
        self.peers[addr] = time.monotonic()
        ids_ = self.peer_sysids.get(addr)
        if ids_ is None:
            ids_ = self.peer_sysids[addr] = set()
        if len(ids_) < 16:  # a peer that cycles source ids (a fuzzer) is bounded; 16 are plenty for a GCS
            ids_.add(sysid)
        while len(self.peers) > MAX_PEERS:
            old, _ = self.peers.popitem(last=False)
            self.peer_sysids.pop(old, None)

    # --- send ----------------------------------------------------------------------------------------
    def queue(self, msg) -> bytes:
        enc = self.encoder
        c = None if enc.signing.sign_outgoing else codec.packer_for(msg.get_msgId())
        if c is None:
            buf = msg.pack(enc)
        else:  # the same frame as msg.pack(enc), built by the struct codec in a third of the time
            self._ss.seq = enc.seq
            buf = c.pack(self._ss, *[getattr(msg, f) for f in c.fieldnames])
        enc.seq = (enc.seq + 1) & 0xFF
        self._tx.append(buf)
        self._tx_target.append(getattr(msg, "target_system", 0) or 0)
        self._tx_len += len(buf)
        self.stats.tx_frames += 1
        if self._tx_len >= MTU_BYTES:
            self.flush()
        return buf

    def destinations(self) -> list:
        dests = list(self.peers.keys())
        r = self.transport.remote
        if r is not None and r not in self.peers:
            dests.append(r)
        if not dests and isinstance(self.transport, _MessageTransport):
            dests.append(None)
        return dests

    def flush(self) -> None:
        if not self._tx:
            return
        tx, targets = self._tx, self._tx_target
        self._tx, self._tx_target = [], []
        self._tx_len = 0
        dests = self.destinations()
        data = b"".join(tx)
        heard = self.peer_sysids
        # systems addressed in this batch that some peer of this link was heard from (else: broadcast)
        known = {t for t in targets if t and any(t in heard.get(a, ()) for a in dests)}
        for addr in dests:
            if known:
                mine = heard.get(addr, ())
                data = b"".join(b for b, t in zip(tx, targets, strict=True) if t not in known or t in mine)
                if not data:
                    continue
            if self.transport.sendto(data, addr):
                self.stats.tx_datagrams += 1
            else:
                self.stats.tx_errors += 1

    def close(self) -> None:
        self.transport.close()


def _sent_key(frame: bytes) -> bytes:
    """What makes a sent frame the same message on another link: source ids, message id and payload (not the
    sequence number, CRC or signature, which are per link)."""
    if frame[0] == 0xFD:  # MAVLink 2: len, incompat, compat, seq, sysid, compid, msgid[3], payload
        return bytes(frame[5 : 10 + frame[1]])
    return bytes(frame[3 : 6 + frame[1]])  # MAVLink 1: len, seq, sysid, compid, msgid, payload


class GcsEndpoint:
    """All GCS links of the vehicle, the tlog of everything they carry, and signing."""

    def __init__(
        self,
        urls: list[str],
        sysid: int,
        compid: int = ids.VEHICLE_COMPID,
        signing_key: bytes | None = None,
        tlog_path: str | None = None,
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self.signer = Signer(signing_key) if signing_key else None
        self.links: list[GcsLink] = []
        try:
            for i, url in enumerate(urls):
                self.links.append(GcsLink(url, i, sysid, compid, self.signer))
        except Exception:
            self.close()
            raise
        self.tlog = TlogWriter(tlog_path) if tlog_path else None
        self._closed = False
        self._poller = select.poll()
        self._other_links = False
        for lk in self.links:
            if lk.fd is not None:
                self._poller.register(lk.fd, select.POLLIN)
            else:
                self._other_links = True
        self._tlog_buf: list[bytes] = []
        self._tlog_sent: dict[bytes, int] = {}  # _sent_key of each frame logged since the last flush -> its link
        self.decode_errors = 0

    def poll(
        self, max_datagrams: int = MAX_DATAGRAMS_PER_POLL, deadline: float | None = None
    ) -> list[tuple[object, GcsLink]]:
        """Read what has arrived (bounded: at most max_datagrams per link, and no datagram is started after the
        time.perf_counter() `deadline`; each link reads at least one), return [(message, link)] of valid frames,
        in arrival order."""
        out: list[tuple[object, GcsLink]] = []
        if self._closed:
            return out
        if self._poller is not None:
            ready = self._poller.poll(0)  # one system call tells which UDP links have data
            if not ready and not self._other_links:
                return out
            fds = {fd for fd, _ in ready}
            links = [lk for lk in self.links if lk.fd in fds or lk.fd is None]
        else:
            links = self.links
        for link in links:
            st = link.stats
            for k in range(max_datagrams):
                if k and deadline is not None and time.perf_counter() > deadline:
                    break
                try:
                    got = link.transport.recv()
                except OSError as exc:
                    link.stats.rx_errors += 1
                    if link.stats.rx_errors == 1:
                        log.warning("GCS link %s: receive error %s (counted, logged once)", link.url, exc)
                    break
                if got is None:
                    break
                data, addr = got
                st.rx_datagrams += 1
                frames, bad = split_frames(data)
                st.rx_bad_bytes += bad
                for fr in frames:
                    if fr[0] == 0xFD and fr[2] & 0xFE:  # an incompat flag we do not know: drop (MAVLink 2 spec)
                        st.rx_bad_frames += 1
                        continue
                    if self.signer is not None and not self.signer.check(fr):
                        st.rx_rejected_signing += 1
                        self._tlog_buf.append(fr)
                        n = st.rx_rejected_signing
                        if n & (n - 1) == 0:  # 1, 2, 4, 8, ...: a log line that cannot flood
                            ss = self.signer.stats
                            log.warning(
                                "GCS link %s: %d frames rejected by signing (unsigned %d, bad signature %d, "
                                "replayed %d)",
                                link.url,
                                n,
                                ss.rejected_unsigned,
                                ss.rejected_bad_signature,
                                ss.rejected_replay,
                            )
                        continue
                    try:
                        msg = link.decoder.decode(bytearray(fr))
                    except Exception:  # noqa: BLE001 - bad CRC, unknown id, truncated payload
                        st.rx_bad_frames += 1
                        continue
                    if msg is None or msg.get_type() == "BAD_DATA":
                        st.rx_bad_frames += 1
                        continue
                    st.rx_frames += 1
                    if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
                        continue  # our own echo (a loop in the network); never a peer, already logged as sent
                    self._tlog_buf.append(fr)
                    link._note_peer(addr, msg.get_srcSystem())
                    out.append((msg, link))
        return out

    def send(self, msg, link: GcsLink | None = None) -> None:
        """Queue a message on one link, or on every link when link is None. Flushed by flush().

        gcs.tlog holds each message the vehicle sends once, however many links carry it: a frame whose
        source, id and payload equal one another link logged since the last flush is that message's copy
        (the links number their frames alike, each link's streams send the same messages on the same tick)
        and is not logged again. Direction stays recoverable from the source ids: a frame from this
        vehicle's (sysid, compid) was sent, any other was received (our own echoes are not logged)."""
        for lk in self.links if link is None else (link,):
            try:
                buf = lk.queue(msg)
            except Exception as exc:  # noqa: BLE001 - a bad field value must not reach the control loop
                log.error("GCS link: cannot pack %s: %s", msg.get_type(), exc)
                continue
            key = _sent_key(buf)
            first = self._tlog_sent.setdefault(key, lk.index)
            if first == lk.index:  # not a copy of what another link sent since the last flush
                self._tlog_buf.append(buf)

    def flush(self) -> None:
        self._tlog_sent.clear()
        if self._closed:
            self._tlog_buf = []
            return
        for lk in self.links:
            lk.flush()
        if self._tlog_buf:
            if self.tlog is not None:
                self.tlog.write_many(self._tlog_buf)
            self._tlog_buf = []

    def has_peers(self) -> bool:
        return any(lk.peers for lk in self.links)

    def summary(self) -> str:
        parts = [f"{lk.url}: {lk.stats}" for lk in self.links]
        if self.signer is not None:
            parts.append(f"signing: {self.signer.stats}")
        return "; ".join(parts)

    def close(self) -> None:
        if getattr(self, "_closed", False):
            return
        with contextlib.suppress(Exception):
            log.info("GCS link counters at close: %s", self.summary())
        with contextlib.suppress(Exception):
            self.flush()
        self._closed = True
        for lk in self.links:
            lk.close()
        if getattr(self, "tlog", None) is not None:
            self.tlog.close()
