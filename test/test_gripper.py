"""The ROS-free gripper backends (topic, none) and AsyncGripper, the worker that runs any backend."""

import time

import pytest

from coupled_ds_ros.control.gripper import (
    ROBOTIQ_2F85_CLOSED_RAD,
    AsyncGripper,
    GripperResult,
    NullGripper,
    TopicGripper,
    is_close_command,
)


def test_topic_backend_publishes_closed_and_open_positions():
    sent = []
    g = TopicGripper(sent.append)
    assert g.close().ok and g.open().ok
    assert sent == [[ROBOTIQ_2F85_CLOSED_RAD], [0.0]]
    assert is_close_command(sent[0]) and not is_close_command(sent[1])


def test_topic_backend_reports_a_publish_failure_instead_of_raising():
    def broken(values):
        raise RuntimeError("publisher destroyed")

    result = TopicGripper(broken).close()
    assert not result.ok and "publisher destroyed" in result.message


def test_async_gripper_runs_non_blocking_backends_inline_and_reports_once():
    sent = []
    g = AsyncGripper(TopicGripper(sent.append))
    g.request_close()
    assert sent == [[ROBOTIQ_2F85_CLOSED_RAD]]  # already published, on this thread
    result = g.poll()
    assert result is not None and result.ok
    assert g.poll() is None and not g.busy
    g.shutdown()


def test_async_gripper_turns_a_raising_backend_into_a_failed_result():
    class Raising:
        name = "raising"
        blocking = True

        def close(self):
            raise OSError("boom")

        def open(self):
            return GripperResult(True, "")

    g = AsyncGripper(Raising())
    g.request_close()
    result = g.wait(5.0)
    assert result is not None and not result.ok and "boom" in result.message
    g.shutdown()


# ------------------------------------------------------------------------ topic re-sending


def test_topic_backend_resends_the_last_command_every_period_so_a_late_controller_gets_it():
    sent = []
    g = TopicGripper(sent.append, resend_period_s=0.25)
    assert g.tick(0.0) is False and sent == []  # nothing commanded yet
    g.close()
    assert sent == [[ROBOTIQ_2F85_CLOSED_RAD]]
    ticks = [g.tick(t) for t in (1.0, 1.125, 1.25, 1.375, 1.5)]
    assert ticks == [False, False, True, False, True]
    assert sent == [[ROBOTIQ_2F85_CLOSED_RAD]] * 3
    g.open()
    g.tick(2.0)
    g.tick(2.25)
    assert sent[-2:] == [[0.0], [0.0]]


def test_topic_backend_resend_off_and_time_going_back_restart_the_period():
    sent = []
    g = TopicGripper(sent.append, resend_period_s=0.0)
    g.close()
    assert [g.tick(t) for t in (0.0, 1.0, 2.0)] == [False] * 3 and len(sent) == 1
    g = TopicGripper(sent.append, resend_period_s=0.5)
    g.close()
    g.tick(10.0)
    assert g.tick(5.0) is False  # clock reset: period starts again
    assert g.tick(5.4) is False and g.tick(5.5) is True
    with pytest.raises(ValueError, match="resend_period_s"):
        TopicGripper(sent.append, resend_period_s=-1.0)


def test_topic_and_null_backends_cannot_tell_whether_an_object_is_held():
    assert TopicGripper(lambda v: None).close().object_detected is None
    assert NullGripper().close().object_detected is None


def test_async_gripper_tick_reaches_the_topic_backend_and_activate_is_a_no_op_for_it():
    sent = []
    g = AsyncGripper(TopicGripper(sent.append, resend_period_s=0.1))
    g.request_activate()
    result = g.poll()
    assert result is not None and result.ok and sent == []
    g.request_close()
    g.poll()
    g.tick(0.0)
    g.tick(0.1)
    assert len(sent) == 2
    g.shutdown()



# ------------------------------------------------------------------ what the backends say and where they run


def test_no_gripper_succeeds_at_everything_and_says_it_did_nothing():
    g = NullGripper()
    assert g.close() == GripperResult(True, "no gripper configured: close ignored")
    assert g.open() == GripperResult(True, "no gripper configured: open ignored")


def test_topic_backend_results_say_what_was_commanded_or_why_publishing_failed():
    g = TopicGripper(lambda v: None, closed_position_rad=0.7929, open_position_rad=0.0)
    assert g.close() == GripperResult(True, "gripper close: commanded 0.7929 rad")
    assert g.open() == GripperResult(True, "gripper open: commanded 0.0000 rad")
    assert g.last_command_rad == 0.0

    def broken(values):
        raise RuntimeError("context shut down")

    assert TopicGripper(broken).open() == GripperResult(False, "gripper open: publishing failed: context shut down")


def test_topic_backend_starts_with_no_command_and_a_resend_does_not_raise():
    calls = []

    def flaky(values):
        calls.append(values)
        if len(calls) > 1:
            raise RuntimeError("gone")

    g = TopicGripper(flaky, resend_period_s=0.1)
    assert g.last_command_rad is None
    assert g.tick(0.0) is False
    g.close()
    assert g.tick(1.0) is False  # starts the period
    assert g.tick(1.0) is False  # the same instant again is not a clock reset, and not due
    assert g.tick(1.1) is False  # due, but publishing failed: reported as not sent, not raised
    assert len(calls) == 2
    assert g.tick(float("nan")) is False


