<!--
  The ball's contact with the paddle blade (geom paddle_blade) and its sensors. Included after the
  part that defines the paddle (arm.xml, or the free paddle of paddle_scene.xml).

  ball-paddle "-1e6 -120": restitution ~0.80 over impact speeds of 3-12 m/s (rubber); high
  friction. The distance sensor gives the signed ball-blade distance (capped at 1 m) for the
  minimum ball-paddle distance of every episode.
  Face or rim: the contact sensor ball_paddle also reports the normal of the deepest ball-blade
  contact, and paddle_axis the blade's axis (site paddle_center's z); a touch whose normal is
  within outcomes.FACE_ANGLE of the axis is the face's (a legal hit), any other the rim's
  (ROBOT_TOUCH).
-->
<mujoco model="ball_paddle_contacts">
  <contact>
    <pair name="ball_paddle" geom1="ball" geom2="paddle_blade" condim="3" solref="-1e6 -120"
      solreffriction="-1e6 -1000"
      friction="0.9 0.9 0.005 0.0001 0.0001"/>
  </contact>

  <sensor>
    <contact name="ball_paddle" geom1="ball" geom2="paddle_blade" data="found normal" num="1"
      reduce="mindist"/>
    <framezaxis name="paddle_axis" objtype="site" objname="paddle_center"/>
    <distance name="ball_paddle_distance" geom1="ball" geom2="paddle_blade" cutoff="1"/>
  </sensor>
</mujoco>
