"""The coupled DS (docs/design.md §2.5–2.7, §2.9 T3, T5): push-forward, feedforward, sign invariance,
convergence from anywhere, reproduction, synchronisation, speed limiting, 180° hysteresis."""

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import limit_twist
from coupled_ds_ros.tools.evaluation import (
    TOL_ORIENTATION_RAD,
    TOL_POSITION_M,
    converge_from,
    random_starts,
    reproduce,
    sample_at,
)

DELTA = 1e-6


def _poses(ds, n=30, seed=0):
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(ds.demo.x), n)
    x = ds.demo.x[idx] + rng.normal(scale=0.05, size=(n, 3))
    q = quat.random_uniform(n, rng)
    return x, q


def test_T3_pushforward_matches_mapped_finite_differences(default_ds):
    ds = default_ds
    x_b, q_b = _poses(ds)
    v_b, w_b = ds.twist(x_b, q_b)
    x, q = ds.to_latent(x_b, q_b)
    xd, omega = ds.latent_twist(x, q)
    # Move in A along the latent twist, map both ends through Φ1, difference in B.
    yp, qp = ds.phi1.forward(x + DELTA * xd, quat.integrate(q, omega, DELTA))
    ym, qm = ds.phi1.forward(x - DELTA * xd, quat.integrate(q, omega, -DELTA))
    np.testing.assert_allclose((yp - ym) / (2 * DELTA), v_b, atol=1e-7)
    np.testing.assert_allclose(2 * quat.log(quat.mul(qp, quat.conj(qm))) / (2 * DELTA), w_b, atol=1e-6)


def test_T5_feedforward_equals_the_seed_papers_literal_formula(default_ds):
    ds = default_ds
    x, q = _poses(ds, seed=1)
    x, q = ds.to_latent(x, q)
    xd = ds.latent_velocity(x)
    _, g2, _, J_w2 = ds.phi2.forward_with_jacobians(x)
    e = quat.mul(q, quat.conj(g2))
    ours = np.einsum("nij,nj->ni", quat.to_matrix(e), np.einsum("nij,nj->ni", J_w2, xd))
    # Seed eq. (5b): ω_r = −2 q ⊗ (∂ḡ2/∂x ẋ) ⊗ g2 ⊗ q̄, with ∂ḡ2/∂x ẋ by central differences.
    dg2bar = (quat.conj(ds.phi2.forward(x + DELTA * xd)[1]) - quat.conj(ds.phi2.forward(x - DELTA * xd)[1])) / (
        2 * DELTA
    )
    literal = -2 * quat.mul(quat.mul(quat.mul(q, dg2bar), g2), quat.conj(q))
    np.testing.assert_allclose(literal[:, 0], 0.0, atol=1e-7)
    np.testing.assert_allclose(literal[:, 1:], ours, atol=1e-6)


def test_compiled_evaluator_equals_numpy_path(default_ds):
    x, q = _poses(default_ds, 50, seed=2)
    v, w = default_ds.twist(x, q)
    ev = default_ds.evaluator()
    for i in range(len(x)):
        ev.reset()
        out = ev(x[i], q[i])
        np.testing.assert_allclose(out[:3], v[i], atol=1e-12)
        np.testing.assert_allclose(out[3:], w[i], atol=1e-12)


def test_twist_is_invariant_to_the_sign_of_the_quaternion(default_ds):
    x, q = _poses(default_ds, seed=3)
    v1, w1 = default_ds.twist(x, q)
    v2, w2 = default_ds.twist(x, -q)
    np.testing.assert_allclose(v1, v2, atol=1e-14)
    np.testing.assert_allclose(w1, w2, atol=1e-14)
    ev = default_ds.evaluator()
    a = ev(x[0], q[0]).copy()
    b = ev(x[0], -q[0]).copy()  # the evaluator's sign memory must not care either
    np.testing.assert_allclose(a, b, atol=1e-14)


