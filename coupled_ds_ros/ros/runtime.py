"""How every executable runs a node, and the start-up checks the control nodes share.

- :func:`spin_until_shutdown`: one node per process; one clean stop on Ctrl-C / SIGTERM however many
  signals arrive (a terminal's Ctrl-C reaches every process of ``ros2 launch``, then launch sends its own);
  ``stop_for_exit()`` (zeros) while the context is still valid; exit 0.
- :func:`control_timer`: the timer of a control loop.
- :func:`check_compiled_tick`: the DS tick measured at start-up; a loud warning without numba, a refusal
  when the configured rate cannot be held.
- :func:`sim_time_refusal`: ``use_sim_time`` is refused at start-up with the reason (no silent stall).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:  # rclpy is imported where it is used: warm_compiled_kernels runs at install time without it
    from rclpy.node import Node

# A tick may take at most this share of the control period (the rest: messages, IK, the executor).
TICK_BUDGET_FRACTION = 0.5
# Longest wait for DDS teardown after the stop ramp is out (see spin_until_shutdown). Below launch's
# sigterm_timeout (5 s from its SIGINT): spin exit (≤ 0.1 s) + the stop ramp (≤ max_stop_time_s, 0.3 s by
# default) + this stays under it, so a slow teardown never shows as launch escalating to SIGTERM.
TEARDOWN_TIMEOUT_S = 3.0


class _Logger(Protocol):
    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...


def _help_requested(argv: Sequence[str]) -> bool:
    """``-h``/``--help`` among the program's own arguments (not inside ``--ros-args … --``)."""
    inside_ros_args = False
    for arg in argv[1:]:
        if arg == "--ros-args":
            inside_ros_args = True
        elif arg == "--" and inside_ros_args:
            inside_ros_args = False
        elif arg in ("-h", "--help") and not inside_ros_args:
            return True
    return False


def _print_help(node_factory: Callable[..., Node], argv: Sequence[str]) -> None:
    module = sys.modules.get(getattr(node_factory, "__module__", ""), None)
    exe = os.path.basename(argv[0]) if argv else "node"
    print(f"usage: {exe} [-h] [--ros-args -p NAME:=VALUE | --params-file FILE | -r FROM:=TO ...]\n")
    print((getattr(module, "__doc__", None) or "").strip())
    print(f"\nParameters: `ros2 param describe /{exe.replace('-', '_')} <name>` on the running node; "
          "config/<node>.yaml in the package share directory holds every default.")  # fmt: skip


def _is_user_error(exc: BaseException) -> bool:
    """Errors a user causes (bad parameters, files, arguments): one line, no traceback."""
    from rclpy.exceptions import ParameterException

    try:
        from rclpy._rclpy_pybind11 import RCLError
    except ImportError:  # pragma: no cover - rclpy without pybind11 module
        RCLError = RuntimeError
    return isinstance(exc, ValueError | OSError | LookupError | ParameterException | RCLError)


