"""Compiled sensor model and disturbance truth (numba `njit`, cache on): the one implementation of the maths
that `sitl.sensors` wraps.

Inputs, all flat float64 arrays: the state x (layout `sitl.state`), the kernel's auxiliary outputs aux
(layout `sitl.dynamics` A_*), the standard-normal draws z (N_NOISE values, scaled here by the deviations in
sp, the same product numpy's `z * std` gives; zeros when the run is noiseless) and the sensor parameters sp
(layout S_* below, packed by `pack_sensor_params`). `plant_frame_values` also evaluates aux first
(`sitl.dynamics._eval`), so that the simulator's per-step path is one compiled call.
Outputs are tuples of floats in the field order of `SensorSample` / `DisturbanceTruth` (spec frames, W = NWU,
B = FLU) or of `protocol.simlink.SimSensorFrame` (NED / FRD through the compiled `protocol.frames`, every
float rounded to float32 like `sitl.wire.round_f32`), so the Python side only calls the dataclass.

Every expression keeps the association order of the former plain-Python model (also the reference in
tests/sitl/test_sitl_sensor_fast.py), so the values are the same to the last bit (numba compiles without
fast-math, and LLVM keeps IEEE results exactly, signed zeros included; the one thing it does not keep is the
sign bit of a NaN, e.g. it folds (-a) / c into a / (-c), so a reading that is already NaN may come out as a
NaN of the other sign). Pure: no RNG (the draws
come in as n), no I/O; runs as plain Python under NUMBA_DISABLE_JIT=1 (every array read goes through
float(), so the outputs are Python floats in both modes).
"""

from __future__ import annotations

import math
from array import array

import numpy as np

from protocol import frames, geodetic
from sitl import dynamics as dyn
from sitl.dynamics import _eval
from sitl.state import I_OMEGA, I_POS, I_Q, I_QD, I_QUAT, I_VEL
from sitl.vec import jit, matTvec, matvec, quat_to_rot, refresh_stale_caches

P0_HPA = 1013.25  # ISA sea-level pressure

# noise draws per sample, in this order (one standard-normal vector per sample)
NOISE_FIELDS = (
    ("accel", 3), ("gyro", 3), ("mag", 3), ("odom_pos", 3), ("odom_vel", 3), ("odom_att", 3), ("odom_omega", 3),
    ("encoder", 2), ("encoder_rate", 2), ("joint_torque", 2), ("force", 3), ("baro", 1), ("gps_pos", 3),
    ("gps_vel", 3),
)  # fmt: skip
N_NOISE = sum(k for _, k in NOISE_FIELDS)
assert N_NOISE == 37  # the index constants in _sensors below

# ---- packed sensor parameters --------------------------------------------------------------------------------
S_G = 0  # gravity, m/s^2
S_MAG_W = 1  # earth field in W (NWU), gauss (3)
S_HOME_ALT = 4  # home altitude AMSL, m
S_TEMP = 5  # ambient temperature at home, degC
S_HOME_LAT = 6  # deg
S_HOME_LON = 7  # deg
S_LON_DEN = 8  # metres per radian of longitude at home (protocol.geodetic.lon_radius_m), m
S_M_NOM = 9  # design-model mass, kg
S_K_NOM = 10  # design-model translational drag (3), N s/m
S_I_NOM = 13  # design-model inertia diagonal (3), kg m^2
S_KR_NOM = 16  # design-model rotational drag (3), N m s/rad
S_F_EXT_NED = 19  # configured external force on the wire: NED, float32-rounded (3), N
S_TAU_EXT_FRD = 22  # configured external torque on the wire: FRD, float32-rounded (3), N m
S_STD = 25  # noise standard deviations (N_NOISE), order NOISE_FIELDS
N_SENSOR_PARAM = S_STD + N_NOISE

# aux layout constants (plain ints: compile-time constants for numba)
_A_ACC = dyn.A_ACC
_A_OMEGAD = dyn.A_OMEGAD
_A_TAU_J = dyn.A_TAU_J
_A_F_ENV = dyn.A_F_ENV
_A_F_N = dyn.A_F_N
_A_IN_CONTACT = dyn.A_IN_CONTACT
_A_F_ARM = dyn.A_F_ARM
_A_U = dyn.A_U

