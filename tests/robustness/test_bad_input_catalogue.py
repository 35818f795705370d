"""A catalogue of bad input against the real processes over real UDP and TCP, each row with its expected answer.

One SITL (start_sitl.sh, instance 73 or $CATALOGUE_INSTANCE, --speed 0, no scenario) serves the whole table: the
rows of GROUND run while it is disarmed on the ground, then the vehicle arms and takes off to 3 m and the rows of AIR
run while it holds there; after every AIR row the vehicle must still be armed in HOLD within POS_TOL_M of where it held.
Expected answers follow PX4 (and the MAVLink microservice specs where PX4 leaves a choice):

    ack(RESULT, text)   COMMAND_ACK with that MAV_RESULT (and a STATUSTEXT containing `text`, if given)
    ignore              no answer at all (not ours, or undecodable)
    param_kept(NAME)    PARAM_VALUE still sent with the unchanged value, STATUSTEXT says why
    mission(RESULT)     MISSION_ACK with that MAV_MISSION_RESULT, the old mission kept
    text(SUBSTR)        the vehicle ignores the input and says so once in a STATUSTEXT

The sim-link rows run the real flight-stack process against a scripted simulator (the real plant, in this
process) that interleaves hostile bytes with the real sensor frames: the flight stack must answer every step
with the same actuator commands as in a clean run, and count what it dropped.
"""

from __future__ import annotations

import math
import os
import random
import re
import socket
import struct
import time
from dataclasses import dataclass

import numpy as np
import pytest

from protocol import codec, ids
from protocol.codec import FrameParser, SeqState
from protocol.mav import dialect
from tests.robustness.rig import NAN, Gcs, SitlRun, raw_v2
from tests.system.procs import Procs, read_log, wait_exit

M = dialect
INST = int(os.environ.get("CATALOGUE_INSTANCE", "73"))  # (61 is tests/gcs/test_gcs_e2e.py's)
POS_TOL_M = 0.05
LAT0, LON0 = 47.397742, 8.545594
INF = math.inf


# --- the shared vehicle -------------------------------------------------------------------------------------
class Vehicle:
    def __init__(self, tmp) -> None:
        self.procs = Procs()
        self.run = SitlRun(self.procs, tmp, INST, speed=0.0, name="cat")
        self.gcs: Gcs = self.run.gcs(heartbeat_hz=2.0)
        self.sysid = self.run.sysid
        assert self.gcs.wait("HEARTBEAT", timeout_s=90) is not None, self.run.text()[-3000:]
        self.hold_ned: tuple[float, float, float] | None = None
        self.home_alt: float | None = None

    def heartbeat(self):
        return self.gcs.wait("HEARTBEAT", timeout_s=10)

    def position(self):
        m = self.gcs.wait("LOCAL_POSITION_NED", timeout_s=10)
        return None if m is None else (m.x, m.y, m.z)

    def take_off(self) -> None:
        if self.hold_ned is not None:
            return
        g = self.gcs
        hp = g.wait("HOME_POSITION", timeout_s=5, since=0) or None
        gp = g.wait("GLOBAL_POSITION_INT", timeout_s=10)
        self.home_alt = (hp.altitude if hp is not None else gp.alt - gp.relative_alt) * 1e-3
        ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, ack
        ack = g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, self.home_alt + 3.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, (ack, g.texts())
        assert g.wait("STATUSTEXT", lambda m: "Takeoff complete" in m.text, timeout_s=90, since=0), g.texts()
        time.sleep(1.0)
        self.hold_ned = self.position()

    def close(self) -> None:
        self.run.close()
        self.procs.stop_all()


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    v = Vehicle(tmp_path_factory.mktemp("catalogue"))
    yield v
    v.close()
    text = v.run.text()
    assert "Traceback" not in text, text[-3000:]


# --- expectations -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    id: str
    send: object  # callable(Vehicle) -> index mark before sending (or None: use the mark taken here)
    expect: tuple

    def __repr__(self) -> str:
        return self.id


