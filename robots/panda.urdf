<?xml version="1.0"?>
<!--
  Franka Emika Panda, 7-DoF torque-controlled arm, written by hand from published numbers.

  Sources
  [K] Kinematics: Franka documentation, "Robot and interface specifications", table of
      Denavit-Hartenberg parameters in Craig's (modified) convention:
        joint   a (m)     d (m)   alpha (rad)
          1     0         0.333   0
          2     0         0       -pi/2
          3     0         0.316    pi/2
          4     0.0825    0        pi/2
          5    -0.0825    0.384   -pi/2
          6     0         0        pi/2
          7     0.088     0        pi/2
        flange  0         0.107   0           (theta = 0, fixed)
      A Craig row T = RotX(alpha) TransX(a) TransZ(d) RotZ(theta) is written as a URDF
      origin xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0) and a joint about
      the child's z axis; so panda_linkN below is Craig frame N.
  [L] Limits: Franka datasheet / documentation "Robot and interface specifications",
      joint space limits of the Panda:
        q_max   =  2.8973  1.7628  2.8973 -0.0698  2.8973  3.7525  2.8973  rad
        q_min   = -2.8973 -1.7628 -2.8973 -3.0718 -2.8973 -0.0175 -2.8973  rad
        dq_max  =  2.1750  2.1750  2.1750  2.1750  2.6100  2.6100  2.6100  rad/s
        tau_max =  87      87      87      87      12      12      12      N m
  [G] Dynamics: C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca, "Dynamic
      Identification of the Franka Emika Panda Robot With Retrieval of Feasible Parameters
      Using Penalty-Based Optimization", IEEE RA-L 4(4), 2019: identified masses, centres
      of mass (in Craig link frames) and inertia tensors (about the centre of mass, in
      link-frame axes, used as URDF <inertia>) of links 1 to 7. Each tensor was checked to
      be positive definite and to satisfy the triangle inequality.
      Uncertain/unidentifiable values: link 1 only rotates about the fixed vertical axis, so
      with a fixed base only its izz + m (cx^2 + cy^2) affects the dynamics; its ixx, iyy
      (~0.70 kg m^2, physically large) are the paper's feasible but unidentifiable values.
      panda_link0 is fixed to the world and carries no dynamics: no inertial given.
  [T] Tool: Franka hand convention: the hand is mounted on the flange (panda_link8)
      rotated by -pi/4 about z, and its tool centre point is 0.1034 m along the hand z.
      Here `ee` is that TCP: xyz = (0, 0, 0.1034), rpy = (0, 0, -pi/4) from panda_link8
      (the z offset and the z rotation commute). The hand's mass is NOT modelled (the
      ee frame and the hand visual are massless).
  [P] Point frames for obstacle avoidance (project choice), on the axes of the arm tubes:
      link3_point: middle of the upper arm, on the joint 3 axis halfway between the
        shoulder (joint 2 origin, (0, 0, -0.316) in panda_link3) and the joint 3 origin:
        (0, 0, -0.158) in panda_link3.
      link5_point: middle of the forearm, on the joint 5 axis halfway between the foot of
        that axis at the elbow ((-0.0825, 0, 0) in panda_link4 = (0, 0, -0.384) in
        panda_link5) and the wrist (joint 5 origin): (0, 0, -0.192) in panda_link5.
      (A point between two joint origins that are not on one link's axis, e.g. elbow and
      wrist, is not fixed in any single link, so such midpoints are not used.)
  Visuals are simple cylinders/spheres/boxes sized by eye to the arm's outline (no meshes).
