"""``grasp_controller``: target, DS and IK in one process, on one control timer (what to run on a robot).

The three separate nodes pass the TCP pose ik_node → ds_node → ik_node over DDS between two unsynchronised
timers and compute forward kinematics twice; here one tick of
:class:`~coupled_ds_ros.control.grasp_loop.GraspLoop` (TargetMonitor → DsController → IkSupervisor, see its
docstring) does it all. This node only stores messages, hands them to the loop with its clock, and publishes
what the loop returns; it wires nothing of its own.

Parameters are the three nodes' own, under ``target.``, ``ds.`` and ``ik.`` (``ros2 param set
/grasp_controller ds.max_linear_speed_m_s 0.2``), plus ``rate_hz`` (the one control rate), ``base_frame`` and
the source check; a change is applied with the nodes' own rules (``target_params.reconfigure_monitor``,
``ik_params.reconfigure_supervisor``). Topics are the same relative names as the separate nodes';
``coupled_ds/target``, ``coupled_ds/target_twist``, ``coupled_ds/twist`` and ``coupled_ds/ee_pose`` are
published for monitoring only (every ``monitor_decimation`` ticks: twist and TCP pose on one tick, the
latest Vicon sample's grasp pose and twist, if a new one arrived, half a cycle later, so that no tick
publishes all four and the Vicon callback publishes nothing), ``~/status`` carries the loop's state.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from rclpy.clock import ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.grasp_loop import GraspLoop
from coupled_ds_ros.control.loop_stats import LoopStats
from coupled_ds_ros.control.state import State
from coupled_ds_ros.ros import ds_node as dsn
from coupled_ds_ros.ros import ik_params as ikp
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros import target_params as tgp
from coupled_ds_ros.ros.command_output import CommandOutput
from coupled_ds_ros.ros.conversions import (
    fill_pose,
    fill_twist,
    pose_to_arrays,
    stamp_to_s,
    transform_to_arrays,
)
from coupled_ds_ros.ros.graph_guard import SOURCE_PARAM_SPECS, GraphGuard
from coupled_ds_ros.ros.gripper_backends import make_gripper_backend
from coupled_ds_ros.ros.managed_node import ManagedNode
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec
from coupled_ds_ros.ros.robot_model import RobotModelSource
from coupled_ds_ros.ros.runtime import check_compiled_tick, control_timer, spin_until_shutdown
from coupled_ds_ros.ros.status import StatusReporter

_SHARED = {"rate_hz", "base_frame", "allowed_extra_publishers", "source_check_period_s", "publish_unstamped",
           "status_rate_hz"}


def _group(prefix: str, specs: tuple[ParamSpec, ...]) -> list[ParamSpec]:
    return [dataclasses.replace(s, name=f"{prefix}.{s.name}") for s in specs if s.name not in _SHARED]


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("rate_hz", 500.0, "the control rate: target, DS and IK in one tick", "Hz", 10.0, 2000.0, read_only=True),
    ParamSpec("base_frame", "base_link", "the robot base frame of targets, twists and the TCP", read_only=True),
    ParamSpec("monitor_decimation", 10, "publish the monitoring topics (twist, TCP pose) every n-th tick (10: 50 Hz "
              "at 500 Hz, 100 Hz at 1 kHz; each publication costs ~20-25 µs of the tick)", "", 1, 1000),
    *SOURCE_PARAM_SPECS,
    *_group("target", tgp.PARAMS),
    *_group("ds", dsn.PARAMS),
    *_group("ik", ikp.PARAM_SPECS),
)


def _section(values: dict[str, Any], prefix: str) -> dict[str, Any]:
    """One node's parameter values (prefix stripped) plus the shared ones."""
    out = {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith(prefix + ".")}
    out.update({k: v for k, v in values.items() if "." not in k})
    return out


