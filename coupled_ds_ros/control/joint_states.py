"""Arm joint positions from ``/joint_states`` messages, merged by joint name (docs/design.md §3, §4). No ROS imports.

Real graphs publish several JointState streams on one topic (the UR driver's broadcaster, a gripper's
broadcaster, ``joint_state_publisher``), in any order, each with its own name list. So:

- a message is read **by name**: positions of the arm joints it names replace the held ones;
- a message that names **none** of the arm joints (a gripper broadcaster) changes nothing and is no
  error;
- a message with duplicate names, fewer positions than names, or a non-finite arm position is
  **rejected** (the reason is returned; the held positions are dropped, so the arm stops until a good
  message arrives);
- a message that repeats the previous stamp of its stream (same name list) is a frozen stream: its
  positions are kept but it does not refresh their age;
- a message whose arm positions jumped further from the held ones than the arm can move in the time
  between them (``max_speed_rad_s`` × Δt + ``jump_slack_rad``, Δt from the stamps) is **rejected**: that
  is a second source on the topic (a forgotten ``joint_state_publisher`` at zeros, a replayed bag), not
  the arm;
- the arm positions are fresh while **every** arm joint was updated within the timeout (on the
  receiver's clock, ``now_s`` in s).

The measured joint velocity (rad/s) is the difference of consecutive complete position sets over their
stamp (or receipt) interval; the IK supervisor compares it with what it commanded.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class JointStateFault(enum.Enum):
    """Why a JointState message was rejected (the kind; :class:`JointStateRejection` has the details)."""

    DUPLICATE_NAMES = "duplicate joint names"
    MISSING_POSITIONS = "fewer positions than names"
    NON_FINITE = "non-finite position"
    SECOND_SOURCE = "positions jumped further than the arm can move"  # another publisher on the topic


@dataclass(frozen=True)
class JointStateRejection:
    """A rejected JointState: ``kind`` for decisions, ``text`` (the values involved) for people."""

    kind: JointStateFault
    text: str

    def __str__(self) -> str:
        return self.text


class JointStateMerger:
    """Holds the latest arm joint positions (rad, in ``joint_names`` order) and when each arrived.

    Args:
        joint_names: the arm joints, in the order the positions are returned.
    """

    def __init__(self, joint_names: Sequence[str], max_speed_rad_s: float = 2.0 * math.pi,
                 jump_slack_rad: float = 0.02) -> None:
        self.joint_names = tuple(joint_names)
        self.max_speed_rad_s = float(max_speed_rad_s)
        self.jump_slack_rad = float(jump_slack_rad)
        self._n = len(self.joint_names)
        self._slot = {name: i for i, name in enumerate(self.joint_names)}
        self._index_cache: dict[tuple[str, ...], tuple[np.ndarray, np.ndarray] | JointStateRejection] = {}
        self._last_stamp: dict[tuple[str, ...], float] = {}
        self.reset()
        self.version = 0  # counts accepted updates: a cache key for work done on the positions
        self.rejected = 0
        self.repeated = 0
        self.ignored = 0  # messages without any arm joint

    def reset(self) -> None:
        """Forget every position (the arm is unknown until every joint was heard of again)."""
        self._q = np.full(self._n, math.nan)
        self._rx_s = np.full(self._n, -math.inf)
        self._stamp_s = np.zeros(self._n)
        self._prev: tuple[float, np.ndarray] | None = None  # (time s, complete q) for the velocity
        self.velocity_rad_s = np.zeros(self._n)

    def _index(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray] | JointStateRejection:
        """(slots in our order, positions in the message) for a name list, or why it is unusable."""
        cached = self._index_cache.get(names)
        if cached is not None:
            return cached
        if len(set(names)) != len(names):
            result: tuple[np.ndarray, np.ndarray] | JointStateRejection = JointStateRejection(
                JointStateFault.DUPLICATE_NAMES, f"duplicate joint names in {list(names)}")
        else:
            pairs = [(self._slot[n], i) for i, n in enumerate(names) if n in self._slot]
            result = (np.array([s for s, _ in pairs], dtype=int), np.array([i for _, i in pairs], dtype=int))
        if len(self._index_cache) > 32:  # publishers with ever-changing name lists
            self._index_cache.clear()
        self._index_cache[names] = result
        return result

    def update(self, now_s: float, names: Sequence[str], positions: Sequence[float],
               stamp_s: float) -> JointStateRejection | None:
        """Merge one message received at ``now_s`` (s); None if used or ignored, else why it was rejected."""
        key = tuple(names)
        index = self._index(key)
        if isinstance(index, JointStateRejection):
            return self._reject(index)
        slots, cols = index
        if slots.size == 0:
            self.ignored += 1
            return None
        if len(positions) < len(key):
            return self._reject(JointStateRejection(JointStateFault.MISSING_POSITIONS,
                                                    f"{len(key)} names but {len(positions)} positions"))
        q_msg = np.asarray(positions, dtype=float)[cols]
        if not math.isfinite(float(q_msg @ q_msg)):
            bad = [self.joint_names[s] for s, v in zip(slots, q_msg, strict=True) if not math.isfinite(v)]
            return self._reject(JointStateRejection(JointStateFault.NON_FINITE, f"non-finite position for {bad}"))
        held = self._q[slots]
        # The time between the samples: by their stamps when both have one (messages queued behind a busy
        # executor arrive in a burst), else by receipt.
        prev_stamp = float(self._stamp_s[slots].min())
        dt = stamp_s - prev_stamp if stamp_s > 0.0 and prev_stamp > 0.0 else now_s - float(self._rx_s[slots].min())
        dt = max(dt, 0.0)
        if np.isfinite(held).all():
            jump = float(np.abs(q_msg - held).max())
            if jump > self.max_speed_rad_s * dt + self.jump_slack_rad:
                return self._reject(JointStateRejection(
                    JointStateFault.SECOND_SOURCE, f"positions jumped {jump:.3f} rad in {dt * 1000:.0f} ms: a "
                    "second source on the topic (joint_state_publisher, a bag)?"))
        if stamp_s != 0.0 and self._last_stamp.get(key) == stamp_s:
            self.repeated += 1  # a frozen stream: no news about the arm
            self._q[slots] = q_msg
            return None
        self._last_stamp[key] = stamp_s
        self._q[slots] = q_msg
        self._rx_s[slots] = now_s
        self._stamp_s[slots] = stamp_s
        self.version += 1
        if self.complete:
            t = stamp_s if stamp_s != 0.0 else now_s
            if self._prev is not None and t > self._prev[0]:
                self.velocity_rad_s = (self._q - self._prev[1]) / (t - self._prev[0])
            self._prev = (t, self._q.copy())
        return None

    def _reject(self, reason: JointStateRejection) -> JointStateRejection:
        self.rejected += 1
        self.reset()
        return reason

    @property
    def complete(self) -> bool:
        """Every arm joint has a position."""
        return bool(np.isfinite(self._rx_s).all())

    @property
    def q_rad(self) -> np.ndarray:
        """The held positions (rad, ``joint_names`` order; NaN for a joint never heard of)."""
        return self._q

    def fresh(self, now_s: float, timeout_s: float) -> bool:
        """Every arm joint updated within ``timeout_s`` of ``now_s``."""
        return bool((now_s - self._rx_s <= timeout_s).all())

    def age_s(self, now_s: float) -> float:
        """Age of the oldest arm joint position (s; inf if one was never heard of)."""
        return float(now_s - self._rx_s.min())
