"""The ball's free flight as a model: gravity, air drag, Magnus lift and spin decay, by RK4.

A fast, vectorised stand-in for the simulated flight, for planning (aiming a return, aiming a
serve): ``fly`` integrates a batch of balls, ``outgoing_velocity`` shoots for the velocity that
carries each ball to its target in a given time. ``FlightModel`` holds the coefficients; a
physics profile gives the ones of its MuJoCo ball (``PhysicsProfile.flight``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from tabletennis.physics.paddle_contact import PaddleResponse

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

    def acceleration(self, v: np.ndarray, w: np.ndarray | None) -> np.ndarray:
        """Linear acceleration (N, 3) at velocities ``v`` and spins ``w`` (None: no spin)."""
        speed = np.linalg.norm(v, axis=-1, keepdims=True)
        a = GRAVITY - (self.drag * speed + self.linear_drag) * v
        if w is not None and self.lift != 0.0:
            a = a + self.lift * np.cross(w, v)
        return a

    def spin_rate(self, w: np.ndarray) -> np.ndarray:
        """Spin change (N, 3) per second at spins ``w``."""
        rate = self.spin_decay * np.linalg.norm(w, axis=-1, keepdims=True)
        return -(rate + self.linear_spin_decay) * w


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
    p = np.array(position, dtype=float, ndmin=2)
    v = np.array(velocity, dtype=float, ndmin=2)
    w = None if spin is None else np.broadcast_to(np.asarray(spin, dtype=float), p.shape)
    h = np.broadcast_to(np.asarray(duration, dtype=float), p.shape[:1])[:, None] / n
    acc = model.acceleration
    ps, vs = [p], [v]
    for _ in range(n):  # over integration steps; every step is a whole-batch operation
        if w is None:
            w1 = w2 = w4 = None
        else:
            k1w = model.spin_rate(w)
            k2w = model.spin_rate(w + 0.5 * h * k1w)
            k3w = model.spin_rate(w + 0.5 * h * k2w)
            k4w = model.spin_rate(w + h * k3w)
            w1, w2, w4 = w, w + 0.5 * h * k1w, w + h * k3w
        k1v, k1p = acc(v, w1), v
        k2v, k2p = acc(v + 0.5 * h * k1v, w2), v + 0.5 * h * k1v
        k3v, k3p = acc(v + 0.5 * h * k2v, w2), v + 0.5 * h * k2v
        k4v, k4p = acc(v + h * k3v, w4), v + h * k3v
        p = p + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if w is not None:
            w = w + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
        ps.append(p)
        vs.append(v)
    return np.stack(ps, axis=1), np.stack(vs, axis=1)


def outgoing_velocity(
    position: np.ndarray,
    target: np.ndarray,
    flight_time: np.ndarray,
    model: FlightModel,
    iterations: int = 8,
    spin: np.ndarray | None = None,
) -> np.ndarray:
    """Velocity (N, 3) that carries a ball from ``position`` to ``target`` in ``flight_time``.

    Shooting: start from the drag-free solution, then correct by the landing miss divided by the
    flight time until the flight under ``model`` (with the ball's ``spin``) ends at the target.
    """
    p = np.array(position, dtype=float, ndmin=2)
    tgt = np.broadcast_to(np.asarray(target, dtype=float), p.shape)
    tf = np.broadcast_to(np.asarray(flight_time, dtype=float), p.shape[:1])[:, None]
    v = (tgt - p) / tf - 0.5 * GRAVITY * tf
    for _ in range(iterations):
        ps, _ = fly(p, v, tf[:, 0], model, spin=spin)
        v = v + (tgt - ps[:, -1]) / tf
    return v
