"""``tabletennis library``: build, inspect and save the library of striking primitives.

Without ``--out`` it inspects a library (the packaged default, or ``--library FILE``); with
``--out FILE`` it generates one deterministically from ``--seed`` (the packaged default is
``tabletennis library --seed 0 --out tabletennis/data/default_library.json``) and saves it.
``--json`` prints ``count``, ``strokes``, ``hitting_points``, ``names``, ``fingerprint`` and
``rejected`` (name and reason of every dropped candidate).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from tabletennis.base.errors import UsageError
from tabletennis.cli.common import (
    add_physics_argument,
    check_output_file,
    output_path,
    print_json,
    progress_bar,
)

NAME = "library"
HELP = "build (--out FILE), inspect and save the library of striking primitives"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the library arguments."""
    parser.add_argument(
        "--out",
        type=output_path,
        metavar="FILE",
        help="generate a library from --seed and save it here",
    )
    parser.add_argument(
        "--library",
        type=Path,
        metavar="FILE",
        help="inspect this library file (default: the packaged one of --physics)",
    )
    add_physics_argument(parser)


def summary(library) -> dict:
    """The JSON summary of a library."""
    strokes: dict[str, int] = {}
    for s in library.strokes:
        strokes[s] = strokes.get(s, 0) + 1
    return {
        "count": len(library),
        "strokes": strokes,
        "hitting_points": library.hitting_points.round(4).tolist(),
        "names": [p.name for p in library.primitives],
        "hitting_times": [p.hitting_time for p in library.primitives],
        "fingerprint": library.fingerprint,
        "seed": library.seed,
        "physics": library.physics,
        "rejected": [{"name": n, "reason": r} for n, r in library.rejected],
    }


def run(args: argparse.Namespace) -> int:
    """Build or inspect a library and print its summary."""
    from tabletennis.primitives.library import default_library_path, generate_library, load_library

    if args.out is not None and args.library is not None:
        raise UsageError("give either --out (build) or --library (inspect), not both")
    if args.out is not None:
        check_output_file(args.out)  # before the minutes of generation
        if not args.json:
            logging.basicConfig(level=logging.WARNING, format="%(message)s")
        bar = progress_bar(0, "building library", unit="primitive", disable=args.json)
        try:
            library = generate_library(seed=args.seed, physics=args.physics, progress=bar)
        finally:
            bar.close()
        path = library.save(args.out)
    else:
        path = args.library or default_library_path(args.physics)
        library = load_library(path)
    info = summary(library) | {"path": str(path)}
    if args.json:
        print_json(info)
        return 0
    print(f"library {path}: {info['count']} primitives {info['strokes']}")
    print(f"fingerprint {info['fingerprint']}, seed {info['seed']}, physics {info['physics']}")
    for p in library.primitives:
        y, z = p.hitting_point[1], p.hitting_point[2]
        print(f"  {p.name:24s} hit at y {y:+.2f} z {z:.2f}  in {p.hitting_time:.2f} s")
    for name, reason in library.rejected:
        print(f"  dropped {name}: {reason}")
    return 0
