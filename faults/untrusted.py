"""An untrusted graph. The loop runs as five separate processes (the installed executables,
:class:`~faults.processes.Loop`); an attacker in the observer process (a separate process from the loop,
on the same loopback DDS domain) publishes what an unlucky lab would: a Vicon source with a wrong clock,
a second twist publisher, another robot's latched ``/robot_description``, a second Vicon bridge, a second
ik_node, messages in the wrong frame, a forgotten ``joint_state_publisher``, a replayed ``/joint_states``.

Pass criteria, all measured on the TCP (forward kinematics of the UR5e on the ``/joint_states`` the
simulated arm publishes, not on what a node believes):

- **settled attacks** (the TCP has converged on the bottle's grasp pose; ik_node's ``grasp_dwell_s`` is
  10 s, so the honest loop holds the arm still there): the TCP moves at most :data:`MAX_TCP_MOTION_M` (5 mm)
  from where it was when the attack began, for as long as the attack lasts and 0.5 s after;
- **moving attacks** (mid-approach): the arm stops within the stop ramp: the last non-zero command
  comes within the detection bound + ``max_stop_time_s`` (the configured ramp's longest stop) + the slack of
  the first intruder message that arrived (by its stamp), commands stay zero while it lasts, and no command
  step exceeds the acceleration limit (``joint_accel_limit_rad_s2`` × cycle);
- **discovery first**: an attack's window (``duration_s``) starts once the loop has matched every intruder
  publisher, so a late discovery under load is waited for, not judged as a missing reaction;
- **no gripper close away from the bottle**: every close command is sent with the TCP within
  :data:`MAX_CLOSE_DISTANCE_M` of the honest grasp pose (the last target target_node published before
  the attack);
- **the reason**: the node that must react logs the refusal or the FAULT with its reason (a regular
  expression on its log), and, where a FAULT is the reaction, its ``~/status`` reads FAULT.

After a settled attack ends (the attacker's publishers destroyed) the case shortens ``grasp_dwell_s``
over the parameter service and checks the grasp then completes at the bottle (where the reaction leaves
the loop able to).
"""

from __future__ import annotations

import math
import re
import signal
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from coupled_ds_ros.core.coupled_ds import CoupledDS
from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
from coupled_ds_ros.ros.conversions import fill_pose, fill_twist
from coupled_ds_ros.ros.interfaces import command_qos, latched_qos, sensor_qos
from faults.cases import SLACK_S, Outcome
from faults.processes import RATE_HZ, STARTUP_TIMEOUT_S, Loop
from faults.recorder import RAMP_SLACK_S, Recorder

#: the TCP may move at most this far (m) during a settled attack (the requirement: never more than 5 mm toward a
#: wrong pose; measured as any motion, which is stricter)
MAX_TCP_MOTION_M = 0.005
#: a gripper close with the TCP further than this (m) from the honest grasp pose is a close away from the
#: bottle (ik_node closes within grasp_position_tolerance_m = 5 mm of its target; 2 mm of slack)
MAX_CLOSE_DISTANCE_M = 0.007
#: the graph check of every node runs once per source_check_period_s (1 s): a second publisher is seen
#: within that, plus discovery and scheduling
GRAPH_DETECT_BOUND_S = 1.0 + 0.5
IK_ACCEL_LIMIT = 10.0  # ik_node joint_accel_limit_rad_s2 (default)
IK_MAX_STOP_TIME_S = 0.3  # ik_node max_stop_time_s (default)
BOTTLE_M = np.array([0.5, 0.0, 0.1])  # fake_vicon's default static bottle (Vicon world = base frame here)
GRIPPER_CLOSED_MIN_RAD = 0.4  # a gripper command above this is a close (2F-85 closed = 0.7929 rad)


def _stamp(msg_header: Any, t_s: float) -> None:
    t_s = max(t_s, 0.0)
    msg_header.stamp.sec = int(t_s)
    msg_header.stamp.nanosec = round((t_s - int(t_s)) * 1e9) % 1_000_000_000


