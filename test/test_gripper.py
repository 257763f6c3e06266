"""The ROS-free gripper backends (topic, none) and AsyncGripper, the worker that runs any backend."""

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
