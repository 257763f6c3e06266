"""fake_vicon: the scenario model (pure function of time, seeded) and the node in process."""

import functools
import math
import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from scipy.spatial.transform import Rotation

from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.frames import compose_grasp_pose
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros.interfaces import sensor_qos
from coupled_ds_ros.ros.target_node import TARGET_TOPIC, TargetNode, default_values, tracker_config_from
from coupled_ds_ros.sim.fake_vicon import PARAMS, TOPIC, BottleMotion, FakeVicon

DT = 1.0 / 200.0
SEEDS = range(8)


def _sample(motion, t_end=None, dt=DT):
    ts = np.arange(0.0, motion.rest_time_s + 1.0 if t_end is None else t_end, dt)
    poses = [motion.true_pose_at(t) for t in ts]
    return ts, np.array([p for p, _ in poses]), np.array([q for _, q in poses])


@functools.cache
def _carried(seed):
    """200 Hz ground truth of the default carried scenario (shared by several tests)."""
    m = BottleMotion("carried", seed)
    return (m, *_sample(m))


def _rates(P, Q, dt=DT):
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) / dt
    ang_speed = quat.angle(quat.mul(Q[1:], quat.conj(Q[:-1]))) / dt
    return speed, ang_speed


# ------------------------------------------------------------------------------ the model


@pytest.mark.parametrize("scenario", ["carried", "noisy", "occluded"])
def test_same_seed_repeats_exactly_and_another_seed_differs(scenario):
    a, b, c = BottleMotion(scenario, 3), BottleMotion(scenario, 3), BottleMotion(scenario, 4)
    ts = np.arange(0.0, 12.0, 0.0371)
    for t in ts:
        pa, pb = a.measured_pose_at(t), b.measured_pose_at(t)
        assert (pa is None) == (pb is None)
        if pa is not None:
            np.testing.assert_array_equal(pa[0], pb[0])
            np.testing.assert_array_equal(pa[1], pb[1])
    diff = max(np.linalg.norm(a.true_pose_at(t)[0] - c.true_pose_at(t)[0]) for t in ts)
    assert diff > 0.01


def test_static_scenario_stays_at_its_pose():
    m = BottleMotion("static", 0, position_m=[0.4, 0.1, 0.2])
    for t in (0.0, 1.0, 100.0):
        p, q = m.measured_pose_at(t)
        np.testing.assert_array_equal(p, [0.4, 0.1, 0.2])
        np.testing.assert_array_equal(q, quat.IDENTITY)
        v, w = m.true_twist_at(t)
        assert not v.any() and not w.any()


@pytest.mark.parametrize("seed", SEEDS)
def test_carried_speeds_are_bounded_and_the_bottle_really_moves(seed):
    m, ts, P, Q = _carried(seed)
    speed, ang_speed = _rates(P, Q)
    assert speed.max() <= 0.3 * 1.001  # max_speed_m_s
    assert ang_speed.max() <= 1.0 * 1.001  # max_angular_speed_rad_s
    moving = (ts[1:] > m.start_delay_s + m.settle_s) & (ts[1:] < m.rest_time_s - m.settle_s)
    assert speed[moving].mean() > 0.05  # a person carrying it, not a drift


@pytest.mark.parametrize("seed", SEEDS)
def test_carried_stays_in_its_box_with_bounded_tilt_and_yaw(seed):
    m, _, P, Q = _carried(seed)
    offset = np.abs(P - m.position_m)
    assert np.all(offset <= np.array([0.15, 0.2, 0.06]) + 1e-12)
    yaw, pitch, roll = Rotation.from_quat(quat.to_xyzw(Q)).as_euler("ZYX").T  # rest orientation: identity
    assert np.abs(roll).max() <= math.radians(15.0) + 1e-9
    assert np.abs(pitch).max() <= math.radians(15.0) + 1e-9
    assert np.abs(yaw).max() <= math.radians(45.0) + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_carried_starts_at_rest_and_settles_smoothly_to_rest(seed):
    m, ts, P, Q = _carried(seed)
    before = ts <= m.start_delay_s
    np.testing.assert_array_equal(P[before], np.tile(m.position_m, (before.sum(), 1)))
    after = ts >= m.rest_time_s
    assert np.ptp(P[after], axis=0).max() == 0.0 and np.ptp(Q[after], axis=0).max() == 0.0
    for t in (m.rest_time_s, m.rest_time_s + 5.0, 0.5 * m.start_delay_s):
        v, w = m.true_twist_at(t)
        assert np.linalg.norm(v) < 1e-12 and np.linalg.norm(w) < 1e-12
    # Smooth: the speed never jumps between samples (no step at pick-up or put-down).
    speed, _ = _rates(P, Q)
    assert np.abs(np.diff(speed)).max() < 0.01


