"""target_node in process: QoS, composed grasp pose, bad input (docs/design.md §4), staleness, parameters."""

import math
import time

import numpy as np
import pytest
import yaml
from conftest import closing_factory
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros.conversions import make_pose_stamped, twist_to_arrays
from coupled_ds_ros.ros.interfaces import command_qos, sensor_qos
from coupled_ds_ros.ros.status import status_qos
from coupled_ds_ros.ros.target_node import (
    INPUT_TOPIC,
    TARGET_TOPIC,
    TARGET_TWIST_TOPIC,
    TargetNode,
    default_values,
)

P_BOTTLE = np.array([0.5, 0.0, 0.1])
Q_I = np.array([1.0, 0.0, 0.0, 0.0])


class Probe:
    """Test side: publishers on the Vicon topic (both QoS), recorders of everything target_node sends."""

    def __init__(self, ctx, **node_kwargs):
        self.executor = SingleThreadedExecutor(context=ctx)
        self.target = TargetNode(context=ctx, **node_kwargs)
        self.node = Node("probe", context=ctx)
        self.pub_reliable = self.node.create_publisher(PoseStamped, INPUT_TOPIC, command_qos())
        self.pub_best_effort = self.node.create_publisher(PoseStamped, INPUT_TOPIC, sensor_qos())
        self.targets: list[PoseStamped] = []
        self.twists: list[TwistStamped] = []
        self.status: list[str] = []
        self.node.create_subscription(PoseStamped, TARGET_TOPIC, self.targets.append, 50)
        self.node.create_subscription(TwistStamped, TARGET_TWIST_TOPIC, self.twists.append, 50)
        self.node.create_subscription(String, "/target_node/status", lambda m: self.status.append(m.data), status_qos())
        self.executor.add_node(self.target)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if predicate():
                return True
        return predicate()

    def spin_for(self, duration_s):
        self.spin_until(lambda: False, duration_s)

    def wait_connected(self):
        t = self.target
        assert self.spin_until(
            lambda: self.pub_reliable.get_subscription_count() >= 1
            and t._pub_target.get_subscription_count() >= 1
            and t._pub_twist.get_subscription_count() >= 1
            and t.status._pub.get_subscription_count() >= 1
        ), "discovery timed out"

    def send(self, p, q, pub=None, stamp=None, frame="map", wait=True):
        """Publish one Vicon pose; with ``wait``, spin until target_node processed it."""
        pub = pub or self.pub_reliable
        stamp = stamp or self.node.get_clock().now().to_msg()
        seen = self.target.accepted_count + sum(self.target.dropped.values())
        pub.publish(make_pose_stamped(frame, stamp, p, q))
        if wait:
            assert self.spin_until(
                lambda: self.target.accepted_count + sum(self.target.dropped.values()) > seen, 2.0
            ), "target_node never processed the pose"
        return stamp

    def close(self):
        self.executor.shutdown(timeout_sec=0.1)
        self.target.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def probe_factory(ros_context):
    yield from closing_factory(lambda **kwargs: Probe(ros_context, **kwargs))


def _pose_arrays(msg: PoseStamped):
    o = msg.pose.orientation
    return np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z]), np.array([o.w, o.x, o.y, o.z])


def _homogeneous(p, q):
    T = np.eye(4)
    T[:3, :3] = quat.to_matrix(np.asarray(q, dtype=float) / np.linalg.norm(q))
    T[:3, 3] = p
    return T


# ---------------------------------------------------------------------------------- tests


@pytest.mark.parametrize("qos", ["reliable", "best_effort"])
def test_pose_from_reliable_and_best_effort_publishers_is_received(probe_factory, qos):
    probe = probe_factory()
    probe.wait_connected()
    pub = probe.pub_reliable if qos == "reliable" else probe.pub_best_effort

    def resend_until_received():  # best effort may lose a message in flight
        probe.send(P_BOTTLE, Q_I, pub=pub, wait=False)
        return bool(probe.targets)

    assert probe.spin_until(resend_until_received, 3.0)
    assert probe.target.accepted_count >= 1
    assert probe.target.state is State.TRACKING


def test_status_is_waiting_for_target_before_first_pose(probe_factory):
    probe = probe_factory()
    probe.wait_connected()
    assert probe.spin_until(lambda: probe.status, 5.0)  # latched: a late subscriber gets the current state
    probe.spin_for(0.3)
    assert probe.status == [State.WAITING_FOR_TARGET.value]  # published on change, not every cycle
    assert not probe.targets and not probe.twists


