"""MAVLink parameter protocol over the whole ParamStore (https://mavlink.io/en/services/parameter.html).

- PARAM_REQUEST_LIST: every parameter as PARAM_VALUE, PARAMS_PER_TICK per service tick (100 Hz) on the
  requesting link (a list of ~150 parameters takes ~20 ms of simulated time and never stalls a tick).
- PARAM_REQUEST_READ: by index (param_index >= 0) or by name (param_index = -1).
- PARAM_SET: validated by the store (range, finiteness, integer-ness). Accepted: the new value is broadcast
  as PARAM_VALUE on every link, and the store's subscribers (the controller) rebuild their gains at the next
  tick. Rejected (NaN, inf, out of range, not an integer): the value is unchanged, PARAM_VALUE with the
  current value is still sent, and a STATUSTEXT says why. Unknown name: STATUSTEXT only (there is no value to
  send; PX4 stays silent).

Integer parameters use PX4's bytewise encoding on the wire (the int32 bits carried in the float field,
param_type MAV_PARAM_TYPE_INT32), as MAVSDK and QGroundControl expect from a PX4 autopilot; AUTOPILOT_VERSION
advertises MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE. A PARAM_SET of an integer parameter with
param_type REAL32 (a tool that casts) is read as a plain float value.
"""

from __future__ import annotations

import math
import struct

from protocol.mav import dialect

M = dialect
PARAMS_PER_TICK = 80  # per service tick (flightstack.vehicle.SERVICE_EVERY_TICKS)
SEV_WARNING = 4

_F = struct.Struct("<f")
_I = struct.Struct("<i")
INT_TYPES = (
    M.MAV_PARAM_TYPE_INT8,
    M.MAV_PARAM_TYPE_UINT8,
    M.MAV_PARAM_TYPE_INT16,
    M.MAV_PARAM_TYPE_UINT16,
    M.MAV_PARAM_TYPE_INT32,
    M.MAV_PARAM_TYPE_UINT32,
)


def encode_int(v: int) -> float:
    """int32 -> the float whose bytes are the int's (PX4 bytewise encoding)."""
    return _F.unpack(_I.pack(int(v)))[0]


def decode_int(f: float) -> int:
    return _I.unpack(_F.pack(f))[0]


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


class ParamService:
    def __init__(self, vehicle) -> None:
        self.v = vehicle
        self.store = vehicle.params
        self._lists: dict[int, tuple[object, int]] = {}  # link id -> (link, next index)
        self.rejected_sets = 0

    def value_msg(self, index: int):
        d = self.store.definition(index)
        val = self.store.get(d.name)
        if d.type == "int":
            wire, ptype = encode_int(int(val)), M.MAV_PARAM_TYPE_INT32
        else:
            wire, ptype = float(val), M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(d.name.encode("ascii"), wire, ptype, len(self.store), index)

    def handle(self, msg, link) -> None:
        t = msg.get_type()
        v = self.v
        if getattr(msg, "target_component", 0) not in (0, v.compid):
            return
        if t == "PARAM_REQUEST_LIST":
            self._lists[id(link)] = (link, 0)
        elif t == "PARAM_REQUEST_READ":
            idx = msg.param_index
            if idx >= 0:
                if idx < len(self.store):
                    v.send(self.value_msg(idx), link)
                return
            name = _name(msg.param_id)
            if name in self.store:
                v.send(self.value_msg(self.store.index(name)), link)
            else:
                v.text(SEV_WARNING, f"Param read: unknown parameter {name!r}")
        elif t == "PARAM_SET":
            self._set(msg, link)

    def _set(self, msg, link) -> None:
        v = self.v
        name = _name(msg.param_id)
        if name not in self.store:
            self.rejected_sets += 1
            v.text(SEV_WARNING, f"Param set rejected: unknown parameter {name!r}")
            return
        d = self.store.definition(name)
        value = msg.param_value
        if d.type == "int" and msg.param_type in INT_TYPES:
            value = float(decode_int(value))
        reason = None
        if not math.isfinite(value):
            reason = f"{name}: value {value} is not finite"
        else:
            reason = self.store.set(name, value)
        if reason is not None:
            self.rejected_sets += 1
            v.text(SEV_WARNING, f"Param set rejected: {reason}")
        v.send(self.value_msg(self.store.index(name)))  # every link: a set is always followed by PARAM_VALUE

    def update(self) -> None:
        """Continue running list downloads (called once per service tick)."""
        if not self._lists:
            return
        n = len(self.store)
        done = []
        for key, (link, i) in self._lists.items():
            end = min(n, i + PARAMS_PER_TICK)
            for k in range(i, end):
                self.v.send(self.value_msg(k), link)
            if end >= n:
                done.append(key)
            else:
                self._lists[key] = (link, end)
        for key in done:
            del self._lists[key]