def cmd(command, *params, **kw):
    def send(v: Vehicle):
        p = [*params] + [0.0] * (7 - len(params))
        ts = kw.get("target", v.sysid)
        tc = kw.get("compid", 1)
        if kw.get("use_int"):
            v.gcs.send(lambda mav: mav.command_int_send(ts, tc, kw.get("frame", 0), command, 0, 0, *p[:4],
                                                        kw.get("x", 0), kw.get("y", 0), kw.get("z", 0.0)))
        else:
            v.gcs.send(lambda mav: mav.command_long_send(ts, tc, command, 0, *p))
    send.command = command  # type: ignore[attr-defined]
    return send


def raw(fn):
    """Send raw bytes fn(v) -> bytes to the vehicle's GCS-link socket."""
    def send(v: Vehicle):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.sendto(fn(v), ("127.0.0.1", ids.gcs_local_port(INST)))
        finally:
            s.close()
    return send


def ack(result, text=None):
    return ("ack", result, text)


IGNORE = ("ignore",)


def param_kept(name):
    return ("param_kept", name)


def mission(result):
    return ("mission", result)


def text(sub):
    return ("text", sub)


def _ll(n_m: float, e_m: float) -> tuple[int, int]:
    lat = LAT0 + math.degrees(n_m / 6_378_137.0)
    lon = LON0 + math.degrees(e_m / (6_378_137.0 * math.cos(math.radians(LAT0))))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def param_set(name, value, ptype=M.MAV_PARAM_TYPE_REAL32, target=None):
    def send(v: Vehicle):
        v.gcs.send(lambda mav: mav.param_set_send(v.sysid if target is None else target, 1, name.encode(), value,
                                                  ptype))
    return send


def upload(items, mtype=0, count=None):
    """A mission upload driven by this client: answers MISSION_REQUEST_INT with `items` (frame, cmd, p1..p4,
    x, y, z) until a MISSION_ACK arrives (checked by the expectation)."""
    def send(v: Vehicle):
        g = v.gcs
        i = g.mark()
        g.send(lambda mav: mav.mission_count_send(v.sysid, 1, len(items) if count is None else count, mtype))
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            r, j = g.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout_s=5, since=i,
                          with_index=True)
            if r is None or r.get_type() == "MISSION_ACK":
                return i
            i = j
            if r.seq >= len(items):
                return i
            fr, c, p1, p2, p3, p4, x, y, z = items[r.seq]
            g.send(lambda mav, r=r, fr=fr, c=c, p=(p1, p2, p3, p4), x=x, y=y, z=z:
                   mav.mission_item_int_send(v.sysid, 1, r.seq, fr, c, 0, 1, *p, x, y, z, mtype))
        return i
    send.returns_mark = True  # type: ignore[attr-defined]
    return send


def out_of_sequence(v: Vehicle):
    g = v.gcs
    i = g.mark()
    g.send(lambda mav: mav.mission_count_send(v.sysid, 1, 2, 0))
    g.wait("MISSION_REQUEST_INT", timeout_s=5, since=i)
    it = GOOD_MISSION[0]
    g.send(lambda mav: mav.mission_item_int_send(v.sysid, 1, 1, it[0], it[1], 0, 1, *it[2:6], it[6], it[7], it[8], 0))
    return i


out_of_sequence.returns_mark = True  # type: ignore[attr-defined]


def sp_local(mask, *vals, frame=M.MAV_FRAME_LOCAL_NED):
    def send(v: Vehicle):
        x = [*vals] + [0.0] * (11 - len(vals))
        v.gcs.send(lambda mav: mav.set_position_target_local_ned_send(0, v.sysid, 1, frame, mask, *x))
    return send


def att_target(q, thrust=0.5, mask=0):
    def send(v: Vehicle):
        v.gcs.send(lambda mav: mav.set_attitude_target_send(0, v.sysid, 1, mask, q, 0, 0, 0, thrust))
    return send


