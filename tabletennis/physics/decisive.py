"""The decisive simulation of a chunk of episodes: only the steps that decide their outcomes.

``BatchSimulator.run_decisive`` hands each chunk of episodes to ``decide_chunk``. An episode runs
in the full scene from the stroke's start (the ball's state there from the prediction's kept
ball-only flight) until the arm can no longer touch the ball or the table; then the ball flies
on alone in the ball-only scene, checked against the planned robot wherever it is within the
arm's reach (should it come near, the episode goes back to the full scene from where it left
it), until its label is final (``outcomes.ball_decided``).

The rollouts run in segments (``DECISIVE_SEGMENTS``) over the episodes in the same phase; an
episode goes on from its last state whose step had no contact, so the result does not depend
on which episodes share a segment. The per-episode state of a chunk lives in ``_Episodes``,
updated in place segment by segment; what stays fixed in a chunk lives in ``_Setting``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis.physics import scene
from tabletennis.physics.arm import (
    HOME_QPOS,
    arm_base_position,
    arm_reach,
    blade_centre,
    robot_gap,
)
from tabletennis.physics.balls import FLIGHT_STRIDE, BallFlight, BallStates, initial_ball_states
from tabletennis.physics.constants import BALL_RADIUS, TIMESTEP
from tabletennis.physics.outcomes import (
    BallContacts,
    EpisodeOutcomes,
    SensorLayout,
    ball_decided,
    label_outcomes,
)

#: Steps of each later segment of a decisive run in the full scene and in the ball scene
#: (``run_decisive``; the first full-scene segment reaches the chunk's earliest clear arm, the
#: first ball-scene one is ``4 *`` its later ones).
DECISIVE_SEGMENTS = (32, 64)
#: The ball flies alone only while its surface stays this far (m) from the planned robot (the
#: covering spheres and capsules of ``arm.robot_gap``): 6x the servos' largest tracking error
#: measured at the blade (3 mm; the links nearer the base move less) plus the blade's motion in
#: a step.
ROBOT_MARGIN = 0.02

#: The ball's contact channels of the full and ball-only scenes, by row of ``_Episodes.contact``.
_BALL_CHANNELS = ("ball_own", "ball_opponent", "ball_net", "ball_floor")
#: The rows of ``_Episodes.contact`` that are contacts (the last, face, qualifies the blade's).
_CONTACT_ROWS = slice(0, 6)
#: Phases of an episode: in the full scene, the ball flying alone, finished.
_FULL, _ALONE, _DONE = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class StrokeWindow:
    """Where the full scene is needed in each episode of a decisive run (steps after launch).

    Attributes:
        start: (N,) the step from which the full scene runs: the arm holds home at rest before
            it (its controls there are the home targets).
        arm_clear: (N,) the step from which the arm cannot touch the table, the net or the
            floor any more (``tabletennis.primitives.strokes.clear_from_step``); never before
            the planned hit.
        skip: (N,) bool, episodes not to simulate at all (flagged ``INVALID`` anyway).
        joints: ``joints(episodes, steps)``: the planned joint angles (a, L, 7) of the
            episodes (indices into the N) at ``steps`` (a, L), from ``arm_clear`` on.
    """

    start: np.ndarray
    arm_clear: np.ndarray
    skip: np.ndarray
    joints: Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True)
class RolloutScene:
    """A compiled scene to roll out: its model, one ``MjData`` per thread, its sensors."""

    model: mujoco.MjModel
    datas: list[mujoco.MjData]
    layout: SensorLayout


@dataclasses.dataclass(frozen=True)
class DecisiveChunk:
    """The m episodes of one chunk of a decisive run.

    Attributes:
        balls: the m balls at launch.
        ctrl: (m, T, nu) actuator targets at every step; T is the horizon.
        start: (m,) the step from which the full scene runs (``StrokeWindow.start``).
        arm_clear: (m,) the step from which the arm is clear (``StrokeWindow.arm_clear``).
        joints: the planned joint angles, as ``StrokeWindow.joints`` for these m episodes.
        flight: the balls' predicted ball-only flight, if kept.
        flags: (m,) bool, episodes not simulated and labelled ``INVALID``.
    """

    balls: BallStates
    ctrl: np.ndarray
    start: np.ndarray
    arm_clear: np.ndarray
    joints: Callable[[np.ndarray, np.ndarray], np.ndarray]
    flight: BallFlight | None
    flags: np.ndarray


@dataclasses.dataclass(frozen=True)
class PlannedRobot:
    """The planned robot that a ball flying alone must keep clear of.

    Attributes:
        joints: ``joints(episodes, steps)``: the planned joint angles (a, L, 7).
        base: (3,) the arm's base position.
        reach: the farthest (m) from ``base`` that the ball's centre can come near the robot.
        near: the closest (m) that the ball's centre may come to the robot (``arm.robot_gap``)
            while it flies alone.
    """

    joints: Callable[[np.ndarray, np.ndarray], np.ndarray]
    base: np.ndarray
    reach: float
    near: float


@dataclasses.dataclass(frozen=True)
class _Setting:
    """What stays fixed in one chunk's decisive run."""

    runner: rollout.Rollout
    full: RolloutScene
    ball: RolloutScene
    chunk: DecisiveChunk
    robot: PlannedRobot
    qpos: np.ndarray  # the ball's qpos columns in a full state (after the time)
    qvel: np.ndarray  # the ball's qvel columns in a full state
    ball_columns: np.ndarray  # time, qpos, qvel of the ball: the ball scene's state

    @property
    def horizon(self) -> int:
        """T, the steps of every episode."""
        return self.chunk.ctrl.shape[1]


