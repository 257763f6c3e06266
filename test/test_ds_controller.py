"""DsController with a fake clock: re-anchoring against finite differences, staleness to the cycle, frames."""

import dataclasses

import numpy as np
import pytest

from coupled_ds_ros.control import ds_controller
from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import quaternion as quat

P_G = np.array([0.55, 0.05, 0.25])
Q_G = quat.exp(np.array([0.0, 0.6, 0.2]))
DT = 0.002


@pytest.fixture
def ctrl(default_ds):
    return DsController(default_ds, DsConfig())


def feed(c, t, p_E, q_E, p_G=P_G, q_G=Q_G, v_G=None, w_G=None, frame="base_link"):
    assert c.on_target(t, frame, p_G, q_G) is None
    if v_G is not None:
        assert c.on_target_twist(t, frame, v_G, w_G) is None
    assert c.on_ee_pose(t, frame, p_E, q_E) is None


def relative_pose(p_E, q_E, p_G, q_G):
    """x′ = R_Gᵀ(p_E − p_G), q′ = q̄_G ⊗ q_E, written out with rotation matrices (independent of frames.py)."""
    R_G = quat.to_matrix(q_G)
    return R_G.T @ (p_E - p_G), quat.mul(quat.conj(q_G), q_E)


def test_relative_motion_follows_the_ds_while_the_target_moves(ctrl, default_ds):
    """docs/design.md §2.8: moving the TCP by the output twist and the grasp frame by its own twist for a short δ
    changes the relative pose by exactly the (limited) DS twist in G (central finite differences)."""
    demo = default_ds.demo
    p_E = P_G + quat.rotate(Q_G, demo.x[40])
    q_E = quat.mul(Q_G, demo.q[40])
    v_G, w_G = np.array([0.05, -0.02, 0.01]), np.array([0.0, 0.1, 0.3])
    cfg = DsConfig(max_linear_speed_m_s=10.0, max_angular_speed_rad_s=10.0, standoff_m=0.0)  # the pure field
    c = DsController(default_ds, cfg)
    feed(c, 0.0, p_E, q_E, v_G=v_G, w_G=w_G)
    out = c.step(0.0)
    assert out.state is State.TRACKING
    v_E, w_E = out.twist_base[:3], out.twist_base[3:]

    def poses(d):
        pe, qe = p_E + v_E * d, quat.mul(quat.exp(0.5 * w_E * d), q_E)
        pg, qg = P_G + v_G * d, quat.mul(quat.exp(0.5 * w_G * d), Q_G)
        return relative_pose(pe, qe, pg, qg)

    d = 1e-6
    (x1, q1), (x0, q0) = poses(d), poses(-d)
    xdot_fd = (x1 - x0) / (2 * d)
    omega_fd = 2.0 * quat.log(quat.mul(q1, quat.conj(q0))) / (2 * d)  # world-frame rate of q′, in G
    x_rel, q_rel = relative_pose(p_E, q_E, P_G, Q_G)
    v_ds, w_ds = default_ds.twist(x_rel[None], q_rel[None])  # the batch (uncompiled) path of the core
    np.testing.assert_allclose(xdot_fd, v_ds[0], atol=1e-6)
    np.testing.assert_allclose(omega_fd, w_ds[0], atol=1e-6)
    assert np.linalg.norm(v_ds[0]) > 0.05  # a real motion, not a trivial zero


def test_one_factor_limits_the_whole_relative_twist(default_ds):
    demo = default_ds.demo
    p_E, q_E = P_G + quat.rotate(Q_G, 3 * demo.x[0]), quat.mul(Q_G, demo.q[0])
    free = DsController(default_ds, DsConfig(max_linear_speed_m_s=10.0, max_angular_speed_rad_s=10.0))
    slow = DsController(default_ds, DsConfig(max_linear_speed_m_s=0.02, max_angular_speed_rad_s=10.0))
    for c in (free, slow):
        feed(c, 0.0, p_E, q_E)
    a, b = free.step(0.0).twist_base, slow.step(0.0).twist_base
    scale = np.linalg.norm(b[:3]) / np.linalg.norm(a[:3])
    assert np.linalg.norm(b[:3]) == pytest.approx(0.02)
    np.testing.assert_allclose(b, scale * a, rtol=1e-9)  # angular part scaled by the same factor


