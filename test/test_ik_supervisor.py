"""IkSupervisor with a fake clock and a simulated arm: every decision of ik_node, cycle by cycle, no DDS.

The arm is a perfect velocity (or position) controller integrated here (``Arm``); a protective stop freezes
it. Times are exact multiples of the 2 ms cycle, so "the first cycle past the timeout" is one cycle.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from coupled_ds_ros.control.ik_supervisor import IkConfig, IkSupervisor
from coupled_ds_ros.control.joint_states import JointStateFault
from coupled_ds_ros.control.state import Phase, State
from coupled_ds_ros.control.workspace import Workspace
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics, DlsConfig, DlsIkController

Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])
TWIST = np.array([0.03, -0.02, 0.01, 0.05, 0.0, -0.1])  # [m/s; rad/s], base frame
DT = 0.002
FRAME = "base_link"
T0 = 1000.0  # s: the fake clock starts here (a zero stamp means "unstamped")


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics.from_default()


class Gripper:
    """A non-blocking backend whose closes end on an object or on nothing, as scripted."""

    name = "scripted"
    blocking = False

    def __init__(self, detections=(True,), ok=True):
        self.detections = list(detections)
        self.ok = ok
        self.calls = []

    def close(self):
        self.calls.append("close")
        detected = self.detections.pop(0) if self.detections else True
        return SimpleNamespace(ok=self.ok, message="closed" if self.ok else "gripper timed out",
                               object_detected=detected)

    def open(self):
        self.calls.append("open")
        return SimpleNamespace(ok=True, message="opened", object_detected=None)

    def disconnect(self):
        self.calls.append("disconnect")


class Arm:
    """Supervisor + a simulated arm + a fake clock. ``frozen``: a protective stop (the arm ignores commands)."""

    def __init__(self, kin, q=Q0, gripper=None, dls=None, **config):
        workspace = config.pop("workspace", None)
        self.sup = IkSupervisor(kin, IkConfig(**config), dls or DlsConfig(joint_speed_limit_rad_s=1.5),
                                gripper or Gripper(), workspace=workspace)
        self.kin = kin
        self.q = np.array(q, dtype=float)
        self.t = T0
        self.frozen = False
        self.position_mode = self.sup.config.command_interface == "position"
        self.twist = TWIST.copy()  # what the DS sends every cycle (None: nothing)
        self.target = None  # (p, q) sent every cycle
        self.history = []  # (t, command, state, reason)

    def cycle(self, n=1, joints=True):
        for _ in range(n):
            if joints:
                self.sup.on_joint_state(self.t, list(UR_JOINT_NAMES), self.q.tolist(), self.t)
            if self.twist is not None:
                self.sup.on_twist(self.t, FRAME, self.t, self.twist[:3], self.twist[3:])
            if self.target is not None:
                self.sup.on_target(self.t, FRAME, *self.target)
            out = self.sup.step(self.t)
            self.history.append((self.t, out.command.copy(), out.state, out.reason))
            if not self.frozen:
                self.q = out.command.copy() if self.position_mode else self.q + out.command * DT
            self.t = round(self.t + DT, 9)
        return self.history[-1]

    def run_until(self, predicate, max_s=10.0):
        """Cycle until ``predicate(history entry)``; at most ``max_s`` of fake time."""
        end = self.t + max_s
        while self.t < end:
            entry = self.cycle()
            if predicate(entry):
                return entry
        raise AssertionError(f"not reached within {max_s} s; last {self.history[-1][2:]}")

    @property
    def commands(self):
        return np.array([h[1] for h in self.history])

    def tcp(self):
        return self.kin.fk(self.q)


def fast_dls():
    return DlsConfig(joint_speed_limit_rad_s=1.5, joint_accel_limit_rad_s2=1000.0)


# --------------------------------------------------------------------------------- motion


def test_the_command_is_the_dls_output_for_the_same_input(kin):
    arm = Arm(kin, dls=fast_dls(), resume_after_s=0.0)
    _, cmd, state, _ = arm.cycle()
    expected = DlsIkController(kin, fast_dls()).step(Q0, TWIST, DT)
    assert state is State.TRACKING
    np.testing.assert_allclose(cmd, expected, atol=1e-12)


def test_joint_states_merge_by_name_and_a_gripper_only_message_changes_nothing(kin):
    arm = Arm(kin, resume_after_s=0.0)
    sup = arm.sup
    names = list(UR_JOINT_NAMES)
    assert sup.on_joint_state(T0, names[:3], Q0[:3].tolist(), T0) is None
    assert sup.on_joint_state(T0, names[3:][::-1], Q0[3:][::-1].tolist(), T0) is None  # any order
    assert sup.on_joint_state(T0, ["robotiq_85_left_knuckle_joint"], [0.4], T0) is None
    np.testing.assert_array_equal(sup.joints.q_rad, Q0)
    sup.on_twist(T0, FRAME, T0, TWIST[:3], TWIST[3:])
    assert sup.step(T0).state is State.TRACKING


@pytest.mark.parametrize("names, positions, kind, text", [
    (["shoulder_pan_joint"] * 2 + list(UR_JOINT_NAMES[2:]), Q0.tolist(), JointStateFault.DUPLICATE_NAMES,
     "duplicate"),
    (list(UR_JOINT_NAMES), Q0[:5].tolist(), JointStateFault.MISSING_POSITIONS, "5 positions"),
    (list(UR_JOINT_NAMES), [np.nan, *Q0[1:]], JointStateFault.NON_FINITE, "shoulder_pan_joint"),
])  # fmt: skip
def test_bad_joint_states_are_refused_with_the_reason_and_the_arm_stops(kin, names, positions, kind, text):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(20)
    assert np.any(arm.commands[-1])
    reason = arm.sup.on_joint_state(arm.t, names, positions, arm.t)
    assert reason.kind is kind and text in str(reason)
    _, cmd, state, _ = arm.cycle(joints=False)
    assert state is State.STALE_INPUT  # not the FAULT of a second source: only that kind holds one
    assert np.linalg.norm(cmd) < np.linalg.norm(arm.commands[-2])  # the stop has begun


def test_joint_states_from_a_second_source_are_a_fault_held_until_none_came_for_the_hold_time(kin):
    from coupled_ds_ros.control.ik_supervisor import JOINT_STATE_CONFLICT_HOLD_S

    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(20)
    reason = arm.sup.on_joint_state(arm.t, list(UR_JOINT_NAMES), [0.0] * 6, arm.t)  # a publisher at zeros
    assert reason.kind is JointStateFault.SECOND_SOURCE
    t_conflict = arm.t
    _, _, state, why = arm.cycle()
    assert state is State.FAULT and why.startswith("joint_states from two sources: positions jumped")
    arm.run_until(lambda h: h[2] is not State.FAULT, max_s=2.0 * JOINT_STATE_CONFLICT_HOLD_S)
    assert arm.t - t_conflict >= JOINT_STATE_CONFLICT_HOLD_S
    assert arm.t - t_conflict <= JOINT_STATE_CONFLICT_HOLD_S + 2 * DT  # and not longer: the arm's stream is clean


def test_a_second_source_on_the_joint_states_stops_with_a_ramp(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.twist = 5 * TWIST
    arm.run_until(lambda h: np.abs(h[1]).max() > 0.5)
    arm.sup.on_joint_state(arm.t, list(UR_JOINT_NAMES), [0.0] * 6, arm.t)
    _, cmd, state, _ = arm.cycle()
    assert state is State.FAULT
    assert 0 < np.abs(cmd).max() < np.abs(arm.commands[-2]).max()  # ramping down, not a step to zero


def test_a_stale_twist_starts_the_stop_in_exactly_the_first_cycle_past_the_timeout(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(100)
    arm.twist = None
    t_last = arm.history[-1][0]
    timeout = arm.sup.config.command_timeout_s
    while arm.t <= t_last + timeout + 1e-9:
        assert arm.cycle()[2] is State.TRACKING
    t, _, state, reason = arm.cycle()
    assert state is State.STALE_INPUT and "twist" in reason
    assert t == pytest.approx(t_last + timeout + DT)


def test_every_stop_ramps_within_the_acceleration_limit_and_ends_within_the_stop_time(kin):
    arm = Arm(kin, resume_after_s=0.0, max_stop_time_s=0.3)
    arm.twist = 5 * TWIST
    arm.run_until(lambda h: np.abs(h[1]).max() > 1.0)
    arm.twist = None
    start = len(arm.history)
    arm.cycle(400)
    cmds = arm.commands[start - 1:]
    steps = np.abs(np.diff(cmds, axis=0)).max(axis=1) / DT
    peak = np.abs(cmds[0]).max()
    allowed = max(10.0, peak / 0.3) * 1.0001
    assert steps.max() <= allowed
    stopped = np.flatnonzero(np.abs(cmds).max(axis=1) == 0.0)
    assert stopped.size and stopped[0] * DT <= arm.sup.config.command_timeout_s + 0.3 + DT


def stop_cycles(arm, start):
    """Cycles from the first stopping command at ``start`` until the command is exactly zero."""
    cmds = arm.commands[start:]
    zero = np.flatnonzero(np.abs(cmds).max(axis=1) == 0.0)
    assert zero.size, "the arm never stopped"
    return int(zero[0])


def test_a_stop_faster_than_the_acceleration_limit_allows_still_ends_within_max_stop_time(kin):
    """From 1.5 rad/s the 10 rad/s² limit would need 0.15 s: the stop decelerates harder, ending in 0.05 s."""
    arm = Arm(kin, resume_after_s=0.0, max_stop_time_s=0.05, command_timeout_s=0.01)
    arm.twist = 20 * TWIST
    arm.run_until(lambda h: np.abs(h[1]).max() >= 1.5 - 1e-9)
    peak = np.abs(arm.commands[-1]).max()
    arm.twist = None
    arm.run_until(lambda h: h[2] is State.STALE_INPUT, max_s=0.1)
    start = len(arm.history) - 2  # the last full command, then the first cycle of the stop
    arm.cycle(200)
    n = stop_cycles(arm, start)
    assert n * DT <= 0.05 + DT + 1e-9  # within the stop time of the last full command (+ one cycle of rounding)
    decel = np.abs(np.diff(arm.commands[start:start + n + 1], axis=0)).max(axis=1) / DT
    np.testing.assert_allclose(decel[:-1], peak / 0.05, rtol=1e-6)  # one factor, the stop time's deceleration
    assert decel[-1] <= peak / 0.05 * (1 + 1e-6)  # the last step: what is left (float rounding of the clock)


def test_a_slow_stop_uses_the_acceleration_limit_not_the_stop_time(kin):
    """From 0.5 rad/s the stop time would allow 1.7 rad/s²; the stop decelerates at the 10 rad/s² limit."""
    arm = Arm(kin, resume_after_s=0.0, max_stop_time_s=0.3, command_timeout_s=0.01)
    arm.twist = TWIST * 0.5 / 0.18  # peak joint speed about 0.5 rad/s
    arm.cycle(300)
    peak = np.abs(arm.commands[-1]).max()
    assert 0.2 < peak < 1.0
    arm.twist = None
    arm.run_until(lambda h: h[2] is State.STALE_INPUT, max_s=0.1)
    start = len(arm.history) - 2
    arm.cycle(200)
    n = stop_cycles(arm, start)
    assert n == int(np.ceil(peak / (10.0 * DT) - 1e-9))


def test_the_acceleration_limit_ramps_a_start(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.twist = 10 * TWIST
    arm.cycle(3)
    steps = np.abs(np.diff(np.vstack([np.zeros(6), arm.commands]), axis=0)).max(axis=1)
    np.testing.assert_allclose(steps, 10.0 * DT, rtol=1e-9)


@pytest.mark.parametrize("frame, stamp_offset_s, twist, reason", [
    ("map", 0.0, TWIST, "frame"),
    ("", 0.0, TWIST, "no frame_id"),
    (FRAME, None, TWIST, "unstamped"),
    (FRAME, 3600.0, TWIST, "in the future"),
    (FRAME, -3600.0, TWIST, "old"),
    (FRAME, 0.0, np.array([np.nan, 0, 0, 0, 0, 0]), "non-finite"),
    (FRAME, 0.0, np.array([0.0, 0.0, -2.9, 0, 0, 0]) * 2, "absurd"),
])  # fmt: skip
def test_twists_that_cannot_be_trusted_are_refused_with_the_reason(kin, frame, stamp_offset_s, twist, reason):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(10)
    stamp = 0.0 if stamp_offset_s is None else arm.t + stamp_offset_s
    assert reason in arm.sup.on_twist(arm.t, frame, stamp, twist[:3], twist[3:])
    arm.twist = None
    assert arm.cycle()[2] is State.STALE_INPUT


def test_a_flood_of_bad_joint_states_does_not_make_the_arm_stop_and_start(kin):
    """Every other message bad: the arm stops once and stays stopped (hysteresis), not 250 times a second."""
    arm = Arm(kin, resume_after_s=0.1)
    arm.run_until(lambda h: h[2] is State.TRACKING)
    switches, previous = 0, State.TRACKING
    for i in range(500):
        if i % 2:
            arm.sup.on_joint_state(arm.t, list(UR_JOINT_NAMES), [np.nan] * 6, arm.t)
        state = arm.cycle()[2]
        switches += state is not previous
        previous = state
    assert switches == 1 and previous is State.STALE_INPUT
    arm.run_until(lambda h: h[2] is State.TRACKING, max_s=0.2)  # clean input again: resumes


def test_an_internal_error_is_a_fault_with_zeros_at_once(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(50)

    def broken(*args):
        raise RuntimeError("injected")

    arm.sup.controller.solve = broken
    _, cmd, state, reason = arm.cycle()
    assert state is State.FAULT and "injected" in reason and not np.any(cmd)


# ------------------------------------------------------------------------------ grasping


def converge_target(arm):
    p, q = arm.tcp()
    arm.target = (p, q)
    arm.twist = np.zeros(6)


def test_the_gripper_closes_exactly_once_after_the_dwell(kin):
    gripper = Gripper()
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, grasp_dwell_s=0.3)
    converge_target(arm)
    t_in = arm.t
    entry = arm.run_until(lambda h: h[2] is State.GRASPED)
    assert entry[0] - t_in == pytest.approx(0.3 + DT, abs=2 * DT)
    arm.cycle(200)
    assert gripper.calls == ["close"] and arm.sup.gripper_close_requests == 1
    assert arm.history[-1][2] is State.GRASPED and not np.any(arm.commands[-1])


@pytest.mark.parametrize("dwell_s", [0.1, 0.6])
def test_a_reconfigured_grasp_dwell_sets_when_the_gripper_closes(kin, dwell_s):
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=0.3)
    sup = arm.sup
    new = IkConfig(**{**vars(sup.config), "grasp_dwell_s": dwell_s})
    sup.reconfigure(new, sup.controller.config, sup.workspace)
    converge_target(arm)
    t_in = arm.t
    entry = arm.run_until(lambda h: h[2] is State.GRASPING or h[2] is State.GRASPED)
    assert entry[0] - t_in == pytest.approx(dwell_s + DT, abs=2 * DT)


@pytest.mark.parametrize("smoothing_s", [0.1, 0.0])
def test_vicon_noise_on_a_still_target_does_not_restart_the_dwell_of_the_smoothed_gate(kin, smoothing_s):
    """2 mm per axis and 0.01 rad of noise (grasp_sim's noisy scenario) on a target the TCP sits at: judged
    against the raw samples 5 mm is left in ~20 % of them and the 0.3 s dwell never completes."""
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=0.3, grasp_target_smoothing_s=smoothing_s)
    p, q = arm.tcp()
    arm.twist = np.zeros(6)
    rng = np.random.default_rng(2)
    closed_at = None
    for k in range(1500):  # 3 s, a new noisy sample every 5 ms (200 Hz)
        if k % 5 == 0 or arm.target is None:
            noise_q = quat.exp(0.5 * 0.01 * rng.standard_normal(3))
            arm.target = (p + 0.002 * rng.standard_normal(3), quat.mul(noise_q, q))
        if arm.cycle()[2] is State.GRASPED and closed_at is None:
            closed_at = arm.t - T0
    if smoothing_s > 0.0:
        assert closed_at is not None and closed_at < 1.0
    else:
        assert closed_at is None


def _gate_after(arm, samples):
    """Feed (cycles before, p, q) target samples straight to the supervisor, one cycle each after it; the close
    gate's (position m, orientation rad) error after the last, and the times the samples were taken at."""
    times = []
    for cycles, p, q in samples:
        arm.cycle(cycles)
        times.append(arm.t)
        assert arm.sup.on_target(arm.t, FRAME, p, q) is None
        arm.cycle()
    return (arm.sup.monitor.position_error_m, arm.sup.monitor.orientation_error_rad), times


def _rot_x(angle_rad):
    return np.array([math.cos(angle_rad / 2), math.sin(angle_rad / 2), 0.0, 0.0])


def _after_cycles(t, n):
    for _ in range(n):
        t = round(t + DT, 9)
    return t


def _smoothing_arm(kin):
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=10.0, grasp_target_smoothing_s=0.125, target_timeout_s=0.5)
    arm.twist = np.zeros(6)  # the arm stays where it is: the TCP is the reference of the gate's errors
    return arm


