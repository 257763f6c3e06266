"""What the nodes log: parameter changes with old → new values, state episodes once each (not every flip), and
refusals that name only what is wrong."""

from __future__ import annotations

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from coupled_ds_ros.control.workspace import Workspace
from coupled_ds_ros.ros.params import DeclaredParams, ParamSpec


class _Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, text: str, **_: object) -> None:
        self.lines.append(text)

    warning = error = info


def test_a_parameter_change_is_logged_with_its_old_and_new_value_and_unit(ros_context):
    node = Node("params_log_test", context=ros_context)
    log = _Log()
    node.get_logger = lambda: log
    seen: list[set[str]] = []
    params = DeclaredParams(node, (ParamSpec("joint_speed_limit_rad_s", 1.5, "speed", "rad/s", 0.1, 3.1),
                                   ParamSpec("robot_description", "", "URDF")), on_change=seen.append)
    node.set_parameters([Parameter("joint_speed_limit_rad_s", value=1.0),
                         Parameter("robot_description", value="<robot name='ur5e'>" + " " * 200 + "</robot>")])
    assert params["joint_speed_limit_rad_s"] == 1.0 and seen == [{"joint_speed_limit_rad_s"}, {"robot_description"}]
    assert "parameters changed: joint_speed_limit_rad_s 1.5 → 1.0 rad/s" in log.lines
    long_line = next(line for line in log.lines if "robot_description" in line)
    assert "characters)" in long_line and len(long_line) < 200  # a long value is cut, not dumped
    node.destroy_node()


def test_an_empty_workspace_box_names_the_axis_and_values_not_the_whole_configuration():
    with pytest.raises(ValueError) as err:
        Workspace(x_min_m=1.0, x_max_m=0.5)
    text = str(err.value)
    assert "x: min 1.0 m ≥ max 0.5 m" in text and "Workspace(" not in text and "y:" not in text


def test_flapping_between_tracking_and_stale_input_logs_one_line_per_episode_with_its_duration(ros_context):
    from coupled_ds_ros.ros.status import StatusReporter

    node = Node("status_episodes_test", context=ros_context)
    log = _Log()
    node.get_logger = lambda: log
    status = StatusReporter(node, "ur5e")
    t = 100.0
    status.set("TRACKING", "", now_s=t)
    for _ in range(10):  # 10 short stale episodes (a loaded machine): 10 lines, not 20
        status.set("STALE_INPUT", "joint states older than 0.1 s", now_s=t)
        status.set("STALE_INPUT", "joint states older than 0.1 s", now_s=t + 0.004)
        t += 0.012
        status.set("TRACKING", "", now_s=t)
        t += 1.0
    episode_lines = [line for line in log.lines if line.startswith("STALE_INPUT for")]
    assert len(log.lines) == 1 + 10 and len(episode_lines) == 10
    assert "STALE_INPUT for 0.012 s (episode 10): joint states older than 0.1 s → TRACKING" in episode_lines[-1]
    log.lines.clear()
    status.set("STALE_INPUT", "twist older than 0.1 s", now_s=t)  # a long one: said while it lasts, and at its end
    status.set("STALE_INPUT", "twist older than 0.1 s", now_s=t + 0.3)
    assert log.lines == []
    status.set("STALE_INPUT", "twist older than 0.1 s", now_s=t + 0.6)
    status.set("STALE_INPUT", "twist older than 0.1 s", now_s=t + 0.7)
    assert log.lines == ["TRACKING → STALE_INPUT: twist older than 0.1 s (for 0.60 s so far, episode 11)"]
    status.set("FAULT", "2 publishers on /coupled_ds/twist", now_s=t + 1.0)
    assert log.lines[-1].startswith("STALE_INPUT for 1.000 s (episode 11)") and log.lines[-1].endswith(
        "→ FAULT: 2 publishers on /coupled_ds/twist")
    status.set("TRACKING", "", now_s=t + 2.0)  # not transient: logged at once as before
    assert log.lines[-1] == "FAULT → TRACKING"
    node.destroy_node()
