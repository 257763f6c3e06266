"""The composed controller's optimised tick (issue 14) decides what the reference tick decided.

``benchmarks/tick_cost.py`` keeps the tick as it was (``reference_tick``: rclpy clock reads, the FK pose
validated as a message, monitoring every tick; ``reference_on_vicon``: the tracker's grasp pose checked
again by the DS) beside the node's own ``_tick`` and ``_on_vicon`` (one clock read, the FK pose and the
tracker's output stored as computed, monitoring decimated, the compiled DS frame maths and DLS). Both nodes get the same
synthetic inputs on one fake clock: tracking a bottle circling at 5 cm/s (stand-off and feedforward on), a
Vicon dropout long enough for the target to go stale, the bottle back. Every tick's command must agree to
1e-12 rad/s and the states must be the same.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks import tick_cost as tc  # noqa: E402
from coupled_ds_ros.core import dls_kernel  # noqa: E402

DROPOUT = range(700, 1400)  # ticks (1 ms) without Vicon: longer than target.timeout_s and ds.target_timeout_s


def test_the_optimised_tick_gives_the_reference_commands(ros_context, default_ds):
    now_ns = [1_800_000_000_000_000_000]
    ref = tc.build(ros_context, default_ds, 1000.0)
    opt = tc.build(ros_context, default_ds, 1000.0, {"monitor_decimation": 10})
    try:
        ref.ik.controller.compiled = False  # the numpy DLS (SVD) as before
        ref.ds.compiled = False  # the numpy frame maths around the DS kernel as before
        ref._on_vicon = types.MethodType(tc.reference_on_vicon, ref)  # the DS checks the target again
        assert opt.ik.controller.compiled == dls_kernel.HAVE_KERNEL == opt.ds.compiled
        for node in (ref, opt):
            node._clock_ns = lambda: now_ns[0]
        feed = tc.make_feed()
        states: set[str] = set()
        moving = worst = 0.0
        for i in range(2000):
            now_ns[0] += 1_000_000
            for node in (ref, opt):
                feed.apply(node, i, now_ns[0], vicon=i not in DROPOUT)
            tc.reference_tick(ref, lambda: now_ns[0] * 1e-9)
            opt._tick()
            assert opt.state == ref.state, f"tick {i}: {opt.state} vs {ref.state}"
            assert opt.ik.reason == ref.ik.reason
            worst = max(worst, float(np.max(np.abs(opt.last_command - ref.last_command))))
            moving = max(moving, float(np.max(np.abs(ref.last_command))))
            states.add(ref.state.value)
        print(f"worst {worst:.3g}, peak command {moving:.3g} rad/s, states {sorted(states)}")
        assert worst <= 1e-12
        assert moving > 0.01  # the arm was commanded to move: the comparison is not of zeros
        assert {"TRACKING", "STALE_INPUT"} <= states, states
        assert ref.ds.rejected == opt.ds.rejected
        assert opt.stats.ticks == ref.stats.ticks == 2000
    finally:
        ref.destroy_node()
        opt.destroy_node()
