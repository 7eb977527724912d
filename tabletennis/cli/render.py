"""``tabletennis render``: a picture (``--out FILE.png``) or a video (``--video FILE.mp4``).

The picture shows the arm at its home posture while a serve from the default launcher (drawn
with ``--seed``) is in flight ``--time`` seconds after launch. The video shows ``--episodes``
serves of the default launcher (drawn as ``record`` draws them, from ``default_rng([seed, 0])``)
each struck by the distance prior's most probable primitive, in real time, with the outcome
written on the frames. Rendering is offscreen with MuJoCo's EGL backend (``MUJOCO_GL=egl``, the
default here; ``osmesa`` needs the system's libOSMesa); the video is encoded by imageio's ffmpeg
plugin (the ``[video]`` extra).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tabletennis.base.errors import UsageError
from tabletennis.cli.common import (
    bounded_float,
    bounded_int,
    check_output_file,
    check_video_output,
    episode_options_from_args,
    output_path,
    positive_int,
    print_json,
)

NAME = "render"
HELP = "render a picture (PNG) or a real-time video (MP4) of the scene, headless"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``render``."""
    parser.add_argument("--out", type=output_path, metavar="FILE.png", help="output PNG")
    parser.add_argument(
        "--video",
        type=output_path,
        metavar="FILE.mp4",
        help="output MP4 of --episodes struck serves",
    )
    side = bounded_int(1, MAX_SIDE, " (the offscreen buffer's limit)")
    parser.add_argument("--width", type=side, default=None, help="pixels (1280 PNG / 640 video)")
    parser.add_argument("--height", type=side, default=None, help="pixels (720 PNG / 360 video)")
    parser.add_argument(
        "--time",
        type=bounded_float(0, MAX_TIME, " s: the ball has left the table long before"),
        default=0.45,
        help=(
            "seconds after the launch of the serve shown in the PNG "
            f"(default 0.45, at most {MAX_TIME:g})"
        ),
    )
    parser.add_argument(
        "--episodes", type=positive_int, default=1, help="serves in the video (default 1)"
    )


#: Largest picture side (pixels): OpenGL offscreen buffers go to 8192 on most drivers.
MAX_SIDE = 8192
#: Latest moment shown (seconds after the launch).
MAX_TIME = 10.0


def _video(args: argparse.Namespace, size: tuple[int, int]) -> dict:
    import numpy as np

    from tabletennis.physics.outcomes import Outcome
    from tabletennis.policy.gating import initial_policy
    from tabletennis.primitives.library import default_library
    from tabletennis.runs.episodes import video_episodes
    from tabletennis.stimulus.source import BallSource

    library = default_library()
    policy = initial_policy("distance", library)
    incoming = BallSource().draw(0, args.episodes, np.random.default_rng([args.seed, 0]))
    outcomes, frames = video_episodes(
        args.video,
        library,
        incoming.balls,
        policy.greedy(incoming.stimulus),
        stimulus=incoming.stimulus,
        options=episode_options_from_args(args),
        size=size,
    )
    labels = [Outcome(int(v)).name for v in outcomes.label]
    return {"video": str(args.video), "frames": frames, "outcomes": labels}


def run(args: argparse.Namespace) -> int:
    """Render and write the PNG and/or MP4; with ``--json`` print what was written."""
    out: Path | None = args.out
    if out is None and args.video is None:
        raise UsageError("give --out FILE.png, --video FILE.mp4 or both")
    if out is not None:
        check_output_file(out, suffixes=(".png",))
        if out.parent and not out.parent.exists():
            raise UsageError(f"output directory {out.parent} does not exist")
    if args.video is not None:
        check_video_output(args.video)
    printed: dict = {}
    if out is not None:
        from tabletennis.io.plots import save_image
        from tabletennis.io.rendering import render_scene

        width, height = args.width or 1280, args.height or 720
        save_image(out, render_scene(width, height, args.seed, args.time))
        printed.update({"out": str(out), "width": width, "height": height})
    if args.video is not None:
        size = (args.width or 640, args.height or 360)
        printed.update(_video(args, size))
        printed.update({"video_width": size[0], "video_height": size[1]})
    if args.json:
        print_json(printed)
        return 0
    if out is not None:
        print(f"wrote {out} ({printed['width']}x{printed['height']})")
    if args.video is not None:
        print(
            f"wrote {args.video} ({printed['frames']} frames, {size[0]}x{size[1]}): "
            + ", ".join(printed["outcomes"])
        )
    return 0
