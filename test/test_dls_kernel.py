"""The compiled fast path of DlsIkController.solve (core/dls_kernel.py) gives the numpy path's q̇ (SVD damped
least squares, speed and acceleration limits) to 1e-12, near singularities too, and hands the cases it does
not handle (a joint near a bound, a non-finite Jacobian) to the numpy path with the same result."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupled_ds_ros.core import dls_kernel
from coupled_ds_ros.core.kinematics import ArmKinematics, DlsConfig, DlsIkController

pytestmark = pytest.mark.skipif(not dls_kernel.HAVE_KERNEL, reason="numba is not installed")
DT_S = 0.002


def _pair(config: DlsConfig | None = None) -> tuple[DlsIkController, DlsIkController]:
    kin = ArmKinematics.from_default()
    numpy_path, compiled = DlsIkController(kin, config), DlsIkController(kin, config)
    numpy_path.compiled = False
    assert compiled.compiled
    return numpy_path, compiled


def _run(pair, J, q, twist) -> tuple[np.ndarray, np.ndarray]:
    a, b = (c.solve(J, q, twist, DT_S) for c in pair)
    assert a.shape == b.shape == (6,)
    for field in ("sigma_min", "damping", "speed_scale", "accel_scale", "limited_joints", "rejected"):
        va, vb = getattr(pair[0].info, field), getattr(pair[1].info, field)
        assert va == pytest.approx(vb, abs=1e-12), field
    np.testing.assert_allclose(pair[1].qdot_prev_rad_s, pair[0].qdot_prev_rad_s, rtol=0, atol=1e-12)
    return a, b


def test_random_configurations_speed_and_acceleration_limits_agree():
    rng = np.random.default_rng(1)
    pair = _pair()
    kin = pair[0].kinematics
    accel_limited = speed_limited = 0
    for _ in range(300):
        q = rng.uniform(-2.5, 2.5, 6)
        twist = rng.normal(scale=rng.choice([0.01, 0.3, 3.0]), size=6)
        a, b = _run(pair, kin.jacobian(q), q, twist)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        accel_limited += pair[0].info.accel_scale < 1.0
        speed_limited += pair[0].info.speed_scale < 1.0
    assert accel_limited > 10 and speed_limited > 10  # both limits were exercised


def test_near_a_singularity_the_damping_is_the_same():
    pair = _pair(DlsConfig(joint_accel_limit_rad_s2=1e6))
    kin = pair[0].kinematics
    damped = 0
    for wrist in np.linspace(-0.05, 0.05, 41):  # q5 → 0: the wrist singularity of the UR
        q = np.array([0.3, -1.2, 1.5, -1.0, wrist, 0.4])
        a, b = _run(pair, kin.jacobian(q), q, np.array([0.05, -0.02, 0.03, 0.2, -0.1, 0.3]))
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        damped += pair[0].info.damping > 0.0
    assert damped > 5


def test_a_rank_deficient_jacobian_gives_no_motion_in_the_lost_direction_either_way():
    pair = _pair(DlsConfig(damping_max=0.0, joint_accel_limit_rad_s2=1e6))
    J = np.eye(6)
    J[5, 5] = 0.0  # σ_min = 0 and λ = 0: that direction gets nothing
    a, b = _run(pair, J, np.zeros(6), np.ones(6))
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert a[5] == b[5] == 0.0


def test_near_a_bound_and_non_finite_inputs_take_the_numpy_path():
    pair = _pair()
    kin = pair[0].kinematics
    q = np.zeros(6)
    q[0] = kin.upper_rad[0] - 0.05  # inside the 0.2 rad margin
    out = np.empty(6)
    status = dls_kernel.dls_fast_step(kin.jacobian(q), q, np.ones(6), np.zeros(6), pair[1]._lower_inner,
                                      pair[1]._upper_inner, pair[1]._inv_speed_limit, 0.05, 0.05, 0.02, out)[0]
    assert status == dls_kernel.NEAR_BOUND
    a, b = _run(pair, kin.jacobian(q), q, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]) + kin.jacobian(q)[:, 0])
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert pair[1].info.limited_joints == pair[0].info.limited_joints >= 1
    J = kin.jacobian(np.zeros(6))
    J[2, 3] = math.nan
    a, b = _run(pair, J, np.zeros(6), np.ones(6))
    assert pair[1].info.rejected == "non-finite Jacobian"
    assert not a.any() and not b.any()


def test_the_wrist_singularity_band_gives_the_same_result_on_both_paths():
    pair = _pair()
    kin = pair[0].kinematics
    limited = fast = 0
    rng = np.random.default_rng(5)
    for wrist in np.concatenate([np.linspace(0.3, 1.2, 31), np.linspace(-1.2, -0.3, 31),
                                 math.pi + np.linspace(-1.0, 1.0, 21)]):
        q = np.array([0.3, -1.2, 1.5, -1.0, wrist, 0.4])
        a, b = _run(pair, kin.jacobian(q), q, rng.normal(scale=0.3, size=6))
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        limited += pair[0].info.limited_joints > 0
        fast += abs(wrist % math.pi - math.pi / 2) < math.pi / 2 - 0.6
    assert limited > 5 and fast > 5  # the band's bound was active in some, away from it in others
