"""The ball's free flight as a model: gravity, air drag, Magnus lift and spin decay, by RK4.

A fast, vectorised stand-in for the simulated flight, for planning (aiming a return, aiming a
serve): ``fly`` integrates a batch of balls, ``outgoing_velocity`` shoots for the velocity that
carries each ball to its target in a given time. ``FlightModel`` holds the coefficients; a
physics profile gives the ones of its MuJoCo ball (``PhysicsProfile.flight``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from tabletennis.physics.paddle_response import PaddleResponse

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class FlightModel:
    """Point-mass flight of a spinning ball.

    ``dv/dt = g - (drag |v| + linear_drag) v + lift (omega x v)`` and
    ``domega/dt = -(spin_decay |omega| + linear_spin_decay) omega``.

    Attributes:
        drag: quadratic drag coefficient k (1/m): deceleration k v^2.
        linear_drag: linear (viscous) drag (1/s).
        lift: Magnus coefficient (dimensionless per unit ``omega x v``, i.e. m/s^2 per m/s^2).
        spin_decay: quadratic spin decay (1/rad).
        linear_spin_decay: linear spin decay (1/s).
    """

    drag: float = 0.0
    linear_drag: float = 0.0
    lift: float = 0.0
    spin_decay: float = 0.0
    linear_spin_decay: float = 0.0


#: Spin the paddle gives a return, as a fraction of rolling on the incoming velocity along the
#: blade (``omega = grip * n x v_t / r``), and the fraction of that velocity the ball keeps:
#: measured on mirror-law hits of the free paddle (medians 0.84-0.94 and 0.76-0.83 under both
#: profiles; direction within 3 degrees); the ball-paddle contact is the same in every profile.
PADDLE_GRIP = 0.9
PADDLE_KEPT = 0.8


@dataclass(frozen=True)
class AimingModel:
    """What the aiming of a return assumes: its flight, and the paddle's grip on the ball.

    Attributes:
        flight: the returned ball's flight model.
        grip: spin given by the paddle (fraction of rolling; 0: none).
        kept: fraction of the incoming velocity along the blade the ball keeps (1: all).
        contact: the scene's measured ball-blade response
            (``tabletennis.physics.paddle_contact``); when given it replaces ``grip`` and
            ``kept``, and the aiming accounts for the incoming ball's spin too.
    """

    flight: FlightModel
    grip: float = 0.0
    kept: float = 1.0
    contact: PaddleResponse | None = None


def fly(
    position: np.ndarray,
    velocity: np.ndarray,
    duration: np.ndarray,
    model: FlightModel,
    n: int = 60,
    spin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Ball flight under ``model`` (RK4, ``n`` steps), vectorised over a batch.

    Args:
        position: Start positions (N, 3).
        velocity: Start velocities (N, 3).
        duration: Flight durations (N,) or scalar.
        model: the flight model's coefficients.
        n: RK4 steps.
        spin: Start spins (N, 3) (rad/s, world frame), or None for a ball without spin.

    Returns:
        Positions (N, n + 1, 3) and velocities (N, n + 1, 3) at ``n + 1`` equally spaced times.
    """
    rows = _integrate(position, velocity, duration, model, n, spin, trajectory=True)
    return (
        np.ascontiguousarray(rows[:, 0:3].transpose(2, 0, 1)),
        np.ascontiguousarray(rows[:, 3:6].transpose(2, 0, 1)),
    )


def fly_to_end(
    position: np.ndarray,
    velocity: np.ndarray,
    duration: np.ndarray,
    model: FlightModel,
    n: int = 60,
    spin: np.ndarray | None = None,
) -> np.ndarray:
    """Where ``fly`` ends, bit for bit: the positions (N, 3) after ``duration``."""
    rows = _integrate(position, velocity, duration, model, n, spin, trajectory=False)
    return np.ascontiguousarray(rows[0, 0:3].T)