-->
<robot name="panda">
  <material name="white"><color rgba="0.95 0.95 0.95 1"/></material>
  <material name="dark"><color rgba="0.25 0.25 0.25 1"/></material>
  <material name="red"><color rgba="0.85 0.15 0.15 1"/></material>

  <!-- Links -->
  <link name="panda_link0">
    <visual>
      <origin xyz="0 0 0.1"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link1">
    <inertial> <!-- [G] -->
      <origin xyz="3.875e-03 2.081e-03 -4.762e-02"/>
      <mass value="4.970684"/>
      <inertia ixx="7.0337e-01" ixy="-1.3900e-04" ixz="6.7720e-03"
               iyy="7.0661e-01" iyz="1.9169e-02" izz="9.1170e-03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.07"/>
      <geometry><cylinder radius="0.06" length="0.14"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.065"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link2">
    <inertial> <!-- [G] -->
      <origin xyz="-3.141e-03 -2.872e-02 3.495e-03"/>
      <mass value="0.646926"/>
      <inertia ixx="7.9620e-03" ixy="-3.9250e-03" ixz="1.0254e-02"
               iyy="2.8110e-02" iyz="7.0400e-04" izz="2.5995e-02"/>
    </inertial>
    <visual> <!-- lower upper arm, along -y of this frame -->
      <origin xyz="0 -0.08 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.16"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link3">
    <inertial> <!-- [G] -->
      <origin xyz="2.7518e-02 3.9252e-02 -6.6502e-02"/>
      <mass value="3.228604"/>
      <inertia ixx="3.7242e-02" ixy="-4.7610e-03" ixz="-1.1396e-02"
               iyy="3.6155e-02" iyz="-1.2805e-02" izz="1.0830e-02"/>
    </inertial>
    <visual> <!-- upper upper arm, along -z of this frame -->
      <origin xyz="0 0 -0.078"/>
      <geometry><cylinder radius="0.06" length="0.156"/></geometry>
      <material name="white"/>
    </visual>
    <visual> <!-- elbow offset towards joint 4 -->
      <origin xyz="0.04125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.055" length="0.0825"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link4">
    <inertial> <!-- [G] -->
      <origin xyz="-5.317e-02 1.04419e-01 2.7454e-02"/>
      <mass value="3.587895"/>
      <inertia ixx="2.5853e-02" ixy="7.7960e-03" ixz="-1.3320e-03"
               iyy="1.9552e-02" iyz="8.6410e-03" izz="2.8323e-02"/>
    </inertial>
    <visual> <!-- elbow joint -->
      <geometry><sphere radius="0.06"/></geometry>
      <material name="dark"/>
    </visual>
    <visual> <!-- elbow offset back to the forearm axis -->
      <origin xyz="-0.04125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.055" length="0.0825"/></geometry>
      <material name="white"/>
    </visual>
    <visual> <!-- lower forearm, along +y of this frame at x = -0.0825 -->
      <origin xyz="-0.0825 0.075 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.055" length="0.15"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link5">
    <inertial> <!-- [G] -->
      <origin xyz="-1.1953e-02 4.1065e-02 -3.8437e-02"/>
      <mass value="1.225946"/>
      <inertia ixx="3.5549e-02" ixy="-2.1170e-03" ixz="-4.0370e-03"
               iyy="2.9474e-02" iyz="2.2900e-04" izz="8.6270e-03"/>
    </inertial>
    <visual> <!-- upper forearm, along -z of this frame -->
      <origin xyz="0 0 -0.117"/>
      <geometry><cylinder radius="0.05" length="0.234"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link6">
    <inertial> <!-- [G] -->
      <origin xyz="6.0149e-02 -1.4117e-02 -1.0517e-02"/>
      <mass value="1.666555"/>
      <inertia ixx="1.9640e-03" ixy="1.0900e-04" ixz="-1.1580e-03"
               iyy="4.3540e-03" iyz="3.4100e-04" izz="5.4330e-03"/>
    </inertial>
    <visual> <!-- wrist joint -->
      <geometry><sphere radius="0.055"/></geometry>
      <material name="dark"/>
    </visual>
    <visual> <!-- wrist offset towards joint 7 -->
      <origin xyz="0.044 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.045" length="0.088"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <link name="panda_link7">
    <inertial> <!-- [G] -->
      <origin xyz="1.0517e-02 -4.252e-03 6.1597e-02"/>
      <mass value="7.35522e-01"/>
      <inertia ixx="1.2516e-02" ixy="-4.2800e-04" ixz="-1.1960e-03"
               iyy="1.0027e-02" iyz="-7.4100e-04" izz="4.8150e-03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <link name="panda_link8"> <!-- flange, massless -->
    <visual>
      <origin xyz="0 0 -0.004"/>
      <geometry><cylinder radius="0.04" length="0.008"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <link name="ee"> <!-- Franka hand TCP [T], massless -->
    <visual> <!-- hand body, fingers open along y -->
      <origin xyz="0 0 -0.075"/>
      <geometry><box size="0.05 0.2 0.06"/></geometry>
      <material name="white"/>
    </visual>
    <visual> <!-- finger pads -->
      <origin xyz="0 0.02 -0.02"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <visual>
      <origin xyz="0 -0.02 -0.02"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
      <material name="dark"/>
    </visual>
  </link>

  <link name="link3_point"> <!-- [P] -->
    <visual>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="red"/>
    </visual>
  </link>

  <link name="link5_point"> <!-- [P] -->
    <visual>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="red"/>
    </visual>
  </link>

  <!-- Joints: origins from [K], limits from [L] -->
  <joint name="panda_joint1" type="revolute"> <!-- a 0, d 0.333, alpha 0 -->
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.1750" effort="87"/>
  </joint>

  <joint name="panda_joint2" type="revolute"> <!-- a 0, d 0, alpha -pi/2 -->
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.1750" effort="87"/>
  </joint>

  <joint name="panda_joint3" type="revolute"> <!-- a 0, d 0.316, alpha pi/2 -->
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.1750" effort="87"/>
  </joint>

  <joint name="panda_joint4" type="revolute"> <!-- a 0.0825, d 0, alpha pi/2 -->
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.1750" effort="87"/>
  </joint>

  <joint name="panda_joint5" type="revolute"> <!-- a -0.0825, d 0.384, alpha -pi/2 -->
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.6100" effort="12"/>
  </joint>

  <joint name="panda_joint6" type="revolute"> <!-- a 0, d 0, alpha pi/2 -->
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.6100" effort="12"/>
  </joint>

  <joint name="panda_joint7" type="revolute"> <!-- a 0.088, d 0, alpha pi/2 -->
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.6100" effort="12"/>
  </joint>

  <joint name="panda_joint8" type="fixed"> <!-- flange: a 0, d 0.107, alpha 0 [K] -->
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>

  <joint name="ee_joint" type="fixed"> <!-- Franka hand TCP [T] -->
    <parent link="panda_link8"/>
    <child link="ee"/>
    <origin xyz="0 0 0.1034" rpy="0 0 -0.7853981633974483"/>
  </joint>

  <joint name="link3_point_joint" type="fixed"> <!-- [P] -->
    <parent link="panda_link3"/>
    <child link="link3_point"/>
    <origin xyz="0 0 -0.158"/>
  </joint>

  <joint name="link5_point_joint" type="fixed"> <!-- [P] -->
    <parent link="panda_link5"/>
    <child link="link5_point"/>
    <origin xyz="0 0 -0.192"/>
  </joint>
</robot>
