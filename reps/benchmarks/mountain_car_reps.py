"""Sample-based REPS policy iteration (Table 2 of the paper) on Mountain Car with tile coding.

Each policy update k:

1. **Sampling.** ``cars`` cars run the current policy π_k for ``steps_per_update`` environment
   steps in total (``steps_per_update / cars`` steps each); a car whose episode ends restarts
   from the start distribution, and cars carry over between updates.
2. **Episode ends: the reset trick.** REPS bounds a *stationary* state-action distribution, so
   the episodic task is made continuing: an episode end is a transition back to the start
   distribution, E[φ(s')] = φ̄₀ = E_{s₀}[φ(s₀)]. The alternative, an absorbing goal state, has a
   stationary distribution concentrated on that state. The reset trick instead makes the
   stationary distribution the normalised visitation of whole episodes (a renewal process). We
   use the features of the state the car actually restarts from, an unbiased sample of φ̄₀:
   each car's samples then form one connected chain, Σ(φ(s') − φ(s)) telescopes to the cars'
   first and last states, and the on-policy samples nearly satisfy the stationarity constraint.
   *Measured* (20,000 uniform-policy samples): with φ̄₀ itself every episode leaves a mismatch
   φ̄₀ − φ(s₀), the dual had to drop 1.4% of the samples to meet stationarity and η collapsed
   to its lower bound (1e-8) for every ε from 0.01 to 1, which blew the policy up; with the
   realised restarts η is interior and KL = ε. A truncated episode (the step limit) is also a
   restart of the car, treated alike (reward 0).
3. **Reward.** Under the reset trick, -1 per step gives every policy the average reward -1, so
   the critic sees no difference between policies. By renewal-reward, reward 1 on reaching the
   goal (0 otherwise) has average reward P(goal) / E[episode length]: maximising it minimises
   the steps to the goal. (This is -1 per step plus a goal bonus, shifted by a constant; REPS
   is invariant to a constant shift of all rewards, and with the KL bound to their scale.)
4. **Critic.** The shared dual solver (``reps.dual.solve_dual``, the core of
   ``reps.policy_iteration.solve_bellman_dual``, called directly for its warm start θ₀ and
   iteration cap) on the per-sample rewards and sparse feature differences: V(s) = θᵀφ(s), the
   Bellman errors δ_i and η.
5. **Actor.** Table 2's update π_{k+1}(a|s) ∝ π_k(a|s) exp(δ(s, a)/η) needs δ at states and
   actions that were not sampled; the policy is a Gibbs policy over tile features,
   π(a|s) ∝ exp(w_aᵀφ(s)), π_0 (w = 0) uniform. Two fits (``actor``):

   - ``"wml"`` (default): weighted maximum likelihood of the Gibbs policy to the dual's sample
     weights p_i ∝ exp(δ_i/η) (:func:`fit_gibbs_policy`), which is what the dual prescribes:
     p(s, a) = q(s, a) exp(δ/η)/Z, so its conditional is π_q(a|s) exp(δ/η) normalised, and
     every sample of a tile neighbourhood informs all three actions there.
   - ``"regression"``: for each action a, a ridge regression δ̂(s, a) = β_aᵀφ(s) of the centred
     errors δ_i − δ̄ on the samples that took a; the update is exactly w_a ← w_a + β_a/η.

   The KL bound is on sample weights, not on the generalised policy, so the step towards the
   fit is cut (never raised) where the mean per-state KL(π_{k+1} ‖ π_k) at the sampled states
   would exceed ε (:func:`reps.softmax.bounded_logit_step`).
6. **Sample re-use** (footnote 2, ``reuse`` > 1): the critic uses the last ``reuse`` blocks
   (per car they still form one chain, so the reset trick carries over) with q uniform over
   them, and the likelihood actor is relative to the mixture of the policies that generated
   them (``actor_prior="mixture"``) or, importance-weighted, to π_k (``"current"``). An update
   is skipped only when no sample of the window reached the goal.

   *Measured* (4 runs, 16 blocks of 5000 steps, median steps per goal episode over the last 3
   blocks; lower is better): regression actor ε 0.5: 167; wml ε 0.5: 120, ε 1: 110, ε 2: 87,
   ε 4: 324; wml ε 1 with 50 cars: 88; re-use (wml, ε 2, 2 blocks) mixture 102, current 195;
   re-use with the regression actor (ε 0.5, 3 blocks): 301. Re-use slowed learning here.
   With wml ε 2: critic cap 1000 instead of 300: 257; 20 cars: 90; actor_ridge 30: 87, but
   149 (10 runs, against 110 with ridge 1).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.special import logsumexp

from reps.benchmarks.mountain_car import (
    N_ACTIONS,
    EpisodeLog,
    EpisodeRecorder,
    VectorMountainCar,
    default_tile_coder,
)
from reps.benchmarks.tile_coding import TileCoder
from reps.dual import DualSolution, solve_dual
from reps.softmax import (
    FitOptions,
    bounded_logit_step,
    fit_weighted_logistic,
    gumbel_max_sample,
    largest_feasible_step,
    log_softmax,
    mean_entropy,
)

ACTORS = ("regression", "wml")
ACTOR_PRIORS = ("mixture", "current")


@dataclass(frozen=True)
class RepsMountainCarConfig:
    """Meta-parameters of REPS policy iteration on Mountain Car.

    Attributes:
        epsilon: the KL bound ε per update.
        steps_per_update: environment steps N sampled per policy update.
        cars: cars sampling in parallel (must divide ``steps_per_update``).
        ridge: L2 regularisation of the per-action regression of the Bellman errors.
        dual_iterations: L-BFGS-B iterations of the dual per update (warm-started from the
            previous update's θ).
        max_steps: step limit per episode (truncation).
        start: start distribution of the cars.
        n_tilings: tilings of the shared tile coder.
        intervals: intervals per dimension of the tile coder.
        reuse: blocks of samples (the current and the ``reuse - 1`` previous ones) in the
            critic and the actor (footnote 2 of the paper); 1 is Table 2 without re-use.
        actor: ``"regression"`` (per-action ridge regression of δ, added to the logits) or
            ``"wml"`` (weighted maximum likelihood of the Gibbs policy to the REPS weights).
        actor_prior: with re-use, which policy the likelihood actor's update is relative to:
            ``"mixture"`` (footnote 2: the mixture of the policies that generated the samples)
            or ``"current"`` (Table 2: π_k, the mixture importance-weighted to π_k).
        actor_ridge: the weighted maximum likelihood's L2 pull towards the current weights, in
            units of one sample per feature.
        actor_iterations: L-BFGS-B iterations of the weighted maximum likelihood fit.
        entropy_loss: optional bound (nats per update) on the drop of the policy's mean entropy
            at the sampled states: the actor's step is shortened further to meet it (in the
            manner of MORE); None (default) bounds only the KL.
    """

    epsilon: float = 1.0
    steps_per_update: int = 5000
    cars: int = 10
    ridge: float = 1.0
    dual_iterations: int = 300
    max_steps: int = 1000
    start: str = "uniform"
    n_tilings: int = 10
    intervals: int = 8
    reuse: int = 1
    actor: str = "wml"
    actor_prior: str = "mixture"
    actor_ridge: float = 1.0
    actor_iterations: int = 200
    entropy_loss: float | None = None

    def __post_init__(self) -> None:
        if self.entropy_loss is not None and not 0 <= self.entropy_loss < np.inf:
            raise ValueError("entropy_loss must be finite and >= 0")
        if not self.epsilon > 0 or not self.ridge > 0 or not self.actor_ridge > 0:
            raise ValueError("epsilon, ridge and actor_ridge must be positive")
        if self.reuse <= 0 or self.actor_iterations <= 0:
            raise ValueError("reuse and actor_iterations must be positive")
        if self.actor not in ACTORS:
            raise ValueError(f"actor must be one of {ACTORS}")
        if self.actor_prior not in ACTOR_PRIORS:
            raise ValueError(f"actor_prior must be one of {ACTOR_PRIORS}")
        if self.cars <= 0 or self.steps_per_update <= 0 or self.steps_per_update % self.cars:
            raise ValueError("cars must be positive and divide steps_per_update")
        if self.max_steps <= 0:
            raise ValueError("max_steps must be positive")


@dataclass(frozen=True)
class UpdateStats:
    """Diagnostics of one REPS update.

    Attributes:
        eta: the dual's temperature.
        kl: KL(p ‖ q) of the sample weights.
        goals: goal transitions among the samples.
        success: the dual solver's success flag.
        skipped: True when no sample (of the re-used blocks) reached the goal (no information;
            the policy is kept).
        actor_fraction: the fraction of the step towards the fit that the actor took (for the
            regression actor η / η_a); 1 unless the generalised policy would have moved
            further than ε.
    """

    eta: float
    kl: float
    goals: int
    success: bool
    skipped: bool
    actor_fraction: float


@dataclass(frozen=True)
class RepsMountainCarResult:
    """The outcome of :func:`reps_mountain_car`.

    Attributes:
        episodes: the completed episodes (one lane).
        weights: (3, n_features) final Gibbs-policy weights.
        updates: per-update diagnostics.
    """

    episodes: EpisodeLog
    weights: np.ndarray
    updates: tuple[UpdateStats, ...]


def policy_logits(weights: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Logits w_aᵀφ(s) of the Gibbs policy, (N, 3), from active tile indices (N, T)."""
    return weights[:, idx].sum(axis=-1).T


