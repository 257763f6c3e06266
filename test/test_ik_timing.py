"""IkSupervisor counts time in seconds, not in cycles: with irregular ticks (jitter, 5× late ticks, a 200 ms
stall) every stop ends within ``max_stop_time_s`` of the clock and no command step exceeds the acceleration
limit times the time since the last command; after a stall the limiter starts from what the arm does;
the position interface integrates over the measured time; a gripper fault and the shutdown ramp. Fake
clock, a simulated arm, no DDS."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from coupled_ds_ros.control.ik_supervisor import TICK_GAP_PERIODS, IkConfig, IkSupervisor
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics, DlsConfig

Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])
TWIST = np.array([0.08, -0.06, 0.04, 0.2, 0.0, -0.3])  # [m/s; rad/s], base frame
FRAME = "base_link"
PERIOD = 0.002  # 500 Hz
T0 = 1000.0
ACCEL = 10.0  # rad/s², the default joint_accel_limit_rad_s2
STOP_S = 0.3  # the default max_stop_time_s


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics.from_default()


class FailingGripper:
    """Closes fail (the URCap connection lost): the supervisor's gripper FAULT."""

    name, blocking = "failing", False

    def close(self):
        return SimpleNamespace(ok=False, message="connection lost", object_detected=None)

    def open(self):
        return SimpleNamespace(ok=True, message="opened", object_detected=None)


class Rig:
    """A supervisor, an arm that executes its command exactly (``frozen``: it stands still whatever is
    commanded), inputs sent at every tick, ticks at the times the test chooses."""

    def __init__(self, kin, gripper=None, **config):
        cfg = {"resume_after_s": 0.0, "follow_timeout_s": 10.0, **config}
        self.sup = IkSupervisor(kin, IkConfig(**cfg), DlsConfig(joint_speed_limit_rad_s=1.5), gripper)
        self.position = self.sup.config.command_interface == "position"
        self.q = Q0.copy()
        self.t = T0
        self.twist: np.ndarray | None = TWIST
        self.frozen = False
        self.log: list[tuple[float, np.ndarray, State]] = []  # (t, command, state) of every tick

    def tick(self, dt_s: float) -> np.ndarray:
        """Advance the clock by ``dt_s`` (the arm moving with the last command meanwhile), then one step."""
        if not self.frozen and self.log and not self.position:
            self.q = self.q + self.log[-1][1] * dt_s
        self.t += dt_s
        self.sup.on_joint_state(self.t, list(UR_JOINT_NAMES), self.q.tolist(), self.t)
        if self.twist is not None:
            self.sup.on_twist(self.t, FRAME, self.t, self.twist[:3], self.twist[3:])
        out = self.sup.step(self.t)
        if self.position and not self.frozen:
            self.q = out.command.copy()
        self.log.append((self.t, out.command.copy(), out.state))
        return out.command

    def run(self, times_dt_s) -> None:
        for dt in times_dt_s:
            self.tick(dt)

    def cruise(self, s: float = 0.5) -> float:
        self.run([PERIOD] * round(s / PERIOD))
        speed = float(np.abs(self.log[-1][1]).max())
        assert self.log[-1][2] in (State.TRACKING, State.CONVERGED) and speed > 0.2, (self.log[-1][2], speed)
        return speed


def irregular(n: int, seed: int = 0) -> list[float]:
    """Tick intervals (s): jitter of ±40 %, one in seven 5× late, and a 200 ms stall at tick 20."""
    rng = np.random.default_rng(seed)
    dts = list(PERIOD * (1.0 + rng.uniform(-0.4, 0.4, n)))
    for i in range(3, n, 7):
        dts[i] = 5 * PERIOD
    dts[20] = 0.2
    return dts


