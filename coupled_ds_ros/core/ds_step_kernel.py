"""One DS control tick in one compiled call: the frame maths around the coupled-DS twist (docs/design.md §2.6, §2.8).

What :meth:`~coupled_ds_ros.control.ds_controller.DsController.step` does between its input checks and its
state decision, with the same formulas in the same order:

    attractor p_A = p_G − R(q_G) [0, 0, standoff]
    x′ = R_Gᵀ (p_E − p_A), q′ = q̄_G ⊗ q_E                     (frames.pose_in_grasp_frame)
    (ẋ′, ω′) = DS(x′, q′)                                       (_kernels.ds_twist, the evaluator's state)
    one factor: ‖ẋ′‖ ≤ v̄, ‖ω′‖ ≤ ω̄; feedforward the same      (coupled_ds.limit_twist)
    v_E = R_G ẋ′ + v_G + ω_G × (p_E − p_A), ω_E = R_G ω′ + ω_G (frames.twist_to_base)

In Python these are ~15 small numpy calls, ~45 µs of a tick paced at 1 kHz (cold caches); compiled, one
call around the DS kernel. Without numba :data:`HAVE_KERNEL` is false and the controller keeps its Python
path. Agreement with that path: test/test_ds_step_kernel.py.
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.core import _kernels, quaternion

HAVE_KERNEL = _kernels.HAVE_NUMBA
_jit = _kernels.jit
_rotate = _jit(quaternion.rotate_components)
_hamilton = _jit(quaternion.hamilton)
_ds_twist = _kernels.ds_twist


@_jit
def _limit_factor(vx, vy, vz, wx, wy, wz, max_linear, max_angular):
    """The one factor of ``coupled_ds.limit_twist`` for the twist [v, ω]."""
    nl = math.sqrt(vx * vx + vy * vy + vz * vz)
    na = math.sqrt(wx * wx + wy * wy + wz * wz)
    factor = 1.0
    if nl > max_linear:
        factor = max_linear / nl
    if na * factor > max_angular:
        factor = max_angular / na
    return factor


@_jit
def ds_step(p_E, q_E, p_G, q_G, standoff_m, args, hysteresis, e_prev, e_out, latent, ds_out,
            max_linear, max_angular, feedforward, v_G, w_G, max_ff_linear, max_ff_angular, twist, rel):  # fmt: skip
    """The base-frame twist into ``twist`` (6,), the relative pose ``[x′ (3), q′ (4)]`` into ``rel``.

    ``args``: the DS kernel arguments (``TwistEvaluator.kernel_args``); ``hysteresis`` < 0: canonical log (a
    fresh evaluator); ``e_prev``/``e_out``: the evaluator's error-sign memory (the caller copies e_out to
    e_prev); ``latent``: Φ1⁻¹ of the pose; ``ds_out``: the DS twist in G (6,). ``feedforward`` false: v_G,
    ω_G are taken as zero. Returns ``twist·twist`` (non-finite when the twist is).
    """
    gw, gx, gy, gz = q_G[0], q_G[1], q_G[2], q_G[3]
    if standoff_m > 0.0:
        ox, oy, oz = _rotate(gw, gx, gy, gz, 0.0, 0.0, standoff_m)
        ax, ay, az = p_G[0] - ox, p_G[1] - oy, p_G[2] - oz
    else:
        ax, ay, az = p_G[0], p_G[1], p_G[2]
    rx, ry, rz = p_E[0] - ax, p_E[1] - ay, p_E[2] - az
    x0, x1, x2 = _rotate(gw, -gx, -gy, -gz, rx, ry, rz)
    q0, q1, q2, q3 = _hamilton(gw, -gx, -gy, -gz, q_E[0], q_E[1], q_E[2], q_E[3])
    rel[0], rel[1], rel[2], rel[3], rel[4], rel[5], rel[6] = x0, x1, x2, q0, q1, q2, q3
    _ds_twist(rel[:3], rel[3:], *args, hysteresis, e_prev, ds_out, e_out, latent)
    f = _limit_factor(ds_out[0], ds_out[1], ds_out[2], ds_out[3], ds_out[4], ds_out[5], max_linear, max_angular)
    dvx, dvy, dvz = ds_out[0] * f, ds_out[1] * f, ds_out[2] * f
    dwx, dwy, dwz = ds_out[3] * f, ds_out[4] * f, ds_out[5] * f
    vx = vy = vz = wx = wy = wz = 0.0
    if feedforward:
        g = _limit_factor(v_G[0], v_G[1], v_G[2], w_G[0], w_G[1], w_G[2], max_ff_linear, max_ff_angular)
        vx, vy, vz = v_G[0] * g, v_G[1] * g, v_G[2] * g
        wx, wy, wz = w_G[0] * g, w_G[1] * g, w_G[2] * g
    bx, by, bz = _rotate(gw, gx, gy, gz, dvx, dvy, dvz)
    cx, cy, cz = _rotate(gw, gx, gy, gz, dwx, dwy, dwz)
    twist[0] = bx + vx + (wy * rz - wz * ry)
    twist[1] = by + vy + (wz * rx - wx * rz)
    twist[2] = bz + vz + (wx * ry - wy * rx)
    twist[3], twist[4], twist[5] = cx + wx, cy + wy, cz + wz
    total = 0.0
    for i in range(6):
        total += twist[i] * twist[i]
    return total


def warm(args: tuple) -> None:
    """Compile (or load from numba's cache) for these DS arguments, outside any control tick."""
    z3, z4, z6 = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(6)
    ds_step(np.array([0.1, 0.0, 0.0]), z4, z3, z4, 0.01, args, -1.0, z4.copy(), np.zeros(4), np.zeros(3),
            np.zeros(6), 1.0, 1.0, True, z3, z3, 1.0, 1.0, z6.copy(), np.zeros(7))  # fmt: skip
