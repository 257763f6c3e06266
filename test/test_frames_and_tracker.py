"""Moving-target math (docs/design.md §2.8) and the Vicon filtering pipeline (docs/design.md §4), without ROS."""

import math

import numpy as np
import pytest

from coupled_ds_ros.control.target_tracker import (
    DropReason,
    GateDecision,
    OutlierGate,
    StalenessMonitor,
    TargetTracker,
    TrackerConfig,
    TwistEstimator,
    validate_pose,
)
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.frames import (
    RigidTransform,
    compose_grasp_pose,
    pose_in_grasp_frame,
    twist_in_grasp_frame,
    twist_to_base,
)

RNG_SEED = 7


def _same_rotation(q1, q2, tol=1e-12):
    return float(quat.distance(q1, q2)) < tol


def _random_transform(rng):
    return RigidTransform(rng.normal(size=3), quat.random_uniform(1, rng)[0])


# ------------------------------------------------------------------------------ transforms


def test_compose_grasp_pose_equals_homogeneous_matrix_product():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        T_bW, T_WO, T_OG = (_random_transform(rng) for _ in range(3))
        p, q = compose_grasp_pose(T_bW, T_WO.p, T_WO.q, T_OG)
        M = T_bW.matrix() @ T_WO.matrix() @ T_OG.matrix()
        np.testing.assert_allclose(p, M[:3, 3], atol=1e-12)
        np.testing.assert_allclose(quat.to_matrix(q), M[:3, :3], atol=1e-12)


def test_rigid_transform_inverse_and_apply_round_trip():
    rng = np.random.default_rng(RNG_SEED)
    T = _random_transform(rng)
    points = rng.normal(size=(5, 3))
    np.testing.assert_allclose(T.inverse().apply(T.apply(points)), points, atol=1e-12)
    ident = T.compose(T.inverse())
    np.testing.assert_allclose(ident.p, 0.0, atol=1e-12)
    assert _same_rotation(ident.q, quat.IDENTITY)


def test_pose_into_grasp_frame_and_back_is_identity():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        p_G, p_E = rng.normal(size=(2, 3))
        q_G, q_E = quat.random_uniform(2, rng)
        x_rel, q_rel = pose_in_grasp_frame(p_E, q_E, p_G, q_G)
        back = RigidTransform(p_G, q_G).compose(RigidTransform(x_rel, q_rel))
        np.testing.assert_allclose(back.p, p_E, atol=1e-12)
        np.testing.assert_allclose(back.q, q_E, atol=1e-12)  # same sign too: q_G ⊗ q̄_G ⊗ q_E


def test_grasp_pose_itself_maps_to_origin_and_identity_for_either_sign():
    rng = np.random.default_rng(RNG_SEED)
    p_G = rng.normal(size=3)
    q_G = quat.random_uniform(1, rng)[0]
    for q_E in (q_G, -q_G):
        x_rel, q_rel = pose_in_grasp_frame(p_G, q_E, p_G, q_G)
        np.testing.assert_allclose(x_rel, 0.0, atol=1e-15)
        assert quat.angle(q_rel) < 1e-7


