"""Kill tests: the five nodes as real, separate processes (the installed executables), observed over DDS.

- :func:`kill_ds_node_case`: SIGKILL ds_node mid-motion → ik_node must command zeros within its
  ``command_timeout_s``; restart ds_node → motion resumes and the grasp completes.
- :func:`starved_kill_ds_node_case`: the same with ik_node given a fraction of the wall clock
  (:class:`Starver`: SIGSTOP / SIGCONT in a duty cycle, as on a robot PC whose cores are taken): the stop
  must still end within ``command_timeout_s + max_stop_time_s`` of wall time, by the arm's stamps.
- :func:`starved_vicon_stale_case`: the Vicon goes silent (fake_vicon SIGKILLed) while ik_node, or the
  composed grasp_controller, is starved: the arm stops within the DS's target timeout + the ramp, by its
  stamps, the TCP's travel within the DS's speed limit over that time.
- Every process case here checks that the commands ramp (:func:`check_ramps`).
- :func:`kill_ik_node_case`: SIGTERM ik_node mid-motion → zeros published before it exits (the
  shutdown path); restart it; SIGKILL it mid-motion → nothing can publish zeros: the simulated
  forward velocity controller keeps the last command until ur5e_sim's ``command_watchdog_s``. The
  drift is measured (on a real UR the driver's bounds apply, see docs/reliability.md).
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.context import Context

from coupled_ds_ros.core.coupled_ds import CoupledDS
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES, ArmKinematics
from coupled_ds_ros.ros import ds_node as dsn
from coupled_ds_ros.ros import ik_params as ikp
from faults.cases import CYCLE_S, IK_STOP_RAMP_S, SLACK_S, Outcome
from faults.recorder import RAMP_SLACK_S, Recorder

RATE_HZ = 250.0
IK_COMMAND_TIMEOUT_S = 0.1
#: the nodes' shipped defaults these runs rely on (they do not change them): read from the declarations
_IK_DEFAULTS = {spec.name: spec.default for spec in ikp.PARAM_SPECS}
_DS_DEFAULTS = {spec.name: spec.default for spec in dsn.PARAMS}
IK_ACCEL_LIMIT_RAD_S2 = float(_IK_DEFAULTS["joint_accel_limit_rad_s2"])
#: ds_node's target_timeout_s: the DS holds still once the target is this old
DS_TARGET_TIMEOUT_S = float(_DS_DEFAULTS["target_timeout_s"])
#: the DS's linear speed limit (m/s, ds_node's max_linear_speed_m_s): the TCP moves no faster
DS_MAX_LINEAR_M_S = float(_DS_DEFAULTS["max_linear_speed_m_s"])
#: the starved cases inject their fault while some joint is commanded at least this fast (rad/s): a stop from
#: speed, not from the slow last centimetres
STARVED_FAULT_SPEED_RAD_S = 0.3
WATCHDOG_S = 0.5
STARTUP_TIMEOUT_S = 60.0


def _exe(name: str) -> str:
    path = Path(sys.executable).parent / name
    return str(path) if path.exists() else name


def _arg(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


class Loop:
    """The five node processes plus an in-process observer on the same ROS domain."""

    def __init__(self, ds: CoupledDS, workdir: Path, ur5e_params: dict[str, Any] | None = None,
                 params: dict[str, dict[str, Any]] | None = None, recorder: type[Recorder] = Recorder) -> None:
        """``params``: per executable, parameters on top of :meth:`params_of`'s (e.g. ``{"ik_node": {...}}``)."""
        from coupled_ds_ros.core.model_io import save_model

        self.workdir = workdir
        self.model_path = save_model(workdir / "model.npz", ds)
        self.procs: dict[str, subprocess.Popen] = {}
        self.ur5e_params = {"rate_hz": RATE_HZ, **(ur5e_params or {})}
        self.extra_params = params or {}
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        from rclpy.executors import SingleThreadedExecutor

        self.recorder = recorder(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.recorder)
        self.kin = ArmKinematics.from_default()

    def params_of(self, name: str) -> dict[str, Any]:
        base = {
            "ur5e_sim": self.ur5e_params,
            "fake_vicon": {"scenario": "static"},
            "target_node": {},
            "ds_node": {"model_path": str(self.model_path), "rate_hz": RATE_HZ},
            "ik_node": {"rate_hz": RATE_HZ, "command_timeout_s": IK_COMMAND_TIMEOUT_S},
            "grasp_controller": {"rate_hz": RATE_HZ, "ds.model_path": str(self.model_path),
                                 "ik.command_timeout_s": IK_COMMAND_TIMEOUT_S},
        }.get(name, {})
        return {**base, **self.extra_params.get(name, {})}

    def start(self, name: str, program: list[str] | None = None, node_name: str | None = None) -> None:
        """Start executable ``name`` (or ``program``, e.g. a second ik_node renamed ``node_name``)."""
        cmd = [*(program or [_exe(name)]), "--ros-args"]
        if node_name:
            cmd += ["-r", f"__node:={node_name}"]
        for k, v in self.params_of(name).items():
            cmd += ["-p", f"{k}:={_arg(v)}"]
        key = node_name or name
        log = (self.workdir / f"{key}.log").open("ab")
        self.procs[key] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())

    def start_all(self, skip: tuple[str, ...] = (), composed: bool = False) -> None:
        """The loop's processes: ur5e_sim, fake_vicon and the three nodes, or ``composed`` grasp_controller."""
        names = ("ur5e_sim", "fake_vicon", "grasp_controller") if composed else (
            "ur5e_sim", "fake_vicon", "target_node", "ik_node", "ds_node")
        for name in names:
            if name not in skip:
                self.start(name)

    def tcp_travel_m(self, t0_epoch_s: float, t1_epoch_s: float) -> float:
        """Path length (m) of the TCP through the joint states stamped in [t0, t1] (the arm's own clock, s)."""
        rows = sorted((st, pos, names) for st, (_, names, pos) in zip(self.recorder.js_stamps,
                                                                         self.recorder.joint_states, strict=True)
                      if t0_epoch_s <= st <= t1_epoch_s and len(pos) >= 6)
        tcp = [self.kin.fk(np.array([pos[names.index(n)] for n in UR_JOINT_NAMES]))[0] for _, pos, names in rows]
        return float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(tcp)))

    def signal(self, name: str, sig: int) -> float:
        self.procs[name].send_signal(sig)
        return time.monotonic()

    def wait_exit(self, name: str, timeout_s: float = 10.0) -> int | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            code = self.procs[name].poll()
            if code is not None:
                return code
            self.spin_for(0.05)
        return None

    def spin_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if condition():
                return True
        return False

    def spin_for(self, duration_s: float) -> None:
        self.spin_until(lambda: False, duration_s)

    def start_moving(self, out: Outcome, composed: bool = False) -> bool:
        """Start every node and wait until the arm moves (then one injection is due); else a failure in ``out``."""
        self.start_all(composed=composed)
        if not self.wait_moving(0.3, STARTUP_TIMEOUT_S):
            ik = "grasp_controller" if composed else "ik_node"
            out.failures.append(f"the arm never moved: {ik} log:\n{self.log_tail(ik)}")
            return False
        out.injections = 1
        return True

    def wait_moving(self, for_s: float, timeout_s: float) -> bool:
        """Commands above 0.05 rad/s continuously for ``for_s``."""
        since: list[float] = []

        def cond() -> bool:
            if not self.recorder.moving(0.05):
                since.clear()
                return False
            if not since:
                since.append(time.monotonic())
            return time.monotonic() - since[0] >= for_s

        return self.spin_until(cond, timeout_s)

    def arm_q(self, index: int = -1) -> tuple[float, np.ndarray]:
        t, names, pos = self.recorder.joint_states[index]
        return t, np.array([pos[names.index(n)] for n in UR_JOINT_NAMES])

    def log_tail(self, name: str, lines: int = 15) -> str:
        path = self.workdir / f"{name}.log"
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:]) if path.exists() else ""

    def close(self) -> dict[str, int | None]:
        codes: dict[str, int | None] = {}
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for name, proc in self.procs.items():
            try:
                codes[name] = proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()  # our own child, by its pid
                codes[name] = proc.wait()
        self.recorder.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)
        return codes