def test_stale_end_effector_pose_gives_zeros_in_exactly_the_cycle_past_the_timeout(ctrl):
    feed(ctrl, 0.0, P_G + 0.1, Q_G)
    timeout = ctrl.config.ee_pose_timeout_s
    t = 0.0
    while t <= timeout + 1e-12:
        ctrl.on_target(t, "base_link", P_G, Q_G)  # the target stays fresh
        out = ctrl.step(t)
        assert out.state is State.TRACKING and np.linalg.norm(out.twist_base) > 0, t
        t = round(t + DT, 9)
    out = ctrl.step(t)
    assert out.state is State.STALE_INPUT and out.reason == f"end-effector pose older than {timeout} s"
    assert np.all(out.twist_base == 0.0)


def test_no_end_effector_pose_yet_is_said_apart_from_a_stale_one(default_ds):
    ctrl = DsController(default_ds, DsConfig())
    ctrl.on_target(0.0, "base_link", P_G, Q_G)
    out = ctrl.step(0.0)
    assert out.state is State.STALE_INPUT and out.reason == "no end-effector pose received yet"
    assert np.all(out.twist_base == 0.0)


def test_stale_target_gives_zeros_after_its_timeout(ctrl):
    feed(ctrl, 0.0, P_G + 0.1, Q_G)
    timeout = ctrl.config.target_timeout_s
    ctrl.on_ee_pose(timeout, "base_link", P_G + 0.1, Q_G)
    assert ctrl.step(timeout).state is State.TRACKING
    ctrl.on_ee_pose(timeout + DT, "base_link", P_G + 0.1, Q_G)
    out = ctrl.step(timeout + DT)
    assert out.state is State.STALE_INPUT and "target" in out.reason and not np.any(out.twist_base)


def test_waits_for_a_target_with_zeros(ctrl):
    out = ctrl.step(0.0)
    assert out.state is State.WAITING_FOR_TARGET and not np.any(out.twist_base)


def test_converged_at_the_grasp_pose(ctrl):
    feed(ctrl, 0.0, P_G, Q_G)
    out = ctrl.step(0.0)
    assert out.state is State.CONVERGED and np.linalg.norm(out.twist_base) < 1e-9


@pytest.mark.parametrize("frame", ["map", "", "world"])
def test_inputs_in_another_frame_are_refused_with_the_reason(ctrl, frame):
    assert "frame" in ctrl.on_target(0.0, frame, P_G, Q_G)
    assert "frame" in ctrl.on_ee_pose(0.0, frame, P_G, Q_G)
    assert "frame" in ctrl.on_target_twist(0.0, frame, np.zeros(3), np.zeros(3))
    assert ctrl.step(0.0).state is State.WAITING_FOR_TARGET
    assert ctrl.rejected == {"target": 1, "target_twist": 1, "ee_pose": 1}


@pytest.mark.parametrize("p, q", [
    (np.array([np.nan, 0.0, 0.0]), Q_G),
    (P_G, np.zeros(4)),
    (P_G, np.array([1e308, 1e308, 0.0, 0.0])),
    (P_G, 1.3 * Q_G),
])  # fmt: skip
def test_bad_poses_are_refused_and_the_last_good_target_is_kept(ctrl, p, q):
    feed(ctrl, 0.0, P_G + 0.1, Q_G)
    assert ctrl.on_target(0.001, "base_link", p, q) is not None
    np.testing.assert_array_equal(ctrl.target[0], P_G)
    out = ctrl.step(0.001)
    assert np.all(np.isfinite(out.twist_base)) and out.state is State.TRACKING


def test_an_evaluation_error_is_a_fault_with_zeros_and_the_next_tick_recovers(ctrl):
    feed(ctrl, 0.0, P_G + 0.1, Q_G)
    good = ctrl.evaluator

    class Broken:
        resets = 0

        def __call__(self, *args):
            raise RuntimeError("injected")

        def reset(self):
            self.resets += 1

    ctrl.evaluator = broken = Broken()
    out = ctrl.step(0.0)
    assert out.state is State.FAULT and "injected" in out.reason and not np.any(out.twist_base)
    assert broken.resets == 1  # the 180° side memory is forgotten after a failure
    ctrl.evaluator = good
    assert ctrl.step(0.0).state is State.TRACKING


def test_feedforward_is_off_when_disabled_or_stale(default_ds):
    v_G, w_G = np.array([0.05, 0.0, 0.0]), np.zeros(3)
    on = DsController(default_ds, DsConfig(standoff_m=0.0))
    off = DsController(default_ds, DsConfig(use_target_twist=False, standoff_m=0.0))
    for c in (on, off):
        feed(c, 0.0, P_G, Q_G, v_G=v_G, w_G=w_G)
    np.testing.assert_allclose(on.step(0.0).twist_base[:3], v_G, atol=1e-9)  # at the grasp: only the bottle's motion
    np.testing.assert_allclose(off.step(0.0).twist_base, 0.0, atol=1e-9)
    t = on.config.target_timeout_s + DT
    on.on_target(t, "base_link", P_G, Q_G)
    on.on_ee_pose(t, "base_link", P_G, Q_G)
    np.testing.assert_allclose(on.step(t).twist_base, 0.0, atol=1e-9)  # the target twist went stale


