"""DsController's compiled tick (core/ds_step_kernel.py) gives the twist, relative pose and state of its numpy
path (frames.pose_in_grasp_frame, the evaluator, limit_twist, twist_to_base) to 1e-12, over sequences that
use the stand-off, the target feedforward and its limit, the speed limit, the 180° error-sign memory of the
evaluator, convergence and a non-finite input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.core import ds_step_kernel
from coupled_ds_ros.core import quaternion as quat

pytestmark = pytest.mark.skipif(not ds_step_kernel.HAVE_KERNEL, reason="numba is not installed")
BASE = "base_link"


def _pair(ds, **config) -> tuple[DsController, DsController]:
    cfg = dataclasses.replace(DsConfig(), **config)
    numpy_path, compiled = DsController(ds, cfg), DsController(ds, cfg)
    numpy_path.compiled = False
    assert compiled.compiled
    return numpy_path, compiled


def _feed(pair, t, p_G, q_G, v_G, w_G, p_E, q_E):
    for c in pair:
        c.on_target(t, BASE, p_G, q_G)
        c.on_target_twist(t, BASE, v_G, w_G)
        c.on_ee_pose(t, BASE, p_E, q_E)
    a, b = (c.step(t) for c in pair)
    assert a.state == b.state and a.reason == b.reason
    np.testing.assert_allclose(b.twist_base, a.twist_base, rtol=0, atol=1e-12)
    if pair[0].last_relative_pose is not None:
        for x, y in zip(pair[0].last_relative_pose, pair[1].last_relative_pose, strict=True):
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-12)
    return a


@pytest.mark.parametrize("config", [{}, {"standoff_m": 0.0}, {"use_target_twist": False},
                                    {"max_linear_speed_m_s": 0.02, "max_angular_speed_rad_s": 0.1,
                                     "max_feedforward_linear_m_s": 0.01, "max_feedforward_angular_rad_s": 0.05}])
def test_random_sequences_agree(default_ds, config):
    rng = np.random.default_rng(7)
    pair = _pair(default_ds, **config)
    states, limited = set(), 0
    t = 100.0
    p_G, q_G = np.array([0.5, 0.1, 0.2]), quat.normalize(np.array([0.1, 0.9, 0.2, 0.1]))
    for i in range(400):
        t += 0.002
        v_G = rng.normal(scale=0.05, size=3) if i % 100 < 50 else np.zeros(3)  # moving, then at rest
        w_G = rng.normal(scale=0.2, size=3) if i % 100 < 50 else np.zeros(3)
        p_G = p_G + v_G * 0.002
        p_E = p_G + rng.normal(scale=0.1 if i % 7 else 1e-4, size=3)
        q_E = quat.mul(quat.exp(rng.normal(scale=0.5 if i % 7 else 1e-4, size=3)), q_G)
        out = _feed(pair, t, p_G, q_G, v_G, w_G, p_E, q_E)
        states.add(out.state.value)
        limited += float(np.linalg.norm(out.twist_base[:3])) >= 0.02 - 1e-9
    assert "TRACKING" in states
    if "max_linear_speed_m_s" in config:
        assert limited > 50


def test_the_180_degree_side_memory_and_convergence_agree(default_ds):
    pair = _pair(default_ds, standoff_m=0.0)
    p_G, q_G = np.array([0.4, 0.0, 0.3]), quat.IDENTITY.copy()
    states = set()
    for i, angle in enumerate(np.linspace(np.pi - 0.2, np.pi + 0.2, 81)):  # through 180° about z, and back
        q_E = quat.exp(np.array([0.0, 0.0, angle / 2.0]))
        states.add(_feed(pair, 10.0 + i * 0.002, p_G, q_G, np.zeros(3), np.zeros(3), p_G + 0.01, q_E).state.value)
    for i in range(5):  # at the grasp pose
        states.add(_feed(pair, 11.0 + i * 0.002, p_G, q_G, np.zeros(3), np.zeros(3), p_G, q_G).state.value)
    assert "CONVERGED" in states
    np.testing.assert_array_equal(pair[1].evaluator.error_prev, pair[0].evaluator.error_prev)


def test_a_non_finite_ds_twist_is_a_fault_either_way(default_ds):
    pair = _pair(default_ds)
    p_G, q_G = np.array([0.4, 0.0, 0.3]), quat.IDENTITY.copy()
    bad = np.array([np.inf, 0.0, 0.0])  # accepted as a finite-checked twist? no: refused on arrival
    for c in pair:
        assert c.on_target_twist(1.0, BASE, bad, np.zeros(3)) == "non-finite"
    for c in pair:  # a pose whose DS twist overflows: positions far beyond any demonstration
        c._ee = (np.array([1e308, 1e308, 1e308]), q_G)
    out = _feed(pair, 1.0, p_G, q_G, np.zeros(3), np.zeros(3), np.array([1e308, 1e308, 1e308]), q_G)
    assert out.state.value == "FAULT"


def test_the_evaluators_public_kernel_state_gives_its_own_twist_and_side_memory_bit_for_bit(default_ds):
    from coupled_ds_ros.core import _kernels

    called, driven = default_ds.evaluator(), default_ds.evaluator()
    x = np.zeros(3)
    for angle in np.linspace(np.pi - 0.2, np.pi + 0.2, 41):  # through the 180° flip, where the memory matters
        q = quat.exp(np.array([0.0, 0.0, angle / 2.0]))
        x[:] = (0.05, 0.02, -0.01)
        twist = called(x, q).copy()
        _kernels.ds_twist(x, q, *driven.kernel_args, driven.hysteresis_now, driven.error_prev, driven.twist_out,
                          driven.error_out, driven.latent_position)  # fmt: skip
        driven.commit()
        np.testing.assert_array_equal(driven.twist_out, twist)
        np.testing.assert_array_equal(driven.error_prev, called.error_prev)
        assert driven.hysteresis_now == called.hysteresis_now > 0.0
    driven.reset()
    assert driven.hysteresis_now == -1.0
