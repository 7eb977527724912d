"""The event log of one recorded episode: serve, bounces, hit, landing and outcome (pure)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tabletennis.physics.constants import BALL_RADIUS, TABLE_HEIGHT, TABLE_LENGTH, TABLE_WIDTH
from tabletennis.physics.outcomes import Outcome

_RETURNED_NAME = Outcome.RETURNED.name
_BOUNCE_TOLERANCE = 0.05  # m, how far from a surface a velocity reversal still counts as a bounce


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


@dataclass(frozen=True)
class BallTrack:
    """The ball in one episode's kept frames.

    Attributes:
        times: (T,) seconds since launch.
        position: (T, 3) ball centre.
        velocity: (T, 3) ball linear velocity.
    """

    times: np.ndarray
    position: np.ndarray
    velocity: np.ndarray


def choice_text(primitive: int, probability: float, names: Sequence[str] | None) -> str:
    """How the event log names an episode's primitive: index, name if known, π if logged.

    Args:
        primitive: The chosen primitive's index (negative: none).
        probability: π(chosen | s), NaN when no gating was logged.
        names: The primitives' names, or None.
    """
    what = f"primitive {primitive}" if primitive >= 0 else "no primitive"
    if primitive >= 0 and names is not None and primitive < len(names):
        what += f" ({names[primitive]})"
    if math.isfinite(probability):
        what += f", π = {probability:.3f}"
    return what


def episode_events(
    k: int, track: BallTrack, label: str, hit_time: float, landing: np.ndarray, choice: str
) -> list[tuple[float, str, str]]:
    """The event log of one episode: ``(time since launch, level, text)`` in time order.

    Args:
        k: The episode's index.
        track: The ball's kept frames.
        label: The outcome's name.
        hit_time: Seconds after launch of the paddle hit (NaN without a hit).
        landing: Where the ball landed after the hit, (3,) (NaN without one).
        choice: The primitive as :func:`choice_text` names it.
    """
    times, ball, velocity = track.times, track.position, track.velocity
    speed = float(np.linalg.norm(velocity[0]))
    x, y, z = ball[0]
    events = [
        (
            float(times[0]),
            "INFO",
            f"episode {k}: serve from ({x:.2f}, {y:.2f}, {z:.2f}) at {speed:.2f} m/s; {choice}",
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
