<?xml version="1.0"?>
<!--
  R-LGP simplified PR2.

  Kinematics (joint origins, axes, hard limits in <limit>, soft limits in <safety_controller>,
  velocities, efforts) follow the PR2. Geometry is primitives only (boxes, cylinders, spheres,
  no meshes), each sized and placed from the bounding box of the corresponding PR2 link shape
  in that link's frame; visuals repeat the collision primitives. Masses are approximate.

  Root: base_footprint (floor). Tool frame: r_gripper_tool_frame (0.18 m ahead of the palm).
  At the zero configuration the arms point straight ahead along +x and r_gripper_tool_frame
  is at (0.951, -0.188, 0.790675) in base_footprint, with identity rotation.
  The mobile base is not modelled as joints here: the planner prepends a virtual x, y, yaw base.
  The grippers are rigid (fingers fixed). The right (planning) gripper's fingers stand open at
  an 85 mm gap between them (the PR2 opens to 90 mm): the hand approaches and leaves what it
  grasps open, and closed fingers lie inside the open ones, so for collisions the open hand is
  the conservative model. The tucked left gripper stays as it was. Casters, laser and sensors
  are not modelled.
-->
<robot name="pr2">

  <!-- Base -->
  <!-- Floor frame under the base centre (root). No geometry. -->
  <link name="base_footprint"/>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.051" rpy="0 0 0"/>
  </joint>
  <!-- Mobile base: main body (casters and wheels lie inside it) and the rear spine column. -->
  <link name="base_link">
    <inertial>
      <origin xyz="-0.03565 0 0.154705" rpy="0 0 0"/>
      <mass value="116"/>
      <inertia ixx="5.9874" ixy="0" ixz="1.1922" iyy="6.85872" iyz="0" izz="8.86685"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.115" rpy="0 0 0"/>
      <geometry><box size="0.668 0.668 0.23"/></geometry>
      <material name="pr2_dark_grey"><color rgba="0.25 0.25 0.27 1"/></material>
    </visual>
    <visual>
      <origin xyz="-0.2945 0 0.443" rpy="0 0 0"/>
      <geometry><box size="0.079 0.42 0.426"/></geometry>
      <material name="pr2_dark_grey"><color rgba="0.25 0.25 0.27 1"/></material>
    </visual>
    <collision name="base_main">
      <origin xyz="0 0 0.115" rpy="0 0 0"/>
      <geometry><box size="0.668 0.668 0.23"/></geometry>
    </collision>
    <collision name="base_spine">
      <origin xyz="-0.2945 0 0.443" rpy="0 0 0"/>
      <geometry><box size="0.079 0.42 0.426"/></geometry>
    </collision>
  </link>

  <!-- Torso -->
  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="-0.05 0 0.739675" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.33" effort="10000" velocity="0.013"/>
    <safety_controller soft_lower_limit="0.0115" soft_upper_limit="0.325" k_position="100" k_velocity="10"/>
  </joint>
  <!-- Torso shell. The box also encloses the shoulder joints and reaches down into the base spine. -->
  <link name="torso_lift_link">
    <inertial>
      <origin xyz="-0.088 0 -0.096" rpy="0 0 0"/>
      <mass value="36"/>
      <inertia ixx="2.85355" ixy="0" ixz="0" iyy="2.4972" iyz="0" izz="1.31635"/>
    </inertial>
    <visual>
      <origin xyz="-0.088 0 -0.096" rpy="0 0 0"/>
      <geometry><box size="0.4 0.528 0.82"/></geometry>
      <material name="pr2_grey"><color rgba="0.6 0.6 0.62 1"/></material>
    </visual>
    <collision name="torso">
      <origin xyz="-0.088 0 -0.096" rpy="0 0 0"/>
      <geometry><box size="0.4 0.528 0.82"/></geometry>
    </collision>
  </link>

  <!-- Head (held fixed in planning) -->
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="head_pan_link"/>
    <origin xyz="-0.01707 0 0.38145" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.007" upper="3.007" effort="2.645" velocity="6"/>
    <safety_controller soft_lower_limit="-2.857" soft_upper_limit="2.857" k_position="100" k_velocity="10"/>
  </joint>
  <link name="head_pan_link">
    <inertial>
      <origin xyz="0.02 0 -0.03" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.009" ixy="0" ixz="0" iyy="0.009" iyz="0" izz="0.0144"/>
    </inertial>
    <visual>
      <origin xyz="0.02 0 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.12 0.12 0.06"/></geometry>
      <material name="pr2_dark_grey"><color rgba="0.25 0.25 0.27 1"/></material>
    </visual>
    <collision name="neck">
      <origin xyz="0.02 0 -0.03" rpy="0 0 0"/>
      <geometry><box size="0.12 0.12 0.06"/></geometry>
    </collision>
  </link>
  <joint name="head_tilt_joint" type="revolute">
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <origin xyz="0.068 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.4712" upper="1.3963" effort="18" velocity="5"/>
    <safety_controller soft_lower_limit="-0.3712" soft_upper_limit="1.2963" k_position="100" k_velocity="10"/>
  </joint>
  <link name="head_tilt_link">
    <inertial>
      <origin xyz="0.03 0 0.08" rpy="0 0 0"/>
      <mass value="4.5"/>
      <inertia ixx="0.04875" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04875"/>
    </inertial>
    <visual>
      <origin xyz="0.03 0 0.08" rpy="0 0 0"/>
      <geometry><box size="0.2 0.3 0.2"/></geometry>
      <material name="pr2_light_grey"><color rgba="0.82 0.82 0.84 1"/></material>
    </visual>
    <collision name="head">
      <origin xyz="0.03 0 0.08" rpy="0 0 0"/>
      <geometry><box size="0.2 0.3 0.2"/></geometry>
    </collision>
  </link>

  <!-- Right arm -->
  <joint name="r_shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="r_shoulder_pan_link"/>
    <origin xyz="0 -0.188 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.2854" upper="0.7146" effort="30" velocity="2.088"/>
    <safety_controller soft_lower_limit="-2.1354" soft_upper_limit="0.5646" k_position="100" k_velocity="10"/>
  </joint>
  <!-- Shoulder housing: cylinder round the pan axis, z -0.491..0.142; its front part (to x 0.229) is covered by r_shoulder_lift_link. -->
  <link name="r_shoulder_pan_link">
    <inertial>
      <origin xyz="0 0 -0.1745" rpy="0 0 0"/>
      <mass value="25.8"/>
      <inertia ixx="0.965513" ixy="0" ixz="0" iyy="0.965513" iyz="0" izz="0.208064"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1745" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.633"/></geometry>
      <material name="pr2_light_grey"><color rgba="0.82 0.82 0.84 1"/></material>
    </visual>
    <collision name="shoulder_pan">
      <origin xyz="0 0 -0.1745" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.633"/></geometry>
    </collision>
  </link>
  <joint name="r_shoulder_lift_joint" type="revolute">
    <parent link="r_shoulder_pan_link"/>
    <child link="r_shoulder_lift_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="1.3963" effort="30" velocity="2.082"/>
    <safety_controller soft_lower_limit="-0.3536" soft_upper_limit="1.2963" k_position="100" k_velocity="10"/>
  </joint>
  <link name="r_shoulder_lift_link">
    <inertial>
      <origin xyz="-0.0025 -0.0005 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.0161067" ixy="0" ixz="0" iyy="0.0214844" iyz="0" izz="0.0161067"/>
    </inertial>
    <visual>
      <origin xyz="-0.0025 -0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.153"/></geometry>
      <material name="pr2_blue"><color rgba="0.2 0.35 0.6 1"/></material>
    </visual>
    <collision name="shoulder_lift">
      <origin xyz="-0.0025 -0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.153"/></geometry>
    </collision>
  </link>
  <joint name="r_upper_arm_roll_joint" type="revolute">
    <parent link="r_shoulder_lift_link"/>
    <child link="r_upper_arm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.9" upper="0.8" effort="30" velocity="3.27"/>
    <safety_controller soft_lower_limit="-3.75" soft_upper_limit="0.65" k_position="100" k_velocity="10"/>
  </joint>
  <!-- Roll frame; the upper arm geometry is on r_upper_arm_link. -->
  <link name="r_upper_arm_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="r_upper_arm_joint" type="fixed">
    <parent link="r_upper_arm_roll_link"/>
    <child link="r_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="r_upper_arm_link">
    <inertial>
      <origin xyz="0.216 -0.0005 -0.0015" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.025985" ixy="0" ixz="0" iyy="0.157929" iyz="0" izz="0.155353"/>
    </inertial>
    <visual>
      <origin xyz="0.216 -0.0005 -0.0015" rpy="0 0 0"/>
      <geometry><box size="0.536 0.153 0.169"/></geometry>
      <material name="pr2_grey"><color rgba="0.6 0.6 0.62 1"/></material>
    </visual>
    <collision name="upper_arm">
      <origin xyz="0.216 -0.0005 -0.0015" rpy="0 0 0"/>
      <geometry><box size="0.536 0.153 0.169"/></geometry>
    </collision>
  </link>
  <joint name="r_elbow_flex_joint" type="revolute">
    <parent link="r_upper_arm_link"/>
    <child link="r_elbow_flex_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3213" upper="0" effort="30" velocity="3.3"/>
    <safety_controller soft_lower_limit="-2.1213" soft_upper_limit="-0.15" k_position="100" k_velocity="10"/>
  </joint>
  <link name="r_elbow_flex_link">
    <inertial>
      <origin xyz="0.0065 -0.0005 0" rpy="0 0 0"/>
      <mass value="1.9"/>
      <inertia ixx="0.004864" ixy="0" ixz="0" iyy="0.004864" iyz="0" izz="0.004864"/>
    </inertial>
    <visual>
      <origin xyz="0.0065 -0.0005 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="pr2_blue"><color rgba="0.2 0.35 0.6 1"/></material>
    </visual>
    <collision name="elbow">
      <origin xyz="0.0065 -0.0005 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
    </collision>
  </link>
  <joint name="r_forearm_roll_joint" type="continuous">
    <parent link="r_elbow_flex_link"/>
    <child link="r_forearm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="30" velocity="3.6"/>
  </joint>
  <!-- Roll frame; the forearm geometry is on r_forearm_link. -->
  <link name="r_forearm_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="r_forearm_joint" type="fixed">
    <parent link="r_forearm_roll_link"/>
    <child link="r_forearm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="r_forearm_link">
    <inertial>
      <origin xyz="0.226 0 0.006" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.00486" ixy="0" ixz="0" iyy="0.0178749" iyz="0" izz="0.0178749"/>
    </inertial>
    <visual>
      <origin xyz="0.226 0 0.006" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.262"/></geometry>
      <material name="pr2_grey"><color rgba="0.6 0.6 0.62 1"/></material>
    </visual>
    <collision name="forearm">
      <origin xyz="0.226 0 0.006" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.262"/></geometry>
    </collision>
  </link>
  <joint name="r_wrist_flex_joint" type="revolute">
    <parent link="r_forearm_link"/>
    <child link="r_wrist_flex_link"/>
    <origin xyz="0.321 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.18" upper="0" effort="10" velocity="3.078"/>
    <safety_controller soft_lower_limit="-2" soft_upper_limit="-0.1" k_position="100" k_velocity="10"/>
  </joint>
  <link name="r_wrist_flex_link">
    <inertial>
      <origin xyz="-0.0045 0 -0.002" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0003924" ixy="0" ixz="0" iyy="0.00051545" iyz="0" izz="0.00029945"/>
    </inertial>
    <visual>
      <origin xyz="-0.0045 0 -0.002" rpy="0 0 0"/>
      <geometry><box size="0.065 0.042 0.078"/></geometry>
      <material name="pr2_blue"><color rgba="0.2 0.35 0.6 1"/></material>
    </visual>
    <collision name="wrist_flex">
      <origin xyz="-0.0045 0 -0.002" rpy="0 0 0"/>
      <geometry><box size="0.065 0.042 0.078"/></geometry>
    </collision>
  </link>
  <joint name="r_wrist_roll_joint" type="continuous">
    <parent link="r_wrist_flex_link"/>
    <child link="r_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="3.6"/>
  </joint>
  <!-- Roll frame; the gripper geometry is on r_gripper_palm_link. -->
  <link name="r_wrist_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="r_gripper_palm_joint" type="fixed">
    <parent link="r_wrist_roll_link"/>
    <child link="r_gripper_palm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="r_gripper_palm_link">
    <inertial>
      <origin xyz="0.077 0.0005 0" rpy="0 0 0"/>
      <mass value="0.58"/>
      <inertia ixx="0.000604408" ixy="0" ixz="0" iyy="0.0005568" iyz="0" izz="0.000938488"/>
    </inertial>
    <visual>
      <origin xyz="0.077 0.0005 0" rpy="0 0 0"/>
      <geometry><box size="0.096 0.101 0.048"/></geometry>
      <material name="pr2_dark_grey"><color rgba="0.25 0.25 0.27 1"/></material>
    </visual>
    <collision name="palm">
      <origin xyz="0.077 0.0005 0" rpy="0 0 0"/>
      <geometry><box size="0.096 0.101 0.048"/></geometry>
    </collision>
  </link>
  <!-- Fingers are rigid here (gripper treated as one fixed body). -->
  <joint name="r_gripper_l_finger_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_l_finger_link"/>
    <origin xyz="0.08 0.0525 0" rpy="0 0 0"/>
  </joint>
  <link name="r_gripper_l_finger_link">
    <inertial>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <mass value="0.17"/>
      <inertia ixx="0.0000184167" ixy="0" ixz="0" iyy="0.000184167" iyz="0" izz="0.000177083"/>
    </inertial>
    <visual>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
      <material name="pr2_black"><color rgba="0.08 0.08 0.08 1"/></material>
    </visual>
    <collision name="finger">
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
    </collision>
  </link>
  <joint name="r_gripper_r_finger_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_r_finger_link"/>
    <origin xyz="0.08 -0.0525 0" rpy="0 0 0"/>
  </joint>
  <link name="r_gripper_r_finger_link">
    <inertial>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <mass value="0.17"/>
      <inertia ixx="0.0000184167" ixy="0" ixz="0" iyy="0.000184167" iyz="0" izz="0.000177083"/>
    </inertial>
    <visual>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
      <material name="pr2_black"><color rgba="0.08 0.08 0.08 1"/></material>
    </visual>
    <collision name="finger">
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
    </collision>
  </link>
  <joint name="r_gripper_tool_joint" type="fixed">
    <parent link="r_gripper_palm_link"/>
    <child link="r_gripper_tool_frame"/>
    <origin xyz="0.18 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Tool point between the fingertips. No geometry. -->
  <link name="r_gripper_tool_frame"/>

  <!-- Left arm -->
  <joint name="l_shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="l_shoulder_pan_link"/>
    <origin xyz="0 0.188 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7146" upper="2.2854" effort="30" velocity="2.088"/>
    <safety_controller soft_lower_limit="-0.5646" soft_upper_limit="2.1354" k_position="100" k_velocity="10"/>
  </joint>
  <!-- Shoulder housing: cylinder round the pan axis, z -0.491..0.142; its front part (to x 0.229) is covered by l_shoulder_lift_link. -->
  <link name="l_shoulder_pan_link">
    <inertial>
      <origin xyz="0 0 -0.1745" rpy="0 0 0"/>
      <mass value="25.8"/>
      <inertia ixx="0.965513" ixy="0" ixz="0" iyy="0.965513" iyz="0" izz="0.208064"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.1745" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.633"/></geometry>
      <material name="pr2_grey"><color rgba="0.6 0.6 0.62 1"/></material>
    </visual>
    <collision name="shoulder_pan">
      <origin xyz="0 0 -0.1745" rpy="0 0 0"/>
      <geometry><cylinder radius="0.127" length="0.633"/></geometry>
    </collision>
  </link>
  <joint name="l_shoulder_lift_joint" type="revolute">
    <parent link="l_shoulder_pan_link"/>
    <child link="l_shoulder_lift_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5236" upper="1.3963" effort="30" velocity="2.082"/>
    <safety_controller soft_lower_limit="-0.3536" soft_upper_limit="1.2963" k_position="100" k_velocity="10"/>
  </joint>
  <link name="l_shoulder_lift_link">
    <inertial>
      <origin xyz="-0.0025 0.0005 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.0161067" ixy="0" ixz="0" iyy="0.0214844" iyz="0" izz="0.0161067"/>
    </inertial>
    <visual>
      <origin xyz="-0.0025 0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.153"/></geometry>
      <material name="pr2_red"><color rgba="0.7 0.15 0.12 1"/></material>
    </visual>
    <collision name="shoulder_lift">
      <origin xyz="-0.0025 0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.125" length="0.153"/></geometry>
    </collision>
  </link>
  <joint name="l_upper_arm_roll_joint" type="revolute">
    <parent link="l_shoulder_lift_link"/>
    <child link="l_upper_arm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.8" upper="3.9" effort="30" velocity="3.27"/>
    <safety_controller soft_lower_limit="-0.65" soft_upper_limit="3.75" k_position="100" k_velocity="10"/>
  </joint>
  <!-- Roll frame; the upper arm geometry is on l_upper_arm_link. -->
  <link name="l_upper_arm_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="l_upper_arm_joint" type="fixed">
    <parent link="l_upper_arm_roll_link"/>
    <child link="l_upper_arm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_upper_arm_link">
    <inertial>
      <origin xyz="0.216 0.0005 -0.0015" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.025985" ixy="0" ixz="0" iyy="0.157929" iyz="0" izz="0.155353"/>
    </inertial>
    <visual>
      <origin xyz="0.216 0.0005 -0.0015" rpy="0 0 0"/>
      <geometry><box size="0.536 0.153 0.169"/></geometry>
      <material name="pr2_light_grey"><color rgba="0.82 0.82 0.84 1"/></material>
    </visual>
    <collision name="upper_arm">
      <origin xyz="0.216 0.0005 -0.0015" rpy="0 0 0"/>
      <geometry><box size="0.536 0.153 0.169"/></geometry>
    </collision>
  </link>
  <joint name="l_elbow_flex_joint" type="revolute">
    <parent link="l_upper_arm_link"/>
    <child link="l_elbow_flex_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.3213" upper="0" effort="30" velocity="3.3"/>
    <safety_controller soft_lower_limit="-2.1213" soft_upper_limit="-0.15" k_position="100" k_velocity="10"/>
  </joint>
  <link name="l_elbow_flex_link">
    <inertial>
      <origin xyz="0.0065 0.0005 0" rpy="0 0 0"/>
      <mass value="1.9"/>
      <inertia ixx="0.004864" ixy="0" ixz="0" iyy="0.004864" iyz="0" izz="0.004864"/>
    </inertial>
    <visual>
      <origin xyz="0.0065 0.0005 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="pr2_red"><color rgba="0.7 0.15 0.12 1"/></material>
    </visual>
    <collision name="elbow">
      <origin xyz="0.0065 0.0005 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
    </collision>
  </link>
  <joint name="l_forearm_roll_joint" type="continuous">
    <parent link="l_elbow_flex_link"/>
    <child link="l_forearm_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="30" velocity="3.6"/>
  </joint>
  <!-- Roll frame; the forearm geometry is on l_forearm_link. -->
  <link name="l_forearm_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="l_forearm_joint" type="fixed">
    <parent link="l_forearm_roll_link"/>
    <child link="l_forearm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_forearm_link">
    <inertial>
      <origin xyz="0.226 0 0.006" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.00486" ixy="0" ixz="0" iyy="0.0178749" iyz="0" izz="0.0178749"/>
    </inertial>
    <visual>
      <origin xyz="0.226 0 0.006" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.262"/></geometry>
      <material name="pr2_light_grey"><color rgba="0.82 0.82 0.84 1"/></material>
    </visual>
    <collision name="forearm">
      <origin xyz="0.226 0 0.006" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.262"/></geometry>
    </collision>
  </link>
  <joint name="l_wrist_flex_joint" type="revolute">
    <parent link="l_forearm_link"/>
    <child link="l_wrist_flex_link"/>
    <origin xyz="0.321 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.18" upper="0" effort="10" velocity="3.078"/>
    <safety_controller soft_lower_limit="-2" soft_upper_limit="-0.1" k_position="100" k_velocity="10"/>
  </joint>
  <link name="l_wrist_flex_link">
    <inertial>
      <origin xyz="-0.0045 0 -0.002" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0003924" ixy="0" ixz="0" iyy="0.00051545" iyz="0" izz="0.00029945"/>
    </inertial>
    <visual>
      <origin xyz="-0.0045 0 -0.002" rpy="0 0 0"/>
      <geometry><box size="0.065 0.042 0.078"/></geometry>
      <material name="pr2_red"><color rgba="0.7 0.15 0.12 1"/></material>
    </visual>
    <collision name="wrist_flex">
      <origin xyz="-0.0045 0 -0.002" rpy="0 0 0"/>
      <geometry><box size="0.065 0.042 0.078"/></geometry>
    </collision>
  </link>
  <joint name="l_wrist_roll_joint" type="continuous">
    <parent link="l_wrist_flex_link"/>
    <child link="l_wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="3.6"/>
  </joint>
  <!-- Roll frame; the gripper geometry is on l_gripper_palm_link. -->
  <link name="l_wrist_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="l_gripper_palm_joint" type="fixed">
    <parent link="l_wrist_roll_link"/>
    <child link="l_gripper_palm_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="l_gripper_palm_link">
    <inertial>
      <origin xyz="0.077 -0.0005 0" rpy="0 0 0"/>
      <mass value="0.58"/>
      <inertia ixx="0.000604408" ixy="0" ixz="0" iyy="0.0005568" iyz="0" izz="0.000938488"/>
    </inertial>
    <visual>
      <origin xyz="0.077 -0.0005 0" rpy="0 0 0"/>
      <geometry><box size="0.096 0.101 0.048"/></geometry>
      <material name="pr2_dark_grey"><color rgba="0.25 0.25 0.27 1"/></material>
    </visual>
    <collision name="palm">
      <origin xyz="0.077 -0.0005 0" rpy="0 0 0"/>
      <geometry><box size="0.096 0.101 0.048"/></geometry>
    </collision>
  </link>
  <!-- Fingers are rigid here (gripper treated as one fixed body). -->
  <joint name="l_gripper_l_finger_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_l_finger_link"/>
    <origin xyz="0.08 0.03 0" rpy="0 0 0"/>
  </joint>
  <link name="l_gripper_l_finger_link">
    <inertial>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <mass value="0.17"/>
      <inertia ixx="0.0000184167" ixy="0" ixz="0" iyy="0.000184167" iyz="0" izz="0.000177083"/>
    </inertial>
    <visual>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
      <material name="pr2_black"><color rgba="0.08 0.08 0.08 1"/></material>
    </visual>
    <collision name="finger">
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
    </collision>
  </link>
  <joint name="l_gripper_r_finger_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_r_finger_link"/>
    <origin xyz="0.08 -0.03 0" rpy="0 0 0"/>
  </joint>
  <link name="l_gripper_r_finger_link">
    <inertial>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <mass value="0.17"/>
      <inertia ixx="0.0000184167" ixy="0" ixz="0" iyy="0.000184167" iyz="0" izz="0.000177083"/>
    </inertial>
    <visual>
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
      <material name="pr2_black"><color rgba="0.08 0.08 0.08 1"/></material>
    </visual>
    <collision name="finger">
      <origin xyz="0.055 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.02 0.03"/></geometry>
    </collision>
  </link>
  <joint name="l_gripper_tool_joint" type="fixed">
    <parent link="l_gripper_palm_link"/>
    <child link="l_gripper_tool_frame"/>
    <origin xyz="0.18 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Tool point between the fingertips. No geometry. -->
  <link name="l_gripper_tool_frame"/>
</robot>
