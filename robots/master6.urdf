<?xml version="1.0"?>
<!--
  master6: a desk-size 6-joint haptic master arm for the teleoperation
  stack's operator site, designed for this project.

  Kinematics, unlike slave7 on purpose: base yaw (z), shoulder and elbow
  pitch (y) with a 0.24 m upper arm and a 0.20 m forearm (0.02 m offset),
  and a spherical wrist whose three axes (roll x, pitch y, yaw z) meet at one
  point; the handle sits 0.06 m beyond the wrist centre. At q = 0 the arm is
  bent (shoulder raised 0.5 rad, elbow lowered 1.2 rad, wrist levelled) so
  the zero posture is away from the straight-arm and wrist singularities.

  Light links as a haptic master should have: 1.45 kg of moving mass.
  Inertias are those of uniform rods and cylinders of the drawn size.
  Joint torque limits are those of small direct-drive/capstan motors.
-->
<robot name="master6">
  <material name="master_grey"><color rgba="0.55 0.57 0.6 1"/></material>
  <material name="master_blue"><color rgba="0.2 0.45 0.85 1"/></material>
  <material name="master_red"><color rgba="0.85 0.2 0.2 1"/></material>
  <link name="master_base">
    <inertial><origin xyz="0 0 0.05"/><mass value="2.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.006"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.07" length="0.1"/></geometry><material name="master_grey"/></visual>
  </link>
  <link name="master_link1">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.45"/>
      <inertia ixx="0.00041625" ixy="0" ixz="0" iyy="0.00041625" iyz="0" izz="0.0005625"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.06"/></geometry>
      <material name="master_grey"/>
    </visual>
  </link>
  <link name="master_upper_arm">
    <inertial>
      <origin xyz="0.12 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="8e-05" ixy="0" ixz="0" iyy="0.00196" iyz="0" izz="0.00196"/>
    </inertial>
    <visual>
      <origin xyz="0.12 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.018" length="0.24"/></geometry>
      <material name="master_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="master_grey"/>
    </visual>
  </link>
  <link name="master_elbow">
    <inertial>
      <origin xyz="0.1 0 0.01" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="3.84e-05" ixy="0" ixz="0" iyy="0.0010192" iyz="0" izz="0.0010192"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0.01" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.015" length="0.2"/></geometry>
      <material name="master_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="master_grey"/>
    </visual>
  </link>
  <link name="master_wrist_roll">
    <inertial>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <mass value="0.12"/>
      <inertia ixx="2.4e-05" ixy="0" ixz="0" iyy="2.8e-05" iyz="0" izz="2.8e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.04 0.035 0.035"/></geometry>
      <material name="master_grey"/>
    </visual>
  </link>
  <link name="master_wrist_pitch">
    <inertial>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <mass value="0.08"/>
      <inertia ixx="1.05e-05" ixy="0" ixz="0" iyy="9e-06" iyz="0" izz="1.05e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.014" length="0.04"/></geometry>
      <material name="master_grey"/>
    </visual>
  </link>
  <!-- Wrist yaw body and the handle the operator grasps (0.10 kg together). -->
  <link name="master_wrist_yaw">
    <inertial>
      <origin xyz="0.04 0 0" rpy="0 0 0"/>
      <mass value="0.10"/>
      <inertia ixx="1.125e-05" ixy="0" ixz="0" iyy="5.89583e-05" iyz="0" izz="5.89583e-05"/>
    </inertial>
    <visual>
      <origin xyz="0.03 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.012" length="0.06"/></geometry>
      <material name="master_red"/>
    </visual>
  </link>
  <joint name="master_joint1" type="revolute">
    <parent link="master_base"/><child link="master_link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" velocity="6.0" effort="6.0"/>
    <dynamics damping="0.002" friction="0.0"/>
  </joint>
  <joint name="master_joint2" type="revolute">
    <parent link="master_link1"/><child link="master_upper_arm"/>
    <origin xyz="0 0 0.06" rpy="0 -0.5 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.4" upper="1.4" velocity="6.0" effort="6.0"/>
    <dynamics damping="0.002" friction="0.0"/>
  </joint>
  <joint name="master_joint3" type="revolute">
    <parent link="master_upper_arm"/><child link="master_elbow"/>
    <origin xyz="0.24 0 0" rpy="0 1.2 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="1.2" velocity="6.0" effort="4.0"/>
    <dynamics damping="0.002" friction="0.0"/>
  </joint>
  <joint name="master_joint4" type="revolute">
    <parent link="master_elbow"/><child link="master_wrist_roll"/>
    <origin xyz="0.2 0 0.02" rpy="0 -0.7 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.8" upper="2.8" velocity="8.0" effort="1.0"/>
    <dynamics damping="0.002" friction="0.0"/>
  </joint>
  <joint name="master_joint5" type="revolute">
    <parent link="master_wrist_roll"/><child link="master_wrist_pitch"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" velocity="8.0" effort="1.0"/>
    <dynamics damping="0.002" friction="0.0"/>
  </joint>
  <joint name="master_joint6" type="revolute">
    <parent link="master_wrist_pitch"/><child link="master_wrist_yaw"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="8.0" effort="1.0"/>
    <dynamics damping="0.002" friction="0.0"/>
  </joint>
  <link name="master_handle">
    <visual><geometry><sphere radius="0.018"/></geometry><material name="master_red"/></visual>
  </link>
  <joint name="master_handle_joint" type="fixed">
    <parent link="master_wrist_yaw"/><child link="master_handle"/>
    <origin xyz="0.06 0 0" rpy="0 0 0"/>
  </joint>
</robot>
