"""~/status on change with a latched QoS, and /diagnostics at 1 Hz (ros/status.py, ros/diagnostics.py)."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from coupled_ds_ros.ros.diagnostics import format_value, level_for_state
from coupled_ds_ros.ros.status import StatusReporter

DEADLINE_S = 30.0  # generous: the machine may be busy; no upper bound is asserted


def _spin_until(ex: SingleThreadedExecutor, done: Callable[[], bool], deadline_s: float = DEADLINE_S) -> bool:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end and not done():
        ex.spin_once(timeout_sec=0.05)
    return done()


@pytest.fixture
def nodes(ros_context):
    created: list[Node] = []
    ex = SingleThreadedExecutor(context=ros_context)

    def make(name: str, namespace: str = "") -> Node:
        node = Node(name, namespace=namespace, context=ros_context)
        created.append(node)
        ex.add_node(node)
        return node

    yield make, ex
    ex.shutdown()
    for node in created:
        node.destroy_node()


def test_a_late_subscriber_gets_the_current_state_and_only_changes_are_published(nodes):
    make, ex = nodes
    node = make("ik_node", "/robot7")
    status = StatusReporter(node, "ur5e", initial="WAITING_FOR_TARGET")
    assert status.topic == "/robot7/ik_node/status"
    assert status.set("TRACKING", "inputs fresh")
    assert not status.set("TRACKING", "still fresh")  # same state: nothing published
    assert status.set("GRASPED", "gripper closed on an object")
    assert status.changes == 3
    probe = make("late_probe")
    got: list[str] = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(String, "/robot7/ik_node/status", lambda m: got.append(m.data), latched)
    assert _spin_until(ex, lambda: bool(got)), "a late transient-local subscriber received nothing"
    for _ in range(20):  # nothing else is replayed: depth 1
        ex.spin_once(timeout_sec=0.02)
    assert got == ["GRASPED"]


def test_diagnostics_carry_state_reason_level_and_the_node_values_once_a_second(nodes):
    make, ex = nodes
    node = make("ds_node", "/robot7")
    missed = {"n": 0}
    status = StatusReporter(node, "coupled_ds", values=lambda: {"missed_cycles": missed["n"], "target_age_s": 0.25})
    status.set("STALE_INPUT", "target 0.30 s old (timeout 0.25 s)")
    status.values({"rate_hz": 500.0})
    for _ in range(5):
        status.tick()
    missed["n"] = 3
    probe = make("diag_probe")
    arrays: list[DiagnosticArray] = []
    probe.create_subscription(DiagnosticArray, "/diagnostics", arrays.append, 10)
    def mine() -> list[DiagnosticStatus]:
        return [s for a in arrays for s in a.status if s.name == "robot7/ds_node: state"]

    assert _spin_until(ex, lambda: bool(mine())), "no DiagnosticStatus from robot7/ds_node on /diagnostics"
    st = mine()[0]
    kv = {k.key: k.value for k in st.values}
    assert st.level == DiagnosticStatus.WARN
    assert st.hardware_id == "robot7/coupled_ds"  # the robot of a namespaced stack, not every robot's name
    assert st.message == "target 0.30 s old (timeout 0.25 s)"
    assert kv["state"] == "STALE_INPUT" and kv["reason"] == st.message
    assert kv["missed_cycles"] == "3" and kv["target_age_s"] == "0.25" and kv["rate_hz"] == "500"
    assert float(kv["cycle_rate_hz"]) > 0.0


def test_a_failing_values_callback_is_reported_not_raised(nodes):
    make, _ = nodes
    node = make("target_node")
    status = StatusReporter(node, values=lambda: {"age": 1 / 0}, initial="TRACKING")
    st = status.diagnostics.status()
    kv = {k.key: k.value for k in st.values}
    assert kv["values_error"].startswith("ZeroDivisionError")
    assert st.level == DiagnosticStatus.OK


def test_levels_and_value_formatting_follow_the_state_machine():
    assert level_for_state("FAULT") == DiagnosticStatus.ERROR
    assert level_for_state("STALE_INPUT") == DiagnosticStatus.WARN
    for state in ("WAITING_FOR_TARGET", "TRACKING", "CONVERGED", "GRASPING", "GRASPED"):
        assert level_for_state(state) == DiagnosticStatus.OK
    assert format_value(float("inf")) == "never"
    assert format_value(0.1234567891) == "0.123457"
    assert format_value(True) == "true"
    assert format_value([1.0, 2.5]) == "1, 2.5"


def test_the_typed_state_carries_the_state_reason_input_ages_and_grasp_gate_to_a_late_subscriber(nodes):
    from coupled_ds_msgs.msg import NodeState

    make, ex = nodes
    node = make("ik_node", "/robot3")
    gate = {"position_error_m": 0.004, "position_tolerance_m": 0.005, "orientation_error_rad": 0.01,
            "orientation_tolerance_rad": 0.05, "dwell_s": 0.2, "target_at_rest": True, "gripper_busy": False}
    status = StatusReporter(node, "ur5e", initial="WAITING_FOR_TARGET",
                            input_ages=lambda: {"joint_states": 0.002, "twist": float("inf")},
                            grasp_gate=lambda: gate)  # fmt: skip
    status.set("STALE_INPUT", "twist older than 0.1 s")
    probe = make("late_probe")
    got: list = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(NodeState, "/robot3/ik_node/state", got.append, latched)
    assert _spin_until(ex, lambda: bool(got)), "a late transient-local subscriber received no NodeState"
    msg = got[-1]
    assert msg.state == NodeState.STALE_INPUT and msg.state_name == "STALE_INPUT"
    assert msg.reason == "twist older than 0.1 s"
    assert dict(zip(msg.input_names, msg.input_ages_s, strict=True)) == {"joint_states": 0.002, "twist": float("inf")}
    assert msg.has_grasp_gate and msg.position_error_m == 0.004 and msg.dwell_s == 0.2 and msg.target_at_rest


def test_every_state_has_its_constant_in_the_typed_state_message():
    from coupled_ds_msgs.msg import NodeState

    from coupled_ds_ros.control.state import State

    values = [getattr(NodeState, s.value) for s in State]  # an AttributeError names a missing one
    assert len(set(values)) == len(values) and NodeState.UNKNOWN not in values
