<?xml version="1.0"?>
<!-- SoleCell conveyor: belt, frame and the laser-line scanner's housing. Metres (URDF).
     Base frame = the cell's world frame: origin on the belt surface (z = 0) on the scanner's
     laser plane (x = 0), centred across the belt; +x is the belt's travel direction.
     Only the belt collides (it is what the scanner and the glue see); frame and scanner housing
     are visual only. The belt runs from x = -0.7 m (loading, upstream) to x = 1.3 m
     (downstream, past the robot station). cell/conveyor.py reads the belt box back from PyBullet. -->
<robot name="solecell_conveyor">
  <material name="belt_black"><color rgba="0.12 0.12 0.12 1"/></material>
  <material name="frame_grey"><color rgba="0.6 0.62 0.65 1"/></material>
  <material name="scanner_blue"><color rgba="0.15 0.3 0.7 1"/></material>

  <link name="belt">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.3 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="2.0 0.4 0.01"/></geometry>
      <material name="belt_black"/>
    </visual>
    <collision>
      <origin xyz="0.3 0 -0.005" rpy="0 0 0"/>
      <geometry><box size="2.0 0.4 0.01"/></geometry>
    </collision>
  </link>

  <link name="frame">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0.3 0.215 -0.03" rpy="0 0 0"/>
      <geometry><box size="2.1 0.03 0.06"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual>
      <origin xyz="0.3 -0.215 -0.03" rpy="0 0 0"/>
      <geometry><box size="2.1 0.03 0.06"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.65 0 -0.4" rpy="0 0 0"/>
      <geometry><box size="0.05 0.45 0.7"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual>
      <origin xyz="1.25 0 -0.4" rpy="0 0 0"/>
      <geometry><box size="0.05 0.45 0.7"/></geometry>
      <material name="frame_grey"/>
    </visual>
  </link>
  <joint name="belt_to_frame" type="fixed">
    <parent link="belt"/>
    <child link="frame"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- Laser emitter at (0, 0, 0.4), camera at (-0.231, 0, 0.4): the default ScannerConfig
       (stand-off 400 mm, triangulation angle 30 deg). Housing just above them, plus a gantry. -->
  <link name="scanner">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="-0.115 0 0.43" rpy="0 0 0"/>
      <geometry><box size="0.29 0.09 0.06"/></geometry>
      <material name="scanner_blue"/>
    </visual>
    <visual>
      <origin xyz="-0.115 0.225 0.23" rpy="0 0 0"/>
      <geometry><box size="0.04 0.04 0.46"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.115 -0.225 0.23" rpy="0 0 0"/>
      <geometry><box size="0.04 0.04 0.46"/></geometry>
      <material name="frame_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.115 0 0.47" rpy="0 0 0"/>
      <geometry><box size="0.04 0.49 0.03"/></geometry>
      <material name="frame_grey"/>
    </visual>
  </link>
  <joint name="frame_to_scanner" type="fixed">
    <parent link="frame"/>
    <child link="scanner"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
