<?xml version="1.0" encoding="utf-8"?>
<!--
  UR5e, kinematics only (no meshes, no package:// paths), for coupled_ds_ros.

  Built from Universal Robots' official DH figures for the UR5e
    d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997, d6 = 0.0996 (m),
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0],
  laid out exactly like ur_description (ROS 2) does with its uncalibrated default_kinematics.yaml:
  every joint origin is the DH step Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i) written as xyz/rpy, so the
  link frames shoulder_link ... wrist_3_link are the DH frames 1..6.

  Frames (same names and conventions as ur_description):
    base_link          REP-103 aligned (x forward, z up); the root of this file.
    base_link_inertia  base_link rotated by pi about z: the chain hangs off it (the controller's frame).
    base               base_link rotated by pi about z: the UR controller's "Base" frame (= DH frame 0).
    tool0              the UR controller's "Tool" frame (= DH frame 6): z out of the flange.
    flange             REP-103 style tool flange (x out of the flange).
  So the UR DH forward kinematics gives T_base_tool0, and T_base_link_tool0 = Rz(pi) T_base_tool0.

  Limits as in ur_description's ur5e joint_limits.yaml: positions +-2 pi (elbow +-pi), every joint
  pi rad/s, efforts 150 N m (shoulder, elbow) and 28 N m (wrists).
  Inertial blocks: the published link masses with rough uniform-cylinder inertias, only so that tools
  which drop massless links keep them; nothing in this package uses the dynamics.
-->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00443" iyz="0" izz="0.0072"/>
    </inertial>
  </link>
  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.761"/>
      <inertia ixx="0.01027" ixy="0" ixz="0" iyy="0.01027" iyz="0" izz="0.00666"/>
    </inertial>
  </link>
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0 0.138" rpy="0 1.5707963267948966 0"/>
      <mass value="8.058"/>
      <inertia ixx="0.13389" ixy="0" ixz="0" iyy="0.13389" iyz="0" izz="0.0151"/>
    </inertial>
  </link>
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.1961 0 0.007" rpy="0 1.5707963267948966 0"/>
      <mass value="2.846"/>
      <inertia ixx="0.03127" ixy="0" ixz="0" iyy="0.03127" iyz="0" izz="0.004"/>
    </inertial>
  </link>
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.37"/>
      <inertia ixx="0.00256" ixy="0" ixz="0" iyy="0.00256" iyz="0" izz="0.00219"/>
    </inertial>
  </link>
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.00256" ixy="0" ixz="0" iyy="0.00256" iyz="0" izz="0.00219"/>
    </inertial>
  </link>
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 -0.0229" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.00026" ixy="0" ixz="0" iyy="0.00026" iyz="0" izz="0.00035"/>
    </inertial>
  </link>
  <link name="base"/>
  <link name="flange"/>
  <link name="tool0"/>

  <!-- base_link is REP-103 aligned; the robot's own frames have x pointing backwards: rotate by pi. -->
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <!-- DH 1: d1 -->
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>
  <!-- DH 2: alpha1 = pi/2 -->
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>
  <!-- DH 3: a2 -->
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
  </joint>
  <!-- DH 4: a3, d4 -->
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>
  <!-- DH 5: alpha4 = pi/2, d5 (Rx(pi/2) maps the DH offset (0, 0, d5) to (0, -d5, 0)) -->
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>
  <!-- DH 6: alpha5 = -pi/2 (written as rpy (pi/2, pi, pi) like ur_description), d6 -->
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0996 0" rpy="1.5707963267948966 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- The controller's Base frame, rotated by pi about z from base_link (as in ur_description). -->
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <!-- default tool frame: x left, y up, z forward (the composition with the flange joint is the identity) -->
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
</robot>
