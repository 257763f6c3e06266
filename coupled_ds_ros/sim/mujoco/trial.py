"""Randomised grasp trials in physics and the lock-step runner (no DDS, simulated clock).

A :class:`TrialSpec` is everything random about one trial, drawn from one seed by :func:`random_trial`:
the carry path (start pose, waypoints, where and when the bottle is put down), the push (time, link,
direction, magnitude, duration), the Vicon noise, dropouts and the origin error of the bottle's object
model (a grasp-offset error of a few mm). :func:`run_trial` steps the physics and the package's control
objects in lock-step on the simulated clock, wired as the composed ``grasp_controller`` wires them:

    PhysicsWorld ──Vicon frame (100 Hz, frame ``map``)──> TargetMonitor ──grasp pose + twist──> DsController
    ──twist (500 Hz)──> IkSupervisor (DLS, grasp gate, gripper, missed-grasp retry, post-grasp lift)
    ──joint velocities──> PhysicsWorld

The decisions are the shipped objects' with the nodes' default parameters (:func:`node_configs`, read
from the nodes' parameter declarations), without any override: the success criterion's lift is ik_node's
default ``post_grasp_lift_m``. The gripper is :class:`PhysicsGripper`, a
non-blocking backend that stops the arm, commands the simulated 2F-85 and steps the world until the
fingers stop, then reports whether they stopped on an object (as the Robotiq socket backend's ``gOBJ``).
Only the transport is missing.

Units: s, m, rad, N; base frame (= MuJoCo world); quaternions ``[w, x, y, z]``; joints in UR order.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.grasp_loop import GraspLoop
from coupled_ds_ros.control.grasp_symmetry import nearest_grasp, symmetry_axis
from coupled_ds_ros.control.gripper import GripperResult
from coupled_ds_ros.control.ik_supervisor import IkConfig, IkSupervisor
from coupled_ds_ros.control.state import Phase, State
from coupled_ds_ros.control.target_monitor import Extrapolation, TargetMonitor
from coupled_ds_ros.control.target_tracker import TrackerConfig
from coupled_ds_ros.control.workspace import Workspace
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS
from coupled_ds_ros.core.frames import RigidTransform
from coupled_ds_ros.core.kinematics import UR5E_HOME_RAD, UR_JOINT_NAMES, ArmKinematics, DlsConfig
from coupled_ds_ros.sim.fake_urcap import OBJ_AT_POSITION, OBJ_MOVING, OBJ_STOPPED_CLOSING, OBJ_STOPPED_OPENING
from coupled_ds_ros.sim.mujoco.carry import CarryPath, random_carry
from coupled_ds_ros.sim.mujoco.outcome import Criterion, OutcomeMonitor
from coupled_ds_ros.sim.mujoco.robotiq_registers import Request
from coupled_ds_ros.sim.mujoco.scene import SceneConfig
from coupled_ds_ros.sim.mujoco.vicon import VICON_FRAME_ID, ViconModel
from coupled_ds_ros.sim.mujoco.world import PUSH_LINKS, PhysicsWorld, Push

#: Home of the physics trials: the simulators' home (core.kinematics.UR5E_HOME_RAD), behind the region where
#: the bottle is carried (as the demonstration starts behind its grasp).
Q0_RAD = UR5E_HOME_RAD
#: target_node's default grasp offset T_OG: TCP on the bottle axis, approach along +x_O, fingers along y_O.
GRASP_OFFSET = RigidTransform(np.zeros(3), np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]))
CONTROL_DT_S = 0.002  # the nodes' 500 Hz
#: The controllers' clock is the simulated time plus this (s): a zero header stamp means "unstamped".
CLOCK_OFFSET_S = 1000.0


DEMONSTRATIONS = ("side", "default")
#: ds_node parameters of the physics trials that differ from their defaults: none (the trials run what ships).
#: Kept, empty, for what reads it (grasp_sim --physics passes it to ds_node).
DS_OVERRIDES: dict[str, Any] = {}


@functools.cache
def default_ds(demonstration: str = "side") -> CoupledDS:
    """The DS fitted like ``ds_node`` does at start-up (150 iterations), cached per process.

    ``side``: :func:`~coupled_ds_ros.sim.mujoco.side_demo.side_grasp_demonstration` (the physics trials'
    default); ``default``: the shipped ``config/default_demo.csv`` (ds_node's default).
    """
    from coupled_ds_ros.core.coupled_ds import DSSettings
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.core.diffeomorphism import FitSettings
    from coupled_ds_ros.paths import config_file
    from coupled_ds_ros.sim.mujoco.side_demo import side_grasp_demonstration

    if demonstration not in DEMONSTRATIONS:
        raise ValueError(f"unknown demonstration {demonstration!r}; one of {DEMONSTRATIONS}")
    demo = side_grasp_demonstration() if demonstration == "side" else load_demonstration(
        config_file("default_demo.csv"))
    return CoupledDS.fit(demo, DSSettings(fit=FitSettings(iterations=150)))


@dataclass(frozen=True)
class TrialSpec:
    """One trial (see the module docstring); ``push`` None = no push."""

    seed: int
    carry: CarryPath
    push: Push | None
    vicon_noise_m: float = 0.0005
    vicon_noise_rad: float = 0.003
    vicon_origin_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vicon_dropouts_s: tuple[tuple[float, float], ...] = ()
    lift_m: float = 0.10
    lift_speed_m_s: float = 0.05
    #: what the gripper backend writes (None: ik_node's socket backend defaults)
    gripper_registers: GripperRegisters | None = None
    budget_after_release_s: float = 10.0
    q0_rad: tuple[float, ...] = Q0_RAD

    @property
    def duration_s(self) -> float:
        """Upper bound of the trial length (s): release + budget + lift (+ 2 s to settle) + the hold and watch."""
        lift_s = self.lift_m / self.lift_speed_m_s + 2.0
        return self.carry.release_s + self.budget_after_release_s + lift_s + Criterion().hold_and_watch_s

    def describe(self) -> dict[str, Any]:
        """Plain values for reports."""
        d = {k: v for k, v in asdict(self).items() if k not in ("carry", "push")}
        d["release_s"] = self.carry.release_s
        d["put_down_m"] = [round(v, 4) for v in self.carry.put_down_m]
        d["push"] = None if self.push is None else {
            "t_s": self.push.t_s, "duration_s": self.push.duration_s, "link": self.push.link,
            "force_n": [round(v, 2) for v in self.push.force_n], "magnitude_n": round(self.push.magnitude_n, 1)}
        return d


def random_trial(
    seed: int,
    push_magnitude_n: tuple[float, float] = (20.0, 100.0),
    push_probability: float = 1.0,
    rest_z_m: float = 0.1,
) -> TrialSpec:
    """The randomised trial of ``seed`` (same seed, same trial)."""
    rng = np.random.default_rng([seed, 12])
    carry = random_carry(rng, rest_z_m)
    push = None
    if rng.uniform() < push_probability:
        direction = rng.standard_normal(3)
        direction[2] *= 0.5  # people push more sideways than up or down
        direction /= np.linalg.norm(direction)
        magnitude = rng.uniform(*push_magnitude_n)
        push = Push(
            t_s=float(rng.uniform(1.0, carry.release_s + 1.0)),
            duration_s=float(rng.uniform(0.1, 0.5)),
            link=str(rng.choice(PUSH_LINKS)),
            force_n=tuple(float(v) for v in magnitude * direction),
        )
    dropouts = []
    for _ in range(int(rng.integers(0, 4))):
        t0 = float(rng.uniform(0.5, carry.release_s + 3.0))
        dropouts.append((t0, t0 + float(rng.uniform(0.02, 0.3))))
    return TrialSpec(
        seed=seed,
        carry=carry,
        push=push,
        vicon_noise_m=float(rng.uniform(0.0002, 0.001)),
        vicon_noise_rad=float(rng.uniform(0.001, 0.005)),
        vicon_origin_error_m=tuple(float(v) for v in rng.uniform(-0.003, 0.003, 3)),
        vicon_dropouts_s=tuple(sorted(dropouts)),
    )


# ------------------------------------------------------------------------------- control objects


@dataclass(frozen=True)
class NodeConfigs:
    """The control objects' settings: the nodes' parameter defaults (see :func:`node_configs`)."""

    tracker: TrackerConfig
    target_timeout_s: float
    ds: DsConfig
    ik: IkConfig
    dls: DlsConfig
    workspace: Workspace
    kinematics: ArmKinematics
    #: the ik_node parameters that differ from their defaults (what grasp_sim --physics sets too; empty for
    #: the randomised trials)
    ik_overrides: dict[str, Any]
    #: target_node's prediction through Vicon dropouts
    extrapolation: Extrapolation = field(default_factory=Extrapolation)


def node_configs(lift_m: float | None = None, lift_speed_m_s: float | None = None) -> NodeConfigs:
    """What ``target_node``, ``ds_node`` and ``ik_node`` run with by default (their declared parameter
    defaults, the values ``config/*.yaml`` holds). ``lift_m`` / ``lift_speed_m_s``: the trial's lift (m, m/s),
    set as ik_node's ``post_grasp_lift_m`` / ``lift_speed_m_s`` only where they differ from those defaults
    (the randomised trials lift what ik_node lifts by default: no override). Imports the parameter modules
    (rclpy, no DDS traffic)."""
    from coupled_ds_ros.ros import ds_node, ik_params, target_params

    tv = target_params.default_values()
    dv = {s.name: s.default for s in ds_node.PARAMS}
    iv = {s.name: s.default for s in ik_params.PARAM_SPECS}
    asked = {"post_grasp_lift_m": lift_m, "lift_speed_m_s": lift_speed_m_s}
    overrides = {k: v for k, v in asked.items() if v is not None and v != iv[k]}
    iv.update(overrides)
    dv.update(DS_OVERRIDES)
    kin = ik_params.kinematics_from(iv, *ik_params.configured_urdf(iv))
    return NodeConfigs(target_params.tracker_config_from(tv), float(tv["timeout_s"]), DsConfig.from_values(dv),
                       ik_params.ik_config_from(iv), ik_params.dls_config_from(iv), ik_params.workspace_from(iv),
                       kin, overrides, target_params.extrapolation_from(tv))


@dataclass(frozen=True)
class GripperRegisters:
    """What ik_node's socket backend writes to the 2F-85 (its parameter defaults, counts 0–255): ``SET POS … SPE …
    FOR … GTO 1`` with POS ``gripper_socket_closed_position`` / ``gripper_socket_open_position``, SPE
    ``gripper_speed``, FOR ``gripper_force``; it waits ``gripper_motion_timeout_s`` (s) for OBJ ≠ 0."""

    closed: int
    opened: int
    speed: int
    force: int
    motion_timeout_s: float

    @classmethod
    def from_defaults(cls) -> GripperRegisters:
        from coupled_ds_ros.ros import gripper_backends

        v = {s.name: s.default for s in gripper_backends.GRIPPER_PARAM_SPECS}
        return cls(v["gripper_socket_closed_position"], v["gripper_socket_open_position"], v["gripper_speed"],
                   v["gripper_force"], float(v["gripper_motion_timeout_s"]))


class PhysicsGripper:
    """The simulated 2F-85 as a non-blocking :class:`~coupled_ds_ros.control.gripper.GripperBackend` that
    speaks to it as the Robotiq socket backend does (``coupled_ds_ros/ros/urcap_client.py``).

    :meth:`close` / :meth:`open` stop the arm (zero velocity command), write ``SET POS SPE FOR GTO 1`` to the
    simulated registers and call ``advance(phase)`` (one 2 ms tick of the world, the person's hand, the Vicon and
    the outcome monitor, without the controller) until OBJ is not 0 (the fingers stopped) or the motion timeout
    passed. As the socket backend reads it: OBJ 2 after a close is an object detected, OBJ 3 a close on nothing
    (a missed grasp); OBJ 3 after an open is opened, OBJ 1 an open blocked by a contact.

    Args:
        world: the physics world.
        advance: called once per tick while the fingers move, with ``"closing"`` or ``"retry"``.
        registers: POS / SPE / FOR written (ik_node's socket defaults unless given).
        on_close: called at the start of each close (e.g. to record the pose error).
    """

    name = "mujoco"
    blocking = False

    def __init__(self, world: PhysicsWorld, advance: Callable[[str], None],
                 registers: GripperRegisters | None = None, on_close: Callable[[], None] | None = None) -> None:
        self.world = world
        self.advance = advance
        self.registers = registers or GripperRegisters.from_defaults()
        self.on_close = on_close
        self.closes = 0
        self.opens = 0

    def close(self) -> GripperResult:
        self.closes += 1
        if self.on_close is not None:
            self.on_close()
        obj = self._move(self.registers.closed, "closing")
        gap_mm = self.world.gripper_status().gap_m * 1000
        if obj == OBJ_STOPPED_CLOSING:
            return GripperResult(True, f"object detected (OBJ 2), gap {gap_mm:.0f} mm", True)
        if obj == OBJ_AT_POSITION:
            return GripperResult(True, f"closed on nothing (OBJ 3), gap {gap_mm:.0f} mm: missed grasp", False)
        return GripperResult(False, f"gripper close ended with OBJ {obj}" if obj is not None
                             else "gripper close timed out (OBJ stayed 0)")

    def open(self) -> GripperResult:
        self.opens += 1
        obj = self._move(self.registers.opened, "retry")
        if obj == OBJ_AT_POSITION:
            return GripperResult(True, "opened (OBJ 3)")
        return GripperResult(False, "opening blocked by a contact (OBJ 1)" if obj == OBJ_STOPPED_OPENING
                             else "gripper open timed out (OBJ stayed 0)", obj == OBJ_STOPPED_OPENING)

    def _move(self, pos: int, phase: str) -> int | None:
        """Write the registers and step until OBJ ≠ 0; the OBJ value, or None on the motion timeout."""
        r = self.registers
        self.world.command_velocity(np.zeros(6))
        self.world.gripper_request(Request(pos=pos, spe=r.speed, force=r.force, gto=1))
        t0 = self.world.time_s
        while self.world.time_s - t0 < r.motion_timeout_s:
            self.advance(phase)
            if self.world.gripper.obj != OBJ_MOVING:
                return self.world.gripper.obj
        return None


#: IkSupervisor phase → the outcome monitor's phase (coupled_ds_ros.sim.mujoco.outcome).
_OUTCOME_PHASE = {None: "approach", Phase.GRASPING: "closing", Phase.LIFTING: "lifting", Phase.GRASPED: "holding",
                  Phase.OPENING: "retry", Phase.BACKING_OFF: "retry"}


def outcome_phase(supervisor: IkSupervisor) -> str:
    """What the outcome monitor is told: ``approach``, ``closing``, ``lifting``, ``holding``, ``retry``
    (a missed grasp being undone), ``missed`` (FAULT after the last missed grasp) or ``fault``."""
    phase = supervisor.phase
    if phase is Phase.FAULT:
        return "missed" if supervisor.reason.startswith("missed grasp") else "fault"
    return _OUTCOME_PHASE[phase]


# ----------------------------------------------------------------------------------------- runner


@dataclass
class TrialResult:
    """What a trial produced: the outcome summary, timings and errors, and an optional trace."""

    seed: int
    outcome: dict[str, Any]
    time_to_grasp_s: float | None
    close_error_m: float | None
    close_error_rad: float | None
    sim_time_s: float
    wall_time_s: float
    vicon: dict[str, int]
    spec: dict[str, Any]
    closes: int = 0
    final_state: str = ""
    final_reason: str = ""
    trace: list[dict[str, Any]] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.outcome["success"])

    @property
    def failure(self) -> str | None:
        return self.outcome["failure"]


def true_grasp_pose(world: PhysicsWorld) -> tuple[np.ndarray, np.ndarray]:
    """Grasp pose on the real bottle (its true frame O composed with the grasp offset), base frame; the bottle
    being symmetric about its z axis (target_node's default ``object_symmetry_axis``), the member of the grasp
    family about that axis nearest the TCP's orientation now (every member grasps the bottle as well)."""
    p, q = world.bottle_pose()
    return nearest_grasp(p, q, GRASP_OFFSET, _BOTTLE_AXIS, world.tcp_pose()[1])


_BOTTLE_AXIS = symmetry_axis(TrackerConfig().symmetry_axis_obj)  # target_node's default, the bottle's z


class LockstepRun:
    """One trial in lock-step (see the module docstring); :meth:`run` until decided or out of time.

    Each 2 ms tick (:meth:`tick`) drives the one loop object every runner uses
    (:class:`~coupled_ds_ros.control.grasp_loop.GraspLoop`) as ``grasp_controller``'s callbacks and timer
    do: the Vicon frame due (:meth:`GraspLoop.on_vicon`), the joint states, then :meth:`GraspLoop.tick`;
    the command goes to the world, which steps.
    """

    BASE = "base_link"

    def __init__(self, spec: TrialSpec, ds: CoupledDS | None = None, scene: SceneConfig | None = None,
                 trace_every_s: float | None = None, on_frame: Callable[[PhysicsWorld, float], None] | None = None,
                 configs: NodeConfigs | None = None) -> None:
        self.spec = spec
        cfg = configs or node_configs(spec.lift_m, spec.lift_speed_m_s)
        self.configs = cfg
        p0, q0 = spec.carry.hand_pose(0.0)
        self.world = PhysicsWorld(scene, np.array(spec.q0_rad), (p0, q0), hand_holding=spec.carry.release_s > 0.0)
        if spec.push is not None:
            self.world.push(spec.push)
        self.vicon = ViconModel(noise_m=spec.vicon_noise_m, noise_rad=spec.vicon_noise_rad,
                                origin_error_m=spec.vicon_origin_error_m, dropouts_s=spec.vicon_dropouts_s,
                                seed=spec.seed)
        self.gripper = PhysicsGripper(self.world, self._advance, spec.gripper_registers, on_close=self._on_close)
        self.loop = GraspLoop(TargetMonitor(cfg.tracker, cfg.target_timeout_s, cfg.extrapolation),
                              DsController(ds or default_ds(), cfg.ds),
                              IkSupervisor(cfg.kinematics, cfg.ik, cfg.dls, self.gripper, workspace=cfg.workspace))
        self.target, self.ds, self.ik = self.loop.target, self.loop.ds, self.loop.ik
        self.monitor = OutcomeMonitor(Criterion(lift_m=spec.lift_m))
        self.trace_every_s = trace_every_s
        self.on_frame = on_frame
        self.trace: list[dict[str, Any]] = []
        self.close_error: tuple[float, float] | None = None
        self._next_vicon_s = 0.0
        self._next_trace_s = 0.0
        self._ds_state = State.WAITING_FOR_TARGET

    # ------------------------------------------------------------------ the world side

    def _inputs(self) -> None:
        """The person's hand, the release, and the Vicon frame due now (delivered like the callback)."""
        w, carry = self.world, self.spec.carry
        t = w.time_s
        if t < carry.release_s + carry.withdraw_s + 0.01:
            w.set_hand_pose(*carry.hand_pose(t))
            if w.hand_holding and t >= carry.release_s:
                w.release_bottle()
        if t < self._next_vicon_s - 1e-9:
            return
        now = t + CLOCK_OFFSET_S
        self._next_vicon_s += self.vicon.period_s
        p_m, q_m, _ = self.vicon.measure(w)
        self.loop.on_vicon(now, VICON_FRAME_ID, now, p_m, q_m)  # delivered like the callback: on receipt

    def _physics(self, phase: str) -> None:
        """One 2 ms step of the world, the outcome monitor, and the trace."""
        w = self.world
        w.step(CONTROL_DT_S)
        self.monitor.update(w, phase)
        if self.trace_every_s is not None and w.time_s >= self._next_trace_s:
            self._next_trace_s += self.trace_every_s
            p_E, q_E = w.tcp_pose()
            p_G, q_G = true_grasp_pose(w)
            p_b, _ = w.bottle_pose()
            self.trace.append({
                "t": w.time_s, "phase": phase, "ds": self._ds_state.value, "ik": self.ik.state.value,
                "tcp": p_E.tolist(), "grasp": p_G.tolist(), "bottle": p_b.tolist(),
                "err_m": float(np.linalg.norm(p_E - p_G)), "err_rad": float(quat.distance(q_E, q_G)),
                "gap_m": w.gripper_status().gap_m, "touch_n": w.contacts().robot_n,
                "tilt_deg": math.degrees(w.bottle_tilt_rad()), "standoff_m": self.ds.standoff_now_m})
            if self.on_frame is not None:
                self.on_frame(w, w.time_s)

    def _advance(self, phase: str) -> None:
        """A tick without the controller (the gripper backend waits on the fingers)."""
        self._inputs()
        self._physics(phase)

    def _on_close(self) -> None:
        p_E, q_E = self.world.tcp_pose()
        p_G, q_G = true_grasp_pose(self.world)
        self.close_error = (float(np.linalg.norm(p_E - p_G)), float(quat.distance(q_E, q_G)))

    # ------------------------------------------------------------------ the controller side

    def tick(self) -> None:
        """One 2 ms control cycle (see the class docstring)."""
        self._inputs()
        w = self.world
        now = w.time_s + CLOCK_OFFSET_S
        self.loop.on_joint_state(now, list(UR_JOINT_NAMES), w.q_rad.tolist(), now)
        out = self.loop.tick(now)
        self._ds_state = out.ds.state
        w.command_velocity(out.command)
        self._physics(outcome_phase(self.ik))

    def run(self) -> TrialResult:
        wall0 = time.perf_counter()
        spec, w = self.spec, self.world
        try:
            while w.time_s < spec.duration_s and not self.monitor.decided:
                self.tick()
        finally:
            self.loop.shutdown()
        self.monitor.finish(w.time_s)
        t_close = self.monitor.close_time_s
        err = self.close_error
        tr = self.target.tracker
        return TrialResult(
            seed=spec.seed,
            outcome=self.monitor.summary(),
            time_to_grasp_s=None if t_close is None else t_close - spec.carry.release_s,
            close_error_m=None if err is None else err[0],
            close_error_rad=None if err is None else err[1],
            sim_time_s=w.time_s,
            wall_time_s=time.perf_counter() - wall0,
            vicon={"frames": self.vicon.frames, "occluded": self.vicon.occluded_frames,
                   "dropouts": self.vicon.dropout_frames, **{f"dropped_{k}": int(v) for k, v in tr.dropped.items()}},
            spec=spec.describe(),
            closes=self.gripper.closes,
            final_state=self.ik.state.value,
            final_reason=self.ik.reason,
            trace=self.trace,
        )


def run_trial(
    spec: TrialSpec,
    ds: CoupledDS | None = None,
    scene: SceneConfig | None = None,
    trace_every_s: float | None = None,
    on_frame: Callable[[PhysicsWorld, float], None] | None = None,
) -> TrialResult:
    """Run ``spec`` in lock-step (:class:`LockstepRun`) until decided or out of time.

    ``trace_every_s``: record the state every so often into ``TrialResult.trace``; ``on_frame(world, t)``
    is called at the same rate (e.g. to render).
    """
    return LockstepRun(spec, ds, scene, trace_every_s, on_frame).run()
