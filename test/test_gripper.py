"""Convergence monitor (dwell, flicker, exactly once, rearm) and the gripper backends.

The URCap socket backend runs against :class:`~coupled_ds_ros.sim.fake_urcap.FakeUrcap`, which answers
byte for byte like the Robotiq URCap (``ack`` without a newline).
"""

import socket
import time

import numpy as np
import pytest

from coupled_ds_ros.control.gripper import (
    ROBOTIQ_2F85_CLOSED_RAD,
    AsyncGripper,
    ConvergenceMonitor,
    GripperResult,
    NullGripper,
    RobotiqSocketGripper,
    TopicGripper,
    is_close_command,
    make_backend,
)
from coupled_ds_ros.sim.fake_urcap import FakeUrcap

P_TARGET = np.array([0.5, 0.1, 0.3])
Q_TARGET = np.array([0.0, 1.0, 0.0, 0.0])  # tool down


def monitor(dwell_s=0.3):
    return ConvergenceMonitor(position_tolerance_m=0.01, orientation_tolerance_rad=0.1, dwell_s=dwell_s)


def feed(m, times, pos_err=0.0, ori_err=0.0):
    return [m.update_errors(t, pos_err, ori_err) for t in times]


# ------------------------------------------------------------------------------------ monitor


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


# --------------------------------------------------------------------------- topic / none / async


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


def test_make_backend_kinds():
    assert isinstance(make_backend("none"), NullGripper)
    assert isinstance(make_backend("topic", publish=lambda v: None), TopicGripper)
    assert isinstance(make_backend("socket", host="127.0.0.1", port=1), RobotiqSocketGripper)
    with pytest.raises(ValueError, match="publish callable"):
        make_backend("topic")
    with pytest.raises(ValueError, match="unknown gripper backend"):
        make_backend("grpc")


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


# ------------------------------------------------------------------------ socket vs fake URCap

FAST = {"activation_s": 0.05, "move_duration_s": 0.05, "pre_latency_s": 0.01}


def socket_gripper(server, **kwargs):
    kwargs.setdefault("timeout_s", 5.0)
    return RobotiqSocketGripper("127.0.0.1", server.port, **kwargs)


def test_socket_close_on_an_object_activates_moves_in_one_line_and_reports_the_object():
    with FakeUrcap(object_present=lambda: True, **FAST) as server:
        result = socket_gripper(server, speed=128, force=40).close()
    assert result.ok and result.object_detected is True, result.message
    assert "object detected (OBJ 2)" in result.message
    lines = server.lines
    assert lines[:3] == ["GET STA", "SET ACT 0", "SET ATR 0"]  # not active: reset first, as rq_reset
    assert "SET ACT 1" in lines
    move = lines.index("SET POS 255 SPE 128 FOR 40 GTO 1")
    assert lines.index("SET ACT 1") < move
    after = lines[move + 1:]
    assert after[0] == "GET PRE" and "GET OBJ" in after  # echo first, then the outcome
    assert after.index("GET OBJ") > max(i for i, line in enumerate(after) if line == "GET PRE")
    assert not any(line.startswith("SET GTO") for line in lines)  # GTO only inside the move line


def test_socket_close_on_nothing_is_ok_but_reports_a_missed_grasp():
    with FakeUrcap(object_present=lambda: False, **FAST) as server:
        result = socket_gripper(server).close()
    assert result.ok and result.object_detected is False, result.message
    assert "missed grasp" in result.message and "POS 255/255" in result.message


def test_socket_backend_keeps_one_connection_and_activates_once():
    with FakeUrcap(object_present=lambda: True, **FAST) as server:
        g = socket_gripper(server)
        assert g.activate().ok
        opened, closed = g.open(), g.close()
        g.disconnect()
    assert opened.ok and opened.object_detected is False, opened.message
    assert closed.ok and closed.object_detected is True, closed.message
    assert server.connections == 1
    assert server.lines.count("SET ACT 1") == 1
    assert "SET POS 0 SPE 255 FOR 150 GTO 1" in server.lines


def test_socket_backend_without_auto_activate_refuses_an_inactive_gripper():
    with FakeUrcap(**FAST) as server:
        result = socket_gripper(server, auto_activate=False).close()
    assert not result.ok and "not active (STA 0)" in result.message
    assert not any(line.startswith("SET POS") for line in server.lines)


def test_socket_backend_reports_an_activation_that_never_completes():
    with FakeUrcap(activation_s=100.0) as server:
        result = socket_gripper(server, activation_timeout_s=0.3).close()
    assert not result.ok and "activation (STA 3)" in result.message and "timed out" in result.message


def test_socket_backend_reports_a_motion_that_never_ends_with_the_fault_register():
    with FakeUrcap(activation_s=0.0, move_duration_s=30.0) as server:
        result = socket_gripper(server, motion_timeout_s=0.3).close()
    assert not result.ok and "OBJ" in result.message and "(FLT 0)" in result.message


def test_socket_backend_reports_an_unexpected_reply_to_a_set():
    def nak_the_move(line, reply):
        return b"nak" if line.startswith("SET POS") else reply

    with FakeUrcap(tamper=nak_the_move, **FAST) as server:
        result = socket_gripper(server).close()
    assert not result.ok
    assert "'SET POS 255 SPE 255 FOR 150 GTO 1' answered b'nak'" in result.message


def test_socket_backend_refuses_a_server_that_adds_a_newline_after_ack():
    # The old test fake's bug: "ack\n". The stray newline would desynchronise every later reply.
    def with_newline(line, reply):
        return reply + b"\n" if reply == b"ack" else reply

    with FakeUrcap(tamper=with_newline, **FAST) as server:
        result = socket_gripper(server).close()
    assert not result.ok and "answered b'\\nac', expected b'ack'" in result.message


