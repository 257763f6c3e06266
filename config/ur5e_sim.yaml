# ur5e_sim: kinematic UR5e behind a forward velocity controller, plus a Robotiq 2F-85 finger joint.
ur5e_sim:
  ros__parameters:
    rate_hz: 500.0
    # rad, UR joint order: TCP ~ (0.50, 0.13, 0.30) m in base_link, tool pointing down
    initial_positions: [0.0, -1.55, 1.64, -1.67, -1.57, 0.0]
    command_watchdog_s: 0.0             # s, 0 = off (the real forward controller has none)
    joint_speed_limit_rad_s: 3.141592653589793
    gripper_speed_rad_s: 1.0
    gripper_initial_position_rad: 0.0
    tcp_offset_xyz: [0.0, 0.0, 0.15]
    robot_description: ""
    # JSON list: {"t_s": 2.0, "joint_rad": [6 values]} or {"t_s": 3.0, "tcp_m": [dx, dy, dz]}
    pushes: "[]"
