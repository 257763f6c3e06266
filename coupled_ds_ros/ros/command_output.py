"""The joint command publisher of ``ik_node`` and ``grasp_controller``: one publish rule, one shutdown stop.

The UR forward controllers apply the last command they got until the next one (docs/design.md §5.2): the
velocity controller keeps moving the arm, the position controller holds it. So a command with a non-finite
value (the position interface before the arm's position is known) is not published at all, and at shutdown
(:meth:`CommandOutput.ramp_to_rest`, while the context is still valid) the supervisor's stop ramp is
published until the arm is at rest, within the acceleration limit and ``max_stop_time_s`` of the clock,
then the final command several times (velocity: zeros; position: the position it ends at).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from coupled_ds_ros.control.ik_supervisor import IkSupervisor
from coupled_ds_ros.ros import interfaces as io

#: how often, and how far apart (s), the stop command is repeated at shutdown (one may be lost)
STOP_REPEATS = 5
STOP_INTERVAL_S = 0.005


class CommandOutput:
    """Publishes the joint command (``std_msgs/Float64MultiArray`` in UR joint order: rad/s on
    ``forward_velocity_controller/commands`` or rad on ``forward_position_controller/commands``).

    Args:
        node: the publishing node.
        command_interface: ``velocity`` or ``position``.
        n_joints: the command's length.
    """

    def __init__(self, node: Node, command_interface: str, n_joints: int) -> None:
        self.velocity = command_interface == "velocity"
        self.topic = io.VELOCITY_COMMAND_TOPIC if self.velocity else io.POSITION_COMMAND_TOPIC
        self._node_name = node.get_name()
        self._pub = node.create_publisher(Float64MultiArray, self.topic, io.command_qos())
        self._msg = Float64MultiArray()
        self.last_command = np.zeros(n_joints)  #: the last command published (rad/s or rad)

    def publish(self, command: np.ndarray) -> bool:
        """Publish ``command`` unless a value is non-finite (then nothing: the position controller holds)."""
        if not math.isfinite(float(command @ command)):
            return False
        self.last_command = command
        self._msg.data = command.tolist()
        self._pub.publish(self._msg)
        return True

    def ramp_to_rest(self, supervisor: IkSupervisor, now_s: Callable[[], float], period_s: float) -> None:
        """Shutdown: the supervisor's stop ramp (:meth:`IkSupervisor.begin_stop`), one command every
        ``period_s`` (s), the ramp evaluated on ``now_s`` (the node's clock, s), until the arm is at rest (at
        most ``max_stop_time_s`` of that clock; a wall-time backstop of twice that plus 50 periods if the clock
        does not advance), then :meth:`publish_stop`."""
        supervisor.begin_stop()
        # a backstop for a clock that does not advance (the ramp ends on now_s at max_stop_time_s)
        wall_deadline_s = time.monotonic() + 2.0 * supervisor.config.max_stop_time_s + 50.0 * period_s
        try:
            while True:
                self.publish(supervisor.step(now_s()).command)
                if supervisor.at_rest or time.monotonic() > wall_deadline_s:
                    break
                time.sleep(period_s)
        except Exception as exc:  # the context went away under the ramp: say so, send what still goes out
            print(f"{self._node_name}: the stop ramp was cut short at shutdown: {exc}", file=sys.stderr)
        self.publish_stop()

    def publish_stop(self) -> None:
        """The stop command, :data:`STOP_REPEATS` times: zeros (velocity) or the last position (position)."""
        final = np.zeros_like(self.last_command) if self.velocity else self.last_command
        for _ in range(STOP_REPEATS):
            try:
                self.publish(final)
            except Exception as exc:  # the context is already gone: nothing more can be done
                print(f"{self._node_name}: could not publish the stop command at shutdown: {exc}", file=sys.stderr)
                return
            time.sleep(STOP_INTERVAL_S)
