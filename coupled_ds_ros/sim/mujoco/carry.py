"""Where the person's hand takes the bottle: carried through the air, put down on the table or held out, let go.

A :class:`CarryPath` is a pure function of time (s from the trial start) and of the release time: the pose of
the hand, which is the pose of the bottle frame O while the hand holds it (base frame, m, quaternion
``[w, x, y, z]``). Position and the roll/pitch/yaw channels are clamped cubic splines through random waypoints
(zero velocity at both ends), reaching the last knot at :attr:`CarryPath.arrive_s`. Two kinds:

- **put-down** (``hold_until_grasp`` False): the last two knots are upright, above and at the put-down spot,
  so the bottle lands flat; the hand lets go at the last knot (:attr:`CarryPath.release_s` = ``arrive_s``).
- **hand-over** (``hold_until_grasp`` True): the last knot is a spot in the air in front of the robot where
  the person holds the bottle out, upright, still or drifting at ``drift_m_s`` (≤ 5 mm/s), never below
  ``floor_z_m``. The release is not known in advance (:attr:`CarryPath.release_s` is ``inf``): the runner
  decides it (the person lets go a reaction time after the gripper reports an object) and passes it to
  :meth:`CarryPath.hand_pose`.

After the release the hand opens and withdraws up and away (+x, +z) from where it was at the release.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from coupled_ds_ros.core import quaternion as quat


def euler_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``R_z(yaw) R_y(pitch) R_x(roll)`` as ``[w, x, y, z]`` (rad)."""
    qx = quat.exp(np.array([0.5 * roll, 0.0, 0.0]))
    qy = quat.exp(np.array([0.0, 0.5 * pitch, 0.0]))
    qz = quat.exp(np.array([0.0, 0.0, 0.5 * yaw]))
    return quat.mul(quat.mul(qz, qy), qx)


#: The hand's withdrawal after the release (m, base frame): up and away from the robot.
WITHDRAW_M = (0.15, 0.0, 0.2)
#: The fastest a held-out bottle drifts (m/s).
MAX_DRIFT_M_S = 0.005


