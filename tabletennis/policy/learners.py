"""Learners of the gating π(i | s) = softmax(W φ(s)) from (φ, primitive, reward) batches.

Every learner is a pure update ``(W, state, batch, rng) -> LearnerStep(W', state', diagnostics)``
on the same gating (K primitives × D ``StimulusFeatures``) and the same batches of episodes; the
``state`` is what the learner keeps besides W (a velocity, a posterior) as a dict of arrays, so a
training checkpoint holds it. The methods (``METHODS``):

- ``reps``: contextual episodic REPS, ``tabletennis.policy.gating.reps_gating_update`` (plain
  and the remedies); both the REPS weights' KL and the gating's mean KL are ≤ ε.
- ``reinforce``: episodic REINFORCE with the per-parameter minimum-variance baseline
  (``reps.policy_gradient.reinforce_gradient``), W ← W + v, v ← β v + α g.
- ``enac``: the episodic Natural Actor-Critic (``reps.policy_gradient.enac_gradient``): the
  natural gradient w = F̂⁻¹ g from the sampled scores' Fisher (ridge-regularised), and the
  normalised step δ = η w / √(wᵀ F w) with the gating's exact Fisher F on the batch's stimuli,
  so that the quadratic KL estimate ½ δᵀ F δ is η²/2 every update.
- ``thompson``: linear Thompson sampling over the primitives (``reps.bandits``): per-primitive
  Bayesian linear regression of the reward on φ. Its gating for play is **one posterior draw
  per iteration at a temperature**, W = θ̃ / τ, i.e. π(i | s) = softmax(θ̃ φ(s) / τ): the
  probabilities (and the logged behaviour log-probabilities) are exact, and as τ → 0 this is
  Thompson sampling with one draw per batch (a batched Thompson sampler, which explores less
  within a batch than one draw per episode would). The first batch is played by the initial
  gating; the prior mean is zero. The learned gating a run returns is the posterior mean at the
  same temperature (``final_weights``).
- ``linucb``: LinUCB over the primitives (Li et al. 2010) on the same per-primitive ridge
  regression (``reps.bandits.LinearPosterior`` with σ² = 1, A_i = λ I + Σ φ φᵀ). Its upper
  confidence score μ_iᵀ φ + α √(φᵀ A_i⁻¹ φ) is not linear in φ, so it is played by a
  ``BonusGating``: π(i | s) = softmax((μ_iᵀ φ(s) + α √(φᵀ A_i⁻¹ φ)) / τ), with exact (logged)
  probabilities; as τ → 0 it is LinUCB's argmax. W = μ / τ is the exploitation part and the
  learned gating (``final_weights``); with the isotropic prior the first batch's bonus is the
  same for every primitive, so the first batch is played by the initial gating exactly.

Each learner holds its settings (``tabletennis.policy.learner_settings``: one default and one
check per meta-parameter; the defaults are the values chosen by ``scripts/tune_learners.py`` on
the synthetic contextual bandit of the tests, recorded in
``tabletennis/policy/tuned_learners.json``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from reps.bandits import LinearPosterior
from reps.policy_gradient import (
    enac_gradient,
    fisher_quadratic,
    natural_step,
    reinforce_gradient,
)
from reps.softmax import log_softmax, mean_entropy, mean_kl, sample_categorical
from tabletennis.base.defaults import (
    METHODS as METHODS,  # re-exported: stated in tabletennis.base.defaults
)
from tabletennis.base.defaults import TUNED_PATH as TUNED_PATH
from tabletennis.base.defaults import tuned_default as tuned_default
from tabletennis.base.errors import UsageError
from tabletennis.base.limits import check_finite_weights
from tabletennis.base.schema import require_array
from tabletennis.policy.gating import GatingPolicy, model_reps_update, reps_gating_update
from tabletennis.policy.learner_settings import (
    EnacSettings,
    LinUcbSettings,
    ReinforceSettings,
    RepsSettings,
    ThompsonSettings,
)
from tabletennis.stimulus.types import Stimulus

State = dict[str, np.ndarray]


@dataclass(frozen=True)
class Batch:
    """The samples of one update.

    Attributes:
        phi: features φ(s_n) (N, D).
        actions: primitives played (N,).
        rewards: rewards R_n (N,).
        log_prob: behaviour log-probabilities log μ(a_n | s_n) (N,).
        sample_weights: optional importance weights of re-used samples (REPS only).
        constraint_phi: stimuli where the KL and entropy are measured (default ``phi``).
    """

    phi: np.ndarray = field(repr=False)
    actions: np.ndarray = field(repr=False)
    rewards: np.ndarray = field(repr=False)
    log_prob: np.ndarray = field(repr=False)
    sample_weights: np.ndarray | None = field(default=None, repr=False)
    constraint_phi: np.ndarray | None = field(default=None, repr=False)

    @property
    def stimuli(self) -> np.ndarray:
        """The stimuli's features where the diagnostics are measured."""
        return self.phi if self.constraint_phi is None else self.constraint_phi