def spin_until_shutdown(node_factory: Callable[..., Node], args: list[str] | None = None) -> int:
    """Run one node the way every executable here does; returns the process exit code.

    rclpy's own signal handler shuts the context down before our code runs, so nothing could be
    published after Ctrl-C. Ours stops the spin instead: while the node is being built, the first
    SIGINT/SIGTERM interrupts the start-up; once it spins, a signal only sets a flag that ends the
    spin loop (at most ``0.1 s`` later). Every further signal only sets the flag again, so a second
    Ctrl-C — or launch's own SIGINT right after the terminal's — cannot interrupt ``stop_for_exit()``
    (zeros) or ``destroy_node()``. A clean stop exits 0.

    Start-up errors a user causes (bad parameters, missing files) print one line ``error: …`` and
    exit 1; anything else that escapes (a bug) prints its traceback to stderr and exits 1. Either way
    the node's ``stop_for_exit()`` runs if the node was built.
    """
    import signal

    import rclpy
    from rclpy.executors import Executor, ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from coupled_ds_ros.ros.realtime import make_executor, prepare_process_from_env, spin_timeout_s
    from coupled_ds_ros.ros.transport import apply_loop_transport

    argv = list(args) if args is not None else list(sys.argv)
    if _help_requested(argv):
        _print_help(node_factory, argv)
        return 0

    stopping = False
    spinning = False

    def _on_signal(signum: int, frame: Any) -> None:
        nonlocal stopping
        first = not stopping
        stopping = True
        if first and not spinning:
            raise KeyboardInterrupt  # still starting up: nothing to stop cleanly yet

    node: Node | None = None
    executor: Executor | None = None
    code = 0
    try:
        try:
            transport = apply_loop_transport()  # before the first participant: Fast DDS reads it then
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            # After rclpy.init, which puts back the default handlers.
            signal.signal(signal.SIGTERM, _on_signal)
            signal.signal(signal.SIGINT, _on_signal)
            node = node_factory()
            node.get_logger().info(transport)
            spinning = True  # the node exists: from now on a signal only sets the flag
            prepare_process_from_env(node.get_logger())  # gc.freeze, optional SCHED_FIFO / CPU affinity
            executor = make_executor()  # EventsExecutor where rclpy has it: it holds the loop rates here
        except KeyboardInterrupt:
            return 0
        except Exception as exc:
            print(f"error: {exc}", file=sys.stderr, flush=True)
            if not _is_user_error(exc):
                traceback.print_exc()
            return 1
        executor.add_node(node)
        timeout_s = spin_timeout_s(executor)
        if stopping:  # a signal arrived while the node was being built
            return 0
        try:
            while not stopping and rclpy.ok():
                executor.spin_once(timeout_sec=timeout_s)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:
            print(f"error: {type(exc).__name__}: {exc} (stopping {node.get_name()})", file=sys.stderr, flush=True)
            traceback.print_exc()
            code = 1
    finally:
        # Stopping now: further signals are ignored (rclpy's shutdown would put back handlers that raise).
        _ignore_stop_signals()
        if node is not None:
            stop_for_exit = getattr(node, "stop_for_exit", None)
            if stop_for_exit is not None and rclpy.ok():
                try:
                    stop_for_exit()
                except Exception as exc:
                    print(f"error during shutdown: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                    traceback.print_exc()
                    code = 1
        # The zeros are out. Fast DDS 2.14 can deadlock destroying a participant while another one leaves
        # (DomainParticipant::set_listener spins on a discovery callback, with the GIL held), as when every
        # process of a launch stops at once: after TEARDOWN_TIMEOUT_S the process exits with its code anyway.
        sys.stdout.flush()
        sys.stderr.flush()
        watchdog = _HardExitTimer(TEARDOWN_TIMEOUT_S, code)
        if node is not None:
            if executor is not None:
                executor.remove_node(node)
                executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        rclpy.try_shutdown()
        watchdog.cancel()
        _ignore_stop_signals()
    return code


class _HardExitTimer:
    """``_exit(code)`` after ``timeout_s`` unless cancelled, without needing the GIL.

    A Python thread cannot run while a C++ call holds the GIL, so the exit runs on a POSIX timer's own
    thread (``timer_create`` with ``SIGEV_THREAD`` calling libc's ``_exit`` with ``code``). Where that is
    not available, faulthandler's C watchdog exits with status 1 instead.
    """

    class _SigEvent(ctypes.Structure):
        _fields_ = [  # struct sigevent (64 bytes) with the SIGEV_THREAD members of its union
            ("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int), ("sigev_notify", ctypes.c_int),
            ("function", ctypes.c_void_p), ("attribute", ctypes.c_void_p), ("_pad", ctypes.c_int * 8),
        ]  # fmt: skip

    class _ITimerSpec(ctypes.Structure):
        _fields_ = [("interval_s", ctypes.c_long), ("interval_ns", ctypes.c_long),
                    ("value_s", ctypes.c_long), ("value_ns", ctypes.c_long)]  # fmt: skip

    def __init__(self, timeout_s: float, code: int) -> None:
        self._timer: ctypes.c_void_p | None = None
        self._faulthandler = False
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            self._libc = libc
            event = self._SigEvent(sigev_value=code, sigev_notify=2,  # SIGEV_THREAD
                                   function=ctypes.cast(libc._exit, ctypes.c_void_p).value)  # fmt: skip
            timer = ctypes.c_void_p()
            if libc.timer_create(1, ctypes.byref(event), ctypes.byref(timer)) != 0:  # CLOCK_MONOTONIC
                raise OSError(ctypes.get_errno(), "timer_create")
            whole = int(timeout_s)
            spec = self._ITimerSpec(0, 0, whole, int((timeout_s - whole) * 1e9))
            if libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
                libc.timer_delete(timer)
                raise OSError(ctypes.get_errno(), "timer_settime")
            self._timer = timer
        except (OSError, AttributeError):
            import faulthandler

            faulthandler.dump_traceback_later(timeout_s, exit=True)
            self._faulthandler = True

    def cancel(self) -> None:
        if self._timer is not None:
            self._libc.timer_delete(self._timer)
            self._timer = None
        if self._faulthandler:
            import faulthandler

            faulthandler.cancel_dump_traceback_later()
            self._faulthandler = False


def _ignore_stop_signals() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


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


def sim_time_refusal(node: Node) -> str | None:
    """Why this node cannot start with ``use_sim_time`` true, or None when it is false.

    The loop judges freshness (Vicon, twist, joint states) by comparing message stamps with the node's
    clock, the UR driver and the Vicon bridges stamp with the system clock, and nothing in this package
    publishes ``/clock``: under simulated time every input would look stale or from the future and the
    arm would never move. Refusing at start-up says so instead of stalling silently. Call it first in
    the node's constructor: ``if (reason := sim_time_refusal(self)): raise ValueError(reason)``.
    """
    if not node.has_parameter("use_sim_time") or not node.get_parameter("use_sim_time").value:
        return None
    return (
        f"{node.get_fully_qualified_name()}: use_sim_time:=true is not supported: the control loop judges "
        "input freshness on the system clock (the UR driver and Vicon bridges stamp with it) and nothing "
        "here publishes /clock; start it with use_sim_time:=false (the simulators run in real time)"
    )


_PROBE_POSES: tuple[tuple[tuple[float, float, float], tuple[float, float, float, float]], ...] = (
    ((0.1, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
    ((0.25, -0.1, 0.15), (0.9238795325112867, 0.0, 0.3826834323650898, 0.0)),
    ((-0.2, 0.3, 0.05), (0.7071067811865476, 0.7071067811865476, 0.0, 0.0)),
)


def measure_tick_s(evaluate: Callable[[Any, Any], Any], calls: int = 60, max_time_s: float = 1.0) -> float:
    """Median wall time of one ``evaluate(x_b, q_b)`` call [s] over a few poses (the first call excluded).

    The median, not the mean: a test machine with both cores busy preempts some calls.
    """
    import numpy as np

    probes = [(np.array(x), np.array(q)) for x, q in _PROBE_POSES]
    evaluate(*probes[0])  # compile / load the cache outside the measurement
    samples: list[float] = []
    start = time.perf_counter()
    for i in range(calls):
        t0 = time.perf_counter()
        evaluate(*probes[i % len(probes)])
        samples.append(time.perf_counter() - t0)
        if t0 - start > max_time_s and len(samples) >= 5:
            break
    reset = getattr(evaluate, "reset", None)
    if reset is not None:
        reset()
    samples.sort()
    return samples[len(samples) // 2]


def check_compiled_tick(
    evaluate: Callable[[Any, Any], Any],
    rate_hz: float,
    logger: _Logger,
    *,
    have_numba: bool | None = None,
) -> str | None:
    """Measure the DS tick at start-up; return why ``rate_hz`` cannot be held, or None.

    Without numba (``core._kernels.HAVE_NUMBA`` false) the kernels run as plain Python, 100–570× slower:
    a loud warning gives the measured cost. When the median tick exceeds ``TICK_BUDGET_FRACTION`` of the
    period, the reason is returned for the node to refuse to start (``raise ValueError(reason)``), with
    the highest rate the measurement allows.
    """
    if have_numba is None:
        from coupled_ds_ros.core._kernels import HAVE_NUMBA

        have_numba = HAVE_NUMBA
    tick_s = measure_tick_s(evaluate)
    period_s = 1.0 / rate_hz
    share = tick_s / period_s
    if not have_numba:
        logger.warning(
            f"NUMBA IS NOT INSTALLED: the DS kernels run as plain Python, {tick_s * 1e3:.2f} ms per tick "
            f"({share:.0%} of the {period_s * 1e3:.2f} ms period at {rate_hz:g} Hz; compiled: ~0.03 ms). "
            "Install numba (README: 'On a real robot') for the compiled path."
        )
    else:
        logger.info(f"DS tick {tick_s * 1e6:.0f} µs ({share:.1%} of the period at {rate_hz:g} Hz)")
    if share > TICK_BUDGET_FRACTION:
        max_rate = TICK_BUDGET_FRACTION / tick_s if tick_s > 0 else math.inf
        cause = "numba is not installed" if not have_numba else "this machine is too slow or too busy"
        return (
            f"rate_hz={rate_hz:g} cannot be held: one DS tick takes {tick_s * 1e3:.2f} ms, more than "
            f"{TICK_BUDGET_FRACTION:.0%} of the {period_s * 1e3:.2f} ms period ({cause}); install numba or "
            f"set rate_hz to at most {math.floor(max_rate):d} Hz"
        )
    return None


def warm_compiled_kernels() -> str:
    """Compile every numba kernel the nodes call, so a node's first tick loads them from numba's cache.

    numba keys its cache by the path of the source file: a new install location (a colcon ``install/``,
    a second checkout) compiles again on first use, ~10 s inside ds_node's start-up. ``setup.py``'s
    install step (``colcon build``) and ``make setup`` run this once, writing the cache where that
    install's nodes look for it (``NUMBA_CACHE_DIR`` if set, else ``__pycache__`` beside the sources).
    Returns a one-line summary.
    """
    from coupled_ds_ros.core import _kernels
    from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings
    from coupled_ds_ros.core.default_demo import make_default_demonstration
    from coupled_ds_ros.core.demonstration import validate
    from coupled_ds_ros.core.diffeomorphism import FitSettings

    if not _kernels.HAVE_NUMBA:
        return "numba is not installed: nothing to compile (the DS runs as plain Python)"
    t0 = time.perf_counter()
    t, x, q = make_default_demonstration()
    ds = CoupledDS.fit(validate(t, x, q, source="warm-up"),
                       DSSettings(fit=FitSettings(iterations=5)))  # fmt: skip
    ds.evaluator()  # compiles ds_twist and what it calls
    ds.rollout(ds.demo.x[:1], ds.demo.q[:1], duration_s=0.05)
    from coupled_ds_ros.core import dls_kernel, ds_step_kernel, rest_window_kernel, ur5e_fk_kernel

    dls_kernel.warm()  # the IK's damped least squares (ik_node, grasp_controller)
    rest_window_kernel.warm()  # the rest hold's window (target_node, grasp_controller)
    ur5e_fk_kernel.warm()  # the arm's TCP pose and Jacobian (ik_node, grasp_controller)
    ds_step_kernel.warm(ds.evaluator().kernel_args)  # the DS tick's frame maths (ds_node, grasp_controller)
    return f"numba kernels compiled or loaded from the cache in {time.perf_counter() - t0:.1f} s"
