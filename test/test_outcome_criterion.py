"""The grasp-trial success criterion (coupled_ds_ros/sim/mujoco/outcome.py) driven tick by tick with a fake world:
a clean grasp succeeds only after the hold and the watch; a slip, a turn in the hand, a sink, a finger on the
bottle during the close, a self collision, a press on the person each fail in their class; judge_log re-derives
every verdict from the trial log alone.

The fake trial (2 ms ticks, base frame, m, s, N): approach 0–0.5 s (the TCP comes along +x to the bottle's
axis at (0.7, 0, 0.1)), closing 0.5–0.7 s (the pads press 30 N from 0.6 s), lifting 0.7–2.7 s (TCP and bottle
rise 0.10 m), holding from 2.7 s: the hold starts at the first holding tick and the verdict falls 5 + 2 s later.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

pytest.importorskip("mujoco")

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.sim.mujoco.outcome import Criterion, Failure, OutcomeMonitor, judge_log
from coupled_ds_ros.sim.mujoco.world import Contacts

DT_S = 0.002
APPROACH_END_S, CLOSE_END_S, LIFT_END_S = 0.5, 0.7, 2.7
PAD_CONTACT_S = 0.6
LIFT_M = Criterion().lift_m
BOTTLE_XYZ_M = np.array([0.7, 0.0, 0.1])
#: TCP orientation: approach axis z_TCP along base +x (a quarter turn about base y)
Q_TCP = np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0])
#: the hold starts at the first holding tick, the verdict is due hold_s + watch_s later
HOLD_START_S = LIFT_END_S
VERDICT_S = HOLD_START_S + Criterion().hold_s + Criterion().watch_s


@dataclass
class FakeWorld:
    """What OutcomeMonitor reads of a PhysicsWorld, including the two methods the Menagerie world adds."""

    time_s: float = 0.0
    qdot_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(6))
    effort_limit_nm: np.ndarray = field(default_factory=lambda: np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0]))
    torque_nm: np.ndarray = field(default_factory=lambda: np.zeros(6))
    tcp_p: np.ndarray = field(default_factory=lambda: np.array([0.5, 0.0, 0.1]))
    tcp_q: np.ndarray = field(default_factory=lambda: Q_TCP.copy())
    bottle_p: np.ndarray = field(default_factory=lambda: BOTTLE_XYZ_M.copy())
    bottle_q: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())
    hand_holding: bool = False
    left_pad_n: float = 0.0
    right_pad_n: float = 0.0
    other_robot_n: float = 0.0
    table_n: float = 0.0
    person_n: float = 0.0
    selfs: list[tuple[str, str, float]] = field(default_factory=list)

    def torque_demand_nm(self) -> np.ndarray:
        return self.torque_nm.copy()

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.tcp_p.copy(), self.tcp_q.copy()

    def bottle_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.bottle_p.copy(), self.bottle_q.copy()

    def bottle_tilt_rad(self) -> float:
        z = quat.rotate(self.bottle_q, np.array([0.0, 0.0, 1.0]))
        return float(math.acos(max(-1.0, min(1.0, z[2]))))

    def contacts(self) -> Contacts:
        return Contacts(self.left_pad_n, self.right_pad_n, self.other_robot_n, self.table_n)

    def person_contact_n(self) -> float:
        return self.person_n

    def self_contacts(self) -> list[tuple[str, str, float]]:
        return list(self.selfs)


Disturb = Callable[[FakeWorld, float, str], None]


def phase_at(t: float) -> str:
    if t < APPROACH_END_S:
        return "approach"
    if t < CLOSE_END_S:
        return "closing"
    return "lifting" if t < LIFT_END_S else "holding"


def clean_world_at(w: FakeWorld, t: float) -> None:
    """The undisturbed trial's world at ``t``."""
    lift = LIFT_M * min(max((t - CLOSE_END_S) / (LIFT_END_S - CLOSE_END_S), 0.0), 1.0)
    w.time_s = t
    w.tcp_p = np.array([0.5 + 0.2 * min(t / APPROACH_END_S, 1.0), 0.0, BOTTLE_XYZ_M[2] + lift])
    w.tcp_q = Q_TCP.copy()
    w.bottle_p = BOTTLE_XYZ_M + np.array([0.0, 0.0, lift])
    w.bottle_q = quat.IDENTITY.copy()
    w.left_pad_n = w.right_pad_n = 30.0 if t >= PAD_CONTACT_S else 0.0
    w.other_robot_n = w.person_n = 0.0
    w.table_n = 5.0 if lift < 0.001 else 0.0
    w.selfs = []


