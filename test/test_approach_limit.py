"""The approach speed bound (control/approach_limit.py): its arithmetic, its memory of late ticks, and that a
supervisor ticking late settles onto a still target where without the bound it overshoots. Fake clock."""

import math

import numpy as np
import pytest
from test_ik_supervisor import FRAME, Q0, T0, Arm, fast_dls

from coupled_ds_ros.control.approach_limit import HOLD_S, MAX_INTERVAL_S, MAX_LOOP_GAIN, ApproachLimit
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics.from_default()


def test_the_bound_is_the_gain_times_the_distance_over_twice_the_interval_plus_the_twist_age():
    limit = ApproachLimit(max_loop_gain=0.5)
    limit.on_tick(0.004)
    assert limit.delay_s(0.002) == pytest.approx(0.010)
    assert limit.speed_bound_m_s(0.01, 0.002) == pytest.approx(0.5 * 0.01 / 0.010)
    assert limit.delay_s(-1.0) == pytest.approx(0.008)  # a stamp from the future counts as age 0


def test_before_any_tick_nothing_is_bounded():
    assert ApproachLimit().speed_bound_m_s(0.01, 0.0) == math.inf


def test_a_twist_within_the_bound_is_returned_unchanged_and_one_above_it_is_scaled_in_its_linear_part_only():
    limit = ApproachLimit(max_loop_gain=0.5)
    limit.on_tick(0.005)  # τ = 10 ms for a fresh twist: 0.5 m/s at 1 cm
    slow = np.array([0.3, 0.0, -0.4, 0.1, 0.2, 0.3])  # 0.5 m/s: at the bound
    assert limit.limit(slow, 0.01, 0.0) is slow and not limit.limited
    fast = np.array([0.6, 0.0, -0.8, 0.1, 0.2, 0.3])  # 1 m/s
    out = limit.limit(fast, 0.01, 0.0)
    assert limit.limited
    np.testing.assert_allclose(out[:3], [0.3, 0.0, -0.4])  # the direction kept, the speed at the bound
    np.testing.assert_allclose(out[3:], fast[3:])
    np.testing.assert_allclose(fast, [0.6, 0.0, -0.8, 0.1, 0.2, 0.3])  # the input is not modified


def test_at_the_goal_the_bound_is_zero():
    limit = ApproachLimit()
    limit.on_tick(0.002)
    np.testing.assert_array_equal(limit.limit(np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.5]), 0.0, 0.0)[:3], 0.0)


def test_a_late_tick_is_remembered_and_forgotten_with_time_constant_hold_s():
    limit = ApproachLimit(hold_s=HOLD_S)
    limit.on_tick(0.2)
    assert limit.interval_s == pytest.approx(0.2)
    for _ in range(round(HOLD_S / 0.002)):
        limit.on_tick(0.002)
    assert limit.interval_s == pytest.approx(0.2 * math.exp(-1.0), rel=1e-9)
    for _ in range(round(10 * HOLD_S / 0.002)):
        limit.on_tick(0.002)
    assert limit.interval_s == pytest.approx(0.002)  # back to the loop's own interval, not below it


@pytest.mark.parametrize("interval_s", [60.0, math.inf, math.nan])
def test_a_process_stopped_for_a_long_time_counts_as_max_interval_s(interval_s):
    limit = ApproachLimit()
    limit.on_tick(interval_s)
    assert limit.interval_s == MAX_INTERVAL_S


