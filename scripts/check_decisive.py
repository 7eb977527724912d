"""Label agreement of the decisive simulation with the full-horizon reference, on the same episodes.

The episodes are drawn as ``evaluate`` draws them (batch b from ``default_rng([seed, b])``: the
serves of ``--launcher``, then the primitive choices of the ``--policy``, uniform by default),
and played once in each mode (``tabletennis.episodes.simulate_episodes``). The outcomes of a mode
can be saved (``--save-full``, ``--save-decisive``) and loaded instead of simulated again
(``--load-full``, ``--load-decisive``), so that a long reference run is made once.

    python scripts/check_decisive.py --launcher default --episodes 10000 --seed 0
        [--save-full ref.npz | --load-full ref.npz] [--json]

Prints the agreement, each kind of disagreement (reference label -> decisive label) with its
count and episode indices, the largest landing-point difference of the returned balls whose
labels agree, the physics steps per episode of each mode and their wall times.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from tabletennis.episodes import simulate_episodes
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.stimulus.source import BallSource

FIELDS = ("label", "landing_point", "hit_time", "min_paddle_distance")


def play(args, full_horizon: bool) -> dict:
    """Play the episodes in one mode; returns the outcome arrays, steps and seconds."""
    library = default_library()
    policy = initial_policy(args.policy, library)
    source = BallSource(launcher=args.launcher)
    parts = {k: [] for k in FIELDS}
    steps = np.zeros(2)
    seconds = 0.0
    with BatchSimulator(nthread=args.threads) as sim:
        for b, lo in enumerate(range(0, args.episodes, args.batch_size)):
            size = min(args.batch_size, args.episodes - lo)
            rng = np.random.default_rng([args.seed, b])
            incoming = source.draw(lo, size, rng)
            chosen = policy.sample(incoming.stimulus, rng)
            t0 = time.perf_counter()
            result = simulate_episodes(
                library,
                incoming.balls,
                chosen,
                stimulus=incoming.stimulus,
                simulator=sim,
                full_horizon=full_horizon,
            )
            seconds += time.perf_counter() - t0
            steps += result.steps
            for k in FIELDS:
                parts[k].append(getattr(result.outcomes, k))
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["steps"] = steps / args.episodes
    out["seconds"] = np.array(seconds)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--launcher", default="default")
    parser.add_argument("--policy", default="uniform")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    for mode in ("full", "decisive"):
        parser.add_argument(f"--save-{mode}")
        parser.add_argument(f"--load-{mode}")
    parser.add_argument("--only", choices=("full", "decisive"))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    runs = {}
    for mode in ("full", "decisive"):
        if args.only and args.only != mode:
            continue
        load, save = getattr(args, f"load_{mode}"), getattr(args, f"save_{mode}")
        if load:
            runs[mode] = dict(np.load(load))
        else:
            runs[mode] = play(args, full_horizon=mode == "full")
        if save:
            np.savez(save, **runs[mode])
    if len(runs) < 2:
        run = next(iter(runs.values()))
        print(json.dumps({"steps": run["steps"].tolist(), "seconds": float(run["seconds"])}))
        return
    ref, new = runs["full"], runs["decisive"]
    agree = ref["label"] == new["label"]
    kinds: dict[str, list[int]] = {}
    for i in np.flatnonzero(~agree):
        key = f"{Outcome(ref['label'][i]).name}->{Outcome(new['label'][i]).name}"
        kinds.setdefault(key, []).append(int(i))
    returned = agree & (ref["label"] == Outcome.RETURNED)
    landing = np.abs(ref["landing_point"][returned] - new["landing_point"][returned])
    report = {
        "launcher": args.launcher,
        "episodes": int(len(agree)),
        "agreement": float(agree.mean()),
        "disagreements": {k: {"count": len(v), "episodes": v[:20]} for k, v in kinds.items()},
        "returned": int(returned.sum()),
        "landing_max_diff_m": float(landing.max()) if landing.size else 0.0,
        "hit_time_equal": bool(
            np.array_equal(ref["hit_time"][agree], new["hit_time"][agree], equal_nan=True)
        ),
        "full_counts": {o.name: int((ref["label"] == o).sum()) for o in Outcome},
        "steps_per_episode": {"full": ref["steps"].tolist(), "decisive": new["steps"].tolist()},
        "seconds": {"full": float(ref["seconds"]), "decisive": float(new["seconds"])},
    }
    print(json.dumps(report, indent=None if args.json else 1))


if __name__ == "__main__":
    main()
