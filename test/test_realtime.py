"""coupled_ds_ros.ros.realtime: executor choice, GC settings, SCHED_FIFO / affinity refusals, env settings.

No timing bounds: what the knobs do to the loop is measured in benchmarks/ros_loop.py (docs/ros_loop.md).
"""

from __future__ import annotations

import gc
import os

import pytest

from coupled_ds_ros.ros import realtime


class FakeLogger:
    def __init__(self) -> None:
        self.infos: list[str] = []
        self.warnings: list[str] = []

    def info(self, message: str) -> None:
        self.infos.append(message)

    def warning(self, message: str) -> None:
        self.warnings.append(message)


@pytest.fixture
def restore_gc():
    threshold = gc.get_threshold()
    yield
    gc.unfreeze()
    gc.set_threshold(*threshold)


def test_make_executor_picks_the_events_executor_and_honours_kind_and_env(ros_context, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.delenv(realtime.EXECUTOR_ENV, raising=False)
    events = realtime.make_executor(ros_context)
    assert realtime.executor_name(events) == "EventsExecutor"
    assert realtime.spin_timeout_s(events) == realtime.EVENTS_SPIN_TIMEOUT_S
    single = realtime.make_executor(ros_context, "single")
    assert isinstance(single, SingleThreadedExecutor)
    assert realtime.spin_timeout_s(single) == realtime.SPIN_TIMEOUT_S
    monkeypatch.setenv(realtime.EXECUTOR_ENV, "single")
    assert isinstance(realtime.make_executor(ros_context), SingleThreadedExecutor)
    monkeypatch.setenv(realtime.EXECUTOR_ENV, "multi")
    with pytest.raises(ValueError, match="COUPLED_DS_EXECUTOR"):
        realtime.make_executor(ros_context)
    for ex in (events, single):
        ex.shutdown(timeout_sec=1.0)


def test_the_events_executor_spins_a_timer(ros_context):
    import rclpy

    node = rclpy.create_node("realtime_test_timer", context=ros_context)
    calls = []
    node.create_timer(0.01, lambda: calls.append(1))
    ex = realtime.make_executor(ros_context)
    ex.add_node(node)
    for _ in range(500):
        ex.spin_once(timeout_sec=realtime.spin_timeout_s(ex))
        if len(calls) >= 3:
            break
    assert len(calls) >= 3
    ex.shutdown(timeout_sec=1.0)
    node.destroy_node()


def test_configure_gc_freezes_start_up_objects_and_raises_gen0(restore_gc):
    done = realtime.configure_gc(freeze=True, gen0_threshold=12345)
    assert gc.get_freeze_count() > 0
    assert gc.get_threshold()[0] == 12345
    assert any("gc.freeze" in d for d in done) and any("12345" in d for d in done)
    gc.unfreeze()
    assert realtime.configure_gc(freeze=False, gen0_threshold=None) == []


def test_realtime_priority_refusals_name_the_fix(monkeypatch):
    assert "outside 1–99" in realtime.set_realtime_priority(0)

    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    reason = realtime.set_realtime_priority(50)
    assert "not permitted" in reason and "CAP_SYS_NICE" in reason and "rtprio" in reason


def test_priority_and_affinity_reach_every_thread_of_the_process_as_chrt_and_taskset_would(monkeypatch):
    """The DDS receive threads and the executor's timer thread exist before prepare_process runs: a
    priority set on the calling thread only (``sched_setscheduler(0, …)``) would leave them behind."""
    import threading

    stop = threading.Event()
    worker = threading.Thread(target=stop.wait, daemon=True)
    worker.start()
    try:
        calls: list[tuple[str, int]] = []
        monkeypatch.setattr(os, "sched_setscheduler", lambda tid, policy, param: calls.append(("fifo", tid)))
        monkeypatch.setattr(os, "sched_setaffinity", lambda tid, cpus: calls.append(("cpus", tid)))
        assert realtime.set_realtime_priority(50) is None
        assert realtime.set_cpu_affinity([0]) is None
        tids = set(realtime.process_threads())
        assert worker.native_id in tids and os.getpid() in tids
        assert {t for k, t in calls if k == "fifo"} == tids == {t for k, t in calls if k == "cpus"}
        calls.clear()
        assert realtime.set_realtime_priority(50, all_threads=False) is None
        assert calls == [("fifo", 0)]
    finally:
        stop.set()
        worker.join()


def test_cpu_affinity_to_a_missing_cpu_is_refused_and_the_process_keeps_its_cpus():
    before = os.sched_getaffinity(0)
    reason = realtime.set_cpu_affinity([4096])
    assert reason is not None and "4096" in reason
    assert os.sched_getaffinity(0) == before
    assert realtime.set_cpu_affinity(sorted(before)) is None


def test_prepare_process_logs_what_it_applied_and_what_was_refused(monkeypatch, restore_gc):
    monkeypatch.setattr(realtime, "set_realtime_priority",
                        lambda p, all_threads=True: "SCHED_FIFO 50 not permitted: run as root")
    log = FakeLogger()
    out = realtime.prepare_process(log, rt_priority=50, cpus=sorted(os.sched_getaffinity(0)))
    assert out.refused == ["SCHED_FIFO 50 not permitted: run as root"]
    assert any(a.startswith("CPUs") for a in out.applied) and any("gc.freeze" in a for a in out.applied)
    assert log.warnings == out.refused
    assert "refused: SCHED_FIFO" in log.infos[0]
    assert gc.get_freeze_count() > 0


def test_parse_cpus_and_settings_from_env():
    assert realtime.parse_cpus("2,3") == [2, 3]
    assert realtime.parse_cpus("1-3, 5") == [1, 2, 3, 5]
    with pytest.raises(ValueError, match="not a number"):
        realtime.parse_cpus("two")
    with pytest.raises(ValueError, match="empty"):
        realtime.parse_cpus(" , ")
    default = realtime.settings_from_env({})
    assert default == {"rt_priority": None, "cpus": None, "freeze_gc": True,
                       "gen0_threshold": realtime.GC_GEN0_THRESHOLD}
    env = {realtime.RT_PRIORITY_ENV: "80", realtime.CPUS_ENV: "1", realtime.GC_ENV: "default"}
    assert realtime.settings_from_env(env) == {"rt_priority": 80, "cpus": [1], "freeze_gc": False,
                                               "gen0_threshold": None}
    with pytest.raises(ValueError, match=realtime.RT_PRIORITY_ENV):
        realtime.settings_from_env({realtime.RT_PRIORITY_ENV: "high"})
    with pytest.raises(ValueError, match=realtime.GC_ENV):
        realtime.settings_from_env({realtime.GC_ENV: "off"})


def test_gc_pauses_records_each_collection_with_its_generation():
    pauses = realtime.GcPauses(capacity=2).install()
    gc.disable()  # only the explicit collections below
    try:
        gc.collect(0)
        gc.collect(2)
        gc.collect(1)
    finally:
        pauses.remove()
        gc.enable()
    recorded = pauses.pauses()
    assert [g for _, _, g in recorded] == [0, 2]
    assert all(d >= 0.0 for _, d, _ in recorded)
    assert pauses.overflow == 1
    n = pauses.count
    gc.collect()
    assert pauses.count == n  # removed: nothing more recorded
