"""The control nodes as managed (lifecycle) nodes: each transition's effect on what they publish, driven as
``ros2 lifecycle set`` drives it (the ``~/change_state`` service) or in-process. What a transition does to the
command itself (the ramp, the hold, the restart) is decided by IkSupervisor and tested on a fake clock in
test_ik_timing.py; here: wiring, with generous deadlines and no upper time bound."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import closing_factory
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from test_ik_node import TWIST, Harness, twist_msg

from coupled_ds_ros.ros.ds_node import DsNode
from coupled_ds_ros.ros.grasp_controller import GraspController
from coupled_ds_ros.ros.managed_node import TransitionError
from coupled_ds_ros.ros.target_node import TargetNode

VELOCITY_TOPIC = "/forward_velocity_controller/commands"
ACCEL = 1.0  # rad/s² (default 10): a stop of these slow commands takes many cycles


@pytest.fixture
def make(ros_context):
    yield from closing_factory(lambda **params: Harness(ros_context, **params))


def _call(h: Harness, srv_type, name: str, request):
    client = h.io.create_client(srv_type, name)
    assert h.spin_until(client.service_is_ready, 30.0), f"{name} is not offered"
    future = client.call_async(request)
    assert h.spin_until(future.done, 30.0), f"{name} did not answer"
    h.io.destroy_client(client)
    return future.result()


def _lifecycle_get(h: Harness) -> str:
    return _call(h, GetState, "/ik_node/get_state", GetState.Request()).current_state.label


def _lifecycle_set(h: Harness, transition_id: int) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition_id))
    return _call(h, ChangeState, "/ik_node/change_state", request).success


def test_with_autostart_false_ik_node_waits_unconfigured_and_commands_nothing(make):
    h = make(autostart=False)
    h.twist = twist_msg(TWIST)
    assert _lifecycle_get(h) == "unconfigured"
    h.spin_for(1.0)
    assert h.commands == [] and h.io.count_publishers(VELOCITY_TOPIC) == 0


def test_ik_node_configure_activate_deactivate_cleanup_as_ros2_lifecycle_set_drives_them(make):
    h = make(autostart=False, joint_accel_limit_rad_s2=ACCEL)
    h.twist = twist_msg(TWIST)
    assert _lifecycle_set(h, Transition.TRANSITION_CONFIGURE) and _lifecycle_get(h) == "inactive"
    h.spin_for(1.0)
    assert h.commands == [], "an inactive node commands nothing"
    assert h.io.count_publishers(VELOCITY_TOPIC) == 1

    assert _lifecycle_set(h, Transition.TRANSITION_ACTIVATE) and _lifecycle_get(h) == "active"
    assert h.spin_until(lambda: h.moving() and np.abs(h.last_command()).max() > 0.02, 30.0), "active: moving"

    n_before = len(h.commands)
    assert _lifecycle_set(h, Transition.TRANSITION_DEACTIVATE) and _lifecycle_get(h) == "inactive"
    h.spin_for(0.3)
    stop = [np.abs(np.array(c)).max() for _, c in h.commands[n_before:]]
    assert stop and stop[-1] == 0.0, "deactivate ends on zeros"
    # The commands sent while the request was in flight still accelerate (slowly: ACCEL): the stop starts at
    # the peak, and from there each command is slower than the one before until the zeros.
    ramp = [s for s in stop[int(np.argmax(stop)) :] if s > 0.0]
    assert len(ramp) >= 3 and ramp == sorted(ramp, reverse=True), f"a ramp, not a step to zero: {stop}"
    n_stopped = len(h.commands)
    h.spin_for(1.0)  # the twist keeps coming: the inactive node holds
    assert len(h.commands) == n_stopped

    assert _lifecycle_set(h, Transition.TRANSITION_ACTIVATE)
    assert h.spin_until(lambda: len(h.commands) > n_stopped and h.moving(), 30.0), "active again: moving"
    assert _lifecycle_set(h, Transition.TRANSITION_DEACTIVATE)
    assert _lifecycle_set(h, Transition.TRANSITION_CLEANUP) and _lifecycle_get(h) == "unconfigured"
    assert h.spin_until(lambda: h.io.count_publishers(VELOCITY_TOPIC) == 0, 30.0), "cleanup destroys the publisher"
    assert _lifecycle_set(h, Transition.TRANSITION_CONFIGURE) and _lifecycle_get(h) == "inactive"  # again


def test_shutting_down_an_active_ik_node_ramps_the_arm_to_rest(make):
    h = make(joint_accel_limit_rad_s2=ACCEL)
    assert h.node.lifecycle_state == "active"  # autostart
    h.twist = twist_msg(TWIST)
    assert h.spin_until(lambda: h.moving() and np.abs(h.last_command()).max() > 0.02, 30.0)
    n_before = len(h.commands)
    h.node.trigger_shutdown()
    h.spin_for(0.3)
    assert h.node.lifecycle_state == "finalized"
    stop = [np.abs(np.array(c)).max() for _, c in h.commands[n_before:]]
    assert stop[-1] == 0.0 and len([s for s in stop if s > 0.0]) >= 2, stop


def test_ds_node_configure_failure_leaves_it_unconfigured_and_autostart_raises_the_reason(ros_context, tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a model")
    model = Parameter("model_path", value=str(bad))
    node = DsNode(context=ros_context, parameter_overrides=[model, Parameter("autostart", value=False)])
    try:
        assert node.lifecycle_state == "unconfigured"
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert node.lifecycle_state == "unconfigured" and not node.configured
        assert list(node.timers) == []  # what configure made before it failed is gone
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match=r"bad\.npz"):
        DsNode(context=ros_context, parameter_overrides=[model])


def test_ds_and_target_nodes_publish_nothing_while_inactive(ros_context, default_ds):
    ds_node = DsNode(ds=default_ds, context=ros_context, parameter_overrides=[Parameter("autostart", value=False)])
    target = TargetNode(context=ros_context, parameter_overrides=[Parameter("autostart", value=False)])
    try:
        for node in (ds_node, target):
            node.trigger_configure()
            assert node.lifecycle_state == "inactive" and not node.active
            node._on_timer() if node is target else node._tick()  # a cycle queued before: nothing happens
        assert ds_node.stats.ticks == 0 and target.zero_twists_published == 0
        ds_node.trigger_activate()
        ds_node._tick()
        assert ds_node.stats.ticks == 1
        ds_node.trigger_deactivate()
        assert not ds_node.last_twist_base.any()  # deactivate publishes a zero twist
    finally:
        ds_node.destroy_node()
        target.destroy_node()


def test_grasp_controller_is_managed_too(ros_context, default_ds):
    manual = [Parameter("autostart", value=False)]
    node = GraspController(ds=default_ds, context=ros_context, parameter_overrides=manual)
    try:
        assert node.lifecycle_state == "unconfigured" and node.loop is None
        node.bring_up()
        assert node.lifecycle_state == "active" and node.loop is not None
        node.trigger_deactivate()
        assert node.loop.ik.stopping and node.loop.ik.at_rest
        node.trigger_activate()
        assert not node.loop.ik.stopping
    finally:
        node.destroy_node()
    assert node.lifecycle_state == "finalized"


def test_bring_up_raises_a_transition_error_when_a_transition_is_refused(ros_context, default_ds):
    node = DsNode(ds=default_ds, context=ros_context)  # already active: configure is not a valid transition
    try:
        with pytest.raises(TransitionError, match="configure"):
            node.bring_up()
    finally:
        node.destroy_node()


def _manager(ros_context, nodes, **timeouts):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from coupled_ds_ros.ros.lifecycle_manager import LifecycleBringUp

    manager = Node("lifecycle_manager", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (*nodes, manager):
        executor.add_node(node)
    return manager, executor, LifecycleBringUp(manager, [n.get_name() for n in nodes], **timeouts)


def test_lifecycle_manager_configures_and_activates_the_nodes_in_order(ros_context, default_ds):
    manual = [Parameter("autostart", value=False)]
    target = TargetNode(context=ros_context, parameter_overrides=manual)
    ds_node = DsNode(ds=default_ds, context=ros_context, parameter_overrides=manual)
    order: list[tuple[str, str]] = []
    for node in (target, ds_node):  # record the transitions as they happen
        for label in ("configure", "activate"):
            inner = getattr(node, f"_{label}")
            setattr(node, f"_{label}", lambda inner=inner, node=node, label=label: (
                order.append((node.get_name(), label)), inner())[1])
    manager, executor, bring_up = _manager(ros_context, [target, ds_node], transition_timeout_s=30.0)
    try:
        bring_up.run(executor)
        assert target.lifecycle_state == ds_node.lifecycle_state == "active"
        assert order == [("target_node", "configure"), ("target_node", "activate"),
                         ("ds_node", "configure"), ("ds_node", "activate")]
        bring_up.run(executor)  # already active: nothing to do, no error
    finally:
        executor.shutdown()
        for node in (manager, target, ds_node):
            node.destroy_node()


def test_lifecycle_manager_stops_at_a_node_that_refuses_configure(ros_context, tmp_path):
    from coupled_ds_ros.ros.lifecycle_manager import BringUpError

    bad = tmp_path / "bad.npz"
    bad.write_text("not a model")
    ds_node = DsNode(context=ros_context, parameter_overrides=[Parameter("autostart", value=False),
                                                               Parameter("model_path", value=str(bad))])
    manager, executor, bring_up = _manager(ros_context, [ds_node], transition_timeout_s=30.0)
    try:
        with pytest.raises(BringUpError, match="ds_node refused configure"):
            bring_up.run(executor)
        assert ds_node.lifecycle_state == "unconfigured"
    finally:
        executor.shutdown()
        manager.destroy_node()
        ds_node.destroy_node()