@dataclass(frozen=True)
class CarryPath:
    """Knots (times s, positions m (k, 3), roll/pitch/yaw rad (k, 3)); see the module docstring.

    ``hold_until_grasp``: a hand-over (held after the last knot until a release given at run time) rather
    than a put-down (released at the last knot). ``drift_m_s``: the held bottle's drift after the last knot
    (m/s, base frame; at most :data:`MAX_DRIFT_M_S`), its z never below ``floor_z_m`` (m).
    """

    times_s: tuple[float, ...]
    positions_m: tuple[tuple[float, float, float], ...]
    rpy_rad: tuple[tuple[float, float, float], ...]
    withdraw_s: float = 1.0
    hold_until_grasp: bool = False
    drift_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    floor_z_m: float = -math.inf

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0.0):
            raise ValueError(f"carry knot times must increase, got {self.times_s}")
        if np.linalg.norm(self.drift_m_s) > MAX_DRIFT_M_S + 1e-12:
            raise ValueError(f"drift {self.drift_m_s} m/s faster than {MAX_DRIFT_M_S} m/s")
        object.__setattr__(self, "_pos", CubicSpline(t, np.asarray(self.positions_m, float), bc_type="clamped"))
        object.__setattr__(self, "_rpy", CubicSpline(t, np.asarray(self.rpy_rad, float), bc_type="clamped"))

    @property
    def scenario(self) -> str:
        """``"handover"`` or ``"put_down"``."""
        return "handover" if self.hold_until_grasp else "put_down"

    @property
    def arrive_s(self) -> float:
        """When the hand reaches the last knot (s): the put-down spot, or the hand-over's holding spot."""
        return float(self.times_s[-1])

    @property
    def release_s(self) -> float:
        """When the hand lets go, if known in advance (s): the last knot for a put-down, ``inf`` for a
        hand-over (the runner decides it; see :meth:`hand_pose`)."""
        return math.inf if self.hold_until_grasp else self.arrive_s

    @property
    def put_down_m(self) -> np.ndarray:
        """The last knot (m): where the bottle is put down, or where a hand-over is held out."""
        return np.array(self.positions_m[-1], dtype=float)

    def held_m(self, t_s: float) -> np.ndarray:
        """Where the hand holds O at ``t_s`` ≥ :attr:`arrive_s` (m): the last knot plus the drift, z floored."""
        p = self.put_down_m + np.asarray(self.drift_m_s) * max(0.0, t_s - self.arrive_s)
        p[2] = max(p[2], self.floor_z_m)
        return p

    def hand_pose(self, t_s: float, release_s: float | None = None,
                  still_from_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose at ``t_s`` (s): ``(p (3,) m, q (4,) wxyz)``.

        Along the splines until :attr:`arrive_s`, then held (drifting) at :meth:`held_m` until the release,
        then withdrawing from the pose it had at the release (0.25 m up and away over ``withdraw_s``).
        ``release_s`` (s): when the hand lets go; None = :attr:`release_s` (for a hand-over: not yet, it keeps
        holding). ``still_from_s`` (s): from then on the held hand stops drifting (a person who feels the robot's
        grasp holds still until they let go).
        """
        t_rel = self.release_s if release_s is None else max(release_s, self.times_s[0])
        t0, t1 = self.times_s[0], self.arrive_s
        th = min(t_s, t_rel)  # the hand moves as carried/held until the release
        if still_from_s is not None:
            th = min(th, max(still_from_s, t1))  # …and holds still once it felt the grasp
        tc = min(max(th, t0), t1)
        p = np.asarray(self._pos(tc), dtype=float) if th <= t1 else self.held_m(th)
        r = np.asarray(self._rpy(tc), dtype=float)
        if t_s > t_rel:  # withdraw over withdraw_s (smoothstep)
            u = min(1.0, (t_s - t_rel) / self.withdraw_s)
            s = u * u * (3.0 - 2.0 * u)
            p = p + s * np.array(WITHDRAW_M)
        return p, euler_quat(*r)


def random_carry(
    rng: np.random.Generator,
    rest_z_m: float,
    duration_s: tuple[float, float] = (4.0, 9.0),
    waypoints: int = 3,
    max_speed_m_s: float = 0.2,
    put_down_x_m: tuple[float, float] = (0.62, 0.75),
    put_down_y_m: tuple[float, float] = (-0.15, 0.15),
    handover: bool = False,
    handover_x_m: tuple[float, float] = (0.60, 0.75),
    handover_y_m: tuple[float, float] = (-0.15, 0.15),
    handover_z_m: tuple[float, float] = (0.15, 0.30),
) -> CarryPath:
    """A random carry (see the module docstring): starts in the air in front of the robot, ``waypoints``
    random knots in a box above the table, then

    - put-down: above the put-down spot, then down on it (bottle frame O at ``rest_z_m`` + 1 mm);
    - hand-over (``handover``): to a spot in the air (O in ``handover_x_m`` × ``handover_y_m`` ×
      ``handover_z_m``), where it is held upright, still (half the hand-overs) or drifting at 0.5–5 mm/s in a
      random direction, never lower than 2 cm between the bottle's bottom and the table;

    with the bottle's x_O pointing roughly away from the robot (yaw = bearing ± 20°), so the side grasp is
    reachable. ``rest_z_m`` (m): the height of O above the table when the bottle stands (half its height,
    :attr:`~coupled_ds_ros.sim.mujoco.objects.BottleSpec.rest_z_m`); the carried heights are drawn above it
    (start O 0.12–0.22 m, waypoints 0.10–0.25 m above ``rest_z_m``), so a tall bottle's bottom stays ≥ 8 cm
    above the table while carried, tilted by ≤ 10°. Knot spacing keeps the chord speed ≤ ``max_speed_m_s``.
    """
    if handover:
        x_put, y_put = rng.uniform(*handover_x_m), rng.uniform(*handover_y_m)
    else:
        x_put, y_put = rng.uniform(*put_down_x_m), rng.uniform(*put_down_y_m)
    yaw_put = math.atan2(y_put, x_put) + math.radians(rng.uniform(-20.0, 20.0))
    pts = [np.array([rng.uniform(0.62, 0.78), rng.uniform(-0.25, 0.25), rest_z_m + rng.uniform(0.12, 0.22)])]
    rpy = [np.array([*np.radians(rng.uniform(-8.0, 8.0, 2)), math.radians(rng.uniform(-30.0, 30.0))])]
    for _ in range(waypoints):
        pts.append(np.array([rng.uniform(0.6, 0.8), rng.uniform(-0.25, 0.25), rest_z_m + rng.uniform(0.10, 0.25)]))
        rpy.append(np.array([*np.radians(rng.uniform(-10.0, 10.0, 2)), math.radians(rng.uniform(-35.0, 35.0))]))
    drift = np.zeros(3)
    floor_z = -math.inf
    if handover:
        floor_z = rest_z_m + 0.02  # the bottom 2 cm above the table
        pts.append(np.array([x_put, y_put, max(rng.uniform(*handover_z_m), floor_z)]))
        rpy.append(np.array([0.0, 0.0, yaw_put]))
        direction = rng.standard_normal(3)
        speed = rng.uniform(0.0005, MAX_DRIFT_M_S) if rng.uniform() < 0.5 else 0.0
        drift = speed * direction / np.linalg.norm(direction)
    else:
        pts.append(np.array([x_put, y_put, rest_z_m + 0.06]))
        rpy.append(np.array([0.0, 0.0, yaw_put]))
        pts.append(np.array([x_put, y_put, rest_z_m + 0.001]))
        rpy.append(np.array([0.0, 0.0, yaw_put]))
    # Chord lengths → durations, then scaled to a random total inside duration_s (never faster than the bound).
    chords = np.array([np.linalg.norm(b - a) for a, b in itertools.pairwise(pts)])
    seg = np.maximum(chords * 1.5 / max_speed_m_s, 0.6)
    seg[-1] = max(seg[-1], 1.2)  # the set-down (or the arrival at the holding spot) is slow
    total = rng.uniform(*duration_s)
    seg *= max(1.0, total / seg.sum())
    times = np.concatenate([[0.0], np.cumsum(seg)])
    return CarryPath(tuple(times.tolist()), tuple(tuple(p.tolist()) for p in pts),
                     tuple(tuple(r.tolist()) for r in rpy), hold_until_grasp=handover,
                     drift_m_s=tuple(float(v) for v in drift), floor_z_m=floor_z)


def static_carry(p_m: np.ndarray, yaw_rad: float = 0.0) -> CarryPath:
    """A bottle already standing at ``p_m`` (released at t = 0, the hand withdraws)."""
    p = tuple(float(v) for v in p_m)
    return CarryPath((-1.0, 0.0), (p, p), ((0.0, 0.0, yaw_rad), (0.0, 0.0, yaw_rad)), withdraw_s=0.5)
