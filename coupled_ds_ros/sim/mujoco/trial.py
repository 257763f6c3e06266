"""Randomised grasp trials in physics and the lock-step runner (no DDS, simulated clock).

A :class:`TrialSpec` is everything random about one trial, drawn from one seed by :func:`random_trial`:
the bottle (:func:`~coupled_ds_ros.sim.mujoco.objects.random_bottle`: size, mass, friction, centre of mass),
the scenario and its carry path (start pose, waypoints, where and when the bottle is put down or held
out), the push on the arm (time, link, direction, magnitude, duration), the person's bump of the standing
bottle if any, the Vicon noise, dropouts and the origin error of the bottle's object model (a grasp-offset
error of a few mm).

Scenarios (:attr:`TrialSpec.scenario`), drawn per seed:

- ``put_down`` (3/4 of the trials): the person carries the bottle, sets it down upright on the table and
  lets go (:attr:`CarryPath.release_s`); the hand withdraws. In a third of them the person then **bumps the
  standing bottle** (:attr:`TrialSpec.bump`, :func:`bottle_bump`) 0.2–0.8 s after letting go, before the
  robot arrives: a mostly horizontal push low on its side that slides it by a few cm without tipping it.
- ``handover`` (1/4): the person carries the bottle to a spot in the air in front of the robot and holds it
  out there, upright, still or drifting at ≤ 5 mm/s, never putting it down; they let go
  :attr:`TrialSpec.handover_reaction_s` (0.3–0.8 s, a reaction time) after the gripper first reports
  ``object_detected``, then the hand withdraws as after a put-down.

Every trial has one push on an arm link (20–100 N, 0.1–0.5 s) as well. :func:`run_trial` steps the physics
and the package's control objects in lock-step on the simulated clock, wired as the composed
``grasp_controller`` wires them:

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
from coupled_ds_ros.sim.mujoco.objects import BottleSpec, random_bottle, side_grasp_offset_xyz_m
from coupled_ds_ros.sim.mujoco.outcome import Criterion, OutcomeMonitor, judge_log
from coupled_ds_ros.sim.mujoco.robotiq_registers import Request
from coupled_ds_ros.sim.mujoco.scene import SceneConfig
from coupled_ds_ros.sim.mujoco.vicon import VICON_FRAME_ID, ViconModel
from coupled_ds_ros.sim.mujoco.world import PUSH_LINKS, PhysicsWorld, Push

#: Home of the physics trials: the simulators' home (core.kinematics.UR5E_HOME_RAD, behind the region where the
#: bottle is carried, tool pointing down) with wrist 3 turned by π/2, so that tool x points back at the robot: the
#: side demonstration starts in that orientation (side_demo.Q_START), and the turn to the side grasp (tool z
#: forward, x down) is a 90° pitch. From the simulators' own home, tool x along −y, it is a 120° turn whose
#: pitch and roll together drove wrist 2 toward its singularity and the other joints then folded the wrist into
#: the shoulder and the upper arm (4 self-collisions in the first 40 trials; none from this home).
Q0_RAD = (*UR5E_HOME_RAD[:5], UR5E_HOME_RAD[5] + math.pi / 2)
#: target_node's default grasp offset T_OG: TCP on the bottle axis, approach along +x_O, fingers along y_O.
GRASP_OFFSET = RigidTransform(np.zeros(3), np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]))
CONTROL_DT_S = 0.002  # the nodes' 500 Hz
#: The controllers' clock is the simulated time plus this (s): a zero header stamp means "unstamped".
CLOCK_OFFSET_S = 1000.0


DEMONSTRATIONS = ("side", "default")
#: ds_node parameters of the physics trials that differ from their defaults: none (the trials run what ships).
#: Kept, empty, for what reads it (grasp_sim --physics passes it to ds_node).
DS_OVERRIDES: dict[str, Any] = {}

#: Scenario kinds (:attr:`TrialSpec.scenario`) and how often :func:`random_trial` draws them.
SCENARIOS = ("put_down", "handover")
HANDOVER_PROBABILITY = 0.25
#: Of the put-down trials, the share in which the person bumps the standing bottle.
BUMP_PROBABILITY = 1.0 / 3.0
G_M_S2 = 9.81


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
    """One trial (see the module docstring); ``push`` None = no push on the arm, ``bump`` None = no bump of
    the standing bottle (a :class:`Push` on link ``"bottle"``); ``handover_reaction_s`` (s): for a hand-over,
    how long after the gripper first reports an object the person lets go."""

    seed: int
    carry: CarryPath
    push: Push | None
    bottle: BottleSpec = field(default_factory=BottleSpec)
    bump: Push | None = None
    handover_reaction_s: float = 0.5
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
    def scenario(self) -> str:
        """``"put_down"`` or ``"handover"`` (see the module docstring), from the carry."""
        return self.carry.scenario

    @property
    def grasp_clock_start_s(self) -> float:
        """From when :attr:`TrialResult.time_to_grasp_s` counts (s): the carry's last knot,
        :attr:`CarryPath.arrive_s`. For a put-down that is the release; a hand-over's release is not known in
        advance (it follows the grasp), so its time to grasp counts from when the hand reached its holding
        spot."""
        return self.carry.arrive_s

    @property
    def duration_s(self) -> float:
        """Upper bound of the trial length (s): arrival at the last knot (= the put-down's release) + budget
        (+ the hand-over's reaction time: the person lets go after the close) + lift (+ 2 s for the close and its
        settling) + the criterion's hold and watch."""
        reaction = self.handover_reaction_s if self.carry.hold_until_grasp else 0.0
        lift_s = self.lift_m / self.lift_speed_m_s + 2.0
        return self.carry.arrive_s + self.budget_after_release_s + reaction + lift_s + Criterion().hold_and_watch_s

    def describe(self) -> dict[str, Any]:
        """Plain values for reports (``release_s`` None: a hand-over, released at run time)."""
        d = {k: v for k, v in asdict(self).items() if k not in ("carry", "push", "bump", "bottle")}
        d["scenario"] = self.scenario
        d["arrive_s"] = self.carry.arrive_s
        d["release_s"] = None if self.carry.hold_until_grasp else self.carry.release_s
        d["put_down_m"] = [round(v, 4) for v in self.carry.put_down_m]
        d["drift_m_s"] = [round(v, 5) for v in self.carry.drift_m_s]
        d["bottle"] = self.bottle.describe()
        d["push"] = _describe_push(self.push)
        d["bump"] = _describe_push(self.bump)
        d["bottle_bump"] = self.bump is not None
        return d


def _describe_push(push: Push | None) -> dict[str, Any] | None:
    if push is None:
        return None
    d: dict[str, Any] = {"t_s": push.t_s, "duration_s": push.duration_s, "link": push.link,
                         "force_n": [round(v, 2) for v in push.force_n], "magnitude_n": round(push.magnitude_n, 1)}
    d["point_offset_m"] = [round(v, 4) for v in push.point_offset_m]
    return d


def bump_tip_speed_m_s(bottle: BottleSpec, max_tilt_rad: float) -> float:
    """The slide speed (m/s) above which a sliding bottle, stopped by friction, tips forward by more than
    ``max_tilt_rad`` (rad); ``inf`` when friction cannot tip it (μ c ≤ r).

    Stopping, the bottle decelerates at μ g; about its front bottom edge that is a tipping moment
    m μ g c (c: the centre of mass's height above the bottom) against gravity's m g r. While it slides the
    excess turns it at α = g (μ c − r) / ρ² (ρ²: its moment of inertia about the edge over m) for the
    stopping time t = v / (μ g); then it swings on, against gravity's moment m g r, by ρ² ω² / (2 g r).
    Small angles, a rigid cylinder, Coulomb friction.
    """
    r, h, mu = bottle.radius_m, bottle.height_m, bottle.friction
    c = bottle.com_height_fraction * h
    excess_m = mu * c - r
    if excess_m <= 0.0:
        return math.inf
    rho2 = (3.0 * r * r + h * h) / 12.0 + c * c + r * r
    alpha = G_M_S2 * excess_m / rho2  # per unit (μ g)² of t² below
    decel2 = (mu * G_M_S2) ** 2
    coeff = alpha / (2.0 * decel2) + rho2 * alpha * alpha / (2.0 * G_M_S2 * r * decel2)  # θ = coeff v²
    return math.sqrt(max_tilt_rad / coeff)


#: A bump's horizontal force over the sliding friction μ m g, and its duration (s).
BUMP_FACTOR = (1.3, 2.5)
BUMP_MIN_FACTOR = 1.1
BUMP_DURATION_S = (0.1, 0.3)
#: The slide a bump aims at (m, rigid-body estimate), the forward tilt its stop may cause (rad, rigid-body
#: estimate: MuJoCo's cylinder on the table rocks up to ~3.5 x more, see :func:`bottle_bump`) and the fastest
#: slide (m/s).
BUMP_SLIDE_M = (0.01, 0.04)
BUMP_MAX_TILT_RAD = math.radians(1.0)
BUMP_MAX_SLIDE_SPEED_M_S = 0.25


def bottle_bump(rng: np.random.Generator, bottle: BottleSpec, release_s: float) -> Push:
    """A person bumps the standing ``bottle`` 0.2–0.8 s after letting go at ``release_s`` (s): a push on
    link ``"bottle"``, mostly horizontal (from a random side, 0–3° downward), that slides it a few cm and
    does not tip it.

    **Why low.** A push at the centre of mass tips a bottle before it slides it: about the far bottom edge
    it tips at F ≈ m g r / c (r: radius, c: the centre of mass's height above the bottom, h/2 when full),
    less than the sliding force μ m g as soon as μ ≳ r / c (≈ 0.3 for the Ø 65 × 200 mm bottle). A person's
    hand or sleeve sweeping the table hits the bottle low. But a push at the very bottom, well above μ m g,
    shoots the bottom away and the top falls back toward the pusher. So the force acts on the side it comes
    from (``point_offset_m``: from the centre of mass to the surface, r away horizontally) at the height
    where its moment about the centre of mass cancels the sliding friction's: a = c − μ c (m g + F_down) /
    F_h (+ r F_down / F_h for the downward part acting off axis), 23–60 % of c above the bottom for
    F_h = 1.3–2.5 μ m g; the bottle then slides without turning while pushed.

    **How hard.** F_h = k μ m g for T s. T (0.1–0.3 s) and a slide d (1–4 cm) are drawn and k follows from
    the rigid estimate d = k (k − 1) μ g T² / 2, kept in 1.3–2.5 (T re-fitted to d when k would leave it,
    within 0.1–0.3 s). Stopping, friction tips a bottle with μ c > r
    forward (:func:`bump_tip_speed_m_s`); its slide speed (k − 1) μ g T is kept below the one that would
    tilt it by 1° and below 0.25 m/s: the push is then shortened (to no less than 0.1 s) and, for a slender
    bottle on a grippy table, k lowered to as little as 1.1 (it still slides: 1.1 μ m g exceeds the friction
    μ (m g + F_down) at ≤ 3°). Checked in the trials' scene (Menagerie arm at home) with 47 random bottles,
    each bumped alone: slides of 0.5–2.8 cm (median 1.1), peak tilts 0.1–3.5° (median 1.5°; the cylinder
    rocks on its rim more than the rigid estimate says), k 1.14–1.66 (the slide and speed bounds, not 2.5,
    cap it); test/test_trial_scenarios.py checks four bottles.

    Units: s, N, m; the force and offset in the base frame (the bottle stands upright: z_O = z).
    """
    t_s = release_s + float(rng.uniform(0.2, 0.8))
    duration = float(rng.uniform(*BUMP_DURATION_S))
    slide = float(rng.uniform(*BUMP_SLIDE_M))
    azimuth = float(rng.uniform(-math.pi, math.pi))
    down = math.tan(math.radians(float(rng.uniform(0.0, 3.0))))  # F_down / F_h
    mu, m = bottle.friction, bottle.mass_kg
    a_mu = mu * G_M_S2

    def factor(T: float) -> float:  # k of a rigid slide of `slide` m in a push of T s
        return 0.5 + math.sqrt(0.25 + 2.0 * slide / (a_mu * T * T))

    def length(k: float) -> float:  # T of a rigid slide of `slide` m at k
        return math.sqrt(2.0 * slide / (k * (k - 1.0) * a_mu))

    k = factor(duration)
    if k < BUMP_FACTOR[0]:
        k, duration = BUMP_FACTOR[0], max(BUMP_DURATION_S[0], length(BUMP_FACTOR[0]))
    elif k > BUMP_FACTOR[1]:
        k, duration = BUMP_FACTOR[1], min(BUMP_DURATION_S[1], length(BUMP_FACTOR[1]))
    v_tip = min(bump_tip_speed_m_s(bottle, BUMP_MAX_TILT_RAD), BUMP_MAX_SLIDE_SPEED_M_S)
    if (k - 1.0) * a_mu * duration > v_tip:
        duration = max(BUMP_DURATION_S[0], v_tip / ((k - 1.0) * a_mu))
        k = max(BUMP_MIN_FACTOR, min(k, 1.0 + v_tip / (a_mu * duration)))
    f_h = k * mu * m * G_M_S2
    f_down = down * f_h
    u = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])  # the direction of the push
    force = f_h * u - np.array([0.0, 0.0, f_down])
    r = bottle.radius_m
    c = bottle.com_height_fraction * bottle.height_m
    a = c - (c * mu * (m * G_M_S2 + f_down) - r * f_down) / f_h
    a = min(max(a, 0.01), c)
    offset = -r * u + np.array([0.0, 0.0, a - c])
    return Push(t_s=t_s, duration_s=duration, link="bottle", force_n=tuple(float(v) for v in force),
                point_offset_m=tuple(float(v) for v in offset))


