"""The 1 kHz tick: exactly one control tick per SimSensorFrame, on sensor time, no wall clock.

    frame -> Measurement (estimator) -> setpoint (validated; a rejected one never reaches the laws)
          -> Controller.update (paper-spec section 10 order) -> SimActuatorFrame

The actuator frame carries the same time_usec, flags bit 0 (lockstep) and the channel map of the dialect
XML: controls[0..3] = rotor omega / ROTOR_OMEGA_MAX (0..1), controls[4..5] = joint qdd / JOINT_QDD_MAX
(-1..1), the rest 0. Disarmed: all controls 0 and the controller held in reset.

Setpoints come from `set_setpoint` (commander, navigator, GCS) or from a `setpoint_source(t_us)` callable
evaluated every tick (trajectories). A non-finite or out-of-range setpoint is rejected with a reason; the
last accepted setpoint stays in force and `rejected_count` counts the rejections.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from flightstack.control.controller import Controller
from flightstack.control.types import ControllerOutput, Setpoint, validate_setpoint
from flightstack.estimator import Measurement, measurement_from_frame
from flightstack.params import ParamStore
from protocol.ids import JOINT_QDD_MAX_RAD_S2, ROTOR_OMEGA_MAX_RAD_S
from protocol.simlink import LOCKSTEP_FLAG, N_CONTROLS, SimActuatorFrame, SimSensorFrame

log = logging.getLogger(__name__)

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_HIL_ENABLED = 32
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1

_ZERO_TAIL = (0.0,) * (N_CONTROLS - 6)
_DISARMED_CONTROLS = (0.0,) * N_CONTROLS

SetpointSource = Callable[[int], Setpoint]


class Scheduler:
    def __init__(
        self,
        params: ParamStore,
        controller: Controller | None = None,
        setpoint: Setpoint | None = None,
        setpoint_source: SetpointSource | None = None,
    ) -> None:
        self.params = params
        self.controller = controller if controller is not None else Controller(params)
        self._setpoint = setpoint if setpoint is not None else Setpoint()
        self.setpoint_source = setpoint_source
        self.armed = False
        self.now_us: int | None = None
        self.tick_count = 0
        self.rejected_count = 0
        self.last_reject_reason: str | None = None
        self.last_measurement: Measurement | None = None
        self.last_output: ControllerOutput | None = None
        self.bad_measurement_count = 0
        self._limits = self.controller.gains.limits
        params.subscribe(self._on_param)
        self._w_scale = 1.0 / ROTOR_OMEGA_MAX_RAD_S
        self._q_scale = 1.0 / JOINT_QDD_MAX_RAD_S2

    def _on_param(self, name: str, value: float) -> None:
        self._limits = None  # rebuilt lazily from the controller's gains

    @property
    def limits(self):
        if self._limits is None:
            self._limits = type(self.controller.gains).from_params(self.params).limits
        return self._limits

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
        return self._setpoint

    def set_setpoint(self, sp: Setpoint) -> str | None:
        """Accept `sp` for the next ticks, or return why it is rejected (the previous one stays)."""
        reason = validate_setpoint(sp, self.limits)
        if reason is not None:
            self.rejected_count += 1
            if reason != self.last_reject_reason:
                log.warning("setpoint rejected: %s", reason)
            self.last_reject_reason = reason
            return reason
        self._setpoint = sp
        return None

    # --- the tick -----------------------------------------------------------------------------------------
    def on_sensor_frame(self, frame: SimSensorFrame) -> SimActuatorFrame:
        """Run exactly one tick for `frame`; its time_usec is the scheduler's "now"."""
        t_us = frame.time_usec
        self.now_us = t_us
        self.tick_count += 1
        meas = measurement_from_frame(frame)
        self.last_measurement = meas
        if self.setpoint_source is not None:
            self.set_setpoint(self.setpoint_source(t_us))
        if not self.armed:
            self.last_output = None
            return SimActuatorFrame(t_us, _DISARMED_CONTROLS, MAV_MODE_FLAG_HIL_ENABLED, LOCKSTEP_FLAG)
        if not meas.is_finite():
            # a corrupt sample must not reach the laws: hold the previous command (or zero)
            self.bad_measurement_count += 1
            log.warning("non-finite measurement at t=%d us ignored", t_us)
            prev = self.last_output
            if prev is None:
                return SimActuatorFrame(t_us, _DISARMED_CONTROLS, self._mode(), LOCKSTEP_FLAG)
            return SimActuatorFrame(t_us, self._controls(prev), self._mode(), LOCKSTEP_FLAG)
        out = self.controller.update(self._setpoint, meas)
        self.last_output = out
        return SimActuatorFrame(t_us, self._controls(out), self._mode(), LOCKSTEP_FLAG)

    def _mode(self) -> int:
        m = MAV_MODE_FLAG_HIL_ENABLED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return m | MAV_MODE_FLAG_SAFETY_ARMED if self.armed else m

    def _controls(self, out: ControllerOutput) -> tuple[float, ...]:
        v = out.vec[:6].tolist()
        ws, qs = self._w_scale, self._q_scale
        c = (v[0] * ws, v[1] * ws, v[2] * ws, v[3] * ws, v[4] * qs, v[5] * qs)
        for x in c:
            if not math.isfinite(x):  # cannot happen for finite inputs; never send it
                log.error("non-finite actuator command suppressed")
                return _DISARMED_CONTROLS
        return (
            min(max(c[0], 0.0), 1.0),
            min(max(c[1], 0.0), 1.0),
            min(max(c[2], 0.0), 1.0),
            min(max(c[3], 0.0), 1.0),
            min(max(c[4], -1.0), 1.0),
            min(max(c[5], -1.0), 1.0),
        ) + _ZERO_TAIL
