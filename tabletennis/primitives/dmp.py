"""Joint-space dynamic movement primitives with a final velocity (Mülling et al. 2013).

A striking primitive moves each joint from its start state to a hitting configuration ``q_hit``
with velocity ``qd_hit`` at the hitting time ``T``, then follows through and returns to a rest
posture. The transformation system (time in units of ``tau = T``) is

    tau^2 y'' = alpha (beta (g - y) + tau g' - tau y') + tau^2 g'' + f(x),   tau x' = -alpha_x x,

with a moving goal ``g(t)``, the fifth-order polynomial of Mülling et al. (2013) that starts at
the start state and ends at ``(q_hit, qd_hit, 0)`` at ``T``, and a forcing term
``f(x) = sum_i psi_i(x) w_i x / sum_i psi_i(x)`` with Gaussian basis functions in the phase ``x``.
Because the system is linear, ``y = g + r`` where ``r`` is the response to ``f`` from rest; the
response depends only on the normalised time ``t / T``, so it is integrated once per primitive
and the goal's end conditions absorb ``r(T)``, ``r'(T)`` and ``r''(T)``: the primitive reaches
``q_hit`` and ``qd_hit`` exactly at ``T`` with zero acceleration, for any forcing weights.
Trajectories of whole batches are then closed-form numpy expressions, without time loops.
The trajectory is twice continuously differentiable everywhere, except that with non-zero
forcing weights the acceleration jumps by ``f(1) / T^2`` at the start (as in every DMP).
After the hit a second quintic (continuous in position, velocity and acceleration) follows
through and returns to the rest posture in ``return_time`` seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_GRID = 2001  # samples of the forcing response on the normalised time [0, 1]


def quintic(
    t: np.ndarray,
    duration: np.ndarray,
    y0: np.ndarray,
    v0: np.ndarray,
    a0: np.ndarray,
    y1: np.ndarray,
    v1: np.ndarray,
    a1: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fifth-order polynomial with given position, velocity, acceleration at both ends.

    All arguments broadcast together; ``t`` runs from 0 to ``duration`` (values outside are
    extrapolated: callers clip). Returns position, velocity and acceleration at ``t``.
    """
    T = duration
    d = y1 - y0
    c0, c1, c2 = y0, v0, 0.5 * a0
    c3 = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * d - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5)
    pos = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    vel = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
    acc = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
    return pos, vel, acc


def _quintic_coefficients(T, y0, v0, a0, y1, v1, a1) -> np.ndarray:
    """Coefficients (N, 6, n_dof) of :func:`quintic` for rows of boundary values (N, n_dof)."""
    d = y1 - y0
    c3 = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3)
    c4 = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4)
    c5 = (12 * d - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5)
    return np.stack([y0, v0, 0.5 * a0, c3, c4, c5], axis=1)


