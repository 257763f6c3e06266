"""LoopStats with a fake clock: ticks, late ticks and missed periods of a periodic loop (no ROS)."""

import pytest

from coupled_ds_ros.control.loop_stats import LoopStats

PERIOD_S = 0.002


def test_a_loop_on_time_has_no_late_or_missed_cycles():
    stats = LoopStats(PERIOD_S)
    for i in range(100):
        stats.start(10.0 + i * PERIOD_S)
    assert (stats.ticks, stats.late_cycles, stats.missed_cycles) == (100, 0, 0)


def test_a_tick_more_than_one_and_a_half_periods_late_is_late_and_skipped_periods_are_missed():
    stats = LoopStats(PERIOD_S)
    times = [0.0, 0.002, 0.004, 0.0071, 0.0091, 0.014]  # gaps of 3.1 and 4.9 ms: late, 1 period skipped each
    for t in times:
        stats.start(t)
    assert stats.ticks == 6
    assert stats.late_cycles == 2
    assert stats.missed_cycles == 2  # 7 periods from the first tick to the last: 8 ticks expected, 6 ran


def test_a_gap_of_exactly_one_and_a_half_periods_is_not_late():
    stats = LoopStats(1.0)
    stats.start(0.0)
    stats.start(1.5)
    assert stats.late_cycles == 0
    stats.start(3.0 + 1e-9)
    assert stats.late_cycles == 1


def test_no_ticks_no_missed_cycles_and_the_first_tick_is_never_late():
    stats = LoopStats(PERIOD_S)
    assert (stats.ticks, stats.late_cycles, stats.missed_cycles) == (0, 0, 0)
    stats.start(1000.0)  # the first tick, however far from time zero
    assert (stats.ticks, stats.late_cycles, stats.missed_cycles) == (1, 0, 0)


def test_the_tick_log_receives_every_duration_only_when_set():
    stats = LoopStats(PERIOD_S)
    stats.start(0.0)
    stats.done(0.0004)  # no log: nothing kept, nothing raised
    assert stats.tick_log is None
    stats.tick_log = []
    stats.start(PERIOD_S)
    stats.done(0.0005)
    stats.start(2 * PERIOD_S)
    stats.done(0.0007)
    assert stats.tick_log == pytest.approx([0.0005, 0.0007])


def test_the_period_is_kept_as_a_float():
    stats = LoopStats(1)
    assert isinstance(stats.period_s, float) and stats.period_s == 1.0
