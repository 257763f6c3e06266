"""When to close the gripper, and how: a convergence monitor and the gripper backends.

No ROS here: the topic backend takes a publisher *callable* (the node wraps the values in a
``std_msgs/Float64MultiArray``). Poses are in one frame (the arm base), positions in m, quaternions
scalar-first ``[w, x, y, z]``, times in s from any monotonic clock.

Backends never raise into the control loop: every command returns a :class:`GripperResult` (``ok``,
the reason, and after a close whether an object is between the fingers), and :class:`AsyncGripper` runs
the blocking ones (the URCap socket, the GripperCommand action) on a worker thread so a 500 Hz loop
never waits. The action backend needs rclpy and lives in :mod:`coupled_ds_ros.ros.gripper_action`.
"""

from __future__ import annotations

import math
import re
import socket
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from coupled_ds_ros.core import quaternion as quat

#: Robotiq 2F-85 finger joint (``robotiq_85_left_knuckle_joint``) fully closed / open, rad.
ROBOTIQ_2F85_CLOSED_RAD = 0.7929
ROBOTIQ_2F85_OPEN_RAD = 0.0
#: The Robotiq URCap's text command server on the UR controller.
ROBOTIQ_URCAP_PORT = 63352


# ----------------------------------------------------------------------------------- monitor


class ConvergenceMonitor:
    """Says "close now" exactly once, after the pose error stayed within tolerance for a dwell time.

    ``within`` means ``‖p − p_target‖ ≤ position_tolerance_m`` **and** the rotation distance
    ``2 arccos|⟨q, q_target⟩| ≤ orientation_tolerance_rad``. Leaving tolerance (or a non-finite error,
    or time going backwards) restarts the dwell. After it fired it stays silent until :meth:`rearm`.

    Args:
        position_tolerance_m: position tolerance, m (> 0).
        orientation_tolerance_rad: orientation tolerance, rad (full angle, > 0).
        dwell_s: how long the error must hold within tolerance, s (≥ 0).
    """

    def __init__(self, position_tolerance_m: float, orientation_tolerance_rad: float, dwell_s: float) -> None:
        for name, v in (("position_tolerance_m", position_tolerance_m),
                        ("orientation_tolerance_rad", orientation_tolerance_rad), ("dwell_s", dwell_s)):
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"{name} must be finite and ≥ 0, got {v}")
        self.position_tolerance_m = float(position_tolerance_m)
        self.orientation_tolerance_rad = float(orientation_tolerance_rad)
        self.dwell_s = float(dwell_s)
        self.fired = False
        self._since_s: float | None = None  # when the current run within tolerance began
        self._last_t_s: float | None = None
        self.position_error_m = math.inf
        self.orientation_error_rad = math.inf

    @property
    def within(self) -> bool:
        """Within tolerance at the last update (the dwell is running)."""
        return self._since_s is not None

    def dwell_elapsed_s(self, t_s: float) -> float:
        """Time spent within tolerance so far, s (0 when outside)."""
        return 0.0 if self._since_s is None else max(0.0, t_s - self._since_s)

    def update_pose(
        self,
        t_s: float,
        p_m: np.ndarray,
        q_wxyz: np.ndarray,
        p_target_m: np.ndarray,
        q_target_wxyz: np.ndarray,
    ) -> bool:
        """Feed the end-effector and grasp poses at time ``t_s``; True exactly once (close now)."""
        pos_err = float(np.linalg.norm(np.asarray(p_m, dtype=float) - np.asarray(p_target_m, dtype=float)))
        ori_err = float(quat.distance(q_wxyz, q_target_wxyz))
        return self.update_errors(t_s, pos_err, ori_err)

    def update_errors(self, t_s: float, position_error_m: float, orientation_error_rad: float) -> bool:
        """Feed errors (m, rad) at time ``t_s`` (s); True exactly once (close now)."""
        self.position_error_m, self.orientation_error_rad = position_error_m, orientation_error_rad
        if self._last_t_s is not None and t_s < self._last_t_s:
            self._since_s = None  # clock jumped back: start over
        self._last_t_s = t_s
        inside = (
            math.isfinite(t_s)
            and position_error_m <= self.position_tolerance_m  # NaN compares False → outside
            and orientation_error_rad <= self.orientation_tolerance_rad
        )
        if not inside:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = t_s
        if self.fired or t_s - self._since_s < self.dwell_s:
            return False
        self.fired = True
        return True

    def outside(self) -> None:
        """Mark the pose as not within tolerance (e.g. no valid target): restarts the dwell."""
        self._since_s = None

    def rearm(self) -> None:
        """Allow one more close; the dwell starts over."""
        self.fired = False
        self._since_s = None


