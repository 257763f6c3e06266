"""The whole loop in one process over real DDS: each scenario converges and closes the gripper once."""

import math

import numpy as np
import pytest

from coupled_ds_ros.grasp_sim import LOG_COLUMNS, run_scenario, write_outputs


@pytest.mark.parametrize("scenario", ["static", "carried", "pushed", "occluded"])
def test_scenario_converges_and_closes_the_gripper_exactly_once(scenario, ros_context, default_ds, tmp_path):
    # 250 Hz keeps the five Python nodes comfortably real-time on a loaded 2-core CI machine.
    run = run_scenario(scenario, ds=default_ds, rate_hz=250.0, progress=False, context=ros_context)
    r = run.report
    assert r["grasped"], f"{scenario}: never grasped ({r})"
    assert r["grasp_closed_count"] == 1 and r["gripper_close_requests"] == 1
    assert r["converged"], f"{scenario}: closed away from the grasp pose ({r})"
    assert r["position_error_at_grasp_m"] <= 0.01
    assert r["orientation_error_at_grasp_rad"] <= 0.1
    assert r["max_joint_speed_rad_s"] <= r["joint_speed_limit_rad_s"] + 1e-9
    assert r["joint_speed_violations"] == 0
    if scenario == "pushed":
        assert r["pushes_applied"] == 1
    if scenario == "occluded":
        assert r["vicon_dropped"].get("all_zero", 0) > 0  # the gaps really happened
    data = np.array([row[:22] for row in run.rows], dtype=float)
    assert np.isfinite(data).all()
    if scenario in ("carried", "occluded"):
        # It grasped only after the bottle was put down, and it tracked the bottle while carried.
        assert r["time_to_grasp_s"] > 8.0
    paths = write_outputs(run, tmp_path)
    assert {p.name for p in paths} >= {"report.json", "log.csv", "position.png", "orientation.png"}
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == LOG_COLUMNS
    assert not math.isnan(r["time_to_grasp_s"])
