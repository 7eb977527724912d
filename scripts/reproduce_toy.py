"""Reproduce Figure 1 of the REPS paper: REPS, NAC and vanilla PG on the three toy problems.

    python scripts/reproduce_toy.py --runs 150 --out results/toy

Writes DIR/results.json ({problem: {method: {curve, final, optimum, ...}}}) and one PNG per
problem (mean exact average reward against policy updates, the band from the 25th to the 75th
percentile of the runs, the optimum dashed).
All methods start from the same random initial policies; work is split into fixed chunks of
runs, each seeded by (seed, problem, method, chunk), so results do not depend on the workers.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from reps.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads: one process per core, no BLAS threads

import numpy as np  # noqa: E402

from reps.benchmarks.baselines import (  # noqa: E402
    TUNED_PATH,
    GradientConfig,
    NaturalActorCritic,
    VanillaPolicyGradient,
    tuned_config,
)
from reps.benchmarks.learning_curves import learning_curves  # noqa: E402
from reps.benchmarks.toy import double_chain, random_policies, single_chain, two_state  # noqa: E402
from reps.mdp import optimal_average_reward  # noqa: E402
from reps.policy_iteration import REPSLearner  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    add_entropy_loss_argument,
    json_file,
    non_negative_float,
    non_negative_int,
    output_folder,
    positive_float,
    positive_int,
    run_script,
    workers,
)

PROBLEMS = {"two_state": two_state, "single_chain": single_chain, "double_chain": double_chain}
METHODS = ("reps", "nac", "vanilla_pg")
LABELS = {
    "reps": "REPS policy iteration",
    "nac": "Natural Actor-Critic",
    "vanilla_pg": "Vanilla PG",
}
CHUNK = 25
REPS_EPSILON = 2.0
REPS_REUSE = 20  # footnote 2: critic on the last 20 + 1 iterations, actor from their mixture
REPS_PIN_UNSUPPORTED = True  # pin θ on sampled classes with one-sided flow (policy_iteration)
REPS_MIXTURE = "visits"  # the actor's prior with re-use: the visit-weighted mixture policy


def run_chunk(
    problem: str,
    method: str,
    config: dict,
    seed: int,
    chunk: int,
    runs: int,
    updates: int,
    steps: int,
    init_scale: float = 1.0,
) -> tuple[int, np.ndarray]:
    """Learning curves (runs, updates + 1) of one chunk of runs of one method on one problem."""
    mdp = PROBLEMS[problem]()
    p_index = list(PROBLEMS).index(problem)
    # The initial policies depend on (seed, problem, chunk) only: the same for every method.
    rng = np.random.default_rng([seed, p_index, chunk])
    policies = random_policies(mdp, runs, rng, scale=init_scale)
    features = np.eye(mdp.n_states)
    if method == "reps":
        learner = REPSLearner(policies, features, **config)
    else:
        cls = NaturalActorCritic if method == "nac" else VanillaPolicyGradient
        learner = cls(policies, GradientConfig(**config))
    rng = np.random.default_rng([seed, p_index, METHODS.index(method), chunk, 1])
    return chunk, learning_curves(mdp, learner, updates, steps, rng)


def run_all(
    tasks: list[tuple[str, str, dict]],
    runs: int,
    updates: int,
    steps: int,
    seed: int,
    workers: int,
    desc: str = "toy",
    init_scale: float = 1.0,
) -> dict[tuple[str, str, int], np.ndarray]:
    """Run every (problem, method, config index) task over ``runs`` runs in parallel chunks.

    Args:
        tasks: (problem, method, config) triples.
        runs: runs per task.
        updates: policy updates per run.
        steps: samples per update.
        seed: the base seed.
        workers: processes.
        desc: progress-bar label.
        init_scale: spread of the random initial policies (``reps.benchmarks.toy.random_policies``).

    Returns:
        {(problem, method, task index): curves (runs, updates + 1)}.
    """
    from tqdm import tqdm

    chunks = [(c, min(CHUNK, runs - c * CHUNK)) for c in range((runs + CHUNK - 1) // CHUNK)]
    parts: dict[tuple[str, str, int], dict[int, np.ndarray]] = {}
    jobs = [(i, t, c, n) for i, t in enumerate(tasks) for c, n in chunks]
    with (
        ProcessPoolExecutor(max_workers=workers) as pool,
        tqdm(total=len(jobs), desc=desc, unit="chunk", file=sys.stderr, leave=False) as bar,
    ):
        futures = {
            pool.submit(run_chunk, t[0], t[1], t[2], seed, c, n, updates, steps, init_scale): (
                i,
                t,
            )
            for i, t, c, n in jobs
        }
        for future in as_completed(futures):
            i, t = futures[future]
            chunk, curves = future.result()
            parts.setdefault((t[0], t[1], i), {})[chunk] = curves
            bar.update(1)
    return {k: np.vstack([v[c] for c in sorted(v)]) for k, v in parts.items()}


def plot_problem(
    problem: str, results: dict, optimum: float, path: Path, init_scale: float = 1.0
) -> None:
    """Mean average reward against policy updates, the runs' interquartile band, the optimum."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=120)
    colors = {"reps": "tab:red", "nac": "tab:blue", "vanilla_pg": "tab:green"}
    for method in METHODS:
        mean = np.asarray(results[method]["curve"])
        low, high = np.asarray(results[method]["q25"]), np.asarray(results[method]["q75"])
        x = np.arange(mean.size)
        ax.plot(x, mean, color=colors[method], label=LABELS[method])
        ax.fill_between(x, low, high, color=colors[method], alpha=0.15, lw=0)
    ax.axhline(optimum, color="k", ls="--", lw=1, label=f"optimum ({optimum:g})")
    ax.set_xlabel("policy updates")
    ax.set_ylabel("average reward")
    title = problem.replace("_", " ").title()
    if init_scale != 1.0:
        title += f" (initial logits N(0, {init_scale:g}²))"
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def method_configs(
    tuned: Path, epsilon: float, reuse: int = 0, entropy_loss: float | None = None
) -> dict[str, dict[str, dict]]:
    """The meta-parameters of every method on every problem (baselines from the tuning record).

    REPS's ``entropy_loss`` (nats per update) appears in its config only when it is set.
    """
    reps: dict = {
        "epsilon": epsilon,
        "reuse": reuse,
        "pin_unsupported": REPS_PIN_UNSUPPORTED,
        "mixture": REPS_MIXTURE,
    }
    if entropy_loss is not None:
        reps["entropy_loss"] = entropy_loss
    out: dict[str, dict[str, dict]] = {}
    for problem in PROBLEMS:
        out[problem] = {"reps": dict(reps)}
        for method in ("nac", "vanilla_pg"):
            c = tuned_config(method, problem, tuned)
            out[problem][method] = {
                "learning_rate": c.learning_rate,
                "momentum": c.momentum,
                "ridge": c.ridge,
            }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--runs", type=positive_int, default=150, help="learning runs (default 150)"
    )
    parser.add_argument("--out", type=output_folder, required=True, help="output directory")
    parser.add_argument("--updates", type=positive_int, default=100, help="policy updates per run")
    parser.add_argument(
        "--steps", type=positive_int, default=200, help="samples per update (paper: 200)"
    )
    parser.add_argument(
        "--epsilon", type=positive_float, default=REPS_EPSILON, help="REPS KL bound"
    )
    parser.add_argument(
        "--reuse", type=non_negative_int, default=REPS_REUSE, help="REPS sample re-use (footnote 2)"
    )
    parser.add_argument(
        "--init-scale",
        type=non_negative_float,
        default=1.0,
        help="spread of the random initial policies: logits N(0, s^2) (default 1; 0 = uniform)",
    )
    add_entropy_loss_argument(parser)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--workers", type=workers, default=os.cpu_count() or 1)
    parser.add_argument("--tuned", type=json_file, default=TUNED_PATH, help="tuning record (JSON)")
    args = parser.parse_args(argv)
    if args.runs <= 0 or args.updates <= 0 or args.steps <= 0 or not args.epsilon > 0:
        parser.error("--runs, --updates, --steps and --epsilon must be positive")
    if args.reuse < 0:
        parser.error("--reuse must be >= 0")
    if not args.init_scale >= 0:
        parser.error("--init-scale must be >= 0")
    configs = method_configs(args.tuned, args.epsilon, args.reuse, args.entropy_loss)
    tasks = [(p, m, configs[p][m]) for p in PROBLEMS for m in METHODS]
    start = time.perf_counter()
    curves = run_all(
        tasks,
        args.runs,
        args.updates,
        args.steps,
        args.seed,
        args.workers,
        init_scale=args.init_scale,
    )
    elapsed = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    for i, (problem, method, config) in enumerate(tasks):
        c = curves[(problem, method, i)]
        optimum = optimal_average_reward(PROBLEMS[problem]())
        results.setdefault(problem, {})[method] = {
            "curve": c.mean(axis=0).tolist(),
            "std": c.std(axis=0).tolist(),
            "q25": np.percentile(c, 25, axis=0).tolist(),
            "q75": np.percentile(c, 75, axis=0).tolist(),
            "final": float(c[:, -1].mean()),
            "final_std": float(c[:, -1].std()),
            "optimum": optimum,
            "fraction_optimal": float(np.mean(c[:, -1] >= 0.99 * optimum)),
            "config": config,
        }
    for problem in PROBLEMS:
        plot_problem(
            problem,
            results[problem],
            results[problem]["reps"]["optimum"],
            args.out / f"toy_{problem}.png",
            init_scale=args.init_scale,
        )
    meta = {
        "runs": args.runs,
        "updates": args.updates,
        "steps": args.steps,
        "seed": args.seed,
        "init_scale": args.init_scale,
        "sampling": "stationary",
        "seconds": elapsed,
    }
    (args.out / "results.json").write_text(strict_json({**results, "meta": meta}, indent=1))
    for problem in PROBLEMS:
        finals = ", ".join(f"{m} {results[problem][m]['final']:.3f}" for m in METHODS)
        print(f"{problem}: {finals} (optimum {results[problem]['reps']['optimum']:g})")
    print(f"{elapsed:.1f} s with {args.workers} workers")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
