"""The ament layout a ROS user relies on, and the executables as separate processes on loopback DDS."""

import ast
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory, get_resource
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String

from coupled_ds_ros.ros.interfaces import command_qos, sensor_qos

PACKAGE = "coupled_ds_ros"
EXECUTABLES = ("target_node", "ds_node", "ik_node", "lifecycle_manager", "fake_vicon", "ur5e_sim", "grasp_sim",
               "coupled-ds")
CHECKOUT = Path(__file__).resolve().parent.parent
SOURCES = ("package.xml", "setup.py", "setup.cfg", "pytest.ini", "resource", "coupled_ds_ros", "config", "launch",
           "urdf", "test")  # fmt: skip
# Keys that look right but do not install on Jazzy / Ubuntu 24.04 (docs/packaging.md, "Not declared").
INVALID_KEYS = {"example-robot-data", "example_robot_data", "python3-numba", "python3-rosbags", "rosbags"}


def _package_xml_keys() -> dict[str, str]:
    import xml.etree.ElementTree as ET

    root = ET.parse(CHECKOUT / "package.xml").getroot()
    keys: dict[str, str] = {}
    for tag, kind in (("exec_depend", "exec"), ("test_depend", "test"), ("depend", "exec"), ("build_depend", "build")):
        for el in root.findall(tag):
            assert el.text and el.text.strip() not in keys, f"{tag} {el.text!r} empty or declared twice"
            keys[el.text.strip()] = kind
    return keys


def _documented_keys() -> dict[str, tuple[str, str, str]]:
    text = (CHECKOUT / "docs" / "packaging.md").read_text()
    section = text.split("## package.xml keys", 1)[1].split("\n## ", 1)[0]
    rows: dict[str, tuple[str, str, str]] = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = (cells[1], cells[2], cells[3])
    return rows


def test_every_package_xml_key_is_documented_with_its_source_and_reason():
    declared, documented = _package_xml_keys(), _documented_keys()
    assert set(declared) == set(documented), (
        f"in package.xml only: {sorted(set(declared) - set(documented))}; "
        f"in docs/packaging.md only: {sorted(set(documented) - set(declared))}"
    )
    for key, (kind, source, why) in documented.items():
        assert kind == declared[key], f"{key}: {kind} in the docs, {declared[key]} in package.xml"
        assert source.startswith(("Jazzy: ", "rosdep/python.yaml", "rosdep/base.yaml")), f"{key}: source {source!r}"
        assert len(why.split()) >= 2, f"{key}: no reason given"
    assert not INVALID_KEYS & set(declared), f"keys without a Jazzy/24.04 install: {INVALID_KEYS & set(declared)}"


