"""ur5e_sim: persisting commands, limits, pushes, gripper; and a closed loop with ik_node."""

import json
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
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD
from coupled_ds_ros.control.ik_supervisor import TICK_GAP_PERIODS
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros.conversions import fill_pose, fill_twist, pose_to_arrays
from coupled_ds_ros.ros.ik_node import IkNode
from coupled_ds_ros.ros.status import status_qos
from coupled_ds_ros.sim.ur5e_sim import (
    DEFAULT_INITIAL_POSITIONS_RAD,
    GRIPPER_JOINT,
    PARAM_SPECS,
    PUSH_DURATION_S,
    PUSH_MAX_JOINT_RAD,
    Ur5eSim,
    tcp_translation_to_joints,
)

Q0 = np.array(DEFAULT_INITIAL_POSITIONS_RAD)
DT = 0.002


class SimHarness:
    def __init__(self, ctx, **params):
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.sim = Ur5eSim(context=ctx, parameter_overrides=overrides)
        self.io = rclpy.create_node("sim_test_io", context=ctx)
        self.cmd_pub = self.io.create_publisher(Float64MultiArray, "/forward_velocity_controller/commands", 10)
        self.gripper_pub = self.io.create_publisher(Float64MultiArray, "/gripper_controller/commands", 10)
        self.joint_states: list[JointState] = []
        self.io.create_subscription(JointState, "/joint_states", self.joint_states.append, 100)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.sim)
        self.executor.add_node(self.io)

    def spin_until(self, predicate, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if predicate():
                return True
        return False

    def command(self, values):
        """Publish a velocity command and wait until the sim has taken or refused it."""
        seen = self.sim.commands_received + self.sim.rejected_commands
        self.cmd_pub.publish(Float64MultiArray(data=[float(v) for v in values]))
        assert self.spin_until(lambda: self.sim.commands_received + self.sim.rejected_commands > seen)

    def freeze(self):
        """Stop the sim's timer so a test can step it by hand (deterministic)."""
        self.executor.remove_node(self.sim)

    def close(self):
        self.executor.shutdown(timeout_sec=1.0)
        self.sim.destroy_node()
        self.io.destroy_node()


@pytest.fixture
def make(ros_context):
    yield from closing_factory(lambda **params: SimHarness(ros_context, **params))


def test_default_start_is_non_singular_with_the_tcp_in_front_and_tool_down(make):
    h = make()
    p, r = h.sim.tcp_pose()
    assert 0.35 <= p[0] <= 0.6 and 0.2 <= p[2] <= 0.5
    assert quat.to_matrix(r)[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.99
    J = h.sim.kinematics.jacobian(h.sim.kinematics.clamp_to_limits(Q0))
    assert np.linalg.svd(J, compute_uv=False)[-1] > 0.1


def test_last_command_persists_while_the_timer_runs(make):
    h = make()
    cmd = np.array([0.1, -0.05, 0.02, 0.0, 0.03, -0.2])
    h.command(cmd)
    q1, t1 = h.sim.q_rad, h.sim.sim_time_s
    assert h.spin_until(lambda: h.sim.sim_time_s > t1 + 0.2, 5.0)
    np.testing.assert_allclose(h.sim.q_rad - q1, cmd * (h.sim.sim_time_s - t1), atol=1e-12)
    np.testing.assert_array_equal(h.sim.command_rad_s, cmd)
    np.testing.assert_allclose(h.sim.qdot_rad_s, cmd, atol=1e-12)


def test_joint_states_carry_the_arm_and_the_gripper_joint(make):
    h = make()
    assert h.spin_until(lambda: h.joint_states, 3.0)
    msg = h.joint_states[-1]
    assert list(msg.name) == [*UR_JOINT_NAMES, GRIPPER_JOINT]
    assert len(msg.position) == 7 and len(msg.velocity) == 7
    np.testing.assert_allclose(msg.position[:6], Q0, atol=1e-12)


def test_bad_commands_are_ignored_and_the_previous_one_kept(make):
    h = make()
    good = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    h.command(good)
    h.command([1.0, 2.0, 3.0])
    h.command([math.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert h.sim.rejected_commands == 2 and h.sim.commands_received == 1
    np.testing.assert_array_equal(h.sim.command_rad_s, good)


def test_speed_above_the_limit_is_clamped_and_recorded(make):
    h = make()
    h.command([5.0, 0.0, 0.0, 0.0, 0.0, -1.0])
    h.freeze()
    q = h.sim.q_rad
    h.sim.step(DT)
    np.testing.assert_allclose(h.sim.q_rad - q, np.array([math.pi, 0, 0, 0, 0, -1.0]) * DT, atol=1e-12)
    assert h.sim.speed_violations == 1
    assert h.sim.max_joint_speed_rad_s == pytest.approx(5.0)  # what the arm was asked for
    assert h.sim.max_applied_speed_rad_s == pytest.approx(math.pi)  # what it did


def test_position_limits_clamp_the_joints(make):
    h = make()
    h.command([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    h.freeze()
    q = Q0.copy()
    q[2] = math.pi - 0.001
    h.sim.set_positions(q)
    for _ in range(10):
        h.sim.step(DT)
    assert h.sim.q_rad[2] == pytest.approx(math.pi)
    assert h.sim.qdot_rad_s[2] == 0.0
    assert h.sim.limit_hits > 0


def test_watchdog_stops_the_arm_when_commands_stop(make):
    h = make(command_watchdog_s=0.05)
    h.command([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    h.freeze()
    for _ in range(40):  # 80 ms without a new command
        h.sim.step(DT)
    np.testing.assert_array_equal(h.sim.command_rad_s, np.zeros(6))
    q = h.sim.q_rad
    h.sim.step(DT)
    np.testing.assert_array_equal(h.sim.q_rad, q)


def test_without_watchdog_the_command_persists_forever(make):
    h = make()
    h.command([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    h.freeze()
    for _ in range(1000):  # 2 s
        h.sim.step(DT)
    assert h.sim.qdot_rad_s[0] == pytest.approx(0.2)


def test_joint_push_from_parameters_is_applied_once_at_its_time_over_the_push_duration(make):
    dq = [0.0, 0.05, -0.05, 0.1, 0.0, 0.0]
    h = make(pushes=json.dumps([{"t_s": 0.01, "joint_rad": dq}]))
    h.freeze()
    for _ in range(4):
        h.sim.step(DT)
    np.testing.assert_array_equal(h.sim.q_rad, Q0)
    steps, prev, largest = 0, h.sim.q_rad, 0.0
    while steps < 1000 and not np.allclose(h.sim.q_rad, Q0 + dq, atol=1e-9):
        h.sim.step(DT)
        largest = max(largest, float(np.abs(h.sim.q_rad - prev).max()))
        prev, steps = h.sim.q_rad, steps + 1
    np.testing.assert_allclose(h.sim.q_rad, Q0 + dq, atol=1e-9)
    assert steps * DT == pytest.approx(PUSH_DURATION_S, abs=3 * DT)  # spread over the push, not a jump
    assert largest <= 0.1 / PUSH_DURATION_S * DT * 1.01
    for _ in range(100):
        h.sim.step(DT)
    np.testing.assert_allclose(h.sim.q_rad, Q0 + dq, atol=1e-9)  # and only once
    assert len(h.sim.pushes_applied) == 1 and not h.sim.pending_pushes


def test_cartesian_push_translates_the_tcp_and_keeps_its_orientation(make):
    h = make()
    h.freeze()
    p0, r0 = h.sim.tcp_pose()
    dp = np.array([0.0, 0.05, -0.03])
    h.sim.schedule_push(0.0, tcp_m=dp)
    for _ in range(round(PUSH_DURATION_S / DT) + 5):
        h.sim.step(DT)
    p, r = h.sim.tcp_pose()
    np.testing.assert_allclose(p - p0, dp, atol=2e-4)  # a linear joint-space path: the TCP ends where pushed
    assert quat.distance(r, r0) < 1e-5


def test_invalid_pushes_parameter_is_refused_with_the_reason(make):
    h = make()
    for text, reason in [("[{\"t_s\": 1.0}]", "one of"), ("not json", "not valid JSON"),
                         ("[{\"t_s\": 1.0, \"tcp_m\": [0.1, 0.0]}]", "needs 3 finite values")]:
        result = h.sim.set_parameters([Parameter("pushes", value=text)])[0]
        assert not result.successful and reason in result.reason, result.reason


def test_gripper_moves_toward_its_command_at_finite_speed_and_counts_closes(make):
    h = make(gripper_speed_rad_s=1.0)
    seen = h.sim.gripper_commands
    h.gripper_pub.publish(Float64MultiArray(data=[ROBOTIQ_2F85_CLOSED_RAD]))
    assert h.spin_until(lambda: h.sim.gripper_commands > seen)
    assert h.sim.gripper_close_commands == 1
    h.freeze()
    start = h.sim.gripper_position_rad
    for _ in range(100):  # 0.2 s
        h.sim.step(DT)
    assert h.sim.gripper_position_rad == pytest.approx(start + 0.2, abs=1e-9)
    for _ in range(500):
        h.sim.step(DT)
    assert h.sim.gripper_position_rad == pytest.approx(ROBOTIQ_2F85_CLOSED_RAD)


def test_config_yaml_holds_every_parameter_with_its_default():
    data = yaml.safe_load(config_file("ur5e_sim.yaml").read_text())["/**"]["ros__parameters"]
    defaults = {s.name: s.default for s in PARAM_SPECS}
    assert set(data) == set(defaults)
    for name, default in defaults.items():
        assert data[name] == (pytest.approx(default) if isinstance(default, float | list) else default), name


def test_closed_loop_with_ik_node_reaches_a_pose_and_closes_the_gripper_once(ros_context):
    """ur5e_sim + ik_node + a P-servo twist: the TCP reaches the target, then exactly one close."""
    sim = Ur5eSim(context=ros_context)
    ik = IkNode(context=ros_context, parameter_overrides=[Parameter("grasp_dwell_s", value=0.1),
                                                          Parameter("grasp_position_tolerance_m", value=0.005),
                                                          Parameter("post_grasp_lift_m", value=0.0)])  # held still
    io = rclpy.create_node("loop_io", context=ros_context)
    p0, r0 = sim.tcp_pose()
    p_goal = p0 + np.array([0.05, -0.04, 0.03])
    r_goal = quat.mul(quat.exp(np.array([0.0, 0.0, 0.1])), r0)  # 0.2 rad about base z
    ee = {}
    io.create_subscription(PoseStamped, "/coupled_ds/ee_pose", lambda m: ee.update(pose=pose_to_arrays(m.pose)), 10)
    twist_pub = io.create_publisher(TwistStamped, "/coupled_ds/twist", 10)
    target_pub = io.create_publisher(PoseStamped, "/coupled_ds/target", 10)

    def servo():
        target = PoseStamped()
        target.header.frame_id = "base_link"
        fill_pose(target.pose, p_goal, r_goal)
        target_pub.publish(target)
        if "pose" not in ee:
            return
        p, r = ee["pose"]
        v = 3.0 * (p_goal - p)
        w = 3.0 * 2.0 * quat.log(quat.mul(r_goal, quat.conj(r)))
        msg = TwistStamped()
        msg.header.frame_id = "base_link"
        msg.header.stamp = io.get_clock().now().to_msg()  # ik_node refuses unstamped twists
        fill_twist(msg.twist, v, w)
        twist_pub.publish(msg)

    io.create_timer(0.01, servo)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (sim, ik, io):
        executor.add_node(n)
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and ik.state.value != "GRASPED":
            executor.spin_once(timeout_sec=0.005)
        assert ik.state.value == "GRASPED"
        p, r = sim.tcp_pose()
        assert np.linalg.norm(p - p_goal) < 0.005 and quat.distance(r, r_goal) < 0.1
        t_grasp = sim.sim_time_s
        while sim.sim_time_s < t_grasp + 1.0 and time.monotonic() < deadline + 5.0:
            executor.spin_once(timeout_sec=0.005)
        assert sim.gripper_close_commands == 1
        assert sim.gripper_position_rad == pytest.approx(ROBOTIQ_2F85_CLOSED_RAD, abs=1e-6)
        assert np.all(sim.command_rad_s == 0.0)  # held still after the grasp
        assert sim.speed_violations == 0 and sim.rejected_commands == 0
        assert 0.0 < sim.max_joint_speed_rad_s <= math.pi
    finally:
        executor.shutdown(timeout_sec=1.0)
        for n in (sim, ik, io):
            n.destroy_node()


def test_velocity_commands_move_nothing_while_the_position_controller_is_active(ros_context):
    """A client streaming to forward_velocity_controller while forward_position_controller runs (a known
    set-up mistake on a UR) moves nothing, as the controller manager would have it."""
    h = SimHarness(ros_context, active_controller="forward_position_controller")
    try:
        h.cmd_pub.publish(Float64MultiArray(data=[0.5] * 6))
        assert h.spin_until(lambda: h.sim.inactive_commands > 0, 10.0)
        h.freeze()
        h.sim.step(0.1)
        np.testing.assert_allclose(h.sim.q_rad, Q0, atol=1e-12)
        h.sim._on_command(Float64MultiArray(data=(Q0 + 0.01).tolist()), "forward_position_controller")
        for _ in range(50):
            h.sim.step(DT)
        np.testing.assert_allclose(h.sim.q_rad, Q0 + 0.01, atol=1e-9)  # the position controller tracks
    finally:
        h.close()


def test_a_protective_stop_gives_hold_and_the_resume_never_jumps_above_the_acceleration_limit(ros_context):
    """ur5e_sim + ik_node over DDS: the sim freezes (protective stop) while its joint states stay fresh;
    ik_node goes to HOLD with at most one acceleration step commanded, and after the resume the commands
    ramp up by at most one acceleration step per cycle."""
    sim = Ur5eSim(context=ros_context)
    ik = IkNode(context=ros_context, parameter_overrides=[Parameter("follow_timeout_s", value=0.2),
                                                          Parameter("hold_s", value=0.2)])
    io = rclpy.create_node("hold_io", context=ros_context)
    twist_pub = io.create_publisher(TwistStamped, "/coupled_ds/twist", 10)
    status, commands = [], []
    io.create_subscription(String, "/ik_node/status", lambda m: status.append(m.data), status_qos())
    io.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                           lambda m: commands.append(np.array(m.data)), 1000)

    def stream():
        msg = TwistStamped()
        msg.header.frame_id = "base_link"
        msg.header.stamp = io.get_clock().now().to_msg()
        fill_twist(msg.twist, np.array([0.0, 0.05, 0.0]), np.zeros(3))
        twist_pub.publish(msg)

    io.create_timer(0.01, stream)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (sim, ik, io):
        executor.add_node(n)

    def spin_until(pred, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not pred():
            executor.spin_once(timeout_sec=0.005)
        return pred()

    try:
        assert spin_until(lambda: np.abs(sim.qdot_rad_s).max() > 0.02, 20.0)
        assert sim.set_parameters([Parameter("protective_stop", value=True)])[0].successful
        assert spin_until(lambda: status and status[-1] == "HOLD", 20.0)
        spin_until(lambda: False, 0.5)  # held, then probing
        held = len(commands)
        step = ik.params["joint_accel_limit_rad_s2"] / ik.params["rate_hz"]  # one cycle's acceleration step
        assert np.abs(commands[-1]).max() <= step * 1.0001  # what the arm finds when it resumes
        assert sim.set_parameters([Parameter("protective_stop", value=False)])[0].successful
        assert spin_until(lambda: status[-1] in ("TRACKING", "CONVERGED") and len(commands) > held + 200, 20.0)
        after = np.array(commands[held - 1:])
        # a ramp: the limiter steps by the time since its last tick, capped at TICK_GAP_PERIODS periods
        # (test_ik_timing checks the step against the elapsed time on a fake clock)
        assert np.abs(np.diff(after, axis=0)).max() <= TICK_GAP_PERIODS * step * 1.0001
        assert np.abs(after[-1]).max() > 0.01  # and the arm moves again
    finally:
        executor.shutdown(timeout_sec=1.0)
        for n in (sim, ik, io):
            n.destroy_node()


def test_a_tcp_push_lands_where_asked_away_from_singularities_and_never_swings_a_joint_round_near_one():
    from coupled_ds_ros.core.kinematics import ArmKinematics

    kin = ArmKinematics.from_default()
    q = Q0[[UR_JOINT_NAMES.index(n) for n in kin.joint_names]]  # model order
    p0, r0 = kin.fk(q)
    dp = np.array([0.0, 0.02, 0.03])
    dq = tcp_translation_to_joints(kin, q, dp)
    p1, r1 = kin.fk(q + dq)
    np.testing.assert_allclose(p1 - p0, dp, atol=1e-5)  # m
    assert quat.distance(r0, r1) < 1e-4  # rad: the orientation is kept
    # wrist 2 at 0: wrist singular; an 11.7 cm push across it asks more than any joint may give
    q_sing = q.copy()
    q_sing[kin.joint_names.index("wrist_2_joint")] = 0.0
    dq = tcp_translation_to_joints(kin, q_sing, np.array([0.0, 0.1, 0.06]))
    assert np.all(np.isfinite(dq)) and np.abs(dq).max() <= PUSH_MAX_JOINT_RAD + 1e-12
