"""ds_node over DDS: wiring only (messages in → the controller's twist out, status, parameters, markers, shutdown).

The decisions themselves (staleness to the cycle, limits, frames, faults) are tested with a fake clock in
test_ds_controller.py; deadlines here are generous and there are no upper time bounds."""

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.ros.conversions import make_pose_stamped, make_twist_stamped, twist_to_arrays
from coupled_ds_ros.ros.ds_node import DsNode
from coupled_ds_ros.ros.interfaces import sensor_qos
from coupled_ds_ros.ros.status import status_qos

P_G = np.array([0.55, 0.05, 0.25])
Q_G = quat.exp(np.array([0.0, 0.6, 0.2]))


class Rig:
    """ds_node plus a probe node that plays target_node and ik_node."""

    def __init__(self, ctx, ds, overrides=(), unstamped=False):
        params = [Parameter(k, value=v) for k, v in overrides]
        if unstamped:
            params.append(Parameter("publish_unstamped", value=True))
        self.ds_node = DsNode(ds=ds, context=ctx, parameter_overrides=params)
        self.probe = Node("probe", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.ds_node)
        self.ex.add_node(self.probe)
        self.pub_target = self.probe.create_publisher(PoseStamped, "/coupled_ds/target", 10)
        self.pub_target_twist = self.probe.create_publisher(TwistStamped, "/coupled_ds/target_twist", 10)
        self.pub_ee = self.probe.create_publisher(PoseStamped, "/coupled_ds/ee_pose", 10)
        self.twists = []
        self.status = []
        msg_type = Twist if unstamped else TwistStamped
        self.probe.create_subscription(msg_type, "/coupled_ds/twist", self.twists.append, sensor_qos(100))
        self.probe.create_subscription(String, "/ds_node/status", lambda m: self.status.append(m.data), status_qos())
        assert self.spin_until(lambda: self.pub_ee.get_subscription_count() >= 1 and len(self.twists) > 0)

    def spin_until(self, predicate, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.ex.spin_once(timeout_sec=0.002)
            if predicate():
                return True
        return False

    def send(self, p_E, q_E, p_G=P_G, q_G=Q_G, v_G=None, w_G=None):
        stamp = self.probe.get_clock().now().to_msg()
        self.pub_target.publish(make_pose_stamped("base_link", stamp, p_G, q_G))
        if v_G is not None:
            self.pub_target_twist.publish(make_twist_stamped("base_link", stamp, v_G, w_G))
        self.pub_ee.publish(make_pose_stamped("base_link", stamp, p_E, q_E))

    def latest_twist(self):
        msg = self.twists[-1]
        lin, ang = twist_to_arrays(msg if isinstance(msg, Twist) else msg.twist)
        return np.concatenate([lin, ang])

    def close(self):
        self.ex.shutdown()
        self.ds_node.destroy_node()
        self.probe.destroy_node()


@pytest.fixture
def rig(ros_context, default_ds):
    r = Rig(ros_context, default_ds)
    yield r
    r.close()


def test_waits_for_a_target_and_publishes_zeros_meanwhile(rig):
    assert rig.spin_until(lambda: rig.status)
    assert rig.status[-1] == State.WAITING_FOR_TARGET.value
    assert np.all(rig.latest_twist() == 0.0)


def test_pose_in_gives_the_controllers_twist_out_in_the_base_frame(rig, default_ds):
    demo = default_ds.demo
    p_E = P_G + quat.rotate(Q_G, demo.x[30])
    q_E = quat.mul(Q_G, demo.q[30])
    v_G, w_G = np.array([0.05, -0.02, 0.0]), np.array([0.0, 0.0, 0.3])
    for _ in range(3):
        rig.send(p_E, q_E, v_G=v_G, w_G=w_G)
        rig.spin_until(lambda: False, 0.02)
    n = len(rig.twists)
    assert rig.spin_until(lambda: len(rig.twists) > n + 2)
    reference = DsController(default_ds, DsConfig())  # the same inputs, straight into a controller
    reference.on_target(0.0, "base_link", P_G, Q_G)
    reference.on_target_twist(0.0, "base_link", v_G, w_G)
    reference.on_ee_pose(0.0, "base_link", p_E, q_E)
    expected = reference.step(0.0).twist_base
    np.testing.assert_allclose(rig.latest_twist(), expected, atol=1e-9)
    assert np.linalg.norm(expected[:3]) > 0.05  # a real motion, not a trivial zero
    assert rig.twists[-1].header.frame_id == "base_link"
    assert rig.ds_node.state == State.TRACKING and rig.status[-1] == State.TRACKING.value
    # A parameter change reaches the controller.
    assert rig.ds_node.set_parameters([Parameter("use_target_twist", value=False)])[0].successful
    assert rig.ds_node.controller.config.use_target_twist is False


def test_stale_inputs_give_zero_twist_and_status(rig):
    rig.send(P_G + np.array([0.1, 0.1, 0.1]), Q_G)
    assert rig.spin_until(lambda: rig.ds_node.state == State.TRACKING)
    # nothing is sent any more: the inputs go stale
    assert rig.spin_until(lambda: rig.status and rig.status[-1] == State.STALE_INPUT.value, 10.0)
    n = len(rig.twists)
    assert rig.spin_until(lambda: len(rig.twists) > n + 2)
    assert np.all(rig.latest_twist() == 0.0)


def test_non_finite_inputs_are_ignored_and_do_not_reach_the_twist(rig):
    rig.send(P_G + np.array([0.1, 0.0, 0.0]), Q_G)
    assert rig.spin_until(lambda: rig.ds_node.state == State.TRACKING)
    stamp = rig.probe.get_clock().now().to_msg()
    rig.pub_target.publish(make_pose_stamped("base_link", stamp, np.array([np.nan, 0, 0]), Q_G))
    rig.pub_ee.publish(make_pose_stamped("base_link", stamp, P_G, np.zeros(4)))
    rig.spin_until(lambda: False, 0.05)
    assert np.all(np.isfinite(rig.ds_node.controller.target[0]))
    assert rig.ds_node.controller.rejected["target"] >= 1 and rig.ds_node.controller.rejected["ee_pose"] >= 1
    assert all(np.all(np.isfinite(twist_to_arrays(m.twist)[0])) for m in rig.twists)


def test_converged_status_at_the_grasp_pose(rig):
    rig.send(P_G, Q_G)
    assert rig.spin_until(lambda: rig.ds_node.state == State.CONVERGED)
    assert np.linalg.norm(rig.latest_twist()) < 1e-9


def test_invalid_parameters_are_refused_with_the_reason(rig):
    results = rig.ds_node.set_parameters([Parameter("max_linear_speed_m_s", value=-1.0)])
    assert not results[0].successful and results[0].reason
    results = rig.ds_node.set_parameters([Parameter("target_timeout_s", value="soon")])
    assert not results[0].successful
    assert rig.ds_node.params["max_linear_speed_m_s"] == 0.25
    assert rig.ds_node.set_parameters([Parameter("max_linear_speed_m_s", value=0.1)])[0].successful
    assert rig.ds_node.params["max_linear_speed_m_s"] == 0.1
    # A frame that would break the loop (ik_node rejects twists in another frame) is refused where it is set.
    result = rig.ds_node.set_parameters([Parameter("base_frame", value="world")])[0]
    assert not result.successful and "read-only" in result.reason
    assert rig.ds_node.params["base_frame"] == "base_link"


def test_shutdown_publishes_zero_twist(rig):
    rig.send(P_G + np.array([0.2, 0.0, 0.0]), Q_G)
    assert rig.spin_until(lambda: np.linalg.norm(rig.latest_twist()) > 0)  # moving
    rig.ex.remove_node(rig.ds_node)  # no more timer ticks: only stop_for_exit() publishes now
    rig.ds_node.stop_for_exit()
    # Messages from one publisher arrive in order: the last one must be the zero twist.
    assert rig.spin_until(lambda: np.all(rig.latest_twist() == 0.0), 2.0)


def test_unstamped_twist_option(ros_context, default_ds):
    r = Rig(ros_context, default_ds, unstamped=True)
    try:
        r.send(P_G + np.array([0.1, 0.1, 0.0]), Q_G)
        assert r.spin_until(lambda: r.ds_node.state == State.TRACKING)
        n = len(r.twists)
        assert r.spin_until(lambda: len(r.twists) > n + 2)
        assert isinstance(r.twists[-1], Twist) and np.linalg.norm(r.latest_twist()) > 0
    finally:
        r.close()


def test_start_up_fails_clearly_on_a_bad_model_file(ros_context, tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a model")
    with pytest.raises(ValueError, match=r"bad\.npz"):
        DsNode(context=ros_context, parameter_overrides=[Parameter("model_path", value=str(bad))])


# ------------------------------------------------------------------------------------ markers


def test_markers_predicted_path_and_field_on_request(ros_context, default_ds):
    from std_srvs.srv import Trigger
    from visualization_msgs.msg import Marker, MarkerArray

    r = Rig(ros_context, default_ds, overrides=[("markers_rate_hz", 10.0)])
    try:
        arrays = []
        r.probe.create_subscription(MarkerArray, "/coupled_ds/markers", arrays.append, 10)
        demo = default_ds.demo
        p_E, q_E = P_G + quat.rotate(Q_G, demo.x[0]), quat.mul(Q_G, demo.q[0])
        ticks_before = r.ds_node.ticks

        def keep_sending():
            r.send(p_E, q_E)
            return any(m.ns == "predicted_path" for a in arrays for m in a.markers) and len(arrays) >= 3

        assert r.spin_until(keep_sending, timeout_s=5.0)
        path = next(m for a in arrays for m in a.markers if m.ns == "predicted_path")
        assert path.type == Marker.LINE_STRIP and path.header.frame_id == "base_link"
        first = np.array([path.points[0].x, path.points[0].y, path.points[0].z])
        np.testing.assert_allclose(first, p_E, atol=1e-9)
        assert len(path.points) == round(2.0 / 0.02) + 1  # markers_horizon_s / markers_dt_s
        assert sum(m.ns == "grasp_frame" for m in arrays[-1].markers) == 3
        # Computed in the worker thread (not in the twist tick), in a few ms.
        assert r.ds_node.markers.alive and r.ds_node.ticks > ticks_before
        assert 0 < len(r.ds_node.markers.compute_s)

        client = r.probe.create_client(Trigger, "/ds_node/publish_field")
        assert client.wait_for_service(timeout_sec=2.0)
        for _ in range(20):  # the worker may be drawing the path right then: "busy, try again", as a user would
            future = client.call_async(Trigger.Request())
            assert r.spin_until(future.done)
            if "busy" not in future.result().message:
                break
            r.spin_until(lambda: False, timeout_s=0.2)
        assert future.result().success, future.result().message
        assert r.spin_until(lambda: any(m.ns == "vector_field" for a in arrays for m in a.markers))
        field = next(m for a in arrays for m in a.markers if m.ns == "vector_field")
        assert field.type == Marker.LINE_LIST and len(field.points) == 2 * 6**3

        # 0 switches the markers off at run time.
        assert r.ds_node.set_parameters([Parameter("markers_rate_hz", value=0.0)])[0].successful
        r.spin_until(lambda: False, timeout_s=0.3)
        n = len(arrays)
        r.spin_until(lambda: r.send(p_E, q_E) and False, timeout_s=0.5)
        assert len(arrays) == n
    finally:
        r.close()


def test_config_yaml_holds_every_parameter_with_its_default():
    import yaml

    from coupled_ds_ros.paths import config_file
    from coupled_ds_ros.ros.ds_node import PARAMS

    (section,) = yaml.safe_load(config_file("ds_node.yaml").read_text()).values()
    data = section["ros__parameters"]
    assert data == {s.name: s.default for s in PARAMS}
