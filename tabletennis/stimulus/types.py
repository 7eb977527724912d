"""What the gating sees of a ball: its predicted crossing of the hitting plane.

``Stimulus`` is the predicted crossing of the hitting plane by each ball (what the gating
sees); ``IncomingBalls`` keeps balls at launch and their stimuli together, as the launcher
returns them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from tabletennis.physics.balls import BallFlight, BallStates
from tabletennis.physics.constants import HITTING_REGION_Y, HITTING_REGION_Z, MAX_ARRIVAL_TIME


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
