"""The sim link's per-step path through the compiled framing of protocol.wirekernel.

- `FastEncoder(messages, source, consts)`: packs a fixed list of messages from one float64 vector in one
  compiled call. `source[(message, field)]` is the vector index (a tuple of indices for an array field) of
  each field; the others are constants. `SENSOR_ENCODER` packs the five sensor-frame messages from a
  sensor vector (below); `ANSWER_ENCODER` packs CONTROLLER_STATUS + HIL_ACTUATOR_CONTROLS.
- `FastParser(unpack)`: checks a received chunk of whole, unsigned MAVLink 2 frames of the hot messages and
  unpacks the ones named in `unpack`, in one call; anything else (MAVLink 1, signed, partial, unknown id, bad
  CRC) is left to protocol.codec.FrameParser, which counts it.
- Sensor vector: the fields of protocol.simlink.SimSensorFrame in declaration order, tuples flattened
  (`SENSOR_VECTOR_LEN` float64 values; `sensor_frame_from_vector` builds the object).

Same bytes as protocol.codec and pymavlink (tests/protocol/test_wirekernel.py).
"""

from __future__ import annotations

import numpy as np

from protocol import wirekernel as wk
from protocol.codec import (
    _CODECS_BY_NAME,
    HOT_MESSAGES,
    SENSOR_FRAME_CONSTANTS,
    SENSOR_FRAME_FIELDS,
    SENSOR_FRAME_MESSAGES,
    CodecError,
    SeqState,
)
from protocol.records import Field, Record
from protocol.simlink import N_CONTROLS, SENSOR_FRAME, SimActuatorFrame, SimSensorFrame

# --- the sensor vector ------------------------------------------------------------------------------------
# field -> (start, length or 0 for a scalar): the record protocol.simlink.SENSOR_FRAME
SENSOR_VECTOR_SLICES: dict[str, tuple[int, int]] = {
    f.name: (SENSOR_FRAME.slices[f.name].start, 0 if f.size == 1 else f.size) for f in SENSOR_FRAME.fields
}
SENSOR_VECTOR_LEN = SENSOR_FRAME.size


def _build_frame_from_vector():
    args = []
    for name, (o, n) in SENSOR_VECTOR_SLICES.items():
        if n:
            args.append("(" + ", ".join(f"v[{o + j}]" for j in range(n)) + ",)")
        elif name in ("time_usec", "in_contact"):
            args.append(f"int(v[{o}])")
        else:
            args.append(f"v[{o}]")
    src = f"def sensor_frame_from_vector(vec):\n    v = vec.tolist()\n    return _SF({', '.join(args)})\n"
    ns = {"_SF": SimSensorFrame}
    exec(compile(src, "<protocol.fastcodec sensor frame>", "exec"), ns)  # noqa: S102 - generated from the table
    return ns["sensor_frame_from_vector"]


sensor_frame_from_vector = _build_frame_from_vector()
sensor_frame_from_vector.__doc__ = "The SimSensorFrame of a sensor vector (float64, SENSOR_VECTOR_LEN values)."


def _build_vector_from_frame():
    lines, checks = [], []
    for name, (_, n) in SENSOR_VECTOR_SLICES.items():
        lines.append(f"    {name} = f.{name}")
        if n:
            checks.append(f"len({name}) != {n}")
    flat = ", ".join(f"*{name}" if n else name for name, (_, n) in SENSOR_VECTOR_SLICES.items())
    src = "def sensor_vector(f):\n" + "\n".join(lines) + "\n"
    src += f"    if {' or '.join(checks)}:\n        raise ValueError('sensor frame field of the wrong length')\n"
    src += f"    return _array(({flat},), _f64)\n"
    ns = {"_array": np.array, "_f64": np.float64}
    exec(compile(src, "<protocol.fastcodec sensor vector>", "exec"), ns)  # noqa: S102 - generated from the table
    return ns["sensor_vector"]


