<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>coupled_ds_ros</name>
  <version>0.1.0</version>
  <description>
    Coupled position + orientation dynamical system learned from one demonstration
    (Gao, Li, Xiao 2021) driving a UR5e with a Robotiq 2F-85 to grasp a Vicon-tracked bottle.
  </description>
  <maintainer email="maintainers@coupled-ds-ros.invalid">coupled_ds_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Every key below is a valid rosdep key for Jazzy; docs/packaging.md gives the reason for each
       (test/test_packaging.py checks the two agree). numba has no key that installs on Ubuntu 24.04:
       see the README, "On a real robot". -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ros2run</test_depend>
  <test_depend>ros2topic</test_depend>
  <test_depend>ros2param</test_depend>
  <test_depend>ros2node</test_depend>
  <test_depend>ros2lifecycle</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