def test_pose_in_grasp_frame_accepts_lists():
    x_rel, q_rel = pose_in_grasp_frame([1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                                       [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])
    # G rotated +90° about z: the base x axis is G's −y axis.
    np.testing.assert_allclose(x_rel, [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(q_rel, [math.sqrt(0.5), 0.0, 0.0, -math.sqrt(0.5)], atol=1e-12)


def _moving_scene(t):
    """Grasp frame and relative pose both moving (analytic), plus their exact rates at t."""
    v0, a0 = np.array([0.2, -0.1, 0.05]), np.array([0.3, 0.1, -0.2])
    w_G = np.array([0.4, -0.7, 0.9])  # world-frame, constant
    q_G0 = quat.normalize(np.array([0.8, 0.1, -0.3, 0.5]))
    p_G = np.array([0.5, 0.1, 0.2]) + v0 * t + 0.5 * a0 * t**2
    q_G = quat.mul(quat.exp(0.5 * w_G * t), q_G0)
    xd_rel, xa_rel = np.array([-0.1, 0.3, 0.2]), np.array([0.05, -0.4, 0.1])
    w_rel = np.array([-0.5, 0.2, 1.1])  # world-frame ω′ of q′, in G coordinates, constant
    q_rel0 = quat.normalize(np.array([0.3, -0.6, 0.2, 0.7]))
    x_rel = np.array([0.2, -0.15, 0.3]) + xd_rel * t + 0.5 * xa_rel * t**2
    q_rel = quat.mul(quat.exp(0.5 * w_rel * t), q_rel0)
    rates = dict(v_G=v0 + a0 * t, w_G=w_G, xdot_rel=xd_rel + xa_rel * t, w_rel=w_rel)
    return p_G, q_G, x_rel, q_rel, rates


def _composed_ee(t):
    p_G, q_G, x_rel, q_rel, _ = _moving_scene(t)
    T_E = RigidTransform(p_G, q_G).compose(RigidTransform(x_rel, q_rel))
    return T_E.p, T_E.q


def test_twist_to_base_matches_finite_differences_when_object_and_relative_pose_move():
    for t in (0.0, 0.37, 1.3):
        p_G, q_G, _, _, r = _moving_scene(t)
        p_E, _ = _composed_ee(t)
        v_E, w_E = twist_to_base(r["xdot_rel"], r["w_rel"], p_E, p_G, q_G, r["v_G"], r["w_G"])
        d = 1e-6
        (p1, q1), (p0, q0) = _composed_ee(t + d), _composed_ee(t - d)
        np.testing.assert_allclose(v_E, (p1 - p0) / (2 * d), atol=1e-7)
        np.testing.assert_allclose(w_E, 2 * quat.log(quat.mul(q1, quat.conj(q0))) / (2 * d), atol=1e-7)


def test_twist_to_base_without_target_twist_lags_a_moving_target():
    """The feedforward matters: dropping (v_G, ω_G) gives a wrong end-effector twist."""
    t = 0.37
    p_G, q_G, _, _, r = _moving_scene(t)
    p_E, _ = _composed_ee(t)
    v_E, _ = twist_to_base(r["xdot_rel"], r["w_rel"], p_E, p_G, q_G, np.zeros(3), np.zeros(3))
    d = 1e-6
    v_true = (_composed_ee(t + d)[0] - _composed_ee(t - d)[0]) / (2 * d)
    assert np.linalg.norm(v_E - v_true) > 0.1


def test_twist_in_grasp_frame_inverts_twist_to_base():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        xd, wr, p_E, p_G, v_G, w_G = rng.normal(size=(6, 3))
        q_G = quat.random_uniform(1, rng)[0]
        v_E, w_E = twist_to_base(xd, wr, p_E, p_G, q_G, v_G, w_G)
        xd2, wr2 = twist_in_grasp_frame(v_E, w_E, p_E, p_G, q_G, v_G, w_G)
        np.testing.assert_allclose(xd2, xd, atol=1e-12)
        np.testing.assert_allclose(wr2, wr, atol=1e-12)


# ------------------------------------------------------------------------------ validation

P_OK = np.array([0.5, 0.0, 0.1])


def _v(x, y, z):
    return np.array([x, y, z], dtype=float)


@pytest.mark.parametrize(
    ("p", "q", "reason"),
    [
        ([np.nan, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0], DropReason.NON_FINITE),
        ([0.5, np.inf, 0.1], [1.0, 0.0, 0.0, 0.0], DropReason.NON_FINITE),
        (P_OK, [1.0, np.nan, 0.0, 0.0], DropReason.NON_FINITE),  # one NaN: corruption, not occlusion
        (P_OK, [-np.inf, 0.0, 0.0, 0.0], DropReason.NON_FINITE),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], DropReason.OCCLUDED),  # the SDK's cleared output
        ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], DropReason.OCCLUDED),  # OPT4SMART (docs/design.md §5.4)
        ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], DropReason.OCCLUDED),  # SDK header: [1,0,0,0] in x,y,z,w
        ([0.0, 0.0, 0.0], [np.nan] * 4, DropReason.OCCLUDED),  # zero q through tf2::setRotation → NaN
        ([-0.0, 0.0, -0.0], [1.0, 0.0, 0.0, 0.0], DropReason.OCCLUDED),
        (P_OK, [np.nan] * 4, DropReason.OCCLUDED),  # motion_capture_tracking: orientation unknown
        (P_OK, [0.0, 0.0, 0.0, 0.0], DropReason.ZERO_QUATERNION),
        (P_OK, [1e-9, 0.0, 0.0, 0.0], DropReason.ZERO_QUATERNION),
        (P_OK, [0.5, 0.0, 0.0, 0.0], DropReason.NON_UNIT_QUATERNION),
        (P_OK, [1.0, 1.0, 0.0, 0.0], DropReason.NON_UNIT_QUATERNION),
    ],
)
def test_validate_pose_rejects_bad_pose_with_reason(p, q, reason):
    check = validate_pose(p, q, unit_tolerance=0.05)
    assert not check.ok
    assert check.reason is reason
    assert check.p is None and check.q is None


