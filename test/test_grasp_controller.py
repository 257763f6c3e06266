"""grasp_controller over DDS: wiring only. A Vicon pose and joint states in → the command out equals what the
control objects (TargetMonitor's calibration, DsController, the DLS IK) give for the same inputs; the grasp
pose, twist and TCP pose on the monitoring topics; parameters grouped ``target.``/``ds.``/``ik.`` and refused
with the reason; shutdown publishes zeros. Decisions are tested with a fake clock in test_ds_controller.py,
test_ik_supervisor.py and test_target_node.py; deadlines here are generous, there are no upper time bounds.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from conftest import closing_factory
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.grasp_symmetry import SymmetricGrasp, symmetry_axis
from coupled_ds_ros.core.frames import RigidTransform, compose_grasp_pose
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics, DlsIkController
from coupled_ds_ros.ros import ik_params as ikp
from coupled_ds_ros.ros import target_params as tgp
from coupled_ds_ros.ros.conversions import fill_pose, pose_to_arrays, twist_to_arrays
from coupled_ds_ros.ros.grasp_controller import PARAMS, GraspController, _section

Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])
FAST_RAMP = 1000.0  # rad/s²: the ramp reaches the DLS output in one cycle
# No stand-off (it moves the attractor over time) and no gripper: the output is a function of the inputs.
# The joint states here stand still whatever is commanded: no HOLD for "the arm does not follow".
OVERRIDES = {"ik.joint_accel_limit_rad_s2": FAST_RAMP, "ik.resume_after_s": 0.0, "ik.gripper_backend": "none",
             "ds.standoff_m": 0.0, "ik.follow_timeout_s": 10.0}


def bottle_near_tcp(offset_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bottle pose in the Vicon world whose grasp pose (default calibration) is the TCP at Q0 + offset_b."""
    p_E, q_E = ArmKinematics.from_default().fk(Q0)
    cfg = tgp.tracker_config_from(tgp.default_values())
    T_WO = cfg.T_bW.inverse().compose(RigidTransform(p_E + offset_b, q_E)).compose(cfg.T_OG.inverse())
    return T_WO.p, T_WO.q