def test_the_launch_file_imports_are_declared_dependencies():
    tree = ast.parse((CHECKOUT / "launch" / "grasp.launch.py").read_text())
    imported = {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported <= set(_package_xml_keys()), imported - set(_package_xml_keys())


def test_setup_py_gives_colcon_pytest_as_a_test_dependency():
    from colcon_core.task.python.test import has_test_dependency
    from colcon_python_setup_py.package_identification.python_setup_py import get_setup_information

    info = get_setup_information(CHECKOUT / "setup.py")
    assert has_test_dependency(info, "pytest"), info.get("extras_require")


def test_package_is_registered_in_the_ament_index_with_its_shared_files():
    _, share_path = get_resource("packages", PACKAGE)
    assert share_path
    share = Path(get_package_share_directory(PACKAGE))
    for rel in ("package.xml", "config/default_demo.csv", "config/ds_node.yaml", "urdf/ur5e.urdf",
                "launch/grasp.launch.py"):  # fmt: skip
        assert (share / rel).is_file(), rel


def test_every_executable_is_where_ros2_run_looks_for_it():
    lib = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE
    for exe in EXECUTABLES:
        path = lib / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    out = subprocess.run([str(lib / "coupled-ds"), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "rollout" in out.stdout


def test_launch_file_names_existing_executables_and_parameter_files():
    tree = ast.parse((CHECKOUT / "launch" / "grasp.launch.py").read_text())
    constants = {t.id: ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                 for t in n.targets if isinstance(t, ast.Name) and t.id.isupper()}  # fmt: skip
    sims = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", "") == "node" and n.args}  # fmt: skip
    control = {*constants["CONTROL_NODES"], constants["COMPOSED"]}
    assert control == {"target_node", "ds_node", "ik_node", "grasp_controller"}
    assert sims == set(constants["SIM_NODES"]) == {"fake_vicon", "ur5e_sim"}
    scripts = (CHECKOUT / "setup.py").read_text()
    for name in control | sims | {constants["MANAGER"]}:
        assert f'"{name} = coupled_ds_ros.' in scripts, f"{name} is not a console script"
    for name in control | sims:
        assert (CHECKOUT / "config" / f"{name}.yaml").is_file()


@pytest.mark.skipif(shutil.which("colcon", path=str(Path(sys.executable).parent)) is None,
                    reason="colcon is not installed in this environment")  # fmt: skip
def test_colcon_build_installs_executables_and_the_ament_index_entry(tmp_path):
    src = tmp_path / "src" / PACKAGE
    src.mkdir(parents=True)
    for name in SOURCES:
        item = CHECKOUT / name
        if item.is_dir():
            shutil.copytree(item, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(item, src / name)
    colcon = Path(sys.executable).parent / "colcon"
    env = {**os.environ, "COLCON_HOME": str(tmp_path / "colcon_home")}
    result = subprocess.run(
        [str(colcon), "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(tmp_path / "src"),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    install = tmp_path / "install" / PACKAGE
    for exe in EXECUTABLES:
        assert (install / "lib" / PACKAGE / exe).is_file(), exe
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (install / "share" / PACKAGE / "config" / "default_demo.csv").is_file()
    assert (install / "share" / PACKAGE / "urdf" / "ur5e.urdf").is_file()
    site = next((install / "lib").glob("python3*/site-packages"))
    # numba compiled at build time for the installed sources: the first tick from install/ loads, not compiles.
    from coupled_ds_ros.core._kernels import HAVE_NUMBA

    if HAVE_NUMBA:
        probe = (
            "import coupled_ds_ros, sys; from coupled_ds_ros.core import _kernels as k;"
            "from coupled_ds_ros.ros.runtime import warm_compiled_kernels as w; w();"
            "print(coupled_ds_ros.__file__); print(sum(k.ds_twist.stats.cache_misses.values()),"
            "sum(k.ds_twist.stats.cache_hits.values()))"
        )  # fmt: skip
        penv = {**env, "PYTHONPATH": str(site)}
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, env=penv,
                             cwd=tmp_path)  # fmt: skip
        assert out.returncode == 0, out.stderr
        where, counts = out.stdout.strip().splitlines()[-2:]
        assert where.startswith(str(site)), where
        misses, hits = (int(v) for v in counts.split())
        assert misses == 0 and hits >= 1, f"ds_twist compiled again from install/: {misses} misses, {hits} hits"
    # colcon test runs pytest (a small selection here; the README's command runs the whole suite).
    result = subprocess.run(
        [str(colcon), "--log-base", str(tmp_path / "log"), "test", "--base-paths", str(tmp_path / "src"),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install"),
         "--pytest-args", "test/test_quaternion.py"],
        capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    summary = subprocess.run([str(colcon), "test-result", "--test-result-base", str(tmp_path / "build")],
                             capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)  # fmt: skip
    match = re.search(r"Summary: (\d+) tests, (\d+) errors, (\d+) failures", summary.stdout)
    assert match, summary.stdout + summary.stderr
    assert int(match[1]) > 0 and match[2] == "0" and match[3] == "0", summary.stdout


def test_separate_processes_complete_a_grasp_and_stop_with_zeros(ros_context, tmp_path):
    lib = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE
    share = Path(get_package_share_directory(PACKAGE))
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "log"), "PYTHONUNBUFFERED": "1"}
    procs = {}
    for exe in ("ur5e_sim", "ik_node", "ds_node", "target_node", "fake_vicon"):
        log = (tmp_path / f"{exe}.log").open("w")
        procs[exe] = subprocess.Popen(
            [str(lib / exe), "--ros-args", "--params-file", str(share / "config" / f"{exe}.yaml")],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )
    probe = Node("multiprocess_probe", context=ros_context)
    status, commands = [], []
    probe.create_subscription(String, "/ik_node/status", lambda m: status.append(m.data), 10)
    probe.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                              lambda m: commands.append(list(m.data)), command_qos(100))  # fmt: skip
    gripper = []
    probe.create_subscription(Float64MultiArray, "/gripper_controller/commands",
                              lambda m: gripper.append(list(m.data)), sensor_qos())  # fmt: skip
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not (status and status[-1] == "GRASPED"):
            ex.spin_once(timeout_sec=0.05)
            for exe, p in procs.items():
                assert p.poll() is None, f"{exe} exited: {(tmp_path / f'{exe}.log').read_text()[-2000:]}"
        assert status and status[-1] == "GRASPED", f"last ik_node status: {status[-1:] or 'none'}"
        assert any(abs(c[0] - 0.7929) < 1e-6 for c in gripper if c)
        assert max(max(abs(v) for v in c) for c in commands if c) <= 1.5 + 1e-9  # the IK speed bound
        # Stop the IK node while the DS still runs: its last word must be zeros.
        procs["ik_node"].send_signal(signal.SIGINT)
        assert procs["ik_node"].wait(timeout=15) == 0
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert commands[-1] == [0.0] * 6
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        probe.destroy_node()
    for exe in ("ds_node", "target_node", "fake_vicon", "ur5e_sim"):
        assert procs[exe].returncode == 0, f"{exe}: exit {procs[exe].returncode}"
