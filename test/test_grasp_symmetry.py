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
