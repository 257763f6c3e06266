"""Quaternion conventions of docs/design.md §1, checked against scipy and against calculus."""

import numpy as np
from scipy.spatial.transform import Rotation

from coupled_ds_ros.core import quaternion as quat

RNG = np.random.default_rng(7)


def test_product_and_matrix_agree_with_scipy_in_scalar_first_order():
    p, q = quat.random_uniform(50, RNG), quat.random_uniform(50, RNG)
    ref = (Rotation.from_quat(quat.to_xyzw(p)) * Rotation.from_quat(quat.to_xyzw(q))).as_matrix()
    np.testing.assert_allclose(quat.to_matrix(quat.mul(p, q)), ref, atol=1e-12)
    np.testing.assert_allclose(quat.to_matrix(p), Rotation.from_quat(quat.to_xyzw(p)).as_matrix(), atol=1e-12)
    v = RNG.normal(size=(50, 3))
    np.testing.assert_allclose(quat.rotate(p, v), np.einsum("nij,nj->ni", quat.to_matrix(p), v), atol=1e-12)


def test_log_is_half_angle_and_canonical_and_sign_invariant():
    q = quat.random_uniform(200, RNG)
    u = quat.log(q)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), quat.angle(q) / 2, atol=1e-12)
    np.testing.assert_allclose(quat.log(-q), u, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(quat.exp(u) * q, axis=1)), 1.0, atol=1e-12)
    # 2 log q is the rotation vector.
    np.testing.assert_allclose(2 * u, Rotation.from_quat(quat.to_xyzw(quat.canonical(q))).as_rotvec(), atol=1e-9)


def test_exp_and_log_are_smooth_at_identity():
    u = np.array([[1e-13, -2e-13, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(quat.log(quat.exp(u)), u, atol=1e-20)


def test_power_takes_the_short_way_even_for_negative_scalar_part():
    q = quat.exp(np.array([0.0, 0.0, 1.2]))  # 137.5° about z
    half = quat.power(-q, 0.5)
    assert np.isclose(quat.angle(half), quat.angle(q) / 2)
    np.testing.assert_allclose(quat.mul(half, half), q, atol=1e-12)


def test_distance_is_full_angle_and_sign_invariant():
    q1, q2 = quat.random_uniform(100, RNG), quat.random_uniform(100, RNG)
    d = quat.distance(q1, q2)
    np.testing.assert_allclose(d, quat.angle(quat.mul(quat.conj(q1), q2)), atol=1e-9)
    np.testing.assert_allclose(quat.distance(-q1, q2), d)
    assert np.all((d >= 0) & (d <= np.pi))


def test_exp_integration_of_constant_world_rate_is_exact():
    omega = np.array([0.3, -1.1, 0.7])
    q = q0 = quat.random_uniform(1, RNG)[0]
    for _ in range(100):
        q = quat.integrate(q, omega, 0.01)
    expected = quat.mul(quat.exp(0.5 * omega * 1.0), q0)  # q(t) = exp(½ ω t) ⊗ q0
    np.testing.assert_allclose(q, expected, atol=1e-12)


def test_world_angular_velocity_matches_finite_difference_of_integration():
    q0 = quat.random_uniform(1, RNG)[0]
    omega = np.array([0.5, 0.2, -0.4])
    dt = 1e-6
    qp, qm = quat.integrate(q0, omega, dt), quat.integrate(q0, -omega, dt)
    np.testing.assert_allclose(2 * quat.log(quat.mul(qp, quat.conj(qm))) / (2 * dt), omega, atol=1e-7)


def test_ros_order_conversion_round_trips():
    q = quat.random_uniform(5, RNG)
    xyzw = quat.to_xyzw(q)
    np.testing.assert_array_equal(xyzw[:, 3], q[:, 0])
    np.testing.assert_array_equal(quat.from_xyzw(xyzw), q)


def test_make_continuous_removes_sign_flips():
    q = quat.power(quat.exp(np.array([0.0, 1.0, 0.0])), np.linspace(0, 1, 20))
    flipped = q * np.where(np.arange(20) % 3 == 0, -1.0, 1.0)[:, None]
    fixed = quat.make_continuous(flipped)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=1) >= 0)


def test_normalize_refuses_zero_and_non_finite():
    for bad in ([0.0, 0, 0, 0], [np.nan, 0, 0, 1]):
        try:
            quat.normalize(np.array(bad))
        except ValueError:
            continue
        raise AssertionError(f"normalize accepted {bad}")
