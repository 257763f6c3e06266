"""``ds_node``: evaluates the coupled DS at a fixed rate and publishes the end-effector twist.

Data flow per tick (SPEC §2.6, §2.8), all poses in the robot base frame b:

    end-effector pose (p_E, q_E) + grasp pose (p_G, q_G) ──> pose in G: x′ = R_Gᵀ(p_E − p_G), q′ = q̄_G ⊗ q_E
    ──> DS twist (ẋ′, ω′) in G ──> limit (one factor) ──> + target feedforward (v_G, ω_G), saturated
    ──> v_E = R_G ẋ′ + v_G + ω_G × (p_E − p_G), ω_E = R_G ω′ + ω_G ──> /coupled_ds/twist

Stale target or end-effector pose (older than its timeout, measured on this node's clock at
receipt) → zero twist and status STALE_INPUT; no target yet → zero twist, WAITING_FOR_TARGET.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from rclpy.node import Node
from std_msgs.msg import String

from coupled_ds_ros import quaternion as quat
from coupled_ds_ros.coupled_ds import CoupledDS, limit_twist
from coupled_ds_ros.demonstration import load_demonstration
from coupled_ds_ros.model_io import load_model
from coupled_ds_ros.moving_target import pose_in_grasp_frame, twist_to_base
from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros_utils import (
    DeclaredParams,
    ParamSpec,
    State,
    fill_twist,
    pose_to_arrays,
    sensor_qos,
    twist_to_arrays,
)

PARAMS = (
    ParamSpec("model_path", "", "fitted model (.npz); empty: fit demonstration_path at start-up", read_only=True),
    ParamSpec("demonstration_path", "", "demonstration CSV/npz to fit when model_path is empty; empty: the "
              "shipped default demonstration", read_only=True),
    ParamSpec("fit_iterations", 150, "fitting steps K when fitting at start-up", "", 10, 2000, read_only=True),
    ParamSpec("rate_hz", 500.0, "DS evaluation and twist publishing rate", "Hz", 10.0, 2000.0, read_only=True),
    ParamSpec("base_frame", "base_link", "frame_id of the published twist (the robot base)"),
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
    ParamSpec("publish_unstamped", False, "publish geometry_msgs/Twist instead of TwistStamped", read_only=True),
)


def load_or_fit(values: dict[str, Any]) -> tuple[CoupledDS, str]:
    """The DS from ``model_path``, or fitted to ``demonstration_path`` (default demonstration)."""
    if values["model_path"]:
        return load_model(values["model_path"]), f"model {values['model_path']}"
    from coupled_ds_ros.coupled_ds import DSSettings
    from coupled_ds_ros.diffeomorphism import FitSettings

    demo_path = Path(values["demonstration_path"] or config_file("default_demo.csv"))
    ds = CoupledDS.fit(load_demonstration(demo_path), DSSettings(fit=FitSettings(iterations=values["fit_iterations"])))
    return ds, f"fitted to {demo_path} in {ds.fit_reports['phi1'].fit_time_s + ds.fit_reports['phi2'].fit_time_s:.2f} s"


class DsNode(Node):
    """Coupled-DS twist at a fixed rate. Accepts ``**kwargs`` of :class:`rclpy.node.Node`."""

    def __init__(self, ds: CoupledDS | None = None, **kwargs: Any) -> None:
        super().__init__("ds_node", **kwargs)
        self.params = DeclaredParams(self, PARAMS)
        source = "given in-process"
        if ds is None:
            ds, source = load_or_fit(self.params.values)
        self.ds = ds
        self._evaluate = ds.evaluator()
        self.get_logger().info(
            f"DS {source}: Φ1 {ds.phi1.n_steps} steps, Φ2 {ds.phi2.n_steps} steps, "
            f"demonstration {ds.demo.duration_s:.2f} s over {np.linalg.norm(ds.demo.x[0]):.3f} m"
        )
        self._target: tuple[np.ndarray, np.ndarray] | None = None
        self._target_rx_s = -math.inf
        self._target_twist = (np.zeros(3), np.zeros(3))
        self._target_twist_rx_s = -math.inf
        self._ee: tuple[np.ndarray, np.ndarray] | None = None
        self._ee_rx_s = -math.inf
        self.state = State.WAITING_FOR_TARGET
        self.reason = "no target received yet"
        self.last_twist_base = np.zeros(6)
        self.last_relative_pose: tuple[np.ndarray, np.ndarray] | None = None
        self.ticks = 0
        self.missed_cycles = 0
        self._tick_log: list[float] | None = None
        self._last_tick_wall = None
        self._period_s = 1.0 / self.params["rate_hz"]

        self.create_subscription(PoseStamped, "/coupled_ds/target", self._on_target, sensor_qos())
        self.create_subscription(TwistStamped, "/coupled_ds/target_twist", self._on_target_twist, sensor_qos())
        self.create_subscription(PoseStamped, "/coupled_ds/ee_pose", self._on_ee_pose, sensor_qos())
        if self.params["publish_unstamped"]:
            self._twist_pub = self.create_publisher(Twist, "/coupled_ds/twist", 10)
        else:
            self._twist_pub = self.create_publisher(TwistStamped, "/coupled_ds/twist", 10)
        self._status_pub = self.create_publisher(String, "~/status", 10)
        self.create_timer(self._period_s, self._tick)

    # -------------------------------------------------------------------------------- inputs

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_target(self, msg: PoseStamped) -> None:
        p, q = pose_to_arrays(msg.pose)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))) or np.linalg.norm(q) < 0.5:
            self._throttled_warn("target pose is not finite or has no valid quaternion: ignored")
            return
        if self._target is not None and self._target_rx_s < self._now_s() - self.params["target_timeout_s"]:
            self._evaluate.reset()  # a target seen again after a gap: forget the 180° side memory
        self._target = (p, q / np.linalg.norm(q))
        self._target_rx_s = self._now_s()

    def _on_target_twist(self, msg: TwistStamped) -> None:
        v, w = twist_to_arrays(msg.twist)
        if np.all(np.isfinite(v)) and np.all(np.isfinite(w)):
            self._target_twist = (v, w)
            self._target_twist_rx_s = self._now_s()

    def _on_ee_pose(self, msg: PoseStamped) -> None:
        p, q = pose_to_arrays(msg.pose)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))) or np.linalg.norm(q) < 0.5:
            self._throttled_warn("end-effector pose is not finite: ignored")
            return
        self._ee = (p, q / np.linalg.norm(q))
        self._ee_rx_s = self._now_s()

    # ---------------------------------------------------------------------------------- tick

    def compute_twist(self, now_s: float) -> np.ndarray:
        """The base-frame twist ``[v (3) m/s, ω (3) rad/s]`` for the inputs held now; sets state."""
        p = self.params.values
        if self._target is None:
            return self._hold(State.WAITING_FOR_TARGET, "no target received yet")
        if now_s - self._target_rx_s > p["target_timeout_s"]:
            return self._hold(State.STALE_INPUT, f"target older than {p['target_timeout_s']} s")
        if self._ee is None or now_s - self._ee_rx_s > p["ee_pose_timeout_s"]:
            return self._hold(State.STALE_INPUT, f"end-effector pose older than {p['ee_pose_timeout_s']} s")
        p_G, q_G = self._target
        p_E, q_E = self._ee
        x_rel, q_rel = pose_in_grasp_frame(p_E, q_E, p_G, q_G)
        twist_rel = self._evaluate(x_rel, q_rel)
        twist_rel, _ = limit_twist(twist_rel, p["max_linear_speed_m_s"], p["max_angular_speed_rad_s"])
        v_G, w_G = np.zeros(3), np.zeros(3)
        if p["use_target_twist"] and now_s - self._target_twist_rx_s <= p["target_timeout_s"]:
            ff, _ = limit_twist(np.concatenate(self._target_twist), p["max_feedforward_linear_m_s"],
                                p["max_feedforward_angular_rad_s"])  # fmt: skip
            v_G, w_G = ff[:3], ff[3:]
        v_E, w_E = twist_to_base(twist_rel[:3], twist_rel[3:], p_E, p_G, q_G, v_G, w_G)
        twist = np.concatenate([v_E, w_E])
        if not np.all(np.isfinite(twist)):
            self._evaluate.reset()
            return self._hold(State.FAULT, "DS produced a non-finite twist")
        self.last_relative_pose = (x_rel, q_rel)
        near = (np.linalg.norm(x_rel) <= p["converged_position_m"]
                and quat.angle(q_rel) <= p["converged_orientation_rad"])  # fmt: skip
        self.state, self.reason = (State.CONVERGED, "at the grasp pose") if near else (State.TRACKING, "")
        return twist

    def _hold(self, state: State, reason: str) -> np.ndarray:
        if state != self.state:
            log = self.get_logger().warning if state in (State.STALE_INPUT, State.FAULT) else self.get_logger().info
            log(f"{state.value}: {reason}; publishing zero twist")
        self.state, self.reason = state, reason
        return np.zeros(6)

    def _tick(self) -> None:
        wall = time.perf_counter()
        if self._last_tick_wall is not None:
            late = (wall - self._last_tick_wall) / self._period_s
            if late > 1.5:
                self.missed_cycles += round(late) - 1
        self._last_tick_wall = wall
        previous = self.state
        twist = self.compute_twist(self._now_s())
        if previous != self.state and self.state in (State.TRACKING, State.CONVERGED):
            self.get_logger().info(f"{self.state.value}")
        self.publish_twist(twist)
        self.ticks += 1
        if self._tick_log is not None:
            self._tick_log.append(time.perf_counter() - wall)

    def publish_twist(self, twist: np.ndarray) -> None:
        self.last_twist_base = twist
        if self.params["publish_unstamped"]:
            msg = Twist()
            fill_twist(msg, twist[:3], twist[3:])
        else:
            msg = TwistStamped()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = self.params["base_frame"]
            fill_twist(msg.twist, twist[:3], twist[3:])
        self._twist_pub.publish(msg)
        self._status_pub.publish(String(data=self.state.value))

    def record_tick_times(self) -> list[float]:
        """Start recording the wall time of every tick (s); returns the list being filled."""
        self._tick_log = []
        return self._tick_log

    def on_shutdown(self) -> None:
        """Zero twist, so a downstream IK node that still runs stops the arm."""
        for _ in range(3):
            self.publish_twist(np.zeros(6))

    def _throttled_warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    from coupled_ds_ros.ros_utils import spin_until_shutdown

    return spin_until_shutdown(DsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
