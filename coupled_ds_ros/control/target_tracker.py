"""Vicon target filtering for the target node (docs/design.md §2.8, §4). No ROS imports.

The per-Vicon-message pipeline at 100–250 Hz: :func:`validate_pose` (the shared input policy),
:class:`OutlierGate`, :class:`TwistEstimator`, :class:`StalenessMonitor`, and :class:`TargetTracker`
which chains them with the calibration ``T_bG = T_bW T_WO T_OG`` (:mod:`coupled_ds_ros.core.frames`).
Frames and units as in :mod:`coupled_ds_ros.core.frames`; quaternions scalar-first ``[w, x, y, z]``.

**Occlusion as the real bridges report it** (read from their sources; :data:`VICON_BRIDGES`):

- OPT4SMART ``ros2-vicon-receiver`` v1.0.x (``vicon_receiver/src/communicator.cpp``) never reads the
  SDK's ``Occluded`` flag: an occluded segment keeps being published with the SDK's cleared translation,
  exactly ``(0, 0, 0)`` m, passed through ``tf2::doTransform`` with the ``map_xyz``/``map_rpy`` static
  transform (so exactly ``map_xyz`` when that is set). The rotation is the identity as users of the bridge report it
  (docs/design.md §5.4), ``[1,0,0,0]`` in the SDK's x,y,z,w order per the DataStream SDK 1.12 header, or all zeros
  per the SDK 1.12 source (``ClientUtils::Clear``), which ``tf2::Matrix3x3::setRotation`` turns into NaN.
  Hence the rule: **a position exactly equal to the occlusion position is occlusion, whatever the
  quaternion** (a real marker is never at exactly 0.000000 m on all three axes).
- IMRCLab ``motion_capture_tracking`` 1.0.5 publishes a body whose orientation is unknown with all four
  quaternion components NaN and a finite position: **a finite position with an all-NaN quaternion is
  occlusion** too. dasc-lab ``ros2-vicon-bridge`` publishes nothing (silence: the staleness timeout).

Both are dropped as :attr:`DropReason.OCCLUDED` *before* the outlier gate, so occluded samples never build
a candidate track and can never be re-acquired as a new position; the last good target stays until the
node's timeout.

**Time.** :meth:`TargetTracker.update` takes the receipt time ``now_s`` on the node's own clock and the
header stamp. Freshness and the outlier gate use the receipt time (a sender's clock cannot widen the
jump bound or keep an input alive); a stamp further than ``max_stamp_skew_s`` from ``now_s`` (either way)
is refused and counted, a zero stamp is refused unless ``allow_unstamped``. Stamps that passed that check
order the samples (duplicates, reordering) and clock the twist estimate: they are taken at the capture
(dasc-lab subtracts the SDK latency) and do not carry the executor's scheduling jitter.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from coupled_ds_ros.control.grasp_symmetry import (
    DEFAULT_HYSTERESIS_RAD,
    UR5E_APPROACH_OFFSET_M,
    SymmetricGrasp,
    symmetry_axis,
)
from coupled_ds_ros.control.rest_hold import RestHold, RestHoldConfig
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.frames import ArrayLike, RigidTransform, compose_grasp_pose

# ------------------------------------------------------------------------------- validation


class DropReason(enum.StrEnum):
    """Why a Vicon sample was dropped; the value is the counter key and the word in the logs."""

    NON_FINITE = "non_finite"  # NaN or inf in the position, inf or a partial NaN in the quaternion
    OCCLUDED = "occluded"  # position exactly the occlusion position (any q), or finite position + all-NaN q
    ZERO_QUATERNION = "zero_quaternion"  # quaternion norm ≈ 0 with a non-zero position
    NON_UNIT_QUATERNION = "non_unit_quaternion"  # |‖q‖ − 1| above the tolerance
    WRONG_FRAME = "wrong_frame"  # header.frame_id is not the expected Vicon frame
    UNSTAMPED = "unstamped"  # header stamp 0 from a source not declared unstamped
    STAMP_IN_FUTURE = "stamp_in_future"  # stamp more than max_stamp_skew_s ahead of the receiver's clock
    STAMP_TOO_OLD = "stamp_too_old"  # stamp more than max_stamp_skew_s behind the receiver's clock
    STAMP_NOT_INCREASING = "stamp_not_increasing"  # duplicated or out-of-order header stamp
    OUTLIER = "outlier"  # a jump faster than the object can move
    UNTRUSTED_SOURCE = "untrusted_source"  # more than one publisher on the Vicon topic (graph check)


class PoseCheck(NamedTuple):
    """Result of :func:`validate_pose`: the (normalised) pose, or ``None``s and the reason."""

    p: np.ndarray | None
    q: np.ndarray | None
    reason: DropReason | None

    @property
    def ok(self) -> bool:
        return self.reason is None


_ZERO_NORM = 1e-6
_IDENTITY_T = RigidTransform.identity()
_ORIGIN = (0.0, 0.0, 0.0)


def validate_pose(
    p: ArrayLike, q: ArrayLike, unit_tolerance: float = 0.05, occluded_position: ArrayLike = _ORIGIN
) -> PoseCheck:
    """Check one measured pose (position m, quaternion scalar-first) and normalise its quaternion.

    Dropped, in this order: NaN/inf in the position → ``NON_FINITE``; position exactly equal to
    ``occluded_position`` (default the origin; ``-0.0`` counts as 0), whatever the quaternion, NaN
    included → ``OCCLUDED`` (OPT4SMART's occluded segment, see the module docstring); all four quaternion
    components NaN with a finite position → ``OCCLUDED`` (motion_capture_tracking's unknown orientation);
    any other NaN/inf in the quaternion → ``NON_FINITE``; quaternion norm below 1e-6 → ``ZERO_QUATERNION``;
    ``|‖q‖ − 1| > unit_tolerance`` → ``NON_UNIT_QUATERNION`` (a corrupted message, not rounding).
    Smaller deviations are normalised away; ``q`` and ``−q`` are both valid.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    if not np.all(np.isfinite(p)):
        return PoseCheck(None, None, DropReason.NON_FINITE)
    if np.array_equal(p, np.asarray(occluded_position, dtype=float)):
        return PoseCheck(None, None, DropReason.OCCLUDED)
    if not np.all(np.isfinite(q)):
        reason = DropReason.OCCLUDED if np.all(np.isnan(q)) else DropReason.NON_FINITE
        return PoseCheck(None, None, reason)
    n = math.sqrt(float(q @ q))
    if n < _ZERO_NORM:
        return PoseCheck(None, None, DropReason.ZERO_QUATERNION)
    if abs(n - 1.0) > unit_tolerance:
        return PoseCheck(None, None, DropReason.NON_UNIT_QUATERNION)
    return PoseCheck(p.copy(), q / n, None)


def judge_stamp(
    now_s: float, stamp_s: float, max_skew_s: float, allow_unstamped: bool = False
) -> tuple[float | None, DropReason | None]:
    """Judge a header stamp (s) on a receiver whose clock reads ``now_s`` (s).

    Returns ``(stamp to use, None)`` or ``(None, reason)``: a zero stamp is refused (``UNSTAMPED``) unless
    ``allow_unstamped``, then the receipt time stands in for it; a stamp more than ``max_skew_s`` ahead of
    ``now_s`` is ``STAMP_IN_FUTURE``, more than ``max_skew_s`` behind ``STAMP_TOO_OLD`` (NaN: too old).
    """
    stamp_s = float(stamp_s)
    if stamp_s == 0.0:
        return (float(now_s), None) if allow_unstamped else (None, DropReason.UNSTAMPED)
    age_s = float(now_s) - stamp_s
    if age_s < -max_skew_s:
        return None, DropReason.STAMP_IN_FUTURE
    if not age_s <= max_skew_s:  # NaN-safe
        return None, DropReason.STAMP_TOO_OLD
    return stamp_s, None


# ------------------------------------------------------------------------------ the bridges


@dataclass(frozen=True)
class ViconBridge:
    """What one Vicon ROS 2 bridge puts on the wire, read from its source (file and version named).

    ``topic`` is a template with ``{subject}`` and ``{segment}``; ``message`` the ROS type name;
    ``input_type`` what target_node must be told (``pose`` or ``transform``); ``frame_id`` the default
    ``header.frame_id``; ``reliable``/``depth`` the publisher QoS; ``occlusion`` what an occluded body
    looks like.
    """

    name: str
    source: str
    message: str
    input_type: str
    topic: str
    frame_id: str
    reliable: bool
    depth: int
    stamp: str
    occlusion: str


VICON_BRIDGES: dict[str, ViconBridge] = {
    "opt4smart": ViconBridge(
        "opt4smart",
        "OPT4SMART/ros2-vicon-receiver v1.0.2 (49a0263, 2025-12-15), vicon_receiver/src/communicator.cpp "
        "and publisher.cpp",
        "geometry_msgs/msg/PoseStamped", "pose", "vicon/{subject}/{segment}", "map", True, 10,
        "node clock now() at GetFrame (v1.0.0-1.0.1: the static transform's construction time, frozen)",
        "still published: translation exactly (0, 0, 0) m (map_xyz when set) with the identity rotation",
    ),
    "dasc": ViconBridge(
        "dasc",
        "dasc-lab/ros2-vicon-bridge 0.0.1 (893aba0, 2025-02-16), src/vicon_bridge.cpp",
        "geometry_msgs/msg/TransformStamped", "transform", "vicon/{subject}/{segment}", "vicon/world", True, 10,
        "node clock now() minus the SDK's total latency",
        "nothing published (get_transform_msg returns false on Occluded)",
    ),
    "mct": ViconBridge(
        "mct",
        "IMRCLab/motion_capture_tracking 1.0.5 (35adc3e, 2024-09-05), "
        "motion_capture_tracking/src/motion_capture_tracking_node.cpp, through the per-body relay of "
        "docs/workflow.md (NamedPoseArray on /poses → PoseStamped per body)",
        "geometry_msgs/msg/PoseStamped", "pose", "vicon/{subject}/{segment}", "world", True, 1,
        "node->now() after waitForNextFrame",
        "orientation unknown: position kept, all four quaternion components NaN; a body lost altogether is "
        "left out of the array (silence)",
    ),
}


# -------------------------------------------------------------------------- outlier rejection


class GateDecision(enum.Enum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"
    REACQUIRED = "reacquired"  # a sustained new pose accepted as a teleport / re-acquisition


_Sample = tuple[float, np.ndarray, np.ndarray]  # (stamp s, position m, unit quaternion)


class OutlierGate:
    """Rejects pose jumps that the object cannot physically make.

    **Rule.** Let ``(t₀, p₀, q₀)`` be the last accepted sample (t: receipt time, s). A sample
    ``(t, p, q)`` is *consistent* with it when ``‖p − p₀‖ ≤ v_max (t − t₀) + slack_m`` and
    ``d(q, q₀) ≤ ω_max (t − t₀) + slack_rad``
    (``d`` the rotation angle of docs/design.md §1; the slacks absorb measurement noise at small dt). Consistent
    samples are accepted. Because the bound grows with t − t₀, a genuine move during a gap (or during a
    long run of rejections) passes once it is physically reachable.

    An inconsistent sample is rejected and joins a *candidate track*: it extends the track if it is
    consistent (same bounds) with the track's last sample, otherwise it starts a new track. When the
    track holds ``reacquire_samples`` samples, its latest sample is accepted as the new reference
    (``REACQUIRED``): a sustained new position is a real teleport (the object was moved while occluded,
    a marker was re-seated) and the gate must not stay stuck on the old pose. Isolated spikes or
    marker swaps that jump around never build a track. An accepted sample clears the track; if it is
    also consistent with the track's last sample it is reported as ``REACQUIRED`` too (the rejected
    samples were real, the jump happened before it), so a filter downstream can restart instead of
    reading the jump as a velocity.
    """

    def __init__(
        self,
        max_speed_m_s: float = 3.0,
        max_angular_speed_rad_s: float = 12.0,
        slack_m: float = 0.02,
        slack_rad: float = 0.1,
        reacquire_samples: int = 10,
    ) -> None:
        if reacquire_samples < 2:
            raise ValueError("reacquire_samples must be ≥ 2 (1 would accept every jump)")
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_angular_speed_rad_s = float(max_angular_speed_rad_s)
        self.slack_m = float(slack_m)
        self.slack_rad = float(slack_rad)
        self.reacquire_samples = int(reacquire_samples)
        self.reset()

    def reset(self) -> None:
        """Forget the reference: the next sample is accepted whatever it is."""
        self._ref: _Sample | None = None
        self._track_last: _Sample | None = None
        self._track_len = 0

    def _consistent(self, a: _Sample, t: float, p: np.ndarray, q: np.ndarray) -> bool:
        dt = max(t - a[0], 0.0)
        dp = p - a[1]
        if math.sqrt(float(dp @ dp)) > self.max_speed_m_s * dt + self.slack_m:
            return False
        dot = min(abs(float(q @ a[2])), 1.0)
        return 2.0 * math.acos(dot) <= self.max_angular_speed_rad_s * dt + self.slack_rad

    def would_accept(self, t_s: float, p: np.ndarray, q: np.ndarray) -> bool:
        """Whether :meth:`check` would accept this sample (no state change)."""
        return self._ref is None or self._consistent(self._ref, t_s, p, q)

    def check(self, t_s: float, p: np.ndarray, q: np.ndarray) -> GateDecision:
        """Decide on one valid sample (time s, position m, unit quaternion) and update the gate.

        The time is the receipt time on the receiver's clock in :class:`TargetTracker` (never the sender's
        stamp: a stamp an hour ahead would otherwise make any jump reachable)."""
        sample = (float(t_s), p, q)
        if self._ref is None or self._consistent(self._ref, t_s, p, q):
            # Reachable from the reference, but if it also continues the rejected samples, those were
            # real: the object jumped there earlier, so the series has a discontinuity (re-acquire).
            continues_track = self._track_last is not None and self._consistent(self._track_last, t_s, p, q)
            self._ref = sample
            self._track_last, self._track_len = None, 0
            return GateDecision.REACQUIRED if continues_track else GateDecision.ACCEPTED
        if self._track_last is not None and self._consistent(self._track_last, t_s, p, q):
            self._track_len += 1
        else:
            self._track_len = 1
        self._track_last = sample
        if self._track_len >= self.reacquire_samples:
            self._ref = sample
            self._track_last, self._track_len = None, 0
            return GateDecision.REACQUIRED
        return GateDecision.REJECTED


# ----------------------------------------------------------------------------- twist estimate


class TwistEstimator:
    """Twist (linear m/s, world-frame angular rad/s) of a tracked frame from timed pose samples.

    Per accepted sample with ``dt = t − t_prev > 0``: raw rates ``v_raw = (p − p_prev)/dt`` and
    ``ω_raw = 2 log(q ⊗ q̄_prev)/dt`` (canonical log: sign flips of q cost nothing), then a critically
    damped second-order low-pass: two cascaded first-order stages ``y ← y + α (u − y)`` with
    ``α = 1 − exp(−2π f_c dt)`` (``f_c`` = ``cutoff_hz`` per stage; −3 dB at ≈ 0.64 f_c).

    Why this form: for constant linear/angular velocity the raw rates are exact, so the estimate is
    exact after a transient (step response ``1 − (1 + t/τ) e^{−t/τ}``, ``τ = 1/(2π f_c)``) whatever the
    sample spacing; when the object stops the raw rates are zero and the estimate decays to zero the
    same way; a constant acceleration a lags by ``2 τ a``. A first-order stage alone would pass the
    differentiated position noise flat up to Nyquist; the second stage cuts it ~5× more at 200 Hz.
    ``α ∝ dt`` for small dt bounds a tiny-dt sample's influence to ``≈ 2π f_c Δp``, so stamp jitter
    does not blow up. The first sample (and the first after a reset) gives a zero twist, the estimate
    ramps up from there (no velocity feedforward from a single difference). Non-increasing stamps are
    dropped (duplicates, out of order); a gap longer than ``reset_gap_s`` restarts from zero, since
    the mean rate over a long gap is not the current one.
    """

    def __init__(self, cutoff_hz: float = 5.0, reset_gap_s: float = 0.5) -> None:
        if not cutoff_hz > 0.0:
            raise ValueError("cutoff_hz must be > 0")
        self.cutoff_hz = float(cutoff_hz)
        self.reset_gap_s = float(reset_gap_s)
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._p = np.zeros(3)
        self._q = quat.IDENTITY.copy()
        self._stage1 = np.zeros(6)  # [v, ω] after the first low-pass stage
        self._twist = np.zeros(6)  # [v, ω] output

    @property
    def initialised(self) -> bool:
        return self._t is not None

    @property
    def linear(self) -> np.ndarray:
        """Estimated linear velocity (3,) m/s."""
        return self._twist[:3].copy()

    @property
    def angular(self) -> np.ndarray:
        """Estimated world-frame angular velocity (3,) rad/s."""
        return self._twist[3:].copy()

    def update(self, t_s: float, p: ArrayLike, q: ArrayLike) -> bool:
        """Feed one sample (stamp s, position m, unit quaternion scalar-first). False if dropped."""
        p = np.array(p, dtype=float)
        q = np.array(q, dtype=float)
        t_s = float(t_s)
        if self._t is not None:
            dt = t_s - self._t
            if not dt > 0.0:
                return False
            if dt > self.reset_gap_s:
                self.reset()
            else:
                w0, x0, y0, z0 = self._q.tolist()
                dq = quat.hamilton(*q.tolist(), w0, -x0, -y0, -z0)  # q ⊗ q̄_prev
                raw = np.concatenate([(p - self._p) / dt, 2.0 * quat.log(np.array(dq)) / dt])
                alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
                self._stage1 += alpha * (raw - self._stage1)
                self._twist += alpha * (self._stage1 - self._twist)
        self._t, self._p, self._q = t_s, p, q
        return True


# -------------------------------------------------------------------------------- staleness


class StalenessMonitor:
    """Time since the last good pose, on the receiver's clock (s); stale beyond ``timeout_s``."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.last_good_s: float | None = None

    def mark_good(self, now_s: float) -> None:
        self.last_good_s = float(now_s)

    def age_s(self, now_s: float) -> float:
        """Seconds since the last good pose; ``inf`` if none yet."""
        return math.inf if self.last_good_s is None else float(now_s) - self.last_good_s

    def is_stale(self, now_s: float) -> bool:
        """True when no good pose arrived for more than ``timeout_s`` (also before the first one)."""
        return self.age_s(now_s) > self.timeout_s


# ---------------------------------------------------------------------------------- pipeline


@dataclass
class TrackerConfig:
    """Everything :class:`TargetTracker` needs; units in the names (see the node's parameters).

    ``expected_frame_id``: the Vicon world frame the poses must be in (default ``map``, what the default
    bridge, OPT4SMART's, stamps with its ``world_frame`` default; dasc-lab: ``vicon/world``,
    motion_capture_tracking: ``world``; :data:`VICON_BRIDGES`). ``max_stamp_skew_s``: largest accepted
    difference between a header stamp and the receiver's clock, either way. ``allow_unstamped``: the
    source has no clock (stamp 0): use the receipt time. ``occluded_position_m``: the position the
    bridge reports for an occluded body in W (OPT4SMART: its ``map_xyz``, default the origin).
    ``symmetry_axis_obj``: the object's axis of rotational symmetry in O (default the bottle's z axis;
    ``()`` or zeros: not symmetric, the grasp follows the full measured orientation) and
    ``symmetry_hysteresis_rad`` how far the approach may lag the wanted direction, ``symmetry_approach_offset_m``
    the signed distance of the approach line from the base z-axis (0: radial)
    (:mod:`coupled_ds_ros.control.grasp_symmetry`). ``rest``: the hold of a target at rest at its recent
    mean (:mod:`coupled_ds_ros.control.rest_hold`; ``window_s = 0``: off).
    """

    T_bW: RigidTransform = field(default_factory=RigidTransform.identity)
    T_OG: RigidTransform = field(default_factory=RigidTransform.identity)
    quat_norm_tolerance: float = 0.05
    max_linear_speed_m_s: float = 3.0
    max_angular_speed_rad_s: float = 12.0
    outlier_slack_m: float = 0.02
    outlier_slack_rad: float = 0.1
    reacquire_samples: int = 10
    twist_cutoff_hz: float = 5.0
    reset_gap_s: float = 0.5
    expected_frame_id: str = "map"
    max_stamp_skew_s: float = 0.5
    allow_unstamped: bool = False
    occluded_position_m: tuple[float, float, float] = _ORIGIN
    symmetry_axis_obj: tuple[float, ...] = (0.0, 0.0, 1.0)
    symmetry_hysteresis_rad: float = DEFAULT_HYSTERESIS_RAD
    symmetry_approach_offset_m: float = UR5E_APPROACH_OFFSET_M
    rest: RestHoldConfig = field(default_factory=RestHoldConfig)

    def problem(self) -> str | None:
        """Why this configuration cannot be used (for a parameter callback), or None."""
        try:
            symmetry_axis(self.symmetry_axis_obj)
        except ValueError as exc:
            return str(exc)
        if not (math.isfinite(self.symmetry_hysteresis_rad) and 0.0 <= self.symmetry_hysteresis_rad <= math.pi):
            return f"symmetry_hysteresis_rad must be in [0, π] rad, got {self.symmetry_hysteresis_rad}"
        if not math.isfinite(self.symmetry_approach_offset_m):
            return f"symmetry_approach_offset_m must be finite (m), got {self.symmetry_approach_offset_m}"
        if not self.expected_frame_id:
            return "expected_frame_id is empty: give the Vicon world frame (e.g. 'map' for OPT4SMART)"
        if not self.max_stamp_skew_s > 0.0:
            return f"max_stamp_skew_s must be > 0 s, got {self.max_stamp_skew_s}"
        occ = np.asarray(self.occluded_position_m, dtype=float)
        if occ.shape != (3,) or not np.all(np.isfinite(occ)):
            return f"occluded_position_m must be 3 finite values [x, y, z] in m, got {self.occluded_position_m}"
        return self.rest.problem()


class TrackResult(NamedTuple):
    """One processed sample: ``reason`` is None when accepted; then the grasp pose ``T_bG`` (m, wxyz)
    and its twist (m/s, world-frame rad/s), all in the base frame b; ``held``: the pose is the mean of a
    target at rest and the twist zero (:mod:`coupled_ds_ros.control.rest_hold`)."""

    reason: DropReason | None
    reacquired: bool = False
    p_grasp_base: np.ndarray | None = None
    q_grasp_base: np.ndarray | None = None
    v_grasp_base: np.ndarray | None = None
    omega_grasp_base: np.ndarray | None = None
    held: bool = False

    @property
    def accepted(self) -> bool:
        return self.reason is None


class TargetTracker:
    """Vicon object pose in W → validated, outlier-gated grasp pose ``T_bG`` and its twist in b.

    Order per sample (:meth:`update`): frame (when given) against ``expected_frame_id``
    (``WRONG_FRAME``); :func:`judge_stamp` against the receipt time; :func:`validate_pose` (occlusion
    included, so occluded samples never reach the gate); stamp strictly after the last accepted
    sample's stamp, and for a sample the gate would reject, after the last rejected one
    (``STAMP_NOT_INCREASING``: duplicates and reordering; rejected samples never move the accepted
    stamp, so a stream of far-away poses cannot lock the real one out); :class:`OutlierGate` on the
    object pose in W at the **receipt time**; compose ``T_bG = T_bW T_WO T_OG`` (for a symmetric object,
    ``symmetry_axis_obj``, with ``T_OG`` turned about the object's axis to the approach that suits the arm:
    :class:`~coupled_ds_ros.control.grasp_symmetry.SymmetricGrasp`); :class:`TwistEstimator`
    on ``T_bG`` at the **stamp** (the twist is the grasp frame's, lever arm of the offset included);
    :class:`~coupled_ds_ros.control.rest_hold.RestHold`, which hands on the recent mean and a zero twist
    while the target is at rest (so the arm does not chase Vicon flicker). A re-acquisition restarts the
    estimator and the hold, so the jump itself never shows up as a velocity.
    ``dropped`` counts drops by reason; :attr:`last_accepted_s` is the receipt time of the last accepted
    sample (for freshness on the node's clock).
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        problem = self.config.problem()
        if problem:
            raise ValueError(problem)
        self.dropped: Counter[str] = Counter()
        self.accepted_count = 0
        self.reacquired_count = 0
        self.last_accepted_s: float | None = None
        self._build()

    def _build(self) -> None:
        c = self.config
        self.gate = OutlierGate(
            c.max_linear_speed_m_s, c.max_angular_speed_rad_s, c.outlier_slack_m, c.outlier_slack_rad,
            c.reacquire_samples,
        )
        self.estimator = TwistEstimator(c.twist_cutoff_hz, c.reset_gap_s)
        self.rest = RestHold(c.rest)
        self._occluded_p = np.asarray(c.occluded_position_m, dtype=float)
        self._last_stamp_s: float | None = None  # stamp of the last accepted sample
        self._track_stamp_s: float | None = None  # stamp of the last rejected (candidate-track) sample
        axis_O = symmetry_axis(c.symmetry_axis_obj)
        self.symmetry = None if axis_O is None else SymmetricGrasp(
            c.T_OG, axis_O, c.symmetry_hysteresis_rad, c.symmetry_approach_offset_m)

    def reconfigure(self, config: TrackerConfig) -> None:
        """New settings; the history restarts (a calibration change is a jump, not a motion)."""
        problem = config.problem()
        if problem:
            raise ValueError(problem)
        self.config = config
        self._build()

    def reset(self) -> None:
        """Forget the history (e.g. after the input went stale): next valid sample is accepted."""
        self.gate.reset()
        self.estimator.reset()
        self.rest.reset()
        if self.symmetry is not None:
            self.symmetry.reset()
        self._last_stamp_s = None
        self._track_stamp_s = None

    def age_s(self, now_s: float) -> float:
        """Seconds since the last accepted sample was received (node clock); ``inf`` before the first."""
        return math.inf if self.last_accepted_s is None else float(now_s) - self.last_accepted_s

    def _drop(self, reason: DropReason) -> TrackResult:
        self.dropped[reason.value] += 1
        return TrackResult(reason)

    def update(
        self,
        now_s: float,
        stamp_s: float,
        p_WO: ArrayLike,
        q_WO: ArrayLike,
        frame_id: str | None = None,
    ) -> TrackResult:
        """Process one measured object pose.

        Args:
            now_s: receipt time on the node's own clock (s).
            stamp_s: the message's header stamp (s; 0 = unstamped).
            p_WO: position of the object in the Vicon world W (m).
            q_WO: its orientation, scalar-first ``[w, x, y, z]`` (convert from the message's x, y, z, w).
            frame_id: the message's ``header.frame_id``; None skips the frame check (the caller has none).
        """
        c = self.config
        if frame_id is not None and frame_id != c.expected_frame_id:
            return self._drop(DropReason.WRONG_FRAME)
        stamp, reason = judge_stamp(now_s, stamp_s, c.max_stamp_skew_s, c.allow_unstamped)
        if reason is not None:
            return self._drop(reason)
        now_s = float(now_s)
        check = validate_pose(p_WO, q_WO, self.config.quat_norm_tolerance, self._occluded_p)
        if not check.ok:
            return self._drop(check.reason)
        if self._last_stamp_s is not None and not stamp > self._last_stamp_s:
            return self._drop(DropReason.STAMP_NOT_INCREASING)
        if (self._track_stamp_s is not None and not stamp > self._track_stamp_s
                and not self.gate.would_accept(now_s, check.p, check.q)):
            return self._drop(DropReason.STAMP_NOT_INCREASING)
        decision = self.gate.check(now_s, check.p, check.q)
        if decision is GateDecision.REJECTED:
            self._track_stamp_s = stamp
            return self._drop(DropReason.OUTLIER)
        self._last_stamp_s, self._track_stamp_s = stamp, None
        self.last_accepted_s = now_s
        reacquired = decision is GateDecision.REACQUIRED
        if reacquired:
            self.reacquired_count += 1
            self.estimator.reset()
            self.rest.reset()
            if self.symmetry is not None:
                self.symmetry.reset()
        if self.symmetry is None:
            p_bG, q_bG = compose_grasp_pose(self.config.T_bW, check.p, check.q, self.config.T_OG)
        else:  # the grasp chosen about the object's axis (grasp_symmetry): T_bO first, then the family member
            p_bO, q_bO = compose_grasp_pose(self.config.T_bW, check.p, check.q, _IDENTITY_T)
            p_bG, q_bG = self.symmetry.choose(p_bO, q_bO)
        self.estimator.update(stamp, p_bG, q_bG)  # on every sample: its state is current when motion starts
        self.accepted_count += 1
        out = self.rest.update(stamp, p_bG, q_bG)
        if out.held:
            return TrackResult(None, reacquired, out.p, out.q, np.zeros(3), np.zeros(3), held=True)
        return TrackResult(None, reacquired, p_bG, q_bG, self.estimator.linear, self.estimator.angular)
