"""The flight stack's side of the sim link: the lockstep loop of the flightstack process.

Connects to the simulator (retrying until it is there), sends a HEARTBEAT first, then for every sensor
frame (HIL_SENSOR + ODOMETRY + JOINT_STATE + CONTACT_WRENCH + DISTURBANCE_TRUTH of one time_usec) runs
exactly one tick of the vehicle and answers CONTROLLER_STATUS + HIL_ACTUATOR_CONTROLS (same time_usec,
flags bit 0) in one write. Frames whose time_usec is not after the last one ticked (the simulator's
start-up re-sends, replays) are counted and dropped; so are malformed bytes and unknown messages.

The loop ends with a typed reason: the run's duration reached, the simulator lost (link closed) or
stalled (no frame for `stall_timeout_s` of wall time: simulated time cannot advance without it), or a
stop request (signal).
"""

from __future__ import annotations

import enum
import logging
import math
import time

import numpy as np

from flightstack.control.layout import S_FD
from flightstack.fast_tick import CompiledTick
from protocol import codec, fastcodec
from protocol.codec import FrameParser, SensorFrameAssembler, SeqState
from protocol.links import LinkClosed
from protocol.mav import dialect
from protocol.simlink import SimSensorFrame

log = logging.getLogger(__name__)

_V_T = fastcodec.SENSOR_VECTOR_SLICES["time_usec"][0]
_V_POS = fastcodec.SENSOR_VECTOR_SLICES["pos_ned_m"][0]
SLOW_TICK_S = 0.05  # a vehicle tick this long (wall) is logged: at --speed 1 it delays the 1 kHz loop visibly


class SimEndReason(enum.Enum):
    COMPLETED = "completed"
    SIM_LOST = "simulator lost"
    SIM_STALLED = "simulator stalled"
    SIM_NEVER_SEEN = "simulator never answered"
    INTERRUPTED = "interrupted"