def drive(disturb: Disturb | None = None, end_s: float = VERDICT_S + 1.0, criterion: Criterion | None = None,
          finish: bool = True, phases: Callable[[float], str] = phase_at) -> OutcomeMonitor:
    """Tick the fake trial (world, then ``disturb(world, t, phase)``, then the monitor) until decided or
    ``end_s``; then ``finish`` as the runner does. ``phases``: what the runner reports at ``t``."""
    m = OutcomeMonitor(criterion or Criterion())
    w = FakeWorld()
    k = 0
    while not m.decided:
        k += 1
        t = k * DT_S
        if t > end_s + 1e-9:
            break
        phase = phases(t)
        clean_world_at(w, t)
        if disturb is not None:
            disturb(w, t, phase)
        m.update(w, phase)
    if finish:
        m.finish(w.time_s)
    return m


def assert_judge_agrees(m: OutcomeMonitor) -> None:
    assert judge_log(m.log, m.criterion) == (m.succeeded, m.failure)


def rotated_about_bottle_z(deg: float) -> np.ndarray:
    return quat.exp(np.array([0.0, 0.0, math.radians(deg) / 2.0]))


# --------------------------------------------------------------------------------------------- success


def test_a_clean_grasp_lift_hold_and_watch_succeeds_only_after_the_hold_and_the_watch() -> None:
    m = drive()
    assert m.succeeded and m.failure is None, m.summary()
    assert m.hold_start_s == pytest.approx(HOLD_START_S, abs=DT_S)
    c = m.criterion
    assert c.hold_s == 5.0 and c.watch_s == 2.0
    assert m.success_time_s - m.hold_start_s == pytest.approx(c.hold_s + c.watch_s, abs=DT_S)
    assert m.success_time_s - m.hold_start_s >= c.hold_s + c.watch_s - 1e-9
    assert m.summary()["rise_m"] == pytest.approx(LIFT_M, abs=1e-3)
    assert_judge_agrees(m)


def test_a_trial_that_ends_during_the_watch_is_not_a_success() -> None:
    m = drive(end_s=HOLD_START_S + Criterion().hold_s + 1.0)  # the hold is over, the watch is not
    assert not m.succeeded and m.failure is Failure.SLIPPED
    assert "hold and watch" in m.detail
    assert_judge_agrees(m)


# --------------------------------------------------------------------------------------------- in the hand


def slip_during_watch(dx_m: float, only_one_tick: bool = False) -> Disturb:
    t0 = HOLD_START_S + Criterion().hold_s + 0.5 + 0.001  # in the watch, between two 10 ms log rows

    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if t >= t0 and (not only_one_tick or t < t0 + DT_S):
            w.bottle_p = w.bottle_p + np.array([0.0, dx_m, 0.0])  # along the fingers: TCP y = base y
    return disturb


def test_a_slip_of_1_1_cm_during_the_watch_fails_slipped() -> None:
    m = drive(slip_during_watch(0.011))
    assert m.failure is Failure.SLIPPED and "slipped 1.1 cm" in m.detail
    assert m.failure_time_s > HOLD_START_S + m.criterion.hold_s  # after the hold: the watch caught it
    assert m.summary()["max_slip_m"] == pytest.approx(0.011, abs=1e-6)
    assert_judge_agrees(m)


def test_a_slip_of_0_9_cm_during_the_watch_still_succeeds() -> None:
    m = drive(slip_during_watch(0.009))
    assert m.succeeded, m.summary()
    assert_judge_agrees(m)


def test_a_slip_lasting_one_tick_between_log_rows_is_in_the_log_and_judge_log_agrees() -> None:
    m = drive(slip_during_watch(0.011, only_one_tick=True))
    assert m.failure is Failure.SLIPPED
    assert round(m.failure_time_s / DT_S) % round(m.log_every_s / DT_S) != 0  # not a periodic row's tick
    assert m.log[-1]["t_s"] == m.failure_time_s
    assert_judge_agrees(m)


def turn_in_hand(deg: float) -> Disturb:
    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if t >= HOLD_START_S + 1.0:  # about the bottle's own axis: its position in the TCP frame unchanged
            w.bottle_q = rotated_about_bottle_z(deg)
    return disturb


def test_a_6_degree_rotation_in_the_hand_fails_slipped() -> None:
    m = drive(turn_in_hand(6.0))
    assert m.failure is Failure.SLIPPED and "turned 6.0°" in m.detail
    assert m.max_slip_m < 1e-9  # the position in the TCP frame did not move: the rotation alone failed it
    assert m.summary()["max_rotation_in_hand_deg"] == pytest.approx(6.0, abs=1e-6)
    assert_judge_agrees(m)


def test_a_4_degree_rotation_in_the_hand_passes() -> None:
    m = drive(turn_in_hand(4.0))
    assert m.succeeded, m.summary()
    assert_judge_agrees(m)