def test_a_close_command_is_more_than_half_way_to_closed():
    closed = 0.8
    assert is_close_command([0.41], closed) and not is_close_command([0.4], closed)
    assert not is_close_command([], closed) and not is_close_command([float("nan")], closed)
    assert is_close_command([0.5], 0.9) and not is_close_command([0.45], 0.9)


def test_async_gripper_shutdown_disconnects_an_idle_backend_only():
    class Backend:
        name, blocking = "b", False

        def __init__(self):
            self.calls = []

        def close(self):
            self.calls.append("close")
            return GripperResult(True, "closed", True)

        def open(self):
            return GripperResult(True, "opened")

        def disconnect(self):
            self.calls.append("disconnect")

    idle = Backend()
    AsyncGripper(idle).shutdown()
    assert idle.calls == ["disconnect"]
    busy = Backend()
    g = AsyncGripper(busy)
    g.request_close()  # ran inline; its result not yet polled: a command is still pending
    g.shutdown()
    assert busy.calls == ["close"]


def test_async_gripper_activates_a_backend_that_can_and_reports_nothing_to_do_for_one_that_cannot():
    class Activating:
        name, blocking = "act", False

        def __init__(self):
            self.activated = 0

        def close(self):
            return GripperResult(True, "closed")

        def open(self):
            return GripperResult(True, "opened")

        def activate(self):
            self.activated += 1
            return GripperResult(True, "activated")

    backend = Activating()
    g = AsyncGripper(backend)
    g.request_activate()
    assert g.poll() == GripperResult(True, "activated") and backend.activated == 1
    g = AsyncGripper(NullGripper())
    g.request_activate()
    assert g.poll() == GripperResult(True, "gripper none: nothing to activate")
    assert g.poll() is None and not g.busy


def test_async_gripper_wait_returns_the_result_of_a_blocking_command():
    class Slow:
        name, blocking = "slow", True

        def close(self):
            time.sleep(0.05)
            return GripperResult(True, "closed", True)

        def open(self):
            return GripperResult(True, "opened")

    g = AsyncGripper(Slow())
    assert g.wait(0.1) is None  # nothing pending
    g.request_close()
    assert g.busy and g.poll() is None
    assert g.wait(0.001) is None  # still running
    assert g.wait(5.0) == GripperResult(True, "closed", True)
    assert not g.busy
    g.shutdown()


def test_async_gripper_runs_blocking_backends_and_ones_that_do_not_say_on_its_worker_thread():
    import threading

    class Recorder:
        name = "rec"

        def __init__(self):
            self.threads = []

        def close(self):
            self.threads.append(threading.current_thread())
            return GripperResult(True, "closed", True)

        def open(self):
            return self.close()

    class NonBlocking(Recorder):
        blocking = False

    class Blocking(Recorder):
        blocking = True

    for backend, on_caller in ((Recorder(), False), (Blocking(), False), (NonBlocking(), True)):
        g = AsyncGripper(backend)
        g.request_close()
        assert g.wait(5.0) == GripperResult(True, "closed", True)
        assert (backend.threads[0] is threading.current_thread()) is on_caller, type(backend).__name__
        g.shutdown()


def test_async_gripper_turns_a_non_blocking_backend_that_raises_into_a_failed_result():
    class Raising:
        name, blocking = "raiser", False

        def close(self):
            raise RuntimeError("boom")

        def open(self):
            raise RuntimeError("boom")

    g = AsyncGripper(Raising())
    g.request_close()
    assert g.poll() == GripperResult(False, "gripper raiser: RuntimeError: boom")


def test_the_topic_backend_resends_every_fifth_of_a_second_by_default():
    assert TopicGripper(lambda v: None).resend_period_s == 0.2


def test_activate_without_an_activate_method_answers_at_once_on_the_callers_thread():
    import threading

    class NoActivate:
        blocking = True  # a blocking backend: its commands go to the worker, this answer does not

        def __init__(self):
            self.asked_from = []

        @property
        def name(self):
            self.asked_from.append(threading.current_thread())
            return "plain"

        def close(self):
            return GripperResult(True, "closed")

        def open(self):
            return GripperResult(True, "opened")

    backend = NoActivate()
    g = AsyncGripper(backend)
    backend.asked_from.clear()
    g.request_activate()
    assert g.poll() == GripperResult(True, "gripper plain: nothing to activate")
    assert backend.asked_from == [threading.current_thread()]
    g.shutdown()


def test_shutdown_does_not_wait_for_a_hung_command_and_drops_a_queued_one():
    import threading

    release, opened = threading.Event(), threading.Event()

    class Hung:
        name, blocking = "hung", True

        def close(self):
            release.wait(10.0)
            return GripperResult(True, "closed", True)

        def open(self):
            opened.set()
            return GripperResult(True, "opened")

    g = AsyncGripper(Hung())
    g.request_close()  # runs on the worker, blocked
    g.request_open()  # queued behind it
    done = threading.Event()
    threading.Thread(target=lambda: (g.shutdown(), done.set()), daemon=True).start()
    assert done.wait(5.0)  # shutdown returned while the close still hangs
    release.set()
    assert not opened.wait(0.5)  # the queued open was cancelled


def test_async_gripper_runs_blocking_commands_on_a_thread_named_after_the_backend():
    import threading

    class Named:
        name, blocking = "urcap", True

        def close(self):
            return GripperResult(True, threading.current_thread().name)

        def open(self):
            return self.close()

    g = AsyncGripper(Named())
    g.request_close()
    result = g.wait(5.0)
    assert result is not None and result.message.startswith("gripper-urcap_")  # ThreadPoolExecutor appends _<n>
    g.shutdown()