def test_validate_pose_calls_the_identity_at_the_exact_origin_occlusion_but_accepts_it_a_micron_away():
    """The old rule (occlusion = all four quaternion components 0) accepted OPT4SMART's occluded segment."""
    assert validate_pose([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]).reason is DropReason.OCCLUDED
    check = validate_pose([1e-6, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    assert check.ok
    np.testing.assert_array_equal(check.q, [1.0, 0.0, 0.0, 0.0])


def test_validate_pose_occlusion_position_follows_the_bridge_map_offset():
    """OPT4SMART with map_xyz set reports an occluded segment at exactly map_xyz, not at the origin."""
    occ = [0.25, -1.5, 0.0]
    assert validate_pose(occ, [1.0, 0.0, 0.0, 0.0], occluded_position=occ).reason is DropReason.OCCLUDED
    assert validate_pose([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], occluded_position=occ).ok


def test_validate_pose_normalises_small_norm_error_and_keeps_sign():
    q = np.array([-0.5, 0.5, 0.5, 0.5]) * 1.02
    check = validate_pose(P_OK, q, unit_tolerance=0.05)
    assert check.ok
    assert np.linalg.norm(check.q) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(check.q, [-0.5, 0.5, 0.5, 0.5], atol=1e-15)


# ---------------------------------------------------------------------------- outlier gate

Q_I = quat.IDENTITY


def _gate():
    return OutlierGate(max_speed_m_s=2.0, max_angular_speed_rad_s=6.0, slack_m=0.01, slack_rad=0.05,
                       reacquire_samples=5)


def test_gate_accepts_physically_possible_motion():
    gate = _gate()
    dt = 0.005
    for k in range(100):  # 1.5 m/s and 5 rad/s: inside the limits
        q = quat.exp(0.5 * np.array([0.0, 0.0, 5.0]) * k * dt)
        assert gate.check(k * dt, np.array([1.5 * k * dt, 0.0, 0.0]), q) is GateDecision.ACCEPTED


def test_gate_rejects_single_position_spike_and_keeps_tracking():
    gate = _gate()
    assert gate.check(0.000, P_OK, Q_I) is GateDecision.ACCEPTED
    assert gate.check(0.005, P_OK + _v(0.3, 0.0, 0.0), Q_I) is GateDecision.REJECTED  # 60 m/s
    assert gate.check(0.010, P_OK + _v(0.001, 0.0, 0.0), Q_I) is GateDecision.ACCEPTED


def test_gate_rejects_orientation_flip():
    gate = _gate()
    gate.check(0.0, P_OK, Q_I)
    flipped = quat.exp(0.5 * np.array([math.pi / 2, 0.0, 0.0]))  # 90° in 5 ms
    assert gate.check(0.005, P_OK, flipped) is GateDecision.REJECTED


def test_gate_reacquires_after_sustained_consistent_new_pose():
    gate = _gate()
    gate.check(0.0, P_OK, Q_I)
    new_p = P_OK + _v(0.0, 0.4, 0.0)
    decisions = [gate.check(0.005 * (k + 1), new_p + _v(0.0005 * k, 0.0, 0.0), Q_I) for k in range(6)]
    assert decisions[:4] == [GateDecision.REJECTED] * 4
    assert decisions[4] is GateDecision.REACQUIRED  # the 5th consistent sample
    assert decisions[5] is GateDecision.ACCEPTED  # tracking around the new place
    assert gate.check(0.035, P_OK, Q_I) is GateDecision.REJECTED  # the old place is now the jump


def test_gate_reports_reacquire_when_a_reachable_jump_continues_the_rejected_samples():
    """A jump that becomes reachable after a few rejections is still a discontinuity, not motion."""
    gate = _gate()
    gate.check(0.0, P_OK, Q_I)
    new_p = P_OK + _v(0.0, 0.045, 0.0)  # reachable at 2 m/s (+1 cm slack) after 17.5 ms
    decisions = [gate.check(0.005 * (k + 1), new_p, Q_I) for k in range(4)]
    assert decisions == [GateDecision.REJECTED] * 3 + [GateDecision.REACQUIRED]


def test_gate_rejects_marker_swaps_interleaved_with_the_true_pose():
    gate = _gate()
    rng = np.random.default_rng(RNG_SEED)
    for k in range(200):  # every other sample a wrong solution 0.2-1 m away, in random directions
        t = 0.005 * k
        if k % 2:
            p = P_OK + rng.choice([-1.0, 1.0], size=3) * rng.uniform(0.2, 1.0, size=3)
            assert gate.check(t, p, Q_I) is GateDecision.REJECTED
        else:
            assert gate.check(t, P_OK, Q_I) is GateDecision.ACCEPTED


def test_gate_never_reacquires_scattered_outliers_out_of_reach():
    gate = _gate()
    rng = np.random.default_rng(RNG_SEED)
    gate.check(0.0, P_OK, Q_I)
    for k in range(1, 200):  # 1 s of garbage 5-10 m away: farther than 2 m/s can go, never consistent
        p = P_OK + rng.choice([-1.0, 1.0], size=3) * rng.uniform(5.0, 10.0, size=3)
        assert gate.check(0.005 * k, p, Q_I) is GateDecision.REJECTED


def test_gate_accepts_a_big_move_after_a_long_enough_gap():
    gate = _gate()
    gate.check(0.0, P_OK, Q_I)
    assert gate.check(0.5, P_OK + _v(0.8, 0.0, 0.0), Q_I) is GateDecision.ACCEPTED  # 1.6 m/s over 0.5 s


def test_gate_rejects_reacquire_samples_below_two():
    with pytest.raises(ValueError, match="reacquire_samples"):
        OutlierGate(reacquire_samples=1)


# -------------------------------------------------------------------------- twist estimator


def _feed(est, ts, pose_fn):
    for t in ts:
        p, q = pose_fn(t)
        est.update(t, p, q)


def test_estimator_is_exact_for_constant_linear_and_angular_velocity():
    v = np.array([0.3, -0.2, 0.1])
    w = np.array([0.5, 1.0, -0.8])
    q0 = quat.normalize(np.array([0.9, 0.1, 0.3, -0.2]))
    est = TwistEstimator(cutoff_hz=5.0)
    _feed(est, np.arange(0.0, 1.5, 0.005), lambda t: (P_OK + v * t, quat.mul(quat.exp(0.5 * w * t), q0)))
    # 1.5 s ≫ 1/(2π·5 Hz) = 32 ms: the start-up transient is gone.
    np.testing.assert_allclose(est.linear, v, atol=1e-9)
    np.testing.assert_allclose(est.angular, w, atol=1e-9)


def test_estimator_is_exact_with_irregular_sample_spacing():
    rng = np.random.default_rng(RNG_SEED)
    ts = np.cumsum(rng.uniform(0.001, 0.009, size=400))  # jittered stamps, the poses match them
    v, w = np.array([-0.25, 0.05, 0.2]), np.array([0.0, 0.0, 2.0])
    est = TwistEstimator(cutoff_hz=5.0)
    _feed(est, ts, lambda t: (v * t, quat.exp(0.5 * w * t)))
    np.testing.assert_allclose(est.linear, v, atol=1e-9)
    np.testing.assert_allclose(est.angular, w, atol=1e-9)


def test_estimator_ignores_quaternion_sign_flips():
    w = np.array([0.0, 1.2, 0.0])
    est = TwistEstimator(cutoff_hz=5.0)
    _feed(est, np.arange(0.0, 1.0, 0.005),
          lambda t: (P_OK, quat.exp(0.5 * w * t) * (-1.0 if int(t / 0.005) % 2 else 1.0)))
    np.testing.assert_allclose(est.angular, w, atol=1e-9)


def test_estimator_goes_to_zero_when_object_stops():
    v = np.array([0.3, 0.0, 0.0])
    w = np.array([0.0, 0.0, 1.0])
    t_stop = 1.0

    def pose(t):
        s = min(t, t_stop)
        return P_OK + v * s, quat.exp(0.5 * w * s)

    est = TwistEstimator(cutoff_hz=5.0)
    _feed(est, np.arange(0.0, t_stop + 0.005, 0.005), pose)
    assert np.linalg.norm(est.linear) > 0.2  # moving
    _feed(est, np.arange(t_stop + 0.005, t_stop + 0.4, 0.005), pose)
    # ~12 time constants after the stop: (1 + 12.6) e^-12.6 ≈ 5e-5 of the speed is left.
    assert np.linalg.norm(est.linear) < 3e-5
    assert np.linalg.norm(est.angular) < 1e-4


def test_estimator_time_constant_follows_cutoff():
    f_c = 2.0
    est = TwistEstimator(cutoff_hz=f_c)
    tau = 1.0 / (2 * math.pi * f_c)
    dt = 0.001
    ts = np.arange(0.0, tau + dt / 2, dt)
    _feed(est, ts, lambda t: (np.array([t, 0.0, 0.0]), Q_I))  # 1 m/s step at t = 0
    # The raw rate is exact from the first difference on; two cascaded stages with ts[-1] ≈ τ:
    n = len(ts) - 1
    alpha = 1.0 - math.exp(-dt / tau)
    stage2_exact = 1.0 - (1.0 - alpha) ** n * (1.0 + n * alpha)  # discrete form of the line below
    assert est.linear[0] == pytest.approx(stage2_exact, abs=1e-9)
    assert est.linear[0] == pytest.approx(1.0 - 2.0 * math.exp(-1.0), abs=0.01)  # 1 − (1 + t/τ) e^{−t/τ}


def test_estimator_smooths_position_noise():
    rng = np.random.default_rng(RNG_SEED)
    v = np.array([0.2, 0.0, 0.0])
    sigma = 0.0005  # Vicon-class noise
    est = TwistEstimator(cutoff_hz=5.0)
    errors = []
    for t in np.arange(0.0, 3.0, 0.005):
        est.update(t, v * t + sigma * rng.standard_normal(3), Q_I)
        if t > 0.5:
            errors.append(est.linear - v)
    raw_sigma = math.sqrt(2) * sigma / 0.005  # a plain finite difference: 0.14 m/s per axis
    # Second order: ≈ 0.02 of it (a single first-order stage would leave ≈ 0.1).
    assert np.sqrt(np.mean(np.square(errors))) < 0.04 * raw_sigma


def test_estimator_drops_duplicate_and_out_of_order_stamps():
    est = TwistEstimator(cutoff_hz=5.0)
    v = np.array([0.1, 0.0, 0.0])
    _feed(est, np.arange(0.0, 1.0, 0.005), lambda t: (v * t, Q_I))
    before = est.linear
    t_last = 0.995
    assert est.update(t_last, P_OK, Q_I) is False  # duplicate stamp, different (bad) content
    assert est.update(t_last - 0.1, P_OK, Q_I) is False  # out of order
    np.testing.assert_array_equal(est.linear, before)
    assert est.update(t_last + 0.005, v * (t_last + 0.005), Q_I) is True
    np.testing.assert_allclose(est.linear, v, rtol=1e-6)


def test_estimator_restarts_from_zero_after_a_long_gap():
    est = TwistEstimator(cutoff_hz=5.0, reset_gap_s=0.2)
    _feed(est, np.arange(0.0, 0.5, 0.005), lambda t: (np.array([0.3 * t, 0.0, 0.0]), Q_I))
    assert est.update(1.5, np.array([5.0, 0.0, 0.0]), Q_I)  # 1 s gap, far away
    np.testing.assert_array_equal(est.linear, 0.0)
    np.testing.assert_array_equal(est.angular, 0.0)


# ------------------------------------------------------------------------------ staleness


def test_staleness_monitor_times_out():
    mon = StalenessMonitor(timeout_s=0.2)
    assert mon.is_stale(0.0) and mon.age_s(0.0) == math.inf  # nothing received yet
    mon.mark_good(10.0)
    assert not mon.is_stale(10.15)
    assert mon.is_stale(10.25)
    mon.mark_good(10.3)
    assert not mon.is_stale(10.4)


# ------------------------------------------------------------------------------- pipeline


def _tracker(**kw):
    T_bW = RigidTransform([0.1, -0.2, 0.0], quat.exp(0.5 * np.array([0.0, 0.0, 0.3])))
    T_OG = RigidTransform([0.0, 0.0, 0.05], [math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0])
    return TargetTracker(TrackerConfig(T_bW=T_bW, T_OG=T_OG, **{"reacquire_samples": 5, **kw}))


T0 = 1000.0  # receiver clock at the first sample (s); stamps equal receipt times unless a test says otherwise


def _recv(tr, t, p, q=Q_I, stamp=None, frame="map"):
    """One sample received at T0 + t, stamped T0 + t (or ``stamp``), in ``frame``."""
    return tr.update(T0 + t, T0 + t if stamp is None else stamp, p, q, frame)


def test_tracker_counts_every_drop_reason_and_accepts_good_poses():
    tr = _tracker()
    assert _recv(tr, 0.000, P_OK).accepted
    assert _recv(tr, 0.005, [np.nan, 0, 0]).reason is DropReason.NON_FINITE
    assert _recv(tr, 0.010, [0, 0, 0]).reason is DropReason.OCCLUDED
    assert _recv(tr, 0.015, P_OK, [0, 0, 0, 0]).reason is DropReason.ZERO_QUATERNION
    assert _recv(tr, 0.020, P_OK, [2.0, 0, 0, 0]).reason is DropReason.NON_UNIT_QUATERNION
    assert _recv(tr, 0.021, P_OK, stamp=T0).reason is DropReason.STAMP_NOT_INCREASING
    assert _recv(tr, 0.022, P_OK, frame="vicon/world").reason is DropReason.WRONG_FRAME
    assert _recv(tr, 0.023, P_OK, stamp=0.0).reason is DropReason.UNSTAMPED
    assert _recv(tr, 0.024, P_OK, stamp=T0 + 3600.0).reason is DropReason.STAMP_IN_FUTURE
    assert _recv(tr, 0.025, P_OK, stamp=T0 - 60.0).reason is DropReason.STAMP_TOO_OLD
    assert _recv(tr, 0.026, P_OK + _v(1.0, 0, 0)).reason is DropReason.OUTLIER
    assert _recv(tr, 0.030, P_OK).accepted
    assert tr.accepted_count == 2
    assert dict(tr.dropped) == {
        "non_finite": 1, "occluded": 1, "zero_quaternion": 1, "non_unit_quaternion": 1,
        "stamp_not_increasing": 1, "wrong_frame": 1, "unstamped": 1, "stamp_in_future": 1, "stamp_too_old": 1,
        "outlier": 1,
    }


@pytest.mark.parametrize(
    "q_occluded", [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [np.nan] * 4],
    ids=["identity", "sdk_doc_x1", "zeros", "nan"],
)
def test_tracker_never_reacquires_a_sustained_occlusion_and_keeps_the_last_good_target(q_occluded):
    """2 s of OPT4SMART occlusion (200 Hz, 400 identical samples: 40 re-acquire tracks' worth)."""
    tr = _tracker(reacquire_samples=10)
    for k in range(20):
        last = _recv(tr, 0.005 * k, P_OK)
    results = [_recv(tr, 0.1 + 0.005 * k, [0.0, 0.0, 0.0], q_occluded) for k in range(400)]
    assert all(r.reason is DropReason.OCCLUDED for r in results)
    assert tr.reacquired_count == 0 and tr.dropped["occluded"] == 400
    assert tr.age_s(T0 + 2.1) == pytest.approx(2.1 - 0.095)  # the node's timeout sees no good pose
    back = _recv(tr, 2.2, P_OK)  # the bottle comes back where it was: accepted, no re-acquire
    assert back.accepted and not back.reacquired
    np.testing.assert_allclose(back.p_grasp_base, last.p_grasp_base, atol=1e-12)


def test_tracker_drops_motion_capture_tracking_unknown_orientation_as_occlusion():
    tr = _tracker()
    _recv(tr, 0.0, P_OK)
    results = [_recv(tr, 0.005 * (k + 1), P_OK + _v(0.001 * k, 0, 0), [np.nan] * 4) for k in range(50)]
    assert all(r.reason is DropReason.OCCLUDED for r in results) and tr.reacquired_count == 0


def test_tracker_refuses_a_stamp_an_hour_ahead_and_keeps_the_real_stream():
    """One pose stamped 1 h ahead used to pass the gate from anywhere and lock the stream out."""
    tr = _tracker()
    for k in range(10):
        _recv(tr, 0.005 * k, P_OK)
    spoof = _recv(tr, 0.05, P_OK + _v(0.3, 0.0, 0.0), stamp=T0 + 0.05 + 3600.0)
    assert spoof.reason is DropReason.STAMP_IN_FUTURE
    real = [_recv(tr, 0.055 + 0.005 * k, P_OK) for k in range(20)]
    assert all(r.accepted for r in real)


def test_tracker_gate_uses_receipt_time_so_a_future_stamp_within_the_skew_cannot_widen_the_jump_bound():
    """Stamped 0.45 s ahead (inside the 0.5 s skew): by the stamps 1.37 m would be reachable, by receipt
    time 5 ms passed, so a 0.5 m jump is an outlier."""
    tr = _tracker(reacquire_samples=50)
    for k in range(10):
        _recv(tr, 0.005 * k, P_OK)
    jump = _recv(tr, 0.05, P_OK + _v(0.5, 0.0, 0.0), stamp=T0 + 0.05 + 0.45)
    assert jump.reason is DropReason.OUTLIER


def test_tracker_outliers_with_stamps_ahead_never_lock_out_the_real_stream():
    """A second source 0.3 s ahead and 0.4 m away, interleaved: its poses are outliers; real ones pass."""
    tr = _tracker(reacquire_samples=1000)
    for k in range(10):
        _recv(tr, 0.005 * k, P_OK)
    for k in range(10, 60):
        assert _recv(tr, 0.005 * k + 0.001, P_OK + _v(0.0, 0.4, 0.0), stamp=T0 + 0.005 * k + 0.3).reason \
            is DropReason.OUTLIER
        assert _recv(tr, 0.005 * k + 0.002, P_OK).accepted


def test_tracker_zero_stamps_are_refused_unless_the_source_is_declared_unstamped():
    strict, lenient = _tracker(), _tracker(allow_unstamped=True)
    assert _recv(strict, 0.0, P_OK, stamp=0.0).reason is DropReason.UNSTAMPED
    results = [_recv(lenient, 0.005 * k, P_OK + _v(0.1 * 0.005 * k, 0, 0), stamp=0.0) for k in range(200)]
    assert all(r.accepted for r in results)  # receipt time stands in: increasing, and it clocks the twist
    np.testing.assert_allclose(np.linalg.norm(results[-1].v_grasp_base), 0.1, rtol=1e-6)


@pytest.mark.parametrize("offset_s", [-0.6, 0.6], ids=["old", "future"])
def test_tracker_skew_limit_is_configurable(offset_s):
    assert not _recv(_tracker(), 0.0, P_OK, stamp=T0 + offset_s).accepted
    assert _recv(_tracker(max_stamp_skew_s=1.0), 0.0, P_OK, stamp=T0 + offset_s).accepted


def test_tracker_twist_is_clocked_by_stamps_not_by_bunched_receipt_times():
    """Executor bunching: messages 5 ms apart at the source arrive in bursts; the twist stays exact."""
    tr = _tracker()
    v = _v(0.2, 0.0, 0.0)
    for k in range(300):
        t_stamp = 0.005 * k
        t_recv = 0.02 * (k // 4 + 1)  # received in groups of 4, 20 ms apart
        res = tr.update(T0 + t_recv, T0 + t_stamp, P_OK + v * t_stamp, Q_I, "map")
        assert res.accepted
    np.testing.assert_allclose(res.v_grasp_base, quat.rotate(tr.config.T_bW.q, v), atol=1e-9)


def test_tracker_frame_check_is_skipped_only_when_the_caller_has_no_frame():
    tr = _tracker(expected_frame_id="vicon/world")
    assert tr.update(T0, T0, P_OK, Q_I, "map").reason is DropReason.WRONG_FRAME
    assert tr.update(T0, T0, P_OK, Q_I, "").reason is DropReason.WRONG_FRAME
    assert tr.update(T0, T0, P_OK, Q_I, "vicon/world").accepted
    assert tr.update(T0 + 0.01, T0 + 0.01, P_OK, Q_I).accepted  # frame None: not checked


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("expected_frame_id", "", "expected_frame_id"), ("max_stamp_skew_s", 0.0, "max_stamp_skew_s"),
     ("occluded_position_m", (0.0, np.nan, 0.0), "occluded_position_m")],
)
def test_tracker_refuses_an_unusable_configuration_with_the_reason(field, value, match):
    with pytest.raises(ValueError, match=match):
        TargetTracker(TrackerConfig(**{field: value}))
    assert TrackerConfig(**{field: value}).problem()


def test_tracker_update_needs_the_receipt_time_and_the_stamp():
    """One signature: (receipt time, stamp, p, q[, frame]); a stamp-only call no longer passes for one."""
    tr = _tracker()
    with pytest.raises(TypeError):
        tr.update(T0, P_OK, Q_I)
    assert tr.update(T0, T0, P_OK, Q_I).accepted


def test_tracker_twist_is_the_grasp_frame_twist_in_base():
    """Rotating object: v_G includes the lever arm of the grasp offset, rotated into the base frame (an object
    declared not symmetric: a symmetric one spun about its axis gives no grasp twist, test_grasp_symmetry)."""
    tr = _tracker(symmetry_axis_obj=())
    w_W = np.array([0.0, 0.0, 0.8])  # bottle spinning about its vertical axis
    for t in np.arange(0.0, 1.0, 0.005):
        res = _recv(tr, t, P_OK, quat.exp(0.5 * w_W * t))
    q_bW, p_bG, p_bO = tr.config.T_bW.q, res.p_grasp_base, tr.config.T_bW.apply(P_OK)
    w_b = quat.rotate(q_bW, w_W)
    np.testing.assert_allclose(res.omega_grasp_base, w_b, atol=1e-9)
    # Finite differences of a rotating point (chord, not tangent): accurate to O((ω dt)²).
    np.testing.assert_allclose(res.v_grasp_base, np.cross(w_b, p_bG - p_bO), atol=1e-4)


def test_tracker_reacquire_restarts_twist_without_a_jump_velocity():
    tr = _tracker()
    for k in range(50):
        _recv(tr, 0.005 * k, P_OK)
    results = [_recv(tr, 0.25 + 0.005 * k, P_OK + _v(0.0, 0.5, 0.0)) for k in range(6)]
    assert [r.reason for r in results[:4]] == [DropReason.OUTLIER] * 4
    assert results[4].accepted and results[4].reacquired
    assert tr.reacquired_count == 1
    np.testing.assert_array_equal(results[4].v_grasp_base, 0.0)
    assert np.linalg.norm(results[5].v_grasp_base) < 1e-12


def test_tracker_teleport_never_shows_up_as_a_velocity_spike():
    # Default gate (3 m/s, slack 2 cm); re-acquire by count disabled in effect: the jump becomes
    # reachable after ~45 ms and must still restart the estimator.
    tr = _tracker(reacquire_samples=50)
    speeds = []
    for k in range(200):
        p = P_OK if k < 100 else P_OK + _v(0.0, 0.15, 0.0)  # 15 cm jump: reachable after ~45 ms
        res = _recv(tr, 0.005 * k, p)
        if res.accepted:
            speeds.append(np.linalg.norm(res.v_grasp_base))
    assert tr.reacquired_count == 1
    assert max(speeds) < 1e-12


def test_tracker_reset_accepts_next_pose_anywhere_even_with_an_older_stamp():
    tr = _tracker()
    _recv(tr, 0.4, P_OK)
    tr.reset()  # e.g. the input went stale; a bridge restarted with a clock slightly behind
    assert _recv(tr, 0.5, P_OK + _v(2.0, 0, 0), stamp=T0 + 0.1).accepted


# ------------------------------------------------------------------ settings, edges and counters


def test_the_gate_and_estimator_defaults_are_the_tracker_defaults():
    gate, est, cfg = OutlierGate(), TwistEstimator(), TrackerConfig()
    assert (gate.max_speed_m_s, gate.max_angular_speed_rad_s, gate.slack_m, gate.slack_rad,
            gate.reacquire_samples) == (cfg.max_linear_speed_m_s, cfg.max_angular_speed_rad_s,
                                        cfg.outlier_slack_m, cfg.outlier_slack_rad, cfg.reacquire_samples)
    assert (gate.max_speed_m_s, gate.max_angular_speed_rad_s, gate.slack_m, gate.slack_rad,
            gate.reacquire_samples) == (3.0, 12.0, 0.02, 0.1, 10)
    assert (est.cutoff_hz, est.reset_gap_s) == (5.0, 0.5) == (cfg.twist_cutoff_hz, cfg.reset_gap_s)
    tracker = TargetTracker(TrackerConfig(reset_gap_s=0.25, twist_cutoff_hz=2.0))
    assert (tracker.estimator.cutoff_hz, tracker.estimator.reset_gap_s) == (2.0, 0.25)


def test_two_reacquire_samples_are_allowed_and_the_refusals_say_why():
    assert OutlierGate(reacquire_samples=2).reacquire_samples == 2
    with pytest.raises(ValueError, match=r"^reacquire_samples must be ≥ 2 \(1 would accept every jump\)$"):
        OutlierGate(reacquire_samples=1)
    assert TwistEstimator(cutoff_hz=0.5).cutoff_hz == 0.5
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match=r"^cutoff_hz must be > 0$"):
            TwistEstimator(cutoff_hz=bad)


