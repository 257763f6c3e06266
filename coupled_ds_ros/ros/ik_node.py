"""``ik_node``: TCP twist (base frame) → UR joint commands; TCP pose, gripper, status.

A thin adapter around :class:`~coupled_ds_ros.control.ik_supervisor.IkSupervisor`, which makes every
decision (input checks, stops, HOLD, workspace, grasp, missed grasps; see its docstring): subscriptions
hand each message to it with this node's clock, the timer calls ``step`` and publishes.

Subscribes (relative names: a namespace moves them) ``joint_states`` (sensor_msgs/JointState, merged by
name), ``coupled_ds/twist`` (TwistStamped, base frame), ``coupled_ds/target`` and
``coupled_ds/target_twist`` (gate the close), ``robot_description`` (std_msgs/String, transient local:
taken at start-up, or by ``~/reload_robot_description``, only when it matches the configured arm).
Publishes at ``rate_hz`` ``forward_velocity_controller/commands`` (rad/s) or, with
``command_interface: position``, ``forward_position_controller/commands`` (rad), both
std_msgs/Float64MultiArray in ``joint_names`` order; ``coupled_ds/ee_pose`` (PoseStamped, the TCP);
the gripper command (topic backend); ``~/status`` (String) every cycle.
Services ``~/rearm`` (std_srvs/Trigger: open, allow new closes, resume) and ``~/reload_robot_description``.

The velocity controller keeps applying its last command, so this node publishes zeros itself whenever
it cannot command motion, and on shutdown (position mode: the position it holds). Until a graph check
made ``startup_graph_wait_s`` after start-up has found nobody else on the command topic it publishes
zeros only (a second ik_node started beside a running one never moves the arm).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from coupled_ds_ros.control.grasp_loop import MOVING_STATES
from coupled_ds_ros.control.gripper import GripperBackend
from coupled_ds_ros.control.ik_supervisor import IkSupervisor
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core.kinematics import ArmKinematics
from coupled_ds_ros.ros import ik_params as ikp
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros.command_output import CommandOutput
from coupled_ds_ros.ros.conversions import fill_pose, pose_to_arrays, stamp_to_s, twist_to_arrays
from coupled_ds_ros.ros.graph_guard import GraphGuard
from coupled_ds_ros.ros.gripper_backends import make_gripper_backend
from coupled_ds_ros.ros.managed_node import ManagedNode
from coupled_ds_ros.ros.params import DeclaredParams
from coupled_ds_ros.ros.robot_model import RobotModelSource
from coupled_ds_ros.ros.runtime import control_timer, spin_until_shutdown
from coupled_ds_ros.ros.status import StatusReporter

PARAM_SPECS = ikp.PARAM_SPECS
THROTTLE_S = 2.0


class IkNode(ManagedNode):
    """See the module docstring. ``kwargs`` go to ``rclpy.node.Node`` (context, parameter_overrides...).

    A managed node (:mod:`coupled_ds_ros.ros.managed_node`): configure builds the model, the supervisor and the
    gripper connection (a socket gripper is activated then); activate accepts inputs and starts the timer;
    deactivate ramps the arm to rest and holds it (:meth:`IkSupervisor.begin_stop`).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ik_node", **kwargs)
        self.params = DeclaredParams(self, PARAM_SPECS, ikp.validate, self._on_params_changed)
        self.supervisor: IkSupervisor | None = None
        self.sources: GraphGuard | None = None
        self._ever_moved = False
        self.start_managed()

    def _configure(self) -> None:
        p = self.params.values
        self._configured_kin = ikp.kinematics_from(p, *ikp.configured_urdf(p))
        self._gripper_pub = self.create_publisher(Float64MultiArray, p["gripper_topic"], io.command_qos())
        self.supervisor = ikp.supervisor_from(p, self._configured_kin, self._make_backend(p))

        self.command = CommandOutput(self, p["command_interface"], len(p["joint_names"]))
        topic = self.command.topic
        self._ee_pub = self.create_publisher(PoseStamped, io.EE_POSE_TOPIC, 10)
        self._ee_msg = PoseStamped()
        self._ee_msg.header.frame_id = p["base_frame"]
        self._joint_stamp = None
        self.status = StatusReporter(self, "ur5e", values=self._diagnostics, initial="WAITING_FOR_TARGET",
                                     input_ages=lambda: self.supervisor.input_ages_s(self._now_s()),
                                     grasp_gate=lambda: self.supervisor.grasp_gate(self._now_s()))

        qos = io.sensor_qos()
        self.create_subscription(JointState, io.JOINT_STATES_TOPIC, self.gated(self._on_joint_state), qos)
        self.create_subscription(TwistStamped, io.TWIST_TOPIC, self.gated(self._on_twist), qos)
        self.create_subscription(PoseStamped, io.TARGET_TOPIC, self.gated(self._on_target), qos)
        self.create_subscription(TwistStamped, io.TARGET_TWIST_TOPIC, self.gated(self._on_target_twist), qos)
        self.create_service(Trigger, io.REARM_SERVICE, self._on_rearm)
        self.model = RobotModelSource(self, p, self._configured_kin, self.supervisor, lambda: self._ever_moved)
        self._timer = control_timer(self, 1.0 / p["rate_hz"], self._tick)
        self._timer.cancel()  # runs from activate
        # joint_states may have several publishers (a gripper's broadcaster): the merge catches a second arm source
        inputs = (io.TWIST_TOPIC, io.TARGET_TOPIC, io.TARGET_TWIST_TOPIC)
        if p["source_check_period_s"] > 0:  # zeros until a check after discovery settled: no second ik_node
            self.supervisor.require_graph_check(self._now_s())
        self.sources = GraphGuard(self, inputs, (topic, io.EE_POSE_TOPIC),
                                  p["allowed_extra_publishers"], p["source_check_period_s"], lambda reason: None,
                                  on_check=self.supervisor.on_graph_check, settle_s=p["startup_graph_wait_s"])
        if p["gripper_backend"] == "socket" and p["gripper_activate_at_startup"]:
            self.supervisor.gripper.request_activate()  # the fingers move through their stroke: not at the bottle
        self.get_logger().info(
            f"model {self._configured_kin.source}: TCP = {p['tip_frame']} + {p['tcp_offset_xyz']} m, "
            f"{self._configured_kin.backend} kinematics; "
            f"{p['rate_hz']:g} Hz {p['command_interface']} commands on {self.resolve_topic_name(topic)}; "
            f"gripper backend {p['gripper_backend']}"
        )

    def _activate(self) -> None:
        self.supervisor.resume()
        self._timer.reset()

    def _deactivate(self) -> None:
        """Ramp the arm to rest (:meth:`CommandOutput.ramp_to_rest`); the supervisor then holds it."""
        self._timer.cancel()
        self.command.ramp_to_rest(self.supervisor, self._now_s, 1.0 / self.params["rate_hz"])
        self.status.set(self.supervisor.state.value, "inactive: holding the arm at rest")

    def _cleanup(self) -> None:
        """Release the gripper (its connection, its worker thread)."""
        if self.supervisor is not None:
            self.supervisor.shutdown()
        # (the supervisor stays: its last state is still read, by tests and grasp_sim)

    # ----------------------------------------------------------------------------- helpers

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _refused(self, topic: str, reason: str | None) -> None:
        if reason is not None:
            self.get_logger().warning(f"{self.resolve_topic_name(topic)} refused: {reason}",
                                      throttle_duration_sec=THROTTLE_S)

    def _make_backend(self, p: dict[str, Any]) -> GripperBackend:
        return make_gripper_backend(self, p, self._publish_gripper)

    def _publish_gripper(self, values: list[float]) -> None:
        self._gripper_pub.publish(Float64MultiArray(data=[float(v) for v in values]))

    def _on_params_changed(self, changed: set[str]) -> None:
        if self.supervisor is None or not self.configured:  # applied at the next configure
            return
        p = self.params.values
        ikp.reconfigure_supervisor(self.supervisor, p, changed, lambda: self._make_backend(p))
        if "rate_hz" in changed:
            self.destroy_timer(self._timer)
            self._timer = control_timer(self, 1.0 / p["rate_hz"], self._tick)
            if not self.active:
                self._timer.cancel()

    # ------------------------------------------------------------------------------ inputs

    def _on_joint_state(self, msg: JointState) -> None:
        reason = self.supervisor.on_joint_state(self._now_s(), msg.name, msg.position, stamp_to_s(msg.header.stamp))
        if reason is None and stamp_to_s(msg.header.stamp) > 0.0:
            self._joint_stamp = msg.header.stamp
        self._refused(io.JOINT_STATES_TOPIC, reason and f"{reason}; stopping")

    def _on_twist(self, msg: TwistStamped) -> None:
        v, w = twist_to_arrays(msg.twist)
        reason = self.supervisor.on_twist(self._now_s(), msg.header.frame_id, stamp_to_s(msg.header.stamp), v, w)
        self._refused(io.TWIST_TOPIC, reason and f"{reason}; stopping")

    def _on_target(self, msg: PoseStamped) -> None:
        p, q = pose_to_arrays(msg.pose)
        self._refused(io.TARGET_TOPIC, self.supervisor.on_target(self._now_s(), msg.header.frame_id, p, q))

    def _on_target_twist(self, msg: TwistStamped) -> None:
        v, w = twist_to_arrays(msg.twist)
        self._refused(io.TARGET_TWIST_TOPIC, self.supervisor.on_target_twist(self._now_s(), v, w))

    # ------------------------------------------------------------------------------- cycle

    def _tick(self) -> None:
        if not self.active:  # a cycle already queued when the stop began must not undo the zeros
            return
        out = self.supervisor.step(self._now_s())
        self.command.publish(out.command)
        self._publish_ee_pose()
        self._ever_moved = self._ever_moved or out.state in MOVING_STATES
        self.status.set(out.state.value, out.reason)
        self.status.tick()

    def _diagnostics(self) -> dict[str, Any]:
        s = self.supervisor
        ages = {f"{k}_age_s": round(v, 4) for k, v in s.input_ages_s(self._now_s()).items()}
        return {"rate_hz": self.params["rate_hz"], "command_interface": self.params["command_interface"],
                "rejected_joint_states": s.rejected["joint_states"], "rejected_twists": s.rejected["twist"],
                "missed_grasps": s.missed_grasps, "untrusted_sources": s.source_fault or "none", **ages}

    def _publish_ee_pose(self) -> None:
        pose = self.supervisor.ee_pose
        if pose is None or not self.supervisor.joints.complete:
            return
        msg = self._ee_msg
        msg.header.stamp = self._joint_stamp or self.get_clock().now().to_msg()
        fill_pose(msg.pose, *pose)
        self._ee_pub.publish(msg)

    # --------------------------------------------------------------------- service / shutdown

    def _on_rearm(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.supervisor.rearm()
        return response

    # --------------------------------------------------------------------------- accessors

    @property
    def model_origin(self) -> str:
        """Where the active arm model came from (a file, the parameter, the topic)."""
        return self.model.origin

    @property
    def state(self) -> State:
        return self.supervisor.state

    @property
    def last_command(self) -> np.ndarray:
        """The last joint command published (UR order; rad/s, or rad for the position interface)."""
        return self.command.last_command

    @property
    def kinematics(self) -> ArmKinematics:
        return self.supervisor.kinematics

    @property
    def controller(self):
        return self.supervisor.controller


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(lambda: IkNode(), args)


if __name__ == "__main__":
    sys.exit(main())
