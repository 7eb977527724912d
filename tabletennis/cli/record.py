"""``tabletennis record``: simulate episodes headlessly and write them to a Rerun ``.rrd`` file.

The primitives are sampled with the seed from ``--policy FILE`` or ``--init NAME`` (``uniform``,
``distance``; default the distance prior, as ``evaluate`` does). ``--first-failures M`` plays M
episodes exactly as ``evaluate --episodes M`` with the same seed would, and records the first
episode of each failure kind (with ``--with-success``, the first return too). ``--png`` draws the
recorded episodes from above and from the side, read back from the written file.
"""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING

from tabletennis.base.defaults import DEFAULT_BATCH_SIZE, DEFAULT_STATE_STRIDE
from tabletennis.base.errors import UsageError
from tabletennis.cli.common import (
    add_ball_source_arguments,
    add_library_arguments,
    add_policy_arguments,
    add_threads_argument,
    ball_source_from_args,
    check_memory,
    check_output_file,
    check_video_output,
    episode_options_from_args,
    library_from_args,
    output_path,
    positive_int,
    print_json,
    progress_bar,
)
from tabletennis.cli.evaluate import load_policy
from tabletennis.cli.replay import format_summary
from tabletennis.physics.constants import EPISODE_STEPS

if TYPE_CHECKING:
    import numpy as np

NAME = "record"
HELP = "simulate episodes headlessly and record them to a Rerun .rrd file (and a picture)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the record arguments."""
    add_policy_arguments(parser)
    parser.add_argument(
        "--episodes", type=positive_int, default=4, help="episodes to record (default 4)"
    )
    parser.add_argument(
        "--first-failures",
        type=positive_int,
        metavar="M",
        help="play M episodes as `evaluate` does and record the first failure of each kind",
    )
    parser.add_argument(
        "--with-success",
        action="store_true",
        help="with --first-failures, also record the first returned ball",
    )
    parser.add_argument(
        "--out", type=output_path, required=True, metavar="FILE.rrd", help="output file"
    )
    parser.add_argument(
        "--png",
        type=output_path,
        metavar="FILE.png",
        help="also draw the episodes from above and side",
    )
    parser.add_argument(
        "--video",
        type=output_path,
        metavar="FILE.mp4",
        help="also write the episodes as a real-time MP4 (headless; needs the [video] extra)",
    )
    parser.add_argument(
        "--stride",
        type=positive_int,
        default=None,
        help="physics steps per recorded frame (default 5: 200 frames a second)",
    )
    add_library_arguments(parser)
    add_ball_source_arguments(parser)
    add_threads_argument(parser)


def first_of_each_kind(labels: np.ndarray, *, with_success: bool) -> np.ndarray:
    """Indices of the first episode of each failure label (and of the first return), in order."""
    import numpy as np

    from tabletennis.physics.outcomes import Outcome

    labels = np.asarray(labels)
    kinds = [o for o in Outcome if with_success or o != Outcome.RETURNED]
    picked = [int(np.argmax(labels == o)) for o in kinds if np.any(labels == o)]
    return np.array(sorted(picked), dtype=np.int64)


def _select_from_evaluation(args, library, policy, source, backend):
    """Balls and primitives of the first failures of an evaluation with the same seed."""
    import numpy as np

    from tabletennis.runs.evaluation import play_policy
    from tabletennis.runs.options import EpisodeDraw
    from tabletennis.stimulus.types import IncomingBalls

    bar = progress_bar(args.first_failures, "evaluating", disable=args.json)
    try:
        played = play_policy(
            policy,
            library,
            EpisodeDraw(source, args.first_failures, (args.seed,)),
            backend=backend,
            options=episode_options_from_args(args),
            progress=bar,
        )
    finally:
        bar.close()
    picked = first_of_each_kind(played.label, with_success=args.with_success)
    if picked.size == 0:
        raise UsageError(f"no {'episodes' if args.with_success else 'failures'} to record")
    # Redraw each picked episode's batch exactly as play_policy drew it, then take its row.
    batches: dict[int, object] = {}
    parts = []
    for j in picked:
        b, row = divmod(int(j), DEFAULT_BATCH_SIZE)
        if b not in batches:
            size = min(DEFAULT_BATCH_SIZE, args.first_failures - b * DEFAULT_BATCH_SIZE)
            rng = np.random.default_rng([args.seed, b])
            batches[b] = source.draw(b * DEFAULT_BATCH_SIZE, size, rng)
        parts.append(batches[b].subset([row]))
    incoming = IncomingBalls.concatenate(parts)
    return incoming, played.actions[picked], picked, played.label[picked]


