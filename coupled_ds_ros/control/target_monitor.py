"""The target side of the loop as a ROS-free cycle object: Vicon samples in, grasp pose and state out.

:class:`TargetMonitor` wraps the :class:`~coupled_ds_ros.control.target_tracker.TargetTracker` (validation,
occlusion, outlier gate, twist estimate, calibration ``T_bG = T_bW T_WO T_OG``) with the node's state
machine: WAITING_FOR_TARGET until the first good pose, TRACKING, STALE_INPUT once no good pose arrived
for ``timeout_s`` on the caller's clock (``now_s``, s) — then the tracker's history is reset (the next
pose is accepted wherever the bottle is) and the caller publishes one zero target twist.

**Extrapolation through short dropouts** (:class:`Extrapolation`, off unless given). A carried bottle does
not stop when Vicon loses it: holding the last pose makes the arm stop while the person walks on into the
open fingers (docs/grasping.md, in physics). So when no good pose arrived for more than ``after_s`` and the
last accepted twist is *plausible* — linear speed in [``min_speed_m_s``, ``max_speed_m_s``] and angular
speed ≤ ``max_angular_speed_rad_s``, all finite — :meth:`TargetMonitor.step` returns a prediction of the
grasp pose at ``now_s``, the last pose moved on with that twist (constant twist: ``p = p₀ + v Δt``,
``q = exp(½ ω Δt) ⊗ q₀``, ω world-frame, Δt since the last good pose's receipt), and the same twist.
Bounded: only for Δt ≤ ``horizon_s``; after that the last prediction is held and the usual timeout runs,
so the target goes STALE_INPUT after ``timeout_s + horizon_s`` (after ``timeout_s``, as without
extrapolation, when the last twist was not plausible: a still bottle — below ``min_speed_m_s`` the twist is
Vicon noise — is held, never drifted). :attr:`TargetMonitor.extrapolating` says when it is predicting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from coupled_ds_ros.control.state import State
from coupled_ds_ros.control.target_tracker import (
    DropReason,
    StalenessMonitor,
    TargetTracker,
    TrackerConfig,
    TrackResult,
)
from coupled_ds_ros.core import quaternion as quat


@dataclass(frozen=True)
class Extrapolation:
    """How :class:`TargetMonitor` predicts the target through a Vicon dropout (see the module docstring).

    ``horizon_s``: longest prediction, s since the last good pose (0: off). ``after_s``: no good pose for
    longer than this before predicting, s (a few Vicon periods: normal jitter never triggers it).
    ``min_speed_m_s`` / ``max_speed_m_s``: the last twist's linear speed must lie in this range, m/s (below:
    a still bottle's noise, held; above: not a carried bottle, an estimate not to trust).
    ``max_angular_speed_rad_s``: and its angular speed at most this, rad/s.
    """

    horizon_s: float = 0.0
    after_s: float = 0.03
    min_speed_m_s: float = 0.05
    max_speed_m_s: float = 1.0
    max_angular_speed_rad_s: float = 3.0

    def problem(self) -> str | None:
        """Why these settings cannot be used, or None."""
        if not (self.horizon_s >= 0.0 and self.after_s >= 0.0):
            return f"extrapolation horizon_s and after_s must be ≥ 0 s, got {self.horizon_s}, {self.after_s}"
        if not 0.0 <= self.min_speed_m_s <= self.max_speed_m_s:
            return (f"extrapolation speeds must satisfy 0 ≤ min ≤ max m/s, got {self.min_speed_m_s}, "
                    f"{self.max_speed_m_s}")
        if not self.max_angular_speed_rad_s >= 0.0:
            return f"extrapolation max_angular_speed_rad_s must be ≥ 0, got {self.max_angular_speed_rad_s}"
        return None

    def plausible(self, v_m_s: np.ndarray, omega_rad_s: np.ndarray) -> bool:
        """Whether a twist (base frame, m/s, rad/s) may be extrapolated (finite, speeds within the bounds)."""
        if self.horizon_s <= 0.0 or not (np.all(np.isfinite(v_m_s)) and np.all(np.isfinite(omega_rad_s))):
            return False
        speed = math.sqrt(float(v_m_s @ v_m_s))
        return (self.min_speed_m_s <= speed <= self.max_speed_m_s
                and math.sqrt(float(omega_rad_s @ omega_rad_s)) <= self.max_angular_speed_rad_s)


class Prediction(NamedTuple):
    """The target predicted at ``now_s``: grasp pose (base frame, m, scalar-first), the twist it was moved
    with (m/s, world-frame rad/s), and ``age_s`` since the last good pose (s)."""

    p_grasp_base: np.ndarray
    q_grasp_base: np.ndarray
    v_grasp_base: np.ndarray
    omega_grasp_base: np.ndarray
    age_s: float


class TargetStep(NamedTuple):
    """One status cycle: the state, whether the target just went stale (publish a zero twist), and the
    predicted target while extrapolating through a dropout (publish it as the target), else None."""

    state: State
    went_stale: bool
    prediction: Prediction | None = None


class TargetMonitor:
    """See the module docstring.

    Args:
        config: the tracker settings (calibration, gates, filter).
        timeout_s: no good pose for this long → STALE_INPUT, s (plus the horizon while extrapolating).
        extrapolation: prediction through dropouts; None = off (hold the last pose until the timeout).
    """

    def __init__(self, config: TrackerConfig, timeout_s: float, extrapolation: Extrapolation | None = None) -> None:
        self.tracker = TargetTracker(config)
        self.staleness = StalenessMonitor(timeout_s)
        self.extrapolation = self._checked(extrapolation)
        self.state = State.WAITING_FOR_TARGET
        self.source_fault = ""  # set by the node's graph check: more than one Vicon source
        self._last: TrackResult | None = None  # the last accepted sample (its pose and twist)
        self.extrapolating = False  # a prediction was returned by the last step
        self.extrapolations = 0  # dropouts bridged by a prediction (count of starts)

    @staticmethod
    def _checked(extrapolation: Extrapolation | None) -> Extrapolation:
        extrapolation = extrapolation or Extrapolation()
        if problem := extrapolation.problem():
            raise ValueError(problem)
        return extrapolation

    def _may_extrapolate(self) -> bool:
        last = self._last
        return last is not None and self.extrapolation.plausible(last.v_grasp_base, last.omega_grasp_base)

    def stale_after_s(self) -> float:
        """Age of the last good pose (s) beyond which the target is stale: ``timeout_s``, plus the horizon
        when the last twist may be extrapolated."""
        horizon = self.extrapolation.horizon_s if self._may_extrapolate() else 0.0
        return self.staleness.timeout_s + horizon

    def predict(self, now_s: float) -> Prediction | None:
        """The target at ``now_s`` moved on with the last twist, if a dropout may be bridged now, else None."""
        e, last = self.extrapolation, self._last
        age = self.staleness.age_s(now_s)
        if self.state is not State.TRACKING or not e.after_s < age <= e.horizon_s or not self._may_extrapolate():
            return None
        v, w = last.v_grasp_base, last.omega_grasp_base
        return Prediction(last.p_grasp_base + v * age, quat.integrate(last.q_grasp_base, w, age), v.copy(),
                          w.copy(), age)

    def on_pose(self, now_s: float, frame_id: str, stamp_s: float, p_WO: np.ndarray, q_WO: np.ndarray) -> TrackResult:
        """One Vicon sample (object pose in W: m, scalar-first; its frame and stamp) received at ``now_s``."""
        if self.source_fault:
            self.tracker.dropped[DropReason.UNTRUSTED_SOURCE.value] += 1
            return TrackResult(DropReason.UNTRUSTED_SOURCE)
        result = self.tracker.update(now_s, stamp_s, p_WO, q_WO, frame_id)
        if result.accepted:
            self.staleness.mark_good(now_s)
            self.state = State.TRACKING
            self._last = result
            self.extrapolating = False
        return result

    def step(self, now_s: float) -> TargetStep:
        """The state at ``now_s``; resets the tracker when the target goes stale."""
        if self.source_fault:
            went_stale = self.state is State.TRACKING
            self.state = State.FAULT
            self._forget()
            return TargetStep(self.state, went_stale)
        if self.state is State.FAULT:
            self.state = State.WAITING_FOR_TARGET
        if self.state is State.TRACKING and self.staleness.age_s(now_s) > self.stale_after_s():
            self.state = State.STALE_INPUT
            self._forget()  # the next pose is accepted wherever the bottle is now
            return TargetStep(self.state, True)
        prediction = self.predict(now_s)
        if prediction is not None and not self.extrapolating:
            self.extrapolations += 1
        self.extrapolating = prediction is not None
        return TargetStep(self.state, False, prediction)

    def _forget(self) -> None:
        self.tracker.reset()
        self._last = None
        self.extrapolating = False

    def reconfigure(self, config: TrackerConfig, timeout_s: float, extrapolation: Extrapolation | None = None) -> None:
        """New settings; counters are kept, the history restarts (no extrapolation from the old one)."""
        extrapolation = self._checked(extrapolation)
        self.tracker.reconfigure(config)
        self.staleness.timeout_s = timeout_s
        self.extrapolation = extrapolation
        self._last = None
        self.extrapolating = False