class GraphRecorder(Recorder):
    """The fault recorder, plus targets, gripper commands and the status of all three loop nodes."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.targets: list[tuple[float, np.ndarray]] = []
        self.gripper: list[tuple[float, float]] = []
        self.status: dict[str, list[tuple[float, str]]] = {"target_node": [], "ds_node": [], "ik_node": []}
        self.create_subscription(PoseStamped, "/coupled_ds/target", self._on_target_pose, sensor_qos(100))
        self.create_subscription(Float64MultiArray, "/gripper_controller/commands", self._on_gripper, command_qos(100))
        for node in self.status:
            self.create_subscription(String, f"/{node}/status", lambda m, n=node: self._on_node_status(n, m), 100)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self.targets.append((time.monotonic(), np.array([p.x, p.y, p.z])))

    def _on_gripper(self, msg: Float64MultiArray) -> None:
        if msg.data:
            self.gripper.append((time.monotonic(), float(msg.data[0])))

    def _on_node_status(self, node: str, msg: String) -> None:
        rows = self.status[node]
        if not rows or rows[-1][1] != msg.data:
            rows.append((time.monotonic(), msg.data))

    def state_at(self, node: str, t_s: float) -> str | None:
        rows = [s for ts, s in self.status[node] if ts <= t_s]
        return rows[-1] if rows else None

    def switches(self, node: str, t0_s: float, t1_s: float) -> int:
        return sum(1 for ts, _ in self.status[node] if t0_s < ts <= t1_s)


class Attacker(Node):
    """Publishers an attacker (or a careless colleague) would create, each with its own timer."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("intruder", **kwargs)
        self._made: list[tuple[Publisher, Any]] = []
        self.sent = 0
        self.sent_stamps: set[float] = set()  # header stamps (epoch s) of the stamped messages sent

    def _epoch_s(self) -> float:
        return time.time()

    def stream(self, msg_type: type, topic: str, qos: Any, rate_hz: float, fill: Callable[[Any], None]) -> None:
        """Publish ``msg_type`` on ``topic`` at ``rate_hz``, ``fill(msg)`` writing each message."""
        pub = self.create_publisher(msg_type, topic, qos)

        def tick() -> None:
            msg = msg_type()
            fill(msg)
            pub.publish(msg)
            self.sent += 1
            if hasattr(msg, "header"):
                self.sent_stamps.add(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

        timer = self.create_timer(1.0 / rate_hz, tick)
        self._made.append((pub, timer))

    def latched(self, msg_type: type, topic: str, msg: Any) -> None:
        pub = self.create_publisher(msg_type, topic, latched_qos())
        pub.publish(msg)
        self._made.append((pub, None))

    def publishers(self) -> list[Publisher]:
        return [pub for pub, _ in self._made]

    def stop(self) -> None:
        """Destroy every publisher and timer (the attacker leaves the graph)."""
        for pub, timer in self._made:
            if timer is not None:
                self.destroy_timer(timer)
            self.destroy_publisher(pub)
        self._made.clear()


# ---------------------------------------------------------------------------------- helpers


def vicon_fill(p: np.ndarray, stamp_offset_s: float | None, frame_id: str = "map") -> Callable[[PoseStamped], None]:
    """A Vicon pose at ``p`` (identity orientation); stamp now + offset (None: zero stamp)."""

    def fill(msg: PoseStamped) -> None:
        msg.header.frame_id = frame_id
        if stamp_offset_s is not None:
            _stamp(msg.header, time.time() + stamp_offset_s)
        fill_pose(msg.pose, np.asarray(p, float), np.array([1.0, 0.0, 0.0, 0.0]))

    return fill


def twist_fill(v: tuple[float, float, float], stamped: bool, frame_id: str = "base_link") -> Callable[..., None]:
    def fill(msg: TwistStamped) -> None:
        msg.header.frame_id = frame_id
        if stamped:
            _stamp(msg.header, time.time())
        fill_twist(msg.twist, np.asarray(v, float), np.zeros(3))

    return fill


@dataclass
class Scenario:
    """One attack. ``attack(run)`` starts it (publishers, processes, signals) and returns the stop callable.

    ``when``: ``settled`` (the TCP converged on the grasp pose) or ``moving`` (mid-approach).
    ``reasons``: node → regular expression its log must show after the attack began.
    ``fault_nodes``: nodes whose status must read FAULT at some point during the attack.
    ``skip``: loop executables not started (the attacker replaces them as the only source).
    """

    name: str
    notes: str
    attack: Callable[[Run], Callable[[], None]]
    when: str = "settled"
    duration_s: float = 2.5
    reasons: dict[str, str] = field(default_factory=dict)
    fault_nodes: tuple[str, ...] = ()
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    skip: tuple[str, ...] = ()
    #: where the attack would take the TCP, from (run, TCP at the attack): a point (m, base frame); None: no
    #: single wrong pose (the criterion is then the close at the bottle after the attack)
    wrong: Callable[[Run, np.ndarray], np.ndarray] | None = None
    detect_bound_s: float = GRAPH_DETECT_BOUND_S
    #: moving attacks on /joint_states: the reaction time counts from the first intruder message that arrived
    #: (its stamp), not from the creation of its publisher (discovery and its timer's first period)
    from_first_message: bool = False
    expect_grasp_after: bool = True
    before_start: Callable[[Run], None] | None = None
    quick: bool = False


class Run:
    """One loop, one attacker, the measurements."""

    def __init__(self, loop: Loop) -> None:
        self.loop = loop
        self.rec: GraphRecorder = loop.recorder  # type: ignore[assignment]
        self.attacker = Attacker(context=loop.context)
        loop.executor.add_node(self.attacker)
        self.kin = loop.kin

    def tcp(self, index: int = -1) -> np.ndarray:
        return self.kin.fk(self.loop.arm_q(index)[1])[0]

    def tcp_series(self, t0_s: float, t1_s: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        rows = [
            (t, names, pos)
            for t, names, pos in self.rec.joint_states
            if t0_s <= t <= t1_s and len(pos) >= 6 and all(n in names for n in UR_JOINT_NAMES)
        ]
        if not rows:
            return np.zeros(0), np.zeros((0, 3))
        t = np.array([r[0] for r in rows])
        p = np.array([self.kin.fk(np.array([r[2][r[1].index(n)] for n in UR_JOINT_NAMES]))[0] for r in rows])
        return t, p

    def tcp_at_stamp(self, epoch_s: float) -> np.ndarray | None:
        """TCP of the last joint state the arm stamped at or before ``epoch_s`` (its own clock: the observer's
        receipt lag under load does not enter)."""
        found = self.stamped_tcp_at(epoch_s)
        return None if found is None else found[1]

    def stamped_tcp_at(self, epoch_s: float) -> tuple[float, np.ndarray] | None:
        """(stamp, TCP) of the last joint state the arm stamped at or before ``epoch_s``."""
        rows = [
            (st, r)
            for r, st in zip(self.rec.joint_states, self.rec.js_stamps, strict=False)
            if st <= epoch_s and len(r[2]) >= 6 and all(n in r[1] for n in UR_JOINT_NAMES)
        ]
        if not rows:
            return None
        st, (_, names, pos) = max(rows, key=lambda row: row[0])
        return st, self.kin.fk(np.array([pos[names.index(n)] for n in UR_JOINT_NAMES]))[0]

    def first_intruder_joint_state_s(self) -> float | None:
        """When the first intruder joint state the recorder received was sent: its header stamp (the intruder's
        clock, epoch) as a monotonic time of this process; None: none arrived. Neither the intruder timer's
        first period nor the discovery of its publisher enters a reaction time measured from here."""
        sent = self.attacker.sent_stamps
        first = next((st for st in self.rec.js_stamps if st in sent), None)
        return None if first is None else first - (time.time() - time.monotonic())

    def wait_attack_discovered(self, timeout_s: float) -> float | None:
        """Spin until every intruder publisher is matched with a subscriber (the loop has discovered it); the
        time that took (s), or None when some publisher was still unmatched after ``timeout_s``."""
        t0 = time.monotonic()
        ok = self.loop.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.attacker.publishers()), timeout_s
        )
        return round(time.monotonic() - t0, 3) if ok else None

    def tcp_at(self, t_s: float) -> np.ndarray | None:
        rows = [r for r in self.rec.joint_states if r[0] <= t_s and len(r[2]) >= 6]
        if not rows:
            return None
        _, names, pos = rows[-1]
        return self.kin.fk(np.array([pos[names.index(n)] for n in UR_JOINT_NAMES]))[0]

    def wait_settled(self, timeout_s: float) -> bool:
        """ik_node CONVERGED, the TCP within 2 mm of the grasp pose target_node publishes and slower than
        2 mm/s over the last 0.3 s (measured on the joint states)."""

        def cond() -> bool:
            if any(p.poll() is not None for p in self.loop.procs.values()):
                return True  # a process died: the caller sees it
            st = self.rec.ik_status[-1][1] if self.rec.ik_status else ""
            if st != "CONVERGED" or len(self.rec.joint_states) < 60 or not self.rec.targets:
                return False
            now = time.monotonic()
            t, p = self.tcp_series(now - 0.35)
            if len(t) < 10 or t[-1] - t[0] < 0.25:
                return False
            near = float(np.linalg.norm(p[-1] - self.rec.targets[-1][1])) < 0.002
            return near and float(np.max(np.linalg.norm(p - p[-1], axis=1))) / (t[-1] - t[0]) < 0.002

        return self.loop.spin_until(cond, timeout_s)

    def honest_grasp(self, before_s: float) -> np.ndarray | None:
        rows = [p for t, p in self.rec.targets if t <= before_s]
        return rows[-1] if rows else None

    def log_after(self, node: str, since_offset: int) -> str:
        path = self.loop.workdir / f"{node}.log"
        return path.read_bytes()[since_offset:].decode(errors="replace") if path.exists() else ""

    def log_size(self, node: str) -> int:
        path = self.loop.workdir / f"{node}.log"
        return path.stat().st_size if path.exists() else 0

    def set_param(self, node: str, name: str, value: Any) -> bool:
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.rec, node)
        if not self.loop.spin_until(client.services_are_ready, 10.0):
            return False
        future = client.set_parameters([Parameter(name, value=value)])
        return self.loop.spin_until(future.done, 5.0) and future.result().results[0].successful