def polyval(coefficients: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Evaluate rows of polynomials (N, P, n_dof) at times (N, T): returns (N, T, n_dof)."""
    out = np.broadcast_to(coefficients[:, -1:, :], (t.shape[0], t.shape[1], coefficients.shape[2]))
    out = out.copy()
    tt = t[..., None]
    for k in range(coefficients.shape[1] - 2, -1, -1):  # Horner, over the 6 coefficients
        out *= tt
        out += coefficients[:, k : k + 1, :]
    return out


def derivative(coefficients: np.ndarray) -> np.ndarray:
    """Coefficients of the time derivative (same shape, highest power zero)."""
    p = coefficients.shape[1]
    out = np.zeros_like(coefficients)
    out[:, :-1] = coefficients[:, 1:] * np.arange(1, p)[None, :, None]
    return out


@dataclass(frozen=True)
class StrikingDMP:
    """A joint-space striking DMP with final velocity (shape parameters only).

    The hitting configuration and time are arguments of :meth:`trajectory`, so one shape serves
    every primitive and every generalised (shifted) hitting configuration.

    Attributes:
        weights: Forcing-term weights (n_basis, n_dof), in rad (normalised time). Zero weights
            give the pure moving-goal primitive (the quintic of Mülling et al. 2013).
        alpha: Gain of the transformation system (critically damped with ``beta = alpha / 4``).
        alpha_x: Decay rate of the canonical system (phase ``x = exp(-alpha_x t / T)``).
    """

    weights: np.ndarray = field(default_factory=lambda: np.zeros((10, 7)))
    alpha: float = 25.0
    alpha_x: float = 3.0

    @property
    def beta(self) -> float:
        """Spring constant of the transformation system (critical damping)."""
        return self.alpha / 4.0

    def _basis(self, x: np.ndarray) -> np.ndarray:
        n = self.weights.shape[0]
        centers = np.exp(-self.alpha_x * np.linspace(0.0, 1.0, n))
        widths = n**1.5 / centers / self.alpha_x
        psi = np.exp(-widths * (x[:, None] - centers[None, :]) ** 2)
        return psi * x[:, None] / psi.sum(axis=1, keepdims=True)

    def forcing(self, s: np.ndarray) -> np.ndarray:
        """The forcing term f (len(s), n_dof) at normalised times ``s = t / T``."""
        x = np.exp(-self.alpha_x * np.asarray(s, dtype=float))
        return self._basis(x) @ self.weights

    def forcing_response(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The response r, r', r'' (_GRID, n_dof) to the forcing term from rest on s in [0, 1].

        Integrated with the exact discretisation of the linear second-order system over each
        grid interval (forcing held at its interval mean), accurate to about 1e-6 rad.
        """
        n_dof = self.weights.shape[1]
        s = np.linspace(0.0, 1.0, _GRID)
        if not np.any(self.weights):
            zero = np.zeros((_GRID, n_dof))
            return zero, zero.copy(), zero.copy()
        h = s[1] - s[0]
        a = np.array([[0.0, 1.0], [-self.alpha * self.beta, -self.alpha]])
        from scipy.linalg import expm

        big = np.zeros((3, 3))
        big[:2, :2] = a * h
        big[1, 2] = h
        e = expm(big)
        phi, gam = e[:2, :2], e[:2, 2]
        f = self.forcing(s)
        state = np.zeros((2, n_dof))
        r = np.zeros((_GRID, n_dof))
        rd = np.zeros((_GRID, n_dof))
        for k in range(1, _GRID):  # once per primitive shape, not per episode
            state = phi @ state + np.outer(gam, 0.5 * (f[k - 1] + f[k]))
            r[k], rd[k] = state
        rdd = -self.alpha * self.beta * r - self.alpha * rd + f
        return r, rd, rdd

    def coefficients(
        self,
        q_start: np.ndarray,
        q_hit: np.ndarray,
        qd_hit: np.ndarray,
        hitting_time: np.ndarray,
        q_end: np.ndarray,
        return_time: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Polynomial coefficients (N, 6, n_dof) of the two phases, lowest power first.

        Phase 1 (``0 <= t <= T``) is the moving goal ``g``; the trajectory is ``g + r(t / T)``
        with the forcing response ``r`` (zero for zero weights). Phase 2 is the return in
        ``t - T``. :meth:`trajectory` evaluates them; the controller builds servo targets from
        them without sampling ``q``, ``qd`` and ``qdd`` separately.
        """
        q_hit = np.atleast_2d(np.asarray(q_hit, dtype=float))
        n, n_dof = q_hit.shape
        q_start = np.broadcast_to(np.asarray(q_start, dtype=float), (n, n_dof))
        qd_hit = np.broadcast_to(np.asarray(qd_hit, dtype=float), (n, n_dof))
        q_end = np.broadcast_to(np.asarray(q_end, dtype=float), (n, n_dof))
        big_t = np.broadcast_to(np.asarray(hitting_time, dtype=float), (n,))[:, None]
        r, rd, rdd = self.forcing_response()
        zeros = np.zeros((n, n_dof))
        c1 = _quintic_coefficients(
            big_t, q_start, zeros, zeros, q_hit - r[-1], qd_hit - rd[-1] / big_t,
            zeros - rdd[-1] / big_t**2,
        )  # fmt: skip
        c2 = _quintic_coefficients(
            np.full((n, 1), float(return_time)), q_hit, qd_hit, zeros, q_end, zeros, zeros
        )
        return c1, c2

    def trajectory(
        self,
        t: np.ndarray,
        q_start: np.ndarray,
        q_hit: np.ndarray,
        qd_hit: np.ndarray,
        hitting_time: np.ndarray,
        q_end: np.ndarray,
        return_time: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions, velocities and accelerations of a batch of strokes.

        The stroke starts at rest at ``q_start`` at ``t = 0`` (before that it holds still),
        reaches ``(q_hit, qd_hit)`` at ``hitting_time``, then returns to ``q_end`` at rest by
        ``hitting_time + return_time`` and holds it.

        Args:
            t: Times (T,) or (N, T) since the start of the movement.
            q_start: Start configurations (N, n_dof) (or (n_dof,)).
            q_hit: Hitting configurations (N, n_dof).
            qd_hit: Joint velocities at the hit (N, n_dof).
            hitting_time: Movement durations up to the hit (N,) or scalar, > 0.
            q_end: Rest configurations after the return (N, n_dof).
            return_time: Duration of follow-through and return (s), > 0.

        Returns:
            ``(q, qd, qdd)``, each (N, T, n_dof).
        """
        q_hit = np.atleast_2d(np.asarray(q_hit, dtype=float))
        n = q_hit.shape[0]
        n_dof = q_hit.shape[1]
        q_start = np.broadcast_to(np.asarray(q_start, dtype=float), (n, n_dof))
        qd_hit = np.broadcast_to(np.asarray(qd_hit, dtype=float), (n, n_dof))
        q_end = np.broadcast_to(np.asarray(q_end, dtype=float), (n, n_dof))
        big_t = np.broadcast_to(np.asarray(hitting_time, dtype=float), (n,))
        if np.any(big_t <= 0) or return_time <= 0:
            raise ValueError("hitting_time and return_time must be positive")
        t = np.broadcast_to(np.asarray(t, dtype=float), (n, np.shape(t)[-1]))
        tt = big_t[:, None, None]
        # forcing response in normalised time and its end values
        r, rd, rdd = self.forcing_response()
        s = np.clip(t / big_t[:, None], 0.0, 1.0)
        pos = s * (_GRID - 1)
        i0 = np.minimum(pos.astype(int), _GRID - 2)
        w = (pos - i0)[..., None]
        r_t = (1 - w) * r[i0] + w * r[i0 + 1]
        rd_t = ((1 - w) * rd[i0] + w * rd[i0 + 1]) / tt
        rdd_t = ((1 - w) * rdd[i0] + w * rdd[i0 + 1]) / tt**2
        # moving goal: from the start at rest to the corrected end conditions
        zeros = np.zeros_like(q_hit)
        g1 = q_hit - r[-1]
        gd1 = qd_hit - rd[-1] / big_t[:, None]
        gdd1 = -rdd[-1] / big_t[:, None] ** 2 + zeros
        tc = np.clip(t, 0.0, big_t[:, None])[..., None]
        g, gd, gdd = quintic(
            tc, tt, q_start[:, None], zeros[:, None], zeros[:, None], g1[:, None], gd1[:, None],
            gdd1[:, None],
        )  # fmt: skip
        before = (t < 0)[..., None]
        q1 = np.where(before, q_start[:, None], g + r_t)
        qd1 = np.where(before, 0.0, gd + rd_t)
        qdd1 = np.where(before, 0.0, gdd + rdd_t)
        # follow-through and return: continuous in position, velocity, acceleration (0 at T)
        tr = np.clip(t - big_t[:, None], 0.0, return_time)[..., None]
        q2, qd2, qdd2 = quintic(
            tr, return_time, q_hit[:, None], qd_hit[:, None], zeros[:, None], q_end[:, None],
            zeros[:, None], zeros[:, None],
        )  # fmt: skip
        after = (t > big_t[:, None])[..., None]
        holding = (t > big_t[:, None] + return_time)[..., None]
        q = np.where(after, q2, q1)
        qd = np.where(after, np.where(holding, 0.0, qd2), qd1)
        qdd = np.where(after, np.where(holding, 0.0, qdd2), qdd1)
        return q, qd, qdd

    def integrate(
        self,
        q_start: np.ndarray,
        q_hit: np.ndarray,
        qd_hit: np.ndarray,
        hitting_time: float,
        dt: float = 1e-4,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference: integrate the DMP's differential equations numerically up to the hit.

        Semi-implicit Euler on the transformation system with the corrected moving goal, for
        checking the closed form of :meth:`trajectory` (tests), not for the hot path.

        Returns:
            ``(t, q, qd)``: times (K,), positions and velocities (K, n_dof).
        """
        q_hit = np.asarray(q_hit, dtype=float)
        qd_hit = np.asarray(qd_hit, dtype=float)
        q_start = np.asarray(q_start, dtype=float)
        big_t = float(hitting_time)
        r, rd, rdd = self.forcing_response()
        zeros = np.zeros_like(q_hit)
        g1, gd1, gdd1 = q_hit - r[-1], qd_hit - rd[-1] / big_t, -rdd[-1] / big_t**2
        steps = int(round(big_t / dt))
        ts = np.linspace(0.0, big_t, steps + 1)
        g, gd, gdd = quintic(ts[:, None], big_t, q_start, zeros, zeros, g1, gd1, gdd1 + zeros)
        f = self.forcing(ts / big_t) / big_t**2
        y = q_start.copy()
        yd = np.zeros_like(y)
        ys, yds = [y.copy()], [yd.copy()]
        a, b = self.alpha / big_t, self.beta / big_t
        for k in range(steps):
            ydd = a * (b * (g[k] - y) + gd[k] - yd) + gdd[k] + f[k]
            yd = yd + dt * ydd
            y = y + dt * yd
            ys.append(y.copy())
            yds.append(yd.copy())
        return ts, np.array(ys), np.array(yds)
