"""The training loop of the gating network: iterations, metrics, the run's folder, resume.

Each iteration plays ``episodes_per_iteration`` episodes with the current gating (batch b of
iteration k of a run with seed s draws from ``default_rng([s, k, b])``), turns returns into
rewards (1 for a return), and applies the update of the learner ``method``
(``tabletennis.policy.learners``: REPS by default, ``reps_gating_update``; REINFORCE, eNAC,
Thompson sampling or LinUCB; the batch is played by the learner's ``behaviour`` gating, the
current gating itself but for LinUCB's bonus; a learner's own random draws come from
``default_rng([s, k, LEARNER_KEY])`` and its state, e.g. the Thompson posterior, is part of the
checkpoint). Optionally (REPS's remedies for premature convergence) the entropy of the gating
may fall by at most ``entropy_loss`` nats per update, and the samples of the last ``reuse``
iterations are re-used with (truncated) importance weights π_current(a | s) / π_behaviour(a | s).

With an output folder, every iteration ends with a checkpoint
(``tabletennis.learning.checkpoints``: the files, the resume and its checks), so a run killed at
any moment resumes with ``resume=True`` and gives the same metrics as an uninterrupted run
(timings aside). While a run writes its folder it holds the folder's lock
(``tabletennis.base.files.FolderLock``): a second writer is refused.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from reps.softmax import log_softmax
from tabletennis.base.errors import UsageError
from tabletennis.base.files import FolderLock
from tabletennis.io.plots import learning_curve
from tabletennis.learning.checkpoints import (
    RunState,
    checkpoint_document,
    input_fingerprints,
    make_run_folder,
    read_checkpoint,
    remove_run_temporaries,
    write_checkpoint,
)
from tabletennis.learning.config import TrainingConfig as TrainingConfig  # re-exported
from tabletennis.policy.gating import GatingPolicy, initial_policy
from tabletennis.policy.learners import Batch, Learner
from tabletennis.primitives.library import PrimitiveLibrary, default_library, load_library
from tabletennis.runs.backends import Backend
from tabletennis.runs.episodes import RecordingTarget, record_episodes
from tabletennis.runs.evaluation import play_policy, wilson_interval
from tabletennis.runs.options import EpisodeDraw, EpisodeOptions
from tabletennis.stimulus.source import BallSource

#: Importance weights of re-used samples are truncated at this multiple of their mean.
IMPORTANCE_CLIP = 5.0
#: Metrics that measure time; they differ between runs and are not part of the determinism.
TIMING_KEYS = ("seconds", "episodes_per_second")
#: Last entry of the seed key of a learner's own random draws (distinct from any batch index).
LEARNER_KEY = 2_000_003

Progress = Callable[[int, int, dict], None]


@dataclass(frozen=True)
class TrainingResult:
    """The outcome of ``train``.

    Attributes:
        policy: the final gating.
        initial_policy: the gating the run started from.
        metrics: one dict per iteration (see ``metrics.jsonl``).
        out: the output folder (or None).
    """

    policy: GatingPolicy
    initial_policy: GatingPolicy
    metrics: tuple[dict[str, Any], ...] = field(repr=False)
    out: str | None = None


def _load_library(config: TrainingConfig) -> PrimitiveLibrary:
    if config.library_file:
        return load_library(config.library_file)
    return default_library(config.physics)


def _update_data(
    state: RunState, config: TrainingConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Samples for the update: the current batch, plus re-used ones with importance weights."""
    entries = state.buffer[-(config.reps.reuse + 1) :]
    phi = np.concatenate([e["phi"] for e in entries])
    actions = np.concatenate([e["actions"] for e in entries])
    reward = np.concatenate([e["reward"] for e in entries])
    if len(entries) == 1:
        return phi, actions, reward, None
    behaviour = np.concatenate([e["log_prob"] for e in entries])
    current = log_softmax(phi @ state.policy.weights.T)[np.arange(len(actions)), actions]
    ratio = np.exp(current - behaviour)
    ratio = np.minimum(ratio, IMPORTANCE_CLIP * ratio.mean())
    return phi, actions, reward, ratio / ratio.sum()


def _record(
    config: TrainingConfig, library: PrimitiveLibrary, policy: GatingPolicy, iteration: int
) -> None:
    source = BallSource(config.launcher, config.balls_file, config.physics)
    rng = np.random.default_rng([config.seed, iteration, 1_000_003])
    incoming = source.draw(iteration * config.record_episodes, config.record_episodes, rng)
    path = Path(config.out) / "recordings" / f"iteration_{iteration:04d}.rrd"
    path.parent.mkdir(parents=True, exist_ok=True)
    record_episodes(
        RecordingTarget(path),
        library,
        incoming,
        policy=policy,
        seed=config.seed,
        options=EpisodeOptions(physics=config.physics, generalize=config.generalize),
    )


