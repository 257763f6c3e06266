"""TargetMonitor with a fake clock: staleness, and the prediction of a moving target through a Vicon dropout
(bounded horizon, only for a plausible twist, STALE_INPUT after timeout_s + horizon). No DDS."""

import math

import numpy as np
import pytest

from coupled_ds_ros.control.state import State
from coupled_ds_ros.control.target_monitor import Extrapolation, TargetMonitor
from coupled_ds_ros.control.target_tracker import TrackerConfig
from coupled_ds_ros.core import quaternion as quat

T0 = 1000.0  # the node's clock (s); stamps equal the receipt times
DT = 0.01  # Vicon at 100 Hz
TIMEOUT_S = 0.2
EXTRA = Extrapolation(horizon_s=0.3, after_s=0.03, min_speed_m_s=0.05, max_speed_m_s=1.0,
                      max_angular_speed_rad_s=3.0)
P0 = np.array([0.6, 0.0, 0.2])
Q_I = np.array([1.0, 0.0, 0.0, 0.0])

#: the extrapolation follows the full orientation (an object declared not symmetric: no grasp chosen about an axis)
NOT_SYMMETRIC = TrackerConfig(symmetry_axis_obj=())


def _monitor(extrapolation: Extrapolation | None = EXTRA) -> TargetMonitor:
    return TargetMonitor(NOT_SYMMETRIC, TIMEOUT_S, extrapolation)  # T_bW = T_OG = identity: grasp = object


def _feed(mon: TargetMonitor, v_m_s: np.ndarray, duration_s: float = 1.0, w_rad_s: float = 0.0) -> float:
    """Vicon samples of a bottle moving at ``v_m_s`` (and turning at ``w_rad_s`` about z) for ``duration_s``,
    each followed by a status step; returns the time of the last sample."""
    t = T0
    for i in range(round(duration_s / DT) + 1):
        t = T0 + i * DT
        q = quat.exp(np.array([0.0, 0.0, 0.5 * w_rad_s * i * DT]))
        assert mon.on_pose(t, "map", t, P0 + v_m_s * (i * DT), q).accepted
        step = mon.step(t)
        assert step.state is State.TRACKING and step.prediction is None  # fresh: never predicted
    return t


def _stale_time(mon: TargetMonitor, t_last: float, until_s: float = 1.0) -> tuple[float, list]:
    """Step the silent monitor every 2 ms; (first time it went stale, the predictions on the way)."""
    preds = []
    for k in range(1, round(until_s / 0.002)):
        now = t_last + k * 0.002
        step = mon.step(now)
        if step.went_stale:
            assert step.prediction is None and step.state is State.STALE_INPUT
            return now - t_last, preds
        if step.prediction is not None:
            preds.append((now, step.prediction))
    raise AssertionError("never went stale")


def test_moving_target_is_extrapolated_with_its_twist_for_the_horizon_then_stale_after_timeout_plus_horizon():
    mon = _monitor()
    v = np.array([0.0, -0.2, 0.0])
    t_last = _feed(mon, v)
    assert mon.step(t_last + 0.02).prediction is None  # within after_s: normal jitter, the last pose stands
    assert not mon.extrapolating
    age_stale, preds = _stale_time(mon, t_last)
    assert age_stale == pytest.approx(TIMEOUT_S + EXTRA.horizon_s, abs=0.003)  # not at timeout_s any more
    ages = [p.age_s for _, p in preds]
    assert min(ages) > EXTRA.after_s and max(ages) <= EXTRA.horizon_s + 1e-9
    assert max(ages) == pytest.approx(EXTRA.horizon_s, abs=0.003)  # predicted up to the horizon, not beyond
    p_last = mon_last_pose(v, t_last)
    for now, pred in preds:  # the last pose moved on with the (converged) twist estimate
        np.testing.assert_allclose(pred.v_grasp_base, v, atol=0.005)
        np.testing.assert_allclose(pred.p_grasp_base, p_last + pred.v_grasp_base * (now - t_last), atol=1e-9)
        assert quat.distance(pred.q_grasp_base, Q_I) < 1e-6
    assert mon.extrapolations == 1  # one dropout bridged
    assert not mon.extrapolating and mon.state is State.STALE_INPUT


def mon_last_pose(v: np.ndarray, t_last: float) -> np.ndarray:
    return P0 + v * (t_last - T0)


