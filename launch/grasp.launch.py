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

The control nodes are managed (lifecycle) nodes (docs/design.md §3.6). By default each one configures and
activates itself (its ``autostart`` parameter). ``autostart:=false`` starts them unconfigured and
``lifecycle_manager`` brings them up in order, each transition after the previous one succeeded: target_node
configure → activate, then ds_node, then ik_node last (the node that moves the arm); ``composed:=true``
brings up grasp_controller alone. ``ros2 lifecycle get /ik_node`` then says ``active``; ``ros2 lifecycle set /ik_node
deactivate`` ramps the arm to rest and holds it there, ``activate`` lets it move again.
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "coupled_ds_ros"
VICON_TOPIC = "vicon/bottle/bottle"  # coupled_ds_ros.ros.interfaces.VICON_TOPIC (relative)
CONTROL_NODES = ("target_node", "ds_node", "ik_node")
COMPOSED = "grasp_controller"
MANAGER = "lifecycle_manager"  # autostart:=false: configures and activates the control nodes in order
SIM_NODES = ("fake_vicon", "ur5e_sim")
SCENARIOS = ("static", "carried", "occluded", "noisy", "teleport")


def _control_nodes(context: LaunchContext, common: dict) -> list[Node]:
    """target_node, ds_node, ik_node (or grasp_controller): self-starting, or brought up by lifecycle_manager."""
    autostart = context.perform_substitution(LaunchConfiguration("autostart")) == "true"
    composed = context.perform_substitution(LaunchConfiguration("composed")) == "true"
    vicon = [(VICON_TOPIC, LaunchConfiguration("vicon_topic"))]
    model = LaunchConfiguration("model_path")
    extra = {"target_node": {}, "ds_node": {"model_path": model}, "ik_node": {}, COMPOSED: {"ds.model_path": model}}
    remap = {"target_node": vicon, COMPOSED: vicon}
    order = (COMPOSED,) if composed else CONTROL_NODES  # the node that moves the arm last
    nodes = [
        Node(package=PACKAGE, executable=exe, name=exe, output="screen", namespace=LaunchConfiguration("namespace"),
             parameters=[LaunchConfiguration(f"{exe}_params"), {**common, **extra[exe], "autostart": autostart}],
             remappings=remap.get(exe, []))
        for exe in order
    ]  # fmt: skip
    if not autostart:
        nodes.append(Node(package=PACKAGE, executable=MANAGER, name=MANAGER, output="screen",
                          namespace=LaunchConfiguration("namespace"), parameters=[{"node_names": list(order)}]))
    return nodes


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
        DeclareLaunchArgument("autostart", default_value="true", choices=["true", "false"],
                              description="each control node configures and activates itself; false: they "
                                          "start unconfigured and lifecycle_manager brings them up in order"),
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
        OpaqueFunction(function=_control_nodes, args=[common]),
        node("fake_vicon", {"scenario": LaunchConfiguration("scenario")}, remappings=vicon, condition=sim),
        node("ur5e_sim", condition=sim),
    ])
