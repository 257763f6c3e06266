"""The composed loop's tick, in-process, without DDS or an executor: what one tick costs.

    python benchmarks/tick_cost.py [--ticks N] [--rounds R] [--rate-hz HZ] [--profile | --sections | --gap]

One :class:`~coupled_ds_ros.ros.grasp_controller.GraspController` per variant, built as the executable builds
it (parameters, publishers, a fitted DS given in-process), fed a synthetic 1 kHz sequence straight into its
callbacks (joint states at 500 Hz of an arm that follows its command, Vicon at 200 Hz of a bottle circling
5 cm around the start TCP at 5 cm/s, so the arm keeps TRACKING and every part of the tick runs), then
ticked. Every variant runs the shipped loop object
(:class:`~coupled_ds_ros.control.grasp_loop.GraspLoop`); nothing here wires the loop itself. Each tick is
timed with ``perf_counter_ns`` (wall) and ``thread_time_ns`` (this thread's CPU: what the tick costs,
whatever else the machine runs). Variants run interleaved (A B A B …, ``--rounds`` blocks of ``--ticks``
ticks each), so a change of machine load hits them alike; the report gives each variant's median per round
and their ratio to the first variant, median over the rounds.

Variants: ``node tick`` is ``GraspController._tick`` (the loop, the command and monitoring publications,
the status) with the compiled DLS (core/dls_kernel.py) and DS frame maths (core/ds_step_kernel.py);
``node tick, numpy kernels`` the same with the numpy DLS and DS frame maths; ``loop tick`` is
:meth:`GraspLoop.tick` alone (the decisions, without publishing). ``--paced``: one tick per period,
sleeping between (as the timer runs it: the caches are colder than back to back). ``--profile``: cProfile
of the node tick; ``--sections``: CPU per section of the node tick; ``--gap``: the node tick back to back
vs paced.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

VICON_EVERY = 5  # ticks at 1 kHz: 200 Hz
JOINTS_EVERY = 2  # 500 Hz
TICK_S = 0.001  # the feed's tick (1 kHz)
TICK_NS = 1_000_000
START_NS = 1_800_000_000_000_000_000


@dataclass
class Feed:
    """Synthetic inputs for tick ``i`` (joint states, Vicon), on the node's own clock."""

    p_wo_m: np.ndarray
    q_wo: np.ndarray
    q0_rad: np.ndarray
    joint_names: list[str]
    msgs: dict[str, Any] = field(default_factory=dict)
    q_rad: dict[int, np.ndarray] = field(default_factory=dict)  # per node: the simulated arm's joints

    def apply(self, node: Any, i: int, now_ns: int | None = None, vicon: bool = True) -> None:
        """Tick ``i``'s messages into the node's callbacks, stamped ``now_ns`` (default: the system clock);
        ``vicon`` false: joint states only (a Vicon dropout)."""
        from builtin_interfaces.msg import Time
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState

        from coupled_ds_ros.ros.conversions import fill_pose, pose_to_arrays

        if not self.msgs:
            self.msgs["js"] = JointState(name=list(self.joint_names), velocity=[0.0] * len(self.joint_names))
            self.msgs["vicon"] = PoseStamped()
            self.msgs["vicon"].header.frame_id = "map"
        sec, nanosec = divmod(time.time_ns() if now_ns is None else now_ns, 1_000_000_000)
        now = Time(sec=sec, nanosec=nanosec)
        if i % JOINTS_EVERY == 0:
            js = self.msgs["js"]
            js.header.stamp = now
            q = self.q_rad.setdefault(id(node), self.q0_rad.copy())  # the arm follows its command (no HOLD)
            q += node.ik.last_qdot_model * (JOINTS_EVERY * TICK_S)
            js.position = q.tolist()
            node._on_joint_state(js)
        if vicon and i % VICON_EVERY == 0:
            v = self.msgs["vicon"]
            v.header.stamp = now
            t_s = i * TICK_S  # the bottle circles 5 cm around the start TCP at 5 cm/s: the arm keeps tracking
            offset_m = np.array([0.05 * math.cos(t_s), 0.05 * math.sin(t_s), 0.0])
            fill_pose(v.pose, self.p_wo_m + offset_m, self.q_wo)
            node._on_vicon(v.header, *pose_to_arrays(v.pose))


