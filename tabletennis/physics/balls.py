"""The ball's data shapes: launch states, the predicted hitting-plane crossing, physics states.

``BallStates`` are balls at launch (t = 0) in the world frame; ``Stimulus`` is their predicted
crossing of the hitting plane (what the gating sees); ``IncomingBalls`` keeps the two together,
as the launcher returns them; ``initial_ball_states`` packs balls into MuJoCo physics states.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import mujoco
import numpy as np

from tabletennis.physics import scene
from tabletennis.physics.constants import HITTING_REGION_Y, HITTING_REGION_Z, MAX_ARRIVAL_TIME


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


@dataclasses.dataclass(frozen=True)
class Stimulus:
    """The predicted crossing of the hitting plane ``x = HITTING_PLANE_X`` by each ball.

    Attributes:
        position: (N, 3) ball position at the crossing (x = HITTING_PLANE_X).
        velocity: (N, 3) ball velocity at the crossing.
        time: (N,) seconds after launch.
        valid: (N,) bool: the ball bounced once on the robot's half, touched nothing else, and
            crossed the plane within the prediction horizon (other fields are NaN where false).
        flight: the ball-only flight behind the prediction (None: not kept); it is physics, not
            something the policy sees.
    """

    position: np.ndarray
    velocity: np.ndarray
    time: np.ndarray
    valid: np.ndarray
    flight: BallFlight | None = dataclasses.field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> Stimulus:
        """The stimuli ``idx``."""
        flight = None if self.flight is None else self.flight.subset(idx)
        return Stimulus(
            self.position[idx], self.velocity[idx], self.time[idx], self.valid[idx], flight
        )

    @classmethod
    def concatenate(cls, parts: Sequence[Stimulus]) -> Stimulus:
        """Join several stimuli, in order (the flights too when every part has one)."""
        flights = [p.flight for p in parts]
        keep = bool(parts) and all(f is not None for f in flights)
        return cls(
            np.concatenate([p.position for p in parts]),
            np.concatenate([p.velocity for p in parts]),
            np.concatenate([p.time for p in parts]),
            np.concatenate([p.valid for p in parts]),
            BallFlight.concatenate(flights) if keep else None,
        )

    def in_region(self) -> np.ndarray:
        """(N,) bool: valid and inside the hitting region (y, z) by MAX_ARRIVAL_TIME."""
        y, z = self.position[:, 1], self.position[:, 2]
        with np.errstate(invalid="ignore"):
            return (
                self.valid
                & (y >= HITTING_REGION_Y[0])
                & (y <= HITTING_REGION_Y[1])
                & (z >= HITTING_REGION_Z[0])
                & (z <= HITTING_REGION_Z[1])
                & (self.time <= MAX_ARRIVAL_TIME)
            )


@dataclasses.dataclass(frozen=True)
class IncomingBalls:
    """Balls at launch with their predicted hitting-plane crossing (row n belongs to ball n).

    Attributes:
        balls: the N balls at launch.
        stimulus: their predicted crossing of the hitting plane.
    """

    balls: BallStates
    stimulus: Stimulus

    def __post_init__(self) -> None:
        if len(self.balls) != len(self.stimulus):
            raise ValueError(f"{len(self.balls)} balls with {len(self.stimulus)} stimuli")

    def __len__(self) -> int:
        return len(self.balls)

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> IncomingBalls:
        """The balls ``idx`` with their stimuli."""
        return IncomingBalls(self.balls.subset(idx), self.stimulus.subset(idx))

    @classmethod
    def concatenate(cls, parts: Sequence[IncomingBalls]) -> IncomingBalls:
        """Join several sets, in order."""
        return cls(
            BallStates.concatenate([p.balls for p in parts]),
            Stimulus.concatenate([p.stimulus for p in parts]),
        )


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
