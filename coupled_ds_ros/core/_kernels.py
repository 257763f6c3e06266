"""Compiled single-point kernels for the control tick (docs/design.md §2.6): the inverse of Φ1, the forward
passes of Φ1 and Φ2 with Jacobians, and the coupled-DS twist, in one call.

Written as scalar loops over the step table of :class:`~coupled_ds_ros.core.diffeomorphism.PoseDiffeomorphism`
so numba compiles them to tight machine code (``cache=True``: compiled once per machine). Without
numba the same functions run as plain Python (correct, ~100× slower). Conventions as everywhere:
scalar-first quaternions, world-frame angular velocity, half-angle log.
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.core import quaternion

try:
    import numba

    HAVE_NUMBA = True
    jit = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_NUMBA = False

    def jit(fn):
        return fn


_hamilton = jit(quaternion.hamilton)

#: a step whose Gaussian exponent ρ² ‖y − c‖² (σ² for rotations) exceeds this at a point is skipped there:
#: its weight exp(−50) ≈ 2e-22 moves the point (turns the orientation) by that fraction of its vector,
#: and its gradient ‖∇w‖ = 2ρ² w ‖y − c‖ ≤ 2 √50 ρ · 2e-22 (below 1e-19 ‖v‖/L at the width cap 30/L)
#: changes the Jacobians by less: far below the rounding of the sums. Many steps are that far from a point.
NEGLIGIBLE_EXPONENT = 50.0


@jit
def _qmul(a, b, out):
    out[0], out[1], out[2], out[3] = _hamilton(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])


@jit
def _qexp_scaled(u, s, out):
    """exp(s u) (half-angle) into out."""
    ux, uy, uz = s * u[0], s * u[1], s * u[2]
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    c = math.cos(n)
    k = math.sin(n) / n if n > 1e-12 else 1.0 - n * n / 6.0
    out[0] = c
    out[1] = k * ux
    out[2] = k * uy
    out[3] = k * uz


@jit
def _qmat(q, R):
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@jit
def inverse_position(kind, center, vector, width, y, x_out, tol, max_iter):
    """h⁻¹(y) into x_out (rotation steps do not move positions); Newton + bisection per step.

    A translation step whose weight at the preimage is below exp(−``NEGLIGIBLE_EXPONENT``) is skipped.
    """
    t_start = np.full(len(kind), -1.0)
    inverse_position_from(kind, center, vector, width, y, x_out, tol, max_iter, t_start)


@jit
def inverse_position_from(kind, center, vector, width, y, x_out, tol, max_iter, t_start):
    """:func:`inverse_position` with a first guess per step: translation step j is undone by solving
    ``t = exp(−ρ² ‖a − t v‖²)``, ``a = x − c`` (the root t ∈ [0, 1] is the step's weight at the preimage)
    by Newton's method from ``t_start[j]`` (from the weight at x, exp(−ρ² ‖a‖²), when negative),
    safeguarded by bisection; the root is written back to ``t_start[j]`` (−1 for a skipped step). A
    rollout passes the roots of its previous state: its next state is close, so Newton needs fewer
    iterations. The result is the same root to the tolerance ``tol`` on the residual."""
    x0, x1, x2 = y[0], y[1], y[2]
    for j in range(len(kind) - 1, -1, -1):
        if kind[j] != 0:
            continue
        w2 = width[j] * width[j]
        vx, vy, vz = vector[j, 0], vector[j, 1], vector[j, 2]
        ax, ay, az = x0 - center[j, 0], x1 - center[j, 1], x2 - center[j, 2]
        aa = ax * ax + ay * ay + az * az
        vv = vx * vx + vy * vy + vz * vz
        # The root t ∈ [0, 1] is the weight at the preimage, ≥ ‖a‖ − ‖v‖ from the centre: skip if negligible.
        gap = math.sqrt(aa) - math.sqrt(vv)
        if gap > 0.0 and w2 * gap * gap > NEGLIGIBLE_EXPONENT:
            t_start[j] = -1.0
            continue
        av = ax * vx + ay * vy + az * vz
        t = t_start[j] if 0.0 <= t_start[j] <= 1.0 else math.exp(-w2 * aa)
        lo, hi = 0.0, 1.0
        for _ in range(max_iter):
            e = math.exp(-w2 * (aa - 2.0 * t * av + t * t * vv))
            f = t - e
            if abs(f) <= tol:  # converged: test before any bisection midpoint
                break
            if f < 0.0:
                lo = t
            else:
                hi = t
            t_new = t - f / (1.0 + 2.0 * w2 * e * (t * vv - av))
            t = t_new if lo < t_new < hi else 0.5 * (lo + hi)
        t_start[j] = t
        x0 -= t * vx
        x1 -= t * vy
        x2 -= t * vz
    x_out[0], x_out[1], x_out[2] = x0, x1, x2


@jit
def forward_jacobians(kind, center, vector, width, x, y, g, J_h, J_w):
    """h(x) → y, g(x) → g, ∂h/∂x → J_h, J_ω → J_w (all written in place; docs/design.md §2.3 recursion).

    A step whose exponent ρ² ‖y − c‖² exceeds ``NEGLIGIBLE_EXPONENT`` is skipped.
    """
    y[0], y[1], y[2] = x[0], x[1], x[2]
    g[0], g[1], g[2], g[3] = 1.0, 0.0, 0.0, 0.0
    for i in range(3):
        for k in range(3):
            J_h[i, k] = 1.0 if i == k else 0.0
            J_w[i, k] = 0.0
    r = np.empty(4)
    tmp = np.empty(4)
    R = np.empty((3, 3))
    col = np.empty(3)
    dJ = np.empty(3)
    for j in range(len(kind)):
        w2 = width[j] * width[j]
        dx, dy, dz = y[0] - center[j, 0], y[1] - center[j, 1], y[2] - center[j, 2]
        exponent = w2 * (dx * dx + dy * dy + dz * dz)
        if exponent > NEGLIGIBLE_EXPONENT:
            continue  # weight and gradient negligible: the step leaves y, g and both Jacobians as they are
        weight = math.exp(-exponent)
        for k in range(3):
            dJ[k] = dx * J_h[0, k] + dy * J_h[1, k] + dz * J_h[2, k]
        if kind[j] == 0:
            s = 2.0 * w2 * weight
            for i in range(3):
                vi = vector[j, i]
                for k in range(3):
                    J_h[i, k] -= s * vi * dJ[k]
                y[i] += weight * vi
        else:
            _qexp_scaled(vector[j], weight, r)
            _qmat(r, R)
            s = -4.0 * w2 * weight  # 2 u (∇w)ᵀ with ∇w = −2σ² w (y − c)
            for k in range(3):
                col[0], col[1], col[2] = J_w[0, k], J_w[1, k], J_w[2, k]
                for i in range(3):
                    J_w[i, k] = R[i, 0] * col[0] + R[i, 1] * col[1] + R[i, 2] * col[2] + s * vector[j, i] * dJ[k]
            _qmul(r, g, tmp)
            g[0], g[1], g[2], g[3] = tmp[0], tmp[1], tmp[2], tmp[3]


@jit
def forward_poses(kind, center, vector, width, x, q, y_out, g_out):
    """``(h(x_i), g(x_i) ⊗ q_i)`` for rows x (N, 3) m, q (N, 4) into y_out, g_out: the pose map of
    ``PoseDiffeomorphism.forward``, step by step (a step whose exponent exceeds ``NEGLIGIBLE_EXPONENT`` at
    the point is skipped)."""
    r = np.empty(4)
    tmp = np.empty(4)
    for n in range(x.shape[0]):
        y0, y1, y2 = x[n, 0], x[n, 1], x[n, 2]
        for i in range(4):
            g_out[n, i] = q[n, i]
        for j in range(len(kind)):
            dx, dy, dz = y0 - center[j, 0], y1 - center[j, 1], y2 - center[j, 2]
            exponent = width[j] * width[j] * (dx * dx + dy * dy + dz * dz)
            if exponent > NEGLIGIBLE_EXPONENT:
                continue
            weight = math.exp(-exponent)
            if kind[j] == 0:
                y0 += weight * vector[j, 0]
                y1 += weight * vector[j, 1]
                y2 += weight * vector[j, 2]
            else:
                _qexp_scaled(vector[j], weight, r)
                _qmul(r, g_out[n], tmp)
                for i in range(4):
                    g_out[n, i] = tmp[i]
        y_out[n, 0], y_out[n, 1], y_out[n, 2] = y0, y1, y2


@jit
def ds_twist(
    x_b, q_b,
    k1, c1, v1, w1,
    k2, c2, v2, w2,
    P, v_lat, r0_l1, beta, max_feedback, hysteresis, e_prev,
    out, e_out, x,
):  # fmt: skip
    """Coupled-DS twist at the pose (x_b, q_b) of space B (docs/design.md §2.5–2.7) into out = [v (3), ω (3)].

    ``hysteresis`` < 0: canonical log (stateless). ≥ 0: the error quaternion keeps the sign of
    ``e_prev`` and flips only when its scalar part falls below −hysteresis (no chatter at 180°).
    The chosen error quaternion is written to ``e_out`` for the next call, the latent position
    ``Φ1⁻¹(x_b)`` to ``x``.
    """
    inverse_position(k1, c1, v1, w1, x_b, x, 1e-14, 60)
    twist_at_latent(q_b, k1, c1, v1, w1, k2, c2, v2, w2, P, v_lat, r0_l1, beta, max_feedback, hysteresis, e_prev,
                    out, e_out, x)


@jit
def twist_at_latent(
    q_b,
    k1, c1, v1, w1,
    k2, c2, v2, w2,
    P, v_lat, r0_l1, beta, max_feedback, hysteresis, e_prev,
    out, e_out, x,
):  # fmt: skip
    """:func:`ds_twist` after its first step: ``x`` already holds the latent position ``Φ1⁻¹(x_b)`` (m)."""
    y = np.empty(3)
    g1 = np.empty(4)
    Jh1 = np.empty((3, 3))
    Jw1 = np.empty((3, 3))
    forward_jacobians(k1, c1, v1, w1, x, y, g1, Jh1, Jw1)
    g2 = np.empty(4)
    Jh2 = np.empty((3, 3))
    Jw2 = np.empty((3, 3))
    y2 = np.empty(3)
    forward_jacobians(k2, c2, v2, w2, x, y2, g2, Jh2, Jw2)
    # Position DS in A: ẋ = γ1(x) P x, γ1 = v_lat / √(‖Px‖² + (λ1 r0)²).
    px = np.empty(3)
    for i in range(3):
        px[i] = P[i, 0] * x[0] + P[i, 1] * x[1] + P[i, 2] * x[2]
    gamma1 = v_lat / math.sqrt(px[0] * px[0] + px[1] * px[1] + px[2] * px[2] + r0_l1 * r0_l1)
    xd = np.empty(3)
    for i in range(3):
        xd[i] = gamma1 * px[i]
    # Orientation in A: q = ḡ1 ⊗ q′, e = q ⊗ ḡ2.
    g1c = np.array([g1[0], -g1[1], -g1[2], -g1[3]])
    g2c = np.array([g2[0], -g2[1], -g2[2], -g2[3]])
    q = np.empty(4)
    _qmul(g1c, q_b, q)
    e = np.empty(4)
    _qmul(q, g2c, e)
    if hysteresis < 0.0:
        if e[0] < 0.0:
            for i in range(4):
                e[i] = -e[i]
    else:
        if e[0] * e_prev[0] + e[1] * e_prev[1] + e[2] * e_prev[2] + e[3] * e_prev[3] < 0.0:
            for i in range(4):
                e[i] = -e[i]
        if e[0] < -hysteresis:
            for i in range(4):
                e[i] = -e[i]
    for i in range(4):
        e_out[i] = e[i]
    nv = math.sqrt(e[1] * e[1] + e[2] * e[2] + e[3] * e[3])
    scale = math.atan2(nv, e[0]) / nv if nv > 1e-12 else 1.0 / e[0]
    fb = np.empty(3)
    for i in range(3):
        fb[i] = beta * scale * e[i + 1]
    nfb = math.sqrt(fb[0] * fb[0] + fb[1] * fb[1] + fb[2] * fb[2])
    if nfb > max_feedback:  # γ2 < 1 saturates the feedback speed, never reverses it
        for i in range(3):
            fb[i] *= max_feedback / nfb
    # Feedforward ω_r = Ad(e) J_ω2 ẋ keeps q on g2(x) while x moves (the synchronisation).
    Re = np.empty((3, 3))
    _qmat(e, Re)
    wd = np.empty(3)
    for i in range(3):
        wd[i] = Jw2[i, 0] * xd[0] + Jw2[i, 1] * xd[1] + Jw2[i, 2] * xd[2]
    omega = np.empty(3)
    for i in range(3):
        omega[i] = fb[i] + Re[i, 0] * wd[0] + Re[i, 1] * wd[1] + Re[i, 2] * wd[2]
    # Push forward to B: ẋ′ = J_h1 ẋ, ω′ = J_ω1 ẋ + R(g1) ω.
    Rg1 = np.empty((3, 3))
    _qmat(g1, Rg1)
    for i in range(3):
        out[i] = Jh1[i, 0] * xd[0] + Jh1[i, 1] * xd[1] + Jh1[i, 2] * xd[2]
        out[3 + i] = (
            Jw1[i, 0] * xd[0] + Jw1[i, 1] * xd[1] + Jw1[i, 2] * xd[2]
            + Rg1[i, 0] * omega[0] + Rg1[i, 1] * omega[1] + Rg1[i, 2] * omega[2]
        )


@jit
def _at_attractor(xb, qb, tol_pos, tol_rot):
    """Within tol_pos (m) of the origin and tol_rot (rad, full angle) of the identity."""
    dist = math.sqrt(xb[0] * xb[0] + xb[1] * xb[1] + xb[2] * xb[2])
    ang = 2.0 * math.acos(min(1.0, abs(qb[0])))
    return dist <= tol_pos and ang <= tol_rot


@jit
def _advance(xb, qb, tw, dt, max_linear, max_angular, half, dq, tmp):
    """One rollout step from the twist tw = [v, ω]: the one-factor speed limit (≤ 0: none), then
    ``x ← x + dt s v`` and ``q ← exp(½ dt s ω) ⊗ q`` (renormalised), in place."""
    s = 1.0
    nl = math.sqrt(tw[0] * tw[0] + tw[1] * tw[1] + tw[2] * tw[2])
    na = math.sqrt(tw[3] * tw[3] + tw[4] * tw[4] + tw[5] * tw[5])
    if max_linear > 0.0 and nl * s > max_linear:
        s = max_linear / nl
    if max_angular > 0.0 and na * s > max_angular:
        s = max_angular / na
    for i in range(3):
        xb[i] += dt * s * tw[i]
        half[i] = 0.5 * dt * s * tw[3 + i]
    _qexp_scaled(half, 1.0, dq)
    _qmul(dq, qb, tmp)
    nq = math.sqrt(tmp[0] * tmp[0] + tmp[1] * tmp[1] + tmp[2] * tmp[2] + tmp[3] * tmp[3])
    for i in range(4):
        qb[i] = tmp[i] / nq


@jit
def rollout(
    x0, q0, dt, n_steps, tol_pos, tol_rot,
    k1, c1, v1, w1, k2, c2, v2, w2,
    P, v_lat, r0_l1, beta, max_feedback, hysteresis,
    max_linear, max_angular,
    xs, qs, V, n_done,
):  # fmt: skip
    """Integrate M starts (x0 (M, 3), q0 (M, 4)) in B with explicit Euler for positions and
    ``q ← exp(½ ω dt) ⊗ q`` for orientations, writing every state to xs (M, n_steps+1, 3) and
    qs (M, n_steps+1, 4), and V = ‖Φ1⁻¹(x)‖² to V (M, n_steps+1). One-factor speed limit
    (max_linear m/s, max_angular rad/s; ≤ 0 = none).
    A start stops (state held) once within tol_pos (m) and tol_rot (rad, full angle) of the
    attractor; n_done[m] is the step at which it got there (−1 if never)."""
    M = x0.shape[0]
    tw = np.empty(6)
    e_prev = np.empty(4)
    e_out = np.empty(4)
    dq = np.empty(4)
    tmp = np.empty(4)
    xb = np.empty(3)
    qb = np.empty(4)
    half = np.empty(3)
    x_lat = np.empty(3)
    t_roots = np.empty(len(k1))  # the inverse's roots at the previous state (inverse_position_from)
    for m in range(M):
        for i in range(3):
            xb[i] = x0[m, i]
        for i in range(4):
            qb[i] = q0[m, i]
        e_prev[0], e_prev[1], e_prev[2], e_prev[3] = 1.0, 0.0, 0.0, 0.0
        t_roots[:] = -1.0  # no previous state: Newton starts from the weights at x
        first = True
        n_done[m] = -1
        for step in range(n_steps + 1):
            for i in range(3):
                xs[m, step, i] = xb[i]
            for i in range(4):
                qs[m, step, i] = qb[i]
            if n_done[m] < 0 and _at_attractor(xb, qb, tol_pos, tol_rot):
                n_done[m] = step
            if step == n_steps or n_done[m] >= 0:
                inverse_position_from(k1, c1, v1, w1, xb, x_lat, 1e-14, 60, t_roots)
                V[m, step] = x_lat[0] * x_lat[0] + x_lat[1] * x_lat[1] + x_lat[2] * x_lat[2]
                break  # converged (the state is held below) or at the end
            # The first tick has no history: take the canonical side, then keep hysteresis.
            inverse_position_from(k1, c1, v1, w1, xb, x_lat, 1e-14, 60, t_roots)
            twist_at_latent(qb, k1, c1, v1, w1, k2, c2, v2, w2, P, v_lat, r0_l1, beta, max_feedback,
                            -1.0 if first else hysteresis, e_prev, tw, e_out, x_lat)
            V[m, step] = x_lat[0] * x_lat[0] + x_lat[1] * x_lat[1] + x_lat[2] * x_lat[2]
            first = False
            for i in range(4):
                e_prev[i] = e_out[i]
            _advance(xb, qb, tw, dt, max_linear, max_angular, half, dq, tmp)
        if n_done[m] >= 0:
            for step in range(n_done[m] + 1, n_steps + 1):
                for i in range(3):
                    xs[m, step, i] = xb[i]
                for i in range(4):
                    qs[m, step, i] = qb[i]
                V[m, step] = V[m, n_done[m]]


@jit
def rollout_peaks(
    x0, q0, dt, n_steps, tol_pos, tol_rot,
    k1, c1, v1, w1, k2, c2, v2, w2,
    P, v_lat, r0_l1, beta, max_feedback, hysteresis,
    linear_limit, angular_limit, allowed_turn, stop_at_failure,
    v_max, w_max, turned, n_done,
):  # fmt: skip
    """The rollouts of :func:`rollout` (no speed limit) measured on the fly instead of stored: per start m,
    the peak step speeds ``v_max[m] = max ‖x_{k+1} − x_k‖/dt`` (m/s) and
    ``w_max[m] = max d(q_{k+1}, q_k)/dt`` (rad/s, ``d = 2 arccos|⟨·,·⟩|``) and the turned angle
    ``turned[m] = dt Σ_k d(q_{k+1}, q_k)/dt`` (rad) over the n_steps steps, the held states after convergence
    included (as differences of :func:`rollout`'s output would give them); ``n_done`` as there.

    With ``stop_at_failure``, stops at the first step where a start exceeds ``linear_limit``,
    ``angular_limit`` or its ``allowed_turn[m]`` (the turned angle only grows): the starts from there on
    are left at v_max = w_max = turned = 0, n_done = −1. Returns the number of starts measured (M when
    nothing failed or without ``stop_at_failure``)."""
    M = x0.shape[0]
    tw = np.empty(6)
    e_prev = np.empty(4)
    e_out = np.empty(4)
    dq = np.empty(4)
    tmp = np.empty(4)
    xb = np.empty(3)
    qb = np.empty(4)
    x_old = np.empty(3)
    q_old = np.empty(4)
    half = np.empty(3)
    x_lat = np.empty(3)
    t_roots = np.empty(len(k1))  # the inverse's roots at the previous state (inverse_position_from)
    for m in range(M):
        v_max[m] = 0.0
        w_max[m] = 0.0
        turned[m] = 0.0
        n_done[m] = -1
    for m in range(M):
        for i in range(3):
            xb[i] = x0[m, i]
        for i in range(4):
            qb[i] = q0[m, i]
        e_prev[0], e_prev[1], e_prev[2], e_prev[3] = 1.0, 0.0, 0.0, 0.0
        t_roots[:] = -1.0  # no previous state: Newton starts from the weights at x
        first = True
        failed = False
        total = 0.0
        for step in range(n_steps + 1):
            if _at_attractor(xb, qb, tol_pos, tol_rot):
                n_done[m] = step
            if step == n_steps or n_done[m] >= 0:
                # The held state: each remaining difference is x − x = 0 and d(q, q) (0 up to rounding).
                d = abs(qb[0] * qb[0] + qb[1] * qb[1] + qb[2] * qb[2] + qb[3] * qb[3])
                w_held = 2.0 * math.acos(min(d, 1.0))
                if n_steps > step:
                    total += (n_steps - step) * (w_held / dt)
                    w_max[m] = max(w_max[m], w_held / dt)
                break
            inverse_position_from(k1, c1, v1, w1, xb, x_lat, 1e-14, 60, t_roots)
            twist_at_latent(qb, k1, c1, v1, w1, k2, c2, v2, w2, P, v_lat, r0_l1, beta, max_feedback,
                            -1.0 if first else hysteresis, e_prev, tw, e_out, x_lat)
            first = False
            for i in range(4):
                e_prev[i] = e_out[i]
            for i in range(3):
                x_old[i] = xb[i]
            for i in range(4):
                q_old[i] = qb[i]
            _advance(xb, qb, tw, dt, 0.0, 0.0, half, dq, tmp)
            ex, ey, ez = xb[0] - x_old[0], xb[1] - x_old[1], xb[2] - x_old[2]
            v = math.sqrt(ex * ex + ey * ey + ez * ez) / dt
            d = abs(qb[0] * q_old[0] + qb[1] * q_old[1] + qb[2] * q_old[2] + qb[3] * q_old[3])
            w = 2.0 * math.acos(min(d, 1.0)) / dt
            total += w  # Σ w then × dt, as the sum of differences divided by dt would be
            v_max[m] = max(v_max[m], v)
            w_max[m] = max(w_max[m], w)
            if stop_at_failure and (v > linear_limit or w > angular_limit or total * dt > allowed_turn[m]):
                failed = True
                break
        turned[m] = total * dt
        if failed:
            return m + 1
    return M
