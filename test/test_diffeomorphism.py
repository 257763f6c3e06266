"""The pose diffeomorphism (docs/design.md §2.3, §2.9 T1, T2, T4): Jacobians by finite differences, exact
inverse, orientation-preserving, invertibility margin, exact anchoring."""

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.diffeomorphism import (
    RHO_V_BOUND,
    ROTATION,
    TRANSLATION,
    FitSettings,
    PoseDiffeomorphism,
    fit_pose_diffeomorphism,
)

DELTA = 1e-6


@pytest.fixture(scope="module")
def phi():
    """A fitted Φ from a straight line with a slerp onto a curved, twisting path."""
    s = np.linspace(1, 0, 150)
    x1 = np.array([0.3, -0.2, 0.15])
    A = s[:, None] * x1
    qA = quat.power(quat.exp(np.array([0.3, 0.5, -0.2])), s)
    B = A + np.sin(np.pi * s)[:, None] * np.array([0.0, 0.08, 0.05])
    qB = quat.mul(quat.exp(np.sin(np.pi * s)[:, None] * np.array([0.2, 0.0, 0.1])), qA)
    phi, report = fit_pose_diffeomorphism(A, qA, B, qB, FitSettings(iterations=80))
    return phi, report, (A, qA, B, qB)


def _points(n=40, scale=0.3, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * scale, rng.normal(size=(n, 3))


def test_fit_matches_the_targets(phi):
    phi, report, (A, qA, B, qB) = phi
    y, q = phi.forward(A, qA)
    assert np.max(np.linalg.norm(y - B, axis=1)) == pytest.approx(report.max_position_error_m)
    assert report.max_position_error_m < 2e-3
    assert report.max_orientation_error_rad < 0.02
    assert np.max(quat.distance(q, qB)) < 0.02


def test_T1_position_jacobian_matches_central_differences(phi):
    phi = phi[0]
    x, v = _points()
    _, _, J_h, _ = phi.forward_with_jacobians(x)
    fd = (phi.forward(x + DELTA * v)[0] - phi.forward(x - DELTA * v)[0]) / (2 * DELTA)
    np.testing.assert_allclose(fd, np.einsum("nij,nj->ni", J_h, v), atol=1e-7)


def test_T2_angular_jacobian_matches_central_differences_in_world_frame(phi):
    phi = phi[0]
    x, v = _points(seed=1)
    _, _, _, J_w = phi.forward_with_jacobians(x)
    gp, gm = phi.forward(x + DELTA * v)[1], phi.forward(x - DELTA * v)[1]
    fd = 2 * quat.log(quat.mul(gp, quat.conj(gm))) / (2 * DELTA)
    np.testing.assert_allclose(fd, np.einsum("nij,nj->ni", J_w, v), atol=1e-7)


def test_T4_inverse_round_trips_poses_to_machine_precision(phi):
    phi = phi[0]
    x, _ = _points(200, scale=0.5, seed=2)
    q = quat.random_uniform(200, np.random.default_rng(3))
    y, qy = phi.forward(x, q)
    x_back, q_back = phi.inverse(y, qy)
    assert np.max(np.abs(x_back - x)) < 1e-12
    assert np.max(np.abs(np.abs(np.sum(q_back * q, axis=1)) - 1)) < 1e-12  # (x, ±q)
    y_again, _ = phi.forward(phi.inverse(x)[0])
    assert np.max(np.abs(y_again - x)) < 1e-12


def test_T4_jacobian_determinant_is_positive_on_a_grid(phi):
    phi = phi[0]
    g = np.linspace(-0.6, 0.6, 13)
    grid = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3)
    _, _, J_h, _ = phi.forward_with_jacobians(grid)
    assert np.min(np.linalg.det(J_h)) > 0


def test_every_fitted_translation_respects_the_invertibility_margin(phi):
    phi = phi[0]
    t = phi.kind == TRANSLATION
    assert np.all(phi.width[t] * np.linalg.norm(phi.vector[t], axis=1) < 0.9 * RHO_V_BOUND + 1e-12)
    assert phi.invertibility_margin() < 1.0


def test_anchoring_makes_the_attractor_exact(phi):
    phi = phi[0]
    h0, g0 = phi.forward(np.zeros((1, 3)))
    assert np.max(np.abs(h0)) < 1e-15
    assert quat.angle(g0[0]) < 1e-7