def test_a_moving_target_is_approached_to_a_standoff_behind_the_grasp_then_closed_in(default_ds):
    c = DsController(default_ds, DsConfig(standoff_m=0.05, standoff_speed_m_s=0.03, standoff_hold_s=0.3,
                                          standoff_rate_m_s=0.05))
    z_G = quat.rotate(Q_G, np.array([0.0, 0.0, 1.0]))
    behind = P_G - 0.05 * z_G
    v_G = np.array([0.1, 0.0, 0.0])
    t = T = 0.0
    # Carried: the TCP held 5 cm behind the grasp along the approach axis is the attractor (only feedforward).
    feed(c, t, behind, Q_G, v_G=v_G, w_G=np.zeros(3))
    out = c.step(t)
    assert c.standoff_now_m == pytest.approx(0.05) and "behind" in out.reason
    np.testing.assert_allclose(out.twist_base[:3], v_G, atol=1e-6)
    # Put down: after the hold the stand-off shrinks at its rate, to zero.
    for k in range(1, 2000):
        t = T + k * DT
        feed(c, t, behind, Q_G, v_G=np.zeros(3), w_G=np.zeros(3))
        c.step(t)
        if k * DT < 0.3 - 1e-9:
            assert c.standoff_now_m == pytest.approx(0.05), t
    assert c.standoff_now_m == 0.0
    assert c.step(t).state in (State.TRACKING, State.CONVERGED)


def test_no_standoff_for_a_target_at_rest_or_when_turned_off(default_ds):
    for cfg in (DsConfig(), DsConfig(standoff_m=0.0)):
        c = DsController(default_ds, cfg)
        v = np.zeros(3) if cfg.standoff_m else np.array([0.2, 0.0, 0.0])
        feed(c, 0.0, P_G, Q_G, v_G=v, w_G=np.zeros(3))
        c.step(0.0)
        assert c.standoff_now_m == 0.0


# ------------------------------------------------------------------ diagnostics and in-process inputs


def test_a_measured_tcp_pose_is_stored_as_given_and_a_non_finite_one_is_refused(ctrl):
    p, q = P_G + 0.1, Q_G.copy()
    assert ctrl.on_measured_ee_pose(1.0, p, q) is None
    assert ctrl.ee_pose[0] is p and ctrl.ee_pose[1] is q  # FK output: no copy, no check beyond finiteness
    assert ctrl.input_ages_s(1.25)["ee_pose"] == pytest.approx(0.25)
    for bad_p, bad_q in ((np.array([np.nan, 0.0, 0.0]), Q_G), (P_G, np.array([np.inf, 0.0, 0.0, 0.0]))):
        assert ctrl.on_measured_ee_pose(2.0, bad_p, bad_q) == "non-finite"
    assert ctrl.rejected == {"target": 0, "target_twist": 0, "ee_pose": 2}
    assert ctrl.ee_pose[0] is p  # the last good pose is kept, with its receipt time
    assert ctrl.input_ages_s(2.0)["ee_pose"] == pytest.approx(1.0)


def test_a_checked_target_that_is_not_finite_is_counted_and_refused(ctrl):
    assert ctrl.on_target(0.0, "", np.array([np.nan, 0.0, 0.0]), Q_G, checked=True) == "non-finite"
    assert ctrl.on_target(0.0, "", P_G, np.array([1.0, np.inf, 0.0, 0.0]), checked=True) == "non-finite"
    assert ctrl.rejected == {"target": 2, "target_twist": 0, "ee_pose": 0}
    assert ctrl.target is None
    assert ctrl.on_target(0.0, "", P_G, Q_G, checked=True) is None  # the frame is not checked
    np.testing.assert_array_equal(ctrl.target[0], P_G)


def test_inputs_are_fresh_only_while_both_poses_are_within_their_timeouts(ctrl):
    c = ctrl.config
    assert not ctrl.inputs_fresh(0.0)
    feed(ctrl, 0.0, P_G + 0.1, Q_G)
    assert ctrl.inputs_fresh(0.0)
    assert ctrl.inputs_fresh(c.ee_pose_timeout_s)  # at the timeout: still fresh
    assert not ctrl.inputs_fresh(c.ee_pose_timeout_s + DT)  # the TCP pose went stale
    ctrl.on_ee_pose(c.target_timeout_s, "base_link", P_G + 0.1, Q_G)
    assert ctrl.inputs_fresh(c.target_timeout_s)
    assert not ctrl.inputs_fresh(c.target_timeout_s + DT)  # now the target did
    ctrl.on_measured_ee_pose(c.target_timeout_s + DT, P_G + 0.1, Q_G)
    assert not ctrl.inputs_fresh(c.target_timeout_s + DT)


