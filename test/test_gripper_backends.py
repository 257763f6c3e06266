"""Gripper parameters and make_gripper_backend: one factory, every backend, old parameter names kept."""

import pytest

from coupled_ds_ros.control.gripper import (
    ROBOTIQ_2F85_CLOSED_RAD,
    NullGripper,
    TopicGripper,
)
from coupled_ds_ros.ros.gripper_action import ActionGripper
from coupled_ds_ros.ros.gripper_backends import (
    GRIPPER_PARAM_SPECS,
    GRIPPER_REBUILD_PARAMS,
    default_gripper_values,
    make_gripper_backend,
    validate_gripper_params,
)
from coupled_ds_ros.ros.urcap_client import RobotiqSocketGripper

# What ik_node declared before this module existed: user parameter files use these names and defaults.
OLD_IK_NODE_GRIPPER_PARAMS = {
    "gripper_backend": "topic",
    "gripper_host": "127.0.0.1",
    "gripper_port": 63352,
    "gripper_timeout_s": 2.0,
    "gripper_topic": "gripper_controller/commands",  # relative now: resolves to /gripper_controller/commands
    "gripper_closed_position_rad": 0.7929,
    "gripper_open_position_rad": 0.0,
}


def values(**changes):
    v = default_gripper_values()
    v.update(changes)
    return v


def test_the_old_parameter_names_keep_their_defaults_and_types():
    specs = {s.name: s for s in GRIPPER_PARAM_SPECS}
    for name, default in OLD_IK_NODE_GRIPPER_PARAMS.items():
        assert specs[name].default == default and type(specs[name].default) is type(default), name
    assert specs["gripper_backend"].choices == ("topic", "socket", "action", "none")


def test_every_numeric_parameter_has_a_range_and_every_timed_one_a_unit():
    for spec in GRIPPER_PARAM_SPECS:
        if isinstance(spec.default, int | float) and not isinstance(spec.default, bool):
            assert spec.low is not None and spec.high is not None, spec.name
            assert spec.low <= spec.default <= spec.high, spec.name
        if spec.name.endswith("_s"):
            assert spec.unit == "s", spec.name
        if spec.name.endswith("_rad"):
            assert spec.unit == "rad", spec.name
    assert "gripper_topic" not in GRIPPER_REBUILD_PARAMS and "gripper_speed" in GRIPPER_REBUILD_PARAMS


def test_make_gripper_backend_builds_topic_socket_and_none_from_the_parameters():
    sent = []
    topic = make_gripper_backend(None, values(gripper_resend_period_s=0.5), sent.append)
    assert isinstance(topic, TopicGripper) and topic.resend_period_s == 0.5
    topic.close()
    assert sent == [[ROBOTIQ_2F85_CLOSED_RAD]]
    sock = make_gripper_backend(None, values(gripper_backend="socket", gripper_host="10.0.0.2", gripper_port=5000,
                                             gripper_speed=64, gripper_force=30, gripper_timeout_s=1.5),
                                sent.append)
    assert isinstance(sock, RobotiqSocketGripper)
    assert (sock.host, sock.port, sock.speed, sock.force, sock.timeout_s) == ("10.0.0.2", 5000, 64, 30, 1.5)
    assert isinstance(make_gripper_backend(None, values(gripper_backend="none"), sent.append), NullGripper)


def test_make_gripper_backend_builds_the_action_client_on_the_node(ros_context):
    from rclpy.node import Node

    node = Node("backend_factory_test", context=ros_context)
    try:
        g = make_gripper_backend(node, values(gripper_backend="action", gripper_motion_timeout_s=4.0), print)
        assert isinstance(g, ActionGripper)
        assert g.resolved_name == "/robotiq_gripper_controller/gripper_cmd" and g.result_timeout_s == 4.0
        g.disconnect()
    finally:
        node.destroy_node()


def test_bad_combinations_are_refused_with_one_line_reasons():
    with pytest.raises(ValueError, match="unknown gripper backend 'grpc'"):
        make_gripper_backend(None, values(gripper_backend="grpc"), print)
    with pytest.raises(ValueError, match="needs a node"):
        make_gripper_backend(None, values(gripper_backend="action"), print)
    reason = validate_gripper_params(values(gripper_closed_position_rad=0.0, gripper_open_position_rad=0.5))
    assert reason and "gripper_closed_position_rad" in reason and "\n" not in reason
    assert validate_gripper_params(values(gripper_socket_closed_position=0)) is not None
    assert validate_gripper_params(values()) is None
