"""A straightforward plain-numpy reference implementation of docs/design.md §2: the speed baseline.

Written from docs/design.md §2, independently of the package's code paths: its own quaternion helpers, its
own forward pass with Jacobians, inverse and twist, one pose at a time with small numpy arrays (no
numba, no batching over points). It is what a careful first implementation looks like, so the
benchmark can say how much the package's compiled tick and batched numpy path buy.

- :class:`ReferenceDS` evaluates the twist of docs/design.md §2.6 for a DS whose step tables come either from
  the package (:meth:`ReferenceDS.from_package`, for the agreement check to ~1e-9) or from
  :func:`fit_reference` (the greedy fit of docs/design.md §2.3; there the N points are rows of numpy arrays,
  as numpy fitting code naturally is; the fit-time baseline).

Conventions as in docs/design.md §1: scalar-first quaternions, half-angle log/exp with the canonical log,
world-frame angular velocity, ``J_ω`` defined by ``2 ġ ⊗ ḡ = J_ω ẋ``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from coupled_ds_ros.core.demonstration import Demonstration
from coupled_ds_ros.core.diffeomorphism import FitSettings

TRANSLATION, ROTATION = 0, 1
RHO_V_BOUND = math.sqrt(math.e / 2.0)

# ----------------------------------------------------------------------------- quaternions


def qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of two scalar-first quaternions (4,)."""
    pw, pv = p[0], p[1:]
    qw, qv = q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def qconj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def qexp(u: np.ndarray) -> np.ndarray:
    """Half-angle exp: ``(cos‖u‖, sin‖u‖ u/‖u‖)``."""
    n = np.linalg.norm(u)
    if n < 1e-12:
        return np.concatenate([[math.cos(n)], u * (1.0 - n * n / 6.0)])
    return np.concatenate([[math.cos(n)], math.sin(n) / n * u])


def qlog(q: np.ndarray) -> np.ndarray:
    """Canonical half-angle log (flip to ``q_w ≥ 0`` first); norm θ/2."""
    if q[0] < 0.0:
        q = -q
    nv = np.linalg.norm(q[1:])
    if nv < 1e-12:
        return q[1:] / q[0]
    return math.atan2(nv, q[0]) / nv * q[1:]


