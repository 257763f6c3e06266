"""The loopback UDP profile (config/fastdds_udp_loopback.xml) and why LOCALHOST cannot carry it.

Each test runs fresh processes: Fast DDS reads its profile file once per process, at the first participant.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from coupled_ds_ros.tools.dds_transport import ProcessTransports, _address, transport_env
from coupled_ds_ros.tools.domains import claim_domain

# A subscriber that starts a publisher process, counts what arrives, and reports its own transports.
PEERS = r"""
import json, os, subprocess, sys, time
import rclpy
from std_msgs.msg import String
from coupled_ds_ros.tools.dds_transport import process_transports
rclpy.init()
node = rclpy.create_node("listener")
got = []
node.create_subscription(String, "/transport_probe", lambda m: got.append(m.data), 10)
talker = subprocess.Popen([sys.executable, "-c", '''
import time, rclpy
from std_msgs.msg import String
rclpy.init(); n = rclpy.create_node("talker"); pub = n.create_publisher(String, "/transport_probe", 10)
end = time.monotonic() + 30.0
while time.monotonic() < end:
    pub.publish(String(data="x")); time.sleep(0.05)
'''])
deadline = time.monotonic() + 30.0
while len(got) < 5 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
seen = process_transports()
talker_seen = process_transports(talker.pid)
talker.kill(); talker.wait()
print(json.dumps({"received": len(got), "shm_threads": seen.shm_threads, "udp": seen.udp_addresses,
                  "loopback_only": seen.udp_loopback_only, "talker_loopback_only": talker_seen.udp_loopback_only}))
"""


def _run_peers(transport: str) -> dict:
    domain = claim_domain()
    try:
        env = transport_env(transport)
        env["ROS_DOMAIN_ID"] = str(domain.domain_id)
        done = subprocess.run([sys.executable, "-c", PEERS], env=env, capture_output=True, text=True, timeout=120)
    finally:
        domain.release()
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_udp_loopback_profile_discovers_across_processes_on_loopback_sockets_without_shared_memory():
    seen = _run_peers("udp-loopback")
    assert seen["received"] >= 5, seen
    assert seen["shm_threads"] == [], seen
    assert seen["udp"] and all(a == "127.0.0.1" for a in seen["udp"]), seen
    assert seen["loopback_only"] and seen["talker_loopback_only"], seen


def test_localhost_range_runs_fast_dds_shared_memory_whatever_the_profile_says():
    """Jazzy's rmw_fastrtps replaces the transports under LOCALHOST: the reason the profile needs SYSTEM_DEFAULT."""
    domain = claim_domain()
    try:
        env = transport_env("udp-loopback")
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the profile file stays set
        env["ROS_DOMAIN_ID"] = str(domain.domain_id)
        program = ("import json, rclpy\nfrom coupled_ds_ros.tools.dds_transport import process_transports\n"
                   "rclpy.init(); n = rclpy.create_node('probe')\n"
                   "print(json.dumps(list(process_transports().shm_threads)))")
        done = subprocess.run([sys.executable, "-c", program], env=env, capture_output=True, text=True, timeout=60)
    finally:
        domain.release()
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]), "no dds.shm threads under LOCALHOST"


def test_check_udp_loopback_refuses_a_process_with_shared_memory():
    domain = claim_domain()
    try:
        env = transport_env("localhost")
        env["ROS_DOMAIN_ID"] = str(domain.domain_id)
        program = ("import rclpy\nfrom coupled_ds_ros.tools.dds_transport import check_udp_loopback\n"
                   "rclpy.init(); n = rclpy.create_node('probe')\ncheck_udp_loopback()")
        done = subprocess.run([sys.executable, "-c", program], env=env, capture_output=True, text=True, timeout=60)
    finally:
        domain.release()
    assert done.returncode != 0
    assert "does not use UDP on loopback only: shared-memory threads ['dds.shm" in done.stderr


def test_proc_net_addresses_are_decoded_in_host_byte_order():
    assert _address("0100007F") == "127.0.0.1"
    assert _address("00000000") == "0.0.0.0"
    assert _address("00000000000000000000000001000000") == "::1"


def test_an_unknown_transport_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="localhost, udp-loopback"):
        transport_env("shm")


def test_loopback_only_needs_udp_sockets_all_on_loopback_and_no_shared_memory():
    assert ProcessTransports(1, (), ("127.0.0.1", "127.0.0.1")).udp_loopback_only
    assert not ProcessTransports(1, (), ()).udp_loopback_only  # no participant yet: nothing proven
    assert not ProcessTransports(1, (), ("127.0.0.1", "0.0.0.0")).udp_loopback_only
    assert not ProcessTransports(1, ("dds.shm.7000",), ("127.0.0.1",)).udp_loopback_only


def test_the_robot_pc_profile_is_udp_only_for_every_interface():
    """config/fastdds_udp.xml (robot PC, default discovery range): not run here, its traffic would leave
    loopback; its structure is what Fast DDS reads: the one UDPv4 transport, no built-in ones (shared memory)."""
    import xml.etree.ElementTree as ET

    from coupled_ds_ros.paths import config_file

    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(config_file("fastdds_udp.xml")).getroot()
    transports = root.findall("f:transport_descriptors/f:transport_descriptor", ns)
    assert [t.findtext("f:type", namespaces=ns) for t in transports] == ["UDPv4"]
    participant = root.find("f:participant", ns)
    assert participant.get("is_default_profile") == "true"
    rtps = participant.find("f:rtps", ns)
    assert rtps.findtext("f:useBuiltinTransports", namespaces=ns) == "false"
    used = [e.text for e in rtps.findall("f:userTransports/f:transport_id", ns)]
    assert used == [transports[0].findtext("f:transport_id", namespaces=ns)]
    assert root.find(".//f:interfaceWhiteList", ns) is None  # every interface: the Vicon bridge may be remote
