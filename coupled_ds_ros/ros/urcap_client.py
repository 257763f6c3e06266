"""The Robotiq URCap's text command server (TCP port 63352 on the UR controller): a blocking client.

Transport, not a decision: it owns a TCP connection, blocks on it and reads the wall clock, so it sits
with the other ways out of the process (:mod:`coupled_ds_ros.ros.gripper_action`, the DDS nodes), not in
``control/`` (decisions, the time passed in). It needs no rclpy: it runs and is tested without DDS,
against :class:`~coupled_ds_ros.sim.fake_urcap.FakeUrcap`. A
:class:`~coupled_ds_ros.control.gripper.GripperBackend` with ``blocking`` set:
:class:`~coupled_ds_ros.control.gripper.AsyncGripper` runs it on its worker thread.
"""

from __future__ import annotations

import math
import re
import socket
import time
from collections.abc import Callable

from coupled_ds_ros.control.gripper import GripperResult

#: The Robotiq URCap's text command server on the UR controller.
ROBOTIQ_URCAP_PORT = 63352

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
