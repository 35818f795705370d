"""protocol/frames.py: NWU/FLU <-> NED/FRD flips, Euler and quaternion helpers (spec 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import frames

D = np.diag([1.0, -1.0, -1.0])


def _rot_spec(phi: float, th: float, psi: float) -> np.ndarray:
    """The spec's printed R = Rz(psi) Ry(theta) Rx(phi)."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th), math.cos(psi), math.sin(psi)
    return np.array([
        [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
        [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
        [-st, ct * sf, ct * cf],
    ])  # fmt: skip


def _angles(n: int = 200, seed: int = 5):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi))


def test_vector_flip_is_an_involution_and_is_D():
    v = (1.5, -2.0, 3.25)
    assert frames.nwu_to_ned(v) == (1.5, 2.0, -3.25)
    assert frames.ned_to_nwu(frames.nwu_to_ned(v)) == v
    assert frames.frd_to_flu(frames.flu_to_frd(v)) == v
    np.testing.assert_array_equal(frames.flip_vec3(v), D @ np.array(v))


def test_euler_quaternion_round_trips():
    for e in _angles():
        q = frames.euler_to_quat(e)
        assert abs(sum(c * c for c in q) - 1.0) < 1e-14
        e2 = frames.quat_to_euler(q)
        assert abs(e2[0] - e[0]) < 1e-12 and abs(e2[1] - e[1]) < 1e-12
        assert abs(frames.wrap_pi(e2[2] - e[2])) < 1e-12
        assert frames.flip_quat(frames.flip_quat(q)) == q
        e3 = frames.flip_euler(frames.flip_euler(e))
        assert np.allclose(e3[:2], e[:2]) and abs(frames.wrap_pi(e3[2] - e[2])) < 1e-15


def test_quat_to_rot_is_the_spec_matrix():
    for e in _angles():
        R = np.array(frames.quat_to_rot(frames.euler_to_quat(e)))
        np.testing.assert_allclose(R, _rot_spec(*e), atol=1e-14)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)


def test_ned_attitude_is_D_R_D():
    """R_NED = D R D, and the flipped quaternion and Euler angles describe exactly that rotation."""
    for e in _angles():
        R = _rot_spec(*e)
        R_ned = D @ R @ D
        q_ned = frames.quat_nwu_to_ned(frames.euler_to_quat(e))
        np.testing.assert_allclose(np.array(frames.quat_to_rot(q_ned)), R_ned, atol=1e-14)
        np.testing.assert_allclose(_rot_spec(*frames.euler_nwu_to_ned(e)), R_ned, atol=1e-14)
        # a body vector maps the same way in both conventions
        v_b = np.array([0.3, -0.7, 1.1])
        np.testing.assert_allclose(D @ (R @ v_b), R_ned @ (D @ v_b), atol=1e-14)


def test_known_attitudes():
    # theta > 0 is nose down in NWU/FLU: the body x axis points below the horizon, thrust (+z_B) tilts to +x
    R = np.array(frames.quat_to_rot(frames.euler_to_quat((0.0, 0.2, 0.0))))
    assert R[2, 0] < 0.0  # nose (x_B) has negative world z
    assert R[0, 2] > 0.0  # thrust axis z_B has a +x_W component: accelerates north
    # phi > 0 tilts thrust towards -y (east): accelerates -y_W
    R = np.array(frames.quat_to_rot(frames.euler_to_quat((0.2, 0.0, 0.0))))
    assert R[1, 2] < 0.0
    # NED/FRD: pitch up is positive, so the nose-down NWU theta > 0 is theta_NED < 0: (phi, -theta, -psi)
    e_ned = frames.euler_nwu_to_ned((0.1, 0.2, 0.3))
    assert e_ned == pytest.approx((0.1, -0.2, -0.3))
    # yaw: psi_NWU = +90 deg (nose west) is psi_NED = -90 deg (west in NED)
    assert frames.euler_nwu_to_ned((0.0, 0.0, math.pi / 2))[2] == pytest.approx(-math.pi / 2)
    # level quaternion maps to level
    assert frames.quat_nwu_to_ned((1.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    # a nose-down NED attitude: the nose points down, i.e. +z_NED component of the body x axis
    Rn = np.array(frames.quat_to_rot(frames.quat_nwu_to_ned(frames.euler_to_quat((0.0, 0.2, 0.0)))))
    assert Rn[2, 0] > 0.0


def test_wrap_pi_range():
    for a in (-10.0, -math.pi, -1.0, 0.0, 1.0, math.pi, 3 * math.pi, 1e6):
        w = frames.wrap_pi(a)
        assert -math.pi < w <= math.pi
        assert abs(math.sin(w) - math.sin(a)) < 1e-9 and abs(math.cos(w) - math.cos(a)) < 1e-9
    assert frames.wrap_pi(-math.pi) == pytest.approx(math.pi)


def test_wrap_pi_array_is_wrap_pi_element_by_element():
    """The array form (log analysis) gives wrap_pi's bits for every element, in range or not."""
    import numpy as np

    rng = np.random.default_rng(7)
    a = np.concatenate([rng.uniform(-20.0, 20.0, 500), [math.pi, -math.pi, 0.0, 3 * math.pi, -3 * math.pi, 1e-300]])
    w = frames.wrap_pi_array(a)
    assert w.dtype == np.float64 and w.shape == a.shape
    assert all(w[i] == frames.wrap_pi(float(a[i])) for i in range(a.size))
