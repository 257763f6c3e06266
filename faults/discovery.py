"""Discovery stalls: does a node joining the ROS domain freeze the running loop?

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

``transport`` is the loop's (and the observer's) DDS transport, :mod:`coupled_ds_ros.tools.dds_transport`:
``localhost`` (Jazzy's LOCALHOST range: Fast DDS shared memory + UDP) or ``udp-loopback`` (the shipped
profile: UDP on 127.0.0.1, no shared memory; checked in every process before the joins). The joiners are
always default ``localhost`` processes, as a colleague's ``ros2 topic echo`` would be. Why the two differ:
docs/discovery_stalls.md (with LOCALHOST, a join can stall every publish of a loop process for 333 ms,
Fast DDS's ``healthy_check_timeout_ms / 3``).

``python faults/discovery.py [--joins 10] [--transport udp-loopback]`` prints a JSON summary; the suite's
case ``graph_churn_joins`` runs it with ``udp-loopback`` in a fresh process (Fast DDS reads its profile once
per process) and asserts that no join window has a sender-side stamp gap above :data:`STALL_BOUND_S` and
that ik_node never went stale during a join; ``graph_churn_joins_localhost`` measures the LOCALHOST
transport against Fast DDS's own bound, :data:`SHM_HEALTH_CHECK_BOUND_S`.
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

from coupled_ds_ros.tools.dds_transport import TRANSPORTS, check_udp_loopback, transport_env
from faults.cases import Outcome
from faults.processes import STARTUP_TIMEOUT_S, Loop
from faults.untrusted import GraphRecorder

#: a join must not stop ur5e_sim's 250 Hz stream for longer than this (s): ik_node's command_timeout_s
STALL_BOUND_S = 0.1
#: s: what a join can cost a LOCALHOST process: Fast DDS's shared-memory port health check sleeps in steps
#: of healthy_check_timeout_ms / 3 until healthy_check_timeout_ms (1000 ms, the default rmw_fastrtps keeps),
#: holding the participant's send-resources lock; plus one 333 ms step and 50 ms of scheduling slack.
SHM_HEALTH_CHECK_BOUND_S = 1.0 + 1.0 / 3.0 + 0.05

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
    ds: Any, joins: int = 10, join_period_s: float = 2.5, join_life_s: float = 1.0, window_s: float = 1.5,
    transport: str = "localhost",
) -> dict[str, Any]:
    """Run the joins against the loop. The process's environment must already be ``transport``'s (set
    before this process's first participant: :func:`main` does it)."""
    joiner_env = transport_env("localhost")
    with tempfile.TemporaryDirectory(prefix="faults_discovery_") as tmp:
        loop = Loop(ds, Path(tmp), recorder=StampRecorder)
        rec: StampRecorder = loop.recorder  # type: ignore[assignment]
        try:
            loop.start_all()
            if not loop.wait_moving(0.3, STARTUP_TIMEOUT_S):
                raise RuntimeError(f"the loop never moved: {loop.log_tail('ik_node')}")
            if transport == "udp-loopback":  # the profile took effect in the observer and in every loop process
                for proc in (None, *(p.pid for p in loop.procs.values())):
                    check_udp_loopback(proc)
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
                    env=joiner_env,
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
        "transport": transport,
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


def _measure_in_fresh_process(transport: str, joins: int) -> dict[str, Any]:
    """:func:`measure` in a new process whose environment is ``transport``'s (Fast DDS reads its profile
    file when a process creates its first participant: the suite's process has made many already)."""
    env = transport_env(transport)
    with tempfile.TemporaryDirectory(prefix="faults_discovery_json_") as tmp:
        out = Path(tmp) / "measured.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--joins", str(joins), "--transport", transport,
               "--json", str(out)]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        if done.returncode != 0 or not out.is_file():
            tail = (done.stderr.strip().splitlines() or ["no output"])[-5:]
            raise RuntimeError(f"faults/discovery.py --transport {transport} exited {done.returncode}: "
                               + " | ".join(tail))
        return json.loads(out.read_text())


def _churn_outcome(name: str, transport: str, bound_s: float, notes: str, joins: int = 10) -> Outcome:
    out = Outcome(name, "Untrusted graph", repro=f"python faults/run.py --case {name}", notes=notes)
    m = _measure_in_fresh_process(transport, joins)
    out.injections = m["joins"]
    out.task_completed = None
    out.measured.update({k: v for k, v in m.items() if k != "join_windows"})
    out.measured["stamp_gaps_per_join_s"] = [w["stamp_gap_s"] for w in m["join_windows"]]
    over = sum(1 for w in m["join_windows"] if w["stamp_gap_s"] > bound_s)
    out.measured["joins_with_stamp_gap_over_case_bound"] = over
    if over:
        out.failures.append(f"{over} of {m['joins']} joins stopped ur5e_sim's stream for more than "
                            f"{bound_s * 1e3:.0f} ms")
    stale = m["joins_with_ik_stale"] if bound_s <= STALL_BOUND_S else 0
    if stale:
        out.failures.append(f"ik_node went STALE_INPUT during {stale} of {m['joins']} joins")
    out.safe = m["joins"] - max(over, stale)
    return out


def churn_case(ctx: Any, ds: Any) -> Outcome:
    """The recommended transport (the shipped UDP loopback profile): no join may stall the loop."""
    return _churn_outcome(
        "graph_churn_joins", "udp-loopback", STALL_BOUND_S,
        "10 default (LOCALHOST) processes join the domain (one node each, 1 s), one every 2.5 s, against the "
        "loop on the shipped UDP loopback profile (config/fastdds_udp_loopback.xml, checked in every process): "
        f"no join may stop ur5e_sim's stream for more than {STALL_BOUND_S * 1e3:.0f} ms")


def churn_localhost_case(ctx: Any, ds: Any) -> Outcome:
    """Jazzy's LOCALHOST transport (Fast DDS shared memory): measured against Fast DDS's own bound."""
    return _churn_outcome(
        "graph_churn_joins_localhost", "localhost", SHM_HEALTH_CHECK_BOUND_S,
        "the same 10 joins against the loop on ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (Fast DDS shared memory "
        "+ UDP). A join can stall every publish of a loop process for 333 ms (docs/discovery_stalls.md); the "
        f"bound is Fast DDS's shared-memory health check, {SHM_HEALTH_CHECK_BOUND_S * 1e3:.0f} ms")


def main() -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--joins", type=int, default=10)
    parser.add_argument("--transport", choices=TRANSPORTS, default="localhost",
                        help="the loop's DDS transport (default: %(default)s)")
    parser.add_argument("--json", type=Path, help="also write the summary here")
    args = parser.parse_args()
    os.environ.update(transport_env(args.transport))  # before this process's first participant
    if args.transport == "localhost":
        os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)

    from coupled_ds_ros.tools.domains import claim_domain

    domain = claim_domain()  # held until the process ends
    os.environ["ROS_DOMAIN_ID"] = str(domain.domain_id)
    from coupled_ds_ros.core.coupled_ds import CoupledDS
    from coupled_ds_ros.core.demonstration import load_demonstration
    from coupled_ds_ros.paths import config_file

    ds = CoupledDS.fit(load_demonstration(config_file("default_demo.csv")))
    summary = json.dumps(measure(ds, joins=args.joins, transport=args.transport), indent=1)
    print(summary)
    if args.json:
        args.json.write_text(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
