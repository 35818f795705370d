"""The sensor profiles inside the sim step (issue 18, design.md section 9): GROUND_TRUTH every step, and with a
profile other than `ideal` the sensor models of `sitl.sensor_models` applied to the step's exact sensor frame.

The step's vector (record STEP_FRAME) is the sensor frame (protocol.simlink.SENSOR_FRAME, wire frames NED / FRD,
float32-rounded) followed by STEP_EXTRA (HIL_SENSOR.fields_updated, the delivered pose's capture time, source
and quality) and by GROUND_TRUTH's fields in XML order (prefixed `truth_`). The encoders below pack the step's
messages from that one vector:

- `ideal` (mode 0, the default): today's five messages (protocol.fastcodec.SENSOR_ENCODER: exact values every
  step, no delay), then GROUND_TRUTH; HIL_STATE_QUATERNION and HIL_GPS on their steps (50 / 10 Hz, exact);
- a sensor profile (mode 1): HIL_SENSOR (IMU every step; magnetometer and barometer fields on their own steps,
  flagged in `fields_updated` as PX4 reads them), ODOMETRY on the steps a motion-capture pose is delivered
  (after its latency, `time_usec` = capture time, estimator_type MOCAP, quality 100; none during a dropout, none
  without [mocap]), JOINT_STATE (the encoders), CONTACT_WRENCH (the tip force/torque sensor), DISTURBANCE_TRUTH,
  GROUND_TRUTH, HIL_STATE_QUATERNION (50 Hz, exact: PX4's HIL truth message) and HIL_GPS on the steps a fix is
  delivered (after its latency, `time_usec` = capture time; none without [gps]).

The models (one compiled function, `apply_profile`, the maths of sitl/sensor_models.py on wire-frame vectors):
gyro and accelerometer: white noise from the density, turn-on bias, random walk, Gauss-Markov instability,
quantisation, saturation, at their rate (held between samples); magnetometer: hard iron, noise, quantisation,
range; barometer: ISA pressure, turn-on offset, drift (random walk), noise, quantisation; GPS: half the variance
Gauss-Markov, half white, velocity white, RTK stds when `rtk`; motion capture: position and attitude noise,
dropouts (two-state chain), latency, velocity and rates as finite differences of the delivered poses; joint
encoders: angle quantised to the counts, rate from successive readings; tip F/T: first-order bandwidth,
turn-on bias, drift, noise, resolution, range (in NED axes; the normal force is the true normal force minus
the sensor's error along NED z, in_contact is the normal force above five noise deviations). A sensor a profile
lacks: its HIL_SENSOR fields are zero and unflagged, no ODOMETRY / HIL_GPS, joints exact (the servo's own
encoder), CONTACT_WRENCH zero (no F/T sensor). Joint torques stay exact.

Random draws: the profile's own rows (PNOISE, one row a step, one row of turn-on values at power-up) from a
generator spawned from the simulator's (`numpy.random.Generator.spawn`: no draw taken from it, so `ideal` runs
draw exactly what they drew before; same seed, same flight). Pure: no I/O; runs as plain Python under
NUMBA_DISABLE_JIT=1.
"""

from __future__ import annotations

import math

import numpy as np

from protocol import codec, fastcodec
from protocol.generated import aerial_manipulator as dialect
from protocol.records import Field, Record, record
from protocol.simlink import SENSOR_FRAME
from sitl import sensor_models as sm
from sitl._sensor_kernel import S_AT, flip_quat, flip_vec3, ned_to_global_deg
from sitl._sensor_kernel import quat_mul as _qmul  # the one Hamilton product of the sensor kernels
from sitl.dynamics import A_AT
from sitl.state import X_AT
from sitl.vec import jit, refresh_stale_caches

STEP_US = 1000  # the system step (sitl.sensor_models.STEP_US, protocol.ids.SIM_STEP_US)

# ---- the step's vector ---------------------------------------------------------------------------------------
STEP_EXTRA = record("StepExtra", [
    ("fields_updated", 1, "", "", "HIL_SENSOR.fields_updated of the step (HIL_SENSOR_UPDATED_FLAGS)"),
    ("odom_time_usec", 1, "us", "", "capture time of the pose ODOMETRY delivers"),
    ("odom_estimator_type", 1, "", "", "MAV_ESTIMATOR_TYPE of the pose"),
    ("odom_quality", 1, "%", "", "ODOMETRY.quality"),
])  # fmt: skip
GROUND_TRUTH = fastcodec.GROUND_TRUTH  # its fields in XML order
STEP_FRAME = Record("SimStepFrame", (*SENSOR_FRAME.fields, *STEP_EXTRA.fields,
                                     *(Field("truth_" + f.name, f.size) for f in GROUND_TRUTH.fields)))  # fmt: skip
V_AT = STEP_FRAME.at  # offsets in the step's vector: vec[V_AT.truth_gyro_bias + 1]
N_STEP_FRAME = STEP_FRAME.size

FIELDS_IMU = (dialect.HIL_SENSOR_UPDATED_XACC | dialect.HIL_SENSOR_UPDATED_YACC | dialect.HIL_SENSOR_UPDATED_ZACC
              | dialect.HIL_SENSOR_UPDATED_XGYRO | dialect.HIL_SENSOR_UPDATED_YGYRO
              | dialect.HIL_SENSOR_UPDATED_ZGYRO)  # fmt: skip