def feature_differences(idx: np.ndarray, next_idx: np.ndarray, n_features: int) -> sp.csr_matrix:
    """Sparse rows φ(s') − φ(s) of the samples, (M, d) CSR.

    Args:
        idx: (M, T) active tiles of s.
        next_idx: (M, T) active tiles of s' (at an episode end: of the restarted state).
        n_features: feature count d.
    """
    m, t = idx.shape
    rows = np.repeat(np.arange(m), t)
    return sp.coo_matrix(
        (
            np.concatenate([np.ones(m * t), -np.ones(m * t)]),
            (np.concatenate([rows, rows]), np.concatenate([next_idx.ravel(), idx.ravel()])),
        ),
        shape=(m, n_features),
    ).tocsr()


def tile_matrix(idx: np.ndarray, n_features: int) -> sp.csr_matrix:
    """Sparse binary feature rows φ(s), (M, d) CSR, from active tile indices (M, T)."""
    m, t = idx.shape
    return sp.csr_matrix(
        (np.ones(m * t), idx.ravel(), np.arange(0, m * t + 1, t)), shape=(m, n_features)
    )


def regress_bellman_errors(
    idx: np.ndarray, actions: np.ndarray, delta: np.ndarray, n_features: int, ridge: float
) -> np.ndarray:
    """Per-action ridge regression of the centred Bellman errors on tile features.

    Args:
        idx: (M, T) active tiles of the sampled states.
        actions: (M,) actions taken.
        delta: (M,) Bellman errors.
        n_features: feature count d.
        ridge: L2 regularisation.

    Returns:
        (3, d) coefficients β with δ̂(s, a) = β_aᵀφ(s) ≈ δ(s, a) − mean(δ).
    """
    centred = delta - delta.mean()
    beta = np.zeros((N_ACTIONS, n_features))
    for a in range(N_ACTIONS):
        rows = np.flatnonzero(actions == a)
        if rows.size == 0:
            continue
        phi = tile_matrix(idx[rows], n_features)
        gram = (phi.T @ phi).toarray() + ridge * np.eye(n_features)
        beta[a] = np.linalg.solve(gram, phi.T @ centred[rows])
    return beta