def test_extrapolating_flag_and_resume_on_the_next_good_pose():
    mon = _monitor()
    v = np.array([0.15, 0.0, 0.0])
    t_last = _feed(mon, v)
    step = mon.step(t_last + 0.1)
    assert step.prediction is not None and mon.extrapolating and step.state is State.TRACKING
    t_back = t_last + 0.15  # Vicon back, the bottle where it would be
    assert mon.on_pose(t_back, "map", t_back, mon_last_pose(v, t_back), Q_I).accepted
    assert not mon.extrapolating
    step = mon.step(t_back + 0.005)
    assert step.prediction is None and step.state is State.TRACKING
    age_stale, _ = _stale_time(mon, t_back)  # the next dropout is bridged again, counted again
    assert age_stale == pytest.approx(TIMEOUT_S + EXTRA.horizon_s, abs=0.003)
    assert mon.extrapolations == 2


def test_rotation_is_extrapolated_with_the_angular_velocity():
    mon = _monitor()
    w = 1.0  # rad/s about z
    t_last = _feed(mon, np.array([0.1, 0.0, 0.0]), w_rad_s=w)
    pred = mon.step(t_last + 0.2).prediction
    assert pred is not None
    np.testing.assert_allclose(pred.omega_grasp_base, [0.0, 0.0, w], atol=0.01)
    yaw_last = w * (t_last - T0)
    expected = quat.exp(np.array([0.0, 0.0, 0.5 * (yaw_last + pred.omega_grasp_base[2] * 0.2)]))
    assert quat.distance(pred.q_grasp_base, expected) < 1e-3


def test_still_target_is_held_not_drifted_and_goes_stale_after_timeout():
    """Below min_speed_m_s the twist is Vicon noise: no prediction, the old staleness rule."""
    mon = _monitor()
    rng = np.random.default_rng(3)
    t = T0
    for i in range(100):
        t = T0 + i * DT
        assert mon.on_pose(t, "map", t, P0 + rng.normal(0.0, 0.001, 3), Q_I).accepted
        mon.step(t)
    age_stale, preds = _stale_time(mon, t)
    assert preds == []
    assert age_stale == pytest.approx(TIMEOUT_S, abs=0.003)


@pytest.mark.parametrize("v, w", [
    (np.array([1.5, 0.0, 0.0]), 0.0),  # faster than a carried bottle (still under the outlier gate's 3 m/s)
    (np.array([0.2, 0.0, 0.0]), 5.0),  # turning faster than max_angular_speed_rad_s
])
def test_implausible_twist_is_never_extrapolated(v, w):
    mon = _monitor()
    t_last = _feed(mon, v, 0.5, w_rad_s=w)
    age_stale, preds = _stale_time(mon, t_last)
    assert preds == []
    assert age_stale == pytest.approx(TIMEOUT_S, abs=0.003)


def test_plausibility_bounds():
    e = EXTRA
    z = np.zeros(3)
    assert e.plausible(np.array([0.2, 0.0, 0.0]), z)
    assert not e.plausible(np.array([0.04, 0.0, 0.0]), z)  # noise
    assert not e.plausible(np.array([1.01, 0.0, 0.0]), z)
    assert not e.plausible(np.array([0.2, 0.0, 0.0]), np.array([0.0, 3.1, 0.0]))
    assert not e.plausible(np.array([math.nan, 0.0, 0.0]), z)
    assert not e.plausible(np.array([0.2, 0.0, 0.0]), np.array([math.inf, 0.0, 0.0]))
    assert not Extrapolation(horizon_s=0.0).plausible(np.array([0.2, 0.0, 0.0]), z)  # off


def test_off_by_default_keeps_the_old_staleness():
    for mon in (_monitor(None), _monitor(Extrapolation(horizon_s=0.0))):
        t_last = _feed(mon, np.array([0.0, 0.2, 0.0]))
        age_stale, preds = _stale_time(mon, t_last)
        assert preds == [] and mon.extrapolations == 0
        assert age_stale == pytest.approx(TIMEOUT_S, abs=0.003)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="min ≤ max"):
        _monitor(Extrapolation(horizon_s=0.3, min_speed_m_s=2.0, max_speed_m_s=1.0))
    with pytest.raises(ValueError, match="≥ 0"):
        _monitor(Extrapolation(horizon_s=-0.1))


def test_no_extrapolation_from_a_history_forgotten_by_a_reconfigure():
    mon = _monitor()
    t_last = _feed(mon, np.array([0.2, 0.0, 0.0]))
    mon.reconfigure(NOT_SYMMETRIC, TIMEOUT_S, EXTRA)
    age_stale, preds = _stale_time(mon, t_last)
    assert preds == []
    assert age_stale == pytest.approx(TIMEOUT_S, abs=0.003)


