"""Write simulated episodes to one ``.rrd`` recording, headlessly, with the default blueprint.

Whole episodes are logged with ``send_columns``: one call per entity for all episodes (each
row carries its own ``sim_time`` and ``episode``; the gating bars take one call per episode, a
bar chart row being one tensor), never a ``log`` call per frame. Body poses are recovered from
the kept physics states (:func:`tabletennis.io.recording.scene.body_trajectories`). The file is
written atomically and read back before it gets its name.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
import rerun as rr

from tabletennis.base.files import atomic_output, incomplete_write_error
from tabletennis.io.recording.events import BallTrack, choice_text, episode_events
from tabletennis.io.recording.reader import summarize_recording
from tabletennis.io.recording.scene import (
    SceneLayout,
    body_trajectories,
    default_blueprint,
    log_scene,
    scene_layout,
    wxyz_to_xyzw,
)
from tabletennis.io.recording.spec import (
    APPLICATION_ID,
    ENTITY_BALL,
    ENTITY_EPISODES,
    ENTITY_EVENTS,
    ENTITY_GATING,
    ENTITY_INFO,
    ENTITY_TRAIL,
    EPISODE,
    FORMAT,
    FORMAT_VERSION,
    SIM_TIME,
)
from tabletennis.io.recording.summary import RecordingSummary
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.scene import ball_state_indices


class OutcomesLike(Protocol):
    """What the recording needs of ``tabletennis.physics.outcomes.EpisodeOutcomes``."""

    label: np.ndarray
    hit_time: np.ndarray
    landing_point: np.ndarray


@dataclass(frozen=True)
class PrimitiveChoices:
    """What each recorded episode played: the chosen primitive and the gating it came from.

    Attributes:
        primitives: (N,) chosen primitive indices, or None (logged as -1).
        probabilities: (N, K) gating probabilities π(·|s) of each episode's stimulus, or None.
        names: Names of the K primitives for the event log, or None.
    """

    primitives: np.ndarray | None = None
    probabilities: np.ndarray | None = None
    names: Sequence[str] | None = None


@dataclass(frozen=True)
class RecordingOptions:
    """The recording's id and stored facts, and how to read the model and the outcomes.

    Attributes:
        seed: With the states, makes the recording id deterministic.
        metadata: JSON-serialisable facts about the recording (policy, library fingerprint,
            training iteration, ...), stored in the file and returned by the summary.
        label_names: Outcome code → name (default: ``tabletennis.physics.outcomes.Outcome``).
        ball_body: Name of the ball body (its free joint is ``ball_free``).
        paddle_body: Name of the paddle body (logged as ``world/paddle``).
    """

    seed: int = 0
    metadata: Mapping[str, Any] | None = None
    label_names: Mapping[int, str] | None = None
    ball_body: str = "ball"
    paddle_body: str = "paddle"


@dataclass(frozen=True)
class _Episodes:
    """The checked per-episode values of a recording of N episodes of T kept frames.

    Attributes:
        times: (N, T) seconds since launch of each kept state.
        labels: (N,) outcome codes; ``label_text`` their names.
        hit_times: (N,) seconds after launch of the hit (NaN without one).
        landing: (N, 3) landing points (NaN without one).
        chosen: (N,) chosen primitives (-1: none).
        probabilities: (N, K) gating probabilities, or None.
        chosen_p: (N,) π(chosen | s) (NaN where no gating is logged).
        span: Seconds of ``sim_time`` per episode; episode k starts at ``start[k] = k * span``.
    """

    times: np.ndarray
    labels: np.ndarray
    label_text: list[str]
    hit_times: np.ndarray
    landing: np.ndarray
    chosen: np.ndarray
    probabilities: np.ndarray | None
    chosen_p: np.ndarray
    span: float
    start: np.ndarray


def write_recording(
    path: str | Path,
    model: mujoco.MjModel,
    states: np.ndarray,
    times: np.ndarray,
    outcomes: OutcomesLike,
    *,
    choices: PrimitiveChoices | None = None,
    options: RecordingOptions | None = None,
) -> RecordingSummary:
    """Write simulated episodes to one ``.rrd`` file with the default blueprint.

    Args:
        path: The ``.rrd`` file to write (written atomically: a complete file or the old one).
        model: The model that produced ``states``.
        states: (N, T, nstate) kept full physics states (``mjSTATE_FULLPHYSICS``).
        times: (T,) or (N, T) seconds since launch of each kept state.
        outcomes: Per-episode ``label`` (N,), ``hit_time`` (N,) and ``landing_point`` (N, 3).
        choices: The primitive each episode played and the gating probabilities, or None.
        options: Seed, metadata, outcome names and body names (default ``RecordingOptions()``).

    Returns:
        The summary of what was written (equal to ``summarize_recording(path)``).
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 3:
        raise ValueError(f"states must be (episodes, frames, nstate), got shape {states.shape}")
    n, t_kept, _ = states.shape
    if n == 0 or t_kept == 0:
        raise ValueError(f"nothing to record: {n} episodes of {t_kept} frames")
    choices = choices or PrimitiveChoices()
    options = options or RecordingOptions()
    meta = dict(options.metadata or {})
    meta_text = json.dumps(meta, sort_keys=True)  # fails early on values JSON cannot hold
    episodes = _checked_episodes(states.shape, times, outcomes, choices, options.label_names)

    layout = scene_layout(model, options.ball_body, options.paddle_body)
    position, quat_wxyz = body_trajectories(
        model, states, (layout.ball_body, *layout.moving_bodies)
    )
    ball_velocity = states[..., ball_state_indices(model)[1][:3]]  # world-frame linear velocity
    with atomic_output(path, suffix=".rrd") as tmp, _sink_errors(path):  # complete, or the old
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=_recording_id(options.seed, states))
        rec.save(str(tmp), default_blueprint=default_blueprint())
        rec.log(
            ENTITY_INFO,
            rr.AnyValues(
                format=FORMAT,
                version=FORMAT_VERSION,
                episodes=n,
                span=episodes.span,
                metadata=meta_text,
            ),
            static=True,
        )
        log_scene(rec, model, layout)
        _send_frames(rec, episodes, layout, position, quat_wxyz)
        _send_trail_and_gating(rec, episodes, position[:, :, 0])
        events = _event_logs(episodes, position[:, :, 0], ball_velocity, choices.names)
        event_counts = _send_events(rec, episodes, events)
        _send_episode_rows(rec, episodes, event_counts)
        rec.flush()
        rec.disconnect()
        # Rerun only logs a failed write (a full disk): read the file back before it replaces
        # anything, so an incomplete recording never gets the final name.
        _check_complete(tmp, path, n)
    return _written_summary(path, episodes, t_kept, event_counts, meta)