FIELDS_ACC = dialect.HIL_SENSOR_UPDATED_XACC | dialect.HIL_SENSOR_UPDATED_YACC | dialect.HIL_SENSOR_UPDATED_ZACC
FIELDS_GYRO = FIELDS_IMU & ~FIELDS_ACC
FIELDS_MAG = dialect.HIL_SENSOR_UPDATED_XMAG | dialect.HIL_SENSOR_UPDATED_YMAG | dialect.HIL_SENSOR_UPDATED_ZMAG
FIELDS_BARO = (dialect.HIL_SENSOR_UPDATED_ABS_PRESSURE | dialect.HIL_SENSOR_UPDATED_PRESSURE_ALT
               | dialect.HIL_SENSOR_UPDATED_TEMPERATURE)  # fmt: skip
MOCAP_ESTIMATOR_TYPE = dialect.MAV_ESTIMATOR_TYPE_MOCAP
GPS_FIX_3D = dialect.GPS_FIX_TYPE_3D_FIX
GPS_FIX_RTK = dialect.GPS_FIX_TYPE_RTK_FIXED


def _sensor_source(messages: tuple[str, ...]) -> dict:
    """Source indices (in STEP_FRAME) of the sensor frame's fields that travel in `messages`."""
    src = {}
    for name, (msg, fields) in codec.SENSOR_FRAME_FIELDS.items():
        if msg not in messages:
            continue
        o, n = SENSOR_FRAME.slices[name].start, SENSOR_FRAME.field(name).size
        if isinstance(fields, str):
            src[(msg, fields)] = tuple(range(o, o + n)) if n > 1 else o
        else:
            for j, f in enumerate(fields):
                src[(msg, f)] = o + j
    for msg in messages:
        src[(msg, "time_usec")] = V_AT.time_usec
    return src


def _truth_source() -> dict:
    src = {}
    for f in GROUND_TRUTH.fields:
        o = STEP_FRAME.slices["truth_" + f.name].start
        src[("GROUND_TRUTH", f.name)] = tuple(range(o, o + f.size)) if f.size > 1 else o
    return src


def _consts(messages: tuple[str, ...], skip: tuple[str, ...] = ()) -> dict:
    return {k: v for k, v in codec.SENSOR_FRAME_CONSTANTS.items() if k[0] in messages and k[1] not in skip}


TRUTH_ENCODER = fastcodec.FastEncoder(("GROUND_TRUTH",), _truth_source(), {})
_HS = ("HIL_SENSOR",)
HIL_SENSOR_ENCODER = fastcodec.FastEncoder(_HS, {**_sensor_source(_HS), ("HIL_SENSOR", "fields_updated"):
                                                 V_AT.fields_updated}, _consts(_HS, ("fields_updated",)))  # fmt: skip
_OD = ("ODOMETRY",)
ODOMETRY_ENCODER = fastcodec.FastEncoder(_OD, {**_sensor_source(_OD), ("ODOMETRY", "time_usec"): V_AT.odom_time_usec,
                                               ("ODOMETRY", "estimator_type"): V_AT.odom_estimator_type,
                                               ("ODOMETRY", "quality"): V_AT.odom_quality},
                                         _consts(_OD, ("estimator_type", "quality")))  # fmt: skip
_REST = ("JOINT_STATE", "CONTACT_WRENCH", "DISTURBANCE_TRUTH")
REST_ENCODER = fastcodec.FastEncoder((*_REST, "GROUND_TRUTH"), {**_sensor_source(_REST), **_truth_source()},
                                     _consts(_REST))  # fmt: skip
"""The step's encoders, in the order `lockstep_kernel.encode` takes them (tables / constants): the sensor frame
(fastcodec.SENSOR_ENCODER, ideal), GROUND_TRUTH (ideal), and for a profile HIL_SENSOR, ODOMETRY, and
JOINT_STATE + CONTACT_WRENCH + DISTURBANCE_TRUTH + GROUND_TRUTH."""
STEP_ENCODERS = (fastcodec.SENSOR_ENCODER, TRUTH_ENCODER, HIL_SENSOR_ENCODER, ODOMETRY_ENCODER, REST_ENCODER,
                 fastcodec.HIL_STATE_ENCODER, fastcodec.HIL_GPS_ENCODER)  # fmt: skip
E_FRAME, E_TRUTH, E_HIL_SENSOR, E_ODOMETRY, E_REST, E_HIL_STATE, E_HIL_GPS = range(7)


def encoder_tables() -> tuple[tuple, tuple, int]:
    """(tables, constants, bytes of room a step needs) of STEP_ENCODERS, for lockstep_kernel.encode."""
    tabs = tuple(e.kernel_args()[0] for e in STEP_ENCODERS)
    consts = tuple(e.kernel_args()[1] for e in STEP_ENCODERS)
    return tabs, consts, sum(e.kernel_args()[2].shape[0] for e in STEP_ENCODERS)


