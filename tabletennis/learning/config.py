"""The configuration of a training run, ``TrainingConfig``: light enough for the command line.

``TrainingConfig`` holds the run's own options and one settings value per learner
(``tabletennis.policy.learner_settings``, each setting with its one default and check). Its flat
form (``flat``, ``from_flat``) names every option once, the learners' settings among the run's:
it is what a checkpoint stores and what the ``train`` options are (their flags, defaults and
help come from the fields' ``tabletennis.base.options.option``). This module imports nothing of
the simulator: its defaults come from ``tabletennis.base.defaults``, the learner settings and
``tabletennis.physics.profiles``, and the learners (``tabletennis.policy.learners``, which need
NumPy's and SciPy's numerics) are imported only when one is built (``TrainingConfig.learner``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import Field, asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

from tabletennis.base.defaults import DEFAULT_BATCH_SIZE, DEFAULT_TEMPERATURE, METHODS
from tabletennis.base.errors import UsageError
from tabletennis.base.options import option
from tabletennis.physics.profiles import DEFAULT_PROFILE, PROFILES
from tabletennis.policy.learner_settings import (
    LEARNER_SETTINGS,
    EnacSettings,
    LinUcbSettings,
    ReinforceSettings,
    RepsSettings,
    ThompsonSettings,
)

if TYPE_CHECKING:
    from tabletennis.policy.learners import Learner

#: Options a resumed run may change: how far it goes and what it records on the way.
RESUMABLE_CHANGES = ("iterations", "record_every", "record_episodes")
#: The flat names of the learner settings that are not the field's own (method, field): name.
FLAT_NAMES = {
    ("enac", "step_size"): "natural_step",
    ("thompson", "temperature"): "thompson_temperature",
    ("linucb", "alpha"): "linucb_alpha",
    ("linucb", "temperature"): "linucb_temperature",
    ("linucb", "ridge"): "linucb_ridge",
    ("reps", "model"): "reps_model",
}
#: The flat form's names in the order a checkpoint stores them and ``train --help`` lists them.
FLAT_ORDER = (
    "method",
    "init",
    "iterations",
    "episodes_per_iteration",
    "epsilon",
    "reps_model",
    "model_ridge",
    "out",
    "seed",
    "temperature",
    "launcher",
    "balls_file",
    "library_file",
    "physics",
    "l2",
    "entropy_loss",
    "reuse",
    "null_correction",
    "batch_size",
    "generalize",
    "full_horizon",
    "record_every",
    "record_episodes",
    "resume",
    "learning_rate",
    "momentum",
    "natural_step",
    "thompson_temperature",
    "prior_precision",
    "noise_variance",
    "linucb_alpha",
    "linucb_temperature",
    "linucb_ridge",
)


def learner_names(method: str) -> dict[str, str]:
    """The flat name of each of the settings of ``method``, by field name."""
    return {
        f.name: FLAT_NAMES.get((method, f.name), f.name) for f in fields(LEARNER_SETTINGS[method])
    }


@dataclass(frozen=True)
class TrainingConfig:
    """Configuration of a training run (validated on construction).

    Attributes:
        method: the learner (``tabletennis.policy.learners.METHODS``).
        init: initial gating: 'uniform', 'distance' or a policy file.
        iterations: number of REPS iterations K.
        episodes_per_iteration: episodes M per iteration.
        out: output folder (None: keep nothing on disk).
        seed: run seed.
        temperature: temperature of the 'distance' prior (m²).
        launcher: launcher preset of the training balls.
        balls_file: ball-state file to train on instead of the launcher (file order).
        library_file: primitive library file (None: the default library of ``physics``).
        physics: the physics profile of every episode (``tabletennis.physics.profiles``).
        batch_size: episodes per batch.
        generalize: adapt the chosen primitive to the predicted ball.
        full_horizon: simulate every episode's whole horizon in the full scene (the reference)
            instead of only the steps that decide it.
        record_every: record episodes into out/recordings every this many iterations (0: never).
        record_episodes: episodes per recording.
        resume: continue the run found in ``out``.
        reps: REPS's settings: ε, the fit's L2 and the remedies (which only REPS may use).
        reinforce: REINFORCE's settings.
        enac: eNAC's settings.
        thompson: Thompson sampling's settings.
        linucb: LinUCB's settings.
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
    reps: RepsSettings = field(default_factory=RepsSettings)
    reinforce: ReinforceSettings = field(default_factory=ReinforceSettings)
    enac: EnacSettings = field(default_factory=EnacSettings)
    thompson: ThompsonSettings = field(default_factory=ThompsonSettings)
    linucb: LinUcbSettings = field(default_factory=LinUcbSettings)

    def __post_init__(self) -> None:
        for name in ("iterations", "episodes_per_iteration", "batch_size", "record_episodes"):
            if int(getattr(self, name)) <= 0:
                raise UsageError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if self.record_every < 0:
            raise UsageError(f"record_every must be >= 0, got {self.record_every}")
        if not (self.temperature > 0 and math.isfinite(self.temperature)):
            raise UsageError(f"temperature must be positive and finite, got {self.temperature}")
        if self.physics not in PROFILES:
            raise UsageError(
                f"unknown physics profile {self.physics!r}; known: {', '.join(PROFILES)}"
            )
        if self.method not in METHODS:
            raise UsageError(f"unknown method {self.method!r}; choose from {', '.join(METHODS)}")
        remedies = (
            self.reps.entropy_loss is not None or self.reps.reuse or self.reps.null_correction
        )
        if self.method != "reps" and remedies:
            raise UsageError("entropy_loss, reuse and null_correction are REPS remedies")

    @classmethod
    def flat_fields(cls) -> dict[str, Field]:
        """Every field of the flat form by its flat name (the learners' settings' fields too)."""
        named: dict[str, Field] = {}
        for f in fields(cls):
            if f.name in LEARNER_SETTINGS:
                inner = {g.name: g for g in fields(LEARNER_SETTINGS[f.name])}
                named |= {flat: inner[name] for name, flat in learner_names(f.name).items()}
            else:
                named[f.name] = f
        return {name: named[name] for name in FLAT_ORDER}

    def flat(self) -> dict[str, Any]:
        """The configuration as one flat mapping (``FLAT_ORDER``; ``from_flat`` reads it)."""
        values: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in LEARNER_SETTINGS:
                names = learner_names(f.name)
                values |= {names[name]: v for name, v in asdict(value).items()}
            else:
                values[f.name] = value
        return {name: values[name] for name in FLAT_ORDER}

    @classmethod
    def from_flat(cls, values: Mapping[str, Any]) -> TrainingConfig:
        """The configuration of a flat mapping (``flat``'s names; missing ones: the defaults).

        Raises:
            TypeError: a name that is not an option.
            UsageError: an option out of its range.
        """
        unknown = sorted(set(values) - set(FLAT_ORDER))
        if unknown:
            raise TypeError(f"unknown training options {', '.join(map(repr, unknown))}")
        nested = {method: learner_names(method) for method in LEARNER_SETTINGS}
        learners = {name for names in nested.values() for name in names.values()}
        own = {k: v for k, v in values.items() if k not in learners}
        for method, names in nested.items():
            given = {k: values[v] for k, v in names.items() if v in values}
            own[method] = LEARNER_SETTINGS[method](**given)
        return cls(**own)

    @property
    def settings(self) -> Any:
        """The settings of the learner in use (``method``)."""
        return getattr(self, self.method)

    def learner(self) -> Learner:
        """The learner of ``method`` with its settings."""
        from tabletennis.policy.learners import LEARNERS

        return LEARNERS[self.method](self.settings)

    @property
    def title(self) -> str:
        """The method with its REPS variant, e.g. 'plain REPS', 'null+reuse2 REPS', 'enac'."""
        return f"{self.reps.label} REPS" if self.method == "reps" else self.method

    def identity(self) -> dict[str, Any]:
        """The options a resumed run must share with the run it continues (``method`` included).

        Those of ``options`` but the ``RESUMABLE_CHANGES`` and the settings of the learners
        other than REPS and the one in use.
        """
        d = self.options()
        for key in RESUMABLE_CHANGES:
            d.pop(key)
        for method in METHODS:
            if method not in ("reps", self.method):
                for key in learner_names(method).values():
                    d.pop(key)
        return d

    def options(self) -> dict[str, Any]:
        """The run's options as a checkpoint stores them: ``flat`` but ``out`` and ``resume``."""
        d = self.flat()
        d.pop("out")
        d.pop("resume")
        return d
