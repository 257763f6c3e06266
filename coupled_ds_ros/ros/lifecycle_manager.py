"""``lifecycle_manager``: brings managed nodes up in order (configure → activate each, the next one after it).

What nav2_lifecycle_manager does for Nav2, for this package's nodes (docs/design.md §3.6): the launch file
starts it with ``autostart:=false``, ``node_names`` in the order target_node, ds_node, ik_node (the node
that moves the arm last). For each node it waits for its ``<node>/get_state`` service, then asks
``<node>/change_state`` for ``configure`` and ``activate``, each time checking the state the node reports.
A service response can be lost when it is sent before discovery has matched its way back to the client
(seen with Fast DDS on a loaded machine: launch's own ``ChangeState`` event then waits forever), so a
transition that is not answered within ``transition_timeout_s`` is judged by ``get_state`` and asked
again. A node that refuses a transition (its configure failed: the reason is in that node's log) stops the
bring-up with exit code 1; the nodes already active stay active. When every node is active it logs so and
exits 0.

Parameters: ``node_names`` (string array, relative names resolve in this node's namespace),
``transition_timeout_s`` (s, default 10), ``bringup_timeout_s`` (s per node, default 120).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

__all__ = ["BringUpError", "LifecycleBringUp", "main"]

#: the transitions of the bring-up, with the state each one ends in
STEPS = ((Transition.TRANSITION_CONFIGURE, "configure", "inactive"),
         (Transition.TRANSITION_ACTIVATE, "activate", "active"))  # fmt: skip


class BringUpError(RuntimeError):
    """A node did not come up (refused a transition, or did not answer within ``bringup_timeout_s``)."""


class LifecycleBringUp:
    """Configure and activate ``node_names`` in order through their lifecycle services.

    Args:
        node: the node that owns the service clients (its namespace resolves relative names).
        node_names: the managed nodes, in bring-up order.
        transition_timeout_s: how long one request may go unanswered before the state is checked (s).
        bringup_timeout_s: how long one node may take to come up in all (s).
    """

    def __init__(self, node: Node, node_names: list[str], transition_timeout_s: float = 10.0,
                 bringup_timeout_s: float = 120.0) -> None:  # fmt: skip
        if not node_names:
            raise ValueError("node_names is empty: nothing to bring up")
        if not (transition_timeout_s > 0.0 and bringup_timeout_s > 0.0):
            raise ValueError(f"timeouts must be positive, got transition_timeout_s={transition_timeout_s}, "
                             f"bringup_timeout_s={bringup_timeout_s}")  # fmt: skip
        self.node = node
        self.node_names = list(node_names)
        self.transition_timeout_s = transition_timeout_s
        self.bringup_timeout_s = bringup_timeout_s
        self.retries = 0  #: requests asked again after going unanswered

    def run(self, executor: Executor) -> None:
        """Bring every node up in order, spinning ``executor`` (which holds :attr:`node`) meanwhile."""
        for name in self.node_names:
            self._bring_up(executor, name)
            self.node.get_logger().info(f"{name}: active")

    def _bring_up(self, executor: Executor, name: str) -> None:
        deadline = time.monotonic() + self.bringup_timeout_s
        get_state = self.node.create_client(GetState, f"{name}/get_state")
        change_state = self.node.create_client(ChangeState, f"{name}/change_state")
        try:
            while not (get_state.service_is_ready() and change_state.service_is_ready()):
                self._check(deadline, name, "its lifecycle services did not appear")
                executor.spin_once(timeout_sec=0.1)
            for transition_id, label, goal in STEPS:
                while (state := self._state(executor, get_state, deadline, name)) != goal:
                    self._check(deadline, name, f"{label} did not complete (the node is {state})")
                    if label == "configure" and state == "active":
                        return  # already up (its autostart)
                    if state.endswith("ing"):  # a transition under way (a request whose answer was lost)
                        executor.spin_once(timeout_sec=0.1)
                        continue
                    request = ChangeState.Request(transition=Transition(id=transition_id))
                    answer = self._call(executor, change_state, request)
                    if answer is None:  # no answer: the next round judges by the state it reports
                        self.retries += 1
                        self.node.get_logger().warning(f"{name}: no answer to {label} within "
                                                       f"{self.transition_timeout_s} s; checking its state")
                        continue
                    if not answer.success:
                        raise BringUpError(f"{name} refused {label} (from {state}): see its log for the reason")
        finally:
            self.node.destroy_client(get_state)
            self.node.destroy_client(change_state)

    def _state(self, executor: Executor, client, deadline: float, name: str) -> str:
        while (answer := self._call(executor, client, GetState.Request())) is None:
            self.retries += 1
            self._check(deadline, name, "get_state was not answered")
        return answer.current_state.label

    def _call(self, executor: Executor, client, request):
        """The response to ``request``, or None when it did not come within ``transition_timeout_s``."""
        if not rclpy.ok(context=self.node.context):
            raise KeyboardInterrupt
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=self.transition_timeout_s)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def _check(self, deadline: float, name: str, what: str) -> None:
        if time.monotonic() > deadline:
            raise BringUpError(f"{name}: {what} within bringup_timeout_s={self.bringup_timeout_s} s")
        if not rclpy.ok(context=self.node.context):
            raise KeyboardInterrupt


def main(args: list[str] | None = None, make_executor: Callable[[], Executor] = SingleThreadedExecutor) -> int:
    argv = list(args) if args is not None else list(sys.argv)
    if any(a in ("-h", "--help") for a in argv[1:argv.index("--ros-args") if "--ros-args" in argv else None]):
        print("usage: lifecycle_manager [-h] [--ros-args -p node_names:=[...] -p transition_timeout_s:=S]\n")
        print(__doc__.strip())
        return 0
    rclpy.init(args=args)
    node = Node("lifecycle_manager")
    code = 0
    try:
        names = list(node.declare_parameter("node_names", ["target_node", "ds_node", "ik_node"]).value)
        bring_up = LifecycleBringUp(node, names, float(node.declare_parameter("transition_timeout_s", 10.0).value),
                                    float(node.declare_parameter("bringup_timeout_s", 120.0).value))
        executor = make_executor()
        executor.add_node(node)
        bring_up.run(executor)
        node.get_logger().info(f"every node is active: {', '.join(names)}")
    except KeyboardInterrupt:
        pass
    except (BringUpError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
