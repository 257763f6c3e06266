"""The whole loop in one process over real DDS: each scenario converges and closes the gripper once."""


import numpy as np
import pytest

from coupled_ds_ros.sim.grasp_sim import LOG_COLUMNS, SCENARIOS, run_scenario, write_outputs


def _assert_above_the_table(r: dict) -> None:
    """No arm housing (control/link_clearance's model) went below the table plane during the run."""
    c = r["table_clearance"]
    assert not r["below_table"] and 0.0 <= c["lowest_m"] < 1.0, f"{r['scenario']}: {c}"
    assert c["link"], c


@pytest.mark.parametrize("scenario", ["static", "carried", "pushed", "occluded", "paper"])
def test_scenario_converges_and_closes_the_gripper_exactly_once(scenario, ros_context, default_ds, tmp_path):
    # 250 Hz keeps the five Python nodes comfortably real-time on a loaded 2-core CI machine.
    # A generous deadline (the run ends 1.5 s after the grasp): a starved loop is slower, not wrong.
    run = run_scenario(scenario, duration_s=3 * SCENARIOS[scenario].duration_s, ds=default_ds, rate_hz=250.0,
                       progress=False, context=ros_context)
    r = run.report
    assert r["grasped"], f"{scenario}: never grasped ({r})"
    assert r["grasp_closed_count"] == 1 and r["gripper_close_requests"] == 1
    assert r["converged"], f"{scenario}: closed away from the grasp pose ({r})"
    assert r["position_error_at_grasp_m"] <= 0.01
    assert r["orientation_error_at_grasp_rad"] <= 0.1
    assert r["max_joint_speed_rad_s"] <= r["joint_speed_limit_rad_s"] + 1e-9
    assert r["joint_speed_violations"] == 0
    _assert_above_the_table(r)
    if scenario == "pushed":
        assert r["pushes_applied"] == 1
    if scenario == "occluded":
        assert r["vicon_dropped"].get("occluded", 0) > 0  # the gaps really happened
    data = np.array([row[:22] for row in run.rows], dtype=float)
    assert np.isfinite(data).all()
    if scenario in ("carried", "occluded", "paper"):
        # It grasped only after the bottle was put down, and it tracked the bottle while carried.
        assert r["time_to_grasp_s"] > 8.0
    paths = write_outputs(run, tmp_path)
    assert {p.name for p in paths} >= {"report.json", "log.csv", "position.png", "orientation.png"}
    header = (tmp_path / "log.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == LOG_COLUMNS
    assert 0.0 < r["time_to_grasp_s"] < r["duration_s"]


def test_the_composed_controller_grasps_like_the_three_nodes(ros_context, default_ds):
    """grasp_controller (target, DS and IK on one timer) runs the same scenario to one close at the grasp."""
    run = run_scenario("carried", duration_s=60.0, ds=default_ds, rate_hz=250.0, progress=False,
                       context=ros_context, controller="composed")
    r = run.report
    why = (f"{r['final_state']} ({r['final_reason']}), closes {r['grasp_closed_count']}, final error "
           f"{r['final_position_error_m']} m {r['final_orientation_error_rad']} rad; gate {r['grasp_gate']}")
    assert r["grasped"] and r["grasp_closed_count"] == 1 and r["converged"], why
    assert r["time_to_grasp_s"] > 8.0  # after the bottle was put down
    assert r["joint_speed_violations"] == 0
    _assert_above_the_table(r)


def test_the_urcap_socket_fake_grasps_the_bottle_and_the_object_is_detected(ros_context, default_ds):
    """The byte-exact Robotiq URCap fake in the loop: activate, one SET POS/SPE/FOR/GTO line, GET OBJ = 2."""
    run = run_scenario("static", duration_s=40.0, ds=default_ds, rate_hz=250.0, progress=False,
                       context=ros_context, gripper="socket")
    r = run.report
    assert r["grasped"] and r["missed_grasps"] == 0 and r["converged"], r
    assert "object detected (OBJ 2)" in r["final_reason"]


def test_closes_on_nothing_are_retried_then_fault_through_the_gripper_action(ros_context, default_ds):
    """A 4 cm calibration error: the GripperCommand action fake closes on nothing (reached_goal, not
    stalled), the arm opens, backs off, tries again, and faults after max_grasp_attempts."""
    run = run_scenario("miscalibrated", duration_s=90.0, ds=default_ds, rate_hz=250.0, progress=False,
                       context=ros_context, gripper="action")
    r = run.report
    assert r["final_state"] == "FAULT" and r["missed_grasps"] == 3, r
    assert "closed on nothing 3 of 3" in r["final_reason"]
    assert not r["grasped"]


def test_bag_of_a_run_holds_the_main_topics(ros_context, default_ds, tmp_path):
    from coupled_ds_ros.tools.bags import bag_topics, read_messages, read_poses

    bag = tmp_path / "run_bag"
    run = run_scenario("static", duration_s=4.0, ds=default_ds, rate_hz=250.0, progress=False,
                       context=ros_context, bag=bag, stop_after_grasp_s=-1)  # fmt: skip
    topics = bag_topics(bag)
    expected = {
        "/vicon/bottle/bottle": "geometry_msgs/msg/PoseStamped",
        "/coupled_ds/target": "geometry_msgs/msg/PoseStamped",
        "/coupled_ds/target_twist": "geometry_msgs/msg/TwistStamped",
        "/coupled_ds/twist": "geometry_msgs/msg/TwistStamped",
        "/coupled_ds/ee_pose": "geometry_msgs/msg/PoseStamped",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/forward_velocity_controller/commands": "std_msgs/msg/Float64MultiArray",
        "/ds_node/status": "std_msgs/msg/String",
        "/ik_node/status": "std_msgs/msg/String",
        "/target_node/status": "std_msgs/msg/String",
    }
    for topic, msgtype in expected.items():
        assert topics[topic][0] == msgtype
        assert topics[topic][1] > 0, topic
    assert run.report["bag_messages"]["/coupled_ds/twist"] == topics["/coupled_ds/twist"][1]
    # at least half of the twists the DS published made it into the bag (a starved loop ticks less, not wrong)
    assert topics["/coupled_ds/twist"][1] >= 0.5 * run.report["ds_ticks"] > 0
    assert (bag / "metadata.yaml").read_text().count("type_description_hash") >= len(expected)
    _, js = read_messages(bag, "/joint_states")[-1]
    assert "shoulder_pan_joint" in list(js.name) and len(js.position) == len(js.name) >= 6
    t, x, _ = read_poses(bag, "/coupled_ds/ee_pose")
    assert np.all(np.isfinite(x)) and len(t) > 100
