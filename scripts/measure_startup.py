#!/usr/bin/env python3
"""Start-up time of the simulated stack as a user starts it: process start → first non-zero joint command.

    python scripts/measure_startup.py [--runs 2] [--cold]

Runs ``ros2 launch coupled_ds_ros grasp.launch.py sim:=true`` (from this venv, in this shell's environment:
`source setup.bash`), listens on ``forward_velocity_controller/commands`` from this process, and prints the
seconds from the launch's Popen to the first command with a non-zero value, then one Ctrl-C and the seconds
to the launch's exit with its exit code. The first run may fit the default demonstration (an empty model
cache, or ``--cold``: the cache in a fresh ROS_HOME); the runs after it load the fitted model from the cache.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from coupled_ds_ros.ros.interfaces import VELOCITY_COMMAND_TOPIC, command_qos

TIMEOUT_S = 120.0


def one_run(env: dict[str, str]) -> tuple[float | None, float | None, int | None]:
    """(s to the first non-zero command, s from Ctrl-C to exit, exit code) of one launch."""
    ros2 = Path(sys.executable).parent / "ros2"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("startup_probe", context=ctx)
    first: list[float] = []
    node.create_subscription(Float64MultiArray, VELOCITY_COMMAND_TOPIC,
                             lambda m: first.append(time.monotonic()) if not first and any(m.data) else None,
                             command_qos())  # fmt: skip
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t0 = time.monotonic()
    proc = subprocess.Popen([str(ros2), "launch", "coupled_ds_ros", "grasp.launch.py", "sim:=true"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while not first and time.monotonic() - t0 < TIMEOUT_S and proc.poll() is None:
            ex.spin_once(timeout_sec=0.05)
        t_first = first[0] - t0 if first else None
        proc.send_signal(signal.SIGINT)
        t_int = time.monotonic()
        try:
            code = proc.wait(timeout=30.0)
            return t_first, time.monotonic() - t_int, code
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return t_first, None, None
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--cold", action="store_true", help="start with an empty model cache (a fresh ROS_HOME)")
    args = parser.parse_args(argv)
    env = dict(os.environ)
    if args.cold:
        env["ROS_HOME"] = tempfile.mkdtemp(prefix="coupled_ds_startup_")
    print(f"load average {os.getloadavg()[0]:.2f}; ROS_HOME {env.get('ROS_HOME', '~/.ros')}")
    failed = False
    for i in range(args.runs):
        t_first, t_exit, code = one_run(env)
        first = "none" if t_first is None else f"{t_first:.2f} s"
        ended = "did not exit in 30 s" if t_exit is None else f"exit {code} {t_exit:.2f} s after one Ctrl-C"
        print(f"run {i + 1}: first non-zero joint command {first} after the launch; {ended}")
        failed = failed or t_first is None or code != 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
