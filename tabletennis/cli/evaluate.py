"""``tabletennis evaluate``: the headless success rate of a gating policy.

Prints the success rate with its 95% Wilson interval, the outcome breakdown, per-primitive usage
and success, and the simulation speed; with ``--json`` one object with ``episodes``,
``success_rate``, ``ci95``, ``outcomes``, ``episodes_per_second`` and the per-primitive lists.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from tabletennis.base.defaults import DEFAULT_TEMPERATURE
from tabletennis.base.errors import UsageError
from tabletennis.base.limits import check_episodes
from tabletennis.cli.common import (
    LazyBar,
    add_backend_arguments,
    add_ball_source_arguments,
    add_library_arguments,
    add_policy_arguments,
    add_threads_argument,
    backend_from_args,
    ball_source_from_args,
    episode_options_from_args,
    library_from_args,
    positive_int,
    print_json,
    progress_bar,
)

if TYPE_CHECKING:
    from tabletennis.policy.gating import GatingPolicy
    from tabletennis.primitives.library import PrimitiveLibrary

NAME = "evaluate"
HELP = "headless success rate of a gating policy (Wilson interval, outcomes, per-primitive use)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the evaluate arguments."""
    add_policy_arguments(parser)
    parser.add_argument(
        "--episodes", type=positive_int, default=1000, help="episodes (default 1000)"
    )
    parser.add_argument(
        "--greedy", action="store_true", help="play the most probable primitive, do not sample"
    )
    add_library_arguments(parser)
    parser.add_argument(
        "--batch-size", type=positive_int, default=None, help="episodes per batch (default 250)"
    )
    add_ball_source_arguments(parser)
    add_threads_argument(parser)
    add_backend_arguments(parser)


def load_policy(
    args: argparse.Namespace, library: PrimitiveLibrary, saved: GatingPolicy | None = None
) -> GatingPolicy:
    """The policy named by ``--policy`` / ``--init`` (default: the distance prior).

    ``saved`` is the already loaded ``--policy`` file, if the caller read it first.
    """
    from tabletennis.policy.gating import GatingPolicy, initial_policy

    temperature = getattr(args, "temperature", None)
    init = getattr(args, "init", None) or "distance"
    if temperature is not None and (
        getattr(args, "policy", None) is not None or init != "distance"
    ):
        raise UsageError(
            "--temperature has no effect here: it sets the distance prior (--init distance)"
        )
    if saved is None and getattr(args, "policy", None) is not None:
        saved = GatingPolicy.load(args.policy)
    if saved is not None:
        saved.check_library(library)
        return saved
    return initial_policy(init, library, temperature=temperature or DEFAULT_TEMPERATURE)


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the result."""
    import numpy as np

    from tabletennis.policy.gating import GatingPolicy
    from tabletennis.runs.evaluation import evaluate

    saved = GatingPolicy.load(args.policy) if args.policy is not None else None
    library = library_from_args(args)
    policy = load_policy(args, library, saved)
    check_episodes(args.episodes, policy.features.dim, f"--episodes {args.episodes}")
    source = ball_source_from_args(args)
    backend = backend_from_args(args)
    bar = LazyBar(lambda: progress_bar(args.episodes, "evaluating", disable=args.json))
    try:
        result = evaluate(
            policy,
            episodes=args.episodes,
            library=library,
            source=source,
            seed=args.seed,
            backend=backend,
            options=episode_options_from_args(args),
            progress=bar,
        )
    finally:
        bar.close()
        backend.close()
    if args.json:
        print_json(result.to_dict())
        return 0
    lo, hi = result.ci95
    print(
        f"policy {result.policy} ({result.selection}) on {result.source}, "
        f"physics {result.physics}, seed {args.seed}"
    )
    print(
        f"success rate {result.success_rate:.4f} (95% CI {lo:.4f}-{hi:.4f}) over "
        f"{result.episodes} episodes, {result.episodes_per_second:.0f} episodes/s"
    )
    print("outcomes: " + ", ".join(f"{k} {v}" for k, v in result.outcomes.items() if v))
    print("primitive  used  success")
    for i in np.flatnonzero(result.usage):
        print(f"{i:9d} {result.usage[i]:5d}  {result.primitive_success[i]:.3f}")
    return 0
