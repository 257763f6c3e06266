# ds_node: coupled-DS twist at a fixed rate. Units in the names; see the README for tuning.
ds_node:
  ros__parameters:
    model_path: ""                            # fitted model (.npz); empty: fit demonstration_path at start-up
    demonstration_path: ""                    # demonstration CSV/npz to fit when model_path is empty; empty: the shipped default demonstration
    fit_iterations: 150                       # fitting steps K when fitting at start-up
    rate_hz: 500.0                            # DS evaluation and twist publishing rate [Hz]
    base_frame: base_link                     # frame_id of the published twist (the robot base)
    target_timeout_s: 0.25                    # target older than this is stale [s]
    ee_pose_timeout_s: 0.1                    # end-effector pose older than this is stale [s]
    max_linear_speed_m_s: 0.25                # limit of the relative (DS) linear speed [m/s]
    max_angular_speed_rad_s: 1.0              # limit of the relative (DS) angular speed [rad/s]
    use_target_twist: true                    # add the target's own twist as feedforward (tracks a moving bottle)
    max_feedforward_linear_m_s: 0.5           # saturation of the target feedforward, linear [m/s]
    max_feedforward_angular_rad_s: 1.5        # saturation of the target feedforward, angular [rad/s]
    converged_position_m: 0.005               # status CONVERGED within this distance of the grasp [m]
    converged_orientation_rad: 0.05           # status CONVERGED within this angle of the grasp [rad]
    publish_unstamped: false                  # publish geometry_msgs/Twist instead of TwistStamped
    markers_rate_hz: 5.0                      # RViz markers (predicted path, grasp frame) on /coupled_ds/markers; 0: off [Hz]
    markers_horizon_s: 2.0                    # length of the predicted path [s]
    markers_dt_s: 0.02                        # integration step of the predicted path [s]
    field_points_per_axis: 6                  # ~/publish_field: samples per axis of the grid (n³ arrows)
    field_extent_factor: 1.3                  # ~/publish_field: grid size relative to the demonstration's extent