def _checked_episodes(
    shape: tuple[int, ...],
    times: np.ndarray,
    outcomes: OutcomesLike,
    choices: PrimitiveChoices,
    label_names: Mapping[int, str] | None,
) -> _Episodes:
    """The per-episode values for states of ``shape`` (N, T, nstate), checked against it."""
    n, t_kept, _ = shape
    times = np.broadcast_to(np.asarray(times, dtype=np.float64), (n, t_kept))
    labels = np.asarray(outcomes.label, dtype=int).reshape(-1)
    if labels.size != n:
        raise ValueError(f"outcomes of {labels.size} episodes for states of {n}")
    hit_times = np.asarray(outcomes.hit_time, dtype=float).reshape(n)
    landing = np.asarray(outcomes.landing_point, dtype=float).reshape(n, 3)
    probabilities = choices.probabilities
    if probabilities is not None:
        probabilities = np.asarray(probabilities, dtype=np.float64)
        if probabilities.ndim != 2 or probabilities.shape[0] != n:
            raise ValueError(f"probabilities must be ({n}, K), got {probabilities.shape}")
    primitives = choices.primitives
    chosen = np.full(n, -1, dtype=int) if primitives is None else np.asarray(primitives, int)
    if chosen.shape != (n,):
        raise ValueError(f"primitives must have shape ({n},), got {chosen.shape}")
    names = dict(label_names) if label_names is not None else _default_label_names()
    chosen_p = np.full(n, np.nan)
    if probabilities is not None:
        valid = (chosen >= 0) & (chosen < probabilities.shape[1])
        chosen_p[valid] = probabilities[np.flatnonzero(valid), chosen[valid]]
    span = max(float(np.ceil(np.nanmax(times[:, -1]) + 1e-9)), 1.0)
    return _Episodes(
        times=times,
        labels=labels,
        label_text=[names.get(int(code), f"label {int(code)}") for code in labels],
        hit_times=hit_times,
        landing=landing,
        chosen=chosen,
        probabilities=probabilities,
        chosen_p=chosen_p,
        span=span,
        start=span * np.arange(n),
    )


