"""What ``ArmKinematics.fk_and_jacobian`` costs through Pinocchio and through the compiled kernel, in one run.

    python benchmarks/fk_cost.py [--calls N] [--rounds R]

The shipped UR5e (``urdf/ur5e.urdf``, Robotiq TCP offset) loaded twice, ``backend="pinocchio"`` and
``backend="analytic"``; each call timed alone with ``perf_counter_ns`` (wall, as a control tick sees it) at
joint vectors drawn within the limits. The backends run interleaved (``--rounds`` blocks of ``--calls``
calls each, order alternating), after a warm-up block each, so a change of machine load hits both alike;
the report gives the median over every call and the ratio of the medians, for ``fk_and_jacobian`` (what
the IK calls every tick), ``fk`` and ``jacobian``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from coupled_ds_ros.core.kinematics import ArmKinematics


def time_calls(fn: Callable[[np.ndarray], object], qs: np.ndarray) -> list[int]:
    """Wall ns of ``fn(q)`` for each row of ``qs``."""
    clock = time.perf_counter_ns
    out = []
    for q in qs:
        t0 = clock()
        fn(q)
        out.append(clock() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=2000, help="calls per block (≥ 2000 for the median)")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)

    backends = {name: ArmKinematics.from_default(backend=name) for name in ("pinocchio", "analytic")}
    qs = np.random.default_rng(0).uniform(backends["pinocchio"].lower_rad, backends["pinocchio"].upper_rad,
                                          size=(args.calls, 6))  # fmt: skip
    print(f"{args.rounds} rounds × {args.calls} calls per backend and method, interleaved; median wall time")
    print("| method | pinocchio µs | analytic µs | pinocchio / analytic |")
    print("|---|---|---|---|")
    for method in ("fk_and_jacobian", "fk", "jacobian"):
        samples: dict[str, list[int]] = {name: [] for name in backends}
        for kin in backends.values():
            time_calls(getattr(kin, method), qs[:200])  # warm-up: caches, the branch predictor
        for r in range(args.rounds):
            order = list(backends.items()) if r % 2 == 0 else list(backends.items())[::-1]
            for name, kin in order:
                samples[name] += time_calls(getattr(kin, method), qs)
        pin_us = statistics.median(samples["pinocchio"]) / 1e3
        ana_us = statistics.median(samples["analytic"]) / 1e3
        print(f"| {method} | {pin_us:.2f} | {ana_us:.2f} | {pin_us / ana_us:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
