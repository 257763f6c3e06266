"""The ROS loop's own figures, every setting in one run: missed and late control cycles, tick time, the
Vicon-message → joint-command latency beside the DDS loopback round trip, the GC's pauses and CPU per
process, for the separate nodes (target_node, ds_node, ik_node) and the composed grasp_controller, at
500 Hz and 1 kHz, idle and with one core kept busy; then one tick of grasp_controller and of ik_node
taken apart.

    python benchmarks/ros_loop.py [--quick] [--seconds S] [--out docs/ros_loop.md] [--only NAME ...]
    make bench-loop

Every node runs in its own process (``--child``: the node built as its executable builds it, then
``realtime.prepare_process`` and ``realtime.make_executor`` as the runtime calls them, and its control
tick timed). ``ur5e_sim`` publishes ``/joint_states`` at 500 Hz with its command input remapped away,
so the arm stays at its start pose; the probe (this process) is the Vicon source: it publishes the
bottle's pose at 200 Hz (as ``fake_vicon``'s static scenario does) with the grasp pose exactly at the
TCP, so the command is zero, then moves the bottle by 2 cm (beyond target_node's 1 cm rest ball,
``rest_radius_m``: a move that target_node follows at once; a smaller step of a still bottle is held back
on purpose for up to ~0.15 s, control/rest_hold.py). The latency of one sample is the time from
publishing the moved pose to receiving the first joint command above 0.005 rad/s (all of it caused by
that message: the command was zero before), on one monotonic clock; the bottle then goes back and the
next step waits for the command to be zero again. The round trip floor: a PoseStamped (best effort) to
an echo process that answers with a Float64MultiArray (reliable), the same QoS as Vicon in and command
out; the composed path has one such round trip, the separate one two.

Missed: control periods without a tick (the timer skips periods it is late for); late: ticks starting
more than 1.5 periods after the previous one; both from the tick start times of the measurement window.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# Loopback only, a domain of its own (LOOP_DOMAIN_ID, default 58), logs in a temp dir; children inherit them.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
if "--child" not in sys.argv:
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("LOOP_DOMAIN_ID", "58")
    _TMP = tempfile.mkdtemp(prefix="ros_loop_bench_")
    os.environ["ROS_HOME"] = os.path.join(_TMP, "ros_home")
    os.environ["ROS_LOG_DIR"] = os.path.join(_TMP, "ros_log")
else:
    _TMP = os.environ.get("ROS_HOME", tempfile.gettempdir())

REPO = Path(__file__).resolve().parents[1]
VICON_RATE_HZ = 200.0
STEP_M = 0.02  # m: beyond the rest hold's ball (module docstring)
REACTION_RAD_S = 0.005
QUIET_RAD_S = 0.0005
QUIET_S = 0.03
IGNORED_COMMANDS = "/bench/ignored_commands"
PING_TOPIC, PONG_TOPIC = "/bench/ping", "/bench/pong"
_CHILD_SECTIONS = False  # --sections: grasp_controller children time their tick by section
CONTROL_NODES = ("target_node", "ds_node", "ik_node", "grasp_controller")
# The arm must not close the gripper, and does not follow (it is held still on purpose).
_IK_BENCH = {"gripper_backend": "none", "grasp_dwell_s": 10.0, "follow_timeout_s": 10.0}
# No target feedforward and no stand-off: the command is zero again ~10 ms after the bottle is back, so a
# window holds hundreds of steps (with them it rings for ~0.5 s; the code path per tick is the same).
_DS_BENCH = {"use_target_twist": False, "standoff_m": 0.0}
# The probe's bottle is posed so that its grasp pose is the held arm's TCP (tool down: the bottle on its
# side, _bottle_at_tcp). As a symmetric object its grasp would be turned about the bottle's axis to the
# approach the arm suits (90° here), and the command would never be zero: the bottle is not symmetric here
# (as for any object without an axis of symmetry; the code path per tick is the same).
_TARGET_BENCH = {"object_symmetry_axis": [0.0, 0.0, 0.0]}


# =============================================================================== child processes


class TickLog:
    """Start times, durations (s, perf_counter = CLOCK_MONOTONIC) and the thread's CPU time (s,
    ``thread_time``) of a callback; preallocated. Wall minus CPU: the time the tick was not running
    (preempted by another process or thread, or waiting for the GIL)."""

    def __init__(self, capacity: int) -> None:
        self.start = np.zeros(capacity)
        self.duration = np.zeros(capacity)
        self.cpu = np.zeros(capacity)
        self.n = 0

    def add(self, t0: float, dt: float, cpu: float = math.nan) -> None:
        i = self.n
        if i < len(self.start):
            self.start[i] = t0
            self.duration[i] = dt
            self.cpu[i] = cpu
            self.n = i + 1


def _instrument(cls: type, method: str, log: TickLog) -> None:
    """Time every call of ``cls.method`` (patched on the class before the node binds it to a timer)."""
    original = getattr(cls, method)
    clock, cpu_clock = time.perf_counter, time.thread_time

    def timed(self: Any, *args: Any) -> Any:
        c0 = cpu_clock()
        t0 = clock()
        try:
            return original(self, *args)
        finally:
            t1 = clock()
            log.add(t0, t1 - t0, cpu_clock() - c0)

    setattr(cls, method, timed)


def _node_factory(kind: str, log: TickLog) -> Any:
    if kind == "target_node":
        from coupled_ds_ros.ros.target_node import TargetNode

        _instrument(TargetNode, "_on_sample", log)
        return TargetNode
    if kind == "ds_node":
        from coupled_ds_ros.ros.ds_node import DsNode

        _instrument(DsNode, "_tick", log)
        return DsNode
    if kind == "ik_node":
        from coupled_ds_ros.ros.ik_node import IkNode

        _instrument(IkNode, "_tick", log)
        return IkNode
    if kind == "grasp_controller":
        from coupled_ds_ros.ros.grasp_controller import GraspController

        _instrument(GraspController, "_tick", log)
        return GraspController
    if kind == "ur5e_sim":
        from coupled_ds_ros.sim.ur5e_sim import Ur5eSim

        return Ur5eSim
    if kind == "echo":
        return _make_echo
    raise ValueError(f"unknown child {kind!r}")


def _make_echo() -> Any:
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from coupled_ds_ros.ros.interfaces import command_qos, sensor_qos

    node = Node("bench_echo")
    pub = node.create_publisher(Float64MultiArray, PONG_TOPIC, command_qos())
    msg = Float64MultiArray(data=[0.0] * 6)

    def on_ping(ping: PoseStamped) -> None:
        msg.data[0] = ping.pose.position.x
        pub.publish(msg)

    node.create_subscription(PoseStamped, PING_TOPIC, on_ping, sensor_qos())
    return node


def child_main(argv: list[str]) -> int:
    """One node in this process, spun like an executable with the realtime helpers wired in."""
    parser = argparse.ArgumentParser(prog="ros_loop.py --child")
    parser.add_argument("--child", required=True)
    parser.add_argument("--executor", default="events")
    parser.add_argument("--gc", default="freeze", choices=("freeze", "default"))
    parser.add_argument("--rt-priority", type=int)
    parser.add_argument("--cpus", default="")
    parser.add_argument("--stats-out", type=Path)
    parser.add_argument("--spin-timeout", type=float, help="spin_once timeout (s); default realtime.spin_timeout_s")
    parser.add_argument("--sections", action="store_true",
                        help="grasp_controller: CPU time (thread_time) per tick section, printed at the end")
    parser.add_argument("--rt-main-only", action="store_true",
                        help="SCHED_FIFO / CPU pinning for the main thread only (and threads it creates later)")
    ros_args = argv[argv.index("--") + 1:] if "--" in argv else []
    args = parser.parse_args(argv[: argv.index("--")] if "--" in argv else argv)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from coupled_ds_ros.ros import realtime

    stop = False

    def on_signal(signum: int, frame: Any) -> None:
        nonlocal stop
        stop = True

    log = TickLog(200_000)
    gc_log = realtime.GcPauses().install()
    rclpy.init(args=["prog", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = _node_factory(args.child, log)()
    sections = None
    if args.sections and args.child == "grasp_controller":
        sections = _Sections(clock=time.thread_time)
        for obj, attr, lab in _composed_sections(node):
            if obj is not None and callable(getattr(obj, attr, None)):
                sections.wrap(obj, attr, lab)
        sections.active = True
    cpus = realtime.parse_cpus(args.cpus) if args.cpus else None
    freeze = args.gc == "freeze"
    prepared = realtime.prepare_process(node.get_logger(), args.rt_priority, cpus, freeze_gc=freeze,
                                        gen0_threshold=realtime.GC_GEN0_THRESHOLD if freeze else None,
                                        all_threads=not args.rt_main_only)
    executor = realtime.make_executor(kind=args.executor)
    executor.add_node(node)
    node.get_logger().info(f"bench child: {realtime.executor_name(executor)}; {prepared.summary()}")
    timeout_s = args.spin_timeout if args.spin_timeout is not None else realtime.spin_timeout_s(executor)
    try:
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=timeout_s)
    finally:
        stop_for_exit = getattr(node, "stop_for_exit", None)
        if stop_for_exit is not None and rclpy.ok():
            stop_for_exit()
        if sections is not None and log.n:
            n_ticks = log.n
            print("tick sections, CPU µs per tick over the whole run: " + ", ".join(
                f"{k} {v / n_ticks * 1e6:.1f}" for k, v in sections.current.items()) +
                f"; tick CPU mean {np.mean(log.cpu[: log.n]) * 1e6:.1f}", flush=True)  # fmt: skip
        if args.stats_out is not None:
            pauses = np.array(gc_log.pauses()).reshape(-1, 3)
            np.savez(args.stats_out, start=log.start[: log.n], duration=log.duration[: log.n],
                     cpu=log.cpu[: log.n], gc=pauses,
                     executor=realtime.executor_name(executor), refused=json.dumps(prepared.refused))
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ======================================================================================= the probe


def _bottle_at_tcp() -> tuple[np.ndarray, np.ndarray]:
    """Bottle pose in the Vicon world whose grasp pose (default calibration and offset) is the TCP of
    ur5e_sim's start configuration."""
    from coupled_ds_ros.core.frames import RigidTransform
    from coupled_ds_ros.ros import ik_params as ikp
    from coupled_ds_ros.ros.params import ParamSpec
    from coupled_ds_ros.ros.target_params import default_values, tracker_config_from
    from coupled_ds_ros.sim.ur5e_sim import DEFAULT_INITIAL_POSITIONS_RAD

    values = {s.name: s.default for s in ikp.PARAM_SPECS if isinstance(s, ParamSpec)}
    kin = ikp.kinematics_from(values, *ikp.configured_urdf(values))
    p_G, q_G = kin.fk(np.array(DEFAULT_INITIAL_POSITIONS_RAD))
    cfg = tracker_config_from(default_values())
    T_WO = cfg.T_bW.inverse().compose(RigidTransform(p_G, q_G)).compose(cfg.T_OG.inverse())
    return T_WO.p, T_WO.q


