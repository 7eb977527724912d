"""A step-by-step table-tennis environment (dm_control ``control.Environment``, dm_env API).

For users who want to drive the arm themselves; training and evaluation use the batched
simulator instead. Each episode starts at the ``home`` keyframe with one ball from a launcher
preset (drawn with the environment's random state). Actions are the 7 joint position targets
(the position actuators' control ranges); observations are the arm's joint positions and
velocities and the ball's position and velocity (the free-paddle test scene works the same way
with its 6 joints). Every physics step's contact sensors are
recorded, and the episode is labelled with the same rules as the batched simulator
(``tabletennis.physics.outcomes``): the reward is 1 on the step at which the ball is returned
(it lands on the opponent's half after a legal hit), else 0, and the episode ends as soon as the
outcome is decided or at ``EPISODE_HORIZON``.
"""

from __future__ import annotations

import collections
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; before dm_control picks a GL backend

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402
from dm_env import specs  # noqa: E402

from tabletennis.physics import scene  # noqa: E402
from tabletennis.physics.balls import BallStates, initial_ball_states  # noqa: E402
from tabletennis.physics.constants import EPISODE_HORIZON, TIMESTEP  # noqa: E402
from tabletennis.physics.outcomes import (  # noqa: E402
    Outcome,
    SensorLayout,
    label_sensordata,
    unstable_episodes,
)
from tabletennis.physics.profiles import DEFAULT_PROFILE, get_profile  # noqa: E402
from tabletennis.stimulus.launcher import launch_balls  # noqa: E402

#: Default control period (s): 10 physics steps per action.
CONTROL_TIMESTEP = 0.01


class TableTennisPhysics(dm_mujoco.Physics):
    """dm_control physics of a table-tennis scene, with named accessors and a sensor record.

    Every physics step's sensordata is kept (the outcome rules read the whole episode).
    """

    def _reset_recording(self) -> None:
        self._rows: list[np.ndarray] = []

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps (plain ``mj_step``), recording each step's sensors."""
        if not hasattr(self, "_rows"):
            self._reset_recording()
        with self.check_invalid_state():
            for _ in range(nstep):
                mujoco.mj_step(self.model.ptr, self.data.ptr)
                self._rows.append(np.array(self.data.sensordata))

    def recorded_sensordata(self) -> np.ndarray:
        """(1, steps, nsensordata): the sensors of every physics step of this episode."""
        rows = getattr(self, "_rows", [])
        if not rows:
            return np.zeros((1, 0, self.model.nsensordata))
        return np.stack(rows)[None]

    def recorded_steps(self) -> int:
        """Physics steps recorded in this episode."""
        return len(getattr(self, "_rows", []))

    def reset_to_ball(self, ball: BallStates) -> None:
        """The ``home`` keyframe with the (single) ball at its launch state; clears the record."""
        model, data = self.model.ptr, self.data.ptr
        state = initial_ball_states(model, ball)[0]
        mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        data.ctrl[:] = scene.home_ctrl(model)
        mujoco.mj_forward(model, data)
        self._reset_recording()

    def ball_position(self) -> np.ndarray:
        """The ball's centre (3,), world frame."""
        return self.named.data.qpos["ball_free"][:3].copy()

    def ball_velocity(self) -> np.ndarray:
        """The ball's linear velocity (3,), world frame."""
        return self.named.data.qvel["ball_free"][:3].copy()

    def actuated_joint_positions(self) -> np.ndarray:
        """Positions of the joints the actuators drive, in actuator order."""
        joints = self.model.actuator_trnid[:, 0]
        return self.data.qpos[self.model.jnt_qposadr[joints]].copy()

    def actuated_joint_velocities(self) -> np.ndarray:
        """Velocities of the joints the actuators drive, in actuator order."""
        joints = self.model.actuator_trnid[:, 0]
        return self.data.qvel[self.model.jnt_dofadr[joints]].copy()


