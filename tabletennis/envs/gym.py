"""Gymnasium environments of the table-tennis task (the optional ``[gym]`` extra, Gymnasium 1.x).

Importing this module registers three ids (``gymnasium.make`` / ``gymnasium.make_vec``):

``tabletennis/PrimitiveSelection-v0`` (``PrimitiveSelectionEnv``)
    The paper's problem as a contextual bandit: one step is one incoming ball. The observation
    is the gating network's stimulus features φ(s) (``tabletennis.policy.features.
    StimulusFeatures`` of the ball's predicted hitting-plane crossing: bias, five normalised
    affine terms, the RBFs), so a learner sees exactly what REPS's gating sees; the raw crossing
    (position, velocity, time and the ``valid`` flag, false for a ball that never reaches the
    plane, whose φ is that of the region's centre) is in the ``info`` of ``reset``. The action
    is ``Discrete(n_primitives)``: the primitive to strike with. The reward is 1 for a return,
    else 0, and every step ends the episode (``terminated=True``); ``info`` then has the
    ``outcome`` name, its ``label`` value, the ``landing_point`` (NaN without a legal landing),
    the ``hit_time`` and the ``primitive`` name. The ball is simulated by the batched simulator
    through ``tabletennis.runs.episodes.simulate_episodes`` (the same stroke generalisation and
    outcome rules as ``tabletennis evaluate``). Keyword options: ``launcher`` (a preset of
    ``tabletennis.stimulus.launcher.PRESETS``), ``balls_file`` (ball states used in file order;
    ``reset(seed=…)`` restarts at its first row), ``library`` (a primitive-library file or
    object; default the packaged one), ``generalize``.

    Its vector entry point (``gymnasium.make_vec(id, num_envs=N,
    vectorization_mode="vector_entry_point")``) is ``PrimitiveSelectionVectorEnv``: N balls per
    ``step``, simulated in one batched call rather than by N Python environments.

``tabletennis/Strike-v0`` (``StrikeEnv``)
    Step-level control of the arm for users who learn strokes rather than select them: the
    dm_control environment of ``tabletennis.envs.control`` behind the Gymnasium API. An action is
    the 7
    joint position targets (rad, within the position actuators' control ranges) held for one
    control period of ``CONTROL_TIMESTEP`` = 10 ms (100 Hz; 10 physics steps of 1 ms). The
    observation is a ``Dict`` of the joint positions and velocities and the ball's position and
    velocity (world frame). Reward 1 on the step at which the ball is returned; the episode
    terminates once its outcome is decided (the batched simulator's rules) or at
    ``EPISODE_HORIZON`` (2.0 s: 200 steps).

Both environments take ``render_mode="rgb_array"`` (frames from
``tabletennis.io.rendering.OffscreenRenderer``, EGL headless) and pass
``gymnasium.utils.env_checker.check_env``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from tabletennis.envs.control import CONTROL_TIMESTEP, make_environment
from tabletennis.io.rendering import VIDEO_FPS, OffscreenRenderer, annotate
from tabletennis.physics.balls import initial_ball_states
from tabletennis.physics.constants import EPISODE_HORIZON
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import SimulationResult
from tabletennis.policy.features import StimulusFeatures
from tabletennis.primitives.library import PrimitiveLibrary, default_library, load_library
from tabletennis.runs.backends import LocalBackend
from tabletennis.runs.episodes import simulate_episodes
from tabletennis.runs.evaluation import DEFAULT_BATCH_SIZE
from tabletennis.runs.options import EpisodeOptions
from tabletennis.stimulus.source import BallSource
from tabletennis.stimulus.types import IncomingBalls

SELECTION_ID = "tabletennis/PrimitiveSelection-v0"
STRIKE_ID = "tabletennis/Strike-v0"
#: Physics steps between the states a rendering selection environment keeps (10 ms).
_RENDER_STRIDE = 10
_OUTCOME_NAMES = np.array([o.name for o in Outcome], dtype=object)


def resolve_library(library: PrimitiveLibrary | str | os.PathLike | None) -> PrimitiveLibrary:
    """A primitive library from an object, a library file, or None (the packaged one)."""
    if library is None:
        return default_library()
    if isinstance(library, PrimitiveLibrary):
        return library
    return load_library(Path(library))


def feature_space(features: StimulusFeatures) -> spaces.Box:
    """The Box of φ(s): the bias is 1, the affine terms any real, the RBFs in [0, 1]."""
    low = np.concatenate([[1.0], np.full(5, -np.inf), np.zeros(features.num_rbf)])
    high = np.concatenate([[1.0], np.full(5, np.inf), np.ones(features.num_rbf)])
    return spaces.Box(low, high, dtype=np.float64)


class SelectionTask:
    """What both selection environments share: the balls, the library, the features, a simulator.

    Args:
        launcher: launcher preset of the balls (ignored with ``balls_file``).
        balls_file: ball-states file, used in file order.
        library: primitive library (object or file; default the packaged one).
        generalize: adapt each primitive to its predicted ball (as ``evaluate`` does).
        features: the feature map φ (default the gating's ``StimulusFeatures()``).
        threads: simulation threads (default one per core).
    """

    def __init__(
        self,
        launcher: str = "default",
        balls_file: str | os.PathLike | None = None,
        library: PrimitiveLibrary | str | os.PathLike | None = None,
        generalize: bool = True,
        features: StimulusFeatures | None = None,
        threads: int | None = None,
    ) -> None:
        self.source = BallSource(launcher, str(balls_file) if balls_file is not None else None)
        self.source.check()
        self.library = resolve_library(library)
        self.features = features or StimulusFeatures()
        self.generalize = generalize
        self.primitive_names = np.array([p.name for p in self.library], dtype=object)
        self.backend = LocalBackend(threads)

    def draw(
        self, start: int, n: int, rng: np.random.Generator
    ) -> tuple[IncomingBalls, np.ndarray]:
        """``n`` balls (``BallSource.draw``) and their features φ, (n, D)."""
        incoming = self.source.draw(start, n, rng)
        return incoming, self.features(incoming.stimulus)

    def play(
        self, incoming: IncomingBalls, actions: np.ndarray, keep_states: bool = False
    ) -> SimulationResult:
        """Simulate primitive ``actions[n]`` against ball ``n`` (``simulate_episodes``)."""
        return simulate_episodes(
            self.library,
            incoming.balls,
            actions,
            stimulus=incoming.stimulus,
            simulator=self.backend.simulator(),
            options=EpisodeOptions(
                generalize=self.generalize, keep_states=keep_states, state_stride=_RENDER_STRIDE
            ),
        )

    def check_actions(self, actions: Any, n: int) -> np.ndarray:
        """``actions`` as (n,) int64 primitive indices; ValueError outside [0, K)."""
        a = np.asarray(actions).reshape(-1)
        if a.shape != (n,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"expected {n} integer primitive indices, got {actions!r}")
        if np.any((a < 0) | (a >= len(self.library))):
            raise ValueError(f"primitive indices must be in [0, {len(self.library)}), got {a}")
        return a.astype(np.int64)

    @staticmethod
    def stimulus_info(incoming: IncomingBalls) -> dict[str, np.ndarray]:
        """The predicted hitting-plane crossing: position, velocity, time and validity, (N, …)."""
        s = incoming.stimulus
        return {
            "stimulus_position": np.array(s.position, dtype=np.float64),
            "stimulus_velocity": np.array(s.velocity, dtype=np.float64),
            "stimulus_time": np.array(s.time, dtype=np.float64),
            "stimulus_valid": np.array(s.valid, dtype=bool),
        }

    def outcome_info(self, result: SimulationResult, actions: np.ndarray) -> dict[str, np.ndarray]:
        """The outcomes of played balls: names, labels, landing points, hit times, primitives."""
        o = result.outcomes
        label = np.asarray(o.label, dtype=np.int64)
        return {
            "outcome": _OUTCOME_NAMES[label],
            "label": label.copy(),
            "landing_point": np.array(o.landing_point, dtype=np.float64),
            "hit_time": np.array(o.hit_time, dtype=np.float64),
            "primitive": self.primitive_names[actions],
        }

    def close(self) -> None:
        """Release the simulator."""
        self.backend.close()


class PrimitiveSelectionEnv(gymnasium.Env):
    """``tabletennis/PrimitiveSelection-v0``: choose the primitive for one incoming ball.

    Args:
        launcher: launcher preset of the balls.
        balls_file: ball-states file used in file order instead.
        library: primitive library (object or file).
        generalize: adapt each primitive to its predicted ball.
        render_mode: None or ``"rgb_array"``.
        width: frame width of ``render``.
        height: frame height of ``render``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": VIDEO_FPS}

    def __init__(
        self,
        launcher: str = "default",
        balls_file: str | os.PathLike | None = None,
        library: PrimitiveLibrary | str | os.PathLike | None = None,
        generalize: bool = True,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 360,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task = SelectionTask(launcher, balls_file, library, generalize, threads=1)
        self.render_mode = render_mode
        self.observation_space = feature_space(self.task.features)
        self.action_space = spaces.Discrete(len(self.task.library))
        self._size = (width, height)
        self._renderer: OffscreenRenderer | None = None
        self._row = 0
        self._incoming: IncomingBalls | None = None
        self._obs: np.ndarray | None = None
        self._played: tuple[SimulationResult, dict[str, np.ndarray]] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw the next ball (``seed`` also restarts a balls file at its first row)."""
        super().reset(seed=seed)
        if seed is not None:
            self._row = 0
        self._incoming, phi = self.task.draw(self._row, 1, self.np_random)
        self._row += 1
        self._obs = phi[0]
        self._played = None
        info = {k: v[0] for k, v in self.task.stimulus_info(self._incoming).items()}
        return self._obs.copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Strike the ball with primitive ``action``; the episode ends."""
        if self._incoming is None:
            raise RuntimeError("call reset() before step()")
        a = self.task.check_actions(action, 1)
        result = self.task.play(self._incoming, a, keep_states=self.render_mode is not None)
        info = {k: v[0] for k, v in self.task.outcome_info(result, a).items()}
        self._played = (result, info)
        reward = float(result.outcomes.reward[0])
        return self._obs.copy(), reward, True, False, info

    def render(self) -> np.ndarray | None:
        """The scene: the ball at launch before ``step``, at the hit (or the plane) after it."""
        if self.render_mode != "rgb_array" or self._incoming is None:
            return None
        if self._renderer is None:
            model = self.task.backend.simulator().model
            self._renderer = OffscreenRenderer(model, *self._size)
        if self._played is None:
            state = initial_ball_states(self._renderer.model, self._incoming.balls)[0]
            return annotate(self._renderer.render_state(state), ["incoming ball"], (230, 230, 230))
        result, info = self._played
        when = info["hit_time"]
        if not np.isfinite(when):
            when = self._incoming.stimulus.time[0]
        when = float(np.clip(when if np.isfinite(when) else 0.5, 0.0, EPISODE_HORIZON))
        j = int(np.argmin(np.abs(result.times - when)))
        colour = (60, 220, 90) if info["label"] == Outcome.RETURNED else (240, 80, 60)
        caption = [f"{info['outcome']} ({info['primitive']})"]
        return annotate(self._renderer.render_state(result.states[0, j]), caption, colour)

    def close(self) -> None:
        """Release the simulator and the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.task.close()
        super().close()


class PrimitiveSelectionVectorEnv(VectorEnv):
    """N selection environments stepped together: one ``step`` plays N balls in one batch.

    Batch b after ``reset(seed=s)`` (b = 0 at the reset, then one per ``step``) draws its balls
    from ``numpy.random.default_rng([s, b])`` and rows ``b·N …`` of a balls file, exactly as
    ``tabletennis evaluate --seed s --batch-size N`` draws its batch b; ``sampling_rng`` is that
    generator after the draw, so a policy that samples its actions from it
    (``GatingPolicy.sample``'s draws: ``reps.softmax.sample_categorical``) chooses what
    ``evaluate`` chooses. Every sub-environment's episode ends at every step, and the
    environment resets them within that step (``AutoresetMode.SAME_STEP``): the observations
    returned are the next batch's, the ``info`` holds the next batch's stimulus, and
    ``info["final_info"]`` holds the outcomes of the balls just played (``info["final_obs"]``
    their features), as Gymnasium's ``SyncVectorEnv`` does in that mode.

    Args:
        num_envs: balls per step (default 250, ``evaluate``'s batch size).
        launcher: launcher preset of the balls.
        balls_file: ball-states file used in file order instead.
        library: primitive library (object or file).
        generalize: adapt each primitive to its predicted ball.
        threads: simulation threads (default one per core).
        render_mode: None (vector rendering is not supported).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = DEFAULT_BATCH_SIZE,
        launcher: str = "default",
        balls_file: str | os.PathLike | None = None,
        library: PrimitiveLibrary | str | os.PathLike | None = None,
        generalize: bool = True,
        threads: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if render_mode is not None:
            raise ValueError("the vector selection environment does not render")
        self.task = SelectionTask(launcher, balls_file, library, generalize, threads=threads)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.single_observation_space = feature_space(self.task.features)
        self.single_action_space = spaces.Discrete(len(self.task.library))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.sampling_rng: np.random.Generator | None = None
        self._seed: int | None = None
        self._batch = 0
        self._incoming: IncomingBalls | None = None
        self._obs: np.ndarray | None = None

    def _draw(self) -> dict[str, np.ndarray]:
        self.sampling_rng = np.random.default_rng([self._seed, self._batch])
        self._incoming, self._obs = self.task.draw(
            self._batch * self.num_envs, self.num_envs, self.sampling_rng
        )
        return self.task.stimulus_info(self._incoming)

    @property
    def incoming(self) -> IncomingBalls | None:
        """The balls (and their stimulus) of the current batch."""
        return self._incoming

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw batch 0 of seed ``seed`` (None: a seed from the environment's generator)."""
        super().reset(seed=seed)
        self._seed = int(seed) if seed is not None else int(self.np_random.integers(2**32))
        self._batch = 0
        info = self._draw()
        return self._obs.copy(), info

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Play the batch with ``actions`` (N,) and draw the next one (same-step autoreset)."""
        if self._incoming is None:
            raise RuntimeError("call reset() before step()")
        a = self.task.check_actions(actions, self.num_envs)
        result = self.task.play(self._incoming, a)
        final_info = self.task.outcome_info(result, a)
        final_obs = self._obs
        rewards = np.asarray(result.outcomes.reward, dtype=np.float64)
        self._batch += 1
        info: dict[str, Any] = self._draw()
        done = np.ones(self.num_envs, dtype=bool)
        info.update(
            {
                "final_obs": final_obs,
                "_final_obs": done,
                "final_info": final_info,
                "_final_info": done.copy(),
            }  # fmt: skip
        )
        terminations = np.ones(self.num_envs, dtype=bool)
        truncations = np.zeros(self.num_envs, dtype=bool)
        return self._obs.copy(), rewards, terminations, truncations, info

    def close_extras(self, **kwargs: Any) -> None:
        """Release the simulator."""
        self.task.close()


class StrikeEnv(gymnasium.Env):
    """``tabletennis/Strike-v0``: drive the arm's joint position targets at 100 Hz.

    Args:
        launcher: launcher preset of the balls.
        control_timestep: seconds per action (a multiple of the 1 ms physics step).
        render_mode: None or ``"rgb_array"``.
        width: frame width of ``render``.
        height: frame height of ``render``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1.0 / CONTROL_TIMESTEP)}

    def __init__(
        self,
        launcher: str = "default",
        control_timestep: float = CONTROL_TIMESTEP,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 360,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        BallSource(launcher).check()
        self._env = make_environment(preset=launcher, seed=0, control_timestep=control_timestep)
        self.render_mode = render_mode
        if control_timestep != CONTROL_TIMESTEP:
            self.metadata = {**self.metadata, "render_fps": round(1.0 / control_timestep)}
        spec = self._env.action_spec()
        self.action_space = spaces.Box(
            np.asarray(spec.minimum, dtype=np.float64),
            np.asarray(spec.maximum, dtype=np.float64),
            dtype=np.float64,
        )
        self.observation_space = spaces.Dict(
            {
                name: spaces.Box(-np.inf, np.inf, shape=s.shape, dtype=np.float64)
                for name, s in self._env.observation_spec().items()
            }
        )
        self._size = (width, height)
        self._renderer: OffscreenRenderer | None = None

    @staticmethod
    def _observation(timestep: Any) -> dict[str, np.ndarray]:
        return {k: np.array(v, dtype=np.float64) for k, v in timestep.observation.items()}

    def _info(self) -> dict[str, Any]:
        outcome = self._env.task.outcome
        return {"outcome": outcome.name if outcome is not None else None}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The arm at home and a new ball (drawn from the environment's generator)."""
        super().reset(seed=seed)
        self._env.task.reseed(int(self.np_random.integers(2**31 - 1)))
        timestep = self._env.reset()
        return self._observation(timestep), self._info()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Hold the joint targets ``action`` for one control period."""
        action = np.asarray(action, dtype=np.float64).reshape(self.action_space.shape)
        timestep = self._env.step(np.clip(action, self.action_space.low, self.action_space.high))
        terminated = bool(timestep.last())
        return (
            self._observation(timestep),
            float(timestep.reward or 0.0),
            terminated,
            False,
            (self._info()),
        )

    def render(self) -> np.ndarray | None:
        """The current frame of the scene."""
        if self.render_mode != "rgb_array":
            return None
        physics = self._env.physics
        if self._renderer is None:
            self._renderer = OffscreenRenderer(physics.model.ptr, *self._size)
        return self._renderer.render(physics.data.ptr)

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


def register_environments() -> None:
    """Register the ids with Gymnasium (done on import; registering twice is a no-op)."""
    entries = {
        SELECTION_ID: dict(
            entry_point="tabletennis.envs.gym:PrimitiveSelectionEnv",
            vector_entry_point="tabletennis.envs.gym:PrimitiveSelectionVectorEnv",
        ),
        STRIKE_ID: dict(entry_point="tabletennis.envs.gym:StrikeEnv"),
    }
    for env_id, kwargs in entries.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, **kwargs)


register_environments()