def test_the_gate_limits_are_inclusive_and_a_reset_forgets_the_reference():
    gate = OutlierGate(max_speed_m_s=2.0, max_angular_speed_rad_s=4.0, slack_m=0.0, slack_rad=0.0,
                       reacquire_samples=3)
    assert gate.would_accept(0.0, P_OK + _v(9.0, 0.0, 0.0), Q_I)  # no reference yet: anything
    gate.check(0.0, P_OK, Q_I)
    assert gate.would_accept(0.25, P_OK + _v(0.5, 0.0, 0.0), Q_I)  # exactly 2 m/s
    assert not gate.would_accept(0.25, P_OK + _v(0.5001, 0.0, 0.0), Q_I)
    half_turn = quat.exp(0.5 * np.array([0.0, 0.0, 1.0]))  # 1 rad
    assert gate.would_accept(0.25, P_OK, half_turn)  # exactly 4 rad/s
    assert not gate.would_accept(0.2499, P_OK, half_turn)
    gate.reset()
    assert gate.check(0.3, P_OK + _v(9.0, 0.0, 0.0), Q_I) is GateDecision.ACCEPTED


def test_a_new_pose_is_reacquired_after_exactly_reacquire_samples_even_after_a_reset():
    gate = OutlierGate(max_speed_m_s=1.0, slack_m=0.0, reacquire_samples=3)
    far = P_OK + _v(1.0, 0.0, 0.0)
    for _ in range(2):
        gate.check(0.0, P_OK, Q_I)
        decisions = [gate.check(0.001 * k, far, Q_I) for k in (1, 2, 3)]
        assert decisions == [GateDecision.REJECTED, GateDecision.REJECTED, GateDecision.REACQUIRED]
        gate.reset()
    gate.check(0.0, P_OK, Q_I)
    gate.check(0.001, far, Q_I)  # one sample toward a new place, then the old place again
    assert gate.check(0.002, P_OK, Q_I) is GateDecision.ACCEPTED
    assert [gate.check(0.001 * k, far, Q_I) for k in (3, 4, 5)][-1] is GateDecision.REACQUIRED  # counted anew