def test_published_grasp_pose_equals_composed_calibration_and_offset(probe_factory):
    xyz_bW, q_bW = [0.3, -0.2, 0.05], list(quat.exp(0.5 * np.array([0.0, 0.0, 0.7])))
    xyz_OG, q_OG = [0.0, 0.02, 0.08], list(quat.normalize(np.array([0.9, 0.2, -0.3, 0.1])))
    probe = probe_factory(parameter_overrides=[
        Parameter("world_to_base_xyz", value=xyz_bW),
        Parameter("world_to_base_quat_wxyz", value=[float(v) for v in q_bW]),
        Parameter("grasp_offset_xyz", value=xyz_OG),
        Parameter("grasp_offset_quat_wxyz", value=[float(v) for v in q_OG]),
        Parameter("base_frame", value="ur_base"),
        Parameter("object_symmetry_axis", value=[0.0, 0.0, 0.0]),  # the full composition (no grasp chosen)
    ])
    probe.wait_connected()
    p_WO = np.array([0.45, 0.1, 0.12])
    q_WO = quat.normalize(np.array([0.95, 0.05, 0.1, 0.28]))
    stamp = probe.send(p_WO, q_WO)
    assert probe.spin_until(lambda: probe.targets and probe.twists, 2.0)
    msg = probe.targets[-1]
    assert msg.header.frame_id == "ur_base" and probe.twists[-1].header.frame_id == "ur_base"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
    T_expected = _homogeneous(xyz_bW, q_bW) @ _homogeneous(p_WO, q_WO) @ _homogeneous(xyz_OG, q_OG)
    p, q = _pose_arrays(msg)
    np.testing.assert_allclose(p, T_expected[:3, 3], atol=1e-9)
    np.testing.assert_allclose(quat.to_matrix(q), T_expected[:3, :3], atol=1e-9)


def test_default_grasp_offset_approaches_upright_bottle_horizontally(probe_factory):
    probe = probe_factory()
    probe.wait_connected()
    probe.send(P_BOTTLE, Q_I)
    assert probe.spin_until(lambda: bool(probe.targets), 2.0)
    p, q = _pose_arrays(probe.targets[-1])
    R = quat.to_matrix(q)
    from coupled_ds_ros.control.grasp_symmetry import UR5E_APPROACH_OFFSET_M

    np.testing.assert_allclose(p, P_BOTTLE, atol=1e-12)  # TCP on the bottle axis
    approach, closing = R[:, 2], R[:, 1]
    assert abs(approach[2]) < 1e-12 and abs(closing[2]) < 1e-12  # approach horizontal, fingers close horizontally
    assert approach[:2] @ P_BOTTLE[:2] > 0.0  # away from the base
    # the approach line passes the configured offset from the base z-axis (docs/method.md §6)
    offset_m = float(np.cross(P_BOTTLE[:2], approach[:2]))  # signed distance of the line from the axis
    assert offset_m == pytest.approx(UR5E_APPROACH_OFFSET_M, abs=1e-9)


def test_bad_poses_are_dropped_counted_and_last_target_kept(probe_factory):
    probe = probe_factory(parameter_overrides=[Parameter("timeout_s", value=10.0)])  # no staleness mid-test
    probe.wait_connected()
    probe.send(P_BOTTLE, Q_I)
    assert probe.spin_until(lambda: len(probe.targets) == 1, 2.0)
    good_stamp = probe.targets[-1].header.stamp
    bad = [
        ([math.nan, 0.0, 0.1], Q_I),
        ([0.5, 0.0, 0.1], [math.inf, 0.0, 0.0, 0.0]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),  # an occluded segment, SDK-cleared
        ([0.0, 0.0, 0.0], Q_I),  # OPT4SMART's occluded segment: zeros + identity
        ([0.5, 0.0, 0.1], [math.nan] * 4),  # motion_capture_tracking: orientation unknown
        ([0.5, 0.0, 0.1], [0.0, 0.0, 0.0, 0.0]),
        ([0.5, 0.0, 0.1], [0.5, 0.0, 0.0, 0.0]),
        ([1.5, 0.0, 0.1], Q_I),  # 1 m jump within milliseconds
    ]
    for p, q in bad:
        probe.send(np.array(p), np.array(q))
    probe.send(P_BOTTLE, Q_I, stamp=good_stamp)  # duplicate stamp
    probe.spin_for(0.1)
    assert dict(probe.target.dropped) == {
        "non_finite": 2, "occluded": 3, "zero_quaternion": 1, "non_unit_quaternion": 1, "outlier": 1,
        "stamp_not_increasing": 1,
    }
    assert len(probe.targets) == 1  # nothing published for a dropped pose: the last good one stands
    p, _ = _pose_arrays(probe.targets[-1])
    np.testing.assert_allclose(p, P_BOTTLE, atol=1e-12)
    assert probe.target.state is State.TRACKING
    probe.send(P_BOTTLE + 0.001, Q_I)
    assert probe.spin_until(lambda: len(probe.targets) == 2, 2.0)


