"""The mirror law: how the paddle must meet the ball so that it lands on a chosen target.

Given the ball's incoming velocity at the hitting point, a landing target on the opponent's half
and a flight time, the outgoing velocity ``v_out`` is the ballistic solution with quadratic air
drag (``a = g - k |v| v``), found by shooting on a vectorised RK4 flight model. With a paddle of
normal restitution ``e`` and no tangential effect, the tangential velocity is unchanged, so the
paddle normal is ``n ∝ v_out - v_in`` and the paddle's speed along ``n`` is
``(v_out·n + e v_in·n) / (1 + e)``. Everything is vectorised over a batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tabletennis.physics.constants import (
    BALL_RADIUS,
    NET_HEIGHT,
    TABLE_HEIGHT,
    TABLE_LENGTH,
    TABLE_WIDTH,
)
from tabletennis.physics.flight import AimingModel, fly, outgoing_velocity
from tabletennis.physics.profiles import LEGACY_AIMING

RESTITUTION = 0.8  # ball-paddle normal restitution
LANDING_Z = TABLE_HEIGHT + BALL_RADIUS  # ball centre height when it touches the table
DEFAULT_TARGET_X = -0.75  # m, landing depth on the opponent's half (its middle is -0.685)
DEFAULT_FLIGHT_TIME = 0.55  # s, from the hit to the landing


@dataclass(frozen=True)
class Aim:
    """Paddle state at the hit that returns the ball to a target (arrays over a batch).

    Attributes:
        v_out: Ball velocity (N, 3) just after the hit.
        normal: Unit paddle normal (N, 3) facing the opponent (the face that hits).
        paddle_speed: Paddle speed (N,) along the normal.
        paddle_velocity: Paddle velocity (N, 3) = ``paddle_speed * normal``.
        net_clearance: Height (N,) of the ball's centre above the net top when it crosses x = 0.
    """

    v_out: np.ndarray
    normal: np.ndarray
    paddle_speed: np.ndarray
    paddle_velocity: np.ndarray
    net_clearance: np.ndarray


def default_target(hitting_point: np.ndarray) -> np.ndarray:
    """The landing target for a ball hit at ``hitting_point`` (N, 3): cross-court-neutral.

    Depth ``DEFAULT_TARGET_X`` on the opponent's half, lateral position a third of the hitting
    point's (so wide balls go back inside the table), on the table surface.
    """
    hp = np.array(hitting_point, dtype=float, ndmin=2)
    target = np.empty_like(hp)
    target[:, 0] = DEFAULT_TARGET_X
    target[:, 1] = hp[:, 1] / 3.0
    target[:, 2] = LANDING_Z
    return target


def aim_return(
    position: np.ndarray,
    velocity_in: np.ndarray,
    target: np.ndarray | None = None,
    flight_time: np.ndarray | float = DEFAULT_FLIGHT_TIME,
    *,
    restitution: float = RESTITUTION,
    model: AimingModel = LEGACY_AIMING,
    iterations: int = 3,
    spin: np.ndarray | None = None,
) -> Aim:
    """The mirror law: paddle normal and velocity that return a ball onto a target.

    The return flies under ``model.flight``. With ``model.grip`` and ``model.kept`` the paddle's
    friction is modelled too: the ball leaves with the spin ``grip * n x v_t / r`` (``v_t``: the
    incoming velocity along the blade) and keeps ``kept * v_t`` along the blade, so the normal is
    ``n ∝ v_out - kept v_in`` and the return flies with that spin (Magnus lift); the spin and the
    normal are found by ``iterations`` fixed-point steps. ``grip = 0, kept = 1`` is the
    frictionless mirror law.

    Args:
        position: Hitting points (N, 3) (the ball's centre at the hit).
        velocity_in: Incoming ball velocities (N, 3) at the hit.
        target: Landing points (N, 3) or (3,); default :func:`default_target`.
        flight_time: Flight time(s) from the hit to the landing (s).
        restitution: Ball-paddle normal restitution e.
        model: What the aiming assumes (a physics profile's ``aiming``).
        iterations: Fixed-point steps for the spin (one when ``model.grip`` is 0 and there is
            no ``model.contact``).
        spin: Incoming ball spins (N, 3) (rad/s), used with ``model.contact`` (default none).

    Returns:
        The :class:`Aim` (normal facing the opponent, i.e. with a negative x component).
    """
    p = np.array(position, dtype=float, ndmin=2)
    v_in = np.broadcast_to(np.asarray(velocity_in, dtype=float), p.shape)
    tgt = default_target(p) if target is None else target
    tf = np.broadcast_to(np.asarray(flight_time, dtype=float), p.shape[:1])
    if model.contact is not None:
        w_in = np.zeros_like(p) if spin is None else np.broadcast_to(spin, p.shape)
        v_out, normal, speed, spin = _contact_aim(p, v_in, w_in, tgt, tf, model, iterations)
        return _aim(p, v_out, normal, speed, tf, model, spin)
    flight, grip, kept = model.flight, model.grip, model.kept
    spin, v_out = None, None
    for _ in range(iterations if grip else 1):
        v_out = outgoing_velocity(p, tgt, tf, flight, spin=spin, initial=v_out)
        dv = v_out - kept * v_in
        normal = dv / np.linalg.norm(dv, axis=1, keepdims=True)
        if grip:
            tangential = v_in - np.sum(v_in * normal, axis=1, keepdims=True) * normal
            spin = grip * np.cross(normal, tangential) / BALL_RADIUS
    speed = (np.sum(v_out * normal, axis=1) + restitution * np.sum(v_in * normal, axis=1)) / (
        1.0 + restitution
    )
    return _aim(p, v_out, normal, speed, tf, model, spin)


def _contact_aim(p, v_in, w_in, target, tf, model, iterations):
    """Normal, speed and the return's velocity and spin under ``model.contact``.

    The blade moves along its normal n at speed s, so the ball's velocity along the blade
    after the hit, ``a v_t + b r n x w``, does not depend on s: n is the fixed point of
    ``n ∝ v_out - (a v_t(n) + b r n x w)``; s then gives the normal part, ``v_out·n = s -
    e (v_in·n - s)``; the outgoing spin changes the return's flight (Magnus), so the target
    velocity ``v_out`` is shot again with it.
    """
    contact = model.contact
    spin = None
    v_out = outgoing_velocity(p, target, tf, model.flight)
    dv = v_out - v_in
    normal = dv / np.linalg.norm(dv, axis=1, keepdims=True)
    for _ in range(max(iterations, 3)):
        for _ in range(4):
            along = v_in - np.sum(v_in * normal, axis=1, keepdims=True) * normal
            kept = contact.kept * along + contact.spin_to_velocity * BALL_RADIUS * np.cross(
                normal, w_in
            )
            dv = v_out - kept
            normal = dv / np.linalg.norm(dv, axis=1, keepdims=True)
        v_n, out_n = np.sum(v_in * normal, axis=1), np.sum(v_out * normal, axis=1)
        speed = (out_n + RESTITUTION * v_n) / (1.0 + RESTITUTION)
        for _ in range(3):  # the restitution depends on the impact speed s - v_in·n
            e = contact.restitution[0] + contact.restitution[1] * np.abs(speed - v_n)
            speed = (out_n + e * v_n) / (1.0 + e)
        _, spin = contact.outgoing(normal, speed[:, None] * normal, v_in, w_in)
        v_out = outgoing_velocity(p, target, tf, model.flight, spin=spin, initial=v_out)
    return v_out, normal, speed, spin


def _aim(p, v_out, normal, speed, tf, model, spin) -> Aim:
    """The :class:`Aim` of a solved return, with its height over the net."""
    # height at the net: fly to the landing and interpolate where x crosses 0
    ps, _ = fly(p, v_out, tf, model.flight, spin=spin)
    x = ps[..., 0]
    k = np.argmax(x <= 0.0, axis=1)
    k = np.clip(k, 1, x.shape[1] - 1)
    rows = np.arange(p.shape[0])
    x0, x1 = x[rows, k - 1], x[rows, k]
    w = np.where(x0 != x1, x0 / np.where(x0 != x1, x0 - x1, 1.0), 0.0)
    z = ps[rows, k - 1, 2] + w * (ps[rows, k, 2] - ps[rows, k - 1, 2])
    clearance = z - (TABLE_HEIGHT + NET_HEIGHT)
    return Aim(
        v_out=v_out,
        normal=normal,
        paddle_speed=speed,
        paddle_velocity=speed[:, None] * normal,
        net_clearance=clearance,
    )


def on_opponent_half(point: np.ndarray, margin: float = 0.05) -> np.ndarray:
    """Whether landing points (N, 3) lie on the opponent's half, ``margin`` inside its edges."""
    p = np.array(point, dtype=float, ndmin=2)
    return (
        (p[:, 0] < -margin)
        & (p[:, 0] > -TABLE_LENGTH / 2 + margin)
        & (np.abs(p[:, 1]) < TABLE_WIDTH / 2 - margin)
    )
