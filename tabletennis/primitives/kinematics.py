"""Forward and inverse kinematics of the arm's paddle with MuJoCo Jacobians.

The task of a stroke is the paddle centre's position, the blade normal (the site's z axis, or
its negative for the backhand face) and the paddle's velocity at the hit. Inverse kinematics
is damped least squares on MuJoCo's site Jacobians (``mj_jacSite``), with joint limits as box
constraints and a posture term in the null space; joint velocities come from the 6-D Jacobian's
pseudo-inverse (paddle velocity given, no paddle rotation at the hit).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from tabletennis.physics.arm import HOME_QPOS, JOINT_LIMITS, N_JOINTS, PADDLE_SITE, arm_model


@dataclass(frozen=True)
class PaddlePose:
    """Paddle centre position (3,), blade normal (3,, the site's z axis) and rotation (3, 3)."""

    position: np.ndarray
    normal: np.ndarray
    rotation: np.ndarray


@dataclass(frozen=True)
class IKResult:
    """The outcome of :func:`solve_ik`.

    Attributes:
        q: Joint angles (7,) within the joint limits.
        success: Whether both errors are within the tolerances.
        position_error: Distance (m) of the paddle centre from the target.
        normal_error: Angle (rad) between the paddle normal and the target normal.
        iterations: Iterations used (of the best restart).
    """

    q: np.ndarray
    success: bool
    position_error: float
    normal_error: float
    iterations: int


class _Kin:
    """A private MjData on the arm model for kinematics queries."""

    def __init__(self, model: mujoco.MjModel | None = None) -> None:
        self.model = arm_model() if model is None else model
        self.data = mujoco.MjData(self.model)
        self.site = self.model.site(PADDLE_SITE).id
        self.jacp = np.zeros((3, self.model.nv))
        self.jacr = np.zeros((3, self.model.nv))

    def update(self, q: np.ndarray) -> None:
        self.data.qpos[:N_JOINTS] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        rot = self.data.site_xmat[self.site].reshape(3, 3)
        return self.data.site_xpos[self.site].copy(), rot.copy()

    def jacobian(self) -> tuple[np.ndarray, np.ndarray]:
        mujoco.mj_jacSite(self.model, self.data, self.jacp, self.jacr, self.site)
        return self.jacp[:, :N_JOINTS].copy(), self.jacr[:, :N_JOINTS].copy()


# One per thread: threads that plan strokes side by side must not share the MjData.
_THREAD = threading.local()


def _kin() -> _Kin:
    kin = getattr(_THREAD, "kin", None)
    if kin is None:
        kin = _THREAD.kin = _Kin()
    return kin


def paddle_pose(q: np.ndarray) -> PaddlePose:
    """Forward kinematics: the paddle centre's pose for joint angles ``q`` (7,)."""
    kin = _kin()
    kin.update(np.asarray(q, dtype=float))
    pos, rot = kin.pose()
    return PaddlePose(position=pos, normal=rot[:, 2].copy(), rotation=rot)


def paddle_jacobian(q: np.ndarray) -> np.ndarray:
    """The paddle centre's 6×7 Jacobian (rows: linear velocity, then angular velocity)."""
    kin = _kin()
    kin.update(np.asarray(q, dtype=float))
    jp, jr = kin.jacobian()
    return np.vstack([jp, jr])


def paddle_velocity(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paddle centre's linear (3,) and angular (3,) velocity for joint state ``(q, qd)``."""
    jac = paddle_jacobian(q)
    twist = jac @ np.asarray(qd, dtype=float)
    return twist[:3], twist[3:]


#: The identity of joint space; its corners are those of the task space (3 and 6 rows).
_EYE = np.eye(N_JOINTS)


def joint_velocity(q: np.ndarray, linear_velocity: np.ndarray, damping: float = 1e-6) -> np.ndarray:
    """Joint velocities (7,) that move the paddle centre at ``linear_velocity`` without rotating.

    The minimum-norm solution of ``J qd = (v, 0)`` (damped least squares with a tiny damping).
    """
    jac = paddle_jacobian(q)
    twist = np.concatenate([np.asarray(linear_velocity, dtype=float), np.zeros(3)])
    return jac.T @ np.linalg.solve(jac @ jac.T + damping * _EYE[:6, :6], twist)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two 3-vectors as ``np.cross`` computes it, bit for bit, without its overhead."""
    x, y, z = a
    return np.array([y * b[2] - z * b[1], z * b[0] - x * b[2], x * b[1] - y * b[0]])


@dataclass(frozen=True)
class IKSettings:
    """The damped-least-squares solver's search budget, gains and tolerances.

    Attributes:
        restarts: Extra random starts of :func:`solve_ik` if the first does not succeed.
        seed: Seed of the random restarts.
        max_iterations: Iterations per start.
        damping: Damping of the least-squares steps.
        posture_gain: Gain of the null-space pull towards the rest posture (0: none).
        position_tolerance: Success tolerance of :func:`solve_ik` on the position (m).
        normal_tolerance: Success tolerance of :func:`solve_ik` on the normal's angle (rad).
        stop_position: A start stops iterating once the position error (m) is below this...
        stop_angle: ...and the normal's angle error (rad) below this.
    """

    restarts: int = 8
    seed: int = 0
    max_iterations: int = 200
    damping: float = 1e-3
    posture_gain: float = 0.05
    position_tolerance: float = 1e-3
    normal_tolerance: float = 1e-2
    stop_position: float = 1e-5
    stop_angle: float = 1e-4


def _ik_once(
    kin: _Kin,
    target_position: np.ndarray,
    target_normal: np.ndarray,
    q0: np.ndarray,
    rest: np.ndarray,
    settings: IKSettings,
) -> tuple[np.ndarray, float, float, int]:
    """One damped-least-squares descent from ``q0``: joint angles, both errors, iterations."""
    low, high = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
    damping, posture_gain = settings.damping, settings.posture_gain
    q = np.clip(q0, low, high)
    it = 0
    for it in range(1, settings.max_iterations + 1):  # noqa: B007 - iteration count is reported
        kin.update(q)
        pos, rot = kin.pose()
        normal = rot[:, 2]
        e_pos = target_position - pos
        e_rot = _cross(normal, target_normal)  # axis * sin(angle) turning normal to target
        cos = float(np.clip(normal @ target_normal, -1.0, 1.0))
        if cos < 0:  # more than 90 degrees off: turn at full rate about a valid axis
            norm = np.linalg.norm(e_rot)
            axis = e_rot / norm if norm > 1e-9 else _cross(normal, _EYE[0])
            e_rot = axis / max(np.linalg.norm(axis), 1e-12)
        jp, jr = kin.jacobian()
        proj = _EYE[:3, :3] - np.outer(normal, normal)  # rotation about the normal is free
        jac = np.vstack([jp, proj @ jr])
        err = np.concatenate([e_pos, proj @ e_rot])
        if np.linalg.norm(e_pos) < settings.stop_position and np.arccos(cos) < settings.stop_angle:
            break
        jjt = jac @ jac.T + damping * _EYE[:6, :6]
        dq = jac.T @ np.linalg.solve(jjt, err)
        if posture_gain:  # posture in the null space of the task (a zero pull adds zeros)
            null = _EYE - jac.T @ np.linalg.solve(jjt, jac)
            dq += null @ (posture_gain * (rest - q))
        step = np.max(np.abs(dq))
        if step > 0.3:
            dq *= 0.3 / step
        q = np.clip(q + dq, low, high)
    kin.update(q)
    pos, rot = kin.pose()
    pos_err = float(np.linalg.norm(target_position - pos))
    ang_err = float(np.arccos(np.clip(rot[:, 2] @ target_normal, -1.0, 1.0)))
    return q, pos_err, ang_err, it


def refine_ik(
    target_position: np.ndarray,
    target_normal: np.ndarray,
    q0: np.ndarray,
    *,
    iterations: int = 25,
    damping: float = 1e-4,
    position_tolerance: float = 3e-4,
    angle_tolerance: float = 2e-3,
) -> tuple[np.ndarray, float, float]:
    """One damped-least-squares solve from ``q0``, without restarts or posture pull.

    For adapting a known solution to a nearby target (the primitives' generalisation): fast,
    deterministic, and it stays on the branch of ``q0``.

    Args:
        target_position: Paddle centre (3,) in the world frame.
        target_normal: Unit direction (3,) of the site's z axis.
        q0: Start (7,), e.g. the primitive's own hitting configuration.
        iterations: Maximum iterations.
        damping: Damping of the least-squares steps.
        position_tolerance: Stop once the position error (m) is below this...
        angle_tolerance: ...and the normal's angle error (rad) below this.

    Returns:
        The joint angles (7,), the position error (m) and the normal's angle error (rad).
    """
    settings = IKSettings(
        max_iterations=iterations,
        damping=damping,
        posture_gain=0.0,
        stop_position=position_tolerance,
        stop_angle=angle_tolerance,
    )
    q, pos_err, ang_err, _ = _ik_once(_kin(), target_position, target_normal, q0, q0, settings)
    return q, pos_err, ang_err


def mass_matrices(q: np.ndarray) -> np.ndarray:
    """Joint-space inertia matrices (N, 7, 7) (armature included) at configurations (N, 7)."""
    kin = _kin()
    out = np.empty((q.shape[0], N_JOINTS, N_JOINTS))
    full = np.zeros((kin.model.nv, kin.model.nv))
    for k in range(q.shape[0]):  # one MuJoCo call per configuration
        kin.update(q[k])
        mujoco.mj_crb(kin.model, kin.data)
        mujoco.mj_fullM(kin.model, kin.data, full)
        out[k] = full[:N_JOINTS, :N_JOINTS]
    return out


def solve_ik(
    target_position: np.ndarray,
    target_normal: np.ndarray,
    q0: np.ndarray | None = None,
    *,
    rest: np.ndarray | None = None,
    settings: IKSettings = IKSettings(),
) -> IKResult:
    """Joint angles that put the paddle centre at a position with its normal along a direction.

    Damped least squares with MuJoCo's site Jacobians, joint limits enforced by clipping, a
    null-space pull towards ``rest``; if the first start does not converge, seeded random
    restarts within the joint limits are tried and the best solution is returned.

    Args:
        target_position: Paddle centre (3,) in the world frame.
        target_normal: Desired direction (3,) of the site's z axis (normalised here). For a
            backhand pass the negated face normal.
        q0: Initial guess (7,); default the home posture.
        rest: Null-space posture (7,); default ``q0``.
        settings: Restarts, their seed, iterations, gains and tolerances.

    Returns:
        The :class:`IKResult` of the best start.
    """
    kin = _kin()
    target_position = np.asarray(target_position, dtype=float)
    target_normal = np.asarray(target_normal, dtype=float)
    target_normal = target_normal / np.linalg.norm(target_normal)
    q0 = HOME_QPOS.copy() if q0 is None else np.asarray(q0, dtype=float)
    rest = q0 if rest is None else np.asarray(rest, dtype=float)
    polish = replace(settings, posture_gain=0.0)
    tolerances = settings.position_tolerance, settings.normal_tolerance
    rng = np.random.default_rng(settings.seed)
    best = None
    for attempt in range(settings.restarts + 1):
        start = q0 if attempt == 0 else rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        q, pe, ne, it = _ik_once(kin, target_position, target_normal, start, rest, settings)
        if settings.posture_gain > 0 and not (pe < tolerances[0] and ne < tolerances[1]):
            # polish without the posture pull, which can stall the last millimetres
            q, pe, ne, it2 = _ik_once(kin, target_position, target_normal, q, rest, polish)
            it += it2
        score = pe + 0.1 * ne
        if best is None or score < best[0]:
            best = (score, q, pe, ne, it)
        if pe < tolerances[0] and ne < tolerances[1]:
            break
    _, q, pe, ne, it = best
    ok = pe < tolerances[0] and ne < tolerances[1]
    return IKResult(q=q, success=bool(ok), position_error=pe, normal_error=ne, iterations=it)
