"""Did the grasp hold the bottle? The success criterion and the failure classes, from the physics truth.

A trial **succeeds** when, after the gripper closed on the bottle (GRASPED) and the arm lifted along the
base z by ``lift_m``, the bottle rose by ≥ ``min_rise_fraction`` (80 %) of the lift with the gripper and
stayed in the hand for ``hold_s`` (2 s) without slipping: its position in the TCP frame never moved more
than ``max_slip_m`` (1 cm) from where it was when the fingers stopped. Before the close the bottle must
not be knocked: the robot's contact force on it stays ≤ ``max_touch_n`` and, once the person let go,
its tilt stays ≤ ``max_tilt_rad`` (5°).

Failure classes, first match wins (:class:`Failure`):

- ``unsafe``: a joint speed above the UR limit (π rad/s, the measured velocity) or a joint torque demand
  above its limit (150 / 28 N m): a real UR would have stopped (protective stop), whatever came next;
- ``knocked_over``: before the close, the free bottle tilted more than 5°;
- ``pushed_away``: before the close, the robot touched the bottle harder than ``max_touch_n``;
- ``closed_on_nothing``: the gripper closed and did not stop on the bottle, and the controller gave up
  (ik_node retries a missed grasp: it opens, backs off and approaches again, ``max_grasp_attempts``
  times; a retry that then holds the bottle is a success, counted in ``missed_closes``);
- ``slipped``: closed on the bottle, but it did not rise with the gripper or slipped > 1 cm in the hold;
- ``timed_out``: no close within the trial's time budget.

Units: m, rad, N, s; frames: the base frame (= MuJoCo world).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.sim.mujoco.world import PhysicsWorld


class Failure(enum.StrEnum):
    UNSAFE = "unsafe"
    KNOCKED_OVER = "knocked_over"
    PUSHED_AWAY = "pushed_away"
    CLOSED_ON_NOTHING = "closed_on_nothing"
    SLIPPED = "slipped"
    TIMED_OUT = "timed_out"


class OutcomePhase(enum.StrEnum):
    """What the runner reports the controller doing, each tick (see :class:`OutcomeMonitor`). A ``StrEnum``
    like :class:`Failure`: the values are what traces and reports write."""

    APPROACH = "approach"  # before the close command
    CLOSING = "closing"
    GRASPED = "grasped"  # the fingers stopped on the bottle
    LIFTING = "lifting"
    HOLDING = "holding"  # the lift is done; the hold clock runs
    RETRY = "retry"  # closed on nothing: opening and backing off before the next approach
    MISSED = "missed"  # closed on nothing, given up
    FAULT = "fault"  # the controller stopped for another reason


@dataclass(frozen=True)
class Criterion:
    """Thresholds of the success criterion (see the module docstring)."""

    lift_m: float = 0.10
    min_rise_fraction: float = 0.8
    hold_s: float = 2.0
    max_slip_m: float = 0.01
    max_touch_n: float = 2.0
    max_tilt_rad: float = math.radians(5.0)
    speed_limit_rad_s: float = math.pi
    speed_tolerance: float = 1.02  # measured speed may overshoot the limit by 2 % (servo ripple)


@dataclass
class OutcomeMonitor:
    """Fed once per control tick with the world and what the controller is doing; classifies at the end.

    Phases the runner reports: ``approach`` (before the close command), ``closing``, ``grasped`` (fingers
    stopped on the bottle), ``lifting``, ``holding`` (the lift is done; the hold clock runs), ``retry``
    (the fingers closed on nothing: opening and backing off before the next approach; no touch check,
    the fingers are around the bottle), ``missed`` (closed on nothing, given up), ``fault`` (the
    controller stopped for another reason: judged at the end, as a time-out).
    """

    criterion: Criterion = field(default_factory=Criterion)
    failure: Failure | None = None
    failure_time_s: float | None = None
    detail: str = ""
    close_time_s: float | None = None
    grasp_time_s: float | None = None
    hold_start_s: float | None = None
    max_touch_before_close_n: float = 0.0
    max_tilt_before_close_rad: float = 0.0
    max_slip_m: float = 0.0
    rise_m: float = 0.0
    max_joint_speed_rad_s: float = 0.0
    max_torque_ratio: float = 0.0
    missed_closes: int = 0
    #: the failure is ``unsafe`` for a joint speed (not a torque demand) above its limit
    unsafe_joint_speed: bool = False
    _bottle_in_tcp: np.ndarray | None = None
    _bottle_z_at_grasp: float = 0.0
    _tcp_z_at_grasp: float = 0.0

    @property
    def decided(self) -> bool:
        """True once the outcome cannot change (a failure, or the hold completed)."""
        return self.failure is not None or self.succeeded

    @property
    def succeeded(self) -> bool:
        c = self.criterion
        return (self.failure is None and self.hold_start_s is not None and self._t >= self.hold_start_s + c.hold_s)

    _t: float = 0.0

    def _fail(self, t: float, failure: Failure, detail: str) -> None:
        if self.failure is None:
            self.failure, self.failure_time_s, self.detail = failure, t, detail

    def update(self, world: PhysicsWorld, phase: OutcomePhase) -> None:
        """One tick: ``phase`` as in the class docstring."""
        if self.decided:
            return
        c = self.criterion
        t = self._t = world.time_s
        speed = float(np.max(np.abs(world.qdot_rad_s)))
        ratios = np.abs(world.torque_demand_nm()) / world.effort_limit_nm
        ratio = float(np.max(ratios))
        self.max_joint_speed_rad_s = max(self.max_joint_speed_rad_s, speed)
        self.max_torque_ratio = max(self.max_torque_ratio, ratio)
        if speed > c.speed_limit_rad_s * c.speed_tolerance:
            self.unsafe_joint_speed = True
            self._fail(t, Failure.UNSAFE, f"joint speed {speed:.2f} rad/s > {c.speed_limit_rad_s:.2f}")
            return
        if ratio > 1.0:
            self._fail(t, Failure.UNSAFE, f"joint {int(np.argmax(ratios)) + 1} torque demand {ratio:.2f} × its limit")
            return
        if phase == OutcomePhase.APPROACH:
            touch = world.contacts().robot_n
            self.max_touch_before_close_n = max(self.max_touch_before_close_n, touch)
            if not world.hand_holding:
                tilt = world.bottle_tilt_rad()
                self.max_tilt_before_close_rad = max(self.max_tilt_before_close_rad, tilt)
                if tilt > c.max_tilt_rad:
                    self._fail(t, Failure.KNOCKED_OVER, f"bottle tilted {math.degrees(tilt):.1f}° before the close")
                    return
            if touch > c.max_touch_n:
                self._fail(t, Failure.PUSHED_AWAY, f"robot touched the bottle with {touch:.1f} N before the close")
            return
        if phase == OutcomePhase.CLOSING:
            if self.close_time_s is None:
                self.close_time_s = t
            return
        if phase == OutcomePhase.RETRY:
            if self.close_time_s is not None:  # the first tick after a close on nothing
                self.missed_closes += 1
                self.close_time_s = None
            return
        if phase == OutcomePhase.FAULT:
            return
        if phase == OutcomePhase.MISSED:
            self._fail(t, Failure.CLOSED_ON_NOTHING, "the gripper closed without stopping on the bottle")
            return
        p_tcp, q_tcp = world.tcp_pose()
        p_b, _ = world.bottle_pose()
        in_tcp = quat.rotate(quat.conj(q_tcp), p_b - p_tcp)
        if self._bottle_in_tcp is None:  # first tick after the fingers stopped on the bottle
            self.grasp_time_s = t
            self._bottle_in_tcp = in_tcp
            self._bottle_z_at_grasp, self._tcp_z_at_grasp = float(p_b[2]), float(p_tcp[2])
            return
        slip = float(np.linalg.norm(in_tcp - self._bottle_in_tcp))
        self.max_slip_m = max(self.max_slip_m, slip)
        self.rise_m = float(p_b[2]) - self._bottle_z_at_grasp
        if slip > c.max_slip_m:
            self._fail(t, Failure.SLIPPED, f"bottle slipped {slip * 100:.1f} cm in the gripper")
            return
        if phase == OutcomePhase.HOLDING and self.hold_start_s is None:
            if self.rise_m < c.min_rise_fraction * c.lift_m:
                self._fail(t, Failure.SLIPPED,
                           f"bottle rose {self.rise_m * 100:.1f} cm of a {c.lift_m * 100:.0f} cm lift")
                return
            self.hold_start_s = t

    def finish(self, t_s: float) -> None:
        """End of the trial at ``t_s``: an undecided trial timed out."""
        self._t = max(self._t, t_s)
        if not self.decided:
            if self.close_time_s is None:
                after = f" after {self.missed_closes} close(s) on nothing" if self.missed_closes else ""
                self._fail(t_s, Failure.TIMED_OUT, f"no close within the time budget{after}")
            elif self.grasp_time_s is None:
                self._fail(t_s, Failure.CLOSED_ON_NOTHING, "the gripper never stopped on the bottle")
            else:
                self._fail(t_s, Failure.SLIPPED, "the lift and hold did not complete within the time budget")

    def summary(self) -> dict[str, Any]:
        return {
            "success": self.succeeded,
            "failure": None if self.failure is None else self.failure.value,
            "failure_time_s": self.failure_time_s,
            "detail": self.detail,
            "close_time_s": self.close_time_s,
            "rise_m": self.rise_m,
            "max_slip_m": self.max_slip_m,
            "max_touch_before_close_n": self.max_touch_before_close_n,
            "max_tilt_before_close_deg": math.degrees(self.max_tilt_before_close_rad),
            "max_joint_speed_rad_s": self.max_joint_speed_rad_s,
            "max_torque_ratio": self.max_torque_ratio,
            "missed_closes": self.missed_closes,
        }
