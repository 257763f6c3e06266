"""The status every node reports (docs/design.md §3.4), and the IK supervisor's grasp phases. No ROS imports."""

from __future__ import annotations

import enum


class State(enum.Enum):
    """The state machine every node reports (docs/design.md §3.4)."""

    WAITING_FOR_TARGET = "WAITING_FOR_TARGET"
    TRACKING = "TRACKING"
    CONVERGED = "CONVERGED"
    GRASPING = "GRASPING"
    GRASPED = "GRASPED"
    STALE_INPUT = "STALE_INPUT"
    FAULT = "FAULT"
    HOLD = "HOLD"  # the robot does not execute the command (protective stop, paused, speed slider at 0)
    TARGET_OUT_OF_WORKSPACE = "TARGET_OUT_OF_WORKSPACE"  # the grasp pose is outside the TCP workspace


class Phase(enum.Enum):
    """What :class:`~coupled_ds_ros.control.ik_supervisor.IkSupervisor` does besides following the twist
    (``IkSupervisor.phase``; None there = following it)."""

    GRASPING = "grasping"  # close in flight
    SETTLING = "settling"  # closed: hold still before lifting (fingers without feedback still closing; a hand-over)
    GRASPED = "grasped"  # holding still with the object
    LIFTING = "lifting"  # closed on the object: lifting along base +z
    OPENING = "opening"  # missed grasp: open in flight
    BACKING_OFF = "backing_off"  # missed grasp: backing off along the approach axis
    FAULT = "fault"  # stopped until ~/rearm (a failed gripper command, the last missed grasp, an internal error)
