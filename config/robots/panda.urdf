<?xml version="1.0"?>
<!--
  Franka Emika Panda (FR3 predecessor), written by the servoloop project from the
  manufacturer's published numbers (no other project's URDF was used).

  Kinematics: Franka Control Interface documentation, "Robot and interface
  specifications", section "Denavit-Hartenberg parameters" (Craig's modified convention):
      joint  a (m)     d (m)   alpha
      1      0         0.333   0
      2      0         0       -pi/2
      3      0         0.316   pi/2
      4      0.0825    0       pi/2
      5      -0.0825   0.384   -pi/2
      6      0         0       pi/2
      7      0.088     0       pi/2
      flange 0         0.107   0
  Craig's T = Rx(alpha) Tx(a) Rz(theta) Tz(d) is written as the joint origin
  xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0), axis z.
  Hand: same documentation, "Franka Hand": mounted on the flange turned -45 deg about z;
  the TCP (panda_hand_tcp) 0.1034 m along the hand's z; fingers slide 0..0.04 m each at up
  to 0.2 m/s along +-y, 0.0584 m above the hand frame, the second mimicking the first.
  Joint limits: same documentation, "Limits for Panda" (q_min, q_max, qdot_max):
      q1 +-2.8973, q2 +-1.7628, q3 +-2.8973, q4 [-3.0718, -0.0698], q5 +-2.8973,
      q6 [-0.0175, 3.7525], q7 +-2.8973 rad; qdot_max 2.1750 (joints 1-4), 2.6100 (5-7) rad/s.
  Acceleration (15, 7.5, 10, 12.5, 15, 20, 20 rad/s^2) is in config/robots/panda.toml.
  Effort (tau_max): 87 N m (joints 1-4), 12 N m (5-7); not used by the servo.
  Collision bodies: Franka's own coarse self-collision capsules, the ones the robot's
  firmware checks (franka_description, robots/common/franka_arm.xacro and
  end_effectors/common/franka_hand.xacro, `self_collision_geometries`: centre, direction,
  cylinder length and radius per link, safety distance 0), each written here as the
  <cylinder> of the capsule: servoloop turns a cylinder into the capsule on its axis
  with its radius, which is exactly Franka's capsule. Link 7's second capsule (the
  connector) is turned by the pi/4 of link7_sc's joint.
-->
<robot name="panda">
  <link name="panda_link0">
    <collision>
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="panda_link1">
    <collision>
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.283"/></geometry>
    </collision>
  </link>
  <link name="panda_link2">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link3">
    <collision>
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <link name="panda_link4">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="panda_link5">
    <collision>
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.14"/></geometry>
    </collision>
  </link>
  <link name="panda_link6">
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="panda_link7">
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.14"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.04242640687119285 0.04242640687119285 0.082" rpy="0 1.5707963267948966 0.7853981633974483"/>
      <geometry><cylinder radius="0.03" length="0.01"/></geometry>
    </collision>
  </link>
  <link name="panda_link8"/>
  <link name="panda_hand">
    <collision>
      <origin xyz="0 0 0.04" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.10" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.02" length="0.1"/></geometry>
    </collision>
  </link>
  <link name="panda_hand_tcp"/>
  <link name="panda_leftfinger"/>
  <link name="panda_rightfinger"/>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
  </joint>
  <joint name="panda_joint8" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <joint name="panda_hand_joint" type="fixed">
    <parent link="panda_link8"/>
    <child link="panda_hand"/>
    <origin xyz="0 0 0" rpy="0 0 -0.7853981633974483"/>
  </joint>
  <joint name="panda_hand_tcp_joint" type="fixed">
    <parent link="panda_hand"/>
    <child link="panda_hand_tcp"/>
    <origin xyz="0 0 0.1034" rpy="0 0 0"/>
  </joint>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" velocity="0.2" effort="20"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
    <origin xyz="0 0 0.0584" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" velocity="0.2" effort="20"/>
    <mimic joint="panda_finger_joint1"/>
  </joint>
</robot>
