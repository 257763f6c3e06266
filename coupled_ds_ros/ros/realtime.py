"""What a control process does to hold its rate: the executor, the garbage collector, scheduling, CPUs.

Measured in ``benchmarks/ros_loop.py`` (docs/ros_loop.md), called by the runtime for every executable:

- :func:`make_executor`: rclpy's C++ ``EventsExecutor`` (``rclpy.experimental``) where present, else
  ``SingleThreadedExecutor`` (the Python one rebuilds its wait set on every callback). The environment
  variable ``COUPLED_DS_EXECUTOR`` (``events`` | ``single``) overrides the choice.
- :func:`prepare_process`: after the node is built (imports, model, first FK done): ``gc.freeze()`` moves
  every start-up object out of the collector's generations, so a full collection no longer walks the
  whole rclpy/numpy/pinocchio heap inside a tick; the gen-0 threshold is raised so that the few
  container objects a tick allocates trigger fewer young collections. Optional ``SCHED_FIFO`` priority
  for every thread of the process, the DDS receive threads and the executor's timer thread included
  (``chrt -f``; needs root or ``CAP_SYS_NICE`` / an rtprio limit, refused politely otherwise) and CPU
  affinity (``taskset``; on a robot PC pair it with ``isolcpus=``/``nohz_full=`` on the kernel command
  line so nothing else runs on those CPUs). The environment variables ``COUPLED_DS_RT_PRIORITY``
  (1–99), ``COUPLED_DS_CPUS`` (``2,3``) and ``COUPLED_DS_GC`` (``freeze`` default | ``default``) set
  them for :func:`prepare_process_from_env`, so a launch file can set them per process.
- :class:`GcPauses`: the collector's pauses (count, duration per generation) via ``gc.callbacks``.
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor

EXECUTOR_ENV = "COUPLED_DS_EXECUTOR"
RT_PRIORITY_ENV = "COUPLED_DS_RT_PRIORITY"
CPUS_ENV = "COUPLED_DS_CPUS"
GC_ENV = "COUPLED_DS_GC"
EXECUTOR_KINDS = ("events", "single")
#: gen-0 threshold after start-up (CPython's default is 700 allocations); gens 1 and 2 keep theirs.
GC_GEN0_THRESHOLD = 50_000


class _Logger(Protocol):
    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...


def make_executor(context: Context | None = None, kind: str | None = None) -> Executor:
    """The executor a control process spins: ``kind`` (``events`` | ``single``), else ``$COUPLED_DS_EXECUTOR``,
    else ``events``; ``events`` falls back to ``SingleThreadedExecutor`` where rclpy has no EventsExecutor."""
    from rclpy.executors import SingleThreadedExecutor

    kind = (kind or os.environ.get(EXECUTOR_ENV) or "events").strip().lower()
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f"executor {kind!r} is not one of {', '.join(EXECUTOR_KINDS)} (${EXECUTOR_ENV})")
    kw: dict[str, Any] = {"context": context} if context is not None else {}
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # an rclpy older than Jazzy's: the Python executor
            return SingleThreadedExecutor(**kw)
        return EventsExecutor(**kw)
    return SingleThreadedExecutor(**kw)


#: ``spin_once`` timeout for the EventsExecutor. Not settled on this shared machine: in four runs of
#: benchmarks/ros_loop.py 0.1 s missed fewer 1 kHz periods than 2 ms three times (19.9 vs 50.1 %, 27.4 vs 39.0 %,
#: 46.7 vs 71.9 %) and more once (36.1 vs 25.2 %, at a lower load); a timer alone held 1 kHz with either under
#: SCHED_FIFO. 0.1 s, as for the Python executor. docs/ros_loop.md: the "spin_once timeout 2 ms" row.
EVENTS_SPIN_TIMEOUT_S = 0.1
#: ``spin_once`` timeout for the Python executors (they wake for timers; this only bounds the stop latency).
SPIN_TIMEOUT_S = 0.1


def spin_timeout_s(executor: Any) -> float:
    """The ``timeout_sec`` to pass to ``executor.spin_once`` in a ``while not stopping`` loop."""
    return EVENTS_SPIN_TIMEOUT_S if executor_name(executor) == "EventsExecutor" else SPIN_TIMEOUT_S


def executor_name(executor: Any) -> str:
    """``EventsExecutor`` or the executor's class name (for logs and reports)."""
    name = type(executor).__name__
    return "EventsExecutor" if "EventsExecutor" in name else name


