"""The ground station's link client: one MAVLink connection to one vehicle.

`Vehicle` owns a byte transport opened from a URL (`protocol.links.open_link` when it exists: tcpin, tcp,
udpin, udpout, zenoh; else pymavlink's `mavutil.mavlink_connection` for udp/tcp URLs), a pymavlink
parser/packer of our dialect, the latest message of each type from the target system, the STATUSTEXTs it
sent, and the simulated clock it reports (`time_boot_ms`). It sends a GCS HEARTBEAT at 1 Hz while it is
pumped, so the vehicle sees a live ground station. It implements the command protocol (COMMAND_LONG /
COMMAND_INT with retries, IN_PROGRESS and the vehicle's reason on a denial); mission and parameter protocols
live in `ground.commands` on top of `wait()` and `send()`.

All timeouts here are wall-clock seconds (the link and the vehicle's replies live in wall time); durations
of flight phases are measured on the vehicle's own clock with `sim_time_s`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import select
import time
from collections.abc import Callable

from protocol import ids
from protocol.mav import dialect, mavutil

log = logging.getLogger(__name__)

GCS_SYSID = 255
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER
DEFAULT_URL = "udpin:127.0.0.1:14540"  # the API port of instance 0 (design.md section 1)
SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps count 10 us units from 2015-01-01


class LinkError(Exception):
    """The link could not be opened or the vehicle did not answer; `kind` is 'no_connection' or 'bad_url'."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


# --- transports ---------------------------------------------------------------------------------------------
class _MavutilTransport:
    """Bytes in and out of a pymavlink connection (udp/tcp URLs): the fallback without protocol.links."""

    def __init__(self, url: str):
        try:
            self._conn = mavutil.mavlink_connection(
                url, source_system=GCS_SYSID, source_component=GCS_COMPID, autoreconnect=False
            )
        except Exception as e:  # pymavlink raises a mix of OSError and bare Exception for bad URLs
            raise LinkError("bad_url", f"cannot open {url}: {e}") from e
        self._fd = self._conn.port.fileno() if hasattr(self._conn, "port") else None

    def send(self, data: bytes) -> None:
        try:
            self._conn.write(data)
        except OSError as e:  # ECONNREFUSED on a udpout to a port nobody listens on
            log.debug("send failed: %s", e)

    def recv(self, timeout_s: float) -> bytes:
        if self._fd is not None:
            r, _, _ = select.select([self._fd], [], [], max(0.0, timeout_s))
            if not r:
                return b""
        try:
            data = self._conn.recv()
        except OSError as e:
            log.debug("recv failed: %s", e)
            time.sleep(min(timeout_s, 0.05))
            return b""
        if isinstance(data, str):
            data = data.encode("latin-1")
        return bytes(data or b"")

    def close(self) -> None:
        with contextlib.suppress(Exception):  # closing a dead socket must not mask the real result
            self._conn.close()


def open_transport(url: str, timeout_s: float = 5.0):
    """Open a byte transport from a URL; prefers `protocol.links.open_link` when it is available.

    zenoh: the ground station takes the client side (role=fs: publishes PREFIX/in, subscribes PREFIX/out)
    unless the URL says `role=`; tcp: retries for timeout_s while the vehicle's server comes up.
    """
    try:
        from protocol.links import open_link  # noqa: PLC0415 - optional until that module lands
    except ImportError:
        open_link = None
    if open_link is not None:
        try:
            return open_link(url, role="fs", connect_timeout_s=timeout_s)
        except Exception as e:  # noqa: BLE001 - a bad URL or a port in use, reported as one line
            kind = "bad_url" if "bad link URL" in str(e) or "needs a" in str(e) else "no_connection"
            hint = ""
            if "in use" in str(e) and url.startswith("udpin:"):
                hint = ("; another ground station holds that port: a second one can listen on the GCS port "
                        "(udpin:127.0.0.1:14550) or talk to the vehicle directly (udpout:127.0.0.1:14580+N)")
            raise LinkError(kind, f"cannot open {url}: {e}{hint}") from e
    if url.startswith("zenoh:"):
        raise LinkError("bad_url", "zenoh URLs need protocol.links, which is not available in this checkout")
    return _MavutilTransport(url)


def shared_api_route(url: str) -> str | None:
    """For `udpin` on an instance's API port on this machine (which one client at a time can hold): the route
    any number of clients share, udpout to the vehicle's own API-side port 14580+N (it answers whoever talks
    to it there, design.md section 1). None for any other URL."""
    try:
        from protocol.links import canonical_url  # noqa: PLC0415

        url = canonical_url(url)
    except Exception:  # noqa: BLE001 - not a URL this can map
        return None
    scheme, _, rest = url.partition("?")[0].partition(":")
    host, _, port_s = rest.rpartition(":")
    if scheme != "udpin" or host not in ("127.0.0.1", "0.0.0.0", "localhost") or not port_s.isdigit():
        return None
    port = int(port_s)
    for n in range(ids.MAX_INSTANCE + 1):
        if ids.api_port(n) == port:
            return f"udpout:127.0.0.1:{ids.api_local_port(n)}"
    return None


