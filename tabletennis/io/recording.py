"""Rerun recordings of table-tennis episodes: write them headlessly, read them back.

This is the only module of the project that imports ``rerun``. A recording is one ``.rrd`` file
that holds, per episode, the static scene (table, net), the arm's links and the paddle as posed
bodies, the ball and its trail, the events (serve, bounces, hit, landing, outcome) as a text log,
and the gating probabilities π(·|s) as a bar chart with the chosen primitive (DESIGN.md §8).

Timelines: ``episode`` (sequence: the episode's index) and ``sim_time`` (duration). ``sim_time``
runs on across the episodes of a recording: episode ``k`` starts at ``k * span`` where ``span`` is
the longest episode rounded up to a whole second, so scrubbing ``sim_time`` plays the episodes one
after another and the ``episode`` timeline jumps between them. The times stored in the summary
(hit times) are seconds since the episode's launch.

Entities (all poses in the world frame; quaternions are xyzw in Rerun, wxyz in MuJoCo):

- ``world/table/<geom>``, ``world/net/<geom>``, ``world/scene/<geom>``: static geometry.
- ``world/arm/<body>`` and ``world/paddle``: a ``Transform3D`` per kept frame, with the body's
  geoms below it as static shapes in the body frame.
- ``world/ball``: ``Points3D`` per kept frame; ``world/ball/trail``: the episode's whole path.
- ``events``: ``TextLog``; ``gating/probabilities``: ``BarChart``; ``episodes``: one row per
  episode of machine-readable values (label, hit time, landing point, primitive, ...) that
  :func:`summarize_recording` reads back; ``recording``: static format marker.

Whole episodes are logged with ``send_columns``: one call per entity for all episodes (each
row carries its own ``sim_time`` and ``episode``; the gating bars take one call per episode, a
bar chart row being one tensor), never a ``log`` call per frame. Body poses are recovered from
the kept physics states with ``mj_setState`` + ``mj_kinematics`` per kept frame.

:func:`record_episodes` simulates (``tabletennis.runs.episodes`` +
``tabletennis.physics.simulator``) and
writes; :func:`write_recording` writes states simulated elsewhere; :func:`summarize_recording`,
:func:`read_episode_paths` and :func:`read_events` read a file back (``rerun.chunk.RrdReader``);
:func:`open_in_viewer` starts the Rerun viewer where there is a display.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import uuid
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tabletennis.base.defaults import DEFAULT_STATE_STRIDE as DEFAULT_STATE_STRIDE  # re-exported
from tabletennis.base.defaults import GRPC_PORT as GRPC_PORT  # re-exported: stated there
from tabletennis.base.defaults import WEB_VIEWER_PORT as WEB_VIEWER_PORT
from tabletennis.base.errors import UsageError
from tabletennis.base.files import atomic_output, incomplete_write_error
from tabletennis.physics.constants import BALL_RADIUS, TABLE_HEIGHT, TABLE_LENGTH, TABLE_WIDTH
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.scene import ball_state_indices

#: Format marker and version stored in every recording (entity ``recording``).
FORMAT = "tabletennis-recording"
FORMAT_VERSION = 1
APPLICATION_ID = "tabletennis"

SIM_TIME = "sim_time"
EPISODE = "episode"

ENTITY_INFO = "recording"
ENTITY_EPISODES = "episodes"
ENTITY_EVENTS = "events"
ENTITY_GATING = "gating/probabilities"
ENTITY_BALL = "world/ball"
ENTITY_TRAIL = "world/ball/trail"
ENTITY_PADDLE = "world/paddle"
ENTITY_ARM = "world/arm"

#: Geom groups drawn (MuJoCo's viewer shows groups 0-2 by default; 3 holds collision shapes).
VISIBLE_GEOM_GROUPS = (0, 1, 2)

#: Full physics state: what ``BatchSimulator.run(..., keep_states=True)`` keeps.
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS

_RETURNED_NAME = Outcome.RETURNED.name
_BOUNCE_TOLERANCE = 0.05  # m, how far from a surface a velocity reversal still counts as a bounce


class OutcomesLike(Protocol):
    """What the recording needs of ``tabletennis.physics.outcomes.EpisodeOutcomes``."""

    label: np.ndarray
    hit_time: np.ndarray
    landing_point: np.ndarray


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


# --------------------------------------------------------------------------------------------
# Pure helpers


def wxyz_to_xyzw(quaternion: np.ndarray) -> np.ndarray:
    """Reorder quaternions from MuJoCo's (w, x, y, z) to Rerun's (x, y, z, w) (last axis)."""
    q = np.asarray(quaternion)
    return q[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(quaternion: np.ndarray) -> np.ndarray:
    """Reorder quaternions from Rerun's (x, y, z, w) to MuJoCo's (w, x, y, z) (last axis)."""
    q = np.asarray(quaternion)
    return q[..., [3, 0, 1, 2]]


def detect_bounces(
    times: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    *,
    table_height: float = TABLE_HEIGHT,
    ball_radius: float = BALL_RADIUS,
    tolerance: float = _BOUNCE_TOLERANCE,
) -> list[tuple[float, str, np.ndarray]]:
    """Find the ball's bounces on the table halves and the floor in one episode's kept frames.

    A bounce is a frame at which the ball's vertical velocity turns from downwards to upwards
    while the ball is within ``tolerance`` of a horizontal surface (with a coarse frame stride
    the reversal is seen up to one frame late, hence the tolerance).

    Args:
        times: (T,) seconds.
        position: (T, 3) ball centre.
        velocity: (T, 3) ball linear velocity.
        table_height: Height of the table top.
        ball_radius: The ball's radius.
        tolerance: Vertical distance to a surface that still counts as touching it.

    Returns:
        ``(time, surface, position)`` per bounce in time order; ``surface`` is ``"own half"``
        (x > 0), ``"opponent half"`` (x < 0) or ``"floor"``.
    """
    vz = velocity[:, 2]
    rising = np.nonzero((vz[:-1] < 0.0) & (vz[1:] >= 0.0))[0] + 1
    bounces = []
    for i in rising:
        x, y, z = position[i]
        on_table = abs(x) <= TABLE_LENGTH / 2 + tolerance and abs(y) <= TABLE_WIDTH / 2 + tolerance
        if on_table and abs(z - (table_height + ball_radius)) <= tolerance:
            surface = "own half" if x > 0 else "opponent half"
        elif z <= ball_radius + tolerance:
            surface = "floor"
        else:
            continue
        bounces.append((float(times[i]), surface, np.array(position[i], dtype=float)))
    return bounces


def body_trajectories(
    model: mujoco.MjModel,
    states: np.ndarray,
    body_ids: Sequence[int],
    *,
    state_spec: int = STATE_SPEC,
) -> tuple[np.ndarray, np.ndarray]:
    """World poses of bodies at every kept state (``mj_setState`` + ``mj_kinematics`` per frame).

    Args:
        model: The model the states belong to.
        states: (N, T, nstate) or (T, nstate) physics states of the kind ``state_spec``.
        body_ids: Bodies whose poses to return.
        state_spec: The ``mjtState`` signature of ``states``.

    Returns:
        ``(position, quaternion_wxyz)`` of shapes (..., T, B, 3) and (..., T, B, 4).
    """
    states = np.asarray(states, dtype=np.float64)
    nstate = mujoco.mj_stateSize(model, state_spec)
    if states.shape[-1] != nstate:
        raise ValueError(
            f"states have {states.shape[-1]} values per frame, the model's state has {nstate}"
        )
    flat = states.reshape(-1, nstate)
    ids = np.asarray(body_ids, dtype=int)
    position = np.empty((flat.shape[0], ids.size, 3))
    quaternion = np.empty((flat.shape[0], ids.size, 4))
    data = mujoco.MjData(model)
    for i, state in enumerate(flat):
        mujoco.mj_setState(model, data, state, state_spec)
        mujoco.mj_kinematics(model, data)
        position[i] = data.xpos[ids]
        quaternion[i] = data.xquat[ids]
    lead = states.shape[:-1]
    return position.reshape(*lead, ids.size, 3), quaternion.reshape(*lead, ids.size, 4)


def _send(rec: rr.RecordingStream, entity: str, *, indexes: list, columns: Any) -> None:
    """``send_columns`` that raises on bad data instead of warning."""
    rec.send_columns(entity, indexes=indexes, columns=columns, strict=True)


def _finite_or_none(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _ns(seconds: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype("timedelta64[ns]")


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, index: int, prefix: str) -> str:
    name = mujoco.mj_id2name(model, obj, index)
    return name if name else f"{prefix}{index}"


# --------------------------------------------------------------------------------------------
# Scene geometry


@dataclass(frozen=True)
class _SceneLayout:
    """Which body of the model goes to which entity."""

    ball_body: int
    moving_bodies: tuple[int, ...]
    moving_paths: tuple[str, ...]
    paddle_index: int  # index into moving_bodies, -1 without a paddle


def _layout(model: mujoco.MjModel, ball_body: str, paddle_body: str) -> _SceneLayout:
    ball = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ball_body)
    if ball < 0:
        raise ValueError(f"the model has no body named {ball_body!r}")
    if model.body_jntnum[ball] != 1 or model.jnt_type[model.body_jntadr[ball]] != 0:
        raise ValueError(f"body {ball_body!r} must have exactly one free joint")
    moving, paths = [], []
    paddle_index = -1
    for b in range(1, model.nbody):
        if b == ball or model.body_weldid[b] == 0 or model.body_geomnum[b] == 0:
            continue
        name = _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")
        if name == paddle_body:
            paddle_index = len(moving)
            paths.append(ENTITY_PADDLE)
        else:
            paths.append(f"{ENTITY_ARM}/{name}")
        moving.append(b)
    return _SceneLayout(
        ball_body=ball,
        moving_bodies=tuple(moving),
        moving_paths=tuple(paths),
        paddle_index=paddle_index,
    )


def _geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return np.round(np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)


def _geom_archetype(model: mujoco.MjModel, g: int) -> Any | None:
    """A Rerun archetype drawing geom ``g`` in its own frame (None for planes, hfields)."""
    kind = model.geom_type[g]
    size = model.geom_size[g]
    color = [_geom_rgba(model, g)]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        # Rerun's capsule runs from (0, 0, 0) to (0, 0, length); MuJoCo's is centred.
        return rr.Capsules3D(
            lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=color
        )
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return rr.Cylinders3D(
            lengths=[2 * size[1]], radii=[size[0]], colors=color, fill_mode="solid"
        )
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        return rr.Mesh3D(
            vertex_positions=model.mesh_vert[v0 : v0 + nv],
            triangle_indices=model.mesh_face[f0 : f0 + nf],
            albedo_factor=color[0],
        )
    return None


def _static_group(geom_name: str, body_name: str) -> str:
    """The entity folder of a static geom: table, net, the arm's base, or the rest of the scene."""
    for name in (geom_name.lower(), body_name.lower()):
        if name.startswith("table"):
            return "world/table"
        if name.startswith("net"):
            return "world/net"
    if body_name.lower().startswith("arm"):
        return f"{ENTITY_ARM}/{body_name}"
    return "world/scene"


