"""The published system-identified ball and table, as its own MJCF, for checking the profiles.

``REFERENCE_XML`` is the model of the notebook ``ball_states_viz.ipynb`` of
google-deepmind/competitive_robot_table_tennis (Apache 2.0 / CC-BY 4.0, Google LLC), with which
those rally balls were simulated, rewritten in this package's world frame (x along the table,
the table top at z = 0.76; the notebook's frame has y along the table and the top at z = 0):
the ball, one table box, the net box (touching the ball through MuJoCo's default contact), the
ball-table ``<pair>`` and the options, with the published numbers written out here, not read
from ``tabletennis.physics.profiles``. It has no floor. ``ball_rollout`` rolls balls out in
either this model or a scene of ours, and ``first_bounce`` finds each ball's first table contact,
so tests and ``scripts/compare_physics.py`` compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis.physics import scene
from tabletennis.physics.balls import BallStates, initial_ball_states
from tabletennis.physics.runtime import capture_mujoco_warnings

#: The identified model in the world frame (see the module docstring).
REFERENCE_XML = """
<mujoco model="sysid_reference">
  <compiler angle="radian" autolimits="true"/>
  <option density="1.225" viscosity="1.8e-5" wind="0 0 0" integrator="implicitfast"
          timestep="0.001" cone="elliptic"/>
  <worldbody>
    <body name="ball" pos="0 0 1">
      <inertial pos="0 0 0" mass="2.7e-3" diaginertia="0.00000072 0.00000072 0.00000072"/>
      <freejoint name="ball_free"/>
      <geom name="ball" size=".02" shellinertia="false" fluidcoef="0.235 0.25 0.0 1.0 1.0"
            solref="-100000 -0" fluidshape="ellipsoid"/>
    </body>
    <geom name="table" type="box" size="1.37 0.7625 0.02" pos="0 0 0.74"/>
    <geom name="net" type="box" size="0.005 0.915 0.07625" pos="0 0 0.83625"/>
  </worldbody>
  <contact>
    <pair geom1="ball" geom2="table" solref="-1000000 -17" friction="0.1 0.1 0.005 0.0001 0.0001"
          solimp="0.98 0.99 0.001 0.5 2" solreffriction="-0.0 -200.0"/>
  </contact>
  <sensor>
    <contact name="ball_table" geom1="ball" geom2="table" data="found"/>
    <contact name="ball_net" geom1="ball" geom2="net" data="found"/>
  </sensor>
</mujoco>
"""

#: The contact sensors that mean "the ball touches the table", per model.
TABLE_SENSORS = ("ball_own", "ball_opponent", "ball_table")
#: The contact sensors that mean "the ball touches something else".
OTHER_SENSORS = ("ball_net", "ball_floor")


def reference_model() -> mujoco.MjModel:
    """The identified ball and table, compiled."""
    return mujoco.MjModel.from_xml_string(REFERENCE_XML)


@dataclass(frozen=True)
class BallRollout:
    """Balls flown in one model.

    Attributes:
        position: (N, T + 1, 3) ball centre at the states 0 … T (row 0: the start).
        table: (N, T) the ball touches the table in the step from state t.
        other: (N, T) the ball touches anything else (net, floor) in that step.
    """

    position: np.ndarray
    table: np.ndarray
    other: np.ndarray


def _sensor_channels(model: mujoco.MjModel, sensordata: np.ndarray, names) -> np.ndarray:
    found = np.zeros(sensordata.shape[:2], dtype=bool)
    for name in names:
        try:
            sensor = model.sensor(name)
        except KeyError:
            continue
        found |= sensordata[..., sensor.adr[0]] > 0
    return found


def ball_rollout(model: mujoco.MjModel, balls: BallStates, nstep: int) -> BallRollout:
    """Fly ``balls`` for ``nstep`` steps in a ball-only model (ours or ``reference_model()``).

    The ball starts with the identity orientation, so its angular velocity is the world spin.
    """
    if "home" in [model.key(i).name for i in range(model.nkey)]:
        init = initial_ball_states(model, balls)
    else:
        data = mujoco.MjData(model)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        base = np.empty(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, data, base, spec)
        init = np.repeat(base[None], len(balls), axis=0)
        qpos_idx, qvel_idx = scene.ball_state_indices(model)
        init[:, qpos_idx[:3]] = balls.position
        init[:, qpos_idx[3:]] = (1.0, 0.0, 0.0, 0.0)
        init[:, qvel_idx[:3]] = balls.velocity
        init[:, qvel_idx[3:]] = balls.spin
    qpos_idx, _ = scene.ball_state_indices(model)
    with capture_mujoco_warnings():
        states, sensordata = rollout.rollout(
            model, mujoco.MjData(model), init, np.zeros((len(balls), nstep, model.nu))
        )
    position = np.concatenate([init[:, None, qpos_idx[:3]], states[..., qpos_idx[:3]]], axis=1)
    return BallRollout(
        position,
        _sensor_channels(model, sensordata, TABLE_SENSORS),
        _sensor_channels(model, sensordata, OTHER_SENSORS),
    )


@dataclass(frozen=True)
class FirstBounce:
    """Each ball's first table contact in a rollout.

    Attributes:
        found: (N,) it touches the table, and nothing else before.
        step: (N,) the step of the first contact (state index of its start).
        point: (N, 3) the ball centre at that state.
        after: (N, 3) the ball centre ``after_steps`` steps later (NaN beyond the rollout).
        clean: (N,) nothing but the table touched the ball up to ``after``.
    """

    found: np.ndarray
    step: np.ndarray
    point: np.ndarray
    after: np.ndarray
    clean: np.ndarray


def first_bounce(flown: BallRollout, after_steps: int = 250) -> FirstBounce:
    """The first table contact of every ball of a rollout and where it is ``after_steps`` later."""
    n, nstep = flown.table.shape
    rows = np.arange(n)
    touched = flown.table.any(axis=1)
    step = np.where(touched, flown.table.argmax(axis=1), 0)
    steps = np.arange(nstep)[None, :]
    other_before = (flown.other & (steps <= step[:, None])).any(axis=1)
    found = touched & ~other_before
    later = step + after_steps
    within = later <= nstep
    after = np.full((n, 3), np.nan)
    after[within] = flown.position[rows[within], later[within]]
    clean = found & within & ~(flown.other & (steps < later[:, None])).any(axis=1)
    return FirstBounce(found, step, flown.position[rows, step], after, clean)