def train(
    config: TrainingConfig,
    progress: Progress | None = None,
    *,
    library: PrimitiveLibrary | None = None,
    backend: Backend | None = None,
    source: BallSource | None = None,
) -> TrainingResult:
    """Train the gating network by the learner ``config.method`` as ``config`` says.

    Args:
        config: the run's configuration.
        progress: ``progress(iteration, iterations, {"success_rate": …})`` after each iteration.
        library: the primitive library (default: ``config.library_file`` or the default one).
        backend: runs the batches (default ``LocalBackend()``).
        source: where the balls come from (default: ``config.launcher`` / ``config.balls_file``
            under ``config.physics``); its physics profile must be ``config.physics``.

    Returns:
        The ``TrainingResult``.
    """
    library = library if library is not None else _load_library(config)
    source = source or BallSource(config.launcher, config.balls_file, config.physics)
    source.check()
    if source.physics != config.physics:
        raise UsageError(f"ball source under {source.physics!r}, config under {config.physics!r}")
    out = Path(config.out) if config.out else None
    if out is None:
        return _train(config, library, source, progress, backend, None)
    if config.resume:
        checkpoint_document(out)  # refuses a folder that holds no run before creating anything
    make_run_folder(out)  # before any work: a bad --out is found at once
    with FolderLock(out, "training run"):
        return _train(config, library, source, progress, backend, out)


def _start(
    config: TrainingConfig,
    library: PrimitiveLibrary,
    learner: Learner,
    out: Path | None,
    inputs: dict[str, str],
) -> RunState:
    """The state the run starts from: the checkpoint's when resuming, else the initial gating's."""
    if out is not None and (out / "checkpoint.json").exists() and not config.resume:
        raise UsageError(f"{out} already holds a training run: pass --resume or another --out")
    if out is not None:
        remove_run_temporaries(out)
    if out is not None and config.resume:
        state = read_checkpoint(out, config)
        state.policy.check_library(library)
        return state
    policy = initial_policy(config.init, library, temperature=config.temperature)
    state = RunState(0, policy, policy, [], [], learner.initial_state(policy.weights))
    if out is not None:
        write_checkpoint(out, config, state, inputs)
    return state


def _iteration(
    config: TrainingConfig,
    library: PrimitiveLibrary,
    source: BallSource,
    backend: Backend | None,
    learner: Learner,
    state: RunState,
) -> None:
    """Play iteration ``state.iteration``, update the gating and append its metrics to ``state``."""
    k = state.iteration
    t0 = time.perf_counter()
    m = config.episodes_per_iteration
    played = play_policy(
        learner.behaviour(state.policy, state.learner_state),
        library,
        EpisodeDraw(source, m, [config.seed, k], k * m),
        backend=backend,
        options=EpisodeOptions(
            generalize=config.generalize,
            full_horizon=config.full_horizon,
            batch_size=config.batch_size,
        ),
    )
    state.buffer.append(
        {
            "phi": played.phi,
            "actions": played.actions,
            "reward": played.reward,
            "log_prob": played.log_prob,
        }
    )
    state.buffer = state.buffer[-(config.reps.reuse + 1) :]
    phi, actions, reward, q = _update_data(state, config)
    behaviour = np.concatenate([e["log_prob"] for e in state.buffer])
    step = learner.update(
        state.policy.weights,
        state.learner_state,
        Batch(phi, actions, reward, behaviour, sample_weights=q, constraint_phi=played.phi),
        np.random.default_rng([config.seed, k, LEARNER_KEY]),
    )
    n = len(played.reward)
    successes = int(played.reward.sum())
    seconds = time.perf_counter() - t0
    state.metrics.append(
        {
            "iteration": k,
            "episodes": n,
            "success_rate": successes / n,
            "ci95": list(wilson_interval(successes, n)),
            **step.diagnostics,
            "update_samples": len(reward),
            "outcomes": played.outcomes,
            "seconds": seconds,
            "episodes_per_second": n / played.seconds if played.seconds > 0 else None,
        }
    )
    state.policy = state.policy.with_weights(step.weights)
    state.learner_state = step.state
    state.iteration = k + 1


def _train(
    config: TrainingConfig,
    library: PrimitiveLibrary,
    source: BallSource,
    progress: Progress | None,
    backend: Backend | None,
    out: Path | None,
) -> TrainingResult:
    """``train`` once the output folder (if any) is locked."""
    learner = config.learner()
    inputs = input_fingerprints(config)
    state = _start(config, library, learner, out, inputs)
    if progress is not None:
        progress(state.iteration, config.iterations, {})
    while state.iteration < config.iterations:
        k = state.iteration
        _iteration(config, library, source, backend, learner, state)
        if out is not None:
            # the recording first: a run killed while recording replays the iteration and
            # records it again (a checkpointed iteration always has its recording)
            if config.record_every and k % config.record_every == 0:
                _record(config, library, state.policy, k)
            write_checkpoint(out, config, state, inputs)
        if progress is not None:
            rate = state.metrics[-1]["success_rate"]
            progress(state.iteration, config.iterations, {"success_rate": rate})

    final = state.policy.with_weights(
        learner.final_weights(state.policy.weights, state.learner_state)
    )
    state.policy = replace(
        final, name=f"trained({state.initial.name}, {config.title})", physics=config.physics
    )
    if out is not None:
        state.policy.save(out / "policy.json")
        learning_curve(state.metrics, out / "learning_curve.png", title=config.title)
    return TrainingResult(state.policy, state.initial, tuple(state.metrics), config.out)


def strip_timings(metrics: Any) -> Any:
    """``metrics`` without the timing fields (for comparing runs)."""
    return [{k: v for k, v in m.items() if k not in TIMING_KEYS} for m in metrics]
