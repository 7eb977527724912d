"""Balls per second: the vectorised Gymnasium selection environment beside ``evaluate``.

Both play the same episodes (the distance prior, sampled; seed ``--seed``; batches of
``--num-envs``), alternately (which goes first alternates too), ``--repeats`` times, each
with its own warm simulator of ``--threads`` threads; the medians are printed with their
ratio (and whether their outcome counts agree). The vector environment's time includes its
``reset`` and the extra batch its same-step autoreset draws after the last step. Rates are
also given per CPU second of the process (all its threads): on a shared, oversubscribed
machine wall time mostly measures the neighbours.

    PYTHONPATH=. python scripts/bench_gym_vector.py --episodes 1000 --repeats 3
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from reps.softmax import sample_categorical, softmax_probabilities
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    positive_int,
    run_script,
    workers,
)
from tabletennis.envs.gym import PrimitiveSelectionVectorEnv
from tabletennis.physics.outcomes import Outcome
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.runs.backends import LocalBackend
from tabletennis.runs.evaluation import evaluate
from tabletennis.runs.options import EpisodeOptions
from tabletennis.stimulus.source import BallSource


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=positive_int, default=1000)
    parser.add_argument("--num-envs", type=positive_int, default=250)
    parser.add_argument("--repeats", type=positive_int, default=3)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--threads", type=workers, default=None)
    args = parser.parse_args()
    if args.episodes % args.num_envs:
        parser.error("--episodes must be a multiple of --num-envs")
    library = default_library()
    policy = initial_policy("distance", library)
    backend = LocalBackend(args.threads)
    env = PrimitiveSelectionVectorEnv(num_envs=args.num_envs, threads=args.threads)
    # warm both simulators (thread pools, buffers) on one batch
    evaluate(
        policy,
        episodes=args.num_envs,
        library=library,
        seed=99,
        backend=backend,
        options=EpisodeOptions(batch_size=args.num_envs),
    )
    obs, _ = env.reset(seed=99)
    env.step(sample_categorical(softmax_probabilities(policy.weights, obs), env.sampling_rng))

    rates: dict[str, list[float]] = {"evaluate": [], "vector_env": []}
    cpu_rates: dict[str, list[float]] = {"evaluate": [], "vector_env": []}
    same = True

    def run_evaluate():
        return evaluate(
            policy,
            episodes=args.episodes,
            library=library,
            source=BallSource(),
            seed=args.seed,
            backend=backend,
            options=EpisodeOptions(batch_size=args.num_envs),
        )

    def run_vector_env():
        obs, _ = env.reset(seed=args.seed)
        labels = []
        for _ in range(args.episodes // args.num_envs):
            probs = softmax_probabilities(policy.weights, obs)
            obs, _, _, _, info = env.step(sample_categorical(probs, env.sampling_rng))
            labels.append(info["final_info"]["label"])
        return np.concatenate(labels)

    for r in range(args.repeats):
        order = ["evaluate", "vector_env"] if r % 2 == 0 else ["vector_env", "evaluate"]
        out = {}
        for name in order:  # alternate which goes first: the machine's load drifts
            t0, c0 = time.perf_counter(), time.process_time()
            out[name] = run_evaluate() if name == "evaluate" else run_vector_env()
            rates[name].append(args.episodes / (time.perf_counter() - t0))
            cpu_rates[name].append(args.episodes / (time.process_time() - c0))
        result, labels = out["evaluate"], out["vector_env"]
        counts = np.bincount(labels, minlength=len(Outcome))
        same &= [int(c) for c in counts] == list(result.outcomes.values())
        print(
            f"evaluate {rates['evaluate'][-1]:.1f}, "
            f"vector env {rates['vector_env'][-1]:.1f} balls/s (per CPU second: "
            f"{cpu_rates['evaluate'][-1]:.1f}, {cpu_rates['vector_env'][-1]:.1f})",
            file=sys.stderr,
            flush=True,
        )
    env.close()
    backend.close()
    median = {k: statistics.median(v) for k, v in rates.items()}
    cpu_median = {k: statistics.median(v) for k, v in cpu_rates.items()}
    print(
        strict_json(
            {
                "episodes": args.episodes,
                "num_envs": args.num_envs,
                "repeats": args.repeats,
                "balls_per_second": rates,
                "median": median,
                "ratio_vector_over_evaluate": median["vector_env"] / median["evaluate"],
                "balls_per_cpu_second": cpu_rates,
                "cpu_ratio_vector_over_evaluate": cpu_median["vector_env"] / cpu_median["evaluate"],
                "same_outcomes": same,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    sys.exit(run_script(main))
