"""Mission protocol (https://mavlink.io/en/services/mission.html), mission type MISSION only.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1) <- MISSION_ITEM_INT (MISSION_ITEM accepted too) ->
MISSION_ACK. Each item is validated on arrival; a bad one (unsupported command, unsupported frame, NaN or
out-of-range coordinates or parameters, wrong sequence) ends the upload with the matching MAV_MISSION_RESULT
and the stored mission stays as it was. The new mission replaces the old one only when it is complete.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT and MISSION_REQUEST (non-INT, answered
with MISSION_ITEM_INT as PX4 does) -> MISSION_ITEM_INT. MISSION_CLEAR_ALL, MISSION_SET_CURRENT,
MISSION_CURRENT (1 Hz stream and on every change), MISSION_ITEM_REACHED (from the navigator).

Timeouts and retries of an upload are in *wall* time: they protect a protocol exchange with a ground station
that lives in wall time (at --speed 0 the simulation may run 50x faster than any GCS can answer, so a
simulated-time timeout would fail every upload); they change no flight behaviour, only when a request is
repeated. A request is repeated after RETRY_S without the item, up to RETRIES times, then the upload is
cancelled (MISSION_ACK OPERATION_CANCELLED) and the old mission kept.

Items are stored as MISSION_ITEM_INT carries them: x, y degE7 for global frames, metres * 1e4 for
MAV_FRAME_LOCAL_NED; z metres (AMSL, relative to home, or local NED down as the frame says).
"""

from __future__ import annotations

import logging
import math
import time

from flightstack import navigator as navmod
from flightstack.commander import FlightMode
from flightstack.navigator import MissionItem, MissionRun
from protocol.mav import dialect

log = logging.getLogger(__name__)
M = dialect
MAX_ITEMS = 500
RETRY_S = 0.5
RETRIES = 5
SEV_WARNING = 4


def validate_item(it: MissionItem, params) -> tuple[int, str | None]:
    """MAV_MISSION_RESULT and reason for one item."""
    c = it.command
    if c not in navmod.SUPPORTED_MISSION_CMDS:
        return M.MAV_MISSION_UNSUPPORTED, f"command {c} not supported in missions"
    positional = c in navmod.NAV_POSITION_CMDS
    if positional and it.frame not in navmod.POSITION_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {it.frame} not supported for command {c}"
    if not positional and it.frame not in navmod.POSITION_FRAMES + (M.MAV_FRAME_MISSION,):
        return M.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {it.frame} not supported"
    for k, val in enumerate((it.param1, it.param2, it.param3, it.param4)):
        if math.isinf(val):
            return M.MAV_MISSION_INVALID_PARAM1 + k, f"param{k + 1} infinite"
    if positional:
        if math.isinf(it.z) or (math.isnan(it.z) and c not in (M.MAV_CMD_NAV_LAND,)):
            return M.MAV_MISSION_INVALID_PARAM7, "altitude not finite"
        if it.frame in navmod.LOCAL_FRAMES:
            if abs(it.x) > 1e4 * 1e4 or abs(it.y) > 1e4 * 1e4:
                return M.MAV_MISSION_INVALID_PARAM5_X, "local position beyond 10 km"
        else:
            if abs(it.x) > 900_000_000:
                return M.MAV_MISSION_INVALID_PARAM5_X, "latitude out of range"
            if abs(it.y) > 1_800_000_000:
                return M.MAV_MISSION_INVALID_PARAM6_Y, "longitude out of range"
        if c == M.MAV_CMD_NAV_LOITER_TIME and not (math.isfinite(it.param1) and it.param1 >= 0):
            return M.MAV_MISSION_INVALID_PARAM1, "loiter time must be >= 0"
        if c == M.MAV_CMD_NAV_WAYPOINT and not (math.isnan(it.param1) or it.param1 >= 0):
            return M.MAV_MISSION_INVALID_PARAM1, "hold time must be >= 0"
    fmax = min(params.get("ADM_F_MAX"), params.get("AM_FORCE_LIMIT"))
    if c == M.MAV_CMD_AM_SET_FORCE_TARGET and not (math.isfinite(it.param1) and 0 <= it.param1 <= fmax):
        return M.MAV_MISSION_INVALID_PARAM1, f"force outside [0, {fmax:g}] N"
    if c == M.MAV_CMD_AM_CONTACT_TASK:
        if not (math.isfinite(it.param1) and 0 <= it.param1 <= fmax):
            return M.MAV_MISSION_INVALID_PARAM1, f"force outside [0, {fmax:g}] N"
        for k, val in ((2, it.param2), (3, it.param3)):
            if not (math.isfinite(val) and abs(val) <= 100):
                return M.MAV_MISSION_INVALID_PARAM1 + k - 1, "slide displacement not finite or > 100 m"
        if not (math.isfinite(it.param4) and 0 <= it.param4 <= 2):
            return M.MAV_MISSION_INVALID_PARAM4, "slide speed outside [0, 2] m/s"
        if it.x not in (0, 1):
            return M.MAV_MISSION_INVALID_PARAM5_X, "retract must be 0 or 1"
    if c == M.MAV_CMD_AM_SET_CONTACT_PLANE:
        if it.param4 not in (0.0, 1.0):
            return M.MAV_MISSION_INVALID_PARAM4, "clear must be 0 or 1"
        if it.param4 == 0.0:
            if it.frame not in navmod.LOCAL_FRAMES:
                return M.MAV_MISSION_UNSUPPORTED_FRAME, "a contact plane's point is local NED (MAV_FRAME_LOCAL_NED)"
            try:
                navmod.ContactPlane.from_ned((it.param1, it.param2, it.param3), (it.x * 1e-4, it.y * 1e-4, it.z))
            except ValueError as exc:
                return M.MAV_MISSION_INVALID_PARAM1, str(exc)
    if c == M.MAV_CMD_AM_TRAJECTORY:
        if it.param1 not in (0.0, 1.0, 2.0, 3.0):
            return M.MAV_MISSION_INVALID_PARAM1, "trajectory type must be 0, 1, 2 or 3"
        for k, val in ((2, it.param2), (3, it.param3), (4, it.param4)):
            if not math.isfinite(val):
                return M.MAV_MISSION_INVALID_PARAM1 + k - 1, f"param{k} not finite"
        if it.x < 0:
            return M.MAV_MISSION_INVALID_PARAM5_X, "duration must be >= 0"
    return M.MAV_MISSION_ACCEPTED, None


