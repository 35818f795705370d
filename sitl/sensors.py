"""Sensor samples and disturbance truth made from the plant state and the kernel's auxiliary outputs.

All in the spec's frames (W = NWU, B = FLU); the bridge converts to NED/FRD through protocol/frames.py.
Noise is white Gaussian with the standard deviations of `SensorParams`, drawn from the injected numpy
Generator in a fixed order (one vector per sample), and only when some deviation is non-zero, so that a
noiseless run draws nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol import frames
from sitl import dynamics as dyn
from sitl.params import SimConfig
from sitl.state import SL_OMEGA, SL_POS, SL_Q, SL_QD, SL_QUAT, SL_VEL

Vec3 = tuple[float, float, float]

EARTH_RADIUS_M = 6_378_137.0
_P0_HPA = 1013.25  # ISA sea-level pressure


@dataclass(frozen=True)
class SensorSample:
    """What the vehicle's sensors report at `t_us` (spec frames, SI units unless named)."""

    t_us: int
    accel_b_m_s2: Vec3  # specific force (a - g) in B; at rest level it is (0, 0, +g)
    gyro_b_rad_s: Vec3
    mag_b_gauss: Vec3
    # full-state odometry
    pos_w_m: Vec3
    vel_w_m_s: Vec3
    quat_w_b: tuple[float, float, float, float]
    omega_b_rad_s: Vec3
    # arm
    q_rad: tuple[float, float]
    qd_rad_s: tuple[float, float]
    joint_torque_nm: tuple[float, float]
    # end-effector force sensor: environment force on the tip (W), its normal component, contact flag
    force_ee_w_n: Vec3
    normal_force_n: float
    in_contact: bool
    # barometer
    abs_pressure_hpa: float
    pressure_alt_m: float  # AMSL, m
    temperature_c: float
    # GPS (from the configured home; home is the origin of W)
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    gps_vel_w_m_s: Vec3


@dataclass(frozen=True)
class DisturbanceTruth:
    """What the simulator knows about the disturbances, for comparison with the flight stack's observers.

    lumped_force_w_n: (d_x, d_y, d_z) of the controller's design model (spec 2, nominal mass and drag):
        d = m_nom a - (u1 R e3 - K_t_nom v) + m_nom g e3, in W, N.
    lumped_torque_nm: (d_phi, d_theta, d_psi), design-model Euler rows with nominal inertias:
        d_phi = I_x phi_dd - (u2 + theta_d psi_d (I_y - I_z) - k_phi phi_d), etc., N m (Euler axes, which the
        bridge flips like FLU -> FRD).
    ext_force_w_n / ext_torque_b_nm: the configured constant external force (W) and torque (B).
    arm_force_w_n: force of the arm on the body, W, N.
    """

    t_us: int
    lumped_force_w_n: Vec3
    lumped_torque_nm: Vec3
    ext_force_w_n: Vec3
    ext_torque_b_nm: Vec3
    arm_force_w_n: Vec3


def _rot(q) -> tuple[Vec3, Vec3, Vec3]:
    return frames.quat_to_rot(q)


def _mv(R, v) -> Vec3:
    return tuple(R[i][0] * v[0] + R[i][1] * v[1] + R[i][2] * v[2] for i in range(3))  # type: ignore[return-value]


def _mtv(R, v) -> Vec3:
    return tuple(R[0][i] * v[0] + R[1][i] * v[1] + R[2][i] * v[2] for i in range(3))  # type: ignore[return-value]


def _quat_mul(a, b):
    return (
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


class SensorModel:
    """Builds SensorSample from (t_us, x, aux); holds the noise deviations and the generator."""

    # number of noise draws per sample, in this order
    _N_NOISE = 3 + 3 + 3 + 3 + 3 + 3 + 3 + 2 + 2 + 2 + 3 + 1 + 3 + 3

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        s = cfg.sensors
        self._rng = rng
        self._world = cfg.world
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
        assert len(std) == self._N_NOISE
        self._std = np.array(std)
        self._noisy = bool(np.any(self._std > 0.0))
        self._zeros = [0.0] * self._N_NOISE
        m = cfg.world.mag_field_ned_gauss
        self._mag_w = frames.ned_to_nwu(m)

    def sample(self, t_us: int, x: np.ndarray, aux: np.ndarray) -> SensorSample:
        """Sensor readings for state x and auxiliary outputs aux (see sitl.dynamics A_*)."""
        if self._noisy:
            n = (self._rng.standard_normal(self._N_NOISE) * self._std).tolist()
        else:
            n = self._zeros
        xl, al = x.tolist(), aux.tolist()
        q = tuple(xl[SL_QUAT])
        R = _rot(q)
        pos = tuple(xl[SL_POS])
        vel = tuple(xl[SL_VEL])
        om = tuple(xl[SL_OMEGA])
        g = self._world.gravity_m_s2
        acc_b = al[dyn.A_ACC : dyn.A_ACC + 3]
        g_b = _mtv(R, (0.0, 0.0, -g))
        spec = tuple(acc_b[i] - g_b[i] + n[i] for i in range(3))
        gyro = tuple(om[i] + n[3 + i] for i in range(3))
        mag_b = _mtv(R, self._mag_w)
        mag = tuple(mag_b[i] + n[6 + i] for i in range(3))
        pos_o = tuple(pos[i] + n[9 + i] for i in range(3))
        vel_o = tuple(vel[i] + n[12 + i] for i in range(3))
        if self._noisy and any(n[15:18]):
            dq = (1.0, 0.5 * n[15], 0.5 * n[16], 0.5 * n[17])
            qn = _quat_mul(q, dq)
            nn = math.sqrt(sum(e * e for e in qn))
            quat_o = tuple(e / nn for e in qn)
        else:
            quat_o = q
        om_o = tuple(om[i] + n[18 + i] for i in range(3))
        qj = tuple(xl[SL_Q][i] + n[21 + i] for i in range(2))
        qdj = tuple(xl[SL_QD][i] + n[23 + i] for i in range(2))
        tau = tuple(al[dyn.A_TAU_J + i] + n[25 + i] for i in range(2))
        f_ee = tuple(al[dyn.A_F_ENV + i] + n[27 + i] for i in range(3))
        f_n = al[dyn.A_F_N]
        if self._noisy and f_n > 0.0:
            f_n = max(0.0, f_n + n[29])  # the normal component shares the z-axis noise of a floor contact
        wld = self._world
        alt = wld.home_alt_m + pos[2]
        baro_alt = alt + n[30]
        press = _P0_HPA * (1.0 - 2.25577e-5 * baro_alt) ** 5.25588
        temp = wld.temperature_c - 0.0065 * pos[2]
        north = pos[0] + n[31]
        east = -(pos[1] + n[32])
        up = pos[2] + n[33]
        lat0 = math.radians(wld.home_lat_deg)
        lat = wld.home_lat_deg + math.degrees(north / EARTH_RADIUS_M)
        lon = wld.home_lon_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(lat0)))
        gvel = tuple(vel[i] + n[34 + i] for i in range(3))
        return SensorSample(
            t_us=int(t_us),
            accel_b_m_s2=spec,
            gyro_b_rad_s=gyro,
            mag_b_gauss=mag,
            pos_w_m=pos_o,
            vel_w_m_s=vel_o,
            quat_w_b=quat_o,
            omega_b_rad_s=om_o,
            q_rad=qj,
            qd_rad_s=qdj,
            joint_torque_nm=tau,
            force_ee_w_n=f_ee,
            normal_force_n=f_n,
            in_contact=al[dyn.A_IN_CONTACT] > 0.5,
            abs_pressure_hpa=press,
            pressure_alt_m=baro_alt,
            temperature_c=temp,
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=wld.home_alt_m + up,
            gps_vel_w_m_s=gvel,
        )


