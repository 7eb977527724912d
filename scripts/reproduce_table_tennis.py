"""The paper's table-tennis experiment: initial gatings × methods × seeds.

For every initial policy (``uniform``, ``distance:T`` for the distance prior with temperature T,
or a policy file) and every method (REPS variants ``plain``, ``remedy``, ...; the other learners
``reinforce``, ``enac``, ``thompson`` with their tuned defaults), trains ``--seeds`` runs and
evaluates the initial and the final gatings on ``--eval-episodes`` fresh episodes (95% Wilson
intervals pooled over seeds, and a t interval of the seeds' rates). ``--oracle-balls N`` runs the
selection oracle on N fresh balls and marks it on the figure. Writes DIR/results.json,
DIR/table_tennis_learning_curves.png (mean ± one standard deviation over seeds against the
number of episodes) and the runs' folders under DIR/runs/.

    python scripts/reproduce_table_tennis.py --seeds 3 --iterations 30 --out runs/tt
    python scripts/reproduce_table_tennis.py --quick --out runs/tt-quick   # ~4,600 episodes

``--quick`` compares every method from the uniform gating with a small budget; it is a smoke
test of the comparison, not the study (5 seeds, rally and default, the convergence map).
"""

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # BLAS threads only contend with MuJoCo's

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from tabletennis.backends import LocalBackend  # noqa: E402
from tabletennis.evaluation import evaluate, wilson_interval  # noqa: E402
from tabletennis.io.plots import PAPER_RATES, experiment_curves  # noqa: E402
from tabletennis.oracle import oracle  # noqa: E402
from tabletennis.policy.gating import DEFAULT_TEMPERATURE, initial_policy  # noqa: E402
from tabletennis.policy.learners import METHODS  # noqa: E402
from tabletennis.primitives.library import default_library, load_library  # noqa: E402
from tabletennis.stimulus.source import BallSource  # noqa: E402
from tabletennis.training import TrainingConfig, train  # noqa: E402

EVAL_SEED_OFFSET = 10_000  # evaluation seeds differ from every training seed
ORACLE_SEED = 20_000  # the oracle's balls differ from every training and evaluation ball
#: ``--quick``: every method from the uniform gating, a small budget (explicit flags override).
QUICK = dict(
    inits=["uniform"],
    methods=["plain", "remedy", "reinforce", "enac", "thompson"],
    seeds=2,
    iterations=3,
    episodes_per_iteration=80,
    eval_episodes=150,
    oracle_balls=16,
)


def parse_init(spec: str) -> tuple[str, float]:
    name, _, temp = spec.partition(":")
    return name, float(temp) if temp else DEFAULT_TEMPERATURE


def method_options(method: str, args: argparse.Namespace) -> dict:
    if method in METHODS and method != "reps":
        return {"method": method}  # another learner, with its tuned meta-parameters
    if method == "plain":
        return {}
    if method == "entropy":
        return {"entropy_loss": args.entropy_loss}
    if method == "reuse":
        return {"reuse": args.reuse}
    if method == "null":
        return {"null_correction": True}
    if method == "remedy":
        return {"null_correction": True, "reuse": args.reuse}
    if method == "remedy+entropy":
        return {"null_correction": True, "reuse": args.reuse, "entropy_loss": args.entropy_loss}
    raise ValueError(
        f"unknown method {method!r} (plain, entropy, reuse, null, remedy, ..., reinforce, enac, "
        "thompson)"
    )


def one_run(job: dict) -> dict:
    config = TrainingConfig(**job["config"])
    backend = LocalBackend(job["threads"])
    t0 = time.perf_counter()
    result = train(config, backend=backend)
    seconds = time.perf_counter() - t0
    library = load_library(config.library_file)
    source = BallSource(config.launcher)
    final = evaluate(
        result.policy,
        episodes=job["eval_episodes"],
        library=library,
        source=source,
        seed=EVAL_SEED_OFFSET + config.seed,
        backend=backend,
    )
    greedy = None
    if job["greedy_eval"]:
        greedy = evaluate(
            result.policy,
            episodes=job["eval_episodes"],
            library=library,
            source=source,
            seed=EVAL_SEED_OFFSET + config.seed,
            backend=backend,
            greedy=True,
        ).to_dict()
    return {
        "key": job["key"],
        "seed": config.seed,
        "final_greedy": greedy,
        "curve": [m["success_rate"] for m in result.metrics],
        "entropy": [m["entropy"] for m in result.metrics],
        "gating_kl": [m["gating_kl"] for m in result.metrics],
        "final": final.to_dict(),
        "train_seconds": seconds,
        "seconds_per_iteration": seconds / config.iterations,
    }


