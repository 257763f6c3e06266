"""Helpers shared by the nodes: message ↔ numpy at the boundary, QoS, declared parameters, status.

This is the only place where ROS message quaternion order (``x, y, z, w``) meets the core's
scalar-first ``[w, x, y, z]``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import Pose, PoseStamped, Twist, TwistStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

# ------------------------------------------------------------------------------------------- QoS


def sensor_qos(depth: int = 10) -> QoSProfile:
    """Best-effort, keep-last: matches best-effort *and* reliable publishers (Vicon bridges use either)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)


def command_qos(depth: int = 10) -> QoSProfile:
    """Reliable, keep-last: what ros2_control's forward command controllers subscribe with."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


# ---------------------------------------------------------------------------------- conversions


def stamp_to_s(stamp: Any) -> float:
    """``builtin_interfaces/Time`` → seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def pose_to_arrays(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """``geometry_msgs/Pose`` → (position (3,) m, quaternion (4,) scalar-first). No validation."""
    p, o = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([o.w, o.x, o.y, o.z])


def fill_pose(pose: Pose, position: np.ndarray, q_wxyz: np.ndarray) -> Pose:
    """Write position (m) and scalar-first quaternion into a ``Pose`` (in place) and return it."""
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (
        float(v) for v in q_wxyz
    )
    return pose


def make_pose_stamped(frame_id: str, stamp: Any, position: np.ndarray, q_wxyz: np.ndarray) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    fill_pose(msg.pose, position, q_wxyz)
    return msg


def twist_to_arrays(twist: Twist) -> tuple[np.ndarray, np.ndarray]:
    """``geometry_msgs/Twist`` → (linear (3,) m/s, angular (3,) rad/s)."""
    lin, ang = twist.linear, twist.angular
    return np.array([lin.x, lin.y, lin.z]), np.array([ang.x, ang.y, ang.z])


def fill_twist(twist: Twist, linear: np.ndarray, angular: np.ndarray) -> Twist:
    twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in linear)
    twist.angular.x, twist.angular.y, twist.angular.z = (float(v) for v in angular)
    return twist


def make_twist_stamped(frame_id: str, stamp: Any, linear: np.ndarray, angular: np.ndarray) -> TwistStamped:
    msg = TwistStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    fill_twist(msg.twist, linear, angular)
    return msg


