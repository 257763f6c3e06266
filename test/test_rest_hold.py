"""RestHold: a target at rest is handed on at its held mean with a zero twist, a real motion at once.

Fake clock throughout: samples carry their stamps, nothing reads the wall clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.grasp_loop import GraspLoop
from coupled_ds_ros.control.gripper import NullGripper
from coupled_ds_ros.control.rest_hold import LEAVE_DRIFT_FACTOR, RestHold, RestHoldConfig
from coupled_ds_ros.control.target_tracker import TargetTracker, TrackerConfig
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
from coupled_ds_ros.ros import ds_node as dsn
from coupled_ds_ros.ros import ik_params as ikp
from coupled_ds_ros.ros import target_params as tgp
from coupled_ds_ros.sim.fake_vicon import BottleMotion
from coupled_ds_ros.sim.ur5e_sim import DEFAULT_INITIAL_POSITIONS_RAD
from faults.recorder import OSCILLATION_SWING_RAD_S, worst_flips_per_window

P0 = np.array([0.5, 0.1, 0.3])
Q0 = quat.IDENTITY.copy()
RATE_HZ = 100.0  # the Vicon rate of the default bridge set-up


def _feed(hold: RestHold, positions: np.ndarray, t0: float = 0.0, quats: np.ndarray | None = None):
    """Feed samples at RATE_HZ from ``t0``; the outputs (p, q, held) per sample."""
    out = []
    for i, p in enumerate(positions):
        q = Q0 if quats is None else quats[i]
        out.append(hold.update(t0 + i / RATE_HZ, p, q))
    return out


def _still(n: int, rng: np.random.Generator | None = None, sigma_m: float = 0.0) -> np.ndarray:
    noise = np.zeros((n, 3)) if rng is None else sigma_m * rng.standard_normal((n, 3))
    return P0 + noise


def _flicker(n: int, amplitude_m: float = 0.008, period_s: float = 0.2, start: int = 0) -> np.ndarray:
    """The position alternating between P0 and P0 + amplitude along y every half period."""
    t = (start + np.arange(n)) / RATE_HZ
    on = (np.floor(t / (period_s / 2)) % 2).astype(bool)
    return P0 + np.outer(on, [0.0, amplitude_m, 0.0])


def test_a_still_target_with_two_millimetres_of_noise_is_handed_on_nearly_still():
    rng = np.random.default_rng(3)
    hold = RestHold()
    out = _feed(hold, _still(300, rng, 0.002))
    settled = out[60:]  # after the window has filled
    assert all(o.held for o in settled)
    ps = np.array([o.p for o in settled])
    raw_spread = 2 * 3 * 0.002
    # the held pose moves only by deadband re-centres, and stays near the truth
    assert float(np.ptp(ps, axis=0).max()) <= RestHoldConfig().drift_m + 1e-12 < raw_spread / 5
    assert float(np.max(np.linalg.norm(ps - P0, axis=1))) < 0.0015


def test_an_eight_millimetre_flicker_at_5_hz_does_not_move_the_held_pose_even_when_it_starts():
    hold = RestHold()
    before = _feed(hold, _still(100))  # at rest before the flicker
    assert before[-1].held
    out = _feed(hold, _flicker(300, start=100), t0=1.0)
    assert all(o.held for o in out), "the onset of the flicker let the target go"
    ps = np.array([o.p for o in out])
    # the held pose steps (deadband re-centres, one way) toward the flicker's mean, then hardly moves
    assert float(np.ptp(ps[200:], axis=0).max()) < 5e-4  # from two seconds after the onset: a fraction of a mm
    assert float(np.linalg.norm(ps[-1] - (P0 + np.array([0.0, 0.004, 0.0])))) < 0.001
    # while the raw samples jump 8 mm back and forth
    assert float(np.ptp(_flicker(300, start=100)[:, 1])) == pytest.approx(0.008)


def test_the_flicker_onset_needs_the_leave_hysteresis():
    """Without the hysteresis (factor 1) the newer half-window holds more displaced samples for a moment and
    the target is let go: the raw flicker passes, and the twist estimate of it makes the DS back off."""
    import coupled_ds_ros.control.rest_hold as rh

    assert LEAVE_DRIFT_FACTOR > 1.0
    hold = RestHold()
    _feed(hold, _still(100))
    original = rh.LEAVE_DRIFT_FACTOR
    try:
        rh.LEAVE_DRIFT_FACTOR = 1.0
        out = _feed(hold, _flicker(300, start=100), t0=1.0)
    finally:
        rh.LEAVE_DRIFT_FACTOR = original
    assert not all(o.held for o in out)


def test_a_target_that_starts_moving_at_0_1_m_s_is_let_go_once_it_leaves_the_ball():
    hold, cfg = RestHold(), RestHoldConfig()
    _feed(hold, _still(100))
    v = np.array([0.1, 0.0, 0.0])
    moving = P0 + np.outer(np.arange(1, 51) / RATE_HZ, v)
    out = _feed(hold, moving, t0=1.0)
    released = next(i for i, o in enumerate(out) if not o.held)
    assert released / RATE_HZ <= cfg.radius_m / 0.1 + 2 / RATE_HZ  # 0.1 s + two samples
    for o, p in zip(out[released:], moving[released:], strict=True):  # then passed through as measured
        assert not o.held
        np.testing.assert_array_equal(o.p, p)


@pytest.mark.parametrize("speed_m_s", [0.005, 0.01, 0.02])
def test_a_target_at_rest_that_starts_to_creep_slowly_stays_within_its_documented_lag(speed_m_s: float):
    cfg = RestHoldConfig()
    hold = RestHold(cfg)
    assert _feed(hold, _still(100))[-1].held
    t = np.arange(1, 501) / RATE_HZ
    truth = P0 + np.outer(t * speed_m_s, [0.0, 1.0, 0.0])
    out = _feed(hold, truth, t0=1.0)
    assert all(o.held for o in out)  # slower than the leave bound: followed in deadband steps
    lag_bound = speed_m_s * cfg.window_s / 2 + cfg.drift_m + speed_m_s / RATE_HZ
    assert max(float(np.linalg.norm(o.p - p)) for o, p in zip(out, truth, strict=True)) <= lag_bound
    assert float(np.linalg.norm(out[-1].p - P0)) > 0.5 * speed_m_s * 5.0  # it does follow


def test_a_creep_faster_than_the_leave_bound_is_not_held():
    cfg = RestHoldConfig()
    speed = 1.2 * 2 * LEAVE_DRIFT_FACTOR * cfg.drift_m / cfg.window_s  # 20 % above the documented bound
    t = np.arange(400) / RATE_HZ
    out = _feed(RestHold(cfg), P0 + np.outer(t * speed, [1.0, 0.0, 0.0]))
    assert not any(o.held for o in out[60:])


def test_an_orientation_flicker_is_held_and_a_steady_turn_is_not():
    angles = np.where(np.floor(np.arange(300) / 10) % 2, 0.02, 0.0)  # 0.02 rad about z, 5 Hz
    flicker = quat.exp(np.outer(angles / 2, [0.0, 0.0, 1.0]))
    out = _feed(RestHold(), _still(300), quats=flicker)
    qs = np.array([o.q for o in out[60:]])
    assert all(o.held for o in out[60:])
    assert float(np.max(quat.distance(qs, qs[0]))) <= RestHoldConfig().drift_rad + 1e-9
    turning = quat.exp(np.outer(0.2 * np.arange(300) / RATE_HZ / 2, [0.0, 0.0, 1.0]))  # 0.2 rad/s
    assert not any(o.held for o in _feed(RestHold(), _still(300), quats=turning)[60:])


def test_q_and_minus_q_in_the_window_are_one_rotation():
    signs = np.where(np.arange(200) % 2, -1.0, 1.0)
    out = _feed(RestHold(), _still(200), quats=signs[:, None] * Q0)
    assert out[-1].held
    assert float(quat.distance(out[-1].q, Q0)) < 1e-9


def test_window_zero_turns_the_hold_off_and_settings_are_checked():
    rng = np.random.default_rng(0)
    samples = _still(200, rng, 0.002)
    out = _feed(RestHold(RestHoldConfig(window_s=0.0)), samples)
    assert not any(o.held for o in out)
    np.testing.assert_array_equal(np.array([o.p for o in out]), samples)
    with pytest.raises(ValueError, match="radius_m"):
        RestHold(RestHoldConfig(radius_m=-0.01))
    with pytest.raises(ValueError, match="drift_rad"):
        RestHold(RestHoldConfig(drift_rad=math.nan))
    assert "window_s" in (TrackerConfig(rest=RestHoldConfig(window_s=10.0)).problem() or "")


def test_the_tracker_hands_on_the_held_pose_with_a_zero_twist_and_follows_a_teleport_at_once():
    tracker = TargetTracker(TrackerConfig())
    rng = np.random.default_rng(5)
    for i in range(100):
        t = i / RATE_HZ
        r = tracker.update(t, t, P0 + 0.002 * rng.standard_normal(3), Q0, "map")
    assert r.held
    np.testing.assert_array_equal(r.v_grasp_base, np.zeros(3))
    np.testing.assert_array_equal(r.omega_grasp_base, np.zeros(3))
    assert float(np.linalg.norm(tracker.estimator.linear)) > 0.0  # the estimate itself keeps running
    # a sustained jump of 15 cm is re-acquired: handed on as measured, not held at the old mean
    for i in range(100, 120):
        t = i / RATE_HZ
        r = tracker.update(t, t, P0 + np.array([0.15, 0.0, 0.0]), Q0, "map")
    assert tracker.reacquired_count == 1
    assert not r.held and float(np.linalg.norm(r.p_grasp_base - P0 - [0.15, 0.0, 0.0])) < 1e-12


def test_the_shipped_target_node_defaults_enable_the_hold():
    cfg = tgp.tracker_config_from(tgp.default_values()).rest
    assert cfg == RestHoldConfig() and cfg.window_s > 0.0


# ------------------------------------------------------------------------- the whole loop, shipped defaults


def _joint_commands(ds_model, rest_window_s: float, flicker: bool) -> tuple[np.ndarray, np.ndarray]:
    """GraspLoop with the shipped defaults on an arm that follows its command one 4 ms tick late; the bottle
    still, its Vicon position flickering 8 mm every 0.1 s from 1.5 s on (as the fault suite's flicker case)."""
    tv = tgp.default_values() | {"rest_window_s": rest_window_s}
    iv = {s.name: s.default for s in ikp.PARAM_SPECS}
    kin = ikp.kinematics_from(iv, *ikp.configured_urdf(iv))
    loop = GraspLoop(tgp.monitor_from(tv), DsController(ds_model, DsConfig.from_values(
        {s.name: s.default for s in dsn.PARAMS})), ikp.supervisor_from(iv, kin, NullGripper()))
    motion = BottleMotion("static")
    q = np.array(DEFAULT_INITIAL_POSITIONS_RAD, dtype=float)
    dt, t0, pending = 0.004, 1_800_000_000.0, np.zeros(6)
    ts, cmds = [], []
    for k in range(int(4.5 / dt)):
        now, tau = t0 + k * dt, k * dt
        if k % 2 == 0:  # 125 Hz Vicon
            p, q_WO = motion.true_pose_at(tau)
            if flicker and tau >= 1.5 and int(tau / 0.1) % 2:
                p = p + np.array([0.0, 0.008, 0.0])
            loop.on_vicon(now, "map", now, p, q_WO)
        loop.on_joint_state(now, list(UR_JOINT_NAMES), q.tolist(), now)
        cmd = np.nan_to_num(np.asarray(loop.tick(now).command, dtype=float))
        q, pending = q + pending * dt, cmd
        ts.append(tau)
        cmds.append(cmd)
    return np.array(ts), np.array(cmds)


def test_the_loop_does_not_chase_a_flickering_vicon_pose_with_the_shipped_defaults(default_ds):
    t, still = _joint_commands(default_ds, tgp.default_values()["rest_window_s"], flicker=False)
    t, held = _joint_commands(default_ds, tgp.default_values()["rest_window_s"], flicker=True)
    _, chased = _joint_commands(default_ds, 0.0, flicker=True)
    flips = {name: worst_flips_per_window(t, v, OSCILLATION_SWING_RAD_S)
             for name, v in (("still", still), ("held", held), ("chased", chased))}
    assert flips["held"] <= flips["still"], flips  # the flicker adds no reversal
    assert flips["chased"] >= flips["still"] + 3, flips  # without the hold the arm follows the flicker


def test_a_target_creeping_from_the_start_faster_than_the_entry_bound_is_not_taken_for_rest():
    """Entry needs the half-window means within drift_m (a creep below 2 drift_m/window_s = 8 mm/s); only a
    target already held is kept up to LEAVE_DRIFT_FACTOR times that."""
    cfg = RestHoldConfig()
    speed = 1.5 * 2 * cfg.drift_m / cfg.window_s  # 12 mm/s: above the entry bound, below the leave bound
    assert speed < 2 * LEAVE_DRIFT_FACTOR * cfg.drift_m / cfg.window_s
    t = np.arange(400) / RATE_HZ
    out = _feed(RestHold(cfg), P0 + np.outer(t * speed, [0.0, 0.0, 1.0]))
    assert not any(o.held for o in out)


def test_an_orientation_spread_beyond_radius_rad_is_not_rest_even_when_its_mean_is_still():
    signs = np.where(np.arange(200) % 2, -1.0, 1.0)  # ±0.06 rad about x on alternate samples
    spread = quat.exp(np.outer(signs * 0.06 / 2, [1.0, 0.0, 0.0]))
    assert not any(o.held for o in _feed(RestHold(), _still(200), quats=spread))
    small = quat.exp(np.outer(signs * 0.04 / 2, [1.0, 0.0, 0.0]))  # within the 0.05 rad ball
    assert _feed(RestHold(), _still(200), quats=small)[-1].held


def test_a_target_at_rest_that_starts_to_turn_slowly_is_followed_in_orientation():
    cfg = RestHoldConfig()
    hold = RestHold(cfg)
    assert _feed(hold, _still(100))[-1].held
    rate = 0.01  # rad/s about z
    t = np.arange(1, 501) / RATE_HZ
    truth = quat.exp(np.outer(rate * t / 2, [0.0, 0.0, 1.0]))
    out = _feed(hold, _still(500), t0=1.0, quats=truth)
    assert all(o.held for o in out)
    lag_bound = rate * cfg.window_s / 2 + cfg.drift_rad + rate / RATE_HZ
    assert max(float(quat.distance(o.q, q)) for o, q in zip(out, truth, strict=True)) <= lag_bound


def test_no_deadband_offset_stays_behind_a_bottle_at_rest():
    """A still bottle whose pose shifts by 1.5 mm (inside the 2 mm deadband, so no re-centre): the held pose
    walks to it at FOLLOW_M_S instead of staying 1.5 mm off for good."""
    from coupled_ds_ros.control.rest_hold import FOLLOW_M_S

    hold = RestHold()
    _feed(hold, _still(100))
    shift = np.array([0.0015, 0.0, 0.0])
    out = _feed(hold, _still(200) + shift, t0=1.0)
    assert all(o.held for o in out)
    offsets = np.array([float(np.linalg.norm(o.p - P0 - shift)) for o in out])
    assert offsets[0] > 0.0014 and offsets[-1] < 1e-9  # from 1.5 mm off to on the bottle
    assert np.abs(np.diff(offsets)).max() <= FOLLOW_M_S / RATE_HZ + 1e-12  # walked, never jumped
