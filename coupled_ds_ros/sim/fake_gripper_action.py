"""A Robotiq 2F-85 behind ros2_controllers' gripper action controller (``control_msgs/action/GripperCommand``).

Follows ros2_controllers ``gripper_controllers`` (jazzy branch, 4.x)
``include/gripper_controllers/gripper_action_controller_impl.hpp`` and its parameter file
``src/gripper_action_controller_parameters.yaml`` (defaults: ``goal_tolerance`` 0.01, ``max_effort`` 0.0,
``allow_stalling`` false, ``stall_velocity_threshold`` 0.001, ``stall_timeout`` 1.0 s,
``action_monitor_rate`` 20 Hz), as configured by ros2_robotiq_gripper's released
``robotiq_description/config/robotiq_controllers.yaml`` (``robotiq_gripper_controller``, type
``position_controllers/GripperActionController``, joint ``robotiq_85_left_knuckle_joint``; its parameters
at their defaults), so the action is ``robotiq_gripper_controller/gripper_cmd``:

- ``goal_callback`` accepts every goal; ``accepted_callback`` preempts the active goal (CANCELED) and
  commands the new position;
- ``check_for_success`` every update: ``|command − position| < goal_tolerance`` → SUCCEEDED with
  ``reached_goal = true``; else if the joint moved faster than ``stall_velocity_threshold`` the stall
  clock restarts, and once it has not for ``stall_timeout`` → ``stalled = true``, SUCCEEDED when
  ``allow_stalling`` else ABORTED; ``position`` is the joint position, ``effort`` the goal's max_effort
  (the position adapter returns it as the computed command);
- a cancel request of the active goal holds the current position and ends it CANCELED;
- no feedback is published (``publish_feedback`` turns it on for tests that want it).

The finger: the joint moves toward the command at ``speed_rad_s`` (default 1.3 rad/s: a 2F-85 at its
150 mm/s crosses its 85 mm stroke, 0 → 0.7929 rad, in about 0.6 s); while closing it stops at
``object_position_rad`` when ``object_present()`` says something is between the fingers. The update
runs at ``update_rate_hz``; the result is sent at once (upstream sends it on the next
``action_monitor_rate`` tick, up to 50 ms later).

:class:`GripperActionLogic` and :class:`FingerModel` are pure (time in s passed in); the node
:class:`FakeGripperActionServer` wires them to an rclpy ``ActionServer`` on the node's clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import GoalEvent, ServerGoalHandle
from rclpy.node import Node
from rclpy.task import Future

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD
from coupled_ds_ros.ros.gripper_action import GRIPPER_ACTION_NAME, GripperCommand
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec


@dataclass
class Outcome:
    """How a goal ended: ``status`` is ``succeeded`` / ``aborted`` / ``canceled``, plus the result fields."""

    status: str
    position: float
    effort: float
    stalled: bool
    reached_goal: bool


class FingerModel:
    """The finger joint, rad (0 open … 0.7929 closed): moves toward ``command_rad`` at ``speed_rad_s``.

    While closing it stops at ``object_position_rad`` if ``object_present()`` (asked each step).
    """

    def __init__(
        self,
        position_rad: float = 0.0,
        speed_rad_s: float = 1.3,
        object_position_rad: float = 0.45,
        object_present: Callable[[], bool] = lambda: False,
    ) -> None:
        self.position_rad = float(position_rad)
        self.command_rad = float(position_rad)
        self.velocity_rad_s = 0.0
        self.speed_rad_s = float(speed_rad_s)
        self.object_position_rad = float(object_position_rad)
        self.object_present = object_present
        self._t_s: float | None = None

    def step(self, t_s: float) -> None:
        """Advance to time ``t_s`` (s)."""
        dt = 0.0 if self._t_s is None else max(0.0, t_s - self._t_s)
        self._t_s = t_s
        target = self.command_rad
        if target > self.position_rad and self.object_present() and self.position_rad <= self.object_position_rad:
            target = min(target, self.object_position_rad)  # the object blocks the fingers
        move = max(-self.speed_rad_s * dt, min(self.speed_rad_s * dt, target - self.position_rad))
        self.position_rad += move
        self.velocity_rad_s = move / dt if dt > 0.0 else 0.0


class GripperActionLogic:
    """``GripperActionController``'s goal bookkeeping and ``check_for_success``, with time passed in (s)."""

    def __init__(
        self,
        goal_tolerance: float = 0.01,
        allow_stalling: bool = False,
        stall_velocity_threshold: float = 0.001,
        stall_timeout_s: float = 1.0,
    ) -> None:
        self.goal_tolerance = float(goal_tolerance)
        self.allow_stalling = bool(allow_stalling)
        self.stall_velocity_threshold = float(stall_velocity_threshold)
        self.stall_timeout_s = float(stall_timeout_s)
        self.active = False
        self.command_rad = 0.0
        self.max_effort = 0.0
        self._last_movement_s = 0.0

    def accept(self, position_rad: float, max_effort: float, t_s: float) -> bool:
        """A new goal (always accepted); True when it preempts an active one (that one is CANCELED)."""
        preempted = self.active
        self.active, self.command_rad, self.max_effort = True, float(position_rad), float(max_effort)
        self._last_movement_s = t_s
        return preempted

    def cancel(self, position_rad: float) -> Outcome | None:
        """A cancel request of the active goal: hold ``position_rad``; the goal ends CANCELED."""
        if not self.active:
            return None
        self.active, self.command_rad = False, float(position_rad)
        return Outcome("canceled", position_rad, self.max_effort, False, False)

    def update(self, t_s: float, position_rad: float, velocity_rad_s: float) -> Outcome | None:
        """``check_for_success`` at ``t_s``: the outcome when the active goal ends now, else None."""
        if not self.active:
            return None
        if abs(self.command_rad - position_rad) < self.goal_tolerance:
            self.active = False
            return Outcome("succeeded", position_rad, self.max_effort, False, True)
        if abs(velocity_rad_s) > self.stall_velocity_threshold:
            self._last_movement_s = t_s
        elif t_s - self._last_movement_s > self.stall_timeout_s:
            self.active = False
            return Outcome("succeeded" if self.allow_stalling else "aborted", position_rad, self.max_effort,
                           True, False)
        return None


