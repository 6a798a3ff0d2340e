<?xml version="1.0"?>
<!--
  Three-link SCARA of Majidabad and Shandiz (paper 001), eq. 48 in its
  CONSISTENT form (the printed D12 = D21 has the wrong sign, see the docs of
  tvsl_control.core.closed_form):
  - joint1, joint2: revolute about parallel vertical axes (+z, same direction);
    links 1 and 2 are uniform rods along their frames' x axes,
    m1 = 1.0 kg, l1 = 1.0 m, m2 = 0.8 kg, l2 = 0.8 m, centre of mass at l/2,
    inertia m l^2 / 12 about the centre in the transverse axes (y, z), 0 along the rod.
  - joint3: prismatic at the end of link 2 with its axis pointing down (0 0 -1):
    positive q3 moves the point mass m3 = 0.5 kg down, so with gravity along -z
    G3 = -m3 g. (l3 = 0.6 m of the paper does not enter the dynamics; it bounds the stroke.)
  g = 9.8 m/s^2 is set by the loader (tvsl_control.core.model.load_model), not here.
  Revolute joints are "revolute" with wide limits (nq = nv), q3 in [-1, 1] m.
  Effort limits: none (effort="0"): the paper's arm has no torque limit (DTSMC
  asks for 3.6e3 N m at its start), and an empty effort_limits means the URDF's.
-->
<robot name="scara_3dof">
  <link name="base_link"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="100"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <!-- m1 l1^2 / 12 = 1.0 * 1.0^2 / 12 -->
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1000" upper="1000" effort="0" velocity="100"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <!-- m2 l2^2 / 12 = 0.8 * 0.8^2 / 12 -->
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.042666666666666665" iyz="0" izz="0.042666666666666665"/>
    </inertial>
  </link>

  <joint name="joint3" type="prismatic">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.0" upper="1.0" effort="0" velocity="10"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