@dataclass
class Prepared:
    """What :func:`prepare_process` applied (``applied``) and what the system refused (``refused``)."""

    applied: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def summary(self) -> str:
        parts = list(self.applied) + [f"refused: {r}" for r in self.refused]
        return "; ".join(parts) if parts else "nothing changed"


def configure_gc(freeze: bool = True, gen0_threshold: int | None = GC_GEN0_THRESHOLD) -> list[str]:
    """``gc.collect()`` then ``gc.freeze()`` (start-up objects leave the generations) and a raised gen-0
    threshold. Returns what was done. Reference counting still frees a tick's temporaries at once: the
    collector only finds cycles, which the hot path does not make."""
    done = []
    if freeze:
        gc.collect()
        gc.freeze()
        done.append(f"gc.freeze(): {gc.get_freeze_count()} start-up objects out of the collector")
    if gen0_threshold is not None:
        _, g1, g2 = gc.get_threshold()
        gc.set_threshold(int(gen0_threshold), g1, g2)
        done.append(f"gc thresholds {gc.get_threshold()}")
    return done


def process_threads() -> list[int]:
    """The thread ids of this process (``/proc/self/task``; just this thread where there is no /proc)."""
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def set_realtime_priority(priority: int, all_threads: bool = True) -> str | None:
    """``SCHED_FIFO`` at ``priority`` (1–99) for every thread of this process (``all_threads``, as ``chrt -f``
    at start-up gives: the DDS receive threads, which deliver Vicon and joint states, and the executor's
    timer thread, created before this call) or for the calling thread only; threads created later inherit
    it. None on success, else why not (no privilege, no such policy)."""
    if not 1 <= int(priority) <= 99:
        return f"SCHED_FIFO priority {priority} is outside 1–99"
    if not hasattr(os, "sched_setscheduler"):
        return "this platform has no sched_setscheduler"
    try:
        for tid in process_threads() if all_threads else [0]:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            except ProcessLookupError:  # the thread ended meanwhile
                continue
    except PermissionError:
        return (f"SCHED_FIFO {priority} not permitted: run as root, give the binary CAP_SYS_NICE, or set "
                "'@realtime - rtprio 99' in /etc/security/limits.conf")  # fmt: skip
    except OSError as exc:
        return f"SCHED_FIFO {priority} refused: {exc}"
    return None


def set_cpu_affinity(cpus: Sequence[int], all_threads: bool = True) -> str | None:
    """Pin every thread of this process (``all_threads``; else the calling thread) to ``cpus``; threads
    created later inherit it. None on success, else why not."""
    if not hasattr(os, "sched_setaffinity"):
        return "this platform has no sched_setaffinity"
    wanted = {int(c) for c in cpus}
    try:
        for tid in process_threads() if all_threads else [0]:
            try:
                os.sched_setaffinity(tid, wanted)
            except ProcessLookupError:
                continue
    except OSError as exc:
        return f"CPU affinity {sorted(wanted)} refused: {exc} (this machine has {os.cpu_count()} CPUs)"
    return None


def prepare_process(
    logger: _Logger | None,
    rt_priority: int | None = None,
    cpus: Sequence[int] | None = None,
    *,
    freeze_gc: bool = True,
    gen0_threshold: int | None = GC_GEN0_THRESHOLD,
    all_threads: bool = True,
) -> Prepared:
    """Call once the node is built, before spinning. Never raises for a refused knob: it is logged
    (warning) and listed in :attr:`Prepared.refused`; the process runs on without it. Priority and
    affinity apply to every thread of the process (``all_threads``, as ``chrt``/``taskset`` at start-up
    would), else to the calling thread and those it creates later."""
    out = Prepared()
    which = f"all {len(process_threads())} threads" if all_threads else "the main thread"
    if cpus:
        reason = set_cpu_affinity(cpus, all_threads)
        (out.refused if reason else out.applied).append(reason or f"CPUs {sorted(os.sched_getaffinity(0))} "
                                                                   f"({which})")
    if rt_priority is not None:
        reason = set_realtime_priority(rt_priority, all_threads)
        (out.refused if reason else out.applied).append(reason or f"SCHED_FIFO priority {rt_priority} ({which})")
    out.applied.extend(configure_gc(freeze_gc, gen0_threshold))
    if logger is not None:
        logger.info(f"real-time settings: {out.summary()}")
        for reason in out.refused:
            logger.warning(reason)
    return out


