"""SARSA(lambda) with tile-coded linear action values on Mountain Car (Sutton & Barto 1998).

Replacing traces with clearing of the other actions' traces, epsilon-greedy action selection
with random tie-breaking, action values initialised to zero (optimistic: every true value is
negative), gamma = 1. ``alpha`` is the total step size, shared among the tilings (each weight
moves by ``alpha / n_tilings``), as in Sutton & Barto's ``alpha = 0.5 / m``.

Many independent learners ("lanes": e.g. runs with different seeds, or different
meta-parameters in a tuning sweep) run in lock-step, vectorised with numpy; every lane has its
own weights, traces and car. A lane whose episode ends restarts from the start distribution.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from reps.benchmarks.mountain_car import (
    N_ACTIONS,
    EpisodeLog,
    EpisodeRecorder,
    VectorMountainCar,
    default_tile_coder,
)


@dataclass(frozen=True)
class SarsaConfig:
    """Meta-parameters of SARSA(lambda) and the task.

    Attributes:
        alpha: total step size (per-weight step alpha / n_tilings).
        lam: trace decay lambda.
        epsilon: exploration probability of epsilon-greedy.
        gamma: discount (1 in Sutton & Barto's Mountain Car).
        max_steps: step limit per episode (truncation, not termination).
        start: start distribution of the cars (see ``reps.mountain_car``).
        n_tilings: tilings of the shared tile coder.
        intervals: intervals per dimension of the tile coder.
    """

    alpha: float = 0.5
    lam: float = 0.9
    epsilon: float = 0.0
    gamma: float = 1.0
    max_steps: int = 1000
    start: str = "uniform"
    n_tilings: int = 10
    intervals: int = 8

    def __post_init__(self) -> None:
        if not self.alpha > 0 or not 0 <= self.lam <= 1 or not 0 <= self.epsilon <= 1:
            raise ValueError("need alpha > 0, 0 <= lam <= 1, 0 <= epsilon <= 1")
        if not 0 < self.gamma <= 1 or self.max_steps <= 0:
            raise ValueError("need 0 < gamma <= 1 and max_steps > 0")


@dataclass(frozen=True)
class SarsaResult:
    """The outcome of :func:`sarsa_lambda`.

    Attributes:
        episodes: the completed episodes of every lane.
        weights: (L, 3, n_features) final action-value weights.
    """

    episodes: EpisodeLog
    weights: np.ndarray


def epsilon_greedy(q: np.ndarray, epsilon: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Epsilon-greedy actions with uniformly random tie-breaking among the greedy ones.

    Args:
        q: (L, A) action values.
        epsilon: (L,) exploration probabilities.
        rng: the random generator.

    Returns:
        (L,) action indices.
    """
    ties = q >= q.max(axis=1, keepdims=True) - 1e-12
    greedy = np.argmax(rng.random(q.shape) * ties, axis=1)
    explore = rng.random(q.shape[0]) < epsilon
    return np.where(explore, rng.integers(0, q.shape[1], q.shape[0]), greedy)


def sarsa_lambda(
    configs: SarsaConfig | list[SarsaConfig],
    n_steps: int,
    seed: int | list[int],
    lanes: int = 1,
    progress: Callable[[int, int, dict], None] | None = None,
) -> SarsaResult:
    """Run SARSA(lambda) for ``n_steps`` environment steps in every lane.

    Args:
        configs: one config for all lanes, or one per lane (only alpha, lam, epsilon may differ
            between lanes; the task and the tile coder must be the same).
        n_steps: environment steps per lane.
        seed: seed of the run's numpy Generator (all lanes draw from it).
        lanes: number of lanes when ``configs`` is a single config.
        progress: optional callback ``progress(done, total, info)``.

    Returns:
        The episodes of every lane and the final weights.
    """
    if isinstance(configs, SarsaConfig):
        configs = [configs] * lanes
    if not configs or n_steps <= 0:
        raise ValueError("need at least one lane and n_steps > 0")
    base = configs[0]
    for c in configs:
        if (c.max_steps, c.start, c.n_tilings, c.intervals, c.gamma) != (
            base.max_steps,
            base.start,
            base.n_tilings,
            base.intervals,
            base.gamma,
        ):
            raise ValueError("lanes may differ only in alpha, lam and epsilon")
    n_lanes = len(configs)
    step_size = np.array([c.alpha / c.n_tilings for c in configs])
    decay = np.array([c.gamma * c.lam for c in configs])
    epsilon = np.array([c.epsilon for c in configs])
    gamma = base.gamma

    rng = np.random.default_rng(seed)
    coder = default_tile_coder(base.n_tilings, base.intervals)
    env = VectorMountainCar(n_lanes, rng, max_steps=base.max_steps, start=base.start)
    recorder = EpisodeRecorder(n_lanes)
    w = np.zeros((n_lanes, N_ACTIONS, coder.n_features))
    z = np.zeros_like(w)
    lane = np.arange(n_lanes)

    def values(idx: np.ndarray) -> np.ndarray:  # (L, T) -> (L, A)
        return w[lane[:, None, None], np.arange(N_ACTIONS)[None, :, None], idx[:, None, :]].sum(-1)

    idx = coder.indices(env.states)
    action = epsilon_greedy(values(idx), epsilon, rng)
    report = max(1, n_steps // 200)
    for t in range(n_steps):
        q_sa = values(idx)[lane, action]
        z[lane[:, None], :, idx] = 0.0  # clear the traces of all actions of the active tiles
        z[lane[:, None], action[:, None], idx] = 1.0  # replacing trace for the action taken
        batch = env.step(action)
        recorder.add(batch)
        next_idx = coder.indices(batch.next_states)
        next_q = values(next_idx)
        next_action = epsilon_greedy(next_q, epsilon, rng)
        bootstrap = np.where(batch.at_goal, 0.0, next_q[lane, next_action])
        delta = -1.0 + gamma * bootstrap - q_sa
        w += (step_size * delta)[:, None, None] * z
        z *= decay[:, None, None]
        done = batch.at_goal | batch.truncated
        if done.any():
            z[done] = 0.0
            restart_idx = coder.indices(env.states[done])
            next_idx[done] = restart_idx
            next_action[done] = epsilon_greedy(values(next_idx)[done], epsilon[done], rng)
        idx, action = next_idx, next_action
        if progress is not None and ((t + 1) % report == 0 or t + 1 == n_steps):
            progress(t + 1, n_steps, {})
    return SarsaResult(episodes=recorder.log(), weights=w)
