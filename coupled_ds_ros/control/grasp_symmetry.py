"""The grasp of a rotationally symmetric object, chosen in its family of rotations about the axis. No ROS.

A bottle is a cylinder: turned about its own axis it is the same bottle, so every grasp
``T_OG' = R_a(θ) T_OG`` (``R_a(θ)`` a rotation by θ about the symmetry axis ``a_O`` of the object frame O)
grasps it as well as the calibrated ``T_OG``. Following the measured orientation about that axis would make
the arm orbit a bottle spun in the hand, and approach from whatever azimuth the Vicon yaw happens to say.
:class:`SymmetricGrasp` picks θ per sample instead:

- **Reference direction.** ``d`` = the grasp frame's approach axis ``z_G`` (``x_G`` when ``z_G`` is within
  :data:`AXIAL_COS` of the object axis: an approach along the axis, e.g. from the top, is itself free about
  it, and ``x_G`` says where the fingers point). ``a_b = R_bO a_O`` is the object axis in the base frame b.
- **Wanted direction.** The horizontal direction from the robot's side to the object along a line that
  passes ``offset_m`` from the base z-axis (signed: > 0 to the left of the base axis looking along the
  approach): the radial direction ``r = (x, y, 0)/‖·‖`` of the object's position in b turned about base z by
  ``asin(offset_m / ρ)`` (ρ the object's distance from the axis; ±90° inside ``|offset_m|``), projected on
  the plane perpendicular to ``a_b``: ``u = r' − (r'·a_b) a_b``, normalised. ``offset_m = 0``: purely radial.
  The default, :data:`UR5E_APPROACH_OFFSET_M` (−0.07 m), is for the UR5e, whose shoulder, elbow and wrist 1
  lie in a vertical plane 0.1333 m (``d4``) to the right of the base axis. Measured with the package's IK
  from the simulators' home, a horizontal grasp 10 cm high: purely radial needs wrist 2 at 0.84 rad for a
  bottle 0.45 m out and reaches its singularity (0 rad, 17 mm short of the pose) at 0.40 m; along the arm's
  plane (−0.1333 m) wrist 2 is at π/2 for 0.4–0.7 m, but in physics trial 13 the turn of the gripper from
  the home then folded the arm (as it did radially in trial 32); 7 cm to the right keeps wrist 2 at 1.04 rad
  at 0.40 m and 1.43 rad at 0.70 m, and trials 13, 22 and 28 grasped.
- **Hysteresis (a backlash).** The chosen direction ``u*`` (base frame, ⊥ ``a_b``) is kept while it is within
  ``hysteresis_rad`` of the wanted ``u``; beyond that it is turned toward ``u`` just enough to be
  ``hysteresis_rad`` from it. So Vicon noise and small motions change nothing, a bottle carried around the
  base is approached radially within ``hysteresis_rad``, and the grasp frame never jumps (it trails the
  radial continuously), so the twist estimated on the chosen frame is a real rate. Each new sample first
  re-projects ``u*`` on the plane ⊥ the current ``a_b`` (a tilting bottle carries it along).
- **θ** = the signed angle about ``a_b`` from the perpendicular part of ``R_bO R_OG d`` to ``u*``;
  the grasp is ``q_bG = q_bO ⊗ q_a(θ) ⊗ q_OG``, ``p_bG = p_bO + R_bO R_a(θ) p_OG``. Since
  ``R_bO R_a(θ) = R_{a_b}(θ) R_bO``, a spin of the object about its axis turns ``R_bO`` about ``a_b`` and θ
  undoes it exactly: the chosen grasp does not move. The object axis seen from the grasp frame,
  ``R_bGᵀ a_b = R_OGᵀ a_O``, is the calibrated one whatever θ (the invariant the tests check).

Degenerate cases keep the previous ``u*`` (or, with none yet, θ = 0: the calibrated grasp): the object on
the base axis (``‖(x, y)‖ ≤ 1 mm``), or the radial parallel to the object axis (a bottle lying along the
radial line), or a reference direction along the axis (then it has no perpendicular part to turn).

Quaternions scalar-first ``[w, x, y, z]``; positions in m, angles in rad.
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.frames import ArrayLike, RigidTransform

#: |cos| between the approach axis z_G and the object axis above which x_G is the reference direction.
AXIAL_COS = math.cos(math.radians(20.0))
#: Default hysteresis of the approach azimuth (rad, 5°): well above the azimuth noise of a bottle 0.3 m from the
#: base under 1 mm Vicon noise (0.003 rad), small against the reach of a wrist turning about it.
DEFAULT_HYSTERESIS_RAD = math.radians(5.0)
#: Signed offset (m) of the approach line from the base z-axis for the UR5e: 7 cm right of it, between the radial
#: line and the arm's plane (0.1333 m right of the axis in the shoulder branch of the simulators' home); see the
#: module docstring.
UR5E_APPROACH_OFFSET_M = -0.07
_MIN_RADIUS_M = 1e-3  # the object this close to the base z-axis or closer: no radial direction
_MIN_PERP = 1e-3  # a direction whose component across the axis is at most this has none


def symmetry_axis(axis_O: ArrayLike) -> np.ndarray | None:
    """The unit symmetry axis in O from a parameter value: ``None`` (symmetry off) for ``[]`` or zeros.

    Raises ValueError naming the value when it is not 3 finite numbers (or empty)."""
    a = np.asarray(axis_O, dtype=float).ravel()
    if a.size == 0:
        return None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"object symmetry axis must be [x, y, z] in the object frame (or [] / zeros for "
                         f"no symmetry), got {list(np.asarray(axis_O).ravel())}")
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        return None
    return a / n


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > _MIN_PERP else None


def _perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    return v - float(v @ axis) * axis


def _signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """Angle (rad) of the rotation about ``axis`` taking ``a`` to ``b`` (both ⊥ axis)."""
    return math.atan2(float(axis @ np.cross(a, b)), float(a @ b))


def axis_rotation(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Unit quaternion of a rotation by ``angle_rad`` about the unit ``axis``."""
    h = 0.5 * angle_rad
    return np.array([math.cos(h), *(math.sin(h) * axis)])


