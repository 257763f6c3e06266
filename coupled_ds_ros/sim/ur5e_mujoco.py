"""``ur5e_mujoco``: the UR5e, the 2F-85 and the carried bottle in MuJoCo, behind the same topics as ur5e_sim.

Subscribes
    ``/forward_velocity_controller/commands`` (Float64MultiArray, 6 joint velocities, rad/s, UR order): the
    last accepted command **persists**; ``/forward_position_controller/commands`` (6 positions, rad): the
    servo set-point; ``/gripper_controller/commands`` (Float64MultiArray ``[rad]``, 2F-85 knuckle: a value
    at or above half of 0.7929 rad closes at ``gripper_speed_m_s`` / ``gripper_force_n``, below opens).
Publishes
    ``/joint_states`` at ``rate_hz`` (the 6 arm joints + ``robotiq_85_left_knuckle_joint``, by name);
    ``/vicon/bottle/bottle`` (PoseStamped) at ``vicon_rate_hz`` exactly as OPT4SMART's ros2-vicon-receiver
    does: reliable QoS depth 10, ``frame_id`` ``map``, stamp = node clock, translation (0, 0, 0) and the
    identity rotation when the segment is not tracked (markers hidden by the arm, the fingers or the hand,
    or a scripted dropout) — see :mod:`coupled_ds_ros.sim.mujoco.vicon`.

The bottle, the person's hand (a put-down, or a hand-over let go a reaction time after the gripper reports
the object: :class:`~coupled_ds_ros.sim.mujoco.trial.PersonHand`), the push, the bump of the standing bottle
and the Vicon noise are those of :func:`coupled_ds_ros.sim.mujoco.trial.random_trial` (``seed``), or the
trial's bottle standing below the trial's last carry knot (``scenario: static``). Each timer tick advances
the physics by the wall time since the last one (bounded), so it runs in real time; :meth:`Ur5eMujoco.step`
advances by a given ``dt`` for in-process runners. :attr:`Ur5eMujoco.monitor` classifies the outcome
(:mod:`coupled_ds_ros.sim.mujoco.outcome`) with the phases it can see from here: before the close
command, closing, fingers stopped on the bottle (then lifting/holding are judged by the bottle's rise).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros.conversions import make_pose_stamped
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec
from coupled_ds_ros.ros.runtime import control_timer, spin_until_shutdown
from coupled_ds_ros.sim.mujoco.carry import static_carry
from coupled_ds_ros.sim.mujoco.outcome import Criterion, OutcomeMonitor, OutcomePhase
from coupled_ds_ros.sim.mujoco.scene import STROKE_M, SceneConfig
from coupled_ds_ros.sim.mujoco.trial import PersonHand, TrialSpec, random_trial
from coupled_ds_ros.sim.mujoco.vicon import VICON_FRAME_ID, ViconModel
from coupled_ds_ros.sim.mujoco.world import PhysicsWorld

GRIPPER_JOINT = "robotiq_85_left_knuckle_joint"
THROTTLE_S = 2.0

P = ParamSpec
PARAM_SPECS: tuple[ParamSpec, ...] = (
    P("rate_hz", 500.0, "/joint_states rate (the physics steps 1 ms)", "Hz", 10.0, 1000.0, read_only=True),
    P("vicon_rate_hz", 100.0, "Vicon frame rate", "Hz", 10.0, 500.0, read_only=True),
    P("vicon_frame_id", VICON_FRAME_ID, "header.frame_id of the Vicon pose (the bridge's world_frame)"),
    P("seed", 0, "trial seed: carry path, push, Vicon noise and dropouts (random_trial)", "", 0, 2**31 - 1,
      read_only=True),
    P("scenario", "carried", "carried: the seed's trial; static: the bottle stands at its put-down spot, no push",
      choices=("carried", "static"), read_only=True),
    P("gripper_speed_m_s", 0.1, "2F-85 closing speed (gap)", "m/s", 0.02, 0.15),
    P("gripper_force_n", 60.0, "2F-85 grip force", "N", 20.0, 235.0),
)
del P


def spec_for(seed: int, scenario: str) -> TrialSpec:
    """The trial the node simulates (see the module docstring)."""
    spec = random_trial(seed)
    if scenario == "static":  # standing on the table (a hand-over's last knot is in the air)
        p = spec.carry.put_down_m
        p[2] = spec.bottle.rest_z_m + 0.001
        return TrialSpec(seed=seed, carry=static_carry(p), push=None, bottle=spec.bottle,
                         vicon_noise_m=spec.vicon_noise_m, vicon_noise_rad=spec.vicon_noise_rad)
    return spec


class Ur5eMujoco(Node):
    """See the module docstring. ``kwargs`` go to ``rclpy.node.Node``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ur5e_mujoco", **kwargs)
        self.params = DeclaredParams(self, PARAM_SPECS)
        p = self.params.values
        self.spec = spec_for(p["seed"], p["scenario"])
        p0, q0 = self.spec.carry.hand_pose(0.0)
        self.world = PhysicsWorld(SceneConfig(bottle=self.spec.bottle), q0_rad=np.array(self.spec.q0_rad),
                                  bottle_pose=(p0, q0), hand_holding=self.spec.carry.release_s > 0.0)
        for push in (self.spec.push, self.spec.bump):
            if push is not None:
                self.world.push(push)
        self.hand = PersonHand(self.spec.carry, self.spec.handover_reaction_s)
        self.vicon = ViconModel(rate_hz=p["vicon_rate_hz"], noise_m=self.spec.vicon_noise_m,
                                noise_rad=self.spec.vicon_noise_rad, origin_error_m=self.spec.vicon_origin_error_m,
                                dropouts_s=self.spec.vicon_dropouts_s, seed=self.spec.seed)
        self.monitor = OutcomeMonitor(Criterion(lift_m=self.spec.lift_m))
        self.phase = OutcomePhase.APPROACH
        self.commands_received = 0
        self.rejected_commands = 0
        self.gripper_close_commands = 0
        self._next_vicon_s = 0.0
        self._still_since: float | None = None
        self._tcp_z_at_grasp: float | None = None
        self._lift_mark = (0.0, 0.0)  # (s, TCP z m) when the lift was last seen rising
        self._js_pub = self.create_publisher(JointState, io.JOINT_STATES_TOPIC, 10)
        self._vicon_pub = self.create_publisher(PoseStamped, io.VICON_TOPIC, 10)  # reliable, depth 10: upstream
        qos = io.command_qos()
        self.create_subscription(Float64MultiArray, io.VELOCITY_COMMAND_TOPIC, self._on_velocity, qos)
        self.create_subscription(Float64MultiArray, io.POSITION_COMMAND_TOPIC, self._on_position, qos)
        self.create_subscription(Float64MultiArray, io.GRIPPER_COMMAND_TOPIC, self._on_gripper, qos)
        self._period_s = 1.0 / p["rate_hz"]
        self._last_wall_s: float | None = None
        self._timer = control_timer(self, self._period_s, self._on_timer)
        self.get_logger().info(
            f"MuJoCo UR5e + 2F-85, scenario '{p['scenario']}' seed {p['seed']} ({self.spec.scenario}): bottle "
            f"{'held out' if self.spec.carry.hold_until_grasp else 'put down'} at "
            f"{np.round(self.spec.carry.put_down_m, 3).tolist()} m after {self.spec.carry.arrive_s:.1f} s")

    # ------------------------------------------------------------------ inputs

    def _command(self, msg: Float64MultiArray, what: str) -> np.ndarray | None:
        v = np.asarray(msg.data, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            self.rejected_commands += 1
            self.get_logger().warning(f"{what} command ignored: need 6 finite values, got {list(msg.data)}",
                                      throttle_duration_sec=THROTTLE_S)
            return None
        self.commands_received += 1
        return v

    def _on_velocity(self, msg: Float64MultiArray) -> None:
        v = self._command(msg, "velocity")
        if v is not None:
            self.world.command_velocity(v)

    def _on_position(self, msg: Float64MultiArray) -> None:
        v = self._command(msg, "position")
        if v is not None:
            self.world.command_position(v)

    def _on_gripper(self, msg: Float64MultiArray) -> None:
        if len(msg.data) != 1 or not math.isfinite(msg.data[0]):
            self.get_logger().warning(f"gripper command ignored: {list(msg.data)}", throttle_duration_sec=THROTTLE_S)
            return
        p = self.params.values
        if msg.data[0] >= 0.5 * ROBOTIQ_2F85_CLOSED_RAD:
            if not self.world.gripper_status().closing:  # a close, not a re-sent one (TopicGripper re-sends)
                self.gripper_close_commands += 1
            self.world.close_gripper(p["gripper_speed_m_s"], p["gripper_force_n"])
            if self.phase is OutcomePhase.APPROACH:
                self.phase = OutcomePhase.CLOSING
        else:
            self.world.open_gripper(p["gripper_speed_m_s"], p["gripper_force_n"])

    # ------------------------------------------------------------------ simulation

    def step(self, dt_s: float) -> None:
        """Advance by ``dt_s`` (s): hand, release, physics, outcome, Vicon frames due, /joint_states."""
        w = self.world
        self.hand.update(w)
        w.step(dt_s)
        self._update_phase()
        self.monitor.update(w, self.phase)
        while w.time_s >= self._next_vicon_s:
            self._next_vicon_s += self.vicon.period_s
            p, q, _ = self.vicon.measure(w)
            self._vicon_pub.publish(make_pose_stamped(self.params["vicon_frame_id"], self.get_clock().now().to_msg(),
                                                      p, q))
        self._publish_joint_states()

    def _update_phase(self) -> None:
        """The controller's phase as seen from here: ``lifting`` once the TCP rose 2 mm after the fingers
        stopped on the bottle, ``holding`` once it then rose less than 0.5 mm in 0.3 s (the lift is over;
        the criterion judges the bottle's rise). ik_node's topic backend cannot tell when the fingers
        stopped, so its lift may start while they still close (then the bottle rises less than the TCP)."""
        if self.phase is not OutcomePhase.CLOSING:
            if self.phase in (OutcomePhase.GRASPED, OutcomePhase.LIFTING) and self._tcp_z_at_grasp is not None:
                now, z = self.world.time_s, float(self.world.tcp_pose()[0][2])
                if self.phase is OutcomePhase.GRASPED and z - self._tcp_z_at_grasp > 0.002:
                    self.phase, self._lift_mark = OutcomePhase.LIFTING, (now, z)
                elif self.phase is OutcomePhase.LIFTING and now - self._lift_mark[0] >= 0.3:
                    self.phase = OutcomePhase.HOLDING if z - self._lift_mark[1] < 0.0005 else OutcomePhase.LIFTING
                    self._lift_mark = (now, z)
            return
        g = self.world.gripper_status()
        now = self.world.time_s
        if g.moving:
            self._still_since = None
            return
        self._still_since = self._still_since if self._still_since is not None else now
        if now - self._still_since >= 0.05:
            self.phase = OutcomePhase.GRASPED if g.object_detected else OutcomePhase.MISSED
            self._tcp_z_at_grasp = float(self.world.tcp_pose()[0][2])

    # ------------------------------------------------------------------ what a recorder reads

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The TCP in the base frame now: ``(p (3,) m, q (4,) wxyz)``."""
        return self.world.tcp_pose()

    @property
    def max_joint_speed_rad_s(self) -> float:
        """The highest measured joint speed so far (rad/s)."""
        return self.monitor.max_joint_speed_rad_s

    @property
    def speed_violations(self) -> int:
        """1 when a joint exceeded the UR's speed limit (the outcome is then ``unsafe``), else 0."""
        return int(self.monitor.unsafe_joint_speed)

    @property
    def gripper_position_rad(self) -> float:
        """The 2F-85 knuckle angle equivalent to the pad gap (rad; 0 open, 0.7929 closed)."""
        return ROBOTIQ_2F85_CLOSED_RAD * (1.0 - self.world.gripper_status().gap_m / STROKE_M)

    @property
    def pushes_applied(self) -> list[Any]:
        return self.world.pushes_applied

    def _on_timer(self) -> None:
        now = time.monotonic()
        dt = self._period_s if self._last_wall_s is None else min(now - self._last_wall_s, 5.0 * self._period_s)
        self._last_wall_s = now
        self.step(dt)

    def _publish_joint_states(self) -> None:
        g = self.world.gripper_status()
        knuckle = self.gripper_position_rad
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = [*UR_JOINT_NAMES, GRIPPER_JOINT]
        msg.position = [*self.world.q_rad.tolist(), knuckle]
        msg.velocity = [*self.world.qdot_rad_s.tolist(), -ROBOTIQ_2F85_CLOSED_RAD * g.speed_m_s / STROKE_M]
        self._js_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(lambda: Ur5eMujoco(), args)


if __name__ == "__main__":
    sys.exit(main())