@dataclass(frozen=True)
class LearnerStep:
    """The result of one update.

    Attributes:
        weights: the W that plays the next iteration (K, D).
        state: the learner's state after the update.
        diagnostics: JSON-ready numbers for metrics.jsonl; every learner gives ``entropy``,
            ``entropy_after``, ``gating_kl`` (mean KL(new ‖ old) on the batch's stimuli),
            ``step``, ``skipped`` and ``reason``; REPS adds ``kl`` (its weights' KL), ``eta``...
    """

    weights: np.ndarray = field(repr=False)
    state: State = field(repr=False)
    diagnostics: dict[str, Any]


class Learner(Protocol):
    """What the training loop needs of a learner."""

    name: str

    def initial_state(self, weights: np.ndarray) -> State:
        """The state before the first update."""
        ...

    def update(
        self, weights: np.ndarray, state: State, batch: Batch, rng: np.random.Generator
    ) -> LearnerStep:
        """One update from a batch."""
        ...

    def final_weights(self, weights: np.ndarray, state: State) -> np.ndarray:
        """The learned gating's W at the end of a run."""
        ...

    def behaviour(self, policy: GatingPolicy, state: State) -> GatingPolicy | BonusGating:
        """The gating that plays the next batch (``policy`` itself but for LinUCB)."""
        ...


def _checked(name: str, step: LearnerStep) -> LearnerStep:
    """``step`` after checking that its weights and state are finite and readable.

    Raises:
        UsageError: the update diverged (meta-parameters out of their useful range).
    """
    check_finite_weights(step.weights, f"{name} update")
    for key, value in step.state.items():
        if not np.all(np.isfinite(value)):
            raise UsageError(f"{name} update diverged: its state {key!r} is not finite")
    return step


def bonus_logits(
    phi: np.ndarray, weights: np.ndarray, covariance: np.ndarray, scale: float
) -> np.ndarray:
    """W φ + c √(φᵀ Σ_i φ) for features (N, D), W (K, D), Σ (K, D, D); (N, K)."""
    bonus = np.sqrt(np.einsum("nd,kde,ne->nk", phi, covariance, phi))
    return phi @ weights.T + scale * bonus


@dataclass(frozen=True, eq=False)
class BonusGating:
    """A gating with an exploration bonus: π(i | s) = softmax(W φ(s) + c √(φᵀ Σ_i φ)).

    It offers what ``tabletennis.runs.evaluation.play_policy`` asks of a gating (``phi``,
    ``log_probabilities``, ``sample``, ``greedy``), with exact probabilities.

    Attributes:
        policy: the gating whose W gives the linear part (its features, library, name).
        covariance: Σ_i, (K, D, D), symmetric positive definite.
        bonus_scale: c ≥ 0.
    """

    policy: GatingPolicy
    covariance: np.ndarray = field(repr=False)
    bonus_scale: float

    @property
    def name(self) -> str:  # noqa: D102
        return self.policy.name

    @property
    def num_primitives(self) -> int:  # noqa: D102
        return self.policy.num_primitives

    def check_library(self, library: Any) -> None:  # noqa: D102
        self.policy.check_library(library)

    def phi(self, stimulus: Stimulus) -> np.ndarray:
        """Features φ(s) of a batch of stimuli, (N, D)."""
        return self.policy.phi(stimulus)

    def logits_of(self, phi: np.ndarray) -> np.ndarray:
        """W φ + c √(φᵀ Σ_i φ) for features (N, D), (N, K)."""
        return bonus_logits(phi, self.policy.weights, self.covariance, self.bonus_scale)

    def log_probabilities(self, stimulus: Stimulus) -> np.ndarray:
        """Log-probabilities log π(· | s), (N, K)."""
        return log_softmax(self.logits_of(self.phi(stimulus)))

    def probabilities(self, stimulus: Stimulus) -> np.ndarray:
        """π(· | s), (N, K)."""
        return np.exp(self.log_probabilities(stimulus))

    def sample(self, stimulus: Stimulus, rng: np.random.Generator) -> np.ndarray:
        """One primitive per stimulus, (N,) int; one uniform draw per stimulus from ``rng``."""
        return sample_categorical(self.probabilities(stimulus), rng)

    def greedy(self, stimulus: Stimulus) -> np.ndarray:
        """The highest-scoring primitive per stimulus, (N,) int."""
        return np.argmax(self.log_probabilities(stimulus), axis=1)


