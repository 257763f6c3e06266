"""ik_node over DDS: wiring only (joint states + twist in → the supervisor's command out, ee pose, gripper topic,
services, parameters, the robot_description policy, shutdown). Every decision is tested with a fake clock in
test_ik_supervisor.py; deadlines here are generous and there are no upper time bounds."""

import math
import time

import numpy as np
import pytest
import rclpy
import yaml
from conftest import closing_factory
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics, DlsIkController, example_robot_data_urdf
from coupled_ds_ros.paths import config_file, urdf_file
from coupled_ds_ros.ros.conversions import fill_pose, fill_twist
from coupled_ds_ros.ros.ik_node import PARAM_SPECS, IkNode
from coupled_ds_ros.ros.ik_params import dls_config_from
from coupled_ds_ros.ros.status import status_qos

Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])
TWIST = np.array([0.03, -0.02, 0.01, 0.05, 0.0, -0.1])  # [m/s; rad/s], base frame
FAST_RAMP = 1000.0  # rad/s²: the ramp reaches the DLS output in one 2 ms cycle


def joint_state(q, names=UR_JOINT_NAMES, extra=True):
    msg = JointState()
    msg.name = list(names)
    order = [UR_JOINT_NAMES.index(n) for n in names]
    msg.position = [float(q[i]) for i in order]
    if extra:  # the sim and many drivers also publish the gripper joint
        msg.name.append("robotiq_85_left_knuckle_joint")
        msg.position.append(0.0)
    return msg


def twist_msg(twist, frame="base_link"):
    """Unstamped here; the harness stamps it with the current time when it sends it."""
    msg = TwistStamped()
    msg.header.frame_id = frame
    fill_twist(msg.twist, twist[:3], twist[3:])
    return msg


def target_msg(p, q_wxyz):
    msg = PoseStamped()
    msg.header.frame_id = "base_link"
    fill_pose(msg.pose, p, q_wxyz)
    return msg


class Harness:
    """The node under test plus a test node that streams inputs at 100 Hz and records outputs."""

    def __init__(self, ctx, **params):
        params.setdefault("joint_accel_limit_rad_s2", FAST_RAMP)
        params.setdefault("resume_after_s", 0.0)
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = IkNode(context=ctx, parameter_overrides=overrides)
        self.io = rclpy.create_node("ik_node_test_io", context=ctx)
        self.js_pub = self.io.create_publisher(JointState, "/joint_states", 10)
        self.twist_pub = self.io.create_publisher(TwistStamped, "/coupled_ds/twist", 10)
        self.target_pub = self.io.create_publisher(PoseStamped, "/coupled_ds/target", 10)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.description_pub = self.io.create_publisher(String, "/robot_description", latched)
        self.commands, self.gripper, self.status, self.ee = [], [], [], []
        topic = ("/forward_position_controller/commands" if params.get("command_interface") == "position"
                 else "/forward_velocity_controller/commands")
        self.io.create_subscription(Float64MultiArray, topic,
                                    lambda m: self.commands.append((time.monotonic(), list(m.data))), 100)
        self.io.create_subscription(Float64MultiArray, "/gripper_controller/commands",
                                    lambda m: self.gripper.append(list(m.data)), 10)
        self.io.create_subscription(String, "/ik_node/status", lambda m: self.status.append(m.data), status_qos())
        self.io.create_subscription(PoseStamped, "/coupled_ds/ee_pose", self.ee.append, 100)
        self.rearm = self.io.create_client(Trigger, "/ik_node/rearm")
        # What the streaming timer sends (None = nothing); tests change these.
        self.js: JointState | None = joint_state(Q0)
        self.twist: TwistStamped | None = None
        self.target: PoseStamped | None = None
        self.last_twist_sent_s = None
        self.io.create_timer(0.01, self._stream)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.io)

    def _stream(self):
        if self.js is not None:
            self.js_pub.publish(self.js)
        if self.twist is not None:
            self.twist.header.stamp = self.io.get_clock().now().to_msg()
            self.twist_pub.publish(self.twist)
            self.last_twist_sent_s = time.monotonic()
        if self.target is not None:
            self.target_pub.publish(self.target)

    def spin_until(self, predicate, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if predicate():
                return True
        return False

    def spin_for(self, duration_s):
        self.spin_until(lambda: False, duration_s)

    def last_command(self):
        return np.array(self.commands[-1][1]) if self.commands else None

    def moving(self):
        return self.commands and np.any(np.abs(self.commands[-1][1]) > 1e-6)

    def stopped(self):
        return self.commands and not np.any(self.commands[-1][1])

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.io.destroy_node()


@pytest.fixture
def make(ros_context):
    yield from closing_factory(lambda **params: Harness(ros_context, **params))


def reference_command(q, twist, **params):
    """What the controller gives for one cycle from rest, with the node's default parameters."""
    values = {s.name: s.default for s in PARAM_SPECS}
    values["joint_accel_limit_rad_s2"] = FAST_RAMP
    values.update(params)
    kin = ArmKinematics.from_default()
    return DlsIkController(kin, dls_config_from(values)).step(q, twist, 1.0 / values["rate_hz"])


# ------------------------------------------------------------------------------------ motion


def test_commands_equal_the_controller_output_and_the_ee_pose_is_published(make):
    h = make()
    shuffled = ("wrist_2_joint", "elbow_joint", "shoulder_pan_joint", "wrist_3_joint", "shoulder_lift_joint",
                "wrist_1_joint")
    h.js = joint_state(Q0, names=shuffled)
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving)
    h.spin_for(0.05)
    np.testing.assert_allclose(h.last_command(), reference_command(Q0, TWIST), atol=1e-12)
    assert len(h.commands[-1][1]) == 6 and h.status[-1] == "TRACKING"
    p, q = ArmKinematics.from_default().fk(Q0)
    assert h.spin_until(lambda: h.ee)
    pose = h.ee[-1].pose
    np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], p, atol=1e-12)
    np.testing.assert_allclose([pose.orientation.w, pose.orientation.x, pose.orientation.y,
                                pose.orientation.z], q, atol=1e-12)
    assert h.ee[-1].header.frame_id == "base_link"


