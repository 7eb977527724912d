"""Test helpers: joint-target trajectories for the free-floating paddle of ``paddle_scene``."""

from __future__ import annotations

import numpy as np

from tabletennis.physics.constants import BALL_RADIUS, EPISODE_STEPS, TIMESTEP

BLADE_HALF_THICKNESS = 0.005
#: paddle_scene.xml's translation servo: kp 20000, kv 300 (the lead for a constant velocity).
SERVO_LEAD = 300.0 / 20000.0


def paddle_orientation(normal: np.ndarray) -> np.ndarray:
    """(yaw, pitch, roll) of the paddle joints whose blade normal (body z) is ``normal`` (N, 3)."""
    n = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    pitch = np.arccos(np.clip(n[:, 2], -1.0, 1.0))
    yaw = np.arctan2(n[:, 1], n[:, 0])
    return np.stack([yaw, pitch, np.zeros(len(n))], axis=1)


def stroke_controls(
    home: np.ndarray,
    ball_position: np.ndarray,
    hit_time: np.ndarray,
    normal: np.ndarray,
    paddle_velocity: np.ndarray,
    nstep: int = EPISODE_STEPS,
    swing: float = 0.15,
) -> np.ndarray:
    """Targets (N, nstep, 6) that meet each ball at ``hit_time`` with the given paddle velocity.

    The blade face touches the ball centre ``ball_position`` at ``hit_time``; the paddle moves
    from ``home`` to its start point (min-jerk), waits, then moves at ``paddle_velocity`` for
    ``swing`` s before and after the hit (targets lead by the servo's velocity lag), and stops.
    """
    n = len(ball_position)
    t = np.arange(nstep) * TIMESTEP
    unit = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    centre = ball_position - (BALL_RADIUS + BLADE_HALF_THICKNESS) * unit
    start = centre - swing * paddle_velocity
    t0 = hit_time - swing
    controls = np.empty((n, nstep, 6))
    for i in range(n):
        reach = np.clip(t / (0.8 * t0[i]), 0.0, 1.0)
        s = 10 * reach**3 - 15 * reach**4 + 6 * reach**5
        path = home[:3] + s[:, None] * (start[i] - home[:3])
        moving = (t >= t0[i]) & (t < hit_time[i] + swing)
        path[moving] = start[i] + (t[moving, None] - t0[i]) * paddle_velocity[i]
        path[moving] += SERVO_LEAD * paddle_velocity[i]
        path[t >= hit_time[i] + swing] = centre[i] + swing * paddle_velocity[i]
        controls[i, :, :3] = path
        controls[i, :, 3:] = paddle_orientation(unit[i : i + 1])[0]
    return controls
