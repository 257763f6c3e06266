"""Each fake Vicon bridge against the tracker, without DDS: a client with today's known mistake fails, the
tracker keeps the last good target through the bridge's occlusion (docs/design.md §4, §5.4)."""

import math

import numpy as np
import pytest

from coupled_ds_ros.control import target_tracker
from coupled_ds_ros.control.target_tracker import (
    VICON_BRIDGES,
    DropReason,
    PoseCheck,
    TargetTracker,
    TrackerConfig,
)
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.frames import RigidTransform, compose_grasp_pose
from coupled_ds_ros.sim.fake_vicon import BRIDGES, BottleMotion, occlusion_report

T0 = 5000.0  # receiver clock at scenario time 0 (s)
RATE_HZ = 200.0
Q_YAW90 = quat.exp(0.5 * np.array([0.0, 0.0, math.pi / 2]))  # bottle turned 90° about z
T_OG = RigidTransform([0.0, 0.0, 0.0], [math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0])
T_BW = RigidTransform([0.05, -0.02, 0.0], [1.0, 0.0, 0.0, 0.0])


def _occlusion_at_grasp(bridge: str, q_wxyz=quat.IDENTITY) -> BottleMotion:
    """The bottle stands still (never picked up); the markers are hidden from 1.0 s to 1.5 s."""
    return BottleMotion("occluded", 0, bridge=bridge, quat_wxyz=q_wxyz, start_delay_s=1e3,
                        occlusion_start_s=1.0, occlusion_period_s=1e3, occlusion_duration_s=0.5)


def _run(motion: BottleMotion, tracker: TargetTracker, t_end_s: float = 1.5, rewrite=None):
    """Feed what the bridge publishes (receipt time = stamp = T0 + t, the bridge's frame) into ``tracker``;
    returns the last accepted result. ``rewrite(p, q)`` models a client that alters the message first."""
    frame = VICON_BRIDGES[motion.bridge].frame_id
    last = None
    for t in np.arange(0.0, t_end_s, 1.0 / RATE_HZ):
        pose = motion.measured_pose_at(t)
        if pose is None:
            continue
        p, q = pose if rewrite is None else rewrite(*pose)
        res = tracker.update(T0 + t, T0 + t, p, q, frame)
        if res.accepted:
            last = res
    return last


def _tracker(bridge: str) -> TargetTracker:
    return TargetTracker(TrackerConfig(T_bW=T_BW, T_OG=T_OG, expected_frame_id=VICON_BRIDGES[bridge].frame_id,
                                       symmetry_axis_obj=()))  # the bridges' full orientation is what is tested


def _old_validate_pose(p, q, unit_tolerance=0.05, occluded_position=None):
    """The earlier rule, which OPT4SMART's occlusion (zeros with the identity) slipped through: occlusion
    only when position and all four quaternion components are 0."""
    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return PoseCheck(None, None, DropReason.NON_FINITE)
    n = math.sqrt(float(q @ q))
    if n < 1e-6:
        return PoseCheck(None, None, DropReason.OCCLUDED if not np.any(p) else DropReason.ZERO_QUATERNION)
    if abs(n - 1.0) > unit_tolerance:
        return PoseCheck(None, None, DropReason.NON_UNIT_QUATERNION)
    return PoseCheck(p.copy(), q / n, None)


def _grasp(p_WO, q_WO):
    return compose_grasp_pose(T_BW, p_WO, q_WO, T_OG)


# ---------------------------------------------------------------------------- the bridge models


