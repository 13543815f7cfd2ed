<?xml version="1.0"?>
<!-- Mapping quadrotor, X layout, 500 mm wheelbase, 10 inch propellers.
     One rigid link: rotors are visuals only; sim/vehicle.py applies each rotor's thrust at its
     position (rotor_angles_deg, arm_length_m, rotor_height_m in quadrotor.json).
     Mass and inertia here equal quadrotor.json; the loader sets them from the JSON anyway.
     Link origin = centre of mass; the collision box bottom (landing gear) is 0.12 m below it. -->
<robot name="mapping_quadrotor">
  <material name="carbon"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="shell"><color rgba="0.85 0.85 0.9 1"/></material>
  <material name="prop_front"><color rgba="0.9 0.2 0.1 0.6"/></material>
  <material name="prop_rear"><color rgba="0.2 0.2 0.2 0.6"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0225" ixy="0" ixz="0" iyy="0.0225" iyz="0" izz="0.038"/>
    </inertial>
    <visual name="body">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.2 0.08"/></geometry>
      <material name="shell"/>
    </visual>
    <visual name="arm0">
      <origin xyz="0.0884 -0.0884 0.02" rpy="0 0 -0.7854"/>
      <geometry><box size="0.25 0.02 0.02"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm1">
      <origin xyz="-0.0884 0.0884 0.02" rpy="0 0 2.3562"/>
      <geometry><box size="0.25 0.02 0.02"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm2">
      <origin xyz="0.0884 0.0884 0.02" rpy="0 0 0.7854"/>
      <geometry><box size="0.25 0.02 0.02"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="arm3">
      <origin xyz="-0.0884 -0.0884 0.02" rpy="0 0 -2.3562"/>
      <geometry><box size="0.25 0.02 0.02"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="rotor0">
      <origin xyz="0.1768 -0.1768 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="prop_front"/>
    </visual>
    <visual name="rotor1">
      <origin xyz="-0.1768 0.1768 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="prop_rear"/>
    </visual>
    <visual name="rotor2">
      <origin xyz="0.1768 0.1768 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="prop_front"/>
    </visual>
    <visual name="rotor3">
      <origin xyz="-0.1768 -0.1768 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.005"/></geometry>
      <material name="prop_rear"/>
    </visual>
    <visual name="camera">
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <geometry><box size="0.06 0.05 0.04"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="gear_left">
      <origin xyz="0 0.13 -0.11" rpy="0 0 0"/>
      <geometry><box size="0.3 0.02 0.02"/></geometry>
      <material name="carbon"/>
    </visual>
    <visual name="gear_right">
      <origin xyz="0 -0.13 -0.11" rpy="0 0 0"/>
      <geometry><box size="0.3 0.02 0.02"/></geometry>
      <material name="carbon"/>
    </visual>
    <collision name="body_and_gear">
      <origin xyz="0 0 -0.045" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.15"/></geometry>
    </collision>
  </link>
</robot>
