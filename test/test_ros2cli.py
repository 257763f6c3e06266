"""The package with the real ROS tools: ros2 launch by package name, ros2 run, ros2 param, ros2 topic echo.

Every DDS process here stays on loopback on this session's domain (conftest.py), with ROS_HOME and
ROS_LOG_DIR in the test's temp directory; deadlines are generous and no upper time bound is asserted.
The ros2cli / launch tests skip with the reason where those tools are missing (a ROS install has them;
`make setup` installs them from ../shared/ros2-cli-tools).
"""

from __future__ import annotations

import importlib.util
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String

from coupled_ds_ros.ros.interfaces import command_qos

PACKAGE = "coupled_ds_ros"
EXECUTABLES = ("target_node", "ds_node", "ik_node", "lifecycle_manager", "fake_vicon", "ur5e_sim", "grasp_sim",
               "coupled-ds")
LAUNCHED = ("target_node", "ds_node", "ik_node", "fake_vicon", "ur5e_sim")
CHECKOUT = Path(__file__).resolve().parent.parent
ROS2 = Path(sys.executable).parent / "ros2"
HAVE_ROS2CLI = ROS2.is_file() and importlib.util.find_spec("ros2cli") is not None
HAVE_ROS2LAUNCH = HAVE_ROS2CLI and importlib.util.find_spec("ros2launch") is not None
needs_ros2cli = pytest.mark.skipif(not HAVE_ROS2CLI, reason="ros2cli is not installed here (make setup installs it "
                                   "from ../shared/ros2-cli-tools; a ROS install has it)")  # fmt: skip
needs_ros2launch = pytest.mark.skipif(not HAVE_ROS2LAUNCH, reason="ros2launch is not installed here (make setup "
                                      "installs it from ../shared/ros2-cli-tools; a ROS install has it)")  # fmt: skip
DEADLINE_S = 240.0


def _env(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "ros_home").mkdir(exist_ok=True)
    return {**os.environ, "ROS_HOME": str(tmp_path / "ros_home"), "ROS_LOG_DIR": str(tmp_path / "log"),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}  # fmt: skip


def _ros2_found(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``ros2 …`` again while it says "Node not found" (a --no-daemon call discovers the graph anew each
    time; on a loaded machine that can take longer than its wait), up to DEADLINE_S."""
    end = time.monotonic() + DEADLINE_S
    while True:
        out = _ros2(tmp_path, *args)
        if "Node not found" not in out.stdout + out.stderr or time.monotonic() > end:
            return out
        time.sleep(1.0)


def _ros2(tmp_path: Path, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ROS2), *args], capture_output=True, text=True, timeout=timeout, env=_env(tmp_path))


def _spin_until(ex: SingleThreadedExecutor, done: Callable[[], bool], procs: dict[str, subprocess.Popen],
                logs: dict[str, Path], deadline_s: float = DEADLINE_S) -> bool:  # fmt: skip
    end = time.monotonic() + deadline_s
    while time.monotonic() < end and not done():
        ex.spin_once(timeout_sec=0.05)
        for name, p in procs.items():
            assert p.poll() is None, f"{name} exited early ({p.returncode}): {logs[name].read_text()[-3000:]}"
    return done()


def _state_changes(log: Path, last: int = 15) -> list[str]:
    """The last state changes a launch log holds ("A → B: reason" lines), for a failure message."""
    return [line[-160:] for line in log.read_text().splitlines() if " → " in line][-last:]


def _interrupt_twice(proc: subprocess.Popen) -> None:
    """What a terminal's Ctrl-C does to `ros2 launch`, plus an impatient second one."""
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.3)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)


def _launch(tmp_path: Path, name: str, *args: str) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / f"{name}.log"
    proc = subprocess.Popen([str(ROS2), "launch", PACKAGE, "grasp.launch.py", *args], stdout=log.open("w"),
                            stderr=subprocess.STDOUT, env=_env(tmp_path), start_new_session=True)  # fmt: skip
    return proc, log