def test_input_ages_are_the_seconds_since_each_input_was_accepted(ctrl):
    assert ctrl.input_ages_s(5.0) == {"target": np.inf, "target_twist": np.inf, "ee_pose": np.inf}
    ctrl.on_target(1.0, "base_link", P_G, Q_G)
    ctrl.on_target_twist(2.0, "base_link", np.zeros(3), np.zeros(3))
    ctrl.on_ee_pose(3.0, "base_link", P_G, Q_G)
    assert ctrl.input_ages_s(5.0) == pytest.approx({"target": 4.0, "target_twist": 3.0, "ee_pose": 2.0})


def test_every_held_output_is_a_six_vector_of_zeros(ctrl):
    out = ctrl.step(0.0)
    assert out.twist_base.shape == (6,) and not np.any(out.twist_base)
    assert out.reason == "no target received yet"


def _carried_then_put_down(c, hold_s=0.3):
    """A target carried at 0.1 m/s for one tick, then at rest for the hold: returns the time after the hold."""
    feed(c, 0.0, P_G, Q_G, v_G=np.array([0.1, 0.0, 0.0]), w_G=np.zeros(3))
    c.step(0.0)
    t = 0.0
    while t < hold_s + 2 * DT:
        t = round(t + DT, 9)
        feed(c, t, P_G, Q_G, v_G=np.zeros(3), w_G=np.zeros(3))
        c.step(t)
    return t


def test_the_standoff_shrinks_at_its_rate_per_second_and_a_long_gap_counts_as_one_tenth_of_a_second(default_ds):
    c = DsController(default_ds, DsConfig(standoff_m=0.05, standoff_speed_m_s=0.03, standoff_hold_s=0.3,
                                          standoff_rate_m_s=0.05))
    t = _carried_then_put_down(c)
    s0 = c.standoff_now_m
    assert 0.0 < s0 < 0.05
    for _ in range(50):  # 0.1 s of ticks: 5 mm less
        t = round(t + DT, 9)
        feed(c, t, P_G, Q_G, v_G=np.zeros(3), w_G=np.zeros(3))
        c.step(t)
    assert s0 - c.standoff_now_m == pytest.approx(0.005, abs=1e-9)
    s1 = c.standoff_now_m
    t += 0.5  # a stalled loop: half a second without a tick
    feed(c, t, P_G, Q_G, v_G=np.zeros(3), w_G=np.zeros(3))
    c.step(t)
    assert s1 - c.standoff_now_m == pytest.approx(0.05 * 0.1, abs=1e-9)


def test_a_stale_target_twist_does_not_hold_the_standoff(default_ds):
    c = DsController(default_ds, DsConfig(standoff_m=0.05, standoff_speed_m_s=0.03, target_timeout_s=0.25))
    feed(c, 0.0, P_G, Q_G, v_G=np.array([0.5, 0.0, 0.0]), w_G=np.zeros(3))  # a fast twist, then none
    c.step(0.0)
    assert c.standoff_now_m == 0.05
    t = 0.0
    while t < 2.0:
        t = round(t + DT, 9)
        feed(c, t, P_G, Q_G)  # the pose stays put; the twist of t = 0 goes stale after 0.25 s
        c.step(t)
    assert c.standoff_now_m == 0.0  # rested, so shrunk (at 0.05 m/s after the 0.3 s hold)


def test_the_window_speed_needs_two_samples_and_a_filling_window_counts_as_half_a_window(default_ds):
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.3))
    assert c.target_window_speed_m_s() == (0.0, 0.0)
    c.on_target(1.0, "base_link", P_G, Q_G)
    assert c.target_window_speed_m_s() == (0.0, 0.0)
    c.on_target(1.1, "base_link", P_G + np.array([0.006, 0.0, 0.0]), Q_G)
    speed, span = c.target_window_speed_m_s()
    assert speed == pytest.approx(0.006 / 0.15) and span == pytest.approx(0.1)  # 0.1 s < half the window
    short = DsController(default_ds, DsConfig(standoff_hold_s=0.02))  # the window is at least 0.1 s
    short.on_target(1.0, "base_link", P_G, Q_G)
    short.on_target(1.07, "base_link", P_G + np.array([0.007, 0.0, 0.0]), Q_G)
    assert short.target_window_speed_m_s()[0] == pytest.approx(0.007 / 0.07)


