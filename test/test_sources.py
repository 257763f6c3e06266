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


def test_the_reason_names_every_problem_exactly():
    g = SourceGuard(["/a", "/b"], ["/cmd"], "/me")
    reason = g.check(0.0, {"/a": ["/x", "/y", "/x"], "/b": ["/z"], "/cmd": ["/me", "/w", "/v"]})
    assert reason == "2 publishers on /a: /x, /y; another publisher on /cmd: /v, /w"
    assert g.reason == reason


def test_the_verdict_clears_after_exactly_clear_s_of_a_clean_graph_and_defaults_to_one_second():
    g = guard()
    assert g.clear_s == 1.0
    g.check(0.0, {"/coupled_ds/twist": ["/a", "/b"]})
    assert g.check(2.0, {}) and g.check(2.999, {})
    assert g.check(3.0, {}) == ""
    assert g.check(3.5, {"/coupled_ds/twist": ["/a", "/b"]})  # a new problem: the clock starts over
    assert g.check(4.0, {}) and g.check(4.9, {})
    assert g.check(5.0, {}) == ""


def test_the_age_of_the_joint_states_is_the_oldest_joint_and_every_rejection_is_counted():
    m = JointStateMerger(UR_JOINT_NAMES)
    names = list(UR_JOINT_NAMES)
    assert m.age_s(1.0) == np.inf
    m.update(1.0, names[:3], Q0[:3].tolist(), 1.0)
    m.update(1.5, names[3:], Q0[3:].tolist(), 1.5)
    assert m.age_s(2.0) == 1.0  # the oldest of the six
    assert m.update(2.0, names, [np.nan] * 6, 2.0) is not None
    assert m.update(2.0, names[:1] * 2, [0.0, 0.0], 2.0) is not None
    assert m.rejected == 2


def test_joint_state_refusals_say_why_and_forget_the_arm():
    m = JointStateMerger(UR_JOINT_NAMES)
    names = list(UR_JOINT_NAMES)
    assert m.update(0.0, names, Q0.tolist(), 0.0) is None and m.complete
    dup = ["shoulder_pan_joint", "shoulder_pan_joint", *names[2:]]
    dup_reason = m.update(0.1, dup, Q0.tolist(), 0.1)
    assert dup_reason.kind is JointStateFault.DUPLICATE_NAMES and str(dup_reason) == f"duplicate joint names in {dup}"
    assert not m.complete  # a refusal forgets every position
    short = m.update(0.2, names, Q0[:5].tolist(), 0.2)
    assert short.kind is JointStateFault.MISSING_POSITIONS and str(short) == "6 names but 5 positions"
    bad = Q0.copy()
    bad[[1, 4]] = [np.nan, np.inf]
    nan = m.update(0.3, names, bad.tolist(), 0.3)
    assert nan.kind is JointStateFault.NON_FINITE
    assert str(nan) == "non-finite position for ['shoulder_lift_joint', 'wrist_2_joint']"
    assert m.rejected == 3
    assert m.update(0.4, names, Q0.tolist(), 0.4) is None
    jump = m.update(0.5, names, (Q0 + 1.0).tolist(), 0.5)  # 2π rad/s × 0.1 s + 0.02 rad allowed
    assert jump.kind is JointStateFault.SECOND_SOURCE
    assert str(jump) == ("positions jumped 1.000 rad in 100 ms: a second source on the topic "
                         "(joint_state_publisher, a bag)?")


def test_a_jump_is_judged_on_the_stamps_when_both_have_one_else_on_receipt():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.0)
    m.update(10.0, names, Q0.tolist(), 5.0)
    # received 1 ms later (a burst behind a busy executor) but stamped 0.3 s later: 0.25 rad is possible
    assert m.update(10.001, names, (Q0 + 0.25).tolist(), 5.3) is None
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.0)
    m.update(10.0, names, Q0.tolist(), 0.0)  # unstamped: by receipt
    assert m.update(10.3, names, (Q0 + 0.25).tolist(), 0.0) is None
    assert m.update(10.4, names, (Q0 + 0.5).tolist(), 0.0) is not None  # 0.25 rad in 0.1 s at 1 rad/s
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.1)
    m.update(10.0, names, Q0.tolist(), 10.0)
    assert m.update(10.0, names, (Q0 + 0.09).tolist(), 10.0) is None  # within the slack, even at dt = 0


def test_a_frozen_stream_keeps_its_positions_but_not_its_age_and_other_joints_are_ignored():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    m.update(1.0, names, Q0.tolist(), 1.0)
    version = m.version
    assert m.update(1.5, names, (Q0 + 0.01).tolist(), 1.0) is None  # the same stamp again
    assert m.repeated == 1 and m.version == version
    np.testing.assert_allclose(m.q_rad, Q0 + 0.01)
    assert m.age_s(1.5) == 0.5 and not m.fresh(1.5, 0.1) and m.fresh(1.5, 0.5)
    assert m.update(1.6, ["finger_joint"], [0.3], 1.6) is None
    assert m.ignored == 1 and m.version == version


