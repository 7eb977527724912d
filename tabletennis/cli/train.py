"""``tabletennis train``: train the gating network from hit/miss rewards (``--method``).

Writes DIR/metrics.jsonl (one line per iteration), DIR/policy.json (the final gating),
DIR/checkpoints/policy_KKKK.json and DIR/checkpoint.json after every iteration, and
DIR/learning_curve.png; ``--resume`` continues a killed run. ``--null-correction``, ``--reuse``
and ``--entropy-loss`` switch on the remedies for premature convergence.
"""

from __future__ import annotations

import argparse

from tabletennis.cli.common import (
    LazyBar,
    add_backend_arguments,
    add_ball_source_arguments,
    add_config_arguments,
    add_library_arguments,
    add_threads_argument,
    backend_from_args,
    config_kwargs,
    output_path,
    print_json,
    progress_bar,
)
from tabletennis.learning.config import TrainingConfig

NAME = "train"
HELP = "train the gating network (--method reps, reinforce, enac, thompson, linucb; --resume)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the train arguments: the ``TrainingConfig`` options, then the shared ones.

    The options a resumed run takes from its checkpoint parse as None when not given (see
    ``given_options``).
    """
    parser.add_argument(
        "--out", type=output_path, required=True, metavar="DIR", help="output folder"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in DIR with its own options (options given again must agree)",
    )
    add_config_arguments(parser, TrainingConfig)
    add_library_arguments(parser)
    add_ball_source_arguments(parser)
    add_threads_argument(parser)
    add_backend_arguments(parser)
    parser.set_defaults(seed=None, launcher=None, no_generalize=None, physics=None)


def given_options(args: argparse.Namespace) -> dict:
    """The ``TrainingConfig`` options that the command line gave explicitly, by flat name."""
    given = config_kwargs(TrainingConfig, args)
    if args.physics is not None:
        given["physics"] = args.physics
    if args.full_horizon:
        given["full_horizon"] = True
    if args.seed is not None:
        given["seed"] = args.seed
    if args.launcher is not None:
        given["launcher"] = args.launcher
    if args.balls is not None:
        given["balls_file"] = str(args.balls)
    if args.library is not None:
        given["library_file"] = str(args.library)
    if args.no_generalize:
        given["generalize"] = False
    return given


def config_from_args(args: argparse.Namespace) -> TrainingConfig:
    """The ``TrainingConfig`` of the parsed arguments (with ``--resume``: the run's own)."""
    if args.resume:
        from tabletennis.learning.checkpoints import resume_config

        return resume_config(args.out, given_options(args))
    return TrainingConfig.from_flat(given_options(args) | {"out": str(args.out)})


def run(args: argparse.Namespace) -> int:
    """Train and print a summary."""
    from tabletennis.learning.training import train

    config = config_from_args(args)
    if not args.resume:  # a resumed run's counts are checked with its checkpoint
        from tabletennis.learning.checkpoints import check_run_size
        from tabletennis.policy.features import StimulusFeatures

        check_run_size(config, StimulusFeatures().dim, "train")
    backend = backend_from_args(args)  # Ray connects on the first batch, after the checks
    bar = LazyBar(
        lambda: progress_bar(config.iterations, "training", unit="iteration", disable=args.json)
    )
    try:
        result = train(config, progress=bar, backend=backend)
    finally:
        bar.close()
        backend.close()
    m = result.metrics
    summary = {
        "out": str(args.out),
        "method": config.title,
        "init": result.initial_policy.name,
        "iterations": len(m),
        "episodes_per_iteration": config.episodes_per_iteration,
        "epsilon": config.reps.epsilon,
        "initial_success_rate": m[0]["success_rate"],
        "final_success_rate": m[-1]["success_rate"],
        "final_ci95": m[-1]["ci95"],
        "final_entropy": m[-1]["entropy"],
        "seconds_per_iteration": sum(x["seconds"] for x in m) / len(m),
        "metrics": str(args.out / "metrics.jsonl"),
        "policy": str(args.out / "policy.json"),
        "learning_curve": str(args.out / "learning_curve.png"),
    }
    if args.json:
        print_json(summary)
        return 0
    print(
        f"{summary['method']} from {summary['init']}: success "
        f"{summary['initial_success_rate']:.3f} -> {summary['final_success_rate']:.3f} "
        f"in {len(m)} iterations ({summary['seconds_per_iteration']:.1f} s per iteration)"
    )
    print(f"policy {summary['policy']}, metrics {summary['metrics']}")
    return 0