def test_the_estimator_restarts_after_a_gap_longer_than_reset_gap_s_only():
    for gap_s, restarted in ((0.5, False), (0.515625, True)):  # times in 1/64 s: exact in binary
        est = TwistEstimator(cutoff_hz=5.0, reset_gap_s=0.5)
        v = np.array([0.2, 0.0, 0.0])
        for k in range(64):
            est.update(k / 64, v * (k / 64), Q_I)
        t = 63 / 64 + gap_s
        est.update(t, v * t, Q_I)
        assert bool(np.linalg.norm(est.linear) == 0.0) is restarted
    est = TwistEstimator()
    est.update(1.0, [0, 0, 0], [1, 0, 0, 0])  # lists of integers are positions and quaternions too
    est.update(1.1, [1, 0, 0], [1, 0, 0, 0])
    assert est.linear[0] > 0.0 and est.angular.tolist() == [0.0, 0.0, 0.0]


def test_stale_only_past_the_timeout():
    s = StalenessMonitor(0.5)
    assert s.is_stale(0.0)  # nothing yet
    s.mark_good(1.0)
    assert not s.is_stale(1.5) and s.is_stale(1.5001)


def test_tracker_configuration_problems_are_named_and_refused_on_reconfigure():
    assert TrackerConfig().problem() is None
    assert TrackerConfig(expected_frame_id="").problem() == (
        "expected_frame_id is empty: give the Vicon world frame (e.g. 'map' for OPT4SMART)")
    assert TrackerConfig(max_stamp_skew_s=0.0).problem() == "max_stamp_skew_s must be > 0 s, got 0.0"
    assert "occluded_position_m must be 3 finite values" in TrackerConfig(occluded_position_m=(0, 0)).problem()
    assert TrackerConfig(occluded_position_m=(1, 2, 3)).problem() is None  # integers are metres too
    tracker = TargetTracker()
    with pytest.raises(ValueError, match=r"^max_stamp_skew_s must be > 0 s, got -1\.0$"):
        tracker.reconfigure(TrackerConfig(max_stamp_skew_s=-1.0))
    assert tracker.config.max_stamp_skew_s == 0.5  # refused: the old settings stay