def _policy_change(old: np.ndarray, new: np.ndarray, phi: np.ndarray) -> dict[str, float]:
    log_old = log_softmax(phi @ old.T)
    log_new = log_softmax(phi @ new.T)
    return {
        "entropy": mean_entropy(log_old),
        "entropy_after": mean_entropy(log_new),
        "gating_kl": mean_kl(log_new, log_old),
    }


@dataclass(frozen=True)
class RepsLearner:
    """Contextual episodic REPS, sample-based or model-based (``RepsSettings.model``).

    Sample-based (``reps_gating_update``) it is stateless; model-based (``model_reps_update``)
    its state is the reward model's posterior (A, b), updated by every batch.
    """

    settings: RepsSettings = field(default_factory=RepsSettings)
    name: ClassVar[str] = "reps"

    def initial_state(self, weights: np.ndarray) -> State:  # noqa: D102
        if self.settings.model == "none":
            return {}
        return _posterior_state(
            LinearPosterior.prior(np.zeros_like(weights), self.settings.model_ridge)
        )

    def update(  # noqa: D102
        self, weights: np.ndarray, state: State, batch: Batch, rng: np.random.Generator
    ) -> LearnerStep:
        if self.settings.model == "none":
            u = reps_gating_update(
                weights,
                batch.phi,
                batch.actions,
                batch.rewards,
                self.settings,
                sample_weights=batch.sample_weights,
                constraint_phi=batch.constraint_phi,
            )
        else:
            posterior = _posterior(state).update(batch.phi, batch.actions, batch.rewards, 1.0)
            state = _posterior_state(posterior)
            u = model_reps_update(weights, posterior.mean, batch.stimuli, self.settings)
        diagnostics = {
            "kl": u.reps_kl,
            "eta": None if np.isnan(u.eta) else u.eta,
            "entropy": u.entropy_before,
            "entropy_after": u.entropy_after,
            "gating_kl": u.gating_kl,
            "fit_kl": u.fit_kl,
            "step": u.step,
            "effective_samples": u.effective_samples,
            "skipped": u.skipped,
            "reason": u.reason,
        }
        return _checked(self.name, LearnerStep(u.weights, state, diagnostics))

    def final_weights(self, weights: np.ndarray, state: State) -> np.ndarray:  # noqa: D102
        return weights

    def behaviour(self, policy: GatingPolicy, state: State) -> GatingPolicy:  # noqa: D102
        return policy


