"""ConvergenceMonitor: the close fires after the dwell within tolerance, exactly once until re-armed;
flicker, non-finite errors and time going back restart the dwell."""

import math

import numpy as np
import pytest

from coupled_ds_ros.control.convergence import ConvergenceMonitor

P_TARGET = np.array([0.5, 0.1, 0.3])
Q_TARGET = np.array([0.0, 1.0, 0.0, 0.0])  # tool down


def monitor(dwell_s=0.3):
    return ConvergenceMonitor(position_tolerance_m=0.01, orientation_tolerance_rad=0.1, dwell_s=dwell_s)


def feed(m, times, pos_err=0.0, ori_err=0.0):
    return [m.update_errors(t, pos_err, ori_err) for t in times]


def test_fires_only_after_the_dwell_time_within_tolerance():
    m = monitor(0.3)
    assert feed(m, [0.0, 0.1, 0.2, 0.29]) == [False] * 4
    assert m.within and m.dwell_elapsed_s(0.29) == pytest.approx(0.29)
    assert m.update_errors(0.30, 0.009, 0.09) is True


def test_flicker_out_of_tolerance_restarts_the_dwell():
    m = monitor(0.3)
    feed(m, [0.0, 0.1, 0.2])
    assert m.update_errors(0.25, 0.02, 0.0) is False  # out (position)
    assert not m.within
    assert feed(m, [0.26, 0.4, 0.55]) == [False] * 3  # 0.29 s since re-entry
    assert m.update_errors(0.56, 0.0, 0.0) is True
    m.rearm()
    feed(m, [1.0, 1.2])
    assert m.update_errors(1.25, 0.0, 0.2) is False  # out (orientation)
    assert m.update_errors(1.31, 0.0, 0.0) is False


def test_fires_exactly_once_until_rearmed():
    m = monitor(0.1)
    fired = feed(m, np.arange(0.0, 3.0, 0.002))
    assert sum(fired) == 1 and m.fired
    m.rearm()
    assert not m.fired
    fired = feed(m, np.arange(3.0, 3.5, 0.002))
    assert sum(fired) == 1
    assert fired.index(True) == pytest.approx(50, abs=1)  # after the dwell again, not at once


def test_pose_errors_use_rotation_distance_and_ignore_quaternion_sign():
    m = monitor(0.0)
    assert m.update_pose(0.0, P_TARGET + np.array([0.005, 0.0, 0.0]), -Q_TARGET, P_TARGET, Q_TARGET) is True
    m = monitor(0.0)
    tilted = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])  # 0.2 rad away from identity
    assert m.update_pose(0.0, P_TARGET, tilted, P_TARGET, [1.0, 0.0, 0.0, 0.0]) is False
    assert m.orientation_error_rad == pytest.approx(0.2)


def test_non_finite_errors_and_time_going_back_restart_the_dwell():
    m = monitor(0.3)
    feed(m, [0.0, 0.2])
    assert m.update_errors(0.25, float("nan"), 0.0) is False and not m.within
    feed(m, [0.3, 0.5])
    assert m.update_errors(0.1, 0.0, 0.0) is False  # clock jumped back: dwell from 0.1
    assert m.update_errors(0.35, 0.0, 0.0) is False
    assert m.update_errors(0.4, 0.0, 0.0) is True


def test_invalid_tolerances_are_refused():
    with pytest.raises(ValueError, match="dwell_s"):
        ConvergenceMonitor(0.01, 0.1, -1.0)
    with pytest.raises(ValueError, match="position_tolerance_m"):
        ConvergenceMonitor(float("nan"), 0.1, 0.1)



def test_the_dwell_elapsed_is_the_time_within_tolerance_and_zero_outside():
    m = monitor(dwell_s=1.0)
    assert m.dwell_elapsed_s(5.0) == 0.0
    m.update_errors(2.0, 0.0, 0.0)
    assert m.dwell_elapsed_s(2.5) == 0.5
    assert m.dwell_elapsed_s(1.0) == 0.0  # before it started: not negative
    m.update_errors(2.6, 1.0, 0.0)  # outside
    assert m.dwell_elapsed_s(3.0) == 0.0


def test_rearm_allows_exactly_one_more_close():
    m = monitor(dwell_s=0.0)
    assert m.update_errors(0.0, 0.0, 0.0) is True and m.fired is True
    m.rearm()
    assert m.fired is False and not m.within
    assert m.update_errors(0.1, 0.0, 0.0) is True
    assert m.update_errors(0.2, 0.0, 0.0) is False


def test_a_repeated_timestamp_does_not_restart_the_dwell_but_an_earlier_one_does():
    m = monitor(dwell_s=0.3)
    assert feed(m, [0.0, 0.1, 0.1, 0.2]) == [False] * 4
    assert m.update_errors(0.3, 0.0, 0.0) is True  # 0.3 s since 0.0: the repeated 0.1 changed nothing
    m = monitor(dwell_s=0.3)
    feed(m, [0.0, 0.2, 0.1])  # time went back at 0.1: the dwell starts there
    assert m.update_errors(0.3, 0.0, 0.0) is False and m.update_errors(0.4, 0.0, 0.0) is True


def test_errors_exactly_at_the_tolerances_are_within():
    m = ConvergenceMonitor(position_tolerance_m=0.01, orientation_tolerance_rad=0.1, dwell_s=0.0)
    assert m.update_errors(0.0, 0.01, 0.1) is True
    m = ConvergenceMonitor(position_tolerance_m=0.01, orientation_tolerance_rad=0.1, dwell_s=0.0)
    assert m.update_errors(0.0, 0.0100001, 0.0) is False and m.update_errors(0.0, 0.0, 0.1000001) is False


@pytest.mark.parametrize("name, args", [
    ("position_tolerance_m", (-0.01, 0.1, 0.1)),
    ("orientation_tolerance_rad", (0.01, float("inf"), 0.1)),
    ("dwell_s", (0.01, 0.1, float("nan"))),
])
def test_an_invalid_setting_is_refused_with_its_own_parameter_name(name, args):
    with pytest.raises(ValueError, match=rf"^{name} must be finite and ≥ 0, got "):
        ConvergenceMonitor(*args)


def test_a_new_monitor_has_not_fired_and_reports_infinite_errors_before_the_first_update():
    m = monitor()
    assert m.fired is False
    assert m.position_error_m == math.inf and m.orientation_error_rad == math.inf
