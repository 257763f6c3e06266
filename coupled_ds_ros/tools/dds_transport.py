"""The DDS transport of a run: Jazzy's ``LOCALHOST`` range, or UDP on loopback without shared memory.

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, rmw_fastrtps (Jazzy, 8.4.1,
``rmw_fastrtps_shared_cpp/src/participant.cpp``) replaces the participant's transports with its own pair:
Fast DDS's shared-memory transport and UDPv4, whatever an XML profile says. Fast DDS's shared memory
stalls every ``publish()`` of a process for 333 ms when the process discovers a new local participant and
the port's health check sleeps inside the send-resources lock (docs/discovery_stalls.md). The profile
``config/fastdds_udp_loopback.xml`` gives the same isolation as ``LOCALHOST`` (unicast discovery to
127.0.0.1, sockets bound to 127.0.0.1, no multicast) without shared memory; it needs
``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` so that rmw_fastrtps leaves the profile's transports alone.

Fast DDS reads the profile file once per process, when the first participant is created: set the
environment before ``rclpy.init`` (a fresh process), then :func:`check_udp_loopback` proves it took effect.
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from coupled_ds_ros.paths import config_file
from coupled_ds_ros.ros.transport import CHOICE_ENV, PROFILE_ENV, RANGE_ENV, UDP_LOOPBACK_PROFILE

#: the transports a run of the fault suite or a benchmark can ask for
TRANSPORTS = ("localhost", "udp-loopback")


def transport_env(transport: str, env: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default ``os.environ``) for ``transport`` (one of :data:`TRANSPORTS`).

    ``localhost``: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and no Fast DDS profile file, with shared
    memory (``COUPLED_DS_DDS_TRANSPORT=system``: the loop's processes keep it, :mod:`coupled_ds_ros.ros.transport`).
    ``udp-loopback``: ``SYSTEM_DEFAULT`` and ``FASTRTPS_DEFAULT_PROFILES_FILE`` = the shipped loopback profile
    (what the loop's processes choose themselves under LOCALHOST).
    """
    out = dict(os.environ if env is None else env)
    if transport == "localhost":
        out[RANGE_ENV] = "LOCALHOST"
        out.pop(PROFILE_ENV, None)
        out[CHOICE_ENV] = "system"
        return out
    if transport == "udp-loopback":
        profile = config_file(UDP_LOOPBACK_PROFILE)
        if not profile.is_file():
            raise FileNotFoundError(f"the Fast DDS profile {profile} is not installed (config/{UDP_LOOPBACK_PROFILE})")
        out[RANGE_ENV] = "SYSTEM_DEFAULT"
        out[PROFILE_ENV] = str(profile)
        return out
    raise ValueError(f"transport {transport!r} is not one of {', '.join(TRANSPORTS)}")


@dataclass(frozen=True)
class ProcessTransports:
    """What a process's DDS participants use, read from Linux's ``/proc``.

    ``shm_threads``: threads Fast DDS names ``dds.shm.*`` (shared-memory listeners and watchdog).
    ``udp_addresses``: local IPv4/IPv6 addresses of the process's UDP sockets (``127.0.0.1``, ``0.0.0.0`` …).
    """

    pid: int
    shm_threads: tuple[str, ...]
    udp_addresses: tuple[str, ...]

    @property
    def udp_loopback_only(self) -> bool:
        """No shared memory, at least one UDP socket, every one bound to a loopback address."""
        return (not self.shm_threads and bool(self.udp_addresses)
                and all(a.startswith("127.") or a == "::1" for a in self.udp_addresses))


def _address(hex_addr: str) -> str:
    raw = bytes.fromhex(hex_addr)
    if len(raw) == 4:  # /proc/net/udp: the IPv4 address in host (little-endian) order
        return ".".join(str(b) for b in raw[::-1])
    words = [raw[i:i + 4][::-1] for i in range(0, 16, 4)]  # /proc/net/udp6: four host-order 32-bit words
    return str(ipaddress.IPv6Address(b"".join(words)))


def process_transports(pid: int | None = None) -> ProcessTransports:
    """The shared-memory threads and UDP socket addresses of process ``pid`` (default: this one)."""
    pid = os.getpid() if pid is None else int(pid)
    proc = Path(f"/proc/{pid}")
    threads = []
    for task in sorted((proc / "task").iterdir()):
        try:
            threads.append((task / "comm").read_text().strip())
        except OSError:  # the thread ended meanwhile
            continue
    inodes = set()
    for fd in (proc / "fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    addresses = []
    for table in ("udp", "udp6"):
        try:
            lines = (proc / "net" / table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 9 and fields[9] in inodes:
                addresses.append(_address(fields[1].split(":")[0]))
    return ProcessTransports(pid, tuple(t for t in threads if t.startswith("dds.shm")), tuple(sorted(addresses)))


def check_udp_loopback(pid: int | None = None) -> ProcessTransports:
    """Raise ``RuntimeError`` unless process ``pid`` (default: this one, after ``rclpy.init``) uses UDP on
    loopback only, without shared memory: the profile did not take effect (set after the first participant,
    or overridden by ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)."""
    seen = process_transports(pid)
    if not seen.udp_loopback_only:
        raise RuntimeError(
            f"process {seen.pid} does not use UDP on loopback only: shared-memory threads {list(seen.shm_threads)}, "
            f"UDP sockets on {list(seen.udp_addresses)} ({RANGE_ENV}={os.environ.get(RANGE_ENV)!r}, "
            f"{PROFILE_ENV}={os.environ.get(PROFILE_ENV)!r}; both must be set before the first participant)"
        )
    return seen