sensor_vector = _build_vector_from_frame()
sensor_vector.__doc__ = """The sensor vector of a frame (the inverse of sensor_frame_from_vector). A malformed frame
(a field of the wrong length or type) raises one of MALFORMED_FRAME."""

MALFORMED_FRAME = (TypeError, ValueError, AttributeError)
"""What sensor_vector raises for a malformed frame (and nothing else: any other exception is a fault)."""


# --- layouts ------------------------------------------------------------------------------------------------
def _wire_types(name: str) -> list[int]:
    out = []
    for tok in _CODECS_BY_NAME[name].wire_formats:
        n = int(tok[:-1]) if len(tok) > 1 else 1
        out += [wk.STRUCT_TYPE[tok[-1]]] * n
    return out


def _frame_bytes(name: str) -> int:
    return 12 + _CODECS_BY_NAME[name].size


class FastEncoder:
    """Packs `messages` (in that order, consecutive sequence numbers) from one float64 vector."""

    def __init__(self, messages: tuple[str, ...], source: dict, consts: dict) -> None:
        types, gather, cvals, nvals, self._names = [], [], [], [], []
        for msg in messages:
            c = _CODECS_BY_NAME[msg]
            wt = _wire_types(msg)
            g, k = [-1] * len(wt), [0.0] * len(wt)
            names = [""] * len(wt)
            for f in c.fieldnames:
                o, n = c.flat[f]
                slots = range(o, o + (n or 1))
                for s in slots:
                    names[s] = f"{msg}.{f}"
                if (msg, f) in source:
                    src = source[(msg, f)]
                    src = list(src) if isinstance(src, tuple | list) else [src]
                    if len(src) != len(slots):
                        raise RuntimeError(f"{msg}.{f}: {len(slots)} values, source gives {len(src)}")
                    for s, i in zip(slots, src, strict=True):
                        g[s] = int(i)
                elif (msg, f) in consts:
                    val = consts[(msg, f)]
                    vals = list(val) if n else [val]
                    for s, x in zip(slots, vals, strict=True):
                        k[s] = float(x)
                else:
                    raise RuntimeError(f"{msg}.{f} has neither a source index nor a constant")
            types += wt
            gather += g
            cvals += k
            nvals.append(len(wt))
            self._names += names
        self.messages = tuple(messages)
        self.types = np.array(types, np.int64)
        self.gather = np.array(gather, np.int64)
        self.consts = np.array(cvals, np.float64)
        self.nvals = np.array(nvals, np.int64)
        self.msgids = np.array([_CODECS_BY_NAME[m].msgid for m in messages], np.int64)
        self.crc_extra = np.array([_CODECS_BY_NAME[m].crc_extra for m in messages], np.int64)
        self.src_len = max([i + 1 for i in gather if i >= 0], default=0)
        self._buf = np.zeros(sum(_frame_bytes(m) for m in messages), np.uint8)
        self._tab = wk.pack_tables(self.gather, self.types, self.nvals, self.msgids, self.crc_extra)

    def encode(self, src: np.ndarray, ss: SeqState) -> bytes:
        """The frames, concatenated (uses len(messages) sequence numbers of ss). CodecError when a value
        cannot be carried (a finite float beyond float32, a non-integer or out-of-range integer)."""
        if src.dtype != np.float64 or src.ndim != 1 or src.shape[0] < self.src_len:
            raise CodecError(f"source vector must be float64 with {self.src_len} values")
        n, seq = wk.encode_packed(src, self._tab, self.consts, ss.seq, ss.sysid, ss.compid, self._buf)
        if n < 0:
            v = -1 - n
            g = self.gather[v]
            x = src[g] if g >= 0 else self.consts[v]
            raise CodecError(f"{self._names[v]} = {x!r} cannot be carried by its wire type")
        ss.seq = seq
        return self._buf[:n].tobytes()

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(table, constants, output buffer) for a compiled caller of wirekernel.encode_packed (the flight
        stack's compiled tick), which then raises no CodecError: a negative count means encode() would."""
        return self._tab, self.consts, self._buf


def _sensor_source() -> dict:
    src = {}
    for name, (msg, fields) in SENSOR_FRAME_FIELDS.items():
        o, n = SENSOR_VECTOR_SLICES[name]
        if isinstance(fields, str):
            src[(msg, fields)] = tuple(range(o, o + n)) if n else o
        else:
            for j, f in enumerate(fields):
                src[(msg, f)] = o + j
    for msg in SENSOR_FRAME_MESSAGES:  # every part carries the frame's time
        src[(msg, "time_usec")] = SENSOR_VECTOR_SLICES["time_usec"][0]
    return src


SENSOR_ENCODER = FastEncoder(SENSOR_FRAME_MESSAGES, _sensor_source(), SENSOR_FRAME_CONSTANTS)


def _xml_source(messages: tuple[str, ...]) -> tuple[dict, dict[str, list]]:
    """Source indices for messages whose fields follow each other in XML order (arrays flattened), and per
    message the index (scalar) or slice (array) of each field, in XML order."""
    src, where, k = {}, {}, 0
    for msg in messages:
        c = _CODECS_BY_NAME[msg]
        where[msg] = []
        for f, n in zip(c.fieldnames, c.array_lengths, strict=True):
            src[(msg, f)] = tuple(range(k, k + n)) if n else k
            where[msg].append(slice(k, k + n) if n else k)
            k += n or 1
    return src, where


_ANSWER = ("CONTROLLER_STATUS", "HIL_ACTUATOR_CONTROLS")
_answer_src, ANSWER_FIELDS = _xml_source(_ANSWER)
ANSWER_ENCODER = FastEncoder(_ANSWER, _answer_src, {})
"""CONTROLLER_STATUS then HIL_ACTUATOR_CONTROLS from one vector: each message's fields in XML order, arrays
flattened; ANSWER_FIELDS[message][i] is the index or slice of its i-th field (XML order)."""


def message_record(msg: str) -> Record:
    """A message's fields in XML order as a flat record (arrays flattened), the layout `_xml_source` gives."""
    c = _CODECS_BY_NAME[msg]
    return Record(msg, (Field(f, n or 1) for f, n in zip(c.fieldnames, c.array_lengths, strict=True)))


HIL_STATE = message_record("HIL_STATE_QUATERNION")
GROUND_TRUTH = message_record("GROUND_TRUTH")
HIL_GPS = message_record("HIL_GPS")
HIL_STATE_ENCODER = FastEncoder(("HIL_STATE_QUATERNION",), _xml_source(("HIL_STATE_QUATERNION",))[0], {})
HIL_GPS_ENCODER = FastEncoder(("HIL_GPS",), _xml_source(("HIL_GPS",))[0], {})
"""The simulator's HIL_STATE_QUATERNION and HIL_GPS from a vector of their fields in XML order (arrays
flattened, the records HIL_STATE and HIL_GPS): sitl.hil_messages fills it."""
assert HIL_STATE.size == HIL_STATE_ENCODER.src_len and HIL_GPS.size == HIL_GPS_ENCODER.src_len
ANSWER_STATUS_LEN = ANSWER_FIELDS["HIL_ACTUATOR_CONTROLS"][0]  # CONTROLLER_STATUS fills the vector up to here
_A_TIME, _A_CONTROLS, _A_MODE, _A_FLAGS = ANSWER_FIELDS["HIL_ACTUATOR_CONTROLS"]
ANSWER_ACTUATOR_SLOTS = (_A_TIME, _A_CONTROLS.start, _A_MODE, _A_FLAGS)  # time, first control, mode, flags


def put_status_fields(v: np.ndarray, fields) -> None:
    """Write CONTROLLER_STATUS fields (XML order, as the message constructor takes them) into answer vector v."""
    for where, value in zip(ANSWER_FIELDS["CONTROLLER_STATUS"], fields, strict=True):
        v[where] = value


def put_actuator_frame(v: np.ndarray, act: SimActuatorFrame) -> None:
    """Write an actuator frame into answer vector v (CodecError when it has not N_CONTROLS controls)."""
    c = act.controls
    if len(c) != N_CONTROLS:
        raise CodecError(f"controls must have {N_CONTROLS} values, got {len(c)}")
    v[_A_TIME] = act.time_usec
    v[_A_CONTROLS] = c
    v[_A_MODE] = act.mode
    v[_A_FLAGS] = act.flags


# --- parsing ------------------------------------------------------------------------------------------------
class FastParser:
    """`parse(data) -> number of frames, or wirekernel.NOT_SIMPLE`; after a count, `hdr[i]` = (msgid, sysid,
    compid, seq, start, length) of frame i and the frames of the `unpack` messages are unpacked into
    `vals`, message m's wire-order values from `slot[m]`."""

    MAX_FRAMES = 32

    def __init__(self, unpack: tuple[str, ...]) -> None:
        self.known_ids = np.array([_CODECS_BY_NAME[m].msgid for m in HOT_MESSAGES], np.int64)
        self.known_ce = np.array([_CODECS_BY_NAME[m].crc_extra for m in HOT_MESSAGES], np.int64)
        self.unpack_ids = np.array([_CODECS_BY_NAME[m].msgid for m in unpack], np.int64)
        types, start = [], []  # message m's wire types, and its values in `vals`, both from start[m]
        for m in unpack:
            start.append(len(types))
            types += _wire_types(m)
        self.types = np.array(types, np.int64)
        self.nvals = np.array([len(_wire_types(m)) for m in unpack], np.int64)
        self.start = np.array(start, np.int64)
        self.slot = dict(zip(unpack, start, strict=True))
        self.hdr = np.zeros((self.MAX_FRAMES, 6), np.int64)
        self.vals = np.zeros(len(types), np.float64)
        self._sections = (self.known_ids, self.known_ce, self.unpack_ids, self.types, self.nvals, self.start)
        self._tab = wk.pack_tables(*self._sections)

    def parse(self, data: bytes) -> int:
        buf = np.frombuffer(data, np.uint8)
        return wk.parse_packed(buf, buf.shape[0], self._tab, self.hdr, self.vals)

    def wire_slot(self, msg: str, field: str) -> int:
        """Index in `vals` of the first value of msg.field."""
        return self.slot[msg] + _CODECS_BY_NAME[msg].flat[field][0]


class SensorFrameParser(FastParser):
    """The flight stack's fast path: a received chunk that is exactly one sensor frame (HIL_SENSOR, JOINT_STATE,
    CONTACT_WRENCH, DISTURBANCE_TRUTH once each and in that order, one time_usec; ODOMETRY, HIL_STATE_QUATERNION,
    HIL_GPS and GROUND_TRUTH may come along) gives the SimSensorFrame; anything else gives None and goes to the
    general parser. ODOMETRY is held as protocol.codec.SensorFrameAssembler holds it: the frame has the pose of
    the last ODOMETRY this parser unpacked (whatever its time_usec), level at the origin before the first."""

    def __init__(self) -> None:
        super().__init__(SENSOR_FRAME_MESSAGES)
        idx = [0] * SENSOR_VECTOR_LEN
        for name, (msg, fields) in SENSOR_FRAME_FIELDS.items():
            o, n = SENSOR_VECTOR_SLICES[name]
            if isinstance(fields, str):
                s = self.wire_slot(msg, fields)
                for j in range(n or 1):
                    idx[o + j] = s + j
            else:
                for j, f in enumerate(fields):
                    idx[o + j] = self.wire_slot(msg, f)
        self.frame_index = np.array(idx, np.int64)
        # ODOMETRY is the pose measurement at its own rate, stamped with its capture time (design.md section 9):
        # optional, of any time; a chunk without one keeps the last one's values (vals holds them: hold)
        required = [m for m in SENSOR_FRAME_MESSAGES if m != "ODOMETRY"]
        self.time_slots = [self.wire_slot(m, "time_usec") for m in required]
        ids = [_CODECS_BY_NAME[m].msgid for m in required]
        optional = [_CODECS_BY_NAME[m].msgid for m in ("ODOMETRY", "HIL_STATE_QUATERNION", "HIL_GPS", "GROUND_TRUTH")]
        self.vals[self.wire_slot("ODOMETRY", "q")] = 1.0  # before the first pose: level (w = 1), at the origin
        self._sensor_tab = wk.pack_tables(*self._sections, ids, optional, self.time_slots, self.frame_index)
        self._fvec = np.zeros(SENSOR_VECTOR_LEN)
        self.frames = 0  # frames checked by the last successful sensor_frame() call

    def sensor_vector(self, data: bytes) -> np.ndarray | None:
        """The sensor vector of the frame in `data` (valid until the next call), or None."""
        buf = np.frombuffer(data, np.uint8)
        k = wk.parse_sensor_packed(buf, buf.shape[0], self._sensor_tab, self.hdr, self.vals, self._fvec)
        if k < 0:
            return None
        self.frames = k
        return self._fvec

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(table, hdr, vals, sensor vector) for a compiled caller of wirekernel.parse_sensor_packed (the
        flight stack's compiled lockstep loop); `frames` is then the caller's to count."""
        return self._sensor_tab, self.hdr, self.vals, self._fvec

    def sensor_frame(self, data: bytes) -> SimSensorFrame | None:
        vec = self.sensor_vector(data)
        return None if vec is None else sensor_frame_from_vector(vec)


class AnswerParser(FastParser):
    """The simulator's fast path: frames of the hot messages, HIL_ACTUATOR_CONTROLS unpacked."""

    def __init__(self) -> None:
        super().__init__(("HIL_ACTUATOR_CONTROLS",))
        c = _CODECS_BY_NAME["HIL_ACTUATOR_CONTROLS"]
        self._t = self.wire_slot("HIL_ACTUATOR_CONTROLS", "time_usec")
        self._c = self.wire_slot("HIL_ACTUATOR_CONTROLS", "controls")
        self._mode = self.wire_slot("HIL_ACTUATOR_CONTROLS", "mode")
        self._flags = self.wire_slot("HIL_ACTUATOR_CONTROLS", "flags")
        self.msgid = c.msgid

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
        """(table, hdr, vals, index of time_usec in vals, index of the first control in vals) for a compiled
        caller of wirekernel.parse_packed (the simulator's compiled lockstep loop)."""
        return self._tab, self.hdr, self.vals, self._t, self._c

    def actuator_frame(self) -> SimActuatorFrame | None:
        """The HIL_ACTUATOR_CONTROLS of the last parse (one per chunk: the last one counts); None when its
        time_usec is 2**53 or more, which float64 may not hold exactly (the general parser decides)."""
        v = self.vals.tolist()
        if v[self._t] >= 2**53:
            return None
        c = self._c
        return SimActuatorFrame(int(v[self._t]), tuple(v[c : c + N_CONTROLS]), int(v[self._mode]),
                                int(v[self._flags]))  # fmt: skip


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels now: a first compile takes seconds, longer than a
    lockstep peer waits, and must not land inside a timed run."""
    ss = SeqState(1, 1)
    data = SENSOR_ENCODER.encode(np.zeros(SENSOR_VECTOR_LEN), ss)
    SensorFrameParser().sensor_frame(data)
    FastParser(("HIL_SENSOR",)).parse(data)
    AnswerParser().parse(ANSWER_ENCODER.encode(np.zeros(ANSWER_ENCODER.src_len), ss))
