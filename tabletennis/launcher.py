"""The stimulus: seeded serves from the opponent's end, real rally balls, hitting-plane prediction.

A serve is launched at t = 0 from a point behind the opponent's end line (x < -1.37) towards the
robot. Every serve that ``launch_balls`` returns has been simulated (ball only, the calibrated
contacts of the scene): its first contact is one bounce on the robot's half, and it then
crosses the virtual hitting plane ``x = HITTING_PLANE_X`` inside the hitting region
(``constants.HITTING_REGION_Y`` x ``HITTING_REGION_Z``) no later than ``MAX_ARRIVAL_TIME`` s after
launch. Candidates that miss are redrawn from the same generator, so the same seed gives the same
serves.

The ranges of the parametric serves live in one place, ``PRESETS`` (see ``LauncherPreset`` for
the meaning of each range). The preset ``rally`` replays real incoming balls: the ball states of
``tabletennis/data/rallies-even.json`` (measured just after real human and robot hits, CC-BY 4.0
Google LLC, see ``tabletennis/data/README.md``), converted to the world frame, of which it keeps
those that bounce on the robot's half and cross the hitting plane in time (anywhere on it).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis import scene
from tabletennis.aiming import outgoing_velocity
from tabletennis.constants import (
    BALL_RADIUS,
    HITTING_PLANE_X,
    HITTING_REGION_Y,
    HITTING_REGION_Z,
    MAX_ARRIVAL_TIME,
    TABLE_HEIGHT,
    TIMESTEP,
)
from tabletennis.outcomes import SensorLayout

#: Length of the ball-only prediction (s): long enough for every accepted arrival.
PREDICTION_HORIZON = MAX_ARRIVAL_TIME + 0.05
#: The real rally ball states shipped with the package.
RALLY_DATA = Path(__file__).resolve().parent / "data" / "rallies-even.json"
_RALLY_FIELDS = (
    "pos_x",
    "pos_y",
    "pos_z",
    "vel_x",
    "vel_y",
    "vel_z",
    "w_vel_x",
    "w_vel_y",
    "w_vel_z",
)
_CHUNK = 1024  # balls per ball-only rollout (bounds memory: ~15 MB per 100 balls)


@dataclasses.dataclass(frozen=True)
class BallStates:
    """Ball states at launch (t = 0) in the world frame.

    Attributes:
        position: (N, 3) m.
        velocity: (N, 3) m/s.
        spin: (N, 3) angular velocity, rad/s.
    """

    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "spin"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.ndim != 2 or value.shape[1] != 3:
                raise ValueError(f"BallStates.{name} must have shape (N, 3), got {value.shape}")
            object.__setattr__(self, name, value)
        if not self.position.shape[0] == self.velocity.shape[0] == self.spin.shape[0]:
            raise ValueError("BallStates arrays differ in length")

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> BallStates:
        """The balls ``idx`` (an index array, a mask or a slice)."""
        return BallStates(self.position[idx], self.velocity[idx], self.spin[idx])

    @classmethod
    def concatenate(cls, parts: Sequence[BallStates]) -> BallStates:
        """Join several sets of balls, in order."""
        if not parts:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
        return cls(
            np.concatenate([p.position for p in parts]),
            np.concatenate([p.velocity for p in parts]),
            np.concatenate([p.spin for p in parts]),
        )


@dataclasses.dataclass(frozen=True)
class LauncherPreset:
    """A distribution of serves: each field is a (low, high) range drawn uniformly.

    Attributes:
        x: launch position along the table (m; behind the opponent's end line at -1.37).
        y: launch position across the table (m).
        z: launch height (m above the floor; the table top is at 0.76).
        flight_time: time from the launch to the aimed bounce (s); it sets the speed.
        bounce_x: where the serve is aimed to bounce on the robot's half (m along x). The launch
            velocity carries a ball with gravity and drag (``aiming.outgoing_velocity``) to this
            bounce point in ``flight_time``; spin (not in that model) moves the real bounce a
            little, and the simulation check keeps the serves that bounce on the robot's half
            and reach the hitting region.
        target_y: lateral aim (m): the horizontal direction points from the launch point to
            (HITTING_PLANE_X, target_y); side spin then curves the ball.
        topspin: spin about the horizontal axis across the flight (rad/s; + topspin, - backspin).
        sidespin: spin about the vertical axis (rad/s; + curves the ball to +y).
        description: one line for the command line's help.
        source: a ball-states JSON file to replay instead (then the ranges are unused).
    """

    x: tuple[float, float] = (-1.75, -1.5)
    y: tuple[float, float] = (-0.35, 0.35)
    z: tuple[float, float] = (0.9, 1.05)
    flight_time: tuple[float, float] = (0.3, 0.45)
    bounce_x: tuple[float, float] = (0.3, 1.0)
    target_y: tuple[float, float] = (-0.6, 0.6)
    topspin: tuple[float, float] = (-20.0, 20.0)
    sidespin: tuple[float, float] = (-10.0, 10.0)
    description: str = ""
    source: str | None = None


#: The named serve distributions; ``rally`` replays the real ball states.
PRESETS: dict[str, LauncherPreset] = {
    "default": LauncherPreset(description="mixed serves, mild top/back/side spin"),
    "nospin": LauncherPreset(
        topspin=(0.0, 0.0), sidespin=(0.0, 0.0), description="as default, without spin"
    ),
    "slow": LauncherPreset(
        flight_time=(0.45, 0.55), bounce_x=(0.25, 0.8), description="slow, looping serves"
    ),
    "fast": LauncherPreset(
        flight_time=(0.25, 0.32), bounce_x=(0.5, 1.1), description="fast, flat serves"
    ),
    "topspin": LauncherPreset(
        topspin=(30.0, 60.0), sidespin=(0.0, 0.0), description="topspin serves (30-60 rad/s)"
    ),
    "backspin": LauncherPreset(
        topspin=(-60.0, -30.0), sidespin=(0.0, 0.0), description="backspin serves (30-60 rad/s)"
    ),
    "rally": LauncherPreset(
        description="real incoming balls from human and robot rallies (CC-BY 4.0 Google LLC)",
        source="rallies-even.json",
    ),
}


@dataclasses.dataclass(frozen=True)
class Stimulus:
    """The predicted crossing of the hitting plane ``x = HITTING_PLANE_X`` by each ball.

    Attributes:
        position: (N, 3) ball position at the crossing (x = HITTING_PLANE_X).
        velocity: (N, 3) ball velocity at the crossing.
        time: (N,) seconds after launch.
        valid: (N,) bool: the ball bounced once on the robot's half, touched nothing else, and
            crossed the plane within the prediction horizon (other fields are NaN where false).
    """

    position: np.ndarray
    velocity: np.ndarray
    time: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def subset(self, idx: np.ndarray | Sequence[int] | slice) -> Stimulus:
        """The stimuli ``idx``."""
        return Stimulus(self.position[idx], self.velocity[idx], self.time[idx], self.valid[idx])

    @classmethod
    def concatenate(cls, parts: Sequence[Stimulus]) -> Stimulus:
        """Join several stimuli, in order."""
        return cls(
            np.concatenate([p.position for p in parts]),
            np.concatenate([p.velocity for p in parts]),
            np.concatenate([p.time for p in parts]),
            np.concatenate([p.valid for p in parts]),
        )

    def in_region(self) -> np.ndarray:
        """(N,) bool: valid and inside the hitting region (y, z) by MAX_ARRIVAL_TIME."""
        y, z = self.position[:, 1], self.position[:, 2]
        with np.errstate(invalid="ignore"):
            return (
                self.valid
                & (y >= HITTING_REGION_Y[0])
                & (y <= HITTING_REGION_Y[1])
                & (z >= HITTING_REGION_Z[0])
                & (z <= HITTING_REGION_Z[1])
                & (self.time <= MAX_ARRIVAL_TIME)
            )


def _generator(rng: int | Sequence[int] | np.random.Generator) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _uniform(gen: np.random.Generator, bounds: tuple[float, float], n: int) -> np.ndarray:
    low, high = bounds
    return low + (high - low) * gen.random(n)


def sample_serves(preset: LauncherPreset, n: int, rng: np.random.Generator) -> BallStates:
    """Draw n candidate serves from a parametric preset (not yet checked by simulation)."""
    x, y, z = (_uniform(rng, r, n) for r in (preset.x, preset.y, preset.z))
    flight_time = _uniform(rng, preset.flight_time, n)
    bounce_x = _uniform(rng, preset.bounce_x, n)
    target_y = _uniform(rng, preset.target_y, n)
    topspin = _uniform(rng, preset.topspin, n)
    sidespin = _uniform(rng, preset.sidespin, n)
    azimuth = np.arctan2(target_y - y, HITTING_PLANE_X - x)
    bounce = np.stack(
        [bounce_x, y + np.tan(azimuth) * (bounce_x - x), np.full(n, TABLE_HEIGHT + BALL_RADIUS)],
        axis=1,
    )
    position = np.stack([x, y, z], axis=1)
    velocity = outgoing_velocity(position, bounce, flight_time)
    heading = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(n)], axis=1)
    across = np.cross(np.array([0, 0, 1.0]), heading)  # topspin axis for this heading
    spin = topspin[:, None] * across + sidespin[:, None] * np.array([0, 0, 1.0])
    return BallStates(position, velocity, spin)


def launch_balls(
    preset: str | LauncherPreset, n: int, rng: int | Sequence[int] | np.random.Generator
) -> BallStates:
    """Launch n balls from a preset, reproducibly.

    Args:
        preset: a name in ``PRESETS`` or a ``LauncherPreset``.
        n: number of balls (>= 0).
        rng: a seed, a seed sequence (e.g. ``[seed, batch]``) or a numpy Generator.

    Returns:
        n ball states at t = 0; each bounces once on the robot's half and reaches the hitting
        plane (inside the hitting region for parametric presets) by ``MAX_ARRIVAL_TIME``.

    Raises:
        ValueError: an unknown preset name, a negative n, or a preset that almost never hits.
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"unknown launcher preset {preset!r}; known: {', '.join(PRESETS)}")
        preset = PRESETS[preset]
    if n < 0:
        raise ValueError(f"number of balls must be >= 0, got {n}")
    gen = _generator(rng)
    if n == 0:
        return BallStates.concatenate([])
    if preset.source is not None:
        pool = _rally_pool(str(_resolve_source(preset.source)))
        idx = gen.choice(len(pool), size=n, replace=n > len(pool))
        return pool.subset(idx)
    accepted: list[BallStates] = []
    stimuli: list[Stimulus] = []
    count, tried = 0, 0
    while count < n:
        batch = max(16, math.ceil(1.3 * (n - count)))
        candidates = sample_serves(preset, batch, gen)
        stimulus = _simulate_hitting_plane(candidates, None)
        keep = stimulus.in_region()
        accepted.append(candidates.subset(keep))
        stimuli.append(stimulus.subset(keep))
        count += int(keep.sum())
        tried += batch
        if tried >= 200 and count < 0.02 * tried:
            raise ValueError(f"launcher preset accepts almost no serves ({count} of {tried})")
    balls = BallStates.concatenate(accepted).subset(slice(0, n))
    _remember(balls, Stimulus.concatenate(stimuli).subset(slice(0, n)))
    return balls


