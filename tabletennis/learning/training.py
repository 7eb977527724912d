"""The training loop of the gating network: iterations, metrics, checkpoints, resume.

Each iteration plays ``episodes_per_iteration`` episodes with the current gating (batch b of
iteration k of a run with seed s draws from ``default_rng([s, k, b])``), turns returns into
rewards (1 for a return), and applies the update of the learner ``method``
(``tabletennis.policy.learners``: REPS by default, ``reps_gating_update``; REINFORCE, eNAC,
Thompson sampling or LinUCB; the batch is played by the learner's ``behaviour`` gating, the
current gating itself but for LinUCB's bonus; a learner's own random draws come from
``default_rng([s, k, LEARNER_KEY])`` and its state, e.g. the Thompson posterior, is part of the
checkpoint). Optionally
(the remedies for premature convergence) the entropy of the gating may fall by at most
``entropy_loss`` nats per update, and the samples of the last ``reuse`` iterations are re-used
with (truncated) importance weights π_current(a | s) / π_behaviour(a | s).

Files in ``out``: ``metrics.jsonl`` (one line per iteration), ``policy.json`` (the final
gating), ``checkpoints/policy_KKKK.json`` (the gating after each iteration), ``checkpoint.json``
(everything needed to resume: the iteration counter, the gating, the metrics and the re-use
buffer; all randomness is a function of the seed and the iteration, so nothing else is needed),
and ``learning_curve.png``. Every file is written atomically (temp file, fsync, rename), so a run
killed at any moment resumes with ``resume=True`` and gives the same metrics as an uninterrupted
run (timings aside). ``checkpoint.json`` is written once before the first iteration too, so a
folder with a run in it is always recognisable; it holds the run's options (``resume_config``
rebuilds the configuration from it) and the sha256 of its input files (balls, library, initial
policy), which a resume checks. While a run writes its folder it holds the folder's lock
(``tabletennis.base.files.FolderLock``): a second writer is refused.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from reps.softmax import log_softmax
from tabletennis.base.errors import UsageError
from tabletennis.base.files import (
    FolderLock,
    atomic_write_text,
    check_writable_folder,
    remove_stale_temporaries,
)
from tabletennis.base.schema import (
    parse_json,
    require_array,
    require_list,
    require_mapping,
    require_number,
)
from tabletennis.io.plots import learning_curve
from tabletennis.learning.config import (  # re-exported: TrainingConfig lives there
    LEARNER_FIELDS as LEARNER_FIELDS,
)
from tabletennis.learning.config import RESUMABLE_CHANGES, TrainingConfig
from tabletennis.physics.profiles import LEGACY_PROFILE
from tabletennis.policy.gating import GatingPolicy, initial_policy
from tabletennis.policy.learners import Batch, state_from_json, state_to_json
from tabletennis.primitives.library import PrimitiveLibrary, default_library, load_library
from tabletennis.runs.backends import Backend
from tabletennis.runs.episodes import record_episodes
from tabletennis.runs.evaluation import play_policy, wilson_interval
from tabletennis.stimulus.source import BallSource

CHECKPOINT_VERSION = 1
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


@dataclass
class _State:
    iteration: int
    policy: GatingPolicy
    initial: GatingPolicy
    metrics: list[dict[str, Any]]
    buffer: list[dict[str, np.ndarray]]
    learner_state: dict[str, np.ndarray] = field(default_factory=dict)


def _load_library(config: TrainingConfig) -> PrimitiveLibrary:
    if config.library_file:
        return load_library(config.library_file)
    return default_library(config.physics)


def _buffer_to_json(buffer: list[dict[str, np.ndarray]]) -> list[dict[str, list]]:
    return [{k: v.tolist() for k, v in entry.items()} for entry in buffer]


def _buffer_from_json(data: Any, source: str, dim: int) -> list[dict[str, np.ndarray]]:
    """The re-use buffer of a checkpoint, every field checked (``UsageError`` naming it)."""
    out = []
    for i, entry in enumerate(require_list(data, "buffer", source)):
        entry = require_mapping(entry, f"buffer[{i}]", source)
        phi = require_array(entry.get("phi"), f"buffer[{i}].phi", source, (None, dim))
        n = len(phi)
        actions = require_array(
            entry.get("actions"), f"buffer[{i}].actions", source, (n,), integer=True
        )
        reward = require_array(entry.get("reward"), f"buffer[{i}].reward", source, (n,))
        log_prob = require_array(entry.get("log_prob"), f"buffer[{i}].log_prob", source, (n,))
        out.append({"phi": phi, "actions": actions, "reward": reward, "log_prob": log_prob})
    return out


def file_fingerprint(path: str | Path) -> str:
    """The sha256 of a file's content (hex)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def input_fingerprints(config: TrainingConfig) -> dict[str, str]:
    """The sha256 of each input file of the run: balls file, library file, initial policy file."""
    files = {
        "balls_file": config.balls_file,
        "library_file": config.library_file,
        "init": config.init if config.init not in ("uniform", "distance") else None,
    }
    return {
        key: file_fingerprint(path) for key, path in files.items() if path and Path(path).is_file()
    }