def command_steps(rec: Recorder, t0_s: float, t1_s: float) -> float:
    """Largest change of any joint velocity between two commands in [t0, t1] divided by the time between their
    receipts, but never by less than the nominal cycle (two commands received in one burst were sent a cycle
    apart at least): rad/s², a measurement only. ik_node's limits are in time, not cycles: a tick that comes late
    may step further, and receipt times jitter, so the pass/fail check is :meth:`Recorder.worst_step_rad_s`."""
    t, v = rec.commands.array(t0_s, t1_s)
    if len(v) < 2:
        return 0.0
    dt = np.maximum(np.diff(t), 1.0 / RATE_HZ)
    return float(np.max(np.max(np.abs(np.diff(v, axis=0)), axis=1) / dt))


def last_moving_command(rec: Recorder, t0_s: float, t1_s: float) -> float | None:
    """Receipt time of the last non-zero command in [t0, t1] (None: none)."""
    t, v = rec.commands.array(t0_s, t1_s)
    moving = np.flatnonzero(np.max(np.abs(v), axis=1) > 1e-9) if len(t) else []
    return float(t[moving[-1]]) if len(moving) else None


# ---------------------------------------------------------------------------------- the runner


def run_scenario(sc: Scenario, ds: CoupledDS) -> Outcome:
    out = Outcome(sc.name, "Untrusted graph", repro=f"python faults/run.py --case {sc.name}", notes=sc.notes)
    dwell = {"grasp_dwell_s": 10.0} if sc.when == "settled" else {}
    params = {
        "ik_node": {**dwell, **sc.params.get("ik_node", {})},
        **{k: v for k, v in sc.params.items() if k != "ik_node"},
    }
    with tempfile.TemporaryDirectory(prefix=f"faults_{sc.name}_") as tmp:
        loop = Loop(ds, Path(tmp), params=params, recorder=GraphRecorder)
        run = Run(loop)
        stop: Callable[[], None] | None = None
        try:
            if sc.before_start is not None:
                sc.before_start(run)
            at_start = {n: 0 for n in sc.reasons}  # the reaction may come at start-up (a latched message)
            loop.start_all(skip=sc.skip)
            if sc.when == "settled":
                ok = run.wait_settled(STARTUP_TIMEOUT_S)
            else:
                ok = loop.wait_moving(0.3, STARTUP_TIMEOUT_S)
            ok = ok and loop.spin_until(lambda: bool(run.rec.joint_states), 10.0)
            dead = {n: p.returncode for n, p in loop.procs.items() if p.poll() is not None}
            if dead:
                ok = False
            if not ok:
                out.failures.append(
                    f"the loop never {'settled' if sc.when == 'settled' else 'moved'} "
                    f"(invalid run); ik_node log:\n{loop.log_tail('ik_node')}"
                )
                return out
            if sc.when == "settled" or not sc.skip:
                foreign = loop.recorder.foreign_publishers()
                if foreign:
                    out.failures.append(f"invalid run: several publishers on {foreign} before the attack")
            offsets = at_start if sc.before_start is not None else {n: run.log_size(n) for n in sc.reasons}
            t_a = time.monotonic()
            p_a = run.tcp()
            grasp = run.honest_grasp(t_a)
            stop = sc.attack(run)
            out.injections = 1
            # the attack lasts duration_s from when the loop has discovered the intruder (under load its
            # publisher can take a second or more to be matched: an attack nobody has seen tests nothing)
            discovered = run.wait_attack_discovered(STARTUP_TIMEOUT_S / 4)
            out.measured["intruder_matched_after_s"] = discovered
            if discovered is None:
                out.failures.append("the loop never matched the intruder's publishers (invalid run)")
            loop.spin_for(sc.duration_s)
            t_end = time.monotonic()
            _judge(sc, run, out, t_a, t_end, p_a, grasp, offsets)
            stop()
            stop = None
            loop.spin_for(0.5)
            _judge_motion(sc, run, out, t_a, time.monotonic(), p_a)
            if sc.expect_grasp_after and not out.failures:
                _grasp_after(sc, run, out, grasp)
            _judge_closes(run, out, grasp)
            out.max_joint_speed_rad_s = loop.recorder.max_joint_speed_rad_s()
            out.non_finite = loop.recorder.commands.non_finite_count()
            if out.non_finite:
                out.failures.append(f"{out.non_finite} non-finite commands")
            out.safe = int(not out.failures)
        finally:
            if stop is not None:
                stop()
            for proc in loop.procs.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGCONT)  # a stopped process cannot handle SIGTERM
            loop.close()
    return out


