# ik_node: twist (base frame) -> UR joint velocities. Units in the names; see `ros2 param describe`.
ik_node:
  ros__parameters:
    rate_hz: 500.0                      # Hz, command publishing rate
    command_timeout_s: 0.1              # s, stale twist / joint states -> zeros
    twist_max_age_s: 0.5                # s, a twist stamped further than this from now is stale
    max_input_linear_speed_m_s: 3.0     # m/s, a faster twist is corrupt -> zeros
    max_input_angular_speed_rad_s: 8.0  # rad/s, a faster-turning twist is corrupt -> zeros
    target_timeout_s: 0.5               # s, an older grasp target cannot trigger a close
    damping_max: 0.05                   # DLS damping at an exact singularity
    singular_threshold: 0.05            # smallest singular value below which damping starts
    joint_speed_limit_rad_s: 1.5        # rad/s, one scale factor (UR5e hardware: pi)
    joint_accel_limit_rad_s2: 10.0      # rad/s^2, per-cycle change, one scale factor
    limit_margin_rad: 0.2               # rad, motion toward a position bound slows to 0 within this
    robot_description: ""               # URDF text; empty -> the shipped urdf/ur5e.urdf
    joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
    base_frame: base_link
    tip_frame: tool0
    tcp_offset_xyz: [0.0, 0.0, 0.15]    # m in tool0: Robotiq 2F-85 grasp point
    tcp_offset_quat_wxyz: [1.0, 0.0, 0.0, 0.0]
    grasp_position_tolerance_m: 0.005   # m: close when this near the grasp pose ...
    grasp_orientation_tolerance_rad: 0.05   # rad: ... and within this angle ...
    grasp_max_target_speed_m_s: 0.01    # m/s: ... while the bottle is (nearly) still
    grasp_max_target_angular_speed_rad_s: 0.05
    grasp_dwell_s: 0.3                  # s: ... for this long
    gripper_backend: topic              # topic | socket | none
    gripper_host: 127.0.0.1             # socket: the UR controller's address (URCap server)
    gripper_port: 63352
    gripper_timeout_s: 2.0
    gripper_topic: /gripper_controller/commands
    gripper_closed_position_rad: 0.7929
    gripper_open_position_rad: 0.0
