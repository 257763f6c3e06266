"""``target_node`` parameters (declared with units and ranges) and the tracker settings they give."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coupled_ds_ros.control.grasp_symmetry import DEFAULT_HYSTERESIS_RAD, UR5E_APPROACH_OFFSET_M
from coupled_ds_ros.control.rest_hold import RestHoldConfig
from coupled_ds_ros.control.target_monitor import Extrapolation, TargetMonitor
from coupled_ds_ros.control.target_tracker import TrackerConfig
from coupled_ds_ros.core.frames import RigidTransform
from coupled_ds_ros.ros.graph_guard import SOURCE_PARAM_SPECS
from coupled_ds_ros.ros.params import ParamSpec

# Default grasp offset T_OG for a bottle standing upright (object z axis up, origin on the bottle axis at
# grasp height): the TCP sits on the bottle axis, the gripper approach axis z_G is horizontal along the
# object's +x (pointing at the bottle from the robot side when the bottle's x axis faces away from the
# robot, as with the identity orientation in front of the base), x_G points down, so the fingers close
# along y_G = y_O, horizontally around the bottle (Robotiq 2F-85 on tool0 closes along the tool y
# axis). That is a rotation of +90° about y_O: q = (cos 45°, 0, sin 45°, 0).
DEFAULT_GRASP_QUAT_WXYZ = [math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]

_QUAT_PARAM_TOLERANCE = 1e-2  # hand-typed calibration quaternions (0.7071…) are normalised within this

_DEG90 = "+90 deg about y_O: approach z_G = +x_O horizontal, x_G down, fingers close along y_O"

PARAMS = (
    ParamSpec("base_frame", "base_link", "frame_id of the published target pose and twist (robot base b; the same "
              "for every node, so set at start-up only)", read_only=True),
    ParamSpec(
        "expected_frame_id", "map",
        "header.frame_id the Vicon poses must carry (the bridge's world frame: OPT4SMART ros2-vicon-receiver "
        "'map', dasc-lab ros2-vicon-bridge 'vicon/world', motion_capture_tracking 'world'); others are dropped "
        "(reason wrong_frame)",
    ),
    ParamSpec(
        "max_stamp_skew_s", 0.5,
        "a Vicon stamp further than this from this node's clock (past or future) is dropped, so a source with a "
        "wrong clock can neither pass the outlier gate nor lock the real stream out", unit="s", low=0.001, high=60.0,
    ),
    ParamSpec("input_type", "pose", "message type on the Vicon topic: pose (geometry_msgs/PoseStamped: OPT4SMART "
              "ros2-vicon-receiver, dasc-lab …/pose) or transform (geometry_msgs/TransformStamped: dasc-lab "
              "ros2-vicon-bridge on vicon/<subject>/<segment>)", choices=("pose", "transform"), read_only=True),
    ParamSpec("occluded_position_m", [0.0, 0.0, 0.0], "the position the bridge reports for an occluded body in W "
              "(OPT4SMART: its map_xyz, default the origin): dropped as occlusion", unit="m", low=-100.0, high=100.0),
    ParamSpec("allow_unstamped", False, "accept zero stamps (a source without a clock): the receipt time is used"),
    ParamSpec(
        "world_to_base_xyz", [0.0, 0.0, 0.0],
        "calibration T_bW, position: origin of the Vicon world W expressed in the robot base b "
        "(p_base = R(world_to_base_quat_wxyz) p_world + world_to_base_xyz)",
        unit="m", low=-100.0, high=100.0,
    ),
    ParamSpec(
        "world_to_base_quat_wxyz", [1.0, 0.0, 0.0, 0.0],
        "calibration T_bW, orientation of the Vicon world W in the robot base b, scalar-first "
        "[w, x, y, z] (normalised when within 1e-2 of unit norm)",
        low=-1.0, high=1.0,
    ),
    ParamSpec(
        "grasp_offset_xyz", [0.0, 0.0, 0.0],
        "grasp offset T_OG, position: TCP grasp point in the object (Vicon body) frame O",
        unit="m", low=-2.0, high=2.0,
    ),
    ParamSpec(
        "grasp_offset_quat_wxyz", DEFAULT_GRASP_QUAT_WXYZ,
        f"grasp offset T_OG, orientation of the grasp frame G in O, scalar-first [w, x, y, z]; "
        f"default {_DEG90}",
        low=-1.0, high=1.0,
    ),
    ParamSpec(
        "object_symmetry_axis", [0.0, 0.0, 1.0],
        "axis of rotational symmetry of the object in its frame O (default: the bottle's z axis). A grasp turned "
        "about it grasps the object as well, so the grasp orientation is chosen in that family: the approach "
        "from the robot's side along the line object_symmetry_approach_offset_m from the base z-axis, kept within "
        "object_symmetry_hysteresis_rad of it, and a spin of the object about its axis changes nothing. "
        "[0, 0, 0] (or []): not symmetric, the grasp follows the full measured orientation (normalised; any "
        "length)", low=-1.0, high=1.0,
    ),
    ParamSpec(
        "object_symmetry_hysteresis_rad", DEFAULT_HYSTERESIS_RAD,
        "for a symmetric object: how far the approach azimuth may lag the wanted direction before it follows "
        "(a backlash, so Vicon noise and small motions do not turn the grasp; it never jumps); default 5 deg",
        unit="rad", low=0.0, high=math.pi,
    ),
    ParamSpec(
        "object_symmetry_approach_offset_m", UR5E_APPROACH_OFFSET_M,
        "for a symmetric object: signed distance of the approach line from the base z-axis (> 0: left of it "
        "looking along the approach; 0: radial). Default for the UR5e, whose shoulder, elbow and wrist 1 lie in a "
        "vertical plane 0.1333 m right of the base axis: 7 cm right keeps wrist 2 at 1.0-1.4 rad for bottles "
        "0.4-0.7 m out (radial, wrist 2 reaches its singularity for a bottle 0.40 m from the base; "
        "control/grasp_symmetry)",
        unit="m", low=-1.0, high=1.0,
    ),
    ParamSpec(
        "timeout_s", 0.2, "no good pose for this long: status STALE_INPUT, one zero twist",
        unit="s", low=0.01, high=10.0,
    ),
    ParamSpec(
        "extrapolate_s", 0.3,
        "through a Vicon dropout, predict the target with its last twist (published at status_rate_hz) for up to "
        "this long after the last good pose, then hold it: STALE_INPUT after timeout_s + extrapolate_s; only "
        "for a plausible twist (extrapolate_min/max_speed_m_s, extrapolate_max_angular_speed_rad_s), else "
        "STALE_INPUT after timeout_s; 0 turns it off", unit="s", low=0.0, high=1.0,
    ),
    ParamSpec(
        "extrapolate_after_s", 0.03, "no good pose for this long before the target is predicted (a few Vicon "
        "periods, so normal jitter never triggers it)", unit="s", low=0.0, high=1.0,
    ),
    ParamSpec(
        "extrapolate_min_speed_m_s", 0.05, "a target slower than this is held, not extrapolated (a still "
        "bottle's twist is Vicon noise, below 0.045 m/s at 1 mm noise)", unit="m/s", low=0.0, high=10.0,
    ),
    ParamSpec(
        "extrapolate_max_speed_m_s", 1.0, "a target twist faster than this is not trusted for extrapolation",
        unit="m/s", low=0.0, high=10.0,
    ),
    ParamSpec(
        "extrapolate_max_angular_speed_rad_s", 3.0, "a target turning faster than this is not extrapolated",
        unit="rad/s", low=0.0, high=100.0,
    ),
    ParamSpec(
        "status_rate_hz", 50.0, "rate of the staleness check and of ~/status", unit="Hz", low=1.0, high=1000.0
    ),
    ParamSpec(
        "quat_norm_tolerance", 0.05, "|norm(q) - 1| above this drops the pose, below it q is normalised",
        low=0.0, high=0.5,
    ),
    ParamSpec(
        "max_linear_speed_m_s", 3.0, "fastest physically possible bottle speed (outlier gate)",
        unit="m/s", low=0.01, high=100.0,
    ),
    ParamSpec(
        "max_angular_speed_rad_s", 12.0, "fastest physically possible bottle rotation (outlier gate)",
        unit="rad/s", low=0.01, high=1000.0,
    ),
    ParamSpec(
        "outlier_slack_m", 0.02, "position jump always allowed between samples (noise)",
        unit="m", low=0.0, high=10.0,
    ),
    ParamSpec(
        "outlier_slack_rad", 0.1, "rotation jump always allowed between samples (noise)",
        unit="rad", low=0.0, high=math.pi,
    ),
    ParamSpec(
        "reacquire_samples", 10,
        "this many consecutive, mutually consistent rejected poses are accepted as a teleport/re-acquire",
        low=2, high=1000,
    ),
    ParamSpec(
        "twist_cutoff_hz", 5.0, "target twist estimate: cutoff of each of its two first-order low-pass stages",
        unit="Hz", low=0.01, high=100.0,
    ),
    ParamSpec(
        "rest_window_s", RestHoldConfig.window_s,
        "a target whose last rest_window_s of poses stay within rest_radius_m / rest_radius_rad of their mean "
        "and do not drift (rest_drift_m / rest_drift_rad between the window's halves) is at rest: the mean is "
        "handed on, held until it moves more than the drift, with a zero twist, so the arm does not chase Vicon "
        "noise or marker flicker (control/rest_hold); a creep slower than 2.4 cm/s is followed in steps; 0 "
        "turns it off", unit="s", low=0.0, high=5.0,
    ),
    ParamSpec("rest_radius_m", RestHoldConfig.radius_m, "rest hold: largest distance of a pose from the window "
              "mean (a real move leaves this ball and is followed at once)", unit="m", low=0.0, high=0.1),
    ParamSpec("rest_drift_m", RestHoldConfig.drift_m, "rest hold: largest distance between the means of the "
              "window's older and newer halves to become held (3x to stay held), and the deadband of the held "
              "position", unit="m", low=0.0, high=0.05),
    ParamSpec("rest_radius_rad", RestHoldConfig.radius_rad, "rest hold: largest rotation of a pose from the window "
              "mean", unit="rad", low=0.0, high=1.0),
    ParamSpec("rest_drift_rad", RestHoldConfig.drift_rad, "rest hold: largest rotation between the half-window "
              "means to become held (3x to stay held), and the deadband of the held orientation",
              unit="rad", low=0.0, high=0.5),
    ParamSpec(
        "log_throttle_s", 1.0, "minimum interval between repeated warnings", unit="s", low=0.1, high=60.0
    ),
    *SOURCE_PARAM_SPECS,
)


def _quat_reason(name: str, value: list[float]) -> str | None:
    if len(value) != 4:
        return f"{name} must have 4 values [w, x, y, z], got {len(value)}"
    n = math.sqrt(sum(v * v for v in value))
    if abs(n - 1.0) > _QUAT_PARAM_TOLERANCE:
        return f"{name}={value} is not a unit quaternion (norm {n:.4g}); give [w, x, y, z] with norm 1"
    return None


def validate(values: dict[str, Any]) -> str | None:
    if not values["expected_frame_id"] or not values["base_frame"]:
        return "expected_frame_id and base_frame must not be empty"
    if values["extrapolate_min_speed_m_s"] > values["extrapolate_max_speed_m_s"]:
        return "extrapolate_min_speed_m_s must not exceed extrapolate_max_speed_m_s"
    if len(values["object_symmetry_axis"]) not in (0, 3):
        return (f"object_symmetry_axis must be [x, y, z] in the object frame, or [0, 0, 0] for no symmetry, got "
                f"{list(values['object_symmetry_axis'])}")
    for name in ("world_to_base_xyz", "grasp_offset_xyz"):
        if len(values[name]) != 3:
            return f"{name} must have 3 values [x, y, z], got {len(values[name])}"
    for name in ("world_to_base_quat_wxyz", "grasp_offset_quat_wxyz"):
        reason = _quat_reason(name, values[name])
        if reason:
            return reason
    # the rest of what the tracker checks (e.g. occluded_position_m): refused here, not raised by reconfigure
    return tracker_config_from(values).problem() or None


def tracker_config_from(values: dict[str, Any]) -> TrackerConfig:
    """The :class:`TrackerConfig` of a set of parameter values (also used by in-process simulations)."""
    return TrackerConfig(
        T_bW=RigidTransform(
            np.array(values["world_to_base_xyz"]), np.array(values["world_to_base_quat_wxyz"])
        ),
        T_OG=RigidTransform(np.array(values["grasp_offset_xyz"]), np.array(values["grasp_offset_quat_wxyz"])),
        quat_norm_tolerance=values["quat_norm_tolerance"],
        max_linear_speed_m_s=values["max_linear_speed_m_s"],
        max_angular_speed_rad_s=values["max_angular_speed_rad_s"],
        outlier_slack_m=values["outlier_slack_m"],
        outlier_slack_rad=values["outlier_slack_rad"],
        reacquire_samples=values["reacquire_samples"],
        twist_cutoff_hz=values["twist_cutoff_hz"],
        reset_gap_s=values["timeout_s"] + values["extrapolate_s"],  # a longer gap always went stale first
        expected_frame_id=values["expected_frame_id"],
        max_stamp_skew_s=values["max_stamp_skew_s"],
        allow_unstamped=values["allow_unstamped"],
        occluded_position_m=tuple(values["occluded_position_m"]),
        symmetry_axis_obj=tuple(values["object_symmetry_axis"]),
        symmetry_hysteresis_rad=values["object_symmetry_hysteresis_rad"],
        symmetry_approach_offset_m=values["object_symmetry_approach_offset_m"],
        rest=RestHoldConfig(values["rest_window_s"], values["rest_radius_m"], values["rest_drift_m"],
                            values["rest_radius_rad"], values["rest_drift_rad"]),
    )


def extrapolation_from(values: dict[str, Any]) -> Extrapolation:
    """The :class:`Extrapolation` (prediction through dropouts) of a set of parameter values."""
    return Extrapolation(
        horizon_s=values["extrapolate_s"],
        after_s=values["extrapolate_after_s"],
        min_speed_m_s=values["extrapolate_min_speed_m_s"],
        max_speed_m_s=values["extrapolate_max_speed_m_s"],
        max_angular_speed_rad_s=values["extrapolate_max_angular_speed_rad_s"],
    )


def monitor_from(values: dict[str, Any]) -> TargetMonitor:
    """The :class:`TargetMonitor` of a set of parameter values (target_node, grasp_controller, the trials)."""
    return TargetMonitor(tracker_config_from(values), values["timeout_s"], extrapolation_from(values))


def reconfigure_monitor(monitor: TargetMonitor, values: dict[str, Any]) -> None:
    """Apply changed parameter values to a running monitor (its history restarts, counters are kept)."""
    monitor.reconfigure(tracker_config_from(values), values["timeout_s"], extrapolation_from(values))


def default_values() -> dict[str, Any]:
    """Parameter defaults (what ``config/target_node.yaml`` also holds)."""
    return {spec.name: spec.default for spec in PARAMS}
