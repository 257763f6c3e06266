"""One coupled DS from several demonstrations of the same grasp (docs/method.md §8).

Demonstrations k = 1..M, each timed poses in one common frame (the object's, or the world with the
object still), each ending at its grasp. The construction (``construction="mean"``, the default):

1. **Goal.** The end poses ``(p_k, r_k)`` must agree: each within ``goal_tolerance_m`` (m) and
   ``goal_tolerance_rad`` (rad, full angle) of the *reference* end pose, the medoid (the end position,
   and separately the end orientation, with the smallest sum of distances to the others), else
   :class:`GoalMismatchError` names the demonstration and its distances. The goal is the mean end pose:
   ``p_G = p_ref + (1/M) Σ_k (p_k − p_ref)``, ``r_G`` the :func:`tangent_mean` at the reference. It is the
   model's grasp frame G (``demo.anchor_x``, ``demo.anchor_q``).
2. **Each demonstration in its own grasp frame.** ``B_k`` = demonstration k resampled to N samples
   uniformly in its own time and expressed relative to its own last pose (``to_grasp_frame``), so every B_k
   ends at ``(0, q_I)``: the differences of the grasps (within the tolerance) are read as noise of where the
   hand closed, and each approach is kept relative to its grasp.
3. **The mean demonstration.** ``B̄`` = the sample-wise mean of the B_k (:func:`mean_demonstration`:
   time-normalised, positions averaged, orientations by the tangent mean, duration the mean duration).
4. **The paper's construction on B̄.** A, D, Φ1: A → B̄, Φ2: D → A, P and the latent DS exactly as for one
   demonstration (docs/design.md §2.2–2.5), with the same anchoring, rollout check and refits; the check
   also starts from every demonstration's start, with the bounds (peak speeds, extent, duration, turning)
   the largest over the demonstrations and their mean.

So the stability argument (docs/design.md §2.7: ``V = ‖Φ1⁻¹(x′)‖²``, Φ1 a diffeomorphism fixing the origin,
``P < 0``) and the invertibility bound ρ‖v‖ < √(e/2) hold as they are. One demonstration goes through
:meth:`CoupledDS.fit` itself (the same model bit for bit), and M copies of one demonstration give its
mean bit for bit, hence the same Φ1, Φ2, P, v_lat, r0 and grasp frame.

The alternative measured against it (``construction="paths"``): Φ1 fitted from the union of per-demonstration
latent lines ``A_k = {s_i ℓ_k u_k, (q′_{k,1})^{s_i}}`` (u_k the direction of demonstration k's start) onto the
union of the B_k at once, every start anchored (``diffeomorphism.anchor_starts``), P = −I so that every
A_k is a latent trajectory. On LASA it leaves Φ1 residuals of 4–30 mm and fails the rollout check on 13
to 19 of the 26 shapes (docs/method.md §8): M rays to one point cannot be mapped onto M paths that cross or
re-order, and time-indexed correspondence asks Φ1 to map far-apart latent points onto the same place.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from coupled_ds_ros.core import quaternion as quat
from coupled_ds_ros.core.coupled_ds import CoupledDS, DSSettings
from coupled_ds_ros.core.demonstration import (
    Demonstration,
    DemonstrationError,
    GraspFrameDemonstration,
    check_rotation_range,
    to_grasp_frame,
)
from coupled_ds_ros.core.diffeomorphism import fit_pose_diffeomorphism

#: default goal tolerances: the grasps (last poses) of the demonstrations agree within 2 cm and 0.2 rad.
DEFAULT_GOAL_TOLERANCE_M = 0.02
DEFAULT_GOAL_TOLERANCE_RAD = 0.2
#: a demonstration whose start is closer to its grasp than this fraction of the median over the
#: demonstrations does not move (relative to the others); below 1 mm it does not move at all (``validate``).
NO_MOTION_FRACTION = 0.1
#: how several demonstrations make one model (docs/method.md §8; ``mean`` is the default).
CONSTRUCTIONS = ("mean", "paths")
#: latent DS of the ``paths`` construction (measured in docs/method.md §8).
LATENT_GAINS = ("isotropic", "mean_direction")


class GoalMismatchError(DemonstrationError):
    """Demonstrations of one grasp whose grasps (last poses) differ beyond the goal tolerance."""


class FrameMismatchError(DemonstrationError):
    """Demonstrations recorded in different frames."""


@dataclass(frozen=True)
class Goal:
    """The goal chosen from M end poses: ``x`` (3,) m and ``q`` (4,) in the demonstrations' frame; the
    largest distance (m) and angle (rad) of an end pose from it; ``reference``: the medoid's index."""

    x: np.ndarray
    q: np.ndarray
    max_distance_m: float
    max_angle_rad: float
    reference: int


