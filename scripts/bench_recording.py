"""Benchmark recordings: logging cost per simulated frame and file size per episode.

Plays the same seeded serves with the same primitives twice on one ``BatchSimulator``: once as
evaluation does (``play_episodes``: simulation and labels only) and once recorded
(``record_episodes``: simulation keeping every ``--stride``-th state, body poses recovered with
``mj_kinematics``, logged with ``send_columns``, written to an ``.rrd``). The difference is the
cost of recording; it is reported per physics step, per kept frame and relative to the
simulation. Its parts are timed apart: keeping the states in the simulator, and writing the file
(``write_recording`` on the kept states: the kinematics and the Rerun logging). Also the file
size per episode. Timings are the best of ``--repeats``.

    python scripts/bench_recording.py --episodes 20 [--stride 5] [--library FILE] [--json]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tabletennis.base.defaults import DEFAULT_STATE_STRIDE
from tabletennis.base.limits import strict_json  # noqa: E402
from tabletennis.cli.scripting import (  # noqa: E402
    ScriptParser,
    non_negative_int,
    output_file,
    positive_int,
    run_script,
    workers,
)
from tabletennis.io.recording.reader import summarize_recording
from tabletennis.io.recording.scene import body_trajectories
from tabletennis.io.recording.writer import PrimitiveChoices, write_recording
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library, load_library
from tabletennis.primitives.strokes import build_controls
from tabletennis.runs.episodes import RecordingTarget, play_episodes, record_episodes
from tabletennis.runs.options import EpisodeOptions
from tabletennis.stimulus.launcher import launch_balls
from tabletennis.stimulus.prediction import predict_hitting_plane
from tabletennis.stimulus.types import IncomingBalls


def best_of(repeats: int, fn) -> tuple[float, object]:
    """The shortest wall-clock time of ``repeats`` calls of ``fn`` and its last result."""
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    parser = ScriptParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=positive_int, default=20)
    parser.add_argument("--stride", type=positive_int, default=DEFAULT_STATE_STRIDE)
    parser.add_argument("--library", type=Path, help="primitive library (default: packaged)")
    parser.add_argument("--launcher", default="default")
    parser.add_argument("--threads", type=workers, default=None, help="simulation threads")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--repeats", type=positive_int, default=3, help="best of N timings")
    parser.add_argument("--out", type=output_file, help="keep the recording here")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    library = load_library(args.library) if args.library else default_library()
    rng = np.random.default_rng([args.seed, 0])
    balls = launch_balls(args.launcher, args.episodes, rng)
    stimulus = predict_hitting_plane(balls)
    policy = initial_policy("distance", library)
    indices = policy.sample(stimulus, rng)
    simulator = BatchSimulator(nthread=args.threads)

    sim_seconds, outcomes = best_of(
        args.repeats,
        lambda: play_episodes(library, balls, indices, stimulus=stimulus, simulator=simulator),
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = args.out or Path(tmp) / "bench.rrd"
        rec_seconds, summary = best_of(
            args.repeats,
            lambda: record_episodes(
                RecordingTarget(path),
                library,
                IncomingBalls(balls, stimulus),
                policy=policy,
                indices=indices,
                simulator=simulator,
                seed=args.seed,
                options=EpisodeOptions(state_stride=args.stride),
            ),
        )
        size = path.stat().st_size
        read_seconds, _ = best_of(1, lambda: summarize_recording(path))
    if not np.array_equal(summary.label_codes, outcomes.label):
        raise SystemExit("recorded outcomes differ from the played ones")

    # The parts of the recording's own cost, measured apart on the same episodes.
    controls = build_controls(library, indices, stimulus)
    steps = controls.shape[1]
    run_seconds, _ = best_of(args.repeats, lambda: simulator.run(balls, controls))
    keep_seconds, result = best_of(
        args.repeats,
        lambda: simulator.run(balls, controls, keep_states=True, state_stride=args.stride),
    )
    model = simulator.model
    bodies = [b for b in range(1, model.nbody) if model.body_weldid[b] != 0]
    kin_seconds, _ = best_of(args.repeats, lambda: body_trajectories(model, result.states, bodies))
    with tempfile.TemporaryDirectory() as tmp:
        write_seconds, _ = best_of(
            args.repeats,
            lambda: write_recording(
                Path(tmp) / "write.rrd",
                model,
                result.states,
                result.times,
                result.outcomes,
                choices=PrimitiveChoices(
                    primitives=indices, probabilities=policy.probabilities(stimulus)
                ),
            ),
        )
    n = args.episodes
    frames = n * summary.frames[0]
    overhead = rec_seconds - sim_seconds
    out = {
        "episodes": n,
        "library_primitives": len(library),
        "simulation_threads": simulator.nthread,
        "physics_steps_per_episode": steps,
        "stride": args.stride,
        "kept_frames_per_episode": int(summary.frames[0]),
        "simulation_seconds": sim_seconds,
        "recorded_seconds": rec_seconds,
        "simulation_us_per_step": 1e6 * sim_seconds / (n * steps),
        "recording_overhead_us_per_step": 1e6 * overhead / (n * steps),
        "recording_overhead_us_per_kept_frame": 1e6 * overhead / frames,
        "recording_over_simulation": overhead / sim_seconds,
        "keep_states_us_per_kept_frame": 1e6 * (keep_seconds - run_seconds) / frames,
        "write_us_per_kept_frame": 1e6 * write_seconds / frames,
        "kinematics_us_per_kept_frame": 1e6 * kin_seconds / frames,
        "rerun_us_per_kept_frame": 1e6 * (write_seconds - kin_seconds) / frames,
        "write_over_simulation": write_seconds / sim_seconds,
        "file_bytes": size,
        "bytes_per_episode": size / n,
        "bytes_per_kept_frame": size / frames,
        "summary_read_seconds": read_seconds,
        "success_rate": summary.success_rate,
    }
    if args.json:
        print(strict_json(out))
    else:
        for key, value in out.items():
            print(f"{key:38s} {value:.4g}" if isinstance(value, float) else f"{key:38s} {value}")


if __name__ == "__main__":
    sys.exit(run_script(main))
