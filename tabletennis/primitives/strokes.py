"""Stimulus + chosen primitive → a stroke plan → arm controls for every physics step.

A primitive is triggered by the stimulus (the ball's predicted crossing of the hitting plane):
it starts ``hitting_time`` before the predicted arrival (or at launch with a compressed
duration when the ball arrives sooner), so that its hit meets the ball. With generalisation the
primitive's hitting configuration is adapted to the predicted ball: its hitting point is moved
towards the ball's predicted position, but at most ``GENERALIZATION_RADIUS`` away from the
primitive's own (a local expert), the mirror law is re-solved for the predicted incoming
velocity and inverse kinematics, started from the primitive's ``q_hit``, gives the new ``q_hit``
and ``qd_hit``. The controls are position targets with velocity and inertia feed-forward
(``u = q + (kv qd + M(q_hit) qdd) / kp``) so that the position servos track the DMP, built for
whole batches with numpy (no per-step Python loop).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tabletennis.physics.arm import (
    HOME_QPOS,
    JOINT_LIMITS,
    N_JOINTS,
    VELOCITY_LIMITS,
    arm_model,
    clearance,
)
from tabletennis.physics.balls import FLIGHT_STRIDE, world_spin
from tabletennis.physics.constants import EPISODE_HORIZON, HITTING_PLANE_X, TIMESTEP
from tabletennis.physics.flight import AimingModel
from tabletennis.physics.paddle_contact import aiming_model
from tabletennis.primitives.aiming import aim_return, default_target
from tabletennis.primitives.dmp import StrikingDMP, derivative, polyval
from tabletennis.primitives.kinematics import joint_velocity, mass_matrices, refine_ik
from tabletennis.primitives.library import CONTACT_OFFSET, JOINT_MARGIN, PrimitiveLibrary
from tabletennis.stimulus.types import Stimulus

#: Half-widths (m) in y and z of the box around a primitive's hitting point within which
#: generalisation moves its hitting point: the library grid spacing is 0.2 m by 0.1-0.14 m, so
#: neighbouring boxes overlap and a ball is within reach of several primitives (on rally balls,
#: 9.0 of the 10 nearest return it, against 7.3 with the boxes (0.16, 0.10) of a tiling).
GENERALIZATION_RADIUS = (0.26, 0.16)
#: Iterations of the inverse kinematics that adapts a primitive's hitting configuration.
REFINE_ITERATIONS = 25
#: Episode length (s) after launch.
DEFAULT_HORIZON = EPISODE_HORIZON
#: Flight times (s) of the return added to the library's own, tried in order while a
#: generalised stroke breaks a joint or speed limit: a slower, higher return needs a slower hit.
RETURN_FLIGHT_OFFSETS = (0.0, 0.1, 0.2)
#: Movement durations (s) up to the hit, tried from the primitive's own upwards while its stroke
#: breaks a limit (a longer approach is slower); never longer than the ball's arrival.
STROKE_DURATIONS = (0.45, 0.5, 0.6, 0.7, 0.8)
#: Earliest x (m) at which a stroke may meet a ball that crosses the hitting plane outside the
#: primitive's reach: 8 cm behind the table's end (1.37 m), clear of its edge.
EARLIEST_HIT_X = 1.45
_CHUNK = 128  # episodes per block when building controls (bounds the memory of temporaries)


@dataclasses.dataclass(frozen=True)
class StrokePlan:
    """The strokes of a batch of episodes, before they become controls.

    Attributes:
        q_hit: Hitting configurations (N, 7).
        qd_hit: Joint velocities at the hit (N, 7).
        start_time: When each movement starts (N,), seconds after launch.
        duration: Movement duration up to the hit (N,).
        return_time: Follow-through and return durations (N,).
        feasible: (N,) whether the stroke respects joint and velocity limits (and the stimulus
            was valid); infeasible episodes hold the home posture.
        target: (N, 3) where each stroke aims the return to land.
    """

    q_hit: np.ndarray
    qd_hit: np.ndarray
    start_time: np.ndarray
    duration: np.ndarray
    return_time: np.ndarray
    feasible: np.ndarray
    target: np.ndarray

    def subset(self, idx: np.ndarray | slice) -> StrokePlan:
        """The plan of the episodes ``idx``."""
        return StrokePlan(*(getattr(self, f.name)[idx] for f in dataclasses.fields(self)))


def _servo_gains() -> tuple[np.ndarray, np.ndarray]:
    model = arm_model()
    kp = model.actuator_gainprm[:N_JOINTS, 0].copy()
    kv = -model.actuator_biasprm[:N_JOINTS, 2].copy()
    return kp, kv


def generalize_strokes(
    library: PrimitiveLibrary,
    indices: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    *,
    radius: tuple[float, float] = GENERALIZATION_RADIUS,
    aiming: AimingModel | None = None,
    flight_time: float | np.ndarray | None = None,
    spin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adapt primitives to predicted balls: new ``q_hit``, ``qd_hit`` and IK success (N,).

    The hitting point moves to the predicted ball position clipped to the box of half-widths
    ``radius`` (y, z) around the primitive's own hitting point; the mirror law is re-solved
    there for the predicted incoming velocity (with ``aiming``, default ``aiming_model()``: the
    measured contact under the default profile; the physics profile's aiming
    model, and the balls' ``spin`` where the model knows the contact) and a return of
    ``flight_time`` s (per ball or one for all; default: the library's); IK starts from the
    primitive's ``q_hit`` (at most ``REFINE_ITERATIONS`` iterations).
    """
    indices = np.asarray(indices, dtype=int)
    point = _generalized_point(library, indices, position, radius)
    if flight_time is None:
        flight_time = library_flight_time(library)
    if aiming is None:
        aiming = aiming_model()
    aim = aim_return(point, velocity, default_target(point), flight_time, model=aiming, spin=spin)
    backhand = np.array([library[i].stroke == "backhand" for i in indices])
    face = np.where(backhand[:, None], -aim.normal, aim.normal)
    centre = point - CONTACT_OFFSET * aim.normal
    q_prim = library.stacked("q_hit")[indices]
    q_new = np.empty_like(q_prim)
    qd_new = np.empty_like(q_prim)
    ok = np.empty(len(indices), dtype=bool)
    for k in range(len(indices)):  # per episode (small IK problems), not per time step
        q, pe, ne = refine_ik(centre[k], face[k], q_prim[k], iterations=REFINE_ITERATIONS)
        q_new[k] = q
        ok[k] = pe < 3e-3 and ne < 0.03
        qd_new[k] = joint_velocity(q, aim.paddle_velocity[k])
    return q_new, qd_new, ok


