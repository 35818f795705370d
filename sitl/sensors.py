"""Sensor samples and disturbance truth made from the plant state and the kernel's auxiliary outputs.

All in the spec's frames (W = NWU, B = FLU); the bridge converts to NED/FRD through protocol/frames.py.
Noise is white Gaussian with the standard deviations of `SensorParams`, drawn from the injected numpy
Generator in a fixed order (one vector per sample), and only when some deviation is non-zero, so that a
noiseless run draws nothing.

The maths is the compiled kernel `sitl._sensor_kernel` (one implementation, numba): the classes here draw the
noise, pack the parameters once, and build the dataclasses from the kernel's tuples. `SensorModel.frame_values`
goes straight to the SimSensorFrame fields (wire frames, float32) without building the dataclasses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl import _sensor_kernel as kern
from sitl.params import SimConfig

Vec3 = tuple[float, float, float]

# ZYX Euler angles, rates W omega and accelerations W_dot omega + W omega_dot (compiled; see the kernel)
euler_rates_and_accels = kern.euler_rates_and_accels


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


class SensorModel:
    """Builds SensorSample from (t_us, x, aux); holds the noise deviations and the generator."""

    # number of noise draws per sample (order: the record sitl._sensor_kernel.NOISE)
    _N_NOISE = kern.N_NOISE

    def __init__(self, cfg: SimConfig, rng: np.random.Generator) -> None:
        self._rng = rng
        self._std = kern.noise_std(cfg)
        self.noisy = bool(np.any(self._std > 0.0))
        self._z = np.zeros(self._N_NOISE)  # this sample's standard-normal draws (stay zero when noiseless)
        self._zeros = np.zeros((0, self._N_NOISE))  # draw_block's rows when noiseless
        self._block = self._zeros
        self._state_before_block: dict | None = None  # the generator's state before the last draw_block
        self.params = kern.pack_sensor_params(cfg)  # the kernel's S_* vector (deviations included)
        d = cfg.disturbance
        self._ext = (tuple(d.force_w_n), tuple(d.torque_b_nm))

    @property
    def generator(self) -> np.random.Generator:
        """The seeded generator of every draw (sitl.sensor_step spawns the sensor profile's from it)."""
        return self._rng

    def draw_block(self, n: int) -> np.ndarray:
        """n rows of draws, row i what the i-th of n `draw()` calls would give. `commit_block(k)` must
        follow: it leaves the generator as k `draw()` calls would have (all n rows used: as it is)."""
        if not self.noisy:
            if self._zeros.shape[0] < n:
                self._zeros = np.zeros((n, self._N_NOISE))
            return self._zeros[:n]
        self._state_before_block = self._rng.bit_generator.state
        self._block = self._rng.standard_normal((n, self._N_NOISE))
        return self._block

    def commit_block(self, k: int) -> None:
        """Only the first k rows of the last `draw_block` were used: the generator goes back to where k
        `draw()` calls would have left it."""
        if not self.noisy:
            return
        if k < self._block.shape[0]:
            self._rng.bit_generator.state = self._state_before_block
            if k > 0:
                self._rng.standard_normal((k, self._N_NOISE))
        if k > 0:
            self._z[:] = self._block[k - 1]

    def draw(self) -> np.ndarray:
        """This sample's standard-normal draws (one vector from the generator; nothing drawn when noiseless,
        zeros). The kernel scales them by the deviations. The buffer is reused: consume it at once."""
        if self.noisy:
            self._rng.standard_normal(out=self._z)
        return self._z

    def sample(self, t_us: int, x: np.ndarray, aux: np.ndarray) -> SensorSample:
        """Sensor readings for state x and auxiliary outputs aux (see sitl.dynamics A_*)."""
        return SensorSample(int(t_us), *kern.sample_values(x, aux, self.draw(), self.params, self.noisy))

    def truth(self, t_us: int, x: np.ndarray, aux: np.ndarray) -> DisturbanceTruth:
        """The disturbance truth (no noise, draws nothing)."""
        d_f, d_t, f_arm = kern.truth_values(x, aux, self.params)
        return DisturbanceTruth(int(t_us), d_f, d_t, self._ext[0], self._ext[1], f_arm)

    def frame_values(self, t_us: int, x: np.ndarray, aux: np.ndarray, with_truth: bool = True) -> tuple:
        """The fields of protocol.simlink.SimSensorFrame, in order, of the sample (same noise draw as `sample`)
        and the truth (zeros when not `with_truth`): NED / FRD, floats rounded to float32. Equal to
        `sitl.wire.sample_to_frame(sample(...), truth(...))` to the bit."""
        return kern.frame_values(int(t_us), x, aux, self.draw(), self.params, self.noisy, bool(with_truth))

    def geodetic(self, x: np.ndarray) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) of a fresh GPS fix: the (lat_deg, lon_deg, alt_amsl_m) of
        `sample()` at state x, with the same noise draw (the generator advances exactly as for a sample)."""
        return kern.gps_values(x, self.draw(), self.params)
