"""The README's animation: the first return and the first miss of the uniform gating, in real time.

Plays ``--search`` balls of the default launcher as ``tabletennis evaluate --init uniform --seed
SEED`` does, takes the first returned ball and the first miss, simulates them again with their
primitives and writes them as one GIF (``--fps`` frames a second, every frame's time real) with
the outcome on the frames (``tabletennis.io.rendering.episode_frames``), or as an MP4 when
``--out`` ends in ``.mp4``.

    PYTHONPATH=. python scripts/video_figure.py --out docs/figures/return-and-miss.gif
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tabletennis.base.defaults import DEFAULT_STATE_STRIDE
from tabletennis.base.files import atomic_output
from tabletennis.io.rendering import VideoFormat, episode_frames, write_video
from tabletennis.physics.outcomes import Outcome
from tabletennis.physics.simulator import BatchSimulator
from tabletennis.policy.gating import initial_policy
from tabletennis.primitives.library import default_library
from tabletennis.runs.episodes import episode_captions, simulate_episodes
from tabletennis.runs.evaluation import DEFAULT_BATCH_SIZE, play_policy
from tabletennis.runs.options import EpisodeDraw, EpisodeOptions
from tabletennis.stimulus.source import BallSource
from tabletennis.stimulus.types import IncomingBalls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="FILE.gif or FILE.mp4")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--search", type=int, default=DEFAULT_BATCH_SIZE)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=180)
    parser.add_argument("--fps", type=float, default=15.0)
    args = parser.parse_args()
    library = default_library()
    policy = initial_policy("uniform", library)
    source = BallSource()
    played = play_policy(policy, library, EpisodeDraw(source, args.search, [args.seed]))
    picked = [int(np.argmax(played.label == o)) for o in (Outcome.RETURNED, Outcome.MISS)]
    parts = []
    for j in picked:  # redraw each episode's batch as play_policy drew it
        b, row = divmod(j, DEFAULT_BATCH_SIZE)
        size = min(DEFAULT_BATCH_SIZE, args.search - b * DEFAULT_BATCH_SIZE)
        batch = source.draw(b * DEFAULT_BATCH_SIZE, size, np.random.default_rng([args.seed, b]))
        parts.append(batch.subset([row]))
    incoming = IncomingBalls.concatenate(parts)
    indices = played.actions[picked]
    with BatchSimulator() as sim:
        result = simulate_episodes(
            library,
            incoming.balls,
            indices,
            stimulus=incoming.stimulus,
            simulator=sim,
            options=EpisodeOptions(keep_states=True, state_stride=DEFAULT_STATE_STRIDE),
        )
        frames = episode_frames(
            sim.model,
            result.states,
            result.times,
            episode_captions(library, indices, result.outcomes),
            (result.outcomes.label == Outcome.RETURNED).tolist(),
            video=VideoFormat(args.width, args.height, args.fps),
        )
        if args.out.suffix.lower() == ".mp4":
            count = write_video(args.out, frames, args.fps)
        else:
            import imageio.v2 as imageio

            images = list(frames)
            count = len(images)
            with atomic_output(args.out, suffix=".gif") as tmp:
                imageio.mimsave(tmp, images, format="GIF", duration=1000.0 / args.fps, loop=0)
    labels = [Outcome(int(v)).name for v in result.outcomes.label]
    size_kb = args.out.stat().st_size / 1024
    print(f"wrote {args.out}: {count} frames, {size_kb:.0f} KiB; episodes {picked}: {labels}")


if __name__ == "__main__":
    main()
