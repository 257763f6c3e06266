"""Kinematics (URDF vs the UR DH formula, Jacobian vs finite differences) and the DLS IK controller."""

import itertools
import math
import time

import numpy as np
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import (
    UR_JOINT_NAMES,
    ArmKinematics,
    DlsConfig,
    DlsIkController,
    damping_squared,
    dls_solve,
    example_robot_data_urdf,
)
from coupled_ds_ros.paths import urdf_file

Q0 = np.array([0.0, -1.55, 1.64, -1.67, -1.57, 0.0])  # ur5e_sim's default start: well-conditioned
DT = 0.002
UR_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
DH = {  # (d, a) per arm, m: UR's published DH tables
    "ur5e": ((0.1625, 0, 0, 0.1333, 0.0997, 0.0996), (0, -0.425, -0.3922, 0, 0, 0)),
    "ur5": ((0.089159, 0, 0, 0.10915, 0.09465, 0.0823), (0, -0.425, -0.39225, 0, 0, 0)),
    "ur10": ((0.1273, 0, 0, 0.163941, 0.1157, 0.0922), (0, -0.612, -0.5723, 0, 0, 0)),
}
RZ_PI = np.diag([-1.0, -1.0, 1.0])  # base_link ← base: rotation by π about z


def ur_dh_fk(q: np.ndarray, arm: str) -> np.ndarray:
    """UR DH forward kinematics ∏ Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i): T (4, 4) of tool0 in the DH base (= `base`)."""
    d, a = DH[arm]
    T = np.eye(4)
    for th, di, ai, al in zip(q, d, a, UR_ALPHA, strict=True):
        c, s, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        T = T @ np.array([[c, -s * ca, s * sa, ai * c], [s, c * ca, -c * sa, ai * s], [0, sa, ca, di], [0, 0, 0, 1]])
    return T


def load(arm: str, **kwargs) -> ArmKinematics:
    if arm == "ur5e":
        return ArmKinematics.from_default(**kwargs)
    return ArmKinematics.from_example_robot_data(arm, **kwargs)


def controller(**cfg) -> DlsIkController:
    return DlsIkController(ArmKinematics.from_default(), DlsConfig(**cfg))


# ---------------------------------------------------------------------------------- model / FK


@pytest.mark.parametrize("arm", ["ur5e", "ur5", "ur10"])
def test_tool0_matches_ur_dh_formula_in_base_and_base_link(arm):
    """tool0 in `base` is the DH result; in base_link it is Rz(π)·DH (ur_description's convention)."""
    in_base = load(arm, tcp_offset_xyz_m=(0, 0, 0), base_frame="base")
    in_base_link = load(arm, tcp_offset_xyz_m=(0, 0, 0))
    rng = np.random.default_rng(1)
    for q in rng.uniform(-math.pi, math.pi, (25, 6)):
        T = ur_dh_fk(q, arm)
        p, r = in_base.fk(q)
        np.testing.assert_allclose(p, T[:3, 3], atol=1e-10)
        np.testing.assert_allclose(quat.to_matrix(r), T[:3, :3], atol=1e-10)
        p, r = in_base_link.fk(q)
        np.testing.assert_allclose(p, RZ_PI @ T[:3, 3], atol=1e-10)
        np.testing.assert_allclose(quat.to_matrix(r), RZ_PI @ T[:3, :3], atol=1e-10)


def test_shipped_urdf_has_ur_description_names_and_limits():
    kin = ArmKinematics.from_default()
    assert kin.joint_names == UR_JOINT_NAMES
    np.testing.assert_allclose(kin.upper_rad, [2 * math.pi] * 2 + [math.pi] + [2 * math.pi] * 3)
    np.testing.assert_allclose(kin.lower_rad, -kin.upper_rad)
    np.testing.assert_allclose(kin.velocity_limit_rad_s, math.pi)
    for frame in ("base_link", "base_link_inertia", "base", "shoulder_link", "wrist_3_link", "flange", "tool0"):
        assert kin.model.existFrame(frame), frame
    assert "<mesh" not in urdf_file("ur5e.urdf").read_text()  # loadable without any package:// path


