"""How episodes are played, as one value: ``EpisodeOptions``, and which balls: ``EpisodeDraw``.

Every function of the runs layer that simulates episodes (``simulate_episodes``,
``play_policy``, ``evaluate``, ``oracle``, the backends) takes one ``EpisodeOptions`` instead of
a list of keywords, so an option is declared, defaulted and checked once, here, and travels
unchanged from the command line to the worker that simulates.
"""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Sequence
from dataclasses import dataclass

from tabletennis.base.defaults import DEFAULT_BATCH_SIZE, DEFAULT_STATE_STRIDE
from tabletennis.base.errors import UsageError
from tabletennis.physics.flight import AimingModel
from tabletennis.physics.profiles import get_profile
from tabletennis.stimulus.source import BallSource


@dataclass(frozen=True)
class EpisodeOptions:
    """How a run plays and simulates its episodes.

    Attributes:
        physics: The physics profile (None: the simulator's or the ball source's, else the
            default profile).
        generalize: Adapt each chosen primitive to its predicted ball.
        greedy: Play the most probable primitive of the gating instead of sampling it.
        full_horizon: Simulate every episode's whole horizon in the full scene (the
            reference) instead of only the steps that decide its outcome.
        keep_states: Also keep the physics states (recordings, videos; memory N x T x nstate).
        state_stride: With ``keep_states``, keep every ``state_stride``-th physics step
            (default: 5 ms frames, as recordings and videos keep them).
        batch_size: Episodes per batch handed to a backend.
        aiming: What the strokes' returns are aimed with (None: the profile's measured
            contact; another model only to compare aimings).
    """

    physics: str | None = None
    generalize: bool = True
    greedy: bool = False
    full_horizon: bool = False
    keep_states: bool = False
    state_stride: int = DEFAULT_STATE_STRIDE
    batch_size: int = DEFAULT_BATCH_SIZE
    aiming: AimingModel | None = None

    def __post_init__(self) -> None:
        if self.physics is not None:
            get_profile(self.physics)  # a one-line UsageError naming the profiles
        for name in ("state_stride", "batch_size"):
            object.__setattr__(self, name, positive_int(name, getattr(self, name)))

    def replace(self, **changes: object) -> EpisodeOptions:
        """A copy with ``changes`` (checked like the original)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class EpisodeDraw:
    """Which episodes a policy plays: ``episodes`` balls drawn from ``source``, batch by batch.

    Batch b draws its balls and its primitive choices from
    ``numpy.random.default_rng([*seed_key, b])``.

    Attributes:
        source: Where the balls come from (its ``physics`` is the episodes' profile).
        episodes: How many episodes (> 0).
        seed_key: The seed prefix, e.g. ``(seed,)`` (evaluation) or ``(seed, iteration)``.
        start: Row offset into a balls file (file order).
    """

    source: BallSource
    episodes: int
    seed_key: Sequence[int] = (0,)
    start: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "episodes", positive_int("episodes", self.episodes))
        object.__setattr__(self, "seed_key", tuple(int(k) for k in self.seed_key))
        if operator.index(self.start) < 0:
            raise UsageError(f"start must be a non-negative integer, got {self.start}")


def positive_int(name: str, value: object) -> int:
    """``value`` as an int, or a one-line ``UsageError`` naming ``name`` unless it is > 0."""
    try:
        number = operator.index(value) if not isinstance(value, bool) else None
    except TypeError:
        number = None
    if number is None or number <= 0:
        raise UsageError(f"{name} must be a positive integer, got {value!r}")
    return int(number)


#: The options of a run that names none: the defaults above.
DEFAULT_OPTIONS = EpisodeOptions()
