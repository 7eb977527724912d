"""Headless evaluation of a gating policy: success rate with a Wilson interval, per batch.

Episodes are grouped into batches of ``batch_size``; batch b of an evaluation with seed s draws
its serves and its primitive choices from ``numpy.random.default_rng([s, b])`` (training uses
``[s, iteration, b]``), so the result does not depend on the backend, its threads or chunking.
``play_policy`` is the one place where a policy meets the simulator; ``evaluate`` and
``tabletennis.learning.training`` both use it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tabletennis.base.defaults import DEFAULT_BATCH_SIZE as DEFAULT_BATCH_SIZE  # re-exported
from tabletennis.physics.outcomes import EpisodeOutcomes
from tabletennis.policy.gating import GatingPolicy
from tabletennis.primitives.library import PrimitiveLibrary, default_library
from tabletennis.runs.backends import Backend, EpisodeBatch, LocalBackend
from tabletennis.runs.options import DEFAULT_OPTIONS, EpisodeDraw, EpisodeOptions
from tabletennis.stimulus.source import BallSource

#: Batches handed to the backend at a time (progress is reported after each round), unless the
#: backend has a ``batches_per_round`` of its own (the Ray backend: two per task slot).
BATCHES_PER_ROUND = 8
Z95 = 1.959963984540054

Progress = Callable[[int, int, dict], None]


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval for a binomial proportion (95% for the default z)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


# ---------------------------------------------------------------------------------------------
# Playing a policy
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlayedEpisodes:
    """Episodes played by a gating policy, concatenated over batches.

    Attributes:
        phi: stimulus features (N, D).
        actions: chosen primitives (N,).
        log_prob: log π(a_n | s_n) under the policy that played them (N,).
        reward: 1.0 for a return, else 0.0 (N,).
        label: outcome label values (N,).
        outcomes: counts per outcome name.
        seconds: wall-clock time spent simulating.
    """

    phi: np.ndarray = field(repr=False)
    actions: np.ndarray = field(repr=False)
    log_prob: np.ndarray = field(repr=False)
    reward: np.ndarray = field(repr=False)
    label: np.ndarray = field(repr=False)
    outcomes: dict[str, int]
    seconds: float


def _outcome_counts(outcomes: EpisodeOutcomes) -> dict[str, int]:
    counts = outcomes.counts()
    return {getattr(k, "name", str(k)): int(v) for k, v in counts.items()}


def play_policy(
    policy: GatingPolicy,
    library: PrimitiveLibrary,
    draw: EpisodeDraw,
    *,
    backend: Backend | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
    progress: Progress | None = None,
) -> PlayedEpisodes:
    """Play the episodes of ``draw``: batch b draws from ``default_rng([*draw.seed_key, b])``.

    Args:
        policy: the gating (must belong to ``library``).
        library: the primitive library.
        draw: which episodes: their ball source, count, seed prefix and file offset.
        backend: runs the batches (default ``LocalBackend()``).
        options: how they are played (``options.greedy``: the most probable primitive
            instead of a sample) and simulated, in batches of ``options.batch_size``.
        progress: ``progress(done_episodes, episodes, {"success_rate": …})``.

    Returns:
        The concatenated ``PlayedEpisodes``.
    """
    backend = backend or LocalBackend()
    episodes, batch_size = draw.episodes, options.batch_size
    batches = math.ceil(episodes / batch_size)
    played: list[tuple[np.ndarray, ...]] = []
    counts: dict[str, int] = {}
    seconds, done, returned = 0.0, 0, 0.0
    # a cluster backend asks for more batches at a time to keep every worker busy
    per_round = max(1, int(getattr(backend, "batches_per_round", BATCHES_PER_ROUND)))
    for r0 in range(0, batches, per_round):
        jobs, chosen = [], []
        for b in range(r0, min(r0 + per_round, batches)):
            job, phi, logp = _draw_batch(policy, draw, b, options)
            jobs.append(job)
            chosen.append((phi, job.indices, logp))
        t0 = time.perf_counter()
        results = backend.play_batches(library, jobs, options=options)
        seconds += time.perf_counter() - t0
        for (phi, actions, logp), res in zip(chosen, results, strict=True):
            played.append((phi, actions, logp, np.asarray(res.reward, float), res.label))
            for k, v in _outcome_counts(res).items():
                counts[k] = counts.get(k, 0) + v
        done += sum(len(res.reward) for res in results)
        returned += sum(float(np.sum(res.reward)) for res in results)
        if progress is not None:
            progress(done, episodes, {"success_rate": returned / done})
    phi, actions, log_prob, reward, label = (np.concatenate(c) for c in zip(*played, strict=True))
    return PlayedEpisodes(phi, actions, log_prob, reward, np.asarray(label), counts, seconds)


def _draw_batch(
    policy: GatingPolicy, draw: EpisodeDraw, b: int, options: EpisodeOptions
) -> tuple[EpisodeBatch, np.ndarray, np.ndarray]:
    """Batch ``b`` of ``draw``: its balls and chosen primitives, their features and log π."""
    size = min(options.batch_size, draw.episodes - b * options.batch_size)
    rng = np.random.default_rng([*draw.seed_key, b])
    incoming = draw.source.draw(draw.start + b * options.batch_size, size, rng)
    stimulus = incoming.stimulus
    logp = policy.log_probabilities(stimulus)
    a = np.argmax(logp, axis=1) if options.greedy else policy.sample(stimulus, rng)
    job = EpisodeBatch(incoming.balls, a, stimulus, draw.source.physics)
    return job, policy.phi(stimulus), logp[np.arange(len(a)), a]


# ---------------------------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EvaluationResult:
    """A headless evaluation of a gating policy.

    Attributes:
        episodes: number of episodes.
        successes: number of returned balls.
        success_rate: successes / episodes.
        ci95: 95% Wilson interval of the success rate.
        outcomes: counts per outcome name.
        usage: episodes per primitive (K,).
        primitive_success: success rate per primitive (K,), NaN where unused.
        episodes_per_second: simulated episodes per wall-clock second (whole evaluation).
        seconds: wall-clock seconds of the whole evaluation.
        policy: the policy's name.
        source: where the balls came from.
        physics: the physics profile the episodes ran under.
        selection: how the primitives were chosen: ``"sampled"`` from the gating, or
            ``"greedy"`` (the most probable primitive).
    """

    episodes: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    outcomes: dict[str, int]
    usage: np.ndarray = field(repr=False)
    primitive_success: np.ndarray = field(repr=False)
    episodes_per_second: float
    seconds: float
    policy: str = ""
    source: str = ""
    physics: str = ""
    selection: str = "sampled"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (NaN becomes None)."""
        return {
            "episodes": self.episodes,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "ci95": list(self.ci95),
            "outcomes": dict(self.outcomes),
            "primitive_usage": self.usage.astype(int).tolist(),
            "primitive_success": [
                None if np.isnan(x) else float(x) for x in self.primitive_success
            ],
            "episodes_per_second": self.episodes_per_second,
            "seconds": self.seconds,
            "policy": self.policy,
            "source": self.source,
            "physics": self.physics,
            "selection": self.selection,
        }


