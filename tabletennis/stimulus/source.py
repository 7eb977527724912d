"""Where a run's incoming balls come from: a launcher preset, or a ball-states file in order.

``BallSource.draw`` returns the balls with their predicted hitting-plane crossing
(``IncomingBalls``), so that nothing downstream predicts them again.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tabletennis.base.errors import UsageError, warn
from tabletennis.physics.balls import BallStates
from tabletennis.physics.profiles import DEFAULT_PROFILE, PROFILES
from tabletennis.stimulus.launcher import PRESETS, launch
from tabletennis.stimulus.prediction import predict_hitting_plane
from tabletennis.stimulus.rally import load_ball_states
from tabletennis.stimulus.types import IncomingBalls


@functools.lru_cache(maxsize=4)
def _load_balls(path: str) -> BallStates:
    return load_ball_states(path)


@dataclass(frozen=True)
class BallSource:
    """The incoming balls: a launcher preset, or ball states from a file used in file order.

    Attributes:
        launcher: name of a ``tabletennis.stimulus.launcher.PRESETS`` entry (ignored with
            ``balls_file``).
        balls_file: JSON file of ball states (the format of the shipped rally balls);
            episodes beyond its length wrap around to its start.
        physics: the physics profile under which the balls are accepted and predicted
            (``tabletennis.physics.profiles.PROFILES``).
    """

    launcher: str = "default"
    balls_file: str | None = None
    physics: str = DEFAULT_PROFILE

    def describe(self) -> str:
        """A short label: 'launcher:NAME' or 'balls:FILE'."""
        return f"balls:{self.balls_file}" if self.balls_file else f"launcher:{self.launcher}"

    def check(self) -> None:
        """Raise UsageError for an unknown preset, profile or an unreadable balls file."""
        if self.physics not in PROFILES:
            raise UsageError(
                f"unknown physics profile {self.physics!r}; known: {', '.join(PROFILES)}"
            )
        if self.balls_file:
            if not Path(self.balls_file).is_file():
                raise UsageError(f"balls file {self.balls_file} does not exist")
            balls = _load_balls(str(self.balls_file))
            away = int(np.sum(~(balls.velocity[:, 0] > 0)))
            if away:
                warn(
                    f"{away} of {len(balls.velocity)} balls in {self.balls_file} fly away from "
                    "the robot (they count as misses)"
                )
        elif self.launcher not in PRESETS:
            raise UsageError(
                f"unknown launcher preset {self.launcher!r}; known: {', '.join(PRESETS)}"
            )

    def draw(self, start: int, n: int, rng: np.random.Generator) -> IncomingBalls:
        """``n`` balls and their stimulus: launched, or file rows ``start`` on (wrapping)."""
        if self.balls_file:
            balls = _load_balls(str(self.balls_file))
            rows = balls.subset((start + np.arange(n)) % len(balls))
            return IncomingBalls(rows, predict_hitting_plane(rows, physics=self.physics))
        return launch(self.launcher, n, rng, self.physics)
