<!--
  One-link arm of eq. (44) in Wang, Sun, Pan & Yu (ISNN 2017):

      m l^2 q'' + d q' + 0.5 m g l cos(q) = tau,   m = 1 kg, l = 1 m, g = 9.8 m/s^2, d = 1 N m s/rad

  q = 0 is the horizontal pose and positive q raises the tip (hinge axis -y, link along +x).
  The centre of mass sits at l/2 = 0.5 m, so gravity contributes 0.5 m g l cos(q); the inertia about
  the joint is m l^2 = 1 kg m^2, i.e. 0.75 kg m^2 about the centre of mass (parallel axis:
  0.75 + m (l/2)^2 = 1). Viscous friction is the joint's damping. The motor's ctrlrange is
  replaced at load time by the scenario's tau_d (constraints.tau_d); 10 N m is the paper's value.
  tests/test_models.py checks these dynamics against (44) to 1e-9.
-->
<mujoco model="one_link">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.8" integrator="Euler"/>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" density="0"/>
    </default>
  </default>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <worldbody>
    <light name="key" pos="0 -2 3" dir="0 1 -1.5"/>
    <geom name="floor" type="plane" pos="0 0 -1.3" size="3 3 0.05" rgba="0.85 0.85 0.85 1"
          contype="0" conaffinity="0"/>
    <camera name="side" pos="0.3 -3.2 0.1" xyaxes="1 0 0 0 0 1"/>
    <geom name="base" class="visual" type="cylinder" size="0.06 0.05" euler="1.5708 0 0"
          rgba="0.3 0.3 0.3 1"/>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 -1 0" damping="1"/>
      <inertial pos="0.5 0 0" mass="1" diaginertia="0.75 0.75 0.75"/>
      <geom name="link1_visual" class="visual" type="capsule" fromto="0 0 0 1 0 0" size="0.03"
            rgba="0.2 0.45 0.8 1"/>
      <site name="tip" pos="1 0 0" size="0.02"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor1" joint="joint1" gear="1" ctrlrange="-10 10"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0"/>
  </keyframe>
</mujoco>
