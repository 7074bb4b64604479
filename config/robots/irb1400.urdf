<?xml version="1.0"?>
<!--
  ABB IRB 1400: the standard DH table of config/irb1400.toml (from
  shared/reference/irb1400.md, mm converted to m) exported to URDF by the servoloop
  project: DH row i, A_i = Rz(q + offset) Tz(d) Tx(a) Rx(alpha), is the origin of joint
  i+1: xyz = (a cos(offset), a sin(offset), d), rpy = (alpha, 0, offset); every joint
  turns about its own z. Ranges and speeds: ABB's IRB 1400 product specification, as in
  config/irb1400.toml. The servo's default robot keeps the DH table (and its closed-form
  Jacobian); this file is the same arm for URDF users and for the test that the two
  models agree.
-->
<robot name="irb1400">
  <link name="base"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="link3"/>
  <link name="link4"/>
  <link name="link5"/>
  <link name="link6"/>
  <joint name="axis1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.9198621771937625" effort="0"/>
  </joint>
  <joint name="axis2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.15 0.0 0.475" rpy="1.5707963267948966 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2217304763960306" upper="1.2217304763960306" velocity="1.9198621771937625" effort="0"/>
  </joint>
  <joint name="axis3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="3.6739403974420595e-17 0.6 0.0" rpy="0.0 0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.2217304763960306" upper="1.1344640137963142" velocity="1.9198621771937625" effort="0"/>
  </joint>
  <joint name="axis4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.12 0.0 0.0" rpy="1.5707963267948966 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6179938779914944" upper="2.6179938779914944" velocity="4.886921905584122" effort="0"/>
  </joint>
  <joint name="axis5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.0 0.0 0.72" rpy="-1.5707963267948966 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.007128639793479" upper="2.007128639793479" velocity="4.886921905584122" effort="0"/>
  </joint>
  <joint name="axis6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-5.235987755982989" upper="5.235987755982989" velocity="4.886921905584122" effort="0"/>
  </joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed">
    <parent link="link6"/>
    <child link="flange"/>
    <origin xyz="0.0 0.0 0.085" rpy="0.0 0 0.0"/>
  </joint>
</robot>