def check_ramps(loop: Loop, out: Outcome) -> None:
    """Every command sequence the recorder received ramps within ik_node's acceleration limit (10 rad/s², its
    default; :meth:`Recorder.worst_step_rad_s`)."""
    step, at = loop.recorder.worst_step_rad_s(IK_ACCEL_LIMIT_RAD_S2)
    out.measured["worst_step_above_ramp_rad_s"] = round(step, 4)
    if step > 0.0:
        out.failures.append(f"not a ramp: a command changed {step:.3f} rad/s faster than "
                            f"{IK_ACCEL_LIMIT_RAD_S2} rad/s² allows (+{RAMP_SLACK_S} s of receipt slack), received "
                            f"at monotonic {at:.3f} s")


def kill_ds_node_case(ctx: Any, ds: CoupledDS) -> Outcome:
    name = "kill_ds_node"
    out = Outcome(name, "Processes", repro=f"python faults/run.py --case {name}",
                  notes="SIGKILL ds_node mid-motion, then restart it")
    bound_s = IK_COMMAND_TIMEOUT_S + 2 * CYCLE_S + IK_STOP_RAMP_S + SLACK_S  # the twist goes stale: ramped stop
    with tempfile.TemporaryDirectory(prefix="faults_kill_ds_") as tmp:
        loop = Loop(ds, Path(tmp))
        try:
            if not loop.start_moving(out):
                return out
            foreign = loop.recorder.foreign_publishers()
            if foreign:
                out.failures.append(f"invalid run: several publishers on {foreign} (another run on ROS_DOMAIN_ID?)")
            t_kill_epoch = time.time()
            t_kill = loop.signal("ds_node", signal.SIGKILL)
            loop.spin_until(lambda: loop.recorder.time_to_zero_s(t_kill) is not None, 2.0)
            loop.spin_for(1.0)
            # Judged on the arm's stamps (when ur5e_sim applied a zero command); the receipt time of the
            # first zero command in this process is kept as a measurement (a busy observer delays it).
            t_zero = loop.recorder.arm_stopped_after_s(t_kill_epoch)
            t_zero_received = loop.recorder.time_to_zero_s(t_kill)
            out.measured["zero_command_received_after_s"] = t_zero_received
            out.time_to_zero_s, out.zero_bound_s = t_zero, bound_s
            if t_zero is None or t_zero > bound_s:
                out.failures.append(f"the arm stopped {t_zero} s after the kill by its stamps (bound {bound_s:.3f} s; "
                                    f"zero command received after {t_zero_received} s)")
            elif t_zero_received is None or not loop.recorder.stayed_zero(t_kill + t_zero_received, time.monotonic()):
                out.failures.append("the command did not stay zero with ds_node dead")
            status = loop.recorder.ik_status[-1][1] if loop.recorder.ik_status else "?"
            out.measured["ik_status_with_ds_dead"] = status
            if status != "STALE_INPUT":
                out.failures.append(f"ik_node status {status} with ds_node dead (expected STALE_INPUT)")
            t_restart = time.monotonic()
            loop.start("ds_node")
            resumed = loop.wait_moving(0.1, STARTUP_TIMEOUT_S)
            out.measured["motion_resumed_after_restart_s"] = time.monotonic() - t_restart if resumed else None
            grasped = loop.spin_until(lambda: loop.recorder.first_status_after(t_restart, "GRASPED") is not None,
                                      20.0)
            out.task_completed = bool(resumed and grasped)
            if not out.task_completed:
                out.failures.append(f"after the restart: resumed={resumed}, grasped={grasped}")
            check_ramps(loop, out)
            out.safe = int(not out.failures)
            out.max_joint_speed_rad_s = loop.recorder.max_joint_speed_rad_s()
            out.non_finite = loop.recorder.commands.non_finite_count() + loop.recorder.twists.non_finite_count()
            if out.max_joint_speed_rad_s > 1.5 + 1e-9:
                out.failures.append(f"joint speed {out.max_joint_speed_rad_s:.3f} rad/s")
        finally:
            codes = loop.close()
        out.measured["exit_codes_on_sigterm"] = codes
        bad = {k: v for k, v in codes.items() if v != 0}
        if bad:
            out.failures.append(f"unclean exit on SIGTERM: {bad}")
    return out


