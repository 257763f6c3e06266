"""The grasp of a symmetric object chosen about its axis (control/grasp_symmetry, through TargetTracker).

Fake clock: every sample's receipt time and stamp are given.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from coupled_ds_ros.control.grasp_symmetry import (
    UR5E_APPROACH_OFFSET_M,
    SymmetricGrasp,
    axis_rotation,
    nearest_grasp,
    symmetry_axis,
)
from coupled_ds_ros.control.target_tracker import TargetTracker, TrackerConfig
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.frames import RigidTransform, compose_grasp_pose
from coupled_ds_ros.ros.target_params import DEFAULT_GRASP_QUAT_WXYZ, default_values, tracker_config_from

T_OG = RigidTransform(np.zeros(3), np.array(DEFAULT_GRASP_QUAT_WXYZ))
Z = np.array([0.0, 0.0, 1.0])
HYST = math.radians(5.0)


def _yaw(angle_rad: float) -> np.ndarray:
    return axis_rotation(Z, angle_rad)


def _approach(q_bG: np.ndarray) -> np.ndarray:
    return quat.to_matrix(q_bG)[:, 2]


def _azimuth(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _tracker(**kw) -> TargetTracker:
    return TargetTracker(TrackerConfig(T_OG=T_OG, **kw))


def _wanted_azimuth(p: np.ndarray, offset_m: float) -> float:
    """Azimuth of the approach along the line ``offset_m`` from the base z-axis through the object at p."""
    rho = math.hypot(p[0], p[1])
    return _azimuth(p) + math.asin(offset_m / rho)


def _line_offset_m(p: np.ndarray, approach: np.ndarray) -> float:
    """Signed distance of the horizontal line through p along ``approach`` from the base z-axis (left > 0)."""
    u = approach[:2] / np.linalg.norm(approach[:2])
    return float(p[0] * u[1] - p[1] * u[0])


def _feed(tracker: TargetTracker, poses, rate_hz: float = 100.0, t0_s: float = 10.0):
    out = []
    for k, (p, q) in enumerate(poses):
        t = t0_s + k / rate_hz
        r = tracker.update(t, t, p, q)
        assert r.accepted, r.reason
        out.append(r)
    return out


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)))))


def test_a_bottle_spun_about_its_axis_keeps_the_grasp_orientation_and_gives_zero_angular_velocity():
    tracker = _tracker(symmetry_approach_offset_m=0.0)
    p = np.array([0.5, 0.2, 0.1])
    spin_rad_s = 3.0  # fast, under the outlier gate's 12 rad/s
    results = _feed(tracker, [(p, _yaw(0.7 + spin_rad_s * k / 100.0)) for k in range(200)])
    q0 = results[0].q_grasp_base
    for r in results:
        assert quat.distance(r.q_grasp_base, q0) < 1e-6
        assert np.allclose(r.p_grasp_base, p)
    assert np.linalg.norm(results[-1].omega_grasp_base) < 1e-6
    # and the approach is the radial one: from the base axis toward the bottle, horizontal
    assert abs(_azimuth(_approach(q0)) - _azimuth(p)) < 1e-9
    assert abs(_approach(q0)[2]) < 1e-9


def test_without_symmetry_the_spin_turns_the_grasp_exactly_as_the_full_composition():
    tracker = _tracker(symmetry_axis_obj=())
    zeros = _tracker(symmetry_axis_obj=(0.0, 0.0, 0.0))
    p = np.array([0.5, 0.2, 0.1])
    poses = [(p, _yaw(0.7 + 3.0 * k / 100.0)) for k in range(100)]
    for tr in (tracker, zeros):
        for (pk, qk), r in zip(poses, _feed(tr, poses), strict=True):
            p_G, q_G = compose_grasp_pose(tr.config.T_bW, pk, qk, T_OG)
            assert np.allclose(r.p_grasp_base, p_G, rtol=0, atol=1e-15)
            assert np.allclose(r.q_grasp_base, q_G, rtol=0, atol=1e-15)
        assert tr.symmetry is None
        assert abs(np.linalg.norm(_feed(tr, [(p, _yaw(0.7 + 3.0))], t0_s=11.0)[0].omega_grasp_base) - 3.0) < 0.3


@pytest.mark.parametrize("offset_m", [0.0, UR5E_APPROACH_OFFSET_M])
def test_a_bottle_carried_around_the_base_is_approached_along_its_line_within_the_hysteresis(offset_m):
    tracker = _tracker(symmetry_approach_offset_m=offset_m)
    radius, z = 0.5, 0.1
    poses = []
    for k in range(400):  # 0 → 120° about the base at 0.3 rad/s... with the bottle's own yaw wandering
        phi = math.radians(120.0) * k / 399
        poses.append((np.array([radius * math.cos(phi), radius * math.sin(phi), z]), _yaw(2.0 * math.sin(k / 50))))
    lags = []
    for (p, _), r in zip(poses, _feed(tracker, poses, rate_hz=50.0), strict=True):
        lag = abs(_azimuth(_approach(r.q_grasp_base)) - _wanted_azimuth(p, offset_m))
        lags.append(lag)
        assert lag <= HYST + 1e-9
    assert max(lags) > 0.8 * HYST  # it did lag (a backlash), not snap to the radial
    # continuous: no step in the grasp orientation between samples larger than the motion itself
    qs = [r.q_grasp_base for r in _feed(_tracker(symmetry_approach_offset_m=offset_m), poses, rate_hz=50.0)]
    steps = [float(quat.distance(a, b)) for a, b in itertools.pairwise(qs)]
    assert max(steps) < math.radians(120.0) / 399 * 1.5


def test_noise_within_the_hysteresis_does_not_turn_the_grasp():
    rng = np.random.default_rng(3)
    tracker = _tracker()
    p = np.array([0.4, -0.3, 0.1])
    poses = [(p + rng.normal(0, 0.001, 3), quat.normalize(_yaw(1.0) + rng.normal(0, 0.002, 4))) for _ in range(300)]
    results = _feed(tracker, poses)
    approaches = np.array([_approach(r.q_grasp_base) for r in results])
    az = np.array([_azimuth(a) for a in approaches])
    assert np.ptp(az) < 0.01  # the tilt noise moves the plane a little; the azimuth is held
    assert tracker.symmetry.rechosen == 0


def test_a_tilted_bottle_gets_its_family_about_the_tilted_axis():
    tilt = axis_rotation(np.array([0.0, 1.0, 0.0]), math.radians(25.0))
    p = np.array([0.45, 0.15, 0.12])
    tracker = _tracker(symmetry_approach_offset_m=0.0)
    a_O_in_G = quat.rotate(quat.conj(T_OG.q), Z)  # the object axis seen from the calibrated grasp frame
    first = None
    for k, spin in enumerate(np.linspace(0.0, 2.0, 50)):  # 2 rad in 0.5 s
        q_bO = quat.mul(tilt, _yaw(spin))
        r = tracker.update(10.0 + 0.01 * k, 10.0 + 0.01 * k, p, q_bO)
        assert r.accepted
        a_b = quat.rotate(q_bO, Z)
        # invariant: the object axis in the chosen grasp frame is the calibrated one; unit quaternion
        assert np.allclose(quat.rotate(quat.conj(r.q_grasp_base), a_b), a_O_in_G, atol=1e-9)
        assert abs(np.linalg.norm(r.q_grasp_base) - 1.0) < 1e-12
        first = r.q_grasp_base if first is None else first
        assert quat.distance(r.q_grasp_base, first) < 1e-6  # spin about the tilted axis: nothing changes
    # the approach is the radial direction projected on the plane ⊥ the tilted axis
    a_b = quat.rotate(tilt, Z)
    radial = np.array([p[0], p[1], 0.0]) / math.hypot(p[0], p[1])
    wanted = radial - (radial @ a_b) * a_b
    assert _angle_between(_approach(first), wanted) < 1e-9


def _tracker_feed_one(tracker: TargetTracker, t: float, p, q):
    return tracker.update(t, t, p, q)


def test_a_teleport_rechooses_the_radial_approach():
    tracker = _tracker(symmetry_approach_offset_m=0.0)
    p1, p2 = np.array([0.5, 0.0, 0.1]), np.array([0.0, 0.5, 0.1])
    _feed(tracker, [(p1, _yaw(0.3))] * 1 + [(p1 + np.array([0, 0, 1e-4 * k]), _yaw(0.3)) for k in range(1, 20)])
    t = 10.2  # 0.5 m in 10 ms: an outlier at first, then a sustained new pose
    r = None
    for k in range(12):  # a sustained new pose: re-acquired
        r = _tracker_feed_one(tracker, t + 0.01 * k, p2 + np.array([0, 0, 1e-5 * k]), _yaw(0.3))
    assert r is not None and r.accepted and tracker.reacquired_count == 1
    assert abs(_azimuth(_approach(r.q_grasp_base)) - math.pi / 2) < 1e-6


def test_the_shipped_parameters_turn_symmetry_on_about_the_bottle_axis():
    cfg = tracker_config_from(default_values())
    assert symmetry_axis(cfg.symmetry_axis_obj) is not None and np.allclose(symmetry_axis(cfg.symmetry_axis_obj), Z)
    off = dict(default_values(), object_symmetry_axis=[0.0, 0.0, 0.0])
    assert TargetTracker(tracker_config_from(off)).symmetry is None


@pytest.mark.parametrize("bad", [[1.0, 0.0], [float("nan"), 0.0, 1.0]])
def test_a_bad_symmetry_axis_is_refused_with_its_value(bad):
    with pytest.raises(ValueError, match="symmetry axis"):
        TargetTracker(TrackerConfig(symmetry_axis_obj=tuple(bad)))


def test_a_symmetry_axis_of_any_length_is_made_unit():
    assert np.array_equal(symmetry_axis([0.0, 0.0, 2.0]), [0.0, 0.0, 1.0])
    assert symmetry_axis((3.0, 0.0, 4.0)) == pytest.approx([0.6, 0.0, 0.8], abs=1e-15)


def test_a_symmetry_axis_exactly_1e_9_long_is_kept_and_a_shorter_one_is_none():
    assert np.array_equal(symmetry_axis([1e-9, 0.0, 0.0]), [1.0, 0.0, 0.0])
    assert symmetry_axis([5e-10, 0.0, 0.0]) is None


def test_a_symmetry_axis_with_a_missing_component_is_refused_with_the_value_as_given():
    with pytest.raises(ValueError, match=r"got \[0\.0, None, 1\.0\]"):
        symmetry_axis([0.0, None, 1.0])


def test_the_default_approach_line_passes_its_offset_from_the_base_axis():
    for p in (np.array([0.4, 0.0, 0.1]), np.array([0.3, 0.5, 0.12]), np.array([-0.2, -0.6, 0.1])):
        tracker = _tracker()
        r = _feed(tracker, [(p, _yaw(2.0))])[0]
        approach = _approach(r.q_grasp_base)
        assert _line_offset_m(p, approach) == pytest.approx(UR5E_APPROACH_OFFSET_M, abs=1e-9)
        assert float(approach[:2] @ p[:2]) > 0.0  # from the robot's side: moving away from the base
        assert abs(approach[2]) < 1e-9
    inside = _feed(_tracker(), [(np.array([0.05, 0.0, 0.1]), _yaw(0.0))])[0]  # closer than the offset: tangent
    assert _azimuth(_approach(inside.q_grasp_base)) == pytest.approx(-math.pi / 2, abs=1e-9)


def test_nearest_grasp_is_the_family_member_closest_to_the_reference():
    rng = np.random.default_rng(7)
    for _ in range(50):
        q_bO = quat.random_uniform(1, rng)[0]
        q_ref = quat.random_uniform(1, rng)[0]
        _, q_best = nearest_grasp(np.zeros(3), q_bO, T_OG, Z, q_ref)
        d_best = float(quat.distance(q_best, q_ref))
        for theta in np.linspace(-math.pi, math.pi, 73):
            q = quat.mul(quat.mul(q_bO, axis_rotation(Z, theta)), T_OG.q)
            assert d_best <= float(quat.distance(q, q_ref)) + 1e-9
    _, q = nearest_grasp(np.zeros(3), quat.IDENTITY, T_OG, None, _yaw(1.0))
    assert np.allclose(q, T_OG.q)


def test_a_top_grasp_uses_the_finger_direction_as_its_reference():
    top = RigidTransform(np.zeros(3), np.array([0.0, 1.0, 0.0, 0.0]))  # z_G = −z_O: from above
    chooser = SymmetricGrasp(top, Z, HYST, offset_m=0.0)
    p = np.array([0.3, 0.3, 0.1])
    _, q_a = chooser.choose(p, _yaw(0.2))
    _, q_b = chooser.choose(p, _yaw(1.4))
    assert quat.distance(q_a, q_b) < 1e-6
    x_G = quat.to_matrix(q_a)[:, 0]
    assert abs(_azimuth(x_G) - math.pi / 4) < 1e-9


def test_random_poses_keep_the_axis_in_the_grasp_frame_and_unit_quaternions_and_ignore_a_spin():
    rng = np.random.default_rng(21)
    a_O_in_G = quat.rotate(quat.conj(T_OG.q), Z)
    for _ in range(200):
        q_bO = quat.random_uniform(1, rng)[0]
        p = np.array([*rng.uniform(-0.8, 0.8, 2), rng.uniform(0.0, 0.5)])
        chooser = SymmetricGrasp(T_OG, Z, HYST)
        p_G, q_G = chooser.choose(p, q_bO)
        assert abs(float(np.linalg.norm(q_G)) - 1.0) < 1e-12
        a_b = quat.rotate(q_bO, Z)
        assert np.allclose(quat.rotate(quat.conj(q_G), a_b), a_O_in_G, atol=1e-9)
        assert np.allclose(p_G, p)  # the grasp point is on the axis (T_OG's offset is zero)
        spun = quat.mul(q_bO, axis_rotation(Z, rng.uniform(-math.pi, math.pi)))
        _, q_G2 = chooser.choose(p, spun)
        assert quat.distance(q_G2, q_G) < 1e-6


def test_nearest_grasp_places_the_grasp_offset_with_the_chosen_member():
    offset = RigidTransform(np.array([0.02, -0.01, 0.15]), np.array(DEFAULT_GRASP_QUAT_WXYZ))
    p_bO = np.array([0.4, 0.1, 0.2])
    for axis in (Z, None):
        p_G, q_G = nearest_grasp(p_bO, _yaw(0.7), offset, axis, _yaw(-1.0))
        q_member = quat.mul(q_G, quat.conj(offset.q))  # the object orientation of the member chosen
        expected_p, expected_q = compose_grasp_pose(RigidTransform.identity(), p_bO, q_member, offset)
        np.testing.assert_allclose(p_G, expected_p, atol=1e-12)
        np.testing.assert_allclose(q_G, expected_q, atol=1e-12)
    p_list, _ = nearest_grasp([0, 0, 0], [1, 0, 0, 0], offset, Z, [1, 0, 0, 0])  # lists of integers too
    np.testing.assert_allclose(np.linalg.norm(p_list), np.linalg.norm(offset.p))


# ------------------------------------------------------------------------------------ settings and bounds


@pytest.mark.parametrize("bad", [-0.01, math.pi + 0.01, math.nan, math.inf])
def test_a_hysteresis_outside_zero_to_pi_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=rf"symmetry hysteresis must be in \[0, π\] rad, got {bad}"):
        SymmetricGrasp(T_OG, Z, bad)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_an_approach_offset_that_is_not_finite_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=rf"approach offset must be finite \(m\), got {bad}"):
        SymmetricGrasp(T_OG, Z, HYST, offset_m=bad)


def test_a_hysteresis_of_exactly_zero_follows_the_radial_and_one_of_pi_never_turns():
    p0, p1 = np.array([0.5, 0.0, 0.1]), np.array([0.0, -0.5, 0.1])  # 90° apart about the base
    follow = SymmetricGrasp(T_OG, Z, 0.0, offset_m=0.0)
    never = SymmetricGrasp(T_OG, Z, math.pi, offset_m=0.0)
    for chooser in (follow, never):
        assert abs(_azimuth(_approach(chooser.choose(p0, _yaw(0.4))[1]))) < 1e-9
    assert _azimuth(_approach(follow.choose(p1, _yaw(0.4))[1])) == pytest.approx(-math.pi / 2, abs=1e-9)
    assert abs(_azimuth(_approach(never.choose(p1, _yaw(0.4))[1]))) < 1e-9  # within π of anything
    assert (follow.rechosen, never.rechosen) == (1, 0)


def test_a_sample_that_lags_by_exactly_the_hysteresis_is_not_rechosen():
    chooser = SymmetricGrasp(T_OG, Z, 0.0, offset_m=0.0)  # a zero hysteresis: a lag of exactly 0 is on it
    p = np.array([0.5, 0.0, 0.1])
    for _ in range(3):
        chooser.choose(p, quat.IDENTITY)
    assert chooser.rechosen == 0


def test_each_sample_that_turns_the_approach_counts_once_and_the_approach_trails_by_the_hysteresis():
    chooser = SymmetricGrasp(T_OG, Z, HYST, offset_m=0.0)
    deg = math.radians
    counts, azimuths = [], []
    for phi in (0.0, deg(10.0), deg(20.0), deg(16.0)):  # 10°, 10° more (each > 5°), then back within 5°
        _, q_G = chooser.choose(np.array([0.5 * math.cos(phi), 0.5 * math.sin(phi), 0.1]), _yaw(1.0))
        counts.append(chooser.rechosen)
        azimuths.append(_azimuth(_approach(q_G)))
    assert counts == [0, 1, 2, 2]
    np.testing.assert_allclose(azimuths, [0.0, deg(5.0), deg(15.0), deg(15.0)], atol=1e-9)


# ------------------------------------------------------------------------------------ degenerate samples


def test_an_object_exactly_1_mm_from_the_base_axis_has_no_radial_and_keeps_the_calibrated_grasp():
    chooser = SymmetricGrasp(T_OG, Z, HYST, offset_m=0.0)
    q_bO = _yaw(1.0)
    _, q_G = chooser.choose(np.array([1e-3, 0.0, 0.1]), q_bO)
    assert chooser.chosen_base is None and chooser.theta_rad == 0.0
    np.testing.assert_allclose(q_G, quat.mul(q_bO, T_OG.q), atol=1e-15)
    _, q_G = chooser.choose(np.array([2e-3, 0.0, 0.1]), q_bO)  # just outside: the radial along +x
    assert abs(_azimuth(_approach(q_G))) < 1e-9


def test_a_radial_whose_part_across_the_axis_is_exactly_the_limit_counts_as_along_the_axis():
    # a bottle lying along +x, 1 mrad up (x one ulp short of unit: the part across is then exactly 1e-3)
    axis = np.array([np.nextafter(math.sqrt(1.0 - 1e-6), 0.0), 0.0, 1e-3])
    radial = np.array([1.0, 0.0, 0.0])
    assert float(np.linalg.norm(radial - (radial @ axis) * axis)) == 1e-3  # exactly the limit in floating point
    chooser = SymmetricGrasp(T_OG, axis, HYST, offset_m=0.0)
    _, q_G = chooser.choose(np.array([0.5, 0.0, 0.1]), quat.IDENTITY)
    assert chooser.chosen_base is None  # no direction to choose: the calibrated grasp
    np.testing.assert_allclose(q_G, T_OG.q, atol=1e-15)


def test_a_bottle_lying_along_the_radial_line_keeps_the_approach_chosen_before():
    chooser = SymmetricGrasp(T_OG, Z, HYST, offset_m=0.0)
    _, q_up = chooser.choose(np.array([0.5, 0.0, 0.1]), quat.IDENTITY)
    lying = axis_rotation(np.array([0.0, 1.0, 0.0]), math.pi / 2)  # its axis along +x: the radial line
    _, q_lying = chooser.choose(np.array([0.5, 0.0, 0.1]), lying)
    assert np.all(np.isfinite(q_lying))
    np.testing.assert_allclose(chooser.chosen_base, [1.0, 0.0, 0.0], atol=1e-12)  # the memory survives
    # upright again 3° further round (within the hysteresis of the kept direction): the approach stays put
    phi = math.radians(3.0)
    _, q_back = chooser.choose(np.array([0.5 * math.cos(phi), 0.5 * math.sin(phi), 0.1]), quat.IDENTITY)
    assert quat.distance(q_back, q_up) < 1e-9 and chooser.rechosen == 0


def test_a_tilted_bottle_moved_within_the_hysteresis_keeps_its_grasp_sample_after_sample():
    tilt = axis_rotation(np.array([0.0, 1.0, 0.0]), math.radians(25.0))
    chooser = SymmetricGrasp(T_OG, Z, HYST, offset_m=0.0)
    _, q_first = chooser.choose(np.array([0.5, 0.0, 0.1]), tilt)
    phi = math.radians(3.0)  # the projections of the two radials on the tilted plane are < 5° apart
    p = np.array([0.5 * math.cos(phi), 0.5 * math.sin(phi), 0.1])
    for _ in range(20):
        _, q_G = chooser.choose(p, tilt)
        assert quat.distance(q_G, q_first) < 1e-9
        assert float(np.linalg.norm(chooser.chosen_base)) == pytest.approx(1.0, abs=1e-12)  # u* stays a unit vector
    assert chooser.rechosen == 0


def test_an_approach_exactly_at_the_axial_limit_keeps_the_approach_axis_as_its_reference():
    """z_G at exactly arccos(AXIAL_COS) = 20° from the object axis is not "within" it: z_G is the reference, so
    the approach, not the fingers, is turned toward the radial."""
    s, c = math.sin(math.radians(20.0)), math.cos(math.radians(20.0))
    axis = np.array([s, 0.0, c])  # z_G of an identity T_OG · axis == c exactly
    chooser = SymmetricGrasp(RigidTransform(np.zeros(3), quat.IDENTITY.copy()), axis, HYST, offset_m=0.0)
    _, q_G = chooser.choose(np.array([0.5, 0.0, 0.1]), quat.IDENTITY)
    approach = _approach(q_G)
    assert float(approach @ axis) == pytest.approx(c, abs=1e-12)  # still 20° from the axis
    radial = np.array([1.0, 0.0, 0.0])
    assert _angle_between(approach - (approach @ axis) * axis, radial - (radial @ axis) * axis) < 1e-9


# ------------------------------------------------------------------------------------ the approach line


def test_an_approach_offset_of_1_m_is_followed_outside_it_and_gives_the_tangent_inside_it():
    chooser = SymmetricGrasp(T_OG, Z, HYST, offset_m=1.0)
    far = np.array([1.2, 0.9, 0.1])  # 1.5 m from the base axis
    approach = _approach(chooser.choose(far, _yaw(0.3))[1])
    assert _line_offset_m(far, approach) == pytest.approx(1.0, abs=1e-9)
    inside = SymmetricGrasp(T_OG, Z, HYST, offset_m=1.0)
    approach = _approach(inside.choose(np.array([0.5, 0.0, 0.1]), _yaw(0.3))[1])
    assert _azimuth(approach) == pytest.approx(math.pi / 2, abs=1e-9)  # a positive offset: the left tangent


def test_a_positive_offset_larger_than_the_distance_gives_the_left_tangent():
    chooser = SymmetricGrasp(T_OG, Z, HYST, offset_m=0.07)
    approach = _approach(chooser.choose(np.array([0.05, 0.0, 0.1]), _yaw(0.0))[1])
    assert _azimuth(approach) == pytest.approx(math.pi / 2, abs=1e-9)


def test_the_grasp_point_keeps_its_place_on_the_object_whatever_rotation_is_chosen():
    """T_OG's offset turns with the object's chosen member about the axis: its component along the axis and its
    distance from the object stay the calibrated ones (an offset along the axis stays on the axis)."""
    rng = np.random.default_rng(5)
    p_OG = np.array([0.03, -0.02, 0.12])
    offset = RigidTransform(p_OG, np.array(DEFAULT_GRASP_QUAT_WXYZ))
    up_axis = RigidTransform(np.array([0.0, 0.0, 0.05]), np.array(DEFAULT_GRASP_QUAT_WXYZ))
    for _ in range(20):
        q_bO = quat.random_uniform(1, rng)[0]
        p_bO = np.array([*rng.uniform(-0.7, 0.7, 2), rng.uniform(0.0, 0.4)])
        a_b = quat.rotate(q_bO, Z)
        d = SymmetricGrasp(offset, Z, HYST).choose(p_bO, q_bO)[0] - p_bO
        assert float(d @ a_b) == pytest.approx(p_OG[2], abs=1e-12)
        assert float(np.linalg.norm(d)) == pytest.approx(float(np.linalg.norm(p_OG)), abs=1e-12)
        p_G, _ = SymmetricGrasp(up_axis, Z, HYST).choose(p_bO, q_bO)
        np.testing.assert_allclose(p_G, p_bO + 0.05 * a_b, atol=1e-12)