@pytest.mark.parametrize("t", [0.9, 1.7, 5.3, 10.8, 11.9])
def test_true_twist_matches_finite_differences_of_true_pose(t):
    m = BottleMotion("carried", 5, quat_wxyz=quat.normalize(np.array([0.9, 0.0, 0.1, 0.4])))
    v, w = m.true_twist_at(t)
    h = 1e-5
    (p1, q1), (p0, q0) = m.true_pose_at(t + h), m.true_pose_at(t - h)
    np.testing.assert_allclose(v, (p1 - p0) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(w, 2 * quat.log(quat.mul(q1, quat.conj(q0))) / (2 * h), atol=1e-8)


def test_occluded_opt4smart_sends_zeros_and_identity_in_the_gaps_only():
    m = BottleMotion("occluded", 1, occlusion_start_s=2.0, occlusion_period_s=3.0, occlusion_duration_s=0.5)
    assert m.bridge == "opt4smart"  # the default
    for t in (2.0, 2.25, 5.1, 8.49):
        p, q = m.measured_pose_at(t)
        np.testing.assert_array_equal(p, 0.0)
        np.testing.assert_array_equal(q, quat.IDENTITY)
    for t in (0.0, 1.99, 2.51, 4.9, 8.51):
        pose = m.measured_pose_at(t)
        np.testing.assert_array_equal(pose[0], m.true_pose_at(t)[0])


def test_occluded_mct_keeps_the_true_position_with_nan_orientation_in_the_gaps():
    m = BottleMotion("occluded", 1, bridge="mct")
    p, q = m.measured_pose_at(2.2)
    np.testing.assert_array_equal(p, m.true_pose_at(2.2)[0])
    assert np.all(np.isnan(q))


def test_occluded_dasc_sends_nothing_in_the_gaps():
    m = BottleMotion("occluded", 1, bridge="dasc")
    ts = np.arange(0.0, 12.0, DT)
    silent = np.array([m.measured_pose_at(t) is None for t in ts])
    assert silent.any()
    np.testing.assert_array_equal(silent, [m.is_occluded(t) for t in ts])
    assert silent.mean() == pytest.approx(4 * 0.5 / 12.0, abs=0.005)  # gaps from 2, 5, 8 and 11 s


def test_noisy_scenario_adds_noise_of_the_requested_sigma():
    m = BottleMotion("noisy", 2, noise_sigma_m=0.003, noise_sigma_rad=0.02)
    ts = np.arange(0.0, 10.0, DT)
    dp, rot = [], []
    for t in ts:
        (p, q), (p_true, q_true) = m.measured_pose_at(t), m.true_pose_at(t)
        dp.append(p - p_true)
        rot.append(2 * quat.log(quat.mul(q, quat.conj(q_true))))
    assert np.std(dp, axis=0) == pytest.approx([0.003] * 3, rel=0.1)
    assert np.std(rot, axis=0) == pytest.approx([0.02] * 3, rel=0.1)
    assert abs(np.corrcoef(np.array(dp)[:-1, 0], np.array(dp)[1:, 0])[0, 1]) < 0.1  # white
    np.testing.assert_array_equal(m.measured_pose_at(3.2)[0], m.measured_pose_at(3.2)[0])  # pure in t


def test_teleport_jumps_once_at_the_given_time():
    m = BottleMotion("teleport", 0, teleport_time_s=3.0, teleport_offset_m=[0.0, 0.15, 0.0], teleport_yaw_deg=30.0)
    p0, q0 = m.true_pose_at(2.999)
    p1, q1 = m.true_pose_at(3.0)
    np.testing.assert_array_equal(p0, m.position_m)
    np.testing.assert_allclose(p1 - p0, [0.0, 0.15, 0.0], atol=1e-15)
    assert quat.distance(q0, q1) == pytest.approx(math.radians(30.0), abs=1e-12)
    np.testing.assert_array_equal(m.true_pose_at(50.0)[0], p1)


def test_unknown_scenario_or_bridge_is_refused():
    with pytest.raises(ValueError, match="scenario"):
        BottleMotion("flying")
    with pytest.raises(ValueError, match="bridge"):
        BottleMotion("occluded", bridge="blink")


@pytest.mark.parametrize("seed", [None, *SEEDS])
def test_default_bottle_and_grasp_offset_are_comfortably_reachable(seed):
    """Default fake_vicon bottle + default target_node calibration/offset: TCP 0.4-0.6 m (static) from the
    UR5e base, never above the base, approach axis pointing away from it; also while carried."""
    config = tracker_config_from(default_values())
    m = BottleMotion("static") if seed is None else BottleMotion("carried", seed)
    _, P, Q = _sample(m, dt=0.05)
    for p_WO, q_WO in zip(P, Q, strict=True):
        p, q = compose_grasp_pose(config.T_bW, p_WO, q_WO, config.T_OG)
        radial = np.array([p[0], p[1], 0.0]) / np.linalg.norm(p[:2])
        if seed is None:
            assert 0.4 <= np.linalg.norm(p) <= 0.6
        else:
            assert 0.3 <= np.linalg.norm(p) <= 0.75  # UR5e reach: 0.85 m
        assert np.linalg.norm(p[:2]) >= 0.3
        assert quat.to_matrix(q)[:, 2] @ radial > 0.7


def test_config_yaml_holds_the_node_defaults():
    values = yaml.safe_load(config_file("fake_vicon.yaml").read_text())["/**"]["ros__parameters"]
    assert values == {spec.name: spec.default for spec in PARAMS}


# ------------------------------------------------------------------------------- the node


class _Recorder:
    def __init__(self, ctx, *nodes, pose_topic=TOPIC):
        self.executor = SingleThreadedExecutor(context=ctx)
        self.node = Node("recorder", context=ctx)
        self.poses: list[PoseStamped] = []
        self.node.create_subscription(PoseStamped, pose_topic, self.poses.append, sensor_qos(100))
        self.nodes = [*nodes, self.node]
        for n in self.nodes:
            self.executor.add_node(n)

    def spin_until(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if predicate():
                return True
        return predicate()

    def close(self):
        self.executor.shutdown(timeout_sec=0.1)
        for n in self.nodes:
            n.destroy_node()


def _vicon(ctx, **params):
    return FakeVicon(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_node_publishes_like_opt4smart_by_default_rate_frame_map_and_reliable_depth_10(ros_context):
    vicon = FakeVicon(context=ros_context)
    rec = _Recorder(ros_context, vicon)
    try:
        assert rec.spin_until(lambda: rec.poses, 10.0)
        n0 = len(rec.poses)
        assert rec.spin_until(lambda: len(rec.poses) >= n0 + 50, 10.0)
        # 200 Hz: the timer's period; the stamps (the publish times) never come faster than it. A busy
        # machine only makes them slower, which is no fault of the node's.
        assert vicon._timer.timer_period_ns == 5_000_000
        stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in rec.poses[n0:]])
        assert np.median(np.diff(stamps)) >= 0.85 / 200.0
        msg = rec.poses[-1]
        assert msg.header.frame_id == "map"  # OPT4SMART's world_frame default, copied by tf2::doTransform
        p = msg.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], [0.5, 0.0, 0.1])
        assert msg.pose.orientation.w == 1.0
        (info,) = [i for i in rec.node.get_publishers_info_by_topic(TOPIC) if i.node_name == "fake_vicon"]
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        assert info.topic_type == "geometry_msgs/msg/PoseStamped"
        assert vicon._pub.qos_profile.depth == 10  # (depth is not part of the discovery data)
    finally:
        rec.close()


