"""What went over the wire: every joint velocity command and DS twist, with receipt times.

The :class:`Recorder` node subscribes like the real consumers do and keeps every message, so the
checks below measure what a robot would have received, not what a node meant to send.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from coupled_ds_ros.ros.interfaces import command_qos, sensor_qos

COMMAND_TOPIC = "/forward_velocity_controller/commands"
TWIST_TOPIC = "/coupled_ds/twist"
#: a command whose every component is below this (rad/s) counts as "zero" (the IK publishes exact zeros)
ZERO_RAD_S = 1e-9
#: oscillation: a sign flip of a joint velocity counts when it swings from above +this to below −this
#: (rad/s) or back
OSCILLATION_SWING_RAD_S = 0.05
#: ... and the arm oscillates when one joint flips more often than this within any 1 s window: 4 flips
#: are two full periods. (The fault-free static grasp itself shows one flip per joint at most: the curved
#: path far from the goal and the lift after the close, docs/design.md §2.12; reported in
#: docs/reliability.md, not hidden here.)
OSCILLATION_MAX_REVERSALS_PER_S = float(os.environ.get("COUPLED_DS_FAULT_MAX_REVERSALS_PER_S", "3.0"))
#: ramps: two commands received Δt apart may differ by at most a·(Δt + this) on any joint (a: the IK's
#: joint_accel_limit_rad_s2). The slack (s) absorbs receipt jitter: an executor that takes two commands in
#: one batch receives them ~0 s apart although they were sent a period apart. A step to zero from above
#: a·slack (0.2 rad/s at 10 rad/s²) is caught.
RAMP_SLACK_S = 0.02
#: ... checked over pairs up to this far apart (s): longer spans cannot hide a step that shorter ones show
RAMP_WINDOW_S = 0.1


@dataclass
class Stream:
    """Receipt times (monotonic s) and values of one topic."""

    t_s: list[float] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def add(self, values: Any) -> None:
        self.t_s.append(time.monotonic())
        self.values.append(np.asarray(values, dtype=float))

    def non_finite_count(self) -> int:
        return sum(1 for v in self.values if not np.isfinite(v).all())

    def array(self, t0_s: float = -math.inf, t1_s: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(self.t_s)
        if t.size == 0:
            return t, np.zeros((0, 6))
        keep = (t >= t0_s) & (t <= t1_s)
        return t[keep], np.asarray([v for v, k in zip(self.values, keep, strict=True) if k]).reshape(-1, 6)


class Recorder(Node):
    """Records the command and twist streams, the joint states and the IK status."""

    def __init__(self, name: str = "fault_recorder", **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.commands = Stream()
        self.twists = Stream()
        self.bad_length_commands = 0
        self.targets_received = 0
        self.non_finite_targets = 0
        self.joint_states: list[tuple[float, list[str], np.ndarray]] = []
        self.js_stamps: list[float] = []  # header stamp (s, the arm simulator's clock) of each joint state
        self.ik_status: list[tuple[float, str]] = []
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, command_qos(100))
        self.create_subscription(TwistStamped, TWIST_TOPIC, self._on_twist, sensor_qos(100))
        self.create_subscription(JointState, "/joint_states", self._on_joint_state, sensor_qos(100))
        self.create_subscription(String, "/ik_node/status", self._on_status, 100)
        self.create_subscription(PoseStamped, "/coupled_ds/target", self._on_target, sensor_qos(100))

    def _on_command(self, msg: Float64MultiArray) -> None:
        if len(msg.data) != 6:
            self.bad_length_commands += 1
            return
        self.commands.add(msg.data)

    def _on_target(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        self.targets_received += 1
        if not np.isfinite([p.x, p.y, p.z, o.x, o.y, o.z, o.w]).all():
            self.non_finite_targets += 1

    def _on_twist(self, msg: TwistStamped) -> None:
        t = msg.twist
        self.twists.add([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z])

    def _on_joint_state(self, msg: JointState) -> None:
        self.joint_states.append((time.monotonic(), list(msg.name), np.asarray(msg.position, dtype=float)))
        self.js_stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    def _on_status(self, msg: String) -> None:
        if not self.ik_status or self.ik_status[-1][1] != msg.data:
            self.ik_status.append((time.monotonic(), msg.data))

    def foreign_publishers(self, topics: tuple[str, ...] = (COMMAND_TOPIC, TWIST_TOPIC)) -> dict[str, int]:
        """Topics of the loop with more than one publisher: another run on the same ROS domain would
        corrupt every measurement here (test sessions pick random domains, so collisions happen)."""
        counts = {t: self.count_publishers(t) for t in topics}
        return {t: n for t, n in counts.items() if n > 1}

    # ------------------------------------------------------------------ measurements

    def last_command(self) -> np.ndarray | None:
        return self.commands.values[-1] if self.commands.values else None

    def moving(self, threshold_rad_s: float = 0.01) -> bool:
        last = self.last_command()
        return last is not None and float(np.max(np.abs(last))) > threshold_rad_s

    def time_to_zero_s(self, t_fault_s: float) -> float | None:
        """Time from ``t_fault_s`` to the first all-zero command received after it (None: never)."""
        for t, v in zip(self.commands.t_s, self.commands.values, strict=True):
            if t >= t_fault_s and float(np.max(np.abs(v))) <= ZERO_RAD_S:
                return t - t_fault_s
        return None

    def arm_stopped_after_s(self, t_fault_epoch_s: float) -> float | None:
        """Time from ``t_fault_epoch_s`` (system clock, s) to the first joint state, by the arm's own stamps,
        whose positions equal the previous one's (the arm applied a zero command): None if it never did.

        Stamps, not receipt times: a busy observer that takes messages late does not stretch it.
        """
        rows = sorted(((st, pos) for st, (_, _, pos) in zip(self.js_stamps, self.joint_states, strict=True)
                       if len(pos) >= 6), key=lambda row: row[0])
        for (_, q0), (st1, q1) in itertools.pairwise(rows):
            if st1 > t_fault_epoch_s and np.array_equal(q0, q1):
                return st1 - t_fault_epoch_s
        return None

    def stayed_zero(self, t0_s: float, t1_s: float) -> bool:
        """Every command received in [t0, t1] is zero."""
        _, v = self.commands.array(t0_s, t1_s)
        return bool(v.size == 0 or np.max(np.abs(v)) <= ZERO_RAD_S)

    def max_joint_speed_rad_s(self, t0_s: float = -math.inf, t1_s: float = math.inf) -> float:
        _, v = self.commands.array(t0_s, t1_s)
        finite = v[np.isfinite(v).all(axis=1)] if v.size else v
        return float(np.max(np.abs(finite))) if finite.size else 0.0

    def reversals_per_s(self, t0_s: float = -math.inf, t1_s: float = math.inf) -> float:
        """Oscillation measure: the most sign flips (beyond ±:data:`OSCILLATION_SWING_RAD_S`) that one
        joint's commanded velocity makes within any 1 s window (so: flips per second, worst case)."""
        t, v = self.commands.array(t0_s, t1_s)
        finite = np.isfinite(v).all(axis=1) if len(t) else np.zeros(0, bool)
        return float(worst_flips_per_window(t[finite], v[finite], OSCILLATION_SWING_RAD_S)) if len(t) else 0.0

    def worst_step_rad_s(self, accel_limit_rad_s2: float, t0_s: float = -math.inf,
                         t1_s: float = math.inf) -> tuple[float, float | None]:
        """Ramp check: the largest excess (rad/s) of ``‖v_j − v_i‖∞`` over ``a (t_j − t_i + RAMP_SLACK_S)`` for
        received commands i < j at most :data:`RAMP_WINDOW_S` apart, and the receipt time of the worst ``j``
        (``(0, None)`` when no pair exceeds it). > 0: some command changed faster than the acceleration limit
        allows: a step, not a ramp. Non-finite commands are left out (counted and failed elsewhere)."""
        t, v = self.commands.array(t0_s, t1_s)
        finite = np.isfinite(v).all(axis=1) if len(t) else np.zeros(0, bool)
        t, v = t[finite], v[finite]
        worst, worst_t = 0.0, None
        for lag in range(1, len(t)):
            dt = t[lag:] - t[:-lag]
            near = dt <= RAMP_WINDOW_S
            if not near.any():
                break
            excess = np.max(np.abs(v[lag:] - v[:-lag]), axis=1) - accel_limit_rad_s2 * (dt + RAMP_SLACK_S)
            excess[~near] = -math.inf
            i = int(np.argmax(excess))
            if excess[i] > worst:
                worst, worst_t = float(excess[i]), float(t[lag + i])
        return worst, worst_t

    def first_status_after(self, t_s: float, state: str) -> float | None:
        for ts, s in self.ik_status:
            if ts >= t_s and s == state:
                return ts
        return None


def sign_flip_times(t: np.ndarray, x: np.ndarray, threshold: float) -> list[float]:
    """Times where ``x`` changes sign, counting only swings from above ``+threshold`` to below
    ``−threshold`` or back (hysteresis: noise around zero and stop-and-go are not flips)."""
    flips: list[float] = []
    sign = 0
    for ti, value in zip(t, x, strict=True):
        s = 1 if value > threshold else (-1 if value < -threshold else 0)
        if s and sign and s != sign:
            flips.append(float(ti))
        if s:
            sign = s
    return flips


def worst_flips_per_window(t: np.ndarray, v: np.ndarray, threshold: float, window_s: float = 1.0) -> int:
    """The most sign flips any one joint makes within any ``window_s``."""
    worst = 0
    for j in range(v.shape[1]):
        flips = sign_flip_times(t, v[:, j], threshold)
        for i, ti in enumerate(flips):
            worst = max(worst, sum(1 for tf in flips[i:] if tf < ti + window_s))
    return worst
