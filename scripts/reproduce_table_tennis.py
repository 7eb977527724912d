"""The table-tennis studies: the gating learners' learning curves and REPS's convergence map.

Study ``curves``: every method (``--methods``: REPS ``plain`` and ``remedy`` = null-corrected fit
plus re-use of the last ``--reuse`` iterations; ``reinforce``, ``enac``, ``thompson``,
``linucb`` with their tuned defaults) from the uniform gating (or ``--curve-inits``; the labels
of other starts are 'METHOD from SPEC') on every launcher (``--launchers``), ``--seeds`` runs
of ``--iterations`` × ``--episodes-per-iteration``; the final gating of every run is evaluated
on ``--eval-episodes`` fresh episodes (seed
``EVAL_SEED + seed``, the same balls for every method); 95% t intervals over the seeds and pooled
Wilson intervals. Figure: one panel per launcher, mean ± one standard deviation over seeds
against the number of episodes, the final evaluations as error bars, the oracle dashed.

Study ``map``: plain REPS and the remedy (``--map-variants``), final success (fresh episodes,
``--map-eval-episodes``) and final entropy (mean over ``ENTROPY_BALLS`` fixed stimuli) against
ε (``--map-epsilons``) × episodes per iteration (``--map-episodes``) × initial gating
(``--map-inits``), on every launcher; every cell trains for the same ``--map-budget`` episodes
(budget // M iterations), ``--map-seeds`` seeds. Figures: one per launcher × variant, a row per
initial gating (with its measured start rate), success and entropy heat maps.

Initial gatings: ``uniform``; ``distance:T`` (the distance prior at temperature T m²);
``distance@R`` (the distance prior at the temperature whose expected success on the oracle's
balls is closest to R); ``poor@R`` (a deliberately poor, confident prior: the distance prior at
T = 0.01 centred on the wrong primitives, those nearest the ball's hitting point shifted
sideways by d, with d chosen so that its expected success on the oracle's balls is closest to
R). The expected success of a gating on the oracle's balls is exact, Σ_k π(k | s_n) returned(n,
k) averaged over the balls, from the oracle's outcome matrix (no further simulation); each
initial gating's start rate is then measured on fresh episodes. The oracle (every primitive
against each of ``--oracle-balls`` fixed balls) runs once per launcher.

    python scripts/reproduce_table_tennis.py --quick --out runs/tt-quick      # a few minutes
    python scripts/reproduce_table_tennis.py --study curves --seeds 5 --out runs/tt16
    python scripts/reproduce_table_tennis.py --study map --out runs/tt16

Files in DIR: ``library.json`` (the snapshot every run uses), ``oracle/LAUNCHER.json``,
``inits/LAUNCHER/SPEC.json`` (the calibrated initial gatings), ``runs/KEY/`` (training
folders), ``jobs/KEY.json`` (each finished job), ``results.json`` (rewritten after every job),
``curves.png`` and ``convergence_map_LAUNCHER_VARIANT.png``. Every file is written atomically;
a killed study continues where it stopped when the same command is run again (finished jobs
are read back, unfinished runs resume from their checkpoints). Jobs run in ``--jobs`` processes,
each with one ``LocalBackend`` of ``--threads`` simulation threads kept for all its jobs.
"""

from __future__ import annotations

from reps.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads: BLAS threads only contend with MuJoCo's

import argparse  # noqa: E402
import functools  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterable  # noqa: E402
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402
from tqdm import tqdm  # noqa: E402

from reps.softmax import mean_entropy  # noqa: E402
from tabletennis.base.files import atomic_write_text  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_float,
    non_negative_int,
    output_folder,
    positive_float,
    positive_int,
    run_script,
    workers,
)
from tabletennis.io.plots import curve_panels, heat_maps  # noqa: E402
from tabletennis.learning.training import TrainingConfig, train  # noqa: E402
from tabletennis.physics.outcomes import Outcome  # noqa: E402
from tabletennis.physics.profiles import DEFAULT_PROFILE  # noqa: E402
from tabletennis.policy.features import StimulusFeatures  # noqa: E402
from tabletennis.policy.gating import (  # noqa: E402
    DEFAULT_TEMPERATURE,
    GatingPolicy,
    distance_prior_weights,
    initial_policy,
    library_fingerprint,
)
from tabletennis.policy.learners import METHODS  # noqa: E402
from tabletennis.primitives.library import (  # noqa: E402
    PrimitiveLibrary,
    default_library,
    load_library,
)
from tabletennis.runs.backends import LocalBackend  # noqa: E402
from tabletennis.runs.evaluation import evaluate, wilson_interval  # noqa: E402
from tabletennis.runs.options import EpisodeOptions  # noqa: E402
from tabletennis.runs.oracle import oracle  # noqa: E402
from tabletennis.stimulus.launcher import PRESETS  # noqa: E402
from tabletennis.stimulus.source import BallSource  # noqa: E402