class _Writer:
    """File-like sink for pymavlink's MAVLink.send()."""

    def __init__(self, transport):
        self._t = transport

    def write(self, data: bytes) -> None:
        self._t.send(bytes(data))


# --- the vehicle --------------------------------------------------------------------------------------------
class Vehicle:
    """One vehicle seen over one link. Call `connect()` first."""

    def __init__(
        self,
        transport,
        target_sysid: int | None = None,
        signing_key: bytes | None = None,
        on_statustext: Callable[[int, str], None] | None = None,
    ):
        self.transport = transport
        self.mav = dialect.MAVLink(_Writer(transport), srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = os.getpid() % 251 + 1  # distinct replay streams for parallel CLIs
            self.mav.signing.timestamp = int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 1e5)
            self.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True  # telemetry may be unsigned
        self.target_sysid = target_sysid
        self.target_compid = 1
        self.latest: dict[str, object] = {}
        self.latest_wall: dict[str, float] = {}
        self.statustexts: list[tuple[float, int, str]] = []  # (wall time, severity, text)
        self.on_statustext = on_statustext
        self.time_boot_ms: int | None = None
        self._last_hb_sent = 0.0
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> chunks so far
        self._asked_hb: set[int] = set()

    # -- low level --
    def close(self) -> None:
        self.transport.close()

    def send(self, msg) -> None:
        try:
            self.mav.send(msg)
        except Exception as e:  # noqa: BLE001 - a send that fails shows up as a missing reply
            log.debug("send failed: %s", e)

    def send_gcs_heartbeat(self) -> None:
        self.send(
            self.mav.heartbeat_encode(
                dialect.MAV_TYPE_GCS, dialect.MAV_AUTOPILOT_INVALID, 0, 0, dialect.MAV_STATE_ACTIVE
            )
        )
        self._last_hb_sent = time.monotonic()

    def pump(self, timeout_s: float) -> list:
        """Read what arrives within timeout_s; returns the new messages from the target system."""
        if time.monotonic() - self._last_hb_sent >= 1.0:
            self.send_gcs_heartbeat()
        try:
            data = self.transport.recv(timeout_s)
        except Exception as e:  # noqa: BLE001 - a closed stream: the callers' silence checks report it
            log.debug("recv failed: %s", e)
            time.sleep(max(0.0, timeout_s))
            return []
        if not data:
            return []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as e:  # noqa: BLE001 - a corrupt frame must not end the command
            log.debug("parse error: %s", e)
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                continue
            src = m.get_srcSystem()
            if self.heartbeat is None and m.get_type() != "HEARTBEAT" and m.get_srcComponent() == 1:
                self._ask_heartbeat(src)
            if self.target_sysid is None:
                if m.get_type() == "HEARTBEAT" and _is_autopilot(m):
                    self.target_sysid = src
                    self.target_compid = m.get_srcComponent()
                else:
                    continue
            if src != self.target_sysid:
                continue
            self._note(m)
            out.append(m)
        return out

    def _ask_heartbeat(self, sysid: int) -> None:
        """Telemetry from an autopilot component arrived before its 1 Hz HEARTBEAT: ask for the heartbeat now
        (MAV_CMD_REQUEST_MESSAGE), once per system, so that connecting takes one round trip."""
        if sysid in self._asked_hb or (self.target_sysid is not None and sysid != self.target_sysid):
            return
        self._asked_hb.add(sysid)
        self.send(self.mav.command_long_encode(sysid, 1, dialect.MAV_CMD_REQUEST_MESSAGE, 0,
                                               dialect.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0))

    def request(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE for one message (fire and forget: the message itself is the answer)."""
        self.send(self.mav.command_long_encode(self.target_sysid or 0, self.target_compid,
                                               dialect.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))

    def _note(self, m) -> None:
        t = m.get_type()
        self.latest[t] = m
        self.latest_wall[t] = time.monotonic()
        tb = getattr(m, "time_boot_ms", None)
        if isinstance(tb, int) and t != "HEARTBEAT":
            self.time_boot_ms = tb if self.time_boot_ms is None else max(self.time_boot_ms, tb)
        if t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
            raw_len = len(text)
            text = text.rstrip("\x00")
            msg_id = getattr(m, "id", 0) or 0
            if msg_id:  # MAVLink 2 chunked text: chunks of 50 characters, the last one shorter
                self._chunks.setdefault(msg_id, []).append(text)
                if len(text) >= 50 and raw_len >= 50 and len(self._chunks[msg_id]) < 20:
                    return
                text = "".join(self._chunks.pop(msg_id))
            self.statustexts.append((time.monotonic(), m.severity, text))
            if self.on_statustext is not None:
                self.on_statustext(m.severity, text)

    def wait(
        self,
        pred: Callable[[object], bool] | str | tuple[str, ...],
        timeout_s: float,
        tick: Callable[[], None] | None = None,
    ):
        """The first new message from the target matching pred (type name(s) or a predicate), else None."""
        if isinstance(pred, str):
            names = (pred,)
            pred = lambda m: m.get_type() in names  # noqa: E731
        elif isinstance(pred, tuple):
            names = pred
            pred = lambda m: m.get_type() in names  # noqa: E731
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            for m in self.pump(min(left, 0.1)):
                if pred(m):
                    return m
            if tick is not None:
                tick()

    def run_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.pump(min(left, 0.1))

    @property
    def sim_time_s(self) -> float | None:
        """The vehicle's clock (simulated time since boot) in seconds, from the newest time_boot_ms seen."""
        return None if self.time_boot_ms is None else self.time_boot_ms / 1000.0

    # -- connection --
    def connect(self, timeout_s: float, url: str = "") -> None:
        """Wait for an autopilot's HEARTBEAT (of target_sysid if given); else LinkError('no_connection')."""
        self.send_gcs_heartbeat()
        hb = self.wait(lambda m: m.get_type() == "HEARTBEAT" and _is_autopilot(m), timeout_s)
        if hb is None:
            who = f"system {self.target_sysid}" if self.target_sysid is not None else "any vehicle"
            raise LinkError(
                "no_connection", f"no heartbeat from {who} on {url or 'the link'} within {timeout_s:g} s"
            )

    # -- state helpers --
    @property
    def heartbeat(self):
        return self.latest.get("HEARTBEAT")

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return bool(hb is not None and hb.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED)

    def statustexts_since(self, t_wall: float) -> list[str]:
        return [txt for (t, _sev, txt) in self.statustexts if t >= t_wall]

    # -- command protocol --
    def command(
        self,
        command: int,
        params: tuple[float, ...] | list[float],
        *,
        timeout_s: float = 5.0,
        retry_s: float = 1.0,
        use_int: bool = False,
        frame: int = dialect.MAV_FRAME_GLOBAL,
        on_progress: Callable[[int], None] | None = None,
    ) -> CommandResult:
        """Send COMMAND_LONG (or COMMAND_INT) until a final COMMAND_ACK arrives or timeout_s passes.

        Resends every retry_s with an incremented confirmation (COMMAND_LONG). IN_PROGRESS acks extend the
        wait by timeout_s each. Returns the final ack (or None on timeout) with the STATUSTEXTs
        sent meanwhile.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        confirmation = 0
        ack = None
        next_send = 0.0
        in_progress = False
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now >= next_send and not in_progress:
                if use_int:
                    x, y = int(p[4]), int(p[5])
                    msg = self.mav.command_int_encode(
                        self.target_sysid or 0,
                        self.target_compid,
                        frame,
                        command,
                        0,
                        0,
                        p[0],
                        p[1],
                        p[2],
                        p[3],
                        x,
                        y,
                        p[6],
                    )
                else:
                    msg = self.mav.command_long_encode(
                        self.target_sysid or 0, self.target_compid, command, min(confirmation, 255), *p
                    )
                self.send(msg)
                confirmation += 1
                next_send = now + retry_s
            m = self.wait(
                lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                min(deadline, next_send) - time.monotonic(),
            )
            if m is None:
                continue
            if m.result == dialect.MAV_RESULT_IN_PROGRESS:
                in_progress = True
                deadline = time.monotonic() + timeout_s
                if on_progress is not None:
                    on_progress(m.progress)
                continue
            ack = m
            break
        if ack is not None and ack.result != dialect.MAV_RESULT_ACCEPTED:
            self.run_for(0.3)  # the reason often follows the ack as STATUSTEXT
        return CommandResult(command, ack, self.statustexts_since(t0))


class CommandResult:
    """The outcome of one command: its final COMMAND_ACK (None: no answer) and the STATUSTEXTs around it."""

    def __init__(self, command: int, ack, texts: list[str]):
        self.command = command
        self.ack = ack
        self.texts = texts

    @property
    def accepted(self) -> bool:
        return self.ack is not None and self.ack.result == dialect.MAV_RESULT_ACCEPTED

    @property
    def result_name(self) -> str:
        if self.ack is None:
            return "NO_ACK"
        entry = dialect.enums["MAV_RESULT"].get(self.ack.result)
        return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(self.ack.result)

    def reason(self) -> str:
        parts = [self.result_name]
        if self.ack is not None and getattr(self.ack, "result_param2", 0):
            parts.append(f"result_param2={self.ack.result_param2}")
        if self.texts:
            parts.append("; ".join(self.texts))
        return ": ".join([parts[0], ", ".join(parts[1:])]) if len(parts) > 1 else parts[0]


def command_name(command: int) -> str:
    entry = dialect.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


def _is_autopilot(hb) -> bool:
    return hb.autopilot != dialect.MAV_AUTOPILOT_INVALID and hb.type not in (
        dialect.MAV_TYPE_GCS,
        dialect.MAV_TYPE_ONBOARD_CONTROLLER,
    )


def finite(v: float | None) -> bool:
    return v is not None and math.isfinite(v)
