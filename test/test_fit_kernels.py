"""The compiled fit (core/greedy_fit_kernel.py) and the compiled rollout check (_kernels.rollout_peaks), checked
against the numpy paths they replace (scipy's bounded Brent, the numpy greedy loop, a stored rollout and its
differences), against finite differences, and for determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from coupled_ds_ros.core import _kernels, greedy_fit_kernel
from coupled_ds_ros.core import coupled_ds as cds
from coupled_ds_ros.core import diffeomorphism as dm
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings, check_rollouts, latent_trajectories
from coupled_ds_ros.core.default_demo import make_default_demonstration
from coupled_ds_ros.core.demonstration import to_grasp_frame, validate
from coupled_ds_ros.core.diffeomorphism import FitSettings

pytestmark = pytest.mark.skipif(not greedy_fit_kernel.HAVE_KERNEL, reason="numba is not installed")


@pytest.fixture(scope="module")
def problem():
    """Φ1's fitting problem for the default demonstration, in units of its extent L."""
    demo_b = to_grasp_frame(validate(*make_default_demonstration()), 200)
    a_x, a_q, d_q = latent_trajectories(demo_b)
    L = float(np.max(np.linalg.norm(np.vstack([a_x, demo_b.x]), axis=1)))
    return a_x / L, demo_b.x / L, quat.normalize(a_q), quat.normalize(demo_b.q), d_q


def test_pairwise_sum_rounds_as_numpy_sums():
    rng = np.random.default_rng(0)
    for n in [*range(1, 300), 511, 1000, 4999]:  # one block, one split, the explicit stack
        a = rng.random(n) * 10.0 ** rng.uniform(-6, 6, n)
        assert greedy_fit_kernel.pairwise_sum(a, 0, n) == np.sum(a), n


@pytest.mark.parametrize("mode", [0, 1])
def test_the_width_search_finds_scipys_bounded_minimum(problem, mode):
    z, y_t, a_q, b_q, _ = problem
    k = 60  # a step in the middle of the path
    if mode == 0:
        vec, cur, tgt = 0.5 * (y_t[k] - z[k]), z, y_t
        base = np.linalg.norm(y_t - z, axis=1)

        def cost(width):
            return float(np.mean(np.linalg.norm(tgt - (cur + np.exp(-width * width * d2)[:, None] * vec), axis=1)))
    else:
        vec, cur, tgt = 0.9 * quat.log(quat.mul(b_q[k], quat.conj(a_q[k]))), a_q, b_q
        base = quat.distance(tgt, cur)

        def cost(width):
            turned = quat.mul(quat.exp(np.exp(-width * width * d2)[:, None] * vec), cur)
            return float(np.mean(quat.distance(tgt, turned)))
    d2 = np.sum((z - z[k]) ** 2, axis=1)
    low, high = 0.25, 30.0
    ref = minimize_scalar(cost, bounds=(low, high), method="bounded", options={"xatol": 1e-3 * high}).x
    ref = min([ref, low, high], key=lambda w: (cost(w), w != ref))
    got = greedy_fit_kernel.brent_bounded(mode, low, high, 1e-3 * high, d2, np.ascontiguousarray(vec),
                                          np.ascontiguousarray(cur), np.ascontiguousarray(tgt), base,
                                          np.empty(len(d2)), np.empty(4))  # fmt: skip
    assert got == pytest.approx(ref, rel=1e-9, abs=1e-12)
    assert greedy_fit_kernel.brent_bounded(mode, high, high, 1e-3, d2, vec, cur, tgt, base, np.empty(len(d2)),
                                           np.empty(4)) == high  # an empty interval: its upper end


@pytest.mark.parametrize("translate", [True, False])
def test_the_compiled_greedy_fit_takes_the_numpy_loops_steps(problem, translate):
    z, y_t, a_q, b_q, d_q = problem
    s = FitSettings(iterations=30)
    args = (z, y_t, a_q, b_q, s, True) if translate else (z, z, d_q, a_q, s, False)
    ref = dm._greedy_numpy(*args)
    got = dm._greedy_compiled(*args)
    np.testing.assert_array_equal(got[0], ref[0])  # the same kinds, in the same order
    for a, b in (got[1], ref[1]), (got[2], ref[2]), (got[4], ref[4]):  # centres, vectors, history
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)
    # Widths: a Brent search whose cost is flat to rounding may stop elsewhere within its tolerance 1e-3 ρ_max.
    np.testing.assert_allclose(got[3], ref[3], rtol=1e-6)
    assert got[5] == ref[5]
    if not translate:
        assert not np.any(got[0] == dm.TRANSLATION)


def test_the_fit_is_deterministic():
    demo = validate(*make_default_demonstration())
    a, b = (CoupledDS.fit(demo, DSSettings(check_starts=4)) for _ in range(2))
    for p, q in ((a.phi1, b.phi1), (a.phi2, b.phi2)):
        for field in ("kind", "center", "vector", "width"):
            np.testing.assert_array_equal(getattr(p, field), getattr(q, field))
    assert a.rollout_check == b.rollout_check


def _random_points(n, scale, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(scale=scale, size=(n, 3)), quat.normalize(rng.normal(size=(n, 4)))


def test_the_compiled_pose_forward_equals_the_numpy_forward(default_ds):
    for phi in (default_ds.phi1, default_ds.phi2):
        for scale in (0.02, 0.2, 2.0):  # near the demonstration, around it, far (most steps skipped)
            x, q = _random_points(300, scale, 3)
            y_ref, g_ref = phi.forward(x, q)
            y, g = dm._forward_fast(phi, x, q)
            np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-15)
            np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-15)


