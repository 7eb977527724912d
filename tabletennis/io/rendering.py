"""Offscreen pictures and videos of the scene with MuJoCo's renderer (EGL: no display needed).

``OffscreenRenderer`` keeps one OpenGL context and MuJoCo render context for many frames (a
video, or an environment's ``render()``); ``render_scene`` is one picture of a serve in flight;
``write_episode_video`` turns recorded physics states into an MP4 at real-time speed with each
episode's outcome written on its frames (encoded by imageio's ffmpeg plugin, the optional
``[video]`` extra, written atomically through ``tabletennis.base.files.atomic_output``).

The backend is the one ``MUJOCO_GL`` names (default ``egl``; ``osmesa`` needs the system's
libOSMesa). EGL needs ``libEGL.so.1`` and a driver: on Debian ``libegl1`` with Mesa's
``libegl-mesa0`` (software rendering through llvmpipe where there is no GPU);
``rendering_unavailable()`` says why rendering cannot work here, or returns None.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from tabletennis.base.files import atomic_output
from tabletennis.physics import scene
from tabletennis.physics.balls import initial_ball_states
from tabletennis.physics.constants import TIMESTEP
from tabletennis.stimulus.launcher import launch_balls

#: Frames per second of the videos (real time: one second of simulation per second of video).
VIDEO_FPS = 30
#: Seconds each episode's last frame is held in a video, so that its outcome can be read.
VIDEO_HOLD = 0.5


@dataclass(frozen=True)
class VideoFormat:
    """The size and frame rate of a video.

    Attributes:
        width: Frame width (pixels).
        height: Frame height (pixels).
        fps: Frames per second.
    """

    width: int = 640
    height: int = 360
    fps: float = VIDEO_FPS


#: 640 x 360 at ``VIDEO_FPS``.
DEFAULT_VIDEO = VideoFormat()

#: Colours (RGB) of the outcome text: a return, anything else.
_RETURN_COLOUR = (60, 220, 90)
_FAIL_COLOUR = (240, 80, 60)


def default_camera() -> mujoco.MjvCamera:
    """A free camera behind and beside the robot that shows the table, the arm and the paddle."""
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (0.35, 0.0, 0.9)
    camera.distance = 3.4
    camera.azimuth = 145.0
    camera.elevation = -22.0
    return camera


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


@functools.lru_cache(maxsize=1)
def rendering_unavailable() -> str | None:
    """Why offscreen rendering cannot work on this machine, or None when it can.

    Tries to make a 16×16 context of the ``MUJOCO_GL`` backend once per process.
    """
    try:
        context = _gl_context(16, 16)
    except Exception as exc:  # ImportError (no libEGL), RuntimeError (no display / driver)
        backend = os.environ.get("MUJOCO_GL", "egl")
        return (
            f"MuJoCo cannot create an offscreen {backend} context ({type(exc).__name__}: {exc}); "
            "on Debian install libegl1 and libegl-mesa0 (apt-get install libegl1 libegl-mesa0)"
        )
    context.free()
    return None


class OffscreenRenderer:
    """Renders frames of one model offscreen; reuse it for many frames, then ``close`` it.

    Args:
        model: the MuJoCo model (its offscreen buffer is enlarged to the frame size if needed).
        width: frame width in pixels.
        height: frame height in pixels.
        camera: the camera (default ``default_camera()``).
        high_quality: shadows, reflections and 4× multisampling (about ten times slower with
            software rendering: ~1 s instead of ~0.1 s for a 640×360 frame on llvmpipe).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 640,
        height: int = 360,
        camera: mujoco.MjvCamera | None = None,
        high_quality: bool = False,
    ) -> None:
        model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
        model.vis.global_.offheight = max(height, model.vis.global_.offheight)
        self.model = model
        self.width = int(width)
        self.height = int(height)
        self.camera = camera if camera is not None else default_camera()
        self._data = mujoco.MjData(model)
        self._context = _gl_context(self.width, self.height)
        self._context.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = high_quality
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = high_quality
        if not high_quality:
            model.vis.quality.offsamples = 0  # read when the render context is made
        self._option = mujoco.MjvOption()
        self._render_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._render_context)
        self._viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The RGB frame (height, width, 3) of ``data`` (its kinematics must be current)."""
        if self._context is None:
            raise RuntimeError("the renderer is closed")
        self._context.make_current()
        mujoco.mjv_updateScene(
            self.model,
            data,
            self._option,
            mujoco.MjvPerturb(),
            self.camera,
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        mujoco.mjr_render(self._viewport, self._scene, self._render_context)
        mujoco.mjr_readPixels(self._rgb, None, self._viewport, self._render_context)
        return np.flipud(self._rgb).copy()

    def render_state(self, state: np.ndarray) -> np.ndarray:
        """The frame of a full physics state (``mjSTATE_FULLPHYSICS``)."""
        mujoco.mj_setState(self.model, self._data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.model, self._data)
        return self.render(self._data)

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._context is not None:
            self._context.make_current()
            self._render_context.free()
            self._context.free()
            self._context = None

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_scene(
    width: int = 1280, height: int = 720, seed: int = 0, time: float = 0.45
) -> np.ndarray:
    """Render the scene with a serve in flight; returns the RGB image (height, width, 3)."""
    model = scene.load_model("scene")
    data = mujoco.MjData(model)
    ball = launch_balls("default", 1, seed)
    mujoco.mj_setState(
        model, data, initial_ball_states(model, ball)[0], mujoco.mjtState.mjSTATE_FULLPHYSICS
    )
    data.ctrl[:] = scene.home_ctrl(model)
    mujoco.mj_step(model, data, nstep=round(time / TIMESTEP))
    with OffscreenRenderer(model, width, height, high_quality=True) as renderer:
        return renderer.render(data)


def annotate(frame: np.ndarray, lines: Sequence[str], colour: tuple[int, int, int]) -> np.ndarray:
    """``frame`` with ``lines`` of text in its top-left corner, on a dark band (Pillow)."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    size = max(12, frame.shape[0] // 22)
    font = ImageFont.load_default(size=size)
    band = int(1.35 * size * len(lines) + 0.6 * size)
    draw.rectangle((0, 0, frame.shape[1], band), fill=(20, 20, 20))
    for i, line in enumerate(lines):
        draw.text(
            (int(0.5 * size), int(0.3 * size + 1.35 * size * i)), line, fill=colour, font=font
        )
    return np.asarray(image)