def test_anchoring_makes_the_start_pose_exact(phi):
    phi, _, (A, qA, B, qB) = phi
    y, q = phi.forward(A[:1], qA[:1])
    assert np.linalg.norm(y[0] - B[0]) < 1e-6
    assert quat.distance(q[0], qB[0]) < 1e-4


def test_anchoring_is_exact_at_the_start_when_the_start_is_near_the_goal():
    """A loop that starts at 0.25 L from its goal (like LASA BendedLine): the origin anchor overlaps
    the start anchor. Before they were solved together the origin step moved the start 1.8 % of L
    off its target (BendedLine: 0.7 mm, Φ1⁻¹(B_1) 7.9 mm from A_1, reproduction 53 % off)."""
    s = np.linspace(1, 0, 120)
    x1 = np.array([-0.01, -0.002, 0.0])
    A = s[:, None] * x1
    t = 1 - s
    B = np.column_stack([x1[0] * s - 0.03 * np.sin(np.pi * t),
                         x1[1] * s + 0.008 * np.sin(np.pi * t) + 0.006 * np.sin(np.pi * t) ** 2, 0 * s])  # fmt: skip
    qA = quat.power(quat.exp(np.array([0.1, 0.2, 0.3])), s)
    qB = quat.mul(quat.exp(np.sin(np.pi * s)[:, None] * np.array([0.2, 0.0, 0.1])), qA)
    phi, _ = fit_pose_diffeomorphism(A, qA, B, qB, FitSettings(iterations=40))
    L = np.max(np.linalg.norm(B, axis=1))
    y, q = phi.forward(A[:1], qA[:1])
    assert np.linalg.norm(y[0] - B[0]) < 1e-12 * L
    assert quat.distance(q[0], qB[0]) < 1e-7  # arccos resolution
    assert np.linalg.norm(phi.inverse(B[:1])[0][0] - A[0]) < 1e-10 * L  # the rollout starts on A
    h0, g0 = phi.forward(np.zeros((1, 3)))
    assert np.max(np.abs(h0)) < 1e-15 and quat.angle(g0[0]) < 1e-7
    assert phi.invertibility_margin() < 1.0
    x = A[:1] + np.random.default_rng(4).normal(size=(20, 3)) * 0.2 * L  # Jacobian near the anchors
    v = np.random.default_rng(5).normal(size=(20, 3))
    d = 1e-7 * L
    fd = (phi.forward(x + d * v)[0] - phi.forward(x - d * v)[0]) / (2 * d)
    np.testing.assert_allclose(fd, np.einsum("nij,nj->ni", phi.forward_with_jacobians(x)[2], v), atol=1e-6)


def test_rotation_only_fit_leaves_positions_untouched():
    s = np.linspace(1, 0, 60)
    x = s[:, None] * np.array([0.2, 0.1, 0.0])
    q_target = quat.power(quat.exp(np.array([0.0, 0.0, 0.7])), s)
    phi, report = fit_pose_diffeomorphism(x, np.tile(quat.IDENTITY, (60, 1)), x, q_target, translate=False)
    assert np.all(phi.kind == ROTATION)
    np.testing.assert_array_equal(phi.forward(x)[0], x)
    assert report.max_orientation_error_rad < 0.01


def test_inverse_converges_for_a_step_at_the_invertibility_bound():
    v = np.array([0.1, 0.0, 0.0])
    rho = 0.999 * RHO_V_BOUND / np.linalg.norm(v)
    phi = PoseDiffeomorphism(np.array([TRANSLATION]), np.zeros((1, 3)), v[None], np.array([rho]))
    x = np.column_stack([np.linspace(-0.3, 0.3, 2001), np.zeros(2001), np.zeros(2001)])
    y, _ = phi.forward(x)
    assert np.all(np.diff(y[:, 0]) > 0)  # still monotone: a diffeomorphism
    np.testing.assert_allclose(phi.inverse(y)[0], x, atol=1e-12)


def test_invalid_step_tables_and_settings_are_refused():
    with pytest.raises(ValueError, match="inconsistent"):
        PoseDiffeomorphism(np.zeros(2, dtype=int), np.zeros((1, 3)), np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="non-finite"):
        PoseDiffeomorphism(np.zeros(1, dtype=int), np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros(1))
    with pytest.raises(ValueError, match="margin"):
        FitSettings(margin=1.2)