@dataclasses.dataclass
class _Episodes:
    """The per-episode state of one chunk's decisive run (m episodes, T steps).

    Attributes:
        contact: (7, m, T) bool: ball-paddle, own half, opponent's half, net, floor, robot
            (but the blade) contacts, and the blade contact's normal is the face's.
        arm: (m, T) bool, the arm or paddle touches the table or the net.
        position: (m, T, 3) the ball's position.
        distance: (m, T) the ball-blade distance (inf where not simulated in the full scene).
        bad: (m,) bool, the simulation went unstable.
        phase: (m,) ``_FULL``, ``_ALONE`` or ``_DONE``.
        restart: (m,) the step each episode goes on from.
        frontier: (m,) the first step not yet simulated.
        full_state: (m, nstate) the full-scene state at ``restart``.
        ball_state: (m, 1 + 7 + 6) the ball-scene state at ``restart``.
        left: (m,) the step where each ball's flight alone left the full scene.
        left_state: (m, nstate) the full-scene state there.
        hold: (m,) no flying alone before this step.
    """

    contact: np.ndarray
    arm: np.ndarray
    position: np.ndarray
    distance: np.ndarray
    bad: np.ndarray
    phase: np.ndarray
    restart: np.ndarray
    frontier: np.ndarray
    full_state: np.ndarray
    ball_state: np.ndarray
    left: np.ndarray
    left_state: np.ndarray
    hold: np.ndarray


def decide_chunk(
    runner: rollout.Rollout, full: RolloutScene, ball: RolloutScene, chunk: DecisiveChunk
) -> tuple[EpisodeOutcomes, np.ndarray]:
    """Run one chunk of a decisive run (the module docstring: how).

    Args:
        runner: the rollout thread pool.
        full: the full scene (arm, table, ball).
        ball: the ball-only scene under the same physics profile.
        chunk: the episodes.

    Returns:
        The outcomes of the chunk's episodes and the physics steps simulated (2,): in the full
        scene and in the ball scene.
    """
    qpos, qvel = scene.ball_state_indices(full.model)
    near = BALL_RADIUS + ROBOT_MARGIN  # a ball closer than this to the robot: full scene
    robot = PlannedRobot(chunk.joints, arm_base_position(), arm_reach() + near, near)
    columns = np.concatenate([[0], qpos, qvel])
    setting = _Setting(runner, full, ball, chunk, robot, qpos, qvel, columns)
    ep = _episodes_at_start(setting)
    segment = dict(enumerate(DECISIVE_SEGMENTS))
    # no episode can leave the full scene before its arm is clear: run to the earliest
    todo = ep.phase == _FULL
    first = int(np.min(chunk.arm_clear[todo] - ep.restart[todo])) if todo.any() else 0
    grow = {_FULL: max(first, segment[_FULL]), _ALONE: 4 * segment[_ALONE]}
    used = np.zeros(2, dtype=np.int64)
    while (ep.phase < _DONE).any():
        for ph in (_FULL, _ALONE):
            ids = np.flatnonzero(ep.phase == ph)
            if not ids.size:
                continue
            r = ep.restart[ids]
            length = int(min(np.max(ep.frontier[ids] - r) + grow[ph], np.max(setting.horizon - r)))
            grow[ph] = segment[ph]
            _segment(setting, ep, ph, ids, length)
            used[ph] += ids.size * length
        active, collided = _settle(setting, ep)
        _fly_alone(setting, ep, active, collided)
    c = ep.contact
    contacts = BallContacts(*(c[k] for k in range(5)), robot=c[5], face=c[6])
    outcomes = label_outcomes(
        contacts, ep.arm, ep.position, ep.distance, invalid=ep.bad | chunk.flags
    )
    return outcomes, used


