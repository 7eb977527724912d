"""Physical constants and frame conventions of the table-tennis scene, in one place.

World frame: origin on the floor under the table centre, z up, x along the table's length, the
robot at the +x end, the opponent (and the launcher) at the -x end. Units: SI.
The MJCF files in ``assets/tabletennis`` use the same numbers; a test checks that they agree.
"""

TIMESTEP = 0.001  # s, physics step (stiff ball contacts need it; tests/test_calibration.py)

TABLE_LENGTH = 2.74  # m, along x
TABLE_WIDTH = 1.525  # m, along y
TABLE_HEIGHT = 0.76  # m, top surface above the floor
NET_HEIGHT = 0.1525  # m, above the table top
NET_LENGTH = 1.83  # m, along y (15.25 cm overhang on each side)

BALL_RADIUS = 0.020  # m
BALL_MASS = 2.7e-3  # kg
BALL_INERTIA = 7.2e-7  # kg m^2, thin hollow shell: 2/3 m r^2

AIR_DENSITY = 1.225  # kg/m^3 (options.xml, for MuJoCo's ellipsoid fluid model)
AIR_VISCOSITY = 1.8e-5  # Pa s (options.xml)

HITTING_PLANE_X = 1.55  # m, the virtual hitting plane x = const where strokes meet the ball

# The hitting region on the hitting plane that launcher presets aim at.
HITTING_REGION_Y = (-0.7, 0.7)  # m
HITTING_REGION_Z = (0.85, 1.3)  # m

# Timing of an episode (s after launch). Serves reach the hitting plane 0.3-1.0 s after launch
# (launcher.MAX_ARRIVAL_TIME) and a return lands on the opponent's half 0.55-0.75 s after the
# hit (the stroke planner slows the return down when a faster one breaks a joint limit), so
# 2.0 s holds a serve, a hit and the return flight with 0.25 s to spare (the full-horizon
# reference simulates all of it; the default decisive simulation only the steps that decide the
# outcome). 1.6 s, the horizon before the real-ball work, timed out late real balls.
MAX_ARRIVAL_TIME = 1.0
EPISODE_HORIZON = 2.0
EPISODE_STEPS = round(EPISODE_HORIZON / TIMESTEP)
