"""Where batches of episodes run: in this process, in worker processes, or on Ray.

Evaluation and training draw every random number (serves, primitive choices) in the calling
process, from ``numpy.random.default_rng([seed, ..., batch])``, and hand the backend finished
``EpisodeBatch`` jobs (balls, chosen primitives, predicted stimulus). A backend only simulates,
so results do not depend on which backend ran them, how many threads or processes it used or
how it split the work.

- ``LocalBackend`` plays the batches in this process; MuJoCo's rollouts use one thread per core,
  but stroke planning and the decisive simulation's checks between segments are Python, which
  runs on one core.
- ``ProcessBackend`` plays them in worker processes on this machine, one single-threaded
  simulator each, splitting a batch between the workers when there are fewer batches than
  workers: all of the pipeline after the draw runs on every core.
- ``tabletennis.runs.ray_backend.RayBackend`` sends them to a Ray cluster.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from tabletennis.runs.episodes import play_episodes
from tabletennis.physics.balls import BallStates
from tabletennis.stimulus.types import Stimulus
from tabletennis.physics.outcomes import EpisodeOutcomes
from tabletennis.physics.profiles import DEFAULT_PROFILE
from tabletennis.physics.runtime import default_threads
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
        """Simulate the batches one after another with ``tabletennis.runs.episodes.play_episodes``."""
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


# One simulator per worker process, thread count and physics profile, reused by its tasks
# (worker processes of ``ProcessBackend`` and of the Ray backend).
_WORKER_SIMULATORS: dict[tuple[int, str], BatchSimulator] = {}


def worker_simulator(threads: int, physics: str) -> BatchSimulator:
    """This process's ``BatchSimulator`` with ``threads`` threads under a physics profile."""
    sim = _WORKER_SIMULATORS.get((threads, physics))
    if sim is None:
        sim = BatchSimulator(nthread=threads, physics=physics)
        _WORKER_SIMULATORS[(threads, physics)] = sim
    return sim


def play_batch(
    library: PrimitiveLibrary,
    batch: EpisodeBatch,
    generalize: bool,
    threads: int,
    full_horizon: bool = False,
) -> EpisodeOutcomes:
    """Play one batch on this process's simulator; the body of a worker's task.

    Args:
        library: the primitive library.
        batch: the episodes (balls, chosen primitives, predicted stimulus, physics profile).
        generalize: adapt the chosen primitives to the predicted balls.
        threads: simulation threads (the CPUs the task holds).
        full_horizon: simulate every episode's whole horizon (the reference).

    Returns:
        The batch's ``EpisodeOutcomes``.
    """
    return play_episodes(
        library,
        batch.balls,
        np.asarray(batch.indices),
        stimulus=batch.stimulus,
        generalize=generalize,
        simulator=worker_simulator(threads, batch.physics),
        full_horizon=full_horizon,
    )


def split_batch(batch: EpisodeBatch, size: int | None) -> list[EpisodeBatch]:
    """Consecutive slices of at most ``size`` episodes (the batch itself when ``size`` is None)."""
    n = len(batch.indices)
    if size is None or n <= size:
        return [batch]
    parts = []
    for lo in range(0, n, size):
        sl = slice(lo, min(lo + size, n))
        stimulus = None if batch.stimulus is None else batch.stimulus.subset(sl)
        indices = np.asarray(batch.indices)[sl]
        parts.append(EpisodeBatch(batch.balls.subset(sl), indices, stimulus, batch.physics))
    return parts


def batch_parts(
    batches: Sequence[EpisodeBatch], part_size: Callable[[int], int | None]
) -> list[tuple[int, EpisodeBatch]]:
    """Every batch's consecutive parts, in order, each with the index of its batch.

    A batch of n episodes is cut into parts of at most ``part_size(n)`` (None: kept whole).
    """
    return [
        (b, part)
        for b, batch in enumerate(batches)
        for part in split_batch(batch, part_size(len(batch.indices)))
    ]


