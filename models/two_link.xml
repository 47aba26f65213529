<!--
  Planar two-link arm in the vertical x-z plane (gravity acts in the plane of motion).
  Both hinges turn about -y, so positive angles raise the links; q = 0 is the arm stretched out
  horizontally along +x. Link i is a uniform rod of length l_i and mass m_i (centre of mass at l_i/2,
  inertia m_i l_i^2 / 12 about its centre); each joint has viscous damping d_i.

      l1 = 0.5 m, m1 = 1.0 kg, d1 = 0.5 N m s/rad
      l2 = 0.4 m, m2 = 0.6 kg, d2 = 0.3 N m s/rad

  Motor ctrlranges are replaced at load time by the scenario's tau_d.
-->
<mujoco model="two_link">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>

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
    <geom name="floor" type="plane" pos="0 0 -1.0" size="3 3 0.05" rgba="0.85 0.85 0.85 1"
          contype="0" conaffinity="0"/>
    <camera name="side" pos="0.25 -2.6 0.05" xyaxes="1 0 0 0 0 1"/>
    <geom name="base" class="visual" type="cylinder" size="0.05 0.04" euler="1.5708 0 0"
          rgba="0.3 0.3 0.3 1"/>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 -1 0" damping="0.5"/>
      <inertial pos="0.25 0 0" mass="1.0" diaginertia="0.0208333333 0.0208333333 0.0208333333"/>
      <geom name="link1_visual" class="visual" type="capsule" fromto="0 0 0 0.5 0 0" size="0.025"
            rgba="0.2 0.45 0.8 1"/>
      <body name="link2" pos="0.5 0 0">
        <joint name="joint2" type="hinge" axis="0 -1 0" damping="0.3"/>
        <inertial pos="0.2 0 0" mass="0.6" diaginertia="0.008 0.008 0.008"/>
        <geom name="link2_visual" class="visual" type="capsule" fromto="0 0 0 0.4 0 0" size="0.02"
              rgba="0.85 0.45 0.2 1"/>
        <site name="tip" pos="0.4 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor1" joint="joint1" gear="1" ctrlrange="-20 20"/>
    <motor name="motor2" joint="joint2" gear="1" ctrlrange="-10 10"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0"/>
  </keyframe>
</mujoco>