def _send_frames(
    rec: rr.RecordingStream,
    episodes: _Episodes,
    layout: SceneLayout,
    position: np.ndarray,
    quat_wxyz: np.ndarray,
) -> None:
    """The ball and the moving bodies per kept frame: one ``send_columns`` per entity.

    ``position`` (N, T, B, 3) and ``quat_wxyz`` (N, T, B, 4) hold the ball first, then the
    layout's moving bodies.
    """
    n, t_kept = episodes.times.shape
    frame_index = [
        rr.TimeColumn(SIM_TIME, duration=_ns((episodes.start[:, None] + episodes.times).ravel())),
        rr.TimeColumn(EPISODE, sequence=np.repeat(np.arange(n, dtype=np.int64), t_kept)),
    ]
    _send(
        rec,
        ENTITY_BALL,
        indexes=frame_index,
        columns=rr.Points3D.columns(positions=position[:, :, 0].reshape(-1, 3)),
    )
    xyzw = wxyz_to_xyzw(quat_wxyz)
    for j, entity in enumerate(layout.moving_paths, start=1):
        _send(
            rec,
            entity,
            indexes=frame_index,
            columns=rr.Transform3D.columns(
                translation=position[:, :, j].reshape(-1, 3),
                quaternion=xyzw[:, :, j].reshape(-1, 4),
            ),
        )


def _send_trail_and_gating(rec: rr.RecordingStream, episodes: _Episodes, ball: np.ndarray) -> None:
    """Per episode, the ball's whole path (``ball``: (N, T, 3)) and the gating bars."""
    n = episodes.start.size
    _send(
        rec,
        ENTITY_TRAIL,
        indexes=_episode_index(episodes.start),
        columns=rr.LineStrips3D.columns(
            strips=list(ball), colors=[[255, 140, 0]] * n, radii=[0.004] * n
        ),
    )
    if episodes.probabilities is None:
        return
    for k in range(n):  # a BarChart row is one tensor: one call per episode
        _send(
            rec,
            ENTITY_GATING,
            indexes=[
                rr.TimeColumn(SIM_TIME, duration=_ns(episodes.start[k : k + 1])),
                rr.TimeColumn(EPISODE, sequence=[k]),
            ],
            columns=rr.BarChart.columns(values=episodes.probabilities[k]),
        )


def _event_logs(
    episodes: _Episodes, ball: np.ndarray, velocity: np.ndarray, names: Sequence[str] | None
) -> list[list[tuple[float, str, str]]]:
    """Each episode's event log from the ball's (N, T, 3) positions and velocities."""
    return [
        episode_events(
            k,
            BallTrack(episodes.times[k], ball[k], velocity[k]),
            episodes.label_text[k],
            episodes.hit_times[k],
            episodes.landing[k],
            choice_text(int(episodes.chosen[k]), episodes.chosen_p[k], names),
        )
        for k in range(episodes.start.size)
    ]


def _send_events(
    rec: rr.RecordingStream, episodes: _Episodes, events: list[list[tuple[float, str, str]]]
) -> np.ndarray:
    """The event log of all episodes in one ``send_columns``; returns the (N,) entry counts."""
    event_counts = np.array([len(e) for e in events], dtype=int)
    flat = [e for episode_events in events for e in episode_events]
    _send(
        rec,
        ENTITY_EVENTS,
        indexes=[
            rr.TimeColumn(
                SIM_TIME,
                duration=_ns(
                    np.repeat(episodes.start, event_counts) + np.array([e[0] for e in flat])
                ),
            ),
            rr.TimeColumn(
                EPISODE,
                sequence=np.repeat(np.arange(len(events), dtype=np.int64), event_counts),
            ),
        ],
        columns=rr.TextLog.columns(text=[e[2] for e in flat], level=[e[1] for e in flat]),
    )
    return event_counts