def test_node_as_dasc_publishes_transform_stamped_and_pose_on_the_pose_subtopic_only(ros_context):
    """A PoseStamped subscriber on vicon/<s>/<seg> (the mistake: assuming every bridge sends PoseStamped
    there) never receives anything from dasc-lab's bridge: the types do not match."""
    import rclpy
    from rclpy.context import Context

    vicon = _vicon(ros_context, bridge="dasc")
    rec = _Recorder(ros_context, vicon, pose_topic=TOPIC + "/pose")
    tfs: list[TransformStamped] = []
    rec.node.create_subscription(TransformStamped, TOPIC, tfs.append, sensor_qos(100))
    # The mistaken client, in its own participant (one participant cannot hold two types on one topic).
    other = Context()
    rclpy.init(context=other, domain_id=ros_context.get_domain_id())
    wrong = Node("pose_client", context=other)
    wrong_poses: list[PoseStamped] = []
    wrong.create_subscription(PoseStamped, TOPIC, wrong_poses.append, sensor_qos(100))
    wrong_exec = SingleThreadedExecutor(context=other)
    wrong_exec.add_node(wrong)
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (len(tfs) >= 20 and len(rec.poses) >= 20):
            rec.executor.spin_once(timeout_sec=0.005)
            wrong_exec.spin_once(timeout_sec=0.0)
        assert len(tfs) >= 20 and len(rec.poses) >= 20
        for _ in range(100):  # it had the same time to receive
            wrong_exec.spin_once(timeout_sec=0.002)
            rec.executor.spin_once(timeout_sec=0.0)
        assert not wrong_poses  # the PoseStamped subscriber on the transform topic: nothing, ever
        tf = tfs[-1]
        assert tf.header.frame_id == "vicon/world" and tf.child_frame_id == "vicon/bottle/bottle"
        np.testing.assert_allclose([tf.transform.translation.x, tf.transform.translation.z], [0.5, 0.1])
        assert rec.poses[-1].header.frame_id == "vicon/world"
        mine = [i for i in rec.node.get_publishers_info_by_topic(TOPIC) if i.node_name == "fake_vicon"]
        assert [i.topic_type for i in mine] == ["geometry_msgs/msg/TransformStamped"]
    finally:
        wrong_exec.shutdown(timeout_sec=0.1)
        wrong.destroy_node()
        rclpy.try_shutdown(context=other)
        rec.close()


