"""``tabletennis render --out FILE.png``: a picture of the scene, rendered headlessly.

The arm stands at its home posture while a serve from the default launcher (drawn with
``--seed``) is in flight ``--time`` seconds after launch. Rendering is offscreen with MuJoCo's
EGL backend (``MUJOCO_GL=egl``, the default here; ``osmesa`` needs the system's libOSMesa).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tabletennis.commands._common import (
    bounded_float,
    bounded_int,
    check_output_file,
    output_path,
    print_json,
)
from tabletennis.errors import UsageError
from tabletennis.io.plots import save_image
from tabletennis.io.rendering import render_scene

NAME = "render"
HELP = "render a picture of the scene (headless) to a PNG file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``render``."""
    parser.add_argument(
        "--out", type=output_path, required=True, metavar="FILE.png", help="output PNG"
    )
    side = bounded_int(1, MAX_SIDE, " (the offscreen buffer's limit)")
    parser.add_argument("--width", type=side, default=1280, help="pixels (default 1280)")
    parser.add_argument("--height", type=side, default=720, help="pixels (default 720)")
    parser.add_argument(
        "--time",
        type=bounded_float(0, MAX_TIME, " s: the ball has left the table long before"),
        default=0.45,
        help=f"seconds after the launch of the serve shown (default 0.45, at most {MAX_TIME:g})",
    )


#: Largest picture side (pixels): OpenGL offscreen buffers go to 8192 on most drivers.
MAX_SIDE = 8192
#: Latest moment shown (seconds after the launch).
MAX_TIME = 10.0


def run(args: argparse.Namespace) -> int:
    """Render and write the PNG; with ``--json`` print ``out``, ``width``, ``height``."""
    out: Path = args.out
    check_output_file(out, suffixes=(".png",))
    if out.parent and not out.parent.exists():
        raise UsageError(f"output directory {out.parent} does not exist")
    image = render_scene(args.width, args.height, args.seed, args.time)
    save_image(out, image)
    if args.json:
        print_json({"out": str(out), "width": args.width, "height": args.height})
    else:
        print(f"wrote {out} ({args.width}x{args.height})")
    return 0
