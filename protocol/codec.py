"""Fast struct-based MAVLink 2 codec for the hot sim-link messages, byte-identical to pymavlink's.

pymavlink packs a message in about 4 us and parses one in 6-10 us (design.md section 8); at 1 kHz with six
messages a step that is a large share of the step budget. This module packs and parses the same bytes in a
fraction of that. Nothing here is hand-typed: the wire layout of every message (fields sorted by size, then
the extension fields), its CRC_EXTRA and its id come from the generated dialect module's metadata
(`ordered_fieldnames`, `native_format`, `array_lengths`, `crc_extra`, the constructor's defaults), and the
per-message pack/decode functions are built from it at import time. tests/protocol/test_codec.py proves
for every hot message and every field that our bytes equal pymavlink's and that each side parses the
other's bytes to the same values.

Encoding (MAVLink 2 only, no signing, incompat/compat flags 0), as pymavlink's `MAVLink_message._pack`:
    frame = 0xFD len incompat compat seq sysid compid msgid(3, little endian) payload crc(2)
    the payload is truncated after its last non-zero byte (at least one byte is kept);
    crc = CRC-16/MCRF4XX (x25) over frame[1:-2] followed by the message's CRC_EXTRA byte.

    ss = SeqState(sysid=1, compid=1)
    data = pack_hil_sensor(ss, time_usec, xacc, ..., fields_updated, id=0)   # fields in XML order
    data = encode(ss, "HIL_SENSOR", *fields)                                 # same, by name or id

Parsing:

    p = FrameParser()
    for msgid, sysid, compid, seq, payload in p.feed(data):
        fields = decode(msgid, payload)          # tuple in XML field order, arrays as tuples

`FrameParser` never raises on malformed input: it resynchronises on the next magic byte, checks the CRC
of every message of the dialect (common.xml included), pads truncated payloads when decoding, parses
MAVLink 1 frames (0xFE) as well, and counts what it dropped (`stats()`).

Sim link frames (protocol/simlink.py): `encode_sensor_frame` / `decode_sensor_frame` /
`SensorFrameAssembler`, `encode_actuator_frame` / `decode_actuator_frame`.
"""

from __future__ import annotations

import functools
import inspect
import logging
import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from protocol import framing
from protocol.mav import dialect
from protocol.simlink import N_CONTROLS, SimActuatorFrame, SimSensorFrame

log = logging.getLogger(__name__)

__all__ = [
    "HOT_MESSAGES",
    "MessageCodec",
    "SeqState",
    "FrameParser",
    "SensorFrameAssembler",
    "ParsedFrame",
    "CodecError",
    "codec_for",
    "encode",
    "decode",
    "decode_named",
    "x25crc",
    "encode_sensor_frame",
    "decode_sensor_frame",
    "encode_actuator_frame",
    "decode_actuator_frame",
    "actuator_frame_from_payload",
    "sensor_frame_from_payloads",
    "SENSOR_FIELDS_UPDATED",
    "SENSOR_FRAME_FIELDS",
    "SENSOR_FRAME_CONSTANTS",
    "CRC_EXTRA",
    "CODECS",
    "MAGIC_V2",
    "MAGIC_V1",
]

# the framing rule (header layouts, lengths, signature) is protocol.framing's
MAGIC_V2 = framing.MAGIC_V2
MAGIC_V1 = framing.MAGIC_V1
_IFLAG_SIGNED = framing.IFLAG_SIGNED
_SIGNATURE_LEN = framing.SIGNATURE_LEN
_V2_HEADER_LEN = framing.V2_HEADER_LEN
_V1_HEADER_LEN = framing.V1_HEADER_LEN

# --- CRC-16/MCRF4XX (MAVLink's x25) -----------------------------------------------------------------------
# The project's one implementation is the compiled protocol.wirekernel.crc_accumulate (the compiled loops and
# the log scanner use it). Python callers take fastcrc, the C extension that pymavlink itself depends on
# (0.25 us for an 80-byte frame), when it is installed, else that compiled function.
try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx

    _mcrf4xx(b"123456789", 0xFFFF)
    _FAST_CRC = True
except Exception:  # pragma: no cover - without fastcrc
    _FAST_CRC = False

    def _mcrf4xx(data, crc: int = 0xFFFF) -> int:
        import numpy as np  # noqa: PLC0415

        from protocol.wirekernel import crc_accumulate  # noqa: PLC0415

        buf = np.frombuffer(bytes(data), np.uint8)
        return crc_accumulate(buf, 0, buf.shape[0], crc)


