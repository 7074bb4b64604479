<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 14 R820, written by the servoloop project from the manufacturer's
  published numbers (no other project's URDF was used).

  Kinematics: KUKA, "LBR iiwa 7 R800, LBR iiwa 14 R820 Specification" (Spez LBR iiwa,
  section "Dimensions", iiwa 14 R820): base to axis 2: 360 mm; axis 2 to axis 4: 420 mm;
  axis 4 to axis 6: 400 mm; axis 6 to the flange (media flange "Basic" not included):
  126 mm (81 mm to the A7 flange centre plane + 45 mm). All axes intersect the arm's
  centre line at zero position (no offsets), the arm stands straight up along base z.
  Written as standard DH, alpha = [-pi/2, pi/2, pi/2, -pi/2, -pi/2, pi/2, 0],
  d = [0.36, 0, 0.42, 0, 0.40, 0, 0.126] m, a = 0, each row i as the origin of joint i+1:
  xyz = (0, 0, d_i), rpy = (alpha_i, 0, 0).
  Limits: same specification, "Axis data", iiwa 14 R820: range A1 +-170, A2 +-120,
  A3 +-170, A4 +-120, A5 +-170, A6 +-120, A7 +-175 deg; speed 85, 85, 100, 75, 130, 135,
  135 deg/s. KUKA publishes no acceleration limits: the servo's default rule applies
  (see config/robots/iiwa14.toml). Effort: max torque 320, 320, 176, 176, 110, 40, 40 N m;
  not used by the servo.
-->
<robot name="iiwa14">
  <link name="iiwa_link_0"/>
  <link name="iiwa_link_1"/>
  <link name="iiwa_link_2"/>
  <link name="iiwa_link_3"/>
  <link name="iiwa_link_4"/>
  <link name="iiwa_link_5"/>
  <link name="iiwa_link_6"/>
  <link name="iiwa_link_7"/>
  <link name="iiwa_link_ee"/>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.4835298641951802" effort="320"/>
  </joint>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.36" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.4835298641951802" effort="320"/>
  </joint>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="176"/>
  </joint>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.42" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.3089969389957472" effort="176"/>
  </joint>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.2689280275926285" effort="110"/>
  </joint>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0 0.4" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.356194490192345" effort="40"/>
  </joint>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" velocity="2.356194490192345" effort="40"/>
  </joint>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.126" rpy="0 0 0"/>
  </joint>
</robot>
