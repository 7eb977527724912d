"""Benchmarks: a model-based REPS update at 1,000 states x 10 actions, and the toy reproduction.

The update uses a random MDP with one-hot features; the reproduction runs end to end.

    python scripts/bench_reps_toy.py [--repeats 5] [--reproduce --runs 150]
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from reps.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads

import numpy as np  # noqa: E402

from reps.benchmarks.toy import random_mdp, random_policies  # noqa: E402
from reps.mdp import state_action_distribution  # noqa: E402
from reps.model_based import model_based_update  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    positive_float,
    positive_int,
    run_script,
)


def bench_update(n_states: int, n_actions: int, epsilon: float, repeats: int) -> dict:
    """Time ``model_based_update`` (median of ``repeats``) from a random stochastic policy."""
    mdp = random_mdp(n_states, n_actions, seed=0)
    policy = random_policies(mdp, 1, np.random.default_rng(0))[0]
    q = state_action_distribution(mdp, policy)
    features = np.eye(n_states)
    model_based_update(mdp, q, features, epsilon)  # warm-up (caches the sparse model)
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = model_based_update(mdp, q, features, epsilon)
        times.append(time.perf_counter() - start)
    return {
        "states": n_states,
        "actions": n_actions,
        "epsilon": epsilon,
        "median_seconds": float(np.median(times)),
        "min_seconds": float(np.min(times)),
        "kl": result.kl,
        "success": result.success,
    }


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=positive_int, default=5)
    parser.add_argument("--epsilon", type=positive_float, default=0.5)
    parser.add_argument("--reproduce", action="store_true", help="also time reproduce_toy.py")
    parser.add_argument("--runs", type=positive_int, default=150)
    args = parser.parse_args(argv)
    report = {"model_based_update": bench_update(1000, 10, args.epsilon, args.repeats)}
    if args.reproduce:
        with tempfile.TemporaryDirectory() as tmp:
            script = Path(__file__).with_name("reproduce_toy.py")
            start = time.perf_counter()
            subprocess.run(
                [sys.executable, str(script), "--runs", str(args.runs), "--out", tmp], check=True
            )
            report["reproduce_toy"] = {"runs": args.runs, "seconds": time.perf_counter() - start}
    print(strict_json(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
