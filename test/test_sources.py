"""One source per input: the graph verdict (SourceGuard) and the content check of joint states, no DDS."""

import numpy as np

from coupled_ds_ros.control.joint_states import JointStateFault, JointStateMerger
from coupled_ds_ros.control.sources import SourceGuard
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES

Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])


def guard(**kw):
    return SourceGuard(["/coupled_ds/twist"], ["/forward_velocity_controller/commands"], "/ik_node", **kw)


def test_two_publishers_on_an_input_are_refused_naming_both_nodes():
    reason = guard().check(0.0, {"/coupled_ds/twist": ["/ds_node", "/teleop"]})
    assert "2 publishers on /coupled_ds/twist" in reason and "/ds_node" in reason and "/teleop" in reason


def test_two_writers_of_nodes_with_one_name_are_two_sources():
    reason = guard().check(0.0, {"/coupled_ds/twist": ["/ds_node", "/ds_node"]})  # a second ds_node started
    assert "2 publishers on /coupled_ds/twist" in reason


def test_one_publisher_and_an_allowed_extra_are_fine():
    g = guard(allowed=["/rosbag2_player"])
    assert g.check(0.0, {"/coupled_ds/twist": ["/ds_node"]}) == ""
    assert g.check(0.0, {"/coupled_ds/twist": ["/ds_node", "/rosbag2_player"]}) == ""


def test_another_publisher_on_the_command_topic_is_refused():
    reason = guard().check(0.0, {"/forward_velocity_controller/commands": ["/ik_node", "/robot2/ik_node"]})
    assert "another publisher on /forward_velocity_controller/commands: /robot2/ik_node" in reason


def test_the_verdict_clears_only_after_the_graph_stayed_clean():
    g = guard(clear_s=1.0)
    assert g.check(0.0, {"/coupled_ds/twist": ["/a", "/b"]})
    assert g.check(0.5, {"/coupled_ds/twist": ["/a"]})  # clean for 0 s
    assert g.check(1.2, {"/coupled_ds/twist": ["/a"]})  # 0.7 s
    assert g.check(1.6, {"/coupled_ds/twist": ["/a"]}) == ""


def test_a_forgotten_joint_state_publisher_at_zeros_is_refused_as_a_second_source():
    m = JointStateMerger(UR_JOINT_NAMES)
    names = list(UR_JOINT_NAMES)
    assert m.update(0.000, names, Q0.tolist(), 0.000) is None
    assert m.update(0.002, names, (Q0 + 0.001).tolist(), 0.002) is None  # the arm moving at 0.5 rad/s
    reason = m.update(0.004, names, [0.0] * 6, 0.004)
    assert reason.kind is JointStateFault.SECOND_SOURCE and "second source" in reason.text
    assert not m.complete  # the arm stops until a consistent stream is back


def test_a_replay_of_old_positions_is_refused_while_the_arm_moves():
    m = JointStateMerger(UR_JOINT_NAMES)
    names = list(UR_JOINT_NAMES)
    q = Q0.copy()
    for k in range(500):  # 1 s at 1 rad/s on the shoulder
        q[0] += 0.002
        assert m.update(0.002 * k, names, q.tolist(), 0.002 * k) is None
    reason = m.update(1.0, names, Q0.tolist(), 1.0)  # fresh stamp, positions 1 s old
    assert reason.kind is JointStateFault.SECOND_SOURCE