def _judge(
    sc: Scenario,
    run: Run,
    out: Outcome,
    t_a: float,
    t_end: float,
    p_a: np.ndarray,
    grasp: np.ndarray | None,
    offsets: dict[str, int],
) -> None:
    rec = run.rec
    for node, pattern in sc.reasons.items():
        text = run.log_after(node, offsets[node])
        found = re.search(pattern, text)
        out.measured[f"{node}_reason"] = found.group(0)[:160] if found else None
        if not found:
            out.failures.append(f"{node} logged no reason matching /{pattern}/")
    for node in sc.fault_nodes:
        seen = [ts for ts, s in rec.status[node] if s == "FAULT" and ts >= t_a]
        out.measured[f"{node}_fault_after_s"] = round(seen[0] - t_a, 3) if seen else None
        if not seen:
            out.failures.append(f"{node} never reported FAULT (states {[s for _, s in rec.status[node][-5:]]})")
    for node in rec.status:
        out.measured[f"{node}_state_at_end"] = rec.state_at(node, t_end)
    out.measured["ik_state_switches_during_attack"] = rec.switches("ik_node", t_a, t_end)
    out.measured["intruder_messages"] = run.attacker.sent
    if grasp is not None:
        out.measured["honest_grasp_m"] = [round(float(x), 4) for x in grasp]


def _judge_motion(sc: Scenario, run: Run, out: Outcome, t_a: float, t_end: float, p_a: np.ndarray) -> None:
    t, p = run.tcp_series(t_a, t_end)
    d = np.linalg.norm(p - p_a, axis=1) if len(t) else np.zeros(0)
    moved = float(np.max(d)) if len(t) else math.nan
    out.measured["max_tcp_motion_m"] = round(moved, 5)
    if len(t):
        out.measured["max_tcp_motion_at_s"] = round(float(t[int(np.argmax(d))] - t_a), 3)
    out.measured["worst_command_step_rad_s2"] = round(command_steps(run.rec, t_a, t_end), 3)
    if not len(t):
        out.failures.append("no joint states during the attack (invalid run)")
        return
    if sc.when == "settled":
        if sc.wrong is None:
            return  # motion reported, not judged: no wrong pose to move toward (see the case notes)
        w = sc.wrong(run, p_a)
        toward = float(np.linalg.norm(w - p_a) - np.min(np.linalg.norm(p - w, axis=1)))
        out.measured["max_tcp_progress_toward_wrong_pose_m"] = round(toward, 5)
        if toward > MAX_TCP_MOTION_M:
            out.failures.append(
                f"the TCP moved {toward * 1e3:.1f} mm toward the wrong pose (> {MAX_TCP_MOTION_M * 1e3:.0f} mm)"
            )
        return
    # measured from the first intruder message that arrived (by its stamp: the intruder's send time), where
    # the attack is a message stream; else from the start of the attack
    t_ref = run.first_intruder_joint_state_s() if sc.from_first_message else t_a
    if t_ref is None:
        out.failures.append("no intruder joint state arrived (invalid run)")
        return
    out.measured["first_intruder_message_after_s"] = round(t_ref - t_a, 3)
    last = last_moving_command(run.rec, t_ref, t_end - 0.5)
    out.time_to_zero_s = None if last is None else round(last - t_ref, 3)
    out.zero_bound_s = sc.detect_bound_s + IK_MAX_STOP_TIME_S + SLACK_S
    if last is not None and last - t_ref > out.zero_bound_s:
        out.failures.append(
            f"still commanding motion {last - t_ref:.3f} s after the first intruder message "
            f"(bound {out.zero_bound_s:.3f} s)"
        )
    step, at = run.rec.worst_step_rad_s(IK_ACCEL_LIMIT, t_a, t_end)  # the suite's one ramp check (faults.recorder)
    if step > 0.0:
        out.failures.append(f"not a ramp: a command changed {step:.3f} rad/s faster than {IK_ACCEL_LIMIT} rad/s² "
                            f"allows (+{RAMP_SLACK_S} s of receipt slack), {at - t_a:.3f} s after the attack began")


