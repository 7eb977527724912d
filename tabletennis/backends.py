"""Where batches of episodes run: ``LocalBackend`` plays them in this process.

Evaluation and training draw every random number (serves, primitive choices) in the calling
process, from ``numpy.random.default_rng([seed, ..., batch])``, and hand the backend finished
``EpisodeBatch`` jobs (balls, chosen primitives, predicted stimulus). A backend only simulates,
so results do not depend on which backend ran them, how many threads it used or how it chunked
the work. A Ray backend offers the same ``play_batches`` method.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tabletennis.episodes import play_episodes
from tabletennis.physics.balls import BallStates, Stimulus
from tabletennis.physics.outcomes import EpisodeOutcomes
from tabletennis.physics.profiles import DEFAULT_PROFILE
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.primitives.library import PrimitiveLibrary

Progress = Callable[[int, int, dict], None]


@dataclass(frozen=True)
class EpisodeBatch:
    """One batch of episodes to simulate.

    Attributes:
        balls: the launched balls (N rows).
        indices: the primitive chosen for each ball, (N,) int.
        stimulus: the predicted hitting-plane crossing of the balls, if known.
        physics: the physics profile to simulate them under (the one they were predicted
            under).
    """

    balls: BallStates
    indices: np.ndarray
    stimulus: Stimulus | None = None
    physics: str = DEFAULT_PROFILE


class Backend(Protocol):
    """What evaluation and training need from a backend."""

    def play_batches(
        self,
        library: PrimitiveLibrary,
        batches: Sequence[EpisodeBatch],
        *,
        generalize: bool = True,
        full_horizon: bool = False,
        progress: Progress | None = None,
    ) -> list[EpisodeOutcomes]:
        """Simulate every batch; returns one ``EpisodeOutcomes`` per batch, in order.

        ``full_horizon`` simulates every episode's whole horizon in the full scene (the
        reference) instead of only the steps that decide it (``simulate_episodes``).
        """
        ...


class LocalBackend:
    """Plays batches in this process with reusable ``BatchSimulator``s (threads per core).

    Args:
        threads: simulation threads (None: the simulator's default, one per core).
    """

    def __init__(self, threads: int | None = None) -> None:
        self.threads = threads
        self._simulators: dict[str, BatchSimulator] = {}

    def simulator(self, physics: str = DEFAULT_PROFILE) -> BatchSimulator:
        """The (lazily built) batched simulator of a physics profile, shared by its batches."""
        if physics not in self._simulators:
            kwargs = {} if self.threads is None else {"nthread": self.threads}
            self._simulators[physics] = BatchSimulator(physics=physics, **kwargs)
        return self._simulators[physics]

    def play_batches(
        self,
        library: PrimitiveLibrary,
        batches: Sequence[EpisodeBatch],
        *,
        generalize: bool = True,
        full_horizon: bool = False,
        progress: Progress | None = None,
    ) -> list[EpisodeOutcomes]:
        """Simulate the batches one after another with ``tabletennis.episodes.play_episodes``."""
        results = []
        for done, batch in enumerate(batches, start=1):
            results.append(
                play_episodes(
                    library,
                    batch.balls,
                    np.asarray(batch.indices),
                    stimulus=batch.stimulus,
                    generalize=generalize,
                    simulator=self.simulator(batch.physics),
                    full_horizon=full_horizon,
                )
            )
            if progress is not None:
                progress(done, len(batches), {})
        return results

    def close(self) -> None:
        """Release the simulators' thread pools (a later batch builds a new one)."""
        for simulator in self._simulators.values():
            simulator.close()
        self._simulators.clear()


def play_split(
    backend: Backend,
    library: PrimitiveLibrary,
    balls: BallStates,
    indices: np.ndarray,
    *,
    stimulus: Stimulus | None = None,
    generalize: bool = True,
    batch_size: int = 256,
    physics: str = DEFAULT_PROFILE,
    full_horizon: bool = False,
    progress: Progress | None = None,
) -> EpisodeOutcomes:
    """Play one long list of episodes on ``backend`` in batches of ``batch_size``; one result.

    For callers whose episodes are already drawn (the oracle: every primitive against every
    ball): the outcomes do not depend on ``batch_size`` or the backend.

    Args:
        backend: where the batches run (``LocalBackend``, ``RayBackend``).
        library: the primitive library.
        balls: the N balls (``BallStates``).
        indices: the primitive of each episode (N,).
        stimulus: the balls' predicted hitting-plane crossing (computed per batch when None).
        generalize: adapt the primitives to the predicted balls.
        batch_size: episodes per batch (> 0).
        physics: the physics profile of the episodes.
        full_horizon: simulate every episode's whole horizon (the reference).
        progress: ``progress(done_episodes, N, {})`` as batches finish.

    Returns:
        The ``EpisodeOutcomes`` of the N episodes, in order.
    """
    if batch_size <= 0:
        raise ValueError(f"batch_size must be positive, got {batch_size}")
    indices = np.asarray(indices)
    n = len(indices)
    batches = []
    for lo in range(0, n, batch_size):
        sl = slice(lo, min(lo + batch_size, n))
        part = None if stimulus is None else stimulus.subset(sl)
        batches.append(EpisodeBatch(balls.subset(sl), indices[sl], part, physics))

    def report(done: int, total: int, info: dict) -> None:
        if progress is not None:
            progress(min(n, done * batch_size), n, info)

    results = backend.play_batches(
        library, batches, generalize=generalize, full_horizon=full_horizon, progress=report
    )
    return EpisodeOutcomes.concatenate(results) if results else EpisodeOutcomes.empty()
