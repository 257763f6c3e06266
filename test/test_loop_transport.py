"""The transport every loop process chooses before rclpy.init (ros/transport.py): UDP without Fast DDS shared
memory, unless the user configured DDS; and a node started as a user starts it ends up that way."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros.transport import apply_loop_transport, loop_transport
from coupled_ds_ros.tools.dds_transport import process_transports
from coupled_ds_ros.tools.domains import claim_domain

LOOPBACK = str(config_file("fastdds_udp_loopback.xml"))
UDP = str(config_file("fastdds_udp.xml"))
BASE = {"ROS_DOMAIN_ID": "42"}


def test_under_localhost_the_loop_takes_the_loopback_udp_profile_with_the_range_that_keeps_it():
    changes, why = loop_transport({**BASE, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert changes == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT", "FASTRTPS_DEFAULT_PROFILES_FILE": LOOPBACK}
    assert "without shared memory" in why and "COUPLED_DS_DDS_TRANSPORT=system" in why


@pytest.mark.parametrize("discovery", [None, "SUBNET", "SYSTEM_DEFAULT", "subnet"])
def test_with_the_default_or_subnet_range_the_loop_takes_udp_on_every_interface(discovery):
    env = dict(BASE) if discovery is None else {**BASE, "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery}
    changes, _ = loop_transport(env)
    assert changes == {"FASTRTPS_DEFAULT_PROFILES_FILE": UDP}


@pytest.mark.parametrize(("extra", "said"), [
    ({"COUPLED_DS_DDS_TRANSPORT": "system"}, "COUPLED_DS_DDS_TRANSPORT=system"),
    ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_profile.xml"}, "your Fast DDS profile /etc/my_profile.xml"),
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, "RMW_IMPLEMENTATION=rmw_cyclonedds_cpp"),
    ({"ROS_STATIC_PEERS": "192.168.1.7"}, "ROS_STATIC_PEERS set"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}, "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF"),
])
def test_a_user_who_configured_dds_keeps_it_and_the_log_line_says_why(extra, said):
    changes, why = loop_transport({**BASE, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra})
    assert changes == {}
    assert why.startswith("DDS as the environment has it") and said in why


def test_fast_dds_named_explicitly_is_still_fast_dds():
    changes, _ = loop_transport({**BASE, "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"})
    assert changes == {"FASTRTPS_DEFAULT_PROFILES_FILE": UDP}


def test_an_unknown_choice_is_refused_with_the_choices():
    with pytest.raises(ValueError, match=r"^COUPLED_DS_DDS_TRANSPORT='shm' is not one of udp, system$"):
        loop_transport({**BASE, "COUPLED_DS_DDS_TRANSPORT": "shm"})


def test_apply_sets_the_changes_in_the_mapping_it_is_given():
    env = {**BASE, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    apply_loop_transport(env)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == LOOPBACK


def _start_fake_vicon(tmp_path: Path, **extra: str) -> tuple[subprocess.Popen, Path, object]:
    domain = claim_domain()
    ours = ("FASTRTPS_DEFAULT_PROFILES_FILE", "COUPLED_DS_DDS_TRANSPORT")
    env = {k: v for k, v in os.environ.items() if k not in ours}
    env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain.domain_id),
                "ROS_LOG_DIR": str(tmp_path), "ROS_HOME": str(tmp_path), **extra})  # fmt: skip
    log = tmp_path / "fake_vicon.log"
    exe = Path(sys.executable).parent.parent / "lib" / "coupled_ds_ros" / "fake_vicon"
    proc = subprocess.Popen([sys.executable, str(exe)], env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
    return proc, log, domain


def _transports_once_running(proc: subprocess.Popen, log: Path):
    deadline = time.monotonic() + 120.0  # generous: start-up under a loaded CPU
    while time.monotonic() < deadline and proc.poll() is None:
        seen = process_transports(proc.pid)
        if seen.udp_addresses and "DDS" in log.read_text():
            return seen
        time.sleep(0.2)
    raise AssertionError(f"fake_vicon did not start (exit {proc.poll()}): {log.read_text()[-2000:]}")


def _stop(proc: subprocess.Popen, domain) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    domain.release()


def test_a_loop_executable_started_under_localhost_runs_udp_on_loopback_without_shared_memory(tmp_path):
    proc, log, domain = _start_fake_vicon(tmp_path)
    try:
        seen = _transports_once_running(proc, log)
        assert seen.udp_loopback_only, seen  # no dds.shm thread, every UDP socket on 127.0.0.1
        assert "without shared memory" in log.read_text()
    finally:
        _stop(proc, domain)


def test_with_the_system_choice_the_same_executable_keeps_fast_dds_shared_memory(tmp_path):
    proc, log, domain = _start_fake_vicon(tmp_path, COUPLED_DS_DDS_TRANSPORT="system")
    try:
        seen = _transports_once_running(proc, log)
        assert seen.shm_threads, seen
    finally:
        _stop(proc, domain)