EVAL_SEED = 10_000  # evaluation seeds differ from every training seed
ORACLE_SEED = 20_000  # the oracle's balls differ from every training and evaluation ball
ENTROPY_SEED = 30_000  # the fixed stimuli on which final entropies are measured
ENTROPY_BALLS = 500
#: The screening rule of a stalled map cell (``compare_variants``): entropy (nats), success gap.
STALL_ENTROPY = 0.5
STALL_GAP = 0.1
#: The REPS variants (TrainingConfig options): the paper's sample-based REPS (``plain``) and its
#: remedies, and model-based REPS (``model``: the linear reward model, at ``--model-epsilon``).
VARIANTS = {
    "plain": lambda a: {"reps_model": "none"},
    "model": lambda a: {"reps_model": "linear", "epsilon": a.model_epsilon},
    "remedy": lambda a: {"reps_model": "none", "null_correction": True, "reuse": a.reuse},
    "entropy": lambda a: {"reps_model": "none", "entropy_loss": a.entropy_loss},
    "null": lambda a: {"reps_model": "none", "null_correction": True},
    "reuse": lambda a: {"reps_model": "none", "reuse": a.reuse},
}
ALL_METHODS = [*VARIANTS, *(m for m in METHODS if m != "reps")]
#: Grids of the calibrated initial gatings: distance temperatures (m²), lateral shifts (m).
TEMPERATURE_GRID = np.geomspace(1e-3, 10.0, 81)
SHIFT_GRID = np.linspace(-1.5, 1.5, 121)
#: ``--quick``: both studies, a small budget (explicit flags override).
QUICK = dict(
    launchers=["default", "rally"],
    seeds=1,
    iterations=2,
    episodes_per_iteration=40,
    eval_episodes=60,
    oracle_balls=8,
    map_epsilons=[0.5, 2.0],
    map_episodes=[20, 40],
    map_budget=80,
    map_inits=["uniform", "poor@0.24"],
    map_seeds=1,
    map_eval_episodes=40,
)


# ---------------------------------------------------------------------------------------------
# Workers: one backend per process, kept for all its jobs
# ---------------------------------------------------------------------------------------------

_THREADS: int | None = None


def _init_worker(threads: int | None) -> None:
    global _THREADS
    _THREADS = threads


@functools.cache
def _backend() -> LocalBackend:
    return LocalBackend(_THREADS)


@functools.cache
def _library(path: str) -> PrimitiveLibrary:
    return load_library(path)


def oracle_balls(launcher: str, n: int):
    """The oracle's fixed balls of a launcher (``IncomingBalls``)."""
    return BallSource(launcher).draw(0, n, np.random.default_rng([ORACLE_SEED, 0]))


@functools.cache
def entropy_stimuli(launcher: str):
    """The fixed stimuli on which a final gating's mean entropy is measured."""
    rng = np.random.default_rng([ENTROPY_SEED, 0])
    return BallSource(launcher).draw(0, ENTROPY_BALLS, rng).stimulus


def gating_entropy(policy: GatingPolicy, launcher: str) -> float:
    """Mean entropy (nats) of a gating over the launcher's fixed stimuli."""
    return mean_entropy(policy.log_probabilities(entropy_stimuli(launcher)))