def parse_cpus(text: str) -> list[int]:
    """``"2,3"`` or ``"2-3"`` → ``[2, 3]`` (``ValueError`` with the reason otherwise)."""
    cpus: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        try:
            cpus.extend(range(int(lo), int(hi or lo) + 1))
        except ValueError:
            raise ValueError(f"CPU list {text!r}: {part!r} is not a number or a range like 2-3") from None
    if not cpus:
        raise ValueError(f"CPU list {text!r} is empty")
    return cpus


def settings_from_env(env: dict[str, str] | None = None) -> dict[str, Any]:
    """The keyword arguments of :func:`prepare_process` from ``COUPLED_DS_RT_PRIORITY``, ``COUPLED_DS_CPUS``
    and ``COUPLED_DS_GC`` (``ValueError`` naming the variable for a bad value)."""
    env = dict(os.environ if env is None else env)
    out: dict[str, Any] = {"rt_priority": None, "cpus": None, "freeze_gc": True, "gen0_threshold": GC_GEN0_THRESHOLD}
    if env.get(RT_PRIORITY_ENV, "").strip():
        try:
            out["rt_priority"] = int(env[RT_PRIORITY_ENV])
        except ValueError:
            raise ValueError(f"${RT_PRIORITY_ENV}={env[RT_PRIORITY_ENV]!r} is not an integer 1–99") from None
    if env.get(CPUS_ENV, "").strip():
        out["cpus"] = parse_cpus(env[CPUS_ENV])
    mode = env.get(GC_ENV, "freeze").strip().lower() or "freeze"
    if mode == "default":
        out["freeze_gc"], out["gen0_threshold"] = False, None
    elif mode != "freeze":
        raise ValueError(f"${GC_ENV}={mode!r} is not 'freeze' or 'default'")
    return out


def prepare_process_from_env(logger: _Logger | None) -> Prepared:
    """:func:`prepare_process` with the settings of :func:`settings_from_env`."""
    return prepare_process(logger, **settings_from_env())


class GcPauses:
    """Records every garbage-collector pause (start time s, duration s, generation) while installed.

    ``clock``: a monotonic clock (``time.perf_counter``, which on Linux is ``CLOCK_MONOTONIC``, the same in
    every process). Preallocated: recording allocates nothing after ``capacity`` entries are used up
    (later pauses are counted in :attr:`overflow` only).
    """

    def __init__(self, capacity: int = 100_000, clock: Callable[[], float] = time.perf_counter) -> None:
        self.capacity = int(capacity)
        self.start_s = [0.0] * self.capacity
        self.duration_s = [0.0] * self.capacity
        self.generation = [0] * self.capacity
        self.count = 0
        self.overflow = 0
        self._clock = clock
        self._t0 = 0.0
        self._installed = False

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = self._clock()
            return
        i = self.count
        if i < self.capacity:
            self.start_s[i] = self._t0
            self.duration_s[i] = self._clock() - self._t0
            self.generation[i] = info.get("generation", -1)
            self.count = i + 1
        else:
            self.overflow += 1

    def install(self) -> GcPauses:
        if not self._installed:
            gc.callbacks.append(self._callback)
            self._installed = True
        return self

    def remove(self) -> None:
        if self._installed:
            gc.callbacks.remove(self._callback)
            self._installed = False

    def pauses(self) -> list[tuple[float, float, int]]:
        """(start s, duration s, generation) of every recorded pause."""
        n = self.count
        return list(zip(self.start_s[:n], self.duration_s[:n], self.generation[:n], strict=True))