def euler_rates_and_accels(quat_w_b, omega_b, omegad_b) -> tuple[Vec3, Vec3, Vec3]:
    """ZYX Euler angles (rad), rates W omega (rad/s) and accelerations W_dot omega + W omega_dot (rad/s^2).

    W = [[1, s_phi t_th, c_phi t_th], [0, c_phi, -s_phi], [0, s_phi/c_th, c_phi/c_th]] (spec 1).
    """
    phi, th, psi = frames.quat_to_euler(quat_w_b)
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    tt = st / ct
    Wm = ((1.0, sp * tt, cp * tt), (0.0, cp, -sp), (0.0, sp / ct, cp / ct))
    rates = _mv(Wm, omega_b)
    phid, thd = rates[0], rates[1]
    c2 = ct * ct
    dWdphi = ((0.0, cp * tt, -sp * tt), (0.0, -sp, -cp), (0.0, cp / ct, -sp / ct))
    dWdth = ((0.0, sp / c2, cp / c2), (0.0, 0.0, 0.0), (0.0, sp * st / c2, cp * st / c2))
    a1 = _mv(dWdphi, omega_b)
    a2 = _mv(dWdth, omega_b)
    a3 = _mv(Wm, omegad_b)
    accels = tuple(phid * a1[i] + thd * a2[i] + a3[i] for i in range(3))
    return (phi, th, psi), rates, accels  # type: ignore[return-value]


def disturbance_truth(cfg: SimConfig, t_us: int, x: np.ndarray, aux: np.ndarray) -> DisturbanceTruth:
    """The lumped disturbance of the controller's design model (spec 2) and the external/arm forces."""
    tr, g = cfg.truth, cfg.world.gravity_m_s2
    xl, al = x.tolist(), aux.tolist()
    q = tuple(xl[SL_QUAT])
    R = _rot(q)
    vel = xl[SL_VEL]
    om = xl[SL_OMEGA]
    acc_w = _mv(R, al[dyn.A_ACC : dyn.A_ACC + 3])
    u1, u2, u3, u4 = al[dyn.A_U : dyn.A_U + 4]
    m = tr.mass_nominal_kg
    k = tr.drag_trans_nominal_n_s_m
    thrust_w = (u1 * R[0][2], u1 * R[1][2], u1 * R[2][2])
    d_f = (
        m * acc_w[0] - (thrust_w[0] - k[0] * vel[0]),
        m * acc_w[1] - (thrust_w[1] - k[1] * vel[1]),
        m * acc_w[2] - (thrust_w[2] - k[2] * vel[2] - m * g),
    )
    _, rates, accels = euler_rates_and_accels(q, om, al[dyn.A_OMEGAD : dyn.A_OMEGAD + 3])
    Ix, Iy, Iz = tr.inertia_nominal_kg_m2
    kr = tr.drag_rot_nominal_nm_s_rad
    pd, td, sd = rates
    d_t = (
        Ix * accels[0] - (u2 + td * sd * (Iy - Iz) - kr[0] * pd),
        Iy * accels[1] - (u3 + pd * sd * (Iz - Ix) - kr[1] * td),
        Iz * accels[2] - (u4 + pd * td * (Ix - Iy) - kr[2] * sd),
    )
    f_arm_w = _mv(R, al[dyn.A_F_ARM : dyn.A_F_ARM + 3])
    d = cfg.disturbance
    return DisturbanceTruth(
        t_us=int(t_us),
        lumped_force_w_n=d_f,
        lumped_torque_nm=d_t,
        ext_force_w_n=tuple(d.force_w_n),
        ext_torque_b_nm=tuple(d.torque_b_nm),
        arm_force_w_n=f_arm_w,
    )