class _Stage(NamedTuple):
    """Views of one RK4 stage's state and rate buffers (made once per flight)."""

    velocity: np.ndarray  # the stage's velocity rows (3, N)
    moving: np.ndarray  # velocity (and spin) rows as (terms, width, N)
    norms: np.ndarray  # their first three rows, by component: what the norms are taken of
    k_position: np.ndarray  # the rate's position rows
    k_velocity: np.ndarray  # the rate's velocity rows, repeats included
    k_moving: np.ndarray  # the rate's velocity (and spin) rows as ``moving``
    k_spin: np.ndarray | None  # the rate's spin rows, repeats included
    k_acceleration: np.ndarray  # the rate's velocity rows 0-2
    k_acceleration_again: np.ndarray  # and their repeats (rows 0-1)
    crossing: tuple | None  # (w[1:4], v[2:5], w[2:5], v[1:4]) of the lift's spin and velocity


def _integrate(position, velocity, duration, model, n, spin, *, trajectory):
    """RK4 of ``fly`` on (rows, N) columns; returns rows 0-5 (position, velocity) per step.

    Every step is a few whole-batch numpy calls into preallocated buffers through views made
    once (at the batch sizes of planning the work is numpy's per-call overhead, so a batch
    costs about what one ball does). With spin the state carries the velocity and the spin
    with their first two rows repeated (``v0 v1 v2 v0 v1``), so that the rows of ``w x v``
    are views. The arithmetic is ``FlightModel``'s equations term by term, each stage's lift
    with the spin the integration rule gives it, so the result does not depend on the batch a
    ball flies in (``tests/test_aiming.py`` checks it bit for bit against the plain RK4 of
    ``FlightModel``'s equations).

    Returns:
        (n + 1, 6, N) with ``trajectory``, else (1, 6, N): the last state only.
    """
    p = np.array(position, dtype=float, ndmin=2)
    v = np.array(velocity, dtype=float, ndmin=2).T
    h = np.broadcast_to(np.asarray(duration, dtype=float), p.shape[:1]) / n
    lifting = spin is not None and model.lift != 0.0
    # rows: position (3), then velocity and spin, each (v0 v1 v2 v0 v1) with lift, else (3)
    if spin is None:
        parts, width = [v], 3
    else:
        w = _spin_columns(spin, p.shape)
        parts, width = [v, v[0:2], w, w[0:2]], 5
    y = np.concatenate([p.T] + parts)
    rows, count = y.shape
    terms = (rows - 3) // width  # velocity (and spin): the rows whose norms scale their rate
    out = np.empty((n + 1 if trajectory else 1, 6, count))
    out[0] = y[:6]
    rate = _rate_function(model, terms, width, count)
    h, half, sixth = _full(h, rows, count), _full(0.5 * h, rows, count), _full(h / 6, rows, count)
    scratch = np.empty_like(y)
    y2, y3, y4 = (np.empty_like(y) for _ in range(3))
    k1, k2, k3, k4 = (np.empty_like(y) for _ in range(4))

    # the third stage's lift uses the second stage's spin (the model's integration rule)
    stages = [
        _stage_views(stage, lift_from, k, width, lifting)
        for stage, lift_from, k in ((y, y, k1), (y2, y2, k2), (y3, y2, k3), (y4, y4, k4))
    ]
    for step in range(1, n + 1):  # over integration steps; every step is a whole-batch operation
        rate(stages[0])
        np.add(y, np.multiply(half, k1, scratch), y2)
        rate(stages[1])
        np.add(y, np.multiply(half, k2, scratch), y3)
        rate(stages[2])
        np.add(y, np.multiply(h, k3, scratch), y4)
        rate(stages[3])
        # y + h / 6 (k1 + 2 k2 + 2 k3 + k4), summed in that order
        np.add(k1, np.multiply(2.0, k2, scratch), k1)
        np.add(k1, np.multiply(2.0, k3, scratch), k1)
        np.add(k1, k4, k1)
        np.add(y, np.multiply(sixth, k1, k1), y)
        if trajectory:
            out[step] = y[:6]
    if not trajectory:
        out[0] = y[:6]
    return out


def _full(values: np.ndarray, rows: int, count: int) -> np.ndarray:
    """A constant as a whole (rows, count) array, the shape of the operands it meets.

    The products and sums with it are then the same without numpy's broadcasting in the
    integration's inner loop (its per-call cost rules at planning's batch sizes).
    """
    return np.ascontiguousarray(np.broadcast_to(values, (rows, count)))


