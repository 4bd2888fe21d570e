<?xml version="1.0"?>
<!-- Hand-written test tree: branches at the root and mid-tree, joint names whose
     alphabetical order differs from the file order and from the link-name order, fixed
     joints between moving ones (with masses to be merged), unaligned axes. Pinocchio
     orders q depth-first, visiting the children of a link by joint name. -->
<robot name="branching_tree">
  <link name="root"/>
  <link name="c_link"><inertial><origin xyz="0.1 0.05 0.2" rpy="0.3 -0.2 0.5"/><mass value="2"/><inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="-0.003" izz="0.05"/></inertial></link>
  <link name="b_link"><inertial><origin xyz="0.3 0 0.1"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="a_link"><inertial><origin xyz="0 0.3 0.1"/><mass value="1.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>
  <link name="deep_link"><inertial><origin xyz="0.2 0.1 0.1" rpy="1 0 0"/><mass value="0.5"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0015"/></inertial></link>
  <link name="deeper_link"><inertial><origin xyz="0.05 0 0.1"/><mass value="0.4"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="bracket"><inertial><origin xyz="0 0.1 0.1"/><mass value="0.7"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0015"/></inertial></link>
  <link name="after_bracket"><inertial><origin xyz="0.1 0.1 0"/><mass value="0.6"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.0015"/></inertial></link>
  <link name="side_link"><inertial><origin xyz="0 0 0.1"/><mass value="0.3"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="tip"/>

  <joint name="m_joint" type="revolute"><origin xyz="0.1 0 0.2" rpy="0.2 0.3 0.4"/><parent link="root"/><child link="a_link"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
  <joint name="d_joint" type="revolute"><origin xyz="0 0.4 0.2" rpy="0.2 0 0.4"/><parent link="root"/><child link="c_link"/><axis xyz="1 1 1"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
  <joint name="k_joint" type="continuous"><origin xyz="0.5 0 0"/><parent link="root"/><child link="b_link"/><axis xyz="0 1 1"/></joint>
  <joint name="z_joint" type="prismatic"><origin xyz="0.1 0.2 0.3" rpy="-0.5 0.2 1"/><parent link="c_link"/><child link="deep_link"/><axis xyz="1 2 0"/><limit lower="-0.1" upper="0.3" effort="50" velocity="0.5"/></joint>
  <joint name="a_fixed" type="fixed"><origin xyz="0.3 0.1 0" rpy="0.1 0.2 0.3"/><parent link="c_link"/><child link="bracket"/></joint>
  <joint name="b_joint" type="revolute"><origin xyz="0.3 0.1 0" rpy="0.1 0.2 0.3"/><parent link="bracket"/><child link="after_bracket"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="e_joint" type="revolute"><origin xyz="0 0 0.2" rpy="0 0.5 0"/><parent link="deep_link"/><child link="deeper_link"/><axis xyz="-1 0 0"/><limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="c_joint" type="revolute"><origin xyz="0 0.1 0.1"/><parent link="a_link"/><child link="side_link"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <joint name="tip_joint" type="fixed"><origin xyz="0 0 0.15" rpy="0.3 0 0"/><parent link="deeper_link"/><child link="tip"/></joint>
</robot>
