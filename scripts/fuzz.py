#!/usr/bin/env python3
"""Bounded MAVLink fuzzer against a hovering SITL (issue 8).

Starts `scripts/start_sitl.sh --scenario hover` (instance --instance, --speed, default 1), waits until the
vehicle holds its 2 m hover target, then sends --packets hostile datagrams at --rate per second, alternating
between the vehicle's GCS-link socket (127.0.0.1:18570+N) and its API-link socket (127.0.0.1:14580+N): those are
the sockets the flight stack reads (14550 / 14540+N are where ground stations listen). Meanwhile a ground
station listens on the GCS port 14550, heartbeats at 1 Hz, and records HEARTBEAT and LOCAL_POSITION_NED.

Packet kinds (weighted, from one seeded generator):
  random      random bytes, 1..300 long
  random_id   a MAVLink 2 frame with a valid CRC of every message id of common and of the private dialect
              (cycled, so each id is sent), random payload bytes of a random legal length
  mutated     a message of a random id packed by pymavlink with extreme field values (NaN, +-inf, 0, type
              minimum/maximum, huge, random), addressed to the vehicle half of the time
  params      PARAM_SET with the vehicle's own parameter names and NaN / inf / out-of-range values
  truncated   a valid frame cut short, or its length byte raised (huge length, short data)
  bad_crc     a valid frame with one CRC byte flipped
  huge        MISSION_COUNT 65535, PARAM_REQUEST_READ index 65535 / -1, MISSION_REQUEST 65535, ...
  v1          MAVLink 1 frames (valid and garbled)
  signed      frames with the signed flag but a bogus signature, unknown incompat flags
Commands that could legitimately move the vehicle (land, mode changes, reposition, ...) are never sent with a
valid CRC to the vehicle: the fuzzer tests robustness, not obedience. Everything else is fair game.

Sim link: a fuzzing peer cannot join the flight stack's TCP connection, so the fuzzer opens *second*
connections to the simulator's port 4560+N and pushes garbage and forged HIL_ACTUATOR_CONTROLS through them
(the simulator must refuse them without disturbing the run). The flight stack's sim-link parser is fuzzed
with garbage interleaved into real frames by tests/robustness/test_bad_input_catalogue.py (a scripted
simulator), which is where that is meaningful.

Figures printed (and with --json as one object): packets sent (per kind), crashes (processes that died: must
be 0), the longest HEARTBEAT gap seen by the listening GCS in simulated time (must be < 1.5 s) and in wall time (must
be < 1.5 s when the SITL kept real time before the fuzzing, or always with --strict-wall; on a machine that runs
the lockstep slower than real time even undisturbed the wall clock measures the machine), the real-time factor
before and during the fuzzing, the hover position error (max
|pos - target| from LOCAL_POSITION_NED during the fuzzing, must be < 5 cm), and whether the vehicle still
answers a PARAM_REQUEST_READ after the storm. Exit status 0 when every criterion holds, 1 otherwise,
2 when the SITL did not start.

    scripts/fuzz.py                      # the CI-sized run (30,000 packets)
    scripts/fuzz.py --packets 1000000    # the long one

Loopback only; every loop is bounded in count and time.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing
import os
import pathlib
import queue
import random
import socket
import struct
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocol import codec, ids  # noqa: E402
from protocol.mav import dialect  # noqa: E402
from tests.robustness.rig import Gcs, SitlRun, Tracker, raw_v2  # noqa: E402
from tests.system.procs import Procs  # noqa: E402
from tests.udp import udp_drops  # noqa: E402

M = dialect
MAX_GAP_S = 1.5
MAX_HOVER_ERR_M = 0.05

# Commands that a correct vehicle would obey in a hover with plausible parameters: never sent validly to it.
MOVING_COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_DO_CHANGE_SPEED,
    M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_AM_SET_FORCE_TARGET,
    M.MAV_CMD_AM_CONTACT_TASK, M.MAV_CMD_AM_TRAJECTORY, M.MAV_CMD_AM_CONTACT_RETRACT, M.MAV_CMD_DO_SET_HOME,
    M.MAV_CMD_AM_SET_CONTACT_PLANE,
    M.MAV_CMD_SET_MESSAGE_INTERVAL,  # a valid one changes the very streams the listening GCS measures
}
POOL = 2000
REFRESH = 8
MOVING_MESSAGES = {M.MAVLINK_MSG_ID_SET_MODE}  # the deprecated SET_MODE message

KINDS = (("random", 20), ("random_id", 25), ("mutated", 25), ("params", 5), ("truncated", 8), ("bad_crc", 7),
         ("huge", 4), ("v1", 3), ("signed", 3))

_INT_RANGES = {
    "int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
    "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, 1e-45, 65535.0, -1.0, 1.0)


class PacketGenerator:
    """Hostile datagrams from one seed. `next()` -> (kind, bytes)."""

    def __init__(self, seed: int, sysid: int, param_names: list[str]) -> None:
        self.rng = random.Random(seed)
        self.sysid = sysid
        self.ids = sorted(M.mavlink_map)
        self._next_id = 0
        self.param_names = param_names or ["MPC_XY_VEL_MAX"]
        self.kinds = [k for k, w in KINDS for _ in range(w)]
        self.enc = M.MAVLink(None, 255, 190)
        self.enc.robust_parsing = True
        self._pool: list[bytes] = []

    # --- helpers ----------------------------------------------------------------------------------------
    def _target(self) -> int:
        r = self.rng.random()
        return self.sysid if r < 0.4 else (0 if r < 0.5 else self.rng.randrange(256))

    def _safe(self, msgid: int, payload: bytes) -> bool:
        """False when a valid frame with this payload could be a command a correct vehicle obeys."""
        if msgid in MOVING_MESSAGES:
            return False
        if msgid in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            cmd = struct.unpack_from("<H", payload + bytes(40), 28)[0]  # both: command right after 28 bytes
            return cmd not in MOVING_COMMANDS
        return True

    def _value(self, ftype: str, alen: int):
        rng = self.rng
        if ftype == "char":
            n = alen or 1
            return rng.randbytes(n) if rng.random() < 0.7 else b"\xff" * n
        if ftype in ("float", "double"):
            def one():
                return rng.choice(_FLOATS) if rng.random() < 0.8 else rng.uniform(-1e6, 1e6)
        else:
            lo, hi = _INT_RANGES[ftype]

            def one():
                r = rng.random()
                return lo if r < 0.25 else hi if r < 0.5 else 0 if r < 0.6 else rng.randint(lo, hi)
        if not alen:
            return one()
        if alen > 8:  # long arrays: one extreme value repeated, or a few values cycled (cheap)
            vals = [one() for _ in range(3)]
            return [vals[k % 3] for k in range(alen)]
        return [one() for _ in range(alen)]

    def _mutated_msg(self):
        cls = M.mavlink_map[self.rng.choice(self.ids)]
        vals = []
        for name, ftype, alen in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths, strict=True):
            if name == "target_system":
                vals.append(self._target())
            elif name == "command":
                c = self.rng.randrange(65536)
                while c in MOVING_COMMANDS:
                    c = self.rng.randrange(65536)
                vals.append(c)
            else:
                vals.append(self._value(ftype, alen))
        return cls(*vals)

    def _pack(self, msg) -> bytes | None:
        try:
            return bytes(msg.pack(self.enc))
        except Exception:  # noqa: BLE001 - a combination pymavlink refuses to pack is just skipped
            return None

    def _valid_frame(self) -> bytes:
        """A pymavlink-packed frame with extreme fields: from a pool of POOL frames, one in REFRESH calls
        freshly made (packing with pymavlink costs ~100 us; the pool keeps the sender cheap)."""
        if len(self._pool) >= POOL and self.rng.randrange(REFRESH):
            return self._pool[self.rng.randrange(POOL)]
        b = self._fresh_frame()
        if len(self._pool) < POOL:
            self._pool.append(b)
        else:
            self._pool[self.rng.randrange(POOL)] = b
        return b

    def _fresh_frame(self) -> bytes:
        while True:
            m = self._mutated_msg()
            if m.get_msgId() in MOVING_MESSAGES:
                continue
            b = self._pack(m)
            if b is not None:
                return b

    # --- kinds ----------------------------------------------------------------------------------------
    def random(self) -> bytes:
        rng = self.rng
        n = rng.randrange(1, 301)
        data = bytearray(rng.randbytes(n))
        if rng.random() < 0.3:
            data[0] = rng.choice((0xFD, 0xFE))  # looks like a frame start
        return bytes(data)

    def random_id(self) -> bytes:
        msgid = self.ids[self._next_id % len(self.ids)]
        self._next_id += 1
        cls = M.mavlink_map[msgid]
        size = cls.unpacker.size
        for _ in range(20):
            n = self.rng.randrange(1, size + 1)
            payload = self.rng.randbytes(n)
            if self._safe(msgid, payload):
                break
        else:  # SET_MODE: random fields, but addressed to a system that is not the vehicle
            payload = self.rng.randbytes(4) + bytes(((self.sysid + 100) % 256, 0))
        return raw_v2(msgid, payload, sysid=self.rng.randrange(1, 256), compid=self.rng.randrange(256),
                      seq=self.rng.randrange(256), crc_extra=cls.crc_extra)

    def mutated(self) -> bytes:
        return self._valid_frame()

    def params(self) -> bytes:
        rng = self.rng
        name = rng.choice(self.param_names).encode()
        value = rng.choice((math.nan, math.inf, -math.inf, 1e38, -1e38, 1e9, -1e9))
        ptype = rng.choice((M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT8, 0, 99))
        return bytes(M.MAVLink_param_set_message(self.sysid, 1, name, value, ptype).pack(self.enc))

    def truncated(self) -> bytes:
        b = bytearray(self._valid_frame())
        if self.rng.random() < 0.5 and len(b) > 3:
            return bytes(b[: self.rng.randrange(1, len(b))])
        b[1] = self.rng.choice((255, min(255, b[1] + 1 + self.rng.randrange(50))))  # huge length, short data
        return bytes(b)

    def bad_crc(self) -> bytes:
        b = bytearray(self._valid_frame())
        b[-1 - self.rng.randrange(2)] ^= 1 << self.rng.randrange(8)
        return bytes(b)

    def huge(self) -> bytes:
        rng = self.rng
        s = self.sysid
        ms = [
            M.MAVLink_mission_count_message(s, 1, 65535, rng.choice((0, 1, 2, 255))),
            M.MAVLink_param_request_read_message(s, 1, b"", rng.choice((-1, 32767, -32768, 0))),
            M.MAVLink_mission_request_int_message(s, 1, 65535, 0),
            M.MAVLink_mission_request_message(s, 1, 65535, 0),
            M.MAVLink_mission_item_int_message(s, 1, 65535, 0, 16, 0, 1, 0, 0, 0, 0, 2**31 - 1, 2**31 - 1, 1e38, 0),
            M.MAVLink_param_request_list_message(s, 1),
            M.MAVLink_mission_request_list_message(s, 1, rng.choice((0, 1, 2, 255))),
            M.MAVLink_command_long_message(s, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                           rng.choice((2**24 - 1, 99_999, 65_535)),  # ids nobody streams
                                           rng.choice((1.0, 0.0, -1.0, 1e38)), 0, 0, 0, 0, 0),
        ]
        return b"".join(bytes(m.pack(self.enc)) for m in rng.sample(ms, rng.randrange(1, 4)))

    def v1(self) -> bytes:
        rng = self.rng
        msgid = rng.choice([i for i in self.ids if i < 256])
        cls = M.mavlink_map[msgid]
        payload = rng.randbytes(cls.unpacker.size)
        if not self._safe(msgid, payload):
            payload = bytes(len(payload))
        hdr = bytes((0xFE, len(payload), rng.randrange(256), rng.randrange(1, 256), rng.randrange(256), msgid))
        crc = codec.x25crc(bytes((cls.crc_extra,)), codec.x25crc(payload, codec.x25crc(hdr[1:])))
        frame = bytearray(hdr + payload + struct.pack("<H", crc))
        if rng.random() < 0.5:
            frame[-1] ^= 0x55
        return bytes(frame)

    def signed(self) -> bytes:
        b = bytearray(self._valid_frame())
        if self.rng.random() < 0.5:
            b[2] |= 0x01  # signed flag, no room for a signature: the length no longer adds up
            return bytes(b) + self.rng.randbytes(13)
        b[2] |= self.rng.choice((0x02, 0x80, 0xFE))  # unknown incompat flags: must be dropped
        return bytes(b)

    def next(self) -> tuple[str, bytes]:
        kind = self.rng.choice(self.kinds)
        return kind, getattr(self, kind)()


def sim_link_intruder(port: int, rng: random.Random, budget_s: float) -> dict:
    """Open a second TCP connection to the simulator and push garbage and forged actuator frames through
    it. Returns what happened (connected / refused / bytes written)."""
    out = {"connections": 0, "bytes": 0, "closed_by_peer": 0, "refused": 0}
    ss = codec.SeqState(1, 1)
    from protocol.simlink import SimActuatorFrame

    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=1.0)
    except OSError:
        out["refused"] += 1
        return out
    out["connections"] += 1
    deadline = time.monotonic() + budget_s
    try:
        s.settimeout(0.2)
        while time.monotonic() < deadline:
            forged = codec.encode_actuator_frame(
                SimActuatorFrame(rng.randrange(0, 10**9), tuple(rng.choice((1.0, math.nan, -1.0)) for _ in range(16))),
                ss)
            data = rng.randbytes(rng.randrange(1, 512)) + forged
            s.sendall(data)
            out["bytes"] += len(data)
            time.sleep(0.01)
    except OSError:
        out["closed_by_peer"] += 1
    finally:
        s.close()
    return out


def _send_all(q, packets: int, seed: int, sysid: int, names: list[str], rate: float, targets: list, sim_port: int):
    """The sending loop (run in a child process): --packets datagrams at --rate, alternating between the
    targets, and a second connection to the simulator's port once a second. Puts (sent, per kind, intruders)."""
    gen = PacketGenerator(seed, sysid, names)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    per_kind: dict[str, int] = {}
    intr = {"connections": 0, "bytes": 0, "closed_by_peer": 0, "refused": 0}
    rng = random.Random(seed + 1)
    next_intrusion = t0 + 1.0
    wall_cap = t0 + 2.0 * packets / rate + 60.0
    batch = max(1, int(rate / 200))
    sent = 0
    try:
        while sent < packets and time.monotonic() < wall_cap:
            for _ in range(min(batch, packets - sent)):
                kind, data = gen.next()
                with contextlib.suppress(OSError):
                    tx.sendto(data, targets[sent % 2])
                per_kind[kind] = per_kind.get(kind, 0) + 1
                sent += 1
            if time.monotonic() >= next_intrusion:
                r = sim_link_intruder(sim_port, rng, 0.05)
                for k, v in r.items():
                    intr[k] += v
                next_intrusion = time.monotonic() + 1.0
            ahead = t0 + sent / rate - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
    finally:
        q.put((sent, per_kind, intr))