# ---- the profile's configuration, state and draws ---------------------------------------------------------
SECTIONS = ("gyro", "accel", "mag", "baro", "gps", "mocap", "encoder", "ft")
RING = 16  # room of the delay lines, in samples (a profile whose latency needs more is refused)
PCFG = record("SensorProfileConfig", [
    ("has", 8, "0/1", "", "section present, in SECTIONS order"),
    ("period", 8, "steps", "", "sampling period of each section (1 kHz steps)"),
    ("latency", 8, "steps", "", "latency of each section, whole steps (mocap and gps use it)"),
    ("gyro", sm.TRIAD.size), ("accel", sm.TRIAD.size), ("mag", sm.MAG.size), ("baro", sm.BARO.size),
    ("gps", sm.GPS.size), ("mocap", sm.MOCAP.size), ("encoder", sm.ENCODER.size), ("ft", sm.FT.size),
])  # fmt: skip
C_AT = PCFG.at
TR, MG, BA, GP, MC, EN, FT = sm.TRIAD.at, sm.MAG.at, sm.BARO.at, sm.GPS.at, sm.MOCAP.at, sm.ENCODER.at, sm.FT.at
K_GYRO, K_ACCEL, K_MAG, K_BARO, K_GPS, K_MOCAP, K_ENC, K_FT = range(8)

MSTATE = record("SensorProfileState", [
    ("gyro_bias_on", 3, "rad/s", "FRD"), ("gyro_rw", 3, "rad/s", "FRD"), ("gyro_gm", 3, "rad/s", "FRD"),
    ("gyro_out", 3, "rad/s", "FRD", "last sample (held between samples)"),
    ("accel_bias_on", 3, "m/s^2", "FRD"), ("accel_rw", 3, "m/s^2", "FRD"), ("accel_gm", 3, "m/s^2", "FRD"),
    ("accel_out", 3, "m/s^2", "FRD"),
    ("mag_hard_iron", 3, "gauss", "FRD"), ("mag_out", 3, "gauss", "FRD"),
    ("baro_offset_pa", 1, "Pa"), ("baro_drift_pa", 1, "Pa"), ("baro_hpa", 1, "hPa"), ("baro_alt_m", 1, "m"),
    ("baro_temp_c", 1, "degC"), ("baro_bias_m", 1, "m", "", "pressure-altitude error of offset + drift"),
    ("gps_err", 3, "m", "NED", "correlated position error"),
    ("gps_ring", RING * 8, "", "", "fixes captured, by capture index % RING: valid, lat, lon, alt, vn, ve, vd, t"),
    ("mocap_dropout", 1, "0/1"),
    ("mocap_ring", RING * 9, "", "", "poses captured: valid, x, y, z (NED), q (NED -> FRD), t"),
    ("mocap_last", 8, "", "", "last delivered pose: x, y, z, q w x y z, t (us)"), ("mocap_has_last", 1, "0/1"),
    ("mocap_vel", 3, "m/s", "NED"), ("mocap_omega", 3, "rad/s", "FRD"),
    ("enc_last", 2, "rad"), ("enc_has_last", 1, "0/1"), ("enc_q", 2, "rad"), ("enc_qd", 2, "rad/s"),
    ("ft_filt", 3, "N", "NED"), ("ft_bias_on", 3, "N", "NED"), ("ft_rw", 3, "N", "NED"), ("ft_out", 3, "N", "NED"),
    ("ft_fn", 1, "N"), ("ft_contact", 1, "0/1"),
])  # fmt: skip
M_AT = MSTATE.at

# one row a step: the order of the draws
PNOISE = record("SensorProfileNoise", [
    ("gyro", 9), ("accel", 9), ("mag", 3), ("baro", 2), ("mocap", 6), ("mocap_u", 1), ("ft", 6), ("gps", 9),
])  # fmt: skip
Z_AT = PNOISE.at
N_PNOISE = PNOISE.size
# the power-up draws (one row of N_PNOISE)
TURN_ON = record("SensorProfileTurnOn", [
    ("gyro_on", 3), ("gyro_gm", 3), ("accel_on", 3), ("accel_gm", 3), ("mag", 3), ("baro", 1), ("ft", 3),
    ("gps", 3),
])  # fmt: skip
assert TURN_ON.size <= N_PNOISE


class SensorProfile:
    """A loaded profile: `name`, `mode` (0: ideal, the exact path; 1: the models), `config` (PCFG vector),
    `sections` (the profile's {section: config vector}) and `description`."""

    def __init__(self, name: str, overrides=()) -> None:
        import tomllib

        self.name = name
        self.sections = sm.load_profile(name, overrides)
        path = sm.PROFILE_DIR / f"{name}.toml" if not name.endswith(".toml") else __import__("pathlib").Path(name)
        self.description = tomllib.loads(path.read_text())["profile"]["description"]
        self.overrides = list(overrides)
        self.mode = 0 if name == "ideal" and not self.overrides else 1
        self.config = pack_config(self.sections)

    def as_dict(self) -> dict:
        """What sim_config.json records: name, description, mode, overrides and every section's values."""
        out = {"name": self.name, "description": self.description, "mode": self.mode, "overrides": self.overrides}
        for sec, vec in self.sections.items():
            rec = sm.MODELS[sec]
            out[sec] = {f.name: (float(vec[rec.slices[f.name]][0]) if f.size == 1 else vec[rec.slices[f.name]].tolist())
                        for f in rec.fields}  # fmt: skip
        return out


