"""Real robot: target_node, ds_node and ik_node with the parameter files of this package.

    ros2 launch coupled_ds_ros grasp.launch.py vicon_topic:=/vicon/bottle/bottle \
        model_path:=/path/to/model.npz

Start the UR driver first with the forward velocity controller active, e.g.
    ros2 launch ur_robot_driver ur_control.launch.py ur_type:=ur5e robot_ip:=<ip> \
        initial_joint_controller:=forward_velocity_controller
and a Vicon bridge publishing the bottle's PoseStamped. ``sim:=true`` starts fake_vicon and
ur5e_sim instead of the hardware (the same loop as ``grasp_sim``, one process per node).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "coupled_ds_ros"


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare(PACKAGE), "config"])
    vicon_topic = LaunchConfiguration("vicon_topic")
    sim = LaunchConfiguration("sim")

    def node(executable: str, extra: list | None = None, **kwargs) -> Node:
        params = [PathJoinSubstitution([config, f"{executable}.yaml"]), *(extra or [])]
        return Node(package=PACKAGE, executable=executable, name=executable, output="screen",
                    parameters=params, **kwargs)

    return LaunchDescription([
        DeclareLaunchArgument("vicon_topic", default_value="/vicon/bottle/bottle",
                              description="PoseStamped of the bottle from the Vicon bridge"),
        DeclareLaunchArgument("model_path", default_value="",
                              description="fitted model (.npz); empty: fit the default demonstration"),
        DeclareLaunchArgument("sim", default_value="false", description="start fake_vicon and ur5e_sim"),
        node("target_node", remappings=[("/vicon/bottle/bottle", vicon_topic)]),
        node("ds_node", [{"model_path": LaunchConfiguration("model_path")}]),
        node("ik_node"),
        node("fake_vicon", remappings=[("/vicon/bottle/bottle", vicon_topic)], condition=IfCondition(sim)),
        node("ur5e_sim", condition=IfCondition(sim)),
    ])
