"""The learning-curve harness of the toy problems: sample on-policy, update, evaluate exactly.

Any :class:`Learner` (REPS policy iteration, the policy-gradient baselines) runs several
independent runs in parallel; every policy is evaluated by its exact average reward.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from reps.mdp import (
    TabularMDP,
    Transitions,
    sample_stationary,
    simulate,
    stationary_distributions,
)
from reps.softmax import inverse_cdf_sample


class Learner(Protocol):
    """A learning method for several parallel runs: current policies and an update from samples."""

    policies: np.ndarray  # (R, S, A)

    def update(self, transitions: Transitions) -> None:
        """Improve every run's policy from its new on-policy transitions."""


def learning_curves(
    mdp: TabularMDP,
    learner: Learner,
    n_updates: int,
    n_steps: int,
    rng: np.random.Generator,
    progress: Callable[[int, int], None] | None = None,
    sampling: str = "stationary",
) -> np.ndarray:
    """Alternate on-policy sampling and policy updates; evaluate every policy exactly.

    The paper lets each policy run until its state distribution has converged and then samples.
    ``sampling="stationary"`` draws the ``n_steps`` samples' states from the converged (exact
    stationary) distribution μ^π of the current policy, then a ~ π(·|s), s' ~ P(·|s, a);
    ``sampling="trajectory"`` instead runs one continuing chain per run (started from
    ``mdp.initial``) for ``n_steps`` steps before every update.

    Args:
        mdp: the MDP.
        learner: the method (its ``policies`` are the R runs' current policies).
        n_updates: number of policy updates.
        n_steps: samples per run and update.
        rng: the random generator for the simulation.
        progress: optional callback ``progress(done, total)`` after each update.
        sampling: ``"stationary"`` or ``"trajectory"`` (see above).

    Returns:
        The exact average reward of each run's policy before each update and after the last,
        (R, n_updates + 1).
    """
    if sampling not in ("stationary", "trajectory"):
        raise ValueError(f"sampling must be 'stationary' or 'trajectory', got {sampling!r}")
    runs = learner.policies.shape[0]
    curves = np.empty((runs, n_updates + 1))
    states = inverse_cdf_sample(
        np.cumsum(np.tile(mdp.initial, (runs, 1)), axis=1), rng.random(runs)
    )
    for k in range(n_updates + 1):
        policies = learner.policies
        mu = stationary_distributions(mdp, policies)
        curves[:, k] = np.einsum("rs,rsa,sa->r", mu, policies, mdp.R)
        if k == n_updates:
            break
        if sampling == "stationary":
            transitions = sample_stationary(mdp, policies, mu, n_steps, rng)
        else:
            transitions = simulate(mdp, policies, states, n_steps, rng)
            states = transitions.next_states[:, -1]
        learner.update(transitions)
        if progress is not None:
            progress(k + 1, n_updates)
    return curves
