"""Every topic and service name and QoS of the package, in one place (docs/design.md §3.2).

Names are relative, so a namespace (``-r __ns:=/robot1`` or a launch ``namespace``) moves the whole stack;
without one they resolve to the absolute names of docs/design.md §3.2 (``coupled_ds/twist`` → ``/coupled_ds/twist``).
``~/…`` names are private to the node.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Vicon input (OPT4SMART ros2-vicon-receiver: /vicon/<subject>/<segment>)
VICON_TOPIC = "vicon/bottle/bottle"
# the loop
TARGET_TOPIC = "coupled_ds/target"
TARGET_TWIST_TOPIC = "coupled_ds/target_twist"
EE_POSE_TOPIC = "coupled_ds/ee_pose"
TWIST_TOPIC = "coupled_ds/twist"
MARKERS_TOPIC = "coupled_ds/markers"
# the robot (Universal_Robots_ROS2_Driver, ur_controllers.yaml)
JOINT_STATES_TOPIC = "joint_states"
VELOCITY_COMMAND_TOPIC = "forward_velocity_controller/commands"
POSITION_COMMAND_TOPIC = "forward_position_controller/commands"
ROBOT_DESCRIPTION_TOPIC = "robot_description"
GRIPPER_COMMAND_TOPIC = "gripper_controller/commands"
# private
STATUS_TOPIC = "~/status"  # std_msgs/String, deprecated: use STATE_TOPIC
STATE_TOPIC = "~/state"  # coupled_ds_msgs/NodeState
REARM_SERVICE = "~/rearm"
RELOAD_ROBOT_DESCRIPTION_SERVICE = "~/reload_robot_description"
PUBLISH_FIELD_SERVICE = "~/publish_field"


def sensor_qos(depth: int = 10) -> QoSProfile:
    """Best-effort, keep-last: matches best-effort *and* reliable publishers (Vicon bridges use either)."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)


def command_qos(depth: int = 10) -> QoSProfile:
    """Reliable, keep-last: what ros2_control's forward command controllers subscribe with."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def latched_qos() -> QoSProfile:
    """Reliable, transient local, depth 1: what ``robot_state_publisher`` publishes ``/robot_description`` with."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