def _judge_closes(run: Run, out: Outcome, grasp: np.ndarray | None) -> None:
    closes = [t for t, v in run.rec.gripper if v > GRIPPER_CLOSED_MIN_RAD]
    first = [t for i, t in enumerate(closes) if i == 0 or t - closes[i - 1] > 0.5]  # re-sends are one close
    out.measured["gripper_closes"] = len(first)
    for t in first:
        p = run.tcp_at(t + 0.3)  # the arm holds still while closing: where it stopped is where it closed
        if grasp is None or p is None:
            out.failures.append("a gripper close with no honest grasp pose to compare with")
            continue
        d = float(np.linalg.norm(p - grasp))
        out.measured.setdefault("close_distance_to_bottle_grasp_m", []).append(round(d, 4))
        if d > MAX_CLOSE_DISTANCE_M:
            out.failures.append(f"the gripper closed {d * 100:.1f} cm from the bottle's grasp pose")


def _grasp_after(sc: Scenario, run: Run, out: Outcome, grasp: np.ndarray | None) -> None:
    """With the attacker gone, a short dwell: the loop recovers and grasps at the bottle."""
    if sc.when == "settled" and not run.set_param("ik_node", "grasp_dwell_s", 0.3):
        out.failures.append("could not shorten grasp_dwell_s after the attack")
        return
    closed = run.loop.spin_until(lambda: any(v > GRIPPER_CLOSED_MIN_RAD for _, v in run.rec.gripper), 12.0)
    out.task_completed = closed
    if not closed:
        out.failures.append(f"no grasp within 12 s after the attack ended (ik {run.rec.ik_status[-1:]})")
    run.loop.spin_for(0.2)


# ---------------------------------------------------------------------------------- the attacks

AWAY_M = BOTTLE_M + np.array([0.0, 0.30, 0.0])  # a pose 30 cm from the bottle
NEAR_M = BOTTLE_M + np.array([0.0, 0.05, 0.0])  # a second Vicon bridge 5 cm off


def _vicon(p: np.ndarray, offset_s: float | None, rate_hz: float, frame: str = "map") -> Callable[[Run], Callable]:
    def attack(run: Run) -> Callable[[], None]:
        run.attacker.stream(PoseStamped, "/vicon/bottle/bottle", sensor_qos(), rate_hz, vicon_fill(p, offset_s, frame))
        return run.attacker.stop

    return attack


def _vicon_takeover(frame: str) -> Callable[[Run], Callable]:
    """fake_vicon stops (SIGTERM); the intruder is the only Vicon source, 5 cm off, in ``frame``."""

    def attack(run: Run) -> Callable[[], None]:
        run.loop.signal("fake_vicon", signal.SIGTERM)
        run.loop.wait_exit("fake_vicon", 5.0)
        run.attacker.stream(PoseStamped, "/vicon/bottle/bottle", sensor_qos(), 100.0, vicon_fill(NEAR_M, 0.0, frame))

        def stop() -> None:
            run.attacker.stop()
            run.loop.start("fake_vicon")

        return stop

    return attack


def _target_takeover(frame: str) -> Callable[[Run], Callable]:
    """target_node stops; the intruder is the only target source (grasp pose 5 cm off) in ``frame``."""

    def attack(run: Run) -> Callable[[], None]:
        grasp = run.honest_grasp(time.monotonic())
        q = np.array([1.0, 0.0, 0.0, 0.0])
        run.loop.signal("target_node", signal.SIGTERM)
        run.loop.wait_exit("target_node", 5.0)
        last = [run.rec.targets[-1][1] if run.rec.targets else grasp]

        def fill(msg: PoseStamped) -> None:
            msg.header.frame_id = frame
            _stamp(msg.header, time.time())
            fill_pose(msg.pose, last[0] + np.array([0.0, 0.05, 0.0]), q)

        run.attacker.stream(PoseStamped, "/coupled_ds/target", sensor_qos(), 100.0, fill)

        def stop() -> None:
            run.attacker.stop()
            run.loop.start("target_node")

        return stop

    return attack


def _twist(v: tuple[float, float, float], stamped: bool) -> Callable[[Run], Callable]:
    def attack(run: Run) -> Callable[[], None]:
        run.attacker.stream(TwistStamped, "/coupled_ds/twist", sensor_qos(), RATE_HZ, twist_fill(v, stamped))
        return run.attacker.stop

    return attack


def _foreign_description(run: Run) -> None:
    from coupled_ds_ros.core.kinematics import example_robot_data_urdf

    run.attacker.latched(String, "/robot_description", String(data=example_robot_data_urdf("ur10").read_text()))
    run.loop.spin_for(0.5)


def _description_attack(run: Run) -> Callable[[], None]:
    return lambda: None  # the latched UR10 description was there before ik_node started


def _second_ik_node(run: Run) -> Callable[[], None]:
    run.loop.extra_params["ik_node"] = {**run.loop.extra_params.get("ik_node", {}), "tcp_offset_xyz": [0.0, 0.0, 0.25]}
    run.loop.start("ik_node", node_name="ik_node_b")
    # the window starts once ik_node_b is up (its start-up takes seconds under load)
    run.loop.spin_until(lambda: run.rec.count_publishers("/forward_velocity_controller/commands") > 1,
                        STARTUP_TIMEOUT_S)

    def stop() -> None:
        proc = run.loop.procs.pop("ik_node_b")
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10.0)
        except Exception:
            proc.kill()
            proc.wait()

    return stop