def mixture_ratio(
    behaviour: list[np.ndarray], target: np.ndarray, idx: np.ndarray, actions: np.ndarray
) -> np.ndarray:
    """Importance ratios π(a_i|s_i) / π_mix(a_i|s_i) of a Gibbs policy to a mixture of them.

    Args:
        behaviour: the weights (3, d) of the policies that generated the samples, mixed equally
            (each generated the same number of samples).
        target: the weights (3, d) of the target policy.
        idx: (M, T) active tiles of the sampled states.
        actions: (M,) actions taken.

    Returns:
        (M,) ratios.
    """
    rows = np.arange(actions.size)

    def log_prob(w: np.ndarray) -> np.ndarray:
        return log_softmax(policy_logits(w, idx), method="logsumexp")[rows, actions]

    log_mix = logsumexp(np.stack([log_prob(w) for w in behaviour]), axis=0) - np.log(len(behaviour))
    return np.exp(log_prob(target) - log_mix)


def fit_gibbs_policy(
    idx: np.ndarray,
    actions: np.ndarray,
    sample_weights: np.ndarray,
    weights0: np.ndarray,
    ridge: float,
    max_iterations: int = 200,
) -> np.ndarray:
    """Weighted maximum likelihood of the Gibbs policy π(a|s) ∝ exp(w_aᵀφ(s)).

    Minimises Σ_i p_i (−log π_w(a_i|s_i)) + ridge / (2M) ‖w − w₀‖² (convex) with L-BFGS-B
    from w₀ (:func:`reps.softmax.fit_weighted_logistic` on the sparse tile features, the
    weights used as given). With p the REPS weights of samples drawn from
    q(s, a) = μ(s) π_q(a|s), the likelihood's maximiser over all policies is
    p(a|s) ∝ π_q(a|s) exp(δ(s, a)/η): the paper's actor relative to the policy (or mixture of
    policies) that generated the samples, with every sample of a tile neighbourhood informing
    every action there.

    Args:
        idx: (M, T) active tiles of the sampled states.
        actions: (M,) actions taken.
        sample_weights: (M,) non-negative weights p_i, summing to 1.
        weights0: (3, d) starting weights w₀ (the current policy), also the prior mean.
        ridge: L2 pull towards w₀, in units of one sample per feature.
        max_iterations: L-BFGS-B iteration limit.

    Returns:
        (3, d) fitted weights.
    """
    return fit_weighted_logistic(
        tile_matrix(idx, weights0.shape[1]),
        actions,
        sample_weights,
        weights0,
        l2=ridge / actions.size,
        normalize=False,
        form="log_probabilities",
        options=FitOptions(max_iter=max_iterations, gtol=1e-10, ftol=None),
    )


