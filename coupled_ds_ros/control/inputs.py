"""The one input policy of the package: what a pose, a twist, a frame and a stamp must be to be used.

Every node and every control object checks its inputs here, with the same rules (docs/design.md §4):

- **pose** (position m, quaternion scalar-first ``[w, x, y, z]``): :func:`check_pose` — the Vicon rules of
  :func:`~coupled_ds_ros.control.target_tracker.validate_pose` (finite, occlusion sentinels, non-zero
  quaternion within ``unit_tolerance`` of unit norm, then normalised), for the Vicon input and for the
  package's own target and TCP poses alike;
- **twist** (``[v m/s, ω rad/s]`` in the base frame): :func:`check_twist` — finite, and not faster than
  what any part of this loop would ever ask (a corrupt or foreign message);
- **frame**: :func:`check_frame` — ``header.frame_id`` equals the expected frame; an empty frame is refused
  (a message that does not say its frame cannot be trusted to be in ours);
- **stamp**: :func:`check_stamp` — within ``max_skew_s`` of the receiver's clock (past or future); a zero
  stamp only where the source is declared unstamped;
- **freshness**: :func:`is_fresh` — judged on the receiver's own clock at receipt, never on the sender's
  stamp (a sender with a wrong clock cannot keep an input alive).

Each check returns ``None`` when the input is usable, else a short reason for logs and status.
No ROS imports: the nodes convert messages to arrays first (``ros/conversions.py``).
"""

from __future__ import annotations

import math

import numpy as np

from coupled_ds_ros.control.target_tracker import DropReason, PoseCheck, judge_stamp, validate_pose

#: |‖q‖ − 1| above this drops a pose (a corrupted message, not rounding); below, q is normalised.
QUAT_NORM_TOLERANCE = 0.05


def check_pose(p: np.ndarray, q_wxyz: np.ndarray, unit_tolerance: float = QUAT_NORM_TOLERANCE) -> PoseCheck:
    """Validate and normalise one pose; ``PoseCheck.reason`` says why it is unusable (see module docstring)."""
    return validate_pose(p, q_wxyz, unit_tolerance)


def check_twist(twist: np.ndarray, max_linear_m_s: float, max_angular_rad_s: float) -> str | None:
    """Why a twist ``[v (3) m/s, ω (3) rad/s]`` cannot be followed (non-finite, absurdly fast), or None."""
    if not math.isfinite(float(twist @ twist)):
        return "non-finite"
    v = math.sqrt(float(twist[:3] @ twist[:3]))
    w = math.sqrt(float(twist[3:] @ twist[3:]))
    if v > max_linear_m_s or w > max_angular_rad_s:
        return f"absurd ({v:.3g} m/s, {w:.3g} rad/s; limits {max_linear_m_s:g} m/s, {max_angular_rad_s:g} rad/s)"
    return None


def check_frame(frame_id: str, expected: str) -> str | None:
    """Why a message's ``header.frame_id`` is not the expected frame, or None."""
    if frame_id == expected:
        return None
    if not frame_id:
        return f"no frame_id (expected {expected!r})"
    return f"in frame {frame_id!r}, expected {expected!r}"


def check_stamp(stamp_s: float, now_s: float, max_skew_s: float, allow_unstamped: bool = False) -> str | None:
    """Why a header stamp (s) cannot be trusted on a receiver whose clock reads ``now_s`` (s), or None.

    The rule is :func:`~coupled_ds_ros.control.target_tracker.judge_stamp`'s (one rule for every input):
    a zero stamp is refused unless ``allow_unstamped`` (a source that has no clock); a stamp further than
    ``max_skew_s`` from ``now_s`` is refused. This phrases the reason, with the stamp's age.
    """
    _, reason = judge_stamp(now_s, stamp_s, max_skew_s, allow_unstamped)
    if reason is None:
        return None
    if reason is DropReason.UNSTAMPED:
        return "unstamped (header stamp 0)"
    when = "in the future" if reason is DropReason.STAMP_IN_FUTURE else "old"
    return f"stamp {abs(now_s - stamp_s):.3f} s {when} (limit {max_skew_s:g} s)"


def is_fresh(received_s: float | None, now_s: float, timeout_s: float) -> bool:
    """An input received at ``received_s`` (s, receiver's clock; None = never) is fresh at ``now_s``.

    Fresh while ``now_s − received_s ≤ timeout_s``: it goes stale in exactly the first cycle past the timeout.
    (One nanosecond of slack, the resolution of ROS time, absorbs the rounding of float seconds.)
    """
    return received_s is not None and now_s - received_s <= timeout_s + 1e-9
