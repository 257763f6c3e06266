"""grasp_controller's tick with the compiled kernels decides what it decides with the numpy kernels.

Two nodes built as ``benchmarks/tick_cost.py`` builds them (the shipped loop object, the benchmark's
settings) get the same synthetic inputs on one fake clock: tracking a bottle circling at 5 cm/s (stand-off
and feedforward on), a Vicon dropout long enough for the target to go stale, the bottle back. One runs the
numpy DLS (SVD) and DS frame maths, the other the compiled ones (core/dls_kernel.py, core/ds_step_kernel.py).
Every tick's command must agree to 1e-12 rad/s and the states must be the same.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks import tick_cost as tc  # noqa: E402
from coupled_ds_ros.core import dls_kernel  # noqa: E402

DROPOUT = range(700, 1400)  # ticks (1 ms) without Vicon: longer than target.timeout_s and ds.target_timeout_s


def test_the_compiled_tick_gives_the_numpy_ticks_commands(ros_context, default_ds):
    now_ns = [1_800_000_000_000_000_000]
    ref = tc.build(ros_context, default_ds, 1000.0)
    opt = tc.build(ros_context, default_ds, 1000.0)
    try:
        ref.ik.controller.compiled = ref.ds.compiled = False  # the numpy DLS (SVD) and DS frame maths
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
                node._tick()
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