def test_pose_in_unexpected_frame_is_dropped(probe_factory):
    probe = probe_factory(parameter_overrides=[Parameter("expected_frame_id", value="vicon/world")])
    probe.wait_connected()
    probe.send(P_BOTTLE, Q_I, frame="vicon_world")
    assert probe.target.dropped["wrong_frame"] == 1 and probe.target.accepted_count == 0
    probe.send(P_BOTTLE, Q_I, frame="vicon/world")
    assert probe.target.accepted_count == 1


def test_moving_bottle_gives_nonzero_twist_then_extrapolated_then_stale_gives_status_and_one_zero_twist(
        probe_factory):
    probe = probe_factory(parameter_overrides=[Parameter("timeout_s", value=0.5)])  # extrapolate_s 0.3 (default)
    probe.wait_connected()
    t0 = time.monotonic()
    for _ in range(40):  # 0.2 m/s along x, stamped and placed at the same real time
        t = time.monotonic() - t0
        probe.send(P_BOTTLE + np.array([0.2 * t, 0.0, 0.0]), Q_I)
        probe.spin_for(0.004)
    t_sent = time.monotonic()
    x_sent = P_BOTTLE[0] + 0.2 * (t_sent - t0)
    assert probe.spin_until(lambda: len(probe.twists) >= 40, 10.0)
    v_last, _ = twist_to_arrays(probe.twists[-1].twist)
    assert v_last[0] == pytest.approx(0.2, rel=0.3)
    assert probe.status[-1] == State.TRACKING.value
    assert probe.spin_until(lambda: probe.status and probe.status[-1] == State.STALE_INPUT.value, 5.0)
    # Through the silence the target was predicted on along +x (status timer, 50 Hz) for up to 0.3 s, and
    # the target went stale no sooner than timeout_s + extrapolate_s after the last pose.
    assert time.monotonic() - t_sent >= 0.5 + 0.3 - 0.02
    # (≥ 1: on a busy machine a gap of > 30 ms between two sent poses is predicted across too)
    assert probe.target.predictions_published > 0 and probe.target.monitor.extrapolations >= 1
    predicted_x = [m.pose.position.x for m in probe.targets]  # the sent ones never pass x_sent
    assert max(predicted_x) > x_sent + 0.02  # moved on ≥ 2 cm beyond the last sent pose
    assert max(predicted_x) < x_sent + 0.2 * 0.3 * 1.5 + 0.01  # and no further than the horizon allows
    probe.spin_for(0.3)  # several more staleness checks: still exactly one zero twist
    moving = [i for i, m in enumerate(probe.twists) if any(np.concatenate(twist_to_arrays(m.twist)))]
    after = probe.twists[moving[-1] + 1:]
    assert len(after) == 1 and not any(np.concatenate(twist_to_arrays(after[0].twist)))
    assert probe.target.zero_twists_published == 1
    assert probe.status[-1] == State.STALE_INPUT.value
    # Back: accepted wherever the bottle is now (history reset), TRACKING again, twist from zero.
    n = len(probe.twists)
    probe.send(P_BOTTLE + np.array([0.5, 0.0, 0.0]), Q_I)
    assert probe.spin_until(lambda: len(probe.twists) > n and probe.status[-1] == State.TRACKING.value, 10.0)
    np.testing.assert_array_equal(np.concatenate(twist_to_arrays(probe.twists[-1].twist)), 0.0)


