"""Offscreen pictures of the scene with MuJoCo's renderer (EGL by default: no display needed)."""

from __future__ import annotations

import os

import mujoco
import numpy as np

from tabletennis.physics import scene
from tabletennis.physics.balls import initial_ball_states
from tabletennis.physics.constants import TIMESTEP
from tabletennis.stimulus.launcher import launch_balls


def render_scene(
    width: int = 1280, height: int = 720, seed: int = 0, time: float = 0.45
) -> np.ndarray:
    """Render the scene with a serve in flight; returns the RGB image (height, width, 3)."""
    model = scene.load_model("scene")
    model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(height, model.vis.global_.offheight)
    data = mujoco.MjData(model)
    ball = launch_balls("default", 1, seed)
    mujoco.mj_setState(
        model, data, initial_ball_states(model, ball)[0], mujoco.mjtState.mjSTATE_FULLPHYSICS
    )
    data.ctrl[:] = scene.home_ctrl(model)
    mujoco.mj_step(model, data, nstep=round(time / TIMESTEP))
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.35, 0.0, 0.9)
    camera.distance = 3.4
    camera.azimuth = 145.0
    camera.elevation = -22.0
    return _render_offscreen(model, data, camera, width, height)


def _gl_context(width: int, height: int):
    """An offscreen OpenGL context of the backend named by MUJOCO_GL (default EGL).

    Chosen here rather than through ``mujoco.Renderer``, whose backend is fixed when mujoco is
    first imported (GLFW, which needs a display, unless MUJOCO_GL was set before).
    """
    backend = os.environ.get("MUJOCO_GL", "egl").lower() or "egl"
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext(width, height)


def _render_offscreen(
    model: mujoco.MjModel, data: mujoco.MjData, camera: mujoco.MjvCamera, width: int, height: int
) -> np.ndarray:
    context = _gl_context(width, height)
    context.make_current()
    try:
        scene = mujoco.MjvScene(model, maxgeom=2000)
        mujoco.mjv_updateScene(
            model,
            data,
            mujoco.MjvOption(),
            mujoco.MjvPerturb(),
            camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            scene,
        )
        render_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        try:
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, render_context)
            viewport = mujoco.MjrRect(0, 0, width, height)
            mujoco.mjr_render(viewport, scene, render_context)
            rgb = np.empty((height, width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(rgb, None, viewport, render_context)
        finally:
            render_context.free()
    finally:
        context.free()
    return np.flipud(rgb).copy()
