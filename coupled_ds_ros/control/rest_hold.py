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
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from coupled_ds_ros.core import quaternion as quat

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
        self._samples: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self.reset()

    @property
    def enabled(self) -> bool:
        return self.config.window_s > 0.0

    def reset(self) -> None:
        """Forget the window (a re-acquisition or a gap: the history says nothing about now)."""
        self._samples.clear()
        self.held = False
        self._hold: tuple[np.ndarray, np.ndarray] | None = None
        self._last_stamp_s = 0.0  # stamp of the last sample that was held (s)

    def update(self, stamp_s: float, p: np.ndarray, q: np.ndarray) -> RestHoldOutput:
        """One accepted sample (stamp s, increasing; position m; unit quaternion wxyz) → what to hand on."""
        if not self.enabled:
            return RestHoldOutput(p, q, False)
        c, window = self.config, self._samples
        window.append((float(stamp_s), np.asarray(p, dtype=float), np.asarray(q, dtype=float)))
        while window[0][0] < stamp_s - c.window_s:
            window.popleft()
        span_s = stamp_s - window[0][0]
        if span_s < _MIN_SPAN_FRACTION * c.window_s or len(window) < 4:
            self.held, self._hold = False, None
            return RestHoldOutput(p, q, False)
        ps = np.array([s[1] for s in window])
        qs = np.array([s[2] for s in window])
        qs *= np.where(qs @ qs[-1] < 0.0, -1.0, 1.0)[:, None]  # one hemisphere: q and −q are one rotation
        p_mean, q_mean = ps.mean(axis=0), quat.normalize(qs.sum(axis=0))
        half = len(window) // 2
        q_old, q_new = quat.normalize(qs[:half].sum(axis=0)), quat.normalize(qs[half:].sum(axis=0))
        drift = LEAVE_DRIFT_FACTOR if self._hold is not None else 1.0  # hysteresis
        at_rest = (
            float(np.max(np.linalg.norm(ps - p_mean, axis=1))) <= c.radius_m
            and float(np.max(quat.distance(qs, q_mean))) <= c.radius_rad
            and float(np.linalg.norm(ps[half:].mean(axis=0) - ps[:half].mean(axis=0))) <= drift * c.drift_m
            and float(quat.distance(q_new, q_old)) <= drift * c.drift_rad
        )
        if not at_rest:
            self.held, self._hold = False, None
            return RestHoldOutput(p, q, False)
        if self._hold is None:
            self._last_stamp_s = float(stamp_s)
        hold = self._hold
        if (hold is None or float(np.linalg.norm(p_mean - hold[0])) > c.drift_m
                or float(quat.distance(q_mean, hold[1])) > c.drift_rad):
            self._hold = hold = (p_mean, q_mean)  # (re-)centred at once when the mean left the deadband
        else:  # ... and within it, walked toward the mean slowly, so no offset stays behind
            dt_s = min(max(stamp_s - self._last_stamp_s, 0.0), 0.1)
            u = quat.log(quat.mul(q_mean, quat.conj(hold[1])))  # hold → mean, half-angle vector (rad)
            u = _toward(np.zeros(3), u, 0.5 * FOLLOW_RAD_S * dt_s)
            self._hold = hold = (_toward(hold[0], p_mean, FOLLOW_M_S * dt_s),
                                 quat.normalize(quat.mul(quat.exp(u), hold[1])))
        self._last_stamp_s = float(stamp_s)
        self.held = True
        return RestHoldOutput(hold[0], hold[1], True)


def _toward(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """``a`` moved toward ``b`` by at most ``step`` (Euclidean)."""
    d = b - a
    n = float(np.linalg.norm(d))
    return b.copy() if n <= step else a + d * (step / n)