@pytest.mark.parametrize("compiled", [True, False])
def test_exactly_at_the_grasp_pose_is_converged_even_with_zero_tolerances(default_ds, compiled):
    c = DsController(default_ds, DsConfig(converged_position_m=0.0, converged_orientation_rad=0.0, standoff_m=0.0))
    c.compiled = compiled
    q = np.array([1.0, 0.0, 0.0, 0.0])
    feed(c, 0.0, P_G, q, p_G=P_G, q_G=q)
    assert c.step(0.0).state is State.CONVERGED


def test_a_checked_target_twist_that_is_not_finite_is_refused_and_counted(ctrl):
    assert ctrl.on_target_twist(0.0, "", np.array([np.nan, 0, 0]), np.zeros(3), checked=True) == "non-finite"
    assert ctrl.on_target_twist(0.0, "", np.zeros(3), np.array([0, 0, np.inf]), checked=True) == "non-finite"
    assert ctrl.rejected["target_twist"] == 2
    assert ctrl.input_ages_s(0.0)["target_twist"] == np.inf
    assert ctrl.on_target_twist(0.5, "", np.array([0.1, 0, 0]), np.zeros(3), checked=True) is None
    assert ctrl.input_ages_s(1.0)["target_twist"] == 0.5


def test_a_measured_pose_whose_squares_overflow_is_refused_as_non_finite(ctrl):
    huge = np.array([1e154, 0.0, 0.0])  # each square is finite, their sum is not
    assert ctrl.on_measured_ee_pose(0.0, huge, np.array([1e154, 0.0, 0.0, 0.0])) == "non-finite"
    assert ctrl.on_target(0.0, "", huge, np.array([1e154, 0.0, 0.0, 0.0]), checked=True) == "non-finite"
    assert ctrl.on_target_twist(0.0, "", huge, np.array([1e154, 0.0, 0.0]), checked=True) == "non-finite"


def test_each_refused_pose_is_counted(ctrl):
    for _ in range(3):
        ctrl.on_target(0.0, "map", P_G, Q_G)
    ctrl.on_ee_pose(0.0, "base_link", P_G, np.zeros(4))
    assert ctrl.rejected == {"target": 3, "target_twist": 0, "ee_pose": 1}


def test_a_checked_target_is_copied_and_drives_the_step(default_ds):
    for compiled in (True, False):
        c = DsController(default_ds, DsConfig(standoff_m=0.0))
        c.compiled = compiled
        p, q = P_G.copy(), Q_G.copy()
        assert c.on_target(0.0, "", p, q, checked=True) is None
        p[0] += 1.0  # the caller reuses its buffers
        q[:] = 0.0
        np.testing.assert_array_equal(c.target[0], P_G)
        np.testing.assert_array_equal(c.target[1], Q_G)
        c.on_ee_pose(0.0, "base_link", P_G, Q_G)
        out = c.step(0.0)
        assert out.state is State.CONVERGED and np.all(np.isfinite(out.twist_base))


def test_a_target_seen_again_after_a_gap_forgets_the_180_degree_side(default_ds):
    c = DsController(default_ds, DsConfig(target_timeout_s=0.25))
    resets = []
    inner = c.evaluator
    inner_reset = inner.reset

    def reset():
        resets.append(1)
        inner_reset()

    inner.reset = reset
    c.on_target(0.0, "base_link", P_G, Q_G)
    c.on_target(0.25, "base_link", P_G, Q_G)  # fresh up to the timeout
    assert resets == []
    c.on_target(0.6, "base_link", P_G, Q_G)  # 0.35 s without a target
    assert resets == [1]


def test_the_window_keeps_samples_at_the_same_time_and_starts_over_when_the_clock_goes_back(default_ds):
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.3))
    dx = np.array([0.009, 0.0, 0.0])
    c.on_target(1.0, "base_link", P_G, Q_G)
    c.on_target(1.1, "base_link", P_G + dx, Q_G)
    c.on_target(1.1, "base_link", P_G + dx, Q_G)  # a second sample at the same time
    assert c.target_window_speed_m_s()[0] == pytest.approx(0.009 / 0.15)  # over half the (filling) window
    c.on_target(0.5, "base_link", P_G + dx, Q_G)  # the clock went back
    assert c.target_window_speed_m_s() == (0.0, 0.0)


def test_a_target_moving_faster_than_the_standoff_speed_on_average_gets_the_standoff(default_ds):
    c = DsController(default_ds, DsConfig(standoff_m=0.05, standoff_speed_m_s=0.03, standoff_hold_s=0.3))
    v = np.array([0.045, 0.0, 0.0])  # 1.5 × the threshold: below twice it, so only the window average sees it
    t = 0.0
    for k in range(200):
        t = k * 0.005
        c.on_target(t, "base_link", P_G + v * t, Q_G)
        c.on_ee_pose(t, "base_link", P_G + v * t, Q_G)
        c.step(t)
    assert c.standoff_now_m == 0.05