def reinforce_update(
    weights: np.ndarray,
    velocity: np.ndarray,
    batch: Batch,
    learning_rate: float,
    momentum: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """One REINFORCE step: v' = β v + α g, W' = W + v'; returns (W', v', ‖g‖)."""
    g = reinforce_gradient(weights, batch.phi, batch.actions, batch.rewards, batch.log_prob)
    new_velocity = momentum * velocity + learning_rate * g.direction
    return weights + new_velocity, new_velocity, g.norm


@dataclass(frozen=True)
class ReinforceLearner:
    """Episodic REINFORCE with the minimum-variance baseline and momentum; state: velocity."""

    settings: ReinforceSettings = field(default_factory=ReinforceSettings)
    name: ClassVar[str] = "reinforce"

    def initial_state(self, weights: np.ndarray) -> State:  # noqa: D102
        return {"velocity": np.zeros_like(weights)}

    def update(  # noqa: D102
        self, weights: np.ndarray, state: State, batch: Batch, rng: np.random.Generator
    ) -> LearnerStep:
        new, velocity, norm = reinforce_update(
            weights, state["velocity"], batch, self.settings.learning_rate, self.settings.momentum
        )
        diagnostics = _policy_change(weights, new, batch.stimuli)
        diagnostics |= {
            "gradient_norm": norm,
            "step": float(np.linalg.norm(new - weights)),
            "skipped": False,
            "reason": "",
        }
        return _checked(self.name, LearnerStep(new, {"velocity": velocity}, diagnostics))

    def final_weights(self, weights: np.ndarray, state: State) -> np.ndarray:  # noqa: D102
        return weights

    def behaviour(self, policy: GatingPolicy, state: State) -> GatingPolicy:  # noqa: D102
        return policy


def enac_update(
    weights: np.ndarray, batch: Batch, step_size: float, ridge: float
) -> tuple[np.ndarray, float, float]:
    """One eNAC step W' = W + η w / √(wᵀ F w); returns (W', ½ δᵀ F δ, ‖w‖).

    w is eNAC's regression estimate; F, for the step's length, is the gating's exact Fisher on
    the batch's stimuli, so ½ δᵀ F δ = η²/2 is the second-order estimate of the mean KL.
    """
    g = enac_gradient(weights, batch.phi, batch.actions, batch.rewards, batch.log_prob, ridge)
    curvature = fisher_quadratic(weights, batch.stimuli, g.direction)
    delta = natural_step(g.direction, curvature, step_size)
    return weights + delta, 0.5 * fisher_quadratic(weights, batch.stimuli, delta), g.norm


@dataclass(frozen=True)
class EnacLearner:
    """The episodic Natural Actor-Critic with the normalised natural step; stateless.

    Attributes:
        settings: the step size.
        ridge: the ridge of eNAC's regression (its sampled Fisher estimate).
    """

    settings: EnacSettings = field(default_factory=EnacSettings)
    ridge: float = 1e-2
    name: ClassVar[str] = "enac"

    def initial_state(self, weights: np.ndarray) -> State:  # noqa: D102
        return {}

    def update(  # noqa: D102
        self, weights: np.ndarray, state: State, batch: Batch, rng: np.random.Generator
    ) -> LearnerStep:
        if np.ptp(batch.rewards) == 0.0:
            diagnostics = _policy_change(weights, weights, batch.stimuli)
            diagnostics |= {"quadratic_kl": 0.0, "gradient_norm": 0.0, "step": 0.0}
            diagnostics |= {"skipped": True, "reason": "all rewards equal"}
            return LearnerStep(weights.copy(), {}, diagnostics)
        new, quadratic_kl, norm = enac_update(weights, batch, self.settings.step_size, self.ridge)
        diagnostics = _policy_change(weights, new, batch.stimuli)
        diagnostics |= {
            "quadratic_kl": quadratic_kl,
            "gradient_norm": norm,
            "step": float(np.linalg.norm(new - weights)),
            "skipped": False,
            "reason": "",
        }
        return _checked(self.name, LearnerStep(new, {}, diagnostics))

    def final_weights(self, weights: np.ndarray, state: State) -> np.ndarray:  # noqa: D102
        return weights

    def behaviour(self, policy: GatingPolicy, state: State) -> GatingPolicy:  # noqa: D102
        return policy


def _posterior(state: State) -> LinearPosterior:
    """The per-primitive posterior (A, b) a Thompson or LinUCB state holds."""
    return LinearPosterior(state["precision"], state["shift"])


def _posterior_state(posterior: LinearPosterior) -> State:
    """The learner state (checkpointed arrays) of a posterior."""
    return {"precision": posterior.precision, "shift": posterior.shift}


@dataclass(frozen=True)
class ThompsonLearner:
    """Linear Thompson sampling over the primitives; state: the posterior (A, b)."""

    settings: ThompsonSettings = field(default_factory=ThompsonSettings)
    name: ClassVar[str] = "thompson"

    def initial_state(self, weights: np.ndarray) -> State:  # noqa: D102
        prior = LinearPosterior.prior(np.zeros_like(weights), self.settings.prior_precision)
        return _posterior_state(prior)

    def update(  # noqa: D102
        self, weights: np.ndarray, state: State, batch: Batch, rng: np.random.Generator
    ) -> LearnerStep:
        posterior = _posterior(state).update(
            batch.phi, batch.actions, batch.rewards, self.settings.noise_variance
        )
        new = posterior.sample(rng) / self.settings.temperature
        diagnostics = _policy_change(weights, new, batch.stimuli)
        mean_std = float(np.mean(posterior.predictive_std(batch.stimuli)))
        diagnostics |= {
            "posterior_std": mean_std,
            "step": float(np.linalg.norm(new - weights)),
            "skipped": False,
            "reason": "",
        }
        return _checked(self.name, LearnerStep(new, _posterior_state(posterior), diagnostics))

    def final_weights(self, weights: np.ndarray, state: State) -> np.ndarray:  # noqa: D102
        return _posterior(state).mean / self.settings.temperature

    def behaviour(self, policy: GatingPolicy, state: State) -> GatingPolicy:  # noqa: D102
        return policy


@dataclass(frozen=True)
class LinUcbLearner:
    """LinUCB over the primitives, played as a softmax of the UCB scores; state: (A, b)."""

    settings: LinUcbSettings = field(default_factory=LinUcbSettings)
    name: ClassVar[str] = "linucb"

    def initial_state(self, weights: np.ndarray) -> State:  # noqa: D102
        return _posterior_state(LinearPosterior.prior(np.zeros_like(weights), self.settings.ridge))

    def behaviour(self, policy: GatingPolicy, state: State) -> BonusGating:
        """softmax(W φ + (α / τ) √(φᵀ A_i⁻¹ φ)), W = μ / τ (the initial W before any update)."""
        covariance = np.linalg.inv(state["precision"])
        return BonusGating(policy, covariance, self.settings.alpha / self.settings.temperature)

    def update(  # noqa: D102
        self, weights: np.ndarray, state: State, batch: Batch, rng: np.random.Generator
    ) -> LearnerStep:
        posterior = _posterior(state).update(batch.phi, batch.actions, batch.rewards, 1.0)
        new = posterior.mean / self.settings.temperature
        scale = self.settings.alpha / self.settings.temperature
        old_cov, new_cov = np.linalg.inv(state["precision"]), np.linalg.inv(posterior.precision)
        phi = batch.stimuli
        log_old = log_softmax(bonus_logits(phi, weights, old_cov, scale))
        log_new = log_softmax(bonus_logits(phi, new, new_cov, scale))
        diagnostics = {  # of the played gatings, bonus included
            "entropy": mean_entropy(log_old),
            "entropy_after": mean_entropy(log_new),
            "gating_kl": mean_kl(log_new, log_old),
            "posterior_std": float(np.mean(posterior.predictive_std(phi))),
            "step": float(np.linalg.norm(new - weights)),
            "skipped": False,
            "reason": "",
        }
        return _checked(self.name, LearnerStep(new, _posterior_state(posterior), diagnostics))

    def final_weights(self, weights: np.ndarray, state: State) -> np.ndarray:  # noqa: D102
        return weights  # μ / τ after the first update: the gating without the bonus


#: The learner of each method (``METHODS``), built from its settings.
LEARNERS: dict[str, type] = {
    "reps": RepsLearner,
    "reinforce": ReinforceLearner,
    "enac": EnacLearner,
    "thompson": ThompsonLearner,
    "linucb": LinUcbLearner,
}


def state_to_json(state: State) -> dict[str, list]:
    """A learner state as JSON lists (floats round-trip exactly)."""
    return {k: np.asarray(v).tolist() for k, v in state.items()}


def state_from_json(data: Any, template: State, source: str = "checkpoint") -> State:
    """The state of a checkpoint, checked against the keys and shapes of ``template``.

    Every field must be a rectangular array of finite numbers of the template's shape; a
    posterior's ``precision`` must be symmetric positive definite (as every update keeps it).

    Raises:
        UsageError: naming ``source`` and the field at fault.
    """
    if not isinstance(data, dict) or set(data) != set(template):
        fields_ = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise UsageError(
            f"{source} is malformed: learner state has fields {fields_}, expected "
            f"{sorted(template)}"
        )
    out = {
        k: require_array(v, f"learner_state.{k}", source, template[k].shape)
        for k, v in data.items()
    }
    if "precision" in out:
        precision = out["precision"]
        symmetric = np.allclose(precision, np.swapaxes(precision, -1, -2), rtol=1e-9, atol=0.0)
        try:
            np.linalg.cholesky(precision)
            definite = True
        except np.linalg.LinAlgError:
            definite = False
        if not (symmetric and definite):
            raise UsageError(
                f"{source} is malformed: learner state 'precision' must hold symmetric positive "
                "definite matrices"
            )
    return out