def split_sim_set(items) -> tuple[list[str], list[str]]:
    """--sim-set items: (the simulator's `section.key=value`, the sensor profile's `section.key=value` of the
    items written `sensors.SECTION.KEY=VALUE` with SECTION one of SECTIONS)."""
    sim, prof = [], []
    for item in items:
        key, sep, rhs = item.partition("=")
        parts = key.strip().split(".")
        if sep and len(parts) == 3 and parts[0] == "sensors" and parts[1] in SECTIONS:
            prof.append(f"{parts[1]}.{parts[2]}={rhs}")
        else:
            sim.append(item)
    return sim, prof


def pack_config(sections: dict[str, np.ndarray]) -> np.ndarray:
    """The PCFG vector of a profile's sections; ProfileError for a latency the delay lines cannot hold."""
    c = PCFG.zeros()
    for k, sec in enumerate(SECTIONS):
        vec = sections.get(sec)
        if vec is None:
            c[C_AT.period + k] = 1.0
            continue
        rec = sm.MODELS[sec]
        c[C_AT.has + k] = 1.0
        c[PCFG.slices[sec]] = vec
        period = sm.period_steps(vec[rec.at.rate_hz], STEP_US)
        c[C_AT.period + k] = period
        if "latency_s" in rec.slices:
            lat = sm.DelayLine(vec[rec.at.latency_s], STEP_US).latency_us // STEP_US
            if lat // period + 2 > RING:
                raise sm.ProfileError(f"{sec}.latency_s: {vec[rec.at.latency_s]} s is more than {RING - 2} samples "
                                      f"of {sec}.rate_hz")  # fmt: skip
            c[C_AT.latency + k] = lat
    return c


class ProfileNoise:
    """The profile's draws: a generator spawned from the simulator's (no draw taken from it), one PNOISE row a
    step, in blocks as sitl.sensors.SensorModel draws its own (`draw_block(n)`, then `commit_block(k)`)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng.spawn(1)[0]
        self._before = None
        self._block = np.zeros((0, N_PNOISE))

    def turn_on(self) -> np.ndarray:
        return self._rng.standard_normal(N_PNOISE)

    def draw_block(self, n: int) -> np.ndarray:
        self._before = self._rng.bit_generator.state
        self._block = self._rng.standard_normal((max(n, 1), N_PNOISE))
        return self._block

    def commit_block(self, k: int) -> None:
        if k < self._block.shape[0]:
            self._rng.bit_generator.state = self._before
            if k > 0:
                self._rng.standard_normal((k, N_PNOISE))


def init_state(cfg: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The models' state at power-up from one row of turn-on draws z (TURN_ON order)."""
    s = MSTATE.zeros()
    t = TURN_ON.at
    for k, (sec, on, gm) in enumerate((("gyro", M_AT.gyro_bias_on, M_AT.gyro_gm),
                                       ("accel", M_AT.accel_bias_on, M_AT.accel_gm))):  # fmt: skip
        o = C_AT.gyro if sec == "gyro" else C_AT.accel
        zo = t.gyro_on if k == 0 else t.accel_on
        zg = t.gyro_gm if k == 0 else t.accel_gm
        s[on : on + 3] = z[zo : zo + 3] * cfg[o + TR.bias_turn_on_std]
        s[gm : gm + 3] = z[zg : zg + 3] * cfg[o + TR.bias_instability_std]
    s[M_AT.mag_hard_iron : M_AT.mag_hard_iron + 3] = z[t.mag : t.mag + 3] * cfg[C_AT.mag + MG.hard_iron_std_gauss]
    s[M_AT.baro_offset_pa] = z[t.baro] * cfg[C_AT.baro + BA.offset_std_pa]
    s[M_AT.ft_bias_on : M_AT.ft_bias_on + 3] = z[t.ft : t.ft + 3] * cfg[C_AT.ft + FT.bias_turn_on_std_n]
    h, v = _gps_std(cfg)
    sd = np.array((h, h, v)) / math.sqrt(2.0)
    s[M_AT.gps_err : M_AT.gps_err + 3] = z[t.gps : t.gps + 3] * sd
    return s


@jit
def _gps_std(c):
    if c[C_AT.gps + GP.rtk] > 0.5:
        return c[C_AT.gps + GP.rtk_h_std_m], c[C_AT.gps + GP.rtk_v_std_m]
    return c[C_AT.gps + GP.h_std_m], c[C_AT.gps + GP.v_std_m]


# ---- the compiled models -------------------------------------------------------------------------------------
@jit
def _quant(x, step):
    if step > 0.0:
        return np.round(x / step) * step
    return x


@jit
def _sat(x, lim):
    if lim > 0.0:
        return min(max(x, -lim), lim)
    return x


@jit
def _f32(v):
    return float(np.float32(v))


