<!--
  Simulation options shared by every scene: timestep 0.001 s (stiff ball contacts
  add energy at 0.002), implicitfast integrator, elliptic friction cones, and air with the density
  and viscosity that MuJoCo's ellipsoid fluid model needs for drag and Magnus lift.
-->
<mujoco model="options">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" density="1.225"
    viscosity="1.8e-5"/>
  <visual>
    <headlight diffuse="0.5 0.5 0.5" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-25" offwidth="1280" offheight="720"/>
    <quality shadowsize="4096"/>
  </visual>
  <statistic center="0.4 0 0.9" extent="2.2"/>
</mujoco>