def test_the_rotation_in_the_hand_is_relative_to_the_tcp_so_turning_with_the_tcp_passes() -> None:
    turn = rotated_about_bottle_z(30.0)

    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if t >= HOLD_START_S + 1.0:  # the wrist turns 30° about base z, the bottle with it
            w.tcp_q, w.bottle_q = quat.mul(turn, w.tcp_q), quat.mul(turn, w.bottle_q)
            w.bottle_p = w.tcp_p + quat.rotate(turn, w.bottle_p - w.tcp_p)
    m = drive(disturb)
    assert m.succeeded, m.summary()
    assert_judge_agrees(m)


def test_a_bottle_lowered_back_during_the_hold_fails_slipped() -> None:
    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if t >= HOLD_START_S + 2.0:  # the arm lowers the bottle 5 cm with it still in the hand
            w.tcp_p, w.bottle_p = w.tcp_p - [0, 0, 0.05], w.bottle_p - [0, 0, 0.05]
    m = drive(disturb)
    assert m.failure is Failure.SLIPPED and "sank" in m.detail
    assert_judge_agrees(m)


# --------------------------------------------------------------------------------------------- before the grasp


def finger_on_bottle(newton: float, phase_wanted: str) -> Disturb:
    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if phase == phase_wanted and t > APPROACH_END_S - 0.05:
            w.other_robot_n = newton
    return disturb


def test_a_finger_pressing_3_n_on_the_bottle_during_the_close_fails_pushed_away() -> None:
    m = drive(finger_on_bottle(3.0, "closing"))
    assert m.failure is Failure.PUSHED_AWAY and "3.0 N" in m.detail and "closing" in m.detail
    assert APPROACH_END_S <= m.failure_time_s < CLOSE_END_S
    assert_judge_agrees(m)


def test_the_pads_pressing_on_the_bottle_during_the_close_are_not_a_push() -> None:
    m = drive()  # the clean trial closes with 30 N per pad
    assert m.succeeded and m.log[-1]["left_pad_n"] == 30.0


def test_a_touch_of_2_5_n_before_the_close_fails_pushed_away() -> None:
    m = drive(finger_on_bottle(2.5, "approach"))
    assert m.failure is Failure.PUSHED_AWAY and m.failure_time_s < APPROACH_END_S
    assert m.close_time_s is None
    assert_judge_agrees(m)


@pytest.mark.parametrize("held, failure", [(False, Failure.KNOCKED_OVER), (True, None)])
def test_a_6_degree_tilt_during_the_close_fails_knocked_over_unless_the_person_holds_the_bottle(held, failure):
    tipped = quat.exp(np.array([math.radians(6.0) / 2.0, 0.0, 0.0]))

    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if phase == "closing":
            w.bottle_q, w.hand_holding = tipped, held
    m = drive(disturb)
    assert m.failure is failure, m.summary()
    if failure is not None:
        assert APPROACH_END_S <= m.failure_time_s < CLOSE_END_S
    assert_judge_agrees(m)


def test_a_missed_close_retried_then_held_succeeds_and_counts_the_miss() -> None:
    def phases(t: float) -> str:  # a first close on nothing at 0.2-0.3 s, opened and backed off until 0.4 s
        if 0.2 <= t < 0.3:
            return "closing"
        return "retry" if 0.3 <= t < 0.4 else phase_at(t)
    m = drive(phases=phases)
    assert m.succeeded and m.missed_closes == 1, m.summary()
    assert_judge_agrees(m)


@pytest.mark.parametrize("last_phase, failure", [("missed", Failure.CLOSED_ON_NOTHING),
                                                 ("closing", Failure.CLOSED_ON_NOTHING),
                                                 ("approach", Failure.TIMED_OUT), ("fault", Failure.TIMED_OUT)])
def test_a_trial_that_never_grasps_fails_closed_on_nothing_after_a_close_else_timed_out(last_phase, failure):
    def phases(t: float) -> str:
        return "closing" if last_phase in ("missed", "closing") and 0.5 <= t < 0.7 else (
            last_phase if t >= 0.5 else "approach")
    def no_pads_while_approaching(w: FakeWorld, t: float, phase: str) -> None:
        if phase == "approach":
            w.left_pad_n = w.right_pad_n = 0.0
    m = drive(no_pads_while_approaching, phases=phases, end_s=3.0)
    assert m.failure is failure, m.summary()
    assert_judge_agrees(m)


def test_a_6_degree_tilt_while_backing_off_from_a_missed_close_fails_knocked_over() -> None:
    tipped = quat.exp(np.array([math.radians(6.0) / 2.0, 0.0, 0.0]))

    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if phase == "retry":
            w.bottle_q = tipped
    m = drive(disturb, phases=lambda t: "retry" if 0.3 <= t < 0.4 else phase_at(t))
    assert m.failure is Failure.KNOCKED_OVER and "retry" in m.detail
    assert_judge_agrees(m)