class Harness:
    """The composed node plus a test node that streams Vicon and joint states at 100 Hz and records outputs."""

    def __init__(self, ctx, ds, **params) -> None:
        values = {**OVERRIDES, **params}
        self.node = GraspController(ds=ds, context=ctx,
                                    parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        self.io = rclpy.create_node("grasp_controller_test_io", context=ctx)
        self.vicon_pub = self.io.create_publisher(PoseStamped, "/vicon/bottle/bottle", 10)
        self.js_pub = self.io.create_publisher(JointState, "/joint_states", 10)
        self.commands: list[list[float]] = []
        self.twists: list[TwistStamped] = []
        self.ee: list[PoseStamped] = []
        self.targets: list[PoseStamped] = []
        self.io.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                                    lambda m: self.commands.append(list(m.data)), 100)
        self.io.create_subscription(TwistStamped, "/coupled_ds/twist", self.twists.append, 100)
        self.io.create_subscription(PoseStamped, "/coupled_ds/ee_pose", self.ee.append, 100)
        self.io.create_subscription(PoseStamped, "/coupled_ds/target", self.targets.append, 100)
        self.js = JointState(name=list(UR_JOINT_NAMES), position=[float(v) for v in Q0], velocity=[0.0] * 6)
        self.vicon: PoseStamped | None = None
        self.io.create_timer(0.01, self._stream)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.io)

    def set_bottle(self, p_WO: np.ndarray, q_WO: np.ndarray) -> None:
        msg = PoseStamped()
        msg.header.frame_id = "map"  # target.expected_frame_id default
        fill_pose(msg.pose, p_WO, q_WO)
        self.vicon = msg

    def _stream(self) -> None:
        stamp = self.io.get_clock().now().to_msg()
        self.js.header.stamp = stamp
        self.js_pub.publish(self.js)
        if self.vicon is not None:
            self.vicon.header.stamp = stamp
            self.vicon_pub.publish(self.vicon)

    def spin_until(self, predicate, timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if predicate():
                return True
        return False

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def moving(self) -> bool:
        return bool(self.commands) and bool(np.any(np.abs(self.commands[-1]) > 1e-6))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.io.destroy_node()


@pytest.fixture
def make(ros_context, default_ds):
    yield from closing_factory(lambda **params: Harness(ros_context, default_ds, **params))


def test_a_vicon_pose_and_joint_states_give_the_command_of_the_control_objects(make, default_ds):
    h = make()
    p_WO, q_WO = bottle_near_tcp(np.array([0.03, -0.02, 0.04]))
    h.set_bottle(p_WO, q_WO)
    assert h.spin_until(h.moving)
    h.spin_for(0.3)  # static inputs: every tick now gives the same twist and command
    assert h.node.state.value == "TRACKING"
    values = h.node.params.values
    base = values["base_frame"]

    # target: the calibration chain of the target monitor, the grasp chosen about the bottle's axis
    cfg = tgp.tracker_config_from(_section(values, "target"))
    p_bO, q_bO = compose_grasp_pose(cfg.T_bW, p_WO, q_WO, RigidTransform.identity())
    p_G, q_G = SymmetricGrasp(cfg.T_OG, symmetry_axis(cfg.symmetry_axis_obj), cfg.symmetry_hysteresis_rad,
                              cfg.symmetry_approach_offset_m).choose(p_bO, q_bO)
    assert h.spin_until(lambda: h.targets)
    got_p, got_q = pose_to_arrays(h.targets[-1].pose)
    np.testing.assert_allclose(got_p, p_G, atol=1e-12)
    # components, not the angle: 2·acos(|q·q'|) turns a 1e-16 difference of the dot product into ~4e-8 rad
    assert min(np.abs(got_q - q_G).max(), np.abs(got_q + q_G).max()) < 1e-12

    # TCP pose: forward kinematics once per tick at the joint states
    kin = ikp.kinematics_from(_section(values, "ik"), *ikp.configured_urdf(_section(values, "ik")))
    p_E, q_E = kin.fk(Q0)
    ee_p, ee_q = pose_to_arrays(h.ee[-1].pose)
    np.testing.assert_allclose(ee_p, p_E, atol=1e-12)
    np.testing.assert_allclose(ee_q, q_E, atol=1e-12)
    assert h.ee[-1].header.frame_id == base

    # DS: the controller's twist for that target (at rest) and TCP
    ds = DsController(default_ds, DsConfig.from_values(_section(values, "ds")))
    now = h.node.get_clock().now().nanoseconds * 1e-9
    ds.on_target(now, base, p_G, q_G)
    ds.on_target_twist(now, base, np.zeros(3), np.zeros(3))
    ds.on_ee_pose(now, base, p_E, q_E)
    twist = ds.step(now).twist_base
    v, w = twist_to_arrays(h.twists[-1].twist)
    np.testing.assert_allclose(np.concatenate((v, w)), twist, atol=1e-9)
    assert np.linalg.norm(twist[:3]) > 1e-3

    # IK: the damped least squares command for that twist, in UR joint order
    dls = DlsIkController(kin, ikp.dls_config_from(_section(values, "ik")))
    expected = dls.step(Q0, twist, 1.0 / values["rate_hz"])
    np.testing.assert_allclose(h.commands[-1], expected, atol=1e-9)
    assert len(h.commands[-1]) == 6


def test_parameters_are_grouped_and_bad_values_refused_with_the_reason(make):
    h = make()
    node = h.node
    names = {s.name for s in PARAMS}
    assert {"rate_hz", "monitor_decimation", "target.timeout_s", "ds.max_linear_speed_m_s",
            "ik.joint_speed_limit_rad_s"} <= names
    assert not {"ds.rate_hz", "ik.rate_hz", "ds.base_frame", "max_linear_speed_m_s"} & names
    for name, value, reason in [
        ("ds.max_linear_speed_m_s", 5.0, "out of range"),
        ("target.timeout_s", 0.0, "out of range"),
        ("rate_hz", 1000.0, "read-only"),
        ("ik.workspace_max_xyz", [-2.0, 0.9, 1.2], "empty workspace"),
        ("target.grasp_offset_quat_wxyz", [1.0, 1.0, 0.0, 0.0], "unit quaternion"),
        ("ik.gripper_backend", "carrier_pigeon", "not one of"),
    ]:
        old = node.params[name]
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert result.reason and reason in result.reason, (name, result.reason)
        assert node.params[name] == old
    assert node.set_parameters([Parameter("ds.max_linear_speed_m_s", value=0.2)])[0].successful
    assert node.ds.config.max_linear_speed_m_s == 0.2
    assert node.set_parameters([Parameter("ik.joint_speed_limit_rad_s", value=1.0)])[0].successful
    assert node.ik.controller.config.joint_speed_limit_rad_s == 1.0
    assert node.set_parameters([Parameter("target.timeout_s", value=0.5)])[0].successful
    assert node.target.staleness.timeout_s == 0.5


def test_shutdown_publishes_zeros(make):
    h = make()
    h.set_bottle(*bottle_near_tcp(np.array([0.03, -0.02, 0.04])))
    assert h.spin_until(h.moving)
    h.executor.remove_node(h.node)  # as after Ctrl-C: no more ticks, only stop_for_exit
    n_before = len(h.commands)
    h.node.stop_for_exit()
    assert h.spin_until(lambda: len(h.commands) >= n_before + 5, 5.0)
    h.spin_for(0.1)  # commands already in flight arrive first
    assert all(not any(c) for c in h.commands[-5:])