#: One block of samples: active tiles of s and s' (M, T), actions (M,), goal flags (M,) and the
#: policy weights (3, d) that generated them.
Block = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def sample_block(
    env: VectorMountainCar,
    coder: TileCoder,
    weights: np.ndarray,
    horizon: int,
    rng: np.random.Generator,
    recorder: EpisodeRecorder,
) -> Block:
    """Run the Gibbs policy ``weights`` on every car for ``horizon`` steps (the reset trick).

    A car whose episode ends restarts; its sample's s' is the state it restarts from. The
    completed episodes go to ``recorder``.
    """
    shape = (horizon, env.n)
    idx = np.empty((*shape, coder.n_tilings), dtype=np.int64)
    next_idx = np.empty_like(idx)
    actions = np.empty(shape, dtype=np.int64)
    at_goal = np.empty(shape, dtype=bool)
    current = coder.indices(env.states)
    for t in range(horizon):
        a = gumbel_max_sample(policy_logits(weights, current), rng)
        batch = env.step(a)
        recorder.add(batch)
        idx[t], actions[t], at_goal[t] = current, a, batch.at_goal
        current = coder.indices(batch.next_states)
        done = batch.at_goal | batch.truncated
        if done.any():
            current[done] = coder.indices(env.states[done])
        next_idx[t] = current
    flat = (-1, coder.n_tilings)
    return idx.reshape(flat), next_idx.reshape(flat), actions.ravel(), at_goal.ravel(), weights


def actor_step(
    config: RepsMountainCarConfig,
    dual: DualSolution,
    weights: np.ndarray,
    idx: np.ndarray,
    actions: np.ndarray,
    behaviour: list[np.ndarray],
) -> tuple[np.ndarray, float]:
    """The actor (``config.actor``): the policy weights after one update.

    Args:
        config: the meta-parameters.
        dual: the critic's solution on the samples.
        weights: (3, d) the current policy's weights π_k.
        idx: (M, T) active tiles of the sampled states.
        actions: (M,) actions taken.
        behaviour: the weights (3, d) of the policies that generated the samples' blocks.

    Returns:
        The new weights (3, d) and the fraction of the step towards the fit that was taken.
    """
    logits = policy_logits(weights, idx)
    if config.actor == "wml":
        sample_weights = dual.weights
        if config.actor_prior == "current" and len(behaviour) > 1:
            sample_weights = sample_weights * mixture_ratio(behaviour, weights, idx, actions)
            sample_weights = sample_weights / sample_weights.sum()
        fitted = fit_gibbs_policy(
            idx, actions, sample_weights, weights, config.actor_ridge, config.actor_iterations
        )
        direction, unit = fitted - weights, 1.0
    else:
        direction = regress_bellman_errors(idx, actions, dual.delta, weights.shape[1], config.ridge)
        unit = 1.0 / dual.eta
    advantage = policy_logits(direction, idx)
    step_size = bounded_logit_step(logits, advantage, unit, config.epsilon, method="logsumexp")
    if config.entropy_loss is not None:
        step_size = entropy_bounded_logit_step(logits, advantage, step_size, config.entropy_loss)
    fraction = step_size if config.actor == "wml" else step_size * dual.eta
    return weights + step_size * direction, fraction