@dataclass
class ProbeResult:
    latency_s: list[float] = field(default_factory=list)
    no_reaction: int = 0
    rtt_s: list[float] = field(default_factory=list)
    commands: int = 0


class Probe:
    """Vicon source, command listener, step/latency state machine, ping for the round trip."""

    def __init__(self, node: Any, p_WO: np.ndarray, q_WO: np.ndarray) -> None:
        from geometry_msgs.msg import PoseStamped
        from std_msgs.msg import Float64MultiArray

        from coupled_ds_ros.ros.conversions import fill_pose
        from coupled_ds_ros.ros.interfaces import VICON_TOPIC, command_qos, sensor_qos

        self.node = node
        self._fill = fill_pose
        self.p_A, self.q = np.asarray(p_WO, float), np.asarray(q_WO, float)
        self.p_B = self.p_A + np.array([0.0, STEP_M, 0.0])
        self.p = self.p_A
        self.msg = PoseStamped()
        self.msg.header.frame_id = "map"
        self.pub = node.create_publisher(PoseStamped, "/" + VICON_TOPIC, sensor_qos())
        node.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands", self._on_cmd,
                                 command_qos(100))  # fmt: skip
        self.ping_pub = node.create_publisher(PoseStamped, PING_TOPIC, sensor_qos())
        self.ping_msg = PoseStamped()
        node.create_subscription(Float64MultiArray, PONG_TOPIC, self._on_pong, command_qos(100))
        self._ping_sent: dict[float, float] = {}
        self.result = ProbeResult()
        self.stepping = False
        self.phase = "quiet"  # quiet → (step) → react → (back) → quiet
        self._quiet_since: float | None = None
        self._step_at = 0.0
        self._next_step_at = 0.0
        self.last_cmd_abs = math.inf
        self.last_cmd_time = 0.0
        node.create_timer(1.0 / VICON_RATE_HZ, self.publish_vicon)

    def publish_vicon(self) -> None:
        self.msg.header.stamp = self.node.get_clock().now().to_msg()
        self._fill(self.msg.pose, self.p, self.q)
        self.pub.publish(self.msg)

    def _on_cmd(self, msg: Any) -> None:
        now = time.perf_counter()
        peak = float(np.max(np.abs(msg.data))) if len(msg.data) else 0.0
        self.last_cmd_abs, self.last_cmd_time = peak, now
        self.result.commands += 1
        if not self.stepping:
            return
        if self.phase == "react":
            if peak > REACTION_RAD_S:
                self.result.latency_s.append(now - self._step_at)
                self._back()
            elif now - self._step_at > 0.5:
                self.result.no_reaction += 1
                self._back()
        elif self.phase == "quiet":
            if peak < QUIET_RAD_S:
                if self._quiet_since is None:
                    self._quiet_since = now
                    self._next_step_at = now + QUIET_S + random.uniform(0.0, 0.005)  # not phase-locked
                elif now >= self._next_step_at:
                    self._step()
            else:
                self._quiet_since = None

    def _step(self) -> None:
        self.p = self.p_B
        self.phase = "react"
        self._step_at = time.perf_counter()
        self.publish_vicon()

    def _back(self) -> None:
        self.p = self.p_A
        self.phase = "quiet"
        self._quiet_since = None
        self.publish_vicon()

    def ping(self) -> None:
        t = time.perf_counter()
        self.ping_msg.pose.position.x = t
        self._ping_sent[t] = t
        self.ping_pub.publish(self.ping_msg)

    def _on_pong(self, msg: Any) -> None:
        now = time.perf_counter()
        sent = self._ping_sent.pop(msg.data[0], None)
        if sent is not None:
            self.result.rtt_s.append(now - sent)