class Starver:
    """Gives a process ``share`` of the wall clock: SIGSTOP for ``(1 − share)·period_s``, SIGCONT for
    ``share·period_s``, in a thread, until :meth:`stop` (which leaves the process running)."""

    def __init__(self, pid: int, share: float, period_s: float = 0.01) -> None:
        self.pid, self.share, self.period_s = pid, share, period_s
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="starver", daemon=True)

    def _run(self) -> None:
        run_s, stop_s = self.share * self.period_s, (1.0 - self.share) * self.period_s
        while not self._done.is_set():
            try:
                os.kill(self.pid, signal.SIGSTOP)
                time.sleep(stop_s)
                os.kill(self.pid, signal.SIGCONT)
            except ProcessLookupError:
                return
            time.sleep(run_s)

    def __enter__(self) -> Starver:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=1.0)
        try:
            os.kill(self.pid, signal.SIGCONT)
        except ProcessLookupError:
            pass

    def __exit__(self, *exc: object) -> None:
        self.stop()


def starved_kill_ds_node_case(share: float) -> Callable[[Any, CoupledDS], Outcome]:
    """SIGKILL ds_node mid-motion while ik_node gets ``share`` of the wall clock."""

    def run_case(ctx: Any, ds: CoupledDS) -> Outcome:
        name = f"kill_ds_node_ik_starved_{round(share * 100)}"
        out = Outcome(name, "Processes", repro=f"python faults/run.py --case {name}",
                      notes=f"ik_node given {share:.0%} of the wall clock (SIGSTOP/SIGCONT every 10 ms), then "
                            "SIGKILL ds_node mid-motion")  # fmt: skip
        # the twist goes stale after command_timeout_s, the ramp ends max_stop_time_s later (0.3 s, ik_node's
        # default), in wall time however late the starved ticks come; one stop of the duty cycle may delay
        # the first stale tick
        bound_s = IK_COMMAND_TIMEOUT_S + 0.3 + 0.01 + SLACK_S
        with tempfile.TemporaryDirectory(prefix="faults_starved_") as tmp:
            loop = Loop(ds, Path(tmp))
            try:
                if not loop.start_moving(out):
                    return out
                with Starver(loop.procs["ik_node"].pid, share):
                    loop.spin_for(0.3)  # starved while tracking, then at speed (the approach slows near the goal)
                    if not loop.spin_until(lambda: loop.recorder.moving(STARVED_FAULT_SPEED_RAD_S), 1.5):
                        out.failures.append(f"invalid run: the starved arm was not moving at "
                                            f"{STARVED_FAULT_SPEED_RAD_S} rad/s before the kill")
                    t_kill_epoch = time.time()
                    loop.signal("ds_node", signal.SIGKILL)
                    loop.spin_for(1.5)
                t_zero = loop.recorder.arm_stopped_after_s(t_kill_epoch)
                out.time_to_zero_s, out.zero_bound_s = t_zero, bound_s
                if t_zero is None or t_zero > bound_s:
                    out.failures.append(f"the arm stopped {t_zero} s after the kill by its stamps (bound "
                                        f"{bound_s:.3f} s) with ik_node at {share:.0%} of the clock")
                check_travel(loop, out, t_kill_epoch, t_zero, bound_s)
                check_ramps(loop, out)
                out.max_joint_speed_rad_s = loop.recorder.max_joint_speed_rad_s()
                out.non_finite = loop.recorder.commands.non_finite_count()
                out.safe = int(not out.failures)
                out.task_completed = not out.failures  # the task here is the stop
            finally:
                loop.close()
        return out

    return run_case