class TableTennisTask(base.Task):
    """Return a launched ball: reward 1 at the return, the episode ends once it is decided."""

    def __init__(
        self,
        preset: str = "default",
        random: int | np.random.RandomState | None = None,
        profile: str = DEFAULT_PROFILE,
    ):
        """Build the task.

        Args:
            preset: the launcher preset of the balls (``tabletennis.stimulus.launcher.PRESETS``).
            random: a seed or ``numpy.random.RandomState`` for the balls.
            profile: the physics profile under which serves are accepted.
        """
        super().__init__(random=random)
        self._preset = preset
        self._profile = get_profile(profile).name
        self._layout: SensorLayout | None = None
        self._label: int | None = None
        self._labelled_steps = 0
        self._rewarded = False
        self.ball: BallStates | None = None

    def reseed(self, seed: int) -> None:
        """Restart the task's random state (the balls of the following episodes) from ``seed``."""
        self._random = np.random.RandomState(seed)

    def initialize_episode(self, physics: TableTennisPhysics) -> None:
        """Reset to ``home`` and launch one ball."""
        seed = int(self.random.randint(0, 2**31 - 1))
        self.ball = launch_balls(self._preset, 1, seed, self._profile)
        physics.reset_to_ball(self.ball)
        self._layout = SensorLayout.from_model(physics.model.ptr)
        self._label = None
        self._labelled_steps = 0
        self._rewarded = False
        super().initialize_episode(physics)

    def action_spec(self, physics: TableTennisPhysics) -> specs.BoundedArray:
        """Seven joint position targets within the actuators' control ranges."""
        ctrlrange = physics.model.actuator_ctrlrange
        return specs.BoundedArray(
            shape=(physics.model.nu,),
            dtype=np.float64,
            minimum=ctrlrange[:, 0],
            maximum=ctrlrange[:, 1],
            name="joint_targets",
        )

    def before_step(self, action: np.ndarray, physics: TableTennisPhysics) -> None:
        """Apply the joint targets."""
        physics.set_control(action)

    def after_step(self, physics: TableTennisPhysics) -> None:
        """Label the episode so far, once something happened that can decide it.

        It is decided once the ball lands after a hit, at a fault that no later contact undoes
        (arm collision, double touch, robot touch, volley, an unstable simulation), or at the
        horizon. Only contacts and instabilities change a label, so the episode is relabelled
        only after steps that had one (and at the horizon): linear, not quadratic, in its
        length.
        """
        super().after_step(physics)
        rows = physics.recorded_sensordata()[0]
        new = rows[max(self._labelled_steps - 1, 0) :]  # with the last labelled row: clock jumps
        self._labelled_steps = len(rows)
        at_horizon = physics.data.time >= EPISODE_HORIZON - 0.5 * TIMESTEP
        if not (at_horizon or _may_decide(self._layout, new)):
            return
        outcomes = label_sensordata(self._layout, rows[None])
        label = int(outcomes.label[0])
        landed = bool(np.isfinite(outcomes.landing_point[0]).all())
        final = label in (
            Outcome.ARM_COLLISION,
            Outcome.DOUBLE_TOUCH,
            Outcome.INVALID,
            Outcome.ROBOT_TOUCH,
        )
        if landed or final or at_horizon:
            self._label = label

    def get_observation(self, physics: TableTennisPhysics) -> collections.OrderedDict:
        """Positions and velocities of the actuated joints, position and velocity of the ball."""
        obs = collections.OrderedDict()
        obs["joint_positions"] = physics.actuated_joint_positions()
        obs["joint_velocities"] = physics.actuated_joint_velocities()
        obs["ball_position"] = physics.ball_position()
        obs["ball_velocity"] = physics.ball_velocity()
        return obs

    def get_reward(self, physics: TableTennisPhysics) -> float:
        """1 at the step the return is decided, else 0."""
        if self._label == Outcome.RETURNED and not self._rewarded:
            self._rewarded = True
            return 1.0
        return 0.0

    def get_termination(self, physics: TableTennisPhysics) -> float | None:
        """Discount 0 once the outcome is decided."""
        return 0.0 if self._label is not None else None

    @property
    def outcome(self) -> Outcome | None:
        """The episode's outcome once decided, else None."""
        return None if self._label is None else Outcome(self._label)


#: The contact channels of ``SensorLayout`` whose events can decide an outcome.
_DECIDING_CHANNELS = ("ball_paddle", "ball_own", "ball_opponent", "ball_net", "ball_floor",
                      "arm_table", "arm_net", "ball_robot")  # fmt: skip


def _may_decide(layout: SensorLayout, rows: np.ndarray) -> bool:
    """Whether new sensor rows (steps, nsensordata) hold a contact or an instability."""
    if rows.size == 0:
        return False
    if unstable_episodes(layout, rows[None])[0]:
        return True
    return any(bool(np.any(layout.channel(rows[None], c) > 0)) for c in _DECIDING_CHANNELS)


def make_environment(
    preset: str = "default",
    seed: int | None = 0,
    control_timestep: float = CONTROL_TIMESTEP,
    scene_name: str = "scene",
    profile: str = DEFAULT_PROFILE,
) -> control.Environment:
    """Build the step-by-step environment.

    Args:
        preset: launcher preset of the incoming balls.
        seed: seed of the balls (None: fresh entropy).
        control_timestep: seconds per action (a multiple of the 1 ms physics step).
        scene_name: ``scene`` (the arm: 7 joint targets) or ``paddle_scene`` (the free paddle:
            6 joint targets).
        profile: the physics profile (``tabletennis.physics.profiles.PROFILES``).

    Returns:
        A dm_control ``control.Environment`` (dm_env API).
    """
    model = scene.load_model(scene_name, profile)
    physics = TableTennisPhysics.from_model(dm_mujoco.wrapper.MjModel(model))
    task = TableTennisTask(preset=preset, random=seed, profile=profile)
    return control.Environment(
        physics,
        task,
        time_limit=float("inf"),  # the task ends every episode by EPISODE_HORIZON (discount 0)
        control_timestep=control_timestep,
        legacy_step=False,
    )
