"""Benchmark the vectorised Mountain Car: environment steps per second for batches of cars.

Times ``reps.benchmarks.mountain_car.step`` (the pure dynamics) and ``VectorMountainCar.step``
(with episode bookkeeping and restarts) for several batch sizes, plus the tile coder, on one core.

    python scripts/bench_mountain_car.py [--json]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from reps.benchmarks.mountain_car import VectorMountainCar, default_tile_coder, sample_starts, step
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    run_script,
)


def rate(fn, steps_per_call: int, min_seconds: float = 0.5) -> float:
    fn()
    calls, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < min_seconds:
        fn()
        calls += 1
    return calls * steps_per_call / elapsed


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    coder = default_tile_coder()
    out: dict[str, dict[str, float]] = {"dynamics": {}, "vector_env": {}, "tile_coder": {}}
    for n in (1, 100, 10_000, 1_000_000):
        x, v = sample_starts(n, rng)
        a = rng.integers(0, 3, n)
        out["dynamics"][str(n)] = rate(lambda x=x, v=v, a=a: step(x, v, a), n)
        env = VectorMountainCar(n, rng, max_steps=1000)
        out["vector_env"][str(n)] = rate(lambda env=env, a=a: env.step(a), n)
        states = np.column_stack([x, v])
        out["tile_coder"][str(n)] = rate(lambda s=states: coder.indices(s), n)
    if args.json:
        print(strict_json(out))
    else:
        for name, rates in out.items():
            print(name, "  ".join(f"{k} cars: {r:,.0f}/s" for k, r in rates.items()))


if __name__ == "__main__":
    sys.exit(run_script(main))