# ----------------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class ParamSpec:
    """A declared parameter: name, default (its type is the parameter's type), description with unit.

    ``low``/``high`` give an inclusive range (enforced by rclpy through the descriptor), ``choices``
    a set of allowed strings, ``read_only`` a start-up-only parameter.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        d = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        d.type = _param_type(self.default)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high), step=0.0)
                ]
        return d

    def check(self, value: Any) -> str | None:
        """Reason the value is refused, or None. Ranges are checked here too, for array elements."""
        if self.choices and value not in self.choices:
            return f"{self.name}={value!r} is not one of {list(self.choices)}"
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                return f"{self.name} must be finite, got {value!r}"
            if isinstance(v, int | float) and not isinstance(v, bool):
                if self.low is not None and v < self.low:
                    return f"{self.name}={value!r} is below {self.low} {self.unit}".rstrip()
                if self.high is not None and v > self.high:
                    return f"{self.name}={value!r} is above {self.high} {self.unit}".rstrip()
        return None


def _param_type(default: Any) -> int:
    if isinstance(default, bool):
        return ParameterType.PARAMETER_BOOL
    if isinstance(default, int):
        return ParameterType.PARAMETER_INTEGER
    if isinstance(default, float):
        return ParameterType.PARAMETER_DOUBLE
    if isinstance(default, str):
        return ParameterType.PARAMETER_STRING
    if isinstance(default, list | tuple) and default and isinstance(default[0], float):
        return ParameterType.PARAMETER_DOUBLE_ARRAY
    if isinstance(default, list | tuple) and default and isinstance(default[0], str):
        return ParameterType.PARAMETER_STRING_ARRAY
    if isinstance(default, list | tuple) and default and isinstance(default[0], int):
        return ParameterType.PARAMETER_INTEGER_ARRAY
    raise TypeError(f"unsupported parameter default {default!r}")


class DeclaredParams:
    """Declares ``specs`` on ``node``, keeps their current values, refuses bad values with a reason.

    ``validate`` (optional) sees the full candidate set of values and returns a reason or None, for
    checks across parameters. ``on_change`` is called with the names that changed after acceptance.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        validate: Callable[[dict[str, Any]], str | None] | None = None,
        on_change: Callable[[set[str]], None] | None = None,
    ) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._validate = validate
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        for spec in self._specs.values():
            param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
            value = _plain(param.value)
            reason = spec.check(value)
            if reason:
                raise ValueError(f"{node.get_name()}: invalid parameter at start-up: {reason}")
            self.values[spec.name] = value
        if validate is not None:
            reason = validate(dict(self.values))
            if reason:
                raise ValueError(f"{node.get_name()}: invalid parameters at start-up: {reason}")
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _on_set(self, params: list[Any]) -> SetParametersResult:
        candidate = dict(self.values)
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue
            value = _plain(p.value)
            reason = spec.check(value)
            if reason:
                self._node.get_logger().warning(f"parameter refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
            candidate[p.name] = value
        if self._validate is not None:
            reason = self._validate(candidate)
            if reason:
                self._node.get_logger().warning(f"parameter refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Any]) -> None:
        changed = set()
        for p in params:
            if p.name in self._specs:
                self.values[p.name] = _plain(p.value)
                changed.add(p.name)
        if changed and self._on_change is not None:
            self._on_change(changed)


def _plain(value: Any) -> Any:
    """rclpy gives arrays as array.array or numpy; keep plain Python lists."""
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return list(value)


# --------------------------------------------------------------------------------------- status


class State(enum.Enum):
    """The state machine every node reports (SPEC §3)."""

    WAITING_FOR_TARGET = "WAITING_FOR_TARGET"
    TRACKING = "TRACKING"
    CONVERGED = "CONVERGED"
    GRASPING = "GRASPING"
    GRASPED = "GRASPED"
    STALE_INPUT = "STALE_INPUT"
    FAULT = "FAULT"


# ------------------------------------------------------------------------------------ main loop


def spin_until_shutdown(node_factory: Callable[..., Node], args: list[str] | None = None) -> int:
    """Run one node the way every executable here does: clean stop on Ctrl-C *and* SIGTERM.

    rclpy's own signal handler shuts the context down before our code runs, so nothing could be
    published after Ctrl-C. We install our own handlers instead, and call the node's
    ``on_shutdown()`` (if it has one: e.g. publish zero joint velocities) while the context is
    still valid, then destroy the node. Returns the process exit code.
    """
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)

    stopping = False

    def _raise_interrupt(signum: int, frame: Any) -> None:
        nonlocal stopping
        stopping = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise_interrupt)
    signal.signal(signal.SIGINT, _raise_interrupt)
    node = None
    code = 0
    try:
        node = node_factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        # The interrupt can surface inside a pybind11 call as another exception: still a clean stop.
        if not stopping:
            print(f"error: {exc}", flush=True)  # start-up errors: a clear message, not a traceback wall
            code = 1
    finally:
        if node is not None:
            on_shutdown = getattr(node, "on_shutdown", None)
            if on_shutdown is not None:
                try:
                    on_shutdown()
                except Exception as exc:
                    print(f"error during shutdown: {exc}", flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def control_timer(node: Node, period_s: float, callback: Callable[[], None]) -> Any:
    """A timer for a control loop that must keep running whatever ``use_sim_time`` says.

    With ``use_sim_time`` false (always, on a real arm) this is the node's own system-time timer,
    which every executor handles efficiently (rclpy's EventsExecutor spins a core on timers of a
    separate steady clock). With ``use_sim_time`` true and no ``/clock`` publisher a ROS-time timer
    would never fire and the last velocity command would persist, so the loop runs on the steady
    clock instead.
    """
    from rclpy.clock import Clock, ClockType

    if node.get_parameter("use_sim_time").value:
        node.get_logger().warning("use_sim_time is set: the control loop runs on the steady clock anyway")
        return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
    return node.create_timer(period_s, callback)