def test_node_as_mct_relay_publishes_nan_orientation_in_frame_world_while_occluded(ros_context):
    vicon = _vicon(ros_context, bridge="mct", scenario="occluded", occlusion_start_s=0.0,
                   occlusion_period_s=100.0, occlusion_duration_s=50.0)
    rec = _Recorder(ros_context, vicon)
    try:
        assert rec.spin_until(lambda: len(rec.poses) >= 5, 10.0)
        o = rec.poses[-1].pose.orientation
        assert all(math.isnan(v) for v in (o.x, o.y, o.z, o.w))
        assert math.isfinite(rec.poses[-1].pose.position.x) and rec.poses[-1].header.frame_id == "world"
        assert vicon._pub.qos_profile.depth == 1
    finally:
        rec.close()


def test_node_refuses_rate_outside_range_and_unknown_scenario(ros_context):
    vicon = FakeVicon(context=ros_context)
    try:
        for param in (Parameter("rate_hz", value=300.0), Parameter("scenario", value="flying"),
                      Parameter("bridge", value="dasc")):
            (result,) = vicon.set_parameters([param])
            assert not result.successful and result.reason
        assert vicon.get_parameter("rate_hz").value == 200.0
        assert vicon.motion.scenario == "static" and vicon.bridge.name == "opt4smart"
        (result,) = vicon.set_parameters([Parameter("scenario", value="carried")])
        assert result.successful and vicon.motion.scenario == "carried"
    finally:
        vicon.destroy_node()


def test_node_as_dasc_publishes_nothing_during_occlusion(ros_context):
    vicon = _vicon(ros_context, bridge="dasc", scenario="occluded", occlusion_start_s=0.0,
                   occlusion_period_s=100.0, occlusion_duration_s=50.0)
    rec = _Recorder(ros_context, vicon, pose_topic=TOPIC + "/pose")
    try:
        rec.spin_until(lambda: False, 0.5)
        assert vicon.published_count == 0 and not rec.poses
    finally:
        rec.close()


def test_fake_vicon_drives_target_node_to_the_composed_grasp_pose(ros_context):
    vicon = FakeVicon(context=ros_context)
    # the calibrated grasp as composed (the bottle's symmetry turns it about the axis: test_grasp_symmetry)
    target = TargetNode(context=ros_context,
                        parameter_overrides=[Parameter("object_symmetry_axis", value=[0.0, 0.0, 0.0])])
    rec = _Recorder(ros_context, vicon, target)
    grasps: list[PoseStamped] = []
    rec.node.create_subscription(PoseStamped, TARGET_TOPIC, grasps.append, 10)
    try:
        assert rec.spin_until(lambda: len(grasps) >= 5, 10.0)
        assert target.state is State.TRACKING and not target.dropped
        config = tracker_config_from(default_values())
        p_expected, q_expected = compose_grasp_pose(config.T_bW, [0.5, 0.0, 0.1], quat.IDENTITY, config.T_OG)
        o, p = grasps[-1].pose.orientation, grasps[-1].pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], p_expected, atol=1e-12)
        assert quat.distance([o.w, o.x, o.y, o.z], q_expected) < 1e-7
    finally:
        rec.close()