# The frame conversions and Euler angles, compiled from the one implementation in protocol/frames.py.
flip_vec3 = jit(frames.flip_vec3)
flip_quat = jit(frames.flip_quat)
quat_to_euler = jit(frames.quat_to_euler)
ned_to_global_deg = jit(geodetic.ned_to_global_deg)  # the system's one projection (protocol/geodetic.py)


def noise_std(cfg) -> np.ndarray:
    """The N_NOISE standard deviations of the sensor noise, in the order of the draws (NOISE_FIELDS)."""
    s = cfg.sensors
    std = (
        [s.accel_noise_m_s2] * 3
        + [s.gyro_noise_rad_s] * 3
        + [s.mag_noise_gauss] * 3
        + [s.odom_pos_noise_m] * 3
        + [s.odom_vel_noise_m_s] * 3
        + [s.odom_att_noise_rad] * 3
        + [s.odom_omega_noise_rad_s] * 3
        + [s.encoder_noise_rad] * 2
        + [s.encoder_rate_noise_rad_s] * 2
        + [s.joint_torque_noise_nm] * 2
        + [s.force_noise_n] * 3
        + [s.baro_noise_m]
        + [s.gps_pos_noise_m] * 3
        + [s.gps_vel_noise_m_s] * 3
    )
    assert len(std) == N_NOISE
    return np.array(std, dtype=np.float64)


def pack_sensor_params(cfg) -> np.ndarray:
    """The S_* vector of a SimConfig (world, design-model truth values, configured external wrench, noise
    deviations)."""
    w, tr, d = cfg.world, cfg.truth, cfg.disturbance
    sp = np.empty(N_SENSOR_PARAM)
    sp[S_G] = w.gravity_m_s2
    sp[S_MAG_W : S_MAG_W + 3] = frames.ned_to_nwu(w.mag_field_ned_gauss)
    sp[S_HOME_ALT] = w.home_alt_m
    sp[S_TEMP] = w.temperature_c
    sp[S_HOME_LAT] = w.home_lat_deg
    sp[S_HOME_LON] = w.home_lon_deg
    sp[S_LON_DEN] = geodetic.lon_radius_m(w.home_lat_deg)
    sp[S_M_NOM] = tr.mass_nominal_kg
    sp[S_K_NOM : S_K_NOM + 3] = tr.drag_trans_nominal_n_s_m
    sp[S_I_NOM : S_I_NOM + 3] = tr.inertia_nominal_kg_m2
    sp[S_KR_NOM : S_KR_NOM + 3] = tr.drag_rot_nominal_nm_s_rad
    # constant over a run: converted once, here, exactly as sitl.wire.sample_to_frame converts them
    sp[S_F_EXT_NED : S_F_EXT_NED + 3] = array("f", frames.flip_vec3(tuple(d.force_w_n))).tolist()
    sp[S_TAU_EXT_FRD : S_TAU_EXT_FRD + 3] = array("f", frames.flip_vec3(tuple(d.torque_b_nm))).tolist()
    sp[S_STD : S_STD + N_NOISE] = noise_std(cfg)
    return sp


@jit
def _v3(a, i):
    return (float(a[i]), float(a[i + 1]), float(a[i + 2]))


@jit
def _n(z, sp, i):
    """Noise i: draw times its deviation (numpy's z * std, element i)."""
    return float(z[i]) * float(sp[S_STD + i])


@jit
def _n3(z, sp, i):
    return (_n(z, sp, i), _n(z, sp, i + 1), _n(z, sp, i + 2))


@jit
def _f32(v):
    return float(np.float32(v))


@jit
def _f32v3(v):
    return (_f32(v[0]), _f32(v[1]), _f32(v[2]))