def frame_indices(times: np.ndarray, fps: float, hold: float = VIDEO_HOLD) -> np.ndarray:
    """Indices into ``times`` of the frames of a real-time video at ``fps``, the last one held.

    Frame j shows the kept state nearest to j / fps (never after the last); the last state is
    repeated for ``hold`` seconds.
    """
    times = np.asarray(times, dtype=float)
    wanted = np.arange(0.0, times[-1] + 0.5 / fps, 1.0 / fps)
    idx = np.abs(times[None, :] - wanted[:, None]).argmin(axis=1)
    return np.concatenate([idx, np.full(round(hold * fps), len(times) - 1, dtype=idx.dtype)])


def episode_frames(
    model: mujoco.MjModel,
    states: np.ndarray,
    times: np.ndarray,
    captions: Sequence[Sequence[str]],
    returned: Sequence[bool],
    *,
    video: VideoFormat = DEFAULT_VIDEO,
) -> Iterable[np.ndarray]:
    """The captioned frames of N episodes, one after the other, at real-time speed.

    Args:
        model: the scene the states belong to.
        states: (N, T, nstate) full physics states at ``times``.
        times: (T,) seconds after launch of the states.
        captions: per episode, the lines written on its frames.
        returned: per episode, whether it was a return (green text) or not (red).
        video: the frames' size and rate.

    Yields:
        (height, width, 3) uint8 frames.
    """
    idx = frame_indices(times, video.fps)
    with OffscreenRenderer(model, video.width, video.height) as renderer:
        for n in range(states.shape[0]):
            colour = _RETURN_COLOUR if returned[n] else _FAIL_COLOUR
            for j in idx:
                yield annotate(renderer.render_state(states[n, j]), captions[n], colour)


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> int:
    """Encode ``frames`` to ``path`` (MP4/H.264 by imageio's ffmpeg plugin), atomically.

    Frame sizes should be multiples of 16 (H.264 macroblocks); other sizes are padded by
    ffmpeg's default ``macro_block_size``.

    Returns:
        The number of frames written.

    Raises:
        ModuleNotFoundError: imageio or imageio-ffmpeg is missing (the ``[video]`` extra).
    """
    import imageio.v2 as imageio

    path = Path(path)
    count = 0
    with atomic_output(path, suffix=path.suffix or ".mp4") as tmp:
        writer = imageio.get_writer(
            tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=6, macro_block_size=8
        )
        try:
            for frame in frames:
                writer.append_data(frame)
                count += 1
        finally:
            writer.close()
    return count


def write_episode_video(
    path: str | os.PathLike,
    model: mujoco.MjModel,
    states: np.ndarray,
    times: np.ndarray,
    captions: Sequence[Sequence[str]],
    returned: Sequence[bool],
    *,
    video: VideoFormat = DEFAULT_VIDEO,
) -> int:
    """Write the episodes of ``states`` as one real-time video (see ``episode_frames``).

    Returns:
        The number of frames written.
    """
    frames = episode_frames(model, states, times, captions, returned, video=video)
    return write_video(path, frames, video.fps)
