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
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from tabletennis.base.processes import die_with_parent
from tabletennis.physics.balls import BallStates
from tabletennis.physics.outcomes import EpisodeOutcomes
from tabletennis.physics.profiles import DEFAULT_PROFILE, get_profile
from tabletennis.physics.runtime import default_threads
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.primitives.library import PrimitiveLibrary
from tabletennis.runs.episodes import play_episodes
from tabletennis.runs.options import DEFAULT_OPTIONS, EpisodeOptions
from tabletennis.stimulus.types import Stimulus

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
        options: EpisodeOptions = DEFAULT_OPTIONS,
        progress: Progress | None = None,
    ) -> list[EpisodeOutcomes]:
        """Simulate every batch; returns one ``EpisodeOutcomes`` per batch, in order.

        ``options`` say how (``simulate_episodes``); ``progress(done, len(batches), {})`` is
        called as batches complete (in any order).
        """
        ...

    def close(self) -> None:
        """Release what the backend holds (simulators, worker processes, a cluster)."""
        ...


class PartsBackend:
    """The ``play_batches`` of every backend: cut batches into parts, run them, reassemble.

    A backend says how large a part may be (``part_size``) and runs parts, reporting each as
    it finishes (``run_parts``); the outcomes are the same whatever the parts and their order.
    """

    def part_size(self, batches: int, episodes: int) -> int | None:
        """The most episodes of one part of a batch of ``episodes`` (None: the whole batch)."""
        return None

    def run_parts(
        self, library: PrimitiveLibrary, parts: Sequence[EpisodeBatch], options: EpisodeOptions
    ) -> Iterator[tuple[int, EpisodeOutcomes]]:
        """Simulate the parts; yields ``(part index, outcomes)`` as each finishes."""
        raise NotImplementedError

    def play_batches(
        self,
        library: PrimitiveLibrary,
        batches: Sequence[EpisodeBatch],
        *,
        options: EpisodeOptions = DEFAULT_OPTIONS,
        progress: Progress | None = None,
    ) -> list[EpisodeOutcomes]:
        """Simulate every batch; returns one ``EpisodeOutcomes`` per batch, in order.

        ``progress(done, len(batches), {})`` is called as batches complete (in any order).
        """
        parts = batch_parts(batches, lambda n: self.part_size(len(batches), n))
        tracker = PartTracker([b for b, _ in parts], len(batches), progress)
        outcomes: list[Any] = [None] * len(parts)
        for i, result in self.run_parts(library, [part for _, part in parts], options):
            outcomes[i] = result
            tracker.finished(i)
        return tracker.gather(outcomes)


class LocalBackend(PartsBackend):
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

    def run_parts(
        self, library: PrimitiveLibrary, parts: Sequence[EpisodeBatch], options: EpisodeOptions
    ) -> Iterator[tuple[int, EpisodeOutcomes]]:
        """Simulate the parts one after another (``tabletennis.runs.episodes.play_episodes``)."""
        for i, part in enumerate(parts):
            yield i, play_part(library, part, options, self.simulator(part.physics))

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


def play_part(
    library: PrimitiveLibrary,
    batch: EpisodeBatch,
    options: EpisodeOptions,
    simulator: BatchSimulator,
) -> EpisodeOutcomes:
    """Play one batch (or part of one) on ``simulator``; every backend's episodes run here."""
    return play_episodes(
        library,
        batch.balls,
        np.asarray(batch.indices),
        stimulus=batch.stimulus,
        simulator=simulator,
        options=options,
    )


def play_batch(
    library: PrimitiveLibrary, batch: EpisodeBatch, options: EpisodeOptions, threads: int
) -> EpisodeOutcomes:
    """Play one batch on this process's simulator; the body of a worker's task.

    Args:
        library: the primitive library.
        batch: the episodes (balls, chosen primitives, predicted stimulus, physics profile).
        options: how the episodes are simulated.
        threads: simulation threads (the CPUs the task holds).

    Returns:
        The batch's ``EpisodeOutcomes``.
    """
    return play_part(library, batch, options, worker_simulator(threads, batch.physics))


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


class ProcessBackend(PartsBackend):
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
                self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=die_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool

    def part_size(self, batches: int, episodes: int) -> int | None:
        """Fewer batches than workers (one per training iteration): share each out."""
        return math.ceil(episodes / self.workers) if batches < self.workers else None

    def run_parts(
        self, library: PrimitiveLibrary, parts: Sequence[EpisodeBatch], options: EpisodeOptions
    ) -> Iterator[tuple[int, EpisodeOutcomes]]:
        """Simulate the parts on the workers; yields each as it finishes."""
        pool = self.pool()
        futures = [
            pool.submit(play_batch, library, part, options, self.threads_per_worker)
            for part in parts
        ]
        index = {future: i for i, future in enumerate(futures)}
        pending = set(futures)
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield index[future], future.result()  # a worker's error is raised here
        except BaseException:
            for future in pending:
                future.cancel()
            raise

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
    options: EpisodeOptions = DEFAULT_OPTIONS,
    progress: Progress | None = None,
) -> EpisodeOutcomes:
    """Play one long list of episodes on ``backend`` in batches; one result.

    For callers whose episodes are already drawn (the oracle: every primitive against every
    ball): the outcomes do not depend on ``options.batch_size`` or the backend.

    Args:
        backend: where the batches run (``LocalBackend``, ``RayBackend``).
        library: the primitive library.
        balls: the N balls (``BallStates``).
        indices: the primitive of each episode (N,).
        stimulus: the balls' predicted hitting-plane crossing (computed per batch when None).
        options: how the episodes are simulated, in batches of ``options.batch_size``; their
            physics profile is ``options.physics`` (None: the default profile).
        progress: ``progress(done_episodes, N, {})`` as batches finish.

    Returns:
        The ``EpisodeOutcomes`` of the N episodes, in order.
    """
    indices = np.asarray(indices)
    n, batch_size = len(indices), options.batch_size
    if n == 0:
        return EpisodeOutcomes.empty()
    physics = get_profile(options.physics).name
    batches = split_batch(EpisodeBatch(balls, indices, stimulus, physics), batch_size)

    def report(done: int, total: int, info: dict) -> None:
        if progress is not None:
            progress(min(n, done * batch_size), n, info)

    results = backend.play_batches(library, batches, options=options, progress=report)
    return EpisodeOutcomes.concatenate(results)
