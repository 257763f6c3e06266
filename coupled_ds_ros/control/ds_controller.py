"""The DS side of the loop as a ROS-free cycle object: latest inputs in, one base-frame twist out per tick.

Per :meth:`DsController.step` (docs/design.md §2.6, §2.8), all poses in the robot base frame b:

    end-effector pose (p_E, q_E) + grasp pose (p_G, q_G) ──> pose in G: x′ = R_Gᵀ(p_E − p_G), q′ = q̄_G ⊗ q_E
    ──> DS twist (ẋ′, ω′) in G ──> limit (one factor for the whole 6-D twist)
    ──> + target feedforward (v_G, ω_G), saturated (one factor)
    ──> v_E = R_G ẋ′ + v_G + ω_G × (p_E − p_G), ω_E = R_G ω′ + ω_G

**Stand-off while the target moves.** A DS converging onto a bottle that a person carries rides with the open
fingers a few millimetres from it, and any tracking error (a push, a Vicon dropout while the person walks on)
makes them touch it. So while the target moves faster than ``standoff_speed_m_s`` the attractor is held
``standoff_m`` behind the grasp pose along the approach axis (−z of the grasp frame G); once the target has
rested for ``standoff_hold_s`` the stand-off shrinks to zero at ``standoff_rate_m_s`` (the attractor moves
smoothly, the DS approaches the last centimetres as demonstrated). ``standoff_m = 0`` turns it off. "Moves" is
the **average** speed over the last ``standoff_hold_s`` (at least 0.1 s) above ``standoff_speed_m_s`` (between
the means of the window's oldest and newest quarters of samples:
:meth:`DsController.target_window_speed_m_s`), or the target twist above twice that (a fast motion is seen at
once); "rested" is neither, for a whole window. The instantaneous twist estimate alone is too noisy for the
threshold: under 1 mm of Vicon noise it exceeds 0.015 m/s in ~40 % and 0.03 m/s in ~1 % of the frames of a
still bottle, and stays below 0.045 m/s (measured over 30 s), so a threshold of 0.03 on it either never lets
the stand-off go or snaps it back 5 cm in the middle of the final approach.

Inputs are checked on arrival with the package's one input policy (:mod:`coupled_ds_ros.control.inputs`):
frame ``base_frame``, finite, unit quaternion. Freshness is judged on the caller's clock (``now_s``, s):
a target or end-effector pose older than its timeout gives a zero twist and STALE_INPUT (no end-effector
pose yet: STALE_INPUT, saying so), no target yet WAITING_FOR_TARGET, a non-finite DS output or an
evaluation error FAULT with zeros (the next good tick recovers). The caller owns the clock: tests drive it by hand.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from coupled_ds_ros.control.config import FromValues
from coupled_ds_ros.control.inputs import check_frame, check_pose, is_fresh
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import ds_step_kernel
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, TwistEvaluator, limit_twist
from coupled_ds_ros.core.frames import pose_in_grasp_frame, twist_to_base


@dataclass(frozen=True)
class DsConfig(FromValues):
    """Settings of :class:`DsController` (the ``ds_node`` parameters of the same names)."""

    base_frame: str = "base_link"
    target_timeout_s: float = 0.25
    ee_pose_timeout_s: float = 0.1
    max_linear_speed_m_s: float = 0.25
    max_angular_speed_rad_s: float = 1.0
    use_target_twist: bool = True
    max_feedforward_linear_m_s: float = 0.5
    max_feedforward_angular_rad_s: float = 1.5
    converged_position_m: float = 0.005
    converged_orientation_rad: float = 0.05
    standoff_m: float = 0.05
    standoff_speed_m_s: float = 0.03
    standoff_hold_s: float = 0.3
    standoff_rate_m_s: float = 0.05



class DsOutput(NamedTuple):
    """One tick: ``twist_base`` ``[v (3) m/s, ω (3) rad/s]`` in the base frame, the state and why."""

    twist_base: np.ndarray
    state: State
    reason: str


_Pose = tuple[np.ndarray, np.ndarray]


class DsController:
    """Coupled-DS twist for the latest inputs. See the module docstring.

    Args:
        ds: the fitted DS; its compiled evaluator is built here (one per controller: it keeps the
            180° side memory of docs/design.md §2.7 between ticks).
        config: settings; replace :attr:`config` at any time (a parameter change).
    """

    def __init__(self, ds: CoupledDS, config: DsConfig | None = None) -> None:
        self.ds = ds
        self.config = config or DsConfig()
        #: the DS twist at a pose of the grasp frame (:class:`TwistEvaluator`, with the 180° side memory);
        #: start-up checks time it (``ros.runtime.check_compiled_tick``)
        self.evaluator = ds.evaluator()
        #: the frame maths around the DS kernel as one compiled call (False: the numpy path; tests compare)
        self.compiled = ds_step_kernel.HAVE_KERNEL
        self._twist_buf, self._rel_buf = np.zeros(6), np.zeros(7)
        if self.compiled and type(self.evaluator) is TwistEvaluator:
            ds_step_kernel.warm(self.evaluator.kernel_args)  # compiled or loaded from the cache now, not in a tick
        self._target: _Pose | None = None
        self._target_rx_s: float | None = None
        self._target_twist = (np.zeros(3), np.zeros(3))
        self._target_twist_rx_s: float | None = None
        self._ee: _Pose | None = None
        self._ee_rx_s: float | None = None
        self.state = State.WAITING_FOR_TARGET
        self.reason = "no target received yet"
        self.last_relative_pose: _Pose | None = None
        self.source_fault = ""  # set by the node's graph check: an input with more than one source
        self.standoff_now_m = 0.0  # the current stand-off along −z_G (m)
        self._recent: deque[tuple[float, np.ndarray]] = deque()  # (receipt s, p_G m) over one window
        self._recent_added = 0  # samples ever added to _recent: what the speed cache is keyed on
        self._speed_cache: tuple[int, float] = (0, 0.0)  # (_recent_added, speed m/s)
        self._moving_s: float | None = None  # when the target was last seen moving
        self._last_step_s: float | None = None
        self.rejected: dict[str, int] = {"target": 0, "target_twist": 0, "ee_pose": 0}

    # ------------------------------------------------------------------------------ inputs

    def _pose_input(self, what: str, frame_id: str, p: np.ndarray, q: np.ndarray) -> tuple[_Pose | None, str | None]:
        reason = check_frame(frame_id, self.config.base_frame)
        if reason is None:
            check = check_pose(p, q)
            if check.ok:
                return (check.p, check.q), None
            reason = check.reason.value
        self.rejected[what] += 1
        return None, reason

    def on_target(self, now_s: float, frame_id: str, p: np.ndarray, q_wxyz: np.ndarray, *,
                  checked: bool = False) -> str | None:
        """A grasp pose (base frame, m, scalar-first) received at ``now_s``; the reason if refused.

        ``checked``: the pose was checked and normalised already in this process (the composed controller's
        TargetMonitor): only a finiteness check here, not the frame and pose checks of a message (~50 µs of
        a Vicon callback paced at 1 kHz)."""
        if checked:
            if not math.isfinite(float(p @ p) + float(q_wxyz @ q_wxyz)):
                self.rejected["target"] += 1
                return "non-finite"
            pose: _Pose | None = (np.array(p, dtype=float), np.array(q_wxyz, dtype=float))
        else:
            pose, reason = self._pose_input("target", frame_id, p, q_wxyz)
            if pose is None:
                return reason
        if self._target is not None and not is_fresh(self._target_rx_s, now_s, self.config.target_timeout_s):
            self.evaluator.reset()  # a target seen again after a gap: forget the 180° side memory
        self._target, self._target_rx_s = pose, now_s
        recent, window = self._recent, self._standoff_window_s
        if recent and now_s < recent[-1][0]:  # clock went back: start the window over
            recent.clear()
        recent.append((now_s, pose[0]))
        self._recent_added += 1
        while len(recent) > 1 and recent[1][0] <= now_s - window:  # keep one sample at or before the window
            recent.popleft()
        return None

    @property
    def _standoff_window_s(self) -> float:
        return max(self.config.standoff_hold_s, 0.1)

    def on_target_twist(self, now_s: float, frame_id: str, v: np.ndarray, w: np.ndarray, *,
                        checked: bool = False) -> str | None:
        """The grasp frame's own twist (base frame, m/s, world-frame rad/s); the reason if refused.
        ``checked``: estimated in this process (the frame is the base frame by construction): only the
        finiteness check, on one dot product."""
        if checked:
            reason = None if math.isfinite(float(v @ v) + float(w @ w)) else "non-finite"
        else:
            reason = check_frame(frame_id, self.config.base_frame)
            if reason is None and not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
                reason = "non-finite"
        if reason is not None:
            self.rejected["target_twist"] += 1
            return reason
        self._target_twist = (np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(w, dtype=float))
        self._target_twist_rx_s = now_s
        return None

    def on_ee_pose(self, now_s: float, frame_id: str, p: np.ndarray, q_wxyz: np.ndarray) -> str | None:
        """The end-effector (TCP) pose in the base frame; the reason if refused."""
        pose, reason = self._pose_input("ee_pose", frame_id, p, q_wxyz)
        if pose is None:
            return reason
        self._ee, self._ee_rx_s = pose, now_s
        return None

    def on_measured_ee_pose(self, now_s: float, p: np.ndarray, q_wxyz: np.ndarray) -> str | None:
        """The TCP pose computed in this process (forward kinematics of joint states already checked on
        arrival), in the base frame: stored without the frame and unit-quaternion checks of
        :meth:`on_ee_pose` (FK gives a unit quaternion), only a finiteness check. The reason if refused."""
        if not math.isfinite(float(p @ p) + float(q_wxyz @ q_wxyz)):
            self.rejected["ee_pose"] += 1
            return "non-finite"
        self._ee, self._ee_rx_s = (p, q_wxyz), now_s
        return None

    @property
    def target(self) -> _Pose | None:
        """The last accepted grasp pose (p m, q scalar-first), or None."""
        return self._target

    @property
    def ee_pose(self) -> _Pose | None:
        return self._ee

    def inputs_fresh(self, now_s: float) -> bool:
        """Target and end-effector pose both fresh at ``now_s``."""
        c = self.config
        return is_fresh(self._target_rx_s, now_s, c.target_timeout_s) and is_fresh(
            self._ee_rx_s, now_s, c.ee_pose_timeout_s
        )

    def input_ages_s(self, now_s: float) -> dict[str, float]:
        """Seconds since each input was last accepted (inf: never), for diagnostics."""
        def age(t: float | None) -> float:
            return math.inf if t is None else now_s - t

        return {"target": age(self._target_rx_s), "target_twist": age(self._target_twist_rx_s),
                "ee_pose": age(self._ee_rx_s)}

    # -------------------------------------------------------------------------------- tick

    def step(self, now_s: float) -> DsOutput:
        """This tick's base-frame twist for the inputs held at ``now_s`` (s, the caller's clock)."""
        try:
            out = self._step(now_s)
        except Exception as exc:  # one bad input must not kill the loop: zeros, and say why
            self.evaluator.reset()
            out = self._hold(State.FAULT, f"DS evaluation failed: {type(exc).__name__}: {exc}")
        self.state, self.reason = out.state, out.reason
        return out

    def _step(self, now_s: float) -> DsOutput:
        c = self.config
        if self.source_fault:
            return self._hold(State.FAULT, self.source_fault)
        if self._target is None:
            return self._hold(State.WAITING_FOR_TARGET, "no target received yet")
        if not is_fresh(self._target_rx_s, now_s, c.target_timeout_s):
            return self._hold(State.STALE_INPUT, f"target older than {c.target_timeout_s} s")
        if self._ee is None:  # (the IK publishes it once it has joint states: not yet "too old")
            return self._hold(State.STALE_INPUT, "no end-effector pose received yet")
        if not is_fresh(self._ee_rx_s, now_s, c.ee_pose_timeout_s):
            return self._hold(State.STALE_INPUT, f"end-effector pose older than {c.ee_pose_timeout_s} s")
        p_G, q_G = self._target
        p_E, q_E = self._ee
        standoff = self._standoff(now_s)
        if self.compiled and type(self.evaluator) is TwistEvaluator:
            return self._step_compiled(now_s, p_G, q_G, p_E, q_E, float(standoff))
        p_A = p_G - _standoff_offset(q_G, standoff) if standoff > 0.0 else p_G  # the attractor
        x_rel, q_rel = pose_in_grasp_frame(p_E, q_E, p_A, q_G)
        twist_rel, _ = limit_twist(self.evaluator(x_rel, q_rel), c.max_linear_speed_m_s, c.max_angular_speed_rad_s)
        v_G = w_G = _ZERO3
        if c.use_target_twist and is_fresh(self._target_twist_rx_s, now_s, c.target_timeout_s):
            ff, _ = limit_twist(np.concatenate(self._target_twist), c.max_feedforward_linear_m_s,
                                c.max_feedforward_angular_rad_s)  # fmt: skip
            v_G, w_G = ff[:3], ff[3:]
        v_E, w_E = twist_to_base(twist_rel[:3], twist_rel[3:], p_E, p_A, q_G, v_G, w_G)
        twist = np.concatenate([v_E, w_E])
        if not math.isfinite(float(twist @ twist)):
            self.evaluator.reset()
            return self._hold(State.FAULT, "DS produced a non-finite twist")
        self.last_relative_pose = (x_rel, q_rel)
        if standoff > 0.0:
            return DsOutput(twist, State.TRACKING, f"holding {standoff * 1000:.0f} mm behind the moving target")
        near = (math.sqrt(float(x_rel @ x_rel)) <= c.converged_position_m
                and float(quat.angle(q_rel)) <= c.converged_orientation_rad)  # fmt: skip
        return DsOutput(twist, State.CONVERGED, "at the grasp pose") if near else DsOutput(twist, State.TRACKING, "")

    def _step_compiled(self, now_s: float, p_G: np.ndarray, q_G: np.ndarray, p_E: np.ndarray, q_E: np.ndarray,
                       standoff: float) -> DsOutput:
        """The rest of :meth:`_step` as one compiled call (core/ds_step_kernel.py: the same formulas)."""
        c = self.config
        ev = self.evaluator
        ff = bool(c.use_target_twist and is_fresh(self._target_twist_rx_s, now_s, c.target_timeout_s))
        v_G, w_G = self._target_twist
        twist, rel = self._twist_buf, self._rel_buf
        total = ds_step_kernel.ds_step(
            p_E, q_E, p_G, q_G, standoff, ev.kernel_args, ev.hysteresis_now, ev.error_prev, ev.error_out,
            ev.latent_position, ev.twist_out, float(c.max_linear_speed_m_s), float(c.max_angular_speed_rad_s),
            ff, v_G, w_G, float(c.max_feedforward_linear_m_s), float(c.max_feedforward_angular_rad_s),
            twist, rel)  # fmt: skip
        ev.commit()
        if not math.isfinite(total):
            self.evaluator.reset()
            return self._hold(State.FAULT, "DS produced a non-finite twist")
        x_rel, q_rel = rel[:3].copy(), rel[3:].copy()
        self.last_relative_pose = (x_rel, q_rel)
        twist = twist.copy()
        if standoff > 0.0:
            return DsOutput(twist, State.TRACKING, f"holding {standoff * 1000:.0f} mm behind the moving target")
        near = (math.sqrt(float(x_rel @ x_rel)) <= c.converged_position_m
                and float(quat.angle(q_rel)) <= c.converged_orientation_rad)  # fmt: skip
        return DsOutput(twist, State.CONVERGED, "at the grasp pose") if near else DsOutput(twist, State.TRACKING, "")

    def target_window_speed_m_s(self) -> tuple[float, float]:
        """(average speed of the grasp position over the last window, m/s; span of the samples held, s).

        The distance between the mean of the newest quarter of the window's samples and the mean of the oldest
        quarter, over the time between their mean stamps: exact for a steady motion, and under Vicon noise
        σ per axis ~√(k/2) times steadier than the two end samples alone (k samples a quarter; with 2 mm noise
        at 200 Hz the end samples' difference exceeded 0.03 m/s over 0.3 s in ~2 % of the frames of a still
        bottle, so the stand-off never let go: grasp_sim's noisy scenario)."""
        recent = self._recent
        n = len(recent)
        if n < 2:
            return 0.0, 0.0
        span = recent[-1][0] - recent[0][0]
        if self._speed_cache[0] == self._recent_added:  # (the count and the newest stamp can repeat after a reset)
            return self._speed_cache[1], span
        k = max(1, n // 4)
        t_old = p_old = t_new = p_new = 0.0
        for i in range(k):
            t_old += recent[i][0]
            p_old = p_old + recent[i][1]
            t_new += recent[n - 1 - i][0]
            p_new = p_new + recent[n - 1 - i][1]
        dt = max((t_new - t_old) / k, 0.5 * self._standoff_window_s)  # a window still filling: not a rate
        speed = float(np.linalg.norm(p_new - p_old)) / k / dt
        self._speed_cache = (self._recent_added, speed)
        return speed, span

    def _standoff(self, now_s: float) -> float:
        """The stand-off (m) for this tick: full while the target moves, shrinking once it has rested."""
        c = self.config
        dt = 0.0 if self._last_step_s is None else min(max(now_s - self._last_step_s, 0.0), 0.1)
        self._last_step_s = now_s
        if c.standoff_m <= 0.0:
            self.standoff_now_m = 0.0
            return 0.0
        speed, span = self.target_window_speed_m_s()
        fresh = is_fresh(self._target_twist_rx_s, now_s, c.target_timeout_s)
        speed_now = math.sqrt(float(self._target_twist[0] @ self._target_twist[0])) if fresh else 0.0
        window = self._standoff_window_s
        if speed > c.standoff_speed_m_s or speed_now > 2.0 * c.standoff_speed_m_s:  # moving: hold off at once
            self._moving_s = now_s
            self.standoff_now_m = c.standoff_m
        elif span >= window - 1e-9 and (self._moving_s is None or now_s - self._moving_s >= window - 1e-9):
            self.standoff_now_m = max(0.0, self.standoff_now_m - c.standoff_rate_m_s * dt)  # rested: close in
        return self.standoff_now_m

    @staticmethod
    def _hold(state: State, reason: str) -> DsOutput:
        return DsOutput(np.zeros(6), state, reason)


_ZERO3 = np.zeros(3)


def _standoff_offset(q_G: np.ndarray, standoff_m: float) -> np.ndarray:
    """``R(q_G) [0, 0, standoff]`` (m): the stand-off along the grasp frame's z axis. The scalar rotation on
    floats (``quat.rotate`` broadcasts arrays: ~20 µs a call in the tick), the same arithmetic."""
    w, x, y, z = q_G.tolist()
    return np.array(quat.rotate_components(w, x, y, z, 0.0, 0.0, standoff_m))
