"""Episodes: incoming balls + chosen primitives → controls → simulated outcomes (and recordings).

``simulate_episodes`` is the one place where strokes meet the simulator: it plans the strokes
(``tabletennis.primitives.strokes``), builds their controls chunk by chunk as the batched
simulator asks for them (bounded memory), and labels strokes that break joint or velocity limits
(or whose generalisation has no IK solution) ``INVALID``. ``play_episodes`` keeps only the
outcomes; ``record_episodes`` keeps the states too and writes them to a Rerun recording (and,
with ``video=``, to an MP4); ``video_episodes`` writes only the video.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from reps.softmax import sample_categorical
from tabletennis.base.errors import UsageError
from tabletennis.physics.arm import obstacle_boxes
from tabletennis.physics.balls import BallStates
from tabletennis.physics.constants import TIMESTEP
from tabletennis.physics.outcomes import EpisodeOutcomes, Outcome
from tabletennis.physics.paddle_contact import aiming_model
from tabletennis.physics.profiles import get_profile
from tabletennis.physics.simulator import BatchSimulator, SimulationResult, StrokeWindow
from tabletennis.policy.gating import GatingPolicy
from tabletennis.primitives.dmp import polyval
from tabletennis.primitives.library import PrimitiveLibrary
from tabletennis.primitives.strokes import (
    StrokePlan,
    clear_from_step,
    controls_from_plan,
    follow_through,
    plan_strokes,
)
from tabletennis.runs.options import DEFAULT_OPTIONS, EpisodeOptions
from tabletennis.stimulus.prediction import predict_hitting_plane
from tabletennis.stimulus.types import IncomingBalls, Stimulus

if TYPE_CHECKING:  # the recorder (rerun) and the renderer load only when an episode is written
    from tabletennis.io.recording.summary import RecordingSummary

ProgressFn = Callable[[int, int, dict], None]

#: Clearance (m) the planned follow-through must keep from the table, the net and the floor for
#: the arm to go unsimulated: 6x the servos' largest tracking error measured (3 mm) plus the
#: motion between two path samples (< 4 mm at the 3.3 m/s measured).
ARM_MARGIN = 0.02


def stroke_window(
    plan: StrokePlan, stimulus: Stimulus, simulator: BatchSimulator, invalid: np.ndarray
) -> StrokeWindow:
    """Where each episode needs the full scene (``BatchSimulator.run_decisive``).

    The arm holds home until the stroke's start (from launch when the stimulus is not valid:
    the ball may meet the paddle at home any time); its follow-through is checked along the
    planned path (``clear_from_step``); episodes flagged invalid need no simulation.
    """
    valid = np.asarray(stimulus.valid, dtype=bool)
    start_time = np.where(valid, np.nan_to_num(plan.start_time), 0.0)
    start = np.floor(start_time / TIMESTEP + 1e-9).astype(np.int64)
    boxes = obstacle_boxes(simulator.model)
    follow = follow_through(plan)
    hit_time = plan.start_time + plan.duration

    def joints(episodes: np.ndarray, steps: np.ndarray) -> np.ndarray:
        tr = steps * TIMESTEP - hit_time[episodes, None]
        tr = np.clip(tr, 0.0, plan.return_time[episodes, None])
        return polyval(follow[episodes], tr)

    return StrokeWindow(
        start,
        clear_from_step(plan, boxes, ARM_MARGIN, follow=follow),
        np.asarray(invalid),
        joints,
    )


def simulate_episodes(
    library: PrimitiveLibrary,
    balls: BallStates,
    indices: np.ndarray,
    *,
    stimulus: Stimulus | None = None,
    simulator: BatchSimulator | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
    progress: ProgressFn | None = None,
) -> SimulationResult:
    """Simulate primitive ``indices[n]`` against ball ``n``.

    By default only the steps that decide the outcome are simulated
    (``BatchSimulator.run_decisive``: the full scene from the stroke's start, the ball alone
    once it is out of the arm's reach after the hit, nothing once the label is final);
    ``options.full_horizon`` (and ``options.keep_states``, for recordings) simulates every
    episode's whole horizon in the full scene (``BatchSimulator.run``), the reference.

    Args:
        library: The primitive library.
        balls: The N balls at launch.
        indices: Primitive index per ball (N,).
        stimulus: The balls' hitting-plane prediction (predicted here when not given).
        simulator: The batched simulator (a new one, closed afterwards, when not given); it
            must be under ``options.physics`` when that is given.
        options: How the episodes are simulated (physics, generalisation, horizon, states,
            aiming); the prediction, the aiming and the simulation all use its profile.
        progress: Optional callback ``progress(done, total, info)``.

    Returns:
        The outcomes (and states) of the N episodes.
    """
    physics = _physics_of(simulator, options.physics)
    if stimulus is None:
        stimulus = predict_hitting_plane(balls, physics=physics)
    aiming = aiming_model(physics) if options.aiming is None else options.aiming
    plan = plan_strokes(library, indices, stimulus, generalize=options.generalize, aiming=aiming)
    invalid = np.asarray(stimulus.valid, dtype=bool) & ~plan.feasible
    own = simulator is None
    sim = BatchSimulator(physics=physics) if own else simulator

    def controls(start: int, stop: int) -> np.ndarray:
        return controls_from_plan(plan.subset(slice(start, stop)))

    try:
        if options.full_horizon or options.keep_states:
            return sim.run(
                balls,
                controls,
                keep_states=options.keep_states,
                state_stride=options.state_stride,
                invalid=invalid,
                progress=progress,
            )
        return sim.run_decisive(
            balls,
            controls,
            stroke_window(plan, stimulus, sim, invalid),
            flight=stimulus.flight,
            progress=progress,
        )
    finally:
        if own:
            sim.close()


def _physics_of(simulator: BatchSimulator | None, physics: str | None) -> str:
    """The profile of a run: ``physics`` (a given simulator must be under it), else its own.

    Without a simulator or ``physics``: the default profile.
    """
    if simulator is None:
        return get_profile(physics).name
    if physics is not None and get_profile(physics).name != simulator.physics:
        raise ValueError(f"physics {physics!r} with a simulator under {simulator.physics!r}")
    return simulator.physics


def play_episodes(
    library: PrimitiveLibrary,
    balls: BallStates,
    indices: np.ndarray,
    *,
    stimulus: Stimulus | None = None,
    simulator: BatchSimulator | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
    progress: ProgressFn | None = None,
) -> EpisodeOutcomes:
    """The outcomes of ``simulate_episodes`` (same arguments; no states are kept)."""
    return simulate_episodes(
        library,
        balls,
        indices,
        stimulus=stimulus,
        simulator=simulator,
        options=options.replace(keep_states=False),
        progress=progress,
    ).outcomes


def episode_captions(
    library: PrimitiveLibrary, indices: np.ndarray, outcomes: EpisodeOutcomes
) -> list[list[str]]:
    """The lines a video writes on each episode's frames: its number, outcome and primitive."""
    n = len(outcomes)
    captions = []
    for k in range(n):
        label = Outcome(int(outcomes.label[k])).name
        landing = outcomes.landing_point[k]
        where = (
            f", lands at ({landing[0]:.2f}, {landing[1]:.2f})" if np.isfinite(landing).all() else ""
        )
        i = int(indices[k])
        captions.append(
            [f"episode {k + 1}/{n}: {label}{where}", f"primitive {i}: {library[i].name}"]
        )
    return captions


def _write_video(
    path: str | Path,
    library: PrimitiveLibrary,
    indices: np.ndarray,
    result: SimulationResult,
    model: Any,
    size: tuple[int, int],
) -> int:
    from tabletennis.io.rendering import VideoFormat, write_episode_video

    returned = (result.outcomes.label == Outcome.RETURNED).tolist()
    captions = episode_captions(library, indices, result.outcomes)
    width, height = size
    return write_episode_video(
        path,
        model,
        result.states,
        result.times,
        captions,
        returned,
        video=VideoFormat(width=width, height=height),
    )


def video_episodes(
    path: str | Path,
    library: PrimitiveLibrary,
    balls: BallStates,
    indices: np.ndarray,
    *,
    stimulus: Stimulus | None = None,
    simulator: BatchSimulator | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
    size: tuple[int, int] = (640, 360),
) -> tuple[EpisodeOutcomes, int]:
    """Simulate primitive ``indices[n]`` against ball ``n`` and write the episodes as an MP4.

    The video is real-time (``tabletennis.io.rendering.VIDEO_FPS``), one episode after the
    other, each with its outcome and primitive written on its frames; ``options`` say how
    the episodes are simulated (their states are kept every ``options.state_stride`` steps).

    Returns:
        The outcomes and the number of frames written.
    """
    own = simulator is None
    sim = BatchSimulator(physics=get_profile(options.physics).name) if own else simulator
    try:
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        result = simulate_episodes(
            library,
            balls,
            indices,
            stimulus=stimulus,
            simulator=sim,
            options=options.replace(keep_states=True),
        )
        frames = _write_video(path, library, indices, result, sim.model, size)
    finally:
        if own:
            sim.close()
    return result.outcomes, frames


@dataclass(frozen=True)
class RecordingTarget:
    """Where ``record_episodes`` writes, and what it adds to the recording.

    Attributes:
        path: The ``.rrd`` file to write.
        metadata: Extra facts to store (e.g. the training iteration).
        video: Also write the episodes as a real-time MP4 there (``video_episodes``).
        video_size: (width, height) of the video's frames.
    """

    path: str | Path
    metadata: Mapping[str, Any] | None = None
    video: str | Path | None = None
    video_size: tuple[int, int] = (640, 360)


def choose_primitives(
    library: PrimitiveLibrary,
    stimulus: Stimulus,
    policy: GatingPolicy | None,
    indices: np.ndarray | None,
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The gating's probabilities (N, K) and the primitive of each ball (N,).

    ``indices`` when given (checked), else sampled from ``policy`` (uniformly without one)
    with ``numpy.random.default_rng(seed)``.
    """
    n, k = len(stimulus), len(library)
    if policy is not None:
        policy.check_library(library)
        probabilities = np.asarray(policy.probabilities(stimulus), dtype=np.float64)
    else:
        probabilities = np.full((n, k), 1.0 / k)
    if indices is None:
        rng = np.random.default_rng(seed)
        if policy is not None:
            return probabilities, policy.sample(stimulus, rng)
        return probabilities, sample_categorical(probabilities, rng)
    chosen = np.asarray(indices, dtype=np.int64).reshape(-1)
    if chosen.shape != (n,) or np.any((chosen < 0) | (chosen >= k)):
        raise UsageError(f"indices must be {n} primitive indices in [0, {k})")
    return probabilities, chosen


def record_episodes(
    target: RecordingTarget,
    library: PrimitiveLibrary,
    balls: BallStates | IncomingBalls,
    *,
    policy: GatingPolicy | None = None,
    indices: np.ndarray | None = None,
    seed: int = 0,
    simulator: BatchSimulator | None = None,
    options: EpisodeOptions = DEFAULT_OPTIONS,
) -> RecordingSummary:
    """Simulate the balls with the chosen primitives, keeping the states, and write one ``.rrd``.

    Args:
        target: The ``.rrd`` file to write, its extra metadata and an optional video.
        library: The primitive library (``tabletennis.primitives.library.PrimitiveLibrary``).
        balls: The launched balls (N rows), with their predicted hitting-plane crossing when
            already known (``IncomingBalls``).
        policy: A ``GatingPolicy``: its π(·|s) is logged as the gating bars, and it picks the
            primitives when ``indices`` is None.
        indices: The primitive per ball (N,); None: sampled from ``policy`` with
            ``numpy.random.default_rng(seed)``, uniformly when ``policy`` is None too.
        seed: Seed of the primitive choice (and of the recording id).
        simulator: A ``tabletennis.physics.simulator.BatchSimulator`` (default: a new one).
        options: How the episodes are simulated; states are kept every
            ``options.state_stride`` physics steps. The profile is stored in the metadata.

    Returns:
        The summary of what was written.
    """
    physics = _physics_of(simulator, options.physics)
    if isinstance(balls, IncomingBalls):
        balls, stimulus = balls.balls, balls.stimulus
    else:
        stimulus = predict_hitting_plane(balls, physics=physics)
    probabilities, chosen = choose_primitives(library, stimulus, policy, indices, seed)
    if simulator is None:
        simulator = BatchSimulator(physics=physics)
    state_stride, generalize = options.state_stride, options.generalize
    result = simulate_episodes(
        library,
        balls,
        chosen,
        stimulus=stimulus,
        simulator=simulator,
        options=options.replace(physics=physics, keep_states=True),
    )
    if target.video is not None:
        _write_video(target.video, library, chosen, result, simulator.model, target.video_size)
    path, metadata, k = target.path, target.metadata, len(library)
    from tabletennis.io.recording.writer import PrimitiveChoices, RecordingOptions, write_recording

    names = [library[i].name for i in range(k)]
    choices = PrimitiveChoices(primitives=chosen, probabilities=probabilities, names=names)
    return write_recording(
        path,
        simulator.model,
        result.states,
        result.times,
        result.outcomes,
        choices=choices,
        options=RecordingOptions(
            seed=seed,
            metadata={
                **(metadata or {}),
                "policy": getattr(policy, "name", "") if policy is not None else "uniform",
                "library_fingerprint": library.fingerprint,
                "primitives": k,
                "seed": seed,
                "generalize": generalize,
                "state_stride": state_stride,
                "physics": physics,
            },
        ),
    )
