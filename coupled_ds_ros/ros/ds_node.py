"""``ds_node``: evaluates the coupled DS at a fixed rate and publishes the end-effector twist.

A thin adapter around :class:`~coupled_ds_ros.control.ds_controller.DsController` (which holds every
decision: re-anchoring, limits, feedforward, staleness; see its docstring): subscriptions hand each
message to the controller with this node's clock; the timer calls ``step`` and publishes.

Subscribes ``coupled_ds/target``, ``coupled_ds/target_twist``, ``coupled_ds/ee_pose`` (relative names:
a namespace moves them). Publishes ``coupled_ds/twist`` (TwistStamped, ``base_frame``, ``rate_hz``; zeros
while an input is stale), ``~/status`` (std_msgs/String, every cycle) and the RViz markers of
:mod:`coupled_ds_ros.ros.ds_markers`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped

from coupled_ds_ros.control.ds_controller import DsConfig, DsController
from coupled_ds_ros.control.loop_stats import LoopStats
from coupled_ds_ros.control.state import State
from coupled_ds_ros.core import CoupledDS, DSSettings, FitSettings, load_model
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros.conversions import fill_twist, pose_to_arrays, twist_to_arrays
from coupled_ds_ros.ros.ds_markers import DsMarkers
from coupled_ds_ros.ros.graph_guard import SOURCE_PARAM_SPECS, GraphGuard
from coupled_ds_ros.ros.managed_node import ManagedNode
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec
from coupled_ds_ros.ros.runtime import check_compiled_tick, spin_until_shutdown
from coupled_ds_ros.ros.status import StatusReporter

THROTTLE_S = 1.0

PARAMS = (
    ParamSpec("model_path", "", "fitted model (.npz); empty: fit demonstration_path at start-up", read_only=True),
    ParamSpec("demonstration_path", "", "demonstration CSV/npz to fit when model_path is empty; empty: the "
              "shipped default demonstration", read_only=True),
    ParamSpec("fit_iterations", 150, "fitting steps K when fitting at start-up", "", 10, 2000, read_only=True),
    ParamSpec("rate_hz", 500.0, "DS evaluation and twist publishing rate", "Hz", 10.0, 2000.0, read_only=True),
    ParamSpec("base_frame", "base_link", "frame of the target, the end-effector pose and the published twist (the "
              "robot base; the same for every node, so set at start-up only)", read_only=True),
    ParamSpec("target_timeout_s", 0.25, "target older than this is stale", "s", 0.005, 10.0),
    ParamSpec("ee_pose_timeout_s", 0.1, "end-effector pose older than this is stale", "s", 0.002, 10.0),
    ParamSpec("max_linear_speed_m_s", 0.25, "limit of the relative (DS) linear speed", "m/s", 0.0, 2.0),
    ParamSpec("max_angular_speed_rad_s", 1.0, "limit of the relative (DS) angular speed", "rad/s", 0.0, 6.0),
    ParamSpec("use_target_twist", True, "add the target's own twist as feedforward (tracks a moving bottle)"),
    ParamSpec("max_feedforward_linear_m_s", 0.5, "saturation of the target feedforward, linear", "m/s", 0.0, 2.0),
    ParamSpec("max_feedforward_angular_rad_s", 1.5, "saturation of the target feedforward, angular", "rad/s",
              0.0, 6.0),
    ParamSpec("converged_position_m", 0.005, "status CONVERGED within this distance of the grasp", "m", 0.0, 0.5),
    ParamSpec("converged_orientation_rad", 0.05, "status CONVERGED within this angle of the grasp", "rad",
              0.0, math.pi),
    ParamSpec("standoff_m", 0.05, "while the target moves, converge this far behind the grasp pose along the "
              "approach axis (−z of the grasp frame), so open fingers never ride on a carried bottle; 0: off (the "
              "physics benchmark runs this default, docs/grasping.md)", "m", 0.0, 0.5),
    ParamSpec("standoff_speed_m_s", 0.03, "the target moves when its average speed over the last standoff_hold_s "
              "(at least 0.1 s) exceeds this", "m/s", 0.001, 2.0),
    ParamSpec("standoff_hold_s", 0.3, "the target must rest this long before the stand-off shrinks", "s", 0.0, 10.0),
    ParamSpec("standoff_rate_m_s", 0.05, "how fast the stand-off shrinks once the target rests", "m/s", 0.001, 1.0),
    ParamSpec("publish_unstamped", False, "publish geometry_msgs/Twist instead of TwistStamped", read_only=True),
    ParamSpec("markers_rate_hz", 5.0, "RViz markers (predicted path, grasp frame) on coupled_ds/markers; 0: off",
              "Hz", 0.0, 50.0),
    ParamSpec("markers_horizon_s", 2.0, "length of the predicted path", "s", 0.05, 30.0),
    ParamSpec("markers_dt_s", 0.02, "integration step of the predicted path", "s", 0.001, 0.5),
    ParamSpec("field_points_per_axis", 6, "~/publish_field: samples per axis of the grid (n³ arrows)", "", 2, 15),
    ParamSpec("field_extent_factor", 1.3, "~/publish_field: grid size relative to the demonstration's extent", "",
              0.1, 10.0),
    *SOURCE_PARAM_SPECS,
)


def load_or_fit(values: dict[str, Any], warn: Callable[[str], None] = print) -> tuple[CoupledDS, str]:
    """The DS from ``model_path``, or fitted to ``demonstration_path`` (default demonstration) once and then
    loaded from the model cache (:mod:`coupled_ds_ros.core.model_cache`); ``warn`` gets cache problems."""
    if values["model_path"]:
        return load_model(values["model_path"]), f"model {values['model_path']}"
    from coupled_ds_ros.core.model_cache import fit_cached

    demo_path = Path(values["demonstration_path"] or config_file("default_demo.csv"))
    return fit_cached(demo_path, DSSettings(fit=FitSettings(iterations=values["fit_iterations"])), warn=warn)


def _validate(values: dict[str, Any]) -> str | None:
    return None if values["base_frame"] else "base_frame must not be empty"


class DsNode(ManagedNode):
    """Coupled-DS twist at a fixed rate. Accepts ``**kwargs`` of :class:`rclpy.node.Node`.

    A managed node (:mod:`coupled_ds_ros.ros.managed_node`): configure loads (or fits) the model and checks the
    compiled tick; activate accepts inputs and starts the timer; deactivate publishes a zero twist and stops.
    """

    def __init__(self, ds: CoupledDS | None = None, **kwargs: Any) -> None:
        super().__init__("ds_node", **kwargs)
        self.params = DeclaredParams(self, PARAMS, validate=_validate, on_change=self._on_params_changed)
        self._given_ds = ds
        self.controller: DsController | None = None
        self.markers: DsMarkers | None = None
        self.sources: GraphGuard | None = None
        self.start_managed()

    def _configure(self) -> None:
        ds, source = self._given_ds, "given in-process"
        if ds is None:
            ds, source = load_or_fit(self.params.values, self.get_logger().warning)
        self.ds = ds
        self.controller = DsController(ds, DsConfig.from_values(self.params.values))
        if reason := check_compiled_tick(self.controller.evaluator, self.params["rate_hz"], self.get_logger()):
            raise ValueError(reason)
        self.get_logger().info(
            f"DS {source}: Φ1 {ds.phi1.n_steps} steps, Φ2 {ds.phi2.n_steps} steps, "
            f"demonstration {ds.demo.duration_s:.2f} s over {np.linalg.norm(ds.demo.x[0]):.3f} m"
        )
        self.last_twist_base = np.zeros(6)
        self.stats = LoopStats(1.0 / self.params["rate_hz"])

        qos = io.sensor_qos()
        self.create_subscription(PoseStamped, io.TARGET_TOPIC, self.gated(self._on_target), qos)
        self.create_subscription(TwistStamped, io.TARGET_TWIST_TOPIC, self.gated(self._on_target_twist), qos)
        self.create_subscription(PoseStamped, io.EE_POSE_TOPIC, self.gated(self._on_ee_pose), qos)
        self._unstamped = self.params["publish_unstamped"]
        self._twist_msg = Twist() if self._unstamped else TwistStamped()  # reused: no allocation per tick
        self._twist_pub = self.create_publisher(type(self._twist_msg), io.TWIST_TOPIC, 10)
        self.status = StatusReporter(self, "coupled_ds", values=self._diagnostics, initial="WAITING_FOR_TARGET",
                                     input_ages=lambda: self.controller.input_ages_s(self._now_s()))
        self._timer = self.create_timer(self.stats.period_s, self._tick)
        self._timer.cancel()  # runs from activate
        self.markers = DsMarkers(self, self.controller, lambda: self.params.values)
        self.sources = GraphGuard(self, (io.TARGET_TOPIC, io.TARGET_TWIST_TOPIC, io.EE_POSE_TOPIC), (io.TWIST_TOPIC,),
                                  self.params["allowed_extra_publishers"], self.params["source_check_period_s"],
                                  lambda reason: setattr(self.controller, "source_fault", reason))
        self.get_logger().info(
            f"{self.resolve_topic_name(io.TARGET_TOPIC)} + {self.resolve_topic_name(io.EE_POSE_TOPIC)} → "
            f"{self.resolve_topic_name(io.TWIST_TOPIC)} at {self.params['rate_hz']:g} Hz in "
            f"'{self.params['base_frame']}'"
        )

    def _activate(self) -> None:  # inputs held from before a deactivate are judged by their age, as always
        self._timer.reset()

    def _deactivate(self) -> None:
        """Zero twist (three times: one may be lost), so a downstream IK node that still runs stops the arm."""
        self._timer.cancel()
        for _ in range(3):
            self.publish_twist(np.zeros(6))
        self.status.set(self.controller.state.value, "inactive: publishing no twist")

    def _cleanup(self) -> None:
        if self.markers is not None:
            self.markers.stop()
        self.markers = None  # the controller stays: its last state is still read

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _refused(self, what: str, reason: str | None) -> None:
        if reason is not None:
            self.get_logger().warning(f"{what} refused: {reason}", throttle_duration_sec=THROTTLE_S)

    def _on_target(self, msg: PoseStamped) -> None:
        p, q = pose_to_arrays(msg.pose)
        self._refused("target", self.controller.on_target(self._now_s(), msg.header.frame_id, p, q))

    def _on_target_twist(self, msg: TwistStamped) -> None:
        v, w = twist_to_arrays(msg.twist)
        self._refused("target twist", self.controller.on_target_twist(self._now_s(), msg.header.frame_id, v, w))

    def _on_ee_pose(self, msg: PoseStamped) -> None:
        p, q = pose_to_arrays(msg.pose)
        self._refused("end-effector pose", self.controller.on_ee_pose(self._now_s(), msg.header.frame_id, p, q))

    def _on_params_changed(self, names: set[str]) -> None:
        if self.controller is None or not self.configured:  # applied at the next configure
            return
        self.controller.config = DsConfig.from_values(self.params.values)
        if "markers_rate_hz" in names:
            self.markers.set_rate(self.params["markers_rate_hz"])

    # -------------------------------------------------------------------------------- tick

    @property
    def state(self) -> State:
        return self.controller.state

    @property
    def reason(self) -> str:
        return self.controller.reason

    @property
    def ticks(self) -> int:
        return self.stats.ticks

    @property
    def late_cycles(self) -> int:
        return self.stats.late_cycles

    @property
    def missed_cycles(self) -> int:
        return self.stats.missed_cycles

    def record_tick_times(self) -> list[float]:
        """Start recording the wall time of every tick (s); returns the list being filled."""
        self.stats.tick_log = []
        return self.stats.tick_log

    def _tick(self) -> None:
        if not self.active:  # a cycle already queued when deactivate began must not undo the zero twist
            return
        wall = time.perf_counter()
        self.stats.start(wall)
        out = self.controller.step(self._now_s())
        self.publish_twist(out.twist_base)
        self.status.set(out.state.value, out.reason)
        self.status.tick()
        self.stats.done(time.perf_counter() - wall)

    def _diagnostics(self) -> dict[str, Any]:
        now_s = self._now_s()
        ages = {f"{k}_age_s": round(v, 4) for k, v in self.controller.input_ages_s(now_s).items()}
        return {"rate_hz": self.params["rate_hz"], "missed_cycles": self.missed_cycles,
                "late_cycles": self.late_cycles, "standoff_m": round(self.controller.standoff_now_m, 4), **ages}

    def publish_twist(self, twist: np.ndarray) -> None:
        self.last_twist_base = twist
        msg = self._twist_msg
        if self._unstamped:
            fill_twist(msg, twist[:3], twist[3:])
        else:
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = self.params["base_frame"]
            fill_twist(msg.twist, twist[:3], twist[3:])
        self._twist_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(DsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