def vehicle_heartbeat_gaps(tlog: pathlib.Path, sysid: int, after_unix_s: float) -> dict:
    """The longest wall-time gap between the HEARTBEATs the vehicle itself sent after `after_unix_s`, from the
    tlog stamps of its gcs.tlog (what it wrote is what it sent; the same beat on both links counts once). Tells
    a vehicle that went quiet from a listener that lost datagrams. Empty when the log cannot be read."""
    from protocol.mav import mavutil  # noqa: PLC0415

    try:
        conn = mavutil.mavlink_connection(str(tlog), dialect="aerial_manipulator")
    except OSError:
        return {}
    stamps: list[float] = []
    while (m := conn.recv_match(type="HEARTBEAT")) is not None:
        # gcs.tlog also holds what the fuzzer sent: only a quadrotor's beat from the vehicle's ids is ours
        ours = (m.get_srcSystem(), m.get_srcComponent(), m.type) == (sysid, 1, dialect.MAV_TYPE_QUADROTOR)
        if ours and m._timestamp >= after_unix_s and (not stamps or m._timestamp - stamps[-1] > 0.2):
            stamps.append(m._timestamp)
    gap = max((b - a for a, b in zip(stamps[:-1], stamps[1:], strict=True)), default=0.0)
    return {"vehicle_heartbeats": len(stamps), "vehicle_heartbeat_gap_wall_s": round(gap, 3)}


