"""The 1 kHz tick: exactly one control tick per SimSensorFrame, on sensor time, no wall clock.

    sensor vector -> flightstack.step.flight_step (measurement, setpoint check, control step, answer vector
    and, for the sim link, its bytes) -> the tick's records here

The one step is flightstack.step.flight_step; this class is the Python around it: the setpoint sources
evaluated before the step, the candidate accepted or rejected after it (with a reason, counted), the
measurement and output in force, arming. A frame object (`on_sensor_frame`: the in-process closed loop,
tests) is flattened into its sensor vector first (protocol.fastcodec.sensor_vector) and takes the same
step; a malformed frame (a field of the wrong length or type) becomes an all-NaN vector, which the step
refuses as a non-finite measurement. Anything else a tick raises is a fault and propagates.

The answer (`answer`, record of protocol.fastcodec.ANSWER_ENCODER: CONTROLLER_STATUS then
HIL_ACTUATOR_CONTROLS) carries the same time_usec, flags bit 0 (lockstep) and the channel map of the dialect
XML: controls[0..3] = rotor omega / ROTOR_OMEGA_MAX (0..1), controls[4..5] = joint qdd / JOINT_QDD_MAX
(-1..1), the rest 0. Disarmed: all controls 0 and the controller held in reset. A non-finite measurement is
not given to the laws: the previous command is held.

Setpoints come from `set_setpoint` (commander, navigator, GCS), or from a callable evaluated every tick
(trajectories): `setpoint_source(t_us) -> Setpoint`, or the cheaper `setpoint_vector_source(t_us) -> vector`
(record SETPOINT, e.g. FlightScenario.vector_at_us). A non-finite or out-of-range setpoint is rejected with
a reason; the last accepted setpoint stays in force and `rejected_count` counts the rejections.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from flightstack.control.controller import Controller
from flightstack.control.gains import LIMIT_SOURCES, limits_vector
from flightstack.control.records import OUT, SETPOINT
from flightstack.control.types import ControllerOutput, Setpoint, check_setpoint_vector, validate_setpoint_vector
from flightstack.estimator import Measurement
from flightstack.params import ParamStore
from flightstack.step import ARMED_MODE, flight_step, new_answer
from protocol import fastcodec
from protocol.codec import SeqState
from protocol.ids import SIM_STEP_US
from protocol.simlink import N_CONTROLS, SimActuatorFrame, SimSensorFrame

log = logging.getLogger(__name__)

__all__ = ["ARMED_MODE", "Scheduler", "StepPeriodError", "check_step_period"]


class StepPeriodError(Exception):
    """The simulator's step is not the flight stack's control period (protocol.ids.SIM_STEP_US)."""


def check_step_period(dt_us: int) -> None:
    """Raise StepPeriodError unless `dt_us` (the simulator's step, us) is the system's SIM_STEP_US."""
    if dt_us != SIM_STEP_US:
        raise StepPeriodError(
            f"the simulator steps every {dt_us} us, the flight stack's control laws run at {SIM_STEP_US} us "
            f"(protocol.ids.SIM_STEP_US): refusing to fly at the wrong period (integrator.dt_us must be {SIM_STEP_US})"
        )


_SP_SHAPE = (SETPOINT.size,)
_NO = OUT.size
_NO_OUT = np.zeros(_NO)  # the held output when there is none (its mask -1: not used)
_V_T = fastcodec.SENSOR_VECTOR_SLICES["time_usec"][0]
_A_TIME, _A_CTRL, _A_MODE, _A_FLAGS = fastcodec.ANSWER_ACTUATOR_SLOTS
_C0, _C1, _M, _F = _A_CTRL - _A_TIME, _A_CTRL - _A_TIME + N_CONTROLS, _A_MODE - _A_TIME, _A_FLAGS - _A_TIME

SetpointSource = Callable[[int], Setpoint]
SetpointVectorSource = Callable[[int], np.ndarray]  # t_us -> setpoint vector (record SETPOINT), e.g. FlightScenario


class Scheduler:
    def __init__(
        self,
        params: ParamStore,
        controller: Controller | None = None,
        setpoint: Setpoint | None = None,
        setpoint_source: SetpointSource | None = None,
        setpoint_vector_source: SetpointVectorSource | None = None,
    ) -> None:
        self.params = params
        self.controller = controller if controller is not None else Controller(params)
        self.setpoint_source = setpoint_source
        self.setpoint_vector_source = setpoint_vector_source
        self.armed = False
        self.now_us: int | None = None
        self.tick_count = 0
        self.rejected_count = 0
        self.last_reject_reason: str | None = None
        self.last_measurement: Measurement | None = None
        self.last_output: ControllerOutput | None = None
        self.bad_measurement_count = 0
        self._lim_vec = limits_vector(params)
        params.subscribe(self._on_param)
        self._setpoint = Setpoint()
        self._sp_vec = self._setpoint.to_vector()
        self.answer = new_answer()  # the last tick's answer vector (flightstack.step), overwritten by the next
        self.answer_nbytes = 0
        self.encode_answers(None)
        if setpoint is not None:
            reason = self.set_setpoint(setpoint)
            if reason is not None:
                raise ValueError(f"initial setpoint rejected: {reason}")

    def _on_param(self, name: str, value: float) -> None:
        LIMIT_SOURCES.apply(self._lim_vec, self.params, name)

    # --- commands ---------------------------------------------------------------------------------------
    def arm(self) -> None:
        if not self.armed:
            self.controller.reset()
            self.armed = True

    def disarm(self) -> None:
        self.armed = False
        self.controller.reset()

    @property
    def setpoint(self) -> Setpoint:
        """The setpoint in force (the last accepted one)."""
        if self._setpoint is None:  # accepted as a vector: build the object once, on demand
            self._setpoint = Setpoint.from_vector(self._sp_vec)
        return self._setpoint

    @property
    def setpoint_vector(self) -> np.ndarray:
        """The setpoint in force as its vector (record SETPOINT); read-only by convention."""
        return self._sp_vec

    def set_setpoint(self, sp: Setpoint) -> str | None:
        """Accept `sp` for the next ticks, or return why it is rejected (the previous one stays)."""
        try:
            vec = sp.to_vector()
        except (TypeError, ValueError, IndexError, AttributeError) as exc:
            return self._reject(f"malformed setpoint: {exc}")
        if check_setpoint_vector(vec, self._lim_vec) != 0:
            return self._reject(validate_setpoint_vector(vec, self._lim_vec) or "rejected")
        self._setpoint = sp
        self._sp_vec = vec
        return None

    def _reject(self, reason: str) -> str:
        self.rejected_count += 1
        if reason != self.last_reject_reason:
            log.warning("setpoint rejected: %s", reason)
        self.last_reject_reason = reason
        return reason

    # --- the tick -----------------------------------------------------------------------------------------
    def on_sensor_frame(self, frame: SimSensorFrame) -> SimActuatorFrame:
        """Run exactly one tick for `frame`; its time_usec is the scheduler's "now". The frame goes through
        its sensor vector into the one step (on_sensor_vector); a malformed one ticks as a non-finite
        measurement."""
        try:
            vec = fastcodec.sensor_vector(frame)
        except fastcodec.MALFORMED_FRAME as exc:
            log.warning("malformed sensor frame at t = %s us: %s", frame.time_usec, exc)
            vec = np.full(fastcodec.SENSOR_VECTOR_LEN, np.nan)
        self.tick(frame.time_usec, vec)
        return self.actuator_frame()

    def on_sensor_vector(self, vec: np.ndarray) -> SimActuatorFrame:
        """One tick for the frame held in sensor vector `vec` (protocol.fastcodec layout, float64, as the sim
        link's compiled parser leaves it; its time below 2**53)."""
        self.tick(int(vec[_V_T]), vec)
        return self.actuator_frame()

    def encode_answers(self, ss: SeqState | None, encoder: fastcodec.FastEncoder = fastcodec.ANSWER_ENCODER) -> None:
        """From now on every tick also encodes its answer (sequence numbers from ss, advanced), in the same
        compiled call: `answer_nbytes` and `answer_bytes()` (the sim link's). None: no encoding."""
        self.seq_state = ss
        etab, econsts, obuf = encoder.kernel_args()
        self._enc = (etab, econsts, np.zeros_like(obuf))  # (a buffer of this scheduler's own)
        self.encoder = encoder

    def tick(self, t_us: int, vec: np.ndarray) -> None:
        """One tick at t_us (us) of the frame in sensor vector `vec`: the setpoint sources, the one step
        (flightstack.step.flight_step: its answer in `answer`, and encoded when `encode_answers` was
        given a sequence state), then the tick's records (conclude_tick)."""
        cand_sp, cand, new = self._candidate(t_us)
        g, x, dob_mask = self.controller.kernel_args()
        held = self.last_output
        ss = self.seq_state
        etab, econsts, obuf = self._enc
        out = np.empty(_NO)
        if held is None:
            held_vec, held_mask = _NO_OUT, -1
        else:
            held_vec, held_mask = held.vec, held.dob_enabled_mask
        if ss is None:
            encode, seq, sysid, compid = False, 0, 0, 0
        else:
            encode, seq, sysid, compid = True, ss.seq, ss.sysid, ss.compid
        nb, mvec, finite, code, seq = flight_step(
            float(t_us), vec, g, x, self._lim_vec, cand, self._sp_vec, self.armed, out, held_vec, held_mask,
            dob_mask, self.answer, encode, etab, econsts, seq, sysid, compid, obuf,
        )  # fmt: skip
        self.answer_nbytes = nb
        if nb > 0:
            ss.seq = seq
        self.conclude_tick(t_us, mvec, finite, code, out, cand_sp, cand, new, dob_mask)

    def answer_bytes(self) -> bytes:
        """The last tick's encoded answer (answer_nbytes > 0; see encode_answers)."""
        return self._enc[2][: self.answer_nbytes].tobytes()

    def encoder_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(table, constants, output buffer) of the answer's encoding, for a compiled caller of the step
        (flightstack.fast_loop), which leaves the bytes where answer_bytes() reads them."""
        return self._enc

    def actuator_frame(self, t_us: int | None = None) -> SimActuatorFrame:
        """The last tick's actuator frame, from its answer vector (t_us: its exact time, when it is 2**53 or
        more, which the float64 answer does not hold exactly)."""
        a = self.answer[_A_TIME:].tolist()  # (time, controls..., mode, flags: the message's XML order)
        return SimActuatorFrame(int(a[0]) if t_us is None else t_us, tuple(a[_C0:_C1]), int(a[_M]), int(a[_F]))

    def _candidate(self, t_us: int) -> tuple:
        """The setpoint sources' candidate at t_us: (candidate Setpoint or None, candidate vector, whether it
        is new); the step takes the candidate, `setpoint_vector` (the one in force) and `limits_vector`."""
        cand_sp = None
        cand = self._sp_vec
        new = False
        if self.setpoint_vector_source is not None:
            v = self.setpoint_vector_source(t_us)
            if isinstance(v, np.ndarray) and v.shape == _SP_SHAPE and v.dtype == np.float64:
                cand, new = v, True
            else:
                self._reject(f"malformed setpoint vector: {type(v).__name__} {getattr(v, 'shape', '')}")
        elif self.setpoint_source is not None:
            cand_sp = self.setpoint_source(t_us)
            try:
                cand = cand_sp.to_vector()
                new = True
            except (TypeError, ValueError, IndexError, AttributeError) as exc:
                self._reject(f"malformed setpoint: {exc}")
                cand_sp, cand = None, self._sp_vec
        return cand_sp, cand, new

    def note_compiled_ticks(self, n: int, t_us: int, mvec, out, dob_mask, sp_vec) -> None:
        """n plain armed ticks that a compiled loop ran whole (flightstack.fast_loop: finite, every candidate
        accepted, the answers sent), the last at t_us with measurement vector mvec and output vector out;
        sp_vec: the setpoint vector they accepted last (None: the one in force was held)."""
        self.now_us = t_us
        self.tick_count += n
        self.last_measurement = Measurement(t_us, mvec, True)
        self.last_output = ControllerOutput(t_us, out, dob_mask, False)
        if sp_vec is not None:
            self._setpoint = None
            self._sp_vec = sp_vec

    @property
    def limits_vector(self) -> np.ndarray:
        """The setpoint limits (record LIMITS) the step checks a candidate against."""
        return self._lim_vec

    def conclude_tick(self, t_us, mvec, finite, code, out, cand_sp, cand, new, dob_mask) -> None:
        """The records of a tick at t_us after the step (its measurement vector, finiteness, the candidate's
        validation code, its output vector `out`): the clock and count, the measurement and output in
        force (a non-finite measurement keeps the held one), the candidate accepted or rejected."""
        self.now_us = t_us
        self.tick_count += 1
        self.last_measurement = Measurement(t_us, mvec, finite)
        rejected = False
        if new:
            if code == 0:
                self._setpoint = cand_sp
                self._sp_vec = cand
            else:
                self._reject(validate_setpoint_vector(cand, self._lim_vec) or "rejected")
                rejected = True
        if not self.armed:
            self.last_output = None
        elif not finite:
            self.bad_measurement_count += 1
            log.warning("non-finite measurement at t=%d us ignored", t_us)
        else:
            self.last_output = ControllerOutput(t_us, out, dob_mask, rejected)