def _ctrl_c_once(proc: subprocess.Popen, ex: SingleThreadedExecutor) -> None:
    """One Ctrl-C to `ros2 launch`; spin ``ex`` until it exits (60 s at most), then for the last messages."""
    os.killpg(proc.pid, signal.SIGINT)
    end = time.monotonic() + 60.0
    while time.monotonic() < end and proc.poll() is None:
        ex.spin_once(timeout_sec=0.05)
    for _ in range(40):  # the last messages in flight
        ex.spin_once(timeout_sec=0.02)


def _assert_every_process_finished_cleanly(proc: subprocess.Popen, log: Path, executables: tuple[str, ...]) -> None:
    """`ros2 launch` exited 0 and said "process has finished cleanly" of each executable, none died."""
    out = log.read_text()
    assert proc.returncode == 0, out[-3000:]
    for exe in executables:
        assert re.search(rf"\[INFO\] \[{exe}-\d+\]: process has finished cleanly", out), f"{exe}: {out[-3000:]}"
    assert "process has died" not in out and "Traceback" not in out, out[-3000:]


def _stop(procs: list[subprocess.Popen], twice: bool = True) -> None:
    """Ctrl-C (``twice``: plus an impatient second one, as ros2 launch gets); then wait, SIGKILL after 60 s.

    A `ros2 run` gets one: ros2cli's own wrapper dies of a second SIGINT that arrives while its node is
    still stopping (exit -2), which says nothing about the node."""
    for p in procs:
        if p.poll() is None:
            if twice:
                _interrupt_twice(p)
            else:
                os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_every_launch_file_is_found_by_walking_the_share_directory_like_ros2launch():
    share = Path(get_package_share_directory(PACKAGE))
    found = {f for _, _, files in os.walk(share) for f in files}  # os.walk does not follow directory links
    for launch_file in (CHECKOUT / "launch").glob("*.launch.py"):
        assert launch_file.name in found, f"{launch_file.name} not under {share} for os.walk"
    if HAVE_ROS2LAUNCH:
        from ros2launch.api import get_share_file_path_from_package

        path = get_share_file_path_from_package(package_name=PACKAGE, file_name="grasp.launch.py")
        assert Path(path).name == "grasp.launch.py" and Path(path).is_file()


@needs_ros2cli
@pytest.mark.parametrize("exe", EXECUTABLES)
def test_ros2_run_starts_every_executable(tmp_path, exe):
    out = _ros2(tmp_path, "run", PACKAGE, exe, "--help")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "usage:" in out.stdout and "Traceback" not in out.stderr


@needs_ros2cli
def test_ros2_param_set_refuses_bad_values_with_the_reason_and_namespaced_params_files_apply(tmp_path):
    share = Path(get_package_share_directory(PACKAGE))
    params = tmp_path / "target_node.yaml"  # keyed /** like the shipped file, one value changed
    params.write_text((share / "config" / "target_node.yaml").read_text().replace("timeout_s: 0.2", "timeout_s: 0.3"))
    log = tmp_path / "target_node.log"
    proc = subprocess.Popen([str(ROS2), "run", PACKAGE, "target_node", "--ros-args", "-r", "__ns:=/robot9",
                             "--params-file", str(params)], stdout=log.open("w"), stderr=subprocess.STDOUT,
                            env=_env(tmp_path), start_new_session=True)  # fmt: skip
    node = "/robot9/target_node"
    try:
        end = time.monotonic() + DEADLINE_S
        got = None
        while time.monotonic() < end:
            assert proc.poll() is None, log.read_text()[-3000:]
            got = _ros2(tmp_path, "param", "get", "--no-daemon", node, "timeout_s")
            if got.returncode == 0:
                break
            time.sleep(1.0)
        assert got is not None and got.returncode == 0, got and got.stdout + got.stderr
        assert "0.3" in got.stdout, f"the /** params file did not apply under /robot9: {got.stdout}"
        bad = _ros2_found(tmp_path, "param", "set", "--no-daemon", node, "timeout_s", "-1.0")
        assert "Setting parameter failed" in bad.stdout + bad.stderr, bad.stdout + bad.stderr
        assert "timeout_s" in bad.stdout + bad.stderr  # the reason names the parameter
        read_only = _ros2_found(tmp_path, "param", "set", "--no-daemon", node, "base_frame", "world")
        assert "Setting parameter failed" in read_only.stdout + read_only.stderr
        kept = _ros2_found(tmp_path, "param", "get", "--no-daemon", node, "timeout_s")
        assert "0.3" in kept.stdout
    finally:
        _stop([proc], twice=False)
    assert proc.returncode == 0, log.read_text()[-3000:]