def signed_with_foreign_key(v: Vehicle) -> None:
    """A COMMAND_LONG signed with a key the vehicle does not know: a vehicle without signing accepts signed
    frames (MAVLink signing spec: 'a system that does not support signing ... accepts signed packets')."""
    mav = M.MAVLink(None, 250, 190)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    mav.signing.link_id = 3
    msg = M.MAVLink_command_long_message(v.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                         0, 0, 0, 0, 0, 0)
    # from the listening station's own socket: the ACK is addressed to system 250 and goes where 250 was heard
    v.gcs.send(lambda _mav: v.gcs.conn.port.sendto(bytes(msg.pack(mav)), ("127.0.0.1", ids.gcs_local_port(INST))))


signed_with_foreign_key.command = M.MAV_CMD_REQUEST_MESSAGE  # type: ignore[attr-defined]


def unknown_incompat(v: Vehicle) -> bytes:
    """A valid COMMAND_LONG (arm while armed would be accepted) with an unknown incompat flag: must be dropped."""
    msg = M.MAVLink_command_long_message(v.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    b = bytearray(msg.pack(M.MAVLink(None, 250, 190)))
    b[2] |= 0x04
    crc = codec.x25crc(bytes((msg.crc_extra,)), codec.x25crc(bytes(b[1:-2])))
    b[-2:] = struct.pack("<H", crc)
    return bytes(b)


GOOD_MISSION = [
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, *_ll(0, 0), 3.0),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LOITER_TIME, 1, 0, 0, NAN, *_ll(0, 0), 3.0),
    (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, *_ll(0.1, 0), 3.0),
]
LL = _ll(1, 1)
C = M

