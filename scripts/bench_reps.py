"""Benchmark the REPS updates against problem size (episodes, features, states).

The contextual gating update against episodes and features, and the model-based update
(Table 1) against the number of states.

Contextual: a synthetic bandit in the gating's shapes (balls uniform over the hitting region,
32 primitives on a grid, success probability falling with the distance from the chosen
primitive's hitting point; actions drawn from a random softmax gating), for N episodes in
``--episodes`` and RBF grids in ``--grids`` (D = 6 + gy * gz features). Timed separately: the
dual solve on the baseline features the gating uses (``reps.contextual.contextual_reps`` on the
affine columns), the dual on all D features, the weighted fit
(``reps.softmax.fit_weighted_logistic``), the KL-bounded step and the whole
``reps_gating_update``. Model-based: ``reps.model_based.model_based_update`` on
``reps.benchmarks.toy.random_mdp(S, A)`` with one-hot features and the uniform policy's state-action
distribution, S in ``--states``. Times are CPU seconds, best of ``--repeats``, with BLAS on one
thread (set before numpy loads); ``--profile`` adds the top functions of the largest cases.

    python scripts/bench_reps.py [--episodes 100 1000 10000 100000] [--grids 3x3 5x4 8x8]
        [--states 10 100 300 1000] [--repeats 3] [--profile] [--json]
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import sys
import time
from collections.abc import Callable

from reps.threads import limit_blas_threads

limit_blas_threads()  # before numpy loads

import numpy as np  # noqa: E402

from reps.benchmarks.toy import random_mdp  # noqa: E402
from reps.contextual import contextual_reps  # noqa: E402
from reps.mdp import stationary_distribution, uniform_policy  # noqa: E402
from reps.model_based import model_based_update  # noqa: E402
from reps.softmax import (  # noqa: E402
    bounded_step,
    fit_weighted_logistic,
    log_softmax,
    sample_categorical,
)
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    positive_int,
    run_script,
)
from tabletennis.physics.constants import HITTING_PLANE_X, HITTING_REGION_Y, HITTING_REGION_Z  # noqa: E402
from tabletennis.policy.features import AFFINE_COLUMNS, StimulusFeatures  # noqa: E402
from tabletennis.policy.gating import (  # noqa: E402
    reps_gating_update,
)
from tabletennis.policy.learner_settings import RepsSettings  # noqa: E402

EPSILON = 0.5
PRIMITIVES = (8, 4)  # primitive hitting points on an 8 x 4 grid: K = 32 like the default library


def best_cpu(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """The smallest CPU time of ``repeats`` calls, and the last result."""
    best, out = float("inf"), None
    for _ in range(repeats):
        c0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - c0)
    return best, out


def bandit(n: int, grid: tuple[int, int], seed: int) -> dict:
    """A synthetic gating data set: features, actions, rewards and the sampling gating."""
    rng = np.random.default_rng([seed, n, *grid])
    features = StimulusFeatures(grid=grid)
    pos = np.column_stack(
        [
            np.full(n, HITTING_PLANE_X),
            rng.uniform(*HITTING_REGION_Y, n),
            rng.uniform(*HITTING_REGION_Z, n),
        ]
    )
    vel = np.column_stack([rng.normal(5.0, 1.0, n), rng.normal(0, 1.0, n), rng.normal(0, 1, n)])
    phi = features.from_arrays(pos, vel)
    gy = np.linspace(*HITTING_REGION_Y, PRIMITIVES[0])
    gz = np.linspace(*HITTING_REGION_Z, PRIMITIVES[1])
    points = np.array([(y, z) for z in gz for y in gy])
    k = len(points)
    weights = 0.3 * rng.standard_normal((k, phi.shape[1]))
    actions = sample_categorical(np.exp(log_softmax(phi @ weights.T)), rng)
    dist2 = np.sum((pos[:, 1:] - points[actions]) ** 2, axis=1)
    rewards = (rng.random(n) < 0.9 * np.exp(-dist2 / 0.02)).astype(float)
    return {"phi": phi, "actions": actions, "rewards": rewards, "weights": weights}


def contextual_case(n: int, grid: tuple[int, int], seed: int, repeats: int) -> dict:
    """CPU seconds of each part of the contextual update for one (N, grid)."""
    data = bandit(n, grid, seed)
    phi, actions, rewards, w0 = data["phi"], data["actions"], data["rewards"], data["weights"]
    base = phi[:, AFFINE_COLUMNS]
    t_dual, res = best_cpu(lambda: contextual_reps(rewards, base, EPSILON), repeats)
    t_dual_all, res_all = best_cpu(lambda: contextual_reps(rewards, phi, EPSILON), repeats)
    p = np.asarray(res.weights)
    t_fit, fit = best_cpu(lambda: fit_weighted_logistic(phi, actions, p, w0), repeats)
    t_step, _ = best_cpu(lambda: bounded_step(w0, fit, phi, EPSILON), repeats)
    t_all, upd = best_cpu(
        lambda: reps_gating_update(w0, phi, actions, rewards, RepsSettings(EPSILON)), repeats
    )
    return {
        "episodes": n,
        "features": phi.shape[1],
        "baseline_features": base.shape[1],
        "primitives": w0.shape[0],
        "dual_s": t_dual,
        "dual_all_features_s": t_dual_all,
        "fit_s": t_fit,
        "bounded_step_s": t_step,
        "update_s": t_all,
        "kl": float(res.kl),
        "kl_all_features": float(res_all.kl),
        "dual_success": bool(res.success and res_all.success),
        "gating_kl": float(upd.gating_kl),
        "success_rate": float(rewards.mean()),
    }


def model_based_case(states: int, actions: int, seed: int, repeats: int) -> dict:
    """CPU seconds of one model-based update on a random MDP with S states."""
    t0 = time.process_time()
    mdp = random_mdp(states, actions, seed=seed)
    pi = uniform_policy(mdp)
    q = stationary_distribution(mdp, pi)[:, None] * pi
    build = time.process_time() - t0
    features = np.eye(states)
    t, res = best_cpu(lambda: model_based_update(mdp, q, features, EPSILON), repeats)
    return {
        "states": states,
        "actions": actions,
        "update_s": t,
        "setup_s": build,
        "kl": float(res.kl),
        "success": bool(res.success),
    }


def profile(fn: Callable[[], object], top: int = 8) -> list[str]:
    """The ``top`` functions by own time of one call, as text lines."""
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(top)
    lines = [ln.rstrip() for ln in out.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    return lines[start : start + top + 1]


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes", type=positive_int, nargs="+", default=[100, 1000, 10000, 100000]
    )
    parser.add_argument("--grids", nargs="+", default=["3x3", "5x4", "8x8"])
    parser.add_argument("--states", type=positive_int, nargs="+", default=[10, 100, 300, 1000])
    parser.add_argument("--actions", type=positive_int, default=4)
    parser.add_argument("--repeats", type=positive_int, default=3)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    grids = [tuple(int(x) for x in g.lower().split("x")) for g in args.grids]

    contextual = []
    for grid in grids:
        for n in args.episodes:
            contextual.append(contextual_case(n, grid, args.seed, args.repeats))
    model_based = [model_based_case(s, args.actions, args.seed, 1) for s in args.states]
    results: dict = {
        "epsilon": EPSILON,
        "contextual": contextual,
        "model_based": model_based,
        "load_average_1min": os.getloadavg()[0],
    }
    if args.profile:
        big = bandit(max(args.episodes), grids[-1], args.seed)
        results["profile_update"] = profile(
            lambda: reps_gating_update(
                big["weights"], big["phi"], big["actions"], big["rewards"], RepsSettings(EPSILON)
            )
        )
        mdp = random_mdp(max(args.states), args.actions, seed=args.seed)
        pi = uniform_policy(mdp)
        q = stationary_distribution(mdp, pi)[:, None] * pi
        eye = np.eye(mdp.n_states)
        results["profile_model_based"] = profile(lambda: model_based_update(mdp, q, eye, EPSILON))
    if args.json:
        print(strict_json(results))
        return
    print(f"contextual REPS gating update (epsilon {EPSILON}), CPU seconds, best of {args.repeats}")
    print("       N    D  dual(base)  dual(all D)     fit    step  update")
    for r in contextual:
        print(
            f"{r['episodes']:8d} {r['features']:4d} {r['dual_s']:10.4f}"
            f" {r['dual_all_features_s']:12.4f} {r['fit_s']:7.3f}"
            f" {r['bounded_step_s']:7.3f} {r['update_s']:7.3f}"
        )
    print(f"model-based REPS update (A = {args.actions}, one-hot features), CPU seconds")
    for r in model_based:
        print(f"  S = {r['states']:6d}: {r['update_s']:.4f} s (KL {r['kl']:.4f})")
    for key in ("profile_update", "profile_model_based"):
        if key in results:
            print(key)
            print("\n".join(results[key]))


if __name__ == "__main__":
    sys.exit(run_script(main))