def test_tcp_offset_is_applied_in_tool0():
    bare = ArmKinematics.from_default(tcp_offset_xyz_m=(0, 0, 0))
    tilted = quat.exp(np.array([0.0, 0.2, 0.0]))
    kin = ArmKinematics.from_default(tcp_offset_xyz_m=(0.01, -0.02, 0.15), tcp_offset_quat_wxyz=tilted)
    p0, r0 = bare.fk(Q0)
    p, r = kin.fk(Q0)
    np.testing.assert_allclose(p, p0 + quat.rotate(r0, [0.01, -0.02, 0.15]), atol=1e-12)
    assert quat.distance(r, quat.mul(r0, tilted)) < 1e-7


def test_default_tcp_is_the_2f85_closed_pad_centre_154p6_mm_along_tool0_z():
    p_tool0, r = ArmKinematics.from_default(tcp_offset_xyz_m=(0, 0, 0)).fk(Q0)
    p_tcp, _ = ArmKinematics.from_default().fk(Q0)
    np.testing.assert_allclose(p_tcp - p_tool0, 0.1546 * quat.to_matrix(r)[:, 2], atol=1e-12)


@pytest.mark.parametrize("base_frame", ["base_link", "base"])
@pytest.mark.parametrize("arm", ["ur5e", "ur10"])
def test_jacobian_matches_central_differences_of_fk(arm, base_frame):
    """Rows [v; ω] in the base frame; ω from 2 log(q(t+δ) ⊗ q̄(t−δ)) / 2δ (world-frame convention)."""
    kin = load(arm, base_frame=base_frame)
    rng = np.random.default_rng(2)
    delta = 1e-6
    for q in [Q0, *rng.uniform(-math.pi, math.pi, (5, 6))]:
        J = kin.jacobian(q)
        J_fd = np.empty((6, 6))
        for i in range(6):
            e = np.zeros(6)
            e[i] = delta
            (pp, rp), (pm, rm) = kin.fk(q + e), kin.fk(q - e)
            J_fd[:3, i] = (pp - pm) / (2 * delta)
            J_fd[3:, i] = 2.0 * quat.log(quat.mul(rp, quat.conj(rm))) / (2 * delta)
        np.testing.assert_allclose(J, J_fd, atol=1e-7)
        p, _, J2 = kin.fk_and_jacobian(q)
        np.testing.assert_array_equal(J2, J)
        np.testing.assert_allclose(p, kin.fk(q)[0], atol=1e-15)


def test_example_robot_data_ur5_and_ur10_load_with_ur_joint_names():
    for arm in ("ur5", "ur10"):
        assert example_robot_data_urdf(arm).is_file()
        kin = ArmKinematics.from_example_robot_data(arm)
        assert kin.joint_names == UR_JOINT_NAMES
        assert np.all(np.isfinite(kin.fk(Q0)[0]))


def test_bad_models_are_refused_with_the_reason(tmp_path):
    with pytest.raises(ValueError, match="not a loadable URDF"):
        ArmKinematics("<robot name='x'><link", source="broken.urdf")
    with pytest.raises(ValueError, match="frame 'gripper_tip' not in the model"):
        ArmKinematics.from_default(tip_frame="gripper_tip")
    with pytest.raises(ValueError, match=r"joints .* not in the model"):
        ArmKinematics.from_default(joint_names=("ur_shoulder_pan_joint",))
    with pytest.raises(ValueError, match="non-zero quaternion"):
        ArmKinematics.from_default(tcp_offset_quat_wxyz=(0, 0, 0, 0))
    with pytest.raises(ValueError, match=r"cannot read URDF .*missing\.urdf"):
        ArmKinematics.from_file(tmp_path / "missing.urdf")


