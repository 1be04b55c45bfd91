<?xml version="1.0"?>
<!-- KUKA KR 30-3, kinematic chain only (no meshes, no inertias).
     Geometry from the public parameter sets that agree with the KUKA data sheet:
     ARTE robots/KUKA/KR30_3/parameters.m and robsynth-serroblib S6RRRRRR10 ("KR 30-3").
     ROS-Industrial conventions: all rpy 0 at zero joints, arm stretched along +x;
     axis signs follow the KUKA controller's A1..A6 (A1 and A4, A6 about negative axes).
     Limits in rad (data sheet degrees), velocities in rad/s (data sheet deg/s).
     Accelerations (rad/s²): KUKA publishes no axis accelerations. Assumed: each axis reaches
     its data-sheet speed in 0.4 s, a_max = v_max / 0.4 s (a KR C4 ramps an axis to full speed
     in roughly 0.3-0.5 s at 100 % override; 0.4 s is the middle). Used by the kr30-3 preset;
     kr30-3-transport (the paper's model) drops them. docs/robots.md says the same. -->
<robot name="kuka_kr30_3">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="flange"/>
  <link name="tool0"/>
  <!-- A1: -185..185 deg, 140 deg/s, 350 deg/s² (assumed: 0.4 s to full speed) -->
  <joint name="a1" type="revolute">
    <origin xyz="0 0 0.815" rpy="0 0 0"/>
    <parent link="base_link"/> <child link="link_1"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" effort="0" velocity="2.443460952792061" acceleration="6.1086523819801535"/>
  </joint>
  <!-- A2: -135..35 deg, 126 deg/s, 315 deg/s² (assumed: 0.4 s to full speed) -->
  <joint name="a2" type="revolute">
    <origin xyz="0.350 0 0" rpy="0 0 0"/>
    <parent link="link_1"/> <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.356194490192345" upper="0.6108652381980153" effort="0" velocity="2.199114857512855" acceleration="5.497787143782138"/>
  </joint>
  <!-- A3: -120..158 deg, 140 deg/s, 350 deg/s² (assumed: 0.4 s to full speed) -->
  <joint name="a3" type="revolute">
    <origin xyz="0.850 0 0" rpy="0 0 0"/>
    <parent link="link_2"/> <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.7576202181510405" effort="0" velocity="2.443460952792061" acceleration="6.1086523819801535"/>
  </joint>
  <!-- A4: -350..350 deg, 260 deg/s, 650 deg/s² (assumed: 0.4 s to full speed) -->
  <joint name="a4" type="revolute">
    <origin xyz="0 0 0.145" rpy="0 0 0"/>
    <parent link="link_3"/> <child link="link_4"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="4.537856055185257" acceleration="11.344640137963141"/>
  </joint>
  <!-- A5: -119..119 deg, 245 deg/s, 612.5 deg/s² (assumed: 0.4 s to full speed) -->
  <joint name="a5" type="revolute">
    <origin xyz="0.820 0 0" rpy="0 0 0"/>
    <parent link="link_4"/> <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.076941809873252" upper="2.076941809873252" effort="0" velocity="4.276056667386108" acceleration="10.690141668465268"/>
  </joint>
  <!-- A6: -350..350 deg, 322 deg/s, 805 deg/s² (assumed: 0.4 s to full speed) -->
  <joint name="a6" type="revolute">
    <origin xyz="0.170 0 0" rpy="0 0 0"/>
    <parent link="link_5"/> <child link="link_6"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="5.619960191421741" acceleration="14.049900478554353"/>
  </joint>
  <joint name="link_6-flange" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_6"/> <child link="flange"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
    <parent link="flange"/> <child link="tool0"/>
  </joint>
</robot>
