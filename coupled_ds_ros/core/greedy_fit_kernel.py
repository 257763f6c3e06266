"""The greedy fit of a pose diffeomorphism (docs/design.md §2.3), compiled: every iteration, its two 1-D width
searches and their cost evaluations in one call.

:func:`greedy_fit` is the loop of :func:`~coupled_ds_ros.core.diffeomorphism.fit_pose_diffeomorphism` (its
numpy version, ``diffeomorphism._greedy_numpy``, is kept as the reference and for machines without numba):
per iteration a translation step at the worst position mismatch and a rotation step at the worst
orientation mismatch, each with its width chosen by a bounded Brent search (:func:`brent_bounded`, the
algorithm of scipy's ``minimize_scalar(method="bounded")``) on the mean residual over the samples.
Everything is in units of the data's extent L (positions z / L, widths ρ L); scalar-first quaternions,
half-angle log/exp as in :mod:`coupled_ds_ros.core.quaternion`.

The two paths agree to rounding (numpy's vectorised ``exp`` and libm's differ in the last bit), not bit for
bit: a 1-D search whose cost is flat to 1e-16 may then pick another width within its tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.core._kernels import HAVE_NUMBA, NEGLIGIBLE_EXPONENT, jit

__all__ = ["HAVE_KERNEL", "brent_bounded", "greedy_fit", "pairwise_sum"]

HAVE_KERNEL = HAVE_NUMBA

_TRANSLATION_COST = 0
_ROTATION_COST = 1
#: √(2/e), the peak of ‖∇w‖/σ for w = exp(−σ² ‖y − c‖²) (as ``diffeomorphism._GRAD_W_PEAK``).
_GRAD_W_PEAK = math.sqrt(2.0 / math.e)
#: √(e/2), the invertibility bound of ρ ‖v‖ (as ``diffeomorphism.RHO_V_BOUND``).
_RHO_V_BOUND = math.sqrt(math.e / 2.0)


@jit
def _block_sum(a, lo, n):
    """Σ a[lo : lo + n] for n ≤ 128 in numpy's order: 8 running partial sums, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def pairwise_sum(a, lo, n):
    """Σ a[lo : lo + n] in numpy's pairwise order (blocks of ≤ 128 summed by :func:`_block_sum`, longer
    ranges split in two at a multiple of 8 below the middle), so a mean here rounds as ``np.mean`` does.

    Without recursion (numba's cache cannot hold a recursive function): one split inline, deeper ones by
    an explicit stack.
    """
    if n <= 128:
        return _block_sum(a, lo, n)
    n2 = n // 2
    n2 -= n2 % 8
    if n - n2 <= 128:
        return _block_sum(a, lo, n2) + _block_sum(a, lo + n2, n - n2)
    frame_lo = np.empty(64, dtype=np.int64)
    frame_n = np.empty(64, dtype=np.int64)
    frame_stage = np.empty(64, dtype=np.int64)  # 0: left half next, 1: right half next, 2: add them
    frame_left = np.empty(64)
    sp = 0
    frame_lo[0], frame_n[0], frame_stage[0] = lo, n, 0
    ret = 0.0
    while sp >= 0:
        f_lo, f_n, stage = frame_lo[sp], frame_n[sp], frame_stage[sp]
        if f_n <= 128:
            ret = _block_sum(a, f_lo, f_n)
            sp -= 1
            continue
        half = f_n // 2
        half -= half % 8
        if stage == 0:
            frame_stage[sp] = 1
            sp += 1
            frame_lo[sp], frame_n[sp], frame_stage[sp] = f_lo, half, 0
        elif stage == 1:
            frame_left[sp] = ret
            frame_stage[sp] = 2
            sp += 1
            frame_lo[sp], frame_n[sp], frame_stage[sp] = f_lo + half, f_n - half, 0
        else:
            ret = frame_left[sp] + ret
            sp -= 1
    return ret


@jit
def _qexp_weighted(w, u, out):
    """``exp(w u)`` (half-angle), with sin(n)/n as numpy's ``sinc(n/π)`` computes it."""
    ux, uy, uz = w * u[0], w * u[1], w * u[2]
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    y = math.pi * (n / math.pi) if n != 0.0 else math.pi * 1.0e-20
    s = math.sin(y) / y
    out[0] = math.cos(n)
    out[1] = s * ux
    out[2] = s * uy
    out[3] = s * uz