def test_extra_gripper_joints_in_the_urdf_are_locked():
    """A robot_description with a gripper joint after tool0 still gives the 6-joint arm model."""
    xml = urdf_file("ur5e.urdf").read_text().replace(
        "</robot>",
        '<link name="finger"/><joint name="robotiq_85_left_knuckle_joint" type="revolute">'
        '<parent link="tool0"/><child link="finger"/><axis xyz="1 0 0"/>'
        '<limit lower="0" upper="0.8" effort="1" velocity="2"/></joint></robot>',
    )
    kin = ArmKinematics(xml)
    assert kin.joint_names == UR_JOINT_NAMES
    np.testing.assert_allclose(kin.fk(Q0)[0], ArmKinematics.from_default().fk(Q0)[0], atol=1e-12)


# -------------------------------------------------------------------------------------- DLS


def test_damping_is_zero_above_threshold_and_grows_to_max_at_singularity():
    assert damping_squared(0.06, 0.05, 0.05) == 0.0
    assert damping_squared(0.05, 0.05, 0.05) == 0.0
    assert damping_squared(0.0, 0.05, 0.05) == pytest.approx(0.05**2)
    values = [damping_squared(s, 0.05, 0.05) for s in np.linspace(0.05, 0.0, 11)]
    assert all(b >= a for a, b in itertools.pairwise(values))


def test_dls_tracks_a_reachable_twist_exactly_away_from_singularities():
    ctl = controller(joint_accel_limit_rad_s2=1e6)
    J = ctl.kinematics.jacobian(Q0)
    rng = np.random.default_rng(3)
    for _ in range(10):
        twist = np.concatenate((rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.3, 0.3, 3)))
        qdot = ctl.step(Q0, twist, DT)
        assert ctl.info.damping == 0.0 and ctl.info.speed_scale == 1.0
        np.testing.assert_allclose(J @ qdot, twist, atol=1e-10)


def _singular_configs():
    wrist = Q0.copy()
    wrist[4] = 0.0  # q5 = 0: wrist 1 and wrist 3 axes aligned
    elbow = Q0.copy()
    elbow[1], elbow[2] = -0.8, 0.0  # elbow stretched
    return {"wrist": wrist, "elbow": elbow}


@pytest.mark.parametrize("name", ["wrist", "elbow"])
@pytest.mark.parametrize("offset", [0.0, 1e-4, 1e-2])
def test_dls_stays_bounded_and_makes_progress_at_and_near_singularities(name, offset):
    q = _singular_configs()[name].copy()
    q[4 if name == "wrist" else 2] += offset
    ctl = controller(joint_accel_limit_rad_s2=1e6)
    J = ctl.kinematics.jacobian(q)
    assert np.linalg.svd(J, compute_uv=False)[-1] < 0.05  # really near singular
    rng = np.random.default_rng(4)
    for _ in range(20):
        twist = np.concatenate((rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.5, 0.5, 3)))
        qdot = ctl.step(q, twist, DT)
        assert np.all(np.isfinite(qdot)) and np.max(np.abs(qdot)) <= math.pi + 1e-12
        achieved = J @ qdot
        assert achieved @ twist > 0.0  # moves toward the request
        assert np.linalg.norm(twist - achieved) < np.linalg.norm(twist)
        assert ctl.info.damping > 0.0


@pytest.mark.parametrize("name", ["wrist", "elbow"])
def test_pose_servo_through_dls_leaves_an_exact_singularity_and_converges(name):
    kin = ArmKinematics.from_default()
    ctl = DlsIkController(kin)
    q = _singular_configs()[name].copy()
    p_goal, r_goal = kin.fk(Q0)
    for _ in range(2000):  # 4 s at 500 Hz
        p, r = kin.fk(q)
        twist = 2.0 * np.concatenate((p_goal - p, 2.0 * quat.log(quat.mul(r_goal, quat.conj(r)))))
        twist *= min(1.0, 0.25 / max(np.linalg.norm(twist[:3]), 1e-12))
        q = q + ctl.step(q, twist, DT) * DT
    p, r = kin.fk(q)
    assert np.linalg.norm(p - p_goal) < 5e-3
    assert quat.distance(r, r_goal) < 1e-2


