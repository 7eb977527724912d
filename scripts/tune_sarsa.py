"""Tune SARSA(lambda)'s meta-parameters on Mountain Car: a grid over alpha, lambda and epsilon.

All (config, seed) pairs run as lanes of one vectorised ``sarsa_lambda`` call per chunk, two chunks
in parallel (one per core). The score of a config is the number of episodes that reached the goal
within the budget of environment steps, averaged over seeds: the more episodes per step, the fewer
steps to the goal (the measure the reproduction compares). Writes the ranking and the choice to
``--out`` (default scripts/tune_sarsa.json).

    python scripts/tune_sarsa.py --steps 40000 --seeds 4
"""

from __future__ import annotations

import itertools
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from reps.benchmarks.sarsa import SarsaConfig, sarsa_lambda
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    output_file,
    positive_int,
    run_script,
    workers,
)

ALPHAS = (0.2, 0.3, 0.5, 0.7, 1.0, 1.3, 1.6)
LAMBDAS = (0.7, 0.9, 0.95)
EPSILONS = (0.0, 0.01)


def run_chunk(args: tuple[list[SarsaConfig], int, int]) -> list[int]:
    configs, steps, seed = args
    result = sarsa_lambda(configs, steps, seed=seed)
    return [int(g.sum()) for g in result.episodes.at_goal]


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=positive_int, default=40_000, help="environment steps per lane"
    )
    parser.add_argument("--seeds", type=positive_int, default=4, help="seeds per config")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument(
        "--max-steps", type=positive_int, default=1000, help="step limit per episode"
    )
    parser.add_argument("--start", default="uniform", help="start distribution")
    parser.add_argument("--workers", type=workers, default=2)
    parser.add_argument(
        "--out", type=output_file, default=Path(__file__).with_name("tune_sarsa.json")
    )
    args = parser.parse_args()

    grid = list(itertools.product(ALPHAS, LAMBDAS, EPSILONS))
    lanes = [
        SarsaConfig(alpha=a, lam=lam, epsilon=e, max_steps=args.max_steps, start=args.start)
        for (a, lam, e) in grid
        for _ in range(args.seeds)
    ]
    half = len(lanes) // 2
    chunks = [
        (lanes[:half], args.steps, [args.seed, 0]),
        (lanes[half:], args.steps, [args.seed, 1]),
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        goals = [g for part in pool.map(run_chunk, chunks) for g in part]
    wall = time.perf_counter() - t0
    goals = np.array(goals).reshape(len(grid), args.seeds)
    ranking = sorted(
        (
            {
                "alpha": a,
                "lam": lam,
                "epsilon": e,
                "goal_episodes_mean": float(goals[i].mean()),
                "goal_episodes_std": float(goals[i].std()),
                "steps_per_goal_episode": float(args.steps / max(goals[i].mean(), 1e-9)),
            }
            for i, (a, lam, e) in enumerate(grid)
        ),
        key=lambda r: -r["goal_episodes_mean"],
    )
    out = {
        "budget_steps": args.steps,
        "seeds": args.seeds,
        "max_steps": args.max_steps,
        "start": args.start,
        "wall_seconds": wall,
        "best": ranking[0],
        "ranking": ranking,
    }
    args.out.write_text(strict_json(out, indent=1) + "\n")
    print(strict_json(out["best"]), f"wall {wall:.0f} s")


if __name__ == "__main__":
    sys.exit(run_script(main))
