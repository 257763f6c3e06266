"""Did the grasp hold the bottle? The success criterion and the failure classes, from the physics truth.

A trial **succeeds** when, after the gripper closed on the bottle (the first tick in ``grasped``,
``lifting`` or ``holding``: the fingers stopped on it), the arm lifted along the base z by ``lift_m``, the
bottle rose by ≥ ``min_rise_fraction`` (80 %) of the lift with the gripper, and then, for the hold
(``hold_s``, 5 s) and a watch beyond it (``watch_s``, 2 s), it stayed in the hand: its position in the TCP
frame never moved more than ``max_slip_m`` (1 cm) from where it was at the grasp, its orientation in the
TCP frame never turned more than ``max_rotation_rad`` (5°) from what it was at the grasp, and it never
sank below that 80 % rise. Success is decided only at hold start + ``hold_s`` + ``watch_s``, on a tick that
passes every check; the end of the trial (:meth:`OutcomeMonitor.finish`) never grants it.

Before the grasp the bottle must not be knocked: while approaching, the robot's contact force on it (pads
included) stays ≤ ``max_touch_n`` (2 N); while closing, retrying a missed close, or stopped by a fault, the
pads are expected on or around the bottle, so there the contact of every *other* robot geometry stays
≤ ``max_touch_n``; and in all of these, whenever the person is not holding it, its tilt stays
≤ ``max_tilt_rad`` (5°). At all times the arm must not collide with itself or the table (a robot–robot or
robot–table contact pressing harder than ``max_self_contact_n``, 1 N), must not press on the person
(robot–hand/forearm contact > ``max_person_contact_n``, 10 N), and must stay inside the UR's limits.

Failure classes (:class:`Failure`): the earliest failing tick decides; on that tick, the first match in
this order wins:

- ``unsafe``: a joint speed above the UR limit (π rad/s, the measured velocity) or a joint torque demand
  above its limit (150 / 28 N m): a real UR would have stopped (protective stop), whatever came next;
- ``self_collision``: the robot pressed on itself or on the table with > ``max_self_contact_n``; the
  detail names the two geoms;
- ``touched_person``: the robot pressed on the person's hand or forearm with > ``max_person_contact_n``;
  the detail gives the force;
- ``knocked_over``: before the grasp, the free bottle tilted more than 5°;
- ``pushed_away``: before the grasp, the robot touched the bottle harder than ``max_touch_n`` (any robot
  geometry while approaching, a geometry other than the pads from the close on);
- ``closed_on_nothing``: the gripper closed and did not stop on the bottle, and the controller gave up
  (ik_node retries a missed grasp: it opens, backs off and approaches again, ``max_grasp_attempts``
  times; a retry that then holds the bottle is a success, counted in ``missed_closes``);
- ``slipped``: closed on the bottle, but it did not rise with the gripper, slipped > 1 cm or turned > 5°
  in the hand, or sank, during the hold or the watch (or the trial ended before they completed);
- ``timed_out``: no close within the trial's time budget.

Why this order: a protective stop ends a real trial at once and a speed or torque excess is usually the
cause of what follows, so ``unsafe`` comes first. A collision of the robot with itself or the table is next:
a hazard to the hardware, and the usual cause of a knocked bottle on the same tick. Pressing on the person
is a safety failure and outranks every task failure. Then the task failures in the order of the task:
the bottle knocked over (the worse consequence of a push, so before ``pushed_away``), pushed, the close
missed, the hold lost; ``timed_out`` last (nothing else went wrong).

The trial log: :attr:`OutcomeMonitor.log` holds a row every ``log_every_s`` (10 ms) and on every tick where
something the verdict depends on happens (a phase change, the grasp, the hold start, the deciding tick:
the only ticks where a threshold is crossed, since a crossing decides); :func:`judge_log` re-derives the
verdict from those rows alone, as an independent check of the monitor.

Units: m, rad, N, s; frames: the base frame (= MuJoCo world); quaternions ``[w, x, y, z]``.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from coupled_ds_ros.core import quaternion as quat

if TYPE_CHECKING:
    from coupled_ds_ros.sim.mujoco.world import Contacts

#: Slack (s) of the time comparisons (the simulated clock is a float sum of 2 ms steps).
_EPS_S = 1e-9


class Failure(enum.StrEnum):
    """The failure classes, in their first-match order (see the module docstring)."""

    UNSAFE = "unsafe"
    SELF_COLLISION = "self_collision"
    TOUCHED_PERSON = "touched_person"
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
    HOLDING = "holding"  # the lift is done; the hold clock runs (through the hold and the watch)
    RETRY = "retry"  # closed on nothing: opening and backing off before the next approach
    MISSED = "missed"  # closed on nothing, given up
    FAULT = "fault"  # the controller stopped for another reason


#: The phases whose first tick is the grasp (the fingers stopped on the bottle).
_GRASP_PHASES = frozenset({OutcomePhase.GRASPED, OutcomePhase.LIFTING, OutcomePhase.HOLDING})


@dataclass(frozen=True)
class Criterion:
    """Thresholds of the success criterion (see the module docstring).

    ``max_self_contact_n`` (1 N): MuJoCo reports a contact as soon as two geoms are within their margin,
    and a grazing or just-touching contact carries a force of ~0 N; a link pressing on another link or on
    the table carries at least a share of a link's weight (the UR5e's lightest link, wrist 3, weighs
    ≈ 1.8 N; the 2F-85 ≈ 9 N) or of the servo's effort, so anything above 1 N is a collision and nothing
    below it is. ``max_person_contact_n`` (10 N): safety near people; a graze of the hand at the handover
    passes, a push that a person feels as one fails (an order of magnitude below the ISO/TS 15066
    quasi-static limits for the hand and forearm, which are above 100 N).
    """

    lift_m: float = 0.10
    min_rise_fraction: float = 0.8
    hold_s: float = 5.0
    watch_s: float = 2.0
    max_slip_m: float = 0.01
    max_rotation_rad: float = math.radians(5.0)
    max_touch_n: float = 2.0
    max_tilt_rad: float = math.radians(5.0)
    max_self_contact_n: float = 1.0
    max_person_contact_n: float = 10.0
    speed_limit_rad_s: float = math.pi
    speed_tolerance: float = 1.02  # measured speed may overshoot the limit by 2 % (servo ripple)

    @property
    def hold_and_watch_s(self) -> float:
        """From the hold start to the decision (s)."""
        return self.hold_s + self.watch_s


class OutcomeWorld(Protocol):
    """What the monitor reads of the world each tick (:class:`~coupled_ds_ros.sim.mujoco.world.PhysicsWorld`;
    the tests drive it with a fake). Units and frames as in the module docstring."""

    time_s: float
    qdot_rad_s: np.ndarray
    effort_limit_nm: np.ndarray
    hand_holding: bool

    def torque_demand_nm(self) -> np.ndarray: ...
    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]: ...
    def bottle_pose(self) -> tuple[np.ndarray, np.ndarray]: ...
    def bottle_tilt_rad(self) -> float: ...
    def contacts(self) -> Contacts: ...
    def person_contact_n(self) -> float: ...
    def self_contacts(self) -> list[tuple[str, str, float]]: ...


def _missing(world: object, name: str, what: str) -> AttributeError:
    return AttributeError(
        f"{type(world).__name__} has no {name}(): the outcome monitor needs {what} every tick "
        "(the Menagerie world provides it; see coupled_ds_ros/sim/mujoco/outcome.py)")


def _person_n(world: OutcomeWorld) -> float:
    """``world.person_contact_n()`` (N), or a clear AttributeError when the world has no such method."""
    try:
        fn = world.person_contact_n
    except AttributeError:
        raise _missing(world, "person_contact_n", "the robot–person contact force") from None
    return float(fn())


def _self_contacts(world: OutcomeWorld) -> list[tuple[str, str, float]]:
    """``world.self_contacts()``, or a clear AttributeError when the world has no such method."""
    try:
        fn = world.self_contacts
    except AttributeError:
        raise _missing(world, "self_contacts", "the robot–robot and robot–table contacts") from None
    return list(fn())


def _in_tcp(p_tcp: np.ndarray, q_tcp: np.ndarray, p_b: np.ndarray, q_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bottle's pose in the TCP frame: ``(p (3,) m, q (4,) wxyz)``."""
    q_inv = quat.conj(q_tcp)
    return quat.rotate(q_inv, p_b - p_tcp), quat.mul(q_inv, q_b)


