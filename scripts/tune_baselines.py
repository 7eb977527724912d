"""Tune the gradient baselines' meta-parameters (learning rate, momentum) on each toy problem.

    python scripts/tune_baselines.py --runs 25 --out reps/benchmarks/tuned_baselines.json

Grid search; the score of a setting is its mean exact average reward over all policy updates of
all runs (the area under the learning curve, which rewards fast and high convergence). The best
setting per (problem, method) is recorded with every score, so the choice can be checked.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
# reproduce_toy defaults BLAS to one thread before it loads numpy
from reproduce_toy import PROBLEMS, run_all  # noqa: E402

from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    output_file,
    positive_int,
    run_script,
    workers,
)

LEARNING_RATES = [0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0]
MOMENTA = [0.0, 0.5, 0.9]


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_int, default=20)
    parser.add_argument("--updates", type=positive_int, default=100)
    parser.add_argument("--steps", type=positive_int, default=200)
    parser.add_argument(
        "--seed", type=non_negative_int, default=1, help="differs from the reproduction's 0"
    )
    parser.add_argument("--workers", type=workers, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=output_file, required=True)
    args = parser.parse_args(argv)
    tasks = [
        (p, m, {"learning_rate": lr, "momentum": mo})
        for p in PROBLEMS
        for m in ("nac", "vanilla_pg")
        for lr in LEARNING_RATES
        for mo in MOMENTA
    ]
    curves = run_all(tasks, args.runs, args.updates, args.steps, args.seed, args.workers, "tune")
    scores: dict = {}
    chosen: dict = {}
    for i, (problem, method, config) in enumerate(tasks):
        c = curves[(problem, method, i)]
        score = float(c.mean())
        scores.setdefault(problem, {}).setdefault(method, []).append(
            {**config, "score": score, "final": float(c[:, -1].mean())}
        )
    for problem, by_method in scores.items():
        for method, entries in by_method.items():
            best = max(entries, key=lambda e: e["score"])
            chosen.setdefault(problem, {})[method] = best
            print(f"{problem} {method}: {best}")
    record = {
        "description": "best (learning_rate, momentum) per problem and method by mean average "
        "reward over all updates (scripts/tune_baselines.py)",
        "runs": args.runs,
        "updates": args.updates,
        "steps": args.steps,
        "seed": args.seed,
        "chosen": chosen,
        "scores": scores,
    }
    args.out.write_text(strict_json(record, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
