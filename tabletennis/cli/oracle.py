"""``tabletennis oracle``: the ceiling of primitive selection.

For each incoming ball every primitive of the library is played (through the batched
simulator); a ball counts as a success if any primitive returns it. Prints the ceiling, the
success of a uniformly random choice (the mean over all pairs), what the best primitive still
fails on, and the wall time. ``--json``: ``episodes``, ``primitives``, ``generalize``,
``success_rate``, ``random_rate``, ``failures``, ``primitive_success``, ``wall_time_s``,
``simulated_episodes_per_second``, ``source``, ``library``.
"""

from __future__ import annotations

import argparse

from tabletennis.cli.common import (
    add_backend_arguments,
    add_ball_source_arguments,
    add_library_arguments,
    add_threads_argument,
    backend_from_args,
    ball_source_from_args,
    episode_options_from_args,
    library_from_args,
    positive_int,
    print_json,
    progress_bar,
)

NAME = "oracle"
HELP = "ceiling of selection: try every primitive on every ball (with/without generalisation)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the oracle arguments."""
    parser.add_argument(
        "--episodes", type=positive_int, default=200, help="incoming balls (default 200)"
    )
    add_library_arguments(parser)
    add_ball_source_arguments(parser)
    add_threads_argument(parser)
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the oracle and print the result."""
    import numpy as np

    from tabletennis.runs.oracle import oracle

    library = library_from_args(args)
    source = ball_source_from_args(args)
    source.check()
    incoming = source.draw(0, args.episodes, np.random.default_rng([args.seed, 0]))
    total = args.episodes * len(library)
    backend = backend_from_args(args)
    bar = progress_bar(total, "oracle", disable=args.json)
    try:
        result = oracle(
            library,
            incoming.balls,
            stimulus=incoming.stimulus,
            backend=backend,
            options=episode_options_from_args(args, physics=source.physics),
            progress=bar,
        )
    finally:
        bar.close()
        backend.close()
    info = {
        "episodes": result.stimuli,
        "primitives": result.primitives,
        "generalize": result.generalize,
        "success_rate": result.success_rate,
        "random_rate": result.random_rate,
        "failures": result.failures,
        "primitive_success": [round(float(x), 4) for x in result.primitive_success],
        "wall_time_s": round(result.wall_time, 2),
        "simulated_episodes_per_second": round(total / max(result.wall_time, 1e-9), 1),
        "source": source.describe(),
        "physics": source.physics,
        "library": library.fingerprint,
    }
    if args.json:
        print_json(info)
        return 0
    mode = "with" if result.generalize else "without"
    print(
        f"oracle {mode} generalisation on {source.describe()}, physics {source.physics}, "
        f"seed {args.seed}"
    )
    print(
        f"ceiling {result.success_rate:.3f} ({result.stimuli} balls x {result.primitives} "
        f"primitives), uniform random choice {result.random_rate:.3f}"
    )
    failures = ", ".join(f"{k} {v}" for k, v in result.failures.items()) or "none"
    print(f"balls no primitive returns, by the best primitive's outcome: {failures}")
    print(
        f"wall time {result.wall_time:.1f} s ({info['simulated_episodes_per_second']} episodes/s)"
    )
    return 0