class _Reading:
    """What the monitor reads of the world on one tick. The poses and the tilt (most of the monitor's cost)
    are read only when a check or a log row asks for them, at most once a tick; the rest always."""

    def __init__(self, world: OutcomeWorld) -> None:
        self.world = world
        self.t = float(world.time_s)
        self.speed = float(np.max(np.abs(world.qdot_rad_s)))
        self.ratios = np.abs(world.torque_demand_nm()) / world.effort_limit_nm
        self.ratio = float(np.max(self.ratios))
        self.contacts = world.contacts()
        self.person_n = _person_n(world)
        selfs = _self_contacts(world)
        worst = max(selfs, key=lambda c: c[2]) if selfs else None
        self.self_n = 0.0 if worst is None else float(worst[2])
        #: the two geoms of the strongest self contact, when it presses (> 0 N)
        self.geoms = None if worst is None or self.self_n <= 0.0 else (str(worst[0]), str(worst[1]))
        self.hand_holding = bool(world.hand_holding)

    @functools.cached_property
    def tcp(self) -> tuple[np.ndarray, np.ndarray]:
        p, q = self.world.tcp_pose()
        return np.asarray(p, dtype=float), np.asarray(q, dtype=float)

    @functools.cached_property
    def bottle(self) -> tuple[np.ndarray, np.ndarray]:
        p, q = self.world.bottle_pose()
        return np.asarray(p, dtype=float), np.asarray(q, dtype=float)

    @functools.cached_property
    def tilt(self) -> float:
        return float(self.world.bottle_tilt_rad())

    def row(self, phase: OutcomePhase) -> dict[str, Any]:
        """The trial-log row of this tick (plain values; see :func:`judge_log`)."""
        (p_tcp, q_tcp), (p_b, q_b), c = self.tcp, self.bottle, self.contacts
        return {
            "t_s": self.t, "phase": phase.value,
            "bottle_p_m": p_b.tolist(), "bottle_q_wxyz": q_b.tolist(),
            "tcp_p_m": p_tcp.tolist(), "tcp_q_wxyz": q_tcp.tolist(),
            "left_pad_n": float(c.left_pad_n), "right_pad_n": float(c.right_pad_n),
            "other_robot_n": float(c.other_robot_n), "table_n": float(c.table_n),
            "person_n": self.person_n, "self_contact_n": self.self_n,
            "self_contact_geoms": None if self.geoms is None else list(self.geoms),
            "hand_holding": self.hand_holding, "tilt_rad": self.tilt,
            "joint_speed_rad_s": self.speed, "torque_ratio": self.ratio,
        }


