<?xml version="1.0"?>
<!-- Test data (issue 15): an ABB IRB 5400-style chain — six axes and a twin joint5b that
     mimics joint5 (multiplier -1, and an offset), as in ABB's IRB 5400 description where the
     wrist's second bend follows joint5 backwards. Geometry made up for the test, with rpy
     origins and a general axis so that no term vanishes. The twin's <limit> is ignored
     (a mimic joint follows its master); the test also reads the file with the <mimic>
     removed, as a 7-joint chain, for the column-summing reference. -->
<robot name="irb5400_style">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_5b"/>
  <link name="link_6"/>
  <link name="tool0"/>
  <joint name="joint1" type="revolute">
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <parent link="base_link"/> <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="0" velocity="2"/>
  </joint>
  <joint name="joint2" type="revolute">
    <origin xyz="0.25 0.02 0.3" rpy="0.02 0 0.01"/>
    <parent link="link_1"/> <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="0" velocity="2"/>
  </joint>
  <joint name="joint3" type="revolute">
    <origin xyz="0 0 1.2" rpy="0 0 0"/>
    <parent link="link_2"/> <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="0" velocity="2"/>
  </joint>
  <joint name="joint4" type="revolute">
    <origin xyz="0.4 0 0.2" rpy="0 0.1 0"/>
    <parent link="link_3"/> <child link="link_4"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="0" velocity="3"/>
  </joint>
  <joint name="joint5" type="revolute">
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <parent link="link_4"/> <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="0" velocity="3"/>
  </joint>
  <joint name="joint5b" type="revolute">
    <origin xyz="0.12 0.01 0.03" rpy="0 0 0.05"/>
    <parent link="link_5"/> <child link="link_5b"/>
    <axis xyz="0.1 0.99 0.05"/>
    <limit lower="-2" upper="2" effort="0" velocity="3"/>
    <mimic joint="joint5" multiplier="-1" offset="0.15"/>
  </joint>
  <joint name="joint6" type="revolute">
    <origin xyz="0.1 0 -0.02" rpy="0.3 0 0"/>
    <parent link="link_5b"/> <child link="link_6"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="0" velocity="4"/>
  </joint>
  <joint name="link_6-tool0" type="fixed">
    <origin xyz="0.05 0 0" rpy="0 1.5707963267948966 0"/>
    <parent link="link_6"/> <child link="tool0"/>
  </joint>
</robot>
