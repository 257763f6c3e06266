"""``grasp_sim``: the whole grasp loop in one process, over real DDS topics, without hardware.

    fake_vicon ──/vicon/bottle/bottle──> target_node ──/coupled_ds/target(+_twist)──> ds_node
    ──/coupled_ds/twist──> ik_node ──/forward_velocity_controller/commands──> ur5e_sim ──/joint_states──┐
          ^                          └──/gripper_controller/commands──> (simulated 2F-85)             │
          └───────────────────────────────── /coupled_ds/ee_pose <── ik_node <─────────────────────────┘

All nodes share one executor (rclpy.experimental.EventsExecutor by default: see make_executor). A
recorder samples the simulator's true state at ``--log-rate-hz`` and writes, to ``--output DIR``:
``report.json``, ``log.csv`` and the paper's Fig. 3 / Fig. 4 (``position.png``, ``orientation.png``: robot
vs grasp pose over time).

``--bag DIR`` also writes a rosbag2 (mcap, or ``--bag-storage sqlite3``) of the main topics
(:data:`BAG_TOPICS`: Vicon, target, twists, joint states, commands, end-effector pose, status,
markers), readable by ``ros2 bag``, Foxglove and PlotJuggler. A recorder node subscribes with
``raw=True`` and only queues the serialised messages; the bag is written after the run, so the
500 Hz loop is not slowed down by the writing.

Scenarios: ``static``, ``carried`` (a person carries the bottle, then puts it down), ``pushed``
(static bottle, the arm is pushed mid-way), ``occluded`` (carried with Vicon gaps), ``noisy``,
``teleport`` and ``paper`` (carried, pushed mid-way, settles, grasped: the seed paper's experiment).

**The table.** The recorder also checks the arm's housings against the table plane (ik_node's
``workspace_min_xyz`` z, the TCP's floor too) with the housing model of
:mod:`coupled_ds_ros.control.link_clearance` (its points and radii): ``report.json`` has the lowest
clearance over the run (``table_clearance``: m, which link, when); a run in which a housing went below the
plane is a collision on a real table, and ``grasp_sim`` exits 1 (``below_table``).

``--physics --seed N``: instead of fake_vicon + ur5e_sim, ``ur5e_mujoco`` (contact physics) runs the
randomised trial N of ``benchmarks/grasp_bench.py`` (carry path, a push as a force, Vicon noise and
dropouts, grasp-offset error) in real time and publishes the Vicon pose on ``vicon/bottle/bottle`` in
frame ``map`` as OPT4SMART's bridge does; the DS is fitted to the side-grasp demonstration (unless
``--model``) and the nodes run their defaults, as the lock-step trials do
(``coupled_ds_ros.sim.mujoco.trial.node_configs``: no override). The run ends
once the outcome is decided (:mod:`coupled_ds_ros.sim.mujoco.outcome`); ``report.json`` has it under
``physics``. The gripper is ik_node's ``topic`` backend, which cannot tell a grasp from a close on
nothing: a missed grasp is lifted empty (``closed_on_nothing``), where the lock-step runner's backend
reports it and ik_node retries.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import Executor, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from coupled_ds_ros.control.grasp_symmetry import nearest_grasp, symmetry_axis
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS
from coupled_ds_ros.core.frames import RigidTransform, compose_grasp_pose
from coupled_ds_ros.ros import realtime
from coupled_ds_ros.ros.ds_node import DsNode
from coupled_ds_ros.ros.ik_node import IkNode
from coupled_ds_ros.ros.target_node import TargetNode, default_values, tracker_config_from
from coupled_ds_ros.sim.fake_vicon import FakeVicon
from coupled_ds_ros.sim.ur5e_sim import Ur5eSim


class _ComposedViews:
    """The composed controller seen through the attributes of the three nodes that the recorder reads."""

    def __init__(self, controller: Any, part: str) -> None:
        self._c, self._part = controller, part

    @classmethod
    def of(cls, controller: Any) -> tuple[Any, Any, Any]:
        return cls(controller, "target"), cls(controller, "ds"), cls(controller, "ik")

    @property
    def state(self) -> State:
        return getattr(self._c, self._part).state

    @property
    def supervisor(self) -> Any:
        return self._c.ik

    @property
    def params(self) -> Any:
        from coupled_ds_ros.ros.grasp_controller import _section

        class _P:
            values = _section(self._c.params.values, self._part)

        return _P

    @property
    def dropped(self) -> Any:
        return self._c.target.tracker.dropped

    missed_cycles = property(lambda self: self._c.stats.missed_cycles)
    late_cycles = property(lambda self: self._c.stats.late_cycles)
    ticks = property(lambda self: self._c.stats.ticks)

    def stop_for_exit(self) -> None:
        if self._part == "ik":
            self._c.stop_for_exit()


def bag_topics() -> tuple[tuple[str, Any], ...]:
    """The topics ``--bag`` records, with their message classes."""
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    from visualization_msgs.msg import MarkerArray

    return (
        ("/vicon/bottle/bottle", PoseStamped),
        ("/coupled_ds/target", PoseStamped),
        ("/coupled_ds/target_twist", TwistStamped),
        ("/coupled_ds/twist", TwistStamped),
        ("/coupled_ds/ee_pose", PoseStamped),
        ("/joint_states", JointState),
        ("/forward_velocity_controller/commands", Float64MultiArray),
        ("/gripper_controller/commands", Float64MultiArray),
        ("/ds_node/status", String),
        ("/ik_node/status", String),
        ("/target_node/status", String),
        ("/coupled_ds/markers", MarkerArray),
    )


#: missed DS cycles are counted from this time on (s): before it, DDS discovery is still going on.
WARMUP_S = 1.0


@dataclass(frozen=True)
class Scenario:
    """What the bottle does (fake_vicon parameters) and when the arm is pushed (TCP, m, base frame)."""

    vicon: dict[str, Any]
    pushes_tcp_m: tuple[tuple[float, tuple[float, float, float]], ...] = ()
    duration_s: float = 20.0
    target: dict[str, Any] = field(default_factory=dict)  # target_node overrides (e.g. a calibration error)


SCENARIOS: dict[str, Scenario] = {
    "static": Scenario({"scenario": "static"}, duration_s=12.0),
    "carried": Scenario({"scenario": "carried", "carry_duration_s": 8.0, "start_delay_s": 0.0}, duration_s=22.0),
    "pushed": Scenario({"scenario": "static"}, ((2.0, (0.06, -0.08, 0.06)),), duration_s=14.0),
    "occluded": Scenario({"scenario": "occluded", "carry_duration_s": 8.0, "start_delay_s": 0.0}, duration_s=22.0),
    "noisy": Scenario({"scenario": "noisy", "carry_duration_s": 6.0}, duration_s=20.0),
    "teleport": Scenario({"scenario": "teleport", "teleport_time_s": 2.0}, duration_s=16.0),
    # The calibration is 4 cm off: the arm converges where the bottle is not, so the gripper closes on
    # nothing (a missed grasp), backs off, tries again and faults after the last attempt.
    "miscalibrated": Scenario({"scenario": "static"}, duration_s=30.0, target={"world_to_base_xyz": [0.0, 0.04, 0.0]}),
    "paper": Scenario(
        {"scenario": "carried", "carry_duration_s": 10.0, "start_delay_s": 0.0}, ((6.0, (0.0, 0.10, 0.06)),), 26.0
    ),
}

LOG_COLUMNS = (
    "t", "ee_x", "ee_y", "ee_z", "ee_qw", "ee_qx", "ee_qy", "ee_qz",
    "grasp_x", "grasp_y", "grasp_z", "grasp_qw", "grasp_qx", "grasp_qy", "grasp_qz",
    "bottle_x", "bottle_y", "bottle_z", "position_error_m", "orientation_error_rad",
    "max_joint_speed_rad_s", "gripper_rad", "ik_state", "ds_state", "target_state",
)  # fmt: skip


@dataclass
class Run:
    """Everything a scenario run produced; ``report`` is what goes to report.json."""

    report: dict[str, Any]
    rows: list[list[Any]] = field(default_factory=list)


class GraspSim:
    """Builds the nodes of one scenario on a context, runs them, and records what happened.

    Args:
        scenario: a key of :data:`SCENARIOS`.
        ds: a fitted DS (default: ds_node fits the default demonstration).
        rate_hz: rate of the DS, IK and simulator loops (Hz).
        seed: seed of the bottle motion.
        log_rate_hz: rate of the recorder (Hz).
        context: rclpy context (default: the global one, initialised by the caller).
        executor: see :func:`make_executor`.
        bag: write a rosbag2 of :func:`bag_topics` to this (new) directory (see :meth:`close_bag`).
        bag_storage: ``mcap`` or ``sqlite3``.
        controller: ``nodes`` (target_node, ds_node, ik_node) or ``composed`` (one grasp_controller).
        physics: ``ur5e_mujoco`` running the randomised trial ``seed`` (scenario ``static``: its bottle
            standing at the put-down spot, no push) instead of fake_vicon + ur5e_sim.
        gripper: ``topic`` (the sim's finger joint), ``socket`` (the byte-exact Robotiq URCap fake) or
            ``action`` (the GripperCommand action server fake); the fakes find an object between the fingers
            when the TCP is within 1 cm of the bottle's true grasp pose.
    """

    def __init__(
        self,
        scenario: str,
        ds: CoupledDS | None = None,
        rate_hz: float = 500.0,
        seed: int = 0,
        log_rate_hz: float = 50.0,
        context: Any = None,
        executor: str = "events",
        bag: Path | None = None,
        bag_storage: str = "mcap",
        controller: str = "nodes",
        gripper: str = "topic",
        physics: bool = False,
    ) -> None:
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; choose from {', '.join(SCENARIOS)}")
        self.scenario_name = scenario
        rate_hz = float(rate_hz)
        self.scenario = SCENARIOS[scenario]
        self.physics = physics
        kw = {"context": context} if context is not None else {}
        self.gripper_kind = gripper
        self._urcap = None
        extra_nodes: list[Node] = []
        ik_params: dict[str, Any] = {"rate_hz": rate_hz}
        ds_params: dict[str, Any] = {"rate_hz": rate_hz}
        self.vicon: FakeVicon | None = None
        if physics:
            if gripper != "topic":
                raise ValueError("--physics drives the simulated 2F-85 through the gripper topic (--gripper topic)")
            from coupled_ds_ros.sim.mujoco.trial import default_ds, node_configs, target_overrides_for
            from coupled_ds_ros.sim.ur5e_mujoco import Ur5eMujoco

            physics_scenario = "static" if scenario == "static" else "carried"  # ur5e_mujoco's two
            self.sim: Any = Ur5eMujoco(parameter_overrides=_params({"seed": seed, "scenario": physics_scenario}), **kw)
            spec = self.sim.spec
            # the grasp offset a user sets for the trial's bottle (its diameter), as the lock-step trials set it
            self.scenario = Scenario({}, duration_s=spec.duration_s, target=target_overrides_for(spec))
            ik_params.update(node_configs(spec.lift_m, spec.lift_speed_m_s).ik_overrides)  # none: the defaults
            ds = ds or default_ds("side")
        else:
            vicon = {"seed": seed, **self.scenario.vicon}
            self.vicon = FakeVicon(parameter_overrides=_params(vicon), **kw)
        if gripper == "socket":
            from coupled_ds_ros.sim.fake_urcap import FakeUrcap

            self._urcap = FakeUrcap(object_present=self.object_between_fingers).__enter__()
            ik_params.update(gripper_backend="socket", gripper_host=self._urcap.host, gripper_port=self._urcap.port)
        elif gripper == "action":
            from coupled_ds_ros.sim.fake_gripper_action import FakeGripperActionServer

            extra_nodes.append(FakeGripperActionServer(object_present=self.object_between_fingers, **kw))
            ik_params.update(gripper_backend="action")
        elif gripper != "topic":
            raise ValueError(f"unknown gripper {gripper!r} (topic, socket or action)")
        if controller == "composed":
            from coupled_ds_ros.ros.grasp_controller import GraspController

            grouped = {"rate_hz": rate_hz, **{f"ik.{k}": v for k, v in ik_params.items() if k != "rate_hz"},
                       **{f"ds.{k}": v for k, v in ds_params.items() if k != "rate_hz"},
                       **{f"target.{k}": v for k, v in self.scenario.target.items()}}
            self.controller = GraspController(ds=ds, parameter_overrides=_params(grouped), **kw)
            self.target, self.ds, self.ik = _ComposedViews.of(self.controller)
            control_nodes = [self.controller]
        elif controller == "nodes":
            self.target = TargetNode(parameter_overrides=_params(self.scenario.target), **kw)
            self.ds = DsNode(ds=ds, parameter_overrides=_params(ds_params), **kw)
            self.ik = IkNode(parameter_overrides=_params(ik_params), **kw)
            control_nodes = [self.target, self.ds, self.ik]
        else:
            raise ValueError(f"unknown controller {controller!r} (nodes or composed)")
        if not physics:
            self.sim = Ur5eSim(parameter_overrides=_params({"rate_hz": rate_hz}), **kw)
            for t_s, dp in self.scenario.pushes_tcp_m:
                self.sim.schedule_push(t_s, tcp_m=np.array(dp))
        self.recorder = Node("grasp_sim_recorder", **kw)
        self.nodes = [n for n in (self.vicon, *control_nodes, *extra_nodes, self.sim, self.recorder) if n is not None]
        self.bag_path = Path(bag) if bag is not None else None
        self.bag_recorder = None
        if bag is not None:
            from coupled_ds_ros.tools.bags import BagWriter, TopicRecorder

            # Its own executor in its own thread: the control executor does not serve its ~4000 msg/s.
            self.bag_node = Node("grasp_sim_bag", **kw)
            self.bag_recorder = TopicRecorder(self.bag_node, BagWriter(bag, bag_storage), bag_topics())
            self._bag_executor = make_executor(executor, context)
            self._bag_executor.add_node(self.bag_node)
            self._bag_stop = threading.Event()
            self._bag_thread = threading.Thread(target=self._spin_bag, name="grasp_sim_bag", daemon=True)
            self._bag_thread.start()
        self.executor: Executor = make_executor(executor, context)
        for node in self.nodes:
            self.executor.add_node(node)
        # the true calibration, whatever the scenario gives the node; the grasp the user chose for the object is part
        # of the truth (physics: the offset for the bottle's size)
        truth = {**default_values(), **{k: v for k, v in self.scenario.target.items() if k.startswith("grasp_offset")}}
        cfg = tracker_config_from(truth)
        self._T_bW, self._T_OG = cfg.T_bW, cfg.T_OG
        self._axis_O = symmetry_axis(cfg.symmetry_axis_obj)
        self.rows: list[list[Any]] = []
        self.time_to_grasp_s: float | None = None
        self._missed_at_warmup: int | None = None  # DDS discovery makes the first second irregular
        self.error_at_grasp: tuple[float, float] | None = None  # (m, rad) to the true grasp pose
        from coupled_ds_ros.control.link_clearance import LinkClearance
        from coupled_ds_ros.core.kinematics import ArmKinematics
        from coupled_ds_ros.ros.ik_params import PARAM_SPECS as IK_SPECS

        table_z_m = float(next(p.default for p in IK_SPECS if p.name == "workspace_min_xyz")[2])
        self._housings = LinkClearance(ArmKinematics.from_default(), table_z_m=table_z_m)
        self.table_clearance: dict[str, Any] = {"lowest_m": math.inf, "link": "", "at_s": None,
                                                "table_z_m": table_z_m}
        self._t0 = time.monotonic()
        self.recorder.create_timer(1.0 / log_rate_hz, self._record)

    def object_between_fingers(self) -> bool:
        """Whether the bottle is between the fingers now: the TCP within 1 cm of its true grasp pose."""
        p_G, _, _ = self.true_grasp_pose(time.monotonic() - self._t0)
        return bool(np.linalg.norm(self.sim.tcp_pose()[0] - p_G) < 0.01)

    def true_grasp_pose(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(grasp position, grasp quaternion, bottle position) in the base frame at scenario time t_s
        (physics: the bottle now; the MuJoCo world is the base frame). For a symmetric object (target_node's
        default ``object_symmetry_axis``) the grasp is the member of its family about the axis nearest the
        TCP's orientation now: every member grasps the bottle as well (control/grasp_symmetry)."""
        if self.vicon is None:
            p_O, q_O = self.sim.world.bottle_pose()
            p_bO, q_bO = compose_grasp_pose(self._T_bW, p_O, q_O, RigidTransform.identity())
        else:
            p_WO, q_WO = self.vicon.motion.true_pose_at(t_s)
            p_bO, q_bO = compose_grasp_pose(self._T_bW, p_WO, q_WO, RigidTransform.identity())
        p_G, q_G = nearest_grasp(p_bO, q_bO, self._T_OG, self._axis_O, self.sim.tcp_pose()[1])
        return p_G, q_G, p_bO

    def _record(self) -> None:
        t = time.monotonic() - self._t0
        p_E, q_E = self.sim.tcp_pose()
        p_G, q_G, p_O = self.true_grasp_pose(t)
        err_p = float(np.linalg.norm(p_E - p_G))
        err_q = float(quat.distance(q_E, q_G))
        q_rad = self.sim.world.q_rad if self.physics else self.sim.q_rad  # UR order = the shipped URDF's order
        lowest_m, link = self._housings.lowest(q_rad)
        if lowest_m < self.table_clearance["lowest_m"]:
            self.table_clearance.update(lowest_m=lowest_m, link=link, at_s=round(t, 3))
        if self._missed_at_warmup is None and t >= WARMUP_S:
            self._missed_at_warmup = self.ds.missed_cycles
        if self.time_to_grasp_s is None and self.ik.supervisor.gripper_close_requests > 0:
            self.time_to_grasp_s = t
            self.error_at_grasp = (err_p, err_q)
        self.rows.append([
            round(t, 4), *p_E, *q_E, *p_G, *q_G, *p_O, err_p, err_q, self.sim.max_joint_speed_rad_s,
            self.sim.gripper_position_rad, self.ik.state.value, self.ds.state.value, self.target.state.value,
        ])  # fmt: skip

    def _settled(self) -> bool:
        """GRASPED, or the FAULT after the last missed grasp (a passing FAULT, e.g. at start-up, is not)."""
        state = self.ik.state
        return state is State.GRASPED or (state is State.FAULT and "missed grasp" in self.ik.supervisor.reason)

    def run(self, duration_s: float, stop_after_grasp_s: float = 1.5, progress: bool = True) -> Run:
        """Spin for ``duration_s`` (or until ``stop_after_grasp_s`` after the gripper closed)."""
        self._t0 = time.monotonic()
        self._done_at_s: float | None = None
        next_print = 0.0
        try:
            while True:
                self.executor.spin_once(timeout_sec=0.01)
                t = time.monotonic() - self._t0
                if self.physics:
                    # The trial's budget is simulated time, as in the lock-step runner: on a loaded machine
                    # ur5e_mujoco falls behind the wall clock, and a wall-clock budget cut the 2 s hold of a
                    # lifted bottle short ("slipped", seed 5 of test_mujoco_dds at load 10 on 2 cores).
                    # The wall clock still ends a run that makes no progress.
                    if self.sim.monitor.decided or self.sim.world.time_s >= duration_s or t >= 3.0 * duration_s:
                        break  # decided: success (lifted and held) or a failure class
                elif t >= duration_s:
                    break
                elif self._done_at_s is None and self._settled():
                    self._done_at_s = t  # the outcome is settled (a missed grasp is retried first)
                done_at = self._done_at_s
                if done_at is not None and stop_after_grasp_s >= 0 and t >= done_at + stop_after_grasp_s:
                    break
                if progress and t >= next_print and self.rows:
                    r = self.rows[-1]
                    print(f"t={t:5.1f} s  ik={r[22]:<18} ds={r[23]:<18} target={r[24]:<18} "
                          f"error {r[18] * 100:6.2f} cm {math.degrees(r[19]):6.1f} deg", flush=True)  # fmt: skip
                    next_print += 1.0
        finally:
            self.ik.stop_for_exit()  # zeros, as on a real robot
            self.ds.stop_for_exit()
        return Run(self.report(), self.rows)

    def report(self) -> dict[str, Any]:
        report = self._report()
        if self.physics:
            self.sim.monitor.finish(self.sim.world.time_s)
            report["physics"] = {"seed": self.sim.spec.seed, "sim_time_s": self.sim.world.time_s,
                                 **self.sim.monitor.summary(), "spec": self.sim.spec.describe()}
        return report

    def _report(self) -> dict[str, Any]:
        last = self.rows[-1] if self.rows else None
        ik = self.ik.params.values
        at_grasp = self.error_at_grasp
        # Converged: at the (true) grasp pose when the gripper closed, or at the end if it never did.
        e_p, e_q = at_grasp if at_grasp else ((last[18], last[19]) if last else (math.inf, math.inf))
        return {
            "scenario": self.scenario_name,
            "converged": bool(e_p <= 2 * ik["grasp_position_tolerance_m"]
                              and e_q <= 2 * ik["grasp_orientation_tolerance_rad"]),
            "position_error_at_grasp_m": at_grasp[0] if at_grasp else None,
            "orientation_error_at_grasp_rad": at_grasp[1] if at_grasp else None,
            "grasped": self.ik.state == State.GRASPED,
            "grasp_closed_count": int(self.sim.gripper_close_commands),
            "gripper_close_requests": int(self.ik.supervisor.gripper_close_requests),
            "time_to_grasp_s": self.time_to_grasp_s,
            "final_position_error_m": last[18] if last else None,
            "final_orientation_error_rad": last[19] if last else None,
            "max_joint_speed_rad_s": float(self.sim.max_joint_speed_rad_s),
            "joint_speed_limit_rad_s": float(ik["joint_speed_limit_rad_s"]),
            "joint_accel_limit_rad_s2": float(ik["joint_accel_limit_rad_s2"]),
            "joint_speed_violations": int(self.sim.speed_violations),
            "missed_cycles": int(self.ds.missed_cycles - (self._missed_at_warmup or 0)),
            "missed_cycles_including_startup": int(self.ds.missed_cycles),
            "late_cycles": int(self.ds.late_cycles),
            "ds_ticks": int(self.ds.ticks),
            "pushes_applied": len(self.sim.pushes_applied),
            "vicon_dropped": {k: int(v) for k, v in self.target.dropped.items()},
            "gripper": self.gripper_kind,
            "missed_grasps": int(self.ik.supervisor.missed_grasps),
            "final_state": self.ik.state.value,
            "final_reason": self.ik.supervisor.reason,
            "grasp_gate": self.ik.supervisor.grasp_gate(self.ik.supervisor.last_step_s),
            "duration_s": last[0] if last else 0.0,
            "table_clearance": dict(self.table_clearance),
            "below_table": bool(self.table_clearance["lowest_m"] < 0.0),
        }

    def _spin_bag(self) -> None:
        while not self._bag_stop.is_set():
            try:
                self._bag_executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us: stop recording
                return

    def close_bag(self) -> dict[str, int]:
        """Stop recording, write the queued messages and close the bag; ``{topic: messages written}``."""
        if self.bag_recorder is None:
            return {}
        if not self.bag_recorder.writer.closed:
            self._bag_stop.set()
            self._bag_thread.join(timeout=5.0)
            self.bag_recorder.close()
            self._bag_executor.shutdown(timeout_sec=1.0)
            self.bag_node.destroy_node()
        return dict(self.bag_recorder.writer.counts)

    def destroy(self) -> None:
        self.close_bag()
        if self._urcap is not None:
            self._urcap.__exit__(None, None, None)
        # The executor first: an EventsExecutor keeps a destroyed node's endpoints on the graph until it is
        # shut down (the next run on this domain would see them as second publishers).
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()


EXECUTORS = ("events", "single", "multi")


def make_executor(kind: str, context: Any = None) -> Executor:
    """The executor that serves all nodes of the scenario.

    ``events`` / ``single``: :func:`coupled_ds_ros.ros.realtime.make_executor`'s (rclpy's C++ EventsExecutor,
    which sustains five nodes at 1 kHz each on about half a core here; the Python SingleThreadedExecutor,
    which rebuilds its wait set on every callback and cannot hold 500 Hz with the five nodes of this loop).
    ``multi``: rclpy's MultiThreadedExecutor, for comparison (slower still, GIL-bound).
    """
    if kind == "multi":
        return MultiThreadedExecutor(num_threads=2, **({"context": context} if context is not None else {}))
    if kind in ("events", "single"):
        return realtime.make_executor(context, kind)
    raise ValueError(f"unknown executor {kind!r}; choose from {', '.join(EXECUTORS)}")


def _params(values: dict[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


def write_outputs(run: Run, out_dir: Path) -> list[Path]:
    """report.json, log.csv and the two figures."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(run.report, indent=2) + "\n")
    with (out_dir / "log.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(LOG_COLUMNS)
        writer.writerows(run.rows)
    return [out_dir / "report.json", out_dir / "log.csv", *plot_run(run, out_dir)]


def plot_run(run: Run, out_dir: Path) -> list[Path]:
    """The seed paper's Fig. 3 (positions) and Fig. 4 (orientations) for this run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not run.rows:
        return []
    data = np.array([r[:22] for r in run.rows], dtype=float)
    t = data[:, 0]
    grasp_t = run.report.get("time_to_grasp_s")
    paths = []
    for name, cols, labels, unit in (
        ("position.png", (1, 8), "xyz", "m"),
        ("orientation.png", (4, 11), ("qw", "qx", "qy", "qz"), ""),
    ):
        fig, ax = plt.subplots(figsize=(10, 4.5))
        for k, label in enumerate(labels):
            ax.plot(t, data[:, cols[1] + k], color=f"C{k}", linewidth=3, alpha=0.35)
            ax.plot(t, data[:, cols[0] + k], color=f"C{k}", label=f"{label} robot (thick: grasp pose)")
        if grasp_t is not None:
            ax.axvline(grasp_t, color="k", linestyle="--", label="gripper closes")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(f"[{unit}]" if unit else "quaternion")
        what = "Position" if name.startswith("position") else "Orientation"
        ax.set_title(f"{what} of the robot and of the grasp pose on the bottle ({run.report['scenario']})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=100)
        plt.close(fig)
        paths.append(out_dir / name)
    return paths


def run_scenario(
    scenario: str,
    duration_s: float | None = None,
    rate_hz: float = 500.0,
    seed: int = 0,
    ds: CoupledDS | None = None,
    stop_after_grasp_s: float = 1.5,
    progress: bool = True,
    context: Any = None,
    executor: str = "events",
    bag: Path | None = None,
    bag_storage: str = "mcap",
    controller: str = "nodes",
    gripper: str = "topic",
    physics: bool = False,
) -> Run:
    """Build, run and tear down one scenario (rclpy must be initialised on ``context``).

    With ``bag``, the run's report gets ``bag`` (path) and ``bag_messages`` ({topic: count}).
    """
    sim = GraspSim(scenario, ds=ds, rate_hz=rate_hz, seed=seed, context=context, executor=executor, bag=bag,
                   bag_storage=bag_storage, controller=controller, gripper=gripper, physics=physics)  # fmt: skip
    try:
        run = sim.run(duration_s or sim.scenario.duration_s, stop_after_grasp_s, progress)
        if bag is not None:
            counts = sim.close_bag()
            run.report["bag"] = str(bag)
            run.report["bag_messages"] = counts
        return run
    finally:
        sim.destroy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="grasp_sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="paper", choices=sorted(SCENARIOS))
    parser.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    parser.add_argument("--output", type=Path, default=Path("out/grasp_sim"))
    parser.add_argument("--rate-hz", type=float, default=500.0, help="DS, IK and simulator rate (Hz)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--executor", choices=EXECUTORS, default="events",
                        help="rclpy's EventsExecutor (default), SingleThreadedExecutor or MultiThreadedExecutor")
    parser.add_argument("--model", type=Path, help="fitted model (.npz); default: fit the default demonstration")
    parser.add_argument("--stop-after-grasp", type=float, default=1.5,
                        help="stop this many seconds after the gripper closed (negative: run the full duration)")
    parser.add_argument("--bag", type=Path, help="also write a rosbag2 of the main topics to this (new) directory")
    parser.add_argument("--bag-storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    parser.add_argument("--controller", choices=("nodes", "composed"), default="nodes",
                        help="the three nodes, or the composed grasp_controller (one process, one timer)")
    parser.add_argument("--gripper", choices=("topic", "socket", "action"), default="topic",
                        help="the gripper: the sim's finger topic, the Robotiq URCap socket fake, or the "
                             "GripperCommand action fake")
    parser.add_argument("--physics", action="store_true",
                        help="MuJoCo (ur5e_mujoco) runs the randomised trial --seed instead of fake_vicon + ur5e_sim")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(sys.argv[1:] if argv is None else argv))
    if args.bag is not None and args.bag.exists():
        print(f"grasp_sim: error: {args.bag} already exists (the bag is written to a new directory)", file=sys.stderr)
        return 2
    rclpy.init()
    try:
        ds = None
        if args.model is not None:
            from coupled_ds_ros.core.model_io import load_model

            ds = load_model(args.model)
        what = f"physics trial seed {args.seed}" if args.physics else f"scenario '{args.scenario}'"
        print(f"grasp_sim: {what}, loops at {args.rate_hz:g} Hz, output {args.output}")
        run = run_scenario(args.scenario, args.duration, args.rate_hz, args.seed, ds, args.stop_after_grasp,
                           executor=args.executor, bag=args.bag, bag_storage=args.bag_storage,
                           controller=args.controller, gripper=args.gripper, physics=args.physics)
    except KeyboardInterrupt:
        return 130
    except ValueError as exc:
        print(f"grasp_sim: error: {exc}", file=sys.stderr)
        return 2
    finally:
        rclpy.try_shutdown()
    for path in write_outputs(run, args.output):
        print(f"wrote {path}")
    if args.bag is not None:
        print(f"wrote {args.bag} ({sum(run.report.get('bag_messages', {}).values())} messages)")
    r = run.report
    print(json.dumps(r, indent=2))
    if args.physics:
        o = r["physics"]
        print(f"physics trial seed {args.seed}: " + ("success" if o["success"] else f"{o['failure']}: {o['detail']}"))
        return 0 if o["success"] else 1
    c = r["table_clearance"]
    print(f"lowest arm housing {c['lowest_m'] * 1000:.1f} mm above the table plane ({c['link']}, t = {c['at_s']} s)")
    if r["below_table"]:
        print("grasp_sim: failed: an arm housing went below the table plane (a collision on a real table)")
        return 1
    return 0 if r["grasped"] and r["grasp_closed_count"] == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