# =================================================================================== one setting


@dataclass(frozen=True)
class Setting:
    name: str
    setup: str  # "separate" | "composed"
    rate_hz: float
    busy: bool
    executor: str = "events"
    gc: str = "freeze"
    rt_priority: int | None = None
    cpus: str = ""  # control processes; the busy loop then goes to the other CPU
    spin_timeout_s: float | None = None  # None: realtime.spin_timeout_s
    rt_main_only: bool = False  # SCHED_FIFO / pinning for the main thread only (not the DDS and timer threads)

    def describe(self) -> str:
        extra = []
        if self.rt_main_only:
            extra.append("main thread only")
        if self.executor != "events":
            extra.append(f"{self.executor} executor")
        if self.gc != "freeze":
            extra.append("gc untouched")
        if self.rt_priority is not None:
            extra.append(f"SCHED_FIFO {self.rt_priority}")
        if self.cpus:
            extra.append(f"pinned to CPU {self.cpus}")
        if self.spin_timeout_s is not None:
            extra.append(f"spin_once timeout {self.spin_timeout_s * 1e3:g} ms")
        return ", ".join(extra)


def _proc_cpu_s(pid: int) -> float:
    """utime + stime of a process (s), from /proc."""
    fields_ = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields_[11]) + int(fields_[12])) / os.sysconf("SC_CLK_TCK")


def _proc_threads(pid: int) -> dict[str, float]:
    """Per thread of a process: CPU s (utime + stime) and the main thread's involuntary context switches."""
    out: dict[str, float] = {}
    tck = os.sysconf("SC_CLK_TCK")
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            f = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[task.name] = (int(f[11]) + int(f[12])) / tck
    try:
        for line in Path(f"/proc/{pid}/task/{pid}/status").read_text().splitlines():
            if line.startswith("nonvoluntary_ctxt_switches"):
                out["main_involuntary"] = float(line.split()[1])
    except OSError:
        pass
    return out


def _thread_split(before: dict[str, float], after: dict[str, float], pid: int, window_s: float) -> dict[str, float]:
    """% of one core used by the main (executor, Python callbacks) thread and by all the others (DDS)."""
    main = str(pid)
    other = sum(v - before.get(k, 0.0) for k, v in after.items() if k not in (main, "main_involuntary"))
    return {"main_pct": 100.0 * (after.get(main, 0.0) - before.get(main, 0.0)) / window_s,
            "other_pct": 100.0 * other / window_s,
            "involuntary_per_s": (after.get("main_involuntary", 0.0) - before.get("main_involuntary", 0.0)) / window_s}


def _window_stats(start: np.ndarray, duration: np.ndarray, t0: float, t1: float, period_s: float,
                  cpu: np.ndarray | None = None) -> dict:
    sel = (start >= t0) & (start <= t1)
    s, d = start[sel], duration[sel]
    c = cpu[sel] if cpu is not None and len(cpu) == len(start) else np.full(len(s), math.nan)
    if len(s) < 2:
        return {"ticks": len(s), "missed_pct": 100.0, "late_pct": 100.0, "p50_us": math.nan,
                "p99_us": math.nan, "max_us": math.nan, "cpu_p50_us": math.nan}  # fmt: skip
    expected = round((s[-1] - s[0]) / period_s) + 1
    missed = max(0, expected - len(s))
    late = int(np.sum(np.diff(s) > 1.5 * period_s))
    return {
        "ticks": len(s), "expected": expected, "missed": missed,
        "missed_pct": 100.0 * missed / expected, "late_pct": 100.0 * late / (len(s) - 1),
        "p50_us": float(np.median(d) * 1e6), "p99_us": float(np.percentile(d, 99) * 1e6),
        "max_us": float(d.max() * 1e6), "cpu_p50_us": float(np.median(c) * 1e6),
        "off_cpu_p50_us": float(np.median(d - c) * 1e6),
    }  # fmt: skip


def _gc_stats(pauses: np.ndarray, t0: float, t1: float) -> dict:
    sel = (pauses[:, 0] >= t0) & (pauses[:, 0] <= t1) if len(pauses) else np.zeros(0, bool)
    p = pauses[sel] if len(pauses) else pauses
    if len(p) == 0:
        return {"count": 0, "max_us": 0.0, "total_ms": 0.0, "gen2": 0}
    return {"count": len(p), "max_us": float(p[:, 1].max() * 1e6), "total_ms": float(p[:, 1].sum() * 1e3),
            "gen2": int(np.sum(p[:, 2] == 2))}


class BusyLoop:
    """One core kept busy: ``yes > /dev/null`` bounded by ``timeout`` (never outlives the benchmark)."""

    def __init__(self, seconds: float, cpu: int | None) -> None:
        cmd = ["timeout", f"{seconds:.0f}", "yes"]
        if cpu is not None:
            cmd = ["taskset", "-c", str(cpu), *cmd]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def stop(self) -> float:
        """CPU seconds it used; stops it."""
        try:
            cpu = _proc_cpu_s(self.proc.pid)
        except OSError:
            cpu = math.nan
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        return cpu


def _child_cmd(kind: str, s: Setting, stats: Path | None, ros_args: list[str], control: bool) -> list[str]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, "--executor", s.executor,
           "--gc", s.gc]  # fmt: skip
    if control and s.rt_priority is not None:
        cmd += ["--rt-priority", str(s.rt_priority)]
    if control and s.cpus:
        cmd += ["--cpus", s.cpus]
    if stats is not None:
        cmd += ["--stats-out", str(stats)]
    if s.spin_timeout_s is not None:
        cmd += ["--spin-timeout", str(s.spin_timeout_s)]
    if _CHILD_SECTIONS and kind == "grasp_controller":
        cmd += ["--sections"]
    if control and s.rt_main_only:
        cmd += ["--rt-main-only"]
    return [*cmd, "--", "--ros-args", *ros_args]


