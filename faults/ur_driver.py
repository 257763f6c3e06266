"""What bounds a persisting velocity command on a real UR5e (the kill_ik_node case), with sources.

Kept as text next to the suite so the report states it with the measurement it explains.
"""

UR_DRIVER_BOUNDS = """\
1. **Nothing in the ROS driver, for a dead ik_node.** With `ur_robot_driver`, the
   `forward_velocity_controller` (ros2_control `forward_command_controller`) writes its last received
   command into the hardware interface every control cycle, and the hardware interface streams it to the
   robot every cycle; neither has a timeout on the *age of the ROS command* (what ur5e_sim models with
   `command_watchdog_s: 0`, its default). The arm keeps moving at the last velocity until something below
   stops it. **This is the case to design for:** our measured drift with a 0.5 s watchdog was
   {drift}; without a watchdog it is unbounded until the robot's safety system stops it.
2. **`robot_receive_timeout`** (hardware-interface parameter of `ur_robot_driver` since Jazzy; it replaced
   `keep_alive_count`, [Jazzy migration notes](https://docs.ros.org/en/jazzy/p/ur_robot_driver/doc/migration/jazzy.html)):
   the read timeout of the reverse socket in the External Control URScript program
   ([`urcl::RobotReceiveTimeout`](https://docs.ros.org/en/iron/p/ur_client_library/generated/classurcl_1_1RobotReceiveTimeout.html):
   "the number of milliseconds until the read action times out"; default 20 ms, `MAX_RT_RECEIVE_TIMEOUT_MS`
   = 200 ms for real-time control modes; `off()` makes the read blocking). It bounds a dead *driver or
   control PC* (no packet reaches the robot: the program stops the motion), **not** a dead ik_node, because
   the driver keeps sending the last command. Keep it at its default; never `off()`.
3. **The UR safety system** (PolyScope safety configuration, enforced by the controller whatever the PC
   sends): joint position and speed limits, TCP speed/force/momentum limits, safety planes and tool
   orientation restrictions. These are the real bound on a persisting command: configure the joint
   position limits tighter than the workspace needs, a TCP speed limit (e.g. 0.25–0.5 m/s for this task,
   above the DS's 0.25 m/s + 0.5 m/s feedforward) and safety planes around the table, so a stale command
   ends in a protective stop inside the cell.

Recommendations (not implemented here, outside this package): run a command watchdog next to the
controller (a small C++ node or a chainable ros2_control controller that zeroes the command when no new
message came for `command_timeout_s`, i.e. what ur5e_sim's `command_watchdog_s` models), and supervise
ik_node (respawn=False, a `ros2 lifecycle`/launch `OnProcessExit` handler that calls the driver's
`/dashboard_client/stop` or switches controllers via `controller_manager`'s `switch_controller` to stop
the velocity controller when ik_node exits).
"""
