"""A demonstration a person would give for the side grasp of a standing bottle: the hand ends moving
along the approach axis (the physics trials' default DS).

Why not ``config/default_demo.csv``: that demonstration ends moving diagonally, down and along the
direction the fingers close (in its final tool frame the last motion is ≈ (+0.18 down, +0.26 along the
finger axis, +0.18 along the approach)), so with a real 65 mm bottle between 85 mm fingers a finger
comes down on the bottle: in physics most trials fail as ``pushed_away`` (measured in
docs/grasping.md). This one comes from behind and above, finishes turning the gripper from "pointing
down" to "pointing forward" by 70 % of the path, and covers its last ~15 cm nearly straight along the
approach axis z_G (a cubic Bézier whose last control point is 0.2 m behind the grasp along −z_G), with a
minimum-jerk speed profile, 3 s at 100 Hz.

Frame: the robot base (z up), m; quaternions scalar-first ``[w, x, y, z]``. The last pose is the grasp:
target_node's default side grasp (tool z = +x, tool x = down) of a bottle at (0.70, 0, 0.1).
"""

from __future__ import annotations

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.demonstration import Demonstration, validate

DURATION_S = 3.0
RATE_HZ = 100.0
START_M = np.array([0.40, -0.12, 0.35])
#: How far behind the grasp (along −z_G, m) the Bézier's last control point lies: the length of the straight approach.
APPROACH_CONTROL_M = 0.12
GRASP_M = np.array([0.70, 0.0, 0.10])
#: tool z down with tool x back toward the robot (−x; the physics trials' home, trial.Q0_RAD) and the side grasp
#: (+90° about y: tool z = +x, tool x down): a 90° pitch about base y.
Q_START = np.array([0.0, 0.0, 1.0, 0.0])
Q_GRASP = np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])


def side_grasp_demonstration(duration_s: float = DURATION_S, rate_hz: float = RATE_HZ) -> Demonstration:
    """The demonstration of the module docstring (validated like a loaded file)."""
    t = np.arange(0.0, duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    tau = t / duration_s
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    approach = quat.rotate(Q_GRASP, np.array([0.0, 0.0, 1.0]))
    c1 = START_M + np.array([0.05, 0.05, 0.0])
    c2 = GRASP_M - APPROACH_CONTROL_M * approach
    b = s[:, None]
    x = ((1 - b) ** 3 * START_M + 3 * (1 - b) ** 2 * b * c1 + 3 * (1 - b) * b**2 * c2 + b**3 * GRASP_M)
    u = np.clip(s / 0.7, 0.0, 1.0)
    u = u * u * (3.0 - 2.0 * u)
    q_rel = quat.mul(Q_GRASP, quat.conj(Q_START))
    q = quat.mul(quat.power(q_rel, u), Q_START)
    return validate(t, x, quat.make_continuous(q), source="side grasp demonstration")