def test_a_second_source_is_a_fault_with_zeros_naming_it(ctrl):
    feed(ctrl, 0.0, P_G + 0.1, Q_G)
    ctrl.source_fault = "2 publishers on /target: /a, /b"
    out = ctrl.step(0.0)
    assert out.state is State.FAULT and out.reason == "2 publishers on /target: /a, /b"
    assert out.twist_base.shape == (6,) and not np.any(out.twist_base)


def test_an_evaluation_error_names_its_type(ctrl):
    feed(ctrl, 0.0, P_G + 0.1, Q_G)

    def broken(*args):
        raise ZeroDivisionError("injected")

    ctrl.evaluator = broken
    ctrl.evaluator.reset = lambda: None
    assert ctrl.step(0.0).reason == "DS evaluation failed: ZeroDivisionError: injected"


def test_the_numpy_path_reports_the_relative_pose_and_needs_both_errors_small(default_ds):
    c = DsController(default_ds, DsConfig(standoff_m=0.0))
    c.compiled = False
    turned = quat.mul(Q_G, quat.exp(np.array([0.0, 0.0, 0.2])))  # at the position, 0.4 rad off
    feed(c, 0.0, P_G, turned)
    out = c.step(0.0)
    assert out.state is State.TRACKING
    x_rel, q_rel = c.last_relative_pose
    np.testing.assert_allclose(x_rel, 0.0, atol=1e-12)
    assert float(quat.angle(q_rel)) == pytest.approx(0.4)


# ------------------------------------------------------------------- the window speed: cached, quarter means


def test_a_new_sample_at_the_time_of_the_newest_counts_in_the_window_speed(default_ds):
    c = DsController(default_ds, DsConfig(standoff_hold_s=3.0))  # half a window: 1.5 s
    c.on_target(1.0, "base_link", P_G, Q_G)
    c.on_target(3.0, "base_link", P_G, Q_G)
    assert c.target_window_speed_m_s() == (0.0, 2.0)
    c.on_target(3.0, "base_link", P_G + np.array([0.3, 0.0, 0.0]), Q_G)  # a second sample at 3 s, 0.3 m on
    speed, span = c.target_window_speed_m_s()
    assert speed == pytest.approx(0.3 / 2.0) and span == 2.0  # oldest to newest: 0.3 m in 2 s


def test_a_window_that_slid_by_one_sample_gives_the_speed_of_the_samples_it_now_holds(default_ds):
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.25))
    for t, x in ((0.0, 0.0), (0.125, 0.0625), (0.25, 0.125)):  # 0.5 m/s
        c.on_target(t, "base_link", P_G + np.array([x, 0.0, 0.0]), Q_G)
    assert c.target_window_speed_m_s()[0] == pytest.approx(0.5)
    c.on_target(0.375, "base_link", P_G + np.array([0.125, 0.0, 0.0]), Q_G)  # stopped; the sample at 0 s left
    speed, span = c.target_window_speed_m_s()
    assert span == 0.25
    assert speed == pytest.approx(0.0625 / 0.25)  # from the sample at 0.125 s to the one at 0.375 s


def test_a_target_that_stopped_reads_zero_once_the_window_holds_only_the_rest(default_ds):
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.25))
    c.on_target(0.0, "base_link", P_G, Q_G)
    c.on_target(0.25, "base_link", P_G + np.array([0.125, 0.0, 0.0]), Q_G)
    assert c.target_window_speed_m_s()[0] == pytest.approx(0.5)  # 0.5 m/s: as it happens, the next sample's time
    c.on_target(0.5, "base_link", P_G + np.array([0.125, 0.0, 0.0]), Q_G)  # at rest: the sample at 0 s left
    assert c.target_window_speed_m_s() == (0.0, 0.25)


def test_after_the_clock_went_back_samples_at_one_time_give_their_own_speed(default_ds):
    """The window starts over, and three samples received at the same clock time (a simulated clock that ticks
    slower than the Vicon) are a window still filling: their displacement over half a window."""
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.3))
    for t in (1.0, 1.1, 1.2):
        c.on_target(t, "base_link", P_G, Q_G)
    assert c.target_window_speed_m_s() == (0.0, pytest.approx(0.2))
    dx = np.array([0.006, 0.0, 0.0])
    for p in (P_G, P_G, P_G + dx):
        c.on_target(1.1, "base_link", p, Q_G)
    assert c.target_window_speed_m_s() == (pytest.approx(0.006 / 0.15), 0.0)


