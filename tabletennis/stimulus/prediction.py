"""Where and when each incoming ball crosses the hitting plane: the ball-only prediction.

The balls fly alone in ``ball_scene`` (the same air and contacts as the full scene, no arm), under
the physics profile in force, in segments of ``mujoco.rollout``; a ball stops being simulated once
its prediction is decided.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis.physics import scene
from tabletennis.physics.balls import FLIGHT_STRIDE, BallFlight, BallStates, initial_ball_states
from tabletennis.physics.constants import HITTING_PLANE_X, MAX_ARRIVAL_TIME, TIMESTEP
from tabletennis.physics.outcomes import SensorLayout
from tabletennis.physics.profiles import DEFAULT_PROFILE, get_profile
from tabletennis.physics.runtime import capture_mujoco_warnings, default_threads
from tabletennis.stimulus.types import Stimulus

#: Length of the ball-only prediction (s): long enough for every accepted arrival.
PREDICTION_HORIZON = MAX_ARRIVAL_TIME + 0.05
_CHUNK = 1024  # balls per ball-only rollout (bounds memory: ~15 MB per 100 balls)
#: Steps of the first ball-only segment and of each later one (see ``_ball_trajectories``).
PREDICTION_SEGMENTS = (384, 96)


@functools.cache
def _ball_model(physics: str) -> mujoco.MjModel:
    """The ball-only scene under a profile, compiled once per profile (rollouts only read it)."""
    return scene.load_ball_rollout_model(physics)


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


def _flight(traj: np.ndarray, contact: np.ndarray, qpos_idx, qvel_idx) -> BallFlight:
    """The kept part of a chunk's ball-only trajectories (see ``BallFlight``)."""
    cols = np.concatenate([qpos_idx, qvel_idx])
    rows = np.arange(0, contact.shape[2], FLIGHT_STRIDE)
    states = traj[:, rows][:, :, cols]
    touching = contact.any(axis=0)  # (m, nstep)
    free = ~touching[:, rows] & np.isfinite(states).all(axis=2)
    return BallFlight(states, free, np.ascontiguousarray(contact.transpose(1, 0, 2)))


def predict_hitting_plane(
    balls: BallStates,
    *,
    physics: str = DEFAULT_PROFILE,
    nthread: int | None = None,
    keep_flight: bool = True,
) -> Stimulus:
    """Predict where and when each ball crosses the hitting plane (ball-only simulation).

    The balls fly in ``ball_scene`` (same air and contacts as the full scene, no arm) for
    ``PREDICTION_HORIZON`` s; the crossing is the first step after the bounce where x passes
    ``HITTING_PLANE_X``, linearly interpolated between the two steps.

    Args:
        balls: the launched balls.
        physics: the physics profile (``tabletennis.physics.profiles.PROFILES``).
        nthread: rollout threads (default: one per core).
        keep_flight: keep the simulated flight (``Stimulus.flight``) for the simulator, which
            then starts each episode's full-scene rollout where the stroke starts.

    Returns:
        The stimulus of every ball (``valid`` false where it does not bounce once on the
        robot's half before crossing, touches anything else first, or never crosses).
    """
    model = _ball_model(get_profile(physics).name)
    n = len(balls)
    nstep = round(PREDICTION_HORIZON / TIMESTEP)
    layout = SensorLayout.from_model(model)
    qpos_idx, qvel_idx = scene.ball_state_indices(model)
    if nthread is None:
        nthread = default_threads()
    position = np.full((n, 3), np.nan)
    velocity = np.full((n, 3), np.nan)
    time = np.full(n, np.nan)
    valid = np.zeros(n, dtype=bool)
    flights: list[BallFlight] = []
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
            if keep_flight:
                flights.append(_flight(traj, contact, qpos_idx, qvel_idx))
    flight = BallFlight.concatenate(flights) if keep_flight and flights else None
    return Stimulus(position, velocity, time, valid, flight)
