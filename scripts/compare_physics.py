"""Our physics profiles against the published system-identified ball and table.

For a fixed set of real rally states (``tabletennis/data/rallies-even.json``, seed ``--seed``)
flying towards the robot, each profile's ball-only scene and the identified reference model
(``tabletennis.physics.reference``) fly the same balls: the first-bounce point and time
differences (median, 90th percentile), and the distance 0.25 s after the bounce. Then the
0.305 m drop (rebound height, averaged over 24 impact phases) under each profile and in the
reference model, and the mirror law's landing error under each profile: nospin serves hit by
the free paddle of ``paddle_scene`` aimed with three aiming models (the same stroke helper as
tests/test_outcomes.py).

    python scripts/compare_physics.py [--states 1500] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # paddle_helpers: the free paddle's stroke controls

from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.physics import reference, scene  # noqa: E402
from tabletennis.physics.balls import BallStates  # noqa: E402
from tabletennis.physics.constants import BALL_RADIUS, EPISODE_STEPS, TABLE_HEIGHT  # noqa: E402
from tabletennis.physics.flight import PADDLE_GRIP, PADDLE_KEPT, AimingModel  # noqa: E402
from tabletennis.physics.profiles import LEGACY_AIMING, PROFILES, get_profile  # noqa: E402
from tabletennis.physics.simulator import BatchSimulator  # noqa: E402
from tabletennis.primitives import aiming  # noqa: E402
from tabletennis.stimulus import launcher  # noqa: E402
from tabletennis.stimulus.rally import RALLY_DATA, load_ball_states  # noqa: E402

NSTEP = 1300  # 1.3 s: every real ball bounces (or leaves) and flies 0.25 s on


def rally_sample(n: int, seed: int) -> BallStates:
    """``n`` real rally states flying towards the robot, drawn with ``seed``."""
    balls = load_ball_states(RALLY_DATA)
    balls = balls.subset(balls.velocity[:, 0] > 0)
    rows = np.random.default_rng(seed).choice(len(balls), size=min(n, len(balls)), replace=False)
    return balls.subset(np.sort(rows))


def bounce_comparison(balls: BallStates) -> dict:
    """First-bounce differences of each profile against the reference model."""
    ref = reference.first_bounce(reference.ball_rollout(reference.reference_model(), balls, NSTEP))
    out = {}
    for name in PROFILES:
        ours = reference.first_bounce(
            reference.ball_rollout(scene.load_model("ball_scene", name), balls, NSTEP)
        )
        both = ref.found & ours.found
        point = np.linalg.norm(ref.point - ours.point, axis=1)[both]
        dt = np.abs(ref.step - ours.step)[both] * 1e-3
        clean = ref.clean & ours.clean
        after = np.linalg.norm(ref.after - ours.after, axis=1)[clean]
        out[name] = {
            "balls": int(both.sum()),
            "point_median_m": float(np.median(point)),
            "point_p90_m": float(np.percentile(point, 90)),
            "time_median_s": float(np.median(dt)),
            "time_p90_s": float(np.percentile(dt, 90)),
            "after_0.25s_balls": int(clean.sum()),
            "after_0.25s_median_m": float(np.median(after)),
        }
    return out


def _rebound(model) -> float:
    top = TABLE_HEIGHT + BALL_RADIUS
    drops = 0.305 + np.linspace(0.0, 0.005, 24)
    n = len(drops)
    start = BallStates(np.c_[np.full(n, 0.5), np.zeros(n), top + drops], np.zeros((n, 3)),
                       np.zeros((n, 3)))  # fmt: skip
    flown = reference.ball_rollout(model, start, 700)
    hit = flown.table.argmax(axis=1)
    return float(np.mean([flown.position[i, hit[i] + 5 :, 2].max() - top for i in range(n)]))


def drop_rebounds() -> dict:
    """The rebound height of a 0.305 m drop under each profile and in the reference model."""
    out = {name: _rebound(scene.load_model("ball_scene", name)) for name in PROFILES}
    out["reference"] = _rebound(reference.reference_model())
    return out


def landing_errors(n: int = 32, seed: int = 5) -> dict:
    """The mirror law's landing error (m) with the free paddle, under each profile.

    Three aiming models per profile: ``legacy`` (drag 0.134 / m, no spin: today's, and the
    ``ittf`` profile's), ``flight`` (the profile's flight model, the return without spin) and
    ``full`` (the profile's flight model and the paddle's spin, ``PADDLE_GRIP``); and which one
    the profile uses (``in_force``).
    """
    from paddle_helpers import stroke_controls

    out = {}
    for name in PROFILES:
        profile = get_profile(name)
        model = scene.load_model("paddle_scene", name)
        row: dict = {"in_force": "full" if profile.full_aiming else "legacy"}
        for preset in ("nospin", "default"):
            incoming = launcher.launch(preset, n, seed, name)
            stim = incoming.stimulus
            target = aiming.default_target(stim.position)
            models = {
                "legacy": LEGACY_AIMING,
                "flight": AimingModel(profile.flight),
                "full": AimingModel(profile.flight, PADDLE_GRIP, PADDLE_KEPT),
            }
            for label, aim_model in models.items():
                aim = aiming.aim_return(stim.position, stim.velocity, target, model=aim_model)
                ctrl = stroke_controls(
                    scene.home_ctrl(model), stim.position, stim.time, aim.normal,
                    aim.paddle_velocity, nstep=EPISODE_STEPS,
                )  # fmt: skip
                with BatchSimulator(model, chunk_size=n) as sim:
                    outcomes = sim.run(incoming.balls, ctrl).outcomes
                err = np.linalg.norm((outcomes.landing_point - target)[:, :2], axis=1)
                ok = np.isfinite(err)
                row[f"{preset}/{label}"] = {
                    "landed": int(ok.sum()),
                    "median_m": float(np.median(err[ok])) if ok.any() else None,
                    "p90_m": float(np.percentile(err[ok], 90)) if ok.any() else None,
                }
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the comparison (a table, or one JSON object with ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=1500, help="real states (default 1500)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample (default 0)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    balls = rally_sample(args.states, args.seed)
    result = {
        "states": len(balls),
        "seed": args.seed,
        "bounce": bounce_comparison(balls),
        "drop_rebound_m": drop_rebounds(),
        "landing_error": landing_errors(),
    }
    if args.json:
        print(strict_json(result))
        return 0
    print(f"{len(balls)} real rally states (seed {args.seed}) against the identified model")
    print("profile  balls  bounce point med / p90 (cm)  time med / p90 (ms)  0.25 s after (cm)")
    for name, r in result["bounce"].items():
        print(
            f"{name:7s} {r['balls']:6d}  {r['point_median_m'] * 100:10.2f} / "
            f"{r['point_p90_m'] * 100:6.2f}        {r['time_median_s'] * 1e3:6.1f} / "
            f"{r['time_p90_s'] * 1e3:5.1f}       {r['after_0.25s_median_m'] * 100:6.2f}"
        )
    print("0.305 m drop rebound (m): " + ", ".join(
        f"{k} {v:.3f}" for k, v in result["drop_rebound_m"].items()))  # fmt: skip
    print("mirror-law landing error with the free paddle, 32 serves (median / p90, cm):")
    for name, rows in result["landing_error"].items():
        print(f"  {name} (aims with: {rows['in_force']})")
        for label, r in rows.items():
            if label == "in_force":
                continue
            med = "-" if r["median_m"] is None else f"{r['median_m'] * 100:.1f}"
            top = "-" if r["p90_m"] is None else f"{r['p90_m'] * 100:.1f}"
            print(f"    {label:15s} {med:>5s} / {top:>5s} ({r['landed']} landed)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