@jit
def _rotated_distance(w, u, qc, tgt_q, i, r):
    """``d(tgt_q[i], exp(w u) ⊗ qc[i])`` = 2 arccos|⟨·,·⟩| (full angle, rad)."""
    _qexp_weighted(w, u, r)
    a0, a1, a2, a3 = r[0], r[1], r[2], r[3]
    b0, b1, b2, b3 = qc[i, 0], qc[i, 1], qc[i, 2], qc[i, 3]
    m0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    m1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    m2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    m3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    d = abs(tgt_q[i, 0] * m0 + tgt_q[i, 1] * m1 + tgt_q[i, 2] * m2 + tgt_q[i, 3] * m3)
    return 2.0 * math.acos(min(d, 1.0))


@jit
def _cost(mode, width, d2, vec, cur, tgt, base, tmp, r):
    """The mean residual over the N samples after one step of width ``width`` centred where ``d2`` (N,)
    holds the squared distances: mode 0, translation ``vec`` of the positions ``cur`` (N, 3) towards
    ``tgt`` (N, 3), mean ‖tgt − (cur + e^{−ρ² d2} vec)‖; mode 1, rotation log ``vec`` of the orientations
    ``cur`` (N, 4) towards ``tgt`` (N, 4), mean d(tgt, exp(e^{−σ² d2} vec) ⊗ cur).

    ``base`` (N,) holds the residuals without the step (weight 0); a sample where the exponent exceeds
    ``NEGLIGIBLE_EXPONENT`` (weight below 2e-22) takes it instead of being evaluated."""
    n = d2.shape[0]
    nw2 = -width * width
    cut = -NEGLIGIBLE_EXPONENT
    if mode == _TRANSLATION_COST:
        for i in range(n):
            if nw2 * d2[i] < cut:
                tmp[i] = base[i]
                continue
            w = math.exp(nw2 * d2[i])
            ex = tgt[i, 0] - (cur[i, 0] + w * vec[0])
            ey = tgt[i, 1] - (cur[i, 1] + w * vec[1])
            ez = tgt[i, 2] - (cur[i, 2] + w * vec[2])
            tmp[i] = math.sqrt(ex * ex + ey * ey + ez * ez)
    else:
        for i in range(n):
            if nw2 * d2[i] < cut:
                tmp[i] = base[i]
            else:
                tmp[i] = _rotated_distance(math.exp(nw2 * d2[i]), vec, cur, tgt, i, r)
    return pairwise_sum(tmp, 0, n) / n


@jit
def brent_bounded(mode, low, high, xatol, d2, vec, cur, tgt, base, tmp, r):
    """argmin of :func:`_cost` over the width in [low, high]: Brent's bounded method (golden section with
    parabolic steps, as scipy's ``minimize_scalar(method="bounded", options={"xatol": xatol})``, 500
    evaluations at most), then the bounds themselves if strictly better. ``high ≤ low`` gives ``high``."""
    if high <= low:
        return high
    sqrt_eps = math.sqrt(2.2e-16)
    golden_mean = 0.5 * (3.0 - math.sqrt(5.0))
    a, b = low, high
    fulc = a + golden_mean * (b - a)
    nfc, xf = fulc, fulc
    rat = 0.0
    e = 0.0
    x = xf
    fx = _cost(mode, x, d2, vec, cur, tgt, base, tmp, r)
    num = 1
    ffulc = fx
    fnfc = fx
    xm = 0.5 * (a + b)
    tol1 = sqrt_eps * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > (tol2 - 0.5 * (b - a)):
        golden = True
        if abs(e) > tol1:  # a parabolic fit through the three best points
            golden = False
            rr = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * rr
            q = 2.0 * (q - rr)
            if q > 0.0:
                p = -p
            q = abs(q)
            rr = e
            e = rat
            if abs(p) < abs(0.5 * q * rr) and p > q * (a - xf) and p < q * (b - xf):
                rat = (p + 0.0) / q
                x = xf + rat
                if (x - a) < tol2 or (b - x) < tol2:
                    d = xm - xf
                    si = (1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0)) + (1.0 if d == 0.0 else 0.0)
                    rat = tol1 * si
            else:
                golden = True
        if golden:
            if xf >= xm:
                e = a - xf
            else:
                e = b - xf
            rat = golden_mean * e
        si = (1.0 if rat > 0.0 else (-1.0 if rat < 0.0 else 0.0)) + (1.0 if rat == 0.0 else 0.0)
        x = xf + si * max(abs(rat), tol1)
        fu = _cost(mode, x, d2, vec, cur, tgt, base, tmp, r)
        num += 1
        if fu <= fx:
            if x >= xf:
                a = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = x, fu
        else:
            if x < xf:
                a = x
            else:
                b = x
            if fu <= fnfc or nfc == xf:
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = x, fu
            elif fu <= ffulc or fulc == xf or fulc == nfc:
                fulc, ffulc = x, fu
        xm = 0.5 * (a + b)
        tol1 = sqrt_eps * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= 500:
            break
    best = xf
    f_best = _cost(mode, best, d2, vec, cur, tgt, base, tmp, r)
    for cand in (low, high):
        f_cand = _cost(mode, cand, d2, vec, cur, tgt, base, tmp, r)
        if f_cand < f_best:
            best, f_best = cand, f_cand
    return best


