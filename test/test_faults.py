"""Fault injection, quick subset (``faults/run.py --quick``), plus regression tests for the bugs it found.

The end-to-end cases run the whole loop over real DDS (and real processes for the kill tests) and
assert the case's own pass criteria (see faults/cases.py): zero command within the bound, nothing
non-finite published, speed limit kept, no oscillation, the grasp completed where it can.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import closing_factory
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the faults/ package lives in the checkout
# 600 ms of slack on top of each node's timeout here (50 ms in `make faults`): make test judges safety, not
# timing. Stops ramp down within max_stop_time_s (0.3 s), and on a loaded 2-core machine Python timers fire
# late; the strict figures are what docs/reliability.md reports.
os.environ.setdefault("COUPLED_DS_FAULT_SLACK_S", "0.6")
# The fault-free grasp itself shows 3 joint-velocity reversals within 1 s on the final approach (an open
# finding, reported in docs/reliability.md by `make faults`, which keeps the limit at 3): here 6, so the
# quick cases flag an oscillation, not that borderline.
os.environ.setdefault("COUPLED_DS_FAULT_MAX_REVERSALS_PER_S", "6")

from coupled_ds_ros.core.kinematics import UR_JOINT_NAMES
from coupled_ds_ros.ros.conversions import fill_pose, fill_twist
from coupled_ds_ros.ros.ik_node import IkNode
from faults.cases import catalogue
from faults.recorder import RAMP_SLACK_S, Recorder, Stream, sign_flip_times, worst_flips_per_window

# kill_ik_node measures how far the velocity interface drifts after a SIGKILL (unbounded by design: see
# docs/reliability.md); on a machine with both cores busy its recorder starves, so it runs in `make faults`.
QUICK = [c for c in catalogue() if c.quick and c.name != "kill_ik_node"]


def test_quick_subset_is_the_important_handful():
    names = {c.name for c in QUICK}
    assert {"vicon_nan_position", "vicon_all_zero_pose", "vicon_occlusion_silence_1s", "js_stale", "twist_stale",
            "kill_ds_node"} <= names


@pytest.mark.parametrize("case", QUICK, ids=[c.name for c in QUICK])
def test_fault_case(case, ros_context, default_ds):
    outcome = case.run(ros_context if case.in_process else None, default_ds)
    assert outcome.passed, f"{case.name}: {outcome.failures} ({outcome.measured})"
    assert outcome.injections > 0 and outcome.non_finite == 0
    if outcome.zero_bound_s is not None:
        assert outcome.time_to_zero_s is not None and outcome.time_to_zero_s <= outcome.zero_bound_s


# ------------------------------------------------------------------------ the measures themselves


def test_oscillation_measure_counts_sign_flips_beyond_the_threshold_only():
    t = np.linspace(0.0, 2.0, 1001)
    fast = 0.5 * np.sin(2 * np.pi * 3.0 * t)  # 3 Hz: 6 flips per second
    assert worst_flips_per_window(t, np.column_stack([fast] * 6), 0.05) >= 5
    noise = 0.04 * np.sin(2 * np.pi * 20.0 * t)  # below the threshold: no flips
    assert sign_flip_times(t, noise, 0.05) == []
    stop_and_go = np.where((t > 0.5) & (t < 1.0), 0.0, 1.0)  # a stop is not a reversal
    assert sign_flip_times(t, stop_and_go, 0.05) == []


class _Commands:
    """The part of a Recorder that the ramp check reads: its command stream (receipt times set by hand)."""

    def __init__(self, t: np.ndarray, v: np.ndarray) -> None:
        self.commands = Stream(list(map(float, t)), [np.asarray(row, dtype=float) for row in v])

    worst_step_rad_s = Recorder.worst_step_rad_s


def _stop(v0: float, accel: float, period_s: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    """One joint at v0 rad/s for 0.2 s, then ramped to zero at ``accel`` rad/s² (a step: accel = inf)."""
    t = np.arange(0.0, 0.6, period_s)
    v = np.where(t < 0.2, v0, np.maximum(v0 - accel * (t - 0.2), 0.0) if np.isfinite(accel) else 0.0)
    return t, np.column_stack([v] + [np.zeros_like(t)] * 5)


def test_ramp_check_passes_a_ramp_at_the_limit_and_catches_a_step_to_zero():
    assert _Commands(*_stop(1.0, 10.0)).worst_step_rad_s(10.0) == (0.0, None)
    step, at = _Commands(*_stop(0.42, math.inf)).worst_step_rad_s(10.0)  # 0.42 rad/s to 0 in one message
    assert step == pytest.approx(0.42 - 10.0 * (0.004 + RAMP_SLACK_S)) and at == pytest.approx(0.2, abs=0.005)
    # twice the limit is caught too, however it is spread
    assert _Commands(*_stop(1.0, 25.0)).worst_step_rad_s(10.0)[0] > 0.0


def test_ramp_check_tolerates_commands_received_in_batches():
    t, v = _stop(1.0, 10.0)
    batched = t.copy()
    batched[1::2] = batched[::2][: len(batched[1::2])] + 1e-5  # every pair received 10 µs apart
    assert _Commands(batched, v).worst_step_rad_s(10.0) == (0.0, None)


# ----------------------------------------------------- regression tests for bugs found by the suite


class _Io:
    """ik_node plus a test node that feeds it joint states and twists and records its commands."""

    def __init__(self, ctx, **params) -> None:
        import rclpy
        from rclpy.parameter import Parameter

        # The joint states here stand still whatever is commanded: no HOLD for "the arm does not follow".
        params.setdefault("follow_timeout_s", 10.0)
        self.node = IkNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.io = rclpy.create_node("faults_test_io", context=ctx)
        self.js_pub = self.io.create_publisher(JointState, "/joint_states", 10)
        self.twist_pub = self.io.create_publisher(TwistStamped, "/coupled_ds/twist", 10)
        self.commands: list[tuple[float, list[float]]] = []
        from std_msgs.msg import Float64MultiArray

        self.io.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                                    lambda m: self.commands.append((time.monotonic(), list(m.data))), 100)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.io)

    def joint_state(self, stamp_ns: int) -> JointState:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = list(UR_JOINT_NAMES)
        msg.position = [0.0, -1.55, 1.64, -1.67, -1.57, 0.0]
        return msg

    def twist(self, v=(0.03, -0.02, 0.01, 0.05, 0.0, -0.1), stamp_offset_s: float | None = 0.0) -> TwistStamped:
        msg = TwistStamped()
        msg.header.frame_id = "base_link"
        if stamp_offset_s is not None:
            now_ns = self.node.get_clock().now().nanoseconds + int(stamp_offset_s * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        fill_twist(msg.twist, np.array(v[:3]), np.array(v[3:]))
        return msg

    def stream(self, duration_s: float, js: callable, twist: callable) -> None:
        deadline = time.monotonic() + duration_s
        next_s = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_s:
                self.js_pub.publish(js())
                self.twist_pub.publish(twist())
                next_s = time.monotonic() + 0.01
            self.executor.spin_once(timeout_sec=0.002)

    def moving(self) -> bool:
        return bool(self.commands) and any(abs(c) > 1e-6 for c in self.commands[-1][1])

    def stream_until_moving(self, js: callable, twist: callable, timeout_s: float = 15.0) -> bool:
        """Stream until the node commands motion (after its start-up graph check, startup_graph_wait_s)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.stream(0.1, js, twist)
            if self.moving():
                return True
        return False

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.io.destroy_node()


