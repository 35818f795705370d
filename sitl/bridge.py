"""The simulator's side of the sim link: sensor frames out, actuator frames in, everything into sim.tlog.

Wire: the PX4 Simulator MAVLink API (design.md section 1). Each step the simulator sends HIL_SENSOR (its
time_usec is the clock), ODOMETRY, JOINT_STATE, CONTACT_WRENCH, DISTURBANCE_TRUTH, and at lower rates
HIL_STATE_QUATERNION (50 Hz) and HIL_GPS (10 Hz); it takes HIL_ACTUATOR_CONTROLS with the same time_usec.
Incoming bytes that are malformed, of unknown messages, or HIL_ACTUATOR_CONTROLS of another time_usec
are counted and dropped; nothing here raises on bad input except `LinkClosed` when the peer goes away.
"""

from __future__ import annotations

import logging
import time
from collections import deque

import numpy as np

from protocol import codec, fastcodec, ids
from protocol import syscalls as sc
from protocol.codec import FrameParser, SeqState
from protocol.links import RECV_CHUNK
from protocol.simlink import SimActuatorFrame
from protocol.tlog import TlogWriter
from sitl import hil_messages, wire
from sitl import lockstep_kernel as lk

log = logging.getLogger(__name__)

_NO_ANSWER = object()  # a chunk handled on the fast path that held no answer for this step