class PartTracker:
    """Reports each batch when its last part finishes, and reassembles the parts' outcomes.

    Args:
        owner: the batch of each part (``owner[i]``: part i's), as ``batch_parts`` gives them.
        batches: how many batches.
        progress: ``progress(done, batches, {})`` as batches complete (in any order).
    """

    def __init__(self, owner: Sequence[int], batches: int, progress: Progress | None) -> None:
        self.owner, self.batches, self.progress = list(owner), batches, progress
        self.remaining = np.bincount(self.owner, minlength=batches) if owner else np.zeros(0, int)
        self.done = 0

    def finished(self, part: int) -> None:
        """Part ``part`` has finished."""
        b = self.owner[part]
        self.remaining[b] -= 1
        if self.remaining[b] == 0:
            self.done += 1
            if self.progress is not None:
                self.progress(self.done, self.batches, {})

    def gather(self, parts: Sequence[EpisodeOutcomes]) -> list[EpisodeOutcomes]:
        """One ``EpisodeOutcomes`` per batch, in order, from the parts' (in part order)."""
        results: list[list[EpisodeOutcomes]] = [[] for _ in range(self.batches)]
        for b, part in zip(self.owner, parts, strict=True):
            results[b].append(part)
        return [r[0] if len(r) == 1 else EpisodeOutcomes.concatenate(r) for r in results]


class ProcessBackend:
    """Plays batches in worker processes on this machine (``spawn``ed once, then reused).

    Each worker plays whole batches, or slices of them when a round has fewer batches than
    workers (training's one batch per iteration), on its own single-threaded simulator, so the
    Python of stroke planning and of the decisive simulation runs on every core, not only the
    rollouts. The results are ``LocalBackend``'s, bit for bit. A worker's start-up (imports and
    the paddle-contact fit, a few seconds) is paid once per backend. The workers are
    ``spawn``ed, so a script that uses this backend needs the ``if __name__ == "__main__":``
    guard around its entry point (as every ``multiprocessing`` program started by spawn does).

    Args:
        workers: worker processes (None: one per core).
        threads_per_worker: simulation threads of each worker's simulator.
    """

    def __init__(self, workers: int | None = None, threads_per_worker: int = 1) -> None:
        self.workers = default_threads() if workers is None else int(workers)
        if self.workers < 1 or threads_per_worker < 1:
            raise ValueError(
                f"workers and threads_per_worker must be >= 1, got {workers}, {threads_per_worker}"
            )
        self.threads_per_worker = int(threads_per_worker)
        self._pool: ProcessPoolExecutor | None = None

    @property
    def batches_per_round(self) -> int:
        """Batches to hand over at once: two per worker keep every worker busy."""
        return 2 * self.workers

    def pool(self) -> ProcessPoolExecutor:
        """The (lazily started) pool of worker processes."""
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn")
            )
        return self._pool

    def play_batches(
        self,
        library: PrimitiveLibrary,
        batches: Sequence[EpisodeBatch],
        *,
        generalize: bool = True,
        full_horizon: bool = False,
        progress: Progress | None = None,
    ) -> list[EpisodeOutcomes]:
        """Simulate every batch on the workers; one ``EpisodeOutcomes`` per batch, in order.

        ``progress(done, len(batches), {})`` is called as batches complete (in any order).
        """
        pool = self.pool()
        split = len(batches) < self.workers  # one batch per iteration: share it out
        parts = batch_parts(batches, lambda n: math.ceil(n / self.workers) if split else None)
        args = (generalize, self.threads_per_worker, full_horizon)
        futures = [pool.submit(play_batch, library, part, *args) for _, part in parts]
        tracker = PartTracker([b for b, _ in parts], len(batches), progress)
        index = {future: i for i, future in enumerate(futures)}
        pending = set(futures)
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    future.result()  # raise a worker's error here
                    tracker.finished(index[future])
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        return tracker.gather([f.result() for f in futures])

    def close(self) -> None:
        """Stop the worker processes (a later batch starts new ones)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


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
    if n == 0:
        return EpisodeOutcomes.empty()
    batches = split_batch(EpisodeBatch(balls, indices, stimulus, physics), batch_size)

    def report(done: int, total: int, info: dict) -> None:
        if progress is not None:
            progress(min(n, done * batch_size), n, info)

    results = backend.play_batches(
        library, batches, generalize=generalize, full_horizon=full_horizon, progress=report
    )
    return EpisodeOutcomes.concatenate(results)