def make_feed() -> Feed:
    """The bottle whose grasp pose (default calibration) is the TCP of ur5e_sim's start pose (as in
    benchmarks/ros_loop.py, which is not imported: it sets the ROS environment at import)."""
    from coupled_ds_ros.core.frames import RigidTransform
    from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
    from coupled_ds_ros.ros import ik_params as ikp
    from coupled_ds_ros.ros.params import ParamSpec
    from coupled_ds_ros.ros.target_params import default_values, tracker_config_from
    from coupled_ds_ros.sim.ur5e_sim import DEFAULT_INITIAL_POSITIONS_RAD

    values = {s.name: s.default for s in ikp.PARAM_SPECS if isinstance(s, ParamSpec)}
    kin = ikp.kinematics_from(values, *ikp.configured_urdf(values))
    q0 = np.array(DEFAULT_INITIAL_POSITIONS_RAD)
    p_G, q_G = kin.fk(q0)
    cfg = tracker_config_from(default_values())
    T_WO = cfg.T_bW.inverse().compose(RigidTransform(p_G, q_G)).compose(cfg.T_OG.inverse())
    return Feed(T_WO.p, T_WO.q, q0, list(UR_JOINT_NAMES))


#: the ik_node settings of the loop benchmark: no gripper close, the held-still arm is not a HOLD
BENCH_IK = {"gripper_backend": "none", "grasp_dwell_s": 10.0, "follow_timeout_s": 10.0}
BENCH_DS = {"use_target_twist": True, "standoff_m": 0.05}


def build(ctx: Any, ds: Any, rate_hz: float, extra: dict[str, Any] | None = None) -> Any:
    """A GraspController in ``ctx`` (not spun), the loop benchmark's settings, on a fake clock
    (``node._fake_now_ns[0]``, ns): every variant sees the same input sequence whatever the machine's load
    and however long the other variants' blocks take. No graph check (it runs on a timer, outside the
    tick, and would hold the arm until the executor ran it)."""
    from rclpy.parameter import Parameter

    from coupled_ds_ros.ros.grasp_controller import GraspController

    over = [Parameter("rate_hz", value=float(rate_hz)), Parameter("source_check_period_s", value=0.0)]
    over += [Parameter(f"ik.{k}", value=v) for k, v in BENCH_IK.items()]
    over += [Parameter(f"ds.{k}", value=v) for k, v in BENCH_DS.items()]
    over += [Parameter(k, value=v) for k, v in (extra or {}).items()]
    node = GraspController(ds=ds, parameter_overrides=over, context=ctx)
    fake_ns = [START_NS]  # the node's clock: advanced TICK_S per tick by run_block, the same for every variant
    node._fake_now_ns = fake_ns
    node._clock_ns = lambda: fake_ns[0]
    return node


def fitted_ds() -> Any:
    from coupled_ds_ros.core.coupled_ds import CoupledDS
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.paths import config_file

    return CoupledDS.fit(load_demonstration(config_file("default_demo.csv")))


@dataclass
class Variant:
    name: str
    node: Any
    tick: Callable[[], None]
    i: int = 0
    wall_us: list[list[float]] = field(default_factory=list)
    cpu_us: list[list[float]] = field(default_factory=list)
    inputs_cpu_us: list[float] = field(default_factory=list)  # per block: mean CPU of the input callbacks


def run_block(v: Variant, feed: Feed, n: int, period_s: float = 0.0) -> None:
    """``n`` ticks of ``v``, back to back (``period_s`` 0) or one per period (sleeping between, like the
    timer: the caches then go cold while other threads and processes run)."""
    wall, cpu = [0.0] * n, [0.0] * n
    pc, tt = time.perf_counter_ns, time.thread_time_ns
    next_ns = pc()
    clock = v.node._fake_now_ns
    inputs_ns = 0
    for k in range(n):
        clock[0] += TICK_NS
        f0 = tt()
        feed.apply(v.node, v.i, clock[0])
        inputs_ns += tt() - f0
        v.i += 1
        if period_s > 0.0:
            next_ns += int(period_s * 1e9)
            delay = (next_ns - pc()) * 1e-9
            if delay > 0.0:
                time.sleep(delay)
        c0, w0 = tt(), pc()
        v.tick()
        w1, c1 = pc(), tt()
        wall[k], cpu[k] = (w1 - w0) * 1e-3, (c1 - c0) * 1e-3
    v.wall_us.append(wall)
    v.cpu_us.append(cpu)
    v.inputs_cpu_us.append(inputs_ns * 1e-3 / n)


