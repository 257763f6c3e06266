"""Where the TCP may go: a box, a reach sphere, a table plane and no closer to the base axis than a radius,
in the robot base frame. No ROS imports.

The guard acts on the TCP's **linear** velocity only (m/s, base frame): within ``margin_m`` of a face the
component pointing out through that face is scaled by ``d / margin_m`` (``d`` the distance to the face),
so it reaches zero at the face and motion along or away from the face is untouched; past a face the
outward component is zero. Rotation is never limited (it does not move the TCP point). A grasp pose
outside the region is refused with the face it is beyond.

Defaults: the UR5e reaches 0.85 m (UR5e data sheet) and the 2F-85 TCP sits 0.15 m beyond ``tool0``, so the
TCP stays within 1.0 m of the shoulder (``d1 = 0.1625`` m above ``base_link``); the table top is the
plane z = 0 of the base frame; the box keeps the TCP within ±0.9 m in x and y and below 1.2 m; the TCP
stays ``base_radius_m`` = 0.1 m from the base's z axis: the UR5e's base and shoulder housings fill a
column of radius ≈ 0.075 m there (UR5e data sheet: ⌀ 149 mm foot), and the column above and below the base
is where Universal Robots' manual says not to move the tool (shoulder singularity). A target inside it
collides with the robot itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Workspace:
    """The allowed TCP region in the base frame (m). ``enabled=False`` turns the guard off."""

    enabled: bool = True
    x_min_m: float = -0.9
    x_max_m: float = 0.9
    y_min_m: float = -0.9
    y_max_m: float = 0.9
    table_z_m: float = 0.0
    z_max_m: float = 1.2
    reach_m: float = 1.0
    shoulder_z_m: float = 0.1625
    margin_m: float = 0.05
    #: the TCP stays this far from the base's z axis (m; 0 turns the face off)
    base_radius_m: float = 0.1
    #: the links (elbow, forearm, wrists) stay this far above the table plane ``table_z_m``, their downward
    #: motion braked within ``link_margin_m`` above it (:mod:`coupled_ds_ros.control.link_clearance`);
    #: on with ``link_clearance_enabled`` (and ``enabled``), as ik_node's parameters of those names (the same
    #: defaults). m.
    link_clearance_enabled: bool = True
    link_clearance_m: float = 0.005
    link_margin_m: float = 0.15
    #: also keep the wrists and the gripper off the upper arm and the shoulder (the same braking law); off by
    #: default (docs/method.md: it stalls the default demonstration's grasp near the base). ik_node's
    #: ``self_clearance_enabled``.
    self_clearance_enabled: bool = False

    def __post_init__(self) -> None:
        empty = [f"{axis}: min {lo} m ≥ max {hi} m" for axis, lo, hi in (
            ("x", self.x_min_m, self.x_max_m), ("y", self.y_min_m, self.y_max_m), ("z", self.table_z_m, self.z_max_m))
            if not lo < hi]  # fmt: skip
        if empty:
            raise ValueError(f"empty workspace box ({'; '.join(empty)})")
        bad = [f"{n} = {v}" for n, v in (("reach_m", self.reach_m), ("margin_m", self.margin_m),
                                          ("link_margin_m", self.link_margin_m)) if not v > 0.0]
        if bad:
            raise ValueError(f"{', '.join(bad)}: must be > 0 m")
        if not 0.0 <= self.base_radius_m < self.reach_m:
            raise ValueError(f"base_radius_m must be in [0, reach_m), got {self.base_radius_m} m")

    def _faces(self, p: np.ndarray) -> list[tuple[str, float, np.ndarray]]:
        """(name, signed distance inside (m), outward unit normal) for every face at the point p."""
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        r_vec = np.array([x, y, z - self.shoulder_z_m])
        r = math.sqrt(float(r_vec @ r_vec))
        faces = [
            ("x_min", x - self.x_min_m, np.array([-1.0, 0.0, 0.0])),
            ("x_max", self.x_max_m - x, np.array([1.0, 0.0, 0.0])),
            ("y_min", y - self.y_min_m, np.array([0.0, -1.0, 0.0])),
            ("y_max", self.y_max_m - y, np.array([0.0, 1.0, 0.0])),
            ("table", z - self.table_z_m, np.array([0.0, 0.0, -1.0])),
            ("z_max", self.z_max_m - z, np.array([0.0, 0.0, 1.0])),
        ]
        if r > 1e-9:
            faces.append(("reach", self.reach_m - r, r_vec / r))
        r_xy = math.hypot(x, y)
        if self.base_radius_m > 0.0:  # on the axis itself any horizontal direction leads out: normal (-1, 0, 0)
            inward = np.array([-x / r_xy, -y / r_xy, 0.0]) if r_xy > 1e-9 else np.array([-1.0, 0.0, 0.0])
            faces.append(("base_column", r_xy - self.base_radius_m, inward))
        return faces

    def outside(self, p: np.ndarray) -> str | None:
        """The face a point (m, base frame) is beyond, with the distance, or None when inside."""
        if not self.enabled:
            return None
        for name, d, _ in self._faces(p):
            if d < 0.0:
                return f"{-d * 1000:.0f} mm beyond the {name} face"
        return None

    def limit(self, p_tcp: np.ndarray, v_tcp: np.ndarray) -> tuple[np.ndarray, bool]:
        """The TCP linear velocity (m/s) with its outward components scaled near/past faces; and if limited."""
        if not self.enabled:
            return v_tcp, False
        v = np.array(v_tcp, dtype=float)
        limited = False
        for _, d, n in self._faces(p_tcp):
            if d >= self.margin_m:
                continue
            out = float(v @ n)
            if out <= 0.0:
                continue
            keep = max(d, 0.0) / self.margin_m
            v -= (1.0 - keep) * out * n
            limited = True
        return v, limited
