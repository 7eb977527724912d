"""``tabletennis train``: train the gating network by REPS from hit/miss rewards.

Writes DIR/metrics.jsonl (one line per iteration), DIR/policy.json (the final gating),
DIR/checkpoints/policy_KKKK.json and DIR/checkpoint.json after every iteration, and
DIR/learning_curve.png; ``--resume`` continues a killed run. ``--null-correction``, ``--reuse``
and ``--entropy-loss`` switch on the remedies for premature convergence.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tabletennis.commands._common import (
    LazyBar,
    add_backend_arguments,
    add_ball_source_arguments,
    add_config_arguments,
    add_library_arguments,
    add_threads_argument,
    backend_from_args,
    config_kwargs,
    print_json,
    progress_bar,
)
from tabletennis.training import TrainingConfig, train

NAME = "train"
HELP = "train the gating network by REPS (metrics, checkpoints, learning curve, --resume)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the train arguments: the ``TrainingConfig`` options, then the shared ones."""
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--resume", action="store_true", help="continue the run in DIR")
    add_config_arguments(parser, TrainingConfig)
    add_library_arguments(parser)
    add_ball_source_arguments(parser)
    add_threads_argument(parser)
    add_backend_arguments(parser)


def config_from_args(args: argparse.Namespace) -> TrainingConfig:
    """The ``TrainingConfig`` of the parsed arguments."""
    return TrainingConfig(
        **config_kwargs(TrainingConfig, args),
        out=str(args.out),
        seed=args.seed,
        launcher=args.launcher,
        balls_file=str(args.balls) if args.balls else None,
        library_file=str(args.library) if args.library else None,
        generalize=not args.no_generalize,
        full_horizon=args.full_horizon,
        resume=args.resume,
    )


def run(args: argparse.Namespace) -> int:
    """Train and print a summary."""
    config = config_from_args(args)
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
        "method": config.method,
        "init": result.initial_policy.name,
        "iterations": len(m),
        "episodes_per_iteration": config.episodes_per_iteration,
        "epsilon": config.epsilon,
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
        f"{summary['method']} REPS from {summary['init']}: success "
        f"{summary['initial_success_rate']:.3f} -> {summary['final_success_rate']:.3f} "
        f"in {len(m)} iterations ({summary['seconds_per_iteration']:.1f} s per iteration)"
    )
    print(f"policy {summary['policy']}, metrics {summary['metrics']}")
    return 0
