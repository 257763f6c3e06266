"""The usual case of :meth:`~coupled_ds_ros.core.kinematics.DlsIkController.solve` in one compiled call.

No joint within ``limit_margin_rad`` of a position bound (the fast path of ``solve``): damped least
squares on the SVD of ``J`` (the same maths as :func:`~coupled_ds_ros.core.kinematics.dls_solve`: λ² from
σ_min), then the one-factor speed and acceleration limits. In numpy this is ~15 small calls (SVD, products,
reductions), 60-100 µs of a 1 kHz tick on a busy machine; compiled it is one call of ~8 µs. A joint near a
bound, a non-finite Jacobian or result: the kernel says so (``status``) and ``solve`` takes its numpy path,
which handles those cases. Without numba :data:`HAVE_KERNEL` is false and ``solve`` never calls it.
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba

    HAVE_KERNEL = True
    _jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_KERNEL = False

    def _jit(fn):  # type: ignore[no-untyped-def]
        return fn


OK = 0
NEAR_BOUND = 1  # a joint within the margin of a bound: the numpy path (toward-bound gains)
NONFINITE_JACOBIAN = 2
NONFINITE_RESULT = 3


@_jit
def dls_fast_step(J, q, twist, qdot_prev, lower_inner, upper_inner, inv_speed_limit, damping_max,
                  singular_threshold, step_max, out):  # fmt: skip
    """Steps 1, 3 and 4 of ``DlsIkController`` for a configuration away from every bound.

    Writes ``q̇`` (rad/s) into ``out``; returns ``(status, σ_min, λ, speed_scale, accel_scale)``.
    ``step_max``: ``joint_accel_limit_rad_s2 · dt`` (rad/s). ``out`` is valid only for status OK.
    """
    n = q.shape[0]
    for i in range(n):
        if not (lower_inner[i] < q[i] < upper_inner[i]):  # NaN too
            return NEAR_BOUND, 0.0, 0.0, 1.0, 1.0
    total = 0.0
    for r in range(J.shape[0]):
        for c in range(J.shape[1]):
            total += J[r, c] * J[r, c]
    if not math.isfinite(total):
        return NONFINITE_JACOBIAN, 0.0, 0.0, 1.0, 1.0
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    k = s.shape[0]
    sigma_min = s[k - 1]
    if sigma_min >= singular_threshold:
        lam2 = 0.0
    else:
        ratio = sigma_min / singular_threshold
        lam2 = damping_max * damping_max * (1.0 - ratio * ratio)
    y = np.empty(k)
    for i in range(k):
        den = s[i] * s[i] + lam2
        proj = 0.0
        for r in range(U.shape[0]):
            proj += U[r, i] * twist[r]
        y[i] = s[i] / den * proj if den > 1e-24 else 0.0
    peak = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(k):
            acc += Vt[i, j] * y[i]
        out[j] = acc
        a = abs(acc) * inv_speed_limit[j]
        if a > peak:
            peak = a
    speed_scale = 1.0 / peak if peak > 1.0 else 1.0
    delta_peak = 0.0
    for j in range(n):
        out[j] *= speed_scale
        d = abs(out[j] - qdot_prev[j])
        if d > delta_peak:
            delta_peak = d
    accel_scale = step_max / delta_peak if delta_peak > step_max else 1.0
    finite = 0.0
    for j in range(n):
        if accel_scale < 1.0:
            out[j] = qdot_prev[j] + accel_scale * (out[j] - qdot_prev[j])
        finite += out[j] * out[j]
    if not math.isfinite(finite):
        return NONFINITE_RESULT, sigma_min, math.sqrt(lam2), speed_scale, accel_scale
    return OK, sigma_min, math.sqrt(lam2), speed_scale, accel_scale


def warm() -> None:
    """Compile (or load from numba's cache) the kernel outside any control tick."""
    if not HAVE_KERNEL:
        return
    n = 6
    J = np.eye(6, n)
    dls_fast_step(J, np.zeros(n), np.zeros(6), np.zeros(n), -np.ones(n), np.ones(n), np.ones(n), 0.05, 0.05, 0.01,
                  np.empty(n))  # fmt: skip
