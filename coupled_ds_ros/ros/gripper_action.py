"""The gripper through a ros2_control gripper action controller: ``control_msgs/action/GripperCommand``.

Server side (what this client is written against):

- ros2_robotiq_gripper (PickNikRobotics) ``robotiq_description/config/robotiq_controllers.yaml`` as
  released (0.0.1, the ``humble`` branch and ``main`` until Nov 2025) runs ``robotiq_gripper_controller``
  of type ``position_controllers/GripperActionController`` on ``robotiq_85_left_knuckle_joint`` (closed
  = 0.7929 rad, ``2f_85.ros2_control.xacro``), leaving the controller's parameters at their defaults.
  Its action is ``~/gripper_cmd``, so ``robotiq_gripper_controller/gripper_cmd`` relative to the
  controller manager's namespace. (``main`` since #103, 2025-11-29, switched to
  ``parallel_gripper_action_controller/GripperActionController``, whose action type is
  ``control_msgs/action/ParallelGripperCommand``: **not** this one. Check which one your install runs:
  ``ros2 action info -t /robotiq_gripper_controller/gripper_cmd``.)
- ros2_controllers ``gripper_controllers`` (jazzy 4.x) ``gripper_action_controller_impl.hpp``: every goal
  is accepted (a new goal preempts the active one: CANCELED); ``check_for_success`` ends the goal with
  ``reached_goal = true`` (SUCCEEDED) once ``|command − position| < goal_tolerance`` (0.01), or, when the
  joint has not moved faster than ``stall_velocity_threshold`` (0.001) for ``stall_timeout`` (1.0 s),
  with ``stalled = true`` — SUCCEEDED if ``allow_stalling`` else **ABORTED** (the default: false). It
  publishes no feedback.

So acceptance means nothing, and neither does the goal status: this backend reads the **result** the
same way as the URCap's OBJ. After a close: ``stalled`` = the fingers stopped on something before the
closed position = object detected (SUCCEEDED or ABORTED alike); ``reached_goal`` = the fingers reached
the closed position = nothing grasped (``ok=True, object_detected=False``: a missed grasp). CANCELED,
rejected, no server, or no result in time → a failed result with the reason.

Blocking: :class:`~coupled_ds_ros.control.gripper.AsyncGripper` runs it on its worker thread. It never
spins the node: it waits on the futures with timeouts while the node's executor (which must be
spinning, e.g. ``rclpy.spin(node)``) completes them. Positions in rad (finger joint), effort in the
controller's unit (N for the 2F-85 hardware interface), times in s.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.node import Node

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD, ROBOTIQ_2F85_OPEN_RAD, GripperResult

try:  # control_msgs is not on PyPI: scripts/build_interfaces.py builds it into the venv
    from control_msgs.action import GripperCommand
except ImportError:  # pragma: no cover - reported by ActionGripper with the fix
    GripperCommand = None

#: The Robotiq controller's action (relative: moves with the namespace of the robot).
GRIPPER_ACTION_NAME = "robotiq_gripper_controller/gripper_cmd"

_STATUS_NAMES = {
    GoalStatus.STATUS_UNKNOWN: "UNKNOWN", GoalStatus.STATUS_ACCEPTED: "ACCEPTED",
    GoalStatus.STATUS_EXECUTING: "EXECUTING", GoalStatus.STATUS_CANCELING: "CANCELING",
    GoalStatus.STATUS_SUCCEEDED: "SUCCEEDED", GoalStatus.STATUS_CANCELED: "CANCELED",
    GoalStatus.STATUS_ABORTED: "ABORTED",
}


def control_msgs_available() -> bool:
    """Whether ``control_msgs.action.GripperCommand`` can be imported here."""
    return GripperCommand is not None


class ActionGripper:
    """A ``control_msgs/action/GripperCommand`` client as a gripper backend (blocking, never raises).

    Args:
        node: the node that owns the action client; its executor must spin.
        action_name: the action (relative names resolve in the node's namespace).
        closed_position_rad: goal position for close (2F-85: 0.7929 rad).
        open_position_rad: goal position for open (0.0 rad).
        max_effort: goal ``max_effort`` (the position-interface controller reports it back as effort).
        server_timeout_s: how long to wait for the action server, s.
        result_timeout_s: how long to wait for the goal response and then for the result, s each.
        clock: monotonic time, s. ``poll_s``: how often the futures are checked, s.
    """

    name = "action"
    blocking = True

    def __init__(
        self,
        node: Node,
        action_name: str = GRIPPER_ACTION_NAME,
        closed_position_rad: float = ROBOTIQ_2F85_CLOSED_RAD,
        open_position_rad: float = ROBOTIQ_2F85_OPEN_RAD,
        max_effort: float = 0.0,
        server_timeout_s: float = 2.0,
        result_timeout_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
        poll_s: float = 0.01,
    ) -> None:
        if GripperCommand is None:
            raise ValueError("the action gripper backend needs control_msgs (not on PyPI): run "
                             "`python scripts/build_interfaces.py .venv` or install ros-jazzy-control-msgs")
        for label, seconds in (("server_timeout_s", server_timeout_s), ("result_timeout_s", result_timeout_s)):
            if not seconds > 0.0:
                raise ValueError(f"{label} must be > 0, got {seconds}")
        self.node = node
        self.action_name = action_name
        self.closed_position_rad = float(closed_position_rad)
        self.open_position_rad = float(open_position_rad)
        self.max_effort = float(max_effort)
        self.server_timeout_s = float(server_timeout_s)
        self.result_timeout_s = float(result_timeout_s)
        self._clock, self._poll_s = clock, float(poll_s)
        self._client: Any = ActionClient(node, GripperCommand, action_name)

    @property
    def resolved_name(self) -> str:
        """The action's full name (relative names resolved in the node's namespace)."""
        ns = self.node.get_namespace().rstrip("/")
        return self.action_name if self.action_name.startswith("/") else f"{ns}/{self.action_name}"

    def close(self) -> GripperResult:
        return self._command(self.closed_position_rad, closing=True)

    def open(self) -> GripperResult:
        return self._command(self.open_position_rad, closing=False)

    def disconnect(self) -> None:
        """Destroy the action client (the backend is unusable afterwards)."""
        if self._client is not None:
            self._client.destroy()
            self._client = None

    # -------------------------------------------------------------------------------------

    def _command(self, position_rad: float, closing: bool) -> GripperResult:
        what = "close" if closing else "open"
        try:
            return self._run(position_rad, closing, what)
        except Exception as exc:  # a destroyed node or context: never into the control loop
            return GripperResult(False, f"gripper {what}: {self.resolved_name}: {type(exc).__name__}: {exc}")

    def _run(self, position_rad: float, closing: bool, what: str) -> GripperResult:
        where = f"GripperCommand action {self.resolved_name}"
        if self._client is None:
            return GripperResult(False, f"gripper {what}: the action client was destroyed")
        if not self._wait(self._client.server_is_ready, self.server_timeout_s):
            return GripperResult(False, f"gripper {what}: no {where} server within {self.server_timeout_s:g} s "
                                        "(controller not loaded, wrong name or namespace?)")
        goal = GripperCommand.Goal()
        goal.command.position = position_rad
        goal.command.max_effort = self.max_effort
        goal_future = self._client.send_goal_async(goal)
        if not self._wait(goal_future.done, self.result_timeout_s):
            return GripperResult(False, f"gripper {what}: {where} did not answer the goal within "
                                        f"{self.result_timeout_s:g} s")
        handle = goal_future.result()
        if handle is None or not handle.accepted:
            return GripperResult(False, f"gripper {what}: {where} rejected the goal {position_rad:.4f} rad")
        result_future = handle.get_result_async()
        if not self._wait(result_future.done, self.result_timeout_s):
            handle.cancel_goal_async()
            return GripperResult(False, f"gripper {what}: no result from {where} within "
                                        f"{self.result_timeout_s:g} s (goal canceled)")
        response = result_future.result()
        return self._interpret(response.status, response.result, position_rad, closing, what)

    @staticmethod
    def _interpret(status: int, result: Any, goal_rad: float, closing: bool, what: str) -> GripperResult:
        name = _STATUS_NAMES.get(status, str(status))
        detail = (f"{name}, position {result.position:.4f} rad (goal {goal_rad:.4f}), effort {result.effort:g}, "
                  f"stalled={result.stalled}, reached_goal={result.reached_goal}")
        if status not in (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED):
            return GripperResult(False, f"gripper {what}: goal ended {detail}")
        if closing and result.stalled and not result.reached_goal:
            return GripperResult(True, f"gripper close: object detected (stalled before the closed position): "
                                       f"{detail}", True)
        if closing and result.reached_goal:
            return GripperResult(True, f"gripper close: closed on nothing (reached the closed position): "
                                       f"{detail}: missed grasp", False)
        if not closing and result.reached_goal:
            return GripperResult(True, f"gripper open: opened: {detail}", False)
        if not closing and result.stalled:
            return GripperResult(False, f"gripper open: blocked (stalled before the open position): {detail}", True)
        return GripperResult(False, f"gripper {what}: neither stalled nor reached_goal: {detail}")

    def _wait(self, done: Callable[[], bool], timeout_s: float) -> bool:
        deadline = self._clock() + timeout_s
        while not done():
            if self._clock() >= deadline or not self.node.context.ok():
                return done()
            time.sleep(self._poll_s)
        return True
