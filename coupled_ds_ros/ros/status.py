"""A node's state for people and tools: ``~/state`` (typed), ``~/status`` (a name), ``/diagnostics`` (1 Hz).

``~/state`` (``coupled_ds_msgs/NodeState``: the state as a constant and by name, the reason, each input's
age, the grasp gate) is published when the state changes and once a second; ``~/status``
(``std_msgs/String``, the state name; **deprecated**, kept for one release: read ``~/state``) when it
changes. Both are reliable and transient-local with depth 1, like ``/robot_description``: a subscriber
that starts late (``ros2 topic echo --once /ik_node/state`` after the grasp) still gets the current state,
and nothing floods the graph at the control rate. The reason and the numbers also go to ``/diagnostics``
(:mod:`coupled_ds_ros.ros.diagnostics`). Where ``coupled_ds_msgs`` is not built (``make setup`` builds it;
in a colcon workspace it builds with the package) ``~/state`` is not published, with one warning.

In a node, one line::

    self.status = StatusReporter(self, "ur5e", values=lambda: {"missed_cycles": self.missed})
    ...
    self.status.set(state.value, reason)   # every cycle is fine: only a change publishes and logs
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from coupled_ds_ros.ros.diagnostics import ERROR, PERIOD_S, WARN, DiagnosticsPublisher, level_for_state
from coupled_ds_ros.ros.interfaces import STATE_TOPIC, STATUS_TOPIC

try:  # built by scripts/build_interfaces.py (make setup) or colcon
    from coupled_ds_msgs.msg import NodeState
except ImportError:  # pragma: no cover - a venv set up before coupled_ds_msgs existed
    NodeState = None

if TYPE_CHECKING:
    from rclpy.node import Node

#: states that load or a noisy input can enter and leave many times a minute: logged once per episode
TRANSIENT_STATES = frozenset({"STALE_INPUT", "HOLD"})
#: a transient episode still going on after this long (s) is logged at once, not only when it ends
EPISODE_LOG_AFTER_S = 0.5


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
        input_ages: called for ``~/state``: seconds since each input was last accepted (inf: never).
        grasp_gate: called for ``~/state``: :meth:`IkSupervisor.grasp_gate`'s dict (the nodes that close).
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
        input_ages: Callable[[], Mapping[str, float]] | None = None,
        grasp_gate: Callable[[], Mapping[str, Any]] | None = None,
    ) -> None:
        self._node = node
        self._log = log
        self._pub = node.create_publisher(String, topic, status_qos())
        self._input_ages, self._grasp_gate = input_ages, grasp_gate
        self._state_pub = None
        if NodeState is None:
            node.get_logger().warning("coupled_ds_msgs is not importable: ~/state is not published (make setup "
                                      "builds it; only the deprecated ~/status String is)")
        elif topic == STATUS_TOPIC:
            self._state_pub = node.create_publisher(NodeState, STATE_TOPIC, status_qos())
            self._state_timer = node.create_timer(PERIOD_S, self.publish_state)
        self.diagnostics = DiagnosticsPublisher(node, robot_hardware_id(node, hardware_id), values)
        self.state: str | None = None
        self.reason = ""
        self.changes = 0
        self.episodes: dict[str, int] = {}  # transient state → episodes so far
        self._episode: tuple[str, float, str, bool] | None = None  # (from, start s, reason, start logged)
        if initial is not None:
            self.set(initial, initial_reason)

    @property
    def topic(self) -> str:
        """The resolved name of the status topic (e.g. ``/robot1/ik_node/status``)."""
        return self._pub.topic_name

    def set(self, state: str, reason: str = "", level: bytes | None = None, now_s: float | None = None) -> bool:
        """Record the state; publish only when the state changes. Returns whether it changed.

        A new reason with the same state updates the diagnostics message without publishing ``~/status``.
        Logging: a change is logged at once ("A → B: reason"), except into a transient state
        (:data:`TRANSIENT_STATES`: STALE_INPUT, HOLD), which load or noise can flip many times a minute: such
        an episode is logged once, when it ends, with its duration and count ("STALE_INPUT for 0.012 s
        (episode 5): reason → TRACKING"), or at once if it lasts longer than :data:`EPISODE_LOG_AFTER_S`.
        ``now_s``: the caller's clock (s; default ``time.monotonic()``).
        """
        now = time.monotonic() if now_s is None else now_s
        self.diagnostics.set(state, reason, level)
        if state == self.state:
            self.reason = reason
            if self._episode is not None and not self._episode[3] and now - self._episode[1] > EPISODE_LOG_AFTER_S:
                prev, start, first_reason, _ = self._episode
                self._episode = (prev, start, first_reason, True)
                self._emit(f"{prev} → {state}: {first_reason} (for {now - start:.2f} s so far, episode "
                           f"{self.episodes[state]})", level, state)
            return False
        previous, self.state = self.state, state
        self.changes += 1
        self._pub.publish(String(data=state))
        self.reason = reason
        self.publish_state()
        if self._episode is not None:  # a transient episode ends
            _, start, first_reason, logged = self._episode
            self._episode = None
            text = f"{previous} for {now - start:.3f} s (episode {self.episodes[previous]})"
            text += f": {first_reason} → {state}" if first_reason else f" → {state}"
            self._emit(text + (f": {reason}" if reason else ""), level, state if logged else previous)
        elif state not in TRANSIENT_STATES or previous is None:
            text = f"{previous} → {state}" if previous is not None else state
            self._emit(text + (f": {reason}" if reason else ""), level, state)
        if state in TRANSIENT_STATES and previous is not None:
            self.episodes[state] = self.episodes.get(state, 0) + 1
            self._episode = (previous, now, reason, False)
        return True

    def state_message(self) -> Any:
        """The ``coupled_ds_msgs/NodeState`` of now (None where coupled_ds_msgs is not built)."""
        if NodeState is None:
            return None
        msg = NodeState()
        msg.stamp = self._node.get_clock().now().to_msg()
        msg.state_name = self.state or ""
        msg.state = getattr(NodeState, msg.state_name, NodeState.UNKNOWN) if msg.state_name.isupper() \
            else NodeState.UNKNOWN
        msg.reason = self.reason
        try:
            ages = dict(self._input_ages()) if self._input_ages is not None else {}
            gate = dict(self._grasp_gate()) if self._grasp_gate is not None else None
        except Exception as exc:  # a state callback must never take the node down
            msg.reason = f"{self.reason} (state callback failed: {type(exc).__name__}: {exc})".strip()
            ages, gate = {}, None
        msg.input_names = list(ages)
        msg.input_ages_s = [float(a) for a in ages.values()]
        if gate is not None:
            msg.has_grasp_gate = True
            for field in ("position_error_m", "position_tolerance_m", "orientation_error_rad",
                          "orientation_tolerance_rad", "dwell_s"):
                value = gate.get(field)
                setattr(msg, field, math.nan if value is None else float(value))
            msg.target_at_rest, msg.gripper_busy = bool(gate.get("target_at_rest")), bool(gate.get("gripper_busy"))
        return msg

    def publish_state(self) -> None:
        """``~/state`` now (on every change of state, and once a second)."""
        if self._state_pub is not None and self.state is not None:
            self._state_pub.publish(self.state_message())

    def _emit(self, text: str, level: bytes | None, state: str) -> None:
        if not self._log:
            return
        severity = level if level is not None else level_for_state(state)
        logger = self._node.get_logger()
        if severity == ERROR:
            logger.error(text)
        elif severity == WARN:
            logger.warning(text)
        else:
            logger.info(text)

    def values(self, values: Mapping[str, Any]) -> None:
        """Merge key-values into the diagnostics (kept until overwritten)."""
        self.diagnostics.update(values)

    def tick(self) -> None:
        """Count one control cycle (``cycle_rate_hz`` in the diagnostics)."""
        self.diagnostics.tick()
