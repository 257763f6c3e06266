"""DsController's stand-off behind a moving target, judged on the average speed over a window (fake clock).

The target is fed as target_node feeds it: Vicon frames at 100 Hz through the TargetTracker (position and
twist estimate), with white position noise of the size the physics trials draw (up to 1 mm per axis).
"""

from __future__ import annotations

import numpy as np

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.rest_hold import RestHoldConfig
from coupled_ds_ros.control.target_tracker import TargetTracker, TrackerConfig
from coupled_ds_ros.core import quaternion as quat

P_O = np.array([0.7, 0.0, 0.1])  # bottle position, base frame (m)
P_E = np.array([0.45, 0.0, 0.3])  # TCP, well behind the grasp (m)
Q_E = np.array([0.0, -np.sqrt(0.5), np.sqrt(0.5), 0.0])


class Feed:
    """One target_node-like feed on one clock (s)."""

    def __init__(self, ctrl: DsController) -> None:
        self.ctrl, self.tracker, self.t0 = ctrl, TargetTracker(TrackerConfig()), 100.0  # (0 = unstamped)

    def run(self, path, duration_s: float, noise_m: float, seed: int = 0) -> list[tuple[float, float]]:
        """Feed ``path(τ) -> p_O`` (τ from this call's start) for ``duration_s`` (Vicon 100 Hz, DS 500 Hz);
        (τ, stand-off m) per DS tick."""
        out = run(self.ctrl, self.tracker, self.t0, path, duration_s, noise_m, seed)
        self.t0 += duration_s
        return out


def run(ctrl: DsController, tracker: TargetTracker, t0: float, path, duration_s: float, noise_m: float,
        seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(round(duration_s / 0.002)):
        tau = k * 0.002
        t = t0 + tau
        if k % 5 == 0:
            p = path(tau) + noise_m * rng.standard_normal(3)
            r = tracker.update(t, t, p, quat.IDENTITY, "map")
            assert r.accepted
            ctrl.on_target(t, "base_link", r.p_grasp_base, r.q_grasp_base)
            ctrl.on_target_twist(t, "base_link", r.v_grasp_base, r.omega_grasp_base)
        ctrl.on_ee_pose(t, "base_link", P_E, Q_E)
        ctrl.step(t)
        out.append((tau, ctrl.standoff_now_m))
    return out


def test_standoff_is_released_for_a_still_bottle_under_one_millimetre_of_vicon_noise(default_ds) -> None:
    # The bottle was carried (stand-off engaged), then stands still under 1 mm noise: the instantaneous
    # twist estimate of a still bottle then exceeds half the 0.03 m/s threshold in ~40 % of the frames.
    ctrl = DsController(default_ds, DsConfig())
    feed = Feed(ctrl)
    feed.run(lambda t: P_O + np.array([0.0, 0.1 * t, 0.0]), 1.0, 0.0)
    cfg = ctrl.config
    assert ctrl.standoff_now_m == cfg.standoff_m == 0.05  # the default
    still = P_O + np.array([0.0, 0.1, 0.0])
    trace = feed.run(lambda t: still, 3.0, 0.001, seed=3)
    released = [t for t, s in trace if s == 0.0]
    assert released, "the stand-off never shrank to zero"
    # the twist estimate of the stopped carry decays below 0.06 m/s (~0.2 s), then one rested window (0.3 s),
    # then 5 cm at 0.05 m/s (1 s); and it never snapped back once released
    assert released[0] <= 0.2 + cfg.standoff_hold_s + cfg.standoff_m / cfg.standoff_rate_m_s + 0.1
    assert all(s == 0.0 for t, s in trace if t >= released[0])


def test_standoff_engages_within_a_tenth_of_a_second_when_the_bottle_is_picked_up(default_ds) -> None:
    ctrl = DsController(default_ds, DsConfig())
    feed = Feed(ctrl)
    feed.run(lambda t: P_O, 1.0, 0.001)
    assert ctrl.standoff_now_m == 0.0  # a bottle standing from the start: no stand-off
    trace = feed.run(lambda t: P_O + np.array([0.0, 0.0, 0.15 * t]), 0.5, 0.001, seed=1)  # lifted at 0.15 m/s
    engaged = [t for t, s in trace if s == ctrl.config.standoff_m]
    assert engaged and engaged[0] <= 0.1


def test_standoff_is_released_under_two_millimetres_of_noise_at_200_hz(default_ds) -> None:
    """grasp_sim's noisy scenario (2 mm per axis, 200 Hz): the window's end samples alone read a still bottle
    as moving faster than 0.03 m/s in about 2 % of the frames; the quarter means do not, so it lets go."""
    ctrl = DsController(default_ds, DsConfig())
    # the rest hold off (rest_window_s = 0): this is about the DS's own estimate from raw, noisy poses
    tracker, rng = TargetTracker(TrackerConfig(rest=RestHoldConfig(window_s=0.0))), np.random.default_rng(11)
    t0, dt_ds, end_sample_fast, frames = 100.0, 0.001, 0, 0
    trace = []
    ends: list[np.ndarray] = []
    for k in range(4000):  # 4 s: carried for 1 s at 0.1 m/s, then still
        tau = k * dt_ds
        t = t0 + tau
        if k % 5 == 0:
            truth = P_O + np.array([0.0, 0.1 * min(tau, 1.0), 0.0])
            r = tracker.update(t, t, truth + 0.002 * rng.standard_normal(3), quat.IDENTITY, "map")
            assert r.accepted
            ctrl.on_target(t, "base_link", r.p_grasp_base, r.q_grasp_base)
            ctrl.on_target_twist(t, "base_link", r.v_grasp_base, r.omega_grasp_base)
            ends.append(r.p_grasp_base)
            if tau > 1.5:  # still: what the end samples of a 0.3 s window would say
                frames += 1
                end_sample_fast += float(np.linalg.norm(ends[-1] - ends[-61])) / 0.3 > 0.03
        ctrl.on_ee_pose(t, "base_link", P_E, Q_E)
        ctrl.step(t)
        trace.append((tau, ctrl.standoff_now_m))
    assert end_sample_fast / frames > 0.005  # the old estimate would have held the stand-off
    released = [tau for tau, s in trace if tau > 1.0 and s == 0.0]
    assert released and released[0] < 1.0 + 0.3 + 0.3 + 1.0 + 0.2
    assert all(s == 0.0 for tau, s in trace if tau >= released[0])


def test_the_window_speed_of_a_steady_motion_is_its_speed(default_ds) -> None:
    ctrl = DsController(default_ds, DsConfig())
    for k in range(200):  # 200 Hz, 0.04 m/s along x for 1 s
        t = 100.0 + k * 0.005
        ctrl.on_target(t, "base_link", P_O + np.array([0.04 * (t - 100.0), 0.0, 0.0]), quat.IDENTITY)
    speed, span = ctrl.target_window_speed_m_s()
    assert abs(speed - 0.04) < 1e-9 and span >= ctrl.config.standoff_hold_s - 0.005
