"""Tabular MDPs with exact evaluation and vectorised simulation.

Stationary distributions (also of multichain policies), average rewards, the optimum by linear
programming, and parallel simulation of many policies. The paper's toy problems and the
learning-curve harness built on this are in ``reps.benchmarks``.

States and actions are 0-based here; the paper's "state 1" is index 0 and its "action 1" index 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.sparse.csgraph import connected_components

from reps.softmax import unchecked_inverse_cdf_sample
from reps.validation import check_distribution, check_finite_array


@dataclass(frozen=True)
class TabularMDP:
    """A finite MDP with average-reward criterion.

    Attributes:
        P: transition probabilities P[s, a, s'] (S, A, S), each P[s, a] a distribution.
        R: expected immediate rewards R[s, a] (S, A).
        initial: the initial state distribution (S,).
        name: a label for plots and results.
    """

    P: np.ndarray
    R: np.ndarray
    initial: np.ndarray
    name: str = "mdp"

    def __post_init__(self) -> None:
        P = check_finite_array("P", self.P, 3)
        R = check_finite_array("R", self.R, 2)
        S, A, S2 = P.shape
        if S2 != S or R.shape != (S, A):
            raise ValueError(
                f"P has shape {P.shape} and R {R.shape}: expected (S, A, S) and (S, A)"
            )
        if np.any(P < 0) or not np.allclose(P.sum(axis=2), 1.0, atol=1e-9):
            raise ValueError("every P[s, a] must be a probability distribution over next states")
        initial = check_distribution("initial", self.initial)
        if initial.shape != (S,):
            raise ValueError(f"initial has shape {initial.shape}, expected ({S},)")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "initial", initial)

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return self.P.shape[1]

    @cached_property
    def sparse_transitions(self) -> sp.csr_array:
        """P as a sparse (S·A, S) matrix, row s·A + a = P[s, a]."""
        return sp.csr_array(self.P.reshape(-1, self.n_states))

    @cached_property
    def cumulative_transitions(self) -> np.ndarray:
        """Cumulative sums of P over s' (S, A, S), for sampling next states."""
        return np.cumsum(self.P, axis=2)


def check_policy(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """Return ``policy`` (S, A) after checking that every row is a distribution.

    Raises:
        ValueError: on a wrong shape, negative or non-finite entries or rows not summing to 1.
    """
    pi = np.asarray(policy, dtype=np.float64)
    if pi.shape != (mdp.n_states, mdp.n_actions):
        raise ValueError(f"policy has shape {pi.shape}, expected {(mdp.n_states, mdp.n_actions)}")
    if not np.all(np.isfinite(pi)) or np.any(pi < 0):
        raise ValueError("policy has negative or non-finite entries")
    if not np.allclose(pi.sum(axis=1), 1.0, atol=1e-8):
        raise ValueError("every row of policy must sum to 1")
    return pi


def uniform_policy(mdp: TabularMDP) -> np.ndarray:
    """The uniform policy (S, A)."""
    return np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)


def policy_transitions(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """The state transition matrix under ``policy``: P_π[s, s'] = Σ_a π(a|s) P[s, a, s']."""
    return np.einsum("sa,sat->st", check_policy(mdp, policy), mdp.P)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b; least squares when A is numerically singular (near-zero probabilities)."""
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]


def _stationary_of_irreducible(P: np.ndarray) -> np.ndarray:
    """The unique stationary distribution of an irreducible stochastic matrix."""
    n = P.shape[0]
    if n == 1:
        return np.ones(1)
    A = P.T - np.eye(n)
    A[-1, :] = 1.0
    b = np.zeros(n)
    b[-1] = 1.0
    mu = _solve(A, b)
    mu = np.clip(mu, 0.0, None)
    return mu / mu.sum()


def stationary_distribution(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """The long-run (Cesàro-limit) state distribution μ^π (S,) started from ``mdp.initial``.

    Exact for multichain policies too: the closed communicating classes of P_π are found as
    strongly connected components with no outgoing edge, the mass each class absorbs from the
    initial distribution is solved from the transient block, and μ^π is the mixture of the
    classes' stationary distributions.
    """
    P = policy_transitions(mdp, policy)
    n = P.shape[0]
    graph = sp.csr_array(P > 1e-300)
    n_comp, labels = connected_components(graph, directed=True, connection="strong")
    rows, cols = graph.nonzero()
    leaves = np.zeros(n_comp, dtype=bool)
    np.logical_or.at(leaves, labels[rows], labels[rows] != labels[cols])
    closed = ~leaves  # components with no edge leaving them
    recurrent = closed[labels]
    transient = ~recurrent
    mass_into = np.zeros(n)  # mass absorbed by each recurrent state's class, per state
    if np.any(transient):
        T = np.flatnonzero(transient)
        Q = P[np.ix_(T, T)]
        # Expected visits x = init_T (I - Q)^-1; mass into recurrent states = x P[T, rec].
        visits = np.clip(_solve((np.eye(T.size) - Q).T, mdp.initial[T]), 0.0, None)
        mass_into[recurrent] = visits @ P[np.ix_(T, np.flatnonzero(recurrent))]
    mass_into[recurrent] += mdp.initial[recurrent]
    mu = np.zeros(n)
    for c in np.flatnonzero(closed):
        members = np.flatnonzero(labels == c)
        mass = mass_into[members].sum()
        if mass > 0:
            mu[members] = mass * _stationary_of_irreducible(P[np.ix_(members, members)])
    return mu / mu.sum()


def stationary_distributions(mdp: TabularMDP, policies: np.ndarray) -> np.ndarray:
    """:func:`stationary_distribution` for a batch of policies (R, S, A) → (R, S), fast.

    A unichain policy (one closed class) has a unique stationary distribution, found by one
    batched linear solve; runs whose system is singular (several closed classes) or whose
    solution fails the check fall back to the exact multichain computation.
    """
    P = np.einsum("rsa,sat->rst", policies, mdp.P)
    runs, n, _ = P.shape
    A = np.transpose(P, (0, 2, 1)) - np.eye(n)
    A[:, -1, :] = 1.0
    b = np.zeros((runs, n, 1))
    b[:, -1] = 1.0
    mu = np.full((runs, n), np.nan)
    try:
        mu = np.linalg.solve(A, b)[..., 0]
    except np.linalg.LinAlgError:
        for r in range(runs):
            try:
                mu[r] = np.linalg.solve(A[r], b[r])[:, 0]
            except np.linalg.LinAlgError:
                pass
    residual = np.abs(np.einsum("rs,rst->rt", mu, P) - mu).max(axis=1)
    ok = np.isfinite(residual) & (residual < 1e-10) & (mu.min(axis=1) > -1e-12)
    mu = np.clip(mu, 0.0, None)
    for r in np.flatnonzero(~ok):
        mu[r] = stationary_distribution(mdp, policies[r])
    return mu / mu.sum(axis=1, keepdims=True)


def state_action_distribution(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """The stationary state-action distribution q(s, a) = μ^π(s) π(a|s) (S, A)."""
    return stationary_distribution(mdp, policy)[:, None] * check_policy(mdp, policy)


def average_reward(mdp: TabularMDP, policy: np.ndarray) -> float:
    """The exact average reward J(π) = Σ_{s,a} μ^π(s) π(a|s) R(s, a) from ``mdp.initial``."""
    return float(np.sum(state_action_distribution(mdp, policy) * mdp.R))


def optimal_average_reward(mdp: TabularMDP, method: str = "lp") -> float:
    """The optimal average reward.

    Args:
        mdp: the MDP (assumed weakly communicating, as all problems here are, so that the
            optimal gain does not depend on the start state).
        method: ``"lp"``: the dual linear program max Σ x R over stationary state-action
            distributions x (HiGHS); ``"value_iteration"``: relative value iteration on the
            aperiodic transform P' = (P + I)/2 (same gain), as a cross-check.

    Returns:
        The optimal gain.
    """
    S, A = mdp.n_states, mdp.n_actions
    if method == "lp":
        # Variables x[s, a] >= 0; sum_a x[s', a] - sum_{s,a} x[s, a] P[s, a, s'] = 0; sum x = 1.
        flow = np.kron(np.eye(S), np.ones((1, A))) - mdp.P.reshape(S * A, S).T
        A_eq = np.vstack([flow, np.ones((1, S * A))])
        b_eq = np.zeros(S + 1)
        b_eq[-1] = 1.0
        res = linprog(-mdp.R.reshape(-1), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
        if not res.success:
            raise ValueError(f"linear program failed: {res.message}")
        return float(-res.fun)
    if method == "value_iteration":
        P = 0.5 * (mdp.P + np.eye(S)[:, None, :])
        h = np.zeros(S)
        for _ in range(1_000_000):
            Q = mdp.R + P @ h
            v = Q.max(axis=1)
            diff = v - h
            if diff.max() - diff.min() < 1e-12:
                return float(0.5 * (diff.max() + diff.min()))
            h = v - v[0]
        raise ValueError("relative value iteration did not converge")
    raise ValueError(f"unknown method {method!r}; expected 'lp' or 'value_iteration'")


@dataclass(frozen=True)
class Transitions:
    """Simulated transitions of several independent runs, arrays of shape (runs, steps).

    Attributes:
        states: s_t.
        actions: a_t.
        rewards: r_t = R(s_t, a_t).
        next_states: s_{t+1}.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_states: np.ndarray


def simulate(
    mdp: TabularMDP,
    policies: np.ndarray,
    start_states: np.ndarray,
    n_steps: int,
    rng: np.random.Generator,
) -> Transitions:
    """Run R policies in parallel (one chain each) for ``n_steps`` steps.

    Args:
        mdp: the MDP.
        policies: (R, S, A), one policy per run.
        start_states: (R,) int, the state each run starts in.
        n_steps: steps per run.
        rng: the random generator (all draws come from it).

    Returns:
        The :class:`Transitions`.
    """
    runs = policies.shape[0]
    policy_cdf = np.cumsum(policies, axis=2)
    out = {k: np.empty((runs, n_steps), dtype=int) for k in ("s", "a", "n")}
    rewards = np.empty((runs, n_steps))
    s = np.asarray(start_states, dtype=int).copy()
    ar = np.arange(runs)
    for t in range(n_steps):
        a = unchecked_inverse_cdf_sample(policy_cdf[ar, s], rng.random(runs))
        n = unchecked_inverse_cdf_sample(mdp.cumulative_transitions[s, a], rng.random(runs))
        out["s"][:, t], out["a"][:, t], out["n"][:, t] = s, a, n
        rewards[:, t] = mdp.R[s, a]
        s = n
    return Transitions(out["s"], out["a"], rewards, out["n"])


def sample_stationary(
    mdp: TabularMDP,
    policies: np.ndarray,
    state_distributions: np.ndarray,
    n_samples: int,
    rng: np.random.Generator,
) -> Transitions:
    """Draw (s, a, s', r) with s ~ μ (per run), a ~ π(·|s), s' ~ P(·|s, a), arrays (R, n_samples).

    Args:
        mdp: the MDP.
        policies: (R, S, A).
        state_distributions: μ per run (R, S), e.g. the exact stationary distributions.
        n_samples: samples per run.
        rng: the random generator.

    Returns:
        The :class:`Transitions`.
    """
    runs = policies.shape[0]
    u = rng.random((3, runs * n_samples))
    run_index = np.repeat(np.arange(runs), n_samples)
    s = unchecked_inverse_cdf_sample(np.cumsum(state_distributions, axis=1)[run_index], u[0])
    a = unchecked_inverse_cdf_sample(np.cumsum(policies, axis=2)[run_index, s], u[1])
    n = unchecked_inverse_cdf_sample(mdp.cumulative_transitions[s, a], u[2])
    shape = (runs, n_samples)
    return Transitions(
        s.reshape(shape), a.reshape(shape), mdp.R[s, a].reshape(shape), n.reshape(shape)
    )
