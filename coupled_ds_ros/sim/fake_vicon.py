"""``fake_vicon``: a simulated Vicon bridge for the bottle, and the scenario model behind it.

:class:`BottleMotion` is a pure function of time (seconds since the scenario start) and a seed, so a
run repeats exactly and an in-process simulation can ask for the ground truth at any t:

==============  =============================================================================================
``static``      the bottle stands at ``position_m`` / ``quat_wxyz`` (pose of O in the Vicon world W)
``carried``     a person picks it up after ``start_delay_s``, carries it for ``carry_duration_s`` (smooth
                random motion: per axis a sum of 3 sinusoids with random frequencies 0.15–0.5 Hz and
                phases; speed ≤ ``max_speed_m_s``, angular speed ≤ ``max_angular_speed_rad_s``, inside the
                box ``position_m ± half_extent_m``, tilt ≤ ``tilt_deg``, yaw ≤ ``yaw_deg``) and puts it
                down: the motion slows smoothly to rest over ``settle_s`` (and starts up the same way)
``occluded``    ``carried`` with gaps of ``occlusion_duration_s`` every ``occlusion_period_s`` from
                ``occlusion_start_s``, reported the way the chosen ``bridge`` reports an occluded body
``noisy``       ``carried`` plus white measurement noise: ``noise_sigma_m`` per axis, rotation noise
                ``exp(½ σ n)`` with ``n ~ N(0, I)``, σ = ``noise_sigma_rad`` per axis
``teleport``    ``static`` until ``teleport_time_s``, then at ``position_m + teleport_offset_m`` rotated by
                ``teleport_yaw_deg`` about the world z axis (someone moved it while the robot was looking)
==============  =============================================================================================

Ground truth: :meth:`BottleMotion.true_pose_at`, :meth:`BottleMotion.true_twist_at`; what the
bridge publishes: :meth:`BottleMotion.measured_pose_at` (``None`` = silence). Quaternions are
scalar-first ``[w, x, y, z]`` here, x, y, z, w in the messages.

**Bridges** (``bridge`` parameter; the wire format of each is read from its upstream source, named with
its version in :data:`coupled_ds_ros.control.target_tracker.VICON_BRIDGES`):

=============  ==================================================================================================
``opt4smart``  OPT4SMART ``ros2-vicon-receiver`` v1.0.2 (commit 49a0263), ``vicon_receiver/src/communicator.cpp``
               and ``publisher.cpp``: ``geometry_msgs/PoseStamped`` on ``vicon/<subject>/<segment>``, reliable,
               keep-last 10, metres (SDK millimetres / 1000), ``header.frame_id`` = its ``world_frame`` (default
               ``map``: ``tf2::doTransform`` copies the static map→vicon transform's header), stamp = node
               clock ``now()``. The ``Occluded`` flag is never read: an occluded segment is still published,
               translation exactly ``(0, 0, 0)``, rotation the identity (docs/design.md §5.4).
``dasc``       dasc-lab ``ros2-vicon-bridge`` 0.0.1 (commit 893aba0), ``src/vicon_bridge.cpp``:
               ``geometry_msgs/TransformStamped`` on ``vicon/<subject>/<segment>`` (``child_frame_id`` the
               same name) and the same as ``PoseStamped`` on ``vicon/<subject>/<segment>/pose``; reliable,
               keep-last 10; ``frame_id`` ``vicon/world`` (``tf_namespace/world_frame_id``); stamp =
               ``now()`` minus the SDK latency (0 here). Occluded: ``get_transform_msg`` returns false,
               **nothing is published**.
``mct``        IMRCLab ``motion_capture_tracking`` 1.0.5 (commit 35adc3e),
               ``motion_capture_tracking/src/motion_capture_tracking_node.cpp`` publishes one custom
               ``NamedPoseArray`` on ``/poses`` (frame ``world``, stamp ``node->now()``, reliable keep-last 1);
               a body whose orientation is unknown has all four quaternion components NaN. This package has
               no ``motion_capture_tracking_interfaces``, so the fake publishes what the relay of
               docs/workflow.md makes of it: one ``PoseStamped`` per body on ``vicon/<name>/<name>``, header
               and pose copied (NaN included), reliable keep-last 1. Occluded: true position, NaN orientation.
=============  ==================================================================================================

The node publishes at ``rate_hz``; ``frame_id`` empty means the bridge's own default; scenario time starts
at the first tick.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from coupled_ds_ros.control.target_tracker import VICON_BRIDGES
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.ros.conversions import make_pose_stamped, make_transform_stamped
from coupled_ds_ros.ros.interfaces import VICON_TOPIC
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec
from coupled_ds_ros.ros.runtime import spin_until_shutdown

TOPIC = "/" + VICON_TOPIC  # what the default name resolves to without a namespace
SCENARIOS = ("static", "carried", "occluded", "noisy", "teleport")
BRIDGES = tuple(VICON_BRIDGES)  # opt4smart, dasc, mct

_N_TERMS = 3  # sinusoids per channel
_FREQ_RANGE_HZ = (0.15, 0.5)
_E_X, _E_Y, _E_Z = np.eye(3)


def _axis_quat(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    return quat.exp(0.5 * angle_rad * axis)


def _ramp_integral(u: float) -> float:
    """∫₀ᵘ smoothstep, smoothstep(u) = 3u² − 2u³ (u clipped to [0, 1])."""
    u = min(max(u, 0.0), 1.0)
    return u**3 - 0.5 * u**4


def _smoothstep(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def occlusion_report(bridge: str, p_true: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """What ``bridge`` publishes for an occluded body whose true position in W is ``p_true`` (m).

    ``(position m, quaternion wxyz)`` or ``None`` (nothing published); see the module docstring:
    opt4smart → ``(0, 0, 0)`` and the identity, dasc → ``None``, mct → ``p_true`` and all-NaN.
    """
    if bridge == "opt4smart":
        return np.zeros(3), quat.IDENTITY.copy()
    if bridge == "dasc":
        return None
    if bridge == "mct":
        return np.array(p_true, dtype=float), np.full(4, np.nan)
    raise ValueError(f"unknown bridge {bridge!r}; one of {BRIDGES}")


class BottleMotion:
    """Pose of the bottle O in the Vicon world W as a pure function of time; see the module docstring.

    No ROS in here. Arguments after ``seed`` are keywords; their names equal the node's parameters.
    """

    def __init__(
        self,
        scenario: str = "static",
        seed: int = 0,
        *,
        position_m: tuple[float, float, float] | list[float] = (0.5, 0.0, 0.1),
        quat_wxyz: tuple[float, float, float, float] | list[float] = (1.0, 0.0, 0.0, 0.0),
        start_delay_s: float = 1.0,
        carry_duration_s: float = 8.0,
        settle_s: float = 1.5,
        max_speed_m_s: float = 0.3,
        max_angular_speed_rad_s: float = 1.0,
        half_extent_m: tuple[float, float, float] | list[float] = (0.15, 0.2, 0.06),
        tilt_deg: float = 15.0,
        yaw_deg: float = 45.0,
        bridge: str = "opt4smart",
        occlusion_start_s: float = 2.0,
        occlusion_period_s: float = 3.0,
        occlusion_duration_s: float = 0.5,
        noise_sigma_m: float = 0.002,
        noise_sigma_rad: float = 0.01,
        teleport_time_s: float = 3.0,
        teleport_offset_m: tuple[float, float, float] | list[float] = (0.0, 0.15, 0.0),
        teleport_yaw_deg: float = 30.0,
    ) -> None:
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; one of {SCENARIOS}")
        if bridge not in BRIDGES:
            raise ValueError(f"unknown bridge {bridge!r}; one of {BRIDGES}")
        for name, value in (("carry_duration_s", carry_duration_s), ("settle_s", settle_s),
                            ("start_delay_s", start_delay_s), ("occlusion_duration_s", occlusion_duration_s)):
            if value < 0.0:
                raise ValueError(f"{name} must be ≥ 0, got {value}")
        if occlusion_period_s <= 0.0:
            raise ValueError("occlusion_period_s must be > 0")
        self.scenario = scenario
        self.seed = int(seed)
        self.position_m = np.asarray(position_m, dtype=float).reshape(3)
        self.quat_wxyz = quat.normalize(np.asarray(quat_wxyz, dtype=float).reshape(4))
        self.start_delay_s = float(start_delay_s)
        self.carry_duration_s = float(carry_duration_s)
        self.settle_s = float(settle_s)
        self.bridge = bridge
        self.occlusion_start_s = float(occlusion_start_s)
        self.occlusion_period_s = float(occlusion_period_s)
        self.occlusion_duration_s = float(occlusion_duration_s)
        self.noise_sigma_m = float(noise_sigma_m)
        self.noise_sigma_rad = float(noise_sigma_rad)
        self.teleport_time_s = float(teleport_time_s)
        self.teleport_offset_m = np.asarray(teleport_offset_m, dtype=float).reshape(3)
        self.teleport_yaw_rad = math.radians(teleport_yaw_deg)

        # Channels: x, y, z (m) and roll, pitch, yaw (rad); each a sum of sinusoids in warped time τ.
        # The offset from the start, d(τ) − d(0), is at most 2 Σ amplitudes: so Σ = half the limit.
        rng = np.random.default_rng(self.seed)
        self._freq_hz = rng.uniform(*_FREQ_RANGE_HZ, size=(6, _N_TERMS))
        self._phase = rng.uniform(0.0, 2.0 * math.pi, size=(6, _N_TERMS))
        weights = rng.uniform(0.5, 1.0, size=(6, _N_TERMS))
        weights /= weights.sum(axis=1, keepdims=True)
        tilt, yaw = math.radians(tilt_deg), math.radians(yaw_deg)
        limits = np.concatenate([np.asarray(half_extent_m, dtype=float).reshape(3), [tilt, tilt, yaw]])
        amp = weights * (0.5 * limits)[:, None]
        # Rate bounds: |ḋ_c| ≤ Σ 2π f A per channel; speed ≤ ‖(bound_x, bound_y, bound_z)‖; the angular
        # speed of Z-Y-X Euler angles is at most the sum of the three rates. τ' ≤ 1 keeps the bounds.
        rate_bound = (2.0 * math.pi * self._freq_hz * amp).sum(axis=1)
        lin_bound = float(np.linalg.norm(rate_bound[:3]))
        ang_bound = float(rate_bound[3:].sum())
        if lin_bound > max_speed_m_s:
            amp[:3] *= max_speed_m_s / lin_bound
        if ang_bound > max_angular_speed_rad_s:
            amp[3:] *= max_angular_speed_rad_s / ang_bound
        self._amp = amp
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_angular_speed_rad_s = float(max_angular_speed_rad_s)

    # --------------------------------------------------------------------------------- timing
    @property
    def moves(self) -> bool:
        return self.scenario in ("carried", "occluded", "noisy")

    @property
    def rest_time_s(self) -> float:
        """Time from which the ground truth is at rest for good (0 for scenarios that never move)."""
        if self.scenario == "teleport":
            return self.teleport_time_s
        if not self.moves:
            return 0.0
        return self.start_delay_s + 2.0 * self.settle_s + self.carry_duration_s

    def _warp(self, t: float) -> tuple[float, float]:
        """Warped time τ(t) and τ'(t) ∈ [0, 1]: 0 before the pick-up, smooth ramps in and out."""
        R, D = self.settle_s, self.carry_duration_s
        s = t - self.start_delay_s
        if s <= 0.0:
            return 0.0, 0.0
        if s < R:  # ramp in
            return R * _ramp_integral(s / R), _smoothstep(s / R)
        if s < R + D:  # carried at full pace
            return 0.5 * R + (s - R), 1.0
        u = (s - R - D) / R if R > 0.0 else 1.0
        if u < 1.0:  # ramp out: τ' = 1 − smoothstep
            return 0.5 * R + D + R * (u - _ramp_integral(u)), 1.0 - _smoothstep(u)
        return R + D, 0.0

    # ------------------------------------------------------------------------- ground truth
    def _channels(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Offsets d(τ) − d(0) (6,) and their τ-derivatives (6,)."""
        w = 2.0 * math.pi * self._freq_hz
        d = (self._amp * (np.sin(w * tau + self._phase) - np.sin(self._phase))).sum(axis=1)
        dd = (self._amp * w * np.cos(w * tau + self._phase)).sum(axis=1)
        return d, dd

    @staticmethod
    def _euler_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
        """``R_z(yaw) R_y(pitch) R_x(roll)`` as a quaternion."""
        qz = _axis_quat(_E_Z, yaw)
        qy = _axis_quat(_E_Y, pitch)
        qx = _axis_quat(_E_X, roll)
        return quat.mul(quat.mul(qz, qy), qx)

    def true_pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth pose of O in W at scenario time t (s): (position (3,) m, quaternion (4,))."""
        if self.scenario == "teleport":
            if t < self.teleport_time_s:
                return self.position_m.copy(), self.quat_wxyz.copy()
            q = quat.mul(_axis_quat(_E_Z, self.teleport_yaw_rad), self.quat_wxyz)
            return self.position_m + self.teleport_offset_m, q
        if not self.moves:
            return self.position_m.copy(), self.quat_wxyz.copy()
        tau, _ = self._warp(t)
        d, _ = self._channels(tau)
        q = quat.mul(self.quat_wxyz, self._euler_quat(d[3], d[4], d[5]))
        return self.position_m + d[:3], q

    def true_twist_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth twist of O in W at time t: (linear (3,) m/s, world-frame angular (3,) rad/s)."""
        if not self.moves:
            return np.zeros(3), np.zeros(3)
        tau, tau_rate = self._warp(t)
        d, dd = self._channels(tau)
        rate = dd * tau_rate
        pitch, yaw = d[4], d[5]
        # ω = ψ̇ e_z + R_z(ψ) θ̇ e_y + R_z(ψ) R_y(θ) φ̇ e_x, then into W through the base orientation.
        qz = _axis_quat(_E_Z, yaw)
        qzy = quat.mul(qz, _axis_quat(_E_Y, pitch))
        omega_local = rate[5] * _E_Z + quat.rotate(qz, rate[4] * _E_Y) + quat.rotate(qzy, rate[3] * _E_X)
        return rate[:3].copy(), quat.rotate(self.quat_wxyz, omega_local)

    # ---------------------------------------------------------------------------- measurement
    def is_occluded(self, t: float) -> bool:
        if self.scenario != "occluded" or t < self.occlusion_start_s:
            return False
        phase = (t - self.occlusion_start_s) % self.occlusion_period_s
        return phase < self.occlusion_duration_s

    def measured_pose_at(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """What the bridge sends at time t: ``None`` for silence; in an occlusion gap the bridge's
        occlusion report (:func:`occlusion_report`); otherwise the (noisy) pose."""
        if self.is_occluded(t):
            return occlusion_report(self.bridge, self.true_pose_at(t)[0])
        p, q = self.true_pose_at(t)
        if self.scenario == "noisy":
            # Noise keyed on (seed, t in µs): a pure function of time, repeatable, independent per sample.
            rng = np.random.default_rng([self.seed, 1, round(t * 1e6) & 0x7FFFFFFFFFFFFFFF])
            n = rng.standard_normal(6)
            p = p + self.noise_sigma_m * n[:3]
            q = quat.mul(quat.exp(0.5 * self.noise_sigma_rad * n[3:]), q)
        return p, q



# =============================================================================== the ROS node

_MOTION_KEYS = (
    "position_m", "quat_wxyz", "start_delay_s", "carry_duration_s", "settle_s", "max_speed_m_s",
    "max_angular_speed_rad_s", "half_extent_m", "tilt_deg", "yaw_deg", "bridge", "occlusion_start_s",
    "occlusion_period_s", "occlusion_duration_s", "noise_sigma_m", "noise_sigma_rad", "teleport_time_s",
    "teleport_offset_m", "teleport_yaw_deg",
)


def motion_from_params(values: dict[str, Any]) -> BottleMotion:
    """The :class:`BottleMotion` of a set of ``fake_vicon`` parameter values (names as the kwargs)."""
    return BottleMotion(values["scenario"], values["seed"], **{k: values[k] for k in _MOTION_KEYS})


PARAMS = (
    ParamSpec("scenario", "static", "bottle motion scenario", choices=SCENARIOS),
    ParamSpec("seed", 0, "random seed of motion and noise (same seed, same run)", low=0, high=2**31 - 1),
    ParamSpec("rate_hz", 200.0, "publishing rate", unit="Hz", low=100.0, high=250.0),
    ParamSpec(
        "bridge", "opt4smart", "Vicon bridge whose topics, message types, QoS, frame and occlusion are "
        "reproduced", choices=BRIDGES, read_only=True,
    ),
    ParamSpec("subject", "bottle", "Vicon subject name (topic vicon/<subject>/<segment>)", read_only=True),
    ParamSpec("segment", "bottle", "Vicon segment name (topic vicon/<subject>/<segment>)", read_only=True),
    ParamSpec(
        "frame_id", "", "header.frame_id of the published pose (Vicon world W); empty: the bridge's default "
        "(opt4smart map, dasc vicon/world, mct world)",
    ),
    ParamSpec(
        "position_m", [0.5, 0.0, 0.1], "bottle rest position in W (origin on its axis, at grasp height)",
        unit="m", low=-20.0, high=20.0,
    ),
    ParamSpec(
        "quat_wxyz", [1.0, 0.0, 0.0, 0.0], "bottle rest orientation in W, scalar-first", low=-1.0, high=1.0
    ),
    ParamSpec("start_delay_s", 1.0, "carried: time at rest before the pick-up", unit="s", low=0.0, high=1e4),
    ParamSpec("carry_duration_s", 8.0, "carried: time at full pace", unit="s", low=0.0, high=1e4),
    ParamSpec("settle_s", 1.5, "carried: smooth speed-up and slow-down time", unit="s", low=0.0, high=100.0),
    ParamSpec("max_speed_m_s", 0.3, "carried: speed bound", unit="m/s", low=0.0, high=5.0),
    ParamSpec(
        "max_angular_speed_rad_s", 1.0, "carried: angular speed bound", unit="rad/s", low=0.0, high=20.0
    ),
    ParamSpec(
        "half_extent_m", [0.15, 0.2, 0.06], "carried: workspace box half extents around position_m",
        unit="m", low=0.0, high=5.0,
    ),
    ParamSpec("tilt_deg", 15.0, "carried: roll and pitch bound", unit="deg", low=0.0, high=90.0),
    ParamSpec("yaw_deg", 45.0, "carried: yaw bound", unit="deg", low=0.0, high=180.0),
    ParamSpec("occlusion_start_s", 2.0, "occluded: first gap", unit="s", low=0.0, high=1e4),
    ParamSpec("occlusion_period_s", 3.0, "occluded: gap period", unit="s", low=0.01, high=1e4),
    ParamSpec("occlusion_duration_s", 0.5, "occluded: gap length", unit="s", low=0.0, high=1e4),
    ParamSpec("noise_sigma_m", 0.002, "noisy: position noise sigma per axis", unit="m", low=0.0, high=1.0),
    ParamSpec("noise_sigma_rad", 0.01, "noisy: rotation noise sigma per axis", unit="rad", low=0.0, high=1.0),
    ParamSpec("teleport_time_s", 3.0, "teleport: time of the jump", unit="s", low=0.0, high=1e4),
    ParamSpec(
        "teleport_offset_m", [0.0, 0.15, 0.0], "teleport: position jump in W", unit="m", low=-10.0, high=10.0
    ),
    ParamSpec("teleport_yaw_deg", 30.0, "teleport: yaw jump about W z", unit="deg", low=-180.0, high=180.0),
)


def _validate(values: dict[str, Any]) -> str | None:
    for name, n in (("position_m", 3), ("quat_wxyz", 4), ("half_extent_m", 3), ("teleport_offset_m", 3)):
        if len(values[name]) != n:
            return f"{name} must have {n} values, got {len(values[name])}"
    norm = math.sqrt(sum(v * v for v in values["quat_wxyz"]))
    if abs(norm - 1.0) > 1e-2:
        return f"quat_wxyz={values['quat_wxyz']} is not a unit quaternion (norm {norm:.4g})"
    return None


def bridge_qos(bridge: str) -> QoSProfile:
    """The publisher QoS of ``bridge`` (all three are reliable, volatile; depth 10, 10 and 1)."""
    spec = VICON_BRIDGES[bridge]
    reliability = ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(depth=spec.depth, history=HistoryPolicy.KEEP_LAST, reliability=reliability)


class FakeVicon(Node):
    """Publishes :class:`BottleMotion` like the chosen bridge; ``kwargs`` go to ``rclpy.node.Node``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("fake_vicon", **kwargs)
        self.params = DeclaredParams(self, PARAMS, validate=_validate, on_change=self._on_change)
        self.motion = motion_from_params(self.params.values)
        self.bridge = VICON_BRIDGES[self.params["bridge"]]
        self.topic = self.bridge.topic.format(subject=self.params["subject"], segment=self.params["segment"])
        qos = bridge_qos(self.bridge.name)
        if self.bridge.message.endswith("TransformStamped"):  # dasc: the transform, and the pose on …/pose
            self._pub_tf = self.create_publisher(TransformStamped, self.topic, qos)
            self._pub = self.create_publisher(PoseStamped, self.topic + "/pose", qos)
        else:
            self._pub_tf = None
            self._pub = self.create_publisher(PoseStamped, self.topic, qos)
        self._t0_ns: int | None = None  # scenario time starts at the first tick
        self.published_count = 0
        self._timer = self.create_timer(1.0 / self.params["rate_hz"], self._tick)
        self.get_logger().info(
            f"scenario '{self.motion.scenario}' (seed {self.motion.seed}) as bridge '{self.bridge.name}' on "
            f"{self.topic} ({self.bridge.message}) at {self.params['rate_hz']} Hz in '{self.frame_id}'"
        )

    @property
    def frame_id(self) -> str:
        return self.params["frame_id"] or self.bridge.frame_id

    def _tick(self) -> None:
        now = self.get_clock().now()
        if self._t0_ns is None:
            self._t0_ns = now.nanoseconds
        pose = self.motion.measured_pose_at((now.nanoseconds - self._t0_ns) * 1e-9)
        if pose is None:  # silence
            return
        stamp = now.to_msg()
        if self._pub_tf is not None:
            child = self.bridge.topic.format(subject=self.params["subject"], segment=self.params["segment"])
            self._pub_tf.publish(make_transform_stamped(self.frame_id, child, stamp, pose[0], pose[1]))
        self._pub.publish(make_pose_stamped(self.frame_id, stamp, pose[0], pose[1]))
        self.published_count += 1

    def _on_change(self, names: set[str]) -> None:
        if names - {"rate_hz", "frame_id"}:
            self.motion = motion_from_params(self.params.values)  # same time origin
        if "rate_hz" in names:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self.params["rate_hz"], self._tick)


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(lambda: FakeVicon(), args)


if __name__ == "__main__":
    raise SystemExit(main())