def _p(values: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k, v in values.items():
        text = str(v).lower() if isinstance(v, bool) else str(v)
        out += ["-p", f"{prefix}{k}:={text}"]
    return out


def _children(s: Setting, model: Path) -> dict[str, list[str]]:
    """name → ROS arguments of every process of a setting (control ones first)."""
    from coupled_ds_ros.paths import config_file

    rate = {"rate_hz": s.rate_hz}
    if s.setup == "separate":
        procs = {
            "target_node": ["--params-file", str(config_file("target_node.yaml")), *_p(_TARGET_BENCH)],
            "ds_node": ["--params-file", str(config_file("ds_node.yaml")),
                        *_p({**rate, **_DS_BENCH, "model_path": model})],
            "ik_node": ["--params-file", str(config_file("ik_node.yaml")), *_p({**rate, **_IK_BENCH})],
        }
    else:
        procs = {"grasp_controller": [*_p(rate), *_p({**_DS_BENCH, "model_path": model}, "ds."), *_p(_IK_BENCH, "ik."),
                                      *_p(_TARGET_BENCH, "target.")]}
    procs["ur5e_sim"] = ["--params-file", str(config_file("ur5e_sim.yaml")),
                         "-r", f"/forward_velocity_controller/commands:={IGNORED_COMMANDS}"]  # fmt: skip
    procs["echo"] = []
    return procs


def _spin_for(executor: Any, seconds: float, until: Any = None) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
        if until is not None and until():
            return True
    return until is None


def run_setting(s: Setting, model: Path, seconds: float, work: Path, bottle: tuple[np.ndarray, np.ndarray]) -> dict:
    """Start the processes of one setting, measure ``seconds``, stop them, collect their figures."""
    import rclpy
    from rclpy.node import Node

    from coupled_ds_ros.ros import realtime

    work.mkdir(parents=True, exist_ok=True)
    control_cpu = int(s.cpus.split(",")[0]) if s.cpus else None
    busy = BusyLoop(seconds + 120, (1 - control_cpu) if control_cpu is not None else None) if s.busy else None
    procs: dict[str, subprocess.Popen] = {}
    stats_files: dict[str, Path] = {}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("bench_probe", context=ctx)
    probe = Probe(node, *bottle)
    ex = realtime.make_executor(ctx, "events")
    ex.add_node(node)
    result: dict[str, Any] = {"setting": s}
    try:
        for name, ros_args in _children(s, model).items():
            control = name in CONTROL_NODES
            stats = work / f"{name}.npz" if control else None
            if stats is not None:
                stats_files[name] = stats
            log = (work / f"{name}.log").open("w")
            procs[name] = subprocess.Popen(_child_cmd(name, s, stats, ros_args, control), stdout=log,
                                           stderr=subprocess.STDOUT, cwd=REPO)  # fmt: skip
        # Up: commands flowing and zero (the grasp pose is the TCP), the echo answering.
        up = _spin_for(ex, 60.0, lambda: probe.result.commands > 50 and probe.last_cmd_abs < QUIET_RAD_S)
        if not up:
            dead = {n: p.poll() for n, p in procs.items() if p.poll() is not None}
            raise RuntimeError(f"{s.name}: the loop did not come up (commands {probe.result.commands}, last "
                               f"|cmd| {probe.last_cmd_abs:.3g}; exited: {dead}); logs in {work}")
        # The whole chain reacts (every node up and ticking, numba loaded): three steps answered.
        probe.stepping = True
        if not _spin_for(ex, 60.0, lambda: len(probe.result.latency_s) >= 3):
            raise RuntimeError(f"{s.name}: no reaction to a moved bottle within 60 s "
                               f"({probe.result.no_reaction} unanswered steps); logs in {work}")
        probe.stepping = False
        while not probe.result.rtt_s and _spin_for(ex, 0.05) is not None:
            probe.ping()
            if len(probe._ping_sent) > 200:
                break
        _spin_for(ex, 1.0)
        probe.result = ProbeResult()
        probe.phase, probe._quiet_since = "quiet", None
        load = os.getloadavg()
        t0 = time.perf_counter()
        cpu0 = {n: _proc_cpu_s(p.pid) for n, p in procs.items()}
        threads0 = {n: _proc_threads(procs[n].pid) for n in stats_files}
        # The round trip (~1 s of pings), then the steps for the rest of the window.
        n_ping = max(20, int(seconds * 15))
        for _ in range(n_ping):
            probe.ping()
            _spin_for(ex, 1.0 / 60.0 + random.uniform(0.0, 0.005))
        probe.stepping = True
        _spin_for(ex, max(seconds - (time.perf_counter() - t0), 1.0))
        probe.stepping = False
        t1 = time.perf_counter()
        cpu1 = {n: _proc_cpu_s(p.pid) for n, p in procs.items()}
        result["threads"] = {n: _thread_split(threads0[n], _proc_threads(procs[n].pid), procs[n].pid, t1 - t0)
                             for n in stats_files}
        result["load"] = load
        result["cpu_pct"] = {n: 100.0 * (cpu1[n] - cpu0[n]) / (t1 - t0) for n in procs}
        result["probe"] = probe.result
        result["window_s"] = t1 - t0
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        if busy is not None:
            busy.stop()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    period = 1.0 / s.rate_hz
    result["nodes"] = {}
    for name, path in stats_files.items():
        if not path.exists():
            result["nodes"][name] = None
            continue
        data = np.load(path)
        entry = {"executor": str(data["executor"]), "refused": json.loads(str(data["refused"])),
                 "gc": _gc_stats(data["gc"], t0, t1)}  # fmt: skip
        if name == "target_node":  # event driven: only its callback time
            sel = (data["start"] >= t0) & (data["start"] <= t1)
            d = data["duration"][sel]
            entry["tick"] = {"ticks": len(d), "p50_us": float(np.median(d) * 1e6) if len(d) else math.nan,
                             "p99_us": float(np.percentile(d, 99) * 1e6) if len(d) else math.nan,
                             "max_us": float(d.max() * 1e6) if len(d) else math.nan}  # fmt: skip
        else:
            entry["tick"] = _window_stats(data["start"], data["duration"], t0, t1, period,
                                          data["cpu"] if "cpu" in data.files else None)
        result["nodes"][name] = entry
    return result


# ============================================================================== one tick, profiled


class _Sections:
    """Wall time per named section of one tick (instance attributes wrapped; nested calls count once, in
    the outermost section; only while :attr:`active`)."""

    def __init__(self, clock: Any = time.perf_counter) -> None:
        self.current: dict[str, float] = {}
        self.samples: dict[str, list[float]] = {}
        self.active = False
        self._depth = 0
        self._clock = clock

    def wrap(self, obj: Any, attr: str, label: str) -> None:
        original = getattr(obj, attr)
        self.current[label] = 0.0
        self.samples[label] = []
        clock = self._clock

        def timed(*args: Any, **kwargs: Any) -> Any:
            if not self.active or self._depth:
                return original(*args, **kwargs)
            self._depth += 1
            t0 = clock()
            try:
                return original(*args, **kwargs)
            finally:
                self.current[label] += clock() - t0
                self._depth -= 1

        setattr(obj, attr, timed)

    def end_tick(self) -> None:
        for k, v in self.current.items():
            self.samples[k].append(v)
            self.current[k] = 0.0

    def clear(self) -> None:
        for k in self.samples:
            self.samples[k] = []
            self.current[k] = 0.0


def _composed_sections(gcn: Any) -> tuple[tuple[Any, str, str], ...]:
    """(object, method, label) of the sections of one grasp_controller tick."""
    return (
        (gcn.target, "step", "target.step (staleness)"), (gcn.ik, "measure", "ik.measure (FK + Jacobian)"),
        (gcn.ds, "on_ee_pose", "ds.on_ee_pose"), (gcn.ds, "on_measured_ee_pose", "ds.on_measured_ee_pose"),
        (gcn.ds, "step", "ds.step (DS twist)"),
        (gcn.ik, "on_twist", "ik.on_twist"), (gcn.ik, "step", "ik.step (supervisor + DLS)"),
        (gcn.command, "publish", "publish command"),
        (getattr(gcn, "_status_pub", None), "publish", "publish status"),
        (getattr(gcn, "status", None), "tick", "status (StatusReporter.tick)"),
        (gcn, "_publish_monitoring", "publish twist + TCP pose"), (gcn, "_now_s", "clock reads"),
        (gcn.stats, "start", "loop stats"))  # fmt: skip


#: the sections are timed one tick per period, as the control timer runs it: back to back (hot caches, no
#: other thread in between) the same tick costs ~1/1.3-1/1.5 of that (benchmarks/tick_cost.py --gap)
PROFILE_PERIOD_S = 0.001


def _paced(one: Any, i: int, period_s: float) -> float:
    """``one(i)`` after sleeping to the next multiple of ``period_s`` (the feed runs before the sleep)."""
    now = time.perf_counter()
    time.sleep(max(0.0, period_s - (now % period_s)))
    return one(i)


def profile_ticks(model: Path, n: int) -> dict[str, Any]:
    """One tick of grasp_controller and of ik_node, in sections (perf_counter, median per section) and by
    function (cProfile, the tick only), with the inputs fed straight into the callbacks (no DDS): µs."""
    import cProfile
    import pstats

    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
    from coupled_ds_ros.ros import realtime
    from coupled_ds_ros.ros.conversions import make_pose_stamped, make_twist_stamped, pose_to_arrays
    from coupled_ds_ros.ros.grasp_controller import GraspController
    from coupled_ds_ros.ros.ik_node import IkNode
    from coupled_ds_ros.sim.ur5e_sim import DEFAULT_INITIAL_POSITIONS_RAD

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    out: dict[str, Any] = {}
    p_WO, q_WO = _bottle_at_tcp()
    # SCHED_FIFO while profiling, where allowed: the figures are then the tick's cost, not the other
    # processes' time slices (the loop settings above show what preemption does).
    refused = realtime.set_realtime_priority(50)
    out["_fifo"] = refused or "SCHED_FIFO 50"
    try:
        # No graph check: it runs on a timer, which nothing spins here, and the arm would wait for its first
        # verdict (WAITING_FOR_TARGET) instead of tracking.
        no_check = Parameter("source_check_period_s", value=0.0)
        over = [Parameter(f"ik.{k}", value=v) for k, v in _IK_BENCH.items()]
        gcn = GraspController(parameter_overrides=[Parameter("ds.model_path", value=str(model)), *over, no_check],
                              context=ctx)  # fmt: skip
        ik = IkNode(parameter_overrides=[*(Parameter(k, value=v) for k, v in _IK_BENCH.items()), no_check],
                    context=ctx)  # fmt: skip
        q0 = np.array(DEFAULT_INITIAL_POSITIONS_RAD)
        js = JointState(name=list(UR_JOINT_NAMES), velocity=[0.0] * 6)
        vicon = make_pose_stamped("map", gcn.get_clock().now().to_msg(), p_WO + np.array([0, 0.05, 0]), q_WO)
        layout = {
            "grasp_controller": (gcn, _composed_sections(gcn)),
            "ik_node": (ik, (
                (ik.supervisor, "step", "supervisor.step (FK + Jacobian + DLS)"),
                (ik.command, "publish", "publish command"), (ik, "_publish_ee_pose", "publish TCP pose"),
                (getattr(ik, "_status_pub", None), "publish", "publish status"),
                (getattr(ik, "status", None), "tick", "status (StatusReporter.tick)"),
                (ik, "_now_s", "clock reads"))),
        }  # fmt: skip
        for label, (node, wraps) in layout.items():
            sections = _Sections()
            for obj, attr, lab in wraps:
                if obj is not None and callable(getattr(obj, attr, None)):  # the node's layout of the day
                    sections.wrap(obj, attr, lab)
            tick = node._tick
            tracked = [0]

            def one(i: int, prof: Any = None, node: Any = node, tick: Any = tick, sections: _Sections = sections,
                    tracked: list[int] = tracked) -> float:
                now = node.get_clock().now().to_msg()
                js.header.stamp = now
                js.position = [float(v) for v in q0 + 1e-4 * math.sin(i * 0.01)]  # FK runs every tick
                node._on_joint_state(js)
                if node is gcn:
                    vicon.header.stamp = now
                    vicon.pose.position.y = float(p_WO[1] + 0.05 + 1e-4 * math.sin(i * 0.01))
                    gcn._on_vicon(vicon.header, *pose_to_arrays(vicon.pose))
                else:
                    ik._on_twist(make_twist_stamped("base_link", now, np.array([0.0, 0.01, 0.0]), np.zeros(3)))
                    ik._on_target(make_pose_stamped("base_link", now, p_WO, q_WO))
                c0 = gc.get_count()[0]
                sections.active = prof is None  # cProfile's overhead stays out of the sections
                if prof is not None:
                    prof.enable()
                t0 = time.perf_counter()
                tick()
                dt = time.perf_counter() - t0
                if prof is not None:
                    prof.disable()
                sections.active = False
                sections.end_tick()
                tracked[0] += gc.get_count()[0] - c0
                return dt

            for i in range(300):  # warm up (numba, caches) and past the 0.1 s resume hysteresis
                one(i)
                time.sleep(0.0005)
            sections.clear()
            tracked[0] = 0
            times = np.array([_paced(one, 300 + i, PROFILE_PERIOD_S) for i in range(n)])
            sections_us = {k: float(np.mean(v) * 1e6) for k, v in sections.samples.items()}
            tracked[0] = 0
            gc.collect()
            gc.disable()  # the gen-0 count then shows what each tick leaves for the collector
            try:
                for i in range(200):
                    one(300 + n + i)
            finally:
                gc.enable()
            prof = cProfile.Profile()
            for i in range(n):
                one(500 + n + i, prof)
            funcs = []
            for (file, line, fn), (_cc, nc, tt, ct, _callers) in pstats.Stats(prof).stats.items():  # type: ignore[attr-defined]
                funcs.append((tt, ct, nc, f"{Path(file).name}:{line} {fn}" if line else fn))
            funcs.sort(reverse=True)
            out[label] = {
                "state": node.state.value,
                "gc_tracked_per_tick": tracked[0] / 200,
                "tick_us_p50": float(np.median(times) * 1e6),
                "tick_us_p99": float(np.percentile(times, 99) * 1e6),
                "sections_us": sections_us,
                "tick_us_mean": float(np.mean(times) * 1e6),
                "top": [(tt / n * 1e6, ct / n * 1e6, nc / n, name) for tt, ct, nc, name in funcs[:12]],
            }
        gcn.destroy_node()
        ik.destroy_node()
    finally:
        if refused is None:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        rclpy.try_shutdown(context=ctx)
    return out


# ======================================================================================== the doc


def settings(quick: bool) -> list[Setting]:
    out = []
    for setup in ("composed", "separate"):
        for rate in (500.0, 1000.0):
            for busy in (False, True):
                out.append(Setting(f"{setup}-{rate:.0f}-{'busy' if busy else 'idle'}", setup, rate, busy))
    out += [
        Setting("composed-1000-idle-single", "composed", 1000.0, False, executor="single"),
        Setting("separate-500-idle-single", "separate", 500.0, False, executor="single"),
        Setting("composed-1000-idle-events-2ms", "composed", 1000.0, False, spin_timeout_s=0.002),
        Setting("composed-1000-idle-nogc", "composed", 1000.0, False, gc="default"),
        Setting("composed-1000-idle-fifo", "composed", 1000.0, False, rt_priority=50),
        Setting("composed-1000-idle-fifo-main", "composed", 1000.0, False, rt_priority=50, rt_main_only=True),
        Setting("separate-500-idle-fifo", "separate", 500.0, False, rt_priority=50),
        Setting("composed-1000-busy-fifo", "composed", 1000.0, True, rt_priority=50),
        Setting("composed-1000-busy-fifo-pinned", "composed", 1000.0, True, rt_priority=50, cpus="1"),
        Setting("separate-500-busy-fifo", "separate", 500.0, True, rt_priority=50),
    ]
    return out


def _fmt(v: float, spec: str = ".0f") -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _ms(values: list[float], q: float) -> str:
    return _fmt(float(np.percentile(values, q) * 1e3), ".2f") if values else "–"


def _label(s: Setting) -> str:
    extra = s.describe()
    return f"{s.setup} {s.rate_hz:.0f} Hz {'busy' if s.busy else 'idle'}" + (f" ({extra})" if extra else "")


def _worst(r: dict) -> dict:
    """The loop figures that judge a setting: the composed tick, or the worse of ds_node / ik_node."""
    nodes = r["nodes"]
    timed = [nodes.get(n) for n in ("grasp_controller", "ds_node", "ik_node") if nodes.get(n)]
    return max((t["tick"] for t in timed), key=lambda t: t["missed_pct"]) if timed else {}


GOALS = {  # setting name → (missed % bound, what)
    "composed-1000-idle": 1.0, "composed-1000-busy": 3.0, "separate-500-idle": 1.0, "separate-500-busy": 5.0,
}
LATENCY_GOALS_MS = {"composed-1000-idle": 2.0, "composed-500-idle": 2.0, "separate-500-idle": 4.0,
                    "separate-1000-idle": 4.0}


def render(results: list[dict], profile: dict, started: tuple, ended: tuple, cmd: str,
           total_s: float, demo: dict | None, load_note: str = "") -> str:
    by = {r["setting"].name: r for r in results}
    make_note = " (= `make bench-loop`)" if cmd.endswith(".py") else ""
    lines = [
        "# coupled_ds_ros: ROS loop benchmark",
        "",
        f"Generated by `{cmd}`{make_note} on {time.strftime('%Y-%m-%d %H:%M')} ({platform.node()}, "
        f"{os.cpu_count()} cores, "
        f"{platform.python_implementation()} {platform.python_version()}, Fast DDS on loopback), "
        f"{total_s / 60:.1f} min. Load average (1/5/15 min) at start {' / '.join(f'{v:.2f}' for v in started)}, "
        f"at the end {' / '.join(f'{v:.2f}' for v in ended)}; the 1-min figure at the start of each "
        "setting's window is in its row. The machine is shared (other work runs on both cores): every row "
        f"is one run, in this one invocation. {load_note}",
        "",
        "Protocol (module docstring of `benchmarks/ros_loop.py`): each node in its own process, built as its "
        "executable builds it, then `realtime.prepare_process` (gc.freeze + gen-0 threshold, optional SCHED_FIFO "
        "/ CPU pinning) and `realtime.make_executor` (EventsExecutor unless said) spun with `spin_once(timeout = "
        "realtime.spin_timeout_s)` (0.1 s for either executor); ur5e_sim (500 Hz joint "
        "states, arm held at its start pose); the probe is the 200 Hz Vicon source and moves the bottle by 2 cm "
        "once the command is zero. *Busy*: `yes > /dev/null` (bounded by `timeout`) keeps one core busy.",
        "",
        "## Control loop: missed and late cycles, tick time",
        "",
        "Missed: periods without a tick; late: ticks > 1.5 periods after the previous one; tick: wall time of "
        "the timer callback (grasp_controller: target + FK + DS + IK + publishing; ds_node: DS + publish; "
        "ik_node: FK + IK + publish; target_node: its Vicon callback); *tick CPU*: the CPU time of the same callback "
        "(`thread_time`), so wall − CPU is time the tick was not running (preempted, or waiting for the GIL). "
        "CPU: % of one core over the window; *main / other threads*: the executor thread (every Python "
        "callback) and the rest (Fast DDS, the timer's wait); *preempted /s*: the main thread's involuntary "
        "context switches per second.",
        "",
        "| setting | load | node | ticks | missed | late | tick p50 µs | p99 µs | max µs | tick CPU p50 µs "
        "| GC pauses (max µs) | CPU % | main / other threads % | preempted /s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        s = r["setting"]
        label = _label(s)
        if "error" in r:
            lines.append(f"| {label} | – | – | {r['error']} | | | | | | | | | | |")
            continue
        first = True
        for name in ("grasp_controller", "target_node", "ds_node", "ik_node"):
            if name not in r["nodes"]:
                continue
            e = r["nodes"][name]
            if e is None:
                lines.append(f"| {label if first else ''} | | {name} | no figures (crashed?) | | | | | | | | | | |")
                continue
            t, g = e["tick"], e["gc"]
            missed = f"{t['missed_pct']:.2f} %" if "missed" in t else "(event)"
            late = f"{t['late_pct']:.2f} %" if "late_pct" in t else ""
            th = r.get("threads", {}).get(name)
            split = f"{th['main_pct']:.0f} / {th['other_pct']:.0f}" if th else "–"
            pre = f"{th['involuntary_per_s']:.0f}" if th else "–"
            lines.append(
                f"| {label if first else ''} | {r['load'][0]:.2f} | {name} | {t['ticks']} | {missed} | {late} | "
                f"{_fmt(t['p50_us'])} | {_fmt(t['p99_us'])} | {_fmt(t['max_us'])} | {_fmt(t.get('cpu_p50_us'))} | "
                f"{g['count']} ({g['max_us']:.0f}) | {r['cpu_pct'][name]:.0f} | {split} | {pre} |"
            )
            first = False
        lines.append(f"| | | ur5e_sim / echo | | | | | | | | | {r['cpu_pct']['ur5e_sim']:.0f} / "
                     f"{r['cpu_pct']['echo']:.0f} | | |")
    from coupled_ds_ros.ros.realtime import GC_GEN0_THRESHOLD

    lines += ["", "## Real-time knobs on this machine", ""]
    refused = sorted({x for r in results if "error" not in r for e in r["nodes"].values() if e
                      for x in e["refused"]})
    fifo_rows = [r for r in results if "error" not in r and r["setting"].rt_priority is not None]
    lines.append("- SCHED_FIFO (`chrt -f`, `COUPLED_DS_RT_PRIORITY`): "
                 + ("; ".join(refused) if refused else
                    f"accepted in every process that asked ({len(fifo_rows)} settings; "
                    f"{'running as root' if os.geteuid() == 0 else 'not root'})")
                 + ".")
    cmdline = Path("/proc/cmdline").read_text().split() if Path("/proc/cmdline").exists() else []
    iso = [a for a in cmdline if a.startswith(("isolcpus", "nohz_full", "rcu_nocbs"))]
    lines.append(f"- CPU isolation on the kernel command line: {', '.join(iso) if iso else 'none'} "
                 + ("" if iso else "(`isolcpus=` is a boot parameter of the VM, not settable here: its nearest "
                    "measurable stand-in is pinning the control process to one CPU and the busy loop to the other "
                    "with `sched_setaffinity`/`taskset`, the *pinned* row)") + ".")
    gc_total = sum(e["gc"]["count"] for r in results if "error" not in r for e in r["nodes"].values() if e)
    gc_max = max((e["gc"]["max_us"] for r in results if "error" not in r for e in r["nodes"].values() if e),
                 default=0.0)
    lines.append(f"- Garbage collector: {gc_total} collections in all control processes' measurement windows "
                 f"together (longest {gc_max:.0f} µs), with `gc.freeze()` + gen-0 threshold "
                 f"{GC_GEN0_THRESHOLD} and without (*gc untouched* row).")
    lines += [
        "",
        "## Vicon message → joint command",
        "",
        "From publishing the moved bottle pose to receiving the first command it causes (> 0.005 rad/s; the "
        "command was zero before). Floor: the DDS loopback round trip (PoseStamped best-effort out, "
        "Float64MultiArray reliable back) measured in the same window; the composed path contains one round "
        "trip plus up to one control period of waiting for the tick, the separate path two round trips plus "
        "up to one period of each of ds_node and ik_node.",
        "",
        "| setting | samples | latency p50 ms | p99 ms | max ms | no reaction | round trip p50 ms | p99 ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if "error" in r:
            continue
        s, pr = r["setting"], r["probe"]
        label = _label(s)
        lat, rtt = pr.latency_s, pr.rtt_s
        lines.append(f"| {label} | {len(lat)} | {_ms(lat, 50)} | {_ms(lat, 99)} | "
                     f"{_fmt(max(lat) * 1e3 if lat else math.nan, '.2f')} | {pr.no_reaction} | {_ms(rtt, 50)} | "
                     f"{_ms(rtt, 99)} |")  # fmt: skip
    lines += ["", "## Goals", "",
              "Where a goal is missed, the last column gives what the measured window says about it; the "
              "tick's cost by section and function is under *One tick taken apart*.", "",
              "| goal | measured | met? | where the time goes |", "|---|---|---|---|"]
    for name, bound in GOALS.items():
        r = by.get(name)
        if not r or "error" in r:
            lines.append(f"| {name}: missed < {bound} % | not measured | – | |")
            continue
        w = _worst(r)
        ok = w["missed_pct"] < bound
        gap = "" if ok else f" (over by {w['missed_pct'] - bound:.2f} points)"
        period_us = 1e6 / r["setting"].rate_hz
        worst_node = next(n for n in ("grasp_controller", "ds_node", "ik_node")
                          if r["nodes"].get(n) and r["nodes"][n]["tick"] is w)
        th = r.get("threads", {}).get(worst_node) or {}
        why = (f"{worst_node}: tick p50 {w['p50_us']:.0f} µs ({100 * w['p50_us'] / period_us:.0f} % of the "
               f"{period_us:.0f} µs period; CPU {_fmt(w.get('cpu_p50_us'))} µs of it), p99 {w['p99_us']:.0f} µs; "
               f"late {w['late_pct']:.1f} %; process CPU {r['cpu_pct'][worst_node]:.0f} % of a core, main thread "
               f"preempted {_fmt(th.get('involuntary_per_s'))} times/s; load {r['load'][0]:.2f} on "
               f"{os.cpu_count()} cores")
        lines.append(f"| {name.replace('-', ' ')}: missed < {bound:g} % | {w['missed_pct']:.2f} % | "
                     f"{'yes' if ok else 'no' + gap} | {why} |")
        fifo = by.get(name + "-fifo")
        if not ok and fifo and "error" not in fifo:
            wf = _worst(fifo)
            lines.append(f"| … the same with SCHED_FIFO 50 | {wf['missed_pct']:.2f} % | "
                         f"{'yes' if wf['missed_pct'] < bound else 'no'} | load {fifo['load'][0]:.2f} |")
    for name, bound in LATENCY_GOALS_MS.items():
        r = by.get(name)
        if not r or "error" in r or not r["probe"].latency_s:
            continue
        p99 = float(np.percentile(r["probe"].latency_s, 99) * 1e3)
        ok = p99 <= bound
        gap = "" if ok else f" (over by {p99 - bound:.2f} ms)"
        rtt = r["probe"].rtt_s
        why = (f"p50 {np.median(r['probe'].latency_s) * 1e3:.2f} ms; DDS round trip p50 "
               f"{_ms(rtt, 50)} ms, p99 {_ms(rtt, 99)} ms in the same window; load {r['load'][0]:.2f}")
        lines.append(f"| {name.replace('-', ' ')}: Vicon → command p99 ≤ {bound:g} ms | {p99:.2f} ms | "
                     f"{'yes' if ok else 'no' + gap} | {why} |")
    if demo is not None:
        lines += ["", "## `make demo` with one core busy", "", demo["text"]]
    lines += ["", "## One tick taken apart", "",
              "In-process, inputs fed straight into the callbacks (a new joint sample every tick, so FK runs "
              "every tick; a Vicon pose every tick for grasp_controller), one tick per 1 ms period as the timer "
              "runs it (back to back, with hot caches, the same tick costs ~1/1.3-1/1.5 of that: "
              "`benchmarks/tick_cost.py --gap`), timed with perf_counter around each "
              "call (sections) and with cProfile (functions; cProfile's own overhead inflates these, "
              "compare within the column). *Left for the GC*: GC-tracked objects a tick leaves alive (growth of "
              "the gen-0 count with the collector off; 0: reference counting frees everything a tick makes, and "
              "the collector never runs because of the loop).", ""]
    fifo = profile.pop("_fifo", "not measured")
    lines += [f"Profiling process scheduling: {fifo}.", ""]
    for label, p in profile.items():
        lines += [f"**{label}** (state {p['state']}): tick {p['tick_us_p50']:.0f} µs median, "
                  f"{p['tick_us_p99']:.0f} µs p99; left for the GC {p['gc_tracked_per_tick']:.2f} objects per tick.",
                  "", "| section (mean) | µs per tick |", "|---|---|"]
        covered = 0.0
        for k, v in p["sections_us"].items():
            lines.append(f"| {k} | {v:.1f} |")
            covered += v
        lines += [f"| not in a section (mean tick {p['tick_us_mean']:.0f} µs − the sections) | "
                  f"{p['tick_us_mean'] - covered:.1f} |", "",
                  "| function (cProfile) | own µs/tick | incl. µs/tick | calls/tick |", "|---|---|---|---|"]
        for own, incl, calls, name in p["top"]:
            lines.append(f"| `{name}` | {own:.1f} | {incl:.1f} | {calls:.1f} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def measure_demo(busy_seconds: float) -> dict[str, Any]:
    """``make demo``'s scenario (grasp_sim paper, separate nodes in one process) with one core busy."""
    out_dir = Path(_TMP) / "demo"
    busy = BusyLoop(busy_seconds, None)
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "coupled_ds_ros.tools.demo", "--output", str(out_dir)],
                              capture_output=True, text=True, cwd=REPO, timeout=busy_seconds)  # fmt: skip
    finally:
        busy.stop()
    elapsed = time.monotonic() - t0
    report_path = out_dir / "grasp" / "report.json"
    said = [ln.strip() for ln in (proc.stdout + proc.stderr).splitlines()
            if "FAILED" in ln or ln.startswith("error") or "→ FAULT" in ln]
    outcome = (f"exit {proc.returncode}" + (f"; it said: {' / '.join(said[:3])}" if said else ""))
    if not report_path.exists():
        return {"text": f"`python -m coupled_ds_ros.tools.demo` wrote no grasp report ({outcome})."}
    rep = json.loads(report_path.read_text())
    log = (report_path.parent / "log.csv").read_text().splitlines()
    header = log[0].split(",")
    cols = [i for i, h in enumerate(header) if h.endswith("state")]
    stale = {header[i]: 0 for i in cols}
    prev: dict[int, str] = {}
    for row in log[1:]:
        vals = row.split(",")
        for i in cols:
            if vals[i] == "STALE_INPUT" and prev.get(i) != "STALE_INPUT":
                stale[header[i]] += 1
            prev[i] = vals[i]
    ticks = rep.get("ds_ticks", 0)
    missed = rep.get("missed_cycles", 0)
    pct = 100.0 * missed / max(ticks + missed, 1)
    text = (f"`python -m coupled_ds_ros.tools.demo` (what `make demo` runs) while `yes > /dev/null` keeps one "
            f"core busy, {elapsed:.0f} s, {outcome}, load at the end {os.getloadavg()[0]:.2f}. Paper scenario "
            f"(separate nodes in one process): converged "
            f"{rep.get('converged')}, gripper closes {rep.get('grasp_closed_count')}, time to grasp "
            f"{_fmt(rep.get('time_to_grasp_s'), '.2f')} s; DS missed cycles {missed} of {ticks + missed} "
            f"({pct:.2f} %, goal < 5 %: {'met' if pct < 5 else 'missed'}), late {rep.get('late_cycles')}; "
            f"entries into STALE_INPUT in the 50 Hz log: "
            + ", ".join(f"{k} {v}" for k, v in stale.items()) + ".")
    return {"text": text, "report": rep, "stale": stale, "missed_pct": pct}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--child" in argv:
        return child_main(argv)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3 s per setting, the main matrix only")
    parser.add_argument("--seconds", type=float, help="measurement window per setting (default 6, quick 3)")
    parser.add_argument("--only", nargs="*", help="setting names to run (default: all)")
    parser.add_argument("--no-demo", action="store_true", help="skip the make-demo-with-a-busy-core run")
    parser.add_argument("--no-profile", action="store_true")
    parser.add_argument("--sections", action="store_true",
                        help="grasp_controller children log their tick's CPU time by section (their .log)")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "ros_loop.md")
    parser.add_argument("--wait-load", type=float, default=1.5,
                        help="first wait (up to --wait-max s) for the 1-min load average to fall below this")
    parser.add_argument("--wait-max", type=float, default=180.0)
    args = parser.parse_args(argv)
    global _CHILD_SECTIONS
    _CHILD_SECTIONS = args.sections
    waited = time.monotonic()
    while os.getloadavg()[0] >= args.wait_load and time.monotonic() - waited < args.wait_max:
        print(f"load {os.getloadavg()[0]:.2f} ≥ {args.wait_load}: waiting", flush=True)
        time.sleep(15.0)
    load_note = (f"The run started once the 1-min load average was below {args.wait_load:g}."
                 if os.getloadavg()[0] < args.wait_load else
                 f"The 1-min load average did not fall below {args.wait_load:g} within {args.wait_max:.0f} s of "
                 f"waiting (it was {os.getloadavg()[0]:.2f}): the run went ahead on a busy machine, and every "
                 "figure below carries that load.")
    seconds = args.seconds or (3.0 if args.quick else 6.0)
    chosen = [s for s in settings(args.quick) if not args.only or s.name in args.only]
    if args.quick and not args.only:
        chosen = chosen[:8]
    cmd = ".venv/bin/python benchmarks/ros_loop.py" + "".join(f" {a}" for a in argv)
    started = os.getloadavg()
    print(f"load average {started}; {len(chosen)} settings × {seconds:g} s", flush=True)
    t_start = time.monotonic()

    from coupled_ds_ros.core.coupled_ds import CoupledDS
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.core.model_io import save_model
    from coupled_ds_ros.paths import config_file

    work = Path(_TMP)
    model = work / "model.npz"
    save_model(model, CoupledDS.fit(load_demonstration(config_file("default_demo.csv"))))
    bottle = _bottle_at_tcp()
    results = []
    for s in chosen:
        print(f"{s.name}: load {os.getloadavg()[0]:.2f} ...", flush=True)
        try:
            r = run_setting(s, model, seconds, work / s.name, bottle)
        except Exception as exc:
            r = {"setting": s, "error": f"{type(exc).__name__}: {exc}"}
        results.append(r)
        if "error" in r:
            print(f"  {r['error']}", flush=True)
        else:
            w = _worst(r)
            lat = r["probe"].latency_s
            print(f"  missed {w.get('missed_pct', math.nan):.2f} %, tick p50 {w.get('p50_us', math.nan):.0f} µs "
                  f"(CPU {w.get('cpu_p50_us', math.nan):.0f} µs), threads {r.get('threads')}, "
                  f"latency p50 {_ms(lat, 50)} ms p99 {_ms(lat, 99)} ms ({len(lat)}), rtt p50 "
                  f"{_ms(r['probe'].rtt_s, 50)} ms, cpu {({k: round(v) for k, v in r['cpu_pct'].items()})}",
                  flush=True)  # fmt: skip
    profile = {} if args.no_profile else profile_ticks(model, 300 if args.quick else 2000)
    demo = None if (args.no_demo or args.quick or args.only) else measure_demo(600.0)
    text = render(results, profile, started, os.getloadavg(), cmd, time.monotonic() - t_start, demo, load_note)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