def _assert_accel_bounded(log, since_s: float, bound_rad_s2: float) -> None:
    """No step between two consecutive commands (from ``since_s`` on) exceeds bound × the time between them."""
    for (t0, c0, _), (t1, c1, _) in itertools.pairwise(log):
        if t1 < since_s:
            continue
        step = float(np.abs(c1 - c0).max())
        assert step <= bound_rad_s2 * (t1 - t0) + 1e-9, f"at {t1 - T0:.4f} s: step {step:.4f} in {t1 - t0:.4f} s"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_stop_ends_within_max_stop_time_of_the_clock_however_late_the_ticks_come(kin, seed):
    rig = Rig(kin)
    rig.cruise()
    t_lost = rig.t
    rig.twist = None  # the DS died: the twist goes stale after command_timeout_s
    rig.run(irregular(400, seed))
    first_stop = next(t for t, _, s in rig.log if t > t_lost and s is State.STALE_INPUT)
    at_rest = next(t for t, c, _ in rig.log if t > first_stop and not c.any())
    # the stop begins at the last command before it (≤ one late tick before the first stale tick)
    assert at_rest - first_stop <= STOP_S + 1e-9, at_rest - first_stop
    assert all(not c.any() for t, c, _ in rig.log if t >= at_rest)  # and stays at rest
    _assert_accel_bounded(rig.log, t_lost, ACCEL)


def test_with_ticks_at_a_fifth_of_the_rate_the_stop_still_ends_in_max_stop_time(kin):
    rig = Rig(kin, command_timeout_s=0.1)
    rig.cruise()
    rig.twist = None
    t_lost = rig.t
    rig.run([TICK_GAP_PERIODS * PERIOD] * 200)  # starved: every tick 5 periods late
    stale = next(t for t, _, s in rig.log if t > t_lost and s is State.STALE_INPUT)
    at_rest = next(t for t, c, _ in rig.log if t > stale and not c.any())
    assert stale - t_lost <= 0.1 + TICK_GAP_PERIODS * PERIOD + 1e-9
    assert at_rest - stale <= STOP_S + 1e-9
    _assert_accel_bounded(rig.log, t_lost, ACCEL)


def test_after_a_stall_the_limiter_starts_from_what_the_arm_does_not_from_the_stored_command(kin):
    rig = Rig(kin)
    speed = rig.cruise()
    rig.frozen = True  # the arm stood still during the stall (a protective stop, a paused program)
    rig.run([PERIOD] * 3)  # its joint states now say it does not move
    rig.twist = None  # and the input is gone when the process comes back
    rig.tick(0.2)  # a 200 ms stall of this process
    after = float(np.abs(rig.log[-1][1]).max())
    assert after <= ACCEL * TICK_GAP_PERIODS * PERIOD + 1e-9 < speed  # not the stored command


def test_the_position_interface_integrates_over_the_measured_time(kin):
    steady, starved = Rig(kin, command_interface="position"), Rig(kin, command_interface="position")
    steady.run([PERIOD] * 500)
    starved.run([2.5 * PERIOD] * 200)  # the same 1 s of clock, ticks 2.5 periods apart
    moved_steady = np.abs(steady.q - Q0).max()
    moved_starved = np.abs(starved.q - Q0).max()
    assert moved_steady > 0.1
    assert moved_starved == pytest.approx(moved_steady, rel=0.05)  # not 40 % of it


def test_a_gripper_fault_while_the_arm_moves_ramps_the_arm_down(kin):
    rig = Rig(kin, gripper=FailingGripper())
    rig.cruise()
    t_fault = rig.t
    rig.sup._request_close()  # the close fails at once: FAULT with the command still moving
    rig.run([PERIOD] * 300)
    assert rig.log[-1][2] is State.FAULT
    first = rig.log[-300][1]
    assert np.abs(first).max() > 0.2  # the first FAULT command is not a step to zero
    at_rest = next(t for t, c, _ in rig.log if t > t_fault and not c.any())
    assert at_rest - t_fault <= STOP_S + PERIOD + 1e-9
    _assert_accel_bounded(rig.log, t_fault, ACCEL)