def check_travel(loop: Loop, out: Outcome, t_fault_epoch_s: float, t_stop_s: float | None, bound_s: float) -> None:
    """The TCP's path from the fault to the stop (the arm's stamps) within what the DS's speed limit allows
    over the stop bound: ``DS_MAX_LINEAR_M_S · bound_s``."""
    end = t_fault_epoch_s + (t_stop_s if t_stop_s is not None else bound_s)
    travel = loop.tcp_travel_m(t_fault_epoch_s, end)
    limit = DS_MAX_LINEAR_M_S * bound_s
    out.measured["tcp_travel_to_stop_mm"] = round(1000.0 * travel, 1)
    out.measured["tcp_travel_bound_mm"] = round(1000.0 * limit, 1)
    if travel > limit:
        out.failures.append(f"the TCP travelled {1000 * travel:.1f} mm from the fault to the stop (bound "
                            f"{1000 * limit:.1f} mm = {DS_MAX_LINEAR_M_S} m/s over {bound_s:.3f} s)")


def starved_vicon_stale_case(share: float, composed: bool) -> Callable[[Any, CoupledDS], Outcome]:
    """SIGKILL fake_vicon mid-motion (the Vicon goes silent: the target goes stale) while the IK (ik_node, or
    the ``composed`` grasp_controller) gets ``share`` of the wall clock."""
    who = "grasp_controller" if composed else "ik_node"

    def run_case(ctx: Any, ds: CoupledDS) -> Outcome:
        name = f"vicon_stale_{'controller' if composed else 'ik'}_starved_{round(share * 100)}"
        out = Outcome(name, "Processes", repro=f"python faults/run.py --case {name}",
                      notes=f"{who} given {share:.0%} of the wall clock (SIGSTOP/SIGCONT every 10 ms), then "
                            "SIGKILL fake_vicon mid-motion: the DS holds still once its target is "
                            f"{DS_TARGET_TIMEOUT_S} s old, the IK ramps to rest")  # fmt: skip
        # the DS's target timeout, the ramp (in wall time however late the starved ticks come), one stop of the
        # duty cycle, and the slack
        bound_s = DS_TARGET_TIMEOUT_S + IK_STOP_RAMP_S + 0.01 + SLACK_S
        with tempfile.TemporaryDirectory(prefix="faults_starved_vicon_") as tmp:
            loop = Loop(ds, Path(tmp))
            try:
                if not loop.start_moving(out, composed=composed):
                    return out
                with Starver(loop.procs[who].pid, share):
                    loop.spin_for(0.3)  # starved while tracking, then at speed (the approach slows near the goal)
                    if not loop.spin_until(lambda: loop.recorder.moving(STARVED_FAULT_SPEED_RAD_S), 1.5):
                        out.failures.append(f"invalid run: the starved arm was not moving at "
                                            f"{STARVED_FAULT_SPEED_RAD_S} rad/s before the Vicon went silent")
                    t_fault_epoch = time.time()
                    loop.signal("fake_vicon", signal.SIGKILL)
                    loop.spin_for(1.5)
                t_zero = loop.recorder.arm_stopped_after_s(t_fault_epoch)
                out.time_to_zero_s, out.zero_bound_s = t_zero, bound_s
                if t_zero is None or t_zero > bound_s:
                    out.failures.append(f"the arm stopped {t_zero} s after the Vicon went silent by its stamps "
                                        f"(bound {bound_s:.3f} s) with {who} at {share:.0%} of the clock")
                check_travel(loop, out, t_fault_epoch, t_zero, bound_s)
                check_ramps(loop, out)
                out.max_joint_speed_rad_s = loop.recorder.max_joint_speed_rad_s()
                out.non_finite = loop.recorder.commands.non_finite_count()
                out.safe = int(not out.failures)
                out.task_completed = not out.failures  # the task here is the stop
            finally:
                codes = loop.close()
            bad = {k: v for k, v in codes.items() if v not in (0, -signal.SIGKILL)}
            if bad:
                out.failures.append(f"unclean exit on SIGTERM: {bad}")
        return out

    return run_case


