"""A tick's answer in wire terms: CONTROLLER_STATUS (wire frames) and the actuator controls (normalised).

`actuator_controls` scales the controller's commands to the sim link's channels (design.md section 1):
controls[0..3] = rotor omega / ROTOR_OMEGA_MAX clipped to 0..1, controls[4..5] = joint qdd / JOINT_QDD_MAX
clipped to -1..1 (NaN: 0), the rest 0. The laws never see this scaling.

CONTROLLER_STATUS of a tick, from the scheduler's vectors in one compiled call:

The sim link sends it with every answer (so that sim.tlog holds the reference and the observer estimates)
and the GCS stream reuses it. Values in the message's XML field order, arrays flattened (N_STATUS):
    time_usec, pos_ref (3, local NED m), vel_ref (3, NED m/s), att_ref (3: roll, pitch, yaw NED rad),
    sliding (6: x, y, z NED, roll, pitch, yaw FRD), dob_force (3, NED N), dob_torque (3, FRD N m),
    wrench (4: thrust N, torques FRD N m), saturated (bits), dob_enabled (bits).
A value of the controller's output that float32 cannot carry (NaN, inf, beyond +-3.4e38) is sent as 0.
Frame flips through protocol.frames; the caller wraps the yaw reference (YAW_INDEX) with
protocol.frames.wrap_pi.
"""

from __future__ import annotations

import math

from flightstack.control.records import OUT, SETPOINT
from protocol import frames
from protocol.ids import JOINT_QDD_MAX_RAD_S2, ROTOR_OMEGA_MAX_RAD_S
from protocol.jitcache import njit, refresh_stale_caches
from protocol.simlink import N_CONTROLS

S, O = SETPOINT.at, OUT.at
_W_SCALE = 1.0 / ROTOR_OMEGA_MAX_RAD_S  # rotor speed (rad/s) -> controls[0..3]
_QDD_SCALE = 1.0 / JOINT_QDD_MAX_RAD_S2  # joint acceleration (rad/s^2) -> controls[4..5]

N_STATUS = 28
_F32_MAX = 3.4028234663852886e38
YAW_INDEX = 9
_flip = njit(frames.flip_vec3)


@njit
def _put3(dst, i, v):
    dst[i] = v[0]
    dst[i + 1] = v[1]
    dst[i + 2] = v[2]


@njit
def actuator_controls(out, dst):
    """The sim link's N_CONTROLS normalised controls of the output vector `out` (record OUT) into dst."""
    for i in range(4):
        c = out[O.rotor_omega_cmd_rad_s + i] * _W_SCALE
        dst[i] = 0.0 if not c > 0.0 else (1.0 if c > 1.0 else c)
    for j in range(2):
        c = out[O.joint_qdd_cmd_rad_s2 + j] * _QDD_SCALE
        dst[4 + j] = 0.0 if c != c else (1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
    for i in range(6, N_CONTROLS):
        dst[i] = 0.0


@njit
def status_into(t_us, sp, out, has_out, dob_mask, dst):
    """Write the N_STATUS values into dst: sp is the setpoint vector in force (record SETPOINT), out the tick's
    controller output vector (record OUT; ignored, and its fields sent as 0, when not has_out). The yaw
    reference dst[YAW_INDEX] is left unwrapped."""
    dst[0] = t_us
    _put3(dst, 1, _flip((sp[S.pos_w_m], sp[S.pos_w_m + 1], sp[S.pos_w_m + 2])))
    _put3(dst, 4, _flip((sp[S.vel_w_m_s], sp[S.vel_w_m_s + 1], sp[S.vel_w_m_s + 2])))
    if not has_out:
        for i in range(7, N_STATUS):
            dst[i] = 0.0
        return
    a, s, d, w = O.attitude_ref_rad, O.sliding_surfaces, O.dob_hat, O.wrench_applied
    _put3(dst, 7, (out[a], -out[a + 1], -out[a + 2]))  # Euler (roll, pitch, yaw) NWU/FLU -> NED/FRD
    _put3(dst, 10, _flip((out[s], out[s + 1], out[s + 2])))
    _put3(dst, 13, _flip((out[s + 3], out[s + 4], out[s + 5])))
    _put3(dst, 16, _flip((out[d], out[d + 1], out[d + 2])))
    _put3(dst, 19, _flip((out[d + 3], out[d + 4], out[d + 5])))
    dst[22] = out[w]
    dst[23] = out[w + 1]
    dst[24] = -out[w + 2]
    dst[25] = -out[w + 3]
    for i in range(1, 26):
        if not (abs(dst[i]) <= _F32_MAX):  # NaN, inf, or beyond float32 (the wire's type): sent as 0
            dst[i] = 0.0
    sat = out[O.saturation_bits]
    dst[26] = float(int(sat) & 0xF) if math.isfinite(sat) else 0.0
    dst[27] = float(dob_mask & 0x3F)


refresh_stale_caches(globals(), "status", extra=(_flip,))
