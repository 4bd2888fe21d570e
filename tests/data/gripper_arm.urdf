<?xml version="1.0" encoding="utf-8"?>
<!-- Hand-written test robot in the style of a manufacturer's export (numbers are made up):
     a mount and a flange as fixed joints, rpy origins, inertial origins with offsets and
     rpy, mesh visuals pointing to files that do not exist, collision/transmission/gazebo
     noise, a prismatic (telescopic) joint, a continuous wrist joint, a negative axis, and
     a two-finger gripper branch (two prismatic fingers, no mimic) plus a fixed camera with
     mass on the hand. The fingers are written right before left on purpose: the joint
     order must follow the joint names (as Pinocchio/urdfdom), not the file. -->
<robot name="gripper_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="Grey"><color rgba="0.5 0.5 0.5 1.0"/></material>
  <material name="Orange"><color rgba="1.0 0.4235 0.0392 1.0"/></material>

  <link name="world"/>
  <joint name="base_mount" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0 0 0.5236"/>
  </joint>

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="package://acme_description/meshes/visual/base_link.dae"/></geometry>
      <material name="Grey"/>
    </visual>
    <collision>
      <geometry><mesh filename="package://acme_description/meshes/collision/base_link.stl"/></geometry>
    </collision>
  </link>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0.003 -0.012 0.081" rpy="0.1 -0.2 0.3"/>
      <mass value="3.7"/>
      <inertia ixx="0.0102" ixy="0.0003" ixz="-0.0004" iyy="0.0098" iyz="0.0002" izz="0.0067"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://acme_description/meshes/visual/shoulder.dae" scale="0.001 0.001 0.001"/></geometry>
      <material name="Orange"/>
    </visual>
  </link>

  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0.21 0.004 0.12" rpy="0 1.5708 0"/>
      <mass value="8.39"/>
      <inertia ixx="0.134" ixy="0.001" ixz="0.002" iyy="0.131" iyz="-0.003" izz="0.0151"/>
    </inertial>
    <visual>
      <geometry><mesh filename="file:///opt/acme/meshes/upper_arm.stl"/></geometry>
      <material name="Grey"/>
    </visual>
  </link>

  <link name="slider_link">
    <inertial>
      <origin xyz="0.08 0 0.01" rpy="0.4 0 -0.3"/>
      <mass value="1.2"/>
      <inertia ixx="0.002" ixy="0" ixz="0.0001" iyy="0.004" iyz="0" izz="0.004"/>
    </inertial>
    <visual>
      <origin xyz="0.08 0 0" rpy="0 1.5708 0"/>
      <geometry><cylinder radius="0.04" length="0.16"/></geometry>
    </visual>
  </link>

  <link name="forearm_link">
    <inertial>
      <origin xyz="0.18 0 0.016" rpy="-0.25 0.15 0.05"/>
      <mass value="2.33"/>
      <inertia ixx="0.0312" ixy="-0.0011" ixz="0.0007" iyy="0.0309" iyz="0.0004" izz="0.0041"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://acme_description/meshes/visual/forearm.dae"/></geometry>
      <material name="Orange"/>
    </visual>
  </link>

  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0.01 0.03" rpy="0 0 0.7"/>
      <mass value="1.22"/>
      <inertia ixx="0.0026" ixy="0" ixz="0" iyy="0.0025" iyz="0.0001" izz="0.0020"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://acme_description/meshes/visual/wrist1.dae"/></geometry>
    </visual>
  </link>

  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0.002 -0.003 0.025" rpy="0.3 0.3 0.3"/>
      <mass value="0.96"/>
      <inertia ixx="0.0013" ixy="0.00002" ixz="0" iyy="0.0012" iyz="0" izz="0.0009"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://acme_description/meshes/visual/wrist2.dae"/></geometry>
    </visual>
  </link>

  <link name="flange"/>

  <link name="hand_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0.785"/>
      <mass value="0.75"/>
      <inertia ixx="0.0023" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04"/>
      <geometry><box size="0.05 0.18 0.08"/></geometry>
      <material name="Grey"/>
    </visual>
  </link>

  <link name="camera_link">
    <inertial>
      <origin xyz="0.01 0 0.005" rpy="0 0.2 0"/>
      <mass value="0.12"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.00005" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <geometry><box size="0.02 0.09 0.025"/></geometry>
      <material name="dark"><color rgba="0.1 0.1 0.1 1"/></material>
    </visual>
  </link>

  <link name="right_finger">
    <inertial>
      <origin xyz="0 -0.01 0.03"/>
      <mass value="0.015"/>
      <inertia ixx="2.4e-6" ixy="0" ixz="0" iyy="2.4e-6" iyz="0" izz="1.2e-6"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://acme_description/meshes/visual/finger.dae"/></geometry>
    </visual>
  </link>

  <link name="left_finger">
    <inertial>
      <origin xyz="0 0.01 0.03"/>
      <mass value="0.015"/>
      <inertia ixx="2.4e-6" ixy="0" ixz="0" iyy="2.4e-6" iyz="0" izz="1.2e-6"/>
    </inertial>
    <visual>
      <origin rpy="0 0 3.14159265"/>
      <geometry><mesh filename="package://acme_description/meshes/visual/finger.dae"/></geometry>
    </visual>
  </link>

  <link name="tool0"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="150.0" velocity="3.14"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.02 0.05" rpy="1.570796327 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.1416" upper="3.1416" effort="150.0" velocity="3.14"/>
    <safety_controller k_position="20" k_velocity="0" soft_lower_limit="-3.0" soft_upper_limit="3.0"/>
  </joint>

  <joint name="telescope_joint" type="prismatic">
    <parent link="upper_arm_link"/>
    <child link="slider_link"/>
    <origin xyz="0.3 0 0.12" rpy="0 0.05 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.25" effort="300.0" velocity="0.5"/>
  </joint>

  <joint name="elbow_joint" type="revolute">
    <parent link="slider_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.16 0 0" rpy="0.2 -0.1 0.4"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-2.8" upper="2.8" effort="28.0" velocity="3.14"/>
  </joint>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0.3922 0 0.1333" rpy="0 0 -1.570796327"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="28.0" velocity="3.14"/>
  </joint>

  <joint name="wrist_2_joint" type="continuous">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 0.04" rpy="1.570796327 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit effort="28.0" velocity="6.28"/>
  </joint>

  <joint name="flange_joint" type="fixed">
    <parent link="wrist_2_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.0996" rpy="0 -1.570796327 -1.570796327"/>
  </joint>

  <joint name="hand_joint" type="fixed">
    <parent link="flange"/>
    <child link="hand_link"/>
    <origin xyz="0.01 0 0" rpy="0 1.570796327 0"/>
  </joint>

  <joint name="right_finger_joint" type="prismatic">
    <parent link="hand_link"/>
    <child link="right_finger"/>
    <origin xyz="0 -0.01 0.08"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>

  <joint name="left_finger_joint" type="prismatic">
    <parent link="hand_link"/>
    <child link="left_finger"/>
    <origin xyz="0 0.01 0.08"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>

  <joint name="camera_joint" type="fixed">
    <parent link="hand_link"/>
    <child link="camera_link"/>
    <origin xyz="0.04 0 0.03" rpy="0 -0.3 0"/>
  </joint>

  <joint name="tool0_joint" type="fixed">
    <parent link="hand_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>

  <transmission name="shoulder_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_pan_joint"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="shoulder_pan_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <gazebo reference="base_link"><material>Gazebo/Grey</material></gazebo>
</robot>
