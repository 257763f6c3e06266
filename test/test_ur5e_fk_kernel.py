"""The compiled TCP pose + Jacobian (core/ur5e_fk_kernel.py) against Pinocchio, finite differences, and
ArmKinematics' choice between the two backends."""

import math

import numpy as np
import pinocchio as pin
import pytest

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core import ur5e_fk_kernel
from coupled_ds_ros.core.kinematics import ArmKinematics
from coupled_ds_ros.paths import urdf_file

ATOL = 1e-12  # what "exact for the model" means here: ~10⁴ ulp of metre-sized numbers
TILTED_TCP = {"tcp_offset_xyz_m": (0.01, -0.02, 0.15), "tcp_offset_quat_wxyz": quat.exp(np.array([0.1, 0.2, -0.3]))}
WRIST_2, ELBOW = 4, 2


def load(arm: str = "ur5e", **kwargs) -> ArmKinematics:
    if arm == "ur5e":
        return ArmKinematics.from_default(**kwargs)
    return ArmKinematics.from_example_robot_data(arm, **kwargs)


def pinocchio_reference(kin: ArmKinematics, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TCP position, rotation matrix and LOCAL_WORLD_ALIGNED Jacobian in the base frame, straight from Pinocchio."""
    J = pin.computeFrameJacobian(kin.model, kin.data, q, kin.tcp_frame_id, pin.LOCAL_WORLD_ALIGNED)
    M = kin.data.oMf[kin.tcp_frame_id]
    R_bw, p_bw = kin._R_bw, kin._p_bw
    return R_bw @ M.translation + p_bw, R_bw @ M.rotation, np.vstack((R_bw @ J[:3], R_bw @ J[3:]))


def random_within_limits(kin: ArmKinematics, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(kin.lower_rad, kin.upper_rad, size=(n, kin.nv))


def singular_configurations() -> np.ndarray:
    """Wrist 2 at 0 and π (wrist 1 and 3 axes aligned), the elbow at 0 (arm stretched), both, and all zeros."""
    rng = np.random.default_rng(7)
    qs = []
    for wrist_2, elbow in ((0.0, None), (math.pi, None), (-math.pi, None), (None, 0.0), (0.0, 0.0)):
        for q in rng.uniform(-math.pi, math.pi, size=(4, 6)):
            if wrist_2 is not None:
                q[WRIST_2] = wrist_2
            if elbow is not None:
                q[ELBOW] = elbow
            qs.append(q)
    return np.array([*qs, np.zeros(6)])


def max_errors(kin: ArmKinematics, qs: np.ndarray) -> tuple[float, float, float]:
    """Largest |Δp| (m), |ΔR|, |ΔJ| of ``kin.fk_and_jacobian`` against :func:`pinocchio_reference` over ``qs``."""
    ep = er = ej = 0.0
    for q in qs:
        p, q_wxyz, J = kin.fk_and_jacobian(q)
        p_ref, R_ref, J_ref = pinocchio_reference(kin, q)
        ep = max(ep, float(np.abs(p - p_ref).max()))
        er = max(er, float(np.abs(quat.to_matrix(q_wxyz) - R_ref).max()))
        ej = max(ej, float(np.abs(J - J_ref).max()))
    return ep, er, ej


# ------------------------------------------------------------------------------ agreement with Pinocchio


@pytest.mark.parametrize("base_frame", ["base_link", "base"])
def test_the_shipped_ur5e_uses_the_kernel_and_it_matches_pinocchio_over_300_configurations(base_frame):
    kin = load(base_frame=base_frame)
    assert kin.backend == "analytic"
    ep, er, ej = max_errors(kin, random_within_limits(kin, 300, seed=11))
    assert max(ep, er, ej) < ATOL, (ep, er, ej)


def test_the_kernel_matches_pinocchio_at_wrist_and_elbow_singularities():
    kin = load()
    qs = singular_configurations()
    ep, er, ej = max_errors(kin, qs)
    assert max(ep, er, ej) < ATOL, (ep, er, ej)
    for q in qs:  # these are singular indeed: the Jacobian loses rank
        assert np.linalg.svd(kin.jacobian(q), compute_uv=False)[-1] < 1e-9


def test_a_tilted_and_shifted_tcp_offset_still_matches_pinocchio():
    kin = load(**TILTED_TCP)
    assert kin.backend == "analytic"
    ep, er, ej = max_errors(kin, random_within_limits(kin, 200, seed=12))
    assert max(ep, er, ej) < ATOL, (ep, er, ej)


@pytest.mark.parametrize("arm", ["ur5", "ur10"])
def test_example_robot_data_ur_arms_with_y_axis_joints_are_covered_and_match(arm):
    """Their URDFs turn most joints about their link's y (Pinocchio's RY), with other link frames than the UR5e's."""
    kin = load(arm, **TILTED_TCP)
    assert kin.backend == "analytic"
    assert {kin.model.joints[j].shortname() for j in range(1, 7)} >= {"JointModelRY", "JointModelRZ"}
    ep, er, ej = max_errors(kin, random_within_limits(kin, 200, seed=13))
    assert max(ep, er, ej) < ATOL, (ep, er, ej)