def test_socket_backend_reports_a_garbage_get_reply():
    def garbage(line, reply):
        return b"hello world\n" if line == "GET STA" else reply

    with FakeUrcap(tamper=garbage, **FAST) as server:
        result = socket_gripper(server).close()
    assert not result.ok and "'GET STA' answered 'hello world'" in result.message


def test_socket_backend_accepts_a_get_reply_without_newline():
    def no_newline(line, reply):
        return reply.rstrip(b"\n") if reply else reply

    with FakeUrcap(tamper=no_newline, object_present=lambda: True, **FAST) as server:
        result = socket_gripper(server).close()
    assert result.ok and result.object_detected is True, result.message


def test_socket_backend_reports_a_refused_connection():
    with socket.socket() as s:  # a port that was free a moment ago and has no listener now
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = RobotiqSocketGripper("127.0.0.1", port, timeout_s=1.0).close()
    assert not result.ok
    assert "connection refused" in result.message and str(port) in result.message


def test_socket_backend_reports_a_timeout_when_the_server_never_answers():
    with FakeUrcap(silent=True) as server:
        result = RobotiqSocketGripper("127.0.0.1", server.port, timeout_s=0.2).close()
    assert not result.ok and "no answer" in result.message and "0.2 s" in result.message


def test_socket_backend_reconnects_after_a_failure():
    state = {"silent": True}

    def flaky(line, reply):
        return None if state["silent"] else reply

    with FakeUrcap(tamper=flaky, object_present=lambda: True, **FAST) as server:
        g = socket_gripper(server, timeout_s=0.3)
        assert not g.close().ok
        state["silent"] = False
        result = g.close()
    assert result.ok and result.object_detected is True, result.message
    assert server.connections == 2


def test_socket_backend_refuses_out_of_range_settings():
    with pytest.raises(ValueError, match="speed"):
        RobotiqSocketGripper("127.0.0.1", speed=300)
    with pytest.raises(ValueError, match="motion_timeout_s"):
        RobotiqSocketGripper("127.0.0.1", motion_timeout_s=0.0)


def test_async_socket_close_does_not_block_the_caller():
    with FakeUrcap(object_present=lambda: True, activation_s=0.2, move_duration_s=0.1) as server:
        g = AsyncGripper(socket_gripper(server))
        t0 = time.monotonic()
        g.request_close()
        returned_s = time.monotonic() - t0
        assert g.busy
        result = g.wait(10.0)
        g.shutdown()
    assert returned_s < 0.1  # before the 0.2 s activation
    assert result is not None and result.ok and result.object_detected is True, result


# ------------------------------------------------------------------ backends: what they say and pass on


def test_make_backend_passes_every_setting_to_the_backend():
    sent = []
    topic = make_backend("topic", publish=sent.append, closed_position_rad=0.6, open_position_rad=0.1,
                         resend_period_s=0.5)
    assert (topic.closed_position_rad, topic.open_position_rad, topic.resend_period_s) == (0.6, 0.1, 0.5)
    topic.close()
    assert sent == [[0.6]]
    sock = make_backend("socket", host="10.0.0.7", port=1234, timeout_s=0.7, speed=100)
    assert (sock.host, sock.port, sock.timeout_s, sock.speed) == ("10.0.0.7", 1234, 0.7, 100)
    default = make_backend("socket")
    assert (default.host, default.timeout_s) == ("127.0.0.1", 2.0)
    assert make_backend("topic", publish=sent.append).resend_period_s == 0.2
    with pytest.raises(ValueError, match=r"^the topic gripper backend needs a publish callable$"):
        make_backend("topic")
    with pytest.raises(ValueError, match=r"^unknown gripper backend 'grpc' \(one of: topic, socket, none\)$"):
        make_backend("grpc")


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


def test_socket_results_name_the_command_and_an_open_reports_its_end():
    with FakeUrcap(object_present=lambda: False, **FAST) as server:
        g = socket_gripper(server, auto_activate=False)
        activated = g.activate()  # activates even with auto_activate off: the caller asked for it
        opened = g.open()
        g.disconnect()
    assert activated.ok and activated.message.startswith("gripper activate: activated in "), activated.message
    assert opened == GripperResult(True, "gripper open: opened (OBJ 3) at POS 0/255 (requested 0, SPE 255, "
                                         "FOR 150)", False)
    assert "SET POS 0 SPE 255 FOR 150 GTO 1" in server.lines


def test_socket_open_blocked_by_a_contact_is_a_failure_that_holds_an_object():
    def blocked(line, reply):
        return b"OBJ 1\n" if line == "GET OBJ" else reply

    with FakeUrcap(tamper=blocked, **FAST) as server:
        result = socket_gripper(server).open()
    assert (result.ok, result.object_detected) == (False, True)
    assert result.message.startswith("gripper open: activated in "), result.message
    assert result.message.endswith("; opening blocked by a contact (OBJ 1) at POS 0/255 "
                                   "(requested 0, SPE 255, FOR 150)")


def test_a_motion_timeout_without_a_fault_register_has_no_suffix():
    def no_flt(line, reply):
        return b"nonsense\n" if line == "GET FLT" else reply

    with FakeUrcap(tamper=no_flt, activation_s=0.0, move_duration_s=30.0) as server:
        result = socket_gripper(server, motion_timeout_s=0.3).close()
    assert not result.ok and result.message.endswith("waiting for the end of the motion (OBJ ≠ 0)"), result.message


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