def qmat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def qmul_rows(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products of rows of (N, 4) arrays (p may be (4,))."""
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    return np.concatenate([pw * qw - np.sum(pv * qv, axis=-1, keepdims=True),
                           pw * qv + qw * pv + np.cross(pv, qv)], axis=-1)  # fmt: skip


def qexp_rows(u: np.ndarray) -> np.ndarray:
    """Half-angle exp of rows of (N, 3)."""
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    return np.concatenate([np.cos(n), np.sinc(n / np.pi) * u], axis=-1)


def qdist(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation distance ``2 arccos|⟨p, q⟩|`` (full angle) for rows of (N, 4) arrays."""
    return 2.0 * np.arccos(np.clip(np.abs(np.sum(p * q, axis=-1)), 0.0, 1.0))


# --------------------------------------------------------------------------- diffeomorphism


@dataclass(frozen=True)
class Steps:
    """K steps of a pose diffeomorphism (docs/design.md §2.3): kind (K,), centre (K, 3), vector (K, 3), width (K,)."""

    kind: np.ndarray
    center: np.ndarray
    vector: np.ndarray
    width: np.ndarray

    @property
    def n_steps(self) -> int:
        return len(self.kind)


def forward_with_jacobians(steps: Steps, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``h(x)``, ``g(x)``, ``J_h`` and ``J_ω`` of one point x (3,), one sweep over the steps."""
    y = np.array(x, dtype=float)
    g = np.array([1.0, 0.0, 0.0, 0.0])
    J_h = np.eye(3)
    J_w = np.zeros((3, 3))
    for kind, c, v, width in zip(steps.kind, steps.center, steps.vector, steps.width, strict=True):
        d = y - c
        k = math.exp(-width * width * (d @ d))
        grad_row = -2.0 * width * width * k * (d @ J_h)  # ∇k(y)ᵀ J_h: how the weight moves with x
        if kind == TRANSLATION:
            J_h = J_h + np.outer(v, grad_row)  # (I − 2ρ² k v (y − c)ᵀ) J_h
            y = y + k * v
        else:
            r = qexp(k * v)
            J_w = qmat(r) @ J_w + np.outer(2.0 * v, grad_row)
            g = qmul(r, g)
    return y, g, J_h, J_w


def inverse_position(steps: Steps, y: np.ndarray, tol: float = 1e-14, max_iter: int = 60) -> np.ndarray:
    """``h⁻¹(y)``: undo translation steps last to first, each by solving ``t = exp(−ρ²‖(y−c) − t v‖²)``
    on [0, 1] with Newton's method safeguarded by bisection."""
    x = np.array(y, dtype=float)
    for j in range(steps.n_steps - 1, -1, -1):
        if steps.kind[j] != TRANSLATION:
            continue
        a = x - steps.center[j]
        v = steps.vector[j]
        w2 = steps.width[j] ** 2
        t, lo, hi = math.exp(-w2 * (a @ a)), 0.0, 1.0
        for _ in range(max_iter):
            r = a - t * v
            e = math.exp(-w2 * (r @ r))
            f = t - e
            if abs(f) <= tol:
                break
            lo, hi = (t, hi) if f < 0.0 else (lo, t)
            t_newton = t - f / (1.0 - 2.0 * w2 * e * (r @ v))  # df/dt = 1 - 2 rho^2 e (r . v)
            t = t_newton if lo < t_newton < hi else 0.5 * (lo + hi)
        x = x - t * v
    return x


def forward_points(steps: Steps, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Φ(x, q)`` for rows of x (N, 3), q (N, 4) (used by the fit; vectorised over points)."""
    y = np.array(x, dtype=float)
    out = np.array(q, dtype=float)
    for kind, c, v, width in zip(steps.kind, steps.center, steps.vector, steps.width, strict=True):
        k = np.exp(-width * width * np.sum((y - c) ** 2, axis=1))
        if kind == TRANSLATION:
            y = y + k[:, None] * v
        else:
            out = qmul_rows(qexp_rows(k[:, None] * v), out)
    return y, out


# --------------------------------------------------------------------------------------- DS


@dataclass(frozen=True)
class ReferenceDS:
    """The coupled DS of docs/design.md §2.4–2.6, evaluated one pose at a time."""

    phi1: Steps
    phi2: Steps
    P: np.ndarray
    v_lat: float
    r0_m: float
    beta: float
    max_feedback_rad_s: float

    @classmethod
    def from_package(cls, ds) -> ReferenceDS:
        """Copy the fitted parameters of a :class:`coupled_ds_ros.core.coupled_ds.CoupledDS`."""

        def steps(p) -> Steps:
            return Steps(p.kind.copy(), p.center.copy(), p.vector.copy(), p.width.copy())

        return cls(
            steps(ds.phi1), steps(ds.phi2), ds.P.copy(), float(ds.v_lat), float(ds.r0_m),
            float(ds.settings.orientation_gain_per_s), float(ds.settings.max_feedback_angular_speed_rad_s),
        )  # fmt: skip

    def twist(self, x_b: np.ndarray, q_b: np.ndarray) -> np.ndarray:
        """World-frame twist ``[v (3) m/s, ω (3) rad/s]`` at one pose of B (canonical log, no hysteresis)."""
        x = inverse_position(self.phi1, x_b)  # 1. Φ1⁻¹
        _, g1, J_h1, J_w1 = forward_with_jacobians(self.phi1, x)
        _, g2, _, J_w2 = forward_with_jacobians(self.phi2, x)
        q = qmul(qconj(g1), q_b)
        # 2. the DS in A: ẋ = γ1 P x, ω = γ2 β log e + Ad(e) J_ω2 ẋ, e = q ⊗ ḡ2.
        lambda1 = -np.max(np.linalg.eigvalsh(self.P))
        px = self.P @ x
        xd = self.v_lat / math.sqrt(px @ px + (lambda1 * self.r0_m) ** 2) * px
        e = qmul(q, qconj(g2))
        if e[0] < 0.0:
            e = -e
        feedback = self.beta * qlog(e)
        n = np.linalg.norm(feedback)
        if n > self.max_feedback_rad_s:
            feedback *= self.max_feedback_rad_s / n
        omega = feedback + qmat(e) @ (J_w2 @ xd)
        # 3. push forward to B.
        return np.concatenate([J_h1 @ xd, J_w1 @ xd + qmat(g1) @ omega])

    def twist_many(self, x_b: np.ndarray, q_b: np.ndarray) -> np.ndarray:
        """Twists (N, 6) at N poses, one :meth:`twist` call each."""
        return np.array([self.twist(x, q) for x, q in zip(x_b, q_b, strict=True)])


# -------------------------------------------------------------------------------- fitting


@dataclass
class ReferenceFit:
    """A DS fitted by :func:`fit_reference`, the wall time and the fit's max errors (m, rad)."""

    ds: ReferenceDS
    fit_time_s: float
    phi1_position_error_m: float
    phi1_orientation_error_rad: float
    phi2_orientation_error_rad: float


def fit_reference(
    demo: Demonstration,
    n_samples: int = 200,
    fit: FitSettings | None = None,
    lambda2: float = 4.0,
    r0_fraction: float = 0.03,
    beta: float = -4.0,
    max_feedback_rad_s: float = 1.5,
) -> ReferenceFit:
    """Fit the DS to one demonstration following docs/design.md §2.1–2.5 (plain numpy and scipy)."""
    s = fit or FitSettings()
    start = time.perf_counter()
    t, x, q = _grasp_frame(demo, n_samples)
    n = len(t)
    progress = (n - 1 - np.arange(n)) / (n - 1)  # s_i
    q1 = q[0] if q[0, 0] >= 0.0 else -q[0]
    a_x = progress[:, None] * x[0]
    a_q = qexp_rows(progress[:, None] * qlog(q1))
    d_q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    phi1 = _greedy_fit(a_x, a_q, x, q, s, translate=True)
    phi2 = _greedy_fit(a_x, d_q, a_x, a_q, s, translate=False)
    length = float(np.linalg.norm(x[0]))
    u = x[0] / length
    P = -(np.outer(u, u) + lambda2 * (np.eye(3) - np.outer(u, u)))
    ds = ReferenceDS(phi1, phi2, P, length / (t[-1] - t[0]), r0_fraction * length, beta, max_feedback_rad_s)
    elapsed = time.perf_counter() - start
    y1, q1_fit = forward_points(phi1, a_x, a_q)
    _, q2_fit = forward_points(phi2, a_x, d_q)
    return ReferenceFit(
        ds, elapsed, float(np.max(np.linalg.norm(y1 - x, axis=1))),
        float(np.max(qdist(q1_fit, q))), float(np.max(qdist(q2_fit, a_q))),
    )  # fmt: skip


def _grasp_frame(demo: Demonstration, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """docs/design.md §2.1: resample uniformly in time (linear / slerp), sign-continuous, relative to the last pose."""
    t = np.linspace(demo.t[0], demo.t[-1], n)
    x = np.column_stack([np.interp(t, demo.t, demo.x[:, k]) for k in range(3)])
    idx = np.clip(np.searchsorted(demo.t, t, side="right") - 1, 0, len(demo.t) - 2)
    frac = (t - demo.t[idx]) / (demo.t[idx + 1] - demo.t[idx])
    q = []
    for i, f in zip(idx, frac, strict=True):
        qa, qb = demo.q[i], demo.q[i + 1]
        q.append(qmul(qexp(f * qlog(qmul(qb, qconj(qa)))), qa))  # slerp(qa, qb, f)
    q = np.array(q)
    for i in range(1, n):
        if q[i] @ q[i - 1] < 0.0:
            q[i] = -q[i]
    r_n = qmat(q[-1])
    x_g = (x - x[-1]) @ r_n  # R_Nᵀ (x_i − x_N), row-wise
    q_g = qmul_rows(qconj(q[-1]), q)
    x_g[-1] = 0.0
    q_g[-1] = [1.0, 0.0, 0.0, 0.0]
    for i in range(n - 2, -1, -1):
        if q_g[i] @ q_g[i + 1] < 0.0:
            q_g[i] = -q_g[i]
    return t - t[0], x_g, q_g


def _greedy_fit(
    src_x: np.ndarray, src_q: np.ndarray, tgt_x: np.ndarray, tgt_q: np.ndarray, s: FitSettings, translate: bool
) -> Steps:
    """docs/design.md §2.3 greedy fit, in units of the data's extent L, then the anchoring steps at the origin."""
    L = max(float(np.max(np.linalg.norm(np.vstack([src_x, tgt_x]), axis=1))), 1e-9)
    z, y_t, qc = src_x / L, tgt_x / L, src_q.copy()
    kinds, centers, vectors, widths = [], [], [], []

    def rotate_all(weights: np.ndarray, u: np.ndarray, quats: np.ndarray) -> np.ndarray:
        return qmul_rows(qexp_rows(weights[:, None] * u), quats)

    for _ in range(s.iterations):
        pos_err = np.linalg.norm(y_t - z, axis=1)
        rot_err = qdist(tgt_q, qc)
        pos_done = (not translate) or pos_err.max() <= s.tol_position
        if pos_done and rot_err.max() <= s.tol_orientation_rad:
            break
        if not pos_done:
            m = int(np.argmax(pos_err))
            c, v = z[m].copy(), s.position_step_fraction * (y_t[m] - z[m])
            rho_max = s.margin * RHO_V_BOUND / max(float(np.linalg.norm(v)), 1e-300)
            d2 = np.sum((z - c) ** 2, axis=1)

            def pos_cost(rho: float, d2=d2, v=v, z=z) -> float:
                return float(np.mean(np.linalg.norm(y_t - z - np.exp(-rho * rho * d2)[:, None] * v, axis=1)))

            rho = _argmin(pos_cost, min(s.min_width, rho_max), rho_max)
            z = z + np.exp(-rho * rho * d2)[:, None] * v
            kinds.append(TRANSLATION)
            centers.append(c * L)
            vectors.append(v * L)
            widths.append(rho / L)
        rot_err = qdist(tgt_q, qc)
        if rot_err.max() > s.tol_orientation_rad:
            j = int(np.argmax(rot_err))
            u = s.orientation_step_fraction * qlog(qmul(tgt_q[j], qconj(qc[j])))  # canonical log before the power
            theta = 2.0 * float(np.linalg.norm(u))
            if theta > 1e-12:
                p = z[j].copy()
                sigma_max = s.max_orientation_gradient / (theta * math.sqrt(2.0 / math.e))
                d2 = np.sum((z - p) ** 2, axis=1)

                def rot_cost(sigma: float, d2=d2, u=u, qc=qc) -> float:
                    return float(np.mean(qdist(tgt_q, rotate_all(np.exp(-sigma * sigma * d2), u, qc))))

                sigma = _argmin(rot_cost, min(s.min_width, sigma_max), sigma_max)
                qc = rotate_all(np.exp(-sigma * sigma * d2), u, qc)
                kinds.append(ROTATION)
                centers.append(p * L)
                vectors.append(u)
                widths.append(sigma / L)
    steps = Steps(np.array(kinds, dtype=np.int64), np.reshape(centers, (-1, 3)), np.reshape(vectors, (-1, 3)),
                  np.array(widths, dtype=float))  # fmt: skip
    return _anchor_origin(steps, L, translate)


def _anchor_origin(steps: Steps, L: float, translate: bool) -> Steps:
    """Append one translation centred at h(0) with v = −h(0) and one rotation at 0 cancelling g(0)."""
    width = 3.0 / L
    kinds, centers, vectors, widths = list(steps.kind), list(steps.center), list(steps.vector), list(steps.width)
    if translate:
        h0, _, _, _ = forward_with_jacobians(steps, np.zeros(3))
        if np.linalg.norm(h0) > 0.0:
            kinds.append(TRANSLATION)
            centers.append(h0)
            vectors.append(-h0)
            widths.append(min(width, 0.5 * RHO_V_BOUND / np.linalg.norm(h0)))
            steps = Steps(np.array(kinds), np.array(centers), np.array(vectors), np.array(widths))
    _, g0, _, _ = forward_with_jacobians(steps, np.zeros(3))
    u = qlog(qconj(g0))
    if np.linalg.norm(u) > 0.0:
        kinds.append(ROTATION)
        centers.append(np.zeros(3))
        vectors.append(u)
        widths.append(width)
    return Steps(np.array(kinds, dtype=np.int64), np.reshape(centers, (-1, 3)), np.reshape(vectors, (-1, 3)),
                 np.array(widths, dtype=float))  # fmt: skip


def _argmin(cost, low: float, high: float) -> float:
    """Bounded 1-D minimisation (Brent) that also tries both bounds."""
    if high <= low:
        return high
    best = float(minimize_scalar(cost, bounds=(low, high), method="bounded", options={"xatol": 1e-3 * high}).x)
    return min((best, low, high), key=cost)
