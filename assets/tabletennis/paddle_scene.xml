<!--
  Test scene: a free-floating paddle instead of the arm, for the ball-paddle calibration and the
  physical outcome tests. A geom on a mocap body is immovable for contacts (the contact cannot
  push it and does not see its velocity), so the paddle is driven through joints: three slides
  (px, py, pz, world axes) and three hinges (yaw about z, then pitch about y, then roll about x),
  each with a stiff position servo; gravity compensated; 1 kg, about the effective mass of a
  hand-held bat at the hit. The blade (paddle_blade) and site paddle_center are as on the arm:
  the site's z axis is the blade normal. Controls: the 6 joint targets (px py pz yaw pitch roll).
  Sensors: those of scene.xml, with arm_table/arm_net/ball_robot for the paddle (whose only
  geom is the blade: its rim touches are ROBOT_TOUCH, from the ball_paddle normal).
-->
<mujoco model="tabletennis_paddle">
  <include file="options.xml"/>
  <include file="table.xml"/>
  <include file="ball.xml"/>

  <default>
    <default class="free_paddle">
      <joint damping="0" armature="0.01" limited="false"/>
      <geom contype="2" conaffinity="0" density="0"/>
      <position kp="20000" kv="300" forcelimited="false"/>
      <default class="free_paddle_rot">
        <position kp="400" kv="8"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="paddle_mount" pos="0 0 0" childclass="free_paddle" gravcomp="1">
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.005 0.005 0.005"/>
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="py" type="slide" axis="0 1 0"/>
      <joint name="pz" type="slide" axis="0 0 1"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <body name="paddle_pitch" gravcomp="1">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-5 1e-5 1e-5"/>
        <joint name="pitch" type="hinge" axis="0 1 0"/>
        <body name="paddle" gravcomp="1">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-5 1e-5 1e-5"/>
          <joint name="roll" type="hinge" axis="1 0 0"/>
          <geom name="paddle_blade" type="cylinder" size="0.075 0.005" rgba="0.8 0.1 0.1 1"/>
          <site name="paddle_center" pos="0 0 0" size="0.01" group="4"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="px" joint="px" class="free_paddle"/>
    <position name="py" joint="py" class="free_paddle"/>
    <position name="pz" joint="pz" class="free_paddle"/>
    <position name="yaw" joint="yaw" class="free_paddle_rot"/>
    <position name="pitch" joint="pitch" class="free_paddle_rot"/>
    <position name="roll" joint="roll" class="free_paddle_rot"/>
  </actuator>

  <include file="ball_table_contacts.xml"/>
  <include file="ball_paddle_contacts.xml"/>

  <sensor>
    <contact name="arm_table" subtree1="paddle_mount" body2="table" data="found"/>
    <contact name="arm_net" subtree1="paddle_mount" geom2="net" data="found"/>
    <contact name="ball_robot" geom1="ball" subtree2="paddle_mount" data="found"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="-0.7 0.3 0.78 1 0 0 0  2.3 0 1.0 0 0 0" ctrl="2.3 0 1.0 0 0 0"/>
  </keyframe>
</mujoco>
