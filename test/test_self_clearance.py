"""The arm kept off itself (control/link_clearance.py): the wrist housings and the gripper body against the upper
arm and the shoulder, with the table clearance's braking law."""

from __future__ import annotations

import numpy as np
import pytest

from coupled_ds_ros.control.link_clearance import LinkClearance
from coupled_ds_ros.core.kinematics import UR5E_HOME_RAD, ArmKinematics

#: A physics trial's arm at the moment its wrist 2 pressed into the upper arm (the wrist folded back).
Q_WRIST_IN_UPPER_ARM = np.array([-1.54, -2.44, 2.64, 0.44, 0.55, -2.15])


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics.from_default()


def _self_only(kin: ArmKinematics, **kw) -> LinkClearance:
    return LinkClearance(kin, points=(), **kw)


def test_the_folded_wrist_reads_a_negative_distance_and_home_is_far_from_itself(kin) -> None:
    lc = _self_only(kin)
    folded = min(d for d, *_ in lc.self_distances_m(Q_WRIST_IN_UPPER_ARM))
    assert folded < 0.0
    assert min(d for d, *_ in lc.self_distances_m(np.array(UR5E_HOME_RAD))) > 0.15


def test_the_pair_gradient_equals_central_differences_of_the_distance(kin) -> None:
    lc = _self_only(kin)
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(40):
        q = Q_WRIST_IN_UPPER_ARM + rng.uniform(-0.4, 0.4, 6)
        for d, i, k, _p, _c in lc.self_distances_m(q):
            if not 0.01 < d < 0.3:
                continue
            a = lc.pair_gradient(q, i, k)
            fd = np.zeros(6)
            for j in range(6):
                e = np.zeros(6)
                e[j] = 1e-6
                dp = next(x[0] for x in lc.self_distances_m(q + e) if x[1:3] == (i, k))
                dm = next(x[0] for x in lc.self_distances_m(q - e) if x[1:3] == (i, k))
                fd[j] = (dp - dm) / 2e-6
            np.testing.assert_allclose(a, fd, atol=1e-6)
            checked += 1
    assert checked > 20


def test_a_wrist_driven_into_the_upper_arm_stops_at_the_clearance_within_the_acceleration_limit(kin) -> None:
    lc = _self_only(kin, self_clearance_m=0.03, margin_m=0.15)
    q = Q_WRIST_IN_UPPER_ARM.copy()
    q[2] -= 0.6  # the elbow opened: the wrist well clear of the upper arm
    start = min(d for d, *_ in lc.self_distances_m(q))
    assert start > 0.1
    wanted = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # close the elbow: folds the wrist back into the upper arm
    dt, prev, closest = 0.002, None, np.inf
    for _ in range(1500):
        qdot = lc.limit(q, wanted)
        if prev is not None:
            assert np.abs(qdot - prev).max() <= lc.joint_accel_limit_rad_s2 * dt + 1e-9
        prev = qdot
        q = q + qdot * dt
        closest = min(closest, min(d for d, *_ in lc.self_distances_m(q)))
    assert lc.self_clearance_m - 2e-3 <= closest <= lc.self_clearance_m + 5e-3
    # without the self pairs the same command folds the wrist into the arm
    off = LinkClearance(kin, points=(), self_points=())
    q = Q_WRIST_IN_UPPER_ARM.copy()
    q[2] -= 0.6
    through = np.inf
    for _ in range(1500):
        q = q + off.limit(q, wanted) * dt
        through = min(through, min(d for d, *_ in lc.self_distances_m(q)))
    assert through < 0.0


def test_motion_that_opens_the_fold_is_untouched(kin) -> None:
    lc = _self_only(kin)
    q = Q_WRIST_IN_UPPER_ARM.copy()
    q[2] -= 0.3
    away = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])  # opening the elbow
    np.testing.assert_array_equal(lc.limit(q, away), away)
    assert lc.limited_points == 0


def test_ik_node_keeps_the_arm_off_itself_only_with_self_clearance_enabled(kin) -> None:
    from coupled_ds_ros.control.ik_supervisor import _link_clearance
    from coupled_ds_ros.control.workspace import Workspace
    from coupled_ds_ros.core.kinematics import DlsConfig
    from coupled_ds_ros.ros import ik_params

    defaults = {s.name: s.default for s in ik_params.PARAM_SPECS}
    assert defaults["self_clearance_enabled"] is False
    assert ik_params.workspace_from({**defaults, "self_clearance_enabled": True}).self_clearance_enabled
    off = _link_clearance(kin, Workspace(), DlsConfig())
    on = _link_clearance(kin, Workspace(self_clearance_enabled=True), DlsConfig())
    assert off.self_distances_m(Q_WRIST_IN_UPPER_ARM) == []
    assert min(d for d, *_ in on.self_distances_m(Q_WRIST_IN_UPPER_ARM)) < 0.0
