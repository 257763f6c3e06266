"""Where ik_node's arm model comes from, and when a ``robot_description`` message may replace it.

A latched ``robot_description`` from another robot on the same domain must never steer the arm (a UR10's
description made a UR5e track 8 cm off). So a message is taken only when its joints match and its TCP
agrees with the configured model (the shipped UR5e or the ``robot_description`` parameter) within
``robot_description_tolerance_m`` everywhere (:func:`~coupled_ds_ros.core.kinematics.kinematic_difference`),
and only before the arm first moved; one arriving later waits for ``~/reload_robot_description``
(std_srvs/Trigger), which refuses while the arm moves.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from coupled_ds_ros.control.ik_supervisor import IkSupervisor
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core.kinematics import ArmKinematics, kinematic_difference
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros.ik_params import kinematics_from

_MOVING = (State.TRACKING, State.CONVERGED)


class RobotModelSource:
    """See the module docstring. ``ever_moved()`` tells whether the arm has moved since start-up."""

    def __init__(self, node: Node, values: dict[str, Any], configured: ArmKinematics, supervisor: IkSupervisor,
                 ever_moved: Callable[[], bool]) -> None:
        self._node = node
        self._values = values
        self._configured = configured
        self._supervisor = supervisor
        self._ever_moved = ever_moved
        self.origin = configured.source
        self.staged: str | None = None  # a matching description that arrived while the arm was running
        node.create_subscription(String, io.ROBOT_DESCRIPTION_TOPIC, self._on_message, io.latched_qos())
        node.create_service(Trigger, io.RELOAD_ROBOT_DESCRIPTION_SERVICE, self._on_reload)

    def check(self, urdf_xml: str) -> tuple[ArmKinematics | None, str]:
        """The message's model if it matches the configured arm, else (None, the difference)."""
        try:
            kin = kinematics_from(self._values, urdf_xml, "topic robot_description")
        except ValueError as exc:
            return None, str(exc)
        diff = kinematic_difference(self._configured, kin, tolerance_m=self._values["robot_description_tolerance_m"])
        return (None, f"another robot: {diff}") if diff else (kin, "")

    def _on_message(self, msg: String) -> None:
        topic = self._node.resolve_topic_name(io.ROBOT_DESCRIPTION_TOPIC)
        kin, why = self.check(msg.data)
        if kin is None:
            self._node.get_logger().error(f"{topic} refused, keeping {self.origin}: {why}")
        elif self._ever_moved():
            self.staged = msg.data
            self._node.get_logger().warning(f"{topic} arrived while running: call ~/reload_robot_description")
        else:
            self._use(kin)

    def _use(self, kin: ArmKinematics) -> None:
        self._supervisor.set_kinematics(kin)
        self.origin = kin.source
        self._node.get_logger().info(f"model from {kin.source} ({kin.backend} kinematics)")

    def _on_reload(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._supervisor.state in _MOVING:
            response.success, response.message = False, "the arm is moving: stop it first"
        elif self.staged is None:
            response.success, response.message = False, "no robot_description message waiting"
        else:
            xml, self.staged = self.staged, None
            kin, why = self.check(xml)
            if kin is not None:
                self._use(kin)
            response.success, response.message = kin is not None, why or "model replaced"
        return response