class SymmetricGrasp:
    """Chooses the grasp of a symmetric object per sample (see the module docstring).

    Args:
        T_OG: the calibrated grasp offset (pose of G in O).
        axis_O: the symmetry axis in O (unit; from :func:`symmetry_axis`).
        hysteresis_rad: how far (rad) the approach may lag the wanted direction before it follows (≥ 0).
        offset_m: signed distance (m) of the approach line from the base z-axis (0: radial).
    """

    def __init__(self, T_OG: RigidTransform, axis_O: np.ndarray, hysteresis_rad: float,
                 offset_m: float = UR5E_APPROACH_OFFSET_M) -> None:
        if not (math.isfinite(hysteresis_rad) and 0.0 <= hysteresis_rad <= math.pi):
            raise ValueError(f"symmetry hysteresis must be in [0, π] rad, got {hysteresis_rad}")
        if not math.isfinite(offset_m):
            raise ValueError(f"approach offset must be finite (m), got {offset_m}")
        self.offset_m = float(offset_m)
        self.T_OG = T_OG
        self.axis_O = np.asarray(axis_O, dtype=float)
        self.hysteresis_rad = float(hysteresis_rad)
        R_OG = quat.to_matrix(T_OG.q)
        z_O, x_O = R_OG[:, 2], R_OG[:, 0]
        # the reference direction in O: the approach axis, or x_G for an approach along the object axis
        self._ref_O = x_O if abs(float(z_O @ self.axis_O)) > AXIAL_COS else z_O
        self.reset()

    def reset(self) -> None:
        """Forget the chosen direction: the next sample takes the radial one (after a teleport, a reset)."""
        self.chosen_base: np.ndarray | None = None  # u*, unit, base frame
        self.theta_rad = 0.0  # the last rotation about the object axis applied to the measured pose
        self.rechosen = 0  # samples in which u* was turned toward the radial

    def choose(self, p_bO: np.ndarray, q_bO: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Object pose in b (m, unit quaternion) → the chosen grasp pose ``(p_bG, q_bG)`` in b."""
        R_bO = quat.to_matrix(q_bO)
        a_b = R_bO @ self.axis_O
        d_perp = _unit(_perp(R_bO @ self._ref_O, a_b))
        chosen = None if self.chosen_base is None else _unit(_perp(self.chosen_base, a_b))
        radius = math.hypot(float(p_bO[0]), float(p_bO[1]))
        wanted = None
        if radius > _MIN_RADIUS_M:
            c, s_ = p_bO[0] / radius, p_bO[1] / radius
            if self.offset_m != 0.0:  # the line ``offset_m`` from the axis: radial turned by asin(offset / ρ)
                turn = math.asin(max(-1.0, min(1.0, self.offset_m / radius)))
                c, s_ = c * math.cos(turn) - s_ * math.sin(turn), s_ * math.cos(turn) + c * math.sin(turn)
            wanted = _unit(_perp(np.array([c, s_, 0.0]), a_b))
        if wanted is not None:
            if chosen is None:
                chosen = wanted
            else:
                lag = _signed_angle(wanted, chosen, a_b)  # chosen = R(lag) wanted
                if abs(lag) > self.hysteresis_rad:
                    keep = math.copysign(self.hysteresis_rad, lag)
                    chosen = quat.rotate(axis_rotation(a_b, keep), wanted)
                    self.rechosen += 1
        if chosen is not None and d_perp is not None:
            self.chosen_base = chosen
            self.theta_rad = _signed_angle(d_perp, chosen, a_b)
        elif chosen is not None:
            self.chosen_base = chosen
        q_bO_chosen = quat.mul(q_bO, axis_rotation(self.axis_O, self.theta_rad))
        p_bG = p_bO + quat.rotate(q_bO_chosen, self.T_OG.p)
        return p_bG, quat.mul(q_bO_chosen, self.T_OG.q)


def nearest_grasp(
    p_bO: ArrayLike, q_bO: ArrayLike, T_OG: RigidTransform, axis_O: np.ndarray | None, q_ref: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """The member of the object's grasp family closest in orientation to ``q_ref`` (b, m, wxyz).

    For judging a grasp (the simulators' error to the true grasp pose): with ``axis_O`` None (no
    symmetry) the calibrated grasp. Closed form: the scalar part of ``q_ref⁻¹ ⊗ q_bO ⊗ q_a(θ) ⊗ q_OG`` is
    ``cos(θ/2) α + sin(θ/2) β``; its magnitude is largest at ``θ/2 = atan2(β, α)``.
    """
    p_bO = np.asarray(p_bO, dtype=float)
    q_bO = np.asarray(q_bO, dtype=float)
    theta = 0.0
    if axis_O is not None:
        A = quat.mul(quat.conj(np.asarray(q_ref, dtype=float)), q_bO)
        alpha = float(quat.mul(A, T_OG.q)[0])
        beta = float(quat.mul(quat.mul(A, np.array([0.0, *axis_O])), T_OG.q)[0])
        theta = 2.0 * math.atan2(beta, alpha)
    q_chosen = quat.mul(q_bO, axis_rotation(axis_O, theta)) if axis_O is not None else q_bO
    return p_bO + quat.rotate(q_chosen, T_OG.p), quat.mul(q_chosen, T_OG.q)