def x25crc(data: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of data, continuing from crc (0xFFFF to start)."""
    return _mcrf4xx(bytes(data), crc)


class CodecError(ValueError):
    """Raised by the encoders on values the wire cannot carry and by the frame decoders on missing parts."""


# --- message codecs built from the generated module's metadata --------------------------------------------

HOT_MESSAGES: tuple[str, ...] = (
    "HEARTBEAT",
    "HIL_SENSOR",
    "ODOMETRY",
    "HIL_STATE_QUATERNION",
    "HIL_GPS",
    "HIL_ACTUATOR_CONTROLS",
    "JOINT_STATE",
    "CONTACT_WRENCH",
    "CONTROLLER_STATUS",
    "DISTURBANCE_TRUTH",
    "FORCE_TARGET",
    "GROUND_TRUTH",
)

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC16 = struct.Struct("<H")


@dataclass(slots=True)
class SeqState:
    """The sender identity and the MAVLink sequence counter of one outgoing stream (one per link)."""

    sysid: int
    compid: int
    seq: int = 0


@dataclass(frozen=True, slots=True)
class MessageCodec:
    """Layout and the generated fast functions of one message.

    fieldnames: the XML order (the order of pack arguments and of decoded tuples); wire_fieldnames: the
    payload order; array_lengths: per field in XML order (0 for scalars); payload: the struct of the full,
    untruncated payload; pack(ss, *fields) -> frame bytes; decode(payload) -> tuple of fields.
    """

    name: str
    msgid: int
    crc_extra: int
    fieldnames: tuple[str, ...]
    wire_fieldnames: tuple[str, ...]
    fieldtypes: tuple[str, ...]
    array_lengths: tuple[int, ...]
    payload: struct.Struct
    pack: Callable[..., bytes]
    decode: Callable[[bytes], tuple]
    source: str
    flat: dict[str, tuple[int, int]]  # field -> (index in the flat unpacked payload tuple, array length or 0)
    wire_formats: tuple[str, ...]  # struct format of each wire field, e.g. "Q", "21f"

    @property
    def size(self) -> int:
        return self.payload.size


def _build_codec(name: str) -> MessageCodec:
    """Generate the pack/decode functions of a message from the dialect's metadata (no hand-typed layout)."""
    cls = getattr(dialect, f"MAVLink_{name.lower()}_message")
    fieldnames = list(cls.fieldnames)
    wire = list(cls.ordered_fieldnames)
    # fieldnames, fieldtypes: XML order; ordered_fieldnames, native_format, array_lengths: wire order.
    types_by_name = dict(zip(fieldnames, cls.fieldtypes, strict=True))
    native = bytes(cls.native_format).decode()
    if native[0] != "<" or len(native) - 1 != len(wire):
        raise RuntimeError(f"{name}: unexpected native_format {native!r}")
    arrays_wire = dict(zip(wire, cls.array_lengths, strict=True))
    fmt = "<"
    tokens = []
    for fname, ch in zip(wire, native[1:], strict=True):
        if types_by_name[fname].startswith("char"):
            raise NotImplementedError(f"{name}.{fname}: char fields are not supported by the fast codec")
        n = arrays_wire[fname]
        tokens.append(f"{n}{ch}" if n else ch)
        fmt += tokens[-1]
    payload = struct.Struct(fmt)
    if payload.format != cls.unpacker.format or payload.size != cls.unpacker.size:
        raise RuntimeError(f"{name}: layout {fmt} differs from pymavlink's {cls.unpacker.format}")

    sig = inspect.signature(cls.__init__)
    params = []
    for fname in fieldnames:
        p = sig.parameters[fname]
        params.append(fname if p.default is inspect.Parameter.empty else f"{fname}={p.default!r}")
    pack_args = ", ".join(f"*{f}" if arrays_wire[f] else f for f in wire)
    msgid = cls.id
    lo, hi = msgid & 0xFFFF, msgid >> 16

    # decode: indices of each XML-order field in the flat unpacked tuple
    offsets = {}
    k = 0
    for fname in wire:
        offsets[fname] = k
        k += arrays_wire[fname] or 1
    parts = []
    for fname in fieldnames:
        o = offsets[fname]
        n = arrays_wire[fname]
        parts.append(f"_v[{o}:{o + n}]" if n else f"_v[{o}]")
    size = payload.size
    fn = name.lower()
    # (the generated locals start with "_": a field may be named like a builtin, e.g. GPS_INJECT_DATA.len)
    src = (
        f"def pack_{fn}(_ss, {', '.join(params)}):\n"
        f"    _p = _S.pack({pack_args}).rstrip(b'\\0') or b'\\0'\n"
        f"    _q = _ss.seq\n"
        f"    _ss.seq = (_q + 1) & 0xFF\n"
        f"    _h = _H(0xFD, _len(_p), 0, 0, _q, _ss.sysid, _ss.compid, {lo}, {hi}) + _p\n"
        f"    return _h + _C16(_crc(_h[1:] + _CE, 0xFFFF))\n"
        f"\n"
        f"def decode_{fn}(_p):\n"
        f"    _n = _len(_p)\n"
        f"    if _n != {size}:\n"
        f"        _p = bytes(_p[:{size}]) + _Z[_n:]\n"
        f"    _v = _U(_p)\n"
        f"    return ({', '.join(parts)},)\n"
    )
    ns = {
        "_S": payload,
        "_U": payload.unpack,
        "_H": _HEADER.pack,
        "_C16": _CRC16.pack,
        "_crc": _mcrf4xx,
        "_CE": bytes((cls.crc_extra,)),
        "_Z": bytes(size),
        "_len": len,
    }
    exec(compile(src, f"<protocol.codec {name}>", "exec"), ns)  # noqa: S102 - generated from metadata
    return MessageCodec(
        name=name,
        msgid=msgid,
        crc_extra=cls.crc_extra,
        fieldnames=tuple(fieldnames),
        wire_fieldnames=tuple(wire),
        fieldtypes=tuple(cls.fieldtypes),
        array_lengths=tuple(arrays_wire[f] for f in fieldnames),
        payload=payload,
        pack=ns[f"pack_{fn}"],
        decode=ns[f"decode_{fn}"],
        source=src,
        flat={f: (offsets[f], arrays_wire[f]) for f in fieldnames},
        wire_formats=tuple(tokens),
    )


CODECS: dict[int, MessageCodec] = {}
_CODECS_BY_NAME: dict[str, MessageCodec] = {}
for _name in HOT_MESSAGES:
    _c = _build_codec(_name)
    CODECS[_c.msgid] = _c
    _CODECS_BY_NAME[_name] = _c
del _name, _c


@functools.cache
def packer_for(msgid: int) -> MessageCodec | None:
    """The codec of any message of the dialect (common.xml included), built on first use, for packing its
    frames without pymavlink's per-message work (the flight stack's GCS output); None for a message with a
    char field (pymavlink packs its strings) or an id the dialect does not have. Its frames are pymavlink's
    (tests/protocol/test_codec.py: every such message of the dialect)."""
    if msgid in CODECS:
        return CODECS[msgid]
    cls = dialect.mavlink_map.get(msgid)
    if cls is None:
        return None
    try:
        return _build_codec(cls.msgname)
    except NotImplementedError:
        return None


# CRC_EXTRA of every message of the dialect (common.xml included): the parser checks all of them.
CRC_EXTRA: dict[int, int] = {mid: cls.crc_extra for mid, cls in dialect.mavlink_map.items()}


def codec_for(msg: int | str) -> MessageCodec:
    """The codec of a hot message, by id or name (KeyError otherwise)."""
    if isinstance(msg, str):
        return _CODECS_BY_NAME[msg]
    return CODECS[msg]


def encode(ss: SeqState, msg: int | str, *fields, **kw) -> bytes:
    """One hot message (fields in XML order, arrays as sequences) as a MAVLink 2 frame; advances ss.seq."""
    try:
        return codec_for(msg).pack(ss, *fields, **kw)
    except (struct.error, OverflowError, TypeError) as exc:
        raise CodecError(f"cannot encode {msg}: {exc}") from exc


def decode(msgid: int, payload: bytes) -> tuple:
    """Fields of a hot message in XML order (arrays as tuples) from its (possibly truncated) payload."""
    return CODECS[msgid].decode(payload)


def decode_named(msgid: int, payload: bytes) -> dict:
    """Same as decode, as a {field name: value} dict (slower; for tools and tests)."""
    c = CODECS[msgid]
    return dict(zip(c.fieldnames, c.decode(payload), strict=True))


pack_heartbeat = _CODECS_BY_NAME["HEARTBEAT"].pack
pack_hil_sensor = _CODECS_BY_NAME["HIL_SENSOR"].pack
pack_odometry = _CODECS_BY_NAME["ODOMETRY"].pack
pack_hil_state_quaternion = _CODECS_BY_NAME["HIL_STATE_QUATERNION"].pack
pack_hil_gps = _CODECS_BY_NAME["HIL_GPS"].pack
pack_hil_actuator_controls = _CODECS_BY_NAME["HIL_ACTUATOR_CONTROLS"].pack
pack_joint_state = _CODECS_BY_NAME["JOINT_STATE"].pack
pack_contact_wrench = _CODECS_BY_NAME["CONTACT_WRENCH"].pack
pack_controller_status = _CODECS_BY_NAME["CONTROLLER_STATUS"].pack
pack_disturbance_truth = _CODECS_BY_NAME["DISTURBANCE_TRUTH"].pack

decode_heartbeat = _CODECS_BY_NAME["HEARTBEAT"].decode
decode_hil_sensor = _CODECS_BY_NAME["HIL_SENSOR"].decode
decode_odometry = _CODECS_BY_NAME["ODOMETRY"].decode
decode_hil_state_quaternion = _CODECS_BY_NAME["HIL_STATE_QUATERNION"].decode
decode_hil_gps = _CODECS_BY_NAME["HIL_GPS"].decode
decode_hil_actuator_controls = _CODECS_BY_NAME["HIL_ACTUATOR_CONTROLS"].decode
decode_joint_state = _CODECS_BY_NAME["JOINT_STATE"].decode
decode_contact_wrench = _CODECS_BY_NAME["CONTACT_WRENCH"].decode
decode_controller_status = _CODECS_BY_NAME["CONTROLLER_STATUS"].decode
decode_disturbance_truth = _CODECS_BY_NAME["DISTURBANCE_TRUTH"].decode

MSG_HEARTBEAT = dialect.MAVLINK_MSG_ID_HEARTBEAT
MSG_HIL_SENSOR = dialect.MAVLINK_MSG_ID_HIL_SENSOR
MSG_ODOMETRY = dialect.MAVLINK_MSG_ID_ODOMETRY
MSG_HIL_STATE_QUATERNION = dialect.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_HIL_GPS = dialect.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_ACTUATOR_CONTROLS = dialect.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
MSG_JOINT_STATE = dialect.MAVLINK_MSG_ID_JOINT_STATE
MSG_CONTACT_WRENCH = dialect.MAVLINK_MSG_ID_CONTACT_WRENCH
MSG_CONTROLLER_STATUS = dialect.MAVLINK_MSG_ID_CONTROLLER_STATUS
MSG_DISTURBANCE_TRUTH = dialect.MAVLINK_MSG_ID_DISTURBANCE_TRUTH


# --- streaming parser -------------------------------------------------------------------------------------

ParsedFrame = tuple[int, int, int, int, bytes]  # (msgid, sysid, compid, seq, payload as on the wire)


class FrameParser:
    """Streaming MAVLink 1/2 frame parser: `feed(bytes) -> [(msgid, sysid, compid, seq, payload), ...]`.

    Emits every frame of a message known to the dialect whose CRC (with CRC_EXTRA) is right; the payload is
    the bytes on the wire (MAVLink 2 payloads may be truncated: `decode` pads them). Signed MAVLink 2 frames
    are emitted without checking the signature (the sim link is never signed; the GCS endpoint checks
    signatures itself). Never raises on malformed input; counts, as attributes:
        frames          frames emitted
        v1_frames       of which MAVLink 1
        signed_frames   of which signed MAVLink 2
        bad_crc         candidate frames of a known id with a wrong CRC (dropped; resync one byte later)
        unknown_id      frames of an id the dialect does not know (skipped whole when followed by a frame
                        start or the end of the data and no valid frame starts inside them)
        garbage_bytes   bytes skipped while looking for a frame start
        bad_header      MAVLink 2 headers with unsupported incompat flags (dropped)
    At most one incomplete frame (<= 280 bytes) is kept between calls. A frame start whose declared length
    runs past the data received so far is treated as garbage as soon as a complete valid frame is found
    after it, so one corrupted length byte never holds back the frames behind it.

    keep_raw=True: after each feed(), `raw` holds the exact bytes of each returned frame (same order,
    signature included), e.g. for a .tlog.
    """

    __slots__ = (
        "_buf",
        "keep_raw",
        "raw",
        "_crc_extra",
        "frames",
        "v1_frames",
        "signed_frames",
        "bad_crc",
        "unknown_id",
        "garbage_bytes",
        "bad_header",
    )

    def __init__(self, crc_extra: dict[int, int] | None = None, keep_raw: bool = False) -> None:
        self._buf = bytearray()
        self.keep_raw = keep_raw
        self.raw: list[bytes] = []
        table = CRC_EXTRA if crc_extra is None else crc_extra
        self._crc_extra = {mid: bytes((ce,)) for mid, ce in table.items()}
        self.frames = 0
        self.v1_frames = 0
        self.signed_frames = 0
        self.bad_crc = 0
        self.unknown_id = 0
        self.garbage_bytes = 0
        self.bad_header = 0

    def stats(self) -> dict[str, int]:
        """The counters, as a dict."""
        return {
            "frames": self.frames,
            "v1_frames": self.v1_frames,
            "signed_frames": self.signed_frames,
            "bad_crc": self.bad_crc,
            "unknown_id": self.unknown_id,
            "garbage_bytes": self.garbage_bytes,
            "bad_header": self.bad_header,
        }

    @property
    def pending(self) -> int:
        """Bytes held back (an incomplete frame)."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial frame (e.g. after a reconnect); counters are kept."""
        self._buf.clear()

    def _check(self, buf: bytes | bytearray, i: int, n: int) -> tuple[int, ParsedFrame | None]:
        """Look at a frame start at i. Returns (frame length, frame) for a valid frame, (0, None) when
        incomplete, (-1, None) when not a valid frame (bad crc / header), (-2 - length, None) unknown id."""
        m = buf[i]
        hlen = _V2_HEADER_LEN if m == MAGIC_V2 else _V1_HEADER_LEN
        if n - i < hlen:
            return 0, None
        if m == MAGIC_V2 and buf[i + framing.V2_INCOMPAT] & ~_IFLAG_SIGNED:
            return -3, None
        flen = framing.frame_length(buf, i)
        if n - i < flen:
            return 0, None
        msgid, sysid, compid, seq = framing.header_at(buf, i)
        ce = self._crc_extra.get(msgid)
        if ce is None:
            return -2 - flen, None
        end = i + hlen + buf[i + framing.LEN]
        if _mcrf4xx(buf[i + 1 : end] + ce, 0xFFFF) != (buf[end] | (buf[end + 1] << 8)):
            return -1, None
        return flen, (msgid, sysid, compid, seq, bytes(buf[i + hlen : end]))

    def _valid_frame_after(self, buf: bytes | bytearray, i: int, stop: int, n: int) -> bool:
        """Whether a complete valid frame (ending within n) starts somewhere in (i, stop)."""
        j = i + 1
        while j < stop:
            j2 = buf.find(b"\xfd", j, stop)
            j1 = buf.find(b"\xfe", j, stop)
            if j2 < 0 and j1 < 0:
                return False
            j = j1 if j2 < 0 or (0 <= j1 < j2) else j2
            if self._check(buf, j, n)[0] > 0:
                return True
            j += 1
        return False

    def feed(self, data: bytes | bytearray | memoryview) -> list[ParsedFrame]:
        """Add received bytes; return the complete valid frames found, in order."""
        if self._buf:
            buf = self._buf
            buf += data
        else:  # the usual case: nothing held back, parse the received bytes in place
            buf = data if isinstance(data, bytes) else bytes(data)
        n = len(buf)
        out: list[ParsedFrame] = []
        keep_raw = self.keep_raw
        if keep_raw:
            raw = self.raw = []
        i = 0
        crc_extra = self._crc_extra
        hdr = _V2_HDR.unpack_from
        while i < n:
            m = buf[i]
            if m == MAGIC_V2 and n - i >= _V2_HEADER_LEN:
                # fast path: an unsigned MAVLink 2 frame of a known id with a good CRC
                plen, iflags, seq, sysid, compid, idlo, idhi = hdr(buf, i)
                end = i + _V2_HEADER_LEN + plen
                if not iflags and end + 2 <= n:
                    msgid = idlo | (idhi << 16)
                    ce = crc_extra.get(msgid)
                    if ce is not None:
                        body = buf[i + 1 : end] + ce
                        if _mcrf4xx(body, 0xFFFF) == (buf[end] | (buf[end + 1] << 8)):
                            out.append((msgid, sysid, compid, seq, bytes(buf[i + 10 : end])))
                            if keep_raw:
                                raw.append(bytes(buf[i : end + 2]))
                            i = end + 2
                            continue
            elif m != MAGIC_V2 and m != MAGIC_V1:
                j2 = buf.find(b"\xfd", i)
                j1 = buf.find(b"\xfe", i)
                if j2 < 0 and j1 < 0:
                    j = n
                elif j2 < 0:
                    j = j1
                elif j1 < 0:
                    j = j2
                else:
                    j = min(j1, j2)
                self.garbage_bytes += j - i
                i = j
                continue
            # the slow path: MAVLink 1, signed, incomplete, unknown id or bad CRC
            flen, frame = self._check(buf, i, n)
            if flen > 0:
                out.append(frame)
                if keep_raw:
                    raw.append(bytes(buf[i : i + flen]))
                if m == MAGIC_V1:
                    self.v1_frames += 1
                else:
                    self.signed_frames += 1
                i += flen
            elif flen == 0:  # incomplete: wait for more, unless a valid frame follows (then this is garbage)
                if self._valid_frame_after(buf, i, n, n):
                    self.garbage_bytes += 1
                    i += 1
                    continue
                break
            elif flen == -1:
                self.bad_crc += 1
                i += 1
            elif flen == -3:
                self.bad_header += 1
                i += 1
            else:  # unknown id: skip it whole when it is well delimited, else treat the magic as garbage
                e = i - 2 - flen
                if (e == n or buf[e] == MAGIC_V2 or buf[e] == MAGIC_V1) and not self._valid_frame_after(buf, i, e, n):
                    self.unknown_id += 1
                    i = e
                else:
                    self.garbage_bytes += 1
                    i += 1
        if buf is self._buf:
            if i:
                del buf[:i]
        elif i < n:
            self._buf = bytearray(buf[i:])
        self.frames += len(out)
        return out


_V2_HDR = struct.Struct("<xBBxBBBHB")  # len, incompat, seq, sysid, compid, msgid low 16, msgid high 8


# --- sim link frames --------------------------------------------------------------------------------------

SENSOR_FIELDS_UPDATED = (
    dialect.HIL_SENSOR_UPDATED_XACC
    | dialect.HIL_SENSOR_UPDATED_YACC
    | dialect.HIL_SENSOR_UPDATED_ZACC
    | dialect.HIL_SENSOR_UPDATED_XGYRO
    | dialect.HIL_SENSOR_UPDATED_YGYRO
    | dialect.HIL_SENSOR_UPDATED_ZGYRO
    | dialect.HIL_SENSOR_UPDATED_XMAG
    | dialect.HIL_SENSOR_UPDATED_YMAG
    | dialect.HIL_SENSOR_UPDATED_ZMAG
    | dialect.HIL_SENSOR_UPDATED_ABS_PRESSURE
    | dialect.HIL_SENSOR_UPDATED_PRESSURE_ALT
    | dialect.HIL_SENSOR_UPDATED_TEMPERATURE
)
"""HIL_SENSOR.fields_updated of every step: accel, gyro, mag, absolute pressure, pressure altitude and
temperature (no differential pressure: a multicopter has no airspeed sensor)."""

ODOMETRY_FRAME_ID = dialect.MAV_FRAME_LOCAL_NED
ODOMETRY_CHILD_FRAME_ID = dialect.MAV_FRAME_LOCAL_NED  # velocity in local NED (design.md section 1)
ODOMETRY_ESTIMATOR_TYPE = dialect.MAV_ESTIMATOR_TYPE_NAIVE  # simulator truth, no covariance feedback
ODOMETRY_QUALITY = 100  # truth
COVARIANCE_UNKNOWN = (math.nan,) + (0.0,) * 20  # MAVLink: NaN in the first element = unknown

_SENSOR_MSGIDS = (MSG_HIL_SENSOR, MSG_ODOMETRY, MSG_JOINT_STATE, MSG_CONTACT_WRENCH, MSG_DISTURBANCE_TRUTH)


# Where each SimSensorFrame field travels: (message, field) or (message, (fields...)) for a vector made
# of scalar fields. The decoder below is generated from this table and the codecs' field lists.
SENSOR_FRAME_FIELDS: dict[str, tuple[str, str | tuple[str, ...]]] = {
    "time_usec": ("HIL_SENSOR", "time_usec"),
    "accel_frd_m_s2": ("HIL_SENSOR", ("xacc", "yacc", "zacc")),
    "gyro_frd_rad_s": ("HIL_SENSOR", ("xgyro", "ygyro", "zgyro")),
    "mag_frd_gauss": ("HIL_SENSOR", ("xmag", "ymag", "zmag")),
    "abs_pressure_hpa": ("HIL_SENSOR", "abs_pressure"),
    "pressure_alt_m": ("HIL_SENSOR", "pressure_alt"),
    "temperature_c": ("HIL_SENSOR", "temperature"),
    "pos_ned_m": ("ODOMETRY", ("x", "y", "z")),
    "quat_ned_frd": ("ODOMETRY", "q"),
    "vel_ned_m_s": ("ODOMETRY", ("vx", "vy", "vz")),
    "omega_frd_rad_s": ("ODOMETRY", ("rollspeed", "pitchspeed", "yawspeed")),
    "q_rad": ("JOINT_STATE", "position"),
    "qd_rad_s": ("JOINT_STATE", "velocity"),
    "joint_torque_nm": ("JOINT_STATE", "torque"),
    "force_ee_ned_n": ("CONTACT_WRENCH", "force_ned"),
    "normal_force_n": ("CONTACT_WRENCH", "normal_force"),
    "in_contact": ("CONTACT_WRENCH", "in_contact"),
    "lumped_force_ned_n": ("DISTURBANCE_TRUTH", "lumped_force"),
    "lumped_torque_frd_nm": ("DISTURBANCE_TRUTH", "lumped_torque"),
    "ext_force_ned_n": ("DISTURBANCE_TRUTH", "ext_force"),
    "ext_torque_frd_nm": ("DISTURBANCE_TRUTH", "ext_torque"),
    "arm_force_ned_n": ("DISTURBANCE_TRUTH", "arm_force"),
}


def _build_sensor_decoder() -> Callable[[dict[int, bytes]], SimSensorFrame]:
    """Generate sensor_frame_from_payloads from SENSOR_FRAME_FIELDS and the codecs' layouts: each payload is
    unpacked once with its wire struct and the frame is built from the flat values (no per-message tuples)."""
    import dataclasses

    var = {
        "HIL_SENSOR": "hs", "ODOMETRY": "od", "JOINT_STATE": "js", "CONTACT_WRENCH": "cw",
        "DISTURBANCE_TRUTH": "dt",
    }  # fmt: skip
    names = [f.name for f in dataclasses.fields(SimSensorFrame)]
    if set(names) != set(SENSOR_FRAME_FIELDS):
        diff = set(names) ^ set(SENSOR_FRAME_FIELDS)
        raise RuntimeError(f"SENSOR_FRAME_FIELDS does not cover SimSensorFrame: {diff}")

    def ref(msg: str, field: str) -> tuple[int, int]:
        return _CODECS_BY_NAME[msg].flat[field]

    args = []
    for name in names:
        msg, fields = SENSOR_FRAME_FIELDS[name]
        v = var[msg]
        if isinstance(fields, str):
            o, n = ref(msg, fields)
            args.append(f"{v}[{o}:{o + n}]" if n else f"{v}[{o}]")
        else:
            idx = [ref(msg, f)[0] for f in fields]
            if idx == list(range(idx[0], idx[0] + len(idx))):
                args.append(f"{v}[{idx[0]}:{idx[-1] + 1}]")
            else:
                args.append("(" + ", ".join(f"{v}[{i}]" for i in idx) + ",)")
    lines = ["def sensor_frame_from_payloads(parts):"]
    ns: dict = {"_SF": SimSensorFrame, "CodecError": CodecError}
    for m, v in var.items():
        c = _CODECS_BY_NAME[m]
        # unpack only the payload's prefix that holds the fields the frame uses (not ODOMETRY's covariances)
        used = {"time_usec"}
        for msg, fields in SENSOR_FRAME_FIELDS.values():
            if msg == m:
                used.update([fields] if isinstance(fields, str) else fields)
        k = max(c.wire_fieldnames.index(f) for f in used) + 1
        prefix = struct.Struct("<" + "".join(c.wire_formats[:k]))
        ns[f"_U_{v}"] = prefix.unpack_from
        ns[f"_Z_{v}"] = bytes(prefix.size)
        lines += [
            f"    p = parts[{c.msgid}]",
            "    n = len(p)",
            f"    {v} = _U_{v}(p if n >= {prefix.size} else bytes(p) + _Z_{v}[n:])",
        ]
    times = [f"{v}[{ref(m, 'time_usec')[0]}]" for m, v in var.items()]
    lines += [
        f"    if not ({' == '.join(times)}):",
        f"        raise CodecError('sensor frame parts disagree on time_usec: %s' % (({', '.join(times)}),))",
        f"    return _SF({', '.join(args)})",
    ]
    src = "\n".join(lines) + "\n"
    exec(compile(src, "<protocol.codec sensor frame>", "exec"), ns)  # noqa: S102 - generated from the table
    fn = ns["sensor_frame_from_payloads"]
    fn.source = src
    return fn


sensor_frame_from_payloads = _build_sensor_decoder()
sensor_frame_from_payloads.__doc__ = """SimSensorFrame from {msgid: payload} of its five messages (CodecError
when they disagree on time_usec; KeyError when one is missing)."""

# The fields of the five sensor-frame messages that do not come from the SimSensorFrame (every time_usec is
# the frame's time_usec). Every message field must be in SENSOR_FRAME_FIELDS or here (checked at import).
SENSOR_FRAME_CONSTANTS: dict[tuple[str, str], object] = {
    ("HIL_SENSOR", "diff_pressure"): 0.0,
    ("HIL_SENSOR", "fields_updated"): SENSOR_FIELDS_UPDATED,
    ("HIL_SENSOR", "id"): 0,
    ("ODOMETRY", "frame_id"): ODOMETRY_FRAME_ID,
    ("ODOMETRY", "child_frame_id"): ODOMETRY_CHILD_FRAME_ID,
    ("ODOMETRY", "pose_covariance"): COVARIANCE_UNKNOWN,
    ("ODOMETRY", "velocity_covariance"): COVARIANCE_UNKNOWN,
    ("ODOMETRY", "reset_counter"): 0,
    ("ODOMETRY", "estimator_type"): ODOMETRY_ESTIMATOR_TYPE,
    ("ODOMETRY", "quality"): ODOMETRY_QUALITY,
}
SENSOR_FRAME_MESSAGES = ("HIL_SENSOR", "ODOMETRY", "JOINT_STATE", "CONTACT_WRENCH", "DISTURBANCE_TRUTH")


def _build_sensor_encoder() -> Callable[[SimSensorFrame, SeqState], bytes]:
    """Generate encode_sensor_frame from SENSOR_FRAME_FIELDS / SENSOR_FRAME_CONSTANTS and the codecs'
    layouts: the five frames are packed inline in one function (same bytes as the pack_* functions)."""
    source_of: dict[tuple[str, str], str] = {}
    loads: dict[str, str] = {}
    for k, (name, (msg, fields)) in enumerate(SENSOR_FRAME_FIELDS.items()):
        loads[name] = f"a{k}"
        if isinstance(fields, str):
            n = _CODECS_BY_NAME[msg].flat[fields][1]
            source_of[(msg, fields)] = f"*a{k}" if n else f"a{k}"
        else:
            for j, fld in enumerate(fields):
                source_of[(msg, fld)] = f"a{k}[{j}]"
    ns: dict = {"_H": _HEADER.pack, "_C16": _CRC16.pack, "_crc": _mcrf4xx}
    lines = ["def encode_sensor_frame(f, ss):"]
    lines += [f"    {var} = f.{name}" for name, var in loads.items()]
    lines += ["    seq = ss.seq", "    sysid = ss.sysid", "    compid = ss.compid", "    out = []"]
    for m_i, msg in enumerate(SENSOR_FRAME_MESSAGES):
        c = _CODECS_BY_NAME[msg]
        wire_args = []
        # a tail of the payload made of constants only is packed once, here (ODOMETRY's covariances)
        k_tail = len(c.wire_fieldnames)
        while k_tail > 0 and (msg, c.wire_fieldnames[k_tail - 1]) in SENSOR_FRAME_CONSTANTS:
            k_tail -= 1
        tail_values = []
        for fld in c.wire_fieldnames[k_tail:]:
            v = SENSOR_FRAME_CONSTANTS[(msg, fld)]
            tail_values += list(v) if c.flat[fld][1] else [v]
        tail = struct.pack("<" + "".join(c.wire_formats[k_tail:]), *tail_values)
        for fld in c.wire_fieldnames[:k_tail]:
            if fld == "time_usec":
                wire_args.append(loads["time_usec"])
                continue
            if (msg, fld) in source_of:
                wire_args.append(source_of[(msg, fld)])
            elif (msg, fld) in SENSOR_FRAME_CONSTANTS:
                cname = f"_K{m_i}_{fld}"
                ns[cname] = SENSOR_FRAME_CONSTANTS[(msg, fld)]
                wire_args.append(f"*{cname}" if c.flat[fld][1] else cname)
            else:
                raise RuntimeError(f"{msg}.{fld} is neither in SENSOR_FRAME_FIELDS nor SENSOR_FRAME_CONSTANTS")
        prefix = struct.Struct("<" + "".join(c.wire_formats[:k_tail]))
        assert prefix.size + len(tail) == c.size
        ns[f"_S{m_i}"] = prefix.pack
        ns[f"_T{m_i}"] = tail
        ns[f"_CE{m_i}"] = bytes((c.crc_extra,))
        lo, hi = c.msgid & 0xFFFF, c.msgid >> 16
        packed = f"_S{m_i}({', '.join(wire_args)})" + (f" + _T{m_i}" if tail else "")
        lines += [
            f"    p = ({packed}).rstrip(b'\\0') or b'\\0'",
            f"    h = _H(0xFD, len(p), 0, 0, seq, sysid, compid, {lo}, {hi}) + p",
            "    out.append(h)",
            f"    out.append(_C16(_crc(h[1:] + _CE{m_i}, 0xFFFF)))",
            "    seq = (seq + 1) & 0xFF",
        ]
    lines += ["    ss.seq = seq", "    return b''.join(out)"]
    src = "\n".join(lines) + "\n"
    exec(compile(src, "<protocol.codec sensor frame encoder>", "exec"), ns)  # noqa: S102 - generated
    fn = ns["encode_sensor_frame"]
    fn.source = src
    return fn


_encode_sensor_frame = _build_sensor_encoder()


def encode_sensor_frame(f: SimSensorFrame, ss: SeqState) -> bytes:
    """The frames of one physics step, concatenated: HIL_SENSOR (first: its time_usec is the clock),
    ODOMETRY, JOINT_STATE, CONTACT_WRENCH, DISTURBANCE_TRUTH; uses five sequence numbers. The same bytes
    as pymavlink packing the five messages (tests/protocol/test_codec.py)."""
    try:
        return _encode_sensor_frame(f, ss)
    except (struct.error, OverflowError, TypeError, IndexError) as exc:
        raise CodecError(f"cannot encode sensor frame at t={f.time_usec} us: {exc}") from exc


def decode_sensor_frame(data: bytes | Iterable[ParsedFrame]) -> SimSensorFrame:
    """The SimSensorFrame of one step, from the bytes encode_sensor_frame wrote or from parsed frames.
    Other messages are ignored; the last of each kind counts. CodecError when a part is missing or the
    parts disagree on time_usec."""
    frames = FrameParser().feed(data) if isinstance(data, bytes | bytearray | memoryview) else data
    parts = {}
    for fr in frames:
        if fr[0] in _SENSOR_SET:
            parts[fr[0]] = fr[4]
    if len(parts) != 5:
        missing = [codec_for(i).name for i in _SENSOR_MSGIDS if i not in parts]
        raise CodecError(f"sensor frame incomplete, missing {', '.join(missing)}")
    return sensor_frame_from_payloads(parts)


_SENSOR_SET = frozenset(_SENSOR_MSGIDS)


class SensorFrameAssembler:
    """Builds SimSensorFrames from a stream of parsed frames (the flight stack's side of the sim link).

    `add(frame) -> SimSensorFrame | None`: a HIL_SENSOR starts a step; the step is complete when JOINT_STATE,
    CONTACT_WRENCH and DISTURBANCE_TRUTH with the same time_usec have arrived (in any order). ODOMETRY is the
    pose measurement (design.md section 9: at its own rate, stamped with its capture time): the step takes the
    last ODOMETRY received before it completes, whatever its time_usec (held over the steps that have none;
    before the first one, the pose at the origin, level, at rest). Parts of another time_usec, or parts before
    any HIL_SENSOR, are dropped and counted in `mismatched`; a HIL_SENSOR that starts a new step before the
    previous one completed counts in `incomplete`. Messages that are not sensor-frame parts (GROUND_TRUTH among
    them: the flight stack never reads it) are ignored (return None; the caller handles them).
    """

    __slots__ = ("_t", "_parts", "_odom", "mismatched", "incomplete")

    def __init__(self) -> None:
        self._t: int | None = None
        self._parts: dict[int, bytes] = {}
        self._odom = _odometry_at_rest()
        self.mismatched = 0
        self.incomplete = 0

    @property
    def idle(self) -> bool:
        """No step half assembled."""
        return not self._parts

    def add(self, frame: ParsedFrame) -> SimSensorFrame | None:
        msgid = frame[0]
        if msgid not in _SENSOR_SET:
            return None
        payload = frame[4]
        if msgid == MSG_ODOMETRY:
            self._odom = bytes(payload) + _Z_ODOM[len(payload) :]
            return None
        if len(payload) >= 8:
            t = _time_usec_of(payload)[0]
        else:  # truncated: time_usec's high zero bytes were cut
            t = _time_usec_of(bytes(payload) + _Z8)[0]
        if msgid == MSG_HIL_SENSOR:
            if self._parts:
                self.incomplete += 1
            self._t = t
            self._parts = {msgid: payload}
            return None
        if t != self._t:
            self.mismatched += 1
            return None
        parts = self._parts
        parts[msgid] = payload
        if len(parts) == 4:
            self._parts = {}
            self._t = None
            parts[MSG_ODOMETRY] = _U64.pack(t) + self._odom[8:]  # the held pose, as a part of this step
            return sensor_frame_from_payloads(parts)
        return None


_time_usec_of = struct.Struct("<Q").unpack_from
_U64 = struct.Struct("<Q")
_Z8 = bytes(8)
_Z_ODOM = bytes(_CODECS_BY_NAME["ODOMETRY"].size)


@functools.cache
def _odometry_at_rest() -> bytes:
    """ODOMETRY's payload (full length) of SimSensorFrame(0): at the origin, level, at rest."""
    data = encode_sensor_frame(SimSensorFrame(0), SeqState(0, 0))
    odom = next(f[4] for f in FrameParser().feed(data) if f[0] == MSG_ODOMETRY)
    return bytes(odom) + _Z_ODOM[len(odom) :]


assert len(_SENSOR_MSGIDS) == 5


def encode_actuator_frame(f: SimActuatorFrame, ss: SeqState) -> bytes:
    """HIL_ACTUATOR_CONTROLS of one step (the flight stack's answer)."""
    c = f.controls
    if len(c) != N_CONTROLS:
        raise CodecError(f"controls must have {N_CONTROLS} values, got {len(c)}")
    try:
        return pack_hil_actuator_controls(ss, f.time_usec, c, f.mode, f.flags)
    except (struct.error, OverflowError, TypeError) as exc:
        raise CodecError(f"cannot encode actuator frame at t={f.time_usec} us: {exc}") from exc


def actuator_frame_from_payload(payload: bytes) -> SimActuatorFrame:
    """A SimActuatorFrame from the payload of a HIL_ACTUATOR_CONTROLS (as FrameParser gives it)."""
    t, controls, mode, flags = decode_hil_actuator_controls(payload)
    return SimActuatorFrame(time_usec=t, controls=controls, mode=mode, flags=flags)


def decode_actuator_frame(data: bytes | Iterable[ParsedFrame]) -> SimActuatorFrame:
    """A SimActuatorFrame from wire bytes (what encode_actuator_frame wrote) or from parsed frames; the last
    HIL_ACTUATOR_CONTROLS counts. CodecError when there is none."""
    frames = FrameParser().feed(data) if isinstance(data, bytes | bytearray | memoryview) else data
    payload = None
    for fr in frames:
        if fr[0] == MSG_HIL_ACTUATOR_CONTROLS:
            payload = fr[4]
    if payload is None:
        raise CodecError("no HIL_ACTUATOR_CONTROLS in data")
    return actuator_frame_from_payload(payload)
