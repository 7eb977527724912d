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

from dataclasses import dataclass, field

from tabletennis.base.defaults import tuned_default
from tabletennis.base.errors import UsageError
from tabletennis.base.limits import check_count, check_range
from tabletennis.base.options import option

#: The reward models of REPS (``RepsSettings.model``).
REPS_MODELS = ("none", "linear")

#: The range of each meta-parameter, (low, high, low included): inside it an update stays
#: finite, its linear algebra well conditioned (a prior precision, a noise variance or a ridge
#: from 10⁻⁴ to 10⁴ keeps A = λ I + Σ φ φᵀ / σ² invertible in float64) and its weights
#: readable by ``GatingPolicy`` (the learners also refuse to write weights that diverged).
RANGES: dict[str, tuple[float, float, bool]] = {
    "epsilon": (0.0, 100.0, False),
    "l2": (0.0, 1e6, True),
    "entropy_loss": (0.0, 100.0, True),
    "model_ridge": (1e-4, 1e4, True),
    "learning_rate": (0.0, 1e4, False),
    "step_size": (0.0, 10.0, False),
    "temperature": (1e-4, 1e4, True),
    "prior_precision": (1e-4, 1e4, True),
    "noise_variance": (1e-4, 1e4, True),
    "alpha": (0.0, 1e4, True),
    "ridge": (1e-4, 1e4, True),
}
#: The most previous iterations REPS re-uses (each held in memory).
MAX_REUSE = 100


def _check(label: str, name: str, value: float) -> None:
    """``UsageError`` naming ``label`` unless ``value`` lies in the range ``RANGES[name]``."""
    low, high, closed = RANGES[name]
    check_range(value, label, low, high, open_low=not closed)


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
        model: the reward model of REPS. ``"none"``: the paper's sample-based REPS on the
            last batch's episodes. ``"linear"`` (default): a per-primitive ridge regression
            of the reward on φ(s) over every episode so far gives the expected reward of every
            primitive in every context of the batch (artificial samples), and REPS tilts the
            gating by it, π_new ∝ π_old exp(R̂/η) (``tabletennis.policy.gating.model_reps_update``).
        model_ridge: the ridge λ > 0 of the model's regression (its prior precision).
    """

    epsilon: float = field(default=0.3, metadata=option("KL bound, in (0, 100]", check="positive"))
    l2: float = field(
        default=1e-3,
        metadata=option("L2 of the logistic regression, in [0, 1e6]", check="non-negative"),
    )
    entropy_loss: float | None = field(
        default=None,
        metadata=option(
            "remedy: the gating's mean entropy may fall by at most NATS (in [0, 100]) per update",
            check="non-negative",
            metavar="NATS",
            kind=float,
        ),
    )
    reuse: int = field(
        default=0,
        metadata=option(
            "remedy: re-use the samples of the K (at most 100) previous iterations (importance "
            "weights)",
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
        default="linear",
        metadata=option(
            "reward model: none (REPS on the last batch, the paper's) or linear (model-based "
            "REPS on a per-primitive regression over every episode so far)",
            metavar="MODEL",
            choices=REPS_MODELS,
        ),
    )
    model_ridge: float = field(
        default=0.1,
        metadata=option(
            "model-based REPS: ridge of the reward regression, in [1e-4, 1e4]", check="positive"
        ),
    )

    def __post_init__(self) -> None:
        _check("epsilon", "epsilon", self.epsilon)
        if self.model not in REPS_MODELS:
            raise UsageError(f"unknown REPS model {self.model!r}; choose from {REPS_MODELS}")
        _check("model_ridge", "model_ridge", self.model_ridge)
        check_count(self.reuse, "reuse", low=0, high=MAX_REUSE)
        if self.model != "none" and (self.reuse or self.null_correction):
            raise UsageError("reuse and null_correction apply to REPS without a model only")
        _check("l2", "l2", self.l2)
        if self.entropy_loss is not None:
            _check("entropy_loss", "entropy_loss", self.entropy_loss)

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
        metadata=option("reinforce: step size, in (0, 1e4]", check="positive"),
    )
    momentum: float = field(
        default=tuned_default("reinforce", "momentum"),
        metadata=option("reinforce: momentum in [0, 1)", check="non-negative"),
    )

    def __post_init__(self) -> None:
        _check("learning rate", "learning_rate", self.learning_rate)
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
        metadata=option(
            "enac: normalised natural step (1/2 dFd = step^2/2), in (0, 10]", check="positive"
        ),
    )

    def __post_init__(self) -> None:
        _check("natural step size", "step_size", self.step_size)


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
        metadata=option(
            "thompson: temperature of the played gating, in [1e-4, 1e4]", check="positive"
        ),
    )
    prior_precision: float = field(
        default=tuned_default("thompson", "prior_precision"),
        metadata=option("thompson: prior precision, in [1e-4, 1e4]", check="positive"),
    )
    noise_variance: float = field(
        default=tuned_default("thompson", "noise_variance"),
        metadata=option("thompson: reward noise variance, in [1e-4, 1e4]", check="positive"),
    )

    def __post_init__(self) -> None:
        _check("Thompson temperature", "temperature", self.temperature)
        _check("Thompson prior precision", "prior_precision", self.prior_precision)
        _check("Thompson noise variance", "noise_variance", self.noise_variance)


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
        metadata=option("linucb: width of the confidence bonus, in [0, 1e4]", check="non-negative"),
    )
    temperature: float = field(
        default=tuned_default("linucb", "temperature"),
        metadata=option(
            "linucb: temperature of the softmax of the UCB scores, in [1e-4, 1e4]",
            check="positive",
        ),
    )
    ridge: float = field(
        default=tuned_default("linucb", "ridge"),
        metadata=option(
            "linucb: ridge of the per-primitive regression, in [1e-4, 1e4]", check="positive"
        ),
    )

    def __post_init__(self) -> None:
        _check("LinUCB alpha", "alpha", self.alpha)
        _check("LinUCB temperature", "temperature", self.temperature)
        _check("LinUCB ridge", "ridge", self.ridge)


#: The settings class of each method (``tabletennis.base.defaults.METHODS``), by method name.
LEARNER_SETTINGS: dict[str, type] = {
    "reps": RepsSettings,
    "reinforce": ReinforceSettings,
    "enac": EnacSettings,
    "thompson": ThompsonSettings,
    "linucb": LinUcbSettings,
}
