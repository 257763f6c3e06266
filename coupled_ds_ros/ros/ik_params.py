"""``ik_node`` parameters (declared with units and ranges) and the objects they configure."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

from coupled_ds_ros.control.gripper import GripperBackend
from coupled_ds_ros.control.ik_supervisor import COMMAND_INTERFACES, IkConfig, IkSupervisor
from coupled_ds_ros.control.workspace import Workspace
from coupled_ds_ros.core.kinematics import (
    ROBOTIQ_2F85_TCP_OFFSET_M,
    UR_JOINT_NAMES,
    ArmKinematics,
    DlsConfig,
)
from coupled_ds_ros.paths import urdf_file
from coupled_ds_ros.ros.graph_guard import SOURCE_PARAM_SPECS
from coupled_ds_ros.ros.gripper_backends import GRIPPER_PARAM_SPECS, GRIPPER_REBUILD_PARAMS, validate_gripper_params
from coupled_ds_ros.ros.params import ParamSpec

P = ParamSpec
PARAM_SPECS: tuple[ParamSpec, ...] = (
    P("rate_hz", 500.0, "joint velocity command rate", "Hz", 1.0, 2000.0),
    P("command_timeout_s", 0.1, "twist or joint states older than this stop the arm", "s", 0.001, 5.0),
    P("twist_max_age_s", 0.5, "a twist whose header stamp is further than this from this node's clock (past or "
      "future) is refused", "s", 0.001, 60.0),
    P("allow_unstamped_twist", False, "accept twists with a zero header stamp (timed by receipt only); off: a "
      "zero stamp is refused, since it skips the age check"),
    P("max_input_linear_speed_m_s", 3.0, "a twist faster than this is corrupt: zeros (the DS never asks for it)",
      "m/s", 0.01, 100.0),
    P("max_input_angular_speed_rad_s", 8.0, "a twist turning faster than this is corrupt: zeros", "rad/s",
      0.01, 1000.0),
    P("target_timeout_s", 0.5, "a grasp target older than this cannot trigger a close", "s", 0.01, 60.0),
    P("command_interface", "velocity", "velocity: joint velocities to forward_velocity_controller (keeps the last "
      "command: a dead node leaves the arm moving); position: integrated joint positions to "
      "forward_position_controller (a dead node leaves the arm holding still)", choices=COMMAND_INTERFACES,
      read_only=True),
    P("resume_after_s", 0.1, "after a stop for bad or stale input, every input must be good this long before the "
      "arm moves again (no stop-start chatter)", "s", 0.0, 5.0),
    P("max_stop_time_s", 0.3, "a stop ramps down within the acceleration limit, faster if needed to end within "
      "this", "s", 0.002, 5.0),
    P("follow_timeout_s", 0.3, "the arm not executing the command this long (protective stop, paused, speed "
      "slider at 0) gives HOLD", "s", 0.02, 10.0),
    P("hold_s", 0.5, "time in HOLD before probing whether the arm follows again", "s", 0.0, 60.0),
    P("startup_graph_wait_s", 1.0, "after start-up, zeros only until a graph check made this long after the "
      "start (DDS discovery settled) found nobody else on the command topic and one source per input "
      "(source_check_period_s 0: no check, no wait)", "s", 0.0, 30.0, read_only=True),
    P("damping_max", 0.05, "DLS damping λ_max at an exact singularity", "m", 0.0, 1.0),
    P("singular_threshold", 0.05, "smallest singular value of J below which damping starts", "m", 1e-4, 1.0),
    P("joint_speed_limit_rad_s", 1.5, "joint speed bound (one scale factor; the UR5e can do π)", "rad/s", 0.01,
      math.pi),
    P("joint_accel_limit_rad_s2", 10.0, "joint acceleration bound (one factor)", "rad/s^2", 0.1, 1000.0),
    P("limit_margin_rad", 0.2, "distance to a position bound over which motion toward it stops", "rad",
      0.001, 1.0),
    P("wrist_singularity_margin_rad", 0.4, "wrist 2 is kept this far from its singular positions k*pi (wrist 1 and "
      "wrist 3 axes aligned) as from a position bound (limit_margin_rad applies beyond it): the other joints take "
      "the motion over, so the IK never turns the wrist through the singularity into the branch that puts wrist 1 "
      "below wrist 2, next to the table; 0: off", "rad", 0.0, 1.0),
    P("robot_description", "", "URDF text; empty: the shipped UR5e. A robot_description topic message is taken "
      "at start-up (or by ~/reload_robot_description) only when its kinematics match this model",
      read_only=True),
    P("robot_description_tolerance_m", 0.01, "a robot_description message whose TCP differs from the configured "
      "model by more than this (or 0.01 rad) is refused", "m", 0.0, 1.0, read_only=True),
    P("joint_names", list(UR_JOINT_NAMES), "arm joints, in the order of the command", read_only=True),
    P("base_frame", "base_link", "frame of twists, targets and the TCP pose (the same for every node)",
      read_only=True),
    P("tip_frame", "tool0", "frame the TCP offset is expressed in", read_only=True),
    P("tcp_offset_xyz", list(ROBOTIQ_2F85_TCP_OFFSET_M), "TCP position in the tip frame", "m", -2.0, 2.0,
      read_only=True),
    P("tcp_offset_quat_wxyz", [1.0, 0.0, 0.0, 0.0], "TCP orientation in the tip frame, scalar-first", "",
      -1.0, 1.0, read_only=True),
    P("grasp_position_tolerance_m", 0.005, "close when the TCP is this close to the grasp pose", "m",
      1e-4, 0.5),
    P("grasp_orientation_tolerance_rad", 0.05, "... and within this rotation distance", "rad", 1e-4, math.pi),
    P("grasp_max_target_speed_m_s", 0.03, "... while the target moves slower than this (no closing on a bottle "
      "in motion)", "m/s", 0.0, 10.0),
    P("grasp_max_target_angular_speed_rad_s", 0.3, "... and turns slower than this (the twist estimate of a still "
      "bottle under Vicon noise reaches ~0.1 rad/s: a tighter gate never lets the close happen)", "rad/s", 0.0, 50.0),
    P("grasp_dwell_s", 0.3, "... continuously for this long", "s", 0.0, 10.0),
    P("grasp_target_smoothing_s", 0.1, "the close gate judges the TCP against the grasp pose low-passed with this "
      "time constant (the DS follows the raw one): Vicon noise alone must not restart the dwell; 0: raw", "s",
      0.0, 2.0),
    P("max_grasp_attempts", 3, "closes on nothing (a missed grasp: open, back off, approach again) before FAULT",
      "", 1, 20),
    P("missed_grasp_backoff_m", 0.05, "after a missed grasp, back off this far along the approach axis", "m",
      0.0, 0.5),
    P("backoff_speed_m_s", 0.05, "speed of the back-off", "m/s", 0.001, 0.5),
    P("post_grasp_lift_m", 0.10, "after the gripper closed on the object, lift the TCP this far along the base z "
      "axis before GRASPED (0: stay): the object comes off the table, so a grasp that does not hold shows (the "
      "physics benchmark's success is this lift) and the object is never dragged over the table", "m", 0.0, 0.5),
    P("lift_speed_m_s", 0.05, "speed of the post-grasp lift", "m/s", 0.001, 0.5),
    P("post_grasp_lift_delay_s", 1.0, "after the gripper reports the object, hold still this long before the lift: "
      "a person handing the object over lets go when they feel the grasp (0.3-0.8 s), and the lift would pull it "
      "out of their hand", "s", 0.0, 10.0),
    P("gripper_settle_s", 1.0, "a gripper that gives no feedback (topic backend) is given this long to close "
      "before the lift (the 2F-85 closes its 85 mm in 0.6 s at 150 mm/s, 4 s at 20 mm/s)", "s", 0.0, 10.0),
    P("workspace_enabled", True, "keep the TCP inside the box, the reach sphere and above the table"),
    P("workspace_min_xyz", [-0.9, -0.9, 0.0], "lower corner of the TCP box in the base frame (z: the table top)",
      "m", -10.0, 10.0),
    P("workspace_max_xyz", [0.9, 0.9, 1.2], "upper corner of the TCP box in the base frame", "m", -10.0, 10.0),
    P("workspace_reach_m", 1.0, "TCP distance from the shoulder (UR5e: 0.85 m to tool0 + the TCP offset)", "m",
      0.05, 5.0),
    P("workspace_margin_m", 0.05, "outward TCP motion slows to zero over this distance to a face", "m",
      0.001, 0.5),
    P("workspace_base_radius_m", 0.1, "the TCP stays this far from the base's z axis: the base and shoulder "
      "column (UR5e foot ⌀ 149 mm) and the shoulder singularity above it; 0: off", "m", 0.0, 0.5),
    P("link_clearance_enabled", True, "keep the elbow, forearm and wrist housings above the table top "
      "(workspace_min_xyz z), not only the TCP: their downward joint motion is scaled away near it (a folded "
      "arm hit the table with full torque in the physics trials otherwise)"),
    P("link_clearance_m", 0.005, "lowest allowed height of a link housing's surface above the table top (a grasp "
      "9 cm above the table puts wrist 2's housing 3 cm above it, and on the way there, turning, 8 mm)",
      "m", 0.0, 0.5),
    P("link_clearance_margin_m", 0.15, "the band above link_clearance_m in which a link's downward speed is "
      "limited to what it can brake from at half joint_accel_limit_rad_s2 before the clearance "
      "(sqrt(a |dz/dq| (h - clearance))), so the command never steps; it must hold the braking distance of "
      "the fastest descent, v^2 / (a |dz/dq|) (15 cm: a joint at 1.5 rad/s moving a housing 0.6 m/rad)",
      "m", 0.001, 0.5),
    P("self_clearance_enabled", False, "also keep the wrist housings and the gripper 5 mm off the upper arm and the "
      "shoulder, by the same braking law (with link_clearance_enabled); off: it stalls the default "
      "demonstration's grasp 0.4 m from the base (docs/method.md)"),
    *GRIPPER_PARAM_SPECS,
    *SOURCE_PARAM_SPECS,
)
del P


def dls_config_from(values: dict[str, Any]) -> DlsConfig:
    """The IK limits held in a parameter set."""
    return DlsConfig(
        damping_max=values["damping_max"],
        singular_threshold=values["singular_threshold"],
        joint_speed_limit_rad_s=values["joint_speed_limit_rad_s"],
        joint_accel_limit_rad_s2=values["joint_accel_limit_rad_s2"],
        limit_margin_rad=values["limit_margin_rad"],
        wrist_singularity_margin_rad=values["wrist_singularity_margin_rad"],
    )


def workspace_from(values: dict[str, Any]) -> Workspace:
    """The TCP workspace held in a parameter set (``ValueError`` with the reason if it is empty)."""
    lo, hi = values["workspace_min_xyz"], values["workspace_max_xyz"]
    if len(lo) != 3 or len(hi) != 3:
        raise ValueError("workspace_min_xyz and workspace_max_xyz need 3 values [x, y, z] (m)")
    return Workspace(
        enabled=values["workspace_enabled"], x_min_m=lo[0], x_max_m=hi[0], y_min_m=lo[1], y_max_m=hi[1],
        table_z_m=lo[2], z_max_m=hi[2], reach_m=values["workspace_reach_m"], margin_m=values["workspace_margin_m"],
        base_radius_m=values["workspace_base_radius_m"],
        link_clearance_enabled=values["link_clearance_enabled"], link_clearance_m=values["link_clearance_m"],
        link_margin_m=values["link_clearance_margin_m"], self_clearance_enabled=values["self_clearance_enabled"],
    )


def ik_config_from(values: dict[str, Any]) -> IkConfig:
    return IkConfig.from_values(values)


def configured_urdf(values: dict[str, Any]) -> tuple[str, str]:
    """(URDF text, where it came from): the ``robot_description`` parameter, else the shipped UR5e."""
    if values["robot_description"]:
        return values["robot_description"], "parameter robot_description"
    path = urdf_file("ur5e.urdf")
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except OSError as exc:
        raise ValueError(f"cannot read the shipped URDF {path}: {exc}") from exc


def kinematics_from(values: dict[str, Any], urdf_xml: str, source: str) -> ArmKinematics:
    """The arm model for a parameter set and a URDF (``ValueError`` with the reason if it cannot be built)."""
    xyz, quat = values["tcp_offset_xyz"], values["tcp_offset_quat_wxyz"]
    if len(xyz) != 3 or len(quat) != 4:
        raise ValueError("tcp_offset_xyz needs 3 values (m) and tcp_offset_quat_wxyz 4 ([w, x, y, z])")
    names = values["joint_names"]
    if len(set(names)) != len(names) or not all(names):
        raise ValueError(f"joint_names must be distinct and non-empty, got {names}")
    if not values["base_frame"]:
        raise ValueError("base_frame must not be empty")
    return ArmKinematics(urdf_xml, tip_frame=values["tip_frame"], tcp_offset_xyz_m=xyz, tcp_offset_quat_wxyz=quat,
                         joint_names=names, base_frame=values["base_frame"], source=source)


def supervisor_from(values: dict[str, Any], kinematics: ArmKinematics, gripper: GripperBackend) -> IkSupervisor:
    """The :class:`IkSupervisor` of a set of parameter values (ik_node, grasp_controller, the trials)."""
    return IkSupervisor(kinematics, ik_config_from(values), dls_config_from(values), gripper,
                        list(values["joint_names"]), workspace_from(values))


def reconfigure_supervisor(supervisor: IkSupervisor, values: dict[str, Any], changed: Iterable[str],
                           make_gripper: Callable[[], GripperBackend]) -> None:
    """Apply changed parameter values (``changed``: their names) to a running supervisor: the settings at
    once, and a new gripper backend (``make_gripper()``) when a gripper connection parameter changed."""
    supervisor.reconfigure(ik_config_from(values), dls_config_from(values), workspace_from(values))
    if GRIPPER_REBUILD_PARAMS.intersection(changed):
        supervisor.set_gripper(make_gripper())


def validate(values: dict[str, Any]) -> str | None:
    """Cross-parameter checks (the model itself is built at start-up, its parameters are read-only)."""
    try:
        dls_config_from(values)
        workspace_from(values)
        ik_config_from(values)
    except ValueError as exc:
        return str(exc)
    return validate_gripper_params(values)

