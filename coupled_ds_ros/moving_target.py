"""Moving-target math (SPEC §2.8) and Vicon target filtering. No ROS imports.

Frames: robot base **b**, Vicon world **W**, tracked object **O** (the bottle), grasp frame **G**, end
effector **E**. A pose ``T_ab = (p, q)`` is the pose of frame b expressed in frame a: position in metres,
quaternion Hamilton scalar-first ``[w, x, y, z]`` (SPEC §1), so ``p_a = R(q) p_b + p``. Angular velocities
are world-frame (spatial) vectors in rad/s, expressed in the frame named by the variable (``_base``).

Two groups of functions:

- the per-tick re-anchoring used by the DS node at 0.5–1 kHz, :func:`pose_in_grasp_frame` and
  :func:`twist_to_base` (plus the inverse :func:`twist_in_grasp_frame`): single pose, scalar arithmetic,
  one small array out per result;
- the per-Vicon-message pipeline used by the target node at 100–250 Hz: :func:`validate_pose`,
  :class:`OutlierGate`, :class:`TwistEstimator`, :class:`StalenessMonitor`, and :class:`TargetTracker`
  which chains them with the calibration ``T_bG = T_bW T_WO T_OG``.
"""

from __future__ import annotations

import enum
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from coupled_ds_ros import quaternion as quat

ArrayLike = np.ndarray | list[float] | tuple[float, ...]

# ------------------------------------------------------------------------ scalar kernels (lean)
# Plain-float arithmetic: for one pose this is several times faster than broadcasting numpy calls.


def _floats(a: ArrayLike) -> list[float]:
    """Plain floats of a small vector (``tolist`` is the fast path for numpy input)."""
    return a.tolist() if type(a) is np.ndarray else [float(v) for v in a]


def _qmul(aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float):
    """Hamilton product of two scalar-first quaternions given as floats; returns a 4-tuple."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _rotate(w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float):
    """``R(q) v`` for a unit quaternion given as floats: ``v + w t + r × t`` with ``t = 2 r × v``."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


# --------------------------------------------------------------------------- rigid transforms


@dataclass(frozen=True, eq=False)
class RigidTransform:
    """Pose ``T_ab`` of frame b in frame a: ``p`` (3,) in m, ``q`` (4,) unit, scalar-first ``[w, x, y, z]``.

    ``T_ab.compose(T_bc) = T_ac``; ``T_ab.apply(p_b) = p_a``; ``T_ab.inverse() = T_ba``.
    """

    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())

    def __post_init__(self) -> None:
        p = np.asarray(self.p, dtype=float).reshape(3)
        q = quat.normalize(np.asarray(self.q, dtype=float).reshape(4))
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "q", q)

    @classmethod
    def identity(cls) -> RigidTransform:
        return cls()

    def compose(self, other: RigidTransform) -> RigidTransform:
        """``T_ab ∘ T_bc = T_ac``: ``p = p_ab + R_ab p_bc``, ``q = q_ab ⊗ q_bc``."""
        return RigidTransform(self.p + quat.rotate(self.q, other.p), quat.mul(self.q, other.q))

    def inverse(self) -> RigidTransform:
        """``T_ba`` from ``T_ab``: ``p = −R_abᵀ p_ab``, ``q = q̄_ab``."""
        q_inv = quat.conj(self.q)
        return RigidTransform(-quat.rotate(q_inv, self.p), q_inv)

    def apply(self, point_b: ArrayLike) -> np.ndarray:
        """Point(s) in frame b (shape ``(..., 3)``) → frame a."""
        return self.p + quat.rotate(self.q, np.asarray(point_b, dtype=float))

    def matrix(self) -> np.ndarray:
        """4×4 homogeneous matrix."""
        T = np.eye(4)
        T[:3, :3] = quat.to_matrix(self.q)
        T[:3, 3] = self.p
        return T


def compose_grasp_pose(
    T_bW: RigidTransform, p_WO: ArrayLike, q_WO: ArrayLike, T_OG: RigidTransform
) -> tuple[np.ndarray, np.ndarray]:
    """Grasp pose in the base frame, ``T_bG = T_bW T_WO T_OG`` (SPEC §2.8).

    ``T_bW`` is the pose of the Vicon world in the robot base (calibration), ``(p_WO, q_WO)`` the
    measured object pose in the Vicon world, ``T_OG`` the grasp offset (pose of G in the object frame).
    Returns ``(p_bG (3,) m, q_bG (4,) scalar-first)``.
    """
    bw, bx, by, bz = T_bW.q.tolist()
    ow, ox, oy, oz = _floats(q_WO)
    q_bO = _qmul(bw, bx, by, bz, ow, ox, oy, oz)
    gx, gy, gz = _rotate(ow, ox, oy, oz, *T_OG.p.tolist())  # R_WO p_OG
    px, py, pz = _floats(p_WO)
    p_WG = (px + gx, py + gy, pz + gz)
    rx, ry, rz = _rotate(bw, bx, by, bz, *p_WG)
    p_b = T_bW.p
    q_bG = _qmul(*q_bO, *T_OG.q.tolist())
    return np.array([p_b[0] + rx, p_b[1] + ry, p_b[2] + rz]), np.array(q_bG)


