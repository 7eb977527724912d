<!--
  The ball's contacts with every part of the robot but the blade (the blade's pair, calibrated, is
  in ball_paddle_contacts.xml): the arm's collision geoms (shoulder_yaw, shoulder, upper_arm,
  elbow, forearm, wrist, hand), the paddle's handle and the static pedestal and mount (arm.xml).
  Included after arm.xml and ball.xml by scene.xml.

  A ball that touches any of these is a failure (ROBOT_TOUCH, tabletennis/physics/outcomes.py),
  so their response is not calibrated: a bounce like the table's ("-1e6 -55", restitution about
  0.9) with moderate friction, stiff enough that the ball never sinks into a link.
  The scene's sensor ball_robot counts the ball's contacts with the whole robot (subtree of
  arm_base), the blade's included; the labeller subtracts the blade's (ball_paddle).
-->
<mujoco model="ball_robot_contacts">
  <default>
    <default class="ball_robot">
      <pair condim="3" solref="-1e6 -55" solreffriction="-1e6 -1000"
        friction="0.3 0.3 0.005 0.0001 0.0001"/>
    </default>
  </default>

  <contact>
    <pair name="ball_shoulder_yaw" class="ball_robot" geom1="ball" geom2="shoulder_yaw"/>
    <pair name="ball_shoulder" class="ball_robot" geom1="ball" geom2="shoulder"/>
    <pair name="ball_upper_arm" class="ball_robot" geom1="ball" geom2="upper_arm"/>
    <pair name="ball_elbow" class="ball_robot" geom1="ball" geom2="elbow"/>
    <pair name="ball_forearm" class="ball_robot" geom1="ball" geom2="forearm"/>
    <pair name="ball_wrist" class="ball_robot" geom1="ball" geom2="wrist"/>
    <pair name="ball_hand" class="ball_robot" geom1="ball" geom2="hand"/>
    <pair name="ball_paddle_handle" class="ball_robot" geom1="ball" geom2="paddle_handle"/>
    <pair name="ball_pedestal" class="ball_robot" geom1="ball" geom2="pedestal"/>
    <pair name="ball_mount" class="ball_robot" geom1="ball" geom2="mount"/>
  </contact>
</mujoco>
