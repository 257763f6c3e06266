"""The URCap socket client against :class:`~coupled_ds_ros.sim.fake_urcap.FakeUrcap`, which answers byte for
byte like the Robotiq URCap (``ack`` without a newline)."""

import socket
import time

import pytest

from coupled_ds_ros.control.gripper import AsyncGripper, GripperResult
from coupled_ds_ros.ros.urcap_client import RobotiqSocketGripper
from coupled_ds_ros.sim.fake_urcap import FakeUrcap

FAST = {"activation_s": 0.05, "move_duration_s": 0.05, "pre_latency_s": 0.01}


def socket_gripper(server, **kwargs):
    kwargs.setdefault("timeout_s", 5.0)
    return RobotiqSocketGripper("127.0.0.1", server.port, **kwargs)


def test_socket_close_on_an_object_activates_moves_in_one_line_and_reports_the_object():
    with FakeUrcap(object_present=lambda: True, **FAST) as server:
        result = socket_gripper(server, speed=128, force=40).close()
    assert result.ok and result.object_detected is True, result.message
    assert "object detected (OBJ 2)" in result.message and "activated in" in result.message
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
    assert "activated in" not in opened.message + closed.message  # active already: nothing to report
    assert server.connections == 1
    assert server.lines.count("SET ACT 1") == 1
    assert "SET POS 0 SPE 255 FOR 150 GTO 1" in server.lines


def test_socket_activate_on_an_active_gripper_reports_it_and_sends_no_reset():
    with FakeUrcap(**FAST) as server:
        g = socket_gripper(server)
        first, again = g.activate(), g.activate()
        g.disconnect()
    assert first.ok and "activated in" in first.message, first.message
    assert again.ok and "already active (STA 3)" in again.message, again.message
    assert server.lines.count("SET ACT 0") == 1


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
