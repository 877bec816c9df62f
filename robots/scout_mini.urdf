<?xml version="1.0"?>
<!--
  AgileX Scout Mini, magsim's own description (primitive shapes, real mass).

  Public numbers (ROS description packages and the maker's sheet): chassis
  0.62 x 0.585 x 0.235 m (sheet 612 x 580 x 245 mm), wheelbase 0.464 m, track
  0.417 m, ground clearance 0.115 m, about 23 kg (the public URDF's 60 kg is
  inflated), top speed 3 m/s.

  Wheel radius: the descriptions disagree. The sheet's 245 mm overall height is
  set by the wheel tops and the 115 mm clearance by the body's underside; the hub
  motors bolt to the body's side plates, so the axle lies between the underside
  and the top: 0.115 m <= r <= 0.1225 m. We take r = 0.12 m.

  base_link: centre of the body at axle height (0.12 m above the floor), x forward,
  z up. The body box spans 0.115-0.235 m above the floor and is 0.30 m wide, so it
  clears the wheels' inner faces (0.1635 m from the centre line).
  Masses: body 19 kg, wheels 1 kg each: 23 kg. Inertias are the solids' own.

  Eight tri-axial magnetometers mag_0..mag_7, fixed to base_link at 0.20 m above
  the floor: mag_0-mag_3 on the front edge, mag_4-mag_7 on the rear, several with
  rotated mountings (see each joint). They are massless links found by name.
-->
<robot name="scout_mini">
  <material name="grey"><color rgba="0.3 0.3 0.32 1"/></material>
  <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>
  <material name="yellow"><color rgba="0.95 0.8 0.1 1"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <mass value="19.0"/>
      <inertia ixx="0.16530" ixy="0" ixz="0" iyy="0.63137" iyz="0" izz="0.75113"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><box size="0.62 0.30 0.12"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><box size="0.62 0.30 0.12"/></geometry>
    </collision>
  </link>

  <link name="front_left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004275" ixy="0" ixz="0" iyy="0.0072" iyz="0" izz="0.004275"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="front_left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="front_left_wheel"/>
    <origin xyz="0.2320 0.2085 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="25"/>
  </joint>
  <link name="front_right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004275" ixy="0" ixz="0" iyy="0.0072" iyz="0" izz="0.004275"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="front_right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="front_right_wheel"/>
    <origin xyz="0.2320 -0.2085 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="25"/>
  </joint>
  <link name="rear_left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004275" ixy="0" ixz="0" iyy="0.0072" iyz="0" izz="0.004275"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="rear_left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="rear_left_wheel"/>
    <origin xyz="-0.2320 0.2085 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="25"/>
  </joint>
  <link name="rear_right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.004275" ixy="0" ixz="0" iyy="0.0072" iyz="0" izz="0.004275"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.12" length="0.09"/></geometry>
    </collision>
  </link>
  <joint name="rear_right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="rear_right_wheel"/>
    <origin xyz="-0.2320 -0.2085 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" velocity="25"/>
  </joint>
  <!-- mag_0: upright, axes as base_link -->
  <link name="mag_0">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_0_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_0"/>
    <origin xyz="0.300 0.140 0.080" rpy="0 0 0"/>
  </joint>
  <!-- mag_1: yawed +90° -->
  <link name="mag_1">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_1_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_1"/>
    <origin xyz="0.300 0.050 0.080" rpy="0 0 1.57079633"/>
  </joint>
  <!-- mag_2: upside down (rolled 180°) -->
  <link name="mag_2">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_2_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_2"/>
    <origin xyz="0.300 -0.050 0.080" rpy="3.14159265 0 0"/>
  </joint>
  <!-- mag_3: upright -->
  <link name="mag_3">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_3_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_3"/>
    <origin xyz="0.300 -0.140 0.080" rpy="0 0 0"/>
  </joint>
  <!-- mag_4: yawed 180° -->
  <link name="mag_4">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_4_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_4"/>
    <origin xyz="-0.300 0.140 0.080" rpy="0 0 3.14159265"/>
  </joint>
  <!-- mag_5: upright -->
  <link name="mag_5">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_5_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_5"/>
    <origin xyz="-0.300 0.050 0.080" rpy="0 0 0"/>
  </joint>
  <!-- mag_6: tilted 20° in roll, yawed −90° -->
  <link name="mag_6">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_6_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_6"/>
    <origin xyz="-0.300 -0.050 0.080" rpy="0.35 0 -1.57079633"/>
  </joint>
  <!-- mag_7: upright -->
  <link name="mag_7">
    <visual>
      <geometry><box size="0.02 0.02 0.005"/></geometry>
      <material name="yellow"/>
    </visual>
  </link>
  <joint name="mag_7_joint" type="fixed">
    <parent link="base_link"/>
    <child link="mag_7"/>
    <origin xyz="-0.300 -0.140 0.080" rpy="0 0 0"/>
  </joint>
</robot>