# ------------------------------------------------------------------- re-anchoring (DS per tick)


def pose_in_grasp_frame(
    p_E: ArrayLike, q_E: ArrayLike, p_G: ArrayLike, q_G: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """End-effector pose expressed in the grasp frame G (space B of SPEC §1, §2.8).

    ``x′ = R_Gᵀ (p_E − p_G)``, ``q′ = q̄_G ⊗ q_E``. Inputs ``p_E, p_G`` (3,) m and ``q_E, q_G`` (4,)
    unit scalar-first, all in the same (base) frame. Returns ``(x′ (3,) m, q′ (4,))``; q′ keeps the sign
    that the inputs give (the DS uses the canonical log, so the sign does not matter there).
    """
    gw, gx, gy, gz = _floats(q_G)
    ew, ex, ey, ez = _floats(q_E)
    (ax, ay, az), (bx, by, bz) = _floats(p_E), _floats(p_G)
    x_G = _rotate(gw, -gx, -gy, -gz, ax - bx, ay - by, az - bz)  # R_Gᵀ = R(q̄_G)
    q_rel = _qmul(gw, -gx, -gy, -gz, ew, ex, ey, ez)
    return np.array(x_G), np.array(q_rel)


def twist_to_base(
    xdot_G: ArrayLike,
    omega_rel_G: ArrayLike,
    p_E: ArrayLike,
    p_G: ArrayLike,
    q_G: ArrayLike,
    v_G: ArrayLike,
    omega_G: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """End-effector twist in the base frame from the DS twist in the grasp frame (SPEC §2.8).

    ``v_E = R_G ẋ′ + v_G + ω_G × (p_E − p_G)``, ``ω_E = R_G ω′ + ω_G``.

    - ``xdot_G`` ẋ′ (3,) m/s and ``omega_rel_G`` ω′ (3,) rad/s: the DS output in G coordinates (ω′ is the
      world-frame angular velocity of q′, expressed in G);
    - ``p_E``, ``p_G`` (3,) m and ``q_G`` (4,) scalar-first: current end-effector position and grasp pose
      in the base frame;
    - ``v_G`` (3,) m/s, ``omega_G`` (3,) rad/s: the grasp frame's own twist in the base frame (zeros for
      a static target).

    Returns ``(v_E (3,) m/s, ω_E (3,) rad/s)`` in the base frame.
    """
    gw, gx, gy, gz = _floats(q_G)
    ax, ay, az = _rotate(gw, gx, gy, gz, *_floats(xdot_G))
    bx, by, bz = _rotate(gw, gx, gy, gz, *_floats(omega_rel_G))
    wx, wy, wz = _floats(omega_G)
    (ex, ey, ez), (gpx, gpy, gpz), (vx, vy, vz) = _floats(p_E), _floats(p_G), _floats(v_G)
    rx, ry, rz = ex - gpx, ey - gpy, ez - gpz
    v_E = (ax + vx + (wy * rz - wz * ry), ay + vy + (wz * rx - wx * rz), az + vz + (wx * ry - wy * rx))
    return np.array(v_E), np.array([bx + wx, by + wy, bz + wz])


def twist_in_grasp_frame(
    v_E: ArrayLike,
    omega_E: ArrayLike,
    p_E: ArrayLike,
    p_G: ArrayLike,
    q_G: ArrayLike,
    v_G: ArrayLike,
    omega_G: ArrayLike,
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`twist_to_base`: the end effector's twist relative to the moving grasp frame.

    ``ẋ′ = R_Gᵀ (v_E − v_G − ω_G × (p_E − p_G))``, ``ω′ = R_Gᵀ (ω_E − ω_G)``; same frames and units.
    """
    gw, gx, gy, gz = _floats(q_G)
    wx, wy, wz = _floats(omega_G)
    (ex, ey, ez), (gpx, gpy, gpz), (vx, vy, vz) = _floats(p_E), _floats(p_G), _floats(v_G)
    rx, ry, rz = ex - gpx, ey - gpy, ez - gpz
    (uex, uey, uez), (oex, oey, oez) = _floats(v_E), _floats(omega_E)
    ux = uex - vx - (wy * rz - wz * ry)
    uy = uey - vy - (wz * rx - wx * rz)
    uz = uez - vz - (wx * ry - wy * rx)
    xdot = _rotate(gw, -gx, -gy, -gz, ux, uy, uz)
    omega_rel = _rotate(gw, -gx, -gy, -gz, oex - wx, oey - wy, oez - wz)
    return np.array(xdot), np.array(omega_rel)


# ------------------------------------------------------------------------------- validation


class DropReason(enum.StrEnum):
    """Why a Vicon sample was dropped; the value is the counter key and the word in the logs."""

    NON_FINITE = "non_finite"  # NaN or inf anywhere in the pose
    ALL_ZERO = "all_zero"  # position and quaternion all exactly 0: the occlusion sentinel of some bridges
    ZERO_QUATERNION = "zero_quaternion"  # quaternion norm ≈ 0 with a non-zero position
    NON_UNIT_QUATERNION = "non_unit_quaternion"  # |‖q‖ − 1| above the tolerance
    WRONG_FRAME = "wrong_frame"  # header.frame_id is not the expected Vicon frame
    STAMP_NOT_INCREASING = "stamp_not_increasing"  # duplicated or out-of-order header stamp
    OUTLIER = "outlier"  # a jump faster than the object can move


class PoseCheck(NamedTuple):
    """Result of :func:`validate_pose`: the (normalised) pose, or ``None``s and the reason."""

    p: np.ndarray | None
    q: np.ndarray | None
    reason: DropReason | None

    @property
    def ok(self) -> bool:
        return self.reason is None


_ZERO_NORM = 1e-6


def validate_pose(p: ArrayLike, q: ArrayLike, unit_tolerance: float = 0.05) -> PoseCheck:
    """Check one measured pose (position m, quaternion scalar-first) and normalise its quaternion.

    Dropped, in this order: any NaN/inf → ``NON_FINITE``; position and quaternion all exactly zero (the
    occlusion sentinel) → ``ALL_ZERO``; quaternion norm below 1e-6 → ``ZERO_QUATERNION``;
    ``|‖q‖ − 1| > unit_tolerance`` → ``NON_UNIT_QUATERNION`` (a corrupted message, not rounding).
    Smaller deviations are normalised away. The identity ``(w=1)``, a default-constructed ROS
    Quaternion, is valid, also at the origin; ``q`` and ``−q`` are both valid.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return PoseCheck(None, None, DropReason.NON_FINITE)
    n = math.sqrt(float(q @ q))
    if n < _ZERO_NORM:
        if not np.any(p) and not np.any(q):
            return PoseCheck(None, None, DropReason.ALL_ZERO)
        return PoseCheck(None, None, DropReason.ZERO_QUATERNION)
    if abs(n - 1.0) > unit_tolerance:
        return PoseCheck(None, None, DropReason.NON_UNIT_QUATERNION)
    return PoseCheck(p.copy(), q / n, None)


# -------------------------------------------------------------------------- outlier rejection


class GateDecision(enum.Enum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"
    REACQUIRED = "reacquired"  # a sustained new pose accepted as a teleport / re-acquisition


_Sample = tuple[float, np.ndarray, np.ndarray]  # (stamp s, position m, unit quaternion)


class OutlierGate:
    """Rejects pose jumps that the object cannot physically make.

    **Rule.** Let ``(t₀, p₀, q₀)`` be the last accepted sample. A sample ``(t, p, q)`` is *consistent*
    with it when ``‖p − p₀‖ ≤ v_max (t − t₀) + slack_m`` and ``d(q, q₀) ≤ ω_max (t − t₀) + slack_rad``
    (``d`` the rotation angle of SPEC §1; the slacks absorb measurement noise at small dt). Consistent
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
        max_speed_mps: float = 3.0,
        max_angular_speed_radps: float = 12.0,
        slack_m: float = 0.02,
        slack_rad: float = 0.1,
        reacquire_samples: int = 10,
    ) -> None:
        if reacquire_samples < 2:
            raise ValueError("reacquire_samples must be ≥ 2 (1 would accept every jump)")
        self.max_speed_mps = float(max_speed_mps)
        self.max_angular_speed_radps = float(max_angular_speed_radps)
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
        if math.sqrt(float(dp @ dp)) > self.max_speed_mps * dt + self.slack_m:
            return False
        dot = min(abs(float(q @ a[2])), 1.0)
        return 2.0 * math.acos(dot) <= self.max_angular_speed_radps * dt + self.slack_rad

    def check(self, t_s: float, p: np.ndarray, q: np.ndarray) -> GateDecision:
        """Decide on one valid sample (stamp s, position m, unit quaternion) and update the gate."""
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
                dq = _qmul(*q.tolist(), w0, -x0, -y0, -z0)  # q ⊗ q̄_prev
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
    """Everything :class:`TargetTracker` needs; units in the names (see the node's parameters)."""

    T_bW: RigidTransform = field(default_factory=RigidTransform.identity)
    T_OG: RigidTransform = field(default_factory=RigidTransform.identity)
    quat_norm_tolerance: float = 0.05
    max_linear_speed_mps: float = 3.0
    max_angular_speed_radps: float = 12.0
    outlier_slack_m: float = 0.02
    outlier_slack_rad: float = 0.1
    reacquire_samples: int = 10
    twist_cutoff_hz: float = 5.0
    reset_gap_s: float = 0.5


class TrackResult(NamedTuple):
    """One processed sample: ``reason`` is None when accepted; then the grasp pose ``T_bG`` (m, wxyz)
    and its twist (m/s, world-frame rad/s), all in the base frame b."""

    reason: DropReason | None
    reacquired: bool = False
    p_grasp_base: np.ndarray | None = None
    q_grasp_base: np.ndarray | None = None
    v_grasp_base: np.ndarray | None = None
    omega_grasp_base: np.ndarray | None = None

    @property
    def accepted(self) -> bool:
        return self.reason is None


class TargetTracker:
    """Vicon object pose in W → validated, outlier-gated grasp pose ``T_bG`` and its twist in b.

    Order per sample: :func:`validate_pose`; stamp strictly after the last valid sample's stamp
    (else ``STAMP_NOT_INCREASING``); :class:`OutlierGate` on the object pose in W (the bottle's own
    speed limits); compose ``T_bG = T_bW T_WO T_OG``; :class:`TwistEstimator` on ``T_bG`` (so the
    twist is the grasp frame's, lever arm of the offset included). A re-acquisition restarts the
    estimator so the jump itself never shows up as a velocity. ``dropped`` counts drops by reason.
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.dropped: Counter[str] = Counter()
        self.accepted_count = 0
        self.reacquired_count = 0
        self._build()

    def _build(self) -> None:
        c = self.config
        self.gate = OutlierGate(
            c.max_linear_speed_mps, c.max_angular_speed_radps, c.outlier_slack_m, c.outlier_slack_rad,
            c.reacquire_samples,
        )
        self.estimator = TwistEstimator(c.twist_cutoff_hz, c.reset_gap_s)
        self._last_stamp_s: float | None = None

    def reconfigure(self, config: TrackerConfig) -> None:
        """New settings; the history restarts (a calibration change is a jump, not a motion)."""
        self.config = config
        self._build()

    def reset(self) -> None:
        """Forget the history (e.g. after the input went stale): next valid sample is accepted."""
        self.gate.reset()
        self.estimator.reset()
        self._last_stamp_s = None

    def _drop(self, reason: DropReason) -> TrackResult:
        self.dropped[reason.value] += 1
        return TrackResult(reason)

    def update(self, stamp_s: float, p_WO: ArrayLike, q_WO: ArrayLike) -> TrackResult:
        """Process one measured object pose (stamp s, position m in W, quaternion scalar-first)."""
        check = validate_pose(p_WO, q_WO, self.config.quat_norm_tolerance)
        if not check.ok:
            return self._drop(check.reason)
        if self._last_stamp_s is not None and not stamp_s > self._last_stamp_s:
            return self._drop(DropReason.STAMP_NOT_INCREASING)
        self._last_stamp_s = float(stamp_s)
        decision = self.gate.check(stamp_s, check.p, check.q)
        if decision is GateDecision.REJECTED:
            return self._drop(DropReason.OUTLIER)
        reacquired = decision is GateDecision.REACQUIRED
        if reacquired:
            self.reacquired_count += 1
            self.estimator.reset()
        p_bG, q_bG = compose_grasp_pose(self.config.T_bW, check.p, check.q, self.config.T_OG)
        self.estimator.update(stamp_s, p_bG, q_bG)
        self.accepted_count += 1
        return TrackResult(None, reacquired, p_bG, q_bG, self.estimator.linear, self.estimator.angular)
