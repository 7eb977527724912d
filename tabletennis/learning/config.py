"""The configuration of a training run, ``TrainingConfig``: light enough for the command line.

The command line builds the ``train`` options from the fields of ``TrainingConfig``
(``tabletennis.base.options.option``), so this module imports nothing of the simulator: its defaults
come from ``tabletennis.base.defaults`` and ``tabletennis.physics.profiles``, and the learners
(``tabletennis.policy.learners``, which need NumPy's and SciPy's numerics) are imported only when
a configuration is built (``TrainingConfig.learner``). ``tabletennis.learning.training`` runs it and
re-exports it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from tabletennis.base.defaults import (
    DEFAULT_BATCH_SIZE,
    DEFAULT_TEMPERATURE,
    METHODS,
    tuned_default,
)
from tabletennis.base.errors import UsageError
from tabletennis.base.options import option
from tabletennis.physics.profiles import DEFAULT_PROFILE, PROFILES

if TYPE_CHECKING:
    from tabletennis.policy.learners import Learner

#: The ``TrainingConfig`` meta-parameters of each learner other than REPS.
LEARNER_FIELDS = {
    "reinforce": ("learning_rate", "momentum"),
    "enac": ("natural_step",),
    "thompson": ("thompson_temperature", "prior_precision", "noise_variance"),
    "linucb": ("linucb_alpha", "linucb_temperature", "linucb_ridge"),
}
#: Options a resumed run may change: how far it goes and what it records on the way.
RESUMABLE_CHANGES = ("iterations", "record_every", "record_episodes")


@dataclass(frozen=True)
class TrainingConfig:
    """Configuration of a training run (validated on construction).

    Attributes:
        method: the learner (``tabletennis.policy.learners.METHODS``).
        init: initial gating: 'uniform', 'distance' or a policy file.
        iterations: number of REPS iterations K.
        episodes_per_iteration: episodes M per iteration.
        epsilon: KL bound ε of every update.
        out: output folder (None: keep nothing on disk).
        seed: run seed.
        temperature: temperature of the 'distance' prior (m²).
        launcher: launcher preset of the training balls.
        balls_file: ball-state file to train on instead of the launcher (file order).
        library_file: primitive library file (None: the default library of ``physics``).
        physics: the physics profile of every episode (``tabletennis.physics.profiles``).
        l2: L2 strength of the weighted logistic regression.
        entropy_loss: remedy: maximum loss of mean entropy per update (nats); None for plain REPS.
        reuse: remedy: re-use the samples of this many previous iterations (importance weights).
        null_correction: remedy: cancel the sampling noise of the weighted fit (see
            ``reps_gating_update``).
        batch_size: episodes per batch.
        generalize: adapt the chosen primitive to the predicted ball.
        full_horizon: simulate every episode's whole horizon in the full scene (the reference)
            instead of only the steps that decide it.
        record_every: record episodes into out/recordings every this many iterations (0: never).
        record_episodes: episodes per recording.
        resume: continue the run found in ``out``.
        learning_rate: REINFORCE's step size α.
        momentum: REINFORCE's momentum β.
        natural_step: eNAC's normalised step η (½ δᵀ F δ = η²/2).
        thompson_temperature: τ of the Thompson gating softmax(θ̃ φ / τ).
        prior_precision: λ of the Thompson prior N(0, λ⁻¹ I).
        noise_variance: σ² of the Thompson reward model.
        linucb_alpha: α of the LinUCB bonus α √(φᵀ A⁻¹ φ).
        linucb_temperature: τ of the played LinUCB gating softmax(UCB score / τ).
        linucb_ridge: λ of LinUCB's A = λ I + Σ φ φᵀ.

    The learners' meta-parameter defaults are ``tuned_default`` values, chosen by
    ``scripts/tune_learners.py`` and recorded in ``tabletennis/policy/tuned_learners.json``.
    """

    method: str = field(
        default="reps",
        metadata=option("the learner", metavar="NAME", choices=METHODS),
    )
    init: str = field(
        default="distance",
        metadata=option("initial gating: uniform, distance or a policy file", metavar="NAME"),
    )
    iterations: int = field(default=30, metadata=option("REPS iterations", check="positive"))
    episodes_per_iteration: int = field(
        default=400, metadata=option("episodes per iteration", check="positive")
    )
    epsilon: float = field(default=0.5, metadata=option("KL bound (> 0)", check="positive"))
    out: str | None = None
    seed: int = 0
    temperature: float = field(
        default=DEFAULT_TEMPERATURE,
        metadata=option("temperature T (m^2) of the distance prior", check="positive"),
    )
    launcher: str = "default"
    balls_file: str | None = None
    library_file: str | None = None
    physics: str = DEFAULT_PROFILE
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
    batch_size: int = field(
        default=DEFAULT_BATCH_SIZE, metadata=option("episodes per batch", check="positive")
    )
    generalize: bool = True
    full_horizon: bool = False
    record_every: int = field(
        default=0,
        metadata=option(
            "record a few episodes into DIR/recordings every K iterations (0: never)",
            check="non-negative",
            metavar="K",
        ),
    )
    record_episodes: int = 4
    resume: bool = False
    learning_rate: float = field(
        default=tuned_default("reinforce", "learning_rate"),
        metadata=option("reinforce: step size", check="positive"),
    )
    momentum: float = field(
        default=tuned_default("reinforce", "momentum"),
        metadata=option("reinforce: momentum in [0, 1)", check="non-negative"),
    )
    natural_step: float = field(
        default=tuned_default("enac", "step_size"),
        metadata=option("enac: normalised natural step (1/2 dFd = step^2/2)", check="positive"),
    )
    thompson_temperature: float = field(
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
    linucb_alpha: float = field(
        default=tuned_default("linucb", "alpha"),
        metadata=option("linucb: width of the confidence bonus", check="non-negative"),
    )
    linucb_temperature: float = field(
        default=tuned_default("linucb", "temperature"),
        metadata=option("linucb: temperature of the softmax of the UCB scores", check="positive"),
    )
    linucb_ridge: float = field(
        default=tuned_default("linucb", "ridge"),
        metadata=option("linucb: ridge of the per-primitive regression", check="positive"),
    )

    def __post_init__(self) -> None:
        if not (self.epsilon > 0 and math.isfinite(self.epsilon)):
            raise UsageError(f"epsilon must be a positive finite number, got {self.epsilon}")
        for name in ("iterations", "episodes_per_iteration", "batch_size", "record_episodes"):
            if int(getattr(self, name)) <= 0:
                raise UsageError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if self.reuse < 0 or self.record_every < 0:
            raise UsageError("reuse and record_every must be >= 0")
        if self.entropy_loss is not None and not self.entropy_loss >= 0:
            raise UsageError(f"entropy_loss must be >= 0, got {self.entropy_loss}")
        if not (self.temperature > 0 and math.isfinite(self.temperature)):
            raise UsageError(f"temperature must be positive and finite, got {self.temperature}")
        if self.l2 < 0:
            raise UsageError(f"l2 must be >= 0, got {self.l2}")
        if self.physics not in PROFILES:
            raise UsageError(
                f"unknown physics profile {self.physics!r}; known: {', '.join(PROFILES)}"
            )
        if self.method not in METHODS:
            raise UsageError(f"unknown method {self.method!r}; choose from {', '.join(METHODS)}")
        if self.method != "reps" and self.label != "plain":
            raise UsageError("entropy_loss, reuse and null_correction are REPS remedies")
        self.learner()  # validates the learner's meta-parameters

    def learner(self) -> Learner:
        """The learner of ``method`` with this configuration's meta-parameters."""
        from tabletennis.policy.learners import (
            EnacLearner,
            LinUcbLearner,
            ReinforceLearner,
            RepsLearner,
            ThompsonLearner,
        )

        if self.method == "reinforce":
            return ReinforceLearner(self.learning_rate, self.momentum)
        if self.method == "enac":
            return EnacLearner(self.natural_step)
        if self.method == "thompson":
            return ThompsonLearner(
                self.thompson_temperature, self.prior_precision, self.noise_variance
            )
        if self.method == "linucb":
            return LinUcbLearner(self.linucb_alpha, self.linucb_temperature, self.linucb_ridge)
        return RepsLearner(self.epsilon, self.l2, self.entropy_loss, self.null_correction)

    @property
    def title(self) -> str:
        """The method with its REPS variant, e.g. 'plain REPS', 'null+reuse2 REPS', 'enac'."""
        return f"{self.label} REPS" if self.method == "reps" else self.method

    @property
    def label(self) -> str:
        """'plain' or a label of the REPS remedies in use."""
        parts = []
        if self.entropy_loss is not None:
            parts.append(f"entropy{self.entropy_loss:g}")
        if self.reuse:
            parts.append(f"reuse{self.reuse}")
        if self.null_correction:
            parts.append("null")
        return "+".join(parts) or "plain"

    def identity(self) -> dict[str, Any]:
        """The fields a resumed run must share with the run it continues (``method`` included)."""
        d = self.options()
        for key in RESUMABLE_CHANGES:
            d.pop(key)
        for method, keys in LEARNER_FIELDS.items():  # only the learner in use's meta-parameters
            if method != self.method:
                for key in keys:
                    d.pop(key)
        return d

    def options(self) -> dict[str, Any]:
        """The run's options as a checkpoint stores them (all fields but ``out``, ``resume``)."""
        d = asdict(self)
        d.pop("out")
        d.pop("resume")
        return d
