"""The simulator's values as they cross the sim link, shared by the SITL bridge and the in-process loop.

- `sample_to_frame(sample, truth)`: plant SensorSample (+ DisturbanceTruth) in the spec's frames (NWU/FLU)
  to a SimSensorFrame in wire frames (NED/FRD, through protocol.frames), every float rounded to float32
  exactly as `SimSensorFrame.rounded()` rounds it (same bits; done in one array conversion because
  `rounded()` costs ~30 us per frame, more than the whole control tick).
- `actuators_to_inputs(act)`: SimActuatorFrame controls (float32) to PlantInputs: rotor speed = c * 1100 rad/s
  (c clipped to 0..1), joint acceleration = c * 300 rad/s^2 (c clipped to -1..1); a NaN/inf channel commands
  0 and is counted.
"""

from __future__ import annotations

import math
from array import array

from protocol import frames
from protocol.ids import JOINT_QDD_MAX_RAD_S2, ROTOR_OMEGA_MAX_RAD_S
from protocol.simlink import SimActuatorFrame, SimSensorFrame
from sitl.dynamics import PlantInputs

_flip = frames.flip_vec3
_ZERO3 = (0.0, 0.0, 0.0)


def round_f32(values) -> list[float]:
    """Round every value to the nearest float32 (round-half-even, as struct '<f'); finite values beyond
    the float32 range become +-inf where struct would raise."""
    return array("f", values).tolist()


def sample_to_frame(sample, truth=None) -> SimSensorFrame:
    """SimSensorFrame (wire frames, float32-rounded) of one SensorSample and optional DisturbanceTruth."""
    s = sample
    if truth is not None:
        lf, lt = _flip(truth.lumped_force_w_n), _flip(truth.lumped_torque_nm)
        ef, et, af = _flip(truth.ext_force_w_n), _flip(truth.ext_torque_b_nm), _flip(truth.arm_force_w_n)
    else:
        lf = lt = ef = et = af = _ZERO3
    acc, gyr, mag = _flip(s.accel_b_m_s2), _flip(s.gyro_b_rad_s), _flip(s.mag_b_gauss)
    pos, vel, om = _flip(s.pos_w_m), _flip(s.vel_w_m_s), _flip(s.omega_b_rad_s)
    qt = frames.flip_quat(s.quat_w_b)
    fe = _flip(s.force_ee_w_n)
    q, qd, tq = s.q_rad, s.qd_rad_s, s.joint_torque_nm
    v = round_f32(
        (
            *acc, *gyr, *mag, s.abs_pressure_hpa, s.pressure_alt_m, s.temperature_c,
            *pos, *qt, *vel, *om, q[0], q[1], qd[0], qd[1], tq[0], tq[1], *fe, s.normal_force_n,
            *lf, *lt, *ef, *et, *af,
        )
    )  # fmt: skip
    return SimSensorFrame(
        int(s.t_us),
        (v[0], v[1], v[2]),
        (v[3], v[4], v[5]),
        (v[6], v[7], v[8]),
        v[9],
        v[10],
        v[11],
        (v[12], v[13], v[14]),
        (v[15], v[16], v[17], v[18]),
        (v[19], v[20], v[21]),
        (v[22], v[23], v[24]),
        (v[25], v[26]),
        (v[27], v[28]),
        (v[29], v[30]),
        (v[31], v[32], v[33]),
        v[34],
        1 if s.in_contact else 0,
        (v[35], v[36], v[37]),
        (v[38], v[39], v[40]),
        (v[41], v[42], v[43]),
        (v[44], v[45], v[46]),
        (v[47], v[48], v[49]),
    )


def round_actuator_frame(act: SimActuatorFrame) -> SimActuatorFrame:
    """The actuator frame as the wire carries it (controls float32), same bits as `act.rounded()`."""
    c = round_f32(act.controls)
    if len(c) != 16:
        raise ValueError(f"controls must have 16 values, got {len(c)}")
    return SimActuatorFrame(act.time_usec, tuple(c), act.mode, act.flags)


def _clip(x: float, lo: float, hi: float) -> tuple[float, int]:
    if not math.isfinite(x):
        return 0.0, 1
    if x < lo:
        return lo, 1 if x < lo - 1e-6 else 0
    if x > hi:
        return hi, 1 if x > hi + 1e-6 else 0
    return x, 0


def actuators_to_inputs(act: SimActuatorFrame) -> tuple[PlantInputs, int]:
    """(PlantInputs, number of non-finite or out-of-range channels) of one actuator frame."""
    c = act.controls
    bad = 0
    w = []
    for i in range(4):
        x, b = _clip(c[i], 0.0, 1.0)
        w.append(x * ROTOR_OMEGA_MAX_RAD_S)
        bad += b
    j = []
    for i in (4, 5):
        x, b = _clip(c[i], -1.0, 1.0)
        j.append(x * JOINT_QDD_MAX_RAD_S2)
        bad += b
    return PlantInputs((w[0], w[1], w[2], w[3]), (j[0], j[1])), bad


def sensor_frame(plant, with_truth: bool = True) -> SimSensorFrame:
    """The frame the simulator sends for the plant's current step (sensors + disturbance truth)."""
    return sample_to_frame(plant.sample(), plant.truth() if with_truth else None)


def geodetic(plant) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt AMSL m) of the vehicle's GPS fix at the current step."""
    s = plant.sample()
    return s.lat_deg, s.lon_deg, s.alt_amsl_m
