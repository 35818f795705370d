"""The flight stack's side of the sim link: the lockstep loop of the flightstack process.

Connects to the simulator (retrying until it is there), sends a HEARTBEAT first, then for every sensor
frame (HIL_SENSOR + ODOMETRY + JOINT_STATE + CONTACT_WRENCH + DISTURBANCE_TRUTH of one time_usec) runs
exactly one tick of the vehicle and answers CONTROLLER_STATUS + HIL_ACTUATOR_CONTROLS (same time_usec,
flags bit 0) in one write. Frames whose time_usec is not after the last one ticked (the simulator's
start-up re-sends, replays) are counted and dropped; so are malformed bytes and unknown messages.

The step period is protocol.ids.SIM_STEP_US on both sides: the first two frames ticked must be that far
apart, else the loop ends (STEP_MISMATCH) before a tick runs at the wrong period (the laws integrate at it).

The loop ends with a typed reason: the run's duration reached, the simulator lost (link closed) or
stalled (no frame for `stall_timeout_s` of wall time: simulated time cannot advance without it), a
simulator stepping at another period, or a stop request (signal).
"""

from __future__ import annotations

import enum
import logging
import math
import time

import numpy as np

from flightstack import fast_loop as fl
from flightstack.control.records import MEAS, OUT, SETPOINT
from flightstack.link_rules import force_target_due, run_ends
from flightstack.scenarios import FlightScenario
from flightstack.scheduler import StepPeriodError, check_step_period
from flightstack.vehicle import SERVICE_EVERY_TICKS
from protocol import codec, fastcodec
from protocol import syscalls as sc
from protocol.codec import FrameParser, SensorFrameAssembler, SeqState
from protocol.links import RECV_CHUNK, LinkClosed
from protocol.mav import dialect
from protocol.simlink import SimSensorFrame

_FD = SETPOINT.at.force_target_n

log = logging.getLogger(__name__)

_V_T = fastcodec.SENSOR_VECTOR_SLICES["time_usec"][0]
_V_POS = fastcodec.SENSOR_VECTOR_SLICES["pos_ned_m"][0]
SLOW_TICK_S = 0.05  # a vehicle tick this long (wall) is logged: at --speed 1 it delays the 1 kHz loop visibly
LOOP_POLL_S = 0.05  # the compiled loop waits this long for a frame, then leaves the wait to Python
# the compiled loop's waits spin (protocol.syscalls.recv_or_poll) only while simulated time ran at least this
# much faster than wall time over its last call: lockstep as fast as it goes, or a high --speed. At
# --speed 1 a frame comes every millisecond, and the waits sleep in poll at once.
SPIN_MIN_RATE = 2.0


class SimEndReason(enum.Enum):
    COMPLETED = "completed"
    SIM_LOST = "simulator lost"
    SIM_STALLED = "simulator stalled"
    SIM_NEVER_SEEN = "simulator never answered"
    STEP_MISMATCH = "simulator steps at another period"
    INTERRUPTED = "interrupted"
    FAULT = "flight stack fault"