def test_unaligned_and_reversed_joint_axes_match_pinocchio():
    """A URDF axis that is no coordinate axis (Pinocchio's RevoluteUnaligned): the kernel turns about it."""
    xml = urdf_file("ur5e.urdf").read_text()
    xml = xml.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 -1"/>', 1)
    xml = xml.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0.6 0.8"/>', 1)
    kin = ArmKinematics(xml)
    assert kin.model.joints[1].shortname() == kin.model.joints[2].shortname() == "JointModelRevoluteUnaligned"
    assert kin.backend == "analytic"
    ep, er, ej = max_errors(kin, random_within_limits(kin, 200, seed=14))
    assert max(ep, er, ej) < ATOL, (ep, er, ej)


def test_the_quaternion_is_the_pinocchio_paths_up_to_sign_and_has_w_at_least_zero():
    kin, ref = load(**TILTED_TCP), load(backend="pinocchio", **TILTED_TCP)
    for q in random_within_limits(kin, 200, seed=15):
        a, b = kin.fk(q)[1], ref.fk(q)[1]
        assert a[0] >= 0.0
        assert abs(np.linalg.norm(a) - 1.0) < 1e-15
        assert min(np.abs(a - b).max(), np.abs(a + b).max()) < ATOL  # ±: both w ≥ 0, but w ≈ 0 is a tie


def test_fk_jacobian_and_fk_and_jacobian_give_the_same_numbers_on_the_kernel():
    kin = load()
    for q in random_within_limits(kin, 20, seed=16):
        p, q_wxyz, J = kin.fk_and_jacobian(q)
        p1, q1 = kin.fk(q)
        np.testing.assert_array_equal(p1, p)
        np.testing.assert_array_equal(q1, q_wxyz)
        np.testing.assert_array_equal(kin.jacobian(q), J)


# --------------------------------------------------------------------------------- finite differences


