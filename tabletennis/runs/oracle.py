"""The selection oracle: every primitive against every ball, the ceiling of any gating.

The N × K episodes run through a backend like every other batch of episodes (this process by
default, or Ray workers), in batches, so the result does not depend on where they ran.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from tabletennis.physics.balls import BallStates
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.profiles import DEFAULT_PROFILE, get_profile
from tabletennis.primitives.library import PrimitiveLibrary
from tabletennis.runs.backends import Backend, LocalBackend, Progress, play_split
from tabletennis.runs.options import DEFAULT_OPTIONS, EpisodeOptions
from tabletennis.stimulus.prediction import predict_hitting_plane
from tabletennis.stimulus.types import Stimulus

#: How close an outcome came to a return, best first (for the oracle's failure breakdown).
#: ROBOT_TOUCH ranks above MISS: the robot met the ball, if not with the blade's face.
_CLOSENESS = ("RETURNED", "OUT", "NET", "OWN_HALF", "DOUBLE_TOUCH", "TIMEOUT", "ROBOT_TOUCH",
              "MISS", "ARM_COLLISION", "INVALID")  # fmt: skip
if set(_CLOSENESS) != {o.name for o in Outcome} or len(_CLOSENESS) != len(Outcome):
    raise AssertionError("_CLOSENESS must rank every Outcome once")


@dataclasses.dataclass(frozen=True)
class OracleResult:
    """Every primitive tried against every stimulus.

    Attributes:
        stimuli: Number of incoming balls N.
        primitives: Library size K.
        generalize: Whether the primitives were adapted to the balls.
        success_rate: Fraction of balls that at least one primitive returns (the ceiling).
        random_rate: Mean success over all (ball, primitive) pairs: the expected success of a
            uniformly random choice of primitive.
        failures: Outcome of the best primitive, by label, for the balls nobody returns.
        primitive_success: (K,) success rate of each primitive over all balls.
        labels: (N, K) outcome labels.
        wall_time: Seconds for the whole oracle (planning and simulation).
        physics: The physics profile of the episodes.
    """

    stimuli: int
    primitives: int
    generalize: bool
    success_rate: float
    random_rate: float
    failures: dict
    primitive_success: np.ndarray
    labels: np.ndarray
    wall_time: float
    physics: str = DEFAULT_PROFILE

    def to_dict(self) -> dict:
        """JSON-serialisable summary (without the label matrix)."""
        return {
            "stimuli": self.stimuli,
            "primitives": self.primitives,
            "generalize": self.generalize,
            "success_rate": self.success_rate,
            "random_rate": self.random_rate,
            "failures": self.failures,
            "primitive_success": [float(x) for x in self.primitive_success],
            "wall_time": self.wall_time,
            "physics": self.physics,
        }


def oracle(
    library: PrimitiveLibrary,
    balls: BallStates,
    *,
    stimulus: Stimulus | None = None,
    backend: Backend | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
    progress: Progress | None = None,
) -> OracleResult:
    """Try every primitive of the library against every ball (the ceiling of selection).

    Args:
        library: The primitive library (K primitives).
        balls: N balls at launch; N * K episodes are simulated.
        stimulus: The balls' hitting-plane prediction (predicted here when not given).
        backend: Where the episodes run (default: a ``LocalBackend`` of this process, closed
            afterwards); the outcomes are the same on every backend.
        options: How the episodes are simulated (``generalize``: adapt each primitive to each
            predicted ball; the physics profile of the prediction, aiming and simulation;
            ``full_horizon``; ``batch_size``).
        progress: Optional callback ``progress(done, total, info)`` over the N * K episodes.
    """
    start = time.perf_counter()
    physics = get_profile(options.physics).name
    if stimulus is None:
        stimulus = predict_hitting_plane(balls, physics=physics)
    n, k = len(balls), len(library)
    rows = np.repeat(np.arange(n), k)
    indices = np.tile(np.arange(k), n)
    own = backend is None
    backend = LocalBackend() if own else backend
    try:
        outcomes = play_split(
            backend,
            library,
            balls.subset(rows),
            indices,
            stimulus=stimulus.subset(rows),
            options=options.replace(physics=physics),
            progress=progress,
        )
    finally:
        if own:
            backend.close()
    labels = outcomes.label.reshape(n, k)
    returned = labels == Outcome.RETURNED
    rank = np.empty(len(Outcome), dtype=int)
    for r, name in enumerate(_CLOSENESS):
        rank[Outcome[name]] = r
    dist = np.nan_to_num(outcomes.min_paddle_distance.reshape(n, k), nan=np.inf)
    score = rank[labels] * 10.0 + np.minimum(dist, 1.0)
    best = labels[np.arange(n), score.argmin(axis=1)]
    failed = ~returned.any(axis=1)
    values, counts = np.unique(best[failed], return_counts=True)
    failures = {Outcome(v).name: int(c) for v, c in zip(values, counts, strict=True)}
    return OracleResult(
        stimuli=n,
        primitives=k,
        generalize=options.generalize,
        success_rate=float(returned.any(axis=1).mean()) if n else 0.0,
        random_rate=float(returned.mean()) if n else 0.0,
        failures=failures,
        primitive_success=returned.mean(axis=0) if n else np.zeros(k),
        labels=labels,
        wall_time=time.perf_counter() - start,
        physics=physics,
    )
