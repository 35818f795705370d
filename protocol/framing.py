"""MAVLink framing, written once: the header layouts, lengths, the signature, and the functions that read them.

Every parser outside pymavlink follows this module: protocol.codec.FrameParser (the streaming Python parser),
protocol.wirekernel (the compiled fast path, which compiles these functions: `njit(framing.frame_length)`)
and ground/logs/_scan.py (the compiled .tlog scanner). The CRC is CRC-16/MCRF4XX over the frame from its
length byte to the payload's end, then the message's CRC extra byte (protocol.codec.CRC_EXTRA, from the
dialect); its implementation is protocol.wirekernel.crc_accumulate (fastcrc for Python callers).

Pure Python without imports, so that the ground CLI pays no numba import for it; the functions use only
integer arithmetic and indexing, so numba compiles them unchanged (buf: bytes, bytearray or a uint8 array;
i: the offset of the frame's magic byte).

    MAVLink 2: magic 0xFD, len, incompat_flags, compat_flags, seq, sysid, compid, msgid (3 bytes, little
               endian), payload (len bytes, trailing zeros cut), CRC (2), signature (13, incompat flag 1)
    MAVLink 1: magic 0xFE, len, seq, sysid, compid, msgid (1 byte), payload, CRC (2)
"""

from __future__ import annotations

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
V2_HEADER_LEN = 10
V1_HEADER_LEN = 6
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01  # the only incompat flag MAVLink 2 defines
MAX_PAYLOAD_LEN = 255
MAX_FRAME_LEN = V2_HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN + SIGNATURE_LEN  # 280

# offsets from the magic byte
LEN = 1
V2_INCOMPAT = 2
V2_COMPAT = 3
V2_SEQ = 4
V2_SYSID = 5
V2_COMPID = 6
V2_MSGID = 7  # 3 bytes, little endian
V1_SEQ = 2
V1_SYSID = 3
V1_COMPID = 4
V1_MSGID = 5


def header_len(magic: int) -> int:
    """Header bytes (magic included) of a frame starting with `magic` (MAGIC_V2 or MAGIC_V1)."""
    return V2_HEADER_LEN if magic == MAGIC_V2 else V1_HEADER_LEN


def frame_length(buf, i: int) -> int:
    """Bytes of the frame whose magic byte is buf[i] (its header, at least, in buf): header + payload + CRC,
    and the signature when MAVLink 2's incompat flag IFLAG_SIGNED is set."""
    if buf[i] == MAGIC_V1:
        return V1_HEADER_LEN + buf[i + LEN] + CRC_LEN
    return V2_HEADER_LEN + buf[i + LEN] + CRC_LEN + (SIGNATURE_LEN if buf[i + V2_INCOMPAT] & IFLAG_SIGNED else 0)


def header_at(buf, i: int) -> tuple[int, int, int, int]:
    """(msgid, sysid, compid, seq) of the frame whose magic byte is buf[i] (its header in buf)."""
    if buf[i] == MAGIC_V1:
        return buf[i + V1_MSGID], buf[i + V1_SYSID], buf[i + V1_COMPID], buf[i + V1_SEQ]
    mid = buf[i + V2_MSGID] | (buf[i + V2_MSGID + 1] << 8) | (buf[i + V2_MSGID + 2] << 16)
    return mid, buf[i + V2_SYSID], buf[i + V2_COMPID], buf[i + V2_SEQ]