def param_names(gcs: Gcs, timeout_s: float = 8.0) -> list[str]:
    """The vehicle's parameter names (for PARAM_SET with hostile values), from PARAM_REQUEST_LIST."""
    i = gcs.mark()
    gcs.send(lambda mav: mav.param_request_list_send(gcs.sysid, 1))
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = gcs.wait("PARAM_VALUE", timeout_s=1.0)
        if m is None or m.param_index == m.param_count - 1:
            break
    return sorted({m.param_id for _, m in gcs.since("PARAM_VALUE", i)})


def run(packets: int, seed: int, instance: int, rate: float, speed: float, log_dir: pathlib.Path,
        start_timeout_s: float = 120.0, quiet: bool = False) -> dict:
    procs = Procs()
    res: dict = {"packets": 0, "per_kind": {}, "instance": instance, "speed": speed, "rate": rate, "seed": seed}
    say = (lambda *a: None) if quiet else (lambda *a: print("[fuzz]", *a, file=sys.stderr, flush=True))
    try:
        fuzz_wall_s = packets / rate
        # simulated seconds: the climb, the fuzzing at up to --speed x wall time, margin; ended by SIGINT anyway
        duration = 10.0 + max(speed, 1.0) * (fuzz_wall_s + 30.0) if speed > 0 else 100_000.0
        sitl = SitlRun(procs, log_dir, instance, speed=speed, scenario="hover", duration=duration, name="sitl")
        gcs = sitl.gcs(heartbeat_hz=1.0)
        if gcs.wait("HEARTBEAT", timeout_s=start_timeout_s) is None:
            res["error"] = "no heartbeat from the vehicle: " + sitl.text()[-2000:]
            return res
        say("vehicle up; waiting for the hover to settle")
        ok = gcs.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms >= 7000, timeout_s=60, since=0)
        if ok is None:
            res["error"] = "the hover did not settle: " + sitl.text()[-2000:]
            return res
        first = gcs.since("LOCAL_POSITION_NED", 0)[0]
        rtf_before = (ok.time_boot_ms - first[1].time_boot_ms) * 1e-3 / max(1e-6, time.monotonic() - first[0])
        names = param_names(gcs)
        targets = [("127.0.0.1", ids.gcs_local_port(instance)), ("127.0.0.1", ids.api_local_port(instance))]

        def sim_now_ms() -> int:
            pos = gcs.since("LOCAL_POSITION_NED", max(0, gcs.mark() - 2000))
            return pos[-1][1].time_boot_ms if pos else ok.time_boot_ms

        t_sim0 = sim_now_ms()
        tracker = Tracker()
        gcs.tracker = tracker
        # the figures are tracked online: keep few messages, so that the listener's own heap (and its garbage
        # collector's pauses, which would stamp late heartbeats) stays small over a long run
        gcs.max_kept = 20_000
        drops0 = udp_drops(ids.GCS_PORT)
        say(f"fuzzing: {packets} packets at {rate:g}/s to {targets}, {len(names)} parameter names")
        # the sender runs in its own process: in this one it would starve the listening GCS of the GIL, and the
        # wall-clock stamps of the heartbeats would measure the fuzzer instead of the vehicle
        q: multiprocessing.Queue = multiprocessing.get_context("fork").Queue()
        sender = multiprocessing.get_context("fork").Process(
            target=_send_all, args=(q, packets, seed, sitl.sysid, names, rate, targets, ids.sim_port(instance)),
            daemon=True)
        t0, t_unix0 = time.monotonic(), time.time()  # tlog stamps are Unix time
        sender.start()
        out = None
        deadline = t0 + 2.0 * fuzz_wall_s + 90.0
        while out is None and time.monotonic() < deadline:
            with contextlib.suppress(queue.Empty):
                out = q.get(timeout=0.5)
        sender.join(timeout=5)
        if sender.is_alive():
            sender.kill()
        if out is None:
            res["error"] = "the sender process gave no result"
            return res
        sent, per_kind, intr = out
        fuzz_s = time.monotonic() - t0
        rtf = (sim_now_ms() - t_sim0) * 1e-3 / max(fuzz_s, 1e-6)
        time.sleep(1.5)  # let the last packets drain and one more heartbeat arrive
        gcs.tracker = None
        wall_gap, sim_gap = tracker.gap_wall_s, tracker.gap_sim_s
        err, n_pos = tracker.err_m, tracker.positions
        still = gcs.param_get(names[0] if names else "MPC_XY_VEL_MAX", timeout_s=10) is not None
        alive = sitl.proc.poll() is None
        drops1 = udp_drops(ids.GCS_PORT)
        res.update(rtf_before=round(rtf_before, 3), listener_rcvbuf_bytes=gcs.rcvbuf_bytes,
                   listener_kernel_drops=None if drops0 is None or drops1 is None else drops1 - drops0)
        res.update(packets=sent, per_kind=per_kind, fuzz_wall_s=round(fuzz_s, 2), sim_link_intrusions=intr,
                   heartbeats=tracker.heartbeats, heartbeat_gap_wall_s=round(wall_gap, 3),
                   heartbeat_gap_sim_s=round(sim_gap, 3), rtf=round(rtf, 3), hover_err_m=round(err, 6),
                   position_samples=n_pos, answers_after=still, crashes=0 if alive else 1,
                   gcs_bad_frames_seen=gcs.bad)
        procs.stop_all()
        res.update(vehicle_heartbeat_gaps(sitl.log_dir / "gcs.tlog", sitl.sysid, t_unix0))
        text = sitl.text()
        res["tracebacks"] = text.count("Traceback")
        res["sitl_refused_logged"] = text.count("refused")
        res["exceptions_logged"] = text.count("raised; ignored")
        if not alive:
            res["died"] = text[-3000:]
        return res
    finally:
        procs.stop_all()


