<?xml version="1.0"?>
<!-- SoleCell indy7: Neuromeka's Indy7, the arm of the paper's experiment, with its published
     kinematics, limits and mass data, carrying SoleCell's glue dispensing valve. Units: metres,
     kilograms, radians.

     Sources (public; urdf/README.md says what each one confirmed):
       - kinematics (joint origins, axes and frames, flange 0.06 m beyond joint5's frame):
         github.com/neuromeka-robotics/indy-ros2, indy_description/urdf/config/indy7/kinematics.yaml,
         the same numbers as github.com/neuromeka-robotics/indy-ros,
         indy7_description/urdf/indy7.urdf;
       - position limits +-175 deg, joint5 +-215 deg: indy-ros, indy7_description/urdf/indy7.xacro;
       - efforts 431.97 / 431.97 / 197.23 / 79.79 / 79.79 / 79.79 N m:
         github.com/neuromeka-robotics/nrmk_isaaclab_public, isaac_neuromeka/assets/indy.py;
       - link masses, centres of mass, inertia tensors (arm 26.38 kg):
         indy-ros2, indy_description/urdf/config/indy7/physical_parameters.yaml;
       - velocities 150 / 150 / 150 / 180 / 180 / 180 deg/s: SoleCell issue 10, the Indy7 data
         sheet's figures. Neuromeka's Isaac Lab asset above uses 159 and 189 deg/s (2.775 and
         3.299 rad/s); the lower data-sheet values are kept. (Neuromeka's URDFs carry placeholder
         limits, effort 10 and velocity 1, for every joint.)
     Geometry is SoleCell's own: cylinders and boxes near the real links' sizes, no meshes.

     Joint and link names are Neuromeka's: joint0..joint5 are J1..J6, link0 is the base, so joint
     values are the real controller's. At q = 0 the arm stands straight up. Measured on the axes
     (tests/test_indy7.py): J2 axis 0.2995 m above the base, J2 to J3 0.450 m, J3 to the J5 axis
     0.267 + 0.083 m along J4, J5 axis to J6's frame 0.168 m, J4 and J6 axes 0.183 m apart along
     J5 (the offset wrist), the flange ("tcp" in Neuromeka's files, "flange" here) 0.06 m beyond
     J6's frame. The tool hangs off the flange: the TCP is the link "tcp" at the nozzle tip; its
     z axis points out of the nozzle (the glue exit direction), its x axis along the flange
     axis: the side-mounted valve puts the tip 80 mm beyond the flange along its axis and 150 mm
     off it (so that the wrist clears the sole's heel while the nozzle works the toe: see
     urdf/README.md). Tool masses: bracket 0.4 kg, valve 0.6 kg, nozzle 0.02 kg. -->
<robot name="solecell_indy7">
  <material name="white"><color rgba="0.90 0.90 0.92 1"/></material>
  <material name="grey"><color rgba="0.55 0.57 0.60 1"/></material>
  <material name="blue"><color rgba="0.20 0.35 0.65 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="brass"><color rgba="0.80 0.62 0.25 1"/></material>
  <link name="link0">
    <inertial>
      <origin xyz="-0.000312 -0.000014 0.039961" rpy="0 0 0"/>
      <mass value="1.6703078"/>
      <inertia ixx="0.00454876" ixy="0.0000000016" ixz="0.0000218393" iyy="0.00458197"
               iyz="0.000000837505" izz="0.00710537"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0900" length="0.0775"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03875" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0900" length="0.0775"/></geometry>
    </collision>
  </link>
  <joint name="joint0" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0 0 0.0775" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="431.97" velocity="2.617993878"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.000001 -0.038646 0.150736" rpy="0 0 0"/>
      <mass value="11.44444535"/>
      <inertia ixx="0.116323" ixy="0.0000000222316" ixz="-0.00000046999" iyy="0.108785"
               iyz="0.0285016" izz="0.0563049"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.111" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.2220"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.111" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.2220"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.032 0.222" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.0640"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 -0.032 0.222" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.0640"/></geometry>
    </collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 -0.109 0.222" rpy="1.5707963267948966 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="431.97" velocity="2.617993878"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="-0.24825 -0.000002 0.076528" rpy="0 0 0"/>
      <mass value="5.84766553"/>
      <inertia ixx="0.0189366" ixy="0.0000034203" ixz="-0.00834429" iyy="0.17272"
               iyz="0.00000113689" izz="0.170434"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.0900"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0750" length="0.0900"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.225 0 -0.015" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0600" length="0.3300"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="-0.225 0 -0.015" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0600" length="0.3300"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.450 0 -0.0305" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0600" length="0.0900"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="-0.450 0 -0.0305" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0600" length="0.0900"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="-0.450 0 -0.0305" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="197.23" velocity="2.617993878"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="-0.129304 0 -0.072209" rpy="0 0 0"/>
      <mass value="2.68206064"/>
      <inertia ixx="0.00482985" ixy="-0.0000000984611" ixz="-0.00200555" iyy="0.0323203"
               iyz="-0.00000000483644" izz="0.0321118"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0525" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0500" length="0.0450"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0525" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0500" length="0.0450"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.1335 0 -0.075" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0450" length="0.2670"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="-0.1335 0 -0.075" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0450" length="0.2670"/></geometry>
    </collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.267 0 -0.075" rpy="-1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="79.79" velocity="3.141592654"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="-0.000002 -0.035728 0.051948" rpy="0 0 0"/>
      <mass value="2.12987371"/>
      <inertia ixx="0.008317" ixy="0.000000165371" ixz="0.0000000778251" iyy="0.00436163"
               iyz="0.00235724" izz="0.00676042"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0415" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.0830"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0415" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.0830"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.057 0.083" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.1140"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 -0.057 0.083" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.1140"/></geometry>
    </collision>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 -0.114 0.083" rpy="1.5707963267948966 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326191" upper="3.054326191" effort="79.79" velocity="3.141592654"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="-0.045433 0.000003 0.062349" rpy="0 0 0"/>
      <mass value="2.22412271"/>
      <inertia ixx="0.00421323" ixy="0.00000113616" ixz="0.00133166" iyy="0.010418"
               iyz="-0.000000843651" izz="0.0100514"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0345" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.0690"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0345" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.0690"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.084 0 0.069" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0450" length="0.1680"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="-0.084 0 0.069" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0450" length="0.1680"/></geometry>
    </collision>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="-0.168 0 0.069" rpy="-1.5707963267948966 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.752457892" upper="3.752457892" effort="79.79" velocity="3.141592654"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0 -0.000421 0.031452" rpy="0 0 0"/>
      <mass value="0.38254932"/>
      <inertia ixx="0.000301771" ixy="0.0000000594367" ixz="0" iyy="0.000300473"
               iyz="0.0000000519522" izz="0.000392017"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.030" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.0600"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.030" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0450" length="0.0600"/></geometry>
    </collision>
  </link>
  <joint name="flange_joint" type="fixed">
    <parent link="link6"/>
    <child link="flange"/>
    <origin xyz="0 0 0.060" rpy="0 0 0"/>
  </joint>
  <link name="flange">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-08" ixy="0" ixz="0" iyy="1e-08" iyz="0" izz="1e-08"/>
    </inertial>
  </link>
  <!-- the dispensing tool, from the flange on: bracket, valve (150 mm long), nozzle -->
  <joint name="tool_mount" type="fixed">
    <parent link="flange"/>
    <child link="bracket"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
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
      <origin xyz="0.0000 0.0000 0.0350" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00121875" ixy="0" ixz="0" iyy="0.00121875" iyz="0" izz="0.0001875"/>
    </inertial>
    <visual>
      <origin xyz="0.0000 0.0000 0.0350" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0250" length="0.1500"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0.0000 0.0000 0.0350" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0250" length="0.1500"/></geometry>
    </collision>
  </link>
  <joint name="nozzle_mount" type="fixed">
    <parent link="dispenser"/>
    <child link="nozzle"/>
    <origin xyz="0.0000 0.0000 0.1100" rpy="0 0 0"/>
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
