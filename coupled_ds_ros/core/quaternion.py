"""Unit quaternions, one convention for the whole package (docs/design.md §1).

- Hamilton product, **scalar-first** ``[w, x, y, z]``. ROS messages are ``x, y, z, w``: convert only at
  the message boundary with :func:`from_xyzw` / :func:`to_xyzw`. scipy's ``Rotation`` is scalar-last.
- Angular velocity ``ω`` is in the world (spatial) frame: ``q̇ = ½ ω ⊗ q``.
- Half-angle log/exp: ``exp(u) = (cos‖u‖, sin‖u‖ u/‖u‖)`` and the **canonical** log flips ``q → −q``
  when ``q_w < 0`` first, so ``‖log q‖ = θ/2`` with θ ∈ [0, π]; the rotation vector is ``2 log q``.

Every function takes arrays of shape ``(..., 4)`` (or ``(..., 3)`` for vectors) and broadcasts.
"""

from __future__ import annotations

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])

_SMALL = 1e-12


def hamilton(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no mutate block (numba compiles it: no trampoline)
    """The Hamilton product ``a ⊗ b`` on components (the package's one implementation of it).

    Plain arithmetic, so it serves floats (the per-tick frame maths), numpy arrays (:func:`mul`) and
    numba (the compiled kernels jit this very function). Returns ``(w, x, y, z)``.
    """
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def rotate_components(w, x, y, z, vx, vy, vz):  # pragma: no mutate block (numba compiles it: no trampoline)
    """``R(q) v`` on components for a unit ``q``: ``v + w t + r × t`` with ``t = 2 r × v``.

    Like :func:`hamilton`, one implementation for floats, arrays and numba. Returns ``(x, y, z)``.
    """
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` of scalar-first quaternions, shape ``(..., 4)``."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    if p.ndim == 1 and q.ndim == 1:  # one pair (the per-tick case): no stacking, ~10x faster
        return np.array(hamilton(*p, *q))
    return np.stack(hamilton(*np.moveaxis(p, -1, 0), *np.moveaxis(q, -1, 0)), axis=-1)


def conj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``q̄`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def normalize(q: np.ndarray) -> np.ndarray:
    """Scale to unit norm; raises ``ValueError`` on a zero or non-finite quaternion."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(n < _SMALL):
        raise ValueError("cannot normalise a zero or non-finite quaternion")
    return q / n


def canonical(q: np.ndarray) -> np.ndarray:
    """Sign representative with ``q_w ≥ 0`` (the shortest rotation)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0.0, -q, q)


def exp(u: np.ndarray) -> np.ndarray:
    """Half-angle exponential of a pure vector ``u`` (shape ``(..., 3)``): ``(cos‖u‖, sin‖u‖ u/‖u‖)``."""
    u = np.asarray(u, dtype=float)
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    # sin(n)/n → 1 − n²/6 near zero; np.sinc(x) = sin(πx)/(πx) handles it exactly.
    s = np.sinc(n / np.pi)
    return np.concatenate([np.cos(n), s * u], axis=-1)


def log(q: np.ndarray) -> np.ndarray:
    """Canonical half-angle logarithm ``atan2(‖q_v‖, q_w) q_v/‖q_v‖`` after flipping to ``q_w ≥ 0``.

    Returns shape ``(..., 3)`` with norm θ/2 ∈ [0, π/2]; invariant to the sign of q.
    """
    q = canonical(q)
    v = q[..., 1:]
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    w = q[..., :1]
    angle = np.arctan2(nv, w)
    # angle/nv → 1/w near the identity (w ≈ 1).
    scale = np.where(nv > _SMALL, angle / np.maximum(nv, _SMALL), 1.0 / np.maximum(w, _SMALL))
    return scale * v


def power(q: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """``q^t = exp(t log q)`` with the canonical log (so the power never rotates the long way)."""
    t = np.asarray(t, dtype=float)[..., None]
    return exp(t * log(q))


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle θ ∈ [0, π] of q (full angle, not θ/2)."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0))


def distance(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation distance ``2 arccos|⟨q1, q2⟩|`` ∈ [0, π] (sign-invariant, full angle)."""
    d = np.abs(np.sum(np.asarray(q1, dtype=float) * np.asarray(q2, dtype=float), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (shape ``(..., 3)``) by ``q``: ``R(q) v``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    if q.ndim == 1 and v.ndim == 1:  # one vector (the per-tick case): no broadcasting, ~10x faster
        return np.array(rotate_components(*q, *v))
    lead = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    q, v = np.broadcast_to(q, (*lead, 4)), np.broadcast_to(v, (*lead, 3))
    return np.stack(rotate_components(*np.moveaxis(q, -1, 0), *np.moveaxis(v, -1, 0)), axis=-1)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R(q)`` of shape ``(..., 3, 3)``; q need not be canonical."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def from_matrix(R: np.ndarray) -> np.ndarray:
    """Quaternion (scalar-first, ``q_w ≥ 0``) of rotation matrices ``(..., 3, 3)``."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return canonical(from_xyzw(xyzw)).reshape((*R.shape[:-2], 4))


def integrate(q: np.ndarray, omega_world: np.ndarray, dt: float) -> np.ndarray:
    """One exp-integration step ``q ← exp(½ ω dt) ⊗ q`` (ω in the world frame, rad/s; dt in s)."""
    return mul(exp(0.5 * np.asarray(omega_world, dtype=float) * dt), q)


def from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """ROS / scipy order ``[x, y, z, w]`` → scalar-first ``[w, x, y, z]``."""
    q_xyzw = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q_xyzw[..., 3:], q_xyzw[..., :3]], axis=-1)


def to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Scalar-first ``[w, x, y, z]`` → ROS / scipy order ``[x, y, z, w]``."""
    q_wxyz = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1)


def make_continuous(qs: np.ndarray) -> np.ndarray:
    """Flip signs along a sequence ``(N, 4)`` so that ``⟨q_i, q_{i−1}⟩ ≥ 0``."""
    qs = np.array(qs, dtype=float, copy=True)
    for i in range(1, len(qs)):
        if np.dot(qs[i], qs[i - 1]) < 0.0:
            qs[i] = -qs[i]
    return qs


def random_uniform(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rotations uniform on SO(3) (Shoemake), scalar-first, shape ``(n, 4)``."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    x, y = a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2)
    z, w = b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)
    return np.stack([w, x, y, z], axis=-1)
