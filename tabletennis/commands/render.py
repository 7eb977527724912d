"""``tabletennis render --out FILE.png``: a picture of the scene, rendered headlessly.

The arm stands at its home posture while a serve from the default launcher (drawn with
``--seed``) is in flight ``--time`` seconds after launch. Rendering is offscreen with MuJoCo's
EGL backend (``MUJOCO_GL=egl``, the default here; ``osmesa`` needs the system's libOSMesa).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tabletennis.commands._common import (
    check_output_file,
    positive_float,
    positive_int,
    print_json,
)
from tabletennis.errors import UsageError
from tabletennis.io.plots import save_image
from tabletennis.io.rendering import render_scene

NAME = "render"
HELP = "render a picture of the scene (headless) to a PNG file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``render``."""
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.png", help="output PNG")
    parser.add_argument("--width", type=positive_int, default=1280, help="pixels (default 1280)")
    parser.add_argument("--height", type=positive_int, default=720, help="pixels (default 720)")
    parser.add_argument(
        "--time",
        type=positive_float,
        default=0.45,
        help="seconds after the launch of the serve shown (default 0.45)",
    )


def run(args: argparse.Namespace) -> int:
    """Render and write the PNG; with ``--json`` print ``out``, ``width``, ``height``."""
    out: Path = args.out
    if out.suffix.lower() != ".png":
        raise UsageError(f"--out must be a .png file, got {out}")
    check_output_file(out)
    if out.parent and not out.parent.exists():
        raise UsageError(f"output directory {out.parent} does not exist")
    image = render_scene(args.width, args.height, args.seed, args.time)
    save_image(out, image)
    if args.json:
        print_json({"out": str(out), "width": args.width, "height": args.height})
    else:
        print(f"wrote {out} ({args.width}x{args.height})")
    return 0