P = ParamSpec
PARAM_SPECS: tuple[ParamSpec, ...] = (
    P("action_name", GRIPPER_ACTION_NAME, "GripperCommand action served (relative: in the node's namespace)",
      read_only=True),
    P("update_rate_hz", 100.0, "controller update rate", "Hz", 1.0, 1000.0, read_only=True),
    P("speed_rad_s", 1.3, "finger joint speed", "rad/s", 0.01, 10.0),
    P("initial_position_rad", 0.0, "finger joint start position", "rad", 0.0, ROBOTIQ_2F85_CLOSED_RAD),
    P("object_position_rad", 0.45, "where the fingers meet the object when closing", "rad", 0.0,
      ROBOTIQ_2F85_CLOSED_RAD),
    P("object_present", False, "an object is between the fingers (a constructor hook overrides it)"),
    P("goal_tolerance", 0.01, "gripper_action_controller goal_tolerance", "rad", 0.0, 1.0),
    P("allow_stalling", False, "a stall ends the goal SUCCEEDED (true) or ABORTED (false, upstream default)"),
    P("stall_velocity_threshold", 0.001, "below this speed the joint counts as not moving", "rad/s", 0.0, 10.0),
    P("stall_timeout_s", 1.0, "not moving for this long (short of the goal) = stalled", "s", 0.0, 60.0),
    P("publish_feedback", False, "publish feedback every update (upstream publishes none)"),
)
del P