class SimLinkLoop:
    """Runs `app.on_sensor_frame(frame) -> SimActuatorFrame` once per sensor frame, in lockstep.

    `app` (a flightstack.vehicle.VehicleApp) also provides `on_sensor_vector(vec)` (the same tick from the
    compiled parser's sensor vector, taken for a tick without services: `service_due` False),
    `controller_status_vector()` (the CONTROLLER_STATUS of the tick, wire frames, sent back with every answer
    so that sim.tlog holds the reference and the observer estimates) and `on_sim_link_lost(reason: str)`.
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
        compiled_tick: bool = True,
    ) -> None:
        self.link = link
        self.app = app
        self.ss = SeqState(sysid, compid)
        self.parser = FrameParser()
        self.asm = SensorFrameAssembler()
        self._fast = fastcodec.SensorFrameParser()  # the usual chunk: exactly one sensor frame, one call
        self._answer = np.zeros(fastcodec.ANSWER_ENCODER.src_len)
        self.duration_us = duration_us
        self.stall_timeout_s = stall_timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.last_t_us: int | None = None
        self.ticks = 0
        self.duplicates = 0
        self.bad_frames = 0
        self.stop_requested = False
        self.prof_decode_s = self.prof_tick_s = self.prof_encode_s = self.prof_send_s = 0.0
        self.prof_compiled_s = 0.0  # the compiled ticks' share of prof_tick_s
        self.longest_tick_s = 0.0  # wall time of the slowest vehicle tick, and its simulated time
        self.longest_tick_t_us = 0
        self.slow_ticks = 0  # ticks longer than SLOW_TICK_S (each logged, the first few)
        self.fast_frames = 0  # sensor frames decoded on the fast path (profiling)
        self.compiled_ticks = 0  # ticks run by the compiled tick (profiling)
        self._compiled = CompiledTick() if compiled_tick else None
        self._force_sent: float | None = None

    def _heartbeat(self) -> bytes:
        return codec.pack_heartbeat(
            self.ss, dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4, 0, 0, dialect.MAV_STATE_ACTIVE, 3
        )

    def run(self) -> SimEndReason:
        self.link.send(self._heartbeat())
        last_rx = time.monotonic()
        while not self.stop_requested:
            timeout = self.connect_timeout_s if self.last_t_us is None else self.stall_timeout_s
            try:
                data = self.link.recv(0.05)
            except LinkClosed as exc:
                log.error("sim link closed by the simulator (%s) after t = %s us", exc, self.last_t_us)
                self.app.on_sim_link_lost("simulator closed the sim link")
                return SimEndReason.SIM_LOST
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
            t0 = time.perf_counter()
            if not self.parser.pending and self.asm.idle:
                vec = self._fast.sensor_vector(data)
                if vec is not None:
                    self.parser.frames += self._fast.frames
                    self.fast_frames += 1
                    self.prof_decode_s += time.perf_counter() - t0
                    if self._tick(None, vec):
                        return SimEndReason.COMPLETED
                    continue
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
                    return SimEndReason.COMPLETED
        return SimEndReason.INTERRUPTED

    def _tick(self, frame: SimSensorFrame | None, vec: np.ndarray | None = None) -> bool:
        """One control tick, of a frame or (frame None) of a sensor vector (protocol.fastcodec layout, time
        below 2**53); True when the run's last step has been answered. A vector's tick without services
        (VehicleApp.service_due False) and armed is the compiled tick (flightstack.fast_tick) when possible."""
        if frame is not None:
            t, p = frame.time_usec, frame.pos_ned_m
        else:
            t, p = int(vec[_V_T]), vec[_V_POS : _V_POS + 3].tolist()
        if self.last_t_us is not None and t <= self.last_t_us:
            self.duplicates += 1
            return False
        if (p[0] + p[1] + p[2]) * 0.0 != 0.0 and not all(math.isfinite(x) for x in p):  # (the sum: one test)
            log.warning("sensor frame at t = %d us has a non-finite position", t)
        t0 = time.perf_counter()
        app = self.app
        answer = None
        seq0 = self.ss.seq
        compiled = False
        if frame is not None:
            act = app.on_sensor_frame(frame)
        elif self._compiled is not None and not app.service_due and app.scheduler.armed:
            app.note_vector_tick(vec)
            answer, act = self._compiled.run(vec, t, app.scheduler, self.ss)
            compiled = True
        else:  # (a tick with services builds the frame there)
            act = app.on_sensor_vector(vec)
        t1 = time.perf_counter()
        data = b""
        force = float(app.scheduler.setpoint_vector[S_FD])  # (not .setpoint: an object built per tick)
        if force != self._force_sent or t % 1_000_000 == 0:
            # the contact-force target, whenever it changes and once a second, so that sim.tlog alone
            # holds everything the force metrics need; it goes first, as its sequence number says
            if answer is not None:
                self.ss.seq = seq0
                answer = None
                act = None
            data = codec.encode(self.ss, "FORCE_TARGET", t, 0, 0, force)
            self._force_sent = force
        if answer is not None:
            data = answer
        elif act is not None:
            data += self._encode_answer(act)
        else:  # the compiled tick's answer vector, re-encoded after the FORCE_TARGET
            data += fastcodec.ANSWER_ENCODER.encode(self._compiled.answer, self.ss)
        t2 = time.perf_counter()
        self.link.send(data)
        t3 = time.perf_counter()
        self.prof_tick_s += t1 - t0
        if compiled:
            self.compiled_ticks += 1
            self.prof_compiled_s += t1 - t0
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
        return self.duration_us is not None and t + 1000 >= self.duration_us

    def _encode_answer(self, act) -> bytes:
        """CONTROLLER_STATUS + HIL_ACTUATOR_CONTROLS in one compiled call (protocol.fastcodec); by the struct
        codec for a time_usec of 2**53 or more, which the compiled path's float64 would not carry exactly."""
        if act.time_usec >= 2**53:
            return codec.pack_controller_status(self.ss, *self.app.controller_status_fields()) + \
                codec.encode_actuator_frame(act, self.ss)
        v = self._answer
        v[: fastcodec.ANSWER_STATUS_LEN] = self.app.controller_status_vector()
        fastcodec.put_actuator_frame(v, act)
        return fastcodec.ANSWER_ENCODER.encode(v, self.ss)

    def profile(self) -> dict[str, float]:
        """Mean wall time per tick (us) of decoding, the vehicle tick (control, commander, GCS), encoding
        and the send call; and of the vehicle tick apart for the compiled ticks (flightstack.fast_tick, most
        ticks without services) and the others."""
        n = max(1, self.ticks)
        return {
            "ticks": self.ticks,
            "decode_us": 1e6 * self.prof_decode_s / n,
            "tick_us": 1e6 * self.prof_tick_s / n,
            "encode_us": 1e6 * self.prof_encode_s / n,
            "send_us": 1e6 * self.prof_send_s / n,
            "longest_tick_ms": 1e3 * self.longest_tick_s,
            "longest_tick_t_us": self.longest_tick_t_us,
            "slow_ticks": self.slow_ticks,
            "fast_frames": self.fast_frames,
            "compiled_ticks": self.compiled_ticks,
            "compiled_tick_us": 1e6 * self.prof_compiled_s / max(1, self.compiled_ticks),
            "other_tick_us": 1e6 * (self.prof_tick_s - self.prof_compiled_s) / max(1, self.ticks - self.compiled_ticks),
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
