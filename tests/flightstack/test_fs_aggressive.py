"""Issue 22: flight at PX4's acceleration limit (MPC_ACC_HOR = 3 m/s^2) with NTSM+DOB.

The spec's command filter (section 8) is linear and unbounded: an attitude-reference step of d rad asks
w_f^2 d rad/s^2 at once (160 rad/s^2 for 23 deg), about five times what the rotors give, so the attitude falls
behind its own reference while the rotors saturate, and the NTSM's sliding surface (e_dot = -(e/beta)^(1/alpha)
on it) brings a 16 deg attitude error back only slowly. POS_FILT_AMAX bounds the filter;
the paper scenarios keep the spec's filter. Bounded, the position loop (which does not know the bound) can
limit-cycle after large position steps, so the bound is off by default (POS_FILT_AMAX = 0).
Figures: scripts/bench_aggressive.py."""

from __future__ import annotations

import math

import bench_aggressive as ba
import numpy as np
import pytest

from flightstack.control.allocator import allocate
from flightstack.control.gains import ControllerGains
from flightstack.control.position import CommandFilter, CommandFilterGains
from flightstack.params import ParamStore


def _roll_authority_rad_s2() -> float:
    """Largest roll acceleration the rotors give without changing the hover thrust (defaults), rad/s^2:
    4 a min(w_h^2 - w_min^2, w_max^2 - w_h^2) / I_x, checked against the allocator (no clipping at it, clipping
    5 % above it)."""
    g = ControllerGains.from_params(ParamStore())
    r, m = g.rotors, g.model
    u1 = m.mass_kg * m.g_m_s2
    a = 0.5 * math.sqrt(2.0) * r.d * r.cf
    wh2 = u1 / (4.0 * r.cf)
    u2 = 4.0 * a * min(wh2 - r.w_min**2, r.w_max**2 - wh2)
    w = np.zeros(4)
    assert allocate(u1, 0.999 * u2, 0.0, 0.0, r.cf, r.cm, r.d, r.w_min, r.w_max, w, 0)[4] == 0
    assert allocate(u1, 1.05 * u2, 0.0, 0.0, r.cf, r.cm, r.d, r.w_min, r.w_max, w, 0)[4] != 0
    return u2 / m.inertia_kg_m2[0]


def test_unbounded_filter_asks_several_times_the_rotor_authority():
    """The analysis' claim: a 0.4 rad step makes the spec filter ask w_f^2 * 0.4 = 160 rad/s^2 in its first tick,
    more than 4x the roll authority (about 34 rad/s^2); the bounded filter never asks more than POS_FILT_AMAX."""
    auth = _roll_authority_rad_s2()
    assert 25.0 < auth < 45.0
    spec = CommandFilter(CommandFilterGains(20.0, 1.0, 1e-3))
    assert spec.update(0.4)[2] == pytest.approx(160.0)
    assert 4.0 * auth < 160.0
    amax = 25.0  # a POS_FILT_AMAX below the authority (the default, 0, is the spec's filter)
    assert amax < auth
    bounded = CommandFilter(CommandFilterGains(20.0, 1.0, 1e-3, amax, 0.0))
    ys = [bounded.update(0.4) for _ in range(2000)]
    assert max(abs(y[2]) for y in ys) <= amax + 1e-9
    assert ys[-1][0] == pytest.approx(0.4, abs=1e-6)
    assert max(y[0] for y in ys) < 0.4 * 1.01  # stops at the target (overshoot under 1 %)
    assert ys[500][1] == pytest.approx((ys[500][0] - ys[499][0]) / 1e-3, rel=1e-9)  # rate = d(output)/dt


def test_bounded_filter_is_the_spec_filter_inside_its_bounds():
    """Small steps stay inside the bounds, and there the bounded filter is the linear one to the bit."""
    spec = CommandFilter(CommandFilterGains(20.0, 1.0, 1e-3))
    bounded = CommandFilter(CommandFilterGains(20.0, 1.0, 1e-3, 25.0, 3.8))
    for k in range(1500):
        r = 0.02 * math.sin(2.0 * k * 1e-3)
        assert bounded.update(r) == spec.update(r)