def _names(names: Sequence[str] | None, m: int) -> list[str]:
    if names is None:
        return [f"demonstration {k}" for k in range(m)]
    if len(names) != m:
        raise ValueError(f"{len(names)} names for {m} demonstrations")
    return list(names)


def check_frames(frames: Sequence[str | None], names: Sequence[str] | None = None) -> None:
    """Refuse demonstrations whose poses are given in different frames (``None``: the file names none).

    Raises:
        FrameMismatchError: naming the first demonstration whose frame differs from the first named one.
    """
    labels = _names(names, len(frames))
    known = [(n, f) for n, f in zip(labels, frames, strict=True) if f is not None]
    for name, frame in known[1:]:
        if frame != known[0][1]:
            raise FrameMismatchError(
                f"{name}: poses in frame {frame!r}, but {known[0][0]} is in frame {known[0][1]!r}; "
                "demonstrations of one grasp must share one frame (the object's, or the world's)"
            )


def choose_goal(
    end_x: np.ndarray,
    end_q: np.ndarray,
    names: Sequence[str] | None = None,
    tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M,
    tolerance_rad: float = DEFAULT_GOAL_TOLERANCE_RAD,
) -> Goal:
    """The goal of several demonstrations from their grasps (last poses) ``end_x`` (M, 3) m, ``end_q`` (M, 4)
    unit (module docstring, step 1).

    Raises:
        GoalMismatchError: a demonstration's last pose is more than ``tolerance_m`` or ``tolerance_rad`` from
            the reference (medoid) end pose; the message names it, both distances and the tolerances.
    """
    if not (np.isfinite(tolerance_m) and tolerance_m > 0 and np.isfinite(tolerance_rad) and tolerance_rad > 0):
        raise ValueError(f"goal tolerances must be positive, got {tolerance_m:g} m, {tolerance_rad:g} rad")
    p = np.asarray(end_x, dtype=float).reshape(-1, 3)
    r = np.asarray(end_q, dtype=float).reshape(-1, 4)
    labels = _names(names, len(p))
    dp = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    dr = quat.distance(r[:, None, :], r[None, :, :])
    ref_p, ref_r = int(np.argmin(dp.sum(axis=1))), int(np.argmin(dr.sum(axis=1)))
    for k in range(len(p)):
        if dp[k, ref_p] > tolerance_m or dr[k, ref_r] > tolerance_rad:
            raise GoalMismatchError(
                f"{labels[k]}: its grasp (last pose) is {dp[k, ref_p] * 1e3:.1f} mm from that of {labels[ref_p]} "
                f"and {np.degrees(dr[k, ref_r]):.1f}° from that of {labels[ref_r]} (the grasps closest to all "
                f"others), beyond the goal tolerance {tolerance_m * 1e3:g} mm, {tolerance_rad:g} rad "
                f"({np.degrees(tolerance_rad):.1f}°): not the same grasp, or not in the same frame?"
            )
    x_goal = p[ref_p] + np.mean(p - p[ref_p], axis=0)
    q_goal = tangent_mean(r, r[ref_r])
    return Goal(
        x_goal, q_goal,
        float(np.max(np.linalg.norm(p - x_goal, axis=1))), float(np.max(quat.distance(r, q_goal[None]))), ref_r,
    )  # fmt: skip