def _episodes_at_start(setting: _Setting) -> _Episodes:
    """The chunk's episodes before their first segment: each at its start (``_flight_start``)."""
    m, horizon = setting.chunk.ctrl.shape[:2]
    # paddle, own, opponent, net, floor, robot (but the blade), face (the blade's normal)
    contact = np.zeros((7, m, horizon), dtype=bool)
    begin, full_state = _flight_start(setting, contact)
    return _Episodes(
        contact=contact,
        arm=np.zeros((m, horizon), dtype=bool),
        position=np.zeros((m, horizon, 3)),
        distance=np.full((m, horizon), np.inf),
        bad=np.zeros(m, dtype=bool),
        phase=np.where(setting.chunk.flags, _DONE, _FULL),
        restart=begin.copy(),
        frontier=begin.copy(),
        full_state=full_state,
        ball_state=np.zeros((m, len(setting.ball_columns))),
        left=np.zeros(m, dtype=np.int64),
        left_state=np.zeros_like(full_state),
        hold=np.zeros(m, dtype=np.int64),
    )


def _flight_start(setting: _Setting, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each episode's first step in the full scene and its full state there.

    The start is the last contact-free kept state of the ball's flight at or before the
    stroke's start, and before the ball may have come near the robot at home; at launch
    without a kept flight. The flight's contacts before it are written into ``contact``.
    """
    chunk = setting.chunk
    m, horizon = chunk.ctrl.shape[:2]
    near = setting.robot.near
    begin = np.zeros(m, dtype=np.int64)
    full_state = initial_ball_states(setting.full.model, chunk.balls)
    flight = chunk.flight
    if flight is None:
        return begin, full_state
    kept = flight.states.shape[1]
    limit = np.clip(np.asarray(chunk.start, dtype=np.int64), 0, horizon - 1) // FLIGHT_STRIDE
    # no kept state from where the ball may have come near the robot at home (it moves less
    # than speed x stride between two of them)
    home = np.broadcast_to(HOME_QPOS, flight.states.shape[:2] + (7,))
    with np.errstate(invalid="ignore"):
        speed = np.linalg.norm(flight.states[..., 7:10], axis=2)
        clear = robot_gap(flight.states[..., :3], home) > (near + speed * FLIGHT_STRIDE * TIMESTEP)
    steps_k = np.arange(kept)[None, :]
    first_near = np.where(~clear.all(axis=1), np.argmax(~clear, axis=1), kept)
    limit = np.minimum(limit, first_near - 1)
    usable = flight.free & (steps_k <= limit[:, None])
    has = usable.any(axis=1)
    j = np.where(has, kept - 1 - np.argmax(usable[:, ::-1], axis=1), 0)
    begin = np.where(has, j * FLIGHT_STRIDE, 0)
    rows = np.flatnonzero(has)
    full_state[rows, 0] = begin[rows] * TIMESTEP
    columns = np.concatenate([setting.qpos, setting.qvel])
    full_state[rows[:, None], columns[None, :]] = flight.states[rows, j[rows]]
    before = np.arange(min(horizon, flight.contacts.shape[2]))[None, :] < begin[:, None]
    span = before.shape[1]
    contact[1:5, :, :span] = flight.contacts[:, :, :span].transpose(1, 0, 2) & before
    return begin, full_state


def _segment(setting: _Setting, ep: _Episodes, ph: int, ids: np.ndarray, length: int) -> None:
    """Simulate ``length`` steps of the episodes ``ids`` in phase ``ph`` from their restarts.

    Records their sensors, moves each restart to its last contact-free state of the segment
    and, for balls flying alone, sends those that came near the robot back to the full scene.
    """
    r = ep.restart[ids]
    if ph == _FULL:
        model = setting.full.model
        cols = np.minimum(r[:, None] + np.arange(length)[None, :], setting.horizon - 1)
        states, sensors = setting.runner.rollout(
            model, setting.full.datas, ep.full_state[ids], setting.chunk.ctrl[ids[:, None], cols],
            initial_warmstart=np.zeros((ids.size, model.nv)),
        )  # fmt: skip
    else:
        model = setting.ball.model
        states, sensors = setting.runner.rollout(
            model, setting.ball.datas, ep.ball_state[ids], nstep=length,
            initial_warmstart=np.zeros((ids.size, model.nv)),
        )  # fmt: skip
    _record(setting, ep, ph, ids, r, sensors)
    ep.frontier[ids] = np.minimum(r + length, setting.horizon)
    # where each goes on from: its last state whose step had no contact (the columns of this
    # segment only: the rest cannot change the answer)
    lo, hi = int(r.min()), int(ep.frontier[ids].max())
    busy = ep.contact[_CONTACT_ROWS, ids, lo:hi].any(axis=0) | ep.arm[ids, lo:hi]
    nxt = _last_free(busy, r - lo, ep.frontier[ids] - lo) + lo
    at = nxt - r - 1  # row of that state in ``states`` (-1: the initial state)
    got = at >= 0
    kept = ep.full_state if ph == _FULL else ep.ball_state
    kept[ids[got]] = states[np.flatnonzero(got), at[got]]
    ep.restart[ids] = nxt
    if ph == _ALONE:
        _check_flights(ep, ids, r, setting.robot, setting.horizon)


def _record(
    setting: _Setting,
    ep: _Episodes,
    ph: int,
    ids: np.ndarray,
    r: np.ndarray,
    sensors: np.ndarray,
) -> None:
    """Write a segment's sensors (a, L, nsensordata) from steps ``r`` (a,) into ``ep``."""
    layout = setting.full.layout
    lay = layout if ph == _FULL else setting.ball.layout
    rr = r[:, None] + np.arange(sensors.shape[1])[None, :]
    keep = rr < setting.horizon
    ii = np.broadcast_to(ids[:, None], rr.shape)[keep]
    jj = rr[keep]
    vals = sensors[keep]
    for c, name in enumerate(_BALL_CHANNELS, start=1):
        ep.contact[c, ii, jj] = lay.channel(vals, name) > 0
    ep.position[ii, jj] = vals[:, lay.ball_position]
    if ph == _FULL:
        ep.contact[0, ii, jj] = lay.channel(vals, "ball_paddle") > 0
        ep.contact[5, ii, jj], ep.contact[6, ii, jj] = lay.robot_contacts(vals)
        ep.arm[ii, jj] = (lay.channel(vals, "arm_table") > 0) | (lay.channel(vals, "arm_net") > 0)
        ep.distance[ii, jj] = np.nan_to_num(vals[:, layout.paddle_distance], nan=np.inf)
    clock = sensors[..., lay.clock]
    expected = rr * TIMESTEP
    wrong = (np.abs(clock - expected) > 0.5 * TIMESTEP) & keep
    wrong |= ~np.isfinite(sensors).all(axis=2) & keep
    ep.bad[ids] |= wrong.any(axis=1)


def _settle(setting: _Setting, ep: _Episodes) -> tuple[np.ndarray, np.ndarray]:
    """Finish the episodes whose label is final; returns the active ones and their collisions.

    Returns:
        ``(active, collided)``: the episodes active before (indices), and whether each
        one's arm collided.
    """
    active = np.flatnonzero(ep.phase < _DONE)
    f = ep.frontier[active]
    seen = slice(0, int(f.max()))  # the columns simulated so far (the rest are False)
    c = ep.contact
    contacts = BallContacts(
        *(c[k, active, seen] for k in range(5)), robot=c[5, active, seen], face=c[6, active, seen]
    )
    decided, _, by_touch = ball_decided(contacts, f)
    collided = ep.arm[active, seen].any(axis=1)
    alone = ep.phase[active] == _ALONE
    arm_done = collided | (f >= setting.chunk.arm_clear[active]) | alone
    # a ball that touched the robot goes on until it flies alone (its blade distance)
    decided &= ~by_touch | alone
    finished = ep.bad[active] | (f >= setting.horizon) | (decided & arm_done)
    ep.phase[active[finished]] = _DONE
    return active, collided


def _fly_alone(setting: _Setting, ep: _Episodes, active: np.ndarray, collided: np.ndarray) -> None:
    """Let the ball fly alone in the full-scene episodes whose arm is done and ball is clear.

    Clear: more than ``near`` from the planned robot now, moving away from it (the gap grows)
    and from the blade (whose distance the ball-only scene does not measure).
    """
    cand = active[ep.phase[active] == _FULL]
    r = ep.restart[cand]
    arm_done = collided[np.searchsorted(active, cand)] | (r >= setting.chunk.arm_clear[cand])
    cand = cand[arm_done & (r >= ep.hold[cand])]
    if not cand.size:
        return
    r = ep.restart[cand]
    s = ep.full_state[cand]
    p, v = s[:, setting.qpos[:3]], s[:, setting.qvel[:3]]
    q = setting.robot.joints(cand, np.stack([r, r + 1], axis=1))
    gap = robot_gap(np.stack([p, p + v * TIMESTEP], axis=1), q)
    centres, _ = blade_centre(q)
    off = p - centres[:, 0]
    opening = np.einsum("ij,ij->i", off, v - (centres[:, 1] - centres[:, 0]) / TIMESTEP)
    go = cand[(gap[:, 0] > setting.robot.near) & (gap[:, 1] > gap[:, 0]) & (opening > 0)]
    ep.left[go] = ep.restart[go]
    ep.left_state[go] = ep.full_state[go]
    ep.ball_state[go] = ep.full_state[go][:, setting.ball_columns]
    ep.phase[go] = _ALONE
    ep.frontier[go] = ep.restart[go]


def _check_flights(
    ep: _Episodes, ids: np.ndarray, seg: np.ndarray, robot: PlannedRobot, horizon: int
) -> None:
    """Send ball-alone episodes back to the full scene if the ball came near the robot.

    Rows ``seg`` … frontier of the episodes ``ids`` (the last segment) are checked against the
    planned robot (``arm.robot_gap`` at ``robot.joints(episodes, steps)``) within its reach; an
    episode sent back goes on from the state where it left the full scene (its later rows
    cleared) and may not fly alone again before it has passed the close row.
    """
    lo, hi = seg, ep.frontier[ids]
    span = int(np.max(hi - lo)) if ids.size else 0
    if span <= 0:
        return
    steps = lo[:, None] + np.arange(span)[None, :]
    inside = steps < hi[:, None]
    at = np.minimum(steps, horizon - 1)
    p = ep.position[ids[:, None], at]  # (a, span, 3)
    inside &= np.linalg.norm(p - robot.base, axis=2) <= robot.reach
    rows = np.flatnonzero(inside.any(axis=1))
    if not rows.size:
        return
    close = (robot_gap(p[rows], robot.joints(ids[rows], at[rows])) <= robot.near) & inside[rows]
    hit = close.any(axis=1)
    for k in np.flatnonzero(hit):
        i = ids[rows[k]]
        first = int(at[rows[k], np.argmax(close[k])])
        left = ep.left[i]
        ep.phase[i], ep.restart[i], ep.frontier[i] = _FULL, left, left
        ep.full_state[i] = ep.left_state[i]
        ep.hold[i] = first + 1
        ep.contact[:, i, left:] = False
        ep.arm[i, left:] = False
        ep.distance[i, left:] = np.inf
        ep.position[i, left:] = 0.0


def _last_free(busy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per row, the last index in [lo, hi) where ``busy`` (a, T) is False (lo if none)."""
    t = busy.shape[1]
    steps = np.arange(t)[None, :]
    free = ~busy & (steps >= lo[:, None]) & (steps < hi[:, None])
    last = t - 1 - np.argmax(free[:, ::-1], axis=1)
    return np.where(free.any(axis=1), last, lo)
