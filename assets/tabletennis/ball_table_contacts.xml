<!--
  The ball's contacts with the table halves, the net and the floor, and the sensors that the
  outcome labeller reads (tabletennis/physics/outcomes.py). Included after table.xml and ball.xml.

  MuJoCo has no restitution parameter: each pair is a spring-damper with direct (negative) solref
  "-stiffness -damping", calibrated at timestep 0.001 (tests/test_calibration.py):
  - ball-table "-1e6 -55": a ball dropped from 0.305 m rises to 0.23-0.26 m (0.244 on average
    over the phase of the impact within a step; air drag included); the normal velocity ratio
    is 0.89-0.99 (0.93 on average) over 2-8 m/s. The friction rows need their own, much more
    damped solreffriction "-1e6 -1000": with the normal solref the soft contact gives only a
    third of the Coulomb impulse; with it a skidding ball feels the full sliding friction 0.15.
  - ball-net "-1e5 -800": overdamped, nearly dead: the ball keeps less than 10% of its normal
    speed at 2-14 m/s and never passes through (a stiffer or more damped net is unstable at this
    timestep and throws the ball back faster than it came).
  - ball-floor: a softer, damped bounce (the floor only ends an episode).
  Contact sensors report the number of matching contacts ("found") at every step.
-->
<mujoco model="ball_table_contacts">
  <contact>
    <pair name="ball_table_own" geom1="ball" geom2="table_own" condim="3" solref="-1e6 -55" solreffriction="-1e6 -1000"
      friction="0.15 0.15 0.005 0.0001 0.0001"/>
    <pair name="ball_table_opponent" geom1="ball" geom2="table_opponent" condim="3"
      solref="-1e6 -55" solreffriction="-1e6 -1000" friction="0.15 0.15 0.005 0.0001 0.0001"/>
    <pair name="ball_net" geom1="ball" geom2="net" condim="3" solref="-1e5 -800"
      friction="0.5 0.5 0.005 0.0001 0.0001"/>
    <pair name="ball_floor" geom1="ball" geom2="floor" condim="3" solref="-1e5 -30"
      friction="0.4 0.4 0.005 0.0001 0.0001"/>
  </contact>

  <sensor>
    <contact name="ball_own" geom1="ball" geom2="table_own" data="found"/>
    <contact name="ball_opponent" geom1="ball" geom2="table_opponent" data="found"/>
    <contact name="ball_net" geom1="ball" geom2="net" data="found"/>
    <contact name="ball_floor" geom1="ball" geom2="floor" data="found"/>
    <framepos name="ball_pos" objtype="body" objname="ball"/>
    <clock name="clock"/>
  </sensor>
</mujoco>