@jit
def quat_mul(a, b):
    """Hamilton product a b of quaternions (w, x, y, z)."""
    return (
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


@jit
def euler_rates_and_accels(quat_w_b, omega_b, omegad_b):
    """ZYX Euler angles (rad), rates W omega (rad/s) and accelerations W_dot omega + W omega_dot (rad/s^2).

    W = [[1, s_phi t_th, c_phi t_th], [0, c_phi, -s_phi], [0, s_phi/c_th, c_phi/c_th]] (spec 1).
    """
    phi, th, psi = quat_to_euler(quat_w_b)
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    tt = st / ct
    Wm = ((1.0, sp * tt, cp * tt), (0.0, cp, -sp), (0.0, sp / ct, cp / ct))
    rates = matvec(Wm, omega_b)
    phid, thd = rates[0], rates[1]
    c2 = ct * ct
    dWdphi = ((0.0, cp * tt, -sp * tt), (0.0, -sp, -cp), (0.0, cp / ct, -sp / ct))
    dWdth = ((0.0, sp / c2, cp / c2), (0.0, 0.0, 0.0), (0.0, sp * st / c2, cp * st / c2))
    a1 = matvec(dWdphi, omega_b)
    a2 = matvec(dWdth, omega_b)
    a3 = matvec(Wm, omegad_b)
    accels = (
        phid * a1[0] + thd * a2[0] + a3[0],
        phid * a1[1] + thd * a2[1] + a3[1],
        phid * a1[2] + thd * a2[2] + a3[2],
    )
    return (phi, th, psi), rates, accels


@jit
def _gps(x, z, sp):
    """(lat deg, lon deg, alt AMSL m) of the GPS fix (home = origin of W)."""
    north = float(x[I_POS]) + _n(z, sp, 31)
    east = -(float(x[I_POS + 1]) + _n(z, sp, 32))
    up = float(x[I_POS + 2]) + _n(z, sp, 33)
    return ned_to_global_deg(float(sp[S_HOME_LAT]), float(sp[S_HOME_LON]), float(sp[S_HOME_ALT]),
                             float(sp[S_LON_DEN]), north, east, -up)


@jit
def _sensors(x, aux, z, sp, noisy):
    """The SensorSample fields after t_us, in declaration order. z: N_NOISE standard-normal draws."""
    q = (float(x[I_QUAT]), float(x[I_QUAT + 1]), float(x[I_QUAT + 2]), float(x[I_QUAT + 3]))
    R = quat_to_rot(q)
    pos = _v3(x, I_POS)
    vel = _v3(x, I_VEL)
    om = _v3(x, I_OMEGA)
    g = float(sp[S_G])
    acc_b = _v3(aux, _A_ACC)
    g_b = matTvec(R, (0.0, 0.0, -g))
    na = _n3(z, sp, 0)
    spec = (acc_b[0] - g_b[0] + na[0], acc_b[1] - g_b[1] + na[1], acc_b[2] - g_b[2] + na[2])
    gyro = _add3(om, z, sp, 3)
    mag = _add3(matTvec(R, _v3(sp, S_MAG_W)), z, sp, 6)
    pos_o = _add3(pos, z, sp, 9)
    vel_o = _add3(vel, z, sp, 12)
    quat_o = q
    dq = _n3(z, sp, 15)
    if noisy and (dq[0] != 0.0 or dq[1] != 0.0 or dq[2] != 0.0):
        qn = quat_mul(q, (1.0, 0.5 * dq[0], 0.5 * dq[1], 0.5 * dq[2]))
        nn = math.sqrt(0.0 + qn[0] * qn[0] + qn[1] * qn[1] + qn[2] * qn[2] + qn[3] * qn[3])
        quat_o = (qn[0] / nn, qn[1] / nn, qn[2] / nn, qn[3] / nn)
    om_o = _add3(om, z, sp, 18)
    qj = (float(x[I_Q]) + _n(z, sp, 21), float(x[I_Q + 1]) + _n(z, sp, 22))
    qdj = (float(x[I_QD]) + _n(z, sp, 23), float(x[I_QD + 1]) + _n(z, sp, 24))
    tau = (float(aux[_A_TAU_J]) + _n(z, sp, 25), float(aux[_A_TAU_J + 1]) + _n(z, sp, 26))
    f_ee = _add3(_v3(aux, _A_F_ENV), z, sp, 27)
    f_n = float(aux[_A_F_N])
    if noisy and f_n > 0.0:
        f_n = f_n + _n(z, sp, 29)  # the normal component shares the z-axis noise of a floor contact
        if not f_n > 0.0:  # max(0.0, f_n + n): 0.0 unless strictly positive
            f_n = 0.0
    in_contact = float(aux[_A_IN_CONTACT]) > 0.5
    baro_alt = float(sp[S_HOME_ALT]) + pos[2] + _n(z, sp, 30)
    press = P0_HPA * (1.0 - 2.25577e-5 * baro_alt) ** 5.25588
    temp = float(sp[S_TEMP]) - 0.0065 * pos[2]
    lat, lon, alt_amsl = _gps(x, z, sp)
    gvel = _add3(vel, z, sp, 34)
    return (
        spec, gyro, mag, pos_o, vel_o, quat_o, om_o, qj, qdj, tau, f_ee, f_n, in_contact,
        press, baro_alt, temp, lat, lon, alt_amsl, gvel,
    )  # fmt: skip


@jit
def _truth(x, aux, sp):
    """(lumped force W, lumped torque (Euler rows), arm force W) of the design model (spec 2)."""
    q = (float(x[I_QUAT]), float(x[I_QUAT + 1]), float(x[I_QUAT + 2]), float(x[I_QUAT + 3]))
    R = quat_to_rot(q)
    vel = _v3(x, I_VEL)
    om = _v3(x, I_OMEGA)
    acc_w = matvec(R, _v3(aux, _A_ACC))
    u1, u2, u3, u4 = float(aux[_A_U]), float(aux[_A_U + 1]), float(aux[_A_U + 2]), float(aux[_A_U + 3])
    g = float(sp[S_G])
    m = float(sp[S_M_NOM])
    k = _v3(sp, S_K_NOM)
    thrust_w = (u1 * R[0][2], u1 * R[1][2], u1 * R[2][2])
    d_f = (
        m * acc_w[0] - (thrust_w[0] - k[0] * vel[0]),
        m * acc_w[1] - (thrust_w[1] - k[1] * vel[1]),
        m * acc_w[2] - (thrust_w[2] - k[2] * vel[2] - m * g),
    )
    _, rates, accels = euler_rates_and_accels(q, om, _v3(aux, _A_OMEGAD))
    Ix, Iy, Iz = _v3(sp, S_I_NOM)
    kr = _v3(sp, S_KR_NOM)
    pd, td, sd = rates
    d_t = (
        Ix * accels[0] - (u2 + td * sd * (Iy - Iz) - kr[0] * pd),
        Iy * accels[1] - (u3 + pd * sd * (Iz - Ix) - kr[1] * td),
        Iz * accels[2] - (u4 + pd * td * (Ix - Iy) - kr[2] * sd),
    )
    f_arm_w = matvec(R, _v3(aux, _A_F_ARM))
    return d_f, d_t, f_arm_w


@jit
def _add3(a, z, sp, i):
    return (a[0] + _n(z, sp, i), a[1] + _n(z, sp, i + 1), a[2] + _n(z, sp, i + 2))


# ---- entry points (called from sitl.sensors and sitl.plant) -------------------------------------------------
@jit
def sample_values(x, aux, z, sp, noisy):
    """SensorSample fields after t_us (spec frames)."""
    return _sensors(x, aux, z, sp, noisy)


@jit
def truth_values(x, aux, sp):
    """DisturbanceTruth's (lumped_force_w_n, lumped_torque_nm, arm_force_w_n)."""
    return _truth(x, aux, sp)


@jit
def gps_values(x, z, sp):
    """(lat deg, lon deg, alt AMSL m) of the GPS fix with these draws (only the gps_pos ones are read)."""
    return _gps(x, z, sp)


@jit
def frame_values(t_us, x, aux, z, sp, noisy, with_truth):
    """The SimSensorFrame fields in declaration order: wire frames (NED / FRD), floats rounded to float32
    (the truth fields zero when not with_truth)."""
    (spec, gyro, mag, pos, vel, quat, om, qj, qdj, tau, f_ee, f_n, in_contact, press, baro_alt, temp,
     _lat, _lon, _alt, _gvel) = _sensors(x, aux, z, sp, noisy)  # fmt: skip
    if with_truth:
        d_f, d_t, f_arm = _truth(x, aux, sp)
        lump_f = _f32v3(flip_vec3(d_f))
        lump_t = _f32v3(flip_vec3(d_t))
        ext_f = _v3(sp, S_F_EXT_NED)
        ext_t = _v3(sp, S_TAU_EXT_FRD)
        arm_f = _f32v3(flip_vec3(f_arm))
    else:
        lump_f = lump_t = ext_f = ext_t = arm_f = (0.0, 0.0, 0.0)
    qf = flip_quat(quat)
    return (
        t_us,
        _f32v3(flip_vec3(spec)),
        _f32v3(flip_vec3(gyro)),
        _f32v3(flip_vec3(mag)),
        _f32(press),
        _f32(baro_alt),
        _f32(temp),
        _f32v3(flip_vec3(pos)),
        (_f32(qf[0]), _f32(qf[1]), _f32(qf[2]), _f32(qf[3])),
        _f32v3(flip_vec3(vel)),
        _f32v3(flip_vec3(om)),
        (_f32(qj[0]), _f32(qj[1])),
        (_f32(qdj[0]), _f32(qdj[1])),
        (_f32(tau[0]), _f32(tau[1])),
        _f32v3(flip_vec3(f_ee)),
        _f32(f_n),
        1 if in_contact else 0,
        lump_f,
        lump_t,
        ext_f,
        ext_t,
        arm_f,
    )


@jit
def plant_frame_values(t_us, x, u, p, xdot, aux, eval_aux, z, sp, noisy, with_truth):
    """`frame_values` of the plant's current step in one call: when eval_aux, first fill aux (and the scratch
    xdot) with `sitl.dynamics._eval` at t = t_us * 1e-6 s, exactly as Plant.outputs() does."""
    if eval_aux:
        _eval(t_us * 1e-6, x, u, p, xdot, aux)
    return frame_values(t_us, x, aux, z, sp, noisy, with_truth)


N_FRAME_VECTOR = 52  # plant_frame_vector's length (protocol.fastcodec.SENSOR_VECTOR_LEN, checked by a test)


@jit
def _put(out, i, v):
    for k in range(len(v)):
        out[i + k] = v[k]
    return i + len(v)


@jit
def plant_frame_vector(t_us, x, u, p, xdot, aux, eval_aux, z, sp, noisy, with_truth, out):
    """`plant_frame_values` flattened into out (float64, protocol.fastcodec.SENSOR_VECTOR_LEN values: the
    SimSensorFrame fields in declaration order, tuples flattened): the simulator's per-step path."""
    (t, acc, gyro, mag, press, alt, temp, pos, quat, vel, om, qj, qdj, tau, f_ee, f_n, contact, lump_f, lump_t,
     ext_f, ext_t, arm_f) = plant_frame_values(
        t_us, x, u, p, xdot, aux, eval_aux, z, sp, noisy, with_truth)  # fmt: skip
    out[0] = t
    i = _put(out, 1, acc)
    i = _put(out, i, gyro)
    i = _put(out, i, mag)
    out[i] = press
    out[i + 1] = alt
    out[i + 2] = temp
    i = _put(out, i + 3, pos)
    i = _put(out, i, quat)
    i = _put(out, i, vel)
    i = _put(out, i, om)
    i = _put(out, i, qj)
    i = _put(out, i, qdj)
    i = _put(out, i, tau)
    i = _put(out, i, f_ee)
    out[i] = f_n
    out[i + 1] = contact
    i = _put(out, i + 2, lump_f)
    i = _put(out, i, lump_t)
    i = _put(out, i, ext_f)
    i = _put(out, i, ext_t)
    i = _put(out, i, arm_f)
    return i


refresh_stale_caches(globals(), "sensor_kernel", extra=(flip_vec3, flip_quat, quat_to_euler))