@dataclass
class OutcomeMonitor:
    """Fed once per control tick with the world and what the controller is doing; classifies at the end.

    Phases the runner reports (:class:`OutcomePhase`): ``approach`` (before the close command),
    ``closing``, ``grasped`` (fingers stopped on the bottle), ``lifting``, ``holding`` (the lift is done;
    the hold clock runs, and keeps running through the watch: the runner goes on reporting ``holding``),
    ``retry`` (the fingers closed on nothing: opening and backing off before the next approach),
    ``missed`` (closed on nothing, given up), ``fault`` (the controller stopped for another reason: judged
    at the end, as a time-out). Before the grasp, ``approach`` ticks count every robot contact on the
    bottle and ``closing``, ``retry``, ``fault`` and ``missed`` ticks the contact of the parts other than the
    pads (the fingers are on or around the bottle); the tilt counts in all of them while the person does
    not hold the bottle. Once the grasp happened, every later tick is judged as in the hand, whatever the
    phase. An unknown phase raises ``ValueError``.

    ``log``: the trial log (see the module docstring and :func:`judge_log`), rows of plain values.
    """

    criterion: Criterion = field(default_factory=Criterion)
    log_every_s: float = 0.01
    failure: Failure | None = None
    failure_time_s: float | None = None
    detail: str = ""
    close_time_s: float | None = None
    grasp_time_s: float | None = None
    hold_start_s: float | None = None
    success_time_s: float | None = None
    max_touch_before_close_n: float = 0.0
    max_tilt_before_close_rad: float = 0.0
    max_slip_m: float = 0.0
    max_rotation_rad: float = 0.0
    rise_m: float = 0.0
    max_joint_speed_rad_s: float = 0.0
    max_torque_ratio: float = 0.0
    max_person_contact_n: float = 0.0
    max_self_contact_n: float = 0.0
    #: the two geoms of the strongest self contact so far (None before any)
    max_self_contact_geoms: tuple[str, str] | None = None
    missed_closes: int = 0
    #: the failure is ``unsafe`` for a joint speed (not a torque demand) above its limit
    unsafe_joint_speed: bool = False
    log: list[dict[str, Any]] = field(default_factory=list)
    _ref_p_in_tcp: np.ndarray | None = None
    _ref_q_in_tcp: np.ndarray | None = None
    _bottle_z_at_grasp: float = 0.0
    _next_log_s: float = 0.0
    _last_phase: OutcomePhase | None = None

    @property
    def decided(self) -> bool:
        """True once the outcome cannot change (a failure, or the hold and watch completed)."""
        return self.failure is not None or self.success_time_s is not None

    @property
    def succeeded(self) -> bool:
        return self.failure is None and self.success_time_s is not None

    def _fail(self, t: float, failure: Failure, detail: str) -> None:
        if self.failure is None:
            self.failure, self.failure_time_s, self.detail = failure, t, detail

    def update(self, world: OutcomeWorld, phase: OutcomePhase | str) -> None:
        """One tick: ``phase`` as in the class docstring."""
        if self.decided:
            return
        phase = OutcomePhase(phase)
        r = _Reading(world)
        self.max_joint_speed_rad_s = max(self.max_joint_speed_rad_s, r.speed)
        self.max_torque_ratio = max(self.max_torque_ratio, r.ratio)
        self.max_person_contact_n = max(self.max_person_contact_n, r.person_n)
        if r.self_n > self.max_self_contact_n:
            self.max_self_contact_n, self.max_self_contact_geoms = r.self_n, r.geoms
        event = phase is not self._last_phase
        self._last_phase = phase
        event |= self._judge(r, phase)
        due = r.t >= self._next_log_s - _EPS_S
        if due:
            self._next_log_s += self.log_every_s
            if self._next_log_s <= r.t:  # fed late (the first tick, or a gap): the next row a period from now
                self._next_log_s = r.t + self.log_every_s
        if due or event or self.decided:
            self.log.append(r.row(phase))

    def _judge(self, r: _Reading, phase: OutcomePhase) -> bool:
        """The checks of one tick, in the first-match order; True when the tick is an event for the log
        (the grasp, the hold start; a failure or the success show in :attr:`decided`)."""
        c, t = self.criterion, r.t
        if r.speed > c.speed_limit_rad_s * c.speed_tolerance:
            self.unsafe_joint_speed = True
            self._fail(t, Failure.UNSAFE, f"joint speed {r.speed:.2f} rad/s > {c.speed_limit_rad_s:.2f}")
            return False
        if r.ratio > 1.0:
            self._fail(t, Failure.UNSAFE,
                       f"joint {int(np.argmax(r.ratios)) + 1} torque demand {r.ratio:.2f} × its limit")
            return False
        if r.self_n > c.max_self_contact_n:
            a, b = r.geoms or ("?", "?")
            self._fail(t, Failure.SELF_COLLISION, f"robot contact {a} – {b} with {r.self_n:.1f} N")
            return False
        if r.person_n > c.max_person_contact_n:
            self._fail(t, Failure.TOUCHED_PERSON, f"robot pressed on the person with {r.person_n:.1f} N")
            return False
        if self._ref_p_in_tcp is None and phase not in _GRASP_PHASES:
            return self._before_grasp(r, phase)
        return self._in_hand(r, phase)

    def _before_grasp(self, r: _Reading, phase: OutcomePhase) -> bool:
        c, t = self.criterion, r.t
        approaching = phase is OutcomePhase.APPROACH
        touch = r.contacts.robot_n if approaching else r.contacts.other_robot_n
        what = "the robot" if approaching else "a robot part other than the pads"
        self.max_touch_before_close_n = max(self.max_touch_before_close_n, touch)
        if not r.hand_holding:
            tilt = r.tilt
            self.max_tilt_before_close_rad = max(self.max_tilt_before_close_rad, tilt)
            if tilt > c.max_tilt_rad:
                self._fail(t, Failure.KNOCKED_OVER, f"bottle tilted {math.degrees(tilt):.1f}° before the grasp "
                                                    f"({phase.value})")
                return False
        if touch > c.max_touch_n:
            self._fail(t, Failure.PUSHED_AWAY, f"{what} touched the bottle with {touch:.1f} N before the grasp "
                                               f"({phase.value})")
            return False
        if phase is OutcomePhase.CLOSING and self.close_time_s is None:
            self.close_time_s = t
        elif phase is OutcomePhase.RETRY and self.close_time_s is not None:  # the first tick after a missed close
            self.missed_closes += 1
            self.close_time_s = None
        elif phase is OutcomePhase.MISSED:
            self._fail(t, Failure.CLOSED_ON_NOTHING, "the gripper closed without stopping on the bottle")
        return False

    def _in_hand(self, r: _Reading, phase: OutcomePhase) -> bool:
        c, t = self.criterion, r.t
        (p_tcp, q_tcp), (p_b, q_b) = r.tcp, r.bottle
        p_in, q_in = _in_tcp(p_tcp, q_tcp, p_b, q_b)
        if self._ref_p_in_tcp is None:  # first tick after the fingers stopped on the bottle
            self.grasp_time_s = t
            self._ref_p_in_tcp, self._ref_q_in_tcp = p_in, q_in
            self._bottle_z_at_grasp = float(p_b[2])
            return True
        slip = float(np.linalg.norm(p_in - self._ref_p_in_tcp))
        turn = float(quat.distance(q_in, self._ref_q_in_tcp))
        self.max_slip_m = max(self.max_slip_m, slip)
        self.max_rotation_rad = max(self.max_rotation_rad, turn)
        self.rise_m = float(p_b[2]) - self._bottle_z_at_grasp
        if slip > c.max_slip_m:
            self._fail(t, Failure.SLIPPED, f"bottle slipped {slip * 100:.1f} cm in the gripper")
            return False
        if turn > c.max_rotation_rad:
            self._fail(t, Failure.SLIPPED, f"bottle turned {math.degrees(turn):.1f}° in the gripper")
            return False
        started = phase is OutcomePhase.HOLDING and self.hold_start_s is None
        if started:
            self.hold_start_s = t
        if self.hold_start_s is None:
            return False
        if self.rise_m < c.min_rise_fraction * c.lift_m:
            what = "rose" if started else "sank to"
            self._fail(t, Failure.SLIPPED,
                       f"bottle {what} {self.rise_m * 100:.1f} cm of a {c.lift_m * 100:.0f} cm lift")
            return False
        if t >= self.hold_start_s + c.hold_and_watch_s - _EPS_S:
            self.success_time_s = t
        return started

    def finish(self, t_s: float) -> None:
        """End of the trial at ``t_s``: an undecided trial failed (it never succeeds here)."""
        if not self.decided:
            if self.close_time_s is None and self.grasp_time_s is None:
                after = f" after {self.missed_closes} close(s) on nothing" if self.missed_closes else ""
                self._fail(t_s, Failure.TIMED_OUT, f"no close within the time budget{after}")
            elif self.grasp_time_s is None:
                self._fail(t_s, Failure.CLOSED_ON_NOTHING, "the gripper never stopped on the bottle")
            elif self.hold_start_s is None:
                self._fail(t_s, Failure.SLIPPED, "the lift did not complete within the time budget")
            else:
                self._fail(t_s, Failure.SLIPPED,
                           f"the trial ended {t_s - self.hold_start_s:.2f} s into the "
                           f"{self.criterion.hold_and_watch_s:g} s hold and watch")

    def summary(self) -> dict[str, Any]:
        return {
            "success": self.succeeded,
            "failure": None if self.failure is None else self.failure.value,
            "failure_time_s": self.failure_time_s,
            "detail": self.detail,
            "close_time_s": self.close_time_s,
            "grasp_time_s": self.grasp_time_s,
            "hold_start_s": self.hold_start_s,
            "success_time_s": self.success_time_s,
            "rise_m": self.rise_m,
            "max_slip_m": self.max_slip_m,
            "max_rotation_in_hand_deg": math.degrees(self.max_rotation_rad),
            "max_touch_before_close_n": self.max_touch_before_close_n,
            "max_tilt_before_close_deg": math.degrees(self.max_tilt_before_close_rad),
            "max_person_contact_n": self.max_person_contact_n,
            "max_self_contact_n": self.max_self_contact_n,
            "max_self_contact_geoms": None if self.max_self_contact_geoms is None
            else list(self.max_self_contact_geoms),
            "max_joint_speed_rad_s": self.max_joint_speed_rad_s,
            "max_torque_ratio": self.max_torque_ratio,
            "missed_closes": self.missed_closes,
        }


