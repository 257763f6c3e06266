"""The coupled position + orientation DS learned from one demonstration (docs/design.md §2.2, 2.4–2.7).

From a demonstration B (in its grasp frame G) build

- A = ``{s_i x′_1, (q′_1)^{s_i}}`` and D = ``{s_i x′_1, q_I}`` with ``s_i = (N − i)/(N − 1)``;
- Φ1: A → B (translations + rotations) and Φ2: D → A (rotations only, ``q = g2(x)``);
- in A: ``ẋ = γ1(x) P x`` and ``ω = γ2 β log(q ⊗ ḡ2(x)) + Ad(e) J_ω2(x) ẋ``;

and evaluate the world-frame twist at any pose of B by ``Φ1⁻¹``, the DS in A, and the push-forward
``ẋ′ = J_h1 ẋ``, ``ω′ = J_ω1 ẋ + R(g1) ω``. Positions in m, time in s, quaternions scalar-first,
angular velocities in rad/s in the world (grasp) frame.

Two evaluation paths give the same numbers: :meth:`CoupledDS.twist` (numpy, batched over points)
and :class:`TwistEvaluator` (compiled, one pose per call: the control tick).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from coupled_ds_ros.core import _kernels
from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.demonstration import (
    Demonstration,
    GraspFrameDemonstration,
    check_rotation_range,
    to_grasp_frame,
)
from coupled_ds_ros.core.diffeomorphism import (
    FitReport,
    FitSettings,
    PoseDiffeomorphism,
    fit_pose_diffeomorphism,
)


@dataclass(frozen=True)
class DSSettings:
    """Settings of the DS (defaults follow docs/design.md §2.5, 2.7).

    Attributes:
        n_samples: demonstration resampling N (uniform in time).
        lambda2: transverse gain λ2 of P (λ1 = 1): perturbations are pulled back to the line this
            many times faster than motion along it.
        r0_fraction: r0 as a fraction of ‖x′_1‖: below ~r0 from the goal the speed falls linearly.
        orientation_gain_per_s: the orientation feedback gain β < 0 of ``ω = γ2 β log(e)``, 1/s (the
            angle decays at rate ½ γ2 |β| per second). (Not the fit's β: ``FitSettings.position_step_fraction``.)
        max_feedback_angular_speed_rad_s: γ2 saturates the feedback term to this speed (rad/s).
        hysteresis: δ of the 180° flip rule (docs/design.md §2.7), on the scalar part of the error quaternion.
        check_starts: random starts of the fit-time rollout check (:func:`check_rollouts`); 0 skips it.
        fit: settings of both diffeomorphism fits.
    """

    n_samples: int = 200
    lambda2: float = 4.0
    r0_fraction: float = 0.03
    orientation_gain_per_s: float = -4.0
    max_feedback_angular_speed_rad_s: float = 1.5
    hysteresis: float = 0.05
    check_starts: int = 32
    fit: FitSettings = field(default_factory=FitSettings)

    def __post_init__(self) -> None:
        checks = [
            (10 <= self.n_samples <= 5000, "n_samples must be in [10, 5000]"),
            (1.0 <= self.lambda2 <= 50.0, "lambda2 must be in [1, 50]"),
            (0.0 < self.r0_fraction <= 0.5, "r0_fraction must be in (0, 0.5]"),
            (-50.0 <= self.orientation_gain_per_s < 0.0, "orientation_gain_per_s must be negative (and >= -50)"),
            (self.max_feedback_angular_speed_rad_s > 0.0, "max_feedback_angular_speed_rad_s must be > 0"),
            (0.0 <= self.hysteresis < 1.0, "hysteresis must be in [0, 1)"),
            (0 <= self.check_starts <= 10000, "check_starts must be in [0, 10000]"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"DSSettings: {message}")


@dataclass
class Rollout:
    """States of M rollouts: ``t`` (T,) s, ``x`` (M, T, 3) m, ``q`` (M, T, 4), the Lyapunov function
    ``V = ‖Φ1⁻¹(x)‖²`` (M, T) m²; ``converged_step`` (M,) index of the first state within tolerance
    (−1 if none; the state is held from there)."""

    t: np.ndarray
    x: np.ndarray
    q: np.ndarray
    V: np.ndarray
    converged_step: np.ndarray

    @property
    def converged(self) -> np.ndarray:
        return self.converged_step >= 0

    @property
    def time_to_converge_s(self) -> np.ndarray:
        return np.where(self.converged, self.t[np.maximum(self.converged_step, 0)], np.nan)


@dataclass
class CoupledDS:
    """A fitted coupled DS. Build with :meth:`fit`; save/load with :mod:`coupled_ds_ros.core.model_io`."""

    phi1: PoseDiffeomorphism
    phi2: PoseDiffeomorphism
    P: np.ndarray
    v_lat: float
    r0_m: float
    demo: GraspFrameDemonstration
    settings: DSSettings
    fit_reports: dict[str, FitReport] = field(default_factory=dict)
    #: the fit-time rollout check (None for a loaded model: it is not stored in the file).
    rollout_check: RolloutCheck | None = None
    #: the demonstrations of a fit from several (each in its own grasp frame, anchored at the model's goal;
    #: ``demo`` is then their mean, ``core.multi_demo``); empty for one demonstration. Not stored in the file.
    demos: tuple[GraspFrameDemonstration, ...] = ()

    @property
    def all_demos(self) -> tuple[GraspFrameDemonstration, ...]:
        """``demo`` and every one of ``demos`` (the rollout check starts from each one's start)."""
        return (self.demo, *self.demos)

    # ---------------------------------------------------------------------------- building

    @classmethod
    def fit(cls, demonstration: Demonstration, settings: DSSettings | None = None) -> CoupledDS:
        """Learn the DS from one demonstration (any frame; its last pose is the grasp).

        Raises:
            DemonstrationError: the demonstration turns more than 180° towards its final pose.
            UnsafeModelError: the fitted model fails the rollout check (:func:`check_rollouts`).
        """
        s = settings or DSSettings()
        check_rotation_range(demonstration)
        demo_b = to_grasp_frame(demonstration, s.n_samples)
        return cls.fit_checked(lambda s_fit: cls._fit_grasp_frame(demo_b, s_fit), s)

    @classmethod
    def fit_checked(cls, build: Callable[[DSSettings], CoupledDS], s: DSSettings) -> CoupledDS:
        """``build(s)``, then the rollout check (:func:`check_rollouts`) and, while it fails, ``build`` again
        with each of :data:`FALLBACK_FITS` (docs/method.md §1(f)).

        Raises:
            UnsafeModelError: every attempt fails the check (each one named in the message).
        """
        ds = build(s)
        if s.check_starts > 0:
            ds.rollout_check = check_rollouts(ds, s.check_starts, stop_at_failure=True)
            tried = [ds.rollout_check.describe()]
            # A refused fit is an ill-conditioned Φ1 (LASA BendedLine: a speed spike of 1 m/s where
            # σ_min(J_h1) ~ 2e-4): refit with gentler greedy steps before refusing (docs/method.md §1(e)).
            for change in FALLBACK_FITS:
                if ds.rollout_check.ok:
                    break
                fit_m = replace(s.fit, **{k: min(v, getattr(s.fit, k)) for k, v in change.items()})
                if fit_m == s.fit:
                    continue
                ds = build(replace(s, fit=fit_m))
                ds.rollout_check = check_rollouts(ds, s.check_starts, stop_at_failure=True)
                label = ", ".join(f"{_FIT_SYMBOLS[k]} = {getattr(fit_m, k):g}" for k in change)
                tried.append(f"{label}: {ds.rollout_check.describe()}")
            if not ds.rollout_check.ok:
                raise UnsafeModelError("fit refused: " + "; refit with ".join(tried))
        return ds

    @classmethod
    def _fit_grasp_frame(cls, demo_b: GraspFrameDemonstration, s: DSSettings) -> CoupledDS:
        A_x, A_q, D_q = latent_trajectories(demo_b)
        phi1, rep1 = fit_pose_diffeomorphism(A_x, A_q, demo_b.x, demo_b.q, s.fit, translate=True)
        phi2, rep2 = fit_pose_diffeomorphism(A_x, D_q, A_x, A_q, s.fit, translate=False)
        x1 = A_x[0]
        length = float(np.linalg.norm(x1))
        u = x1 / length
        P = -(np.outer(u, u) + s.lambda2 * (np.eye(3) - np.outer(u, u)))
        v_lat = length / demo_b.duration_s
        return cls(phi1, phi2, P, v_lat, s.r0_fraction * length, demo_b, s, {"phi1": rep1, "phi2": rep2})

    @property
    def lambda1(self) -> float:
        return float(-np.max(np.linalg.eigvalsh(self.P)))

    # ------------------------------------------------------------------------- evaluation

    def twist(self, x_b: np.ndarray, q_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame twist ``(ẋ′ (N, 3) m/s, ω′ (N, 3) rad/s)`` at poses of B (batched numpy).

        Stateless: the error quaternion takes the canonical side (no hysteresis).
        """
        x_b = np.asarray(x_b, dtype=float).reshape(-1, 3)
        q_b = np.asarray(q_b, dtype=float).reshape(-1, 4)
        x, _ = self.phi1.inverse(x_b)
        _, g1, J_h1, J_w1 = self.phi1.forward_with_jacobians(x)
        xd, omega = self.latent_twist(x, quat.mul(quat.conj(g1), q_b))
        v_b = _matvec(J_h1, xd)
        w_b = _matvec(J_w1, xd) + _matvec(quat.to_matrix(g1), omega)
        return v_b, w_b

    def latent_twist(self, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The DS in A (docs/design.md §2.5): ``ẋ = γ1 P x``, ``ω = γ2 β log(e) + Ad(e) J_ω2 ẋ``, ``e = q ⊗ ḡ2(x)``.

        x (N, 3) m, q (N, 4) → (ẋ (N, 3) m/s, ω (N, 3) rad/s, world frame). Canonical log.
        """
        _, g2, _, J_w2 = self.phi2.forward_with_jacobians(x)
        xd = self.latent_velocity(x)
        e = quat.canonical(quat.mul(q, quat.conj(g2)))
        omega = self._feedback(quat.log(e)) + _matvec(quat.to_matrix(e), _matvec(J_w2, xd))
        return xd, omega

    def latent_velocity(self, x: np.ndarray) -> np.ndarray:
        """``ẋ = γ1(x) P x`` in A (N, 3) → (N, 3) m/s."""
        px = np.asarray(x, dtype=float) @ self.P.T
        gamma1 = self.v_lat / np.sqrt(np.sum(px * px, axis=-1) + (self.lambda1 * self.r0_m) ** 2)
        return gamma1[..., None] * px

    def _feedback(self, log_e: np.ndarray) -> np.ndarray:
        fb = self.settings.orientation_gain_per_s * log_e
        n = np.linalg.norm(fb, axis=-1, keepdims=True)
        limit = self.settings.max_feedback_angular_speed_rad_s
        return np.where(n > limit, fb * (limit / np.maximum(n, 1e-300)), fb)

    def to_latent(self, x_b: np.ndarray, q_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Φ1⁻¹: poses of B → poses of A."""
        return self.phi1.inverse(np.asarray(x_b, dtype=float).reshape(-1, 3), np.asarray(q_b).reshape(-1, 4))

    def lyapunov(self, x_b: np.ndarray) -> np.ndarray:
        """``V = ‖Φ1⁻¹(x′)‖²`` (m²), non-increasing along position trajectories."""
        x, _ = self.phi1.inverse(np.asarray(x_b, dtype=float).reshape(-1, 3))
        return np.sum(x * x, axis=1)

    def evaluator(self) -> TwistEvaluator:
        """A compiled single-pose evaluator with the 180° hysteresis (for control loops)."""
        return TwistEvaluator(self)

    def _kernel_args(self) -> tuple:
        p1, p2 = self.phi1, self.phi2
        return (
            p1.kind, p1.center, p1.vector, p1.width,
            p2.kind, p2.center, p2.vector, p2.width,
            np.ascontiguousarray(self.P), float(self.v_lat), float(self.lambda1 * self.r0_m),
            float(self.settings.orientation_gain_per_s), float(self.settings.max_feedback_angular_speed_rad_s),
        )  # fmt: skip

    # ---------------------------------------------------------------------------- rollout

    def rollout(
        self,
        x0_b: np.ndarray,
        q0_b: np.ndarray,
        duration_s: float,
        dt_s: float = 0.005,
        tol_position_m: float = 0.0,
        tol_orientation_rad: float = 0.0,
        max_linear_m_s: float = 0.0,
        max_angular_rad_s: float = 0.0,
    ) -> Rollout:
        """Integrate the DS in B from M starts (x0 (M, 3), q0 (M, 4)), exp-integrating orientation.

        With tolerances > 0, a start stops once within both of the attractor (``converged_step``).
        ``max_linear_m_s`` / ``max_angular_rad_s`` (> 0) scale the whole twist by one factor.
        """
        if not (dt_s > 0 and duration_s > 0):
            raise ValueError(f"dt_s and duration_s must be > 0, got {dt_s}, {duration_s}")
        x0 = np.ascontiguousarray(np.asarray(x0_b, dtype=float).reshape(-1, 3))
        q0 = np.ascontiguousarray(quat.normalize(np.asarray(q0_b, dtype=float).reshape(-1, 4)))
        if len(x0) != len(q0):
            raise ValueError(f"{len(x0)} start positions but {len(q0)} start orientations")
        n_steps = int(np.ceil(duration_s / dt_s))
        xs = np.empty((len(x0), n_steps + 1, 3))
        qs = np.empty((len(x0), n_steps + 1, 4))
        V = np.empty((len(x0), n_steps + 1))
        done = np.empty(len(x0), dtype=np.int64)
        _kernels.rollout(
            x0, q0, float(dt_s), n_steps, float(tol_position_m), float(tol_orientation_rad),
            *self._kernel_args(), float(self.settings.hysteresis),
            float(max_linear_m_s), float(max_angular_rad_s), xs, qs, V, done,
        )  # fmt: skip
        return Rollout(np.arange(n_steps + 1) * dt_s, xs, qs, V, done)


class TwistEvaluator:
    """Single-pose twist evaluation for a control loop (compiled; ~tens of µs at K ≈ 150).

    Keeps the sign of the orientation error between calls, so that at 180° the field picks one
    side and flips only past the hysteresis (docs/design.md §2.7). Call :meth:`reset` when the target jumps.

    A caller that runs the DS kernel inside a larger compiled call (``core/ds_step_kernel.py``) passes
    :attr:`kernel_args`, :attr:`hysteresis_now`, :attr:`error_prev`, :attr:`error_out`,
    :attr:`latent_position` and :attr:`twist_out` to it, then calls :meth:`commit` (what :meth:`__call__`
    does around ``_kernels.ds_twist``).
    """

    def __init__(self, ds: CoupledDS) -> None:
        self._args = ds._kernel_args()
        self._hysteresis = float(ds.settings.hysteresis)
        self._out = np.zeros(6)
        self._e_prev = np.array([1.0, 0.0, 0.0, 0.0])
        self._e_out = np.zeros(4)
        self.latent_position = np.zeros(3)  # Φ1⁻¹ of the last pose evaluated (m)
        self._x = np.zeros(3)
        self._q = np.zeros(4)
        self._fresh = True
        self(np.array([0.1, 0.0, 0.0]), quat.IDENTITY)  # compile / load the cache now, not on tick 1
        self.reset()

    def reset(self) -> None:
        """Forget the error-sign history (next call takes the canonical side)."""
        self._fresh = True
        self._e_prev[:] = (1.0, 0.0, 0.0, 0.0)

    @property
    def kernel_args(self) -> tuple:
        """The fitted model as the arguments of ``_kernels.ds_twist`` after the pose (read-only)."""
        return self._args

    @property
    def hysteresis_now(self) -> float:
        """The hysteresis δ for the next evaluation; −1 after :meth:`reset` (take the canonical side)."""
        return -1.0 if self._fresh else self._hysteresis

    @property
    def error_prev(self) -> np.ndarray:
        """The side memory: the error quaternion (scalar-first) of the last evaluation (4,), read by the kernel."""
        return self._e_prev

    @property
    def error_out(self) -> np.ndarray:
        """The buffer (4,) the kernel writes this evaluation's error quaternion into; :meth:`commit` keeps it."""
        return self._e_out

    @property
    def twist_out(self) -> np.ndarray:
        """The buffer (6,) the kernel writes the twist ``[v m/s, ω rad/s]`` (grasp frame) into."""
        return self._out

    def commit(self) -> None:
        """After a kernel call on these buffers: keep :attr:`error_out` as the side memory."""
        self._e_prev[:] = self._e_out
        self._fresh = False

    def __call__(self, x_b: np.ndarray, q_b: np.ndarray) -> np.ndarray:
        """Twist ``[v (3) m/s, ω (3) rad/s]`` (world/grasp frame) at the pose (x_b m, q_b wxyz) of B.

        Returns a view of an internal buffer: copy it if you keep it across calls.
        """
        self._x[:] = x_b
        self._q[:] = q_b
        h = -1.0 if self._fresh else self._hysteresis
        _kernels.ds_twist(self._x, self._q, *self._args, h, self._e_prev, self._out, self._e_out, self.latent_position)
        self.commit()
        return self._out


class UnsafeModelError(ValueError):
    """A fitted model whose rollouts exceed the speed or turning bounds of :func:`check_rollouts`."""


#: the refits, in order, when a fit fails the rollout check (each value only if below the settings'):
#: a smaller β (shorter steps) and a smaller invertibility margin μ (less distortion per step).
FALLBACK_FITS: tuple[dict[str, float], ...] = ({"position_step_fraction": 0.4}, {"margin": 0.6})
_FIT_SYMBOLS = {"position_step_fraction": "β", "margin": "μ"}
#: starts of the rollout check lie within this many demonstration extents of the goal.
CHECK_EXTENT_FACTOR = 3.0
#: linear speed bound: this times the demonstration's peak speed (good fits
#: reach 2.9× off the demonstration: LASA GShape, where Φ1 expands the slow end of the demonstration).
CHECK_LINEAR_FACTOR = 4.0
#: angular speed bound: this times (the feedback saturation + the demonstration's peak ω).
CHECK_ANGULAR_FACTOR = 2.0
#: slack of the turning bound (rad); good fits used up to 4° of it (pose-LASA PShape, 64 starts).
CHECK_TURN_TOLERANCE_RAD = float(np.radians(30.0))


@dataclass(frozen=True)
class RolloutCheck:
    """What :func:`check_rollouts` measured (speeds in m/s and rad/s, angles in rad, full angle).

    ``max_turn_excess_rad`` is the largest ``turned − allowed`` over the starts (those measured, when the
    check stopped at the first failure: its peaks are then lower bounds), where a start
    turning its orientation by ∫‖ω‖dt is allowed ``d(q0, q_I) + 2 θ_max + excess + tolerance``:
    the shortest rotation to the goal, a detour out to the demonstrated orientations and back
    (θ_max: the demonstration's largest rotation from its final pose; a start far from the
    demonstration meets the orientation field there, which the DS then follows), and the
    demonstrated excess (its own ∫‖ω‖dt minus its shortest rotation).
    """

    n_starts: int
    max_linear_m_s: float
    linear_limit_m_s: float
    max_angular_rad_s: float
    angular_limit_rad_s: float
    max_turn_excess_rad: float
    worst_turn_start: tuple[float, ...]
    #: starts measured: ``n_starts`` unless the check stopped at a failing one (``stop_at_failure``).
    n_measured: int = -1

    @property
    def complete(self) -> bool:
        """Every start rolled out for the whole horizon (not stopped at the first bound exceeded)."""
        return self.n_measured < 0 or self.n_measured >= self.n_starts

    @property
    def ok(self) -> bool:
        return (
            self.complete
            and self.max_linear_m_s <= self.linear_limit_m_s
            and self.max_angular_rad_s <= self.angular_limit_rad_s
            and self.max_turn_excess_rad <= 0.0
        )

    def describe(self) -> str:
        """One line: the measured peaks against their bounds."""
        text = (
            f"rollouts from {self.n_starts} starts within {CHECK_EXTENT_FACTOR:g}× the extent: peak speed "
            f"{self.max_linear_m_s:.3f} m/s (bound {self.linear_limit_m_s:.3f}), peak angular speed "
            f"{self.max_angular_rad_s:.2f} rad/s (bound {self.angular_limit_rad_s:.2f}), "
            f"turning {np.degrees(self.max_turn_excess_rad):+.1f}° against its bound"
        )
        if not self.ok:
            x = ", ".join(f"{v:.3g}" for v in self.worst_turn_start)
            text += f" (worst start, grasp frame x y z qw qx qy qz: {x})"
        if not self.complete:
            text += f"; stopped at the first bound exceeded, in start {self.n_measured} of {self.n_starts}"
        return text


def check_rollouts(ds: CoupledDS, n_starts: int = 32, seed: int = 0, stop_at_failure: bool = False) -> RolloutCheck:
    """Roll the DS out (compiled batch rollout, no speed limit) from the demonstration's start and
    ``n_starts`` random poses (positions uniform in the ball of radius 3 L around the goal, L the
    demonstration's extent; orientations uniform) for 4 T_demo, and measure the peak linear and
    angular speeds and the turned angle against the bounds of :class:`RolloutCheck`.

    A model fitted to several demonstrations (:attr:`CoupledDS.demos`) starts from each one's start, and
    L, T_demo, the peak speeds, θ_max and the excess are the largest over the demonstrations.

    Bounds (their reasons in docs/method.md): linear speed ≤ 4 × the peak demonstrated speed;
    angular speed ≤ 2 (the feedback saturation + the peak demonstrated angular speed).

    The speeds are those of consecutive states (``‖x_{k+1} − x_k‖/dt``, ``d(q_{k+1}, q_k)/dt``), measured
    while integrating (``_kernels.rollout_peaks``: the states are not stored). ``stop_at_failure``: stop at
    the first step past a bound (what :meth:`CoupledDS.fit` needs to refit); the result then holds the
    peaks up to there (``complete`` False, and ``ok`` False).
    """
    demos = ds.all_demos
    rng = np.random.default_rng(seed)
    L = max(float(np.max(np.linalg.norm(d.x, axis=1))) for d in demos)
    u = rng.normal(size=(n_starts, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    radii = CHECK_EXTENT_FACTOR * L * rng.random(n_starts) ** (1.0 / 3.0)
    x0 = np.vstack([*(d.x[:1] for d in demos), u * radii[:, None]])
    q0 = np.vstack([*(d.q[:1] for d in demos), quat.random_uniform(n_starts, rng)])
    T = max(d.duration_s for d in demos)
    dt = T / 300.0
    peak_v, peak_w, theta_max, excess = 0.0, 0.0, 0.0, 0.0
    for d in demos:
        dtd = np.diff(d.t)
        demo_v = np.linalg.norm(np.diff(d.x, axis=0), axis=1) / dtd
        demo_w = quat.distance(d.q[1:], d.q[:-1]) / dtd
        theta = quat.angle(d.q)
        peak_v, peak_w = max(peak_v, float(demo_v.max())), max(peak_w, float(demo_w.max()))
        theta_max = max(theta_max, float(theta.max()))
        excess = max(excess, float(np.sum(demo_w * dtd)) - float(theta[0]), 0.0)
    linear_limit = CHECK_LINEAR_FACTOR * peak_v
    angular_limit = CHECK_ANGULAR_FACTOR * (ds.settings.max_feedback_angular_speed_rad_s + peak_w)
    allowed = np.ascontiguousarray(quat.angle(q0) + 2.0 * theta_max + excess + CHECK_TURN_TOLERANCE_RAD)
    m = len(x0)
    v_max, w_max, turned = np.zeros(m), np.zeros(m), np.zeros(m)
    done = np.empty(m, dtype=np.int64)
    n_steps = int(np.ceil(4.0 * T / dt))  # as CoupledDS.rollout(x0, q0, 4 T, dt)
    measured = _kernels.rollout_peaks(
        np.ascontiguousarray(x0), np.ascontiguousarray(quat.normalize(q0)), float(dt), n_steps, 1e-4 * L, 1e-3,
        *ds._kernel_args(),
        float(ds.settings.hysteresis), linear_limit, angular_limit, allowed, bool(stop_at_failure),
        v_max, w_max, turned, done,
    )  # fmt: skip
    excess_turn = (turned - allowed)[:measured]
    worst = int(np.argmax(excess_turn))
    return RolloutCheck(
        n_starts=m,
        max_linear_m_s=float(v_max.max()),
        linear_limit_m_s=linear_limit,
        max_angular_rad_s=float(w_max.max()),
        angular_limit_rad_s=angular_limit,
        max_turn_excess_rad=float(excess_turn[worst]),
        worst_turn_start=tuple(float(c) for c in np.concatenate([x0[worst], q0[worst]])),
        n_measured=int(measured),
    )


def latent_trajectories(demo_b: GraspFrameDemonstration) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """docs/design.md §2.2: positions of A (and D) (N, 3), orientations of A (N, 4) and of D (N, 4)."""
    n = len(demo_b.t)
    s = (n - 1 - np.arange(n)) / (n - 1)
    x = s[:, None] * demo_b.x[0]
    q_a = quat.power(quat.canonical(demo_b.q[0]), s)
    q_d = np.tile(quat.IDENTITY, (n, 1))
    return x, q_a, q_d


def limit_twist(twist: np.ndarray, max_linear: float, max_angular: float) -> tuple[np.ndarray, float]:
    """Scale the whole 6-D twist ``[v, ω]`` by one factor so ‖v‖ ≤ max_linear and ‖ω‖ ≤ max_angular.

    Scaling the parts separately would break the feedforward cancellation and the synchronisation
    (docs/design.md §2.7). Returns the limited twist and the factor (1 when within limits).
    """
    twist = np.asarray(twist, dtype=float)
    nl = float(np.linalg.norm(twist[:3]))
    na = float(np.linalg.norm(twist[3:]))
    factor = 1.0
    if nl > max_linear:
        factor = max_linear / nl
    if na * factor > max_angular:
        factor = max_angular / na
    return twist * factor, factor


def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", M, v)
