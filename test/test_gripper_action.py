"""GripperCommand action backend against the fake gripper action controller.

The controller logic and the finger are tested with explicit times (no DDS); the exchange goes through
a real rclpy ActionServer / ActionClient in one process (real DDS, generous deadlines).
"""

import threading
import time

import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from coupled_ds_ros.control.gripper import ROBOTIQ_2F85_CLOSED_RAD, AsyncGripper
from coupled_ds_ros.ros.gripper_action import GRIPPER_ACTION_NAME, ActionGripper, control_msgs_available
from coupled_ds_ros.sim.fake_gripper_action import (
    FakeGripperActionServer,
    FingerModel,
    GripperActionLogic,
)

# No skip: without control_msgs (make setup builds it) these tests must fail, not vanish.
assert control_msgs_available(), "control_msgs is not importable: run `python scripts/build_interfaces.py .venv`"
from control_msgs.action import GripperCommand  # noqa: E402

# ------------------------------------------------------------------ controller logic, no DDS


def run_goal(logic, finger, goal_rad, t0=0.0, dt=0.01, until_s=10.0):
    logic.accept(goal_rad, 0.0, t0)
    finger.command_rad = goal_rad
    t = t0
    while t < t0 + until_s:
        t += dt
        finger.step(t)
        outcome = logic.update(t, finger.position_rad, finger.velocity_rad_s)
        if outcome is not None:
            return t, outcome
    return t, None


def test_close_on_nothing_succeeds_with_reached_goal_at_the_closed_position():
    finger = FingerModel(speed_rad_s=1.3)
    finger.step(0.0)
    t, outcome = run_goal(GripperActionLogic(), finger, ROBOTIQ_2F85_CLOSED_RAD)
    assert outcome.status == "succeeded" and outcome.reached_goal and not outcome.stalled
    assert outcome.position == pytest.approx(ROBOTIQ_2F85_CLOSED_RAD, abs=0.01)
    assert t == pytest.approx(ROBOTIQ_2F85_CLOSED_RAD / 1.3, abs=0.03)


def test_close_on_an_object_stalls_and_aborts_with_the_upstream_default_or_succeeds_when_allowed():
    for allow, status in ((False, "aborted"), (True, "succeeded")):
        finger = FingerModel(speed_rad_s=1.3, object_position_rad=0.45, object_present=lambda: True)
        finger.step(0.0)
        t, outcome = run_goal(GripperActionLogic(allow_stalling=allow, stall_timeout_s=1.0), finger,
                              ROBOTIQ_2F85_CLOSED_RAD)
        assert outcome.status == status and outcome.stalled and not outcome.reached_goal
        assert outcome.position == pytest.approx(0.45)
        assert t == pytest.approx(0.45 / 1.3 + 1.0, abs=0.03)  # blocked, then stall_timeout


def test_a_new_goal_preempts_the_active_one_and_cancel_holds_the_position():
    logic = GripperActionLogic()
    assert logic.accept(0.7, 0.0, 0.0) is False
    assert logic.accept(0.0, 0.0, 0.1) is True
    outcome = logic.cancel(0.3)
    assert outcome.status == "canceled" and logic.command_rad == 0.3 and not logic.active
    assert logic.cancel(0.3) is None


# ---------------------------------------------------------------------------- over DDS


class Rig:
    """The fake controller and a client node, spun by one executor on a background thread."""

    def __init__(self, ctx, object_present=False, client_action=GRIPPER_ACTION_NAME, **params):
        from rclpy.parameter import Parameter

        self.object_present = object_present
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.server = FakeGripperActionServer(object_present=lambda: self.object_present, context=ctx,
                                              parameter_overrides=overrides)
        self.node = Node("gripper_client", context=ctx)
        self.gripper = ActionGripper(self.node, client_action, server_timeout_s=10.0, result_timeout_s=10.0)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.server)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def close(self):
        self.ex.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self.server.destroy_node()


@pytest.fixture
def rig_factory(ros_context):
    rigs = []

    def make(**kwargs):
        rig = Rig(ros_context, **kwargs)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


