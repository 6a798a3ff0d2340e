<?xml version="1.0"?>
<!--
  Two-link planar arm of Bartoszewicz and Zuk (paper 000), eq. 24:
  l1 = 0.4 m, l2 = 0.3 m, m1 = m2 = 1 kg, point masses at the link ends
  (zero rotational inertia). The links lie along their frames' x axes; the
  joints rotate about -y, so with Pinocchio's gravity along -z the arm moves in
  the vertical x-z plane, the angles are measured from the horizontal, positive
  upwards, and
    G1 = g [(m1 + m2) l1 cos q1 + m2 l2 cos(q1 + q2)],  G2 = g m2 l2 cos(q1 + q2).
  The joints are "revolute" with wide limits rather than "continuous", so that
  Pinocchio gives nq = nv = 2 (a continuous joint is a unit complex number, nq = 2).
  Effort limits: none (effort="0"): the paper's arm has no torque limit, and an
  empty effort_limits means the URDF's <limit effort>. The largest gravity torque
  is g ((m1 + m2) l1 + m2 l2) = 10.8 N m.
-->
<robot name="planar_2dof">
  <link name="base_link"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="100"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="100"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>

  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
  </joint>
</robot>
