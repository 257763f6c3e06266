# target_node: Vicon bottle pose -> grasp pose + twist in the robot base frame (SPEC §2.8, §4).
# Use: ros2 run coupled_ds_ros target_node --ros-args --params-file config/target_node.yaml
# Arrays must be written with floats (0.0, not 0): the parameters are double arrays.
target_node:
  ros__parameters:
    base_frame: base_link            # frame_id of /coupled_ds/target and /coupled_ds/target_twist
    expected_frame_id: ""            # if set, Vicon poses in another frame are dropped (wrong_frame)
    # Calibration T_bW = pose of the Vicon world W in the robot base b: p_base = R(q) p_world + xyz.
    world_to_base_xyz: [0.0, 0.0, 0.0]              # m
    world_to_base_quat_wxyz: [1.0, 0.0, 0.0, 0.0]   # scalar-first [w, x, y, z]
    # Grasp offset T_OG = pose of the grasp frame G in the bottle frame O (bottle upright, z_O up, origin on
    # its axis at grasp height). Default: TCP on the bottle axis, +90 deg about y_O: approach axis z_G = +x_O
    # (horizontal), x_G down, fingers (2F-85, closing along the tool y axis) close along y_O.
    grasp_offset_xyz: [0.0, 0.0, 0.0]                             # m
    grasp_offset_quat_wxyz: [0.7071067811865476, 0.0, 0.7071067811865476, 0.0]
    timeout_s: 0.2                   # s without a good pose -> STALE_INPUT, one zero target twist
    status_rate_hz: 50.0             # Hz, staleness check and ~/status
    quat_norm_tolerance: 0.05        # |norm(q) - 1| above this: dropped; below: normalised
    max_linear_speed_mps: 3.0        # m/s, outlier gate
    max_angular_speed_radps: 12.0    # rad/s, outlier gate
    outlier_slack_m: 0.02            # m, always allowed between samples (noise)
    outlier_slack_rad: 0.1           # rad, always allowed between samples (noise)
    reacquire_samples: 10            # consecutive consistent rejected poses accepted as a teleport
    twist_cutoff_hz: 5.0             # Hz, per stage of the 2nd-order low-pass of the target twist estimate
    log_throttle_s: 1.0              # s between repeated warnings
