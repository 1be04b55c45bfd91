<?xml version="1.0"?>
<!-- Test data (issue 15): the KR 30-3 chain of robots/kr30-3.urdf on a mobile base — a
     floating joint world -> base_link with a non-trivial origin — plus a camera frame on the
     wrist (a sensor leaf the default tip rule must skip). Loaded with base = base_link it must
     match the kr30-3 preset; without, the floating joint is held at its origin. -->
<robot name="kr30_3_on_mobile_base">
  <link name="world"/>
  <joint name="world-base" type="floating">
    <origin xyz="1.5 -0.4 0.25" rpy="0.1 -0.05 0.7"/>
    <parent link="world"/> <child link="base_link"/>
  </joint>
  <link name="odom_marker"/>
  <joint name="world-odom" type="planar">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="world"/> <child link="odom_marker"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="flange"/>
  <link name="tool0"/>
  <!-- A1: -185..185 deg, 140 deg/s -->
  <joint name="a1" type="revolute">
    <origin xyz="0 0 0.815" rpy="0 0 0"/>
    <parent link="base_link"/> <child link="link_1"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" effort="0" velocity="2.443460952792061"/>
  </joint>
  <!-- A2: -135..35 deg, 126 deg/s -->
  <joint name="a2" type="revolute">
    <origin xyz="0.350 0 0" rpy="0 0 0"/>
    <parent link="link_1"/> <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.356194490192345" upper="0.6108652381980153" effort="0" velocity="2.199114857512855"/>
  </joint>
  <!-- A3: -120..158 deg, 140 deg/s -->
  <joint name="a3" type="revolute">
    <origin xyz="0.850 0 0" rpy="0 0 0"/>
    <parent link="link_2"/> <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.7576202181510405" effort="0" velocity="2.443460952792061"/>
  </joint>
  <!-- A4: -350..350 deg, 260 deg/s -->
  <joint name="a4" type="revolute">
    <origin xyz="0 0 0.145" rpy="0 0 0"/>
    <parent link="link_3"/> <child link="link_4"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="4.537856055185257"/>
  </joint>
  <!-- A5: -119..119 deg, 245 deg/s -->
  <joint name="a5" type="revolute">
    <origin xyz="0.820 0 0" rpy="0 0 0"/>
    <parent link="link_4"/> <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.076941809873252" upper="2.076941809873252" effort="0" velocity="4.276056667386108"/>
  </joint>
  <!-- A6: -350..350 deg, 322 deg/s -->
  <joint name="a6" type="revolute">
    <origin xyz="0.170 0 0" rpy="0 0 0"/>
    <parent link="link_5"/> <child link="link_6"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="5.619960191421741"/>
  </joint>
  <joint name="link_6-flange" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_6"/> <child link="flange"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
    <parent link="flange"/> <child link="tool0"/>
  </joint>
  <link name="wrist_camera_link"/>
  <link name="wrist_camera_depth_optical_frame"/>
  <joint name="link_5-camera" type="fixed">
    <origin xyz="0.05 0.1 0.08" rpy="0 0 0"/>
    <parent link="link_5"/> <child link="wrist_camera_link"/>
  </joint>
  <joint name="a7_camera_pan" type="revolute">
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <parent link="wrist_camera_link"/> <child link="wrist_camera_depth_optical_frame"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="0" velocity="1"/>
  </joint>
</robot>
