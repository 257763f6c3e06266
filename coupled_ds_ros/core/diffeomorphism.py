"""The pose diffeomorphism ``Φ(x, q) = (h(x), g(x) ⊗ q)`` of docs/design.md §2.3 (batched numpy path).

``Φ`` is a composition of K steps, each either

- a **translation** ``y ← y + k v``, ``k = exp(−ρ² ‖y − c‖²)`` (Perrin & Schlehuber-Caissier), a global
  diffeomorphism while ``ρ ‖v‖ < √(e/2)``; or
- a **rotation** ``q ← exp(w u) ⊗ q``, ``w = exp(−σ² ‖y − c‖²)`` evaluated at the current position.

Steps are stored in one flat table (``kind``, ``center``, ``vector``, ``width``) so that the compiled
single-point kernels (:mod:`coupled_ds_ros.core._kernels`) and this module read the same arrays.
Positions in m, widths ρ, σ in 1/m, quaternions scalar-first ``[w, x, y, z]``, angular velocities and
``J_ω`` in the world frame (``2 ġ ⊗ ḡ = J_ω ẋ``).

Everything here is vectorised over N points; the per-tick path lives in ``_kernels``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from coupled_ds_ros.core import _kernels, greedy_fit_kernel
from coupled_ds_ros.core import quaternion as quat

TRANSLATION = 0
ROTATION = 1

#: ρ ‖v‖ must stay below this for a translation step to be a global diffeomorphism.
RHO_V_BOUND = math.sqrt(math.e / 2.0)
#: max over y of ‖∇w‖ / σ for a Gaussian weight w = exp(−σ² ‖y − c‖²): √(2/e).
_GRAD_W_PEAK = math.sqrt(2.0 / math.e)


@dataclass(frozen=True)
class PoseDiffeomorphism:
    """A fitted ``Φ``: K steps applied in order (step 0 first).

    Attributes:
        kind: (K,) int, ``TRANSLATION`` or ``ROTATION``.
        center: (K, 3) centre c_j of the Gaussian weight, m.
        vector: (K, 3) translation v_j (m) or rotation log u_j = log r_j (half-angle, rad).
        width: (K,) ρ_j or σ_j, 1/m.
    """

    kind: np.ndarray
    center: np.ndarray
    vector: np.ndarray
    width: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.kind)
        if self.center.shape != (k, 3) or self.vector.shape != (k, 3) or self.width.shape != (k,):
            raise ValueError(
                f"inconsistent step table: kind {self.kind.shape}, center {self.center.shape}, "
                f"vector {self.vector.shape}, width {self.width.shape}"
            )
        for name in ("center", "vector", "width"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"non-finite values in the step table ({name})")
        if np.any((self.kind != TRANSLATION) & (self.kind != ROTATION)):
            raise ValueError("step kinds must be 0 (translation) or 1 (rotation)")
        if np.any(self.width < 0):
            raise ValueError("step widths must be non-negative")

    @classmethod
    def identity(cls) -> PoseDiffeomorphism:
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))

    @property
    def n_steps(self) -> int:
        return len(self.kind)

    def invertibility_margin(self) -> float:
        """max_j ρ_j ‖v_j‖ / √(e/2) over translation steps: < 1 means Φ is a global diffeomorphism."""
        t = self.kind == TRANSLATION
        if not np.any(t):
            return 0.0
        return float(np.max(self.width[t] * np.linalg.norm(self.vector[t], axis=1)) / RHO_V_BOUND)

    def appended(self, kind: int, center: np.ndarray, vector: np.ndarray, width: float) -> PoseDiffeomorphism:
        return PoseDiffeomorphism(
            np.append(self.kind, kind).astype(np.int64),
            np.vstack([self.center, np.reshape(center, (1, 3))]),
            np.vstack([self.vector, np.reshape(vector, (1, 3))]),
            np.append(self.width, width),
        )

    # ------------------------------------------------------------------------------- forward

    def forward(self, x: np.ndarray, q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(h(x), g(x) ⊗ q)`` for points x (N, 3) and quaternions q (N, 4) (identity when None)."""
        y = np.array(x, dtype=float, copy=True).reshape(-1, 3)
        g = np.tile(quat.IDENTITY, (len(y), 1)) if q is None else np.array(q, dtype=float).reshape(-1, 4)
        for kind, c, v, width in zip(self.kind, self.center, self.vector, self.width, strict=True):
            d = y - c
            weight = np.exp(-(width * width) * np.einsum("ni,ni->n", d, d))
            if kind == TRANSLATION:
                y = y + weight[:, None] * v
            else:
                g = quat.mul(quat.exp(weight[:, None] * v), g)
        return y, g

    def forward_with_jacobians(
        self, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``h(x)``, ``g(x)``, ``J_h = ∂h/∂x`` (N, 3, 3) and ``J_ω`` (N, 3, 3), ``2 ġ ⊗ ḡ = J_ω ẋ``.

        One sweep (docs/design.md §2.3): ``J_h ← (I − 2ρ² k v (y − c)ᵀ) J_h`` before translating, and
        ``J_ω ← R(R_j) J_ω + 2 u_j (∇w_j(y)ᵀ J_h)`` with ``∇w_j = −2σ² w (y − c)``.
        """
        y = np.array(x, dtype=float, copy=True).reshape(-1, 3)
        n = len(y)
        g = np.tile(quat.IDENTITY, (n, 1))
        J_h = np.tile(np.eye(3), (n, 1, 1))
        J_w = np.zeros((n, 3, 3))
        for kind, c, v, width in zip(self.kind, self.center, self.vector, self.width, strict=True):
            d = y - c
            w2 = width * width
            weight = np.exp(-w2 * np.einsum("ni,ni->n", d, d))
            dJ = np.einsum("ni,nij->nj", d, J_h)  # (y − c)ᵀ J_h, row per point
            if kind == TRANSLATION:
                J_h = J_h - (2.0 * w2 * weight)[:, None, None] * v[None, :, None] * dJ[:, None, :]
                y = y + weight[:, None] * v
            else:
                r = quat.exp(weight[:, None] * v)
                J_w = quat.to_matrix(r) @ J_w + (2.0 * v)[None, :, None] * (
                    (-2.0 * w2 * weight)[:, None] * dJ
                )[:, None, :]
                g = quat.mul(r, g)
        return y, g, J_h, J_w

    # ------------------------------------------------------------------------------- inverse

    def inverse(
        self, y: np.ndarray, q: np.ndarray | None = None, tol: float = 1e-14, max_iter: int = 60
    ) -> tuple[np.ndarray, np.ndarray]:
        """``Φ⁻¹(y, q) = (h⁻¹(y), ḡ(h⁻¹(y)) ⊗ q)``, undoing the steps in reverse order.

        A translation step is undone by solving ``f(t) = t − exp(−ρ² ‖(y − c) − t v‖²) = 0`` on
        [0, 1] (strictly increasing under the ρ bound) by Newton's method safeguarded by bisection.
        """
        x = np.array(y, dtype=float, copy=True).reshape(-1, 3)
        out_q = np.tile(quat.IDENTITY, (len(x), 1)) if q is None else np.array(q, dtype=float).reshape(-1, 4)
        for kind, c, v, width in zip(
            self.kind[::-1], self.center[::-1], self.vector[::-1], self.width[::-1], strict=True
        ):
            w2 = width * width
            if kind == ROTATION:
                d = x - c
                weight = np.exp(-w2 * np.einsum("ni,ni->n", d, d))
                out_q = quat.mul(quat.exp(-weight[:, None] * v), out_q)
            else:
                t = _solve_translation_weight(x - c, v, w2, tol, max_iter)
                x = x - t[:, None] * v
        return x, out_q


def _solve_translation_weight(a: np.ndarray, v: np.ndarray, w2: float, tol: float, max_iter: int) -> np.ndarray:
    """Root t ∈ (0, 1] of ``t = exp(−w2 ‖a − t v‖²)`` for each row of ``a`` (N, 3)."""
    n = len(a)
    lo = np.zeros(n)
    hi = np.ones(n)
    t = np.exp(-w2 * np.einsum("ni,ni->n", a, a))  # the weight at y: a good first guess
    av = a @ v
    vv = float(v @ v)
    active = np.ones(n, dtype=bool)
    for _ in range(max_iter):
        r2 = np.einsum("ni,ni->n", a, a) - 2.0 * t * av + t * t * vv
        e = np.exp(-w2 * r2)
        f = t - e
        active &= np.abs(f) > tol
        if not np.any(active):
            break
        lo = np.where(f < 0, t, lo)
        hi = np.where(f > 0, t, hi)
        df = 1.0 + 2.0 * w2 * e * (t * vv - av)
        t_new = t - f / df
        outside = ~((t_new > lo) & (t_new < hi))
        t = np.where(active, np.where(outside, 0.5 * (lo + hi), t_new), t)
    return t


# ------------------------------------------------------------------------------------ fitting


@dataclass(frozen=True)
class FitSettings:
    """Greedy fitting settings (docs/design.md §2.3). Lengths are relative to the data's extent L, so one set of
    settings serves a 5 cm and a 50 cm demonstration.

    Attributes:
        iterations: maximum number of (translation, rotation) step pairs K.
        position_step_fraction: β of the fit, the fraction of the worst position mismatch corrected per
            translation step (0, 1). (Not the DS's feedback gain β: ``DSSettings.orientation_gain_per_s``.)
        orientation_step_fraction: the fraction of the worst orientation mismatch corrected per rotation
            step (0, 1].
        margin: μ < 1, ρ_j ≤ μ √(e/2)/‖v_j‖; one translation step then shrinks J_h by at most a
            factor 1 − μ (‖J − I‖ ≤ ρ‖v‖√(2/e)); smaller μ measured in docs/method.md §1(e).
        tol_position: stop when the max position error is below this (fraction of L).
        tol_orientation_rad: stop when the max orientation error (full angle) is below this.
        max_orientation_gradient: cap on θ_j σ_j √(2/e) L, the peak angle change per unit of L that
            one rotation step can create (a sharp field gives huge ω nearby).
        min_width: lower bound of ρ and σ (in 1/L): keeps each step local enough to matter.
        max_width: upper bound of ρ and σ (in 1/L). The invertibility bound alone lets a tiny
            correction take a huge ρ: steps far narrower than the sample spacing make J_h nearly
            singular between samples and throw rollouts off the latent line.
    """

    iterations: int = 150
    position_step_fraction: float = 0.5
    orientation_step_fraction: float = 0.9
    margin: float = 0.9
    tol_position: float = 2e-4
    tol_orientation_rad: float = 2e-3
    max_orientation_gradient: float = 12.0
    min_width: float = 0.25
    max_width: float = 30.0

    def __post_init__(self) -> None:
        checks = [
            (1 <= self.iterations <= 5000, "iterations must be in [1, 5000]"),
            (0.0 < self.position_step_fraction < 1.0, "position_step_fraction must be in (0, 1)"),
            (0.0 < self.orientation_step_fraction <= 1.0, "orientation_step_fraction must be in (0, 1]"),
            (0.0 < self.margin < 1.0, "margin must be in (0, 1)"),
            (self.tol_position >= 0.0 and self.tol_orientation_rad >= 0.0, "tolerances must be >= 0"),
            (self.max_orientation_gradient > 0.0, "max_orientation_gradient must be > 0"),
            (0.0 <= self.min_width < self.max_width, "need 0 <= min_width < max_width"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"FitSettings: {message}")


@dataclass
class FitReport:
    """What a fit achieved: max errors in m and rad (full angle), steps used, wall time in s.

    ``iterations`` counts the greedy iterations that added steps (each adds at most one translation
    and one rotation, so ``n_steps ≤ 2 · iterations`` + the ≤ 4 anchor steps).
    """

    max_position_error_m: float
    max_orientation_error_rad: float
    mean_position_error_m: float
    mean_orientation_error_rad: float
    n_steps: int
    fit_time_s: float
    history: list[tuple[float, float]] = field(default_factory=list)
    iterations: int = 0


def fit_pose_diffeomorphism(
    source_x: np.ndarray,
    source_q: np.ndarray,
    target_x: np.ndarray,
    target_q: np.ndarray,
    settings: FitSettings | None = None,
    translate: bool = True,
    anchor: bool = True,
    starts: tuple[int, ...] | None = None,
) -> tuple[PoseDiffeomorphism, FitReport]:
    """Greedy fit of Φ mapping each source pose to its target pose (one-to-one, docs/design.md §2.3).

    Args:
        source_x, target_x: (N, 3) positions, m.
        source_q, target_q: (N, 4) unit quaternions, scalar-first.
        settings: fitting settings (defaults: :class:`FitSettings`).
        translate: False for Φ2 (``h = id``): rotation steps only.
        anchor: append the exact-attractor steps (``h(0) = 0``, ``g(0) = q_I``).
        starts: indices of the source samples anchored as starts (several demonstrations: the first sample
            of each, :func:`anchor_starts`); None anchors sample 0 (:func:`anchor_ends`, one demonstration).

    Returns:
        The diffeomorphism (in metres) and a :class:`FitReport`.
    """
    s = settings or FitSettings()
    start = time.perf_counter()
    src_x = np.asarray(source_x, dtype=float)
    tgt_x = np.asarray(target_x, dtype=float)
    src_q = quat.normalize(source_q)
    tgt_q = quat.normalize(target_q)
    if src_x.shape != tgt_x.shape or src_x.ndim != 2 or src_x.shape[1] != 3 or len(src_x) < 2:
        raise ValueError(f"source and target positions must both be (N, 3), N >= 2; got {src_x.shape}, {tgt_x.shape}")
    if src_q.shape != (len(src_x), 4) or tgt_q.shape != (len(src_x), 4):
        raise ValueError(f"quaternions must be (N, 4) with N = {len(src_x)}")

    # Work in units of the data's extent so that the settings are scale-free.
    L = max(float(np.max(np.linalg.norm(np.vstack([src_x, tgt_x]), axis=1))), 1e-9)
    greedy = _greedy_compiled if greedy_fit_kernel.HAVE_KERNEL else _greedy_numpy
    kind, center, vector, width, history_l, iterations = greedy(src_x / L, tgt_x / L, src_q, tgt_q, s, translate)
    # Back to metres: centres and translations × L, widths / L (rotation logs are angles).
    phi = PoseDiffeomorphism(kind, center * L, np.where((kind == TRANSLATION)[:, None], vector * L, vector), width / L)
    history = [(float(p * L), float(r)) for p, r in history_l]
    if anchor and starts is None:
        phi = anchor_ends(phi, src_x[0], src_q[0], tgt_x[0], tgt_q[0], L, translate=translate)
    elif anchor:
        idx = np.asarray(starts, dtype=np.int64)
        if idx.ndim != 1 or len(idx) == 0 or np.any((idx < 0) | (idx >= len(src_x))):
            raise ValueError(f"starts must be sample indices in [0, {len(src_x)}), got {starts}")
        phi = anchor_starts(phi, src_x[idx], src_q[idx], tgt_x[idx], tgt_q[idx], L, translate=translate)
    y_fit, q_fit = _forward_fast(phi, src_x, src_q)
    pos_err = np.linalg.norm(y_fit - tgt_x, axis=1)
    rot_err = quat.distance(q_fit, tgt_q)
    report = FitReport(
        max_position_error_m=float(pos_err.max()),
        max_orientation_error_rad=float(rot_err.max()),
        mean_position_error_m=float(pos_err.mean()),
        mean_orientation_error_rad=float(rot_err.mean()),
        n_steps=phi.n_steps,
        fit_time_s=time.perf_counter() - start,
        history=history,
        iterations=iterations,
    )
    return phi, report


def _greedy_compiled(z: np.ndarray, y_t: np.ndarray, src_q: np.ndarray, tgt_q: np.ndarray, s: FitSettings,
                     translate: bool) -> tuple:
    """The greedy iterations by :func:`coupled_ds_ros.core.greedy_fit_kernel.greedy_fit` (same outputs as
    :func:`_greedy_numpy`)."""
    cap = 2 * s.iterations
    kind = np.zeros(cap, dtype=np.int64)
    center = np.zeros((cap, 3))
    vector = np.zeros((cap, 3))
    width = np.zeros(cap)
    history = np.zeros((s.iterations + 1, 2))
    n_steps, n_hist, iterations = greedy_fit_kernel.greedy_fit(
        np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(y_t, dtype=float),
        np.array(src_q, dtype=float, order="C"), np.ascontiguousarray(tgt_q, dtype=float), bool(translate),
        int(s.iterations), float(s.position_step_fraction), float(s.orientation_step_fraction), float(s.margin),
        float(s.tol_position), float(s.tol_orientation_rad), float(s.max_orientation_gradient),
        float(s.min_width), float(s.max_width), kind, center, vector, width, history,
    )  # fmt: skip
    return kind[:n_steps], center[:n_steps], vector[:n_steps], width[:n_steps], history[:n_hist], int(iterations)


def _greedy_numpy(z: np.ndarray, y_t: np.ndarray, src_q: np.ndarray, tgt_q: np.ndarray, s: FitSettings,
                  translate: bool) -> tuple:
    """The greedy iterations of :func:`fit_pose_diffeomorphism` in numpy, in units of the extent L
    (positions z, y_t (N, 3) / L; widths × L): the reference of the compiled kernel, and the path without
    numba. Returns (kind, center, vector, width) of the steps (centres and translations / L, rotation logs in
    rad, widths × L), the history (max position error / L, max
    angle) before each iteration, and the number of iterations that added steps."""
    qc = src_q.copy()
    kinds: list[int] = []
    centers: list[np.ndarray] = []
    vectors: list[np.ndarray] = []
    widths: list[float] = []
    history: list[tuple[float, float]] = []
    iterations = 0

    for _ in range(s.iterations):
        pos_err = np.linalg.norm(y_t - z, axis=1)
        rot_err = quat.distance(tgt_q, qc)
        history.append((float(pos_err.max()), float(rot_err.max())))
        pos_done = (not translate) or pos_err.max() <= s.tol_position
        rot_done = rot_err.max() <= s.tol_orientation_rad
        if pos_done and rot_done:
            break
        iterations += 1
        if not pos_done:
            m = int(np.argmax(pos_err))
            c = z[m].copy()
            v = s.position_step_fraction * (y_t[m] - z[m])
            rho_max = min(s.margin * RHO_V_BOUND / max(float(np.linalg.norm(v)), 1e-300), s.max_width)
            d2 = np.sum((z - c) ** 2, axis=1)

            def pos_cost(rho: float, d2=d2, v=v, z=z) -> float:
                moved = z + np.exp(-rho * rho * d2)[:, None] * v
                return float(np.mean(np.linalg.norm(y_t - moved, axis=1)))

            rho = _bounded_argmin(pos_cost, min(s.min_width, rho_max), rho_max)
            z = z + np.exp(-rho * rho * d2)[:, None] * v
            kinds.append(TRANSLATION)
            centers.append(c)
            vectors.append(v)
            widths.append(rho)
        rot_err = quat.distance(tgt_q, qc)
        if rot_err.max() > s.tol_orientation_rad:
            n = int(np.argmax(rot_err))
            p = z[n].copy()
            # Canonicalise before the power, or the power rotates the long way round.
            u = quat.log(quat.mul(tgt_q[n], quat.conj(qc[n]))) * s.orientation_step_fraction
            theta = 2.0 * float(np.linalg.norm(u))
            if theta > 1e-12:
                sigma_max = min(s.max_orientation_gradient / (theta * _GRAD_W_PEAK), s.max_width)
                d2 = np.sum((z - p) ** 2, axis=1)

                def rot_cost(sigma: float, d2=d2, u=u, qc=qc) -> float:
                    r = quat.exp(np.exp(-sigma * sigma * d2)[:, None] * u)
                    return float(np.mean(quat.distance(tgt_q, quat.mul(r, qc))))

                sigma = _bounded_argmin(rot_cost, min(s.min_width, sigma_max), sigma_max)
                qc = quat.mul(quat.exp(np.exp(-sigma * sigma * d2)[:, None] * u), qc)
                kinds.append(ROTATION)
                centers.append(p)
                vectors.append(u)
                widths.append(sigma)

    return (
        np.asarray(kinds, dtype=np.int64),
        np.asarray(centers, dtype=float).reshape(-1, 3),
        np.asarray(vectors, dtype=float).reshape(-1, 3),
        np.asarray(widths, dtype=float),
        np.asarray(history, dtype=float).reshape(-1, 2),
        iterations,
    )


#: width of the anchoring steps, in 1/L: broad enough to stay smooth; where the start lies close to
#: the goal the two anchors overlap, and :func:`anchor_ends` solves them together.
_ANCHOR_WIDTH = 3.0
#: the anchors' translations stay below this fraction of the invertibility bound (else narrower).
_ANCHOR_MARGIN = 0.5


def anchor_ends(
    phi: PoseDiffeomorphism,
    source_x: np.ndarray,
    source_q: np.ndarray,
    target_x: np.ndarray,
    target_q: np.ndarray,
    length_m: float,
    translate: bool = True,
    start: bool = True,
) -> PoseDiffeomorphism:
    """Append the anchor steps: the attractor exact (``h(0) = 0``, ``g(0) = q_I``) and, with
    ``start``, the first source pose mapped exactly onto its target.

    The demonstration starts at rest, so Φ1 compresses A strongly along the path near its start: a
    0.1 mm fit error there becomes millimetres in A and the reproduction starts ahead in time (or, on
    a demonstration that starts near its goal, e.g. LASA BendedLine, far along it). Steps, in order:
    a translation centred at ``h(A_1)`` (weight 1 there), a translation centred at the image of the
    origin with ``v = −(that image)`` (so ``h(0) = 0`` exactly), a rotation centred at the start and
    one centred at 0 with ``u = log ḡ(0)``. When the start is within a few widths of the goal the
    origin steps also move the start: the start steps' ``v`` and ``u`` are solved (Newton) so that the
    start is exact **after** the origin steps, not before them.
    """
    L = float(length_m)
    src_x = np.reshape(np.asarray(source_x, dtype=float), (1, 3))
    src_q = np.reshape(np.asarray(source_q, dtype=float), (1, 4))
    tgt_x = np.asarray(target_x, dtype=float).reshape(3)
    tgt_q = np.asarray(target_q, dtype=float).reshape(4)
    pts = np.vstack([src_x, np.zeros((1, 3))])
    y_base, g_base = _forward_fast(phi, pts, np.vstack([src_q, quat.IDENTITY[None]]))
    width = _ANCHOR_WIDTH / L
    if translate:
        steps = None
        for _ in range(8):  # a broader step (smaller ρ) if the solved translation breaks the margin
            steps = _solve_translation_anchors(y_base, tgt_x if start else None, width, L)
            if steps is not None:
                break
            width *= 0.5
        if steps is None:  # start too close to the goal to anchor both: keep the attractor exact
            steps = _solve_translation_anchors(y_base, None, width, L)
        for c, v, w in steps:
            phi = phi.appended(TRANSLATION, c, v, w)
        y_base, g_base = _apply_steps(steps, TRANSLATION, y_base, g_base)
    rot = _solve_rotation_anchors(y_base, g_base, tgt_q if start else None, _ANCHOR_WIDTH / L)
    for c, u, w in rot:
        phi = phi.appended(ROTATION, c, u, w)
    return phi


def anchor_starts(
    phi: PoseDiffeomorphism,
    source_x: np.ndarray,
    source_q: np.ndarray,
    target_x: np.ndarray,
    target_q: np.ndarray,
    length_m: float,
    translate: bool = True,
) -> PoseDiffeomorphism:
    """:func:`anchor_ends` for M starts at once (several demonstrations): the attractor exact and each
    source start ``(source_x[j], source_q[j])`` (M, 3), (M, 4) mapped onto its target.

    Steps, in order: M translations centred at the images ``h(A_j)`` (width 3/L, halved up to 8 times until
    every one is below half the invertibility bound), the origin translation ``v = −h(0)``, M rotations
    centred at the anchored starts and the origin rotation ``u = log ḡ(0)``. Nearby starts' steps overlap,
    so the M vectors ``v_j`` (then ``u_j``) are solved together (Newton on the 3M residuals, after the
    origin steps). If no width gives a solution within the margin only the attractor is anchored (the starts
    then keep the greedy fit's residual).
    """
    L = float(length_m)
    src_x = np.asarray(source_x, dtype=float).reshape(-1, 3)
    src_q = np.asarray(source_q, dtype=float).reshape(-1, 4)
    tgt_x = np.asarray(target_x, dtype=float).reshape(-1, 3)
    tgt_q = np.asarray(target_q, dtype=float).reshape(-1, 4)
    m = len(src_x)
    pts = np.vstack([src_x, np.zeros((1, 3))])
    y_base, g_base = _forward_fast(phi, pts, np.vstack([src_q, quat.IDENTITY[None]]))
    if translate:
        width = _ANCHOR_WIDTH / L
        steps = None
        for _ in range(8):
            steps = _solve_translation_anchors_many(y_base, tgt_x, width, L)
            if steps is not None:
                break
            width *= 0.5
        if steps is None:
            steps = _solve_translation_anchors_many(y_base, None, _ANCHOR_WIDTH / L, L)
        for c, v, w in steps:
            phi = phi.appended(TRANSLATION, c, v, w)
        y_base, g_base = _apply_steps(steps, TRANSLATION, y_base, g_base)
    rot = _solve_rotation_anchors_many(y_base, g_base, tgt_q, _ANCHOR_WIDTH / L, m)
    for c, u, w in rot:
        phi = phi.appended(ROTATION, c, u, w)
    return phi


def _solve_translation_anchors_many(y_base: np.ndarray, target: np.ndarray | None, width: float, L: float):
    """Translation anchors for the images ``y_base`` = (h(A_1) … h(A_M), h(0)) (M + 1, 3): (centre, v, width)
    steps, or None when the solve fails or a start step breaks the invertibility margin."""
    m = len(y_base) - 1

    def steps_for(V: np.ndarray):
        steps = [(y_base[j].copy(), V[j].copy(), width) for j in range(m)
                 if target is not None and np.linalg.norm(V[j]) > 0.0]  # fmt: skip
        o, _ = _apply_steps(steps, TRANSLATION, y_base[m:], np.tile(quat.IDENTITY, (1, 1)))
        o = o[0]
        if np.linalg.norm(o) > 0.0:  # weight 1 at its centre o, v = −o: h(0) = 0 exactly
            steps.append((o.copy(), -o, min(width, _ANCHOR_MARGIN * RHO_V_BOUND / float(np.linalg.norm(o)))))
        return steps

    if target is None:
        return steps_for(np.zeros((m, 3)))

    def residual(v: np.ndarray) -> np.ndarray:
        y, _ = _apply_steps(steps_for(v.reshape(m, 3)), TRANSLATION, y_base[:m], np.tile(quat.IDENTITY, (m, 1)))
        return (y - target).ravel()

    v, solved = _newton_nd(residual, (target - y_base[:m]).ravel(), 1e-13 * L, 1e-7 * L)
    V = v.reshape(m, 3)
    if not solved or not np.all(np.isfinite(V)):
        return None
    if width * float(np.max(np.linalg.norm(V, axis=1))) > _ANCHOR_MARGIN * RHO_V_BOUND:
        return None
    if np.linalg.norm(residual(v)) > 1e-9 * L:
        return None
    return steps_for(V)


def _solve_rotation_anchors_many(y: np.ndarray, g: np.ndarray, target_q: np.ndarray, width: float, m: int):
    """Rotation anchors at the anchored positions ``y`` = (M starts, origin) (M + 1, 3) whose current
    orientations are ``g`` (M + 1, 4): (centre, u, width) steps, the M start rotations solved together."""

    def steps_for(U: np.ndarray):
        steps = [(y[j].copy(), U[j].copy(), width) for j in range(m) if np.linalg.norm(U[j]) > 0.0]
        _, g0 = _apply_steps(steps, ROTATION, y[m:], g[m:])
        u0 = quat.log(quat.conj(g0[0]))
        if np.linalg.norm(u0) > 0.0:
            steps.append((y[m].copy(), u0, width))
        return steps

    def residual(u: np.ndarray) -> np.ndarray:
        _, q = _apply_steps(steps_for(u.reshape(m, 3)), ROTATION, y[:m], g[:m])
        return quat.log(quat.canonical(quat.mul(target_q, quat.conj(q)))).ravel()

    u0 = quat.log(quat.canonical(quat.mul(target_q, quat.conj(g[:m])))).ravel()
    u, _ = _newton_nd(residual, u0, 1e-13, 1e-7)  # a singular Jacobian: the last iterate stands
    return steps_for(u.reshape(m, 3))


def _newton_nd(residual, x: np.ndarray, tol: float, fd_step: float) -> tuple[np.ndarray, bool]:
    """:func:`_newton_3d` for a residual Rⁿ → Rⁿ (central-difference Jacobian, at most 30 iterations)."""
    n = len(x)
    for _ in range(30):
        r = residual(x)
        if np.linalg.norm(r) <= tol:
            break
        J = np.empty((n, n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = fd_step
            J[:, k] = (residual(x + e) - residual(x - e)) / (2.0 * fd_step)
        try:
            x = x - np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            return x, False
    return x, True


def _forward_fast(phi: PoseDiffeomorphism, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``phi.forward(x, q)`` by the compiled ``_kernels.forward_poses`` (equal to rounding; numpy without
    numba). x (N, 3) m, q (N, 4) → (h(x) (N, 3) m, g(x) ⊗ q (N, 4))."""
    if not _kernels.HAVE_NUMBA:
        return phi.forward(x, q)
    x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
    q = np.ascontiguousarray(q, dtype=float).reshape(-1, 4)
    y, g = np.empty_like(x), np.empty_like(q)
    _kernels.forward_poses(phi.kind, phi.center, phi.vector, phi.width, x, q, y, g)
    return y, g


def _apply_steps(steps, kind: int, y: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if not steps:
        return y, g
    n = len(steps)
    part = PoseDiffeomorphism(
        np.full(n, kind, dtype=np.int64),
        np.array([c for c, _, _ in steps], dtype=float).reshape(n, 3),
        np.array([v for _, v, _ in steps], dtype=float).reshape(n, 3),
        np.array([w for _, _, w in steps], dtype=float),
    )
    return part.forward(y, g)


def _solve_translation_anchors(y_base: np.ndarray, target: np.ndarray | None, width: float, L: float):
    """Translation anchors for the images ``y_base`` = (h(A_1), h(0)) (2, 3): a list of
    (centre, v, width) steps, or None when the start step breaks the invertibility margin."""

    def steps_for(v1: np.ndarray):
        steps = []
        o = y_base[1].copy()
        if target is not None and np.linalg.norm(v1) > 0.0:
            steps.append((y_base[0].copy(), v1.copy(), width))
            o = o + math.exp(-width * width * float(np.sum((o - y_base[0]) ** 2))) * v1
        if np.linalg.norm(o) > 0.0:  # weight 1 at its centre o, v = −o: h(0) = 0 exactly
            n_o = float(np.linalg.norm(o))
            steps.append((o.copy(), -o, min(width, _ANCHOR_MARGIN * RHO_V_BOUND / n_o)))
        return steps

    if target is None:
        return steps_for(np.zeros(3))

    def residual(v1: np.ndarray) -> np.ndarray:
        y, _ = _apply_steps(steps_for(v1), TRANSLATION, y_base[:1], np.tile(quat.IDENTITY, (1, 1)))
        return y[0] - target

    v1 = target - y_base[0]
    v1, solved = _newton_3d(residual, v1, 1e-13 * L, 1e-7 * L)
    if not solved:
        return None
    if not np.all(np.isfinite(v1)) or width * np.linalg.norm(v1) > _ANCHOR_MARGIN * RHO_V_BOUND:
        return None
    return steps_for(v1)


def _solve_rotation_anchors(y: np.ndarray, g: np.ndarray, target_q: np.ndarray | None, width: float):
    """Rotation anchors at the anchored positions ``y`` = (start, origin) (2, 3), whose current
    orientations are ``g`` (2, 4) (``g[0]`` includes the source's q): (centre, u, width) steps."""

    def steps_for(u1: np.ndarray):
        steps = []
        g0 = g[1]
        if target_q is not None and np.linalg.norm(u1) > 0.0:
            steps.append((y[0].copy(), u1.copy(), width))
            w = math.exp(-width * width * float(np.sum((y[1] - y[0]) ** 2)))
            g0 = quat.mul(quat.exp(w * u1), g0)
        u0 = quat.log(quat.conj(g0))
        if np.linalg.norm(u0) > 0.0:
            steps.append((y[1].copy(), u0, width))
        return steps

    if target_q is None:
        return steps_for(np.zeros(3))

    def residual(u1: np.ndarray) -> np.ndarray:
        _, q = _apply_steps(steps_for(u1), ROTATION, y[:1], g[:1])
        return quat.log(quat.canonical(quat.mul(target_q, quat.conj(q[0]))))

    u1 = quat.log(quat.canonical(quat.mul(target_q, quat.conj(g[0]))))
    u1, _ = _newton_3d(residual, u1, 1e-13, 1e-7)  # a singular Jacobian: the last iterate stands
    return steps_for(u1)


def _newton_3d(residual, x: np.ndarray, tol: float, fd_step: float) -> tuple[np.ndarray, bool]:
    """Newton's method on a residual R³ → R³ with a central-difference Jacobian (step ``fd_step``): at most
    30 iterations, until ‖r‖ ≤ ``tol``. Returns the last iterate and False if a Jacobian was singular."""
    for _ in range(30):
        r = residual(x)
        if np.linalg.norm(r) <= tol:
            break
        J = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = fd_step
            J[:, k] = (residual(x + e) - residual(x - e)) / (2.0 * fd_step)
        try:
            x = x - np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            return x, False
    return x, True


def _bounded_argmin(cost, low: float, high: float) -> float:
    """1-D bounded minimisation (Brent); the bounds themselves are candidates too."""
    if high <= low:
        return high
    res = minimize_scalar(cost, bounds=(low, high), method="bounded", options={"xatol": 1e-3 * high})
    best = float(res.x)
    for cand in (low, high):
        if cost(cand) < cost(best):
            best = cand
    return best
