"""The scene's ball-paddle contact, measured: short free-paddle rollouts and a fitted response.

The aiming of a return needs to know what the blade does to the ball: how much of the normal
speed it gives back, and how friction trades the ball's velocity along the blade against its
spin. Rather than assume a law, ``measure_paddle_contact`` shoots balls with random velocities
and spins at the free paddle of ``paddle_scene.xml`` (the same blade geom, contact pair and
options as on the arm) moving along its normal, and reads the ball's velocity and spin just
after it leaves the blade. ``fit_paddle_response`` fits a linear, isotropic response in the
blade's frame to those rollouts (least squares):

- normal: ``u'_n = -e(|u_n|) u_n`` with ``u = v - v_paddle`` the velocity relative to the
  blade and ``e`` linear in the impact speed;
- along the blade: ``u'_t = a u_t + b S`` and ``S' = c u_t + d S``, with ``S = r n x omega``
  the surface speed that the spin gives the contact point (r: ball radius, n: blade normal);
- about the normal: ``omega'_n = f omega_n``.

``paddle_response(physics)`` is that fit for a profile, measured once per process (about two
seconds) from a fixed seed, so the aiming follows the scene's contact whatever its parameters;
``aiming_model(physics)`` joins it to the profile's flight model for the stroke planner.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from tabletennis.physics.balls import world_spin
from tabletennis.physics.constants import BALL_RADIUS
from tabletennis.physics.flight import AimingModel
from tabletennis.physics.paddle_response import PaddleResponse
from tabletennis.physics.profiles import DEFAULT_PROFILE, get_profile
from tabletennis.physics.scene import ball_state_indices, home_state, load_model

#: Where the free paddle is put for the rollouts: far above the table, away from everything.
_PADDLE_AT = np.array([3.0, 0.0, 2.5])
_PADDLE_JOINTS = ("px", "py", "pz", "yaw", "pitch", "roll")
#: Gap (m) between the ball and the blade's face at the rollout's start.
_GAP = 0.004
#: Steps simulated per rollout, and how many steps after the ball leaves the blade it is read.
_STEPS, _AFTER = 40, 2


@dataclass(frozen=True)
class ContactSamples:
    """Measured ball-blade contacts (arrays over the rollouts).

    Attributes:
        normal: Blade normals (N, 3).
        paddle_velocity: Blade velocities (N, 3) (along the normal).
        velocity_in: Ball velocities (N, 3) before the contact.
        spin_in: Ball spins (N, 3) before the contact.
        velocity_out: Ball velocities (N, 3) after it (NaN where the ball never left the blade).
        spin_out: Ball spins (N, 3) after it (world frame).
    """

    normal: np.ndarray
    paddle_velocity: np.ndarray
    velocity_in: np.ndarray
    spin_in: np.ndarray
    velocity_out: np.ndarray
    spin_out: np.ndarray


def measure_paddle_contact(
    count: int = 400, seed: int = 0, physics: str = DEFAULT_PROFILE
) -> ContactSamples:
    """Shoot ``count`` random balls at the free paddle and measure them after the contact.

    Blade orientations are random; the blade moves along its normal at 0-4 m/s; the ball meets
    the blade's centre at a relative normal speed of 2-12 m/s, with up to 4 m/s along the blade
    and up to 150 rad/s of spin about a random axis (the ranges of returns and real balls).
    """
    model = load_model("paddle_scene", get_profile(physics))
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION  # the paddle coasts
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    joints = np.array([model.joint(name).qposadr[0] for name in _PADDLE_JOINTS])
    dofs = np.array([model.joint(name).dofadr[0] for name in _PADDLE_JOINTS])
    ball_q, ball_v = ball_state_indices(model)
    site = model.site("paddle_center").id
    half_thickness = float(model.geom("paddle_blade").size[1])
    states = np.repeat(home_state(model)[None], count, axis=0)
    qpos = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME) + np.arange(model.nq)
    qvel = qpos[-1] + 1 + np.arange(model.nv)
    normal = np.empty((count, 3))
    paddle_v = np.empty((count, 3))
    v_in = np.empty((count, 3))
    angles = rng.uniform(-np.pi, np.pi, size=(count, 3))
    paddle_speed = rng.uniform(0.0, 4.0, count)
    normal_speed = rng.uniform(2.0, 12.0, count)
    along = rng.uniform(0.0, 4.0, count)
    heading = rng.uniform(0.0, 2 * np.pi, count)
    axis = rng.normal(size=(count, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    spin = axis * rng.uniform(0.0, 150.0, (count, 1))
    for k in range(count):
        data.qpos[:] = states[k, qpos]
        data.qpos[joints[:3]] = _PADDLE_AT
        data.qpos[joints[3:]] = angles[k]
        mujoco.mj_kinematics(model, data)
        n = data.site_xmat[site].reshape(3, 3)[:, 2].copy()
        e1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        tangential = along[k] * (np.cos(heading[k]) * e1 + np.sin(heading[k]) * e2)
        u = -normal_speed[k] * n + tangential  # relative to the blade
        centre = data.site_xpos[site]
        lead = _GAP / normal_speed[k]  # s until the ball reaches the face
        ball = centre + (BALL_RADIUS + half_thickness + _GAP) * n - tangential * lead
        normal[k], paddle_v[k] = n, paddle_speed[k] * n
        v_in[k] = paddle_v[k] + u
        states[k, qpos] = data.qpos
        states[k, ball_q[:3]] = ball
        states[k, ball_q[3:]] = (1.0, 0.0, 0.0, 0.0)
        states[k, ball_v[:3]] = v_in[k]
        states[k, ball_v[3:]] = spin[k]
        states[k, qvel[dofs[:3]]] = paddle_v[k]
        states[k, qvel[dofs[3:]]] = 0.0
    control = np.zeros((count, _STEPS, model.nu))
    traj, sensors = rollout.rollout(model, data, states, control)
    touch = sensors[:, :, model.sensor("ball_paddle").adr[0]] > 0  # (N, T)
    touched = touch.any(axis=1)
    last = _STEPS - 1 - np.argmax(touch[:, ::-1], axis=1)
    row = np.minimum(last + _AFTER, _STEPS - 1)
    after = traj[np.arange(count), row]
    left = touched & (last + _AFTER < _STEPS)
    quat = after[:, ball_q[3:]]
    v_out = np.where(left[:, None], after[:, ball_v[:3]], np.nan)
    w_out = np.where(left[:, None], world_spin(quat, after[:, ball_v[3:]]), np.nan)
    return ContactSamples(normal, paddle_v, v_in, spin, v_out, w_out)


def fit_paddle_response(samples: ContactSamples) -> PaddleResponse:
    """The least-squares :class:`PaddleResponse` of measured contacts (rows with NaN dropped)."""
    ok = np.isfinite(samples.velocity_out).all(axis=1) & np.isfinite(samples.spin_out).all(axis=1)
    n = samples.normal[ok]
    vp = samples.paddle_velocity[ok]
    u = samples.velocity_in[ok] - vp
    u2 = samples.velocity_out[ok] - vp
    w, w2 = samples.spin_in[ok], samples.spin_out[ok]
    u_n = np.sum(u * n, axis=1)
    u2_n = np.sum(u2 * n, axis=1)
    u_t = u - u_n[:, None] * n
    u2_t = u2 - u2_n[:, None] * n
    s, s2 = BALL_RADIUS * np.cross(n, w), BALL_RADIUS * np.cross(n, w2)
    e0, e1 = np.linalg.lstsq(
        np.column_stack([np.ones_like(u_n), np.abs(u_n)]), -u2_n / u_n, rcond=None
    )[0]
    design = np.column_stack([u_t.ravel(), s.ravel()])
    a, b = np.linalg.lstsq(design, u2_t.ravel(), rcond=None)[0]
    c, d = np.linalg.lstsq(design, s2.ravel(), rcond=None)[0]
    w_n, w2_n = np.sum(w * n, axis=1), np.sum(w2 * n, axis=1)
    f = float(np.dot(w_n, w2_n) / max(np.dot(w_n, w_n), 1e-12))
    fitted = PaddleResponse((float(e0), float(e1)), float(a), float(b), float(c), float(d), f)
    v_fit, _ = fitted.outgoing(n, vp, samples.velocity_in[ok], w)
    residual = float(np.sqrt(np.mean(np.sum((v_fit - samples.velocity_out[ok]) ** 2, axis=1))))
    return PaddleResponse(fitted.restitution, fitted.kept, fitted.spin_to_velocity,
                          fitted.velocity_to_spin, fitted.spin_kept, fitted.normal_spin_kept,
                          residual)  # fmt: skip


@functools.cache
def paddle_response(physics: str = DEFAULT_PROFILE) -> PaddleResponse:
    """The fitted ball-blade response of a profile's scene (measured once, seed 0)."""
    return fit_paddle_response(measure_paddle_contact(physics=get_profile(physics).name))


@functools.cache
def aiming_model(physics: str = DEFAULT_PROFILE) -> AimingModel:
    """What the stroke planner aims returns with: the profile's flight and measured contact."""
    profile = get_profile(physics)
    return AimingModel(profile.flight, contact=paddle_response(profile.name))