def test_the_smoothed_gate_blends_a_sample_of_the_other_sign_as_the_same_rotation(kin):
    arm = _smoothing_arm(kin)
    p, q = arm.tcp()
    q2 = -quat.mul(q, _rot_x(0.02))  # 0.02 rad on, sent with the other sign
    (pos_err, ori_err), (t1, t2) = _gate_after(arm, [(1, p, q), (25, p, q2)])
    alpha = 1.0 - math.exp(-(t2 - t1) / 0.125)
    # normalised lerp from q toward q ⊗ R_x(0.02) by alpha: a rotation about x from the TCP's orientation
    expected = 2.0 * math.atan2(alpha * math.sin(0.01), (1.0 - alpha) + alpha * math.cos(0.01))
    assert 0.2 < alpha < 0.5 and pos_err < 1e-12
    assert ori_err == pytest.approx(expected, abs=1e-9)


def test_the_smoothed_gate_blends_a_sample_exactly_half_a_turn_away_as_given(kin):
    arm = _smoothing_arm(kin)
    p, q_tcp = arm.tcp()
    arm.cycle()
    t1 = _after_cycles(arm.t, 1)
    alpha = 1.0 - math.exp(-(_after_cycles(t1, 26) - t1) / 0.125)
    theta = 2.0 * math.atan2(alpha, 1.0 - alpha)  # nlerp from q toward q ⊗ [0, 1, 0, 0] by alpha: R_x(theta)
    a, b, c, d = quat.mul(q_tcp, _rot_x(-theta))
    half_turn = np.array([-b, a, d, -c])  # (a, b, c, d) ⊗ [0, 1, 0, 0]: its dot with (a, b, c, d) is exactly 0
    (_, ori_err), times = _gate_after(arm, [(1, p, np.array([a, b, c, d])), (25, p, half_turn)])
    assert times == [t1, _after_cycles(t1, 26)]
    assert ori_err < 1e-6  # turned by +theta, back onto the TCP (−q would turn it by −theta: 2 theta off)


def test_the_smoothed_gate_restarts_from_the_raw_sample_after_a_stale_gap(kin):
    arm = _smoothing_arm(kin)
    p, q = arm.tcp()
    (pos_err, _), (t1, t2) = _gate_after(arm, [(1, p, q), (300, p + np.array([0.0, 0.1, 0.0]), q)])
    assert t2 - t1 > 0.5  # the first sample went stale
    assert pos_err == pytest.approx(0.1, abs=1e-12)


def test_a_target_in_motion_never_triggers_the_close(kin):
    arm = Arm(kin, resume_after_s=0.0)
    converge_target(arm)
    for _ in range(500):
        arm.sup.on_target_twist(arm.t, np.array([0.05, 0, 0]), np.zeros(3))
        assert arm.cycle()[2] is not State.GRASPING


def test_a_close_on_nothing_backs_off_retries_and_faults_after_the_last_attempt(kin):
    gripper = Gripper(detections=[False, False, False])
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, max_grasp_attempts=3, missed_grasp_backoff_m=0.03)
    p_grasp, q_grasp = arm.tcp()
    arm.target = (p_grasp, q_grasp)
    arm.twist = np.zeros(6)
    arm.run_until(lambda h: "missed grasp 1/3" in h[3])
    assert arm.sup.phase is Phase.BACKING_OFF  # the open was answered at once (a non-blocking backend)
    entry = arm.run_until(lambda h: "backed off" in h[3])
    assert arm.sup.phase is None  # following the twist again
    approach = quat.rotate(q_grasp, np.array([0.0, 0.0, 1.0]))
    backed = p_grasp - arm.tcp()[0]
    assert float(backed @ approach) == pytest.approx(0.03, abs=0.003)  # along −z of the TCP
    assert entry[2] is State.TRACKING
    # The "DS" brings the TCP back (here: a P-controller twist toward the grasp pose).
    for _ in range(3000):
        p, _ = arm.tcp()
        arm.twist = np.concatenate([2.0 * (p_grasp - p), np.zeros(3)])
        entry = arm.cycle()
        if entry[2] is State.FAULT:
            break
    assert entry[2] is State.FAULT and "closed on nothing 3 of 3" in entry[3] and arm.sup.phase is Phase.FAULT
    assert arm.sup.gave_up_grasping
    assert gripper.calls == ["close", "open", "close", "open", "close"]
    assert arm.sup.gripper_close_requests == 3 and arm.sup.missed_grasps == 3
    assert not np.any(arm.commands[-1])


def test_a_grasp_on_an_object_lifts_along_base_z_when_asked(kin):
    arm = Arm(kin, resume_after_s=0.0, post_grasp_lift_m=0.05)
    converge_target(arm)
    p0 = arm.tcp()[0]
    arm.run_until(lambda h: h[2] is State.GRASPED and arm.sup.phase is Phase.LIFTING)
    arm.run_until(lambda h: h[2] is State.GRASPED and "lifted" in h[3])
    assert arm.sup.phase is Phase.GRASPED
    arm.cycle(200)
    rise = arm.tcp()[0] - p0
    assert rise[2] == pytest.approx(0.05, abs=0.003) and np.linalg.norm(rise[:2]) < 0.002
    assert not np.any(arm.commands[-1])


