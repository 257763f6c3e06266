"""target_node, ds_node and ik_node with the parameter files of this package; ``sim:=true`` adds the simulators.

Real robot:
    ros2 launch coupled_ds_ros grasp.launch.py vicon_topic:=/vicon/bottle/bottle model_path:=/path/to/model.npz

Start the UR driver first with the forward velocity controller active, e.g.
    ros2 launch ur_robot_driver ur_control.launch.py ur_type:=ur5e robot_ip:=<ip> \\
        initial_joint_controller:=forward_velocity_controller
and a Vicon bridge publishing the bottle's PoseStamped.

Simulation (the same loop as ``grasp_sim``, one process per node):
    ros2 launch coupled_ds_ros grasp.launch.py sim:=true scenario:=carried

``composed:=true`` runs ``grasp_controller`` (target, DS and IK in one process on one timer, the setup the
docs recommend on a real robot: docs/ros_loop.md) instead of the three nodes, with
``grasp_controller_params`` (parameters grouped ``target.``, ``ds.``, ``ik.``); ``model_path`` goes to
``ds.model_path``.

Two robots side by side: ``namespace:=robot1`` moves every node and every relative topic under /robot1
(the parameter files are keyed ``/**`` so they apply there). ``vicon_topic`` defaults to the relative
``vicon/bottle/bottle`` (= ``/vicon/bottle/bottle`` without a namespace); give an absolute name for a Vicon
bridge outside the namespace. ``<node>_params:=FILE`` replaces a node's parameter file. One Ctrl-C stops
every node cleanly (zeros on the command topics, exit 0).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "coupled_ds_ros"
VICON_TOPIC = "vicon/bottle/bottle"  # coupled_ds_ros.ros.interfaces.VICON_TOPIC (relative)
CONTROL_NODES = ("target_node", "ds_node", "ik_node")
COMPOSED = "grasp_controller"
SIM_NODES = ("fake_vicon", "ur5e_sim")
SCENARIOS = ("static", "carried", "occluded", "noisy", "teleport")


def generate_launch_description() -> LaunchDescription:
    config = PathJoinSubstitution([FindPackageShare(PACKAGE), "config"])
    vicon = [(VICON_TOPIC, LaunchConfiguration("vicon_topic"))]
    common = {"use_sim_time": LaunchConfiguration("use_sim_time")}

    def node(executable: str, extra: dict | None = None, **kwargs) -> Node:
        return Node(
            package=PACKAGE, executable=executable, name=executable, output="screen",
            namespace=LaunchConfiguration("namespace"),
            parameters=[LaunchConfiguration(f"{executable}_params"), {**common, **(extra or {})}],
            **kwargs,
        )  # fmt: skip

    sim = IfCondition(LaunchConfiguration("sim"))
    composed, separate = IfCondition(LaunchConfiguration("composed")), UnlessCondition(LaunchConfiguration("composed"))
    arguments = [
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node and topic"),
        DeclareLaunchArgument("sim", default_value="false", choices=["true", "false"],
                              description="start fake_vicon and ur5e_sim instead of the hardware"),
        DeclareLaunchArgument("composed", default_value="false", choices=["true", "false"],
                              description="grasp_controller (target, DS and IK in one process, one timer) "
                                          "instead of target_node, ds_node and ik_node"),
        DeclareLaunchArgument("scenario", default_value="static", choices=list(SCENARIOS),
                              description="fake_vicon's bottle motion (sim:=true)"),
        DeclareLaunchArgument("vicon_topic", default_value=VICON_TOPIC,
                              description="PoseStamped of the bottle from the Vicon bridge"),
        DeclareLaunchArgument("model_path", default_value="",
                              description="fitted model (.npz); empty: fit the default demonstration"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=["true", "false"],
                              description="simulated time; the nodes refuse it at start-up with the reason "
                                          "(freshness is judged on the system clock, nothing publishes /clock)"),
    ] + [
        DeclareLaunchArgument(f"{exe}_params", default_value=PathJoinSubstitution([config, f"{exe}.yaml"]),
                              description=f"parameter file of {exe}")
        for exe in (*CONTROL_NODES, COMPOSED, *SIM_NODES)
    ]  # fmt: skip
    return LaunchDescription([
        *arguments,
        node("target_node", remappings=vicon, condition=separate),
        node("ds_node", {"model_path": LaunchConfiguration("model_path")}, condition=separate),
        node("ik_node", condition=separate),
        node("grasp_controller", {"ds.model_path": LaunchConfiguration("model_path")}, remappings=vicon,
             condition=composed),
        node("fake_vicon", {"scenario": LaunchConfiguration("scenario")}, remappings=vicon, condition=sim),
        node("ur5e_sim", condition=sim),
    ])