def test_invalid_parameter_is_refused_with_reason_and_old_value_kept(probe_factory):
    probe = probe_factory()
    node = probe.target
    cases = [
        Parameter("timeout_s", value=-1.0),
        Parameter("grasp_offset_quat_wxyz", value=[0.0, 0.0, 0.0, 0.0]),
        Parameter("world_to_base_xyz", value=[0.0, 0.0]),
        Parameter("reacquire_samples", value=1),
    ]
    for param in cases:
        before = node.get_parameter(param.name).value
        (result,) = node.set_parameters([param])
        assert not result.successful, param.name
        assert result.reason, param.name
        after = node.get_parameter(param.name).value
        assert list(after) == list(before) if isinstance(before, list | tuple) else after == before
    (result,) = node.set_parameters([Parameter("grasp_offset_quat_wxyz", value=[0.0, 0.0, 0.0, 0.0])])
    assert "unit quaternion" in result.reason


def test_valid_calibration_change_is_applied_to_the_next_pose(probe_factory):
    probe = probe_factory()
    probe.wait_connected()
    probe.send(P_BOTTLE, Q_I)
    (result,) = probe.target.set_parameters([Parameter("world_to_base_xyz", value=[0.0, 0.0, 0.5])])
    assert result.successful
    probe.send(P_BOTTLE, Q_I)
    assert probe.spin_until(lambda: len(probe.targets) == 2, 2.0)
    p, _ = _pose_arrays(probe.targets[-1])
    np.testing.assert_allclose(p, P_BOTTLE + np.array([0.0, 0.0, 0.5]), atol=1e-12)


def test_invalid_parameter_at_startup_raises_with_reason(ros_context):
    with pytest.raises(ValueError, match="unit quaternion"):
        TargetNode(context=ros_context,
                   parameter_overrides=[Parameter("world_to_base_quat_wxyz", value=[0.0, 0.0, 0.0, 0.5])])


def test_config_yaml_holds_the_node_defaults():
    values = yaml.safe_load(config_file("target_node.yaml").read_text())["/**"]["ros__parameters"]
    assert values == default_values()


def test_transform_input_type_reads_dasc_lab_transform_stamped(ros_context):
    import rclpy
    from geometry_msgs.msg import TransformStamped
    from rclpy.context import Context

    from coupled_ds_ros.ros.conversions import make_transform_stamped

    overrides = [Parameter("input_type", value="transform"), Parameter("expected_frame_id", value="vicon/world")]
    target = TargetNode(context=ros_context, parameter_overrides=overrides)
    bridge_ctx = Context()  # the bridge is another participant (one participant has one type per topic)
    rclpy.init(context=bridge_ctx, domain_id=ros_context.get_domain_id())
    bridge = Node("vicon_bridge", context=bridge_ctx)
    listener = Node("listener", context=ros_context)
    targets = []
    listener.create_subscription(PoseStamped, TARGET_TOPIC, targets.append, 10)
    ex, ex_bridge = SingleThreadedExecutor(context=ros_context), SingleThreadedExecutor(context=bridge_ctx)
    ex.add_node(target)
    ex.add_node(listener)
    ex_bridge.add_node(bridge)
    pub = bridge.create_publisher(TransformStamped, INPUT_TOPIC, 10)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not targets:
            pub.publish(make_transform_stamped("vicon/world", "vicon/bottle/bottle",
                                               bridge.get_clock().now().to_msg(), P_BOTTLE, Q_I))
            ex_bridge.spin_once(timeout_sec=0.005)
            ex.spin_once(timeout_sec=0.01)
        assert targets and target.accepted_count > 0
        assert targets[-1].header.frame_id == "base_link"
    finally:
        ex.shutdown(timeout_sec=0.1)
        ex_bridge.shutdown(timeout_sec=0.1)
        for n in (target, listener, bridge):
            n.destroy_node()
        rclpy.try_shutdown(context=bridge_ctx)


def test_a_second_vicon_source_is_a_fault_and_no_target_is_published(ros_context):
    overrides = [Parameter("source_check_period_s", value=0.2)]
    probe = Probe(ros_context, parameter_overrides=overrides)
    intruder = Node("second_vicon_bridge", context=ros_context)
    try:
        probe.executor.add_node(intruder)
        intruder.create_publisher(PoseStamped, INPUT_TOPIC, 10)
        assert probe.spin_until(lambda: probe.status and probe.status[-1] == "FAULT", 10.0)
        assert "second_vicon_bridge" in probe.target.sources.reason and "/probe" in probe.target.sources.reason
        n = len(probe.targets)
        probe.send(P_BOTTLE, Q_I)
        probe.spin_for(0.2)
        assert len(probe.targets) == n and probe.target.dropped["untrusted_source"] >= 1
    finally:
        intruder.destroy_node()
        probe.close()