class SimBridge:
    """Encodes the plant's sensor frames onto a link, waits for the matching actuator frame, logs both ways.

    Counters (attributes): `stale_actuators` (HIL_ACTUATOR_CONTROLS of another time_usec), `other_messages`
    (valid messages that are not actuator frames: heartbeats, CONTROLLER_STATUS), `bad_controls` (NaN or
    out-of-range channels, clipped or zeroed), and the parser's own counters in `parser.stats()`.
    """

    def __init__(self, link, tlog: TlogWriter | None, sysid: int, compid: int = ids.SIM_COMPID) -> None:
        self.link = link
        self.tlog = tlog
        self.ss = SeqState(sysid, compid)
        self.parser = FrameParser(keep_raw=True)  # the exact bytes of each frame go to sim.tlog
        self._fast = fastcodec.AnswerParser()  # the usual chunk (whole frames, actuators last) in one call
        self._vec = np.zeros(fastcodec.SENSOR_VECTOR_LEN)
        self._hil_state = np.zeros(hil_messages.N_HIL_STATE)  # HIL_STATE_QUATERNION's fields (sitl.hil_messages)
        self._hil_gps = np.zeros(hil_messages.N_HIL_GPS)
        # the compiled loop's frames of a step: the sensor frame's five messages, HIL_STATE_QUATERNION, HIL_GPS
        self._tx = np.zeros(sum(e.kernel_args()[2].shape[0] for e in (
            fastcodec.SENSOR_ENCODER, fastcodec.HIL_STATE_ENCODER, fastcodec.HIL_GPS_ENCODER)), np.uint8)
        self.fast_chunks = 0  # received chunks handled on the fast path (profiling; not a link counter)
        self._queue: deque = deque()
        self._last_sent: tuple[int, bytes] | None = None
        self.stale_actuators = 0
        self.other_messages = 0
        self.bad_controls = 0
        self.peer_heartbeat = False
        self.decode_s = 0.0  # wall time spent parsing incoming bytes (profiling)
        self._tlog_buf: list[bytes] = []  # this step's packets, both ways: one write per step
        self.tlog_s = 0.0  # writing sim.tlog
        self.sense_s = 0.0  # sampling the sensors and building the frame
        self.encode_s = 0.0  # encoding the frame's messages
        self.io_s = 0.0  # inside the sim link's send and receive calls (waiting for the answer included)
        self._rx_pending: bytes | None = None  # bytes the compiled loop received and left to the parser
        self._unsent = b""  # the rest of a frame the compiled loop sent only in part (send_rest sends it)
        self._rx = np.zeros(RECV_CHUNK, np.uint8)
        self._log_buf = np.zeros(RECV_CHUNK + 4096 + 8 * 64, np.uint8)  # one step's records, both ways
        self._istats = np.zeros(lk.N_ISTATS, np.int64)
        self._fstats = np.zeros(lk.N_FSTATS)
        self._ws = sc.wait_state()  # the compiled loop's waits on the sim link, from one call to the next
        self.compiled_steps = 0  # steps done by the compiled loop (profiling)

    # -- out -------------------------------------------------------------------------------------------
    def send_sensor_frame(self, plant, resend: bool = False) -> None:
        """Send the frame of the plant's current step (re-sending the same bytes when `resend`)."""
        t_us = plant.t_us
        if resend and self._last_sent is not None and self._last_sent[0] == t_us:
            data = self._last_sent[1]
        else:
            t0 = time.perf_counter()
            vec = self._vec
            wire.sensor_frame_vector(plant, vec)
            t1 = time.perf_counter()
            data = fastcodec.SENSOR_ENCODER.encode(vec, self.ss)
            if t_us % ids.HIL_STATE_PERIOD_US == 0:
                lat, lon, alt_m = wire.geodetic(plant)
                hil_messages.hil_state_vector(vec, lat, lon, alt_m, self._hil_state)
                data += fastcodec.HIL_STATE_ENCODER.encode(self._hil_state, self.ss)
            if t_us % ids.HIL_GPS_PERIOD_US == 0:
                lat, lon, alt_m = wire.geodetic(plant)
                hil_messages.hil_gps_vector(vec, lat, lon, alt_m, self._hil_gps)
                data += fastcodec.HIL_GPS_ENCODER.encode(self._hil_gps, self.ss)
            self._last_sent = (t_us, data)
            self.sense_s += t1 - t0
            self.encode_s += time.perf_counter() - t1
        self._timed_send(data)
        if self.tlog is not None and not resend:
            self._tlog_buf.extend(self._split(data))

    def _split(self, data: bytes) -> list[bytes]:
        """Cut our own concatenated frames at their boundaries (for one tlog record each)."""
        out, i, n = [], 0, len(data)
        while i < n:
            ln = data[i + 1] + 12  # unsigned MAVLink 2: header 10 + payload + crc 2
            out.append(data[i:i + ln])
            i += ln
        return out

    # -- in --------------------------------------------------------------------------------------------
    def wait_actuators(self, t_us: int, timeout_s: float) -> SimActuatorFrame | None:
        """The HIL_ACTUATOR_CONTROLS answering step t_us, or None when none came within timeout_s (wall).

        Raises protocol.links.LinkClosed when the peer closed the link."""
        deadline = time.monotonic() + timeout_s
        while True:
            while self._queue:
                parsed, raw = self._queue.popleft()
                act = self._handle(parsed, raw, t_us)
                if act is not None:
                    self.flush_tlog(t_us)
                    return act
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return None
            data, self._rx_pending = self._rx_pending or self._timed_recv(remaining), None
            if data:
                t0 = time.perf_counter()
                if not self._queue and not self.parser.pending:
                    act = self._fast_path(data, t_us)
                    if act is not None:
                        self.decode_s += time.perf_counter() - t0
                        if act is not _NO_ANSWER:
                            self.flush_tlog(t_us)
                            return act
                        continue
                self._queue.extend(zip(self.parser.feed(data), self.parser.raw, strict=True))
                self.decode_s += time.perf_counter() - t0

    def _timed_send(self, data: bytes) -> None:
        t0 = time.perf_counter()
        try:
            self.link.send(data)
        finally:
            self.io_s += time.perf_counter() - t0

    def _timed_recv(self, timeout_s: float) -> bytes:
        t0 = time.perf_counter()
        try:
            return self.link.recv(timeout_s)
        finally:
            self.io_s += time.perf_counter() - t0

    # -- compiled steps --------------------------------------------------------------------------------
    def compiled_ready(self) -> bool:
        """Whether `run_compiled` may take the next steps: a TCP peer is connected and nothing received
        is waiting for the Python parser."""
        fd = getattr(self.link, "peer_fd", None)
        return (fd is not None and fd() is not None and not self._queue and not self.parser.pending
                and self._rx_pending is None)  # fmt: skip

    def run_compiled(self, plant, n_max: int, poll_s: float, slow_s: float) -> tuple[int, bool, dict]:
        """Up to n_max whole lockstep steps in one compiled call (sitl.lockstep_kernel), exactly as
        send_sensor_frame, wait_actuators and step_plant would do them. Returns (steps done, pending, runner
        profile increments): `pending` when the step after them has its frame sent (or partly sent) and its
        answer is left to `wait_actuators`, which then starts with any bytes the loop received (after
        `send_rest`, for a frame that went out only in part)."""
        sensors = plant.sensors
        # a decimated sim.tlog: the compiled loop writes none (the runner ends its calls before each kept step)
        tlog_fd = self.tlog.fileno() if self.tlog is not None and self.tlog.every_us <= 0 else None
        rows = lk.noise_rows(plant.t_us, plant.dt_us, n_max)
        reason, done, rows_used, seq, n_tx, sent, n_rx = self._run_kernel(
            plant, n_max, self.link.peer_fd(), -1 if tlog_fd is None else tlog_fd, max(1, int(poll_s * 1000)),
            slow_s, sensors.draw_block(rows))  # fmt: skip
        ist, fst = self._istats, self._fstats
        tx = self._tx
        sensors.commit_block(rows_used)
        plant.advanced_by(done)
        self.ss.seq = seq
        self.compiled_steps += done
        self.link.count_io(int(ist[lk.I_BYTES_IN]), int(ist[lk.I_BYTES_OUT]))
        if self.tlog is not None:
            self.tlog.note_written(int(ist[lk.I_TLOG_RECORDS]), int(ist[lk.I_TLOG_ERRORS]))
        self.parser.frames += int(ist[lk.I_FRAMES_IN])
        self.fast_chunks += int(ist[lk.I_CHUNKS])
        self.other_messages += int(ist[lk.I_OTHER])
        self.peer_heartbeat = self.peer_heartbeat or ist[lk.I_HEARTBEATS] > 0
        self.sense_s += fst[lk.F_SENSE]
        self.encode_s += fst[lk.F_ENCODE]
        self.decode_s += fst[lk.F_DECODE]
        self.tlog_s += fst[lk.F_TLOG]
        self.io_s += fst[lk.F_IO]
        if ist[lk.I_BAD_CONTROLS]:
            self.bad_controls += int(ist[lk.I_BAD_CONTROLS])
            if self.bad_controls <= 5:
                log.warning("actuator frame at t = %d us had %d non-finite or out-of-range channels",
                            plant.t_us - plant.dt_us, int(ist[lk.I_BAD_CONTROLS]))
        pending = reason in (lk.PENDING_WAIT, lk.PENDING_RX, lk.PENDING_SEND)
        if pending:
            data = tx[:n_tx].tobytes()
            self._last_sent = (plant.t_us, data)
            if self.tlog is not None:
                self._tlog_buf.extend(self._split(data))
            self._unsent = data[sent:]
            if reason == lk.PENDING_RX:
                self._rx_pending = self._rx[:n_rx].tobytes()
        prof = {"sense_encode": fst[lk.F_SENSE_ENCODE], "wait": fst[lk.F_WAIT], "physics": fst[lk.F_PHYSICS],
                "longest_wait": fst[lk.F_LONGEST_WAIT], "longest_wait_t_us": int(ist[lk.I_LONGEST_WAIT_T_US]),
                "slow_steps": int(ist[lk.I_SLOW_STEPS])}  # fmt: skip
        return done, pending, prof

    def send_rest(self) -> None:
        """Send what the compiled loop left unsent of its last frame (LinkClosed when the peer has gone)."""
        data, self._unsent = self._unsent, b""
        if data:
            self._timed_send(data)

    def warm_up_compiled(self, plant) -> None:
        """Compile (or load from numba's cache) the compiled loop now, with no step to take: a first-time
        compile takes seconds, longer than a lockstep peer waits."""
        self._run_kernel(plant, 0, -1, -1, 1, 1.0, np.zeros((1, lk.N_NOISE)))
        lk.noise_rows(0, 1000, 0)  # and what the Python steps and run_compiled call on their own
        hil_messages.hil_state_vector(self._vec, 0.0, 0.0, 0.0, self._hil_state)
        hil_messages.hil_gps_vector(self._vec, 0.0, 0.0, 0.0, self._hil_gps)

    def _run_kernel(self, plant, n_max: int, sock_fd: int, tlog_fd: int, poll_ms: int, slow_s: float, z):
        x, x_next, u, p, xdot, aux, use_rk4, sp, noisy = plant.lockstep_kernel_args()
        enc_tab, enc_consts, _ = fastcodec.SENSOR_ENCODER.kernel_args()
        hs_tab, hs_consts, _ = fastcodec.HIL_STATE_ENCODER.kernel_args()
        gps_tab, gps_consts, _ = fastcodec.HIL_GPS_ENCODER.kernel_args()
        ans_tab, hdr, vals, t_slot, c_slot = self._fast.kernel_args()
        self._istats[:] = 0
        self._fstats[:] = 0.0
        return lk.run_steps(
            n_max, sock_fd, tlog_fd, poll_ms, self._ws, slow_s, plant.t_us, plant.dt_us, use_rk4, x, x_next, u, p,
            xdot, aux,
            z, noisy, sp, self._vec, enc_tab, enc_consts, self.ss.seq, self.ss.sysid, self.ss.compid, self._tx,
            hs_tab, hs_consts, self._hil_state, gps_tab, gps_consts, self._hil_gps, ans_tab, hdr, vals,
            self._fast.msgid, codec.MSG_HEARTBEAT, t_slot, c_slot, self._rx, self._log_buf, self._istats, self._fstats,
        )  # fmt: skip

    def _fast_path(self, data: bytes, t_us: int):
        """The usual chunk: whole, valid frames of the hot messages ending with its only HIL_ACTUATOR_CONTROLS,
        checked and unpacked in one compiled call (protocol.fastcodec), handled exactly as the general
        parser's frames would be. Returns the actuator frame for t_us, _NO_ANSWER when the chunk was handled
        but holds none for t_us, or None when it is not such a chunk (the general parser takes it)."""
        fast = self._fast
        k = fast.parse(data)
        if k < 1:
            return None
        rows = fast.hdr[:k].tolist()
        act_id = fast.msgid
        if rows[-1][0] != act_id or any(r[0] == act_id for r in rows[:-1]):
            return None
        act = fast.actuator_frame()
        if act is None:
            return None
        self.parser.frames += k
        self.fast_chunks += 1
        for mid, sysid, compid, seq, start, length in rows[:-1]:
            raw = data[start : start + length]
            self._handle((mid, sysid, compid, seq, raw[10:-2]), raw, t_us)
        start, length = rows[-1][4], rows[-1][5]
        if self.tlog is not None:
            self._tlog_buf.append(data[start : start + length])
        act = self._check_actuators(act, t_us)
        return _NO_ANSWER if act is None else act

    def _handle(self, parsed, raw: bytes, t_us: int) -> SimActuatorFrame | None:
        if self.tlog is not None:
            self._tlog_buf.append(raw)
        msgid = parsed[0]
        if msgid == codec.MSG_HIL_ACTUATOR_CONTROLS:
            try:
                act = codec.actuator_frame_from_payload(parsed[4])
            except Exception:  # noqa: BLE001 - a malformed payload is counted, never fatal
                self.stale_actuators += 1
                return None
            return self._check_actuators(act, t_us)
        if msgid == codec.MSG_HEARTBEAT:
            self.peer_heartbeat = True
        self.other_messages += 1
        return None

    def _check_actuators(self, act: SimActuatorFrame, t_us: int) -> SimActuatorFrame | None:
        """act when it answers step t_us, else None (counted and logged as stale)."""
        if act.time_usec != t_us:
            self.stale_actuators += 1
            if self.stale_actuators <= 5 or self.stale_actuators % 1000 == 0:
                log.warning("dropped HIL_ACTUATOR_CONTROLS for t = %d us while at t = %d us (%d so far)",
                            act.time_usec, t_us, self.stale_actuators)
            return None
        return act

    def flush_tlog(self, t_us: int | None = None) -> None:
        """Hand this step's packets (sent and received) to sim.tlog in one system call (none of them when the
        step at t_us is not one a decimated sim.tlog keeps: TlogWriter.keeps)."""
        if self._tlog_buf and self.tlog is not None and t_us is not None and not self.tlog.keeps(t_us):
            self._tlog_buf = []
        if self._tlog_buf and self.tlog is not None:
            t0 = time.perf_counter()
            self.tlog.write_many(self._tlog_buf)
            self._tlog_buf = []
            self.tlog_s += time.perf_counter() - t0

    def step_plant(self, plant, act: SimActuatorFrame) -> None:
        """Advance `plant` one step with the inputs of an actuator frame: rotor speed = c * 1100 rad/s (c
        clipped to 0..1), joint acceleration = c * 300 rad/s^2 (c clipped to -1..1); a NaN or inf channel
        commands 0 and counts (sitl.wire.step_with_actuators)."""
        bad = wire.step_with_actuators(plant, act)
        if bad:
            self.bad_controls += bad
            if self.bad_controls <= 5:
                log.warning("actuator frame at t = %d us had %d non-finite or out-of-range channels",
                            act.time_usec, bad)

    def counters(self) -> dict[str, int]:
        return {
            "stale_actuators": self.stale_actuators,
            "other_messages": self.other_messages,
            "bad_controls": self.bad_controls,
            **self.parser.stats(),
        }