def test_the_tracker_counts_reacquisitions_and_ages_from_the_last_accepted_receipt():
    tracker = TargetTracker(TrackerConfig(reacquire_samples=2, max_linear_speed_m_s=1.0))
    assert tracker.age_s(5.0) == math.inf
    t = 10.0
    assert tracker.update(t, t, P_OK, Q_I, "map").accepted
    assert tracker.age_s(10.25) == 0.25
    for k in range(2):
        far = P_OK + _v(2.0 + k, 0.0, 0.0)  # two jumps to new places, each held for two samples
        results = [tracker.update(t + 0.01 * i, t + 0.01 * i, far, Q_I, "map") for i in (1 + 4 * k, 2 + 4 * k)]
        assert not results[0].accepted and results[1].reacquired
    assert tracker.reacquired_count == 2


def test_a_stamp_that_does_not_advance_is_dropped_with_its_reason():
    tracker = TargetTracker(TrackerConfig(max_linear_speed_m_s=1.0))
    assert tracker.update(10.0, 10.0, P_OK, Q_I, "map").accepted
    repeated = tracker.update(10.01, 10.0, P_OK, Q_I, "map")
    assert repeated.reason is DropReason.STAMP_NOT_INCREASING
    assert tracker.dropped[DropReason.STAMP_NOT_INCREASING.value] == 1
    far = P_OK + _v(5.0, 0.0, 0.0)
    assert tracker.update(10.02, 10.02, far, Q_I, "map").reason is DropReason.OUTLIER
    # a second far sample with the rejected one's stamp: a duplicate, not a track to re-acquire
    assert tracker.update(10.03, 10.02, far, Q_I, "map").reason is DropReason.STAMP_NOT_INCREASING
    assert tracker.update(10.04, 10.04, far, Q_I, "map").reason is DropReason.OUTLIER  # its stamp advances