def test_each_bad_setting_is_refused_with_the_values_it_names():
    assert Extrapolation().problem() is None
    assert Extrapolation(horizon_s=0.0, after_s=0.0, min_speed_m_s=0.0, max_speed_m_s=0.0,
                         max_angular_speed_rad_s=0.0).problem() is None  # every bound may be zero
    assert Extrapolation(min_speed_m_s=0.5, max_speed_m_s=0.5).problem() is None
    assert Extrapolation(after_s=-0.01).problem() == (
        "extrapolation horizon_s and after_s must be ≥ 0 s, got 0.0, -0.01")
    assert Extrapolation(min_speed_m_s=-0.1).problem() == (
        "extrapolation speeds must satisfy 0 ≤ min ≤ max m/s, got -0.1, 1.0")
    assert Extrapolation(max_angular_speed_rad_s=-1.0).problem() == (
        "extrapolation max_angular_speed_rad_s must be ≥ 0, got -1.0")
    with pytest.raises(ValueError, match=r"got 0\.0, -0\.01"):
        _monitor(Extrapolation(after_s=-0.01))
    mon = _monitor()
    with pytest.raises(ValueError, match="max_angular_speed_rad_s"):
        mon.reconfigure(TrackerConfig(), TIMEOUT_S, Extrapolation(max_angular_speed_rad_s=-1.0))
    assert mon.extrapolation == EXTRA  # a refused reconfigure changes nothing


def test_the_plausible_speed_bounds_are_inclusive():
    e = Extrapolation(horizon_s=0.3, min_speed_m_s=0.05, max_speed_m_s=1.0, max_angular_speed_rad_s=3.0)
    z = np.zeros(3)
    assert e.plausible(np.array([0.05, 0.0, 0.0]), z) and e.plausible(np.array([1.0, 0.0, 0.0]), z)
    assert e.plausible(np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.0, 3.0]))
    assert Extrapolation(horizon_s=0.3, min_speed_m_s=0.0, max_angular_speed_rad_s=0.0).plausible(z, z)


def test_a_second_vicon_source_is_a_fault_that_drops_every_pose_and_forgets_the_history():
    mon = _monitor()
    t = _feed(mon, np.array([0.2, 0.0, 0.0]), duration_s=0.2)
    mon.source_fault = "2 publishers on /vicon/bottle: /a, /b"
    dropped = mon.on_pose(t + DT, "map", t + DT, P0, Q_I)
    assert not dropped.accepted and dropped.reason.value == "untrusted_source"
    assert mon.tracker.dropped["untrusted_source"] == 1
    mon.on_pose(t + DT, "map", t + DT, P0, Q_I)
    assert mon.tracker.dropped["untrusted_source"] == 2
    step = mon.step(t + DT)
    assert step == (State.FAULT, True, None)  # it was tracking: publish a zero twist once
    assert mon.step(t + 2 * DT) == (State.FAULT, False, None)
    mon.source_fault = ""
    assert mon.step(t + 3 * DT) == (State.WAITING_FOR_TARGET, False, None)
    assert mon.predict(t + 3 * DT) is None and not mon.extrapolating  # nothing left to extrapolate from
    assert mon.on_pose(t + 4 * DT, "map", t + 4 * DT, P0 + 0.5, Q_I).accepted  # accepted wherever it is now
    assert mon.step(t + 4 * DT).state is State.TRACKING


def test_stale_exactly_past_the_timeout_and_waiting_before_the_first_pose():
    mon = _monitor(None)
    assert mon.step(T0) == (State.WAITING_FOR_TARGET, False, None)
    assert mon.on_pose(T0, "map", T0, P0, Q_I).accepted
    assert mon.step(T0 + TIMEOUT_S - 1e-6) == (State.TRACKING, False, None)
    assert mon.step(T0 + TIMEOUT_S + 1e-6) == (State.STALE_INPUT, True, None)
    assert mon.step(T0 + TIMEOUT_S + 0.1) == (State.STALE_INPUT, False, None)


def test_a_prediction_starts_just_after_after_s_and_ends_at_the_horizon():
    mon = _monitor(Extrapolation(horizon_s=0.3, after_s=0.05))
    t = _feed(mon, np.array([0.2, 0.0, 0.0]), duration_s=0.3)
    assert mon.predict(t + 0.05) is None
    pred = mon.predict(t + 0.05 + 1e-6)
    assert pred is not None and pred.age_s == pytest.approx(0.05, abs=1e-5)
    at_horizon = mon.predict(t + 0.3)
    assert at_horizon is not None
    np.testing.assert_allclose(at_horizon.p_grasp_base - mon._last.p_grasp_base, at_horizon.v_grasp_base * 0.3)
    assert mon.predict(t + 0.3 + 1e-6) is None
    assert mon.stale_after_s() == pytest.approx(TIMEOUT_S + 0.3)
    step = mon.step(t + 0.1)
    assert step.state is State.TRACKING and step.prediction is not None and mon.extrapolations == 1
    mon.step(t + 0.2)
    assert mon.extrapolations == 1  # one dropout, one count


