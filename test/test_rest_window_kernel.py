"""The rest hold's compiled window statistics and held-pose step, against numpy written from their docstrings."""

from __future__ import annotations

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.rest_window_kernel import move_hold, window_stats


def _reference(ps: np.ndarray, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    aligned = qs * np.where(qs @ qs[-1] < 0.0, -1.0, 1.0)[:, None]
    p_mean, q_mean = ps.mean(axis=0), quat.normalize(aligned.sum(axis=0))
    half = len(ps) // 2
    q_old, q_new = quat.normalize(aligned[:half].sum(axis=0)), quat.normalize(aligned[half:].sum(axis=0))
    spread_m = float(np.linalg.norm(ps - p_mean, axis=1).max())
    spread_rad = float(quat.distance(aligned, q_mean).max())
    drift_m = float(np.linalg.norm(ps[half:].mean(axis=0) - ps[:half].mean(axis=0)))
    return p_mean, q_mean, (spread_m, spread_rad, drift_m, float(quat.distance(q_new, q_old)))


@pytest.mark.parametrize("n", [2, 5, 51, 100])
def test_window_stats_equal_the_numpy_means_spreads_and_drifts(n: int):
    rng = np.random.default_rng(n)
    ps = 0.5 + 0.01 * rng.standard_normal((n, 3))
    qs = quat.mul(quat.exp(0.02 * rng.standard_normal((n, 3))), quat.exp(np.array([0.3, -0.2, 0.1])))
    qs *= np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]  # q and −q mixed in
    p_mean, q_mean = np.zeros(3), np.zeros(4)
    got = window_stats(ps, qs, p_mean, q_mean)
    ref_p, ref_q, ref = _reference(ps, qs)
    np.testing.assert_allclose(p_mean, ref_p, atol=1e-15)
    np.testing.assert_allclose(q_mean, ref_q, atol=1e-12)
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_move_hold_jumps_beyond_the_deadband_and_walks_inside_it():
    q0 = quat.exp(np.array([0.0, 0.0, 0.2]))
    hold_p, hold_q = np.array([0.5, 0.0, 0.1]), q0.copy()
    # beyond the position deadband: set to the mean
    assert move_hold(hold_p, hold_q, hold_p + np.array([0.003, 0, 0]), q0, 0.002, 0.01, 1e-5, 1e-4)
    np.testing.assert_allclose(hold_p, [0.503, 0.0, 0.1])
    # inside: moved by the step toward the mean, turned by the step toward it (a slerp), still unit
    mean_q = quat.mul(quat.exp(np.array([0.004, 0.0, 0.0])), q0)  # 8 mrad away (full angle)
    before_p, before_q = hold_p.copy(), hold_q.copy()
    assert not move_hold(hold_p, hold_q, before_p + np.array([0.001, 0, 0]), -mean_q, 0.002, 0.01, 1e-4, 1e-3)
    np.testing.assert_allclose(hold_p - before_p, [1e-4, 0.0, 0.0], atol=1e-15)
    assert float(quat.distance(hold_q, before_q)) == pytest.approx(1e-3, abs=1e-9)
    assert float(quat.distance(hold_q, mean_q)) == pytest.approx(0.008 - 1e-3, abs=1e-9)
    assert float(np.linalg.norm(hold_q)) == pytest.approx(1.0, abs=1e-15)
    # within one step: exactly on the mean
    assert not move_hold(hold_p, hold_q, hold_p + np.array([1e-5, 0, 0]), mean_q, 0.002, 0.01, 1e-4, 0.1)
    assert float(quat.distance(hold_q, mean_q)) < 1e-7