def test_the_occlusion_position_of_the_configuration_is_used():
    tracker = TargetTracker(TrackerConfig(occluded_position_m=(0.5, 0.0, 0.0)))
    assert tracker.update(1.0, 1.0, np.array([0.5, 0.0, 0.0]), Q_I, "map").reason is DropReason.OCCLUDED
    assert tracker.update(1.0, 1.0, np.zeros(3), Q_I, "map").accepted


def test_the_gate_accepts_a_turn_of_exactly_the_reachable_angle():
    gate = OutlierGate(max_speed_m_s=1.0, max_angular_speed_rad_s=math.pi, slack_m=0.0, slack_rad=0.0)
    p = np.array([0.5, 0.0, 0.2])
    assert gate.check(10.0, p, np.array([1.0, 0.0, 0.0, 0.0])) is GateDecision.ACCEPTED
    # half a turn about x in 1 s at π rad/s: exactly reachable
    assert gate.would_accept(11.0, p, np.array([0.0, 1.0, 0.0, 0.0]))
    assert not gate.would_accept(10.5, p, np.array([0.0, 1.0, 0.0, 0.0]))


@pytest.mark.parametrize("hysteresis, ok", [(0.0, True), (math.pi, True), (-0.25, False), (3.25, False),
                                            (math.nan, False)])
