"""Sample-based policy iteration with REPS (Table 2 of the paper), with footnote 2's sample re-use.

The core is :func:`solve_bellman_dual`, a pure-array solver that also serves continuous-state
problems: row m of ``bellman_rewards`` / ``feature_differences`` is a sample (or a per-(s, a)
average) of r and E[φ(s')] − φ(s). The tabular policy iteration built on it averages Bellman
errors and feature differences per visited (s, a) pair, solves the dual and applies the actor
update π_{k+1}(a|s) ∝ π_k(a|s) exp(δ(s, a)/η). With indicator features, the aggregate
stationarity constraint of a class of the sampled transition graph that is entered but never left
(or left but never entered) in the data is dropped and the level of θ on it pinned
(:func:`pin_one_sided_classes`): otherwise it forces p = 0 on every move into a state the data
have not left, the move towards the far end of a chain. An optional entropy bound, in the manner
of MORE (Abdolmaleki et al. 2015), shortens the actor's step so that the policy's mean entropy
over the sampled states falls by at most a given amount per update
(:func:`entropy_bounded_step`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import null_space
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components
from scipy.special import entr

from reps.dual import MIN_STATE_MASS, actor_update, dual_weights, kl_divergence, solve_dual
from reps.mdp import Transitions
from reps.softmax import largest_feasible_step
from reps.validation import (
    check_epsilon,
    check_finite_array,
    check_matrix,
    check_sample_weights,
)


@dataclass(frozen=True)
class BellmanDualResult:
    """The solution of the sample-based REPS dual.

    Attributes:
        theta: value-function parameters θ (d,).
        eta: the temperature η.
        delta: Bellman errors δ = R + Λθ at the optimum (M,).
        weights: p ∝ q exp(δ/η) (M,), normalised to sum 1.
        kl: KL(p ‖ q).
        success: whether the dual was minimised successfully.
    """

    theta: np.ndarray
    eta: float
    delta: np.ndarray
    weights: np.ndarray
    kl: float
    success: bool


def solve_bellman_dual(
    bellman_rewards: np.ndarray,
    feature_differences: Any,
    epsilon: float,
    *,
    sample_weights: np.ndarray | None = None,
    ridge: float = 0.0,
) -> BellmanDualResult:
    """Minimise the Table-2 dual g(θ, η) = ηε + η log Σ q exp((R + Λθ)/η) (stable form).

    Args:
        bellman_rewards: R (M,): rewards (or per-pair average rewards).
        feature_differences: Λ (M, d), row m = E[φ(s')] − φ(s), dense or scipy sparse.
        epsilon: the KL bound ε > 0.
        sample_weights: optional sampling distribution q (M,) (e.g. visit counts), rescaled to
            sum 1; uniform when None.
        ridge: optional λ ≥ 0 adding λ‖θ‖²/2 to the dual (soft stationarity; default 0).

    Returns:
        The :class:`BellmanDualResult`.

    Raises:
        ValueError: on ε ≤ 0, NaN or infinite inputs, mismatched shapes or no samples.
    """
    epsilon = check_epsilon(epsilon)
    rewards = check_finite_array("bellman_rewards", bellman_rewards, 1)
    if rewards.shape[0] == 0:
        raise ValueError("no samples: bellman_rewards is empty")
    differences = check_matrix("feature_differences", feature_differences, rewards.shape[0])
    q = check_sample_weights(sample_weights, rewards.shape[0])
    if not np.isfinite(ridge) or ridge < 0:
        raise ValueError(f"ridge must be finite and >= 0, got {ridge}")
    solution = solve_dual(rewards, differences, epsilon, q, ridge=ridge)
    return BellmanDualResult(
        theta=solution.theta,
        eta=solution.eta,
        delta=solution.delta,
        weights=solution.weights,
        kl=solution.kl,
        success=solution.success,
    )


@dataclass(frozen=True)
class Samples:
    """Transitions (s, a, s', r) of one run, arrays of shape (N,).

    Attributes:
        states: s (int).
        actions: a (int).
        next_states: s' (int).
        rewards: r (float).
    """

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    rewards: np.ndarray


@dataclass(frozen=True)
class PairAverages:
    """Per-(s, a) sample averages of Table 2's critic.

    Attributes:
        pairs: flat indices s·A + a of the visited pairs (M,).
        rewards: the average reward of each pair (M,).
        differences: the average φ(s') − φ(s) of each pair (M, d).
        counts: visits d(s, a) (M,).
    """

    pairs: np.ndarray
    rewards: np.ndarray
    differences: np.ndarray
    counts: np.ndarray


def check_samples(samples: Samples, n_states: int, n_actions: int) -> None:
    """Raise ``ValueError`` for empty, mismatched, out-of-range or non-finite samples."""
    n = np.asarray(samples.states).shape[0]
    if n == 0:
        raise ValueError("no samples: at least one transition is needed")
    for name in ("actions", "next_states", "rewards"):
        if np.asarray(getattr(samples, name)).shape != (n,):
            raise ValueError(f"samples.{name} must have shape ({n},) like samples.states")
    check_finite_array("samples.rewards", samples.rewards, 1)
    for name, upper in (("states", n_states), ("next_states", n_states), ("actions", n_actions)):
        values = np.asarray(getattr(samples, name))
        if values.min() < 0 or values.max() >= upper:
            raise ValueError(f"samples.{name} has entries outside [0, {upper})")


def average_pairs(samples: Samples, features: np.ndarray, n_actions: int) -> PairAverages:
    """Average rewards and feature differences per visited (s, a) pair (Table 2's critic sums).

    Args:
        samples: the transitions.
        features: φ (S, d).
        n_actions: A.

    Returns:
        The :class:`PairAverages`, pairs in increasing order.
    """
    flat = samples.states * n_actions + samples.actions
    pairs, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    rewards = np.bincount(inverse, weights=samples.rewards, minlength=pairs.size) / counts
    diff = features[samples.next_states] - features[samples.states]
    sums = np.zeros((pairs.size, features.shape[1]))
    np.add.at(sums, inverse, diff)
    return PairAverages(pairs, rewards, sums / counts[:, None], counts)


def indicator_columns(features: np.ndarray) -> np.ndarray | None:
    """The feature index of every state for indicator features (one 1 per row), else None.

    One-hot (tabular) features and state aggregation are indicator features.
    """
    if not np.all((features == 0) | (features == 1)) or not np.all(features.sum(axis=1) == 1):
        return None
    return np.argmax(features, axis=1)


def pin_one_sided_classes(
    samples: Samples, features: np.ndarray
) -> tuple[list[np.ndarray], np.ndarray]:
    """Classes of the sampled graph with one-sided flow, and the map that pins their level.

    For indicator features, sum the sample-based stationarity constraints Σ p(s, a) Λ_j(s, a) = 0
    over the features j of a set C: it reads "p-inflow into C = p-outflow out of C". When some
    sampled transition enters a strongly connected class C of the graph of sampled transitions
    but none leaves it (a state reached but never sampled, or one sampled only with a
    self-loop), it holds only with p = 0 on every pair entering C: the dual drives the level of
    θ on C to −∞ and the actor punishes every move into C, the direction a chain must be walked.
    Symmetrically, a class left but never entered in the data forces p = 0 on its exits. The
    data carry no information about the missing side, so that aggregate constraint is dropped
    and the level of θ on C is pinned to a neutral value: the visit-weighted mean θ over C
    equals the visit-weighted mean θ over the visited states outside every such class (over all
    visited states if there are none; uniform weights within a class without samples).
    Constraints inside C are kept.

    Args:
        samples: the transitions.
        features: indicator features φ (S, d) (see :func:`indicator_columns`).

    Returns:
        ``(classes, T)``: the pinned classes (arrays of feature indices) and an orthonormal
        (d, d − len(classes)) matrix with θ = T θ'; T is the identity when nothing is pinned.
    """
    d = features.shape[1]
    column = indicator_columns(features)
    if column is None:
        return [], np.eye(d)
    src, dst = column[samples.states], column[samples.next_states]
    graph = csr_array((np.ones(src.size), (src, dst)), shape=(d, d))
    _, label = connected_components(graph, directed=True, connection="strong")
    crossing = label[src] != label[dst]
    leaves = np.zeros(label.max() + 1, dtype=bool)
    leaves[label[src[crossing]]] = True
    entered = np.zeros_like(leaves)
    entered[label[dst[crossing]]] = True
    pinned = np.flatnonzero(entered != leaves)
    if pinned.size == 0:
        return [], np.eye(d)
    visits = np.bincount(src, minlength=d).astype(np.float64)
    classes = [np.flatnonzero(label == c) for c in pinned]
    rest = ~np.isin(label, pinned) & (visits > 0)
    if not rest.any():
        rest = visits > 0
    reference = np.where(rest, visits, 0.0) / visits[rest].sum()
    K = np.tile(-reference, (len(classes), 1))
    for i, members in enumerate(classes):
        w = visits[members] if visits[members].sum() > 0 else np.ones(members.size)
        K[i, members] += w / w.sum()
    return classes, null_space(K)


@dataclass(frozen=True)
class PolicyIterationResult:
    """One REPS policy-iteration update.

    Attributes:
        policy: π_{k+1} (S, A).
        theta: value-function parameters θ (d,).
        eta: the temperature η.
        kl: KL(p ‖ q) over the visited pairs of the applied update, p ∝ q exp(β δ/η).
        bellman_errors: δ(s, a) (S, A), with the fallback filled in for unvisited pairs.
        visited: which (s, a) pairs had samples (S, A).
        success: whether the dual was minimised successfully.
        step: the actor's step β ∈ [0, 1] (1 without an entropy bound).
    """

    policy: np.ndarray
    theta: np.ndarray
    eta: float
    kl: float
    bellman_errors: np.ndarray
    visited: np.ndarray
    success: bool
    step: float = 1.0


def weighted_entropy(policy: np.ndarray, state_weights: np.ndarray) -> float:
    """The state-weighted mean entropy Σ_s w(s) H(π(·|s)) (nats), w normalised to sum 1.

    Args:
        policy: π (S, A), rows are distributions (0 log 0 = 0).
        state_weights: w (S,), non-negative with a positive sum (e.g. visit counts).

    Returns:
        The mean entropy.
    """
    w = np.asarray(state_weights, dtype=np.float64)
    return float(w @ entr(policy).sum(axis=1) / w.sum())


def entropy_bounded_step(
    prior_policy: np.ndarray,
    delta: np.ndarray,
    eta: float,
    state_weights: np.ndarray,
    entropy_loss: float,
    iterations: int = 50,
) -> float:
    """The largest actor step β ∈ [0, 1] that keeps the mean entropy within ``entropy_loss``.

    The actor with step β is π_β(a|s) ∝ π_old(a|s) exp(β δ(s, a)/η); the bound is
    Σ_s w(s) H(π_β(·|s)) ≥ Σ_s w(s) H(π_old(·|s)) − ``entropy_loss``. β = 0 (π_old) is feasible
    and β is found by bisection (:func:`reps.softmax.largest_feasible_step`), which only returns
    feasible steps. Along the tilt the per-state KL(π_β ‖ π_old) grows with β, so the step
    keeps any KL bound that β = 1 meets.

    Args:
        prior_policy: π_old (S, A).
        delta: Bellman errors δ (S, A).
        eta: the temperature η > 0.
        state_weights: w (S,), e.g. the states' visit counts in the samples.
        entropy_loss: the largest allowed drop of the mean entropy (nats, ≥ 0).
        iterations: bisection steps.

    Returns:
        The step β.
    """
    floor = weighted_entropy(prior_policy, state_weights) - entropy_loss

    def feasible(step: float) -> bool:
        return (
            weighted_entropy(actor_update(prior_policy, step * delta, eta), state_weights) >= floor
        )

    return largest_feasible_step(feasible, 1.0, iterations)


def policy_iteration_update(
    samples: Samples,
    prior_policy: np.ndarray,
    features: np.ndarray,
    epsilon: float,
    *,
    ridge: float = 0.0,
    pin_unsupported: bool = True,
    entropy_loss: float | None = None,
) -> PolicyIterationResult:
    """One step of REPS policy iteration (Table 2) from samples of the prior policy.

    The critic averages Bellman errors and feature differences per visited (s, a), weighs the
    pairs by their visit frequencies q(s, a) and solves the dual; the actor sets
    π_{k+1}(a|s) ∝ π_k(a|s) exp(δ(s, a)/η). Fallback without samples: an unvisited action of a
    visited state gets the visit-weighted mean δ of that state's sampled actions (it keeps its
    probability relative to the average sampled action); a state without samples, or without mass
    under the new distribution p (≤ ``MIN_STATE_MASS``: the dual leaves its value undetermined),
    keeps π_k.

    Args:
        samples: transitions generated by ``prior_policy`` (or, with sample re-use, by the
            policies whose mixture ``prior_policy`` is).
        prior_policy: π_k (S, A).
        features: state features φ (S, d).
        epsilon: the KL bound ε > 0.
        ridge: optional λ ≥ 0 of :func:`solve_bellman_dual` (soft stationarity).
        pin_unsupported: with indicator features, pin the level of θ on closed classes of the
            sampled transitions that are entered from outside instead of forcing p = 0 on their
            entries (:func:`pin_one_sided_classes`; default True).
        entropy_loss: optional bound (nats) on the drop of the policy's visit-weighted mean
            entropy; the actor takes the step β of :func:`entropy_bounded_step` (None: β = 1).

    Returns:
        The :class:`PolicyIterationResult`.

    Raises:
        ValueError: on ε ≤ 0, a negative or non-finite entropy loss, no or malformed samples,
            NaN rewards or mismatched shapes.
    """
    epsilon = check_epsilon(epsilon)
    _check_entropy_loss(entropy_loss)
    prior, features = _checked_policy_and_features(samples, prior_policy, features)
    averages = average_pairs(samples, features, prior.shape[1])
    pin = (
        pin_one_sided_classes(samples, features)[1]
        if pin_unsupported
        else np.eye(features.shape[1])
    )
    result = solve_bellman_dual(
        averages.rewards,
        averages.differences @ pin,
        epsilon,
        sample_weights=averages.counts,
        ridge=ridge,
    )
    visited = _pair_table(averages.pairs, True, prior.shape, bool)
    delta = _pair_table(averages.pairs, result.delta, prior.shape)
    counts = _pair_table(averages.pairs, averages.counts, prior.shape)
    state_counts = counts.sum(axis=1)
    mean_delta = (counts * delta).sum(axis=1) / np.maximum(state_counts, 1)
    delta = np.where(visited, delta, mean_delta[:, None])
    p_state = _pair_table(averages.pairs, result.weights, prior.shape)
    determined = p_state.sum(axis=1) > MIN_STATE_MASS
    step, kl = 1.0, result.kl
    if entropy_loss is not None:
        moved = np.where(determined[:, None], delta, 0.0)
        step = entropy_bounded_step(prior, moved, result.eta, state_counts, entropy_loss)
        kl = _tilt_kl(result, averages.counts, step)
    tilted = actor_update(prior, step * delta, result.eta)
    return PolicyIterationResult(
        policy=np.where(determined[:, None], tilted, prior),
        theta=pin @ result.theta,
        eta=result.eta,
        kl=kl,
        bellman_errors=delta,
        visited=visited,
        success=result.success,
        step=step,
    )


def _checked_policy_and_features(
    samples: Samples, prior_policy: np.ndarray, features: Any
) -> tuple[np.ndarray, np.ndarray]:
    """The prior (S, A) and dense features (S, d), checked with the samples against them."""
    prior = np.asarray(prior_policy, dtype=np.float64)
    if prior.ndim != 2:
        raise ValueError(f"prior_policy must be (S, A), got shape {prior.shape}")
    S, A = prior.shape
    features = check_matrix("features", features, S)
    features = np.asarray(features.todense()) if hasattr(features, "todense") else features
    check_samples(samples, S, A)
    return prior, features


def _tilt_kl(result: BellmanDualResult, counts: np.ndarray, step: float) -> float:
    """KL(p_β ‖ q) of the shortened update p_β ∝ q exp(β δ/η) (the dual's KL at β = 1)."""
    if step == 1.0:
        return result.kl
    q = counts / counts.sum()
    return kl_divergence(dual_weights(step * result.delta, result.eta, np.log(q)), q)


def _check_entropy_loss(entropy_loss: float | None) -> None:
    """ValueError unless ``entropy_loss`` is None or finite and ≥ 0."""
    if entropy_loss is not None and not (np.isfinite(entropy_loss) and entropy_loss >= 0):
        raise ValueError(f"entropy_loss must be finite and >= 0, got {entropy_loss}")


def _pair_table(
    pairs: np.ndarray, values: Any, shape: tuple[int, int], dtype: type = float
) -> np.ndarray:
    """An (S, A) table of ``dtype``: ``values`` at the flat indices ``pairs``, zeros elsewhere."""
    table = np.zeros(shape[0] * shape[1], dtype=dtype)
    table[pairs] = values
    return table.reshape(shape)


def mixture_policy(policies: np.ndarray, state_counts: np.ndarray) -> np.ndarray:
    """The policy of pooled data: π_mix(a|s) = Σ_k n_k(s) π_k(a|s) / Σ_k n_k(s).

    Pooling the samples of iterations k = 1…K gives q(s, a) ∝ Σ_k n_k(s) π_k(a|s); its
    conditional is the mixture weighted by how often each policy visited s (footnote 2's "sum
    of all previous policies", per state). States no policy visited get the plain mean.

    Args:
        policies: π_k (K, S, A) (or (K, R, S, A) with counts (K, R, S)).
        state_counts: n_k(s) (K, S) (or (K, R, S)): sampled visits of each policy.

    Returns:
        π_mix (S, A) (or (R, S, A)).
    """
    counts = np.asarray(state_counts, dtype=np.float64)
    total = counts.sum(axis=0)
    weighted = np.einsum("k...s,k...sa->...sa", counts, policies)
    mean = policies.mean(axis=0)
    safe = np.maximum(total, 1e-300)[..., None]
    return np.where(total[..., None] > 0, weighted / safe, mean)


class REPSLearner:
    """Sample-based REPS policy iteration for several independent runs on a tabular MDP.

    With ``reuse = k > 0`` (footnote 2), the critic uses the samples of the last k + 1
    iterations and the actor starts from the policy of the pooled data, the visit-weighted
    mixture of the policies that generated them (:func:`mixture_policy`; ``mixture="mean"``:
    their plain mean).

    Args:
        initial_policies: (R, S, A), one starting policy per run.
        features: φ (S, d).
        epsilon: the KL bound ε.
        reuse: how many earlier iterations' samples to re-use.
        ridge: λ ≥ 0 of :func:`solve_bellman_dual` (soft stationarity).
        pin_unsupported: see :func:`policy_iteration_update`.
        mixture: ``"visits"`` (default) or ``"mean"``, the actor's prior with re-use.
        entropy_loss: optional bound (nats per update) on the drop of the policy's mean entropy
            at the sampled states (see :func:`policy_iteration_update`; default None).
    """

    def __init__(
        self,
        initial_policies: np.ndarray,
        features: np.ndarray,
        epsilon: float,
        reuse: int = 0,
        ridge: float = 0.0,
        pin_unsupported: bool = True,
        mixture: str = "visits",
        entropy_loss: float | None = None,
    ) -> None:
        _check_entropy_loss(entropy_loss)
        self.entropy_loss = entropy_loss
        self.ridge = ridge
        self.policies = np.array(initial_policies, dtype=np.float64)
        self.features = features
        self.epsilon = check_epsilon(epsilon)
        if reuse < 0:
            raise ValueError(f"reuse must be >= 0, got {reuse}")
        if mixture not in ("visits", "mean"):
            raise ValueError(f"mixture must be 'visits' or 'mean', got {mixture!r}")
        self.reuse = reuse
        self.pin_unsupported = pin_unsupported
        self.mixture = mixture
        self._history: list[tuple[Transitions, np.ndarray]] = []
        self.failures = 0

    def update(self, transitions: Transitions) -> None:
        """One policy update per run from the new transitions (arrays of shape (R, N))."""
        self._history = [*self._history, (transitions, self.policies.copy())]
        self._history = self._history[-(self.reuse + 1) :]
        merged = {
            f: np.concatenate([getattr(t, f) for t, _ in self._history], axis=1) for f in _FIELDS
        }
        history = np.array([policies for _, policies in self._history])
        if self.mixture == "mean":
            prior = history.mean(axis=0)
        else:
            runs, S = self.policies.shape[:2]
            counts = np.zeros((len(self._history), runs, S))
            for k, (t, _) in enumerate(self._history):
                for r in range(runs):
                    counts[k, r] = np.bincount(t.states[r], minlength=S)
            prior = mixture_policy(history, counts)
        for r in range(self.policies.shape[0]):
            samples = Samples(*(merged[f][r] for f in _FIELDS))
            result = policy_iteration_update(
                samples,
                prior[r],
                self.features,
                self.epsilon,
                ridge=self.ridge,
                pin_unsupported=self.pin_unsupported,
                entropy_loss=self.entropy_loss,
            )
            self.failures += not result.success
            self.policies[r] = result.policy


_FIELDS = ("states", "actions", "next_states", "rewards")
