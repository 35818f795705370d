"""Issue 22, pure functions: the yaw acceleration feed-forward of the attitude law, the minimum-jerk yaw
profile, the push direction of the admittance on a plane of any pose, and the plan of a contact task on a
plane with its refusals (arm reach and joint limits, the ground, the force the vehicle can hold). Hand-worked
cases; no process is started."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack import navigator as nv
from flightstack import px4_params  # noqa: F401  (registers the AM_* and MPC_* parameters)
from flightstack.control.admittance import push_direction_a
from flightstack.control.controller import Controller
from flightstack.control.gains import limits_vector
from flightstack.control.types import ArmMode, Setpoint, validate_setpoint_vector
from flightstack.estimator import Measurement
from flightstack.params import ParamStore
from flightstack.trajectories import YawMove


def _meas(euler=(0.0, 0.0, 0.0), force_n=0.0, pos=(0.0, 0.0, 1.0)) -> Measurement:
    return Measurement.from_fields(0, pos, (0.0, 0.0, 0.0), euler, (0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0), force_n)


# --- yaw ----------------------------------------------------------------------------------------------------
def test_yaw_acceleration_is_fed_forward_into_u4():
    """At the setpoint and at rest (every error 0, so nu_psi = 0) with fresh observers (tau_hat = 0):
    u4 = I_z psi_dd_d (spec 6), I_z = MDL_IZZ; the other torques stay 0."""
    p = ParamStore()
    ctl = Controller(p)
    out = ctl.update(Setpoint(pos_w_m=(0.0, 0.0, 1.0), yaw_acc_rad_s2=1.5), _meas())
    assert out.wrench_cmd[3] == pytest.approx(p.get("MDL_IZZ") * 1.5, rel=1e-12)
    assert out.wrench_cmd[1:3] == pytest.approx((0.0, 0.0), abs=1e-12)
    out0 = Controller(p).update(Setpoint(pos_w_m=(0.0, 0.0, 1.0)), _meas())
    assert out0.wrench_cmd[3] == 0.0


def test_yaw_move_hand_worked_quarter_turn():
    """0 -> pi/2 at 45 deg/s, 2 rad/s^2: T = max(1.875 d / r, sqrt(5.7735 d / a)) = 1.875 (pi/2) / (pi/4)
    = 3.75 s; at T/2 the yaw is pi/4, the rate its peak 1.875 d / T = pi/4 rad/s, the acceleration 0; the
    rate and acceleration are the derivatives of the yaw and the rate."""
    ym = YawMove.between(0.0, math.pi / 2, math.pi / 4, 2.0)
    assert ym.duration_s == pytest.approx(3.75, rel=1e-12)
    y, r, a = ym.sample(1.875)
    assert (y, r, a) == pytest.approx((math.pi / 4, math.pi / 4, 0.0), abs=1e-12)
    h = 1e-6
    for t in (0.3, 1.0, 2.9):
        y0, r0, a0 = ym.sample(t)
        y1, r1, _ = ym.sample(t + h)
        assert (y1 - y0) / h == pytest.approx(r0, abs=1e-5)
        assert (r1 - r0) / h == pytest.approx(a0, abs=1e-4)
    assert ym.sample(0.0) == (0.0, 0.0, 0.0)
    assert ym.sample(10.0) == pytest.approx((math.pi / 2, 0.0, 0.0), abs=1e-15)


def test_yaw_move_goes_the_short_way_through_pi():
    ym = YawMove.between(3.0, -3.0, 1.0, 2.0)
    assert ym.delta_rad == pytest.approx(2 * math.pi - 6.0, abs=1e-12)
    ys = [ym.sample(t)[0] for t in np.linspace(0.0, ym.duration_s, 50)]
    assert all(abs(y) > 2.9 for y in ys)  # never through 0
    assert ym.end_rad == pytest.approx(-3.0, abs=1e-12)


def test_navigator_moves_turn_with_the_feed_forward():
    """A reposition with a new heading turns along a YawMove: the setpoints carry its rate and acceleration."""
    p = ParamStore()
    nav = nv.Navigator(p, None)
    s = nv.NavState(0, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), 0.0, 0.0, False)
    nav.last_setpoint = nv.make_setpoint((0.0, 0.0, 2.0), (0, 0, 0), (0, 0, 0), 0.0, nv.Arm())
    mv = nav.make_move(s, (0.0, 0.0, 2.0), math.pi / 2)
    assert mv.yaw_move is not None and mv.duration_s == pytest.approx(3.75, rel=1e-12)
    sp = mv.update(nav, nv.NavState(int(0.5e6), (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), 0.0, 0.0, False))
    assert (sp.yaw_rad, sp.yaw_rate_rad_s, sp.yaw_acc_rad_s2) == pytest.approx(mv.yaw_move.sample(0.5), abs=1e-15)
    assert sp.yaw_acc_rad_s2 > 0.0


# --- the push direction of the admittance -----------------------------------------------------------------
def test_push_direction_hand_worked():
    assert push_direction_a(0.0, 0.0, 0.0, 0.3, -0.2, 1.0) == (1.0, 0.0)  # no normal: the spec's x_A
    assert push_direction_a(0.0, 0.0, 1.0, 0.0, 0.0, 0.7) == pytest.approx((1.0, 0.0), abs=1e-15)  # floor
    assert push_direction_a(-1.0, 0.0, 0.0, 0.0, 0.0, 0.0) == pytest.approx((0.0, 1.0), abs=1e-15)  # wall ahead
    # pitched nose down by 0.1 rad (R = Ry(0.1)): world north is (cos, 0, sin 0.1) in B, i.e. up in A
    assert push_direction_a(-1.0, 0.0, 0.0, 0.0, 0.1, 0.0) == pytest.approx((-math.sin(0.1), math.cos(0.1)))
    # a wall to the east (outward normal +y, west) faced at yaw -pi/2
    assert push_direction_a(0.0, 1.0, 0.0, 0.0, 0.0, -math.pi / 2) == pytest.approx((0.0, 1.0), abs=1e-15)
    # the normal along y_B: the arm cannot push there; the spec's direction
    assert push_direction_a(0.0, 1.0, 0.0, 0.0, 0.0, 0.0) == (1.0, 0.0)


def test_contact_on_a_wall_offsets_the_tip_forward():
    """First tick of CONTACT against a wall ahead (normal -x_W), level: dx = 3e-6 m (as on the floor:
    F_d 4 N, F_n 1 N) goes along y_A: the tip target is P + (0, dx)."""
    ctl = Controller(ParamStore())
    sp = Setpoint(arm_mode=ArmMode.CONTACT, force_target_n=4.0, tip_target_a_m=(0.0, 0.25),
                  contact_normal_w=(-1.0, 0.0, 0.0))  # fmt: skip
    out = ctl.update(sp, _meas(force_n=1.0))
    assert out.admittance_offset_m == pytest.approx(3e-6, rel=1e-12)
    assert out.tip_target_a_m == pytest.approx((0.0, 0.25 + 3e-6), abs=1e-15)


def test_a_non_unit_contact_normal_is_refused_with_its_reason():
    lim = limits_vector(ParamStore())
    ok = Setpoint(contact_normal_w=(0.0, 0.0, 1.0)).to_vector()
    assert validate_setpoint_vector(ok, lim) is None
    bad = Setpoint(contact_normal_w=(0.0, 0.5, 0.5)).to_vector()
    assert "contact_normal_w" in validate_setpoint_vector(bad, lim)


# --- the plan of a task on a plane ------------------------------------------------------------------------
P = ParamStore()


def test_plane_from_ned_normalises_and_converts():
    pl = nv.ContactPlane.from_ned((-2.0, 0.0, 0.0), (1.0, 2.0, -1.5))
    assert pl.normal_w == (-1.0, 0.0, 0.0)
    assert pl.point_w_m == (1.0, -2.0, 1.5)
    for n, pt in (((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((math.nan, 0.0, 1.0), (0.0, 0.0, 0.0)),
                  ((0.0, 0.0, 1.0), (math.inf, 0.0, 0.0))):  # fmt: skip
        with pytest.raises(ValueError):
            nv.ContactPlane.from_ned(n, pt)


def test_a_wall_slide_fits_with_less_friction():
    p = ParamStore()
    assert p.set("AM_FRICTION", 0.1) is None
    plan = nv.plan_contact(nv.ContactPlane((1.0, 0.0, 1.5), (-1.0, 0.0, 0.0)), 0.0, 5.0, (0.0, -1.0, 0.0), p, 0.0)
    assert not isinstance(plan, str), plan
    assert plan.thrust_w_n == pytest.approx((5.0, -0.5, 2.4 * 9.81))  # the friction 0.5 N held too


def test_plan_of_a_wall_to_the_east():
    """Outward normal +y_W (west): heading -pi/2 (east), push forward (0, 1) in A, tip P = (0, 0.25) (the
    nominal 0.25 m turned forward); the tip is 0.25 m ahead of the CoM and 0.05 m under it (the mount),
    so the CoM touches at the point - (0, -0.25, -0.05) and starts AM_APPR_DIST = 0.3 m further out;
    the slide (2, 0.5, 0) loses its normal part; without friction (AM_FRICTION 0) U = (0, -5, m g)."""
    pl = nv.ContactPlane((0.0, -1.0, 1.5), (0.0, 1.0, 0.0))
    p = ParamStore()
    assert p.set("AM_FRICTION", 0.0) is None
    plan = nv.plan_contact(pl, 0.4, 5.0, (2.0, 0.5, 0.0), p, 0.0)
    assert not isinstance(plan, str)
    assert plan.yaw_rad == pytest.approx(-math.pi / 2)
    assert plan.push_a == pytest.approx((0.0, 1.0))
    assert plan.tip_a_m == pytest.approx((0.0, 0.25))
    assert plan.contact_w_m == pytest.approx((0.0, -0.75, 1.55), abs=1e-12)
    assert plan.start_w_m == pytest.approx((0.0, -0.45, 1.55), abs=1e-12)
    assert plan.slide_w_m == pytest.approx((2.0, 0.0, 0.0))
    assert plan.thrust_w_n == pytest.approx((0.0, -5.0, 2.4 * 9.81))


def test_plan_of_a_floor_keeps_the_heading_and_the_spec_target():
    plan = nv.plan_contact(nv.ContactPlane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)), 0.4, 4.0, (1.0, 0.0, 0.0), P, 0.0)
    assert plan.yaw_rad == 0.4 and plan.push_a == (1.0, 0.0) and plan.tip_a_m == pytest.approx((0.25, 0.0))
    assert plan.q_rad == pytest.approx((-0.6435011, 1.5707963), abs=1e-6)  # spec 9
    assert plan.contact_w_m == pytest.approx((0.0, 0.0, 0.30))


def test_plan_of_a_30_degree_incline():
    """Normal (-sin 30, 0, cos 30): heading 0 (north, up the slope), push (cos 30, sin 30) in A."""
    n = (-0.5, 0.0, math.cos(math.radians(30)))
    plan = nv.plan_contact(nv.ContactPlane((1.0, 0.0, 1.0), n), 0.0, 5.0, (0.0, 1.0, 0.0), P, 0.0)
    assert plan.yaw_rad == 0.0
    assert plan.push_a == pytest.approx((math.cos(math.radians(30)), 0.5))
    assert plan.tip_a_m == pytest.approx((0.25 * math.cos(math.radians(30)), 0.125))


@pytest.mark.parametrize(
    ("plane", "force", "params", "reason"),
    [
        (nv.ContactPlane((0.0, 0.0, 3.0), (0.0, 0.0, -1.0)), 5.0, {}, "joint 1 would need 2.42 rad, beyond ARM_Q1_MAX"),
        (nv.ContactPlane((1.0, 0.0, 1.5), (-1.0, 0.0, 0.0)), 5.0, {"IK_P_Y": 0.33}, "beyond its reach 0.343 m"),
        (nv.ContactPlane((0.0, 0.0, -0.2), (0.0, 0.0, 1.0)), 5.0, {}, "the vehicle would be 0.10 m above the ground"),
        (nv.ContactPlane((1.0, 0.0, 1.5), (-1.0, 0.0, 0.0)), 20.0, {}, "the thrust would tilt 40.3 deg"),
        (nv.ContactPlane((1.0, 0.0, 1.5), (-1.0, 0.0, 0.0)), 5.0, {"MIX_W_MAX": 700.0}, "a rotor would need 6.34 N"),
        # sliding 1 m along a wall at 5 N with mu = 0.3: 0.25 m x 1.5 N = 0.375 N m of yaw torque
        (nv.ContactPlane((1.0, 0.0, 1.5), (-1.0, 0.0, 0.0)), 5.0, {}, "0.38) N m about x_B, y_B, z_B (z_B: the slide"),
    ],
)
def test_plans_refused_with_the_reason(plane, force, params, reason):
    p = ParamStore()
    for k, v in params.items():
        assert p.set(k, v) is None
    slide = (0.0, -1.0, 0.0) if "slide" in reason else (0.0, 0.0, 0.0)
    r = nv.plan_contact(plane, 0.0, force, slide, p, 0.0)
    assert isinstance(r, str) and reason in r, r


# --- the plane in a mission, the figure-eight on the wire ---------------------------------------------------
def _item(seq, cmd, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0, frame=None):
    from protocol.mav import dialect

    fr = dialect.MAV_FRAME_LOCAL_NED if frame is None else frame
    return nv.MissionItem(seq, fr, cmd, 0, 1, p1, p2, p3, p4, x, y, z)


def test_a_mission_sets_the_plane_and_pauses_with_the_reason_when_the_task_is_refused():
    """Items: the ceiling 1 m above (point 0, 0, -3.5 NED), a contact task: the task is refused (the arm
    cannot point up), the mission pauses at the task's item and says why."""
    from protocol.mav import dialect

    p = ParamStore()
    nav = nv.Navigator(p, None)
    s = nv.NavState(0, (0.0, 0.0, 2.5), (0.0, 0.0, 0.0), 0.0, 0.0, False)
    nav.mission = [
        _item(0, dialect.MAV_CMD_AM_SET_CONTACT_PLANE, 0.0, 0.0, 1.0, 0.0, 0, 0, -3.5),
        _item(1, dialect.MAV_CMD_AM_CONTACT_TASK, 5.0, 0.0, 0.0, 0.1, 1, frame=dialect.MAV_FRAME_MISSION),
    ]
    nav.set_behaviour(nv.MissionRun(nav, s))
    assert nav.contact_plane == nv.ContactPlane((0.0, 0.0, 3.5), (0.0, 0.0, -1.0))
    assert nv.NavEvent.MISSION_PAUSED in nav.events
    texts = [t for _, t in nav.outbox.texts]
    assert any("Mission paused at item 1: contact task refused" in t and "joint 1" in t for t in texts), texts
    assert nav.contact_task() is None
    sp = nav.update(s)  # holding where it is
    assert sp.pos_w_m == (0.0, 0.0, 2.5)


def test_the_figure_eight_kind_flies_the_asked_peak_acceleration():
    from protocol.mav import dialect

    nav = nv.Navigator(ParamStore(), None)
    s = nv.NavState(0, (1.0, 2.0, 2.0), (0.0, 0.0, 0.0), 0.0, 0.0, False)
    tr = nav.make_trajectory(s, dialect.AM_TRAJECTORY_FIGURE_EIGHT, 2.0, 0.0, 3.0, 60.0)
    peak = max(math.hypot(*tr.sample(0.01 * i)[2][:2]) for i in range(6001))
    assert peak == pytest.approx(3.0, rel=0.01)
    assert tr.sample(0.0)[0] == (1.0, 2.0, 2.0)  # centred on the start