def _resolve_source(source: str) -> Path:
    path = Path(source)
    if not path.is_absolute() and not path.exists():
        path = RALLY_DATA.parent / source
    return path


def load_ball_states(path: str | os.PathLike) -> BallStates:
    """Read ball states in the format and frame of ``shared/data/ball-states``.

    The file is a JSON list of objects with ``pos_x|y|z`` (m), ``vel_x|y|z`` (m/s) and
    ``w_vel_x|y|z`` (rad/s) in the data set's frame (origin at the table-top centre, x across,
    y along the table, z up); they are converted to the world frame: x = -pos_y, y = pos_x,
    z = pos_z + TABLE_HEIGHT, and velocities and spins rotate the same way.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not JSON, not a non-empty list of such objects, or non-finite values.
    """
    path = Path(path)
    try:
        records = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a JSON file ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a JSON text file") from None
    if not isinstance(records, list) or not records:
        raise ValueError(f"{path}: expected a non-empty JSON list of ball states")
    try:
        values = np.array([[float(r[f]) for f in _RALLY_FIELDS] for r in records])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"{path}: every ball state needs the numeric fields {', '.join(_RALLY_FIELDS)} "
            f"({type(exc).__name__}: {exc})"
        ) from None
    if not np.isfinite(values).all():
        raise ValueError(f"{path}: ball states contain non-finite values")
    pos, vel, spin = values[:, 0:3], values[:, 3:6], values[:, 6:9]

    def rotate(v: np.ndarray) -> np.ndarray:
        return np.stack([-v[:, 1], v[:, 0], v[:, 2]], axis=1)

    return BallStates(rotate(pos) + np.array([0.0, 0.0, TABLE_HEIGHT]), rotate(vel), rotate(spin))


