<!--
  Regulation table-tennis table, net and floor (ITTF sizes; see tabletennis/physics/constants.py).

  World frame: origin on the floor under the table centre, z up, x along the table's length,
  the robot at +x. The two halves of the top are separate geoms so that contacts say which side
  was hit: table_own (x > 0, the robot's half) and table_opponent (x < 0). Collision geoms have
  contype 1 and conaffinity 2 so that the arm's collision geoms (contype 2, arm.xml) collide with
  them through MuJoCo's default filter; the ball collides only through the explicit <pair>
  contacts of ball_table_contacts.xml (calibrated solref).
  The table and the net are fixed, so their geoms carry no mass (density 0): MuJoCo evaluates
  its fluid model (and, with implicitfast, its derivatives) for every body with mass, fixed or
  not, and the forces on a fixed body act on no joint. Massless, they cost nothing; the
  simulation is bit for bit the same (tests/test_scene.py).
-->
<mujoco model="table">
  <default>
    <default class="table">
      <geom type="box" contype="1" conaffinity="2" group="1" friction="0.15 0.005 0.0001"
            density="0"/>
      <default class="table_visual">
        <geom contype="0" conaffinity="0" group="2" mass="0" density="0"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.45 0.55 0.7" rgb2="0.05 0.07 0.1"
      width="512" height="512"/>
    <texture name="floor_grid" type="2d" builtin="checker" mark="edge" rgb1="0.28 0.3 0.33"
      rgb2="0.22 0.24 0.27" markrgb="0.5 0.5 0.5" width="300" height="300"/>
    <material name="floor" texture="floor_grid" texuniform="true" texrepeat="4 4" reflectance="0.1"/>
    <material name="table_top" rgba="0.05 0.25 0.55 1"/>
    <material name="table_line" rgba="0.95 0.95 0.95 1"/>
    <material name="table_leg" rgba="0.15 0.15 0.15 1"/>
    <material name="net" rgba="0.95 0.95 0.95 0.6"/>
  </asset>

  <worldbody>
    <light name="key" pos="0 0 4" dir="0 0 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <light name="fill" pos="3 -2 3" dir="-0.6 0.4 -0.7" diffuse="0.3 0.3 0.3"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="1" conaffinity="2"
      friction="0.4 0.005 0.0001"/>

    <!-- Top surface at z = 0.76; 2.74 x 1.525 m; 30 mm thick. -->
    <body name="table" pos="0 0 0.745" childclass="table">
      <geom name="table_own" size="0.685 0.7625 0.015" pos="0.685 0 0" material="table_top"/>
      <geom name="table_opponent" size="0.685 0.7625 0.015" pos="-0.685 0 0" material="table_top"/>
      <!-- Lines (visual only): end lines, side lines, centre line. -->
      <geom class="table_visual" size="0.01 0.7625 0.0151" pos="1.36 0 0" material="table_line"/>
      <geom class="table_visual" size="0.01 0.7625 0.0151" pos="-1.36 0 0" material="table_line"/>
      <geom class="table_visual" size="1.37 0.01 0.0151" pos="0 0.7525 0" material="table_line"/>
      <geom class="table_visual" size="1.37 0.01 0.0151" pos="0 -0.7525 0" material="table_line"/>
      <geom class="table_visual" size="1.37 0.0015 0.0151" pos="0 0 0" material="table_line"/>
      <!-- Legs (visual only). -->
      <geom class="table_visual" type="cylinder" size="0.03 0.365" pos="1.2 0.65 -0.38" material="table_leg"/>
      <geom class="table_visual" type="cylinder" size="0.03 0.365" pos="1.2 -0.65 -0.38" material="table_leg"/>
      <geom class="table_visual" type="cylinder" size="0.03 0.365" pos="-1.2 0.65 -0.38" material="table_leg"/>
      <geom class="table_visual" type="cylinder" size="0.03 0.365" pos="-1.2 -0.65 -0.38" material="table_leg"/>
    </body>

    <!-- Net: 1.83 m long (15.25 cm overhang each side), top 0.1525 m above the table, 4 mm thick. -->
    <body name="net_assembly" pos="0 0 0.83625" childclass="table">
      <geom name="net" size="0.002 0.915 0.07625" material="net"/>
      <geom class="table_visual" type="cylinder" size="0.01 0.0838" pos="0 0.925 0.0075" material="table_leg"/>
      <geom class="table_visual" type="cylinder" size="0.01 0.0838" pos="0 -0.925 0.0075" material="table_leg"/>
    </body>
  </worldbody>
</mujoco>