def test_action_close_on_an_object_is_a_grasp_although_the_controller_aborts_the_goal(rig_factory):
    rig = rig_factory(object_present=True, stall_timeout_s=0.2)
    result = rig.gripper.close()
    assert result.ok and result.object_detected is True, result.message
    assert "ABORTED" in result.message and "stalled=True" in result.message
    assert rig.server.goals_received == 1
    assert rig.server.position_rad == pytest.approx(0.45, abs=1e-6)


def test_action_close_on_nothing_is_ok_but_a_missed_grasp_then_open_reaches_the_open_position(rig_factory):
    rig = rig_factory(object_present=False)
    closed = rig.gripper.close()
    assert closed.ok and closed.object_detected is False, closed.message
    assert "missed grasp" in closed.message and "SUCCEEDED" in closed.message
    opened = rig.gripper.open()
    assert opened.ok, opened.message
    assert rig.server.position_rad == pytest.approx(0.0, abs=0.01)


def test_action_backend_runs_on_the_async_worker_without_spinning_the_node(rig_factory):
    rig = rig_factory(object_present=True, stall_timeout_s=0.2, allow_stalling=True)
    g = AsyncGripper(rig.gripper)
    t0 = time.monotonic()
    g.request_close()
    returned_s = time.monotonic() - t0
    result = g.wait(30.0)
    assert returned_s < 0.1 and result is not None
    assert result.ok and result.object_detected is True and "SUCCEEDED" in result.message, result.message


def test_a_wrong_action_name_fails_with_a_clear_reason_instead_of_hanging(rig_factory):
    rig = rig_factory(client_action="gripper_controller/gripper_cmd")
    rig.gripper.server_timeout_s = 1.0
    result = rig.gripper.close()
    assert not result.ok
    assert "no GripperCommand action /gripper_controller/gripper_cmd server within 1 s" in result.message
    assert rig.server.goals_received == 0


def test_no_result_in_time_cancels_the_goal_and_fails(rig_factory):
    rig = rig_factory(object_present=True, stall_timeout_s=30.0)
    rig.gripper.result_timeout_s = 1.0
    result = rig.gripper.close()
    assert not result.ok and "no result" in result.message and "goal canceled" in result.message
    deadline = time.monotonic() + 10.0
    while not rig.server.outcomes and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [o.status for o in rig.server.outcomes] == ["canceled"]


def naive_send(node):
    """Known client mistakes: returns (accepted, succeeded) for one close goal, the way they judge it."""
    client = ActionClient(node, GripperCommand, GRIPPER_ACTION_NAME)
    assert client.wait_for_server(timeout_sec=10.0)
    goal = GripperCommand.Goal()
    goal.command.position = ROBOTIQ_2F85_CLOSED_RAD
    fut = client.send_goal_async(goal)
    deadline = time.monotonic() + 10.0
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    handle = fut.result()
    res_fut = handle.get_result_async()
    while not res_fut.done() and time.monotonic() < deadline + 10.0:
        time.sleep(0.01)
    response = res_fut.result()
    client.destroy()
    return handle.accepted, response.status == GoalStatus.STATUS_SUCCEEDED, response.result


def test_clients_that_take_acceptance_or_success_for_a_grasp_are_wrong_against_the_controller(rig_factory):
    rig = rig_factory(object_present=False, stall_timeout_s=0.2)
    accepted, succeeded, result = naive_send(rig.node)
    # Nothing between the fingers, yet "accepted" and "SUCCEEDED" would both read as "grasped":
    assert accepted and succeeded and result.reached_goal and not result.stalled
    rig.object_present = True
    rig.gripper.open()
    accepted, succeeded, result = naive_send(rig.node)
    # An object is held, yet the goal is ABORTED (allow_stalling false): "success" reads it as a failure.
    assert accepted and not succeeded and result.stalled


def test_the_built_control_msgs_has_the_type_hash_of_a_real_jazzy_install():
    import importlib.util
    from pathlib import Path

    from ament_index_python.packages import get_package_share_directory

    spec = importlib.util.spec_from_file_location(
        "build_interfaces", Path(__file__).resolve().parent.parent / "scripts" / "build_interfaces.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    share = Path(get_package_share_directory("control_msgs")).parent
    digest = build.installed_msg_hash(share)
    assert digest is not None
    assert digest.startswith(build.UPSTREAM_MSG_HASH[0]) and digest.endswith(build.UPSTREAM_MSG_HASH[1]), digest