@jit
def truth_into(t_us, x, aux, ms, vec):
    """GROUND_TRUTH's fields into vec (STEP_FRAME's truth_*): the exact state in wire frames, the tip force,
    contact flag and the models' true biases (ms; zeros in ideal)."""
    pos = flip_vec3((x[X_AT.pos_w_m], x[X_AT.pos_w_m + 1], x[X_AT.pos_w_m + 2]))
    vel = flip_vec3((x[X_AT.vel_w_m_s], x[X_AT.vel_w_m_s + 1], x[X_AT.vel_w_m_s + 2]))
    q = flip_quat((x[X_AT.quat_w_b], x[X_AT.quat_w_b + 1], x[X_AT.quat_w_b + 2], x[X_AT.quat_w_b + 3]))
    om = flip_vec3((x[X_AT.omega_b_rad_s], x[X_AT.omega_b_rad_s + 1], x[X_AT.omega_b_rad_s + 2]))
    f = flip_vec3((aux[A_AT.f_env_w], aux[A_AT.f_env_w + 1], aux[A_AT.f_env_w + 2]))
    vec[V_AT.truth_time_usec] = t_us
    for i in range(3):
        vec[V_AT.truth_position + i] = _f32(pos[i])
        vec[V_AT.truth_velocity + i] = _f32(vel[i])
        vec[V_AT.truth_rates + i] = _f32(om[i])
        vec[V_AT.truth_tip_force + i] = _f32(f[i])
    for i in range(4):
        vec[V_AT.truth_q + i] = _f32(q[i])
    for i in range(2):
        vec[V_AT.truth_joint_position + i] = _f32(x[X_AT.q_rad + i])
        vec[V_AT.truth_joint_velocity + i] = _f32(x[X_AT.qd_rad_s + i])
    truth_biases_into(ms, vec)
    vec[V_AT.truth_in_contact] = 1.0 if aux[A_AT.in_contact] > 0.5 else 0.0


@jit
def truth_biases_into(ms, vec):
    """GROUND_TRUTH's bias fields into vec from the models' state ms (after this step's update)."""
    for i in range(3):
        vec[V_AT.truth_gyro_bias + i] = _f32(ms[M_AT.gyro_bias_on + i] + ms[M_AT.gyro_rw + i] + ms[M_AT.gyro_gm + i])
        vec[V_AT.truth_accel_bias + i] = _f32(ms[M_AT.accel_bias_on + i] + ms[M_AT.accel_rw + i]
                                              + ms[M_AT.accel_gm + i])  # fmt: skip
    vec[V_AT.truth_baro_bias] = _f32(ms[M_AT.baro_bias_m])