def test_a_clock_step_backwards_counts_as_no_interval():
    limit = ApproachLimit()
    limit.on_tick(-0.5)
    assert limit.interval_s == 0.0


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"max_loop_gain": 0.0}, "max_loop_gain must be > 0, got 0.0"),
    ({"max_loop_gain": math.nan}, "max_loop_gain must be > 0, got nan"),
    ({"hold_s": 0.0}, "hold_s must be finite and > 0 s, got 0.0"),
    ({"hold_s": math.inf}, "hold_s must be finite and > 0 s, got inf"),
])
def test_bad_settings_are_refused_naming_the_setting_and_its_value(kwargs, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        ApproachLimit(**kwargs)


def test_the_defaults_are_the_documented_ones_gain_one_half_memory_one_second_intervals_capped_at_half_a_second():
    limit = ApproachLimit()
    assert limit.limited is False  # nothing slowed yet
    assert (limit.max_loop_gain, limit.hold_s) == (MAX_LOOP_GAIN, HOLD_S) == (0.5, 1.0)  # docs/design.md §2.11
    assert MAX_INTERVAL_S == 0.5


# ------------------------------------------------------------------- the supervisor ticking late

STIFFNESS_PER_S = 44.0  # the shipped DS's fastest rate at its goal (module docstring)
INTERVAL_S = 0.04  # ik_node starved to 25 Hz
TWIST_AGE_S = 0.02


def _settle(kin, max_loop_gain: float, seconds: float = 4.0, target_speed_m_s: float = 0.0):
    """A DS of stiffness STIFFNESS_PER_S towards a still grasp position 3 cm off, evaluated on the TCP pose of
    the previous tick (the pose reaches the DS one tick late), its twist TWIST_AGE_S old when applied; the
    supervisor ticks every INTERVAL_S; the target reports ``target_speed_m_s`` along y (it stays where it is:
    only the supervisor's at-rest judgement sees it). (position errors m, states, was bounded) per tick."""
    arm = Arm(kin, dls=fast_dls(), resume_after_s=0.0)
    sup = arm.sup
    sup.approach.max_loop_gain = max_loop_gain
    p0, q0 = kin.fk(Q0)
    p_goal = p0 + np.array([0.0, 0.03, 0.0])
    q = Q0.copy()
    seen_p = p0
    errors, states, bounded = [], [], []
    t = T0
    for _ in range(round(seconds / INTERVAL_S)):
        sup.on_joint_state(t, list(UR_JOINT_NAMES), q.tolist(), t)
        sup.on_target(t, FRAME, p_goal, q0)
        sup.on_target_twist(t, np.array([0.0, target_speed_m_s, 0.0]), np.zeros(3))
        v = -STIFFNESS_PER_S * (seen_p - p_goal)
        sup.on_twist(t, FRAME, t - TWIST_AGE_S, v, np.zeros(3))
        out = sup.step(t)
        seen_p = kin.fk(q)[0]  # published this tick, used by the DS for the next twist
        q = q + out.command * INTERVAL_S
        t += INTERVAL_S
        errors.append(float(np.linalg.norm(kin.fk(q)[0] - p_goal)))
        states.append(out.state)
        bounded.append(sup.approach.limited)
    assert sup.approach.interval_s == pytest.approx(INTERVAL_S)  # measured between the steps, not clamped
    return np.array(errors), states, bounded


def test_a_supervisor_ticking_late_settles_onto_a_still_target_and_closes(kin):
    errors, states, bounded = _settle(kin, MAX_LOOP_GAIN)
    assert State.GRASPING in states and any(bounded)
    before = errors[: states.index(State.GRASPING)]
    assert np.all(np.diff(before) <= 1e-6), "the error shrinks every tick: no overshoot"


def test_without_the_bound_the_same_late_loop_overshoots_and_never_closes(kin):
    errors, states, _ = _settle(kin, math.inf)
    assert State.GRASPING not in states
    assert np.any(np.diff(errors) > 1e-3), "the error grows again: the TCP swings past the goal"


def test_a_moving_target_is_followed_unbounded_the_feedforward_must_keep_up(kin):
    _, states, bounded = _settle(kin, MAX_LOOP_GAIN, seconds=1.0, target_speed_m_s=0.2)
    assert State.TRACKING in states and not any(bounded)


def test_the_memory_decays_over_hold_s_seconds_whatever_hold_s_is():
    limit = ApproachLimit(hold_s=2.0)
    limit.on_tick(0.2)
    for _ in range(500):  # 1 s of 2 ms ticks: half the time constant
        limit.on_tick(0.002)
    assert limit.interval_s == pytest.approx(0.2 * math.exp(-0.5), rel=1e-9)


def test_an_integer_twist_is_scaled_in_floats():
    limit = ApproachLimit()
    limit.on_tick(0.005)
    out = limit.limit(np.array([1, 0, 0, 0, 0, 2]), 0.01, 0.0)  # 1 m/s against a bound of 0.5 m/s
    np.testing.assert_allclose(out, [0.5, 0.0, 0.0, 0.0, 0.0, 2.0])


def test_the_twist_age_is_counted_from_its_stamp_and_an_unstamped_twist_from_its_receipt(kin):
    stamped = Arm(kin, resume_after_s=0.0).sup
    assert stamped.twist_age_s(1.0) == math.inf  # no twist yet
    assert stamped.on_twist(1.0, FRAME, 0.75, np.zeros(3), np.zeros(3)) is None  # a clock that starts near 0
    assert stamped.twist_age_s(1.1) == pytest.approx(0.35)
    unstamped = Arm(kin, resume_after_s=0.0, allow_unstamped_twist=True).sup
    assert unstamped.on_twist(T0, FRAME, 0.0, np.zeros(3), np.zeros(3)) is None
    assert unstamped.twist_age_s(T0 + 0.01) == pytest.approx(0.01)