def test_a_deactivate_or_shutdown_ramps_the_arm_to_rest_then_holds_it(kin):
    rig = Rig(kin)
    rig.cruise()
    t_stop = rig.t
    rig.sup.begin_stop()
    rig.run(irregular(300))
    at_rest = next(t for t, c, _ in rig.log if t > t_stop and not c.any())
    assert at_rest - t_stop <= STOP_S + PERIOD + 1e-9
    assert rig.sup.at_rest and not rig.log[-1][1].any()
    _assert_accel_bounded(rig.log, t_stop, ACCEL)
    rig.run([PERIOD] * 500)  # inputs keep coming (the twist too): an inactive node holds the arm
    assert rig.sup.stopping and all(not c.any() for _, c, _ in rig.log[-500:])


def _stopped(kin, **config) -> Rig:
    """A rig whose supervisor moved, was deactivated (begin_stop) and is at rest."""
    rig = Rig(kin, **config)
    rig.cruise()
    rig.sup.begin_stop()
    rig.run([PERIOD] * round(2 * STOP_S / PERIOD))
    assert rig.sup.at_rest
    return rig


def test_after_activate_only_a_twist_received_since_moves_the_arm(kin):
    rig = _stopped(kin)
    rig.twist = None  # the DS has not published since the activate
    rig.sup.resume()
    rig.run([PERIOD] * 100)
    assert all(not c.any() for _, c, _ in rig.log[-100:])
    assert rig.log[-1][2] is State.WAITING_FOR_TARGET and "no twist" in rig.sup.reason
    t_twist = rig.t
    rig.twist = TWIST
    rig.run([PERIOD] * 100)
    assert np.abs(rig.log[-1][1]).max() > 0.05  # moving again
    _assert_accel_bounded(rig.log, t_twist, ACCEL)  # from rest, within the acceleration limit


def test_after_activate_the_resume_hysteresis_starts_anew(kin):
    rig = _stopped(kin, resume_after_s=0.2)
    rig.sup.resume()
    t_resume = rig.t
    rig.run([PERIOD] * 200)
    first_motion = next(t for t, c, _ in rig.log if t > t_resume and c.any())
    assert first_motion - t_resume >= 0.2 - 1e-9


def test_a_fault_stays_through_a_deactivate_and_an_activate(kin):
    rig = Rig(kin, gripper=FailingGripper())
    rig.cruise()
    rig.sup._request_close()
    rig.run([PERIOD] * 300)
    assert rig.log[-1][2] is State.FAULT
    rig.sup.begin_stop()
    rig.run([PERIOD] * 10)
    rig.sup.resume()
    rig.run([PERIOD] * 300)
    assert rig.log[-1][2] is State.FAULT and all(not c.any() for _, c, _ in rig.log[-300:])


def test_after_activate_the_position_interface_starts_from_the_measured_position(kin):
    rig = _stopped(kin, command_interface="position")
    rig.twist, rig.frozen = None, True
    for _ in range(500):  # moved by 0.05 rad per joint over 1 s while inactive (by hand, in freedrive)
        rig.q = rig.q + 1e-4
        rig.tick(PERIOD)
    q_moved = rig.q.copy()
    rig.sup.resume()
    rig.tick(PERIOD)
    np.testing.assert_allclose(rig.log[-1][1], q_moved, atol=1e-12)  # holds where the arm is, no jump back


def test_a_non_finite_ik_result_is_zeros_at_once(kin):
    rig = Rig(kin)
    rig.cruise()
    rig.sup.controller.solve = lambda *a: np.full(6, np.nan)  # an internally inconsistent result
    rig.tick(PERIOD)
    assert not rig.log[-1][1].any()


class _Recorder:
    """Stands in for the node and its command publisher: records (send time s, command) of every message."""

    def __init__(self, clock_s) -> None:
        self.clock_s, self.sent = clock_s, []

    def get_name(self) -> str:
        return "test_node"

    def create_publisher(self, *args, **kwargs) -> _Recorder:
        return self

    def publish(self, msg) -> None:
        self.sent.append((self.clock_s(), np.array(msg.data)))


