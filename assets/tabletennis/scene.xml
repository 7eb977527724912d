<!--
  The table-tennis scene: table, net, floor, the ball and the 7-DoF arm with its paddle.

  Parts: options.xml (timestep, integrator, air), table.xml, ball.xml, arm.xml (the robot, owned
  with tabletennis/physics/arm.py), ball_table_contacts.xml and ball_paddle_contacts.xml
  (calibrated ball contacts and their sensors), ball_robot_contacts.xml (the ball against the
  rest of the robot).
  This file adds the sensors for arm collisions and ball-robot contacts and the keyframe.

  Sensors (sensordata, read by name in tabletennis/physics/outcomes.py): ball_own, ball_opponent,
  ball_net, ball_floor, ball_pos, clock, ball_paddle (count and normal), paddle_axis,
  ball_paddle_distance, arm_table, arm_net, ball_robot (the ball's contacts with the whole robot,
  the blade's included).
  The keyframe "home": the arm at tabletennis.arm.HOME_QPOS at rest (ctrl holds it), the ball at
  rest on the opponent's half.
-->
<mujoco model="tabletennis">
  <include file="options.xml"/>
  <include file="table.xml"/>
  <include file="arm.xml"/>
  <include file="ball.xml"/>
  <include file="ball_table_contacts.xml"/>
  <include file="ball_paddle_contacts.xml"/>
  <include file="ball_robot_contacts.xml"/>

  <sensor>
    <contact name="arm_table" subtree1="link1" body2="table" data="found"/>
    <contact name="arm_net" subtree1="link1" geom2="net" data="found"/>
    <contact name="ball_robot" geom1="ball" subtree2="arm_base" data="found"/>
  </sensor>

  <keyframe>
    <key name="home"
      qpos="0 -1.0 0 2.0 0 0.57 0  -0.7 0.3 0.78 1 0 0 0"
      ctrl="0 -1.0 0 2.0 0 0.57 0"/>
  </keyframe>
</mujoco>
