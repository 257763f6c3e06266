"""The composed controller's tick, in-process, without DDS or an executor: what one tick costs (issue 14).

    python benchmarks/tick_cost.py [--ticks N] [--rounds R] [--rate-hz HZ] [--profile]

One :class:`~coupled_ds_ros.ros.grasp_controller.GraspController` per variant, built as the executable builds
it (parameters, publishers, a fitted DS given in-process), fed a synthetic 1 kHz sequence straight into its
callbacks (joint states at 500 Hz of an arm that follows its command, Vicon at 200 Hz of a bottle circling
5 cm around the start TCP at 5 cm/s, so the arm keeps TRACKING and every part of the tick runs), then
ticked. Each tick is timed with ``perf_counter_ns`` (wall) and ``thread_time_ns`` (this thread's CPU: what
the tick costs, whatever else the machine runs). Variants run interleaved (A B A B …, ``--rounds`` blocks
of ``--ticks`` ticks each), so a change of machine load hits them alike; the report gives each variant's
median per round and their ratio to the first variant, median over the rounds.

Variants: ``reference`` is :func:`reference_tick` (the tick as it was before issue 14's optimisation,
kept here so that the comparison is in one process, and so that the equivalence test can replay it) with
the numpy DLS and DS frame maths; ``optimised tick, numpy DLS`` is ``GraspController._tick`` with those;
``optimised`` is ``GraspController._tick`` with the compiled DLS (core/dls_kernel.py) and DS frame maths
(core/ds_step_kernel.py). ``--paced``: one
tick per period, sleeping between (as the timer runs it: the caches are colder than back to back).
``--profile``: cProfile of the optimised tick; ``--sections``: CPU per section of the reference tick;
``--gap``: the reference tick back to back vs paced.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import types
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

VICON_EVERY = 5  # ticks at 1 kHz: 200 Hz
JOINTS_EVERY = 2  # 500 Hz
TICK_S = 0.001  # the feed's tick (1 kHz)
TICK_NS = 1_000_000
START_NS = 1_800_000_000_000_000_000


def reference_tick(node: Any, clock_s: Callable[[], float] | None = None) -> None:
    """``GraspController._tick`` before issue 14's per-tick savings (c312caa, plus the target prediction
    since): three rclpy clock reads, the FK pose validated again as if it were a message, the monitoring
    topics every tick. The same decisions as the optimised tick (test_grasp_controller_tick.py).
    ``clock_s``: the clock (s) the decisions use instead of the node's rclpy clock (a fake clock)."""
    from coupled_ds_ros.ros.conversions import fill_pose, fill_twist
    from coupled_ds_ros.ros.grasp_controller import _MOVING

    if node._shut_down:
        return
    wall = time.perf_counter()
    node.stats.start(wall)
    rclpy_now_s = node.get_clock().now().nanoseconds * 1e-9  # its clock read (the cost, whichever clock rules)
    now_s = rclpy_now_s if clock_s is None else clock_s()
    target_step = node.target.step(now_s)
    if target_step.went_stale:
        node.ds.on_target_twist(now_s, node._base, np.zeros(3), np.zeros(3))
    elif (pred := getattr(target_step, "prediction", None)) is not None:
        node.ds.on_target(now_s, node._base, pred.p_grasp_base, pred.q_grasp_base)
        node.ds.on_target_twist(now_s, node._base, pred.v_grasp_base, pred.omega_grasp_base)
        node.ik.on_target(now_s, node._base, pred.p_grasp_base, pred.q_grasp_base)
        node.ik.on_target_twist(now_s, pred.v_grasp_base, pred.omega_grasp_base)
    pose = node.ik.measure()
    if pose is not None:
        node.ds.on_ee_pose(now_s, node._base, *pose)
    ds_out = node.ds.step(now_s)
    node.ik.on_twist(now_s, node._base, now_s, ds_out.twist_base[:3], ds_out.twist_base[3:])
    out = node.ik.step(now_s)
    if np.isfinite(out.command).all():
        node.last_command = out.command
        node._cmd_msg.data = out.command.tolist()
        node._cmd_pub.publish(node._cmd_msg)
    state, reason = out.state, out.reason
    if state in _MOVING and ds_out.state not in _MOVING:
        state, reason = ds_out.state, ds_out.reason
    node._ever_moved = node._ever_moved or out.state in _MOVING
    node._state = state
    node.status.set(state.value, reason)
    node.status.tick()
    stamp = node.get_clock().now().to_msg()  # the monitoring topics, every tick
    node._twist_msg.header.stamp = stamp
    twist = ds_out.twist_base
    fill_twist(node._twist_msg.twist, twist[:3], twist[3:])
    node._pub_twist.publish(node._twist_msg)
    if pose is not None:
        node._ee_msg.header.stamp = stamp
        fill_pose(node._ee_msg.pose, *pose)
        node._pub_ee.publish(node._ee_msg)
    node.stats.done(time.perf_counter() - wall)


