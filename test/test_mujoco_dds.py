"""The physics trial in real time over DDS (grasp_sim --physics: target_node, ds_node, ik_node, ur5e_mujoco)
ends in the same outcome class as the lock-step runner on the same trial."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")


@pytest.mark.parametrize("seed", [1, 2, 5])  # ~20-60 s each in real time (the trial's 9 s, start-up, load)
def test_lockstep_and_real_time_dds_agree_on_the_outcome_of_a_standing_bottle(ros_context, seed) -> None:
    from coupled_ds_ros.sim.grasp_sim import run_scenario
    from coupled_ds_ros.sim.mujoco.trial import default_ds, run_trial
    from coupled_ds_ros.sim.ur5e_mujoco import spec_for

    lockstep = run_trial(spec_for(seed, "static"), ds=default_ds("side"))
    run = run_scenario("static", seed=seed, ds=default_ds("side"), physics=True, progress=False,
                       context=ros_context)  # fmt: skip
    dds = run.report["physics"]
    assert lockstep.success, lockstep.outcome
    assert dds["failure"] == lockstep.failure, (dds["detail"], run.report["final_reason"])
    assert dds["success"]
    assert run.report["grasp_closed_count"] == 1
    assert dds["rise_m"] >= 0.08 and dds["max_touch_before_close_n"] <= 2.0
