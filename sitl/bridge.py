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
from protocol.simlink import N_CONTROLS, SimActuatorFrame
from protocol.tlog import TlogWriter
from protocol.tlog import warm_up as tlog_warm_up
from protocol.wirekernel import frame_length
from sitl import hil_messages, sensor_step
from sitl import lockstep_kernel as lk

log = logging.getLogger(__name__)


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
        self._fast = fastcodec.AnswerParser()  # the compiled parser of the usual chunk
        self._t_slot = self._fast.kernel_args()[3]  # where the answer's time_usec lands in its values
        self._vec = np.zeros(sensor_step.N_STEP_FRAME)  # the step's vector (sitl.sensor_step.STEP_FRAME)
        self._hil_state = np.zeros(hil_messages.N_HIL_STATE)  # HIL_STATE_QUATERNION's fields (sitl.hil_messages)
        self._hil_gps = np.zeros(hil_messages.N_HIL_GPS)
        # a step's frames: sitl.sensor_step.STEP_ENCODERS (sensor frame or the profile's parts, GROUND_TRUTH,
        # HIL_STATE_QUATERNION, HIL_GPS), their tables and constants
        self._tabs, self._consts, room = sensor_step.encoder_tables()
        self._tx = np.zeros(room, np.uint8)
        # the sensor profile (use_profile): ideal until set, no model state, no draws
        self.profile: sensor_step.SensorProfile | None = None
        self._mode = 0
        self._pc = sensor_step.PCFG.zeros()
        self._ms = sensor_step.MSTATE.zeros()
        self._pnoise: sensor_step.ProfileNoise | None = None
        self._zp0 = np.zeros((1, sensor_step.N_PNOISE))
        self.fast_chunks = 0  # received chunks taken as the usual chunk (profiling; not a link counter)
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

    def use_profile(self, profile, plant) -> None:
        """Sense with this sensor profile (sitl.sensor_step.SensorProfile; ideal: the exact path): its models
        powered up now, their draws from a generator spawned from the plant's (no draw taken from it)."""
        self.profile = profile
        self._mode = profile.mode
        self._pc = profile.config.copy()
        if profile.mode:
            self._pnoise = sensor_step.ProfileNoise(plant.sensors.generator)
            self._ms = sensor_step.init_state(self._pc, self._pnoise.turn_on())
        else:
            self._pnoise = None
            self._ms = sensor_step.MSTATE.zeros()

    def _profile_rows(self, n: int) -> np.ndarray:
        if self._pnoise is None:
            if self._zp0.shape[0] < n:
                self._zp0 = np.zeros((n, sensor_step.N_PNOISE))
            return self._zp0
        return self._pnoise.draw_block(n)

    def _profile_commit(self, k: int) -> None:
        if self._pnoise is not None:
            self._pnoise.commit_block(k)

    # -- out -------------------------------------------------------------------------------------------
    def send_sensor_frame(self, plant, resend: bool = False) -> None:
        """Send the frame of the plant's current step (re-sending the same bytes when `resend`): the step's
        outgoing half, the compiled `lockstep_kernel.sense` and `encode` that the compiled loop calls."""
        t_us = plant.t_us
        if resend and self._last_sent is not None and self._last_sent[0] == t_us:
            data = self._last_sent[1]
        else:
            t0 = time.perf_counter()
            x, _, u, p, xdot, aux, _, sp, noisy = plant.lockstep_kernel_args()
            z = plant.sensors.draw_block(lk.noise_rows(t_us, plant.dt_us, 1))
            zp = self._profile_rows(1)
            rows, flags = lk.sense(t_us, x, u, p, xdot, aux, z, 0, sp, noisy, self._vec, self._hil_state,
                                   self._hil_gps, self._mode, self._pc, self._ms, zp, 0)  # fmt: skip
            plant.sensors.commit_block(rows)
            self._profile_commit(1)
            t1 = time.perf_counter()
            n, seq = lk.encode(t_us, self._mode, flags, self._vec, self._hil_state, self._hil_gps, self._tabs,
                               self._consts, self.ss.seq, self.ss.sysid, self.ss.compid, self._tx)  # fmt: skip
            if n < 0:
                self._refused(t_us, flags)
            self.ss.seq = seq
            data = self._tx[:n].tobytes()
            self._last_sent = (t_us, data)
            self.sense_s += t1 - t0
            self.encode_s += time.perf_counter() - t1
        self._timed_send(data)
        if self.tlog is not None and not resend:
            self._tlog_buf.extend(self._split(data))

    def _refused(self, t_us: int, flags: int) -> None:
        """Raise the CodecError that names the value of step t_us's frame the encoder refuses."""
        ss = codec.SeqState(self.ss.sysid, self.ss.compid)
        st = sensor_step
        gps = (flags & 2) if self._mode else t_us % ids.HIL_GPS_PERIOD_US == 0
        parts = ((st.E_FRAME, self._vec, self._mode == 0), (st.E_TRUTH, self._vec, self._mode == 0),
                 (st.E_HIL_SENSOR, self._vec, self._mode != 0), (st.E_ODOMETRY, self._vec, self._mode and flags & 1),
                 (st.E_REST, self._vec, self._mode != 0),
                 (st.E_HIL_STATE, self._hil_state, t_us % ids.HIL_STATE_PERIOD_US == 0),
                 (st.E_HIL_GPS, self._hil_gps, gps))  # fmt: skip
        for k, vec, sent in parts:
            if sent:
                st.STEP_ENCODERS[k].encode(vec, ss)
        raise codec.CodecError(f"the frame of t = {t_us} us cannot be encoded")

    def _split(self, data: bytes) -> list[bytes]:
        """Cut our own concatenated frames at their boundaries (for one tlog record each)."""
        buf = np.frombuffer(data, np.uint8)
        out, i, n = [], 0, len(data)
        while i < n:
            ln = frame_length(buf, i)
            out.append(data[i : i + ln])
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
                    act = self._usual_chunk(data, t_us)
                    if act is not None:
                        self.decode_s += time.perf_counter() - t0
                        self.flush_tlog(t_us)
                        return act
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
            slow_s, sensors.draw_block(rows), self._profile_rows(n_max))  # fmt: skip
        ist, fst = self._istats, self._fstats
        tx = self._tx
        sensors.commit_block(rows_used)
        pending = reason in (lk.PENDING_WAIT, lk.PENDING_RX, lk.PENDING_SEND)
        self._profile_commit(done + (1 if pending else 0))
        plant.advanced_by(done)
        self.ss.seq = seq
        self.compiled_steps += done
        self.link.count_io(int(ist[lk.I_AT.bytes_in]), int(ist[lk.I_AT.bytes_out]))
        if self.tlog is not None:
            self.tlog.note_written(int(ist[lk.I_AT.tlog_records]), int(ist[lk.I_AT.tlog_errors]))
        self.parser.frames += int(ist[lk.I_AT.frames_in])
        self.fast_chunks += int(ist[lk.I_AT.chunks])
        self.other_messages += int(ist[lk.I_AT.other])
        self.peer_heartbeat = self.peer_heartbeat or ist[lk.I_AT.heartbeats] > 0
        self.sense_s += fst[lk.F_AT.sense]
        self.encode_s += fst[lk.F_AT.encode]
        self.decode_s += fst[lk.F_AT.decode]
        self.tlog_s += fst[lk.F_AT.tlog]
        self.io_s += fst[lk.F_AT.io]
        if ist[lk.I_AT.bad_controls]:
            self.bad_controls += int(ist[lk.I_AT.bad_controls])
            if self.bad_controls <= 5:
                log.warning(
                    "actuator frame at t = %d us had %d non-finite or out-of-range channels",
                    plant.t_us - plant.dt_us,
                    int(ist[lk.I_AT.bad_controls]),
                )
        if pending:
            data = tx[:n_tx].tobytes()
            self._last_sent = (plant.t_us, data)
            if self.tlog is not None:
                self._tlog_buf.extend(self._split(data))
            self._unsent = data[sent:]
            if reason == lk.PENDING_RX:
                self._rx_pending = self._rx[:n_rx].tobytes()
        prof = {"sense_encode": fst[lk.F_AT.sense_encode], "wait": fst[lk.F_AT.wait], "physics": fst[lk.F_AT.physics],
                "longest_wait": fst[lk.F_AT.longest_wait], "longest_wait_t_us": int(ist[lk.I_AT.longest_wait_t_us]),
                "slow_steps": int(ist[lk.I_AT.slow_steps])}  # fmt: skip
        return done, pending, prof

    def send_rest(self) -> None:
        """Send what the compiled loop left unsent of its last frame (LinkClosed when the peer has gone)."""
        data, self._unsent = self._unsent, b""
        if data:
            self._timed_send(data)

    def warm_up_compiled(self, plant) -> None:
        """Compile (or load from numba's cache) the compiled loop now, with no step to take: a first-time
        compile takes seconds, longer than a lockstep peer waits."""
        self._run_kernel(plant, 0, -1, -1, 1, 1.0, np.zeros((1, lk.N_NOISE)), np.zeros((1, sensor_step.N_PNOISE)))
        # and the step's halves as the Python steps call them, on copies (the plant is left as it is)
        lk.noise_rows(0, 1000, 0)
        x, x_next, u, p, xdot, aux, use_rk4, sp, noisy = (a.copy() if isinstance(a, np.ndarray) else a
                                                          for a in plant.lockstep_kernel_args())  # fmt: skip
        for mode in (0, 1):
            lk.sense(0, x, u, p, xdot, aux, np.zeros((3, lk.N_NOISE)), 0, sp, noisy, self._vec.copy(),
                     self._hil_state.copy(), self._hil_gps.copy(), mode, self._pc.copy(), self._ms.copy(),
                     np.zeros((1, sensor_step.N_PNOISE)), 0)  # fmt: skip
            lk.encode(0, mode, 3, np.zeros_like(self._vec), self._hil_state.copy(), self._hil_gps.copy(), self._tabs,
                      self._consts, 0, 1, 1, self._tx.copy())  # fmt: skip
        lk.integrate(np.zeros(6), 0, 0, 1000, use_rk4, x, x_next, u, p, aux)
        tlog_warm_up()

    def _run_kernel(self, plant, n_max: int, sock_fd: int, tlog_fd: int, poll_ms: int, slow_s: float, z, zp):
        x, x_next, u, p, xdot, aux, use_rk4, sp, noisy = plant.lockstep_kernel_args()
        ans_tab, hdr, vals, t_slot, c_slot = self._fast.kernel_args()
        self._istats[:] = 0
        self._fstats[:] = 0.0
        return lk.run_steps(
            n_max, sock_fd, tlog_fd, poll_ms, self._ws, slow_s, plant.t_us, plant.dt_us, use_rk4, x, x_next, u, p,
            xdot, aux,
            z, noisy, sp, self._vec, self._tabs, self._consts, self.ss.seq, self.ss.sysid, self.ss.compid, self._tx,
            self._hil_state, self._hil_gps, self._mode, self._pc, self._ms, zp, ans_tab, hdr, vals,
            self._fast.msgid, codec.MSG_HEARTBEAT, t_slot, c_slot, self._rx, self._log_buf, self._istats, self._fstats,
        )  # fmt: skip

    def _usual_chunk(self, data: bytes, t_us: int) -> SimActuatorFrame | None:
        """The chunk the compiled driver takes (the one rule, lockstep_kernel.answers_step, on the compiled
        parser's frames), for a link it cannot drive (no socket, --speed > 0): the actuator frame, its other
        frames handled as the general parser's would be, or None for any other chunk (the general parser
        takes it and counts what is wrong)."""
        fast = self._fast
        k = fast.parse(data)
        if not lk.answers_step(fast.hdr, k, fast.vals, fast.msgid, self._t_slot, t_us):
            return None
        rows = fast.hdr[:k].tolist()
        self.parser.frames += k
        self.fast_chunks += 1
        for mid, sysid, compid, seq, start, length in rows[:-1]:
            raw = data[start : start + length]
            self._handle((mid, sysid, compid, seq, raw[10:-2]), raw, t_us)
        if self.tlog is not None:
            start, length = rows[-1][4], rows[-1][5]
            self._tlog_buf.append(data[start : start + length])
        return fast.actuator_frame()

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
                log.warning(
                    "dropped HIL_ACTUATOR_CONTROLS for t = %d us while at t = %d us (%d so far)",
                    act.time_usec,
                    t_us,
                    self.stale_actuators,
                )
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
        """Advance `plant` one step with the inputs of an actuator frame: the step's incoming half, the compiled
        `lockstep_kernel.integrate` that the compiled loop calls (rotor speed = c * 1100 rad/s, c clipped to
        0..1; joint acceleration = c * 300 rad/s^2, c clipped to -1..1; a NaN or inf channel commands 0 and
        counts)."""
        if len(act.controls) != N_CONTROLS:
            raise ValueError(f"controls must have {N_CONTROLS} values, got {len(act.controls)}")
        x, x_next, u, p, _, aux, use_rk4, _, _ = plant.lockstep_kernel_args()
        c = np.array(act.controls[:6], np.float64)
        bad = lk.integrate(c, 0, plant.t_us, plant.dt_us, use_rk4, x, x_next, u, p, aux)
        plant.advanced_by(1)
        if bad:
            self.bad_controls += bad
            if self.bad_controls <= 5:
                log.warning("actuator frame at t = %d us had %d non-finite or out-of-range channels",
                            act.time_usec, bad)  # fmt: skip

    def counters(self) -> dict[str, int]:
        return {
            "stale_actuators": self.stale_actuators,
            "other_messages": self.other_messages,
            "bad_controls": self.bad_controls,
            **self.parser.stats(),
        }