def test_refused_inputs_stop_the_arm_and_are_counted(make):
    h = make()
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving)
    h.twist = twist_msg(TWIST, frame="world")
    assert h.spin_until(lambda: h.stopped() and h.status[-1] == "STALE_INPUT", 5.0)
    assert h.node.supervisor.rejected["twist"] > 0
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving, 5.0)
    bad = joint_state(Q0)
    bad.position[2] = math.nan
    h.js = bad
    assert h.spin_until(lambda: h.stopped() and h.status[-1] == "STALE_INPUT", 5.0)
    assert h.node.supervisor.rejected["joint_states"] > 0


def test_no_motion_is_commanded_before_the_graph_check_after_the_discovery_settle_time(make):
    t_start_s = time.monotonic()
    h = make(startup_graph_wait_s=1.5)
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving, 15.0)
    first_moving_s = next(t for t, c in h.commands if np.any(np.abs(c) > 1e-6))
    assert first_moving_s - t_start_s >= 1.5  # received: sent after the wait at the earliest


def test_an_ik_node_started_beside_another_commander_never_moves_and_reports_fault(make):
    """A second ik_node started beside a running one: the other publisher exists before this node starts."""
    h = make(startup_graph_wait_s=1.0)
    other = h.io.create_publisher(Float64MultiArray, "/forward_velocity_controller/commands", 10)
    h.io.create_timer(0.01, lambda: other.publish(Float64MultiArray(data=[0.0] * 6)))
    h.twist = twist_msg(TWIST)
    assert h.spin_until(lambda: h.node.state.value == "FAULT", 15.0)
    assert "another publisher on /forward_velocity_controller/commands: /ik_node_test_io" in h.node.supervisor.reason
    h.spin_for(1.0)
    mine = [c for _, c in h.commands if len(c) == 6 and np.any(np.abs(c) > 1e-6)]
    assert mine == []  # neither before the check nor after it