def test_uniform_speed_scaling_keeps_the_direction_of_qdot():
    fast = controller(joint_accel_limit_rad_s2=1e6)
    J = fast.kinematics.jacobian(Q0)
    twist = np.array([2.0, -1.0, 1.5, 3.0, 0.0, -2.0])  # far beyond π rad/s
    qdot = fast.step(Q0, twist, DT)
    unscaled, _, _ = dls_solve(J, twist, 0.05, 0.05)
    assert fast.info.speed_scale < 1.0
    assert np.max(np.abs(qdot)) == pytest.approx(math.pi)
    np.testing.assert_allclose(qdot, unscaled * fast.info.speed_scale, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J @ qdot, twist * fast.info.speed_scale, atol=1e-9)  # twist direction too


def test_per_joint_speed_limit_below_pi_is_respected_by_one_factor():
    ctl = controller(joint_accel_limit_rad_s2=1e6, joint_speed_limit_rad_s=1.0)
    qdot = ctl.step(Q0, np.array([1.0, 0.5, -0.5, 0.0, 1.0, 0.0]), DT)
    assert np.max(np.abs(qdot)) == pytest.approx(1.0)


def test_limit_slowdown_blocks_only_motion_toward_a_bound():
    ctl = controller(joint_accel_limit_rad_s2=1e6, limit_margin_rad=0.2)
    kin = ctl.kinematics
    q_at_bound = Q0.copy()
    q_at_bound[5] = kin.upper_rad[5]  # wrist 3 at +2π
    J = kin.jacobian(q_at_bound)
    toward = 0.5 * J[:, 5]  # the twist a pure +wrist_3 motion would give
    qdot = ctl.step(q_at_bound, toward, DT)
    assert qdot[5] == 0.0
    assert ctl.info.limited_joints == 1
    away = -toward
    qdot = ctl.step(q_at_bound, away, DT)
    np.testing.assert_allclose(qdot, -0.5 * np.eye(6)[5], atol=1e-9)  # free, exact
    # Inside the margin the toward-bound speed shrinks with the distance, outside it is untouched.
    speeds = []
    for d_rad in (0.3, 0.2, 0.1, 0.05, 0.01, 0.0):
        q = Q0.copy()
        q[5] = kin.upper_rad[5] - d_rad
        ctl.reset()
        speeds.append(ctl.step(q, 0.5 * kin.jacobian(q)[:, 5], DT)[5])
    assert speeds[0] == pytest.approx(0.5) and speeds[1] == pytest.approx(0.5)
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(speeds))
    assert 0.0 < speeds[3] < 0.5 and speeds[-1] == 0.0


def test_other_joints_take_over_when_one_is_at_a_bound():
    """The re-solve without the blocked joint tracks better than just zeroing that joint (least squares)."""
    ctl = controller(joint_accel_limit_rad_s2=1e6)
    kin = ctl.kinematics
    q = Q0.copy()
    q[0] = kin.upper_rad[0]  # shoulder pan at +2π
    J = kin.jacobian(q)
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(30):
        twist = np.concatenate((rng.uniform(-0.1, 0.1, 3), rng.uniform(-0.3, 0.3, 3)))
        free = dls_solve(J, twist, 0.05, 0.05)[0]
        if free[0] < 1e-3:
            continue  # only requests that push the pan joint over its bound
        naive = free * (np.arange(6) != 0)
        qdot = ctl.step(q, twist, DT)
        assert qdot[0] == 0.0
        assert np.linalg.norm(J @ qdot - twist) < np.linalg.norm(J @ naive - twist) - 1e-4
        checked += 1
    assert checked >= 5


