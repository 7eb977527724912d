"""Read a recording back from the ``.rrd`` file itself (``rerun.chunk.RrdReader``)."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from tabletennis.base.errors import UsageError
from tabletennis.io.recording.spec import (
    ENTITY_BALL,
    ENTITY_EPISODES,
    ENTITY_EVENTS,
    ENTITY_INFO,
    ENTITY_PADDLE,
    EPISODE,
    FORMAT,
    FORMAT_VERSION,
    SIM_TIME,
)
from tabletennis.io.recording.summary import EpisodePaths, RecordingSummary


def _read_batches(path: str | Path) -> dict[str, list[Any]]:
    """All chunks of the file's first recording as Arrow record batches, by entity path."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.exists():
        raise UsageError(f"recording not found: {path}")
    if not path.is_file():
        raise UsageError(f"not a recording file: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. "no footer": the error below says enough
            reader = RrdReader(path)
            if not reader.recordings():
                raise UsageError(f"{path} holds no Rerun recording")
            batches: dict[str, list[Any]] = {}
            for chunk in reader.stream():
                entity = chunk.entity_path.lstrip("/")
                batches.setdefault(entity, []).append(chunk.to_record_batch())
    except ValueError as exc:
        if "holds no Rerun recording" in str(exc):
            raise
        raise UsageError(f"{path} is not a readable Rerun recording (corrupted?): {exc}") from None
    except Exception as exc:  # the reader raises several exception types on bad bytes
        raise UsageError(f"{path} is not a readable Rerun recording (corrupted?): {exc}") from None
    return batches


def _column(batches: list[Any], name: str) -> list[Any]:
    values: list[Any] = []
    for batch in batches:
        if name in batch.schema.names:
            values.extend(batch.column(name).to_pylist())
        else:
            values.extend([None] * batch.num_rows)
    return values


def _scalar(values: list[Any], dtype: type) -> np.ndarray:
    out = [
        v[0] if isinstance(v, list) and v else (math.nan if dtype is float else -1) for v in values
    ]
    return np.asarray(out, dtype=dtype)


def _sorted_rows(batches: list[Any]) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """(episode, sim_time in s) per row and the batches, for sorting rows of temporal chunks."""
    episode = np.asarray(_column(batches, EPISODE), dtype=np.int64)
    sim_ns = (
        np.concatenate([np.asarray(b.column(SIM_TIME).cast("int64").to_numpy()) for b in batches])
        if batches
        else np.zeros(0, np.int64)
    )
    return episode, sim_ns * 1e-9, batches


def _summary_from_batches(path: str | Path, batches: dict[str, list[Any]]) -> RecordingSummary:
    info = batches.get(ENTITY_INFO)
    if not info or _column(info, "format")[-1] != [FORMAT]:
        raise UsageError(f"{path} is a Rerun file but not a table-tennis recording")
    version = _column(info, "version")[-1][0]
    if version != FORMAT_VERSION:
        raise UsageError(
            f"{path} has recording format version {version}, expected {FORMAT_VERSION}"
        )
    rows = batches.get(ENTITY_EPISODES, [])
    episode = np.asarray(_column(rows, EPISODE), dtype=np.int64)
    order = np.argsort(episode, kind="stable")

    def get(name: str, dtype: type) -> np.ndarray:
        return _scalar(_column(rows, name), dtype)[order]

    labels = tuple(v[0] for v in np.asarray(_column(rows, "label"), dtype=object)[order])
    return RecordingSummary(
        path=str(path),
        episodes=int(episode.size),
        labels=labels,
        label_codes=get("label_code", int),
        hit_times=get("hit_time", float),
        landing_points=np.stack(
            [get("landing_x", float), get("landing_y", float), get("landing_z", float)], axis=1
        )
        if episode.size
        else np.zeros((0, 3)),
        primitives=get("primitive", int),
        chosen_probabilities=get("probability", float),
        frames=get("frames", int),
        durations=get("duration", float),
        start_times=get("start_time", float),
        events=get("events", int),
        metadata=json.loads(_column(info, "metadata")[-1][0]),
    )


def summarize_recording(path: str | Path) -> RecordingSummary:
    """Read what a recording holds back from the file itself.

    Raises:
        ValueError: The file is missing, corrupted, or not a table-tennis recording.
    """
    return _summary_from_batches(path, _read_batches(path))


def _positions(batches: list[Any], component: str, summary: RecordingSummary):
    """Per-episode (times since launch, positions) of a temporal 3-vector component."""
    if not batches:
        return [np.zeros(0)] * summary.episodes, [np.zeros((0, 3), np.float32)] * summary.episodes
    episode, sim_time, _ = _sorted_rows(batches)
    values = []
    for batch in batches:
        col = batch.column(component) if component in batch.schema.names else None
        for v in col.to_pylist() if col is not None else [None] * batch.num_rows:
            values.append(v[0] if v else [math.nan] * 3)
    values = np.asarray(values, dtype=np.float32).reshape(-1, 3)
    order = np.lexsort((sim_time, episode))
    episode, sim_time, values = episode[order], sim_time[order], values[order]
    times, points = [], []
    for k in range(summary.episodes):
        mask = episode == k
        times.append(sim_time[mask] - summary.start_times[k])
        points.append(values[mask])
    return times, points


def read_episode_paths(path: str | Path) -> EpisodePaths:
    """Read the ball's and the paddle's paths per episode back from a recording.

    Raises:
        ValueError: The file is missing, corrupted, or not a table-tennis recording.
    """
    batches = _read_batches(path)
    summary = _summary_from_batches(path, batches)
    times, ball = _positions(batches.get(ENTITY_BALL, []), "Points3D:positions", summary)
    _, paddle = _positions(batches.get(ENTITY_PADDLE, []), "Transform3D:translation", summary)
    return EpisodePaths(times=tuple(times), ball=tuple(ball), paddle=tuple(paddle), summary=summary)


def read_events(path: str | Path) -> list[tuple[int, float, str, str]]:
    """The event log: ``(episode, sim_time, level, text)`` per entry, in time order.

    Raises:
        ValueError: The file is missing, corrupted, or not a table-tennis recording.
    """
    batches = _read_batches(path)
    _summary_from_batches(path, batches)
    rows = batches.get(ENTITY_EVENTS, [])
    if not rows:
        return []
    episode, sim_time, _ = _sorted_rows(rows)
    text = [v[0] for v in _column(rows, "TextLog:text")]
    level = [v[0] if v else "" for v in _column(rows, "TextLog:level")]
    order = np.lexsort((sim_time, episode))
    return [(int(episode[i]), float(sim_time[i]), level[i], text[i]) for i in order]