@needs_ros2launch
def test_ros2_launch_by_package_name_grasps_and_one_ctrl_c_ends_every_node_cleanly(ros_context, tmp_path):
    probe = Node("launch_probe", context=ros_context)
    status: list[str] = []
    commands: list[list[float]] = []
    probe.create_subscription(String, "/ik_node/status", lambda m: status.append(m.data), 10)
    probe.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                              lambda m: commands.append(list(m.data)), command_qos(100))  # fmt: skip
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    proc, log = _launch(tmp_path, "launch", "sim:=true")
    try:
        grasped = _spin_until(ex, lambda: "GRASPED" in status, {"ros2 launch": proc}, {"ros2 launch": log})
        assert grasped, f"no GRASPED on /ik_node/status; last: {status[-1:]}; log: {log.read_text()[-3000:]}"
        # A late `ros2 topic echo --once` still tells what happened.
        # the type and the latched QoS given: a --no-daemon echo cannot look them up before discovery is done
        echo = _ros2(tmp_path, "topic", "echo", "--once", "--no-daemon", "--qos-durability", "transient_local",
                     "--qos-reliability", "reliable", "/ik_node/status", "std_msgs/msg/String", timeout=DEADLINE_S)
        echoed = re.search(r"data: (\w+)", echo.stdout)
        assert echoed, echo.stdout + echo.stderr
        for _ in range(40):
            ex.spin_once(timeout_sec=0.02)
        assert echoed[1] == "GRASPED", f"echo printed {echoed[1]} after the grasp"  # GRASPED holds
        for exe in ("target_node", "ds_node", "ik_node"):  # managed nodes, active by their autostart
            got = _ros2_found(tmp_path, "lifecycle", "get", f"/{exe}", "--no-daemon")
            assert got.stdout.startswith("active"), f"{exe}: {got.stdout}{got.stderr}"
        _ctrl_c_once(proc, ex)  # (a second one inside stop_for_exit: test_runtime.py)
    finally:
        _stop([proc])
        ex.shutdown()
        probe.destroy_node()
    _assert_every_process_finished_cleanly(proc, log, LAUNCHED)
    assert commands and commands[-1] == [0.0] * 6, f"last command {commands[-1:]}"


@needs_ros2launch
def test_one_ctrl_c_mid_approach_with_both_cores_busy_ends_every_process_cleanly_within_launchs_timeouts(
        ros_context, tmp_path):
    """Ctrl-C while the arm moves, two busy loops taking both cores: no process needs launch's SIGTERM, each
    exits 0, the arm's last command is zero."""
    probe = Node("launch_probe", context=ros_context)
    commands: list[list[float]] = []
    probe.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                              lambda m: commands.append(list(m.data)), command_qos(100))  # fmt: skip
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    proc, log = _launch(tmp_path, "launch_busy", "sim:=true")
    busy: list[subprocess.Popen] = []
    try:
        moving = _spin_until(ex, lambda: bool(commands) and max(abs(v) for v in commands[-1]) > 0.05,
                             {"ros2 launch": proc}, {"ros2 launch": log})  # fmt: skip
        assert moving, f"the arm never moved; log: {log.read_text()[-3000:]}"
        busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
        _ctrl_c_once(proc, ex)
    finally:
        for b in busy:
            b.kill()
            b.wait()
        _stop([proc])
        ex.shutdown()
        probe.destroy_node()
    _assert_every_process_finished_cleanly(proc, log, LAUNCHED)
    assert "escalating to 'SIGTERM'" not in log.read_text()
    assert commands and commands[-1] == [0.0] * 6, f"last command {commands[-1:]}"