def item_from_msg(msg) -> MissionItem:
    """MissionItem from MISSION_ITEM_INT, or from MISSION_ITEM (float lat/lon degrees, local metres)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = msg.x, msg.y
    else:
        if msg.frame in navmod.LOCAL_FRAMES:
            sx, sy = 1e4, 1e4
        elif msg.frame in navmod.POSITION_FRAMES:
            sx, sy = 1e7, 1e7
        else:
            sx, sy = 1.0, 1.0
        x = _to_i32(msg.x * sx)
        y = _to_i32(msg.y * sy)
    return MissionItem(
        msg.seq,
        msg.frame,
        msg.command,
        msg.current,
        msg.autocontinue,
        msg.param1,
        msg.param2,
        msg.param3,
        msg.param4,
        x,
        y,
        msg.z,
        getattr(msg, "mission_type", 0),
    )


def _to_i32(v: float) -> int:
    if not math.isfinite(v):
        return 0x7FFFFFFF  # marks "invalid": rejected by validate_item's range checks
    return int(max(-2147483648, min(2147483647, round(v))))


class MissionService:
    def __init__(self, vehicle) -> None:
        self.v = vehicle
        self.upload: dict | None = None  # link, partner, count, items, expected, last_req_wall, retries

    # --- helpers ------------------------------------------------------------------------------------
    def _ack(self, link, partner, result: int) -> None:
        self.v.send(M.MAVLink_mission_ack_message(partner[0], partner[1], result, 0), link)

    def _request(self) -> None:
        u = self.upload
        self.v.send(
            M.MAVLink_mission_request_int_message(u["partner"][0], u["partner"][1], u["expected"], 0), u["link"]
        )
        u["last_req"] = time.monotonic()

    def mission_current_msg(self):
        nav = self.v.navigator
        n = len(nav.mission)
        if n == 0:
            state = M.MISSION_STATE_NO_MISSION
        elif nav.mission_current >= n:
            state = M.MISSION_STATE_COMPLETE
        elif self.v.commander.mode == FlightMode.MISSION:
            state = M.MISSION_STATE_ACTIVE
        elif isinstance(nav.behaviour, MissionRun) or nav.mission_current > 0:
            state = M.MISSION_STATE_PAUSED
        else:
            state = M.MISSION_STATE_NOT_STARTED
        seq = min(nav.mission_current, max(0, n - 1)) if n else 0
        return M.MAVLink_mission_current_message(seq, n, state, 0)

    def set_current(self, seq: int):
        nav = self.v.navigator
        if not 0 <= seq < len(nav.mission):
            self.v.send(self.mission_current_msg())
            return M.MAV_RESULT_DENIED, f"Mission: no item {seq}"
        nav.mission_current = seq
        if self.v.commander.mode == FlightMode.MISSION and self.v.commander.s is not None:
            nav.set_behaviour(MissionRun(nav, self.v.commander.s))
        nav.outbox.mission_current_changed = True
        return M.MAV_RESULT_ACCEPTED, None

    # --- messages ------------------------------------------------------------------------------------------
    def handle(self, msg, link) -> None:
        t = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        if t == "MISSION_ACK":
            return
        if t == "MISSION_CURRENT" or t == "MISSION_ITEM_REACHED":
            return
        if mtype != M.MAV_MISSION_TYPE_MISSION and t in ("MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL"):
            if mtype == M.MAV_MISSION_TYPE_ALL and t == "MISSION_CLEAR_ALL":
                pass
            else:
                self.v.send(
                    M.MAVLink_mission_ack_message(partner[0], partner[1], M.MAV_MISSION_UNSUPPORTED, mtype), link
                )
                return
        if t == "MISSION_COUNT":
            self._start_upload(msg, link, partner)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, link, partner)
        elif t == "MISSION_REQUEST_LIST":
            self.v.send(M.MAVLink_mission_count_message(partner[0], partner[1], len(self.v.navigator.mission), 0), link)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(msg.seq, link, partner)
        elif t == "MISSION_CLEAR_ALL":
            self._clear()
            self._ack(link, partner, M.MAV_MISSION_ACCEPTED)
        elif t == "MISSION_SET_CURRENT":
            result, reason = self.set_current(msg.seq)
            if reason:
                self.v.text(SEV_WARNING, reason)

    def _clear(self) -> None:
        nav = self.v.navigator
        nav.mission = []
        nav.mission_current = 0
        nav.mission_id += 1
        c = self.v.commander
        if c.mode == FlightMode.MISSION and c.s is not None:
            c.set_mode(FlightMode.HOLD, "mission cleared")
        nav.outbox.mission_current_changed = True

    def _start_upload(self, msg, link, partner) -> None:
        n = msg.count
        if self.upload is not None and self.upload["partner"] != partner:
            self._ack(link, partner, M.MAV_MISSION_DENIED)
            self.v.text(SEV_WARNING, "Mission upload denied: another upload is running")
            return
        if n == 0:
            self.upload = None
            self._clear()
            self._ack(link, partner, M.MAV_MISSION_ACCEPTED)
            return
        if n > MAX_ITEMS:
            self.upload = None
            self._ack(link, partner, M.MAV_MISSION_NO_SPACE)
            self.v.text(SEV_WARNING, f"Mission rejected: {n} items, at most {MAX_ITEMS}")
            return
        self.upload = {
            "link": link,
            "partner": partner,
            "count": n,
            "items": [],
            "expected": 0,
            "last_req": 0.0,
            "retries": 0,
        }
        self._request()

    def _on_item(self, msg, link, partner) -> None:
        u = self.upload
        if u is None or u["partner"] != partner:
            return  # not uploading (or not with them): ignore, as PX4 does
        if msg.seq != u["expected"]:
            if msg.seq < u["expected"]:
                return  # a duplicate of an item we have
            self.upload = None
            self._ack(link, partner, M.MAV_MISSION_INVALID_SEQUENCE)
            self.v.text(SEV_WARNING, f"Mission rejected: item {msg.seq} out of sequence, kept the old mission")
            return
        it = item_from_msg(msg)
        result, reason = validate_item(it, self.v.params)
        if result != M.MAV_MISSION_ACCEPTED:
            self.upload = None
            self._ack(link, partner, result)
            self.v.text(SEV_WARNING, f"Mission rejected: item {msg.seq}: {reason}; kept the old mission")
            return
        u["items"].append(it)
        u["expected"] += 1
        u["retries"] = 0
        if u["expected"] < u["count"]:
            self._request()
            return
        self.upload = None
        nav = self.v.navigator
        nav.mission = u["items"]
        nav.mission_current = 0
        nav.mission_id += 1
        self._ack(link, partner, M.MAV_MISSION_ACCEPTED)
        c = self.v.commander
        if c.mode == FlightMode.MISSION and c.s is not None:
            nav.set_behaviour(MissionRun(nav, c.s))
        nav.outbox.mission_current_changed = True

    def _send_item(self, seq: int, link, partner) -> None:
        nav = self.v.navigator
        if not 0 <= seq < len(nav.mission):
            self._ack(link, partner, M.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = nav.mission[seq]
        self.v.send(
            M.MAVLink_mission_item_int_message(
                partner[0],
                partner[1],
                seq,
                it.frame,
                it.command,
                1 if seq == nav.mission_current else 0,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                0,
            ),
            link,
        )

    def update(self) -> None:
        """Per tick: repeat a lost request, cancel a dead upload (wall-time bounded, see module docstring)."""
        u = self.upload
        if u is None:
            return
        if time.monotonic() - u["last_req"] < RETRY_S:
            return
        if u["retries"] >= RETRIES:
            self.upload = None
            self._ack(u["link"], u["partner"], M.MAV_MISSION_OPERATION_CANCELLED)
            self.v.text(SEV_WARNING, "Mission upload timed out; kept the old mission")
            return
        u["retries"] += 1
        self._request()