def _stage_views(
    stage: np.ndarray, lift_from: np.ndarray, k: np.ndarray, width: int, lifting: bool
) -> _Stage:
    """Views of one RK4 stage: its state ``stage``, its rate ``k``, its lift's spin's state.

    The states' rows are the position (3), then the velocity (and the spin), ``width`` each;
    ``lift_from`` is the state whose spin the stage's lift uses.
    """
    count = stage.shape[1]
    terms = (stage.shape[0] - 3) // width
    moving, k_moving = (a[3:].reshape(terms, width, count) for a in (stage, k))
    w5, v5 = lift_from[3 + width :], stage[3 : 3 + width]
    return _Stage(
        velocity=stage[3:6],
        moving=moving,
        norms=moving[:, 0:3].transpose(1, 0, 2),
        k_position=k[0:3],
        k_velocity=k[3 : 3 + width],
        k_moving=k_moving,
        k_spin=k[3 + width :] if terms > 1 else None,
        k_acceleration=k[3:6],
        k_acceleration_again=k[6:8],
        crossing=(w5[1:4], v5[2:5], w5[2:5], v5[1:4]) if lifting else None,
    )


def _rate_function(
    model: FlightModel, terms: int, width: int, count: int
) -> Callable[[_Stage], None]:
    """The rate of ``model``'s equations at a stage, written into the stage's rate views.

    Its buffers and constants are made once, for states of ``count`` columns whose rows are the
    position (3), then ``terms`` (1: the velocity, 2: and the spin) of ``width`` rows each.
    """
    # the squares by component (3, terms, N), so that each component's rows are contiguous
    square, speed = np.empty((3, terms, count)), np.empty((terms, count))
    speed_rows = speed[:, None, :]
    scale = _full(np.array([[model.drag], [model.spin_decay]])[:terms], terms, count)
    offset = _full(np.array([[model.linear_drag], [model.linear_spin_decay]])[:terms], terms, count)
    # (0 0 -9.81 0 0), repeats too
    gravity = _full(np.resize(GRAVITY, width)[:, None], width, count)
    lift = np.float64(model.lift)
    cross, other = np.empty((3, count)), np.empty((3, count))

    def rate(views: _Stage) -> None:  # outputs positional: numpy parses them faster than out=
        np.copyto(views.k_position, views.velocity)
        np.multiply(views.norms, views.norms, square)
        np.add(square[0], square[1], speed)
        np.add(speed, square[2], speed)
        np.sqrt(speed, speed)
        np.multiply(scale, speed, speed)
        np.add(speed, offset, speed)  # k |v| + c (and d |w| + e)
        np.multiply(speed_rows, views.moving, views.k_moving)
        np.subtract(gravity, views.k_velocity, views.k_velocity)  # g - (k |v| + c) v
        if views.k_spin is not None:
            np.negative(views.k_spin, views.k_spin)  # -(d |w| + e) w
        if views.crossing is not None:  # + lift (w x v), w x v = w[i+1] v[i+2] - w[i+2] v[i+1]
            np.multiply(views.crossing[0], views.crossing[1], cross)
            np.multiply(views.crossing[2], views.crossing[3], other)
            np.subtract(cross, other, cross)
            np.multiply(lift, cross, cross)
            np.add(views.k_acceleration, cross, views.k_acceleration)
            np.add(views.k_acceleration_again, cross[0:2], views.k_acceleration_again)

    return rate