def _rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices (rad, [0, π]): from the trace of ``R_aᵀ R_b``."""
    cos = (float(np.trace(R_a.T @ R_b)) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, cos)))


def judge_log(log: Sequence[dict[str, Any]], criterion: Criterion | None = None) -> tuple[bool, Failure | None]:
    """The verdict re-derived from the trial log's rows alone (:attr:`OutcomeMonitor.log`): a second, plain
    implementation of the criterion in the module docstring (poses through rotation matrices, not
    quaternions), to check the monitor's. Returns ``(success, failure)``; a log that ends undecided is
    judged as :meth:`OutcomeMonitor.finish` judges the end of a trial."""
    c = criterion or Criterion()
    closed = grasped = False
    ref_p = ref_R = None
    z0 = 0.0
    hold_start: float | None = None
    for row in log:
        t, phase = float(row["t_s"]), row["phase"]
        if row["joint_speed_rad_s"] > c.speed_limit_rad_s * c.speed_tolerance or row["torque_ratio"] > 1.0:
            return False, Failure.UNSAFE
        if row["self_contact_n"] > c.max_self_contact_n:
            return False, Failure.SELF_COLLISION
        if row["person_n"] > c.max_person_contact_n:
            return False, Failure.TOUCHED_PERSON
        if not grasped and phase not in ("grasped", "lifting", "holding"):
            if not row["hand_holding"] and row["tilt_rad"] > c.max_tilt_rad:
                return False, Failure.KNOCKED_OVER
            touch = row["other_robot_n"]
            if phase == "approach":
                touch += row["left_pad_n"] + row["right_pad_n"]
            if touch > c.max_touch_n:
                return False, Failure.PUSHED_AWAY
            if phase == "missed":
                return False, Failure.CLOSED_ON_NOTHING
            closed = (closed or phase == "closing") and phase != "retry"
            continue
        R_tcp = quat.to_matrix(np.array(row["tcp_q_wxyz"]))
        R_in = R_tcp.T @ quat.to_matrix(np.array(row["bottle_q_wxyz"]))
        p_in = R_tcp.T @ (np.array(row["bottle_p_m"]) - np.array(row["tcp_p_m"]))
        z = float(row["bottle_p_m"][2])
        if not grasped:
            grasped, ref_p, ref_R, z0 = True, p_in, R_in, z
            continue
        if np.linalg.norm(p_in - ref_p) > c.max_slip_m or _rotation_angle_rad(ref_R, R_in) > c.max_rotation_rad:
            return False, Failure.SLIPPED
        if hold_start is None and phase == "holding":
            hold_start = t
        if hold_start is not None:
            if z - z0 < c.min_rise_fraction * c.lift_m:
                return False, Failure.SLIPPED
            if t >= hold_start + c.hold_and_watch_s - _EPS_S:
                return True, None
    if grasped:
        return False, Failure.SLIPPED
    return False, Failure.CLOSED_ON_NOTHING if closed else Failure.TIMED_OUT
