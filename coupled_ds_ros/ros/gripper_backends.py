"""Gripper parameters and the one factory that turns them into a backend (topic, socket, action, none).

``ik_node`` declares :data:`GRIPPER_PARAM_SPECS` with its own parameters, checks them with
:func:`validate_gripper_params`, and calls :func:`make_gripper_backend` (again whenever one of
:data:`GRIPPER_REBUILD_PARAMS` changes). The names and defaults of the first seven parameters are the
ones ``ik_node`` always had, so existing parameter files keep working.

Backends (:mod:`coupled_ds_ros.control.gripper`; ``socket``: :mod:`coupled_ds_ros.ros.urcap_client`; ``action``:
:mod:`coupled_ds_ros.ros.gripper_action`):

=========  ======================================================================================
topic      ``std_msgs/Float64MultiArray`` ``[rad]`` to a forward command controller on
           ``gripper_topic``; re-sent every ``gripper_resend_period_s``; cannot tell a grasp from a miss
socket     the Robotiq URCap text server (``gripper_host``:``gripper_port``): activation, one
           ``SET POS SPE FOR GTO`` line, ``GET PRE`` then ``GET OBJ`` → object detected or missed grasp
action     ``control_msgs/action/GripperCommand`` on ``gripper_action_name`` (the Robotiq
           ``robotiq_gripper_controller``): ``stalled`` → object, ``reached_goal`` → missed grasp
none       nothing
=========  ======================================================================================
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node

from coupled_ds_ros.control.gripper import (
    ROBOTIQ_2F85_CLOSED_RAD,
    ROBOTIQ_2F85_OPEN_RAD,
    GripperBackend,
    NullGripper,
    TopicGripper,
)
from coupled_ds_ros.ros.gripper_action import GRIPPER_ACTION_NAME, ActionGripper
from coupled_ds_ros.ros.interfaces import GRIPPER_COMMAND_TOPIC
from coupled_ds_ros.ros.params import ParamSpec
from coupled_ds_ros.ros.urcap_client import ROBOTIQ_URCAP_PORT, RobotiqSocketGripper

GRIPPER_BACKENDS = ("topic", "socket", "action", "none")

P = ParamSpec
GRIPPER_PARAM_SPECS: tuple[ParamSpec, ...] = (
    # -- the names and defaults ik_node has always declared
    P("gripper_backend", "topic", "how to close the gripper", choices=GRIPPER_BACKENDS),
    P("gripper_host", "127.0.0.1", "socket backend: address of the UR controller running the Robotiq URCap"),
    P("gripper_port", ROBOTIQ_URCAP_PORT, "socket backend: Robotiq URCap text server port", "", 1, 65535),
    P("gripper_timeout_s", 2.0, "socket: connect and per-reply timeout; action: wait for the action server",
      "s", 0.05, 30.0),
    P("gripper_topic", GRIPPER_COMMAND_TOPIC, "topic backend: forward command controller topic "
      "(Float64MultiArray, one finger joint position)", read_only=True),
    P("gripper_closed_position_rad", ROBOTIQ_2F85_CLOSED_RAD, "topic and action backends: closed finger "
      "joint position (2F-85 robotiq_85_left_knuckle_joint)", "rad", 0.0, 0.8),
    P("gripper_open_position_rad", ROBOTIQ_2F85_OPEN_RAD, "topic and action backends: open finger joint "
      "position", "rad", 0.0, 0.8),
    # -- new
    P("gripper_resend_period_s", 0.2, "topic backend: re-send the last command this often so a controller "
      "that starts or restarts later still gets it (0: never)", "s", 0.0, 10.0),
    P("gripper_speed", 255, "socket backend: SPE register, 0 (20 mm/s) to 255 (150 mm/s)", "", 0, 255),
    P("gripper_force", 50, "socket backend: FOR register, 0 (20 N) to 255 (235 N) per pad; 50 = 62 N, over 3x what "
      "holds a 1 kg bottle at friction 0.3 (docs/physics_models.md)", "", 0, 255),
    P("gripper_socket_closed_position", 255, "socket backend: POS register for close (255 = fully closed)",
      "", 0, 255),
    P("gripper_socket_open_position", 0, "socket backend: POS register for open (0 = fully open)", "", 0, 255),
    P("gripper_activation_timeout_s", 10.0, "socket backend: how long activation (STA 3) may take", "s",
      0.1, 60.0),
    P("gripper_motion_timeout_s", 10.0, "socket: how long a move may take (OBJ ≠ 0); action: how long to wait "
      "for the goal response and for the result", "s", 0.1, 60.0),
    P("gripper_activate_at_startup", True, "socket backend: activate when the node starts (the fingers move "
      "through their stroke), not at the first close around the bottle"),
    P("gripper_action_name", GRIPPER_ACTION_NAME, "action backend: control_msgs/action/GripperCommand server "
      "(relative: in the node's namespace)"),
    P("gripper_max_effort", 0.0, "action backend: goal max_effort (the position-interface controller only "
      "reports it back)", "N", 0.0, 1000.0),
)
del P

#: Parameters whose change needs a new backend (``gripper_topic`` is read-only).
GRIPPER_REBUILD_PARAMS = frozenset(s.name for s in GRIPPER_PARAM_SPECS if not s.read_only)


def validate_gripper_params(values: dict[str, Any]) -> str | None:
    """A reason the gripper parameters do not make sense together, or None."""
    if values["gripper_closed_position_rad"] <= values["gripper_open_position_rad"]:
        return (f"gripper_closed_position_rad ({values['gripper_closed_position_rad']}) must be above "
                f"gripper_open_position_rad ({values['gripper_open_position_rad']})")
    if values["gripper_socket_closed_position"] <= values["gripper_socket_open_position"]:
        return (f"gripper_socket_closed_position ({values['gripper_socket_closed_position']}) must be above "
                f"gripper_socket_open_position ({values['gripper_socket_open_position']})")
    if values["gripper_backend"] == "action" and not values["gripper_action_name"].strip():
        return "gripper_action_name is empty"
    return None


def make_gripper_backend(
    node: Node | None,
    values: dict[str, Any],
    publish: Callable[[list[float]], None],
) -> GripperBackend:
    """The backend ``values["gripper_backend"]`` names, configured from ``values`` (the parameters above).

    ``publish`` sends a topic command (the node wraps it in a Float64MultiArray); ``node`` owns the
    action client (required for ``action``, whose node's executor must spin). Raises ``ValueError`` with
    a one-line reason (unknown backend, inconsistent values, control_msgs missing).
    """
    reason = validate_gripper_params(values)
    if reason:
        raise ValueError(reason)
    kind = values["gripper_backend"]
    if kind == "topic":
        return TopicGripper(publish, values["gripper_closed_position_rad"], values["gripper_open_position_rad"],
                            values["gripper_resend_period_s"])
    if kind == "socket":
        return RobotiqSocketGripper(
            values["gripper_host"], values["gripper_port"], timeout_s=values["gripper_timeout_s"],
            activation_timeout_s=values["gripper_activation_timeout_s"],
            motion_timeout_s=values["gripper_motion_timeout_s"], speed=values["gripper_speed"],
            force=values["gripper_force"], closed_position=values["gripper_socket_closed_position"],
            open_position=values["gripper_socket_open_position"],
        )
    if kind == "action":
        if node is None:
            raise ValueError("the action gripper backend needs a node")
        return ActionGripper(
            node, values["gripper_action_name"], values["gripper_closed_position_rad"],
            values["gripper_open_position_rad"], values["gripper_max_effort"],
            server_timeout_s=values["gripper_timeout_s"], result_timeout_s=values["gripper_motion_timeout_s"],
        )
    if kind == "none":
        return NullGripper()
    raise ValueError(f"unknown gripper backend {kind!r} (one of: {', '.join(GRIPPER_BACKENDS)})")


def default_gripper_values() -> dict[str, Any]:
    """Every gripper parameter at its default (tests, tools)."""
    return {s.name: s.default for s in GRIPPER_PARAM_SPECS}
