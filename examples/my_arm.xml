<!-- A user's own two-joint arm, MJCF, in the arm conventions blf-mujoco checks: hinge joints,
     one <motor> per joint (gear 1, in joint order), every element named (docs/extending.md). Its
     joint ranges and motor ranges are its limits (`blf-mujoco init examples/my_arm.xml`). -->
<mujoco model="my_arm">
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <worldbody>
    <light name="key" pos="0 -1.5 2.5" dir="0 0.5 -1"/>
    <camera name="side" pos="0 -2.2 0.6" xyaxes="1 0 0 0 0.3 1"/>
    <body name="upper" pos="0 0 0.5">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.2" limited="true" range="-1.6 1.6"/>
      <inertial pos="0.2 0 0" mass="1.5" diaginertia="0.003 0.02 0.02"/>
      <geom name="upper_geom" type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" contype="0" conaffinity="0"/>
      <body name="fore" pos="0.4 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.1" limited="true" range="-2.0 2.0"/>
        <inertial pos="0.15 0 0" mass="0.8" diaginertia="0.001 0.006 0.006"/>
        <geom name="fore_geom" type="capsule" fromto="0 0 0 0.3 0 0" size="0.025" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor name="elbow_motor" joint="elbow" gear="1" ctrllimited="true" ctrlrange="-8 8"/>
  </actuator>
  <keyframe><key name="home" qpos="0 0"/></keyframe>
</mujoco>