def summarize(
    played: PlayedEpisodes,
    num_primitives: int,
    seconds: float,
    policy: str = "",
    source: str = "",
    physics: str = "",
) -> EvaluationResult:
    """Success rate, Wilson interval and per-primitive usage and success of played episodes."""
    n = len(played.reward)
    successes = int(played.reward.sum())
    usage = np.bincount(played.actions, minlength=num_primitives)
    wins = np.bincount(played.actions, weights=played.reward, minlength=num_primitives)
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.where(usage > 0, wins / np.maximum(usage, 1), np.nan)
    return EvaluationResult(
        episodes=n,
        successes=successes,
        success_rate=successes / n,
        ci95=wilson_interval(successes, n),
        outcomes=played.outcomes,
        usage=usage,
        primitive_success=per,
        episodes_per_second=n / seconds if seconds > 0 else float("inf"),
        seconds=seconds,
        policy=policy,
        source=source,
        physics=physics,
    )


def evaluate(
    policy: GatingPolicy,
    *,
    episodes: int,
    library: PrimitiveLibrary | None = None,
    source: BallSource | None = None,
    seed: int = 0,
    backend: Backend | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
    progress: Progress | None = None,
) -> EvaluationResult:
    """The success rate of ``policy`` over ``episodes`` headless episodes.

    Args:
        policy: the gating policy.
        episodes: number of episodes (> 0).
        library: the primitive library (default: the packaged one); the policy must belong
            to it.
        source: where the balls come from (default: the default launcher preset), and the
            physics profile the episodes run under (``BallSource.physics``).
        seed: batch b draws from ``numpy.random.default_rng([seed, b])``.
        backend: runs the batches (default ``LocalBackend()``).
        options: how the episodes are played and simulated (``greedy``, ``generalize``,
            ``full_horizon``, ``batch_size``).
        progress: ``progress(done, total, info)`` callback.

    Returns:
        The ``EvaluationResult``.
    """
    if library is None:
        library = default_library()
    policy.check_library(library)
    source = source or BallSource()
    source.check()
    draw = EpisodeDraw(source, episodes, (seed,))
    t0 = time.perf_counter()
    played = play_policy(policy, library, draw, backend=backend, options=options, progress=progress)
    seconds = time.perf_counter() - t0
    result = summarize(
        played, policy.num_primitives, seconds, policy.name, source.describe(), source.physics
    )
    return dataclasses.replace(result, selection="greedy" if options.greedy else "sampled")