def test_after_the_clock_went_back_the_window_speed_is_not_the_one_read_before(default_ds):
    """Samples at 1.0 and 1.1 s, read; the clock goes back and two samples at 0.5 and 1.1 s at one position give
    the same count and the same newest stamp as before: the speed is still that of the new samples (zero)."""
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.3))
    c.on_target(1.0, "base_link", P_G, Q_G)
    c.on_target(1.1, "base_link", P_G + np.array([0.01, 0.0, 0.0]), Q_G)
    assert c.target_window_speed_m_s()[0] > 0.0
    c.on_target(0.5, "base_link", P_G, Q_G)  # the clock went back: the window starts over
    c.on_target(1.1, "base_link", P_G, Q_G)
    assert c.target_window_speed_m_s()[0] == 0.0


def test_a_still_target_with_alternating_noise_reads_zero_from_the_quarter_means(default_ds):
    """8 samples: the quarters are 2 samples each, and ±1 mm alternating cancels in each pair (the end samples
    alone would read 2 mm over the window)."""
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.3))
    noise = np.array([0.001, 0.0, 0.0])
    for i in range(8):
        c.on_target(i * 0.04, "base_link", P_G + noise * (-1) ** i, Q_G)
    assert c.target_window_speed_m_s() == (0.0, pytest.approx(0.28))


def test_the_window_speed_scales_with_the_motion_down_to_micrometres(default_ds):
    """Speed is linear in the positions: a trajectory scaled by 2⁻²⁰ (exact in binary) reads 2⁻²⁰ times the speed."""
    scale = 2.0 ** -20
    speeds = []
    for s in (1.0, scale):
        c = DsController(default_ds, DsConfig(standoff_hold_s=0.3))
        for i in range(12):
            c.on_target(i * 0.025, "base_link", s * (P_G + np.array([0.004, -0.002, 0.001]) * i ** 1.5), Q_G)
        speeds.append(c.target_window_speed_m_s()[0])
    assert speeds[0] > 0.0
    assert speeds[1] == pytest.approx(scale * speeds[0], rel=1e-12, abs=0.0)


# Stand-off timing on an exact clock: ticks 1/512 s apart, positions and speeds exact in binary.
TICK = 1.0 / 512
P_S = np.array([0.5, 0.0, 0.25])  # a still grasp position (m)
P_FAR = np.array([0.25, 0.0, 0.375])  # the TCP, well behind it
STANDOFF = DsConfig(standoff_m=0.05, standoff_speed_m_s=0.25, standoff_hold_s=0.25, standoff_rate_m_s=0.05)


def _tick(c, t, p=P_S, v=(0.0, 0.0, 0.0)):
    """One target sample with its twist, one TCP pose and one DS step at ``t``; the stand-off after it."""
    c.on_target(t, "base_link", p, Q_G)
    c.on_target_twist(t, "base_link", np.array(v, dtype=float), np.zeros(3))
    c.on_ee_pose(t, "base_link", P_FAR, Q_G)
    out = c.step(t)
    return c.standoff_now_m, out


def test_a_new_controller_waits_for_a_target_with_nothing_held(default_ds):
    c = DsController(default_ds)
    assert c.ds is default_ds
    assert c.state is State.WAITING_FOR_TARGET and c.reason == "no target received yet"
    assert c.ee_pose is None and c.target is None and c.last_relative_pose is None


@pytest.mark.parametrize("have_kernel", [True, False])
def test_the_compiled_tick_is_warmed_up_when_the_controller_is_built(default_ds, monkeypatch, have_kernel):
    warmed = []
    monkeypatch.setattr(ds_controller.ds_step_kernel, "HAVE_KERNEL", have_kernel)
    monkeypatch.setattr(ds_controller.ds_step_kernel, "warm", warmed.append)
    c = DsController(default_ds)
    assert c.compiled is have_kernel
    assert len(warmed) == (1 if have_kernel else 0)
    if have_kernel:
        assert warmed[0] is c.evaluator.kernel_args


