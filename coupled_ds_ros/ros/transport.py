"""The DDS transport every loop process starts with: Fast DDS over UDP, without shared memory.

Fast DDS's shared-memory transport (SHM) stalls a process's publishers. When a new local participant
appears, its port health check sleeps 333 ms while holding the participant's send-resources lock, and every
``publish()`` of the process waits behind it (docs/discovery_stalls.md). A participant that dies by SIGKILL
does the same to its peers for 1–2 s. We measured this in the fault suite's ``kill_ds_node`` case, which
SIGKILLs ds_node while the arm moves:

- ik_node's stop came 1.07 s and 2.05 s after the kill in 2 of 5 runs (a whole `make test`, and four runs
  of the case alone on an idle 2-core machine), against 0.1–0.3 s otherwise: a UR velocity controller
  would have driven the arm on at its last speed that long;
- with the loop on UDP only, 0 of 6 runs were late.

So :func:`apply_loop_transport` runs before ``rclpy.init`` in every executable of the loop
(:func:`coupled_ds_ros.ros.runtime.spin_until_shutdown`), and chooses by the discovery range the user asked
for:

- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: ``config/fastdds_udp_loopback.xml`` with the range
  ``SYSTEM_DEFAULT``. The isolation is the same as LOCALHOST (UDP bound to 127.0.0.1, unicast discovery to
  localhost, no multicast), without the SHM that rmw_fastrtps adds in LOCALHOST whatever a profile says.
  LOCALHOST tools (``ros2 topic echo``, rviz) still see the loop.
- unset, ``SUBNET`` or ``SYSTEM_DEFAULT`` without a profile: ``config/fastdds_udp.xml``, UDPv4 on every
  interface (the Vicon bridge may be on another host).

The environment is left as it is when:

- the user configured Fast DDS themselves (``FASTRTPS_DEFAULT_PROFILES_FILE`` set);
- another RMW is chosen (``RMW_IMPLEMENTATION`` not ``rmw_fastrtps_cpp``);
- there are static peers (``ROS_STATIC_PEERS``), which the profiles do not carry;
- the range is ``OFF``;
- ``COUPLED_DS_DDS_TRANSPORT=system`` asks for it (e.g. to measure SHM itself).
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

from coupled_ds_ros.paths import config_file

__all__ = ["CHOICE_ENV", "PROFILE_ENV", "RANGE_ENV", "UDP_LOOPBACK_PROFILE", "UDP_PROFILE", "apply_loop_transport",
           "loop_transport"]

PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: ``udp`` (default): the loop's own transport, as the module docstring says; ``system``: the environment's
CHOICE_ENV = "COUPLED_DS_DDS_TRANSPORT"
CHOICES = ("udp", "system")
UDP_LOOPBACK_PROFILE = "fastdds_udp_loopback.xml"
UDP_PROFILE = "fastdds_udp.xml"


def loop_transport(env: MutableMapping[str, str]) -> tuple[dict[str, str], str]:
    """What to set in ``env`` for the loop's transport, and one line that says why (for the log).

    Raises ValueError for a ``COUPLED_DS_DDS_TRANSPORT`` that is not one of ``udp``, ``system``.
    """
    choice = env.get(CHOICE_ENV, "udp").strip().lower() or "udp"
    if choice not in CHOICES:
        raise ValueError(f"{CHOICE_ENV}={env[CHOICE_ENV]!r} is not one of {', '.join(CHOICES)}")
    if choice == "system":
        return {}, f"DDS as the environment has it ({CHOICE_ENV}=system)"
    if env.get(PROFILE_ENV):
        return {}, f"DDS as the environment has it (your Fast DDS profile {env[PROFILE_ENV]})"
    rmw = env.get("RMW_IMPLEMENTATION", "")
    if rmw and rmw != "rmw_fastrtps_cpp":
        return {}, f"DDS as the environment has it (RMW_IMPLEMENTATION={rmw})"
    if env.get("ROS_STATIC_PEERS", "").strip():
        return {}, "DDS as the environment has it (ROS_STATIC_PEERS set)"
    discovery = env.get(RANGE_ENV, "").strip().upper()
    if discovery == "OFF":
        return {}, f"DDS as the environment has it ({RANGE_ENV}=OFF)"
    if discovery == "LOCALHOST":
        profile = config_file(UDP_LOOPBACK_PROFILE)
        changes = {RANGE_ENV: "SYSTEM_DEFAULT", PROFILE_ENV: str(profile)}
        why = (f"Fast DDS over UDP on 127.0.0.1 without shared memory ({UDP_LOOPBACK_PROFILE}, for "
               f"{RANGE_ENV}=LOCALHOST)")
    else:
        profile = config_file(UDP_PROFILE)
        changes = {PROFILE_ENV: str(profile)}
        why = f"Fast DDS over UDP without shared memory ({UDP_PROFILE})"
    if not profile.is_file():
        return {}, f"DDS as the environment has it: {profile} is not installed"
    return changes, f"{why}; {CHOICE_ENV}=system keeps the environment's (docs/discovery_stalls.md)"


def apply_loop_transport(env: MutableMapping[str, str] | None = None) -> str:
    """Set the loop's transport in ``env`` (default ``os.environ``; call before ``rclpy.init``). Returns the
    line to log."""
    target = os.environ if env is None else env
    changes, why = loop_transport(target)
    target.update(changes)
    return why