def reference_on_vicon(node: Any, header: Any, p_wo_m: np.ndarray, q_wo: np.ndarray) -> None:
    """``GraspController._on_vicon`` before issue 14: the DS checks the tracker's grasp pose and twist again
    as if they were messages, two new messages published here. Set it on a node instance
    (``node._on_vicon = types.MethodType(reference_on_vicon, node)``)."""
    from coupled_ds_ros.ros.conversions import make_pose_stamped, make_twist_stamped, stamp_to_s

    now_s = node._now_s()
    result = node.target.on_pose(now_s, header.frame_id, stamp_to_s(header.stamp), p_wo_m, q_wo)
    if not result.accepted:
        return
    p, q, v, w = result.p_grasp_base, result.q_grasp_base, result.v_grasp_base, result.omega_grasp_base
    node.ds.on_target(now_s, node._base, p, q)
    node.ds.on_target_twist(now_s, node._base, v, w)
    node.ik.on_target(now_s, node._base, p, q)
    node.ik.on_target_twist(now_s, v, w)
    stamp = node.get_clock().now().to_msg()
    node._pub_target.publish(make_pose_stamped(node._base, stamp, p, q))
    node._pub_target_twist.publish(make_twist_stamped(node._base, stamp, v, w))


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


def _sections(node: Any, feed: Feed, ticks: int, period_s: float, optimised: bool = False) -> int:
    """CPU µs per tick of each section of the reference (or the node's own, ``optimised``) tick."""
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
                             (node._cmd_pub, "publish", "publish command"), (node.status, "tick", "status.tick"),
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
    v = Variant("optimised", node, node._tick) if optimised else Variant("reference", node,
                                                                          lambda: reference_tick(node, node._now_s))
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
    v = Variant("reference", node, lambda: reference_tick(node, node._now_s))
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
    parser.add_argument("--decimation", type=int, default=10, help="monitor_decimation of the optimised node")
    parser.add_argument("--profile", action="store_true", help="cProfile of the optimised tick instead")
    parser.add_argument("--paced", action="store_true",
                        help="one tick per period (sleep between) instead of back to back")
    parser.add_argument("--sections", action="store_true",
                        help="CPU time per section of the reference tick (paced with --paced)")
    parser.add_argument("--gap", action="store_true",
                        help="the reference tick back to back and paced, in one run (cold-cache cost)")
    args = parser.parse_args(argv)

    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        ds, feed = fitted_ds(), make_feed()
        ref = build(ctx, ds, args.rate_hz)
        opt = build(ctx, ds, args.rate_hz, {"monitor_decimation": args.decimation})
        if args.profile:
            import cProfile
            import pstats

            v = Variant("optimised", opt, opt._tick)
            run_block(v, feed, 400)
            prof = cProfile.Profile()
            prof.enable()
            run_block(v, feed, args.ticks)
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
            return 0
        period_s = 1.0 / args.rate_hz if args.paced else 0.0
        if args.gap:
            return _gap(ref, feed, args.ticks, args.rounds, 1.0 / args.rate_hz)
        if args.sections:
            ref.ik.controller.compiled = ref.ds.compiled = False
            _sections(ref, feed, args.ticks * args.rounds, period_s)
            return _sections(opt, feed, args.ticks * args.rounds, period_s, optimised=True)
        ref.ik.controller.compiled = ref.ds.compiled = False  # the numpy DLS and DS frame maths, as before
        mid = build(ctx, ds, args.rate_hz, {"monitor_decimation": args.decimation})
        mid.ik.controller.compiled = mid.ds.compiled = False
        ref._on_vicon = types.MethodType(reference_on_vicon, ref)  # not timed; the same decisions
        variants = [Variant("reference", ref, lambda: reference_tick(ref, ref._now_s)),
                    Variant("optimised tick, numpy DLS + DS", mid, mid._tick), Variant("optimised", opt, opt._tick)]
        res = compare(variants, feed, args.ticks, args.rounds, period_s=period_s)
        print(f"{args.rounds} rounds × {args.ticks} ticks per variant, interleaved, {args.rate_hz:g} Hz inputs; "
              f"optimised with monitor_decimation {args.decimation}")
        print("| variant | state | wall p50 µs | CPU p50 µs | wall p99 µs | wall ratio | CPU ratio "
              "| input callbacks CPU µs per tick |")
        print("|---|---|---|---|---|---|---|---|")
        for name, r in res.items():
            print(f"| {name} | {r['state']} | {r['wall_p50_us']:.1f} | {r['cpu_p50_us']:.1f} | {r['wall_p99_us']:.0f} "
                  f"| {r['wall_ratio']:.3f} | {r['cpu_ratio']:.3f} | {r['inputs_cpu_us']:.1f} |")
        print("Input callbacks: the Vicon (every 5th tick) and joint-state (every 2nd) callbacks with the feed's "
              "message fill, mean per tick (the reference variant replays the old Vicon callback).")
        for node in (ref, mid, opt):
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
