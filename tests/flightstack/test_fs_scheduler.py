"""Estimator and scheduler: frames in, one tick per frame, bad setpoints never reach the rotors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba.core.errors import TypingError

from flightstack.control.types import ArmMode, Setpoint
from flightstack.estimator import euler_rates, measurement_from_frame
from flightstack.params import ParamStore
from flightstack.scheduler import Scheduler
from protocol import frames
from protocol.simlink import SimSensorFrame

HOVER_W = math.sqrt(2.4 * 9.81 / (4 * 1.5e-5))


def _frame(t_us=0, pos_nwu=(0.0, 1.0, 0.0), euler_nwu=(0.0, 0.0, 0.0), omega_flu=(0.0, 0.0, 0.0), **kw):
    q = frames.quat_nwu_to_ned(frames.euler_to_quat(euler_nwu))
    return SimSensorFrame(
        t_us,
        pos_ned_m=frames.nwu_to_ned(pos_nwu),
        quat_ned_frd=q,
        omega_frd_rad_s=frames.flu_to_frd(omega_flu),
        **kw,
    ).rounded()


def test_measurement_frames_and_euler_rates():
    f = _frame(
        5000,
        pos_nwu=(1.0, 2.0, 3.0),
        euler_nwu=(0.1, -0.2, 0.3),
        omega_flu=(0.01, 0.02, -0.03),
        vel_ned_m_s=(0.5, -0.25, -1.0),
        q_rad=(0.1, 0.2),
        qd_rad_s=(0.3, 0.4),
        normal_force_n=3.5,
    )
    m = measurement_from_frame(f)
    assert m.t_us == 5000
    assert m.pos_w_m == pytest.approx((1.0, 2.0, 3.0), abs=1e-6)
    assert m.vel_w_m_s == pytest.approx((0.5, 0.25, 1.0))
    assert m.euler_rad == pytest.approx((0.1, -0.2, 0.3), abs=1e-6)
    assert m.omega_b_rad_s == pytest.approx((0.01, 0.02, -0.03), abs=1e-8)
    assert m.q_rad == pytest.approx((0.1, 0.2)) and m.force_n == pytest.approx(3.5)
    # W omega equals the numerical derivative of the Euler angles of R(t) with R_dot = R [omega]x
    phi, th, psi = m.euler_rad
    w = np.array(m.omega_b_rad_s)
    h = 1e-6
    R = np.array(frames.quat_to_rot(frames.euler_to_quat((phi, th, psi))))
    wx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    import scipy.linalg

    R2 = R @ scipy.linalg.expm(wx * h)
    e2 = np.array(_rot_to_euler(R2))
    assert (e2 - np.array((phi, th, psi))) / h == pytest.approx(euler_rates((phi, th, psi), tuple(w)), abs=1e-5)


def _rot_to_euler(R):
    return (math.atan2(R[2, 1], R[2, 2]), -math.asin(R[2, 0]), math.atan2(R[1, 0], R[0, 0]))


def test_one_tick_per_frame_on_sensor_time_and_disarmed_zero():
    s = Scheduler(ParamStore(), setpoint=Setpoint(pos_w_m=(0.0, 1.0, 0.0)))
    a = s.on_sensor_frame(_frame(0))
    assert a.time_usec == 0 and a.controls == (0.0,) * 16 and a.flags == 1
    s.arm()
    for k in range(1, 4):
        a = s.on_sensor_frame(_frame(k * 1000))
        assert a.time_usec == k * 1000 and s.now_us == k * 1000
    assert s.tick_count == 4
    assert a.controls[:4] == pytest.approx((HOVER_W / 1100.0,) * 4, rel=1e-6)
    assert a.controls[6:] == (0.0,) * 10 and a.mode & 128
    s.disarm()
    assert s.on_sensor_frame(_frame(5000)).controls == (0.0,) * 16


@pytest.mark.parametrize(
    "bad",
    [
        Setpoint(pos_w_m=(math.nan, 1.0, 0.0)),
        Setpoint(vel_w_m_s=(0.0, math.inf, 0.0)),
        Setpoint(acc_w_m_s2=(0.0, 0.0, -math.inf)),
        Setpoint(yaw_rad=math.nan),
        Setpoint(force_target_n=math.nan),
        Setpoint(force_target_n=-1.0),
        Setpoint(force_target_n=1e3),
        Setpoint(pos_w_m=(1e9, 0.0, 0.0)),
        Setpoint(vel_w_m_s=(500.0, 0.0, 0.0)),
        Setpoint(q_target_rad=(10.0, 0.0)),
        Setpoint(q_target_rad=(2.0, 0.0)),  # beyond joint 1 limit ARM_Q1_MAX = 1.9
        Setpoint(tip_target_a_m=(math.nan, 0.0)),
        Setpoint(arm_mode=7),  # type: ignore[arg-type]
        Setpoint(pos_w_m=(0.0, 0.0)),  # type: ignore[arg-type]
    ],
)
def test_bad_setpoints_rejected_never_reach_rotors(bad):
    good = Setpoint(pos_w_m=(0.0, 1.0, 0.0))
    s = Scheduler(ParamStore(), setpoint=good)
    s.arm()
    ref = s.on_sensor_frame(_frame(0)).controls
    reason = s.set_setpoint(bad)
    assert reason
    assert s.setpoint is good and s.rejected_count == 1
    s2 = Scheduler(ParamStore(), setpoint=good)
    s2.arm()
    s2.setpoint_source = lambda t_us: bad  # a stream of bad setpoints from a trajectory source
    out = s2.on_sensor_frame(_frame(0)).controls
    assert out == ref and all(math.isfinite(c) for c in out)
    assert s2.rejected_count == 1


def test_nonfinite_measurement_holds_previous_command():
    s = Scheduler(ParamStore(), setpoint=Setpoint(pos_w_m=(0.0, 1.0, 0.0)))
    s.arm()
    prev = s.on_sensor_frame(_frame(0)).controls
    bad = SimSensorFrame(1000, pos_ned_m=(math.nan, 0.0, 0.0))
    out = s.on_sensor_frame(bad).controls
    assert out == prev and s.bad_measurement_count == 1


@pytest.mark.parametrize(
    "broken",
    [{"pos_ned_m": (0.0, 0.0)}, {"quat_ned_frd": None}, {"q_rad": ("a", "b")}, {"vel_ned_m_s": (0.0, 0.0, 0.0, 1.0)}],
    ids=["short", "none", "text", "long"],
)
def test_a_malformed_frame_holds_the_previous_command(broken):
    s = Scheduler(ParamStore(), setpoint=Setpoint(pos_w_m=(0.0, 1.0, 0.0)))
    s.arm()
    prev = s.on_sensor_frame(_frame(0)).controls
    act = s.on_sensor_frame(SimSensorFrame(1000, **broken))
    assert act.time_usec == 1000 and act.controls == prev and s.bad_measurement_count == 1
    assert not s.last_measurement.finite and s.tick_count == 2


def test_a_fault_in_the_step_is_not_taken_for_a_malformed_frame():
    """Only what a malformed frame raises becomes a non-finite tick; a fault of the step (here its gain vector
    replaced by something the compiled step cannot take) propagates, and nothing counts it as a bad frame."""
    s = Scheduler(ParamStore(), setpoint=Setpoint(pos_w_m=(0.0, 1.0, 0.0)))
    s.arm()
    s.on_sensor_frame(_frame(0))
    s.controller.gains = object()
    with pytest.raises(TypingError):  # numba's: the step cannot be compiled for it
        s.on_sensor_frame(_frame(1000))
    assert s.bad_measurement_count == 0 and s.tick_count == 1


def test_parameter_change_takes_effect_next_tick():
    p = ParamStore()
    s = Scheduler(p, setpoint=Setpoint(pos_w_m=(0.0, 1.0, 0.0), arm_mode=ArmMode.HOLD))
    s.arm()
    a = s.on_sensor_frame(_frame(0)).controls
    assert p.set("MDL_MASS", 3.0) is None
    b = s.on_sensor_frame(_frame(1000)).controls
    assert b[0] == pytest.approx(math.sqrt(3.0 * 9.81 / (4 * 1.5e-5)) / 1100.0, rel=1e-6) and b[0] > a[0]
    assert p.set("POS_SP_VMAX", 1.0) is None
    assert s.set_setpoint(Setpoint(vel_w_m_s=(2.0, 0.0, 0.0))) is not None


def test_scenario_vectors_and_setpoints_agree():
    from flightstack.scenarios import SCENARIOS

    for sc in SCENARIOS.values():
        for t_us in (0, 1_234_000, 7_000_000):
            v = sc.vector_at_us(t_us)
            assert np.array_equal(sc.setpoint_at_us(t_us).to_vector(), v)
    t = 3.0
    sp = SCENARIOS["paper-sim2"].setpoint(t)
    assert sp.pos_w_m == pytest.approx((math.sin(0.5 * t), math.cos(0.5 * t), t))
    assert sp.q_target_rad == pytest.approx((math.sin(t),) * 2) and sp.arm_mode == ArmMode.JOINT_TRAJ
    sp3 = SCENARIOS["paper-sim3"].setpoint(t)
    assert sp3.force_target_n == 4.0 and sp3.arm_mode == ArmMode.CONTACT and sp3.pos_w_m[2] == 0.0


@pytest.mark.parametrize("bad", [np.full(21, np.nan), np.zeros(20), [0.0] * 21, np.zeros(21, dtype=np.float32)])
def test_bad_setpoint_vectors_rejected(bad):
    good = Setpoint(pos_w_m=(0.0, 1.0, 0.0))
    s = Scheduler(ParamStore(), setpoint=good)
    s.arm()
    ref = s.on_sensor_frame(_frame(0)).controls
    s.setpoint_vector_source = lambda t_us: bad
    out = s.on_sensor_frame(_frame(1000)).controls
    assert s.rejected_count == 1 and s.setpoint is good
    assert out == pytest.approx(ref, abs=1e-6)
