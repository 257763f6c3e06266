"""Asks the ROS graph who publishes on a node's inputs and outputs, and hands it to a SourceGuard.

Once per ``source_check_period_s`` the node lists the publishers of each guarded topic
(``Node.get_publishers_info_by_topic``; fully qualified node names) and feeds them to
:class:`~coupled_ds_ros.control.sources.SourceGuard`; ``on_change(reason)`` is called when the verdict
changes ('' = clean again). ``allowed_extra_publishers`` names nodes that may publish besides the one
expected source (e.g. ``/rosbag2_player`` when replaying a bag on purpose).

Between two checks, every message on a guarded input first asks its subscription how many writers it
is matched with (``Subscription.get_publisher_count()``, under a microsecond): when that rose since the
last check, the graph is checked at once. A second publisher is matched before its first message can
arrive, so it is refused on its first message, not up to a period later (a spoofed 2.9 m/s twist moved
the TCP 15.6 mm during the 0.54 s a timer-only check took to see it): the verdict reaches the control
object before the message that revealed it, which the control object then refuses (counted as an untrusted
source) like every one after it while the second source is known. A source is a node (two
writers of one node, e.g. two QoS, are one), but the writers of two nodes that share a name are named apart
(:meth:`GraphGuard.publishers`): a second ds_node started by mistake is a second source. Outputs cannot be
watched that way (writers do not match writers): their publisher count is polled every
:data:`OUTPUT_POLL_S` (``count_publishers``, a few microseconds), and a second one triggers the check.

At start-up a node has not yet discovered the others: with ``settle_s`` one check runs that long after
the guard is made, and ``on_check`` hands every verdict (with its time) to the control object, which
commands nothing until such a check has run (ik_node's ``startup_graph_wait_s``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable

from rclpy.node import Node

from coupled_ds_ros.control.sources import SourceGuard
from coupled_ds_ros.ros.params import ParamSpec

SOURCE_PARAM_SPECS = (
    ParamSpec("allowed_extra_publishers", [""], "fully qualified node names that may publish on this node's "
              "inputs besides the one expected source (e.g. /rosbag2_player); empty strings are ignored",
              read_only=True),
    ParamSpec("source_check_period_s", 1.0, "how often the publishers of every input and output are checked "
              "(one source per input; nobody else on the outputs); 0: never", "s", 0.0, 60.0, read_only=True),
)


#: outputs are polled this often (s): nothing matches a writer with a writer, so no message can tell us
OUTPUT_POLL_S = 0.1


def _qualified(namespace: str, name: str) -> str:
    return f"{namespace.rstrip('/')}/{name}" if namespace else f"/{name}"


class GraphGuard:
    """See the module docstring. Topics may be relative: they are resolved with the node's namespace."""

    def __init__(self, node: Node, inputs: Iterable[str], outputs: Iterable[str], allowed: Iterable[str],
                 period_s: float, on_change: Callable[[str], None], *,
                 on_check: Callable[[float, str], None] | None = None, settle_s: float = 0.0) -> None:
        """``on_check(now_s, reason)`` is called after every check; with ``settle_s`` > 0 (and checks on) one
        extra check runs ``settle_s`` after now (discovery settled: the start-up gate of ik_node)."""
        self._node = node
        self._on_change = on_change
        self._on_check = on_check
        self.guard = SourceGuard([node.resolve_topic_name(t) for t in inputs],
                                 [node.resolve_topic_name(t) for t in outputs],
                                 node.get_fully_qualified_name(), [a for a in allowed if a], clear_s=period_s)
        self.reason = ""
        self._matched: dict[str, int] = {}  # writers matched per input at the last check
        self._timer = node.create_timer(period_s, self.check) if period_s > 0 else None
        self._out_timer = None
        self._settle_timer = node.create_timer(settle_s, self._settled) if period_s > 0 and settle_s > 0 else None
        if period_s > 0:
            self._watch_inputs()
            if self.guard.outputs:  # a second ik_node commands at once: look every 0.1 s (4 µs per topic)
                self._out_timer = node.create_timer(min(period_s, OUTPUT_POLL_S), self._poll_outputs)

    def _settled(self) -> None:
        """The one check after the discovery settle time (one-shot)."""
        if self._settle_timer is not None:
            self._node.destroy_timer(self._settle_timer)
            self._settle_timer = None
        self.check()

    def _poll_outputs(self) -> None:
        """Count the publishers of each output; a second one triggers the full check (with the node names)."""
        if not self.reason and any(self._node.count_publishers(t) > 1 for t in self.guard.outputs):
            self.check()

    def _watch_inputs(self) -> None:
        """Wrap the callback of every subscription of the node on a guarded input (see the module docstring)."""
        for sub in self._node.subscriptions:
            if sub.topic_name not in self.guard.inputs:
                continue
            inner = getattr(sub, "_graph_guard_inner", None) or sub.callback  # a guard made again: wrap once
            sub._graph_guard_inner = inner

            def callback(msg: object, sub: object = sub, inner: Callable[[object], None] = inner) -> None:
                self.on_message(sub)  # first: the verdict reaches the control object before the message does
                inner(msg)

            sub.callback = callback

    def on_message(self, subscription: object) -> None:
        """A message arrived on a guarded input: check the graph now if more writers are matched than before."""
        topic = subscription.topic_name
        n = subscription.get_publisher_count()
        if n > self._matched.get(topic, 1):
            self.check()
            self._matched[topic] = n

    def _unnamed_writers(self, publishers: dict[str, list[str]]) -> dict[str, int]:
        """Writers matched by this node's subscriptions beyond the publishers the graph names, per input."""
        out = {}
        for sub in self._node.subscriptions:
            topic = sub.topic_name
            if topic in self.guard.inputs:
                extra = sub.get_publisher_count() - len(publishers.get(topic, []))
                if extra > 0:
                    out[topic] = max(out.get(topic, 0), extra)
        return out

    def destroy(self) -> None:
        """Stop checking (the node makes a new guard, e.g. after a parameter change)."""
        for timer in (self._timer, self._out_timer, self._settle_timer):
            if timer is not None:
                self._node.destroy_timer(timer)
        self._timer = self._out_timer = self._settle_timer = None

    def publishers(self) -> dict[str, list[str]]:
        """``{topic: [publisher node names]}`` for every guarded topic, from the graph now.

        Several writers of one node are one source (SourceGuard names each node once), but ROS 2 lets two
        nodes share a name (a second ds_node started by mistake): where several nodes of the graph have
        the name of a topic's writers and it has more than one writer of that name, each writer gets a
        name of its own (``/ds_node [writer 2 of 2, 2 nodes have this name]``)."""
        out = {}
        nodes_named: Counter[str] | None = None
        for topic in (*self.guard.inputs, *self.guard.outputs):
            names = [_qualified(i.node_namespace, i.node_name) for i in self._node.get_publishers_info_by_topic(topic)]
            writers = Counter(names)
            if any(k > 1 for k in writers.values()):
                if nodes_named is None:
                    nodes_named = Counter(_qualified(ns, n) for n, ns in self._node.get_node_names_and_namespaces())
                seen: Counter[str] = Counter()
                labelled = []
                for n in names:
                    if writers[n] > 1 and nodes_named[n] > 1:
                        seen[n] += 1
                        n = f"{n} [writer {seen[n]} of {writers[n]}, {nodes_named[n]} nodes have this name]"
                    labelled.append(n)
                names = labelled
            out[topic] = names
        return out

    def check(self) -> str:
        now_s = self._node.get_clock().now().nanoseconds * 1e-9
        publishers = self.publishers()
        self._matched = {t: len(publishers.get(t, [])) for t in self.guard.inputs}
        for topic, n in self._unnamed_writers(publishers).items():
            # the writer is matched but its node not yet named in the graph (ros_discovery_info comes later):
            # it is a second writer all the same
            publishers[topic] = [*publishers[topic], *(f"<unnamed writer {i + 1}>" for i in range(n))]
        reason = self.guard.check(now_s, publishers)
        if reason != self.reason:
            self.reason = reason
            if reason:
                self._node.get_logger().error(f"untrusted inputs: {reason}; FAULT with zeros until it is fixed")
            else:
                self._node.get_logger().warning("every input has one source again")
            self._on_change(reason)
        if self._on_check is not None:
            self._on_check(now_s, reason)
        return reason