def test_the_nodes_shutdown_publishes_the_ramp_on_the_clock_then_zeros(kin):
    import time

    from coupled_ds_ros.ros.command_output import STOP_REPEATS, CommandOutput

    rig = Rig(kin)
    rig.cruise()
    wall0, t_last = time.monotonic(), rig.t
    clock_s = lambda: t_last + (time.monotonic() - wall0)  # noqa: E731  (the node's clock: wall time)
    node = _Recorder(clock_s)
    out = CommandOutput(node, "velocity", 6)
    node.sent.append((t_last, rig.log[-1][1]))  # the last tick's command, sent at its step's time
    out.ramp_to_rest(rig.sup, clock_s, PERIOD)
    sent = node.sent
    assert np.abs(sent[1][1]).max() > 0.0  # not a step to zero (the pairwise bound below says by how much)
    assert all(not c.any() for _, c in sent[-STOP_REPEATS:])
    assert all(not c.any() for t, c in sent if t > t_last + STOP_S + 1e-3)  # nothing moves after the stop time
    for (t0, c0), (t1, c1) in itertools.pairwise(sent):  # send times lag the ramp's clock reads by µs: 0.5 ms slack
        assert float(np.abs(c1 - c0).max()) <= ACCEL * (t1 - t0 + 5e-4)


def test_before_the_first_twist_the_supervisor_waits_it_does_not_call_the_twist_old(kin):
    rig = Rig(kin)
    rig.twist = None
    rig.sup.on_target(T0, FRAME, np.array([0.4, 0.1, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]))
    rig.run([PERIOD] * 100)
    assert rig.log[-1][2] is State.WAITING_FOR_TARGET and rig.sup.reason == "no twist received yet"
    rig.twist = TWIST
    rig.run([PERIOD] * 10)
    rig.twist = None
    rig.run([PERIOD] * 100)  # now a twist came and went: stale
    assert rig.log[-1][2] is State.STALE_INPUT and "twist older than" in rig.sup.reason


def test_after_a_stall_a_pushed_arm_is_not_commanded_its_push_velocity(kin):
    rig = Rig(kin)
    speed = rig.cruise()
    rig.q = rig.q + np.array([0.3, -0.3, 0.2, 0.0, 0.0, 0.0])  # a push: 0.3 rad in one joint-state period
    rig.tick(0.2)  # seen after a 200 ms stall: a measured 1.5 rad/s the arm was not commanded
    assert float(np.abs(rig.log[-1][1]).max()) <= speed + ACCEL * TICK_GAP_PERIODS * PERIOD + 1e-9


def test_after_a_stall_a_finished_stop_stays_at_rest_whatever_the_joint_states_say(kin):
    rig = Rig(kin)
    rig.cruise()
    rig.twist = None
    rig.run([PERIOD] * 250)  # stale, ramped to rest
    assert not rig.log[-1][1].any()
    rig.q = rig.q + 0.05  # the joint states say the arm moves (coasting, a push)
    rig.tick(0.2)
    assert not rig.log[-1][1].any()


@pytest.mark.parametrize("gap_s", [0.012, 0.03, 0.2])
def test_after_a_gap_the_command_moves_toward_the_arm_by_no_more_than_the_limit_over_the_gap(kin, gap_s):
    rig = Rig(kin)
    rig.cruise()
    rig.frozen = True  # the arm stopped (its joint states say so), the process then stalls gap_s
    rig.run([PERIOD] * 3)
    stored = rig.log[-1][1].copy()
    rig.tick(gap_s)
    step = float(np.abs(rig.log[-1][1] - stored).max())
    assert step <= ACCEL * gap_s + 1e-9  # within the acceleration limit over the time that passed
    if gap_s >= 0.2:
        assert step > 0.5 * float(np.abs(stored).max())  # and toward what the arm does