def test_the_standoff_holds_one_window_after_the_last_motion_and_a_longer_window_must_fill_first(default_ds):
    c = DsController(default_ds, STANDOFF)
    trace = {}
    for k in range(-256, 257):  # 7.5 s to 8.5 s; the target moves (a 1 m/s twist) only at 8.0 s
        t = 8.0 + k * TICK
        trace[t] = _tick(c, t, v=(1.0, 0.0, 0.0) if k == 0 else (0.0, 0.0, 0.0))[0]
    assert all(s == 0.0 for t, s in trace.items() if t < 8.0)
    assert all(s == 0.05 for t, s in trace.items() if 8.0 <= t < 8.25)  # one whole window after the motion
    assert trace[8.25] == pytest.approx(0.05 - 0.05 * TICK, rel=1e-12)  # then at its rate
    assert trace[8.5] == pytest.approx(0.05 - 0.05 * (0.25 + TICK), rel=1e-12)  # the ticks of 8.25 s to 8.5 s
    c.config = dataclasses.replace(STANDOFF, standoff_hold_s=0.5)  # a longer window: it holds 0.25 s so far
    later = {t: _tick(c, t)[0] for t in (8.5 + k * TICK for k in range(1, 130))}
    assert all(s == trace[8.5] for t, s in later.items() if t < 8.75)  # not closing in until it is full
    assert later[8.75] == pytest.approx(trace[8.5] - 0.05 * TICK, rel=1e-12)


def test_the_standoff_closes_in_once_span_and_rest_reach_the_window_less_1e_9_exactly(default_ds):
    c = DsController(default_ds, dataclasses.replace(STANDOFF, standoff_hold_s=0.5))
    assert _tick(c, 0.0, v=(1.0, 0.0, 0.0))[0] == 0.05  # moving at 0 s: the first sample of the window
    for k in range(1, 256):
        assert _tick(c, k * TICK)[0] == 0.05
    t_full = 0.5 - 1e-9  # the window, to the tolerance: as long since the motion, as long since the first sample
    assert _tick(c, t_full)[0] == pytest.approx(0.05 - 0.05 * (t_full - 255 * TICK), rel=1e-12)


def test_a_twist_above_twice_the_standoff_speed_engages_it_and_exactly_twice_does_not(default_ds):
    c = DsController(default_ds, STANDOFF)  # threshold 0.25 m/s: the twist alone counts from 0.5 m/s
    for k in range(64):
        _tick(c, 8.0 + k * TICK)
    assert _tick(c, 8.125, v=(0.0, 0.5, 0.0))[0] == 0.0
    standoff, out = _tick(c, 8.125 + TICK, v=(0.0, 0.625, 0.0))  # 2.5 × the threshold
    assert standoff == 0.05 and out.reason == "holding 50 mm behind the moving target"


def test_a_window_speed_exactly_at_the_standoff_speed_does_not_engage_it(default_ds):
    c = DsController(default_ds, STANDOFF)
    c.on_target(8.0, "base_link", P_S, Q_G)
    c.on_target(8.25, "base_link", P_S + np.array([0.0625, 0.0, 0.0]), Q_G)
    assert c.target_window_speed_m_s() == (0.25, 0.25)  # 62.5 mm in the 0.25 s window
    c.on_ee_pose(8.25, "base_link", P_FAR, Q_G)
    c.step(8.25)
    assert c.standoff_now_m == 0.0


@pytest.mark.parametrize("compiled", [True, False])
def test_the_standoff_reason_gives_it_in_whole_millimetres(default_ds, compiled):
    c = DsController(default_ds, dataclasses.replace(STANDOFF, standoff_m=0.75))
    c.compiled = compiled
    standoff, out = _tick(c, 8.0, v=(1.0, 0.0, 0.0))
    assert standoff == 0.75
    assert out.state is State.TRACKING and out.reason == "holding 750 mm behind the moving target"


def test_the_window_drops_a_sample_exactly_one_window_older_than_the_next(default_ds):
    c = DsController(default_ds, STANDOFF)
    c.on_target(8.0, "base_link", P_S, Q_G)
    c.on_target(8.25, "base_link", P_S, Q_G)
    c.on_target(8.5, "base_link", P_S + np.array([0.125, 0.0, 0.0]), Q_G)  # 8.0 s is one window before 8.25 s
    assert c.target_window_speed_m_s() == (0.5, 0.25)  # 125 mm from 8.25 s to 8.5 s


def test_the_window_speed_is_recomputed_for_every_new_sample_whatever_the_last_speed_was(default_ds):
    c = DsController(default_ds, DsConfig(standoff_hold_s=0.1))  # a 0.1 s window, filling at 0.05 s
    p0, p1 = np.array([0.5, 0.0, 0.25]), np.array([0.6875, 0.0, 0.25])  # 0.1875 m apart, exactly
    assert c.on_target(1.0, "base_link", p0, Q_G) is None
    assert c.on_target(1.0625, "base_link", p1, Q_G) is None
    assert c.target_window_speed_m_s() == (3.0, 0.0625)  # 0.1875 m in 0.0625 s, after two samples
    assert c.on_target(1.125, "base_link", p1, Q_G) is None
    assert c.target_window_speed_m_s() == (1.5, 0.125)  # 0.1875 m in 0.125 s, after three