def test_acceleration_limit_scales_the_change_uniformly_per_cycle():
    accel = 10.0
    ctl = controller(joint_accel_limit_rad_s2=accel)
    twist = np.array([0.1, 0.05, -0.05, 0.0, 0.2, 0.0])
    target = dls_solve(ctl.kinematics.jacobian(Q0), twist, 0.05, 0.05)[0]
    prev = np.zeros(6)
    steps = 0
    while True:
        qdot = ctl.step(Q0, twist, DT)
        delta = qdot - prev
        assert np.max(np.abs(delta)) <= accel * DT + 1e-12
        np.testing.assert_allclose(delta / np.linalg.norm(delta), target / np.linalg.norm(target), atol=1e-9)
        prev = qdot
        steps += 1
        if np.allclose(qdot, target, atol=1e-12):
            break
        assert steps < 1000
    assert steps == math.ceil(np.max(np.abs(target)) / (accel * DT) - 1e-9)


@pytest.mark.parametrize(
    "q, twist, dt",
    [
        (np.where(np.arange(6) == 2, np.nan, Q0), np.full(6, 0.01), DT),
        (Q0, np.array([0.1, np.inf, 0, 0, 0, 0]), DT),
        (Q0, np.full(6, 0.01), float("nan")),
        (Q0, np.full(6, 0.01), 0.0),
        (Q0[:5], np.full(6, 0.01), DT),
    ],
)
def test_non_finite_or_malformed_input_gives_zeros_and_resets_the_ramp(q, twist, dt):
    ctl = controller(joint_accel_limit_rad_s2=1e6)
    assert np.any(ctl.step(Q0, np.full(6, 0.05), DT) != 0.0)
    np.testing.assert_array_equal(ctl.step(q, twist, dt), np.zeros(6))
    assert ctl.info.rejected
    np.testing.assert_array_equal(ctl.qdot_prev_rad_s, np.zeros(6))


def test_invalid_controller_settings_are_refused():
    for bad in ({"singular_threshold": 0.0}, {"damping_max": -1.0}, {"joint_accel_limit_rad_s2": float("nan")}):
        with pytest.raises(ValueError):
            DlsConfig(**bad)


def test_ik_step_cost_is_well_under_a_500hz_cycle():
    """Median per-tick time of the DLS step alone and with the model's Jacobian (printed with -s)."""
    ctl = controller()
    kin = ctl.kinematics
    J = kin.jacobian(Q0)
    twist = np.array([0.05, 0.02, -0.03, 0.1, 0.0, 0.2])

    def median_us(fn, n=2000):
        samples = []
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            samples.append(time.perf_counter() - t0)
        return 1e6 * float(np.median(samples))

    solve_us = median_us(lambda: ctl.solve(J, Q0, twist, DT))
    step_us = median_us(lambda: ctl.step(Q0, twist, DT))
    jac_us = median_us(lambda: kin.jacobian(Q0))
    print(f"\nIK per tick: solve {solve_us:.1f} µs, Jacobian {jac_us:.1f} µs, step {step_us:.1f} µs")
    assert solve_us < 500.0  # goal < 100 µs; generous bound for a shared 2-core machine


def test_the_ik_keeps_wrist_2_out_of_its_singularity_and_the_other_joints_take_the_motion_over():
    kin = ArmKinematics.from_default()
    q = Q0.copy()
    q[4] = -1.0  # the wrist branch of ur5e_sim's start, 1 rad from the singularity at 0
    ctl = DlsIkController(kin)
    J = kin.jacobian(q)
    twist = J[:, 4] / np.linalg.norm(J[:, 4]) * 0.3  # exactly what turning wrist 2 toward 0 would do
    lowest = []
    for _ in range(2000):  # 4 s at 500 Hz: without the band wrist 2 would cross 0 after ~1 s
        qdot = ctl.step(q, twist, DT)
        q = q + qdot * DT
        lowest.append(q[4])
    assert max(lowest) <= -DlsConfig().wrist_singularity_margin_rad + 1e-9
    off = DlsIkController(kin, DlsConfig(wrist_singularity_margin_rad=0.0))
    q_off = Q0.copy()
    q_off[4] = -1.0
    for _ in range(2000):
        q_off = q_off + off.step(q_off, twist, DT) * DT
    assert q_off[4] > -0.35  # the same twist without the band took the wrist into the singular zone
    moved = np.abs(q - Q0)
    moved[4] = 0.0
    assert moved.max() > 0.05  # with it, other joints moved instead
