#!/usr/bin/env python3
"""Checks of how the library, the stroke planner and the aiming play real rally balls.

Three measurements (``docs/real-balls.md``), each printed as one JSON object:

- ``landing``: each ball played with its nearest primitive, aimed by the frictionless mirror law
  and by the measured blade contact; success and median landing error of the returned balls.
- ``reach``: each ball against its ``--nearest`` nearest primitives: the ceiling over them, the
  nearest one's success, and the labels.
- ``limits``: how often the planned strokes (nearest primitive) leave a real WAM's joint ranges
  or exceed 5 rad/s.

Usage: ``python scripts/real_ball_checks.py landing --balls 300 --seed 99``.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import tabletennis.runs.episodes as episodes  # noqa: E402
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.physics.outcomes import Outcome  # noqa: E402
from tabletennis.physics.paddle_contact import aiming_model  # noqa: E402
from tabletennis.physics.profiles import LEGACY_AIMING  # noqa: E402
from tabletennis.primitives.dmp import StrikingDMP  # noqa: E402
from tabletennis.primitives.library import default_library, load_library  # noqa: E402
from tabletennis.primitives.strokes import _trajectory_rows, plan_strokes  # noqa: E402
from tabletennis.runs.options import EpisodeOptions  # noqa: E402
from tabletennis.stimulus.launcher import launch  # noqa: E402

#: Joint ranges (rad) of a real Barrett WAM (public WAM descriptions), joints 1-7.
WAM_RANGES = np.array(
    [[-2.6, 2.6], [-1.98, 1.98], [-2.8, 2.8], [-0.9, 3.1], [-4.55, 1.25], [-1.57, 1.57],
     [-2.95, 2.95]]
)  # fmt: skip


def _nearest(library, stimulus, count: int) -> np.ndarray:
    """(N, count) the primitives whose hitting points are nearest each crossing, nearest first."""
    hp = library.hitting_points
    d = np.hypot(hp[None, :, 1] - stimulus.position[:, None, 1],
                 hp[None, :, 2] - stimulus.position[:, None, 2])  # fmt: skip
    return np.argsort(d, axis=1)[:, :count]


def _labels(values: np.ndarray) -> dict:
    return dict(collections.Counter(Outcome(int(v)).name for v in values.ravel()))


def landing(library, incoming) -> dict:
    """Nearest primitive under both aimings: success and median landing error (m)."""
    nearest = _nearest(library, incoming.stimulus, 1)[:, 0]
    out = {}
    for name, model in (("frictionless", LEGACY_AIMING), ("contact", aiming_model())):
        result = episodes.simulate_episodes(
            library,
            incoming.balls,
            nearest,
            stimulus=incoming.stimulus,
            options=EpisodeOptions(aiming=model),
        ).outcomes
        plan = plan_strokes(library, nearest, incoming.stimulus, aiming=model)
        returned = result.label == Outcome.RETURNED
        error = np.linalg.norm(result.landing_point[:, :2] - plan.target[:, :2], axis=1)
        out[name] = {
            "success": float(returned.mean()),
            "median_landing_error_m": float(np.median(error[returned])),
            "labels": _labels(result.label),
        }
    return out


def reach(library, incoming, count: int) -> dict:
    """Each ball against its ``count`` nearest primitives."""
    near = _nearest(library, incoming.stimulus, count)
    rows = np.repeat(np.arange(len(near)), count)
    result = episodes.simulate_episodes(
        library, incoming.balls.subset(rows), near.ravel(), stimulus=incoming.stimulus.subset(rows)
    ).outcomes
    good = (result.label == Outcome.RETURNED).reshape(-1, count)
    return {
        "ceiling": float(good.any(axis=1).mean()),
        "nearest": float(good[:, 0].mean()),
        "returning_per_ball": float(good.sum(axis=1).mean()),
        "labels": _labels(result.label),
    }


def limits(library, incoming) -> dict:
    """Shares of planned strokes beyond the WAM's ranges and over 5 rad/s, per joint."""
    nearest = _nearest(library, incoming.stimulus, 1)[:, 0]
    plan = plan_strokes(library, nearest, incoming.stimulus, aiming=aiming_model())
    f = plan.feasible
    t = np.linspace(0.0, 1.0, 161)[None] * (plan.duration + plan.return_time)[f, None]
    q, qd, _ = _trajectory_rows(StrikingDMP(), t, plan.q_hit[f], plan.qd_hit[f],
                                plan.duration[f], plan.return_time[f])  # fmt: skip
    beyond = ((q < WAM_RANGES[:, 0]) | (q > WAM_RANGES[:, 1])).any(axis=1)
    return {
        "feasible": float(f.mean()),
        "beyond_wam_range": beyond.mean(axis=0).round(3).tolist(),
        "max_abs_angle": np.abs(q).max(axis=(0, 1)).round(2).tolist(),
        "over_5_rad_s": (np.abs(qd).max(axis=1) > 5.0).mean(axis=0).round(3).tolist(),
        "max_speed": np.abs(qd).max(axis=(0, 1)).round(1).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("check", choices=("landing", "reach", "limits"))
    parser.add_argument("--balls", type=int, default=300, help="balls (default 300)")
    parser.add_argument("--seed", type=int, default=99, help="launcher seed (default 99)")
    parser.add_argument("--launcher", default="rally", help="launcher preset (default rally)")
    parser.add_argument("--nearest", type=int, default=6, help="reach: primitives per ball")
    parser.add_argument("--library", help="library file (default: the packaged one)")
    args = parser.parse_args(argv)
    library = load_library(args.library) if args.library else default_library()
    incoming = launch(args.launcher, args.balls, args.seed)
    if args.check == "landing":
        result = landing(library, incoming)
    elif args.check == "reach":
        result = reach(library, incoming, args.nearest)
    else:
        result = limits(library, incoming)
    print(strict_json({"check": args.check, "launcher": args.launcher, "balls": args.balls,
                      "seed": args.seed, **result}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