def compare(variants: list[Variant], feed: Feed, ticks: int, rounds: int, warm: int = 400,
            period_s: float = 0.0) -> dict[str, dict]:
    """Warm every variant up, then ``rounds`` interleaved blocks; medians per round, ratios to the first."""
    for v in variants:
        run_block(v, feed, warm)
        v.wall_us.clear()
        v.cpu_us.clear()
        v.inputs_cpu_us.clear()
    for r in range(rounds):
        order = variants if r % 2 == 0 else variants[::-1]
        for v in order:
            run_block(v, feed, ticks, period_s)
    base = variants[0]
    out: dict[str, dict] = {}
    for v in variants:
        wall_med = [statistics.median(b) for b in v.wall_us]
        cpu_med = [statistics.median(b) for b in v.cpu_us]
        out[v.name] = {
            "state": v.node.state.value,
            "wall_p50_us": statistics.median(wall_med),
            "cpu_p50_us": statistics.median(cpu_med),
            "wall_p99_us": float(np.percentile(np.concatenate(v.wall_us), 99)),
            "inputs_cpu_us": statistics.median(v.inputs_cpu_us),
            "wall_ratio": statistics.median(a / b for a, b in zip(wall_med, map(statistics.median, base.wall_us),
                                                                   strict=True)),
            "cpu_ratio": statistics.median(a / b for a, b in zip(cpu_med, map(statistics.median, base.cpu_us),
                                                                  strict=True)),
        }  # fmt: skip
    return out


def _sections(node: Any, feed: Feed, ticks: int, period_s: float) -> int:
    """CPU µs per tick of each section of the node's tick."""
    clock = time.thread_time
    totals: dict[str, float] = {}
    depth = [0]

    def wrap(obj: Any, attr: str, label: str) -> None:
        original = getattr(obj, attr)
        totals[label] = 0.0

        def timed(*a: Any, **kw: Any) -> Any:
            if depth[0] > 1:
                return original(*a, **kw)
            depth[0] += 1
            t0 = clock()
            try:
                return original(*a, **kw)
            finally:
                totals[label] += clock() - t0
                depth[0] -= 1

        object.__setattr__(obj, attr, timed)  # frozen dataclasses too (Workspace)

    for obj, attr, label in ((node.target, "step", "target.step"), (node.ik, "measure", "ik.measure"),
                             (node.ds, "on_ee_pose", "ds.on_ee_pose"),
                             (node.ds, "on_measured_ee_pose", "ds.on_measured_ee_pose"), (node.ds, "step", "ds.step"),
                             (node.ik, "on_twist", "ik.on_twist"), (node.ik, "step", "ik.step"),
                             (node.command, "publish", "publish command"), (node.status, "tick", "status.tick"),
                             (node, "_publish_monitoring", "publish twist + TCP"), (node, "_now_s", "clock reads"),
                             (node.stats, "start", "loop stats")):  # fmt: skip
        wrap(obj, attr, label)
    ik = node.ik
    for obj, attr, label in ((ik.gripper, "tick", "ik: gripper.tick"), (ik, "_poll_gripper", "ik: poll gripper"),
                             (ik, "_check_following", "ik: follow check"), (ik.workspace, "outside", "ik: outside"),
                             (ik, "_target_at_rest", "ik: at rest"), (ik.monitor, "update_pose", "ik: converged?"),
                             (ik.workspace, "limit", "ik: workspace limit"), (ik.controller, "solve", "ik: DLS"),
                             (ik, "_command", "ik: command"),
                             (getattr(ik, "clearance", None), "limit", "ik: link clearance")):  # fmt: skip
        if obj is not None:
            wrap(obj, attr, label)
    v = Variant("node tick", node, node._tick)
    run_block(v, feed, 400, period_s)
    for k in totals:
        totals[k] = 0.0
    run_block(v, feed, ticks, period_s)
    print(", ".join(f"{k} {t / ticks * 1e6:.1f}" for k, t in totals.items())
          + f"; {v.name} tick CPU mean {statistics.mean(v.cpu_us[-1]):.1f} µs "
          f"({'paced' if period_s else 'back to back'}); "
          f"state {node.state.value} ({node.ik.reason or node.ds.reason})")
    return 0


