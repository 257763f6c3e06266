"""Hold a target at rest at its recent mean, so the arm does not chase Vicon flicker (docs/design.md §2.12).

A bottle standing on the table is still, but its measured pose is not: noise of a millimetre or two, and
when a marker is half-occluded or two reconstructions compete, a flicker of several millimetres between
two poses, many times a second. The outlier gate lets both through (they are within its slack, and a
real object can move that far). Re-anchoring the DS at every such sample makes the arm follow the flicker:
near the goal the DS's stiffness is 10–40 s⁻¹, so a 5 Hz flicker of 8 mm reverses the joint velocities
ten times a second.

**Rule.** Keep the accepted samples of the last ``window_s`` (by stamp, s). The target is *at rest* when
the window spans at least 0.8 ``window_s`` and

- every sample lies within ``radius_m`` of the window's mean position and within ``radius_rad`` of its
  mean orientation (it stays in a small ball), and
- the means of the window's older and newer halves differ by at most ``drift_m`` and ``drift_rad`` (it
  is not creeping through the ball); once held, by at most :data:`LEAVE_DRIFT_FACTOR` times that
  (hysteresis: when a flicker starts, the newer half holds more of the displaced samples for a moment).

At rest the pose handed on is the *held pose*: the window mean (the sign-aligned, normalised mean
quaternion) when rest began, re-centred on the current window mean at once when that leaves a deadband
of ``drift_m`` / ``drift_rad`` around it, and inside the deadband walked toward it at
:data:`FOLLOW_M_S` / :data:`FOLLOW_RAD_S` (so no offset of up to ``drift_m`` stays behind); its twist
is zero. Otherwise the newest sample and the estimated twist pass through unchanged. The window mean of
a flicker of amplitude A and period P ripples by about ``A·P/(2 window_s)`` (noise of σ by ``σ/√n`` for
n samples), within the deadband for the defaults and an 8 mm flicker at 5 Hz, so the held pose hardly
moves (0.35 mm peak to peak). Why not hand on the mean itself: near the goal the DS's orientation
reference turns by a few mrad per millimetre of position, so even a 1.6 mm ripple of the attractor turns
the wrist back and forth. The price is a delay at the
onset of motion: an object starting at speed v leaves the ball after ``radius_m/v`` (0.1 s at 0.1 m/s with
the defaults), and the pose then steps from the held pose to the newest sample (by about ``radius_m``). A
creep slower than ``2 LEAVE_DRIFT_FACTOR drift_m/window_s`` (2.4 cm/s) stays held: the held pose follows
it in deadband steps, up to ``v window_s/2 + drift_m`` behind (4.5 mm at 1 cm/s); the grasp gate counts
any target slower than 3 cm/s as at rest anyway (``grasp_max_target_speed_m_s``).

Frames: whatever the caller's are (the tracker passes the grasp pose in the base frame). Positions m,
quaternions scalar-first ``[w, x, y, z]``, times s. ``window_s = 0`` turns the hold off. No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from coupled_ds_ros.core import rest_window_kernel

__all__ = ["RestHold", "RestHoldConfig", "RestHoldOutput"]

#: the window must span this fraction of window_s before it can say "at rest" (a filling window is not)
_MIN_SPAN_FRACTION = 0.8
#: a held target is let go when its half-window means drift apart by more than this many ``drift_m`` /
#: ``drift_rad`` (hysteresis: the onset of a flicker moves them apart for a moment, by up to ~0.6 A)
LEAVE_DRIFT_FACTOR = 3.0
#: inside the deadband the held pose walks toward the window mean at this speed (m/s, rad/s): slow enough
#: that a flicker's ripple of the mean (±0.8 mm at 5 Hz) moves it by 0.35 mm, fast enough that no deadband
#: offset (up to drift_m) stays behind a bottle at rest for more than a second
FOLLOW_M_S = 0.002
FOLLOW_RAD_S = 0.01


@dataclass(frozen=True)
class RestHoldConfig:
    """Settings of :class:`RestHold` (units in the names); ``window_s = 0`` turns it off."""

    window_s: float = 0.5
    radius_m: float = 0.01
    drift_m: float = 0.002
    radius_rad: float = 0.05
    drift_rad: float = 0.01

    def problem(self) -> str | None:
        """Why these settings cannot be used, or None."""
        for name in ("window_s", "radius_m", "drift_m", "radius_rad", "drift_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                return f"rest hold: {name} must be finite and ≥ 0, got {value}"
        if self.window_s > 5.0:
            return f"rest hold: window_s must be ≤ 5 s (the hold delays the onset of motion), got {self.window_s}"
        return None


class RestHoldOutput(NamedTuple):
    """The pose to hand on (m, wxyz) and whether it is the held mean (then its twist is zero)."""

    p: np.ndarray
    q: np.ndarray
    held: bool


class RestHold:
    """See the module docstring."""

    def __init__(self, config: RestHoldConfig | None = None) -> None:
        self.config = config or RestHoldConfig()
        problem = self.config.problem()
        if problem:
            raise ValueError(problem)
        # the window: rows [_start, _end) of preallocated arrays, oldest first (compacted when the end is reached)
        self._t, self._p, self._q = np.zeros(256), np.zeros((256, 3)), np.zeros((256, 4))
        self._mean_p, self._mean_q = np.zeros(3), np.zeros(4)
        self.reset()
        if self.enabled:
            rest_window_kernel.warm()  # compiled (or loaded) now, not in the first Vicon callback

    @property
    def enabled(self) -> bool:
        return self.config.window_s > 0.0

    def reset(self) -> None:
        """Forget the window (a re-acquisition or a gap: the history says nothing about now)."""
        self._start = self._end = 0
        self.held = False
        self._hold: tuple[np.ndarray, np.ndarray] | None = None
        self._last_stamp_s = 0.0  # stamp of the last sample that was held (s)

    def update(self, stamp_s: float, p: np.ndarray, q: np.ndarray) -> RestHoldOutput:
        """One accepted sample (stamp s, increasing; position m; unit quaternion wxyz) → what to hand on."""
        if not self.enabled:
            return RestHoldOutput(p, q, False)
        c = self.config
        self._append(float(stamp_s), p, q)
        t = self._t
        while t[self._start] < stamp_s - c.window_s:
            self._start += 1
        n = self._end - self._start
        if stamp_s - t[self._start] < _MIN_SPAN_FRACTION * c.window_s or n < 4:
            self.held, self._hold = False, None
            return RestHoldOutput(p, q, False)
        p_mean, q_mean = self._mean_p, self._mean_q
        spread_m, spread_rad, drift_m, drift_rad = rest_window_kernel.window_stats(
            self._p[self._start:self._end], self._q[self._start:self._end], p_mean, q_mean)
        leave = LEAVE_DRIFT_FACTOR if self._hold is not None else 1.0  # hysteresis
        at_rest = (spread_m <= c.radius_m and spread_rad <= c.radius_rad
                   and drift_m <= leave * c.drift_m and drift_rad <= leave * c.drift_rad)
        if not at_rest:
            self.held, self._hold = False, None
            return RestHoldOutput(p, q, False)
        dt_s = min(max(stamp_s - self._last_stamp_s, 0.0), 0.1) if self._hold is not None else 0.0
        if self._hold is None:
            self._hold = (p_mean.copy(), q_mean.copy())  # rest began: hold the mean
        hold = self._hold
        # re-centred at once when the mean left the deadband, else walked toward it slowly (no offset stays)
        rest_window_kernel.move_hold(hold[0], hold[1], p_mean, q_mean, c.drift_m, c.drift_rad,
                                     FOLLOW_M_S * dt_s, FOLLOW_RAD_S * dt_s)
        self._last_stamp_s = float(stamp_s)
        self.held = True
        return RestHoldOutput(hold[0].copy(), hold[1].copy(), True)

    def _append(self, stamp_s: float, p: np.ndarray, q: np.ndarray) -> None:
        """Add a sample at the window's end (room made by moving the window to the front, or doubling)."""
        if self._end == len(self._t):
            n = self._end - self._start
            if n >= len(self._t) // 2:  # more than half full: grow
                size = 2 * len(self._t)
                self._t = np.concatenate([self._t[self._start:self._end], np.zeros(size - n)])
                self._p = np.concatenate([self._p[self._start:self._end], np.zeros((size - n, 3))])
                self._q = np.concatenate([self._q[self._start:self._end], np.zeros((size - n, 4))])
            else:
                self._t[:n], self._p[:n], self._q[:n] = (self._t[self._start:self._end], self._p[self._start:self._end],
                                                         self._q[self._start:self._end])
            self._start, self._end = 0, n
        i = self._end
        self._t[i] = stamp_s
        self._p[i] = p
        self._q[i] = q
        self._end += 1