def random_trial(
    seed: int,
    push_magnitude_n: tuple[float, float] = (20.0, 100.0),
    push_probability: float = 1.0,
    handover_probability: float = HANDOVER_PROBABILITY,
    bump_probability: float = BUMP_PROBABILITY,
) -> TrialSpec:
    """The randomised trial of ``seed`` (same seed, same trial; see the module docstring): the bottle, the
    scenario (a hand-over with ``handover_probability``), the carry (put down at the bottle's rest height),
    the push on an arm link, a bump of the put-down bottle (with ``bump_probability``), the Vicon."""
    rng = np.random.default_rng([seed, 12])
    bottle = random_bottle(rng)
    handover = bool(rng.uniform() < handover_probability)
    carry = random_carry(rng, bottle.rest_z_m, handover=handover)
    reaction_s = float(rng.uniform(0.3, 0.8))
    bump = None
    if not handover and rng.uniform() < bump_probability:
        bump = bottle_bump(rng, bottle, carry.release_s)
    push = None
    if rng.uniform() < push_probability:
        direction = rng.standard_normal(3)
        direction[2] *= 0.5  # people push more sideways than up or down
        direction /= np.linalg.norm(direction)
        magnitude = rng.uniform(*push_magnitude_n)
        push = Push(
            t_s=float(rng.uniform(1.0, carry.arrive_s + 1.0)),
            duration_s=float(rng.uniform(0.1, 0.5)),
            link=str(rng.choice(PUSH_LINKS)),
            force_n=tuple(float(v) for v in magnitude * direction),
        )
    dropouts = []
    for _ in range(int(rng.integers(0, 4))):
        t0 = float(rng.uniform(0.5, carry.arrive_s + 3.0))
        dropouts.append((t0, t0 + float(rng.uniform(0.02, 0.3))))
    return TrialSpec(
        seed=seed,
        carry=carry,
        push=push,
        bottle=bottle,
        bump=bump,
        handover_reaction_s=reaction_s,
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


def node_configs(lift_m: float | None = None, lift_speed_m_s: float | None = None,
                 target_overrides: dict[str, Any] | None = None) -> NodeConfigs:
    """What ``target_node``, ``ds_node`` and ``ik_node`` run with by default (their declared parameter
    defaults, the values ``config/*.yaml`` holds). ``lift_m`` / ``lift_speed_m_s``: the trial's lift (m, m/s),
    set as ik_node's ``post_grasp_lift_m`` / ``lift_speed_m_s`` only where they differ from those defaults
    (the randomised trials lift what ik_node lifts by default: no override). ``target_overrides``: target_node
    parameters a user sets for the object (the grasp offset for its size, :func:`target_overrides_for`).
    Imports the parameter modules (rclpy, no DDS traffic)."""
    from coupled_ds_ros.ros import ds_node, ik_params, target_params

    tv = target_params.default_values()
    tv.update(target_overrides or {})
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


def target_overrides_for(spec: TrialSpec) -> dict[str, Any]:
    """The target_node parameters a user sets for the trial's bottle: ``grasp_offset_xyz`` for its diameter
    (:func:`~.objects.side_grasp_offset_xyz_m`: the axis where the pads close on it, 8 mm toward the fingertips)."""
    from coupled_ds_ros.ros import ik_params

    tcp_z_m = float(next(s.default for s in ik_params.PARAM_SPECS if s.name == "tcp_offset_xyz")[2])
    return {"grasp_offset_xyz": list(side_grasp_offset_xyz_m(spec.bottle, tcp_z_m))}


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
_OUTCOME_PHASE = {None: "approach", Phase.GRASPING: "closing", Phase.SETTLING: "grasped", Phase.LIFTING: "lifting",
                  Phase.GRASPED: "holding", Phase.OPENING: "retry", Phase.BACKING_OFF: "retry"}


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
    #: the outcome monitor's log (OutcomeMonitor.log: the truth a verdict is judged from, every 10 ms and at
    #: every threshold crossing) and whether judge_log, reading only it, reaches the same verdict
    log: list[dict[str, Any]] = field(default_factory=list)
    log_verdict_agrees: bool | None = None
    #: when the person let go (s from the start; None: never, a hand-over not taken), and when the gripper
    #: first reported an object while the person still held the bottle (a hand-over's cue; None: never)
    release_s: float | None = None
    object_detected_s: float | None = None

    @property
    def success(self) -> bool:
        return bool(self.outcome["success"])

    @property
    def failure(self) -> str | None:
        return self.outcome["failure"]


def true_grasp_pose(world: PhysicsWorld, grasp_offset: RigidTransform = GRASP_OFFSET) -> tuple[np.ndarray, np.ndarray]:
    """Grasp pose on the real bottle (its true frame O composed with ``grasp_offset``), base frame; the bottle
    being symmetric about its z axis (target_node's default ``object_symmetry_axis``), the member of the grasp
    family about that axis nearest the TCP's orientation now (every member grasps the bottle as well)."""
    p, q = world.bottle_pose()
    return nearest_grasp(p, q, grasp_offset, _BOTTLE_AXIS, world.tcp_pose()[1])


_BOTTLE_AXIS = symmetry_axis(TrackerConfig().symmetry_axis_obj)  # target_node's default, the bottle's z


class PersonHand:
    """The person's hand in a trial: moves along ``carry`` and lets go of the bottle.

    A put-down lets go at :attr:`CarryPath.release_s`. A hand-over's person holds on until the gripper
    reports ``object_detected`` (the fingers stopped on the bottle) while they still hold it; from then they
    hold still (no more drift) and let go ``reaction_s`` (s) after the first tick that reports it; the hand
    then withdraws from where it was.
    After the withdrawal the hand is left where it is.
    """

    def __init__(self, carry: CarryPath, reaction_s: float) -> None:
        self.carry = carry
        self.reaction_s = reaction_s
        #: when the person lets go (s): the put-down's, or a hand-over's once the gripper reported an object
        #: (``inf`` until then)
        self.release_s: float = carry.release_s
        #: when the world was told to release (s), and when the gripper first reported an object (s)
        self.released_at_s: float | None = None
        self.object_detected_s: float | None = None

    def update(self, world: PhysicsWorld) -> None:
        """One tick at ``world.time_s``: watch the gripper (hand-over), move the hand, let go when due."""
        t, carry = world.time_s, self.carry
        if (carry.hold_until_grasp and self.object_detected_s is None and world.hand_holding
                and world.gripper_status().object_detected):
            self.object_detected_s = t
            self.release_s = t + self.reaction_s
        if t < self.release_s + carry.withdraw_s + 0.01:
            world.set_hand_pose(*carry.hand_pose(t, self.release_s, self.object_detected_s))
            if world.hand_holding and t >= self.release_s:
                world.release_bottle()
                self.released_at_s = t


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
        cfg = configs or node_configs(spec.lift_m, spec.lift_speed_m_s, target_overrides_for(spec))
        self.configs = cfg
        p0, q0 = spec.carry.hand_pose(0.0)
        self.world = PhysicsWorld(scene or SceneConfig(bottle=spec.bottle), np.array(spec.q0_rad), (p0, q0),
                                  hand_holding=spec.carry.release_s > 0.0)
        for push in (spec.push, spec.bump):
            if push is not None:
                self.world.push(push)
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
        self.hand = PersonHand(spec.carry, spec.handover_reaction_s)

    # ------------------------------------------------------------------ the world side

    def _inputs(self) -> None:
        """The person's hand and the release (:class:`PersonHand`), and the Vicon frame due now (delivered
        like the callback)."""
        w = self.world
        t = w.time_s
        self.hand.update(w)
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
            p_G, q_G = true_grasp_pose(w, self.configs.tracker.T_OG)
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
        p_G, q_G = true_grasp_pose(self.world, self.configs.tracker.T_OG)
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

    def _log_agrees(self) -> bool:
        """The monitor's verdict and :func:`~.outcome.judge_log`'s, from the log alone, are the same."""
        success, failure = judge_log(self.monitor.log, self.monitor.criterion)
        return success == self.monitor.succeeded and failure == self.monitor.failure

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
            time_to_grasp_s=None if t_close is None else t_close - spec.grasp_clock_start_s,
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
            log=self.monitor.log,
            log_verdict_agrees=self._log_agrees(),
            release_s=self.hand.released_at_s,
            object_detected_s=self.hand.object_detected_s,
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
