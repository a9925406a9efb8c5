<?xml version="1.0"?>
<!-- StereoPath differential-drive UGV.
     base_link origin = chassis centre, 0.10 m above the ground when resting; +x forward, +y left.
     Chassis 0.40 x 0.32 x 0.12 m; driven wheels r = 0.07 m at y = +-0.185 (track 0.37 m); rear caster.
     Wheel collisions are spheres of the wheel radius: cheap, smooth contacts on the heightfield.
     marker_top: a UV-mapped 0.32 m white quad whose texture (the ArUco marker) the env applies. -->
<robot name="stereopath_ugv">
  <material name="chassis_grey"><color rgba="0.25 0.25 0.27 1"/></material>
  <material name="wheel_black"><color rgba="0.05 0.05 0.05 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="-0.04 0 0" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="0.12" iyz="0" izz="0.17"/>
    </inertial>
    <visual>
      <geometry><box size="0.40 0.32 0.12"/></geometry>
      <material name="chassis_grey"/>
    </visual>
    <collision>
      <geometry><box size="0.40 0.32 0.12"/></geometry>
    </collision>
  </link>
  <link name="left_wheel">
    <inertial><mass value="0.5"/><inertia ixx="0.0007" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0007"/></inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.07" length="0.04"/></geometry>
      <material name="wheel_black"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.07"/></geometry>
    </collision>
  </link>
  <link name="right_wheel">
    <inertial><mass value="0.5"/><inertia ixx="0.0007" ixy="0" ixz="0" iyy="0.0012" iyz="0" izz="0.0007"/></inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.07" length="0.04"/></geometry>
      <material name="wheel_black"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.07"/></geometry>
    </collision>
  </link>
  <link name="caster">
    <inertial><mass value="0.1"/><inertia ixx="0.00004" ixy="0" ixz="0" iyy="0.00004" iyz="0" izz="0.00004"/></inertial>
    <visual><geometry><sphere radius="0.035"/></geometry><material name="wheel_black"/></visual>
    <collision><geometry><sphere radius="0.035"/></geometry></collision>
  </link>
  <link name="marker_top">
    <inertial><mass value="0.01"/><inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00001"/></inertial>
    <visual><geometry><mesh filename="ugv_top.obj" scale="1 1 1"/></geometry></visual>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="left_wheel"/>
    <origin xyz="0 0.185 -0.03" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/><child link="right_wheel"/>
    <origin xyz="0 -0.185 -0.03" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="caster_joint" type="fixed">
    <parent link="base_link"/><child link="caster"/>
    <origin xyz="-0.15 0 -0.065" rpy="0 0 0"/>
  </joint>
  <joint name="marker_joint" type="fixed">
    <parent link="base_link"/><child link="marker_top"/>
    <origin xyz="0 0 0.062" rpy="0 0 0"/>
  </joint>
</robot>