class FakeGripperActionServer(Node):
    """An rclpy ``ActionServer`` for ``control_msgs/action/GripperCommand`` behaving like the controller.

    Args:
        object_present: hook asked while closing (overrides the ``object_present`` parameter).
        node_name, namespace, parameter_overrides, context: as for :class:`rclpy.node.Node`.
    """

    def __init__(
        self,
        object_present: Callable[[], bool] | None = None,
        node_name: str = "fake_gripper_action",
        **node_kwargs: Any,
    ) -> None:
        if GripperCommand is None:
            raise ValueError("the fake GripperCommand server needs control_msgs: run scripts/build_interfaces.py")
        super().__init__(node_name, **node_kwargs)
        self.params = DeclaredParams(self, PARAM_SPECS, on_change=self._on_params)
        p = self.params
        hook = object_present if object_present is not None else (lambda: bool(self.params["object_present"]))
        self.finger = FingerModel(p["initial_position_rad"], p["speed_rad_s"], p["object_position_rad"], hook)
        self.logic = GripperActionLogic(p["goal_tolerance"], p["allow_stalling"], p["stall_velocity_threshold"],
                                        p["stall_timeout_s"])
        self.goals_received = 0
        self.outcomes: list[Outcome] = []
        self._active: tuple[ServerGoalHandle, Future] | None = None
        self._server = ActionServer(
            self, GripperCommand, p["action_name"], execute_callback=self._execute,
            goal_callback=lambda goal: GoalResponse.ACCEPT,
            handle_accepted_callback=self._accepted, cancel_callback=self._cancel_requested,
        )
        self.finger.step(self._now_s())
        self.create_timer(1.0 / p["update_rate_hz"], self._update)

    @property
    def position_rad(self) -> float:
        """The finger joint position, rad."""
        return self.finger.position_rad

    def _on_params(self, names: set[str]) -> None:
        p = self.params
        self.finger.speed_rad_s, self.finger.object_position_rad = p["speed_rad_s"], p["object_position_rad"]
        self.logic.goal_tolerance, self.logic.allow_stalling = p["goal_tolerance"], p["allow_stalling"]
        self.logic.stall_velocity_threshold = p["stall_velocity_threshold"]
        self.logic.stall_timeout_s = p["stall_timeout_s"]

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _accepted(self, goal_handle: ServerGoalHandle) -> None:
        self.goals_received += 1
        command = goal_handle.request.command
        position = float(command.position) if math.isfinite(command.position) else self.finger.position_rad
        if self.logic.accept(position, command.max_effort, self._now_s()) and self._active is not None:
            old_handle, old_done = self._active
            self._finish(old_handle, old_done, Outcome("canceled", self.finger.position_rad, self.logic.max_effort,
                                                       False, False))
        self.finger.command_rad = position
        done = Future()
        self._active = (goal_handle, done)
        goal_handle.execute()

    def _cancel_requested(self, goal_handle: ServerGoalHandle) -> CancelResponse:
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle: ServerGoalHandle) -> Any:
        done = None
        if self._active is not None and self._active[0] is goal_handle:
            done = self._active[1]
        if done is None:  # preempted before it started
            goal_handle.abort()
            return GripperCommand.Result()
        outcome: Outcome = await done
        result = GripperCommand.Result(position=outcome.position, effort=outcome.effort, stalled=outcome.stalled,
                                       reached_goal=outcome.reached_goal)
        if outcome.status == "succeeded":
            goal_handle.succeed()
        elif outcome.status == "aborted":
            goal_handle.abort()
        else:
            if not goal_handle.is_cancel_requested:  # preempted: the server cancels it (rclcpp's setCanceled)
                goal_handle._update_state(GoalEvent.CANCEL_GOAL)
            goal_handle.canceled()
        return result

    def _finish(self, handle: ServerGoalHandle, done: Future, outcome: Outcome) -> None:
        self.outcomes.append(outcome)
        if self._active is not None and self._active[0] is handle:
            self._active = None
        if not done.done():
            done.set_result(outcome)

    def _update(self) -> None:
        t = self._now_s()
        self.finger.step(t)
        if self._active is None:
            return
        handle, done = self._active
        if handle.is_cancel_requested:
            outcome = self.logic.cancel(self.finger.position_rad)
            self.finger.command_rad = self.finger.position_rad
            self._finish(handle, done, outcome or Outcome("canceled", self.finger.position_rad, 0.0, False, False))
            return
        outcome = self.logic.update(t, self.finger.position_rad, self.finger.velocity_rad_s)
        if outcome is not None:
            self._finish(handle, done, outcome)
        elif self.params["publish_feedback"]:
            handle.publish_feedback(GripperCommand.Feedback(
                position=self.finger.position_rad, effort=self.logic.max_effort, stalled=False, reached_goal=False))