GROUND = [
    Case("cmd-takeoff-disarmed", cmd(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN),
         ack(C.MAV_RESULT_DENIED, "disarmed")),
    Case("cmd-land-on-ground", cmd(C.MAV_CMD_NAV_LAND), ack(C.MAV_RESULT_DENIED, "not flying")),
    Case("cmd-rtl-on-ground", cmd(C.MAV_CMD_NAV_RETURN_TO_LAUNCH), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-contact-disarmed", cmd(C.MAV_CMD_AM_CONTACT_TASK, 4.0, 0, 0, 0, 1), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-mission-start-empty", cmd(C.MAV_CMD_MISSION_START, 0, 0), ack(C.MAV_RESULT_DENIED, "no mission")),
    Case("cmd-arm-param1-2", cmd(C.MAV_CMD_COMPONENT_ARM_DISARM, 2.0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-arm-nan", cmd(C.MAV_CMD_COMPONENT_ARM_DISARM, NAN), ack(C.MAV_RESULT_DENIED)),
    # PX4: a disarm of a disarmed vehicle is "not changed", acknowledged ACCEPTED
    Case("cmd-disarm-while-disarmed", cmd(C.MAV_CMD_COMPONENT_ARM_DISARM, 0.0), ack(C.MAV_RESULT_ACCEPTED)),
    Case("cmd-reposition-on-ground", cmd(C.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, LAT0, LON0, 500.0),
         ack(C.MAV_RESULT_DENIED, "not flying")),
]

AIR = [
    # --- commands ---
    Case("cmd-other-system", cmd(C.MAV_CMD_NAV_LAND, target=INST + 30), IGNORE),
    Case("cmd-other-component", cmd(C.MAV_CMD_NAV_LAND, compid=77), IGNORE),
    Case("cmd-unknown-31999", cmd(31999, 1), ack(C.MAV_RESULT_UNSUPPORTED)),
    Case("cmd-unknown-calibration", cmd(C.MAV_CMD_PREFLIGHT_CALIBRATION, 1), ack(C.MAV_RESULT_UNSUPPORTED)),
    Case("cmd-arm-while-armed", cmd(C.MAV_CMD_COMPONENT_ARM_DISARM, 1), ack(C.MAV_RESULT_ACCEPTED)),
    Case("cmd-disarm-in-flight", cmd(C.MAV_CMD_COMPONENT_ARM_DISARM, 0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-takeoff-alt-inf", cmd(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, INF), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-set-mode-nan", cmd(C.MAV_CMD_DO_SET_MODE, NAN, 4, 3), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-set-mode-unknown-main", cmd(C.MAV_CMD_DO_SET_MODE, 1, 99, 0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-set-mode-manual-no-rc", cmd(C.MAV_CMD_DO_SET_MODE, 1, ids.PX4_MAIN_MANUAL, 0),
         ack(C.MAV_RESULT_DENIED, "not available")),
    Case("cmd-offboard-no-stream", cmd(C.MAV_CMD_DO_SET_MODE, 1, ids.PX4_MAIN_OFFBOARD, 0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-reposition-yaw-inf", cmd(C.MAV_CMD_DO_REPOSITION, -1, 0, 0, INF, NAN, NAN, NAN),
         ack(C.MAV_RESULT_DENIED)),
    Case("cmd-reposition-lat-95", cmd(C.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, 95.0, 8.5, 500.0),
         ack(C.MAV_RESULT_DENIED)),
    Case("cmd-reposition-geofence", cmd(C.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, LAT0 + 1.0, LON0, 500.0),
         ack(C.MAV_RESULT_DENIED, "geofence")),
    Case("cmd-reposition-below-home", cmd(C.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, NAN, NAN, 300.0),
         ack(C.MAV_RESULT_DENIED, "below home")),
    Case("cmd-int-reposition-body-frame", cmd(C.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, use_int=True,
                                              frame=C.MAV_FRAME_BODY_FRD, x=473977420, y=85455940, z=500.0),
         ack(C.MAV_RESULT_DENIED)),
    Case("cmd-force-nan", cmd(C.MAV_CMD_AM_SET_FORCE_TARGET, NAN), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-force-negative", cmd(C.MAV_CMD_AM_SET_FORCE_TARGET, -1.0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-force-500N", cmd(C.MAV_CMD_AM_SET_FORCE_TARGET, 500.0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-contact-slide-inf", cmd(C.MAV_CMD_AM_CONTACT_TASK, 4.0, INF, 0, 0, 1), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-contact-retract-3", cmd(C.MAV_CMD_AM_CONTACT_TASK, 4.0, 0, 0, 0, 3), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-trajectory-type-7", cmd(C.MAV_CMD_AM_TRAJECTORY, 7, 1, 0.5, 0, 10), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-plane-zero-normal", cmd(C.MAV_CMD_AM_SET_CONTACT_PLANE, 0, 0, 0, 0, 1, 0, -1),
         ack(C.MAV_RESULT_DENIED, "normal must not")),
    Case("cmd-plane-nan-point", cmd(C.MAV_CMD_AM_SET_CONTACT_PLANE, -1, 0, 0, 0, NAN, 0, -1),
         ack(C.MAV_RESULT_DENIED, "finite")),
    Case("cmd-plane-clear-2", cmd(C.MAV_CMD_AM_SET_CONTACT_PLANE, 0, 0, 1, 2, 0, 0, 0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-plane-ceiling", cmd(C.MAV_CMD_AM_SET_CONTACT_PLANE, 0, 0, 1, 0, 0, 0, -3),
         ack(C.MAV_RESULT_DENIED, "joint 1")),
    Case("cmd-trajectory-out-of-fence", cmd(C.MAV_CMD_AM_TRAJECTORY, 0, 1, 0.5, 1.0, 1000),
         ack(C.MAV_RESULT_DENIED)),
    Case("cmd-retract-no-task", cmd(C.MAV_CMD_AM_CONTACT_RETRACT), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-interval-inf", cmd(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ATTITUDE, INF),
         ack(C.MAV_RESULT_DENIED)),
    Case("cmd-interval-unknown-msg", cmd(C.MAV_CMD_SET_MESSAGE_INTERVAL, 99_999, 100_000),
         ack(C.MAV_RESULT_DENIED)),
    Case("cmd-request-unknown-msg", cmd(C.MAV_CMD_REQUEST_MESSAGE, 99_999), ack(C.MAV_RESULT_UNSUPPORTED)),
    Case("cmd-mission-start-beyond-end", cmd(C.MAV_CMD_MISSION_START, 7, 0), ack(C.MAV_RESULT_DENIED)),
    Case("cmd-set-current-beyond-end", cmd(C.MAV_CMD_DO_SET_MISSION_CURRENT, 50), ack(C.MAV_RESULT_DENIED)),
    # --- parameters ---
    Case("param-unknown-name", param_set("NO_SUCH_PARAM", 1.0), text("unknown parameter")),
    Case("param-nan", param_set("MPC_XY_VEL_MAX", NAN), param_kept("MPC_XY_VEL_MAX")),
    Case("param-inf", param_set("MPC_XY_VEL_MAX", INF), param_kept("MPC_XY_VEL_MAX")),
    Case("param-above-max", param_set("MPC_XY_VEL_MAX", 1e6), param_kept("MPC_XY_VEL_MAX")),
    Case("param-below-min", param_set("MIS_TAKEOFF_ALT", -5.0), param_kept("MIS_TAKEOFF_ALT")),
    Case("param-int-out-of-range", param_set("NAV_DLL_ACT", struct.unpack("<f", struct.pack("<i", 9))[0],
                                             C.MAV_PARAM_TYPE_INT32), param_kept("NAV_DLL_ACT")),
    Case("param-other-system", param_set("MPC_XY_VEL_MAX", 1.0, target=INST + 30), IGNORE),
    # --- missions ---
    Case("mission-unsupported-command",
         upload([GOOD_MISSION[0], (C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 31000, 0, 0, 0, 0, *LL, 3.0)]),
         mission(C.MAV_MISSION_UNSUPPORTED)),
    Case("mission-unsupported-frame",
         upload([GOOD_MISSION[0], (C.MAV_FRAME_BODY_FRD, C.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *LL, 3.0)]),
         mission(C.MAV_MISSION_UNSUPPORTED_FRAME)),
    Case("mission-alt-nan",
         upload([(C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *LL, NAN)]),
         mission(C.MAV_MISSION_INVALID_PARAM7)),
    Case("mission-param1-inf",
         upload([(C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_NAV_WAYPOINT, INF, 0, 0, 0, *LL, 3.0)]),
         mission(C.MAV_MISSION_INVALID_PARAM1)),
    Case("mission-lat-95",
         upload([(C.MAV_FRAME_GLOBAL_INT, C.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 950_000_000, LL[1], 500.0)]),
         mission(C.MAV_MISSION_INVALID_PARAM5_X)),
    Case("mission-force-nan",
         upload([(C.MAV_FRAME_MISSION, C.MAV_CMD_AM_SET_FORCE_TARGET, NAN, 0, 0, 0, 0, 0, 0.0)]),
         mission(C.MAV_MISSION_INVALID_PARAM1)),
    Case("mission-too-many-items", upload([], count=65535), mission(C.MAV_MISSION_NO_SPACE)),
    Case("mission-fence-type", upload([GOOD_MISSION[0]], mtype=C.MAV_MISSION_TYPE_FENCE),
         mission(C.MAV_MISSION_UNSUPPORTED)),
    Case("mission-out-of-sequence", out_of_sequence, mission(C.MAV_MISSION_INVALID_SEQUENCE)),
    # --- offboard setpoints (not in offboard: stored or refused, never flown; one STATUSTEXT per cause) ---
    Case("offboard-force-bit", sp_local(0b0000_0010_0000_0000, 5, 5, -5, 0, 0, 0, 1, 1, 1), text("force")),
    Case("offboard-global-frame", sp_local(0b0000_1111_1111_1000, 5, 5, -5, frame=C.MAV_FRAME_GLOBAL_INT),
         text("frame")),
    Case("offboard-mask-nothing", sp_local(0b0000_1101_1111_1111, 5, 5, -5), text("type_mask")),
    Case("offboard-pos-inf", sp_local(0b0000_1111_1111_1000, INF, 5, -5), text("inf")),
    Case("offboard-attitude-inf", att_target([INF, 0, 0, 0]), text("inf")),
    # --- signing (the vehicle runs without a key here; test_signing.py covers a keyed vehicle) ---
    Case("signing-foreign-key-unsigned-vehicle", signed_with_foreign_key, ack(C.MAV_RESULT_ACCEPTED)),
    Case("frame-unknown-incompat-flag", raw(unknown_incompat), IGNORE),
    # --- malformed frames ---
    Case("frame-garbage", raw(lambda v: bytes(random.Random(5).randbytes(300))), IGNORE),
    Case("frame-truncated", raw(lambda v: bytes(M.MAVLink_command_long_message(
        v.sysid, 1, C.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(M.MAVLink(None, 250, 190)))[:-5]), IGNORE),
    Case("frame-bad-crc", raw(lambda v: (lambda b: b[:-1] + bytes((b[-1] ^ 0xFF,)))(bytes(
        M.MAVLink_command_long_message(v.sysid, 1, C.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        .pack(M.MAVLink(None, 250, 190))))), IGNORE),
    Case("frame-unknown-id", raw(lambda v: raw_v2(0xABCDE, bytes(20), crc_extra=0)), IGNORE),
    Case("frame-huge-length", raw(lambda v: b"\xfd\xff\x00\x00\x00\xfa\xbe\x4c\x00\x00" + bytes(30)), IGNORE),
]


def _check(v: Vehicle, case: Case, mark: int) -> None:
    g = v.gcs
    kind = case.expect[0]
    if kind == "ack":
        command = case.send.command
        m = g.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s=10, since=mark)
        assert m is not None, f"{case.id}: no COMMAND_ACK"
        assert m.result == case.expect[1], f"{case.id}: result {m.result}, expected {case.expect[1]}"
        if case.expect[2]:
            t = g.wait("STATUSTEXT", lambda m: case.expect[2].lower() in m.text.lower(), timeout_s=5, since=mark)
            assert t is not None, f"{case.id}: no STATUSTEXT with {case.expect[2]!r}: {g.texts(mark)}"
    elif kind == "ignore":
        m = g.wait(["COMMAND_ACK", "MISSION_ACK", "PARAM_VALUE"], timeout_s=1.5, since=mark)
        assert m is None, f"{case.id}: answered {m}"
    elif kind == "param_kept":
        name = case.expect[1]
        m = g.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s=10, since=mark)
        assert m is not None, f"{case.id}: no PARAM_VALUE"
        before = v.params_before[name]
        assert m.param_value == before or (math.isnan(m.param_value) and math.isnan(before)), (m, before)
        assert g.wait("STATUSTEXT", lambda m: "rejected" in m.text, timeout_s=5, since=mark), g.texts(mark)
    elif kind == "mission":
        m = g.wait("MISSION_ACK", timeout_s=15, since=mark)
        assert m is not None, f"{case.id}: no MISSION_ACK"
        assert m.type == case.expect[1], f"{case.id}: MISSION_ACK {m.type}, expected {case.expect[1]}"
        cur = mission_download(v)
        assert cur == v.mission_before, f"{case.id}: the mission changed: {cur}"
    elif kind == "text":
        t = g.wait("STATUSTEXT", lambda m: case.expect[1] in m.text, timeout_s=5, since=mark)
        assert t is not None, f"{case.id}: no STATUSTEXT with {case.expect[1]!r}: {g.texts(mark)}"


def mission_download(v: Vehicle) -> list[tuple]:
    g = v.gcs
    i = g.mark()
    g.send(lambda mav: mav.mission_request_list_send(v.sysid, 1, 0))
    cnt = g.wait("MISSION_COUNT", timeout_s=10, since=i)
    assert cnt is not None, "no MISSION_COUNT"
    out = []
    for k in range(cnt.count):
        i = g.mark()
        g.send(lambda mav, k=k: mav.mission_request_int_send(v.sysid, 1, k, 0))
        it = g.wait("MISSION_ITEM_INT", lambda m, k=k: m.seq == k, timeout_s=10, since=i)
        assert it is not None
        out.append((it.command, it.x, it.y))
    g.send(lambda mav: mav.mission_ack_send(v.sysid, 1, 0, 0))
    return out


def _run(v: Vehicle, case: Case) -> None:
    if case.expect[0] == "param_kept":
        m = v.gcs.param_get(case.expect[1])
        assert m is not None
        v.params_before = {case.expect[1]: m.param_value}
    mark = v.gcs.mark()
    r = case.send(v)
    if getattr(case.send, "returns_mark", False) and r is not None:
        mark = min(mark, r)
    _check(v, case, mark)


@pytest.mark.parametrize("case", GROUND, ids=[c.id for c in GROUND])
def test_bad_input_on_the_ground(vehicle, case):
    _run(vehicle, case)
    hb = vehicle.heartbeat()
    assert hb is not None and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "the vehicle armed"


@pytest.fixture(scope="module")
def airborne(vehicle):
    vehicle.take_off()
    # a good mission on board, so that the mission rows can prove the old one is kept
    g = vehicle.gcs
    i = upload(GOOD_MISSION)(vehicle)
    a = g.wait("MISSION_ACK", timeout_s=10, since=i)
    assert a is not None and a.type == M.MAV_MISSION_ACCEPTED, a
    vehicle.mission_before = mission_download(vehicle)
    assert len(vehicle.mission_before) == 3
    return vehicle


@pytest.mark.parametrize("case", AIR, ids=[c.id for c in AIR])
def test_bad_input_in_the_air_leaves_the_hover_alone(airborne, case):
    v = airborne
    _run(v, case)
    hb = v.heartbeat()
    assert hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "disarmed"
    assert ids.px4_mode_split(hb.custom_mode) == (ids.PX4_MAIN_AUTO, ids.PX4_AUTO_LOITER), \
        f"mode changed: {ids.px4_mode_split(hb.custom_mode)}"
    p = v.position()
    assert p is not None and math.dist(p, v.hold_ned) < POS_TOL_M, (p, v.hold_ned)


def test_the_hover_held_through_the_whole_catalogue(airborne):
    v = airborne
    errs = [math.dist((m.x, m.y, m.z), v.hold_ned) for _, m in v.gcs.since("LOCAL_POSITION_NED")
            if m.time_boot_ms > 0]
    tail = errs[-200:]
    assert tail and max(tail) < POS_TOL_M, max(tail)
    assert v.run.proc.poll() is None, v.run.text()[-3000:]


# --- the sim link: a scripted simulator feeding the real flight stack -----------------------------------
SIM_INST = int(os.environ.get("CATALOGUE_SIM_INSTANCE", "74"))
STEPS_PER_PHASE = 150


def _sim_garbage(kind: str, rng: random.Random, t_us: int, ss: SeqState) -> bytes:
    if kind == "clean":
        return b""
    if kind == "random-bytes":
        return rng.randbytes(rng.randrange(1, 200))
    if kind == "unknown-id":
        return raw_v2(0xABCDE, rng.randbytes(30), sysid=1, compid=51, crc_extra=0)
    if kind == "bad-crc":
        b = bytearray(codec.encode(ss, "HIL_SENSOR", t_us + 500, *([0.0] * 13), 0))
        b[-1] ^= 0xFF
        return bytes(b)
    if kind == "truncated":
        b = codec.encode(ss, "HEARTBEAT", 0, 0, 0, 0, 0, 3)
        return b[: rng.randrange(1, len(b))]
    if kind == "v1-frame":
        return bytes(M.MAVLink_heartbeat_message(1, 0, 0, 0, 0, 3).pack(M.MAVLink(None, 1, 51), force_mavlink1=True))
    if kind == "stale-sensor":  # an older HIL_SENSOR (time going backwards): must not be a control tick
        return codec.encode(ss, "HIL_SENSOR", max(0, t_us - 5000), *([0.0] * 13), 0)
    if kind == "unknown-incompat":  # a valid HIL_SENSOR of the right time with an unknown incompat flag
        return raw_v2(M.MAVLINK_MSG_ID_HIL_SENSOR, bytes(64), sysid=1, compid=51, incompat=0x02)
    if kind == "huge-length":
        return b"\xfd\xff\x00\x00\x00\x01\x33\x00\x00\x00" + rng.randbytes(20)
    raise ValueError(kind)


SIM_CASES = ["random-bytes", "unknown-id", "bad-crc", "truncated", "v1-frame", "stale-sensor", "unknown-incompat",
             "huge-length"]


def _scripted_sim(port: int, kinds: list[str], seed: int) -> list[tuple]:
    """Serve the sim link on `port` with the real plant (hover from the ground, the 'hover' flight stack
    scenario), prepend the hostile bytes of each phase to the sensor frames, return every actuator answer."""
    from sitl import scenarios as sitl_scenarios
    from sitl import wire
    from sitl.params import load_sim_config
    from sitl.plant import Plant

    cfg, state = sitl_scenarios.setup("hover", load_sim_config(None, []))
    plant = Plant(cfg, np.random.default_rng(1))
    plant.reset(state)
    srv = socket.create_server(("127.0.0.1", port))
    srv.settimeout(60)
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    conn.settimeout(10)
    ss = SeqState(1, ids.SIM_COMPID)
    parser = FrameParser()
    rng = random.Random(seed)
    out = []
    try:
        for kind in kinds:
            for _ in range(STEPS_PER_PHASE):
                frame = wire.sensor_frame(plant)
                t = frame.time_usec
                data = codec.encode_sensor_frame(frame, ss)
                conn.sendall(_sim_garbage(kind, rng, t, ss) + data)
                act = None
                deadline = time.monotonic() + 10
                while act is None and time.monotonic() < deadline:
                    chunk = conn.recv(65536)
                    if not chunk:
                        raise AssertionError(f"flight stack closed the sim link in phase {kind}")
                    for p in parser.feed(chunk):
                        if p[0] == M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                            a = codec.actuator_frame_from_payload(p[4])
                            if a.time_usec == t:
                                act = a
                assert act is not None, f"no answer at t = {t} in phase {kind}"
                out.append((kind, t, tuple(act.controls)))
                inputs, _bad = wire.actuators_to_inputs(wire.round_actuator_frame(act))
                plant.step(inputs)
    finally:
        conn.close()
        srv.close()
    return out


@pytest.fixture(scope="module")
def sim_link_runs(tmp_path_factory):
    """A clean run and a hostile run of the same script, each against a fresh flight-stack process."""
    tmp = tmp_path_factory.mktemp("simlink")
    results = {}
    for name, kinds in (("clean", ["clean"] * (len(SIM_CASES) + 1)), ("hostile", ["clean", *SIM_CASES])):
        procs = Procs()
        log = tmp / f"{name}.log"
        n_steps = STEPS_PER_PHASE * len(kinds)
        try:
            p = procs.flightstack("--instance", str(SIM_INST), "--scenario", "hover", "--duration",
                                  str(n_steps / 1000.0 + 0.0005), "--stall-timeout", "10", log_path=log)
            answers = _scripted_sim(ids.sim_port(SIM_INST), kinds, seed=3)
            rc = wait_exit(p, 20)
        finally:
            procs.stop_all()
        results[name] = (answers, rc, read_log(log))
    return results


def _fs_counters(text: str) -> dict[str, int]:
    m = re.search(r"sim-link counters (\{.*?\})", text)
    assert m, text[-2000:]
    return {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", m.group(1))}


@pytest.mark.parametrize("kind", SIM_CASES)
def test_sim_link_garbage_is_dropped_and_the_control_unchanged(sim_link_runs, kind):
    clean, _, _ = sim_link_runs["clean"]
    hostile, rc, text = sim_link_runs["hostile"]
    assert "Traceback" not in text, text[-3000:]
    a = [x for x in hostile if x[0] == kind]
    k = SIM_CASES.index(kind) + 1
    b = clean[k * STEPS_PER_PHASE:(k + 1) * STEPS_PER_PHASE]
    assert len(a) == STEPS_PER_PHASE  # every step answered, in lockstep
    assert [x[1:] for x in a] == [x[1:] for x in b], f"{kind}: actuator outputs differ from the clean run"


def test_sim_link_garbage_is_counted(sim_link_runs):
    _, rc, text = sim_link_runs["hostile"]
    c = _fs_counters(text)
    assert c["ticks"] == STEPS_PER_PHASE * (len(SIM_CASES) + 1), c
    assert c["garbage_bytes"] > 0 and c["bad_crc"] > 0 and c["unknown_id"] > 0, c
    assert c["v1_frames"] >= STEPS_PER_PHASE, c
    assert c["bad_header"] >= STEPS_PER_PHASE, c
    _, rc_clean, text_clean = sim_link_runs["clean"]
    assert _fs_counters(text_clean)["garbage_bytes"] == 0
