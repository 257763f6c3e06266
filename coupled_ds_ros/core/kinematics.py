"""Arm kinematics (Pinocchio) and the damped-least-squares velocity IK that the IK node runs.

No ROS here. Conventions (docs/design.md §1):

- Poses are in the arm's **base frame** (``base_link`` by default: REP-103, x forward, z up), positions
  in m, quaternions scalar-first ``[w, x, y, z]``.
- Twists are ``(6,)`` arrays ``[v; ω]``: the linear velocity (m/s) of the TCP point and the angular
  velocity (rad/s), **both expressed in the base frame** (Pinocchio's ``LOCAL_WORLD_ALIGNED`` at the
  TCP). With ``q̇`` in rad/s the frame Jacobian gives ``[v; ω] = J(q) q̇``.
- Joint vectors are in the **model order** (:attr:`ArmKinematics.joint_names`); for the UR arms this is
  :data:`UR_JOINT_NAMES`.

The TCP is the tip frame (``tool0``) composed with a fixed offset (the gripper). The default offset is
the Robotiq 2F-85 pad centre, 0.1546 m along tool0's z axis (its flange normal): midway between the pads'
contact faces with the fingers closed (docs/physics_models.md).

Two backends evaluate the same model (:attr:`ArmKinematics.backend`): ``"analytic"``, one compiled call
(:mod:`coupled_ds_ros.core.ur5e_fk_kernel`) for a serial chain of revolute joints such as the UR5e, and
``"pinocchio"``, the reference, for every other model (and wherever numba is missing).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from coupled_ds_ros.core import dls_kernel, quaternion, ur5e_fk_kernel
from coupled_ds_ros.paths import urdf_file

UR_JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: The simulators' home (UR joint order, rad): TCP (Robotiq 2F-85 offset) at (0.40, 0.00, 0.35) m in the base
#: frame, tool z down, elbow up and wrist 1 above wrist 2: the wrist branch in which a horizontal side grasp
#: 10 cm above the table keeps the forearm and wrist housings off it (from the other branch, wrist 1 below
#: wrist 2, the IK reaches the same grasp with the forearm's wrist-1 end 4.5 cm below the table plane).
UR5E_HOME_RAD: tuple[float, ...] = (-0.3397, -1.369, 1.3161, 1.6237, 1.5708, -3.4813)
#: The joint whose singular positions kπ (wrist 1 and wrist 3 axes aligned) the IK keeps away from
#: (:attr:`DlsConfig.wrist_singularity_margin_rad`).
WRIST_2_JOINT = "wrist_2_joint"

#: Robotiq 2F-85 on a UR flange: the pad centre, midway between the pads' contact faces with the fingers closed,
#: in tool0 (m), measured on MuJoCo Menagerie's 2F-85 (docs/physics_models.md). An object's axis there is held
#: between the pads, not pulled into the palm: with the axis 4.6 mm nearer the flange the linkage wraps a Ø 50 mm
#: bottle and presses it against the palm.
ROBOTIQ_2F85_TCP_OFFSET_M: tuple[float, float, float] = (0.0, 0.0, 0.1546)
IDENTITY_WXYZ: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

_TCP_FRAME = "coupled_ds_tcp"
#: Pinocchio's revolute joints about a fixed axis, and that axis in the joint's frame (None: the joint model's).
_REVOLUTE_AXES: dict[str, tuple[float, float, float] | None] = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
    "JointModelRevoluteUnaligned": None,
}
BACKENDS: tuple[str, ...] = ("auto", "analytic", "pinocchio")


# ------------------------------------------------------------------------------------ model


class ArmKinematics:
    """Forward kinematics and the frame Jacobian of a serial arm's TCP, from URDF text.

    Joints of the URDF that are not in ``joint_names`` (a gripper, a mimic chain) are locked at zero,
    so a full ``robot_description`` of arm + gripper works. Every kept joint must be 1-DoF
    (revolute or prismatic; a URDF ``continuous`` joint has two configuration variables: refused).

    :attr:`backend` says what evaluates the model: ``"analytic"`` (:func:`revolute_chain` covers it) leaves
    :attr:`data`, Pinocchio's workspace, untouched; ``"pinocchio"`` updates it on every call.

    Args:
        urdf_xml: the URDF document (text).
        tip_frame: the frame the TCP offset is expressed in (``tool0``).
        tcp_offset_xyz_m: TCP position in the tip frame, m.
        tcp_offset_quat_wxyz: TCP orientation relative to the tip frame, scalar-first (normalised here).
        joint_names: the arm joints to keep; their model order is :attr:`joint_names`.
        base_frame: the frame poses and twists are expressed in; must be fixed to the model root.
        source: where the URDF came from, for error messages.
        backend: ``"auto"`` (the compiled kernel when the model is a chain it covers and numba is installed,
            else Pinocchio), ``"analytic"`` (the kernel; refused for a model it does not cover) or
            ``"pinocchio"``. The choice is :attr:`backend`, why: :attr:`backend_reason`.

    Raises:
        ValueError: malformed URDF, unknown frame or joint, unsupported joint, non-finite offset, unknown
            backend, ``"analytic"`` for a model the kernel does not cover.
    """

    def __init__(
        self,
        urdf_xml: str,
        *,
        tip_frame: str = "tool0",
        tcp_offset_xyz_m: Sequence[float] = ROBOTIQ_2F85_TCP_OFFSET_M,
        tcp_offset_quat_wxyz: Sequence[float] = IDENTITY_WXYZ,
        joint_names: Sequence[str] = UR_JOINT_NAMES,
        base_frame: str = "base_link",
        source: str = "<urdf text>",
        backend: str = "auto",
    ) -> None:
        self.source = source
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if not isinstance(urdf_xml, str) or not urdf_xml.strip():
            raise ValueError(f"{source}: empty robot description")
        try:
            full = pin.buildModelFromXML(urdf_xml)
        except Exception as exc:  # Pinocchio raises plain RuntimeError/ValueError with a message
            raise ValueError(f"{source}: not a loadable URDF: {exc}") from exc

        missing = [n for n in joint_names if not full.existJointName(n)]
        if missing:
            raise ValueError(f"{source}: joints {missing} not in the model (has {list(full.names)[1:]})")
        keep = set(joint_names)
        lock = [j for j in range(1, full.njoints) if full.names[j] not in keep]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        if model.nq != model.nv or model.nv != len(joint_names):
            raise ValueError(
                f"{source}: every arm joint must have one configuration variable "
                f"(nq={model.nq}, nv={model.nv} for {len(joint_names)} joints; "
                "continuous joints are not supported)"
            )

        for name in (tip_frame, base_frame):
            if not model.existFrame(name):
                raise ValueError(f"{source}: frame {name!r} not in the model")
        base_id = model.getFrameId(base_frame)
        if model.frames[base_id].parentJoint != 0:
            raise ValueError(f"{source}: base frame {base_frame!r} moves with a joint; it must be fixed")

        p_off = np.asarray(tcp_offset_xyz_m, dtype=float).reshape(-1)
        q_off = np.asarray(tcp_offset_quat_wxyz, dtype=float).reshape(-1)
        if p_off.shape != (3,) or q_off.shape != (4,):
            raise ValueError("TCP offset needs 3 position values (m) and 4 quaternion values [w, x, y, z]")
        n_off = float(np.linalg.norm(q_off))
        if not (np.all(np.isfinite(p_off)) and np.all(np.isfinite(q_off))) or n_off < 1e-9:
            raise ValueError(f"TCP offset must be finite with a non-zero quaternion, got {p_off}, {q_off}")
        w, x, y, z = q_off / n_off
        offset = pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), p_off)

        tip = model.frames[model.getFrameId(tip_frame)]
        self.tcp_frame_id: int = model.addFrame(
            pin.Frame(
                _TCP_FRAME,
                tip.parentJoint,
                model.getFrameId(tip_frame),
                tip.placement * offset,
                pin.FrameType.OP_FRAME,
            )
        )
        self.model = model
        self.data = model.createData()
        self.tip_frame = tip_frame
        self.base_frame = base_frame
        self.tcp_offset_xyz_m = p_off.copy()
        self.tcp_offset_quat_wxyz = q_off / n_off
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.lower_rad = np.array(model.lowerPositionLimit, dtype=float)
        self.upper_rad = np.array(model.upperPositionLimit, dtype=float)
        # A URDF without <limit velocity> gives 0 or inf: treat as "no model limit".
        vel = np.array(model.velocityLimit, dtype=float)
        self.velocity_limit_rad_s = np.where(np.isfinite(vel) & (vel > 0.0), vel, np.inf)

        # base ← world, constant: poses and Jacobians are rotated into the base frame.
        pin.framesForwardKinematics(model, self.data, pin.neutral(model))
        world_base = self.data.oMf[base_id]
        self._R_bw = world_base.rotation.T.copy()
        self._p_bw = -self._R_bw @ world_base.translation
        self._base_is_world = bool(np.allclose(self._R_bw, np.eye(3)) and np.allclose(self._p_bw, 0.0))

        if backend == "pinocchio":
            chain, why = None, "backend 'pinocchio' requested"
        else:
            chain, why = revolute_chain(model, self.tcp_frame_id, self._R_bw, self._p_bw)
            if chain is None and backend == "analytic":
                raise ValueError(f"{source}: the analytic kinematics do not cover this model: {why}")
            if chain is not None:
                why = f"a serial chain of {model.nv} revolute joints"
            if chain is not None and backend == "auto" and not ur5e_fk_kernel.HAVE_KERNEL:
                chain, why = None, "numba is not installed (the kernel would run as plain Python, slower)"
        self._chain = chain
        # The kernel's outputs a call does not return (fk: J; jacobian: p, quat), reused.
        self._J_shape = (6, model.nv)
        self._p_scratch, self._quat_scratch, self._J_scratch = np.empty(3), np.empty(4), np.empty(self._J_shape)
        #: ``"analytic"`` (the compiled kernel) or ``"pinocchio"``: what :meth:`fk`, :meth:`jacobian` and
        #: :meth:`fk_and_jacobian` run.
        self.backend: str = "pinocchio" if chain is None else "analytic"
        #: Why this backend, for the start-up log.
        self.backend_reason: str = why
        if chain is not None and ur5e_fk_kernel.HAVE_KERNEL:
            ur5e_fk_kernel.warm()  # compiled or loaded from numba's cache now, not in the first control cycle

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_file(cls, path: str | Path, **kwargs: object) -> ArmKinematics:
        """Load a URDF file; a missing or unreadable file is a ``ValueError`` naming it."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"cannot read URDF {path}: {exc}") from exc
        return cls(text, source=str(path), **kwargs)  # type: ignore[arg-type]

    @classmethod
    def from_default(cls, **kwargs: object) -> ArmKinematics:
        """The UR5e URDF shipped with this package (``urdf/ur5e.urdf``)."""
        return cls.from_file(urdf_file("ur5e.urdf"), **kwargs)

    @classmethod
    def from_example_robot_data(cls, robot: str = "ur5", **kwargs: object) -> ArmKinematics:
        """example-robot-data's ``<robot>_robot.urdf`` (``ur3``, ``ur5``, ``ur10``)."""
        return cls.from_file(example_robot_data_urdf(robot), **kwargs)

    # ------------------------------------------------------------------ evaluation

    @property
    def nv(self) -> int:
        """Number of arm joints."""
        return int(self.model.nv)

    def fk(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose in the base frame: ``(p (3,) m, quaternion (4,) [w, x, y, z] with w ≥ 0)``."""
        if self._chain is not None:
            p, quat = np.empty(3), np.empty(4)
            ur5e_fk_kernel.fk_jacobian(self._kernel_q(q_rad), self._chain, p, quat, self._J_scratch)
            return p, quat
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q_rad, dtype=float))
        return self._tcp_pose()

    def jacobian(self, q_rad: np.ndarray) -> np.ndarray:
        """Frame Jacobian ``J (6, n)`` of the TCP: rows ``[v; ω]`` in the base frame, per rad/s.

        ``v`` is the velocity of the TCP point (m/s), ``ω`` the angular velocity (rad/s), both
        expressed in the base frame (``LOCAL_WORLD_ALIGNED``).
        """
        if self._chain is not None:
            J = np.empty(self._J_shape)
            ur5e_fk_kernel.fk_jacobian(self._kernel_q(q_rad), self._chain, self._p_scratch, self._quat_scratch, J)
            return J
        J = pin.computeFrameJacobian(
            self.model, self.data, np.asarray(q_rad, dtype=float), self.tcp_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        if self._base_is_world:
            return J
        R = self._R_bw
        return np.vstack((R @ J[:3], R @ J[3:]))

    def fk_and_jacobian(self, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(p, quat_wxyz, J)`` from one kinematics pass (see :meth:`fk` and :meth:`jacobian`).

        The IK's call every tick: on the analytic backend one compiled call, ~3× cheaper than Pinocchio's
        Jacobian followed by the frame placement's rotation → quaternion in Python (benchmarks/fk_cost.py).
        """
        if self._chain is not None:
            p, quat, J = np.empty(3), np.empty(4), np.empty(self._J_shape)
            ur5e_fk_kernel.fk_jacobian(self._kernel_q(q_rad), self._chain, p, quat, J)
            return p, quat, J
        J = self.jacobian(q_rad)  # also updates data.oMf[tcp]
        p, quat = self._tcp_pose()
        return p, quat, J

    def clamp_to_limits(self, q_rad: np.ndarray) -> np.ndarray:
        """``q`` clipped into the position limits (rad)."""
        return np.clip(q_rad, self.lower_rad, self.upper_rad)

    def _kernel_q(self, q_rad: np.ndarray) -> np.ndarray:
        """``q`` as float64, C-contiguous and writeable: the one array type the kernel is compiled for.

        numba compiles a new specialisation (seconds) for any other layout, a readonly or strided view:
        copied instead. The size is the kernel's check (a ``ValueError``, as Pinocchio's).
        """
        q = np.asarray(q_rad, dtype=np.float64)
        flags = q.flags
        return q if flags.c_contiguous and flags.writeable else q.copy()

    def _tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        M = self.data.oMf[self.tcp_frame_id]
        R, p = M.rotation, M.translation
        if not self._base_is_world:
            R, p = self._R_bw @ R, self._R_bw @ p + self._p_bw
        x, y, z, w = pin.Quaternion(R).coeffs()
        quat = np.array([w, x, y, z])
        return np.array(p, dtype=float), (-quat if w < 0.0 else quat)


def revolute_chain(
    model: pin.Model, tcp_frame_id: int, R_bw: np.ndarray, p_bw: np.ndarray
) -> tuple[np.ndarray | None, str]:
    """The table :func:`~coupled_ds_ros.core.ur5e_fk_kernel.fk_jacobian` evaluates, or ``(None, why not)``.

    Covered: joints 1..n each a revolute joint about a fixed axis (Pinocchio's RX, RY, RZ, RevoluteUnaligned),
    joint ``i``'s parent joint ``i − 1`` (a serial chain, configuration in joint order), the TCP frame on
    the last joint. The placements are the model's own (``jointPlacements``, the TCP frame's placement),
    so the kernel is exact for this model; base ← world (``R_bw``, ``p_bw``) is folded into the first row.

    Returns:
        ``(chain (n + 1, CHAIN_COLUMNS), "")`` or ``(None, the first thing the kernel does not cover)``.
    """
    n = model.njoints - 1
    if n < 1:
        return None, "no joints"
    rows = np.zeros((n + 1, ur5e_fk_kernel.CHAIN_COLUMNS))
    for j in range(1, n + 1):
        joint = model.joints[j]
        kind = joint.shortname()
        if kind not in _REVOLUTE_AXES:
            return None, f"joint {model.names[j]!r} is {kind}, not a revolute joint about a fixed axis"
        if model.parents[j] != j - 1 or joint.idx_q != j - 1 or joint.idx_v != j - 1:
            return None, f"joint {model.names[j]!r} does not follow joint {j - 1} in a serial chain"
        axis = _REVOLUTE_AXES[kind]
        axis = np.array(joint.extract().axis if axis is None else axis, dtype=float)
        if abs(float(np.linalg.norm(axis)) - 1.0) > 1e-12:
            return None, f"joint {model.names[j]!r} has a non-unit axis {axis.tolist()}"
        rows[j - 1, 7:10] = axis
        M = model.jointPlacements[j]
        _set_placement(rows[j - 1], pin.SE3(R_bw, p_bw) * M if j == 1 else M)
    tcp = model.frames[tcp_frame_id]
    if tcp.parentJoint != n:
        return None, f"the TCP frame is on joint {tcp.parentJoint}, not on the last joint {n}"
    _set_placement(rows[n], tcp.placement)
    return rows, ""


def _set_placement(row: np.ndarray, M: pin.SE3) -> None:
    """A chain row's placement columns: ``M``'s rotation as [w, x, y, z], its translation (m)."""
    row[:4] = quaternion.from_matrix(M.rotation)
    row[4:7] = M.translation


def kinematic_difference(
    a: ArmKinematics, b: ArmKinematics, tolerance_m: float = 0.01, tolerance_rad: float = 0.01, samples: int = 64
) -> str | None:
    """How two arm models differ (joint names, then TCP pose over sampled configurations), or None.

    Used to refuse a ``robot_description`` of another robot: a UR10 given to a UR5e controller puts the
    TCP centimetres away from where the controller believes it is. The configurations are drawn inside
    both models' position limits (±π where a model has none) with a fixed seed.
    """
    if a.joint_names != b.joint_names:
        return f"joints {list(b.joint_names)} instead of {list(a.joint_names)}"
    lo = np.maximum(np.maximum(a.lower_rad, b.lower_rad), -math.pi)
    hi = np.minimum(np.minimum(a.upper_rad, b.upper_rad), math.pi)
    rng = np.random.default_rng(0)
    worst_m, worst_rad, worst_q = 0.0, 0.0, None
    for q in rng.uniform(lo, hi, size=(samples, a.nv)):
        pa, qa = a.fk(q)
        pb, qb = b.fk(q)
        dp = float(np.linalg.norm(pa - pb))
        dr = 2.0 * math.acos(min(1.0, abs(float(qa @ qb))))
        if dp > worst_m or dr > worst_rad:
            worst_m, worst_rad, worst_q = max(dp, worst_m), max(dr, worst_rad), q
    if worst_m > tolerance_m or worst_rad > tolerance_rad:
        return (f"TCP differs by up to {worst_m * 100:.1f} cm / {math.degrees(worst_rad):.1f} deg "
                f"(e.g. at q = {np.round(worst_q, 2).tolist()} rad)")
    return None


# -------------------------------------------------------------------- example-robot-data


def example_robot_data_dir() -> Path:
    """The ``robots/`` directory of the installed example-robot-data package.

    It ships no Python module: its files live under ``<site-packages>/cmeel.prefix/share/...`` (PyPI),
    ``<prefix>/share/example-robot-data`` (ROS / robotpkg). Found through the distribution's file
    list first, then by looking in the usual prefixes.

    Raises:
        FileNotFoundError: the package is not installed, with how to install it.
    """
    tail = Path("share") / "example-robot-data" / "robots"
    candidates: list[Path] = []
    try:
        from importlib.metadata import PackageNotFoundError, distribution

        try:
            dist = distribution("example-robot-data")
            for f in dist.files or ():
                parts = Path(str(f)).parts
                if "robots" in parts and "example-robot-data" in parts:
                    i = parts.index("robots")
                    candidates.append(Path(str(dist.locate_file(Path(*parts[: i + 1])))))
                    break
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover - Python < 3.8
        pass
    import site
    import sysconfig

    roots = [Path(p) for p in [*sys.path, sysconfig.get_paths()["purelib"], *site.getsitepackages()] if p]
    candidates += [r / "cmeel.prefix" / tail for r in roots]
    candidates += [Path(sys.prefix) / tail, Path("/opt/openrobots") / tail, Path("/opt/ros/jazzy") / tail]
    for c in candidates:
        if c.is_dir():
            return c
    raise FileNotFoundError(
        "example-robot-data is not installed (no share/example-robot-data/robots under cmeel.prefix, "
        f"{sys.prefix}, /opt/openrobots or /opt/ros/jazzy): pip install example-robot-data"
    )


def example_robot_data_urdf(robot: str = "ur5") -> Path:
    """Path of example-robot-data's ``ur_description/urdf/<robot>_robot.urdf``."""
    path = example_robot_data_dir() / "ur_description" / "urdf" / f"{robot}_robot.urdf"
    if not path.is_file():
        raise FileNotFoundError(f"example-robot-data has no {path.name} (looked at {path})")
    return path


# ------------------------------------------------------------------------------------ IK


@dataclass(frozen=True)
class DlsConfig:
    """Settings of :class:`DlsIkController`.

    Attributes:
        damping_max: λ_max, the damping at an exact singularity (units of σ: m/rad and 1 mixed).
        singular_threshold: ε, damping is off while the smallest singular value σ_min ≥ ε.
        joint_speed_limit_rad_s: |q̇_i| bound (rad/s), also capped by the model's URDF limits.
        joint_accel_limit_rad_s2: |Δq̇_i| / dt bound per cycle (rad/s²).
        limit_margin_rad: distance from a position bound over which motion toward it slows to zero (rad).
        wrist_singularity_margin_rad: the wrist-2 joint (:data:`WRIST_2_JOINT`) is kept this far (rad) from
            its singular positions kπ (wrist 1 and wrist 3 axes aligned): the multiples of π on either side
            of it act as position bounds ``kπ + m`` and ``(k+1)π − m`` (step 2 of :class:`DlsIkController`),
            so the other joints take the motion over instead of turning the wrist through the singularity
            into the other wrist branch (a wrist already within ``m`` of kπ is free to leave on either side).
            0: off.
    """

    damping_max: float = 0.05
    singular_threshold: float = 0.05
    joint_speed_limit_rad_s: float = math.pi
    joint_accel_limit_rad_s2: float = 10.0
    limit_margin_rad: float = 0.2
    wrist_singularity_margin_rad: float = 0.4

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        if self.damping_max < 0.0:
            raise ValueError(f"damping_max must be ≥ 0, got {self.damping_max}")
        for name in ("singular_threshold", "joint_speed_limit_rad_s", "joint_accel_limit_rad_s2",
                     "limit_margin_rad"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.wrist_singularity_margin_rad <= 1.0:
            raise ValueError(
                f"wrist_singularity_margin_rad must be in [0, 1] rad, got {self.wrist_singularity_margin_rad}")


@dataclass
class IkStepInfo:
    """Diagnostics of the last :meth:`DlsIkController.step` (for logs and tests)."""

    sigma_min: float = 0.0
    damping: float = 0.0
    speed_scale: float = 1.0
    accel_scale: float = 1.0
    limited_joints: int = 0
    rejected: str = ""


def damping_squared(sigma_min: float, damping_max: float, singular_threshold: float) -> float:
    """Nakamura/Maciejewski damping ``λ² = λ_max² (1 − (σ_min/ε)²)`` for ``σ_min < ε``, else 0.

    Zero away from singularities (exact tracking), grows smoothly to ``λ_max²`` at ``σ_min = 0``.
    """
    if sigma_min >= singular_threshold:
        return 0.0
    r = sigma_min / singular_threshold
    return damping_max * damping_max * (1.0 - r * r)


def dls_solve(
    J: np.ndarray,
    twist: np.ndarray,
    damping_max: float,
    singular_threshold: float,
    damping2: float | None = None,
) -> tuple[np.ndarray, float, float]:
    """Damped least squares ``q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ ẋ = Σ_i σ_i/(σ_i² + λ²) v_i u_iᵀ ẋ``.

    Args:
        J: Jacobian (6, n), rows ``[v; ω]``, per rad/s.
        twist: desired ``[v (m/s); ω (rad/s)]`` (6,).
        damping_max: λ_max; singular_threshold: ε (see :func:`damping_squared`).
        damping2: use this λ² instead of the one from σ_min(J) (the weighted re-solve keeps the
            arm's own damping: a zero-weighted column is not a singularity of the arm).

    Returns:
        ``(q̇ (n,) rad/s, σ_min, λ)``; directions with σ_i = 0 (and λ = 0) get no motion.
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    sigma_min = float(s[-1])
    lam2 = damping_squared(sigma_min, damping_max, singular_threshold) if damping2 is None else damping2
    den = s * s + lam2
    if den[-1] > 1e-24:
        gain = s / den
    else:
        gain = np.divide(s, den, out=np.zeros_like(s), where=den > 1e-24)
    return Vt.T @ (gain * (U.T @ twist)), sigma_min, math.sqrt(lam2)


def toward_bound_gains(
    q_rad: np.ndarray, qdot_rad_s: np.ndarray, lower_rad: np.ndarray, upper_rad: np.ndarray, margin_rad: float
) -> np.ndarray:
    """Per-joint factors in [0, 1] that slow **only** motion toward a position bound.

    A joint moving toward the bound at distance ``d`` gets ``clip(d / margin, 0, 1)`` (0 at or past the
    bound); a joint moving away, or still, gets 1.
    """
    d_rad = np.where(qdot_rad_s > 0.0, upper_rad - q_rad, q_rad - lower_rad)
    return np.where(qdot_rad_s != 0.0, np.clip(d_rad / margin_rad, 0.0, 1.0), 1.0)


def _finite(x: np.ndarray) -> bool:
    """All entries finite, with one dot product (NaN and ±inf propagate into ``x·x``)."""
    return math.isfinite(float(x @ x))


class DlsIkController:
    """Twist in the base frame → joint velocities, one call per control cycle.

    Per cycle (:meth:`step`), with ``ẋ = [v; ω]`` and ``J = J(q)``:

    1. ``q̇ = DLS(J, ẋ)`` with damping ``λ(σ_min)`` (:func:`dls_solve`): exact ``J q̇ = ẋ`` while
       ``σ_min ≥ ε``, bounded and still moving in every non-singular direction near a singularity.
    2. Position bounds (the URDF's, and for wrist 2 the band between its singular positions ``kπ`` narrowed by
       ``wrist_singularity_margin_rad``): joints moving toward a bound closer than ``limit_margin_rad`` get a weight
       ``g_i < 1`` (:func:`toward_bound_gains`); DLS is solved again on ``J diag(√g)`` so the other
       joints take over, and the result's toward-bound components are scaled by ``g_i``.
    3. Speed: ``q̇ ← s q̇`` with one factor ``s = min(1, min_i v̄_i/|q̇_i|)`` (direction kept).
    4. Acceleration: ``Δ = q̇ − q̇_prev``; ``q̇ = q̇_prev + a Δ`` with one factor
       ``a = min(1, ā dt / max_i|Δ_i|)`` (direction of the change kept).
    5. Position bounds win over the acceleration limit: the toward-bound scaling is applied once more.

    Any non-finite input, Jacobian or result gives zeros (and resets the acceleration state).

    Away from every bound (the usual case) steps 1, 3 and 4 run as one compiled call
    (:mod:`coupled_ds_ros.core.dls_kernel`, the same SVD maths; ~8 µs instead of ~15 numpy calls);
    :attr:`compiled` false keeps the numpy path (set where numba is missing; tests compare the two).
    """

    def __init__(self, kinematics: ArmKinematics, config: DlsConfig | None = None) -> None:
        self.kinematics = kinematics
        self.config = config or DlsConfig()
        n = kinematics.nv
        self._speed_limit_rad_s = np.minimum(
            self.config.joint_speed_limit_rad_s, kinematics.velocity_limit_rad_s
        )
        self._lower_urdf = kinematics.lower_rad
        self._upper_urdf = kinematics.upper_rad
        self._lower = self._lower_urdf.copy()  # the bounds of this step (wrist 2's move with its position)
        self._upper = self._upper_urdf.copy()
        self._lower_inner = self._lower + self.config.limit_margin_rad
        self._upper_inner = self._upper - self.config.limit_margin_rad
        names = getattr(kinematics, "joint_names", ())
        self._wrist = names.index(WRIST_2_JOINT) if (
            WRIST_2_JOINT in names and self.config.wrist_singularity_margin_rad > 0.0) else None
        self._inv_speed_limit = 1.0 / self._speed_limit_rad_s
        self._zeros = np.zeros(n)
        self.qdot_prev_rad_s = np.zeros(n)
        self.info = IkStepInfo()
        self.compiled = dls_kernel.HAVE_KERNEL  # the fast path in one compiled call (False: numpy only)
        self._out = np.empty(n)
        if self.compiled:
            dls_kernel.warm()  # compiled or loaded from numba's cache now, not in the first control cycle

    def reset(self) -> None:
        """Forget the previous command: the next step accelerates from rest."""
        self.qdot_prev_rad_s = self._zeros.copy()

    def step(self, q_rad: np.ndarray, twist_base: np.ndarray, dt_s: float) -> np.ndarray:
        """One control cycle.

        Args:
            q_rad: joint positions (n,), rad, model order.
            twist_base: desired TCP twist ``[v (m/s); ω (rad/s)]`` (6,) in the base frame.
            dt_s: cycle period, s (> 0), for the acceleration limit.

        Returns:
            Joint velocities (n,), rad/s, model order (a new array). Zeros on any bad input.
        """
        q = np.asarray(q_rad, dtype=float)
        twist = np.asarray(twist_base, dtype=float)
        if q.shape != self._zeros.shape or twist.shape != (6,):
            return self._reject(f"shape q {q.shape}, twist {twist.shape}")
        if not (_finite(q) and _finite(twist) and math.isfinite(dt_s) and dt_s > 0.0):
            return self._reject("non-finite input")
        J = self.kinematics.jacobian(q)
        return self.solve(J, q, twist, dt_s)

    def _wrist_bounds(self, q_wrist_rad: float) -> None:
        """This step's bounds of wrist 2: the band ``[sπ + m, (s+1)π − m]`` it is in, within the URDF's.

        A wrist already within ``m`` of its nearest singular position (it started there, or a push put it
        there) is not held by it: it leaves on whichever side the task takes it; from outside, the band's
        edge is a bound like the URDF's (motion toward it slows over ``limit_margin_rad``, stops at it)."""
        i, m = self._wrist, self.config.wrist_singularity_margin_rad
        lo, hi = self._lower_urdf[i], self._upper_urdf[i]
        if math.isfinite(q_wrist_rad):
            s = round(q_wrist_rad / math.pi) * math.pi  # the nearest singular position
            d = q_wrist_rad - s
            if d >= m:
                lo, hi = max(lo, s + m), min(hi, s + math.pi - m)
            elif d <= -m:
                lo, hi = max(lo, s - math.pi + m), min(hi, s - m)
        self._lower[i], self._upper[i] = lo, hi
        self._lower_inner[i] = lo + self.config.limit_margin_rad
        self._upper_inner[i] = hi - self.config.limit_margin_rad

    def solve(self, J: np.ndarray, q_rad: np.ndarray, twist_base: np.ndarray, dt_s: float) -> np.ndarray:
        """Steps 1–5 of the class docstring for a given Jacobian (6, n) (inputs assumed finite-shaped)."""
        cfg = self.config
        if self._wrist is not None:
            self._wrist_bounds(float(q_rad[self._wrist]))
        if self.compiled:  # away from every bound (the usual case): steps 1, 3, 4 in one call
            status, sigma_min, lam, speed_scale, accel_scale = dls_kernel.dls_fast_step(
                J, q_rad, twist_base, self.qdot_prev_rad_s, self._lower_inner, self._upper_inner,
                self._inv_speed_limit, cfg.damping_max, cfg.singular_threshold, cfg.joint_accel_limit_rad_s2 * dt_s,
                self._out)  # fmt: skip
            if status == dls_kernel.OK:
                self.qdot_prev_rad_s = qdot = self._out.copy()
                self.info = IkStepInfo(sigma_min, lam, speed_scale, accel_scale, 0)
                return qdot.copy()
            if status == dls_kernel.NONFINITE_RESULT:
                return self._reject("non-finite result")
        if not _finite(J.ravel()):
            return self._reject("non-finite Jacobian")
        qdot, sigma_min, lam = dls_solve(J, twist_base, cfg.damping_max, cfg.singular_threshold)

        # Fast path: no joint within the margin of a bound (the usual case) → no slow-down at all.
        near_bound = not (self._lower_inner < q_rad).all() or not (q_rad < self._upper_inner).all()
        limited = 0
        if near_bound:
            g = toward_bound_gains(q_rad, qdot, self._lower, self._upper, cfg.limit_margin_rad)
            limited = int(np.count_nonzero(g < 1.0))
        if limited:
            sqrt_g = np.sqrt(g)
            qdot = sqrt_g * dls_solve(J * sqrt_g, twist_base, cfg.damping_max, cfg.singular_threshold,
                                      lam * lam)[0]
            qdot *= toward_bound_gains(q_rad, qdot, self._lower, self._upper, cfg.limit_margin_rad)

        peak = float((np.abs(qdot) * self._inv_speed_limit).max())
        speed_scale = 1.0 / peak if peak > 1.0 else 1.0
        qdot *= speed_scale

        delta = qdot - self.qdot_prev_rad_s
        step_max = cfg.joint_accel_limit_rad_s2 * dt_s
        delta_peak = float(np.abs(delta).max())
        accel_scale = step_max / delta_peak if delta_peak > step_max else 1.0
        if accel_scale < 1.0:
            qdot = self.qdot_prev_rad_s + accel_scale * delta
            if near_bound:
                qdot *= toward_bound_gains(q_rad, qdot, self._lower, self._upper, cfg.limit_margin_rad)

        if not _finite(qdot):
            return self._reject("non-finite result")
        self.qdot_prev_rad_s = qdot
        self.info = IkStepInfo(sigma_min, lam, speed_scale, accel_scale, limited)
        return qdot.copy()

    def within_speed_limit(self, qdot_rad_s: np.ndarray) -> np.ndarray:
        """``qdot_rad_s`` (rad/s, model order) scaled by one factor so no joint exceeds its speed limit (step 3),
        for a correction applied after :meth:`solve` (the links' table clearance). The array itself if within."""
        peak = float((np.abs(qdot_rad_s) * self._inv_speed_limit).max())
        return qdot_rad_s / peak if peak > 1.0 else qdot_rad_s

    def _reject(self, reason: str) -> np.ndarray:
        self.reset()
        self.info = IkStepInfo(rejected=reason)
        return self._zeros.copy()
