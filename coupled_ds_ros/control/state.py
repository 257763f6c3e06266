"""The status every node reports (docs/design.md §3.4). No ROS imports."""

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