def test_shutdown_publishes_zeros(make):
    h = make()
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving)
    h.executor.remove_node(h.node)  # as after Ctrl-C: no more timer cycles, only stop_for_exit
    n_before = len(h.commands)
    h.node.stop_for_exit()
    assert h.spin_until(lambda: len(h.commands) >= n_before + 5, 5.0)
    h.spin_for(0.1)  # commands already in flight before the shutdown arrive first
    assert all(not any(c) for _, c in h.commands[-5:])


def test_destroying_the_node_publishes_zeros_too(make):
    h = make()
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving)
    h.executor.remove_node(h.node)
    n_before = len(h.commands)
    h.node.destroy_node()
    assert h.spin_until(lambda: len(h.commands) > n_before and not any(h.commands[-1][1]), 5.0)
    h.spin_for(0.1)
    assert not any(h.commands[-1][1])


def test_position_interface_publishes_positions_on_the_position_controller_topic(make):
    h = make(command_interface="position")
    h.twist = twist_msg(TWIST)
    # held at Q0 until the start-up graph check (startup_graph_wait_s), then moving
    assert h.spin_until(lambda: h.commands and np.abs(h.last_command() - Q0).max() > 0, 10.0)
    cmd = h.last_command()
    assert np.abs(cmd - Q0).max() < 0.1  # positions near Q0
    h.executor.remove_node(h.node)
    h.node.stop_for_exit()
    h.spin_for(0.2)
    np.testing.assert_allclose(h.last_command(), cmd, atol=0.01)  # holds a position, never zeros


# ------------------------------------------------------------------------------------- grasp


def _converge(h):
    p, q = ArmKinematics.from_default().fk(Q0)
    h.target = target_msg(p, q)
    h.twist = twist_msg(np.zeros(6))


def test_converging_closes_the_gripper_on_its_topic_and_rearm_opens_it(make):
    h = make(grasp_dwell_s=0.05)
    _converge(h)
    assert h.spin_until(lambda: h.status and h.status[-1] == "GRASPED", 10.0)
    # the close, re-sent every resend period until the controller is known to have it (TopicGripper)
    assert h.gripper and all(g == [ROBOTIQ_2F85_CLOSED_RAD] for g in h.gripper)
    assert h.rearm.wait_for_service(timeout_sec=5.0)
    future = h.rearm.call_async(Trigger.Request())
    assert h.spin_until(future.done, 5.0)
    assert future.result().success and "GRASPED" in future.result().message
    assert h.spin_until(lambda: h.gripper[-1] == [0.0], 5.0)  # open command


def test_a_failed_gripper_backend_is_a_fault_with_zeros(make):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    h = make(grasp_dwell_s=0.05, gripper_backend="socket", gripper_port=port, gripper_timeout_s=0.5)
    _converge(h)
    assert h.spin_until(lambda: h.status and h.status[-1] == "FAULT", 10.0)
    assert "connection refused" in h.node.supervisor.reason
    h.twist = twist_msg(TWIST)
    h.spin_for(0.1)
    assert h.status[-1] == "FAULT" and h.stopped()


# -------------------------------------------------------------------------------- parameters


def test_invalid_parameters_are_refused_with_the_reason_and_old_values_kept(make):
    h = make()
    node = h.node
    for name, value, reason in [
        ("joint_speed_limit_rad_s", 4.0, "out of range"),
        ("command_timeout_s", -1.0, "out of range"),
        ("tip_frame", "no_such_frame", "read-only"),
        ("base_frame", "world", "read-only"),
        ("robot_description", "<robot name='broken'>", "read-only"),
        ("gripper_backend", "carrier_pigeon", "not one of"),
        ("workspace_min_xyz", [0.0, 0.0], "3 values"),
        ("workspace_max_xyz", [-2.0, 0.9, 1.2], "empty workspace"),
    ]:
        old = node.params[name]
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert result.reason and reason in result.reason, (name, result.reason)
        assert node.params[name] == old
    assert node.set_parameters([Parameter("joint_speed_limit_rad_s", value=1.0)])[0].successful
    assert node.controller.config.joint_speed_limit_rad_s == 1.0


