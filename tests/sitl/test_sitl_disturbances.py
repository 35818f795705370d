"""Disturbances (constant wrench, wind through drag, gusts) and robustness of the inputs."""

from __future__ import annotations

import math

import numpy as np
from _sitl_helpers import bare_config

from sitl import dynamics as dyn
from sitl.disturbances import wind_w_m_s
from sitl.plant import Plant, PlantInputs
from sitl.scenarios import hover_rotor_omega, setup
from sitl.state import SL_VEL, PlantState

M = 2.45


def _hover_xdot(cfg, state=None):
    cfg, s0 = setup("paper-sim1", cfg)
    w = hover_rotor_omega(cfg)
    x = (state or s0).to_vector()
    return dyn.evaluate(0.0, x, PlantInputs((w,) * 4).to_vector(), dyn.pack_params(cfg))


def test_constant_force_and_steady_wind():
    xdot, _ = _hover_xdot(bare_config("disturbance.force_w_n=[0.0, 0.0, 0.49]"))
    assert abs(xdot[SL_VEL][2] - 0.49 / M) < 1e-12  # vertical force through the CoM line: pure translation
    xdot, _ = _hover_xdot(bare_config("disturbance.wind_w_m_s=[0.0, 0.0, -2.0]"))
    assert abs(xdot[SL_VEL][2] - (-0.25 * 2.0 / M)) < 1e-12  # downdraft: drag k_z (v - w) pushes down
    # the drag acts on the air-relative velocity: flying with the wind gives no drag
    cfg, s0 = setup("paper-sim1", bare_config("disturbance.wind_w_m_s=[0.0, 0.0, 3.0]"))
    xdot, _ = _hover_xdot(cfg, s0.replace(vel_w_m_s=(0.0, 0.0, 3.0)))
    assert abs(xdot[SL_VEL][2]) < 1e-12


def test_gust_profiles():
    z = (0.0, 0.0, 0.0)
    peak = (2.0, -1.0, 0.5)
    assert wind_w_m_s(0.99, z, peak, 1.0, 2.0, z, 0.0) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(wind_w_m_s(2.0, z, peak, 1.0, 2.0, z, 0.0), peak, atol=1e-15)  # mid-gust
    np.testing.assert_allclose(wind_w_m_s(1.5, z, peak, 1.0, 2.0, z, 0.0), np.array(peak) / 2, atol=1e-15)
    assert wind_w_m_s(3.01, z, peak, 1.0, 2.0, z, 0.0) == (0.0, 0.0, 0.0)
    w = wind_w_m_s(0.125, (1.0, 0.0, 0.0), z, 0.0, 0.0, (0.0, 2.0, 0.0), 2.0)
    np.testing.assert_allclose(w, (1.0, 2.0 * math.sin(2 * math.pi * 0.25), 0.0), atol=1e-15)


def test_gust_moves_the_vehicle_through_the_plant():
    cfg, s0 = setup(
        "paper-sim1",
        bare_config("disturbance.gust_peak_w_m_s=[4.0, 0.0, 0.0]", "disturbance.gust_start_s=0.1",
                    "disturbance.gust_duration_s=0.5"),
    )  # fmt: skip
    plant = Plant(cfg)
    plant.reset(s0)
    for _ in range(1000):
        plant.step(PlantInputs(s0.rotor_omega_rad_s))
    assert plant.state.vel_w_m_s[0] > 0.05  # blown north


def test_non_finite_commands_do_not_enter_the_state():
    cfg, s0 = setup("paper-sim1", bare_config())
    plant = Plant(cfg)
    plant.reset(s0)
    nan, inf = float("nan"), float("inf")
    for _ in range(10):
        plant.step(PlantInputs((nan, inf, -inf, 600.0), (nan, inf)))
    x = plant.state_vector
    assert np.all(np.isfinite(x))
    assert plant.state.rotor_omega_rad_s == (0.0, 1100.0, 0.0, 600.0)
    s = plant.state
    assert s.qd_rad_s[0] == 0.0 and abs(s.qd_rad_s[1] - 10 * 1e-3 * 300.0) < 1e-9


def test_reset_normalises_quaternion_and_time():
    plant = Plant(bare_config())
    plant.reset(PlantState(quat_w_b=(2.0, 0.0, 0.0, 0.0)), t_us=5000)
    assert plant.state.quat_w_b == (1.0, 0.0, 0.0, 0.0) and plant.t_us == 5000
    plant.step()
    assert plant.t_us == 6000
