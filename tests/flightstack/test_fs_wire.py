"""sitl/wire.py: the fast float32 conversions give exactly the bits of SimSensorFrame/SimActuatorFrame.rounded()."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import frames
from protocol.simlink import SimActuatorFrame
from sitl import scenarios, wire
from sitl.params import load_sim_config
from sitl.plant import Plant, PlantInputs


@pytest.fixture(scope="module")
def plant():
    cfg, state = scenarios.setup("paper-sim3", load_sim_config())
    p = Plant(cfg, np.random.default_rng(0))
    p.reset(state.replace(vel_w_m_s=(0.3, -0.2, -0.5), omega_b_rad_s=(0.1, -0.2, 0.3), qd_rad_s=(0.5, -0.4)))
    for _ in range(300):
        p.step(PlantInputs((640.0, 600.0, 610.0, 650.0), (3.0, -2.0)))
    return p


def test_sample_to_frame_equals_rounded_frame(plant):
    s, tr = plant.sample(), plant.truth()
    f = wire.sample_to_frame(s, tr)
    assert f == f.rounded()
    assert f.pos_ned_m == pytest.approx(frames.nwu_to_ned(s.pos_w_m), abs=1e-6)
    assert f.quat_ned_frd == pytest.approx(frames.quat_nwu_to_ned(s.quat_w_b), abs=1e-7)
    assert f.omega_frd_rad_s == pytest.approx(frames.flu_to_frd(s.omega_b_rad_s), rel=1e-6)
    assert f.lumped_force_ned_n == pytest.approx(frames.nwu_to_ned(tr.lumped_force_w_n), rel=1e-6, abs=1e-6)
    assert f.in_contact == int(s.in_contact) and f.time_usec == s.t_us == plant.t_us
    assert wire.sample_to_frame(s).lumped_force_ned_n == (0.0, 0.0, 0.0)


def test_actuator_rounding_and_inputs():
    c = (0.5731234567, 0.1, 1.0, 0.0, -0.333333333, 0.77777777) + (0.0,) * 10
    act = SimActuatorFrame(1000, c)
    r = wire.round_actuator_frame(act)
    assert r == act.rounded()
    inp, bad = wire.actuators_to_inputs(r)
    assert bad == 0
    assert inp.rotor_omega_cmd_rad_s == pytest.approx(tuple(x * 1100.0 for x in r.controls[:4]), rel=1e-15)
    assert inp.joint_qdd_cmd_rad_s2 == pytest.approx(tuple(x * 300.0 for x in r.controls[4:6]), rel=1e-15)
    inp, bad = wire.actuators_to_inputs(SimActuatorFrame(0, (math.nan, 2.0, -1.0, 0.5, math.inf, -3.0) + (0.0,) * 10))
    assert bad == 5
    assert inp.rotor_omega_cmd_rad_s == (0.0, 1100.0, 0.0, 550.0)
    assert inp.joint_qdd_cmd_rad_s2 == (0.0, -300.0)


def _plant_pair():
    cfg = load_sim_config(None, [])
    a, b = Plant(cfg, np.random.default_rng(1)), Plant(cfg, np.random.default_rng(1))
    return a, b


def test_step_with_actuators_equals_the_object_path_bit_for_bit():
    """The compiled per-step path (round to float32, map, hold, step) gives the same state bits and the same
    bad-channel count as actuators_to_inputs(round_actuator_frame(act)) + plant.step, for ordinary values,
    values that float32 rounds, every clip and NaN / inf / beyond-float32 values."""
    rng = np.random.default_rng(7)
    specials = [math.nan, math.inf, -math.inf, 1e39, -1e39, 1.0000001, -1.0000001, 0.0, -0.0, 1.0, -1.0, 5e-46]
    cases = [tuple(rng.uniform(-0.2, 1.2, 6)) for _ in range(40)]
    cases += [tuple(rng.choice(specials, 6)) for _ in range(40)]
    a, b = _plant_pair()
    for k, six in enumerate(cases):
        act = SimActuatorFrame(a.t_us, tuple(float(v) for v in six) + (float(k),) * 10)
        inputs, bad_ref = wire.actuators_to_inputs(wire.round_actuator_frame(act))
        a.step(inputs)
        bad = wire.step_with_actuators(b, act)
        assert bad == bad_ref, six
        assert a.state_vector.tobytes() == b.state_vector.tobytes(), six
    # not floats: the same result through the object path, no crash
    act = SimActuatorFrame(a.t_us, (1, 0, 1, 0, 1, -1) + (0,) * 10)
    inputs, bad_ref = wire.actuators_to_inputs(wire.round_actuator_frame(act))
    a.step(inputs)
    assert wire.step_with_actuators(b, act) == bad_ref
    assert a.state_vector.tobytes() == b.state_vector.tobytes()
    with pytest.raises(ValueError, match="16 values"):
        wire.step_with_actuators(b, SimActuatorFrame(0, (0.5,) * 6))
