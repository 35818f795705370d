"""The composed tick equals the individual laws composed by hand in the spec's order (section 10)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.control import layout as L  # noqa: N812
from flightstack.control.admittance import Admittance
from flightstack.control.allocator import Allocator
from flightstack.control.attitude import attitude_torques, wrap_angle
from flightstack.control.controller import Controller
from flightstack.control.dob import DisturbanceObserver, DobGains, known_terms
from flightstack.control.ik import InverseKinematics
from flightstack.control.joint_pid import JointPid
from flightstack.control.ntsm import NtsmAxis
from flightstack.control.position import CommandFilter, thrust_attitude
from flightstack.control.types import ArmMode, Setpoint
from flightstack.estimator import Measurement
from flightstack.params import ParamStore


class ByHand:
    """The laws' classes, wired in the order of spec section 10."""

    def __init__(self, gains):
        self.g = gains
        m = gains.model
        self.ntsm = [NtsmAxis(n) for n in gains.ntsm]
        self.dob = [DisturbanceObserver(DobGains(gains.dob.K[i], gains.axis_mass(i), gains.Ts)) for i in range(6)]
        self.filt = [CommandFilter(gains.cmd_filter), CommandFilter(gains.cmd_filter)]
        self.alloc = Allocator(gains.rotors)
        self.adm = Admittance(gains.admittance)
        self.ik = InverseKinematics(gains.ik)
        self.pid = [JointPid(gains.pid), JointPid(gains.pid)]
        self.m = m

    def tick(self, sp: Setpoint, me: Measurement):
        g, m = self.g, self.m
        pos, vel, eul, eud = me.pos_w_m, me.vel_w_m_s, me.euler_rad, me.euler_rate_rad_s
        yd = (*vel, *eud)
        dh = [self.dob[i].update(yd[i]) for i in range(6)]
        dc = [dh[i] if g.dob.enabled(i) else 0.0 for i in range(6)]
        U = []
        for i in range(3):
            _, nu = self.ntsm[i].update(sp.pos_w_m[i] - pos[i], sp.vel_w_m_s[i] - vel[i])
            U.append(
                m.mass_kg * (sp.acc_w_m_s2[i] + nu + (m.g_m_s2 if i == 2 else 0.0))
                + m.drag_lin_n_s_m[i] * vel[i]
                - dc[i]
            )
        tan_t = math.tan(math.radians(g.position.tilt_max_deg))
        _, _, _, u1, phi_d, th_d, _ = thrust_attitude(*U, eul[2], g.position.uz_min_frac * m.mass_kg * m.g_m_s2, tan_t)
        phc, phcd, phcdd = self.filt[0].update(phi_d)
        thc, thcd, thcdd = self.filt[1].update(th_d)
        _, nu3 = self.ntsm[3].update(phc - eul[0], phcd - eud[0])
        _, nu4 = self.ntsm[4].update(thc - eul[1], thcd - eud[1])
        _, nu5 = self.ntsm[5].update(wrap_angle(sp.yaw_rad - eul[2]), sp.yaw_rate_rad_s - eud[2])
        Ix, Iy, Iz = m.inertia_kg_m2
        u2, u3, u4 = attitude_torques(Ix, Iy, Iz, *m.drag_rot_n_m_s, *eud, phcdd + nu3, thcdd + nu4, nu5, *dc[3:])
        w, applied, _ = self.alloc.update(u1, u2, u3, u4)
        ph, th, ps = eul
        F = applied[0]
        uin = (
            F * (math.cos(ps) * math.sin(th) * math.cos(ph) + math.sin(ps) * math.sin(ph)),
            F * (math.sin(ps) * math.sin(th) * math.cos(ph) - math.cos(ps) * math.sin(ph)),
            F * math.cos(th) * math.cos(ph),
            *applied[1:],
        )
        gn = known_terms(m.mass_kg, Ix, Iy, Iz, *m.drag_lin_n_s_m, *m.drag_rot_n_m_s, m.g_m_s2, *vel, *eud)
        for i in range(6):
            self.dob[i].feed(uin[i], gn[i])
        dx, dxd = self.adm.update(sp.force_target_n, me.force_n)
        q1, q2, q1d, q2d, _ = self.ik.update(sp.tip_target_a_m[0] + dx, sp.tip_target_a_m[1], dxd, 0.0)
        qdd = [self.pid[j].update((q1, q2)[j], (q1d, q2d)[j], me.q_rad[j], me.qd_rad_s[j]) for j in range(2)]
        return w, qdd, dh, applied


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_tick_equals_the_laws_composed_by_hand(seed):
    rng = np.random.default_rng(seed)
    p = ParamStore()
    p.set("DOB_EN", int(rng.integers(0, 64)))
    ctl = Controller(p)
    ref = ByHand(ctl.gains)
    for k in range(5):
        me = Measurement.from_fields(
            k * 1000,
            tuple(rng.normal(0, 0.5, 3)),
            tuple(rng.normal(0, 0.3, 3)),
            tuple(rng.normal(0, 0.1, 3)),
            tuple(rng.normal(0, 0.2, 3)),
            tuple(rng.normal(0, 0.5, 2)),
            tuple(rng.normal(0, 0.5, 2)),
            float(rng.uniform(0, 6)),
        )
        sp = Setpoint(
            pos_w_m=tuple(rng.normal(0, 0.5, 3)),
            vel_w_m_s=tuple(rng.normal(0, 0.3, 3)),
            acc_w_m_s2=tuple(rng.normal(0, 0.3, 3)),
            yaw_rad=float(rng.normal(0, 3)),
            force_target_n=4.0,
            arm_mode=ArmMode.CONTACT,
            tip_target_a_m=(0.25, 0.02),
        )
        out = ctl.update(sp, me)
        w, qdd, dh, applied = ref.tick(sp, me)
        np.testing.assert_allclose(out.rotor_omega_cmd_rad_s, w, rtol=1e-12)
        np.testing.assert_allclose(out.joint_qdd_cmd_rad_s2, qdd, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.vec[L.O_DHAT : L.O_DHAT + 6], dh, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.wrench_applied, applied, rtol=1e-12, atol=1e-12)


def test_controller_never_latches_a_non_finite_state():
    """Even fed a non-finite measurement directly (the scheduler never does), the next good tick is clean."""
    ctl = Controller(ParamStore())
    good = Measurement.from_fields(0, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    bad = Measurement.from_fields(1000, (0.0, 1.0, 0.0), (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    sp = Setpoint(pos_w_m=(0.0, 1.0, 0.0))
    ctl.update(sp, good)
    out = ctl.update(sp, bad)
    assert np.all(np.isfinite(out.rotor_omega_cmd_rad_s))  # the allocator clips NaN to w_min
    assert out.saturation_bits >> L.SAT_STATE_RESET & 1
    assert np.all(np.isfinite(ctl.state_vector))
    out = ctl.update(sp, good)
    assert np.all(np.isfinite(out.vec))
