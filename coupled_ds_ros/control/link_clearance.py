"""Keep the arm's links off the table and off each other: a clearance on joint velocities, after the IK. No ROS
imports.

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

**Off itself.** The same braking law keeps the wrist housings and the gripper body (:data:`UR5E_SELF_POINTS`)
``self_clearance_m`` (5 mm) away from the upper arm and the shoulder (:data:`UR5E_SELF_SEGMENTS`, capsules): for each
pair the surface distance ``d = |p − c| − r_p − r_s`` (``c`` the segment's point nearest ``p``), and ``a = ∂d/∂q``,
the two points' relative velocity along ``(p − c)/|p − c|`` per joint rate. In the physics trials the turn of the
gripper from pointing down to the side grasp, with the bottle carried close to the robot, drove wrist 2 toward its
singularity and the other joints folded the wrist into the upper arm (8 of 300 trials failed ``self_collision``);
with the pairs (3 cm) the arm stopped short of itself: four of those eight then grasped, three timed out, one
touched the bottle. They are off by default in ik_node (``self_clearance_enabled``): the default
demonstration's grasp 0.4 m from the base brings wrist 1 to 2 mm of the upper-arm tube as modelled here, and the
pairs stall it 5 cm short. LinkClearance itself takes them by default (``self_points``).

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


@dataclass(frozen=True)
class LinkSegment:
    """A housing as a capsule: the segment ``start_m``–``end_m`` in the frame of ``link``, ``radius_m`` around it."""

    link: str
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    radius_m: float


#: The parts of the UR5e the wrist and the gripper can fold into (link frames of urdf/ur5e.urdf, radii of the
#: UR5e drawing): the upper-arm tube, the upper arm's shoulder housing, the shoulder housing.
UR5E_SELF_SEGMENTS: tuple[LinkSegment, ...] = (
    LinkSegment("upper_arm_link", (-0.06, 0.0, 0.138), (-0.365, 0.0, 0.138), 0.054),
    LinkSegment("upper_arm_link", (0.0, 0.0, 0.07), (0.0, 0.0, 0.19), 0.06),
    LinkSegment("shoulder_link", (0.0, 0.0, -0.06), (0.0, 0.0, 0.06), 0.06),
)
#: The parts that fold into them: the three wrist housings and the 2F-85's body on the flange (tool0 frame).
UR5E_SELF_POINTS: tuple[LinkPoint, ...] = (
    LinkPoint("wrist_1_link", (0.0, 0.0, 0.0), 0.045),
    LinkPoint("wrist_2_link", (0.0, 0.0, 0.0), 0.045),
    LinkPoint("wrist_3_link", (0.0, 0.0, -0.02), 0.045),
    LinkPoint("tool0", (0.0, 0.0, 0.06), 0.045),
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
        self_points, self_segments: the parts that can fold into the arm, and the arm's parts they can meet; each
            pair's surface distance is kept above ``self_clearance_m`` by the same braking law (empty: off).
        self_clearance_m: the smallest allowed surface distance between a self point and a segment, m.
    """

    def __init__(self, kinematics: ArmKinematics, table_z_m: float = 0.0, clearance_m: float = 0.005,
                 margin_m: float = 0.15, points: tuple[LinkPoint, ...] = UR5E_LINK_POINTS,
                 joint_accel_limit_rad_s2: float = 10.0, self_points: tuple[LinkPoint, ...] = UR5E_SELF_POINTS,
                 self_segments: tuple[LinkSegment, ...] = UR5E_SELF_SEGMENTS, self_clearance_m: float = 0.005) -> None:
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
        self.self_clearance_m = float(self_clearance_m)
        self._self_points: list[tuple[int, float]] = []  # (frame, radius)
        for pt in self_points:
            if model.existFrame(pt.link):
                self._self_points.append((self._add_frame(model, pt.link, pt.offset_m, "self"), pt.radius_m))
        self._segments: list[tuple[int, int, float]] = []  # (frame at the start, frame at the end, radius)
        for seg in self_segments:
            if model.existFrame(seg.link):
                self._segments.append((self._add_frame(model, seg.link, seg.start_m, "seg"),
                                       self._add_frame(model, seg.link, seg.end_m, "seg"), seg.radius_m))
        self.model, self.data = model, model.createData()
        # base ← world rotation and offset (z row only matters): the kinematics' own constants
        self._R_bw, self._p_bw = kinematics._R_bw, kinematics._p_bw
        self.limited_points = 0  # points (and self pairs) whose approach the last call limited
        self.closest_self_m = float("inf")  # the smallest self-pair distance within the band at the last call, m
        self.lowest_m = float("inf")  # lowest surface height above the table at the last call, m

    @staticmethod
    def _add_frame(model, link: str, offset_m: tuple[float, float, float], kind: str) -> int:
        parent = model.frames[model.getFrameId(link)]
        placement = parent.placement * pin.SE3(np.eye(3), np.asarray(offset_m, dtype=float))
        return model.addFrame(pin.Frame(f"{kind}_{model.nframes}_{link}", parent.parentJoint, model.getFrameId(link),
                                        placement, pin.FrameType.OP_FRAME))

    def self_distances_m(self, q_rad: np.ndarray | None = None) -> list[tuple[float, int, int, np.ndarray, np.ndarray]]:
        """Per (self point, segment) pair: ``(surface distance m, point index, segment index, the point, the
        nearest point of the segment)`` (world positions, m); at ``q_rad``, or at the last kinematics call."""
        if q_rad is not None:
            pin.framesForwardKinematics(self.model, self.data, np.asarray(q_rad, dtype=float))
        out = []
        oMf = self.data.oMf
        for i, (f, r) in enumerate(self._self_points):
            p = oMf[f].translation
            for k, (f0, f1, rs) in enumerate(self._segments):
                s0, s1 = oMf[f0].translation, oMf[f1].translation
                d = s1 - s0
                t = min(1.0, max(0.0, float((p - s0) @ d) / max(float(d @ d), 1e-12)))
                c = s0 + t * d
                out.append((float(np.linalg.norm(p - c)) - r - rs, i, k, p.copy(), c))
        return out

    def pair_gradient(self, q_rad: np.ndarray, point: int, segment: int) -> np.ndarray:
        """``∂d/∂q`` (m per rad, model order) of the surface distance between self point ``point`` and segment
        ``segment`` at ``q_rad`` (where the two are apart)."""
        q = np.asarray(q_rad, dtype=float)
        pair = next(x for x in self.self_distances_m(q) if x[1] == point and x[2] == segment)
        pin.computeJointJacobians(self.model, self.data, q)
        return self._pair_gradient(point, segment, pair[3], pair[4])

    def _pair_gradient(self, i: int, k: int, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``∂d/∂q`` after ``computeJointJacobians``: the relative velocity of the point and the segment's nearest
        point along the line between them (the nearest point's own slide along the segment does not change d)."""
        gap = p - c
        n = gap / max(float(np.linalg.norm(gap)), 1e-9)
        J_p = pin.getFrameJacobian(self.model, self.data, self._self_points[i][0], pin.LOCAL_WORLD_ALIGNED)
        f0 = self._segments[k][0]
        J_s = pin.getFrameJacobian(self.model, self.data, f0, pin.LOCAL_WORLD_ALIGNED)
        # the segment's nearest point moves with its link: v = v_start + ω × (c − start)
        J_c = J_s[:3] - _skew(c - self.data.oMf[f0].translation) @ J_s[3:]
        return n @ (J_p[:3] - J_c)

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
        if not self._frames and not (self._self_points and self._segments):
            return qdot
        h = self.heights_m(q_rad)  # (also the kinematics the self pairs read)
        self.lowest_m = float(h.min()) if h.size else float("inf")
        low = np.flatnonzero(h < self.clearance_m + self.margin_m)
        near = [pair for pair in self.self_distances_m() if pair[0] < self.self_clearance_m + self.margin_m]
        self.closest_self_m = min((pair[0] for pair in near), default=float("inf"))
        if low.size == 0 and not near:
            return qdot
        pin.computeJointJacobians(self.model, self.data, np.asarray(q_rad, dtype=float))
        rows = []  # (a = ∂z/∂q, a·a, the lowest allowed a·q̇: minus the speed it can brake from in time)
        two_b = self.joint_accel_limit_rad_s2  # 2 × (ā/2): half the budget, the IK's own change takes the rest
        for dist, i, k, p, c in near:
            a = self._pair_gradient(i, k, p, c)
            aa, closing = float(a @ a), float(a @ qdot)
            if closing < 0.0 and aa > 1e-12:
                rows.append((a, aa, -math.sqrt(two_b * math.sqrt(aa) * max(dist - self.self_clearance_m, 0.0))))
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


def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]×``: ``_skew(v) @ w == v × w``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
