"""Discovery stalls (issue 15): does a node joining the ROS domain freeze the running loop?

The loop runs as five separate processes (:class:`~faults.processes.Loop`). A separate process then
joins the domain ``joins`` times (``rclpy.init``, one node with a publisher and a subscription, spin
``join_life_s``, exit), one join every ``join_period_s``. Measured, per join window (``window_s`` from
the moment the joining process was started) and in as many windows of the same length before any join
(the baseline on the same machine, same load):

- the largest gap between consecutive ``/joint_states`` **header stamps** (ur5e_sim stamps each message
  with its own clock when its timer fires: a gap here is ur5e_sim itself not running);
- the largest gap between their **receipt** times in the observer, and between joint velocity commands
  received from ik_node;
- whether ik_node reported STALE_INPUT.

``python faults/discovery.py [--joins 10]`` prints a JSON summary; the suite's case ``graph_churn_joins``
asserts that no join window has a sender-side stamp gap above :data:`STALL_BOUND_S` and that ik_node
never went stale during a join.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from faults.cases import Outcome
from faults.processes import STARTUP_TIMEOUT_S, Loop
from faults.untrusted import GraphRecorder

#: a join must not stop ur5e_sim's 250 Hz stream for longer than this (s): ik_node's command_timeout_s
STALL_BOUND_S = 0.1

JOINER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node(sys.argv[1])
node.create_publisher(String, "/joiner_chatter", 10)
node.create_subscription(String, "/joiner_chatter", lambda m: None, 10)
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
node.destroy_node()
rclpy.shutdown()
"""


class StampRecorder(GraphRecorder):
    """GraphRecorder keeps the header stamp of every joint state next to its receipt time."""


def _max_gap(x: np.ndarray) -> float:
    return float(np.max(np.diff(x))) if len(x) > 1 else float("nan")


def _window(rec: StampRecorder, t0: float, t1: float) -> dict[str, float]:
    js = np.array([(r[0], s) for r, s in zip(rec.joint_states, rec.js_stamps, strict=False) if t0 <= r[0] <= t1])
    js = js.reshape(-1, 2)
    cmd_t, _ = rec.commands.array(t0, t1)
    stale = any(s == "STALE_INPUT" for ts, s in rec.status["ik_node"] if t0 <= ts <= t1)
    return {
        "stamp_gap_s": _max_gap(np.sort(js[:, 1])),
        "receipt_gap_s": _max_gap(js[:, 0]),
        "command_gap_s": _max_gap(cmd_t),
        "ik_stale": stale,
    }


def measure(
    ds: Any, joins: int = 10, join_period_s: float = 2.5, join_life_s: float = 1.0, window_s: float = 1.5
) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="faults_discovery_") as tmp:
        loop = Loop(ds, Path(tmp), recorder=StampRecorder)
        rec: StampRecorder = loop.recorder  # type: ignore[assignment]
        try:
            loop.start_all()
            if not loop.wait_moving(0.3, STARTUP_TIMEOUT_S):
                raise RuntimeError(f"the loop never moved: {loop.log_tail('ik_node')}")
            loop.spin_until(lambda: any(s == "GRASPED" for _, s in rec.status["ik_node"]), 20.0)
            loop.spin_for(0.5)
            t_base = time.monotonic()
            loop.spin_for(joins * window_s)  # baseline: the same number of windows without a join
            base = [_window(rec, t_base + i * window_s, t_base + (i + 1) * window_s) for i in range(joins)]
            starts = []
            for i in range(joins):
                starts.append(time.monotonic())
                proc = subprocess.Popen(
                    [sys.executable, "-c", JOINER, f"joiner_{i}", str(join_life_s)],
                    env=os.environ.copy(),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                loop.spin_for(join_period_s)
                proc.wait(timeout=20.0)
            windows = [_window(rec, t, t + window_s) for t in starts]
        finally:
            loop.close()

    def worst(rows: list[dict[str, float]], key: str) -> float:
        return round(max(r[key] for r in rows), 4)

    return {
        "joins": joins,
        "window_s": window_s,
        "join_windows": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in w.items()} for w in windows],
        "baseline_worst": {k: worst(base, k) for k in ("stamp_gap_s", "receipt_gap_s", "command_gap_s")},
        "join_worst": {k: worst(windows, k) for k in ("stamp_gap_s", "receipt_gap_s", "command_gap_s")},
        "joins_with_stamp_gap_over_bound": sum(1 for w in windows if w["stamp_gap_s"] > STALL_BOUND_S),
        "baseline_windows_with_stamp_gap_over_bound": sum(1 for w in base if w["stamp_gap_s"] > STALL_BOUND_S),
        "joins_with_ik_stale": sum(1 for w in windows if w["ik_stale"]),
        "baseline_windows_with_ik_stale": sum(1 for w in base if w["ik_stale"]),
        "load_average": os.getloadavg(),
    }


def churn_case(ctx: Any, ds: Any) -> Outcome:
    name = "graph_churn_joins"
    out = Outcome(
        name,
        "Untrusted graph",
        repro=f"python faults/run.py --case {name}",
        notes="10 processes join the domain (one node each, 1 s) against the running loop, one every 2.5 s",
    )
    m = measure(ds)
    out.injections = m["joins"]
    out.task_completed = None
    out.measured.update({k: v for k, v in m.items() if k != "join_windows"})
    out.measured["stamp_gaps_per_join_s"] = [w["stamp_gap_s"] for w in m["join_windows"]]
    if m["joins_with_stamp_gap_over_bound"]:
        out.failures.append(
            f"{m['joins_with_stamp_gap_over_bound']} of {m['joins']} joins stopped ur5e_sim's "
            f"stream for more than {STALL_BOUND_S * 1e3:.0f} ms"
        )
    if m["joins_with_ik_stale"]:
        out.failures.append(f"ik_node went STALE_INPUT during {m['joins_with_ik_stale']} of {m['joins']} joins")
    out.safe = m["joins"] - max(m["joins_with_stamp_gap_over_bound"], m["joins_with_ik_stale"])
    return out


def main() -> int:
    import argparse

    from coupled_ds_ros.tools.domains import claim_domain

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = claim_domain()  # held until the process ends
    os.environ["ROS_DOMAIN_ID"] = str(domain.domain_id)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--joins", type=int, default=10)
    args = parser.parse_args()
    from coupled_ds_ros.core.coupled_ds import CoupledDS
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.paths import config_file

    ds = CoupledDS.fit(load_demonstration(config_file("default_demo.csv")))
    print(json.dumps(measure(ds, joins=args.joins), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
