"""The statistics of :class:`~coupled_ds_ros.control.rest_hold.RestHold`'s window in one compiled call.

Per Vicon sample the rest hold needs, over the window's n poses (positions m, unit quaternions
scalar-first ``[w, x, y, z]``): the mean position and the mean orientation (the quaternions flipped to the
newest one's hemisphere, summed, normalised), the largest distance and rotation angle of a pose from that
mean, and how far the means of the window's older and newer halves lie apart (m, rad). In numpy these are
~30 small calls, ~200 µs per sample at 200 Hz; compiled, a few µs. :func:`move_hold` moves the held pose
toward the mean (the deadband re-centre and the slow walk inside it). Without numba the same loops run as
plain Python (correct, slow): :data:`HAVE_KERNEL` says which.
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


__all__ = ["HAVE_KERNEL", "move_hold", "warm", "window_stats"]


@_jit
def _angle(a0, a1, a2, a3, b0, b1, b2, b3):
    """Rotation angle between two unit quaternions (rad): 2 acos |⟨a, b⟩|."""
    d = abs(a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3)
    return 2.0 * math.acos(min(d, 1.0))


@_jit
def window_stats(ps, qs, out_p, out_q):
    """Statistics of the poses ``ps`` (n, 3) m, ``qs`` (n, 4) wxyz, oldest first (n ≥ 2).

    Writes the mean position into ``out_p`` (3,) and the mean orientation into ``out_q`` (4,); returns
    ``(max ‖p_i − p̄‖ m, max angle(q_i, q̄) rad, ‖p̄_new − p̄_old‖ m, angle(q̄_new, q̄_old) rad)`` with the
    halves split at ``n // 2`` (old: the first ``n // 2`` poses).
    """
    n = ps.shape[0]
    half = n // 2
    r0, r1, r2, r3 = qs[n - 1, 0], qs[n - 1, 1], qs[n - 1, 2], qs[n - 1, 3]  # the hemisphere of the newest
    po = np.zeros(3)
    pn = np.zeros(3)
    qo = np.zeros(4)
    qn = np.zeros(4)
    for i in range(n):
        s = 1.0 if qs[i, 0] * r0 + qs[i, 1] * r1 + qs[i, 2] * r2 + qs[i, 3] * r3 >= 0.0 else -1.0
        if i < half:
            for k in range(3):
                po[k] += ps[i, k]
            for k in range(4):
                qo[k] += s * qs[i, k]
        else:
            for k in range(3):
                pn[k] += ps[i, k]
            for k in range(4):
                qn[k] += s * qs[i, k]
    for k in range(3):
        out_p[k] = (po[k] + pn[k]) / n
    nm = 0.0
    no = 0.0
    nn = 0.0
    for k in range(4):
        out_q[k] = qo[k] + qn[k]
        nm += out_q[k] * out_q[k]
        no += qo[k] * qo[k]
        nn += qn[k] * qn[k]
    nm, no, nn = math.sqrt(nm), math.sqrt(no), math.sqrt(nn)
    for k in range(4):
        out_q[k] /= nm
        qo[k] /= no
        qn[k] /= nn
    max_p = 0.0
    max_q = 0.0
    for i in range(n):
        d = 0.0
        for k in range(3):
            e = ps[i, k] - out_p[k]
            d += e * e
        max_p = max(max_p, math.sqrt(d))
        max_q = max(max_q, _angle(qs[i, 0], qs[i, 1], qs[i, 2], qs[i, 3], out_q[0], out_q[1], out_q[2], out_q[3]))
    d = 0.0
    for k in range(3):
        e = pn[k] / (n - half) - po[k] / half
        d += e * e
    return max_p, max_q, math.sqrt(d), _angle(qn[0], qn[1], qn[2], qn[3], qo[0], qo[1], qo[2], qo[3])


@_jit
def move_hold(hold_p, hold_q, mean_p, mean_q, deadband_m, deadband_rad, step_m, step_rad):
    """The held pose (``hold_p`` m, ``hold_q`` wxyz, changed in place) after one sample: set to the mean when
    that lies beyond the deadband (``deadband_m`` or ``deadband_rad``; returns True), else moved toward it
    by at most ``step_m`` and turned toward it by at most ``step_rad`` (a slerp; returns False)."""
    d = 0.0
    for k in range(3):
        e = mean_p[k] - hold_p[k]
        d += e * e
    d = math.sqrt(d)
    dot = hold_q[0] * mean_q[0] + hold_q[1] * mean_q[1] + hold_q[2] * mean_q[2] + hold_q[3] * mean_q[3]
    theta = 2.0 * math.acos(min(abs(dot), 1.0))  # rotation angle hold → mean, rad
    if d > deadband_m or theta > deadband_rad:
        for k in range(3):
            hold_p[k] = mean_p[k]
        for k in range(4):
            hold_q[k] = mean_q[k]
        return True
    if d <= step_m:
        for k in range(3):
            hold_p[k] = mean_p[k]
    else:
        for k in range(3):
            hold_p[k] += (mean_p[k] - hold_p[k]) * (step_m / d)
    sign = 1.0 if dot >= 0.0 else -1.0
    if theta <= step_rad:
        for k in range(4):
            hold_q[k] = sign * mean_q[k]
    else:  # slerp by the fraction step/θ of the way (quaternion-space angle θ/2)
        half = 0.5 * theta
        t = step_rad / theta
        a = math.sin((1.0 - t) * half) / math.sin(half)
        b = math.sin(t * half) / math.sin(half)
        n = 0.0
        for k in range(4):
            hold_q[k] = a * hold_q[k] + b * sign * mean_q[k]
            n += hold_q[k] * hold_q[k]
        n = math.sqrt(n)
        for k in range(4):
            hold_q[k] /= n
    return False


def warm() -> None:
    """Compile (or load from numba's cache) the kernel outside any callback."""
    ps = np.zeros((4, 3))
    qs = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (4, 1))
    window_stats(ps, qs, np.zeros(3), np.zeros(4))
    move_hold(np.zeros(3), qs[0].copy(), np.zeros(3), qs[0].copy(), 0.002, 0.01, 1e-5, 1e-4)
