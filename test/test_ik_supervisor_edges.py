"""IkSupervisor at its edges: the settings it refuses (and the smallest it takes), what a new supervisor
reports before its first step, the twist's stamp check and its rejection count, the first command after a
gap in the ticks, the reasons of each state, the phases after a close, and the links' table clearance of a
workspace. Fake clock, a simulated arm (the ``Arm`` and ``Rig`` of the neighbouring tests), no DDS."""

import math

import numpy as np
import pytest
from test_ik_supervisor import DT, FRAME, Q_FOLDED, Arm, Gripper, converge_target
from test_ik_timing import PERIOD, TICK_GAP_PERIODS, Rig

from coupled_ds_ros.control.ik_supervisor import IkConfig, IkSupervisor
from coupled_ds_ros.control.state import Phase, State
from coupled_ds_ros.control.workspace import Workspace
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics, DlsConfig

T0 = 1000.0
Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])
TWIST = np.array([0.03, -0.02, 0.01, 0.05, 0.0, -0.1])
ACCEL = 10.0  # rad/s², the default joint_accel_limit_rad_s2


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics.from_default()


def _fed(kin, t=T0, twist=True, **config):
    """A supervisor that has the arm's joint states (and the twist) at ``t``."""
    sup = IkSupervisor(kin, IkConfig(**{"resume_after_s": 0.0, **config}), DlsConfig(joint_speed_limit_rad_s=1.5))
    sup.on_joint_state(t, list(UR_JOINT_NAMES), Q0.tolist(), t)
    if twist:
        assert sup.on_twist(t, FRAME, t, TWIST[:3], TWIST[3:]) is None
    return sup


# ----------------------------------------------------------------------------------- settings


