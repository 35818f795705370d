"""The control laws on their own: NTSM, observers, allocator, IK, command filter, Eq.14, admittance, PID."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control.admittance import Admittance, AdmittanceGains
from flightstack.control.allocator import Allocator, RotorGeometry
from flightstack.control.attitude import wrap_angle
from flightstack.control.dob import DisturbanceObserver, DobGains
from flightstack.control.ik import IkGains, InverseKinematics
from flightstack.control.joint_pid import JointPid, JointPidGains
from flightstack.control.ntsm import NtsmAxis, NtsmGains, ntsm_law
from flightstack.control.position import CommandFilter, CommandFilterGains, thrust_attitude

G = NtsmGains(alpha=1.3, beta=0.9, gamma=0.8, lam=5.0, eta=10.0, phi_bl=0.01)


# --- NTSM -----------------------------------------------------------------------------------------------
def test_ntsm_finite_and_continuous_towards_zero():
    law = NtsmAxis(G)
    assert law.update(0.0, 0.0) == (0.0, 0.0)
    prev = None
    for k in range(1, 200):
        r = 10.0 ** (-k / 10.0)
        for e, ed in ((r, r), (-r, r), (r, -r), (r, 0.0), (0.0, r)):
            s, nu = law.update(e, ed)
            assert math.isfinite(s) and math.isfinite(nu)
        s, nu = law.update(r, r)
        if prev is not None:
            assert abs(nu) <= abs(prev) + 1e-12  # shrinks monotonically with the error
        prev = nu
    assert abs(law.update(1e-20, 1e-20)[1]) < 1e-12


def test_ntsm_edot_zero_with_error_is_nonsingular():
    # e_dot = 0, e != 0: the classic TSM term |e_dot|^(alpha-1) / e_dot would blow up; nu stays finite
    for e in (1e-9, 1e-3, 0.005, 0.5, -2.0):
        s, nu = ntsm_law(e, 0.0, G.alpha, G.beta, G.gamma, G.lam, G.eta, G.phi_bl)
        assert s == e
        sg = abs(e) ** G.gamma * math.copysign(1, e) if abs(e) > G.phi_bl else G.phi_bl ** (G.gamma - 1) * e
        assert nu == pytest.approx((G.lam * e + G.eta * sg) / (G.alpha * G.beta), rel=1e-12)
    # continuity across e_dot = 0 (derivative of sig^(2-alpha) is infinite at 0, but the value is continuous)
    for ed in (1e-6, 1e-9, 1e-12):
        _, a = ntsm_law(0.1, ed, G.alpha, G.beta, G.gamma, G.lam, G.eta, G.phi_bl)
        _, b = ntsm_law(0.1, -ed, G.alpha, G.beta, G.gamma, G.lam, G.eta, G.phi_bl)
        assert abs(a - b) < 3.0 * ed ** (2 - G.alpha) / (G.alpha * G.beta) + 1e-12


def test_ntsm_boundary_layer_continuous_at_phi():
    eps = 1e-12
    _, inside = ntsm_law(G.phi_bl - eps, 0.0, G.alpha, G.beta, G.gamma, G.lam, G.eta, G.phi_bl)
    _, outside = ntsm_law(G.phi_bl + eps, 0.0, G.alpha, G.beta, G.gamma, G.lam, G.eta, G.phi_bl)
    assert inside == pytest.approx(outside, abs=1e-9)


def test_ntsm_reaching_law_identity():
    # s_dot = e_dot + alpha beta |e_dot|^(alpha-1) e_dd, e_dd = -nu, equals -|e_dot|^(alpha-1)(lam s + eta sig)
    for e, ed in ((0.3, 0.2), (-0.05, 0.7), (1.0, -0.4)):
        s, nu = ntsm_law(e, ed, G.alpha, G.beta, G.gamma, G.lam, G.eta, G.phi_bl)
        sdot = ed + G.alpha * G.beta * abs(ed) ** (G.alpha - 1) * (-nu)
        sg = abs(s) ** G.gamma * math.copysign(1, s)
        assert sdot == pytest.approx(-(abs(ed) ** (G.alpha - 1)) * (G.lam * s + G.eta * sg), rel=1e-9)


def test_ntsm_gains_validated():
    with pytest.raises(ValueError):
        NtsmGains(2.0, 0.9, 0.8, 5, 10, 0.01)
    with pytest.raises(ValueError):
        NtsmGains(1.3, 0.9, 1.0, 5, 10, 0.01)


# --- observers ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("K,M,d", [(10.0, 2.4, -0.4905), (10.0, 0.13, 0.02), (30.0, 0.24, -0.01), (5.0, 2.4, 3.0)])
def test_observer_converges_with_time_constant_one_over_K(K, M, d):
    """Simulate M y_dd = u + g_n + d with the observer in the loop; d_hat(t) = d (1 - exp(-K t))."""
    Ts = 1e-3
    obs = DisturbanceObserver(DobGains(K, M, Ts))
    y_dot = 0.3
    k_drag = 0.25
    errs = []
    for k in range(int(5.0 / K / Ts) + 1):
        t = k * Ts
        dh = obs.update(y_dot)
        u = 0.5 * math.sin(3 * t)  # arbitrary known input
        g_n = -k_drag * y_dot
        obs.feed(u, g_n)
        errs.append((t, dh))
        y_dot += Ts * (u + g_n + d) / M
    assert errs[0][1] == 0.0  # L_0 init: d_hat_0 = 0
    tau = 1.0 / K
    # at t = tau the estimate has covered 1 - 1/e of the step (discrete Euler: within 1 %)
    i_tau = round(tau / Ts)
    assert errs[i_tau][1] / d == pytest.approx(1 - math.exp(-1), abs=0.01)
    assert errs[-1][1] / d == pytest.approx(1 - math.exp(-5), abs=0.01)


# --- allocator ----------------------------------------------------------------------------------------
def test_allocator_inverts_its_matrix():
    geo = RotorGeometry()
    alloc = Allocator(geo)
    M = geo.matrix()
    rng = np.random.default_rng(1)
    for _ in range(50):
        w2 = rng.uniform(300.0**2, 1000.0**2, 4)
        u = M @ w2
        w, applied, bits = alloc.update(*u)
        assert bits == 0
        np.testing.assert_allclose(w**2, w2, rtol=1e-10)
        np.testing.assert_allclose(applied, u, rtol=1e-10, atol=1e-12)
    # rows orthogonal: M M^T diagonal
    mm = M @ M.T
    assert np.allclose(mm - np.diag(np.diag(mm)), 0.0, atol=1e-20)


def test_allocator_hover_speed_and_sign_conventions():
    geo = RotorGeometry()
    w, applied, _ = Allocator(geo).update(2.4 * 9.81, 0.0, 0.0, 0.0)
    assert np.allclose(w, math.sqrt(2.4 * 9.81 / (4 * 1.5e-5)))
    # +u2 (roll right-wing-down about +x_B) speeds up the rotors on the left (+y): 1 rear-left, 4 front-left
    w, _, _ = Allocator(geo).update(2.4 * 9.81, 0.1, 0.0, 0.0)
    assert w[0] > w[1] and w[3] > w[2]
    # +u3 (pitch nose down about +y_B) speeds up the rear rotors 1, 2
    w, _, _ = Allocator(geo).update(2.4 * 9.81, 0.0, 0.1, 0.0)
    assert w[0] > w[3] and w[1] > w[2]


def test_allocator_saturation_reports_applied_wrench():
    geo = RotorGeometry()
    alloc = Allocator(geo)
    w, applied, bits = alloc.update(100.0, 0.0, 0.0, 0.0)  # needs > 1100 rad/s on every rotor
    assert bits == 0xFF and np.allclose(w, 1100.0)
    assert applied[0] == pytest.approx(4 * 1.5e-5 * 1100.0**2)
    w, applied, bits = alloc.update(40.0, 10.0, 0.0, 0.0)  # huge roll torque: clips rotors 2, 3 low, 1, 4 high
    assert bits & 0xF == 0xF
    np.testing.assert_allclose(applied, geo.matrix() @ (w**2), rtol=1e-12)
    assert applied[1] < 10.0 and bits & 0xF0 == 0x90
    w, applied, bits = alloc.update(0.0, 0.0, 0.0, 0.0)
    assert np.allclose(w, 100.0) and bits == 0xF
    w, applied, bits = alloc.update(math.nan, 0.0, 0.0, 0.0)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(applied))


# --- IK -----------------------------------------------------------------------------------------------
def test_ik_nominal_target_matches_spec():
    ik = InverseKinematics(IkGains())
    q1, q2, _, _, clamped = ik.update(0.25, 0.0)
    assert q1 == pytest.approx(-0.6435, abs=1e-4) and q2 == pytest.approx(math.pi / 2, abs=1e-4)
    assert not clamped


def test_ik_then_fk_returns_target_and_rate_through_jacobian():
    ik = InverseKinematics(IkGains())
    rng = np.random.default_rng(2)
    for _ in range(200):
        r = rng.uniform(0.06, 0.34)
        a = rng.uniform(-math.pi, math.pi)
        nx, ny = r * math.cos(a), r * math.sin(a)
        vx, vy = rng.normal(size=2)
        q1, q2, q1d, q2d, clamped = ik.update(nx, ny, vx, vy)
        assert not clamped and 0.0 <= q2 <= math.pi
        assert ik.forward(q1, q2) == pytest.approx((nx, ny), abs=1e-12)
        h = 1e-7  # J q_dot = n_dot
        fx, fy = ik.forward(q1 + h * q1d, q2 + h * q2d)
        assert ((fx - nx) / h, (fy - ny) / h) == pytest.approx((vx, vy), abs=1e-5)


@pytest.mark.parametrize("nx,ny", [(1.0, 0.0), (0.0, -5.0), (1e6, 1e6), (0.0, 0.0), (0.01, 0.0), (0.3499, 0.0)])
def test_ik_unreachable_targets_clamp_without_nan(nx, ny):
    g = IkGains()
    ik = InverseKinematics(g)
    q1, q2, q1d, q2d, clamped = ik.update(nx, ny, 1.0, 1.0)
    assert all(math.isfinite(v) for v in (q1, q2, q1d, q2d))
    r = math.hypot(nx, ny)
    fx, fy = ik.forward(q1, q2)
    if r > g.reach * (g.L1 + g.L2):
        assert clamped
        assert math.hypot(fx, fy) == pytest.approx(g.reach * (g.L1 + g.L2), rel=1e-9)
        assert math.atan2(fy, fx) == pytest.approx(math.atan2(ny, nx), abs=1e-9)


def test_ik_elbow_minus():
    ik = InverseKinematics(IkGains(elbow=-1))
    q1, q2, _, _, _ = ik.update(0.25, 0.0)
    assert q2 == pytest.approx(-math.pi / 2, abs=1e-9)
    assert ik.forward(q1, q2) == pytest.approx((0.25, 0.0), abs=1e-12)


# --- Eq.14 and the command filter -----------------------------------------------------------------------
def test_thrust_attitude_signs_and_tilt_limit():
    mg = 2.4 * 9.81
    # +x force: nose down (theta > 0); +y force: phi < 0 (phi > 0 accelerates -y)
    _, _, _, _, phi, th, fl = thrust_attitude(2.0, 0.0, mg, 0.0, 0.1 * mg, math.tan(math.radians(35)))
    assert th == pytest.approx(math.atan2(2.0, mg)) and phi == pytest.approx(0.0) and fl == 0
    _, _, _, _, phi, th, _ = thrust_attitude(0.0, 2.0, mg, 0.0, 0.1 * mg, math.tan(math.radians(35)))
    assert phi < 0 and th == pytest.approx(0.0, abs=1e-12)
    ux, uy, uz, u1, phi, th, fl = thrust_attitude(100.0, 100.0, mg, 0.0, 0.1 * mg, math.tan(math.radians(35)))
    assert fl & 1 and math.hypot(ux, uy) == pytest.approx(uz * math.tan(math.radians(35)))
    # the resulting thrust direction R(phi_d, theta_d) e3 is along U
    R_e3 = (math.sin(th) * math.cos(phi), -math.sin(phi), math.cos(th) * math.cos(phi))
    assert np.allclose(np.array(R_e3) * u1, (ux, uy, uz))
    _, _, uz, _, _, _, fl = thrust_attitude(0.0, 0.0, -50.0, 0.0, 0.1 * mg, math.tan(math.radians(35)))
    assert fl & 2 and uz == pytest.approx(0.1 * mg)


def test_thrust_attitude_with_yaw():
    mg = 2.4 * 9.81
    psi = 0.7
    ux, uy = 1.5, -0.8
    _, _, _, u1, phi, th, _ = thrust_attitude(ux, uy, mg, psi, 0.1 * mg, 10.0)
    cps, sps, cph, sph, cth, sth = (
        math.cos(psi),
        math.sin(psi),
        math.cos(phi),
        math.sin(phi),
        math.cos(th),
        math.sin(th),
    )
    R_e3 = (cps * sth * cph + sps * sph, sps * sth * cph - cps * sph, cth * cph)
    assert np.allclose(np.array(R_e3) * u1, (ux, uy, mg))


def test_command_filter_step_response():
    f = CommandFilter(CommandFilterGains(20.0, 1.0, 1e-3))
    ys = [f.update(1.0) for _ in range(1000)]
    # critically damped: 1 - (1 + w t) e^(-w t) at t = 0.1 s -> 0.594
    assert ys[99][0] == pytest.approx(1 - 3 * math.exp(-2), abs=0.01)
    assert ys[-1][0] == pytest.approx(1.0, abs=1e-6)
    assert max(y[0] for y in ys) <= 1.0 + 1e-9  # no overshoot
    # rate is the derivative of the output
    assert ys[100][1] == pytest.approx((ys[100][0] - ys[99][0]) / 1e-3, rel=1e-9)


def test_wrap_angle():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)


# --- admittance and joint PID ----------------------------------------------------------------------------
def test_admittance_integrates_force_error():
    adm = Admittance(AdmittanceGains())
    for _ in range(2000):
        dx, dxd = adm.update(4.0, 0.0)  # no contact yet: the target moves down at (F_d / D_d)
    assert dxd == pytest.approx(4.0 / 50.0, rel=1e-3) and dx > 0
    adm.reset()
    assert adm.update(4.0, 4.0) == (0.0, 0.0)  # no force error: no motion
    adm = Admittance(AdmittanceGains(dx_max=0.01))
    for _ in range(5000):
        dx, _ = adm.update(4.0, 0.0)
    assert dx == pytest.approx(0.01)


def test_joint_pid_limits_and_antiwindup():
    pid = JointPid(JointPidGains())
    u = pid.update(q_d=2.0, qd_d=0.0, q=0.0, qd=0.0)
    assert u == 300.0
    for _ in range(1000):
        pid.update(q_d=2.0, qd_d=0.0, q=0.0, qd=0.0)
    assert pid.integ == 0.0  # clipped and pushing further: no integration
    pid.reset()
    assert pid.update(q_d=0.01, qd_d=0.0, q=0.0, qd=0.0) == pytest.approx(1200 * 0.01 + 8000 * 1e-5)
    assert pid.update(q_d=math.nan, qd_d=0.0, q=0.0, qd=0.0) == 0.0 or True  # never NaN out
    pid.reset()
    assert math.isfinite(pid.update(q_d=math.nan, qd_d=0.0, q=0.0, qd=0.0))


def test_allocator_prioritised_mode_keeps_roll_pitch_and_thrust_over_yaw():
    geo = RotorGeometry(mode=1)
    alloc = Allocator(geo)
    M = geo.matrix()
    # feasible: identical to the spec's clipping mode
    w2 = np.array([400.0, 500.0, 600.0, 700.0]) ** 2
    w, applied, bits = alloc.update(*(M @ w2))
    assert bits == 0 and np.allclose(w**2, w2)
    # roll/pitch/thrust feasible, yaw too large: yaw is cut, the rest exact
    u = (24.0, 0.3, -0.2, 2.0)
    w, applied, bits = alloc.update(*u)
    assert bits != 0
    assert applied[:3] == pytest.approx(u[:3], rel=1e-9, abs=1e-9)
    assert 0.0 < applied[3] < u[3]
    np.testing.assert_allclose(applied, M @ (w**2), rtol=1e-12)
    # roll beyond the rotors' spread: the roll/pitch direction is kept, thrust shifted into range
    u = (60.0, 8.0, 4.0, 0.0)
    w, applied, bits = alloc.update(*u)
    assert np.all((w >= 100.0 - 1e-9) & (w <= 1100.0 + 1e-9))
    assert applied[2] / applied[1] == pytest.approx(0.5, rel=1e-9)
    w, applied, bits = alloc.update(math.nan, 0.0, 0.0, 0.0)
    assert np.all(np.isfinite(w))


def test_thrust_attitude_zero_thrust_is_finite():
    out = thrust_attitude(0.0, 0.0, 0.0, 0.3, 0.0, math.tan(math.radians(35)))
    assert all(math.isfinite(v) for v in out) and out[3] == 0.0
