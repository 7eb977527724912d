"""The launcher: seeded serves from the opponent's end, or real rally balls, with their stimulus.

A serve is launched at t = 0 from a point behind the opponent's end line (x < -1.37) towards the
robot. Every serve that ``launch`` returns has been simulated (ball only, under the physics
profile in force, ``tabletennis.physics.profiles``): its first contact is one bounce on the
robot's half, and it then crosses the virtual hitting plane ``x = HITTING_PLANE_X`` inside the
hitting region (``constants.HITTING_REGION_Y`` x ``HITTING_REGION_Z``) no later than
``MAX_ARRIVAL_TIME`` s after launch. Candidates that miss are redrawn from the same generator, so
the same seed gives the same serves. The prediction made to accept them is returned with them
(``IncomingBalls``).

The ranges of the parametric serves live in one place, ``PRESETS`` (see ``LauncherPreset`` for
the meaning of each range). The preset ``rally`` replays real incoming balls
(``tabletennis.stimulus.rally``): it keeps those that bounce on the robot's half and cross the
hitting plane in time (anywhere on it); ``mixed`` draws each ball from ``default`` or
``rally``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from tabletennis.base.errors import UsageError
from tabletennis.physics.balls import BallStates
from tabletennis.physics.constants import BALL_RADIUS, HITTING_PLANE_X, TABLE_HEIGHT
from tabletennis.physics.flight import FlightModel, outgoing_velocity
from tabletennis.physics.profiles import DEFAULT_PROFILE
from tabletennis.stimulus.prediction import predict_hitting_plane
from tabletennis.stimulus.rally import rally_pool, resolve_source
from tabletennis.stimulus.types import IncomingBalls


@dataclasses.dataclass(frozen=True)
class LauncherPreset:
    """A distribution of serves: each field is a (low, high) range drawn uniformly.

    Attributes:
        x: launch position along the table (m; behind the opponent's end line at -1.37).
        y: launch position across the table (m).
        z: launch height (m above the floor; the table top is at 0.76).
        flight_time: time from the launch to the aimed bounce (s); it sets the speed.
        bounce_x: where the serve is aimed to bounce on the robot's half (m along x). The launch
            velocity carries a ball with gravity and drag (``SERVE_FLIGHT``, the same for every
            physics profile, so that a seed draws the same candidates under each) to this
            bounce point in ``flight_time``; spin (not in that model) moves the real bounce a
            little, and the simulation check keeps the serves that bounce on the robot's half
            and reach the hitting region.
        target_y: lateral aim (m): the horizontal direction points from the launch point to
            (HITTING_PLANE_X, target_y); side spin then curves the ball.
        topspin: spin about the horizontal axis across the flight (rad/s; + topspin, - backspin).
        sidespin: spin about the vertical axis (rad/s; + curves the ball to +y).
        description: one line for the command line's help.
        source: a ball-states JSON file to replay instead (then the ranges are unused).
        mixture: names of presets to draw from instead, each ball from one of them with equal
            probability (then the ranges are unused).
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
    mixture: tuple[str, ...] = ()


#: The flight model that turns a preset's aimed bounce into a launch velocity: part of the
#: presets' definition (gravity and a drag of 0.134 / m, no spin), not of a physics profile.
SERVE_FLIGHT = FlightModel(drag=0.134)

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
    "mixed": LauncherPreset(
        description="each ball a default serve or a real rally ball, with equal probability",
        mixture=("default", "rally"),
    ),
}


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
    velocity = outgoing_velocity(position, bounce, flight_time, SERVE_FLIGHT)
    heading = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(n)], axis=1)
    across = np.cross(np.array([0, 0, 1.0]), heading)  # topspin axis for this heading
    spin = topspin[:, None] * across + sidespin[:, None] * np.array([0, 0, 1.0])
    return BallStates(position, velocity, spin)


def launch(
    preset: str | LauncherPreset,
    n: int,
    rng: int | Sequence[int] | np.random.Generator,
    physics: str = DEFAULT_PROFILE,
) -> IncomingBalls:
    """Launch n balls from a preset, reproducibly, with their predicted hitting-plane crossing.

    Args:
        preset: a name in ``PRESETS`` or a ``LauncherPreset``.
        n: number of balls (>= 0).
        rng: a seed, a seed sequence (e.g. ``[seed, batch]``) or a numpy Generator.
        physics: the physics profile under which serves are accepted and predicted.

    Returns:
        n balls at t = 0 and their stimulus (under ``physics``); each bounces once on the
        robot's half and reaches the hitting plane (inside the hitting region for parametric
        presets) by ``MAX_ARRIVAL_TIME``.

    Raises:
        UsageError: an unknown preset name, a negative n, or a preset that almost never hits.
    """
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise UsageError(f"unknown launcher preset {preset!r}; known: {', '.join(PRESETS)}")
        preset = PRESETS[preset]
    if n < 0:
        raise UsageError(f"number of balls must be >= 0, got {n}")
    gen = _generator(rng)
    if n == 0:
        none = BallStates.concatenate([])
        return IncomingBalls(none, predict_hitting_plane(none, physics=physics))
    if preset.mixture:
        which = gen.integers(len(preset.mixture), size=n)
        parts = [launch(name, int(np.sum(which == k)), gen, physics)
                 for k, name in enumerate(preset.mixture)]  # fmt: skip
        drawn = np.concatenate([np.flatnonzero(which == k) for k in range(len(parts))])
        return IncomingBalls.concatenate(parts).subset(np.argsort(drawn, kind="stable"))
    if preset.source is not None:
        pool = rally_pool(str(resolve_source(preset.source)), physics)
        balls = pool.subset(gen.choice(len(pool), size=n, replace=n > len(pool)))
        return IncomingBalls(balls, predict_hitting_plane(balls, physics=physics))
    accepted: list[IncomingBalls] = []
    count, tried = 0, 0
    while count < n:
        batch = max(16, math.ceil(1.3 * (n - count)))
        candidates = sample_serves(preset, batch, gen)
        stimulus = predict_hitting_plane(candidates, physics=physics)
        keep = stimulus.in_region()
        accepted.append(IncomingBalls(candidates, stimulus).subset(keep))
        count += int(keep.sum())
        tried += batch
        if tried >= 200 and count < 0.02 * tried:
            raise UsageError(f"launcher preset accepts almost no serves ({count} of {tried})")
    return IncomingBalls.concatenate(accepted).subset(slice(0, n))


def launch_balls(
    preset: str | LauncherPreset,
    n: int,
    rng: int | Sequence[int] | np.random.Generator,
    physics: str = DEFAULT_PROFILE,
) -> BallStates:
    """The balls of ``launch(preset, n, rng, physics)``, without their stimulus."""
    return launch(preset, n, rng, physics).balls
