"""One source per input: who publishes on the topics a node reads (and writes), and is that allowed? No ROS.

A second Vicon bridge 5 cm off, a forgotten ``joint_state_publisher``, a colleague's test node on the twist
topic or a second ``ik_node`` on the command topic each steer the arm somewhere else with no error when
their messages are simply mixed in. So each node lists, once a second (the ROS side asks the graph with
``get_publishers_info_by_topic``), the publishers of each guarded topic and hands them here:

- an **input** topic may have at most one publisher (besides the ``allowed`` node names, e.g. a bag player);
  the ROS side names the writers of nodes that share one name apart (:mod:`coupled_ds_ros.ros.graph_guard`);
- an **output** topic may have no publisher but this node (two IK nodes interleave commands);

otherwise :meth:`SourceGuard.check` returns the reason naming the nodes, and the node goes to FAULT with zeros
until the graph is clean again for ``clear_s`` (a stop, not a flicker). Names are fully qualified node names
(``/ns/name``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping


class SourceGuard:
    """See the module docstring.

    Args:
        inputs: resolved topic names this node subscribes to (one publisher each at most).
        outputs: resolved topic names this node alone may publish on.
        own_name: this node's fully qualified name.
        allowed: fully qualified node names that may publish in addition (e.g. ``/rosbag2_player``).
        clear_s: how long the graph must be clean before the guard clears, s.
    """

    def __init__(self, inputs: Iterable[str], outputs: Iterable[str], own_name: str,
                 allowed: Iterable[str] = (), clear_s: float = 1.0) -> None:
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.own_name = own_name
        self.allowed = frozenset(allowed)
        self.clear_s = float(clear_s)
        self.reason = ""
        self._clean_since_s: float | None = None

    def check(self, now_s: float, publishers: Mapping[str, list[str]]) -> str:
        """Feed ``{topic: [publisher node names]}`` at ``now_s`` (s); returns the active reason ('' = clean)."""
        problems = []
        for topic in self.inputs:
            nodes = {n for n in publishers.get(topic, []) if n not in self.allowed}
            if len(nodes) > 1:  # several writers of one node (e.g. two QoS) are one source
                problems.append(f"{len(nodes)} publishers on {topic}: {', '.join(sorted(nodes))}")
        for topic in self.outputs:
            others = {n for n in publishers.get(topic, []) if n != self.own_name and n not in self.allowed}
            if others:
                problems.append(f"another publisher on {topic}: {', '.join(sorted(others))}")
        if problems:
            self.reason = "; ".join(problems)
            self._clean_since_s = None
        elif self.reason:
            if self._clean_since_s is None:
                self._clean_since_s = now_s
            if now_s - self._clean_since_s >= self.clear_s:
                self.reason = ""
        return self.reason
