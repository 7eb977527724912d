"""Episodic policy gradients of a linear softmax policy π(a | s) = softmax(W φ(s)).

For one-step episodes (a contextual bandit: state s_n, action a_n, return R_n) with behaviour
log-probabilities log μ(a_n | s_n):

- :func:`softmax_scores`: the score functions ψ_n = ∇_W log π(a_n | s_n) = (e_{a_n} − π(·|s_n))
  φ(s_n)ᵀ, flattened to (N, K·D).
- :func:`minimum_variance_baseline`: the per-parameter baseline that minimises the variance of
  the likelihood-ratio estimate, b_k = Σ_n ψ_{n,k}² R_n / Σ_n ψ_{n,k}² (Peters & Schaal 2008,
  "Reinforcement learning of motor skills with policy gradients", eq. for the optimal baseline).
- :func:`reinforce_gradient`: episodic REINFORCE, g = (1/N) Σ_n w_n ψ_n ⊙ (R_n − b) with
  importance ratios w_n = π/μ (1 on-policy).
- :func:`enac_gradient`: the episodic Natural Actor-Critic: the least-squares regression
  R_n ≈ ψ_nᵀ w + J (compatible function approximation; J the constant baseline) gives the
  natural gradient w = F⁻¹ g with the Fisher F = (1/N) Σ ψ_n ψ_nᵀ estimated from the scores.
- :func:`natural_step`: δ = η w / √(wᵀ F w), so that the quadratic KL estimate ½ δᵀ F δ = η²/2,
  with F the policy's exact Fisher at the batch's stimuli (:func:`fisher_quadratic`: all
  actions, not only the sampled ones; with fewer samples than K·D parameters the sampled-score
  Fisher is singular and a step normalised by it can move the policy arbitrarily far).

The tabular, average-reward versions for the Figure-1 toy problems are in
``reps.benchmarks.baselines``; they share :func:`minimum_variance_baseline`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reps.softmax import log_softmax
from reps.validation import check_positive


def minimum_variance_baseline(sum_sq: np.ndarray, sum_sq_return: np.ndarray) -> np.ndarray:
    """b_k = Σ ψ_k² R / Σ ψ_k² element-wise, 0 where Σ ψ_k² = 0.

    Args:
        sum_sq: Σ_n (w_n) ψ_{n,k}², any shape.
        sum_sq_return: Σ_n (w_n) ψ_{n,k}² R_n, the same shape.

    Returns:
        The per-parameter baseline, the same shape.
    """
    return np.divide(sum_sq_return, sum_sq, out=np.zeros_like(sum_sq_return), where=sum_sq > 0)


def softmax_scores(weights: np.ndarray, phi: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """ψ_n = ∇_W log π(a_n | s_n) = (e_{a_n} − π(·|s_n)) φ(s_n)ᵀ, flattened, shape (N, K·D).

    Args:
        weights: W (K, D).
        phi: features (N, D).
        actions: actions a_n (N,) in [0, K).

    Returns:
        The scores (N, K·D), row-major in (K, D).
    """
    n = len(actions)
    residual = -np.exp(log_softmax(phi @ weights.T))
    residual[np.arange(n), actions] += 1.0
    return (residual[:, :, None] * phi[:, None, :]).reshape(n, -1)


def importance_ratios(
    weights: np.ndarray, phi: np.ndarray, actions: np.ndarray, behaviour_log_prob: np.ndarray
) -> np.ndarray:
    """w_n = π_W(a_n | s_n) / μ(a_n | s_n) from the behaviour log-probabilities, (N,)."""
    log_pi = log_softmax(phi @ weights.T)[np.arange(len(actions)), actions]
    return np.exp(log_pi - np.asarray(behaviour_log_prob, dtype=float))


@dataclass(frozen=True)
class GradientEstimate:
    """A policy-gradient estimate.

    Attributes:
        direction: the ascent direction, shape (K, D) (vanilla or natural gradient).
        fisher: the Fisher estimate (1/N) Σ w_n ψ_n ψ_nᵀ, (K·D, K·D); None for REINFORCE.
        baseline: the baseline(s) used: (K·D,) for REINFORCE, the scalar J for eNAC.
        norm: ‖direction‖₂.
    """

    direction: np.ndarray = field(repr=False)
    fisher: np.ndarray | None = field(repr=False)
    baseline: np.ndarray = field(repr=False)
    norm: float


def reinforce_gradient(
    weights: np.ndarray,
    phi: np.ndarray,
    actions: np.ndarray,
    returns: np.ndarray,
    behaviour_log_prob: np.ndarray | None = None,
) -> GradientEstimate:
    """Episodic REINFORCE with the per-parameter minimum-variance baseline.

    g_k = (1/N) Σ_n w_n ψ_{n,k} (R_n − b_k), b_k = Σ w_n ψ_{n,k}² R_n / Σ w_n ψ_{n,k}².

    Args:
        weights: W (K, D).
        phi: features (N, D).
        actions: actions (N,).
        returns: returns R_n (N,).
        behaviour_log_prob: log μ(a_n | s_n) (N,); None: on-policy (w_n = 1).

    Returns:
        The ``GradientEstimate`` (direction (K, D)).
    """
    psi = softmax_scores(weights, phi, actions)
    r = np.asarray(returns, dtype=float)
    w = (
        np.ones(len(r))
        if behaviour_log_prob is None
        else importance_ratios(weights, phi, actions, behaviour_log_prob)
    )
    sq = psi * psi
    baseline = minimum_variance_baseline(w @ sq, (w * r) @ sq)
    g = ((w * r) @ psi - baseline * (w @ psi)) / len(r)
    return GradientEstimate(g.reshape(weights.shape), None, baseline, float(np.linalg.norm(g)))


def enac_gradient(
    weights: np.ndarray,
    phi: np.ndarray,
    actions: np.ndarray,
    returns: np.ndarray,
    behaviour_log_prob: np.ndarray | None = None,
    ridge: float = 1e-2,
) -> GradientEstimate:
    """The episodic Natural Actor-Critic gradient (Peters & Schaal 2008, Table 3).

    Solves the (importance-weighted) least squares R_n ≈ ψ_nᵀ w + J: with centred scores and
    returns this is F w = g, F = (1/N) Σ w_n ψ̃_n ψ̃_nᵀ, g = (1/N) Σ w_n ψ̃_n R̃_n. The softmax is
    invariant to adding one vector to every row of W, so F is singular along those directions;
    a ridge ``ridge · mean(diag F)`` makes the system definite and the minimum-norm w results.

    Args:
        weights: W (K, D).
        phi: features (N, D).
        actions: actions (N,).
        returns: returns R_n (N,).
        behaviour_log_prob: log μ(a_n | s_n) (N,); None: on-policy.
        ridge: relative Tikhonov regularisation of F.

    Returns:
        The ``GradientEstimate`` (direction = the natural gradient w (K, D), fisher = F, baseline
        = J).
    """
    psi = softmax_scores(weights, phi, actions)
    r = np.asarray(returns, dtype=float)
    n = len(r)
    w = (
        np.ones(n)
        if behaviour_log_prob is None
        else importance_ratios(weights, phi, actions, behaviour_log_prob)
    )
    wn = w / w.sum()
    psi_mean = wn @ psi
    r_mean = float(wn @ r)
    centred = psi - psi_mean
    fisher = (centred * wn[:, None]).T @ centred
    g = (wn * (r - r_mean)) @ centred
    scale = float(np.mean(np.diag(fisher))) or 1.0
    direction = np.linalg.solve(fisher + ridge * scale * np.eye(len(g)), g)
    baseline = np.asarray(r_mean - psi_mean @ direction)
    return GradientEstimate(
        direction.reshape(weights.shape), fisher, baseline, float(np.linalg.norm(direction))
    )


def fisher_quadratic(weights: np.ndarray, phi: np.ndarray, direction: np.ndarray) -> float:
    """δᵀ F δ for the policy's exact Fisher at the stimuli ``phi``, F = mean_n E_{a~π}[ψ ψᵀ].

    For the softmax policy E_{a~π(·|s)}[(ψᵀδ)²] = Var_{a~π(·|s)}[(Δ φ(s))_a] with Δ = δ as
    (K, D), so F is never formed; ½ δᵀ F δ is the second-order estimate of the mean
    KL(π_{W+δ} ‖ π_W) over the stimuli.

    Args:
        weights: W (K, D).
        phi: stimuli's features (N, D).
        direction: δ (K, D).

    Returns:
        δᵀ F δ ≥ 0.
    """
    pi = np.exp(log_softmax(phi @ weights.T))
    u = phi @ direction.T
    mean = np.sum(pi * u, axis=1)
    return float(np.mean(np.sum(pi * u * u, axis=1) - mean * mean))


def natural_step(direction: np.ndarray, curvature: float, step_size: float) -> np.ndarray:
    """δ = η w / √(wᵀ F w): the step whose quadratic KL estimate ½ δᵀ F δ is η²/2.

    Args:
        direction: the natural gradient w, any shape.
        curvature: wᵀ F w (e.g. :func:`fisher_quadratic`).
        step_size: η > 0.

    Returns:
        δ, the shape of ``direction``; zero when wᵀ F w = 0.

    Raises:
        ValueError: η not finite and > 0, or a curvature that is NaN or infinite.
    """
    step_size = check_positive("step_size", step_size)
    if not np.isfinite(curvature):
        raise ValueError(f"curvature must be finite, got {curvature}")
    if not curvature > 0:
        return np.zeros_like(direction)
    return direction * (step_size / np.sqrt(curvature))