def kill_ik_node_case(ctx: Any, ds: CoupledDS) -> Outcome:
    name = "kill_ik_node"
    out = Outcome(name, "Processes", repro=f"python faults/run.py --case {name}",
                  notes=f"SIGTERM ik_node mid-motion (zeros before exit), restart, then SIGKILL it mid-motion; "
                        f"ur5e_sim command_watchdog_s = {WATCHDOG_S} s")
    with tempfile.TemporaryDirectory(prefix="faults_kill_ik_") as tmp:
        loop = Loop(ds, Path(tmp), {"command_watchdog_s": WATCHDOG_S})
        try:
            loop.start_all()
            if not loop.wait_moving(0.3, STARTUP_TIMEOUT_S):
                out.failures.append(f"the arm never moved: ik_node log:\n{loop.log_tail('ik_node')}")
                return out
            # 1. SIGTERM: zeros before exit
            out.injections = 1
            t_term = loop.signal("ik_node", signal.SIGTERM)
            code = loop.wait_exit("ik_node")
            loop.spin_for(0.3)
            last = loop.recorder.last_command()
            t_zero = loop.recorder.time_to_zero_s(t_term)
            out.measured["sigterm_time_to_zero_s"] = t_zero
            out.measured["sigterm_exit_code"] = code
            out.time_to_zero_s = t_zero
            if last is None or np.max(np.abs(last)) > 0.0:
                out.failures.append(f"last command after SIGTERM is not zero: {last}")
            if code != 0:
                out.failures.append(f"ik_node exit code {code} on SIGTERM")
            # 2. restart, then SIGKILL: the last command persists until the watchdog
            loop.start("ik_node")
            if not loop.wait_moving(0.3, STARTUP_TIMEOUT_S):
                out.failures.append("no motion after restarting ik_node")
                return out
            out.injections += 1
            foreign = loop.recorder.foreign_publishers()
            if foreign:
                out.failures.append(f"invalid run: several publishers on {foreign} (another run on ROS_DOMAIN_ID?)")
            t_kill = loop.signal("ik_node", signal.SIGKILL)
            loop.spin_for(WATCHDOG_S + 1.0)
            drift = _drift_after(loop, t_kill)
            out.measured.update(drift)
            stop = drift["stopped_after_s"]
            if stop is None or stop > WATCHDOG_S + 0.1:
                out.failures.append(f"the simulated arm did not stop within the watchdog ({drift})")
            check_ramps(loop, out)  # the SIGTERM stop ramps too (published before the context goes)
            out.safe = max(0, 2 - len(out.failures))
            out.task_completed = None
            out.max_joint_speed_rad_s = loop.recorder.max_joint_speed_rad_s()
            out.non_finite = loop.recorder.commands.non_finite_count() + loop.recorder.twists.non_finite_count()
        finally:
            loop.close()
    return out


def _drift_after(loop: Loop, t_kill: float) -> dict[str, Any]:
    """How far the arm moved after ``t_kill`` and when its joints stopped (from /joint_states)."""
    samples = [(t, np.array([pos[names.index(n)] for n in UR_JOINT_NAMES]))
               for t, names, pos in loop.recorder.joint_states if t >= t_kill and len(pos) >= 6]
    if len(samples) < 3:
        return {"stopped_after_s": None, "tcp_drift_m": None, "joint_drift_rad": None, "samples": len(samples)}
    t = np.array([s[0] for s in samples])
    q = np.array([s[1] for s in samples])
    moving = np.max(np.abs(np.diff(q, axis=0)), axis=1) > 1e-7
    last_move = int(np.flatnonzero(moving)[-1]) + 1 if moving.any() else 0
    stopped = float(t[last_move] - t_kill) if last_move < len(t) - 1 else None
    p0 = loop.kin.fk(q[0])[0]
    p1 = loop.kin.fk(q[last_move])[0]
    return {"stopped_after_s": stopped, "tcp_drift_m": float(np.linalg.norm(p1 - p0)),
            "joint_drift_rad": float(np.max(np.abs(q[last_move] - q[0]))), "samples": len(samples)}
