<?xml version="1.0"?>
<!--
  COMAU Smart Six, the arm of Section IV of "A Dual Quaternion Linear-Quadratic Optimal
  Controller for Trajectory Tracking", as modelled by DQ Robotics (modified / Craig DH):

    theta offset: 0      -pi/2   pi/2   0        0      0       | tool: pi
    d:           -0.45    0      0     -0.64707  0     -0.095   | 0
    a:            0       0.150  0.590  0.13     0      0       | 0
    alpha:        pi      pi/2   pi    -pi/2    -pi/2   pi/2    | pi

  Link transform Rx(alpha) Tx(a) Rz(theta + q) Tz(d); the 7th column is the fixed tool
  transform Rx(pi) Rz(pi). The joint origins below are those transforms with every joint
  rotating about its own z axis (see shared/notes/reading-the-paper.md for the derivation and
  the check: at q = [0, 0, -pi/2, 0, pi/2, 0] the tool is at (0.79707, 0, 1.075) with rotation
  diag(-1, 1, -1)).

  Joint zero here is the DH zero, not the manufacturer's controller zero, so the manufacturer's
  axis ranges cannot be transcribed without the (unpublished) offset between the two; the
  position limits are therefore one full turn either way (no constraint beyond the cabling of
  a real arm). Velocity limits are the axis speeds of the COMAU Smart SiX 6-1.4 data sheet
  as we recall them (140, 160, 170, 450, 375, 550 deg/s, converted to rad/s); they could not be
  checked against the data sheet when this file was written: verify before relying on them.

  Visual geometry is schematic: cylinders for the motors (along each joint axis) and for the
  link offsets, enough to recognise the arm in meshcat. No <inertial>: the paper gives no masses
  or inertias and none are invented here, so the dynamic plant refuses this arm (kinematics only).
-->
<robot name="comau_smart_six">
  <material name="base"><color rgba="0.25 0.25 0.25 1"/></material>
  <material name="link"><color rgba="0.85 0.45 0.1 1"/></material>
  <material name="joint"><color rgba="0.2 0.2 0.2 1"/></material>
  <material name="tool"><color rgba="0.1 0.5 0.9 1"/></material>
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><cylinder length="0.4" radius="0.12"/></geometry>
      <material name="base"/>
    </visual>
  </link>
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.16" radius="0.09"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0.075 0.0 0.0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder length="0.15" radius="0.06"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.16" radius="0.09"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0.295 0.0 0.0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder length="0.59" radius="0.06"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="link_3">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.16" radius="0.09"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0.065 0.0 0.0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder length="0.13" radius="0.06"/></geometry>
      <material name="link"/>
    </visual>
    <visual>
      <origin xyz="0.13 -0.323535 0.0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder length="0.64707" radius="0.06"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="link_4">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.1" radius="0.06"/></geometry>
      <material name="joint"/>
    </visual>
  </link>
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.1" radius="0.06"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0.0 0.0475 0.0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder length="0.095" radius="0.04"/></geometry>
      <material name="link"/>
    </visual>
  </link>
  <link name="link_6">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder length="0.1" radius="0.06"/></geometry>
      <material name="joint"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder length="0.03" radius="0.05"/></geometry>
      <material name="tool"/>
    </visual>
  </link>
  <link name="tool">
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.02 0.02 0.06"/></geometry>
      <material name="tool"/>
    </visual>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.45" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="2.443460952792" effort="1000"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.15 0 0" rpy="0 1.5707963267948966 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="2.792526803191" effort="1000"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0.59 0 0" rpy="3.141592653589793 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="2.96705972839" effort="1000"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.13 -0.64707 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="7.853981633974" effort="1000"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="6.544984694979" effort="1000"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0.095 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="9.599310885969" effort="1000"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool"/>
    <!-- Rx(pi) Rz(pi) = Ry(-pi): written as pitch -pi (not pi) so that its half-angle
         quaternion is -j, the sign DQ Robotics' DH product gives (see robot.py) -->
    <origin xyz="0 0 0" rpy="0 -3.141592653589793 0"/>
  </joint>
</robot>