def _write_checkpoint(
    out: Path, config: TrainingConfig, state: _State, inputs: dict[str, str]
) -> None:
    doc = {
        "format": "tabletennis-training-checkpoint",
        "version": CHECKPOINT_VERSION,
        "config": config.options(),
        "inputs": inputs,
        "iteration": state.iteration,
        "policy": state.policy.to_dict(),
        "initial_policy": state.initial.to_dict(),
        "metrics": state.metrics,
        "buffer": _buffer_to_json(state.buffer),
        "learner_state": state_to_json(state.learner_state),
    }
    if state.iteration > 0:  # the first checkpoint only marks the folder as a run's
        state.policy.save(out / "checkpoints" / f"policy_{state.iteration:04d}.json")
        atomic_write_text(
            out / "metrics.jsonl", "".join(json.dumps(m) + "\n" for m in state.metrics)
        )
    atomic_write_text(out / "checkpoint.json", json.dumps(doc) + "\n")


def _checkpoint_document(out: Path) -> dict[str, Any]:
    """The parsed ``checkpoint.json`` of ``out`` (format and version checked)."""
    path = out / "checkpoint.json"
    if not out.is_dir():
        raise UsageError(f"cannot resume {out}: no such folder")
    if not path.is_file():
        raise UsageError(f"cannot resume {out}: it holds no training run (no checkpoint.json)")
    try:
        doc = parse_json(path.read_text(), f"checkpoint {path}")
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UsageError(f"checkpoint {path} is truncated or not JSON") from None
    if not isinstance(doc, dict) or doc.get("format") != "tabletennis-training-checkpoint":
        raise UsageError(f"{path} is not a training checkpoint")
    if doc.get("version") != CHECKPOINT_VERSION:
        raise UsageError(f"checkpoint {path} has version {doc.get('version')!r}")
    if not isinstance(doc.get("config"), dict):
        raise UsageError(f"checkpoint {path} is malformed: missing or bad field 'config'")
    return doc


