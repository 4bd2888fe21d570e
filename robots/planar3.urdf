<?xml version="1.0"?>
<!--
  3-DoF planar arm of Lee, Mansard and Park 2012 ("Intermediate Desired Value Approach for
  Continuous Transition among Multiple Tasks of Robots"), experiment A "Task transition in
  a 3 DOF planar robot", Fig. 1:
  three revolute joints about z, the arm moving in the world x-y plane.

  Link lengths l1 = l2 = l3 = 0.5 m (the paper does not list them; 0.5 m is this
  project's choice). Base at the world origin; at q = 0 the arm lies along +x.

  Each link: 1 kg solid cylinder of radius 0.02 m and length 0.5 m along the link x axis,
  centre of mass at mid-link (0.25 m). About the centre of mass:
    ixx = m r^2 / 2              = 0.0002 kg m^2     (about the rod axis)
    iyy = izz = m (3 r^2 + L^2) / 12 = 0.0209333 kg m^2
  Joint limits (project choice): +-3.14 rad, 5 rad/s, 50 N m.
  Gravity (-z) is parallel to the joint axes, so the generalized gravity is zero.

  Frames: link2_tip = end of the 2nd link (task x_2 of Lee 2012 eq. (28)),
          ee        = end of the 3rd link (task x_1, the end effector).
-->
<robot name="planar3">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
  <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
  <material name="red"><color rgba="0.8 0.1 0.1 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 -0.025"/>
      <geometry><cylinder radius="0.06" length="0.05"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <link name="link1">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0209333" iyz="0" izz="0.0209333"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.5"/></geometry>
      <material name="blue"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <link name="link2">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0209333" iyz="0" izz="0.0209333"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.5"/></geometry>
      <material name="orange"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <link name="link3">
    <inertial>
      <origin xyz="0.25 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0209333" iyz="0" izz="0.0209333"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.5"/></geometry>
      <material name="blue"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.03"/></geometry>
      <material name="grey"/>
    </visual>
  </link>

  <link name="link2_tip">
    <visual>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="orange"/>
    </visual>
  </link>

  <link name="ee">
    <visual>
      <geometry><box size="0.04 0.04 0.04"/></geometry>
      <material name="red"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" velocity="5" effort="50"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.5 0 0"/> <!-- l1 -->
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" velocity="5" effort="50"/>
  </joint>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.5 0 0"/> <!-- l2 -->
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" velocity="5" effort="50"/>
  </joint>

  <joint name="link2_tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="link2_tip"/>
    <origin xyz="0.5 0 0"/> <!-- l2 -->
  </joint>

  <joint name="ee_joint" type="fixed">
    <parent link="link3"/>
    <child link="ee"/>
    <origin xyz="0.5 0 0"/> <!-- l3 -->
  </joint>
</robot>