def verdict(res: dict, strict_wall: bool = False) -> list[str]:
    """The failed criteria (empty: all hold).

    The HEARTBEAT gap is judged in simulated time (the vehicle's 1 Hz is simulated time, design.md 2). The
    wall-clock gap is judged too when the lockstep kept real time before the fuzzing (RTF >= 0.95 at --speed 1)
    or with --strict-wall: on a machine that cannot run the SITL at real time even undisturbed, the wall clock
    measures the machine, not the vehicle; the figures are printed either way."""
    fails = []
    if "error" in res:
        return [res["error"]]
    if res["crashes"]:
        fails.append(f"{res['crashes']} process(es) died")
    if res["heartbeat_gap_sim_s"] >= MAX_GAP_S:
        fails.append(f"HEARTBEAT gap {res['heartbeat_gap_sim_s']} s of simulated time >= {MAX_GAP_S}")
    keeps_real_time = res["speed"] == 1.0 and res.get("rtf_before", 0.0) >= 0.95
    if (strict_wall or keeps_real_time) and res["heartbeat_gap_wall_s"] >= MAX_GAP_S:
        fails.append(f"HEARTBEAT gap {res['heartbeat_gap_wall_s']} s of wall time >= {MAX_GAP_S}")
    if res["heartbeats"] < 2:
        fails.append("fewer than two heartbeats during the fuzzing")
    if res["position_samples"] == 0:
        fails.append("no LOCAL_POSITION_NED during the fuzzing")
    if res["hover_err_m"] >= MAX_HOVER_ERR_M:
        fails.append(f"hover error {res['hover_err_m']} m >= {MAX_HOVER_ERR_M}")
    if not res["answers_after"]:
        fails.append("the vehicle no longer answers PARAM_REQUEST_READ")
    if res["tracebacks"]:
        fails.append(f"{res['tracebacks']} traceback(s) in the process output")
    return fails


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--packets", type=int, default=30_000, help="datagrams to send (default 30000)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the packet generator (default 1)")
    ap.add_argument("--instance", type=int, default=70, help="SITL instance (ports +N; default 70)")
    ap.add_argument("--rate", type=float, default=3000.0, help="datagrams per wall second (default 3000)")
    ap.add_argument("--speed", type=float, default=1.0, help="SITL speed (default 1: wall-time heartbeat gaps)")
    ap.add_argument("--log-dir", default=None, help="keep the SITL logs here (default: a temporary folder)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    ap.add_argument("--strict-wall", action="store_true",
                    help="fail on a wall-clock HEARTBEAT gap >= 1.5 s even when the machine cannot keep real time")
    args = ap.parse_args(argv)
    if args.packets < 1 or args.rate <= 0 or not 0 <= args.instance <= 200:
        ap.error("--packets >= 1, --rate > 0, --instance in 0..200")
    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
        log_dir = pathlib.Path(args.log_dir) if args.log_dir else pathlib.Path(tmp)
        os.makedirs(log_dir, exist_ok=True)
        res = run(args.packets, args.seed, args.instance, args.rate, args.speed, log_dir, quiet=args.json)
    fails = verdict(res, args.strict_wall)
    res["failed"] = fails
    if args.json:
        print(json.dumps(res))
    else:
        if "error" in res:
            print(f"fuzz: ERROR {res['error']}")
            return 2
        print(f"packets sent        : {res['packets']} in {res['fuzz_wall_s']} s wall  {res['per_kind']}")
        print(f"crashes             : {res['crashes']}  (tracebacks in output: {res['tracebacks']}, "
              f"handler exceptions logged: {res['exceptions_logged']})")
        print(f"HEARTBEAT gap       : {res['heartbeat_gap_wall_s']} s wall, {res['heartbeat_gap_sim_s']} s simulated"
              f"  ({res['heartbeats']} heartbeats; speed {res['speed']:g}; real-time factor "
              f"{res['rtf_before']} before, {res['rtf']} during the fuzzing)")
        print(f"as the vehicle sent : longest gap {res.get('vehicle_heartbeat_gap_wall_s')} s wall between its own "
              f"HEARTBEATs ({res.get('vehicle_heartbeats')}, from its gcs.tlog)")
        print(f"listening GCS       : {res.get('listener_kernel_drops')} datagrams dropped by its kernel "
              f"receive buffer ({res.get('listener_rcvbuf_bytes')} bytes) during the fuzzing")
        print(f"hover position error: {res['hover_err_m'] * 1000:.2f} mm max over {res['position_samples']} samples")
        print(f"sim-link intruders  : {res['sim_link_intrusions']}")
        print(f"answers afterwards  : {res['answers_after']}")
        print("result              : " + ("PASS" if not fails else "FAIL: " + "; ".join(fails)))
    if "error" in res:
        return 2
    return 0 if not fails else 1


if __name__ == "__main__":
    sys.exit(main())
