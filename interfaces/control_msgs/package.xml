<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>control_msgs</name>
  <version>5.0.0</version>
  <description>
    A minimal stand-in for ros-controls/control_msgs (jazzy branch): only msg/GripperCommand and
    action/GripperCommand, with the upstream field names and types so the type hashes equal a real
    Jazzy install's. Built by coupled_ds_ros' scripts/build_interfaces.py only where
    `import control_msgs` fails (PyPI ships no control_msgs wheel); on a robot PC use
    ros-jazzy-control-msgs from apt.
  </description>
  <maintainer email="coupled-ds-ros@example.invalid">coupled_ds_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
