<?xml version="1.0"?>
<!-- SoleCell arm6: a 6-axis arm with Indy7-class kinematics (800 mm reach to the flange,
     yaw-pitch-pitch-roll-pitch-roll, 30 mm net lateral wrist offset) carrying a glue
     dispensing valve with a needle nozzle. Authored for SoleCell; not Neuromeka's model.
     Units: metres, kilograms, radians. Every arm frame is parallel to the base at q = 0 (arm
     straight up). Geometry: cylinders and boxes; each inertial is the solid primitive of
     the link's main body (m (3r^2 + h^2) / 12, m r^2 / 2). The TCP is the link "tcp" at
     the nozzle tip; its z axis points out of the nozzle (the glue exit direction), its x
     axis along the flange axis: the side-mounted valve puts the tip 80 mm beyond the
     flange along its axis (180 mm from the wrist centre) and 100 mm off it. -->
<robot name="solecell_arm6">
  <material name="grey"><color rgba="0.75 0.77 0.80 1"/></material>
  <material name="blue"><color rgba="0.20 0.35 0.65 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="brass"><color rgba="0.80 0.62 0.25 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0102333" ixy="0" ixz="0" iyy="0.0102333" iyz="0" izz="0.0162"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0900" length="0.0800"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0900" length="0.0800"/></geometry>
    </collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0.0000 0.0000 0.0800" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="431" velocity="2.617993878"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.0000 0.0000 0.1100" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.0271979" ixy="0" ixz="0" iyy="0.0271979" iyz="0" izz="0.0140625"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.1100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.2200"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.1100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.2200"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0000 0.0400 0.2200" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0700" length="0.0800"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0400 0.2200" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0700" length="0.0800"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.0000 0.1000 0.2200" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="431" velocity="2.617993878"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.0000 0.0000 0.2000" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.0996333" ixy="0" ixz="0" iyy="0.0996333" iyz="0" izz="0.0126"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.2000" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0600" length="0.2800"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.2000" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0600" length="0.2800"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0000 0.0000 0.0000" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0700" length="0.1000"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0000" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0700" length="0.1000"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0000 0.0000 0.4000" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0650" length="0.1000"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.4000" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0650" length="0.1000"/></geometry>
    </collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.0000 0.0000 0.4000" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="197" velocity="3.141592654"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.0000 -0.0700 0.0700" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.00875" ixy="0" ixz="0" iyy="0.00875" iyz="0" izz="0.004375"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 -0.0350 0.0000" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0550" length="0.0700"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0000 -0.0350 0.0000" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0550" length="0.0700"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0000 -0.0700 0.0800" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0500" length="0.1400"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0000 -0.0700 0.0800" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0500" length="0.1400"/></geometry>
    </collision>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0000 -0.0700 0.1500" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="79" velocity="3.141592654"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0700" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.00534896" ixy="0" ixz="0" iyy="0.00534896" iyz="0" izz="0.00253125"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0700" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.1000"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0700" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.1000"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0000 0.0000 0.1500" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0500" length="0.0900"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.1500" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0500" length="0.0900"/></geometry>
    </collision>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.0000 0.0000 0.1500" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="79" velocity="3.141592654"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0600" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.00185" ixy="0" ixz="0" iyy="0.00185" iyz="0" izz="0.0012"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0650" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0400" length="0.0700"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0650" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0400" length="0.0700"/></geometry>
    </collision>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.0000 0.0000 0.1000" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.752457892" upper="3.752457892" effort="79" velocity="3.141592654"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.0000 0.0000 -0.0100" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00013" ixy="0" ixz="0" iyy="0.00013" iyz="0" izz="0.00024"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 -0.0100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0400" length="0.0200"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 -0.0100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0400" length="0.0200"/></geometry>
    </collision>
  </link>
  <joint name="tool_mount" type="fixed">
    <parent link="link6"/>
    <child link="bracket"/>
    <origin xyz="0.0000 0.0000 0.0000" rpy="0 0 0"/>
  </joint>
  <link name="bracket">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.000296667" ixy="0" ixz="0" iyy="0.000296667" iyz="0" izz="0.000166667"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
      <geometry><box size="0.0500 0.0500 0.0800"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
      <geometry><box size="0.0500 0.0500 0.0800"/></geometry>
    </collision>
  </link>
  <joint name="valve_mount" type="fixed">
    <parent link="bracket"/>
    <child link="dispenser"/>
    <origin xyz="0.0000 0.0000 0.0800" rpy="0 -1.5707963267948966 0"/>
  </joint>
  <link name="dispenser">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0100" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00059375" ixy="0" ixz="0" iyy="0.00059375" iyz="0" izz="0.0001875"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0250" length="0.1000"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0250" length="0.1000"/></geometry>
    </collision>
  </link>
  <joint name="nozzle_mount" type="fixed">
    <parent link="dispenser"/>
    <child link="nozzle"/>
    <origin xyz="0.0000 0.0000 0.0600" rpy="0 0 0"/>
  </joint>
  <link name="nozzle">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0200" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="2.74667e-06" ixy="0" ixz="0" iyy="2.74667e-06" iyz="0" izz="1.6e-07"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0150" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0060" length="0.0300"/></geometry>
      <material name="brass"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0150" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0060" length="0.0300"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0000 0.0000 0.0350" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0025" length="0.0100"/></geometry>
      <material name="brass"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0350" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0025" length="0.0100"/></geometry>
    </collision>
  </link>
  <joint name="tcp_joint" type="fixed">
    <parent link="nozzle"/>
    <child link="tcp"/>
    <origin xyz="0.0000 0.0000 0.0400" rpy="0 0 0"/>
  </joint>
  <link name="tcp">
    <inertial>
      <origin xyz="0.0000 0.0000 0.0000" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-08" ixy="0" ixz="0" iyy="1e-08" iyz="0" izz="1e-08"/>
    </inertial>
  </link>
</robot>
