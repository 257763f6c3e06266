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
    guard.reason = ""
    sub = _FakeSub("/coupled_ds/twist", 1)
    assert guard.on_message(sub)  # one writer: handed on, no graph query per message
    assert calls == []
    sub.matched = 2
    guard.on_message(sub)
    guard.on_message(sub)
    assert calls == [1]  # checked once when the second writer matched, not at every message


def test_the_message_that_reveals_a_second_writer_is_not_handed_on():
    from coupled_ds_ros.ros.graph_guard import GraphGuard

    guard = GraphGuard.__new__(GraphGuard)
    guard._matched = {"/coupled_ds/twist": 1}
    guard.reason = ""

    def check() -> str:
        guard.reason = "2 publishers on /coupled_ds/twist: /ds_node, /ds_node"
        return guard.reason

    guard.check = check
    sub = _FakeSub("/coupled_ds/twist", 2)
    assert not guard.on_message(sub)  # the intruder's first message is dropped
    assert not guard.on_message(sub)  # and every one while the second source is known
