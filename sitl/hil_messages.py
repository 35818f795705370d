"""HIL_STATE_QUATERNION and HIL_GPS of a step, for PX4 compatibility, from the step's sensor vector.

The simulator adds HIL_STATE_QUATERNION every 20 ms and HIL_GPS every 100 ms (protocol.ids) to the step's
sensor frame. Their fields are integers in PX4's units (1e-7 deg, mm, cm/s, mG), too coarse for control;
the flight stack reads the sensor frame's own messages. `hil_state_vector` / `hil_gps_vector` fill the
fields, in XML order (protocol.fastcodec.HIL_STATE_ENCODER / HIL_GPS_ENCODER), from the sensor vector
(protocol.fastcodec layout: wire frames NED / FRD, SI units) and the GPS fix (lat, lon deg, alt AMSL m,
sitl._sensor_kernel.gps_values). The bridge's Python steps and the compiled lockstep loop
(sitl.lockstep_kernel) call the same compiled functions, so both send the same bytes.

Integer conversions as PX4's simulator bridge does them: degrees * 1e7 and metres * 1000 truncated, speeds
in cm/s and accelerations in mG rounded (half to even) and saturated to int16, ground speed and course in
cm/s and cdeg truncated; course 65535 (unknown) below 10 cm/s of ground speed.
"""

from __future__ import annotations

import math

import numpy as np

from protocol import fastcodec
from sitl.vec import jit, refresh_stale_caches

_V = fastcodec.SENSOR_VECTOR_SLICES
_T = _V["time_usec"][0]
_Q = _V["quat_ned_frd"][0]
_W = _V["omega_frd_rad_s"][0]
_VEL = _V["vel_ned_m_s"][0]
_ACC = _V["accel_frd_m_s2"][0]
_G0_M_S2 = 9.80665
N_HIL_STATE = fastcodec.HIL_STATE_ENCODER.src_len
N_HIL_GPS = fastcodec.HIL_GPS_ENCODER.src_len


@jit
def _i16(x):
    """Python's max(-32768, min(32767, int(round(x)))) for a finite x, else 0 (round: half to even)."""
    if not math.isfinite(x):
        return 0.0
    r = round(min(max(x, -40000.0), 40000.0))
    return float(max(-32768, min(32767, r)))


@jit
def _u16_trunc(x):
    """min(65535, int(x)) for x >= 0 (int: toward zero)."""
    return np.trunc(min(x, 65535.0))


@jit
def hil_state_vector(vec, lat_deg, lon_deg, alt_m, out):
    """HIL_STATE_QUATERNION's fields (XML order) into out: the frame's attitude (NED -> FRD quaternion),
    body rates (rad/s), the fix (1e-7 deg, mm), the NED velocity (cm/s), speed as both airspeeds (cm/s, no
    wind) and the specific force (mG, FRD)."""
    out[0] = vec[_T]
    for i in range(4):
        out[1 + i] = vec[_Q + i]
    for i in range(3):
        out[5 + i] = vec[_W + i]
    out[8] = np.trunc(lat_deg * 1e7)
    out[9] = np.trunc(lon_deg * 1e7)
    out[10] = np.trunc(alt_m * 1000.0)
    v0, v1, v2 = vec[_VEL], vec[_VEL + 1], vec[_VEL + 2]
    out[11] = _i16(v0 * 100.0)
    out[12] = _i16(v1 * 100.0)
    out[13] = _i16(v2 * 100.0)
    speed_cm_s = _u16_trunc(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) * 100.0)
    out[14] = speed_cm_s
    out[15] = speed_cm_s
    for i in range(3):
        out[16 + i] = _i16(vec[_ACC + i] / _G0_M_S2 * 1000.0)


@jit
def hil_gps_vector(vec, lat_deg, lon_deg, alt_m, out):
    """HIL_GPS's fields (XML order) into out: a 3D fix from 10 satellites, eph = epv = 100 (1 m), the
    fix (1e-7 deg, mm), ground speed (cm/s), NED velocity (cm/s), course over ground (cdeg)."""
    v0, v1, v2 = vec[_VEL], vec[_VEL + 1], vec[_VEL + 2]
    gs = np.trunc(math.sqrt(v0 * v0 + v1 * v1) * 100.0)
    out[0] = vec[_T]
    out[1] = 3.0  # GPS_FIX_TYPE_3D_FIX
    out[2] = np.trunc(lat_deg * 1e7)
    out[3] = np.trunc(lon_deg * 1e7)
    out[4] = np.trunc(alt_m * 1000.0)
    out[5] = 100.0
    out[6] = 100.0
    out[7] = min(65535.0, gs)
    out[8] = _i16(v0 * 100.0)
    out[9] = _i16(v1 * 100.0)
    out[10] = _i16(v2 * 100.0)
    if gs > 10.0:
        out[11] = _u16_trunc((math.degrees(math.atan2(v1, v0)) % 360.0) * 100.0)
    else:
        out[11] = 65535.0
    out[12] = 10.0
    out[13] = 0.0
    out[14] = 0.0


refresh_stale_caches(globals(), "hil_messages")