@jit
def _due(t_us, c, k):
    return (t_us // STEP_US) % int(c[C_AT.period + k]) == 0


@jit
def _triad(t_us, c, ms, z, vec, k, co, on, rw, gm, out, zo, vo):
    """Gyro (k = K_GYRO) or accelerometer: the bias states advance one sample, the reading into vec[vo:]."""
    if c[C_AT.has + k] < 0.5:
        for i in range(3):
            vec[vo + i] = 0.0
        return False
    if _due(t_us, c, k):
        rate = c[co + TR.rate_hz]
        dt = 1.0 / rate
        tau = c[co + TR.bias_corr_time_s]
        a = math.exp(-dt / tau) if tau > 0.0 else 0.0
        for i in range(3):
            ms[rw + i] += c[co + TR.bias_rw_density] * math.sqrt(dt) * z[zo + 3 + i]
            if tau > 0.0:
                ms[gm + i] = a * ms[gm + i] + c[co + TR.bias_instability_std] * math.sqrt(1.0 - a * a) * z[zo + 6 + i]
            y = (vec[vo + i] + ms[on + i] + ms[rw + i] + ms[gm + i]
                 + c[co + TR.noise_density] * math.sqrt(rate) * z[zo + i])  # fmt: skip
            ms[out + i] = _sat(_quant(y, c[co + TR.quant_step]), c[co + TR.range])
        updated = True
    else:
        updated = False
    for i in range(3):
        vec[vo + i] = _f32(ms[out + i])
    return updated


_ISA_T0_K, _ISA_L_K_M, _ISA_EXP = 288.15, 0.0065, 5.25588


@jit
def _isa_p(alt, p0):
    return p0 * (1.0 - _ISA_L_K_M * alt / _ISA_T0_K) ** _ISA_EXP


@jit
def _isa_alt(p, p0):
    return _ISA_T0_K / _ISA_L_K_M * (1.0 - (p / p0) ** (1.0 / _ISA_EXP))


@jit
def _phi(z):
    """The standard normal's distribution function: a uniform draw from a normal one."""
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


@jit
def apply_profile(t_us, vec, hg, c, ms, zp, row, sp):
    """The profile's models on the step's exact sensor frame vec (STEP_FRAME, wire frames) in place, and HIL_GPS's
    fields into hg when a fix is delivered this step; zp[row]: this step's PNOISE draws; sp: the simulator's
    sensor parameters (home position). Returns bit 0: ODOMETRY delivered this step, bit 1: HIL_GPS."""
    z = zp[row]
    flags = 0
    fu = 0
    # --- IMU
    if _triad(t_us, c, ms, z, vec, K_GYRO, C_AT.gyro, M_AT.gyro_bias_on, M_AT.gyro_rw, M_AT.gyro_gm, M_AT.gyro_out,
              Z_AT.gyro, V_AT.gyro_frd_rad_s):  # fmt: skip
        fu |= FIELDS_GYRO
    if _triad(t_us, c, ms, z, vec, K_ACCEL, C_AT.accel, M_AT.accel_bias_on, M_AT.accel_rw, M_AT.accel_gm,
              M_AT.accel_out, Z_AT.accel, V_AT.accel_frd_m_s2):  # fmt: skip
        fu |= FIELDS_ACC
    # --- magnetometer
    if c[C_AT.has + K_MAG] > 0.5:
        if _due(t_us, c, K_MAG):
            for i in range(3):
                y = (
                    vec[V_AT.mag_frd_gauss + i]
                    + ms[M_AT.mag_hard_iron + i]
                    + c[C_AT.mag + MG.noise_std_gauss] * z[Z_AT.mag + i]
                )
                ms[M_AT.mag_out + i] = _sat(_quant(y, c[C_AT.mag + MG.quant_step_gauss]), c[C_AT.mag + MG.range_gauss])
            fu |= FIELDS_MAG
        for i in range(3):
            vec[V_AT.mag_frd_gauss + i] = _f32(ms[M_AT.mag_out + i])
    else:
        for i in range(3):
            vec[V_AT.mag_frd_gauss + i] = 0.0
    # --- barometer
    if c[C_AT.has + K_BARO] > 0.5:
        if _due(t_us, c, K_BARO):
            g_p = c[C_AT.baro + BA.ground_pressure_pa]
            g_alt = c[C_AT.baro + BA.ground_alt_amsl_m]
            p_sl = g_p / (1.0 - _ISA_L_K_M * g_alt / _ISA_T0_K) ** _ISA_EXP  # QNH
            ms[M_AT.baro_drift_pa] += c[C_AT.baro + BA.drift_rw_pa_sqrt_s] * math.sqrt(
                1.0 / c[C_AT.baro + BA.rate_hz]) * z[Z_AT.baro + 1]  # fmt: skip
            h = -vec[V_AT.truth_position + 2]
            p_true = _isa_p(g_alt + h, p_sl)
            err = ms[M_AT.baro_offset_pa] + ms[M_AT.baro_drift_pa]
            p = _quant(p_true + err + c[C_AT.baro + BA.noise_std_pa] * z[Z_AT.baro], c[C_AT.baro + BA.quant_step_pa])
            ms[M_AT.baro_hpa] = p / 100.0
            ms[M_AT.baro_alt_m] = _isa_alt(p, p_sl)
            ms[M_AT.baro_temp_c] = vec[V_AT.temperature_c]
            ms[M_AT.baro_bias_m] = _isa_alt(p_true + err, p_sl) - _isa_alt(p_true, p_sl)
            fu |= FIELDS_BARO
        vec[V_AT.abs_pressure_hpa] = _f32(ms[M_AT.baro_hpa])
        vec[V_AT.pressure_alt_m] = _f32(ms[M_AT.baro_alt_m])
        vec[V_AT.temperature_c] = _f32(ms[M_AT.baro_temp_c])
    else:
        vec[V_AT.abs_pressure_hpa] = 0.0
        vec[V_AT.pressure_alt_m] = 0.0
        vec[V_AT.temperature_c] = 0.0
    vec[V_AT.fields_updated] = fu
    # --- motion capture: capture into the ring, deliver what its latency releases
    if c[C_AT.has + K_MOCAP] > 0.5:
        per = int(c[C_AT.period + K_MOCAP])
        lat = int(c[C_AT.latency + K_MOCAP])
        step = t_us // STEP_US
        if step % per == 0:
            slot = M_AT.mocap_ring + ((step // per) % RING) * 9
            u = _phi(z[Z_AT.mocap_u])
            valid = True
            if ms[M_AT.mocap_dropout] > 0.5:
                if u >= 1.0 / max(c[C_AT.mocap + MC.dropout_mean_samples], 1.0):
                    valid = False
                else:
                    ms[M_AT.mocap_dropout] = 0.0
            elif u < c[C_AT.mocap + MC.dropout_start_prob]:
                ms[M_AT.mocap_dropout] = 1.0
                valid = False
            ms[slot] = 1.0 if valid else 0.0
            ps = c[C_AT.mocap + MC.pos_std_m]
            for i in range(3):
                ms[slot + 1 + i] = vec[V_AT.truth_position + i] + ps * z[Z_AT.mocap + i]
            a_s = c[C_AT.mocap + MC.att_std_rad]
            r0, r1, r2 = a_s * z[Z_AT.mocap + 3], a_s * z[Z_AT.mocap + 4], a_s * z[Z_AT.mocap + 5]
            ang = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if ang < 1e-12:
                d = (1.0, 0.5 * r0, 0.5 * r1, 0.5 * r2)
            else:
                sh = math.sin(ang / 2.0) / ang
                d = (math.cos(ang / 2.0), r0 * sh, r1 * sh, r2 * sh)
            qt = (vec[V_AT.truth_q], vec[V_AT.truth_q + 1], vec[V_AT.truth_q + 2], vec[V_AT.truth_q + 3])
            qn = _qmul(qt, d)
            nn = math.sqrt(qn[0] * qn[0] + qn[1] * qn[1] + qn[2] * qn[2] + qn[3] * qn[3])
            for i in range(4):
                ms[slot + 4 + i] = qn[i] / nn
            ms[slot + 8] = t_us
        cap = step - lat
        if cap >= 0 and cap % per == 0:
            slot = M_AT.mocap_ring + ((cap // per) % RING) * 9
            if ms[slot] > 0.5 and ms[slot + 8] == cap * STEP_US:
                _deliver_pose(ms, slot, vec)
                flags |= 1
    # the pose fields of the frame: the last delivered pose (what ODOMETRY carries on the steps it is sent)
    if ms[M_AT.mocap_has_last] > 0.5:
        for i in range(3):
            vec[V_AT.pos_ned_m + i] = _f32(ms[M_AT.mocap_last + i])
            vec[V_AT.vel_ned_m_s + i] = _f32(ms[M_AT.mocap_vel + i])
            vec[V_AT.omega_frd_rad_s + i] = _f32(ms[M_AT.mocap_omega + i])
        for i in range(4):
            vec[V_AT.quat_ned_frd + i] = _f32(ms[M_AT.mocap_last + 3 + i])
        vec[V_AT.odom_time_usec] = ms[M_AT.mocap_last + 7]
    else:
        for i in range(3):
            vec[V_AT.pos_ned_m + i] = 0.0
            vec[V_AT.vel_ned_m_s + i] = 0.0
            vec[V_AT.omega_frd_rad_s + i] = 0.0
        vec[V_AT.quat_ned_frd] = 1.0
        for i in range(1, 4):
            vec[V_AT.quat_ned_frd + i] = 0.0
        vec[V_AT.odom_time_usec] = t_us
    vec[V_AT.odom_estimator_type] = MOCAP_ESTIMATOR_TYPE
    vec[V_AT.odom_quality] = 100.0
    # --- GPS
    if c[C_AT.has + K_GPS] > 0.5:
        per = int(c[C_AT.period + K_GPS])
        lat = int(c[C_AT.latency + K_GPS])
        step = t_us // STEP_US
        h, v = _gps_std(c)
        if step % per == 0:
            slot = M_AT.gps_ring + ((step // per) % RING) * 8
            tau = c[C_AT.gps + GP.corr_time_s]
            rate = c[C_AT.gps + GP.rate_hz]
            pos = (0.0, 0.0, 0.0)
            for i in range(3):
                sd = (h if i < 2 else v) / math.sqrt(2.0)
                if tau > 0.0:
                    a = math.exp(-1.0 / (rate * tau))
                    ms[M_AT.gps_err + i] = a * ms[M_AT.gps_err + i] + sd * math.sqrt(1.0 - a * a) * z[Z_AT.gps + i]
                else:
                    ms[M_AT.gps_err + i] = sd * z[Z_AT.gps + i]
            n_ = vec[V_AT.truth_position] + ms[M_AT.gps_err] + h / math.sqrt(2.0) * z[Z_AT.gps + 3]
            e_ = vec[V_AT.truth_position + 1] + ms[M_AT.gps_err + 1] + h / math.sqrt(2.0) * z[Z_AT.gps + 4]
            d_ = vec[V_AT.truth_position + 2] + ms[M_AT.gps_err + 2] + v / math.sqrt(2.0) * z[Z_AT.gps + 5]
            pos = ned_to_global_deg(sp[S_AT.home_lat_deg], sp[S_AT.home_lon_deg], sp[S_AT.home_alt_m],
                                    sp[S_AT.lon_den_m], n_, e_, d_)  # fmt: skip
            ms[slot] = 1.0
            ms[slot + 1] = pos[0]
            ms[slot + 2] = pos[1]
            ms[slot + 3] = pos[2]
            vs = c[C_AT.gps + GP.vel_std_m_s]
            for i in range(3):
                ms[slot + 4 + i] = vec[V_AT.truth_velocity + i] + vs * z[Z_AT.gps + 6 + i]
            ms[slot + 7] = t_us
        cap = step - lat
        if cap >= 0 and cap % per == 0:
            slot = M_AT.gps_ring + ((cap // per) % RING) * 8
            if ms[slot] > 0.5 and ms[slot + 7] == cap * STEP_US:
                _gps_fix(ms, slot, h, v, c[C_AT.gps + GP.rtk] > 0.5, hg)
                flags |= 2
    # --- joint encoders
    if c[C_AT.has + K_ENC] > 0.5:
        if _due(t_us, c, K_ENC):
            cpr = c[C_AT.encoder + EN.counts_per_rev]
            rate = c[C_AT.encoder + EN.rate_hz]
            for i in range(2):
                q = _quant(vec[V_AT.truth_joint_position + i], 2.0 * math.pi / cpr if cpr > 0.0 else 0.0)
                ms[M_AT.enc_qd + i] = (q - ms[M_AT.enc_last + i]) * rate if ms[M_AT.enc_has_last] > 0.5 else 0.0
                ms[M_AT.enc_last + i] = q
                ms[M_AT.enc_q + i] = q
            ms[M_AT.enc_has_last] = 1.0
        for i in range(2):
            vec[V_AT.q_rad + i] = _f32(ms[M_AT.enc_q + i])
            vec[V_AT.qd_rad_s + i] = _f32(ms[M_AT.enc_qd + i])
    # --- tip force/torque sensor
    if c[C_AT.has + K_FT] > 0.5:
        if _due(t_us, c, K_FT):
            dt = 1.0 / c[C_AT.ft + FT.rate_hz]
            bw = c[C_AT.ft + FT.bandwidth_hz]
            a = 1.0 - math.exp(-2.0 * math.pi * bw * dt) if bw > 0.0 else 1.0
            ns = c[C_AT.ft + FT.noise_std_n]
            for i in range(3):
                f_true = vec[V_AT.truth_tip_force + i]
                ms[M_AT.ft_filt + i] += a * (f_true - ms[M_AT.ft_filt + i])
                ms[M_AT.ft_rw + i] += c[C_AT.ft + FT.bias_rw_n_sqrt_s] * math.sqrt(dt) * z[Z_AT.ft + 3 + i]
                y = ms[M_AT.ft_filt + i] + ms[M_AT.ft_bias_on + i] + ms[M_AT.ft_rw + i] + ns * z[Z_AT.ft + i]
                ms[M_AT.ft_out + i] = _sat(_quant(y, c[C_AT.ft + FT.resolution_n + i]), c[C_AT.ft + FT.range_n + i])
            err_z = ms[M_AT.ft_out + 2] - vec[V_AT.truth_tip_force + 2]
            fn = vec[V_AT.normal_force_n] - err_z
            ms[M_AT.ft_fn] = fn
            ms[M_AT.ft_contact] = 1.0 if fn > 5.0 * ns else 0.0
        for i in range(3):
            vec[V_AT.force_ee_ned_n + i] = _f32(ms[M_AT.ft_out + i])
        vec[V_AT.normal_force_n] = _f32(ms[M_AT.ft_fn])
        vec[V_AT.in_contact] = ms[M_AT.ft_contact]
    else:
        for i in range(3):
            vec[V_AT.force_ee_ned_n + i] = 0.0
        vec[V_AT.normal_force_n] = 0.0
        vec[V_AT.in_contact] = 0.0
    return flags


@jit
def _deliver_pose(ms, slot, vec):
    """The pose in ring slot `slot` becomes the delivered one; velocity and rates by finite difference of the
    last two delivered poses (zero at the first)."""
    t = ms[slot + 8]
    if ms[M_AT.mocap_has_last] > 0.5 and t > ms[M_AT.mocap_last + 7]:
        dt = (t - ms[M_AT.mocap_last + 7]) * 1e-6
        for i in range(3):
            ms[M_AT.mocap_vel + i] = (ms[slot + 1 + i] - ms[M_AT.mocap_last + i]) / dt
        q0 = (ms[M_AT.mocap_last + 3], -ms[M_AT.mocap_last + 4], -ms[M_AT.mocap_last + 5], -ms[M_AT.mocap_last + 6])
        q1 = (ms[slot + 4], ms[slot + 5], ms[slot + 6], ms[slot + 7])
        dq = _qmul(q0, q1)  # q_prev^-1 q: the body-frame rotation over dt
        sgn = 1.0 if dq[0] >= 0.0 else -1.0
        for i in range(3):
            ms[M_AT.mocap_omega + i] = 2.0 * sgn * dq[1 + i] / dt
    else:
        for i in range(3):
            ms[M_AT.mocap_vel + i] = 0.0
            ms[M_AT.mocap_omega + i] = 0.0
    for i in range(7):
        ms[M_AT.mocap_last + i] = ms[slot + 1 + i]
    ms[M_AT.mocap_last + 7] = t
    ms[M_AT.mocap_has_last] = 1.0


HG_AT = fastcodec.HIL_GPS.at


@jit
def _i16(x):
    r = round(min(max(x, -40000.0), 40000.0))
    return float(max(-32768, min(32767, r)))


@jit
def _gps_fix(ms, slot, h_std, v_std, rtk, hg):
    """HIL_GPS's fields (XML order) of the fix in ring slot `slot`: time_usec the capture time, eph / epv the
    profile's stds (cm), 3D fix (RTK fixed with rtk)."""
    vn, ve, vd = ms[slot + 4], ms[slot + 5], ms[slot + 6]
    gs = np.trunc(math.sqrt(vn * vn + ve * ve) * 100.0)
    hg[HG_AT.time_usec] = ms[slot + 7]
    hg[HG_AT.fix_type] = GPS_FIX_RTK if rtk else GPS_FIX_3D
    hg[HG_AT.lat] = np.trunc(ms[slot + 1] * 1e7)
    hg[HG_AT.lon] = np.trunc(ms[slot + 2] * 1e7)
    hg[HG_AT.alt] = np.trunc(ms[slot + 3] * 1000.0)
    hg[HG_AT.eph] = min(65534.0, max(1.0, np.round(h_std * 100.0)))
    hg[HG_AT.epv] = min(65534.0, max(1.0, np.round(v_std * 100.0)))
    hg[HG_AT.vel] = min(65535.0, gs)
    hg[HG_AT.vn] = _i16(vn * 100.0)
    hg[HG_AT.ve] = _i16(ve * 100.0)
    hg[HG_AT.vd] = _i16(vd * 100.0)
    if gs > 10.0:
        hg[HG_AT.cog] = np.trunc(min((math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0, 65535.0))
    else:
        hg[HG_AT.cog] = 65535.0
    hg[HG_AT.satellites_visible] = 10.0
    hg[HG_AT.id] = 0.0
    hg[HG_AT.yaw] = 0.0


refresh_stale_caches(globals(), "sensor_step", extra=(flip_vec3, flip_quat, ned_to_global_deg))
