"""Label agreement of the decisive simulation with the full-horizon reference, on the same episodes.

The episodes are drawn as ``evaluate`` draws them (batch b from ``default_rng([seed, b])``: the
serves of ``--launcher``, then the primitive choices of the ``--policy``, uniform by default),
and every batch is played in both modes (``tabletennis.runs.episodes.simulate_episodes`` with and
without ``full_horizon``). With ``--save PREFIX`` the outcomes of both modes so far are written
after every batch (``PREFIX-full.npz``, ``PREFIX-decisive.npz``), so a long run that is stopped
still leaves matched results; ``--report PREFIX [PREFIX ...]`` compares saved results without
simulating. ``--part K/P`` plays only the batches b with b % P == K, so that P processes (one per
core) share a long check; the report of their P prefixes merges them.

    python scripts/check_decisive.py --launcher default --episodes 10000 --seed 0
        [--part K/P] [--save PREFIX | --report PREFIX [PREFIX ...]]

Prints (JSON) the agreement, each kind of disagreement (reference label -> decisive label) with
its count and first episode indices, the largest landing-point difference of the returned balls
whose labels agree, the physics steps per episode of each mode and their simulation seconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tabletennis.base.limits import strict_json
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.runs.episodes import simulate_episodes
from tabletennis.runs.options import EpisodeOptions
from tabletennis.stimulus.source import BallSource

FIELDS = ("episode", "label", "landing_point", "hit_time", "min_paddle_distance")
MODES = ("full", "decisive")


def play(args) -> dict[str, dict[str, np.ndarray]]:
    """Play the episodes batch by batch in both modes; returns the outcome arrays per mode."""
    library = default_library()
    policy = initial_policy(args.policy, library)
    source = BallSource(launcher=args.launcher)
    parts = {mode: {k: [] for k in FIELDS} for mode in MODES}
    steps = {mode: np.zeros(2) for mode in MODES}
    seconds = dict.fromkeys(MODES, 0.0)
    runs: dict[str, dict[str, np.ndarray]] = {}
    part, parts_total = args.part
    done = 0
    with BatchSimulator(nthread=args.threads) as sim:
        for b, lo in enumerate(range(0, args.episodes, args.batch_size)):
            if b % parts_total != part:
                continue
            size = min(args.batch_size, args.episodes - lo)
            rng = np.random.default_rng([args.seed, b])
            incoming = source.draw(lo, size, rng)
            chosen = policy.sample(incoming.stimulus, rng)
            for mode in MODES:
                t0 = time.perf_counter()
                result = simulate_episodes(
                    library,
                    incoming.balls,
                    chosen,
                    stimulus=incoming.stimulus,
                    simulator=sim,
                    options=EpisodeOptions(full_horizon=mode == "full"),
                )
                seconds[mode] += time.perf_counter() - t0
                steps[mode] += result.steps
                parts[mode]["episode"].append(lo + np.arange(size))
                for k in FIELDS[1:]:
                    parts[mode][k].append(getattr(result.outcomes, k))
            done += size
            for mode in MODES:
                runs[mode] = {k: np.concatenate(v) for k, v in parts[mode].items()}
                runs[mode]["steps"] = steps[mode] / done
                runs[mode]["seconds"] = np.array(seconds[mode])
                if args.save:
                    np.savez(f"{args.save}-{mode}.npz", **runs[mode])
    return runs


def load(prefixes: list[str]) -> dict[str, dict[str, np.ndarray]]:
    """Saved results of one or more parts, merged in episode order."""
    runs = {}
    for mode in MODES:
        saved = [dict(np.load(f"{prefix}-{mode}.npz")) for prefix in prefixes]
        counts = [len(r["label"]) for r in saved]
        order = np.argsort(np.concatenate([r["episode"] for r in saved]), kind="stable")
        runs[mode] = {k: np.concatenate([r[k] for r in saved])[order] for k in FIELDS}
        runs[mode]["steps"] = np.average([r["steps"] for r in saved], axis=0, weights=counts)
        runs[mode]["seconds"] = np.array(sum(float(r["seconds"]) for r in saved))
    return runs


def part_of(text: str) -> tuple[int, int]:
    """``K/P`` -> (K, P), with 0 <= K < P."""
    try:
        k, p = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected K/P, got {text!r}") from None
    if not 0 <= k < p:
        raise argparse.ArgumentTypeError(f"expected 0 <= K < P, got {text!r}")
    return k, p


def compare(runs: dict[str, dict[str, np.ndarray]], launcher: str) -> dict:
    """The agreement report of the two modes' outcomes."""
    ref, new = runs["full"], runs["decisive"]
    n = min(len(ref["label"]), len(new["label"]))
    ref = {k: v[:n] if np.ndim(v) and k in FIELDS else v for k, v in ref.items()}
    new = {k: v[:n] if np.ndim(v) and k in FIELDS else v for k, v in new.items()}
    if not np.array_equal(ref["episode"], new["episode"]):
        raise SystemExit("the two modes' saved results are not the same episodes")
    agree = ref["label"] == new["label"]
    kinds: dict[str, list[int]] = {}
    for i in np.flatnonzero(~agree):
        key = f"{Outcome(ref['label'][i]).name}->{Outcome(new['label'][i]).name}"
        kinds.setdefault(key, []).append(int(ref["episode"][i]))
    returned = agree & (ref["label"] == Outcome.RETURNED)
    landing = np.abs(ref["landing_point"][returned] - new["landing_point"][returned])
    return {
        "launcher": launcher,
        "episodes": int(n),
        "agreement": float(agree.mean()) if n else 1.0,
        "disagreements": {k: {"count": len(v), "episodes": v[:20]} for k, v in kinds.items()},
        "returned": int(returned.sum()),
        "landing_max_diff_m": float(landing.max()) if landing.size else 0.0,
        "hit_time_equal": bool(
            np.array_equal(ref["hit_time"][agree], new["hit_time"][agree], equal_nan=True)
        ),
        "full_counts": {o.name: int((ref["label"] == o).sum()) for o in Outcome},
        "steps_per_episode": {m: runs[m]["steps"].tolist() for m in MODES},
        "seconds": {m: float(runs[m]["seconds"]) for m in MODES},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--launcher", default="default")
    parser.add_argument("--policy", default="uniform")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--part", type=part_of, default=(0, 1), metavar="K/P")
    parser.add_argument("--save", metavar="PREFIX")
    parser.add_argument("--report", metavar="PREFIX", nargs="+")
    args = parser.parse_args()
    if args.report:
        runs = load(args.report)
    else:
        runs = play(args)
    print(strict_json(compare(runs, args.launcher)))


if __name__ == "__main__":
    main()
