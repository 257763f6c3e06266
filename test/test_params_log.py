"""Parameter changes are logged with old → new values; a refused workspace names only what is wrong."""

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