# ---------------------------------------------------------------------------------- backends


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


# Robotiq ``ObjectStatus`` (gOBJ) values, as sdurobotics ur_rtde ``doc/_static/robotiq_gripper.py`` names them.
OBJ_MOVING, OBJ_STOPPED_OPENING, OBJ_STOPPED_CLOSING, OBJ_AT_POSITION = 0, 1, 2, 3
_STA_ACTIVE = 3
_ALREADY_ACTIVE = GripperResult(True, "already active (STA 3)")


class RobotiqSocketGripper:
    """The Robotiq URCap text server (TCP port 63352 on the UR controller), spoken byte for byte.

    Follows the reference client, SDU Robotics ``ur_rtde`` ``doc/_static/robotiq_gripper.py`` (2019, also
    vendored by FZI ``robotiq_2f_urcap_adapter``) and the URCap's own URScript (``rq_set_var``,
    ``rq_activate_and_wait``, ``rq_move_and_wait``):

    - one **persistent** connection (reopened after an error);
    - every ``SET …`` is answered by exactly the three bytes ``ack`` (no newline: read 3 bytes, like
      ``socket_read_byte_list(3)``); ``GET X`` by ``X n`` plus a newline (a reply without the newline is
      accepted after ``_GET_GRACE_S`` of silence, so a server that omits it cannot hang the client);
    - activation (:meth:`activate`, or the first command when ``auto_activate``): ``GET STA``; unless 3,
      reset (``SET ACT 0``, ``SET ATR 0``, poll ``GET ACT`` / ``GET STA`` until 0), ``SET ACT 1``, poll
      until ACT 1 and STA 3. On a real 2F-85 activation moves the fingers through their stroke: call
      :meth:`activate` at start-up, not around the bottle;
    - a move is one line ``SET POS p SPE s FOR f GTO 1``; then ``GET PRE`` until it echoes ``p`` (until
      then OBJ still holds the previous motion's outcome), then ``GET OBJ`` until it is not 0 (moving);
    - OBJ 2 after a close = object detected (``object_detected=True``); OBJ 3 = reached the position with
      nothing in the fingers (``ok=True, object_detected=False``: a missed grasp). OBJ 1 (stopped while
      opening) after an open = blocked, failed.

    Refused connections, timeouts, unexpected replies and activation failures give a failed
    :class:`GripperResult` with the reason; nothing raises.

    Args:
        host: the robot controller's address.
        port: the URCap server port (63352).
        timeout_s: connect and per-reply timeout, s.
        activation_timeout_s: how long activation may take, s (a 2F-85 needs a few seconds).
        motion_timeout_s: how long a move may take until OBJ is not 0, s.
        speed: SPE register, 0 (20 mm/s) … 255 (150 mm/s).
        force: FOR register, 0 … 255 (2F-85: 20 … 235 N).
        closed_position: POS for close, 0 … 255 (255 = fully closed).
        open_position: POS for open, 0 … 255 (0 = fully open).
        auto_activate: activate on the first command when the gripper is not active (else: fail).
        poll_interval_s: pause between ``GET`` polls, s.
        clock: monotonic time, s (tests may pass a fake one together with ``sleep``).
        sleep: pause function, s.
    """

    name = "socket"
    blocking = True
    _GET_GRACE_S = 0.05

    def __init__(
        self,
        host: str,
        port: int = ROBOTIQ_URCAP_PORT,
        timeout_s: float = 2.0,
        activation_timeout_s: float = 10.0,
        motion_timeout_s: float = 10.0,
        speed: int = 255,
        force: int = 150,
        closed_position: int = 255,
        open_position: int = 0,
        auto_activate: bool = True,
        poll_interval_s: float = 0.01,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        for label, value in (("speed", speed), ("force", force), ("closed_position", closed_position),
                             ("open_position", open_position)):
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise ValueError(f"{label} must be an integer 0…255, got {value!r}")
        for label, seconds in (("timeout_s", timeout_s), ("activation_timeout_s", activation_timeout_s),
                               ("motion_timeout_s", motion_timeout_s), ("poll_interval_s", poll_interval_s)):
            if not math.isfinite(seconds) or seconds <= 0.0:
                raise ValueError(f"{label} must be finite and > 0, got {seconds}")
        self.host, self.port = host, int(port)
        self.timeout_s, self.activation_timeout_s = float(timeout_s), float(activation_timeout_s)
        self.motion_timeout_s, self.poll_interval_s = float(motion_timeout_s), float(poll_interval_s)
        self.speed, self.force = speed, force
        self.closed_position, self.open_position = closed_position, open_position
        self.auto_activate = bool(auto_activate)
        self._clock, self._sleep = clock, sleep
        self._sock: socket.socket | None = None
        self._buf = b""

    @property
    def where(self) -> str:
        return f"Robotiq URCap at {self.host}:{self.port}"

    # -- commands ---------------------------------------------------------------------------

    def activate(self) -> GripperResult:
        """Activate the gripper unless it is active already (the fingers move on a real 2F-85)."""
        return self._run("activate", lambda: self._ensure_active(force_allowed=True) or _ALREADY_ACTIVE)

    def close(self) -> GripperResult:
        return self._run("close", lambda: self._move(self.closed_position, closing=True))

    def open(self) -> GripperResult:
        return self._run("open", lambda: self._move(self.open_position, closing=False))

    def disconnect(self) -> None:
        """Close the connection (the next command reconnects)."""
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
        self._sock, self._buf = None, b""

    # -- steps ------------------------------------------------------------------------------

    def _run(self, what: str, step: Callable[[], GripperResult]) -> GripperResult:
        try:
            result = step()
        except ConnectionRefusedError:
            self.disconnect()
            return GripperResult(False, f"gripper {what}: connection refused by {self.where} (URCap not running?)")
        except TimeoutError as exc:
            self.disconnect()
            detail = f" ({exc})" if str(exc) and str(exc) != "timed out" else ""
            return GripperResult(False, f"gripper {what}: no answer from {self.where} within "
                                        f"{self.timeout_s:g} s{detail}")
        except _ProtocolError as exc:
            self.disconnect()
            return GripperResult(False, f"gripper {what}: {self.where}: {exc}")
        except OSError as exc:
            self.disconnect()
            return GripperResult(False, f"gripper {what}: {self.where}: {exc}")
        return GripperResult(result.ok, f"gripper {what}: {result.message}", result.object_detected)

    def _ensure_active(self, force_allowed: bool) -> GripperResult | None:
        """Activate the gripper if it is not active: the activation's result, or None (already active)."""
        sta = self._get("STA")
        if sta == _STA_ACTIVE:
            return None
        if not (force_allowed or self.auto_activate):
            raise _ProtocolError(f"gripper not active (STA {sta}) and auto_activate is off")
        t0 = self._clock()
        self._set(("ACT", 0))  # rq_reset: clear faults first
        self._set(("ATR", 0))
        self._poll_until(lambda: self._get("ACT") == 0 and self._get("STA") == 0, self.activation_timeout_s,
                         "reset (ACT 0, STA 0)")
        self._set(("ACT", 1))
        self._poll_until(lambda: self._get("ACT") == 1 and self._get("STA") == _STA_ACTIVE,
                         self.activation_timeout_s, "activation (STA 3)")
        return GripperResult(True, f"activated in {self._clock() - t0:.2f} s (STA 3)")

    def _move(self, position: int, closing: bool) -> GripperResult:
        activation = self._ensure_active(force_allowed=False)
        prefix = "" if activation is None else activation.message + "; "
        self._set(("POS", position), ("SPE", self.speed), ("FOR", self.force), ("GTO", 1))
        self._poll_until(lambda: self._get("PRE") == position, self.motion_timeout_s,
                         f"the request echo (PRE {position})")
        obj = [OBJ_MOVING]

        def stopped() -> bool:
            obj[0] = self._get("OBJ")
            return obj[0] != OBJ_MOVING

        self._poll_until(stopped, self.motion_timeout_s, "the end of the motion (OBJ ≠ 0)")
        at = self._get("POS")
        detail = f"POS {at}/255 (requested {position}, SPE {self.speed}, FOR {self.force})"
        if closing and obj[0] == OBJ_STOPPED_CLOSING:
            return GripperResult(True, f"{prefix}object detected (OBJ 2) at {detail}", True)
        if closing and obj[0] == OBJ_AT_POSITION:
            return GripperResult(True, f"{prefix}closed on nothing (OBJ 3) at {detail}: missed grasp", False)
        if not closing and obj[0] == OBJ_AT_POSITION:
            return GripperResult(True, f"{prefix}opened (OBJ 3) at {detail}", False)
        if not closing and obj[0] == OBJ_STOPPED_OPENING:
            return GripperResult(False, f"{prefix}opening blocked by a contact (OBJ 1) at {detail}", True)
        raise _ProtocolError(f"unexpected OBJ {obj[0]} after {'a close' if closing else 'an open'} at {detail}")

    def _poll_until(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = self._clock() + timeout_s
        while not done():
            if self._clock() > deadline:
                raise _ProtocolError(f"timed out after {timeout_s:g} s waiting for {what}{self._fault_suffix()}")
            self._sleep(self.poll_interval_s)

    def _fault_suffix(self) -> str:
        try:
            return f" (FLT {self._get('FLT')})"
        except (OSError, _ProtocolError):
            return ""

    # -- wire -------------------------------------------------------------------------------

    def _connection(self) -> socket.socket:
        if self._sock is None:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
            self._sock.settimeout(self.timeout_s)
            self._buf = b""
        return self._sock

    def _set(self, *assignments: tuple[str, int]) -> None:
        command = "SET " + " ".join(f"{name} {value}" for name, value in assignments)
        sock = self._connection()
        if self._buf:
            raise _ProtocolError(f"unexpected bytes {self._buf!r} before {command!r}")
        sock.sendall(command.encode("ascii") + b"\n")
        reply = b""
        while len(reply) < 3:  # exactly three bytes, like the URCap's socket_read_byte_list(3)
            chunk = sock.recv(3 - len(reply))
            if not chunk:
                raise _ProtocolError(f"connection closed by the server after {command!r}")
            reply += chunk
        if reply != b"ack":
            raise _ProtocolError(f"{command!r} answered {reply!r}, expected b'ack'")

    def _get(self, name: str) -> int:
        sock = self._connection()
        if self._buf:
            raise _ProtocolError(f"unexpected bytes {self._buf!r} before 'GET {name}'")
        sock.sendall(f"GET {name}\n".encode("ascii"))
        line = self._read_get_reply(sock, name)
        words = line.split()
        if len(words) != 2 or words[0] != name or not words[1].isdigit():
            raise _ProtocolError(f"'GET {name}' answered {line!r}, expected '{name} <n>'")
        return int(words[1])

    def _read_get_reply(self, sock: socket.socket, name: str) -> str:
        buf = b""
        while b"\n" not in buf:
            complete = bool(re.fullmatch(rb"[A-Z]{3} \d+", buf))
            if complete:  # the whole reply is here: wait briefly for its newline, then take it
                sock.settimeout(self._GET_GRACE_S)
            try:
                chunk = sock.recv(64)
            except TimeoutError:
                if complete:
                    return buf.decode("ascii")
                raise
            finally:
                sock.settimeout(self.timeout_s)
            if not chunk:
                raise _ProtocolError(f"connection closed by the server after 'GET {name}'")
            buf += chunk
            if len(buf) > 256:
                raise _ProtocolError(f"'GET {name}' answered {buf[:40]!r}…: reply too long")
        line, self._buf = buf.split(b"\n", 1)
        return line.decode("ascii", errors="replace")


class _ProtocolError(Exception):
    pass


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


def make_backend(
    kind: str,
    *,
    publish: Callable[[list[float]], None] | None = None,
    host: str = "127.0.0.1",
    port: int = ROBOTIQ_URCAP_PORT,
    timeout_s: float = 2.0,
    closed_position_rad: float = ROBOTIQ_2F85_CLOSED_RAD,
    open_position_rad: float = ROBOTIQ_2F85_OPEN_RAD,
    resend_period_s: float = 0.2,
    **socket_options: Any,
) -> GripperBackend:
    """``kind`` ∈ {topic, socket, none} → a backend (``publish`` is required for ``topic``).

    ``socket_options`` go to :class:`RobotiqSocketGripper` (speed, force, positions, timeouts). The
    ``action`` backend needs a node: :func:`coupled_ds_ros.ros.gripper_backends.make_gripper_backend`.
    """
    if kind == "topic":
        if publish is None:
            raise ValueError("the topic gripper backend needs a publish callable")
        return TopicGripper(publish, closed_position_rad, open_position_rad, resend_period_s)
    if kind == "socket":
        return RobotiqSocketGripper(host, port, timeout_s, **socket_options)
    if kind == "none":
        return NullGripper()
    raise ValueError(f"unknown gripper backend {kind!r} (one of: topic, socket, none)")


def is_close_command(values: Sequence[float], closed_position_rad: float = ROBOTIQ_2F85_CLOSED_RAD) -> bool:
    """Whether a position command (rad) means "closed" (more than half way to ``closed_position_rad``)."""
    return len(values) >= 1 and math.isfinite(values[0]) and values[0] > 0.5 * closed_position_rad
