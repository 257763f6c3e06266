"""``target_node``: Vicon bottle pose → grasp pose and its twist in the robot base frame (docs/design.md §2.8, §3, §4).

A thin adapter around :class:`~coupled_ds_ros.control.target_monitor.TargetMonitor` (validation, occlusion,
outlier gate, calibration ``T_bG = T_bW T_WO T_OG``, twist estimate, staleness): the subscription hands each
Vicon message to it with this node's clock; accepted poses are published at once.

Subscribes ``vicon/bottle/bottle`` (PoseStamped, best-effort QoS, so reliable publishers match too).
Publishes ``coupled_ds/target`` (PoseStamped, grasp pose in ``base_frame``) and ``coupled_ds/target_twist``
(TwistStamped, base frame, world-frame angular velocity) on every accepted pose, stamped with the Vicon
stamp (the receipt time when the input stamp is zero). Dropped poses publish nothing, so downstream keeps
the last good target. ``~/status`` (String) at ``status_rate_hz``: WAITING_FOR_TARGET, TRACKING,
STALE_INPUT after ``timeout_s`` without a good pose (then one zero target twist is published and the
history is reset, so the next pose is accepted wherever the bottle is). Through a dropout of a moving
bottle the target is predicted with its last twist for up to ``extrapolate_s`` (published on the status
timer, status TRACKING with the reason "extrapolating", a warning in the log; see
:mod:`coupled_ds_ros.control.target_monitor`), and STALE_INPUT comes ``extrapolate_s`` later. Names are
relative: a namespace moves them. Defaults: ``config/target_node.yaml``. Dropped poses by reason:
:attr:`TargetNode.dropped`.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped, TwistStamped
from std_msgs.msg import Header

from coupled_ds_ros.control.grasp_loop import target_update
from coupled_ds_ros.control.state import State
from coupled_ds_ros.ros import interfaces as io
from coupled_ds_ros.ros.conversions import (
    make_pose_stamped,
    make_twist_stamped,
    pose_to_arrays,
    stamp_to_s,
    transform_to_arrays,
)
from coupled_ds_ros.ros.graph_guard import GraphGuard
from coupled_ds_ros.ros.managed_node import ManagedNode
from coupled_ds_ros.ros.params import DeclaredParams
from coupled_ds_ros.ros.runtime import spin_until_shutdown
from coupled_ds_ros.ros.status import StatusReporter
from coupled_ds_ros.ros.target_params import (  # noqa: F401  (re-exported for in-process simulations)
    DEFAULT_GRASP_QUAT_WXYZ,
    PARAMS,
    default_values,
    extrapolation_from,
    monitor_from,
    reconfigure_monitor,
    tracker_config_from,
    validate,
)

INPUT_TOPIC = io.VICON_TOPIC
TARGET_TOPIC = io.TARGET_TOPIC
TARGET_TWIST_TOPIC = io.TARGET_TWIST_TOPIC


class TargetNode(ManagedNode):
    """See the module docstring. ``kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides…).

    A managed node (:mod:`coupled_ds_ros.ros.managed_node`): configure builds the monitor and the topics;
    activate accepts Vicon poses; deactivate publishes a zero target twist (if tracking) and stops.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("target_node", **kwargs)
        self.params = DeclaredParams(self, PARAMS, validate=validate, on_change=self._on_params_changed)
        self.monitor = monitor_from(self.params.values)
        self.zero_twists_published = 0
        self.predictions_published = 0  # extrapolated targets published through dropouts
        self._extrapolations_logged = 0
        self.sources: GraphGuard | None = None
        self.start_managed()

    def _configure(self) -> None:
        p = self.params.values
        self.monitor = monitor_from(p)
        self._pub_target = self.create_publisher(PoseStamped, io.TARGET_TOPIC, 10)
        self._pub_twist = self.create_publisher(TwistStamped, io.TARGET_TWIST_TOPIC, 10)
        self.status = StatusReporter(self, "vicon", values=self._diagnostics, initial="WAITING_FOR_TARGET",
                                     input_ages=lambda: {"vicon": self.monitor.staleness.age_s(self._now_s())})
        # dasc-lab ros2-vicon-bridge publishes TransformStamped (no relay needed), the others PoseStamped
        transform = p["input_type"] == "transform"
        self._sub = self.create_subscription(TransformStamped if transform else PoseStamped, io.VICON_TOPIC,
                                             self.gated(self._on_transform if transform else self._on_pose),
                                             io.sensor_qos())
        self._timer = self.create_timer(1.0 / p["status_rate_hz"], self._on_timer)
        self._timer.cancel()  # runs from activate
        self.sources = self._make_guard(p)
        self.get_logger().info(
            f"listening on {self.resolve_topic_name(io.VICON_TOPIC)}; publishing "
            f"{self.resolve_topic_name(io.TARGET_TOPIC)}, {self.resolve_topic_name(io.TARGET_TWIST_TOPIC)} in "
            f"'{p['base_frame']}'; timeout {p['timeout_s']} s"
        )

    def _make_guard(self, p: dict[str, Any]) -> GraphGuard:
        return GraphGuard(self, (io.VICON_TOPIC,), (io.TARGET_TOPIC, io.TARGET_TWIST_TOPIC),
                          p["allowed_extra_publishers"], p["source_check_period_s"],
                          lambda reason: setattr(self.monitor, "source_fault", reason))

    def _activate(self) -> None:
        self._timer.reset()

    def _deactivate(self) -> None:
        """The target stops moving (a zero target twist if tracking); no further targets."""
        self._timer.cancel()
        if self.monitor.state is State.TRACKING:
            self._publish_zero_twist()
        self.status.set(self.monitor.state.value, "inactive: publishing no target")

    @property
    def tracker(self):
        return self.monitor.tracker

    @property
    def state(self) -> State:
        return self.monitor.state

    @property
    def dropped(self) -> Counter[str]:
        """Dropped poses by reason (:class:`~coupled_ds_ros.control.target_tracker.DropReason` values)."""
        return self.monitor.tracker.dropped

    @property
    def accepted_count(self) -> int:
        return self.monitor.tracker.accepted_count

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_transform(self, msg: TransformStamped) -> None:
        self._on_sample(msg.header, *transform_to_arrays(msg.transform))

    def _on_pose(self, msg: PoseStamped) -> None:
        self._on_sample(msg.header, *pose_to_arrays(msg.pose))

    def _on_sample(self, header: Header, p_WO: np.ndarray, q_WO: np.ndarray) -> None:
        stamp = header.stamp
        result = self.monitor.on_pose(self._now_s(), header.frame_id, stamp_to_s(stamp), p_WO, q_WO)
        if stamp.sec == 0 and stamp.nanosec == 0:  # an unstamped source (allowed by allow_unstamped)
            stamp = self.get_clock().now().to_msg()
        if not result.accepted:
            counts = ", ".join(f"{k}={v}" for k, v in sorted(self.dropped.items()))
            self.get_logger().warning(f"Vicon pose dropped: {result.reason.value} (totals: {counts})",
                                      throttle_duration_sec=self.params["log_throttle_s"])
            return
        if result.reacquired:
            self.get_logger().warning(
                f"target jumped and stayed there: re-acquired (total {self.tracker.reacquired_count})",
                throttle_duration_sec=self.params["log_throttle_s"],
            )
        self.status.set(self.monitor.state.value)
        frame = self.params["base_frame"]
        self._pub_target.publish(make_pose_stamped(frame, stamp, result.p_grasp_base, result.q_grasp_base))
        self._pub_twist.publish(make_twist_stamped(frame, stamp, result.v_grasp_base, result.omega_grasp_base))

    def _on_timer(self) -> None:
        if not self.active:
            return
        now_s = self._now_s()
        stale_after_s = self.monitor.stale_after_s()
        step = self.monitor.step(now_s)
        update = target_update(step)  # the composed loop hands the same update to the DS and the IK
        if step.went_stale:
            self.get_logger().warning(
                f"no good Vicon pose for {self.monitor.staleness.age_s(now_s):.3f} s > "
                f"{stale_after_s:.3f} s: STALE_INPUT, zero target twist"
            )
        reason = self.monitor.source_fault
        if (pred := step.prediction) is not None:
            if self.monitor.extrapolations != self._extrapolations_logged:
                self._extrapolations_logged = self.monitor.extrapolations
                self.get_logger().warning(
                    f"no good Vicon pose for {pred.age_s:.3f} s: extrapolating the target at "
                    f"{float(np.linalg.norm(pred.v_grasp_base)):.3f} m/s for up to "
                    f"{self.monitor.extrapolation.horizon_s} s (total {self.monitor.extrapolations})",
                    throttle_duration_sec=self.params["log_throttle_s"])
            reason = f"extrapolating ({pred.age_s:.3f} s since the last good pose)"
        if update is not None:
            self._publish_update(*update)
        self.status.set(step.state.value, reason)

    def _publish_update(self, pose: tuple[np.ndarray, np.ndarray] | None, twist: tuple[np.ndarray, np.ndarray]) -> None:
        """A target update on the topics (base frame, stamped now): a predicted pose, or none (the target
        went stale: the twist is zero), then the twist."""
        frame, stamp = self.params["base_frame"], self.get_clock().now().to_msg()
        if pose is not None:
            self._pub_target.publish(make_pose_stamped(frame, stamp, *pose))
            self.predictions_published += 1
        else:
            self.zero_twists_published += 1
        self._pub_twist.publish(make_twist_stamped(frame, stamp, *twist))

    def _diagnostics(self) -> dict[str, Any]:
        return {"accepted": self.accepted_count, "age_s": round(self.monitor.staleness.age_s(self._now_s()), 4),
                "extrapolating": self.monitor.extrapolating, "extrapolations": self.monitor.extrapolations,
                **{f"dropped_{k}": v for k, v in sorted(self.dropped.items())}}

    def _publish_zero_twist(self) -> None:
        zero = np.zeros(3)
        self._publish_update(None, (zero, zero))

    def _on_params_changed(self, names: set[str]) -> None:
        if not self.configured:  # applied at the next configure
            return
        p = self.params.values
        reconfigure_monitor(self.monitor, p)
        if "status_rate_hz" in names:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / p["status_rate_hz"], self._on_timer)
            if not self.active:
                self._timer.cancel()
        self.sources.destroy()  # the old guard's timer would keep judging with the old settings
        self.sources = self._make_guard(p)


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(lambda: TargetNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