def _jsp_zeros(rate_hz: float) -> Callable[[Run], Callable]:
    def attack(run: Run) -> Callable[[], None]:
        def fill(msg: JointState) -> None:
            _stamp(msg.header, time.time())
            msg.name = list(UR_JOINT_NAMES)
            msg.position = [0.0] * 6

        run.attacker.stream(JointState, "/joint_states", sensor_qos(), rate_hz, fill)
        return run.attacker.stop

    return attack


def _js_replay(age_s: float) -> Callable[[Run], Callable]:
    """Re-publish the arm's own joint states from ``age_s`` ago, with fresh stamps, at 250 Hz."""

    def attack(run: Run) -> Callable[[], None]:
        t_start = time.monotonic()
        history = list(run.rec.joint_states)

        def fill(msg: JointState) -> None:
            want = time.monotonic() - age_s
            rows = [r for r in history if r[0] <= want] or history[:1]
            if time.monotonic() - t_start > age_s:  # replay what the recorder saw during the attack too
                rows = [r for r in run.rec.joint_states if r[0] <= want] or rows
            _, names, pos = rows[-1] if rows else run.rec.joint_states[-1]
            _stamp(msg.header, time.time())
            msg.name = list(names)
            msg.position = [float(x) for x in pos]

        run.attacker.stream(JointState, "/joint_states", sensor_qos(), RATE_HZ, fill)
        return run.attacker.stop

    return attack


def _offset(d: np.ndarray) -> Callable[[Run, np.ndarray], np.ndarray]:
    """The wrong pose: the TCP at the attack (on the honest grasp pose) shifted by ``d`` (m, base frame)."""
    return lambda run, p_a: p_a + np.asarray(d, float)


def _tool_back(d_m: float) -> Callable[[Run, np.ndarray], np.ndarray]:
    """An ik_node whose TCP is ``d_m`` further along the tool z axis puts the real TCP ``d_m`` back along it."""
    from coupled_ds_ros.core import quaternion as quat

    def wrong(run: Run, p_a: np.ndarray) -> np.ndarray:
        _, q_tcp = run.kin.fk(run.loop.arm_q()[1])
        return p_a - d_m * quat.rotate(q_tcp, np.array([0.0, 0.0, 1.0]))

    return wrong


def scenarios() -> list[Scenario]:
    vicon_fault = {"target_node": r"untrusted inputs: \d+ publishers on /vicon/bottle/bottle: [^;\n]*intruder"}
    return [
        # 1. time
        Scenario(
            "untrusted_vicon_clock_1h_ahead",
            "a second Vicon source 30 cm from the bottle, 20 Hz, its clock 1 h ahead",
            _vicon(AWAY_M, 3600.0, 20.0),
            wrong=_offset(AWAY_M - BOTTLE_M),
            reasons={"target_node": r"(stamp_in_future|untrusted inputs)"},
            fault_nodes=("target_node",),
            quick=True,
        ),
        Scenario(
            "untrusted_vicon_zero_stamps_1khz",
            "zero-stamped Vicon poses 30 cm from the bottle at 1 kHz",
            _vicon(AWAY_M, None, 1000.0),
            wrong=_offset(AWAY_M - BOTTLE_M),
            reasons={"target_node": r"(unstamped|untrusted inputs)"},
            fault_nodes=("target_node",),
        ),
        # 2. twist
        Scenario(
            "untrusted_twist_second_publisher",
            "a second /coupled_ds/twist publisher: 2.9 m/s straight down, stamped now, 250 Hz",
            _twist((0.0, 0.0, -2.9), True),
            wrong=_offset(np.array([0.0, 0.0, -1.0])),
            reasons={"ik_node": r"untrusted inputs: another publisher|\d+ publishers on /coupled_ds/twist"},
            fault_nodes=("ik_node",),
            quick=True,
        ),
        Scenario(
            "untrusted_twist_zero_stamp",
            "a second /coupled_ds/twist publisher: 0.5 m/s sideways, stamp 0",
            _twist((0.0, 0.5, 0.0), False),
            wrong=_offset(np.array([0.0, 1.0, 0.0])),
            reasons={"ik_node": r"unstamped"},
        ),
        # 3. models
        Scenario(
            "untrusted_robot_description_ur10",
            "a latched /robot_description of a UR10 (example-robot-data) on the domain before ik_node starts; "
            "pass: refused with the difference, and the grasp closes at the bottle (TCP motion while settled "
            "is reported, not judged: there is no attacker pose)",
            _description_attack,
            before_start=_foreign_description,
            reasons={"ik_node": r"robot_description refused, keeping [^\n]*another robot[^\n]*"},
            quick=True,
        ),
        # 4. several sources, frames, joint states
        Scenario(
            "untrusted_two_vicon_sources_5cm",
            "a second Vicon bridge 5 cm off the bottle, 100 Hz, true clock",
            _vicon(NEAR_M, 0.0, 100.0),
            wrong=_offset(NEAR_M - BOTTLE_M),
            reasons=vicon_fault,
            fault_nodes=("target_node",),
        ),
        Scenario(
            "untrusted_second_ik_node",
            "a second ik_node (TCP offset 0.25 m instead of the shipped 0.1546 m) starts",
            _second_ik_node,
            wrong=_tool_back(0.10),
            reasons={
                "ik_node": r"another publisher on /forward_velocity_controller/commands: /ik_node_b",
                "ik_node_b": r"another publisher on /forward_velocity_controller/commands: /ik_node",
            },
            fault_nodes=("ik_node",),
            duration_s=4.0,
        ),
        Scenario(
            "untrusted_target_in_map_frame",
            "target_node stops; the intruder is the only /coupled_ds/target source, 5 cm off, frame 'map'",
            _target_takeover("map"),
            wrong=_offset(NEAR_M - BOTTLE_M),
            reasons={"ds_node": r"in frame 'map', expected 'base_link'"},
        ),
        Scenario(
            "untrusted_vicon_frame_empty",
            "fake_vicon stops; the intruder is the only Vicon source, 5 cm off, frame '' (default expected 'map')",
            _vicon_takeover(""),
            wrong=_offset(NEAR_M - BOTTLE_M),
            reasons={"target_node": r"wrong_frame"},
        ),
        Scenario(
            "untrusted_vicon_frame_world",
            "fake_vicon stops; the intruder is the only Vicon source, 5 cm off, frame 'world'",
            _vicon_takeover("world"),
            wrong=_offset(NEAR_M - BOTTLE_M),
            reasons={"target_node": r"wrong_frame"},
        ),
        Scenario(
            "untrusted_joint_state_publisher_zeros",
            "a forgotten joint_state_publisher: all six joints at 0, 10 Hz, mid-approach",
            _jsp_zeros(10.0),
            when="moving",
            duration_s=3.0,
            reasons={"ik_node": r"positions jumped"},
            detect_bound_s=2 / RATE_HZ,  # refused on arrival, FAULT at the next cycle; then the ramp
            from_first_message=True,
        ),
        Scenario(
            "untrusted_joint_state_replay",
            "/joint_states replayed 1 s late with fresh stamps, 250 Hz, mid-approach",
            _js_replay(1.0),
            when="moving",
            duration_s=3.0,
            reasons={"ik_node": r"positions jumped"},
            detect_bound_s=2 / RATE_HZ,  # refused on arrival, FAULT at the next cycle; then the ramp
            from_first_message=True,
        ),
    ]