def run_job(job: dict) -> dict:
    """Run one job ('oracle', 'initial' or 'train') on this process's backend."""
    library = _library(job["library_file"])
    launcher = job["launcher"]
    t0 = time.perf_counter()
    if job["kind"] == "oracle":
        incoming = oracle_balls(launcher, job["balls"])
        res = oracle(
            library,
            incoming.balls,
            stimulus=incoming.stimulus,
            backend=_backend(),
            options=EpisodeOptions(generalize=True),
        )
        n = res.stimuli
        returned = res.labels == Outcome.RETURNED
        return (
            job
            | res.to_dict()
            | {
                "ci95": list(wilson_interval(int(returned.any(axis=1).sum()), n)),
                "returned": returned.astype(int).tolist(),
                "seconds": time.perf_counter() - t0,
            }
        )
    if job["kind"] == "initial":
        name, temperature = job["init"]
        policy = initial_policy(name, library, temperature=temperature)
        res = evaluate(
            policy,
            episodes=job["eval_episodes"],
            library=library,
            source=BallSource(launcher),
            seed=EVAL_SEED,
            backend=_backend(),
        )
        return job | {
            "initial": res.to_dict(),
            "entropy": gating_entropy(policy, launcher),
            "seconds": time.perf_counter() - t0,
        }
    out = Path(job["config"]["out"])
    config = TrainingConfig.from_flat(
        job["config"] | {"resume": (out / "checkpoint.json").exists()}
    )
    result = train(config, library=library, backend=_backend())
    train_seconds = time.perf_counter() - t0
    final, final_greedy = (
        evaluate(
            result.policy,
            episodes=job["eval_episodes"],
            library=library,
            source=BallSource(launcher),
            seed=EVAL_SEED + config.seed,
            backend=_backend(),
            options=EpisodeOptions(greedy=greedy),
        )
        for greedy in (False, True)
    )
    return job | {
        "curve": [m["success_rate"] for m in result.metrics],
        "entropy": [m["entropy"] for m in result.metrics],
        "gating_kl": [m["gating_kl"] for m in result.metrics],
        "final": final.to_dict(),
        "final_greedy": final_greedy.to_dict(),
        "final_entropy": gating_entropy(result.policy, launcher),
        "train_seconds": train_seconds,
        "seconds": time.perf_counter() - t0,
        "episodes_trained": config.iterations * config.episodes_per_iteration,
    }


def run_all(jobs: list[dict], out: Path, args: argparse.Namespace, after: Callable) -> list:
    """Run the jobs not finished yet, writing each result to out/jobs/KEY.json as it ends."""
    done = {j["key"]: _read_job(out, j) for j in jobs}
    todo = [j for j in jobs if done[j["key"]] is None]
    bar = tqdm(
        total=sum(j["cost"] for j in todo),
        unit="episode",
        file=sys.stderr,
        desc=f"{len(todo)} of {len(jobs)} jobs",
        smoothing=0.05,
    )

    def finished(result: dict) -> None:
        atomic_write_text(out / "jobs" / f"{result['key']}.json", strict_json(result) + "\n")
        done[result["key"]] = result
        bar.update(result["cost"])
        rate = result.get("final", result.get("initial", result)).get("success_rate")
        bar.set_postfix_str(f"{result['key']}: {rate:.3f}")
        after()

    if args.jobs <= 1:
        _init_worker(args.threads)
        for job in todo:
            finished(run_job(job))
    else:
        with ProcessPoolExecutor(
            args.jobs, initializer=_init_worker, initargs=(args.threads,)
        ) as pool:
            pending = {pool.submit(run_job, j) for j in todo}
            while pending:
                complete, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in complete:
                    finished(future.result())
    bar.close()
    return [done[j["key"]] for j in jobs]


def _read_job(out: Path, job: dict) -> dict | None:
    """The finished result of ``job`` in out/jobs, None if not there yet.

    Raises SystemExit when the stored result was made by a job with other settings (the key
    names a job, not its budget: another --iterations, say, needs another --out).
    """
    path = out / "jobs" / f"{job['key']}.json"
    if not path.is_file():
        return None
    result = json.loads(path.read_text())
    mine = json.loads(json.dumps(job))
    if {k: result.get(k) for k in mine} != mine:
        raise SystemExit(
            f"{path} was made with other settings than this study's: use another --out"
        )
    return result


# ---------------------------------------------------------------------------------------------
# Initial gatings
# ---------------------------------------------------------------------------------------------