def test_the_attractor_is_an_exact_equilibrium(default_ds):
    v, w = default_ds.twist(np.zeros((1, 3)), quat.IDENTITY[None])
    assert np.linalg.norm(v) < 1e-12 and np.linalg.norm(w) < 1e-7


def test_from_200_random_starts_every_rollout_converges_with_V_non_increasing(default_ds):
    x0, q0 = random_starts(default_ds, 200, np.random.default_rng(11), extent_factor=3.0)
    assert np.max(np.linalg.norm(x0, axis=1)) > 2.5 * np.linalg.norm(default_ds.demo.x[0])
    conv = converge_from(default_ds, x0, q0, dt_s=0.002)  # the robot's 500 Hz
    assert conv.n_converged == 200, f"{200 - conv.n_converged} starts did not converge"
    final = conv.rollout.x[:, -1]
    assert np.max(np.linalg.norm(final, axis=1)) <= TOL_POSITION_M
    assert np.max(quat.angle(conv.rollout.q[:, -1])) <= TOL_ORIENTATION_RAD
    assert conv.lyapunov_increase_max <= 1e-9, "‖Φ1⁻¹(x′)‖ increased along a rollout"


def test_reproduction_follows_the_demonstration_and_arrives_on_time(default_ds):
    rep = reproduce(default_ds)
    assert rep.position_max_m <= 0.01
    assert rep.orientation_max_rad <= np.deg2rad(3)
    assert abs(rep.time_to_1cm_s - rep.demo_time_to_1cm_s) <= 0.1 * rep.duration_s