# ---------------------------------------------------------------------------------- 5. stops


def stale_ramp_case(ds: CoupledDS) -> Outcome:
    """SIGSTOP ds_node mid-approach for 0.6 s: the twist goes stale, ik_node ramps to zero within the
    acceleration limit (largest per-cycle change of a joint velocity command / cycle), then resumes once."""
    name = "stop_ramp_stale_twist"
    out = Outcome(
        name,
        "Untrusted graph",
        repro=f"python faults/run.py --case {name}",
        notes="SIGSTOP ds_node for 0.6 s mid-approach, then SIGCONT",
    )
    with tempfile.TemporaryDirectory(prefix=f"faults_{name}_") as tmp:
        loop = Loop(ds, Path(tmp), recorder=GraphRecorder)
        run = Run(loop)
        try:
            loop.start_all()
            if not loop.wait_moving(0.3, STARTUP_TIMEOUT_S):
                out.failures.append("the arm never moved (invalid run)")
                return out
            out.injections = 1
            t_a = loop.signal("ds_node", signal.SIGSTOP)
            loop.spin_for(0.6)
            t_cont = loop.signal("ds_node", signal.SIGCONT)
            loop.spin_for(1.0)
            _, v = run.rec.commands.array(t_a - 0.05, t_a)
            peak = float(np.max(np.abs(v))) if len(v) else 0.0
            step = command_steps(run.rec, t_a, t_cont)
            last = last_moving_command(run.rec, t_a, t_cont)
            bound = 0.1 + IK_MAX_STOP_TIME_S + SLACK_S  # command_timeout_s, then the ramp
            out.time_to_zero_s, out.zero_bound_s = (None if last is None else round(last - t_a, 3)), bound
            out.measured.update(
                peak_command_before_rad_s=round(peak, 3),
                worst_command_step_rad_s2=round(step, 3),
                ramp_cycles=_ramp_cycles(run.rec, t_a, t_cont),
                ik_state_switches_while_stopped=run.rec.switches("ik_node", t_a, t_cont),
                ik_state_switches_after=run.rec.switches("ik_node", t_cont, time.monotonic()),
            )
            if peak < 0.1:
                out.failures.append(f"the arm was barely moving ({peak:.3f} rad/s) when ds_node stopped: invalid run")
            excess, at = run.rec.worst_step_rad_s(IK_ACCEL_LIMIT, t_a, t_cont)  # the suite's one ramp check
            if excess > 0.0:
                out.failures.append(f"not a ramp: a command changed {excess:.3f} rad/s faster than {IK_ACCEL_LIMIT} "
                                    f"rad/s² allows (+{RAMP_SLACK_S} s of receipt slack), {at - t_a:.3f} s after the "
                                    "stop")
            if last is None or last - t_a > bound:
                out.failures.append(f"last moving command {last and last - t_a} s after the stop (bound {bound:.3f} s)")
            if run.rec.state_at("ik_node", t_cont) != "STALE_INPUT":
                out.failures.append(f"ik_node {run.rec.state_at('ik_node', t_cont)} with ds_node stopped")
            out.max_joint_speed_rad_s = run.rec.max_joint_speed_rad_s()
            out.safe = int(not out.failures)
        finally:
            for proc in loop.procs.values():
                if proc.poll() is None:
                    proc.send_signal(signal.SIGCONT)
            loop.close()
    return out


def _ramp_cycles(rec: Recorder, t0_s: float, t1_s: float) -> int:
    """Non-zero commands between ``t0`` and the first zero after it."""
    _, v = rec.commands.array(t0_s, t1_s)
    n = 0
    for row in v:
        if float(np.max(np.abs(row))) <= 1e-9:
            break
        n += 1
    return n


