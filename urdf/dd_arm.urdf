<?xml version="1.0"?>
<!-- The paper's 3-DOF direct-drive arm. Every number is explained in urdf/README.md.
     Actuator values without a URDF field (armature Jo, voltage-to-torque D, input limit)
     live beside this file in dd_arm.actuators.json. -->
<robot name="dd_arm">
  <material name="grey"><color rgba="0.55 0.57 0.60 1.0"/></material>
  <material name="blue"><color rgba="0.20 0.35 0.75 1.0"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.15 1.0"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.30 0.30 0.04"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- Column: turns about the vertical axis (joint 1); its top carries the shoulder. -->
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" velocity="3.0" effort="2.0"/>
    <dynamics damping="3.1" friction="0.04"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.45" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.65" ixy="0" ixz="0" iyy="0.65" iyz="0" izz="0.045"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.37" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.74"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.74" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- Shoulder (joint 2): pitch; th2 = 0 points the upper arm straight up. -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.74" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" velocity="3.0" effort="2.0"/>
    <dynamics damping="3.1" friction="0.016"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 -0.088" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.060" ixy="0" ixz="0.002" iyy="0.062" iyz="0" izz="0.008"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.30"/></geometry>
      <material name="blue"/>
    </visual>
    <visual>
      <!-- counterweight below the shoulder -->
      <origin xyz="0 0 -0.12" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.08"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.30" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.045" length="0.09"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- Elbow (joint 3): pitch, parallel to joint 2. -->
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.30" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.618" upper="2.618" velocity="3.0" effort="1.0"/>
    <dynamics damping="2.0" friction="0.035"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.005" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.0125" iyz="0.0004" izz="0.002"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10" rpy="0 0 0"/>
      <geometry><box size="0.035 0.035 0.20"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.05"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <!-- The pen at the tip of link 3: the task-space point of the paper. -->
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
  </joint>
  <link name="tool">
    <visual>
      <geometry><sphere radius="0.012"/></geometry>
      <material name="dark"/>
    </visual>
  </link>
</robot>
