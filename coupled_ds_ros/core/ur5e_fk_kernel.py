"""The UR5e's TCP pose and frame Jacobian in one compiled call, exact for the loaded URDF.

:meth:`~coupled_ds_ros.core.kinematics.ArmKinematics.fk_and_jacobian` runs every control tick. Through
Pinocchio it costs 4-7 µs on a busy 2-core machine, most of it on the Python side (the frame placement's
accessors and the rotation → quaternion conversion), not in the kinematics (the Jacobian alone: ~0.9 µs);
this kernel does the whole pass, quaternion included, in one call of 1.4-2 µs (benchmarks/fk_cost.py).

The chain is not the rounded DH table: it is read from the model (``ArmKinematics`` builds it from the
Pinocchio model of the URDF, :func:`~coupled_ds_ros.core.kinematics.revolute_chain`), so the kernel is
exact for whatever URDF was loaded (a calibrated ``robot_description`` too). It is a product of fixed
placements and rotations about each joint's axis, which covers any serial chain of revolute joints about
fixed axes: the UR5e of ``urdf/ur5e.urdf`` (every axis its link's z) and the UR arms of example-robot-data
(some axes y) alike.

Frames and units: everything is in the arm's base frame (``ArmKinematics``' ``base_frame``, ``base_link`` by
default: the chain's first row places the first joint in it), positions in m, angles in rad,
quaternions scalar-first ``[w, x, y, z]``. The Jacobian's rows are ``[v; ω]``: the linear velocity of the
TCP point and the angular velocity, both expressed in the base frame (Pinocchio's
``LOCAL_WORLD_ALIGNED``), per rad/s of each joint.

Rotations are composed as quaternions with the package's one Hamilton product
(:func:`~coupled_ds_ros.core.quaternion.hamilton`), so no rotation → quaternion conversion runs per call.
Without numba :data:`HAVE_KERNEL` is false: the same function runs as plain Python (correct, slower than
Pinocchio) and ``ArmKinematics`` keeps Pinocchio. Agreement with Pinocchio: test/test_ur5e_fk_kernel.py.
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.core import _kernels, quaternion

HAVE_KERNEL = _kernels.HAVE_NUMBA
_jit = _kernels.jit
_hamilton = _jit(quaternion.hamilton)
_rotate = _jit(quaternion.rotate_components)

#: Columns of a chain row: the placement's rotation as a quaternion [w, x, y, z] (0:4), its translation
#: in m (4:7), the joint's unit axis in the joint's own frame (7:10).
CHAIN_COLUMNS = 10


@_jit
def fk_jacobian(q_rad, chain, p_out, quat_out, J_out):
    """TCP pose and frame Jacobian of the serial revolute chain ``chain`` at ``q_rad``, written in place.

    Args:
        q_rad: joint positions (n,), rad, in chain order.
        chain: (n + 1, :data:`CHAIN_COLUMNS`). Row ``i < n``: joint ``i``'s frame at zero angle in the frame
            of joint ``i − 1`` (row 0: in the base frame), and joint ``i``'s unit axis in its own frame.
            Row ``n``: the TCP in the frame of joint ``n − 1`` (axis columns unused).
        p_out: (3,) ← the TCP position in the base frame, m.
        quat_out: (4,) ← the TCP orientation in the base frame, ``[w, x, y, z]`` with ``w ≥ 0``.
        J_out: (6, n) ← the frame Jacobian, rows ``[v; ω]`` in the base frame (``LOCAL_WORLD_ALIGNED``).

    The outputs are filled by the caller's arrays rather than returned: numba's boxing of a returned array
    costs ~0.6 µs each, more than the kinematics.

    Raises:
        ValueError: an array of the wrong size (numba does not check indices: it would read or write past it).
    """
    n = q_rad.shape[0]
    if chain.shape[0] != n + 1 or J_out.shape[0] != 6 or J_out.shape[1] != n or p_out.shape[0] != 3 \
            or quat_out.shape[0] != 4:
        raise ValueError("fk_jacobian: q (n,), chain (n + 1, 10), p (3,), quat (4,), J (6, n) needed")
    # The running frame: orientation (w, x, y, z) and origin (ox, oy, oz) in the base frame.
    w, x, y, z = 1.0, 0.0, 0.0, 0.0
    ox, oy, oz = 0.0, 0.0, 0.0
    for i in range(n):
        tx, ty, tz = _rotate(w, x, y, z, chain[i, 4], chain[i, 5], chain[i, 6])
        ox, oy, oz = ox + tx, oy + ty, oz + tz
        w, x, y, z = _hamilton(w, x, y, z, chain[i, 0], chain[i, 1], chain[i, 2], chain[i, 3])
        # The axis in the base frame: the joint's own rotation leaves it where it is, so before it is fine.
        ax, ay, az = _rotate(w, x, y, z, chain[i, 7], chain[i, 8], chain[i, 9])
        J_out[3, i], J_out[4, i], J_out[5, i] = ax, ay, az
        J_out[0, i], J_out[1, i], J_out[2, i] = ox, oy, oz  # the joint's origin, until the TCP is known
        half = 0.5 * q_rad[i]
        s = math.sin(half)
        w, x, y, z = _hamilton(w, x, y, z, math.cos(half), s * chain[i, 7], s * chain[i, 8], s * chain[i, 9])
    tx, ty, tz = _rotate(w, x, y, z, chain[n, 4], chain[n, 5], chain[n, 6])
    px, py, pz = ox + tx, oy + ty, oz + tz
    w, x, y, z = _hamilton(w, x, y, z, chain[n, 0], chain[n, 1], chain[n, 2], chain[n, 3])
    # Unit to rounding whatever the chain's length; w ≥ 0 as ArmKinematics reports it.
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        norm = -norm
    quat_out[0], quat_out[1], quat_out[2], quat_out[3] = w / norm, x / norm, y / norm, z / norm
    p_out[0], p_out[1], p_out[2] = px, py, pz
    for i in range(n):
        # v_i = a_i × (p − o_i): the TCP point's velocity for a unit rate of joint i.
        rx, ry, rz = px - J_out[0, i], py - J_out[1, i], pz - J_out[2, i]
        ax, ay, az = J_out[3, i], J_out[4, i], J_out[5, i]
        J_out[0, i] = ay * rz - az * ry
        J_out[1, i] = az * rx - ax * rz
        J_out[2, i] = ax * ry - ay * rx


def warm() -> None:
    """Compile (or load from numba's cache) the kernel outside any control tick."""
    if not HAVE_KERNEL:
        return
    chain = np.zeros((7, CHAIN_COLUMNS))
    chain[:, 0] = 1.0
    chain[:6, 9] = 1.0
    fk_jacobian(np.zeros(6), chain, np.empty(3), np.empty(4), np.empty((6, 6)))
