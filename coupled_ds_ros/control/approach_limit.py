"""Near the grasp, no faster than a late loop can correct: the approach speed bound. No ROS imports.

The DS is stiff near its attractor. Its speed falls linearly only within about ``r0`` of the goal
(docs/design.md §2.5: ``γ1 = v / sqrt(‖Px‖² + (λ1 r0)²)``), so there its linearisation has rates of
``v/r0`` along the demonstrated line and ``λ2 v/r0`` across it: 11 1/s and 44 1/s for the shipped model.
A sampled loop that applies, until its next tick, a twist computed from a pose ``τ`` seconds old moves the
TCP by ``K τ e`` before it can correct. At ``K τ ≳ 1`` it overshoots, and the TCP hovers in and out of the
grasp tolerance instead of settling. We measured this with two stacks of separate nodes on one starved
core: the ik_node ticked at ~50 Hz with gaps up to 0.4 s, and for minutes the TCP never stayed within
5 mm for the 0.3 s dwell.

So while the target is at rest, the TCP's linear speed is kept to ``max_loop_gain · e / τ``:

- ``e`` is the TCP's distance from the grasp position (m);
- ``τ`` is the loop's delay estimate (s): twice the longest recent tick interval (one interval for the
  pose to reach the DS, one for the command to be held), plus the age of the twist being applied.

``K τ ≤ 0.5`` keeps a delayed first-order loop free of overshoot with margin (none below ``1/e ≈ 0.37`` of
pure delay; the hold adds half an interval). The longest recent interval is held and decays with time
constant ``hold_s``, so one late tick slows the last centimetres for about that long. On a loop that keeps
its rate the bound does not bind: at 500 Hz, ``τ`` ≈ 4–6 ms gives 80–125 1/s, above the DS's own 44 1/s.

Units: s, m, m/s. The caller's clock: every call takes the elapsed time, never reads one.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_LOOP_GAIN", "ApproachLimit"]

#: the bound on K·τ (dimensionless): the approach speed over the distance, times the loop delay
MAX_LOOP_GAIN = 0.5
#: how long the longest recent tick interval is remembered (time constant of its decay, s)
HOLD_S = 1.0
#: a longer interval counts as this long (s): a process stopped for minutes must not crawl for minutes
MAX_INTERVAL_S = 0.5


class ApproachLimit:
    """The approach speed bound of the module docstring, fed one tick interval per control step.

    Args:
        max_loop_gain: bound on ``K τ`` (> 0); ``math.inf`` turns the bound off.
        hold_s: time constant of the decay of the longest recent tick interval, s (> 0).
    """

    def __init__(self, max_loop_gain: float = MAX_LOOP_GAIN, hold_s: float = HOLD_S) -> None:
        if not max_loop_gain > 0.0:
            raise ValueError(f"max_loop_gain must be > 0, got {max_loop_gain}")
        if not (math.isfinite(hold_s) and hold_s > 0.0):
            raise ValueError(f"hold_s must be finite and > 0 s, got {hold_s}")
        self.max_loop_gain = float(max_loop_gain)
        self.hold_s = float(hold_s)
        self.interval_s = 0.0  # the longest recent tick interval (s), decayed
        self.limited = False  # the last call to limit() slowed the twist

    def on_tick(self, interval_s: float) -> None:
        """One control step ``interval_s`` (s) after the previous one."""
        dt = min(max(float(interval_s), 0.0), MAX_INTERVAL_S) if math.isfinite(interval_s) else MAX_INTERVAL_S
        self.interval_s = max(dt, self.interval_s * math.exp(-dt / self.hold_s))

    def delay_s(self, twist_age_s: float) -> float:
        """The loop delay estimate τ (s) for a twist ``twist_age_s`` old."""
        return 2.0 * self.interval_s + max(float(twist_age_s), 0.0)

    def speed_bound_m_s(self, distance_m: float, twist_age_s: float) -> float:
        """The linear speed bound (m/s) at ``distance_m`` (m) from the grasp position; inf before a tick."""
        tau = self.delay_s(twist_age_s)
        return math.inf if tau <= 0.0 else self.max_loop_gain * max(float(distance_m), 0.0) / tau

    def limit(self, twist: np.ndarray, distance_m: float, twist_age_s: float) -> np.ndarray:
        """The twist ``[v (m/s), ω (rad/s)]`` (6,) with its linear part scaled to the bound (the angular
        part as it is: the DS's orientation gain is low); the same array if it is within."""
        bound = self.speed_bound_m_s(distance_m, twist_age_s)
        v = twist[:3]
        speed = math.sqrt(float(v @ v))
        self.limited = speed > bound
        if not self.limited:
            return twist
        out = np.array(twist, dtype=float)
        out[:3] *= bound / speed
        return out
