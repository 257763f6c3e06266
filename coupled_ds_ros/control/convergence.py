"""When to close the gripper: the pose error held within tolerance for a dwell time. No ROS imports.

Poses in one frame (the arm base), positions in m, quaternions scalar-first ``[w, x, y, z]``, times in s
from any monotonic clock (the caller's ``t_s``).
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.core import quaternion as quat


class ConvergenceMonitor:
    """Says "close now" exactly once, after the pose error stayed within tolerance for a dwell time.

    ``within`` means ``‖p − p_target‖ ≤ position_tolerance_m`` **and** the rotation distance
    ``2 arccos|⟨q, q_target⟩| ≤ orientation_tolerance_rad``. Leaving tolerance (or a non-finite error,
    or time going backwards) restarts the dwell. After it fired it stays silent until :meth:`rearm`.

    Args:
        position_tolerance_m: position tolerance, m (> 0).
        orientation_tolerance_rad: orientation tolerance, rad (full angle, > 0).
        dwell_s: how long the error must hold within tolerance, s (≥ 0).
    """

    def __init__(self, position_tolerance_m: float, orientation_tolerance_rad: float, dwell_s: float) -> None:
        for name, v in (("position_tolerance_m", position_tolerance_m),
                        ("orientation_tolerance_rad", orientation_tolerance_rad), ("dwell_s", dwell_s)):
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"{name} must be finite and ≥ 0, got {v}")
        self.position_tolerance_m = float(position_tolerance_m)
        self.orientation_tolerance_rad = float(orientation_tolerance_rad)
        self.dwell_s = float(dwell_s)
        self.fired = False
        self._since_s: float | None = None  # when the current run within tolerance began
        self._last_t_s: float | None = None
        self.position_error_m = math.inf
        self.orientation_error_rad = math.inf

    @property
    def within(self) -> bool:
        """Within tolerance at the last update (the dwell is running)."""
        return self._since_s is not None

    def dwell_elapsed_s(self, t_s: float) -> float:
        """Time spent within tolerance so far, s (0 when outside)."""
        return 0.0 if self._since_s is None else max(0.0, t_s - self._since_s)

    def update_pose(
        self,
        t_s: float,
        p_m: np.ndarray,
        q_wxyz: np.ndarray,
        p_target_m: np.ndarray,
        q_target_wxyz: np.ndarray,
    ) -> bool:
        """Feed the end-effector and grasp poses at time ``t_s``; True exactly once (close now)."""
        pos_err = float(np.linalg.norm(np.asarray(p_m, dtype=float) - np.asarray(p_target_m, dtype=float)))
        ori_err = float(quat.distance(q_wxyz, q_target_wxyz))
        return self.update_errors(t_s, pos_err, ori_err)

    def update_errors(self, t_s: float, position_error_m: float, orientation_error_rad: float) -> bool:
        """Feed errors (m, rad) at time ``t_s`` (s); True exactly once (close now)."""
        self.position_error_m, self.orientation_error_rad = position_error_m, orientation_error_rad
        if self._last_t_s is not None and t_s < self._last_t_s:
            self._since_s = None  # clock jumped back: start over
        self._last_t_s = t_s
        inside = (
            math.isfinite(t_s)
            and position_error_m <= self.position_tolerance_m  # NaN compares False → outside
            and orientation_error_rad <= self.orientation_tolerance_rad
        )
        if not inside:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = t_s
        if self.fired or t_s - self._since_s < self.dwell_s:
            return False
        self.fired = True
        return True

    def outside(self) -> None:
        """Mark the pose as not within tolerance (e.g. no valid target): restarts the dwell."""
        self._since_s = None

    def rearm(self) -> None:
        """Allow one more close; the dwell starts over."""
        self.fired = False
        self._since_s = None
