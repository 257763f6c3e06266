"""How to command the gripper: the backend interface, the ROS-free backends and the worker that runs them.

No ROS here: the topic backend takes a publisher *callable* (the node wraps the values in a
``std_msgs/Float64MultiArray``). Times in s from any monotonic clock; finger positions in rad.

Backends never raise into the control loop: every command returns a :class:`GripperResult` (``ok``,
the reason, and after a close whether an object is between the fingers), and :class:`AsyncGripper` runs
the blocking ones (the URCap socket, the GripperCommand action) on a worker thread so a 500 Hz loop
never waits. The URCap socket client is :mod:`coupled_ds_ros.ros.urcap_client`; the action backend
needs rclpy and lives in :mod:`coupled_ds_ros.ros.gripper_action`; when to close is
:mod:`coupled_ds_ros.control.convergence`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol

#: Robotiq 2F-85 finger joint (``robotiq_85_left_knuckle_joint``) fully closed / open, rad.
ROBOTIQ_2F85_CLOSED_RAD = 0.7929
ROBOTIQ_2F85_OPEN_RAD = 0.0


@dataclass(frozen=True)
class GripperResult:
    """Outcome of one gripper command.

    ``ok``: the command was carried out (False: refused, timed out, unexpected reply; ``message`` says
    why). ``object_detected``: after a close, True = the fingers stopped on an object (a grasp), False =
    they reached the closed position with nothing between them (a **missed grasp**, although ``ok``),
    None = the backend cannot tell (a topic, no gripper).
    """

    ok: bool
    message: str
    object_detected: bool | None = None


class GripperBackend(Protocol):
    """What the IK node needs from a gripper. Calls may block (use :class:`AsyncGripper`), never raise."""

    name: str
    blocking: bool  # False: returns at once (run inline), True: may wait on I/O (run on a thread)

    def close(self) -> GripperResult: ...

    def open(self) -> GripperResult: ...


class NullGripper:
    """No gripper: commands succeed and do nothing (``gripper_backend: none``)."""

    name = "none"
    blocking = False

    def close(self) -> GripperResult:
        return GripperResult(True, "no gripper configured: close ignored")

    def open(self) -> GripperResult:
        return GripperResult(True, "no gripper configured: open ignored")


class TopicGripper:
    """A ros2_control forward command controller: publishes ``[position_rad]`` (one finger joint).

    ros2_controllers' ``forward_command_controller`` (jazzy, ``src/forward_controllers_base.cpp``)
    subscribes to ``~/commands`` with ``rclcpp::SystemDefaultsQoS()``: reliable, **volatile**. A
    transient-local publisher matches it but a volatile subscriber never receives earlier samples, and
    the controller resets its command on (re)activation. So one message sent before the controller is up
    (or while it restarts) is lost: :meth:`tick` re-sends the last command every ``resend_period_s``
    instead, which reaches a late or restarted controller within one period. It cannot tell whether
    anything was grasped (``object_detected`` None).

    Args:
        publish: called with the command values (a list of one float, rad); may raise, caught here.
        closed_position_rad: the closed command (2F-85: 0.7929 rad).
        open_position_rad: the open command (0.0 rad).
        resend_period_s: re-send period of the last command, s (0: never re-send).
    """

    name = "topic"
    blocking = False

    def __init__(
        self,
        publish: Callable[[list[float]], None],
        closed_position_rad: float = ROBOTIQ_2F85_CLOSED_RAD,
        open_position_rad: float = ROBOTIQ_2F85_OPEN_RAD,
        resend_period_s: float = 0.2,
    ) -> None:
        if not math.isfinite(resend_period_s) or resend_period_s < 0.0:
            raise ValueError(f"resend_period_s must be finite and ≥ 0, got {resend_period_s}")
        self._publish = publish
        self.closed_position_rad = float(closed_position_rad)
        self.open_position_rad = float(open_position_rad)
        self.resend_period_s = float(resend_period_s)
        self.last_command_rad: float | None = None
        self._last_sent_s: float | None = None

    def close(self) -> GripperResult:
        return self._send(self.closed_position_rad, "close")

    def open(self) -> GripperResult:
        return self._send(self.open_position_rad, "open")

    def tick(self, t_s: float) -> bool:
        """Call every control cycle with the time (s, monotonic); re-sends the last command when due."""
        if self.last_command_rad is None or self.resend_period_s <= 0.0 or not math.isfinite(t_s):
            return False
        if self._last_sent_s is None or t_s < self._last_sent_s:  # first tick after a command / clock reset
            self._last_sent_s = t_s
            return False
        if t_s - self._last_sent_s < self.resend_period_s:
            return False
        self._last_sent_s = t_s
        try:
            self._publish([self.last_command_rad])
        except Exception:  # reported by the next close/open; a re-send must not break the loop
            return False
        return True

    def _send(self, position_rad: float, what: str) -> GripperResult:
        self.last_command_rad, self._last_sent_s = position_rad, None
        try:
            self._publish([position_rad])
        except Exception as exc:  # a destroyed publisher, a shut-down context
            return GripperResult(False, f"gripper {what}: publishing failed: {exc}")
        return GripperResult(True, f"gripper {what}: commanded {position_rad:.4f} rad")


# ------------------------------------------------------------------------------------- async


class AsyncGripper:
    """Runs a backend's (possibly blocking) commands on one worker thread; poll for the result.

    ``request_close()`` / ``request_open()`` / ``request_activate()`` return at once (a non-blocking
    backend runs inline, so its result is ready immediately); :meth:`poll` gives the
    :class:`GripperResult` of the last request once it is done (then None again), so a control loop
    can keep publishing while a socket command is in flight. A backend that raises anyway becomes a
    failed result. :meth:`tick` (every cycle, with the time) lets a backend re-send its last command.
    """

    def __init__(self, backend: GripperBackend) -> None:
        self.backend = backend
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"gripper-{backend.name}")
        self._pending: Future[GripperResult] | None = None

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def request_close(self) -> None:
        self._submit(self.backend.close)

    def request_open(self) -> None:
        self._submit(self.backend.open)

    def request_activate(self) -> None:
        """Activate now (start-up) if the backend needs it; else an immediate ok result."""
        activate = getattr(self.backend, "activate", None)
        if activate is None:
            self._submit(lambda: GripperResult(True, f"gripper {self.backend.name}: nothing to activate"),
                         inline=True)
        else:
            self._submit(activate)

    def tick(self, t_s: float) -> None:
        """Every control cycle, time in s (monotonic): the topic backend re-sends its last command."""
        tick = getattr(self.backend, "tick", None)
        if tick is not None and not self.busy:
            tick(t_s)

    def poll(self) -> GripperResult | None:
        """The finished request's result (once), or None while running / when idle."""
        fut = self._pending
        if fut is None or not fut.done():
            return None
        self._pending = None
        exc = fut.exception()
        if exc is not None:
            return GripperResult(False, f"gripper {self.backend.name}: {type(exc).__name__}: {exc}")
        return fut.result()

    def wait(self, timeout_s: float) -> GripperResult | None:
        """Block up to ``timeout_s`` for the pending request (tests, shutdown)."""
        fut = self._pending
        if fut is None:
            return None
        try:
            fut.exception(timeout=timeout_s)
        except TimeoutError:
            return None
        return self.poll()

    def shutdown(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        disconnect = getattr(self.backend, "disconnect", None)
        if disconnect is not None and self._pending is None:
            disconnect()

    def _submit(self, fn: Callable[[], GripperResult], inline: bool = False) -> None:
        if getattr(self.backend, "blocking", True) and not inline:
            self._pending = self._pool.submit(fn)
            return
        fut: Future[GripperResult] = Future()  # non-blocking backend: run now, on the caller's thread
        try:
            fut.set_result(fn())
        except Exception as exc:
            fut.set_exception(exc)
        self._pending = fut


def is_close_command(values: Sequence[float], closed_position_rad: float = ROBOTIQ_2F85_CLOSED_RAD) -> bool:
    """Whether a position command (rad) means "closed" (more than half way to ``closed_position_rad``)."""
    return len(values) >= 1 and math.isfinite(values[0]) and values[0] > 0.5 * closed_position_rad
