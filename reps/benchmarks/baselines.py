"""Policy-gradient baselines on the Gibbs (softmax) policy, for several runs in parallel.

- :class:`VanillaPolicyGradient`: the likelihood-ratio gradient of the average reward,
  g = (1/N) Σ_t ∇log π(a_t|s_t) (Q̂_t − b), with the differential return-to-go
  Q̂_t = Σ_{τ≥t} (r_τ − r̄) of the sampled stretch and the per-parameter minimum-variance baseline
  b_k = Σ_t ψ_{t,k}² Q̂_t / Σ_t ψ_{t,k}² (Peters & Schaal 2008).
- :class:`NaturalActorCritic`: the natural gradient w from an LSTD critic with the compatible
  features ψ = ∇log π for the advantage and unit (one-hot) state features for the differential
  value, r_t − r̄ ≈ ψ_tᵀ w + φ(s_t)ᵀ v − φ(s_{t+1})ᵀ v (Peters & Schaal 2008, average reward).

Both take steps with momentum, v ← β v + α g, θ ← θ + v. Their meta-parameters (α, β) are tuned
per problem by ``scripts/tune_baselines.py`` and recorded in
``reps/benchmarks/tuned_baselines.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reps.mdp import Transitions
from reps.policy_gradient import minimum_variance_baseline
from reps.softmax import softmax

TUNED_PATH = Path(__file__).with_name("tuned_baselines.json")


@dataclass(frozen=True)
class GradientConfig:
    """Meta-parameters of a gradient method.

    Attributes:
        learning_rate: α.
        momentum: β in [0, 1).
        ridge: Tikhonov regularisation of the NAC critic's linear system (unused by vanilla PG).
    """

    learning_rate: float
    momentum: float = 0.0
    ridge: float = 1e-3

    def __post_init__(self) -> None:
        if not np.isfinite(self.learning_rate) or self.learning_rate <= 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")
        if not 0.0 <= self.momentum < 1.0:
            raise ValueError(f"momentum must be in [0, 1), got {self.momentum}")
        if self.ridge < 0:
            raise ValueError(f"ridge must be >= 0, got {self.ridge}")


def policy_logits(policies: np.ndarray) -> np.ndarray:
    """Logits whose Gibbs policy is ``policies`` (log π, with zeros clipped to 1e-300)."""
    return np.log(np.clip(policies, 1e-300, None))


def score_features(policies: np.ndarray, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The non-zero block of ψ_t = ∇_θ log π(a_t|s_t): e_{a_t} − π(·|s_t), shape (R, N, A)."""
    runs = np.arange(policies.shape[0])[:, None]
    psi = -policies[runs, states]
    np.put_along_axis(
        psi, actions[..., None], np.take_along_axis(psi, actions[..., None], 2) + 1, 2
    )
    return psi


def differential_returns(rewards: np.ndarray) -> np.ndarray:
    """Q̂_t = Σ_{τ=t}^{N-1} (r_τ − r̄) per run, (R, N)."""
    centred = rewards - rewards.mean(axis=1, keepdims=True)
    return np.flip(np.cumsum(np.flip(centred, axis=1), axis=1), axis=1)


def vanilla_gradient(policies: np.ndarray, transitions: Transitions) -> np.ndarray:
    """The likelihood-ratio gradient estimate with the minimum-variance baseline, (R, S, A)."""
    R, S, A = policies.shape
    N = transitions.states.shape[1]
    psi = score_features(policies, transitions.states, transitions.actions)
    q_hat = differential_returns(transitions.rewards)[..., None]
    index = (np.repeat(np.arange(R), N), transitions.states.reshape(-1))
    sums = np.zeros((4, R, S, A))
    for i, values in enumerate((psi**2, psi**2 * q_hat, psi * q_hat, psi)):
        np.add.at(sums[i], index, values.reshape(R * N, A))
    s2, s2q, sq, s1 = sums
    baseline = minimum_variance_baseline(s2, s2q)
    return (sq - baseline * s1) / N