@jit
def _distance_rows(p, q, out):
    for i in range(p.shape[0]):
        d = abs(p[i, 0] * q[i, 0] + p[i, 1] * q[i, 1] + p[i, 2] * q[i, 2] + p[i, 3] * q[i, 3])
        out[i] = 2.0 * math.acos(min(d, 1.0))


@jit
def _max_first(a):
    """(index of the first maximum, the maximum), as ``np.argmax``."""
    k = 0
    for i in range(1, a.shape[0]):
        if a[i] > a[k]:
            k = i
    return k, a[k]


@jit
def greedy_fit(
    z, y_t, qc, tgt_q, translate, iterations, beta, orientation_fraction, margin, tol_position, tol_rotation,
    max_orientation_gradient, min_width, max_width, kind, center, vector, width, history,
):  # fmt: skip
    """The greedy iterations in units of L (module doc), updating the current positions ``z`` (N, 3) and
    orientations ``qc`` (N, 4) in place towards ``y_t`` (N, 3), ``tgt_q`` (N, 4).

    Each iteration, unless both max errors are within tolerance:

    - (``translate``) at the worst position error m: ``c = z_m``, ``v = β (y_m − z_m)``,
      ``ρ ∈ [min(min_width, ρ_max), ρ_max]``, ``ρ_max = min(μ √(e/2)/‖v‖, max_width)`` (the invertibility
      margin), minimising the mean position error; then ``z ← z + e^{−ρ² ‖z − c‖²} v``;
    - at the worst orientation error n: ``p = z_n``, ``u = f log(tgt_n ⊗ q̄c_n)`` (θ = 2‖u‖),
      ``σ ≤ min(max_orientation_gradient/(θ √(2/e)), max_width)``, minimising the mean angle error; then
      ``qc ← exp(e^{−σ² ‖z − p‖²} u) ⊗ qc``.

    The steps go to ``kind`` (0 translation, 1 rotation), ``center``, ``vector``, ``width`` (rows of
    capacity 2 · iterations), ``(max position error, max angle error)`` before each iteration to
    ``history`` (iterations + 1, 2), both in units of L and rad. Returns (steps, history rows, iterations
    that added steps).
    """
    n = z.shape[0]
    pos_err = np.empty(n)
    rot_err = np.empty(n)
    d2 = np.empty(n)
    tmp = np.empty(n)
    r = np.empty(4)
    vec = np.empty(3)
    n_steps = 0
    n_hist = 0
    done_iterations = 0
    for _ in range(iterations):
        for i in range(n):
            ex, ey, ez = y_t[i, 0] - z[i, 0], y_t[i, 1] - z[i, 1], y_t[i, 2] - z[i, 2]
            pos_err[i] = math.sqrt(ex * ex + ey * ey + ez * ez)
        _distance_rows(tgt_q, qc, rot_err)
        m, pos_max = _max_first(pos_err)
        k_rot, rot_max = _max_first(rot_err)
        history[n_hist, 0] = pos_max
        history[n_hist, 1] = rot_max
        n_hist += 1
        pos_done = (not translate) or pos_max <= tol_position
        rot_done = rot_max <= tol_rotation
        if pos_done and rot_done:
            break
        done_iterations += 1
        if not pos_done:
            c0, c1, c2 = z[m, 0], z[m, 1], z[m, 2]
            vec[0] = beta * (y_t[m, 0] - z[m, 0])
            vec[1] = beta * (y_t[m, 1] - z[m, 1])
            vec[2] = beta * (y_t[m, 2] - z[m, 2])
            nv = math.sqrt(vec[0] * vec[0] + vec[1] * vec[1] + vec[2] * vec[2])
            rho_max = min(margin * _RHO_V_BOUND / max(nv, 1e-300), max_width)
            for i in range(n):
                dx, dy, dz = z[i, 0] - c0, z[i, 1] - c1, z[i, 2] - c2
                d2[i] = dx * dx + dy * dy + dz * dz
            rho = brent_bounded(_TRANSLATION_COST, min(min_width, rho_max), rho_max, 1e-3 * rho_max,
                                d2, vec, z, y_t, pos_err, tmp, r)  # fmt: skip
            nw2 = -rho * rho
            for i in range(n):
                w = math.exp(nw2 * d2[i])
                for k in range(3):
                    z[i, k] = z[i, k] + w * vec[k]
            kind[n_steps] = 0
            center[n_steps, 0], center[n_steps, 1], center[n_steps, 2] = c0, c1, c2
            vector[n_steps, 0], vector[n_steps, 1], vector[n_steps, 2] = vec[0], vec[1], vec[2]
            width[n_steps] = rho
            n_steps += 1
        # Translations do not turn: the orientation errors are those measured above.
        if rot_max > tol_rotation:
            p0, p1, p2 = z[k_rot, 0], z[k_rot, 1], z[k_rot, 2]
            # log(tgt ⊗ q̄c), canonical (w ≥ 0 first), or the power would rotate the long way round.
            a0, a1, a2, a3 = tgt_q[k_rot, 0], tgt_q[k_rot, 1], tgt_q[k_rot, 2], tgt_q[k_rot, 3]
            b0, b1, b2, b3 = qc[k_rot, 0], -qc[k_rot, 1], -qc[k_rot, 2], -qc[k_rot, 3]
            e0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
            e1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
            e2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
            e3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
            if e0 < 0.0:
                e0, e1, e2, e3 = -e0, -e1, -e2, -e3
            nvq = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
            ang = math.atan2(nvq, e0)
            scale = ang / max(nvq, 1e-12) if nvq > 1e-12 else 1.0 / max(e0, 1e-12)
            vec[0] = scale * e1 * orientation_fraction
            vec[1] = scale * e2 * orientation_fraction
            vec[2] = scale * e3 * orientation_fraction
            theta = 2.0 * math.sqrt(vec[0] * vec[0] + vec[1] * vec[1] + vec[2] * vec[2])
            if theta > 1e-12:
                sigma_max = min(max_orientation_gradient / (theta * _GRAD_W_PEAK), max_width)
                for i in range(n):
                    dx, dy, dz = z[i, 0] - p0, z[i, 1] - p1, z[i, 2] - p2
                    d2[i] = dx * dx + dy * dy + dz * dz
                sigma = brent_bounded(_ROTATION_COST, min(min_width, sigma_max), sigma_max, 1e-3 * sigma_max,
                                      d2, vec, qc, tgt_q, rot_err, tmp, r)  # fmt: skip
                nw2 = -sigma * sigma
                for i in range(n):
                    _qexp_weighted(math.exp(nw2 * d2[i]), vec, r)
                    b0, b1, b2, b3 = qc[i, 0], qc[i, 1], qc[i, 2], qc[i, 3]
                    qc[i, 0] = r[0] * b0 - r[1] * b1 - r[2] * b2 - r[3] * b3
                    qc[i, 1] = r[0] * b1 + r[1] * b0 + r[2] * b3 - r[3] * b2
                    qc[i, 2] = r[0] * b2 - r[1] * b3 + r[2] * b0 + r[3] * b1
                    qc[i, 3] = r[0] * b3 + r[1] * b2 - r[2] * b1 + r[3] * b0
                kind[n_steps] = 1
                center[n_steps, 0], center[n_steps, 1], center[n_steps, 2] = p0, p1, p2
                vector[n_steps, 0], vector[n_steps, 1], vector[n_steps, 2] = vec[0], vec[1], vec[2]
                width[n_steps] = sigma
                n_steps += 1
    return n_steps, n_hist, done_iterations