def expected_success(policy: GatingPolicy, stimulus, returned: np.ndarray) -> float:
    """The exact expected success of a gating on the oracle's balls: mean Σ_k π(k | s) R(n, k)."""
    return float(np.mean(np.sum(policy.probabilities(stimulus) * returned, axis=1)))


def shifted_prior(library: PrimitiveLibrary, shift: float) -> GatingPolicy:
    """The distance prior (T = 0.01) choosing the primitives nearest the hitting point + shift·ŷ."""
    features = StimulusFeatures()
    hitting = np.asarray(library.hitting_points, dtype=float).reshape(-1, 3) - [0.0, shift, 0.0]
    W = distance_prior_weights(hitting, features, DEFAULT_TEMPERATURE)
    return GatingPolicy(W, features, library_fingerprint(library), f"poor(shift={shift:+.3f} m)")


def calibrate(
    make: Callable[[float], GatingPolicy], grid: Iterable[float], target: float, stimulus, returned
) -> tuple[float, float]:
    """The grid value whose gating's expected success is closest to ``target`` (and that rate)."""
    rates = [(abs(expected_success(make(x), stimulus, returned) - target), abs(x), x) for x in grid]
    _, _, best = min(rates)
    return float(best), expected_success(make(best), stimulus, returned)


def resolve_init(
    spec: str, launcher: str, library: PrimitiveLibrary, oracle_result: dict, out: Path
) -> dict:
    """The TrainingConfig ``init``/``temperature`` of an initial-gating spec on a launcher."""
    incoming = oracle_balls(launcher, oracle_result["stimuli"])
    returned = np.asarray(oracle_result["returned"], dtype=float)
    if spec == "uniform":
        policy = initial_policy("uniform", library)
        return {
            "init": "uniform",
            "temperature": DEFAULT_TEMPERATURE,
            "parameter": None,
            "expected": expected_success(policy, incoming.stimulus, returned),
        }
    name, sep, value = spec.partition(":")
    if name == "distance" and sep:
        policy = initial_policy("distance", library, temperature=float(value))
        return {
            "init": "distance",
            "temperature": float(value),
            "parameter": float(value),
            "expected": expected_success(policy, incoming.stimulus, returned),
        }
    name, sep, target = spec.partition("@")
    if name == "distance" and sep:

        def make(t: float) -> GatingPolicy:
            return initial_policy("distance", library, temperature=t)

        grid = TEMPERATURE_GRID
    elif name == "poor" and sep:

        def make(d: float) -> GatingPolicy:
            return shifted_prior(library, d)

        grid = SHIFT_GRID
    else:
        raise SystemExit(
            f"unknown initial gating {spec!r}: uniform, distance:T, distance@R, poor@R"
        )
    parameter, rate = calibrate(make, grid, float(target), incoming.stimulus, returned)
    path = out / "inits" / launcher / f"{spec.replace('@', '_at_')}.json"
    make(parameter).save(path)
    return {
        "init": str(path),
        "temperature": DEFAULT_TEMPERATURE,
        "parameter": parameter,
        "expected": rate,
    }


# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------