def test_a_reconfigure_ends_an_extrapolation_in_progress():
    mon = _monitor()
    t = _feed(mon, np.array([0.2, 0.0, 0.0]), duration_s=0.3)
    assert mon.step(t + 0.1).prediction is not None and mon.extrapolating
    mon.reconfigure(TrackerConfig(), TIMEOUT_S, EXTRA)
    assert mon.extrapolating is False


def test_the_monitor_uses_its_configuration_and_starts_waiting_not_extrapolating():
    mon = TargetMonitor(TrackerConfig(expected_frame_id="world"), TIMEOUT_S, EXTRA)
    assert (mon.state, mon.extrapolating, mon.extrapolations, mon.source_fault) == (
        State.WAITING_FOR_TARGET, False, 0, "")
    assert mon.stale_after_s() == TIMEOUT_S  # no twist yet: nothing to extrapolate
    assert mon.on_pose(T0, "world", T0, P0, Q_I).accepted
    assert mon.on_pose(T0 + DT, "map", T0 + DT, P0, Q_I).reason.value == "wrong_frame"


def test_after_a_fault_nothing_is_left_to_extrapolate_from():
    mon = _monitor()
    t = _feed(mon, np.array([0.2, 0.0, 0.0]), duration_s=0.3)
    assert mon.stale_after_s() == pytest.approx(TIMEOUT_S + EXTRA.horizon_s)
    mon.source_fault = "2 publishers on /vicon: /a, /b"
    mon.step(t + DT)
    assert mon.stale_after_s() == TIMEOUT_S and mon.extrapolating is False


#: times exact in binary (1/128 s Vicon periods from T0), so "exactly at a bound" is exactly at it
DT_EXACT = 1.0 / 128.0


def _feed_exact(mon: TargetMonitor, v_m_s: np.ndarray, n: int = 64) -> float:
    """``n`` samples of a bottle moving at ``v_m_s``, one every DT_EXACT from T0; the time of the last."""
    t = T0
    for i in range(n):
        t = T0 + i * DT_EXACT
        assert mon.on_pose(t, "map", t, P0 + v_m_s * (i * DT_EXACT), Q_I).accepted
        mon.step(t)
    return t


def test_a_prediction_starts_only_past_exactly_after_s_and_is_still_made_at_exactly_the_horizon():
    mon = _monitor(Extrapolation(horizon_s=0.25, after_s=0.0625))
    t = _feed_exact(mon, np.array([0.2, 0.0, 0.0]))
    assert mon.predict(t + 0.0625) is None  # a gap of exactly after_s is still jitter
    assert mon.predict(t + 0.0625 + DT_EXACT) is not None
    at_horizon = mon.predict(t + 0.25)
    assert at_horizon is not None and at_horizon.age_s == 0.25
    assert mon.predict(t + 0.25 + DT_EXACT) is None


def test_the_target_goes_stale_only_past_exactly_the_timeout():
    plain = TargetMonitor(NOT_SYMMETRIC, 0.25, None)
    t = _feed_exact(plain, np.array([0.2, 0.0, 0.0]))
    assert plain.step(t + 0.25) == (State.TRACKING, False, None)
    assert plain.step(t + 0.25 + DT_EXACT) == (State.STALE_INPUT, True, None)
    bridged = TargetMonitor(NOT_SYMMETRIC, 0.25, Extrapolation(horizon_s=0.25, after_s=0.0625))
    t = _feed_exact(bridged, np.array([0.2, 0.0, 0.0]))
    assert bridged.stale_after_s() == 0.5  # timeout + horizon
    assert bridged.step(t + 0.5).state is State.TRACKING
    assert bridged.step(t + 0.5 + DT_EXACT).went_stale


def test_a_twist_that_is_not_finite_is_never_plausible_even_without_upper_bounds():
    unbounded = Extrapolation(horizon_s=0.3, max_speed_m_s=math.inf, max_angular_speed_rad_s=math.inf)
    assert unbounded.problem() is None
    z = np.zeros(3)
    assert unbounded.plausible(np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.0, 100.0]))  # any finite speed
    assert not unbounded.plausible(np.array([math.inf, 0.0, 0.0]), z)
    assert not unbounded.plausible(np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.0, -math.inf]))


def test_a_good_pose_sets_the_extrapolating_flag_to_false_at_once():
    """The nodes report the flag in their diagnostics as a bool ("false"): it is False between the pose and
    the next status step, not only after that step."""
    mon = _monitor()
    v = np.array([0.15, 0.0, 0.0])
    t_last = _feed(mon, v)
    assert mon.step(t_last + 0.1).prediction is not None and mon.extrapolating is True
    t_back = t_last + 0.15
    assert mon.on_pose(t_back, "map", t_back, mon_last_pose(v, t_back), Q_I).accepted
    assert mon.extrapolating is False