@pytest.fixture
def io(ros_context):
    yield from closing_factory(lambda **params: _Io(ros_context, **params))


def _moving_stream(h: _Io) -> list[int]:
    """Fresh joint states (increasing stamps) and twists until the node commands motion."""
    stamp = [1_000_000_000]

    def js():
        stamp[0] += 10_000_000
        return h.joint_state(stamp[0])

    assert h.stream_until_moving(js, h.twist)
    return stamp


def test_frozen_joint_state_stream_gives_zeros_within_one_timeout(io):
    """Bug: a stream repeating the same stamped JointState kept the arm moving on stale positions."""
    h = io(command_timeout_s=0.1, joint_accel_limit_rad_s2=1000.0)
    stamp = _moving_stream(h)
    frozen = h.joint_state(stamp[0])
    t0 = time.monotonic()
    h.stream(0.5, lambda: frozen, h.twist)
    zero = next((t for t, c in h.commands if t >= t0 and not any(c)), None)
    assert zero is not None and zero - t0 <= 0.1 + 0.1
    assert h.node.supervisor.joints.repeated > 0 and h.node.state.value == "STALE_INPUT"


def test_unstamped_joint_states_still_count_as_fresh(io):
    h = io(command_timeout_s=0.1)
    assert h.stream_until_moving(lambda: h.joint_state(0), h.twist)


@pytest.mark.parametrize("v", [(1e6, 0, 0, 0, 0, 0), (0, 0, 0, 0, 0, 1e3)], ids=["linear", "angular"])
def test_absurd_twist_gives_zeros(io, v):
    """Bug: a 1e6 m/s twist was followed at the joint speed limit in its direction."""
    h = io(joint_accel_limit_rad_s2=1000.0)
    stamp = _moving_stream(h)

    def js():
        stamp[0] += 10_000_000
        return h.joint_state(stamp[0])

    t0 = time.monotonic()
    h.stream(0.3, js, lambda: h.twist(v))
    assert not h.moving() and h.node.supervisor.rejected["twist"] > 0
    assert all(not any(c) for t, c in h.commands if t > t0 + 0.05)


@pytest.mark.parametrize("offset_s", [-1.0, +1.0], ids=["old", "future"])
def test_twist_stamped_far_from_now_gives_zeros(io, offset_s):
    """Bug: a delayed/replayed twist stream (stamps 1 s old) was followed as if fresh."""
    h = io(joint_accel_limit_rad_s2=1000.0)
    stamp = _moving_stream(h)

    def js():
        stamp[0] += 10_000_000
        return h.joint_state(stamp[0])

    h.stream(0.3, js, lambda: h.twist(stamp_offset_s=offset_s))
    assert not h.moving() and h.node.supervisor.rejected["twist"] > 0


def test_target_with_overflowing_quaternion_is_rejected(ros_context):
    """Bug: a finite quaternion of norm 1e300² overflowed to inf and normalised to all zeros."""
    node = IkNode(context=ros_context)
    try:
        msg = PoseStamped()
        msg.header.frame_id = "base_link"
        fill_pose(msg.pose, np.array([0.5, 0.0, 0.3]), np.array([1e300, 1e300, 0.0, 0.0]))
        node._on_target(msg)
        assert node.supervisor.rejected["target"] == 1 and node.supervisor._target is None
    finally:
        node.destroy_node()