def tangent_mean(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Mean of unit quaternions q (M, 4) in the tangent space at q_ref (4,):
    ``q_ref ⊗ exp((1/M) Σ_k log(canonical(q̄_ref ⊗ q_k)))`` (one step of the Karcher mean; sign-invariant;
    exactly ``q_ref`` when every q_k is ``±q_ref``)."""
    q = np.asarray(q, dtype=float).reshape(-1, 4)
    if np.all(q == q_ref):  # the mean of copies is the copy (log/exp would only add rounding)
        return np.array(q_ref, dtype=float)
    rel = quat.canonical(quat.mul(quat.conj(q_ref)[None], q))
    return quat.mul(q_ref, quat.exp(np.mean(quat.log(rel), axis=0)))


def mean_demonstration(demos_b: Sequence[GraspFrameDemonstration]) -> GraspFrameDemonstration:
    """The sample-wise mean of M time-normalised demonstrations in their grasp frames, all of N samples
    (``to_grasp_frame``): with demonstration 0 as the reference, ``t̄_i = t_{0,i} + mean_k(t_{k,i} − t_{0,i})``,
    ``x̄_i = x_{0,i} + mean_k(x_{k,i} − x_{0,i})`` and ``q̄_i`` the :func:`tangent_mean` at ``q_{0,i}``. It ends at
    ``(0, q_I)`` exactly, lasts the mean duration, and equals demonstration 0 bit for bit when all are copies
    of it. Anchored where demonstration 0 is."""
    b0 = demos_b[0]
    if any(len(d.t) != len(b0.t) for d in demos_b):
        raise ValueError("the demonstrations must be resampled to the same number of samples")
    t = b0.t + np.mean([d.t - b0.t for d in demos_b], axis=0)
    x = b0.x + np.mean([d.x - b0.x for d in demos_b], axis=0)
    rel = np.array([quat.canonical(quat.mul(quat.conj(b0.q), d.q)) for d in demos_b])
    q = quat.mul(b0.q, quat.exp(np.mean(quat.log(rel), axis=0)))
    same = np.all(np.array([d.q for d in demos_b]) == b0.q, axis=(0, 2))
    q[same] = b0.q[same]  # where every demonstration agrees, the mean is that orientation exactly
    q = quat.make_continuous(q[::-1])[::-1]
    return GraspFrameDemonstration(t, x, q, b0.anchor_x.copy(), b0.anchor_q.copy())


def grasp_frames_and_goal(
    demos: Sequence[Demonstration],
    n_samples: int,
    names: Sequence[str] | None = None,
    tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M,
    tolerance_rad: float = DEFAULT_GOAL_TOLERANCE_RAD,
) -> tuple[list[GraspFrameDemonstration], Goal]:
    """Each demonstration resampled into its own grasp frame (``to_grasp_frame``, anchored at its resampled last
    pose), and the goal of their grasps (:func:`choose_goal`; raises :class:`GoalMismatchError`)."""
    own = [to_grasp_frame(d, n_samples) for d in demos]
    goal = choose_goal(np.array([b.anchor_x for b in own]), np.array([b.anchor_q for b in own]), names,
                       tolerance_m, tolerance_rad)  # fmt: skip
    return own, goal


def check_motion(demos: Sequence[Demonstration], names: Sequence[str] | None = None) -> np.ndarray:
    """Start distances ‖x_{k,1} − x_{k,N}‖ (m); refuse one below :data:`NO_MOTION_FRACTION` of their median.

    Raises:
        DemonstrationError: naming the demonstration, its start distance and the median.
    """
    labels = _names(names, len(demos))
    dist = np.array([float(np.linalg.norm(d.x[0] - d.x[-1])) for d in demos])
    median = float(np.median(dist))
    for k in np.flatnonzero(dist < NO_MOTION_FRACTION * median):
        raise DemonstrationError(
            f"{labels[k]}: does not move (relative to the others): it starts {dist[k] * 1e3:.1f} mm from its "
            f"grasp, less than {NO_MOTION_FRACTION:.0%} of the demonstrations' median {median * 1e3:.1f} mm"
        )
    return dist


def fit_demonstrations(
    demonstrations: Sequence[Demonstration],
    settings: DSSettings | None = None,
    names: Sequence[str] | None = None,
    frames: Sequence[str | None] | None = None,
    goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M,
    goal_tolerance_rad: float = DEFAULT_GOAL_TOLERANCE_RAD,
    *,
    construction: str = "mean",
    latent: str = "isotropic",
    latent_length: str = "start",
) -> CoupledDS:
    """Learn one coupled DS from one or several demonstrations of the same grasp (module docstring).

    Args:
        demonstrations: M ≥ 1 demonstrations in one frame, each ending at its grasp.
        names: for the messages (file names); default "demonstration k".
        frames: each demonstration's frame name (None: unknown); different names are refused.
        goal_tolerance_m, goal_tolerance_rad: how far the grasps may be from the reference one.
        construction: ``"mean"`` (the default: Φ1, Φ2 of the one-demonstration construction on the mean
            demonstration) or ``"paths"`` (Φ1 from the union of per-demonstration latent rays onto the union of
            the demonstrations; measured in docs/method.md §8 and not recommended), with
        latent: (paths) ``"isotropic"`` (P = −I) or ``"mean_direction"`` (P along the mean start direction,
            λ2 = ``settings.lambda2``: the A_k are then not latent trajectories);
        latent_length: (paths) ``"start"`` (ℓ_k = ‖x′_{k,1}‖, the paper's) or ``"time"`` (ℓ_k = v_lat T_k).

    Raises:
        DemonstrationError (GoalMismatchError, FrameMismatchError): demonstrations that disagree, or one that
            does not move or turns over 180°.
        UnsafeModelError: the model fails the rollout check after the refits.
    """
    demos = list(demonstrations)
    if not demos:
        raise ValueError("no demonstrations to fit")
    labels = _names(names, len(demos))
    if frames is not None:
        if len(frames) != len(demos):
            raise ValueError(f"{len(frames)} frames for {len(demos)} demonstrations")
        check_frames(frames, labels)
    if construction not in CONSTRUCTIONS or latent not in LATENT_GAINS or latent_length not in ("time", "start"):
        raise ValueError(f"construction must be one of {CONSTRUCTIONS}, latent one of {LATENT_GAINS}, "
                         "latent_length time or start")  # fmt: skip
    s = settings or DSSettings()
    if len(demos) == 1:
        return CoupledDS.fit(demos[0], s)
    for d, name in zip(demos, labels, strict=True):
        check_rotation_range(d, name)
    own, goal = grasp_frames_and_goal(demos, s.n_samples, labels, goal_tolerance_m, goal_tolerance_rad)
    check_motion(demos, labels)
    demos_b = tuple(replace(b, anchor_x=goal.x.copy(), anchor_q=goal.q.copy()) for b in own)
    if construction == "paths":
        return CoupledDS.fit_checked(lambda s_fit: _fit_paths(list(demos_b), s_fit, latent, latent_length), s)
    mean_b = mean_demonstration(demos_b)
    check_rotation_range(Demonstration(mean_b.t, mean_b.x, mean_b.q), "the mean of the demonstrations")

    def build(s_fit: DSSettings) -> CoupledDS:
        return replace(CoupledDS._fit_grasp_frame(mean_b, s_fit), demos=demos_b)

    return CoupledDS.fit_checked(build, s)


def latent_trajectories_many(
    demos_b: Sequence[GraspFrameDemonstration], latent_length: str = "start"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """The stacked latent samples of the ``"paths"`` construction (module docstring): positions of A and D
    (M N, 3), orientations of A and of D (M N, 4), the latent speed ``v_lat = Σ_k ‖x′_{k,1}‖ / Σ_k T_k`` (m/s)
    and the line lengths ℓ_k (M,) m (``"start"``: ``‖x′_{k,1}‖``; ``"time"``: ``v_lat T_k``).
    ``A_k = {s_i ℓ_k u_k, (q′_{k,1})^{s_i}}``, ``u_k = x′_{k,1}/‖x′_{k,1}‖``, ``s_i = (N − i)/(N − 1)``."""
    starts = np.array([d.x[0] for d in demos_b])
    lengths = np.linalg.norm(starts, axis=1)
    durations = np.array([d.duration_s for d in demos_b])
    v_lat = float(lengths.sum() / durations.sum())
    ell = v_lat * durations if latent_length == "time" else lengths
    xs, qa = [], []
    for d, u, lk in zip(demos_b, starts / lengths[:, None], ell, strict=True):
        n = len(d.t)
        s = (n - 1 - np.arange(n)) / (n - 1)
        xs.append(s[:, None] * (lk * u))
        qa.append(quat.power(quat.canonical(d.q[0]), s))
    x = np.vstack(xs)
    return x, np.vstack(qa), np.tile(quat.IDENTITY, (len(x), 1)), v_lat, ell


def _fit_paths(
    demos_b: list[GraspFrameDemonstration], s: DSSettings, latent: str, latent_length: str
) -> CoupledDS:
    """The ``"paths"`` construction: Φ1 from the union of the rays A_k onto the union of the B_k (sample i of
    A_k onto sample i of B_k), Φ2 from the D_k onto the A_k, every start anchored (``anchor_starts``)."""
    A_x, A_q, D_q, v_lat, ell = latent_trajectories_many(demos_b, latent_length)
    B_x = np.vstack([d.x for d in demos_b])
    B_q = np.vstack([d.q for d in demos_b])
    offsets = np.cumsum([0] + [len(d.t) for d in demos_b[:-1]])
    # Copies of one demonstration share their start: anchor each distinct start once.
    starts: list[int] = []
    for i in offsets:
        if not any(np.allclose(A_x[i], A_x[j], atol=1e-12) and np.allclose(B_x[i], B_x[j], atol=1e-12)
                   for j in starts):  # fmt: skip
            starts.append(int(i))
    phi1, rep1 = fit_pose_diffeomorphism(A_x, A_q, B_x, B_q, s.fit, translate=True, starts=tuple(starts))
    phi2, rep2 = fit_pose_diffeomorphism(A_x, D_q, A_x, A_q, s.fit, translate=False, starts=tuple(starts))
    if latent == "isotropic":
        P = -np.eye(3)
    else:
        u = np.mean(A_x[offsets] / ell[:, None], axis=0)
        u /= np.linalg.norm(u)
        P = -(np.outer(u, u) + s.lambda2 * (np.eye(3) - np.outer(u, u)))
    r0 = s.r0_fraction * float(np.mean(ell))
    reports = {"phi1": rep1, "phi2": rep2}
    return CoupledDS(phi1, phi2, P, v_lat, r0, mean_demonstration(demos_b), s, reports, demos=tuple(demos_b))


@dataclass(frozen=True)
class DemoAccuracy:
    """The reproduction from one demonstration's start against it (time-aligned at its N samples, in its own
    grasp frame): position RMSE and max (m), orientation error mean and max (full angle, rad), and the
    demonstration's extent (m, the diagonal of its bounding box)."""

    name: str
    position_rmse_m: float
    position_max_m: float
    orientation_mean_rad: float
    orientation_max_rad: float
    extent_m: float

    def describe(self) -> str:
        return (f"{self.name}: position RMSE {self.position_rmse_m * 1e3:.2f} mm "
                f"({100 * self.position_rmse_m / max(self.extent_m, 1e-12):.2f} % of its extent), "
                f"max {self.position_max_m * 1e3:.2f} mm; "
                f"orientation mean {np.degrees(self.orientation_mean_rad):.2f}°, "
                f"max {np.degrees(self.orientation_max_rad):.2f}°")  # fmt: skip


def reproduction_errors(
    ds: CoupledDS, demos_b: Sequence[GraspFrameDemonstration], names: Sequence[str] | None = None,
    dt_s: float = 0.002, duration_factor: float = 1.5,
) -> list[DemoAccuracy]:
    """Roll ``ds`` out from each demonstration's start (``demos_b`` in the model's grasp frame, e.g. held-out
    ones resampled by ``to_grasp_frame``) for ``duration_factor`` × its duration at ``dt_s`` and compare with
    it at its sample times (nearest integration step)."""
    labels = _names(names, len(demos_b))
    x0 = np.array([d.x[0] for d in demos_b])
    q0 = np.array([d.q[0] for d in demos_b])
    r = ds.rollout(x0, q0, duration_factor * max(d.duration_s for d in demos_b), dt_s)
    out = []
    for k, (d, name) in enumerate(zip(demos_b, labels, strict=True)):
        i = np.clip(np.round(d.t / dt_s).astype(int), 0, len(r.t) - 1)
        e = np.linalg.norm(r.x[k, i] - d.x, axis=1)
        a = quat.distance(r.q[k, i], d.q)
        out.append(DemoAccuracy(name, float(np.sqrt(np.mean(e**2))), float(e.max()), float(a.mean()),
                                float(a.max()), float(np.linalg.norm(np.ptp(d.x, axis=0)))))  # fmt: skip
    return out


def per_demonstration_accuracy(
    ds: CoupledDS, names: Sequence[str] | None = None, dt_s: float = 0.002
) -> list[DemoAccuracy]:
    """:func:`reproduction_errors` on the demonstrations the model was fitted to (``ds.demos``, or ``ds.demo``)."""
    return reproduction_errors(ds, ds.demos or (ds.demo,), names, dt_s)
