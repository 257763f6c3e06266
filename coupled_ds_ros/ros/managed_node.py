"""The lifecycle (managed node) behaviour every control node shares: target_node, ds_node, ik_node, grasp_controller.

ROS 2 managed nodes (REP-2000's node lifecycle, as ros2_control and Nav2 bring robots up) move through
``unconfigured → inactive → active`` by the ``configure`` and ``activate`` transitions and back by
``deactivate`` and ``cleanup``; ``shutdown`` ends in ``finalized`` from any of them. Here each transition means
(docs/design.md §3.6):

- **configure**: the node's parameters are read (declared at construction: ``ros2 param`` works on an
  unconfigured node), the model loaded or fitted, the robot description checked, the gripper connected and
  activated; publishers, subscriptions, services and the (stopped) control timer created. A failure leaves
  the node unconfigured and logs the reason (fix the parameter, ``configure`` again).
- **activate**: inputs are accepted and the timer runs: commands flow.
- **deactivate**: a ramped stop (ik_node and grasp_controller: within the acceleration limit and
  ``max_stop_time_s``; ds_node and target_node: a zero twist), then the node holds: no further commands, the
  UR controller keeps the last one (zero velocity, or the position reached).
- **cleanup**: everything configure created is destroyed (the gripper connection closed).
- **shutdown** (also Ctrl-C / SIGTERM through :func:`~coupled_ds_ros.ros.runtime.spin_until_shutdown`): the
  deactivate's ramped stop if active, then the cleanup.

With the ``autostart`` parameter (default true) the node configures and activates itself at construction, so
``ros2 run`` and the launch file work as plain nodes do, and a configure failure is raised from the
constructor (the executable prints it in one line and exits 1). With ``autostart:=false`` it waits,
unconfigured, for ``ros2 lifecycle set <node> configure`` (or the launch file's ordered bring-up).

A subclass implements :meth:`_configure`, :meth:`_activate`, :meth:`_deactivate` and :meth:`_cleanup`; what
the control decisions do on each transition lives in the control objects (e.g.
:meth:`~coupled_ds_ros.control.ik_supervisor.IkSupervisor.begin_stop` and ``resume``), tested there on a fake
clock.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from coupled_ds_ros.ros.runtime import sim_time_refusal

__all__ = ["ManagedNode", "TransitionError"]

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
_ENTITY_KINDS = ("subscriptions", "publishers", "services", "clients", "timers")


class TransitionError(RuntimeError):
    """A lifecycle transition did not succeed (the node logged why)."""


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions map to :meth:`_configure` / :meth:`_activate` / :meth:`_deactivate` /
    :meth:`_cleanup` (module docstring). ``kwargs`` go to ``rclpy.node.Node`` (context, parameter_overrides…).

    Subclass ``__init__``: ``super().__init__(name, **kwargs)``, declare the parameters, then
    :meth:`start_managed` last.
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        if reason := sim_time_refusal(self):
            raise ValueError(reason)
        self.declare_parameter("autostart", True, ParameterDescriptor(
            description="configure and activate at start-up (false: wait for `ros2 lifecycle set` or the "
                        "launch file's ordered bring-up)", read_only=True))  # fmt: skip
        self.active = False  #: between activate and deactivate: inputs accepted, commands flow
        self.configured = False  #: between configure and cleanup
        self._error: BaseException | None = None  # why the last transition failed
        self._owned_before: dict[str, set[int]] = {}

    # ------------------------------------------------------------------------- subclass interface

    def _configure(self) -> None:
        """Build everything the node needs to run (raise with the reason to fail the transition)."""

    def _activate(self) -> None:
        """Accept inputs, start the control timer."""

    def _deactivate(self) -> None:
        """Stop the timer after a ramped stop; the node then holds."""

    def _cleanup(self) -> None:
        """Release what :meth:`_configure` made beyond ROS entities (connections, threads); the graph guard
        (``self.sources``) is destroyed after it."""

    # ------------------------------------------------------------------------------- driving it

    def start_managed(self) -> None:
        """Configure and activate now if ``autostart`` (raising the reason of a failed transition)."""
        if self.get_parameter("autostart").value:
            self.bring_up()

    def bring_up(self) -> None:
        """``configure`` then ``activate``; raises the error that failed either (or :class:`TransitionError`)."""
        for name, trigger in (("configure", self.trigger_configure), ("activate", self.trigger_activate)):
            state = self.lifecycle_state
            try:
                result = trigger()
            except RuntimeError as exc:  # rclpy's RCLError: no such transition from this state
                raise TransitionError(f"{self.get_name()}: cannot {name} from the {state} state") from exc
            if result != SUCCESS:
                error, self._error = self._error, None
                raise error if error is not None else TransitionError(f"{self.get_name()}: {name} failed")

    def gated(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """``callback`` for a control input's subscription: messages count only while active (one rule for
        every node; a latched input such as ``/robot_description`` is subscribed without it)."""

        def gate(msg: Any) -> None:
            if self.active:
                callback(msg)

        return gate

    @property
    def lifecycle_state(self) -> str:
        """The lifecycle state's label (``unconfigured``, ``inactive``, ``active``, ``finalized``, …)."""
        return self._state_machine.current_state[1]

    def stop_for_exit(self) -> None:
        """The process ends (:func:`~coupled_ds_ros.ros.runtime.spin_until_shutdown`, while the context is still
        valid): the ``shutdown`` transition from whatever state the node is in (ramped stop, cleanup)."""
        if self.lifecycle_state in ("unconfigured", "inactive", "active"):
            self.trigger_shutdown()

    def destroy_node(self) -> None:
        self.stop_for_exit()
        super().destroy_node()

    # ----------------------------------------------------------------- the transition callbacks

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._owned_before = {kind: {id(e) for e in getattr(self, kind)} for kind in _ENTITY_KINDS}
        try:
            self._configure()
        except Exception as exc:
            return self._failed("configure", exc, undo=True)
        self.configured = True
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._activate()
        except Exception as exc:
            return self._failed("activate", exc)
        self.active = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._undo_configure()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self.on_deactivate(state)
        if self.configured:
            self._undo_configure()
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: stop as a deactivate does, release everything, back to unconfigured."""
        self.get_logger().error(f"lifecycle error in {state.label}: stopping and cleaning up")
        try:
            self.on_shutdown(state)
        except Exception as exc:  # nothing more can be done; unconfigured all the same
            print(f"{self.get_name()}: error while cleaning up: {exc}", file=sys.stderr)
        return SUCCESS

    # ---------------------------------------------------------------------------------- helpers

    def _failed(self, transition: str, exc: Exception, undo: bool = False) -> TransitionCallbackReturn:
        self._error = exc
        self.get_logger().error(f"{transition} failed: {exc}")
        if undo:
            self._undo_configure()
        return FAILURE

    def _undo_configure(self) -> None:
        """:meth:`_cleanup`, then destroy the ROS entities created since configure began."""
        self.configured = False
        try:
            self._cleanup()
            if (guard := getattr(self, "sources", None)) is not None:  # every node's graph guard (its timers)
                guard.destroy()
                self.sources = None
        finally:
            for kind in _ENTITY_KINDS:
                before = self._owned_before.get(kind, set())
                destroy = getattr(self, f"destroy_{kind[:-1]}")
                for entity in [e for e in getattr(self, kind) if id(e) not in before]:
                    destroy(entity)