def _changed_in(changed: set[str], prefix: str) -> set[str]:
    """The names (prefix stripped) of one node's changed parameters, plus the shared ones that changed."""
    return {n.split(".", 1)[1] if n.startswith(prefix + ".") else n for n in changed
            if n.startswith(prefix + ".") or "." not in n}


def _validate(values: dict[str, Any]) -> str | None:
    return tgp.validate(_section(values, "target")) or ikp.validate(_section(values, "ik"))


class GraspController(ManagedNode):
    """See the module docstring. ``ds``: a fitted model given in-process (else ``ds.model_path`` / the demo).

    A managed node (:mod:`coupled_ds_ros.ros.managed_node`): configure loads the model, builds the loop and
    connects the gripper; activate accepts inputs and starts the timer; deactivate ramps the arm to rest and
    holds it (:meth:`IkSupervisor.begin_stop`).
    """

    def __init__(self, ds: Any = None, **kwargs: Any) -> None:
        super().__init__("grasp_controller", **kwargs)
        self._clock_ns = self._make_clock_ns()
        self.params = DeclaredParams(self, PARAMS, _validate, self._on_params_changed)
        self._given_ds = ds
        self.loop: GraspLoop | None = None
        self.sources: GraphGuard | None = None
        self.start_managed()

    def _configure(self) -> None:
        ds = self._given_ds
        v = self.params.values
        self._monitor_decimation = int(v["monitor_decimation"])
        tv, dv, iv = _section(v, "target"), _section(v, "ds"), _section(v, "ik")
        source = "given in-process"
        if ds is None:
            ds, source = dsn.load_or_fit(dv, self.get_logger().warning)
        ds_controller = DsController(ds, DsConfig.from_values(dv))
        if reason := check_compiled_tick(ds_controller.evaluator, v["rate_hz"], self.get_logger()):
            raise ValueError(reason)
        kin = ikp.kinematics_from(iv, *ikp.configured_urdf(iv))
        self._gripper_pub = self.create_publisher(Float64MultiArray, iv["gripper_topic"], io.command_qos())
        self.loop = GraspLoop(tgp.monitor_from(tv), ds_controller,
                              ikp.supervisor_from(iv, kin, make_gripper_backend(self, iv, self._publish_gripper)))
        self.target, self.ds, self.ik = self.loop.target, self.loop.ds, self.loop.ik  # read by diagnostics, tests
        self.stats = LoopStats(1.0 / v["rate_hz"])
        self._base = v["base_frame"]

        self.command = CommandOutput(self, iv["command_interface"], len(iv["joint_names"]))
        cmd_topic = self.command.topic
        self._pub_target = self.create_publisher(PoseStamped, io.TARGET_TOPIC, 10)
        self._pub_target_twist = self.create_publisher(TwistStamped, io.TARGET_TWIST_TOPIC, 10)
        self._target_msg, self._target_twist_msg = PoseStamped(), TwistStamped()
        self._target_msg.header.frame_id = self._target_twist_msg.header.frame_id = self._base
        self._target_pending = False  # a Vicon sample arrived since the target topics were last published
        self._pub_twist = self.create_publisher(TwistStamped, io.TWIST_TOPIC, 10)
        self._twist_msg = TwistStamped()
        self._twist_msg.header.frame_id = self._base
        self._pub_ee = self.create_publisher(PoseStamped, io.EE_POSE_TOPIC, 10)
        self._ee_msg = PoseStamped()
        self._ee_msg.header.frame_id = self._base
        self.status = StatusReporter(self, "ur5e", values=self._diagnostics, initial="WAITING_FOR_TARGET",
                                     input_ages=self._input_ages, grasp_gate=lambda: self.ik.grasp_gate(self._now_s()))

        qos = io.sensor_qos()
        if tv["input_type"] == "transform":
            self.create_subscription(TransformStamped, io.VICON_TOPIC,
                                     self.gated(lambda m: self._on_vicon(m.header, *transform_to_arrays(m.transform))),
                                     qos)
        else:
            self.create_subscription(PoseStamped, io.VICON_TOPIC,
                                     self.gated(lambda m: self._on_vicon(m.header, *pose_to_arrays(m.pose))), qos)
        self.create_subscription(JointState, io.JOINT_STATES_TOPIC, self.gated(self._on_joint_state), qos)
        self.create_service(Trigger, io.REARM_SERVICE, self._on_rearm)
        self.model = RobotModelSource(self, iv, kin, self.ik, lambda: self.loop.ever_moved)
        if v["source_check_period_s"] > 0:  # as ik_node: zeros until a check after discovery settled
            self.ik.require_graph_check(self._now_s())
        self.sources = GraphGuard(self, (io.VICON_TOPIC,),
                                  (cmd_topic, io.TWIST_TOPIC, io.TARGET_TOPIC, io.TARGET_TWIST_TOPIC, io.EE_POSE_TOPIC),
                                  v["allowed_extra_publishers"], v["source_check_period_s"], self.loop.on_source_fault,
                                  on_check=self.ik.on_graph_check, settle_s=iv["startup_graph_wait_s"])
        self._timer = control_timer(self, self.stats.period_s, self._tick)
        self._timer.cancel()  # runs from activate
        self.get_logger().info(
            f"DS {source}; model {kin.source} ({kin.backend} kinematics); {v['rate_hz']:g} Hz "
            f"{iv['command_interface']} commands on {self.resolve_topic_name(cmd_topic)}; "
            f"Vicon {self.resolve_topic_name(io.VICON_TOPIC)}"
        )

    # ------------------------------------------------------------------------------ inputs

    def _now_s(self) -> float:
        return self._clock_ns() * 1e-9

    def _make_clock_ns(self) -> Callable[[], int]:
        """The node clock in ns. ROS system time is CLOCK_REALTIME, which ``time.time_ns`` reads without
        building two rclpy Time objects (~3 µs a read); any other clock (none today: use_sim_time is
        refused) goes through rclpy."""
        clock = self.get_clock()
        if clock.clock_type == ClockType.SYSTEM_TIME:
            return time.time_ns
        return lambda: clock.now().nanoseconds

    def _publish_gripper(self, values: list[float]) -> None:
        self._gripper_pub.publish(Float64MultiArray(data=[float(x) for x in values]))

    def _on_vicon(self, header: Header, p_WO: np.ndarray, q_WO: np.ndarray) -> None:
        now_ns = self._clock_ns()  # one clock read: decisions and the stamps of the two monitoring messages
        result = self.loop.on_vicon(now_ns * 1e-9, header.frame_id, stamp_to_s(header.stamp), p_WO, q_WO)
        if not result.accepted:
            self.get_logger().warning(f"Vicon pose dropped: {result.reason.value}", throttle_duration_sec=1.0)
            return
        target, twist = self._target_msg, self._target_twist_msg  # preallocated, filled in place
        for stamp in (target.header.stamp, twist.header.stamp):
            stamp.sec, stamp.nanosec = divmod(now_ns, 1_000_000_000)
        fill_pose(target.pose, result.p_grasp_base, result.q_grasp_base)
        fill_twist(twist.twist, result.v_grasp_base, result.omega_grasp_base)
        self._target_pending = True  # published by a monitoring tick (not here: this callback delays a tick)

    def _on_joint_state(self, msg: JointState) -> None:
        reason = self.loop.on_joint_state(self._now_s(), msg.name, msg.position, stamp_to_s(msg.header.stamp))
        if reason is not None:
            self.get_logger().warning(f"joint_states refused: {reason}; stopping", throttle_duration_sec=2.0)

    def _on_params_changed(self, changed: set[str]) -> None:
        if self.loop is None or not self.configured:  # applied at the next configure
            return
        v = self.params.values
        dv, iv, tv = _section(v, "ds"), _section(v, "ik"), _section(v, "target")
        self._monitor_decimation = int(v["monitor_decimation"])
        self.ds.config = DsConfig.from_values(dv)
        ikp.reconfigure_supervisor(self.ik, iv, _changed_in(changed, "ik"),
                                   lambda: make_gripper_backend(self, iv, self._publish_gripper))
        if _changed_in(changed, "target"):
            tgp.reconfigure_monitor(self.target, tv)

    # -------------------------------------------------------------------------------- tick

    def _tick(self) -> None:
        if not self.active:  # a cycle already queued when the stop began must not undo the zeros
            return
        wall = time.perf_counter()
        self.stats.start(wall)
        now_ns = self._clock_ns()  # the one clock read of the tick: decisions and monitoring stamps
        out = self.loop.tick(now_ns * 1e-9)
        self.command.publish(out.command)
        self.status.set(out.state.value, out.reason)
        self.status.tick()
        phase = self.stats.ticks % self._monitor_decimation
        if phase == 0:
            self._publish_monitoring(out.twist_base, out.ee_pose, now_ns)
        if phase == self._monitor_decimation // 2 and self._target_pending:  # a tick of its own when n ≥ 2
            self._target_pending = False
            self._pub_target.publish(self._target_msg)
            self._pub_target_twist.publish(self._target_twist_msg)
        self.stats.done(time.perf_counter() - wall)

    def _publish_monitoring(self, twist: np.ndarray, pose: tuple[np.ndarray, np.ndarray] | None,
                            now_ns: int) -> None:
        """Twist and TCP pose, stamped with the tick's clock read (the messages are preallocated)."""
        for stamp in (self._twist_msg.header.stamp, self._ee_msg.header.stamp):
            stamp.sec, stamp.nanosec = divmod(now_ns, 1_000_000_000)
        fill_twist(self._twist_msg.twist, twist[:3], twist[3:])
        self._pub_twist.publish(self._twist_msg)
        if pose is not None:
            fill_pose(self._ee_msg.pose, *pose)
            self._pub_ee.publish(self._ee_msg)

    @property
    def state(self) -> State:
        return self.loop.state

    @property
    def last_command(self) -> np.ndarray:
        """The last joint command published (UR order; rad/s, or rad for the position interface)."""
        return self.command.last_command

    def _input_ages(self) -> dict[str, float]:
        """Seconds since the loop's two inputs were last accepted (inf: never), for ``~/state``."""
        now_s = self._now_s()
        return {"vicon": self.target.staleness.age_s(now_s),
                "joint_states": self.ik.input_ages_s(now_s)["joint_states"]}

    def _diagnostics(self) -> dict[str, Any]:
        now_s = self._now_s()
        ages = {f"{k}_age_s": round(a, 4) for k, a in self.ik.input_ages_s(now_s).items()}
        return {"rate_hz": self.params["rate_hz"], "missed_cycles": self.stats.missed_cycles,
                "late_cycles": self.stats.late_cycles, "ds_state": self.ds.state.value,
                "target_state": self.target.state.value, "target_extrapolating": self.target.extrapolating,
                "target_extrapolations": self.target.extrapolations, "missed_grasps": self.ik.missed_grasps, **ages}

    # --------------------------------------------------------------------- service / shutdown

    def _on_rearm(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.ik.rearm()
        return response

    def _activate(self) -> None:
        self.ik.resume()
        self._timer.reset()

    def _deactivate(self) -> None:
        """Ramp the arm to rest (:meth:`CommandOutput.ramp_to_rest`); the supervisor then holds it."""
        self._timer.cancel()
        self.command.ramp_to_rest(self.loop.ik, self._now_s, 1.0 / self.params["rate_hz"])
        self.status.set(self.loop.state.value, "inactive: holding the arm at rest")

    def _cleanup(self) -> None:
        """Release the gripper (its connection, its worker thread)."""
        if self.loop is not None:
            self.loop.shutdown()


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(GraspController, args)


if __name__ == "__main__":
    sys.exit(main())