#: Copies of the kept physics states a recording holds in memory at once (the states, the
#: bodies' trajectories computed from them, Rerun's columns).
_STATE_COPIES = 3


def recording_bytes(episodes: int, stride: int) -> float:
    """Estimated peak memory (bytes) of recording ``episodes`` episodes every ``stride`` steps."""
    import mujoco

    from tabletennis.physics import scene

    nstate = mujoco.mj_stateSize(scene.load_model("scene"), mujoco.mjtState.mjSTATE_FULLPHYSICS)
    frames = EPISODE_STEPS // stride + 1
    return float(episodes) * frames * nstate * 8 * _STATE_COPIES


def _check_size(args: argparse.Namespace, stride: int) -> None:
    """Refuse, before any work, a recording that cannot fit in memory."""
    if args.first_failures:  # of the episodes played, at most one per outcome is recorded
        from tabletennis.base.limits import check_episodes
        from tabletennis.policy.features import StimulusFeatures

        what = f"--first-failures {args.first_failures}"
        check_episodes(args.first_failures, StimulusFeatures().dim, what)
        return
    per_episode = recording_bytes(1, stride)
    check_memory(
        per_episode * args.episodes,
        f"recording --episodes {args.episodes}",
        f"{per_episode / 1e6:.2g} MB per episode",
    )


def run(args: argparse.Namespace) -> int:
    """Simulate, record and summarise; exit code 0."""
    import numpy as np

    from tabletennis.io.episode_plot import save_episode_figure
    from tabletennis.io.recording.reader import read_episode_paths
    from tabletennis.runs.backends import LocalBackend
    from tabletennis.runs.episodes import RecordingTarget, record_episodes

    check_output_file(args.out)
    if args.png is not None:
        check_output_file(args.png, "--png", suffixes=(".png",))
    if args.with_success and not args.first_failures:
        raise UsageError("--with-success needs --first-failures (it picks what they record)")
    _check_size(args, args.stride or DEFAULT_STATE_STRIDE)
    if args.video is not None:
        check_video_output(args.video)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    source = ball_source_from_args(args)
    source.check()
    library = library_from_args(args)
    policy = load_policy(args, library)  # as `evaluate` picks it: default the distance prior
    backend = LocalBackend(args.threads)  # one simulator for the evaluation and the recording
    stride = args.stride or DEFAULT_STATE_STRIDE
    t0 = time.perf_counter()
    evaluation = None
    if args.first_failures:
        incoming, indices, picked, labels = _select_from_evaluation(
            args, library, policy, source, backend
        )
        evaluation = {"episodes": args.first_failures, "picked": picked.tolist()}
    else:
        incoming = source.draw(0, args.episodes, np.random.default_rng([args.seed, 0]))
        indices = None
    summary = record_episodes(
        RecordingTarget(args.out, video=args.video),
        library,
        incoming,
        policy=policy,
        indices=indices,
        seed=args.seed,
        simulator=backend.simulator(source.physics),
        options=episode_options_from_args(args, state_stride=stride),
    )
    if evaluation is not None:
        evaluation["labels_match"] = bool(np.array_equal(summary.label_codes, labels))
    seconds = time.perf_counter() - t0
    if args.png is not None:
        paths = read_episode_paths(args.out)
        save_episode_figure(
            args.png,
            paths.ball,
            paths.paddle,
            paths.summary.labels,
            paths.summary.landing_points,
            title=f"{args.out.name}: {summary.episodes} episodes",
        )
    if args.json:
        out = summary.to_dict()
        out.update(
            {
                "out": str(args.out),
                "bytes": args.out.stat().st_size,
                "png": str(args.png) if args.png is not None else None,
                "video": str(args.video) if args.video is not None else None,
                "seconds": seconds,
            }
        )
        if evaluation is not None:
            out["evaluation"] = evaluation
        print_json(out)
        return 0
    print(format_summary(summary))
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KiB) in {seconds:.1f} s")
    if args.png is not None:
        print(f"wrote {args.png}")
    if args.video is not None:
        print(f"wrote {args.video}")
    return 0
