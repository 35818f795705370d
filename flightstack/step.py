"""The flight stack's one step: a sensor frame's vector in, the tick's answer vector (and its bytes) out.

    sensor vector (protocol.simlink.SENSOR_FRAME, as protocol.fastcodec parses it)
      -> measurement (flightstack.estimator.measure: the one source of the step's measurement)
      -> setpoint check (the candidate is used only if valid, else the setpoint in force)
      -> control_step (flightstack.control.controller, armed and with a finite measurement)
      -> answer vector: CONTROLLER_STATUS (wire frames) + HIL_ACTUATOR_CONTROLS (normalised controls)
      -> its bytes (protocol.wirekernel.encode_packed), when asked

`flight_step` is the only compiled tick: the scheduler's Python tick (flightstack.scheduler, through
`Scheduler.on_sensor_vector` and `on_sensor_frame`) and the sim link's compiled loop (flightstack.fast_loop)
both call it. What it answers:
- armed, finite measurement: the laws' commands (mode ARMED_MODE);
- armed, non-finite measurement: the held command, the controls and status of `held` (the output in force,
  `held_mask` its observer mask; -1: there is none, the controls are 0); the laws do not run;
- disarmed: controls 0 and the status without the controller's fields (mode HIL_ENABLED).
The Python around it keeps the records of the tick (the setpoint accepted or rejected, the output in force,
counters); it does not compute any part of the answer.
"""

from __future__ import annotations

import numpy as np

from flightstack.control.controller import control_step
from flightstack.control.records import OUT
from flightstack.control.types import check_setpoint_vector
from flightstack.estimator import measure
from flightstack.status import N_STATUS, YAW_INDEX, actuator_controls, status_into
from protocol import fastcodec, frames
from protocol import wirekernel as wk
from protocol.jitcache import njit, refresh_stale_caches
from protocol.simlink import LOCKSTEP_FLAG, N_CONTROLS

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_HIL_ENABLED = 32
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
ARMED_MODE = MAV_MODE_FLAG_HIL_ENABLED | MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_SAFETY_ARMED
DISARMED_MODE = MAV_MODE_FLAG_HIL_ENABLED

_A_TIME, _A_CTRL, _A_MODE, _A_FLAGS = fastcodec.ANSWER_ACTUATOR_SLOTS
ANSWER_LEN = fastcodec.ANSWER_ENCODER.src_len  # the answer vector: CONTROLLER_STATUS then HIL_ACTUATOR_CONTROLS
assert fastcodec.ANSWER_STATUS_LEN == N_STATUS
_NO = OUT.size

wrap_pi = njit(frames.wrap_pi)  # the one wrap_pi (protocol.frames), compiled


@njit
def answer_into(t_us, sp, out, has_out, dob_mask, mode, ans):
    """The answer vector `ans` of a tick at t_us (float64 us): CONTROLLER_STATUS of setpoint sp and output
    out (its fields 0 when not has_out), the normalised controls of out (0 when not has_out), mode, flags."""
    status_into(t_us, sp, out, has_out, dob_mask, ans)
    ans[YAW_INDEX] = wrap_pi(ans[YAW_INDEX])
    ans[_A_TIME] = t_us
    if has_out:
        actuator_controls(out, ans[_A_CTRL : _A_CTRL + N_CONTROLS])
    else:
        for i in range(N_CONTROLS):
            ans[_A_CTRL + i] = 0.0
    ans[_A_MODE] = mode
    ans[_A_FLAGS] = LOCKSTEP_FLAG


@njit
def flight_step(t_us, fvec, g, x, lim, cand, cur, armed, out, held, held_mask, dob_mask, ans,
                encode, etab, econsts, seq, sysid, compid, obuf):  # fmt: skip
    """One tick at t_us (float64 us, below 2**53) of the frame in sensor vector fvec (see the module doc).

    g, x, dob_mask: the controller's gains, state (advanced in place) and observer mask; lim: the setpoint
    limits; cand: the candidate setpoint, cur: the one in force (both record SETPOINT; cand is cur when
    there is no new candidate); out: the tick's controller output (record OUT, written; zeros when the laws
    do not run); held, held_mask: the output in force and its mask (-1: none); ans: the answer vector
    (written). With `encode`, the answer's frames go into obuf from sequence number `seq` (encoder tables
    etab, econsts: protocol.fastcodec.FastEncoder.kernel_args).

    Returns (nbytes, measurement vector, finite, validation code of the candidate, next sequence number):
    nbytes > 0 the answer's bytes in obuf; 0 not asked to encode; < 0 the encoder refused a value (seq
    unchanged; FastEncoder.encode names it)."""
    m, finite = measure(fvec)
    code = check_setpoint_vector(cand, lim)
    sp = cand if code == 0 else cur
    if armed and finite:
        control_step(g, x, m, sp, out)
        answer_into(t_us, sp, out, True, dob_mask, ARMED_MODE, ans)
    else:
        for i in range(_NO):
            out[i] = 0.0
        if armed:  # the held command
            answer_into(t_us, sp, held, held_mask >= 0, held_mask, ARMED_MODE, ans)
        else:
            answer_into(t_us, sp, out, False, 0, DISARMED_MODE, ans)
    if not encode:
        return 0, m, finite, code, seq
    nb, seq2 = wk.encode_packed(ans, etab, econsts, seq, sysid, compid, obuf)
    if nb < 0:
        return nb, m, finite, code, seq
    return nb, m, finite, code, seq2


def new_answer() -> np.ndarray:
    """A zeroed answer vector (ANSWER_LEN float64)."""
    return np.zeros(ANSWER_LEN)


refresh_stale_caches(globals(), "step", extra=(wrap_pi,))