def test_a_failed_gripper_command_is_a_fault_with_zeros_and_rearm_recovers(kin):
    arm = Arm(kin, gripper=Gripper(ok=False), resume_after_s=0.0)
    converge_target(arm)
    entry = arm.run_until(lambda h: h[2] is State.FAULT)
    assert "timed out" in entry[3] and not arm.sup.gave_up_grasping  # a FAULT, but not the missed-grasp one
    ok, message = arm.sup.rearm()
    assert ok and "re-armed" in message
    assert arm.cycle()[2] in (State.TRACKING, State.CONVERGED)


# ------------------------------------------------------------------------ robot not following


def test_a_protective_stop_gives_hold_and_the_resume_has_no_jump(kin):
    """The arm stops executing (protective stop) while joint states stay fresh: HOLD with zeros; when the
    robot resumes, the first command it executes is at most one acceleration step, then a ramp."""
    arm = Arm(kin, resume_after_s=0.0, follow_timeout_s=0.2, hold_s=0.3)
    arm.run_until(lambda h: np.abs(h[1]).max() > 0.05)
    arm.frozen = True
    entry = arm.run_until(lambda h: h[2] is State.HOLD)
    assert "does not follow" in entry[3]
    arm.cycle(400)  # 0.8 s stopped: HOLD, then probing at one acceleration step
    held = [h for h in arm.history[-400:]]
    assert all(h[2] is State.HOLD for h in held)
    step = 10.0 * DT
    assert max(np.abs(h[1]).max() for h in held) <= step * 1.0001
    arm.frozen = False  # resumed
    start = len(arm.history)
    arm.run_until(lambda h: h[2] is State.TRACKING, max_s=1.0)
    arm.cycle(200)
    cmds = arm.commands[start - 1:]
    assert np.abs(np.diff(cmds, axis=0)).max() <= step * 1.0001  # never a jump above the limit
    assert np.abs(cmds[-1]).max() > 0.05  # and motion resumed


def _held(kin, **config):
    """An arm frozen while it moved, cycled until the supervisor holds it; and the index of that first HOLD."""
    arm = Arm(kin, resume_after_s=0.0, follow_timeout_s=0.2, **config)
    arm.run_until(lambda h: np.abs(h[1]).max() > 0.05)
    arm.frozen = True
    arm.run_until(lambda h: h[2] is State.HOLD)
    return arm, len(arm.history) - 1


def test_a_held_arm_waits_hold_s_then_probes_one_step_and_resumes_after_five_executed_probes(kin):
    arm, i_hold = _held(kin, hold_s=0.3)
    arm.cycle(200)
    t_hold = arm.history[i_hold][0]
    for t, cmd, state, reason in arm.history[i_hold + 1:]:
        assert state is State.HOLD
        if t - t_hold < 0.3 - 1e-6:
            assert reason == "holding: waiting for the arm to follow again"
            assert not cmd.any()
        elif t - t_hold > 0.3 + 1e-6:
            assert reason == "probing: is the arm moving again?"
            assert np.abs(cmd).max() == pytest.approx(10.0 * DT, rel=1e-9)  # one acceleration step
    arm.frozen = False
    start = len(arm.history)
    arm.cycle(10)
    states = [h[2] for h in arm.history[start:]]
    # the first cycle still sees the frozen arm; the arm executes the probes of the first five, and the sixth
    # sees its fifth executed probe: released
    assert states[:5] == [State.HOLD] * 5 and states[5:] == [State.TRACKING] * 5
    assert {h[3] for h in arm.history[start:start + 5]} == {"probing: is the arm moving again?"}


def test_probing_starts_once_hold_s_has_passed_exactly(kin):
    first, i_hold = _held(kin)
    first.cycle(150)
    hold_s = first.history[i_hold + 150][0] - first.history[i_hold][0]  # the fake clock is deterministic
    arm, i = _held(kin, hold_s=hold_s)
    assert i == i_hold
    arm.cycle(150)
    assert arm.history[i + 149][3] == "holding: waiting for the arm to follow again"
    assert arm.history[i + 150][3] == "probing: is the arm moving again?"


def test_a_probe_for_a_zero_twist_releases_the_hold_and_tracking_goes_on(kin):
    arm, i_hold = _held(kin, hold_s=0.0)
    arm.cycle(3)
    assert [h[3] for h in arm.history[i_hold + 1:]] == ["probing: is the arm moving again?"] * 3
    arm.twist = np.zeros(6)  # nothing asked: nothing to probe with, the arm still frozen
    arm.cycle(6)
    assert [h[2] for h in arm.history[-6:]] == [State.TRACKING] * 6
    assert not np.any([h[1] for h in arm.history[-6:]])


def test_a_probe_counts_as_executed_from_half_the_command_on():
    from coupled_ds_ros.control.follow_monitor import FollowMonitor

    f = FollowMonitor()
    cmd = np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert f.executes(cmd, 0.5 * cmd) and f.executes(cmd, cmd)
    assert not f.executes(cmd, 0.49 * cmd)
    assert f.executes(cmd, 0.3 * cmd, ratio=0.3) and not f.executes(cmd, 0.29 * cmd, ratio=0.3)
    assert not f.executes(np.zeros(6), np.zeros(6))  # nothing commanded: nothing executed


def test_a_slowed_arm_still_counts_as_following(kin):
    arm = Arm(kin, resume_after_s=0.0, follow_timeout_s=0.2)
    arm.cycle(10)
    for _ in range(500):  # the speed slider at 30 %
        arm.sup.on_joint_state(arm.t, list(UR_JOINT_NAMES), arm.q.tolist(), arm.t)
        out = arm.sup.step(arm.t)
        arm.q = arm.q + 0.3 * out.command * DT
        arm.t = round(arm.t + DT, 9)
        assert out.state is not State.HOLD


# --------------------------------------------------------------------------- position mode


def test_position_interface_streams_integrated_positions_and_holds_when_stopped(kin):
    arm = Arm(kin, resume_after_s=0.0, command_interface="position")
    _, cmd, _, _ = arm.cycle()
    expected_qdot = DlsIkController(kin, DlsConfig(joint_speed_limit_rad_s=1.5)).step(Q0, TWIST, DT)
    np.testing.assert_allclose(cmd, Q0 + expected_qdot * DT, atol=1e-12)
    arm.cycle(200)
    arm.twist = None
    arm.cycle(300)
    final = arm.commands[-1]
    np.testing.assert_allclose(arm.commands[-50:], np.tile(final, (50, 1)), atol=0)  # holds one position
    np.testing.assert_allclose(final, arm.q, atol=1e-12)


# ------------------------------------------------------------------------------- workspace