def test_the_kernels_jacobian_is_the_central_difference_of_its_own_fk():
    """Step h = 1e-5 rad: the truncation error h²/6·|p'''| ≲ 2e-11 (|p'''| ≲ 1 m, the reach), the rounding error
    ε·|p|/h ≈ 2e-11 (ε = 2.2e-16, |p| ≲ 1 m); measured ~6e-11, so 1e-9 leaves a margin and still catches any
    wrong column (a column's entries are ~0.1 m/rad or 1)."""
    kin = load(**TILTED_TCP)
    chain = kin._chain
    h = 1e-5

    def pose(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, q_wxyz, J = np.empty(3), np.empty(4), np.empty((6, 6))
        ur5e_fk_kernel.fk_jacobian(np.ascontiguousarray(q), chain, p, q_wxyz, J)
        return p, q_wxyz, J

    worst = 0.0
    for q in [*random_within_limits(kin, 50, seed=17), *singular_configurations()[::4]]:
        J = pose(q)[2]
        J_fd = np.empty((6, 6))
        for i in range(6):
            e = np.zeros(6)
            e[i] = h
            (pp, rp, _), (pm, rm, _) = pose(q + e), pose(q - e)
            J_fd[:3, i] = (pp - pm) / (2 * h)
            J_fd[3:, i] = 2.0 * quat.log(quat.mul(rp, quat.conj(rm))) / (2 * h)  # ω in the base frame
        worst = max(worst, float(np.abs(J - J_fd).max()))
    assert worst < 1e-9, worst


# ----------------------------------------------------------------------------------- backend choice


def _ur5e_with(old: str, new: str) -> str:
    xml = urdf_file("ur5e.urdf").read_text()
    assert old in xml
    return xml.replace(old, new)


def test_a_prismatic_joint_falls_back_to_pinocchio_with_the_reason():
    xml = _ur5e_with('name="wrist_3_joint" type="revolute"', 'name="wrist_3_joint" type="prismatic"')
    kin = ArmKinematics(xml)
    assert kin.backend == "pinocchio"
    assert "wrist_3_joint" in kin.backend_reason and "JointModelPZ" in kin.backend_reason
    q = random_within_limits(kin, 1, seed=18)[0]
    p, q_wxyz, J = kin.fk_and_jacobian(q)
    p_ref, R_ref, J_ref = pinocchio_reference(kin, q)
    np.testing.assert_allclose(p, p_ref, atol=1e-15)
    np.testing.assert_allclose(quat.to_matrix(q_wxyz), R_ref, atol=1e-15)
    np.testing.assert_array_equal(J, J_ref)
    with pytest.raises(ValueError, match="analytic kinematics do not cover this model: joint 'wrist_3_joint'"):
        ArmKinematics(xml, backend="analytic")


def test_a_tcp_on_an_inner_link_falls_back_to_pinocchio():
    """The kernel's TCP row hangs on the last joint; a tip frame before it (wrist 3 moves nothing) is Pinocchio's."""
    kin = load(tip_frame="wrist_2_link")
    assert kin.backend == "pinocchio"
    assert "TCP frame is on joint 5" in kin.backend_reason
    assert np.all(kin.jacobian(np.zeros(6))[:, 5] == 0.0)


def test_pinocchio_can_be_asked_for_and_an_unknown_backend_is_refused():
    kin = load(backend="pinocchio")
    assert kin.backend == "pinocchio" and kin._chain is None
    with pytest.raises(ValueError, match="backend must be one of"):
        load(backend="fast")


def test_without_numba_auto_keeps_pinocchio(monkeypatch):
    monkeypatch.setattr(ur5e_fk_kernel, "HAVE_KERNEL", False)
    kin = load()
    assert kin.backend == "pinocchio"
    assert "numba is not installed" in kin.backend_reason


def test_the_plain_python_kernel_gives_the_compiled_numbers():
    """Where numba is missing the same function runs as Python (``py_func``): the numbers do not change."""
    if not ur5e_fk_kernel.HAVE_KERNEL:
        pytest.skip("numba is not installed: fk_jacobian is the plain Python function already")
    kin = load(**TILTED_TCP)
    for q in random_within_limits(kin, 10, seed=19):
        outs = [(np.empty(3), np.empty(4), np.empty((6, 6))) for _ in range(2)]
        ur5e_fk_kernel.fk_jacobian(q, kin._chain, *outs[0])
        ur5e_fk_kernel.fk_jacobian.py_func(q, kin._chain, *outs[1])
        for a, b in zip(*outs, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------------------- inputs


def test_strided_readonly_and_list_joint_vectors_give_the_same_pose_without_a_new_compilation():
    kin = load()
    q = random_within_limits(kin, 1, seed=20)[0]
    expected = kin.fk_and_jacobian(q)
    strided = np.zeros(12)
    strided[::2] = q
    readonly = q.copy()
    readonly.flags.writeable = False
    compiled = len(getattr(ur5e_fk_kernel.fk_jacobian, "signatures", ()))
    for variant in (strided[::2], readonly, q.tolist(), np.asfortranarray(q[None, :])[0]):
        for a, b in zip(kin.fk_and_jacobian(variant), expected, strict=True):
            np.testing.assert_array_equal(a, b)
    assert len(getattr(ur5e_fk_kernel.fk_jacobian, "signatures", ())) == compiled


def test_a_joint_vector_of_the_wrong_size_is_a_value_error_on_both_backends():
    for backend in ("analytic", "pinocchio"):
        kin = load(backend=backend)
        for bad in (np.zeros(5), np.zeros(7)):
            with pytest.raises(ValueError):
                kin.fk_and_jacobian(bad)
            with pytest.raises(ValueError):
                kin.jacobian(bad)


def test_a_non_finite_joint_gives_a_non_finite_jacobian_for_the_ik_to_refuse():
    kin = load()
    q = np.zeros(6)
    q[1] = math.nan
    p, q_wxyz, J = kin.fk_and_jacobian(q)
    assert not np.all(np.isfinite(J))
    assert not np.all(np.isfinite(p)) and not np.all(np.isfinite(q_wxyz))
