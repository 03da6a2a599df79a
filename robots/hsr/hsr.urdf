<?xml version="1.0"?>
<!--
  R-LGP simplified Toyota HSR (hsrb4s).

  Kinematics (joint origins, axes, limits, velocities, efforts) follow the HSR. Geometry is
  primitives only (boxes and cylinders, no meshes), each sized and placed from the bounding box
  of the corresponding HSR link shape in that link's frame; visuals repeat the collision
  primitives. Masses are approximate.

  Root: base_footprint (floor). Tool frame: hand_palm_link.
  At the zero configuration the arm points straight up and hand_palm_link is at
  (0.158, 0.078, 0.8255) in base_footprint, rotated by pi about z (palm z up).
  The arm hangs off base_link; torso_lift_joint mimics arm_lift_joint (x 0.5) and carries only
  the torso shell and the head. The mobile base is not modelled as joints here: the planner
  prepends a virtual x, y, yaw base. The hand is rigid (fingers fixed), its fingers standing open
  at an 85 mm gap between them (the HSR opens to 135 mm): the hand approaches and leaves what it
  grasps open, and closed fingers lie inside the open ones, so for collisions the open hand is
  the conservative model.
-->
<robot name="hsr">

  <!-- Base -->
  <!-- Floor frame under the base centre (root). No geometry. -->
  <link name="base_footprint"/>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Mobile base: round drive unit (wheels and casters lie inside it) and the rear body column. -->
  <link name="base_link">
    <inertial>
      <origin xyz="-0.040637 0.000207 0.272265" rpy="0 0 0"/>
      <mass value="50"/>
      <inertia ixx="2.18805" ixy="0.000888532" ixz="0.322143" iyy="2.08012" iyz="-0.00383129" izz="1.04943"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1155" rpy="0 0 0"/>
      <geometry><cylinder radius="0.218" length="0.207"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.0745 0 0.3995" rpy="0 0 0"/>
      <geometry><box size="0.225 0.374 0.361"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.1265 0.005 0.6425" rpy="0 0 0"/>
      <geometry><box size="0.073 0.29 0.125"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <collision name="base_drive_unit">
      <origin xyz="0 0 0.1155" rpy="0 0 0"/>
      <geometry><cylinder radius="0.218" length="0.207"/></geometry>
    </collision>
    <collision name="body_column">
      <origin xyz="-0.0745 0 0.3995" rpy="0 0 0"/>
      <geometry><box size="0.225 0.374 0.361"/></geometry>
    </collision>
    <collision name="body_column_top">
      <origin xyz="-0.1265 0.005 0.6425" rpy="0 0 0"/>
      <geometry><box size="0.073 0.29 0.125"/></geometry>
    </collision>
  </link>

  <!-- Arm (hangs off base_link) -->
  <joint name="arm_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="arm_lift_link"/>
    <origin xyz="0 0 0.34" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.69" effort="300" velocity="0.2"/>
  </joint>
  <link name="arm_lift_link">
    <inertial>
      <origin xyz="0.112 0.034 -0.0515" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.0197133" ixy="0" ixz="0" iyy="0.0120573" iyz="0" izz="0.016106"/>
    </inertial>
    <visual>
      <origin xyz="0.112 0.034 -0.0515" rpy="0 0 0"/>
      <geometry><box size="0.13 0.218 0.177"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <collision name="shoulder">
      <origin xyz="0.112 0.034 -0.0515" rpy="0 0 0"/>
      <geometry><box size="0.13 0.218 0.177"/></geometry>
    </collision>
  </link>
  <joint name="arm_flex_joint" type="revolute">
    <parent link="arm_lift_link"/>
    <child link="arm_flex_link"/>
    <origin xyz="0.141 0.078 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.62" upper="0" effort="100" velocity="1.2"/>
  </joint>
  <link name="arm_flex_link">
    <inertial>
      <origin xyz="-0.001 0.0085 0.0995" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0109692" ixy="0" ixz="0" iyy="0.0100381" iyz="0" izz="0.00237513"/>
    </inertial>
    <visual>
      <origin xyz="-0.001 0.0085 0.0995" rpy="0 0 0"/>
      <geometry><box size="0.076 0.115 0.273"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <collision name="arm_flex">
      <origin xyz="-0.001 0.0085 0.0995" rpy="0 0 0"/>
      <geometry><box size="0.076 0.115 0.273"/></geometry>
    </collision>
  </link>
  <joint name="arm_roll_joint" type="revolute">
    <parent link="arm_flex_link"/>
    <child link="arm_roll_link"/>
    <origin xyz="0.005 0 0.345" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="3.84" effort="100" velocity="2"/>
  </joint>
  <link name="arm_roll_link">
    <inertial>
      <origin xyz="-0.006 0.0055 -0.04" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.00253142" ixy="0" ixz="0" iyy="0.00202267" iyz="0" izz="0.00147142"/>
    </inertial>
    <visual>
      <origin xyz="-0.006 0.0055 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.076 0.109 0.136"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <collision name="arm_roll">
      <origin xyz="-0.006 0.0055 -0.04" rpy="0 0 0"/>
      <geometry><box size="0.076 0.109 0.136"/></geometry>
    </collision>
  </link>
  <joint name="wrist_flex_joint" type="revolute">
    <parent link="arm_roll_link"/>
    <child link="wrist_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.92" upper="1.22" effort="100" velocity="1.5"/>
  </joint>
  <link name="wrist_flex_link">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.000061675" ixy="0" ixz="0" iyy="0.000061675" iyz="0" izz="0.00004335"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.017" length="0.04"/></geometry>
      <material name="hsr_grey"><color rgba="0.55 0.55 0.57 1"/></material>
    </visual>
    <collision name="wrist_flex">
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.017" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="wrist_roll_joint" type="revolute">
    <parent link="wrist_flex_link"/>
    <child link="wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.92" upper="3.67" effort="100" velocity="1.5"/>
  </joint>
  <link name="wrist_roll_link">
    <inertial>
      <origin xyz="-0.008 0 0.094" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0009434" ixy="0" ixz="0" iyy="0.0007274" iyz="0" izz="0.0008244"/>
    </inertial>
    <visual>
      <origin xyz="-0.008 0 0.094" rpy="0 0 0"/>
      <geometry><box size="0.078 0.102 0.092"/></geometry>
      <material name="hsr_black"><color rgba="0.12 0.12 0.12 1"/></material>
    </visual>
    <collision name="wrist_roll">
      <origin xyz="-0.008 0 0.094" rpy="0 0 0"/>
      <geometry><box size="0.078 0.102 0.092"/></geometry>
    </collision>
  </link>
  <!-- Tool frame: the palm centre, z pointing out between the fingers. -->
  <joint name="hand_palm_joint" type="fixed">
    <parent link="wrist_roll_link"/>
    <child link="hand_palm_link"/>
    <origin xyz="0.012 0 0.1405" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="hand_palm_link">
    <inertial>
      <origin xyz="0 0 -0.024" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0001476" ixy="0" ixz="0" iyy="0.00009" iyz="0" izz="0.0001224"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.024" rpy="0 0 0"/>
      <geometry><box size="0.036 0.06 0.048"/></geometry>
      <material name="hsr_black"><color rgba="0.12 0.12 0.12 1"/></material>
    </visual>
    <collision name="palm">
      <origin xyz="0 0 -0.024" rpy="0 0 0"/>
      <geometry><box size="0.036 0.06 0.048"/></geometry>
    </collision>
  </link>
  <!-- Grasp frame (planning end effector): between the fingertips, 7.5 cm along the palm's z
       axis, which points out of the hand. A top-down grasp puts this frame at the object. -->
  <joint name="hand_grasp_joint" type="fixed">
    <parent link="hand_palm_link"/>
    <child link="hand_grasp_frame"/>
    <origin xyz="0 0 0.075" rpy="0 0 0"/>
  </joint>
  <link name="hand_grasp_frame"/>
  <!-- Fingers are rigid here (hand treated as one fixed body), pointing along palm +z. -->
  <joint name="hand_l_finger_joint" type="fixed">
    <parent link="hand_palm_link"/>
    <child link="hand_l_finger_link"/>
    <origin xyz="0 0.0525 0" rpy="0 0 0"/>
  </joint>
  <link name="hand_l_finger_link">
    <inertial>
      <origin xyz="0 0 0.0425" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0000635417" ixy="0" ixz="0" iyy="0.0000735417" iyz="0" izz="0.0000166667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0425" rpy="0 0 0"/>
      <geometry><box size="0.04 0.02 0.085"/></geometry>
      <material name="hsr_grey"><color rgba="0.55 0.55 0.57 1"/></material>
    </visual>
    <collision name="finger">
      <origin xyz="0 0 0.0425" rpy="0 0 0"/>
      <geometry><box size="0.04 0.02 0.085"/></geometry>
    </collision>
  </link>
  <joint name="hand_r_finger_joint" type="fixed">
    <parent link="hand_palm_link"/>
    <child link="hand_r_finger_link"/>
    <origin xyz="0 -0.0525 0" rpy="0 0 0"/>
  </joint>
  <link name="hand_r_finger_link">
    <inertial>
      <origin xyz="0 0 0.0425" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0000635417" ixy="0" ixz="0" iyy="0.0000735417" iyz="0" izz="0.0000166667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0425" rpy="0 0 0"/>
      <geometry><box size="0.04 0.02 0.085"/></geometry>
      <material name="hsr_grey"><color rgba="0.55 0.55 0.57 1"/></material>
    </visual>
    <collision name="finger">
      <origin xyz="0 0 0.0425" rpy="0 0 0"/>
      <geometry><box size="0.04 0.02 0.085"/></geometry>
    </collision>
  </link>

  <!-- Torso and head (torso follows arm_lift at half speed; head held fixed in planning) -->
  <!-- Derived joint: torso_lift = 0.5 * arm_lift. It carries only the torso shell and the head. -->
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="0 0 0.752" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.345" effort="300" velocity="0.1"/>
    <mimic joint="arm_lift_joint" multiplier="0.5" offset="0"/>
  </joint>
  <link name="torso_lift_link">
    <inertial>
      <origin xyz="-0.0385 0 -0.3165" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.0817672" ixy="0" ixz="0" iyy="0.0828585" iyz="0" izz="0.0106132"/>
    </inertial>
    <visual>
      <origin xyz="-0.0385 0 -0.3165" rpy="0 0 0"/>
      <geometry><box size="0.153 0.138 0.555"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <collision name="torso">
      <origin xyz="-0.0385 0 -0.3165" rpy="0 0 0"/>
      <geometry><box size="0.153 0.138 0.555"/></geometry>
    </collision>
  </link>
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="head_pan_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.84" upper="1.75" effort="100" velocity="1"/>
  </joint>
  <link name="head_pan_link">
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.000333333" ixy="0" ixz="0" iyy="0.000333333" iyz="0" izz="0.000533333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.04"/></geometry>
      <material name="hsr_black"><color rgba="0.12 0.12 0.12 1"/></material>
    </visual>
    <collision name="neck">
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.04"/></geometry>
    </collision>
  </link>
  <joint name="head_tilt_joint" type="revolute">
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="0.52" effort="100" velocity="1"/>
  </joint>
  <!-- Head with cameras and display, one box. -->
  <link name="head_tilt_link">
    <inertial>
      <origin xyz="-0.05 0 0.14" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0206167" ixy="0" ixz="0" iyy="0.0189687" iyz="0" izz="0.0141933"/>
    </inertial>
    <visual>
      <origin xyz="-0.05 0 0.14" rpy="0 0 0"/>
      <geometry><box size="0.194 0.218 0.276"/></geometry>
      <material name="hsr_white"><color rgba="0.92 0.92 0.92 1"/></material>
    </visual>
    <collision name="head">
      <origin xyz="-0.05 0 0.14" rpy="0 0 0"/>
      <geometry><box size="0.194 0.218 0.276"/></geometry>
    </collision>
  </link>
</robot>
