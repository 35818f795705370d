"""MAVLink 2 message signing for the GCS link (https://mavlink.io/en/guide/message_signing.html).

Off by default. With a 32-byte secret key:
- every incoming frame must be a MAVLink 2 frame with a valid signature: unsigned, badly signed and replayed
  frames are dropped before decoding and counted (`SigningStats`);
- outgoing frames are signed (pymavlink's encoder does the hashing; we only give it the key and a start
  timestamp).

Incoming checks are done here on the raw frame rather than by pymavlink's `check_signature`, because that
one records a stream's timestamp *before* it verifies the signature, so one forged frame with a huge
timestamp would lock the genuine sender out. Here a stream's timestamp advances only on a good signature.

Replay rule (the spec's): per stream (link id, sysid, compid) the 48-bit timestamp (10 us units since
2015-01-01) must strictly increase; a new stream is accepted only if its timestamp is at most one minute
behind our own timestamp. Our timestamp starts at the wall clock (the one wall-clock read of the flight
stack that is not logging: signing is about real time by definition, and it changes no flight behaviour)
and then follows the largest good timestamp seen.

The key is never logged, printed or sent; `repr()` of a Signer hides it.
"""

from __future__ import annotations

import hashlib
import logging
import struct
import time
from dataclasses import dataclass

from protocol.keyfile import load_signing_key

log = logging.getLogger(__name__)

MAVLINK_IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
EPOCH_2015_S = 1420070400  # 2015-01-01T00:00:00Z
NEW_STREAM_SLACK = 6_000_000  # one minute in 10 us units
_TS = struct.Struct("<IH")


load_key = load_signing_key  # the key file format is the wire contract's (protocol.keyfile)


def now_timestamp() -> int:
    """Current MAVLink signing timestamp (10 us units since 2015-01-01, wall clock)."""
    return int((time.time() - EPOCH_2015_S) * 100_000)


@dataclass
class SigningStats:
    accepted: int = 0
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replay: int = 0

    @property
    def rejected(self) -> int:
        return self.rejected_unsigned + self.rejected_bad_signature + self.rejected_replay


class Signer:
    """Checks incoming frames and configures outgoing signing for one key (shared by all GCS links)."""

    def __init__(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != 32:
            raise ValueError("MAVLink 2 signing key must be 32 bytes")
        self._key = bytes(key)
        self.link_id = link_id & 0xFF
        self.timestamp = now_timestamp()
        self._streams: dict[tuple[int, int, int], int] = {}
        self.stats = SigningStats()

    def __repr__(self) -> str:  # never show the key
        return f"Signer(link_id={self.link_id}, streams={len(self._streams)}, key=<hidden>)"

    def setup_encoder(self, mav) -> None:
        """Make a pymavlink MAVLink encoder sign everything it packs."""
        mav.signing.secret_key = self._key
        mav.signing.link_id = self.link_id
        mav.signing.timestamp = max(self.timestamp, mav.signing.timestamp)
        mav.signing.sign_outgoing = True

    def check(self, frame: bytes | bytearray) -> bool:
        """True when `frame` (one complete raw MAVLink frame) is signed with our key and not replayed."""
        if len(frame) < 12 or frame[0] != 0xFD or not (frame[2] & MAVLINK_IFLAG_SIGNED):
            self.stats.rejected_unsigned += 1
            return False
        if len(frame) < 10 + 2 + SIGNATURE_LEN:
            self.stats.rejected_bad_signature += 1
            return False
        link_id = frame[-13]
        tlow, thigh = _TS.unpack_from(frame, len(frame) - 12)
        ts = tlow | (thigh << 32)
        h = hashlib.sha256()
        h.update(self._key)
        h.update(bytes(frame[:-6]))
        if h.digest()[:6] != bytes(frame[-6:]):
            self.stats.rejected_bad_signature += 1
            return False
        key = (link_id, frame[5], frame[6])
        last = self._streams.get(key)
        if last is None:
            if ts + NEW_STREAM_SLACK < self.timestamp:
                self.stats.rejected_replay += 1
                return False
        elif ts <= last:
            self.stats.rejected_replay += 1
            return False
        self._streams[key] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        self.stats.accepted += 1
        return True
