<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>coupled_ds_msgs</name>
  <version>0.1.0</version>
  <description>
    The messages of coupled_ds_ros: NodeState, the typed state every node publishes on ~/state (state,
    reason, input ages, the grasp gate). Built into the venv by coupled_ds_ros' scripts/build_interfaces.py
    (make setup); in a colcon workspace it builds with the package.
  </description>
  <maintainer email="coupled-ds-ros@example.invalid">coupled_ds_ros maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
