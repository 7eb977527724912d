<!--
  A Barrett-WAM-like 7-DoF arm holding a table-tennis paddle (its kinematics and limits:
  tabletennis/physics/arm.py).

  Included by scene.xml (<include file="arm.xml"/>); it also compiles on its own.
  World frame: origin on the floor under the table centre, z up, the robot at the +x end.
  The base (shoulder) is mounted behind the robot's end line at x = 1.95, z = 1.22.

  Kinematics at q = 0: the arm points straight forward (-x), horizontal.
    joint1 base yaw (z), joint2 shoulder pitch (y, positive raises the arm),
    joint3 upper-arm twist (x), upper arm 0.55 m, joint4 elbow (y),
    joint5 forearm twist (x), forearm 0.30 m, joint6 wrist pitch (y), joint7 wrist roll (x);
    the paddle centre is 0.17 m beyond the wrist; site paddle_center's z axis is the blade normal
    (the forehand face; the backhand face is -z).

  Home posture (at rest, paddle in front of the robot above the hitting region's middle height,
  every collision geom well clear of the table), also tabletennis.arm.HOME_QPOS:
    home qpos (joint1..joint7) = 0 -1.0 0 2.0 0 0.57 0
  The scene's keyframe "home" sets these joint angles (this file has no keyframe because a key
  must list the qpos of the whole scene).

  Collisions: the arm's collision geoms (class arm_collision: shoulder_yaw, shoulder, upper_arm,
  elbow, forearm, wrist, hand, paddle_handle, paddle_blade; together they cover every visual
  geom of the moving links) have contype 2 and conaffinity 0, so they never touch each other or
  the ball by default; they touch geoms whose conaffinity has bit 2 set (the table, the net and
  the floor). The pedestal and its mount are covered by the static geoms of class arm_static
  (pedestal, mount; contype and conaffinity 0: they sit on the floor by design and touch only the
  ball). The ball touches every one of these geoms, each through an explicit <pair> of
  ball_robot_contacts.xml (the blade's with calibrated solref, ball_paddle_contacts.xml); its
  touches of anything but the blade's face are ROBOT_TOUCH (tabletennis/physics/outcomes.py).

  Actuators: position servos with gravity compensation (body gravcomp), stiff enough to track a
  striking movement (tabletennis.runs.episodes adds velocity and inertia feed-forward to the targets);
  force limits of the order of a WAM's peak joint torques.
-->
<mujoco model="arm">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="arm">
      <joint type="hinge" damping="0.5" armature="0.1" limited="true"/>
      <geom contype="0" conaffinity="0"/>
      <position ctrllimited="true" forcelimited="true"/>
      <default class="arm_visual">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.55 0.57 0.62 1"/>
      </default>
      <default class="arm_collision">
        <geom contype="2" conaffinity="0" group="3" density="0" rgba="0.9 0.4 0.2 0.4"
              friction="0.8 0.02 0.002"/>
      </default>
      <default class="arm_static">
        <geom contype="0" conaffinity="0" group="3" density="0" rgba="0.9 0.4 0.2 0.4"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="arm_base" pos="1.95 0 1.22" childclass="arm">
      <geom name="arm_pedestal" class="arm_visual" type="cylinder" pos="0 0 -0.61" size="0.08 0.61"
            rgba="0.25 0.25 0.28 1"/>
      <geom name="arm_mount" class="arm_visual" type="cylinder" pos="0 0 -0.06" size="0.1 0.04"/>
      <geom name="pedestal" class="arm_static" type="capsule" fromto="0 0 -1.14 0 0 -0.10"
            size="0.08"/>
      <geom name="mount" class="arm_static" type="sphere" pos="0 0 -0.06" size="0.108"/>
      <body name="link1" gravcomp="1">
        <inertial pos="0 0 0" mass="3.0" diaginertia="0.02 0.02 0.015"/>
        <joint name="joint1" axis="0 0 1" range="-2.6 2.6"/>
        <geom class="arm_visual" type="cylinder" size="0.075 0.05"/>
        <geom name="shoulder_yaw" class="arm_collision" type="cylinder" size="0.075 0.05"/>
        <body name="link2" gravcomp="1">
          <inertial pos="0 0 0" mass="2.0" diaginertia="0.01 0.01 0.01"/>
          <joint name="joint2" axis="0 1 0" range="-2.0 2.0"/>
          <geom class="arm_visual" type="cylinder" size="0.06 0.07" zaxis="0 1 0"/>
          <geom name="shoulder" class="arm_collision" type="cylinder" size="0.06 0.07"
                zaxis="0 1 0"/>
          <body name="link3" gravcomp="1">
            <inertial pos="-0.275 0 0" mass="2.5" diaginertia="0.003 0.065 0.065"/>
            <joint name="joint3" axis="1 0 0" range="-2.8 2.8"/>
            <geom name="upper_arm" class="arm_collision" type="capsule" fromto="-0.08 0 0 -0.50 0 0"
                  size="0.045"/>
            <geom class="arm_visual" type="capsule" fromto="0 0 0 -0.55 0 0" size="0.045"/>
            <body name="link4" pos="-0.55 0 0" gravcomp="1">
              <inertial pos="-0.05 0 0" mass="0.6" diaginertia="0.001 0.002 0.002"/>
              <joint name="joint4" axis="0 1 0" range="-0.9 3.1"/>
              <geom class="arm_visual" type="cylinder" size="0.05 0.055" zaxis="0 1 0"/>
              <geom name="elbow" class="arm_collision" type="cylinder" size="0.05 0.055"
                    zaxis="0 1 0"/>
              <body name="link5" gravcomp="1">
                <inertial pos="-0.15 0 0" mass="1.0" diaginertia="0.001 0.008 0.008"/>
                <joint name="joint5" axis="1 0 0" range="-2.8 2.8"/>
                <geom name="forearm" class="arm_collision" type="capsule"
                      fromto="-0.06 0 0 -0.26 0 0" size="0.035"/>
                <geom class="arm_visual" type="capsule" fromto="0 0 0 -0.3 0 0" size="0.035"/>
                <body name="link6" pos="-0.3 0 0" gravcomp="1">
                  <inertial pos="0 0 0" mass="0.35" diaginertia="0.0004 0.0004 0.0004"/>
                  <joint name="joint6" axis="0 1 0" range="-2.0 2.0" armature="0.02" damping="0.1"/>
                  <geom class="arm_visual" type="cylinder" size="0.035 0.04" zaxis="0 1 0"/>
                  <geom name="wrist" class="arm_collision" type="cylinder" size="0.035 0.04"
                        zaxis="0 1 0"/>
                  <body name="link7" gravcomp="1">
                    <inertial pos="-0.02 0 0" mass="0.2" diaginertia="0.0002 0.0002 0.0002"/>
                    <joint name="joint7" axis="1 0 0" range="-3.0 3.0" armature="0.02"
                           damping="0.1"/>
                    <geom class="arm_visual" type="cylinder" size="0.03 0.02" pos="-0.02 0 0"
                          zaxis="1 0 0"/>
                    <geom name="hand" class="arm_collision" type="cylinder" size="0.03 0.02"
                          pos="-0.02 0 0" zaxis="1 0 0"/>
                    <body name="paddle" pos="-0.04 0 0" gravcomp="1">
                      <inertial pos="-0.1 0 0" mass="0.17" diaginertia="0.0003 0.0006 0.0009"/>
                      <geom name="paddle_handle" class="arm_collision" type="capsule"
                            fromto="0 0 0 -0.05 0 0" size="0.014" rgba="0.6 0.4 0.2 1"/>
                      <geom name="paddle_blade" class="arm_collision" type="cylinder"
                            pos="-0.13 0 0" size="0.075 0.005" rgba="0.8 0.1 0.1 1"/>
                      <geom class="arm_visual" type="cylinder" pos="-0.13 0 0.0035"
                            size="0.0748 0.0016" rgba="0.85 0.1 0.1 1"/>
                      <geom class="arm_visual" type="cylinder" pos="-0.13 0 -0.0035"
                            size="0.0748 0.0016" rgba="0.1 0.1 0.1 1"/>
                      <site name="paddle_center" pos="-0.13 0 0" size="0.01" group="4"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="actuator1" joint="joint1" class="arm" kp="3000" kv="120"
              ctrlrange="-2.6 2.6" forcerange="-150 150"/>
    <position name="actuator2" joint="joint2" class="arm" kp="3000" kv="120"
              ctrlrange="-2.0 2.0" forcerange="-150 150"/>
    <position name="actuator3" joint="joint3" class="arm" kp="1500" kv="40"
              ctrlrange="-2.8 2.8" forcerange="-80 80"/>
    <position name="actuator4" joint="joint4" class="arm" kp="1500" kv="40"
              ctrlrange="-0.9 3.1" forcerange="-80 80"/>
    <position name="actuator5" joint="joint5" class="arm" kp="300" kv="8"
              ctrlrange="-2.8 2.8" forcerange="-25 25"/>
    <position name="actuator6" joint="joint6" class="arm" kp="300" kv="6"
              ctrlrange="-2.0 2.0" forcerange="-25 25"/>
    <position name="actuator7" joint="joint7" class="arm" kp="200" kv="4"
              ctrlrange="-3.0 3.0" forcerange="-15 15"/>
  </actuator>
</mujoco>
