"""Headless evaluation of a gating policy: success rate with a Wilson interval, per batch.

Episodes are grouped into batches of ``batch_size``; batch b of an evaluation with seed s draws
its serves and its primitive choices from ``numpy.random.default_rng([s, b])`` (training uses
``[s, iteration, b]``), so the result does not depend on the backend, its threads or chunking.
``play_policy`` is the one place where a policy meets the simulator; ``evaluate`` and
``tabletennis.learning.training`` both use it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tabletennis.runs.backends import Backend, EpisodeBatch, LocalBackend
from tabletennis.base.defaults import DEFAULT_BATCH_SIZE as DEFAULT_BATCH_SIZE  # re-exported
from tabletennis.base.errors import UsageError
from tabletennis.physics.outcomes import EpisodeOutcomes
from tabletennis.policy.gating import GatingPolicy
from tabletennis.primitives.library import PrimitiveLibrary, default_library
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
    *,
    episodes: int,
    source: BallSource,
    seed_key: Sequence[int],
    start: int = 0,
    batch_size: int = DEFAULT_BATCH_SIZE,
    generalize: bool = True,
    greedy: bool = False,
    backend: Backend | None = None,
    full_horizon: bool = False,
    progress: Progress | None = None,
) -> PlayedEpisodes:
    """Play ``episodes`` episodes: batch b draws from ``default_rng([*seed_key, b])``.

    Args:
        policy: the gating (must belong to ``library``).
        library: the primitive library.
        episodes: number of episodes (> 0).
        source: where the balls come from.
        seed_key: the seed prefix, e.g. ``[seed]`` (evaluation) or ``[seed, iteration]``.
        start: row offset into a balls file (file order).
        batch_size: episodes per batch.
        generalize: adapt the chosen primitive to the predicted ball.
        greedy: pick the most probable primitive instead of sampling.
        backend: runs the batches (default ``LocalBackend()``).
        full_horizon: simulate every episode's whole horizon (the reference).
        progress: ``progress(done_episodes, episodes, {"success_rate": …})``.

    Returns:
        The concatenated ``PlayedEpisodes``.
    """
    if episodes <= 0 or batch_size <= 0:
        raise UsageError(f"episodes and batch size must be positive, got {episodes}, {batch_size}")
    backend = backend or LocalBackend()
    sizes = [min(batch_size, episodes - b0) for b0 in range(0, episodes, batch_size)]
    phis, actions, logps, rewards, labels = [], [], [], [], []
    counts: dict[str, int] = {}
    done = 0
    seconds = 0.0
    # a cluster backend asks for more batches at a time to keep every worker busy
    per_round = max(1, int(getattr(backend, "batches_per_round", BATCHES_PER_ROUND)))
    for r0 in range(0, len(sizes), per_round):
        jobs = []
        for b in range(r0, min(r0 + per_round, len(sizes))):
            rng = np.random.default_rng([*seed_key, b])
            incoming = source.draw(start + b * batch_size, sizes[b], rng)
            balls, stimulus = incoming.balls, incoming.stimulus
            logp = policy.log_probabilities(stimulus)
            a = np.argmax(logp, axis=1) if greedy else policy.sample(stimulus, rng)
            phis.append(policy.phi(stimulus))
            actions.append(a)
            logps.append(logp[np.arange(len(a)), a])
            jobs.append(EpisodeBatch(balls, a, stimulus, source.physics))
        t0 = time.perf_counter()
        results = backend.play_batches(
            library, jobs, generalize=generalize, full_horizon=full_horizon
        )
        seconds += time.perf_counter() - t0
        for res in results:
            rewards.append(np.asarray(res.reward, dtype=float))
            labels.append(np.asarray(res.label))
            for k, v in _outcome_counts(res).items():
                counts[k] = counts.get(k, 0) + v
            done += len(rewards[-1])
        if progress is not None:
            rate = float(np.concatenate(rewards).mean())
            progress(done, episodes, {"success_rate": rate})
    return PlayedEpisodes(
        phi=np.concatenate(phis),
        actions=np.concatenate(actions),
        log_prob=np.concatenate(logps),
        reward=np.concatenate(rewards),
        label=np.concatenate(labels),
        outcomes=counts,
        seconds=seconds,
    )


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
    generalize: bool = True,
    greedy: bool = False,
    batch_size: int = DEFAULT_BATCH_SIZE,
    backend: Backend | None = None,
    full_horizon: bool = False,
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
        generalize: adapt the chosen primitive to the predicted ball.
        greedy: pick the most probable primitive instead of sampling from the gating.
        batch_size: episodes per batch.
        backend: runs the batches (default ``LocalBackend()``).
        full_horizon: simulate every episode's whole horizon (the reference).
        progress: ``progress(done, total, info)`` callback.

    Returns:
        The ``EvaluationResult``.
    """
    if episodes <= 0:
        raise UsageError(f"episodes must be a positive integer, got {episodes}")
    if library is None:
        library = default_library()
    policy.check_library(library)
    source = source or BallSource()
    source.check()
    t0 = time.perf_counter()
    played = play_policy(
        policy,
        library,
        episodes=episodes,
        source=source,
        seed_key=[seed],
        batch_size=batch_size,
        generalize=generalize,
        greedy=greedy,
        backend=backend,
        full_horizon=full_horizon,
        progress=progress,
    )
    seconds = time.perf_counter() - t0
    return summarize(
        played, policy.num_primitives, seconds, policy.name, source.describe(), source.physics
    )