# --------------------------------------------------------------------------------------------- at all times


def self_contact(newton: float) -> Disturb:
    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if t >= 1.5:  # while lifting: a grazing wrist contact and the forearm on the table
            w.selfs = [("wrist_3_link", "upper_arm_link", 0.2), ("forearm_link", "table", newton)]
    return disturb


def test_a_5_n_self_contact_fails_self_collision_naming_both_geoms() -> None:
    m = drive(self_contact(5.0))
    assert m.failure is Failure.SELF_COLLISION
    assert "forearm_link" in m.detail and "table" in m.detail and "5.0 N" in m.detail
    s = m.summary()
    assert s["max_self_contact_n"] == 5.0 and s["max_self_contact_geoms"] == ["forearm_link", "table"]
    assert m.log[-1]["self_contact_geoms"] == ["forearm_link", "table"]
    assert_judge_agrees(m)


def test_a_self_contact_below_1_n_is_a_graze_not_a_collision() -> None:
    m = drive(self_contact(0.8))
    assert m.succeeded, m.summary()
    assert m.summary()["max_self_contact_n"] == 0.8
    assert_judge_agrees(m)


@pytest.mark.parametrize("newton, failure", [(12.0, Failure.TOUCHED_PERSON), (8.0, None)])
def test_a_12_n_press_on_the_person_fails_touched_person_and_8_n_does_not(newton, failure):
    def disturb(w: FakeWorld, t: float, phase: str) -> None:
        if 0.3 <= t < 0.4:  # the hand at the handover, during the approach
            w.person_n = newton
    m = drive(disturb)
    assert m.failure is failure, m.summary()
    if failure is not None:
        assert "12.0 N" in m.detail
    else:
        assert m.succeeded
    assert m.summary()["max_person_contact_n"] == newton
    assert_judge_agrees(m)


def test_on_one_tick_unsafe_wins_over_self_collision_which_wins_over_touched_person() -> None:
    def everything(w: FakeWorld, t: float, phase: str) -> None:
        if t >= 1.0:
            w.person_n, w.selfs = 20.0, [("a", "b", 5.0)]
            if t >= 1.0 + DT_S:
                return
            w.qdot_rad_s = np.full(6, 4.0)
    assert drive(everything).failure is Failure.UNSAFE

    def collision_and_person(w: FakeWorld, t: float, phase: str) -> None:
        if t >= 1.0:
            w.person_n, w.selfs = 20.0, [("a", "b", 5.0)]
    m = drive(collision_and_person)
    assert m.failure is Failure.SELF_COLLISION
    assert_judge_agrees(m)


def test_a_world_without_the_new_contact_methods_raises_a_clear_attribute_error() -> None:
    class OldWorld(FakeWorld):
        def __getattribute__(self, name: str):
            if name == "person_contact_n":
                raise AttributeError(name)
            return super().__getattribute__(name)

    with pytest.raises(AttributeError, match="person_contact_n"):
        OutcomeMonitor().update(OldWorld(time_s=0.002), "approach")


# --------------------------------------------------------------------------------------------- the log


def test_the_log_has_a_row_every_10_ms_with_the_truth_of_the_tick() -> None:
    m = drive()
    ts = np.array([r["t_s"] for r in m.log])
    assert np.all(np.diff(ts) <= m.log_every_s + 1e-9)
    assert len(ts) >= (m.success_time_s / m.log_every_s)
    row = m.log[-1]
    assert set(row) >= {"t_s", "phase", "bottle_p_m", "bottle_q_wxyz", "tcp_p_m", "tcp_q_wxyz", "left_pad_n",
                        "right_pad_n", "other_robot_n", "table_n", "person_n", "self_contact_n",
                        "self_contact_geoms", "hand_holding", "tilt_rad"}
    assert row["phase"] == "holding" and row["t_s"] == m.success_time_s


def test_judge_log_reads_the_rows_not_the_monitor() -> None:
    m = drive()
    assert judge_log(m.log) == (True, None)
    tampered = [dict(r) for r in m.log]
    tampered[-1]["bottle_p_m"] = [*tampered[-1]["bottle_p_m"][:2], tampered[-1]["bottle_p_m"][2] - 0.05]
    assert judge_log(tampered) == (False, Failure.SLIPPED)
    assert judge_log(m.log[:-1]) == (False, Failure.SLIPPED)  # cut before the verdict: the hold never ended
    assert judge_log([r for r in m.log if r["phase"] == "approach"]) == (False, Failure.TIMED_OUT)