def test_a_grasp_pose_outside_the_workspace_is_refused_with_the_face(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(20)
    arm.target = (np.array([0.5, 0.0, -0.05]), quat.IDENTITY)
    _, _, state, reason = arm.cycle()
    assert state is State.TARGET_OUT_OF_WORKSPACE and "table" in reason


def test_a_grasp_pose_in_the_column_over_the_base_is_refused_with_the_face(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.cycle(20)
    arm.target = (np.array([0.02, 0.0, 0.1]), quat.IDENTITY)  # faults: unreachable_at_base
    _, _, state, reason = arm.cycle()
    assert state is State.TARGET_OUT_OF_WORKSPACE and "80 mm beyond the base_column face" in reason


def test_tcp_motion_toward_the_base_axis_slows_over_the_margin_and_stops_inside_the_radius():
    ws = Workspace(base_radius_m=0.1, margin_m=0.05)
    v = np.array([-0.1, 0.05, 0.0])  # toward the axis (−x) and along it (+y)
    limited, hit = ws.limit(np.array([0.12, 0.0, 0.3]), v)  # 2 cm outside the radius: keep 2/5 of −x
    assert hit
    np.testing.assert_allclose(limited, [-0.04, 0.05, 0.0], atol=1e-12)
    inside, _ = ws.limit(np.array([0.05, 0.0, 0.3]), v)
    np.testing.assert_allclose(inside, [0.0, 0.05, 0.0], atol=1e-12)
    away, hit = ws.limit(np.array([0.05, 0.0, 0.3]), -v)  # leaving the column is never limited
    np.testing.assert_allclose(away, -v)
    assert not hit
    assert Workspace(base_radius_m=0.0).outside(np.array([0.0, 0.0, 0.3])) is None


def test_the_tcp_stops_at_the_table_plane(kin):
    p0, _ = kin.fk(Q0)
    ws = Workspace(table_z_m=p0[2] - 0.03, margin_m=0.02)
    arm = Arm(kin, resume_after_s=0.0, workspace=ws)
    arm.twist = np.array([0.02, 0.0, -0.1, 0.0, 0.0, 0.0])
    arm.cycle(2000)
    p, _ = arm.tcp()
    assert p[2] >= ws.table_z_m - 1e-4
    assert p[0] - p0[0] > 0.02  # motion along the table carried on


def test_near_a_face_the_dls_gets_the_limited_linear_part_and_the_whole_angular_part(kin):
    p0, _ = kin.fk(Q0)
    ws = Workspace(table_z_m=p0[2] - 0.03, margin_m=0.05)  # 3 cm above the table: keep 3/5 of the way down
    arm = Arm(kin, resume_after_s=0.0, workspace=ws, dls=fast_dls())
    arm.twist = np.array([0.02, 0.0, -0.1, 0.0, 0.1, 0.2])
    _, cmd, state, _ = arm.cycle()
    assert state is State.TRACKING
    expected = DlsIkController(kin, fast_dls()).step(Q0, np.array([0.02, 0.0, -0.06, 0.0, 0.1, 0.2]), DT)
    np.testing.assert_allclose(cmd, expected, rtol=0.0, atol=1e-9)


def test_a_second_source_on_an_input_is_a_fault_with_a_ramped_stop(kin):
    arm = Arm(kin, resume_after_s=0.0)
    arm.twist = 5 * TWIST
    arm.run_until(lambda h: np.abs(h[1]).max() > 0.5)
    arm.sup.source_fault = "2 publishers on /coupled_ds/twist: /ds_node, /intruder"
    _, cmd, state, reason = arm.cycle()
    assert state is State.FAULT and "/intruder" in reason
    assert 0 < np.abs(cmd).max() < np.abs(arm.commands[-2]).max()  # ramping down, not a step
    arm.cycle(300)
    assert not np.any(arm.commands[-1])
    arm.sup.source_fault = ""
    arm.run_until(lambda h: h[2] is State.TRACKING, max_s=1.0)


def test_a_node_that_checks_the_graph_commands_only_zeros_until_a_check_after_the_settle_time(kin):
    """A second ik_node started beside a running one must not move before it could have seen the first."""
    arm = Arm(kin, resume_after_s=0.0, startup_graph_wait_s=1.0)
    arm.sup.require_graph_check(arm.t)
    t_start = arm.t
    arm.sup.on_graph_check(arm.t + 0.1, "")  # a check before discovery settled does not count
    arm.run_until(lambda h: h[0] >= t_start + 1.5, max_s=2.0)
    assert not np.any(arm.commands)
    assert arm.history[-1][2] is State.WAITING_FOR_TARGET and "graph check" in arm.history[-1][3]
    arm.sup.on_graph_check(arm.t, "")
    arm.run_until(lambda h: h[2] is State.TRACKING and np.any(h[1]), max_s=0.1)


def test_the_first_graph_check_after_the_settle_time_that_sees_another_commander_is_a_fault(kin):
    arm = Arm(kin, resume_after_s=0.0, startup_graph_wait_s=1.0)
    arm.sup.require_graph_check(arm.t)
    arm.cycle(10)
    arm.sup.on_graph_check(arm.t + 1.0, "another publisher on /forward_velocity_controller/commands: /ik_node")
    arm.cycle(100)
    assert arm.history[-1][2] is State.FAULT and "/ik_node" in arm.history[-1][3]
    assert not np.any(arm.commands)
    arm.sup.on_graph_check(arm.t, "")  # the other node left (SourceGuard held the reason for clear_s)
    arm.run_until(lambda h: h[2] is State.TRACKING, max_s=0.1)


def test_a_running_node_that_sees_a_second_commander_ramps_down_to_fault(kin):
    arm = Arm(kin, resume_after_s=0.0, startup_graph_wait_s=1.0)
    arm.sup.require_graph_check(arm.t)
    arm.sup.on_graph_check(arm.t + 1.0, "")
    arm.twist = 5 * TWIST
    arm.run_until(lambda h: np.abs(h[1]).max() > 0.5, max_s=3.0)
    arm.sup.on_graph_check(arm.t, "another publisher on /forward_velocity_controller/commands: /ik_node_b")
    _, cmd, state, reason = arm.cycle()
    assert state is State.FAULT and "/ik_node_b" in reason
    assert 0 < np.abs(cmd).max() < np.abs(arm.commands[-2]).max()  # a ramp, not a step
    arm.cycle(300)
    assert not np.any(arm.commands[-1])


def test_without_gripper_feedback_the_lift_waits_for_the_fingers_to_close(kin):
    """A topic backend cannot say when the fingers have closed: the lift starts gripper_settle_s later."""
    arm = Arm(kin, gripper=Gripper(detections=[None]), resume_after_s=0.0, post_grasp_lift_m=0.05,
              gripper_settle_s=0.5)
    converge_target(arm)
    t_close = arm.run_until(lambda h: h[2] is State.GRASPING)[0]
    p0 = arm.tcp()[0]
    arm.run_until(lambda h: h[0] >= t_close + 0.45)
    assert np.linalg.norm(arm.tcp()[0] - p0) < 1e-4  # still waiting
    arm.run_until(lambda h: h[2] is State.GRASPED and "lifted" in h[3], max_s=5.0)
    assert arm.tcp()[0][2] - p0[2] == pytest.approx(0.05, abs=0.003)


# ------------------------------------------------------------------------ links off the table

#: The posture seed 32 of an earlier physics benchmark run reached before its elbow housing hit the table:
#: shoulder lift past −π, elbow folded; the elbow housing ~7 cm above the table top.
Q_FOLDED = np.array([-1.55, -3.29, 2.68, 2.31, 0.49, -3.56])


def _shoulder_down_twist(kin, q):
    """The TCP twist whose exact IK is the shoulder lift turning the upper arm further down (−0.3 rad/s)."""
    qdot = np.array([0.0, -0.3, 0.0, 0.0, 0.0, 0.0])
    return kin.jacobian(q) @ qdot


def _height_gradient(lc, q: np.ndarray) -> np.ndarray:
    """∂h/∂q of every point (n_points, 6) by central differences (m/rad): the a of the module docstring."""
    eps = 1e-6
    return np.array([(lc.heights_m(q + eps * e) - lc.heights_m(q - eps * e)) / (2 * eps) for e in np.eye(6)]).T


def _brake_floor(lc, h: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The lowest allowed downward rate of each point, m/s: −√(ā ‖a‖ max(h − clearance, 0)) (braking at ā/2)."""
    return -np.sqrt(lc.joint_accel_limit_rad_s2 * np.linalg.norm(a, axis=1) * np.maximum(h - lc.clearance_m, 0.0))


def test_link_clearance_limits_a_low_link_to_the_downward_speed_it_can_brake_from(kin):
    from coupled_ds_ros.control.link_clearance import LinkClearance

    lc = LinkClearance(kin, table_z_m=0.0, clearance_m=0.02, margin_m=0.03)
    assert lc.points == 9
    h = lc.heights_m(Q_FOLDED)
    i = int(np.argmin(h))
    assert 0.02 < h[i] < 0.05  # the elbow housing, inside the band
    a = _height_gradient(lc, Q_FOLDED)
    floor = _brake_floor(lc, h, a)[i]
    fast = np.array([0.0, -1.5, 0.0, 0.0, 0.0, 0.0])  # drives the elbow down faster than it can brake from
    assert a[i] @ fast < floor
    limited = lc.limit(Q_FOLDED, fast)
    assert lc.limited_points >= 1
    assert a[i] @ limited == pytest.approx(floor, abs=1e-6)  # exactly the braking speed, no slower
    slow = 0.5 * floor / (a[i] @ fast) * fast  # half the braking speed: untouched (a slow descent goes on)
    np.testing.assert_array_equal(lc.limit(Q_FOLDED, slow), slow)
    assert lc.limited_points == 0
    up = lc.limit(Q_FOLDED, -fast)  # lifting the upper arm is never touched
    np.testing.assert_array_equal(up, -fast)
    assert lc.limited_points == 0
    high = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])  # every link far above the table
    np.testing.assert_array_equal(lc.limit(high, fast), fast)
    # the braking budget is half the acceleration limit: a quarter of it, half the speed
    quarter = LinkClearance(kin, table_z_m=0.0, clearance_m=0.02, margin_m=0.03, joint_accel_limit_rad_s2=2.5)
    assert a[i] @ quarter.limit(Q_FOLDED, fast) == pytest.approx(0.5 * floor, abs=1e-6)


def test_a_link_braked_by_the_clearance_decelerates_within_the_acceleration_limit_and_stops_above_it(kin):
    """Integrate a link driven straight down at the joint speed limit: the command along its descent never
    changes faster than the acceleration limit, and the link comes to rest at the clearance, not below it."""
    from coupled_ds_ros.control.link_clearance import LinkClearance, LinkPoint

    lc = LinkClearance(kin, clearance_m=0.02, margin_m=0.15,
                       points=(LinkPoint("upper_arm_link", (-0.425, 0.0, 0.04), 0.06),))
    q = np.array(Q_FOLDED, dtype=float)
    q[1] += 0.15  # the elbow housing higher up: it enters the band from above
    wanted = np.array([0.0, -1.5, 0.0, 0.0, 0.0, 0.0])
    dt, prev, lowest = 0.002, None, np.inf
    for _ in range(1500):
        qdot = lc.limit(q, wanted)
        if prev is not None:
            # ā/2 along the descent; up to ā in the last step, where the discrete profile meets zero
            assert np.abs(qdot - prev).max() <= lc.joint_accel_limit_rad_s2 * dt + 1e-9
        prev = qdot
        q = q + qdot * dt
        lowest = min(lowest, float(lc.heights_m(q)[0]))
    assert lc.clearance_m - 1e-4 <= lowest <= lc.clearance_m + 2e-3


@pytest.mark.parametrize("enabled", [True, False])
def test_the_links_stop_above_the_table_while_the_tcp_is_commanded_on(kin, enabled):
    ws = Workspace(link_clearance_enabled=enabled, link_clearance_m=0.02, link_margin_m=0.03)
    arm = Arm(kin, q=Q_FOLDED, resume_after_s=0.0, workspace=ws, dls=fast_dls(), follow_timeout_s=10.0)
    from coupled_ds_ros.control.link_clearance import LinkClearance

    lc = LinkClearance(kin, 0.0, 0.02, 0.03)
    lowest = []
    for _ in range(500):  # 1 s of a twist that folds the upper arm down onto the table
        arm.twist = _shoulder_down_twist(kin, arm.q)
        arm.cycle()
        lowest.append(lc.heights_m(arm.q).min())
    if enabled:
        assert min(lowest) >= 0.02 - 1e-3  # held at the clearance (2 cm above the table top)
        assert arm.sup.clearance is not None and arm.sup.clearance.limited_points >= 1
    else:
        assert arm.sup.clearance is None
        assert min(lowest) < 0.0  # without it the elbow housing goes into the table


# ------------------------------------------------------------------ diagnostics and replacements


def test_input_ages_are_the_seconds_since_each_input_was_accepted(kin):
    arm = Arm(kin)
    sup = arm.sup
    assert sup.input_ages_s(T0) == {"joint_states": np.inf, "twist": np.inf, "target": np.inf}
    sup.on_joint_state(T0, list(UR_JOINT_NAMES), Q0.tolist(), T0)
    sup.on_twist(T0 + 0.5, FRAME, T0 + 0.5, TWIST[:3], TWIST[3:])
    p, q = arm.tcp()
    sup.on_target(T0 + 1.0, FRAME, p, q)
    assert sup.input_ages_s(T0 + 2.0) == pytest.approx({"joint_states": 2.0, "twist": 1.5, "target": 1.0})


def test_the_grasp_gate_reports_errors_tolerances_dwell_and_what_the_close_waits_for(kin):
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=0.3, grasp_position_tolerance_m=0.004,
              grasp_orientation_tolerance_rad=0.04, target_timeout_s=0.4)
    p, q = arm.tcp()
    arm.target = (p + np.array([0.002, 0.0, 0.0]), q)  # 2 mm off: within tolerance, the dwell runs
    arm.twist = np.zeros(6)
    arm.cycle(51)  # 0.1 s within tolerance
    gate = arm.sup.grasp_gate(arm.t)
    assert gate.keys() == {"position_error_m", "position_tolerance_m", "orientation_error_rad",
                           "orientation_tolerance_rad", "dwell_s", "target_at_rest", "target_speed_m_s_rad_s",
                           "target_age_s", "gripper_busy", "target_timeout_s"}
    assert gate["position_error_m"] == pytest.approx(0.002, abs=1e-4)
    assert gate["position_tolerance_m"] == 0.004 and gate["orientation_tolerance_rad"] == 0.04
    assert gate["orientation_error_rad"] == pytest.approx(0.0, abs=1e-6)
    assert gate["dwell_s"] == pytest.approx(0.1 + DT, abs=DT)
    assert gate["target_at_rest"] is True and gate["gripper_busy"] is False
    assert gate["target_speed_m_s_rad_s"] == (0.0, 0.0)
    assert gate["target_age_s"] == pytest.approx(DT)
    assert gate["target_timeout_s"] == 0.4
    arm.sup.on_target_twist(arm.t, np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 0.0]))
    gate = arm.sup.grasp_gate(arm.t)
    assert gate["target_at_rest"] is False
    assert gate["target_speed_m_s_rad_s"] == pytest.approx((0.1, 0.2))


def test_a_target_twist_that_is_not_finite_is_refused_and_counted(kin):
    sup = Arm(kin).sup
    assert sup.on_target_twist(T0, np.array([np.nan, 0, 0]), np.zeros(3)) == "non-finite"
    assert sup.on_target_twist(T0, np.zeros(3), np.array([0, np.inf, 0])) == "non-finite"
    assert sup.rejected["target_twist"] == 2
    assert sup.on_target_twist(T0, [0, 0, 1], [0, 0, 0]) is None  # lists of ints are numbers too
    assert sup.grasp_gate(T0)["target_speed_m_s_rad_s"] == (1.0, 0.0)
    assert sup.rejected["target_twist"] == 2


def test_settings_are_built_from_a_parameter_dictionary_ignoring_unknown_keys():
    config = IkConfig.from_values({"rate_hz": 250.0, "hold_s": 0.7, "not_a_setting": 1})
    assert config.rate_hz == 250.0 and config.hold_s == 0.7
    assert config.max_stop_time_s == IkConfig().max_stop_time_s
    assert IkConfig.from_values({}) == IkConfig()


def test_a_new_arm_model_restarts_the_joint_states_and_refuses_other_joints(kin):
    arm = Arm(kin, resume_after_s=0.0, command_interface="position")
    arm.cycle(20)
    sup = arm.sup
    sup.set_kinematics(ArmKinematics.from_default())
    assert not sup.joints.complete and not np.any(sup.last_qdot_model)
    out = sup.step(arm.t)  # no joint states since the change: nothing known
    assert out.state is State.STALE_INPUT and np.all(np.isnan(out.command))
    arm.cycle(5)
    assert arm.history[-1][2] is State.TRACKING
    np.testing.assert_allclose(arm.history[-1][1], arm.q, atol=0.01)  # restarted from the measured position
    other = SimpleNamespace(joint_names=("a", "b", "c", "d", "e", "f"))
    with pytest.raises(ValueError, match="differ from"):
        sup.set_kinematics(other)


def test_a_new_gripper_backend_shuts_the_old_one_down_and_takes_the_next_close(kin):
    old, new = Gripper(), Gripper()
    arm = Arm(kin, gripper=old, resume_after_s=0.0)
    old_worker = arm.sup.gripper
    arm.sup.set_gripper(new)
    assert old_worker is not arm.sup.gripper and old.calls == ["disconnect"]
    converge_target(arm)
    arm.run_until(lambda h: h[2] is State.GRASPED)
    assert old.calls == ["disconnect"] and new.calls == ["close"]
    arm.sup.shutdown()
    assert new.calls == ["close", "disconnect"]


def test_link_clearance_settings_points_and_their_checks(kin):
    from coupled_ds_ros.control.link_clearance import LinkClearance, LinkPoint

    lc = LinkClearance(kin)
    assert (lc.table_z_m, lc.clearance_m, lc.margin_m, lc.joint_accel_limit_rad_s2) == (0.0, 0.005, 0.15, 10.0)
    for margin in (0.0, -0.01):
        with pytest.raises(ValueError, match=f"^link clearance margin_m must be > 0 m, got {margin}$"):
            LinkClearance(kin, margin_m=margin)
    for accel in (0.0, -1.0):
        with pytest.raises(ValueError, match=f"^link clearance joint_accel_limit_rad_s2 must be > 0 rad/s², got {accel}$"):  # noqa: E501
            LinkClearance(kin, joint_accel_limit_rad_s2=accel)
    # a point on a link the model lacks is skipped, the ones after it are kept; integer offsets are metres too
    points = (LinkPoint("no_such_link", (0.0, 0.0, 0.0), 0.05), LinkPoint("wrist_1_link", (0, 0, 0), 0.045))
    one = LinkClearance(kin, points=points)
    assert one.points == 1
    both = LinkClearance(kin, points=(LinkPoint("wrist_1_link", (0.0, 0.0, 0.0), 0.045),))
    np.testing.assert_allclose(one.heights_m(Q0), both.heights_m(Q0))
    assert LinkClearance(kin, points=points[:1]).points == 0


def test_link_clearance_counts_the_points_it_limited_and_reports_the_lowest(kin):
    from coupled_ds_ros.control.link_clearance import LinkClearance

    lc = LinkClearance(kin, table_z_m=0.0, clearance_m=0.02, margin_m=0.03)
    high = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])
    down = [0, -1, 0, 0, 0, 0]  # integers: a list as a caller might pass it
    np.testing.assert_array_equal(lc.limit(high, down), down)
    assert lc.limited_points == 0 and lc.lowest_m == pytest.approx(lc.heights_m(high).min())
    # elbow housing and forearm both low, both driven down fast: two points limited, each to its own floor
    q = np.array([-0.95, -3.28, 3.36, 2.29, 0.57, -3.68])
    qdot = [-3, -3, 3, 0, 0, 0]
    limited = lc.limit(q, qdot)
    h = lc.heights_m(q)
    assert lc.lowest_m == pytest.approx(h.min())
    a = _height_gradient(lc, q)
    rate_before, rate_after = a @ np.asarray(qdot, float), a @ limited
    floor = _brake_floor(lc, h, a)
    low, too_fast = h < 0.05, rate_before < floor
    assert (low & too_fast).sum() >= 2 and lc.limited_points >= 2
    assert np.all(rate_after[low] >= floor[low] - 1e-6)  # every low point within its floor after both passes
    assert np.any(rate_after[low & too_fast] < -1e-3)  # slowed, not stopped: they are above the clearance
    np.testing.assert_allclose(lc.limit(q.tolist(), qdot), limited)  # a list of positions works as well


def test_a_new_arm_model_keeps_the_ik_limits_and_measures_the_tcp_with_the_new_model(kin):
    arm = Arm(kin, resume_after_s=0.0, dls=DlsConfig(joint_speed_limit_rad_s=0.7))
    arm.cycle(3)
    longer = ArmKinematics.from_default(tcp_offset_xyz_m=(0.0, 0.0, 0.25))
    arm.sup.set_kinematics(longer)
    assert arm.sup.controller.config.joint_speed_limit_rad_s == 0.7
    q = arm.q.copy()
    arm.cycle()
    np.testing.assert_allclose(arm.sup.ee_pose[0], longer.fk(q)[0], atol=1e-12)  # not the old TCP
    assert np.linalg.norm(arm.sup.ee_pose[0] - kin.fk(q)[0]) > 0.05
    arm.twist = 50 * TWIST
    arm.cycle(300)
    assert np.abs(arm.commands[-1]).max() == pytest.approx(0.7)


def test_reconfigure_applies_new_limits_follow_timeout_and_link_clearance_without_a_jump(kin):
    arm = Arm(kin, resume_after_s=0.0, workspace=Workspace(link_clearance_enabled=False))
    arm.twist = 50 * TWIST
    arm.cycle(100)
    sup = arm.sup
    before = arm.commands[-1].copy()
    assert sup.clearance is None
    ws = Workspace(link_clearance_enabled=True)
    new_dls = DlsConfig(joint_speed_limit_rad_s=1.2, joint_accel_limit_rad_s2=5.0)
    sup.reconfigure(IkConfig(**{**vars(sup.config), "follow_timeout_s": 0.7}), new_dls, ws)
    assert sup.follow.timeout_s == 0.7
    assert sup.clearance is not None and sup.clearance.points == 9
    assert sup.workspace is ws and sup.controller.config == new_dls
    arm.cycle()
    assert np.abs(arm.commands[-1]).max() == pytest.approx(1.2)  # the new speed limit at once (one factor)
    assert np.abs(arm.commands[-1] - before).max() <= 0.3 + 1e-9  # from the last command, not from rest
    arm.cycle(300)
    assert np.abs(arm.commands[-1]).max() == pytest.approx(1.2)
    same = sup.controller
    sup.reconfigure(sup.config, new_dls, ws)  # nothing changed: the limiter and the clearance stay
    assert sup.controller is same
    sup.reconfigure(sup.config, new_dls, Workspace(link_clearance_enabled=False))
    assert sup.clearance is None


def test_rearm_refuses_while_the_gripper_is_busy_and_says_where_it_came_from(kin):
    import threading

    release = threading.Event()

    class Blocking(Gripper):
        blocking = True  # runs on the worker thread; this one until the test releases it

        def close(self):
            release.wait(10.0)
            return super().close()

    arm = Arm(kin, gripper=Blocking(), resume_after_s=0.0)
    converge_target(arm)
    arm.run_until(lambda h: h[2] is State.GRASPING)
    assert arm.cycle()[2:] == (State.GRASPING, "closing the gripper")  # the close still in flight
    assert arm.sup.rearm() == (False, "gripper command still in progress; try again")
    release.set()
    import time

    for _ in range(10_000):  # the worker's result is polled by the next cycle after it is done
        if arm.cycle()[2] is State.GRASPED:
            break
        time.sleep(0.001)  # let the worker thread run (a loaded machine starved it of the GIL in a busy loop)
    assert arm.sup.state is State.GRASPED
    ok, message = arm.sup.rearm()
    assert ok and message == "re-armed from GRASPED: gripper opening, tracking resumes"
    assert arm.sup.phase is None


def test_rearm_restarts_the_count_of_missed_grasps(kin):
    gripper = Gripper(detections=[False, False, False, False])
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, max_grasp_attempts=2, missed_grasp_backoff_m=0.01)
    converge_target(arm)
    arm.run_until(lambda h: "missed grasp 1/2" in h[3])
    assert arm.sup.grasp_attempts == 1
    ok, _ = arm.sup.rearm()
    assert ok and arm.sup.grasp_attempts == 0 and arm.sup.missed_grasps == 1
    converge_target(arm)
    arm.run_until(lambda h: "missed grasp 1/2" in h[3])  # the first of two attempts again, not a fault


def test_a_failed_open_on_rearm_is_reported(kin):
    class NoOpen(Gripper):
        def open(self):
            return SimpleNamespace(ok=False, message="gripper open: publishing failed", object_detected=None)

    arm = Arm(kin, gripper=NoOpen(), resume_after_s=0.0)
    assert arm.sup.rearm() == (False, "re-arm failed: gripper open: publishing failed (call ~/rearm to retry)")
    assert arm.cycle()[2] is State.FAULT


# ------------------------------------------------------------------ grasp phases, targets, workspace faces


def test_the_lift_rises_at_the_lift_speed_and_reports_grasped_while_it_lifts(kin):
    arm = Arm(kin, resume_after_s=0.0, post_grasp_lift_m=0.05, lift_speed_m_s=0.04, dls=fast_dls())
    converge_target(arm)
    arm.run_until(lambda h: h[2] is State.GRASPED and "lifting" in h[3])
    arm.cycle(50)  # past the acceleration ramp
    z0, t0 = arm.tcp()[0][2], arm.t
    states = {arm.cycle()[2] for _ in range(100)}
    assert states == {State.GRASPED}
    assert (arm.tcp()[0][2] - z0) / (arm.t - t0) == pytest.approx(0.04, rel=0.02)


def test_the_back_off_moves_at_the_back_off_speed_and_reports_tracking(kin):
    gripper = Gripper(detections=[False])
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, missed_grasp_backoff_m=0.05, backoff_speed_m_s=0.04,
              dls=fast_dls())
    converge_target(arm)
    arm.run_until(lambda h: "missed grasp 1/3" in h[3])
    arm.cycle(60)  # opening done, past the acceleration ramp
    p0, t0 = arm.tcp()[0], arm.t
    states = {arm.cycle()[2] for _ in range(100)}
    assert states == {State.TRACKING}
    assert np.linalg.norm(arm.tcp()[0] - p0) / (arm.t - t0) == pytest.approx(0.04, rel=0.02)


def test_a_target_twist_exactly_at_the_limits_counts_as_at_rest(kin):
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=0.0, grasp_max_target_speed_m_s=0.25,
              grasp_max_target_angular_speed_rad_s=0.5)
    converge_target(arm)
    arm.sup.on_target_twist(arm.t, np.array([0.25, 0.0, 0.0]), np.array([0.0, 0.0, 0.5]))  # exact in binary
    assert arm.cycle()[2] is State.GRASPING  # the close is requested
    arm = Arm(kin, resume_after_s=0.0, grasp_dwell_s=0.0, grasp_max_target_speed_m_s=0.25,
              grasp_max_target_angular_speed_rad_s=0.5)
    converge_target(arm)
    arm.sup.on_target_twist(arm.t, np.array([0.25, 0.0, 0.0]), np.array([0.0, 0.0, 0.5000001]))
    assert arm.cycle()[2] is State.TRACKING


def test_a_target_in_another_frame_or_not_a_pose_is_refused_with_the_reason_and_counted(kin):
    sup = Arm(kin).sup
    p, q = kin.fk(Q0)
    assert sup.on_target(T0, "map", p, q) == "in frame 'map', expected 'base_link'"
    assert sup.on_target(T0, FRAME, p, np.zeros(4)) == "zero_quaternion"
    assert sup.rejected["target"] == 2
    assert sup.input_ages_s(T0)["target"] == np.inf
    assert sup.on_target(T0, FRAME, p, q) is None and sup.rejected["target"] == 2


def test_a_grasp_pose_beyond_a_face_is_refused_with_the_face_and_the_distance_in_mm():
    ws = Workspace()
    assert ws.outside(np.array([0.5, 0.0, -0.7])) == "700 mm beyond the table face"
    assert ws.outside(np.array([0.5, 0.0, 0.0])) is None  # on the table plane: still inside
    assert ws.outside(np.array([0.9, 0.0, 0.3])) is None  # on the x_max face
    assert ws.outside(np.array([0.5, 0.0, -0.7])) == Workspace(margin_m=0.2).outside(np.array([0.5, 0.0, -0.7]))
    assert Workspace(enabled=False).outside(np.array([0.5, 0.0, -0.7])) is None


def test_link_heights_are_above_the_table_plane_and_integer_joint_positions_work(kin):
    from coupled_ds_ros.control.link_clearance import LinkClearance, LinkPoint

    fresh = LinkClearance(kin)
    assert fresh.limited_points == 0 and fresh.lowest_m == np.inf  # before the first call
    q_int = [-1, -3, 3, 2, 0, -4]
    on_floor = LinkClearance(kin, table_z_m=0.0, clearance_m=0.02, margin_m=0.03)
    raised = LinkClearance(kin, table_z_m=0.12, clearance_m=0.02, margin_m=0.03)
    np.testing.assert_allclose(raised.heights_m(q_int), on_floor.heights_m(np.array(q_int, float)) - 0.12)
    down = [0.0, -3.0, 0.0, 0.0, 0.0, 0.0]
    limited = raised.limit(q_int, down)
    assert raised.limited_points >= 1
    np.testing.assert_allclose(limited, raised.limit(np.array(q_int, float), down))
    # one point only, and it is low: its downward motion is limited
    elbow = LinkClearance(kin, clearance_m=0.02, margin_m=0.03,
                          points=(LinkPoint("upper_arm_link", (-0.425, 0.0, 0.04), 0.06),))
    assert elbow.points == 1 and elbow.heights_m(Q_FOLDED)[0] < 0.05
    assert not np.allclose(elbow.limit(Q_FOLDED, down), down) and elbow.limited_points == 1


def test_every_phase_says_what_it_is_doing(kin):
    arm = Arm(kin, gripper=Gripper(detections=[None]), resume_after_s=0.0, post_grasp_lift_m=0.02,
              gripper_settle_s=0.1)
    converge_target(arm)
    entry = arm.run_until(lambda h: h[2] is State.GRASPING)
    assert entry[3] == "closing the gripper"
    assert arm.cycle()[3] == "waiting for the fingers to close (no feedback from the gripper)"
    entry = arm.run_until(lambda h: "lifted" in h[3])
    assert entry[3] == "grasped and lifted 20 mm"
    gripper = Gripper(detections=[False])
    arm = Arm(kin, gripper=gripper, resume_after_s=0.0, missed_grasp_backoff_m=0.03)
    converge_target(arm)
    assert arm.run_until(lambda h: "missed" in h[3])[3] == "missed grasp 1/3: opening, then backing off"
    assert arm.run_until(lambda h: "backed off" in h[3])[3] == "backed off 30 mm: approaching again"


# ------------------------------------------------------------------ the one input policy (control/inputs.py)


def test_twist_checks_refuse_non_finite_and_absurd_twists_and_accept_the_limits():
    from coupled_ds_ros.control.inputs import check_twist

    assert check_twist(np.array([np.nan, 0, 0, 0, 0, 0.0]), 3.0, 8.0) == "non-finite"
    assert check_twist(np.array([0, 0, 0, 0, 0, np.inf]), 3.0, 8.0) == "non-finite"
    assert check_twist(np.array([3.0, 0, 0, 0, 0, 8.0]), 3.0, 8.0) is None  # at the limits
    assert check_twist(np.array([0, 3.5, 0, 0, 0, 0.0]), 3.0, 8.0) == (
        "absurd (3.5 m/s, 0 rad/s; limits 3 m/s, 8 rad/s)")
    assert check_twist(np.array([0, 0, 0, 0, 8.5, 0.0]), 3.0, 8.0) == (
        "absurd (0 m/s, 8.5 rad/s; limits 3 m/s, 8 rad/s)")
    assert check_twist(np.array([1.2, 1.6, 0, 0, 6.0, 8.0]), 3.0, 8.0) == (  # norms: 2 m/s, 10 rad/s
        "absurd (2 m/s, 10 rad/s; limits 3 m/s, 8 rad/s)")


def test_frame_and_stamp_checks_phrase_the_reason():
    from coupled_ds_ros.control.inputs import check_frame, check_stamp

    assert check_frame("base_link", "base_link") is None
    assert check_frame("", "base_link") == "no frame_id (expected 'base_link')"
    assert check_frame("map", "base_link") == "in frame 'map', expected 'base_link'"
    assert check_stamp(100.0, 100.2, 0.5) is None
    assert check_stamp(0.0, 100.0, 0.5) == "unstamped (header stamp 0)"
    assert check_stamp(0.0, 100.0, 0.5, allow_unstamped=True) is None
    assert check_stamp(101.0, 100.0, 0.5) == "stamp 1.000 s in the future (limit 0.5 s)"
    assert check_stamp(98.75, 100.0, 0.5) == "stamp 1.250 s old (limit 0.5 s)"


def test_an_input_is_fresh_up_to_and_including_its_timeout():
    from coupled_ds_ros.control.inputs import is_fresh

    assert not is_fresh(None, 0.0, 1.0)
    assert is_fresh(10.0, 10.5, 0.5) and is_fresh(10.0, 10.5 + 5e-10, 0.5)  # within a nanosecond of it
    assert not is_fresh(10.0, 10.5 + 2e-9, 0.5)
    assert is_fresh(10.0, 9.0, 0.5)  # received "later" than now: a clock that went back is not stale


def test_pose_checks_use_the_package_tolerance_and_normalise():
    from coupled_ds_ros.control.inputs import QUAT_NORM_TOLERANCE, check_pose

    assert QUAT_NORM_TOLERANCE == 0.05
    ok = check_pose(np.array([0.1, 0.2, 0.3]), np.array([1.04, 0.0, 0.0, 0.0]))
    assert ok.ok and np.allclose(ok.q, [1.0, 0.0, 0.0, 0.0])
    assert not check_pose(np.array([0.1, 0.2, 0.3]), np.array([1.06, 0.0, 0.0, 0.0])).ok
    assert check_pose(np.array([0.1, 0.2, 0.3]), np.array([1.06, 0.0, 0.0, 0.0]), unit_tolerance=0.1).ok


def test_the_follow_monitor_judges_the_filtered_ratio_only_for_commands_worth_judging():
    from coupled_ds_ros.control.follow_monitor import FollowMonitor

    f = FollowMonitor(timeout_s=0.1, min_command_rad_s=0.05, stalled_ratio=0.1, filter_s=0.0)
    cmd = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert (f.timeout_s, f.min_command_rad_s, f.stalled_ratio, f.filter_s) == (0.1, 0.05, 0.1, 0.0)
    assert f.update(0.0, cmd, 0.5 * cmd) and f.ratio == pytest.approx(0.5)
    assert f.update(0.01, cmd, np.zeros(6)) and f.ratio == 0.0  # stalled since 0.01 (no filter: at once)
    assert f.update(0.1, cmd, 0.09 * cmd)  # still stalled, 0.09 s
    assert not f.update(0.11, cmd, 0.09 * cmd)  # 0.1 s: not following
    assert f.update(0.12, cmd, 0.1 * cmd)  # at the ratio: following again
    assert f.update(0.2, 0.04 * cmd / 0.2, np.zeros(6)) and f.ratio == 1.0  # below min_command: not judged
    f.reset()
    assert f.ratio == 1.0
    slow = FollowMonitor()
    assert (slow.timeout_s, slow.min_command_rad_s, slow.stalled_ratio, slow.filter_s) == (0.3, 0.05, 0.1, 0.03)


def test_the_follow_monitor_judges_a_command_exactly_at_the_minimum():
    from coupled_ds_ros.control.follow_monitor import FollowMonitor

    f = FollowMonitor(timeout_s=0.25, min_command_rad_s=0.25, stalled_ratio=0.5, filter_s=0.0)
    cmd = np.array([0.0, -0.25, 0.0, 0.0, 0.0, 0.0])
    assert f.update(0.0, cmd, np.zeros(6)) and f.ratio == 0.0  # judged: stalled since 0.0
    assert not f.update(0.25, cmd, np.zeros(6))  # stalled for the timeout: not following


def test_the_follow_monitor_low_passes_command_and_measurement_alike():
    from coupled_ds_ros.control.follow_monitor import FollowMonitor

    f = FollowMonitor(filter_s=0.03)
    cmd = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    f.update(0.0, cmd, cmd)
    f.update(0.03, np.zeros(6), np.zeros(6))  # one time constant: 1 − 1/e of the way to zero
    assert f._cmd[0] == pytest.approx(0.2 / np.e) and f._meas[0] == pytest.approx(0.2 / np.e)
    assert f.ratio == pytest.approx(1.0)
    f.update(0.03, cmd, cmd)  # no time passed: no change
    assert f._cmd[0] == pytest.approx(0.2 / np.e)
    g = FollowMonitor()
    g.update(0.0, np.array([np.nan, 0, 0, 0, 0, 0.0]), np.zeros(6))
    assert g.ratio == 1.0  # a non-finite command is not judged


def test_the_workspace_guard_scales_the_outward_velocity_over_the_margin_only():
    ws = Workspace(margin_m=0.05)
    v = np.array([0.0, 0.0, -0.1])
    p = np.array([0.5, 0.0, 0.02])  # 2 cm above the table: keep 2/5 of the downward part
    limited, hit = ws.limit(p, v)
    np.testing.assert_allclose(limited, [0.0, 0.0, -0.04], atol=1e-12)
    assert hit
    free, hit = ws.limit(np.array([0.5, 0.0, 0.05]), v)  # at the margin: untouched
    np.testing.assert_array_equal(free, v)
    assert not hit
    past, hit = ws.limit(np.array([0.5, 0.0, -0.01]), np.array([0.1, 0.0, -0.1]))  # past the face: zero out
    np.testing.assert_allclose(past, [0.1, 0.0, 0.0], atol=1e-12)
    assert hit
    v_int = [0, 0, -1]  # integers in: floats out
    assert ws.limit(p, v_int)[0][2] == pytest.approx(-0.4)
    off = Workspace(enabled=False)
    same, hit = off.limit(p, v)
    assert same is v and not hit


def test_the_workspace_guard_slows_only_the_motion_out_through_the_x_min_face():
    ws = Workspace(x_min_m=-0.5, margin_m=0.25)
    p = np.array([-0.375, 0.0, 0.5])  # halfway into the margin of x_min, far from every other face
    out, hit = ws.limit(p, np.array([-0.2, 0.1, 0.05]))
    np.testing.assert_allclose(out, [-0.1, 0.1, 0.05], rtol=0.0, atol=1e-15)  # half the outward x part kept
    assert hit is True
    along, hit = ws.limit(p, np.array([0.0, 0.1, 0.0]))  # along the face: nothing to limit
    np.testing.assert_array_equal(along, [0.0, 0.1, 0.0])
    assert hit is False
    away, hit = ws.limit(p, np.array([0.2, 0.0, -0.1]))
    np.testing.assert_array_equal(away, [0.2, 0.0, -0.1])
    assert hit is False


def test_the_workspace_guard_checks_every_face_past_a_far_or_unthreatened_one():
    near_x_max = Workspace(x_max_m=0.5, margin_m=0.25)  # x_min, the first face, is far
    out, hit = near_x_max.limit(np.array([0.375, 0.0, 0.5]), np.array([0.2, 0.0, 0.0]))
    np.testing.assert_allclose(out, [0.1, 0.0, 0.0], rtol=0.0, atol=1e-15)
    assert hit is True
    corner = Workspace(x_min_m=-0.5, y_min_m=-0.5, margin_m=0.25)  # leaving x_min, heading out through y_min
    out, hit = corner.limit(np.array([-0.375, -0.375, 0.5]), np.array([0.2, -0.2, 0.0]))
    np.testing.assert_allclose(out, [0.2, -0.1, 0.0], rtol=0.0, atol=1e-15)
    assert hit is True


def test_a_point_beyond_the_x_faces_is_named_by_its_face():
    assert Workspace(x_min_m=-0.5).outside(np.array([-0.625, 0.0, 0.5])) == "125 mm beyond the x_min face"
    assert Workspace(x_max_m=0.5).outside(np.array([0.625, 0.0, 0.5])) == "125 mm beyond the x_max face"


def test_bad_workspaces_are_refused_naming_the_problem():
    with pytest.raises(ValueError, match=r"^empty workspace box \(x: min 0.5 m ≥ max 0.5 m\)$"):
        Workspace(x_min_m=0.5, x_max_m=0.5)
    with pytest.raises(ValueError, match=r"^empty workspace box \(z: min 1.2 m ≥ max 1.2 m\)$"):
        Workspace(table_z_m=1.2, z_max_m=1.2)
    with pytest.raises(ValueError, match=r"^margin_m = 0.0: must be > 0 m$"):
        Workspace(margin_m=0.0)
    with pytest.raises(ValueError, match=r"^reach_m = -1.0, link_margin_m = 0.0: must be > 0 m$"):
        Workspace(reach_m=-1.0, link_margin_m=0.0, base_radius_m=0.0)
    with pytest.raises(ValueError, match=r"base_radius_m must be in \[0, reach_m\), got 1.0 m"):
        Workspace(base_radius_m=1.0)
    assert Workspace(base_radius_m=0.0).outside(np.array([0.0, 0.0, 0.5])) is None


def test_a_command_never_exceeds_the_joint_speed_limit_even_after_one_above_it(kin):
    """The acceleration step continues from the previous command: one above the limit (a correction after the
    DLS, a restart from measured velocities) must not carry over into what is sent."""
    arm = Arm(kin, resume_after_s=0.0, dls=DlsConfig(joint_speed_limit_rad_s=1.5, joint_accel_limit_rad_s2=10.0))
    arm.cycle(5)
    arm.twist = kin.jacobian(arm.q) @ np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0])  # wrist 1 at its limit
    arm.sup.controller.qdot_prev_rad_s = np.array([0.0, 0.0, 0.0, 1.6, 0.0, 0.0])  # above it
    for _ in range(20):
        arm.cycle()
        assert float(np.abs(arm.history[-1][1]).max()) <= 1.5 + 1e-9


def test_without_link_clearance_the_acceleration_limit_goes_on_from_the_speed_limited_command(kin):
    arm = Arm(kin, resume_after_s=0.0, workspace=Workspace(link_clearance_enabled=False),
              dls=DlsConfig(joint_speed_limit_rad_s=1.5, joint_accel_limit_rad_s2=10.0))
    assert arm.sup.clearance is None
    arm.cycle(5)
    arm.twist = kin.jacobian(arm.q) @ np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0])  # wrist 1 at its limit
    arm.sup.controller.qdot_prev_rad_s = np.array([0.0, 0.0, 0.0, 1.6, 0.0, 0.0])  # above it
    arm.cycle()
    assert arm.sup.last_qdot_model[3] == pytest.approx(1.5, abs=1e-9)  # sent: scaled to the limit
    arm.twist = np.zeros(6)
    arm.cycle()
    assert arm.sup.last_qdot_model[3] == pytest.approx(1.5 - 10.0 * DT, abs=1e-6)  # one step down from 1.5


def test_under_link_clearance_the_acceleration_limit_goes_on_from_the_command_sent(kin):
    ws = Workspace(link_clearance_enabled=True, link_clearance_m=0.02, link_margin_m=0.03)
    arm = Arm(kin, q=Q_FOLDED, resume_after_s=0.0, workspace=ws, follow_timeout_s=10.0,
              dls=DlsConfig(joint_speed_limit_rad_s=1.5, joint_accel_limit_rad_s2=10.0))
    limited = 0
    for _ in range(150):
        arm.twist = _shoulder_down_twist(kin, arm.q)
        arm.cycle()
        limited += arm.sup.clearance.limited_points > 0
    assert limited > 10
    assert np.abs(np.diff(arm.commands, axis=0)).max() <= 10.0 * DT + 1e-9
    sent = arm.sup.last_qdot_model.copy()  # the clearance cut the shoulder's −0.3 rad/s to about −0.02
    arm.twist = -_shoulder_down_twist(kin, arm.q)  # lift
    arm.cycle()
    # the acceleration step starts from what was sent, not from the DLS's −0.3 rad/s: a whole step up at once
    assert arm.sup.last_qdot_model[1] - sent[1] > 0.9 * 10.0 * DT


def _clearance_by_the_docstring(lc, q, qdot):
    """LinkClearance.limit as its module docstring has it, on finite-difference height rates: for each point
    below clearance + margin moving down, the smallest change of q̇ that keeps its downward rate within
    −√(ā ‖a‖ (h − clearance)); two passes over the points."""
    h = lc.heights_m(q)
    rates = _height_gradient(lc, q)
    floors = _brake_floor(lc, h, rates)
    rows = []
    for i in np.flatnonzero(h < lc.clearance_m + lc.margin_m):
        a = rates[i]
        if a @ qdot < 0.0:
            rows.append((a, floors[i]))
    out = np.array(qdot, dtype=float)
    for _ in range(2):
        for a, floor in rows:
            if floor - a @ out > 0.0:
                out = out + (floor - a @ out) / (a @ a) * a
    return out


@pytest.mark.parametrize("q, qdot, at_least", [
    ([0.574, -1.685, 0.212, -0.641, 1.765, -2.495], [-0.632, -1.614, -0.679, 1.59, -1.056, -1.868], 1),
    ([-0.199, -1.501, -2.19, 0.269, 2.687, 1.797], [0.207, 1.799, -2.436, -2.363, -0.671, -0.402], 2),
    # the upper arm neither rises nor falls (shoulder still): it is not held level by the others' corrections
    ([-0.085, -1.447, -2.033, -1.992, -2.742, 0.127], [0.0, 0.0, -2.213, -0.325, -1.231, -0.4], 2),
])  # fmt: skip
def test_link_clearance_makes_two_passes_over_the_points_moving_down_only(kin, q, qdot, at_least):
    from coupled_ds_ros.control.link_clearance import LinkClearance

    # every point within 1 m is low, and brakes at 0.05 rad/s²: most of those moving down are limited
    lc = LinkClearance(kin, table_z_m=0.0, clearance_m=0.0, margin_m=1.0, joint_accel_limit_rad_s2=0.1,
                       self_points=())  # the table points alone (test_self_clearance.py has the self pairs)
    q, qdot = np.array(q), np.array(qdot)
    limited = lc.limit(q, qdot)
    assert lc.limited_points >= at_least
    np.testing.assert_allclose(limited, _clearance_by_the_docstring(lc, q, qdot), rtol=0.0, atol=1e-6)


def test_the_lowest_housing_is_reported_with_its_link(kin):
    from coupled_ds_ros.control.link_clearance import LinkClearance

    lc = LinkClearance(kin)
    h = lc.heights_m(Q_FOLDED)
    height, link = lc.lowest(Q_FOLDED)
    assert height == pytest.approx(h.min()) and link == lc.link_names[int(np.argmin(h))] == "upper_arm_link"


# ------------------------------------------------------------------ phase bounds and what the phases report


def test_without_gripper_feedback_the_lift_starts_at_exactly_the_settle_time(kin):
    arm = Arm(kin, gripper=Gripper(detections=[None]), resume_after_s=0.0, post_grasp_lift_m=0.05,
              gripper_settle_s=0.5)  # exact in binary: the cycle 250 periods on is at exactly t_close + 0.5
    converge_target(arm)
    t_close = arm.run_until(lambda h: h[2] is State.GRASPING)[0]
    at = arm.run_until(lambda h: h[0] >= t_close + 0.5 - DT / 2)
    assert at[0] == t_close + 0.5
    assert arm.history[-2][3] == "waiting for the fingers to close (no feedback from the gripper)"
    assert at[2] is State.GRASPED and at[3] == "closed; lifting" and arm.sup.phase is Phase.LIFTING


def test_a_zero_back_off_approaches_again_at_once_without_moving_back(kin):
    arm = Arm(kin, gripper=Gripper(detections=[False]), resume_after_s=0.0, missed_grasp_backoff_m=0.0)
    converge_target(arm)
    arm.run_until(lambda h: h[2] is State.GRASPING)
    assert arm.sup.phase is Phase.BACKING_OFF  # the open was answered at once
    _, command, state, reason = arm.cycle()
    assert (state, reason) == (State.TRACKING, "backed off 0 mm: approaching again") and arm.sup.phase is None
    assert not np.any(command)


def _jump_in_phase(kin, arm, phase):
    """Into ``phase``; after its first cycle (its start position) the arm is found turned 3 rad about the base
    half a second later (within what the joint-state check allows). Returns (that cycle, the TCP's travel, m)."""
    converge_target(arm)
    arm.run_until(lambda h: arm.sup.phase is phase)
    q_start = arm.q.copy()
    arm.cycle()
    arm.t = round(arm.t + 0.5, 9)
    arm.q = q_start + np.array([3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    travel = float(np.linalg.norm(kin.fk(arm.q)[0] - kin.fk(q_start)[0]))
    return arm.cycle(), travel


def test_the_lift_and_the_back_off_report_the_distance_travelled_in_mm(kin):
    lift = Arm(kin, resume_after_s=0.0, post_grasp_lift_m=0.02)
    entry, travel = _jump_in_phase(kin, lift, Phase.LIFTING)
    assert travel > 1.0  # a metre or more: a reading off by 0.1 % shows in the millimetres
    assert entry[2] is State.GRASPED and entry[3] == f"grasped and lifted {travel * 1000:.0f} mm"
    back = Arm(kin, gripper=Gripper(detections=[False]), resume_after_s=0.0, missed_grasp_backoff_m=0.03)
    entry, travel = _jump_in_phase(kin, back, Phase.BACKING_OFF)
    assert entry[2] is State.TRACKING and entry[3] == f"backed off {travel * 1000:.0f} mm: approaching again"


def test_the_back_off_keeps_the_direction_it_started_in_when_the_tcp_turns(kin):
    arm = Arm(kin, gripper=Gripper(detections=[False]), resume_after_s=0.0, missed_grasp_backoff_m=0.5,
              dls=fast_dls())
    converge_target(arm)
    arm.run_until(lambda h: arm.sup.phase is Phase.BACKING_OFF)
    start = quat.rotate(arm.tcp()[1], np.array([0.0, 0.0, 1.0]))  # the approach axis when the back-off starts
    arm.cycle()
    arm.t = round(arm.t + 0.1, 9)
    arm.q = arm.q + np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.0])  # wrist 2 turned (pushed): the TCP axis tilts 0.3 rad
    now = quat.rotate(arm.tcp()[1], np.array([0.0, 0.0, 1.0]))
    assert float(start @ now) < math.cos(0.25)
    for _ in range(10):
        q = arm.q.copy()
        _, command, state, _ = arm.cycle()
    assert state is State.TRACKING and arm.sup.phase is Phase.BACKING_OFF
    v = kin.fk_and_jacobian(q)[2][:3] @ command  # the TCP velocity the command gives
    assert _angle(v, -start) < 0.02  # back along the approach it started from, not the turned one


def _angle(a, b):
    return math.acos(max(-1.0, min(1.0, float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b)))))


def test_a_new_arm_model_while_holding_a_grasp_publishes_nothing_until_its_joint_states_come(kin):
    arm = Arm(kin, resume_after_s=0.0, command_interface="position")
    converge_target(arm)
    arm.run_until(lambda h: h[2] is State.GRASPED)
    arm.cycle(5)
    arm.sup.set_kinematics(kin)
    out = arm.sup.step(arm.t)  # held (GRASPED), but nothing known of the joints under the new model
    assert out.state is State.GRASPED and np.all(np.isnan(out.command))
    arm.cycle(3)
    assert arm.history[-1][2] is State.GRASPED
    np.testing.assert_allclose(arm.history[-1][1], arm.q, atol=1e-12)  # holds where the arm is


def test_the_lowest_housing_is_found_among_all_points_reaching_down_it_is_wrist_3(kin):
    from coupled_ds_ros.control.link_clearance import LinkClearance

    lc = LinkClearance(kin)
    reach_down = np.array([0.0, -1.2, 1.64, -1.67, -1.57, 0.0])  # the tool down, the TCP 12 cm above the table
    h = lc.heights_m(reach_down)
    height, link = lc.lowest(reach_down)
    assert link == "wrist_3_link" and height == h.min()
    assert all(height < hi for hi, name in zip(h, lc.link_names, strict=True) if name != "wrist_3_link")


#: a box with its reach and base column out of the way: only the six planes matter
_BOX_ONLY = Workspace(reach_m=5.0, base_radius_m=0.0)


@pytest.mark.parametrize(("p", "face"), [
    ((-0.95, 0.0, 0.6), "x_min"), ((0.95, 0.0, 0.6), "x_max"), ((0.0, -0.95, 0.6), "y_min"),
    ((0.0, 0.95, 0.6), "y_max"), ((0.0, 0.0, -0.05), "table"), ((0.0, 0.0, 1.25), "z_max")])
def test_a_point_50_mm_beyond_a_box_face_is_named_by_that_face(p, face):
    assert _BOX_ONLY.outside(np.array(p)) == f"50 mm beyond the {face} face"


@pytest.mark.parametrize(("p", "normal"), [
    ((-0.875, 0.0, 0.6), (-1.0, 0.0, 0.0)), ((0.875, 0.0, 0.6), (1.0, 0.0, 0.0)),
    ((0.0, -0.875, 0.6), (0.0, -1.0, 0.0)), ((0.0, 0.875, 0.6), (0.0, 1.0, 0.0)),
    ((0.0, 0.0, 0.025), (0.0, 0.0, -1.0)), ((0.0, 0.0, 1.175), (0.0, 0.0, 1.0))])
def test_halfway_into_a_box_face_margin_half_the_speed_out_through_it_is_kept(p, normal):
    out, hit = _BOX_ONLY.limit(np.array(p), np.array(normal))  # margin 0.05 m, the point 0.025 m inside
    np.testing.assert_allclose(out, 0.5 * np.array(normal), rtol=0.0, atol=1e-12)
    assert hit is True


def test_the_reach_face_is_named_and_slows_the_radial_motion_away_from_the_shoulder():
    ws = Workspace(reach_m=0.5, base_radius_m=0.0)  # shoulder at z = 0.1625 m
    assert ws.outside(np.array([0.6, 0.0, 0.1625])) == "100 mm beyond the reach face"
    assert ws.outside(np.array([0.45, 0.0, 0.1625])) is None
    out, hit = ws.limit(np.array([0.475, 0.0, 0.1625]), np.array([1.0, 0.0, 0.0]))  # 25 mm inside: keep half
    np.testing.assert_allclose(out, [0.5, 0.0, 0.0], rtol=0.0, atol=1e-12)
    assert hit is True
    out, _ = ws.limit(np.array([0.0, 0.3, 0.1625 + 0.4]), np.array([0.0, 0.6, 0.8]))  # on the sphere: radial part 0
    np.testing.assert_allclose(out, [0.0, 0.0, 0.0], rtol=0.0, atol=1e-12)


def test_the_reach_face_has_no_direction_within_1e_9_m_of_the_shoulder():
    ws = Workspace(reach_m=0.01, base_radius_m=0.0)  # the shoulder point is within the margin of the sphere
    out, hit = ws.limit(np.array([1e-9, 0.0, 0.1625]), np.array([1.0, 0.0, 0.0]))  # r = 1e-9 exactly: no face
    np.testing.assert_array_equal(out, [1.0, 0.0, 0.0])
    assert hit is False
    out, hit = ws.limit(np.array([2e-9, 0.0, 0.1625]), np.array([1.0, 0.0, 0.0]))  # just past it: slowed
    assert out[0] == pytest.approx(0.2) and hit is True


def test_the_base_column_is_measured_from_the_z_axis_and_named():
    ws = Workspace()  # base_radius_m 0.1
    assert ws.outside(np.array([0.0, 0.2, 0.5])) is None
    assert ws.outside(np.array([0.0, 0.02, 0.5])) == "80 mm beyond the base_column face"
    assert ws.outside(np.array([0.0, 0.0, 0.5])) == "100 mm beyond the base_column face"  # on the axis itself


def test_near_the_base_column_only_the_motion_towards_the_axis_is_slowed():
    ws = Workspace()  # base_radius_m 0.1, margin 0.05
    out, hit = ws.limit(np.array([0.0, 0.12, 0.5]), np.array([0.0, -1.0, 0.0]))  # 20 mm out: keep 2/5
    np.testing.assert_allclose(out, [0.0, -0.4, 0.0], rtol=0.0, atol=1e-12)
    assert hit is True
    out, hit = ws.limit(np.array([0.0, 0.12, 0.5]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(out, [0.0, 1.0, 0.0])
    assert hit is False


def test_on_the_base_axis_the_column_pushes_out_along_plus_x():
    ws = Workspace()
    for p in ([0.0, 0.0, 0.5], [0.0, 1e-9, 0.5]):  # within 1e-9 m of the axis: the normal is (-1, 0, 0)
        out, hit = ws.limit(np.array(p), np.array([-1.0, 0.3, 0.2]))
        np.testing.assert_allclose(out, [0.0, 0.3, 0.2], rtol=0.0, atol=1e-12)
        assert hit is True
        out, hit = ws.limit(np.array(p), np.array([0.0, -1.0, 0.0]))
        np.testing.assert_array_equal(out, [0.0, -1.0, 0.0])
        assert hit is False


def test_a_zero_base_radius_turns_the_column_off_even_next_to_the_axis():
    out, hit = Workspace(base_radius_m=0.0).limit(np.array([0.02, 0.0, 0.5]), np.array([-1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(out, [-1.0, 0.0, 0.0])
    assert hit is False


def test_every_rejected_joint_state_is_counted_once(kin):
    sup = Arm(kin).sup
    names = list(UR_JOINT_NAMES)
    for _ in range(3):
        assert sup.on_joint_state(T0, [*names, names[0]], [*Q0.tolist(), 0.0], T0) is not None  # duplicate
    assert sup.rejected["joint_states"] == 3


def test_resume_ends_the_stop_and_forgets_the_target_twist(kin):
    sup = Arm(kin).sup
    assert sup.on_target_twist(T0, [0.0, 0.3, 0.0], [0.0, 0.0, 0.4]) is None
    assert sup.grasp_gate(T0)["target_speed_m_s_rad_s"] == pytest.approx((0.3, 0.4))
    sup.begin_stop()
    assert sup.stopping is True
    sup.resume()
    assert sup.stopping is False
    gate = sup.grasp_gate(T0)
    assert gate["target_speed_m_s_rad_s"] == (0.0, 0.0)
    assert gate["target_at_rest"] is True  # no target twist since: at rest


def test_in_position_mode_a_hold_commands_the_measured_position(kin):
    arm = Arm(kin, resume_after_s=0.0, follow_timeout_s=0.2, hold_s=0.3, command_interface="position")
    arm.run_until(lambda h: np.abs(h[1] - Q0).max() > 0.01)
    arm.frozen = True
    _, cmd, state, reason = arm.run_until(lambda h: h[2] is State.HOLD)
    assert "does not follow" in reason
    np.testing.assert_array_equal(cmd, arm.q)  # restarted from where the arm is, not where it was sent
    _, cmd, state, _ = arm.cycle()
    assert state is State.HOLD
    np.testing.assert_array_equal(cmd, arm.q)


def test_link_heights_are_above_the_base_frame_table_when_the_urdf_mounts_the_arm_on_a_pedestal(kin, tmp_path):
    from coupled_ds_ros.control.link_clearance import LinkClearance
    from coupled_ds_ros.paths import urdf_file

    text = urdf_file("ur5e.urdf").read_text(encoding="utf-8")
    pedestal = ('<link name="world"/><joint name="pedestal" type="fixed"><parent link="world"/>'
                '<child link="base_link"/><origin xyz="0 0 0.5" rpy="0 0 0"/></joint>')
    urdf = tmp_path / "ur5e_on_a_pedestal.urdf"
    urdf.write_text(text.replace('<link name="base_link"/>', '<link name="base_link"/>' + pedestal, 1))
    mounted = ArmKinematics.from_file(urdf)
    # the table plane is in the base frame: a pedestal in the URDF moves no link relative to it
    np.testing.assert_allclose(LinkClearance(mounted).heights_m(Q_FOLDED), LinkClearance(kin).heights_m(Q_FOLDED),
                               rtol=0.0, atol=1e-12)
