"""The robot side of the loop as a ROS-free cycle object: TCP twist → UR joint command, gripper, safety.

:class:`IkSupervisor` decides everything ``ik_node`` does; the node only stores messages and hands them
on (like moveit_servo's ``Servo`` and ``servo_node``). The caller passes its clock (``now_s``, s) to every
call, so every decision is testable with a fake clock. Frames: twists, targets and the TCP pose in the
robot base frame (linear m/s, angular rad/s world-frame), quaternions scalar-first ``[w, x, y, z]``.

Per :meth:`IkSupervisor.step`:

1. **Gripper**: poll the backend's result. A close that ends on an object (or a backend that cannot tell)
   is GRASPED, then an optional lift along base +z (``post_grasp_lift_m``). A close that ends on nothing
   is a *missed grasp*: open, back off along the TCP's approach axis (−z_TCP), re-arm, let the DS
   converge again; after ``max_grasp_attempts`` closes on nothing, FAULT with the reason. A failed
   command is FAULT.
2. **Inputs** (one policy, :mod:`coupled_ds_ros.control.inputs`): joint states merged by name, fresh
   within ``command_timeout_s``; the twist fresh, finite, not absurd, in ``base_frame``, stamped within
   ``twist_max_age_s`` of the caller's clock (zero stamps only with ``allow_unstamped_twist``).
   After any stop for bad or stale input, motion resumes only once every input has been good for
   ``resume_after_s`` (so a flood of bad messages cannot make the arm stop and start many times a second).
3. **Robot follows?** (:class:`~coupled_ds_ros.control.follow_monitor.FollowMonitor`): when the arm does not
   execute the command for ``follow_timeout_s`` (protective stop, paused program, speed slider at 0):
   HOLD — zeros at once, the limiter reset. After ``hold_s`` the supervisor probes with a command no
   larger than one cycle's acceleration step, and releases the limiter (a ramp from rest) once the
   arm moves with it: when the robot resumes, the command it finds is at most ``a_max·dt``.
4. **Grasp**: close once when the TCP stayed within tolerance of a fresh grasp pose for the dwell while
   the target is at rest; a grasp pose outside the workspace is TARGET_OUT_OF_WORKSPACE (stop).
5. **Motion**: near a target at rest, the twist's linear speed bounded by what this loop's delay lets it
   correct without overshoot (:mod:`~coupled_ds_ros.control.approach_limit`); its linear part limited by
   the workspace guard, then damped least squares
   (:class:`~coupled_ds_ros.core.kinematics.DlsIkController`: speed and acceleration limits, one factor each).

**Stops.** Every stop ramps the joint velocity down with one factor within the acceleration limit, or
faster if needed to end within ``max_stop_time_s`` (a category-2 style stop): stale or refused inputs, a
second source, a grasp, the gripper failing (FAULT), the workspace, a lifecycle deactivate or shutdown
(:meth:`begin_stop`; :meth:`resume` after a deactivate).
The ramp is a function of the time since the stop began (``q̇(t) = q̇₀ · max(0, 1 − a·(t − t₀)/max|q̇₀|)``,
``a = max(joint_accel_limit_rad_s2, max|q̇₀| / max_stop_time_s)``), so it ends within ``max_stop_time_s``
of the clock however late the ticks come. Zeros at once only where the command itself cannot be trusted:
an internal error or a non-finite IK result (FAULT), and HOLD (the arm is not moving anyway; its
controller must not find a stale speed when it resumes).

**Time.** Everything that depends on the rate uses the time measured since the last :meth:`step` (the
``now_s`` the caller passes), not ``1 / rate_hz``: the acceleration limit, the position-mode integration,
the stop ramp. A step later than ``TICK_GAP_PERIODS`` periods after the last one is a gap
(the process was starved or stopped): the acceleration limiter then restarts from what the arm does now
(its measured joint velocity, joint by joint never above the command stored before the gap nor of the
other sign, and no further from that command than the acceleration limit allows over the gap: a push or a
noisy estimate must not become a command, a stale estimate not a step), and the elapsed time counted toward
the acceleration step is capped at ``TICK_GAP_PERIODS`` periods. The HOLD probe is the exception: its command
is bounded by one period's acceleration step, as the arm finds it at once when it resumes.

**Graph.** The node feeds every check of the ROS graph (:meth:`IkSupervisor.on_graph_check`): a second
source on an input or another publisher on the command topic is FAULT with a ramped stop. A node that
checks the graph (:meth:`IkSupervisor.require_graph_check`) commands nothing but zeros until a check made
``startup_graph_wait_s`` after its start (discovery settled) has run, so a second ik_node started beside a
running one never drives the arm, not even for the moments before it has seen the first.

**Command interface.** ``velocity``: the output is the joint velocity (rad/s) for
``forward_velocity_controller`` (keeps applying the last command: a dead node leaves the arm moving).
``position``: the output is a joint position (rad) integrated from that velocity for
``forward_position_controller`` (a dead node leaves the arm holding still); the integration restarts from
the measured position whenever motion restarts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from coupled_ds_ros.control.approach_limit import ApproachLimit
from coupled_ds_ros.control.config import FromValues
from coupled_ds_ros.control.convergence import ConvergenceMonitor
from coupled_ds_ros.control.follow_monitor import FollowMonitor
from coupled_ds_ros.control.gripper import AsyncGripper, GripperBackend
from coupled_ds_ros.control.inputs import check_frame, check_pose, check_stamp, check_twist, is_fresh
from coupled_ds_ros.control.joint_states import JointStateFault, JointStateMerger, JointStateRejection
from coupled_ds_ros.control.link_clearance import UR5E_SELF_POINTS, LinkClearance
from coupled_ds_ros.control.state import Phase, State
from coupled_ds_ros.control.workspace import Workspace
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import ArmKinematics, DlsConfig, DlsIkController

COMMAND_INTERFACES = ("velocity", "position")


@dataclass(frozen=True)
class IkConfig(FromValues):
    """Settings of :class:`IkSupervisor` (the ``ik_node`` parameters of the same names; units in names)."""

    rate_hz: float = 500.0
    base_frame: str = "base_link"
    command_interface: str = "velocity"
    command_timeout_s: float = 0.1
    twist_max_age_s: float = 0.5
    allow_unstamped_twist: bool = False
    max_input_linear_speed_m_s: float = 3.0
    max_input_angular_speed_rad_s: float = 8.0
    target_timeout_s: float = 0.5
    resume_after_s: float = 0.1
    max_stop_time_s: float = 0.3
    follow_timeout_s: float = 0.3
    hold_s: float = 0.5
    grasp_position_tolerance_m: float = 0.005
    grasp_orientation_tolerance_rad: float = 0.05
    grasp_max_target_speed_m_s: float = 0.03
    grasp_max_target_angular_speed_rad_s: float = 0.3
    grasp_dwell_s: float = 0.3
    grasp_target_smoothing_s: float = 0.1
    max_grasp_attempts: int = 3
    missed_grasp_backoff_m: float = 0.05
    backoff_speed_m_s: float = 0.05
    post_grasp_lift_m: float = 0.0
    lift_speed_m_s: float = 0.05
    post_grasp_lift_delay_s: float = 1.0
    gripper_settle_s: float = 1.0
    startup_graph_wait_s: float = 1.0

    def __post_init__(self) -> None:
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(f"command_interface={self.command_interface!r} is not one of {list(COMMAND_INTERFACES)}")
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        if self.max_grasp_attempts < 1:
            raise ValueError(f"max_grasp_attempts must be ≥ 1, got {self.max_grasp_attempts}")
        if not (math.isfinite(self.grasp_target_smoothing_s) and self.grasp_target_smoothing_s >= 0.0):
            raise ValueError(f"grasp_target_smoothing_s must be ≥ 0 s, got {self.grasp_target_smoothing_s}")



class IkOutput(NamedTuple):
    """One cycle: ``command`` (UR joint order: rad/s for velocity, rad for position), state, reason."""

    command: np.ndarray
    state: State
    reason: str


_ZERO3 = np.zeros(3)
#: after joint states from two sources (positions that jumped further than the arm can move), FAULT until
#: none came for this long (s): a joint_state_publisher at 10 Hz or a replay interleaved with the arm's
#: stream would otherwise stop and restart the arm at every conflicting message
JOINT_STATE_CONFLICT_HOLD_S = 1.0
#: a step later than this many control periods after the last one is a gap (module docstring, Time)
TICK_GAP_PERIODS = 5.0


class IkSupervisor:
    """See the module docstring.

    Args:
        kinematics: the arm model (TCP, joint order, base frame).
        config: supervisor settings; ``dls``: the IK limits (speed, acceleration, damping, bounds).
        gripper: the gripper backend (blocking ones run on a worker thread via :class:`AsyncGripper`).
        command_names: the joint order of the output (default: the model's).
        workspace: the TCP region (default: :class:`Workspace` defaults).
    """

    def __init__(
        self,
        kinematics: ArmKinematics,
        config: IkConfig | None = None,
        dls: DlsConfig | None = None,
        gripper: GripperBackend | None = None,
        command_names: list[str] | None = None,
        workspace: Workspace | None = None,
    ) -> None:
        from coupled_ds_ros.control.gripper import NullGripper

        self.config = config or IkConfig()
        self.kinematics = kinematics
        self.controller = DlsIkController(kinematics, dls or DlsConfig())
        self.workspace = workspace or Workspace()
        self.clearance = _link_clearance(kinematics, self.workspace, self.controller.config)
        self.gripper = AsyncGripper(gripper or NullGripper())
        names = list(command_names or kinematics.joint_names)
        if sorted(names) != sorted(kinematics.joint_names):
            raise ValueError(f"command joints {names} are not the model's joints {list(kinematics.joint_names)}")
        self.command_names = names
        self._model_to_command = np.array([kinematics.joint_names.index(n) for n in names])
        self.joints = JointStateMerger(kinematics.joint_names)
        self.monitor = ConvergenceMonitor(self.config.grasp_position_tolerance_m,
                                          self.config.grasp_orientation_tolerance_rad, self.config.grasp_dwell_s)
        self.follow = FollowMonitor(self.config.follow_timeout_s)
        self.ee_pose: tuple[np.ndarray, np.ndarray] | None = None  # TCP (p m, q wxyz) at the last cycle's joints
        self._J = np.zeros((6, kinematics.nv))
        self._measured_version = -1
        self._twist: np.ndarray | None = None
        self._twist_rx_s: float | None = None
        self._twist_stamp_s = 0.0  # when the DS computed the held twist (s; its stamp, or receipt if unstamped)
        self.approach = ApproachLimit()  # near a still target, no faster than this loop can correct
        self._twist_seen = False
        self._target: tuple[np.ndarray, np.ndarray] | None = None
        self._gate_target: tuple[np.ndarray, np.ndarray] | None = None  # what the close gate judges (_smoothed)
        self._target_rx_s: float | None = None
        self._target_speed = (0.0, 0.0)
        self._target_twist_rx_s: float | None = None
        self._clean_since_s: float | None = None  # every input good since then (resume hysteresis)
        self._phase: Phase | None = None
        self._phase_reason = ""
        self._phase_start_p: np.ndarray | None = None
        self._backoff_dir: np.ndarray | None = None
        self._now_s = 0.0
        self._settle_until_s = 0.0
        self._settle_blind = False  # the settle is for a gripper without feedback (not the lift delay)
        self._hold_since_s: float | None = None
        self._probe_ok = 0
        self._q_cmd: np.ndarray | None = None  # position interface: integrated command (model order)
        self.grasp_attempts = 0  # closes that ended on nothing since the last re-arm
        self.missed_grasps = 0  # closes that ended on nothing, in total
        self.gripper_close_requests = 0
        self.rejected = {"joint_states": 0, "twist": 0, "target": 0, "target_twist": 0}
        self.source_fault = ""  # set by the node's graph check: an input with more than one source
        self._graph_wait_from_s: float | None = None  # require_graph_check: the node's start (s)
        self._graph_settled = True  # a graph check after the discovery settle time has run (or none required)
        self._js_conflict: tuple[float, str] | None = None  # (time, reason) of the last two-source joint state
        self.state = State.WAITING_FOR_TARGET
        self.reason = ""
        self.last_qdot_model = np.zeros(kinematics.nv)
        self._prev_step_s: float | None = None  # the clock of the last step (s)
        self._dt_s = 1.0 / self.config.rate_hz  # this step's elapsed time (s), clamped: see dt_s
        self._stop: tuple[float, np.ndarray, float, float] | None = None  # ramp: (t0 s, q̇0, peak, decel)
        self._ramped = False  # this step's command came from the stop ramp
        self._stopping = False  # begin_stop: a deactivate or shutdown (until resume)

    @property
    def phase(self) -> Phase | None:
        """What the supervisor does besides following the twist (:class:`Phase`); None = following it."""
        return self._phase

    @property
    def gave_up_grasping(self) -> bool:
        """FAULT because the last of ``max_grasp_attempts`` closes ended on nothing (a missed grasp), not for
        another reason (a failed gripper command, an internal error); until :meth:`rearm`."""
        return self._phase is Phase.FAULT and self.grasp_attempts >= self.config.max_grasp_attempts

    # ------------------------------------------------------------------------------ graph checks

    def require_graph_check(self, now_s: float) -> None:
        """The node checks the ROS graph (one source per input, nobody else on its command topic).

        From ``now_s`` (the node's start, s) no motion is commanded (zeros only) until
        :meth:`on_graph_check` has reported a check made at least ``startup_graph_wait_s`` later: before
        discovery has settled a second ik_node already driving the arm is invisible, and a new node that
        moved at once would interleave its commands with it (measured: the TCP moved 7.8 and 14.4 mm toward the
        second node's pose before that node's first check).
        """
        self._graph_wait_from_s = now_s
        self._graph_settled = False

    def on_graph_check(self, now_s: float, reason: str) -> None:
        """The verdict of a graph check made at ``now_s`` (s): '' = clean, else the reason (FAULT, ramped stop,
        until a check finds the graph clean again)."""
        self.source_fault = reason
        if self._graph_wait_from_s is not None and now_s - self._graph_wait_from_s >= self.config.startup_graph_wait_s:
            self._graph_settled = True

    # ---------------------------------------------------------------------------------- inputs

    def on_joint_state(self, now_s: float, names: list[str], positions: list[float],
                       stamp_s: float) -> JointStateRejection | None:
        """A JointState received at ``now_s`` (merged by name). Why it was rejected, or None."""
        reason = self.joints.update(now_s, names, positions, stamp_s)
        if reason is not None:
            self.rejected["joint_states"] += 1
            self._clean_since_s = None
            if reason.kind is JointStateFault.SECOND_SOURCE:
                self._js_conflict = (now_s, reason.text)
        return reason

    def on_twist(self, now_s: float, frame_id: str, stamp_s: float, v: np.ndarray, w: np.ndarray) -> str | None:
        """The DS twist (base frame). The rejection reason (the arm then stops), or None."""
        c = self.config
        twist = np.concatenate((np.asarray(v, float), np.asarray(w, float)))
        reason = (check_frame(frame_id, c.base_frame)
                  or check_twist(twist, c.max_input_linear_speed_m_s, c.max_input_angular_speed_rad_s)
                  or check_stamp(stamp_s, now_s, c.twist_max_age_s, c.allow_unstamped_twist))  # fmt: skip
        if reason is not None:
            self.rejected["twist"] += 1
            self._twist = self._twist_rx_s = None
            self._clean_since_s = None
            return reason
        self._twist, self._twist_rx_s = twist, now_s
        self._twist_stamp_s = stamp_s if stamp_s > 0.0 else now_s
        self._twist_seen = True
        return None

    def on_target(self, now_s: float, frame_id: str, p: np.ndarray, q_wxyz: np.ndarray) -> str | None:
        """The grasp pose (base frame); gates the gripper close. The rejection reason, or None."""
        reason = check_frame(frame_id, self.config.base_frame)
        if reason is None:
            check = check_pose(p, q_wxyz)
            if check.ok:
                self._gate_target = self._smoothed(now_s, check.p, check.q)
                self._target, self._target_rx_s = (check.p, check.q), now_s
                return None
            reason = check.reason.value
        self.rejected["target"] += 1
        return reason

    def _smoothed(self, now_s: float, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The grasp pose the close gate judges: the targets low-passed with time constant
        ``grasp_target_smoothing_s`` (first order in p, normalised in q; restarted after a stale gap).

        The gate asks for the TCP within 5 mm / 0.05 rad for the whole dwell; judged against each raw Vicon
        sample, 2 mm of noise per axis alone leaves 5 mm in ~20 % of the samples and the dwell never
        completes (grasp_sim's noisy scenario). The DS still follows the raw target."""
        tau = self.config.grasp_target_smoothing_s
        prev = self._gate_target
        if (tau <= 0.0 or prev is None or self._target_rx_s is None
                or not is_fresh(self._target_rx_s, now_s, self.config.target_timeout_s)):
            return p, q
        alpha = 1.0 - math.exp(-max(now_s - self._target_rx_s, 0.0) / tau)
        p_prev, q_prev = prev
        q_near = q if float(q @ q_prev) >= 0.0 else -q
        q_s = q_prev + alpha * (q_near - q_prev)
        return p_prev + alpha * (p - p_prev), q_s / math.sqrt(float(q_s @ q_s))

    def on_target_twist(self, now_s: float, v: np.ndarray, w: np.ndarray) -> str | None:
        """The grasp frame's own twist: the gripper closes only on a target at rest."""
        v, w = np.asarray(v, float), np.asarray(w, float)
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
            self.rejected["target_twist"] += 1
            return "non-finite"
        self._target_speed = (float(np.linalg.norm(v)), float(np.linalg.norm(w)))
        self._target_twist_rx_s = now_s
        return None

    def input_ages_s(self, now_s: float) -> dict[str, float]:
        """Seconds since each input was last accepted (inf: never), for diagnostics."""
        def age(t: float | None) -> float:
            return math.inf if t is None else now_s - t

        return {"joint_states": self.joints.age_s(now_s), "twist": age(self._twist_rx_s),
                "target": age(self._target_rx_s)}

    def twist_age_s(self, now_s: float) -> float:
        """Seconds since the DS computed the held twist (its stamp; its receipt if unstamped), inf if none."""
        return math.inf if self._twist_rx_s is None else now_s - self._twist_stamp_s

    @property
    def last_step_s(self) -> float:
        """The time of the last :meth:`step` (s, the caller's clock; 0 before the first)."""
        return self._now_s

    def grasp_gate(self, now_s: float) -> dict[str, Any]:
        """What the close waits for, for diagnostics: the last TCP-to-grasp errors (m, rad) against their
        tolerances, the dwell so far (s), whether the target counts as at rest and the gripper as busy."""
        m, c = self.monitor, self.config
        return {"position_error_m": m.position_error_m, "position_tolerance_m": m.position_tolerance_m,
                "orientation_error_rad": m.orientation_error_rad,
                "orientation_tolerance_rad": m.orientation_tolerance_rad,
                "dwell_s": m.dwell_elapsed_s(now_s), "target_at_rest": self._target_at_rest(now_s),
                "target_speed_m_s_rad_s": self._target_speed, "target_age_s": self.input_ages_s(now_s)["target"],
                "gripper_busy": self.gripper.busy, "target_timeout_s": c.target_timeout_s}

    # ------------------------------------------------------------------------------------ cycle

    @property
    def dt_s(self) -> float:
        """The time since the previous step (s; one period at the first), clamped to
        [0, ``TICK_GAP_PERIODS`` periods]: what the acceleration limit and the integration use."""
        return self._dt_s

    def _clock_step(self, now_s: float) -> None:
        """Measure this step's elapsed time; after a gap, restart the limiter from the arm's velocity."""
        period = 1.0 / self.config.rate_hz
        gap = TICK_GAP_PERIODS * period
        elapsed = period if self._prev_step_s is None else now_s - self._prev_step_s
        self._dt_s = min(max(elapsed, 0.0), gap)
        self._prev_step_s = now_s
        self.approach.on_tick(elapsed)
        measured = self.joints.velocity_rad_s
        if (elapsed > gap and self.joints.complete and self.joints.fresh(now_s, self.config.command_timeout_s)
                and math.isfinite(float(measured @ measured))):  # else the stored command is all there is
            # Joint by joint the smaller of the two, and nothing where they disagree in sign: a gap must
            # not turn a push or a noisy estimate into a command (nor a stop into motion); and no further from
            # the stored command than the acceleration limit allows over the gap (a stale estimate, or one
            # reset by a refused message, must not become a step).
            stored = self.controller.qdot_prev_rad_s
            agree = np.sign(measured) == np.sign(stored)
            toward = np.where(agree, np.sign(stored) * np.minimum(np.abs(stored), np.abs(measured)), 0.0)
            reach = self.controller.config.joint_accel_limit_rad_s2 * (elapsed - self._dt_s)  # the step adds dt
            self.controller.qdot_prev_rad_s = np.clip(toward, stored - reach, stored + reach)
            self._stop = None  # a stop in progress goes on from what the arm does now

    def begin_stop(self) -> None:
        """From now on every :meth:`step` ramps the arm to rest (then holds it), until :meth:`resume`: the
        node's deactivate or shutdown."""
        self._stopping = True

    @property
    def stopping(self) -> bool:
        """:meth:`begin_stop` was called and :meth:`resume` not since."""
        return self._stopping

    def resume(self) -> None:
        """End a :meth:`begin_stop` (the node's activate): motion needs new inputs again.

        Inputs held from before are dropped (only a twist and a target received after this count), the resume
        hysteresis (``resume_after_s`` of good inputs) starts anew, and the position interface restarts
        from the measured joint positions. The acceleration limit goes on from the last command (zero after a
        completed stop), so the first moving command is at most one acceleration step.
        """
        self._stopping = False
        self._twist = self._twist_rx_s = None
        self._twist_seen = False
        self._target = self._gate_target = self._target_rx_s = None
        self._target_twist_rx_s = None
        self._target_speed = (0.0, 0.0)
        self._clean_since_s = None
        self._q_cmd = None
        self._stop = None
        self._hold_since_s, self._probe_ok = None, 0
        self.follow.reset()
        self.monitor.outside()

    @property
    def at_rest(self) -> bool:
        """The last command was zero velocity (the stop ramp, if any, has ended)."""
        return not self.last_qdot_model.any()

    def step(self, now_s: float) -> IkOutput:
        """This cycle's command for the inputs held at ``now_s`` (s, the caller's clock)."""
        self._clock_step(now_s)
        self._ramped = False
        try:
            state, reason, qdot = self._decide(now_s)
        except Exception as exc:  # the state cannot be trusted: zeros at once
            self._phase, self._phase_reason = Phase.FAULT, f"internal error: {type(exc).__name__}: {exc}"
            state, reason, qdot = State.FAULT, self._phase_reason, None
        if not self._ramped:
            self._stop = None
        if qdot is None or not math.isfinite(float(qdot @ qdot)):
            qdot = np.zeros(self.kinematics.nv)
            self.controller.reset()
            self._stop = None
        self.last_qdot_model = qdot
        self.state, self.reason = state, reason
        return IkOutput(self._command(qdot), state, reason)

    def _command(self, qdot: np.ndarray) -> np.ndarray:
        """The output in command order: the velocity, or the integrated position (position interface)."""
        if self.config.command_interface == "velocity":
            return qdot[self._model_to_command]
        if self._q_cmd is None:  # (re)start from the measured position
            if not self.joints.complete:
                return np.full(len(self.command_names), math.nan)  # nothing known: the node publishes nothing
            self._q_cmd = self.joints.q_rad.copy()
        if np.any(qdot):
            self._q_cmd = self._q_cmd + qdot * self.dt_s
        return self._q_cmd[self._model_to_command].copy()

    def _decide(self, now_s: float) -> tuple[State, str, np.ndarray | None]:
        c = self.config
        self._now_s = now_s
        self.gripper.tick(now_s)
        self._poll_gripper()
        if self._stopping:  # the state and its reason stay what they were: the last thing that happened
            return self.state, self.reason, self._ramp_down()
        if self._phase is Phase.FAULT:  # a gripper fault or the last missed grasp: the command is sound
            return State.FAULT, self._phase_reason, self._ramp_down()
        if self._phase is Phase.GRASPED:  # holding the bottle still: stale inputs change nothing
            return State.GRASPED, self._phase_reason, self._ramp_down()
        if self.source_fault:
            self._clean_since_s = None
            return State.FAULT, self.source_fault, self._ramp_down()
        if not self._graph_settled:
            self._clean_since_s = None
            return (State.WAITING_FOR_TARGET, f"waiting for the first graph check after discovery settled "
                    f"({c.startup_graph_wait_s} s): nobody else may command this arm", self._ramp_down())
        if self._js_conflict is not None and now_s - self._js_conflict[0] < JOINT_STATE_CONFLICT_HOLD_S:
            self._clean_since_s = None
            return State.FAULT, f"joint_states from two sources: {self._js_conflict[1]}", self._ramp_down()

        if not (self.joints.complete and self.joints.fresh(now_s, c.command_timeout_s)):
            self._clean_since_s = None
            self._q_cmd = None
            reason = f"joint states older than {c.command_timeout_s} s or incomplete"
            return State.STALE_INPUT, reason, self._ramp_down()
        q = self.joints.q_rad
        self.measure()

        held = self._check_following(now_s)
        if held is not None:
            return held

        if self._phase is not None:
            return self._phase_cycle(now_s, q)

        target_fresh = is_fresh(self._target_rx_s, now_s, c.target_timeout_s)
        if target_fresh:
            outside = self.workspace.outside(self._target[0])
            if outside:
                self.monitor.outside()
                return State.TARGET_OUT_OF_WORKSPACE, f"grasp pose {outside}", self._ramp_down()
            at_rest = self._target_at_rest(now_s) and not self.gripper.busy  # e.g. still activating
            if at_rest and self.monitor.update_pose(now_s, *self.ee_pose, *self._gate_target):
                self._request_close()
                return State.GRASPING, "closing the gripper", self._ramp_down()
        else:
            self.monitor.outside()

        if not is_fresh(self._twist_rx_s, now_s, c.command_timeout_s):
            self._clean_since_s = None
            if not self._twist_seen:  # not stale: nothing came yet (the DS starts after the target)
                what = "no twist or target received yet" if self._target_rx_s is None else "no twist received yet"
                return State.WAITING_FOR_TARGET, what, self._ramp_down()
            return State.STALE_INPUT, f"twist older than {c.command_timeout_s} s", self._ramp_down()
        if self._clean_since_s is None:
            self._clean_since_s = now_s
        if now_s - self._clean_since_s < c.resume_after_s:
            return State.STALE_INPUT, f"inputs good for less than {c.resume_after_s} s", self._ramp_down()

        twist, self.approach.limited = self._twist, False
        if target_fresh and self._target_at_rest(now_s):  # the last centimetres: module approach_limit
            distance = float(np.linalg.norm(self.ee_pose[0] - self._target[0]))
            twist = self.approach.limit(twist, distance, self.twist_age_s(now_s))
        qdot = self._move(q, twist)
        if self.controller.info.rejected:
            return State.FAULT, f"IK step rejected: {self.controller.info.rejected}", None
        state = State.CONVERGED if self.monitor.within else State.TRACKING
        return state, "", qdot

    def measure(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The TCP pose (p m, q wxyz, base frame) at the held joint positions, or None if they are incomplete.

        One kinematics pass (pose and Jacobian) per new joint sample, shared by whoever asks first in a
        cycle (a composed controller feeds the pose to the DS before :meth:`step`).
        """
        if not self.joints.complete:
            return None
        if self._measured_version != self.joints.version:
            p_tcp, q_tcp, self._J = self.kinematics.fk_and_jacobian(self.joints.q_rad)
            self.ee_pose = (p_tcp, q_tcp)
            self._measured_version = self.joints.version
        return self.ee_pose

    # --------------------------------------------------------------------------- motion helpers

    def _move(self, q: np.ndarray, twist: np.ndarray) -> np.ndarray:
        """DLS for a TCP twist, with the workspace guard on its linear part and the links' table clearance
        on the joint velocities."""
        v, limited = self.workspace.limit(self.ee_pose[0], twist[:3])
        if limited:
            twist = np.concatenate((v, twist[3:]))
        qdot = self.controller.solve(self._J, q, twist, self.dt_s)
        if self.controller.info.rejected:
            return qdot
        if self.clearance is not None:
            qdot = self.clearance.limit(q, qdot)
        # Within the joint speed limits whatever came before (the clearance's correction; the acceleration
        # step continuing from a previous command above them): one factor, which keeps every point's downward
        # speed within what the clearance allows. grasp_sim's carried run commanded 1.5103 rad/s of 1.5.
        limited = self.controller.within_speed_limit(qdot)
        if limited is not qdot or self.clearance is not None:
            self.controller.qdot_prev_rad_s = limited.copy()  # the acceleration limit continues from what is sent
        return limited

    def _ramp_down(self) -> np.ndarray:
        """This step's command of a controlled stop (module docstring, Stops): the command at the stop's start
        scaled toward zero by one factor, as a function of the time since then."""
        now = self._now_s
        if self._stop is None:
            v0 = self.controller.qdot_prev_rad_s.copy()
            peak = float(np.abs(v0).max())
            decel = max(self.controller.config.joint_accel_limit_rad_s2, peak / self.config.max_stop_time_s)
            self._stop = (now - self._dt_s, v0, peak, decel)  # v0 was commanded (or measured) dt ago
        t0, v0, peak, decel = self._stop
        self._ramped = True
        qdot = v0 * max(0.0, 1.0 - decel * (now - t0) / peak) if peak > 0.0 else v0.copy()
        self.controller.qdot_prev_rad_s = qdot
        return qdot.copy()

    def _check_following(self, now_s: float) -> tuple[State, str, np.ndarray | None] | None:
        """HOLD when the arm does not execute the command; probe, then release. None: carry on."""
        c = self.config
        measured = self.joints.velocity_rad_s
        if self._hold_since_s is None:
            if self.follow.update(now_s, self.last_qdot_model, measured):
                return None
            self._hold_since_s = now_s
            self._probe_ok = 0
            self._q_cmd = None
            self.controller.reset()
            return State.HOLD, (f"the arm does not follow the command (executes {self.follow.ratio:.0%} for "
                                f"{c.follow_timeout_s} s): protective stop, paused program or speed slider at 0?"), None
        reason = "holding: waiting for the arm to follow again"
        if now_s - self._hold_since_s < c.hold_s or self._phase is not None:
            self.controller.reset()
            return State.HOLD, reason, None
        # Probe: ask for the DS motion, but never more than one acceleration step of the limiter.
        if self.follow.executes(self.last_qdot_model, measured):
            self._probe_ok += 1
        else:
            self._probe_ok = 0
        if self._probe_ok >= 5 or not is_fresh(self._twist_rx_s, now_s, c.command_timeout_s):
            self._hold_since_s = None
            self.follow.reset()
            return None  # the limiter ramps from the probe's speed
        qdot = self._move(self.joints.q_rad, self._twist)
        # one robot control period, not the time since our last tick: the arm finds this command at once
        # when it resumes, whenever that is
        step = self.controller.config.joint_accel_limit_rad_s2 / self.config.rate_hz
        peak = float(np.abs(qdot).max())
        if peak > step:
            qdot *= step / peak
        self.controller.qdot_prev_rad_s = qdot.copy()
        if peak < 1e-9:  # nothing asked: nothing to jump to either
            self._hold_since_s = None
            self.follow.reset()
            return None
        return State.HOLD, "probing: is the arm moving again?", qdot

    # -------------------------------------------------------------------------------- phases

    def _phase_cycle(self, now_s: float, q: np.ndarray) -> tuple[State, str, np.ndarray | None]:
        c = self.config
        phase = self._phase
        if phase is Phase.GRASPING:
            return State.GRASPING, "closing the gripper", self._ramp_down()
        if phase is Phase.SETTLING:
            if now_s < self._settle_until_s:
                if self._settle_blind:
                    reason = "waiting for the fingers to close (no feedback from the gripper)"
                    return State.GRASPING, reason, self._ramp_down()
                return State.GRASPED, "holding still before the lift (post_grasp_lift_delay_s)", self._ramp_down()
            self._phase = phase = Phase.LIFTING
        if phase is Phase.OPENING:
            return State.TRACKING, self._phase_reason, self._ramp_down()
        if phase in (Phase.LIFTING, Phase.BACKING_OFF):
            p_now = self.ee_pose[0]
            if self._phase_start_p is None:
                self._phase_start_p = p_now.copy()
            if phase is Phase.LIFTING:
                goal_m, direction, speed = c.post_grasp_lift_m, np.array([0.0, 0.0, 1.0]), c.lift_speed_m_s
            else:
                direction = -quat.rotate(self.ee_pose[1], np.array([0.0, 0.0, 1.0]))  # back along the approach
                goal_m, speed = c.missed_grasp_backoff_m, c.backoff_speed_m_s
            if phase is Phase.BACKING_OFF and self._backoff_dir is None:
                self._backoff_dir = direction
            if phase is Phase.BACKING_OFF:
                direction = self._backoff_dir
            travelled = float(np.linalg.norm(p_now - self._phase_start_p))
            if travelled >= goal_m:
                if phase is Phase.LIFTING:
                    self._phase, self._phase_reason = Phase.GRASPED, f"grasped and lifted {travelled * 1000:.0f} mm"
                    return State.GRASPED, self._phase_reason, self._ramp_down()
                self._phase = None  # backed off: the DS converges again
                self.monitor.rearm()
                return State.TRACKING, f"backed off {travelled * 1000:.0f} mm: approaching again", self._ramp_down()
            twist = np.concatenate((direction * speed, _ZERO3))
            state = State.GRASPED if phase is Phase.LIFTING else State.TRACKING
            return state, self._phase_reason, self._move(q, twist)
        return State.GRASPED, self._phase_reason, self._ramp_down()  # GRASPED: hold still

    def _target_at_rest(self, now_s: float) -> bool:
        """No target twist (or a stale one) counts as at rest: the target pose itself gates the close."""
        c = self.config
        if not is_fresh(self._target_twist_rx_s, now_s, c.target_timeout_s):
            return True
        v, w = self._target_speed
        return v <= c.grasp_max_target_speed_m_s and w <= c.grasp_max_target_angular_speed_rad_s

    def _request_close(self) -> None:
        self.gripper_close_requests += 1
        self._phase, self._phase_reason = Phase.GRASPING, "closing the gripper"
        self.gripper.request_close()
        self._poll_gripper()  # a non-blocking backend has answered already

    def _poll_gripper(self) -> None:
        result = self.gripper.poll()
        if result is None:
            return
        phase = self._phase
        if not result.ok:
            self._phase, self._phase_reason = Phase.FAULT, f"{result.message} (call ~/rearm to retry)"
        elif phase is Phase.GRASPING and result.object_detected is False:
            self.grasp_attempts += 1
            self.missed_grasps += 1
            n = self.config.max_grasp_attempts
            if self.grasp_attempts >= n:
                self._phase = Phase.FAULT
                self._phase_reason = f"missed grasp: the gripper closed on nothing {self.grasp_attempts} of {n} times"
                return
            self._phase = Phase.OPENING
            self._phase_reason = f"missed grasp {self.grasp_attempts}/{n}: opening, then backing off"
            self.gripper.request_open()
            self._poll_gripper()
        elif phase is Phase.GRASPING:
            self.grasp_attempts = 0
            lift = self.config.post_grasp_lift_m > 0.0
            blind = result.object_detected is None  # the backend cannot tell when the fingers have closed
            # Hold still before the lift: a blind backend's fingers may still be closing; a person handing the
            # object over feels the grasp and lets go first (the lift would pull it out of their hand).
            wait_s = self.config.gripper_settle_s if blind else self.config.post_grasp_lift_delay_s
            self._phase = (Phase.SETTLING if wait_s > 0.0 else Phase.LIFTING) if lift else Phase.GRASPED
            self._phase_reason = result.message + ("; lifting" if lift else "")
            self._phase_start_p = None
            self._settle_until_s = self._now_s + wait_s
            self._settle_blind = blind
        elif phase is Phase.OPENING:
            self._phase = Phase.BACKING_OFF
            self._phase_start_p = None
            self._backoff_dir = None

    # ------------------------------------------------------------------------------- re-arm

    def rearm(self) -> tuple[bool, str]:
        """Open the gripper, allow a new close (and new attempts), resume tracking. (ok, message)."""
        if self.gripper.busy:
            return False, "gripper command still in progress; try again"
        was = self.state.value
        self._phase, self._phase_reason = None, ""
        self.grasp_attempts = 0
        self.monitor.rearm()
        self.controller.reset()
        self.gripper.request_open()
        self._poll_gripper()
        if self._phase is Phase.FAULT:
            return False, f"re-arm failed: {self._phase_reason}"
        return True, f"re-armed from {was}: gripper opening, tracking resumes"

    def reconfigure(self, config: IkConfig, dls: DlsConfig, workspace: Workspace) -> None:
        """New settings (a parameter change); the command carries on without a jump."""
        self.config = config
        accel_changed = dls.joint_accel_limit_rad_s2 != self.controller.config.joint_accel_limit_rad_s2
        if workspace != self.workspace or accel_changed:  # (the clearance brakes within the acceleration limit)
            self.clearance = _link_clearance(self.kinematics, workspace, dls)
        self.workspace = workspace
        m = self.monitor
        m.position_tolerance_m = config.grasp_position_tolerance_m
        m.orientation_tolerance_rad = config.grasp_orientation_tolerance_rad
        m.dwell_s = config.grasp_dwell_s
        self.follow.timeout_s = config.follow_timeout_s
        if dls != self.controller.config:
            prev = self.controller.qdot_prev_rad_s
            self.controller = DlsIkController(self.kinematics, dls)
            self.controller.qdot_prev_rad_s = prev

    def set_gripper(self, backend: GripperBackend) -> None:
        """Replace the gripper backend (the old worker is shut down)."""
        self.gripper.shutdown()
        self.gripper = AsyncGripper(backend)

    def set_kinematics(self, kinematics: ArmKinematics) -> None:
        """Replace the arm model (same joints): the limiter and the held joint positions restart."""
        if sorted(kinematics.joint_names) != sorted(self.command_names):
            raise ValueError(f"joints {list(kinematics.joint_names)} differ from {self.command_names}")
        self.kinematics = kinematics
        self.controller = DlsIkController(kinematics, self.controller.config)
        self._model_to_command = np.array([kinematics.joint_names.index(n) for n in self.command_names])
        self.joints = JointStateMerger(kinematics.joint_names)
        self.last_qdot_model = np.zeros(kinematics.nv)
        self._measured_version = -1
        self._q_cmd = None

    def shutdown(self) -> None:
        self.gripper.shutdown()


def _link_clearance(kinematics: ArmKinematics, workspace: Workspace, dls: DlsConfig) -> LinkClearance | None:
    """The links' table clearance of ``workspace``, braking within ``dls``'s acceleration limit (None when off
    or the model has none of the links)."""
    if not (workspace.enabled and workspace.link_clearance_enabled):
        return None
    self_points = UR5E_SELF_POINTS if workspace.self_clearance_enabled else ()
    clearance = LinkClearance(kinematics, workspace.table_z_m, workspace.link_clearance_m, workspace.link_margin_m,
                              joint_accel_limit_rad_s2=dls.joint_accel_limit_rad_s2, self_points=self_points)
    return clearance if clearance.points else None