def test_orientation_is_synchronised_with_position_along_the_whole_reproduction(default_ds):
    demo = default_ds.demo
    r = default_ds.rollout(demo.x[:1], demo.q[:1], demo.duration_s, 0.002)
    # At every state, compare with the demonstrated orientation at the nearest demonstrated position:
    # orientation must be a function of where the hand is, not only right at the end.
    d = np.linalg.norm(r.x[0][:, None, :] - demo.x[None, :, :], axis=2)
    nearest = np.argmin(d, axis=1)
    err = quat.distance(r.q[0], demo.q[nearest])
    assert np.max(err) <= np.deg2rad(3)
    _, q_at = sample_at(r, demo.t[: len(demo.t) // 2])
    assert np.max(quat.distance(q_at, demo.q[: len(demo.t) // 2])) <= np.deg2rad(3)


def test_a_twisted_start_on_the_path_resynchronises_while_moving(default_ds):
    demo = default_ds.demo
    i = 40
    q0 = quat.mul(quat.exp(np.array([0.0, 0.0, np.deg2rad(30) / 2])), demo.q[i])
    r = default_ds.rollout(demo.x[i : i + 1], q0[None], demo.duration_s, 0.002)
    d = np.linalg.norm(r.x[0][:, None, :] - demo.x[None, :, :], axis=2)
    err = quat.distance(r.q[0], demo.q[np.argmin(d, axis=1)])
    settle = int(2.0 / 0.002)  # the error angle decays at ½ γ2 |β| = 2 /s
    assert err[0] > np.deg2rad(25)
    assert np.max(err[settle:]) <= np.deg2rad(3)
    assert err[int(0.5 / 0.002)] < 0.5 * err[0]  # exp(−2 · 0.5 s) ≈ 0.37, plus the fit error


def test_speed_limit_scales_the_whole_twist_by_one_factor():
    twist = np.array([0.6, 0.0, 0.8, 0.0, 3.0, 0.0])
    limited, factor = limit_twist(twist, max_linear=0.5, max_angular=1.0)
    assert factor == pytest.approx(1.0 / 3.0)
    np.testing.assert_allclose(limited, twist * factor)
    assert np.linalg.norm(limited[3:]) == pytest.approx(1.0)
    same, one = limit_twist(twist * 0.01, 0.5, 1.0)
    assert one == 1.0 and np.allclose(same, twist * 0.01)


def test_rollout_speed_limit_keeps_speeds_bounded_and_still_converges(default_ds):
    x0, q0 = random_starts(default_ds, 12, np.random.default_rng(5))
    r = default_ds.rollout(x0, q0, 40.0, 0.01, 1e-3, 1e-2, max_linear_m_s=0.05, max_angular_rad_s=0.3)
    v = np.linalg.norm(np.diff(r.x, axis=1), axis=2) / 0.01
    assert np.max(v) <= 0.05 + 1e-9
    assert r.converged.all()


def test_hysteresis_holds_one_side_at_180_degrees_while_stateless_evaluation_flips(default_ds):
    ds = default_ds
    z = np.array([0.0, 0.0, 1.0])
    # At the attractor position the desired orientation is the identity: errors of 180° ± 1°.
    just_below = quat.exp((np.pi - np.deg2rad(1)) / 2 * z)
    just_above = quat.exp((np.pi + np.deg2rad(1)) / 2 * z)
    x = np.zeros(3)
    stateless = [ds.twist(x[None], q[None])[1][0, 2] for q in (just_below, just_above)]
    assert np.sign(stateless[0]) != np.sign(stateless[1])  # the canonical log is discontinuous at π
    ev = ds.evaluator()
    signs = {np.sign(ev(x, q)[5]) for q in [just_below, just_above] * 5}
    assert len(signs) == 1  # no chatter under noise across the 180° boundary
    far_past = quat.exp((np.pi + np.deg2rad(30)) / 2 * z)  # beyond δ: the short way wins again
    assert np.sign(ev(x, far_past)[5]) != signs.pop()


def test_a_fit_refused_by_the_rollout_check_is_refit_with_gentler_steps_before_it_is_refused(monkeypatch):
    """The fallback of CoupledDS.fit: β = 0.4, then μ = 0.6; only a fit whose check passes is returned,
    and the refusal names every attempt."""
    from coupled_ds_ros.core import coupled_ds as cds
    from coupled_ds_ros.core.default_demo import make_default_demonstration
    from coupled_ds_ros.core.demonstration import validate

    demo = validate(*make_default_demonstration())
    real = cds.check_rollouts
    seen = []

    def check(ds, n_starts=32, seed=0, passes=lambda fit: fit.margin < 0.9, **options):
        seen.append((ds.settings.fit.position_step_fraction, ds.settings.fit.margin))
        c = real(ds, 4, seed, **options)
        ok = passes(ds.settings.fit)
        return cds.RolloutCheck(c.n_starts, c.max_linear_m_s, c.linear_limit_m_s if ok else 0.0,
                                c.max_angular_rad_s, c.angular_limit_rad_s, c.max_turn_excess_rad,
                                c.worst_turn_start)  # fmt: skip

    monkeypatch.setattr(cds, "check_rollouts", check)
    ds = cds.CoupledDS.fit(demo, cds.DSSettings(check_starts=4))
    assert seen == [(0.5, 0.9), (0.4, 0.9), (0.5, 0.6)]
    assert (ds.settings.fit.position_step_fraction, ds.settings.fit.margin) == (0.5, 0.6) and ds.rollout_check.ok
    seen.clear()
    monkeypatch.setattr(cds, "check_rollouts",
                        lambda ds, n, seed=0, **options: check(ds, n, seed, passes=lambda f: False, **options))
    with pytest.raises(cds.UnsafeModelError, match=r"^fit refused: rollouts .*; refit with β = 0.4: rollouts .*; "
                                                   r"refit with μ = 0.6: rollouts "):  # fmt: skip
        cds.CoupledDS.fit(demo, cds.DSSettings(check_starts=4))
    assert len(seen) == 3
    seen.clear()  # settings already as gentle as a fallback: no refit with the same settings
    with pytest.raises(cds.UnsafeModelError):
        cds.CoupledDS.fit(demo, cds.DSSettings(check_starts=4,
                                               fit=cds.FitSettings(position_step_fraction=0.3, margin=0.5)))
    assert seen == [(0.3, 0.5)]