def natural_gradient(
    policies: np.ndarray, transitions: Transitions, ridge: float = 1e-3
) -> np.ndarray:
    """The natural gradient w from the LSTD critic with compatible features, (R, S, A)."""
    R, S, A = policies.shape
    N = transitions.states.shape[1]
    psi = score_features(policies, transitions.states, transitions.actions)
    D = S * A + S
    Z = np.zeros((R, N, D))
    X = np.zeros((R, N, D))
    runs, steps = np.meshgrid(np.arange(R), np.arange(N), indexing="ij")
    cols = transitions.states[..., None] * A + np.arange(A)
    Z[runs[..., None], steps[..., None], cols] = psi
    X[..., : S * A] = Z[..., : S * A]
    Z[runs, steps, S * A + transitions.states] = 1.0
    X[runs, steps, S * A + transitions.states] += 1.0
    X[runs, steps, S * A + transitions.next_states] -= 1.0
    y = transitions.rewards - transitions.rewards.mean(axis=1, keepdims=True)
    lhs = np.einsum("rnd,rne->rde", Z, X) / N + ridge * np.eye(D)
    rhs = np.einsum("rnd,rn->rd", Z, y) / N
    try:
        solution = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:  # a singular critic system: least squares run by run
        solution = np.stack([np.linalg.lstsq(lhs[r], rhs[r], rcond=None)[0] for r in range(R)])
    return solution[:, : S * A].reshape(R, S, A)


class _GradientLearner:
    """Shared momentum ascent on Gibbs logits; subclasses supply the gradient estimate."""

    def __init__(self, initial_policies: np.ndarray, config: GradientConfig) -> None:
        self.logits = policy_logits(np.asarray(initial_policies, dtype=np.float64))
        self.velocity = np.zeros_like(self.logits)
        self.config = config

    @property
    def policies(self) -> np.ndarray:
        """The current Gibbs policies (R, S, A)."""
        return softmax(self.logits)

    def gradient(self, transitions: Transitions) -> np.ndarray:
        """The ascent direction (R, S, A)."""
        raise NotImplementedError

    def update(self, transitions: Transitions) -> None:
        """One momentum step along the gradient estimated from the new transitions."""
        g = self.gradient(transitions)
        self.velocity = self.config.momentum * self.velocity + self.config.learning_rate * g
        self.logits = self.logits + self.velocity
        self.logits -= self.logits.max(axis=2, keepdims=True)


class VanillaPolicyGradient(_GradientLearner):
    """Vanilla policy gradient with the minimum-variance baseline and momentum."""

    def gradient(self, transitions: Transitions) -> np.ndarray:
        """The likelihood-ratio gradient estimate (R, S, A)."""
        return vanilla_gradient(self.policies, transitions)


class NaturalActorCritic(_GradientLearner):
    """Natural Actor-Critic (LSTD critic, compatible features, unit state basis) with momentum."""

    def gradient(self, transitions: Transitions) -> np.ndarray:
        """The natural gradient estimate (R, S, A)."""
        return natural_gradient(self.policies, transitions, self.config.ridge)


def tuned_config(method: str, problem: str, path: Path = TUNED_PATH) -> GradientConfig:
    """The recorded best meta-parameters of ``method`` ("vanilla_pg" or "nac") on ``problem``.

    Raises:
        FileNotFoundError: if the tuning record is missing.
        ValueError: if it has no entry for the method and problem.
    """
    record = json.loads(Path(path).read_text())
    try:
        entry = record["chosen"][problem][method]
    except KeyError:
        raise ValueError(f"no tuned meta-parameters for {method!r} on {problem!r}") from None
    return GradientConfig(
        learning_rate=entry["learning_rate"],
        momentum=entry["momentum"],
        ridge=entry.get("ridge", 1e-3),
    )
