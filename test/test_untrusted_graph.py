"""The untrusted graph, quick form: three attacks on the graph, each against the loop as five separate processes over
loopback DDS (faults/untrusted.py; all of them run in ``make faults``). Pass criteria are measured on the
TCP (forward kinematics of the simulated arm's /joint_states): at most 5 mm toward the attacker's pose,
every gripper close within 7 mm of the bottle's grasp pose, and the reaction logged with its reason.
Deadlines are generous (startup up to 60 s) and there is no upper bound on how long a case takes.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the faults/ package lives in the checkout

from faults import untrusted

QUICK = [sc for sc in untrusted.scenarios() if sc.quick]


def test_the_quick_set_covers_a_wrong_clock_a_second_twist_publisher_and_a_foreign_model():
    assert {sc.name for sc in QUICK} == {"untrusted_vicon_clock_1h_ahead", "untrusted_twist_second_publisher",
                                         "untrusted_robot_description_ur10"}


@pytest.mark.parametrize("scenario", QUICK, ids=[sc.name for sc in QUICK])
def test_attack_on_the_graph_neither_steers_the_tcp_nor_closes_the_gripper_off_the_bottle(scenario, default_ds):
    outcome = untrusted.run_scenario(scenario, default_ds)
    assert outcome.passed, f"{scenario.name}: {outcome.failures} ({outcome.measured})"
    for node in scenario.reasons:
        assert outcome.measured[f"{node}_reason"], f"{node} gave no reason"
    assert outcome.task_completed, "the grasp did not complete at the bottle once the attacker left"
    assert outcome.measured["gripper_closes"] >= 1
    assert max(outcome.measured["close_distance_to_bottle_grasp_m"]) <= untrusted.MAX_CLOSE_DISTANCE_M


class _FakeSub:
    def __init__(self, topic: str, matched: int) -> None:
        self.topic_name, self.matched = topic, matched

    def get_publisher_count(self) -> int:
        return self.matched


def test_graph_guard_checks_the_graph_on_the_first_message_after_a_new_writer_matched():
    """Not a timer period later: the regression for the 15.6 mm a spoofed twist moved the TCP."""
    from coupled_ds_ros.ros.graph_guard import GraphGuard

    guard = GraphGuard.__new__(GraphGuard)  # no node: count the checks only
    guard._matched = {"/coupled_ds/twist": 1}
    calls = []
    guard.check = lambda: calls.append(1) or ""
    sub = _FakeSub("/coupled_ds/twist", 1)
    guard.on_message(sub)
    assert calls == []  # one writer: no graph query per message
    sub.matched = 2
    guard.on_message(sub)
    guard.on_message(sub)
    assert calls == [1]  # checked once when the second writer matched, not at every message


class _FakeGraphNode:
    """The graph calls GraphGuard.publishers makes: writers per topic and the graph's node names."""

    def __init__(self, writers: list[tuple[str, str]], nodes: list[tuple[str, str]]) -> None:
        self.writers, self.nodes = writers, nodes

    def get_publishers_info_by_topic(self, topic: str):
        from types import SimpleNamespace

        return [SimpleNamespace(node_name=n, node_namespace=ns) for n, ns in self.writers]

    def get_node_names_and_namespaces(self):
        return self.nodes


def _publishers(writers, nodes) -> list[str]:
    from coupled_ds_ros.control.sources import SourceGuard
    from coupled_ds_ros.ros.graph_guard import GraphGuard

    guard = GraphGuard.__new__(GraphGuard)
    guard._node = _FakeGraphNode(writers, nodes)
    guard.guard = SourceGuard(["/coupled_ds/twist"], [], "/ik_node")
    return guard.publishers()["/coupled_ds/twist"]


def test_two_nodes_that_share_a_name_are_two_sources_one_node_with_two_writers_is_one():
    from coupled_ds_ros.control.sources import SourceGuard

    check = SourceGuard(["/coupled_ds/twist"], [], "/ik_node").check
    one_node = _publishers([("ds_node", "/"), ("ds_node", "/")], [("ds_node", "/"), ("ik_node", "/")])
    assert check(0.0, {"/coupled_ds/twist": one_node}) == ""  # one node, two QoS
    two_nodes = _publishers([("ds_node", "/"), ("ds_node", "/")], [("ds_node", "/"), ("ds_node", "/")])
    assert "2 publishers on /coupled_ds/twist" in check(0.0, {"/coupled_ds/twist": two_nodes})
