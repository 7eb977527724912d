"""What a recording holds, per episode, as a reader (or the writer) returns it."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tabletennis.physics.outcomes import Outcome

_RETURNED_NAME = Outcome.RETURNED.name


@dataclass(frozen=True)
class RecordingSummary:
    """What a recording holds, per episode (arrays of length ``episodes``).

    Attributes:
        path: The ``.rrd`` file.
        episodes: Number of episodes.
        labels: Outcome name per episode (``Outcome`` member names, e.g. ``"RETURNED"``).
        label_codes: Outcome code per episode (``Outcome`` values).
        hit_times: Seconds after launch of the paddle hit (NaN without a hit), (N,).
        landing_points: Where the ball landed after the hit (NaN without one), (N, 3).
        primitives: The chosen primitive per episode, (N,) int.
        chosen_probabilities: π(chosen | s) per episode (NaN when no gating was logged), (N,).
        frames: Kept frames per episode, (N,) int.
        durations: Seconds simulated per episode, (N,).
        start_times: Where each episode starts on the ``sim_time`` timeline, (N,) seconds.
        events: Number of event-log entries per episode, (N,) int.
        metadata: Facts about the recording (policy, library, seed, ...).
    """

    path: str
    episodes: int
    labels: tuple[str, ...]
    label_codes: np.ndarray
    hit_times: np.ndarray
    landing_points: np.ndarray
    primitives: np.ndarray
    chosen_probabilities: np.ndarray
    frames: np.ndarray
    durations: np.ndarray
    start_times: np.ndarray
    events: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def outcomes(self) -> dict[str, int]:
        """Number of episodes per outcome name, in order of first appearance."""
        counts: dict[str, int] = {}
        for name in self.labels:
            counts[name] = counts.get(name, 0) + 1
        return counts

    @property
    def success_rate(self) -> float:
        """Fraction of episodes labelled ``RETURNED`` (NaN for an empty recording)."""
        if self.episodes == 0:
            return math.nan
        return sum(name == _RETURNED_NAME for name in self.labels) / self.episodes

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (NaN becomes ``None``), one entry per episode under ``per_episode``."""
        per_episode = []
        for k in range(self.episodes):
            per_episode.append(
                {
                    "episode": k,
                    "outcome": self.labels[k],
                    "primitive": int(self.primitives[k]),
                    "probability": _finite_or_none(self.chosen_probabilities[k]),
                    "hit_time": _finite_or_none(self.hit_times[k]),
                    "landing_point": (
                        [float(v) for v in self.landing_points[k]]
                        if np.all(np.isfinite(self.landing_points[k]))
                        else None
                    ),
                    "frames": int(self.frames[k]),
                    "duration": float(self.durations[k]),
                    "events": int(self.events[k]),
                }
            )
        return {
            "path": self.path,
            "episodes": self.episodes,
            "success_rate": _finite_or_none(self.success_rate),
            "outcomes": self.outcomes,
            "metadata": self.metadata,
            "per_episode": per_episode,
        }


@dataclass(frozen=True)
class EpisodePaths:
    """Ball and paddle positions per episode, read back from a recording.

    Attributes:
        times: Seconds since launch per kept frame, one (T_k,) array per episode.
        ball: Ball centre per kept frame, one (T_k, 3) float32 array per episode.
        paddle: Paddle body origin per kept frame, one (T_k, 3) float32 array per episode
            (empty (0, 3) arrays when the recording has no paddle).
        summary: The recording's summary.
    """

    times: tuple[np.ndarray, ...]
    ball: tuple[np.ndarray, ...]
    paddle: tuple[np.ndarray, ...]
    summary: RecordingSummary = field(repr=False)


def _finite_or_none(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None