def test_use_sim_time_cannot_be_switched_on_while_the_arm_moves(make):
    """Switching the clock to a /clock that nobody publishes would stop the command stream: refused."""
    h = make()
    h.twist = twist_msg(TWIST)
    assert h.spin_until(h.moving)
    result = h.node.set_parameters([Parameter("use_sim_time", value=True)])[0]
    assert not result.successful and "use_sim_time" in result.reason
    n = len(h.commands)
    assert h.spin_until(lambda: len(h.commands) > n + 20, 5.0)  # the stream goes on


@pytest.mark.parametrize("tip_frame, reason", [("no_such_frame", "not in the model")])
def test_a_bad_model_parameter_fails_at_start_up_with_the_reason(ros_context, tip_frame, reason):
    with pytest.raises(ValueError, match=reason):
        IkNode(context=ros_context, parameter_overrides=[Parameter("tip_frame", value=tip_frame)])


@pytest.mark.parametrize("arm", ["ur10", "ur5"])
def test_robot_description_parameter_overrides_the_model(make, arm):
    xml = example_robot_data_urdf(arm).read_text()
    h = make(robot_description=xml)
    assert h.node.model_origin == "parameter robot_description"
    h.twist = twist_msg(TWIST)
    assert h.spin_until(lambda: h.moving() and h.ee, 10.0)
    h.spin_for(0.05)
    kin = ArmKinematics.from_example_robot_data(arm)
    p, _ = kin.fk(Q0)
    pose = h.ee[-1].pose.position
    np.testing.assert_allclose([pose.x, pose.y, pose.z], p, atol=1e-12)


def test_a_foreign_robot_description_on_the_topic_is_refused_with_the_difference(make):
    h = make()
    h.description_pub.publish(String(data=example_robot_data_urdf("ur10").read_text()))
    h.spin_for(1.0)
    assert h.node.model_origin.endswith("ur5e.urdf")
    h.description_pub.publish(String(data=urdf_file("ur5e.urdf").read_text()))
    assert h.spin_until(lambda: h.node.model_origin == "topic robot_description", 10.0)


def test_config_yaml_holds_every_parameter_with_its_default():
    (section,) = yaml.safe_load(config_file("ik_node.yaml").read_text()).values()
    data = section["ros__parameters"]
    defaults = {s.name: s.default for s in PARAM_SPECS}
    assert set(data) == set(defaults)
    for name, default in defaults.items():
        assert data[name] == pytest.approx(default) if isinstance(default, float) else data[name] == default, name
        assert type(data[name]) is type(default), name


def test_sigint_to_the_executable_publishes_zeros_before_exit(ros_context):
    """`python -m coupled_ds_ros.ros.ik_node` as a process: Ctrl-C leaves zeros as the last command."""
    import os
    import signal
    import subprocess
    import sys

    io = rclpy.create_node("ik_node_sigint_io", context=ros_context)
    commands = []
    io.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                           lambda m: commands.append(list(m.data)), 100)
    js_pub = io.create_publisher(JointState, "/joint_states", 10)
    twist_pub = io.create_publisher(TwistStamped, "/coupled_ds/twist", 10)
    def stream():
        twist = twist_msg(TWIST)
        twist.header.stamp = io.get_clock().now().to_msg()
        js_pub.publish(joint_state(Q0))
        twist_pub.publish(twist)

    io.create_timer(0.01, stream)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(io)
    proc = subprocess.Popen([sys.executable, "-m", "coupled_ds_ros.ros.ik_node"], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (commands and any(commands[-1])):
            executor.spin_once(timeout_sec=0.01)
        assert commands and any(commands[-1]), "the process never commanded motion"
        proc.send_signal(signal.SIGINT)
        while time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        assert proc.wait(timeout=5.0) == 0
        assert not any(commands[-1])
    finally:
        if proc.poll() is None:
            proc.kill()
        output = proc.communicate(timeout=5.0)[0].decode()
        executor.shutdown(timeout_sec=1.0)
        io.destroy_node()
    assert "Traceback" not in output, output