def _spin_columns(spin: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Spins broadcast to the batch's (N, 3), as (3, N) columns."""
    return np.broadcast_to(np.asarray(spin, dtype=float), shape).T


#: The shooting stops for a ball once its flight lands this close to its target (m).
SHOOTING_TOLERANCE = 1e-6


def outgoing_velocity(
    position: np.ndarray,
    target: np.ndarray,
    flight_time: np.ndarray,
    model: FlightModel,
    iterations: int = 12,
    spin: np.ndarray | None = None,
    *,
    initial: np.ndarray | None = None,
    tolerance: float = SHOOTING_TOLERANCE,
) -> np.ndarray:
    """Velocity (N, 3) that carries a ball from ``position`` to ``target`` in ``flight_time``.

    Shooting by Broyden's method, ball by ball. Start from ``initial`` (default: the drag-free
    solution) with the sensitivity of the landing point to the velocity of the flight linearised
    there (``_sensitivity``). Each iteration flies the balls under ``model`` (with their
    ``spin``), steps each velocity by the sensitivity's estimate against its landing miss, and
    corrects that estimate by the step's effect on the landing (Broyden's rank-one update).
    A ball stops once it lands within ``tolerance`` of its target; ``iterations`` bounds the
    flights. Only the balls still shooting fly, and each ball's answer depends on that ball
    alone, not on the batch it is shot in.

    Args:
        position: Start positions (N, 3).
        target: Landing points (N, 3) or (3,).
        flight_time: Flight times (N,) or scalar (s).
        model: The flight model's coefficients.
        iterations: The most flights per ball.
        spin: Start spins (N, 3) (rad/s), or None for a ball without spin.
        initial: A first guess (N, 3), e.g. the answer for a nearby spin; default drag-free.
        tolerance: Landing miss (m) at which a ball's shooting stops.

    Returns:
        The velocities (N, 3).
    """
    p = np.array(position, dtype=float, ndmin=2)
    tgt = np.broadcast_to(np.asarray(target, dtype=float), p.shape)
    tf = np.broadcast_to(np.asarray(flight_time, dtype=float), p.shape[:1])
    w = None if spin is None else np.broadcast_to(np.asarray(spin, dtype=float), p.shape)
    if initial is None:
        v = (tgt - p) / tf[:, None] - 0.5 * GRAVITY * tf[:, None]
    else:
        v = np.array(np.broadcast_to(initial, p.shape), dtype=float)
    sensitivity = _sensitivity(v, w, tf, model)
    step = np.zeros_like(p)
    miss = np.zeros_like(p)
    shooting = np.arange(len(p))
    for k in range(iterations):
        if not shooting.size:
            break
        landing = fly_to_end(
            p[shooting], v[shooting], tf[shooting], model, spin=None if w is None else w[shooting]
        )
        new_miss = landing - tgt[shooting]
        if k:  # Broyden: the sensitivity now maps the last step onto the change of the miss
            s = step[shooting]
            change = new_miss - miss[shooting] - np.einsum("nij,nj->ni", sensitivity[shooting], s)
            sensitivity[shooting] += (
                change[:, :, None] * s[:, None, :] / np.sum(s * s, axis=1)[:, None, None]
            )
        miss[shooting] = new_miss
        shooting = shooting[np.sqrt(np.sum(new_miss * new_miss, axis=1)) > tolerance]
        step[shooting] = -np.linalg.solve(sensitivity[shooting], miss[shooting][..., None])[..., 0]
        v[shooting] += step[shooting]
    return v


#: Terms of the series for the linearised flight's sensitivity.
_SERIES_TERMS = 10


def _sensitivity(
    velocity: np.ndarray, spin: np.ndarray | None, flight_time: np.ndarray, model: FlightModel
) -> np.ndarray:
    """Estimated sensitivity (N, 3, 3) of the landing point to the start velocity.

    The flight linearised at the start, ``d(dv)/dt = A dv`` with ``A = -(k|v| + c) I - k|v| uu^T
    + lift [omega]x`` (u = v/|v|, ``[omega]x dv = omega x dv``), moves the landing by
    ``integral_0^T exp(A t) dt = sum_k A^k T^(k+1) / (k+1)!`` per unit of start velocity, summed
    to ``_SERIES_TERMS`` terms (|A| T is about 1). The ball's slowing and its spin's decay are
    left to Broyden's updates.
    """
    n = velocity.shape[0]
    speed = np.sqrt(np.sum(velocity * velocity, axis=1))
    u = velocity / np.where(speed > 0, speed, 1.0)[:, None]
    k_speed = model.drag * speed
    a = -(k_speed + model.linear_drag)[:, None, None] * np.eye(3) - k_speed[:, None, None] * (
        u[:, :, None] * u[:, None, :]
    )
    if spin is not None and model.lift != 0.0:
        wx, wy, wz = (model.lift * spin[:, i] for i in range(3))
        zero = np.zeros(n)
        a = a + np.stack(
            [
                np.stack([zero, -wz, wy], 1),
                np.stack([wz, zero, -wx], 1),
                np.stack([-wy, wx, zero], 1),
            ],
            axis=1,
        )
    t = flight_time[:, None, None]
    term = t * np.broadcast_to(np.eye(3), (n, 3, 3))
    total = term
    for k in range(1, _SERIES_TERMS):
        term = term @ a * (t / (k + 1))
        total = total + term
    return total