@pytest.mark.parametrize("values, message", [
    ({"command_interface": "torque"}, r"command_interface='torque' is not one of \['velocity', 'position'\]"),
    ({"rate_hz": 0.0}, r"rate_hz must be > 0, got 0.0"),
    ({"rate_hz": -500.0}, r"rate_hz must be > 0, got -500.0"),
    ({"max_grasp_attempts": 0}, r"max_grasp_attempts must be ≥ 1, got 0"),
    ({"grasp_target_smoothing_s": -0.1}, r"grasp_target_smoothing_s must be ≥ 0 s, got -0.1"),
    ({"grasp_target_smoothing_s": math.inf}, r"grasp_target_smoothing_s must be ≥ 0 s, got inf"),
    ({"grasp_target_smoothing_s": math.nan}, r"grasp_target_smoothing_s must be ≥ 0 s, got nan"),
])  # fmt: skip
def test_settings_that_cannot_work_are_refused_naming_the_setting_and_its_value(values, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        IkConfig(**values)


def test_the_smallest_settings_that_work_are_accepted(kin):
    config = IkConfig(rate_hz=0.5, max_grasp_attempts=1, grasp_target_smoothing_s=0.0)
    assert (config.rate_hz, config.max_grasp_attempts, config.grasp_target_smoothing_s) == (0.5, 1, 0.0)
    assert IkSupervisor(kin, config).dt_s == 2.0  # one period of 0.5 Hz


def test_command_joints_that_are_not_the_models_are_refused_naming_both(kin):
    names = [*UR_JOINT_NAMES[:5], "gripper_joint"]
    with pytest.raises(ValueError, match=r"^command joints \[.*'gripper_joint'\] are not the model's joints "
                                         r"\['shoulder_pan_joint', .*'wrist_3_joint'\]$"):
        IkSupervisor(kin, command_names=names)


# ------------------------------------------------------------------------ before the first step


def test_a_new_supervisor_reports_no_pose_no_reason_no_rejections_and_one_period(kin):
    sup = IkSupervisor(kin, IkConfig(rate_hz=250.0))
    assert sup.ee_pose is None and sup.measure() is None  # no joint states yet
    assert sup.state is State.WAITING_FOR_TARGET and sup.reason == ""
    assert sup.rejected == {"joint_states": 0, "twist": 0, "target": 0, "target_twist": 0}
    assert sup.source_fault == ""
    assert sup.last_step_s == 0.0
    assert sup.dt_s == 1.0 / 250.0
    assert sup.stopping is False and sup.at_rest
    assert sup.phase is None and sup.grasp_attempts == 0


def test_a_stop_before_the_first_step_keeps_the_initial_state_and_its_empty_reason(kin):
    sup = _fed(kin)
    sup.begin_stop()
    out = sup.step(T0)
    assert out.state is State.WAITING_FOR_TARGET and out.reason == "" and not out.command.any()


def test_a_graph_check_on_a_node_that_never_required_one_changes_nothing(kin):
    sup = _fed(kin)
    sup.on_graph_check(T0, "")  # a node that checks the graph without waiting for discovery
    assert sup.step(T0).state is State.TRACKING


# ------------------------------------------------------------------------------ the twist


def test_a_twist_within_its_maximum_age_is_taken_and_an_older_or_unstamped_one_is_counted_once(kin):
    sup = _fed(kin, twist=False)
    assert sup.on_twist(T0, FRAME, T0 - 0.2, TWIST[:3], TWIST[3:]) is None  # 0.2 s old of 0.5 s
    assert sup.rejected["twist"] == 0
    assert "old" in sup.on_twist(T0, FRAME, T0 - 0.6, TWIST[:3], TWIST[3:])
    assert sup.rejected["twist"] == 1
    assert "unstamped" in sup.on_twist(T0, FRAME, 0.0, TWIST[:3], TWIST[3:])
    assert sup.rejected["twist"] == 2


def test_with_unstamped_twists_allowed_a_zero_stamp_is_taken_and_an_old_stamp_still_refused(kin):
    sup = _fed(kin, twist=False, allow_unstamped_twist=True)
    assert sup.on_twist(T0, FRAME, 0.0, TWIST[:3], TWIST[3:]) is None
    assert sup.step(T0).state is State.TRACKING
    assert sup.on_twist(T0, FRAME, T0 - 0.6, TWIST[:3], TWIST[3:]) == "stamp 0.600 s old (limit 0.5 s)"
    assert sup.rejected["twist"] == 1


def test_a_refused_twist_restarts_the_resume_hysteresis_even_when_a_good_one_follows_in_the_same_cycle(kin):
    arm = Arm(kin, resume_after_s=0.1)
    arm.run_until(lambda h: h[2] is State.TRACKING)
    assert arm.sup.on_twist(arm.t, "map", arm.t, TWIST[:3], TWIST[3:]) is not None
    _, _, state, reason = arm.cycle()  # the good twist of this cycle comes after the refused one
    assert state is State.STALE_INPUT and reason == "inputs good for less than 0.1 s"
    t_good = arm.t - 0.002
    entry = arm.run_until(lambda h: h[2] is State.TRACKING, max_s=0.2)
    assert entry[0] - t_good == pytest.approx(0.1, abs=1e-9)


# ------------------------------------------------------------------------ ticks after a gap


def test_after_a_stall_with_the_arm_moving_as_commanded_the_command_goes_on_from_its_speed(kin):
    rig = Rig(kin)
    rig.cruise()
    stored = rig.log[-1][1].copy()
    rig.tick(0.2)  # the arm went on at the stored command meanwhile: its joint states say so
    after = rig.log[-1][1]
    assert float(np.abs(after - stored).max()) < 0.02  # not restarted from rest (0.1 rad/s per step)


def test_after_a_gap_with_the_arm_stopped_the_command_moves_from_the_stored_one_by_the_limit_over_the_gap(kin):
    rig = Rig(kin)
    rig.cruise()
    rig.frozen = True  # the arm stopped (its joint states say so), the process then stalls
    rig.run([PERIOD] * 3)
    stored = rig.log[-1][1].copy()
    rig.twist = np.zeros(6)  # and the DS asks for rest after it: every joint decelerates
    gap_s = 0.012
    rig.tick(gap_s)
    dt = TICK_GAP_PERIODS * PERIOD  # the elapsed time counted toward the step is capped
    restart = stored - np.sign(stored) * np.minimum(np.abs(stored), ACCEL * (gap_s - dt))
    expected = restart * (1.0 - ACCEL * dt / float(np.abs(restart).max()))  # one step toward zero, one factor
    np.testing.assert_allclose(rig.log[-1][1], expected, atol=1e-9)


def test_a_tick_exactly_one_gap_late_is_no_gap_the_stop_ramp_goes_on_along_its_line(kin):
    period = 1.0 / 512.0  # exact in binary: the late tick comes exactly TICK_GAP_PERIODS periods later
    rig = Rig(kin)
    rig.sup = IkSupervisor(kin, IkConfig(rate_hz=512.0, resume_after_s=0.0, follow_timeout_s=10.0,
                                         max_stop_time_s=0.05),
                           DlsConfig(joint_speed_limit_rad_s=1.5, joint_accel_limit_rad_s2=1.0))
    rig.run([period] * 300)
    assert float(np.abs(rig.log[-1][1]).max()) > 0.2  # faster than 1 rad/s² stops in 0.05 s
    rig.sup.begin_stop()
    rig.run([period] * 3)
    (t2, c2, _), (t3, c3, _) = rig.log[-2:]
    rig.tick(TICK_GAP_PERIODS * period)
    t4, c4, _ = rig.log[-1]
    assert t4 - t3 == TICK_GAP_PERIODS * period
    assert c4.any()  # the ramp has not ended
    np.testing.assert_allclose(c4, c3 + (c3 - c2) * (t4 - t3) / (t3 - t2), atol=1e-9)  # one line in time


# ------------------------------------------------------------------------------- the cycle


def test_a_second_stop_after_motion_resumed_ramps_down_from_the_command_of_then(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(50)
    arm.twist = None
    arm.cycle(300)  # stale, ramped to rest
    assert not arm.commands[-1].any()
    arm.twist = TWIST.copy()
    arm.cycle(100)
    moving = arm.commands[-1].copy()
    assert arm.history[-1][2] is State.TRACKING and np.abs(moving).max() > 0.05
    arm.twist = None
    entry = arm.run_until(lambda h: h[2] is State.STALE_INPUT, max_s=0.2)
    step = float(np.abs(entry[1] - moving).max())
    assert 0.0 < float(np.abs(entry[1]).max()) and step <= ACCEL * 0.002 + 1e-9  # a ramp, not a step to zero


def test_an_internal_error_names_the_exception_type_and_the_fault_keeps_that_reason(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(50)
    solve = arm.sup.controller.solve

    def broken(*args):
        raise RuntimeError("injected")

    arm.sup.controller.solve = broken
    assert arm.cycle()[2:] == (State.FAULT, "internal error: RuntimeError: injected")
    arm.sup.controller.solve = solve
    _, cmd, state, reason = arm.cycle()
    assert (state, reason) == (State.FAULT, "internal error: RuntimeError: injected") and not cmd.any()


def test_the_gripper_backend_is_ticked_with_the_steps_clock(kin):
    class Ticked(Gripper):
        def __init__(self):
            super().__init__()
            self.ticks = []

        def tick(self, t_s):
            self.ticks.append(t_s)

    gripper = Ticked()
    sup = IkSupervisor(kin, gripper=gripper)
    sup.step(T0)
    sup.step(T0 + 0.002)
    assert gripper.ticks == [T0, T0 + 0.002]


def test_fresh_but_incomplete_joint_states_are_stale_input_with_zeros(kin):
    sup = IkSupervisor(kin, IkConfig(resume_after_s=0.0))
    sup.on_joint_state(T0, list(UR_JOINT_NAMES[:3]), Q0[:3].tolist(), T0)  # just received: fresh
    sup.on_twist(T0, FRAME, T0, TWIST[:3], TWIST[3:])
    out = sup.step(T0)
    assert out.state is State.STALE_INPUT and out.reason == "joint states older than 0.1 s or incomplete"
    assert not out.command.any()


def test_complete_joint_states_that_stopped_coming_are_stale_input_after_the_timeout(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(20)
    t_last = arm.t - 0.002  # the last joint state
    arm.cycle(40, joints=False)  # 0.08 s: the twist still comes, the joint states are not yet old
    assert arm.history[-1][2] is State.TRACKING
    t, cmd, state, reason = next(h for h in (arm.cycle(joints=False) for _ in range(25)) if h[2] is not State.TRACKING)
    assert state is State.STALE_INPUT and reason == "joint states older than 0.1 s or incomplete"
    assert t - t_last == pytest.approx(0.1, abs=0.0021)  # the first cycle past command_timeout_s
    assert np.abs(cmd).max() < np.abs(arm.commands[-2]).max()  # the stop has begun


def test_before_any_twist_or_target_the_supervisor_says_it_waits_for_both(kin):
    sup = _fed(kin, twist=False)
    out = sup.step(T0)
    assert (out.state, out.reason) == (State.WAITING_FOR_TARGET, "no twist or target received yet")


def test_on_the_target_the_state_is_converged_and_away_from_it_tracking_both_without_a_reason(kin):
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=0.3, grasp_target_smoothing_s=0.0)
    p, q = arm.tcp()
    arm.target = (p + np.array([0.1, 0.0, 0.0]), q)  # 10 cm away
    assert arm.cycle()[2:] == (State.TRACKING, "")
    converge_target(arm)  # on the TCP: within tolerance, dwelling
    assert arm.cycle()[2:] == (State.CONVERGED, "")


def test_the_tcp_is_computed_once_per_joint_sample_however_often_it_is_asked_for(kin, monkeypatch):
    calls = []
    fk = kin.fk_and_jacobian
    monkeypatch.setattr(kin, "fk_and_jacobian", lambda q: calls.append(q.copy()) or fk(q))
    sup = _fed(kin)
    first = sup.measure()
    assert sup.measure() is first
    sup.step(T0)
    assert len(calls) == 1
    sup.on_joint_state(T0 + 0.002, list(UR_JOINT_NAMES), (Q0 + 0.001).tolist(), T0 + 0.002)
    sup.step(T0 + 0.002)
    sup.measure()
    assert len(calls) == 2
    np.testing.assert_allclose(calls[-1], Q0 + 0.001)


# ---------------------------------------------------------------------------- after a close


def _closed(kin, gripper=None, **config):
    """An arm converged on its target; cycled until the gripper has closed (the cycle after GRASPING)."""
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, grasp_dwell_s=0.05, **config)
    converge_target(arm)
    arm.run_until(lambda h: h[2] is State.GRASPING and arm.sup.phase is not Phase.OPENING)
    return arm


def test_a_grasp_without_a_lift_is_grasped_at_once_with_the_grippers_message_alone(kin):
    arm = _closed(kin)
    assert arm.sup.phase is Phase.GRASPED
    assert arm.cycle()[2:] == (State.GRASPED, "closed")
    assert arm.sup.phase is Phase.GRASPED


def test_a_grasp_on_a_detected_object_starts_the_lift_at_once_and_says_so_without_a_lift_delay(kin):
    arm = _closed(kin, post_grasp_lift_m=0.05, gripper_settle_s=1.0, post_grasp_lift_delay_s=0.0)
    assert arm.sup.phase is Phase.LIFTING  # the fingers are known closed: no settle time
    z0 = arm.tcp()[0][2]
    assert arm.cycle()[2:] == (State.GRASPED, "closed; lifting")
    arm.cycle(100)
    assert arm.tcp()[0][2] - z0 > 0.001  # rising well before gripper_settle_s


def test_a_detected_grasp_holds_still_for_the_lift_delay_then_lifts(kin):
    # A person handing the object over lets go when they feel the grasp: the arm waits, then lifts.
    arm = _closed(kin, post_grasp_lift_m=0.05, gripper_settle_s=3.0, post_grasp_lift_delay_s=0.4)
    t_closed, z0 = arm.t, arm.tcp()[0][2]
    assert arm.sup.phase is Phase.SETTLING
    assert arm.cycle()[2:] == (State.GRASPED, "holding still before the lift (post_grasp_lift_delay_s)")
    arm.run_until(lambda h: arm.sup.phase is Phase.LIFTING, max_s=1.0)
    assert arm.t - t_closed == pytest.approx(0.4, abs=2 * DT)  # the delay, not gripper_settle_s
    assert abs(arm.tcp()[0][2] - z0) < 1e-4  # still while it waited
    arm.cycle(100)
    assert arm.tcp()[0][2] - z0 > 0.001


def test_a_grasp_after_a_missed_one_restarts_the_count_of_attempts(kin):
    gripper = Gripper(detections=[False, True])
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, grasp_dwell_s=0.05, missed_grasp_backoff_m=0.0)
    converge_target(arm)
    arm.run_until(lambda h: arm.sup.grasp_attempts == 1)
    arm.run_until(lambda h: h[2] is State.GRASPED, max_s=5.0)
    assert gripper.calls == ["close", "open", "close"]
    assert arm.sup.grasp_attempts == 0 and arm.sup.missed_grasps == 1
    assert arm.history[-1][3] == "closed"


# --------------------------------------------------------------------------- link clearance


def test_the_link_clearance_is_measured_from_the_workspaces_table_height(kin):
    down = np.array([0.0, -0.3, 0.0, 0.0, 0.0, 0.0])  # folds the upper arm toward the table
    ws = Workspace(table_z_m=-0.1, z_max_m=1.2, link_clearance_m=0.02, link_margin_m=0.03)
    sup = IkSupervisor(kin, workspace=ws)
    lc = sup.clearance
    assert (lc.table_z_m, lc.clearance_m, lc.margin_m) == (-0.1, 0.02, 0.03)
    np.testing.assert_array_equal(lc.limit(Q_FOLDED, down), down)  # 10 cm lower: far from the elbow
    raised = IkSupervisor(kin, workspace=Workspace(table_z_m=0.02, link_clearance_m=0.02, link_margin_m=0.03))
    assert raised.clearance.limit(Q_FOLDED, down)[1] > -0.3 + 1e-3  # 2 cm higher: slowed


def test_a_model_without_the_clearance_links_has_no_link_clearance_and_still_tracks(kin, tmp_path):
    from coupled_ds_ros.paths import urdf_file

    text = urdf_file("ur5e.urdf").read_text(encoding="utf-8")
    for link in ("upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"):
        text = text.replace(f'"{link}"', f'"{link}_renamed"')
    urdf = tmp_path / "ur5e_renamed_links.urdf"
    urdf.write_text(text, encoding="utf-8")
    other = ArmKinematics.from_file(urdf)
    sup = _fed(other)
    assert sup.workspace.link_clearance_enabled and sup.clearance is None
    assert sup.step(T0).state is State.TRACKING
