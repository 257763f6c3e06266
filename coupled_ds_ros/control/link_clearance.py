"""Keep the arm's links off the table: a clearance on joint velocities, after the IK. No ROS imports.

The workspace guard (:mod:`coupled_ds_ros.control.workspace`) keeps the **TCP** above the table; the elbow,
the forearm and the wrists can still reach it: in physics the arm folded (shoulder lift past −π, elbow at
≈ 3 rad) and the upper arm's elbow housing hit the table behind the robot with the joints' full torque
(4 ``unsafe`` physics trials in an earlier docs/grasping.md). So for each of a few **collision points** — a
point in a link frame with the radius of the link's housing there (:data:`UR5E_LINK_POINTS`, the outer
dimensions of the UR5e drawing, the same as the MuJoCo scene's shapes) — the height of its lowest
surface point above the table plane ``z = table_z_m`` of the base frame is ``h = z − radius − table_z``.
Below ``clearance_m + margin_m`` its downward speed is limited to what it can still brake from before
``clearance_m`` at half the joint acceleration limit ``ā``: with ``a = ∂z/∂q`` (the z row of the point's
Jacobian, base frame, m per rad), ``a·q̇ ≥ −√(ā ‖a‖ max(h − clearance_m, 0))``, by the smallest change of q̇
that does it, ``q̇ ← q̇ + ((floor − a·q̇) / a·a) a``. Why this profile: its deceleration is ``ā ‖a‖ / 2`` at
the point, ``ā/2`` along ``a/‖a‖`` in joint space; the IK's own change of command (within ``ā``, before
this) takes the other half, so the command sent changes within about ``ā``. (A linear scaling over a thin
band, which this replaced, braked a point coming down at 0.2 m/s at ~8 m/s² and stepped the joint command
by up to 0.3 rad/s in one cycle; with the whole of ``ā`` for the braking, the command changed up to 30 %
faster than ``ā`` over 0.1 s; with half, within 1 %: the fault suite's joint-limit and singular starts.)
A slow descent is not slowed until it is near the clearance. Motion along or away from the table is
untouched, so a point never goes further down than ``clearance_m``; ``margin_m`` must hold the braking
distance of the fastest descent, ``v²/(ā ‖a‖)`` (15 cm: a joint at its 1.5 rad/s moving a point 0.6 m per
rad, at 10 rad/s²), or the limit starts with a step.
Two passes over the points (a correction for one can move another down a little). The TCP then does not
follow the commanded twist exactly: that is the point (the follow monitor judges what is left).

The points are the UR5e's: another arm's ``robot_description`` with the same link names gets them at the
same offsets in its link frames (on its links, but not at a longer arm's elbow): give that arm its own
``points``.

Units: m, rad, rad/s; heights in the robot base frame (z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from coupled_ds_ros.core.kinematics import ArmKinematics


@dataclass(frozen=True)
class LinkPoint:
    """A collision point: ``offset_m`` in the frame of ``link`` (URDF link name), ``radius_m`` around it."""

    link: str
    offset_m: tuple[float, float, float]
    radius_m: float


#: The UR5e's housings as points (link frames of urdf/ur5e.urdf; radii from the UR5e drawing, as the
#: capsules/cylinders of coupled_ds_ros/sim/mujoco/scene.py): the elbow housing's two ends and the
#: upper-arm tube's middle, the forearm tube and its wrist-1 end, the three wrist housings.
UR5E_LINK_POINTS: tuple[LinkPoint, ...] = (
    LinkPoint("upper_arm_link", (-0.425, 0.0, 0.04), 0.06),
    LinkPoint("upper_arm_link", (-0.425, 0.0, 0.19), 0.06),
    LinkPoint("upper_arm_link", (-0.21, 0.0, 0.138), 0.054),
    LinkPoint("forearm_link", (-0.2, 0.0, 0.007), 0.04),
    LinkPoint("forearm_link", (-0.3922, 0.0, -0.02), 0.045),
    LinkPoint("forearm_link", (-0.3922, 0.0, 0.12), 0.045),
    LinkPoint("wrist_1_link", (0.0, 0.0, 0.0), 0.045),
    LinkPoint("wrist_2_link", (0.0, 0.0, 0.0), 0.045),
    LinkPoint("wrist_3_link", (0.0, 0.0, -0.02), 0.045),
)


class LinkClearance:
    """See the module docstring.

    Args:
        kinematics: the arm model (its Pinocchio model is copied; points on links it lacks are skipped).
        table_z_m: height of the table plane in the base frame, m.
        clearance_m: the lowest allowed height of a link's surface above the table, m.
        margin_m: the band above the clearance in which downward motion is limited, m (> 0).
        joint_accel_limit_rad_s2: the IK's joint acceleration limit ā, rad/s² (> 0): half of it brakes.
        points: the collision points.
    """

    def __init__(self, kinematics: ArmKinematics, table_z_m: float = 0.0, clearance_m: float = 0.005,
                 margin_m: float = 0.15, points: tuple[LinkPoint, ...] = UR5E_LINK_POINTS,
                 joint_accel_limit_rad_s2: float = 10.0) -> None:
        if not margin_m > 0.0:
            raise ValueError(f"link clearance margin_m must be > 0 m, got {margin_m}")
        if not joint_accel_limit_rad_s2 > 0.0:
            raise ValueError(
                f"link clearance joint_accel_limit_rad_s2 must be > 0 rad/s², got {joint_accel_limit_rad_s2}")
        self.table_z_m, self.clearance_m, self.margin_m = float(table_z_m), float(clearance_m), float(margin_m)
        self.joint_accel_limit_rad_s2 = float(joint_accel_limit_rad_s2)
        model = pin.Model(kinematics.model)
        self._frames: list[int] = []
        self._radii: list[float] = []
        self.link_names: list[str] = []  # the link of each checked point, in the order of heights_m
        for pt in points:
            if not model.existFrame(pt.link):
                continue
            link = model.frames[model.getFrameId(pt.link)]
            placement = link.placement * pin.SE3(np.eye(3), np.asarray(pt.offset_m, dtype=float))
            name = f"clearance_{len(self._frames)}_{pt.link}"
            self._frames.append(model.addFrame(
                pin.Frame(name, link.parentJoint, model.getFrameId(pt.link), placement, pin.FrameType.OP_FRAME)))
            self._radii.append(pt.radius_m)
            self.link_names.append(pt.link)
        self.model, self.data = model, model.createData()
        # base ← world rotation and offset (z row only matters): the kinematics' own constants
        self._R_bw, self._p_bw = kinematics._R_bw, kinematics._p_bw
        self.limited_points = 0  # points whose downward motion the last call scaled
        self.lowest_m = float("inf")  # lowest surface height above the table at the last call, m

    @property
    def points(self) -> int:
        """How many collision points are checked."""
        return len(self._frames)

    def heights_m(self, q_rad: np.ndarray) -> np.ndarray:
        """Height of each point's lowest surface above the table plane (m) at ``q_rad``."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q_rad, dtype=float))
        return self._heights()

    def lowest(self, q_rad: np.ndarray) -> tuple[float, str]:
        """(height of the lowest housing surface above the table plane, m; its link) at ``q_rad``."""
        h = self.heights_m(q_rad)
        i = int(np.argmin(h))
        return float(h[i]), self.link_names[i]

    def _heights(self) -> np.ndarray:
        zr = self._R_bw[2]
        return np.array([float(zr @ self.data.oMf[f].translation) + self._p_bw[2] - r - self.table_z_m
                         for f, r in zip(self._frames, self._radii, strict=True)])

    def limit(self, q_rad: np.ndarray, qdot_rad_s: np.ndarray) -> np.ndarray:
        """``qdot_rad_s`` (rad/s, model order) with the downward motion of low points scaled (a new array)."""
        qdot = np.array(qdot_rad_s, dtype=float)
        self.limited_points = 0
        if not self._frames:
            return qdot
        h = self.heights_m(q_rad)
        self.lowest_m = float(h.min())
        low = np.flatnonzero(h < self.clearance_m + self.margin_m)
        if low.size == 0:
            return qdot
        pin.computeJointJacobians(self.model, self.data, np.asarray(q_rad, dtype=float))
        rows = []  # (a = ∂z/∂q, a·a, the lowest allowed a·q̇: minus the speed it can brake from in time)
        two_b = self.joint_accel_limit_rad_s2  # 2 × (ā/2): half the budget, the IK's own change takes the rest
        for i in low:
            J = pin.getFrameJacobian(self.model, self.data, self._frames[i], pin.LOCAL_WORLD_ALIGNED)
            a = self._R_bw[2] @ J[:3]
            aa, down = float(a @ a), float(a @ qdot)
            if down < 0.0 and aa > 1e-12:
                rows.append((a, aa, -math.sqrt(two_b * math.sqrt(aa) * max(h[i] - self.clearance_m, 0.0))))
        limited = set()
        for _ in range(2):
            for k, (a, aa, floor) in enumerate(rows):
                short = floor - float(a @ qdot)
                if short > 1e-12:
                    qdot += short / aa * a
                    limited.add(k)
        self.limited_points = len(limited)
        return qdot
