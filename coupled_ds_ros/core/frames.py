"""Rigid transforms and the moving-target re-anchoring (docs/design.md §2.8). No ROS imports.

Frames: robot base **b**, Vicon world **W**, tracked object **O** (the bottle), grasp frame **G**, end
effector **E**. A pose ``T_ab = (p, q)`` is the pose of frame b expressed in frame a: position in metres,
quaternion Hamilton scalar-first ``[w, x, y, z]`` (docs/design.md §1), so ``p_a = R(q) p_b + p``. Angular velocities
are world-frame (spatial) vectors in rad/s, expressed in the frame named by the variable (``_base``).

:class:`RigidTransform` is the one pose composition of the package; :func:`compose_grasp_pose`,
:func:`pose_in_grasp_frame`, :func:`twist_to_base` and :func:`twist_in_grasp_frame` are the per-tick
re-anchoring (single pose, plain-float arithmetic on :func:`quaternion.hamilton` /
:func:`quaternion.rotate_components`: for one pose several times faster than broadcasting numpy calls).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coupled_ds_ros.core import quaternion as quat

ArrayLike = np.ndarray | list[float] | tuple[float, ...]


def _floats(a: ArrayLike) -> list[float]:
    """Plain floats of a small vector (``tolist`` is the fast path for numpy input)."""
    return a.tolist() if type(a) is np.ndarray else [float(v) for v in a]


# --------------------------------------------------------------------------- rigid transforms


@dataclass(frozen=True, eq=False)
class RigidTransform:
    """Pose ``T_ab`` of frame b in frame a: ``p`` (3,) in m, ``q`` (4,) unit, scalar-first ``[w, x, y, z]``.

    ``T_ab.compose(T_bc) = T_ac``; ``T_ab.apply(p_b) = p_a``; ``T_ab.inverse() = T_ba``.
    """

    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())

    def __post_init__(self) -> None:
        p = np.asarray(self.p, dtype=float).reshape(3)
        q = quat.normalize(np.asarray(self.q, dtype=float).reshape(4))
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "q", q)

    @classmethod
    def identity(cls) -> RigidTransform:
        return cls()

    def compose(self, other: RigidTransform) -> RigidTransform:
        """``T_ab ∘ T_bc = T_ac``: ``p = p_ab + R_ab p_bc``, ``q = q_ab ⊗ q_bc``."""
        return RigidTransform(self.p + quat.rotate(self.q, other.p), quat.mul(self.q, other.q))

    def inverse(self) -> RigidTransform:
        """``T_ba`` from ``T_ab``: ``p = −R_abᵀ p_ab``, ``q = q̄_ab``."""
        q_inv = quat.conj(self.q)
        return RigidTransform(-quat.rotate(q_inv, self.p), q_inv)

    def apply(self, point_b: ArrayLike) -> np.ndarray:
        """Point(s) in frame b (shape ``(..., 3)``) → frame a."""
        return self.p + quat.rotate(self.q, np.asarray(point_b, dtype=float))

    def matrix(self) -> np.ndarray:
        """4×4 homogeneous matrix."""
        T = np.eye(4)
        T[:3, :3] = quat.to_matrix(self.q)
        T[:3, 3] = self.p
        return T


def compose_grasp_pose(
    T_bW: RigidTransform, p_WO: ArrayLike, q_WO: ArrayLike, T_OG: RigidTransform
) -> tuple[np.ndarray, np.ndarray]:
    """Grasp pose in the base frame, ``T_bG = T_bW T_WO T_OG`` (docs/design.md §2.8).

    ``T_bW`` is the pose of the Vicon world in the robot base (calibration), ``(p_WO, q_WO)`` the
    measured object pose in the Vicon world, ``T_OG`` the grasp offset (pose of G in the object frame).
    Returns ``(p_bG (3,) m, q_bG (4,) scalar-first)``.
    """
    bw, bx, by, bz = T_bW.q.tolist()
    ow, ox, oy, oz = _floats(q_WO)
    q_bO = quat.hamilton(bw, bx, by, bz, ow, ox, oy, oz)
    gx, gy, gz = quat.rotate_components(ow, ox, oy, oz, *T_OG.p.tolist())  # R_WO p_OG
    px, py, pz = _floats(p_WO)
    p_WG = (px + gx, py + gy, pz + gz)
    rx, ry, rz = quat.rotate_components(bw, bx, by, bz, *p_WG)
    p_b = T_bW.p
    q_bG = quat.hamilton(*q_bO, *T_OG.q.tolist())
    return np.array([p_b[0] + rx, p_b[1] + ry, p_b[2] + rz]), np.array(q_bG)


# ------------------------------------------------------------------- re-anchoring (DS per tick)


def pose_in_grasp_frame(
    p_E: ArrayLike, q_E: ArrayLike, p_G: ArrayLike, q_G: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """End-effector pose expressed in the grasp frame G (space B of docs/design.md §1, §2.8).

    ``x′ = R_Gᵀ (p_E − p_G)``, ``q′ = q̄_G ⊗ q_E``. Inputs ``p_E, p_G`` (3,) m and ``q_E, q_G`` (4,)
    unit scalar-first, all in the same (base) frame. Returns ``(x′ (3,) m, q′ (4,))``; q′ keeps the sign
    that the inputs give (the DS uses the canonical log, so the sign does not matter there).
    """
    gw, gx, gy, gz = _floats(q_G)
    ew, ex, ey, ez = _floats(q_E)
    (ax, ay, az), (bx, by, bz) = _floats(p_E), _floats(p_G)
    x_G = quat.rotate_components(gw, -gx, -gy, -gz, ax - bx, ay - by, az - bz)  # R_Gᵀ = R(q̄_G)
    q_rel = quat.hamilton(gw, -gx, -gy, -gz, ew, ex, ey, ez)
    return np.array(x_G), np.array(q_rel)


def twist_to_base(
    xdot_G: ArrayLike,
    omega_rel_G: ArrayLike,
    p_E: ArrayLike,
    p_G: ArrayLike,
    q_G: ArrayLike,
    v_G: ArrayLike,
    omega_G: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """End-effector twist in the base frame from the DS twist in the grasp frame (docs/design.md §2.8).

    ``v_E = R_G ẋ′ + v_G + ω_G × (p_E − p_G)``, ``ω_E = R_G ω′ + ω_G``.

    - ``xdot_G`` ẋ′ (3,) m/s and ``omega_rel_G`` ω′ (3,) rad/s: the DS output in G coordinates (ω′ is the
      world-frame angular velocity of q′, expressed in G);
    - ``p_E``, ``p_G`` (3,) m and ``q_G`` (4,) scalar-first: current end-effector position and grasp pose
      in the base frame;
    - ``v_G`` (3,) m/s, ``omega_G`` (3,) rad/s: the grasp frame's own twist in the base frame (zeros for
      a static target).

    Returns ``(v_E (3,) m/s, ω_E (3,) rad/s)`` in the base frame.
    """
    gw, gx, gy, gz = _floats(q_G)
    ax, ay, az = quat.rotate_components(gw, gx, gy, gz, *_floats(xdot_G))
    bx, by, bz = quat.rotate_components(gw, gx, gy, gz, *_floats(omega_rel_G))
    wx, wy, wz = _floats(omega_G)
    (ex, ey, ez), (gpx, gpy, gpz), (vx, vy, vz) = _floats(p_E), _floats(p_G), _floats(v_G)
    rx, ry, rz = ex - gpx, ey - gpy, ez - gpz
    v_E = (ax + vx + (wy * rz - wz * ry), ay + vy + (wz * rx - wx * rz), az + vz + (wx * ry - wy * rx))
    return np.array(v_E), np.array([bx + wx, by + wy, bz + wz])


def twist_in_grasp_frame(
    v_E: ArrayLike,
    omega_E: ArrayLike,
    p_E: ArrayLike,
    p_G: ArrayLike,
    q_G: ArrayLike,
    v_G: ArrayLike,
    omega_G: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`twist_to_base`: the end effector's twist relative to the moving grasp frame.

    ``ẋ′ = R_Gᵀ (v_E − v_G − ω_G × (p_E − p_G))``, ``ω′ = R_Gᵀ (ω_E − ω_G)``; same frames and units.
    """
    gw, gx, gy, gz = _floats(q_G)
    wx, wy, wz = _floats(omega_G)
    (ex, ey, ez), (gpx, gpy, gpz), (vx, vy, vz) = _floats(p_E), _floats(p_G), _floats(v_G)
    rx, ry, rz = ex - gpx, ey - gpy, ez - gpz
    (uex, uey, uez), (oex, oey, oez) = _floats(v_E), _floats(omega_E)
    ux = uex - vx - (wy * rz - wz * ry)
    uy = uey - vy - (wz * rx - wx * rz)
    uz = uez - vz - (wx * ry - wy * rx)
    xdot = quat.rotate_components(gw, -gx, -gy, -gz, ux, uy, uz)
    omega_rel = quat.rotate_components(gw, -gx, -gy, -gz, oex - wx, oey - wy, oez - wz)
    return np.array(xdot), np.array(omega_rel)