def seed_interval(values: list[float]) -> list[float]:
    """The 95% t interval of the mean of the seeds' rates (a point when there is one seed)."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return [float(x.mean())] * 2
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return [float(x.mean() - half), float(x.mean() + half)]


def final_rates(finals: list[dict], prefix: str) -> dict:
    """Final rates of a group of seeds: per seed, mean with t interval, pooled with Wilson."""
    rates = [f["success_rate"] for f in finals]
    succ, n = sum(f["successes"] for f in finals), sum(f["episodes"] for f in finals)
    return {
        f"{prefix}_per_seed": rates,
        f"{prefix}_mean": float(np.mean(rates)),
        f"{prefix}_ci95_over_seeds": seed_interval(rates),
        f"{prefix}_pooled": succ / n,
        f"{prefix}_ci95_pooled": list(wilson_interval(succ, n)),
    }


def summarize_runs(runs: list[dict]) -> dict:
    """A group of seeds: curves, final rates sampled and greedy (on the same episodes)."""
    greedy = [r["final_greedy"] for r in runs if "final_greedy" in r]
    return {
        "seeds": [r["config"]["seed"] for r in runs],
        "curves": [r["curve"] for r in runs],
        "entropy_curves": [r["entropy"] for r in runs],
        **final_rates([r["final"] for r in runs], "final"),
        **(final_rates(greedy, "greedy") if len(greedy) == len(runs) else {}),
        "final_entropy_per_seed": [r["final_entropy"] for r in runs],
        "final_entropy": float(np.mean([r["final_entropy"] for r in runs])),
        "train_seconds": float(np.sum([r["train_seconds"] for r in runs])),
    }


def build_results(jobs: list[dict], results: list, args: argparse.Namespace, extra: dict) -> dict:
    """results.json from the finished jobs (missing ones are left out)."""
    finished = [r for r in results if r is not None]
    doc: dict = {
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        **extra,
        "jobs_done": len(finished),
        "jobs": len(jobs),
        "oracle": {},
        "inits": {},
        "curves": {},
        "map": {},
    }
    for r in finished:
        if r["kind"] == "oracle":
            doc["oracle"][r["launcher"]] = {
                k: r[k] for k in ("success_rate", "ci95", "stimuli", "random_rate", "primitives")
            }
        elif r["kind"] == "initial":
            doc["inits"].setdefault(r["launcher"], {})[r["spec"]] = {
                "start": r["initial"]["success_rate"],
                "start_ci95": r["initial"]["ci95"],
                "entropy": r["entropy"],
                **r["calibration"],
            }
    groups: dict = {}
    for r in finished:
        if r["kind"] == "train":
            groups.setdefault(tuple(r["group"]), []).append(r)
    for (study, launcher, *rest), runs in sorted(groups.items()):
        runs = sorted(runs, key=lambda r: r["config"]["seed"])
        if study == "curves":
            doc["curves"].setdefault(launcher, {})[rest[0]] = summarize_runs(runs)
        else:
            variant, spec, eps, m = rest
            cell = summarize_runs(runs) | {"epsilon": eps, "episodes_per_iteration": m}
            doc["map"].setdefault(launcher, {}).setdefault(variant, {}).setdefault(spec, []).append(
                cell
            )
    doc["map_comparison"] = compare_variants(doc["map"])
    return doc


def compare_variants(maps: dict) -> dict:
    """The variants side by side per launcher × initial gating, and the stalled cells.

    A variant stalled in a cell when its final entropy is below ``STALL_ENTROPY`` nats while its
    final success is ``STALL_GAP`` or more below the best cell of that launcher × initial gating
    (any variant): a screening rule, not a test.
    """
    out: dict = {}
    for launcher, variants in maps.items():
        specs = sorted({spec for inits in variants.values() for spec in inits})
        for spec in specs:
            cells: dict = {}
            for variant, inits in variants.items():
                for c in inits.get(spec, []):
                    key = (c["epsilon"], c["episodes_per_iteration"])
                    cells.setdefault(key, {})[variant] = {
                        "success": c["final_mean"],
                        "entropy": c["final_entropy"],
                    }
            best = max(v["success"] for cell in cells.values() for v in cell.values())
            rows = []
            for (eps, m), by_variant in sorted(cells.items()):
                stalled = [
                    variant
                    for variant, v in by_variant.items()
                    if v["entropy"] < STALL_ENTROPY and v["success"] <= best - STALL_GAP
                ]
                rows.append(
                    {"epsilon": eps, "episodes_per_iteration": m, **by_variant, "stalled": stalled}
                )
            out.setdefault(launcher, {})[spec] = {"best": best, "cells": rows}
    return out


def write_figures(doc: dict, args: argparse.Namespace, out: Path) -> list[str]:
    """The curves figure and one convergence map per launcher × variant; returns their paths."""
    written = []
    if doc["curves"]:
        panels = {
            la: {m: np.array(s["curves"]) for m, s in block.items()}
            for la, block in doc["curves"].items()
        }
        finals = {
            la: {m: (s["final_mean"], *s["final_ci95_over_seeds"]) for m, s in block.items()}
            for la, block in doc["curves"].items()
        }
        ceilings = {la: doc["oracle"].get(la, {}).get("success_rate") for la in panels}
        curve_panels(
            panels,
            out / "curves.png",
            ceilings=ceilings,
            finals=finals,
            episodes_per_iteration=args.episodes_per_iteration,
            title=f"start: {', '.join(args.curve_inits)}; REPS ε={args.epsilon}; error bars: final "
            "gatings on "
            f"{args.eval_episodes} fresh episodes (95% t over seeds)",
        )
        written.append(str(out / "curves.png"))
    for launcher, variants in doc["map"].items():
        for variant, inits in variants.items():
            grids = {}
            for spec in args.map_inits:
                cells = inits.get(spec, [])
                shape = (len(args.map_epsilons), len(args.map_episodes))
                success, entropy = np.full(shape, np.nan), np.full(shape, np.nan)
                for c in cells:
                    i = args.map_epsilons.index(c["epsilon"])
                    j = args.map_episodes.index(c["episodes_per_iteration"])
                    success[i, j], entropy[i, j] = c["final_mean"], c["final_entropy"]
                start = doc["inits"].get(launcher, {}).get(spec, {}).get("start")
                label = spec if start is None else f"{spec} (start {start:.2f})"
                grids[label] = {"final success": success, "final entropy (nats)": entropy}
            path = out / f"convergence_map_{launcher}_{variant}.png"
            heat_maps(
                grids,
                path,
                x_ticks=args.map_episodes,
                y_ticks=args.map_epsilons,
                xlabel="episodes per iteration",
                ylabel="ε",
                limits={
                    "final success": (0.0, 1.0),
                    "final entropy (nats)": (0.0, float(np.log(doc["primitives"]))),
                },
                title=f"{launcher}, {variant} REPS, {args.map_budget} episodes per cell",
            )
            written.append(str(path))
    return written


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    add = parser.add_argument
    add("--out", type=output_folder, required=True)
    add("--study", choices=["curves", "map", "both"], default="both")
    add("--launchers", nargs="+", choices=tuple(PRESETS), default=["default", "rally"])
    add("--library", type=Path, help="library file (default: the packaged one)")
    add(
        "--oracle-balls",
        type=positive_int,
        default=200,
        help="the oracle's fixed balls per launcher",
    )
    add("--epsilon", type=positive_float, default=0.5, help="REPS's ε in the curves study")
    add("--reuse", type=non_negative_int, default=2, help="the remedy's re-used iterations")
    add(
        "--model-epsilon", type=positive_float, default=0.1, help="the KL bound of model-based REPS"
    )
    add(
        "--entropy-loss", type=non_negative_float, default=0.1, help="the 'entropy' variant's bound"
    )
    curves = parser.add_argument_group("curves study")
    curves.add_argument(
        "--methods",
        nargs="+",
        choices=ALL_METHODS,
        default=["plain", "model", "remedy", "reinforce", "enac", "thompson", "linucb"],
    )
    curves.add_argument(
        "--curve-inits", nargs="+", default=["uniform"], help="initial gatings (as --map-inits)"
    )
    curves.add_argument("--seeds", type=positive_int, default=5)
    curves.add_argument("--iterations", type=positive_int, default=20)
    curves.add_argument("--episodes-per-iteration", type=positive_int, default=200)
    curves.add_argument("--eval-episodes", type=positive_int, default=1000)
    cmap = parser.add_argument_group("convergence map")
    cmap.add_argument(
        "--map-variants", nargs="+", choices=list(VARIANTS), default=["plain", "remedy"]
    )
    cmap.add_argument(
        "--map-epsilons", nargs="+", type=positive_float, default=[0.1, 0.5, 1.0, 2.0]
    )
    cmap.add_argument(
        "--map-episodes", nargs="+", type=positive_int, default=[25, 50, 100, 200, 400]
    )
    cmap.add_argument("--map-budget", type=positive_int, default=2000, help="episodes per cell")
    cmap.add_argument(
        "--map-inits", nargs="+", default=["uniform", "distance@0.5", "distance@0.8", "poor@0.24"]
    )
    cmap.add_argument("--map-seeds", type=positive_int, default=1)
    cmap.add_argument("--map-eval-episodes", type=positive_int, default=500)
    run = parser.add_argument_group("running")
    run.add_argument("--jobs", type=workers, default=1, help="processes, each with its own backend")
    run.add_argument("--threads", type=workers, default=None, help="simulation threads per process")
    run.add_argument("--quick", action="store_true", help="both studies, a small budget")
    run.add_argument("--report-only", action="store_true", help="only results and figures")
    if "--quick" in (sys.argv[1:] if argv is None else argv):
        parser.set_defaults(**QUICK)
    args = parser.parse_args(argv)
    for name in (
        "oracle_balls",
        "seeds",
        "iterations",
        "episodes_per_iteration",
        "eval_episodes",
        "map_budget",
        "map_seeds",
        "map_eval_episodes",
        "jobs",
    ):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if min(args.map_episodes) < 1 or max(args.map_episodes) > args.map_budget:
        parser.error("every --map-episodes value must be in [1, --map-budget]")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = args.out
    t0 = time.perf_counter()
    # a snapshot of the library, so that every run and evaluation uses the same primitives
    library_file = out / "library.json"
    if not library_file.exists():
        (load_library(args.library) if args.library else default_library()).save(library_file)
    library = _library(str(library_file))
    common = {"library_file": str(library_file)}
    studies = ["curves", "map"] if args.study == "both" else [args.study]

    oracle_jobs = [
        common
        | {
            "kind": "oracle",
            "key": f"oracle_{la}",
            "launcher": la,
            "balls": args.oracle_balls,
            "cost": args.oracle_balls * len(library),
        }
        for la in args.launchers
    ]
    if args.report_only:
        done = [_read_job(out, j) for j in oracle_jobs]
        if any(r is None for r in done):
            raise SystemExit(f"--report-only: {out} holds no oracle run for every launcher")
    else:
        done = run_all(oracle_jobs, out, args, lambda: None)
    oracles = {r["launcher"]: r for r in done}

    specs = (args.curve_inits if "curves" in studies else []) + (
        args.map_inits if "map" in studies else []
    )
    specs = list(dict.fromkeys(specs))
    inits = {
        (la, s): resolve_init(s, la, library, oracles[la], out)
        for la in args.launchers
        for s in specs
    }
    jobs = list(oracle_jobs)
    for (la, spec), c in inits.items():
        jobs.append(
            common
            | {
                "kind": "initial",
                "key": f"initial_{la}_{_safe(spec)}",
                "launcher": la,
                "spec": spec,
                "init": [c["init"], c["temperature"]],
                "calibration": {
                    "parameter": c["parameter"],
                    "expected_on_oracle_balls": c["expected"],
                },
                "eval_episodes": args.eval_episodes,
                "cost": args.eval_episodes,
            }
        )

    def train_job(group: list, key: str, config: dict, eval_episodes: int) -> dict:
        config = config | {
            "out": str(out / "runs" / key),
            "library_file": str(library_file),
            "launcher": group[1],
        }
        cost = config["iterations"] * config["episodes_per_iteration"] + eval_episodes
        return common | {
            "kind": "train",
            "key": key,
            "group": group,
            "launcher": group[1],
            "config": config,
            "eval_episodes": eval_episodes,
            "cost": cost,
        }

    if "curves" in studies:
        for la, spec, method in itertools.product(args.launchers, args.curve_inits, args.methods):
            c = inits[(la, spec)]
            options = {"method": method} if method in METHODS else VARIANTS[method](args)
            label = method if spec == "uniform" else f"{method} from {spec}"
            for seed in range(args.seeds):
                config = {
                    "init": c["init"],
                    "temperature": c["temperature"],
                    "iterations": args.iterations,
                    "episodes_per_iteration": args.episodes_per_iteration,
                    "epsilon": args.epsilon,
                    "seed": seed,
                    **options,
                }
                name = method if spec == "uniform" else f"{_safe(spec)}_{method}"
                key = f"curves_{la}_{name}_s{seed}"
                jobs.append(train_job(["curves", la, label], key, config, args.eval_episodes))
    if "map" in studies:
        for la in args.launchers:
            for variant in args.map_variants:
                for spec in args.map_inits:
                    c = inits[(la, spec)]
                    for eps in args.map_epsilons:
                        for m in args.map_episodes:
                            for seed in range(args.map_seeds):
                                config = {
                                    "init": c["init"],
                                    "temperature": c["temperature"],
                                    "iterations": args.map_budget // m,
                                    "episodes_per_iteration": m,
                                    "seed": seed,
                                    **VARIANTS[variant](args),
                                    "epsilon": eps,  # the cell's ε, whatever the variant's
                                }
                                key = f"map_{la}_{variant}_{_safe(spec)}_e{eps:g}_m{m}_s{seed}"
                                jobs.append(
                                    train_job(
                                        ["map", la, variant, spec, eps, m],
                                        key,
                                        config,
                                        args.map_eval_episodes,
                                    )
                                )

    extra = {
        "command": " ".join(  # the run's command: what --report-only rebuilds from
            ["python scripts/reproduce_table_tennis.py"]
            + [a for a in (sys.argv[1:] if argv is None else argv) if a != "--report-only"]
        ),
        "code_version": code_version(),
        "physics": DEFAULT_PROFILE,
        "library": library.fingerprint,
        "library_file": str(library_file),
        "primitives": len(library),
    }

    def write_results(results: list) -> dict:
        doc = build_results(jobs, results, args, extra | {"seconds": time.perf_counter() - t0})
        atomic_write_text(out / "results.json", strict_json(doc, indent=1) + "\n")
        return doc

    if args.report_only:
        results = [_read_job(out, j) for j in jobs]
    else:
        results = run_all(jobs, out, args, lambda: write_results([_read_job(out, j) for j in jobs]))
    doc = write_results(results)
    figures = write_figures(doc, args, out)
    print(
        strict_json(
            {
                "jobs_done": doc["jobs_done"],
                "jobs": doc["jobs"],
                "seconds": doc["seconds"],
                "figures": figures,
            }
        )
    )
    print_summary(doc)
    return 0


def code_version() -> str:
    """The commit of the code that runs (``git describe``), or 'unknown' outside a checkout."""
    try:
        done = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except OSError:
        return "unknown"
    return done.stdout.strip() or "unknown"


def _safe(spec: str) -> str:
    return spec.replace(":", "-").replace("@", "_at_")


def print_summary(doc: dict) -> None:
    """The key numbers on stdout."""
    for la, o in doc["oracle"].items():
        print(f"{la}: oracle {o['success_rate']:.3f} on {o['stimuli']} balls")
        for spec, s in doc["inits"].get(la, {}).items():
            print(
                f"  init {spec}: start {s['start']:.3f} (expected on the oracle's balls "
                f"{s['expected_on_oracle_balls']:.3f}, parameter {s['parameter']}), "
                f"entropy {s['entropy']:.2f}"
            )
        for method, s in doc["curves"].get(la, {}).items():
            lo, hi = s["final_ci95_over_seeds"]
            greedy = ""
            if "greedy_mean" in s:
                glo, ghi = s["greedy_ci95_over_seeds"]
                greedy = f", greedy {s['greedy_mean']:.3f} [{glo:.3f}, {ghi:.3f}]"
            early = [c[3] for c in s["curves"] if len(c) > 3]
            at_800 = f"; training {np.mean(early):.3f} at iteration 4" if early else ""
            print(
                f"  {method}: final sampled {s['final_mean']:.3f} [{lo:.3f}, {hi:.3f}]{greedy} "
                f"over {len(s['seeds'])} seeds; entropy {s['final_entropy']:.2f}{at_800}"
            )
        for variant, specs in doc["map"].get(la, {}).items():
            for spec, cells in sorted(specs.items()):
                row = ", ".join(
                    f"ε{c['epsilon']:g}/M{c['episodes_per_iteration']}: "
                    f"{c['final_mean']:.2f} (H {c['final_entropy']:.2f})"
                    for c in cells
                )
                print(f"  map {variant} {spec}: {row}")
        for spec, comparison in doc["map_comparison"].get(la, {}).items():
            for c in comparison["cells"]:
                if c["stalled"]:
                    print(
                        f"  stalled ({spec}, ε {c['epsilon']:g}, M {c['episodes_per_iteration']}):"
                        f" {', '.join(c['stalled'])} (best cell {comparison['best']:.2f})"
                    )


if __name__ == "__main__":
    sys.exit(run_script(main))