def _generalized_point(
    library: PrimitiveLibrary,
    indices: np.ndarray,
    position: np.ndarray,
    radius: tuple[float, float] = GENERALIZATION_RADIUS,
) -> np.ndarray:
    """Hitting points (N, 3): the balls' positions clipped to each primitive's box in (y, z)."""
    hp = library.hitting_points[indices]
    delta = np.asarray(position, dtype=float) - hp  # x: where the ball is met (hitting_states)
    delta[:, 1] = np.clip(delta[:, 1], -radius[0], radius[0])
    delta[:, 2] = np.clip(delta[:, 2], -radius[1], radius[1])
    return hp + delta


def hitting_states(
    library: PrimitiveLibrary,
    indices: np.ndarray,
    stimulus: Stimulus,
    radius: tuple[float, float] = GENERALIZATION_RADIUS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where, how and when each stroke meets its ball: positions, velocities, spins, times.

    The hitting-plane crossing, unless it lies outside the box of half-widths ``radius`` (y, z)
    around the primitive's hitting point: then the ball's predicted state closest to that box
    (``stimulus.flight``, every ``FLIGHT_STRIDE`` steps) between its bounce and the crossing,
    no nearer the table than ``EARLIEST_HIT_X`` — a low or wide ball is met earlier, where it is
    higher and nearer the middle. The spin (world frame) is that of the last predicted state
    before the meeting. Without a kept flight: the crossing, and no spin.
    """
    position = np.array(stimulus.position, dtype=float)
    velocity = np.array(stimulus.velocity, dtype=float)
    time = np.array(stimulus.time, dtype=float)
    spin = np.zeros_like(position)
    flight = stimulus.flight
    if flight is None or not len(time):
        return position, velocity, spin, time
    valid = np.asarray(stimulus.valid, dtype=bool)
    every = FLIGHT_STRIDE * TIMESTEP
    last = np.clip(np.floor(np.nan_to_num(time) / every + 1e-9).astype(int), 0,
                   flight.states.shape[1] - 1)  # fmt: skip
    spin[valid] = _world_spin(flight.states[np.flatnonzero(valid), last[valid]])
    centre = library.hitting_points[np.asarray(indices, dtype=int)][:, 1:]
    half = np.asarray(radius, dtype=float)

    def outside(yz: np.ndarray, centre: np.ndarray) -> np.ndarray:  # distance (m) from the box
        excess = np.maximum(np.abs(yz - centre) - half, 0.0)
        return np.sqrt(np.sum(excess**2, axis=-1))

    with np.errstate(invalid="ignore"):
        miss = np.asarray(stimulus.valid, dtype=bool) & (outside(position[:, 1:], centre) > 0.0)
    rows = np.flatnonzero(miss)
    if not rows.size:
        return position, velocity, spin, time
    states = flight.states[rows]  # (r, J, 13): qpos (7), qvel (6)
    steps = np.arange(states.shape[1]) * FLIGHT_STRIDE
    own = flight.contacts[rows, 0]  # (r, S) contacts with the robot's half
    bounce_end = own.shape[1] - 1 - np.argmax(own[:, ::-1], axis=1)  # the last such step
    with np.errstate(invalid="ignore"):
        usable = (
            (steps[None, :] > bounce_end[:, None])
            & (steps[None, :] * TIMESTEP < time[rows, None])
            & (states[..., 0] >= EARLIEST_HIT_X)
            & (states[..., 0] <= HITTING_PLANE_X)
            & flight.free[rows]
        )
    with np.errstate(invalid="ignore"):
        distance = np.where(usable, outside(states[..., 1:3], centre[rows, None]), np.inf)
    best = np.argmin(distance, axis=1)
    better = distance[np.arange(rows.size), best] < outside(position[rows, 1:], centre[rows]) - 1e-3
    chosen, j = rows[better], best[better]
    position[chosen] = states[better, j, :3]
    velocity[chosen] = states[better, j, 7:10]
    spin[chosen] = _world_spin(states[better, j])
    time[chosen] = steps[j] * TIMESTEP
    return position, velocity, spin, time


def _world_spin(states: np.ndarray) -> np.ndarray:
    """World-frame spins (N, 3) of kept ball states (N, 13: ``qpos`` then ``qvel``)."""
    return world_spin(states[:, 3:7], states[:, 10:13])


def plan_strokes(
    library: PrimitiveLibrary,
    indices: np.ndarray,
    stimulus: Stimulus,
    *,
    generalize: bool = True,
    aiming: AimingModel | None = None,
) -> StrokePlan:
    """Choose hitting configurations and timing for each episode (see the module docstring)."""
    indices = np.asarray(indices, dtype=int)
    n = len(indices)
    if stimulus.position.shape[0] != n:
        raise ValueError(f"{n} primitive indices for {stimulus.position.shape[0]} stimuli")
    if n and (indices.min() < 0 or indices.max() >= len(library)):
        raise ValueError(f"primitive index out of range for a library of {len(library)}")
    valid = np.asarray(stimulus.valid, dtype=bool).copy()
    nominal = library.stacked("hitting_time")[indices]
    if generalize:
        position, velocity, spin, meet = hitting_states(library, indices, stimulus)
    else:
        position, velocity, meet = stimulus.position, stimulus.velocity, stimulus.time
    arrival = np.where(valid, np.asarray(meet, dtype=float), nominal + 1.0)
    ret = library.stacked("return_time")[indices]
    q_hit = library.stacked("q_hit")[indices].copy()
    qd_hit = library.stacked("qd_hit")[indices].copy()
    duration = _duration(nominal, arrival)
    if not generalize:
        feasible = valid & _feasible(q_hit, qd_hit, duration, ret)
        target = library.stacked("target")[indices]
        return StrokePlan(q_hit, qd_hit, arrival - duration, duration, ret, feasible, target)
    # the first (flight time, duration) that keeps the generalised stroke within the limits;
    # the strokes the library's own flight time leaves infeasible are generalised for every
    # longer one at once (one batch: a ball's generalisation does not depend on its batch)
    feasible = np.zeros(n, dtype=bool)
    base = library_flight_time(library)
    for offsets in (RETURN_FLIGHT_OFFSETS[:1], RETURN_FLIGHT_OFFSETS[1:]):
        rows = np.flatnonzero(valid & ~feasible)
        if not rows.size:
            break
        tried = np.tile(rows, len(offsets))
        q_all, qd_all, ok_all = generalize_strokes(
            library, indices[tried], position[tried], velocity[tried], aiming=aiming,
            flight_time=np.repeat(base + np.asarray(offsets), rows.size), spin=spin[tried],
        )  # fmt: skip
        for j, offset in enumerate(offsets):
            part = slice(j * rows.size, (j + 1) * rows.size)
            q, qd, ok = q_all[part], qd_all[part], ok_all[part] & ~feasible[rows]
            if offset == 0.0:  # an infeasible stroke keeps its first generalisation
                q_hit[rows], qd_hit[rows] = q, qd
            for longest in STROKE_DURATIONS:
                todo = np.flatnonzero(ok)
                if not todo.size:
                    break
                dur = _duration(np.maximum(nominal[rows[todo]], longest), arrival[rows[todo]])
                good = _feasible(q[todo], qd[todo], dur, ret[rows[todo]])
                done = rows[todo[good]]
                q_hit[done], qd_hit[done] = q[todo[good]], qd[todo[good]]
                duration[done] = dur[good]
                feasible[done] = True
                ok[todo[good]] = False
    target = default_target(_generalized_point(library, indices, position))
    return StrokePlan(q_hit, qd_hit, arrival - duration, duration, ret, feasible, target)


def library_flight_time(library: PrimitiveLibrary) -> float:
    """The flight time (s) of the returns the library's primitives were aimed for."""
    return float(library.config.get("flight_time", 0.55))


def _duration(nominal: np.ndarray, arrival: np.ndarray) -> np.ndarray:
    """Movement durations: ``nominal``, compressed when the ball arrives sooner (>= 0.05 s)."""
    return np.clip(np.minimum(nominal, arrival), 0.05, None)


def _feasible(
    q_hit: np.ndarray, qd_hit: np.ndarray, duration: np.ndarray, return_time: np.ndarray
) -> np.ndarray:
    """Whether each stroke (N,) stays within joint limits (with margin) and velocity limits."""
    out = np.empty(q_hit.shape[0], dtype=bool)
    dmp = StrikingDMP()
    s = np.linspace(0.0, 1.0, 161)
    for lo in range(0, q_hit.shape[0], _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        t_total = duration[sl] + return_time[sl]
        t = s[None, :] * t_total[:, None]
        q, qd, _ = _trajectory_rows(dmp, t, q_hit[sl], qd_hit[sl], duration[sl], return_time[sl])
        inside = (q >= JOINT_LIMITS[:, 0] + JOINT_MARGIN) & (q <= JOINT_LIMITS[:, 1] - JOINT_MARGIN)
        slow = np.abs(qd) <= VELOCITY_LIMITS
        out[sl] = inside.all(axis=(1, 2)) & slow.all(axis=(1, 2))
    return out


def _trajectory_rows(dmp, t, q_hit, qd_hit, duration, return_time):
    """DMP trajectories for rows with their own return times (grouped by return time)."""
    q = np.empty(t.shape + (N_JOINTS,))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    for rt in np.unique(return_time):
        rows = np.flatnonzero(return_time == rt)
        a, b, c = dmp.trajectory(
            t[rows], HOME_QPOS, q_hit[rows], qd_hit[rows], duration[rows], HOME_QPOS, float(rt)
        )
        q[rows], qd[rows], qdd[rows] = a, b, c
    return q, qd, qdd


def controls_from_plan(plan: StrokePlan, horizon: float = DEFAULT_HORIZON) -> np.ndarray:
    """Position targets (N, T, 7) for the plan, ``T = round(horizon / TIMESTEP)``.

    The target applied at step k drives the state at time ``(k + 1) * TIMESTEP``; infeasible
    episodes hold the home posture.
    """
    n = plan.q_hit.shape[0]
    steps = int(round(horizon / TIMESTEP))
    times = (np.arange(steps) + 1) * TIMESTEP
    kp, kv = _servo_gains()
    dmp = StrikingDMP()
    r, rd, rdd = dmp.forcing_response()
    forcing = bool(np.any(r) or np.any(rdd))
    out = np.empty((n, steps, N_JOINTS))
    for lo in range(0, n, _CHUNK):
        sl = slice(lo, lo + _CHUNK)
        ctrl = _servo_targets(dmp, plan, sl, times, kp, kv, (r, rd, rdd) if forcing else None)
        ctrl[~plan.feasible[sl]] = HOME_QPOS
        out[sl] = ctrl
    return out


def _servo_targets(dmp, plan, sl, times, kp, kv, forcing):
    """Targets ``u = q + (kv qd + M qdd) / kp`` as piecewise polynomials, evaluated in place.

    ``u`` is continuous at the hit, so ``u(t) = u1(clip(tau, 0, T)) + u2(clip(tau - T, 0, R))
    - u2(0)`` with the two phases' polynomials ``u1`` and ``u2``.
    """
    mass = mass_matrices(plan.q_hit[sl]) / kp[None, :, None]
    gain = (kv / kp)[None, None, :]
    tau = times[None, :] - plan.start_time[sl, None]
    big_t = plan.duration[sl]
    out = None
    for rt in np.unique(plan.return_time[sl]):
        rows = np.flatnonzero(plan.return_time[sl] == rt)
        c1, c2 = dmp.coefficients(
            HOME_QPOS, plan.q_hit[sl][rows], plan.qd_hit[sl][rows], big_t[rows], HOME_QPOS,
            float(rt),
        )  # fmt: skip
        m = mass[rows]
        u1 = c1 + gain * derivative(c1) + np.einsum("nij,npj->npi", m, derivative(derivative(c1)))
        u2 = c2 + gain * derivative(c2) + np.einsum("nij,npj->npi", m, derivative(derivative(c2)))
        t_rows = tau[rows]
        part = polyval(u1, np.clip(t_rows, 0.0, big_t[rows, None]))
        part += polyval(u2, np.clip(t_rows - big_t[rows, None], 0.0, float(rt)))
        part -= u2[:, :1, :]
        if forcing is not None:
            r, rd, rdd = forcing
            s = np.clip(t_rows / big_t[rows, None], 0.0, 1.0)
            pos = s * (r.shape[0] - 1)
            i0 = np.minimum(pos.astype(int), r.shape[0] - 2)
            w = (pos - i0)[..., None]
            tt = big_t[rows, None, None]
            lerp = [(1 - w) * a[i0] + w * a[i0 + 1] for a in (r, rd, rdd)]
            part += lerp[0] + gain * lerp[1] / tt + np.einsum("nij,ntj->nti", m, lerp[2]) / tt**2
        if out is None:
            out = np.empty((tau.shape[0],) + part.shape[1:])
        out[rows] = part
    return out


def build_controls(
    library: PrimitiveLibrary,
    indices: np.ndarray,
    stimulus: Stimulus,
    *,
    generalize: bool = True,
    horizon: float = DEFAULT_HORIZON,
) -> np.ndarray:
    """Arm controls (N, T, 7) for playing primitive ``indices[n]`` against stimulus ``n``.

    Args:
        library: The primitive library.
        indices: Primitive index per episode (N,).
        stimulus: The :class:`tabletennis.stimulus.launcher.Stimulus` of the N balls.
        generalize: Adapt each primitive to its predicted ball (see the module docstring).
        horizon: Episode length in seconds (T = horizon / TIMESTEP steps).

    Returns:
        Position targets for ``actuator1`` … ``actuator7`` at every physics step.
    """
    plan = plan_strokes(library, indices, stimulus, generalize=generalize)
    return controls_from_plan(plan, horizon)


#: Spacing (s) of the planned-path samples of ``clear_from_step``.
CLEARANCE_SAMPLE = 0.002


def follow_through(plan: StrokePlan) -> np.ndarray:
    """(N, P, 7) polynomial coefficients of each planned follow-through and return.

    The joint path at ``tr = clip(t - start_time - duration, 0, return_time)`` s after the
    planned hit is ``polyval(coefficients, tr)`` (``dmp.polyval``); infeasible strokes hold
    home (a constant).
    """
    n = plan.q_hit.shape[0]
    dmp = StrikingDMP()
    out = None
    for rt in np.unique(plan.return_time):
        rows = np.flatnonzero(plan.return_time == rt)
        _, c2 = dmp.coefficients(
            HOME_QPOS, plan.q_hit[rows], plan.qd_hit[rows], plan.duration[rows], HOME_QPOS,
            float(rt),
        )  # fmt: skip
        if out is None:
            out = np.zeros((n,) + c2.shape[1:])
        out[rows] = c2
    if out is None:
        out = np.zeros((n, 6, N_JOINTS))
    out[~plan.feasible] = 0.0
    out[~plan.feasible, 0] = HOME_QPOS
    return out


def clear_from_step(
    plan: StrokePlan,
    boxes: np.ndarray,
    margin: float,
    horizon: float = DEFAULT_HORIZON,
    follow: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) a physics step from which each planned arm path stays ``margin`` clear.

    Only the follow-through and return (from the planned hit at ``start_time + duration`` to
    the end of the stroke, then home) are checked: the planned joint path is sampled every
    ``CLEARANCE_SAMPLE`` s and its clearance to the table halves, the net (``boxes``, from
    ``arm.obstacle_boxes``) and the floor bounded from below (``arm.clearance``). The result is
    the step after the last sample closer than ``margin``, and never before the planned hit (0
    for infeasible strokes, which hold home, when home is clear). ``margin`` must cover the
    servos' tracking error and the motion between two samples. ``follow``: the plan's
    ``follow_through`` if already computed.
    """
    n = plan.q_hit.shape[0]
    coefficients = follow_through(plan) if follow is None else follow
    steps = int(round(horizon / TIMESTEP))
    if clearance(np.asarray(HOME_QPOS), boxes) <= margin:
        return np.full(n, steps, dtype=np.int64)
    out = np.zeros(n, dtype=np.int64)
    every = CLEARANCE_SAMPLE
    hit = plan.start_time + plan.duration
    for lo in range(0, n, _CHUNK):
        sl = slice(lo, min(lo + _CHUNK, n))
        for rt in np.unique(plan.return_time[sl]):
            rows = lo + np.flatnonzero(plan.feasible[sl] & (plan.return_time[sl] == rt))
            if not rows.size:
                continue
            c2 = coefficients[rows]
            count = int(np.ceil(rt / every)) + 1
            tr = np.minimum(np.arange(count) * every, rt)
            q = polyval(c2, np.broadcast_to(tr, (rows.size, count)))
            close = clearance(q, boxes) <= margin  # (r, count)
            last = count - 1 - np.argmax(close[:, ::-1], axis=1)
            after = np.where(close.any(axis=1), hit[rows] + tr[np.minimum(last + 1, count - 1)]
                             + every, hit[rows])  # fmt: skip
            out[rows] = np.clip(np.ceil(after / TIMESTEP), 0, steps).astype(np.int64)
    return out