def initial_evaluation(job: dict) -> dict:
    name, temperature = parse_init(job["init"])
    backend = LocalBackend(job["threads"])
    library = load_library(job["library_file"])
    policy = initial_policy(name, library, temperature=temperature)
    res = evaluate(
        policy,
        episodes=job["eval_episodes"],
        library=library,
        source=BallSource(job["launcher"]),
        seed=EVAL_SEED_OFFSET,
        backend=backend,
    )
    return {"key": job["init"], "initial": res.to_dict()}


def oracle_evaluation(job: dict) -> dict:
    """The selection oracle (best primitive per ball) on fresh balls of the launcher."""
    library = load_library(job["library_file"])
    incoming = BallSource(job["launcher"]).draw(
        0, job["balls"], np.random.default_rng([ORACLE_SEED, 0])
    )
    res = oracle(
        library,
        incoming.balls,
        stimulus=incoming.stimulus,
        generalize=True,
        backend=LocalBackend(job["threads"]),
    )
    return res.to_dict() | {"ci95": list(wilson_interval(round(res.success_rate * res.stimuli),
                                                          res.stimuli))}  # fmt: skip


def seed_interval(values: list[float]) -> list[float]:
    """The 95% t interval of the mean of the seeds' rates (a point when there is one seed)."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return [float(x.mean())] * 2
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return [float(x.mean() - half), float(x.mean() + half)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inits", nargs="+", default=["uniform", "distance:0.01"])
    parser.add_argument("--methods", nargs="+", default=["plain", "remedy"])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--episodes-per-iteration", type=int, default=400)
    parser.add_argument("--epsilon", type=float, default=0.5)
    parser.add_argument("--entropy-loss", type=float, default=0.1)
    parser.add_argument("--reuse", type=int, default=2)
    parser.add_argument("--eval-episodes", type=int, default=4000)
    parser.add_argument("--library", type=Path, help="library file (default: the packaged one)")
    parser.add_argument("--greedy-eval", action="store_true", help="also evaluate greedily")
    parser.add_argument("--oracle", type=float, default=None, help="oracle success rate, if known")
    parser.add_argument("--oracle-balls", type=int, default=0, help="run the oracle on N balls")
    parser.add_argument("--launcher", default="default", help="launcher preset of the balls")
    parser.add_argument("--quick", action="store_true", help="every method, a small budget")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel processes")
    parser.add_argument("--threads", type=int, default=None, help="simulation threads per run")
    parser.add_argument("--out", type=Path, required=True)
    if "--quick" in sys.argv[1:]:
        parser.set_defaults(**QUICK)
    args = parser.parse_args()
    threads = args.threads or max(1, (os.cpu_count() or 1) // args.jobs)
    # a snapshot of the library, so that every run and evaluation uses the same primitives
    library_file = args.out / "library.json"
    if not library_file.exists():
        args.out.mkdir(parents=True, exist_ok=True)
        (load_library(args.library) if args.library else default_library()).save(library_file)
    library_file = str(library_file)

    jobs = []
    for init in args.inits:
        name, temperature = parse_init(init)
        for method in args.methods:
            for seed in range(args.seeds):
                folder = args.out / "runs" / f"{init.replace(':', '-')}_{method}_s{seed}"
                config = dict(
                    init=name,
                    temperature=temperature,
                    iterations=args.iterations,
                    episodes_per_iteration=args.episodes_per_iteration,
                    epsilon=args.epsilon,
                    seed=seed,
                    launcher=args.launcher,
                    out=str(folder),
                    resume=True,
                    library_file=library_file,
                    **method_options(method, args),
                )
                jobs.append(
                    {
                        "key": [init, method],
                        "config": config,
                        "threads": threads,
                        "eval_episodes": args.eval_episodes,
                        "greedy_eval": args.greedy_eval,
                    }
                )
    init_jobs = [
        {
            "init": i,
            "threads": threads,
            "eval_episodes": args.eval_episodes,
            "library_file": library_file,
            "launcher": args.launcher,
        }
        for i in args.inits
    ]
    oracle_job = {
        "balls": args.oracle_balls,
        "library_file": library_file,
        "launcher": args.launcher,
        "threads": threads,
    }
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        initial = list(pool.map(initial_evaluation, init_jobs))
        oracle_result = oracle_evaluation(oracle_job) if args.oracle_balls > 0 else None
        if oracle_result is not None:
            print(f"oracle {oracle_result['success_rate']:.3f}", file=sys.stderr)
        runs = []
        for r in pool.map(one_run, jobs):
            runs.append(r)
            print(
                f"{r['key']} seed {r['seed']}: {r['curve'][0]:.3f} -> "
                f"{r['final']['success_rate']:.3f} ({r['seconds_per_iteration']:.1f} s/iter)",
                file=sys.stderr,
            )

    results: dict = {
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "paper": {k: v for k, v in PAPER_RATES.items()},
        "oracle": oracle_result["success_rate"] if oracle_result else args.oracle,
        "oracle_run": oracle_result,
        "seconds": time.perf_counter() - t0,
        "library": load_library(library_file).fingerprint,
        "inits": {},
    }
    curves = {}
    for ini in initial:
        results["inits"][ini["key"]] = {"initial": ini["initial"], "methods": {}}
    for init in args.inits:
        for method in args.methods:
            rs = [r for r in runs if r["key"] == [init, method]]
            finals = [r["final"] for r in rs]
            succ = sum(f["successes"] for f in finals)
            n = sum(f["episodes"] for f in finals)
            results["inits"][init]["methods"][method] = {
                "curve": np.mean([r["curve"] for r in rs], axis=0).tolist(),
                "curves": [r["curve"] for r in rs],
                "entropy": np.mean([r["entropy"] for r in rs], axis=0).tolist(),
                "final_per_seed": [f["success_rate"] for f in finals],
                "final_ci95_per_seed": [f["ci95"] for f in finals],
                "final": succ / n,
                "final_ci95_pooled": list(wilson_interval(succ, n)),
                "final_std_over_seeds": float(np.std([f["success_rate"] for f in finals])),
                "final_ci95_over_seeds": seed_interval([f["success_rate"] for f in finals]),
                "final_greedy_per_seed": [
                    r["final_greedy"]["success_rate"] for r in rs if r["final_greedy"]
                ],
                "seconds_per_iteration": float(np.mean([r["seconds_per_iteration"] for r in rs])),
            }
            curves[f"{init} {method}"] = np.array([r["curve"] for r in rs])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    experiment_curves(
        curves,
        args.out / "table_tennis_learning_curves.png",
        ceiling=results["oracle"],
        title=f"{args.launcher}: gating learners, REPS ε={args.epsilon}, "
        f"{args.episodes_per_iteration} episodes/iteration",
        episodes_per_iteration=args.episodes_per_iteration,
    )
    print(json.dumps({k: v for k, v in results.items() if k != "inits"}))
    for init, block in results["inits"].items():
        print(f"{init}: initial {block['initial']['success_rate']:.3f}")
        for method, m in block["methods"].items():
            lo, hi = m["final_ci95_pooled"]
            slo, shi = m["final_ci95_over_seeds"]
            print(
                f"  {method}: final {m['final']:.3f} [{lo:.3f}, {hi:.3f}] (seeds' t interval "
                f"[{slo:.3f}, {shi:.3f}]) per seed "
                + ", ".join(f"{x:.3f}" for x in m["final_per_seed"])
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