def _differences(saved: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """``name (run: X, now: Y)`` for each key whose value differs (missing keys: defaults)."""
    defaults = {f.name: f.default for f in fields(TrainingConfig)}
    current = json.loads(json.dumps(current))
    out = []
    for key in sorted(current):
        was = saved.get(key, defaults.get(key))
        if was != current[key]:
            out.append(f"{key} (run: {was!r}, now: {current[key]!r})")
    return out


def resume_config(out: str | Path, given: dict[str, Any]) -> TrainingConfig:
    """The configuration of the run in ``out``, with the options given again checked.

    Args:
        out: the run's folder.
        given: the options given explicitly (by ``TrainingConfig`` field name); those a resume
            may change (``RESUMABLE_CHANGES``) replace the run's, every other one must equal it.

    Returns:
        The run's ``TrainingConfig`` with ``resume=True``.

    Raises:
        UsageError: no run in ``out``, a damaged checkpoint, or an option that differs.
    """
    out = Path(out)
    saved = {"physics": LEGACY_PROFILE} | _checkpoint_document(out)["config"]
    known = {f.name for f in fields(TrainingConfig)} - {"out", "resume"}
    options = {k: v for k, v in saved.items() if k in known}
    fixed = {k: v for k, v in given.items() if k not in RESUMABLE_CHANGES}
    diff = _differences(options, fixed)
    if diff:
        raise UsageError(f"cannot resume {out}: the run used different {'; '.join(diff)}")
    try:
        return TrainingConfig(**(options | given | {"out": str(out), "resume": True}))
    except TypeError as exc:
        raise UsageError(f"checkpoint {out / 'checkpoint.json'} is malformed: {exc}") from None


def _read_checkpoint(out: Path, config: TrainingConfig) -> _State:
    path = out / "checkpoint.json"
    doc = _checkpoint_document(out)
    try:
        saved = {"physics": LEGACY_PROFILE} | dict(doc["config"])  # runs from before profiles
        diff = _differences(saved, config.identity())
        if diff:
            raise UsageError(f"cannot resume {out}: the run used different {'; '.join(diff)}")
        inputs = doc.get("inputs", {})
        for key, digest in sorted(input_fingerprints(config).items()):
            if key in inputs and inputs[key] != digest:
                raise UsageError(
                    f"cannot resume {out}: the {key.replace('_', ' ')} "
                    f"{getattr(config, key)} changed since the run started (its sha256 differs)"
                )
        source = f"checkpoint {path}"
        iteration = int(require_number(doc.get("iteration"), "iteration", source, low=0,
                                       integer=True))  # fmt: skip
        policy = GatingPolicy.from_dict(doc.get("policy"), source=f"{source} (field 'policy')")
        initial = GatingPolicy.from_dict(
            doc.get("initial_policy"), source=f"{source} (field 'initial_policy')"
        )
        metrics = require_list(doc.get("metrics"), "metrics", source)
        if len(metrics) != iteration or not all(
            isinstance(m, dict) and m.get("iteration") == k for k, m in enumerate(metrics)
        ):
            raise UsageError(
                f"{source} is malformed: field 'metrics' must hold one object per iteration "
                f"({iteration}), numbered from 0"
            )
        template = config.learner().initial_state(policy.weights)
        return _State(
            iteration=iteration,
            policy=policy,
            initial=initial,
            metrics=metrics,
            buffer=_buffer_from_json(doc.get("buffer"), source, policy.features.dim),
            learner_state=state_from_json(doc.get("learner_state", {}), template),
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise UsageError(f"checkpoint {path} is malformed: missing or bad field {exc}") from None


def _remove_stale_temporaries(out: Path) -> None:
    """Delete the temporary files that a killed run left before their rename (only ours)."""
    for folder in (out, out / "checkpoints", out / "recordings"):
        remove_stale_temporaries(folder)


def _make_out_folder(out: Path) -> None:
    """Create the output folder (and its parents); ValueError when a file is in the way."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"output folder {out} is a file")
    blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise UsageError(f"cannot create output folder {out}: {blocking} is a file")
    check_writable_folder(out, f"output folder {out}")
    try:
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocking = next((p for p in out.parents if p.exists() and not p.is_dir()), out)
        raise UsageError(f"cannot create output folder {out}: {blocking} is a file") from None
    check_writable_folder(out / "checkpoints", f"output folder {out}")


def _update_data(
    state: _State, config: TrainingConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Samples for the update: the current batch, plus re-used ones with importance weights."""
    entries = state.buffer[-(config.reuse + 1) :]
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
        path,
        library,
        incoming.balls,
        stimulus=incoming.stimulus,
        policy=policy,
        seed=config.seed,
        generalize=config.generalize,
        physics=config.physics,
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
        _checkpoint_document(out)  # refuses a folder that holds no run before creating anything
    _make_out_folder(out)  # before any work: a bad --out is found at once
    with FolderLock(out, "training run"):
        return _train(config, library, source, progress, backend, out)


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
    if out is not None and (out / "checkpoint.json").exists() and not config.resume:
        raise UsageError(f"{out} already holds a training run: pass --resume or another --out")
    if out is not None:
        _remove_stale_temporaries(out)
    if out is not None and config.resume:
        state = _read_checkpoint(out, config)
        state.policy.check_library(library)
    else:
        policy = initial_policy(config.init, library, temperature=config.temperature)
        state = _State(0, policy, policy, [], [], learner.initial_state(policy.weights))
        if out is not None:
            _write_checkpoint(out, config, state, inputs)
    if progress is not None:
        progress(state.iteration, config.iterations, {})

    while state.iteration < config.iterations:
        k = state.iteration
        t0 = time.perf_counter()
        played = play_policy(
            learner.behaviour(state.policy, state.learner_state),
            library,
            episodes=config.episodes_per_iteration,
            source=source,
            seed_key=[config.seed, k],
            start=k * config.episodes_per_iteration,
            batch_size=config.batch_size,
            generalize=config.generalize,
            backend=backend,
            full_horizon=config.full_horizon,
        )
        state.buffer.append(
            {
                "phi": played.phi,
                "actions": played.actions,
                "reward": played.reward,
                "log_prob": played.log_prob,
            }
        )
        state.buffer = state.buffer[-(config.reuse + 1) :]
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
        metrics = {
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
        state.metrics.append(metrics)
        state.policy = state.policy.with_weights(step.weights)
        state.learner_state = step.state
        state.iteration = k + 1
        if out is not None:
            # the recording first: a run killed while recording replays the iteration and
            # records it again (a checkpointed iteration always has its recording)
            if config.record_every and k % config.record_every == 0:
                _record(config, library, state.policy, k)
            _write_checkpoint(out, config, state, inputs)
        if progress is not None:
            progress(state.iteration, config.iterations, {"success_rate": metrics["success_rate"]})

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