def test_opt4smart_reports_an_occluded_segment_at_the_exact_origin_with_the_identity():
    m = _occlusion_at_grasp("opt4smart")
    p, q = m.measured_pose_at(1.2)
    np.testing.assert_array_equal(p, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(q, [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.measured_pose_at(0.9)[0], [0.5, 0.0, 0.1])


def test_dasc_publishes_nothing_for_an_occluded_segment():
    m = _occlusion_at_grasp("dasc")
    assert m.measured_pose_at(1.2) is None and m.measured_pose_at(0.9) is not None


def test_mct_keeps_the_position_and_sends_an_all_nan_orientation():
    m = _occlusion_at_grasp("mct")
    p, q = m.measured_pose_at(1.2)
    np.testing.assert_array_equal(p, [0.5, 0.0, 0.1])
    assert np.all(np.isnan(q))


def test_unknown_bridge_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="opt4smart"):
        occlusion_report("vrpn", np.zeros(3))
    with pytest.raises(ValueError, match="bridge"):
        BottleMotion("occluded", bridge="vrpn")


def test_every_bridge_names_its_upstream_source_and_version():
    for name in BRIDGES:
        spec = VICON_BRIDGES[name]
        assert "/" in spec.source and any(ch.isdigit() for ch in spec.source) and ".cpp" in spec.source


# ------------------------------------------------------------- clients with the known mistakes fail


def test_old_zero_quaternion_rule_moves_the_target_to_the_vicon_origin_under_opt4smart_occlusion(monkeypatch):
    """The old validate_pose let (0, 0, 0) + identity through; the gate re-acquired it after 10 samples."""
    monkeypatch.setattr(target_tracker, "validate_pose", _old_validate_pose)
    tracker = _tracker("opt4smart")
    last = _run(_occlusion_at_grasp("opt4smart"), tracker)
    p_origin, _ = _grasp(np.zeros(3), quat.IDENTITY)
    np.testing.assert_allclose(last.p_grasp_base, p_origin, atol=1e-12)  # the arm is sent to the Vicon origin
    p_bottle, _ = _grasp([0.5, 0.0, 0.1], quat.IDENTITY)
    assert np.linalg.norm(last.p_grasp_base - p_bottle) > 0.5
    assert tracker.reacquired_count >= 1


def test_fixed_tracker_keeps_the_last_good_target_through_opt4smart_occlusion():
    tracker = _tracker("opt4smart")
    last = _run(_occlusion_at_grasp("opt4smart"), tracker)
    p_bottle, _ = _grasp([0.5, 0.0, 0.1], quat.IDENTITY)
    np.testing.assert_allclose(last.p_grasp_base, p_bottle, atol=1e-12)
    assert tracker.dropped["occluded"] == pytest.approx(0.5 * RATE_HZ, abs=1)
    assert tracker.reacquired_count == 0


def test_client_reading_mct_tf_frames_turns_the_grasp_to_the_identity_orientation():
    """motion_capture_tracking's TF output replaces a NaN orientation by (0, 0, 0, 1) "since RViz can't handle
    NaNs": a client that reads TF instead of /poses gets the identity, which the gate re-acquires."""
    tracker = _tracker("mct")

    def as_tf(p, q):
        return (p, quat.IDENTITY.copy()) if np.isnan(q[0]) else (p, q)

    last = _run(_occlusion_at_grasp("mct", Q_YAW90), tracker, rewrite=as_tf)
    _, q_bottle = _grasp([0.5, 0.0, 0.1], Q_YAW90)
    assert quat.distance(last.q_grasp_base, q_bottle) == pytest.approx(math.pi / 2, abs=1e-9)
    assert tracker.reacquired_count >= 1


def test_fixed_tracker_keeps_the_last_good_target_through_mct_unknown_orientation():
    tracker = _tracker("mct")
    last = _run(_occlusion_at_grasp("mct", Q_YAW90), tracker)
    p_bottle, q_bottle = _grasp([0.5, 0.0, 0.1], Q_YAW90)
    np.testing.assert_allclose(last.p_grasp_base, p_bottle, atol=1e-12)
    assert quat.distance(last.q_grasp_base, q_bottle) < 1e-9
    assert tracker.dropped["occluded"] == pytest.approx(0.5 * RATE_HZ, abs=1) and tracker.reacquired_count == 0


def test_dasc_occlusion_is_silence_so_only_the_receipt_time_age_reveals_it():
    """Nothing to drop: the target is stale by the node's clock (age > 0.2 s timeout) during the gap."""
    tracker = _tracker("dasc")
    last = _run(_occlusion_at_grasp("dasc"), tracker)
    np.testing.assert_allclose(last.p_grasp_base, _grasp([0.5, 0.0, 0.1], quat.IDENTITY)[0], atol=1e-12)
    assert not tracker.dropped
    assert tracker.age_s(T0 + 1.5) > 0.2 + 0.25


@pytest.mark.parametrize("bridge", BRIDGES)
def test_occlusion_never_moves_the_target_and_the_real_pose_is_taken_back_after_it(bridge):
    tracker = _tracker(bridge)
    motion = _occlusion_at_grasp(bridge, Q_YAW90)
    p_bottle, q_bottle = _grasp([0.5, 0.0, 0.1], Q_YAW90)
    frame = VICON_BRIDGES[bridge].frame_id
    for t in np.arange(0.0, 2.0, 1.0 / RATE_HZ):
        pose = motion.measured_pose_at(t)
        if pose is None:
            continue
        res = tracker.update(T0 + t, T0 + t, pose[0], pose[1], frame)
        if res.accepted:
            assert np.linalg.norm(res.p_grasp_base - p_bottle) < 1e-12
            assert quat.distance(res.q_grasp_base, q_bottle) < 1e-9
    assert tracker.reacquired_count == 0 and tracker.age_s(T0 + 2.0) < 0.01
