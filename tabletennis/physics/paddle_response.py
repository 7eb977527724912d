"""A linear ball-blade response in the blade's frame: what the paddle does to the ball.

``PaddleResponse`` maps the ball's velocity and spin just before the blade to those just after
(restitution along the normal, friction trading velocity along the blade against spin);
``tabletennis.physics.paddle_contact`` measures it on the scene's contact and fits it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tabletennis.physics.constants import BALL_RADIUS


@dataclass(frozen=True)
class PaddleResponse:
    """A linear ball-blade response in the blade's frame (see the module docstring).

    Attributes:
        restitution: ``(e0, e1)``: ``e = e0 + e1 |u_n|`` (|u_n| in m/s).
        kept: ``a``, the part of the relative velocity along the blade the ball keeps.
        spin_to_velocity: ``b``, the velocity along the blade that the contact point's spin
            speed ``S`` gives.
        velocity_to_spin: ``c``, the spin speed given by the relative velocity along the blade.
        spin_kept: ``d``, the part of the spin speed ``S`` kept.
        normal_spin_kept: ``f``, the part of the spin about the normal kept.
        residual: RMS error (m/s) of the fitted outgoing velocity over the fitting rollouts.
    """

    restitution: tuple[float, float]
    kept: float
    spin_to_velocity: float
    velocity_to_spin: float
    spin_kept: float
    normal_spin_kept: float
    residual: float = 0.0

    def outgoing(
        self,
        normal: np.ndarray,
        paddle_velocity: np.ndarray,
        velocity: np.ndarray,
        spin: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ball's velocity and spin (N, 3) just after the blade, from those just before.

        Args:
            normal: Unit blade normals (N, 3), facing the incoming ball.
            paddle_velocity: Blade velocities (N, 3).
            velocity: Incoming ball velocities (N, 3).
            spin: Incoming ball spins (N, 3), rad/s.
        """
        n = np.asarray(normal, dtype=float)
        vp = np.asarray(paddle_velocity, dtype=float)
        u = np.asarray(velocity, dtype=float) - vp
        w = np.asarray(spin, dtype=float)
        u_n = np.sum(u * n, axis=-1, keepdims=True)
        u_t = u - u_n * n
        w_n = np.sum(w * n, axis=-1, keepdims=True)
        s = BALL_RADIUS * np.cross(n, w)
        e = self.restitution[0] + self.restitution[1] * np.abs(u_n)
        u_out = -e * u_n * n + self.kept * u_t + self.spin_to_velocity * s
        s_out = self.velocity_to_spin * u_t + self.spin_kept * s
        w_out = np.cross(s_out, n) / BALL_RADIUS + self.normal_spin_kept * w_n * n
        return vp + u_out, w_out
