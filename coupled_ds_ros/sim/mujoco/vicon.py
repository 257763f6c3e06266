"""What a Vicon bridge reports about the bottle in the physics scene (no ROS here).

Modelled on OPT4SMART's ros2-vicon-receiver (the first bridge of docs/design.md §5.4): one ``PoseStamped`` per frame on
``vicon/<subject>/<segment>`` (so ``/vicon/bottle/bottle``), ``header.frame_id`` its ``world_frame``
parameter (default ``map``), ``header.stamp`` the node clock when the frame is read, translation in m,
rotation ``x, y, z, w``. It does **not** check the SDK's occlusion flag: when the segment is not tracked
the SDK returns translation (0, 0, 0) and the identity rotation, and the bridge publishes exactly that.

Here the segment is tracked while at least ``min_markers`` of the bottle's markers are seen by at least
two cameras (rays from each marker to the eight Vicon cameras, blocked by the arm, the gripper, the
hand; a marker under a finger pad is hidden) and no scripted dropout is running. A tracked pose is the
bottle frame O moved by ``origin_error_m`` (the object model's origin is never exactly on the bottle
axis: the grasp-offset error) plus white noise (``noise_m`` per axis, rotation ``exp(½ noise_rad n)``).
Poses: base frame = Vicon world (identity calibration), m, quaternions ``[w, x, y, z]`` in this module.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.sim.mujoco.world import PhysicsWorld

#: OPT4SMART ros2-vicon-receiver defaults.
VICON_TOPIC = "/vicon/bottle/bottle"
VICON_FRAME_ID = "map"


@dataclass
class ViconModel:
    """See the module docstring. ``dropouts_s``: (start, end) windows (s) of scripted tracking loss."""

    rate_hz: float = 100.0
    noise_m: float = 0.0005
    noise_rad: float = 0.003
    origin_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dropouts_s: tuple[tuple[float, float], ...] = ()
    min_markers: int = 3
    seed: int = 0
    occluded_frames: int = 0
    dropout_frames: int = 0
    frames: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng([self.seed, 7])

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def measure(self, world: PhysicsWorld) -> tuple[np.ndarray, np.ndarray, bool]:
        """One Vicon frame now: ``(p (3,) m, q (4,) wxyz, tracked)``; untracked = zeros + identity."""
        self.frames += 1
        t = world.time_s
        if any(a <= t < b for a, b in self.dropouts_s):
            self.dropout_frames += 1
            return np.zeros(3), quat.IDENTITY.copy(), False
        if world.visible_markers() < self.min_markers:
            self.occluded_frames += 1
            return np.zeros(3), quat.IDENTITY.copy(), False
        p, q = world.bottle_pose()
        p = p + quat.rotate(q, np.asarray(self.origin_error_m, dtype=float))
        n = self._rng.standard_normal(6)
        p = p + self.noise_m * n[:3]
        q = quat.normalize(quat.mul(quat.exp(0.5 * self.noise_rad * n[3:]), q))
        return p, q, True
