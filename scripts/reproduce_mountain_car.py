"""Reproduce the paper's Mountain Car comparison: REPS policy iteration against SARSA(lambda).

Both methods use the same tile coding (ten 9 x 9 tilings), the same task (Sutton & Barto 1998:
uniform start states, a step limit per episode) and the same experience: ``--updates`` blocks of
``--steps-per-update`` environment steps. REPS updates its policy once per block; SARSA learns
online within each block (its natural regime). Runs are spread over the cores.

Writes DIR/results.json ({method: {"curve": [mean steps to goal per episode], ...}}) and
DIR/mountain_car.png (steps to goal against episodes and against steps).

    python scripts/reproduce_mountain_car.py --runs 10 --out runs/mountain_car
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from reps.threads import limit_blas_threads

# One BLAS thread per worker process, before numpy loads: the runs already use every core, and
# oversubscribed BLAS threads made a REPS update 15x slower (measured).
limit_blas_threads()

import numpy as np  # noqa: E402

from reps.benchmarks.mountain_car import curve_by_episode, curve_by_steps  # noqa: E402
from reps.benchmarks.mountain_car_reps import RepsMountainCarConfig, reps_mountain_car  # noqa: E402
from reps.benchmarks.sarsa import SarsaConfig, sarsa_lambda  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.common import progress_bar  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    add_entropy_loss_argument,
    non_negative_float,
    non_negative_int,
    output_file,
    output_folder,
    positive_float,
    positive_int,
    run_script,
    workers,
)

# SARSA's meta-parameters: the best of scripts/tune_sarsa.py (recorded in scripts/tune_sarsa.json).
SARSA_ALPHA = 1.6
SARSA_LAMBDA = 0.95
SARSA_EPSILON = 0.0


def run_one(task: tuple[str, int, dict]) -> tuple[str, int, dict]:
    method, run, params = task
    seed = [params["seed"], run]
    t0 = time.perf_counter()
    if method == "reps":
        cfg = RepsMountainCarConfig(**params["reps"])
        result = reps_mountain_car(cfg, params["updates"], seed=seed)
        log = result.episodes
        extra = {"eta": [u.eta for u in result.updates], "kl": [u.kl for u in result.updates]}
    else:
        cfg = SarsaConfig(**params["sarsa"])
        result = sarsa_lambda(cfg, params["updates"] * params["steps_per_update"], seed=seed)
        log = result.episodes
        extra = {}
    return (
        method,
        run,
        {
            "lengths": log.lengths[0].tolist(),
            "end_steps": log.end_steps[0].tolist(),
            "at_goal": log.at_goal[0].tolist(),
            "seconds": time.perf_counter() - t0,
            **extra,
        },
    )


def summarise(runs: list[dict], bin_edges: np.ndarray) -> dict:
    lengths = [np.array(r["lengths"]) for r in runs]
    ends = [np.array(r["end_steps"]) for r in runs]
    n_episodes = min(x.size for x in lengths)
    by_episode = curve_by_episode(lengths, n_episodes)
    goals = [np.array(r["at_goal"], dtype=bool) for r in runs]
    by_steps = curve_by_steps(goals, ends, bin_edges)
    # A block in which no episode reached the goal has infinitely many steps per goal episode.
    by_steps = np.where(np.isnan(by_steps), np.inf, by_steps)
    with np.errstate(invalid="ignore"):
        q25, median, q75 = np.percentile(by_steps, [25, 50, 75], axis=0)
    e25, e75 = np.nanpercentile(by_episode, [25, 75], axis=0)
    return {
        "curve": np.mean(by_episode, axis=0).tolist(),
        "curve_std": np.std(by_episode, axis=0).tolist(),
        "curve_q25": e25.tolist(),
        "curve_q75": e75.tolist(),
        "steps_curve": [float(x) if np.isfinite(x) else None for x in median],
        "steps_curve_q25": [float(x) if np.isfinite(x) else None for x in q25],
        "steps_curve_q75": [float(x) if np.isfinite(x) else None for x in q75],
        "steps_curve_note": "median over runs of environment steps per goal-reaching episode in "
        "each block; null = infinite (no goal reached in the block)",
        "blocks_without_goal": int(np.isinf(by_steps).sum()),
        "episodes_per_run": [int(x.size) for x in lengths],
        "goal_fraction": float(np.mean([np.mean(r["at_goal"]) for r in runs])),
        "final": float(median[-1]),
        "seconds_per_run": float(np.mean([r["seconds"] for r in runs])),
    }


def plot(results: dict, bin_edges: np.ndarray, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    centres = 0.5 * (bin_edges[1:] + bin_edges[:-1])
    colours = {"reps": "tab:red", "sarsa": "tab:blue"}
    labels = {"reps": "REPS policy iteration", "sarsa": "SARSA(λ)"}

    def arr(x: list) -> np.ndarray:
        return np.array([np.inf if v is None else v for v in x], dtype=float)

    for method, res in results["methods"].items():
        c = colours[method]
        mean = np.array(res["curve"])
        ep = np.arange(1, mean.size + 1)
        window = max(1, mean.size // 50)
        smooth = np.convolve(mean, np.ones(window) / window, mode="valid")
        axes[0].plot(ep[window - 1 :], smooth, color=c, label=f"{labels[method]} (mean)")
        axes[0].fill_between(
            ep, res["curve_q25"], res["curve_q75"], color=c, alpha=0.2, label="quartiles"
        )
        median = arr(res["steps_curve"])
        axes[1].plot(centres, median, "o-", color=c, label=f"{labels[method]} (median)")
        axes[1].fill_between(
            centres,
            arr(res["steps_curve_q25"]),
            np.minimum(arr(res["steps_curve_q75"]), 1e5),
            color=c,
            alpha=0.2,
            label="quartiles",
        )
    axes[0].set_xscale("log")
    axes[0].set_xlabel("episode")
    axes[1].set_xlabel(f"environment steps (blocks of {results['steps_per_update']})")
    for ax in axes:
        ax.set_yscale("log")
        ax.set_ylabel("steps to goal" if ax is axes[0] else "steps per goal-reaching episode")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    fig.suptitle(
        f"Mountain Car, same tile coding, {results['runs']} runs "
        f"(step limit {results['max_steps']})"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_int, default=10)
    parser.add_argument("--out", type=output_folder, required=True)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--updates", type=positive_int, default=16, help="blocks of experience")
    parser.add_argument("--steps-per-update", type=positive_int, default=5000)
    parser.add_argument("--epsilon", type=positive_float, default=2.0, help="REPS KL bound")
    parser.add_argument(
        "--cars", type=positive_int, default=10, help="REPS cars sampling in parallel"
    )
    parser.add_argument(
        "--reuse",
        type=non_negative_int,
        default=1,
        help="REPS blocks of samples re-used (footnote 2)",
    )
    parser.add_argument(
        "--actor", default="wml", choices=["wml", "regression"], help="REPS actor fit"
    )
    parser.add_argument("--actor-prior", default="mixture", choices=["mixture", "current"])
    parser.add_argument("--actor-ridge", type=non_negative_float, default=1.0)
    add_entropy_loss_argument(parser)
    parser.add_argument(
        "--dual-iterations", type=positive_int, default=300, help="REPS critic's cap"
    )
    parser.add_argument(
        "--max-steps", type=positive_int, default=1000, help="step limit per episode"
    )
    parser.add_argument("--start", default="uniform", choices=["uniform", "valley"])
    parser.add_argument("--workers", type=workers, default=os.cpu_count() or 1)
    parser.add_argument(
        "--methods", nargs="+", default=["reps", "sarsa"], choices=["reps", "sarsa"]
    )
    parser.add_argument("--figure", type=output_file, default=None, help="also copy the PNG here")
    args = parser.parse_args()
    if args.runs <= 0 or args.updates <= 0:
        parser.error("--runs and --updates must be positive")

    common = {"max_steps": args.max_steps, "start": args.start}
    params = {
        "seed": args.seed,
        "updates": args.updates,
        "steps_per_update": args.steps_per_update,
        "reps": {
            "epsilon": args.epsilon,
            "steps_per_update": args.steps_per_update,
            "cars": args.cars,
            "reuse": args.reuse,
            "actor": args.actor,
            "actor_prior": args.actor_prior,
            "actor_ridge": args.actor_ridge,
            "dual_iterations": args.dual_iterations,
            **common,
        },
        "sarsa": {"alpha": SARSA_ALPHA, "lam": SARSA_LAMBDA, "epsilon": SARSA_EPSILON, **common},
    }
    if args.entropy_loss is not None:
        params["reps"]["entropy_loss"] = args.entropy_loss
    tasks = [(m, r, params) for r in range(args.runs) for m in args.methods]
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    raw: dict[str, list[dict | None]] = {"reps": [None] * args.runs, "sarsa": [None] * args.runs}
    bar = progress_bar(len(tasks), "mountain car", unit="run")
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_one, t) for t in tasks]
        for done, future in enumerate(as_completed(futures), 1):
            method, run, data = future.result()
            raw[method][run] = data
            bar(done, len(tasks), {"last": method})
    bar.close()
    wall = time.perf_counter() - t0
    bin_edges = np.arange(args.updates + 1) * args.steps_per_update
    results = {
        "runs": args.runs,
        "updates": args.updates,
        "steps_per_update": args.steps_per_update,
        "max_steps": args.max_steps,
        "start": args.start,
        "params": params,
        "wall_seconds": wall,
        "workers": args.workers,
        "methods": {m: summarise(raw[m], bin_edges) for m in args.methods},
    }
    # {method: {"curve": [...]}} at the top level, plus the run's metadata.
    out = {**results["methods"], "meta": {k: v for k, v in results.items() if k != "methods"}}
    (args.out / "results.json").write_text(strict_json(out, indent=1) + "\n")
    (args.out / "runs.json").write_text(strict_json(raw) + "\n")
    png = args.out / "mountain_car.png"
    plot(results, bin_edges, png)
    if args.figure is not None:
        args.figure.write_bytes(png.read_bytes())
    summary = {m: r["final"] for m, r in results["methods"].items()}
    print(f"final steps to goal {summary}, wall {wall:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(run_script(main))
