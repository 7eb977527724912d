"""The settings of each learner of the gating: one frozen dataclass per method, light to import.

Each setting has one default and one check (``__post_init__``, a ``UsageError`` naming it) and
carries the command-line metadata of ``tabletennis.base.options.option``, so the ``train``
options are built from these fields without importing NumPy or SciPy. The learners
(``tabletennis.policy.learners``) and the REPS update (``tabletennis.policy.gating``) take them;
``tabletennis.learning.config.TrainingConfig`` holds one of each.

The defaults of the meta-parameters other than REPS's are the values chosen by
``scripts/tune_learners.py`` (``tuned_default``); the fields are named as in that record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from tabletennis.base.defaults import tuned_default
from tabletennis.base.errors import UsageError
from tabletennis.base.options import option

#: The reward models of REPS (``RepsSettings.model``).
REPS_MODELS = ("none", "linear")


def _check_positive(label: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise UsageError(f"{label} must be > 0, got {value}")


@dataclass(frozen=True)
class RepsSettings:
    """Contextual episodic REPS and its remedies for premature convergence.

    Attributes:
        epsilon: the KL bound ε > 0 of the sample weights and of the fitted gating.
        l2: L2 strength of the weighted logistic regression (towards the old W).
        entropy_loss: when given, the gating's mean entropy may drop by at most this many nats
            per update; None for plain REPS.
        reuse: re-use the samples of this many previous iterations, with importance weights
            (the training loop keeps them and hands the update their weights).
        null_correction: subtract the fit to the unweighted samples (W ← W_old + fit(p) −
            fit(q)): the fit of a policy to its own few samples moves it by itself (it
            concentrates on the actions that happened to be drawn); the difference cancels that
            sampling noise, so an update without reward information is exactly zero.
        model: the reward model of model-based REPS. ``"none"``: the paper's sample-based
            REPS on the last batch's episodes. ``"linear"``: a per-primitive ridge regression
            of the reward on φ(s) over every episode so far gives the expected reward of every
            primitive in every context of the batch (artificial samples), and REPS tilts the
            gating by it, π_new ∝ π_old exp(R̂/η) (``tabletennis.policy.gating.model_reps_update``).
        model_ridge: the ridge λ > 0 of the model's regression (its prior precision).
    """

    epsilon: float = field(default=0.5, metadata=option("KL bound (> 0)", check="positive"))
    l2: float = field(
        default=1e-3, metadata=option("L2 of the logistic regression", check="non-negative")
    )
    entropy_loss: float | None = field(
        default=None,
        metadata=option(
            "remedy: the gating's mean entropy may fall by at most NATS per update",
            check="non-negative",
            metavar="NATS",
            kind=float,
        ),
    )
    reuse: int = field(
        default=0,
        metadata=option(
            "remedy: re-use the samples of the K previous iterations (importance weights)",
            check="non-negative",
            metavar="K",
        ),
    )
    null_correction: bool = field(
        default=False,
        metadata=option(
            "remedy: subtract the fit to the unweighted samples (cancels its sampling noise)"
        ),
    )

    model: str = field(
        default="none",
        metadata=option(
            "reward model: none (REPS on the last batch, the paper's) or linear (model-based "
            "REPS on a per-primitive regression over every episode so far)",
            metavar="MODEL",
            choices=REPS_MODELS,
        ),
    )
    model_ridge: float = field(
        default=0.1,
        metadata=option("model-based REPS: ridge of the reward regression", check="positive"),
    )

    def __post_init__(self) -> None:
        if not (self.epsilon > 0 and math.isfinite(self.epsilon)):
            raise UsageError(f"epsilon must be a positive finite number, got {self.epsilon}")
        if self.model not in REPS_MODELS:
            raise UsageError(f"unknown REPS model {self.model!r}; choose from {REPS_MODELS}")
        _check_positive("model_ridge", self.model_ridge)
        if self.model != "none" and (self.reuse or self.null_correction):
            raise UsageError("reuse and null_correction apply to REPS without a model only")
        if not (math.isfinite(self.l2) and self.l2 >= 0):
            raise UsageError(f"l2 must be a finite number >= 0, got {self.l2}")
        if self.entropy_loss is not None and not self.entropy_loss >= 0:
            raise UsageError(f"entropy_loss must be >= 0, got {self.entropy_loss}")
        if self.reuse < 0:
            raise UsageError(f"reuse must be >= 0, got {self.reuse}")

    @property
    def label(self) -> str:
        """'plain' or a label of the remedies in use, e.g. 'entropy0.1+reuse1'."""
        parts = [] if self.model == "none" else [f"{self.model} model"]
        if self.entropy_loss is not None:
            parts.append(f"entropy{self.entropy_loss:g}")
        if self.reuse:
            parts.append(f"reuse{self.reuse}")
        if self.null_correction:
            parts.append("null")
        return "+".join(parts) or "plain"


@dataclass(frozen=True)
class ReinforceSettings:
    """Episodic REINFORCE: W ← W + v, v ← β v + α g.

    Attributes:
        learning_rate: the step size α > 0.
        momentum: the momentum β in [0, 1).
    """

    learning_rate: float = field(
        default=tuned_default("reinforce", "learning_rate"),
        metadata=option("reinforce: step size", check="positive"),
    )
    momentum: float = field(
        default=tuned_default("reinforce", "momentum"),
        metadata=option("reinforce: momentum in [0, 1)", check="non-negative"),
    )

    def __post_init__(self) -> None:
        _check_positive("learning rate", self.learning_rate)
        if not 0.0 <= self.momentum < 1.0:
            raise UsageError(f"momentum must be in [0, 1), got {self.momentum}")


@dataclass(frozen=True)
class EnacSettings:
    """The episodic Natural Actor-Critic with the normalised natural step.

    Attributes:
        step_size: the normalised step η > 0 (½ δᵀ F δ = η²/2).
    """

    step_size: float = field(
        default=tuned_default("enac", "step_size"),
        metadata=option("enac: normalised natural step (1/2 dFd = step^2/2)", check="positive"),
    )

    def __post_init__(self) -> None:
        _check_positive("natural step size", self.step_size)


@dataclass(frozen=True)
class ThompsonSettings:
    """Linear Thompson sampling over the primitives.

    Attributes:
        temperature: τ > 0 of the played gating softmax(θ̃ φ / τ) (reward units).
        prior_precision: λ > 0 of the prior θ_i ~ N(0, λ⁻¹ I).
        noise_variance: σ² > 0 of the reward model.
    """

    temperature: float = field(
        default=tuned_default("thompson", "temperature"),
        metadata=option("thompson: temperature of the played gating", check="positive"),
    )
    prior_precision: float = field(
        default=tuned_default("thompson", "prior_precision"),
        metadata=option("thompson: prior precision", check="positive"),
    )
    noise_variance: float = field(
        default=tuned_default("thompson", "noise_variance"),
        metadata=option("thompson: reward noise variance", check="positive"),
    )

    def __post_init__(self) -> None:
        _check_positive("Thompson temperature", self.temperature)
        _check_positive("Thompson prior precision", self.prior_precision)
        _check_positive("Thompson noise variance", self.noise_variance)


@dataclass(frozen=True)
class LinUcbSettings:
    """LinUCB over the primitives, played as a softmax of the UCB scores.

    Attributes:
        alpha: α ≥ 0, the width of the confidence bonus α √(φᵀ A_i⁻¹ φ) (reward units).
        temperature: τ > 0 of the played softmax of the scores (reward units).
        ridge: λ > 0 of A_i = λ I + Σ φ φᵀ (the reward noise variance is 1).
    """

    alpha: float = field(
        default=tuned_default("linucb", "alpha"),
        metadata=option("linucb: width of the confidence bonus", check="non-negative"),
    )
    temperature: float = field(
        default=tuned_default("linucb", "temperature"),
        metadata=option("linucb: temperature of the softmax of the UCB scores", check="positive"),
    )
    ridge: float = field(
        default=tuned_default("linucb", "ridge"),
        metadata=option("linucb: ridge of the per-primitive regression", check="positive"),
    )

    def __post_init__(self) -> None:
        if not (self.alpha >= 0 and math.isfinite(self.alpha)):
            raise UsageError(f"LinUCB alpha must be >= 0, got {self.alpha}")
        _check_positive("LinUCB temperature", self.temperature)
        _check_positive("LinUCB ridge", self.ridge)


#: The settings class of each method (``tabletennis.base.defaults.METHODS``), by method name.
LEARNER_SETTINGS: dict[str, type] = {
    "reps": RepsSettings,
    "reinforce": ReinforceSettings,
    "enac": EnacSettings,
    "thompson": ThompsonSettings,
    "linucb": LinUcbSettings,
}