def _log_scene(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    layout: _SceneLayout,
    geom_groups: Sequence[int] = VISIBLE_GEOM_GROUPS,
) -> None:
    """Log the static geometry and the moving bodies' shapes (in their body frames)."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    moving = set(layout.moving_bodies)
    body_path = dict(zip(layout.moving_bodies, layout.moving_paths, strict=True))
    for g in range(model.ngeom):
        if model.geom_group[g] not in geom_groups:
            continue
        if model.geom_rgba[g][3] == 0 and model.geom_matid[g] < 0:
            continue
        shape = _geom_archetype(model, g)
        if shape is None:
            continue
        b = int(model.geom_bodyid[g])
        name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom")
        if b in moving:
            path = f"{body_path[b]}/{name}"
            pose = rr.Transform3D(
                translation=model.geom_pos[g], quaternion=wxyz_to_xyzw(model.geom_quat[g])
            )
        elif model.body_weldid[b] == 0:
            body_name = _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body")
            path = f"{_static_group(name, body_name)}/{name}"
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
            pose = rr.Transform3D(translation=data.geom_xpos[g], quaternion=wxyz_to_xyzw(quat))
        else:
            continue  # the ball's own geom: drawn as a point
        rec.log(path, pose, static=True, strict=True)
        rec.log(path, shape, static=True, strict=True)


def default_blueprint() -> rrb.Blueprint:
    """The default layout: the 3D scene, the gating bars and the event log."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="world",
                name="Table",
                # behind and above the robot's end, looking down the table at the opponent
                eye_controls=rrb.archetypes.EyeControls3D(
                    position=[3.6, -1.6, 2.2], look_target=[0.0, 0.0, 0.8], eye_up=[0, 0, 1]
                ),
                line_grid=rrb.archetypes.LineGrid3D(visible=True, spacing=0.5),
            ),
            rrb.Vertical(
                rrb.BarChartView(origin=ENTITY_GATING, name="Gating π(i | s)"),
                rrb.TextLogView(origin=ENTITY_EVENTS, name="Events"),
                row_shares=[1, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=False,
    )


# --------------------------------------------------------------------------------------------
# Writing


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


def write_recording(
    path: str | Path,
    model: mujoco.MjModel,
    states: np.ndarray,
    times: np.ndarray,
    outcomes: OutcomesLike,
    *,
    probabilities: np.ndarray | None = None,
    primitives: np.ndarray | None = None,
    label_names: Mapping[int, str] | None = None,
    primitive_names: Sequence[str] | None = None,
    seed: int = 0,
    metadata: Mapping[str, Any] | None = None,
    ball_body: str = "ball",
    paddle_body: str = "paddle",
) -> RecordingSummary:
    """Write simulated episodes to one ``.rrd`` file with the default blueprint.

    Args:
        path: The ``.rrd`` file to write (written atomically: a complete file or the old one).
        model: The model that produced ``states``.
        states: (N, T, nstate) kept full physics states (``mjSTATE_FULLPHYSICS``).
        times: (T,) or (N, T) seconds since launch of each kept state.
        outcomes: Per-episode ``label`` (N,), ``hit_time`` (N,) and ``landing_point`` (N, 3).
        probabilities: (N, K) gating probabilities π(·|s) of each episode's stimulus, or None.
        primitives: (N,) chosen primitive indices, or None (logged as -1).
        label_names: Outcome code → name (default: ``tabletennis.physics.outcomes.Outcome``).
        primitive_names: Optional names of the K primitives for the event log.
        seed: With the states, makes the recording id deterministic.
        metadata: JSON-serialisable facts about the recording (policy, library fingerprint,
            training iteration, ...), stored in the file and returned by the summary.
        ball_body: Name of the ball body (its free joint is ``ball_free``).
        paddle_body: Name of the paddle body (logged as ``world/paddle``).

    Returns:
        The summary of what was written (equal to ``summarize_recording(path)``).
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 3:
        raise ValueError(f"states must be (episodes, frames, nstate), got shape {states.shape}")
    n, t_kept, _ = states.shape
    if n == 0 or t_kept == 0:
        raise ValueError(f"nothing to record: {n} episodes of {t_kept} frames")
    meta = dict(metadata or {})
    meta_text = json.dumps(meta, sort_keys=True)  # fails early on values JSON cannot hold
    times = np.broadcast_to(np.asarray(times, dtype=np.float64), (n, t_kept))
    labels = np.asarray(outcomes.label, dtype=int).reshape(-1)
    if labels.size != n:
        raise ValueError(f"outcomes of {labels.size} episodes for states of {n}")
    hit_times = np.asarray(outcomes.hit_time, dtype=float).reshape(n)
    landing = np.asarray(outcomes.landing_point, dtype=float).reshape(n, 3)
    if probabilities is not None:
        probabilities = np.asarray(probabilities, dtype=np.float64)
        if probabilities.ndim != 2 or probabilities.shape[0] != n:
            raise ValueError(f"probabilities must be ({n}, K), got {probabilities.shape}")
    chosen = np.full(n, -1, dtype=int) if primitives is None else np.asarray(primitives, int)
    if chosen.shape != (n,):
        raise ValueError(f"primitives must have shape ({n},), got {chosen.shape}")
    names = dict(label_names) if label_names is not None else _default_label_names()
    label_text = [names.get(int(code), f"label {int(code)}") for code in labels]

    layout = _layout(model, ball_body, paddle_body)
    bodies = (layout.ball_body, *layout.moving_bodies)
    position, quat_wxyz = body_trajectories(model, states, bodies)
    ball_velocity = states[..., ball_state_indices(model)[1][:3]]  # world-frame linear velocity

    span = max(float(np.ceil(np.nanmax(times[:, -1]) + 1e-9)), 1.0)
    start = span * np.arange(n)

    with atomic_output(path, suffix=".rrd") as tmp, _sink_errors(path):  # complete, or the old
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=_recording_id(seed, states))
        rec.save(str(tmp), default_blueprint=default_blueprint())
        rec.log(
            ENTITY_INFO,
            rr.AnyValues(
                format=FORMAT, version=FORMAT_VERSION, episodes=n, span=span, metadata=meta_text
            ),
            static=True,
        )
        _log_scene(rec, model, layout)

        # Every row carries its own (sim_time, episode): one send_columns per entity for all
        # episodes, whole trajectories at once.
        frame_index = [
            rr.TimeColumn(SIM_TIME, duration=_ns((start[:, None] + times).ravel())),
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
        episode_index = [
            rr.TimeColumn(SIM_TIME, duration=_ns(start)),
            rr.TimeColumn(EPISODE, sequence=np.arange(n, dtype=np.int64)),
        ]
        _send(
            rec,
            ENTITY_TRAIL,
            indexes=episode_index,
            columns=rr.LineStrips3D.columns(
                strips=list(position[:, :, 0]), colors=[[255, 140, 0]] * n, radii=[0.004] * n
            ),
        )
        chosen_p = np.full(n, np.nan)
        if probabilities is not None:
            valid = (chosen >= 0) & (chosen < probabilities.shape[1])
            chosen_p[valid] = probabilities[np.flatnonzero(valid), chosen[valid]]
            for k in range(n):  # a BarChart row is one tensor: one call per episode
                _send(
                    rec,
                    ENTITY_GATING,
                    indexes=[
                        rr.TimeColumn(SIM_TIME, duration=_ns(start[k : k + 1])),
                        rr.TimeColumn(EPISODE, sequence=[k]),
                    ],
                    columns=rr.BarChart.columns(values=probabilities[k]),
                )

        events = [
            _episode_events(
                k,
                times[k],
                position[k, :, 0],
                ball_velocity[k],
                label_text[k],
                hit_times[k],
                landing[k],
                int(chosen[k]),
                chosen_p[k],
                primitive_names,
            )
            for k in range(n)
        ]
        event_counts = np.array([len(e) for e in events], dtype=int)
        flat = [e for episode_events in events for e in episode_events]
        _send(
            rec,
            ENTITY_EVENTS,
            indexes=[
                rr.TimeColumn(
                    SIM_TIME,
                    duration=_ns(np.repeat(start, event_counts) + np.array([e[0] for e in flat])),
                ),
                rr.TimeColumn(
                    EPISODE, sequence=np.repeat(np.arange(n, dtype=np.int64), event_counts)
                ),
            ],
            columns=rr.TextLog.columns(text=[e[2] for e in flat], level=[e[1] for e in flat]),
        )

        duration = times[:, -1] - times[:, 0]
        _send(
            rec,
            ENTITY_EPISODES,
            indexes=[
                rr.TimeColumn(SIM_TIME, duration=_ns(start)),
                rr.TimeColumn(EPISODE, sequence=np.arange(n, dtype=np.int64)),
            ],
            columns=rr.AnyValues.columns(
                label=label_text,
                label_code=labels.astype(np.int64),
                hit_time=hit_times,
                landing_x=landing[:, 0],
                landing_y=landing[:, 1],
                landing_z=landing[:, 2],
                primitive=chosen.astype(np.int64),
                probability=chosen_p,
                frames=np.full(n, t_kept, dtype=np.int64),
                duration=duration,
                start_time=start,
                events=event_counts.astype(np.int64),
            ),
        )
        rec.flush()
        rec.disconnect()
        # Rerun only logs a failed write (a full disk): read the file back before it replaces
        # anything, so an incomplete recording never gets the final name.
        try:
            complete = summarize_recording(tmp).episodes == n
        except (ValueError, OSError):
            complete = False
        if not complete:
            raise incomplete_write_error(path, "the recording")
    return RecordingSummary(
        path=str(path),
        episodes=n,
        labels=tuple(label_text),
        label_codes=labels,
        hit_times=hit_times,
        landing_points=landing,
        primitives=chosen,
        chosen_probabilities=chosen_p,
        frames=np.full(n, t_kept, dtype=int),
        durations=duration,
        start_times=start,
        events=event_counts,
        metadata=meta,
    )


def _episode_events(
    k: int,
    times: np.ndarray,
    ball: np.ndarray,
    velocity: np.ndarray,
    label: str,
    hit_time: float,
    landing: np.ndarray,
    primitive: int,
    probability: float,
    primitive_names: Sequence[str] | None,
) -> list[tuple[float, str, str]]:
    """The event log of one episode: ``(time since launch, level, text)`` in time order."""
    speed = float(np.linalg.norm(velocity[0]))
    what = f"primitive {primitive}" if primitive >= 0 else "no primitive"
    if primitive >= 0 and primitive_names is not None and primitive < len(primitive_names):
        what += f" ({primitive_names[primitive]})"
    if math.isfinite(probability):
        what += f", π = {probability:.3f}"
    x, y, z = ball[0]
    events = [
        (
            float(times[0]),
            "INFO",
            f"episode {k}: serve from ({x:.2f}, {y:.2f}, {z:.2f}) at {speed:.2f} m/s; {what}",
        )
    ]
    bounces = detect_bounces(times, ball, velocity)
    for t, surface, p in bounces:
        events.append((t, "DEBUG", f"episode {k}: bounce on {surface} at ({p[0]:.2f}, {p[1]:.2f})"))
    if math.isfinite(hit_time):
        events.append((float(hit_time), "INFO", f"episode {k}: hit at t = {hit_time:.3f} s"))
    if np.all(np.isfinite(landing)):
        after = [t for t, _, _ in bounces if not math.isfinite(hit_time) or t > hit_time]
        t_land = after[0] if after else float(times[-1])
        events.append(
            (
                t_land,
                "INFO",
                f"episode {k}: landing at ({landing[0]:.2f}, {landing[1]:.2f}, {landing[2]:.2f})",
            )
        )
    level = "INFO" if label == _RETURNED_NAME else "WARN"
    events.append((float(times[-1]), level, f"episode {k}: outcome {label}"))
    events.sort(key=lambda e: e[0])
    return events


# --------------------------------------------------------------------------------------------
# Reading back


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


# --------------------------------------------------------------------------------------------
# The viewer


def has_display(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a graphical display is available (``DISPLAY`` or ``WAYLAND_DISPLAY`` is set)."""
    import os

    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def display_reachable(environ: Mapping[str, str] | None = None, timeout: float = 1.0) -> bool:
    """Whether the display that ``DISPLAY`` / ``WAYLAND_DISPLAY`` names accepts a connection.

    X11: the socket ``/tmp/.X11-unix/X<n>`` for a local display (``:n``), TCP port 6000 + n of
    ``host:n``. Wayland: the socket ``$XDG_RUNTIME_DIR/$WAYLAND_DISPLAY``.
    """
    import os
    import socket

    env = os.environ if environ is None else environ
    wayland = env.get("WAYLAND_DISPLAY")
    if wayland:
        runtime = env.get("XDG_RUNTIME_DIR", "")
        if os.path.exists(wayland if wayland.startswith("/") else os.path.join(runtime, wayland)):
            return True
    display = env.get("DISPLAY", "")
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return False
    try:
        if host in ("", "unix"):
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.settimeout(timeout)
                sock.connect(f"/tmp/.X11-unix/X{number}")
        else:
            socket.create_connection((host, 6000 + int(number)), timeout=timeout).close()
    except OSError:
        return False
    return True


def viewer_command(path: str | Path) -> list[str]:
    """The command that opens ``path`` in the Rerun viewer shipped with ``rerun-sdk``."""
    import sys

    return [sys.executable, "-m", "rerun_cli", str(path)]


#: Both servers listen here only: the recording is not shown to the network.
WEB_BIND = "127.0.0.1"


def web_viewer_command(
    path: str | Path, web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT
) -> list[str]:
    """``rerun --serve-web`` for ``path``, both servers bound to 127.0.0.1."""
    import sys

    return [
        sys.executable, "-m", "rerun_cli", "--serve-web", "--bind", WEB_BIND,
        "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(path),
    ]  # fmt: skip


def web_viewer_url(
    web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT, renderer: str | None = None
) -> str:
    """The address that opens the served recording in a browser.

    Args:
        web_port: port of the web viewer.
        grpc_port: port of the gRPC proxy holding the recording.
        renderer: ``"webgl"`` for browsers without WebGPU (e.g. software GL), or None.
    """
    from urllib.parse import quote

    data = quote(f"rerun+http://{WEB_BIND}:{grpc_port}/proxy", safe="")
    url = f"http://{WEB_BIND}:{web_port}/?url={data}"
    return url + (f"&renderer={renderer}" if renderer else "")


def serve_web(
    path: str | Path, web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT, log: Any = None
):
    """Start ``rerun --serve-web`` for a recording; returns the ``subprocess.Popen``.

    The server runs in a session of its own (``python -m rerun_cli`` starts the ``rerun`` binary
    as a child); stop both with ``stop_server``. ``log`` receives the server's output (a file
    object; None: this process's stderr).

    Raises:
        ValueError: The file is not a readable table-tennis recording.
    """
    import subprocess

    summarize_recording(path)
    return subprocess.Popen(  # noqa: S603
        web_viewer_command(path, web_port, grpc_port),
        stdout=subprocess.DEVNULL,
        stderr=log,
        start_new_session=True,
    )


def stop_server(server, timeout: float = 30.0) -> None:
    """Stop a ``serve_web`` server and the ``rerun`` process it started (its process group)."""
    import os
    import signal
    import subprocess

    try:
        os.killpg(server.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    try:
        server.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()


def open_in_viewer(path: str | Path) -> None:
    """Open a recording in the Rerun viewer, detached (returns at once).

    Raises:
        ValueError: The file is not a readable table-tennis recording.
    """
    import subprocess

    summarize_recording(path)  # a clear error before a viewer window opens on a bad file
    subprocess.Popen(viewer_command(path), start_new_session=True)  # noqa: S603


# --------------------------------------------------------------------------------------------
# Simulate and record