def entropy_bounded_logit_step(
    logits: np.ndarray, advantage: np.ndarray, max_step: float, entropy_loss: float
) -> float:
    """The largest step β ≤ ``max_step`` whose mean entropy drops by at most ``entropy_loss``.

    The policy with step β has logits + β · advantage at the sampled states; its mean entropy
    must stay ≥ the current mean entropy − ``entropy_loss``. β = 0 is feasible and only feasible
    steps are returned (:func:`reps.softmax.largest_feasible_step`, 50 bisection steps).

    Args:
        logits: (M, K) current logits at the sampled states.
        advantage: (M, K) the step's direction in logits.
        max_step: the largest step allowed (e.g. the KL-bounded step).
        entropy_loss: the allowed drop (nats, ≥ 0).

    Returns:
        The step β.
    """
    floor = mean_entropy(log_softmax(logits, method="logsumexp")) - entropy_loss

    def feasible(step: float) -> bool:
        log_new = log_softmax(logits + step * advantage, method="logsumexp")
        return mean_entropy(log_new) >= floor

    return largest_feasible_step(feasible, max_step, 50)


def reps_mountain_car(
    config: RepsMountainCarConfig,
    n_updates: int,
    seed: int | list[int],
    progress: Callable[[int, int, dict], None] | None = None,
) -> RepsMountainCarResult:
    """Run REPS policy iteration on Mountain Car from the uniform policy.

    Args:
        config: the meta-parameters.
        n_updates: policy updates (each after ``config.steps_per_update`` environment steps).
        seed: seed of the numpy Generator for starts and actions.
        progress: optional callback ``progress(done, total, info)`` after every update.

    Returns:
        The completed episodes, the final policy weights and per-update diagnostics.
    """
    if n_updates <= 0:
        raise ValueError("n_updates must be positive")
    rng = np.random.default_rng(seed)
    coder = default_tile_coder(config.n_tilings, config.intervals)
    theta = np.zeros(coder.n_features)
    env = VectorMountainCar(config.cars, rng, max_steps=config.max_steps, start=config.start)
    recorder = EpisodeRecorder(1, cars_per_lane=config.cars)
    weights = np.zeros((N_ACTIONS, coder.n_features))
    horizon = config.steps_per_update // config.cars
    stats: list[UpdateStats] = []
    window: deque[Block] = deque(maxlen=config.reuse)
    for k in range(n_updates):
        window.append(sample_block(env, coder, weights, horizon, rng, recorder))
        # Each car's samples over the window form one chain (cars carry over between blocks).
        idx, next_idx, actions, at_goal = (
            np.concatenate([block[i] for block in window]) for i in range(4)
        )
        goals = int(at_goal.sum())
        if goals == 0:
            stats.append(UpdateStats(np.nan, 0.0, 0, True, True, 0.0))
        else:
            m = actions.size
            dual = solve_dual(
                at_goal.astype(float),
                feature_differences(idx, next_idx, coder.n_features),
                config.epsilon,
                np.full(m, 1.0 / m),
                theta0=theta,
                max_iterations=config.dual_iterations,
            )
            theta = dual.theta
            behaviour = [block[4] for block in window]
            weights, fraction = actor_step(config, dual, weights, idx, actions, behaviour)
            stats.append(UpdateStats(dual.eta, dual.kl, goals, dual.success, False, fraction))
        if progress is not None:
            log = recorder.log()
            recent = log.lengths[0][-20:]
            progress(k + 1, n_updates, {"steps": float(recent.mean()) if recent.size else None})
    return RepsMountainCarResult(recorder.log(), weights, tuple(stats))
