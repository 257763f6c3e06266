"""``ur5e_sim``: a kinematic UR5e behind the UR driver's forward controllers, with a Robotiq finger joint.

The two forward controllers follow Universal_Robots_ROS2_Driver ``ur_robot_driver/config/ur_controllers.yaml``
(jazzy, commit 032aad6): ``forward_velocity_controller`` (velocity_controllers/JointGroupVelocityController)
and ``forward_position_controller`` (position_controllers/JointGroupPositionController), both on the six
UR joints in UR order; one of them is active (``active_controller``), as the controller manager allows.

Subscribes (relative names)
    ``forward_velocity_controller/commands`` (std_msgs/Float64MultiArray, 6 joint velocities, rad/s) and
    ``forward_position_controller/commands`` (6 joint positions, rad), UR joint order. The last accepted
    command of the active controller **persists** (ros2_control's forward controllers have no timeout);
    commands on the inactive controller's topic move nothing (counted in ``inactive_commands``), and
    wrong-length or non-finite ones are ignored and logged. ``command_watchdog_s`` > 0 stops the arm when
    no velocity command came for that long (0 = off, like the real controller). Position commands are
    tracked at the joint speed limit (the real arm tracks with a lag). ``protective_stop`` (run-time
    parameter) freezes the arm while the joint states stay fresh, like a protective stop, a paused
    program or the speed slider at 0; when it is cleared the active controller's last command applies at
    once, as on the real robot.
    ``gripper_controller/commands`` (Float64MultiArray ``[rad]``): finger target position.
Publishes
    ``/joint_states`` (sensor_msgs/JointState: the 6 arm joints + ``robotiq_85_left_knuckle_joint``)
    every step.

Each step of ``dt`` (s): ``q̇ = clip(command, ±joint_speed_limit)`` (commands above the limit are
counted as violations), ``q ← clip(q + q̇ dt, lower, upper)``; the finger moves toward its target at
``gripper_speed_rad_s``; a scheduled push whose time has come displaces the arm by a joint-space
(6 rad) or TCP (3 m, base frame, orientation kept, mapped through the Jacobian pseudo-inverse) offset
spread over ``PUSH_DURATION_S`` on top of the commanded motion, as a person's push moves an arm: over
a fraction of a second, never as a jump in the joint positions.

For tests and in-process runners: :meth:`Ur5eSim.step` advances by a given ``dt`` without the timer,
and the accessors below report what happened.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD, is_close_command
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.kinematics import ROBOTIQ_2F85_TCP_OFFSET_M, UR5E_HOME_RAD, UR_JOINT_NAMES, ArmKinematics
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros.interfaces import command_qos
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec
from coupled_ds_ros.ros.runtime import control_timer, spin_until_shutdown

GRIPPER_JOINT = "robotiq_85_left_knuckle_joint"
GRIPPER_RANGE_RAD = (0.0, 0.8)
#: TCP ≈ (0.50, 0.13, 0.30) m in base_link, tool z pointing down, σ_min(J) ≈ 0.22.
DEFAULT_INITIAL_POSITIONS_RAD = UR5E_HOME_RAD  # the physics trials' home too (core.kinematics)
THROTTLE_S = 2.0
PUSH_DURATION_S = 0.2  # s, how long a push takes (at least)
PUSH_MAX_JOINT_SPEED_RAD_S = 3.0  # rad/s, the fastest a push moves a joint (the UR5e's own limit is π)
PUSH_MAX_JOINT_RAD = 0.6  # rad, the most a TCP push bends any joint (see tcp_translation_to_joints)

P = ParamSpec
PARAM_SPECS: tuple[ParamSpec, ...] = (
    P("rate_hz", 500.0, "simulation and /joint_states rate", "Hz", 1.0, 2000.0),
    P("initial_positions", list(DEFAULT_INITIAL_POSITIONS_RAD), "start configuration, UR joint order", "rad",
      -2.0 * math.pi, 2.0 * math.pi, read_only=True),
    P("command_watchdog_s", 0.0, "stop when no velocity command came for this long (0: off)", "s", 0.0, 10.0),
    P("joint_speed_limit_rad_s", math.pi, "joint speed the arm can reach", "rad/s", 0.01, 2.0 * math.pi),
    P("gripper_speed_rad_s", 1.0, "finger joint speed toward its target", "rad/s", 0.01, 10.0),
    P("gripper_initial_position_rad", 0.0, "finger joint start position", "rad", *GRIPPER_RANGE_RAD,
      read_only=True),
    P("tcp_offset_xyz", list(ROBOTIQ_2F85_TCP_OFFSET_M), "TCP in tool0 for Cartesian pushes", "m", -2.0, 2.0,
      read_only=True),
    P("robot_description", "", "URDF text; empty: the shipped UR5e", read_only=True),
    P("active_controller", "forward_velocity_controller", "the forward controller the controller manager runs",
      choices=("forward_velocity_controller", "forward_position_controller")),
    P("protective_stop", False, "the arm stands still (joint states stay fresh) until this is false again"),
    P("pushes", "[]", 'scheduled pushes, JSON: [{"t_s": 2.0, "joint_rad": [6 values]} or '
      '{"t_s": 3.0, "tcp_m": [dx, dy, dz]}]'),
)
del P


@dataclass(frozen=True)
class Push:
    """A displacement applied at sim time ``t_s`` (s): ``joint_rad`` (6,) or ``tcp_m`` (3,), base frame."""

    t_s: float
    joint_rad: tuple[float, ...] | None = None
    tcp_m: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not math.isfinite(self.t_s) or self.t_s < 0.0:
            raise ValueError(f"push time must be finite and ≥ 0, got {self.t_s}")
        if (self.joint_rad is None) == (self.tcp_m is None):
            raise ValueError("a push has exactly one of joint_rad (6 values) and tcp_m (3 values)")
        values, n = (self.joint_rad, 6) if self.joint_rad is not None else (self.tcp_m, 3)
        if len(values) != n or not all(math.isfinite(v) for v in values):
            raise ValueError(f"push at {self.t_s} s needs {n} finite values, got {list(values)}")


def parse_pushes(text: str) -> list[Push]:
    """The ``pushes`` parameter (JSON list) → pushes sorted by time; ``ValueError`` with the reason."""
    try:
        items = json.loads(text) if text.strip() else []
    except json.JSONDecodeError as exc:
        raise ValueError(f"pushes is not valid JSON: {exc}") from exc
    if not isinstance(items, list):
        raise ValueError("pushes must be a JSON list")
    pushes = []
    for item in items:
        if not isinstance(item, dict) or "t_s" not in item or set(item) - {"t_s", "joint_rad", "tcp_m"}:
            raise ValueError(f"push {item!r}: needs t_s and one of joint_rad, tcp_m")
        try:
            pushes.append(Push(
                float(item["t_s"]),
                tuple(float(v) for v in item["joint_rad"]) if "joint_rad" in item else None,
                tuple(float(v) for v in item["tcp_m"]) if "tcp_m" in item else None,
            ))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"push {item!r}: {exc}") from exc
    return sorted(pushes, key=lambda p: p.t_s)


def tcp_translation_to_joints(
    kin: ArmKinematics, q_rad: np.ndarray, dp_base_m: np.ndarray, iterations: int = 4, damping: float = 0.02
) -> np.ndarray:
    """Joint displacement that translates the TCP by ``dp_base_m`` (base frame) and keeps its orientation.

    Damped Newton iterations ``Δq += Jᵀ (J Jᵀ + λ² I)⁻¹ [p_goal − p(q); 2 log(q_goal ⊗ q̄)]`` (frame
    Jacobian, λ = ``damping``), so a few-cm push lands within micrometres away from singularities. Near one
    the TCP moves less than asked rather than the wrist flipping over (an undamped pseudo-inverse asked
    6.6 rad of a joint for an 11.7 cm push in make demo's paper scenario, and left the arm folded below the
    table), and no joint bends more than ``PUSH_MAX_JOINT_RAD``: a person's push does not swing a joint
    round. Returns Δq (rad), model order.
    """
    p0, r0 = kin.fk(q_rad)
    p_goal = p0 + dp_base_m
    q = np.array(q_rad, dtype=float)
    damping_6 = damping**2 * np.eye(6)
    for _ in range(iterations):
        p, r = kin.fk(q)
        err = np.concatenate((p_goal - p, 2.0 * quat.log(quat.mul(r0, quat.conj(r)))))
        jac = kin.jacobian(q)
        q += jac.T @ np.linalg.solve(jac @ jac.T + damping_6, err)
    dq = q - q_rad
    peak_rad = float(np.abs(dq).max())
    return dq * (PUSH_MAX_JOINT_RAD / peak_rad) if peak_rad > PUSH_MAX_JOINT_RAD else dq


class Ur5eSim(Node):
    """See the module docstring. ``kwargs`` go to ``rclpy.node.Node`` (context, parameter_overrides...)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ur5e_sim", **kwargs)
        self.params = DeclaredParams(self, PARAM_SPECS, self._validate, self._on_params_changed)
        p = self.params.values
        xml = p["robot_description"]
        self.kinematics = (
            ArmKinematics(xml, tcp_offset_xyz_m=p["tcp_offset_xyz"], source="parameter robot_description")
            if xml
            else ArmKinematics.from_default(tcp_offset_xyz_m=p["tcp_offset_xyz"])
        )
        kin = self.kinematics
        # The model order is the UR order for UR URDFs; map anyway (commands come in UR order).
        self._ur_to_model = np.array([UR_JOINT_NAMES.index(n) for n in kin.joint_names])
        self._model_to_ur = np.argsort(self._ur_to_model)
        q0 = np.asarray(p["initial_positions"], dtype=float)
        if q0.shape != (6,):
            raise ValueError(f"initial_positions needs 6 values (UR joint order), got {list(q0)}")
        self._q_rad = kin.clamp_to_limits(q0[self._ur_to_model])
        self._cmd_rad_s = np.zeros(6)  # last accepted command, model order
        self._qdot_rad_s = np.zeros(6)  # applied this step
        self._gripper_rad = float(p["gripper_initial_position_rad"])
        self._gripper_target_rad = self._gripper_rad
        self._gripper_vel_rad_s = 0.0
        self._pushes: list[Push] = parse_pushes(p["pushes"])

        self.sim_time_s = 0.0
        self._last_cmd_time_s: float | None = None
        self._watchdog_stopped = False
        self.commands_received = 0
        self.rejected_commands = 0
        self.gripper_close_commands = 0
        self.gripper_commands = 0
        self.speed_violations = 0
        self.max_commanded_speed_rad_s = 0.0  # max |q̇_i| in the accepted commands
        self.max_applied_speed_rad_s = 0.0  # max |q̇_i| actually integrated (after the speed clamp)
        self.limit_hits = 0
        self.pushes_applied: list[Push] = []
        self._push_rate_rad_s = np.zeros(6)  # the push in progress, model order
        self._push_until_s = -1.0

        self.inactive_commands = 0
        self._q_target_rad: np.ndarray | None = None  # position controller: the last accepted target, model order
        self._js_pub = self.create_publisher(JointState, io.JOINT_STATES_TOPIC, 10)
        self.create_subscription(Float64MultiArray, io.VELOCITY_COMMAND_TOPIC,
                                 lambda m: self._on_command(m, "forward_velocity_controller"), command_qos())
        self.create_subscription(Float64MultiArray, io.POSITION_COMMAND_TOPIC,
                                 lambda m: self._on_command(m, "forward_position_controller"), command_qos())
        self.create_subscription(Float64MultiArray, io.GRIPPER_COMMAND_TOPIC, self._on_gripper, command_qos())
        self._period_s = 1.0 / p["rate_hz"]
        self._last_wall_s: float | None = None
        self._timer = control_timer(self, self._period_s, self._on_timer)
        p_tcp, _ = kin.fk(self._q_rad)
        self.get_logger().info(
            f"UR5e sim at {p['rate_hz']:g} Hz, q0 = {np.round(self.q_rad, 3).tolist()} rad, "
            f"TCP at {np.round(p_tcp, 3).tolist()} m, {len(self._pushes)} pushes scheduled"
        )

    # ------------------------------------------------------------------ parameters

    @staticmethod
    def _validate(values: dict[str, Any]) -> str | None:
        if len(values["initial_positions"]) != 6:
            return f"initial_positions needs 6 values, got {len(values['initial_positions'])}"
        if len(values["tcp_offset_xyz"]) != 3:
            return "tcp_offset_xyz needs 3 values"
        try:
            parse_pushes(values["pushes"])
        except ValueError as exc:
            return str(exc)
        return None

    def _on_params_changed(self, changed: set[str]) -> None:
        p = self.params.values
        if "pushes" in changed:
            self._pushes = [x for x in parse_pushes(p["pushes"]) if x.t_s >= self.sim_time_s]
        if "rate_hz" in changed:
            self.destroy_timer(self._timer)
            self._period_s = 1.0 / p["rate_hz"]
            self._timer = control_timer(self, self._period_s, self._on_timer)

    # ------------------------------------------------------------------ inputs

    def _on_command(self, msg: Float64MultiArray, controller: str = "forward_velocity_controller") -> None:
        if controller != self.params.values["active_controller"]:
            self.inactive_commands += 1
            self.get_logger().warning(f"{controller} is not active: command ignored ({self.inactive_commands} so far)",
                                      throttle_duration_sec=THROTTLE_S)
            return
        cmd = np.asarray(msg.data, dtype=float)
        if controller == "forward_position_controller":
            if cmd.shape == (6,) and np.isfinite(cmd).all():
                self.commands_received += 1
                self._q_target_rad = cmd[self._ur_to_model]
            else:
                self.rejected_commands += 1
            return
        if cmd.shape != (6,) or not np.isfinite(cmd).all():
            self.rejected_commands += 1
            self.get_logger().warning(
                f"velocity command ignored ({self.rejected_commands} so far): need 6 finite values, got "
                f"{list(msg.data)}; keeping {self.command_rad_s.tolist()}",
                throttle_duration_sec=THROTTLE_S,
            )
            return
        self.commands_received += 1
        limit = self.params.values["joint_speed_limit_rad_s"]
        peak = float(np.max(np.abs(cmd)))
        self.max_commanded_speed_rad_s = max(self.max_commanded_speed_rad_s, peak)
        if peak > limit + 1e-9:
            self.speed_violations += 1
            self.get_logger().warning(
                f"commanded {peak:.3f} rad/s > limit {limit:.3f} rad/s ({self.speed_violations} times)",
                throttle_duration_sec=THROTTLE_S,
            )
        self._cmd_rad_s = cmd[self._ur_to_model]
        self._last_cmd_time_s = self.sim_time_s
        self._watchdog_stopped = False

    def _on_gripper(self, msg: Float64MultiArray) -> None:
        if len(msg.data) != 1 or not math.isfinite(msg.data[0]):
            self.get_logger().warning(f"gripper command ignored: need 1 finite value, got {list(msg.data)}",
                                      throttle_duration_sec=THROTTLE_S)
            return
        self.gripper_commands += 1
        was_closed = is_close_command([self._gripper_target_rad], ROBOTIQ_2F85_CLOSED_RAD)
        if is_close_command(msg.data, ROBOTIQ_2F85_CLOSED_RAD) and not was_closed:
            self.gripper_close_commands += 1  # a close, not a re-sent close (controllers re-send the last command)
        self._gripper_target_rad = float(np.clip(msg.data[0], *GRIPPER_RANGE_RAD))

    # ------------------------------------------------------------------ simulation

    def schedule_push(
        self, t_s: float, joint_rad: np.ndarray | None = None, tcp_m: np.ndarray | None = None
    ) -> None:
        """Schedule a push at sim time ``t_s`` (s): a joint displacement (6, rad, UR order) or a TCP
        translation (3, m, base frame). A time already past applies at the next step."""
        push = Push(
            float(t_s),
            None if joint_rad is None else tuple(float(v) for v in joint_rad),
            None if tcp_m is None else tuple(float(v) for v in tcp_m),
        )
        self._pushes = sorted([*self._pushes, push], key=lambda x: x.t_s)

    def step(self, dt_s: float) -> None:
        """Advance the simulation by ``dt_s`` (s) and publish ``/joint_states``."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            return
        p = self.params.values
        self.sim_time_s += dt_s
        watchdog_s = p["command_watchdog_s"]
        if (watchdog_s > 0.0 and not self._watchdog_stopped and self._last_cmd_time_s is not None
                and self.sim_time_s - self._last_cmd_time_s > watchdog_s):
            self._cmd_rad_s = np.zeros(6)
            self._watchdog_stopped = True
            self.get_logger().warning(f"no velocity command for {watchdog_s:g} s: watchdog stops the arm")

        limit = p["joint_speed_limit_rad_s"]
        kin = self.kinematics
        if p["protective_stop"]:
            qdot = np.zeros(6)
        elif p["active_controller"] == "forward_position_controller":
            target = self._q_rad if self._q_target_rad is None else self._q_target_rad
            qdot = np.clip((target - self._q_rad) / dt_s, -limit, limit)
        else:
            qdot = np.clip(self._cmd_rad_s, -limit, limit)
        if self.sim_time_s <= self._push_until_s + 1e-12:
            qdot = qdot + self._push_rate_rad_s
        q_free = self._q_rad + qdot * dt_s
        q_new = kin.clamp_to_limits(q_free)
        if np.any(q_new != q_free):
            self.limit_hits += 1
        self._qdot_rad_s = (q_new - self._q_rad) / dt_s
        self._q_rad = q_new
        self.max_applied_speed_rad_s = max(self.max_applied_speed_rad_s, float(np.max(np.abs(self._qdot_rad_s))))

        while self._pushes and self._pushes[0].t_s <= self.sim_time_s:
            self._apply_push(self._pushes.pop(0))

        err = self._gripper_target_rad - self._gripper_rad
        move = float(np.clip(err, -p["gripper_speed_rad_s"] * dt_s, p["gripper_speed_rad_s"] * dt_s))
        self._gripper_rad += move
        self._gripper_vel_rad_s = move / dt_s
        self._publish_joint_states()

    def _apply_push(self, push: Push) -> None:
        kin = self.kinematics
        if push.joint_rad is not None:
            dq = np.asarray(push.joint_rad)[self._ur_to_model]
        else:
            dq = tcp_translation_to_joints(kin, self._q_rad, np.asarray(push.tcp_m))
        # Over PUSH_DURATION_S, or longer where the TCP offset needs large joint motion (near a singularity):
        # a person cannot swing a joint faster than the arm itself can move it.
        duration_s = max(PUSH_DURATION_S, float(np.abs(dq).max()) / PUSH_MAX_JOINT_SPEED_RAD_S)
        self._push_rate_rad_s = dq / duration_s
        self._push_until_s = self.sim_time_s + duration_s
        self.pushes_applied.append(push)
        self.get_logger().info(f"push at {self.sim_time_s:.3f} s over {duration_s:.2f} s: {push}")

    def _on_timer(self) -> None:
        now_s = time.monotonic()
        # Real time: integrate the wall time since the last tick (bounded after a stall).
        dt_s = self._period_s if self._last_wall_s is None else min(now_s - self._last_wall_s,
                                                                     5.0 * self._period_s)
        self._last_wall_s = now_s
        self.step(dt_s)

    def _publish_joint_states(self) -> None:
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = [*UR_JOINT_NAMES, GRIPPER_JOINT]
        msg.position = [*self.q_rad.tolist(), self._gripper_rad]
        msg.velocity = [*self.qdot_rad_s.tolist(), self._gripper_vel_rad_s]
        self._js_pub.publish(msg)

    # ------------------------------------------------------------------ accessors (UR joint order)

    @property
    def q_rad(self) -> np.ndarray:
        """Current joint positions (6,), rad, UR order."""
        return self._q_rad[self._model_to_ur].copy()

    @property
    def qdot_rad_s(self) -> np.ndarray:
        """Joint velocities applied in the last step (6,), rad/s, UR order."""
        return self._qdot_rad_s[self._model_to_ur].copy()

    @property
    def command_rad_s(self) -> np.ndarray:
        """The persisting commanded velocities (6,), rad/s, UR order."""
        return self._cmd_rad_s[self._model_to_ur].copy()

    @property
    def max_joint_speed_rad_s(self) -> float:
        """The highest joint speed seen in the commands (rad/s): what a real arm would have been asked
        for (it would fault above its limit; this sim clamps and counts ``speed_violations``)."""
        return self.max_commanded_speed_rad_s

    @property
    def gripper_position_rad(self) -> float:
        return self._gripper_rad

    @property
    def gripper_target_rad(self) -> float:
        return self._gripper_target_rad

    @property
    def pending_pushes(self) -> list[Push]:
        return list(self._pushes)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose in the base frame: position (3,) m, quaternion [w, x, y, z]."""
        return self.kinematics.fk(self._q_rad)

    def set_positions(self, q_ur_rad: np.ndarray) -> None:
        """Teleport the arm (6, rad, UR order; clipped to the limits)."""
        q = np.asarray(q_ur_rad, dtype=float)
        if q.shape != (6,) or not np.isfinite(q).all():
            raise ValueError(f"need 6 finite joint positions, got {q}")
        self._q_rad = self.kinematics.clamp_to_limits(q[self._ur_to_model])


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(lambda: Ur5eSim(), args)


if __name__ == "__main__":
    sys.exit(main())