def _send_episode_rows(
    rec: rr.RecordingStream, episodes: _Episodes, event_counts: np.ndarray
) -> None:
    """One row per episode of the values that ``summarize_recording`` reads back."""
    n, t_kept = episodes.times.shape
    _send(
        rec,
        ENTITY_EPISODES,
        indexes=_episode_index(episodes.start),
        columns=rr.AnyValues.columns(
            label=episodes.label_text,
            label_code=episodes.labels.astype(np.int64),
            hit_time=episodes.hit_times,
            landing_x=episodes.landing[:, 0],
            landing_y=episodes.landing[:, 1],
            landing_z=episodes.landing[:, 2],
            primitive=episodes.chosen.astype(np.int64),
            probability=episodes.chosen_p,
            frames=np.full(n, t_kept, dtype=np.int64),
            duration=_durations(episodes),
            start_time=episodes.start,
            events=event_counts.astype(np.int64),
        ),
    )


def _written_summary(
    path: str | Path,
    episodes: _Episodes,
    t_kept: int,
    event_counts: np.ndarray,
    meta: dict[str, Any],
) -> RecordingSummary:
    """The summary of a written recording, from the values it was written from."""
    return RecordingSummary(
        path=str(path),
        episodes=episodes.start.size,
        labels=tuple(episodes.label_text),
        label_codes=episodes.labels,
        hit_times=episodes.hit_times,
        landing_points=episodes.landing,
        primitives=episodes.chosen,
        chosen_probabilities=episodes.chosen_p,
        frames=np.full(episodes.start.size, t_kept, dtype=int),
        durations=_durations(episodes),
        start_times=episodes.start,
        events=event_counts,
        metadata=meta,
    )


def _check_complete(tmp: Path, path: str | Path, n: int) -> None:
    """Raise ``incomplete_write_error`` unless ``tmp`` reads back as ``n`` episodes."""
    try:
        complete = summarize_recording(tmp).episodes == n
    except (ValueError, OSError):
        complete = False
    if not complete:
        raise incomplete_write_error(path, "the recording")


def _durations(episodes: _Episodes) -> np.ndarray:
    return episodes.times[:, -1] - episodes.times[:, 0]


def _episode_index(start: np.ndarray) -> list[rr.TimeColumn]:
    """The index of one row per episode, at the episode's start."""
    return [
        rr.TimeColumn(SIM_TIME, duration=_ns(start)),
        rr.TimeColumn(EPISODE, sequence=np.arange(start.size, dtype=np.int64)),
    ]


def _send(rec: rr.RecordingStream, entity: str, *, indexes: list, columns: Any) -> None:
    """``send_columns`` that raises on bad data instead of warning."""
    rec.send_columns(entity, indexes=indexes, columns=columns, strict=True)


def _ns(seconds: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype("timedelta64[ns]")


def _default_label_names() -> dict[int, str]:
    return {int(member): member.name for member in Outcome}


def _recording_id(seed: int, states: np.ndarray) -> uuid.UUID:
    """A deterministic id: the same seed and episodes give the same id, other episodes another.

    (The viewer merges recordings that share an id, e.g. two training iterations' files.)
    """
    digest = hashlib.sha256(np.int64(seed).tobytes() + np.ascontiguousarray(states).tobytes())
    return uuid.UUID(bytes=digest.digest()[:16], version=4)


@contextlib.contextmanager
def _sink_errors(path: str | Path) -> Iterator[None]:
    """Turn the ``RuntimeError`` of a Rerun file sink that failed to write into an ``OSError``."""
    try:
        yield
    except RuntimeError as exc:
        if "writ" not in str(exc).lower():  # not the file sink: a bug, keep it
            raise
        raise incomplete_write_error(path, "the recording") from exc