def _gap(node: Any, feed: Feed, ticks: int, rounds: int, period_s: float) -> int:
    """The same tick back to back and paced (one per period, sleeping between), blocks interleaved."""
    v = Variant("node tick", node, node._tick)
    run_block(v, feed, 400)
    cpu: dict[str, list[float]] = {"back to back": [], "paced": []}
    for r in range(rounds):
        for name in (("back to back", "paced") if r % 2 == 0 else ("paced", "back to back")):
            run_block(v, feed, ticks, period_s if name == "paced" else 0.0)
            cpu[name].append(statistics.median(v.cpu_us[-1]))
    b, p = statistics.median(cpu["back to back"]), statistics.median(cpu["paced"])
    print(f"tick CPU p50: back to back {b:.1f} µs, paced at {1 / period_s:g} Hz {p:.1f} µs (ratio {p / b:.2f}; "
          f"{rounds} rounds × {ticks} ticks)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=1000, help="ticks per block")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--decimation", type=int, default=10, help="monitor_decimation of the nodes")
    parser.add_argument("--profile", action="store_true", help="cProfile of the node tick instead")
    parser.add_argument("--paced", action="store_true",
                        help="one tick per period (sleep between) instead of back to back")
    parser.add_argument("--sections", action="store_true",
                        help="CPU time per section of the node tick (paced with --paced)")
    parser.add_argument("--gap", action="store_true",
                        help="the node tick back to back and paced, in one run (cold-cache cost)")
    args = parser.parse_args(argv)

    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        ds, feed = fitted_ds(), make_feed()
        extra = {"monitor_decimation": args.decimation}
        node = build(ctx, ds, args.rate_hz, extra)
        period_s = 1.0 / args.rate_hz if args.paced else 0.0
        if args.profile:
            import cProfile
            import pstats

            v = Variant("node tick", node, node._tick)
            run_block(v, feed, 400)
            prof = cProfile.Profile()
            prof.enable()
            run_block(v, feed, args.ticks)
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
            return 0
        if args.gap:
            return _gap(node, feed, args.ticks, args.rounds, 1.0 / args.rate_hz)
        if args.sections:
            return _sections(node, feed, args.ticks * args.rounds, period_s)
        numpy_node = build(ctx, ds, args.rate_hz, extra)
        numpy_node.ik.controller.compiled = numpy_node.ds.compiled = False
        loop_node = build(ctx, ds, args.rate_hz, extra)
        loop_clock = loop_node._fake_now_ns
        variants = [Variant("node tick", node, node._tick),
                    Variant("node tick, numpy kernels", numpy_node, numpy_node._tick),
                    Variant("loop tick", loop_node, lambda: loop_node.loop.tick(loop_clock[0] * 1e-9))]
        res = compare(variants, feed, args.ticks, args.rounds, period_s=period_s)
        print(f"{args.rounds} rounds × {args.ticks} ticks per variant, interleaved, {args.rate_hz:g} Hz inputs; "
              f"monitor_decimation {args.decimation}")
        print("| variant | state | wall p50 µs | CPU p50 µs | wall p99 µs | wall ratio | CPU ratio "
              "| input callbacks CPU µs per tick |")
        print("|---|---|---|---|---|---|---|---|")
        for name, r in res.items():
            print(f"| {name} | {r['state']} | {r['wall_p50_us']:.1f} | {r['cpu_p50_us']:.1f} | {r['wall_p99_us']:.0f} "
                  f"| {r['wall_ratio']:.3f} | {r['cpu_ratio']:.3f} | {r['inputs_cpu_us']:.1f} |")
        print("Input callbacks: the Vicon (every 5th tick) and joint-state (every 2nd) callbacks with the feed's "
              "message fill, mean per tick.")
        for n in (node, numpy_node, loop_node):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