@needs_ros2launch
def test_launch_with_autostart_false_brings_the_nodes_up_in_order_and_ros2_lifecycle_set_stops_the_arm(
        ros_context, tmp_path):
    """autostart:=false: the launch file configures and activates target_node, ds_node, then ik_node; `ros2
    lifecycle set /ik_node deactivate` ramps the arm to rest and it stays there, `activate` moves it again."""
    probe = Node("launch_probe", context=ros_context)
    commands: list[list[float]] = []
    probe.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                              lambda m: commands.append(list(m.data)), command_qos(100))  # fmt: skip
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    proc, log = _launch(tmp_path, "managed", "sim:=true", "autostart:=false")
    running = {"ros2 launch": proc}, {"ros2 launch": log}

    def moving() -> bool:
        return bool(commands) and max(abs(v) for v in commands[-1]) > 0.01

    try:
        assert _spin_until(ex, moving, *running), f"the arm never moved; log: {log.read_text()[-3000:]}"
        out = log.read_text()
        started = [out.find(f"[{exe}]: {text}") for exe, text in
                   (("target_node", "listening on"), ("ds_node", "DS "), ("ik_node", "model "))]  # configure logs
        assert -1 not in started and started == sorted(started), f"not configured in order: {out[-3000:]}"
        set_ = _ros2_found(tmp_path, "lifecycle", "set", "/ik_node", "deactivate", "--no-daemon")
        assert "Transitioning successful" in set_.stdout, set_.stdout + set_.stderr
        assert _spin_until(ex, lambda: commands[-1] == [0.0] * 6, *running), "deactivate: zeros"
        quiet_since = [time.monotonic(), len(commands)]

        def quiet_for(s: float) -> bool:  # the messages in flight are in (spin_once takes one at a time)
            if len(commands) != quiet_since[1]:
                quiet_since[:] = [time.monotonic(), len(commands)]
            return time.monotonic() - quiet_since[0] > s

        assert _spin_until(ex, lambda: quiet_for(1.0), *running), "the inactive node sends nothing more"
        n_stopped = len(commands)
        assert commands[-1] == [0.0] * 6
        got = _ros2_found(tmp_path, "lifecycle", "get", "/ik_node", "--no-daemon")
        assert got.stdout.startswith("inactive"), got.stdout + got.stderr
        set_ = _ros2_found(tmp_path, "lifecycle", "set", "/ik_node", "activate", "--no-daemon")
        assert "Transitioning successful" in set_.stdout, set_.stdout + set_.stderr
        assert _spin_until(ex, lambda: len(commands) > n_stopped, *running), "activate: commands again"
        _ctrl_c_once(proc, ex)
    finally:
        _stop([proc])
        ex.shutdown()
        probe.destroy_node()
    _assert_every_process_finished_cleanly(proc, log, LAUNCHED)
    assert commands[-1] == [0.0] * 6, f"last command {commands[-1:]}"


