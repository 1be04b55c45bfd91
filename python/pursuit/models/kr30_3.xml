<!-- KUKA KR 30-3 for MuJoCo: the plant of docs/physics.md.

     Kinematics: exactly pursuit's crates/pursuit-core/robots/kr30-3.urdf (shared/paper/KR30-3.md:
     ARTE / robsynth-serroblib, agreeing with the KUKA data sheet): all frames aligned with the
     base at zero joints, the arm stretched along +x; A1, A4, A6 about negative axes (the KUKA
     controller's signs). Sites "flange" (the kr30-3-transport tool point) and "tool0" (the
     flange turned by pitch +90 deg, the kr30-3 tool point).

     ASSUMED (no public inertial data for the KR 30-3): masses summing to ~450 kg moving
     (data sheet: 665 kg with the fixed base), centres of mass and inertias of solid boxes and
     cylinders of the links' rough size, a 15 kg tool at the flange; reflected motor inertias
     (armature, gear ratio ~ 100-150) and viscous joint friction (damping) of an industrial
     drive train. Drives: MuJoCo position servos with velocity feedback (kp, kv) tuned for
     T ~ 0.03 s, zeta ~ 0.6 at the paper's start configuration (kp = I/T^2, kv = 2 zeta I/T
     - damping, I = M_ii + armature there), torque limits (forcerange) from the data sheet's
     payload class; gravity on, compensated through the actuators (gravcomp routed to the
     actuators, so it counts against the torque limit), as the gravity model of an industrial
     controller does. Collisions off: the study is about the drives, not contacts. -->
<mujoco model="kuka_kr30_3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.95 0.45 0.05 1"/>
    <joint limited="true"/>
  </default>
  <worldbody>
    <geom name="base" type="cylinder" size="0.25 0.2" pos="0 0 0.2" rgba="0.2 0.2 0.2 1"/>
    <body name="link_1" pos="0 0 0.815" gravcomp="1">
      <!-- carousel with the A1/A2 motors: 160 kg -->
      <inertial pos="0.08 0 -0.25" mass="160" diaginertia="9 10 8"/>
      <joint name="a1" axis="0 0 -1" range="-3.2288591161895095 3.2288591161895095" armature="25" damping="80" actuatorgravcomp="true"/>
      <geom type="cylinder" size="0.22 0.2" pos="0.05 0 -0.25"/>
      <body name="link_2" pos="0.35 0 0" gravcomp="1">
        <!-- upper arm, 0.85 m: 100 kg -->
        <inertial pos="0.42 0 0" mass="100" diaginertia="1.0 7.5 7.5"/>
        <joint name="a2" axis="0 1 0" range="-2.356194490192345 0.6108652381980153" armature="25" damping="80" actuatorgravcomp="true"/>
        <geom type="capsule" fromto="0 0 0 0.85 0 0" size="0.11"/>
        <body name="link_3" pos="0.85 0 0" gravcomp="1">
          <!-- elbow housing with the A4..A6 motors: 90 kg -->
          <inertial pos="0.08 0 0.07" mass="90" diaginertia="1.6 2.4 2.0"/>
          <joint name="a3" axis="0 1 0" range="-2.0943951023931953 2.7576202181510405" armature="15" damping="50" actuatorgravcomp="true"/>
          <geom type="box" size="0.18 0.15 0.15" pos="0.08 0 0.07"/>
          <body name="link_4" pos="0 0 0.145" gravcomp="1">
            <!-- forearm, 0.82 m: 40 kg -->
            <inertial pos="0.4 0 0" mass="40" diaginertia="0.25 2.3 2.3"/>
            <joint name="a4" axis="-1 0 0" range="-6.1086523819801535 6.1086523819801535" armature="2" damping="8" actuatorgravcomp="true"/>
            <geom type="capsule" fromto="0.1 0 0 0.82 0 0" size="0.07"/>
            <body name="link_5" pos="0.82 0 0" gravcomp="1">
              <!-- wrist: 8 kg -->
              <inertial pos="0.05 0 0" mass="8" diaginertia="0.03 0.04 0.04"/>
              <joint name="a5" axis="0 1 0" range="-2.076941809873252 2.076941809873252" armature="2" damping="8" actuatorgravcomp="true"/>
              <geom type="cylinder" size="0.06 0.06" euler="1.5707963267948966 0 0"/>
              <body name="link_6" pos="0.17 0 0" gravcomp="1">
                <!-- flange and a 15 kg tool, centre of mass 0.1 m out -->
                <inertial pos="0.1 0 0" mass="15" diaginertia="0.08 0.12 0.12"/>
                <joint name="a6" axis="-1 0 0" range="-6.1086523819801535 6.1086523819801535" armature="0.8" damping="4" actuatorgravcomp="true"/>
                <geom type="cylinder" size="0.05 0.05" pos="0.05 0 0" euler="0 1.5707963267948966 0" rgba="0.3 0.3 0.3 1"/>
                <site name="flange" pos="0 0 0"/>
                <site name="tool0" pos="0 0 0" quat="0.7071067811865476 0 0.7071067811865476 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- kp, kv for T = 0.03 s, zeta = 0.6 at the paper's start q = (-0.876, -0.718, 1.141, 0, 0, 0):
         M_ii + armature there = 364, 255, 52.5, 2.36, 3.27, 0.88 kg m^2 -->
    <position name="a1" joint="a1" kp="405000" kv="14490" forcerange="-6000 6000" ctrlrange="-3.23 3.23"/>
    <position name="a2" joint="a2" kp="283000" kv="10120" forcerange="-9000 9000" ctrlrange="-2.36 0.62"/>
    <position name="a3" joint="a3" kp="58300" kv="2050" forcerange="-5000 5000" ctrlrange="-2.10 2.76"/>
    <position name="a4" joint="a4" kp="2620" kv="86.4" forcerange="-800 800" ctrlrange="-6.11 6.11"/>
    <position name="a5" joint="a5" kp="3640" kv="123" forcerange="-800 800" ctrlrange="-2.08 2.08"/>
    <position name="a6" joint="a6" kp="980" kv="31.2" forcerange="-400 400" ctrlrange="-6.11 6.11"/>
  </actuator>
</mujoco>
