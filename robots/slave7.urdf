<?xml version="1.0"?>
<!--
  slave7: a 7-joint redundant arm for the teleoperation stack's remote site.

  Kinematics: the Franka Emika Panda, from the manufacturer's published
  Denavit-Hartenberg parameters (Craig's convention):
    a   = [0, 0, 0, 0.0825, -0.0825, 0, 0.088] m, flange d = 0.107 m
    d   = [0.333, 0, 0.316, 0, 0.384, 0, 0] m
    alpha = [0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2] rad
  and joint position, velocity and torque limits from the same documentation
  (Franka Emika, "Robot and interface specifications", FCI documentation).

  Inertial parameters: the identified, physically feasible set of
  C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
  "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of
  Feasible Parameters Using Penalty-Based Optimization",
  IEEE Robotics and Automation Letters 4(4), 2019, doi:10.1109/LRA.2019.2931248
  (mass, centre of mass in the link frame, inertia about the centre of mass).

  Added for this project: a flange, a wrist force/torque sensor (0.25 kg,
  measurement frame on its tool-side face), and a probe tool (0.15 kg) whose
  tip frame `slave_tool` is the controlled point. The elbow is the link after
  joint 4, `slave_elbow`. Joint damping/friction values are nominal.
  Visual geometry: simple cylinders and spheres, for drawing only.
-->
<robot name="slave7">
  <material name="slave_white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="slave_dark"><color rgba="0.25 0.25 0.28 1"/></material>
  <material name="slave_orange"><color rgba="0.95 0.55 0.15 1"/></material>
  <link name="slave_link0">
    <inertial><origin xyz="-0.041 0 0.05"/><mass value="3.06"/>
      <inertia ixx="0.0039" ixy="0" ixz="0" iyy="0.0047" iyz="0" izz="0.0047"/></inertial>
    <visual><origin xyz="0 0 0.07"/><geometry><cylinder radius="0.08" length="0.14"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_link1">
    <inertial>
      <origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/>
      <mass value="4.970684"/>
      <inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="slave_white"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_link2">
    <inertial>
      <origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.06 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="slave_dark"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_link3">
    <inertial>
      <origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/>
      <mass value="3.228604"/>
      <inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="slave_white"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_elbow">
    <inertial>
      <origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/>
      <mass value="3.587895"/>
      <inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/>
    </inertial>
    <visual>
      <origin xyz="-0.04 0.1 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="slave_dark"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_link5">
    <inertial>
      <origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.24"/></geometry>
      <material name="slave_white"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_link6">
    <inertial>
      <origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/>
    </inertial>
    <visual>
      <origin xyz="0.044 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="slave_dark"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <link name="slave_link7">
    <inertial>
      <origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/>
      <mass value="0.735522"/>
      <inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
      <material name="slave_white"/>
    </visual>
    <visual><geometry><sphere radius="0.065"/></geometry><material name="slave_dark"/></visual>
  </link>
  <joint name="slave_joint1" type="revolute">
    <parent link="slave_link0"/><child link="slave_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="slave_joint2" type="revolute">
    <parent link="slave_link1"/><child link="slave_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="slave_joint3" type="revolute">
    <parent link="slave_link2"/><child link="slave_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="slave_joint4" type="revolute">
    <parent link="slave_link3"/><child link="slave_elbow"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="slave_joint5" type="revolute">
    <parent link="slave_elbow"/><child link="slave_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="slave_joint6" type="revolute">
    <parent link="slave_link5"/><child link="slave_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="slave_joint7" type="revolute">
    <parent link="slave_link6"/><child link="slave_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <link name="slave_flange"/>
  <joint name="slave_flange_joint" type="fixed">
    <parent link="slave_link7"/><child link="slave_flange"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <!-- Wrist force/torque sensor: body 0.035 m thick; its measurement frame is the tool-side face. -->
  <link name="slave_ft_sensor">
    <inertial><origin xyz="0 0 -0.0175"/><mass value="0.25"/>
      <inertia ixx="0.00012" ixy="0" ixz="0" iyy="0.00012" iyz="0" izz="0.0002"/></inertial>
    <visual><origin xyz="0 0 -0.0175"/><geometry><cylinder radius="0.04" length="0.035"/></geometry><material name="slave_dark"/></visual>
  </link>
  <joint name="slave_ft_sensor_joint" type="fixed">
    <parent link="slave_flange"/><child link="slave_ft_sensor"/>
    <origin xyz="0 0 0.035" rpy="0 0 0"/>
  </joint>
  <!-- Probe tool: a rod ending in a ball; `slave_tool` is the ball's centre. -->
  <link name="slave_tool">
    <inertial><origin xyz="0 0 -0.05"/><mass value="0.15"/>
      <inertia ixx="0.00013" ixy="0" ixz="0" iyy="0.00013" iyz="0" izz="0.00001"/></inertial>
    <visual><origin xyz="0 0 -0.05"/><geometry><cylinder radius="0.008" length="0.1"/></geometry><material name="slave_orange"/></visual>
    <visual><geometry><sphere radius="0.015"/></geometry><material name="slave_orange"/></visual>
  </link>
  <joint name="slave_tool_joint" type="fixed">
    <parent link="slave_ft_sensor"/><child link="slave_tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
