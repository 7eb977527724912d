"""The ball's free flight as a model: gravity and quadratic air drag, integrated by RK4.

A fast, vectorised stand-in for the simulated flight, for planning (aiming a return, aiming a
serve): ``fly`` integrates a batch of balls, ``outgoing_velocity`` shoots for the velocity that
carries each ball to its target in a given time.
"""

from __future__ import annotations

import numpy as np

GRAVITY = np.array([0.0, 0.0, -9.81])
DRAG = 0.134  # 1/m, quadratic drag coefficient of the ball (deceleration k v^2)


def _acc(v: np.ndarray, drag: float) -> np.ndarray:
    return GRAVITY - drag * np.linalg.norm(v, axis=-1, keepdims=True) * v


def fly(
    position: np.ndarray,
    velocity: np.ndarray,
    duration: np.ndarray,
    drag: float = DRAG,
    n: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """Ball flight with gravity and quadratic drag (RK4, ``n`` steps), vectorised over a batch.

    Args:
        position: Start positions (N, 3).
        velocity: Start velocities (N, 3).
        duration: Flight durations (N,) or scalar.
        drag: Drag coefficient k (1/m).
        n: RK4 steps.

    Returns:
        Positions (N, n + 1, 3) and velocities (N, n + 1, 3) at ``n + 1`` equally spaced times.
    """
    p = np.array(position, dtype=float, ndmin=2)
    v = np.array(velocity, dtype=float, ndmin=2)
    h = np.broadcast_to(np.asarray(duration, dtype=float), p.shape[:1])[:, None] / n
    ps, vs = [p], [v]
    for _ in range(n):  # over integration steps; every step is a whole-batch operation
        k1v, k1p = _acc(v, drag), v
        k2v, k2p = _acc(v + 0.5 * h * k1v, drag), v + 0.5 * h * k1v
        k3v, k3p = _acc(v + 0.5 * h * k2v, drag), v + 0.5 * h * k2v
        k4v, k4p = _acc(v + h * k3v, drag), v + h * k3v
        p = p + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        ps.append(p)
        vs.append(v)
    return np.stack(ps, axis=1), np.stack(vs, axis=1)


def outgoing_velocity(
    position: np.ndarray,
    target: np.ndarray,
    flight_time: np.ndarray,
    drag: float = DRAG,
    iterations: int = 8,
) -> np.ndarray:
    """Velocity (N, 3) that carries a ball from ``position`` to ``target`` in ``flight_time``.

    Shooting: start from the drag-free solution, then correct by the landing miss divided by the
    flight time until the drag-corrected flight ends at the target.
    """
    p = np.array(position, dtype=float, ndmin=2)
    tgt = np.broadcast_to(np.asarray(target, dtype=float), p.shape)
    tf = np.broadcast_to(np.asarray(flight_time, dtype=float), p.shape[:1])[:, None]
    v = (tgt - p) / tf - 0.5 * GRAVITY * tf
    for _ in range(iterations):
        ps, _ = fly(p, v, tf[:, 0], drag)
        v = v + (tgt - ps[:, -1]) / tf
    return v