def test_the_compiled_jacobians_match_central_differences_of_the_compiled_forward(default_ds):
    phi = default_ds.phi1
    x, _ = _random_points(60, 0.1, 4)
    v = np.random.default_rng(5).normal(size=(60, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    delta = 1e-6
    ident = np.tile(quat.IDENTITY, (len(x), 1))
    (yp, gp), (ym, gm) = dm._forward_fast(phi, x + delta * v, ident), dm._forward_fast(phi, x - delta * v, ident)
    y, g, J_h, J_w = np.empty(3), np.empty(4), np.empty((3, 3)), np.empty((3, 3))
    for i in range(len(x)):
        _kernels.forward_jacobians(phi.kind, phi.center, phi.vector, phi.width, x[i], y, g, J_h, J_w)
        np.testing.assert_allclose(J_h @ v[i], (yp[i] - ym[i]) / (2 * delta), atol=1e-6)
        np.testing.assert_allclose(J_w @ v[i], 2 * quat.log(quat.mul(gp[i], quat.conj(gm[i]))) / (2 * delta), atol=1e-6)


def test_the_warm_started_inverse_finds_the_cold_inverse_and_round_trips(default_ds):
    phi = default_ds.phi1
    x_b, _ = _random_points(200, 0.1, 6)
    roots = np.full(phi.n_steps, -1.0)
    cold, warm, x = np.empty(3), np.empty(3), np.empty(3)
    for i in range(len(x_b)):  # a walk: each point starts Newton from the previous point's roots
        _kernels.inverse_position(phi.kind, phi.center, phi.vector, phi.width, x_b[i], cold, 1e-14, 60)
        _kernels.inverse_position_from(phi.kind, phi.center, phi.vector, phi.width, x_b[i], warm, 1e-14, 60, roots)
        np.testing.assert_allclose(warm, cold, rtol=0, atol=1e-12)
        x[:] = warm
        np.testing.assert_allclose(phi.forward(x[None])[0][0], x_b[i], rtol=0, atol=1e-12)


def _check_from_stored_rollout(ds, n_starts, seed=0):
    """The rollout check's measurements as they were computed before: a stored rollout and its differences."""
    demo = ds.demo
    rng = np.random.default_rng(seed)
    L = float(np.max(np.linalg.norm(demo.x, axis=1)))
    u = rng.normal(size=(n_starts, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x0 = np.vstack([demo.x[:1], u * (cds.CHECK_EXTENT_FACTOR * L * rng.random(n_starts) ** (1.0 / 3.0))[:, None]])
    q0 = np.vstack([demo.q[:1], quat.random_uniform(n_starts, rng)])
    T = demo.duration_s
    dt = T / 300.0
    r = ds.rollout(x0, q0, 4.0 * T, dt, tol_position_m=1e-4 * L, tol_orientation_rad=1e-3)
    v = np.linalg.norm(np.diff(r.x, axis=1), axis=2) / dt
    w = quat.distance(r.q[:, 1:], r.q[:, :-1]) / dt
    return v.max(), w.max(), np.sum(w, axis=1) * dt


def test_the_rollout_check_measures_what_the_stored_rollout_gives(default_ds):
    v, w, turned = _check_from_stored_rollout(default_ds, 12)
    c = check_rollouts(default_ds, 12)
    assert c.complete and c.ok and c.n_starts == c.n_measured == 13
    assert c.max_linear_m_s == pytest.approx(v, rel=1e-12)
    assert c.max_angular_rad_s == pytest.approx(w, rel=1e-12)
    assert check_rollouts(default_ds, 12, stop_at_failure=True) == c  # a passing check is never stopped
    # The turned angles, start by start, through the kernel's own output.
    args = _check_args(default_ds, 12)
    out = [np.zeros(13) for _ in range(3)] + [np.empty(13, dtype=np.int64)]
    assert _kernels.rollout_peaks(*args, np.inf, np.inf, np.full(13, np.inf), False, *out) == 13
    np.testing.assert_allclose(out[2], turned, rtol=1e-12, atol=1e-12)


def _check_args(ds, n_starts, seed=0):
    demo = ds.demo
    rng = np.random.default_rng(seed)
    L = float(np.max(np.linalg.norm(demo.x, axis=1)))
    u = rng.normal(size=(n_starts, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x0 = np.vstack([demo.x[:1], u * (cds.CHECK_EXTENT_FACTOR * L * rng.random(n_starts) ** (1.0 / 3.0))[:, None]])
    q0 = quat.normalize(np.vstack([demo.q[:1], quat.random_uniform(n_starts, rng)]))
    T = demo.duration_s
    return (np.ascontiguousarray(x0), np.ascontiguousarray(q0), T / 300.0, 1200, 1e-4 * L, 1e-3,
            *ds._kernel_args(), float(ds.settings.hysteresis))  # fmt: skip


def test_a_check_stopped_at_the_first_failure_refuses_with_lower_bounds_of_the_peaks(default_ds):
    fast = dataclasses.replace(default_ds, v_lat=default_ds.v_lat * 20.0)
    full = check_rollouts(fast, 8)
    stopped = check_rollouts(fast, 8, stop_at_failure=True)
    assert not full.ok and not stopped.ok and full.complete and not stopped.complete
    assert 1 <= stopped.n_measured < full.n_starts == stopped.n_starts
    assert stopped.max_linear_m_s > stopped.linear_limit_m_s  # it stopped where a bound was exceeded
    assert stopped.max_linear_m_s <= full.max_linear_m_s and stopped.max_angular_rad_s <= full.max_angular_rad_s
    assert f"in start {stopped.n_measured} of 9" in stopped.describe()