class SimLinkLoop:
    """Runs `app.on_sensor_frame(frame) -> SimActuatorFrame` once per sensor frame, in lockstep.

    `app` (a flightstack.vehicle.VehicleApp) also provides `on_sensor_vector(vec)` (the same tick from the
    compiled parser's sensor vector), `scheduler` (whose step encodes the tick's answer: CONTROLLER_STATUS +
    HIL_ACTUATOR_CONTROLS, sent back with every tick so that sim.tlog holds the reference and the observer
    estimates), `controller_status_fields()` and `on_sim_link_lost(reason: str)`. `compiled_loop`: run the
    armed ticks between two service ticks in the compiled loop (flightstack.fast_loop) on a TCP link.
    Counters: `duplicates` (frames not after the last tick), `bad_frames` (undecodable parts) and the
    parser's counters (`parser.stats()`)."""

    def __init__(
        self,
        link,
        app,
        sysid: int,
        compid: int,
        duration_us: int | None = None,
        stall_timeout_s: float = 2.0,
        connect_timeout_s: float = 60.0,
        compiled_loop: bool = True,
    ) -> None:
        self.link = link
        self.app = app
        self.ss = SeqState(sysid, compid)
        self.parser = FrameParser()
        self.asm = SensorFrameAssembler()
        self._fast = fastcodec.SensorFrameParser()  # the usual chunk: exactly one sensor frame, one call
        self.duration_us = duration_us
        self.stall_timeout_s = stall_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.last_t_us: int | None = None
        self.ticks = 0
        self.duplicates = 0
        self.bad_frames = 0
        self.stop_requested = False
        self.prof_decode_s = self.prof_tick_s = self.prof_encode_s = self.prof_send_s = 0.0
        self.prof_loop_s = 0.0  # the compiled loop's ticks' share of prof_tick_s
        self.io_s = 0.0  # inside the sim link's receive and send calls (waiting for the next frame included)
        self._window = None  # (wall, io_s) at the end of the first tick: where the profile's window starts
        self._window_end = (0.0, 0.0)  # (wall, io_s) at the end of the last tick
        self._prof0: tuple | None = None  # the profile's sums at the window's start (_prof_sums)
        self.longest_tick_s = 0.0  # wall time of the slowest vehicle tick, and its simulated time
        self.longest_tick_t_us = 0
        self.slow_ticks = 0  # ticks longer than SLOW_TICK_S (each logged, the first few)
        self.fast_frames = 0  # sensor frames decoded on the fast path (profiling)
        self._compiled_loop = compiled_loop
        if app is not None and hasattr(app, "scheduler"):
            app.scheduler.encode_answers(self.ss)  # every tick's step encodes its answer
        self._force_sent: float | None = None
        self.loop_ticks = 0  # ticks run whole by the compiled loop (flightstack.fast_loop; profiling)
        self._rx = np.zeros(RECV_CHUNK, np.uint8)
        self._cand = SETPOINT.zeros()
        self._out = OUT.zeros()
        self._last = (np.zeros(fastcodec.SENSOR_VECTOR_LEN), OUT.zeros(), MEAS.zeros())
        self._istats = np.zeros(fl.N_ISTATS, np.int64)
        self._fstats = np.zeros(fl.N_FSTATS)
        self._ws = sc.wait_state()  # the compiled loop's waits on the sim link, from one call to the next
        self._spin_ns = int(self._ws[sc.W_SPIN_NS])  # their spin while the run goes fast (SPIN_MIN_RATE)

    def _heartbeat(self) -> bytes:
        return codec.pack_heartbeat(
            self.ss, dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4, 0, 0, dialect.MAV_STATE_ACTIVE, 3
        )

    def run(self) -> SimEndReason:
        try:
            return self._run()
        except StepPeriodError as exc:
            log.error("%s", exc)
            self.app.on_sim_link_lost("simulator step period mismatch")
            return SimEndReason.STEP_MISMATCH
        except Exception:  # a fault of the flight stack (a bad frame never raises here): the run ends with it
            log.exception("flight stack fault after t = %s us: the run ends", self.last_t_us)
            try:
                self.app.on_sim_link_lost("flight stack fault")
            except Exception:  # noqa: BLE001 - already ending on a fault; the first one is logged above
                log.exception("telling the ground stations of the fault failed too")
            return SimEndReason.FAULT

    def _run(self) -> SimEndReason:
        self.link.send(self._heartbeat())
        last_rx = time.monotonic()
        while not self.stop_requested:
            data = b""
            n_loop, kind = self._loop_ticks_ahead()
            if n_loop:
                try:
                    reason, data, received = self._run_loop(n_loop, kind, then_frame=True)
                except LinkClosed as exc:  # the rest of a partly sent answer could not go out
                    log.error("sim link closed by the simulator (%s) after t = %s us", exc, self.last_t_us)
                    self.app.on_sim_link_lost("simulator closed the sim link")
                    return SimEndReason.SIM_LOST
                if reason == fl.FINISHED:
                    return SimEndReason.COMPLETED
                if received:
                    last_rx = time.monotonic()
                if reason not in (fl.WAIT, fl.HANDOFF_RX):
                    continue
            if not data:
                timeout = self.connect_timeout_s if self.last_t_us is None else self.stall_timeout_s
                t_io = time.perf_counter()
                try:
                    data = self.link.recv(0.05)
                except LinkClosed as exc:
                    self.io_s += time.perf_counter() - t_io
                    log.error("sim link closed by the simulator (%s) after t = %s us", exc, self.last_t_us)
                    self.app.on_sim_link_lost("simulator closed the sim link")
                    return SimEndReason.SIM_LOST
                self.io_s += time.perf_counter() - t_io
                now = time.monotonic()
                if not data:
                    if now - last_rx > timeout:
                        if self.last_t_us is None:
                            log.error("no sensor frame from the simulator within %.0f s", timeout)
                            return SimEndReason.SIM_NEVER_SEEN
                        log.error(
                            "no sensor frame for %.1f s of wall time after t = %d us: simulator stalled",
                            timeout,
                            self.last_t_us,
                        )
                        self.app.on_sim_link_lost("simulator stalled")
                        return SimEndReason.SIM_STALLED
                    continue
                last_rx = now
            if self._handle(data):
                return SimEndReason.COMPLETED
        return SimEndReason.INTERRUPTED

    def _handle(self, data: bytes) -> bool:
        """Tick every sensor frame that `data` completes; True when the run's last step has been answered."""
        t0 = time.perf_counter()
        if not self.parser.pending and self.asm.idle:
            vec = self._fast.sensor_vector(data)
            if vec is not None:
                self.parser.frames += self._fast.frames
                self.fast_frames += 1
                self.prof_decode_s += time.perf_counter() - t0
                return self._tick(None, vec)
        parsed_all = self.parser.feed(data)
        self.prof_decode_s += time.perf_counter() - t0
        for parsed in parsed_all:
            t0 = time.perf_counter()
            try:
                frame = self.asm.add(parsed)
            except codec.CodecError as exc:
                self.bad_frames += 1
                log.warning("bad sensor frame dropped: %s", exc)
                continue
            finally:
                self.prof_decode_s += time.perf_counter() - t0
            if frame is None:
                continue
            if self._tick(frame):
                return True
        return False

    # -- the compiled loop (flightstack.fast_loop) -----------------------------------------------------
    def _loop_kind(self) -> int | None:
        """The compiled loop's setpoint: -1 the held one, a scenario's kind, None: a source it cannot run."""
        sched = self.app.scheduler
        if sched.setpoint_source is not None:
            return None
        src = sched.setpoint_vector_source
        if src is None:
            return -1
        if getattr(src, "__func__", None) is FlightScenario.vector_at_us and isinstance(src.__self__, FlightScenario):
            return int(src.__self__.kind)
        return None

    def _loop_ticks_ahead(self) -> tuple[int, int]:
        """How many ticks the compiled loop may take now (0: none), and its setpoint kind (_loop_kind): the
        armed ticks before the next service tick, once in lockstep, with nothing half-parsed, on a TCP link."""
        app = self.app
        if not self._compiled_loop or self.ticks < 2 or not app.scheduler.armed:
            return 0, -1  # (the second tick checks the step period, in _tick)
        n = (SERVICE_EVERY_TICKS - app.ticks % SERVICE_EVERY_TICKS) % SERVICE_EVERY_TICKS
        if n == 0 or self.parser.pending or not self.asm.idle:
            return 0, -1
        fd = getattr(self.link, "peer_fd", None)
        kind = self._loop_kind()
        if fd is None or fd() is None or kind is None:
            return 0, -1
        return n, kind

    def _loop_args(self, n_max: int, fd: int, kind: int, cur: np.ndarray, then_frame: bool = False) -> tuple:
        """fast_loop.run_ticks' arguments (its counters zeroed), with `cur` as the setpoint in force and the
        scheduler's output in force as the held one."""
        sched = self.app.scheduler
        g, x, dob_mask = sched.controller.kernel_args()
        etab, econsts, obuf = sched.encoder_args()
        stab, hdr, vals, fvec = self._fast.kernel_args()
        vec_last, out_last, m_last = self._last
        held = sched.last_output
        if held is not None:
            out_last[:] = held.vec
        self._istats[:] = 0
        self._fstats[:] = 0.0
        return (
            n_max, then_frame, fd, max(1, int(LOOP_POLL_S * 1000)), self._ws,
            -1 if self.last_t_us is None else self.last_t_us,
            -1 if self.duration_us is None else self.duration_us,
            math.nan if self._force_sent is None else self._force_sent, kind, SLOW_TICK_S,
            self._rx, stab, hdr, vals, fvec, vec_last, g, x, sched.limits_vector, self._cand, cur, self._out,
            out_last, -1 if held is None else held.dob_enabled_mask, m_last, sched.answer, etab, econsts,
            self.ss.seq, self.ss.sysid, self.ss.compid, obuf, dob_mask, self._istats, self._fstats,
        )  # fmt: skip

    def warm_up_loop(self) -> None:
        """Compile (or load from numba's cache) the compiled loop now, with no tick to take: a first-time
        compile takes seconds, longer than the simulator waits."""
        if self._compiled_loop:
            fl.run_ticks(*self._loop_args(0, -1, -1, self.app.scheduler.setpoint_vector.copy()))

    def _run_loop(self, n_max: int, kind: int, then_frame: bool = False) -> tuple[int, bytes, bool]:
        """Up to n_max ticks in one compiled call, with setpoint `kind` (_loop_kind), and (then_frame) the
        next frame received in it too, whose tick (the service tick: n_max is the count before it) runs
        here in Python; the Python side of what it did. Returns (its reason, bytes it received and left to
        the general path, whether it received anything)."""
        app = self.app
        sched = app.scheduler
        cur = sched.setpoint_vector.copy()  # the setpoint in force, which the loop's accepted candidates replace
        t_sim0, t_wall0 = self.last_t_us, time.perf_counter()
        reason, done, n_rx, last_t, seq, nb, seq2, finite, code, new, m, sent = fl.run_ticks(
            *self._loop_args(n_max, self.link.peer_fd(), kind, cur, then_frame)
        )
        if done and t_sim0 is not None:
            rate = 1e-6 * (last_t - t_sim0) / max(1e-9, time.perf_counter() - t_wall0)
            self._ws[sc.W_SPIN_NS] = self._spin_ns if rate >= SPIN_MIN_RATE else 0
        dob_mask = sched.controller.kernel_args()[2]
        obuf = sched.encoder_args()[2]
        fvec = self._fast.kernel_args()[3]
        vec_last, out_last, m_last = self._last
        ist, fst = self._istats, self._fstats
        self.link.count_io(int(ist[fl.I_BYTES_IN]), int(ist[fl.I_BYTES_OUT]))
        self.parser.frames += int(ist[fl.I_FRAMES])
        self.prof_decode_s += fst[fl.F_DECODE]
        if done:
            app.note_vector_tick(vec_last, done)
            sched.note_compiled_ticks(done, last_t, m_last.copy(), out_last.copy(), dob_mask,
                                      cur if kind >= 0 else None)  # fmt: skip
            self.ss.seq = seq
            self.last_t_us = last_t
            self.ticks += done
            self.loop_ticks += done
            self.fast_frames += done
            self.prof_tick_s += fst[fl.F_TICK]
            self.prof_loop_s += fst[fl.F_TICK]
            self.prof_send_s += fst[fl.F_SEND]
            self.prof_encode_s += fst[fl.F_ENCODE]
            if fst[fl.F_LONGEST] > self.longest_tick_s:
                self.longest_tick_s, self.longest_tick_t_us = fst[fl.F_LONGEST], int(ist[fl.I_LONGEST_T_US])
            if ist[fl.I_SLOW]:
                self.slow_ticks += int(ist[fl.I_SLOW])
                if self.slow_ticks <= 10:
                    log.warning("%d slow ticks (over %.0f ms of wall time) up to t = %d us", int(ist[fl.I_SLOW]),
                                1e3 * SLOW_TICK_S, last_t)  # fmt: skip
        self.io_s += fst[fl.F_IO]
        if done:
            self._window_end = (time.perf_counter(), self.io_s)
        if reason == fl.SENT_PARTIAL:
            t_io = time.perf_counter()
            self.link.send(obuf[sent:nb].tobytes())
            self.io_s += time.perf_counter() - t_io
            self._window_end = (time.perf_counter(), self.io_s)
        elif reason == fl.TICK_FOR_PYTHON:
            # a tick whose step the kernel ran (answer vector and bytes) but did not conclude nor send
            self.fast_frames += 1
            cand = self._cand.copy() if new else sched.setpoint_vector
            pre = (nb, m, finite, code, self._out.copy(), cand, new, dob_mask, seq2)
            if self._tick(None, fvec, pre):
                return fl.FINISHED, b"", True
        elif reason == fl.SERVICE_FRAME:  # a frame the kernel parsed (and counted) as _handle would have
            self.fast_frames += 1
            if self._tick(None, fvec):
                return fl.FINISHED, b"", True
        elif reason == fl.HANDOFF_RX:
            return reason, self._rx[:n_rx].tobytes(), True
        return reason, b"", bool(ist[fl.I_BYTES_IN])

    def _tick(self, frame: SimSensorFrame | None, vec: np.ndarray | None = None, pre: tuple | None = None) -> bool:
        """One control tick, of a frame or (frame None) of a sensor vector (protocol.fastcodec layout, time
        below 2**53), and its answer sent; True when the run's last step has been answered. `pre`: the step
        of the vector's tick already ran in the compiled loop (its results, _run_loop), to conclude here."""
        if frame is not None:
            t, p = frame.time_usec, frame.pos_ned_m
        else:
            t, p = int(vec[_V_T]), vec[_V_POS : _V_POS + 3].tolist()
        if self.last_t_us is not None and t <= self.last_t_us:
            self.duplicates += 1
            return False
        if self.ticks == 1:
            check_step_period(t - self.last_t_us)
        if (p[0] + p[1] + p[2]) * 0.0 != 0.0 and not all(math.isfinite(x) for x in p):  # (the sum: one test)
            log.warning("sensor frame at t = %d us has a non-finite position", t)
        t0 = time.perf_counter()
        app = self.app
        sched = app.scheduler
        seq0 = self.ss.seq
        if frame is not None:
            app.on_sensor_frame(frame)
        elif pre is not None:  # the compiled loop's tick, whose step is done (_run_loop)
            nb, m, finite, code, out, cand, new, dob_mask, seq2 = pre
            app.note_vector_tick(vec)
            sched.conclude_tick(t, m, finite, code, out, None, cand, new, dob_mask)
            sched.answer_nbytes = nb
            if nb > 0:
                self.ss.seq = seq2
        else:
            app.on_sensor_vector(vec)
        t1 = time.perf_counter()
        data = self._answer(t, seq0)
        t2 = time.perf_counter()
        self.link.send(data)
        t3 = time.perf_counter()
        self.io_s += t3 - t2
        self._window_end = (t3, self.io_s)
        if self._window is None:
            self._window = self._window_end
            self._prof0 = self._prof_sums()
        self.prof_tick_s += t1 - t0
        if t1 - t0 > self.longest_tick_s:
            self.longest_tick_s, self.longest_tick_t_us = t1 - t0, t
        if t1 - t0 > SLOW_TICK_S:
            self.slow_ticks += 1
            if self.slow_ticks <= 10:
                log.warning("slow tick: %.0f ms of wall time at t = %d us", 1e3 * (t1 - t0), t)
        self.prof_encode_s += t2 - t1
        self.prof_send_s += t3 - t2
        self.last_t_us = t
        self.ticks += 1
        if self.ticks == 1:
            log.info("first sensor frame at t = %d us: in lockstep", t)
        return run_ends(t, -1 if self.duration_us is None else self.duration_us)

    def _answer(self, t: int, seq0: int) -> bytes:
        """The bytes of the tick at t us whose step encoded its answer from sequence number seq0: the step's
        bytes, or (FORCE_TARGET due, link_rules) FORCE_TARGET first and the answer vector encoded after it;
        for a time of 2**53 or more, which the step's float64 does not carry exactly, or a value the step's
        encoder refused (CodecError, naming it), the answer by the general encoder."""
        sched = self.app.scheduler
        ss = self.ss
        data = b""
        force = float(sched.setpoint_vector[_FD])  # (not .setpoint: an object built per tick)
        due = force_target_due(force, math.nan if self._force_sent is None else self._force_sent, t)
        if not due and sched.answer_nbytes > 0 and t < 2**53:
            return sched.answer_bytes()
        ss.seq = seq0
        if due:
            # the contact-force target, whenever it changes and once a second, so that sim.tlog alone
            # holds everything the force metrics need; it goes first, as its sequence number says
            data = codec.encode(ss, "FORCE_TARGET", t, 0, 0, force)
            self._force_sent = force
        if t >= 2**53:
            return (
                data
                + codec.pack_controller_status(ss, *self.app.controller_status_fields())
                + codec.encode_actuator_frame(sched.actuator_frame(t), ss)
            )
        return data + sched.encoder.encode(sched.answer, ss)

    def _prof_sums(self) -> tuple:
        return (self.prof_decode_s, self.prof_tick_s, self.prof_encode_s, self.prof_send_s, self.prof_loop_s,
                self.loop_ticks, self.ticks)  # fmt: skip

    def profile(self) -> dict[str, float]:
        """Mean wall time per tick (us) of decoding, the vehicle tick (control, commander, GCS), encoding
        and the send call; and of the vehicle tick apart for the compiled ticks (most ticks without services,
        which ran whole in the compiled loop, flightstack.fast_loop: `loop_ticks`)
        and the others; `wall_s` (and per tick `wall_us`) and `io_us` (inside the sim link's receive and send
        calls, waiting for the frame included). All over the ticks after the first (whose tick sets the run
        up), `ticks` the count of all."""
        (w0, io0), (w1, io1) = self._window or (0.0, 0.0), self._window_end
        now = self._prof_sums()
        dec, tick, enc, send, comp, n_comp, n = (a - b for a, b in zip(now, self._prof0 or now, strict=True))
        n1 = max(1, n)
        return {
            "ticks": self.ticks,
            "wall_s": max(0.0, w1 - w0),
            "wall_us": 1e6 * max(0.0, w1 - w0) / n1,
            "io_us": 1e6 * max(0.0, io1 - io0) / n1,
            "decode_us": 1e6 * dec / n1,
            "tick_us": 1e6 * tick / n1,
            "encode_us": 1e6 * enc / n1,
            "send_us": 1e6 * send / n1,
            "longest_tick_ms": 1e3 * self.longest_tick_s,
            "longest_tick_t_us": self.longest_tick_t_us,
            "slow_ticks": self.slow_ticks,
            "fast_frames": self.fast_frames,
            "loop_ticks": self.loop_ticks,
            "loop_tick_us": 1e6 * comp / max(1, n_comp),
            "other_tick_us": 1e6 * (tick - comp) / max(1, n - n_comp),
        }

    def counters(self) -> dict[str, int]:
        return {
            "ticks": self.ticks,
            "duplicates": self.duplicates,
            "bad_frames": self.bad_frames,
            "assembler_mismatched": self.asm.mismatched,
            "assembler_incomplete": self.asm.incomplete,
            **self.parser.stats(),
        }