def _fingerprint(*arrays: np.ndarray) -> str:
    digest = hashlib.sha1()
    for a in arrays:
        digest.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return digest.hexdigest()


def _models_fingerprint() -> str:
    digest = hashlib.sha1()
    for path in sorted(scene.assets_dir().glob("*.xml")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "tabletennis"


@functools.cache
def _rally_pool(path: str) -> BallStates:
    """The balls of a ball-states file that bounce on the robot's half and reach the plane.

    Simulating all 6,544 real balls takes tens of seconds, so the kept indices are cached on
    disk (``$XDG_CACHE_HOME/tabletennis``), keyed by the file's contents and every model file:
    any change to the physics recomputes them.
    """
    balls = load_ball_states(path)
    key = _fingerprint(balls.position, balls.velocity, balls.spin)[:16] + _models_fingerprint()
    cache = _cache_dir() / f"rally-keep-{key}.npy"
    try:
        keep = np.load(cache)
    except (OSError, ValueError):
        keep = None
    if keep is None or keep.shape != (len(balls),) or keep.dtype != bool:
        keep = np.zeros(len(balls), dtype=bool)
        towards = balls.velocity[:, 0] > 0  # balls flying away from the robot never arrive
        stimulus = predict_hitting_plane(balls.subset(towards))
        keep[towards] = stimulus.valid & (stimulus.time <= MAX_ARRIVAL_TIME)
        try:
            cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache.with_suffix(f".{os.getpid()}.tmp.npy")
            np.save(tmp, keep)
            os.replace(tmp, cache)
        except OSError:
            pass
    if not keep.any():
        raise ValueError(f"{path}: no ball bounces on the robot's half and reaches the plane")
    return balls.subset(keep)


@functools.cache
@functools.cache
def _ball_model() -> mujoco.MjModel:
    """The ball-only scene, compiled once (18 ms a compile; rollouts only read it)."""
    return scene.load_model("ball_scene")


def initial_ball_states(model: mujoco.MjModel, balls: BallStates) -> np.ndarray:
    """Full physics states (N, nstate): the model's ``home`` keyframe with the balls set.

    The ball's orientation is the identity, so its angular velocity (local frame in qvel) is
    the world-frame spin.
    """
    qpos_idx, qvel_idx = scene.ball_state_indices(model)
    states = np.repeat(scene.home_state(model)[None, :], len(balls), axis=0)
    states[:, qpos_idx[:3]] = balls.position
    states[:, qpos_idx[3:]] = (1.0, 0.0, 0.0, 0.0)
    states[:, qvel_idx[:3]] = balls.velocity
    states[:, qvel_idx[3:]] = balls.spin
    return states


def predict_hitting_plane(balls: BallStates, *, nthread: int | None = None) -> Stimulus:
    """Predict where and when each ball crosses the hitting plane (ball-only simulation).

    The balls fly in ``ball_scene`` (same air and contacts as the full scene, no arm) for
    ``PREDICTION_HORIZON`` s; the crossing is the first step after the bounce where x passes
    ``HITTING_PLANE_X``, linearly interpolated between the two steps.

    Args:
        balls: the launched balls.
        nthread: rollout threads (default: one per core).

    Returns:
        The stimulus of every ball (``valid`` false where it does not bounce once on the
        robot's half before crossing, touches anything else first, or never crosses).
    """
    key = _fingerprint(balls.position, balls.velocity, balls.spin)
    if key in _STIMULUS_CACHE:
        return _STIMULUS_CACHE[key]
    stimulus = _simulate_hitting_plane(balls, nthread)
    _remember(balls, stimulus)
    return stimulus


def _remember(balls: BallStates, stimulus: Stimulus) -> None:
    for a in (stimulus.position, stimulus.velocity, stimulus.time, stimulus.valid):
        a.setflags(write=False)
    _STIMULUS_CACHE[_fingerprint(balls.position, balls.velocity, balls.spin)] = stimulus
    while len(_STIMULUS_CACHE) > 8:
        _STIMULUS_CACHE.pop(next(iter(_STIMULUS_CACHE)))


#: The last few predictions (``launch_balls`` predicts what callers then predict again).
_STIMULUS_CACHE: dict[str, Stimulus] = {}


#: Steps of the first ball-only segment and of each later one (see ``_ball_trajectories``).
PREDICTION_SEGMENTS = (384, 96)


def _crossings(x: np.ndarray, contact: np.ndarray) -> dict[str, np.ndarray]:
    """Where each trajectory crosses the hitting plane after its first contact, and whether ok.

    Args:
        x: (m, T + 1) ball x at the states 0 … T (NaN where not simulated).
        contact: (4, m, T) contacts with the own half, the opponent's half, the net and the
            floor in the step from state t (zero where not simulated).

    Returns:
        ``ok`` (first contact one bounce on the own half, a crossing after it and no second
        contact before it), ``k`` (the crossing is between states k and k + 1), ``has_cross``,
        ``touched``, ``first_own`` and ``second_at`` (the first contact after the bounce).
    """
    nstep = contact.shape[2]
    any_contact = contact.any(axis=0)
    rows = np.arange(x.shape[0])
    touched = any_contact.any(axis=1)
    first = np.where(touched, any_contact.argmax(axis=1), nstep)
    first_own = touched & contact[0][rows, np.minimum(first, nstep - 1)]
    # End of the first contact, then the first crossing after it.
    steps = np.arange(nstep)[None, :]
    after_first = steps > first[:, None]
    left = after_first & ~any_contact
    end = np.where(left.any(axis=1), left.argmax(axis=1), nstep)
    cross = (x[:, :-1] < HITTING_PLANE_X) & (x[:, 1:] >= HITTING_PLANE_X)
    cross &= steps >= end[:, None]
    has_cross = cross.any(axis=1)
    k = np.where(has_cross, cross.argmax(axis=1), 0)
    # No second contact before the crossing.
    second = any_contact & (steps >= end[:, None])
    second_at = np.where(second.any(axis=1), second.argmax(axis=1), nstep)
    ok = first_own & has_cross & (second_at > k)
    return {
        "ok": ok,
        "k": k,
        "has_cross": has_cross,
        "touched": touched,
        "first_own": first_own,
        "second_at": second_at,
    }


def _contacts(layout: SensorLayout, sensordata: np.ndarray) -> np.ndarray:
    """(4, m, T) bool: the ball touches the own half, the opponent's half, the net, the floor."""
    channels = ("ball_own", "ball_opponent", "ball_net", "ball_floor")
    return np.stack([layout.channel(sensordata, c) > 0 for c in channels], axis=0)


def _ball_trajectories(
    runner: rollout.Rollout,
    model: mujoco.MjModel,
    datas: list[mujoco.MjData],
    init: np.ndarray,
    nstep: int,
    layout: SensorLayout,
    x_index: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ball-only trajectories, simulated in segments; returns states, x and contacts.

    A ball stops being simulated once its prediction is decided (it crossed the plane after
    its bounce, or can no longer be valid); the rest of its rows stay NaN (states, x) and false
    (contacts), which ``_crossings`` reads as "no crossing, no contact", so the prediction is the
    one of the full horizon. A ball goes on from its last state whose step had no contact: there
    the constraint solver does not run, so the warm start does not matter and the continuation
    is bit for bit the uninterrupted rollout.

    Returns:
        ``traj`` (m, nstep + 1, nstate) (row 0: ``init``), ``x`` (m, nstep + 1) and
        ``contact`` (4, m, nstep) as ``_crossings`` takes them.
    """
    m, nstate = init.shape
    traj = np.full((m, nstep + 1, nstate), np.nan)
    traj[:, 0] = init
    x = np.full((m, nstep + 1), np.nan)
    x[:, 0] = init[:, x_index]
    contact = np.zeros((4, m, nstep), dtype=bool)
    active = np.arange(m)
    restart = np.zeros(m, dtype=int)  # state index each active ball goes on from
    frontier = np.zeros(m, dtype=int)  # states 0 … frontier are simulated
    first_len, seg_len = PREDICTION_SEGMENTS
    length = min(first_len, nstep)
    while active.size:
        r = restart[active]
        states, sensors = runner.rollout(model, datas, traj[active, r], nstep=length)
        for rv in np.unique(r):  # balls that go on from the same state index, as slices
            sel = np.flatnonzero(r == rv)
            ids, hi = active[sel], min(int(rv) + length, nstep)
            span = hi - int(rv)
            traj[ids, rv + 1 : hi + 1] = states[sel, :span]
            x[ids, rv + 1 : hi + 1] = states[sel, :span, x_index]
            contact[:, ids, rv:hi] = _contacts(layout, sensors[sel, :span])
        frontier[active] = np.minimum(r + length, nstep)
        front = frontier[active]
        info = _crossings(x[active], contact[:, active])
        decided = (
            info["has_cross"]
            | (info["touched"] & ~info["first_own"])
            | (info["second_at"] < front)
            | (front >= nstep)
        )
        active, front = active[~decided], front[~decided]
        if not active.size:
            break
        free = ~contact[:, active].any(axis=0)  # (a, nstep): the step from state t is free
        free &= np.arange(nstep)[None, :] < front[:, None]
        # the last simulated state whose step had no contact (0 if none)
        last = nstep - 1 - np.argmax(free[:, ::-1], axis=1)
        restart[active] = r = np.where(free.any(axis=1), last, 0)
        # every ball advances by at least a segment beyond its frontier
        length = int(min(np.max(front - r) + seg_len, nstep - np.min(r)))
    return traj, x, contact


def _simulate_hitting_plane(balls: BallStates, nthread: int | None) -> Stimulus:
    model = _ball_model()
    n = len(balls)
    nstep = round(PREDICTION_HORIZON / TIMESTEP)
    layout = SensorLayout.from_model(model)
    qpos_idx, qvel_idx = scene.ball_state_indices(model)
    # late: simulator imports launcher
    from tabletennis.simulator import capture_mujoco_warnings, default_threads

    if nthread is None:
        nthread = default_threads()
    position = np.full((n, 3), np.nan)
    velocity = np.full((n, 3), np.nan)
    time = np.full(n, np.nan)
    valid = np.zeros(n, dtype=bool)
    datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
    x_index = int(qpos_idx[0])
    # A ball that blows up makes MuJoCo warn (and reset it): caught here, not printed (its
    # episode is labelled INVALID by the simulator).
    with (
        capture_mujoco_warnings(),
        rollout.Rollout(nthread=nthread if nthread > 1 else 0) as runner,
    ):
        for start in range(0, n, _CHUNK):
            stop = min(start + _CHUNK, n)
            init = initial_ball_states(model, balls.subset(slice(start, stop)))
            # Row t of the trajectory is the state at time t * TIMESTEP (row 0: the launch).
            traj, x, contact = _ball_trajectories(
                runner, model, datas, init, nstep, layout, x_index
            )
            info = _crossings(x, contact)
            ok, k = info["ok"], info["k"]
            rows = np.arange(stop - start)
            x0, x1 = x[rows, k], x[rows, k + 1]
            frac = np.clip((HITTING_PLANE_X - x0) / np.where(x1 > x0, x1 - x0, 1.0), 0.0, 1.0)
            p0, p1 = traj[rows, k][:, qpos_idx[:3]], traj[rows, k + 1][:, qpos_idx[:3]]
            v0, v1 = traj[rows, k][:, qvel_idx[:3]], traj[rows, k + 1][:, qvel_idx[:3]]
            sl = slice(start, stop)
            with np.errstate(invalid="ignore"):
                position[sl] = np.where(ok[:, None], p0 + frac[:, None] * (p1 - p0), np.nan)
                velocity[sl] = np.where(ok[:, None], v0 + frac[:, None] * (v1 - v0), np.nan)
            time[sl] = np.where(ok, (k + frac) * TIMESTEP, np.nan)
            valid[sl] = ok
    return Stimulus(position, velocity, time, valid)