def test_ros2_launch_composed_runs_grasp_controller_alone_to_a_grasp_and_stops_on_ctrl_c(ros_context, tmp_path):
    """composed:=true: grasp_controller instead of the three nodes, with its generated parameter file."""
    probe = Node("launch_probe", context=ros_context)
    status: list[str] = []
    probe.create_subscription(String, "/grasp_controller/status", lambda m: status.append(m.data), 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    proc, log = _launch(tmp_path, "composed", "sim:=true", "composed:=true")
    try:
        grasped = _spin_until(ex, lambda: "GRASPED" in status, {"ros2 launch": proc}, {"ros2 launch": log})
        assert grasped, f"no GRASPED on /grasp_controller/status; last: {status[-1:]}; log: {log.read_text()[-3000:]}"
        names = {n for n, _ in probe.get_node_names_and_namespaces()}
        _ctrl_c_once(proc, ex)
    finally:
        _stop([proc])
        ex.shutdown()
        probe.destroy_node()
    assert not names & {"target_node", "ds_node", "ik_node"}, names
    _assert_every_process_finished_cleanly(proc, log, ("grasp_controller", "fake_vicon", "ur5e_sim"))


def _sims_use_absolute_names() -> bool:
    sources = [CHECKOUT / "coupled_ds_ros" / "sim" / f for f in ("fake_vicon.py", "ur5e_sim.py")]
    return any(re.search(r'"/(joint_states|vicon/bottle/bottle|forward_velocity_controller/commands)"', s.read_text())
               for s in sources)  # fmt: skip


@needs_ros2launch
@pytest.mark.xfail(_sims_use_absolute_names(), run=False, strict=True,
                   reason="the simulators (sim/ur5e_sim.py) still use absolute topic names (/joint_states, "
                          "/forward_velocity_controller/commands, ...): under two namespaces the ik_nodes get no "
                          "joint states")  # fmt: skip
def test_two_namespaced_robots_grasp_side_by_side_in_one_graph(ros_context, tmp_path):
    """robot1 runs the three separate nodes on a still bottle, robot2 the composed grasp_controller on a
    carried one, each under its namespace in one graph: both grasp, and every node is listed under its robot.

    Why one of each: one simulated stack of separate nodes takes about 1.2 cores at the shipped 500 Hz (ps,
    idle 2-core machine: ik_node 0.37, ds_node 0.33, target_node 0.21, ur5e_sim 0.21, fake_vicon 0.08), the
    composed one about 0.85; two separate stacks ask more than a 2-core machine has, and a loop starved that
    far hovers in and out of the grasp tolerance (measured: minutes without a 0.3 s dwell). Both launch
    variants are namespaced here, each with its own remappings.
    """
    from coupled_ds_ros.ros.status import status_qos

    robots = {"robot1": ("static", "ik_node", ()), "robot2": ("carried", "grasp_controller", ("composed:=true",))}
    probe = Node("two_robot_probe", context=ros_context)
    status: dict[str, list[str]] = {ns: [] for ns in robots}
    for ns, (_, controller, _) in robots.items():
        probe.create_subscription(String, f"/{ns}/{controller}/status",
                                  lambda m, got=status[ns]: got.append(m.data), status_qos())  # fmt: skip
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    procs, logs = {}, {}
    for ns, (scenario, _, extra) in robots.items():
        procs[ns], logs[ns] = _launch(tmp_path, ns, "sim:=true", f"namespace:={ns}", f"scenario:={scenario}", *extra)
    try:
        both = _spin_until(ex, lambda: all("GRASPED" in s for s in status.values()), procs, logs)
        assert both, {ns: _state_changes(logs[ns]) for ns in status if "GRASPED" not in status[ns]}
        expected = {f"/{ns}/{exe}" for ns in ("robot1",) for exe in LAUNCHED}
        expected |= {f"/robot2/{exe}" for exe in ("grasp_controller", "fake_vicon", "ur5e_sim")}
        end = time.monotonic() + DEADLINE_S
        names: list[str] = []
        while time.monotonic() < end:  # a --no-daemon listing sees what its discovery found so far
            names = _ros2(tmp_path, "node", "list", "--no-daemon", "--spin-time", "5").stdout.split()
            if expected <= set(names):
                break
            time.sleep(1.0)
        assert expected <= set(names), sorted(expected - set(names))
    finally:
        _stop(list(procs.values()), twice=False)  # the double Ctrl-C has its own test
        ex.shutdown()
        probe.destroy_node()
    for ns, p in procs.items():
        assert p.returncode == 0, logs[ns].read_text()[-3000:]