def test_the_joint_velocity_is_the_position_change_over_the_stamp_interval():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    m.update(1.0, names, Q0.tolist(), 2.0)
    np.testing.assert_array_equal(m.velocity_rad_s, np.zeros(6))
    m.update(1.001, names, (Q0 + 0.004).tolist(), 2.004)  # 4 ms apart by the stamps, 1 ms by receipt
    np.testing.assert_allclose(m.velocity_rad_s, np.full(6, 1.0))
    m.update(1.002, names, (Q0 + 0.005).tolist(), 0.0)  # unstamped: by receipt
    np.testing.assert_allclose(m.velocity_rad_s, np.full(6, 1.0))
    m.reset()
    np.testing.assert_array_equal(m.velocity_rad_s, np.zeros(6))
    assert not m.complete and np.all(np.isnan(m.q_rad))


def test_many_changing_name_lists_do_not_grow_the_cache_without_bound():
    m = JointStateMerger(UR_JOINT_NAMES)
    for i in range(100):
        assert m.update(0.0, [f"extra_{i}"], [0.0], 0.0) is None
    assert m.ignored == 100 and len(m._index_cache) <= 33


def test_a_jump_of_exactly_the_allowed_amount_is_accepted():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.5)
    m.update(10.0, names, [0.0] * 6, 1.0)
    assert m.update(10.001, names, [1.0] + [0.0] * 5, 1.5) is None  # 1.0 rad = 1 rad/s × 0.5 s + 0.5 rad
    assert m.rejected == 0


def test_a_second_source_refusal_states_the_stamp_interval_in_ms():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)  # 2π rad/s: 12.59 rad in 2 s
    m.update(10.0, names, [0.0] * 6, 1.0)
    reason = m.update(10.001, names, [20.0] + [0.0] * 5, 3.0)
    assert reason.kind is JointStateFault.SECOND_SOURCE
    assert str(reason).startswith("positions jumped 20.000 rad in 2000 ms: a second source")


def test_a_stamped_message_after_unstamped_ones_is_judged_on_receipt():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.0)
    m.update(10.0, names, [0.0] * 6, 0.0)
    # stamped 100 s but received 0.1 s after an unstamped one: at most 0.1 rad, not 100 rad
    assert m.update(10.1, names, [1.0] + [0.0] * 5, 100.0).kind is JointStateFault.SECOND_SOURCE


def test_an_unstamped_message_after_stamped_ones_is_judged_on_receipt():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.0)
    m.update(10.0, names, [0.0] * 6, 5.0)
    assert m.update(10.5, names, [0.25] + [0.0] * 5, 0.0) is None  # 0.25 rad in 0.5 s of receipt


def test_stamps_below_one_second_are_still_stamps():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES, max_speed_rad_s=1.0, jump_slack_rad=0.0)
    m.update(10.0, names, [0.0] * 6, 0.5)  # a sim clock that started half a second ago
    assert m.update(10.01, names, [0.25] + [0.0] * 5, 0.875) is None  # 0.25 rad in 0.375 s of stamps
    np.testing.assert_allclose(m.velocity_rad_s, [0.25 / 0.375, 0, 0, 0, 0, 0])


def test_every_repeat_of_a_stamp_is_counted_and_every_accepted_message_once():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    for i in range(3):
        m.update(1.0 + i, names, [0.0] * 6, 1.0 + i)
    assert m.version == 3
    m.update(4.0, names, [0.0] * 6, 3.0)
    m.update(5.0, names, [0.0] * 6, 3.0)
    assert m.repeated == 2 and m.version == 3


def test_the_velocity_of_unstamped_messages_is_over_their_receipt_interval():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    m.update(1.0, names, [0.0] * 6, 0.0)
    m.update(1.5, names, [0.1] + [0.0] * 5, 0.0)
    np.testing.assert_allclose(m.velocity_rad_s, [0.2, 0, 0, 0, 0, 0])


def test_a_stamp_of_exactly_one_second_is_a_stamp_for_the_velocity():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    m.update(10.0, names, [0.0] * 6, 1.0)
    m.update(10.1, names, [0.1] + [0.0] * 5, 1.5)
    np.testing.assert_allclose(m.velocity_rad_s, [0.2, 0, 0, 0, 0, 0])


def test_two_position_sets_at_the_same_instant_leave_the_velocity_alone():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    m.update(1.0, names, [0.0] * 6, 0.0)
    m.update(1.5, names, [0.1] + [0.0] * 5, 0.0)
    m.update(1.5, names, [0.11] + [0.0] * 5, 0.0)  # unstamped, received at the same now_s: no interval
    np.testing.assert_allclose(m.velocity_rad_s, [0.2, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(m.q_rad, [0.11, 0, 0, 0, 0, 0])


def test_huge_float32_positions_are_checked_in_double_precision():
    names = list(UR_JOINT_NAMES)
    m = JointStateMerger(UR_JOINT_NAMES)
    q = np.full(6, 3e19, dtype=np.float32)  # finite; its square overflows float32 but not float64
    assert m.update(1.0, names, q, 0.0) is None
    assert m.complete and m.rejected == 0
