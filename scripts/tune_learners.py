"""Tune the gating learners' meta-parameters on the synthetic contextual bandit of the tests.

    python scripts/tune_learners.py --out tabletennis/policy/tuned_learners.json
    python scripts/tune_learners.py --methods linucb --out tabletennis/policy/tuned_learners.json

``--methods`` tunes only those learners and keeps the other learners' entries of an existing
record (which must have been made with the same seeds, iterations and episodes).

The bandit is the one of ``tests/test_evaluation.py`` (``FakeLibrary``, ``FakeSource``,
``FakeBackend``: 12 primitives, the nearest returns the ball with probability 0.9, the next two
0.3, the others 0.02), with the training loop, features and gating of the real task. Every
setting of a small grid trains ``--seeds`` runs of ``--iterations`` × ``--episodes`` from the
uniform gating; its score is the mean success rate over all iterations of all runs (the area
under the learning curve, as for Figure 1's baselines, ``scripts/tune_baselines.py``). The best
setting per method is recorded with every score; the learners' settings
(``tabletennis.policy.learner_settings``) read their defaults from that file
(``tabletennis.base.defaults.tuned_default``). REPS's ε is scored too,
for comparison, but its default stays the project's ε = 0.5 (its studied regime).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

from reps.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads

import numpy as np  # noqa: E402

# the synthetic bandit lives with the tests that use it
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_evaluation import FakeBackend, FakeLibrary, FakeSource  # noqa: E402

from tabletennis.base.files import atomic_write_text  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    output_file,
    positive_int,
    run_script,
)
from tabletennis.learning.training import TrainingConfig, train  # noqa: E402
from tabletennis.policy.learner_settings import LEARNER_SETTINGS  # noqa: E402

GRID: dict[str, dict[str, list[float]]] = {
    "reps": {"epsilon": [0.1, 0.3, 0.5, 1.0, 2.0]},
    "reinforce": {"learning_rate": [3.0, 10.0, 30.0, 100.0, 300.0], "momentum": [0.0, 0.5, 0.9]},
    "enac": {"step_size": [0.1, 0.2, 0.35, 0.5, 0.7, 1.0]},
    "thompson": {
        "temperature": [0.003, 0.01, 0.03, 0.1],
        "prior_precision": [1.0],
        "noise_variance": [0.01, 0.02, 0.05, 0.1, 0.25],
    },
    "linucb": {
        "alpha": [0.0, 0.03, 0.1, 0.3, 1.0],
        "temperature": [0.01, 0.03, 0.1],
        "ridge": [0.001, 0.01, 0.1, 1.0],
    },
}
#: The settings of a record that its scores depend on (a partial re-tuning must share them).
RECORD_SETTINGS = ("seeds", "iterations", "episodes_per_iteration", "seed", "init")


def curves(method: str, setting: dict, args: argparse.Namespace) -> np.ndarray:
    """Success rate per iteration of every seed, (seeds, iterations)."""
    settings = LEARNER_SETTINGS[method](**setting)
    out = []
    for s in range(args.seeds):
        config = TrainingConfig(
            method=method,
            init="uniform",
            iterations=args.iterations,
            episodes_per_iteration=args.episodes,
            seed=args.seed + s,
            **{method: settings},
        )
        res = train(config, library=FakeLibrary(), backend=FakeBackend(), source=FakeSource())
        out.append([m["success_rate"] for m in res.metrics])
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=positive_int, default=5)
    parser.add_argument("--iterations", type=positive_int, default=10)
    parser.add_argument("--episodes", type=positive_int, default=200)
    parser.add_argument(
        "--seed", type=non_negative_int, default=1000, help="differs from the tests' seeds"
    )
    parser.add_argument("--methods", nargs="+", choices=list(GRID), default=list(GRID))
    parser.add_argument("--out", type=output_file, required=True)
    args = parser.parse_args(argv)
    settings = {
        "seeds": args.seeds,
        "iterations": args.iterations,
        "episodes_per_iteration": args.episodes,
        "seed": args.seed,
        "init": "uniform",
    }
    scores: dict[str, list[dict]] = {}
    if set(args.methods) != set(GRID) and args.out.exists():
        old = json.loads(args.out.read_text())
        differ = [k for k in RECORD_SETTINGS if old.get(k) != settings[k]]
        if differ:
            parser.error(f"{args.out} was tuned with other {', '.join(differ)}: tune every method")
        scores = {m: e for m, e in old["scores"].items() if m in GRID and m not in args.methods}
    t0 = time.perf_counter()
    for method in args.methods:
        grid = GRID[method]
        for values in itertools.product(*grid.values()):
            setting = dict(zip(grid, values, strict=True))
            c = curves(method, setting, args)
            entry = setting | {"score": float(c.mean()), "final": float(c[:, -1].mean())}
            scores.setdefault(method, []).append(entry)
            print(f"{method} {entry} ({time.perf_counter() - t0:.0f} s)", flush=True)
    scores = {m: scores[m] for m in GRID if m in scores}
    chosen = {m: max(entries, key=lambda e: e["score"]) for m, entries in scores.items()}
    for m in args.methods:
        print(f"chosen {m}: {chosen[m]}")
    record = {
        "description": "best meta-parameters per gating learner by mean success rate over all "
        "iterations on the synthetic contextual bandit of the tests (scripts/tune_learners.py); "
        "TrainingConfig's defaults read 'chosen' (REPS's epsilon default stays 0.5)",
        **settings,
        "chosen": chosen,
        "scores": scores,
    }
    atomic_write_text(args.out, strict_json(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
