"""The paper's toy problems (Figure 1) as tabular MDPs, random MDPs and random initial policies.

Two-State, Single Chain and Double Chain (Peters, Mülling, Altun 2010), random sparse
MDPs for benchmarks and property tests, and random softmax initial policies. States and actions
are 0-based; the paper's "state 1" is index 0 and its "action 1" index 0.
"""

from __future__ import annotations

import numpy as np

from reps.mdp import TabularMDP
from reps.softmax import softmax


def two_state() -> TabularMDP:
    """The Two-State problem: action i in state i stays (reward i), the other action switches (0).

    Optimal: always take action 2 (stay in state 2), average reward 2. Starts uniformly.
    """
    P = np.zeros((2, 2, 2))
    R = np.zeros((2, 2))
    for s in range(2):
        P[s, s, s] = 1.0  # the action with the state's number stays
        R[s, s] = s + 1.0
        P[s, 1 - s, 1 - s] = 1.0  # the other action switches, reward 0
    return TabularMDP(P, R, np.full(2, 0.5), name="two_state")


def single_chain(slip: float = 0.0) -> TabularMDP:
    """The Single Chain problem (5 states).

    Action 1 moves one state forward (reward 0); in state 5 it stays and gives 10. Action 2
    returns to state 1 and gives 2. With probability ``slip`` the other action is executed
    instead (the reward follows the executed action). Starts in state 1. Optimum 10 without slip.
    """
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip must be a probability in [0, 1], got {slip}")
    n = 5
    P_exec = np.zeros((n, 2, n))
    R_exec = np.zeros((n, 2))
    for s in range(n):
        P_exec[s, 0, min(s + 1, n - 1)] = 1.0
        P_exec[s, 1, 0] = 1.0
        R_exec[s, 1] = 2.0
    R_exec[n - 1, 0] = 10.0
    P = (1 - slip) * P_exec + slip * P_exec[:, ::-1]
    R = (1 - slip) * R_exec + slip * R_exec[:, ::-1]
    initial = np.zeros(n)
    initial[0] = 1.0
    return TabularMDP(P, R, initial, name="single_chain")


def double_chain() -> TabularMDP:
    """The Double Chain problem (9 states), drawn from the paper's text.

    State 1 is shared by two chains: chain A is 1 → 2 → 3 → 4 → 5 and chain B is 1 → 6 → 7 → 8 → 9.
    Action 1 moves forward along a chain with reward 0, except in state 5 (stays, reward 10) and in
    state 9 (stays, reward 5); from state 1, action 1 enters chain A. Action 2 returns to state 1
    with reward 2 from every state 2…9; from state 1, action 2 enters chain B (state 6), also with
    reward 2. Starts in state 1. Optimum 10 (state 5); staying in state 9 (5) is the local optimum,
    as chain B pays 2 on entry and greedy incremental methods are drawn into it.

    Choices where the text is silent: chain B is entered only by action 2 from state 1; action 1
    in state 9 stays there (like state 5); rewards are deterministic.
    """
    n = 9
    P = np.zeros((n, 2, n))
    R = np.zeros((n, 2))
    forward = {0: 1, 1: 2, 2: 3, 3: 4, 4: 4, 5: 6, 6: 7, 7: 8, 8: 8}
    for s in range(n):
        P[s, 0, forward[s]] = 1.0
        P[s, 1, 5 if s == 0 else 0] = 1.0
        R[s, 1] = 2.0
    R[4, 0] = 10.0
    R[8, 0] = 5.0
    initial = np.zeros(n)
    initial[0] = 1.0
    return TabularMDP(P, R, initial, name="double_chain")


def random_mdp(
    n_states: int, n_actions: int, *, n_successors: int = 5, seed: int = 0
) -> TabularMDP:
    """A random MDP with sparse transitions, rewards uniform in [0, 1) and a uniform start.

    Each (s, a) moves to ``n_successors`` random states with Dirichlet(1) probabilities.

    Args:
        n_states: S.
        n_actions: A.
        n_successors: successors per (s, a) (at most S).
        seed: seed of the numpy Generator.

    Returns:
        The MDP.
    """
    if n_states < 1 or n_actions < 1 or not 1 <= n_successors <= n_states:
        raise ValueError("need n_states >= 1, n_actions >= 1 and 1 <= n_successors <= n_states")
    rng = np.random.default_rng(seed)
    P = np.zeros((n_states, n_actions, n_states))
    succ = np.argsort(rng.random((n_states, n_actions, n_states)), axis=2)[..., :n_successors]
    probs = rng.dirichlet(np.ones(n_successors), size=(n_states, n_actions))
    np.put_along_axis(P, succ, probs, axis=2)
    P /= P.sum(axis=2, keepdims=True)
    R = rng.random((n_states, n_actions))
    return TabularMDP(P, R, np.full(n_states, 1.0 / n_states), name="random")


def random_policies(
    mdp: TabularMDP, n: int, rng: np.random.Generator, scale: float = 1.0
) -> np.ndarray:
    """N random initial policies (n, S, A): softmax of normal logits N(0, scale²) per state.

    ``scale`` sets how far from uniform they are: 0 gives the uniform policy; at 1 a state's
    probabilities are typically 0.2 / 0.8 on two actions.
    """
    if not (np.isfinite(scale) and scale >= 0):
        raise ValueError(f"scale must be finite and >= 0, got {scale}")
    logits = scale * rng.standard_normal((n, mdp.n_states, mdp.n_actions))
    return softmax(logits)
