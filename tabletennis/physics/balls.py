"""The ball's physical data shapes: launch states, simulated flights and MuJoCo physics states.

``BallStates`` are balls at launch (t = 0) in the world frame; ``BallFlight`` is a simulated
ball-only flight; ``initial_ball_states`` packs balls into MuJoCo physics states. What the
gating sees of a ball (its predicted crossing of the hitting plane) is
``tabletennis.stimulus.types``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from tabletennis.physics import scene


@dataclasses.dataclass(frozen=True)
class BallStates:
    """Ball states at launch (t = 0) in the world frame.

    Attributes:
        position: (N, 3) m.
        velocity: (N, 3) m/s.
        spin: (N, 3) angular velocity, rad/s.
    """

    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "spin"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim != 2 or value.shape[1] != 3:
                raise ValueError(f"BallStates.{name} must have shape (N, 3), got {value.shape}")
            object.__setattr__(self, name, value)
        if not self.position.shape[0] == self.velocity.shape[0] == self.spin.shape[0]:
            raise ValueError("BallStates arrays differ in length")

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> BallStates:
        """The balls ``idx`` (an index array, a mask or a slice)."""
        return BallStates(self.position[idx], self.velocity[idx], self.spin[idx])

    @classmethod
    def concatenate(cls, parts: Sequence[BallStates]) -> BallStates:
        """Join several sets of balls, in order."""
        if not parts:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
        return cls(
            np.concatenate([p.position for p in parts]),
            np.concatenate([p.velocity for p in parts]),
            np.concatenate([p.spin for p in parts]),
        )


def world_spin(quaternion: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World-frame spins (N, 3) of balls with orientations ``quaternion`` (N, 4, w x y z).

    A free joint's ``qvel`` holds the angular velocity ``local`` (N, 3) in the ball's own frame.
    """
    w, q = quaternion[:, :1], quaternion[:, 1:]
    t = 2.0 * np.cross(q, local)
    return local + w * t + np.cross(q, t)


#: Steps between the kept states of a predicted ball flight (``BallFlight.states``).
FLIGHT_STRIDE = 8


@dataclasses.dataclass(frozen=True)
class BallFlight:
    """The ball-only flight that the hitting-plane prediction simulated, kept for the simulator.

    Row ``j`` of ``states`` is the ball at step ``j * FLIGHT_STRIDE`` (time ``j * FLIGHT_STRIDE
    * TIMESTEP``); the simulator starts an episode's full-scene rollout from one of them instead
    of simulating the free flight again (``tabletennis.physics.simulator``).

    Attributes:
        states: (N, J, 13) ball ``qpos`` (7) and ``qvel`` (6) at every ``FLIGHT_STRIDE``-th
            step (NaN where the prediction stopped simulating the ball).
        free: (N, J) bool: the step from that state has no ball contact, so a rollout started
            there continues the flight bit for bit (no warm start matters).
        contacts: (N, 4, S) bool: the ball touches the robot's half, the opponent's half, the net
            or the floor in the step from state s (the sensor rows of the ball-only rollout).
    """

    states: np.ndarray
    free: np.ndarray
    contacts: np.ndarray

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> BallFlight:
        """The flights ``idx``."""
        return BallFlight(self.states[idx], self.free[idx], self.contacts[idx])

    @classmethod
    def concatenate(cls, parts: Sequence[BallFlight]) -> BallFlight:
        """Join several flights, in order (padded to the longest)."""
        j = max(p.states.shape[1] for p in parts)
        s = max(p.contacts.shape[2] for p in parts)
        states = [np.pad(p.states, ((0, 0), (0, j - p.states.shape[1]), (0, 0)),
                         constant_values=np.nan) for p in parts]  # fmt: skip
        free = [np.pad(p.free, ((0, 0), (0, j - p.free.shape[1]))) for p in parts]
        contacts = [
            np.pad(p.contacts, ((0, 0), (0, 0), (0, s - p.contacts.shape[2]))) for p in parts
        ]
        return cls(np.concatenate(states), np.concatenate(free), np.concatenate(contacts))


def initial_ball_states(model: mujoco.MjModel, balls: BallStates) -> np.ndarray:
    """Full physics states (N, nstate): the model's ``home`` keyframe with the balls set.

    The ball's orientation is the identity, so its angular velocity (local frame in qvel) is
    the world-frame spin.
    """
    qpos_idx, qvel_idx = scene.ball_state_indices(model)
    states = np.repeat(scene.home_state(model)[None, :], len(balls), axis=0)
    states[:, qpos_idx[:3]] = balls.position
    states[:, qpos_idx[3:]] = (1.0, 0.0, 0.0, 0.0)
    states[:, qvel_idx[:3]] = balls.velocity
    states[:, qvel_idx[3:]] = balls.spin
    return states