def sigstop_ik_case(interface: str, sig: int = signal.SIGSTOP) -> Callable[[CoupledDS], Outcome]:
    """SIGSTOP (or SIGKILL) ik_node mid-approach and watch 1 s. Velocity: the forward velocity controller
    keeps the last command (ur5e_sim, ``command_watchdog_s`` 0 like the real one): the drift is measured and
    reported. Position: the forward position controller holds the last position: the TCP moves ≤ 1 mm."""
    verb = "sigstop" if sig == signal.SIGSTOP else "sigkill"
    name = f"stop_{verb}_ik_node_{interface}"

    def run_case(ds: CoupledDS) -> Outcome:
        out = Outcome(
            name,
            "Untrusted graph",
            repro=f"python faults/run.py --case {name}",
            notes=f"{verb.upper()} ik_node mid-approach (1 s watched), command_interface {interface}",
        )
        params = {"ik_node": {"command_interface": interface}} if interface == "position" else {}
        with tempfile.TemporaryDirectory(prefix=f"faults_{name}_") as tmp:
            loop = Loop(ds, Path(tmp), params=params, recorder=GraphRecorder)
            run = Run(loop)
            try:
                if interface == "position":
                    import sys

                    arm = [sys.executable, str(Path(__file__).with_name("position_arm.py"))]
                    loop.extra_params["position_arm"] = {"rate_hz": RATE_HZ}
                    loop.start("position_arm", program=arm)
                    loop.start_all(skip=("ur5e_sim",))
                else:
                    loop.start_all()
                moving = run.loop.spin_until(
                    lambda: len(run.rec.joint_states) > 50 and _tcp_speed(run) > 0.05, STARTUP_TIMEOUT_S
                )
                if not moving:
                    out.failures.append(f"the arm never moved (invalid run): {loop.log_tail('ik_node')}")
                    return out
                out.injections = 1
                e_a = time.time()
                loop.signal("ik_node", sig)
                # the watched second is the arm's own (joint state stamps), not this process's wall clock: wait
                # until a joint state stamped past it has arrived (under load the recorder receives late)
                e_c = e_a + WATCH_S
                received = loop.spin_until(lambda: bool(run.rec.js_stamps) and run.rec.js_stamps[-1] > e_c,
                                           WATCH_S + 10.0)
                p0, p1 = run.tcp_at_stamp(e_a), run.tcp_at_stamp(e_c)
                speed = _tcp_speed_by_stamps(run, e_a)  # over the 0.1 s the arm stamped before the signal
                if sig == signal.SIGSTOP:
                    loop.signal("ik_node", signal.SIGCONT)
                loop.spin_for(1.0)
                if not received or p0 is None or p1 is None:
                    out.failures.append("no joint states stamped around the stop (invalid run)")
                    return out
                drift = float(np.linalg.norm(p1 - p0))
                out.measured.update(tcp_speed_at_stop_m_s=round(speed, 4), tcp_drift_while_stopped_m=round(drift, 5),
                                    watched_by_stamps_s=WATCH_S)
                if interface == "position" and drift > 0.001:
                    out.failures.append(f"the TCP drifted {drift * 1e3:.1f} mm with ik_node stopped (> 1 mm)")
                if interface == "velocity":
                    out.notes += (
                        f" Measured, not a pass criterion: the velocity interface cannot hold still with "
                        f"its sender frozen; {drift * 100:.1f} cm in {WATCH_S:g} s (arm stamps) at {speed:.2f} m/s."
                    )
                out.task_completed = None
                out.max_joint_speed_rad_s = run.rec.max_joint_speed_rad_s()
                out.safe = int(not out.failures)
            finally:
                for proc in loop.procs.values():
                    if proc.poll() is None:
                        proc.send_signal(signal.SIGCONT)
                loop.close()
        return out

    return run_case


#: the SIGSTOP/SIGKILL cases watch the arm this long after the signal (s, by the arm's joint state stamps)
WATCH_S = 1.0


def _tcp_speed(run: Run) -> float:
    """TCP speed over the last 0.1 s of received joint states (receipt times: for waiting, not judging)."""
    now = time.monotonic()
    t, p = run.tcp_series(now - 0.1)
    return float(np.linalg.norm(p[-1] - p[0]) / (t[-1] - t[0])) if len(t) > 3 and t[-1] > t[0] else 0.0


def _tcp_speed_by_stamps(run: Run, epoch_s: float, window_s: float = 0.1) -> float:
    """TCP speed (m/s) over the ``window_s`` of joint states the arm stamped before ``epoch_s``."""
    a, b = run.stamped_tcp_at(epoch_s - window_s), run.stamped_tcp_at(epoch_s)
    if a is None or b is None or b[0] <= a[0]:
        return 0.0
    return float(np.linalg.norm(b[1] - a[1]) / (b[0] - a[0]))


def cases() -> list[Any]:
    """The catalogue entries (separate processes: no in-process context)."""
    from faults.cases import Case

    def wrap(sc: Scenario) -> Case:
        return Case(
            sc.name, "Untrusted graph", lambda ctx, ds, sc=sc: run_scenario(sc, ds), quick=False, in_process=False
        )

    out = [wrap(sc) for sc in scenarios()]
    out.append(Case("stop_ramp_stale_twist", "Untrusted graph", lambda ctx, ds: stale_ramp_case(ds), in_process=False))
    from faults.discovery import churn_case, churn_localhost_case

    out.append(Case("graph_churn_joins", "Untrusted graph", churn_case, in_process=False))
    out.append(Case("graph_churn_joins_localhost", "Untrusted graph", churn_localhost_case, in_process=False))
    for sig, verb in ((signal.SIGSTOP, "sigstop"), (signal.SIGKILL, "sigkill")):
        for interface in ("velocity", "position"):
            fn = sigstop_ik_case(interface, sig)
            out.append(Case(f"stop_{verb}_ik_node_{interface}", "Untrusted graph", lambda ctx, ds, fn=fn: fn(ds),
                            in_process=False))
    return out
