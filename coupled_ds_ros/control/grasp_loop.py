"""The whole grasp loop as one ROS-free cycle object: TargetMonitor → DsController → IkSupervisor.

Every runner of the composed loop drives :class:`GraspLoop` and wires nothing of its own: the
``grasp_controller`` node, the MuJoCo lock-step trials (``sim/mujoco/trial.py``) and the tick benchmark
(``benchmarks/tick_cost.py``). The three separate nodes (``target_node``, ``ds_node``, ``ik_node``) use the
same three control objects with the same rules (:func:`target_update`, the order of one tick below); between
them the split is transport only, which ``test/test_grasp_loop.py`` checks by feeding one recorded input
sequence to both and comparing the commands.

Per Vicon sample (:meth:`GraspLoop.on_vicon`), in the robot base frame b::

    object pose in W ──TargetMonitor.on_pose──> grasp pose (p_G, q_G) and its twist (v_G, ω_G)
                     ──> DsController.on_target / on_target_twist, IkSupervisor.on_target / on_target_twist

Per tick (:meth:`GraspLoop.tick`, ``now_s`` on the caller's clock, s)::

    TargetMonitor.step ──target_update──> a predicted target through a dropout, or a zero target twist
                                          once the target went stale (to the DS and the IK, as the topics)
    IkSupervisor.measure (FK + Jacobian once) ──> TCP pose ──> DsController.step ──> twist (base frame)
    ──> IkSupervisor.on_twist ──> IkSupervisor.step ──> joint command (UR order; rad/s or rad)

The loop's state is the IK's, except that while the IK moves (TRACKING, CONVERGED) a DS that holds still
for a reason (stale target, FAULT, waiting) reports that reason instead (:func:`merge_status`).
Frames and units as in docs/design.md §1: positions m, quaternions scalar-first ``[w, x, y, z]``,
linear velocities m/s, angular velocities rad/s in the base frame.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from coupled_ds_ros.control.ds_controller import DsController, DsOutput
from coupled_ds_ros.control.ik_supervisor import IkOutput, IkSupervisor
from coupled_ds_ros.control.joint_states import JointStateRejection
from coupled_ds_ros.control.state import State
from coupled_ds_ros.control.target_monitor import TargetMonitor, TargetStep
from coupled_ds_ros.control.target_tracker import TrackResult

__all__ = ["MOVING_STATES", "GraspLoop", "LoopOutput", "TargetUpdate", "merge_status", "target_update"]

#: the states in which the IK commands motion
MOVING_STATES = (State.TRACKING, State.CONVERGED)

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


class TargetUpdate(NamedTuple):
    """What the target side hands downstream after a status cycle (base frame): a grasp pose ``(p m,
    q wxyz)`` or None (keep the last one), and a grasp twist ``(v m/s, ω rad/s)``."""

    pose: tuple[np.ndarray, np.ndarray] | None
    twist: tuple[np.ndarray, np.ndarray]


def target_update(step: TargetStep) -> TargetUpdate | None:
    """The one rule for what a :meth:`TargetMonitor.step` sends on (``target_node`` publishes it, the loop
    hands it to the DS and the IK): the target just went stale → a zero twist (the target stops moving);
    a dropout bridged by a prediction → the predicted pose and its twist; else nothing."""
    if step.went_stale:
        return TargetUpdate(None, (_ZERO3, _ZERO3))
    if (pred := step.prediction) is not None:
        return TargetUpdate((pred.p_grasp_base, pred.q_grasp_base), (pred.v_grasp_base, pred.omega_grasp_base))
    return None


def merge_status(ik: IkOutput, ds: DsOutput) -> tuple[State, str]:
    """The loop's one state and reason: the IK's, unless the IK moves while the DS holds still for a reason
    (then the DS's: it says why the twist is zero)."""
    if ik.state in MOVING_STATES and ds.state not in MOVING_STATES:
        return ds.state, ds.reason
    return ik.state, ik.reason


class LoopOutput(NamedTuple):
    """One tick: ``command`` (UR joint order: rad/s, or rad for the position interface; all NaN when the
    position interface does not know the arm yet: publish nothing), the merged state and reason, the DS
    twist ``[v m/s, ω rad/s]`` (base frame), the TCP pose used (or None) and the three parts' own outputs."""

    command: np.ndarray
    state: State
    reason: str
    twist_base: np.ndarray
    ee_pose: tuple[np.ndarray, np.ndarray] | None
    target: TargetStep
    ds: DsOutput
    ik: IkOutput


class GraspLoop:
    """See the module docstring.

    Args:
        target: the Vicon side (tracker, staleness, extrapolation).
        ds: the coupled DS controller (its ``config.base_frame`` is the frame of every pose it is given).
        ik: the robot side (DLS, stops, grasp, gripper).
    """

    def __init__(self, target: TargetMonitor, ds: DsController, ik: IkSupervisor) -> None:
        if ds.config.base_frame != ik.config.base_frame:
            raise ValueError(f"the DS and the IK must share one base frame, got {ds.config.base_frame!r} and "
                             f"{ik.config.base_frame!r}")
        self.target, self.ds, self.ik = target, ds, ik
        self.state = State.WAITING_FOR_TARGET
        self.reason = "no target received yet"
        self.ever_moved = False  # the IK has commanded motion at least once (the robot model is then fixed)

    @property
    def base_frame(self) -> str:
        return self.ik.config.base_frame

    # ------------------------------------------------------------------------------ inputs

    def on_vicon(self, now_s: float, frame_id: str, stamp_s: float, p_WO: np.ndarray, q_WO: np.ndarray) -> TrackResult:
        """One Vicon sample (object pose in the Vicon world W: m, scalar-first; its frame and stamp, s)
        received at ``now_s``; an accepted one goes to the DS and the IK as the target topics deliver it."""
        result = self.target.on_pose(now_s, frame_id, stamp_s, p_WO, q_WO)
        if result.accepted:
            p, q = result.p_grasp_base, result.q_grasp_base
            self.ds.on_target(now_s, self.base_frame, p, q, checked=True)  # TargetMonitor checked and normalised
            self.ds.on_target_twist(now_s, self.base_frame, result.v_grasp_base, result.omega_grasp_base,
                                    checked=True)
            self.ik.on_target(now_s, self.base_frame, p, q)
            self.ik.on_target_twist(now_s, result.v_grasp_base, result.omega_grasp_base)
        return result

    def on_joint_state(self, now_s: float, names: list[str], positions: list[float],
                       stamp_s: float) -> JointStateRejection | None:
        """A JointState (rad, merged by name) received at ``now_s``; why it was refused, or None."""
        return self.ik.on_joint_state(now_s, names, positions, stamp_s)

    def on_source_fault(self, reason: str) -> None:
        """A graph check's verdict on the inputs ('' = one source each): every part faults on it."""
        self.target.source_fault = self.ds.source_fault = self.ik.source_fault = reason

    def _hand_on(self, now_s: float, update: TargetUpdate) -> None:
        base = self.base_frame
        if update.pose is not None:
            self.ds.on_target(now_s, base, *update.pose, checked=True)
            self.ik.on_target(now_s, base, *update.pose)
        self.ds.on_target_twist(now_s, base, *update.twist, checked=True)
        self.ik.on_target_twist(now_s, *update.twist)

    # -------------------------------------------------------------------------------- tick

    def tick(self, now_s: float) -> LoopOutput:
        """One control cycle at ``now_s`` (s, the caller's clock) for the inputs held."""
        target_step = self.target.step(now_s)
        if (update := target_update(target_step)) is not None:
            self._hand_on(now_s, update)
        pose = self.ik.measure()  # FK + Jacobian once per tick, shared with the IK step
        if pose is not None:  # from joint states checked on arrival: not validated again as a message
            self.ds.on_measured_ee_pose(now_s, *pose)
        ds_out = self.ds.step(now_s)
        twist = ds_out.twist_base
        self.ik.on_twist(now_s, self.base_frame, now_s, twist[:3], twist[3:])
        ik_out = self.ik.step(now_s)
        self.ever_moved = self.ever_moved or ik_out.state in MOVING_STATES
        self.state, self.reason = merge_status(ik_out, ds_out)
        return LoopOutput(ik_out.command, self.state, self.reason, twist, pose, target_step, ds_out, ik_out)

    def shutdown(self) -> None:
        """Release what the IK holds (the gripper worker)."""
        self.ik.shutdown()