def test_rate_bound_holds():
    f = CommandFilter(CommandFilterGains(20.0, 1.0, 1e-3, 1000.0, 2.0))
    ys = [f.update(1.0) for _ in range(2000)]
    assert max(abs(y[1]) for y in ys) <= 2.0 + 1e-12
    assert ys[-1][0] == pytest.approx(1.0, abs=1e-3)


def _reversal(params, heading_rad=math.pi / 4, acc=3.0):
    traj = ba.AccelerationReversal(ba.START_W_M, (acc * math.cos(heading_rad), acc * math.sin(heading_rad), 0.0))
    return ba.fly(traj, 3.5, params)


def _att_err_max_deg(log) -> float:
    return float(np.degrees(np.max(np.abs(log.out[:, 15:17]))))  # O_E + 3, + 4: roll, pitch errors


def test_reversal_at_3_m_s2_on_both_axes_keeps_the_attitude_on_its_reference():
    """3 m/s^2 on a 45 deg heading, then the opposite (a jerk-unlimited 6 m/s^2 change, as the offboard follower
    makes). Spec filter: the attitude falls 16 deg behind its reference and the position error nears 1 m;
    bounded: under 3 deg and under 0.5 m (measured 1.1 deg, 0.35 m)."""
    spec = _reversal(ba.flight_params(filter_amax=0.0))
    ours = _reversal(ba.flight_params(filter_amax=25.0))
    fs, fo = ba.run_figures(spec), ba.run_figures(ours)
    assert _att_err_max_deg(spec) > 10.0
    assert fs["max_mm"] > 700.0
    assert _att_err_max_deg(ours) < 3.0
    assert fo["max_mm"] < 500.0 and not fo["diverged"]


def test_figure_eight_at_3_m_s2_tracks_within_50_mm():
    traj_s = 8.0
    f = ba.figure_eight(3.0, traj_s, ba.flight_params())
    assert not f["diverged"]
    assert f["rms_mm"] <= 50.0
    assert f["max_tilt_deg"] < 35.0 + 1.0


def _circle_log(params, duration_s):
    """The reproducer: a 1 m circle whose steady acceleration is 2 m/s^2 on each horizontal axis at once."""
    from flightstack import trajectories as tj

    traj = tj.circle(ba.START_W_M, 1.0, math.sqrt(2.0 * math.sqrt(2.0)), 30.0)
    return ba.fly(traj, duration_s, params)


def test_spec_mixer_runaway_starts_with_the_yaw_demand():
    """With the spec's laws (per-rotor clipping, unbounded filter) the reproducer's first rotor clip comes from
    yaw: holding psi = 0 while the tilt cones asks a yaw torque (the Euler-rate kinematics the design model
    leaves to the yaw observer) larger than the roll and pitch terms, and soon above the 0.38 N m of yaw the
    rotors give at hover thrust; each clipped rotor then takes roll/pitch torque away and the attitude runs off
    (over 1 deg at 0.7 s, over 30 deg by 1.4 s). The prioritised allocator gives up yaw instead."""
    g = ControllerGains.from_params(ParamStore())
    r, m = g.rotors, g.model
    u1 = m.mass_kg * m.g_m_s2
    yaw_auth = 4.0 * r.cm * min(u1 / (4.0 * r.cf) - r.w_min**2, r.w_max**2 - u1 / (4.0 * r.cf))
    assert yaw_auth == pytest.approx(0.382, abs=0.005)
    log = _circle_log({"MIX_MODE": 0, "POS_FILT_AMAX": 0.0}, 1.5)
    o = log.out
    sat = o[:, 43].astype(np.int64)  # O_SAT
    k = int(np.argmax((sat & 0xF) != 0))
    assert 0.4 < log.t_s[k] < 0.8
    a = 0.5 * math.sqrt(2.0) * r.d * r.cf
    _, u2, u3, u4 = o[k, 28:32]  # O_WRENCH_CMD
    yaw_w2, roll_w2, pitch_w2 = abs(u4) / (4 * r.cm), abs(u2) / (4 * a), abs(u3) / (4 * a)
    assert yaw_w2 > roll_w2 + pitch_w2
    assert np.max(np.abs(o[: k + 300, 31])) > yaw_auth  # within 0.3 s the yaw command exceeds the authority
    assert _att_err_max_deg(log) > 30.0
    ok = _circle_log(ba.flight_params(), 1.5)
    assert _att_err_max_deg(ok) < 3.0
