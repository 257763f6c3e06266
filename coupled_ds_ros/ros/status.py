"""A node's state for people and tools: ``~/status`` on change (latched) and ``/diagnostics`` at 1 Hz.

``~/status`` (``std_msgs/String``, the state name) is published when the state changes, reliable and
transient-local with depth 1, like ``/robot_description``: a subscriber that starts late (``ros2 topic echo
--once /ik_node/status`` after the grasp) still gets the current state, and nothing floods the graph at the
control rate. The reason and the numbers go to ``/diagnostics`` (:mod:`coupled_ds_ros.ros.diagnostics`).

In a node, one line::

    self.status = StatusReporter(self, "ur5e", values=lambda: {"missed_cycles": self.missed})
    ...
    self.status.set(state.value, reason)   # every cycle is fine: only a change publishes and logs
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from coupled_ds_ros.ros.diagnostics import ERROR, WARN, DiagnosticsPublisher, level_for_state
from coupled_ds_ros.ros.interfaces import STATUS_TOPIC

if TYPE_CHECKING:
    from rclpy.node import Node


def status_qos() -> QoSProfile:
    """Reliable, transient local, keep last 1: a late subscriber gets the current state."""
    return QoSProfile(
        depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )  # fmt: skip


def robot_hardware_id(node: Node, hardware_id: str) -> str:
    """``hardware_id`` qualified by the node's namespace (``robot1/ur5e``): two robots of one launch, each
    under its namespace, are two pieces of hardware on ``/diagnostics``."""
    ns = node.get_namespace().strip("/")
    return f"{ns}/{hardware_id}" if ns and hardware_id else hardware_id


class StatusReporter:
    """The state of one node on ``~/status`` (on change) and ``/diagnostics`` (1 Hz).

    Args:
        node: the node.
        hardware_id: ``DiagnosticStatus.hardware_id`` (e.g. ``"ur5e"``, ``"vicon"``), qualified by the node's
            namespace (:func:`robot_hardware_id`).
        values: called once a second for the diagnostics key-values (rates, missed cycles, input ages).
        initial: the state published at once (a late subscriber sees it before the first change), or None.
        log: log each change ("A → B: reason") at info, warning (STALE_INPUT) or error (FAULT) level.
    """

    def __init__(
        self,
        node: Node,
        hardware_id: str = "",
        values: Callable[[], Mapping[str, Any]] | None = None,
        *,
        initial: str | None = None,
        initial_reason: str = "",
        log: bool = True,
        topic: str = STATUS_TOPIC,
    ) -> None:
        self._node = node
        self._log = log
        self._pub = node.create_publisher(String, topic, status_qos())
        self.diagnostics = DiagnosticsPublisher(node, robot_hardware_id(node, hardware_id), values)
        self.state: str | None = None
        self.reason = ""
        self.changes = 0
        if initial is not None:
            self.set(initial, initial_reason)

    @property
    def topic(self) -> str:
        """The resolved name of the status topic (e.g. ``/robot1/ik_node/status``)."""
        return self._pub.topic_name

    def set(self, state: str, reason: str = "", level: bytes | None = None) -> bool:
        """Record the state; publish and log only when the state changes. Returns whether it changed.

        A new reason with the same state updates the diagnostics message without publishing ``~/status``.
        """
        self.reason = reason
        self.diagnostics.set(state, reason, level)
        if state == self.state:
            return False
        previous, self.state = self.state, state
        self.changes += 1
        self._pub.publish(String(data=state))
        if self._log:
            text = f"{previous} → {state}" if previous is not None else state
            text += f": {reason}" if reason else ""
            severity = level if level is not None else level_for_state(state)
            logger = self._node.get_logger()
            if severity == ERROR:
                logger.error(text)
            elif severity == WARN:
                logger.warning(text)
            else:
                logger.info(text)
        return True

    def values(self, values: Mapping[str, Any]) -> None:
        """Merge key-values into the diagnostics (kept until overwritten)."""
        self.diagnostics.update(values)

    def tick(self) -> None:
        """Count one control cycle (``cycle_rate_hz`` in the diagnostics)."""
        self.diagnostics.tick()