def test_the_symmetry_hysteresis_is_checked_to_lie_in_0_to_pi_inclusive(hysteresis, ok):
    problem = TrackerConfig(symmetry_hysteresis_rad=hysteresis).problem()
    if ok:
        assert problem is None
    else:
        assert problem == f"symmetry_hysteresis_rad must be in [0, π] rad, got {hysteresis}"


def test_the_twist_estimator_takes_a_pose_given_as_numeric_text():
    est = TwistEstimator(cutoff_hz=5.0)
    assert est.update(0.0, ["0.5", "0", "0.25"], ["1", "0", "0", "0"])
    assert est.update(0.125, ["0.625", "0", "0.25"], ["1", "0", "0", "0"])  # 1 m/s along x
    assert est.linear[0] > 0.0 and est.linear[1] == 0.0 and not est.angular.any()


def test_a_unit_quaternion_whose_self_dot_rounds_above_one_is_consistent_with_itself():
    q = np.array([0.9987502603949663, 0.029987501562406996, 0.03998333541654267, 0.0])  # q @ q = 1 + 2^-52
    assert float(q @ q) > 1.0
    gate = OutlierGate()
    p = np.array([0.5, 0.0, 0.2])
    assert gate.check(0.0, p, q) is GateDecision.ACCEPTED
    assert gate.would_accept(0.001, p, q) is True
    assert gate.check(0.001, p, q) is GateDecision.ACCEPTED


def test_validate_pose_refuses_a_quaternion_of_norm_one_and_a_half_with_the_default_tolerance():
    assert validate_pose(P_OK, [1.5, 0.0, 0.0, 0.0]).reason is DropReason.NON_UNIT_QUATERNION


def test_validate_pose_returns_float_positions_for_integer_input():
    check = validate_pose([1, 2, 3], [1, 0, 0, 0])
    assert check.ok and check.p.dtype == np.float64 and check.q.dtype == np.float64
    np.testing.assert_array_equal(check.p, [1.0, 2.0, 3.0])


def test_validate_pose_takes_the_norm_of_a_huge_integer_quaternion_in_floats_not_wrapping_to_zero():
    """2**32 squared is 2**64: an int64 dot product would wrap to 0 and call it a zero quaternion."""
    assert validate_pose(P_OK, [2**32, 0, 0, 0]).reason is DropReason.NON_UNIT_QUATERNION


def test_validate_pose_a_quaternion_of_norm_exactly_the_zero_threshold_is_not_a_zero_quaternion():
    """‖q‖ < 1e-6 is zero; sqrt(1e-6²) is exactly 1e-6, so this one is only too short."""
    assert validate_pose(P_OK, [1e-6, 0.0, 0.0, 0.0]).reason is DropReason.NON_UNIT_QUATERNION


def test_validate_pose_a_norm_error_exactly_the_tolerance_is_normalised_not_dropped():
    check = validate_pose(P_OK, [1.5, 0.0, 0.0, 0.0], unit_tolerance=0.5)  # |1.5 − 1| = 0.5 exactly
    assert check.ok
    np.testing.assert_array_equal(check.q, [1.0, 0.0, 0.0, 0.0])
